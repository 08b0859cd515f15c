"""Tracking and actuation metrics, defined once and used identically for every controller.

- ``rmse`` / ``max_abs``: of an error signal over the evaluation window.
- ``settling_time_s``: the last time the response was outside a band of ±``band`` × |step|
  around its final value (2 % by default), measured from the step. The final value (the mean
  of the last second) rather than the target, as textbooks define it: with GNSS the vehicle
  settles where its estimate says the target is, centimetres off, and the band is 2 cm.
- ``overshoot_pct``: the largest excursion past the final value along the step, in % of the
  step.
- ``chattering_index``: total variation of the rotor commands per second, normalised by the
  rotors' speed range: Σₖ Σᵢ |uᵢ(k+1) − uᵢ(k)| / (T · n · (ω_max − ω_min)). A command that
  sweeps the full range once per second in every rotor scores 1. The thesis (Table 4.3) does
  not define its index; this is the first measure of reference/sim_control.md §2.4.
- ``high_frequency_share``: the share of the command's variance above ``cutoff_hz``
  (10 Hz, above the closed-loop bandwidth), from its power spectrum: the second measure.
- ``effort_s``: ∫ Σᵢ (uᵢ / ω_max)² dt over the window, in seconds: about the thrust spent.
"""

from __future__ import annotations

import numpy as np


def rmse(errors: np.ndarray) -> float:
    """Root-mean-square of an error signal; rows are samples, columns add as a norm."""
    e = np.asarray(errors, dtype=float)
    squared = e**2 if e.ndim == 1 else np.sum(e**2, axis=1)
    return float(np.sqrt(np.mean(squared)))


def max_abs(errors: np.ndarray) -> float:
    e = np.asarray(errors, dtype=float)
    return float(np.max(np.abs(e) if e.ndim == 1 else np.linalg.norm(e, axis=1)))


def final_value(time_s: np.ndarray, response: np.ndarray, last_s: float = 1.0) -> float:
    """The response's final value: its mean over the last ``last_s`` seconds."""
    return float(np.mean(response[time_s >= time_s[-1] - last_s]))


def settling_time_s(
    time_s: np.ndarray,
    response: np.ndarray,
    start: float,
    target: float,
    step_s: float,
    band: float = 0.02,
) -> float:
    after = time_s >= step_s
    t, y = time_s[after], response[after]
    outside = np.abs(y - final_value(time_s, response)) > band * abs(target - start)
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    return float(t[min(last + 1, len(t) - 1)] - step_s)


def overshoot_pct(time_s: np.ndarray, response: np.ndarray, start: float, target: float) -> float:
    direction = np.sign(target - start)
    past = np.max(direction * (np.asarray(response) - final_value(time_s, response)))
    return float(max(past, 0.0) / abs(target - start) * 100.0)


def chattering_index(
    time_s: np.ndarray, commands: np.ndarray, speed_min: float, speed_max: float
) -> float:
    span = float(time_s[-1] - time_s[0])
    variation = np.sum(np.abs(np.diff(commands, axis=0)))
    return float(variation / (span * commands.shape[1] * (speed_max - speed_min)))


def high_frequency_share(
    time_s: np.ndarray, commands: np.ndarray, cutoff_hz: float = 10.0
) -> float:
    dt = float(np.median(np.diff(time_s)))
    centred = commands - commands.mean(axis=0)
    power = np.abs(np.fft.rfft(centred, axis=0)) ** 2
    freqs = np.fft.rfftfreq(len(time_s), dt)
    total = power[1:].sum()
    return float(power[freqs > cutoff_hz].sum() / total) if total > 0 else 0.0


def effort_s(time_s: np.ndarray, commands: np.ndarray, speed_max: float) -> float:
    dt = np.diff(time_s)
    per_sample = np.sum((commands[:-1] / speed_max) ** 2, axis=1)
    return float(np.sum(per_sample * dt))
