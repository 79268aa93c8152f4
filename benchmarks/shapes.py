"""Obstacles beyond spheres at scale: the braking filter's tick with the broad phase on and off
at 10, 200, 2 000 and 10 000 obstacles, in a forest of poles (cylinders) and a room of shelves
(boxes), and the memory and output size of a 10 000-obstacle flight.

``python -m benchmarks.shapes [--quick] [--out benchmarks/results]`` writes ``shapes.json``
and ``shapes.md``:

* **tick**: for each world and N, a filtered flight with the LQR nominal (broad phase on) is
  recorded tick by tick (state, ``u_nom``, the filter's memory, the time); then
  ``TcbfFilter.step`` of the same formulation with the broad phase on and off is timed on those
  ticks (CPU time, ``time.thread_time``), in whole passes over the ticks, on and off
  alternating, repeated; median and p99, and the
  share of ticks whose ``u_safe`` agrees (to 1e-9) between the two. The worlds keep the same
  density (one pole per 20 m², one shelf per 40 m²) and grow in area with N, the vehicle
  crossing the middle: the nearby obstacles stay about the same, the total grows.
* **memory**: ``tcbf-drake fly`` of the 10 000-pole world in a fresh process (the filtered and
  the nominal flight, every output): its peak resident memory and the size of ``signals.npz``.
* **worlds** (``--worlds``, written to ``shapes_worlds.{json,md}``): every shipped world with
  shapes or moving obstacles, the nominal flight and the default filter with the SE(3)
  controller, the LQR and the test suite's cascaded PD (no ``a_nom``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine
from tcbf_drake.scenario import Obstacle, load_scenario
from tcbf_drake.simulate import fly

SIZES = (10, 200, 2000, 10000)
DENSITY = {"poles": 1 / 20.0, "shelves": 1 / 40.0}  # obstacles per m² of floor


def world(kind: str, count: int, seed: int = 0):
    """``count`` poles (cylinders r = 0.15 m, 3 m tall) or shelves (boxes 2 × 0.4 × 2 m, random
    yaw) at :data:`DENSITY` on a square floor, the straight nominal crossing its middle (20 m),
    obstacles kept 1.5 m from the start and the goal."""
    side = max(22.0, math.sqrt(count / DENSITY[kind]))
    s = load_scenario("head_on")
    s.name = f"{kind}_{count}"
    s.bounds.lower, s.bounds.upper = [0.0, 0.0, 0.0], [side, side, 4.0]
    mid = side / 2
    s.start, s.goal = [mid - 10.0, mid, 1.5], [mid + 10.0, mid, 1.5]
    s.duration = 30.0
    rng = np.random.default_rng(seed)
    obs = []
    while len(obs) < count:
        c = rng.uniform([0.0, 0.0], [side, side])
        if min(math.dist(c, s.start[:2]), math.dist(c, s.goal[:2])) < 1.5:
            continue
        if kind == "poles":
            obs.append(Obstacle(shape="cylinder", center=[*c, 1.5], radius=0.15, length=3.0))
        else:
            yaw = float(rng.uniform(0, 180))
            obs.append(Obstacle(shape="box", center=[*c, 1.0], size=[2.0, 0.4, 2.0],
                                rpy_deg=[0.0, 0.0, yaw]))  # fmt: skip
    s.obstacles = obs
    return s


def record(scenario):
    """The filtered flight's ticks: ``[(x2, u_nom, a_nom, memory, t)]`` and the flight."""
    result, nav = fly(scenario, controller="lqr", reuse=False)
    filt = nav.filter
    logs = result.logs
    X, U = logs.state, logs.signals["u_nom"]
    mem = logs.signals["memory"] if "memory" in logs.signals else None
    t = logs.t("u_nom")
    ts = logs.t("state")
    ticks = []
    for k in range(1, len(t)):
        i = int(np.searchsorted(ts, t[k] - 1e-12))
        ticks.append((X[:, min(i, X.shape[1] - 1)].copy(), U[:, k].copy(), None,
                      None if mem is None else mem[:, k - 1].copy(), float(t[k])))  # fmt: skip
    return ticks, result, filt


def bench_tick(kind, count, repeats):
    from tcbf_drake.factories import make_braking
    from tcbf_drake.safety.filter import TcbfFilter

    s = world(kind, count)
    ticks, result, filt_on = record(s)
    s_off = world(kind, count)
    s_off.filter.braking.broad_phase_rows = 0
    params = s.vehicle_params()
    on = TcbfFilter(make_braking(s, params), config=s.filter.config())
    off = TcbfFilter(make_braking(s_off, params), config=s_off.filter.config())
    # whole passes over the ticks, on and off alternating (their order swapped every repeat):
    # interleaving tick by tick would let the 10 000-row tick flush the caches of the other
    times = {"on": [], "off": []}
    outs = {}
    for rep in range(repeats):
        order = (("on", on), ("off", off)) if rep % 2 == 0 else (("off", off), ("on", on))
        for name, f in order:
            us = []
            for x2, u, a, m, t in ticks:
                c0 = time.thread_time_ns()
                out = f.step(x2, u, a, None, m, t)
                us.append((time.thread_time_ns() - c0) / 1e3)
                if rep == 0:
                    outs.setdefault(name, []).append(out[0].copy())
            times[name] += us
    agree = sum(int(np.allclose(a, b, atol=1e-9)) for a, b in zip(outs["on"], outs["off"],
                                                                 strict=True))  # fmt: skip
    met = result.metrics
    row = {"world": kind, "obstacles": count, "ticks": len(ticks),
           "flight": {"safe": met.safe, "reached_goal": met.reached_goal,
                      "min_clearance_true": met.min_clearance_true,
                      "min_clearance_inflated": met.min_clearance_inflated,
                      "slack_ticks": met.slack_ticks, "qp_failures": met.qp_failures},
           "agree": agree / max(len(ticks), 1)}  # fmt: skip
    for name, v in times.items():
        v = np.asarray(v)
        row[name] = {"median_us": float(np.median(v)), "p99_us": float(np.percentile(v, 99)),
                     "mean_us": float(v.mean())}  # fmt: skip
    return row


def bench_memory(count=10000):
    """``tcbf-drake fly`` of the ``count``-pole world in a fresh process: peak RSS, output
    sizes, wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"poles_{count}.yaml"
        w = world("poles", count)
        lines = [  # compact (a dumped scenario writes every default field: over the 1 MB cap)
            f"name: {w.name}",
            f"bounds: {{lower: {w.bounds.lower}, upper: {w.bounds.upper}}}",
            f"start: {w.start}",
            f"goal: {w.goal}",
            f"duration: {w.duration}",
            "planner: {algorithm: straight, v_max: 1.5, a_max: 2.0}",
            "obstacles:",
        ] + [
            f"  - {{shape: cylinder, center: [{o.center[0]:.3f}, {o.center[1]:.3f}, "
            f"{o.center[2]}], radius: {o.radius}, length: {o.length}}}"
            for o in w.obstacles
        ]
        path.write_text("\n".join(lines) + "\n")
        out = Path(tmp) / "out"
        code = (
            "import resource, sys\n"
            "from tcbf_drake.cli import main\n"
            f"rc = main(['fly', '--scenario', {str(path)!r}, '--out', {str(out)!r},"
            " '--controller', 'lqr'])\n"
            "print('MAXRSS_KB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
            "sys.exit(rc or 0)\n"
        )
        t0 = time.time()
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env=dict(os.environ), timeout=3600)  # fmt: skip
        wall = time.time() - t0
        rss = [ln for ln in proc.stdout.splitlines() if ln.startswith("MAXRSS_KB")]
        sizes = {p.name: p.stat().st_size for p in out.glob("*")} if out.exists() else {}
        return {"obstacles": count, "exit_code": proc.returncode, "wall_s": wall,
                "peak_rss_mb": int(rss[-1].split()[1]) / 1024 if rss else None,
                "output_mb": {k: v / 2**20 for k, v in sorted(sizes.items())},
                "stderr_tail": proc.stderr[-400:]}  # fmt: skip


def bench_worlds() -> dict:
    """Every shipped world with shapes or moving obstacles × (nominal, SE(3), LQR, PD)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from pd_controller import CascadedPd

    from tcbf_drake.scenario import shipped_names

    names = [n for n in shipped_names() if n not in shipped_names(spheres_only=True)]
    rows = []
    for name in names:
        for ctrl in ("nominal", "se3", "lqr", "pd"):
            s = load_scenario(name)
            c = (lambda params, scenario: CascadedPd(params)) if ctrl == "pd" else ctrl
            result, _ = fly(s, controller="se3" if ctrl == "nominal" else c,
                            use_filter=ctrl != "nominal")  # fmt: skip
            m = result.metrics
            rows.append({"world": name, "controller": ctrl, "safe": m.safe,
                         "unsafe_reason": m.unsafe_reason,
                         "min_clearance_true": m.min_clearance_true,
                         "min_clearance_inflated": m.min_clearance_inflated,
                         "reached_goal": m.reached_goal, "final_goal_error": m.final_goal_error,
                         "slack_ticks": m.slack_ticks, "qp_failures": m.qp_failures,
                         "max_tilt_deg": m.max_tilt_deg})  # fmt: skip
            print(json.dumps(rows[-1]), flush=True)
    return {"machine": machine(), "flights": rows}


def worlds_markdown(res) -> str:
    lines = ["| world | flight | safe | min true clearance [m] | min inflated clearance [m] | "
             "goal reached (error [m]) | slack ticks | QP failures | max tilt [°] |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in res["flights"]:
        label = "nominal (SE(3))" if r["controller"] == "nominal" else r["controller"]
        safe = f"{r['safe']}" + ("" if r["safe"] else f" ({r['unsafe_reason']})")
        lines.append(
            f"| {r['world']} | {label} | {safe} | "
            f"{r['min_clearance_true']:+.3f} | {r['min_clearance_inflated']:+.3f} | "
            f"{r['reached_goal']} ({r['final_goal_error']:.2f}) | {r['slack_ticks']} | "
            f"{r['qp_failures']} | {r['max_tilt_deg']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def markdown(res) -> str:
    lines = ["| world | obstacles | ticks | tick, broad phase on: median / p99 [µs CPU] | off: "
             "median / p99 [µs CPU] | u_safe equal | flight: safe, goal, min inflated clearance "
             "[m] |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in res["tick"]:
        f = r["flight"]
        lines.append(
            f"| {r['world']} | {r['obstacles']} | {r['ticks']} | {r['on']['median_us']:.1f} / "
            f"{r['on']['p99_us']:.1f} | {r['off']['median_us']:.1f} / {r['off']['p99_us']:.1f} | "
            f"{100 * r['agree']:.1f}% | {f['safe']}, {f['reached_goal']}, "
            f"{f['min_clearance_inflated']:+.3f} |"
        )
    m = res.get("memory")
    if m:
        outs = ", ".join(f"{k} {v:.1f} MB" for k, v in m["output_mb"].items())
        lines += ["", f"`tcbf-drake fly` of the {m['obstacles']}-pole world (both flights, every "
                  f"output; a fresh process): peak RSS {m['peak_rss_mb']:.0f} MB, exit "
                  f"{m['exit_code']}, {m['wall_s']:.0f} s; {outs}."]  # fmt: skip
    mc = res["machine"]
    lines += ["", f"Machine: {mc.get('processor', '?')}, {mc.get('cpu_count', '?')} cores; "
              f"drake {mc.get('drake', '?')}."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-memory", action="store_true")
    ap.add_argument("--worlds", action="store_true", help="only the shipped shape worlds")
    ap.add_argument(
        "--ticks-from", default=None, help="an earlier run's log: reuse its JSON tick rows"
    )
    args = ap.parse_args(argv)
    from tcbf_drake import kernels

    kernels.warm_up()
    out = Path(args.out)
    if args.worlds:
        res = bench_worlds()
        out.mkdir(parents=True, exist_ok=True)
        (out / "shapes_worlds.json").write_text(json.dumps(res, indent=1, default=float))
        md = worlds_markdown(res)
        (out / "shapes_worlds.md").write_text(md)
        print(md)
        return
    sizes = SIZES[:2] if args.quick else SIZES
    res = {"machine": machine(), "tick": []}
    if args.ticks_from:
        for line in Path(args.ticks_from).read_text().splitlines():
            if line.startswith('{"world"'):
                res["tick"].append(json.loads(line))
    for kind in ("poles", "shelves") if not args.ticks_from else ():
        for n in sizes:
            row = bench_tick(kind, n, 2 if args.quick else 6)
            print(json.dumps(row), flush=True)
            res["tick"].append(row)
    if not args.no_memory:
        res["memory"] = bench_memory(2000 if args.quick else 10000)
        print(json.dumps(res["memory"]), flush=True)
    res["self_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out.mkdir(parents=True, exist_ok=True)
    (out / "shapes.json").write_text(json.dumps(res, indent=1, default=float))
    md = markdown(res)
    (out / "shapes.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
