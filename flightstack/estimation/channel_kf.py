"""The thesis's per-channel Kalman filters (§3.6 eqs. 3.31–3.42, §4.1 eqs. 4.1–4.2, 4.59).

Each attitude channel i = 1, 2, 3 is the quaternion vector component ``q_i`` and its rate,
``x_i = [q_i, q̇_i]`` (3.31), with the design model 3.35/3.38/3.41

    q̈_i = (0.5 U_{i+1} − C_d q̇_i) / J_i,   A = [[0, 1], [0, −C_d/J]], B = [0, 0.5/J]ᵀ,
    C = [1, 0], D = 0                                                    (3.36, 3.39, 3.42)

(the 0.5 is q̇ ≈ ω/2 near hover, 3.26–3.30). The thesis writes body axes z-up (FLU); here
``q_i`` is the vector part of ``q_frd_to_ned`` and U the FRD body torque. Going from FLU to
FRD flips the sign of both the y/z quaternion components and the y/z torques, so A and B
are unchanged. Each channel is a ``filterpy.kalman.KalmanFilter`` with Q = diag(0.01, 0.01),
R = 0.1 (4.59), the model discretised at the loop rate by an exact zero-order hold (matrix
exponential of the augmented [[A, B], [0, 0]]).

The thesis gives Q without saying whether it is the discrete covariance per step (what
Simulink's discrete Kalman Filter block takes) or a continuous density. The default reads
it as per-step, which gives the steady-state gain that reproduces the thesis's ≈60 % RMSE
reduction (Table 4.2); ``q_is_discrete=False`` discretises it as a density (Van Loan).

``ChannelKalman`` wraps three channels as a ``StateEstimator`` (the thesis's "with KF"
configuration): it filters the raw channels of ``RawMeasurements`` (q_i of the strapdown
attitude, and by default q̇_i = ½ vec(q ⊗ ω_gyro)_i with the gyro's own variance
``gyro_rate_var``, H = I) and, as the thesis filters
only the attitude (§4.1 "the Kalman filter for the attitude subsystem", 4.59 "for each
attitude channel"), passes position and velocity through from the GNSS fix unfiltered.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import van_loan_discretization
from filterpy.kalman import KalmanFilter
from scipy.linalg import expm

from flightstack.airframe import Airframe, load_airframe
from flightstack.estimation.raw import RawMeasurements, finite_array
from flightstack.frames import quat_conjugate, quat_multiply
from flightstack.geodetic import DEFAULT_FIELD_NED_GA, DEFAULT_HOME, Home
from flightstack.measurements import SensorReadings
from flightstack.state import VehicleState

#: Eq. 4.59: process and measurement noise of each attitude channel.
THESIS_Q = np.diag([0.01, 0.01])
THESIS_R = np.array([[0.1]])


def channel_model(
    inertia_kgm2: float, drag_nmspr: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of one attitude channel, eqs. 3.36/3.39/3.42."""
    if not (math.isfinite(inertia_kgm2) and inertia_kgm2 > 0.0):
        raise ValueError(f"inertia_kgm2 must be finite and > 0, got {inertia_kgm2!r}")
    if not (math.isfinite(drag_nmspr) and drag_nmspr >= 0.0):
        raise ValueError(f"drag_nmspr must be finite and >= 0, got {drag_nmspr!r}")
    a = np.array([[0.0, 1.0], [0.0, -drag_nmspr / inertia_kgm2]])
    b = np.array([[0.0], [0.5 / inertia_kgm2]])
    return a, b, np.array([[1.0, 0.0]]), np.zeros((1, 1))


def discretise_zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: ``expm([[A, B], [0, 0]] dt) = [[F, G], [0, I]]``."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    phi = expm(aug * dt_s)
    return phi[:n, :n], phi[:n, n:]


def channel_filter(
    inertia_kgm2: float,
    drag_nmspr: float,
    dt_s: float,
    q: np.ndarray = THESIS_Q,
    r: np.ndarray = THESIS_R,
    q_is_discrete: bool = True,
) -> KalmanFilter:
    """One attitude channel as a filterpy KalmanFilter (dim_x 2, dim_z 1, dim_u 1)."""
    a, b, c, _ = channel_model(inertia_kgm2, drag_nmspr)
    f, g = discretise_zoh(a, b, dt_s)
    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.F, kf.B, kf.H = f, g, c
    kf.R = np.array(r, dtype=float).reshape(1, 1)
    q = np.array(q, dtype=float)
    if q_is_discrete:
        kf.Q = q
    else:
        # Van Loan with G = √Qc (Qc diagonal, as 4.1 neglects the cross terms).
        _, kf.Q = van_loan_discretization(a, np.sqrt(q), dt_s)
    kf.P = np.diag([kf.R[0, 0], kf.R[0, 0]])
    return kf


class ChannelKalman:
    """StateEstimator: the thesis's per-channel attitude KFs on the raw measurements.

    Ticks once per IMU sample accepted by the raw estimator (the loop rate); ``dt_s`` is the
    nominal loop period the channels are discretised at, re-discretised (cached) when the
    sample interval differs from it by more than 1 %. Body rates are those of the filtered
    quaternion, ω = 2 vec(q* ⊗ q̇). By default (``fuse_gyro=True``) each channel also
    measures q̇_i from the gyro (H = I, R = diag(R, ``gyro_rate_var``)), a departure from the
    thesis's C = [1, 0]: with q_i alone (and no torque input) the rate estimate lags the
    gyro by tens of ms and the ASMC fed it diverges on helix_wind (12 m RMSE); R = 0.1 on
    the rate channel too lags as much (4 m). ``fuse_gyro=False`` is the thesis's C.
    ``set_torque`` feeds the controller's body torque as the model input U (3.32); without
    it U = 0. Bad or out-of-order samples are skipped by ``RawMeasurements``; the filters
    then do not tick.
    """

    def __init__(
        self,
        airframe: Airframe | None = None,
        dt_s: float = 0.004,
        home: Home = DEFAULT_HOME,
        field_ned_ga: np.ndarray = DEFAULT_FIELD_NED_GA,
        q: np.ndarray = THESIS_Q,
        r: np.ndarray = THESIS_R,
        q_is_discrete: bool = True,
        fuse_gyro: bool = True,
        gyro_rate_var: float = 1e-4,
    ) -> None:
        frame = airframe if airframe is not None else load_airframe("iris")
        self.inertia_kgm2 = tuple(float(j) for j in frame.inertia_kgm2)
        self.drag_nmspr = tuple(float(c) for c in frame.rotational_drag_nmspr)
        self.dt_s = float(dt_s)
        self.q = np.array(q, dtype=float)
        self.r = np.array(r, dtype=float).reshape(1, 1)
        self.q_is_discrete = q_is_discrete
        self.fuse_gyro = fuse_gyro
        if not (math.isfinite(gyro_rate_var) and gyro_rate_var > 0):
            raise ValueError(f"gyro_rate_var must be finite and > 0, got {gyro_rate_var!r}")
        self.gyro_rate_var = float(gyro_rate_var)
        self.raw = RawMeasurements(home, field_ned_ga)
        self.channels = [self._make_channel(i, self.dt_s) for i in range(3)]
        self._discretised: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {
            round(self.dt_s, 9): [(kf.F, kf.B) for kf in self.channels]
        }
        self.reset()

    def _make_channel(self, i: int, dt_s: float) -> KalmanFilter:
        return channel_filter(
            self.inertia_kgm2[i], self.drag_nmspr[i], dt_s, self.q, self.r, self.q_is_discrete
        )

    def reset(self) -> None:
        self.raw.reset()
        for i, kf in enumerate(self.channels):
            fresh = self._make_channel(i, self.dt_s)
            kf.x, kf.P = fresh.x.copy(), fresh.P.copy()
            kf.F, kf.B = fresh.F, fresh.B
        self._torque = np.zeros(3)
        self._q_filtered: np.ndarray | None = None
        self._omega = np.zeros(3)
        self._last_tick_s: float | None = None

    def set_torque(self, torque_frd_nm: np.ndarray) -> None:
        """The body torque U_2..U_4 (N m, FRD) the model is driven with from now on."""
        u = finite_array(torque_frd_nm, 3)
        if u is not None:  # a bad command is ignored: the previous input is kept
            self._torque = u

    @property
    def state(self) -> VehicleState:
        s = self.raw.state
        if self._q_filtered is not None:
            s.q_frd_to_ned = self._q_filtered.copy()
            s.omega_frd_radps = self._omega.copy()
        return s

    def _set_dt(self, dt_s: float) -> None:
        if abs(dt_s - self.dt_s) <= 0.01 * self.dt_s:
            dt_s = self.dt_s
        key = round(dt_s, 9)
        if key not in self._discretised:
            self._discretised[key] = [
                discretise_zoh(*channel_model(self.inertia_kgm2[i], self.drag_nmspr[i])[:2], dt_s)
                for i in range(3)
            ]
        for kf, (f, g) in zip(self.channels, self._discretised[key], strict=True):
            kf.F, kf.B = f, g

    def update(self, readings: SensorReadings) -> None:
        self.raw.update(readings)
        t = self.raw.last_imu_time_s
        if t is None or t == self._last_tick_s or not self.raw.has_attitude:
            return  # no new loop tick
        raw = self.raw.state
        q_meas = raw.q_frd_to_ned
        if self._q_filtered is not None and float(q_meas @ self._q_filtered) < 0.0:
            q_meas = -q_meas  # same hemisphere as the estimate: q and −q are one attitude
        # q̇ = ½ q ⊗ (0, ω) of the raw attitude and gyro, for initialisation and fuse_gyro.
        q_dot_meas = 0.5 * quat_multiply(q_meas, np.concatenate(([0.0], raw.omega_frd_radps)))
        last = self._last_tick_s
        if self._q_filtered is None or last is None:
            for i, kf in enumerate(self.channels):
                kf.x = np.array([[q_meas[i + 1]], [q_dot_meas[i + 1]]])
        else:
            self._set_dt(t - last)
            for i, kf in enumerate(self.channels):
                kf.predict(u=np.array([[self._torque[i]]]))
                if self.fuse_gyro:
                    kf.update(
                        np.array([[q_meas[i + 1]], [q_dot_meas[i + 1]]]),
                        R=np.diag([self.r[0, 0], self.gyro_rate_var]),
                        H=np.eye(2),
                    )
                else:
                    kf.update(np.array([[q_meas[i + 1]]]))
        self._last_tick_s = t
        self._q_filtered, self._omega = self._attitude_from_channels(np.sign(q_meas[0]) or 1.0)

    def _attitude_from_channels(self, w_sign: float) -> tuple[np.ndarray, np.ndarray]:
        """Unit quaternion from the filtered vector part, and ω = 2 vec(q* ⊗ q̇)."""
        v = np.array([kf.x[0, 0] for kf in self.channels])
        v_dot = np.array([kf.x[1, 0] for kf in self.channels])
        norm = float(np.linalg.norm(v))
        if norm > 1.0:
            v, norm = v / norm, 1.0
        w = w_sign * math.sqrt(max(0.0, 1.0 - norm * norm))
        q = np.concatenate(([w], v))
        # Unit norm ⇒ w ẇ + v·v̇ = 0; near w = 0 (yaw ≈ 180°) ẇ is ill-defined, take 0.
        w_dot = -float(v @ v_dot) / w if abs(w) > 1e-3 else 0.0
        omega = 2.0 * quat_multiply(quat_conjugate(q), np.concatenate(([w_dot], v_dot)))[1:]
        return q, omega
