"""Simulated sensors of the vehicle: IMU, GNSS, barometer, magnetometer.

Each sensor is clocked by the simulation time it is given: ``sample(time_s, truth, ...)``
returns a sample when one is due at its rate and None otherwise; ``reset()`` starts it
afresh. Randomness comes only from the injected ``numpy.random.Generator``.
"""

from __future__ import annotations

import numpy as np

from flightstack.geodetic import (
    DEFAULT_FIELD_NED_GA,
    DEFAULT_HOME,
    Home,
    geodetic_to_ned,
    ned_to_geodetic,
)
from flightstack.measurements import BaroSample, GpsFix, ImuSample, MagSample, SensorReadings
from flightstack.state import VehicleState
from sitl.sensors.baro import (
    Baro,
    BaroNoise,
    isa_altitude_m,
    isa_pressure_pa,
    isa_temperature_k,
)
from sitl.sensors.gps import Gps, GpsNoise
from sitl.sensors.imu import Imu, ImuNoise
from sitl.sensors.mag import (
    Magnetometer,
    MagNoise,
    earth_field_ned_ga,
)
from sitl.sensors.normals import NormalStream
from sitl.sensors.sample_clock import SampleClock

__all__ = [
    "DEFAULT_FIELD_NED_GA",
    "DEFAULT_HOME",
    "Baro",
    "BaroNoise",
    "BaroSample",
    "Gps",
    "GpsFix",
    "GpsNoise",
    "Home",
    "Imu",
    "ImuNoise",
    "ImuSample",
    "MagNoise",
    "MagSample",
    "Magnetometer",
    "NormalStream",
    "SampleClock",
    "SensorReadings",
    "SensorSuite",
    "earth_field_ned_ga",
    "geodetic_to_ned",
    "isa_altitude_m",
    "isa_pressure_pa",
    "isa_temperature_k",
    "ned_to_geodetic",
]


class SensorSuite:
    """The four sensors of the vehicle, sampled together once per plant step.

    Each sensor gets its own child generator spawned from ``rng`` (in a fixed order), so
    changing one sensor's rate or noise does not change the random numbers of the others.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        home: Home = DEFAULT_HOME,
        imu_noise: ImuNoise | None = None,
        gps_noise: GpsNoise | None = None,
        baro_noise: BaroNoise | None = None,
        mag_noise: MagNoise | None = None,
        imu_rate_hz: float = 250.0,
        gps_rate_hz: float = 10.0,
        gps_delay_s: float = 0.0,
        baro_rate_hz: float = 50.0,
        mag_rate_hz: float = 100.0,
        field_ned_ga: np.ndarray | None = None,
    ) -> None:
        # The children are the sensors' own: each may draw its normals a block ahead.
        imu_rng, gps_rng, baro_rng, mag_rng = (NormalStream(r) for r in rng.spawn(4))
        self.home = home
        self.imu = Imu(imu_rng, imu_noise, imu_rate_hz)
        self.gps = Gps(gps_rng, home, gps_noise, gps_rate_hz, gps_delay_s)
        self.baro = Baro(baro_rng, home, baro_rate_hz, baro_noise)
        self.mag = Magnetometer(mag_rng, field_ned_ga, mag_rate_hz, mag_noise, home)

    def reset(self) -> None:
        for sensor in (self.imu, self.gps, self.baro, self.mag):
            sensor.reset()

    def sample(
        self, time_s: float, truth: VehicleState, specific_force_frd_mps2: np.ndarray
    ) -> SensorReadings:
        """Offer the truth at ``time_s`` to every sensor and collect what is due."""
        return SensorReadings(
            imu=self.imu.sample(time_s, truth, specific_force_frd_mps2),
            gps=self.gps.sample(time_s, truth),
            baro=self.baro.sample(time_s, truth),
            mag=self.mag.sample(time_s, truth),
        )

    def sample_cycle(
        self, time_s: float, truth: VehicleState, imu_sums: np.ndarray, imu_count: int
    ) -> SensorReadings:
        """As ``sample``, when the plant ran ``imu_count`` steps since the last call: the IMU
        averages their summed specific force and rate (``imu_sums``, 6), the others sample
        ``truth``."""
        self.imu.offer(imu_sums, imu_count)
        return SensorReadings(self.imu.read(time_s), *self.sample_aiding(time_s, truth))

    def sample_aiding(
        self, time_s: float, truth: VehicleState
    ) -> tuple[GpsFix | None, BaroSample | None, MagSample | None]:
        """The GNSS, barometer and magnetometer samples due at ``time_s`` (None if not)."""
        return (
            self.gps.sample(time_s, truth),
            self.baro.sample(time_s, truth),
            self.mag.sample(time_s, truth),
        )
