"""Figures of a flight log (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from sitl.closed_loop import FlightLog


def plot_position(log: FlightLog, path: str | Path, title: str) -> None:
    """Position against time (north, east, altitude), flown and reference, plus the error."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    labels = ("north (m)", "east (m)", "altitude (m)")
    signs = (1.0, 1.0, -1.0)  # plot altitude up, not NED down
    for axis, label, sign, i in zip(axes, labels, signs, range(3), strict=False):
        axis.plot(log.time_s, sign * log.ref_pos_ned_m[:, i], "k--", lw=1, label="reference")
        axis.plot(log.time_s, sign * log.pos_ned_m[:, i], lw=1.5, label="flown")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[3].plot(log.time_s, 100 * log.position_error_m, color="tab:red", lw=1)
    axes[3].set_ylabel("error (cm)")
    axes[3].set_xlabel("time (s)")
    axes[3].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
