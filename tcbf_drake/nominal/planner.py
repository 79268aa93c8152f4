"""RRT* path planning among spheres and convex shapes (Sec. 4.3), with OMPL.

The planner runs OMPL's ``RRTstar`` (Karaman & Frazzoli 2011) in a box with spheres and the
static shapes of :mod:`tcbf_drake.core.shapes`, inflated by the vehicle's body radius plus a
margin. Validity checks are exact for spheres: states by point-versus-sphere and motions by
segment-versus-sphere distance, vectorized over obstacles with numpy; for the shapes, states by
their signed distance and motions by :func:`segment_shapes_clear` (conservative, from the
distance's Lipschitz bound). Moving obstacles are not planned around: they are the filter's.

Determinism: OMPL's global seed can be set only once per process, before any sampling.
Each plan therefore runs in a fresh child interpreter
(``python -I -m tcbf_drake.nominal.planner``, isolated: the working directory is not on its
``sys.path``; JSON over stdin/stdout) that seeds OMPL first. RRT* stops after a fixed
``max_iterations`` budget, so the same seed gives the same path on any machine, busy or not;
``time_budget`` is only a safety cap on the wall clock (default 30 s, far above the ~0.4 s
that 3000 iterations take here). When the cap stops the planner before the iteration budget,
the plan is kept but is no longer reproducible: ``LAST_STATS["time_cap_hit"]`` says so and a
``RuntimeWarning`` is issued. Results are memoized in the calling process.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np


class PlanningError(RuntimeError):
    """No collision-free path was found within the planning budget."""


def segment_sphere_clearance(a, b, centers, radii) -> np.ndarray:
    """Signed clearance ``min_t ‖a + t(b − a) − c_i‖ − r_i`` of the segment ``ab`` to each
    sphere, exact (closest point on the segment), shape (N,)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    dd = float(d @ d)
    ac = centers - a
    t = np.clip(ac @ d / dd, 0.0, 1.0) if dd > 0 else np.zeros(len(centers))
    closest = a + t[:, None] * d
    return np.linalg.norm(closest - centers, axis=1) - radii


def path_clearance(path, centers, radii) -> float:
    """Minimum segment-versus-sphere clearance along a polyline ``path`` (K, 3)."""
    if len(centers) == 0:
        return np.inf
    path = np.asarray(path, dtype=float)
    return float(
        min(
            np.min(segment_sphere_clearance(path[k], path[k + 1], centers, radii))
            for k in range(len(path) - 1)
        )
    )


#: [m] The shortest piece :func:`segment_shapes_clear` splits a motion into.
SEGMENT_RESOLUTION = 1e-3


def segment_shapes_clear(a, b, shapes, resolution: float = SEGMENT_RESOLUTION) -> bool:
    """Whether the whole segment ``ab`` lies outside every (inflated) shape of ``shapes`` (a
    :class:`~tcbf_drake.core.shapes.ShapeSet`). A signed distance is 1-Lipschitz, so a piece
    whose midpoint is farther than its half length from every shape is clear; others are
    halved, down to ``resolution`` [m], below which a piece that is not proved clear counts
    as a collision (conservative: never a path through a shape)."""
    if not len(shapes):
        return True
    stack = [(np.asarray(a, dtype=float), np.asarray(b, dtype=float))]
    while stack:
        a, b = stack.pop()
        mid, half = 0.5 * (a + b), 0.5 * float(np.linalg.norm(b - a))
        d = float(shapes.distance(mid).min())
        if d <= 0.0:
            return False
        if d > half:
            continue
        if half < resolution:
            return False
        stack += [(a, mid), (mid, b)]
    return True


@dataclass
class PlannerConfig:
    """RRT* settings.

    Attributes:
        time_budget: wall-clock safety cap [s] (see module docstring: hitting it is reported).
        max_iterations: the RRT* iteration budget (makes the result deterministic for a seed).
        range: maximum edge length [m] (0: OMPL's default, a fraction of the box diagonal).
        goal_bias: probability of sampling the goal.
        simplify: shortcut the path afterwards (OMPL path simplifier; deterministic).
    """

    time_budget: float = 30.0
    max_iterations: int = 3000
    range: float = 0.0
    goal_bias: float = 0.05
    simplify: bool = True


def plan_rrt_star(
    lower, upper, start, goal, centers, radii, seed: int = 0, config: PlannerConfig | None = None,
    shapes=None,
) -> np.ndarray:  # fmt: skip
    """Plan a collision-free polyline from ``start`` to ``goal``.

    Args:
        lower, upper: box corners [m] (3,).
        start, goal: (3,) [m]; must be valid.
        centers: (N, 3) sphere centres [m].  radii: (N,) *inflated* radii [m].
        seed: seed of the sampler.  config: :class:`PlannerConfig`.
        shapes: a :class:`~tcbf_drake.core.shapes.ShapeSet` of static shapes, *inflated*
            (or ``None``).

    Returns:
        Waypoints (K, 3) from ``start`` to ``goal`` (K ≥ 2).

    Raises:
        ValueError: start or goal invalid.  PlanningError: no path within the budget.

    After a fresh (not memoized) plan, :data:`LAST_STATS` holds the time to the first
    solution, iterations and path lengths.
    """
    config = config or PlannerConfig()
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    centers = np.asarray(centers, float).reshape(-1, 3)
    radii = np.asarray(radii, float).reshape(-1)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    shape_data = _shape_data(shapes)

    def point_valid(p):
        if np.any(p < lower) or np.any(p > upper):
            return False
        if shapes is not None and len(shapes) and float(shapes.distance(p).min()) <= 0.0:
            return False
        return len(centers) == 0 or bool(np.all(np.sum((centers - p) ** 2, axis=1) > radii**2))

    for name, p in (("start", start), ("goal", goal)):
        if not point_valid(p):
            raise ValueError(
                f"plan_rrt_star: {name} {p.tolist()} is outside the box or inside "
                "an inflated obstacle"
            )

    key = (
        lower.tobytes(),
        upper.tobytes(),
        start.tobytes(),
        goal.tobytes(),
        centers.tobytes(),
        radii.tobytes(),
        json.dumps(shape_data),
        int(seed),
        repr(config),
    )
    if key in _CACHE:
        LAST_STATS.clear()
        return _CACHE[key].copy()
    request = json.dumps(
        {
            "lower": lower.tolist(),
            "upper": upper.tolist(),
            "start": start.tolist(),
            "goal": goal.tolist(),
            "centers": centers.tolist(),
            "radii": radii.tolist(),
            "shapes": shape_data,
            "seed": int(seed),
            "config": dataclasses.asdict(config),
        }
    )
    wait = config.time_budget + 60.0  # child start-up (imports) plus the budget
    try:
        proc = subprocess.run(
            [sys.executable, "-I", "-m", "tcbf_drake.nominal.planner"],
            input=request,
            capture_output=True,
            text=True,
            timeout=wait,
        )
    except subprocess.TimeoutExpired:
        raise PlanningError(f"RRT* child process did not answer within {wait:.0f} s") from None
    try:
        ok, payload, *stats = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        raise PlanningError(
            f"RRT* child process failed (exit code {proc.returncode}): "
            f"{proc.stderr.strip()[-2000:]}"
        ) from None
    if not ok:
        raise PlanningError(payload)
    pts = np.asarray(payload, dtype=float)
    pts[0], pts[-1] = start, goal
    _CACHE[key] = pts
    LAST_STATS.clear()
    LAST_STATS.update(stats[0] if stats else {})
    if LAST_STATS.get("time_cap_hit"):
        import warnings

        warnings.warn(
            f"RRT* stopped at the wall-clock cap (time_budget={config.time_budget} s) after "
            f"{LAST_STATS.get('iterations')} of {config.max_iterations} iterations: the plan "
            "is valid but not reproducible; raise planner.time_budget",
            RuntimeWarning,
            stacklevel=2,
        )
    return pts.copy()


_CACHE: dict = {}


def _child_main() -> None:
    """``python -m tcbf_drake.nominal.planner``: a fresh process that seeds OMPL, plans the
    JSON request read from stdin and prints ``[ok, waypoints | message]`` as JSON."""
    req = json.loads(sys.stdin.read())
    args = [np.asarray(req[k], dtype=float) for k in ("lower", "upper", "start", "goal")]
    centers = np.asarray(req["centers"], dtype=float).reshape(-1, 3)
    radii = np.asarray(req["radii"], dtype=float).reshape(-1)
    try:
        shapes = _shapes_of(req.get("shapes"))
        reply = [
            True,
            _plan_with_ompl(
                *args, centers, radii, int(req["seed"]), PlannerConfig(**req["config"]), shapes
            ),
            LAST_STATS,
        ]
    except PlanningError as e:
        reply = [False, str(e)]
    except Exception as e:  # report, never hang the parent
        reply = [False, f"RRT* failed: {type(e).__name__}: {e}"]
    sys.stdout.write(json.dumps(reply) + "\n")
    sys.stdout.flush()
    os._exit(0)  # skip interpreter teardown (nanobind reports OMPL's Python subclasses)


def _shape_data(shapes):
    """A static :class:`~tcbf_drake.core.shapes.ShapeSet` as JSON-ready lists (or ``None``)."""
    if shapes is None or not len(shapes):
        return None
    if shapes.moving:
        raise ValueError("plan_rrt_star: the planner's shapes must be static")
    return {"kinds": shapes.kinds.tolist(), "centers": shapes.centers.tolist(),
            "rotations": shapes.rotations.tolist(), "dims": shapes.dims.tolist(),
            "inflation": shapes.inflation.tolist(),
            "hulls": [None if h is None else h.vertices.tolist()
                      for h in shapes.hulls]}  # fmt: skip


def _shapes_of(data):
    if not data:
        return None
    from tcbf_drake.core.shapes import ConvexHull, ShapeSet

    hulls = [None if h is None else ConvexHull(h) for h in data.get("hulls") or []] or None
    return ShapeSet(data["kinds"], data["centers"], data["rotations"], data["dims"],
                    data["inflation"], hulls=hulls)  # fmt: skip


def _plan_with_ompl(lower, upper, start, goal, centers, radii, seed, config, shapes=None):
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    ou.RNG.setSeed(int(seed) + 1)  # OMPL rejects seed 0

    def point_valid(p):
        if np.any(p < lower) or np.any(p > upper):
            return False
        if shapes is not None and float(shapes.distance(p).min()) <= 0.0:
            return False
        return len(centers) == 0 or bool(np.all(np.sum((centers - p) ** 2, axis=1) > radii**2))

    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i in range(3):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()

    class Validity(ob.StateValidityChecker):
        def __init__(self, si_):
            super().__init__(si_)

        def isValid(self, s):
            return point_valid(np.array([s[0], s[1], s[2]]))

    class Motion(ob.MotionValidator):
        """Exact segment-versus-sphere check (no sampling along the motion)."""

        def __init__(self, si_):
            super().__init__(si_)

        def checkMotion(self, s1, s2):
            a = np.array([s1[0], s1[1], s1[2]])
            b = np.array([s2[0], s2[1], s2[2]])
            if shapes is not None and not segment_shapes_clear(a, b, shapes):
                return False
            if len(centers) == 0:
                return True
            return bool(np.all(segment_sphere_clearance(a, b, centers, radii) > 0.0))

    validity, motion = Validity(si), Motion(si)
    ss.setStateValidityChecker(validity)
    si.setMotionValidator(motion)
    s_start, s_goal = space.allocState(), space.allocState()
    for i in range(3):
        s_start[i], s_goal[i] = float(start[i]), float(goal[i])
    ss.setStartAndGoalStates(s_start, s_goal, 1e-9)
    planner = og.RRTstar(si)
    planner.setGoalBias(config.goal_bias)
    if config.range > 0:
        planner.setRange(config.range)
    ss.setPlanner(planner)
    ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    t_start = time.monotonic()
    deadline = t_start + config.time_budget
    first = {}

    def stop():
        if "time" not in first and math.isfinite(float(planner.bestCost().value())):
            first["time"] = time.monotonic() - t_start
            first["iterations"] = planner.numIterations()
        return planner.numIterations() >= config.max_iterations or time.monotonic() >= deadline

    ss.solve(ob.PlannerTerminationCondition(stop))
    elapsed = time.monotonic() - t_start
    if not ss.haveExactSolutionPath():
        raise PlanningError(
            f"RRT* found no collision-free path from {start.tolist()} to {goal.tolist()} within "
            f"the budget (time_budget={config.time_budget} s, max_iterations="
            f"{config.max_iterations}; {planner.numIterations()} iterations run)"
        )
    raw_length = ss.getSolutionPath().length()
    if config.simplify:
        ss.simplifySolution(0.5)
    path = ss.getSolutionPath()
    LAST_STATS.clear()
    LAST_STATS.update(
        time_to_first_solution=first.get("time", elapsed),
        first_solution_iterations=first.get("iterations", planner.numIterations()),
        iterations=planner.numIterations(),
        time_cap_hit=bool(planner.numIterations() < config.max_iterations),
        planning_time=elapsed,
        raw_path_length=raw_length,
        path_length=path.length(),
    )
    return [[path.getState(k)[i] for i in range(3)] for k in range(path.getStateCount())]


#: Statistics of the last plan (filled by the child and sent back to the parent).
LAST_STATS: dict = {}


if __name__ == "__main__":
    _child_main()
