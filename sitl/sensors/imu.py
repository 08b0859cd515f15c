"""Six-axis IMU: accelerometer and gyroscope with white noise, bias instability, turn-on bias.

Noise model of the Gazebo IMU plugin (``rotors_gazebo_imu_plugin``, PX4 sitl_gazebo), which
follows the Kalibr IMU noise model (https://github.com/ethz-asl/kalibr/wiki/IMU-Noise-Model)
with the bias as a first-order Gauss–Markov process:

* white noise: continuous density ``σ_c`` (unit/√Hz) becomes a discrete standard deviation
  ``σ_d = σ_c / √Δt = σ_c · √rate_hz`` per sample, as for an integrating sampler over the
  nominal sample period. (RotorPy uses ``σ_c · √(f_s/2)`` instead, the band-limited
  convention; it is √2 smaller. We follow Kalibr/Gazebo so the iris numbers mean the same.)
* bias: ``b_{k+1} = φ b_k + σ_bd · n``, ``φ = exp(-Δt/τ)``,
  ``σ_bd = σ_b · √(τ/2 · (1 - exp(-2Δt/τ)))`` (exact discretisation, Maybeck 4-114, as the
  plugin does), with ``σ_b`` the bias random walk (unit/s/√Hz) and Δt the actual time since
  the previous sample. For Δt ≪ τ this is a random walk: ``std(b(t)) ≈ σ_b √t``.
* turn-on bias: a constant drawn once per run (per ``reset``) with standard deviation
  ``*_turn_on_bias_sigma``. Gazebo's iris uses 0.0087 rad/s and 0.196 m/s²; the default
  here is 0 so an IMU at rest reads -g within the white noise (use ``gazebo_iris()``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from flightstack.checks import require_non_negative, require_positive, require_vector3
from flightstack.measurements import ImuSample
from flightstack.state import VehicleState
from sitl.sensors.normals import NormalStream
from sitl.sensors.sample_clock import SampleClock


@dataclass(frozen=True)
class ImuNoise:
    """IMU noise parameters; defaults are the PX4 Gazebo-classic iris ``iris.sdf`` values.

    Densities in unit/√Hz, random walks in unit/s/√Hz (= unit·√Hz / s), times in s.
    """

    gyro_noise_density_radps_rthz: float = 1.8665e-4
    gyro_random_walk_radps2_rthz: float = 3.8785e-5
    gyro_bias_correlation_time_s: float = 1000.0
    gyro_turn_on_bias_sigma_radps: float = 0.0
    accel_noise_density_mps2_rthz: float = 1.86e-3
    accel_random_walk_mps3_rthz: float = 6.0e-3
    accel_bias_correlation_time_s: float = 300.0
    accel_turn_on_bias_sigma_mps2: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name.endswith("_correlation_time_s"):
                require_positive(f.name, getattr(self, f.name))
            else:
                require_non_negative(f.name, getattr(self, f.name))

    @classmethod
    def ideal(cls) -> ImuNoise:
        """No noise and no bias: the IMU reads the truth."""
        return cls(
            gyro_noise_density_radps_rthz=0.0,
            gyro_random_walk_radps2_rthz=0.0,
            accel_noise_density_mps2_rthz=0.0,
            accel_random_walk_mps3_rthz=0.0,
        )

    @classmethod
    def gazebo_iris(cls) -> ImuNoise:
        """All of ``iris.sdf``, including its turn-on bias (0.0087 rad/s, 0.196 m/s²)."""
        return cls(gyro_turn_on_bias_sigma_radps=0.0087, accel_turn_on_bias_sigma_mps2=0.196)


class _BiasedWhiteNoise:
    """Per-axis white noise plus Gauss–Markov bias plus turn-on bias (Gazebo IMU plugin)."""

    def __init__(
        self,
        rng: np.random.Generator | NormalStream,
        density: float,
        random_walk: float,
        tau_s: float,
        turn_on_sigma: float,
        rate_hz: float,
        state: np.ndarray | None = None,
    ) -> None:
        """``state``: the (9,) array to keep the bias, turn-on bias and constants in (views
        of it, in that order: ``_NOISE_*``), e.g. a slice of the IMU's buffer."""
        self._rng = rng
        self._sigma_white = density * math.sqrt(rate_hz)  # σ_d = σ_c / √Δt_nominal
        self._random_walk = random_walk
        self._tau_s = tau_s
        self._turn_on_sigma = turn_on_sigma
        state = np.zeros(_NOISE_SIZE) if state is None else state
        self.bias = state[_NOISE_BIAS]
        self._turn_on = state[_NOISE_TURN_ON]
        # (σ_white, random walk, τ) for the compiled path (``_one_reading``).
        self.constants = state[_NOISE_CONSTANTS]
        self.constants[:] = (self._sigma_white, random_walk, tau_s)
        self.reset()

    def reset(self) -> None:
        self.bias[:] = 0.0
        # Drawn at the first sample, not here, so reset() consumes no random numbers.
        self.turn_on_drawn = False

    def add_to(self, sums: np.ndarray, count: int, dt_s: float, out: np.ndarray) -> None:
        """``out`` = ``sums / count`` plus this sample's noise: white noise, the turn-on bias
        and the bias after ``dt_s`` (drawn from the generator in that order, as ever)."""
        rng = self._rng
        if not self.turn_on_drawn:
            self._turn_on[:] = self._turn_on_sigma * rng.standard_normal(3)
            self.turn_on_drawn = True
        phi = 1.0
        sigma_bd = 0.0
        bias_normals = _NO_DRAWS
        if dt_s > 0.0:
            phi = math.exp(-dt_s / self._tau_s)
            sigma_bd = self._random_walk * math.sqrt(
                self._tau_s / 2.0 * -math.expm1(-2.0 * dt_s / self._tau_s)
            )
            bias_normals = rng.standard_normal(3)
        white_normals = rng.standard_normal(3)
        _mean_plus_noise(sums, count, self.bias, self._turn_on, phi, sigma_bd, bias_normals,
                         self._sigma_white, white_normals, out)  # fmt: skip


_NO_DRAWS = np.empty(0)
# A ``_BiasedWhiteNoise``'s state: bias, turn-on bias, (σ_white, random walk, τ).
_NOISE_BIAS, _NOISE_TURN_ON, _NOISE_CONSTANTS = slice(0, 3), slice(3, 6), slice(6, 9)
_NOISE_SIZE = 9
# The IMU's buffer, which its compiled reading takes whole (``_both_readings``): the sums
# offered (specific force, rate), then the gyro's and the accelerometer's noise state.
_AT_SUMS, _AT_GYRO, _AT_ACCEL = 0, 6, 6 + _NOISE_SIZE
_IMU_BUFFER_SIZE = _AT_ACCEL + _NOISE_SIZE


@njit(cache=True)
def _mean_plus_noise(sums, count, bias, turn_on, phi, sigma_bd, bias_normals, sigma_white,
                     white_normals, out):  # type: ignore[no-untyped-def]  # fmt: skip
    """``_BiasedWhiteNoise.add_to``'s arithmetic, in place on ``bias`` and ``out``: the bias
    b = φ b + σ_bd n when ``bias_normals`` holds draws, then mean + (b + turn-on + σ_w n)."""
    for i in range(3):
        if bias_normals.shape[0] > 0:
            bias[i] = phi * bias[i] + sigma_bd * bias_normals[i]
        out[i] = sums[i] / count + ((bias[i] + turn_on[i]) + sigma_white * white_normals[i])


class Imu:
    """Accelerometer and gyroscope sampled at ``rate_hz`` (PX4 Gazebo IMU runs at 250 Hz)."""

    def __init__(
        self,
        rng: np.random.Generator | NormalStream,
        noise: ImuNoise | None = None,
        rate_hz: float = 250.0,
    ) -> None:
        self.noise = noise if noise is not None else ImuNoise()
        self._clock = SampleClock(rate_hz)
        self.rate_hz = self._clock.rate_hz
        n = self.noise
        #: The compiled reading's state, taken whole (``_both_readings``): the sums offered,
        #: then the gyro's and the accelerometer's noise state.
        self.buffer = np.zeros(_IMU_BUFFER_SIZE)
        # Gyro first, then accel: a fixed order keeps runs replayable from the seed.
        self._gyro = _BiasedWhiteNoise(
            rng,
            n.gyro_noise_density_radps_rthz,
            n.gyro_random_walk_radps2_rthz,
            n.gyro_bias_correlation_time_s,
            n.gyro_turn_on_bias_sigma_radps,
            self.rate_hz,
            self.buffer[_AT_GYRO:_AT_ACCEL],
        )
        self._accel = _BiasedWhiteNoise(
            rng,
            n.accel_noise_density_mps2_rthz,
            n.accel_random_walk_mps3_rthz,
            n.accel_bias_correlation_time_s,
            n.accel_turn_on_bias_sigma_mps2,
            self.rate_hz,
            self.buffer[_AT_ACCEL:],
        )
        # Specific force and rate offered since the last sample.
        self._sums = self.buffer[_AT_SUMS:_AT_GYRO]
        self._offered = 0

    @property
    def gyro_bias_frd_radps(self) -> np.ndarray:
        """Current gyro bias-instability state (excluding the turn-on bias), for tests/logs."""
        return self._gyro.bias.copy()

    @property
    def accel_bias_frd_mps2(self) -> np.ndarray:
        return self._accel.bias.copy()

    def reset(self) -> None:
        self._clock.reset()
        self._gyro.reset()
        self._accel.reset()
        self._sums[:] = 0.0
        self._offered = 0

    def sample(
        self,
        time_s: float,
        truth: VehicleState,
        specific_force_frd_mps2: np.ndarray,
    ) -> ImuSample | None:
        """Reading at ``time_s`` if one is due, else None.

        ``specific_force_frd_mps2`` is what an ideal accelerometer reads (the plant's
        non-gravitational acceleration in body axes, about (0, 0, -9.81) at rest level).
        A reading is the mean of everything offered since the previous one, as an IMU's
        delta-velocity / delta-angle integration gives it: a short impulse (a touchdown)
        between two samples is felt, not aliased away.
        """
        f_true = require_vector3("specific_force_frd_mps2", specific_force_frd_mps2)
        w_true = require_vector3("truth.omega_frd_radps", truth.omega_frd_radps)
        self._sums[:3] += f_true
        self._sums[3:] += w_true
        self._offered += 1
        return self.read(time_s)

    def offer(self, sums: np.ndarray, count: int) -> None:
        """Add ``count`` plant steps' summed specific force and body rate (6,) at once."""
        self._sums += sums
        self._offered += count

    @property
    def sums(self) -> np.ndarray:
        """The specific force and body rate (6,) summed since the last reading, for a caller
        that adds its steps into them in place (the simulator's plant) and then says how
        many with ``offered``: ``offer`` without a second array."""
        return self._sums

    def offered(self, count: int) -> None:
        """``count`` more plant steps were added into ``sums``."""
        self._offered += count

    def read(self, time_s: float) -> ImuSample | None:
        """The mean of what was offered since the last reading, if one is due at ``time_s``."""
        if self.compiled:  # the usual case: both sensors' draws in a row, one compiled call
            due = self.due(time_s)
            if due is None:
                return None
            since_s, normals, count = due
            gyro, accel = np.empty(3), np.empty(3)
            _both_readings(self.buffer, count, since_s, normals, gyro, accel)
            return ImuSample(float(time_s), accel, gyro)
        dt = self._clock.tick(time_s)
        if dt is None:
            return None
        sums = self._sums
        gyro, accel = np.empty(3), np.empty(3)
        self._gyro.add_to(sums[3:], self._offered, dt, gyro)  # gyro first: the draws' order
        self._accel.add_to(sums[:3], self._offered, dt, accel)
        sums.fill(0.0)
        self._offered = 0
        return ImuSample(float(time_s), accel, gyro)

    @property
    def compiled(self) -> bool:
        """Whether a reading runs compiled (``_both_readings`` on ``buffer``): once both
        turn-on biases are drawn, from the one generator the two sensors share."""
        g, a = self._gyro, self._accel
        return g.turn_on_drawn and a.turn_on_drawn and g._rng is a._rng

    def due(self, time_s: float) -> tuple[float, np.ndarray, int] | None:
        """For a ``compiled`` reading, by ``read`` or by a kernel that calls
        ``_both_readings`` on ``buffer`` with other work (``sitl.vehicle.sensing``): if one
        is due at ``time_s``, the time since the last, its normal draws in order and the
        number of plant steps offered, which are counted afresh from here (the kernel zeroes
        the sums); None if none is due."""
        dt = self._clock.tick(time_s)
        if dt is None:
            return None
        count, self._offered = self._offered, 0
        return dt, self._gyro._rng.standard_normal(12 if dt > 0.0 else 6), count


@njit(cache=True)
def _both_readings(buffer, count, dt_s, normals, gyro, accel):  # type: ignore[no-untyped-def]
    """``Imu.read``'s two ``add_to`` calls in one, on the IMU's buffer: its sums are
    (accel, gyro) summed over ``count`` steps, then come the gyro's and the accelerometer's
    noise state (``_NOISE_*``); ``normals`` are the draws in their order (gyro bias, gyro
    white, accel bias, accel white; no bias draws when ``dt_s`` is 0). The sums are zeroed
    after use, for the next reading."""
    sums = buffer[_AT_SUMS:_AT_GYRO]
    g = buffer[_AT_GYRO:_AT_ACCEL]
    a = buffer[_AT_ACCEL:_IMU_BUFFER_SIZE]
    gyro_bias, gyro_turn_on, gyro_constants = g[0:3], g[3:6], g[6:9]
    accel_bias, accel_turn_on, accel_constants = a[0:3], a[3:6], a[6:9]
    per = 6 if dt_s > 0.0 else 3
    _one_reading(sums[3:], count, dt_s, gyro_bias, gyro_turn_on, gyro_constants,
                 normals[:per], gyro)  # fmt: skip
    _one_reading(sums[:3], count, dt_s, accel_bias, accel_turn_on, accel_constants,
                 normals[per:], accel)  # fmt: skip
    for k in range(6):  # taken: the next reading averages what is offered from now on
        sums[k] = 0.0


@njit(cache=True)
def _one_reading(sums, count, dt_s, bias, turn_on, constants, normals, out):  # type: ignore[no-untyped-def]  # fmt: skip
    """``_BiasedWhiteNoise.add_to`` after the turn-on draw, ``normals`` its draws in order."""
    sigma_white, random_walk, tau = constants[0], constants[1], constants[2]
    phi = 1.0
    sigma_bd = 0.0
    bias_normals = normals[:0]
    white_normals = normals
    if dt_s > 0.0:
        phi = math.exp(-dt_s / tau)
        sigma_bd = random_walk * math.sqrt(tau / 2.0 * -math.expm1(-2.0 * dt_s / tau))
        bias_normals = normals[:3]
        white_normals = normals[3:]
    _mean_plus_noise(sums, count, bias, turn_on, phi, sigma_bd, bias_normals, sigma_white,
                     white_normals, out)  # fmt: skip
