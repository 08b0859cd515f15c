"""State estimators: what the controllers see of the vehicle, from its sensor readings.

Every estimator is a ``StateEstimator``: ``update(readings)`` once per plant step with the
samples that were due (any may be None), ``state`` the estimate now, ``reset()``.

* ``Ekf`` — the error-state EKF the product flies with (strapdown IMU prediction, GNSS,
  baro, magnetometer aiding).
* ``ChannelKalman`` — the thesis's per-channel attitude Kalman filters (eqs. 3.36/3.39/3.42,
  4.59) on the raw measurements: the "with KF" configuration of Table 4.2.
* ``RawMeasurements`` — no filter: the "without KF" configuration.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from flightstack.estimation.channel_kf import (
    THESIS_Q,
    THESIS_R,
    ChannelKalman,
    channel_filter,
    channel_model,
    discretise_zoh,
)
from flightstack.estimation.ekf import ERROR_STATE_NAMES, Ekf, EkfParams
from flightstack.estimation.raw import RawMeasurements, triad_attitude
from flightstack.measurements import SensorReadings
from flightstack.state import VehicleState


@runtime_checkable
class StateEstimator(Protocol):
    def update(self, readings: SensorReadings) -> None:
        """Take the samples due at one plant step (any may be None)."""
        ...

    @property
    def state(self) -> VehicleState:
        """The estimate now."""
        ...

    def reset(self) -> None: ...


__all__ = [
    "ERROR_STATE_NAMES",
    "THESIS_Q",
    "THESIS_R",
    "ChannelKalman",
    "Ekf",
    "EkfParams",
    "RawMeasurements",
    "StateEstimator",
    "channel_filter",
    "channel_model",
    "discretise_zoh",
    "triad_attitude",
]
