"""Closed-loop flights of the default formulation (``braking``) with three nominal controllers:
the SE(3) controller (publishes ``a_nom``), the LQR (no ``a_nom``) and a cascaded PD written in
this test suite to README's controller contract (no ``a_nom``, a stiffer attitude loop: the
filter was not designed around it). On every shipped scenario: safe (no obstacle, ground, box
or loss of control), no QP failure, no slack tick, the *inflated* clearance kept to 1e-3 m,
and the goal reached. And the floor: a nominal that descends into it is stopped above it by
the body radius plus the margin, in every formulation that has the floor row.
"""

import dataclasses
import warnings

import numpy as np
import pytest
from pd_controller import CascadedPd

from tcbf_drake.resources import scenarios_dir
from tcbf_drake.scenario import load_scenario
from tcbf_drake.simulate import fly

pytestmark = pytest.mark.slow

SCENARIOS = tuple(sorted(p.stem for p in scenarios_dir().glob("*.yaml")))
CONTROLLERS = {
    "se3": "se3",
    "lqr": "lqr",
    "pd": lambda params, scenario: CascadedPd(params),
}


def _cases():
    for name in SCENARIOS:
        for controller in sorted(CONTROLLERS):
            yield pytest.param(name, controller, id=f"{name}-{controller}")


@pytest.mark.parametrize(("name", "controller"), list(_cases()))
def test_default_filter_is_safe_with_any_controller(name, controller):
    scenario = load_scenario(name)
    assert scenario.filter.formulation == "braking"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no "has no a_nom" warning any more
        result, _ = fly(scenario, controller=CONTROLLERS[controller])
    m = result.metrics
    assert m.safe, m.unsafe_reason
    assert m.qp_failures == 0 and m.slack_ticks == 0
    assert m.min_clearance_inflated >= -1e-3
    assert m.reached_goal, f"stopped {m.final_goal_error:.2f} m from the goal"


#: The flights that the escalation of the deadlock breaking frees (docs/obstacles.md): at the
#: bench of shapes_low_ceiling the LQR's and the PD's pull back toward their line balances the
#: push; the PD is held in the pocket in front of two poles of shapes_poles.
ESCALATED = (("shapes_low_ceiling", "lqr"), ("shapes_low_ceiling", "pd"), ("shapes_poles", "pd"))


@pytest.mark.parametrize(("name", "controller"), ESCALATED, ids=["-".join(c) for c in ESCALATED])
def test_the_escalation_frees_the_stops(name, controller):
    """Without the escalation (``escalation_time`` 0) these flights stop at rest short of the
    goal, safe; with it (the default, flown and asserted in full above) the vehicle escapes by
    the roundabout (σ reaches 1) and arrives."""
    s = load_scenario(name)
    assert s.filter.braking.escalation_time == 2.0
    result, _ = fly(s, controller=CONTROLLERS[controller])
    assert result.metrics.reached_goal
    assert result.logs["memory"][17].max() >= 1.0  # it escaped by the roundabout
    gains = dataclasses.replace(s.filter.braking, escalation_time=0.0)
    s = dataclasses.replace(s, filter=dataclasses.replace(s.filter, braking=gains))
    result, _ = fly(s, controller=CONTROLLERS[controller])
    m = result.metrics
    assert m.safe and m.qp_failures == 0 and m.slack_ticks == 0
    assert m.min_clearance_inflated >= -1e-3
    assert not m.reached_goal and np.linalg.norm(result.logs.state[3:6, -1]) < 0.05


def test_the_roundabout_does_not_slide_the_vehicle_along_the_box_walls():
    """Campaign world 21 (seed 2026, straight nominal through the spheres), the LQR, flown
    25 s: the vehicle escapes a wedge between two spheres by the roundabout (σ reaches 1),
    then its nominal pushes into the box's wall ``x = 10`` on the way up to the goal. With the
    wall's row in the escalation the roundabout, its sense chosen at the spheres, slid the
    vehicle along that wall into the corner with ``y = 0``, where it stood 4.8 m short; the box's
    faces are left out of the escalation, and it arrives, safe."""
    from tcbf_drake.campaign.worlds import random_world

    s = random_world(2026, 21, duration=25.0)
    s.planner.algorithm = "straight"
    result, _ = fly(s, controller=CONTROLLERS["lqr"])
    m = result.metrics
    assert m.safe and m.qp_failures == 0 and m.slack_ticks == 0
    assert m.min_clearance_inflated >= -1e-3
    assert result.logs["memory"][17].max() >= 1.0  # the wedge was escaped by the roundabout
    assert m.reached_goal, f"stopped {m.final_goal_error:.2f} m from the goal"


DESCEND = """
name: descend
bounds: {lower: [0, 0, 0], upper: [10, 10, 4]}
start: [1.0, 5.0, 1.5]
goal: [5.0, 5.0, 0.05]
obstacles: []
duration: 8.0
planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}
"""


@pytest.fixture(scope="module")
def descend(tmp_path_factory):
    path = tmp_path_factory.mktemp("descend") / "descend.yaml"
    path.write_text(DESCEND)
    return load_scenario(path)


def _with(scenario, formulation):
    return dataclasses.replace(
        scenario, filter=dataclasses.replace(scenario.filter, formulation=formulation)
    )


def test_a_descent_into_the_floor_without_the_filter_is_unsafe(descend):
    result, _ = fly(descend, use_filter=False)
    m = result.metrics
    assert not m.safe and "ground" in m.unsafe_reason and not m.collided
    assert m.min_ground_clearance < -0.1


@pytest.mark.parametrize("controller", ["se3", "lqr"])
@pytest.mark.parametrize(
    "formulation",
    [
        "braking",
        "paper",
        "acceleration",
        "backstep",
    ],
)
def test_a_nominal_descending_into_the_floor_is_stopped_above_it(descend, formulation, controller):
    result, nav = fly(_with(descend, formulation), controller=controller)
    z = result.logs["state"][2]
    floor = nav.params.body_radius + descend.filter.margin
    assert z.min() >= floor - 1e-3  # the inflated floor: body radius + margin above z = 0
    assert result.metrics.safe
    assert z[-1] < floor + 0.05  # it did go down to it (the goal is below the floor)


@pytest.mark.parametrize("tau", [0.1, 0.0])
def test_the_observer_keeps_the_floor_under_a_push_down(descend, tau):
    """A constant 3 N push down (6 m/s², far above the rows' ε): with the disturbance observer
    (``disturbance_tau`` 0.1 s, the default) the inflated floor is kept; with it off the owned
    thrust is the one the rows ask for without the push, and the vehicle hits the ground."""
    sc = dataclasses.replace(descend)
    sc.disturbances = dataclasses.replace(descend.disturbances, external_force=[0.0, 0.0, -3.0])
    sc.filter = dataclasses.replace(
        descend.filter,
        braking=dataclasses.replace(descend.filter.braking, disturbance_tau=tau),
    )
    result, nav = fly(sc)
    z = result.logs["state"][2]
    floor = nav.params.body_radius + descend.filter.margin
    if tau:
        assert z.min() >= floor - 1e-3 and result.metrics.safe
    else:
        assert not result.metrics.safe and "ground" in result.metrics.unsafe_reason


def test_keep_inside_keeps_the_vehicle_in_the_box(tmp_path):
    """With ``bounds.keep_inside`` the ceiling is a row too: a goal above the box's top is
    not reached, and the vehicle stays the inflation below the ceiling."""
    text = DESCEND.replace("upper: [10, 10, 4]}", "upper: [10, 10, 4], keep_inside: true}")
    text = text.replace("goal: [5.0, 5.0, 0.05]", "goal: [5.0, 5.0, 3.98]")
    path = tmp_path / "ceiling.yaml"
    path.write_text(text)
    scenario = load_scenario(path)
    result, nav = fly(scenario)
    z = result.logs["state"][2]
    top = 4.0 - nav.params.body_radius - scenario.filter.margin
    assert z.max() <= top + 1e-3 and z.max() > top - 0.05
    assert result.metrics.safe and not np.any(result.logs["status"] > 0)


def test_deadlock_breaking_frees_the_head_on_approach():
    """Head-on at a sphere: without the deadlock breaking (κ = 0) the braking filter stops the
    vehicle in front of it, at rest, safe, and the metrics say the goal was missed; with the
    default κ the same flight reaches the goal."""
    scenario = load_scenario("head_on")
    scenario.filter.braking.circulation = 0.0
    stuck, _ = fly(scenario)
    m = stuck.metrics
    assert m.safe and not m.reached_goal and m.final_goal_error > 3.0
    assert np.linalg.norm(stuck.logs["state"][3:6, -1]) < 0.05
    free, _ = fly(load_scenario("head_on"))
    assert free.metrics.safe and free.metrics.reached_goal
