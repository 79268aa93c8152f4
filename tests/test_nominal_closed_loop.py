"""Closed-loop flights without obstacles (Sec. 4.3): QuadrotorPlant → controller →
ZeroOrderHold(2 ms) → RotorMixer → plant, with the project's simulator configuration.

* SE(3) tracks an analytic figure-eight (reference written here as a LeafSystem) and a
  minimum-snap path through 5 waypoints, position RMSE < 2 cm after a 2 s transient, with no
  rotor ever saturated;
* LQR hovers back from a 0.3 m offset (< 2 cm) and tracks a slow minimum-snap path.
"""

import time

import numpy as np
import pytest
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, ZeroOrderHold

from tcbf_drake.nominal import (
    LqrController,
    MinimumSnapConfig,
    MinimumSnapSource,
    SE3Controller,
    minimum_snap,
)
from tcbf_drake.nominal.reference import hover_reference
from tcbf_drake.quadrotor import QuadrotorPlant, QuadrotorState, RotorMixer, load_vehicle
from tcbf_drake.quadrotor.state import so3_error
from tcbf_drake.simconfig import make_simulator

PERIOD = 0.002
WAYPOINTS_5 = np.array(
    [[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [4.0, -1.0, 2.0], [6.0, 0.0, 1.5], [8.0, 1.0, 1.0]]
)


class FigureEight(LeafSystem):
    """p = (A sin ωt, (A/2) sin 2ωt, h), ψ = Y (1 − cos ωt), with exact derivatives
    (dⁿ/dtⁿ sin ct = cⁿ sin(ct + nπ/2)), as the 17-vector reference."""

    def __init__(self, A=1.0, omega=1.2, h=1.5, yaw_amplitude=0.0):
        super().__init__()
        self.A, self.omega, self.h, self.Y = A, omega, h, yaw_amplitude
        self.DeclareVectorOutputPort("reference", 17, self._calc)

    def evaluate(self, t):
        A, w = self.A, self.omega
        r = np.zeros(17)
        for n in range(5):
            r[3 * n] = A * w**n * np.sin(w * t + n * np.pi / 2)
            r[3 * n + 1] = 0.5 * A * (2 * w) ** n * np.sin(2 * w * t + n * np.pi / 2)
        r[2] = self.h
        r[15] = self.Y * (1.0 - np.cos(w * t))  # ψ̇(0) = 0: starts from rest in yaw
        r[16] = self.Y * w * np.sin(w * t)
        return r

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(self.evaluate(context.get_time()))


def test_figure_eight_reference_is_self_consistent():
    """The analytic derivatives integrate to each other (central differences)."""
    f, h = FigureEight(yaw_amplitude=0.5), 1e-5
    for t in np.linspace(0.0, 6.0, 13):
        d = (f.evaluate(t + h) - f.evaluate(t - h)) / (2 * h)
        r = f.evaluate(t)
        np.testing.assert_allclose(d[0:12], r[3:15], atol=1e-5 * max(1, np.abs(r).max()))
        assert d[15] == pytest.approx(r[16], abs=1e-8)


def fly(controller, source, x0, t_final, params):
    """Simulate; returns times, states (N, 18), reference (N, 17), saturation flags (M, 4)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(QuadrotorPlant(params))
    src = builder.AddSystem(source)
    ctrl = builder.AddSystem(controller)
    zoh = builder.AddSystem(ZeroOrderHold(PERIOD, 4))
    mixer = builder.AddSystem(RotorMixer(params))
    builder.Connect(plant.get_state_output_port(), ctrl.get_state_input_port())
    builder.Connect(src.get_output_port(0), ctrl.get_reference_input_port())
    builder.Connect(ctrl.get_u_nom_output_port(), zoh.get_input_port())
    builder.Connect(zoh.get_output_port(), mixer.get_thrust_moment_input_port())
    builder.Connect(
        mixer.get_rotor_speeds_squared_output_port(), plant.get_rotor_speeds_squared_input_port()
    )
    log_x = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    log_r = LogVectorOutput(src.get_output_port(0), builder, 0.01)
    log_sat = LogVectorOutput(mixer.get_saturated_output_port(), builder)  # every step
    diagram = builder.Build()
    sim = make_simulator(diagram)
    plant.GetMyMutableContextFromRoot(sim.get_mutable_context()).SetContinuousState(x0)
    sim.Initialize()
    t = time.perf_counter()
    sim.AdvanceTo(t_final)
    wall = time.perf_counter() - t
    ctx = sim.get_context()
    X, R = log_x.FindLog(ctx), log_r.FindLog(ctx)
    return X.sample_times(), X.data().T, R.data().T, log_sat.FindLog(ctx).data().T, wall


def rmse(ts, X, R, after=2.0):
    e = np.linalg.norm(X[:, 0:3] - R[:, 0:3], axis=1)[ts >= after]
    return float(np.sqrt(np.mean(e**2))), float(e.max())


def heading_error(X, R):
    """Yaw error in the controller's convention (b_y,d ⊥ σ = (cos ψ_d, sin ψ_d, 0)):
    asin(b_y · σ) of the body y axis R e2 = x[[7, 10, 13]]."""
    sigma = np.column_stack([np.cos(R[:, 15]), np.sin(R[:, 15]), np.zeros(len(R))])
    by = X[:, [7, 10, 13]]
    return np.arcsin(np.clip(np.sum(by * sigma, axis=1), -1.0, 1.0))


@pytest.fixture(scope="module")
def params():
    return load_vehicle()


@pytest.mark.parametrize("yaw_amplitude", [0.0, 0.5])
def test_se3_tracks_figure_eight(params, yaw_amplitude):
    src = FigureEight(A=1.0, omega=1.2, h=1.5, yaw_amplitude=yaw_amplitude)
    r0 = src.evaluate(0.0)
    c, s = np.cos(r0[15]), np.sin(r0[15])
    x0 = QuadrotorState.pack(
        r0[0:3], r0[3:6], [[c, -s, 0], [s, c, 0], [0, 0, 1]], np.zeros(3)
    )  # a_d(0) = 0: level
    T = 2 * np.pi / 1.2 * 1.5
    ts, X, R, sat, wall = fly(SE3Controller(params), src, x0, T, params)
    err, emax = rmse(ts, X, R)
    yaw_err = np.abs(heading_error(X, R))
    print(
        f"SE(3) figure-eight (yaw amp {yaw_amplitude}): RMSE {err:.2e} m, max {emax:.2e} m, "
        f"max yaw error {yaw_err[ts >= 2].max():.2e} rad, {wall:.2f} s wall for {T:.1f} s"
    )
    assert err < 0.02
    # with Lee et al.'s full feedforward (Ω_d, Ω̇_d) tracking from the reference's initial
    # state is near-exact (~2e-5 m); dropping the Ω̇_d terms gives ~2e-3 m
    assert err < 5e-4
    assert yaw_err[ts >= 2.0].max() < 0.02
    assert np.all(sat == 0.0)
    assert max(so3_error(x) for x in X) < 1e-6


def test_se3_tracks_minimum_snap_path(params):
    traj = minimum_snap(WAYPOINTS_5)
    src = MinimumSnapSource(traj)
    r0 = src.evaluate(traj.start_time())
    x0 = QuadrotorState.hover(r0[0:3], yaw=r0[15])
    T = traj.end_time() + 1.0
    ts, X, R, sat, wall = fly(SE3Controller(params), src, x0, T, params)
    err, emax = rmse(ts, X, R)
    print(f"SE(3) minimum snap: RMSE {err:.2e} m, max {emax:.2e} m, {wall:.2f} s wall")
    assert err < 0.02
    assert err < 5e-5  # full feedforward: ~5e-6 m (1e-4 m without the Ω̇_d terms)
    assert np.all(sat == 0.0)
    np.testing.assert_allclose(X[-1, 0:3], WAYPOINTS_5[-1], atol=0.02)
    # the vehicle follows the velocity-aligned yaw
    yaw_err = np.abs(heading_error(X, R))
    print(f"  max yaw error {yaw_err.max():.2e} rad")
    assert yaw_err.max() < 0.05


def test_lqr_hovers_back_from_offset(params):
    p_ref = np.array([1.0, -1.0, 2.0])
    offset = np.array([0.2, -0.2, 0.1])
    assert np.linalg.norm(offset) == pytest.approx(0.3)
    x0 = QuadrotorState.hover(p_ref + offset)
    src = ConstantVectorSource(hover_reference(p_ref))
    ts, X, R, sat, wall = fly(LqrController(params), src, x0, 6.0, params)
    e = np.linalg.norm(X[:, 0:3] - p_ref, axis=1)
    print(f"LQR hover: error {e[0]:.3f} m -> {e[-1]:.2e} m after 6 s ({wall:.2f} s wall)")
    assert e[-1] < 0.02
    assert np.all(e[ts >= 4.0] < 0.02)
    assert e.max() < 0.35  # no large overshoot


@pytest.mark.slow
def test_lqr_tracks_slow_minimum_snap_path(params):
    traj = minimum_snap(WAYPOINTS_5, config=MinimumSnapConfig(v_max=0.5, a_max=1.0))
    src = MinimumSnapSource(traj)
    r0 = src.evaluate(traj.start_time())
    x0 = QuadrotorState.hover(r0[0:3], yaw=r0[15])
    T = traj.end_time() + 2.0
    ts, X, R, sat, wall = fly(LqrController(params), src, x0, T, params)
    err, emax = rmse(ts, X, R)
    print(
        f"LQR slow minimum snap ({traj.end_time():.1f} s): RMSE {err:.3e} m, "
        f"max {emax:.3e} m, {wall:.2f} s wall"
    )
    assert err < 0.15
    assert emax < 0.3
    np.testing.assert_allclose(X[-1, 0:3], WAYPOINTS_5[-1], atol=0.02)
