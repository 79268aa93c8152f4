"""The ``tcbf-drake campaign`` command."""

from __future__ import annotations

import math
import re
import sys
import time
from pathlib import Path

from tcbf_drake.builder import CONTROLLERS
from tcbf_drake.campaign import execution
from tcbf_drake.campaign.execution import CONTROLLER_PARAM, CampaignError, parse_params
from tcbf_drake.campaign.report import summarize
from tcbf_drake.campaign.worlds import random_world
from tcbf_drake.messages import MESSAGE_LIMIT, cut, show
from tcbf_drake.scenario import (
    MAX_DURATION_S,
    ScenarioError,
    set_param,
    validate_scenario,
)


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
    p.add_argument(
        "--controller",
        default=None,
        help="nominal controller(s), registered names, comma-separated (e.g. se3,lqr; default se3)",
    )
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per flight")
    p.add_argument("--out", required=True, help="output folder")


def campaign_params(args) -> list[str]:
    """The ``--param`` sweeps with ``--formulation``, ``--planner`` and ``--controller`` folded
    in (as the fields ``filter.formulation`` and ``planner.algorithm`` and the pseudo-field
    ``controller``, so they are recorded in the ``params`` column of results.csv and reruns
    tell them apart)."""
    params = list(args.param or [])
    if getattr(args, "formulation", None):
        params.append(f"filter.formulation={args.formulation}")
    if getattr(args, "planner", None):
        params.append(f"planner.algorithm={args.planner}")
    if getattr(args, "controller", None):
        params.append(f"{CONTROLLER_PARAM}={args.controller}")
    return params


#: The most worlds one campaign generates (a world file is ~1 KB; 10⁵ flights take days).
MAX_WORLDS = 100_000
#: The most local worker processes.
MAX_WORKERS = 1024


def validate_campaign_arguments(args) -> None:
    """Every option in its documented range (raise :class:`ScenarioError` naming it):
    ``--worlds`` in [1, :data:`MAX_WORLDS`], ``--seed`` in [0, 2⁶³), ``--workers`` in
    [1, :data:`MAX_WORKERS`], ``--duration`` in (0, :data:`~tcbf_drake.scenario.MAX_DURATION_S`]
    s, ``--out`` a folder (or not yet there), ``--scheduler`` an address ``tcp://host:port``
    (or ``tls://``, ``inproc://``, ``ucx://``)."""
    if not 1 <= args.worlds <= MAX_WORLDS:
        raise ScenarioError(f"--worlds: must be in [1, {MAX_WORLDS}], got {args.worlds}")
    if not 0 <= args.seed < 2**63:
        raise ScenarioError(f"--seed: must be an integer in [0, 2^63), got {args.seed}")
    if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
        raise ScenarioError(f"--workers: must be in [1, {MAX_WORKERS}], got {args.workers}")
    if args.duration is not None and not (
        math.isfinite(args.duration) and 0 < args.duration <= MAX_DURATION_S
    ):
        raise ScenarioError(
            f"--duration: must be in (0, {MAX_DURATION_S:g}] s, got {args.duration}"
        )
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out: expected a folder, got a file: {cut(str(out))}")
    if args.scheduler is not None and not re.fullmatch(
        r"(tcp|tls|inproc|ucx)://[A-Za-z0-9_.\-\[\]:]+(:\d{1,5})?", args.scheduler
    ):
        raise ScenarioError(
            f"--scheduler: expected an address like tcp://host:8786, got {show(args.scheduler)}"
        )


def run_campaign_command(args) -> int:
    """Entry point of ``tcbf-drake campaign``; exit code 2 on bad input."""
    try:
        validate_campaign_arguments(args)
        params = campaign_params(args)
        for combo in parse_params(params):
            probe = random_world(args.seed, 0)
            for name, value in combo.items():
                if name == CONTROLLER_PARAM:
                    if value not in CONTROLLERS:
                        raise ScenarioError(
                            f"--controller: unknown controller {value!r}; valid names are "
                            f"{sorted(CONTROLLERS)}"
                        )
                    continue
                set_param(probe, name, value)
            validate_scenario(probe)
    except ScenarioError as e:
        print(f"tcbf-drake campaign: error: {cut(str(e), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        csv_path = execution.run_campaign(  # looked up at call time (patchable in tests)
            args.worlds,
            args.seed,
            Path(args.out),
            args.workers,
            args.scheduler,
            params,
            args.duration,
        )
    except (CampaignError, ScenarioError) as e:
        print(f"tcbf-drake campaign: error: {cut(str(e), MESSAGE_LIMIT)}", file=sys.stderr)
        return 2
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
