"""Geometric tracking control on SE(3): Lee, Leok, McClamroch, "Geometric tracking control of
a quadrotor UAV on SE(3)", IEEE CDC 2010.

The paper's frames are already z-down (e₃ points down, thrust along -R e₃), so its
equations hold unchanged in NED/FRD with R = R(q_frd_to_ned):

- force (paper eq. 15–16): F = -k_x e_x - k_v e_v - m g e₃ + m ẍ_d, with e_x = x - x_d,
  e_v = v - v_d; b₃d = -F/‖F‖, thrust f = -F · R e₃;
- desired rotation (eq. 17–18): b₃d with the heading b₁d = (cos ψ_d, sin ψ_d, 0) projected
  (``geometry.desired_attitude``);
- desired body rate from the reference jerk (differentiating -f b₃d = m(ẍ_d - g e₃)):
  Ω_d,x = (m/f) ȷ·b₂d, Ω_d,y = -(m/f) ȷ·b₁d, and Ω_d,z from keeping b₂d ⊥ the heading
  (feedback terms are not differentiated); Ω̇_d is taken as zero (no snap);
- moment (eq. 19–21): e_R = ½ (R_dᵀR - RᵀR_d)^∨, e_Ω = Ω - RᵀR_d Ω_d,
  M = -k_R e_R - k_Ω e_Ω + Ω × JΩ - J (Ω̂ RᵀR_d Ω_d - RᵀR_d Ω̇_d).

Gains are per unit mass (k_x = m·kx, k_v = m·kv) and per unit inertia (k_R = J·kr,
k_Ω = J·kw), so one set serves every airframe. Three additions the paper does not have, for
a vehicle that takes off from the ground and flies in wind: the commanded acceleration is
tilt-limited (``geometry.limit_tilt``); the thrust never drops below ``min_thrust_fraction``
of the maximum (else a vehicle tilted past 90° gets f = 0 and no torque to right itself);
and an optional bounded integral of e_x (``ki``, the integral term of Goodarzi, Lee, Lee,
"Geometric nonlinear PID control of a quadrotor UAV on SE(3)", ECC 2013), off by default so
the defaults are the 2010 law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from flightstack.airframe import Airframe
from flightstack.allocation import Allocator
from flightstack.checks import all_finite
from flightstack.controllers import AttitudeTarget, Cascade, Wrench
from flightstack.controllers.geometry import GRAVITY_NED, desired_attitude, limit_tilt
from flightstack.frames import quat_to_dcm
from flightstack.reference import Setpoint
from flightstack.state import VehicleState

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class Se3Gains:
    """Gains of the geometric controller, normalised by mass (kx, kv, ki) and inertia (kr, kw).

    ``kx`` 1/s², ``kv`` 1/s, ``ki`` 1/s³ on the position error integral whose acceleration is
    bounded by ``integral_limit_mps2``; ``kr`` 1/s², ``kw`` 1/s per body axis.
    ``min_thrust_fraction`` of the maximum thrust is always asked for (like PX4's
    ``MPC_THR_MIN``): with the paper's f = -F·Re₃ a vehicle tilted past 90° gets no thrust,
    and with no thrust the allocator (thrust never raised) has no torque to right it.
    """

    kx: Vector3 = (25.0, 25.0, 30.0)
    kv: Vector3 = (10.0, 10.0, 12.0)
    kr: Vector3 = (225.0, 225.0, 60.0)
    kw: Vector3 = (30.0, 30.0, 12.0)
    ki: Vector3 = (0.0, 0.0, 0.0)
    integral_limit_mps2: float = 3.0
    max_tilt_rad: float = math.radians(45.0)
    min_thrust_fraction: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            items = value if isinstance(value, tuple) else (value,)
            if isinstance(value, tuple) and len(value) != 3:
                raise ValueError(f"{f.name} must have 3 components, got {value!r}")
            for v in items:
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise ValueError(f"{f.name} must be finite numbers, got {value!r}")
            strict = f.name in ("kx", "kv", "kr", "kw", "max_tilt_rad")
            if any(v <= 0.0 if strict else v < 0.0 for v in items):
                relation = "> 0" if strict else ">= 0"
                raise ValueError(f"{f.name} must be {relation}, got {value!r}")
        if self.max_tilt_rad >= math.pi / 2:
            raise ValueError(f"max_tilt_rad must be < pi/2, got {self.max_tilt_rad!r}")
        if self.min_thrust_fraction >= 0.5:
            raise ValueError(f"min_thrust_fraction must be < 0.5, got {self.min_thrust_fraction!r}")


def vee(m: np.ndarray) -> np.ndarray:
    """The vector of a skew-symmetric matrix (inverse of the hat map)."""
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def attitude_errors(
    r: np.ndarray, r_d: np.ndarray, omega: np.ndarray, omega_d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(e_R, e_Ω) of Lee et al. 2010 eq. 19–20, both in the current body frame."""
    e_r = 0.5 * vee(r_d.T @ r - r.T @ r_d)
    return e_r, omega - r.T @ (r_d @ omega_d)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (``np.cross`` costs ~10 µs of dispatch per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _valid_dt(dt_s: float) -> bool:
    return isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0.0


class Se3Position:
    """Force and desired attitude (eq. 15–18) with the jerk-derived body-rate feed-forward."""

    def __init__(self, airframe: Airframe, gains: Se3Gains | None = None) -> None:
        self.gains = g = gains or Se3Gains()
        self.mass_kg = airframe.mass_kg
        self._min_thrust_n = g.min_thrust_fraction * airframe.max_thrust_n
        self._kx, self._kv, self._ki = np.array(g.kx), np.array(g.kv), np.array(g.ki)
        self._hover_target = AttitudeTarget(np.array([1.0, 0.0, 0.0, 0.0]), airframe.weight_n)
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(3)  # acceleration, m/s²
        self._last = self._hover_target

    @property
    def diagnostics(self) -> dict[str, float | np.ndarray]:
        return {"se3_pos_integral_mps2": self._integral.copy()}

    def update(self, estimate: VehicleState, setpoint: Setpoint, dt_s: float) -> AttitudeTarget:
        sp = setpoint
        arrays = (
            estimate.pos_ned_m, estimate.vel_ned_mps, estimate.q_frd_to_ned,
            sp.pos_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2, sp.jerk_ned_mps3,
        )  # fmt: skip
        yaw_ok = math.isfinite(sp.yaw_rad) and math.isfinite(sp.yaw_rate_radps)
        if not (_valid_dt(dt_s) and yaw_ok and all_finite(*arrays)):
            return self._last  # hold; the integral is untouched
        e_x = estimate.pos_ned_m - sp.pos_ned_m
        e_v = estimate.vel_ned_mps - sp.vel_ned_mps
        if self._ki.any():
            lim = self.gains.integral_limit_mps2
            self._integral = np.clip(self._integral + self._ki * e_x * dt_s, -lim, lim)
        acc = sp.acc_ned_mps2 - self._kx * e_x - self._kv * e_v - self._integral
        force = self.mass_kg * (limit_tilt(acc, self.gains.max_tilt_rad) - GRAVITY_NED)
        q_d = desired_attitude(force, sp.yaw_rad)
        r_d = quat_to_dcm(q_d)
        body_z = quat_to_dcm(estimate.q_frd_to_ned)[:, 2]
        thrust = max(float(-force @ body_z), self._min_thrust_n)
        # Ω_d from the jerk: -ḟ b₃ - f ḃ₃ = m ȷ with ḃ₃ = Ω_y b₁ - Ω_x b₂ (z-down frame).
        scale = self.mass_kg / float(np.linalg.norm(force))
        jerk = sp.jerk_ned_mps3
        omega_x = scale * float(jerk @ r_d[:, 1])
        omega_y = -scale * float(jerk @ r_d[:, 0])
        # Ω_z keeps b₂d ⊥ x_c = (cos ψ, sin ψ, 0) (the construction of desired_attitude):
        # d/dt (b₂·x_c) = 0 with ḃ₂ = -Ω_z b₁ + Ω_x b₃ and ẋ_c = ψ̇ y_c.
        c, s = math.cos(sp.yaw_rad), math.sin(sp.yaw_rad)
        b1_x = r_d[0, 0] * c + r_d[1, 0] * s
        if abs(b1_x) > 1e-6:
            b3_x = r_d[0, 2] * c + r_d[1, 2] * s
            b2_y = -r_d[0, 1] * s + r_d[1, 1] * c
            omega_z = (omega_x * b3_x + sp.yaw_rate_radps * b2_y) / b1_x
        else:  # heading axis vertical in the body: no unique yaw, use the level-flight value
            omega_z = sp.yaw_rate_radps * r_d[2, 2]
        omega_d = np.array([omega_x, omega_y, omega_z])
        self._last = AttitudeTarget(q_d, thrust, omega_d)
        return self._last


class Se3Attitude:
    """The moment of Lee et al. 2010 eq. 21 (Ω̇_d = 0) with the target's thrust."""

    def __init__(self, airframe: Airframe, gains: Se3Gains | None = None) -> None:
        self.gains = g = gains or Se3Gains()
        self.inertia = np.array(airframe.inertia_kgm2)
        self._k_r = self.inertia * np.array(g.kr)
        self._k_w = self.inertia * np.array(g.kw)
        self._hover_wrench = Wrench(airframe.weight_n, np.zeros(3))
        self.reset()

    def reset(self) -> None:
        self._e_r = np.zeros(3)
        self._last = self._hover_wrench

    @property
    def diagnostics(self) -> dict[str, float | np.ndarray]:
        return {"se3_e_r": self._e_r.copy()}

    def update(self, estimate: VehicleState, target: AttitudeTarget, dt_s: float) -> Wrench:
        omega = estimate.omega_frd_radps
        ok = all_finite(
            estimate.q_frd_to_ned, omega, target.q_frd_to_ned, target.body_rate_frd_radps
        )
        if not (_valid_dt(dt_s) and ok and math.isfinite(target.thrust_n)):
            return self._last
        r = quat_to_dcm(estimate.q_frd_to_ned / np.linalg.norm(estimate.q_frd_to_ned))
        r_d = quat_to_dcm(target.q_frd_to_ned / np.linalg.norm(target.q_frd_to_ned))
        omega_d = target.body_rate_frd_radps
        e_r, e_w = attitude_errors(r, r_d, omega, omega_d)
        j = self.inertia
        omega_d_body = r.T @ (r_d @ omega_d)
        moment = (
            -self._k_r * e_r
            - self._k_w * e_w
            + cross(omega, j * omega)
            - j * cross(omega, omega_d_body)  # J Ω̂ RᵀR_d Ω_d; the Ω̇_d term is zero
        )
        self._e_r = e_r
        self._last = Wrench(max(float(target.thrust_n), 0.0), moment)
        return self._last


def se3_controller(airframe: Airframe, gains: Se3Gains | None = None) -> Cascade:
    """The SE(3) position and attitude laws with the airframe's allocator."""
    gains = gains or Se3Gains()
    return Cascade(
        Se3Position(airframe, gains),
        Se3Attitude(airframe, gains),
        Allocator(airframe),
        airframe.hover_rotor_speed_radps,
    )
