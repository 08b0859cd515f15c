"""Reference trajectories: functions of time giving position, velocity, acceleration and yaw."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


def _zero3() -> np.ndarray:
    return np.zeros(3)


@dataclass(frozen=True)
class Setpoint:
    """Where the vehicle should be at one instant (NED, SI)."""

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray = field(default_factory=_zero3)
    acc_ned_mps2: np.ndarray = field(default_factory=_zero3)
    jerk_ned_mps3: np.ndarray = field(default_factory=_zero3)
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0


class Reference(Protocol):
    def __call__(self, time_s: float) -> Setpoint: ...


@dataclass(frozen=True)
class Hover:
    """Hold a fixed position and heading."""

    pos_ned_m: tuple[float, float, float]
    yaw_rad: float = 0.0

    def __call__(self, time_s: float) -> Setpoint:
        return Setpoint(np.array(self.pos_ned_m, dtype=float), yaw_rad=self.yaw_rad)


@dataclass(frozen=True)
class Helix:
    """A climbing circle (thesis §5.1): radius, period and climb rate around a centre.

    It starts at ``start_s`` from the point ``centre + (radius, 0, 0)`` and climbs at
    ``climb_rate_mps`` (positive up); before then it holds that start point.
    """

    centre_ned_m: tuple[float, float, float]
    radius_m: float = 3.0
    period_s: float = 20.0
    climb_rate_mps: float = 0.2
    start_s: float = 0.0

    def __call__(self, time_s: float) -> Setpoint:
        t = max(time_s - self.start_s, 0.0)
        rate = 2.0 * math.pi / self.period_s
        moving = 1.0 if time_s > self.start_s else 0.0
        c, s = math.cos(rate * t), math.sin(rate * t)
        r = self.radius_m
        n0, e0, d0 = self.centre_ned_m
        pos = np.array([n0 + r * c, e0 + r * s, d0 - self.climb_rate_mps * t])
        vel = moving * np.array([-r * rate * s, r * rate * c, -self.climb_rate_mps])
        acc = moving * np.array([-r * rate**2 * c, -r * rate**2 * s, 0.0])
        return Setpoint(pos, vel, acc)
