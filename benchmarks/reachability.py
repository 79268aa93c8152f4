"""Is there a path at all? Whether a scenario's goal can be reached from its start through the
free space of the *inflated* obstacles (every sphere grown to ``ρ_i``, every other static
shape by ``r_B + filter.margin`` through its signed distance, the box shrunk by the same; the
moving obstacles are left out: a path past them is a matter of timing), on a grid (SciPy's
connected-component labelling, 6-connected).

Used to classify a flight that stops short: a *dead end* (start and goal in different free
components at the grid's resolution) or a *filter deadlock* (a path exists). The grid is a
sampled test: a gap narrower than about two cells may be missed, so "dead end" is reported
with the resolution.

``python -m benchmarks.reachability SCENARIO.yaml ... [--resolution 0.04]``
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import ndimage

from tcbf_drake.scenario import load_scenario


def free_grid(scenario, resolution: float = 0.04):
    """``(free (bool grid), origin, resolution)``: cells whose centre is outside every inflated
    sphere and inside the box shrunk by the inflation."""
    params = scenario.vehicle_params()
    infl = params.body_radius + scenario.filter.margin
    lo = np.asarray(scenario.bounds.lower, float) + infl
    hi = np.asarray(scenario.bounds.upper, float) - infl
    axes = [np.arange(lo[k], hi[k] + 1e-9, resolution) for k in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    free = np.ones(X.shape, dtype=bool)
    for c, r in zip(scenario.centers, scenario.inflated_radii(params), strict=True):
        free &= (X - c[0]) ** 2 + (Y - c[1]) ** 2 + (Z - c[2]) ** 2 > r * r
    shapes = scenario.shape_set(infl, static_only=True)
    if len(shapes):
        P = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
        keep = free.ravel()
        d = shapes.distances(P[keep], 0.0)
        out = free.ravel().copy()
        out[np.flatnonzero(keep)] = np.all(d > 0.0, axis=1)
        free = out.reshape(free.shape)
    return free, lo, resolution


def reachable(scenario, resolution: float = 0.04) -> bool:
    """Whether start and goal lie in one free component of :func:`free_grid`."""
    free, lo, res = free_grid(scenario, resolution)
    labels, _ = ndimage.label(free)

    def cell(p):
        idx = np.clip(np.round((np.asarray(p, float) - lo) / res).astype(int), 0,
                      np.array(free.shape) - 1)  # fmt: skip
        return tuple(idx)

    a, b = labels[cell(scenario.start)], labels[cell(scenario.goal)]
    return bool(a and a == b)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="+")
    ap.add_argument("--resolution", type=float, default=0.04)
    args = ap.parse_args(argv)
    for path in args.scenarios:
        s = load_scenario(path)
        verdict = "path exists" if reachable(s, args.resolution) else "dead end"
        print(f"{s.name}: {verdict} (grid {args.resolution} m)")


if __name__ == "__main__":
    main()
