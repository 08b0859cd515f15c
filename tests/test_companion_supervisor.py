"""One companion flight against the real simulated vehicle, in process and deterministic:
the vehicle is stepped by the companion's own receive calls (no sockets, no wall clock)."""

from __future__ import annotations

from pathlib import Path

import pytest
from companion_harness import FakeClock, SimulatedVehicle

from flightstack.companion.jobs import JobParams
from flightstack.companion.link import VehicleLink
from flightstack.companion.supervisor import FlightConfig, HealthLimits, Pilot, StopRequest
from sitl.vehicle.modes import FlightMode

SHORT = JobParams(altitude_m=2.0, settle_s=0.5, hover_s=1.0)
QUICK_HEALTH = HealthLimits(estimator_settle_s=0.5)


def pilot(config: FlightConfig, stop: StopRequest | None = None):
    clock = FakeClock()
    vehicle = SimulatedVehicle(clock)
    link = VehicleLink(vehicle, clock=clock)
    events: list[tuple[float, str, dict]] = []

    def record(event: str, fields: dict) -> None:
        events.append((vehicle.sim.time_s, event, fields))

    return Pilot(config, link, events=record, stop=stop, clock=clock), vehicle, events


def test_an_unhealthy_vehicle_is_refused_before_any_setpoint():
    config = FlightConfig(health=HealthLimits(max_eph_m=0.001, estimator_settle_s=0.5))
    p, vehicle, _events = pilot(config)
    result = p.run()
    assert result.outcome == "refused"
    assert "refusing to engage: GNSS horizontal accuracy 0.02 m is worse than" in result.reason
    assert p.link.stats.setpoints_sent == 0
    assert not vehicle.sim.autopilot.commander.armed


def test_telemetry_loss_stops_the_stream_and_commands_hold():
    config = FlightConfig(job=SHORT, health=QUICK_HEALTH)
    p, vehicle, _events = pilot(config)

    def drop_link_when_flying(event: str, fields: dict) -> None:
        if event == "phase" and fields["phase"] == "takeoff":
            t = vehicle.sim.time_s + 1.0
            vehicle.silent_between_s = (t, t + 0.8)  # shorter than the vehicle's 1 s loss

    p.events = drop_link_when_flying
    result = p.run()
    assert result.outcome == "failsafe"
    assert result.reason.startswith("telemetry lost: no IMU sample for 0.5")
    autopilot = vehicle.sim.autopilot
    assert autopilot.commander.mode is FlightMode.AUTO_LOITER
    assert autopilot.commander.armed and not autopilot.land_detector.landed
    # The companion's Hold came first: the vehicle never needed its offboard-loss failsafe.
    assert not any("No offboard signal" in text for _, text in result.texts)


def test_a_stop_request_hands_over_to_land_and_ends_normally():
    stop = StopRequest()
    config = FlightConfig(job=SHORT, health=QUICK_HEALTH, on_signal="land")
    p, vehicle, events = pilot(config, stop)
    original = p.events

    def stop_in_flight(event: str, fields: dict) -> None:
        original(event, fields)
        if event == "phase" and fields["phase"] == "settle":
            stop.request("SIGTERM")

    p.events = stop_in_flight
    result = p.run()
    assert result.outcome == "handover" and result.ok
    assert "SIGTERM" in result.reason and "AUTO.LAND" in result.reason
    assert result.landed and result.disarmed
    assert not vehicle.sim.autopilot.commander.armed
    modes = [f["mode"] for _, e, f in events if e == "handover"]
    assert modes == ["AUTO.LAND"]
    assert result.setpoints_sent > 100
    assert result.timing["max_setpoint_gap_ms"] == pytest.approx(12.0, abs=0.5)


def test_the_mission_job_downloads_the_vehicles_mission_as_its_route():
    from mission.plan import load_plan

    plan = load_plan(Path(__file__).parents[1] / "mission" / "plans" / "demo.plan")
    config = FlightConfig(trajectory="mission", health=QUICK_HEALTH)
    p, vehicle, events = pilot(config)
    vehicle.sim.autopilot.mission.replace(plan.items)
    p.connect()
    p.check_health()
    assert ("mission_downloaded" in [e for _, e, _ in events]) and p.waypoints is not None
    waypoints = [i for i in plan.items if i.command == 16]
    assert len(p.waypoints) == len(waypoints)
    for wp, item in zip(p.waypoints, waypoints, strict=True):
        assert -wp.pos_ned_m[2] == pytest.approx(item.z, abs=0.01)  # relative altitude
    assert p.link.stats.setpoints_sent == 0  # nothing flown yet


def test_after_a_link_drop_the_companion_reconnects_and_commands_hold_again():
    config = FlightConfig(job=SHORT, health=QUICK_HEALTH, reconnect_timeout_s=30.0)
    p, vehicle, events = pilot(config)
    original = p.events

    def drop_link_when_flying(event: str, fields: dict) -> None:
        original(event, fields)
        if event == "phase" and fields["phase"] == "settle":
            t = vehicle.sim.time_s
            vehicle.silent_between_s, vehicle.link_down = (t, t + 4.0), True

    p.events = drop_link_when_flying
    result = p.run()
    names = [e for _, e, _ in events]
    assert result.outcome == "failsafe" and "telemetry lost" in result.reason
    assert names.index("handover_unacknowledged") < names.index("reconnecting")
    assert names.index("reconnecting") < names.index("reconnected")
    reconnected_at = next(t for t, e, _ in events if e == "reconnected")
    assert reconnected_at >= vehicle.silent_between_s[1]
    # The vehicle's own offboard-loss failsafe held meanwhile; the companion's Hold confirms it.
    assert vehicle.sim.autopilot.commander.mode is FlightMode.AUTO_LOITER


def test_with_no_arm_the_companion_waits_for_someone_else_to_arm():
    stop = StopRequest()
    config = FlightConfig(job=SHORT, health=QUICK_HEALTH, arm=False)
    p, vehicle, events = pilot(config, stop)
    original = p.events

    def arm_from_the_ground_station(event: str, fields: dict) -> None:
        original(event, fields)
        if event == "waiting_for_arm":
            vehicle.arm_at_s = vehicle.sim.time_s + 2.0  # the stream keeps OFFBOARD alive
        if event == "phase" and fields["phase"] == "takeoff":
            stop.request("SIGINT")  # flying: that is all this test needs to see

    p.events = arm_from_the_ground_station
    result = p.run()
    assert result.outcome == "handover"
    assert 400 not in vehicle.commands_received  # the companion never armed
    waiting = next(t for t, e, _ in events if e == "waiting_for_arm")
    engaged = next(t for t, e, _ in events if e == "engaged")
    assert engaged >= waiting + 2.0
    assert vehicle.sim.autopilot.commander.mode is FlightMode.AUTO_LOITER


def test_a_bursts_setpoint_waits_only_for_its_imu_samples_and_every_correction_is_fused():
    config = FlightConfig(job=SHORT, health=QUICK_HEALTH)
    p, vehicle, _events = pilot(config)
    vehicle.cycles_per_receive = 3  # three IMU samples per batch, as after a stall
    trace: list[str] = []
    send = p.link.send_attitude_target
    p.link.send_attitude_target = lambda *a: (trace.append("send"), send(*a))[1]
    pump = p.pump
    p.pump = lambda timeout_s: (pump(timeout_s), trace.append("end"))[0]
    decode = p.imu.decode

    def decode_and_count(m):
        out = decode(m)
        if out is not None and p.loop is not None:
            trace.append("imu")
            if out[1] is not None:
                trace.append("decoded")
        return out

    p.imu.decode = decode_and_count
    p._make_loop = lambda make=p._make_loop: (make(), watch_fusion())[0]

    def watch_fusion():
        estimator = p.loop.estimator
        update = estimator.update

        def update_and_trace(readings):
            if readings.mag is not None or readings.baro is not None:
                trace.append("fused")
            if readings.gps is not None:
                trace.append("gps")
            update(readings)

        estimator.update = update_and_trace

    result = p.run()
    assert result.outcome == "completed"
    assert trace.count("fused") == trace.count("decoded") > 500
    batch: list[str] = []
    checked = gps_checked = 0
    for event in trace:
        if event != "end":
            batch.append(event)
            continue
        if "send" in batch and "fused" in batch:
            assert batch.index("fused") > batch.index("send")  # the setpoint left first
            checked += 1
        if "send" in batch:
            sent = batch.index("send")
            last_imu = max(i for i, e in enumerate(batch[:sent]) if e == "imu")
            assert "gps" not in batch[last_imu:sent]  # the fix after the IMU sample waits
            gps_checked += "gps" in batch[sent:]
        batch = []
    assert checked > 200
    assert gps_checked > 20
