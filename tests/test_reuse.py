"""Diagram reuse in :func:`tcbf_drake.simulate.fly`: an equal flight flies the diagram built
before in a fresh context, and the flight is the same to the bit (with the default filter's
memory, the seeded disturbances and the sensor noise); a changed scenario, a meshcat or a
controller factory builds a new diagram."""

import copy
import dataclasses

import numpy as np
import pytest

from tcbf_drake import simulate
from tcbf_drake.scenario import load_scenario, set_param, validate_scenario
from tcbf_drake.simulate import fly

pytestmark = pytest.mark.slow

T = 6.0  # [s]: head_on's filter has engaged by then


def same_flight(a, b):
    assert a.logs.keys() == b.logs.keys()
    for key in a.logs.keys():
        np.testing.assert_array_equal(a.logs[key], b.logs[key], err_msg=key)
        np.testing.assert_array_equal(a.logs.t(key), b.logs.t(key), err_msg=key)
    ma, mb = (dataclasses.asdict(m.metrics) for m in (a, b))
    for key in ("wall_time", "real_time_factor"):
        ma.pop(key, None), mb.pop(key, None)
    assert ma == mb


def disturbed():
    sc = load_scenario("head_on")
    for key, value in (
        ("disturbances.wind.mean", "0,2,0"),
        ("disturbances.wind.gust_sigma", "2"),
        ("disturbances.sensor_noise.velocity", "0.05"),
        ("disturbances.delay_ticks", "3"),
    ):
        set_param(sc, key, value)
    validate_scenario(sc)
    return sc


@pytest.mark.parametrize("make", [lambda: load_scenario("head_on"), disturbed])
def test_an_equal_flight_reuses_the_diagram_and_is_the_same(make, monkeypatch):
    monkeypatch.setattr(simulate, "_REUSED", simulate.OrderedDict())  # (other files' flights)
    fresh, nav0 = fly(make(), duration=T, reuse=False)
    first, nav1 = fly(make(), duration=T)
    again, nav2 = fly(make(), duration=T)  # a new but equal scenario object
    assert nav2 is nav1 and nav1 is not nav0
    assert fresh.metrics.intervention_fraction > 0  # the filter (and its memory) took part
    same_flight(fresh, first)
    same_flight(first, again)


def test_what_is_not_reused():
    sc = load_scenario("head_on")
    _, nav1 = fly(sc, duration=T)
    sc.filter.braking.k_brake = 3.0  # changed in place: another world of the shape
    _, nav2 = fly(sc, duration=T)
    assert nav2 is not nav1 and nav2.diagram is nav1.diagram
    assert nav2.filter.world_of(_context_of(nav2)).formulation.barrier.k == 3.0
    sc.filter.rate = 250.0  # the filter's configuration: another shape, a new diagram
    _, nav3 = fly(validate_scenario(sc), duration=T)
    assert nav3.diagram is not nav1.diagram
    sc.filter.braking.thrust_ceiling = 1.5  # another input set: built anew
    _, nav4 = fly(validate_scenario(sc), duration=T)
    assert nav4.diagram is not nav3.diagram and nav4.world is None
    _, nav5 = fly(sc, duration=T, controller=lambda params, scenario: _lqr(params))
    assert nav5.diagram is not nav4.diagram
    assert fly(sc, duration=T, use_filter=False).nav.diagram is not nav4.diagram
    assert len(simulate._REUSED) <= simulate.REUSE_CAPACITY


def _context_of(nav):
    """A context of ``nav``'s diagram with its world put in (what simulate does)."""
    ctx = nav.diagram.CreateDefaultContext()
    nav.set_world(ctx)
    return nav.filter.GetMyContextFromRoot(ctx)


def _lqr(params):
    from tcbf_drake.nominal.lqr import LqrController

    return LqrController(params)


# -- worlds of one shape: one diagram, the world in the context ---------------------------------


def _moved(name, dy, formulation=None):
    """``name`` with every centred obstacle moved by ``dy`` [m] along y and the start by
    ``dy/2``: another world of the same shape."""
    sc = copy.deepcopy(load_scenario(name))
    sc.name = f"{name}_{round(100 * dy)}cm"
    for o in sc.obstacles:
        if o.center:
            o.center = [o.center[0], o.center[1] + dy, o.center[2]]
    sc.start = [sc.start[0], sc.start[1] + dy / 2, sc.start[2]]
    if formulation is not None:
        sc.filter.formulation = formulation
    return validate_scenario(sc)


WORLD_CASES = [
    ("head_on", None, "se3"),  # the default (braking): its compiled tick
    ("head_on", "acceleration", "lqr"),
    ("head_on", "paper", "se3"),
    ("head_on", "backstep", "se3"),
    ("shapes_poles", None, "lqr"),  # shapes
    ("moving_door", None, "se3"),  # a moving obstacle (the rows read the time)
]


@pytest.mark.parametrize(("name", "formulation", "controller"), WORLD_CASES)
def test_another_world_of_the_shape_flies_the_same_diagram_as_a_fresh_one(
    name, formulation, controller
):
    """World B flown in the diagram built for world A equals B flown in a diagram built for B,
    to the bit; and B's flight is not A's (the world really changed)."""
    a, b = _moved(name, 0.0, formulation), _moved(name, 0.35, formulation)
    first, nav_a = fly(a, duration=4.0, controller=controller)
    second, nav_b = fly(b, duration=4.0, controller=controller)
    fresh, nav_f = fly(b, duration=4.0, controller=controller, reuse=False)
    assert nav_b.diagram is nav_a.diagram and nav_f.diagram is not nav_a.diagram
    assert nav_b.world is not None and nav_b.scenario is b and nav_b.plan is not nav_a.plan
    same_flight(fresh, second)
    assert not np.array_equal(first.logs["state"], second.logs["state"])
    # the record's world is what was flown: its start, its transfer
    np.testing.assert_array_equal(second.logs["state"][0:3, 0], b.start)
    assert nav_b.transfer is not nav_a.transfer
    # the record's formulation and reference are the world's, as the fresh diagram's are
    assert nav_b.formulation is not nav_a.formulation
    assert nav_b.formulation.num_rows == nav_f.filter.formulation.num_rows
    for t in np.linspace(-0.5, nav_f.plan.trajectory.end_time() + 0.5, 41):
        np.testing.assert_array_equal(nav_b.reference(t), nav_f.source.evaluate(t))
    # flying A again in the same diagram gives A's flight (the context, not the system, changed)
    again, nav_a2 = fly(a, duration=4.0, controller=controller)
    assert nav_a2.diagram is nav_a.diagram
    same_flight(first, again)


def test_many_worlds_build_one_diagram(monkeypatch):
    """Six worlds of one shape, planned by RRT* (the campaign's case: a plan per world): one
    diagram is built; a world of another shape (one obstacle more) builds a second."""
    from tcbf_drake.builder import plan_nominal

    built = []
    make = simulate.MakeNavigationDiagram

    def counting(*args, **kwargs):
        built.append(1)
        return make(*args, **kwargs)

    monkeypatch.setattr(simulate, "MakeNavigationDiagram", counting)
    monkeypatch.setattr(simulate, "_REUSED", simulate.OrderedDict())
    for k in range(6):
        sc = _moved("forest_b", 0.05 * k)
        result, nav = fly(sc, duration=1.0, plan=plan_nominal(sc))
        assert result.metrics.sim_time > 0.9 and nav.scenario is sc
    assert len(built) == 1
    more = _moved("forest_b", 0.0)
    more.obstacles.append(dataclasses.replace(more.obstacles[0], center=[5.0, 9.0, 3.5]))
    more = validate_scenario(more)
    fly(more, duration=1.0)
    assert len(built) == 2


def test_make_world_refuses_another_shape():
    _, nav = fly(load_scenario("head_on"), duration=1.0)
    other = load_scenario("forest_b")  # other obstacles
    with pytest.raises(ValueError, match="not of this navigation diagram's shape"):
        nav.make_world(other)
    sc = load_scenario("head_on")
    sc.filter.formulation = "acceleration"
    with pytest.raises(ValueError, match="shape"):
        nav.make_world(validate_scenario(sc))
    with pytest.raises(TypeError, match="NavigationWorld"):
        nav.with_world(other)


def test_sixty_worlds_in_one_process_leave_no_system_behind(monkeypatch):
    """60 flights of 60 different worlds of one shape (the sphere, start and goal moved at
    random): one navigation diagram is built, and the number of live Drake systems does not
    grow from the second flight on (pydrake frees no Python LeafSystem, so every diagram
    built would stay: the RSS numbers are in benchmarks/results/flight_memory.md)."""
    import gc

    from pydrake.systems.framework import System

    monkeypatch.setattr(simulate, "_REUSED", simulate.OrderedDict())
    rng = np.random.default_rng(7)
    live = []
    for k in range(60):
        sc = load_scenario("head_on")
        sc.name = f"head_on_{k}"
        dy = rng.uniform(-2.0, 2.0)
        sc.obstacles[0].center = [rng.uniform(4.0, 6.0), 5.0 + dy, 2.0]
        sc.start, sc.goal = [1.0, 5.0 + dy, 2.0], [9.0, 5.0 + dy + rng.uniform(-0.3, 0.3), 2.0]
        sc.planner.algorithm = "straight"  # the plan is world data either way; RRT* is slow
        flight = fly(validate_scenario(sc), duration=0.2)
        assert flight.nav.scenario.name == sc.name
        del flight
        if k in (0, 59):  # a heap walk costs more than a flight
            gc.collect()
            live.append(sum(isinstance(o, System) for o in gc.get_objects()))
    assert len(simulate._REUSED) == 1
    assert live[-1] == live[0], f"live Drake systems grew {live[0]} -> {live[-1]}"


def test_the_disturbances_seed_is_world_data(monkeypatch):
    """Seeded wind gusts and sensor noise: a world with another seed (and its sphere moved)
    flies the diagram built for the first, and equals a fresh diagram's flight to the bit;
    another seed draws other gusts."""
    monkeypatch.setattr(simulate, "_REUSED", simulate.OrderedDict())
    a = disturbed()
    b = disturbed()
    b.disturbances.seed = 5
    b.obstacles[0].center = [5.0, 5.3, 2.0]
    validate_scenario(b)
    first, nav_a = fly(a, duration=3.0)
    second, nav_b = fly(b, duration=3.0)
    fresh, _ = fly(b, duration=3.0, reuse=False)
    assert nav_b.diagram is nav_a.diagram and nav_b.world.seed == 5
    same_flight(fresh, second)
    assert not np.array_equal(first.logs["wind"], second.logs["wind"])
