"""Tests of ``tcbf_drake.core.witness``: Π(x2) ∈ argmin V (eq. 3) and DΠ (Appendix A).

References: known minimizers (x1 = A x2 for Σ cosh(x1 − A x2), the look-ahead point for the
unicycle V), hand-derived Jacobians, and central finite differences of Π.
"""

import numpy as np
import pytest
from pydrake.math import cos, cosh, sin

from tcbf_drake.core import (
    ClosedFormWitnessMap,
    NumericalWitnessMap,
    UserSimulationFunction,
    WitnessMapError,
)
from tcbf_drake.core.instances import unicycle_instance


def _fd_jac(fn, x, h=1e-5):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h * max(1.0, abs(x[k]))
        cols.append((np.asarray(fn(x + e)) - np.asarray(fn(x - e))) / (2 * e[k]))
    return np.column_stack(cols)


def _cosh_V(A, extra=0.0):
    n1 = A.shape[0]

    def fn(x1, x2):
        e = x1 - A @ x2
        return sum(cosh(e[i]) for i in range(n1)) - n1 + extra * (x2 @ x2)

    return UserSimulationFunction(fn, n1, A.shape[1], alpha_V=lambda s: np.asarray(s))


def test_numerical_witness_non_quadratic_V():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 4))
    V = _cosh_V(A, extra=0.5)
    w = NumericalWitnessMap(V, np.zeros(3))
    assert (w.num_x1, w.num_x2) == (3, 4)
    for _ in range(5):
        x2 = rng.normal(size=4)
        x1 = w(x2)
        np.testing.assert_allclose(x1, A @ x2, rtol=1e-10, atol=1e-10)
        g1, _ = V.gradients(x1, x2)
        assert np.max(np.abs(g1)) <= 1e-10  # eq. (4)
        D = w.jacobian(x2)
        assert D.shape == (3, 4)
        np.testing.assert_allclose(D, A, rtol=1e-7, atol=1e-7)
        fd = _fd_jac(w, x2, h=1e-4)
        np.testing.assert_allclose(D, fd, rtol=1e-6, atol=1e-6)


def test_numerical_witness_non_quadratic_nonlinear_minimizer():
    """V = Σ cosh(x1 − m(x2)) − n with a nonlinear m: Π = m, DΠ = Dm (hand-derived)."""
    n1 = 2

    def m(x2):
        return np.array([sin(x2[0]) + x2[1] ** 2, x2[0] * x2[2]])

    def Dm(x2):
        return np.array([[np.cos(x2[0]), 2 * x2[1], 0.0], [x2[2], 0.0, x2[0]]])

    def fn(x1, x2):
        e = x1 - m(x2)
        return sum(cosh(e[i]) for i in range(n1)) - n1

    V = UserSimulationFunction(fn, 2, 3, alpha_V=lambda s: np.asarray(s))
    w = NumericalWitnessMap(V, lambda x2: np.zeros(2))
    rng = np.random.default_rng(1)
    for _ in range(4):
        x2 = rng.normal(size=3)
        np.testing.assert_allclose(w(x2), m(x2), rtol=1e-10, atol=1e-10)
        D = w.jacobian(x2)
        np.testing.assert_allclose(D, Dm(x2), rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(D, _fd_jac(w, x2, h=1e-4), rtol=1e-6, atol=1e-6)


def test_numerical_witness_equals_unicycle_closed_form():
    tb = unicycle_instance([[2.0, 0.0]], [0.5], lookahead=0.3)
    closed = tb.witness
    num = NumericalWitnessMap(tb.V, lambda x2: np.asarray(x2)[:2])
    rng = np.random.default_rng(2)
    for _ in range(8):
        x2 = rng.uniform(-2, 2, 3)
        # independent look-ahead point and its Jacobian
        q = x2[:2] + 0.3 * np.array([np.cos(x2[2]), np.sin(x2[2])])
        Dq = np.array([[1, 0, -0.3 * np.sin(x2[2])], [0, 1, 0.3 * np.cos(x2[2])]])
        np.testing.assert_allclose(closed(x2), q, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(num(x2), q, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(closed.jacobian(x2), Dq, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(num.jacobian(x2), Dq, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(num.jacobian(x2), _fd_jac(num, x2), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(closed.jacobian(x2), _fd_jac(closed, x2), rtol=1e-6, atol=1e-6)


def test_closed_form_witness_with_analytic_jacobian():
    A = np.array([[1.0, 2.0, 0.0], [0.0, -1.0, 3.0]])
    w = ClosedFormWitnessMap(lambda x2: A @ x2, 2, 3, jacobian_fn=lambda x2: A)
    x2 = np.array([0.1, 0.2, 0.3])
    np.testing.assert_allclose(w(x2), A @ x2)
    np.testing.assert_array_equal(w.jacobian(x2), A)
    w2 = ClosedFormWitnessMap(lambda x2: np.array([cos(x2[0]), x2[1] * x2[2]]), 2, 3)
    np.testing.assert_allclose(w2.jacobian(x2), [[-np.sin(0.1), 0, 0], [0, 0.3, 0.2]], rtol=1e-14)


def test_singular_hessian_raises():
    """V = (x1[0] − x2[0])² with x1 ∈ R²: ∇²x1x1 V = diag(2, 0), argmin not unique."""
    V = UserSimulationFunction(
        lambda x1, x2: (x1[0] - x2[0]) ** 2, 2, 2, alpha_V=lambda s: np.asarray(s)
    )
    w = NumericalWitnessMap(V, np.zeros(2))
    with pytest.raises(WitnessMapError, match="not positive definite"):
        w(np.array([0.5, 0.1]))
    with pytest.raises(WitnessMapError):
        w.jacobian(np.array([0.5, 0.1]))
    # also when the start already satisfies ∇x1 V = 0
    with pytest.raises(WitnessMapError, match="unique"):
        NumericalWitnessMap(V, np.array([0.5, 0.0]))(np.array([0.5, 0.1]))


def test_saddle_hessian_raises():
    V = UserSimulationFunction(
        lambda x1, x2: (x1[0] - x2[0]) ** 2 - (x1[1] - x2[1]) ** 2,
        2,
        2,
        alpha_V=lambda s: np.asarray(s),
    )
    with pytest.raises(WitnessMapError, match=r"eigenvalues.*-2"):
        NumericalWitnessMap(V, np.zeros(2))(np.array([0.3, -0.2]))
    assert issubclass(WitnessMapError, ValueError)


def test_newton_non_convergence_raises():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(2, 2))
    V = _cosh_V(A)
    w = NumericalWitnessMap(V, np.array([8.0, -8.0]), max_iterations=1)
    with pytest.raises(WitnessMapError, match="did not converge"):
        w(np.zeros(2))


def test_witness_wrong_lengths_raise():
    V = _cosh_V(np.eye(2, 3))
    w = NumericalWitnessMap(V, np.zeros(2))
    with pytest.raises(ValueError, match="length 3"):
        w(np.zeros(2))
    with pytest.raises(ValueError, match="length 3"):
        w.jacobian(np.zeros(4))
    with pytest.raises(ValueError, match="length 2"):
        NumericalWitnessMap(V, np.zeros(3))(np.zeros(3))
    with pytest.raises(ValueError, match="length 2"):
        NumericalWitnessMap(V, lambda x2: np.zeros(1))(np.zeros(3))
    c = ClosedFormWitnessMap(lambda x2: x2[:2], 2, 3)
    with pytest.raises(ValueError, match="length 3"):
        c(np.zeros(5))
    with pytest.raises(ValueError, match="length 3"):
        c.jacobian(np.zeros(2))
