"""One companion flight end to end: connect, check health, engage OFFBOARD, fly, hand back.

The sequence (PX4 offboard rules, reference/mavlink_px4.md §3; MAVSDK's offboard examples):

1. Wait for the autopilot's heartbeat; ask for the streams by SET_MESSAGE_INTERVAL (the raw
   sensors at their rates, the true state, the status messages) and switch off the streams
   nobody here reads; request HOME_POSITION.
2. Wait until the estimator has run on the vehicle's telemetry for ``estimator_settle_s``;
   then the health checks: the vehicle's SYS_STATUS sensor bits, its system status, GNSS fix
   and accuracy, battery, on the ground and disarmed (when we arm), the pre-arm bit. Any
   failure: ``VehicleUnhealthy`` naming every reason, before a single setpoint is sent.
3. Stream setpoints (level, zero thrust) for ``proof_of_life_s`` (PX4: "> 1 s"), switch to
   OFFBOARD, arm (or, with ``arm = False``, wait for someone else to), then fly the job:
   the estimator + position controller at ``rate_hz`` on the vehicle's clock.
4. At the job's end, AUTO.LAND (the vehicle's own landing) and wait for the disarm.

Supervision while the companion is in control (each failure stops the setpoint stream
deliberately and commands ``failsafe_action``: AUTO.LOITER "hold" or AUTO.LAND "land"):

- telemetry loss: no IMU sample for ``telemetry_timeout_s`` of vehicle time (less than
  COM_OF_LOSS_T, so the companion acts before the vehicle's own offboard-loss failsafe),
  measured on the wall clock scaled by the speedup, and never less than
  ``MIN_SILENCE_WALL_S`` of wall time;
- a stale estimate: the estimator's time behind the vehicle's latest stamp by more than
  ``max_estimate_age_s``;
- divergence: the estimate farther than ``max_position_error_m`` from the reference, a
  non-finite estimate or command;
- the vehicle leaving OFFBOARD by itself (its failsafe, or a pilot): never fought.

After a link drop the companion keeps trying to reach the vehicle for
``reconnect_timeout_s``; once it answers, the streams are requested again and the failsafe
mode commanded again. SIGINT / SIGTERM (``stop.request``) hand the vehicle over with
``on_signal`` (hold or land) and end the flight normally.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.airframe import load_airframe
from flightstack.companion.errors import (
    CommandFailed,
    CompanionError,
    ConfigError,
    LinkError,
    VehicleUnhealthy,
)
from flightstack.companion.jobs import Job, JobParams, Waypoint, build_job, waypoints_from_mission
from flightstack.companion.link import M, Message, VehicleLink
from flightstack.companion.loop import ControlLoop, ControlOutput, LoopTiming, VehicleClock
from flightstack.companion.records import FlightCsv, TlogRecorder
from flightstack.companion.telemetry import (
    ImuDecoder,
    VehicleStatus,
    gps_fix,
    true_state,
)
from flightstack.controllers.catalog import build_controller
from flightstack.estimation import Ekf, EkfParams, RawMeasurements, StateEstimator
from flightstack.frames import yaw_of
from flightstack.geodetic import Home, earth_field_ned_ga
from flightstack.measurements import SensorReadings
from flightstack.scheduling import DEFAULT_REALTIME_PRIORITY
from flightstack.state import VehicleState
from flightstack.vehicle_url import DEFAULT_VEHICLE_URL

ESTIMATORS = ("kf", "none")
HANDOVER_MODES = {"hold": "AUTO.LOITER", "land": "AUTO.LAND"}

# Streams the companion asks for on its link (Hz; 0 switches a stream off), the ones nobody
# here reads switched off first. The IMU at the vehicle's IMU rate (the estimator and the
# loop's clock); GPS_RAW_INT faster than the 10 Hz fixes so none waits long in the vehicle;
# the true state, for the records only, at 50 Hz: the report interpolates it to each
# setpoint's time (``report.aligned_truth``), and at 250 Hz it was as many messages to parse
# as the IMU.
DEFAULT_STREAMS: dict[str, float] = {
    "ATTITUDE": 0.0,
    "ATTITUDE_QUATERNION": 0.0,
    "GLOBAL_POSITION_INT": 0.0,
    "LOCAL_POSITION_NED": 0.0,
    "ALTITUDE": 0.0,
    "VFR_HUD": 0.0,
    "HIGHRES_IMU": 250.0,
    "GPS_RAW_INT": 50.0,
    "HIL_STATE_QUATERNION": 50.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "HOME_POSITION": 0.5,
}
# A silence shorter than this (wall seconds) is never taken for a lost link: a SITL vehicle
# running faster than real time stalls now and then on a loaded computer, and while it
# stalls its clock stops, so no vehicle time passes without telemetry.
MIN_SILENCE_WALL_S = 0.3
ARMABLE_MODES = ("MANUAL", "POSCTL", "AUTO.LOITER", "STABILIZED", "ALTCTL")
REQUIRED_STREAMS = ("HIGHRES_IMU", "GPS_RAW_INT")
OPTIONAL_STREAMS = ("HIL_STATE_QUATERNION",)


@dataclass(frozen=True)
class HealthLimits:
    """Pre-engage thresholds (``[health]`` in the configuration file)."""

    max_eph_m: float = 1.0
    min_battery_pct: float = 30.0
    estimator_settle_s: float = 2.0
    ready_timeout_s: float = 30.0


@dataclass(frozen=True)
class FlightConfig:
    """Everything one flight needs; validated before anything is sent to the vehicle."""

    url: str = DEFAULT_VEHICLE_URL
    trajectory: str = "hover"  # hover, helix, bowtie, mission, or a waypoint FILE
    controller: str = "asmc"
    estimator: str = "kf"
    airframe: str = "iris"
    log_dir: Path | None = None
    arm: bool = True
    rate_hz: float = 100.0
    rate_feedforward: bool = True
    job: JobParams = field(default_factory=JobParams)
    health: HealthLimits = field(default_factory=HealthLimits)
    streams: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_STREAMS))
    failsafe_action: str = "hold"
    on_signal: str = "hold"
    connect_timeout_s: float = 30.0  # wall seconds
    reconnect_timeout_s: float = 30.0  # wall seconds
    proof_of_life_s: float = 1.0  # vehicle seconds
    arm_timeout_s: float = 120.0  # vehicle seconds (arm = False: wait for someone to arm)
    land_timeout_s: float = 120.0  # vehicle seconds
    telemetry_timeout_s: float = 0.5  # vehicle seconds
    max_estimate_age_s: float = 0.1  # vehicle seconds
    max_position_error_m: float = 5.0
    system_id: int = 245
    component_id: int = 191
    # Real-time mode (``daemon.run_flight``): SCHED_FIFO at this priority, as PX4 on Linux
    # runs its tasks when it may; 0: time-shared.
    realtime_priority: int = DEFAULT_REALTIME_PRIORITY


class _MissionLink:
    """``mission.transfer``'s transport over the pilot's link: it keeps pumping (telemetry,
    estimator) while the mission client waits for its answers."""

    def __init__(self, pilot: Pilot) -> None:
        self.pilot = pilot
        self.queue: deque[Message] = deque()

    @property
    def source_system(self) -> int:
        return self.pilot.link.system_id

    @property
    def source_component(self) -> int:
        return self.pilot.link.component_id

    @property
    def target_system(self) -> int:
        return self.pilot.link.target_system or 1

    @property
    def target_component(self) -> int:
        return 1

    def send(self, message: Message) -> None:
        self.pilot.link.send(message)

    def receive(self, timeout_s: float) -> Message | None:
        deadline = self.pilot.clock() + timeout_s
        while not self.queue:
            remaining = deadline - self.pilot.clock()
            if remaining <= 0:
                return None
            self.pilot.pump(min(remaining, 0.005))
        return self.queue.popleft()

    def now(self) -> float:
        return self.pilot.clock()


class StopRequest:
    """Set by a signal handler; the flight hands over at its next step."""

    def __init__(self) -> None:
        self.signal: str | None = None

    def request(self, name: str) -> None:
        self.signal = name


class _Stop(Exception):
    pass


class _Failsafe(Exception):
    pass


class _VehicleTookOver(Exception):
    pass


@dataclass
class FlightResult:
    outcome: str  # "completed", "handover", "failsafe", "vehicle", "refused", "error"
    reason: str
    landed: bool
    disarmed: bool
    setpoints_sent: int
    timing: dict[str, float | int]
    columns: dict[str, np.ndarray] | None
    job: Job | None
    truth_available: bool
    texts: list[tuple[int, str]]
    log_files: list[Path]

    @property
    def ok(self) -> bool:
        return self.outcome in ("completed", "handover")


EventSink = Callable[[str, dict[str, Any]], None]


def _last_imu_index(messages: list[Message]) -> int:
    """The index of the batch's last HIGHRES_IMU, or -1."""
    for index in range(len(messages) - 1, -1, -1):
        if messages[index].get_type() == "HIGHRES_IMU":
            return index
    return -1


def _no_events(event: str, fields: dict[str, Any]) -> None:
    return None


class Pilot:
    """The companion's side of one flight (see the module docstring)."""

    def __init__(
        self,
        config: FlightConfig,
        link: VehicleLink,
        waypoints: list[Waypoint] | None = None,
        events: EventSink = _no_events,
        stop: StopRequest | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.link = link
        self.waypoints = waypoints
        self.events = events
        self.stop = stop or StopRequest()
        self.clock = clock
        self.airframe = load_airframe(config.airframe)
        self.controller = build_controller(config.controller, self.airframe)
        self.status = VehicleStatus()
        self.vclock = VehicleClock()
        self._texts_reported = 0
        self.imu = ImuDecoder()
        self.truth: tuple[float, VehicleState] | None = None
        self._truth_message: Message | None = None
        self.loop: ControlLoop | None = None
        self.timing = LoopTiming(1.0 / config.rate_hz)
        self.streaming: str | None = None  # None, "idle" or "job"
        self.supervising = False
        self.job: Job | None = None
        self.job_t0: float | None = None
        self._last_gps_s = -math.inf
        self._last_gps_alt: float | None = None
        self._last_imu_wall: float | None = None
        self._aiding: list[SensorReadings] = []  # this batch's mag/baro, fused after the tick
        self.csv = FlightCsv(config.log_dir / "flight.csv" if config.log_dir else None, clock=clock)
        self.tlog: TlogRecorder | None = None
        if config.log_dir is not None:
            self.tlog = TlogRecorder(config.log_dir / "flight.tlog", self._vehicle_now)
            link.recorder = self.tlog.write
        self.truth_available = False
        self._settle_from: float | None = None
        self._tap: deque[Message] | None = None  # a copy of every message (mission client)
        # A lat/lon waypoint file is read once the vehicle's home is known.
        self.waypoint_loader: Callable[[Home], list[Waypoint]] | None = None

    # --- time --------------------------------------------------------------------------------
    def _vehicle_now(self) -> float:
        return self.vclock.now(self.clock())

    @property
    def vehicle_time_s(self) -> float:
        latest = self.vclock.latest_s
        return latest if latest is not None else 0.0

    # --- the pump: every message, every tick, every check -----------------------------------
    def pump(self, timeout_s: float) -> None:
        messages = self.link.poll(timeout_s)
        wall = self.clock()
        # The messages are stamped at their arrival, not after they waited to be read: the
        # vehicle clock, and each setpoint's estimate age, count the wait.
        arrival = self.link.arrival_wall_s if messages else None
        # The tick runs right after the batch's last IMU sample: what follows it in the
        # batch (that cycle's GNSS fix, the true state, status) is handled after the
        # setpoint has left, still before any later prediction, so the filter sees every
        # sample in order and only the setpoint stops waiting for a fix's correction.
        last_imu = _last_imu_index(messages)
        for index, message in enumerate(messages):
            self._handle(message, wall if arrival is None else arrival)
            if self._tap is not None:
                self._tap.append(message)
            if index == last_imu:
                self._tick()
        if last_imu < 0:
            self._tick()
        if self._aiding:
            self._fuse_aiding()
        if self.supervising:
            self._supervise(wall)

    def _fuse_aiding(self) -> None:
        """The batch's magnetometer and barometer samples, after its tick: a batch's setpoint
        waits only for the IMU predictions (a burst after a stall carries a dozen samples,
        each correction 5-30 µs). GNSS stays in order (``pump``): at RTK accuracy (σ 1 cm)
        a fix fused even 4 ms late would be off by 2 cm at 5 m/s, where heading and baro
        height (σ 0.15 m) barely change within a batch."""
        loop = self.loop
        if loop is not None:
            for readings in self._aiding:
                loop.feed(readings)
        self._aiding.clear()

    def _handle(self, m: Message, wall: float) -> None:
        kind = m.get_type()
        self.status.update(m)
        if kind == "HIGHRES_IMU":
            self.vclock.observe(m.time_usec * 1e-6, wall)
            decoded = self.imu.decode(m)
            if decoded is not None and self.loop is not None:
                imu, aiding = decoded
                self.loop.feed(imu)
                if aiding is not None:
                    self._aiding.append(aiding)
                self._last_imu_wall = wall
        elif kind == "GPS_RAW_INT":
            t = m.time_usec * 1e-6
            if self.loop is not None and t > self._last_gps_s and m.fix_type >= 2:
                hint = self.loop.estimate.vel_ned_mps
                if self.config.estimator == "none" and self._last_gps_alt is not None:
                    # No filter to supply a vertical speed: difference the fixes' altitude.
                    hint = hint.copy()
                    hint[2] = -(m.alt * 1e-3 - self._last_gps_alt) / (t - self._last_gps_s)
                self._last_gps_s, self._last_gps_alt = t, m.alt * 1e-3
                self.loop.feed(SensorReadings(None, gps_fix(m, hint), None, None))
        elif kind == "HIL_STATE_QUATERNION":
            self.vclock.observe(m.time_usec * 1e-6, wall)
            self._truth_message = m  # decoded only when a tick logs it (most are not)
            self.truth_available = True
        elif kind == "HOME_POSITION" and self.loop is None and self.status.home is not None:
            self._make_loop()
        elif kind == "STATUSTEXT" and self.status.texts_received > self._texts_reported:
            self._texts_reported = self.status.texts_received
            severity, text = self.status.texts[-1]
            self.events("vehicle_text", {"severity": severity, "text": text})

    def _make_loop(self) -> None:
        home = self.status.home
        assert home is not None
        field_ned = earth_field_ned_ga(home)
        estimator: StateEstimator
        if self.config.estimator == "kf":
            # GPS_RAW_INT has no vertical velocity: it is passed the estimate's own (see
            # telemetry), a weak pseudo-measurement at 1 m/s; height comes from GNSS + baro.
            params = replace(EkfParams(), gps_vel_vertical_std_mps=1.0)
            estimator = Ekf(home, field_ned, params)
        else:
            estimator = RawMeasurements(home, field_ned)
        self.loop = ControlLoop(self.controller, estimator, self.airframe, self.config.rate_hz)

    def _tick(self) -> None:
        loop = self.loop
        if loop is None or self.streaming is None:
            return
        tick = loop.due()
        if tick is None:
            return
        if self.streaming == "idle" or self.job is None or self.job_t0 is None:
            loop._advance(tick)
            yaw = yaw_of(loop.estimate.q_frd_to_ned)
            q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
            self.link.send_attitude_target(round(loop.time_s * 1e3 if loop.time_s else 0), q, 0.0,
                                           None)  # fmt: skip
            return
        assert loop.time_s is not None
        t_job = loop.time_s - self.job_t0
        setpoint = self.job(t_job)
        out = loop.step(tick, setpoint)
        self._send(out)
        sent = self._vehicle_now()
        age = sent - out.time_s
        late = sent - tick
        self.timing.record(tick, out.time_s, sent)
        self.csv.write(out, self.job.phase(t_job), self._truth(), age, late)
        if self.supervising:
            self._check_divergence(out)

    def _truth(self) -> tuple[float, VehicleState] | None:
        m, home = self._truth_message, self.status.home
        if m is None or home is None:
            return None
        if self.truth is None or self.truth[0] != m.time_usec * 1e-6:
            self.truth = true_state(m, home)
        return self.truth

    def _send(self, out: ControlOutput) -> None:
        q = out.target.q_frd_to_ned
        rates = out.target.body_rate_frd_radps if self.config.rate_feedforward else None
        self.link.send_attitude_target(
            round(out.time_s * 1e3),  # the IMU stamp, exactly: 8.012 s is 8012 ms
            (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            out.thrust_normalised,
            None if rates is None else (float(rates[0]), float(rates[1]), float(rates[2])),
        )

    def _check_divergence(self, out: ControlOutput) -> None:
        est = out.estimate
        finite = np.isfinite(est.pos_ned_m).all() and np.isfinite(est.q_frd_to_ned).all()
        if not finite:
            raise _Failsafe("the estimate is not finite")
        if self.loop is not None and self.loop.fault:
            raise _Failsafe(self.loop.fault)
        error = float(np.linalg.norm(est.pos_ned_m - out.setpoint.pos_ned_m))
        if error > self.config.max_position_error_m:
            raise _Failsafe(
                f"divergence: the estimate is {error:.1f} m from the reference "
                f"(limit {self.config.max_position_error_m:g} m)"
            )

    def _supervise(self, wall: float) -> None:
        if self.stop.signal is not None:
            raise _Stop(self.stop.signal)
        cfg = self.config
        if self._last_imu_wall is not None:
            silent_wall = wall - self._last_imu_wall
            limit_wall = max(
                self.vclock.vehicle_to_wall_s(cfg.telemetry_timeout_s), MIN_SILENCE_WALL_S
            )
            if silent_wall > limit_wall:
                raise _Failsafe(
                    f"telemetry lost: no IMU sample for {silent_wall * self.vclock.speedup:.2f} s "
                    f"of vehicle time (limit {cfg.telemetry_timeout_s:g} s)"
                )
        loop = self.loop
        if loop is not None and loop.time_s is not None and self.vclock.latest_s is not None:
            age = self.vclock.latest_s - loop.time_s
            if age > cfg.max_estimate_age_s:
                raise _Failsafe(
                    f"stale estimate: {age * 1e3:.0f} ms behind the vehicle "
                    f"(limit {cfg.max_estimate_age_s * 1e3:.0f} ms)"
                )
        hb = self.link.heartbeat
        if self.streaming == "job" and hb is not None and hb.mode != "OFFBOARD":
            raise _VehicleTookOver(f"the vehicle left OFFBOARD (now {hb.mode})")
        if self.streaming == "job" and hb is not None and not hb.armed:
            raise _VehicleTookOver("the vehicle disarmed in flight")

    # --- waiting ------------------------------------------------------------------------------
    def wait_vehicle(self, done: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``done``; ``LinkError`` after ``timeout_s`` of vehicle time (or, if the
        vehicle's clock stops, of wall time scaled by the last speedup, plus a margin)."""
        start_v, start_w = self.vehicle_time_s, self.clock()
        while not done():
            waited_v = self.vehicle_time_s - start_v
            waited_w = self.clock() - start_w
            wall_limit = self.vclock.vehicle_to_wall_s(timeout_s) * 2 + 5.0
            if waited_v > timeout_s or waited_w > wall_limit:
                raise LinkError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.pump(0.005)

    # --- the flight ---------------------------------------------------------------------------
    def connect(self) -> None:
        hb = self.link.wait_heartbeat(self.config.connect_timeout_s, self.pump)
        self.events(
            "connected",
            {"system_id": hb.system_id, "mode": hb.mode, "armed": hb.armed,
             "url": self.config.url},
        )  # fmt: skip
        self.request_streams()

    def request_streams(self) -> None:
        refused = []
        for name, rate in self.config.streams.items():
            message_id = getattr(M, f"MAVLINK_MSG_ID_{name}", None)
            if message_id is None:
                continue
            result = self.link.set_message_interval(message_id, rate, self.pump)
            if result != M.MAV_RESULT_ACCEPTED and rate > 0:
                refused.append(name)
        missing = [n for n in refused if n in REQUIRED_STREAMS]
        if missing:
            raise VehicleUnhealthy(
                f"the vehicle refused the stream(s) the estimator needs: {', '.join(missing)}"
            )
        if refused:
            self.events("streams_refused", {"streams": refused})
        self.link.request_message(M.MAVLINK_MSG_ID_HOME_POSITION, self.pump)

    def _ready(self) -> bool:
        loop = self.loop
        if loop is None or loop.time_s is None or not self.status.sys_status_seen:
            return False
        estimator = loop.estimator
        initialised = getattr(estimator, "initialised", getattr(estimator, "aligned", True))
        if not initialised:
            self._settle_from = None
            return False
        if self._settle_from is None:
            self._settle_from = loop.time_s
        return loop.time_s - self._settle_from >= self.config.health.estimator_settle_s

    def health_problems(self) -> list[str]:
        """Every reason not to engage now (empty: healthy)."""
        limits = self.config.health
        s = self.status
        problems = []
        hb = self.link.heartbeat
        if hb is not None and hb.system_status in (M.MAV_STATE_CRITICAL, M.MAV_STATE_EMERGENCY):
            problems.append("the vehicle reports a CRITICAL/EMERGENCY system status")
        bad = s.unhealthy_sensors()
        if bad:
            problems.append(f"sensors not healthy: {', '.join(bad)}")
        if s.gps_fix_type < 3:
            problems.append(f"no 3D GNSS fix (fix type {s.gps_fix_type})")
        elif s.gps_eph_m > limits.max_eph_m:
            problems.append(
                f"GNSS horizontal accuracy {s.gps_eph_m:.2f} m is worse than the "
                f"{limits.max_eph_m:g} m allowed (health.max_eph_m)"
            )
        if 0 <= s.battery_remaining_pct < limits.min_battery_pct:
            problems.append(
                f"battery at {s.battery_remaining_pct} % is below the "
                f"{limits.min_battery_pct:g} % needed (health.min_battery_pct)"
            )
        if self.loop is None or self.loop.time_s is None:
            problems.append("no IMU telemetry from the vehicle")
        if self.config.arm:
            if hb is not None and hb.armed:
                problems.append("the vehicle is already armed")
            if not s.on_ground:
                problems.append(f"the vehicle is not on the ground ({s.landed_name})")
            if not s.prearm_ok:
                problems.append("the vehicle's pre-arm checks fail")
        return problems

    def check_health(self) -> None:
        cfg = self.config
        hb = self.link.heartbeat
        if cfg.arm and hb is not None and not hb.armed and hb.mode not in ARMABLE_MODES:
            # As MAVSDK's arm(): leave a mode that cannot arm (a stale OFFBOARD, Mission,
            # Return) for Hold, so the pre-arm bit reports the vehicle, not the mode.
            self.link.set_mode("AUTO.LOITER", self.pump)
        try:
            self.wait_vehicle(
                self._ready, cfg.health.ready_timeout_s, "telemetry and a settled estimate"
            )
        except LinkError:
            problems = self.health_problems() or [
                "the estimator never settled on the vehicle's telemetry"
            ]
            raise VehicleUnhealthy("refusing to engage: " + "; ".join(problems)) from None
        problems = self.health_problems()
        if problems:
            raise VehicleUnhealthy("refusing to engage: " + "; ".join(problems))
        if self.waypoints is None and self.waypoint_loader is not None:
            assert self.status.home is not None
            self.waypoints = self.waypoint_loader(self.status.home)
        if self.config.trajectory == "mission" and self.waypoints is None:
            self.waypoints = self.download_mission()
        self.events("healthy", {"eph_m": self.status.gps_eph_m,
                                "battery_pct": self.status.battery_remaining_pct})  # fmt: skip

    def download_mission(self) -> list[Waypoint]:
        """The vehicle's uploaded mission as a route (``mission.transfer`` over this link)."""
        from mission.transfer import TransferError, download_mission

        home = self.status.home
        assert home is not None
        adapter = _MissionLink(self)
        self._tap = adapter.queue
        try:
            items = download_mission(adapter, timeout_s=30.0)
        except TransferError as exc:
            raise ConfigError(f"cannot download the vehicle's mission: {exc}") from None
        finally:
            self._tap = None
        self.events("mission_downloaded", {"items": len(items)})
        return waypoints_from_mission(items, home)

    def engage(self) -> None:
        cfg = self.config
        assert self.loop is not None
        self.streaming = "idle"
        start = self.vehicle_time_s
        self.wait_vehicle(
            lambda: self.vehicle_time_s - start >= cfg.proof_of_life_s,
            cfg.proof_of_life_s + 5.0, "the proof-of-life stream",
        )  # fmt: skip
        self.link.set_mode("OFFBOARD", self.pump)
        self.wait_vehicle(
            lambda: self.link.heartbeat is not None and self.link.heartbeat.mode == "OFFBOARD",
            5.0, "the vehicle to report OFFBOARD",
        )  # fmt: skip
        if cfg.arm:
            self.link.arm(self.pump)
            self.wait_vehicle(
                lambda: self.link.heartbeat is not None and self.link.heartbeat.armed,
                3.0, "the vehicle to report armed",
            )  # fmt: skip
        else:
            self.events("waiting_for_arm", {})
            self.wait_vehicle(
                lambda: self.link.heartbeat is not None and self.link.heartbeat.armed,
                cfg.arm_timeout_s, "someone to arm the vehicle",
            )  # fmt: skip
        estimate = self.loop.estimate
        self.job = build_job(
            cfg.trajectory if self.waypoints is None else "route",
            [float(v) for v in estimate.pos_ned_m],
            yaw_of(estimate.q_frd_to_ned),
            cfg.job,
            self.waypoints,
        )
        self.loop.reset()
        assert self.loop.time_s is not None
        self.job_t0 = self.loop.time_s
        self.streaming = "job"
        self.supervising = True
        self.events("engaged", {"trajectory": cfg.trajectory, "controller": cfg.controller,
                                "estimator": cfg.estimator})  # fmt: skip

    def fly_job(self) -> None:
        job, t0, loop = self.job, self.job_t0, self.loop
        assert job is not None and t0 is not None and loop is not None
        last_phase = ""

        def finished() -> bool:
            nonlocal last_phase
            t = (loop.time_s or t0) - t0
            phase = job.phase(t)
            if phase != last_phase:
                self.events("phase", {"phase": phase, "job_time_s": round(t, 3)})
                last_phase = phase
            return job.finished(t)

        duration = job.pattern_start_s + (job.pattern_end_s or 3600.0) + 60.0
        self.wait_vehicle(finished, duration, "the job to finish")

    def land(self) -> None:
        """AUTO.LAND while still streaming (no gap), then stop; wait for the disarm."""
        self.supervising = False  # the mode change below is ours: not a take-over
        self.link.set_mode("AUTO.LAND", self.pump)
        self.supervising = False
        self.streaming = None
        self.timing.pause()
        self.events("landing", {})
        self.wait_disarmed()

    def wait_disarmed(self) -> None:
        self.wait_vehicle(
            lambda: self.link.heartbeat is not None and not self.link.heartbeat.armed,
            self.config.land_timeout_s, "the vehicle to land and disarm",
        )  # fmt: skip

    def handover(self, mode: str, reason: str, keep_flying: bool = False) -> None:
        """Command ``mode`` and stop streaming; reconnect first if the link is down. With
        ``keep_flying`` the controller keeps streaming until the vehicle accepts the mode
        (no gap for the vehicle to notice); otherwise the stream stops first (a failsafe:
        the companion's commands are not to be trusted)."""
        self.supervising = False
        if not keep_flying:
            self.streaming = None
        self.events("handover", {"mode": mode, "reason": reason})
        try:
            self.link.set_mode(mode, self.pump)
            return
        except CommandFailed as exc:
            self.events("handover_unacknowledged", {"mode": mode, "error": str(exc)})
        finally:
            self.streaming = None
            self.timing.pause()
        self.reconnect()
        self.link.set_mode(mode, self.pump)

    def reconnect(self) -> None:
        """Wait for the vehicle to speak again, then ask for the streams again."""
        self.events("reconnecting", {"timeout_s": self.config.reconnect_timeout_s})
        self.link.heartbeat = None
        self.link.wait_heartbeat(self.config.reconnect_timeout_s, self.pump)
        self.events("reconnected", {})
        self.request_streams()

    def close(self) -> list[Path]:
        files = []
        self.csv.close()
        if self.csv.path is not None:
            files.append(self.csv.path)
        if self.tlog is not None:
            self.tlog.close()
            self.link.recorder = None
            files.append(self.tlog.path)
        return files

    def result(self, outcome: str, reason: str) -> FlightResult:
        hb = self.link.heartbeat
        disarmed = hb is not None and not hb.armed
        return FlightResult(
            outcome=outcome, reason=reason, landed=disarmed and self.status.on_ground,
            disarmed=disarmed, setpoints_sent=self.timing.summary()["setpoints"],  # type: ignore[arg-type]
            timing=self.timing.summary(), columns=self.csv.columns() if self.csv.rows else None,
            job=self.job, truth_available=self.truth_available, texts=list(self.status.texts),
            log_files=[],
        )  # fmt: skip

    def run(self) -> FlightResult:
        """The whole flight; never raises for what the vehicle does (see ``FlightResult``)."""
        cfg = self.config
        try:
            self.connect()
            self.check_health()
        except (VehicleUnhealthy, ConfigError) as exc:
            return self._finish("refused", str(exc))
        except _Stop as exc:
            return self._finish("handover", f"{exc} before engaging: nothing to hand over")
        try:
            if self.stop.signal is not None:
                raise _Stop(self.stop.signal)
            self.engage()
            self.fly_job()
            self.land()
            return self._finish("completed", "job flown, landed")
        except _Stop as exc:
            mode = HANDOVER_MODES[cfg.on_signal]
            self._safe_handover(mode, f"{exc}", keep_flying=True, wait_landing=False)
            if cfg.on_signal == "land":
                self.events("waiting_for_disarm", {})
                try:
                    self.wait_disarmed()
                except (LinkError, _Stop):
                    pass
            return self._finish("handover", f"{exc}: handed over in {mode}")
        except _Failsafe as exc:
            mode = HANDOVER_MODES[cfg.failsafe_action]
            self._safe_handover(mode, str(exc))
            return self._finish("failsafe", f"{exc}; commanded {mode}")
        except _VehicleTookOver as exc:
            self.supervising = False
            self.streaming = None
            self.events("vehicle_took_over", {"reason": str(exc)})
            return self._finish("vehicle", str(exc))
        except (LinkError, CommandFailed) as exc:
            mode = HANDOVER_MODES[cfg.failsafe_action]
            self._safe_handover(mode, str(exc))
            return self._finish("error", f"{exc}; commanded {mode}")

    def _safe_handover(
        self, mode: str, reason: str, keep_flying: bool = False, wait_landing: bool = True
    ) -> None:
        try:
            self.handover(mode, reason, keep_flying)
            if mode == "AUTO.LAND" and wait_landing:
                self.wait_disarmed()
        except (CompanionError, _Stop) as exc:
            self.events("handover_failed", {"mode": mode, "error": str(exc)})

    def _finish(self, outcome: str, reason: str) -> FlightResult:
        self.events("finished", {"outcome": outcome, "reason": reason})
        result = self.result(outcome, reason)
        result.log_files = self.close()
        return result
