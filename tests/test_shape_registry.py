"""The obstacle-shape registry (:func:`tcbf_drake.core.shapes.register_obstacle_shape`): a toy
shape defined only here (a square pyramid) is validated from a scenario, measured against an
independent reference (a QP over the convex combinations of its vertices, and Drake's
signed-distance query in the navigation diagram's SceneGraph), and flown by the default
filter through a world whose straight nominal runs through it, without touching the package.
"""

import numpy as np
import pytest
from pd_controller import CascadedPd
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.solvers import MathematicalProgram, Solve

from tcbf_drake.builder import MakeNavigationDiagram
from tcbf_drake.core import shapes as shapes_module
from tcbf_drake.core.shapes import (
    MESH,
    register_obstacle_shape,
    registered_shapes,
    unregister_obstacle_shape,
)
from tcbf_drake.scenario import ScenarioError, load_scenario
from tcbf_drake.simulate import fly


def pyramid_vertices(entry):
    """A square pyramid in its own frame: the base ``size[0] × size[1]`` at ``z = −size[2]/2``,
    the apex at ``z = +size[2]/2``."""
    a, b, h = (0.5 * float(x) for x in entry.size)
    if min(a, b, h) <= 0.0:
        raise ValueError(f"size: a pyramid needs 3 positive sizes, got {list(entry.size)}")
    base = [[sx * a, sy * b, -h] for sx in (-1, 1) for sy in (-1, 1)]
    return np.array(base + [[0.0, 0.0, h]])


@pytest.fixture
def pyramid():
    """``pyramid`` registered for the test, and removed after it."""
    register_obstacle_shape("pyramid", pyramid_vertices, fields=("size", "rpy_deg"))
    yield
    unregister_obstacle_shape("pyramid")


WORLD = """
name: through_a_pyramid
bounds: {{lower: [0, 0, 0], upper: [10, 10, 4]}}
start: [1.0, 5.0, 1.2]
goal: [8.0, 5.0, 1.2]
obstacles:
  - {{shape: pyramid, center: [4.5, 5.0, 1.25], size: {size}, rpy_deg: [0, 0, 20]{extra}}}
duration: 9.0
planner: {{algorithm: straight, v_max: 1.5, a_max: 2.0}}
"""


def _world(tmp_path, size="[1.6, 1.6, 2.5]", extra=""):
    path = tmp_path / "pyramid.yaml"
    path.write_text(WORLD.format(size=size, extra=extra))
    return path


def _reference_distance(V, p):
    """The distance [m] from ``p`` (outside) to the hull of ``V``: ``min ‖p − Vᵀλ‖``, ``λ`` in
    the simplex, solved by Drake's QP solver (independent of the compiled face planes)."""
    prog = MathematicalProgram()
    lam = prog.NewContinuousVariables(len(V), "lam")
    prog.AddBoundingBoxConstraint(0.0, 1.0, lam)
    prog.AddLinearEqualityConstraint(np.ones((1, len(V))), [1.0], lam)
    prog.AddQuadraticCost(2.0 * V @ V.T, -2.0 * V @ p, lam, is_convex=True)
    result = Solve(prog)
    assert result.is_success()
    return float(np.linalg.norm(p - V.T @ result.GetSolution(lam)))


def test_the_toy_shape_is_validated_from_a_scenario(pyramid, tmp_path):
    sc = load_scenario(_world(tmp_path))
    shapes = sc.obstacle_set()
    assert shapes.kinds.tolist() == [MESH] and len(shapes.hulls[0].vertices) == 5
    assert "pyramid" in registered_shapes()
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.size: every entry must be > 0"):
        load_scenario(_world(tmp_path, size="[1.6, -1.0, 2.5]"))
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.radius: a pyramid has no 'radius'"):
        load_scenario(_world(tmp_path, extra=", radius: 1.0"))
    unregister_obstacle_shape("pyramid")
    try:
        with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.shape: expected one of .*mesh"):
            load_scenario(_world(tmp_path))
    finally:
        register_obstacle_shape("pyramid", pyramid_vertices, fields=("size", "rpy_deg"))


def test_a_shape_whose_vertices_are_flat_is_one_line(pyramid, tmp_path):
    register_obstacle_shape(
        "pyramid", lambda e: np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]),
        fields=("size", "rpy_deg"), replace=True,
    )  # fmt: skip
    with pytest.raises(
        ScenarioError, match=r"obstacles\[0\]: the pyramid shape's vertices: .*flat"
    ):
        load_scenario(_world(tmp_path))


def test_registration_errors_are_typed(pyramid):
    with pytest.raises(ValueError, match="'box' is a shipped shape"):
        register_obstacle_shape("box", pyramid_vertices)
    with pytest.raises(ValueError, match="lower-case letters"):
        register_obstacle_shape("Pyr amid", pyramid_vertices)
    with pytest.raises(TypeError, match="vertices must be callable"):
        register_obstacle_shape("wedge", 3)
    with pytest.raises(ValueError, match=r"unknown fields \['file'\]"):
        register_obstacle_shape("wedge", pyramid_vertices, fields=("file",))
    with pytest.raises(ValueError, match="'pyramid' is already registered"):
        register_obstacle_shape("pyramid", pyramid_vertices)
    with pytest.raises(KeyError, match="no shape 'wedge'"):
        unregister_obstacle_shape("wedge")
    assert "wedge" not in registered_shapes()


def test_the_distance_and_its_gradient_against_independent_references(pyramid, tmp_path):
    sc = load_scenario(_world(tmp_path))
    shapes = sc.obstacle_set()
    entry = sc.obstacles[0]  # the vertices placed by the test itself, not by the package
    R = RotationMatrix(RollPitchYaw(np.radians(entry.rpy_deg))).matrix()
    V = pyramid_vertices(entry) @ R.T + np.asarray(entry.center)
    rng = np.random.default_rng(11)
    checked = 0
    for p in rng.uniform([2.5, 3.0, -0.5], [6.5, 7.0, 3.5], (60, 3)):
        s, n, _, _ = shapes.geometry(p, np.zeros(3))
        if s[0] <= 0.05:  # inside or on it: the QP reference is the distance outside
            continue
        assert abs(s[0] - _reference_distance(V, p)) <= 1e-6
        h = 1e-6  # the normal is the distance's gradient (central differences)
        fd = [(shapes.distance(p + h * e)[0] - shapes.distance(p - h * e)[0]) / (2 * h)
              for e in np.eye(3)]  # fmt: skip
        assert np.allclose(n[0], fd, atol=1e-5)
        checked += 1
    assert checked >= 30


def test_drakes_query_equals_the_toy_shapes_compiled_distance(pyramid, tmp_path):
    sc = load_scenario(_world(tmp_path))
    nav = MakeNavigationDiagram(sc, geometry=True)
    assert set(nav.obstacle_geometry.geometry_ids) == {0}
    ctx = nav.diagram.CreateDefaultContext()
    query = nav.diagram.GetOutputPort("geometry_query").Eval(nav.diagram.GetMyContextFromRoot(ctx))
    gid = nav.obstacle_geometry.geometry_ids[0]
    shapes = sc.obstacle_set()
    for p in np.random.default_rng(12).uniform([2.0, 3.0, 0.0], [7.0, 7.0, 3.0], (40, 3)):
        (r,) = [r for r in query.ComputeSignedDistanceToPoint(p) if r.id_G == gid]
        assert abs(r.distance - shapes.distance(p)[0]) <= 1e-9


@pytest.mark.parametrize("controller", ["se3", "pd"])
def test_the_default_filter_flies_around_the_toy_shape(pyramid, tmp_path, controller):
    """With the SE(3) controller and with the test suite's PD (no ``a_nom``)."""
    sc = load_scenario(_world(tmp_path))
    assert sc.filter.formulation == "braking"
    ctrl = (lambda params, scenario: CascadedPd(params)) if controller == "pd" else controller
    nominal, _ = fly(sc, controller=ctrl, use_filter=False)
    assert nominal.metrics.collided and nominal.metrics.min_clearance_true < -0.3
    result, _ = fly(sc, controller=ctrl)
    m = result.metrics
    assert not m.collided and m.min_clearance_true > 0.0
    assert m.min_clearance_inflated >= -1e-3
    assert m.qp_failures == 0 and m.slack_ticks == 0 and m.reached_goal
    # the clearance is the pyramid's: recomputed from the logged positions (minus the body)
    P = result.logs["state"][0:3].T
    clear = float(sc.obstacle_set().distances(P, 0.0).min()) - sc.vehicle_params().body_radius
    assert abs(clear - m.min_clearance_true) < 1e-9


def test_the_registry_holds_nothing_after_the_fixture():
    assert "pyramid" not in shapes_module.registered_shapes()


def test_certify_samples_the_toy_shapes_level_set(pyramid, tmp_path):
    """The default formulation's rows over its thrust-vector set hold on the pyramid's inflated
    level set (certify draws states on it like on the shipped shapes')."""
    from tcbf_drake.certify import certify

    sc = load_scenario(_world(tmp_path))
    report, doc = certify(sc, "braking", samples=1500, seed=3, falsify_starts=2)
    assert doc["rows"]["shapes"] == 1 and doc["samples"] >= 1500
    assert doc["violations"] == 0 and not doc["violated"]
