"""The ``tcbf-drake`` command line.

Subcommands: ``fly`` (the main job: nominal and filtered flights on a scenario).
Errors in user input (scenario files, options) exit with code 2 and a one-line message.
"""

from __future__ import annotations

import argparse
import sys

from tcbf_drake import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tcbf-drake",
        description="Transferred control barrier functions on Drake: plan, fly and "
        "safety-filter a quadrotor with a CBF transferred from a double integrator.",
    )
    parser.add_argument("--version", action="version", version=f"tcbf-drake {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from tcbf_drake.flight import add_fly_arguments

    fly = sub.add_parser("fly", help="fly the nominal and the filtered flight on a scenario")
    add_fly_arguments(fly)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == "fly":
        from tcbf_drake.flight import run_fly_command

        return run_fly_command(args)
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
