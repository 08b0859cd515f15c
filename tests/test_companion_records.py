"""The companion's flight records: the CSV round trip, the tlog, and the report's metrics."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from flightstack import metrics
from flightstack.companion.loop import ControlOutput
from flightstack.companion.records import FlightCsv, TlogRecorder, read_flight_csv
from flightstack.companion.report import (
    aligned_truth,
    timing_metrics,
    tracking_metrics,
    write_figures,
)
from flightstack.controllers import AttitudeTarget
from flightstack.frames import quat_from_euler
from flightstack.reference import Setpoint
from flightstack.state import VehicleState


def output(t: float, ref_n: float, est_n: float) -> ControlOutput:
    estimate = VehicleState(np.array([est_n, 0.0, -5.0]))
    target = AttitudeTarget(quat_from_euler(0.0, 0.02, 0.0), 14.7)
    diagnostics = {"k_pos": np.array([5.0, 5.5, 6.0]), "s_pos": np.zeros(3)}
    return ControlOutput(t, t, Setpoint(np.array([ref_n, 0.0, -5.0])), estimate, target, 0.45,
                         diagnostics)  # fmt: skip


def flight(path, with_truth: bool) -> FlightCsv:
    log = FlightCsv(path)
    for k in range(300):
        t = 10.0 + 0.01 * k
        phase = "settle" if k < 100 else "pattern"
        truth = (t, VehicleState(np.array([0.1 * math.sin(k), 0.0, -5.0]))) if with_truth else None
        log.write(output(t, 0.0, 0.05), phase, truth, 0.002, 0.003 if k != 250 else 0.02)
    log.close()
    return log


def test_the_csv_reads_back_what_was_written(tmp_path):
    log = flight(tmp_path / "flight.csv", with_truth=True)
    columns = read_flight_csv(tmp_path / "flight.csv")
    memory = log.columns()
    assert set(columns) == set(memory)
    for name, values in memory.items():
        if name == "phase":
            assert list(columns[name]) == list(values)
        else:
            assert columns[name] == pytest.approx(values, abs=1e-6, nan_ok=True)
    assert columns["diag_k_pos_2"][0] == pytest.approx(6.0)


def test_a_log_cut_short_reads_up_to_its_last_whole_row(tmp_path):
    path = tmp_path / "flight.csv"
    flight(path, with_truth=True)
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) - 40])  # a crash mid-row
    columns = read_flight_csv(path)
    assert len(columns["time_s"]) == 299 and np.isfinite(columns["time_s"]).all()
    assert math.isfinite(timing_metrics(columns, 100.0)["max_setpoint_gap_ms"])
    lines = whole.split(b"\r\n")
    lines[6] += b",1"  # line 7 (the header is line 1): one field too many
    path.write_bytes(b"\r\n".join(lines))
    with pytest.raises(ValueError, match="row 7 has"):
        read_flight_csv(path)
    path.write_bytes(b"\x00\xff\x12")
    with pytest.raises(ValueError, match=r"flight\.csv: not a companion flight log"):
        read_flight_csv(path)


def test_metrics_use_the_shared_definitions_over_the_scored_pattern(tmp_path):
    columns = flight(tmp_path / "flight.csv", with_truth=True).columns()
    figures = tracking_metrics(columns, score_after_s=0.5)
    window = (columns["phase"] == "pattern") & (columns["time_s"] >= 11.0 + 0.5)
    truth = np.column_stack([columns[f"truth_{a}"] for a in "ned"])[window]
    ref = np.column_stack([columns[f"ref_{a}"] for a in "ned"])[window]
    assert figures["metrics_against"] == "truth"
    assert figures["scored_samples"] == int(window.sum())
    assert figures["pos_rmse_m"] == pytest.approx(metrics.rmse(truth - ref), abs=1e-4)
    # Flown level, asked for 0.02 rad of pitch.
    assert figures["att_rmse_deg"] == pytest.approx(math.degrees(0.02), abs=1e-3)
    timing = timing_metrics(columns, rate_hz=100.0)
    assert timing["deadline_misses"] == 1 and timing["max_setpoint_gap_ms"] == pytest.approx(10)


def test_without_truth_the_metrics_say_they_are_against_the_estimate(tmp_path):
    columns = flight(None, with_truth=False).columns()
    figures = tracking_metrics(columns, score_after_s=0.0)
    assert str(figures["metrics_against"]).startswith("estimate")
    assert figures["pos_rmse_m"] == pytest.approx(0.05, abs=1e-6)


def test_figures_are_written(tmp_path):
    columns = flight(tmp_path / "flight.csv", with_truth=True).columns()
    files = write_figures(columns, tmp_path / "figs", "test flight")
    names = {f.name for f in files}
    assert {"position.png", "path.png", "attitude_error.png", "gains.png", "timing.png"} <= names
    assert all(os.path.getsize(f) > 1000 for f in files)


def test_tlog_records_are_stamped_on_the_vehicle_clock(tmp_path):
    now = {"t": 5.0}
    tlog = TlogRecorder(tmp_path / "flight.tlog", lambda: now["t"])
    tlog.write(b"\xfd" + bytes(11), True)
    now["t"] = 5.25
    tlog.write(b"\xfd" + bytes(11), False)
    tlog.close()
    data = (tmp_path / "flight.tlog").read_bytes()
    first, second = int.from_bytes(data[:8], "big"), int.from_bytes(data[20:28], "big")
    assert second - first == 250_000


def test_truth_logged_slower_than_the_rows_is_interpolated_to_each_rows_time():
    def true_n(t: float) -> float:
        return 0.3 * math.sin(2.0 * t)

    def true_q(t: float) -> np.ndarray:
        return quat_from_euler(0.0, 0.0, 0.5 * t)

    log = FlightCsv()
    for k in range(300):  # rows at 100 Hz, the latest true sample at 50 Hz
        t = 10.0 + 0.01 * k
        t_truth = 10.0 + 0.02 * (k // 2)
        truth = VehicleState(np.array([true_n(t_truth), 0.0, -5.0]), q_frd_to_ned=true_q(t_truth))
        log.write(output(t, 0.0, 0.05), "pattern", (t_truth, truth), 0.002, 0.003)
    columns = log.columns()
    aligned = aligned_truth(columns)
    inside = np.isfinite(aligned["truth_n"])
    assert inside.sum() == 299  # the last row is past the last true sample
    exact = np.array([true_n(t) for t in columns["time_s"][inside]])
    assert np.abs(aligned["truth_n"][inside] - exact).max() < 2e-4
    yaw = 2.0 * np.arctan2(aligned["truth_qz"][inside], aligned["truth_qw"][inside])
    assert np.abs(np.angle(np.exp(1j * (yaw - 0.5 * columns["time_s"][inside])))).max() < 1e-4
    figures = tracking_metrics(columns, score_after_s=0.0)
    assert figures["scored_samples"] == 299
    assert figures["pos_rmse_m"] == pytest.approx(metrics.rmse(exact), abs=1e-4)
