"""Fleets (:mod:`tcbf_drake.fleet`): antipodal swaps on a circle, every straight nominal
through the centre, with and without 10 spheres in the middle, flown with the default filter.

``python -m benchmarks.fleet [--counts 4,8,16,32] [--spheres 0,10] [--controller se3|lqr|pd]
[--out benchmarks/results]`` writes ``fleet.json`` and ``fleet.md`` (``fleet_lqr.*``,
``fleet_pd.*`` for the others; ``pd``: the test suite's cascaded PD, no ``a_nom``): per
world, the fleet's collisions (between vehicles and with obstacles), the goals reached, the
completion time, the smallest distance between two vehicles, QP failures and slack ticks,
and the throughput in vehicle-ticks per CPU-second (CPU time of the simulation,
``time.process_time``). The worlds are flown one after another in this process (each builds
its own diagram).

The circle's radius grows with K so that neighbours start 1 m apart or more (at least 4 m);
the spheres (radius 0.3 m, seeded) lie within half the radius of the centre, at least 1 m from
each other, on the nominals' crossing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine
from tcbf_drake.fleet import fly_fleet
from tcbf_drake.scenario import FleetSection, Obstacle, Scenario, validate_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from pd_controller import CascadedPd  # noqa: E402  (the test suite's controller, no a_nom)

#: ``--controller`` names that are not registered: the test suite's cascaded PD
CONTROLLERS = {"pd": lambda params, scenario: CascadedPd(params)}

#: [m] the least distance between neighbours on the start circle
NEIGHBOUR_SPACING = 1.0


def antipodal_world(K: int, spheres: int = 0, seed: int = 0) -> Scenario:
    """``K`` vehicles on a circle at 2 m height, each flying to the opposite point (straight
    nominals at 1.5 m/s), with ``spheres`` obstacles near the centre."""
    R = max(4.0, K * NEIGHBOUR_SPACING / (2.0 * math.pi))
    side = 2.0 * R + 4.0
    s = Scenario(name=f"antipodal_{K}" + (f"_spheres_{spheres}" if spheres else ""))
    s.bounds.lower, s.bounds.upper = [0.0, 0.0, 0.0], [side, side, 4.0]
    s.fleet = FleetSection(pattern="antipodal", count=K, radius=R, center=[side / 2, side / 2, 2.0])
    s.planner.algorithm = "straight"
    rng = np.random.default_rng(seed)
    centers = []
    while len(centers) < spheres:
        c = np.array([side / 2, side / 2, 2.0]) + np.append(rng.uniform(-R / 2, R / 2, 2), 0.0)
        if all(np.linalg.norm(c - q) >= 1.0 for q in centers):
            centers.append(c)
    s.obstacles = [Obstacle(center=c.tolist(), radius=0.3) for c in centers]
    # the trajectory (2R at 1.5 m/s) and time to go around the others
    s.duration = float(2.0 * R / 1.5 + 12.0)
    return validate_scenario(s)


def bench(counts, spheres, controller, release=0.0, backup=None) -> dict:
    rows = {}
    for n_sph in spheres:
        for K in counts:
            s = antipodal_world(K, n_sph)
            s.filter.braking.pair_release_speed = float(release)
            if backup is not None:
                s.filter.braking.backup_horizon = float(backup)
            t0 = time.perf_counter()
            flight = fly_fleet(s, controller=CONTROLLERS.get(controller, controller))
            m = flight.metrics.as_dict()
            m["radius_m"] = s.fleet.radius
            m["duration_s"] = s.duration
            m["build_and_fly_wall_s"] = time.perf_counter() - t0
            m["short_of_goal_m"] = [
                round(float(v.metrics.final_goal_error), 3)
                for v in flight.vehicles
                if not v.metrics.reached_goal
            ]
            rows[s.name] = m
            print(s.name, json.dumps({k: m[k] for k in (
                "vehicle_collisions", "obstacle_collisions", "goals_reached", "completion_time",
                "min_separation", "qp_failures", "slack_ticks", "vehicle_ticks_per_cpu_second",
            )}), flush=True)  # fmt: skip
    return rows


def _num(x, fmt="{:.2f}"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def markdown(res: dict) -> str:
    lines = [
        "| world | K | collisions: vehicles / obstacles | unsafe | goals reached | completion "
        "[s] | min distance [m] (pair clearance, inflated) | QP failures | slack ticks | "
        "vehicle-ticks per CPU-second |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in res["worlds"].items():
        lines.append(
            f"| {name} | {m['vehicles']} | {m['vehicle_collisions']} / "
            f"{m['obstacle_collisions']} | {m['unsafe']} | {m['goals_reached']}/{m['vehicles']}"
            f" | {_num(m['completion_time'], '{:.1f}')} | {_num(m['min_separation'])} "
            f"({_num(m['min_pair_clearance_inflated'], '{:+.3f}')}) | {m['qp_failures']} | "
            f"{m['slack_ticks']} | {m['vehicle_ticks_per_cpu_second']:.0f} |"
        )
    short = {n: m["short_of_goal_m"] for n, m in res["worlds"].items() if m["short_of_goal_m"]}
    if short:
        lines.append("")
        lines.append("Vehicles short of the goal [m]: " + "; ".join(
            f"{n}: {', '.join(map(str, v))}" for n, v in short.items()
        ))  # fmt: skip
    mach = res["machine"]
    lines += [
        "",
        f"Controller: {res['controller']}; filter.braking.pair_release_speed "
        f"{res.get('release', 0.0):g} m/s"
        + (
            ""
            if res.get("backup_horizon") is None
            else f"; filter.braking.backup_horizon {res['backup_horizon']:g} s"
        )
        + f". Machine: {mach.get('processor')}, "
        f"{mach.get('cpu_count')} cores; drake {mach.get('drake')}.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="4,8,16,32")
    ap.add_argument("--spheres", default="0,10")
    ap.add_argument("--controller", default="se3")
    ap.add_argument(
        "--release",
        type=float,
        default=0.0,
        help="filter.braking.pair_release_speed [m/s] (0, the default: off); > 0 writes "
        "fleet[_CONTROLLER]_release.*",
    )
    ap.add_argument(
        "--backup",
        type=float,
        default=None,
        help="filter.braking.backup_horizon [s] (default: the scenario's); given, writes "
        "fleet[_CONTROLLER]_backup_H.*",
    )
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    counts = [int(x) for x in args.counts.split(",") if x]
    spheres = [int(x) for x in args.spheres.split(",") if x]
    res = {"machine": machine(), "controller": args.controller}
    res["release"] = args.release
    res["backup_horizon"] = args.backup
    res["worlds"] = bench(counts, spheres, args.controller, args.release, args.backup)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "fleet" if args.controller == "se3" else f"fleet_{args.controller}"
    name += "_release" if args.release else ""
    name += "" if args.backup is None else f"_backup_{args.backup:g}"
    (out / f"{name}.json").write_text(json.dumps(res, indent=1, default=float))
    md = markdown(res)
    (out / f"{name}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
