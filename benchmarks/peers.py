"""Side by side with peers, in one process and one run: RotorPy's closed loop, daqp and cbfpy.

    pip install -e ".[bench]"        # rotorpy, daqp, cbfpy[elastiqp] (optional extra)
    python -m benchmarks.peers [--repeats 5] [--out benchmarks/results]

Every timing is CPU time: ``time.process_time`` (all threads of the process) for the flights
and for cbfpy (JAX computes on its own threads), ``time.thread_time`` for this filter's tick
and daqp (single-threaded, and so not charged for idle JAX threads); the measurements of one
comparison are interleaved (A, B, A, B, ...) and repeated, and the medians and their ratio are
written to ``peers.{json,md}``. The machine is shared: compare within one run.

* **Closed loop, 500 Hz.** This project's default flight (``forest_demo``, filtered and
  nominal, the plan computed once) against RotorPy's ``Environment`` (its ``Multirotor``
  Hummingbird, its ``SE3Control``, its ``MinSnap`` through *this project's RRT\\* waypoints*
  (less those within 0.5 m of the previous one: its QP fails on a 9 cm segment),
  ``sim_rate=500``, no mocap, no wind, the same duration. Reported as the real-time factor
  (simulated seconds per CPU second) of each and their ratio.
* **Filter problems.** States and nominal inputs recorded from the default filtered flight at
  ticks where the filter intervened. For every formulation: this filter's whole tick
  (``TcbfFilter.filter``), and daqp on *the same QP* (the formulation's rows and input set at
  that state, the same target ``w``), checked to agree to 1e-6. cbfpy (``qpax`` and
  ``elastiqp`` backends, jitted, warm) on the nearest problem it can state: the double
  integrator with the same sphere barriers ``b1`` and ``α(h) = k_b2 h`` and a box on the
  acceleration (cbfpy takes box input limits, not the thrust cone, and has no ``ε`` term), so
  that ratio compares tools on a close, not identical, problem.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

# cbfpy's recommended CPU settings (it warns without them; elastiqp needs float64): set
# before numpy and jax are imported; BLAS is single-threaded for every contestant
os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from benchmarks.common import machine, recorded_ticks, stats  # noqa: E402

MISSING_HINT = 'the peers are an optional extra: pip install -e ".[bench]"'


def _peers():
    try:
        import cbfpy  # noqa: F401
        import daqp  # noqa: F401
        import rotorpy  # noqa: F401
    except ImportError as exc:
        raise SystemExit(f"benchmarks.peers: {exc}; {MISSING_HINT}") from None


def _cpu(fn):
    t = time.process_time()
    out = fn()
    return time.process_time() - t, out


# -- closed loop --------------------------------------------------------------------------------
def _thinned(pts, min_gap: float = 0.5):
    """The waypoints without those closer than ``min_gap`` [m] to the previous kept one (the end
    point always kept): RotorPy's ``MinSnap`` QP fails (cvxopt returns no solution) on the
    default plan's 9 cm segment."""
    keep = [pts[0]]
    for p in pts[1:-1]:
        if np.linalg.norm(p - keep[-1]) >= min_gap:
            keep.append(p)
    if np.linalg.norm(pts[-1] - keep[-1]) < min_gap and len(keep) > 1:
        keep.pop()
    keep.append(pts[-1])
    return np.array(keep)


def rotorpy_flight(waypoints, duration: float, rate: float = 500.0):
    """A callable that runs RotorPy's closed loop on ``waypoints`` for ``duration`` s."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.trajectories.minsnap import MinSnap
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.world import World

    pts = _thinned(np.asarray(waypoints, dtype=float))
    traj = MinSnap(points=pts, v_avg=1.0, verbose=False)
    lo, hi = pts.min(axis=0) - 20.0, pts.max(axis=0) + 20.0
    world = World.empty((lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))

    def run():
        x0 = {
            "x": pts[0].copy(),
            "v": np.zeros(3),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(4, 1788.53),
        }
        env = Environment(
            vehicle=Multirotor(quad_params, initial_state=x0),
            controller=SE3Control(quad_params),
            trajectory=traj,
            sim_rate=rate,
            world=world,
        )
        res = env.run(t_final=duration, use_mocap=False, terminate=False, plot=False)
        return float(res["time"][-1]), np.asarray(res["state"]["x"][-1])

    return run


def bench_closed_loop(repeats: int) -> dict:
    from tcbf_drake.builder import plan_nominal
    from tcbf_drake.scenario import load_scenario
    from tcbf_drake.simulate import default_duration, fly

    s = load_scenario("forest_demo")
    plan = plan_nominal(s)
    T = default_duration(s, plan)
    runs = {
        "tcbf-drake filtered": lambda: fly(s, plan=plan, use_filter=True)[0].metrics.sim_time,
        "tcbf-drake nominal": lambda: fly(s, plan=plan, use_filter=False)[0].metrics.sim_time,
        "RotorPy": lambda: rotorpy_flight(plan.waypoints, T)()[0],
    }
    for fn in runs.values():  # warm-up (imports, JIT-free but first-call costs)
        fn()
    rtf = {name: [] for name in runs}
    for _ in range(repeats):  # interleaved
        for name, fn in runs.items():
            cpu, sim = _cpu(fn)
            rtf[name].append(sim / cpu)
    out = {name: {**stats(v), "what": "real-time factor by CPU time"} for name, v in rtf.items()}
    out["duration_s"] = T
    out["waypoints"] = len(plan.waypoints)
    rp = np.median(rtf["RotorPy"])
    out["ratio_filtered_to_rotorpy"] = float(np.median(rtf["tcbf-drake filtered"]) / rp)
    out["ratio_nominal_to_rotorpy"] = float(np.median(rtf["tcbf-drake nominal"]) / rp)
    return out


# -- filter problems ----------------------------------------------------------------------------
def _qp_of(filt, x, u):
    """The QP the filter's hard stage solves at ``(x, u)``: ``(target w, A, b, G, h)``."""
    form = filt.formulation
    w = np.asarray(form.nominal(x, u, None), dtype=float)
    if getattr(form, "uses_previous_input", False):
        A, b, _ = form.rows(x, form.initial_input)
    else:
        A, b, _ = form.rows(x)
    adjust = getattr(form, "adjust_nominal", None)
    if adjust is not None and np.any(A @ w < b):
        w = np.asarray(adjust(x, w, A, b, None), dtype=float)
    return w, A, b, filt.G, filt.h


def _daqp_solve(w, A, b, G, h):
    import daqp

    m = len(w)
    C = np.vstack([A, G])
    upper = np.concatenate([np.full(len(b), 1e30), h])
    lower = np.concatenate([b, np.full(len(h), -1e30)])
    x, _, flag, _ = daqp.solve(np.eye(m), -w, C, upper, lower, np.zeros(len(upper), dtype=np.int32))
    return x if flag >= 1 else None


def _cbfpy_filter(scenario, params, backend: str, box):
    import jax.numpy as jnp
    from cbfpy import CBF, CBFConfig

    c = jnp.asarray(scenario.centers)
    rho2 = jnp.asarray(scenario.inflated_radii(params)) ** 2
    k1, k2 = scenario.gains.k_b1, scenario.gains.k_b2

    class Spheres(CBFConfig):
        def __init__(self):
            super().__init__(
                n=6,
                m=3,
                u_min=box[0],
                u_max=box[1],
                backend=backend,
                solver_tol=1e-6 if backend == "elastiqp" else 1e-3,
            )

        def f(self, z):
            return jnp.concatenate([z[3:], jnp.zeros(3)])

        def g(self, z):
            return jnp.vstack([jnp.zeros((3, 3)), jnp.eye(3)])

        def h_1(self, z):
            d = z[:3] - c
            return 2.0 * d @ z[3:] + k1 * (jnp.sum(d * d, axis=1) - rho2)

        def alpha(self, h):
            return k2 * h

    return CBF.from_config(Spheres())


def bench_filter_problems(repeats: int, quick: bool) -> dict:
    from tcbf_drake.factories import make_formulation, make_transfer
    from tcbf_drake.safety.filter import TcbfFilter

    s, X, U = recorded_ticks(15 if quick else 40)
    params = s.vehicle_params()
    transfer = make_transfer(s, params)
    out = {"states": len(X), "obstacles": transfer.num_constraints}
    for name in ("paper", "acceleration", "backstep"):
        s.filter.formulation = name
        filt = TcbfFilter(make_formulation(s, params, transfer), config=s.filter.config())
        qps = [_qp_of(filt, x, u) for x, u in zip(X, U, strict=True)]
        agree = 0
        for w, A, b, G, h in qps:
            ref = _daqp_solve(w, A, b, G, h)
            ours = filt._qp.one_row(w, A, b, b) if filt.config.fast_paths else None
            if ours is None:
                ours, _ = filt._qp.hard_stage(w, A, filt._qp.pruned(A, b), b)
            agree += ref is not None and ours is not None and np.max(np.abs(ref - ours)) <= 1e-6
        tick, solve = [], []
        for _ in range(repeats):  # interleaved: our tick, daqp on the same QP
            for (w, A, b, G, h), x, u in zip(qps, X, U, strict=True):
                t0 = time.thread_time()
                filt.filter(x, u)
                t1 = time.thread_time()
                _daqp_solve(w, A, b, G, h)
                t2 = time.thread_time()
                tick.append((t1 - t0) * 1e6)
                solve.append((t2 - t1) * 1e6)
        out[name] = {
            "tick_us": stats(tick),
            "daqp_us": stats(solve),
            "agree_with_daqp_1e-6": agree / len(qps),
            "ratio_tick_to_daqp": float(np.median(tick) / np.median(solve)),
        }
    # cbfpy on the double integrator with the same barriers (module docstring)
    s.filter.formulation = "acceleration"
    form = make_formulation(s, params, transfer)
    box = (form.vertices.min(axis=0), form.vertices.max(axis=0))
    filt = TcbfFilter(form, config=s.filter.config())
    for backend in ("qpax", "elastiqp"):
        cbf = _cbfpy_filter(s, params, backend, box)
        A_NOM = [np.asarray(form.nominal(x, u, None)) for x, u in zip(X, U, strict=True)]
        for x, a in zip(X, A_NOM, strict=True):  # jit and warm
            np.asarray(cbf.safety_filter(x[:6], a))
        ours, theirs = [], []
        for _ in range(repeats):
            for x, u, a in zip(X, U, A_NOM, strict=True):
                t0 = time.thread_time()
                filt.filter(x, u)
                t1 = time.thread_time()
                c0 = time.process_time()  # JAX computes on its own threads: all of them
                np.asarray(cbf.safety_filter(x[:6], a))  # block until the result exists
                t2 = time.process_time()
                ours.append((t1 - t0) * 1e6)
                theirs.append((t2 - c0) * 1e6)
        out[f"cbfpy_{backend}"] = {
            "cbfpy_us": stats(theirs),
            "acceleration_tick_us": stats(ours),
            "ratio_tick_to_cbfpy": float(np.median(ours) / np.median(theirs)),
        }
    return out


def markdown(res) -> str:
    cl, fp = res["closed_loop"], res["filter_problems"]
    lines = [
        f"Closed loop, 500 Hz, {cl['duration_s']:.1f} s, {cl['waypoints']} RRT* waypoints "
        f"({res['repeats']} interleaved repeats, CPU time, medians):",
        "",
        "| closed loop | real-time factor | min | max |",
        "|---|---|---|---|",
    ]
    for name in ("tcbf-drake filtered", "tcbf-drake nominal", "RotorPy"):
        v = cl[name]
        lines.append(f"| {name} | {v['median']:.2f}× | {v['min']:.2f}× | {v['max']:.2f}× |")
    lines += [
        "",
        f"Filtered flight / RotorPy: **{cl['ratio_filtered_to_rotorpy']:.1f}×**; nominal / "
        f"RotorPy: **{cl['ratio_nominal_to_rotorpy']:.1f}×**.",
        "",
        f"Filter problems: {fp['states']} recorded intervening ticks, N = {fp['obstacles']}.",
        "",
        "| formulation | our tick [µs] | daqp, same QP [µs] | tick / daqp | agree ≤ 1e-6 |",
        "|---|---|---|---|---|",
    ]
    for name in ("paper", "acceleration", "backstep"):
        v = fp[name]
        lines.append(
            f"| {name} | {v['tick_us']['median']:.0f} | {v['daqp_us']['median']:.1f} | "
            f"{v['ratio_tick_to_daqp']:.1f}× | {v['agree_with_daqp_1e-6']:.0%} |"
        )
    lines += ["", "| cbfpy backend | cbfpy [µs] | our acceleration tick [µs] | ours / cbfpy |"]
    lines.append("|---|---|---|---|")
    for backend in ("qpax", "elastiqp"):
        v = fp[f"cbfpy_{backend}"]
        lines.append(
            f"| {backend} | {v['cbfpy_us']['median']:.0f} | "
            f"{v['acceleration_tick_us']['median']:.0f} | {v['ratio_tick_to_cbfpy']:.2f}× |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="fewer states and repeats")
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    _peers()
    from tcbf_drake.threads import single_threaded_blas

    res = {"machine": machine(), "repeats": args.repeats}
    from importlib.metadata import version

    res["machine"].update({p: version(p) for p in ("rotorpy", "daqp", "cbfpy", "jax")})
    with single_threaded_blas():
        print("filter problems ...", flush=True)
        res["filter_problems"] = bench_filter_problems(args.repeats, args.quick)
        print("closed loop ...", flush=True)
        res["closed_loop"] = bench_closed_loop(args.repeats)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "peers.json").write_text(json.dumps(res, indent=2))
    (out / "peers.md").write_text(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
