"""Telemetry logs in the ``.tlog`` format MAVProxy writes and pymavlink reads.

Each record is an 8-byte big-endian timestamp in microseconds since the Unix epoch followed
by one MAVLink frame. The timestamps run on simulation time, anchored at the wall-clock
moment the log was opened, so a log of a run at ``--speedup 10`` plays back in sim time.
A thread of its own writes the file (``flightstack.files.BackgroundWriter``): a paced
vehicle never waits for the disk.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path

from flightstack.files import BackgroundWriter

_STAMP = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: str | Path, sim_time_s: Callable[[], float]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = BackgroundWriter(self.path)
        self._epoch_us = int(time.time() * 1e6)
        self._sim_time_s = sim_time_s
        self.records = 0

    def write(self, frame: bytes) -> None:
        stamp = self._epoch_us + int(self._sim_time_s() * 1e6)
        self._file.write(_STAMP.pack(stamp) + bytes(frame))
        self.records += 1

    def close(self) -> None:
        self._file.close()
