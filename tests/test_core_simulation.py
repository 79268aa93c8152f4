"""Tests of ``tcbf_drake.core.simulation``: the Lyapunov simulation function of Sec. 4.1 and
user-supplied simulation functions (Definition 2).

References are computed independently with numpy / scipy (never with the package's own
helpers): the Lyapunov solution from ``scipy.linalg.solve_continuous_lyapunov``, gradients by
central finite differences and by hand-derived formulas.
"""

import numpy as np
import pytest
import scipy.linalg
from pydrake.math import cosh, sinh

from tcbf_drake.core import LyapunovSimulationFunction, NotHurwitzError, UserSimulationFunction

# --------------------------------------------------------------------------------------------
# helpers (independent of the package)
# --------------------------------------------------------------------------------------------


def _spd(rng, n, lo=0.5):
    M = rng.normal(size=(n, n))
    return M @ M.T + lo * np.eye(n)


def _block_A(Kp, Kv):
    d = Kp.shape[0]
    return np.block([[np.zeros((d, d)), np.eye(d)], [-Kp, -Kv]])


def _fd_grad(fn, x, rel_step=1e-6):
    """Central finite-difference gradient of a scalar ``fn`` at ``x`` (steps relative to x)."""
    x = np.asarray(x, dtype=float)
    g = np.zeros_like(x)
    for k in range(x.size):
        h = rel_step * max(1.0, abs(x[k]))
        e = np.zeros_like(x)
        e[k] = h
        g[k] = (fn(x + e) - fn(x - e)) / (2 * h)
    return g


def _quad_H(n2=18):
    """Selector of (p2, v2) from an 18-vector quadrotor state, as in Sec. 4.1."""
    H = np.zeros((6, n2))
    H[:, :6] = np.eye(6)
    return H


def _cosh_V(A):
    """Non-quadratic V(x1, x2) = Σ cosh(x1 − A x2) − n1, unique minimizer x1 = A x2."""
    n1 = A.shape[0]

    def fn(x1, x2):
        e = x1 - A @ x2
        return sum(cosh(e[i]) for i in range(n1)) - n1

    return fn


# --------------------------------------------------------------------------------------------
# Lyapunov simulation function (Sec. 4.1)
# --------------------------------------------------------------------------------------------

GAIN_CASES = {
    "scalar_paper": dict(Kp=4.0, Kv=4.0, Q=1.0, dim=3),
    "scalar_2d": dict(Kp=2.5, Kv=1.2, Q=3.0, dim=2),
}


def _matrix_case(seed=3, d=3):
    rng = np.random.default_rng(seed)
    return dict(Kp=_spd(rng, d), Kv=_spd(rng, d), Q=_spd(rng, 2 * d), dim=d)


@pytest.mark.parametrize("case", ["scalar_paper", "scalar_2d", "matrix"])
def test_lyapunov_residual_and_scipy_reference(case):
    c = _matrix_case() if case == "matrix" else GAIN_CASES[case]
    d = c["dim"]
    H = np.hstack([np.eye(2 * d), np.zeros((2 * d, 3))])
    V = LyapunovSimulationFunction(c["Kp"], c["Kv"], c["Q"], H, dim=d)
    Kp = c["Kp"] * np.eye(d) if np.isscalar(c["Kp"]) else c["Kp"]
    Kv = c["Kv"] * np.eye(d) if np.isscalar(c["Kv"]) else c["Kv"]
    Q = c["Q"] * np.eye(2 * d) if np.isscalar(c["Q"]) else c["Q"]
    A = _block_A(Kp, Kv)
    np.testing.assert_array_equal(V.A, A)
    # residual computed here, independently of V.lyapunov_residual
    residual = np.linalg.norm(A.T @ V.P + V.P @ A + Q)
    assert residual < 1e-10
    assert V.lyapunov_residual < 1e-10
    P_ref = scipy.linalg.solve_continuous_lyapunov(A.T, -Q)  # Aᵀ P + P A = −Q
    np.testing.assert_allclose(V.P, P_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(V.P, V.P.T, atol=0)
    assert np.linalg.eigvalsh(V.P).min() > 0  # P ≻ 0 (the paper's "+Q" would give P ≺ 0)


def test_lyapunov_c_V_is_lambda_min_Q_over_lambda_max_P():
    c = _matrix_case(seed=11)
    V = LyapunovSimulationFunction(c["Kp"], c["Kv"], c["Q"], np.eye(6), dim=3)
    P_ref = scipy.linalg.solve_continuous_lyapunov(_block_A(c["Kp"], c["Kv"]).T, -c["Q"])
    c_V = np.linalg.eigvalsh(c["Q"]).min() / np.linalg.eigvalsh(P_ref).max()
    assert V.c_V == pytest.approx(c_V, rel=1e-10)
    s = np.array([0.0, 0.3, 2.0, 17.0])
    np.testing.assert_allclose(V.alpha_V(s), c_V * s, rtol=1e-10)
    # α_V(V) really bounds zᵀQz from below along the error system (V̇ = −zᵀQz ≤ −α_V(V))
    rng = np.random.default_rng(0)
    for _ in range(200):
        z = rng.normal(size=6) * rng.uniform(0.01, 10)
        assert z @ c["Q"] @ z >= V.alpha_V(z @ P_ref @ z) - 1e-12 * (1 + z @ z)


@pytest.mark.parametrize(
    "Kp, Kv",
    [(-1.0, 4.0), (4.0, -0.5), (0.0, 1.0), (np.diag([1.0, -2.0, 3.0]), 2.0 * np.eye(3))],
)
def test_lyapunov_not_hurwitz_raises_naming_eigenvalues(Kp, Kv):
    with pytest.raises(NotHurwitzError, match=r"Hurwitz.*eigenvalues"):
        LyapunovSimulationFunction(Kp, Kv, 1.0, _quad_H(), dim=3)
    # NotHurwitzError is a ValueError (callers catching ValueError still see it)
    with pytest.raises(ValueError):
        LyapunovSimulationFunction(Kp, Kv, 1.0, _quad_H(), dim=3)


def test_lyapunov_not_hurwitz_message_contains_the_unstable_eigenvalue():
    # Kp = −1, Kv = 0 (d = 1): 𝔸 = [[0, 1], [1, 0]] has eigenvalues ±1.
    with pytest.raises(NotHurwitzError, match=r"eigenvalues.*1\.") as info:
        LyapunovSimulationFunction(-1.0, 0.0, 1.0, np.eye(2), dim=1)
    assert "-1" in str(info.value)


def test_lyapunov_value_and_gamma_bound_output():
    rng = np.random.default_rng(1)
    V = LyapunovSimulationFunction(4.0, 4.0, 1.0, _quad_H(), dim=3)
    lam_min_P = np.linalg.eigvalsh(V.P).min()
    for _ in range(300):
        x1 = rng.normal(size=6) * 3
        x2 = rng.normal(size=18) * 3
        z = x2[:6] - x1
        v = float(V.value(x1, x2))
        assert v == pytest.approx(z @ V.P @ z, rel=1e-12)
        np.testing.assert_allclose(V.error(x1, x2), z, atol=1e-15)
        e_p = x2[:3] - x1[:3]  # y2 − y1
        g = float(V.gamma(v))
        assert g == pytest.approx(np.sqrt(v / lam_min_P), rel=1e-12)
        assert np.linalg.norm(e_p) <= g * (1 + 1e-12)
    # pure position errors (e_v = 0), x1 = 0:
    for _ in range(50):
        e_p = rng.normal(size=3)
        x2 = np.concatenate([e_p, np.zeros(15)])
        assert np.linalg.norm(e_p) <= float(V.gamma(V.value(np.zeros(6), x2))) * (1 + 1e-12)


def test_lyapunov_gradients_match_finite_differences():
    rng = np.random.default_rng(2)
    c = _matrix_case(seed=5)
    H = rng.normal(size=(6, 9))
    V = LyapunovSimulationFunction(c["Kp"], c["Kv"], c["Q"], H, dim=3)
    for _ in range(5):
        x1, x2 = rng.normal(size=6), rng.normal(size=9)
        g1, g2 = V.gradients(x1, x2)
        assert g1.shape == (6,) and g2.shape == (9,)
        fd1 = _fd_grad(lambda a, x2=x2: float(V.value(a, x2)), x1)
        fd2 = _fd_grad(lambda b, x1=x1: float(V.value(x1, b)), x2)
        scale = max(1.0, np.max(np.abs(np.concatenate([fd1, fd2]))))
        np.testing.assert_allclose(g1, fd1, rtol=1e-6, atol=1e-6 * scale)
        np.testing.assert_allclose(g2, fd2, rtol=1e-6, atol=1e-6 * scale)
        # hand-derived: ∇x1 V = −2Pz, ∇x2 V = 2HᵀPz
        z = H @ x2 - x1
        np.testing.assert_allclose(g1, -2 * V.P @ z, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g2, 2 * H.T @ V.P @ z, rtol=1e-12, atol=1e-12)


def test_lyapunov_hessians_match_default_finite_difference_hessians():
    """The analytic override agrees with the base-class (autodiff + FD) Hessians."""
    rng = np.random.default_rng(4)
    c = _matrix_case(seed=6)
    H = rng.normal(size=(6, 8))
    V = LyapunovSimulationFunction(c["Kp"], c["Kv"], c["Q"], H, dim=3)
    P = V.P
    U = UserSimulationFunction(
        lambda x1, x2: (H @ x2 - x1) @ P @ (H @ x2 - x1), 6, 8, alpha_V=lambda s: s
    )
    x1, x2 = rng.normal(size=6), rng.normal(size=8)
    H11, H12 = V.hessians(x1, x2)
    U11, U12 = U.hessians(x1, x2)
    np.testing.assert_allclose(H11, 2 * P, rtol=1e-12)
    np.testing.assert_allclose(H12, -2 * P @ H, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(U11, H11, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(U12, H12, rtol=1e-7, atol=1e-7)


# --------------------------------------------------------------------------------------------
# User simulation function (autodiff path)
# --------------------------------------------------------------------------------------------


def test_user_simulation_function_autodiff_gradients():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(3, 4))
    V = UserSimulationFunction(_cosh_V(A), 3, 4, alpha_V=lambda s: np.asarray(s))
    for _ in range(5):
        x1, x2 = rng.normal(size=3), rng.normal(size=4)
        g1, g2 = V.gradients(x1, x2)
        e = x1 - A @ x2
        np.testing.assert_allclose(g1, np.sinh(e), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(g2, -A.T @ np.sinh(e), rtol=1e-12, atol=1e-13)
        fd1 = _fd_grad(lambda a, x2=x2: float(V.value(a, x2)), x1)
        fd2 = _fd_grad(lambda b, x1=x1: float(V.value(x1, b)), x2)
        scale = max(1.0, np.max(np.abs(fd2)))
        np.testing.assert_allclose(g1, fd1, rtol=1e-6, atol=1e-6 * scale)
        np.testing.assert_allclose(g2, fd2, rtol=1e-6, atol=1e-6 * scale)


def test_user_simulation_function_hessians_against_analytic():
    rng = np.random.default_rng(8)
    A = rng.normal(size=(2, 3))
    V = UserSimulationFunction(_cosh_V(A), 2, 3, alpha_V=lambda s: np.asarray(s))
    x1, x2 = rng.normal(size=2), rng.normal(size=3)
    e = x1 - A @ x2
    H11, H12 = V.hessians(x1, x2)
    np.testing.assert_allclose(H11, np.diag(np.cosh(e)), rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(H12, -np.diag(np.cosh(e)) @ A, rtol=1e-8, atol=1e-8)


def test_user_simulation_function_scalar_type_generic_value():
    """fn may use pydrake.math functions; value accepts float arrays."""
    V = UserSimulationFunction(
        lambda x1, x2: sinh(x1[0] - x2[0]) ** 2,
        1,
        1,
        alpha_V=lambda s: 2 * np.asarray(s),
        gamma=lambda s: np.sqrt(s),
    )
    assert float(V.value(np.array([0.7]), np.array([0.2]))) == pytest.approx(np.sinh(0.5) ** 2)
    assert V.alpha_V(1.5) == pytest.approx(3.0)
    assert V.gamma(4.0) == pytest.approx(2.0)


def test_user_simulation_function_without_gamma_raises():
    V = UserSimulationFunction(lambda x1, x2: (x1[0] - x2[0]) ** 2, 1, 1, alpha_V=lambda s: s)
    with pytest.raises(NotImplementedError, match="gamma"):
        V.gamma(1.0)


def test_user_simulation_function_requires_callables():
    with pytest.raises(TypeError, match="callable"):
        UserSimulationFunction(1.0, 1, 1, alpha_V=lambda s: s)
    with pytest.raises(TypeError, match="callable"):
        UserSimulationFunction(lambda a, b: 0.0, 1, 1, alpha_V=2.0)


# --------------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "Q",
    [
        0.0,
        -1.0,
        np.diag([1.0, 1.0, 1.0, 1.0, 1.0, -1e-3]),
        np.diag([1.0, 1.0, 1.0, 0.0, 1.0, 1.0]),
    ],
    ids=["zero", "negative", "indefinite", "singular"],
)
def test_lyapunov_Q_not_positive_definite_raises(Q):
    with pytest.raises(ValueError, match="positive definite"):
        LyapunovSimulationFunction(4.0, 4.0, Q, _quad_H(), dim=3)


def test_lyapunov_Q_shape_and_symmetry_and_H_shape():
    Q = np.eye(6)
    Q[0, 1] = 0.3
    with pytest.raises(ValueError, match="symmetric"):
        LyapunovSimulationFunction(4.0, 4.0, Q, _quad_H(), dim=3)
    with pytest.raises(ValueError, match="6x6"):
        LyapunovSimulationFunction(4.0, 4.0, np.eye(4), _quad_H(), dim=3)
    with pytest.raises(ValueError, match="6 x n2"):
        LyapunovSimulationFunction(4.0, 4.0, 1.0, np.zeros((4, 18)), dim=3)
    with pytest.raises(ValueError, match="square"):
        LyapunovSimulationFunction(np.eye(3), np.eye(2), 1.0, _quad_H(), dim=3)


def test_user_simulation_function_gradients_wrong_length():
    V = UserSimulationFunction(lambda x1, x2: (x1[0] - x2[0]) ** 2, 2, 3, alpha_V=lambda s: s)
    with pytest.raises(ValueError, match="length 2"):
        V.gradients(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="length 3"):
        V.gradients(np.zeros(2), np.zeros(4))


@pytest.mark.parametrize("n1", [1, 5, 7])
def test_lyapunov_value_and_gradients_reject_wrong_x1_length(n1):
    # BUG (simulation.py:194-213, LyapunovSimulationFunction.error/value/gradients): the
    # vectors are not validated. With len(x1) == 1 numpy broadcasting silently returns a
    # wrong V (and gradients) instead of raising; other lengths raise numpy's broadcast
    # error, which does not name the expected length. Fix: in ``error`` use
    # ``as_vector(x1, self.num_x1, "x1")`` and ``as_vector(x2, self.num_x2, "x2")``.
    V = LyapunovSimulationFunction(4.0, 4.0, 1.0, _quad_H(), dim=3)
    x2 = np.arange(18.0)
    with pytest.raises(ValueError, match="length 6"):
        V.value(np.ones(n1), x2)
    with pytest.raises(ValueError, match="length 6"):
        V.gradients(np.ones(n1), x2)
