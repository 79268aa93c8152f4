"""The compiled signed distances of :mod:`tcbf_drake.core.shapes` against Drake's
``ComputeSignedDistanceToPoint`` (value and gradient), their curvature terms against finite
differences along lines, and the motion of moving shapes against a finite-difference Lie
derivative in time."""

import numpy as np
import pytest
from pydrake.geometry import SceneGraph
from pydrake.systems.framework import DiagramBuilder
from scipy.optimize import brentq

from tcbf_drake.core.shapes import (
    BOX,
    CAPSULE,
    CYLINDER,
    ELLIPSOID,
    HALFSPACE,
    SHAPE_NAMES,
    SPHERE,
    ShapeSet,
    register_in_scene_graph,
    rotation_to,
    shape_from_spec,
)


def _random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _random_shapes(rng, count=4):
    kinds, centers, rots, dims = [], [], [], []
    for kind in (SPHERE, BOX, CYLINDER, CAPSULE, ELLIPSOID, HALFSPACE):
        for _ in range(count):
            kinds.append(kind)
            centers.append(rng.uniform(-2, 2, 3))
            rots.append(_random_rotation(rng))
            d = rng.uniform(0.2, 1.5, 3)
            if kind == SPHERE:
                d[1:] = 0
            elif kind in (CYLINDER, CAPSULE):
                d[2] = 0
            elif kind == HALFSPACE:
                d[:] = 0
            dims.append(d)
    return ShapeSet(kinds, centers, rots, dims)


def _drake_distances(shapes, points):
    """Drake's signed distances and gradients, one ``SceneGraph`` per shape (Drake 1.51
    segfaults registering several proximity half-spaces beside other shapes in one)."""
    out_d = np.full((len(points), len(shapes)), np.nan)
    out_g = np.full((len(points), len(shapes), 3), np.nan)
    for i in range(len(shapes)):
        one = ShapeSet(shapes.kinds[i : i + 1], shapes.centers[i : i + 1],
                       shapes.rotations[i : i + 1], shapes.dims[i : i + 1])  # fmt: skip
        builder = DiagramBuilder()
        sg = builder.AddSystem(SceneGraph())
        register_in_scene_graph(sg, one)
        diagram = builder.Build()
        root = diagram.CreateDefaultContext()  # kept alive: the subsystem context is a view
        query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(root))
        for k, p in enumerate(points):
            (r,) = query.ComputeSignedDistanceToPoint(p)
            out_d[k, i] = r.distance
            out_g[k, i] = r.grad_W.ravel()
    return out_d, out_g


def _ellipsoid_reference(shapes, i, p):
    """The distance to ellipsoid ``i`` by SciPy's ``brentq`` on the Lagrange multiplier."""
    q = shapes.rotations[i].T @ (p - shapes.centers[i])
    a = shapes.dims[i]
    t = brentq(lambda t: np.sum((a * q / (t + a * a)) ** 2) - 1.0, 0.0, 1e4, xtol=1e-15)
    return np.linalg.norm(q - a * a * q / (t + a * a))


def test_distances_and_gradients_equal_drakes_query_outside_every_shape():
    """Every shape to 1e-9 against Drake, but the ellipsoid: Drake's ellipsoid distance is an
    approximation (up to 60 µm long here, its gradient off by up to 1e-3); the ellipsoid is
    checked to 1e-9 against an independent root find (SciPy), its gradient against central
    differences of that, and loosely against Drake."""
    rng = np.random.default_rng(7)
    shapes = _random_shapes(rng)
    points = rng.uniform(-5, 5, (300, 3))
    ref_d, ref_g = _drake_distances(shapes, points)
    ell = np.asarray(shapes.kinds) == ELLIPSOID
    for k, p in enumerate(points):
        s, n, _, _ = shapes.geometry(p, np.zeros(3))
        outside = ref_d[k] > 1e-6
        exact = outside & ~ell
        assert np.allclose(s[exact], ref_d[k][exact], atol=1e-9, rtol=0)
        assert np.allclose(n[exact], ref_g[k][exact], atol=1e-7, rtol=0)
        # Drake's nearest point on an ellipsoid is not quite the nearest: its distance is
        # never shorter than the exact one, and longer by at most 1e-4 relative
        gap = ref_d[k][outside & ell] - s[outside & ell]
        assert np.all(gap >= -1e-12) and np.all(gap <= 1e-4 * (1 + s[outside & ell]))
        assert np.allclose(n[outside & ell], ref_g[k][outside & ell], atol=5e-3, rtol=0)
        for i in np.flatnonzero(outside & ell):
            assert s[i] == pytest.approx(_ellipsoid_reference(shapes, i, p), abs=1e-9)
            fd = [
                (
                    _ellipsoid_reference(shapes, i, p + 1e-6 * e)
                    - _ellipsoid_reference(shapes, i, p - 1e-6 * e)
                )
                / 2e-6
                for e in np.eye(3)
            ]
            assert np.allclose(n[i], fd, atol=1e-6)
    # every kind was hit outside, many times
    hits = [(ref_d[:, np.asarray(shapes.kinds) == kind] > 0).sum() for kind in range(6)]
    assert min(hits) > 100


def test_inside_the_sign_agrees_with_drakes_and_the_value_too_for_exact_shapes():
    rng = np.random.default_rng(3)
    shapes = _random_shapes(rng)
    points = rng.uniform(-2.5, 2.5, (400, 3))
    ref_d, _ = _drake_distances(shapes, points)
    inside_hits = 0
    for k, p in enumerate(points):
        s = shapes.distance(p)
        inside = ref_d[k] < -1e-6
        inside_hits += int(inside.sum())
        assert np.all(s[inside] < 0)
        exact = inside & (np.asarray(shapes.kinds) != ELLIPSOID)
        assert np.allclose(s[exact], ref_d[k][exact], atol=1e-9, rtol=0)
    assert inside_hits > 50


def test_inflation_subtracts_from_the_distance():
    rng = np.random.default_rng(1)
    shapes = _random_shapes(rng, count=1)
    grown = shapes.with_inflation(0.3)
    for p in rng.uniform(-4, 4, (20, 3)):
        assert np.allclose(grown.distance(p), shapes.distance(p) - 0.3, atol=1e-12)


def test_curvature_term_is_the_second_derivative_along_the_velocity():
    """κ = vᵀ H v = d²/dτ² sd(p + τ v) (exact for every shape but the ellipsoid, where κ = 0
    is a lower bound)."""
    rng = np.random.default_rng(11)
    shapes = _random_shapes(rng, count=3)
    h = 1e-4
    checked = np.zeros(6, dtype=int)
    for _ in range(400):
        p, v = rng.uniform(-5, 5, 3), rng.normal(size=3)
        s0, _, _, kap = shapes.geometry(p, v)
        sp, sm = shapes.distance(p + h * v), shapes.distance(p - h * v)
        fd = (sp - 2 * s0 + sm) / h**2
        # a line that crosses a feature boundary within ±h gives a meaningless difference:
        # compare only where the one-sided first differences agree with the gradient
        _, n, u, _ = shapes.geometry(p, v)
        slope_p, slope_m = (sp - s0) / h, (s0 - sm) / h
        smooth = (np.abs(slope_p - slope_m) < 50 * h * (1 + np.abs(fd))) & (s0 > 1e-3)
        for i in np.flatnonzero(smooth):
            if shapes.kinds[i] == ELLIPSOID:
                assert kap[i] == 0.0 and fd[i] > -1e-3  # the lower bound of a convex shape
            else:
                assert kap[i] == pytest.approx(fd[i], abs=2e-3, rel=2e-3), SHAPE_NAMES[
                    shapes.kinds[i]
                ]
            checked[shapes.kinds[i]] += 1
        assert np.allclose(-u, n @ v, atol=1e-12)
    assert checked.min() > 100


def test_moving_shapes_rows_match_a_finite_difference_in_time():
    """For a moving shape ṡ = −u (the approach speed of the relative velocity) and s̈ = n·a + κ
    along a straight-line, constant-acceleration motion of the vehicle."""
    rng = np.random.default_rng(5)
    base = _random_shapes(rng, count=1)
    vel = rng.normal(size=(len(base), 3))
    moving = ShapeSet(base.kinds, base.centers, base.rotations, base.dims, velocities=vel)
    h = 1e-4
    for _ in range(200):
        p0, v0, a = rng.uniform(-5, 5, 3), rng.normal(size=3), rng.normal(size=3)
        t0 = rng.uniform(0, 2)

        def s_at(tau, p0=p0, v0=v0, a=a, t0=t0):
            return moving.distance(p0 + v0 * tau + 0.5 * a * tau**2, t0 + tau)

        s0, n, u, kap = moving.geometry(p0, v0, t0)
        d1 = (s_at(h) - s_at(-h)) / (2 * h)
        d2 = (s_at(h) - 2 * s0 + s_at(-h)) / h**2
        ok = (s0 > 1e-2) & (moving.kinds != ELLIPSOID)
        slope_p, slope_m = (s_at(h) - s0) / h, (s0 - s_at(-h)) / h
        ok &= np.abs(slope_p - slope_m) < 50 * h * (1 + np.abs(d2))
        assert np.allclose(-u[ok], d1[ok], atol=1e-6)
        assert np.allclose((n @ a + kap)[ok], d2[ok], atol=3e-3, rtol=3e-3)


def test_a_path_interpolates_and_holds_its_ends():
    shapes = ShapeSet(
        [SPHERE],
        [[0, 0, 0]],
        [np.eye(3)],
        [[0.5, 0, 0]],
        paths=[([1.0, 3.0, 4.0], [[0, 0, 0], [2, 0, 0], [2, 2, 0]])],
    )
    assert np.allclose(shapes.center_at(0.0), [[0, 0, 0]])
    assert np.allclose(shapes.center_at(2.0), [[1, 0, 0]])
    assert np.allclose(shapes.center_at(3.5), [[2, 1, 0]])
    assert np.allclose(shapes.center_at(9.0), [[2, 2, 0]])
    # the approach speed includes the path's velocity (1 m/s along x between t = 1 and 3)
    _, _, u, _ = shapes.geometry([3.0, 0, 0], [0, 0, 0], 2.0)
    assert u[0] == pytest.approx(1.0)
    _, _, u, _ = shapes.geometry([3.0, 0, 0], [0, 0, 0], 5.0)
    assert u[0] == pytest.approx(0.0)


def test_specs_are_read_and_bad_ones_name_the_field():
    kind, c, R, d, _ = shape_from_spec(
        {"shape": "box", "center": [1, 2, 3], "size": [0.4, 2, 3], "rpy_deg": [0, 0, 90]}
    )
    assert kind == BOX and np.allclose(d, [0.2, 1, 1.5]) and np.allclose(R[:, 0], [0, 1, 0])
    kind, c, R, _, _ = shape_from_spec(
        {"shape": "halfspace", "point": [0, 0, 3], "normal": [0, 0, -1]}
    )
    assert kind == HALFSPACE and np.allclose(R[:, 2], [0, 0, -1]) and np.allclose(c, [0, 0, 3])
    with pytest.raises(ValueError, match=r"o\.size: expected 3 positive numbers"):
        shape_from_spec({"shape": "box", "center": [0, 0, 0], "size": [1, 0, 1]}, "o")
    with pytest.raises(ValueError, match="unit vector"):
        shape_from_spec({"shape": "halfspace", "point": [0, 0, 0], "normal": [0, 0, 2]})
    with pytest.raises(ValueError, match="expected one of"):
        shape_from_spec({"shape": "torus", "center": [0, 0, 0]})
    with pytest.raises(ValueError, match="increasing times"):
        ShapeSet([SPHERE], [[0, 0, 0]], [np.eye(3)], [[1, 0, 0]], paths=[([1, 1], [[0] * 3] * 2)])
    assert np.allclose(rotation_to([0, 1, 0]) @ [0, 0, 1], [0, 1, 0])


def test_outline_points_span_the_shape_and_the_shell():
    """The outline's points are in the shape (on its surface, or inside for a capsule's inner
    half-spheres), so their convex hull is in it; grown, they stay in the shell and reach it."""
    rng = np.random.default_rng(9)
    shapes = _random_shapes(rng, count=2)
    for i in range(len(shapes)):
        pts = shapes.outline_points(i)
        if shapes.kinds[i] == HALFSPACE:
            assert len(pts) == 0
            continue
        sd = np.array([shapes.distance(p)[i] for p in pts])
        assert np.all(sd <= 1e-9) and np.sum(np.abs(sd) < 1e-9) >= 8, SHAPE_NAMES[shapes.kinds[i]]
        grown = np.array([shapes.distance(p)[i] for p in shapes.outline_points(i, inflation=0.3)])
        assert np.all(grown <= 0.3 + 1e-9) and grown.max() > 0.29  # within the shell, reaching it
