"""Minimum snap with the default BLAS threads against one thread, interleaved and repeated.

``python -m benchmarks.blas_threads [--out benchmarks/results] [--repeats N]`` times
``minimum_snap`` at K = 5, 20, 50 waypoints by CPU time (``time.process_time``) and wall time,
alternating the two settings call by call, and writes ``blas_threads.{json,md}``. The
"default" setting calls the solver outside :func:`tcbf_drake.threads.single_threaded_blas`
(by calling the private ``_solve``), the "one thread" setting inside it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tcbf_drake.nominal import minsnap
from tcbf_drake.threads import blas_threads, single_threaded_blas


def _time(fn):
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def run(sizes=(5, 20, 50), repeats=30):
    rng = np.random.default_rng(0)
    rows = []
    for K in sizes:
        W = np.cumsum(rng.uniform(0.5, 1.0, (K, 3)), axis=0)
        T = minsnap.allocate_times(W, 1.5, 2.0)
        samples = {"default": [], "one thread": []}
        for _ in range(repeats):
            samples["default"].append(_time(lambda W=W, T=T: minsnap._solve(W, T, "kkt")))
            with single_threaded_blas():
                samples["one thread"].append(_time(lambda W=W, T=T: minsnap._solve(W, T, "kkt")))
        for name, s in samples.items():
            s = np.array(s) * 1e3
            rows.append(
                {
                    "waypoints": K,
                    "setting": name,
                    "cpu_ms_median": float(np.median(s[:, 1])),
                    "wall_ms_median": float(np.median(s[:, 0])),
                    "wall_ms_max": float(s[:, 0].max()),
                }
            )
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="benchmarks/results")
    p.add_argument("--repeats", type=int, default=30)
    args = p.parse_args(argv)
    rows = run(repeats=args.repeats)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "blas_threads.json").write_text(
        json.dumps({"default_blas_threads": blas_threads(), "rows": rows}, indent=2)
    )
    lines = [
        f"BLAS threads by default: {blas_threads()}",
        "",
        "| waypoints | setting | CPU median [ms] | wall median [ms] | wall max [ms] |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['waypoints']} | {r['setting']} | {r['cpu_ms_median']:.2f} | "
            f"{r['wall_ms_median']:.2f} | {r['wall_ms_max']:.2f} |"
        )
    (out / "blas_threads.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
