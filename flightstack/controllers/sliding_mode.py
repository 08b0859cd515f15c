"""Sliding-mode position and quaternion-attitude control (thesis §4.2–4.3): SMC and ASMC.

One surface/law code path (``SurfaceChannels``) serves both loops and every switching law.
Per channel, with the tracking error e = x_d - x (thesis 4.9):

    S = a e + ė                                          (4.10, 4.15, 4.20, 4.25, 4.30, 4.35)
    Ṡ = a ė + ë = -k·ψ(S, Ṡ) - (d - d̂)                  (4.11 with a disturbance d)

and the control solves that for the channel's second derivative. ``ψ`` is the switching
law's shape: sign(S) or sat(S/φ) for the classical SMC (``FixedGain``), the fuzzy surface of
Table 4.1 for the ASMC (``FuzzyAdaptiveGain``; reading in ``flightstack.controllers.fuzzy``).

Position (outer loop, 4.8–4.22). Design model m ẍ = U - C_d ẋ (+ gravity and disturbance).
With 4.12 corrected (k scaled by m, DESIGN.md) and converted once to NED, where gravity is
+g along D and the rotors push along body -z:

    U = m (ẍ_d + a ė + k ψ - d̂) + C_d ẋ,     thrust force F = U - m g e_D,

so F is what the rotors must deliver; C_d ẋ uses the airframe's linear drag in body axes.
The desired attitude points the thrust axis along F at the reference heading (4.5–4.7 as
corrected: ``geometry.desired_attitude``), with U1 = F projected on the current thrust axis.
The body-rate feed-forward follows from the reference jerk (ḞF ≈ m·jerk) and yaw rate.

Attitude (inner loop, 4.23–4.37), read on the error quaternion. With q̂ the estimate and q_d
the target, q_e = q̂⁻¹ ⊗ q_d (shortest way, body FRD axes) and the channel errors are its
vector part, e = (q_e1, q_e2, q_e3): near the target these are the thesis's q_id - q_i in
body axes. The thesis's design model q̈_i = U/(2J) - (C/J) q̇_i rests on q̇ ≈ ω/2, so
ė = (ω_d - ω)/2 with ω_d the target's body-rate feed-forward, and solving 4.26 for the
torque (k scaled by 2J as 4.12 is by m, ω̇_d taken as 0) and adding the rigid-body terms
the thesis neglects:

    τ = 2 J (a ė + k ψ - d̂) + ω × J ω + C_r ω.

Disturbance rejection. A steady 5 m/s wind puts ~1.4 m/s² of drag on the Iris, which a
smooth switching term could only hold with a standing surface offset (i.e. a position error)
and a sign term only by chattering. Each channel therefore carries a disturbance estimate
d̂ in its equivalent control, adapted by the Lyapunov-derived law

    d̂̇ = -γ_d S   (|d̂| ≤ d_max),   V = S²/2 + (d - d̂)²/(2 γ_d),   V̇ = -k S ψ   (d constant),

so the reaching law, and the thesis's proof, are unchanged: it is still a sliding-mode law
(an integral sliding mode in disguise: d̂ = -γ_d ∫S), and the switching term is left to the
varying part of the disturbance, which lets k stay small and smooth. Adaptation is frozen
while the loop's output saturates (tilt limit, approach-speed cap), so takeoff does not
wind it up. The ASMC uses it; the classical SMC (the thesis's comparison) does not.

Non-finite inputs: each loop holds its last valid output and leaves its state untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Protocol

import numpy as np

from flightstack.airframe import Airframe
from flightstack.allocation import Allocator
from flightstack.checks import all_finite
from flightstack.controllers import AttitudeTarget, Cascade, Wrench
from flightstack.controllers import kernels as kn
from flightstack.controllers.actuation import attitude_rotor_speeds
from flightstack.controllers.fuzzy import FuzzySystem
from flightstack.controllers.geometry import (
    GRAVITY_NED,
    attitude_error_frd,
    desired_attitude,
    limit_tilt,
)
from flightstack.frames import quat_to_dcm
from flightstack.reference import Setpoint
from flightstack.state import VehicleState

Vec3 = tuple[float, float, float]
_E_DOWN = np.array([0.0, 0.0, 1.0])


def _check(name: str, values: object, minimum: float = 0.0, strict: bool = True) -> None:
    """Raise ValueError naming ``name[i]`` unless every item is finite and > (>=) minimum."""
    items = values if isinstance(values, tuple | list) else (values,)
    for i, v in enumerate(items):
        label = f"{name}[{i}]" if isinstance(values, tuple | list) else name
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        ok = ok and (v > minimum if strict else v >= minimum)
        if not ok:
            relation = ">" if strict else ">="
            raise ValueError(f"{label} must be finite and {relation} {minimum:g}, got {v!r}")


def _check_len(name: str, values: object, n: int) -> None:
    if not (isinstance(values, tuple | list) and len(values) == n):
        raise ValueError(f"{name} must be a tuple of {n} numbers, got {values!r}")


# --- switching laws ----------------------------------------------------------------------------


class SwitchingLaw(Protocol):
    """The switching term k·ψ(S, Ṡ) of one loop's channels and the law's own state.

    ``state`` is a (rows, channels) array; row 0 is the switching gain k, which the loops
    report in their diagnostics.
    """

    def validate(self, name: str, channels: int) -> None: ...

    def initial_state(self) -> np.ndarray: ...

    def step(
        self, s: np.ndarray, s_dot: np.ndarray, state: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(switching term k·ψ, the state after ``dt_s``)."""
        ...


@dataclass(frozen=True)
class FixedGain:
    """Classical SMC (4.11): k·sign(S), or k·sat(S/φ) with a boundary layer φ per channel."""

    k: Vec3
    boundary_layer: Vec3 | None = None

    def validate(self, name: str, channels: int = 3) -> None:
        _check_len(f"{name}.k", self.k, channels)
        _check(f"{name}.k", self.k)
        if self.boundary_layer is not None:
            _check_len(f"{name}.boundary_layer", self.boundary_layer, channels)
            _check(f"{name}.boundary_layer", self.boundary_layer)

    def initial_state(self) -> np.ndarray:
        return np.array([self.k], dtype=float)

    def step(
        self, s: np.ndarray, s_dot: np.ndarray, state: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.boundary_layer is None:
            shape = np.sign(s)
        else:
            shape = np.clip(s / np.asarray(self.boundary_layer), -1.0, 1.0)
        return state[0] * shape, state


@dataclass(frozen=True)
class FuzzyAdaptiveGain:
    """The ASMC switching term: fuzzy shape ψ (Table 4.1) times an adaptive magnitude k.

    ψ = ``FuzzySystem.switching`` on (S / s_scale, Ṡ / sdot_scale); the magnitude follows

        k̇ = rate · |S| / s_scale - leak · (k - k0),   k clamped to [k_min, k_max], k_min > 0,

    so k grows while the surface is held away from zero (a persistent disturbance) and leaks
    back to k0 once it is reached, and the proof's k > 0 holds at all times.
    """

    k0: Vec3
    k_min: Vec3
    k_max: Vec3
    rate: Vec3  # per second per unit of normalised |S|
    leak_per_s: Vec3
    s_scale: Vec3  # |S| mapped to 1 on the fuzzy universe [-1.5, 1.5]
    sdot_scale: Vec3
    fuzzy: FuzzySystem = field(default_factory=FuzzySystem, compare=False, repr=False)

    def validate(self, name: str, channels: int = 3) -> None:
        for f in ("k0", "k_min", "k_max", "rate", "leak_per_s", "s_scale", "sdot_scale"):
            _check_len(f"{name}.{f}", getattr(self, f), channels)
        _check(f"{name}.k_min", self.k_min)
        _check(f"{name}.rate", self.rate, strict=False)
        _check(f"{name}.leak_per_s", self.leak_per_s)
        _check(f"{name}.s_scale", self.s_scale)
        _check(f"{name}.sdot_scale", self.sdot_scale)
        for i in range(channels):
            _check(f"{name}.k0[{i}] (>= k_min)", self.k0[i], self.k_min[i], strict=False)
            _check(f"{name}.k_max[{i}] (>= k0)", self.k_max[i], self.k0[i], strict=False)

    def initial_state(self) -> np.ndarray:
        return np.array([self.k0], dtype=float)

    @cached_property
    def _arrays(self) -> dict[str, np.ndarray]:
        """The gains as arrays, converted once: this law runs six channels at 250 Hz."""
        names = ("k0", "k_min", "k_max", "rate", "leak_per_s", "s_scale", "sdot_scale")
        return {n: np.asarray(getattr(self, n), dtype=float) for n in names}

    def step(
        self, s: np.ndarray, s_dot: np.ndarray, state: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        c = self._arrays
        s_norm = s / c["s_scale"]
        shape = self.fuzzy.switching(s_norm, s_dot / c["sdot_scale"])
        k = state[0]
        k_dot = c["rate"] * np.abs(s_norm) - c["leak_per_s"] * (k - c["k0"])
        k_next = np.minimum(np.maximum(k + k_dot * dt_s, c["k_min"]), c["k_max"])
        # The term uses the gain of the start of the step (explicit Euler, causal).
        return k * shape, k_next[None, :]


# --- the shared surface / reaching-law core ------------------------------------------------------


@dataclass(frozen=True)
class SurfaceGains:
    """One loop's surface and disturbance-estimate gains (3 channels)."""

    slope: Vec3  # a in S = a e + ė, 1/s (thesis a1..a6 > 0)
    disturbance_rate: Vec3 = (0.0, 0.0, 0.0)  # γ_d, 0 disables the estimate
    disturbance_max: float = 0.0  # |d̂| bound, in the channel's ë units
    sdot_filter_s: float = 0.02  # time constant of the low-passed finite-difference Ṡ

    def validate(self, name: str) -> None:
        _check_len(f"{name}.slope", self.slope, 3)
        _check(f"{name}.slope", self.slope)
        _check_len(f"{name}.disturbance_rate", self.disturbance_rate, 3)
        _check(f"{name}.disturbance_rate", self.disturbance_rate, strict=False)
        _check(f"{name}.disturbance_max", self.disturbance_max, strict=False)
        _check(f"{name}.sdot_filter_s", self.sdot_filter_s, strict=False)


class SurfaceChannels:
    """S, a filtered Ṡ, the switching term and d̂ for a loop's channels: the one law both
    loops and all switching laws share.

    ``update`` returns the auxiliary control r = ṗ + k ψ - d̂ with S = p + ė (p = a e, or
    its capped value), so that setting the channel's ë-model to ``reference + r`` gives
    Ṡ = -k ψ - (d - d̂). Nothing is kept until ``commit``: a loop commits only once its
    output is finite, so one bad input cannot poison the state.
    """

    def __init__(self, gains: SurfaceGains, law: SwitchingLaw) -> None:
        self.gains = gains
        self.law = law
        self._rate = np.asarray(gains.disturbance_rate, dtype=float)
        tables = _kernel_tables(gains, law)
        #: The loops update through ``flightstack.controllers.kernels`` (same numbers, one
        #: compiled call) when the law is a known one; False forces this reference code.
        self.compiled = tables is not None
        fallback = _kernel_tables(gains, FixedGain(_ONES))
        assert fallback is not None
        #: The loop's fixed numbers as the kernels take them (``kernels`` module docstring).
        self.table: np.ndarray = tables if tables is not None else fallback
        self.reset()

    def reset(self) -> None:
        # One (4, 3) block, rows S, Ṡ, d̂, k (kernels' ``surf``); the attributes are views.
        self._state = np.zeros((4, 3))
        self.s = self._state[kn.ROW_S]
        self.s_dot = self._state[kn.ROW_SDOT]
        self.d_hat = self._state[kn.ROW_DHAT]
        initial = self.law.initial_state()
        if self.compiled:
            self._state[kn.ROW_K] = initial[0]
            self.law_state = self._state[kn.ROW_K :]
        else:
            self.law_state = initial
        self._primed = False
        self._pending: tuple[np.ndarray, ...] | None = None

    @property
    def gain(self) -> np.ndarray:
        return self.law_state[0].copy()

    def update(
        self, p: np.ndarray, p_dot: np.ndarray, e_dot: np.ndarray, dt_s: float, adapt: np.ndarray
    ) -> np.ndarray:
        s = p + e_dot
        if self._primed:
            alpha = dt_s / (self.gains.sdot_filter_s + dt_s)
            s_dot = self.s_dot + alpha * ((s - self.s) / dt_s - self.s_dot)
        else:
            s_dot = np.zeros(3)
        term, law_state = self.law.step(s, s_dot, self.law_state, dt_s)
        d_max = self.gains.disturbance_max
        d_hat = np.where(adapt, self.d_hat - self._rate * s * dt_s, self.d_hat)
        d_hat = np.minimum(np.maximum(d_hat, -d_max), d_max)
        self._pending = (s, s_dot, law_state, d_hat)
        return p_dot + term - self.d_hat

    def commit(self) -> None:
        if self._pending is not None:
            s, s_dot, law_state, d_hat = self._pending
            self.s[:] = s
            self.s_dot[:] = s_dot
            self.d_hat[:] = d_hat
            if self.law_state.shape == law_state.shape:
                self.law_state[...] = law_state
            else:
                self.law_state = law_state
            self._primed = True
            self._pending = None

    def committed(self) -> None:
        """A kernel committed ``_state`` in place."""
        self._primed = True
        self._pending = None

    def diagnostics(self, suffix: str) -> dict[str, np.ndarray]:
        return {
            f"s_{suffix}": self.s.copy(),
            f"k_{suffix}": self.gain,
            f"d_hat_{suffix}": self.d_hat.copy(),
        }


_ONES = (1.0, 1.0, 1.0)
_NO_FUZZY = FuzzySystem()


def _kernel_tables(gains: SurfaceGains, law: object) -> np.ndarray | None:
    """The ``table`` of ``flightstack.controllers.kernels`` for the surface and its law (the
    loop's own entries left zero); None for a law the kernels do not know."""
    rows = np.zeros((9, 3))
    scal = np.zeros(kn.N_SCAL)
    rows[kn.ROW_SLOPE] = gains.slope
    rows[kn.ROW_GAMMA] = gains.disturbance_rate
    scal[kn.SC_FILTER] = gains.sdot_filter_s
    scal[kn.SC_DMAX] = gains.disturbance_max
    fuzzy = _NO_FUZZY
    if type(law) is FuzzyAdaptiveGain:
        scal[kn.SC_LAW] = kn.LAW_FUZZY
        names = ("k0", "k_min", "k_max", "rate", "leak_per_s", "s_scale", "sdot_scale")
        for row, name in enumerate(names, start=kn.ROW_K0):
            rows[row] = getattr(law, name)
        fuzzy = law.fuzzy
        if not isinstance(fuzzy, FuzzySystem):
            return None
        scal[kn.SC_FMAX] = fuzzy.f_max
    elif type(law) is FixedGain:
        if law.boundary_layer is None:
            scal[kn.SC_LAW] = kn.LAW_SIGN
        else:
            scal[kn.SC_LAW] = kn.LAW_SAT
            rows[kn.ROW_LAYER] = law.boundary_layer
    else:
        return None
    grid = fuzzy._w_num.shape[0]
    scal[kn.SC_INV_TWO_VAR] = fuzzy._inv_two_var
    scal[kn.SC_GRID] = grid
    table = np.zeros(kn.table_size(grid))
    table[kn.AT_LAW : kn.AT_SCAL] = rows.ravel()
    table[kn.AT_SCAL : kn.AT_SCAL + kn.N_SCAL] = scal
    table[kn.AT_CENTRES : kn.AT_LABELS] = fuzzy.centres
    table[kn.AT_LABELS : kn.AT_OUT_MF] = fuzzy._cell_label
    fuzzy_tables = np.concatenate((fuzzy._out_mf.ravel(), fuzzy._w_num, fuzzy._w_den))
    table[kn.AT_OUT_MF : kn.AT_OUT_MF + fuzzy_tables.shape[0]] = fuzzy_tables  # then work space
    return table


# --- gains -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SlidingModeGains:
    """Both loops' gains. Position in m, m/s, m/s²; attitude in quaternion-error units, 1/s,
    1/s² (the torque is 2 J times those). Validated at construction; errors name the gain."""

    position: SurfaceGains
    attitude: SurfaceGains
    switching_pos: FixedGain | FuzzyAdaptiveGain
    switching_att: FixedGain | FuzzyAdaptiveGain
    max_approach_speed_mps: float = 3.0  # cap on a·e (PX4-like), so far targets are flown to
    max_tilt_rad: float = math.radians(35.0)

    def __post_init__(self) -> None:
        self.position.validate("gains.position")
        self.attitude.validate("gains.attitude")
        self.switching_pos.validate("gains.switching_pos", 3)
        self.switching_att.validate("gains.switching_att", 3)
        _check("gains.max_approach_speed_mps", self.max_approach_speed_mps)
        _check("gains.max_tilt_rad", self.max_tilt_rad)
        if not self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"gains.max_tilt_rad must be < pi/2, got {self.max_tilt_rad!r}")


def asmc_gains() -> SlidingModeGains:
    """Defaults of the ASMC on the Iris (tuned with true state, helix in 5 m/s wind)."""
    return SlidingModeGains(
        position=SurfaceGains(
            slope=(3.0, 3.0, 3.0),
            disturbance_rate=(8.0, 8.0, 8.0),  # with k0 below: a critically damped S loop
            disturbance_max=6.0,
            sdot_filter_s=0.05,
        ),
        attitude=SurfaceGains(
            slope=(14.0, 14.0, 6.0),
            disturbance_rate=(40.0, 40.0, 20.0),
            disturbance_max=20.0,
            sdot_filter_s=0.01,
        ),
        switching_pos=FuzzyAdaptiveGain(
            k0=(5.0, 5.0, 5.0),
            k_min=(1.0, 1.0, 1.0),
            k_max=(12.0, 12.0, 12.0),
            rate=(5.0, 5.0, 5.0),
            leak_per_s=(0.5, 0.5, 0.5),
            s_scale=(0.5, 0.5, 0.5),
            # A light Ṡ weight: Ṡ holds the vehicle's acceleration, and a heavy weight turns
            # the turbulence's rough part into rotor activity (3x the chattering index).
            sdot_scale=(15.0, 15.0, 15.0),
        ),
        switching_att=FuzzyAdaptiveGain(
            k0=(20.0, 20.0, 6.0),
            k_min=(5.0, 5.0, 2.0),
            k_max=(60.0, 60.0, 20.0),
            rate=(20.0, 20.0, 6.0),
            leak_per_s=(1.0, 1.0, 1.0),
            s_scale=(0.4, 0.4, 0.4),
            sdot_scale=(40.0, 40.0, 20.0),
        ),
        # Capping the approach speed (a·e) keeps a far target from winding the surface up:
        # the 1 m step then overshoots 0.5 % instead of 19 % (3 m/s), the helix is unchanged.
        max_approach_speed_mps=1.5,
    )


def smc_gains(boundary_layer: tuple[float, float] | None = None) -> SlidingModeGains:
    """Classical SMC (the thesis's comparison): fixed k, no disturbance estimate.

    ``boundary_layer`` = (φ_pos in m/s, φ_att in 1/s) for sat(S/φ); None for sign(S).
    """
    pos_layer = att_layer = None
    if boundary_layer is not None:
        _check_len("boundary_layer", boundary_layer, 2)
        _check("boundary_layer", boundary_layer)
        pos_layer = (boundary_layer[0],) * 3
        att_layer = (boundary_layer[1],) * 3
    return SlidingModeGains(
        position=SurfaceGains(slope=(3.0, 3.0, 3.0)),
        attitude=SurfaceGains(slope=(14.0, 14.0, 6.0), sdot_filter_s=0.01),
        # k_pos just above the 5 m/s wind's drag (1.4 m/s²); larger k chatters the tilt more.
        switching_pos=FixedGain(k=(1.5, 1.5, 1.5), boundary_layer=pos_layer),
        switching_att=FixedGain(k=(10.0, 10.0, 3.3), boundary_layer=att_layer),
    )


# --- the loops ------------------------------------------------------------------------------


class SlidingModePosition:
    """Outer loop: setpoint → AttitudeTarget by sliding mode on (N, E, D) (4.8–4.22, NED)."""

    def __init__(self, airframe: Airframe, gains: SlidingModeGains) -> None:
        self.mass_kg = airframe.mass_kg
        self.drag_nspm = np.array(airframe.linear_drag_nspm)
        self.weight_n = airframe.weight_n
        self.gains = gains
        self.surface = SurfaceChannels(gains.position, gains.switching_pos)
        table = self.surface.table  # the loop's own entries (``kernels.position_step``)
        table[kn.AT_SCAL + kn.SC_MASS] = self.mass_kg
        table[kn.AT_SCAL + kn.SC_VMAX] = gains.max_approach_speed_mps
        table[kn.AT_SCAL + kn.SC_TILT] = gains.max_tilt_rad
        table[kn.AT_VEC_A : kn.AT_VEC_A + 3] = self.drag_nspm
        self.reset()

    def reset(self) -> None:
        self.surface.reset()
        self._saturated = np.zeros(3, dtype=bool)
        self._last = AttitudeTarget(np.array([1.0, 0.0, 0.0, 0.0]), self.weight_n)

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self.surface.diagnostics("pos")

    def update(self, estimate: VehicleState, setpoint: Setpoint, dt_s: float) -> AttitudeTarget:
        surface = self.surface
        sp = setpoint
        # NumPy arrays (what the kernel takes), checked inline: no call per update.
        if surface.compiled and (
            type(estimate.pos_ned_m) is type(estimate.vel_ned_mps) is type(estimate.q_frd_to_ned)
            is type(sp.pos_ned_m) is type(sp.vel_ned_mps) is type(sp.acc_ned_mps2)
            is type(sp.jerk_ned_mps3) is np.ndarray
        ):  # fmt: skip
            q_d, rate_ff = np.empty(4), np.empty(3)
            try:
                thrust = kn.position_step(  # type: ignore[call-arg]  # numba's stub
                    estimate.pos_ned_m, estimate.vel_ned_mps, estimate.q_frd_to_ned,
                    setpoint.pos_ned_m, setpoint.vel_ned_mps, setpoint.acc_ned_mps2,
                    setpoint.jerk_ned_mps3, setpoint.yaw_rad, setpoint.yaw_rate_radps, dt_s,
                    surface._primed, self._saturated, surface._state, surface.table, q_d, rate_ff,
                )  # fmt: skip
            except TypeError:  # arrays numba cannot take (e.g. object dtype): the reference
                return self._update_reference(estimate, setpoint, dt_s)
            if math.isfinite(thrust):
                surface.committed()
                self._last = AttitudeTarget(q_d, thrust, rate_ff)
            return self._last
        return self._update_reference(estimate, setpoint, dt_s)

    def _update_reference(
        self, estimate: VehicleState, setpoint: Setpoint, dt_s: float
    ) -> AttitudeTarget:
        """The loop in NumPy, as ``kernels.position_step`` compiles it."""
        q = estimate.q_frd_to_ned
        inputs_ok = all_finite(
            estimate.pos_ned_m, estimate.vel_ned_mps, q, setpoint.pos_ned_m,
            setpoint.vel_ned_mps, setpoint.acc_ned_mps2, setpoint.jerk_ned_mps3,
            setpoint.yaw_rad, setpoint.yaw_rate_radps, dt_s,
        )  # fmt: skip
        if not (inputs_ok and dt_s > 0.0):
            return self._last
        g = self.gains
        a = np.asarray(g.position.slope)
        e = setpoint.pos_ned_m - estimate.pos_ned_m
        e_dot = setpoint.vel_ned_mps - estimate.vel_ned_mps
        # Cap a·e so that a far target is approached at a bounded speed; the capped part of
        # the surface has no ṗ and does not adapt d̂ (it is not a disturbance).
        p = np.clip(a * e, -g.max_approach_speed_mps, g.max_approach_speed_mps)
        capped = np.abs(a * e) > g.max_approach_speed_mps
        p_dot = np.where(capped, 0.0, a * e_dot)
        r = self.surface.update(p, p_dot, e_dot, dt_s, adapt=~(capped | self._saturated))
        rot = quat_to_dcm(q)
        # 4.8's C_d ẋ, with the airframe's linear drag acting in body axes.
        drag_comp = rot @ (self.drag_nspm * (rot.T @ estimate.vel_ned_mps)) / self.mass_kg
        acc = setpoint.acc_ned_mps2 + r + drag_comp
        acc_limited = limit_tilt(acc, g.max_tilt_rad)
        force = self.mass_kg * (acc_limited - GRAVITY_NED)
        thrust = max(float(-force @ rot[:, 2]), 0.0)  # what the current tilt can deliver
        q_d = desired_attitude(force, setpoint.yaw_rad)
        rate_ff = self._rate_feed_forward(force, q_d, setpoint)
        if not (all_finite(q_d, thrust, rate_ff) and np.isfinite(r).all()):
            return self._last
        self.surface.commit()
        saturated = np.abs(acc_limited - acc) > 1e-9
        if saturated[:2].any():  # a tilt limit cuts both horizontal axes together
            saturated[:2] = True
        self._saturated = saturated
        self._last = AttitudeTarget(q_d, thrust, rate_ff)
        return self._last

    def _rate_feed_forward(
        self, force: np.ndarray, q_d: np.ndarray, setpoint: Setpoint
    ) -> np.ndarray:
        """Body rates of the desired attitude from the reference jerk and yaw rate.

        b3 = -F/|F| with Ḟ ≈ m·jerk gives ḃ3 = -(Ḟ - b3 (b3·Ḟ))/|F| = ω × b3, so
        p = -b2·ḃ3, q = b1·ḃ3; r is the heading rate seen about b3.
        """
        rot_d = quat_to_dcm(q_d)
        b1, b2, b3 = rot_d[:, 0], rot_d[:, 1], rot_d[:, 2]
        f_dot = self.mass_kg * setpoint.jerk_ned_mps3
        b3_dot = -(f_dot - b3 * float(b3 @ f_dot)) / np.linalg.norm(force)
        return np.array(
            [-float(b2 @ b3_dot), float(b1 @ b3_dot), setpoint.yaw_rate_radps * float(b3 @ _E_DOWN)]
        )


class SlidingModeAttitude:
    """Inner loop: AttitudeTarget → Wrench by sliding mode on the error quaternion (4.23–4.37)."""

    def __init__(self, airframe: Airframe, gains: SlidingModeGains) -> None:
        self.inertia = np.array(airframe.inertia_kgm2)
        self.rot_drag = np.array(airframe.rotational_drag_nmspr)
        self.gains = gains
        self.surface = SurfaceChannels(gains.attitude, gains.switching_att)
        table = self.surface.table  # the loop's own entries (``kernels.attitude_step``)
        table[kn.AT_VEC_A : kn.AT_VEC_A + 3] = self.inertia
        table[kn.AT_VEC_B : kn.AT_VEC_B + 3] = self.rot_drag
        self.reset()

    def reset(self) -> None:
        self.surface.reset()
        self._last = Wrench(0.0, np.zeros(3))

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self.surface.diagnostics("att")

    def update(self, estimate: VehicleState, target: AttitudeTarget, dt_s: float) -> Wrench:
        surface = self.surface
        if surface.compiled and _arrays(estimate, target):
            torque = np.empty(3)
            try:
                ok = kn.attitude_step(  # type: ignore[call-arg]  # numba's stub
                    estimate.q_frd_to_ned, estimate.omega_frd_radps, target.q_frd_to_ned,
                    target.thrust_n, target.body_rate_frd_radps, dt_s, surface._primed,
                    surface._state, surface.table, torque,
                )  # fmt: skip
            except TypeError:  # arrays numba cannot take (e.g. object dtype): the reference
                return self._update_reference(estimate, target, dt_s)
            if ok:
                surface.committed()
                self._last = Wrench(float(target.thrust_n), torque)
            return self._last
        return self._update_reference(estimate, target, dt_s)

    def rotor_speeds(
        self, estimate: VehicleState, target: AttitudeTarget, dt_s: float, allocator: Allocator
    ) -> np.ndarray:
        """``allocator.rotor_speeds`` of ``update``'s wrench. With the loop compiled, the
        loop and the allocation run in one compiled call (``actuation``): the vehicle's
        250 Hz path, where two calls and the ``Wrench`` between them cost more than both."""
        surface = self.surface
        ok: bool | None = None  # None: the compiled call did not run
        if surface.compiled and _arrays(estimate, target):
            torque, speeds = np.empty(3), np.empty(allocator.rotors)
            try:
                ok = attitude_rotor_speeds(  # type: ignore[call-arg]  # numba's stub
                    estimate.q_frd_to_ned, estimate.omega_frd_radps, target.q_frd_to_ned,
                    target.thrust_n, target.body_rate_frd_radps, dt_s, surface._primed,
                    surface._state, surface.table, torque, allocator.buffer, speeds,
                )  # fmt: skip
            except TypeError:  # arrays or a thrust numba cannot take: the two calls below
                ok = None
            if ok:
                surface.committed()
                self._last = Wrench(float(target.thrust_n), torque)
                return speeds
        # Not finite: the last wrench, as ``update`` holds it; not compiled: the two calls.
        wrench = self.update(estimate, target, dt_s) if ok is None else self._last
        return allocator.rotor_speeds(wrench.thrust_n, wrench.torque_frd_nm)

    def _update_reference(
        self, estimate: VehicleState, target: AttitudeTarget, dt_s: float
    ) -> Wrench:
        """The loop in NumPy, as ``kernels.attitude_step`` compiles it."""
        w = estimate.omega_frd_radps
        inputs_ok = all_finite(
            estimate.q_frd_to_ned, w, target.q_frd_to_ned, target.thrust_n,
            target.body_rate_frd_radps, dt_s,
        )  # fmt: skip
        if not (inputs_ok and dt_s > 0.0):
            return self._last
        a = np.asarray(self.gains.attitude.slope)
        # Vector part of q_e = q̂⁻¹ ⊗ q_d (shortest way): the thesis's q_id - q_i, body axes.
        e = 0.5 * attitude_error_frd(estimate.q_frd_to_ned, target.q_frd_to_ned)
        e_dot = 0.5 * (target.body_rate_frd_radps - w)  # q̇ ≈ ω/2 (3.26–3.30)
        r = self.surface.update(a * e, a * e_dot, e_dot, dt_s, adapt=np.ones(3, dtype=bool))
        j = self.inertia
        jw = j * w
        gyroscopic = np.array(
            [w[1] * jw[2] - w[2] * jw[1], w[2] * jw[0] - w[0] * jw[2], w[0] * jw[1] - w[1] * jw[0]]
        )  # ω × Jω, written out: np.cross costs more than the rest of this loop
        torque = 2.0 * j * r + gyroscopic + self.rot_drag * w
        if not np.isfinite(torque).all():
            return self._last
        self.surface.commit()
        self._last = Wrench(float(target.thrust_n), torque)
        return self._last


def _arrays(estimate: VehicleState, target: AttitudeTarget) -> bool:
    """Whether the attitude loop's array inputs are NumPy arrays (what its kernel takes)."""
    return (
        type(estimate.q_frd_to_ned) is type(estimate.omega_frd_radps)
        is type(target.q_frd_to_ned) is type(target.body_rate_frd_radps) is np.ndarray
    )  # fmt: skip


# --- factories ------------------------------------------------------------------------------


def sliding_mode_controller(airframe: Airframe, gains: SlidingModeGains) -> Cascade:
    return Cascade(
        SlidingModePosition(airframe, gains),
        SlidingModeAttitude(airframe, gains),
        Allocator(airframe),
        airframe.hover_rotor_speed_radps,
    )


def asmc_controller(airframe: Airframe, gains: SlidingModeGains | None = None) -> Cascade:
    """The thesis's ASMC: fuzzy-shaped, adaptive-gain sliding mode with disturbance estimate."""
    return sliding_mode_controller(airframe, gains or asmc_gains())


def smc_controller(
    airframe: Airframe,
    boundary_layer: tuple[float, float] | None = None,
    gains: SlidingModeGains | None = None,
) -> Cascade:
    """Classical SMC: sign(S) switching, or sat(S/φ) with ``boundary_layer`` = (φ_pos, φ_att).

    With ``gains`` given, ``boundary_layer`` (if any) replaces its fixed-gain layers.
    """
    if gains is None:
        gains = smc_gains(boundary_layer)
    elif boundary_layer is not None:
        if not isinstance(gains.switching_pos, FixedGain) or not isinstance(
            gains.switching_att, FixedGain
        ):
            raise ValueError("boundary_layer applies to FixedGain switching laws only")
        layers = smc_gains(boundary_layer)
        assert isinstance(layers.switching_pos, FixedGain)
        assert isinstance(layers.switching_att, FixedGain)
        gains = replace(
            gains,
            switching_pos=replace(
                gains.switching_pos, boundary_layer=layers.switching_pos.boundary_layer
            ),
            switching_att=replace(
                gains.switching_att, boundary_layer=layers.switching_att.boundary_layer
            ),
        )
    return sliding_mode_controller(airframe, gains)


__all__ = [
    "FixedGain",
    "FuzzyAdaptiveGain",
    "SlidingModeAttitude",
    "SlidingModeGains",
    "SlidingModePosition",
    "SurfaceChannels",
    "SurfaceGains",
    "SwitchingLaw",
    "asmc_controller",
    "asmc_gains",
    "sliding_mode_controller",
    "smc_controller",
    "smc_gains",
]
