"""The backup check of the braking formulation (:mod:`tcbf_drake.safety.backup`): its rollout
is the Drake simulation of the backup law (the plant, the mixer's clip, the flights' RK3 at the
filter's period), it tells a recoverable state from one that is not, and the filter with the
check on overrides exactly the ticks the check refuses."""

import math

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.quadrotor import QuadrotorPlant, QuadrotorState, RotorMixer
from tcbf_drake.safety import backup
from tcbf_drake.scenario import load_scenario
from tcbf_drake.simconfig import FLIGHT_SIMULATOR_CONFIG, make_simulator

DT = 0.002


@pytest.fixture(scope="module")
def setup():
    sc = load_scenario("head_on")
    sc.filter.braking.backup_horizon = 3.0
    params = sc.vehicle_params()
    form = make_formulation(sc, params, make_transfer(sc, params))
    return sc, params, form


def _args(form, params, dc=None):
    """The rollout's arguments after ``(x0, u0, t0)`` (as BrakingFormulation.backup_guard)."""
    gn, bar = form.gains, form.barrier
    return (
        DT,
        float(gn.backup_horizon),
        np.zeros(3) if dc is None else dc,
        float(gn.backup_brake),
        float(gn.backup_gain),
        form._m,
        form._g,
        form._J,
        form._Jinv,
        float(gn.k_R),
        float(gn.k_Omega),
        form._f_lo,
        form._f_hi,
        form._mix,
        form._Minv,
        float(form._w2_lo),
        float(form._w2_hi),
        float(params.omega2_max),
        bar.centers.reshape(-1, 3),
        bar.radii,
        bar.normals.reshape(-1, 3),
        bar.offsets,
        *bar.shapes.kernel_data(),
    )


class BackupLaw(LeafSystem):
    """The backup law at the filter's period with a zero-order hold: ``u0`` on the first tick,
    then ``π_b(x)``; outputs ``(f, M)``."""

    def __init__(self, form, u0):
        super().__init__()
        self._form, self._u0 = form, np.asarray(u0, dtype=float)
        self._x = self.DeclareVectorInputPort("state", 18)
        self._u = self.DeclareDiscreteState(4)
        self._k = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(DT, 0.0, self._update)
        self.DeclareStateOutputPort("u", self._u)

    def _update(self, context, state):
        k = int(context.get_discrete_state(self._k).GetAtIndex(0))
        f, gn = self._form, self._form.gains
        if k == 0:
            u = self._u0
        else:
            u = np.empty(4)
            backup.backup_input(
                self._x.Eval(context),
                np.zeros(3),
                float(gn.backup_brake),
                float(gn.backup_gain),
                f._m,
                f._g,
                f._J,
                float(gn.k_R),
                float(gn.k_Omega),
                f._f_lo,
                f._f_hi,
                f._Minv,
                float(f._w2_lo),
                float(f._w2_hi),
                u,
            )
        state.get_mutable_vector(self._u).SetFromVector(u)
        state.get_mutable_vector(self._k).SetAtIndex(0, k + 1)


def _drake_backup(form, params, x0, u0, T):
    b = DiagramBuilder()
    plant = b.AddSystem(QuadrotorPlant(params))
    mixer = b.AddSystem(RotorMixer(params))
    law = b.AddSystem(BackupLaw(form, u0))
    b.Connect(plant.get_state_output_port(), law.get_input_port())
    b.Connect(law.get_output_port(), mixer.get_input_port(0))
    b.Connect(
        mixer.GetOutputPort("rotor_speeds_squared"), plant.get_rotor_speeds_squared_input_port()
    )
    log = LogVectorOutput(plant.get_state_output_port(), b, publish_period=DT)
    d = b.Build()
    sim = make_simulator(d, FLIGHT_SIMULATOR_CONFIG)
    plant.GetMyMutableContextFromRoot(sim.get_mutable_context()).SetContinuousState(x0)
    sim.AdvanceTo(T)
    return log.FindLog(sim.get_context()).data()


def _tilted(speed, tilt_deg, rate, toward=(1.0, 0.0, 0.0), p=(3.0, 5.0, 2.0)):
    """A vehicle at ``p`` moving at ``speed`` along ``toward``, its body axis tilted by
    ``tilt_deg`` toward it (in the horizontal direction of ``toward``) and turning further at
    ``rate`` [rad/s]."""
    toward = np.asarray(toward, dtype=float)
    th, psi = math.radians(tilt_deg), math.atan2(toward[1], toward[0])
    Ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    Rz = np.array(
        [[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]]
    )
    x = QuadrotorState.hover(p=p)
    x[3:6] = speed * toward
    x[6:15] = (Rz @ Ry).reshape(9)
    x[16] = rate
    return x


def test_the_rollout_is_the_drake_simulation_of_the_backup_law(setup):
    sc, params, form = setup
    x0 = _tilted(2.0, 25.0, 3.0, p=(1.0, 5.0, 2.0))
    u0 = np.array([params.mass * params.gravity * 1.3, 0.02, -0.03, 0.004])
    traj = np.zeros((400, 18))
    status, least, steps = backup.backup_rollout(x0, u0, 0.0, *_args(form, params), traj)
    assert steps > 100
    drake = _drake_backup(form, params, x0, u0, DT * steps)  # (18, steps + 1): 0, Δt, ...
    k = min(steps, len(traj), drake.shape[1] - 1)
    err = np.abs(traj[:k, :] - drake[:, 1 : k + 1].T).max()
    assert err < 1e-5, err  # the plant's SO(3) projection (every 10 ms) and rounding


def test_the_check_tells_a_recoverable_state_from_one_that_is_not(setup):
    sc, params, form = setup
    hover = params.mass * params.gravity
    c = form.barrier.centers[0]
    rho = form.barrier.radii[0]
    toward = np.array([1.0, 0.0, 0.0])
    buf = np.zeros((0, 18))
    # at rest 1 m outside the inflated sphere, hovering: recoverable
    x = QuadrotorState.hover(p=c - (rho + 1.0) * toward)
    st, least, _ = backup.backup_rollout(
        x, np.array([hover, 0, 0, 0]), 0.0, *_args(form, params), buf
    )
    assert st == backup.VERIFIED and least > 0.9
    # 0.6 m outside at 2.5 m/s toward it, tilted 30° toward it and turning on: not recoverable
    x = _tilted(2.5, 30.0, 4.0, toward, p=c - (rho + 0.6) * toward)
    st, least, _ = backup.backup_rollout(
        x, np.array([hover * 1.5, 0, 0.05, 0]), 0.0, *_args(form, params), buf
    )
    assert st == backup.ENTERED and least < 0.0
    # the same state 3 m out: recoverable (it brakes in time)
    x = _tilted(2.5, 30.0, 4.0, toward, p=c - (rho + 3.0) * toward)
    st, least, _ = backup.backup_rollout(
        x, np.array([hover * 1.5, 0, 0.05, 0]), 0.0, *_args(form, params), buf
    )
    assert st == backup.VERIFIED and 0.0 < least < 3.0
    # a horizon too short to come to rest is not verified
    short = list(_args(form, params))
    short[1] = 0.05
    st, _, _ = backup.backup_rollout(x, np.array([hover, 0, 0, 0]), 0.0, *short, buf)
    assert st == backup.NOT_AT_REST


def test_the_formulation_applies_the_backup_where_the_check_refuses(setup):
    """At the edge of the recoverable states (found by bisection on the distance), an input that
    pushes toward the sphere is refused and the backup law's, verified, is applied; nearer,
    where the backup is not verified either, the filter's own input stays (the state is outside
    what the check vouches for); farther, the input is verified; with the check off, nothing is
    replaced."""
    sc, params, form = setup
    c, rho = form.barrier.centers[0], form.barrier.radii[0]
    toward = np.array([1.0, 0.0, 0.0])
    push = np.array([params.mass * params.gravity * 1.9, 0.0, 0.08, 0.0])  # tilting on toward it

    def state(dist):
        return _tilted(2.0, 20.0, 2.0, toward, p=c - (rho + dist) * toward)

    lo, hi = 0.2, 3.0  # backup not verified at lo, verified at hi
    assert form.backup_guard(state(hi), _backup_of(form, state(hi)), np.zeros(3)) is None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ok = backup.backup_rollout(
            state(mid), _backup_of(form, state(mid)), 0.0, *_args(form, params), np.zeros((0, 18))
        )[0]
        lo, hi = (lo, mid) if ok == backup.VERIFIED else (mid, hi)
    x = state(hi)  # the backup just verified; the push for one tick is not
    ub = form.backup_guard(x, push, np.zeros(3))
    assert ub is not None and form.backup_status == backup.ENTERED
    assert np.array_equal(ub, _backup_of(form, x))
    assert form.backup_guard(state(lo), push, np.zeros(3)) is None
    assert form.backup_status == backup.UNRECOVERABLE
    far = QuadrotorState.hover(p=c - (rho + 2.0) * toward)
    assert form.backup_guard(far, np.array([params.mass * params.gravity, 0, 0, 0]),
                             np.zeros(3)) is None  # fmt: skip
    assert form.backup_status == backup.VERIFIED
    form.gains.backup_horizon = 0.0  # off: never replaces
    try:
        assert form.backup_guard(x, push, np.zeros(3)) is None
    finally:
        form.gains.backup_horizon = 3.0


def test_the_compiled_tick_equals_the_reference_tick_with_the_check(setup):
    """:func:`~tcbf_drake.safety.braking_tick.braking_tick` with the check against the general
    Python path (every stage in full) on random ticks around the sphere, many of them toward
    it at speed and tilted: the same input and telemetry to 1e-6, overrides included."""
    from tcbf_drake.safety.filter import FilterConfig, TcbfFilter

    sc, params, form = setup
    fused = TcbfFilter(form)
    ref = TcbfFilter(form, config=FilterConfig(fast_paths=False))
    assert fused._fused is not None and ref._fused is None
    rng = np.random.default_rng(21)
    c, rho = form.barrier.centers[0], form.barrier.radii[0]
    hover = params.mass * params.gravity
    overridden = taken = 0
    for _ in range(150):
        toward = rng.normal(0, 1, 3) * [1, 1, 0.2]
        toward /= np.linalg.norm(toward)
        speed, tilt, rate = rng.uniform(0.5, 3), rng.uniform(0, 35), rng.uniform(-4, 4)

        def state(dist, toward=toward, speed=speed, tilt=tilt, rate=rate):
            return _tilted(speed, tilt, rate, toward, p=c - (rho + dist) * toward)

        lo, hi = 0.05, 4.0  # the edge of the recoverable states along `toward`, then near it
        for _ in range(25):
            mid = 0.5 * (lo + hi)
            ok = backup.backup_rollout(
                state(mid),
                _backup_of(form, state(mid)),
                0.0,
                *_args(form, params),
                np.zeros((0, 18)),
            )[0]
            lo, hi = (lo, mid) if ok == backup.VERIFIED else (mid, hi)
        x = state(hi + rng.uniform(-0.01, 0.03))
        u_nom = np.concatenate([[hover * rng.uniform(0.7, 1.9)], rng.normal(0, 0.05, 3)])
        mem = np.zeros(19)
        mem[0] = rng.choice([0.0, 1.0])
        mem[7:10], mem[10:13] = x[3:6], x[[8, 11, 14]]
        u1, t1 = fused.step(x, u_nom, None, None, mem)
        u2, t2 = ref.step(x, u_nom, None, None, mem)
        np.testing.assert_allclose(u1, u2, atol=1e-6, rtol=1e-6)
        np.testing.assert_allclose(t1, t2, atol=1e-6, rtol=1e-6)
        taken += fused._run_fused(x, u_nom, None, mem) is not None
        overridden += int(np.allclose(u2, _backup_of(form, x), atol=1e-12))
    assert taken > 100 and 10 < overridden < 140, (taken, overridden)


def _backup_of(form, x):
    gn, out = form.gains, np.empty(4)
    backup.backup_input(
        x, np.zeros(3), float(gn.backup_brake), float(gn.backup_gain), form._m, form._g,
        form._J, float(gn.k_R), float(gn.k_Omega), form._f_lo, form._f_hi, form._Minv,
        float(form._w2_lo), float(form._w2_hi), out,
    )  # fmt: skip
    return out


def test_a_fleet_refuses_the_check_and_bad_values_are_one_line():
    from tcbf_drake.scenario import ScenarioError, validate_scenario

    fleet = load_scenario("crossing_4")
    fleet.filter.braking.backup_horizon = 2.0
    with pytest.raises(ScenarioError, match=r"backup_horizon: the backup check covers a single"):
        validate_scenario(fleet)
    one = load_scenario("head_on")
    for name, value, pattern in (("backup_horizon", -1.0, ">= 0"), ("backup_horizon", 31.0, "30"),
                                 ("backup_brake", float("nan"), "finite")):  # fmt: skip
        setattr(one.filter.braking, name, value)
        with pytest.raises(ScenarioError, match=rf"filter.braking.*{name}.*{pattern}"):
            validate_scenario(one)
        setattr(one.filter.braking, name, 3.0 if name == "backup_horizon" else 6.0)
