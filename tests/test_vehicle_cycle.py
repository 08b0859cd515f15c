"""The vehicle cycle's compiled composites fly exactly what the general path flies: the IMU
reading with the EKF prediction (``sitl.vehicle.sensing``) and the attitude loop with the
allocation (``flightstack.controllers.actuation``), each one call in the usual cycle."""

import numpy as np

import flightstack.controllers.sliding_mode as sliding_mode
import sitl.vehicle.simulator as simulator
from sitl.vehicle.simulator import Simulator, SimulatorConfig


def _fly(general: bool) -> list[np.ndarray]:
    """Take off in gusty wind and log, each cycle, the true state, the estimate and the
    rotor commands; with ``general`` the two composites are kept off."""
    sim = Simulator(SimulatorConfig(seed=5, wind_speed_mps=4.0, turbulence="light"))
    ap = sim.autopilot
    if general:
        loop, ekf = ap.attitude_loop, ap.ekf
        ekf.usual_prediction = lambda time_s: None  # type: ignore[method-assign]

        def two_calls(estimate, target, dt_s, allocator):  # type: ignore[no-untyped-def]
            wrench = loop.update(estimate, target, dt_s)
            return allocator.rotor_speeds(wrench.thrust_n, wrench.torque_frd_nm)

        loop.rotor_speeds = two_calls  # type: ignore[method-assign]
    log = []
    while ap.commander.arming_failures(ap.health(sim.time_s), sim.time_s):
        sim.cycle()
    assert ap.command(400, (1.0,), sim.time_s).name == "ACCEPTED"
    assert ap.command(22, (), sim.time_s).name == "ACCEPTED"
    for _ in range(1500):  # 6 s: the climb and the hold
        sim.cycle()
        e = ap.estimate
        log.append(np.concatenate((sim.plant.x, e.pos_ned_m, e.vel_ned_mps,
                                   e.q_frd_to_ned, ap.rotor_cmd_radps)))  # fmt: skip
    assert -sim.plant.state.pos_ned_m[2] > 1.0  # it flew
    return log


def test_the_compiled_composites_fly_the_general_paths_flight_bit_for_bit(monkeypatch):
    calls = {"sensing": 0, "actuation": 0}

    def counted(name, kernel):  # type: ignore[no-untyped-def]
        def call(*args):  # type: ignore[no-untyped-def]
            calls[name] += 1
            return kernel(*args)

        return call

    monkeypatch.setattr(
        simulator, "read_and_predict", counted("sensing", simulator.read_and_predict)
    )
    monkeypatch.setattr(sliding_mode, "attitude_rotor_speeds",
                        counted("actuation", sliding_mode.attitude_rotor_speeds))  # fmt: skip
    fast = _fly(general=False)
    assert calls["sensing"] > 1400 and calls["actuation"] > 1400  # the usual cycle's path
    calls.update(sensing=0, actuation=0)
    general = _fly(general=True)
    assert calls == {"sensing": 0, "actuation": 0}
    np.testing.assert_array_equal(np.array(fast), np.array(general))
