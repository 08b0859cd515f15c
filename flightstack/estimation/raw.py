"""The "no Kalman filter" estimator: the state read straight off the latest samples.

This is the thesis's "ASMC without KF" input (Table 4.2, left column): position and velocity
from the latest GNSS fix, attitude from the accelerometer's gravity direction and the
magnetometer (TRIAD), body rates from the raw gyro. Nothing is filtered or predicted.

Note that a multirotor's accelerometer measures the specific force along the thrust axis, so
the accelerometer "tilt" is the tilt of the body only at rest or in unaccelerated flight;
in a turn it reads level. That is a property of the raw input, not a bug here.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.frames import quat_from_dcm
from flightstack.geodetic import DEFAULT_FIELD_NED_GA, DEFAULT_HOME, Home, geodetic_to_ned
from flightstack.measurements import GpsFix, ImuSample, MagSample, SensorReadings
from flightstack.state import VehicleState

#: The earth field near DEFAULT_HOME (WMM-2025, epoch 2026.0), Gauss, NED. The same value as

_DOWN_NED = np.array([0.0, 0.0, 1.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~10 µs per call on 3-vectors; this runs at the IMU rate.
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def finite_array(values: np.ndarray, size: int) -> np.ndarray | None:
    """``values`` as a float array of ``size`` finite entries, or None if it is not one."""
    try:
        v = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return None
    if v.shape != (size,) or not np.isfinite(v).all():
        return None
    return v


def finite_gps(fix: GpsFix) -> bool:
    """True if every number of ``fix`` is finite and lat/lon are in range."""
    scalars = (fix.time_s, fix.lat_deg, fix.lon_deg, fix.alt_m, fix.eph_m, fix.epv_m)
    if not all(isinstance(s, int | float) and math.isfinite(s) for s in scalars):
        return False
    if not (-90.0 <= fix.lat_deg <= 90.0 and -180.0 <= fix.lon_deg <= 180.0):
        return False
    return finite_array(fix.vel_ned_mps, 3) is not None


def triad_attitude(
    accel_frd_mps2: np.ndarray, mag_frd_ga: np.ndarray | None, field_ned_ga: np.ndarray
) -> np.ndarray | None:
    """``q_frd_to_ned`` from gravity and the magnetic field by TRIAD (Black 1964).

    Gravity is the primary vector (the accelerometer reads ``-g`` along body down at rest,
    so body down is ``-f / |f|``), the field only fixes the heading. Without a mag sample
    the heading is zero. Returns None if the vectors are degenerate (free fall, field along
    gravity).
    """
    accel = np.asarray(accel_frd_mps2, dtype=float)
    f_norm = math.sqrt(float(accel @ accel))
    if not f_norm > 1e-6:
        return None
    down_b = -accel / f_norm
    if mag_frd_ga is None:
        # No field yet: the heading of the body's x axis projected on the horizontal is 0.
        mag_b, field_w = np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
        mag_b = mag_b - (mag_b @ down_b) * down_b
        field_w = field_w - (field_w @ _DOWN_NED) * _DOWN_NED
    else:
        mag_b, field_w = np.asarray(mag_frd_ga, dtype=float), field_ned_ga
    east_b = _cross(down_b, mag_b)
    east_w = _cross(_DOWN_NED, field_w)
    nb, nw = math.sqrt(float(east_b @ east_b)), math.sqrt(float(east_w @ east_w))
    if not (nb > 1e-9 and nw > 1e-9):
        return None
    east_b, east_w = east_b / nb, east_w / nw
    triad_b = np.column_stack((down_b, east_b, _cross(down_b, east_b)))
    triad_w = np.column_stack((_DOWN_NED, east_w, _cross(_DOWN_NED, east_w)))
    # R maps body triad onto world triad: R @ triad_b = triad_w.
    return quat_from_dcm(triad_w @ triad_b.T)


class RawMeasurements:
    """StateEstimator with no filter: the state from the latest samples (thesis "without KF").

    Non-finite samples, and samples older than the last one accepted from the same sensor,
    are skipped (counted in ``rejected``); the state keeps its previous value.
    """

    def __init__(
        self, home: Home = DEFAULT_HOME, field_ned_ga: np.ndarray = DEFAULT_FIELD_NED_GA
    ) -> None:
        self.home = home
        field = finite_array(field_ned_ga, 3)
        if field is None or not np.linalg.norm(field[:2]) > 0.0:
            raise ValueError(f"field_ned_ga must be a finite 3-vector, got {field_ned_ga!r}")
        self.field_ned_ga = field.copy()
        self.reset()

    def reset(self) -> None:
        self._state = VehicleState()
        self._accel: np.ndarray | None = None
        self._mag: np.ndarray | None = None
        self._last_time = {"imu": -math.inf, "gps": -math.inf, "mag": -math.inf}
        self.rejected = {"imu": 0, "gps": 0, "mag": 0}
        self.time_s: float | None = None

    @property
    def state(self) -> VehicleState:
        return self._state.copy()

    @property
    def last_imu_time_s(self) -> float | None:
        """Time of the last IMU sample accepted, or None before the first."""
        t = self._last_time["imu"]
        return t if math.isfinite(t) else None

    @property
    def has_attitude(self) -> bool:
        """True once an accelerometer sample has given an attitude."""
        return self._accel is not None

    def _fresh(self, name: str, time_s: float) -> bool:
        if not (isinstance(time_s, int | float) and math.isfinite(time_s)):
            self.rejected[name] += 1
            return False
        if time_s < self._last_time[name]:  # out of order: a newer sample is already in use
            self.rejected[name] += 1
            return False
        return True

    def _take_imu(self, imu: ImuSample) -> bool:
        accel, gyro = finite_array(imu.accel_frd_mps2, 3), finite_array(imu.gyro_frd_radps, 3)
        if not self._fresh("imu", imu.time_s):
            return False
        if accel is None or gyro is None:
            self.rejected["imu"] += 1
            return False
        self._last_time["imu"] = imu.time_s
        self._accel = accel
        self._state.omega_frd_radps = gyro.copy()
        return True

    def _take_mag(self, mag: MagSample) -> bool:
        field = finite_array(mag.field_frd_ga, 3)
        if not self._fresh("mag", mag.time_s):
            return False
        if field is None:
            self.rejected["mag"] += 1
            return False
        self._last_time["mag"] = mag.time_s
        self._mag = field
        return True

    def _take_gps(self, fix: GpsFix) -> None:
        if not self._fresh("gps", fix.time_s):
            return
        if not finite_gps(fix):
            self.rejected["gps"] += 1
            return
        self._last_time["gps"] = fix.time_s
        self._state.pos_ned_m = geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, self.home)
        self._state.vel_ned_mps = np.asarray(fix.vel_ned_mps, dtype=float).copy()

    def update(self, readings: SensorReadings) -> None:
        """Take whatever samples are due; the barometer is not used (GNSS gives altitude)."""
        attitude_inputs_changed = False
        if readings.imu is not None:
            attitude_inputs_changed |= self._take_imu(readings.imu)
        if readings.mag is not None:
            attitude_inputs_changed |= self._take_mag(readings.mag)
        if readings.gps is not None:
            self._take_gps(readings.gps)
        if attitude_inputs_changed and self._accel is not None:
            q = triad_attitude(self._accel, self._mag, self.field_ned_ga)
            if q is not None:
                self._state.q_frd_to_ned = q
        times = [t for t in self._last_time.values() if math.isfinite(t)]
        if times:
            self.time_s = max(times)
