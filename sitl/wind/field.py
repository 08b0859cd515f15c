"""The wind the plant sees: mean wind (+ optional log-law shear) + Dryden turbulence + gust force.

Conventions (DESIGN.md): NED world frame, SI units. ``from_deg`` is the meteorological
direction the wind blows FROM, clockwise from north, so the air moves toward from_deg + 180°:
wind from 90° (east) has velocity (0, -speed, 0). Turbulence axes: u along the mean wind's
direction of travel, v horizontal to the right of it, w positive DOWN (a positive w is a
downdraft), i.e. a forward-right-down triad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.checks import require_finite
from sitl.wind.dryden import FT_M, DrydenTurbulence
from sitl.wind.gust import ThesisGust

REF_ALT_M = 20.0 * FT_M
"""Reference height of the mean wind (W20, 20 ft) when shear is on."""

SHEAR_Z0_CAT_C_M = 0.15 * FT_M
"""Surface roughness z0 = 0.15 ft (MIL-F-8785C, Category C terminal flight phase)."""


@dataclass(frozen=True)
class WindSample:
    """Wind acting on the vehicle during one physics step."""

    velocity_ned_mps: np.ndarray  # (3,) velocity of the air mass in NED (where the air moves TO)
    force_ned_n: np.ndarray  # (3,) extra external force on the vehicle's CoM (thesis gust 4.60), N


def _read_only_sample(wn: float, we: float) -> WindSample:
    velocity, force = np.array((wn, we, 0.0)), np.zeros(3)
    velocity.flags.writeable = force.flags.writeable = False
    return WindSample(velocity, force)


class Wind:
    """Mean wind + optional Dryden turbulence (velocity) + optional thesis gust (force).

    ``mean_speed_mps`` is the mean wind speed; with ``shear_z0_m`` set it is the speed at 20 ft
    and the mean follows the log law W(h) = W20 ln(h/z0) / ln(20 ft/z0) (MIL-F-8785C §3.7.3;
    zero at and below z0), otherwise it is the same at every height. Call :meth:`sample` once
    per physics step, in order of increasing time.
    """

    def __init__(
        self,
        mean_speed_mps: float = 0.0,
        from_deg: float = 0.0,
        turbulence: DrydenTurbulence | None = None,
        gust: ThesisGust | None = None,
        *,
        shear_z0_m: float | None = None,
    ) -> None:
        self.mean_speed_mps = require_finite("mean_speed_mps", mean_speed_mps)
        if self.mean_speed_mps < 0.0:
            raise ValueError(f"mean_speed_mps must be >= 0, got {self.mean_speed_mps!r}")
        self.from_deg = require_finite("from_deg", from_deg)
        if turbulence is not None and not isinstance(turbulence, DrydenTurbulence):
            raise TypeError(f"turbulence must be a DrydenTurbulence, got {type(turbulence)}")
        if gust is not None and not isinstance(gust, ThesisGust):
            raise TypeError(f"gust must be a ThesisGust, got {type(gust)}")
        self.turbulence = turbulence
        self.gust = gust
        if shear_z0_m is not None:
            shear_z0_m = require_finite("shear_z0_m", shear_z0_m)
            if not 0.0 < shear_z0_m < REF_ALT_M:
                raise ValueError(f"shear_z0_m must be in (0, {REF_ALT_M} m), got {shear_z0_m!r}")
        self.shear_z0_m = shear_z0_m
        # Unit vector of the direction of travel (from + 180°) and its right-hand lateral.
        to_rad = math.radians(self.from_deg) + math.pi
        self._cn = math.cos(to_rad)
        self._ce = math.sin(to_rad)
        # The last steady-wind sample (``sample``) and its north and east components.
        self._steady: tuple[float, float, WindSample] | None = None

    @classmethod
    def calm(cls) -> Wind:
        """No wind at all: zero velocity and zero force everywhere."""
        return cls()

    @classmethod
    def from_config(
        cls,
        mean_speed_mps: float,
        from_deg: float,
        turbulence: bool,
        gust: bool,
        rng: np.random.Generator | None = None,
        *,
        w20_mps: float | None = None,
        v_min_mps: float = 1.0,
        shear_z0_m: float | None = None,
    ) -> Wind:
        """Build the standard components.

        Turbulence: :class:`DrydenTurbulence` with W20 = ``w20_mps`` (default: the mean speed).
        Gust: :class:`ThesisGust` with the eq. 4.60 defaults, pushing downwind (along the mean
        wind's direction of travel). Each component gets its own child stream
        (``rng.spawn``), so enabling one does not change the other's random sequence.
        """
        if (turbulence or gust) and not isinstance(rng, np.random.Generator):
            raise TypeError("rng (numpy.random.Generator) is required for turbulence or gust")
        w20 = mean_speed_mps if w20_mps is None else w20_mps
        turb = gst = None
        if rng is not None and (turbulence or gust):
            rng_turb, rng_gust = rng.spawn(2)
            if turbulence:
                turb = DrydenTurbulence(rng_turb, w20_mps=w20, v_min_mps=v_min_mps)
            if gust:
                to_rad = math.radians(require_finite("from_deg", from_deg)) + math.pi
                direction = (math.cos(to_rad), math.sin(to_rad), 0.0)
                gst = ThesisGust(rng_gust, direction_ned=direction)
        return cls(mean_speed_mps, from_deg, turb, gst, shear_z0_m=shear_z0_m)

    def mean_speed_at_mps(self, alt_m: float) -> float:
        """Mean wind speed at height ``alt_m`` above ground (log-law shear if enabled)."""
        if self.shear_z0_m is None:
            return self.mean_speed_mps
        z0 = self.shear_z0_m
        if alt_m <= z0:
            return 0.0
        return self.mean_speed_mps * math.log(alt_m / z0) / math.log(REF_ALT_M / z0)

    def mean_velocity_ned_mps(self, alt_m: float = REF_ALT_M) -> np.ndarray:
        """Mean air-mass velocity (3,) in NED at height ``alt_m``."""
        s = self.mean_speed_at_mps(require_finite("alt_m", alt_m))
        return np.array((s * self._cn, s * self._ce, 0.0))

    def reset(self) -> None:
        """Restart turbulence (fresh stationary draw) and gust (forget held noise)."""
        if self.turbulence is not None:
            self.turbulence.reset()
        if self.gust is not None:
            self.gust.reset()

    def sample(
        self, time_s: float, dt_s: float, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray
    ) -> WindSample:
        """Wind for the step [time_s, time_s + dt_s); advances turbulence/gust state by dt_s.

        ``pos_ned_m`` is the vehicle position (down = -height above the NED origin, taken as
        ground level), ``vel_ned_mps`` its ground velocity; the airspeed for the turbulence
        filters is measured against the mean wind.
        """
        if not math.isfinite(time_s):
            raise ValueError(f"time_s must be finite, got {time_s!r}")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        alt_m = -float(pos_ned_m[2])
        if not math.isfinite(alt_m):
            raise ValueError(f"pos_ned_m must be finite, got {pos_ned_m!r}")
        alt_m = max(alt_m, 0.0)

        speed = self.mean_speed_mps if self.shear_z0_m is None else self.mean_speed_at_mps(alt_m)
        cn = self._cn
        ce = self._ce
        wn = speed * cn
        we = speed * ce
        wd = 0.0
        turb = self.turbulence
        gust = self.gust
        if turb is None and gust is None:  # a steady wind: one read-only sample, kept
            steady = self._steady
            if steady is None or steady[0] != wn or steady[1] != we:
                steady = self._steady = (wn, we, _read_only_sample(wn, we))
            return steady[2]
        if turb is not None:
            rn = float(vel_ned_mps[0]) - wn
            re = float(vel_ned_mps[1]) - we
            rd = float(vel_ned_mps[2])
            airspeed = math.sqrt(rn * rn + re * re + rd * rd)
            if not math.isfinite(airspeed):
                raise ValueError(f"vel_ned_mps must be finite, got {vel_ned_mps!r}")
            u, v, w = turb.step(dt_s, alt_m, airspeed)
            # (u, v, w) = (downwind, right of downwind, down) -> NED.
            wn += u * cn - v * ce
            we += u * ce + v * cn
            wd = w
        velocity = np.array((wn, we, wd))

        if gust is None:
            force = np.zeros(3)
        else:
            force = gust.force_ned_n(time_s)
        return WindSample(velocity, force)
