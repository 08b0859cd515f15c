"""When a sensor running at a fixed rate is due, from the simulation time it is shown."""

from __future__ import annotations

import math

from flightstack.checks import require_finite, require_positive


class SampleClock:
    """Decides, from the simulation time it is shown, when a sensor at ``rate_hz`` is due.

    The first call is always due; later samples fall on the grid ``t0 + k / rate_hz``. A call
    is due when it reaches the next grid point (with a tolerance of 1e-6 period, so a
    0.004 s plant step summed 25 times still hits a 10 Hz point). When time jumps over
    several grid points only one sample is produced and the grid skips ahead, so the
    average rate stays ``rate_hz`` as long as the caller steps at least that fast, and one
    instant never yields two samples. Time must not go backwards.
    """

    _TOLERANCE = 1e-6  # fraction of a period

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = require_positive("rate_hz", rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self._tol_s = self._TOLERANCE * self.period_s
        self.reset()

    def reset(self) -> None:
        self._t0_s: float | None = None
        self._k = 0
        self._last_s: float | None = None
        # The next grid point: a time t with t + tolerance below it is not due.
        self._next_s = -math.inf

    @property
    def last_sample_s(self) -> float | None:
        return self._last_s

    def tick(self, time_s: float) -> float | None:
        """Return the time since the previous sample (0.0 for the first) if due, else None."""
        last, t0 = self._last_s, self._t0_s
        # The common case first: a finite float time at or after the last sample, which
        # needs no further checks (checked in full below otherwise).
        if (
            type(time_s) is float
            and last is not None
            and t0 is not None
            and last <= time_s < math.inf
        ):
            if time_s + self._tol_s < self._next_s:
                return None
            t = time_s
        else:
            t = require_finite("time_s", time_s)
            if t0 is None or last is None:
                self._t0_s = t
                self._k = 1
                self._last_s = t
                self._next_s = t + self.period_s
                return 0.0
            if t < last:
                raise ValueError(f"time_s went backwards: {time_s!r} < last sample {last!r}")
        tol = self._tol_s
        next_s = t0 + self._k * self.period_s
        if t + tol < next_s:
            self._next_s = next_s
            return None
        # Skip every grid point up to and including t, so the next sample lies after t.
        self._k += math.floor((t + tol - next_s) / self.period_s) + 1
        self._next_s = t0 + self._k * self.period_s
        self._last_s = t
        return t - last
