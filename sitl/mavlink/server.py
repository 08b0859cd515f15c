"""The vehicle's MAVLink endpoint: what PX4's mavlink module does for each link.

It answers HEARTBEAT-less discovery with 1 Hz heartbeats, PING, COMMAND_LONG / COMMAND_INT
(with COMMAND_ACK from the targeted component back to the sender), REQUEST_MESSAGE and
SET_MESSAGE_INTERVAL, the parameter protocol, the mission protocol (one ``MissionServer``
per link sharing the vehicle's store), SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED,
and streams telemetry at each link's rates, every timestamp in simulation time. Events of
the commander become STATUSTEXT; the navigator's become MISSION_ITEM_REACHED and
MISSION_CURRENT. Malformed or unknown input is counted and ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.frames import yaw_of
from flightstack.reference import Setpoint
from sitl.mavlink import telemetry
from sitl.mavlink.link import Link
from sitl.mavlink.mission_protocol import MissionServer
from sitl.vehicle import navigator as nav
from sitl.vehicle.commander import CommandResult
from sitl.vehicle.params import ParamError
from sitl.vehicle.simulator import Simulator

M = mavlink2
CMD_REQUEST_MESSAGE = 512
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
AUTOPILOT_COMPONENT = 1
ITEM_REACHED_REPEATS = 3  # PX4 repeats MISSION_ITEM_REACHED so a lossy link still hears it

# SET_ATTITUDE_TARGET type_mask bits (common.xml ATTITUDE_TARGET_TYPEMASK).
IGNORE_THRUST = 0x40
IGNORE_ATTITUDE = 0x80
# SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK).
IGNORE_POSITION = 0x007
IGNORE_VELOCITY = 0x038
IGNORE_ACCELERATION = 0x1C0
IGNORE_YAW = 0x400


@dataclass
class ServerStats:
    ignored: int = 0  # messages not for us, or of a kind we do not handle
    refused_setpoints: int = 0  # non-finite or out-of-range offboard setpoints


class VehicleServer:
    def __init__(self, sim: Simulator, links: list[Link]) -> None:
        self.sim = sim
        self.links = links
        self.system_id = links[0].system_id if links else 1
        self.stats = ServerStats()
        self.missions = [MissionServer(sim.autopilot.mission, link.mav) for link in links]
        self._reached: list[tuple[int, int]] = []  # (seq, repeats left)
        self._statustext_id = 0  # the last STATUSTEXT chunk id handed out
        self.items_reached: list[int] = []  # every MISSION_ITEM_REACHED announced, in order
        self._param_queue: list[tuple[Link, int]] = []
        # Per link: the (mag, baro) sample times its last HIGHRES_IMU reported.
        self._imu_seen: list[tuple[float | None, float | None]] = [(None, None) for _ in links]

    # --- receiving --------------------------------------------------------------------------
    def poll(self) -> None:
        t = self.sim.time_s
        for link, missions in zip(self.links, self.missions, strict=True):
            missions.mav = link.mav  # the link may have rebuilt its parser after bad input
            for message, _ in link.receive():
                try:
                    if not missions.handle(message, t):
                        self._handle(link, message, t)
                except (ValueError, TypeError, OverflowError, IndexError):
                    self.stats.ignored += 1  # hostile field values: never let them stop us
            missions.tick(t)

    def _for_us(self, message: Any) -> bool:
        system = getattr(message, "target_system", 0)
        component = getattr(message, "target_component", 0)
        return system in (0, self.system_id) and component in (0, AUTOPILOT_COMPONENT)

    def _handle(self, link: Link, message: Any, t: float) -> None:
        kind = message.get_type()
        handler = {
            "PING": self._ping,
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "PARAM_REQUEST_LIST": self._param_list,
            "PARAM_REQUEST_READ": self._param_read,
            "PARAM_SET": self._param_set,
            "SET_ATTITUDE_TARGET": self._set_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._set_position_target,
        }.get(kind)
        if handler is None or not self._for_us(message):
            self.stats.ignored += 1
            return
        handler(link, message, t)

    def _ping(self, link: Link, m: Any, t: float) -> None:
        if m.target_system == 0:  # a request: answer it to the sender (mavlink_receiver.cpp)
            reply = M.MAVLink_ping_message(
                m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent()
            )
            link.send(reply)

    def _command_long(self, link: Link, m: Any, t: float) -> None:
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(link, m, m.command, params, t)

    def _command_int(self, link: Link, m: Any, t: float) -> None:
        params = (m.param1, m.param2, m.param3, m.param4, m.x * 1e-7, m.y * 1e-7, m.z)
        self._command(link, m, m.command, params, t)

    def _command(
        self, link: Link, m: Any, command: int, params: tuple[float, ...], t: float
    ) -> None:
        if command == CMD_REQUEST_MESSAGE:
            result = self._request_message(link, params[0])
        elif command == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = self._request_message(link, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        elif command == CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(link, params[0], params[1])
        else:
            result = int(self.sim.autopilot.command(command, params, t))
        ack = M.MAVLink_command_ack_message(
            command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
        )
        link.send(ack)

    def _message_by_id(self, message_id: int) -> Any | None:
        if message_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return telemetry.autopilot_version(self.system_id)
        for name, number in telemetry.MESSAGE_IDS.items():
            if number == message_id:
                return telemetry.BUILDERS[name](self.sim.snapshot())
        return None

    def _request_message(self, link: Link, message_id: float) -> int:
        if not math.isfinite(message_id):
            return int(CommandResult.DENIED)
        message = self._message_by_id(int(message_id))
        if message is None:
            return int(CommandResult.DENIED)
        link.send(message)
        return int(CommandResult.ACCEPTED)

    def _set_message_interval(self, link: Link, message_id: float, interval_us: float) -> int:
        if not (math.isfinite(message_id) and math.isfinite(interval_us)):
            return int(CommandResult.DENIED)
        names = [n for n, i in telemetry.MESSAGE_IDS.items() if i == int(message_id)]
        if not names:
            return int(CommandResult.DENIED)
        name = names[0]
        if interval_us < 0:
            link.set_interval(name, None)
        elif interval_us == 0:
            link.set_interval(name, link.default_interval(name))
        else:
            link.set_interval(name, max(interval_us * 1e-6, 1e-3))
        return int(CommandResult.ACCEPTED)

    # --- parameters -------------------------------------------------------------------------
    def _param_value(self, link: Link, name: str) -> None:
        value, kind, count, index = self.sim.autopilot.params.encoded(name)
        link.send(M.MAVLink_param_value_message(name.encode(), value, kind, count, index))

    def _param_list(self, link: Link, m: Any, t: float) -> None:
        params = self.sim.autopilot.params
        self._param_queue.extend((link, i) for i in range(params.count))

    def _param_read(self, link: Link, m: Any, t: float) -> None:
        params = self.sim.autopilot.params
        name = _param_name(m.param_id)
        spec = params.by_index(m.param_index) if m.param_index >= 0 else params.spec(name)
        if spec is not None:
            self._param_value(link, spec.name)

    def _param_set(self, link: Link, m: Any, t: float) -> None:
        params = self.sim.autopilot.params
        name = _param_name(m.param_id)
        result = params.set_from_mavlink(name, m.param_value, m.param_type)
        if result.status is ParamError.DOES_NOT_EXIST:
            return  # PX4 stays silent about unknown names
        self._param_value(link, name)  # the value held now, changed or not

    # --- offboard ---------------------------------------------------------------------------
    def _set_attitude_target(self, link: Link, m: Any, t: float) -> None:
        if m.type_mask & IGNORE_THRUST:
            self.stats.refused_setpoints += 1  # attitude without thrust: not flown
            return
        rates = np.array([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate])
        for axis in range(3):  # type_mask bits 1, 2, 4: ignore the roll, pitch, yaw rate
            if m.type_mask & (1 << axis):
                rates[axis] = 0.0
        if m.type_mask & IGNORE_ATTITUDE:
            accepted = self.sim.autopilot.offboard_rates(rates, m.thrust, t)
        else:
            accepted = self.sim.autopilot.offboard_attitude(np.array(m.q), m.thrust, rates, t)
        if not accepted:
            self.stats.refused_setpoints += 1

    def _set_position_target(self, link: Link, m: Any, t: float) -> None:
        if m.coordinate_frame != M.MAV_FRAME_LOCAL_NED or m.type_mask & IGNORE_POSITION:
            self.stats.refused_setpoints += 1  # only local-NED position setpoints are flown
            return
        estimate = self.sim.autopilot.estimate
        vel = np.zeros(3) if m.type_mask & IGNORE_VELOCITY else np.array([m.vx, m.vy, m.vz])
        acc = np.zeros(3) if m.type_mask & IGNORE_ACCELERATION else np.array([m.afx, m.afy, m.afz])
        yaw = yaw_of(estimate.q_frd_to_ned) if m.type_mask & IGNORE_YAW else m.yaw
        setpoint = Setpoint(np.array([m.x, m.y, m.z]), vel, acc, yaw_rad=yaw)
        if not self.sim.autopilot.offboard_position(setpoint, t):
            self.stats.refused_setpoints += 1

    # --- sending ----------------------------------------------------------------------------
    def publish(self) -> None:
        """Send whatever is due on each link now: streams, events, queued parameters."""
        sim = self.sim
        autopilot = sim.autopilot
        events_out = []
        for notice in autopilot.pop_events():
            # Each text its own chunk id (1..65535), used only if it needs chunks.
            self._statustext_id = self._statustext_id % 0xFFFF + 1
            events_out += telemetry.statustexts(
                int(notice.severity), notice.text, self._statustext_id
            )
        changed = False
        if autopilot.nav_events:
            for event in autopilot.nav_events:
                if isinstance(event, nav.ItemReached):
                    self._reached.append((event.seq, ITEM_REACHED_REPEATS))
                    self.items_reached.append(event.seq)
                elif isinstance(event, nav.CurrentChanged):
                    changed |= autopilot.mission.set_current(event.seq)
                elif isinstance(event, nav.MissionFinished):
                    changed = True  # mission_state turns COMPLETE: say so now, not in 1 s
            autopilot.nav_events.clear()
        if self._reached:
            events_out += [M.MAVLink_mission_item_reached_message(seq) for seq, _ in self._reached]
            self._reached = [(s, n - 1) for s, n in self._reached if n > 1]
        for missions in self.missions:
            changed |= missions.clear_changed()
        if sim.camera is not None:
            events_out += [telemetry.camera_image_captured(i) for i in sim.captured_images()]
        time_s = sim.time_s
        due = [link.due(time_s) for link in self.links]
        if self._param_queue:
            self._send_queued_params(limit=50)
        if not (events_out or changed or any(due)):
            return  # nothing to say: skip building the snapshot
        snapshot = sim.live_snapshot()
        if changed:
            events_out.append(telemetry.mission_current(snapshot))
        # A stream due on several links is packed once; only the headers differ.
        built: dict[object, tuple[telemetry.StreamSpec, telemetry.Fields, bytes] | None] = {}
        for index, (link, names) in enumerate(zip(self.links, due, strict=True)):
            for message in events_out:
                link.send(message)
            for name in names:
                key: object = name
                if name == "HIGHRES_IMU":
                    key = self._highres_imu_key(index, snapshot)
                if key not in built:
                    built[key] = self._pack_stream(name, key, snapshot)
                entry = built[key]
                if entry is not None:
                    link.send_payload(entry[0].codec, entry[1], entry[2])

    def _highres_imu_key(self, index: int, snapshot: telemetry.VehicleSnapshot) -> object:
        """Whether this link has seen the current mag and baro samples in a HIGHRES_IMU (PX4
        keeps that per link: each stream instance has its own subscriptions)."""
        mag_s = snapshot.mag.time_s if snapshot.mag is not None else None
        baro_s = snapshot.baro.time_s if snapshot.baro is not None else None
        seen_mag, seen_baro = self._imu_seen[index]
        self._imu_seen[index] = (mag_s, baro_s)
        return ("HIGHRES_IMU", mag_s != seen_mag, baro_s != seen_baro)

    @staticmethod
    def _pack_stream(
        name: str, key: object, snapshot: telemetry.VehicleSnapshot
    ) -> tuple[telemetry.StreamSpec, telemetry.Fields, bytes] | None:
        """The stream's spec, field values and payload now; None if it has nothing yet."""
        spec = telemetry.STREAMS[name]
        if isinstance(key, tuple):
            fields = telemetry.highres_imu_fields(snapshot, key[1], key[2])
        else:
            fields = spec.fields(snapshot)
        if fields is None:
            return None
        return spec, fields, spec.codec.pack(fields)

    def _send_queued_params(self, limit: int) -> None:
        params = self.sim.autopilot.params
        for link, index in self._param_queue[:limit]:
            spec = params.by_index(index)
            if spec is not None:
                self._param_value(link, spec.name)
        del self._param_queue[:limit]

    def close(self) -> None:
        for link in self.links:
            link.close()


def _param_name(raw: Any) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00", 1)[0]
