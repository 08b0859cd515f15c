"""The vehicle's usual sensing step compiled whole: the IMU reading and the EKF's prediction
with it, in one call.

Most control cycles bring an IMU sample and nothing else, and the filter predicts with it
at once. Made by ``Imu.read`` and taken by ``Ekf.update``, the sample costs two compiled
calls and a dozen Python steps between them (the sample's checks, ``SensorReadings``,
``Autopilot.sense``); ``read_and_predict`` does the IMU's arithmetic (``_both_readings``)
and the prediction (``_imu_step``) in one, the same operations in the same order, so the
flight is bit for bit the one the two calls fly. ``Simulator._sense`` calls it when the IMU
and the filter are on their usual paths (``Imu.compiled``, ``Ekf.usual_prediction``).
"""

from __future__ import annotations

import math

from numba import njit

from flightstack.estimation.ekf import _imu_step
from sitl.sensors.imu import _both_readings


@njit(cache=True)
def read_and_predict(imu_buffer, count, dt_s, normals, accel, gyro, filter_buffer, prev_accel,
                     prev_gyro, dt_total):  # type: ignore[no-untyped-def]  # fmt: skip
    """The IMU reading (``_both_readings`` on ``imu_buffer``: ``count`` steps, ``dt_s``
    since the last, ``normals``) into ``accel`` and ``gyro``; if it is finite, the EKF's
    prediction with it (``_imu_step`` on ``filter_buffer``, over ``dt_total`` from the
    previous sample) and True; False with the filter untouched otherwise (the EKF's own
    checks then take the sample)."""
    _both_readings(imu_buffer, count, dt_s, normals, gyro, accel)
    # Finite as the EKF's ``_finite3`` decides it: each vector's sum.
    if not (
        math.isfinite(accel[0] + accel[1] + accel[2]) and math.isfinite(gyro[0] + gyro[1] + gyro[2])
    ):
        return False
    _imu_step(filter_buffer, gyro, accel, prev_gyro, prev_accel, dt_total)
    return True
