"""Vehicle-facing ``mission`` subcommands (upload, download, clear, start, status)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the vehicle-facing subcommands to the ``mission`` parser."""
