"""Fault table: filtered flights under disturbances and faults, with and without the
disturbance bound in the certificate (``disturbances.bound``).

    python -m benchmarks.faults [--seeds 5] [--workers 2] [--out benchmarks/results]

Every stress level is flown on shipped scenarios whose nominal path runs into the obstacles,
once per seed (the seed draws the gusts and the noise), in the acceleration formulation, with
``bound = 0`` (the certificate knows nothing of the disturbance) and with the level's bound.
A *warning* is a flight in which the disturbance monitor flagged ``‖d̂‖ > bound + floor``;
*warned before contact* counts the collisions whose first flag came before the first
contact. Writes ``faults.json`` and ``faults.md`` (the table in README).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

SCENARIOS = ("head_on", "straight_passage", "straight_forest_20", "straight_offset_head_on")

#: Stress level -> (disturbances fields, the bound [m/s²] the certificate is told).
LEVELS = {
    "none": ({}, 0.5),
    "moderate": (
        {
            "wind.mean": "0,4,0",
            "wind.gust_sigma": "4",
            "rotor_efficiency.factor": "0.8",
            "rotor_efficiency.onset": "2",
            "sensor_noise.position": "0.01",
            "sensor_noise.velocity": "0.05",
            "sensor_noise.attitude_deg": "1",
            "delay_ticks": "10",
        },
        1.5,
    ),
    "severe": (
        {
            "wind.mean": "0,4,0",
            "wind.gust_sigma": "8",
            "rotor_efficiency.factor": "0.6",
            "rotor_efficiency.onset": "2",
        },
        3.0,
    ),
}


#: The largest bound the braking formulation's default thrust set has room for (a_b + ε = 4 of a
#: 4.9 m/s² ball): the levels' bounds are capped at it there.
BRAKING_MAX_BOUND = 0.9


def fly_one(job):
    """One filtered flight; returns its row (runs in a worker process)."""
    from tcbf_drake.scenario import load_scenario, set_param, validate_scenario
    from tcbf_drake.simulate import fly
    from tcbf_drake.viz import first_collision

    name, level, seed, with_bound, formulation, overrides = job
    fields, bound = LEVELS[level]
    sc = load_scenario(name)
    sc.filter.formulation = formulation
    for key, value in overrides:  # --filter KEY=VALUE: the scenario's filter section
        set_param(sc, f"filter.{key}", value)
    if formulation == "braking":  # its ball a_b + ε + bound must fit in the thrust set
        bound = min(bound, BRAKING_MAX_BOUND)
    for key, value in fields.items():
        set_param(sc, f"disturbances.{key}", value)
    sc.disturbances.seed = seed
    sc.disturbances.monitor = True  # the warning column in every cell, "none" included
    if with_bound:
        sc.disturbances.bound = bound
    else:  # the monitor still watches (for the warning column), the rows are not tightened
        sc.disturbances.monitor_floor = bound
    validate_scenario(sc)
    t0 = time.process_time()
    result, nav = fly(sc)
    cpu = time.process_time() - t0
    logs, m = result.logs, result.metrics
    hit = first_collision(sc, nav.params, logs)
    flags = logs.get("certificate_violated")
    flag_t = None
    if flags is not None and np.any(flags[0] > 0.5):
        flag_t = float(logs["certificate_violated_t"][np.argmax(flags[0] > 0.5)])
    return {
        "scenario": name,
        "formulation": formulation,
        "bound_value": bound if with_bound else 0.0,
        "safe": bool(m.safe),
        "unsafe_reason": m.unsafe_reason,
        "min_ground_clearance": m.min_ground_clearance,
        "level": level,
        "seed": seed,
        "bound": bool(with_bound),
        "collided": bool(m.collided),
        "min_clearance": m.min_clearance_true,
        "reached_goal": bool(m.reached_goal),
        "qp_failures": m.qp_failures,
        "slack_ticks": m.slack_ticks,
        "warning_ticks": m.certificate_violated_ticks,
        "max_disturbance_estimate": m.max_disturbance_estimate,
        "first_warning": flag_t,
        "first_contact": None if hit is None else hit[0],
        "cpu_s": cpu,
    }


def table(rows) -> str:
    lines = [
        "| stress | bound in the certificate | flights | unsafe | collisions | ground contacts | "
        "warned | warned before contact | min clearance [m] | reached goal | QP failures | "
        "max ‖d̂‖ [m/s²] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for level, (_, bound) in LEVELS.items():
        for with_bound in (False, True):
            rs = [r for r in rows if r["level"] == level and r["bound"] == with_bound]
            if not rs:
                continue
            col = [r for r in rs if r["collided"]]
            warned = [r for r in rs if r["warning_ticks"] > 0]
            before = [
                r
                for r in col
                if r["first_warning"] is not None and r["first_warning"] < r["first_contact"]
            ]
            b = rs[0].get("bound_value", bound)
            label = f"{b:g} m/s²" if with_bound else "none (0)"
            unsafe = sum(not r.get("safe", not r["collided"]) for r in rs)
            ground = sum(r.get("min_ground_clearance", 1.0) < 0 for r in rs)
            lines.append(
                f"| {level} | {label} | {len(rs)} | {unsafe} | {len(col)} | {ground} | "
                f"{len(warned)} | "
                f"{len(before)}/{len(col)} | {min(r['min_clearance'] for r in rs):+.3f} | "
                f"{sum(r['reached_goal'] for r in rs)} | {sum(r['qp_failures'] for r in rs)} | "
                f"{max(r['max_disturbance_estimate'] for r in rs):.2f} |"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    ap.add_argument(
        "--formulation",
        default="acceleration",
        help="the filter's formulation (default acceleration: the table in README; braking "
        "caps the bounds at BRAKING_MAX_BOUND)",
    )
    ap.add_argument("--levels", default=",".join(LEVELS), help="stress levels, comma-separated")
    ap.add_argument("--name", default="faults", help="output file stem")
    ap.add_argument(
        "--filter",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a field of the scenarios' filter section, e.g. braking.feedforward_rate=0 "
        "(repeatable)",
    )
    args = ap.parse_args(argv)
    levels = [lv for lv in args.levels.split(",") if lv]
    overrides = []
    for item in args.filter:
        key, sep, value = item.partition("=")
        if not sep or not key:
            ap.error(f"--filter: expected KEY=VALUE, got {item!r}")
        overrides.append((key, value))
    jobs = [
        (name, level, seed, with_bound, args.formulation, tuple(overrides))
        for level in levels
        for with_bound in (False, True)
        for name in SCENARIOS
        for seed in range(args.seeds)
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(fly_one, jobs))
    wall = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"levels": {k: v[0] for k, v in LEVELS.items()}, "filter": dict(overrides), "rows": rows}
    (out / f"{args.name}.json").write_text(json.dumps(doc, indent=1))
    md = table(rows)
    told = "".join(f", filter.{k}={v}" for k, v in overrides)
    (out / f"{args.name}.md").write_text(
        f"{md}\n\n{len(rows)} flights on {', '.join(SCENARIOS)}, {args.seeds} seeds, "
        f"{args.formulation}{told}, {wall:.0f} s wall on {args.workers} workers.\n"
    )
    print(md)
    print(f"{len(rows)} flights, {wall:.0f} s; wrote {out}/{args.name}.json and .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
