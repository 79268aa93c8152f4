"""Shapes and moving obstacles through the library: the braking rows (Python and compiled), a
finite-difference Lie derivative along moving obstacles, certify on the shapes' level sets,
the scenario's typed errors, RRT*'s checks, the metrics' clearances against Drake's query, and
the replay's drawing of moving obstacles."""

import numpy as np
import pytest

from tcbf_drake.builder import plan_nominal
from tcbf_drake.core.braking import BrakingBarrier
from tcbf_drake.core.shapes import BOX, CAPSULE, CYLINDER, HALFSPACE, SPHERE, ShapeSet
from tcbf_drake.factories import make_braking
from tcbf_drake.metrics import clearances
from tcbf_drake.nominal.planner import segment_shapes_clear
from tcbf_drake.safety.braking_tick import braking_rows
from tcbf_drake.scenario import ScenarioError, load_scenario

YAML = """
name: shapes_test
bounds: {{lower: [0, 0, 0], upper: [10, 10, 4]}}
start: [1.0, 5.0, 1.5]
goal: [9.0, 5.0, 1.5]
obstacles:
{obstacles}
planner: {{algorithm: straight}}
"""


def scenario_with(tmp_path, obstacles: str, extra: str = ""):
    path = tmp_path / "s.yaml"
    path.write_text(YAML.format(obstacles=obstacles) + extra)
    return load_scenario(path)


def _moving_barrier(rng):
    kinds = [SPHERE, BOX, CYLINDER, CAPSULE, HALFSPACE]
    R = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in kinds]
    R = [r * np.sign(np.linalg.det(r)) for r in R]
    dims = [[0.4, 0, 0], [0.3, 0.5, 0.8], [0.3, 0.6, 0], [0.2, 0.7, 0], [0, 0, 0]]
    shapes = ShapeSet(kinds, rng.uniform(3, 7, (5, 3)), R, dims, inflation=0.35,
                      velocities=rng.normal(size=(5, 3)))  # fmt: skip
    return BrakingBarrier(
        [[5.0, 5.0, 2.0]], [0.8], [[0, 0, 1.0]], [0.35], a_brake=3.0, k=2.0, epsilon=1.0,
        shapes=shapes, reaction=0.1,
    )  # fmt: skip


def test_the_rows_time_derivative_matches_a_finite_difference_along_moving_shapes():
    """ḃ1 (B2), with the shapes' velocities in the approach speed, against a central difference
    of b1 along p(τ) = p + vτ + ½aτ², v(τ) = v + aτ, t + τ."""
    rng = np.random.default_rng(4)
    bar = _moving_barrier(rng)
    h, checked = 1e-5, 0
    for _ in range(300):
        p, v, a, t = (
            rng.uniform(0, 10, 3),
            rng.normal(size=3),
            rng.normal(size=3),
            rng.uniform(0, 3),
        )

        def b1(tau, p=p, v=v, a=a, t=t):
            return bar.value(p + v * tau + 0.5 * a * tau**2, v + a * tau, t + tau)

        fd = (b1(h) - b1(-h)) / (2 * h)
        ref = bar.time_derivative(p, v, a, t)
        s = bar.geometry(p, v, t)[0]
        # a feature boundary crossed within ±h makes the difference meaningless; skip those
        smooth = np.abs((b1(h) - b1(0)) / h - (b1(0) - b1(-h)) / h) < 1e-3
        ok = smooth & (s > -0.3)
        assert np.allclose(ref[ok], fd[ok], atol=2e-4, rtol=1e-4)
        checked += int(ok[2:].sum())
    assert checked > 1000


def test_compiled_rows_equal_the_python_rows_with_shapes():
    rng = np.random.default_rng(8)
    bar = _moving_barrier(rng)
    n = bar.num_rows
    for _ in range(200):
        x2 = np.zeros(18)
        x2[0:6] = np.concatenate([rng.uniform(0, 10, 3), rng.normal(size=3)])
        t = float(rng.uniform(0, 5))
        A, b, b1 = np.empty((n, 3)), np.empty(n), np.empty(n)
        braking_rows(x2, t, bar.centers, bar.radii, bar.normals, bar.offsets,
                     *bar.shapes.kernel_data(), bar.a_brake, bar.k, bar.epsilon, bar.sigma,
                     bar.reaction, A, b, b1)  # fmt: skip
        A0, b0, b10 = bar.rows(x2[0:3], x2[3:6], t=t)
        np.testing.assert_allclose(A, A0, atol=1e-12)
        np.testing.assert_allclose(b, b0, atol=1e-10)
        np.testing.assert_allclose(b1, b10, atol=1e-12)


def test_the_formulation_reads_time_for_moving_obstacles(tmp_path):
    s = scenario_with(tmp_path, "  - {center: [5, 9, 1.5], radius: 0.4, velocity: [0, -1, 0]}")
    form = make_braking(s, s.vehicle_params())
    assert form.time_varying
    x2 = np.zeros(18)
    x2[0:3] = [5.0, 5.0, 1.5]
    x2[6] = x2[10] = x2[14] = 1.0
    far = form.rows(x2, t=0.0)[2][-1]
    near = form.rows(x2, t=3.5)[2][-1]
    assert far > 2.5 and near < 0.2  # the sphere came from 4 m to 0.5 m
    static = scenario_with(tmp_path, "  - {shape: box, center: [5, 7, 1.5], size: [1, 1, 1]}")
    assert not make_braking(static, static.vehicle_params()).time_varying


@pytest.mark.parametrize(("name", "shapes"), [("moving_door", 3), ("shapes_low_ceiling", 2)])
def test_certify_samples_the_shapes_level_sets_and_finds_no_violation(name, shapes):
    """Every sample drawn for a shape's row is on that row's level set (a draw inside the
    un-inflated shape, which cannot be moved onto it, is dropped: kept, it had certify report
    a violation under the ceiling at a state inside it)."""
    from tcbf_drake.certify import braking_rows as certify_braking
    from tcbf_drake.certify import certify

    s = load_scenario(name)
    problem = certify_braking(s, s.vehicle_params(), "rotor")
    assert problem.notes["rows"]["shapes"] == shapes
    rng = np.random.default_rng(0)
    box = {"speed_max": 3.0, "tilt_max_deg": 60.0, "rate_max": 2.0}
    X, _, rows = problem.sample(3000, rng, box)
    form = make_braking(s, s.vehicle_params())
    first_shape = form.barrier.num_spheres + len(form.barrier.offsets)
    on_shapes = rows >= first_shape
    assert on_shapes.sum() > 300
    for x, i in zip(X[on_shapes], rows[on_shapes], strict=True):
        assert abs(form.barrier.value(x[0:3], x[3:6])[i]) < 1e-9  # on its level set
        A, b = problem.rows(x)
        # the row is feasible in the thrust-vector set: a = (a_b + ε) n_i meets it
        n = A[i] / np.linalg.norm(A[i])
        a = (form.barrier.a_brake + form.barrier.epsilon) * n
        assert A[i] @ a >= b[i] - 1e-9
        assert np.all(problem.G @ a <= problem.h + 1e-9)
    report, doc = certify(s, "braking", samples=3000)
    assert report.violations == 0 and doc["violations"] == 0, doc["worst"]


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ("  - {shape: box, center: [5, 5, 1], size: [1, 1, 1], radius: 1}",
         "a box has no 'radius'"),
        ("  - {shape: box, center: [5, 5, 1], size: [1, 0, 1]}", r"size: every entry must be > 0"),
        ("  - {shape: cylinder, center: [5, 5, 1], radius: 0.2}", r"length: must be in \(0"),
        ("  - {shape: ellipsoid, center: [5, 5, 1], radii: [1, 1]}", "radii: expected 3"),
        ("  - {shape: halfspace, point: [0, 0, 3], normal: [0, 0, -2]}", "unit vector"),
        ("  - {shape: torus, center: [5, 5, 1]}", "shape: expected one of"),
        ("  - {center: [5, 5, 1], radius: 0.3, velocity: [0, 1e4, 0]}", "within ±1000 m/s"),
        ("  - {radius: 0.3, path: {times: [0, 2, 1],\n"
         "      positions: [[5, 5, 1], [5, 6, 1], [5, 7, 1]]}}",
         "path.times: must increase"),
        ("  - {radius: 0.3, path: {times: [0, 2], positions: [[5, 5, 1]]}}",
         "2 times and 1 positions"),
        ("  - {center: [5, 5, 1], radius: 0.3,\n"
         "      path: {times: [0, 1], positions: [[5, 5, 1], [5, 6, 1]]}}",
         "either center or path"),
        ("  - {shape: box, center: [1, 5, 1.5], size: [0.2, 0.2, 0.2]}",
         r"start: \[1.0, 5.0, 1.5\] is inside inflated obstacle obstacles\[0\] \(a box"),
        ("  - {shape: halfspace, point: [0, 0, 1.7], normal: [0, 0, -1]}",
         "inside inflated obstacle obstacles"),
    ],
)  # fmt: skip
def test_bad_obstacles_are_typed_errors_that_name_the_field(tmp_path, entry, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_with(tmp_path, entry)


def test_shapes_need_the_braking_acceleration_or_paper_formulation(tmp_path):
    with pytest.raises(ScenarioError, match="braking, acceleration and paper formulations only"):
        scenario_with(tmp_path, "  - {shape: box, center: [5, 5, 1], size: [1, 1, 1]}",
                      "filter: {formulation: backstep}\n")  # fmt: skip
    ok = scenario_with(tmp_path, "  - {shape: box, center: [5, 5, 1], size: [1, 1, 1]}",
                       "filter: {formulation: acceleration}\n")  # fmt: skip
    assert ok.filter.formulation == "acceleration"
    ok = scenario_with(tmp_path, "  - {shape: box, center: [5, 5, 1], size: [1, 1, 1]}",
                       "filter: {formulation: paper}\n")  # fmt: skip
    assert ok.filter.formulation == "paper"
    with pytest.raises(ScenarioError, match="a moving sphere is flown by the braking"):
        scenario_with(tmp_path, "  - {center: [5, 5, 1], radius: 0.3, velocity: [1, 0, 0]}",
                      "filter: {formulation: backstep}\n")  # fmt: skip


def test_segment_check_is_conservative_and_tight():
    """Against dense sampling: a segment the check calls clear is clear at every sample, and
    one that is clear by more than the resolution is called clear."""
    rng = np.random.default_rng(2)
    shapes = ShapeSet([BOX, CYLINDER], [[5, 5, 1], [3, 3, 1]], [np.eye(3)] * 2,
                      [[0.5, 0.5, 0.5], [0.3, 0.5, 0]], inflation=0.35)  # fmt: skip
    agree = 0
    for _ in range(300):
        a, b = rng.uniform(0, 8, 3), rng.uniform(0, 8, 3)
        dense = shapes.distances(a + np.linspace(0, 1, 2001)[:, None] * (b - a), 0.0).min()
        verdict = segment_shapes_clear(a, b, shapes)
        if verdict:
            assert dense > 0.0
        if dense > 1e-2:
            assert verdict
        agree += int(verdict == (dense > 0))
    assert agree > 280


def test_rrt_star_plans_through_the_doorway_clear_of_the_walls():
    s = load_scenario("shapes_doorway")
    params = s.vehicle_params()
    plan = plan_nominal(s, params)
    shapes = s.shape_set(params.body_radius + s.planner.margin)
    w = plan.waypoints
    assert all(segment_shapes_clear(w[k], w[k + 1], shapes) for k in range(len(w) - 1))
    # the straight line would go through the wall: the plan does not
    assert not segment_shapes_clear(np.array(s.start), np.array(s.goal), shapes)


def test_clearances_equal_drakes_signed_distance(tmp_path):
    from pydrake.geometry import SceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from tcbf_drake.core.shapes import register_in_scene_graph

    s = load_scenario("shapes_poles")
    params = s.vehicle_params()
    rng = np.random.default_rng(1)
    P = rng.uniform([0, 0, 0.5], [10, 10, 3.5], (50, 3))
    true, infl = clearances(s, params, P)
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    _, ids = register_in_scene_graph(sg, s.shape_set())
    diagram = builder.Build()
    root = diagram.CreateDefaultContext()
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(root))
    col = {gid: j for j, gid in enumerate(ids)}
    for k, p in enumerate(P):
        for r in query.ComputeSignedDistanceToPoint(p):
            assert true[k, col[r.id_G]] == pytest.approx(r.distance - params.body_radius, abs=1e-9)
    np.testing.assert_allclose(infl, true - s.filter.margin)


def test_replay_draws_the_shapes_and_moves_the_moving_ones():
    from pydrake.geometry import Meshcat

    from tcbf_drake.simulate import fly
    from tcbf_drake.viz import LEGEND, animate_flights, draw_scene

    class Recording:  # records what animate_flights sets, frame by frame
        def __init__(self):
            self.transforms = {}

        def frame(self, t):
            return int(round(32.0 * t))

        def SetTransform(self, frame, path, X):
            self.transforms.setdefault(path, {})[frame] = X

        def SetProperty(self, frame, path, prop, value):
            pass

    s = load_scenario("moving_crossing")
    s.duration = 3.0
    result, nav = fly(s)
    meshcat = Meshcat()
    draw_scene(meshcat, s, nav)
    path = f"{LEGEND['obstacles']}/shape_0"
    assert meshcat.HasPath(f"{path}/shape") and meshcat.HasPath(f"{LEGEND['shells']}/shape_0")
    anim = Recording()
    drawn = animate_flights(meshcat, anim, s, nav, {"filtered": result})
    assert drawn["moving_obstacles"] == 1
    poses = anim.transforms[path]
    first, last = poses[min(poses)], poses[max(poses)]
    # the sphere starts at y = 10.8 and moves at −1 m/s (a frame shows the last sample at or
    # before its time, within 1/32 s)
    for frame, pose in ((min(poses), first), (max(poses), last)):
        np.testing.assert_allclose(pose.translation(), [5.0, 10.8 - frame / 32.0, 2.0],
                                   atol=1.0 / 32.0)  # fmt: skip
    assert last.translation()[1] < 8.0
    assert len(poses) >= 90
    static = load_scenario("shapes_poles")
    draw_scene(meshcat, static, plan_only(static))
    assert meshcat.HasPath(f"{LEGEND['obstacles']}/shape_8/shape")


def plan_only(scenario):
    from types import SimpleNamespace

    return SimpleNamespace(params=scenario.vehicle_params(), plan=plan_nominal(scenario))


def test_a_replay_of_many_obstacles_draws_those_nearest_the_path_and_every_moving_one():
    from tcbf_drake.scenario import Obstacle
    from tcbf_drake.viz import REPLAY_MAX_OBSTACLES, drawn_obstacles

    s = load_scenario("head_on")
    rng = np.random.default_rng(3)
    s.bounds.upper = [60.0, 60.0, 4.0]
    far = [Obstacle(center=[*rng.uniform(12, 60, 2), 2.0], radius=0.2) for _ in range(600)]
    mover = Obstacle(center=[50.0, 50.0, 2.0], radius=0.3, velocity=[0.0, -1.0, 0.0])
    s.obstacles = s.obstacles + far + [mover]
    spheres, shapes = drawn_obstacles(s, plan_only(s))
    assert len(spheres) == REPLAY_MAX_OBSTACLES and shapes == {0}  # the mover, far as it is
    assert 0 in spheres  # head_on's sphere sits on the path
    d = np.linalg.norm(s.centers[:, :2] - [5.0, 5.0], axis=1)
    assert int(np.argmax(d)) not in spheres
    few = load_scenario("moving_door")
    assert drawn_obstacles(few, plan_only(few)) == (set(), {0, 1, 2})


@pytest.mark.parametrize("formulation", ["backstep"])
def test_a_sphere_only_formulation_set_from_python_refuses_shapes(formulation):
    """Set after loading (no validation), the sphere-only formulations refuse at build time
    instead of flying past the shapes."""
    from tcbf_drake.builder import MakeNavigationDiagram

    s = load_scenario("shapes_poles")
    s.filter.formulation = formulation
    with pytest.raises(ValueError, match="static spheres only; obstacles\\[0\\] is a cylinder"):
        MakeNavigationDiagram(s)


def test_the_views_draw_the_shapes_and_their_shells():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.patches import Polygon

    from tcbf_drake.figures import figure_views

    s = load_scenario("shapes_poles")
    fig = figure_views(s, plan_only(s), {})
    polygons = [p for ax in fig.axes for p in ax.patches if isinstance(p, Polygon)]
    assert len(polygons) == 2 * 2 * len(s.obstacles)  # two views, the pole and its shell
