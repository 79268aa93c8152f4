"""The backstepped barrier (tcbf_drake.core.backstep): its rows against central differences of
``b3`` along the plant's own ``EvalTimeDerivatives``, validity by construction at ``ξ = k`` and
at ``Ω⊥ = Ω_s``, the smooth safe law against the abstract CBF condition, the tick correction
against a simulated zero-order-hold tick, and bad input."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from scipy.spatial.transform import Rotation

from tcbf_drake.core.backstep import BackstepBarrier, BackstepGains, smooth_min_norm
from tcbf_drake.quadrotor.params import mixer_matrix
from tcbf_drake.quadrotor.plant import QuadrotorPlant
from tcbf_drake.scenario import load_scenario

E3 = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def setup():
    sc = load_scenario("forest_demo")
    params = sc.vehicle_params()
    bar = BackstepBarrier(
        sc.centers,
        sc.inflated_radii(params),
        sc.gains.k_b1,
        sc.gains.k_b2,
        params.mass,
        params.gravity,
        params.J,
    )
    return sc, params, bar


def random_extended(rng, sc, params, n=1):
    out = []
    for _ in range(n):
        p = sc.centers[rng.integers(len(sc.centers))] + rng.normal(size=3)
        v = rng.normal(size=3)
        R = Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix()
        W = rng.normal(size=3)
        f = rng.uniform(0.5, 1.5) * params.mass * params.gravity
        out.append(np.concatenate([p, v, R.reshape(9), W, [f]]))
    return np.array(out)


def test_smooth_min_norm_meets_the_row_and_tends_to_the_qp_law():
    rng = np.random.default_rng(0)
    psi = rng.normal(scale=3.0, size=1000)
    q = rng.uniform(0.1, 5.0, size=1000)
    s = smooth_min_norm(psi, q, 0.5)
    assert np.all(psi + q * s >= np.maximum(0.0, -psi) + psi - 1e-12)
    assert np.all(psi + q * s > 0)
    # σ → 0: the QP's argmin max(0, −ψ)/q
    np.testing.assert_allclose(smooth_min_norm(psi, q, 1e-14), np.maximum(0, -psi) / q, atol=1e-6)


def test_safe_law_meets_the_abstract_cbf_condition(setup):
    """``L_f b1 + L_g b1 k ≥ −k2 b1`` at every sampled (p, v), every obstacle, for
    ``k = safe_law`` (computed here from ``b1``'s closed form), and ``b2 = b1 − ε²/(2μ)`` with
    ``ε = n·(ξ − k)``."""
    sc, params, bar = setup
    rng = np.random.default_rng(1)
    for x in random_extended(rng, sc, params, 300):
        p, v = x[0:3], x[3:6]
        k = bar.safe_law(p, v)
        d = p - bar.centers
        b1 = 2 * d @ v + bar.k1 * (np.einsum("nk,nk->n", d, d) - bar.radii**2)
        lhs = 2 * v @ v + 2 * bar.k1 * d @ v + 2 * np.einsum("nk,nk->n", d, k) + bar.k2 * b1
        assert lhs.min() > 0
        lay = bar.layers(x)
        np.testing.assert_allclose(lay["b1"], b1, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lay["safe_accel"], k, rtol=1e-12, atol=1e-12)
        xi = (x[18] / params.mass) * x[6:15].reshape(3, 3)[:, 2] - params.gravity * E3
        n = d / np.linalg.norm(d, axis=1)[:, None]
        eps = np.einsum("nk,nk->n", n, xi - k)
        np.testing.assert_allclose(lay["accel_error"], eps, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(lay["b2"], b1 - eps**2 / (2 * bar.gains.mu), rtol=1e-10)


def test_rows_along_the_plant_derivatives(setup):
    """``A u − b = ḃ3 + γ b3``, ``ḃ3`` by central differences along the plant's
    ``EvalTimeDerivatives`` (with ``ḟ`` the extension's input)."""
    sc, params, bar = setup
    plant = QuadrotorPlant(params)
    ctx = plant.CreateDefaultContext()
    Mx = mixer_matrix(params)
    rng = np.random.default_rng(2)
    for x in random_extended(rng, sc, params, 25):
        w2 = rng.uniform(0.3, 0.7, 4) * params.omega2_max
        f, M = (Mx @ w2)[0], (Mx @ w2)[1:]
        x = x.copy()
        x[18] = f
        fdot = rng.normal(scale=3.0)
        ctx.SetContinuousState(x[:18])
        plant.get_rotor_speeds_squared_input_port().FixValue(ctx, w2)
        xdot = np.concatenate([plant.EvalTimeDerivatives(ctx).CopyToVector(), [fdot]])
        A, b, b3 = bar.rows(x)
        h = 1e-6
        fd = (bar.b3(x + h * xdot) - bar.b3(x - h * xdot)) / (2 * h)
        lhs = A @ np.concatenate([[fdot], M]) - b
        np.testing.assert_allclose(lhs, fd + bar.alpha(b3), rtol=1e-6, atol=1e-6)


def test_valid_by_construction_where_the_moments_lose_authority(setup):
    """At ``Ω⊥ = Ω_s`` the moments drop out of the row (``c_M = 0``) and ``ḟ = ḟ_s`` meets it:
    Definition 1 holds there for unbounded inputs; elsewhere ``c_M ≠ 0``."""
    sc, params, bar = setup
    rng = np.random.default_rng(3)
    for x in random_extended(rng, sc, params, 200):
        lay = bar.layers(x)
        i = int(rng.integers(bar.num_rows))
        x = x.copy()
        x[15:17] = lay["omega_s"][i]
        A, b, b3 = bar.rows(x)
        assert np.linalg.norm(A[i, 1:]) < 1e-9
        u = np.array([bar.layers(x)["fdot_s"][i], *rng.normal(size=3)])
        assert A[i] @ u - b[i] >= -1e-9
        assert abs(b3[i] - bar.layers(x)["b2"][i]) < 1e-12
        x[15] += 0.1
        assert np.linalg.norm(bar.rows(x)[0][i, 1:]) > 0


def test_layer_one_law_is_bounded_where_the_acceleration_matches_the_safe_law(setup):
    """At ``ξ = k`` (choose ``R e3`` and ``f`` to realise ``k``), ``ε = 0``, ``b2 = b1`` and the
    safe rate ``Ω_s`` stays finite (the layer-1 residual ``ψ1 > 0``, module docstring)."""
    sc, params, bar = setup
    rng = np.random.default_rng(4)
    checked = 0
    for x in random_extended(rng, sc, params, 100):
        i = int(rng.integers(bar.num_rows))
        k = bar.safe_law(x[0:3], x[3:6])[i]
        thrust = params.mass * (k + params.gravity * E3)
        if bar.layers(x)["b1"][i] < 0:
            continue
        rot, _ = Rotation.align_vectors([thrust / np.linalg.norm(thrust)], [E3])
        x = x.copy()
        x[6:15] = rot.as_matrix().reshape(9)
        x[18] = np.linalg.norm(thrust)
        lay = bar.layers(x)
        assert abs(lay["accel_error"][i]) < 1e-9
        assert abs(lay["b2"][i] - lay["b1"][i]) < 1e-12
        assert np.all(np.isfinite(lay["omega_s"][i])) and np.abs(lay["omega_s"][i]).max() < 1e3
        checked += 1
    assert checked > 20


def test_tick_correction_against_a_simulated_tick(setup):
    """Over one 2 ms zero-order-hold tick, the part of ``Δb3/Δt`` that is quadratic in the
    moments: the second difference over ``u0 ± δ`` (``δ`` in ``M``; the drift and every term
    linear in ``δ`` cancel) of the simulated ticks equals that of ``g(u2)``
    (``−Δt ‖E δ‖²/ν``), while the first-order row's second difference is 0; ``∇g`` matches
    finite differences."""
    sc, params, bar = setup
    plant = QuadrotorPlant(params)
    ctx = plant.CreateDefaultContext()
    Minv = np.linalg.inv(mixer_matrix(params))
    dt = 0.002
    rng = np.random.default_rng(5)

    def tick(x, u2):
        ctx.SetTime(0.0)
        ctx.SetContinuousState(x[:18])
        plant.get_rotor_speeds_squared_input_port().FixValue(ctx, Minv @ u2)
        sim = Simulator(plant, ctx)
        sim.get_mutable_integrator().set_target_accuracy(1e-12)
        sim.AdvanceTo(dt)
        return bar.b3(np.concatenate([ctx.get_continuous_state_vector().CopyToVector(), [u2[0]]]))

    for x in random_extended(rng, sc, params, 10):
        f_prev = x[18]
        A, b, b3, corr = bar.filter_rows(x[:18], f_prev, dt, with_correction=True)
        u0 = np.array([f_prev, *rng.normal(scale=0.05, size=3)])
        delta = np.array([0.0, *rng.normal(scale=0.3, size=3)])
        actual = (tick(x, u0 + delta) + tick(x, u0 - delta) - 2 * tick(x, u0)) / dt

        def g(u, corr=corr, A=A, b=b):
            return corr.value_and_gradient(A, b, u)[0]

        second = g(u0 + delta) + g(u0 - delta) - 2 * g(u0)
        row = A @ (u0 + delta) + A @ (u0 - delta) - 2 * A @ u0
        assert np.abs(actual).max() > 1e-2  # the effect is there
        np.testing.assert_allclose(second, actual, rtol=0.05, atol=1e-3)
        assert np.abs(row).max() < 1e-9
        _, grad = corr.value_and_gradient(A, b, u0)
        h = 1e-6
        for j in range(4):
            e = np.zeros(4)
            e[j] = h
            np.testing.assert_allclose(
                grad[:, j], (g(u0 + e) - g(u0 - e)) / (2 * h), rtol=1e-5, atol=1e-5
            )


def test_bad_input_is_reported(setup):
    sc, params, bar = setup
    x = random_extended(np.random.default_rng(6), sc, params)[0]
    with pytest.raises(ValueError, match="length 19"):
        bar.rows(x[:18])
    x[18] = 0.0
    with pytest.raises(ValueError, match="thrust f must be > 0"):
        bar.rows(x)
    with pytest.raises(ValueError, match="gamma must be >= k_b2"):
        BackstepBarrier(
            sc.centers,
            [1.0] * len(sc.centers),
            1.5,
            3.0,
            0.5,
            9.81,
            np.eye(3),
            BackstepGains(gamma=1.0),
        )
    with pytest.raises(ValueError, match="mu must be finite and > 0"):
        BackstepGains(mu=-1.0).validate(3.0)
    with pytest.raises(ValueError, match="expected 2 radii"):
        BackstepBarrier(np.zeros((2, 3)), [1.0], 1.5, 3.0, 0.5, 9.81, np.eye(3))
