"""Meshcat scenes and replays (the paper's Figure 1), and the headless-browser screenshot.

One recording shows both flights of ``tcbf-drake fly`` (:func:`publish_replay`):

* the **filtered vehicle** is the quadrotor model drawn by Drake's ``MeshcatVisualizer`` during
  the filtered flight (scene-tree folder ``filtered vehicle``);
* the **nominal vehicle** is an orange copy animated from the nominal flight's logs
  (``nominal vehicle (orange)``); both vehicles carry a translucent sphere of the body radius
  (what the clearance is measured from), with a magenta marker where and when it first enters an
  obstacle (``nominal collision (magenta)``);
* both leave sparse trails that grow with time; the filtered trail is coloured by the filter's
  status at each tick (:data:`STATUS_COLOURS`: nominal, active, slack, fallback);
* for the braking, acceleration and backstep formulations, the commanded and the realised
  thrust vectors are arrows on the filtered vehicle (:func:`thrust_vectors`), and the abstract
  state ``Π(x2)`` is a marker where it differs from the vehicle (it coincides for the paper's
  exact witness map, eq. (25));
* the static scene (:func:`draw_scene`): obstacles, their inflated shells ρ_i (the set the
  filter enforces, translucent), start and goal, the bounds box, the RRT* path and the
  minimum-snap curve as thin tubes.

Scene-tree paths are named for meshcat's controls panel to read as a legend
(:data:`LEGEND`). ``replay.html?t=7.5`` opens the saved replay paused at 7.5 s
(:func:`seekable_html`).
"""

from __future__ import annotations

import html as html_lib
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from tcbf_drake.core.shapes import HALFSPACE
from tcbf_drake.metrics import STATUS_NAMES, tick_status
from tcbf_drake.quadrotor import state as qs

RED = Rgba(0.85, 0.1, 0.1, 0.6)  # translucent: the flights inside the forest stay visible
GREEN = Rgba(0.0, 0.7, 0.0, 1.0)
BLACK = Rgba(0.05, 0.05, 0.05, 1.0)
GREY = Rgba(0.45, 0.45, 0.45, 1.0)
ORANGE = Rgba(1.0, 0.5, 0.0, 1.0)
PURPLE_BODY = Rgba(0.55, 0.0, 0.85, 0.25)
MAGENTA = Rgba(1.0, 0.0, 1.0, 0.9)
SHELL = Rgba(0.0, 0.75, 0.85, 0.22)
#: A half-space (a ceiling, a wall of infinite extent) and its shell: faint, the camera often
#: looks through them.
PLANE = Rgba(0.85, 0.1, 0.1, 0.12)
PLANE_SHELL = Rgba(0.0, 0.75, 0.85, 0.06)
START = Rgba(0.0, 0.55, 1.0, 1.0)
GOAL = Rgba(0.0, 0.45, 0.1, 1.0)
COMMANDED = Rgba(0.1, 0.3, 1.0, 1.0)
REALISED = Rgba(0.05, 0.05, 0.05, 1.0)
ABSTRACT = Rgba(1.0, 1.0, 1.0, 1.0)

#: The filter's status per tick, as drawn on the filtered trail: name -> colour.
STATUS_COLOURS = dict(
    zip(
        STATUS_NAMES,
        (
            Rgba(0.55, 0.0, 0.85, 1.0),  # nominal: u_safe = u_nom
            Rgba(0.1, 0.3, 1.0, 1.0),  # active: the QP moved the input (hard stage)
            Rgba(1.0, 0.8, 0.0, 1.0),  # slack: stage 1, a row needed slack
            Rgba(0.0, 0.0, 0.0, 1.0),  # fallback: stage 2, no QP solution
        ),
        strict=True,
    )
)

ROOT = "/tcbf"
#: Scene-tree paths (under ``/drake``); their last names are the legend of the controls panel.
LEGEND = {
    "obstacles": f"{ROOT}/obstacles (red)",
    "shells": f"{ROOT}/inflated shells rho_i (translucent cyan)",
    "start": f"{ROOT}/start (blue box)",
    "goal": f"{ROOT}/goal (green)",
    "bounds": f"{ROOT}/bounds (grey)",
    "rrt": f"{ROOT}/RRT* path (green)",
    "minsnap": f"{ROOT}/minimum snap (black)",
    "filtered_trail": f"{ROOT}/filtered trail (purple nominal, blue active, gold slack, "
    "black fallback)",
    "nominal_trail": f"{ROOT}/nominal trail (orange)",
    "nominal_vehicle": f"{ROOT}/nominal vehicle (orange)",
    "filtered_body": f"{ROOT}/filtered vehicle's body radius (purple)",
    "collision": f"{ROOT}/nominal collision (magenta)",
    "commanded": f"{ROOT}/thrust commanded (blue arrow)",
    "realised": f"{ROOT}/thrust realised (black arrow)",
    "abstract": f"{ROOT}/abstract state Pi(x2) (white)",
    "filtered_pin": f"{ROOT}/filtered vehicle's pin (purple)",
    "nominal_pin": f"{ROOT}/nominal vehicle's pin (orange)",
}
#: [m] radius of a pin's head and stem (:func:`animate_pin`).
PIN_HEAD, PIN_STEM = 0.12, 0.015
PURPLE = Rgba(0.55, 0.0, 0.85, 1.0)
#: The ``MeshcatVisualizer`` prefix of the vehicle flown with meshcat (its scene-tree folder).
VEHICLE_PREFIX = {"filtered": "filtered vehicle", "nominal": "nominal vehicle"}


@dataclass(frozen=True)
class ReplayStyle:
    """Sizes of the replay's marks.

    Attributes:
        trail_period: [s] between the filtered trail's spheres (the nominal's: twice that).
        trail_radius: [m] of a trail sphere (small, so the vehicle stays visible on top).
        tube_radius: [m] of the RRT* and minimum-snap tubes.
        arrow_scale: [m/N] arrow length per newton of thrust.
        witness_tolerance: [m] draw ``Π(x2)`` only where it is farther than this from ``p``.
    """

    trail_period: float = 0.1
    trail_radius: float = 0.03
    tube_radius: float = 0.012
    arrow_scale: float = 0.06
    witness_tolerance: float = 1e-3


def start_meshcat(port: int | None = None) -> Meshcat:
    """A Meshcat server bound to localhost only."""
    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = port
    return Meshcat(params)


def titled_html(html: str, title: str) -> str:
    """``html`` (meshcat's ``StaticHtml()``) with its ``<title>`` set to ``title``."""
    tag = f"<title>{html_lib.escape(title)}</title>"
    if re.search(r"<title>.*?</title>", html, flags=re.S):
        return re.sub(r"<title>.*?</title>", lambda m: tag, html, count=1, flags=re.S)
    return html.replace("<head>", f"<head>{tag}", 1)


#: Appended to a replay: ``?t=SECONDS`` in the URL pauses the animation at that time.
_SEEK_SCRIPT = """<script>
(function () {
  var t = parseFloat(new URLSearchParams(window.location.search).get("t"));
  if (!isFinite(t)) { return; }
  var tries = 0;
  var timer = setInterval(function () {
    tries += 1;
    var a = viewer.animator;
    if (a.actions.length > 0) {
      clearInterval(timer);
      a.pause(); a.seek(t); a.display_progress(t);
      document.title = document.title + " @ t=" + t;
    } else if (tries > 400) { clearInterval(timer); }
  }, 25);
})();
</script>
"""


#: The replay's legend on the page (:func:`legend_html`): ``(label, colours)`` per line, the
#: colours those the scene draws with (the scene tree's names, :data:`LEGEND`, say the same).
OVERLAY_LEGEND = (
    ("filtered vehicle's body radius", (PURPLE_BODY,)),
    ("filtered trail: nominal, active, slack, fallback", tuple(STATUS_COLOURS.values())),
    ("nominal vehicle and trail", (ORANGE,)),
    ("nominal collision", (MAGENTA,)),
    ("obstacles, inflated shells ρ_i", (RED, SHELL)),
    ("start, goal", (START, GOAL)),
    ("RRT* path, minimum snap", (GREEN, BLACK)),
    ("thrust commanded, realised", (COMMANDED, REALISED)),
    ("abstract state Π(x2)", (ABSTRACT,)),
    ("pins above the vehicles: filtered, nominal", (PURPLE, ORANGE)),
)
#: [px] the overlay's box: fixed at the page's bottom left, this wide at most.
OVERLAY_WIDTH = 270


def _css(rgba: Rgba) -> str:
    """``rgb(...)`` of ``rgba`` (opaque: a swatch shows the hue, not the scene's alpha)."""
    return "rgb({:d},{:d},{:d})".format(*(round(255 * c) for c in (rgba.r(), rgba.g(), rgba.b())))


def legend_html(html: str, entries=OVERLAY_LEGEND) -> str:
    """``html`` with the legend as an overlay on the page (a fixed box at the bottom left,
    ``id="tcbf-legend"``, that lets the mouse through to the viewer): one line per
    ``(label, colours)`` of ``entries``, a swatch per colour."""
    lines = []
    for label, colours in entries:
        swatches = "".join(
            f'<span style="display:inline-block;width:11px;height:11px;margin-right:2px;'
            f'border:1px solid #666;background:{_css(c)}"></span>'
            for c in colours
        )
        lines.append(f"<div>{swatches} {html_lib.escape(label)}</div>")
    box = (
        '<div id="tcbf-legend" style="position:fixed;left:8px;bottom:8px;z-index:10;'
        f"max-width:{OVERLAY_WIDTH - 26}px;padding:5px 8px;background:rgba(255,255,255,0.88);"
        'border-radius:4px;font:12px/16px sans-serif;color:#111;pointer-events:none">'
        + "".join(lines)
        + "</div>\n"
    )
    i = html.rfind("</body>")
    return html + box if i < 0 else html[:i] + box + html[i:]


def seekable_html(html: str) -> str:
    """``html`` with a script that pauses the animation at ``?t=SECONDS`` of its URL."""
    i = html.rfind("</body>")
    return html + _SEEK_SCRIPT if i < 0 else html[:i] + _SEEK_SCRIPT + html[i:]


# -- geometry helpers ----------------------------------------------------------------------------
def _rotation_z_to(d) -> RotationMatrix:
    """A rotation taking ``e3`` to the unit vector along ``d`` (identity for ``d = 0``)."""
    d = np.asarray(d, dtype=float)
    n = np.linalg.norm(d)
    if not n > 1e-12:
        return RotationMatrix()
    z = d / n
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return RotationMatrix(np.column_stack([x, np.cross(z, x), z]))


def _tube(meshcat, path, points, radius, rgba, min_length=1e-6):
    """A polyline of ``points`` (K, 3) as cylinders of ``radius`` (WebGL lines are 1 px)."""
    meshcat.Delete(path)
    points = np.asarray(points, dtype=float)
    k = 0
    for a, b in zip(points[:-1], points[1:], strict=True):
        length = float(np.linalg.norm(b - a))
        if length < min_length:
            continue
        meshcat.SetObject(f"{path}/{k}", Cylinder(radius, length), rgba)
        meshcat.SetTransform(f"{path}/{k}", RigidTransform(_rotation_z_to(b - a), 0.5 * (a + b)))
        k += 1
    return k


def _box_edges(lo, hi):
    """The 12 edges of the axis-aligned box ``[lo, hi]`` as (start, end) pairs."""
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    P = lo + corners * (hi - lo)
    return [
        (P[i], P[j])
        for i in range(8)
        for j in range(i + 1, 8)
        if np.count_nonzero(corners[i] != corners[j]) == 1
    ]


def _vehicle_shapes(arm_length: float):
    """A "+" quadrotor of simple shapes: (name, shape, pose in the body frame)."""
    L = float(arm_length)
    parts = [
        ("hub", Box(0.08, 0.08, 0.04), RigidTransform()),
        ("arm_x", Box(2 * L, 0.02, 0.015), RigidTransform()),
        ("arm_y", Box(0.02, 2 * L, 0.015), RigidTransform()),
    ]
    for i, (x, y) in enumerate([(L, 0), (0, L), (-L, 0), (0, -L)]):
        parts.append((f"rotor_{i + 1}", Cylinder(0.4 * L, 0.005), RigidTransform([x, y, 0.02])))
    return parts


# -- the static scene ----------------------------------------------------------------------------
def frame_camera(meshcat: Meshcat, scenario, points=()) -> None:
    """Look at the region of the start, the goal, the obstacles and ``points`` (K, 3) from
    beside and above the direction of travel, at a distance that frames it."""
    pts = [np.asarray(scenario.start, float), np.asarray(scenario.goal, float)]
    pts += [
        c + s * r for c, r in zip(scenario.centers, scenario.radii, strict=True) for s in (-1, 1)
    ]
    shapes = scenario.shape_set()
    pts += [c for c, k in zip(shapes.center_at(0.0), shapes.kinds, strict=True) if k != HALFSPACE]
    pts += list(np.asarray(points, float).reshape(-1, 3))
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = 0.5 * (lo + hi)
    span = max(float(np.max(hi - lo)), 1.0)
    travel = np.asarray(scenario.goal, float) - np.asarray(scenario.start, float)
    travel[2] = 0.0
    norm = np.linalg.norm(travel)
    back = -travel / norm if norm > 1e-9 else np.array([-1.0, 0.0, 0.0])
    side = np.cross([0.0, 0.0, 1.0], back)
    eye = center + span * (0.12 * back - 0.3 * side + np.array([0.0, 0.0, 0.62]))
    meshcat.SetCameraPose(eye, center)


def draw_scene(
    meshcat: Meshcat, scenario, nav, runs: dict | None = None, style=None, camera=None
) -> None:
    """Draw the static scene of ``scenario`` and ``nav``'s plan under :data:`LEGEND`'s paths.

    Obstacles (red), inflated shells ρ_i = r_i + body radius + margin (translucent cyan),
    start (blue box) and goal (green sphere), the bounds box (grey edges), the RRT* path
    (green tube, waypoints as dots) and the minimum-snap curve (black tube). The camera frames
    the scene, or looks from ``camera = (eye, target)`` (two points [m]). With ``runs``
    (``{"nominal": FlightResult, "filtered": FlightResult}``, either or both) the flights'
    marks are drawn statically too (:func:`animate_flights` animates them in a recording
    instead).
    """
    style = style or ReplayStyle()
    meshcat.Delete(ROOT)
    params = nav.params
    if camera is None:
        frame_camera(meshcat, scenario, nav.plan.waypoints)
    else:
        meshcat.SetCameraPose(np.asarray(camera[0], float), np.asarray(camera[1], float))
    draw_world(meshcat, scenario, params, *drawn_obstacles(scenario, nav))
    meshcat.SetObject(LEGEND["start"], Box(0.2, 0.2, 0.2), START)
    meshcat.SetTransform(LEGEND["start"], RigidTransform(np.asarray(scenario.start, float)))
    meshcat.SetObject(LEGEND["goal"], Sphere(0.15), GOAL)
    meshcat.SetTransform(LEGEND["goal"], RigidTransform(np.asarray(scenario.goal, float)))
    _tube(meshcat, f"{LEGEND['rrt']}/segments", nav.plan.waypoints, style.tube_radius, GREEN)
    for k, w in enumerate(nav.plan.waypoints):
        meshcat.SetObject(f"{LEGEND['rrt']}/waypoints/{k}", Sphere(3 * style.tube_radius), GREEN)
        meshcat.SetTransform(f"{LEGEND['rrt']}/waypoints/{k}", RigidTransform(w))
    traj = nav.plan.trajectory
    ts = np.linspace(traj.start_time(), traj.end_time(), 200)
    _tube(meshcat, LEGEND["minsnap"], traj.vector_values(ts).T, style.tube_radius, BLACK)
    if runs:
        for item in _flight_marks(scenario, nav, runs, style):
            meshcat.SetObject(item.path, item.shape, item.rgba)
            meshcat.SetTransform(item.path, RigidTransform(item.position))


def draw_world(meshcat: Meshcat, scenario, params, keep_spheres=None, keep_shapes=None) -> None:
    """The world of ``scenario`` under :data:`LEGEND`'s paths: the spheres (red) and their
    inflated shells ``ρ_i = r_i + body radius + margin`` (translucent cyan), the other shapes
    and their shells (:func:`draw_shapes`), and the bounds box (grey edges). ``keep_spheres``,
    ``keep_shapes``: the indices to draw (:func:`drawn_obstacles`; ``None``: all). What
    :func:`draw_scene` and a fleet's replay (:func:`tcbf_drake.fleet.fleet_replay`) share."""
    rho = scenario.inflated_radii(params)
    for i, (c, r) in enumerate(zip(scenario.centers, scenario.radii, strict=True)):
        if keep_spheres is not None and i not in keep_spheres:
            continue
        path = f"{LEGEND['obstacles']}/{i}"
        meshcat.SetObject(path, Sphere(float(r)), RED)
        meshcat.SetTransform(path, RigidTransform(c))
        path = f"{LEGEND['shells']}/{i}"
        meshcat.SetObject(path, Sphere(float(rho[i])), SHELL)
        meshcat.SetTransform(path, RigidTransform(c))
        # both are translucent and share a centre: draw each shell after its obstacle, or the
        # shell's depth hides the obstacle (three.js sorts equal depths arbitrarily)
        meshcat.SetProperty(f"{path}/<object>", "renderOrder", 1.0)
    draw_shapes(meshcat, scenario, params.body_radius + scenario.filter.margin, keep_shapes)
    lo, hi = np.asarray(scenario.bounds.lower, float), np.asarray(scenario.bounds.upper, float)
    for k, (a, b) in enumerate(_box_edges(lo, hi)):
        _tube(meshcat, f"{LEGEND['bounds']}/{k}", [a, b], 0.006, GREY)


def _shape_paths(scenario):
    """``[(obstacle index, obstacle path, shell path)]`` of the shapes (:func:`draw_shapes`)."""
    return [(i, f"{LEGEND['obstacles']}/shape_{i}", f"{LEGEND['shells']}/shape_{i}")
            for i in scenario.shape_indices]  # fmt: skip


def _halfspace_slab(scenario, shapes, j, inflation):
    """``(Box, RigidTransform)`` drawing half-space ``j`` (grown by ``inflation``) as a thin
    square slab through the bounds box: its plane, seen from the free side."""
    lo, hi = np.asarray(scenario.bounds.lower, float), np.asarray(scenario.bounds.upper, float)
    side = float(np.linalg.norm(hi - lo))
    X = shapes.pose(j, 0.0, inflation)
    n = X.rotation().matrix()[:, 2]
    mid = 0.5 * (lo + hi)
    foot = mid - float(n @ (mid - X.translation())) * n  # the box's middle, onto the plane
    thick = 0.01
    return Box(side, side, thick), RigidTransform(X.rotation(), foot - 0.5 * thick * n)


#: The most obstacles a replay draws (each is two meshcat objects, the obstacle and its shell; a
#: replay of 10 000 took minutes to write): beyond it, the ones nearest the planned path, and
#: every moving one.
REPLAY_MAX_OBSTACLES = 400


def drawn_obstacles(scenario, nav, limit: int = REPLAY_MAX_OBSTACLES):
    """``(spheres, shapes)``: the sets of indices (into ``scenario.centers`` and into
    ``scenario.shape_set()``) that a replay draws: all of them up to ``limit``, else the
    ``limit`` nearest the planned trajectory (by centre, less the bounding radius) and the
    moving ones."""
    shapes = scenario.shape_set()
    N, K = len(scenario.centers), len(shapes)
    if N + K <= limit:
        return set(range(N)), set(range(K))
    traj = nav.plan.trajectory
    path = traj.vector_values(np.linspace(traj.start_time(), traj.end_time(), 200)).T
    centres = np.vstack([scenario.centers, shapes.center_at(0.0)])
    radii = np.concatenate([scenario.radii, np.minimum(shapes.bound_radii(), 1e6)])
    gap = np.full(len(centres), np.inf)
    for k in range(0, len(path), 20):
        d = np.linalg.norm(centres[:, None, :] - path[None, k : k + 20, :], axis=2).min(axis=1)
        gap = np.minimum(gap, d - radii)
    moving = set(np.flatnonzero(shapes.moving_mask()).tolist())
    planes = set(np.flatnonzero(shapes.kinds == HALFSPACE).tolist())
    nearest = np.argsort(gap, kind="stable")[:limit]
    keep_spheres = {int(i) for i in nearest if i < N}
    keep_shapes = {int(i - N) for i in nearest if i >= N} | moving | planes
    return keep_spheres, keep_shapes


def draw_shapes(meshcat: Meshcat, scenario, inflation: float, keep=None) -> None:
    """Draw the scenario's shapes other than static spheres (:meth:`~tcbf_drake.scenario.
    Scenario.shape_set`) in red and their shells grown by ``inflation`` [m] in translucent
    cyan, at ``t = 0``, each under a frame whose translation :func:`animate_flights` moves for
    moving obstacles (its child ``shape`` holds the rotation). A half-space is drawn as a thin
    slab across the bounds box (the shell: its plane moved by ``inflation``). ``keep``: the
    indices to draw (default all; :func:`drawn_obstacles`)."""
    shapes = scenario.shape_set()
    centres = shapes.center_at(0.0)
    for j, (_, path, shell) in enumerate(_shape_paths(scenario)):
        if keep is not None and j not in keep:
            continue
        centre = centres[j]
        for where, grow, rgba in ((path, 0.0, RED), (shell, inflation, SHELL)):
            if shapes.kinds[j] == HALFSPACE:
                shape, X = _halfspace_slab(scenario, shapes, j, grow)
                meshcat.SetObject(f"{where}/shape", shape, PLANE if rgba is RED else PLANE_SHELL)
                meshcat.SetTransform(f"{where}/shape", X)
                continue
            meshcat.SetObject(f"{where}/shape", shapes.drake_shape(j, grow), rgba)
            meshcat.SetTransform(f"{where}/shape", RigidTransform(RotationMatrix(
                shapes.rotations[j])))  # fmt: skip
            meshcat.SetTransform(where, RigidTransform(centre))
        meshcat.SetProperty(f"{shell}/shape/<object>", "renderOrder", 1.0)


def animate_obstacles(animation, scenario, t) -> int:
    """Move the moving shapes of :func:`draw_shapes` in ``animation`` at the times ``t``
    (e.g. the flight's sample times); returns the number of moving obstacles."""
    shapes = scenario.shape_set()
    moving = [j for j in range(len(shapes))
              if shapes.path_counts[j] or np.any(shapes.velocities[j])]  # fmt: skip
    if not moving:
        return 0
    t = np.asarray(t, dtype=float)
    centres = np.array([shapes.center_at(x, moving) for x in t])  # (T, moving, 3)
    paths = _shape_paths(scenario)
    for k, j in enumerate(moving):
        _, path, shell = paths[j]
        P = centres[:, k, :]
        if shapes.kinds[j] == HALFSPACE:  # the slab's frame is at the plane's point: move it
            P = P - centres[0, k, :]
        for where in (path, shell):
            _animate_positions(animation, where, t, P)
    return len(moving)


# -- the flights' marks --------------------------------------------------------------------------
@dataclass
class _Mark:
    path: str
    shape: object
    rgba: Rgba
    position: np.ndarray
    time: float


def first_collision(scenario, params, logs: dict):
    """``(t, p)`` where the flight in ``logs`` first has negative true clearance to an
    obstacle (body radius included), or ``None``."""
    from tcbf_drake.metrics import min_clearances

    t, p = logs["state_t"], logs["state"][qs.P].T
    hit = np.flatnonzero(min_clearances(scenario, params, p, t)[0] < 0.0)
    return None if not len(hit) else (float(t[hit[0]]), p[hit[0]].copy())


def _samples(t, period):
    """Indices into the sample times ``t`` about ``period`` apart (always at least one)."""
    dt = float(t[1] - t[0]) if len(t) > 1 else period
    return np.arange(0, len(t), max(int(round(period / max(dt, 1e-12))), 1))


def _flight_marks(scenario, nav, runs, style):
    marks = []
    if "filtered" in runs:
        logs = runs["filtered"].logs
        t, X = logs["state_t"], logs["state"]
        ts, s = tick_status(logs) if "status" in logs else (t, np.zeros(len(t), int))
        for k, i in enumerate(_samples(t, style.trail_period)):
            j = min(int(np.searchsorted(ts, t[i], side="right")) - 1, len(s) - 1)
            name = STATUS_NAMES[s[max(j, 0)]]
            marks.append(
                _Mark(
                    f"{LEGEND['filtered_trail']}/{k}",
                    Sphere(style.trail_radius),
                    STATUS_COLOURS[name],
                    X[qs.P, i],
                    float(t[i]),
                )
            )
    if "nominal" in runs:
        logs = runs["nominal"].logs
        t, X = logs["state_t"], logs["state"]
        for k, i in enumerate(_samples(t, 2 * style.trail_period)):
            marks.append(
                _Mark(
                    f"{LEGEND['nominal_trail']}/{k}",
                    Sphere(style.trail_radius),
                    ORANGE,
                    X[qs.P, i],
                    float(t[i]),
                )
            )
        hit = first_collision(scenario, nav.params, logs)
        if hit is not None:
            marks.append(_Mark(LEGEND["collision"], Sphere(0.15), MAGENTA, hit[1], hit[0]))
    return marks


def thrust_vectors(scenario, nav, logs: dict):
    """``(t, commanded, realised)`` thrust vectors [N] in the world frame, (K, 3) each, of a
    filtered flight, or ``None`` for a formulation without them (``paper``).

    Realised: ``f R e3`` with ``f`` the applied thrust and ``R`` the flown attitude.
    Commanded: for ``braking`` and ``acceleration``, ``m (a + g e3)`` with ``a`` the QP's
    decision [m/s²] (the realisation turns the body towards it, so the arrows differ while it
    turns); for ``backstep``, whose decision is ``u2 = (κ f, M)`` itself, ``(w_0/κ) R e3`` —
    it coincides with the realised vector by construction (realisation error 0).
    """
    form = scenario.filter.formulation
    if form not in ("braking", "acceleration", "backstep") or "qp_solution" not in logs:
        return None
    t = logs["state_t"]
    X = logs["state"]
    body_z = X[qs.BODY_Z].T
    n = min(len(t), logs["u_applied"].shape[1], logs["qp_solution"].shape[1])
    realised = logs["u_applied"][0, :n, None] * body_z[:n]
    w = logs["qp_solution"][:, :n].T
    if form in ("braking", "acceleration"):  # the decision is an acceleration a [m/s²]
        p = nav.params
        commanded = p.mass * (w + np.array([0.0, 0.0, p.gravity]))
    else:
        kappa = float(getattr(nav.formulation, "kappa", 1.0)) if nav.filter else 1.0
        commanded = (w[:, 0] / kappa)[:, None] * body_z[:n]
    return t[:n], commanded, realised


def abstract_positions(nav, logs: dict) -> np.ndarray:
    """The position part of the witness ``Π(x2)`` (eq. (25)) for every logged state, (K, 3)."""
    X = logs["state"]
    witness = nav.transfer.witness
    return np.array([np.asarray(witness(x), dtype=float)[:3] for x in X.T])


def animate_flights(meshcat: Meshcat, animation, scenario, nav, runs: dict, style=None) -> dict:
    """Add both flights to ``animation`` (a ``MeshcatAnimation``, e.g. the recording of the
    filtered flight) and create the objects it animates in ``meshcat``.

    The trails' spheres become visible at their time; the orange nominal vehicle follows the
    nominal flight's logged pose (when the recording holds the filtered vehicle); the
    collision marker appears when the nominal flight first enters an obstacle; the thrust
    arrows (:func:`thrust_vectors`) and ``Π(x2)`` (drawn only if it differs from the vehicle
    by more than ``style.witness_tolerance``) follow the filtered flight.

    Returns:
        ``{legend key: number of animated objects}`` (what was drawn, for tests and notes).
    """
    style = style or ReplayStyle()
    drawn = {}
    frame = animation.frame
    run = runs.get("filtered") or next(iter(runs.values()))
    moved = animate_obstacles(animation, scenario, run.logs["state_t"])
    if moved:
        drawn["moving_obstacles"] = moved
    for item in _flight_marks(scenario, nav, runs, style):
        meshcat.SetObject(item.path, item.shape, item.rgba)
        meshcat.SetTransform(item.path, RigidTransform(item.position))
        animation.SetProperty(0, item.path, "visible", item.time <= 0.0)
        animation.SetProperty(max(frame(item.time), 1), item.path, "visible", True)
        key = "collision" if item.path == LEGEND["collision"] else item.path.rsplit("/", 2)[-2]
        drawn[key] = drawn.get(key, 0) + 1
    if "filtered" in runs and "nominal" in runs:
        drawn["nominal_vehicle"] = animate_vehicle(
            meshcat, animation, LEGEND["nominal_vehicle"], runs["nominal"].logs, ORANGE, nav.params
        )
    # a pin above each vehicle: its head stands above the tallest obstacle (when the vehicle
    # flies at the start's height), so the camera finds the vehicles however deep in the forest
    height = pin_height(scenario)
    for label, rgba in (("filtered", PURPLE), ("nominal", ORANGE)):
        if label in runs:
            logs = runs[label].logs
            drawn[f"{label}_pin"] = animate_pin(
                meshcat, animation, LEGEND[f"{label}_pin"], logs, height, rgba
            )
    if "filtered" in runs:
        logs = runs["filtered"].logs
        vectors = thrust_vectors(scenario, nav, logs)
        if vectors is not None:
            t, commanded, realised = vectors
            p = logs["state"][qs.P].T
            for key, V, rgba in (
                ("commanded", commanded, COMMANDED),
                ("realised", realised, REALISED),
            ):
                drawn[key] = _animate_arrow(meshcat, animation, LEGEND[key], t, p, V, rgba, style)
        meshcat.SetObject(LEGEND["filtered_body"], Sphere(nav.params.body_radius), PURPLE_BODY)
        drawn["filtered_body"] = _animate_positions(
            animation, LEGEND["filtered_body"], logs["state_t"], logs["state"][qs.P].T
        )
        pi = abstract_positions(nav, logs)
        gap = np.linalg.norm(pi - logs["state"][qs.P].T, axis=1)
        if np.max(gap, initial=0.0) > style.witness_tolerance:
            path = LEGEND["abstract"]
            meshcat.SetObject(path, Sphere(0.05), ABSTRACT)
            drawn["abstract"] = _animate_positions(animation, path, logs["state_t"], pi)
    return drawn


def animate_vehicle(meshcat, animation, path, logs, rgba, params, body_alpha=0.35) -> int:
    """A "+" quadrotor of colour ``rgba`` under ``path`` with a translucent sphere of the body
    radius, posed in ``animation`` from the logged states of a flight (``logs["state"]``,
    ``logs["state_t"]``; e.g. a ``FlightLogs``). Returns the number of frames set. Use it to
    show several flights in one recording (notebook 02 shows three controllers)."""
    for name, shape, X_BS in _vehicle_shapes(params.arm_length):
        meshcat.SetObject(f"{path}/{name}", shape, rgba)
        meshcat.SetTransform(f"{path}/{name}", X_BS)
    body = Rgba(rgba.r(), rgba.g(), rgba.b(), body_alpha)
    meshcat.SetObject(f"{path}/body radius", Sphere(params.body_radius), body)
    return _animate_pose(animation, path, logs["state_t"], logs["state"])


def pin_height(scenario) -> float:
    """[m] a pin's length: from the start's height to 0.3 m above the tallest obstacle, at
    least 0.5 m and at most the box's height."""
    top = max((o.top() for o in scenario.obstacles if o.shape != "halfspace"),
              default=scenario.start[2])  # fmt: skip
    box = float(scenario.bounds.upper[2] - scenario.bounds.lower[2])
    return float(min(box, max(0.5, top + 0.3 - scenario.start[2])))


def animate_pin(meshcat, animation, path, logs, height, rgba) -> int:
    """A vertical stem of ``height`` [m] from the vehicle up, with a ball on top, following
    the logged positions of a flight (translation only). Returns the number of frames set."""
    meshcat.SetObject(f"{path}/stem", Cylinder(PIN_STEM, height), rgba)
    meshcat.SetTransform(f"{path}/stem", RigidTransform([0.0, 0.0, 0.5 * height]))
    meshcat.SetObject(f"{path}/head", Sphere(PIN_HEAD), rgba)
    meshcat.SetTransform(f"{path}/head", RigidTransform([0.0, 0.0, height]))
    return _animate_positions(animation, path, logs["state_t"], logs["state"][qs.P].T)


def _frame_indices(animation, t):
    """One sample index per animation frame (the last sample at or before the frame time)."""
    frames = np.array([animation.frame(float(x)) for x in t])
    keep = np.flatnonzero(np.diff(frames, append=frames[-1] + 1) != 0)
    return frames[keep], keep


def _animate_pose(animation, path, t, X) -> int:
    frames, idx = _frame_indices(animation, t)
    for f, i in zip(frames, idx, strict=True):
        R = RotationMatrix.ProjectToRotationMatrix(X[qs.R, i].reshape(3, 3))
        animation.SetTransform(int(f), path, RigidTransform(R, X[qs.P, i]))
    return len(frames)


def _animate_positions(animation, path, t, P) -> int:
    frames, idx = _frame_indices(animation, t)
    for f, i in zip(frames, idx, strict=True):
        animation.SetTransform(int(f), path, RigidTransform(P[i]))
    return len(frames)


def _animate_arrow(meshcat, animation, path, t, origins, vectors, rgba, style) -> int:
    """A unit arrow along z (shaft and head) under ``path``, posed and z-scaled per frame to
    ``style.arrow_scale · vectors[i]`` at ``origins[i]``."""
    meshcat.SetObject(f"{path}/shaft", Cylinder(0.008, 0.85), rgba)
    meshcat.SetTransform(f"{path}/shaft", RigidTransform([0.0, 0.0, 0.425]))
    meshcat.SetObject(f"{path}/head", Cylinder(0.022, 0.15), rgba)
    meshcat.SetTransform(f"{path}/head", RigidTransform([0.0, 0.0, 0.925]))
    frames, idx = _frame_indices(animation, t)
    for f, i in zip(frames, idx, strict=True):
        v = vectors[i]
        length = max(style.arrow_scale * float(np.linalg.norm(v)), 1e-3)
        animation.SetTransform(int(f), path, RigidTransform(_rotation_z_to(v), origins[i]))
        animation.SetProperty(int(f), path, "scale", [1.0, 1.0, length])
    return len(frames)


def publish_replay(
    meshcat: Meshcat, scenario, nav, runs: dict, title: str, style=None, camera=None
) -> str:
    """Draw the scene, add both flights to the recording made during the filtered flight (or
    the nominal one with ``--no-filter``), publish it, and return the replay's standalone HTML
    (titled, with the legend on the page, seekable with ``?t=``). The recording must have
    been started (``fly(..., meshcat=meshcat, record=True)``). ``camera``: as
    :func:`draw_scene`."""
    draw_scene(meshcat, scenario, nav, None, style, camera)
    animation = meshcat.get_mutable_recording()
    animate_flights(meshcat, animation, scenario, nav, runs, style)
    meshcat.PublishRecording()
    return seekable_html(legend_html(titled_html(meshcat.StaticHtml(), title)))


# -- headless browser ----------------------------------------------------------------------------
#: Flags for a headless Chromium screenshot of a replay (software WebGL, no network, no sync).
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
)


def find_chromium():
    """The path of a Chromium executable, or ``None`` (``apt-get install chromium``)."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def headless_screenshot(
    html, png, user_data_dir, *, size=(1024, 700), budget_ms=2500, at_time: float | None = None
):
    """Screenshot ``html`` (a replay) into ``png`` with headless Chromium.

    With ``at_time`` [s] the replay is opened paused at that time (``?t=``, see
    :func:`seekable_html`); otherwise it plays from 0 for the virtual-time budget. The replay
    renders with software WebGL (SwiftShader), so every virtual-time frame costs real CPU: the
    budget is short (2.5 s ≈ 150 frames), with one retry from a fresh profile if Chromium does
    not finish within 180 s.

    Raises:
        FileNotFoundError: no Chromium.  subprocess errors: Chromium failed twice.
    """
    chromium = find_chromium()
    if chromium is None:
        raise FileNotFoundError("headless Chromium not found: apt-get install chromium")
    url = Path(html).resolve().as_uri()
    if at_time is not None:
        url += f"?t={float(at_time):.4f}"
    for attempt in range(2):
        cmd = [
            chromium,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={user_data_dir}-{attempt}",
            f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={png}",
            url,
        ]
        try:
            subprocess.run(cmd, check=True, capture_output=True, timeout=180)
            return
        except subprocess.TimeoutExpired:
            if attempt == 1:
                raise
