"""The broad phase of the braking rows (:mod:`tcbf_drake.core.broad_phase`): the grid's query
equals a brute-force test, the filter's decisions are those of every row, the far rows report
a true lower bound, and a flight with it on equals the flight with it off."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from tcbf_drake.builder import WIDE_LOG_PERIOD
from tcbf_drake.core.broad_phase import ObstacleGrid
from tcbf_drake.factories import make_braking
from tcbf_drake.safety.filter import TcbfFilter
from tcbf_drake.scenario import Obstacle, load_scenario
from tcbf_drake.simulate import fly


def test_grid_query_equals_brute_force():
    rng = np.random.default_rng(0)
    c = rng.uniform([0, 0, 0], [60, 40, 5], (3000, 3))
    r = rng.uniform(0.1, 1.0, 3000)
    grid = ObstacleGrid(c, r, np.arange(3000) * 2, always=[7], moving=[1, 3],
                        moving_radii=[0.5, 0.2], cell=1.7)  # fmt: skip
    for _ in range(200):
        p = rng.uniform([-10, -10, -3], [70, 50, 8])
        S = rng.uniform(0.0, 8.0)
        mc = rng.uniform(0, 40, (2, 3))
        got = grid.query(p, S, mc)
        near = np.flatnonzero(np.linalg.norm(c - p, axis=1) - r < S) * 2
        mov = [row for row, cc, rr in zip([1, 3], mc, [0.5, 0.2], strict=True)
               if np.linalg.norm(cc - p) - rr < S]  # fmt: skip
        assert got.tolist() == sorted(near.tolist() + [7] + mov)


def _filters(scenario, params):
    on = make_braking(scenario, params)
    off_s = dataclasses.replace(scenario, filter=dataclasses.replace(scenario.filter))
    off_s.filter.braking = dataclasses.replace(off_s.filter.braking, broad_phase_rows=0)
    off = make_braking(off_s, params)
    return on, off


def test_decisions_equal_every_rows_and_far_rows_report_a_lower_bound():
    s = load_scenario("straight_forest_40")
    s.filter.braking.broad_phase_rows = 8  # on for the 40 spheres and 6 faces
    params = s.vehicle_params()
    on, off = _filters(s, params)
    assert on.barrier.grid is not None and off.barrier.grid is None
    f_on, f_off = TcbfFilter(on), TcbfFilter(off)
    f_py = TcbfFilter(on, config=dataclasses.replace(f_on.config, fast_paths=False))
    rng = np.random.default_rng(1)
    L = f_on.telemetry_layout
    compacted = 0
    for _ in range(400):
        x2 = np.zeros(18)
        x2[0:3] = rng.uniform([1, 1, 0.8], [9, 9, 3.5])
        x2[3:6] = rng.normal(scale=1.0, size=3)
        tilt = RollPitchYaw(*rng.normal(scale=0.2, size=3)).ToRotationMatrix().matrix()
        x2[6:15] = tilt.reshape(-1)
        x2[15:18] = rng.normal(scale=0.5, size=3)
        u_nom = np.array([params.mass * params.gravity * rng.uniform(0.8, 1.3),
                          *rng.normal(scale=0.02, size=3)])  # fmt: skip
        a_nom = rng.normal(scale=3.0, size=3)
        u1, t1 = f_on.step(x2, u_nom, a_nom)
        u0, t0 = f_off.step(x2, u_nom, a_nom)
        u2, t2 = f_py.step(x2, u_nom, a_nom)
        np.testing.assert_allclose(u1, u0, atol=1e-9)
        np.testing.assert_allclose(u2, u0, atol=1e-9)
        exact = t0[L["b2"]]
        b_on, b_py = t1[L["b2"]], t2[L["b2"]]
        np.testing.assert_allclose(b_on, b_py, atol=1e-9)  # the two paths report the same
        assert np.all(b_on <= exact + 1e-9)  # a lower bound where it is not exact
        rows, bstar = on.barrier.candidates(x2[0:3], x2[3:6])
        np.testing.assert_allclose(b_on[rows], exact[rows], atol=1e-12)
        far = np.setdiff1d(np.arange(len(exact)), rows)
        assert np.allclose(b_on[far], bstar, rtol=0, atol=1e-12) and np.all(exact[far] >= bstar)
        compacted += int(len(far) > 0)
    assert compacted > 200  # most ticks left rows out


@pytest.mark.slow
def test_a_flight_with_the_broad_phase_equals_the_flight_without():
    s = load_scenario("straight_forest_40")
    s.filter.braking.broad_phase_rows = 8
    on = fly(s, reuse=False)[0]
    s.filter.braking.broad_phase_rows = 0
    off = fly(s, reuse=False)[0]
    np.testing.assert_allclose(on.logs.state, off.logs.state, atol=1e-9)
    # min_b2 per tick: exact where a row is near its boundary, else the lower bound B*
    m_on, m_off = on.logs.signals["min_b2"][0], off.logs.signals["min_b2"][0]
    assert np.all(m_on <= m_off + 1e-9)
    near = m_off < 0.1
    assert near.any() and np.allclose(m_on[near], m_off[near], atol=1e-9)


def _forest(count, seed=0):
    """``head_on`` in a 200 m × 200 m world with ``count`` more spheres of 0.3 m around it."""
    s = load_scenario("head_on")
    rng = np.random.default_rng(seed)
    s.bounds.lower, s.bounds.upper = [0, 0, 0], [200, 200, 6]
    s.start, s.goal = [90.0, 100.0, 2.0], [110.0, 100.0, 2.0]
    obs = []
    while len(obs) < count:
        c = rng.uniform([0, 0, 0.5], [200, 200, 5.5])
        if min(np.linalg.norm(c - s.start), np.linalg.norm(c - s.goal)) > 3.0:
            obs.append(Obstacle(center=c.tolist(), radius=0.3))
    s.obstacles = s.obstacles[:0] + [Obstacle(center=[100.0, 100.0, 2.0], radius=0.8)] + obs
    return s


def test_many_obstacles_log_their_rows_every_tenth_of_a_second_and_the_minimum_every_tick():
    s = _forest(300)
    s.duration = 2.0
    result, nav = fly(s, controller="lqr")
    assert nav.formulation.barrier.grid is not None  # 307 rows: the broad phase is on
    logs = result.logs
    b2, t_b2 = logs.signals["b2"], logs.t("b2")
    assert b2.shape[0] == 307 and len(t_b2) == 21  # every 0.1 s, from t = 0
    np.testing.assert_allclose(np.diff(t_b2), WIDE_LOG_PERIOD, atol=1e-9)
    assert len(logs.t("min_b2")) > 900  # every tick
    wm, t_wm = logs.signals["witness_min_b2"][0], logs.t("witness_min_b2")
    w, t_w = logs.signals["witness_b2"], logs.t("witness_b2")
    for k, t in enumerate(t_w):  # the logged minimum is the minimum of the logged rows
        j = int(np.argmin(np.abs(t_wm - t)))
        assert abs(t_wm[j] - t) < 1e-9 and wm[j] == pytest.approx(w[:, k].min(), abs=1e-12)
    assert result.metrics.min_b2 == pytest.approx(wm.min())
