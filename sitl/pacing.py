"""Keeping simulation time at a fixed multiple of the wall clock (PX4_SIM_SPEED_FACTOR).

The wall clock and the sleep are injected, so the pacing is tested without waiting.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class Pacer:
    """Lets simulation time run at ``speedup`` × real time; ``speedup`` 0 means flat out."""

    speedup: float
    wall_clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    _start_wall_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speedup) and self.speedup >= 0):
            raise ValueError(f"speedup must be finite and >= 0, got {self.speedup!r}")

    def wall_time_for(self, sim_time_s: float) -> float:
        if self._start_wall_s is None:
            self._start_wall_s = self.wall_clock() - sim_time_s / max(self.speedup, 1e-12)
        return self._start_wall_s + sim_time_s / self.speedup

    def wait_until(self, sim_time_s: float) -> float:
        """Sleep until the wall clock catches up with ``sim_time_s``; return the lag (s) if
        the simulation is behind (it then runs on without sleeping, and never catches up by
        rushing)."""
        if self.speedup == 0:
            return 0.0
        due = self.wall_time_for(sim_time_s)
        now = self.wall_clock()
        if due > now:
            self.sleep(due - now)
            return 0.0
        return now - due

    def restart(self, sim_time_s: float) -> None:
        """Re-anchor after a pause, so the simulation does not sprint to catch up."""
        self._start_wall_s = None
        if self.speedup > 0:
            self.wall_time_for(sim_time_s)
