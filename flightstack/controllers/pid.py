"""PX4's multicopter cascade: position P → velocity PID → thrust vector → attitude P → rate PID.

Each loop follows the PX4-Autopilot file it is named after (ref. sim_control.md §2.1):

- ``PidPosition``: ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``
  (``_positionControl``, ``_velocityControl``, ``_accelerationControl``): P on position plus
  the reference velocity, velocity limits, PID on velocity to acceleration with the reference
  acceleration fed forward and D on the *measured* acceleration, the thrust vector from the
  acceleration normalised by the hover thrust, tilt limit, vertical-first thrust saturation
  with a horizontal margin, and PX4's two velocity anti-windups.
- ``PidAttitude``: ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp``
  (Brescianini, Hehn, D'Andrea 2013) then ``src/lib/rate_control/rate_control.cpp``: tilt
  first (the reduced attitude), yaw scaled by ``MC_YAW_WEIGHT``, P on the quaternion error to
  a rate setpoint with rate limits; then PID on body rates with D on the measured angular
  acceleration, a clamped integrator with PX4's i-factor, frozen in the direction the
  allocator reports saturated.

Gains are PX4's parameters under their names and in PX4's units (degrees, deg/s, Hz,
normalised thrust), with PX4's defaults.

Scaling to the airframe. PX4's position loop outputs *normalised* thrust (1 = every rotor
at full thrust) and PX4's rate loop *normalised* torque, which the control allocator's
normalised mix turns into rotor thrusts. Both normalisations are computed here for the
actual airframe (``Allocator.normalised_unit``): a normalised torque of 1 is the torque PX4's
mix would produce on this geometry and these rotors, so the PX4 rate gains change each rotor's
thrust by the same fraction of its range per rad/s of error as PX4 does on the same vehicle.
On the Iris that is 3.53 N m per unit roll/pitch (rate-loop crossover P·unit/J ≈ 18 rad/s)
and 1.70 N m per unit yaw. The hover thrust (``MPC_THR_HOVER``) defaults to the airframe's
weight over its maximum thrust, the value PX4's hover-thrust estimator converges to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from flightstack.airframe import STANDARD_GRAVITY_MPS2, Airframe
from flightstack.allocation import Allocator
from flightstack.checks import all_finite
from flightstack.controllers import AttitudeTarget, Cascade, Wrench
from flightstack.controllers.geometry import desired_attitude
from flightstack.frames import quat_conjugate, quat_multiply, quat_to_dcm
from flightstack.reference import Setpoint
from flightstack.state import VehicleState

_G = STANDARD_GRAVITY_MPS2

# name: (minimum, maximum, unit); ranges from PX4's parameter definitions where they exist.
PID_PARAMETERS: dict[str, tuple[float, float, str]] = {
    "mpc_xy_p": (0.0, 2.0, "1/s"),
    "mpc_z_p": (0.0, 1.5, "1/s"),
    "mpc_xy_vel_p_acc": (1.2, 5.0, "1/s"),
    "mpc_xy_vel_i_acc": (0.0, 60.0, "1/s²"),
    "mpc_xy_vel_d_acc": (0.0, 2.0, "-"),
    "mpc_z_vel_p_acc": (2.0, 15.0, "1/s"),
    "mpc_z_vel_i_acc": (0.2, 3.0, "1/s²"),
    "mpc_z_vel_d_acc": (0.0, 2.0, "-"),
    "mpc_xy_vel_max": (0.0, 20.0, "m/s"),
    "mpc_z_vel_max_up": (0.5, 8.0, "m/s"),
    "mpc_z_vel_max_dn": (0.5, 4.0, "m/s"),
    "mpc_tiltmax_air": (20.0, 89.0, "deg"),
    "mpc_thr_min": (0.05, 0.5, "normalised"),
    "mpc_thr_max": (0.0, 1.0, "normalised"),
    "mpc_thr_xy_marg": (0.0, 0.5, "normalised"),
    "mpc_veld_lp": (0.0, 10.0, "Hz"),
    "mc_roll_p": (0.0, 12.0, "1/s"),
    "mc_pitch_p": (0.0, 12.0, "1/s"),
    "mc_yaw_p": (0.0, 5.0, "1/s"),
    "mc_yaw_weight": (0.0, 1.0, "-"),
    "mc_rollrate_max": (0.0, 1800.0, "deg/s"),
    "mc_pitchrate_max": (0.0, 1800.0, "deg/s"),
    "mc_yawrate_max": (0.0, 1800.0, "deg/s"),
    "mc_rollrate_p": (0.01, 0.5, "normalised torque / (rad/s)"),
    "mc_rollrate_i": (0.0, 1.0, "normalised torque / rad"),
    "mc_rollrate_d": (0.0, 0.01, "normalised torque / (rad/s²)"),
    "mc_rr_int_lim": (0.0, 1.0, "normalised torque"),
    "mc_pitchrate_p": (0.01, 0.6, "normalised torque / (rad/s)"),
    "mc_pitchrate_i": (0.0, 1.0, "normalised torque / rad"),
    "mc_pitchrate_d": (0.0, 0.01, "normalised torque / (rad/s²)"),
    "mc_pr_int_lim": (0.0, 1.0, "normalised torque"),
    "mc_yawrate_p": (0.0, 0.6, "normalised torque / (rad/s)"),
    "mc_yawrate_i": (0.0, 1.0, "normalised torque / rad"),
    "mc_yawrate_d": (0.0, 0.01, "normalised torque / (rad/s²)"),
    "mc_yr_int_lim": (0.0, 1.0, "normalised torque"),
    "imu_dgyro_cutoff": (0.0, 1000.0, "Hz"),
}


@dataclass(frozen=True)
class PidGains:
    """PX4 parameters of the cascade, lower-case PX4 names, PX4 units and defaults.

    ``mpc_thr_hover`` None takes the hover thrust from the airframe. ``mpc_veld_lp`` (PX4
    ≤ 1.11) low-passes the differentiated velocity the velocity D term acts on;
    ``imu_dgyro_cutoff`` does the same for the angular acceleration of the rate D term.
    A cutoff of 0 disables the filter.
    """

    mpc_xy_p: float = 0.95
    mpc_z_p: float = 1.0
    mpc_xy_vel_p_acc: float = 1.8
    mpc_xy_vel_i_acc: float = 0.4
    mpc_xy_vel_d_acc: float = 0.2
    mpc_z_vel_p_acc: float = 4.0
    mpc_z_vel_i_acc: float = 2.0
    mpc_z_vel_d_acc: float = 0.0
    mpc_xy_vel_max: float = 12.0
    mpc_z_vel_max_up: float = 3.0
    mpc_z_vel_max_dn: float = 1.5
    mpc_tiltmax_air: float = 45.0
    mpc_thr_min: float = 0.12
    mpc_thr_max: float = 1.0
    mpc_thr_xy_marg: float = 0.3
    mpc_thr_hover: float | None = None
    mpc_veld_lp: float = 5.0
    mc_roll_p: float = 4.0
    mc_pitch_p: float = 4.0
    mc_yaw_p: float = 2.8
    mc_yaw_weight: float = 0.4
    mc_rollrate_max: float = 220.0
    mc_pitchrate_max: float = 220.0
    mc_yawrate_max: float = 200.0
    mc_rollrate_p: float = 0.15
    mc_rollrate_i: float = 0.2
    mc_rollrate_d: float = 0.003
    mc_rr_int_lim: float = 0.3
    mc_pitchrate_p: float = 0.15
    mc_pitchrate_i: float = 0.2
    mc_pitchrate_d: float = 0.003
    mc_pr_int_lim: float = 0.3
    mc_yawrate_p: float = 0.2
    mc_yawrate_i: float = 0.1
    mc_yawrate_d: float = 0.0
    mc_yr_int_lim: float = 0.3
    imu_dgyro_cutoff: float = 30.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "mpc_thr_hover" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{f.name.upper()} must be a number, got {value!r}")
            if f.name == "mpc_thr_hover":
                if not (math.isfinite(value) and self.mpc_thr_min < value < self.mpc_thr_max):
                    raise ValueError(
                        f"MPC_THR_HOVER must lie between MPC_THR_MIN and MPC_THR_MAX, got {value!r}"
                    )
                continue
            low, high, unit = PID_PARAMETERS[f.name]
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(
                    f"{f.name.upper()} must be in [{low}, {high}] {unit}, got {value!r}"
                )
        if self.mpc_thr_max <= self.mpc_thr_min:
            raise ValueError("MPC_THR_MAX must exceed MPC_THR_MIN")


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Weight of the new sample in a first-order low-pass (1 when the filter is off)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def _valid_dt(dt_s: float) -> bool:
    return isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0.0


def constrain_xy(v0: np.ndarray, v1: np.ndarray, limit: float) -> np.ndarray:
    """PX4 ``ControlMath::constrainXY``: v0 + v1 limited in norm, keeping v0 first."""
    total = v0 + v1
    if np.hypot(*total) <= limit:
        return total
    n0 = float(np.hypot(*v0))
    if n0 >= limit:
        return v0 / n0 * limit
    if float(np.hypot(*(v1 - v0))) < 0.001:
        return v0 / max(n0, 1e-12) * limit
    if n0 < 0.001:
        return v1 / float(np.hypot(*v1)) * limit
    u1 = v1 / float(np.hypot(*v1))
    m = float(u1 @ v0)
    c = float(v0 @ v0) - limit * limit
    return v0 + u1 * (-m + math.sqrt(m * m - c))


def limit_tilt_unit(body_z: np.ndarray, max_tilt_rad: float) -> np.ndarray:
    """PX4 ``ControlMath::limitTilt`` of a unit body-z vector against world down."""
    dot = min(1.0, max(-1.0, float(body_z[2])))
    angle = min(math.acos(dot), max_tilt_rad)
    rejection = body_z - np.array([0.0, 0.0, dot])
    norm = float(np.linalg.norm(rejection))
    if norm < 1e-7:  # parallel: tilt about north, as PX4 (rejection (1, 0, 0))
        rejection, norm = np.array([1.0, 0.0, 0.0]), 1.0
    return math.cos(angle) * np.array([0.0, 0.0, 1.0]) + math.sin(angle) * rejection / norm


class PidPosition:
    """PX4 ``PositionControl``: position/velocity setpoint to attitude and collective thrust."""

    def __init__(self, airframe: Airframe, gains: PidGains | None = None) -> None:
        self.gains = g = gains or PidGains()
        self.max_thrust_n = airframe.max_thrust_n
        self.hover_thrust = (
            airframe.weight_n / airframe.max_thrust_n
            if g.mpc_thr_hover is None
            else g.mpc_thr_hover
        )
        if not g.mpc_thr_min < self.hover_thrust < g.mpc_thr_max:
            raise ValueError(
                f"MPC_THR_HOVER of airframe '{airframe.name}' ({self.hover_thrust:.3f}) must "
                "lie between MPC_THR_MIN and MPC_THR_MAX"
            )
        self._pos_p = np.array([g.mpc_xy_p, g.mpc_xy_p, g.mpc_z_p])
        self._vel_p = np.array([g.mpc_xy_vel_p_acc, g.mpc_xy_vel_p_acc, g.mpc_z_vel_p_acc])
        self._vel_i = np.array([g.mpc_xy_vel_i_acc, g.mpc_xy_vel_i_acc, g.mpc_z_vel_i_acc])
        self._vel_d = np.array([g.mpc_xy_vel_d_acc, g.mpc_xy_vel_d_acc, g.mpc_z_vel_d_acc])
        self._tilt_rad = math.radians(g.mpc_tiltmax_air)
        self._hover_target = AttitudeTarget(
            np.array([1.0, 0.0, 0.0, 0.0]), self.hover_thrust * self.max_thrust_n
        )
        self.reset()

    def reset(self) -> None:
        self._vel_int = np.zeros(3)
        self._vel_prev: np.ndarray | None = None
        self._vel_dot = np.zeros(3)
        self._thr_sp = np.array([0.0, 0.0, -self.hover_thrust])
        self._last = self._hover_target

    @property
    def diagnostics(self) -> dict[str, float | np.ndarray]:
        return {"pid_vel_int_mps2": self._vel_int.copy(), "pid_thr_sp": self._thr_sp.copy()}

    def update(self, estimate: VehicleState, setpoint: Setpoint, dt_s: float) -> AttitudeTarget:
        pos, vel = estimate.pos_ned_m, estimate.vel_ned_mps
        inputs = (pos, vel, estimate.q_frd_to_ned, setpoint.pos_ned_m, setpoint.vel_ned_mps)
        yaw_ok = math.isfinite(setpoint.yaw_rad) and math.isfinite(setpoint.yaw_rate_radps)
        if not (_valid_dt(dt_s) and yaw_ok and all_finite(*inputs, setpoint.acc_ned_mps2)):
            return self._last  # hold; integrators and filters untouched
        g = self.gains

        # Measured acceleration for the D term: differentiated velocity, low-passed.
        if self._vel_prev is not None:
            alpha = _lowpass_alpha(g.mpc_veld_lp, dt_s)
            self._vel_dot += alpha * ((vel - self._vel_prev) / dt_s - self._vel_dot)
        self._vel_prev = vel.copy()

        # _positionControl: P on position, reference velocity fed forward, velocity limits
        # (horizontal: the position-error part has priority over the feed-forward).
        vel_sp_position = self._pos_p * (setpoint.pos_ned_m - pos)
        vel_sp = np.empty(3)
        vel_sp[:2] = constrain_xy(vel_sp_position[:2], setpoint.vel_ned_mps[:2], g.mpc_xy_vel_max)
        vel_sp[2] = min(
            max(vel_sp_position[2] + setpoint.vel_ned_mps[2], -g.mpc_z_vel_max_up),
            g.mpc_z_vel_max_dn,
        )

        # _velocityControl: PID to acceleration, reference acceleration fed forward.
        vel_error = vel_sp - vel
        acc_sp = (
            setpoint.acc_ned_mps2
            + self._vel_p * vel_error
            + self._vel_int
            - self._vel_d * self._vel_dot
        )
        thr_sp = self._acceleration_control(acc_sp)

        # Vertical anti-windup: stop integrating into a thrust limit.
        if (thr_sp[2] >= -g.mpc_thr_min and vel_error[2] >= 0.0) or (
            thr_sp[2] <= -g.mpc_thr_max and vel_error[2] <= 0.0
        ):
            vel_error[2] = 0.0

        # Vertical thrust first, keeping MPC_THR_XY_MARG for horizontal control.
        xy_norm = float(np.hypot(thr_sp[0], thr_sp[1]))
        thr_max_sq = g.mpc_thr_max**2
        margin = min(xy_norm, g.mpc_thr_xy_marg)
        thr_sp[2] = max(thr_sp[2], -math.sqrt(thr_max_sq - margin**2))
        xy_max_sq = thr_max_sq - thr_sp[2] ** 2
        xy_max = math.sqrt(xy_max_sq) if xy_max_sq > 0.0 else 0.0
        if xy_norm > xy_max:
            thr_sp[:2] *= xy_max / xy_norm

        # Horizontal tracking anti-windup (Rundqwist 1990), as PX4: feed the integrator the
        # part of the demanded acceleration the saturated thrust cannot produce.
        acc_produced_xy = thr_sp[:2] * (_G / self.hover_thrust)
        acc_xy = acc_sp[:2]
        acc_limited_xy = (
            acc_produced_xy if acc_xy @ acc_xy > acc_produced_xy @ acc_produced_xy else acc_xy
        )
        vel_error[:2] -= (2.0 / g.mpc_xy_vel_p_acc) * (acc_xy - acc_limited_xy)

        self._vel_int += vel_error * self._vel_i * dt_s
        self._vel_int[2] = math.copysign(min(abs(self._vel_int[2]), _G), self._vel_int[2])
        self._thr_sp = thr_sp

        q_sp = desired_attitude(thr_sp, setpoint.yaw_rad)  # PX4 thrustToAttitude
        # Yaw-rate feed-forward about world down, in the setpoint's body axes.
        rate_ff = quat_to_dcm(q_sp)[2, :] * setpoint.yaw_rate_radps
        self._last = AttitudeTarget(
            q_sp, float(np.linalg.norm(thr_sp)) * self.max_thrust_n, rate_ff
        )
        return self._last

    def _acceleration_control(self, acc_sp: np.ndarray) -> np.ndarray:
        """PX4 ``_accelerationControl``: normalised thrust vector (NED, up is -z)."""
        # The attitude assumes gravity alone vertically (PX4), then the tilt is limited.
        body_z = np.array([-acc_sp[0], -acc_sp[1], _G])
        body_z = limit_tilt_unit(body_z / np.linalg.norm(body_z), self._tilt_rad)
        # Hover thrust produces standard gravity; project onto the tilted body axis.
        collective = (acc_sp[2] * (self.hover_thrust / _G) - self.hover_thrust) / body_z[2]
        collective = min(collective, -self.gains.mpc_thr_min)
        return body_z * collective


def _quat_between(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit ``src`` to unit ``dst`` (PX4 ``Quatf(src, dst)``)."""
    cross = np.array(
        [
            src[1] * dst[2] - src[2] * dst[1],
            src[2] * dst[0] - src[0] * dst[2],
            src[0] * dst[1] - src[1] * dst[0],
        ]
    )
    dot = float(src @ dst)
    if float(cross @ cross) < 1e-10 and dot < 0.0:
        a = np.abs(src)
        if a[0] < a[1]:
            axis = (0.0, src[2], -src[1]) if a[0] < a[2] else (src[1], -src[0], 0.0)
        else:
            axis = (-src[2], 0.0, src[0]) if a[1] < a[2] else (src[1], -src[0], 0.0)
        axis = np.array(axis) / np.linalg.norm(axis)
        return np.array([0.0, axis[0], axis[1], axis[2]])
    q = np.array([dot + 1.0, cross[0], cross[1], cross[2]])
    return q / np.linalg.norm(q)


def attitude_rate_setpoint(
    q_frd_to_ned: np.ndarray,
    q_sp: np.ndarray,
    gain_p: np.ndarray,
    yaw_weight: float,
    rate_limit_radps: np.ndarray,
    rate_ff_frd_radps: np.ndarray,
) -> np.ndarray:
    """PX4 ``AttitudeControl::update`` (reference model off): body-rate setpoint (rad/s).

    Tilt first: the reduced attitude turns the current thrust axis onto the desired one by
    the shortest arc; only ``yaw_weight`` of the remaining heading error is then asked for,
    and the yaw gain is divided by the weight (``setProportionalGain``) so small-error yaw
    response keeps ``MC_YAW_P``.
    """
    r = quat_to_dcm(q_frd_to_ned)
    r_sp = quat_to_dcm(q_sp)
    qd_red = _quat_between(r[:, 2], r_sp[:, 2])
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = q_sp  # thrust axes opposite: full attitude control picks the way
    else:
        qd_red = quat_multiply(qd_red, q_frd_to_ned)
    qd_dyaw = quat_multiply(quat_conjugate(qd_red), q_sp)
    if qd_dyaw[0] < 0.0:
        qd_dyaw = -qd_dyaw
    w = min(1.0, max(-1.0, qd_dyaw[0]))
    z = min(1.0, max(-1.0, qd_dyaw[3]))
    qd = quat_multiply(
        qd_red,
        np.array(
            [math.cos(yaw_weight * math.acos(w)), 0.0, 0.0, math.sin(yaw_weight * math.asin(z))]
        ),
    )
    qe = quat_multiply(quat_conjugate(q_frd_to_ned), qd)
    eq = 2.0 * math.copysign(1.0, qe[0]) * qe[1:]
    gain = gain_p.copy()
    if yaw_weight > 1e-4:
        gain[2] /= yaw_weight
    rate_sp = eq * gain + r.T @ (r_sp @ rate_ff_frd_radps)
    return np.clip(rate_sp, -rate_limit_radps, rate_limit_radps)


class PidAttitude:
    """PX4 ``AttitudeControl`` + ``RateControl``: attitude target to thrust and torques.

    ``saturation_source`` (the cascade's allocator) supplies the saturation flags of the last
    allocation for the rate integrator's anti-windup; ``set_saturation`` sets them directly.
    """

    def __init__(
        self,
        airframe: Airframe,
        gains: PidGains | None = None,
        saturation_source: Allocator | None = None,
    ) -> None:
        self.gains = g = gains or PidGains()
        self.saturation_source = saturation_source
        # N m per unit of PX4's normalised roll, pitch, yaw torque on this airframe.
        self.torque_unit_nm = Allocator(airframe).normalised_unit[1:]
        self._att_p = np.array([g.mc_roll_p, g.mc_pitch_p, g.mc_yaw_p])
        self._rate_limit = np.radians([g.mc_rollrate_max, g.mc_pitchrate_max, g.mc_yawrate_max])
        self._rate_p = np.array([g.mc_rollrate_p, g.mc_pitchrate_p, g.mc_yawrate_p])
        self._rate_i = np.array([g.mc_rollrate_i, g.mc_pitchrate_i, g.mc_yawrate_i])
        self._rate_d = np.array([g.mc_rollrate_d, g.mc_pitchrate_d, g.mc_yawrate_d])
        self._int_lim = np.array([g.mc_rr_int_lim, g.mc_pr_int_lim, g.mc_yr_int_lim])
        self._hover_wrench = Wrench(airframe.weight_n, np.zeros(3))
        self.reset()

    def reset(self) -> None:
        self._rate_int = np.zeros(3)
        self._rate_prev: np.ndarray | None = None
        self._angular_accel = np.zeros(3)
        self._rate_sp = np.zeros(3)
        self._sat_positive = np.zeros(3, dtype=bool)
        self._sat_negative = np.zeros(3, dtype=bool)
        self._last = self._hover_wrench

    def set_saturation(self, positive: np.ndarray, negative: np.ndarray) -> None:
        """PX4 ``setSaturationStatus``: roll, pitch, yaw flags of the last allocation."""
        self._sat_positive = np.asarray(positive, dtype=bool).copy()
        self._sat_negative = np.asarray(negative, dtype=bool).copy()

    @property
    def diagnostics(self) -> dict[str, float | np.ndarray]:
        return {"pid_rate_sp_radps": self._rate_sp.copy(), "pid_rate_int": self._rate_int.copy()}

    def update(self, estimate: VehicleState, target: AttitudeTarget, dt_s: float) -> Wrench:
        q, omega = estimate.q_frd_to_ned, estimate.omega_frd_radps
        ok = all_finite(q, omega, target.q_frd_to_ned, target.body_rate_frd_radps)
        if not (_valid_dt(dt_s) and ok and math.isfinite(target.thrust_n)):
            return self._last  # hold; integrator and filters untouched
        g = self.gains
        if self.saturation_source is not None:
            sat = self.saturation_source.saturation
            self._sat_positive = np.array(sat.positive[1:])
            self._sat_negative = np.array(sat.negative[1:])

        q_sp = target.q_frd_to_ned / np.linalg.norm(target.q_frd_to_ned)
        rate_sp = attitude_rate_setpoint(
            q, q_sp, self._att_p, g.mc_yaw_weight, self._rate_limit, target.body_rate_frd_radps
        )

        # D acts on the measured angular acceleration (differentiated gyro, low-passed).
        if self._rate_prev is not None:
            alpha = _lowpass_alpha(g.imu_dgyro_cutoff, dt_s)
            self._angular_accel += alpha * ((omega - self._rate_prev) / dt_s - self._angular_accel)
        self._rate_prev = omega.copy()

        rate_error = rate_sp - omega
        torque_n = self._rate_p * rate_error + self._rate_int - self._rate_d * self._angular_accel
        self._update_integral(rate_error, dt_s)
        self._rate_sp = rate_sp
        self._last = Wrench(max(float(target.thrust_n), 0.0), torque_n * self.torque_unit_nm)
        return self._last

    def _update_integral(self, rate_error: np.ndarray, dt_s: float) -> None:
        """PX4 ``RateControl::updateIntegral``."""
        error = rate_error.copy()
        # Do not integrate further into a saturated direction.
        error[self._sat_positive] = np.minimum(error[self._sat_positive], 0.0)
        error[self._sat_negative] = np.maximum(error[self._sat_negative], 0.0)
        # Less I with large rate errors (avoids bounce-back after flips), as PX4: 400 deg/s.
        i_factor = np.maximum(0.0, 1.0 - (error / math.radians(400.0)) ** 2)
        rate_int = self._rate_int + i_factor * self._rate_i * error * dt_s
        self._rate_int = np.where(
            np.isfinite(rate_int), np.clip(rate_int, -self._int_lim, self._int_lim), self._rate_int
        )


def pid_controller(airframe: Airframe, gains: PidGains | None = None) -> Cascade:
    """PX4's cascade on ``airframe``; the rate loop reads the cascade allocator's saturation."""
    gains = gains or PidGains()
    allocator = Allocator(airframe)
    return Cascade(
        PidPosition(airframe, gains),
        PidAttitude(airframe, gains, saturation_source=allocator),
        allocator,
        airframe.hover_rotor_speed_radps,
    )
