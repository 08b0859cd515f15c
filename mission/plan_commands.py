"""Survey and pattern planning subcommands (``mission plan ...``)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add these subcommands to the ``mission`` parser."""
