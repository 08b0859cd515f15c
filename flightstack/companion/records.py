"""A flight's records: the MAVLink traffic as a .tlog and the control log as CSV.

``.tlog``: MAVProxy's format (8-byte big-endian µs timestamp, then one frame), both
directions, stamped on the *vehicle's* clock anchored at the wall moment the log opened, as
the vehicle's own tlog (``sitl/mavlink/tlog.py``), so a run at any speedup plays back in
vehicle time.

CSV: one row per setpoint sent: vehicle time, phase, reference, estimate, the latest true
state (HIL_STATE_QUATERNION; empty when the vehicle provides none), the command
(attitude, normalised thrust, body-rate feed-forward), the loop timing (estimate age,
lateness) and the position controller's diagnostics (sliding surfaces, adaptive gains,
disturbance estimates), flattened to ``name_i`` columns.

Both files are written by a thread of their own (``files.BackgroundWriter``), so the control
loop never waits for the disk; they are flushed every quarter of a second of wall time, so
a crash loses at most that (reference/reliability.md §5).
"""

from __future__ import annotations

import csv
import io
import math
import struct
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flightstack.companion.loop import ControlOutput
from flightstack.files import BackgroundWriter
from flightstack.state import VehicleState

_STAMP = struct.Struct(">Q")

BASE_COLUMNS = (
    ["time_s", "phase"]
    + [f"ref_{a}" for a in ("n", "e", "d", "vn", "ve", "vd", "yaw")]
    + [f"est_{a}" for a in ("n", "e", "d", "vn", "ve", "vd", "qw", "qx", "qy", "qz")]
    + ["truth_time_s"]
    + [f"truth_{a}" for a in ("n", "e", "d", "vn", "ve", "vd", "qw", "qx", "qy", "qz")]
    + ["cmd_qw", "cmd_qx", "cmd_qy", "cmd_qz", "cmd_thrust", "cmd_p", "cmd_q", "cmd_r"]
    + ["estimate_age_ms", "lateness_ms"]
)


class TlogRecorder:
    """Every frame in and out, stamped in vehicle time (see the module docstring)."""

    def __init__(self, path: str | Path, vehicle_time_s: Callable[[], float]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = BackgroundWriter(self.path)
        self._epoch_us = int(time.time() * 1e6)
        self._vehicle_time_s = vehicle_time_s
        self.records = 0

    def write(self, frame: bytes, outgoing: bool) -> None:
        stamp = self._epoch_us + int(self._vehicle_time_s() * 1e6)
        self._file.write(_STAMP.pack(stamp) + frame)
        self.records += 1

    def close(self) -> None:
        self._file.close()


def _flat(diagnostics: dict[str, float | np.ndarray]) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in sorted(diagnostics.items()):
        arr = np.atleast_1d(np.asarray(value, dtype=float))
        if arr.size == 1:
            out[name] = float(arr[0])
        else:
            for i, v in enumerate(arr.ravel()):
                out[f"{name}_{i}"] = float(v)
    return out


class FlightCsv:
    """The control log (see the module docstring), kept in memory for the flight's summary
    and, with a ``path``, written as CSV; the header is fixed at the first row."""

    def __init__(
        self, path: str | Path | None = None, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.path = Path(path) if path is not None else None
        self._file: BackgroundWriter | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = BackgroundWriter(self.path, clock=clock)
        self._diag_columns: list[str] | None = None
        self._diag_keys: list[str] = []
        self._rows: list[np.ndarray] = []
        self._phases: list[str] = []

    @property
    def rows(self) -> int:
        return len(self._rows)

    @property
    def header(self) -> list[str]:
        return BASE_COLUMNS + [f"diag_{c}" for c in self._diag_columns or []]

    def write(
        self,
        out: ControlOutput,
        phase: str,
        truth: tuple[float, VehicleState] | None,
        estimate_age_s: float,
        lateness_s: float,
    ) -> None:
        if self._diag_columns is None:
            self._diag_columns = list(_flat(out.diagnostics))
            self._diag_keys = sorted(out.diagnostics)
            if self._file is not None:
                self._file.write((",".join(self.header) + "\r\n").encode())
        sp, est, tgt = out.setpoint, out.estimate, out.target
        if truth is None:
            true_part: tuple[np.ndarray, ...] = (_NO_TRUTH,)
        else:
            t_truth, s = truth
            true_part = (np.array([t_truth]), s.pos_ned_m, s.vel_ned_mps, s.q_frd_to_ned)
        row = np.concatenate(
            ((out.time_s,), sp.pos_ned_m, sp.vel_ned_mps, (sp.yaw_rad,), est.pos_ned_m,
             est.vel_ned_mps, est.q_frd_to_ned, *true_part, tgt.q_frd_to_ned,
             (out.thrust_normalised,), tgt.body_rate_frd_radps,
             (estimate_age_s * 1e3, lateness_s * 1e3), self._diagnostics(out.diagnostics)),
            dtype=float,
        )  # fmt: skip
        self._rows.append(row)
        self._phases.append(phase)
        if self._file is not None:
            self._file.write(_csv_line(row, phase).encode())

    def _diagnostics(self, diagnostics: dict[str, float | np.ndarray]) -> np.ndarray:
        """The diagnostics in the header's columns (NaN for any missing)."""
        columns = self._diag_columns or []
        if sorted(diagnostics) == self._diag_keys:
            parts = [np.ravel(diagnostics[k]) for k in self._diag_keys]
            flat = np.concatenate(parts) if parts else np.empty(0)
            if flat.size == len(columns):
                return flat
        named = _flat(diagnostics)
        return np.array([named.get(c, math.nan) for c in columns], dtype=float)

    def columns(self) -> dict[str, np.ndarray]:
        """The log so far as columns, as ``read_flight_csv`` returns them."""
        names = [n for n in self.header if n != "phase"]
        table = np.array(self._rows, dtype=float).reshape(len(self._rows), len(names))
        out = {name: table[:, i] for i, name in enumerate(names)}
        out["phase"] = np.array(self._phases, dtype=str)
        return out

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


_NO_TRUTH = np.full(11, math.nan)


def _csv_line(row: np.ndarray, phase: str) -> str:
    """One CSV row as ``csv.writer`` writes it: the time, the phase, the numbers with six
    decimals, empty where not finite (one ``%`` for a finite row: 64 numbers in 30 µs)."""
    if any(c in phase for c in ',"\r\n'):
        phase = '"' + phase.replace('"', '""') + '"'
    values = row.tolist()
    if np.isfinite(row).all():
        numbers = (",%.6f" * (len(values) - 1)) % tuple(values[1:])
    else:
        numbers = "".join("," + (f"{v:.6f}" if math.isfinite(v) else "") for v in values[1:])
    first = f"{values[0]:.6f}" if math.isfinite(values[0]) else ""
    return f"{first},{phase}{numbers}\r\n"


def read_flight_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A control log as columns: floats (NaN where empty), ``phase`` as strings."""
    file = Path(path)
    try:
        text = file.read_text()
    except UnicodeDecodeError:
        raise ValueError(f"{file}: not a companion flight log (not text)") from None
    if text and not text.endswith("\n"):
        # Rows are appended whole; a last line without its newline was cut short by a crash
        # or a full disk, so its last number may be truncated: it is left out.
        text = text[: text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise ValueError(f"{file}: empty flight log") from None
    rows = list(reader)
    ragged = next((k for k, r in enumerate(rows) if len(r) != len(header)), None)
    if ragged is not None:
        raise ValueError(
            f"{file}: row {ragged + 2} has {len(rows[ragged])} fields, the header {len(header)}"
        )
    missing = [c for c in ("time_s", "phase", "ref_n", "est_n") if c not in header]
    if missing:
        raise ValueError(f"{file}: not a companion flight log (no {', '.join(missing)} column)")
    columns: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        raw = [r[i] for r in rows]
        if name == "phase":
            columns[name] = np.array(raw, dtype=str)
        else:
            try:
                columns[name] = np.array([float(v) if v else np.nan for v in raw])
            except ValueError:
                raise ValueError(f"{file}: column {name} holds a non-number") from None
    return columns
