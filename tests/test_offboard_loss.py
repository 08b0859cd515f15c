"""A companion that stops streaming: the vehicle keeps its last offboard setpoint until the
COM_OF_LOSS_T failsafe takes over (PX4), and never drops out of the sky."""

import numpy as np

from flightstack.frames import quat_from_euler
from sitl.vehicle.modes import FlightMode
from sitl.vehicle.simulator import Simulator, SimulatorConfig


def _run(sim: Simulator, seconds: float, stream: bool, log: list) -> None:
    ap = sim.autopilot
    hover = sim.airframe.weight_n / sim.airframe.max_thrust_n
    for _ in range(round(seconds / sim.control_dt_s)):
        if stream:
            ap.offboard_attitude(quat_from_euler(0.0, 0.0, 0.0), hover, np.zeros(3), sim.time_s)
        sim.cycle()
        log.append((sim.time_s, -sim.plant.state.pos_ned_m[2], ap.rotor_cmd_radps.min()))


def test_lost_stream_holds_the_last_setpoint_then_fails_safe() -> None:
    sim = Simulator(SimulatorConfig(seed=4))
    ap = sim.autopilot
    log: list = []
    while ap.commander.arming_failures(ap.health(sim.time_s), sim.time_s):
        sim.cycle()
    assert ap.command(400, (1.0,), sim.time_s).name == "ACCEPTED"
    assert ap.command(22, (), sim.time_s).name == "ACCEPTED"  # take off to MIS_TAKEOFF_ALT
    _run(sim, 8.0, stream=False, log=log)
    _run(sim, 0.5, stream=True, log=log)
    offboard = FlightMode.OFFBOARD.value
    assert ap.command(176, (1.0, float(offboard[0]), float(offboard[1])), sim.time_s).name == (
        "ACCEPTED"
    )
    _run(sim, 1.0, stream=True, log=log)
    assert ap.commander.mode is FlightMode.OFFBOARD
    stopped_s = sim.time_s
    _run(sim, 4.0, stream=False, log=log)
    after = [(t, alt, cmd) for t, alt, cmd in log if t > stopped_s]
    # Between the stream's end and the failsafe the rotors keep turning...
    assert min(cmd for t, _, cmd in after if t < stopped_s + 0.9) > 100.0
    # ...then the failsafe (hold by default) takes over and the height is kept.
    assert ap.commander.mode is not FlightMode.OFFBOARD
    assert min(alt for _, alt, _ in after) > 1.5
