"""Tests of ``tcbf_drake.nominal.source.MinimumSnapSource`` (Sec. 4.3): the reference port
against the trajectory and its derivatives, the velocity-aligned yaw (``atan2(v_y, v_x)``)
behind its rate-limited filter, the yaw-rate bound, and the hold before start / after end."""

import numpy as np
import pytest
from pydrake.trajectories import PiecewisePolynomial
from scipy.integrate import solve_ivp

from tcbf_drake.nominal import MinimumSnapSource, minimum_snap
from tcbf_drake.nominal.source import yaw_profile

WAYPOINTS_5 = np.array(
    [[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [4.0, -1.0, 2.0], [6.0, 0.0, 1.5], [8.0, 1.0, 1.0]]
)
T0 = 2.0  # a start time other than 0, to catch time-shift mistakes
MAX_YAW_RATE = 2.0  # the source's default (yaw_profile default)


def wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def port_value(src, t):
    ctx = src.CreateDefaultContext()
    ctx.SetTime(t)
    return src.get_reference_output_port().Eval(ctx).copy()


def sample(src, ts):
    return np.array([port_value(src, t) for t in ts])


def local_derivative(traj, t, n):
    """dⁿp/dtⁿ at t from the segment's monomial coefficients (numpy, not Drake's derivative)."""
    k = traj.get_segment_index(t)
    s = t - traj.start_time(k)
    out = np.zeros(traj.rows())
    for i in range(traj.rows()):
        c = np.polynomial.Polynomial(traj.getPolynomial(k, i, 0).GetCoefficients())
        out[i] = c.deriv(n)(s) if n else c(s)
    return out


@pytest.fixture(scope="module")
def traj5():
    return minimum_snap(WAYPOINTS_5, t0=T0)


@pytest.fixture(scope="module")
def src5(traj5):
    return MinimumSnapSource(traj5)


def test_ports(src5):
    assert src5.num_input_ports() == 0
    assert src5.get_reference_output_port().size() == 17
    assert src5.get_reference_output_port().get_name() == "reference"


def test_reference_equals_trajectory_and_derivatives(traj5, src5):
    breaks = np.asarray(traj5.get_segment_times())
    ts = np.concatenate([np.linspace(traj5.start_time(), traj5.end_time(), 97), breaks])
    for t in ts:
        r = port_value(src5, t)
        np.testing.assert_allclose(r, src5.evaluate(t), rtol=0, atol=1e-15)
        for n, sl in enumerate(
            [slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)]
        ):
            exp = traj5.EvalDerivative(t, n).ravel() if n else traj5.value(t).ravel()
            mine = local_derivative(traj5, t, n)
            tol = 1e-9 * max(1.0, np.abs(mine).max())
            np.testing.assert_allclose(r[sl], exp, rtol=0, atol=tol, err_msg=f"n={n}, t={t}")
            np.testing.assert_allclose(
                r[sl], mine, rtol=0, atol=1e-7 * max(1.0, np.abs(mine).max())
            )


def test_hold_before_start_and_after_end(traj5, src5):
    t0, t1 = traj5.start_time(), traj5.end_time()
    r_start, r_end = port_value(src5, t0), port_value(src5, t1)
    for t in (t0 - 5.0, t0 - 1e-3, 0.0):
        r = port_value(src5, t)
        np.testing.assert_allclose(r[0:3], WAYPOINTS_5[0], atol=1e-12)
        np.testing.assert_array_equal(r[3:15], 0.0)
        assert r[15] == pytest.approx(r_start[15], abs=1e-12)
        assert r[16] == 0.0
    for t in (t1 + 1e-3, t1 + 10.0):
        r = port_value(src5, t)
        np.testing.assert_allclose(r[0:3], WAYPOINTS_5[-1], atol=1e-12)
        np.testing.assert_array_equal(r[3:15], 0.0)
        assert r[15] == pytest.approx(r_end[15], abs=1e-12)
        assert r[16] == 0.0
    # rest to rest: no jump at the ends
    np.testing.assert_allclose(r_start[3:12], 0.0, atol=1e-9)
    np.testing.assert_allclose(r_end[3:12], 0.0, atol=1e-9)


def test_yaw_rate_is_the_derivative_of_yaw(traj5, src5):
    h = 1e-5
    for t in np.linspace(traj5.start_time() + 0.01, traj5.end_time() - 0.01, 301):
        fd = (port_value(src5, t + h)[15] - port_value(src5, t - h)[15]) / (2 * h)
        assert port_value(src5, t)[16] == pytest.approx(fd, abs=1e-4)


def test_yaw_constant_heading_is_exact():
    """Straight diagonal flight: the yaw is atan2(4, 3) from before the start to after the end
    (the filter starts at the first moving heading, so it never has to turn)."""
    traj = minimum_snap(np.array([[0.0, 0.0, 1.0], [3.0, 4.0, 1.0]]), t0=T0)
    src = MinimumSnapSource(traj)
    ts = np.linspace(traj.start_time() - 1.0, traj.end_time() + 1.0, 801)
    R = sample(src, ts)
    np.testing.assert_allclose(R[:, 15], np.arctan2(4.0, 3.0), atol=1e-9)
    np.testing.assert_allclose(R[:, 16], 0.0, atol=1e-9)


def test_yaw_converges_to_velocity_direction_after_a_turn():
    """Two straight legs joined at rest (x, then y): while stopped the yaw is held; once the
    speed has been above 2 v_thr for 1 s the yaw equals atan2(v_y, v_x) within 0.01 rad."""
    a = minimum_snap(np.array([[0.0, 0.0, 1.0], [6.0, 0.0, 1.0]]))
    b = minimum_snap(np.array([[6.0, 0.0, 1.0], [6.0, 6.0, 1.0]]), t0=a.end_time())
    traj = a.Clone()
    traj.ConcatenateInTime(b)
    src = MinimumSnapSource(traj)
    ts = np.linspace(traj.start_time(), traj.end_time(), 4001)
    dt = ts[1] - ts[0]
    R = sample(src, ts)
    v = R[:, 3:6]
    speed, heading = np.hypot(v[:, 0], v[:, 1]), np.arctan2(v[:, 1], v[:, 0])
    err = wrap(R[:, 15] - heading)
    fast = speed > 0.6
    run = np.zeros(len(ts))
    for i in range(1, len(ts)):
        run[i] = run[i - 1] + dt if fast[i] else 0.0
    converged = run > 1.0
    assert converged.sum() > 1000
    print(f"yaw error after convergence: {np.abs(err[converged]).max():.2e} rad")
    assert np.abs(err[converged]).max() < 0.01
    # at the junction the vehicle is at rest: yaw still along leg 1, no rate
    rj = port_value(src, a.end_time())
    assert rj[15] == pytest.approx(0.0, abs=1e-3) and abs(rj[16]) < 1e-6
    # the turn happens (rate-limited) and ends aligned with leg 2
    assert port_value(src, traj.end_time())[15] == pytest.approx(np.pi / 2, abs=1e-3)


def test_yaw_filter_matches_its_ode_on_a_curved_path(traj5, src5):
    """The yaw is the solution of the documented filter
    ``ψ̇ = clip(k_ψ min(1, ‖v_xy‖/v_thr) wrap(atan2(v_y, v_x) − ψ), ±ψ̇_max)``, here integrated
    independently with scipy (RK45, tight tolerances) from the first moving heading."""
    k, v_thr = 4.0, 0.3
    vel = traj5.derivative(1)
    ts = np.linspace(traj5.start_time(), traj5.end_time(), 3001)
    R = sample(src5, ts)
    v = R[:, 3:6]
    speed, heading = np.hypot(v[:, 0], v[:, 1]), np.arctan2(v[:, 1], v[:, 0])
    # starts at the first heading with speed above v_thr (up to the sampling of that instant)
    assert R[0, 15] == pytest.approx(heading[np.argmax(speed > v_thr)], abs=5e-3)
    psi0 = R[0, 15]

    def rhs(t, y):
        vx, vy = vel.value(t).ravel()[:2]
        e = wrap(np.arctan2(vy, vx) - y[0])
        return [np.clip(k * min(1.0, np.hypot(vx, vy) / v_thr) * e, -MAX_YAW_RATE, MAX_YAW_RATE)]

    sol = solve_ivp(rhs, (ts[0], ts[-1]), [psi0], t_eval=ts, rtol=1e-10, atol=1e-10, max_step=2e-3)
    dev = np.abs(sol.y[0] - R[:, 15]).max()
    moving = speed > 0.6
    print(
        f"curved path: |yaw - ODE| <= {dev:.1e} rad; max |yaw - heading| while moving "
        f"{np.abs(wrap(R[:, 15] - heading))[moving].max():.3f} rad"
    )
    assert dev < 0.01


# U-turn (heading flips by π within a short lateral hop) and a vertical climb followed by a
# horizontal leg: both drive the filter into its rate limit.
RATE_LIMIT_PATHS = {
    "u-turn": [[0, 0, 1], [3, 0, 1], [3, 0.3, 1], [0, 0.3, 1]],
    "climb-then-go": [[0, 0, 1], [0, 0, 3], [2, 0, 3]],
}


@pytest.mark.parametrize("name", list(RATE_LIMIT_PATHS))
def test_source_yaw_rate_bounded(name):
    traj = minimum_snap(np.array(RATE_LIMIT_PATHS[name], dtype=float))
    src = MinimumSnapSource(traj)
    ts = np.linspace(traj.start_time() - 0.5, traj.end_time() + 0.5, 20001)
    rate = sample(src, ts)[:, 16]
    peak = np.abs(rate).max()
    print(f"{name}: peak yaw rate {peak:.5f} rad/s (limit {MAX_YAW_RATE})")
    assert peak >= 0.95 * MAX_YAW_RATE  # the limit is engaged
    assert peak <= MAX_YAW_RATE * (1 + 1e-6)


@pytest.mark.parametrize("max_rate", [1.0, 3.0])
@pytest.mark.parametrize("name", list(RATE_LIMIT_PATHS))
def test_yaw_profile_rate_bounded(name, max_rate):
    traj = minimum_snap(np.array(RATE_LIMIT_PATHS[name], dtype=float))
    yaw = yaw_profile(traj, max_yaw_rate=max_rate)
    ts = np.linspace(traj.start_time(), traj.end_time(), 100001)
    peak = np.abs(yaw.derivative(1).vector_values(ts)).max()
    assert peak <= max_rate * (1 + 1e-6), f"peak {peak:.5f} > {max_rate}"


def test_rejects_non_3x1_trajectory():
    bad = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.array([[0.0, 1.0], [0.0, 1.0]]))
    with pytest.raises(ValueError):
        MinimumSnapSource(bad)
