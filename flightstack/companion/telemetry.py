"""The vehicle's telemetry decoded into flightstack's measurement and state types.

Choice of inputs (issue #5). The companion's own estimator runs on the vehicle's raw
sensors, as the in-process runs do, so the same filter sees the same kind of data:

- HIGHRES_IMU (requested at the IMU rate, 250 Hz): accelerometer and gyro (FRD), plus the
  magnetometer and barometer it carries. The vehicle sets every ``fields_updated`` bit on
  every message, so a magnetometer or barometer sample counts as new when its value changes
  (a real sample never repeats bit for bit: noise), stamped with the IMU time.
- GPS_RAW_INT: the fix, with ``h_acc``/``v_acc`` (mm) as eph/epv. It carries ground speed
  and course but no vertical velocity: ``gps_fix`` takes the vertical velocity (and, below
  0.2 m/s where the course is unknown, the direction) from a hint: the estimate itself,
  which the companion's filter then weights as a weak pseudo-measurement, or, with no
  filter, the difference of successive fixes' altitudes (``supervisor``).
- HIL_STATE_QUATERNION: the TRUE state the simulator streams, for evaluation only (never fed
  to the controller).
- HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION, STATUSTEXT: the vehicle's state.

Every time is the vehicle's (``time_usec`` / ``time_boot_ms``), in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.geodetic import Home, geodetic_to_ned
from flightstack.measurements import BaroSample, GpsFix, ImuSample, MagSample, SensorReadings
from flightstack.state import VehicleState

M = mavlink2

COURSE_UNKNOWN = 65535
# SYS_STATUS sensor bits the pre-engage check needs (MAV_SYS_STATUS_SENSOR).
REQUIRED_SENSORS = {
    "gyro": M.MAV_SYS_STATUS_SENSOR_3D_GYRO,
    "accelerometer": M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
    "magnetometer": M.MAV_SYS_STATUS_SENSOR_3D_MAG,
    "barometer": M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
    "GPS": M.MAV_SYS_STATUS_SENSOR_GPS,
}
PREARM_CHECK_BIT = 0x10000000
LANDED_STATES = {0: "undefined", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}


def imu_sample(m: Any) -> ImuSample:
    return ImuSample(
        m.time_usec * 1e-6,
        np.array([m.xacc, m.yacc, m.zacc], dtype=float),
        np.array([m.xgyro, m.ygyro, m.zgyro], dtype=float),
    )


@dataclass
class ImuDecoder:
    """HIGHRES_IMU → the IMU sample, and the mag/baro samples when their values changed, as
    two ``SensorReadings``: the caller fuses the aiding ones after the tick (``supervisor``)."""

    _last_mag: tuple[float, float, float] | None = None
    _last_baro: tuple[float, float] | None = None
    _last_time_s: float = -math.inf

    def decode(self, m: Any) -> tuple[SensorReadings, SensorReadings | None] | None:
        """(IMU, mag/baro or None); None for a repeated or out-of-order sample."""
        time_s = m.time_usec * 1e-6
        if not time_s > self._last_time_s:
            return None
        self._last_time_s = time_s
        mag_values = (float(m.xmag), float(m.ymag), float(m.zmag))
        mag = None
        if mag_values != self._last_mag and any(mag_values):
            self._last_mag = mag_values
            mag = MagSample(time_s, np.array(mag_values))
        baro_values = (float(m.abs_pressure), float(m.pressure_alt))
        baro = None
        if baro_values != self._last_baro and m.abs_pressure > 0:
            self._last_baro = baro_values
            baro = BaroSample(time_s, m.abs_pressure * 100.0, float(m.temperature), m.pressure_alt)
        aiding = None if baro is None and mag is None else SensorReadings(None, None, baro, mag)
        return SensorReadings(imu_sample(m), None, None, None), aiding


def gps_fix(m: Any, vel_hint_ned_mps: np.ndarray) -> GpsFix:
    """GPS_RAW_INT → ``GpsFix``; vertical velocity (and the direction when the course is
    unknown) from ``vel_hint_ned_mps`` (see the module docstring)."""
    speed = m.vel * 0.01 if m.vel != 65535 else 0.0
    hint = np.asarray(vel_hint_ned_mps, dtype=float)
    if m.cog != COURSE_UNKNOWN:
        course = math.radians(m.cog * 0.01)
        vn, ve = speed * math.cos(course), speed * math.sin(course)
    else:
        h = math.hypot(hint[0], hint[1])
        scale = speed / h if h > 1e-6 else 0.0
        vn, ve = hint[0] * scale, hint[1] * scale
    h_acc = getattr(m, "h_acc", 0)
    v_acc = getattr(m, "v_acc", 0)
    eph = h_acc * 1e-3 if h_acc > 0 else m.eph * 0.01
    epv = v_acc * 1e-3 if v_acc > 0 else m.epv * 0.01
    return GpsFix(
        m.time_usec * 1e-6, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,
        np.array([vn, ve, float(hint[2])]), eph, epv, int(m.fix_type),
        int(m.satellites_visible),
    )  # fmt: skip


def home_of(m: Any) -> Home:
    """HOME_POSITION → ``Home`` (lat/lon 1e7 deg, altitude mm AMSL)."""
    return Home(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)


def true_state(m: Any, home: Home) -> tuple[float, VehicleState]:
    """HIL_STATE_QUATERNION → (time_s, the true state in the local NED frame of ``home``)."""
    pos = geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, home)
    vel = np.array([m.vx, m.vy, m.vz], dtype=float) * 0.01
    q = np.array(m.attitude_quaternion, dtype=float)
    omega = np.array([m.rollspeed, m.pitchspeed, m.yawspeed], dtype=float)
    return m.time_usec * 1e-6, VehicleState(pos, vel, q, omega)


@dataclass
class StatustextJoiner:
    """Whole texts from STATUSTEXT chunks (MAVLink: id 0 is a text of its own; chunks of one
    id, chunk_seq from 0, end at the first that holds a NUL or is short of 50 bytes)."""

    _pending: dict[int, list[bytes]] = field(default_factory=dict)

    def add(self, m: Any) -> str | None:
        raw = m.text.encode("utf-8") if isinstance(m.text, str) else bytes(m.text)
        chunk_id = getattr(m, "id", 0)
        if chunk_id == 0:
            return raw.split(b"\x00", 1)[0].decode("utf-8", "replace")
        chunks = self._pending.setdefault(chunk_id, [])
        if getattr(m, "chunk_seq", 0) == 0:
            chunks.clear()  # a new text under a reused id
        chunks.append(raw)
        if b"\x00" in raw or len(raw) < 50:
            del self._pending[chunk_id]
            return b"".join(chunks).split(b"\x00", 1)[0].decode("utf-8", "replace")
        return None


@dataclass
class VehicleStatus:
    """What the vehicle says about itself, kept current from its messages."""

    home: Home | None = None
    landed_state: int = 0
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    sys_status_seen: bool = False
    battery_remaining_pct: int = -1
    gps_fix_type: int = 0
    gps_eph_m: float = math.inf
    gps_satellites: int = 0
    local_position_seen: bool = False
    texts: list[tuple[int, str]] = field(default_factory=list)  # (severity, text), last 50
    texts_received: int = 0
    _statustext: StatustextJoiner = field(default_factory=StatustextJoiner)

    def update(self, m: Any) -> None:
        kind = m.get_type()
        if kind == "SYS_STATUS":
            self.sys_status_seen = True
            self.sensors_present = m.onboard_control_sensors_present
            self.sensors_enabled = m.onboard_control_sensors_enabled
            self.sensors_health = m.onboard_control_sensors_health
            self.battery_remaining_pct = m.battery_remaining
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif kind == "HOME_POSITION":
            self.home = home_of(m)
        elif kind == "GPS_RAW_INT":
            self.gps_fix_type = m.fix_type
            self.gps_satellites = m.satellites_visible
            h_acc = getattr(m, "h_acc", 0)
            self.gps_eph_m = h_acc * 1e-3 if h_acc > 0 else m.eph * 0.01
        elif kind == "LOCAL_POSITION_NED":
            self.local_position_seen = True
        elif kind == "STATUSTEXT":
            text = self._statustext.add(m)
            if text is not None:
                self.texts.append((int(m.severity), text))
                del self.texts[:-50]
                self.texts_received += 1

    def unhealthy_sensors(self) -> list[str]:
        """Required sensors not both present and healthy (MAVSDK ``process_sys_status``)."""
        return [
            name
            for name, bit in REQUIRED_SENSORS.items()
            if not (self.sensors_present & bit and self.sensors_health & bit)
        ]

    @property
    def prearm_ok(self) -> bool:
        return bool(self.sensors_health & PREARM_CHECK_BIT)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND

    @property
    def landed_name(self) -> str:
        return LANDED_STATES.get(self.landed_state, str(self.landed_state))
