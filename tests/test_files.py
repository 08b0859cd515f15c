"""Files written off the control loop's thread (``files.BackgroundWriter``)."""

from __future__ import annotations

import os
import time

import pytest

from flightstack.files import BackgroundWriter


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _wait_for(path, size: int, timeout_s: float = 5.0) -> bytes:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        data = path.read_bytes()
        if len(data) >= size:
            return data
        time.sleep(0.01)
    return path.read_bytes()


def test_bytes_reach_the_file_in_order_by_the_handover_and_all_by_close(tmp_path):
    clock = _Clock()
    path = tmp_path / "log.bin"
    writer = BackgroundWriter(path, handover_s=0.25, clock=clock)
    writer.write(b"ab")
    writer.write(b"cd")
    time.sleep(0.05)
    assert path.read_bytes() == b""  # still collected: no write on the caller's thread
    clock.now = 0.3
    writer.write(b"ef")  # the handover: a crash after it loses nothing of these
    assert _wait_for(path, 6) == b"abcdef"
    writer.write(b"gh")
    writer.close()
    assert writer.closed
    assert path.read_bytes() == b"abcdefgh"
    writer.close()  # twice is harmless


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_failed_write_is_raised_at_close_naming_the_file():
    writer = BackgroundWriter("/dev/full", handover_s=0.0)
    writer.write(b"x" * 100)
    with pytest.raises(OSError, match="/dev/full"):
        writer.close()
