"""The thesis' wind-gust disturbance force, eq. 4.60.

    F_wind(t) = 0.5 sin(0.5 t) + 0.3 n(t)  [N],  n white Gaussian

applied along a fixed NED direction at the vehicle's centre of mass.

Continuous white noise has no finite value at a point, and "randn at every simulation step"
(what the thesis' MATLAB presumably did) makes the disturbance depend on the physics step: a
finer step means more, faster, equally large kicks. Here n is drawn at a fixed rate
(``noise_rate_hz``, 100 Hz by default) and held between draws (zero-order hold), each draw
N(0, 1). Sample k covers [k / rate, (k + 1) / rate); draws for samples a coarse step jumps over
are still taken (and discarded), so with its own generator the force at a given time is the
same for any physics step size.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.checks import require_finite

_MAX_SKIPPED = 1 << 20  # cap on discarded draws after a huge time jump (memory, not semantics)
_INDEX_EPS = 1e-9  # so t = k·dt accumulated in floating point lands in the intended sample


class ThesisGust:
    """Gust force of thesis eq. 4.60 with zero-order-held Gaussian noise.

    Magnitude F(t) = amplitude_n sin(frequency_radps t) + noise_std_n n_k, with
    k = floor(t · noise_rate_hz) and n_k ~ N(0, 1) i.i.d.; the force vector is F(t) times the
    unit vector ``direction_ned``. Call in order of non-decreasing time.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        amplitude_n: float = 0.5,
        frequency_radps: float = 0.5,
        noise_std_n: float = 0.3,
        direction_ned: tuple[float, float, float] | np.ndarray = (1.0, 0.0, 0.0),
        noise_rate_hz: float = 100.0,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng
        self.amplitude_n = require_finite("amplitude_n", amplitude_n)
        self.frequency_radps = require_finite("frequency_radps", frequency_radps)
        self.noise_std_n = require_finite("noise_std_n", noise_std_n)
        if self.noise_std_n < 0.0:
            raise ValueError(f"noise_std_n must be >= 0, got {self.noise_std_n!r}")
        self.noise_rate_hz = require_finite("noise_rate_hz", noise_rate_hz)
        if self.noise_rate_hz <= 0.0:
            raise ValueError(f"noise_rate_hz must be > 0, got {self.noise_rate_hz!r}")
        d = np.asarray(direction_ned, dtype=float)
        norm = float(np.linalg.norm(d)) if d.shape == (3,) else math.nan
        if not (math.isfinite(norm) and norm > 0.0):
            raise ValueError(
                f"direction_ned must be a finite nonzero 3-vector, got {direction_ned!r}"
            )
        self.direction_ned = d / norm
        self.direction_ned.flags.writeable = False
        self._dn, self._de, self._dd = self.direction_ned.tolist()
        self._k: int | None = None
        self._n = 0.0

    def reset(self) -> None:
        """Forget the held noise sample (does not rewind ``rng``)."""
        self._k = None
        self._n = 0.0

    def magnitude_n(self, time_s: float) -> float:
        """Scalar F(t) of eq. 4.60 in newtons (signed, along ``direction_ned``)."""
        if not math.isfinite(time_s):
            raise ValueError(f"time_s must be finite, got {time_s!r}")
        k = math.floor(time_s * self.noise_rate_hz + _INDEX_EPS)
        if self._k is None:
            self._n = float(self._rng.standard_normal())
        elif k > self._k:
            skipped = k - self._k
            if skipped == 1:
                self._n = float(self._rng.standard_normal())
            else:
                # Draw (and drop) the samples jumped over so the sequence is step-independent.
                self._n = float(self._rng.standard_normal(min(skipped, _MAX_SKIPPED))[-1])
        elif k < self._k:
            raise ValueError(
                f"time_s must not decrease (got {time_s!r} after a sample at "
                f"{self._k / self.noise_rate_hz!r} s); call reset() to restart"
            )
        self._k = k
        return (
            self.amplitude_n * math.sin(self.frequency_radps * time_s) + self.noise_std_n * self._n
        )

    def force_ned_n(self, time_s: float) -> np.ndarray:
        """Force vector (3,) in NED, newtons, at ``time_s``."""
        f = self.magnitude_n(time_s)
        return np.array((f * self._dn, f * self._de, f * self._dd))
