"""The long fuzz profile: hostile scenarios through the loader, hostile ticks through the filter.

``python -m benchmarks.fuzz [--scenarios 10000] [--ticks 1000000] [--seed 0]
[--out benchmarks/results]`` draws scenarios with 1–3 hostile fields
(:func:`tcbf_drake.fuzzing.mutated_scenario`) and filter ticks with NaN, inf, huge values and
non-orthonormal attitudes (:func:`tcbf_drake.fuzzing.hostile_tick`; ticks split evenly over the
paper, acceleration and backstep filters), and counts crashes, non-finite outputs and accepted
invalid scenarios. Writes ``fuzz.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from tcbf_drake import fuzzing as F


def fuzz_scenarios(n, rng):
    counts = {"rejected": 0, "accepted": 0, "accepted_invalid": 0, "crashes": 0}
    examples = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.yaml"
        for _ in range(n):
            k = int(rng.integers(1, 4))
            muts = [
                (int(rng.integers(len(F.FIELDS))), int(rng.integers(len(F.HOSTILE_VALUES))))
                for _ in range(k)
            ]
            path.write_text(F.mutated_scenario(muts))
            try:
                counts[F.check_scenario(path)] += 1
            except AssertionError as e:
                counts["accepted_invalid"] += 1
                examples.append({"mutations": muts, "error": str(e)[:300]})
            except Exception:  # noqa: BLE001
                counts["crashes"] += 1
                examples.append({"mutations": muts, "error": traceback.format_exc()[-300:]})
    return counts, examples[:20]


def fuzz_ticks(n, rng):
    filters = F.filters_for_each_formulation()
    counts = {
        name: {"ticks": 0, "status": [0, 0, 0], "bad": 0, "outside_box": [0, 0, 0]}
        for name in filters
    }
    examples = []
    names = list(filters)
    for i in range(n):
        name = names[i % len(names)]
        p = float(rng.choice([0.0, 0.02, 0.2, 1.0]))
        tick = F.hostile_tick(rng, p)
        c = counts[name]
        c["ticks"] += 1
        try:
            filt = filters[name]
            out = filt.filter(*tick)
            status = int(F.check_output(filt, out))
            c["status"][status] += 1  # outside the rotor box: a pass-through, the mixer clips
            c["outside_box"][status] += F.outside_input_box(filt.input_box, out["u_safe"])
        except Exception as e:  # noqa: BLE001 - count crashes and non-finite outputs alike
            c["bad"] += 1
            if len(examples) < 20:
                examples.append({"formulation": name, "error": f"{type(e).__name__}: {e}"[:300]})
    return counts, examples


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", type=int, default=10_000)
    p.add_argument("--ticks", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    sc_counts, sc_examples = fuzz_scenarios(args.scenarios, rng)
    t1 = time.perf_counter()
    tick_counts, tick_examples = fuzz_ticks(args.ticks, rng)
    t2 = time.perf_counter()
    doc = {
        "seed": args.seed,
        "scenarios": sc_counts,
        "scenario_seconds": t1 - t0,
        "scenario_examples": sc_examples,
        "ticks": tick_counts,
        "tick_seconds": t2 - t1,
        "tick_examples": tick_examples,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fuzz.json").write_text(json.dumps(doc, indent=2))
    lines = [
        f"Long fuzz profile, seed {args.seed}:",
        "",
        f"- {args.scenarios} hostile scenarios in {t1 - t0:.0f} s: {sc_counts['rejected']} "
        f"rejected (ScenarioError), {sc_counts['accepted']} accepted and built, "
        f"**{sc_counts['accepted_invalid']} accepted invalid, {sc_counts['crashes']} crashes**",
        f"- {args.ticks} hostile filter ticks in {t2 - t1:.0f} s:",
    ]
    for name, c in tick_counts.items():
        lines.append(
            f"  - {name}: {c['ticks']} ticks, status 0/1/2 = {c['status'][0]}/{c['status'][1]}/"
            f"{c['status'][2]}, **{c['bad']} crashes or non-finite outputs**; outputs outside "
            f"the rotor box (the mixer clips them), per status: "
            f"{'/'.join(str(k) for k in c['outside_box'])}"
        )
    (out / "fuzz.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
