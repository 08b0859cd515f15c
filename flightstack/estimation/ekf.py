"""Error-state (multiplicative) EKF: the full-state estimator the product flies with.

Nominal state: position NED ``p``, velocity NED ``v``, attitude ``q_frd_to_ned``, gyro bias
``b_g`` (FRD), accelerometer bias ``b_a`` (FRD) and barometer offset ``b_baro`` (m). The
filter's error state (16) is ``[δp, δv, δθ, δb_g, δb_a, δb_baro]`` with the attitude error
local to the body, ``q_true = q ⊗ Exp(δθ)`` (Solà, "Quaternion kinematics for the
error-state Kalman filter", 2017, §5 and §7: the equations cited below as Solà 5.x/7.x).

Prediction runs once per IMU sample (strapdown with specific force and gravity, Solà 5.4);
GNSS position and velocity, barometric height and magnetometer heading (or the 3-axis
field) correct it. Each measurement group is gated at 5σ per component, as PX4 EKF2's
innovation gates (EKF2_*_GATE = 5); a GNSS position rejected for ``gps_reset_timeout_s``
resets position and velocity to the fix, and a heading rejected that long resets the yaw, as
EKF2 does after its aiding timeout. What EKF2 has and this filter does not: the delayed
fusion horizon (GNSS latency is not compensated), mag bias and earth-field states, wind.

Outputs (what ``state`` reports, what the controllers fly on). Like EKF2's output predictor,
the reported position, velocity and attitude do not jump when an aiding sample corrects the
filter: each correction is stored as an offset (output minus filter; the attitude one as a
world-frame rotation vector) that decays with ``output_tau_*_s``, while the IMU propagates
filter and output alike. The correction thus reaches the output as a first-order step
response instead of a 10 Hz staircase (which the position loop's ė and Ṡ turn into attitude
target jitter). The body rates are the bias-corrected gyro, averaged over the IMU samples
since the previous read of ``state`` (one sample when read at the IMU rate) and passed
through a first-order low-pass of ``rate_filter_s`` (0 disables it).

Tuning note (``accel_bias_walk_mps3_rthz``): with a constant heading, a horizontal
accelerometer bias and a tilt error are nearly indistinguishable (both look like a constant
horizontal acceleration), and at the sim's own bias walk (6e-3) the filter drifted along that
direction to ≈1° of tilt error over a 40 s helix (bias estimate 0.2 m/s² against a true
0.02). A bias walk of 1.2e-2 (4x PX4's EKF2_ACC_B_NOISE of 3e-3) lets GNSS velocity hold
the bias estimate where it belongs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from flightstack.airframe import STANDARD_GRAVITY_MPS2
from flightstack.estimation.raw import (
    RawMeasurements,
    finite_array,
    finite_gps,
    triad_attitude,
)
from flightstack.frames import quat_conjugate, quat_from_axis_angle, quat_multiply, quat_to_dcm
from flightstack.geodetic import DEFAULT_FIELD_NED_GA, DEFAULT_HOME, Home, geodetic_to_ned
from flightstack.measurements import BaroSample, GpsFix, ImuSample, MagSample, SensorReadings
from flightstack.state import VehicleState

# Error-state layout.
P_, V_, TH, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
BB = 15
N_ERR = 16
ERROR_STATE_NAMES = (
    "pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d", "theta_x", "theta_y", "theta_z",
    "gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y",
    "accel_bias_z", "baro_bias",
)  # fmt: skip

_GRAVITY_NED = np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2])
_MAX_PREDICT_STEP_S = 0.02  # longer IMU gaps are integrated in steps (first-order F)
_FIX_TYPE_3D = 3
_BARO_H = np.zeros(N_ERR)  # the baro measures offset minus down: h = e_BB - e_pd
_BARO_H[2], _BARO_H[BB] = -1.0, 1.0

# The filter's arrays live in one float64 buffer (``Ekf._filter``) that the compiled kernels
# take whole: each array argument costs a compiled call ~0.1 µs to unbox, and the
# prediction had sixteen. Offsets of the arrays in the buffer (``_views`` names them):
_AT_POS, _AT_VEL, _AT_Q, _AT_BG, _AT_BA = 0, 3, 6, 10, 13
_AT_GYRO_SUM, _AT_RATE, _AT_TAUS, _AT_OFFSETS, _AT_Q_RATE = 16, 19, 22, 25, 34
_AT_P = _AT_Q_RATE + N_ERR
_AT_WORK = _AT_P + N_ERR * N_ERR
_FILTER_SIZE = _AT_WORK + N_ERR * N_ERR


@njit(cache=True, inline="always")
def _views(f):  # type: ignore[no-untyped-def]
    """The filter buffer's arrays, as views: position, velocity, attitude, gyro bias,
    accelerometer bias, the gyro summed since the last output, the body-rate output, the
    output time constants (pos, vel, att), the output offsets (3, 3; rows pos, vel, att),
    the process noise per second (16), the covariance P and the prediction's scratch (16, 16).
    Inlined into the kernels, so that the views a kernel leaves unused cost it little."""
    n = N_ERR
    return (
        f[_AT_POS:_AT_POS + 3], f[_AT_VEL:_AT_VEL + 3], f[_AT_Q:_AT_Q + 4],
        f[_AT_BG:_AT_BG + 3], f[_AT_BA:_AT_BA + 3], f[_AT_GYRO_SUM:_AT_GYRO_SUM + 3],
        f[_AT_RATE:_AT_RATE + 3], f[_AT_TAUS:_AT_TAUS + 3],
        f[_AT_OFFSETS:_AT_OFFSETS + 9].reshape((3, 3)), f[_AT_Q_RATE:_AT_Q_RATE + n],
        f[_AT_P:_AT_P + n * n].reshape((n, n)), f[_AT_WORK:_AT_WORK + n * n].reshape((n, n)),
    )  # fmt: skip


@njit(cache=True)
def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x, filled in place (a nested-list ``np.array`` costs ~8 temporary allocations)."""
    m = np.empty((3, 3))
    m[0, 0], m[0, 1], m[0, 2] = 0.0, -v[2], v[1]
    m[1, 0], m[1, 1], m[1, 2] = v[2], 0.0, -v[0]
    m[2, 0], m[2, 1], m[2, 2] = -v[1], v[0], 0.0
    return m


@njit(cache=True, inline="always")
def _identity_minus_skew(v: np.ndarray) -> np.ndarray:
    """I - [v]x, filled in place."""
    m = _skew(v)
    for i in range(3):
        for j in range(3):
            m[i, j] = (1.0 if i == j else 0.0) - m[i, j]
    return m


@njit(cache=True)
def _quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation vector ``rotvec`` (Solà 101)."""
    angle = math.sqrt(rotvec[0] ** 2 + rotvec[1] ** 2 + rotvec[2] ** 2)
    if angle < 1e-12:
        return np.array([1.0, 0.5 * rotvec[0], 0.5 * rotvec[1], 0.5 * rotvec[2]])
    return quat_from_axis_angle(rotvec, angle)


@njit(cache=True)
def _propagate(pos, vel, q, P, work, w, a, dt, q_rate):  # type: ignore[no-untyped-def]
    """Strapdown mean (Solà 5.4.1) and error-state covariance (Solà 7.2.3, 269–270), in
    place on ``pos``, ``vel``, ``P``; returns the new attitude. ``work`` (16, 16) is scratch;
    ``q_rate`` holds the process noise per second on the diagonal.

    F P Fᵀ by F's blocks: F is the identity but for dt I (pos←vel), -R[a]x dt (vel←att),
    -R dt (vel←accel bias), I - [w]x dt (att←att) and -dt I (att←gyro bias), so the
    product takes an eighth of a dense one's multiply-adds (and no BLAS call)."""
    r = quat_to_dcm(q)
    sa = _skew(a)
    va = np.empty((3, 3))  # vel←att: -R [a]x dt
    vb = np.empty((3, 3))  # vel←accel bias: -R dt
    aa = _identity_minus_skew(w * dt)  # att←att: I - [w]x dt
    for i in range(3):
        acc = r[i, 0] * a[0] + r[i, 1] * a[1] + r[i, 2] * a[2]  # (R a)_i, in the world
        if i == 2:
            acc += STANDARD_GRAVITY_MPS2
        pos[i] += (vel[i] + 0.5 * dt * acc) * dt
        vel[i] += acc * dt
        for j in range(3):
            va[i, j] = -dt * (r[i, 0] * sa[0, j] + r[i, 1] * sa[1, j] + r[i, 2] * sa[2, j])
            vb[i, j] = -dt * r[i, j]
    q_new = quat_multiply(q, _quat_exp(w * dt))
    q_new /= math.sqrt(q_new[0] ** 2 + q_new[1] ** 2 + q_new[2] ** 2 + q_new[3] ** 2)

    n = P.shape[0]
    fp = work  # F P, row block by row block
    for c in range(n):
        p6, p7, p8 = P[6, c], P[7, c], P[8, c]
        p12, p13, p14 = P[12, c], P[13, c], P[14, c]
        for i in range(3):
            fp[i, c] = P[i, c] + dt * P[3 + i, c]
            fp[3 + i, c] = (P[3 + i, c] + va[i, 0] * p6 + va[i, 1] * p7 + va[i, 2] * p8
                            + vb[i, 0] * p12 + vb[i, 1] * p13 + vb[i, 2] * p14)  # fmt: skip
            fp[6 + i, c] = aa[i, 0] * p6 + aa[i, 1] * p7 + aa[i, 2] * p8 - dt * P[9 + i, c]
        for i in range(9, n):
            fp[i, c] = P[i, c]
    for row in range(n):  # (F P) Fᵀ, column block by column block
        f6, f7, f8 = fp[row, 6], fp[row, 7], fp[row, 8]
        f12, f13, f14 = fp[row, 12], fp[row, 13], fp[row, 14]
        for j in range(3):
            P[row, j] = fp[row, j] + dt * fp[row, 3 + j]
            P[row, 3 + j] = (fp[row, 3 + j] + f6 * va[j, 0] + f7 * va[j, 1] + f8 * va[j, 2]
                             + f12 * vb[j, 0] + f13 * vb[j, 1] + f14 * vb[j, 2])  # fmt: skip
            P[row, 6 + j] = f6 * aa[j, 0] + f7 * aa[j, 1] + f8 * aa[j, 2] - dt * fp[row, 9 + j]
        for j in range(9, n):
            P[row, j] = fp[row, j]
        P[row, row] += q_rate[row] * dt
    return q_new


@njit(cache=True, inline="always")
def _reset_attitude_error(P, dx):  # type: ignore[no-untyped-def]
    """G P Gᵀ with the reset Jacobian of the local attitude error G = I - [½ δθ]x on the
    attitude block (Solà 7.4.1, eq. 287), in place: only the attitude rows and columns
    change (3×3 products by hand: a BLAS call costs more than the arithmetic)."""
    g = _identity_minus_skew(0.5 * dx[6:9])
    n = P.shape[0]
    col = np.empty(3)
    for c in range(n):  # rows: G P
        for i in range(3):
            col[i] = g[i, 0] * P[6, c] + g[i, 1] * P[7, c] + g[i, 2] * P[8, c]
        for i in range(3):
            P[6 + i, c] = col[i]
    for row in range(n):  # columns: (G P) Gᵀ
        for j in range(3):
            col[j] = P[row, 6] * g[j, 0] + P[row, 7] * g[j, 1] + P[row, 8] * g[j, 2]
        for j in range(3):
            P[row, 6 + j] = col[j]


@njit(cache=True)
def _joseph_update(P, PHt, S, innov, H, R):  # type: ignore[no-untyped-def]
    """Kalman gain, Joseph-form covariance update and the attitude-error reset (Solà 7.3–7.4),
    in place on ``P``; returns the error-state correction."""
    K = np.linalg.solve(S, PHt.T).T
    dx = K @ innov
    ikh = np.eye(P.shape[0]) - K @ H
    P_new = ikh @ P @ ikh.T + K @ R @ K.T
    _reset_attitude_error(P_new, dx)
    P[:, :] = 0.5 * (P_new + P_new.T)
    return dx


@njit(cache=True)
def _imu_predict(pos, vel, q, P, work, gyro, accel, prev_gyro, prev_accel, bg, ba, dt_total,
                 q_rate, offsets, taus):  # type: ignore[no-untyped-def]  # fmt: skip
    """``Ekf._imu``'s prediction, in one call: the trapezoidal average of two point samples
    over the interval between them, ``_propagate`` in steps of at most _MAX_PREDICT_STEP_S,
    and the output predictor's offsets (rows pos, vel, att) decayed by ``exp(-dt / tau)``.
    Returns the new attitude."""
    w = np.empty(3)
    a = np.empty(3)
    for k in range(3):
        w[k] = 0.5 * (gyro[k] + prev_gyro[k]) - bg[k]
        a[k] = 0.5 * (accel[k] + prev_accel[k]) - ba[k]
    steps = max(1, math.ceil(dt_total / _MAX_PREDICT_STEP_S))
    dt = dt_total / steps
    for _ in range(steps):
        q = _propagate(pos, vel, q, P, work, w, a, dt, q_rate)
    for row in range(3):
        tau = taus[row]
        decay = 0.0 if tau <= 0.0 else math.exp(-dt_total / tau)
        for k in range(3):
            offsets[row, k] *= decay
    return q


@njit(cache=True)
def _imu_step(f, gyro, accel, prev_gyro, prev_accel, dt_total):  # type: ignore[no-untyped-def]
    """On the filter buffer ``f``: ``gyro`` added into the gyro sum, then ``_imu_predict``."""
    pos, vel, q, bg, ba, gyro_sum, _, taus, offsets, q_rate, P, work = _views(f)
    for k in range(3):
        gyro_sum[k] += gyro[k]
    q_new = _imu_predict(pos, vel, q, P, work, gyro, accel, prev_gyro, prev_accel, bg, ba,
                         dt_total, q_rate, offsets, taus)  # fmt: skip
    for k in range(4):
        q[k] = q_new[k]


@njit(cache=True)
def _gated_correct(f, H, R, innov, gate2, test):  # type: ignore[no-untyped-def]
    """``Ekf._correct`` on the filter buffer ``f``: the innovation test per component into
    ``test``; if every one is within the gate, the Joseph-form update (``_joseph_update``)
    and the error injection into the nominal state (Solà 7.3.3), in place. Returns
    (accepted, baro-offset correction)."""
    pos, vel, q, bg, ba, _, _, _, _, _, P, _ = _views(f)
    PHt = P @ np.ascontiguousarray(H.T)
    S = H @ PHt + R
    ok = True
    for i in range(S.shape[0]):
        test[i] = innov[i] ** 2 / S[i, i]
        if not test[i] <= gate2:
            ok = False
    if not ok:
        return False, 0.0
    dx = _joseph_update(P, PHt, S, innov, H, R)
    _inject(dx, pos, vel, q, bg, ba)
    return True, dx[15]


@njit(cache=True)
def _inject(dx, pos, vel, q, bg, ba):  # type: ignore[no-untyped-def]
    """The error injection into the nominal state (Solà 7.3.3), in place."""
    for k in range(3):
        pos[k] += dx[k]
        vel[k] += dx[3 + k]
    q_new = quat_multiply(q, _quat_exp(dx[6:9]))
    q_new /= math.sqrt(q_new[0] ** 2 + q_new[1] ** 2 + q_new[2] ** 2 + q_new[3] ** 2)
    for k in range(4):
        q[k] = q_new[k]
    for k in range(3):
        bg[k] += dx[9 + k]
        ba[k] += dx[12 + k]


@njit(cache=True)
def _scalar_correct(f, h, r, innov, gate2):  # type: ignore[no-untyped-def]
    """``_gated_correct`` for one measurement row ``h`` (16) of variance ``r``: the Joseph
    form (I - K h) P (I - K h)ᵀ + K r Kᵀ expanded for a rank-one H, which is
    P - K (Ph)ᵀ - (Ph) Kᵀ + s K Kᵀ, O(n²) instead of three dense products. Returns
    (accepted, baro-offset correction, normalised innovation squared)."""
    pos, vel, q, bg, ba, _, _, _, _, _, P, _ = _views(f)
    n = P.shape[0]
    ph = np.zeros(n)
    for i in range(n):
        for j in range(n):
            ph[i] += P[i, j] * h[j]
    s = r
    for i in range(n):
        s += h[i] * ph[i]
    test = innov * innov / s
    if not test <= gate2:
        return False, 0.0, test
    k = ph / s
    dx = k * innov
    P_new = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            P_new[i, j] = P[i, j] - k[i] * ph[j] - ph[i] * k[j] + s * k[i] * k[j]
    _reset_attitude_error(P_new, dx)
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (P_new[i, j] + P_new[j, i])
    _inject(dx, pos, vel, q, bg, ba)
    return True, dx[15], test


@njit(cache=True)
def _mag_heading(f, field_b, declination, mag_std, gate2):  # type: ignore[no-untyped-def]
    """``Ekf._mag`` in heading mode on the filter buffer ``f``, set-up and correction in one
    call: the measured field rotated into NED should point along the declination; the
    difference is a rotation about world down, δθ_body = Rᵀ e_down δψ, so h = e_downᵀ R.
    Returns (status: -1 too little horizontal field, 0 gated out, 1 fused; test;
    innovation; σ)."""
    r = quat_to_dcm(f[_AT_Q : _AT_Q + 4])
    fw0 = r[0, 0] * field_b[0] + r[0, 1] * field_b[1] + r[0, 2] * field_b[2]
    fw1 = r[1, 0] * field_b[0] + r[1, 1] * field_b[1] + r[1, 2] * field_b[2]
    horizontal = math.hypot(fw0, fw1)
    if not horizontal > 1e-6:
        return -1, 0.0, 0.0, 0.0
    a = declination - math.atan2(fw1, fw0)
    innov = (a + math.pi) % (2.0 * math.pi) - math.pi
    h = np.zeros(N_ERR)
    h[6] = r[2, 0]
    h[7] = r[2, 1]
    h[8] = r[2, 2]
    std_rad = mag_std / horizontal
    ok, _, test = _scalar_correct(f, h, std_rad * std_rad, innov, gate2)
    return (1 if ok else 0), test, innov, std_rad


@njit(cache=True)
def _quat_log_c(q: np.ndarray) -> np.ndarray:
    """Rotation vector of the unit quaternion ``q`` (shortest way), inverse of ``_quat_exp``."""
    w = q[0]
    v = q[1:].copy()
    if w < 0.0:
        w = -w
        v = -v
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if s < 1e-12:
        return 2.0 * v
    return (2.0 * math.atan2(s, w) / s) * v


@njit(cache=True)
def _carry_offsets(f, before):  # type: ignore[no-untyped-def]
    """Output predictor: what a correction moved the filter buffer ``f`` by (from
    ``before``, its position, velocity and attitude then) joins the offsets, so the output
    does not jump (rows pos, vel, att)."""
    pos, vel, q, _, _, _, _, _, offsets, _, _, _ = _views(f)
    pos0 = before[_AT_POS : _AT_POS + 3]
    vel0 = before[_AT_VEL : _AT_VEL + 3]
    q0 = before[_AT_Q : _AT_Q + 4]
    same_q = True
    for k in range(3):
        offsets[0, k] += pos0[k] - pos[k]
        offsets[1, k] += vel0[k] - vel[k]
    for k in range(4):
        if q0[k] != q[k]:
            same_q = False
    if not same_q:
        q_out = quat_multiply(_quat_exp(offsets[2]), q0)
        offsets[2, :] = _quat_log_c(quat_multiply(q_out, quat_conjugate(q)))


@njit(cache=True)
def _output(f, pos_out, vel_out, q_out):  # type: ignore[no-untyped-def]
    """The output predictor's state into the ``*_out`` arrays: the filter buffer ``f``'s
    state plus the offsets (rows pos, vel, att)."""
    pos, vel, q, _, _, _, _, _, offsets, _, _, _ = _views(f)
    q_new = quat_multiply(_quat_exp(offsets[2]), q)
    q_new /= math.sqrt(q_new[0] ** 2 + q_new[1] ** 2 + q_new[2] ** 2 + q_new[3] ** 2)
    for k in range(3):
        pos_out[k] = pos[k] + offsets[0, k]
        vel_out[k] = vel[k] + offsets[1, k]
    for k in range(4):
        q_out[k] = q_new[k]


@njit(cache=True)
def _output_rates(f, out, count, gain):  # type: ignore[no-untyped-def]
    """``_output`` and ``Ekf._body_rates`` in one call, into ``out`` (13: position, velocity,
    attitude, body rates; one array argument, not four), ``count`` > 0 gyro samples summed in
    the buffer's gyro sum (zeroed here): the low-passed rate (``gain`` dt/(τ+dt), or -1 for
    none) in place in the buffer's rate output and copied into the rates."""
    _, _, _, bias, _, gyro_sum, rate_out, _, _, _, _, _ = _views(f)
    _output(f, out[0:3], out[3:6], out[6:10])
    for k in range(3):
        mean = gyro_sum[k] / count - bias[k]
        gyro_sum[k] = 0.0
        if gain < 0.0:
            rate_out[k] = mean
        else:
            rate_out[k] = rate_out[k] + gain * (mean - rate_out[k])
        out[10 + k] = rate_out[k]


def _finite3(values: np.ndarray) -> np.ndarray | None:
    """``finite_array(values, 3)``, its common case (a float64 3-vector) first: the IMU
    samples come at 250 Hz."""
    if type(values) is np.ndarray and values.shape == (3,) and values.dtype is _F64:
        x, y, z = values.tolist()  # one call, not three scalar reads
        return values if math.isfinite(x + y + z) else None
    return finite_array(values, 3)


_F64 = np.dtype(np.float64)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class EkfParams:
    """Noise and gating parameters (1σ). Defaults match the project's simulated sensors.

    Process noises are continuous densities: the discrete covariance over a step ``dt`` is
    ``density² · dt`` (the IMU white noise of ``sitl.sensors.imu`` integrates to exactly
    that). ``px4()`` gives PX4 EKF2's defaults (ekf2_params.c), which are several times
    larger to cover vibration and model error on a real airframe.
    """

    gyro_noise_radps_rthz: float = 2.0e-4  # sim: 1.8665e-4 (Gazebo iris)
    accel_noise_mps2_rthz: float = 2.0e-3  # sim: 1.86e-3
    gyro_bias_walk_radps2_rthz: float = 4.0e-5  # sim: 3.8785e-5
    accel_bias_walk_mps3_rthz: float = 1.2e-2  # sim: 6e-3 (Gauss–Markov, τ 300 s); see module
    baro_bias_walk_mps_rthz: float = 0.03  # sim: 5 Pa, τ 600 s → 0.29 Pa/√s ≈ 0.027 m/√s
    gps_vel_std_mps: float = 0.1  # GpsFix carries no speed accuracy; per horizontal axis
    gps_vel_vertical_std_mps: float = 0.15
    gps_pos_std_floor_m: float = 0.01  # lower bound on eph/epv used as noise
    baro_std_m: float = 0.15  # sim: 1 Pa ≈ 0.094 m at 1200 m AMSL
    mag_std_ga: float = 5.0e-3  # per axis; sim: 0.4 mG/√Hz at 100 Hz = 4 mG
    mag_mode: str = "heading"  # "heading" (tilt-compensated yaw) or "3axis"
    gate_sigma: float = 5.0  # EKF2_GPS_P_GATE etc.
    gps_max_eph_m: float = 3.0  # EKF2_REQ_EPH
    gps_max_epv_m: float = 5.0  # EKF2_REQ_EPV
    gps_reset_timeout_s: float = 5.0
    heading_reset_timeout_s: float = 5.0
    max_measurement_lag_s: float = 0.05  # aiding samples this far from the IMU time are dropped
    init_tilt_std_rad: float = 0.05
    init_yaw_std_rad: float = 0.2
    init_gyro_bias_std_radps: float = 0.02  # sim turn-on bias 0.0087 (gazebo_iris)
    init_accel_bias_std_mps2: float = 0.2  # EKF2_ABIAS_INIT; sim turn-on 0.196
    init_vel_std_mps: float = 0.5
    output_tau_pos_s: float = 0.25  # EKF2_TAU_POS
    output_tau_vel_s: float = 0.25  # EKF2_TAU_VEL
    output_tau_att_s: float = 0.25
    rate_filter_s: float = 0.0  # body-rate low-pass time constant, 0: none

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if name == "mag_mode":
                if value not in ("heading", "3axis"):
                    raise ValueError(f"mag_mode must be 'heading' or '3axis', got {value!r}")
            elif name.startswith("output_tau_") or name == "rate_filter_s":
                if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                    raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
            elif not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")

    @classmethod
    def px4(cls) -> EkfParams:
        """PX4 EKF2 defaults, converted to densities at its 10 ms prediction period."""
        root_dt = math.sqrt(0.01)  # EKF2_PREDICT_US = 10 ms
        return cls(
            gyro_noise_radps_rthz=0.015 * root_dt,  # EKF2_GYR_NOISE
            accel_noise_mps2_rthz=0.35 * root_dt,  # EKF2_ACC_NOISE
            gyro_bias_walk_radps2_rthz=1.0e-3,  # EKF2_GYR_B_NOISE
            accel_bias_walk_mps3_rthz=3.0e-3,  # EKF2_ACC_B_NOISE
            gps_vel_std_mps=0.3,  # EKF2_GPS_V_NOISE
            gps_vel_vertical_std_mps=0.3,
            gps_pos_std_floor_m=0.5,  # EKF2_GPS_P_NOISE
            baro_std_m=3.5,  # EKF2_BARO_NOISE
            mag_std_ga=0.05,  # EKF2_MAG_NOISE
        )


@dataclass
class _Stats:
    accepted: dict[str, int] = field(default_factory=dict)
    rejected_bad: dict[str, int] = field(default_factory=dict)  # non-finite or invalid
    rejected_stale: dict[str, int] = field(default_factory=dict)  # out of order or too old
    rejected_gate: dict[str, int] = field(default_factory=dict)  # failed the innovation gate
    resets: dict[str, int] = field(default_factory=dict)

    @classmethod
    def new(cls) -> _Stats:
        names = ("imu", "gps", "baro", "mag")
        return cls(*({n: 0 for n in names} for _ in range(5)))


class Ekf:
    """Error-state EKF (see the module docstring). A ``StateEstimator``.

    ``update(readings)`` predicts with the IMU sample (if any) and then fuses the GNSS,
    barometer and magnetometer samples at the filter time. Bad input is skipped, never
    raised: a sample with a non-finite value is dropped (``stats.rejected_bad``), as is one
    older than the last accepted from its sensor or more than ``max_measurement_lag_s`` from
    the filter time (``stats.rejected_stale``). Until initialised (the first IMU, mag and
    GNSS samples, or ``initialize``), ``state`` is the raw measurements' state.

    ``pos_ned_m``, ``vel_ned_mps``, ``q_frd_to_ned``, the biases and ``P`` are views of the
    buffer the kernels work on: write into them (``ekf.P[:] = ...``), never rebind them.
    """

    def __init__(
        self,
        home: Home = DEFAULT_HOME,
        field_ned_ga: np.ndarray = DEFAULT_FIELD_NED_GA,
        params: EkfParams | None = None,
    ) -> None:
        self.home = home
        field_ned = finite_array(field_ned_ga, 3)
        if field_ned is None or not np.linalg.norm(field_ned[:2]) > 0.0:
            raise ValueError(
                f"field_ned_ga must be a finite 3-vector with a horizontal part, "
                f"got {field_ned_ga!r}"
            )
        self.field_ned_ga = field_ned.copy()
        self.declination_rad = math.atan2(field_ned[1], field_ned[0])
        self.params = params or EkfParams()
        self._raw = RawMeasurements(home, self.field_ned_ga)
        self.reset()

    # ------------------------------------------------------------------ lifecycle

    def reset(self) -> None:
        """Forget everything: uninitialised, waiting for the first samples."""
        self._raw.reset()
        self.initialised = False
        self.time_s: float | None = None
        # The filter's arrays: views of one buffer, which the kernels take (``_views``).
        # They are updated in place, never rebound.
        self._filter = np.zeros(_FILTER_SIZE)
        (
            self.pos_ned_m, self.vel_ned_mps, self.q_frd_to_ned, self.gyro_bias_frd_radps,
            self.accel_bias_frd_mps2, self._gyro_sum, self._rate_out, self._taus,
            self._offsets, self._q_rate, self.P, _,
        ) = _views(self._filter)  # fmt: skip
        self.q_frd_to_ned[0] = 1.0
        self.P[:, :] = np.eye(N_ERR)
        self.baro_bias_m = 0.0
        self._baro_bias_known = False
        # ``_q_rate``: process noise per second, and ``_taus``: output_tau_*, of these params.
        self._q_rate_params: EkfParams | None = None
        self._last_gyro: np.ndarray | None = None
        self._last_accel: np.ndarray | None = None
        self._clear_output()
        self._gyro_dt_s: float | None = None
        self._last_time = {"imu": -math.inf, "gps": -math.inf, "baro": -math.inf, "mag": -math.inf}
        self._first_reject_s: dict[str, float | None] = {"gps": None, "mag": None}
        self._last_gps: GpsFix | None = None
        self._last_mag: np.ndarray | None = None
        self.stats = _Stats.new()
        #: Last normalised innovation squared per component, per sensor (EKF2 test ratio × 25).
        self.innovation_test: dict[str, np.ndarray] = {}

    def initialize(
        self,
        state: VehicleState,
        time_s: float,
        gyro_bias_frd_radps: np.ndarray | None = None,
        accel_bias_frd_mps2: np.ndarray | None = None,
        covariance: np.ndarray | None = None,
        pos_std_m: float = 10.0,
    ) -> None:
        """Start from a given state; the covariance defaults to the params' initial σ."""
        q = finite_array(state.q_frd_to_ned, 4)
        values = (state.pos_ned_m, state.vel_ned_mps)
        if (
            q is None
            or not np.linalg.norm(q) > 0
            or any(finite_array(v, 3) is None for v in values)
        ):
            raise ValueError(f"initial state must be finite, got {state!r}")
        self.pos_ned_m[:] = np.asarray(state.pos_ned_m, dtype=float)
        self.vel_ned_mps[:] = np.asarray(state.vel_ned_mps, dtype=float)
        self.q_frd_to_ned[:] = q / np.linalg.norm(q)
        self.gyro_bias_frd_radps[:] = (
            0.0 if gyro_bias_frd_radps is None else np.array(gyro_bias_frd_radps, float)
        )
        self.accel_bias_frd_mps2[:] = (
            0.0 if accel_bias_frd_mps2 is None else np.array(accel_bias_frd_mps2, float)
        )
        self.time_s = float(time_s)
        self._baro_bias_known = False  # re-learnt from the next baro sample
        if covariance is not None:
            cov = np.array(covariance, dtype=float)
            if cov.shape != (N_ERR, N_ERR) or not np.isfinite(cov).all():
                raise ValueError(f"covariance must be a finite {N_ERR}x{N_ERR} matrix")
            self.P[:, :] = 0.5 * (cov + cov.T)
        else:
            self.P[:, :] = self._initial_covariance(pos_std_m, pos_std_m)
        self._clear_output()
        self.initialised = True

    def _clear_output(self) -> None:
        """Output predictor and body-rate output back to the filter state."""
        # Offset rows pos, vel, att (``_imu_predict`` decays them); the attitude one is a
        # world-frame rotation vector: q_out = Exp(off) ⊗ q.
        self._offsets[:, :] = 0.0
        self._gyro_sum[:] = 0.0
        self._gyro_count = 0
        self._rate_known = False  # ``_rate_out`` holds no rate yet

    def _initial_covariance(self, pos_h_std_m: float, pos_v_std_m: float) -> np.ndarray:
        p = self.params
        std = np.concatenate(
            (
                [pos_h_std_m, pos_h_std_m, pos_v_std_m],
                np.full(3, p.init_vel_std_mps),
                [p.init_tilt_std_rad, p.init_tilt_std_rad, p.init_yaw_std_rad],
                np.full(3, p.init_gyro_bias_std_radps),
                np.full(3, p.init_accel_bias_std_mps2),
                [max(pos_v_std_m, 1.0)],
            )
        )
        return np.diag(std**2)

    def _try_auto_initialise(self) -> None:
        """From the first IMU, mag and GNSS samples: TRIAD attitude, position from the fix."""
        if self._last_accel is None or self._last_mag is None or self._last_gps is None:
            return
        q = triad_attitude(self._last_accel, self._last_mag, self.field_ned_ga)
        if q is None:
            return
        fix = self._last_gps
        self.pos_ned_m[:] = geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, self.home)
        self.vel_ned_mps[:] = np.asarray(fix.vel_ned_mps, dtype=float)
        self.q_frd_to_ned[:] = q
        self.P[:, :] = self._initial_covariance(
            max(fix.eph_m, self.params.gps_pos_std_floor_m),
            max(fix.epv_m, self.params.gps_pos_std_floor_m),
        )
        self._clear_output()
        self.initialised = True

    # ------------------------------------------------------------------ outputs

    @property
    def state(self) -> VehicleState:
        """The output: filter state plus the decaying correction offsets (module docstring)."""
        if not self.initialised:
            return self._raw.state
        if self._gyro_count > 0 and self._rate_known:  # the usual case: one call
            tau = self.params.rate_filter_s
            dt = 1.0 / 250.0 if self._gyro_dt_s is None else self._gyro_dt_s
            gain = dt / (tau + dt) if tau > 0.0 else -1.0
            out = np.empty(13)  # the four arrays as views of one: one kernel argument
            _output_rates(self._filter, out, self._gyro_count, gain)
            self._gyro_count = 0
            return VehicleState(out[0:3], out[3:6], out[6:10], out[10:13])
        pos, vel, q = np.empty(3), np.empty(3), np.empty(4)
        _output(self._filter, pos, vel, q)
        return VehicleState(pos, vel, q, self._body_rates())

    @property
    def filter_state(self) -> VehicleState:
        """The filter's own (corrected) state, without the output predictor's smoothing."""
        if not self.initialised:
            return self._raw.state
        gyro = self._last_gyro if self._last_gyro is not None else self.gyro_bias_frd_radps
        return VehicleState(
            self.pos_ned_m.copy(),
            self.vel_ned_mps.copy(),
            self.q_frd_to_ned.copy(),
            gyro - self.gyro_bias_frd_radps,
        )

    def _body_rates(self) -> np.ndarray:
        """Bias-corrected gyro averaged over the samples since the last read, low-passed."""
        if self._gyro_count > 0:
            mean = self._gyro_sum / self._gyro_count - self.gyro_bias_frd_radps
            self._gyro_sum[:] = 0.0
            self._gyro_count = 0
            tau = self.params.rate_filter_s
            if not self._rate_known or tau <= 0.0:
                self._rate_out[:] = mean
            else:
                dt = 1.0 / 250.0 if self._gyro_dt_s is None else self._gyro_dt_s
                self._rate_out[:] = self._rate_out + (dt / (tau + dt)) * (mean - self._rate_out)
            self._rate_known = True
        if not self._rate_known:
            gyro = self._last_gyro if self._last_gyro is not None else self.gyro_bias_frd_radps
            return gyro - self.gyro_bias_frd_radps
        return self._rate_out.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Error-state covariance (16×16, order ``ERROR_STATE_NAMES``)."""
        return self.P.copy()

    @property
    def std_dev(self) -> dict[str, float]:
        return {
            n: float(math.sqrt(max(self.P[i, i], 0.0))) for i, n in enumerate(ERROR_STATE_NAMES)
        }

    # ------------------------------------------------------------------ update

    def update(self, readings: SensorReadings) -> None:
        if not self.initialised:
            self._raw.update(readings)
        if readings.imu is not None:
            self._imu(readings.imu)
        if not self.initialised:
            if readings.mag is not None and self._accept("mag", readings.mag.time_s, lag=False):
                field_b = finite_array(readings.mag.field_frd_ga, 3)
                if field_b is None:
                    self.stats.rejected_bad["mag"] += 1
                else:
                    self._last_mag = field_b
            if readings.gps is not None and self._accept("gps", readings.gps.time_s, lag=False):
                if self._gps_usable(readings.gps):
                    self._last_gps = readings.gps
            self._try_auto_initialise()
            return
        if readings.gps is None and readings.baro is None and readings.mag is None:
            return
        before = self._filter[: _AT_Q + 4].copy()  # position, velocity and attitude
        if readings.gps is not None:
            self._gps(readings.gps)
        if readings.baro is not None:
            self._baro(readings.baro)
        if readings.mag is not None:
            self._mag(readings.mag)
        # Output predictor: what the corrections just moved is handed out gradually.
        _carry_offsets(self._filter, before)

    def _in_time(self, name: str, time_s: float) -> bool:
        """``_accept(name, time_s)``, its usual case (a float time after the last accepted,
        within the lag of the filter time) decided without the full checks: the aiding
        samples come at 100 Hz."""
        filter_time = self.time_s
        if (
            type(time_s) is float
            and self._last_time[name] < time_s
            and filter_time is not None
            and abs(time_s - filter_time) <= self.params.max_measurement_lag_s
        ):  # finite too: an infinite time is never within the lag
            return True
        return self._accept(name, time_s)

    def _accept(self, name: str, time_s: float, lag: bool = True) -> bool:
        """Time checks: finite, not older than the last accepted, close to the filter time."""
        if not (isinstance(time_s, int | float) and math.isfinite(time_s)):
            self.stats.rejected_bad[name] += 1
            return False
        if time_s <= self._last_time[name]:
            self.stats.rejected_stale[name] += 1
            return False
        if lag and (
            self.time_s is None or abs(time_s - self.time_s) > self.params.max_measurement_lag_s
        ):
            self.stats.rejected_stale[name] += 1
            return False
        return True

    def _imu(self, imu: ImuSample) -> None:
        time_s = imu.time_s
        prev_time = self._last_time["imu"]
        # The usual sample (a float time after the last) skips ``_accept``'s checks.
        if not (type(time_s) is float and prev_time < time_s < math.inf):
            if not self._accept("imu", time_s, lag=False):
                return
        accel, gyro = _finite3(imu.accel_frd_mps2), _finite3(imu.gyro_frd_radps)
        if accel is None or gyro is None:
            self.stats.rejected_bad["imu"] += 1
            return
        prev_gyro, prev_accel = self._last_gyro, self._last_accel
        self._took_imu(time_s, gyro, accel)
        filter_time = self.time_s
        if not self.initialised or filter_time is None or prev_gyro is None or prev_accel is None:
            self._gyro_sum += gyro
            self.time_s = time_s if filter_time is None else max(filter_time, time_s)
            return
        dt_total = time_s - filter_time
        if dt_total <= 0.0:  # a sample from before a given initial time: nothing to integrate
            self._gyro_sum += gyro
            return
        # The gyro summed for the body rates, the trapezoidal average of two point samples
        # over the interval between them, the strapdown steps and the output offsets' decay:
        # one compiled call.
        if self._q_rate_params is not self.params:
            self._update_q_rate()
        _imu_step(self._filter, gyro, accel, prev_gyro, prev_accel, dt_total)
        self.time_s = time_s

    def _took_imu(self, time_s: float, gyro: np.ndarray, accel: np.ndarray) -> None:
        """An accepted IMU sample noted: its time, the rate output's count and interval, the
        sample kept as the next one's previous."""
        last_time = self._last_time
        prev_time = last_time["imu"]
        last_time["imu"] = time_s
        self._gyro_dt_s = time_s - prev_time if math.isfinite(prev_time) else None
        self._gyro_count += 1
        self._last_gyro, self._last_accel = gyro, accel
        self.stats.accepted["imu"] += 1

    def usual_prediction(
        self, time_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
        """For a caller that computes an IMU sample and predicts with it in one compiled call
        (``_imu_step``; ``sitl.vehicle.sensing``): if a finite sample at ``time_s`` would be
        integrated by the usual prediction (the filter initialised, a float time after the
        last sample and the filter time), the filter buffer, the previous sample's gyro and
        accelerometer readings and the interval to integrate; None otherwise (``update``
        takes the sample). ``predicted`` must follow the compiled prediction."""
        filter_time = self.time_s
        prev_gyro, prev_accel = self._last_gyro, self._last_accel
        if (
            not self.initialised
            or filter_time is None
            or prev_gyro is None
            or prev_accel is None
            or type(time_s) is not float
            or not self._last_time["imu"] < time_s < math.inf
            or not time_s - filter_time > 0.0
        ):
            return None
        if self._q_rate_params is not self.params:
            self._update_q_rate()
        return self._filter, prev_gyro, prev_accel, time_s - filter_time

    def predicted(self, time_s: float, gyro: np.ndarray, accel: np.ndarray) -> None:
        """The filter predicted to ``time_s`` with this finite sample (``usual_prediction``)."""
        self._took_imu(time_s, gyro, accel)
        self.time_s = time_s

    def _update_q_rate(self) -> None:
        """Process noise per second and output time constants, from ``params`` (which a
        caller may replace)."""
        p = self.params
        if self._q_rate_params is not p:
            q_rate = self._q_rate
            q_rate[V_] = p.accel_noise_mps2_rthz**2
            q_rate[TH] = p.gyro_noise_radps_rthz**2
            q_rate[BG] = p.gyro_bias_walk_radps2_rthz**2
            q_rate[BA] = p.accel_bias_walk_mps3_rthz**2
            q_rate[BB] = p.baro_bias_walk_mps_rthz**2
            self._taus[:] = (p.output_tau_pos_s, p.output_tau_vel_s, p.output_tau_att_s)
            self._q_rate_params = p

    def _correct(self, name: str, innov: np.ndarray, H: np.ndarray, R: np.ndarray) -> bool:
        """Gated EKF update (Joseph form) and error injection and reset (Solà 7.3–7.4)."""
        test = np.empty(innov.shape[0])
        accepted, d_baro = _gated_correct(
            self._filter, H, R, innov, self.params.gate_sigma**2, test
        )  # the state corrected in place
        self.innovation_test[name] = test
        if not accepted:
            self.stats.rejected_gate[name] += 1
            return False
        self.baro_bias_m += float(d_baro)
        self.stats.accepted[name] += 1
        return True

    def _correct_scalar(self, name: str, innov: float, h: np.ndarray, r: float) -> bool:
        """``_correct`` for a single measurement row ``h`` of variance ``r``."""
        accepted, d_baro, test = _scalar_correct(
            self._filter, h, r, innov, self.params.gate_sigma**2
        )  # the state corrected in place
        return self._after_correct(name, accepted, d_baro, test)

    def _after_correct(self, name: str, accepted: bool, d_baro: float, test: float) -> bool:
        self.innovation_test[name] = np.array([test])
        if not accepted:
            self.stats.rejected_gate[name] += 1
            return False
        self.baro_bias_m += float(d_baro)
        self.stats.accepted[name] += 1
        return True

    def _rejected_too_long(self, name: str, accepted: bool, time_s: float, timeout: float) -> bool:
        if accepted:
            self._first_reject_s[name] = None
            return False
        first = self._first_reject_s[name]
        if first is None:
            self._first_reject_s[name] = time_s
            return False
        return time_s - first >= timeout

    # ------------------------------------------------------------------ aiding sensors

    def _gps_usable(self, fix: GpsFix) -> bool:
        p = self.params
        if not finite_gps(fix):
            self.stats.rejected_bad["gps"] += 1
            return False
        if (
            fix.fix_type < _FIX_TYPE_3D
            or fix.eph_m > p.gps_max_eph_m
            or fix.epv_m > p.gps_max_epv_m
        ):
            self.stats.rejected_bad["gps"] += 1  # EKF2's GNSS quality checks
            return False
        self._last_time["gps"] = fix.time_s
        return True

    def _gps(self, fix: GpsFix) -> None:
        if not self._accept("gps", fix.time_s) or not self._gps_usable(fix):
            return
        p = self.params
        pos = geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, self.home)
        vel = np.asarray(fix.vel_ned_mps, dtype=float)
        eph = max(fix.eph_m, p.gps_pos_std_floor_m)
        epv = max(fix.epv_m, p.gps_pos_std_floor_m)
        std = np.array(
            [eph, eph, epv, p.gps_vel_std_mps, p.gps_vel_std_mps, p.gps_vel_vertical_std_mps]
        )
        H = np.zeros((6, N_ERR))
        H[:, :6] = np.eye(6)
        innov = np.concatenate((pos - self.pos_ned_m, vel - self.vel_ned_mps))
        ok = self._correct("gps", innov, H, np.diag(std**2))
        if self._rejected_too_long("gps", ok, fix.time_s, p.gps_reset_timeout_s):
            # EKF2-style reset: trust the fix, drop the correlations of the states reset.
            self.pos_ned_m[:] = pos
            self.vel_ned_mps[:] = vel
            self.P[:6, :] = 0.0
            self.P[:, :6] = 0.0
            self.P[:6, :6] = np.diag(std**2)
            self._first_reject_s["gps"] = None
            self.stats.resets["gps"] += 1

    def _baro(self, baro: BaroSample) -> None:
        if not self._in_time("baro", baro.time_s):
            return
        alt = baro.pressure_alt_m
        if not (isinstance(alt, int | float) and math.isfinite(alt)):
            self.stats.rejected_bad["baro"] += 1
            return
        self._last_time["baro"] = baro.time_s
        # Height above home from the ISA pressure altitude; the offset state absorbs QNH,
        # the baro's slow drift, and starts at the first reading's disagreement with GNSS.
        height_m = float(alt) - self.home.alt_m
        if not self._baro_bias_known:
            self.baro_bias_m = height_m + float(self.pos_ned_m[2])
            self._baro_bias_known = True
            # δb = δp_d − noise: the offset inherits the height error and its correlations.
            self.P[BB, :] = self.P[2, :]
            self.P[:, BB] = self.P[:, 2]
            self.P[BB, BB] = self.P[2, 2] + self.params.baro_std_m**2
            return
        innov = height_m - (-float(self.pos_ned_m[2]) + self.baro_bias_m)
        self._correct_scalar("baro", innov, _BARO_H, self.params.baro_std_m**2)

    def _mag(self, mag: MagSample) -> None:
        if not self._in_time("mag", mag.time_s):
            return
        field_b = _finite3(mag.field_frd_ga)
        if field_b is None:
            self.stats.rejected_bad["mag"] += 1
            return
        self._last_time["mag"] = mag.time_s
        p = self.params
        if p.mag_mode == "3axis":
            r = quat_to_dcm(self.q_frd_to_ned)
            predicted = r.T @ self.field_ned_ga
            H = np.zeros((3, N_ERR))
            H[:, TH] = _skew(predicted)  # R(δθ)ᵀ Rᵀ m ≈ Rᵀ m + [Rᵀ m]× δθ
            self._correct("mag", field_b - predicted, H, np.eye(3) * p.mag_std_ga**2)
            return
        # Tilt-compensated heading (``_mag_heading``): set-up and correction compiled.
        status, test, innov, std_rad = _mag_heading(
            self._filter, field_b, self.declination_rad, p.mag_std_ga, p.gate_sigma**2
        )  # the state corrected in place
        if status < 0:
            self.stats.rejected_bad["mag"] += 1
            return
        ok = self._after_correct("mag", status > 0, 0.0, test)
        if self._rejected_too_long("mag", ok, mag.time_s, p.heading_reset_timeout_s):
            self._reset_yaw(float(innov), std_rad)

    def _reset_yaw(self, yaw_change_rad: float, std_rad: float) -> None:
        """Rotate the attitude about world down by the heading innovation (EKF2 yaw reset)."""
        dq = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), yaw_change_rad)
        self.q_frd_to_ned[:] = quat_multiply(dq, self.q_frd_to_ned)
        r = quat_to_dcm(self.q_frd_to_ned)
        down_b = r[2, :]
        # Replace the variance along the yaw direction, drop its correlations.
        proj = np.eye(3) - np.outer(down_b, down_b)
        G = np.eye(N_ERR)
        G[TH, TH] = proj
        self.P[:, :] = G @ self.P @ G.T
        self.P[TH, TH] += np.outer(down_b, down_b) * max(std_rad, 0.05) ** 2
        self._first_reject_s["mag"] = None
        self.stats.resets["mag"] += 1
