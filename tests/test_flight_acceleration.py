"""Closed-loop flights of every shipped scenario in the ``acceleration`` formulation (pinned; the
default is ``braking``, tests/test_flight_braking.py):
the RRT* forests, the structured cases and the straight-line worlds whose nominal runs through
the obstacles. The filtered flight must not collide, must never fall back (no QP failure),
and must reach the goal; the filter must return ``u_nom`` exactly on every tick where the
nominal thrust vector ``a_nom`` meets every row and the thrust-vector set (checked against
rows and ``a_nom`` recomputed here, independently of the filter's own bookkeeping).

Log convention (Drake): the filter outputs logged at index k were computed from the state
logged at index k − 1 (see ``test_flight_scenarios.py``).
"""

import numpy as np
import pytest

from tcbf_drake.flight import GOAL_TOLERANCE, fly_both
from tcbf_drake.scenario import load_scenario, shipped_names

pytestmark = pytest.mark.slow

SCENARIOS = shipped_names(spheres_only=True)  # its rows are for static spheres
STRAIGHT = tuple(n for n in SCENARIOS if load_scenario(n).planner.algorithm == "straight")

_CACHE: dict = {}


def flown(name):
    if name not in _CACHE:
        scenario = load_scenario(name)
        scenario.filter.formulation = "acceleration"  # pinned (not the default any more)
        _CACHE[name] = (scenario, *fly_both(scenario))
    return _CACHE[name]


def test_every_shipped_scenario_is_covered():
    assert len(SCENARIOS) >= 18 and len(STRAIGHT) >= 13
    assert {"forest_c", "forest_e", "straight_forest_40", "straight_passage"} <= set(SCENARIOS)


@pytest.mark.parametrize("name", SCENARIOS)
def test_nominal_collides_and_filtered_is_safe_and_reaches_goal(name):
    scenario, nominal, filtered, nav = flown(name)
    assert nominal.metrics.collided is True, "the nominal flight must need the filter"
    L = filtered.logs
    p = L["state"][0:3].T
    dist = np.linalg.norm(p[:, None, :] - scenario.centers[None], axis=2)
    true_clear = float(np.min(dist - scenario.radii[None] - nav.params.body_radius))
    final_err = float(np.linalg.norm(p[-1] - np.asarray(scenario.goal)))
    status = L["status"][0]
    problems = []
    if true_clear <= 0:
        problems.append(f"collided (true clearance {true_clear:.3f} m)")
    if final_err > GOAL_TOLERANCE:
        speed = float(np.linalg.norm(L["state"][3:6, -1]))
        problems.append(f"stopped {final_err:.2f} m short of the goal (final speed {speed:.2f})")
    if np.any(status >= 2):
        problems.append(f"{int(np.sum(status >= 2))} QP failure tick(s)")
    assert not problems, f"{name}: " + "; ".join(problems)
    assert filtered.metrics.min_clearance_true == pytest.approx(true_clear, abs=1e-12)
    assert filtered.metrics.qp_failures == 0


@pytest.mark.parametrize("name", ("forest_c", "straight_forest_20", "straight_wall", "head_on"))
def test_filter_returns_u_nom_exactly_when_a_nom_is_feasible(name):
    """Tick by tick: ``u_applied == u_nom`` bit for bit iff ``a_nom`` (recomputed from the
    SE(3) controller at the logged state and reference) meets every row (recomputed from the
    closed form) and the thrust-vector set, and ``u_nom`` is inside the rotor box; a ``u_nom``
    beyond the rotor limits that meets every row comes out as the actuators' clip of it,
    ``T⁻¹ clip(T u_nom)`` (the filter's output is always an input the vehicle can apply)."""
    scenario, _, filtered, nav = flown(name)
    T, lo, hi = nav.filter.input_box
    Tinv = np.linalg.inv(T)
    L = filtered.logs
    X, t, u_nom, u_app = L["state"], L["state_t"], L["u_nom"], L["u_applied"]
    form = nav.formulation
    G, h = form.G, form.h
    gains = scenario.gains
    rho = scenario.inflated_radii(nav.params)
    checked = intervened = moved = clipped = 0
    for k in range(1, X.shape[1]):
        x = X[:, k - 1]
        r = nav.reference(t[k - 1])
        u_here = nav.controller.compute(x, r)
        np.testing.assert_allclose(u_here, u_nom[:, k], atol=1e-6)
        if np.any(u_here != u_nom[:, k]):
            # the plant's SO(3) projection event (every 10 ms) moved R by ~1e-9 between the
            # logged sample and the filter's update: not the state the filter saw
            moved += 1
            continue
        a_nom = nav.controller.desired_acceleration(x, r)
        d = x[0:3] - scenario.centers
        b1 = 2 * d @ x[3:6] + gains.k_b1 * (np.sum(d * d, axis=1) - rho**2)
        b = -gains.k_b2 * b1 - 2 * x[3:6] @ x[3:6] - 2 * gains.k_b1 * d @ x[3:6]
        b = b + 2 * scenario.filter.epsilon * np.linalg.norm(d, axis=1)
        slack = min(float(np.min(2 * d @ a_nom - b)), float(np.min(h - G @ a_nom)))
        if abs(slack) < 1e-9:
            continue  # on the boundary up to rounding: either answer is right
        checked += 1
        w = T @ u_nom[:, k]
        inside = np.all(w >= lo - 1e-9 * (1 + hi.max())) and np.all(w <= hi + 1e-9 * (1 + hi.max()))
        if slack > 0 and inside:
            np.testing.assert_array_equal(u_app[:, k], u_nom[:, k], err_msg=f"tick {k}")
        elif slack > 0:
            clipped += 1
            np.testing.assert_allclose(u_app[:, k], Tinv @ np.clip(w, lo, hi), rtol=1e-12,
                                       atol=1e-12, err_msg=f"tick {k}")  # fmt: skip
        else:
            intervened += 1
            assert np.any(u_app[:, k] != u_nom[:, k]), f"tick {k}: infeasible a_nom passed"
    assert checked > 1000 and 0 < intervened < checked and moved < 0.25 * X.shape[1]


def test_deadlock_without_circulation_is_reported_not_hidden():
    """Head-on at a sphere with the deadlock breaking off (κ = 0): the CBF-QP's spurious
    equilibrium. The vehicle stops in front of the sphere, safe, and the metrics say that the
    goal was not reached."""
    scenario = load_scenario("head_on")
    scenario.filter.formulation = "acceleration"
    scenario.filter.circulation = 0.0
    scenario.duration = 9.0
    _, filtered, _ = fly_both(scenario)
    m = filtered.metrics
    assert m.collided is False
    assert m.reached_goal is False and m.final_goal_error > 3.0
    assert np.linalg.norm(filtered.logs["state"][3:6, -1]) < 0.05  # at rest


def test_paper_formulation_stays_available_and_unchanged():
    """The paper's formulation is one field away and still needs slack in forest_e."""
    scenario = load_scenario("forest_e")
    scenario.filter.formulation = "paper"
    _, filtered, nav = fly_both(scenario)
    assert nav.formulation.name == "paper"
    assert filtered.metrics.slack_ticks > 0
