"""Safety campaigns: Monte-Carlo flights over seeded random worlds, on Dask.

``tcbf-drake campaign --worlds N --seed S [--workers K] [--scheduler ADDRESS]
[--param NAME=V1,V2,...] --out DIR`` flies the nominal and the filtered flight on every world
(and every parameter combination) and appends one row per flight to ``DIR/results.csv`` as
each finishes, so a crash loses nothing and a rerun skips finished flights; then writes
``DIR/report.md`` and plots.

Random worlds (:func:`random_world`), with ``rng = numpy.random.default_rng([seed, index])``:

* box ``[0, 10] × [0, 10] × [0, 4]`` m; start ``(1, U(2, 8), U(1, 3))``, goal
  ``(9, U(2, 8), U(1, 3))``;
* a guaranteed free path: a polyline start → ``(5, U(1.5, 8.5), U(1, 3))`` → goal; no sphere
  may come closer to it than body radius + planner margin + 0.15 m;
* ``n ~ U{6, …, 14}`` spheres, radius ``U(0.4, 1.0)`` m, centre uniform in
  ``[2.5, 7.5] × [0.5, 9.5] × [0.3, 3.7]``, rejected (and redrawn, at most 2000 draws) if it
  violates the free path or comes within 0.5 m of start or goal (inflated);
* the RRT* seed is the world index. Worlds are written as scenario YAML that ``tcbf-drake fly``
  accepts (``DIR/worlds/world_0000.yaml``, ``world_0001.yaml``, …).

Execution: a Dask ``LocalCluster`` with one single-threaded worker process per core by default
(``--workers``), or an existing cluster (``--scheduler tcp://host:8786``). A flight that
raises, or whose worker dies, is retried once; then it is recorded as failed with its error.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from tcbf_drake.metrics import FlightMetrics
from tcbf_drake.scenario import (
    Bounds,
    Obstacle,
    PlannerSection,
    Scenario,
    ScenarioError,
    load_scenario,
    set_param,  # noqa: F401  (re-exported: campaign --param)
    validate_scenario,
)

RUN_KEYS = FlightMetrics.names()

#: Columns of an ``ok`` row that must parse as numbers, and as ``True``/``False``.
_NUMERIC = ("min_clearance_true", "intervention_fraction", "qp_failures", "real_time_factor")
_BOOLEAN = ("collided",)
#: Columns of results.csv: the flight's identity, then every RUN metric of metrics.json.
FIELDS = [
    "key",
    "world",
    "world_seed",
    "params",
    "mode",
    "status",
    "error",
    *(k for k in RUN_KEYS if k != "filtered"),
    "attempt_pid",
]
MODES = ("nominal", "filtered")


def _segment_distance(p, a, b):
    d = b - a
    t = np.clip((p - a) @ d / (d @ d), 0.0, 1.0)
    return float(np.linalg.norm(a + t * d - p))


def random_world(seed: int, index: int, duration: float | None = None) -> Scenario:
    """World ``index`` of the campaign with seed ``seed`` (distribution in module docstring)."""
    rng = np.random.default_rng([int(seed), int(index)])
    start = np.array([1.0, rng.uniform(2, 8), rng.uniform(1, 3)])
    goal = np.array([9.0, rng.uniform(2, 8), rng.uniform(1, 3)])
    via = np.array([5.0, rng.uniform(1.5, 8.5), rng.uniform(1, 3)])
    base = Scenario(
        name=f"world_{index:04d}",
        bounds=Bounds([0, 0, 0], [10, 10, 4]),
        start=start.round(3).tolist(),
        goal=goal.round(3).tolist(),
        duration=duration,
        seed=int(index),
    )
    base.planner = PlannerSection(margin=0.05, v_max=2.0, a_max=3.0)
    params = base.vehicle_params()
    corridor = params.body_radius + base.planner.margin + 0.15
    keep_out = params.body_radius + max(base.planner.margin, base.filter.margin) + 0.5
    n = int(rng.integers(6, 15))
    obstacles = []
    for _ in range(2000):
        if len(obstacles) == n:
            break
        c = rng.uniform([2.5, 0.5, 0.3], [7.5, 9.5, 3.7])
        r = float(rng.uniform(0.4, 1.0))
        if min(_segment_distance(c, start, via), _segment_distance(c, via, goal)) < r + corridor:
            continue
        if min(np.linalg.norm(c - start), np.linalg.norm(c - goal)) < r + keep_out:
            continue
        obstacles.append(Obstacle(c.round(3).tolist(), round(r, 3)))
    base.obstacles = obstacles
    return validate_scenario(base)


def parse_params(specs: list[str]) -> list[dict[str, str]]:
    """``["a=1,2", "b=x"]`` → the cartesian product ``[{a: 1, b: x}, {a: 2, b: x}]``."""
    axes = []
    for spec in specs or []:
        if "=" not in spec:
            raise ScenarioError(f"--param: expected NAME=V1,V2,..., got {spec!r}")
        name, values = spec.split("=", 1)
        vals = [v for v in values.split(",") if v != ""]
        if not vals:
            raise ScenarioError(f"--param {name}: no values given")
        axes.append([(name.strip(), v.strip()) for v in vals])
    return [dict(combo) for combo in itertools.product(*axes)] if axes else [{}]


def run_flight(
    world_yaml: str, world: str, mode: str, params: dict, duration: float | None = None
) -> dict:
    """Fly one world in one mode (runs on a worker). Returns the metrics and the worker pid.

    ``world_yaml`` is the scenario *text*, so workers need no shared file system.
    """
    import tempfile

    from tcbf_drake.builder import plan_nominal
    from tcbf_drake.flight import fly

    hook = os.environ.get("TCBF_CAMPAIGN_TEST_KILL")  # test hook: die once on this flight
    if hook:
        marker, target = hook.split("::", 1)
        if target == f"{world}/{mode}" and not Path(marker).exists():
            Path(marker).write_text(str(os.getpid()))
            os._exit(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{world}.yaml"
        path.write_text(world_yaml)
        scenario = load_scenario(path)
    for name, value in params.items():
        set_param(scenario, name, value)
    plan = plan_nominal(scenario)
    result, _ = fly(scenario, use_filter=(mode == "filtered"), plan=plan, duration=duration)
    return {**result.metrics.as_dict(), "attempt_pid": os.getpid()}


def _row(key, world, seed, params, mode, metrics=None, error=""):
    row = {k: "" for k in FIELDS}
    row.update(
        key=key,
        world=world,
        world_seed=seed,
        params=json.dumps(params, sort_keys=True),
        mode=mode,
        status="ok" if metrics is not None else "failed",
        error=error,
    )
    for k, v in (metrics or {}).items():
        if k in row:
            row[k] = v
    return row


def _warn(msg: str) -> None:
    print(f"[tcbf-drake] warning: {msg}", file=sys.stderr, flush=True)


def _repair_torn_tail(path: Path) -> bool:
    """Drop a torn last line of ``path`` (a write cut off mid-row by a crash or a kill): the
    file is truncated after its last newline, so the next row cannot be glued onto it and the
    torn flight is flown again. Returns whether something was dropped."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    with path.open("rb+") as f:
        data = f.read()
        if data.endswith(b"\n"):
            return False
        f.truncate(data.rfind(b"\n") + 1)  # 0 when even the header was torn
    _warn(f"{path}: dropped a torn last line; that flight is flown again")
    return True


def _valid_rows(path: Path):
    """The rows of ``path`` that parse completely (every column present, no extra cells, the
    numbers of an ``ok`` row readable); a row that does not is reported and treated as missing
    (its flight is flown again on a rerun, and the report skips it)."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        for n, row in enumerate(reader, start=2):
            bad = None in row or any(v is None for v in row.values())
            if not bad and row.get("status") == "ok":
                try:
                    for k in _NUMERIC:
                        float(row[k])
                    for k in _BOOLEAN:
                        if row[k] not in ("True", "False"):
                            raise ValueError(k)
                except (KeyError, ValueError):
                    bad = True
            if bad:
                _warn(f"{path}:{n}: a row that cannot be parsed is treated as missing")
                continue
            yield row


def _read_done(path: Path) -> set[str]:
    if not path.is_file():
        return set()
    # failed flights, and rows that cannot be parsed, are flown again on a rerun
    return {r["key"] for r in _valid_rows(path) if r["status"] == "ok"}


def _line(row: dict) -> str:
    """One complete CSV line for ``row`` (written with a single ``write``)."""
    import io

    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=FIELDS).writerow(row)
    return buf.getvalue()


def make_cluster_client(workers: int | None, scheduler: str | None):
    """A Dask client: connect to ``scheduler`` or start a local cluster of ``workers``."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise RuntimeError(
            "tcbf-drake campaign needs Dask: pip install 'tcbf-drake[campaign]' "
            "(or 'dask[distributed]')"
        ) from None

    dask.config.set({"distributed.scheduler.allowed-failures": 1})  # a dead worker: 1 retry
    if scheduler:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",  # localhost only
        silence_logs=40,
    )
    return Client(cluster), cluster


def run_campaign(
    worlds: int,
    seed: int,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    params: list[str] | None = None,
    duration: float | None = None,
    progress=None,
    client=None,
) -> Path:
    """Generate worlds, fly every (world, parameter set, mode), append rows; return the CSV.

    Args:
        worlds, seed: how many random worlds, and the campaign seed.
        out: output folder (``worlds/``, ``results.csv``).
        workers, scheduler: see :func:`make_cluster_client` (ignored if ``client`` is given).
        params: ``["NAME=V1,V2", ...]`` sweeps (cartesian product).
        duration: simulated seconds per flight (default: trajectory end + 3 s).
        progress: ``progress(finished, total, skipped)`` callback (default: a progress bar).
        client: an existing ``distributed.Client`` to use.
    """

    progress = progress or _progress_printer()
    out = Path(out)
    (out / "worlds").mkdir(parents=True, exist_ok=True)
    combos = parse_params(params)
    jobs = []
    for i in range(worlds):
        path = out / "worlds" / f"world_{i:04d}.yaml"
        if not path.is_file():
            path.write_text(random_world(seed, i).to_yaml())
        for combo in combos:
            for mode in MODES:
                key = f"{seed}/{i}/{json.dumps(combo, sort_keys=True)}/{mode}"
                jobs.append((key, i, combo, mode, str(path)))
    csv_path = out / "results.csv"
    _repair_torn_tail(csv_path)
    done = _read_done(csv_path)
    todo = [j for j in jobs if j[0] not in done]
    progress(0, len(todo), len(jobs) - len(todo))
    if not todo:
        return csv_path
    own_client = client is None
    cluster = None
    if own_client:
        client, cluster = make_cluster_client(workers, scheduler)
    from distributed import as_completed

    new = not csv_path.is_file() or csv_path.stat().st_size == 0
    try:
        with csv_path.open("a", newline="") as f:
            if new:
                f.write(",".join(FIELDS) + "\r\n")
                f.flush()
            futures = {}
            for key, i, combo, mode, path in todo:
                fut = client.submit(
                    run_flight,
                    Path(path).read_text(),
                    f"world_{i:04d}",
                    mode,
                    combo,
                    duration,
                    key=key,
                    retries=1,
                    pure=False,
                )
                futures[fut] = (key, i, combo, mode)
            finished = 0
            for fut in as_completed(futures):
                key, i, combo, mode = futures[fut]
                try:
                    row = _row(key, f"world_{i:04d}", seed, combo, mode, fut.result())
                except Exception as e:  # failed twice (exception or dead worker): record it
                    row = _row(
                        key,
                        f"world_{i:04d}",
                        seed,
                        combo,
                        mode,
                        error=f"{type(e).__name__}: {e}"[:500],
                    )
                f.write(_line(row))  # one write of a complete line, then on disk
                f.flush()
                os.fsync(f.fileno())
                finished += 1
                progress(finished, len(todo), len(jobs) - len(todo))
    finally:
        if own_client:
            client.close()
            if cluster is not None:
                cluster.close()
    return csv_path


def _progress_printer(stream=None):
    stream = stream or sys.stderr
    t0 = time.monotonic()

    def show(finished, total, skipped):
        elapsed = time.monotonic() - t0
        rate = finished / elapsed if elapsed > 0 and finished else 0.0
        eta = (total - finished) / rate if rate > 0 else float("nan")
        width = 30
        fill = int(width * finished / total) if total else width
        eta_s = f"{eta:5.0f} s" if math.isfinite(eta) else "   ?  "
        stream.write(
            f"\r[{'#' * fill}{'.' * (width - fill)}] {finished}/{total} flights "
            f"({skipped} already done)  {rate * 60:5.1f}/min  ETA {eta_s}"
        )
        if finished == total:
            stream.write("\n")
        stream.flush()

    return show


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval for a binomial proportion ``k/n``."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def read_rows(csv_path: Path) -> list[dict]:
    """Rows of the results table; for a key flown more than once (a failure retried by a
    rerun) the last row counts."""
    last = {r["key"]: r for r in _valid_rows(Path(csv_path))}
    return list(last.values())


def summarize(csv_path: Path, out: Path | None = None) -> str:
    """Markdown report (collision rates with 95% CIs, distributions) and plots."""
    rows = read_rows(csv_path)
    out = Path(out or Path(csv_path).parent)
    lines = [f"# Safety campaign: {Path(csv_path).parent.name}", ""]
    groups = sorted({r["params"] for r in rows})
    lines += [
        "| parameters | mode | flights | failed | collisions | collision rate (95% CI) | "
        "median min clearance [m] | median intervention | QP failures (total) | "
        "median RTF |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    stats = {}
    for g in groups:
        for mode in MODES:
            rs = [r for r in rows if r["params"] == g and r["mode"] == mode]
            ok = [r for r in rs if r["status"] == "ok"]
            k = sum(r["collided"] == "True" for r in ok)
            lo, hi = wilson_interval(k, len(ok))
            clear = np.array([float(r["min_clearance_true"]) for r in ok]) if ok else np.array([])
            interv = (
                np.array([float(r["intervention_fraction"]) for r in ok]) if ok else np.array([])
            )
            qpf = sum(int(float(r["qp_failures"])) for r in ok)
            rtf = np.array([float(r["real_time_factor"]) for r in ok]) if ok else np.array([])
            stats[(g, mode)] = (clear, interv, rtf)
            rate = k / len(ok) if ok else float("nan")
            med = lambda a: f"{np.median(a):.3f}" if a.size else "–"  # noqa: E731
            lines.append(
                f"| {g} | {mode} | {len(rs)} | {len(rs) - len(ok)} | {k} | "
                f"{rate:.1%} [{lo:.1%}, {hi:.1%}] | {med(clear)} | {med(interv)} | "
                f"{qpf} | {med(rtf)} |"
            )
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "## Failed flights", ""]
        lines += [f"- {r['world']} {r['mode']} {r['params']}: {r['error']}" for r in failed]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for (g, mode), (clear, interv, rtf) in stats.items():
        label = f"{mode} {g if len(groups) > 1 else ''}".strip()
        if clear.size:
            ax[0].hist(clear, bins=20, alpha=0.5, label=label)
            ax[1].hist(interv, bins=20, alpha=0.5, label=label)
            ax[2].hist(rtf, bins=20, alpha=0.5, label=label)
    ax[0].axvline(0, c="k")
    ax[0].set(xlabel="min true clearance [m]", ylabel="flights")
    ax[1].set(xlabel="intervention fraction")
    ax[2].set(xlabel="real-time factor")
    ax[0].legend()
    fig.tight_layout()
    fig.savefig(out / "campaign_distributions.png", dpi=100)
    plt.close(fig)
    lines += ["", "![distributions](campaign_distributions.png)", ""]
    report = "\n".join(lines) + "\n"
    (out / "report.md").write_text(report)
    return report


def add_campaign_arguments(p) -> None:
    """Add the ``tcbf-drake campaign`` options to the argparse parser ``p``."""
    p.add_argument("--worlds", type=int, required=True, help="number of random worlds")
    p.add_argument("--seed", type=int, default=0, help="campaign seed")
    p.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: all cores)"
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of an existing Dask scheduler, e.g. tcp://host:8786",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        help="sweep NAME=V1,V2,... (dotted scenario field, e.g. gains.k_b1=1,2)",
    )
    p.add_argument(
        "--formulation",
        default=None,
        help="tCBF-QP formulation(s) for the filtered flights, comma-separated "
        "(e.g. paper,acceleration; a sweep over filter.formulation)",
    )
    p.add_argument(
        "--planner",
        default=None,
        choices=("rrt_star", "straight"),
        help="nominal planner for every world (straight: the segment start → goal, through "
        "the obstacles, so that the filter alone must avoid them)",
    )
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per flight")
    p.add_argument("--out", required=True, help="output folder")


def campaign_params(args) -> list[str]:
    """The ``--param`` sweeps with ``--formulation`` and ``--planner`` folded in (as the
    fields ``filter.formulation`` and ``planner.algorithm``, so they are recorded in the
    ``params`` column of results.csv and reruns tell them apart)."""
    params = list(args.param or [])
    if getattr(args, "formulation", None):
        params.append(f"filter.formulation={args.formulation}")
    if getattr(args, "planner", None):
        params.append(f"planner.algorithm={args.planner}")
    return params


def run_campaign_command(args) -> int:
    """Entry point of ``tcbf-drake campaign``; exit code 2 on bad input."""
    try:
        if args.worlds < 1:
            raise ScenarioError(f"--worlds: must be >= 1, got {args.worlds}")
        params = campaign_params(args)
        for combo in parse_params(params):
            probe = random_world(args.seed, 0)
            for name, value in combo.items():
                set_param(probe, name, value)
            validate_scenario(probe)
    except ScenarioError as e:
        print(f"tcbf-drake campaign: error: {e}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        csv_path = run_campaign(
            args.worlds,
            args.seed,
            Path(args.out),
            args.workers,
            args.scheduler,
            params,
            args.duration,
        )
    except KeyboardInterrupt:
        print(
            f"\n[tcbf-drake] campaign interrupted; the finished flights are in "
            f"{Path(args.out) / 'results.csv'}: run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    print(summarize(csv_path))
    print(
        f"[tcbf-drake] campaign finished in {time.monotonic() - t0:.0f} s; wrote {csv_path} "
        f"and {Path(args.out) / 'report.md'}"
    )
    return 0
