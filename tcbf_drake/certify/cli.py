"""``tcbf-drake certify``: the command-line face over :mod:`tcbf_drake.certify` (its options,
its exit codes: 0 no violation found, 1 a violation, 2 bad input)."""

from __future__ import annotations

import argparse
import json
import math
import sys

from tcbf_drake.certify.report import format_report
from tcbf_drake.certify.run import CERTIFY_FORMULATIONS, MAX_SAMPLES, certify
from tcbf_drake.messages import MESSAGE_LIMIT, cut
from tcbf_drake.scenario import ScenarioError, default_scenario_path, load_scenario


def _count(text: str) -> int:
    """A count written as an integer or in exponent form (``100000``, ``1e5``); the range is
    checked where it is used (a count that is not whole is refused here)."""
    try:
        return int(text)
    except ValueError:
        value = float(text)  # ValueError: argparse says "invalid _count value"
        if not (math.isfinite(value) and value == int(value)):
            raise ValueError(text) from None
        return int(value)


_count.__name__ = "count"  # argparse names the type in its message


def add_certify_arguments(p: argparse.ArgumentParser) -> None:
    """Add the ``tcbf-drake certify`` options to the argparse parser ``p``."""
    p.add_argument(
        "--scenario", default=None, help="scenario YAML (path or shipped name); default forest_demo"
    )
    p.add_argument(
        "--formulation",
        required=True,
        help=f"rows to certify: one of {sorted(CERTIFY_FORMULATIONS)}",
    )
    p.add_argument(
        "--samples",
        type=_count,
        default=20000,
        help=f"sampled states, at most {MAX_SAMPLES} (default 20000)",
    )
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument(
        "--input-set",
        default="rotor",
        help="rotor (the formulation's actuator polytope; default) or unbounded (R^m)",
    )
    p.add_argument(
        "--tilt-max", type=float, default=60.0, help="max sampled tilt [deg] (default 60)"
    )
    p.add_argument(
        "--speed-max", type=float, default=3.0, help="max sampled speed [m/s] (default 3)"
    )
    p.add_argument(
        "--rate-max", type=float, default=2.0, help="max sampled body rate [rad/s] (default 2)"
    )
    p.add_argument(
        "--near",
        type=float,
        default=0.0,
        help="sample b1 uniformly in [-near, near] m^2/s instead of on b1 = 0 (default 0)",
    )
    p.add_argument(
        "--pair-fraction",
        type=float,
        default=0.2,
        help="fraction of samples near two obstacles' shells (default 0.2)",
    )
    p.add_argument(
        "--rotor-floor",
        type=float,
        default=None,
        help="rotor floor fraction of hover (paper default 0: the plain rotor box; "
        "acceleration default: the scenario's filter.rotor_floor)",
    )
    p.add_argument(
        "--include-unsafe",
        action="store_true",
        help="keep samples inside another obstacle's unsafe set (default: reject them)",
    )
    p.add_argument(
        "--falsify-starts", type=int, default=5, help="falsifier descents (0: off; default 5)"
    )
    p.add_argument(
        "--falsify-evals", type=int, default=400, help="evaluations per descent (default 400)"
    )
    p.add_argument(
        "--require-joint",
        action="store_true",
        help="also exit 1 when the rows are jointly infeasible somewhere",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead")


def run_certify_command(args) -> int:
    """Entry point of ``tcbf-drake certify``: 0 no violation, 1 violation, 2 bad input."""
    try:
        scenario = load_scenario(
            default_scenario_path() if args.scenario is None else args.scenario
        )
        if not 1 <= args.samples <= MAX_SAMPLES:
            raise ValueError(
                f"--samples: samples must be an integer >= 1 and at most {MAX_SAMPLES}, got "
                f"{args.samples}"
            )
        if args.falsify_starts < 0 or args.falsify_evals < 1:
            raise ValueError(
                "--falsify-starts must be >= 0 and --falsify-evals >= 1, got "
                f"{args.falsify_starts} and {args.falsify_evals}"
            )
        report, doc = certify(
            scenario,
            args.formulation,
            input_set=args.input_set,
            samples=args.samples,
            seed=args.seed,
            tilt_max_deg=args.tilt_max,
            speed_max=args.speed_max,
            rate_max=args.rate_max,
            near=args.near,
            pair_fraction=args.pair_fraction,
            rotor_floor=args.rotor_floor,
            safe_only=not args.include_unsafe,
            falsify_starts=args.falsify_starts,
            falsify_evals=args.falsify_evals,
        )
    except (ScenarioError, ValueError, TypeError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"tcbf-drake certify: error: {cut(str(msg), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(doc, allow_nan=False))
    else:
        print(format_report(doc))
    failed = report.violated or (args.require_joint and report.joint_violations > 0)
    return 1 if failed else 0
