"""GNSS receiver: position and velocity fixes with correlated and white error, and latency.

Error model per axis (N, E, D): a first-order Gauss–Markov term (the slowly wandering
error from multipath, atmosphere and orbit/clock errors; the Gazebo GPS plugin models it as
a leaky random walk with a 60 s correlation time) plus white noise per fix. Unlike the
plugin, the Gauss–Markov term starts from its stationary distribution, so the error
statistics are the same from the first fix as after an hour, and it is parametrised by its
stationary standard deviation rather than a random-walk density, so the presets say
directly how large the error is.

Latency: a fix produced at time t reports the truth of t − ``delay_s`` (linearly
interpolated between the truths the receiver has been shown; PX4's EKF2 assumes 110 ms,
EKF2_GPS_DELAY, and Gazebo's plugin delays by 120 ms). Until ``delay_s`` of history
exists, the oldest truth is reported.

``eph_m``/``epv_m`` are the receiver's 1σ accuracy per horizontal axis and vertically, in
metres (u-blox hAcc/vAcc, what PX4 publishes as eph/epv and EKF2 uses as the position
noise). A MAVLink codec scales them for GPS_RAW_INT (eph/epv in cm, h_acc/v_acc in mm).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from flightstack.checks import require_non_negative, require_positive, require_vector3
from flightstack.geodetic import DEFAULT_HOME, Home, ned_to_geodetic
from flightstack.measurements import GpsFix
from flightstack.state import VehicleState
from sitl.sensors.normals import NormalStream
from sitl.sensors.sample_clock import SampleClock

#: GPS_FIX_TYPE values from MAVLink common.xml.
FIX_TYPE_3D = 3
FIX_TYPE_RTK_FIXED = 6


@dataclass(frozen=True)
class GpsNoise:
    """GNSS error parameters (1σ per axis, metres and m/s).

    Horizontal and vertical position error = Gauss–Markov (``*_markov_std_m``, time constant
    ``markov_time_constant_s``) + white (``*_white_std_m``). The total 1σ per axis is
    ``sqrt(white² + markov²)``, reported as ``eph_m``/``epv_m``.
    """

    horizontal_white_std_m: float
    horizontal_markov_std_m: float
    vertical_white_std_m: float
    vertical_markov_std_m: float
    markov_time_constant_s: float
    velocity_std_mps: float
    vertical_velocity_std_mps: float
    fix_type: int
    satellites_visible: int

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "markov_time_constant_s":
                require_positive(f.name, value)
            elif f.name in ("fix_type", "satellites_visible"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ValueError(f"{f.name} must be a non-negative int, got {value!r}")
            else:
                require_non_negative(f.name, value)

    @property
    def horizontal_std_m(self) -> float:
        return math.hypot(self.horizontal_white_std_m, self.horizontal_markov_std_m)

    @property
    def vertical_std_m(self) -> float:
        return math.hypot(self.vertical_white_std_m, self.vertical_markov_std_m)

    @classmethod
    def rtk(cls) -> GpsNoise:
        """RTK fixed (u-blox F9P class: 1 cm + 1 ppm CEP): 2 cm horizontal, 3.5 cm vertical."""
        return cls(
            horizontal_white_std_m=0.012,
            horizontal_markov_std_m=0.016,  # hypot → 0.020 m
            vertical_white_std_m=0.021,
            vertical_markov_std_m=0.028,  # hypot → 0.035 m
            markov_time_constant_s=20.0,  # multipath on a moving rover decorrelates in ~10 s
            velocity_std_mps=0.02,
            vertical_velocity_std_mps=0.03,
            fix_type=FIX_TYPE_RTK_FIXED,
            satellites_visible=20,
        )

    @classmethod
    def standard(cls) -> GpsNoise:
        """Single-point 3D fix with SBAS-class accuracy: 0.5 m horizontal, 1 m vertical.

        0.5 m is EKF2's default GNSS position noise (EKF2_GPS_P_NOISE); 60 s is the Gazebo
        GPS plugin's correlation time.
        """
        return cls(
            horizontal_white_std_m=0.3,
            horizontal_markov_std_m=0.4,  # hypot → 0.5 m
            vertical_white_std_m=0.6,
            vertical_markov_std_m=0.8,  # hypot → 1.0 m
            markov_time_constant_s=60.0,
            velocity_std_mps=0.1,
            vertical_velocity_std_mps=0.15,
            fix_type=FIX_TYPE_3D,
            satellites_visible=10,  # what the Gazebo GPS plugin reports
        )

    @classmethod
    def ideal(cls) -> GpsNoise:
        """No error: the fix is the (delayed) truth."""
        return cls(0.0, 0.0, 0.0, 0.0, 60.0, 0.0, 0.0, FIX_TYPE_RTK_FIXED, 20)


class Gps:
    """GNSS receiver producing fixes at ``rate_hz`` (5–10 Hz is typical; PX4 Gazebo uses 5)."""

    def __init__(
        self,
        rng: np.random.Generator | NormalStream,
        home: Home = DEFAULT_HOME,
        noise: GpsNoise | None = None,
        rate_hz: float = 10.0,
        delay_s: float = 0.0,
    ) -> None:
        self._rng = rng
        self.home = home
        self.noise = noise if noise is not None else GpsNoise.standard()
        self._clock = SampleClock(rate_hz)
        self.rate_hz = self._clock.rate_hz
        self.delay_s = require_non_negative("delay_s", delay_s)
        n = self.noise
        self._markov_std = np.array(
            [n.horizontal_markov_std_m, n.horizontal_markov_std_m, n.vertical_markov_std_m]
        )
        self._white_std = np.array(
            [n.horizontal_white_std_m, n.horizontal_white_std_m, n.vertical_white_std_m]
        )
        self._vel_std = np.array(
            [n.velocity_std_mps, n.velocity_std_mps, n.vertical_velocity_std_mps]
        )
        self.reset()

    def reset(self) -> None:
        self._clock.reset()
        self._markov_ned_m: np.ndarray | None = None
        # (time_s, pos_ned_m, vel_ned_mps) of past truths, oldest first, for the latency.
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    @property
    def markov_error_ned_m(self) -> np.ndarray:
        """Current correlated position error (zeros before the first fix), for tests/logs."""
        return np.zeros(3) if self._markov_ned_m is None else self._markov_ned_m.copy()

    def _remember(self, time_s: float, pos: np.ndarray, vel: np.ndarray) -> None:
        if self._history and time_s == self._history[-1][0]:
            self._history[-1] = (time_s, pos, vel)
        else:
            self._history.append((time_s, pos, vel))
        # Keep one entry at or before t − delay (to interpolate from), drop older ones.
        horizon = time_s - self.delay_s
        while len(self._history) >= 2 and self._history[1][0] <= horizon:
            self._history.popleft()

    def _delayed_truth(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        target = time_s - self.delay_s
        t0, p0, v0 = self._history[0]
        if target <= t0 or len(self._history) == 1:
            return p0, v0
        for t1, p1, v1 in self._history:
            if t1 >= target:
                w = (target - t0) / (t1 - t0)
                return p0 + w * (p1 - p0), v0 + w * (v1 - v0)
            t0, p0, v0 = t1, p1, v1
        return p0, v0  # unreachable: the newest entry is at time_s >= target

    def sample(self, time_s: float, truth: VehicleState) -> GpsFix | None:
        """Fix at ``time_s`` if one is due, else None. Call it every plant step, so the
        receiver sees the truth history it needs for the latency."""
        if self.delay_s == 0.0:  # no latency: no history, the truth of now when a fix is due
            dt = self._clock.tick(time_s)  # validates time_s and its monotonicity
            if dt is None:
                return None
            pos_d = require_vector3("truth.pos_ned_m", truth.pos_ned_m).copy()
            vel_d = require_vector3("truth.vel_ned_mps", truth.vel_ned_mps).copy()
        else:
            pos = require_vector3("truth.pos_ned_m", truth.pos_ned_m).copy()
            vel = require_vector3("truth.vel_ned_mps", truth.vel_ned_mps).copy()
            dt = self._clock.tick(time_s)  # validates time_s and its monotonicity
            self._remember(float(time_s), pos, vel)
            if dt is None:
                return None
            pos_d, vel_d = self._delayed_truth(float(time_s))

        tau = self.noise.markov_time_constant_s
        if self._markov_ned_m is None:
            self._markov_ned_m = self._markov_std * self._rng.standard_normal(3)
        else:
            phi = math.exp(-dt / tau)
            # Exact discretisation of a Gauss–Markov process keeping the stationary σ.
            self._markov_ned_m = phi * self._markov_ned_m + self._markov_std * math.sqrt(
                -math.expm1(-2.0 * dt / tau)
            ) * self._rng.standard_normal(3)
        white = self._white_std * self._rng.standard_normal(3)
        vel_noise = self._vel_std * self._rng.standard_normal(3)

        lat, lon, alt = ned_to_geodetic(pos_d + self._markov_ned_m + white, self.home)
        return GpsFix(
            time_s=float(time_s),
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            vel_ned_mps=vel_d + vel_noise,
            eph_m=self.noise.horizontal_std_m,
            epv_m=self.noise.vertical_std_m,
            fix_type=self.noise.fix_type,
            satellites_visible=self.noise.satellites_visible,
        )
