"""The default (``braking``) formulation: its filter tick against the targets, and the
formulations table with one column group per nominal controller.

``python -m benchmarks.braking [--quick] [--workers N] [--formulations a,b] [--out
benchmarks/results]`` writes
``braking.json`` and ``braking.md``:

* **tick**: CPU time (``time.thread_time``) of one ``TcbfFilter.step`` of the braking
  formulation at N = 10 and N = 200 spheres (plus the floor), on ticks recorded from the
  default filtered flight with the LQR nominal (state, ``u_nom`` and the filter's memory at that
  tick), interleaved with the acceleration formulation's tick on the same states and repeated;
  median and p99 against the targets (≤ 40 µs, ≤ 200 µs), and the share of ticks whose
  decision equals the reference filter's (``fast_paths=False``, every stage in full) to 1e-6.
* **table**: every shipped scenario × formulation (``braking``, ``acceleration``, ``paper``,
  ``backstep``) × controller (SE(3), LQR, the test suite's cascaded PD without ``a_nom``):
  unsafe flights, collisions, ground contacts, slack flights, QP failures, goal reached, the
  smallest inflated clearance, and the realisation error on the ticks where the filter was
  engaged (braking: ``λ > 0``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from tcbf_drake.factories import make_formulation, make_transfer
from tcbf_drake.safety.filter import FilterConfig, TcbfFilter
from tcbf_drake.scenario import load_scenario, shipped_names
from tcbf_drake.simulate import fly

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from pd_controller import CascadedPd  # noqa: E402  (the test suite's controller)

from benchmarks.common import machine, world_with_obstacles  # noqa: E402

CONTROLLERS = {"se3": "se3", "lqr": "lqr", "pd": lambda params, sc: CascadedPd(params)}
FORMULATIONS = ("braking", "acceleration", "paper", "backstep", "braking+backup")
#: ``braking+backup``: the braking formulation with its backup check on
#: (``filter.braking.backup_horizon``, :mod:`tcbf_drake.safety.backup`), opt-in.
BACKUP_HORIZON = 3.0


def _configure(sc, name):
    """``sc`` set to fly the table's formulation ``name`` (``braking+backup``: braking with the
    backup check)."""
    sc.filter.formulation = "braking" if name == "braking+backup" else name
    if name == "braking+backup":
        sc.filter.braking.backup_horizon = BACKUP_HORIZON
    return sc


TARGETS = {"median_us": 40.0, "p99_us": 200.0}


def recorded(max_states: int):
    """``(scenario, states, u_noms, memories)`` at ticks of the default filtered forest_demo
    flight with the LQR where the filter was engaged or handing back, thinned."""
    s = load_scenario("forest_demo")
    r, _ = fly(s, controller="lqr")
    lam = r.logs["memory"][0]
    idx = np.flatnonzero(lam > 0)
    idx = idx[np.linspace(0, len(idx) - 1, min(max_states, len(idx))).astype(int)]
    idx = idx[(idx >= 1) & (idx + 1 < r.logs["state"].shape[1])]
    X, U, Mem = r.logs["state"], r.logs["u_nom"], r.logs["memory"]
    # the loggers publish at the end of a tick: state k pairs with the u_nom sampled at k+1,
    # and the memory the tick reads is the one written at k
    return s, X[:, idx].T, U[:, idx + 1].T, Mem[:, idx].T


def bench_tick(Ns, repeats, quick) -> dict:
    base, states, unoms, mems = recorded(20 if quick else 60)
    rng = np.random.default_rng(0)
    out = {}
    for N in Ns:
        s = world_with_obstacles(base, N, rng)
        params = s.vehicle_params()
        transfer = make_transfer(s, params)
        filters, refs = {}, {}
        for name in ("braking", "acceleration", "braking+backup"):
            sc = dataclasses.replace(
                s,
                filter=dataclasses.replace(
                    base.filter, braking=dataclasses.replace(base.filter.braking)
                ),
            )
            _configure(sc, name)
            filters[name] = TcbfFilter(make_formulation(sc, params, transfer))
            refs[name] = TcbfFilter(
                make_formulation(sc, params, transfer), config=FilterConfig(fast_paths=False)
            )
        mem_of = {"braking": list(mems), "acceleration": [None] * len(mems),
                  "braking+backup": list(mems)}  # fmt: skip
        for name, f in filters.items():  # warm-up (compilation, caches)
            for x, u, mm in zip(states, unoms, mem_of[name], strict=True):
                f.step(x, u, None, None, mm)
        times = {name: [] for name in filters}
        for _ in range(repeats):  # interleaved: both formulations on each state in turn
            for k, (x, u) in enumerate(zip(states, unoms, strict=True)):
                for name, f in filters.items():
                    mm = mem_of[name][k]
                    t0 = time.thread_time()
                    f.step(x, u, None, None, mm)
                    times[name].append((time.thread_time() - t0) * 1e6)
        for name, f in filters.items():
            exact = 0
            for x, u, mm in zip(states, unoms, mem_of[name], strict=True):
                a, b = f.filter(x, u, memory=mm), refs[name].filter(x, u, memory=mm)
                exact += bool(
                    np.max(np.abs(a["qp_solution"] - b["qp_solution"])) <= 1e-6
                    and np.max(np.abs(a["u_safe"] - b["u_safe"])) <= 1e-6
                )
            t = np.asarray(times[name])
            out[f"{name}/N={N}"] = {
                "formulation": name,
                "N": N,
                "median_us": float(np.median(t)),
                "p99_us": float(np.percentile(t, 99)),
                "mean_us": float(t.mean()),
                "max_us": float(t.max()),
                "ticks": len(t),
                "exact_fraction": exact / len(states),
            }
    return out


def fly_one(job) -> dict:
    """One filtered flight of the table: ``(formulation, controller, scenario)`` -> its
    numbers (runs in a worker process; the controller by name, resolved here)."""
    form, ctrl, name = job
    sc = _configure(load_scenario(name), form)
    t0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r, _ = fly(sc, controller=CONTROLLERS[ctrl])
    m = r.metrics
    err = r.logs["realisation_error"][0]
    engaged = r.logs["memory"][0] > 0 if "memory" in r.logs else r.logs["intervention"][0] > 0
    return {
        "name": name,
        "cpu_s": time.process_time() - t0,
        "safe": bool(m.safe),
        "unsafe_reason": m.unsafe_reason,
        "collided": bool(m.collided),
        "ground": bool(m.min_ground_clearance < 0),
        "slack": m.slack_ticks > 0,
        "qp_failure": m.qp_failures > 0,
        "reached_goal": bool(m.reached_goal),
        "min_clearance_inflated": float(m.min_clearance_inflated),
        "max_err": float(err[engaged].max()) if engaged.any() else None,
        "p99_err": float(np.percentile(err[engaged], 99)) if engaged.any() else None,
    }


def bench_table(quick, formulations=FORMULATIONS, workers=1) -> dict:
    def names_of(form):  # the sphere-only formulations fly the sphere-only worlds
        names = shipped_names(spheres_only=form not in ("braking", "braking+backup"))
        return names[:3] if quick else names

    jobs = [(form, ctrl, n) for form in formulations for ctrl in CONTROLLERS
            for n in names_of(form)]  # fmt: skip
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as pool:
            flights = list(pool.map(fly_one, jobs))
    else:
        flights = [fly_one(job) for job in jobs]
    rows = {}
    for form in formulations:
        for ctrl in CONTROLLERS:
            fs = [f for (fo, c, _), f in zip(jobs, flights, strict=True) if (fo, c) == (form, ctrl)]
            p99 = [f["p99_err"] for f in fs if f["p99_err"] is not None]
            agg = {
                "flights": len(fs),
                "unsafe": [f"{f['name']} ({f['unsafe_reason']})" for f in fs if not f["safe"]],
                "collided": sum(f["collided"] for f in fs),
                "ground": sum(f["ground"] for f in fs),
                "slack_flights": sum(f["slack"] for f in fs),
                "qp_failure_flights": sum(f["qp_failure"] for f in fs),
                "reached_goal": sum(f["reached_goal"] for f in fs),
                "min_clearance_inflated": min(f["min_clearance_inflated"] for f in fs),
                "max_engaged_realisation_error": max(
                    [f["max_err"] for f in fs if f["max_err"] is not None], default=0.0
                ),
                "median_flight_p99_engaged_realisation_error": (
                    float(np.median(p99)) if p99 else 0.0
                ),
                "cpu_s": sum(f["cpu_s"] for f in fs),
            }
            rows[f"{form}/{ctrl}"] = agg
            print(f"  {form:13s} {ctrl:4s} {json.dumps(agg, default=float)}", flush=True)
    return rows


def markdown(res) -> str:
    lines = [
        "| tick (CPU) | median | p99 | mean | max | target | exact (1e-6) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, v in res["tick"].items():
        tgt = "≤ 40 µs median, ≤ 200 µs p99" if v["formulation"] != "acceleration" else ""
        met = ""
        if v["formulation"] != "acceleration":
            ok = v["median_us"] <= TARGETS["median_us"] and v["p99_us"] <= TARGETS["p99_us"]
            met = " (met)" if ok else " (**not met**)"
        lines.append(
            f"| {key} | {v['median_us']:.1f} µs | {v['p99_us']:.1f} µs | {v['mean_us']:.1f} µs | "
            f"{v['max_us']:.0f} µs | {tgt}{met} | {v['exact_fraction']:.0%} |"
        )
    lines += [
        "",
        "| formulation | controller | flights | unsafe | collisions | ground contacts | "
        "slack flights | QP-failure flights | reached goal | min inflated clearance [m] | "
        "engaged ‖e_a‖ max / median p99 [m/s²] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, v in res["table"].items():
        form, ctrl = key.split("/")
        lines.append(
            f"| {form} | {ctrl} | {v['flights']} | {len(v['unsafe'])} | {v['collided']} | "
            f"{v['ground']} | {v['slack_flights']} | {v['qp_failure_flights']} | "
            f"{v['reached_goal']} | {v['min_clearance_inflated']:+.3f} | "
            f"{v['max_engaged_realisation_error']:.1f} / "
            f"{v['median_flight_p99_engaged_realisation_error']:.1f} |"
        )
    unsafe = [(k, v["unsafe"]) for k, v in res["table"].items() if v["unsafe"]]
    if unsafe:
        lines += ["", "Unsafe flights:", ""]
        lines += [f"- {k}: {', '.join(u)}" for k, u in unsafe]
    m = res["machine"]
    lines += ["", f"Machine: {m['processor']}, {m['cpu_count']} cores; drake {m['drake']}."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--no-table",
        action="store_true",
        help="only the tick (the flights' table is kept from the existing braking.json)",
    )
    ap.add_argument(
        "--formulations",
        default=None,
        help="comma-separated: fly only these formulations' rows and replace them in the "
        "existing braking.json (its tick and other rows are kept)",
    )
    ap.add_argument("--workers", type=int, default=1, help="processes for the table's flights")
    args = ap.parse_args(argv)
    from tcbf_drake import kernels

    kernels.warm_up()
    out = Path(args.out)
    if args.formulations:
        forms = tuple(f for f in args.formulations.split(",") if f)
        unknown = sorted(set(forms) - set(FORMULATIONS))
        if unknown:
            ap.error(f"--formulations: unknown {unknown}; valid names are {list(FORMULATIONS)}")
        res = json.loads((out / "braking.json").read_text())
        res["machine"] = machine()
        new = bench_table(args.quick, forms, args.workers)
        res["table"] = {k: new.get(k, v) for k, v in res["table"].items()}
        res["table"].update({k: v for k, v in new.items() if k not in res["table"]})
    else:
        res = {"machine": machine()}
        res["tick"] = bench_tick((10, 200), 3 if args.quick else 20, args.quick)
        if args.no_table:  # the tick re-measured; the flights' table kept from braking.json
            old = out / "braking.json"
            res["table"] = json.loads(old.read_text()).get("table", {}) if old.exists() else {}
        else:
            res["table"] = bench_table(args.quick, workers=args.workers)
    out.mkdir(parents=True, exist_ok=True)
    (out / "braking.json").write_text(json.dumps(res, indent=1, default=float))
    md = markdown(res)
    (out / "braking.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
