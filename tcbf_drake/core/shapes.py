"""Convex obstacles beyond spheres — boxes, cylinders, capsules, ellipsoids and half-spaces —
static or moving, as signed distances with what a barrier's rows need of them.

**What a row needs.** Every shape ``K`` here is convex, so the signed distance ``sd(p)`` to it is
1-Lipschitz, continuously differentiable outside ``K`` with the unit gradient
``n = (p − q)/‖p − q‖`` (``q`` the nearest point of ``K``), and its Hessian ``H`` exists almost
everywhere and is positive semidefinite there. The inflated obstacle ``K ⊕ B_r`` (body radius +
margin ``r``) has the signed distance ``sd(p) − r`` exactly (the distance to a convex set minus
``r`` is the distance to its ``r``-neighbourhood, inside and out). For a shape translated
rigidly along ``c(t)`` with velocity ``v_o`` (and no rotation), ``sd(p, t) = sd₀(Rᵀ(p − c(t)))``,
so along ``ṗ = v``, ``v̇ = a``:

    ṡ = n·(v − v_o),    s̈ = n·(a − a_o) + κ,    κ = (v − v_o)ᵀ H (v − v_o) ≥ 0,        (S1)

the relative motion of a double integrator with a static obstacle when ``a_o = 0`` (constant
velocity; a piecewise-linear ``path`` is that on each segment). :func:`shape_geometry` returns
``(s, n, u, κ)`` with the approach speed ``u = −n·(v − v_o)``: exactly what the braking rows
(B3) of :mod:`tcbf_drake.core.braking` take, so every shape enters them unchanged.

**Where the distance is not smooth** (the edges and corners of a box, the rim of a cylinder)
``n`` is still continuous and ``H`` jumps. ``κ`` is the exact curvature term on each piece
(a face: 0; an edge or the rim: the level set's curvature across it; a corner: a sphere's), so
``b1`` is C¹ and absolutely continuous along a flight and the row, a condition on ``ṡ`` and
``s̈`` a.e., keeps ``b1 ≥ 0`` (the comparison lemma holds a.e.). For the ellipsoid ``κ = 0``,
a lower bound (``H ⪰ 0``): the row then asks for at least what the exact one asks, so it stays
valid and is conservative by the level set's curvature.

**Motion.** A constant ``velocity`` moves the centre as ``c(t) = c₀ + v_o t``; a ``path``
(times ``t_0 < … < t_P``, positions) interpolates linearly and holds the end positions before
``t_0`` and after ``t_P``. At a path's corners ``v_o`` jumps, so ``u`` and with it ``b1`` jump
(by the change of the braking distance): the certificate holds on each segment, not across a
corner where the obstacle turns toward the vehicle (say so with the path you give).

Shapes in their own frame (``R`` the rotation from it to the world, ``c`` its centre):
``sphere`` (radius), ``box`` (half extents), ``cylinder`` and ``capsule`` (radius, half length
along local z), ``ellipsoid`` (semi-axes), ``halfspace`` (the obstacle is ``z_local ≤ 0``: ``c``
a point of its plane, ``R e3`` the free side's normal). The compiled distances are checked
against Drake's ``QueryObject.ComputeSignedDistanceToPoint`` in the tests
(:func:`register_in_scene_graph` registers the same shapes), and the ``κ`` against finite
differences of ``sd`` along lines.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tcbf_drake.kernels import _jit, ldp_project

SPHERE, BOX, CYLINDER, CAPSULE, ELLIPSOID, HALFSPACE, MESH = range(7)
#: The shape names of a scenario's ``shape:`` field, by code.
SHAPE_NAMES = ("sphere", "box", "cylinder", "capsule", "ellipsoid", "halfspace", "mesh")

#: Most faces of a mesh obstacle's convex hull (after coplanar triangles are merged).
MAX_HULL_FACES = 256
#: Largest distance [m] of a mesh's vertex from its origin (after ``scale``).
MAX_MESH_EXTENT_M = 1e6
#: Largest mesh file read [bytes] and most vertices it may have.
MAX_MESH_BYTES = 16 * 2**20
MAX_MESH_VERTICES = 200_000


@_jit
def _box_local(q0, q1, q2, w0, w1, w2, h0, h1, h2):
    e0, e1, e2 = abs(q0) - h0, abs(q1) - h1, abs(q2) - h2
    s0 = 1.0 if q0 >= 0.0 else -1.0
    s1 = 1.0 if q1 >= 0.0 else -1.0
    s2 = 1.0 if q2 >= 0.0 else -1.0
    if e0 <= 0.0 and e1 <= 0.0 and e2 <= 0.0:  # inside: the nearest face
        if e0 >= e1 and e0 >= e2:
            return e0, s0, 0.0, 0.0, 0.0
        if e1 >= e2:
            return e1, 0.0, s1, 0.0, 0.0
        return e2, 0.0, 0.0, s2, 0.0
    d0, d1, d2 = s0 * max(e0, 0.0), s1 * max(e1, 0.0), s2 * max(e2, 0.0)
    d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    n0, n1, n2 = d0 / d, d1 / d, d2 / d
    # the nearest feature is a face (1 axis out), an edge (2) or a corner (3): κ is
    # (Σ_out w_i² − (n·w)²)/d, which is 0 on a face
    ww = 0.0
    if e0 > 0.0:
        ww += w0 * w0
    if e1 > 0.0:
        ww += w1 * w1
    if e2 > 0.0:
        ww += w2 * w2
    nw = n0 * w0 + n1 * w1 + n2 * w2
    return d, n0, n1, n2, max(0.0, ww - nw * nw) / d


@_jit
def _cylinder_local(q0, q1, q2, w0, w1, w2, R, L):
    rho = math.sqrt(q0 * q0 + q1 * q1)
    if rho > 0.0:
        r0, r1 = q0 / rho, q1 / rho
    else:
        r0, r1 = 1.0, 0.0
    sz = 1.0 if q2 >= 0.0 else -1.0
    er, ea = rho - R, abs(q2) - L
    wt = -r1 * w0 + r0 * w1  # the azimuthal component of w
    if er <= 0.0 and ea <= 0.0:  # inside
        if er >= ea:
            return er, r0, r1, 0.0, 0.0
        return ea, 0.0, 0.0, sz, 0.0
    if ea <= 0.0:  # the side: the level set curves around the axis only
        return er, r0, r1, 0.0, wt * wt / rho
    if er <= 0.0:  # a cap: flat
        return ea, 0.0, 0.0, sz, 0.0
    d = math.sqrt(er * er + ea * ea)  # the rim: a torus-like level set
    nr, nz = er / d, ea / d
    wb = -nz * (r0 * w0 + r1 * w1) + nr * sz * w2  # across the rim, in the meridian plane
    return d, nr * r0, nr * r1, nz * sz, wb * wb / d + (er / (d * rho)) * wt * wt


@_jit
def _capsule_local(q0, q1, q2, w0, w1, w2, R, L):
    zc = min(max(q2, -L), L)
    d0, d1, d2 = q0, q1, q2 - zc
    d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if d <= 0.0:
        return -R, 1.0, 0.0, 0.0, 0.0
    n0, n1, n2 = d0 / d, d1 / d, d2 / d
    nw = n0 * w0 + n1 * w1 + n2 * w2
    if abs(q2) < L:  # nearest to the axis segment's interior: a line's curvature
        ww = w0 * w0 + w1 * w1
    else:  # nearest to an end point: a sphere's
        ww = w0 * w0 + w1 * w1 + w2 * w2
    return d - R, n0, n1, n2, max(0.0, ww - nw * nw) / d


@_jit
def _ellipsoid_local(q0, q1, q2, a0, a1, a2):
    """The nearest point by Newton's method on the Lagrange multiplier ``t ≥ 0`` of
    ``x_i = a_i² y_i/(t + a_i²)`` (``F(t) = Σ(a_i y_i/(t + a_i²))² − 1``, convex and decreasing
    on ``t ≥ 0``: from ``t = 0`` the iterates rise monotonically to the root). Inside: the
    scaled radial estimate ``(‖y/a‖ − 1) min a`` (negative; the point is in collision), with the
    gradient of the scaled norm."""
    y0, y1, y2 = abs(q0), abs(q1), abs(q2)
    s0 = 1.0 if q0 >= 0.0 else -1.0
    s1 = 1.0 if q1 >= 0.0 else -1.0
    s2 = 1.0 if q2 >= 0.0 else -1.0
    g = (y0 / a0) ** 2 + (y1 / a1) ** 2 + (y2 / a2) ** 2
    if g <= 1.0:
        m = math.sqrt(g)
        gx, gy, gz = q0 / (a0 * a0), q1 / (a1 * a1), q2 / (a2 * a2)
        ng = math.sqrt(gx * gx + gy * gy + gz * gz)
        if ng <= 0.0:
            return -min(a0, min(a1, a2)), 0.0, 0.0, 1.0, 0.0
        return (m - 1.0) * min(a0, min(a1, a2)), gx / ng, gy / ng, gz / ng, 0.0
    A0, A1, A2 = a0 * a0, a1 * a1, a2 * a2
    t = 0.0
    for _ in range(200):
        r0, r1, r2 = a0 * y0 / (t + A0), a1 * y1 / (t + A1), a2 * y2 / (t + A2)
        F = r0 * r0 + r1 * r1 + r2 * r2 - 1.0
        dF = -2.0 * (r0 * r0 / (t + A0) + r1 * r1 / (t + A1) + r2 * r2 / (t + A2))
        step = -F / dF
        t += step
        if step <= 1e-15 * (1.0 + t):
            break
    x0, x1, x2 = A0 * y0 / (t + A0), A1 * y1 / (t + A1), A2 * y2 / (t + A2)
    d0, d1, d2 = y0 - x0, y1 - x1, y2 - x2
    d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if d <= 0.0:
        return 0.0, 0.0, 0.0, 1.0, 0.0
    return d, s0 * d0 / d, s1 * d1 / d, s2 * d2 / d, 0.0


@_jit
def _convex_local(q0, q1, q2, w0, w1, w2, planes, F):
    """``(sd, n (3), κ)`` of the convex polytope ``{x : n_j·x ≤ o_j}`` (``planes[:F]``, rows
    ``(n_j, o_j)``, unit ``n_j``) at ``q`` with relative velocity ``w``. Inside: the largest
    ``n_j·q − o_j`` (exact: the distance to the nearest face, negative). Outside: the nearest
    point ``x`` by least-distance programming (:func:`~tcbf_drake.kernels.ldp_project`), and
    the feature it lies on from the faces active there: one face (``κ = 0``), an edge with unit
    direction ``e`` (a line's curvature, ``κ = (‖w‖² − (n·w)² − (e·w)²)/d``) or a vertex (a
    point's, ``κ = (‖w‖² − (n·w)²)/d``). Should the projection fail, the largest plane
    distance, a lower bound of the distance, with ``κ = 0``."""
    best, jb = -np.inf, 0
    for j in range(F):
        e = planes[j, 0] * q0 + planes[j, 1] * q1 + planes[j, 2] * q2 - planes[j, 3]
        if e > best:
            best, jb = e, j
    if best <= 0.0:
        return best, planes[jb, 0], planes[jb, 1], planes[jb, 2], 0.0
    C = np.empty((F, 3))
    d = np.empty(F)
    for j in range(F):
        C[j, 0], C[j, 1], C[j, 2] = -planes[j, 0], -planes[j, 1], -planes[j, 2]
        d[j] = -planes[j, 3]
    u0 = np.empty(3)
    u0[0], u0[1], u0[2] = q0, q1, q2
    x = np.empty(3)
    if ldp_project(u0, C, d, x) != 0:
        return best, planes[jb, 0], planes[jb, 1], planes[jb, 2], 0.0
    d0, d1, d2 = q0 - x[0], q1 - x[1], q2 - x[2]
    dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if not dist >= best:  # rounding (the plane distance is a lower bound): keep the bound
        return best, planes[jb, 0], planes[jb, 1], planes[jb, 2], 0.0
    n0, n1, n2 = d0 / dist, d1 / dist, d2 / dist
    ww = w0 * w0 + w1 * w1 + w2 * w2
    nw = n0 * w0 + n1 * w1 + n2 * w2
    tol = 1e-7 * (1.0 + abs(x[0]) + abs(x[1]) + abs(x[2]))
    a, b, edge, vertex = -1, -1, False, False
    e0, e1, e2 = 0.0, 0.0, 0.0
    for j in range(F):
        if planes[j, 0] * x[0] + planes[j, 1] * x[1] + planes[j, 2] * x[2] - planes[j, 3] < -tol:
            continue  # not active at x
        if a < 0:
            a = j
        elif b < 0:
            c0 = planes[a, 1] * planes[j, 2] - planes[a, 2] * planes[j, 1]
            c1 = planes[a, 2] * planes[j, 0] - planes[a, 0] * planes[j, 2]
            c2 = planes[a, 0] * planes[j, 1] - planes[a, 1] * planes[j, 0]
            nc = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            if nc > 1e-6:
                b, edge = j, True
                e0, e1, e2 = c0 / nc, c1 / nc, c2 / nc
        elif abs(planes[j, 0] * e0 + planes[j, 1] * e1 + planes[j, 2] * e2) > 1e-6:
            vertex = True
            break
    if vertex:
        return dist, n0, n1, n2, max(0.0, ww - nw * nw) / dist
    if edge:
        ew = e0 * w0 + e1 * w1 + e2 * w2
        return dist, n0, n1, n2, max(0.0, ww - nw * nw - ew * ew) / dist
    return dist, n0, n1, n2, 0.0


@_jit
def _local(kind, q0, q1, q2, w0, w1, w2, d0, d1, d2):
    """``(sd, n (3), κ)`` of shape ``kind`` in its own frame at ``q`` with relative velocity
    ``w`` (module docstring)."""
    if kind == SPHERE:
        d = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
        if d <= 0.0:
            return -d0, 0.0, 0.0, 1.0, 0.0
        n0, n1, n2 = q0 / d, q1 / d, q2 / d
        nw = n0 * w0 + n1 * w1 + n2 * w2
        return d - d0, n0, n1, n2, max(0.0, w0 * w0 + w1 * w1 + w2 * w2 - nw * nw) / d
    if kind == BOX:
        return _box_local(q0, q1, q2, w0, w1, w2, d0, d1, d2)
    if kind == CYLINDER:
        return _cylinder_local(q0, q1, q2, w0, w1, w2, d0, d1)
    if kind == CAPSULE:
        return _capsule_local(q0, q1, q2, w0, w1, w2, d0, d1)
    if kind == ELLIPSOID:
        return _ellipsoid_local(q0, q1, q2, d0, d1, d2)
    return q2, 0.0, 0.0, 1.0, 0.0  # HALFSPACE


#: Columns of a shape's row in the packed float array (:meth:`ShapeSet.kernel_data`): the
#: centre (3), the rotation row-major (9), the sizes (3), the inflation (1), the velocity (3).
PACKED_COLUMNS = 19


@_jit
def _center_at(i, t, sf, si, pt, pp):
    """The centre and velocity of shape ``i`` at time ``t`` (module docstring, *Motion*)."""
    P = si[i, 1]
    if P == 0:
        return (sf[i, 0] + sf[i, 16] * t, sf[i, 1] + sf[i, 17] * t, sf[i, 2] + sf[i, 18] * t,
                sf[i, 16], sf[i, 17], sf[i, 18])  # fmt: skip
    if t <= pt[i, 0]:
        return pp[i, 0, 0], pp[i, 0, 1], pp[i, 0, 2], 0.0, 0.0, 0.0
    if t >= pt[i, P - 1]:
        return pp[i, P - 1, 0], pp[i, P - 1, 1], pp[i, P - 1, 2], 0.0, 0.0, 0.0
    j = 0
    while pt[i, j + 1] < t:
        j += 1
    dt = pt[i, j + 1] - pt[i, j]
    f = (t - pt[i, j]) / dt
    v0 = (pp[i, j + 1, 0] - pp[i, j, 0]) / dt
    v1 = (pp[i, j + 1, 1] - pp[i, j, 1]) / dt
    v2 = (pp[i, j + 1, 2] - pp[i, j, 2]) / dt
    return (pp[i, j, 0] + f * (pp[i, j + 1, 0] - pp[i, j, 0]),
            pp[i, j, 1] + f * (pp[i, j + 1, 1] - pp[i, j, 1]),
            pp[i, j, 2] + f * (pp[i, j + 1, 2] - pp[i, j, 2]), v0, v1, v2)  # fmt: skip


@_jit
def shape_geometry_one(i, p, v, t, sf, si, pt, pp, pf):
    """``(s, n0, n1, n2, u, κ)`` of shape ``i`` (:func:`shape_geometry`)."""
    c0, c1, c2, o0, o1, o2 = _center_at(i, t, sf, si, pt, pp)
    e0, e1, e2 = p[0] - c0, p[1] - c1, p[2] - c2
    r0, r1, r2 = v[0] - o0, v[1] - o1, v[2] - o2
    R00, R01, R02 = sf[i, 3], sf[i, 4], sf[i, 5]
    R10, R11, R12 = sf[i, 6], sf[i, 7], sf[i, 8]
    R20, R21, R22 = sf[i, 9], sf[i, 10], sf[i, 11]
    q0 = R00 * e0 + R10 * e1 + R20 * e2  # Rᵀ e
    q1 = R01 * e0 + R11 * e1 + R21 * e2
    q2 = R02 * e0 + R12 * e1 + R22 * e2
    w0 = R00 * r0 + R10 * r1 + R20 * r2
    w1 = R01 * r0 + R11 * r1 + R21 * r2
    w2 = R02 * r0 + R12 * r1 + R22 * r2
    if si[i, 0] == MESH:
        sd, m0, m1, m2, kap = _convex_local(q0, q1, q2, w0, w1, w2, pf[i], si[i, 2])
    else:
        sd, m0, m1, m2, kap = _local(si[i, 0], q0, q1, q2, w0, w1, w2,
                                     sf[i, 12], sf[i, 13], sf[i, 14])  # fmt: skip
    return (
        sd - sf[i, 15],
        R00 * m0 + R01 * m1 + R02 * m2,  # R n_local
        R10 * m0 + R11 * m1 + R12 * m2,
        R20 * m0 + R21 * m1 + R22 * m2,
        -(m0 * w0 + m1 * w1 + m2 * w2),
        kap,
    )


@_jit
def shape_geometry(p, v, t, sf, si, pt, pp, pf, out):
    """``(s, n, u, κ)`` of every shape into ``out`` (K, 6: ``s`` [m] to the shape inflated by
    its inflation, ``n`` (3), ``u = −n·(v − v_o)`` [m/s], ``κ`` [m/s²]) at position ``p``,
    velocity ``v`` and time ``t`` (module docstring, (S1)); ``sf, si, pt, pp, pf``:
    :meth:`ShapeSet.kernel_data`."""
    for i in range(si.shape[0]):
        g = shape_geometry_one(i, p, v, t, sf, si, pt, pp, pf)
        for j in range(6):
            out[i, j] = g[j]


def _rpy_matrix(rpy_deg) -> np.ndarray:
    from pydrake.math import RollPitchYaw

    return RollPitchYaw(np.radians(np.asarray(rpy_deg, dtype=float))).ToRotationMatrix().matrix()


def rotation_to(normal) -> np.ndarray:
    """A rotation whose third column is the unit ``normal`` (a half-space's frame)."""
    z = np.asarray(normal, dtype=float)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


class ConvexHull:
    """A convex polytope in a shape's frame: the hull of a mesh's vertices (qhull, through
    SciPy), as its vertices and its face planes ``n·x ≤ o`` (unit outward ``n``; the
    triangles of one plane merged into one face), which :func:`_convex_local` measures.

    Args:
        vertices: (V, 3) points [m], V ≥ 4, not all in one plane.

    Raises:
        ValueError: fewer than 4 or non-finite points, a flat set (no volume), a hull of more
            than :data:`MAX_HULL_FACES` faces.
    """

    def __init__(self, vertices):
        from scipy.spatial import ConvexHull as QHull
        from scipy.spatial import QhullError

        V = np.asarray(vertices, dtype=float).reshape(-1, 3)
        if len(V) < 4 or not np.all(np.isfinite(V)):
            raise ValueError(f"a convex hull needs at least 4 finite points, got {len(V)}")
        try:
            h = QHull(V)
        except QhullError:
            raise ValueError("the points are flat (their convex hull has no volume)") from None
        planes = np.column_stack([h.equations[:, :3], -h.equations[:, 3]])
        scale = max(1.0, float(np.max(np.abs(V))))
        key = np.round(planes / np.array([1.0, 1.0, 1.0, scale]), 9)
        _, first = np.unique(key, axis=0, return_index=True)
        self.planes = np.ascontiguousarray(planes[np.sort(first)])
        if len(self.planes) > MAX_HULL_FACES:
            raise ValueError(
                f"its convex hull has {len(self.planes)} faces, at most {MAX_HULL_FACES} "
                "(simplify the mesh)"
            )
        self.vertices = np.ascontiguousarray(V[h.vertices])
        self.triangles = h.simplices
        self._points = V
        self.radius = float(np.max(np.linalg.norm(self.vertices, axis=1)))

    @classmethod
    def from_obj(cls, path, scale: float = 1.0) -> ConvexHull:
        """The hull of a Wavefront ``.obj`` file's vertices (Drake's
        ``ReadObjToTriangleSurfaceMesh``), scaled by ``scale``; ``ValueError`` with the reason
        for a file that is missing, too large (:data:`MAX_MESH_BYTES`), unreadable, or has
        more than :data:`MAX_MESH_VERTICES` vertices."""
        from pathlib import Path

        from pydrake.geometry import ReadObjToTriangleSurfaceMesh

        path = Path(path)
        if path.suffix.lower() != ".obj":
            raise ValueError(f"expected a Wavefront .obj file, got {path.name!r}")
        try:
            size = path.stat().st_size
        except OSError as e:
            raise ValueError(f"cannot read {path}: {e.strerror}") from None
        if not path.is_file():
            raise ValueError(f"{path} is not a file")
        if size > MAX_MESH_BYTES:
            raise ValueError(f"{path} has {size} bytes, at most {MAX_MESH_BYTES}")
        try:
            mesh = ReadObjToTriangleSurfaceMesh(str(path), float(scale))
        except (RuntimeError, ValueError) as e:
            reason = " ".join(str(e).split())[:160]
            raise ValueError(f"cannot read {path.name} as a mesh: {reason}") from None
        if mesh.num_vertices() > MAX_MESH_VERTICES:
            raise ValueError(
                f"{path.name} has {mesh.num_vertices()} vertices, at most {MAX_MESH_VERTICES}"
            )
        try:
            return cls(np.array([mesh.vertex(k) for k in range(mesh.num_vertices())]))
        except ValueError as e:
            raise ValueError(f"{path.name}: {e}") from None

    def grown(self, r: float) -> ConvexHull:
        """The polytope with every face moved out by ``r`` [m] ≥ 0 (it contains the hull's
        ``r``-neighbourhood; their vertices by SciPy's half-space intersection)."""
        if r <= 0.0:
            return self
        from scipy.spatial import HalfspaceIntersection

        inner = self.vertices.mean(axis=0)
        hs = np.column_stack([self.planes[:, :3], -(self.planes[:, 3] + r)])
        return ConvexHull(HalfspaceIntersection(hs, inner).intersections)

    def obj_text(self) -> str:
        """The hull as a Wavefront ``.obj`` text (its vertices and triangles)."""
        lines = [f"v {x:.12g} {y:.12g} {z:.12g}" for x, y, z in self._points]
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in self.triangles]
        return "\n".join(lines) + "\n"

    def drake_shape(self, label: str = "hull"):
        """The hull as a ``pydrake.geometry.Convex`` (from memory, no file written)."""
        from pydrake.common import MemoryFile
        from pydrake.geometry import Convex, InMemoryMesh

        return Convex(InMemoryMesh(mesh_file=MemoryFile(self.obj_text(), ".obj", label)))


#: Hulls of mesh files already read: ``(path, size, mtime, scale) -> ConvexHull``.
_HULLS: dict = {}


def mesh_hull(file: str, scale: float = 1.0) -> ConvexHull:
    """The :class:`ConvexHull` of the mesh ``file`` (a ``package://tcbf_drake/...`` URI or a
    path, relative to the working folder) scaled by ``scale``, read once per file version."""
    from tcbf_drake.resources import resolve_uri

    try:
        path = resolve_uri(str(file)).resolve()
    except RuntimeError as e:
        raise ValueError(f"cannot resolve {file!r}: {' '.join(str(e).split())[:160]}") from None
    try:
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns, float(scale))
    except OSError:
        key = None
    if key is not None and key in _HULLS:
        return _HULLS[key]
    hull = ConvexHull.from_obj(path, scale)
    if key is not None:
        _HULLS[key] = hull
    return hull


#: The scenario fields a registered shape may read (``center`` always; motion is the entry's
#: ``velocity`` or ``path`` whatever the shape).
REGISTRABLE_FIELDS = ("center", "radius", "size", "length", "radii", "rpy_deg", "scale")

_NAME = re.compile(r"[a-z][a-z0-9_]{0,39}")


@dataclass(frozen=True)
class RegisteredShape:
    """An obstacle shape registered by :func:`register_obstacle_shape`.

    Attributes:
        name: the scenario's ``shape:`` value.
        vertices: ``vertices(entry) -> (V, 3)``: the polytope's vertices [m] in the shape's own
            frame, from the scenario entry (an :class:`~tcbf_drake.scenario.Obstacle`); a
            ``ValueError`` it raises becomes the scenario's exit-2 message.
        fields: the entry's fields it reads (with ``center``; ``rpy_deg`` turns the frame).
    """

    name: str
    vertices: Callable
    fields: tuple[str, ...]


#: name -> :class:`RegisteredShape`, in registration order.
_REGISTERED: dict[str, RegisteredShape] = {}


def register_obstacle_shape(
    name: str, vertices: Callable, fields=("center", "size", "rpy_deg"), *, replace: bool = False
) -> RegisteredShape:
    """Register an obstacle shape: a convex polytope whose vertices ``vertices(entry)`` computes
    from a scenario entry's ``fields``, so that ``{shape: name, ...}`` in a scenario is
    validated, flown by every formulation that flies shapes, measured, planned around, drawn
    and registered in ``SceneGraph`` like the shipped ones.

    The shape is the convex hull of the vertices (:class:`ConvexHull`), placed with its frame's
    origin at the entry's ``center`` (or its ``path``), turned by ``rpy_deg`` when ``fields``
    names it, and moving with the entry's ``velocity`` or ``path``. Its signed distance,
    normal and curvature term are the polytope's (the ``mesh`` kind's compiled
    ``_convex_local``, exact at faces, edges and corners: module docstring), so the rows of
    every formulation, the metrics' clearances, the planner's checks, certify's level sets and
    Drake's ``Convex`` geometry come from the one registration. A shape that is not a convex
    polytope (a torus, a curved shell) is not expressible here: its signed distance would need
    its own compiled branch in :func:`_local`; approximate it by a polytope that contains it.

    Args:
        name: lower-case letters, digits and ``_``, starting with a letter, at most 40
            characters; not a shipped shape.
        vertices: ``vertices(entry) -> array (V, 3)``, V ≥ 4 points not in one plane.
        fields: the entry's fields the shape reads, from :data:`REGISTRABLE_FIELDS`
            (``center`` is added); an entry that sets any other field is refused.
        replace: replace a shape already registered under ``name``.

    Raises:
        ValueError: a malformed or shipped name, an unknown field, a name already registered
            (without ``replace``).
        TypeError: ``vertices`` is not callable.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(
            "register_obstacle_shape: the name must be lower-case letters, digits and '_', "
            f"starting with a letter, at most 40 characters; got {name!r}"
        )
    if name in SHAPE_NAMES:
        raise ValueError(f"register_obstacle_shape: {name!r} is a shipped shape")
    if not callable(vertices):
        raise TypeError(
            "register_obstacle_shape: vertices must be callable (entry) -> (V, 3) vertices, "
            f"got {type(vertices).__name__}"
        )
    fields = tuple(dict.fromkeys(("center", *fields)))
    bad = [f for f in fields if f not in REGISTRABLE_FIELDS]
    if bad:
        raise ValueError(
            f"register_obstacle_shape: unknown fields {bad}; expected some of "
            f"{list(REGISTRABLE_FIELDS)}"
        )
    if name in _REGISTERED and not replace:
        raise ValueError(
            f"register_obstacle_shape: {name!r} is already registered; pass replace=True to "
            "replace it"
        )
    shape = RegisteredShape(name, vertices, fields)
    _REGISTERED[name] = shape
    return shape


def unregister_obstacle_shape(name: str) -> None:
    """Remove the shape registered under ``name`` (``KeyError`` if there is none)."""
    if name not in _REGISTERED:
        raise KeyError(f"unregister_obstacle_shape: no shape {name!r} is registered")
    del _REGISTERED[name]


def registered_shapes() -> dict[str, RegisteredShape]:
    """The registered shapes by name (a copy)."""
    return dict(_REGISTERED)


def _registered_hull(shape: RegisteredShape, spec, label: str) -> ConvexHull:
    """The :class:`ConvexHull` of a registered shape's entry; ``ValueError`` naming ``label``."""
    try:
        V = np.asarray(shape.vertices(spec), dtype=float)
    except ValueError as e:
        raise ValueError(f"{label}: {e}") from None
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(
            f"{label}: the {shape.name} shape's vertices must be an array (V, 3), got shape "
            f"{V.shape}"
        )
    try:
        hull = ConvexHull(V)
    except ValueError as e:
        raise ValueError(f"{label}: the {shape.name} shape's vertices: {e}") from None
    return _within_extent(hull, label, f"the {shape.name}'s origin")


def _within_extent(hull: ConvexHull, where: str, origin: str) -> ConvexHull:
    """``hull``, or ``ValueError`` (``where``: the message's field) if a vertex lies farther
    than :data:`MAX_MESH_EXTENT_M` from ``origin``."""
    if not hull.radius <= MAX_MESH_EXTENT_M:
        raise ValueError(
            f"{where}: a vertex lies {hull.radius:.3g} m from {origin}, at most "
            f"{MAX_MESH_EXTENT_M:g} m"
        )
    return hull


class ShapeSet:
    """Convex obstacles with optional motion, packed for the compiled rows.

    Args:
        kinds: (K,) codes (:data:`SHAPE_NAMES`).
        centers: (K, 3) centres at ``t = 0`` [m] (a half-space: a point of its plane).
        rotations: (K, 3, 3) rotations from each shape's frame to the world.
        dims: (K, 3) the shape's sizes [m] (module docstring; unused entries 0).
        inflation: scalar or (K,) [m]: ``s`` is the distance to the shape inflated by it.
        velocities: (K, 3) constant velocities [m/s] (default 0).
        paths: per shape ``None`` or ``(times (P,), positions (P, 3))``, P ≥ 2 (a path
            replaces the centre and the velocity).
        labels: per shape a name for messages (default ``shapes[i]``).
        hulls: per shape ``None`` or, for a ``mesh``, its :class:`ConvexHull` in the shape's
            frame (its ``dims[0]`` is then the hull's bounding radius about the frame's origin).

    Raises:
        ValueError: shapes of inconsistent sizes, unknown kinds, non-finite numbers, a
            non-positive size, a path whose times do not increase.
    """

    def __init__(self, kinds, centers, rotations, dims, inflation=0.0, velocities=None,
                 paths=None, labels=None, hulls=None):  # fmt: skip
        self.kinds = np.asarray(kinds, dtype=np.int64).reshape(-1)
        K = len(self.kinds)
        self.centers = np.asarray(centers, dtype=float).reshape(K, 3)
        self.rotations = np.asarray(rotations, dtype=float).reshape(K, 3, 3)
        self.dims = np.asarray(dims, dtype=float).reshape(K, 3)
        self.inflation = np.broadcast_to(np.asarray(inflation, dtype=float), (K,)).copy()
        vel = np.zeros((K, 3)) if velocities is None else velocities
        self.velocities = np.asarray(vel, dtype=float).reshape(K, 3)
        self.labels = list(labels) if labels is not None else [f"shapes[{i}]" for i in range(K)]
        if np.any((self.kinds < 0) | (self.kinds >= len(SHAPE_NAMES))):
            raise ValueError(f"ShapeSet: kinds must be in 0..{len(SHAPE_NAMES) - 1}")
        for name in ("centers", "rotations", "dims", "inflation", "velocities"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"ShapeSet: {name} must be finite")
        paths = [None] * K if paths is None else list(paths)
        P = max([2] + [len(p[0]) for p in paths if p is not None])
        self.path_times = np.zeros((K, P))
        self.path_positions = np.zeros((K, P, 3))
        self.path_counts = np.zeros(K, dtype=np.int64)
        for i, path in enumerate(paths):
            if path is None:
                continue
            times = np.asarray(path[0], dtype=float).reshape(-1)
            pos = np.asarray(path[1], dtype=float).reshape(len(times), 3)
            if len(times) < 2 or not np.all(np.diff(times) > 0) or not np.all(np.isfinite(pos)):
                raise ValueError(
                    f"ShapeSet: {self.labels[i]}: a path needs at least 2 increasing times and "
                    "finite positions"
                )
            self.path_times[i, : len(times)] = times
            self.path_positions[i, : len(times)] = pos
            self.path_counts[i] = len(times)
            self.centers[i] = pos[0]
        self.hulls = [None] * K if hulls is None else list(hulls)
        if len(self.hulls) != K:
            raise ValueError(f"ShapeSet: {K} shapes but {len(self.hulls)} hulls")
        F = max([1] + [len(h.planes) for h in self.hulls if h is not None])
        self.face_planes = np.zeros((K, F, 4))
        self.face_counts = np.zeros(K, dtype=np.int64)
        for i, hull in enumerate(self.hulls):
            if (self.kinds[i] == MESH) != (hull is not None):
                raise ValueError(f"ShapeSet: {self.labels[i]}: a mesh needs a hull, only a mesh")
            if hull is not None:
                self.face_planes[i, : len(hull.planes)] = hull.planes
                self.face_counts[i] = len(hull.planes)
                self.dims[i] = (hull.radius, 0.0, 0.0)
        self._packed = None

    @classmethod
    def empty(cls) -> ShapeSet:
        """No shapes."""
        return cls(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)))

    def __len__(self) -> int:
        return len(self.kinds)

    def bound_radii(self) -> np.ndarray:
        """(K,) [m] each shape's bounding-sphere radius about its centre, inflation included
        (``inf`` for a half-space)."""
        d = self.dims
        r = np.select(
            [self.kinds == SPHERE, self.kinds == BOX, self.kinds == CYLINDER,
             self.kinds == CAPSULE, self.kinds == ELLIPSOID, self.kinds == MESH],
            [d[:, 0], np.linalg.norm(d, axis=1), np.hypot(d[:, 0], d[:, 1]), d[:, 0] + d[:, 1],
             d.max(axis=1), d[:, 0]],
            np.inf,
        )  # fmt: skip
        return r + self.inflation

    def moving_mask(self) -> np.ndarray:
        """(K,) whether each shape moves."""
        return (self.path_counts > 0) | np.any(self.velocities != 0, axis=1)

    def max_speed(self) -> float:
        """[m/s] the fastest any shape moves (constant velocities and path segments)."""
        top = float(np.max(np.linalg.norm(self.velocities, axis=1), initial=0.0))
        for i in np.flatnonzero(self.path_counts):
            P = self.path_counts[i]
            steps = np.diff(self.path_positions[i, :P], axis=0)
            dt = np.diff(self.path_times[i, :P])
            top = max(top, float(np.max(np.linalg.norm(steps, axis=1) / dt)))
        return top

    @property
    def moving(self) -> bool:
        """Whether any shape moves (its rows then depend on time)."""
        return bool(np.any(self.velocities) or np.any(self.path_counts))

    def with_inflation(self, inflation) -> ShapeSet:
        """The same shapes with another inflation [m]."""
        out = object.__new__(ShapeSet)
        out.__dict__.update(self.__dict__)
        out.inflation = np.broadcast_to(np.asarray(inflation, dtype=float), (len(self),)).copy()
        out._packed = None
        return out

    def kernel_data(self) -> tuple:
        """The five arrays :func:`shape_geometry` takes after ``(p, v, t)``: the packed floats
        (K, :data:`PACKED_COLUMNS`), the integers (K, 3: kind, path length, hull faces), the
        path times (K, P) and positions (K, P, 3), and the hulls' face planes (K, F, 4: unit
        normal and offset, ``n·x ≤ o`` inside, in the shape's frame). Five arrays, not ten:
        each argument of a compiled call costs its unboxing at every tick."""
        if self._packed is None:
            K = len(self)
            sf = np.empty((K, PACKED_COLUMNS))
            sf[:, 0:3] = self.centers
            sf[:, 3:12] = self.rotations.reshape(K, 9)
            sf[:, 12:15] = self.dims
            sf[:, 15] = self.inflation
            sf[:, 16:19] = self.velocities
            si = np.ascontiguousarray(
                np.column_stack([self.kinds, self.path_counts, self.face_counts]), dtype=np.int64
            ).reshape(K, 3)
            self._packed = (sf, si, np.ascontiguousarray(self.path_times),
                            np.ascontiguousarray(self.path_positions),
                            np.ascontiguousarray(self.face_planes))  # fmt: skip
        return self._packed

    def geometry(self, p, v, t=0.0):
        """``(s, n, u, κ)`` per shape: (K,), (K, 3), (K,), (K,) (module docstring)."""
        out = np.empty((len(self), 6))
        shape_geometry(np.asarray(p, dtype=float), np.asarray(v, dtype=float), float(t),
                       *self.kernel_data(), out)  # fmt: skip
        return out[:, 0], out[:, 1:4], out[:, 4], out[:, 5]

    def distance(self, p, t=0.0) -> np.ndarray:
        """The signed distance [m] of ``p`` to each inflated shape at ``t``."""
        return self.geometry(p, np.zeros(3), t)[0]

    def distances(self, P, times) -> np.ndarray:
        """(T, K) signed distances of the positions ``P`` (T, 3) at ``times`` (T,)."""
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        times = np.broadcast_to(np.asarray(times, dtype=float), (len(P),))
        out = np.empty((len(P), len(self)))
        buf = np.empty((len(self), 6))
        v0 = np.zeros(3)
        for k in range(len(P)):
            shape_geometry(P[k], v0, float(times[k]), *self.kernel_data(), buf)
            out[k] = buf[:, 0]
        return out

    def center_at(self, t, indices=None) -> np.ndarray:
        """(K, 3) centres at time ``t`` (a half-space: its point); ``indices``: only those
        shapes', in their order (the static ones' are their ``centers``)."""
        idx = np.arange(len(self)) if indices is None else np.asarray(indices, dtype=np.int64)
        out = self.centers[idx].copy()
        args = self.kernel_data()[:4]  # the motion's arrays (not the hulls)
        for k, i in enumerate(idx.tolist()):
            if self.path_counts[i] or np.any(self.velocities[i]):
                out[k] = _center_at(i, float(t), *args)[:3]
        return out

    def outline_points(self, i, t=0.0, inflation: float = 0.0, count: int = 16) -> np.ndarray:
        """(M, 3) world points whose convex hull is shape ``i`` at ``t`` (a box: its corners;
        the curved shapes: ``count``-point rings, so the hull lies inside them), grown by
        ``inflation`` [m] along 26 directions: for the plots' outlines (an empty array for a
        half-space)."""
        k, d = int(self.kinds[i]), self.dims[i]
        if k == HALFSPACE:
            return np.zeros((0, 3))
        a = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
        ring = np.column_stack([np.cos(a), np.sin(a), np.zeros(count)])
        if k == BOX:
            local = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * d
        elif k == MESH:
            local = self.hulls[i].vertices
        elif k == CYLINDER:
            local = np.vstack([ring * d[0] + [0, 0, z] for z in (-d[1], d[1])])
        else:  # sphere, capsule, ellipsoid: rings of latitude of a unit sphere, scaled
            lat = np.linspace(-np.pi / 2, np.pi / 2, 9)
            unit = np.vstack([ring * np.cos(b) + [0, 0, np.sin(b)] for b in lat])
            if k == SPHERE:
                local = unit * d[0]
            elif k == ELLIPSOID:
                local = unit * d
            else:
                local = np.vstack([unit * d[0] + [0, 0, z] for z in (-d[1], d[1])])
        if inflation > 0.0:
            dirs = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)
                             if (x, y, z) != (0, 0, 0)], dtype=float)  # fmt: skip
            dirs /= np.linalg.norm(dirs, axis=1)[:, None]
            local = (local[:, None, :] + inflation * dirs[None, :, :]).reshape(-1, 3)
        return self.center_at(t, [i])[0] + local @ self.rotations[i].T

    def drake_shape(self, i, inflation: float = 0.0):
        """Shape ``i`` as a ``pydrake.geometry`` shape, grown by ``inflation`` [m] (for the
        inflated shells: exact for spheres, capsules and half-spaces; a box, cylinder,
        ellipsoid or mesh hull grown by ``inflation`` on every side (its faces moved out),
        which contains the true shell)."""
        from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, HalfSpace, Sphere

        k, d, r = int(self.kinds[i]), self.dims[i], float(inflation)
        if k == MESH:
            return self.hulls[i].grown(r).drake_shape(self.labels[i])
        if k == SPHERE:
            return Sphere(d[0] + r)
        if k == BOX:
            return Box(*(2.0 * (d + r)))
        if k == CYLINDER:
            return Cylinder(d[0] + r, 2.0 * (d[1] + r))
        if k == CAPSULE:
            return Capsule(d[0] + r, 2.0 * d[1])
        if k == ELLIPSOID:
            return Ellipsoid(*(d + r))
        return HalfSpace()

    def pose(self, i, t=0.0, inflation: float = 0.0):
        """``RigidTransform`` of shape ``i``'s frame at ``t`` (a half-space's frame moved along
        its normal by ``inflation``: Drake's ``HalfSpace`` is ``z ≤ 0`` in its frame)."""
        from pydrake.math import RigidTransform, RotationMatrix

        c = self.center_at(t, [i])[0]
        Rm = self.rotations[i]
        if self.kinds[i] == HALFSPACE:
            c = c + inflation * Rm[:, 2]
        return RigidTransform(RotationMatrix(Rm), c)


def register_in_scene_graph(
    scene_graph, shapes: ShapeSet, source_name="tcbf_obstacles", t: float = 0.0,
    inflation: float = 0.0, roles=("proximity",),
):  # fmt: skip
    """Register every shape of ``shapes`` as an anchored geometry of ``scene_graph`` at its pose
    at time ``t`` (grown by ``inflation`` [m], :meth:`ShapeSet.drake_shape`), with proximity
    (and, with ``"illustration"`` in ``roles``, illustration) properties; returns the
    ``(source_id, [geometry_id])``. The reference the compiled distances are checked
    against."""
    from pydrake.geometry import GeometryInstance, IllustrationProperties, ProximityProperties

    source = scene_graph.RegisterSource(source_name)
    ids = []
    for i in range(len(shapes)):
        inst = GeometryInstance(shapes.pose(i, t, inflation), shapes.drake_shape(i, inflation),
                                shapes.labels[i])  # fmt: skip
        if "proximity" in roles:
            inst.set_proximity_properties(ProximityProperties())
        if "illustration" in roles:
            inst.set_illustration_properties(IllustrationProperties())
        ids.append(scene_graph.RegisterAnchoredGeometry(source, inst))
    return source, ids


def shape_from_spec(spec, label: str = "obstacle"):
    """``(kind, center, rotation, dims, hull)`` of one scenario entry (a dict or an object with
    the fields of :class:`tcbf_drake.scenario.Obstacle`; ``hull``: the :class:`ConvexHull` of a
    ``mesh``, else ``None``); raises ``ValueError`` naming ``label`` and the field for a bad
    value."""
    get = spec.get if isinstance(spec, dict) else lambda k, d=None: getattr(spec, k, d)
    name = get("shape", "sphere") or "sphere"
    if name in _REGISTERED:
        shape = _REGISTERED[name]
        hull = _registered_hull(shape, spec, label)
        rpy = (get("rpy_deg") or [0.0, 0.0, 0.0]) if "rpy_deg" in shape.fields else [0, 0, 0]
        center, path = get("center"), get("path")
        if (center is None or len(center) == 0) and path is not None:
            center = path["positions"][0] if isinstance(path, dict) else path.positions[0]
        dims = np.array([hull.radius, 0.0, 0.0])
        return MESH, np.asarray(center, dtype=float), _rpy_matrix(rpy), dims, hull
    if name not in SHAPE_NAMES:
        names = list(SHAPE_NAMES) + list(_REGISTERED)
        raise ValueError(f"{label}.shape: expected one of {names}, got {name!r}")
    kind = SHAPE_NAMES.index(name)

    def positive(key, count=1):
        value = get(key)
        arr = np.asarray([] if value is None else value, dtype=float).reshape(-1)
        if arr.shape != (count,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            want = "a positive number" if count == 1 else f"{count} positive numbers"
            raise ValueError(f"{label}.{key}: expected {want} [m] for a {name}, got {value!r}")
        return arr

    rpy = get("rpy_deg") or [0.0, 0.0, 0.0]
    if kind == HALFSPACE:
        normal = np.asarray(get("normal") or [], dtype=float).reshape(-1)
        if normal.shape != (3,) or not np.all(np.isfinite(normal)):
            raise ValueError(f"{label}.normal: expected 3 numbers, got {get('normal')!r}")
        if abs(np.linalg.norm(normal) - 1.0) > 1e-6:
            raise ValueError(
                f"{label}.normal: expected a unit vector, got {normal.tolist()} (norm "
                f"{np.linalg.norm(normal):.6g})"
            )
        point = get("point") or get("center")
        return kind, np.asarray(point, dtype=float), rotation_to(normal), np.zeros(3), None
    Rm = _rpy_matrix(rpy)
    center = get("center")
    path = get("path")
    if (center is None or len(center) == 0) and path is not None:  # a path gives the centre
        center = path["positions"][0] if isinstance(path, dict) else path.positions[0]
    center = np.asarray(center, dtype=float)
    hull = None
    if kind == MESH:
        file = get("file")
        if not isinstance(file, str) or not file:
            raise ValueError(f"{label}.file: expected a mesh file (.obj) for a mesh, got {file!r}")
        scale = get("scale", 1.0)
        if (
            isinstance(scale, bool)
            or not isinstance(scale, int | float)
            or not (math.isfinite(scale) and 1e-6 <= scale <= 1e6)
        ):
            raise ValueError(f"{label}.scale: expected a number in [1e-06, 1e+06], got {scale!r}")
        try:
            hull = mesh_hull(file, float(scale))
        except ValueError as e:
            raise ValueError(f"{label}.file: {e}") from None
        _within_extent(hull, f"{label}.file", "the mesh's origin (after scale)")
        dims = np.array([hull.radius, 0.0, 0.0])
    elif kind == SPHERE:
        dims = np.array([positive("radius")[0], 0.0, 0.0])
    elif kind == BOX:
        dims = 0.5 * positive("size", 3)
    elif kind in (CYLINDER, CAPSULE):
        dims = np.array([positive("radius")[0], 0.5 * positive("length")[0], 0.0])
    else:
        dims = positive("radii", 3)
    return kind, center, Rm, dims, hull
