"""QuadrotorPlant and RotorMixer: ports, feedthrough, disturbance, hover, scalar conversion,
linearisation at hover, mixer round trip and saturation (Sec. 4 of the paper)."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.symbolic import Evaluate, Expression, Variable
from pydrake.systems.framework import PortDataType
from pydrake.systems.primitives import Linearize

from tcbf_drake.quadrotor import (
    QuadrotorPlant,
    QuadrotorPlant_,
    QuadrotorState,
    RotorMixer,
    load_vehicle,
    mixer_matrix,
)
from tcbf_drake.quadrotor import state as qs


@pytest.fixture(scope="module")
def params():
    return load_vehicle()


@pytest.fixture(scope="module")
def plant(params):
    return QuadrotorPlant(params)


@pytest.fixture(scope="module")
def mixer(params):
    return RotorMixer(params)


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_state(rng) -> np.ndarray:
    return QuadrotorState.pack(
        rng.normal(size=3), rng.normal(size=3), random_rotation(rng), rng.normal(scale=3.0, size=3)
    )


def derivatives(plant, x, w2, dist=None) -> np.ndarray:
    ctx = plant.CreateDefaultContext()
    ctx.SetContinuousState(x)
    plant.get_rotor_speeds_squared_input_port().FixValue(ctx, w2)
    if dist is not None:
        plant.get_disturbance_input_port().FixValue(ctx, dist)
    return plant.EvalTimeDerivatives(ctx).CopyToVector()


# --------------------------------------------------------------------------- ports


def test_plant_ports(plant):
    assert plant.num_input_ports() == 2
    assert plant.num_output_ports() == 2
    u = plant.GetInputPort("rotor_speeds_squared")
    d = plant.GetInputPort("disturbance")
    assert u.get_index() == plant.get_rotor_speeds_squared_input_port().get_index()
    assert d.get_index() == plant.get_disturbance_input_port().get_index()
    assert u.get_data_type() == PortDataType.kVectorValued and u.size() == 4
    assert d.get_data_type() == PortDataType.kVectorValued and d.size() == 6
    y = plant.GetOutputPort("state")
    assert y.get_index() == plant.get_state_output_port().get_index()
    assert y.get_data_type() == PortDataType.kVectorValued and y.size() == qs.NUM_STATES == 18
    pose = plant.GetOutputPort("X_WB")
    assert pose.get_index() == plant.get_X_WB_output_port().get_index()
    assert pose.get_data_type() == PortDataType.kAbstractValued
    assert plant.num_continuous_states() == 18


def test_plant_has_no_direct_feedthrough(plant):
    y = plant.get_state_output_port().get_index()
    for port in (plant.get_rotor_speeds_squared_input_port(), plant.get_disturbance_input_port()):
        assert not plant.HasDirectFeedthrough(port.get_index(), y)
    assert not plant.HasAnyDirectFeedthrough()


def test_state_output_and_pose(plant, params):
    rng = np.random.default_rng(0)
    x = random_state(rng)
    ctx = plant.CreateDefaultContext()
    ctx.SetContinuousState(x)
    np.testing.assert_array_equal(plant.get_state_output_port().Eval(ctx), x)
    X_WB = plant.get_X_WB_output_port().Eval(ctx)
    np.testing.assert_allclose(X_WB.translation(), x[qs.P], rtol=0, atol=1e-15)
    np.testing.assert_allclose(X_WB.rotation().matrix(), x[qs.R].reshape(3, 3), atol=1e-12)


def test_mixer_ports(mixer):
    assert mixer.num_input_ports() == 1 and mixer.num_output_ports() == 2
    fm = mixer.GetInputPort("thrust_moment")
    assert fm.get_index() == mixer.get_thrust_moment_input_port().get_index()
    assert fm.size() == 4
    w2 = mixer.GetOutputPort("rotor_speeds_squared")
    assert w2.get_index() == mixer.get_rotor_speeds_squared_output_port().get_index()
    assert w2.size() == 4
    sat = mixer.GetOutputPort("saturated")
    assert sat.get_index() == mixer.get_saturated_output_port().get_index()
    assert sat.size() == 4


def test_default_context_state_is_on_so3(plant):
    """BUG: the plant declares its 18 continuous states with the default value zero, so a
    default context has R = 0 ∉ SO(3) (thrust direction R e3 = 0, Ṙ ≡ 0). A default context
    should hold a valid state, e.g. ``QuadrotorState.hover()``."""
    x = plant.CreateDefaultContext().get_continuous_state_vector().CopyToVector()
    assert qs.so3_error(x) < 1e-12
    np.testing.assert_allclose(x[qs.R].reshape(3, 3), np.eye(3), atol=1e-15)


# --------------------------------------------------------------------------- disturbance


def test_derivatives_with_disturbance_disconnected(plant, params):
    rng = np.random.default_rng(1)
    x = random_state(rng)
    w2 = rng.uniform(0.1, 0.9, 4) * params.omega2_max
    xd_open = derivatives(plant, x, w2)  # disturbance port left unconnected
    xd_zero = derivatives(plant, x, w2, np.zeros(6))
    assert np.all(np.isfinite(xd_open))
    np.testing.assert_array_equal(xd_open, xd_zero)


def test_disturbance_force_and_torque(plant, params):
    rng = np.random.default_rng(2)
    J = params.J
    for _ in range(5):
        x = random_state(rng)
        w2 = rng.uniform(0.1, 0.9, 4) * params.omega2_max
        F_W = rng.normal(scale=2.0, size=3)
        tau_B = rng.normal(scale=0.05, size=3)
        base = derivatives(plant, x, w2, np.zeros(6))
        dF = derivatives(plant, x, w2, np.concatenate([F_W, np.zeros(3)])) - base
        dT = derivatives(plant, x, w2, np.concatenate([np.zeros(3), tau_B])) - base
        expect_F = np.zeros(18)
        expect_F[qs.V] = F_W / params.mass  # world frame, not rotated by R
        expect_T = np.zeros(18)
        expect_T[qs.W] = np.linalg.solve(J, tau_B)  # body frame torque
        np.testing.assert_allclose(dF, expect_F, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dT, expect_T, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------- hover / yaw


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_hover_is_an_equilibrium(plant, params, yaw):
    w2h = params.hover_omega2
    assert w2h == pytest.approx(params.mass * params.gravity / (4 * params.k_f), rel=1e-15)
    x = QuadrotorState.hover(p=(1.0, -2.0, 3.0), yaw=yaw)
    xd = derivatives(plant, x, np.full(4, w2h))
    np.testing.assert_allclose(xd, np.zeros(18), rtol=0, atol=1e-14)


def test_pure_yaw_moment(plant, mixer, params):
    Mz = 0.01
    cmd = np.array([params.mass * params.gravity, 0.0, 0.0, Mz])
    w2 = mixer.unclipped(cmd)
    assert np.all((w2 > 0) & (w2 < params.omega2_max))
    # The system's output equals the unclipped inverse inside the limits.
    mctx = mixer.CreateDefaultContext()
    mixer.get_thrust_moment_input_port().FixValue(mctx, cmd)
    np.testing.assert_allclose(
        mixer.get_rotor_speeds_squared_output_port().Eval(mctx), w2, rtol=1e-14
    )
    for yaw in (0.0, 1.2):
        xd = derivatives(plant, QuadrotorState.hover(yaw=yaw), w2)
        expect = np.zeros(18)
        expect[17] = Mz / params.J[2, 2]
        np.testing.assert_allclose(xd, expect, rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------- scalar types


def test_scalar_conversion(plant, params):
    ad = plant.ToAutoDiffXd()
    sym = plant.ToSymbolic()
    assert isinstance(ad, QuadrotorPlant_[AutoDiffXd])
    assert isinstance(sym, QuadrotorPlant_[Expression])
    for other in (ad, sym):
        assert other.num_input_ports() == 2 and other.num_continuous_states() == 18
        assert other.get_state_output_port().size() == 18
        assert other.params is plant.params or other.params == plant.params
    with pytest.raises(RuntimeError, match="X_WB"):
        ad.get_X_WB_output_port()

    # The float plant uses a scalar twin of quadrotor_dynamics; the AutoDiff/Expression plants
    # use the numpy one. Both must agree (this cross-checks the two code paths).
    rng = np.random.default_rng(3)
    for k in range(5):
        x = random_state(rng)
        w2 = rng.uniform(0.0, 1.0, 4) * params.omega2_max
        dist = rng.normal(size=6) if k % 2 else None
        xd = derivatives(plant, x, w2, dist)

        ad_ctx = ad.CreateDefaultContext()
        ad_ctx.SetContinuousState([AutoDiffXd(v) for v in x])
        ad.get_rotor_speeds_squared_input_port().FixValue(ad_ctx, [AutoDiffXd(v) for v in w2])
        if dist is not None:
            ad.get_disturbance_input_port().FixValue(ad_ctx, [AutoDiffXd(v) for v in dist])
        xd_ad = np.array([v.value() for v in ad.EvalTimeDerivatives(ad_ctx).CopyToVector()])
        np.testing.assert_allclose(xd_ad, xd, rtol=1e-12, atol=1e-12)

        xs = [Variable(f"x{i}") for i in range(18)]
        us = [Variable(f"u{i}") for i in range(4)]
        s_ctx = sym.CreateDefaultContext()
        s_ctx.SetContinuousState([Expression(v) for v in xs])
        sym.get_rotor_speeds_squared_input_port().FixValue(s_ctx, [Expression(v) for v in us])
        if dist is not None:
            sym.get_disturbance_input_port().FixValue(s_ctx, dist)
        # numpy sets spurious FP-invalid flags on object (Expression) arrays; harmless.
        with np.errstate(invalid="ignore"):
            xd_sym = sym.EvalTimeDerivatives(s_ctx).CopyToVector()
        env = dict(zip(xs + us, list(x) + list(w2), strict=True))
        xd_num = np.array([e.Evaluate(env) for e in xd_sym])
        np.testing.assert_allclose(xd_num, xd, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Evaluate(xd_sym, env).ravel(), xd, rtol=1e-12, atol=1e-12)


def hover_linearisation_by_hand(params, yaw):
    """A, B of ẋ = f(x, ω²) at hover with yaw ``yaw`` (R = Rz(yaw), Ω = 0, f = m g).

    Row-major R storage: x[6 + 3 i + j] = R_ij.
      δṗ = δv;
      δv̇ = (f/m) δ(R e3) = g (δR02, δR12, δR22)       (+ (k_F/m) R e3 Σ δω²_i, R e3 = e3);
      δṘ = R0 [δΩ]∧ (the term δR [Ω0]∧ vanishes as Ω0 = 0);
      δΩ̇ = J⁻¹ δM (the gyroscopic term is quadratic in Ω), δM = mixer rows 1:4 · δω².
    """
    g, m, kf = params.gravity, params.mass, params.k_f
    A = np.zeros((18, 18))
    A[0:3, 3:6] = np.eye(3)
    A[3, 8] = A[4, 11] = A[5, 14] = g
    R0 = QuadrotorState.hover(yaw=yaw)[qs.R].reshape(3, 3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        A[6:15, 15 + k] = (R0 @ qs.hat(e)).reshape(9)
    B = np.zeros((18, 4))
    B[5, :] = kf / m
    B[15:18, :] = np.linalg.solve(params.J, mixer_matrix(params)[1:4, :])
    return A, B


@pytest.mark.parametrize("yaw", [0.0, 0.4])
def test_linearize_at_hover(plant, params, yaw):
    ctx = plant.CreateDefaultContext()
    ctx.SetContinuousState(QuadrotorState.hover(yaw=yaw))
    plant.get_rotor_speeds_squared_input_port().FixValue(ctx, np.full(4, params.hover_omega2))
    lin = Linearize(
        plant,
        ctx,
        input_port_index=plant.get_rotor_speeds_squared_input_port().get_index(),
        output_port_index=plant.get_state_output_port().get_index(),
    )
    A, B = hover_linearisation_by_hand(params, yaw)
    np.testing.assert_allclose(lin.A(), A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lin.B(), B, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lin.C(), np.eye(18), atol=0)
    np.testing.assert_allclose(lin.D(), np.zeros((18, 4)), atol=0)
    # Spot values (Hummingbird): v̇_z per rotor k_F/m, roll row ±k_F l/Jxx, yaw row ∓k_M/Jzz.
    kf, l, km, J = params.k_f, params.arm_length, params.k_m, params.J
    if yaw == 0.0:
        np.testing.assert_allclose(lin.B()[5], [kf / params.mass] * 4, rtol=1e-12)
        np.testing.assert_allclose(
            lin.B()[15], [0, kf * l / J[0, 0], 0, -kf * l / J[0, 0]], rtol=1e-12
        )
        np.testing.assert_allclose(
            lin.B()[16], [-kf * l / J[1, 1], 0, kf * l / J[1, 1], 0], rtol=1e-12
        )
        np.testing.assert_allclose(lin.B()[17], np.array([-km, km, -km, km]) / J[2, 2], rtol=1e-12)


# --------------------------------------------------------------------------- mixer


def test_mixer_matrix_geometry(params):
    """The mixer rows equal Σ r_i × (k_F ω_i² e3) for rotors at +x, +y, −x, −y and yaw
    reactions (−k_M, +k_M, −k_M, +k_M) ω_i²."""
    l, kf, km = params.arm_length, params.k_f, params.k_m
    r = np.array([[l, 0, 0], [0, l, 0], [-l, 0, 0], [0, -l, 0]])
    yaw_sign = np.array([-1, 1, -1, 1])
    Mat = np.zeros((4, 4))
    for i in range(4):
        Mat[0, i] = kf
        Mat[1:4, i] = np.cross(r[i], [0, 0, kf]) + np.array([0, 0, yaw_sign[i] * km])
    np.testing.assert_allclose(mixer_matrix(params), Mat, rtol=1e-15, atol=0)


def test_mixer_round_trip(plant, mixer, params):
    rng = np.random.default_rng(4)
    M = mixer_matrix(params)
    ctx = mixer.CreateDefaultContext()
    n = 0
    while n < 50:
        w2_true = rng.uniform(0.02, 0.98, 4) * params.omega2_max
        fM = M @ w2_true
        mixer.get_thrust_moment_input_port().FixValue(ctx, fM)
        w2 = mixer.get_rotor_speeds_squared_output_port().Eval(ctx)
        np.testing.assert_array_equal(mixer.get_saturated_output_port().Eval(ctx), np.zeros(4))
        back = plant.thrust_moment(w2)
        scale = np.abs(fM)
        np.testing.assert_allclose(back, fM, rtol=1e-12, atol=1e-12 * scale.max())
        np.testing.assert_allclose(w2, w2_true, rtol=1e-12)
        n += 1


def test_mixer_saturation(mixer, params):
    ctx = mixer.CreateDefaultContext()
    mg, w2max = params.mass * params.gravity, params.omega2_max

    def run(cmd):
        mixer.get_thrust_moment_input_port().FixValue(ctx, cmd)
        return (
            mixer.get_rotor_speeds_squared_output_port().Eval(ctx).copy(),
            mixer.get_saturated_output_port().Eval(ctx).copy(),
            mixer.unclipped(cmd),
        )

    # Too much thrust: every rotor above ω²_max.
    w2, sat, raw = run([1.2 * params.max_thrust, 0, 0, 0])
    assert np.all(raw > w2max)
    np.testing.assert_array_equal(sat, np.ones(4))
    np.testing.assert_allclose(w2, np.full(4, w2max), rtol=0, atol=0)

    # Large roll moment at hover thrust: rotor 4 negative, rotor 2 high; rotors 1, 3 unaffected.
    Mx = 2.0 * params.k_f * params.arm_length * params.hover_omega2 * 1.5
    w2, sat, raw = run([mg, Mx, 0, 0])
    assert raw[3] < 0 and 0 < raw[1] < w2max
    np.testing.assert_array_equal(sat, [0, 0, 0, 1])
    assert w2[3] == 0.0
    np.testing.assert_allclose(w2[:3], raw[:3], rtol=1e-14)

    # Large negative pitch moment with high thrust: rotor 1 above max, rotor 3 below zero.
    f = 0.9 * params.max_thrust
    My = -0.6 * params.max_thrust * params.arm_length  # ω3² − ω1² = −2.4 ω²_max
    w2, sat, raw = run([f, 0, My, 0])
    assert raw[0] > w2max and raw[2] < 0
    np.testing.assert_array_equal(sat, [1, 0, 1, 0])
    np.testing.assert_allclose(w2, [w2max, raw[1], 0.0, raw[3]], rtol=1e-14)
    assert np.all((w2 >= 0) & (w2 <= w2max))


def test_mixer_control_path_is_cpp_and_equals_the_clip_formula(mixer):
    """ω² comes from Drake's C++ MatrixGain and Saturation (no Python system between the
    filter and the plant; only the on-demand ``saturated`` flags are Python), and equals
    ``clip(mixer⁻¹ (f, M), 0, ω²_max)`` for random inputs, in and out of the limits."""
    from pydrake.systems.primitives import MatrixGain, Saturation

    kinds = {type(mixer.GetSubsystemByName(n)) for n in ("inverse_mixer", "rotor_limits")}
    assert kinds == {MatrixGain, Saturation}
    ctx = mixer.CreateDefaultContext()
    rng = np.random.default_rng(3)
    w2max = mixer.params.omega2_max
    clipped = 0
    for _ in range(300):
        p = mixer.params
        fM = np.concatenate(
            [
                [rng.uniform(-0.1, 1.2) * p.max_thrust],
                rng.normal(size=2) * 0.3 * p.max_thrust * p.arm_length,
                rng.normal(size=1) * 0.02,
            ]
        )
        mixer.get_thrust_moment_input_port().FixValue(ctx, fM)
        w2 = mixer.get_rotor_speeds_squared_output_port().Eval(ctx)
        raw = mixer.inverse @ fM
        np.testing.assert_allclose(w2, np.clip(raw, 0.0, w2max), rtol=1e-14, atol=1e-9)
        np.testing.assert_array_equal(
            mixer.get_saturated_output_port().Eval(ctx), mixer.saturation_of(fM)
        )
        clipped += bool(np.any((raw < 0) | (raw > w2max)))
    assert 10 < clipped < 290
