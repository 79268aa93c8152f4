"""Benchmarks: filter latency, closed-loop speed, planning cost, campaign throughput, memory,
and (with the optional ``bench`` extra) the peers side by side, in one run.

    python -m benchmarks [--out benchmarks/results] [--quick] [--peers]

Writes ``results.json``, ``results.md`` (the table shown in README) and PNG plots into the
output folder, with the machine and versions recorded. Every timing is the median over
repeated runs after warm-up, with min and max beside it; CPU time unless a row says wall.
``--peers`` (needs ``pip install -e ".[bench]"``) adds RotorPy's closed loop, daqp and cbfpy
on the same problems (:mod:`benchmarks.peers`) and their ratios to the table.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine, recorded_ticks, stats, world_with_obstacles
from tcbf_drake.builder import plan_nominal
from tcbf_drake.factories import make_transfer
from tcbf_drake.nominal import planner as rrt
from tcbf_drake.nominal.minsnap import minimum_snap
from tcbf_drake.safety.filter import TcbfFilter
from tcbf_drake.scenario import load_scenario

#: Issue #14's targets (benchmarks, not timed tests).
TARGETS = {
    "tick_us_N10": 40.0,
    "tick_us_N200": 80.0,
    "rtf_filtered": 20.0,
    "rtf_nominal": 30.0,
    "minsnap_ms_20": 5.0,
    "ratio_to_rotorpy": 20.0,
    "ratio_tick_to_daqp": 3.0,
}
FORMULATIONS = ("paper", "acceleration", "backstep")


def bench_filter_tick(Ns, repeats, quick) -> dict:
    """One filter tick (``TcbfFilter.filter``: rows, stages, realisation, outputs) vs N, for
    every formulation with the default solver and, for the paper formulation, every solver; on
    states recorded from the default filtered flight where the filter intervened. CPU time per
    tick (``time.thread_time``), interleaved over the states. *Exact*: the returned decision
    equals the reference filter's (``fast_paths=False``: every stage solved in full) to 1e-6
    and meets the rows to 1e-6 (plus the reported slack)."""
    import dataclasses

    from tcbf_drake.factories import make_formulation

    out = {}
    rng = np.random.default_rng(0)
    base, states, unoms = recorded_ticks(15 if quick else 40)
    cases = [(f, "active_set") for f in FORMULATIONS]
    cases += [("paper", "clarabel"), ("paper", "osqp")]
    for N in Ns:
        s = world_with_obstacles(base, N, rng)
        params = s.vehicle_params()
        transfer = make_transfer(s, params)
        for name, solver in cases:
            if solver != "active_set" and N not in (10, 200):
                continue
            s.filter = dataclasses.replace(base.filter, formulation=name)
            cfg = dataclasses.replace(s.filter.config(), solver=solver)
            filt = TcbfFilter(make_formulation(s, params, transfer), config=cfg)
            ref = TcbfFilter(
                make_formulation(s, params, transfer),
                config=dataclasses.replace(cfg, fast_paths=False, solver="active_set"),
            )
            for x, u in zip(states, unoms, strict=True):  # warm-up
                filt.filter(x, u)
            times, exact, active, stages = [], 0, 0, []
            for _ in range(repeats):
                for x, u in zip(states, unoms, strict=True):
                    t0 = time.thread_time()
                    r = filt.filter(x, u)
                    times.append((time.thread_time() - t0) * 1e6)
                    active += r["intervention"] > 0
                    stages.append(r["status"])
            for x, u in zip(states, unoms, strict=True):
                r, r_ref = filt.filter(x, u), ref.filter(x, u)
                form = filt.formulation
                if getattr(form, "uses_previous_input", False):
                    A, b, _ = form.rows(x, form.initial_input)
                else:
                    A, b, _ = form.rows(x)
                w = r["qp_solution"]
                res = float(np.max(b - r["slack"] - A @ w)) if len(b) else 0.0
                if filt.G is not None:
                    res = max(res, float(np.max(filt.G @ w - filt.h)))
                same = np.max(np.abs(w - r_ref["qp_solution"])) <= 1e-6
                exact += bool(res <= 1e-6 and same)
            out[f"{name}/{solver}/N={N}"] = {
                **stats(times),
                "formulation": name,
                "solver": solver,
                "N": N,
                "exact_fraction": exact / len(states),
                "active_fraction": active / len(times),
                "slack_fraction": float(np.mean(np.array(stages) == 1)),
            }
    return out


def bench_flight(quick) -> dict:
    """Real-time factor (simulated s per CPU s) of the default flight, nominal and filtered in
    each formulation, one plan, interleaved and repeated; and where its time goes
    (:mod:`benchmarks.flight_profile`)."""
    import dataclasses

    from benchmarks.flight_profile import callback_floor, profile_flight
    from tcbf_drake.flight import fly

    s = load_scenario("forest_demo")
    plan = plan_nominal(s)
    runs = {"nominal": (s, False)}
    for name in FORMULATIONS:  # forest_demo's own formulation is the default (acceleration)
        sc = dataclasses.replace(s)
        sc.filter = dataclasses.replace(s.filter, formulation=name)
        runs[f"filtered, {name}" + (" (default)" if name == s.filter.formulation else "")] = (
            sc,
            True,
        )
    for sc, use in runs.values():  # warm-up (kernels compiled or loaded)
        fly(sc, use_filter=use, plan=plan, duration=0.5)
    rtf = {label: [] for label in runs}
    for _ in range(1 if quick else 5):
        for label, (sc, use) in runs.items():
            t0 = time.process_time()
            r, _ = fly(sc, use_filter=use, plan=plan)
            rtf[label].append(r.metrics.sim_time / (time.process_time() - t0))
    out = {
        label: {**stats(v), "sim_time": r.metrics.sim_time, "control_rate_hz": s.filter.rate}
        for label, v in rtf.items()
    }
    out["profile"] = {
        "filtered": profile_flight(True),
        "nominal": profile_flight(False),
        "floor": callback_floor(),
    }
    return out


def bench_minsnap_under_load(K: int = 20, repeats: int = 30) -> dict:
    """Minimum snap at ``K`` waypoints while two busy processes keep both cores at 100%: the
    solving thread's CPU time (``time.thread_time``; process CPU time would also count
    OpenBLAS's idle worker threads, which spin for a while after use) and the wall time per
    solve (median and max)."""
    import subprocess

    rng = np.random.default_rng(1)
    w = np.cumsum(rng.uniform(0.5, 1.5, size=(K, 3)) * rng.choice([-1, 1], size=(K, 3)), axis=0)
    minimum_snap(w)
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"])
        for _ in range(os.cpu_count() or 2)
    ]
    try:
        time.sleep(0.5)
        cpu, wall = [], []
        for _ in range(repeats):
            c0, w0 = time.thread_time(), time.perf_counter()
            minimum_snap(w)
            cpu.append((time.thread_time() - c0) * 1e3)
            wall.append((time.perf_counter() - w0) * 1e3)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return {
        "waypoints": K,
        "busy_processes": len(hogs),
        "cpu_ms": stats(cpu),
        "wall_ms": stats(wall),
    }


def bench_campaign(worlds: int = 4, duration: float = 6.0) -> dict:
    """Campaign throughput: ``tcbf-drake campaign`` on ``worlds`` straight-line worlds (two
    flights each, ``duration`` s), with 1 and 2 local workers; flights per wall minute, the
    whole command (Dask cluster start, planning, flying, report) timed. Needs the
    ``campaign`` extra."""
    import subprocess
    import tempfile

    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                sys.executable, "-m", "tcbf_drake.cli", "campaign", "--worlds", str(worlds),
                "--workers", str(workers), "--planner", "straight", "--duration", str(duration),
                "--out", tmp,
            ]  # fmt: skip
            t0 = time.perf_counter()
            run = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if run.returncode != 0:
                raise RuntimeError(f"benchmarks: the campaign failed: {run.stderr.strip()[-400:]}")
        flights = 2 * worlds
        out[f"workers={workers}"] = {
            "workers": workers,
            "flights": flights,
            "wall_s": wall,
            "flights_per_minute": flights / wall * 60.0,
            "simulated_s_per_wall_s": flights * duration / wall,
        }
    return out


def bench_minsnap(counts, repeats) -> dict:
    rng = np.random.default_rng(1)
    out = {}
    for K in counts:
        w = np.cumsum(rng.uniform(0.5, 1.5, size=(K, 3)) * rng.choice([-1, 1], size=(K, 3)), axis=0)
        minimum_snap(w)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            minimum_snap(w)
            times.append((time.perf_counter() - t0) * 1e3)
        out[f"K={K}"] = {**stats(times), "waypoints": K}
    return out


def bench_rrt(repeats) -> dict:
    s = load_scenario("forest_demo")
    params = s.vehicle_params()
    ttf, length, total = [], [], []
    for seed in range(repeats):
        rrt._CACHE.clear()
        rrt.plan_rrt_star(
            s.bounds.lower,
            s.bounds.upper,
            s.start,
            s.goal,
            s.centers,
            s.planner_radii(params),
            seed=seed,
            config=s.planner.planner(),
        )
        ttf.append(rrt.LAST_STATS["time_to_first_solution"] * 1e3)
        length.append(rrt.LAST_STATS["path_length"])
        total.append(rrt.LAST_STATS["planning_time"] * 1e3)
    return {
        "time_to_first_solution_ms": stats(ttf),
        "path_length_m": stats(length),
        "planning_time_ms": stats(total),
        "budget": {
            "time_budget_s": s.planner.time_budget,
            "max_iterations": s.planner.max_iterations,
        },
    }


def bench_memory() -> dict:
    """Peak RSS of one child process flying the nominal and the filtered default flight, with
    the compiled kernels and without (``TCBF_DRAKE_JIT=0``), in the environment the user would
    have (the peers' settings, e.g. ``XLA_FLAGS``, removed)."""
    # VmHWM of the child's own address space: ru_maxrss would carry the parent's high-water
    # mark across fork + exec (the benchmark process itself, with the peers loaded, is larger)
    code = (
        "from tcbf_drake.flight import fly_both; "
        "from tcbf_drake.scenario import load_scenario; fly_both(load_scenario('forest_demo'));"
        "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])"
    )
    peers_env = ("JAX_ENABLE_X64", "XLA_FLAGS", "OPENBLAS_NUM_THREADS", "TF_CPP_MIN_LOG_LEVEL")
    base = {k: v for k, v in os.environ.items() if k not in peers_env and not k.startswith("TPU_")}
    out = {"what": "nominal + filtered default flight in one process (VmHWM)"}
    for label, jit in (("peak_rss_mb", "1"), ("peak_rss_mb_without_kernels", "0")):
        r = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            check=True,
            env=dict(base, TCBF_DRAKE_JIT=jit),
        )
        out[label] = int(r.stdout.strip().splitlines()[-1]) / 1024.0
    return out


def plots(results, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ft = results["filter_tick"].values()
    for name, solver in [(f, "active_set") for f in FORMULATIONS]:
        rows = [v for v in ft if v["formulation"] == name and v["solver"] == solver]
        ax[0].errorbar(
            [v["N"] for v in rows],
            [v["median"] for v in rows],
            yerr=[[v["median"] - v["min"] for v in rows], [v["max"] - v["median"] for v in rows]],
            marker="o",
            label=name,
            capsize=3,
        )
    ax[0].axhline(TARGETS["tick_us_N10"], ls=":", c="g", label="target N=10")
    ax[0].axhline(TARGETS["tick_us_N200"], ls="--", c="g", label="target N=200")
    ax[0].set(
        xscale="log",
        yscale="log",
        xlabel="obstacles N",
        ylabel="filter tick, CPU [µs]",
        title="filter tick by formulation (median, min-max)",
    )
    ax[0].legend()
    ms = results["minimum_snap"]
    ax[1].errorbar(
        [v["waypoints"] for v in ms.values()],
        [v["median"] for v in ms.values()],
        marker="o",
        capsize=3,
    )
    ax[1].axhline(TARGETS["minsnap_ms_20"], ls=":", c="g", label="target K=20")
    ax[1].set(xlabel="waypoints", ylabel="solve time [ms]", title="minimum snap", yscale="log")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(out / "scaling.png", dpi=110)
    plt.close(fig)


def _met(value, target, larger_is_better=False) -> str:
    ok = value >= target if larger_is_better else value <= target
    return "yes" if ok else "**no**"


def markdown(results) -> str:
    T = TARGETS
    lines = [
        "| measurement | median | min | max | target | met |",
        "|---|---|---|---|---|---|",
    ]
    for key, v in results["filter_tick"].items():
        tgt = {10: T["tick_us_N10"], 200: T["tick_us_N200"]}.get(v["N"])
        met = _met(v["median"], tgt) if tgt else ""
        lines.append(
            f"| filter tick, {key} (exact {v['exact_fraction']:.0%}) | {v['median']:.0f} µs | "
            f"{v['min']:.0f} µs | {v['max']:.0f} µs | {f'≤ {tgt:.0f} µs' if tgt else ''} | {met} |"
        )
    for label, v in results["flight"].items():
        if label == "profile":
            continue
        tgt = T["rtf_nominal"] if label == "nominal" else T["rtf_filtered"]
        tgt = tgt if label in ("nominal",) or "default" in label else None
        met = _met(v["median"], tgt, True) if tgt else ""
        lines.append(
            f"| real-time factor (CPU), default flight, {label}, 500 Hz | {v['median']:.1f}× | "
            f"{v['min']:.1f}× | {v['max']:.1f}× | {f'≥ {tgt:.0f}×' if tgt else ''} | {met} |"
        )
    for key, v in results["minimum_snap"].items():
        tgt = T["minsnap_ms_20"] if v["waypoints"] == 20 else None
        lines.append(
            f"| minimum snap, {key}, idle machine (wall) | {v['median']:.1f} ms | {v['min']:.1f} ms"
            f" | {v['max']:.1f} ms | {f'≤ {tgt:.0f} ms' if tgt else ''} | "
            f"{_met(v['median'], tgt) if tgt else ''} |"
        )
    ml = results["minimum_snap_under_load"]
    for what in ("cpu_ms", "wall_ms"):
        v = ml[what]
        lines.append(
            f"| minimum snap, K={ml['waypoints']}, {ml['busy_processes']} busy processes "
            f"({what[:-3]}) | {v['median']:.1f} ms | {v['min']:.1f} ms | {v['max']:.1f} ms | "
            f"≤ {T['minsnap_ms_20']:.0f} ms | {_met(v['median'], T['minsnap_ms_20'])} |"
        )
    r = results["rrt_star"]
    for k in ("time_to_first_solution_ms", "planning_time_ms"):
        v = r[k]
        lines.append(
            f"| RRT* {k.replace('_ms', '')} (default budget, wall) | {v['median']:.1f} ms | "
            f"{v['min']:.1f} ms | {v['max']:.1f} ms | | |"
        )
    v = r["path_length_m"]
    lines.append(
        f"| RRT* path length | {v['median']:.2f} m | {v['min']:.2f} m | {v['max']:.2f} m | | |"
    )
    for key, v in results["campaign"].items():
        lines.append(
            f"| campaign throughput, {key} ({v['flights']} flights, wall) | "
            f"{v['flights_per_minute']:.1f} flights/min | | | | |"
        )
    mem = results["memory"]
    lines.append(
        f"| peak memory, default flight (nominal + filtered; without the kernels) | "
        f"{mem['peak_rss_mb']:.0f} MB ({mem['peak_rss_mb_without_kernels']:.0f} MB) | | | | |"
    )
    peers = results.get("peers")
    if peers:
        cl, fp = peers["closed_loop"], peers["filter_problems"]
        v = cl["RotorPy"]
        lines.append(
            f"| RotorPy closed loop, same waypoints, 500 Hz: real-time factor (CPU) | "
            f"{v['median']:.2f}× | {v['min']:.2f}× | {v['max']:.2f}× | | |"
        )
        for label, key in (
            ("filtered", "ratio_filtered_to_rotorpy"),
            ("nominal", "ratio_nominal_to_rotorpy"),
        ):
            lines.append(
                f"| ratio, default {label} flight / RotorPy (same run) | {cl[key]:.1f}× | | | "
                f"{'≥ 20×' if label == 'filtered' else ''} | "
                f"{_met(cl[key], T['ratio_to_rotorpy'], True) if label == 'filtered' else ''} |"
            )
        for name in FORMULATIONS:
            v = fp[name]
            lines.append(
                f"| ratio, filter tick / daqp on the same QP, {name} (N = {fp['obstacles']}, "
                f"agree {v['agree_with_daqp_1e-6']:.0%}) | {v['ratio_tick_to_daqp']:.1f}× | | | "
                f"≤ 3× | {_met(v['ratio_tick_to_daqp'], T['ratio_tick_to_daqp'])} |"
            )
        for backend in ("qpax", "elastiqp"):
            v = fp[f"cbfpy_{backend}"]
            lines.append(
                f"| ratio, acceleration tick / cbfpy ({backend}, close problem) | "
                f"{v['ratio_tick_to_cbfpy']:.2f}× | | | | |"
            )
    m = results["machine"]
    lines.append("")
    lines.append(
        f"Machine: {m['processor']}, {m['cpu_count']} cores, {m['platform']}; "
        f"Python {m['python']}, drake {m['drake']}, numpy {m['numpy']}, "
        f"ompl {m['ompl']}, numba {m.get('numba', '?')}, tcbf-drake {m['tcbf_drake']}"
        + (
            f"; rotorpy {m['rotorpy']}, daqp {m['daqp']}, cbfpy {m['cbfpy']}, jax {m['jax']}."
            if peers
            else "."
        )
    )
    from benchmarks.flight_profile import markdown as profile_md

    lines += ["", "Where the default flight's time goes (`benchmarks/flight_profile.py`):", ""]
    lines.append(profile_md(results["flight"]["profile"]))
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--quick", action="store_true", help="fewer repeats (smoke test)")
    ap.add_argument(
        "--peers", action="store_true", help="also time RotorPy, daqp and cbfpy (the bench extra)"
    )
    args = ap.parse_args(argv)
    if args.peers:
        from benchmarks import peers

        peers._peers()  # fail now, with the install hint, not after the other benchmarks
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    q = args.quick
    results = {"machine": machine(), "targets": TARGETS}
    from tcbf_drake import kernels
    from tcbf_drake.threads import single_threaded_blas

    kernels.warm_up()
    with single_threaded_blas():
        print("filter tick (records the default flight first) ...", flush=True)
        results["filter_tick"] = bench_filter_tick([1, 10, 50, 200], 3 if q else 15, q)
        print("closed-loop flights and their profile ...", flush=True)
        results["flight"] = bench_flight(q)
    print("minimum snap ...", flush=True)
    results["minimum_snap"] = bench_minsnap([5, 20, 50], 3 if q else 15)
    results["minimum_snap_under_load"] = bench_minsnap_under_load(repeats=5 if q else 30)
    print("RRT* ...", flush=True)
    results["rrt_star"] = bench_rrt(2 if q else 5)
    print("campaign throughput ...", flush=True)
    results["campaign"] = bench_campaign(2 if q else 4, 4.0 if q else 6.0)
    print("memory ...", flush=True)
    results["memory"] = bench_memory()
    if args.peers:
        from importlib.metadata import version

        print("peers (RotorPy, daqp, cbfpy) ...", flush=True)
        results["machine"].update({p: version(p) for p in ("rotorpy", "daqp", "cbfpy", "jax")})
        with single_threaded_blas():
            results["peers"] = {
                "filter_problems": peers.bench_filter_problems(3 if q else 5, q),
                "closed_loop": peers.bench_closed_loop(1 if q else 3),
                "repeats": 1 if q else 3,
            }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "results.md").write_text(markdown(results))
    plots(results, out)
    print(markdown(results))
    print(f"wrote {out}/results.json, results.md, scaling.png")


if __name__ == "__main__":
    main()
