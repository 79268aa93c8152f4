"""The filtered flights of two checkouts side by side: do they fly the same?

Flies every scenario of a list (default: the 18 shipped at commit 5f88513, the ones
``git ls-tree --name-only 5f88513 models/scenarios/`` lists) with the tCBF filter in the
``paper`` and the ``acceleration`` formulation and the default SE(3) nominal controller
(``simulate(MakeNavigationDiagram(scenario), default_duration(...))``: a diagram built anew for
each flight, no reuse), and writes each flight's :class:`~tcbf_drake.metrics.FlightMetrics` to
a JSON file; then compares two such files field by field.

One side, with whichever ``tcbf_drake`` is importable (the current checkout)::

    python -m benchmarks.behaviour_check --side current --out /tmp/new.json

The other side, an old checkout installed in its own environment: run this same file by its
path (it imports only the standard library, numpy and ``tcbf_drake``, and adapts to the older
API), from a folder where the old package is the one imported::

    git clone -q . /tmp/old5f && git -C /tmp/old5f checkout -q 5f88513
    python3.11 -m venv /tmp/venv_old
    (cd /tmp/old5f && /tmp/venv_old/bin/pip install -c constraints.txt .)
    (cd /tmp && /tmp/venv_old/bin/python /path/to/benchmarks/behaviour_check.py \\
        --side old --out /tmp/old.json)

Then::

    python -m benchmarks.behaviour_check --compare /tmp/old.json /tmp/new.json

The old side flown once is kept in ``benchmarks/results/behaviour_check_5f88513.json`` (so the
comparison needs no old environment: ``--compare benchmarks/results/behaviour_check_5f88513.json
/tmp/new.json``); the tables of the last run are in ``benchmarks/results/behaviour_check.md``.

prints a markdown table, one row per (scenario, formulation): the largest absolute difference
over the numeric metrics both files have (booleans as 0 / 1; the same non-finite value on both
sides is equal), the field where it is, its two values, and whether the flights are equal to
``--tol`` (1e-6). Timings (``wall_time``, ``real_time_factor``) are not compared. Exit status 1
if any flight differs or is missing from one file. ``--details`` lists every differing field of
each differing flight; ``--scenarios A,B`` and ``--formulations`` choose other flights;
``--commit`` records the commit flown when the package is not a git checkout.

``--without floor,rotor-clip`` flies the current side with the two deliberate behaviour
changes since 5f88513 switched off in memory (nothing is written): ``floor``, the ground as an
obstacle of the ``paper`` and ``acceleration`` formulations (b0390c8: ``make_transfer(...,
floor=False)``), and ``rotor-clip``, every filter output clipped into the rotor box (176281c:
``builder.rotor_box`` returns ``None``). What then differs is what the layout changed.
Measured (Drake 1.51.1, the 18 scenarios, both formulations): with both switched off the 36
flights equal 5f88513's exactly; with them on, 16 differ (the paper formulation's slack ticks
where the floor row and the spheres' rows cannot hold together; the acceleration
formulation's intervention and saturation bookkeeping of the clip, the trajectories equal to
1e-6).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: ``git ls-tree --name-only 5f88513 models/scenarios/``: the scenarios shipped at 5f88513.
SCENARIOS_5F88513 = (
    "climb_over",
    "forest_b",
    "forest_c",
    "forest_d",
    "forest_demo",
    "forest_e",
    "head_on",
    "narrow_passage",
    "overhang",
    "straight_forest_10",
    "straight_forest_20",
    "straight_forest_30",
    "straight_forest_40",
    "straight_forest_tight",
    "straight_offset_head_on",
    "straight_passage",
    "straight_sphere_below",
    "straight_wall",
)
FORMULATIONS = ("paper", "acceleration")
#: Wall-clock measurements: they differ between any two runs, so never compared.
TIMING_FIELDS = frozenset({"wall_time", "real_time_factor"})
TOLERANCE = 1e-6


# ---- flying (both APIs) ------------------------------------------------------------------------


def _metrics_dict(metrics) -> dict:
    """``{name: value}`` of a FlightMetrics (``as_dict`` where it exists, else its fields)."""
    try:
        return dict(metrics.as_dict())
    except AttributeError:
        from dataclasses import fields

        return {f.name: getattr(metrics, f.name) for f in fields(metrics)}


def _result_of(flown):
    """The FlightResult of what ``simulate``/``fly`` returned: a result, a ``(result, nav)``
    tuple (older ``fly``) or a ``Flight`` (reads as its result)."""
    if hasattr(flown, "metrics"):
        return flown
    return flown[0]


def fly_one(name: str, formulation: str) -> dict:
    """One filtered flight of the shipped scenario ``name`` in ``formulation``: its metrics."""
    from tcbf_drake.scenario import load_scenario

    scenario = load_scenario(name)
    scenario.filter.formulation = formulation  # the field's name at 5f88513 and now
    try:
        from tcbf_drake.builder import MakeNavigationDiagram
        from tcbf_drake.simulate import default_duration, simulate
    except ImportError:  # a checkout without them: its one-flight call
        from tcbf_drake.simulate import fly

        return _metrics_dict(_result_of(fly(scenario, controller="se3")).metrics)
    nav = MakeNavigationDiagram(scenario, controller="se3", use_filter=True)
    result = _result_of(simulate(nav, default_duration(scenario, nav.plan)))
    if not getattr(result, "complete", True):
        raise RuntimeError(f"{name} / {formulation}: the simulation did not complete")
    return _metrics_dict(result.metrics)


def _encode(value):
    """A JSON-safe value: numpy scalars as Python ones, non-finite floats as strings."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # "inf", "-inf", "nan"
    return value


def _git_commit(folder: Path) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(folder), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


#: ``--without`` names: the deliberate behaviour changes since 5f88513 (module docstring).
CHANGES = ("floor", "rotor-clip")


def switch_off(changes) -> None:
    """Switch the named deliberate changes off in this process (``--without``)."""
    import tcbf_drake.builder as builder

    unknown = sorted(set(changes) - set(CHANGES))
    if unknown:
        raise ValueError(f"--without: unknown changes {unknown}; expected some of {CHANGES}")
    if "floor" in changes:
        make_transfer = builder.make_transfer

        def without_floor(scenario, params, *args, **kwargs):
            kwargs["floor"] = False
            return make_transfer(scenario, params, *args, **kwargs)

        builder.make_transfer = without_floor
        try:  # the formulations' factories have their own module since the layout split
            import tcbf_drake.factories as factories
        except ImportError:  # an older checkout: the builder holds them
            factories = None
        if factories is not None:
            factories.make_transfer = without_floor
    if "rotor-clip" in changes:
        builder.rotor_box = lambda params: None


def run_side(side: str, names, formulations, out: Path, commit: str | None = None) -> dict:
    import tcbf_drake

    package = Path(tcbf_drake.__file__).resolve().parent
    record = {
        "side": side,
        "tcbf_drake": str(package),
        "git_commit": commit or _git_commit(package.parent),  # None: not a checkout, not given
        "versions": {d: _version(d) for d in ("tcbf_drake", "drake", "numpy")},
        "python": platform.python_version(),
        "flights": [],
    }
    t_all = time.perf_counter()
    for name in names:
        for form in formulations:
            t0 = time.perf_counter()
            metrics = fly_one(name, form)
            seconds = time.perf_counter() - t0
            record["flights"].append(
                {
                    "scenario": name,
                    "formulation": form,
                    "seconds": seconds,
                    "metrics": {k: _encode(v) for k, v in metrics.items()},
                }
            )
            print(f"{side}: {name} / {form}: {seconds:.1f} s", file=sys.stderr, flush=True)
    record["total_seconds"] = time.perf_counter() - t_all
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"{side}: {len(record['flights'])} flights in {record['total_seconds']:.0f} s → {out}")
    return record


# ---- comparing ---------------------------------------------------------------------------------


def _number(value):
    """The value as a float (booleans as 0 / 1, the strings of non-finite floats decoded), or
    ``None`` for a non-numeric value."""
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str) and value in ("inf", "-inf", "nan"):
        return float(value)
    return None


def _difference(a: float, b: float) -> float:
    if math.isnan(a) and math.isnan(b):
        return 0.0
    if a == b:  # (the same infinity too)
        return 0.0
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    return abs(a - b)


def compare_flight(old: dict, new: dict, tol: float = TOLERANCE) -> dict:
    """The largest absolute difference over the numeric metrics both flights have."""
    worst, field, pair = 0.0, "", ("", "")
    common = [k for k in old if k in new and k not in TIMING_FIELDS]
    for k in common:
        a, b = _number(old[k]), _number(new[k])
        if a is None or b is None:
            continue
        d = _difference(a, b)
        if d > worst or not field:
            worst, field, pair = d, k, (old[k], new[k])
    return {"max_abs_diff": worst, "field": field, "values": pair, "equal": worst <= tol}


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def differing_fields(old: dict, new: dict, tol: float = TOLERANCE) -> list[tuple]:
    """``(field, old value, new value, |difference|)`` of every common numeric metric that
    differs by more than ``tol``, largest first."""
    rows = []
    for k in old:
        if k not in new or k in TIMING_FIELDS:
            continue
        a, b = _number(old[k]), _number(new[k])
        if a is not None and b is not None and _difference(a, b) > tol:
            rows.append((k, old[k], new[k], _difference(a, b)))
    return sorted(rows, key=lambda r: -r[3])


def compare(
    old_path: Path, new_path: Path, tol: float = TOLERANCE, details: bool = False
) -> tuple[str, bool]:
    """The markdown table of the two files' flights, and whether all are equal to ``tol``;
    with ``details``, a list of every differing field of each differing flight after it."""
    old, new = (json.loads(Path(p).read_text()) for p in (old_path, new_path))
    index = {(f["scenario"], f["formulation"]): f for f in new["flights"]}
    seen = set()
    lines = [
        f"old: {old.get('side')} ({old.get('git_commit') or old.get('tcbf_drake')}); "
        f"new: {new.get('side')} ({new.get('git_commit') or new.get('tcbf_drake')}); "
        f"tolerance {tol:g} absolute; timings not compared",
        "",
        "| scenario | formulation | max abs diff | field | old → new | equal (1e-6) |",
        "|---|---|---|---|---|---|",
    ]
    all_equal = True
    only_old, only_new = set(), set()
    detail_lines = []
    for f in old["flights"]:
        key = (f["scenario"], f["formulation"])
        seen.add(key)
        other = index.get(key)
        if other is None:
            lines.append(f"| {key[0]} | {key[1]} | – | – | missing from new | no |")
            all_equal = False
            continue
        only_old |= set(f["metrics"]) - set(other["metrics"])
        only_new |= set(other["metrics"]) - set(f["metrics"])
        c = compare_flight(f["metrics"], other["metrics"], tol)
        all_equal &= c["equal"]
        a, b = c["values"]
        lines.append(
            f"| {key[0]} | {key[1]} | {c['max_abs_diff']:.3g} | {c['field']} | "
            f"{_cell(a)} → {_cell(b)} | {'yes' if c['equal'] else 'no'} |"
        )
        if details and not c["equal"]:
            fields = differing_fields(f["metrics"], other["metrics"], tol)
            detail_lines.append(
                f"- {key[0]} / {key[1]}: "
                + "; ".join(f"{k} {_cell(x)} → {_cell(y)}" for k, x, y, _ in fields)
            )
    for key in index:
        if key not in seen:
            lines.append(f"| {key[0]} | {key[1]} | – | – | missing from old | no |")
            all_equal = False
    if detail_lines:
        lines += ["", "Differing fields (largest difference first):", "", *detail_lines]
    lines.append("")
    lines.append(f"fields only in old: {', '.join(sorted(only_old)) or 'none'}")
    lines.append(f"fields only in new: {', '.join(sorted(only_new)) or 'none'}")
    for label, rec in (("old", old), ("new", new)):
        if "total_seconds" in rec:
            n = len(rec["flights"])
            lines.append(f"{label}: {n} flights in {rec['total_seconds']:.0f} s")
    return "\n".join(lines) + "\n", all_equal


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--side", help="a label for this run (e.g. old, current); flies and writes")
    p.add_argument("--out", type=Path, help="the JSON file the flights are written to")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("OLD", "NEW"))
    p.add_argument("--scenarios", default=None, help="comma-separated (default: 5f88513's)")
    p.add_argument("--formulations", default=",".join(FORMULATIONS), help="comma-separated")
    p.add_argument("--tol", type=float, default=TOLERANCE, help="absolute (default 1e-6)")
    p.add_argument("--commit", help="the commit flown, recorded (default: git of the package)")
    p.add_argument("--details", action="store_true", help="with --compare: every differing field")
    p.add_argument("--without", default="", help=f"comma-separated, some of {','.join(CHANGES)}")
    args = p.parse_args(argv)
    if args.compare:
        table, equal = compare(*args.compare, tol=args.tol, details=args.details)
        print(table, end="")
        return 0 if equal else 1
    if not args.side or not args.out:
        p.error("give --side and --out to fly, or --compare OLD NEW")
    names = args.scenarios.split(",") if args.scenarios else list(SCENARIOS_5F88513)
    forms = [f for f in args.formulations.split(",") if f]
    if args.without:
        switch_off([c for c in args.without.split(",") if c])
    run_side(args.side, names, forms, args.out, args.commit)
    return 0


if __name__ == "__main__":
    sys.exit(main())
