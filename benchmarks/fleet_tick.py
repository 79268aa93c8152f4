"""A fleet vehicle's filter tick, compiled against the general Python path, side by side.

``python -m benchmarks.fleet_tick [--counts 4,8] [--repeats 2] [--out benchmarks/results]``
flies the antipodal swaps of :mod:`benchmarks.fleet` (default filter, SE(3)) twice per
repeat, interleaved: with the compiled braking tick and its pair rows
(:func:`tcbf_drake.safety.braking_tick.pair_rows`, ``pair_push``), and with the general path
(``BrakingFormulation.kernel_tick_data`` returning ``None``, as before the pair rows were
compiled). Writes ``fleet_tick.json`` and ``fleet_tick.md``: CPU time of the simulation
(``time.process_time``), vehicle-ticks per CPU-second, and the flights' outcomes (collisions,
goals, the smallest pair clearance) for both paths.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from benchmarks.common import machine
from benchmarks.fleet import antipodal_world
from tcbf_drake.fleet import fly_fleet
from tcbf_drake.safety.braking import BrakingFormulation

PATHS = ("compiled", "python")


def fly_once(K: int, path: str) -> dict:
    s = antipodal_world(K)
    original = BrakingFormulation.kernel_tick_data
    if path == "python":
        BrakingFormulation.kernel_tick_data = lambda self: None
    try:
        t0 = time.process_time()
        m = fly_fleet(s).metrics.as_dict()
        cpu = time.process_time() - t0
    finally:
        BrakingFormulation.kernel_tick_data = original
    keep = ("vehicle_collisions", "obstacle_collisions", "goals_reached", "vehicles",
            "min_pair_clearance_inflated", "qp_failures", "slack_ticks",
            "vehicle_ticks_per_cpu_second")  # fmt: skip
    return {"cpu_s": cpu, **{k: m[k] for k in keep}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="4,8")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    counts = [int(k) for k in args.counts.split(",")]
    runs: dict = {f"{K}/{p}": [] for K in counts for p in PATHS}
    for r in range(args.repeats):
        for K in counts:
            for p in PATHS if r % 2 == 0 else PATHS[::-1]:  # interleaved, order alternating
                res = fly_once(K, p)
                runs[f"{K}/{p}"].append(res)
                print(K, p, json.dumps(res), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"machine": machine(), "runs": runs}
    (out / "fleet_tick.json").write_text(json.dumps(doc, indent=2))
    lines = [
        "| K | path | CPU [s] (each repeat) | vehicle-ticks per CPU-second (best) | collisions "
        "(vehicles / obstacles) | goals | min pair clearance, inflated [m] | slack ticks |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for K in counts:
        for p in PATHS:
            rs = runs[f"{K}/{p}"]
            last = rs[-1]
            cpus = ", ".join(f"{x['cpu_s']:.1f}" for x in rs)
            lines.append(
                f"| {K} | {p} | {cpus} | "
                f"{max(x['vehicle_ticks_per_cpu_second'] for x in rs):.0f} | "
                f"{last['vehicle_collisions']} / {last['obstacle_collisions']} | "
                f"{last['goals_reached']}/{last['vehicles']} | "
                f"{last['min_pair_clearance_inflated']:+.3f} | {last['slack_ticks']} |"
            )
    mach = doc["machine"]
    lines += ["", f"Machine: {mach.get('processor')}, {mach.get('cpu_count')} cores; drake "
              f"{mach.get('drake')}. Runs interleaved, order alternating per repeat."]  # fmt: skip
    (out / "fleet_tick.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
