"""Campaign worlds: seeded random worlds with a guaranteed free path (see the package
docstring for the distribution)."""

from __future__ import annotations

import numpy as np

from tcbf_drake.scenario import Bounds, Obstacle, PlannerSection, Scenario, validate_scenario


def _segment_distance(p, a, b):
    d = b - a
    t = np.clip((p - a) @ d / (d @ d), 0.0, 1.0)
    return float(np.linalg.norm(a + t * d - p))


def random_world(seed: int, index: int, duration: float | None = None) -> Scenario:
    """World ``index`` of the campaign with seed ``seed`` (distribution in module docstring)."""
    rng = np.random.default_rng([int(seed), int(index)])
    start = np.array([1.0, rng.uniform(2, 8), rng.uniform(1, 3)])
    goal = np.array([9.0, rng.uniform(2, 8), rng.uniform(1, 3)])
    via = np.array([5.0, rng.uniform(1.5, 8.5), rng.uniform(1, 3)])
    base = Scenario(
        name=f"world_{index:04d}",
        bounds=Bounds([0, 0, 0], [10, 10, 4]),
        start=start.round(3).tolist(),
        goal=goal.round(3).tolist(),
        duration=duration,
        seed=int(index),
    )
    base.planner = PlannerSection(margin=0.05, v_max=2.0, a_max=3.0)
    params = base.vehicle_params()
    corridor = params.body_radius + base.planner.margin + 0.15
    keep_out = params.body_radius + max(base.planner.margin, base.filter.margin) + 0.5
    n = int(rng.integers(6, 15))
    obstacles = []
    for _ in range(2000):
        if len(obstacles) == n:
            break
        c = rng.uniform([2.5, 0.5, 0.3], [7.5, 9.5, 3.7])
        r = float(rng.uniform(0.4, 1.0))
        if min(_segment_distance(c, start, via), _segment_distance(c, via, goal)) < r + corridor:
            continue
        if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) < r + keep_out:
            continue
        obstacles.append(Obstacle(c.round(3).tolist(), round(r, 3)))
    base.obstacles = obstacles
    return validate_scenario(base)
