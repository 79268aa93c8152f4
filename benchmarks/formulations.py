"""Every shipped scenario × formulation: the table of README's "Formulations" section.

``python -m benchmarks.formulations [--out benchmarks/results] [--scenarios A,B,...]`` flies the
nominal and the filtered flight of each shipped scenario in each formulation and writes
``formulations.json`` and ``formulations.md``. The filter tick time is the CPU time
(``time.thread_time``) of ``TcbfFilter.step`` (one tick) per call, median over the flight.
"min b1∘Π" is the paper's ``b2`` along the flight (the same for every formulation); "min filter
barrier" is the minimum of the filter's own ``min_b2`` output: ``b2`` (paper), ``b1`` at ``Π(x2)``
(acceleration), ``b3`` (backstep).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tcbf_drake.flight import fly_both
from tcbf_drake.resources import scenarios_dir
from tcbf_drake.safety.filter import TcbfFilter
from tcbf_drake.safety.formulations import FORMULATIONS
from tcbf_drake.scenario import load_scenario

COLUMNS = (
    ("planner", "planner"),
    ("collided", "collided"),
    ("min_clearance_true", "min true clearance [m]"),
    ("min_clearance_inflated", "min inflated clearance [m]"),
    ("min_b2", "min b1∘Π [m²/s]"),
    ("min_filter_barrier", "min filter barrier [m²/s]"),
    ("reached_goal", "goal reached"),
    ("intervention_fraction", "intervention fraction"),
    ("slack_ticks", "slack ticks"),
    ("qp_failures", "QP failures"),
    ("max_tilt_deg", "max tilt [°]"),
    ("max_e_a", "max ‖e_a‖ [m/s²]"),
    ("tick_us", "filter tick [µs CPU]"),
)


def _timed_filter():
    """Wrap ``TcbfFilter.step`` (one tick, what the discrete update runs) to record the CPU
    time (``time.thread_time``) of every call."""
    times: list[float] = []
    original = TcbfFilter.step

    def timed(self, *args, **kwargs):
        t0 = time.thread_time()
        out = original(self, *args, **kwargs)
        times.append(time.thread_time() - t0)
        return out

    return original, timed, times


def run(names, formulations=FORMULATIONS) -> list[dict]:
    rows = []
    for name in names:
        for form in formulations:
            scenario = load_scenario(name)
            scenario.filter.formulation = form
            original, timed, times = _timed_filter()
            TcbfFilter.step = timed
            try:
                _, filtered, _ = fly_both(scenario)
            finally:
                TcbfFilter.step = original
            m = filtered.metrics
            row = {"scenario": name, "formulation": form, "planner": scenario.planner.algorithm}
            row.update({k: getattr(m, k) for k, _ in COLUMNS if hasattr(m, k)})
            row["max_e_a"] = float(np.max(filtered.logs["realisation_error"]))
            # the barrier the filter keeps: b2 = b1∘Π (paper), b1 at Π(x2) (acceleration), b3
            row["min_filter_barrier"] = float(np.min(filtered.logs["min_b2"]))
            row["tick_us"] = float(np.median(times) * 1e6)
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def markdown(rows) -> str:
    head = "| scenario | formulation | " + " | ".join(t for _, t in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for r in rows:
        cells = []
        for k, _ in COLUMNS:
            v = r[k]
            cells.append(
                f"{v:.3f}"
                if isinstance(v, float) and k.startswith("min")
                else f"{v:.2f}"
                if isinstance(v, float) and k != "tick_us"
                else f"{v:.0f}"
                if isinstance(v, float)
                else str(v)
            )
        lines.append(f"| {r['scenario']} | {r['formulation']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="benchmarks/results")
    p.add_argument("--scenarios", default=None, help="comma-separated (default: all shipped)")
    args = p.parse_args(argv)
    names = (
        args.scenarios.split(",")
        if args.scenarios
        else sorted(q.stem for q in scenarios_dir().glob("*.yaml"))
    )
    rows = run(names)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "formulations.json").write_text(json.dumps(rows, indent=2))
    (out / "formulations.md").write_text(markdown(rows))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
