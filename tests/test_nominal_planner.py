"""Tests of ``tcbf_drake.nominal.planner.plan_rrt_star`` (Sec. 4.3): collision-free paths on
seeded random sphere worlds (checked with an independent closest-point test written here),
exact end points, determinism for a seed, the memo, a blocked goal and invalid starts.

Every fresh plan runs in a child interpreter (~0.5 s); this module runs 7 of them."""

import contextlib
import time

import numpy as np
import pytest

from tcbf_drake.nominal import planner
from tcbf_drake.nominal.planner import PlannerConfig, PlanningError, plan_rrt_star

LOWER = np.array([0.0, 0.0, 0.0])
UPPER = np.array([10.0, 10.0, 4.0])
START = np.array([0.5, 5.0, 2.0])
GOAL = np.array([9.5, 5.0, 2.0])
# the iteration cap is reached long before the time budget: deterministic for a seed
CONFIG = PlannerConfig(time_budget=30.0, max_iterations=1000)
SEEDS = [0, 1, 2, 3, 4]


def world(seed, n=10):
    """A sphere blocking the straight line plus n random spheres clear of start and goal."""
    rng = np.random.default_rng(1000 + seed)
    centers, radii = [np.array([5.0, 5.0, 2.0])], [1.2 + 0.1 * seed]
    while len(centers) < n + 1:
        c = rng.uniform([1.5, 0.0, 0.0], [8.5, 10.0, 4.0])
        r = rng.uniform(0.4, 1.1)
        if min(np.linalg.norm(c - START), np.linalg.norm(c - GOAL)) > r + 0.3:
            centers.append(c)
            radii.append(r)
    return np.array(centers), np.array(radii)


def segment_hits_sphere(a, b, c, r):
    """Exact: distance from c to the closest point of segment ab is <= r (scalar math)."""
    d = [b[i] - a[i] for i in range(3)]
    ac = [c[i] - a[i] for i in range(3)]
    dd = sum(x * x for x in d)
    t = 0.0 if dd == 0.0 else max(0.0, min(1.0, sum(ac[i] * d[i] for i in range(3)) / dd))
    q = [a[i] + t * d[i] for i in range(3)]
    return sum((q[i] - c[i]) ** 2 for i in range(3)) <= r * r


def min_clearance(path, centers, radii):
    """min over segments and spheres of (sampled distance − r): a brute-force cross-check
    of :func:`segment_hits_sphere` (2001 samples per segment)."""
    worst = np.inf
    for a, b in zip(path[:-1], path[1:], strict=True):
        s = np.linspace(0.0, 1.0, 2001)[:, None]
        pts = a + s * (b - a)
        for c, r in zip(centers, radii, strict=True):
            worst = min(worst, float(np.min(np.linalg.norm(pts - c, axis=1)) - r))
    return worst


@contextlib.contextmanager
def _no_child_process():
    """Fail the test if the planner starts its child process inside the block (what was
    once a wall-clock bound, which a loaded machine can break)."""

    def refuse(*args, **kwargs):
        raise AssertionError("the planner started a child process")

    saved = planner.subprocess.run
    planner.subprocess.run = refuse
    try:
        yield
    finally:
        planner.subprocess.run = saved


@pytest.fixture(scope="module")
def plans():
    """seed -> (path, plan time [s]); planned once per module."""
    out = {}
    for seed in SEEDS:
        centers, radii = world(seed)
        t = time.perf_counter()
        path = plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=seed, config=CONFIG)
        out[seed] = (path, time.perf_counter() - t)
    print("plan times [s]:", {k: round(v[1], 3) for k, v in out.items()})
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_paths_are_collision_free_with_exact_end_points(plans, seed):
    path, _ = plans[seed]
    centers, radii = world(seed)
    assert path.ndim == 2 and path.shape[1] == 3 and len(path) >= 3  # straight line blocked
    assert np.array_equal(path[0], START) and np.array_equal(path[-1], GOAL)
    assert np.all(path >= LOWER) and np.all(path <= UPPER)
    for a, b in zip(path[:-1], path[1:], strict=True):
        for c, r in zip(centers, radii, strict=True):
            assert not segment_hits_sphere(a.tolist(), b.tolist(), c.tolist(), float(r)), (a, b, c)
    assert min_clearance(path, centers, radii) > 0.0
    # sanity of the independent check itself: the straight line does hit the blocker
    assert segment_hits_sphere(START.tolist(), GOAL.tolist(), centers[0].tolist(), radii[0])


def test_same_seed_same_path_and_memo(plans):
    seed = 0
    centers, radii = world(seed)
    first, _ = plans[seed]
    # memoized: no child process, a copy that the caller may modify
    with _no_child_process():
        memo = plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=seed, config=CONFIG)
    assert np.array_equal(memo, first)
    memo[1] += 100.0
    again = plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=seed, config=CONFIG)
    assert np.array_equal(again, first)
    # really re-plan in a fresh child
    planner._CACHE.clear()
    t = time.perf_counter()
    replanned = plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=seed, config=CONFIG)
    print(f"re-plan time {time.perf_counter() - t:.3f} s")
    assert np.array_equal(replanned, first)


def test_blocked_goal_raises_planning_error_naming_the_budget():
    """A wall of spheres spanning the whole cross-section x = 5 of the box: every segment from
    x < 5 to x > 5 crosses the plane inside the box, at most √2/2 from a grid centre."""
    lower, upper = np.array([0.0, 0.0, 0.0]), np.array([10.0, 4.0, 4.0])
    yy, zz = np.meshgrid(np.arange(0.0, 4.01, 1.0), np.arange(0.0, 4.01, 1.0))
    centers = np.column_stack([np.full(yy.size, 5.0), yy.ravel(), zz.ravel()])
    radii = np.full(len(centers), 0.75)
    start, goal = np.array([1.0, 2.0, 2.0]), np.array([9.0, 2.0, 2.0])
    config = PlannerConfig(time_budget=5.0, max_iterations=300)
    with pytest.raises(PlanningError) as info:
        plan_rrt_star(lower, upper, start, goal, centers, radii, seed=0, config=config)
    msg = str(info.value)
    assert "budget" in msg
    assert "max_iterations=300" in msg and "time_budget=5.0" in msg


@pytest.mark.parametrize(
    "start, goal",
    [
        ([5.0, 5.0, 2.0], GOAL),  # start inside the blocker
        ([5.5, 5.5, 2.3], GOAL),  # start inside, off-centre
        (START, [5.0, 4.2, 2.0]),  # goal inside
        ([-0.1, 5.0, 2.0], GOAL),  # start outside the box
        ([np.nan, 5.0, 2.0], GOAL),  # not a point
    ],
)
def test_invalid_start_or_goal_raises_value_error(start, goal):
    centers, radii = world(0)
    with _no_child_process(), pytest.raises(ValueError):  # rejected before any child process
        plan_rrt_star(LOWER, UPPER, start, goal, centers, radii, seed=0, config=CONFIG)


def test_wall_clock_cap_is_reported_not_silent():
    """With an iteration budget the cap cannot reach, the plan that the wall clock stopped is
    kept, but flagged (stats) and warned about: it is not reproducible."""
    centers, radii = world(7, n=2)
    config = PlannerConfig(time_budget=0.05, max_iterations=10_000_000)
    with pytest.warns(RuntimeWarning, match="wall-clock cap"):
        path = plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=77, config=config)
    assert planner.LAST_STATS["time_cap_hit"] is True
    assert planner.LAST_STATS["iterations"] < config.max_iterations
    np.testing.assert_array_equal(path[0], START)
    # within the iteration budget: no warning, and the flag is False
    plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=78, config=CONFIG)
    assert planner.LAST_STATS["time_cap_hit"] is False


def test_planner_child_ignores_the_working_directory(tmp_path, monkeypatch):
    """The child runs isolated (``python -I``): a package named ``ompl`` in the working
    directory is not imported in place of OMPL."""
    fake = tmp_path / "ompl"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('the fake ompl in the cwd was used')\n")
    monkeypatch.chdir(tmp_path)
    centers, radii = world(8, n=2)
    path = plan_rrt_star(LOWER, UPPER, START, GOAL, centers, radii, seed=88, config=CONFIG)
    assert len(path) >= 2
