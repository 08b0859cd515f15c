"""The `sitl` vehicle as a child process of an integration test, stopped for sure."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO, Any


@contextmanager
def stopped_at_exit(process: subprocess.Popen[Any]) -> Iterator[subprocess.Popen[Any]]:
    """Yield ``process``; on the way out SIGTERM it, and SIGKILL it after 10 s."""
    try:
        yield process
    finally:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@contextmanager
def sitl_vehicle(
    instance: int,
    speedup: float,
    *extra: str,
    stdout: int | IO[str] = subprocess.PIPE,
    stderr: int | IO[str] = subprocess.PIPE,
) -> Iterator[subprocess.Popen[str]]:
    """``python -m sitl --instance I --speedup K [extra...]`` for the duration of a block."""
    command = [sys.executable, "-m", "sitl", "--instance", str(instance), "--speedup",
               str(speedup), *extra]  # fmt: skip
    with stopped_at_exit(
        subprocess.Popen(command, stdout=stdout, stderr=stderr, text=True)
    ) as process:
        yield process
