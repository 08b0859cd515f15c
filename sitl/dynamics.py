"""Quadrotor rigid-body dynamics on a flat state vector, compiled with numba.

One kernel serves both the single-vehicle plant and the batched stepper, so the two give
bit-identical trajectories. The model is the thesis's Newton–Euler quadrotor (equations
3.13–3.25) rewritten in NED/FRD with the corrections of DESIGN.md:

- translation (3.13, 3.21 corrected): m v̇ = R(q) [0, 0, -T f_GE]ᵀ + m g e_D + R(q) F_drag + F_ext,
  with the standard body-to-world rotation R(q) of the unit quaternion;
- thrust and drag torque per rotor (3.14, 3.22): T_i = k_f ω_i², Q_i = k_m ω_i²;
- ground effect (3.16 corrected, Cheeseman & Bennett 1955): T_IGE/T_OGE = 1/(1-(R/4z)²) for
  0.5R <= z <= 6R, rescaled so it is continuous and exactly 1 at 6R;
- drag on airspeed v - v_wind (3.19, linear and quadratic): F_b = -c₁ v_b - c₂ |v_b| v_b;
- rotation (3.24 in full): J ω̇ = τ - ω × Jω - ω × h_r - c_rot ω, with the rotors' angular
  momentum h_r = -J_r Σ sᵢ ωᵢ e_z and the reaction torque J_r Σ sᵢ ω̇ᵢ of spinning them up;
- attitude kinematics: q̇ = ½ q ⊗ (0, ω);
- first-order motors with separate spin-up and spin-down time constants and speed limits;
- ground contact: at or below ground level with the net force pushing down, the ground holds
  the vehicle still (no sinking, no bouncing); after a step that ends below ground the vehicle
  is put back on it, stopped and levelled (the landing gear levels it), keeping its heading.

State layout (float64, length ``STATE_SIZE``): position NED (m), velocity NED (m/s),
quaternion FRD→NED [w, x, y, z], body rates FRD (rad/s), rotor speeds (rad/s, PX4 order).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from flightstack.airframe import STANDARD_GRAVITY_MPS2, Airframe

POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)
ROTORS = slice(13, 17)
STATE_SIZE = 17
NUM_ROTORS = 4
STATE_NAMES = (
    "pos_n_m", "pos_e_m", "pos_d_m", "vel_n_mps", "vel_e_mps", "vel_d_mps",
    "q_w", "q_x", "q_y", "q_z", "omega_x_radps", "omega_y_radps", "omega_z_radps",
    "rotor1_radps", "rotor2_radps", "rotor3_radps", "rotor4_radps",
)  # fmt: skip

# Indices into the flat parameter vector built by ``pack_params``.
P_MASS, P_JX, P_JY, P_JZ, P_KF, P_KM, P_JR = 0, 1, 2, 3, 4, 5, 6
P_TAU_UP, P_TAU_DOWN, P_W_MIN, P_W_MAX = 7, 8, 9, 10
P_RADIUS, P_ROTOR_HEIGHT, P_GRAVITY, P_GROUND_D, P_GROUND_EFFECT = 11, 12, 13, 14, 15
P_C_LIN, P_C_QUAD, P_C_ROT = 16, 19, 22
P_ROTOR_GEOMETRY = 25  # x_i, y_i, spin_i for each rotor
PARAM_SIZE = P_ROTOR_GEOMETRY + 3 * NUM_ROTORS

GROUND_EFFECT_MIN_HEIGHT = 0.5  # rotor radii; Cheeseman–Bennett is not valid closer
GROUND_EFFECT_MAX_HEIGHT = 6.0  # rotor radii; thesis §3.3: "up to z = 6R"


def pack_params(
    airframe: Airframe,
    gravity_mps2: float = STANDARD_GRAVITY_MPS2,
    ground_down_m: float = 0.0,
    ground_effect: bool = True,
) -> np.ndarray:
    """The airframe as the flat float vector the kernel reads."""
    if len(airframe.rotors) != NUM_ROTORS:
        raise ValueError(
            f"the plant models {NUM_ROTORS} rotors, airframe has {len(airframe.rotors)}"
        )
    p = np.zeros(PARAM_SIZE)
    p[P_MASS] = airframe.mass_kg
    p[P_JX : P_JZ + 1] = airframe.inertia_kgm2
    p[P_KF] = airframe.thrust_coefficient
    p[P_KM] = airframe.torque_coefficient
    p[P_JR] = airframe.rotor_inertia_kgm2
    p[P_TAU_UP] = airframe.motor_time_constant_up_s
    p[P_TAU_DOWN] = airframe.motor_time_constant_down_s
    p[P_W_MIN] = airframe.rotor_speed_min_radps
    p[P_W_MAX] = airframe.rotor_speed_max_radps
    p[P_RADIUS] = airframe.rotor_radius_m
    p[P_ROTOR_HEIGHT] = airframe.rotor_height_above_ground_m
    p[P_GRAVITY] = gravity_mps2
    p[P_GROUND_D] = ground_down_m
    p[P_GROUND_EFFECT] = 1.0 if ground_effect else 0.0
    p[P_C_LIN : P_C_LIN + 3] = airframe.linear_drag_nspm
    p[P_C_QUAD : P_C_QUAD + 3] = airframe.quadratic_drag_ns2pm2
    p[P_C_ROT : P_C_ROT + 3] = airframe.rotational_drag_nmspr
    for i, rotor in enumerate(airframe.rotors):
        base = P_ROTOR_GEOMETRY + 3 * i
        p[base : base + 3] = (rotor.position_frd_m[0], rotor.position_frd_m[1], rotor.spin)
    return p


def hover_state(
    airframe: Airframe, pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """A level state at ``pos_ned_m`` with the rotors at hover speed."""
    x = np.zeros(STATE_SIZE)
    x[POS] = pos_ned_m
    x[QUAT] = (1.0, 0.0, 0.0, 0.0)
    x[ROTORS] = airframe.hover_rotor_speed_radps
    return x


@njit(cache=True, inline="always")
def ground_effect_factor(rotor_height_m: float, rotor_radius_m: float) -> float:
    """Thrust gain near the ground (Cheeseman–Bennett), continuous and 1 above 6R."""
    z = max(rotor_height_m, GROUND_EFFECT_MIN_HEIGHT * rotor_radius_m)
    if z >= GROUND_EFFECT_MAX_HEIGHT * rotor_radius_m:
        return 1.0
    far = (1.0 / (4.0 * GROUND_EFFECT_MAX_HEIGHT)) ** 2
    ratio = rotor_radius_m / (4.0 * z)
    return (1.0 - far) / (1.0 - ratio * ratio)


@njit(cache=True)
def derivative(x, rotor_cmd, wind_ned, force_ext_ned, p, dx):
    """Write ẋ into ``dx`` for state ``x``, rotor speed commands (rad/s), wind and force."""
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]

    # Body-to-world rotation of the unit quaternion.
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)

    # Motors, and the forces and moments of the rotors.
    kf, km, jr = p[P_KF], p[P_KM], p[P_JR]
    w_min, w_max = p[P_W_MIN], p[P_W_MAX]
    thrust = 0.0
    tau_x = 0.0
    tau_y = 0.0
    tau_z = 0.0
    spin_momentum = 0.0
    for i in range(NUM_ROTORS):
        w = x[13 + i]
        cmd = min(max(rotor_cmd[i], w_min), w_max)
        tau_motor = p[P_TAU_UP] if cmd > w else p[P_TAU_DOWN]
        w_dot = (cmd - w) / tau_motor
        dx[13 + i] = w_dot
        base = P_ROTOR_GEOMETRY + 3 * i
        rx, ry, spin = p[base], p[base + 1], p[base + 2]
        t_i = kf * w * w
        thrust += t_i
        tau_x -= ry * t_i
        tau_y += rx * t_i
        tau_z += spin * (km * w * w + jr * w_dot)
        spin_momentum += spin * w

    if p[P_GROUND_EFFECT] > 0.0:
        rotor_height = (p[P_GROUND_D] - x[2]) + p[P_ROTOR_HEIGHT]
        gain = ground_effect_factor(rotor_height, p[P_RADIUS])
        thrust *= gain
        tau_x *= gain
        tau_y *= gain

    # Drag on the air-relative velocity, in body axes.
    ax_ = x[3] - wind_ned[0]
    ay_ = x[4] - wind_ned[1]
    az_ = x[5] - wind_ned[2]
    vbx = r00 * ax_ + r10 * ay_ + r20 * az_
    vby = r01 * ax_ + r11 * ay_ + r21 * az_
    vbz = r02 * ax_ + r12 * ay_ + r22 * az_
    airspeed = math.sqrt(vbx * vbx + vby * vby + vbz * vbz)
    fbx = -(p[P_C_LIN] + p[P_C_QUAD] * airspeed) * vbx
    fby = -(p[P_C_LIN + 1] + p[P_C_QUAD + 1] * airspeed) * vby
    fbz = -(p[P_C_LIN + 2] + p[P_C_QUAD + 2] * airspeed) * vbz - thrust

    m = p[P_MASS]
    fn = r00 * fbx + r01 * fby + r02 * fbz + force_ext_ned[0]
    fe = r10 * fbx + r11 * fby + r12 * fbz + force_ext_ned[1]
    fd = r20 * fbx + r21 * fby + r22 * fbz + force_ext_ned[2] + m * p[P_GRAVITY]

    # Rigid-body rotation with the rotors' gyroscopic moment.
    jx, jy, jz = p[P_JX], p[P_JY], p[P_JZ]
    h_rz = -jr * spin_momentum
    mx = tau_x - (wy * (jz * wz) - wz * (jy * wy)) - wy * h_rz - p[P_C_ROT] * wx
    my = tau_y - (wz * (jx * wx) - wx * (jz * wz)) + wx * h_rz - p[P_C_ROT + 1] * wy
    mz = tau_z - (wx * (jy * wy) - wy * (jx * wx)) - p[P_C_ROT + 2] * wz

    on_ground = x[2] >= p[P_GROUND_D] and fd >= 0.0 and x[5] >= 0.0
    if on_ground:
        # The ground's reaction and friction cancel every force and moment.
        dx[0] = 0.0
        dx[1] = 0.0
        dx[2] = 0.0
        for k in range(3, 13):
            dx[k] = 0.0
        return
    dx[0] = x[3]
    dx[1] = x[4]
    dx[2] = x[5]
    dx[3] = fn / m
    dx[4] = fe / m
    dx[5] = fd / m
    dx[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    dx[10] = mx / jx
    dx[11] = my / jy
    dx[12] = mz / jz


@njit(cache=True, inline="always")
def _settle_on_ground(x, p):
    """Put a vehicle that ended a step below ground back on it: stopped, level, same heading."""
    if x[2] <= p[P_GROUND_D]:
        return
    x[2] = p[P_GROUND_D]
    for k in range(3, 6):
        x[k] = 0.0
    for k in range(10, 13):
        x[k] = 0.0
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    x[6] = math.cos(0.5 * yaw)
    x[7] = 0.0
    x[8] = 0.0
    x[9] = math.sin(0.5 * yaw)


@njit(cache=True)
def rk4_step(x, rotor_cmd, wind_ned, force_ext_ned, p, dt, scratch):
    """Advance ``x`` in place by one RK4 step with inputs held; returns 0 or 1 + the index
    of the first non-finite state component. ``scratch`` is a (5, STATE_SIZE) work array."""
    k1, k2, k3, k4, xt = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    n = x.shape[0]
    derivative(x, rotor_cmd, wind_ned, force_ext_ned, p, k1)
    for k in range(n):
        xt[k] = x[k] + 0.5 * dt * k1[k]
    derivative(xt, rotor_cmd, wind_ned, force_ext_ned, p, k2)
    for k in range(n):
        xt[k] = x[k] + 0.5 * dt * k2[k]
    derivative(xt, rotor_cmd, wind_ned, force_ext_ned, p, k3)
    for k in range(n):
        xt[k] = x[k] + dt * k3[k]
    derivative(xt, rotor_cmd, wind_ned, force_ext_ned, p, k4)
    for k in range(n):
        x[k] += dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
    norm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for k in range(6, 10):
        x[k] /= norm
    _settle_on_ground(x, p)
    for k in range(n):
        if not math.isfinite(x[k]):
            return k + 1
    return 0


@njit(cache=True)
def rk4_steps(x, rotor_cmd, wind_ned, force_ext_ned, p, dt, steps, scratch, imu_sums):
    """``steps`` RK4 steps with the inputs held, for the stretch between two control cycles.

    After each step its specific force (the step's mean acceleration, as an IMU's delta
    velocity measures it) is added to ``imu_sums[0:3]`` and the body rate to
    ``imu_sums[3:6]``. Returns 0, or (as ``rk4_step``) 1 + the index of the first
    non-finite component, at the first step that diverges.
    """
    dv = np.empty(STATE_SIZE)
    for _ in range(steps):
        v0, v1, v2 = x[3], x[4], x[5]
        bad = rk4_step(x, rotor_cmd, wind_ned, force_ext_ned, p, dt, scratch)
        if bad:
            return bad
        dv[3] = (x[3] - v0) / dt
        dv[4] = (x[4] - v1) / dt
        dv[5] = (x[5] - v2) / dt
        f = specific_force_frd(x, dv, p)
        for k in range(3):
            imu_sums[k] += f[k]
            imu_sums[3 + k] += x[10 + k]
    return 0


@njit(cache=True, parallel=True)
def rk4_step_batch(states, rotor_cmds, winds_ned, forces_ned, p, dt, scratch, status):
    """``rk4_step`` for each row of ``states`` (N, STATE_SIZE), in parallel over vehicles."""
    for i in prange(states.shape[0]):
        status[i] = rk4_step(
            states[i], rotor_cmds[i], winds_ned[i], forces_ned[i], p, dt, scratch[i]
        )


@njit(cache=True)
def specific_force_frd(x, dx, p):
    """What an ideal accelerometer reads: R(q)ᵀ (v̇ - g e_D), in m/s² (FRD)."""
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    an, ae, ad = dx[3], dx[4], dx[5] - p[P_GRAVITY]
    return np.array(
        [
            (1 - 2 * (qy * qy + qz * qz)) * an
            + 2 * (qx * qy + qw * qz) * ae
            + 2 * (qx * qz - qw * qy) * ad,
            2 * (qx * qy - qw * qz) * an
            + (1 - 2 * (qx * qx + qz * qz)) * ae
            + 2 * (qy * qz + qw * qx) * ad,
            2 * (qx * qz + qw * qy) * an
            + 2 * (qy * qz - qw * qx) * ae
            + (1 - 2 * (qx * qx + qy * qy)) * ad,
        ]
    )
