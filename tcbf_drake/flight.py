"""The ``tcbf-drake fly`` command: the nominal-only flight and the filtered flight on the same
nominal trajectory; metrics.json, signals.npz, the meshcat replay and the figures.

Conventions: results (the summary table, the folder written) go to stdout, progress to
stderr (a bar on a terminal, a line per quarter of each flight otherwise); Drake's meshcat URL
is printed only with ``--serve``; bad input exits 2 before anything is flown, an existing
non-empty ``--out`` included (unless ``--overwrite``, which clears it first); Ctrl-C ends the
flight where it is, writes what was flown with ``"complete": false`` in metrics.json and exits
130.

The flights themselves are :func:`tcbf_drake.simulate.fly` and
:func:`~tcbf_drake.simulate.fly_both` (re-exported here); the metrics are
:class:`tcbf_drake.metrics.FlightMetrics`.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from tcbf_drake.builder import CONTROLLERS, plan_nominal
from tcbf_drake.messages import MESSAGE_LIMIT, cut
from tcbf_drake.metrics import (
    GOAL_TOLERANCE,
    INTERVENTION_EPS,
    SIGNALS,
    SUMMARY_FIELDS,
    FlightMetrics,
    flight_notes,
    summary_table,
)
from tcbf_drake.nominal.planner import PlanningError
from tcbf_drake.outputs import FolderLock, OutputError, contents, write_atomic
from tcbf_drake.safety.formulations import DEFAULT_FORMULATION
from tcbf_drake.safety.registry import formulation_names
from tcbf_drake.scenario import (
    MAX_DURATION_S,
    ScenarioError,
    default_scenario_path,
    load_scenario,
    set_param,
    validate_scenario,
)
from tcbf_drake.simulate import Flight, FlightResult, fly, fly_both

__all__ = [
    "GOAL_TOLERANCE",
    "INTERVENTION_EPS",
    "RUN_KEYS",
    "SUMMARY_FIELDS",
    "Flight",
    "FlightResult",
    "add_fly_arguments",
    "fly",
    "fly_both",
    "provenance",
    "run_fly_command",
    "summary_table",
]

#: Keys of a RUN record of metrics.json, in order (:class:`FlightMetrics`' fields).
RUN_KEYS = FlightMetrics.names()
EXIT_INTERRUPTED = 130  # 128 + SIGINT, the shell's convention
EXIT_WRITE_FAILED = 1  # the flights ran, the outputs could not all be written (e.g. disk full)
#: The filter fell back on more than :data:`FALLBACK_SHARE_MAX` of the filtered flight's ticks:
#: the outputs are written, and the exit code says that the flight was not filtered there.
EXIT_FILTER_FELL_BACK = 3
FALLBACK_SHARE_MAX = 0.01


def add_fly_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``tcbf-drake fly`` options to the argparse parser ``p``."""
    from tcbf_drake.resources import fleets_dir, scenarios_dir

    shipped = ", ".join(sorted(q.stem for q in scenarios_dir().glob("*.yaml")))
    fleets = ", ".join(sorted(q.stem for q in fleets_dir().glob("*.yaml")))
    p.add_argument(
        "--scenario",
        default=None,
        help=f"scenario YAML: a path or a shipped name ({shipped}; fleets: {fleets}); "
        "default: forest_demo",
    )
    p.add_argument("--out", default=None, help="output folder (default ./tcbf_out/<scenario>/)")
    p.add_argument(
        "--controller",
        default="se3",
        choices=sorted(CONTROLLERS),
        help="nominal controller (default se3)",
    )
    p.add_argument("--no-filter", action="store_true", help="fly only the nominal flight")
    p.add_argument(
        "--formulation",
        default=None,
        choices=formulation_names(),
        help="tCBF-QP formulation (default: the scenario's filter.formulation, "
        f"else {DEFAULT_FORMULATION})",
    )
    p.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    p.add_argument("--seed", type=int, default=None, help="planner seed (overrides scenario)")
    p.add_argument(
        "--serve",
        action="store_true",
        help="keep a live meshcat (localhost) open after the flight, with sliders that "
        "re-fly, until Ctrl-C",
    )
    p.add_argument(
        "--disturbance",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set a field of the scenario's disturbances section, e.g. wind.gust_sigma=4, "
        "rotor_efficiency.factor=0.8, external_force=0,1,0, bound=2 (repeatable)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="clear an existing non-empty --out folder first (otherwise it is refused)",
    )


def _prepare_out(out: Path, overwrite: bool) -> FolderLock:
    """Create ``out``, lock it (:class:`~tcbf_drake.outputs.FolderLock`: no second command
    writes there meanwhile) and check that it can be written; return the held lock. Raise
    :class:`ScenarioError` if ``out`` is not a folder, is locked, cannot be written, or holds
    files and ``overwrite`` is false (with ``overwrite`` they are removed; a symlinked ``out``
    is then refused, so nothing is cleared through a link)."""
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out: {cut(str(out))} exists and is not a folder")
    occupied = out.is_dir() and bool(contents(out))
    if occupied:
        if not overwrite:
            raise ScenarioError(
                f"--out: {cut(str(out))} exists and is not empty; choose another folder or "
                "pass --overwrite to clear it first"
            )
        if out.is_symlink():
            raise ScenarioError(
                f"--out: {cut(str(out))} is a symlink; --overwrite does not clear a folder "
                "through a link (pass the folder itself)"
            )
        resolved = out.resolve()
        protected = {Path("/").resolve(), Path.home().resolve(), Path.cwd().resolve()}
        if resolved in protected or any(resolved in p.parents for p in protected):
            raise ScenarioError(
                f"--out: refusing to clear {cut(str(resolved))} (the root, home or working "
                "folder, or a parent of one)"
            )
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = FolderLock(out).acquire()
    except OutputError as e:
        raise ScenarioError(cut(str(e))) from None
    except OSError as e:
        raise ScenarioError(f"--out: cannot write to {cut(str(out))}: {e.strerror or e}") from None
    try:
        if contents(out) and not overwrite:  # filled since the check above
            raise ScenarioError(f"--out: {cut(str(out))} is not empty")
        for child in contents(out):
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        probe = out / ".tcbf_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        lock.release()
        raise ScenarioError(f"--out: cannot write to {cut(str(out))}: {e.strerror or e}") from None
    except BaseException:
        lock.release()
        raise
    return lock


def provenance(scenario, seed: int | None = None) -> dict:
    """What produced a result: package, Drake, OMPL, numpy and Python versions, the planner
    seed, the formulation and the scenario's YAML text."""
    import platform

    from tcbf_drake import __version__
    from tcbf_drake.resources import installed_version

    return {
        "tcbf_drake": __version__,
        "drake": installed_version("drake"),
        "ompl": installed_version("ompl"),
        "numpy": np.__version__,
        "python": platform.python_version(),
        "seed": int(scenario.seed if seed is None else seed),
        "formulation": scenario.filter.formulation,
        "scenario_yaml": scenario.to_yaml(),
    }


def metrics_document(scenario, controller: str, runs: dict, complete: bool) -> dict:
    """The content of metrics.json: identity, provenance, one RUN record per flight (strict
    JSON: a non-finite value is ``null``, listed in ``notes``) and ``complete``."""
    doc = {
        "scenario": scenario.name,
        "controller": controller,
        "formulation": scenario.filter.formulation,
        "complete": bool(complete),
        "provenance": provenance(scenario),
    }
    notes = []
    for label, result in runs.items():
        record, run_notes = result.metrics.to_json()
        record["complete"] = bool(result.complete)
        doc[label] = record
        notes += [f"{label}.{n}" for n in run_notes]
    doc["notes"] = notes
    return doc


def write_signals(path: Path, runs: dict) -> None:
    """signals.npz: ``label/name`` and ``label/name_t`` arrays per logged signal, and
    ``signals.json``, a JSON text of ``{name: [unit, description]}``."""
    arrays = {}
    for label, result in runs.items():
        arrays.update(result.logs.npz_items(label))
    names = sorted({n for r in runs.values() for n in r.logs.signals})
    table = {n: list(SIGNALS.get(n, ("?", ""))) for n in names}
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays, **{"signals.json": np.array(json.dumps(table))})
    write_atomic(path, buf.getvalue())


def write_outputs(out: Path, scenario, controller: str, runs: dict, nav, meshcat, flown: bool):
    """Write the folder ``out`` of ``tcbf-drake fly``, every file atomically: metrics.json
    first with ``"complete": false`` and ``outputs_missing`` (every file still to come), then
    signals.npz, replay.html and the figures, then metrics.json again, ``complete`` true only
    if the flights were ``flown`` to the end; returns the names written, in order. An error or
    an interrupt on the way propagates and leaves the first metrics.json in place: the folder
    says it is incomplete and what is missing."""
    from tcbf_drake import viz
    from tcbf_drake.figures import figure_files, save_figures

    missing = ["signals.npz"]
    if nav.visualizer is not None:
        missing.append("replay.html")
    missing += figure_files(scenario)

    def metrics(done: bool) -> str:
        doc = metrics_document(scenario, controller, runs, done and flown)
        doc["outputs_missing"] = [] if done else list(missing)
        return json.dumps(doc, indent=2, allow_nan=False)

    written = ["metrics.json"]
    write_atomic(out / "metrics.json", metrics(False))
    write_signals(out / "signals.npz", runs)
    missing.remove("signals.npz")
    written.append("signals.npz")
    if nav.visualizer is not None:
        title = f"tcbf-drake: {scenario.name} ({scenario.filter.formulation} formulation)"
        write_atomic(out / "replay.html", viz.publish_replay(meshcat, scenario, nav, runs, title))
        missing.remove("replay.html")
        written.append("replay.html")
    for path in save_figures(out, scenario, nav, runs):
        missing.remove(path.name)
        written.append(path.name)
    write_atomic(out / "metrics.json", metrics(True))
    return written


class Progress:
    """Progress on stderr: stage lines, and the simulated time of each flight — a bar that
    redraws on a terminal, a line per quarter of the flight otherwise."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._quarter = -1

    def __call__(self, message: str) -> None:
        self._quarter = -1
        print(f"[tcbf-drake] {message}", file=self.stream, flush=True)

    def flight(self, t: float, duration: float) -> None:
        frac = min(max(t / duration, 0.0), 1.0) if duration > 0 else 1.0
        if self.tty:
            bar = "#" * int(30 * frac)
            end = "\n" if frac >= 1.0 else ""
            print(
                f"\r[tcbf-drake]   [{bar:<30s}] {t:6.2f} / {duration:.2f} s simulated",
                end=end,
                file=self.stream,
                flush=True,
            )
        elif int(4 * frac) > self._quarter:
            self._quarter = int(4 * frac)
            print(
                f"[tcbf-drake]   {t:.2f} / {duration:.2f} s simulated",
                file=self.stream,
                flush=True,
            )


def _quiet_meshcat(serve: bool):
    """A localhost Meshcat; Drake's "listening at" line is shown only with ``--serve``."""
    from tcbf_drake import viz

    logger = logging.getLogger("drake")
    level = logger.level
    if not serve:
        logger.setLevel(logging.WARNING)
    try:
        return viz.start_meshcat()
    finally:
        logger.setLevel(level)


def _fly_fleet_and_write(args, scenario, out: Path, progress: Progress):
    """A fleet scenario (:mod:`tcbf_drake.fleet`): the nominal and the filtered fleet flight
    (or the nominal one with ``--no-filter``), metrics.json (the fleet's metrics and one record
    per vehicle), replay.html (every vehicle), and the fleet's summary table. Exit code as
    :func:`_fly_and_write`."""
    from tcbf_drake.fleet import (
        MakeFleetDiagram,
        fleet_document,
        fleet_replay,
        fleet_summary,
        simulate_fleet,
    )
    from tcbf_drake.simulate import default_duration

    runs, fd = {}, None
    try:
        labels = ("nominal",) if args.no_filter else ("nominal", "filtered")
        for label in labels:
            progress(f"building the fleet ({scenario.fleet_size} vehicles, {label})")
            fd = MakeFleetDiagram(
                scenario, controller=args.controller, use_filter=label == "filtered"
            )
            duration = args.duration or max(
                default_duration(nav.scenario, nav.plan) for nav in fd.vehicles
            )
            progress(f"flying the fleet, {label}")
            runs[label] = simulate_fleet(fd, duration)
            if not runs[label].complete:
                break
    except (PlanningError, ValueError) as e:  # ValueError: a vehicle's unknown controller
        print(f"tcbf-drake fly: error: {cut(str(e), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2, None
    except KeyboardInterrupt:
        print("\n[tcbf-drake] interrupted before anything was flown", file=sys.stderr)
        return EXIT_INTERRUPTED, None
    complete = all(r.complete for r in runs.values()) and len(runs) == len(labels)
    progress("writing outputs" if complete else "interrupted: writing what was flown")
    try:
        doc = fleet_document(scenario, args.controller, runs)
        doc["complete"] = complete
        write_atomic(out / "metrics.json", json.dumps(doc, indent=2, allow_nan=False))
        meshcat = _quiet_meshcat(False)
        title = f"tcbf-drake: fleet {scenario.name} ({scenario.fleet_size} vehicles)"
        write_atomic(out / "replay.html", fleet_replay(meshcat, scenario, fd, runs, title))
    except OSError as e:
        print(
            f"tcbf-drake fly: error: could not write the outputs to {cut(str(out))}: "
            f"{cut(e.strerror or str(e))}",
            file=sys.stderr,
        )
        return EXIT_WRITE_FAILED, None
    print(f"scenario {scenario.name}, fleet of {scenario.fleet_size}, formulation "
          f"{scenario.filter.formulation}")  # fmt: skip
    print(fleet_summary(runs))
    filtered = runs.get("filtered")
    if filtered is not None:
        m = filtered.metrics
        if not m.safe:
            print(
                f"note: the filtered fleet was NOT safe: {m.unsafe} unsafe vehicle(s), "
                f"{m.vehicle_collisions} pair(s) in contact"
            )
        if m.goals_reached < m.vehicles:
            print(f"note: {m.vehicles - m.goals_reached} vehicle(s) stopped short of the goal")
    print(f"wrote {out}/ (metrics.json, replay.html)" + ("" if complete else ", INCOMPLETE"))
    return (0 if complete else EXIT_INTERRUPTED), None


def _fly_and_write(args, scenario, out: Path, progress: Progress):
    """Fly, write ``out`` and print the summary: ``(exit code, (meshcat, runs, nav) or
    None)``; the caller holds ``out``'s lock."""
    if scenario.is_fleet:
        return _fly_fleet_and_write(args, scenario, out, progress)
    try:
        meshcat = _quiet_meshcat(args.serve)
        if args.no_filter:
            progress("planning (RRT* + minimum snap)")
            plan = plan_nominal(scenario)
            progress("flying nominal (no filter)")
            nominal, nav = fly(
                scenario,
                use_filter=False,
                controller=args.controller,
                plan=plan,
                duration=args.duration,
                meshcat=meshcat,
                record=True,
                progress=progress.flight,
            )
            runs = {"nominal": nominal}
        else:
            nominal, filtered, nav = fly_both(
                scenario,
                args.controller,
                args.duration,
                meshcat,
                progress,
                flight_progress=progress.flight,
            )
            runs = {"nominal": nominal}
            if filtered is not None:
                runs["filtered"] = filtered
    except PlanningError as e:
        print(f"tcbf-drake fly: error: {cut(str(e), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2, None
    except KeyboardInterrupt:  # during planning or before a flight had two samples
        print("\n[tcbf-drake] interrupted before anything was flown", file=sys.stderr)
        return EXIT_INTERRUPTED, None
    complete = all(r.complete for r in runs.values()) and (args.no_filter or "filtered" in runs)
    progress("writing outputs" if complete else "interrupted: writing what was flown")
    try:
        written = write_outputs(out, scenario, args.controller, runs, nav, meshcat, complete)
    except KeyboardInterrupt:
        print(
            f"\n[tcbf-drake] interrupted while writing the outputs: {out} is incomplete "
            '(metrics.json, if written, says "complete": false and lists what is missing)',
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED, None
    except OSError as e:
        print(
            f"tcbf-drake fly: error: could not write the outputs to {cut(str(out))}: "
            f"{cut(e.strerror or str(e))}; the folder is incomplete (metrics.json, if written, "
            'says "complete": false)',
            file=sys.stderr,
        )
        return EXIT_WRITE_FAILED, None
    print(f"scenario {scenario.name}, formulation {scenario.filter.formulation}")
    print(summary_table({k: r.metrics for k, r in runs.items()}))
    filtered, fell_back = runs.get("filtered"), ""
    if filtered is not None:  # say it in words: an unsafe filtered flight is never silent
        m = filtered.metrics
        for line in flight_notes(m, scenario.filter.formulation):
            print(line)
        ticks = int(np.asarray(filtered.logs["status"]).shape[-1])
        if m.qp_failures > FALLBACK_SHARE_MAX * max(ticks, 1):
            fell_back = (
                f"tcbf-drake fly: error: the filter fell back on {m.qp_failures} of {ticks} "
                f"ticks ({m.qp_failures / max(ticks, 1):.1%}, more than "
                f"{FALLBACK_SHARE_MAX:.0%}): there it did not filter (no QP solution, or a "
                "nominal input far outside the rotor limits); qp_failures in metrics.json"
            )
    if "replay.html" not in written:  # interrupted before the filtered flight recorded one
        written.append("no replay: the filtered flight was not flown")
    print(
        f"wrote {out}/ ({', '.join(written)})" + ("" if complete else ", INCOMPLETE (interrupted)")
    )
    if not complete:
        return EXIT_INTERRUPTED, None
    if fell_back:
        print(fell_back, file=sys.stderr)
        return EXIT_FILTER_FELL_BACK, None
    return 0, (meshcat, runs, nav)


def run_fly_command(args) -> int:
    """Entry point of ``tcbf-drake fly``: 0 done, 1 the outputs could not all be written (e.g.
    a full disk), 2 bad input (a locked ``--out`` included), 3 the filter fell back on more
    than :data:`FALLBACK_SHARE_MAX` of the ticks (outputs written), 130 interrupted
    (Ctrl-C)."""
    progress = Progress()
    try:
        scenario = load_scenario(
            default_scenario_path() if args.scenario is None else args.scenario
        )
        if args.seed is not None:
            scenario.seed = int(args.seed)
        if args.formulation is not None:
            scenario.filter.formulation = args.formulation
        for spec in getattr(args, "disturbance", []) or []:
            key, sep, value = spec.partition("=")
            if not sep or not key:
                raise ScenarioError(f"--disturbance: expected KEY=VALUE, got {cut(spec)!r}")
            set_param(scenario, f"disturbances.{key}", value, flag="--disturbance")
        if args.formulation is not None or getattr(args, "disturbance", None):
            validate_scenario(scenario)
        if args.duration is not None and not (0 < args.duration <= MAX_DURATION_S):
            raise ScenarioError(
                f"--duration: must be a finite number in (0, {MAX_DURATION_S:g}] seconds, "
                f"got {args.duration}"
            )
        if scenario.is_fleet and args.serve:
            raise ScenarioError("--serve: not available for a fleet scenario (yet)")
        out = Path(args.out) if args.out else Path("tcbf_out") / scenario.name
        lock = _prepare_out(out, getattr(args, "overwrite", False))  # before flying
    except ScenarioError as e:
        print(f"tcbf-drake fly: error: {cut(str(e), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2
    try:
        code, served = _fly_and_write(args, scenario, out, progress)
    finally:
        lock.release()  # the folder is complete (or says it is not); --serve writes nothing
    if served is None:
        return code
    meshcat, runs, nav = served
    if args.serve:
        from tcbf_drake.live import LiveSession

        session = LiveSession(meshcat, scenario, controller=args.controller, duration=args.duration)
        print(
            f"[tcbf-drake] meshcat at {meshcat.web_url()} (localhost): move a slider to re-fly; "
            "Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        if "filtered" in runs:
            session.adopt(nav.plan, runs, nav)
            session.serve()
        else:  # the nominal flight alone: nothing to re-fly, keep the server up
            with contextlib.suppress(KeyboardInterrupt):
                while True:
                    time.sleep(1.0)
        print("[tcbf-drake] meshcat stopped", file=sys.stderr, flush=True)
    return 0
