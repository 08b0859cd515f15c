"""Figures of a flight log (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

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


def _altitude_up(pos_ned: np.ndarray) -> np.ndarray:
    return np.column_stack((pos_ned[:, 1], pos_ned[:, 0], -pos_ned[:, 2]))  # east, north, up


def plot_path_3d(logs: dict[str, FlightLog], path: str | Path, title: str) -> None:
    """3-D path of each controller against the reference (thesis figs 5.1, 5.9)."""
    fig = plt.figure(figsize=(8, 7))
    axis = fig.add_subplot(projection="3d")
    first = next(iter(logs.values()))
    ref = _altitude_up(first.ref_pos_ned_m)
    axis.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.2, label="reference")
    for name, log in logs.items():
        flown = _altitude_up(log.pos_ned_m)
        axis.plot(flown[:, 0], flown[:, 1], flown[:, 2], lw=1, label=name)
    axis.set_xlabel("east (m)")
    axis.set_ylabel("north (m)")
    axis.set_zlabel("altitude (m)")
    axis.legend(loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_position_attitude(
    log: FlightLog, euler_error_rad: np.ndarray, path: str | Path, title: str
) -> None:
    """Position against reference and attitude error against time (thesis figs 5.2, 5.10)."""
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for i, label in enumerate(("north (m)", "east (m)", "altitude (m)")):
        sign = -1.0 if i == 2 else 1.0
        axes[i, 0].plot(log.time_s, sign * log.ref_pos_ned_m[:, i], "k--", lw=1, label="reference")
        axes[i, 0].plot(log.time_s, sign * log.pos_ned_m[:, i], lw=1.2, label="flown")
        axes[i, 0].set_ylabel(label)
        axes[i, 0].grid(alpha=0.3)
    for i, label in enumerate(("roll error (deg)", "pitch error (deg)", "yaw error (deg)")):
        axes[i, 1].plot(log.time_s, np.degrees(euler_error_rad[:, i]), lw=0.8)
        axes[i, 1].set_ylabel(label)
        axes[i, 1].grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right")
    axes[2, 0].set_xlabel("time (s)")
    axes[2, 1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_quaternions(log: FlightLog, path: str | Path, title: str) -> None:
    """Quaternion components flown and targeted (thesis figs 5.3–5.5, 5.11–5.13)."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, axis in enumerate(axes, start=1):
        axis.plot(log.time_s, log.target_q_frd_to_ned[:, i], "k--", lw=1, label="target")
        axis.plot(log.time_s, log.q_frd_to_ned[:, i], lw=1, label="flown")
        axis.set_ylabel(f"q{i}")
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_diagnostics(log: FlightLog, names: list[str], path: str | Path, title: str) -> None:
    """Controller internals over time, e.g. the adaptive gains (thesis figs 5.6–5.8)."""
    fig, axes = plt.subplots(
        len(names), 1, figsize=(9, 2.4 * len(names)), sharex=True, squeeze=False
    )
    for axis, name in zip(axes[:, 0], names, strict=True):
        values = log.diagnostics[name]
        for j in range(values.shape[1]):
            axis.plot(log.time_s, values[:, j], lw=1, label=f"{name}[{j}]")
        axis.set_ylabel(name)
        axis.legend(loc="upper right", fontsize=7)
        axis.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_error_comparison(logs: dict[str, FlightLog], path: str | Path, title: str) -> None:
    """Position error against time for every controller in one scenario."""
    fig, axis = plt.subplots(figsize=(9, 4))
    for name, log in logs.items():
        axis.plot(log.time_s, 100 * log.position_error_m, lw=1, label=name)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("position error (cm)")
    axis.set_yscale("log")
    axis.grid(alpha=0.3, which="both")
    axis.legend(loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
