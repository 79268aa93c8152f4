"""Memory of repeated flights in one process, with and without diagram reuse
(:func:`tcbf_drake.simulate.fly`'s ``reuse``).

    python -m benchmarks.flight_memory [--flights 60] [--duration 2] [--out benchmarks/results]

Each mode runs in a fresh Python process that flies ``--flights`` flights and reads its
resident set size (``VmRSS`` of ``/proc/self/status``) after every flight; the growth per
flight is the slope of a least-squares line over the second half (the first flights warm the
caches). The worlds flown:

* ``same``: ``head_on`` every time (an equal scenario: the diagram's own world);
* ``moved``: ``head_on`` with its sphere, start and goal moved at random each flight (one
  world shape: the world goes into the context, :meth:`~tcbf_drake.builder.
  NavigationDiagram.with_world`);
* ``campaign``: the campaign's random worlds (``tcbf_drake.campaign.worlds.random_world``, 6
  to 14 spheres, so 9 shapes), flown with the straight planner.

Writes ``flight_memory.json`` and ``flight_memory.md``.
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
import numpy as np
from tcbf_drake.campaign.worlds import random_world
from tcbf_drake.scenario import load_scenario, validate_scenario
from tcbf_drake.simulate import fly

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0

n, duration, reuse, worlds = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3] == "1", sys.argv[4]
rng = np.random.default_rng(0)

def world(k):
    if worlds == "same":
        return load_scenario("head_on")
    if worlds == "campaign":
        sc = random_world(0, k)
        sc.planner.algorithm = "straight"
        return validate_scenario(sc)
    sc = load_scenario("head_on")
    sc.name = f"head_on_{k}"
    dy, dz = rng.uniform(-2.0, 2.0), rng.uniform(-0.5, 0.5)
    sc.obstacles[0].center = [rng.uniform(4.0, 6.0), 5.0 + dy, 2.0 + dz]
    sc.start = [1.0, 5.0 + dy + rng.uniform(-0.3, 0.3), 2.0 + dz]
    sc.goal = [9.0, 5.0 + dy + rng.uniform(-0.3, 0.3), 2.0 + dz]
    return validate_scenario(sc)

rss = [rss_mb()]
for k in range(n):
    fly(world(k), duration=duration, reuse=reuse)
    rss.append(rss_mb())
print(json.dumps(rss))
"""

#: (worlds, reuse) per mode, in the order run
MODES = (("same", False), ("same", True), ("moved", False), ("moved", True), ("campaign", True))


def run_mode(flights: int, duration: float, reuse: bool, worlds: str = "same") -> dict:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(flights), str(duration), "1" if reuse else "0", worlds],
        check=True,
        capture_output=True,
        text=True,
    )
    rss = json.loads(out.stdout.strip().splitlines()[-1])
    half = np.arange(len(rss))[len(rss) // 2 :]
    slope = float(np.polyfit(half, np.asarray(rss)[half], 1)[0])
    return {
        "worlds": worlds,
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
    rows = [run_mode(args.flights, args.duration, reuse, worlds) for worlds, reuse in MODES]
    lines = [
        "| worlds | reuse | flights | wall [s] | RSS after the first flight [MB] | "
        "at the end [MB] | growth per flight, second half [MB] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['worlds']} | {'yes' if r['reuse'] else 'no'} | {r['flights']} | "
            f"{r['wall_s']:.0f} | "
            f"{r['rss_after_first_mb']:.0f} | {r['rss_end_mb']:.0f} | "
            f"{r['growth_per_flight_mb']:+.3f} |"
        )
    md = "\n".join(lines) + (
        f"\n\n{args.duration:g} s flights, one process per mode (module docstring: the worlds).\n"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flight_memory.json").write_text(json.dumps(rows, indent=1))
    (out / "flight_memory.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
