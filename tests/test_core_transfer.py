"""Tests of ``tcbf_drake.core.transfer`` and ``core.instances``: the transferred barrier b2
(eq. 9), its gradient, the mismatch δ (Definition 4), the decay inequality (Definition 2) and
the tCBF-QP rows (eq. 14), for the paper's pair (Sec. 4) and the unicycle pair.

Independent references: vector fields written here from the paper's equations, time
derivatives of b2 by central differences along those vector fields, gradients by central
differences of ``b2``, and hand-derived A, b.
"""

import numpy as np
import pytest
from pydrake.math import cosh, sin

from tcbf_drake.core import (
    ClosedFormWitnessMap,
    NumericalWitnessMap,
    Prop1Margin,
    SphereDistanceCBF,
    TransferredBarrier,
    UserSimulationFunction,
    single_integrator,
)
from tcbf_drake.core.instances import TransferGains, paper_instance, unicycle_instance
from tcbf_drake.quadrotor import QuadrotorState, load_vehicle
from tcbf_drake.quadrotor.state import project_to_so3

CENTERS3 = np.array([[2.0, 0.0, 1.0], [-1.0, 2.0, 0.5], [0.0, -2.0, -1.0]])
RADII3 = np.array([0.5, 0.7, 0.4])
CENTERS2 = np.array([[2.0, 0.0], [-1.0, 1.5], [0.5, -2.0]])
RADII2 = np.array([0.5, 0.6, 0.3])
E3 = np.array([0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------------
# fixtures and independent helpers
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def params():
    return load_vehicle()


@pytest.fixture(scope="module")
def paper(params):
    return paper_instance(params, CENTERS3, RADII3)


@pytest.fixture(scope="module")
def unicycle():
    return unicycle_instance(CENTERS2, RADII2, lookahead=0.2, k_track=2.0, k_b=1.0)


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _quad_f(x, u, params):
    """Quadrotor of Sec. 4, written independently (R stored row-major)."""
    m, g, J = params.mass, params.gravity, params.J
    v, R, w = x[3:6], x[6:15].reshape(3, 3), x[15:18]
    return np.concatenate(
        [
            v,
            -g * E3 + u[0] / m * R @ E3,
            (R @ _hat(w)).reshape(9),
            np.linalg.solve(J, u[1:] - np.cross(w, J @ w)),
        ]
    )


def _unicycle_f(x, u):
    return np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])


def _random_quad_state(rng, pos=3.0):
    return QuadrotorState.pack(
        rng.uniform(-pos, pos, 3),
        rng.normal(size=3),
        project_to_so3(rng.normal(size=(3, 3))),
        rng.normal(size=3),
    )


def _random_quad_input(rng, params):
    return np.concatenate(
        [[rng.uniform(0, 2 * params.mass * params.gravity)], rng.normal(size=3) * 0.02]
    )


def _fd_jac(fn, x, h=1e-5):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h * max(1.0, abs(x[k]))
        cols.append((np.asarray(fn(x + e)) - np.asarray(fn(x - e))) / (2 * e[k]))
    return np.column_stack(cols)


def _ddt(fn, x, xdot, dt=1e-6):
    """d/dt fn(x(t)) at t = 0 along ẋ = xdot, central differences."""
    return (np.asarray(fn(x + dt * xdot)) - np.asarray(fn(x - dt * xdot))) / (2 * dt)


def _assert_close(a, b, rel=1e-6):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    np.testing.assert_allclose(a, b, rtol=rel, atol=rel * max(1.0, np.abs(b).max()))


# --------------------------------------------------------------------------------------------
# paper instance (Sec. 4)
# --------------------------------------------------------------------------------------------


def test_paper_instance_structure(paper, params):
    gains = TransferGains()
    assert paper.num_constraints == 3
    assert paper.V.num_x1 == 6 and paper.V.num_x2 == 18
    # φ of Sec. 4.2: η (s/s0)^λ with λ = k_b2 λmax(P)/λmin(Q)
    P = paper.V.P
    lam = gains.k_b2 * np.linalg.eigvalsh(P).max() / 1.0
    assert paper.phi.lam == pytest.approx(lam, rel=1e-10)
    s = np.array([0.3, 1.0, 4.0])
    np.testing.assert_allclose(paper.phi(s), gains.eta * (s / gains.s0) ** lam, rtol=1e-12)


def test_paper_mismatch_is_zero(paper, params):
    """Definition 4 / Sec. 4.1: δ ≡ 0, on 100 random states (R ∈ SO(3)) and inputs."""
    rng = np.random.default_rng(0)
    for _ in range(100):
        x2, u2 = _random_quad_state(rng), _random_quad_input(rng, params)
        d = paper.mismatch(x2, u2)
        assert d.shape == (6,)
        scale = max(1.0, np.abs(_quad_f(x2, u2, params)).max())
        assert np.max(np.abs(d)) <= 1e-12 * scale
        # independent: DΠ f2 = (v2, v̇2) and f1(Π, F) = (v2, F) with F at zero error
        F = paper.interface(x2[:6], x2, u2)
        np.testing.assert_allclose(
            F, u2[0] / params.mass * x2[[8, 11, 14]] - params.gravity * E3, rtol=1e-13, atol=1e-13
        )


def test_paper_decay_inequality_holds(paper, params):
    """Definition 2, eq. (2): ∇x1V·f1(x1, F) + ∇x2V·f2 ≤ −α_V(V), on random (x1, x2, u2)."""
    rng = np.random.default_rng(1)
    V = paper.V
    worst = np.inf
    for _ in range(200):
        x2, u2 = _random_quad_state(rng), _random_quad_input(rng, params)
        x1 = x2[:6] + rng.normal(size=6) * rng.uniform(0.01, 3.0)
        dm = paper.decay_margin(x1, x2, u2)
        assert dm >= -1e-9
        # independent: V̇ = −zᵀQz along the error dynamics, so the margin is zᵀQz − c_V zᵀPz
        z = x2[:6] - x1
        assert dm == pytest.approx(z @ z - V.c_V * z @ V.P @ z, rel=1e-8, abs=1e-9)
        worst = min(worst, dm)
    assert worst < 0.5  # the bound is not vacuous: some samples come close to equality


def test_paper_wrong_interface_breaks_mismatch_and_decay(paper, params):
    """Flip the sign of the gravity compensation in F: δ ≠ 0 and eq. (2) fails somewhere."""
    m, g, Kp, Kv = params.mass, params.gravity, paper.V.Kp, paper.V.Kv

    def wrong_F(x1, x2, u2):
        e_p, e_v = x2[:3] - x1[:3], x2[3:6] - x1[3:]
        return (u2[0] / m) * x2[[8, 11, 14]] + g * E3 + Kp @ e_p + Kv @ e_v

    bad = TransferredBarrier(
        paper.sigma1, paper.sigma2, paper.V, paper.witness, wrong_F, paper.barrier, paper.phi
    )
    rng = np.random.default_rng(2)
    x2, u2 = _random_quad_state(rng), _random_quad_input(rng, params)
    np.testing.assert_allclose(bad.mismatch(x2, u2), np.r_[0, 0, 0, 0, 0, -2 * g], atol=1e-12)
    margins = []
    for _ in range(100):
        x2, u2 = _random_quad_state(rng), _random_quad_input(rng, params)
        x1 = x2[:6] + rng.normal(size=6) * 0.1
        margins.append(bad.decay_margin(x1, x2, u2))
    assert min(margins) < -1e-3


def test_paper_b2_and_gradient(paper):
    rng = np.random.default_rng(3)
    k1 = TransferGains().k_b1
    for _ in range(10):
        x2 = _random_quad_state(rng)
        p, v = x2[:3], x2[3:6]
        d = p - CENTERS3
        b1 = 2 * d @ v + k1 * (np.sum(d * d, axis=1) - RADII3**2)
        # V(Π(x2), x2) = 0 and φ(0) = 0, so b2 = b1(p2, v2)
        _assert_close(paper.value(x2), b1, rel=1e-12)
        G = paper.gradient(x2)
        assert G.shape == (3, 18)
        _assert_close(G, _fd_jac(paper.value, x2))
        _assert_close(G[:, :3], 2 * v + 2 * k1 * d, rel=1e-12)
        _assert_close(G[:, 3:6], 2 * d, rel=1e-12)
        assert np.all(G[:, 6:] == 0)


def test_vectorized_values_equal_the_generic_loop(paper, unicycle):
    """``values(X)`` (the paper instance's closed form, vectorized) equals one ``value`` per
    state, and the generic loop serves any other instance (the unicycle)."""
    rng = np.random.default_rng(11)
    X = np.array([_random_quad_state(rng) for _ in range(50)])
    loop = np.array([paper.value(x) for x in X])
    np.testing.assert_allclose(paper.values(X), loop, rtol=1e-13, atol=1e-12)
    Xu = rng.normal(size=(20, 3))
    np.testing.assert_allclose(unicycle.values(Xu), np.array([unicycle.value(x) for x in Xu]))
    with pytest.raises(ValueError, match=r"shape \(S, 18\)"):
        paper.values(X[:, :17])
    with pytest.raises(ValueError, match=r"shape \(S, 3\)"):
        unicycle.values(Xu[:, :2])


def test_paper_qp_rows_lie_derivative(paper, params):
    """A u − (b + α_e(b2) − r(V̄)) equals the numerical d/dt b2 along the quadrotor."""
    gains = TransferGains()
    rng = np.random.default_rng(4)
    for _ in range(10):
        x2 = _random_quad_state(rng)
        A, b, ev = paper.qp_rows(x2)
        assert A.shape == (3, 4) and b.shape == (3,)
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        b2 = paper.value(x2)
        _assert_close(ev.b2, b2, rel=1e-12)
        for _ in range(3):
            u2 = _random_quad_input(rng, params)
            lhs = A @ u2 - (b + gains.k_b2 * b2 - 0.0)
            _assert_close(lhs, _ddt(paper.value, x2, _quad_f(x2, u2, params)))
        # hand-derived rows: only the thrust enters, through ∇_v b1 · R e3/m
        d = x2[:3] - CENTERS3
        v = x2[3:6]
        _assert_close(A[:, 0], 2 * d @ x2[[8, 11, 14]] / params.mass, rel=1e-12)
        assert np.all(A[:, 1:] == 0)
        b_ref = -gains.k_b2 * b2 - (2 * v + 2 * gains.k_b1 * d) @ v + 2 * params.gravity * d[:, 2]
        _assert_close(b, b_ref, rel=1e-12)


# --------------------------------------------------------------------------------------------
# unicycle instance
# --------------------------------------------------------------------------------------------


def test_unicycle_mismatch_is_zero(unicycle):
    rng = np.random.default_rng(5)
    for _ in range(100):
        x2, u2 = rng.uniform(-3, 3, 3), rng.normal(size=2) * 2
        d = unicycle.mismatch(x2, u2)
        assert d.shape == (2,)
        assert np.max(np.abs(d)) <= 1e-12
    # independent: Jq u2 = q̇ computed by differencing q along the unicycle
    x2, u2 = np.array([0.3, -0.2, 0.9]), np.array([1.1, -0.7])
    qdot = _ddt(unicycle.witness, x2, _unicycle_f(x2, u2))
    _assert_close(unicycle.interface(unicycle.witness(x2), x2, u2), qdot)


def test_unicycle_decay_inequality_holds(unicycle):
    rng = np.random.default_rng(6)
    k = 2.0
    for _ in range(200):
        x2, u2 = rng.uniform(-3, 3, 3), rng.normal(size=2) * 2
        x1 = rng.uniform(-3, 3, 2)
        dm = unicycle.decay_margin(x1, x2, u2)
        assert dm >= -1e-9
        # V̇ = −2kV exactly for this interface: the inequality holds with equality
        V = float(unicycle.V.value(x1, x2))
        assert abs(dm) <= 1e-9 * max(1.0, V)
        # independent V̇ by differencing V along (F, f2)
        u1 = unicycle.interface(x1, x2, u2)
        z = np.concatenate([x1, x2])
        Vdot = _ddt(
            lambda z: float(unicycle.V.value(z[:2], z[2:])),
            z,
            np.concatenate([u1, _unicycle_f(x2, u2)]),
        )
        assert Vdot == pytest.approx(-2 * k * V, rel=1e-6, abs=1e-6)


def test_unicycle_wrong_interface_breaks_decay(unicycle):
    """Without the Jq u2 feed-forward the decay inequality fails."""
    k = 2.0
    q = unicycle.witness

    def wrong_F(x1, x2, u2):
        return -k * (np.asarray(x1) - q(x2))

    bad = TransferredBarrier(
        unicycle.sigma1,
        unicycle.sigma2,
        unicycle.V,
        unicycle.witness,
        wrong_F,
        unicycle.barrier,
        unicycle.phi,
    )
    rng = np.random.default_rng(7)
    x2, u2 = rng.uniform(-3, 3, 3), np.array([1.0, 0.5])
    assert np.max(np.abs(bad.mismatch(x2, u2))) > 0.5
    margins = [
        bad.decay_margin(rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 3), rng.normal(size=2) * 2)
        for _ in range(100)
    ]
    assert min(margins) < -1e-3


def test_unicycle_b2_gradient(unicycle):
    rng = np.random.default_rng(8)
    for _ in range(10):
        x2 = rng.uniform(-3, 3, 3)
        G = unicycle.gradient(x2)
        assert G.shape == (3, 3)
        _assert_close(G, _fd_jac(unicycle.value, x2))
        q = x2[:2] + 0.2 * np.array([np.cos(x2[2]), np.sin(x2[2])])
        _assert_close(
            unicycle.value(x2), np.sum((q - CENTERS2) ** 2, axis=1) - RADII2**2, rel=1e-12
        )


def test_unicycle_qp_rows(unicycle):
    rng = np.random.default_rng(9)
    k_b = 1.0
    for _ in range(10):
        x2 = rng.uniform(-3, 3, 3)
        A, b, ev = unicycle.qp_rows(x2)
        assert A.shape == (3, 2) and b.shape == (3,)
        assert np.all(np.isfinite(A)) and np.all(np.isfinite(b))
        assert np.all(np.linalg.norm(A, axis=1) > 1e-6)
        b2 = unicycle.value(x2)
        for _ in range(3):
            u2 = rng.normal(size=2) * 2
            lhs = A @ u2 - (b + k_b * b2 - 0.0)
            _assert_close(lhs, _ddt(unicycle.value, x2, _unicycle_f(x2, u2)))
        # hand-derived: A_i = 2(q − c_i)ᵀ Jq, b = −k_b b2 (no drift)
        th = x2[2]
        q = x2[:2] + 0.2 * np.array([np.cos(th), np.sin(th)])
        Jq = np.array([[np.cos(th), -0.2 * np.sin(th)], [np.sin(th), 0.2 * np.cos(th)]])
        _assert_close(A, 2 * (q - CENTERS2) @ Jq, rel=1e-12)
        _assert_close(b, -k_b * b2, rel=1e-12)


def test_unicycle_qp_row_sign_driving_at_obstacle():
    """Driving straight (+x) at an obstacle ahead: A u ≥ b admits slow approach and reversing,
    rejects approaching faster than the CBF allows (v ≤ α(b2)/(2‖q − c‖))."""
    tb = unicycle_instance([[2.0, 0.0]], [0.5], lookahead=0.2, k_b=1.0)
    x2 = np.zeros(3)
    A, b, _ = tb.qp_rows(x2)
    b2 = 1.8**2 - 0.5**2  # q = (0.2, 0)
    assert tb.value(x2)[0] == pytest.approx(b2)
    v_max = b2 / (2 * 1.8)
    np.testing.assert_allclose(A, [[-3.6, 0.0]], atol=1e-12)
    for v, ok in (
        (-1.0, True),
        (0.0, True),
        (0.9 * v_max, True),
        (1.1 * v_max, False),
        (3.0, False),
    ):
        u = np.array([v, 0.0])
        assert bool(A @ u >= b) == ok, v
        # consistent with the direct derivative: ḃ2 ≥ −α(b2) ⇔ row satisfied
        bdot = _ddt(tb.value, x2, _unicycle_f(x2, u))[0]
        assert bool(bdot >= -1.0 * b2) == ok
    # turning in place changes the look-ahead point sideways only: ḃ2 = 0 at θ = 0
    assert (A @ np.array([0.0, 1.0]))[0] == pytest.approx(0.0, abs=1e-12)


def test_unicycle_output_bound_holds(unicycle):
    rng = np.random.default_rng(10)
    for _ in range(100):
        x1, x2 = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 3)
        V = float(unicycle.V.value(x1, x2))
        y1, y2 = unicycle.sigma1.g(x1), unicycle.sigma2.g(x2)
        assert np.linalg.norm(y1 - y2) <= float(unicycle.V.gamma(V)) + 1e-12


def test_unicycle_gamma_is_class_K(unicycle):
    # Definition 2 requires γ ∈ K∞ (γ(0) = 0): the unicycle's output is its look-ahead point
    # y2 = q(x2), so V = 0 means y1 = y2 and γ(s) = √s.
    assert float(unicycle.V.gamma(0.0)) == 0.0
    rng = np.random.default_rng(3)
    for _ in range(20):
        x1, x2 = rng.normal(size=2), rng.normal(size=3)
        gap = np.linalg.norm(unicycle.sigma1.g(x1) - unicycle.sigma2.g(x2))
        assert gap <= float(unicycle.V.gamma(float(unicycle.V.value(x1, x2)))) + 1e-12


# --------------------------------------------------------------------------------------------
# generic transfer: V̄ ≠ 0, non-optimal witness, residual r
# --------------------------------------------------------------------------------------------

A23 = np.array([[1.0, -0.5, 0.3], [0.2, 0.8, -0.6]])
C_OBS = np.array([[3.0, 1.0], [-2.0, 2.5]])
R_OBS = np.array([0.5, 0.8])


def _cosh_V_offset():
    """V = Σ cosh(x1 − A x2) − 2 + ½‖x2‖²: Π = A x2 and V̄ = ½‖x2‖² ≠ 0."""

    def fn(x1, x2):
        e = x1 - A23 @ x2
        return cosh(e[0]) + cosh(e[1]) - 2 + 0.5 * (x2 @ x2)

    return UserSimulationFunction(fn, 2, 3, alpha_V=lambda s: 1.5 * np.asarray(s))


def _generic(witness=None, r=None, phi=None):
    V = _cosh_V_offset()
    w = witness if witness is not None else NumericalWitnessMap(V, np.zeros(2), tol=1e-12)
    phi = phi if phi is not None else Prop1Margin(c_b=1.0, c_V=0.8, eta=0.2, s0=1.0)
    return TransferredBarrier(
        single_integrator(2),
        single_integrator(3),
        V,
        w,
        lambda x1, x2, u2: A23 @ np.asarray(u2),
        SphereDistanceCBF(C_OBS, R_OBS, 0.7),
        phi,
        r=r,
    )


def test_generic_gradient_with_nonzero_V_bar():
    tb = _generic()
    phi = tb.phi
    rng = np.random.default_rng(11)
    for _ in range(5):
        x2 = rng.uniform(-1, 1, 3)
        x2 *= 0.8 / np.linalg.norm(x2)  # V̄ = 0.32: away from 0 and from s0
        ev = tb.evaluate(x2)
        assert ev.V_bar == pytest.approx(0.5 * x2 @ x2, rel=1e-10)
        x1 = A23 @ x2
        b1 = np.sum((x1 - C_OBS) ** 2, axis=1) - R_OBS**2
        _assert_close(tb.value(x2), b1 - phi(0.5 * x2 @ x2), rel=1e-9)
        ref = 2 * (x1 - C_OBS) @ A23 - phi.derivative(0.5 * x2 @ x2) * x2[None, :]
        _assert_close(ev.grad_b2, ref, rel=1e-6)
        _assert_close(ev.grad_b2, _fd_jac(tb.value, x2, h=1e-4), rel=1e-6)


def test_generic_gradient_with_non_optimal_witness():
    """Π not the argmin (∇x1V ≠ 0): ∇b2 must keep the DΠᵀ∇x1V term (Lemma 1 proof)."""

    def pi(x2):
        return A23 @ x2 + 0.1 * np.array([sin(x2[0]), sin(x2[1])])

    tb = _generic(witness=ClosedFormWitnessMap(pi, 2, 3))
    rng = np.random.default_rng(12)
    for _ in range(5):
        x2 = rng.uniform(-1, 1, 3)
        x2 *= 0.8 / np.linalg.norm(x2)
        ev = tb.evaluate(x2)
        assert np.max(np.abs(ev.grad_x1_V)) > 1e-3
        _assert_close(ev.grad_b2, _fd_jac(tb.value, x2, h=1e-6), rel=1e-6)


def test_generic_qp_rows_with_residual():
    """The row encodes ḃ2 ≥ −α_e(b2) + r(V̄): check the r sign against d/dt b2."""
    tb = _generic(r=lambda s: 0.3 * np.asarray(s))
    rng = np.random.default_rng(13)
    for _ in range(4):
        x2 = rng.uniform(-1, 1, 3)
        A, b, ev = tb.qp_rows(x2)
        assert A.shape == (2, 3)
        b2 = tb.value(x2)
        for _ in range(2):
            u2 = rng.normal(size=3)
            lhs = A @ u2 - (b + 0.7 * b2 - 0.3 * ev.V_bar)
            _assert_close(lhs, _ddt(tb.value, x2, u2, dt=1e-5))


# --------------------------------------------------------------------------------------------
# known numerical hazards
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("k_track", [2.0, 5.0, 10.0])
def test_numerical_witness_gradient_with_infinite_phi_slope_at_zero(k_track):
    # BUG (transfer.py:101 and :108, TransferredBarrier.evaluate): with λ = c_b/c_V < 1,
    # φ'(V̄) → ∞ as V̄ → 0. On the unicycle's witness graph V̄ = 0 exactly, but a
    # NumericalWitnessMap leaves V̄ ~ 1e-25 and ∇V ~ 1e-13, so the exact-zero guard
    # ``if not np.any(gV)`` does not trigger and φ'(V̄)·(DΠᵀ∇x1V + ∇x2V) (~1e17 × 1e-20)
    # pollutes ∇b2: errors 6e-7, 1e-3, 1e-2 for λ = 0.25, 0.1, 0.05 (k_track = 2, 5, 10).
    # Fix: treat V̄ at round-off level as 0, e.g. ``if V_bar <= 1e-14 * (1 + ‖x2‖²) or not
    # np.any(gV): dphi_gV = 0`` (or evaluate φ' at max(V̄, s_floor)).
    tb = unicycle_instance(CENTERS2, RADII2, k_track=k_track)
    assert tb.phi.lam < 1
    num = NumericalWitnessMap(tb.V, lambda x2: np.asarray(x2)[:2])
    tb_num = TransferredBarrier(tb.sigma1, tb.sigma2, tb.V, num, tb.interface, tb.barrier, tb.phi)
    rng = np.random.default_rng(14)
    for _ in range(10):
        x2 = rng.uniform(-1, 1, 3)
        _assert_close(tb_num.gradient(x2), tb.gradient(x2), rel=1e-6)


def test_round_off_negative_V_bar_is_accepted():
    # BUG (transfer.py:98-101 and :119, TransferredBarrier.evaluate/value): V ≥ 0 by
    # Definition 2, but a user V that is non-negative mathematically can round to −4e-16 at
    # its minimizer, e.g. V = x1ᵀx1 − 2x1ᵀx2 + x2ᵀx2 = ‖x1 − x2‖². φ(V̄) then raises
    # "margin: s must be finite and >= 0" and b2 cannot be evaluated. Fix: clamp
    # ``V_bar = max(float(V(...)), 0.0)`` in evaluate() and value() (optionally raising only
    # for V̄ < −tol).
    V = UserSimulationFunction(
        lambda x1, x2: x1 @ x1 - 2 * x1 @ x2 + x2 @ x2, 2, 2, alpha_V=lambda s: 2 * np.asarray(s)
    )
    tb = TransferredBarrier(
        single_integrator(2),
        single_integrator(2),
        V,
        NumericalWitnessMap(V, np.zeros(2)),
        lambda x1, x2, u2: u2,
        SphereDistanceCBF([[5.0, 5.0]], [1.0], 1.0),
        Prop1Margin(1.0, 2.0, 0.1, 1.0),
    )
    rng = np.random.default_rng(1)
    for _ in range(20):
        x2 = rng.uniform(-3, 3, 2)
        np.testing.assert_allclose(tb.value(x2), [np.sum((x2 - 5.0) ** 2) - 1.0], rtol=1e-9)


# --------------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------------


def test_transfer_wrong_lengths_raise(paper, unicycle):
    x2 = QuadrotorState.hover()
    for fn in (paper.value, paper.gradient, paper.evaluate, paper.qp_rows):
        with pytest.raises(ValueError, match="length 18"):
            fn(np.zeros(17))
    with pytest.raises(ValueError, match="length 18"):
        paper.mismatch(np.zeros(19), np.zeros(4))
    with pytest.raises(ValueError, match="length 4"):
        paper.mismatch(x2, np.zeros(3))
    with pytest.raises(ValueError, match="length 3"):
        unicycle.value(np.zeros(2))


def test_mismatch_and_decay_margin_validate_lengths(paper, unicycle):
    # BUG (transfer.py:129 and :132-135, TransferredBarrier.mismatch/decay_margin): u2 (and in
    # decay_margin x1, x2) reach the user interface F unvalidated, so a wrong length fails
    # inside F with numpy's "matmul: ... mismatch" / "operands could not be broadcast" (no
    # expected length) -- or is silently accepted if F tolerates it. Fix: at the top of both,
    # ``u2 = as_vector(u2, self.sigma2.num_inputs, "u2")`` and, in decay_margin,
    # ``x1 = as_vector(x1, self.sigma1.num_states, "x1")``,
    # ``x2 = as_vector(x2, self.sigma2.num_states, "x2")``.
    with pytest.raises(ValueError, match="length 2"):
        unicycle.mismatch(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="length 6"):
        paper.decay_margin(np.zeros(5), QuadrotorState.hover(), np.zeros(4))


def test_instance_bad_arguments(params):
    with pytest.raises(ValueError, match="radii must be > 0"):
        paper_instance(params, CENTERS3, [0.5, 0.0, 0.4])
    with pytest.raises(ValueError, match="radii must be > 0"):
        unicycle_instance(CENTERS2, [0.5, -0.1, 0.3])
    with pytest.raises(ValueError, match="positive definite"):
        paper_instance(params, CENTERS3, RADII3, gains=TransferGains(Q=-1.0))
    with pytest.raises(ValueError, match="Hurwitz"):
        paper_instance(params, CENTERS3, RADII3, gains=TransferGains(Kp=-1.0))
    with pytest.raises(ValueError, match="lookahead"):
        unicycle_instance(CENTERS2, RADII2, lookahead=0.0)
    with pytest.raises(ValueError, match="k_track"):
        unicycle_instance(CENTERS2, RADII2, k_track=-1.0)


def test_transferred_barrier_dimension_checks(unicycle):
    u = unicycle
    with pytest.raises(ValueError, match="R\\^2 x R\\^3"):
        TransferredBarrier(
            single_integrator(3), u.sigma2, u.V, u.witness, u.interface, u.barrier, u.phi
        )
    with pytest.raises(ValueError, match="witness"):
        TransferredBarrier(
            u.sigma1,
            u.sigma2,
            u.V,
            ClosedFormWitnessMap(lambda x: x, 2, 2),
            u.interface,
            u.barrier,
            u.phi,
        )
    with pytest.raises(ValueError, match="barrier expects x1 of length 3"):
        TransferredBarrier(
            u.sigma1,
            u.sigma2,
            u.V,
            u.witness,
            u.interface,
            SphereDistanceCBF([[0.0, 0.0, 0.0]], [1.0], 1.0),
            u.phi,
        )
