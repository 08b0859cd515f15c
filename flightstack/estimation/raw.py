"""The "no Kalman filter" estimator: each quantity straight from the sensor that measures it.

This is the reading of the thesis's "ASMC without KF" (Table 4.2, left column) implemented
here. No sensor corrects another, nothing is filtered:

- position and velocity: the latest GNSS fix (held between fixes, 10 Hz staircase);
- body rates: the raw gyro sample (bias and noise included);
- attitude: a TRIAD attitude (accelerometer gravity direction + magnetometer) taken once, at
  the first IMU sample that has a magnetometer sample with it, when the vehicle is at rest or
  hovering, then the raw gyro integrated from it (strapdown, trapezoidal rate over each IMU
  interval, no correction). Gyro bias and noise therefore make the attitude drift slowly
  (the sim's gyro bias walk: ~0.01° over a minute), and an error in the alignment (e.g. the
  accelerometer's tilt reading while wind drag accelerates the vehicle at the first
  sample) stays for the whole flight.

Why not TRIAD all the time: a multirotor's accelerometer measures the specific force, which
in accelerated flight (a turn, wind gusts) is not gravity: a TRIAD "tilt" reads nearly level
in a banked turn, and a controller fed it diverges (ASMC on helix_wind: 12 m RMSE). The
gyro is the sensor that measures rotation; TRIAD serves only where its premise holds.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.frames import quat_from_axis_angle, quat_from_dcm, quat_multiply
from flightstack.geodetic import DEFAULT_FIELD_NED_GA, DEFAULT_HOME, Home, geodetic_to_ned
from flightstack.measurements import GpsFix, ImuSample, MagSample, SensorReadings
from flightstack.state import VehicleState

_DOWN_NED = np.array([0.0, 0.0, 1.0])
_F64 = np.dtype(np.float64)
_add_reduce = np.add.reduce


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~10 µs per call on 3-vectors; this runs at the IMU rate.
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def finite_array(values: np.ndarray, size: int) -> np.ndarray | None:
    """``values`` as a float array of ``size`` finite entries, or None if it is not one."""
    if type(values) is np.ndarray and values.dtype == _F64 and values.shape == (size,):
        # The estimators call this for every sample: one sum beats asarray + isfinite.
        return values if math.isfinite(_add_reduce(values)) else None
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


def integrate_gyro(q: np.ndarray, rate_frd_radps: np.ndarray, dt_s: float) -> np.ndarray:
    """``q ⊗ Exp(ω dt)``, normalised: one strapdown step at a constant body rate."""
    angle = math.sqrt(float(rate_frd_radps @ rate_frd_radps)) * dt_s
    if angle < 1e-12:
        dq = np.array([1.0, *(0.5 * dt_s * rate_frd_radps)])
    else:
        dq = quat_from_axis_angle(rate_frd_radps, angle)
    out = quat_multiply(q, dq)
    return out / math.sqrt(float(out @ out))


class RawMeasurements:
    """StateEstimator with no filter (thesis "without KF"): see the module docstring.

    Non-finite samples, and samples older than the last one accepted from the same sensor,
    are skipped (counted in ``rejected``); the state keeps its previous value. Until the
    alignment (first IMU sample with a magnetometer sample), the attitude is the TRIAD of the
    latest accelerometer sample alone (heading 0), or level.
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
        self._gyro: np.ndarray | None = None
        self.aligned = False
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
        prev_time, prev_gyro = self._last_time["imu"], self._gyro
        self._last_time["imu"] = imu.time_s
        self._accel = accel
        self._gyro = gyro
        self._state.omega_frd_radps = gyro.copy()
        if self.aligned and prev_gyro is not None and imu.time_s > prev_time:
            # Strapdown: the mean of the two rate samples over the interval between them.
            self._state.q_frd_to_ned = integrate_gyro(
                self._state.q_frd_to_ned, 0.5 * (gyro + prev_gyro), imu.time_s - prev_time
            )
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
        if not self.aligned and attitude_inputs_changed and self._accel is not None:
            q = triad_attitude(self._accel, self._mag, self.field_ned_ga)
            if q is not None:
                self._state.q_frd_to_ned = q
                # Aligned once the heading is known too; from now on the gyro alone.
                self.aligned = self._mag is not None
        times = [t for t in self._last_time.values() if math.isfinite(t)]
        if times:
            self.time_s = max(times)
