"""Closed-loop flights of the shipped scenarios in the ``backstep`` formulation
(:mod:`tcbf_drake.core.backstep`; the five densest straight forests are flown by the
formulations benchmark, :data:`BENCHMARK_ONLY`), both planners: no collision and no QP
failure anywhere, the goal reached except in the two documented known limitations (strict
xfails, with their numbers in README), ``b3`` along the flight recomputed here from the
logged states and the applied thrust, and the filter's pass-through checked tick by tick
against rows recomputed here.

Log convention (Drake): the filter outputs logged at index k were computed from the state
logged at index k − 1, and the thrust applied over that tick is ``u_applied[:, k]``.
"""

import dataclasses

import numpy as np
import pytest

from tcbf_drake.flight import GOAL_TOLERANCE, fly
from tcbf_drake.scenario import load_scenario, shipped_names

pytestmark = pytest.mark.slow

SCENARIOS = shipped_names(spheres_only=True)  # its rows are for static spheres
#: Known limitations of the backstep formulation (README, "Known limitations"): safe, but the
#: vehicle does not reach the goal within the scenario's duration.
STOPS_SHORT = {"forest_d", "overhang"}
#: Flights that overshoot the goal, which lies 1 m from the box's edge, and leave the box by a
#: few cm before settling on the goal (README, "Known limitations").
LEAVES_BOUNDS = {"straight_forest_tight"}

_CACHE: dict = {}


def backstep(name):
    scenario = load_scenario(name)
    return dataclasses.replace(
        scenario, filter=dataclasses.replace(scenario.filter, formulation="backstep")
    )


def flown(name):
    if name not in _CACHE:
        scenario = backstep(name)
        _CACHE[name] = (scenario, *fly(scenario))
    return _CACHE[name]


#: The five densest straight forests take 15–40 s each in the backstep formulation (its tick is
#: the Python path): flown by ``python -m benchmarks.formulations`` (README's formulations
#: table, every shipped scenario × formulation), not by the test command, to keep it under
#: 15 minutes. The other dense worlds (forest_b–e, straight_wall, ...) stay here.
BENCHMARK_ONLY = frozenset(f"straight_forest_{k}" for k in ("10", "20", "30", "40", "tight"))


def test_every_shipped_scenario_is_covered():
    assert len(SCENARIOS) >= 18
    assert STOPS_SHORT <= set(SCENARIOS)
    assert BENCHMARK_ONLY <= set(SCENARIOS) and not BENCHMARK_ONLY & STOPS_SHORT


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n not in BENCHMARK_ONLY])
def test_backstep_is_safe_everywhere(name):
    scenario, result, nav = flown(name)
    assert nav.formulation.name == "backstep"
    L = result.logs
    p = L["state"][0:3].T
    dist = np.linalg.norm(p[:, None, :] - scenario.centers[None], axis=2)
    true_clear = float(np.min(dist - scenario.radii[None] - nav.params.body_radius))
    assert true_clear > 0, f"{name}: collided (true clearance {true_clear:.3f} m)"
    assert int(np.sum(L["status"][0] >= 2)) == 0, f"{name}: QP failure ticks"
    assert result.metrics.qp_failures == 0
    assert not result.metrics.below_ground
    lo, hi = np.asarray(scenario.bounds.lower), np.asarray(scenario.bounds.upper)
    excursion = float(max(np.max(lo - p), np.max(p - hi), 0.0))
    if name in LEAVES_BOUNDS:  # documented: overshoots the goal at the box's edge, by cm
        assert excursion < 0.1, f"{name}: {excursion:.3f} m outside the bounds"
    else:
        assert not result.metrics.out_of_bounds, f"{name}: {excursion:.3f} m out of bounds"


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason="known limitation"))
        if n in STOPS_SHORT
        else n
        for n in SCENARIOS
        if n not in BENCHMARK_ONLY
    ],
)
def test_backstep_reaches_the_goal(name):
    scenario, result, nav = flown(name)
    p = result.logs["state"][0:3, -1]
    err = float(np.linalg.norm(p - np.asarray(scenario.goal)))
    assert err <= GOAL_TOLERANCE, f"{name}: stopped {err:.2f} m short of the goal"


@pytest.mark.parametrize("name", ("forest_demo", "straight_wall", "head_on"))
def test_logged_b3_and_pass_through(name):
    """The filter's ``b2`` output is ``b3`` at (state, previous applied thrust), recomputed
    here (ticks whose logged state the SO(3) projection moved are skipped); where ``u_nom``
    meets every row recomputed here (first-order rows and the tick correction) and the rotor
    box, ``u_applied == u_nom`` bit for bit, and elsewhere the applied input differs and meets
    the rows within the residual tolerance (or the tick needed slack)."""
    scenario, result, nav = flown(name)
    L = result.logs
    X, u_nom, u_app, status = L["state"], L["u_nom"], L["u_applied"], L["status"][0]
    form = nav.formulation
    bar = form.barrier
    n = bar.num_rows  # the spheres' b3; then the floor's ψ1 and the envelope's h_θ, h_Ω
    passed = intervened = 0
    f_prev = u_app[0, 0]  # applied from t = 0 (the initialization tick)
    for k in range(1, X.shape[1]):
        x2 = X[:, k - 1]
        _, _, b3, _ = bar.filter_rows(x2, f_prev, form.period, with_correction=True)
        A, b, b_all, corr = form.rows_and_correction(x2, np.array([f_prev, 0.0, 0.0, 0.0]))
        np.testing.assert_array_equal(b_all[:n], b3)
        moved = np.abs(L["b2"][:, k] - b_all).max()
        assert moved < 1e-7 * (1 + np.abs(b_all).max())
        un, ua = u_nom[:, k], u_app[:, k]
        if moved > 1e-12:  # the logged state was moved by the 10 ms SO(3) projection event
            f_prev = ua[0]
            continue
        wn, wa = form.nominal(x2, un), form.nominal(x2, ua)  # on w = (κ f, M)
        g, _ = corr(wn)
        in_box = np.max(form.G @ wn - form.h)  # the rotor box, on w
        margin = min(np.min(A @ wn - b), np.min(g) + 1e-6, -in_box)
        band = 1e-9 * (1.0 + np.abs(b).max())
        if margin > band:
            np.testing.assert_array_equal(ua, un)
            passed += 1
        elif margin < -band:
            intervened += 1
            assert np.any(ua != un)
            if status[k] == 0:
                assert np.min(A @ wa - b) >= -1e-5 * (1 + np.abs(b).max())
        f_prev = ua[0]
    assert passed > 100 and intervened > 10, (passed, intervened)
