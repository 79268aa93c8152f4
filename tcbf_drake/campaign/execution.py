"""Campaign execution: the flights on Dask, one fsynced CSV row per flight as it finishes
(resumable: a rerun skips finished flights, re-flies a torn last row)."""

from __future__ import annotations

import atexit
import csv
import hashlib
import itertools
import json
import math
import os
import re
import sys
import time
from pathlib import Path

from tcbf_drake.campaign.worlds import random_world
from tcbf_drake.metrics import FlightMetrics
from tcbf_drake.outputs import write_atomic
from tcbf_drake.scenario import ScenarioError, load_scenario, set_param

RUN_KEYS = FlightMetrics.names()


class CampaignError(RuntimeError):
    """A campaign that cannot run as asked (the CLI: one line, exit code 2)."""


#: The version of :func:`~tcbf_drake.campaign.worlds.random_world`'s distribution, written in
#: every world file: a world file from another version or seed is never reused silently.
GENERATOR_VERSION = 1
_WORLD_HEADER = re.compile(
    r"# tcbf-drake campaign world: seed (\d+), index (\d+), generator (\d+), "
    r"sha256 ([0-9a-f]{64})\n"
)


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
#: The pseudo-parameter of ``--controller``: a registered controller name
#: (:data:`tcbf_drake.builder.CONTROLLERS`), recorded in the ``params`` column like a sweep.
CONTROLLER_PARAM = "controller"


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


#: Flights per flying process. pydrake never frees a Python LeafSystem, so every flight leaves
#: its diagram behind (≈ 3.3 MB; README, "Memory"): a campaign worker therefore flies in a child
#: process (one per worker, spawned when needed and kept warm) that is retired after this many
#: flights and replaced by a fresh one at the next flight, so a worker's memory stays flat
#: however long the campaign. 0: fly in the worker itself (no recycling).
RECYCLE_AFTER = 200
#: This process's flying child: ``[executor, flights flown by it]`` (empty: none yet).
_CHILD: list = []


def _watch_parent(parent: int) -> None:
    """In the flying child: exit as soon as the parent ``parent`` is gone (a Dask worker may be
    terminated without running its exit handlers; an orphan would live on and hold the
    terminal's pipes open)."""
    import threading

    def watch():
        while os.getppid() == parent:
            time.sleep(0.25)
        os._exit(0)

    threading.Thread(target=watch, name="tcbf-watch-parent", daemon=True).start()


def _close_child() -> None:
    """Retire the flying child (it exits; its memory goes with it)."""
    if _CHILD:
        pool, _ = _CHILD
        _CHILD.clear()
        pool.shutdown(wait=True, cancel_futures=True)


atexit.register(_close_child)  # once per process: a child still running exits with it


def _flying_child():
    """This process's flying child (started if there is none), or ``None`` where a child
    cannot be started (a daemonic process, e.g. a Dask worker started with
    ``distributed.worker.daemon: true``): then flights run here."""
    import multiprocessing as mp

    if mp.current_process().daemon:
        return None
    if not _CHILD:
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: a Dask worker has threads; a fresh interpreter inherits no lock
        pool = ProcessPoolExecutor(
            max_workers=1,
            mp_context=mp.get_context("spawn"),
            initializer=_watch_parent,
            initargs=(os.getpid(),),
        )
        _CHILD[:] = [pool, 0]
    return _CHILD[0]


def run_flight(
    world_yaml: str,
    world: str,
    mode: str,
    params: dict,
    duration: float | None = None,
    recycle_after: int = RECYCLE_AFTER,
) -> dict:
    """Fly one world in one mode (runs on a worker). Returns the metrics and the pid of the
    process that flew it.

    ``world_yaml`` is the scenario *text*, so workers need no shared file system. The flight
    runs in this process's flying child, retired after ``recycle_after`` flights
    (:data:`RECYCLE_AFTER`; 0, or a daemonic worker: in this process). A child that dies is
    reported as this flight's error (Dask retries it once) and a fresh child flies the next.
    """
    hook = os.environ.get("TCBF_CAMPAIGN_TEST_KILL")  # test hook: die once on this flight
    if hook:
        marker, target = hook.split("::", 1)
        if target == f"{world}/{mode}" and not Path(marker).exists():
            Path(marker).write_text(str(os.getpid()))
            os._exit(1)
    pool = _flying_child() if recycle_after > 0 else None
    if pool is None:
        return fly_world(world_yaml, world, mode, params, duration)
    from concurrent.futures.process import BrokenProcessPool

    try:
        return pool.submit(fly_world, world_yaml, world, mode, params, duration).result()
    except BrokenProcessPool:
        _CHILD.clear()
        raise RuntimeError(f"{world}/{mode}: the flying process died") from None
    finally:
        if _CHILD:
            _CHILD[1] += 1
            if _CHILD[1] >= recycle_after:
                _close_child()


def fly_world(
    world_yaml: str, world: str, mode: str, params: dict, duration: float | None = None
) -> dict:
    """The flight of :func:`run_flight`, in the calling process."""
    import tempfile

    from tcbf_drake.builder import plan_nominal
    from tcbf_drake.simulate import fly

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{world}.yaml"
        path.write_text(world_yaml)
        scenario = load_scenario(path)
    controller = "se3"
    for name, value in params.items():
        if name == CONTROLLER_PARAM:  # not a scenario field: the nominal controller's name
            controller = value
            continue
        set_param(scenario, name, value)
    plan = plan_nominal(scenario)
    result, _ = fly(
        scenario,
        use_filter=(mode == "filtered"),
        plan=plan,
        duration=duration,
        controller=controller,
    )
    return {**result.metrics.as_dict(), "attempt_pid": os.getpid()}


def world_text(seed: int, index: int) -> str:
    """World ``index`` of seed ``seed`` as written to ``OUT/worlds/``: a header line with the
    seed, the index, :data:`GENERATOR_VERSION` and the SHA-256 of the YAML body, then the body."""
    body = random_world(seed, index).to_yaml()
    digest = hashlib.sha256(body.encode()).hexdigest()
    return (
        f"# tcbf-drake campaign world: seed {seed}, index {index}, generator "
        f"{GENERATOR_VERSION}, sha256 {digest}\n{body}"
    )


def ensure_world(path: Path, seed: int, index: int) -> None:
    """Make ``path`` hold :func:`world_text` ``(seed, index)``: reuse it only if it is exactly
    that text; refuse (:class:`CampaignError`) a file that another seed made (its results
    would be merged with this seed's); regenerate, with a warning, a torn, edited or
    older-generator file. Written atomically (temporary name, fsync, rename)."""
    want = world_text(seed, index)
    if path.is_file():
        have = path.read_text(encoding="utf-8", errors="replace")
        if have == want:
            return
        m = _WORLD_HEADER.match(have)
        if m and int(m.group(1)) != seed:
            raise CampaignError(
                f"{path}: this folder holds the worlds of --seed {m.group(1)}, not {seed}; "
                "use another --out (the report would merge both seeds)"
            )
        _warn(f"{path}: not the world seed {seed} generates (torn, edited or older): regenerated")
    write_atomic(path, want)


def _check_results_seed(csv_path: Path, seed: int) -> None:
    if not csv_path.is_file():
        return
    seeds = {r["world_seed"] for r in _valid_rows(csv_path)}
    other = sorted(seeds - {str(seed)})
    if other:
        raise CampaignError(
            f"{csv_path}: holds flights of --seed {', '.join(other[:3])}, not {seed}; use "
            "another --out (the report would merge both seeds)"
        )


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


def require_dask() -> None:
    """Raise :class:`CampaignError` (one line, with :func:`install_hint`) when Dask is missing:
    checked before a campaign writes or prints anything."""
    try:
        import dask  # noqa: F401
        import distributed  # noqa: F401
    except ImportError:
        hint = install_hint()
        raise CampaignError(f"campaigns need Dask, which is not installed: {hint}") from None


def make_cluster_client(workers: int | None, scheduler: str | None, out: Path | None = None):
    """A Dask client: connect to ``scheduler`` or start a local cluster of ``workers``, whose
    scratch space (its workers' ``local_directory``) is ``out/.dask`` when ``out`` is given,
    so that a campaign writes nothing outside its folder."""
    require_dask()
    import dask
    from distributed import Client, LocalCluster

    dask.config.set({"distributed.scheduler.allowed-failures": 1})  # a dead worker: 1 retry
    dask.config.set({"distributed.worker.daemon": False})  # a worker may start its flying child
    if scheduler:
        try:
            return Client(scheduler, timeout=5), None
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            raise CampaignError(
                f"--scheduler {scheduler}: cannot connect ({type(e).__name__}: "
                f"{' '.join(str(e).split())[:120]})"
            ) from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address="127.0.0.1:0",  # localhost only
        silence_logs=40,
        local_directory=None if out is None else str(Path(out) / ".dask"),
    )
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def install_hint(root: Path | None = None) -> str:
    """The command that installs the ``campaign`` extra. In a source checkout (``root``, default
    the folder above the package, holds ``pyproject.toml``), README's form with the pinned
    versions: ``pip install -c '<root>/constraints.txt' -e '<root>[campaign]'``; for an
    installed package: ``pip install 'tcbf-drake[campaign]'``."""
    root = Path(__file__).resolve().parents[2] if root is None else Path(root)
    if (root / "pyproject.toml").is_file() and (root / "tcbf_drake").is_dir():
        pins = root / "constraints.txt"
        c = f"-c '{pins}' " if pins.is_file() else ""
        return f"pip install {c}-e '{root}[campaign]'"
    return "pip install 'tcbf-drake[campaign]'"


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
    recycle_after: int = RECYCLE_AFTER,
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
        recycle_after: flights per worker process before it is replaced by a fresh one
            (:data:`RECYCLE_AFTER`; 0: never).
    """

    if client is None:
        require_dask()  # before a world file is written or the progress line is started
    progress = progress or _progress_printer()
    out = Path(out)
    own_client, cluster = client is None, None
    if own_client and scheduler:  # a lost scheduler is one line before any world is written
        client, cluster = make_cluster_client(workers, scheduler, out)
    try:
        return _run_jobs(worlds, seed, out, workers, params, duration, progress, client,
                         recycle_after)  # fmt: skip
    finally:
        if own_client and client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _run_jobs(worlds, seed, out, workers, params, duration, progress, client,
              recycle_after):  # fmt: skip
    """:func:`run_campaign` after its checks: the worlds, the flights still to fly, the rows.
    Starts a local cluster (into ``client``) only when flights are left and none is given;
    the caller closes the client it made."""
    (out / "worlds").mkdir(parents=True, exist_ok=True)
    combos = parse_params(params)
    jobs = []
    csv_path = out / "results.csv"
    _repair_torn_tail(csv_path)
    _check_results_seed(csv_path, seed)
    for i in range(worlds):
        path = out / "worlds" / f"world_{i:04d}.yaml"
        ensure_world(path, seed, i)
        for combo in combos:
            for mode in MODES:
                key = f"{seed}/{i}/{json.dumps(combo, sort_keys=True)}/{mode}"
                jobs.append((key, i, combo, mode, str(path)))
    done = _read_done(csv_path)
    todo = [j for j in jobs if j[0] not in done]
    progress(0, len(todo), len(jobs) - len(todo))
    if not todo:
        return csv_path
    from distributed import as_completed

    new = not csv_path.is_file() or csv_path.stat().st_size == 0
    cluster = None
    if client is None:
        client, cluster = make_cluster_client(workers, None, out)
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
                    recycle_after,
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
        if cluster is not None:  # the local cluster started here
            client.close()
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
