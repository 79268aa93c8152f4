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
import math
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

from tcbf_drake import fuzzing as F


def hostile_campaign_argv(rng, out: str) -> list[str]:
    """``tcbf-drake campaign`` arguments with 1–3 hostile options (out-of-range, non-finite,
    malformed, huge) and the given ``--out``."""
    values = ["-1", "0", "1", "nan", "inf", "-inf", "1e9", "1000000000", "2.5", "", "x" * 300,
              "18446744073709551616", "tcp://", "notaurl", "tcp://127.0.0.1:1"]  # fmt: skip
    params = [
        "gains.k_b1=nan",
        "gains.k_b1=",
        "disturbances.wind=3",
        "nosuch.field=1",
        "gains.k_b1=1,2,3",
        "filter.margin=-1",
        "controller=lqr,nosuch",
        "=1",
        "a",
    ]
    argv = ["campaign", "--worlds", "2"]
    for _ in range(int(rng.integers(1, 4))):
        opt = str(
            rng.choice(
                [
                    "--worlds",
                    "--seed",
                    "--workers",
                    "--duration",
                    "--param",
                    "--formulation",
                    "--planner",
                    "--controller",
                    "--scheduler",
                ]
            )
        )
        value = str(rng.choice(params if opt == "--param" else values))
        argv += [opt, value]
    return argv + ["--out", out]


class _Accepted(BaseException):
    """Raised by the stand-in campaign runner: the arguments were accepted."""


def check_campaign_argv(argv) -> str:
    """``"rejected"`` (exit 2, one short error line) or ``"accepted"`` (the campaign would
    start: the runner, replaced by a stand-in, received options inside their documented
    ranges); raises ``AssertionError`` for an accepted option outside its range or a long
    message, and lets any other exception escape (a crash)."""
    import contextlib
    import io

    from tcbf_drake.campaign import cli as campaign_cli
    from tcbf_drake.campaign import execution
    from tcbf_drake.cli import main
    from tcbf_drake.messages import MESSAGE_LIMIT

    seen = {}

    def runner(worlds, seed, out, workers, scheduler, params, duration):
        seen.update(worlds=worlds, seed=seed, workers=workers, duration=duration)
        raise _Accepted

    real = execution.run_campaign
    execution.run_campaign = runner
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main(list(argv))
            except SystemExit as e:
                code = e.code
    except _Accepted:
        code = None
    finally:
        execution.run_campaign = real
    if code is None:
        assert 1 <= seen["worlds"] <= campaign_cli.MAX_WORLDS, seen
        assert 0 <= seen["seed"] < 2**63, seen
        assert seen["workers"] is None or 1 <= seen["workers"] <= campaign_cli.MAX_WORKERS, seen
        d = seen["duration"]
        assert d is None or (math.isfinite(d) and 0 < d <= 3600.0), seen
        return "accepted"
    assert code == 2, f"exit {code} for {argv!r}"
    lines = [x for x in err.getvalue().splitlines() if "error:" in x]
    assert len(lines) == 1 and len(lines[0]) <= MESSAGE_LIMIT + 120, err.getvalue()[-400:]
    return "rejected"


def _with_bombs(text, rng, tmp, kinds):
    """Sometimes name a hostile vehicle file (15%) or a hostile mesh (10%) in the scenario
    ``text``; the kinds drawn are counted in ``kinds``."""
    import yaml

    doc = yaml.safe_load(text)
    if rng.random() < 0.15:
        kind = str(rng.choice(F.VEHICLE_BOMBS))
        path = Path(tmp) / "vehicle.yaml"
        path.write_bytes(F.vehicle_bomb(kind, rng))
        vehicle = doc.get("vehicle") if isinstance(doc.get("vehicle"), dict) else {}
        doc["vehicle"] = {**vehicle, "file": str(path)}
        kinds[f"vehicle:{kind}"] = kinds.get(f"vehicle:{kind}", 0) + 1
    if rng.random() < 0.10 and isinstance(doc.get("obstacles"), list):
        kind = str(rng.choice(F.MESH_BOMBS))
        path = Path(tmp) / "mesh.obj"
        path.write_text(F.mesh_bomb(kind))
        doc["obstacles"].append({"shape": "mesh", "file": str(path), "center": [5.0, 8.0, 2.0]})
        kinds[f"mesh:{kind}"] = kinds.get(f"mesh:{kind}", 0) + 1
    return yaml.safe_dump(doc)


def fuzz_scenarios(n, rng):
    counts = {"rejected": 0, "accepted": 0, "accepted_invalid": 0, "crashes": 0}
    examples, kinds = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.yaml"
        for _ in range(n):
            k = int(rng.integers(1, 4))
            muts = [
                (int(rng.integers(len(F.FIELDS))), int(rng.integers(len(F.HOSTILE_VALUES))))
                for _ in range(k)
            ]
            path.write_text(_with_bombs(F.mutated_scenario(muts), rng, tmp, kinds))
            try:
                counts[F.check_scenario(path)] += 1
            except AssertionError as e:
                counts["accepted_invalid"] += 1
                examples.append({"mutations": muts, "error": str(e)[:300]})
            except Exception:  # noqa: BLE001
                counts["crashes"] += 1
                examples.append({"mutations": muts, "error": traceback.format_exc()[-300:]})
    counts["bombs"] = kinds
    return counts, examples[:20]


def fuzz_campaigns(n, rng):
    """``n`` hostile ``tcbf-drake campaign`` command lines (:func:`hostile_campaign_argv`)
    through the CLI with a stand-in runner (nothing flies)."""
    counts = {"rejected": 0, "accepted": 0, "accepted_invalid": 0, "crashes": 0}
    examples = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            argv = hostile_campaign_argv(rng, str(Path(tmp) / f"c{i}"))
            try:
                counts[check_campaign_argv(argv)] += 1
            except AssertionError as e:
                counts["accepted_invalid"] += 1
                examples.append({"argv": [a[:60] for a in argv], "error": str(e)[:300]})
            except Exception:  # noqa: BLE001
                counts["crashes"] += 1
                examples.append({"argv": [a[:60] for a in argv],
                                 "error": traceback.format_exc()[-300:]})  # fmt: skip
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
    p.add_argument("--campaigns", type=int, default=2_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="benchmarks/results")
    args = p.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    sc_counts, sc_examples = fuzz_scenarios(args.scenarios, rng)
    tc = time.perf_counter()
    camp_counts, camp_examples = fuzz_campaigns(args.campaigns, rng)
    t1 = time.perf_counter()
    tick_counts, tick_examples = fuzz_ticks(args.ticks, rng)
    t2 = time.perf_counter()
    doc = {
        "seed": args.seed,
        "scenarios": sc_counts,
        "scenario_seconds": t1 - t0,
        "scenario_examples": sc_examples,
        "campaigns": camp_counts,
        "campaign_seconds": t1 - tc,
        "campaign_examples": camp_examples,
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
        f"- {args.scenarios} hostile scenarios in {tc - t0:.0f} s: {sc_counts['rejected']} "
        f"rejected (ScenarioError), {sc_counts['accepted']} accepted and built, "
        f"**{sc_counts['accepted_invalid']} accepted invalid, {sc_counts['crashes']} crashes**; "
        f"far obstacles, nesting and meshes among the mutated fields, and hostile files named "
        f"by them: " + ", ".join(f"{k} {v}" for k, v in sorted(sc_counts["bombs"].items())),
        f"- {args.campaigns} hostile `tcbf-drake campaign` command lines in {t1 - tc:.0f} s "
        f"(nothing flown): {camp_counts['rejected']} rejected (exit 2, one line), "
        f"{camp_counts['accepted']} accepted with every option in range, "
        f"**{camp_counts['accepted_invalid']} accepted invalid or long messages, "
        f"{camp_counts['crashes']} crashes**",
        f"- {args.ticks} hostile filter ticks in {t2 - t1:.0f} s:",
    ]
    for name, c in tick_counts.items():
        lines.append(
            f"  - {name}: {c['ticks']} ticks, status 0/1/2 = {c['status'][0]}/{c['status'][1]}/"
            f"{c['status'][2]}, **{c['bad']} crashes, non-finite outputs or outputs outside "
            f"the rotor box**"
        )
    (out / "fuzz.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
