"""MIL-F-8785C low-altitude Dryden turbulence, discretised exactly.

Scales and intensities (MIL-F-8785C §3.7.2.3, low altitude, h in ft, valid 10..1000 ft):

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    σ_w = 0.1 W20,  σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4

Forming filters (MIL-F-8785C, driven by unit white noise, τ = L/V):

    H_u(s)   = σ_u √(2 L_u / πV) / (1 + τ_u s)
    H_v,w(s) = σ √(L / πV) (1 + √3 τ s) / (1 + τ s)²

Both gains are exactly the ones that make the output variance σ², so the implementation keeps a
*normalised* state (unit output variance, time measured in units of τ) and multiplies by σ(h)
at the output. In normalised time each filter is a fixed system; only the step x = dt/τ changes.
Every step is discretised exactly for its own x (closed forms below), so the stationary output
variance is σ² for any dt, airspeed and altitude, and changing V or h never perturbs it.
(RotorPy's port drives the filter with U(-1, 1) and no 1/√dt scaling, so its variance depends on
dt; see reference/sim_control.md §1.2.)

Axes: u along the mean wind's direction of travel, v to the right of it (horizontal), w positive
DOWN, so (u, v, w) is a right-handed forward-right-down triad like FRD. The caller
(:class:`sitl.wind.Wind`) rotates it into NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.checks import require_finite, require_non_negative, require_positive

FT_M = 0.3048
"""Metres per international foot."""

ALT_MIN_FT = 10.0
ALT_MAX_FT = 1000.0
# MIL-F-8785C's low-altitude model is defined for 10..1000 ft; below 10 ft the spec (and
# MATLAB's Dryden block) hold the 10 ft values, above 1000 ft the medium/high-altitude model
# would apply, which survey flights never reach, so we hold the 1000 ft values.

_SQRT3 = math.sqrt(3.0)
_NOISE_BLOCK = 2048  # steps of noise drawn at once: one Generator call per block, not per step
_N_STATES = 5  # u: 1 state, v: 2 states, w: 2 states

# Series coefficients of 6 P(3, y) / y³ = Σ_n 3 (-1)^n y^n / (n! (n + 3)), P = regularised lower
# incomplete gamma, used for small y where 1 - e^{-y}(1 + y + y²/2) cancels catastrophically.
_TAIL3_SMALL_Y = 0.05
_TAIL3_COEFFS = tuple(3.0 * (-1.0) ** n / (math.factorial(n) * (n + 3)) for n in range(10))[::-1]


@dataclass(frozen=True)
class DrydenIntensities:
    """σ and L of the low-altitude Dryden model at one altitude (MIL-F-8785C §3.7.2.3)."""

    alt_m: float  # altitude the formulas were evaluated at, after clamping to 10..1000 ft
    sigma_u_mps: float
    sigma_v_mps: float
    sigma_w_mps: float
    length_u_m: float
    length_v_m: float
    length_w_m: float

    def time_constants_s(self, airspeed_mps: float) -> tuple[float, float, float]:
        """Filter time constants τ = L/V (frozen-turbulence hypothesis) for u, v, w."""
        v = require_positive("airspeed_mps", airspeed_mps)
        return (self.length_u_m / v, self.length_v_m / v, self.length_w_m / v)


def intensities(alt_m: float, w20_mps: float) -> DrydenIntensities:
    """Low-altitude Dryden σ_u, σ_v, σ_w and L_u, L_v, L_w (MIL-F-8785C §3.7.2.3).

    ``alt_m`` is the height above ground; it is clamped to 10..1000 ft. ``w20_mps`` is the mean
    wind speed at 20 ft (W20; 15/30/45 kt for light/moderate/severe).
    """
    alt_m = require_finite("alt_m", alt_m)
    w20_mps = require_non_negative("w20_mps", w20_mps)
    return _intensities(alt_m, w20_mps)


def _intensities(alt_m: float, w20_mps: float) -> DrydenIntensities:
    h_ft = min(max(alt_m / FT_M, ALT_MIN_FT), ALT_MAX_FT)
    base = 0.177 + 0.000823 * h_ft
    length_uv_m = h_ft / base**1.2 * FT_M
    sigma_w = 0.1 * w20_mps
    sigma_uv = sigma_w / base**0.4
    return DrydenIntensities(
        alt_m=h_ft * FT_M,
        sigma_u_mps=sigma_uv,
        sigma_v_mps=sigma_uv,
        sigma_w_mps=sigma_w,
        length_u_m=length_uv_m,
        length_v_m=length_uv_m,
        length_w_m=h_ft * FT_M,
    )


def _tail3(y: float) -> float:
    """1 - e^{-y}(1 + y + y²/2) = P(3, y), accurate for small y (series) and large y."""
    if y < _TAIL3_SMALL_Y:
        acc = 0.0
        for c in _TAIL3_COEFFS:  # Horner, highest power first
            acc = acc * y + c
        return acc * y * y * y / 6.0
    return 1.0 - math.exp(-y) * (1.0 + y + 0.5 * y * y)


@dataclass(frozen=True)
class SecondOrderStep:
    """Exact discretisation of the normalised transverse filter for one step x = dt/τ.

    Normalised model (time in units of τ): ẋ1 = x2, ẋ2 = -x1 - 2 x2 + n, E[n n'] = 4 δ, output
    y = (x1 + √3 x2)/2, i.e. Y/N = (1 + √3 s)/(2 (1 + s)²). Its stationary covariance is I and
    var(y) = 1. Exact (Van Loan) discretisation of the noise-driven system, in closed form, so
    the discrete samples are exact samples of the continuous process at any step:

        Φ = e^{-x} [[1 + x, x], [-x, 1 - x]],   Q = I - Φ Φᵀ  (exact, since P∞ = I)
        Q11 = 1 - e^{-2x}(1 + 2x + 2x²),  Q12 = 2x² e^{-2x},  Q22 = 1 - e^{-2x}(1 - 2x + 2x²)

    ``l11, l21, l22`` is the Cholesky factor of Q.
    """

    phi11: float
    phi12: float
    phi21: float
    phi22: float
    l11: float
    l21: float
    l22: float


def _second_order_coeffs(x: float) -> tuple[float, float, float, float, float, float, float]:
    # Tuple form of second_order_step(): a dataclass per call would double the per-step cost.
    e = math.exp(-x)
    y = 2.0 * x
    e2 = e * e
    if y < _TAIL3_SMALL_Y:
        q11 = _tail3(y)
    else:
        q11 = 1.0 - e2 * (1.0 + y + 0.5 * y * y)
    q12 = 2.0 * x * x * e2
    # Written as -expm1(-y) + e^{-y}(y - y²/2) so small x keeps full precision.
    q22 = -math.expm1(-y) + e2 * (y - 0.5 * y * y)
    l11 = math.sqrt(q11)
    l21 = q12 / l11
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return (e * (1.0 + x), e * x, -e * x, e * (1.0 - x), l11, l21, l22)


def second_order_step(x: float) -> SecondOrderStep:
    """Closed-form Φ and chol(Q) of the normalised Dryden transverse filter for x = dt/τ > 0."""
    x = require_positive("x", x)
    return SecondOrderStep(*_second_order_coeffs(x))


class DrydenTurbulence:
    """MIL-F-8785C low-altitude Dryden turbulence (u, v, w), exact at any step size.

    Randomness comes only from ``rng`` (N(0, 1) draws, taken in blocks). The state starts in
    the stationary distribution, so statistics hold from the first sample. The airspeed used
    for τ = L/V is floored at ``v_min_mps``: near hover the frozen-turbulence hypothesis fails
    and τ would blow up (reference/sim_control.md §2.5).
    """

    def __init__(self, rng: np.random.Generator, w20_mps: float, v_min_mps: float = 1.0) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng
        self.w20_mps = require_non_negative("w20_mps", w20_mps)
        self.v_min_mps = require_positive("v_min_mps", v_min_mps)
        self._noise: list[list[float]] = []
        self._noise_i = 0
        self._state = [0.0] * _N_STATES
        self.reset()

    def intensities(self, alt_m: float) -> DrydenIntensities:
        """σ and L at ``alt_m`` for this model's W20 (see :func:`intensities`)."""
        return intensities(alt_m, self.w20_mps)

    def reset(self) -> None:
        """Redraw the state from the stationary distribution (does not rewind ``rng``)."""
        # Drop buffered noise too, so the stream after reset() is simply the next draws of rng.
        self._noise = []
        self._noise_i = 0
        self._state = self._rng.standard_normal(_N_STATES).tolist()

    def step(self, dt_s: float, alt_m: float, airspeed_mps: float) -> tuple[float, float, float]:
        """Return (u, v, w) in m/s held over [t, t + dt_s), then advance the state by dt_s.

        ``alt_m`` is height above ground (clamped to 10..1000 ft), ``airspeed_mps`` the speed
        relative to the mean air mass (floored at ``v_min_mps``).
        """
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        if not math.isfinite(alt_m):
            raise ValueError(f"alt_m must be finite, got {alt_m!r}")
        if not math.isfinite(airspeed_mps):
            raise ValueError(f"airspeed_mps must be finite, got {airspeed_mps!r}")

        # Intensities inlined (same formulas as _intensities): this runs every physics step.
        h_ft = min(max(alt_m / FT_M, ALT_MIN_FT), ALT_MAX_FT)
        base = 0.177 + 0.000823 * h_ft
        sigma_w = 0.1 * self.w20_mps
        sigma_uv = sigma_w / base**0.4
        # x = dt/τ = dt V / L, L in metres.
        dt_v_per_ft = dt_s * max(airspeed_mps, self.v_min_mps) / FT_M
        x_uv = dt_v_per_ft * base**1.2 / h_ft
        x_w = dt_v_per_ft / h_ft

        s0, s1, s2, s3, s4 = self._state
        u = sigma_uv * s0
        v = sigma_uv * 0.5 * (s1 + _SQRT3 * s2)
        w = sigma_w * 0.5 * (s3 + _SQRT3 * s4)

        if self._noise_i >= len(self._noise):
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, _N_STATES)).tolist()
            self._noise_i = 0
        n0, n1, n2, n3, n4 = self._noise[self._noise_i]
        self._noise_i += 1

        # u: exact first-order Gauss–Markov, a = e^{-x}, b = √(1 - a²).
        s0 = math.exp(-x_uv) * s0 + math.sqrt(-math.expm1(-2.0 * x_uv)) * n0
        p11, p12, p21, p22, l11, l21, l22 = _second_order_coeffs(x_uv)
        s1, s2 = (
            p11 * s1 + p12 * s2 + l11 * n1,
            p21 * s1 + p22 * s2 + l21 * n1 + l22 * n2,
        )
        p11, p12, p21, p22, l11, l21, l22 = _second_order_coeffs(x_w)
        s3, s4 = (
            p11 * s3 + p12 * s4 + l11 * n3,
            p21 * s3 + p22 * s4 + l21 * n3 + l22 * n4,
        )
        self._state = [s0, s1, s2, s3, s4]
        return (u, v, w)
