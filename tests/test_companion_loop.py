"""The companion's control loop on the vehicle's clock, and its timing records."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.airframe import load_airframe
from flightstack.companion.loop import ControlLoop, LoopTiming, VehicleClock
from flightstack.controllers.catalog import build_controller
from flightstack.estimation import RawMeasurements
from flightstack.measurements import ImuSample, SensorReadings
from flightstack.reference import Setpoint


def imu(t: float) -> SensorReadings:
    sample = ImuSample(t, np.array([0.0, 0.0, -9.80665]), np.zeros(3))
    return SensorReadings(sample, None, None, None)


def loop(rate_hz: float = 100.0) -> ControlLoop:
    frame = load_airframe("iris")
    return ControlLoop(build_controller("asmc", frame), RawMeasurements(), frame, rate_hz)


def ticks(control: ControlLoop, imu_period_s: float, duration_s: float) -> list[float]:
    out = []
    setpoint = Setpoint(np.array([0.0, 0.0, -1.0]))
    for k in range(int(round(duration_s / imu_period_s)) + 1):
        control.feed(imu(k * imu_period_s))
        tick = control.due()
        if tick is not None:
            out.append(control.step(tick, setpoint).time_s)
    return out


def test_ticks_follow_the_vehicle_clock_at_the_rate():
    times = ticks(loop(100.0), 0.004, 2.0)
    # On a 4 ms IMU grid a 10 ms tick grid is served at the first sample past each tick.
    assert len(times) == 201
    assert np.diff(times).mean() == pytest.approx(0.010, abs=1e-4)
    assert set(np.round(np.diff(times), 3)) <= {0.008, 0.012}
    assert ticks(loop(125.0), 0.004, 2.0)[:3] == pytest.approx([0.0, 0.008, 0.016])


def test_a_pause_in_the_vehicle_clock_restarts_the_grid_instead_of_rushing():
    control = loop(100.0)
    setpoint = Setpoint(np.zeros(3))
    for t in (0.0, 0.004, 0.5):  # half a second without samples
        control.feed(imu(t))
    tick = control.due()
    assert tick is not None
    control.step(tick, setpoint)
    control.feed(imu(0.504))
    assert control.due() is None  # not a burst of catch-up ticks
    control.feed(imu(0.512))
    assert control.due() is not None


def test_the_loop_sends_the_position_controllers_attitude_target():
    control = loop()
    control.feed(imu(0.0))
    tick = control.due()
    assert tick is not None
    out = control.step(tick, Setpoint(np.array([0.0, 0.0, 0.0])))
    frame = load_airframe("iris")
    # At rest on its setpoint: about the hover thrust, level.
    assert out.thrust_normalised == pytest.approx(frame.weight_n / frame.max_thrust_n, rel=0.2)
    assert abs(out.target.q_frd_to_ned[0]) == pytest.approx(1.0, abs=1e-3)
    assert "k_pos" in out.diagnostics  # the adaptive gains, for the log


def test_rates_below_100_hz_are_refused():
    with pytest.raises(ValueError, match="rate_hz must be >= 100"):
        loop(50.0)


def test_vehicle_clock_learns_the_speedup_from_the_stamps():
    clock = VehicleClock()
    assert clock.now(3.0) == 0.0  # nothing heard yet
    for k in range(500):
        clock.observe(vehicle_s=k * 0.004, wall_s=k * 0.0008)  # 5x
    assert clock.speedup == pytest.approx(5.0, rel=1e-6)
    assert clock.now(499 * 0.0008 + 0.001) == pytest.approx(499 * 0.004 + 0.005)
    clock.observe(vehicle_s=0.1, wall_s=1.0)  # a late, old message: ignored
    assert clock.latest_s == pytest.approx(499 * 0.004)


def test_loop_timing_counts_ages_misses_and_gaps():
    timing = LoopTiming(period_s=0.01)
    timing.record(tick_s=0.00, estimate_time_s=0.000, sent_s=0.001)
    timing.record(tick_s=0.01, estimate_time_s=0.012, sent_s=0.013)
    timing.record(tick_s=0.02, estimate_time_s=0.020, sent_s=0.045)  # late: a miss
    timing.pause()  # a deliberate stop: the next interval is no gap
    timing.record(tick_s=1.00, estimate_time_s=1.000, sent_s=1.001)
    s = timing.summary()
    assert s["setpoints"] == 4 and s["deadline_misses"] == 1
    assert s["max_setpoint_gap_ms"] == pytest.approx(32.0)
    assert s["within_one_period_pct"] == pytest.approx(75.0)
    assert s["estimate_age_ms_max"] == pytest.approx(25.0)


def test_a_new_loop_has_run_its_controller_once_and_forgotten_it():
    frame = load_airframe("iris")
    warm = loop()
    fresh = build_controller("asmc", frame).position  # never run
    state = warm.estimate
    setpoint = Setpoint(np.array([0.5, -0.2, -1.0]))
    a = warm.position.update(state, setpoint, 0.01)
    b = fresh.update(state, setpoint, 0.01)
    assert a.q_frd_to_ned == pytest.approx(b.q_frd_to_ned)
    assert a.thrust_n == pytest.approx(b.thrust_n)
