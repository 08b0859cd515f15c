"""Simulation time, counted in whole steps so it never drifts."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SimClock:
    """Time as ``steps × dt_s``; the vehicle owns it and every timestamp derives from it."""

    dt_s: float
    steps: int = 0

    @property
    def time_s(self) -> float:
        return self.steps * self.dt_s

    @property
    def time_us(self) -> int:
        return round(self.steps * self.dt_s * 1e6)

    def advance(self, steps: int = 1) -> None:
        self.steps += steps

    def reset(self) -> None:
        self.steps = 0
