"""Memory of repeated flights in one process, with and without diagram reuse
(:func:`tcbf_drake.simulate.fly`'s ``reuse``).

    python -m benchmarks.flight_memory [--flights 60] [--duration 2] [--out benchmarks/results]

Each mode runs in a fresh Python process that flies ``head_on`` ``--flights`` times and reads
its resident set size (``VmRSS`` of ``/proc/self/status``) after every flight; the growth per
flight is the slope of a least-squares line over the second half (the first flights warm the
caches). Writes ``flight_memory.json`` and ``flight_memory.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHILD = """
import json, sys
from tcbf_drake.scenario import load_scenario
from tcbf_drake.simulate import fly

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0

n, duration, reuse = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1"
rss = [rss_mb()]
for _ in range(n):
    fly(load_scenario("head_on"), duration=duration, reuse=reuse)
    rss.append(rss_mb())
print(json.dumps(rss))
"""


def run_mode(flights: int, duration: float, reuse: bool) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(flights), str(duration), "1" if reuse else "0"],
        check=True,
        capture_output=True,
        text=True,
    )
    rss = json.loads(out.stdout.strip().splitlines()[-1])
    half = np.arange(len(rss))[len(rss) // 2 :]
    slope = float(np.polyfit(half, np.asarray(rss)[half], 1)[0])
    return {
        "reuse": reuse,
        "flights": flights,
        "wall_s": time.perf_counter() - t0,
        "rss_start_mb": rss[0],
        "rss_after_first_mb": rss[1],
        "rss_end_mb": rss[-1],
        "growth_per_flight_mb": slope,
        "rss_mb": rss,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=60)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args(argv)
    rows = [run_mode(args.flights, args.duration, reuse) for reuse in (False, True)]
    lines = [
        "| reuse | flights | wall [s] | RSS after the first flight [MB] | at the end [MB] | "
        "growth per flight, second half [MB] |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {'yes' if r['reuse'] else 'no'} | {r['flights']} | {r['wall_s']:.0f} | "
            f"{r['rss_after_first_mb']:.0f} | {r['rss_end_mb']:.0f} | "
            f"{r['growth_per_flight_mb']:+.3f} |"
        )
    md = "\n".join(lines) + f"\n\nhead_on, {args.duration:g} s flights, one process per mode.\n"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flight_memory.json").write_text(json.dumps(rows, indent=1))
    (out / "flight_memory.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
