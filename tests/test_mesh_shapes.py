"""Mesh obstacles (the convex hull of a Wavefront ``.obj``): the compiled distance, normal and
curvature term against Drake's ``ComputeSignedDistanceToPoint`` on the same ``Convex`` shape,
against the closed-form box for a cube mesh, and against second differences along lines; the
scenario entry, its validation, and a flight that keeps the inflated hull."""

import dataclasses
import textwrap

import numpy as np
import pytest
from pydrake.geometry import SceneGraph
from pydrake.systems.framework import DiagramBuilder

from tcbf_drake.core.shapes import (
    BOX,
    MAX_HULL_FACES,
    MESH,
    ConvexHull,
    ShapeSet,
    mesh_hull,
    register_in_scene_graph,
)
from tcbf_drake.scenario import ScenarioError, load_scenario, validate_scenario


def _rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _write_obj(path, vertices, faces=None):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in vertices]
    if faces is None:  # any triangles: the obstacle is the hull of the vertices
        faces = ConvexHull(vertices).triangles
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _meshes(rng, count=3):
    """Random convex polytopes (hulls of 12–40 random points), rotated and placed."""
    hulls = [ConvexHull(rng.normal(size=(rng.integers(12, 40), 3)) * rng.uniform(0.3, 1.2, 3))
             for _ in range(count)]  # fmt: skip
    return ShapeSet([MESH] * count, rng.uniform(-1.5, 1.5, (count, 3)),
                    [_rotation(rng) for _ in range(count)], np.zeros((count, 3)),
                    hulls=hulls)  # fmt: skip


def _drake_query(shapes):
    """Drake's ``QueryObject`` over ``shapes``, with the diagram and context it views (keep
    all three: the query dangles once the diagram is collected)."""
    builder = DiagramBuilder()
    sg = builder.AddSystem(SceneGraph())
    register_in_scene_graph(sg, shapes)
    diagram = builder.Build()
    root = diagram.CreateDefaultContext()
    return (diagram, root), sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(root))


def test_distances_and_normals_equal_drakes_on_the_same_convex_shape():
    rng = np.random.default_rng(4)
    shapes = _meshes(rng)
    keep, query = _drake_query(shapes)  # noqa: F841 (keeps the diagram alive)
    hits = {"outside": 0, "inside": 0}
    for p in rng.uniform(-3, 3, (800, 3)):
        s, n, _, _ = shapes.geometry(p, np.zeros(3))
        ref = sorted(query.ComputeSignedDistanceToPoint(p, 100.0), key=lambda r: r.id_G.get_value())
        assert len(ref) == len(shapes)
        for i, r in enumerate(ref):
            if r.distance > 1e-6:
                assert s[i] == pytest.approx(r.distance, abs=1e-9)
                assert np.allclose(n[i], r.grad_W.ravel(), atol=1e-7)
                hits["outside"] += 1
            elif r.distance < -1e-6:
                assert s[i] == pytest.approx(r.distance, abs=1e-9)
                hits["inside"] += 1
    assert hits["outside"] > 1000 and hits["inside"] > 50


def test_a_cube_mesh_is_the_closed_form_box(tmp_path):
    """The hull of a cube's 8 corners gives the box's distance, normal and κ (faces, edges and
    corners) to rounding, for a rotated, translated cube and random velocities."""
    half = np.array([0.4, 0.7, 0.25])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    hull = ConvexHull.from_obj(_write_obj(tmp_path / "cube.obj", corners))
    assert len(hull.planes) == 6  # the 12 triangles merged into the cube's faces
    rng = np.random.default_rng(2)
    R, c = _rotation(rng), np.array([0.5, -0.2, 1.0])
    mesh = ShapeSet([MESH], [c], [R], [[0, 0, 0]], inflation=0.3, hulls=[hull])
    box = ShapeSet([BOX], [c], [R], [half], inflation=0.3)
    for _ in range(500):
        p, v = c + rng.uniform(-2, 2, 3), rng.normal(size=3)
        gm, gb = mesh.geometry(p, v), box.geometry(p, v)
        for a, b in zip(gm, gb, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-9)


def test_the_curvature_term_is_the_second_derivative_along_the_velocity():
    rng = np.random.default_rng(9)
    shapes = _meshes(rng, count=4)
    h = 1e-4
    checked = {"face": 0, "edge or vertex": 0}
    for _ in range(1500):
        p, v = rng.uniform(-4, 4, 3), rng.normal(size=3)
        s0, n, u, kap = shapes.geometry(p, v)
        sp, sm = shapes.distance(p + h * v), shapes.distance(p - h * v)
        fd = (sp - 2 * s0 + sm) / h**2
        smooth = (np.abs((sp - s0) / h - (s0 - sm) / h) < 50 * h * (1 + np.abs(fd))) & (s0 > 1e-3)
        # the nearest feature must not change within ±h (κ jumps where it does)
        kp, km = shapes.geometry(p + h * v, v)[3], shapes.geometry(p - h * v, v)[3]
        smooth &= (np.abs(kp - kap) < 1e-2 * (1 + kap)) & (np.abs(km - kap) < 1e-2 * (1 + kap))
        smooth &= (kp == 0.0) == (kap == 0.0)
        for i in np.flatnonzero(smooth):
            assert kap[i] == pytest.approx(fd[i], abs=2e-3, rel=2e-3)
            checked["face" if kap[i] == 0.0 else "edge or vertex"] += 1
        assert np.allclose(-u, n @ v, atol=1e-12)
    assert checked["face"] > 100 and checked["edge or vertex"] > 100


def test_the_grown_hull_contains_the_inflated_shell():
    rng = np.random.default_rng(5)
    hull = ConvexHull(rng.normal(size=(20, 3)))
    grown = hull.grown(0.3)
    shapes = ShapeSet([MESH], [[0, 0, 0]], [np.eye(3)], [[0, 0, 0]], hulls=[hull])
    # every vertex of the grown polytope is at least 0.3 m from the hull, and its faces are
    # the hull's moved out by 0.3 m
    assert np.all(shapes.distances(grown.vertices, 0.0) >= 0.3 - 1e-9)
    assert len(grown.planes) == len(hull.planes)


def test_bad_meshes_are_refused_with_the_reason(tmp_path):
    flat = _write_obj(tmp_path / "flat.obj", [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
                      [[0, 1, 2], [1, 3, 2]])  # fmt: skip
    with pytest.raises(ValueError, match="flat"):
        ConvexHull.from_obj(flat)
    with pytest.raises(ValueError, match="cannot read"):
        ConvexHull.from_obj(tmp_path / "missing.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match="bad.obj"):
        ConvexHull.from_obj(bad)
    with pytest.raises(ValueError, match="expected a Wavefront .obj"):
        ConvexHull.from_obj(tmp_path / "shelf.stl")
    a = np.linspace(0, 2 * np.pi, MAX_HULL_FACES, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])
    with pytest.raises(ValueError, match="faces, at most"):
        ConvexHull(np.vstack([ring + [0, 0, 1], ring - [0, 0, 1]]))


def _scenario_with(tmp_path, entry: str):
    text = textwrap.dedent(f"""\
        name: mesh_world
        bounds: {{lower: [0, 0, 0], upper: [10, 10, 4]}}
        start: [1.0, 5.0, 1.5]
        goal: [9.0, 5.0, 1.5]
        duration: 14.0
        planner: {{algorithm: straight}}
        obstacles:
          - {entry}
        """)
    path = tmp_path / "mesh_world.yaml"
    path.write_text(text)
    return load_scenario(str(path))


@pytest.fixture
def shelf(tmp_path):
    """A slanted block (a prism) as an .obj file: 0.5 × 1.6 × 3 m, its top cut at an angle."""
    v = [[-0.25, -0.8, -1.5], [0.25, -0.8, -1.5], [0.25, 0.8, -1.5], [-0.25, 0.8, -1.5],
         [-0.25, -0.8, 1.0], [0.25, -0.8, 1.5], [0.25, 0.8, 1.5], [-0.25, 0.8, 1.0]]  # fmt: skip
    return _write_obj(tmp_path / "shelf.obj", v)


def test_a_mesh_entry_loads_and_bad_entries_exit_with_the_field(tmp_path, shelf):
    s = _scenario_with(tmp_path, f"{{shape: mesh, file: {shelf}, center: [5, 5, 1.5], "
                                 "rpy_deg: [0, 0, 20]}")  # fmt: skip
    shapes = s.shape_set()
    assert shapes.kinds.tolist() == [MESH] and len(shapes.hulls[0].planes) == 6
    assert s.obstacles[0].top() == pytest.approx(1.5 + shapes.hulls[0].radius)
    assert mesh_hull(str(shelf)) is shapes.hulls[0]  # read once per file version
    cases = {
        "{shape: mesh, center: [5, 5, 1.5]}": r"obstacles\[0\]\.file: expected a mesh file",
        f"{{shape: mesh, file: {tmp_path}/none.obj, center: [5, 5, 1.5]}}": "cannot read",
        f"{{shape: mesh, file: {shelf}, scale: 0, center: [5, 5, 1.5]}}": r"obstacles\[0\]\.scale",
        f"{{shape: mesh, file: {shelf}, radius: 1, center: [5, 5, 1.5]}}": "a mesh has no 'radius'",
        f"{{shape: box, file: {shelf}, size: [1, 1, 1], center: [5, 5, 1.5]}}": "has no 'file'",
        f"{{shape: mesh, file: {shelf}, scale: 3, center: [1.5, 5, 1.5]}}": "start",
        f"{{shape: mesh, file: {shelf}, scale: 1e6, center: [5, 5, 1.5]}}": "a vertex lies",
    }
    for entry, message in cases.items():
        with pytest.raises(ScenarioError, match=message):
            validate_scenario(_scenario_with(tmp_path, entry))


@pytest.mark.slow
def test_a_flight_through_a_mesh_keeps_its_inflated_hull(tmp_path, shelf):
    """The straight nominal runs through the shelf; the filtered flight goes around it and
    keeps the inflated hull (clearance from the compiled distance, checked against Drake's
    query on the logged positions), and reaches the goal."""
    from tcbf_drake.simulate import fly

    s = _scenario_with(tmp_path, f"{{shape: mesh, file: {shelf}, center: [5, 5, 1.5], "
                                 "rpy_deg: [0, 0, 20]}")  # fmt: skip
    validate_scenario(s)
    nominal = fly(s, use_filter=False, reuse=False).metrics
    flight = fly(s, reuse=False)
    m = flight.metrics
    assert nominal.collided and not m.collided and m.safe
    assert m.min_clearance_inflated >= -1e-3 and m.reached_goal
    assert m.slack_ticks == 0 and m.qp_failures == 0
    params = s.vehicle_params()
    X = np.asarray(flight.logs["state"])[0:3].T[::25]
    keep, query = _drake_query(s.shape_set())  # noqa: F841
    drake = np.array([query.ComputeSignedDistanceToPoint(p, 100.0)[0].distance for p in X])
    assert np.min(drake) - params.body_radius == pytest.approx(m.min_clearance_true, abs=2e-2)
    assert np.all(drake - params.body_radius > 0)
    assert dataclasses.replace(s, obstacles=[]).shape_set().kinds.size == 0
