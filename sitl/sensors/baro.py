"""Barometer: static pressure from the ISA troposphere, with white noise and slow drift.

Pressure at altitude h AMSL (ICAO Standard Atmosphere, troposphere, h < 11 km):
``p = p0 · (1 − L h / T0) ^ (g0 M / (R L))`` with p0 = 101325 Pa, T0 = 288.15 K,
L = 0.0065 K/m, g0 = 9.80665 m/s², M = 0.0289644 kg/mol, R = 8.3144598 J/(mol K);
temperature ``T = T0 − L h``. Pressure altitude is the same formula inverted, as PX4
computes it with the standard sea-level pressure (SENS_BARO_QNH 1013.25 hPa).

Noise: 1 Pa RMS white (the PX4 Gazebo barometer plugin), plus a drift modelled as a
first-order Gauss–Markov process starting at zero (thermal and weather drift of a MEMS
baro such as the MS5611: a few Pa over minutes; the plugin has a constant-rate drift that
defaults to zero). Both are in pressure, so the altitude noise grows as the air thins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from flightstack.checks import (
    require_finite,
    require_non_negative,
    require_positive,
    require_vector3,
)
from flightstack.geodetic import DEFAULT_HOME, Home
from flightstack.measurements import BaroSample
from flightstack.state import VehicleState
from sitl.sensors.normals import NormalStream
from sitl.sensors.sample_clock import SampleClock

ISA_P0_PA = 101325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_PER_M = 0.0065
ISA_G0_MPS2 = 9.80665
ISA_MOLAR_MASS_KG_PER_MOL = 0.0289644
ISA_GAS_CONSTANT_J_PER_MOL_K = 8.3144598
ISA_EXPONENT = (
    ISA_G0_MPS2 * ISA_MOLAR_MASS_KG_PER_MOL / (ISA_GAS_CONSTANT_J_PER_MOL_K * ISA_LAPSE_K_PER_M)
)  # ≈ 5.2559
ISA_TROPOPAUSE_M = 11000.0
_ISA_MIN_ALT_M = -1000.0  # below the Dead Sea shore; anything lower is a simulation fault


def _check_alt(alt_m: float) -> float:
    h = require_finite("alt_m", alt_m)
    if not _ISA_MIN_ALT_M <= h <= ISA_TROPOPAUSE_M:
        raise ValueError(
            f"alt_m must be in [{_ISA_MIN_ALT_M}, {ISA_TROPOPAUSE_M}] m (ISA troposphere), "
            f"got {alt_m!r}"
        )
    return h


def isa_temperature_k(alt_m: float) -> float:
    """ISA temperature (K) at ``alt_m`` AMSL in the troposphere."""
    return ISA_T0_K - ISA_LAPSE_K_PER_M * _check_alt(alt_m)


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure (Pa) at ``alt_m`` AMSL in the troposphere."""
    return ISA_P0_PA * (isa_temperature_k(alt_m) / ISA_T0_K) ** ISA_EXPONENT


def isa_altitude_m(pressure_pa: float) -> float:
    """Pressure altitude (m): the ISA altitude at which the pressure is ``pressure_pa``."""
    p = require_positive("pressure_pa", pressure_pa)
    return ISA_T0_K / ISA_LAPSE_K_PER_M * (1.0 - (p / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))


@dataclass(frozen=True)
class BaroNoise:
    """Barometer error: white pressure noise and a Gauss–Markov drift (Pa, s)."""

    pressure_std_pa: float = 1.0  # PX4 Gazebo barometer plugin: "1 Pa RMS noise"
    drift_std_pa: float = 5.0  # stationary 1σ of the drift, ≈ 0.45 m at 1200 m AMSL
    drift_time_constant_s: float = 600.0
    temperature_std_c: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "drift_time_constant_s":
                require_positive(f.name, getattr(self, f.name))
            else:
                require_non_negative(f.name, getattr(self, f.name))

    @classmethod
    def ideal(cls) -> BaroNoise:
        return cls(pressure_std_pa=0.0, drift_std_pa=0.0)


class Baro:
    """Barometer at ``rate_hz`` (PX4 Gazebo publishes baro at 50 Hz)."""

    def __init__(
        self,
        rng: np.random.Generator | NormalStream,
        home: Home = DEFAULT_HOME,
        rate_hz: float = 50.0,
        noise: BaroNoise | None = None,
    ) -> None:
        self._rng = rng
        self.home = home
        self.noise = noise if noise is not None else BaroNoise()
        self._clock = SampleClock(rate_hz)
        self.rate_hz = self._clock.rate_hz
        self.reset()

    def reset(self) -> None:
        self._clock.reset()
        # Drift relative to power-on, as a real baro is zeroed at boot: starts at 0.
        self.drift_pa = 0.0

    def sample(self, time_s: float, truth: VehicleState) -> BaroSample | None:
        """Reading at ``time_s`` if one is due, else None."""
        dt = self._clock.tick(time_s)
        if dt is None:
            return None  # nothing to read: the truth is checked only when it is used
        pos = require_vector3("truth.pos_ned_m", truth.pos_ned_m)
        alt_m = self.home.alt_m - float(pos[2])  # NED: down is positive
        pressure_true = isa_pressure_pa(alt_m)
        n = self.noise
        if dt > 0.0:
            phi = math.exp(-dt / n.drift_time_constant_s)
            sigma = n.drift_std_pa * math.sqrt(-math.expm1(-2.0 * dt / n.drift_time_constant_s))
            self.drift_pa = phi * self.drift_pa + sigma * float(self._rng.standard_normal())
        white, temp_noise = self._rng.standard_normal(2)
        pressure = pressure_true + n.pressure_std_pa * float(white) + self.drift_pa
        temperature_c = isa_temperature_k(alt_m) - 273.15 + n.temperature_std_c * float(temp_noise)
        return BaroSample(float(time_s), pressure, temperature_c, isa_altitude_m(pressure))
