"""Campaign worker memory with and without the flying child's recycling.

    python -m benchmarks.campaign_memory [--worlds 100] [--duration 2] [--recycle 0,50]
                                         [--out benchmarks/results]

For each ``--recycle`` value (0: fly inside the Dask worker, no recycling; N: the worker's
flying child is retired after N flights, :data:`tcbf_drake.campaign.execution.RECYCLE_AFTER`),
one campaign of ``--worlds`` straight-planner worlds (nominal and filtered flights) on a local
cluster of 2 single-threaded workers; after every flight the resident memory (RSS) of each
worker process together with its children is sampled with psutil. Reports the RSS at the
start and the end, its maximum, and the growth per flight (least-squares slope over the second
half of the campaign, per worker). Writes ``campaign_memory.json`` and ``campaign_memory.md``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine


def _rss_tree(pid: int) -> float:
    """RSS [MB] of the process ``pid`` and all its descendants."""
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p, *p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return float("nan")
    total = 0
    for q in procs:
        try:
            total += q.memory_info().rss
        except psutil.NoSuchProcess:
            pass
    return total / 2**20


def run(worlds: int, duration: float, recycle: int) -> dict:
    from tcbf_drake.campaign import execution

    client, cluster = execution.make_cluster_client(2, None)  # as `tcbf-drake campaign` does
    samples = []  # (flights finished, [RSS per worker])
    try:
        with client:
            pids = sorted(client.run(lambda: __import__("os").getpid()).values())

            def progress(done, total, skipped):
                samples.append((done, [_rss_tree(p) for p in pids]))

            t0 = time.monotonic()
            with tempfile.TemporaryDirectory() as tmp:
                execution.run_campaign(
                    worlds,
                    2027,
                    Path(tmp) / "c",
                    params=["planner.algorithm=straight"],
                    duration=duration,
                    progress=progress,
                    client=client,
                    recycle_after=recycle,
                )
            wall = time.monotonic() - t0
    finally:
        cluster.close()
    done = np.array([s[0] for s in samples], float)
    rss = np.array([s[1] for s in samples], float)  # (samples, workers)
    half = done >= done.max() / 2
    slopes = [
        float(np.polyfit(done[half], rss[half, w], 1)[0]) * len(pids)  # per flight of that worker
        for w in range(rss.shape[1])
    ]
    return {
        "recycle_after": recycle,
        "flights": int(done.max()),
        "wall_s": wall,
        "rss_start_mb": [float(x) for x in rss[1]],
        "rss_end_mb": [float(x) for x in rss[-1]],
        "rss_max_mb": [float(x) for x in np.nanmax(rss, axis=0)],
        "growth_mb_per_flight": slopes,
    }


def markdown(res: dict) -> str:
    lines = [
        "| recycle after | flights | wall [s] | worker RSS at start [MB] | at end [MB] | max [MB] "
        "| growth per flight, second half [MB] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res["runs"]:
        fmt = lambda xs: " / ".join(f"{x:.0f}" for x in xs)  # noqa: E731
        lines.append(
            f"| {r['recycle_after'] or 'never'} | {r['flights']} | {r['wall_s']:.0f} "
            f"| {fmt(r['rss_start_mb'])} | {fmt(r['rss_end_mb'])} | {fmt(r['rss_max_mb'])} "
            f"| {' / '.join(f'{x:+.2f}' for x in r['growth_mb_per_flight'])} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=100)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--recycle", default="0,50")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args()
    res = {"machine": machine(), "worlds": args.worlds, "duration": args.duration, "runs": []}
    for r in (int(x) for x in args.recycle.split(",")):
        res["runs"].append(run(args.worlds, args.duration, r))
        print(markdown(res), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign_memory.json").write_text(json.dumps(res, indent=2))
    (out / "campaign_memory.md").write_text(markdown(res))


if __name__ == "__main__":
    main()
