"""The world's obstacles in the navigation diagram's SceneGraph (tcbf_drake.obstacle_geometry):
Drake's signed-distance query on the exported ``geometry_query`` port equals the compiled
distances the filter and the metrics use, for static and moving obstacles at several times,
in the built world and in another world put into a reused diagram's context; a
``MeshcatVisualizer`` on that port draws them."""

import numpy as np
import pytest

from tcbf_drake.builder import MakeNavigationDiagram
from tcbf_drake.core.shapes import ELLIPSOID, HALFSPACE
from tcbf_drake.scenario import load_scenario, validate_scenario


def _query(nav, root_context, t):
    root_context.SetTime(t)
    return nav.diagram.GetOutputPort("geometry_query").Eval(
        nav.diagram.GetMyContextFromRoot(root_context)
    )


def _check(nav, root_context, scenario, rng, times=(0.0, 2.0, 5.5)):
    """Drake's distances from random points equal the compiled ones of ``scenario``'s
    obstacles, per geometry (the ellipsoid to Drake's own approximation)."""
    shapes = scenario.obstacle_set()
    by_id = {gid: i for i, gid in nav.obstacle_geometry.geometry_ids.items()}
    lo, hi = np.asarray(scenario.bounds.lower), np.asarray(scenario.bounds.upper)
    checked = 0
    for t in times:
        query = _query(nav, root_context, t)
        for p in rng.uniform(lo, hi, (40, 3)):
            ref = shapes.distance(p, t)
            for r in query.ComputeSignedDistanceToPoint(p):
                i = by_id.get(r.id_G)
                if i is None:  # the vehicle's own model
                    continue
                tol = 1e-4 if shapes.kinds[i] == ELLIPSOID else 1e-9
                assert abs(r.distance - ref[i]) <= tol, (t, p, i, r.distance, ref[i])
                checked += 1
    return checked


def test_drakes_query_equals_the_compiled_distances_static_and_moving():
    rng = np.random.default_rng(4)
    sc = load_scenario("moving_door")  # two static walls and a door on a path
    nav = MakeNavigationDiagram(sc, geometry=True)
    assert set(nav.obstacle_geometry.geometry_ids) == {0, 1, 2}
    ctx = nav.diagram.CreateDefaultContext()
    assert _check(nav, ctx, sc, rng) == 3 * 40 * 3
    # the door moves: at 0 s it is beside the doorway, at 2 s in it
    shapes = sc.obstacle_set()
    p = np.array([5.4, 5.0, 1.5])
    assert shapes.distance(p, 0.0)[2] > 1.0 and shapes.distance(p, 2.0)[2] < 0.0


def test_every_shape_kind_is_registered_but_the_half_space():
    rng = np.random.default_rng(5)
    for name in ("shapes_meshes", "shapes_low_ceiling", "shapes_ellipsoid", "forest_demo"):
        sc = load_scenario(name)
        nav = MakeNavigationDiagram(sc, geometry=True)
        kinds = sc.obstacle_set().kinds
        registered = set(nav.obstacle_geometry.geometry_ids)
        assert registered == {i for i, k in enumerate(kinds) if k != HALFSPACE}, name
        _check(nav, nav.diagram.CreateDefaultContext(), sc, rng, times=(0.0,))


def _moved(sc, rng):
    """``sc`` with every obstacle moved and resized a little (a world of the same shape)."""
    other = validate_scenario(load_scenario(sc.name))
    for o in other.obstacles:
        if o.path is not None:
            o.path.positions = [[x + 0.3, y - 0.2, z] for x, y, z in o.path.positions]
        elif o.center:
            o.center = [c + d for c, d in zip(o.center, rng.uniform(-0.3, 0.3, 3), strict=True)]
        if o.size:
            o.size = [s * 1.2 for s in o.size]
        if o.radius:
            o.radius *= 0.8
    other.name = sc.name + "_moved"
    return validate_scenario(other)


@pytest.mark.parametrize("name", ["moving_door", "forest_demo"])
def test_a_reused_diagram_answers_for_the_world_it_flies(name):
    """``set_world`` puts another world of the same shape into a context: Drake's query then
    answers for it (ChangeShape on the SceneGraph's context), and a context of the built
    world still answers for the built one."""
    rng = np.random.default_rng(6)
    sc = validate_scenario(load_scenario(name))
    nav = MakeNavigationDiagram(sc, geometry=True)
    other = _moved(sc, rng)
    flown = nav.with_world(nav.make_world(other))
    ctx = nav.diagram.CreateDefaultContext()
    flown.set_world(ctx)
    assert _check(flown, ctx, other, rng) > 0
    built = nav.diagram.CreateDefaultContext()
    assert _check(nav, built, sc, rng) > 0
    # and back again in the same context
    nav.with_world(nav.make_world(sc)).set_world(ctx)
    assert _check(nav, ctx, sc, rng) > 0


def test_another_kind_of_world_is_refused():
    sc = load_scenario("moving_door")
    nav = MakeNavigationDiagram(sc, geometry=True)
    ctx = nav.diagram.CreateDefaultContext()
    og = nav.obstacle_geometry
    with pytest.raises(ValueError, match="kinds, order and motion"):
        og.set_obstacles(og.GetMyMutableContextFromRoot(ctx), nav.scene_graph,
                         nav.scene_graph.GetMyMutableContextFromRoot(ctx),
                         load_scenario("forest_demo").obstacle_set())  # fmt: skip
    with pytest.raises(TypeError, match="expected a ShapeSet"):
        og.set_obstacles(og.GetMyMutableContextFromRoot(ctx), nav.scene_graph,
                         nav.scene_graph.GetMyMutableContextFromRoot(ctx), [1, 2])  # fmt: skip


def test_without_a_scene_graph_there_is_no_geometry_port():
    nav = MakeNavigationDiagram(load_scenario("head_on"))
    assert nav.scene_graph is None and nav.obstacle_geometry is None
    assert not nav.diagram.HasOutputPort("geometry_query")


def test_a_proximity_visualizer_on_the_query_port_draws_the_moving_door():
    """The user's recipe: the navigation diagram in a user's builder, a ``MeshcatVisualizer``
    with ``Role.kProximity`` on its ``geometry_query``; the door's frame moves in meshcat."""
    from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
    from pydrake.systems.framework import DiagramBuilder

    from tcbf_drake.simulate import simulate

    meshcat = Meshcat()
    builder = DiagramBuilder()
    sc = load_scenario("moving_door")
    nav = MakeNavigationDiagram(sc, builder=builder, geometry=True)
    MeshcatVisualizer.AddToBuilder(
        builder, nav.diagram.GetOutputPort("geometry_query"), meshcat,
        MeshcatVisualizerParams(role=Role.kProximity, prefix="obstacle geometry"),
    )  # fmt: skip
    root = builder.Build()
    simulate(nav, 0.1, diagram=root)
    for i in range(3):  # one meshcat object per obstacle, named by its frame
        assert meshcat.HasPath(f"obstacle geometry/obstacles[{i}]")
    # what the visualizer publishes: the door's pose in the world follows its path
    ctx = root.CreateDefaultContext()
    door = nav.obstacle_geometry.geometry_ids[2]
    at = {}
    for t in (0.0, 1.5, 4.0):
        ctx.SetTime(t)
        query = (
            root.GetSubsystemByName("navigation")
            .GetOutputPort("geometry_query")
            .Eval(root.GetSubsystemByName("navigation").GetMyContextFromRoot(ctx))
        )
        at[t] = query.GetPoseInWorld(door).translation().copy()  # a view into the cache
    np.testing.assert_allclose(at[0.0], [5.4, 7.5, 1.5], atol=1e-12)
    np.testing.assert_allclose(at[1.5], [5.4, 5.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(at[4.0], [5.4, 5.0, 1.5], atol=1e-12)
