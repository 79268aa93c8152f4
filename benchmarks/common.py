"""What the benchmark modules share: the machine record, sample statistics, the recorded
ticks of the default flight and the worlds with N obstacles."""

from __future__ import annotations

import os
import platform
import sys

import numpy as np

from tcbf_drake import __version__
from tcbf_drake.scenario import Bounds, Obstacle, Scenario, load_scenario


def stats(samples) -> dict:
    a = np.asarray(samples, dtype=float)
    return {
        "median": float(np.median(a)),
        "min": float(a.min()),
        "max": float(a.max()),
        "n": int(a.size),
    }


def machine() -> dict:
    from importlib.metadata import version

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "tcbf_drake": __version__,
        "drake": version("drake"),
        "numpy": version("numpy"),
        "ompl": version("ompl"),
        "numba": version("numba"),
    }


def recorded_ticks(max_states: int = 40):
    """States and nominal inputs of the default filtered flight at ticks where the filter
    intervened (the QP is solved there), thinned to ``max_states``."""
    from tcbf_drake.flight import fly

    s = load_scenario("forest_demo")
    r, _ = fly(s, use_filter=True)
    active = np.flatnonzero(r.logs["intervention"][0] > 0)
    idx = active[np.linspace(0, len(active) - 1, min(max_states, len(active))).astype(int)]
    # the loggers publish at the end of a tick: state k pairs with the u_nom sampled at k+1
    idx = idx[idx + 1 < r.logs["state"].shape[1]]
    return s, r.logs["state"][:, idx].T, r.logs["u_nom"][:, idx + 1].T


def world_with_obstacles(base: Scenario, N: int, rng) -> Scenario:
    """``base``'s obstacles nearest to its start-goal line (N ≤ 12) or all of them plus
    N − 12 random spheres placed at least 1.5 m from every base obstacle surface."""
    centers, radii = base.centers, base.radii
    if N <= len(centers):
        a, g = np.asarray(base.start), np.asarray(base.goal)
        t = np.clip((centers - a) @ (g - a) / ((g - a) @ (g - a)), 0, 1)
        dist = np.linalg.norm(a + t[:, None] * (g - a) - centers, axis=1) - radii
        keep = np.argsort(dist)[:N]
        centers, radii = centers[keep], radii[keep]
    else:
        extra_c, extra_r = [], []
        lo, hi = np.array([-30.0, -30.0, -10.0]), np.array([40.0, 40.0, 14.0])
        while len(extra_c) < N - len(base.centers):
            c, r = rng.uniform(lo, hi), rng.uniform(0.2, 1.0)
            if np.all(np.linalg.norm(base.centers - c, axis=1) - base.radii - r > 1.5):
                extra_c.append(c)
                extra_r.append(r)
        centers = np.vstack([centers, extra_c])
        radii = np.concatenate([radii, extra_r])
    return Scenario(
        name=f"bench{N}",
        bounds=Bounds([-30, -30, -10], [40, 40, 14]),
        start=base.start,
        goal=base.goal,
        obstacles=[Obstacle(c.tolist(), float(r)) for c, r in zip(centers, radii, strict=True)],
    )
