"""Benchmarks: filter latency, closed-loop speed, planning cost, memory.

    python -m benchmarks [--out benchmarks/results] [--quick]

Writes ``results.json``, ``results.md`` (the table shown in README) and PNG plots into the
output folder, with the machine and versions recorded. Every timing is the median over
repeated runs after warm-up, with min and max beside it.
"""

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tcbf_drake import __version__
from tcbf_drake.builder import make_transfer, plan_nominal
from tcbf_drake.nominal import planner as rrt
from tcbf_drake.nominal.minsnap import minimum_snap
from tcbf_drake.safety.filter import SOLVERS, FilterConfig, TcbfFilter, rotor_polytope
from tcbf_drake.scenario import Bounds, Obstacle, Scenario, load_scenario

TARGETS = {"tick_us_N10": 40.0, "tick_us_N200": 120.0, "rtf_filtered": 25.0, "minsnap_ms_20": 20.0}


def stats(samples) -> dict:
    a = np.asarray(samples, dtype=float)
    return {
        "median": float(np.median(a)),
        "min": float(a.min()),
        "max": float(a.max()),
        "n": int(a.size),
    }


def machine() -> dict:
    from importlib.metadata import version

    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "tcbf_drake": __version__,
        "drake": version("drake"),
        "numpy": version("numpy"),
        "ompl": version("ompl"),
    }


def recorded_ticks(max_states: int = 40):
    """States and nominal inputs of the default filtered flight at ticks where the filter
    intervened (the QP is solved there), thinned to ``max_states``."""
    from tcbf_drake.flight import fly

    s = load_scenario("forest_demo")
    r, _ = fly(s, use_filter=True)
    active = np.flatnonzero(r.logs["intervention"][0] > 0)
    idx = active[np.linspace(0, len(active) - 1, min(max_states, len(active))).astype(int)]
    # the loggers publish at the end of a tick: state k pairs with the u_nom sampled at k+1
    idx = idx[idx + 1 < r.logs["state"].shape[1]]
    return s, r.logs["state"][:, idx].T, r.logs["u_nom"][:, idx + 1].T


def world_with_obstacles(base: Scenario, N: int, rng) -> Scenario:
    """``base``'s obstacles nearest to its start-goal line (N ≤ 12) or all of them plus
    N − 12 random spheres placed at least 1.5 m from every base obstacle surface."""
    centers, radii = base.centers, base.radii
    if N <= len(centers):
        a, g = np.asarray(base.start), np.asarray(base.goal)
        t = np.clip((centers - a) @ (g - a) / ((g - a) @ (g - a)), 0, 1)
        dist = np.linalg.norm(a + t[:, None] * (g - a) - centers, axis=1) - radii
        keep = np.argsort(dist)[:N]
        centers, radii = centers[keep], radii[keep]
    else:
        extra_c, extra_r = [], []
        lo, hi = np.array([-30.0, -30.0, -10.0]), np.array([40.0, 40.0, 14.0])
        while len(extra_c) < N - len(base.centers):
            c, r = rng.uniform(lo, hi), rng.uniform(0.2, 1.0)
            if np.all(np.linalg.norm(base.centers - c, axis=1) - base.radii - r > 1.5):
                extra_c.append(c)
                extra_r.append(r)
        centers = np.vstack([centers, extra_c])
        radii = np.concatenate([radii, extra_r])
    return Scenario(
        name=f"bench{N}",
        bounds=Bounds([-30, -30, -10], [40, 40, 14]),
        start=base.start,
        goal=base.goal,
        obstacles=[Obstacle(c.tolist(), float(r)) for c, r in zip(centers, radii, strict=True)],
    )


def bench_filter_tick(Ns, repeats, quick) -> dict:
    """One filter tick (witness map, rows, QP, residual) vs N and solver, on states recorded
    from the default filtered flight where the filter intervened (so the QP is solved)."""
    out = {}
    rng = np.random.default_rng(0)
    base, states, unoms = recorded_ticks(15 if quick else 40)
    for N in Ns:
        s = world_with_obstacles(base, N, rng)
        params = s.vehicle_params()
        transfer = make_transfer(s, params)
        G, h, vertices = rotor_polytope(params)
        for solver in SOLVERS:
            filt = TcbfFilter(transfer, G, h, FilterConfig(solver=solver), vertices)
            for x, u in zip(states, unoms, strict=True):  # warm-up
                filt.filter(x, u)
            times, exact, active, stages = [], 0, 0, []
            for _ in range(repeats):
                for x, u in zip(states, unoms, strict=True):
                    t0 = time.perf_counter()
                    r = filt.filter(x, u)
                    times.append((time.perf_counter() - t0) * 1e6)
                    A, b, _ = transfer.qp_rows(x)
                    res = max(
                        float(np.max(b - r["slack"] - A @ r["u_safe"])),
                        float(np.max(filt.G @ r["u_safe"] - filt.h)),
                    )
                    exact += res <= 1e-6
                    active += r["intervention"] > 0
                    stages.append(r["status"])
            out[f"{solver}/N={N}"] = {
                **stats(times),
                "solver": solver,
                "N": N,
                "exact_fraction": exact / len(times),
                "active_fraction": active / len(times),
                "slack_fraction": float(np.mean(np.array(stages) == 1)),
            }
    return out


def bench_flight(quick) -> dict:
    from tcbf_drake.flight import fly

    s = load_scenario("forest_demo")
    plan = plan_nominal(s)
    out = {}
    for label, use_filter in (("nominal", False), ("filtered", True)):
        rtf = []
        for _ in range(1 if quick else 3):
            r, _ = fly(s, use_filter=use_filter, plan=plan)
            rtf.append(r.metrics.real_time_factor)
        out[label] = {
            **stats(rtf),
            "sim_time": r.metrics.sim_time,
            "control_rate_hz": s.filter.rate,
        }
    prof = cProfile.Profile()
    prof.enable()
    fly(s, use_filter=True, plan=plan, duration=4.0)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
    out["profile_top_functions"] = buf.getvalue().splitlines()[:45]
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
    code = (
        "import resource; from tcbf_drake.flight import fly_both; "
        "from tcbf_drake.scenario import load_scenario; fly_both(load_scenario('forest_demo'));"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return {
        "peak_rss_mb": int(r.stdout.strip().splitlines()[-1]) / 1024.0,
        "what": "nominal + filtered default flight in one process (ru_maxrss)",
    }


def plots(results, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for solver in SOLVERS:
        rows = [v for v in results["filter_tick"].values() if v["solver"] == solver]
        Ns = [v["N"] for v in rows]
        ax[0].errorbar(
            Ns,
            [v["median"] for v in rows],
            yerr=[[v["median"] - v["min"] for v in rows], [v["max"] - v["median"] for v in rows]],
            marker="o",
            label=solver,
            capsize=3,
        )
    ax[0].axhline(TARGETS["tick_us_N10"], ls=":", c="g", label="target N=10")
    ax[0].axhline(TARGETS["tick_us_N200"], ls="--", c="g", label="target N=200")
    ax[0].set(
        xscale="log",
        yscale="log",
        xlabel="obstacles N",
        ylabel="filter tick [µs]",
        title="filter tick (median, min-max)",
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


def markdown(results) -> str:
    ft = results["filter_tick"]
    lines = ["| measurement | median | min | max | target |", "|---|---|---|---|---|"]
    for key, v in ft.items():
        tgt = {10: "≤ 40 µs", 200: "≤ 120 µs"}.get(v["N"], "")
        lines.append(
            f"| filter tick, {key} (exact {v['exact_fraction']:.0%}) | "
            f"{v['median']:.0f} µs | {v['min']:.0f} µs | {v['max']:.0f} µs | {tgt} |"
        )
    for label, v in results["flight"].items():
        if label == "profile_top_functions":
            continue
        tgt = "≥ 25×" if label == "filtered" else ""
        lines.append(
            f"| real-time factor, default flight, {label} (500 Hz) | "
            f"{v['median']:.2f}× | {v['min']:.2f}× | {v['max']:.2f}× | {tgt} |"
        )
    for key, v in results["minimum_snap"].items():
        tgt = "≤ 20 ms" if v["waypoints"] == 20 else ""
        lines.append(
            f"| minimum snap, {key} | {v['median']:.1f} ms | {v['min']:.1f} ms | "
            f"{v['max']:.1f} ms | {tgt} |"
        )
    r = results["rrt_star"]
    for k in ("time_to_first_solution_ms", "planning_time_ms"):
        v = r[k]
        lines.append(
            f"| RRT* {k.replace('_ms', '')} (default budget) | {v['median']:.1f} ms | "
            f"{v['min']:.1f} ms | {v['max']:.1f} ms | |"
        )
    v = r["path_length_m"]
    lines.append(
        f"| RRT* path length | {v['median']:.2f} m | {v['min']:.2f} m | {v['max']:.2f} m | |"
    )
    lines.append(
        f"| peak memory, default flight (nominal + filtered) | "
        f"{results['memory']['peak_rss_mb']:.0f} MB | | | |"
    )
    m = results["machine"]
    lines.append("")
    lines.append(
        f"Machine: {m['processor']}, {m['cpu_count']} cores, {m['platform']}; "
        f"Python {m['python']}, drake {m['drake']}, numpy {m['numpy']}, "
        f"ompl {m['ompl']}, tcbf-drake {m['tcbf_drake']}."
    )
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--quick", action="store_true", help="fewer repeats (smoke test)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    q = args.quick
    results = {"machine": machine(), "targets": TARGETS}
    print("filter tick (records the default flight first) ...", flush=True)
    results["filter_tick"] = bench_filter_tick([1, 10, 50, 200], 3 if q else 25, q)
    print("minimum snap ...", flush=True)
    results["minimum_snap"] = bench_minsnap([5, 20, 50], 3 if q else 15)
    print("RRT* ...", flush=True)
    results["rrt_star"] = bench_rrt(2 if q else 5)
    print("closed-loop flights ...", flush=True)
    results["flight"] = bench_flight(q)
    print("memory ...", flush=True)
    results["memory"] = bench_memory()
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "results.md").write_text(markdown(results))
    plots(results, out)
    print(markdown(results))
    print(f"wrote {out}/results.json, results.md, scaling.png")


if __name__ == "__main__":
    main()
