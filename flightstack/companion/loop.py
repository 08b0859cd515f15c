"""The companion's control step, clocked by the vehicle's timestamps, and its timing records.

``ControlLoop`` feeds the estimator every decoded sensor sample and, each time the vehicle's
clock (the IMU time) passes the next tick of a ``rate_hz`` grid, runs the *position*
controller of a ``Cascade`` on the estimate: its ``AttitudeTarget`` (attitude, thrust,
body-rate feed-forward) is what SET_ATTITUDE_TARGET carries; the vehicle's own attitude loop
flies it. Nothing here reads the wall clock, so the loop is the same at any ``--speedup``.

``VehicleClock`` estimates the vehicle's time at a wall instant from the stream (latest
stamp + speedup × wall time since it arrived), so ``LoopTiming`` can say how old an
estimate was when its setpoint left, how late each tick was and how long the gaps between
setpoints were, all in vehicle time (reference/reliability.md §4: lateness, misses > one
period, gaps against COM_OF_LOSS_T).
"""

from __future__ import annotations

import gc
import math
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from flightstack.airframe import Airframe
from flightstack.controllers import AttitudeTarget, Cascade
from flightstack.estimation import StateEstimator
from flightstack.heap import freeze_startup_heap
from flightstack.measurements import SensorReadings
from flightstack.reference import Setpoint
from flightstack.state import VehicleState

MIN_RATE_HZ = 100.0  # issue #5: setpoints at >= 100 Hz of vehicle time


@contextmanager
def collector_paused() -> Iterator[None]:
    """Keep Python's cyclic garbage collector out of a flight: a full collection over a
    flight's records stalls the 100 Hz loop for hundreds of milliseconds (measured: long
    enough for the vehicle's offboard-loss failsafe). Reference counting still frees all
    that is not cyclic. Re-entrant: only the outermost use switches the collector."""
    if not gc.isenabled():
        yield
        return
    freeze_startup_heap()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


@dataclass
class VehicleClock:
    """Vehicle time from wall time, fitted to the stamps of the messages as they arrive."""

    window_wall_s: float = 2.0
    _samples: deque[tuple[float, float]] = field(default_factory=deque)  # (wall, vehicle)
    speedup: float = 1.0

    def observe(self, vehicle_s: float, wall_s: float) -> None:
        samples = self._samples
        if samples and vehicle_s < samples[-1][1]:
            return  # an older message arriving late says nothing about now
        samples.append((wall_s, vehicle_s))
        while len(samples) > 2 and wall_s - samples[0][0] > self.window_wall_s:
            samples.popleft()
        span_wall = samples[-1][0] - samples[0][0]
        if span_wall > 0.2:
            self.speedup = max((samples[-1][1] - samples[0][1]) / span_wall, 1e-3)

    @property
    def latest_s(self) -> float | None:
        return self._samples[-1][1] if self._samples else None

    def now(self, wall_s: float) -> float:
        """The vehicle's time at ``wall_s`` (never before the latest stamp seen). When a new
        stamp shows that the extrapolation ran ahead (the vehicle ran slower than the fitted
        speedup), the answer steps back and a gap between two setpoints can come out
        negative. Holding the clock instead was tried: it kept it ahead, so the next
        estimates looked old (a survey: 98.3 % within one period, where 99.98 % is usual)."""
        if not self._samples:
            return 0.0
        wall, vehicle = self._samples[-1]
        return vehicle + max(wall_s - wall, 0.0) * self.speedup

    def vehicle_to_wall_s(self, vehicle_duration_s: float) -> float:
        return vehicle_duration_s / self.speedup


@dataclass
class LoopTiming:
    """Per-setpoint timing in vehicle time: estimate age, lateness, gaps; misses counted."""

    period_s: float
    estimate_age_s: list[float] = field(default_factory=list)
    lateness_s: list[float] = field(default_factory=list)
    intervals_s: list[float] = field(default_factory=list)
    deadline_misses: int = 0
    _last_send_s: float | None = None

    def record(self, tick_s: float, estimate_time_s: float, sent_s: float) -> None:
        self.estimate_age_s.append(sent_s - estimate_time_s)
        late = sent_s - tick_s
        self.lateness_s.append(late)
        if late > self.period_s:
            self.deadline_misses += 1
        if self._last_send_s is not None:
            self.intervals_s.append(sent_s - self._last_send_s)
        self._last_send_s = sent_s

    def pause(self) -> None:
        """The stream stops on purpose (hand-over, failsafe): the next gap is not a gap."""
        self._last_send_s = None

    def summary(self) -> dict[str, float | int]:
        ages = np.array(self.estimate_age_s) * 1e3
        gaps = np.array(self.intervals_s) * 1e3
        late = np.array(self.lateness_s) * 1e3
        n = len(ages)
        return {
            "setpoints": n,
            "estimate_age_ms_p50": round(float(np.median(ages)), 3) if n else 0.0,
            "estimate_age_ms_p99": round(float(np.percentile(ages, 99)), 3) if n else 0.0,
            "estimate_age_ms_max": round(float(ages.max()), 3) if n else 0.0,
            "within_one_period_pct": round(float(np.mean(ages <= self.period_s * 1e3) * 100), 3)
            if n
            else 0.0,
            "lateness_ms_p50": round(float(np.median(late)), 3) if n else 0.0,
            "deadline_misses": self.deadline_misses,
            "period_ms_mean": round(float(gaps.mean()), 3) if gaps.size else 0.0,
            "period_jitter_ms_std": round(float(gaps.std()), 3) if gaps.size else 0.0,
            "max_setpoint_gap_ms": round(float(gaps.max()), 3) if gaps.size else 0.0,
        }


@dataclass(frozen=True)
class ControlOutput:
    """One tick: what was flown towards, on which estimate, and what was sent."""

    tick_s: float
    time_s: float  # the estimate's (IMU) time the step ran at
    setpoint: Setpoint
    estimate: VehicleState
    target: AttitudeTarget
    thrust_normalised: float
    diagnostics: dict[str, float | np.ndarray]


class ControlLoop:
    """Estimator + position controller on the vehicle's clock (see the module docstring)."""

    def __init__(
        self,
        controller: Cascade,
        estimator: StateEstimator,
        airframe: Airframe,
        rate_hz: float = MIN_RATE_HZ,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= MIN_RATE_HZ):
            raise ValueError(f"rate_hz must be >= {MIN_RATE_HZ:g}, got {rate_hz!r}")
        self.controller = controller
        self.position = controller.position
        self.estimator = estimator
        self.max_thrust_n = airframe.max_thrust_n
        self.period_s = 1.0 / rate_hz
        self.time_s: float | None = None  # the latest sensor time fed
        self._next_tick_s: float | None = None
        self._last_step_s: float | None = None
        self.fault: str | None = None
        self.warm_up()

    def warm_up(self) -> None:
        """Run the position controller a few times on a hover, then forget it: its compiled
        kernels load on the first calls (about 25 ms: a quarter of a second of vehicle time
        at ``--speedup 10``), which must happen before the first setpoint, not between two."""
        hover = VehicleState(np.array([0.0, 0.0, -1.0]))
        for _ in range(3):
            self.position.update(hover, Setpoint(hover.pos_ned_m), self.period_s)
        self.position.reset()

    def feed(self, readings: SensorReadings) -> None:
        self.estimator.update(readings)
        if readings.imu is not None:
            t = readings.imu.time_s
            self.time_s = t if self.time_s is None else max(self.time_s, t)

    def due(self) -> float | None:
        """The tick now due (its grid time), or None."""
        if self.time_s is None:
            return None
        if self._next_tick_s is None:
            self._next_tick_s = self.time_s
        if self.time_s + 1e-9 < self._next_tick_s:
            return None
        return self._next_tick_s

    def _advance(self, tick_s: float) -> None:
        assert self.time_s is not None
        nxt = tick_s + self.period_s
        # Fell behind by more than a period (a pause): restart the grid rather than rush.
        self._next_tick_s = nxt if nxt > self.time_s else self.time_s + self.period_s

    def reset(self) -> None:
        """A new flight phase under control: forget the controller's integrators."""
        self.position.reset()
        self._last_step_s = None

    @property
    def estimate(self) -> VehicleState:
        return self.estimator.state

    def step(self, tick_s: float, setpoint: Setpoint) -> ControlOutput:
        """Run the position controller for the tick ``tick_s`` (from ``due``)."""
        assert self.time_s is not None
        self._advance(tick_s)
        t = self.time_s
        dt = self.period_s if self._last_step_s is None else max(t - self._last_step_s, 1e-4)
        self._last_step_s = t
        estimate = self.estimator.state
        target = self.position.update(estimate, setpoint, dt)
        finite = bool(np.isfinite(target.q_frd_to_ned).all() and math.isfinite(target.thrust_n))
        self.fault = None if finite else "position controller produced a non-finite target"
        thrust = min(max(target.thrust_n / self.max_thrust_n, 0.0), 1.0) if finite else 0.0
        diagnostics = dict(getattr(self.position, "diagnostics", {}))
        return ControlOutput(tick_s, t, setpoint, estimate, target, thrust, diagnostics)
