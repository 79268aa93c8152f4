"""Straight-line worlds: scenarios whose nominal trajectory is the straight segment from start
to goal (``planner: {algorithm: straight}``) and runs through obstacles, so that the safety
filter alone must avoid them.

:func:`straight_forest` draws a seeded forest of spheres around the segment; the shipped
``straight_*`` scenarios in ``models/scenarios/`` are written by :func:`shipped_straight_worlds`
(``python -m tcbf_drake.worlds OUT_DIR`` writes them again; a test checks the shipped files
equal the generator's output, so they stay reproducible).

Forest distribution (``rng = numpy.random.default_rng(seed)``), for a segment of length ``L``
from ``start`` to ``goal``:

* centre ``c = start + s·(goal − start) + r⊥``, ``s ~ U(0.15, 0.85)``, ``r⊥`` perpendicular to
  the segment with length ``U(0, tube)`` and uniform direction; radius ``U(r_min, r_max)``;
* a draw is rejected if its inflated shell (radius + body radius + filter margin) comes within
  ``gap`` of another sphere's inflated shell (trees stand apart: the vehicle can pass between
  any two), or within 0.5 m of the start or the goal; at most 20000 draws;
* the first ``min(⌈n/3⌉, 5)`` spheres are drawn with ``‖r⊥‖ < radius`` (on the path), so the
  nominal flight collides.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tcbf_drake.scenario import Bounds, Obstacle, PlannerSection, Scenario, validate_scenario


def _perpendicular_basis(u: np.ndarray):
    a = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def straight_forest(
    name: str,
    seed: int,
    n_spheres: int,
    start=(1.0, 5.0, 3.0),
    goal=(19.0, 5.0, 3.0),
    bounds=((0.0, 0.0, 0.0), (20.0, 10.0, 6.0)),
    radius_range=(0.3, 0.7),
    tube: float = 1.6,
    gap: float = 0.1,
    v_max: float = 1.5,
    a_max: float = 2.0,
) -> Scenario:
    """A seeded forest of ``n_spheres`` around the straight segment (module docstring).

    Raises ``ValueError`` if the forest cannot be placed in 20000 draws.
    """
    rng = np.random.default_rng(int(seed))
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    seg = goal - start
    u = seg / np.linalg.norm(seg)
    e1, e2 = _perpendicular_basis(u)
    base = Scenario(
        name=name,
        bounds=Bounds(list(bounds[0]), list(bounds[1])),
        start=start.tolist(),
        goal=goal.tolist(),
        seed=int(seed),
        planner=PlannerSection(algorithm="straight", v_max=v_max, a_max=a_max),
    )
    params = base.vehicle_params()
    pad = params.body_radius + base.filter.margin
    on_path = min(-(-n_spheres // 3), 5)
    centers, radii = [], []
    for _ in range(20000):
        if len(radii) == n_spheres:
            break
        r = float(rng.uniform(*radius_range))
        off_max = r if len(radii) < on_path else tube
        theta = rng.uniform(0, 2 * np.pi)
        c = start + rng.uniform(0.15, 0.85) * seg
        c = c + rng.uniform(0, off_max) * (np.cos(theta) * e1 + np.sin(theta) * e2)
        c, r = c.round(3), round(r, 3)
        if np.any(c - r < np.asarray(bounds[0])) or np.any(c + r > np.asarray(bounds[1])):
            continue
        if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) < r + pad + 0.5:
            continue
        if any(
            np.linalg.norm(c - q) < r + s + 2 * pad + gap
            for q, s in zip(centers, radii, strict=True)
        ):
            continue
        centers.append(c)
        radii.append(r)
    if len(radii) < n_spheres:
        raise ValueError(f"straight_forest: placed {len(radii)} of {n_spheres} spheres")
    base.obstacles = [Obstacle(c.tolist(), r) for c, r in zip(centers, radii, strict=True)]
    return validate_scenario(base)


def _single(name, obstacles, start=(1.0, 5.0, 2.0), goal=(9.0, 5.0, 2.0), upper=(10, 10, 5)):
    s = Scenario(
        name=name,
        bounds=Bounds([0.0, 0.0, 0.0], [float(v) for v in upper]),
        start=list(start),
        goal=list(goal),
        obstacles=[Obstacle(list(c), r) for c, r in obstacles],
        planner=PlannerSection(algorithm="straight", v_max=1.5, a_max=2.0),
    )
    return validate_scenario(s)


#: Shipped straight-line worlds: name → (description, factory).
SHIPPED = {
    "straight_forest_10": (
        "10 spheres around an 18 m straight segment",
        lambda: straight_forest("straight_forest_10", 10, 10),
    ),
    "straight_forest_20": (
        "20 spheres around an 18 m straight segment",
        lambda: straight_forest("straight_forest_20", 20, 20),
    ),
    "straight_forest_30": (
        "30 spheres around an 18 m straight segment",
        lambda: straight_forest("straight_forest_30", 30, 30, radius_range=(0.25, 0.5), tube=2.4),
    ),
    "straight_forest_40": (
        "40 spheres around an 18 m straight segment",
        lambda: straight_forest("straight_forest_40", 40, 40, radius_range=(0.2, 0.45), tube=2.8),
    ),
    "straight_forest_tight": (
        "12 larger spheres in a narrower tube (gap between inflated shells 0.1 m or more)",
        lambda: straight_forest("straight_forest_tight", 7, 12, radius_range=(0.5, 0.9), tube=1.4),
    ),
    "straight_passage": (
        "a passage between two spheres side by side; the path is 0.35 m off the gap's centre "
        "and cuts one of them (inflated clearance 0.15 m on each side at the gap's centre)",
        lambda: _single(
            "straight_passage",
            [((5.0, 6.3, 2.0), 0.8), ((5.0, 3.7, 2.0), 0.8)],
            start=(1.0, 5.35, 2.0),
            goal=(9.0, 5.35, 2.0),
        ),
    ),
    "straight_sphere_below": (
        "a sphere directly below the path, which runs 0.1 m into it (true clearance −0.1 m)",
        lambda: _single("straight_sphere_below", [((5.0, 5.0, 1.25), 0.6)]),
    ),
    "straight_offset_head_on": (
        "a sphere almost head-on: centred 0.3 m beside the path at the path's altitude",
        lambda: _single("straight_offset_head_on", [((5.0, 5.3, 2.0), 0.8)]),
    ),
    "straight_wall": (
        "a wall of five spheres across the path with 0.1 m gaps between inflated shells",
        lambda: _single(
            "straight_wall",
            [((5.0, 5.0 + 2.0 * k, 2.0), 0.6) for k in (-2, -1, 0, 1, 2)],
            start=(1.0, 5.4, 2.0),
            goal=(9.0, 5.4, 2.0),
        ),
    ),
}


def shipped_straight_worlds() -> dict[str, Scenario]:
    """The shipped straight-line scenarios, generated afresh."""
    return {name: make() for name, (_, make) in SHIPPED.items()}


def _flow(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def scenario_text(name: str) -> str:
    """YAML text of shipped world ``name``: its description as a comment, then only the fields
    a world defines (filter and gain settings stay the library's defaults)."""
    description, make = SHIPPED[name]
    s = make()
    p = s.planner
    lines = [
        f"# {description}.",
        "# Generated by tcbf_drake/worlds.py (python -m tcbf_drake.worlds); the nominal is the",
        "# straight segment from start to goal, through the obstacles.",
        f"name: {s.name}",
        f"bounds: {{lower: {_flow(s.bounds.lower)}, upper: {_flow(s.bounds.upper)}}}",
        f"start: {_flow(s.start)}",
        f"goal: {_flow(s.goal)}",
        "obstacles:",
        *(f"  - {{center: {_flow(o.center)}, radius: {o.radius!r}}}" for o in s.obstacles),
        f"seed: {s.seed}",
        f"planner: {{algorithm: {p.algorithm}, v_max: {p.v_max!r}, a_max: {p.a_max!r}}}",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """``python -m tcbf_drake.worlds OUT_DIR``: write the shipped straight-line worlds."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m tcbf_drake.worlds OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED:
        (out / f"{name}.yaml").write_text(scenario_text(name))
    print(f"wrote {len(SHIPPED)} scenarios to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
