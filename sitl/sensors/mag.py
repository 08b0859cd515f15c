"""Three-axis magnetometer: the earth field rotated into the body, plus noise and bias.

Earth field: the World Magnetic Model through ``pygeomag``. ``DEFAULT_FIELD_NED_GA`` is its
WMM-2025 value at ``DEFAULT_HOME`` (9.6°N 41.85°E, 1.2 km) for epoch 2026.0: north 36123 nT,
east 1108 nT, down 3562 nT (declination +1.76°, inclination +5.63°, total 36315 nT; near
the dip equator, hence the small vertical component).

Noise (PX4 Gazebo magnetometer plugin, ADIS16448 values): white noise density
0.4 mG/√Hz, bias as a Gauss–Markov process with random walk 6.4 µG·√Hz and correlation
time 600 s, discretised as in the IMU (σ_d = σ_c·√rate_hz; see ``sitl.sensors.imu``), plus
an optional constant hard-iron offset in body axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightstack.checks import (
    require_non_negative,
    require_positive,
    require_vector3,
)
from flightstack.frames import rotate_world_to_body
from flightstack.geodetic import DEFAULT_HOME, Home, earth_field_ned_ga
from flightstack.measurements import MagSample
from flightstack.state import VehicleState
from sitl.sensors.normals import NormalStream
from sitl.sensors.sample_clock import SampleClock


@dataclass(frozen=True)
class MagNoise:
    """Magnetometer error (Gauss): white noise density, Gauss–Markov bias, hard-iron offset."""

    noise_density_ga_rthz: float = 0.4e-3
    bias_random_walk_ga_rthz_per_s: float = 6.4e-6
    bias_correlation_time_s: float = 600.0
    hard_iron_frd_ga: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        require_non_negative("noise_density_ga_rthz", self.noise_density_ga_rthz)
        require_non_negative("bias_random_walk_ga_rthz_per_s", self.bias_random_walk_ga_rthz_per_s)
        require_positive("bias_correlation_time_s", self.bias_correlation_time_s)
        require_vector3("hard_iron_frd_ga", np.asarray(self.hard_iron_frd_ga))

    @classmethod
    def ideal(cls) -> MagNoise:
        return cls(noise_density_ga_rthz=0.0, bias_random_walk_ga_rthz_per_s=0.0)


class Magnetometer:
    """Magnetometer at ``rate_hz`` (PX4 Gazebo publishes 100 Hz).

    ``field_ned_ga`` is the earth field; None means ``earth_field_ned_ga(home)``.
    """

    def __init__(
        self,
        rng: np.random.Generator | NormalStream,
        field_ned_ga: np.ndarray | None = None,
        rate_hz: float = 100.0,
        noise: MagNoise | None = None,
        home: Home = DEFAULT_HOME,
    ) -> None:
        self._rng = rng
        self.field_ned_ga = (
            earth_field_ned_ga(home)
            if field_ned_ga is None
            else require_vector3("field_ned_ga", field_ned_ga).copy()
        )
        self.noise = noise if noise is not None else MagNoise()
        self._clock = SampleClock(rate_hz)
        self.rate_hz = self._clock.rate_hz
        self._sigma_white = self.noise.noise_density_ga_rthz * math.sqrt(self.rate_hz)
        self._hard_iron = np.asarray(self.noise.hard_iron_frd_ga, dtype=float)
        self.reset()

    def reset(self) -> None:
        self._clock.reset()
        self.bias_frd_ga = np.zeros(3)

    def sample(self, time_s: float, truth: VehicleState) -> MagSample | None:
        """Reading at ``time_s`` if one is due, else None."""
        dt = self._clock.tick(time_s)
        if dt is None:
            return None  # nothing to read: the truth is checked only when it is used
        q = np.asarray(truth.q_frd_to_ned, dtype=float)
        # One sum: finite iff every component is (a unit quaternion cannot overflow it).
        # ``tolist``: plain floats, one call for the four (the same sum as of their scalars).
        if q.shape != (4,) or not math.isfinite(sum(q.tolist())):
            raise ValueError(f"truth.q_frd_to_ned must be a finite 4-vector, got {q!r}")
        n = self.noise
        phi = 1.0
        sigma_bd = 0.0
        if dt > 0.0:
            tau = n.bias_correlation_time_s
            phi = math.exp(-dt / tau)
            sigma_bd = n.bias_random_walk_ga_rthz_per_s * math.sqrt(
                tau / 2.0 * -math.expm1(-2.0 * dt / tau)
            )
        # The bias draws (after a time step) then the white noise's, in one draw: the same
        # numbers in the same order as two.
        normals = self._rng.standard_normal(6 if dt > 0.0 else 3)
        self.bias_frd_ga = bias = self.bias_frd_ga.copy()  # a new array, as ever
        field = np.empty(3)
        _reading(q, self.field_ned_ga, bias, phi, sigma_bd, normals, self._hard_iron,
                 self._sigma_white, field)  # fmt: skip
        return MagSample(float(time_s), field)


@njit(cache=True)
def _reading(q, field_ned, bias, phi, sigma_bd, normals, hard_iron, sigma_white, out):  # type: ignore[no-untyped-def]  # fmt: skip
    """``Magnetometer.sample``'s arithmetic in one call, in place on ``bias`` and ``out``: with
    six ``normals``, first the bias b = φ b + σ_bd n on the first three; then the field rotated
    into the body plus b, the hard iron and white noise σ_w n on the last three."""
    white = normals
    if normals.shape[0] > 3:
        for i in range(3):
            bias[i] = phi * bias[i] + sigma_bd * normals[i]
        white = normals[3:]
    field = rotate_world_to_body(q, field_ned)
    for i in range(3):
        out[i] = ((field[i] + bias[i]) + hard_iron[i]) + sigma_white * white[i]
