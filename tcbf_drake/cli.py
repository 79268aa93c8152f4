"""The ``tcbf-drake`` command line.

Subcommands: ``fly`` (the main job: nominal and filtered flights on a scenario),
``campaign`` (Monte-Carlo flights over random worlds on Dask) and ``certify`` (sampled check
of CBF validity, Definition 1, for a formulation's QP rows).
Errors in user input (scenario files, options, a missing command) exit with code 2 and a
one-line message; an interrupted run (Ctrl-C) exits 130.
"""

from __future__ import annotations

import argparse
import sys

from tcbf_drake import __version__
from tcbf_drake.messages import MESSAGE_LIMIT, cut
from tcbf_drake.resources import installed_version


def version_text() -> str:
    """``tcbf-drake X (Drake Y, OMPL Z, numpy W)``."""
    import numpy as np

    drake, ompl = (installed_version(d) or "not installed" for d in ("drake", "ompl"))
    return f"tcbf-drake {__version__} (Drake {drake}, OMPL {ompl}, numpy {np.__version__})"


class CommandParser(argparse.ArgumentParser):
    """``argparse`` with one-line errors, ``prog: error: message (see prog --help)``, exit 2:
    the usage block is not repeated, and a long option value is cut
    (:data:`~tcbf_drake.messages.MESSAGE_LIMIT`)."""

    def error(self, message):
        self.exit(
            2, f"{self.prog}: error: {cut(message, MESSAGE_LIMIT)} (see {self.prog} --help)\n"
        )


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``tcbf-drake`` with its subcommands."""
    parser = CommandParser(
        prog="tcbf-drake",
        description="Transferred control barrier functions on Drake: plan, fly and "
        "safety-filter a quadrotor with a CBF transferred from a double integrator.",
    )
    parser.add_argument("--version", action="version", version=version_text())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=CommandParser)
    from tcbf_drake.flight import add_fly_arguments

    fly = sub.add_parser("fly", help="fly the nominal and the filtered flight on a scenario")
    add_fly_arguments(fly)
    from tcbf_drake.campaign import add_campaign_arguments

    camp = sub.add_parser("campaign", help="Monte-Carlo flights over random worlds (Dask)")
    add_campaign_arguments(camp)
    from tcbf_drake.certify.cli import add_certify_arguments

    cert = sub.add_parser("certify", help="sampled check of CBF validity (Definition 1)")
    add_certify_arguments(cert)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``tcbf-drake`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_usage(sys.stderr)
        print(
            "tcbf-drake: error: a command is required (fly, campaign or certify); "
            "`tcbf-drake fly` flies the default scenario",
            file=sys.stderr,
        )
        return 2
    if args.command == "fly":
        from tcbf_drake.flight import run_fly_command

        return run_fly_command(args)
    if args.command == "campaign":
        from tcbf_drake.campaign import run_campaign_command

        return run_campaign_command(args)
    if args.command == "certify":
        from tcbf_drake.certify.cli import run_certify_command

        return run_certify_command(args)
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
