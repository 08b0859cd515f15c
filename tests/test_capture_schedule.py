"""The camera's capture schedule: distance and interval modes, as PX4's camera_trigger."""

import math

import numpy as np

from flightstack.state import VehicleState
from sitl.vehicle.capture_schedule import CaptureSchedule


def at(n_m: float) -> VehicleState:
    return VehicleState(
        np.array([n_m, 0.0, -30.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3)
    )


def test_distance_mode_shoots_every_trigger_distance_and_once_at_once() -> None:
    schedule = CaptureSchedule()
    assert schedule.set_distance(5.0, 1.0, 0.0, at(0.0))
    shots = []
    for k in range(1, 251):  # 25 m at 0.1 m per update
        shots += schedule.update(k * 0.02, at(k * 0.1))
    assert [s.index for s in shots] == list(range(6))
    assert [round(s.pos_ned_m[0], 1) for s in shots] == [0.0, 5.0, 10.0, 15.0, 20.0, 25.0]
    assert schedule.set_distance(0.0, 0.0, 5.0, at(25.0)) and not schedule.active
    assert schedule.update(5.1, at(40.0)) == []
    assert not schedule.set_distance(math.nan, 0.0, 5.2, at(40.0))


def test_interval_mode_counts_drops_missed_shots_and_stops() -> None:
    schedule = CaptureSchedule()
    schedule.start_interval(1.0, 3.0, 10.0)
    times = [s.time_s for k in range(100) for s in schedule.update(10.0 + 0.1 * k, at(0.0))]
    assert np.allclose(times, [10.0, 11.0, 12.0])
    assert not schedule.active
    schedule.start_interval(0.5, 0.0, 0.0)  # until IMAGE_STOP_CAPTURE
    assert len(schedule.update(0.0, at(0.0))) == 1
    assert len(schedule.update(3.0, at(0.0))) == 1  # a long gap gives one shot, not six
    schedule.stop_interval()
    assert schedule.update(9.0, at(0.0)) == [] and schedule.image_index == 5


class _Recorder:
    """Stands in for the camera payload: remembers when it was asked to shoot."""

    frames_dir = None

    def __init__(self) -> None:
        self.shots: list[float] = []

    def capture(self, time_s, estimate, truth) -> int:
        self.shots.append(time_s)
        return len(self.shots) - 1

    def completed(self):
        return []

    def failed(self):
        return []


def test_commands_run_the_camera_in_offboard_as_in_a_mission() -> None:
    from flightstack.frames import quat_from_euler
    from sitl.vehicle.modes import FlightMode
    from sitl.vehicle.simulator import Simulator, SimulatorConfig

    camera = _Recorder()
    sim = Simulator(SimulatorConfig(seed=2), camera)  # type: ignore[arg-type]
    ap = sim.autopilot
    while ap.commander.arming_failures(ap.health(sim.time_s), sim.time_s):
        sim.cycle()
    hover = sim.airframe.weight_n / sim.airframe.max_thrust_n

    def fly(seconds: float) -> None:
        for _ in range(round(seconds / sim.control_dt_s)):
            ap.offboard_attitude(quat_from_euler(0.0, 0.0, 0.0), hover, np.zeros(3), sim.time_s)
            sim.cycle()

    fly(0.3)
    assert ap.command(400, (1.0,), sim.time_s).name == "ACCEPTED"
    main, sub = FlightMode.OFFBOARD.value
    assert ap.command(176, (1.0, float(main), float(sub)), sim.time_s).name == "ACCEPTED"
    fly(0.5)
    assert ap.commander.mode is FlightMode.OFFBOARD
    start = sim.time_s
    assert ap.command(2000, (0.0, 0.5, 3.0), sim.time_s).name == "ACCEPTED"
    fly(3.0)
    assert np.allclose(np.diff(camera.shots), 0.5, atol=0.01) and len(camera.shots) == 3
    assert camera.shots[0] - start < 0.01
    assert ap.command(206, (math.nan,), sim.time_s).name == "DENIED"
