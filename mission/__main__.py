"""mission: plan locust surveys, move missions to and from a vehicle, find locusts.

Each group of subcommands lives in its own module and registers itself here; a
subcommand's handler is stored as ``func`` and returns the exit code.
"""

from __future__ import annotations

import argparse
import sys

from mission import detect_commands, link_commands, plan_commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mission", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in (plan_commands, link_commands, detect_commands):
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
