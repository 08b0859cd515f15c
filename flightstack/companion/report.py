"""Tracking metrics and figures of a companion flight, from its control log.

The definitions are ``flightstack.metrics``'s and ``sitl.evaluation.score``'s: position RMSE
is ``metrics.rmse`` of the 3-D error between the flown position and the reference over the
pattern after ``score_after_s``; attitude RMSE is the RMS of the angle between the flown
attitude and the attitude the position loop asked for (``2 acos |q·q_target|``), in degrees.
"Flown" is the true state (HIL_STATE_QUATERNION) when the log has it, else the estimate,
and ``metrics_against`` says which. Each row logs the latest true sample and its time; the
truth streams slower than the setpoints, so ``aligned_truth`` interpolates the samples to
each row's own time (linear; quaternions normalised), and rows outside the samples' span
are not scored.

Loop timing from the same rows: a setpoint left at ``time_s + estimate_age_ms`` (vehicle
time), so the gaps between setpoints, their share within one period of their estimate and
the deadline misses (lateness > one period) follow.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flightstack import metrics

PATTERN = "pattern"


def _quats(columns: dict[str, np.ndarray], prefix: str) -> np.ndarray:
    return np.column_stack([columns[f"{prefix}_q{a}"] for a in "wxyz"])


def _positions(columns: dict[str, np.ndarray], prefix: str) -> np.ndarray:
    return np.column_stack([columns[f"{prefix}_{a}"] for a in "ned"])


def has_truth(columns: dict[str, np.ndarray]) -> bool:
    return bool(np.isfinite(columns["truth_n"]).any())


TRUTH_FIELDS = ("n", "e", "d", "vn", "ve", "vd", "qw", "qx", "qy", "qz")


def aligned_truth(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The log with its ``truth_*`` columns interpolated to each row's ``time_s`` from the
    distinct true samples logged (their ``truth_time_s``); NaN where no two samples bracket
    the row (module docstring)."""
    stamps = columns.get("truth_time_s")
    if stamps is None or not np.isfinite(stamps).any():
        return columns
    rows = np.flatnonzero(np.isfinite(stamps))
    times, first = np.unique(stamps[rows], return_index=True)
    samples = rows[first]
    t = columns["time_s"]
    out = dict(columns)
    for name in TRUTH_FIELDS[:6]:
        out[f"truth_{name}"] = np.interp(t, times, columns[f"truth_{name}"][samples],
                                         left=np.nan, right=np.nan)  # fmt: skip
    q = _quats(columns, "truth")[samples]
    turns = np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0)
    q[1:] *= np.cumprod(turns)[:, None]  # each sample on its predecessor's hemisphere
    qi = np.column_stack([np.interp(t, times, q[:, i], left=np.nan, right=np.nan)
                          for i in range(4)])  # fmt: skip
    qi /= np.linalg.norm(qi, axis=1, keepdims=True)
    for i, a in enumerate("wxyz"):
        out[f"truth_q{a}"] = qi[:, i]
    out["truth_time_s"] = np.where(np.isfinite(qi[:, 0]), t, np.nan)
    return out


def score_window(columns: dict[str, np.ndarray], score_after_s: float) -> np.ndarray:
    """Rows of the pattern from ``score_after_s`` after it began."""
    pattern = columns["phase"] == PATTERN
    if not pattern.any():
        return pattern
    start = float(columns["time_s"][pattern][0])
    return pattern & (columns["time_s"] >= start + score_after_s)


def tracking_metrics(
    columns: dict[str, np.ndarray], score_after_s: float = 5.0
) -> dict[str, float | int | str]:
    """Position/attitude RMSE and friends over the scored window (module docstring)."""
    columns = aligned_truth(columns)
    window = score_window(columns, score_after_s)
    truth = has_truth(columns)
    flown = "truth" if truth else "est"
    if truth:
        window &= np.isfinite(columns["truth_n"])
    out: dict[str, float | int | str] = {
        "metrics_against": "truth" if truth else "estimate (the vehicle sent no true state)",
        "scored_samples": int(window.sum()),
    }
    if not window.any():
        out.update(pos_rmse_m=math.nan, att_rmse_deg=math.nan, pos_max_m=math.nan)
        return out
    ref = _positions(columns, "ref")[window]
    pos = _positions(columns, flown)[window]
    error = pos - ref
    dots = np.abs(np.sum(_quats(columns, flown)[window] * _quats(columns, "cmd")[window], axis=1))
    angle = 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))
    out["pos_rmse_m"] = round(metrics.rmse(error), 4)
    out["pos_max_m"] = round(metrics.max_abs(error), 4)
    out["att_rmse_deg"] = round(math.degrees(metrics.rmse(angle)), 4)
    if truth:
        est_error = _positions(columns, "est")[window] - pos
        out["estimate_pos_rmse_m"] = round(metrics.rmse(est_error), 4)
    k_columns = sorted(c for c in columns if c.startswith("diag_k_pos"))
    if k_columns:
        gains = np.column_stack([columns[c][window] for c in k_columns])
        out["adaptive_gain_pos_mean"] = round(float(np.nanmean(gains)), 4)
    return out


def timing_metrics(columns: dict[str, np.ndarray], rate_hz: float) -> dict[str, float | int]:
    """Loop timing from the rows (module docstring), in vehicle milliseconds."""
    period_ms = 1e3 / rate_hz
    age = columns["estimate_age_ms"]
    sent_ms = columns["time_s"] * 1e3 + age
    gaps = np.diff(sent_ms)
    late = columns["lateness_ms"]
    n = int(age.size)
    return {
        "setpoints_logged": n,
        "max_setpoint_gap_ms": round(float(gaps.max()), 3) if gaps.size else 0.0,
        "within_one_period_pct": round(float(np.mean(age <= period_ms) * 100), 3) if n else 0.0,
        "estimate_age_ms_p50": round(float(np.median(age)), 3) if n else 0.0,
        "estimate_age_ms_max": round(float(age.max()), 3) if n else 0.0,
        "period_jitter_ms_std": round(float(gaps.std()), 3) if gaps.size else 0.0,
        "deadline_misses": int(np.sum(late > period_ms)),
    }


def write_figures(columns: dict[str, np.ndarray], out_dir: str | Path, title: str) -> list[Path]:
    """position.png, path.png, attitude_error.png, gains.png (if logged), timing.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    columns = aligned_truth(columns)
    t = columns["time_s"] - columns["time_s"][0]
    truth = has_truth(columns)
    flown = "truth" if truth else "est"
    files = []

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, axis, label in zip(axes, "ned", ("north (m)", "east (m)", "down (m)"), strict=True):
        ax.plot(t, columns[f"ref_{axis}"], "k--", lw=1, label="reference")
        ax.plot(t, columns[f"est_{axis}"], lw=1, label="estimate")
        if truth:
            ax.plot(t, columns[f"truth_{axis}"], lw=1, label="true")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("vehicle time since the job began (s)")
    fig.suptitle(title)
    files.append(_save(fig, out / "position.png", plt))

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(columns["ref_e"], columns["ref_n"], "k--", lw=1, label="reference")
    ax.plot(columns[f"{flown}_e"], columns[f"{flown}_n"], lw=1, label=flown)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    files.append(_save(fig, out / "path.png", plt))

    dots = np.abs(np.sum(_quats(columns, flown) * _quats(columns, "cmd"), axis=1))
    angle = np.degrees(2.0 * np.arccos(np.clip(dots, 0.0, 1.0)))
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.plot(t, angle, lw=0.8)
    ax.set_xlabel("vehicle time (s)")
    ax.set_ylabel("attitude error (deg)")
    ax.grid(alpha=0.3)
    files.append(_save(fig, out / "attitude_error.png", plt))

    gains = sorted(c for c in columns if c.startswith("diag_k_"))
    if gains:
        fig, ax = plt.subplots(figsize=(9, 3))
        for c in gains:
            ax.plot(t, columns[c], lw=0.8, label=c[5:])
        ax.set_xlabel("vehicle time (s)")
        ax.set_ylabel("adaptive switching gain")
        ax.legend(fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
        files.append(_save(fig, out / "gains.png", plt))

    sent = columns["time_s"] * 1e3 + columns["estimate_age_ms"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3))
    axes[0].hist(columns["estimate_age_ms"], bins=50)
    axes[0].set_xlabel("estimate age at send (vehicle ms)")
    if sent.size > 1:
        axes[1].plot(t[1:], np.diff(sent), lw=0.8)
    axes[1].set_xlabel("vehicle time (s)")
    axes[1].set_ylabel("gap between setpoints (ms)")
    for ax in axes:
        ax.grid(alpha=0.3)
    files.append(_save(fig, out / "timing.png", plt))
    return files


def _save(fig: object, path: Path, plt: object) -> Path:
    fig.tight_layout()  # type: ignore[attr-defined]
    fig.savefig(path, dpi=110)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[attr-defined]
    return path
