"""Simulated behaviour of ``QuadrotorPlant`` with the project's simulator configuration:
hover/yaw, torque-free conservation laws, and staying on SO(3) during aggressive tumbling."""

import time

import numpy as np
import pytest
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from tcbf_drake.quadrotor import QuadrotorPlant, QuadrotorState, RotorMixer, load_vehicle
from tcbf_drake.quadrotor import state as qs
from tcbf_drake.quadrotor.state import so3_error
from tcbf_drake.simconfig import DEFAULT_SIMULATOR_CONFIG, make_simulator


@pytest.fixture(scope="module")
def params():
    return load_vehicle()


def build(params, source_system, projection_period=None):
    """plant ← source (4 ω² values), with the plant's state logged every step."""
    builder = DiagramBuilder()
    kwargs = {} if projection_period is None else {"projection_period": projection_period}
    plant = builder.AddSystem(QuadrotorPlant(params, **kwargs))
    src = builder.AddSystem(source_system)
    builder.Connect(src.get_output_port(0), plant.get_rotor_speeds_squared_input_port())
    logger = LogVectorOutput(plant.get_state_output_port(), builder)
    return builder.Build(), plant, logger


def run(diagram, plant, x0, t_final, config=DEFAULT_SIMULATOR_CONFIG):
    sim = make_simulator(diagram, config)
    ctx = sim.get_mutable_context()
    plant.GetMyMutableContextFromRoot(ctx).SetContinuousState(x0)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(t_final)
    return sim, time.perf_counter() - t0


def test_default_simulator_config():
    c = DEFAULT_SIMULATOR_CONFIG
    assert c.integration_scheme == "runge_kutta3"
    assert c.accuracy == 1e-6
    assert c.use_error_control


def test_hover_and_pure_yaw_simulation(params):
    """Mixer inverse of (m g, 0, 0, Mz): the vehicle stays where it is and spins up in yaw with
    Ω̇_z = Mz / Jzz (Ω stays on the principal z axis, so R e3 = e3 and the thrust cancels g)."""
    Mz = 0.01
    w2 = RotorMixer(params).unclipped([params.mass * params.gravity, 0.0, 0.0, Mz])
    diagram, plant, logger = build(params, ConstantVectorSource(w2))
    x0 = QuadrotorState.hover(p=(0.5, -1.0, 2.0))
    T = 2.0
    sim, _ = run(diagram, plant, x0, T)
    x = plant.GetMyContextFromRoot(sim.get_context()).get_continuous_state_vector().CopyToVector()
    wz_dot = Mz / params.J[2, 2]
    np.testing.assert_allclose(x[qs.P], x0[qs.P], rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[qs.V], 0.0, atol=1e-9)
    np.testing.assert_allclose(x[qs.W], [0.0, 0.0, wz_dot * T], rtol=1e-9, atol=1e-12)
    yaw = 0.5 * wz_dot * T**2  # ≈ 2.84 rad: a visible spin
    assert yaw > 1.0
    np.testing.assert_allclose(x[qs.R], QuadrotorState.hover(yaw=yaw)[qs.R], atol=1e-6)
    log = logger.FindLog(sim.get_context())
    assert np.abs(log.data()[0:3] - x0[0:3, None]).max() < 1e-9


TIGHT_CONFIG = SimulatorConfig(
    integration_scheme="runge_kutta3",
    accuracy=1e-9,
    max_step_size=DEFAULT_SIMULATOR_CONFIG.max_step_size,
    use_error_control=True,
)


@pytest.mark.parametrize("config_name", ["default", "tight"])
def test_torque_free_rotation_conserves_momentum_and_energy(params, config_name):
    """All rotors off (f = 0, M = 0): gravity only moves the CoM; the rotation is torque free, so
    the world-frame angular momentum R J Ω and the energy ½ ΩᵀJΩ are conserved."""
    config = DEFAULT_SIMULATOR_CONFIG if config_name == "default" else TIGHT_CONFIG
    J = params.J
    Omega0 = np.array([3.0, 0.1, 1.0])
    x0 = QuadrotorState.pack(np.zeros(3), np.zeros(3), np.eye(3), Omega0)
    diagram, plant, logger = build(params, ConstantVectorSource(np.zeros(4)))
    T = 5.0
    sim, wall = run(diagram, plant, x0, T, config)
    data = logger.FindLog(sim.get_context()).data()
    t = logger.FindLog(sim.get_context()).sample_times()
    assert t[-1] == pytest.approx(T)

    def invariants(x):
        Rm, W = x[qs.R].reshape(3, 3), x[qs.W]
        return Rm @ J @ W, 0.5 * W @ J @ W

    L0, E0 = invariants(x0)
    dL = max(np.linalg.norm(invariants(x)[0] - L0) for x in data.T) / np.linalg.norm(L0)
    dE = max(abs(invariants(x)[1] - E0) for x in data.T) / E0
    # Free fall of the CoM is exact for any integrator order >= 2.
    np.testing.assert_allclose(
        data[0:3, -1], [0, 0, -0.5 * params.gravity * T**2], rtol=1e-9, atol=1e-9
    )
    # The body really does tumble (Ω changes direction: not a trivial steady spin).
    Omegas = data[qs.W]
    assert np.ptp(Omegas[1]) > 0.1
    print(
        f"[{config_name}] torque-free 5 s: max rel |ΔL_W| = {dL:.2e}, max rel |ΔE| = {dE:.2e},"
        f" steps logged = {t.size}, wall = {wall:.2f} s"
    )
    tol = 1e-7 if config_name == "default" else 1e-9  # measured: 1.9e-9 and 3.0e-11
    assert dL < tol
    assert dE < tol


class TumblingRotorCommands(LeafSystem):
    """ω²_i(t) = ω²_max (0.55 + 0.25 sin(2π f0 t) + 0.1 sin(2π f_i t + φ_i)) ∈ [0.2, 0.9] ω²_max.

    A common-mode thrust oscillation (f0 = 0.5 Hz) plus per-rotor differential oscillations
    (2.3–4.3 Hz, different phases): the moments reach ~±0.4 N m, ‖Ω‖ reaches ~25 rad/s and the
    body flips over repeatedly, yet Ω stays bounded (no runaway spin-up) over 60 s.
    """

    F0 = 0.5  # [Hz]
    FREQS = np.array([3.1, 4.3, 2.3, 3.7])  # [Hz]
    PHASES = np.array([0.0, 1.9, 3.3, 4.6])

    def __init__(self, omega2_max):
        super().__init__()
        self._w2max = omega2_max
        self.DeclareVectorOutputPort("rotor_speeds_squared", 4, self._calc)

    def value(self, t):
        return self._w2max * (
            0.55
            + 0.25 * np.sin(2 * np.pi * self.F0 * t)
            + 0.1 * np.sin(2 * np.pi * self.FREQS * t + self.PHASES)
        )

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.value(context.get_time()))


def tumbling_flight(params, projection_period=None, T=60.0):
    diagram, plant, logger = build(
        params, TumblingRotorCommands(params.omega2_max), projection_period
    )
    sim, wall = run(diagram, plant, QuadrotorState.hover(), T)
    log = logger.FindLog(sim.get_context())
    data = log.data()
    drift = np.array([so3_error(x) for x in data.T])
    return data, drift, wall, sim


@pytest.mark.slow
def test_stays_on_so3_during_aggressive_flight(params):
    cmd = TumblingRotorCommands(params.omega2_max)
    ts = np.linspace(0, 60, 6001)
    w2 = np.array([cmd.value(t) for t in ts])
    assert w2.min() >= 0.2 * params.omega2_max - 1e-6
    assert w2.max() <= 0.9 * params.omega2_max + 1e-6

    data, drift, wall, sim = tumbling_flight(params)
    assert sim.get_context().get_time() == pytest.approx(60.0)
    Omega_norm = np.linalg.norm(data[qs.W], axis=0)
    body_z_up = data[qs.BODY_Z][2]
    print(
        f"\nwith projection: max ‖RᵀR − I‖ = {drift.max():.2e} over {drift.size} logged steps,"
        f" max ‖Ω‖ = {Omega_norm.max():.1f} rad/s, wall = {wall:.1f} s"
    )
    assert 5.0 < Omega_norm.max() < 100.0  # aggressive: several rad/s (but bounded) ...
    assert body_z_up.min() < -0.9  # ... and the body flips (body z points down at some time)
    assert np.all(np.isfinite(data))
    assert drift.max() <= 1e-6

    _, drift_free, wall_free, _ = tumbling_flight(params, projection_period=0)
    print(
        f"without projection: max ‖RᵀR − I‖ = {drift_free.max():.2e}, "
        f"final = {drift_free[-1]:.2e}, wall = {wall_free:.1f} s"
    )
    assert drift_free.max() > drift.max()
