"""The default flight's CPU time, this tree against another revision, interleaved and repeated.

``python -m benchmarks.flight_speed --base REV [--repeats N] [--out benchmarks/results]``
checks ``REV`` out into a temporary git worktree and alternates, N times, one child process
per flight (``forest_demo``, filtered and nominal, the plan computed once per child before the
clock starts) for the base and for this tree; each child reports the CPU time
(``time.process_time``) of ``fly()`` alone and the simulated time. Medians are written to
``flight_speed.{json,md}``. The machine is shared: compare the two columns of one run, not
runs of different days.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHILD = r"""
import json, sys, time
from tcbf_drake.scenario import load_scenario
from tcbf_drake.builder import plan_nominal
from tcbf_drake.flight import fly
import tcbf_drake
sc = load_scenario("forest_demo")
plan = plan_nominal(sc)
out = {"module": tcbf_drake.__file__}
for label, use_filter in (("filtered", True), ("nominal", False)):
    t = time.process_time()
    r, _ = fly(sc, plan=plan, use_filter=use_filter)
    out[label] = time.process_time() - t
    out[label + "_sim"] = r.metrics.sim_time
print(json.dumps(out))
"""


def _child(tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD],
        env=env,
        cwd=str(tree),  # sys.path[0] is the working directory: make it the tree
        capture_output=True,
        text=True,
        check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if not out["module"].startswith(str(tree)):
        raise RuntimeError(f"the child imported {out['module']}, not the tree {tree}")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", required=True, help="git revision to compare against")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args(argv)
    here = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        subprocess.run(
            ["git", "-C", str(here), "worktree", "add", "--detach", str(base), args.base],
            check=True,
            capture_output=True,
        )
        try:
            runs = {"base": [], "this tree": []}
            for _ in range(args.repeats):  # interleaved
                runs["base"].append(_child(base))
                runs["this tree"].append(_child(here))
        finally:
            subprocess.run(
                ["git", "-C", str(here), "worktree", "remove", "--force", str(base)],
                check=False,
                capture_output=True,
            )
    rows = []
    for name, rs in runs.items():
        row = {"tree": name}
        for label in ("filtered", "nominal"):
            cpu = np.array([r[label] for r in rs])
            sim = np.array([r[label + "_sim"] for r in rs])
            row[f"{label}_cpu_s"] = float(np.median(cpu))
            row[f"{label}_rtf_cpu"] = float(np.median(sim / cpu))
        rows.append(row)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"base": args.base, "repeats": args.repeats, "rows": rows, "runs": runs}
    (out / "flight_speed.json").write_text(json.dumps(doc, indent=2))
    lines = [
        f"forest_demo, {args.repeats} interleaved repeats, medians (base = {args.base})",
        "",
        "| tree | filtered CPU [s] | filtered real-time factor (CPU) | nominal CPU [s] | "
        "nominal real-time factor (CPU) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['tree']} | {r['filtered_cpu_s']:.2f} | {r['filtered_rtf_cpu']:.1f} | "
            f"{r['nominal_cpu_s']:.2f} | {r['nominal_rtf_cpu']:.1f} |"
        )
    (out / "flight_speed.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
