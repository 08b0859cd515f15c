"""The companion flying the SITL vehicle over real UDP: ``flightstack fly`` / ``daemon``
against a ``sitl`` process at --speedup 5, each test on its own instance (40-44)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from sitl_process import sitl_vehicle

SPEEDUP = 5.0
COM_OF_LOSS_T_S = 1.0
PERIOD_S = 0.01  # the companion's 100 Hz
# Instances 40-49: ports no other suite's vehicles use.


def vehicle(instance: int, *extra: str):
    return sitl_vehicle(instance, SPEEDUP, *extra)


def url(instance: int) -> str:
    return f"udpin://0.0.0.0:{14540 + instance}"


def flightstack(*args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", *args],
        capture_output=True, text=True, timeout=timeout_s,
    )  # fmt: skip


def last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def start_daemon(config: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "flightstack", "daemon", "--config", str(config)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def wait_for_event(process: subprocess.Popen[str], event: str, timeout_s: float = 120.0) -> dict:
    """Read the daemon's JSON lines until ``event`` (a phase name counts as an event)."""
    deadline = time.monotonic() + timeout_s
    assert process.stdout is not None
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        record = json.loads(line)
        if record["event"] == event or record.get("phase") == event:
            return record
    raise AssertionError(f"no {event!r} from the daemon; stderr: {process.stderr.read()}")


def write_config(path: Path, instance: int, **tables: dict) -> Path:
    lines = [f'[vehicle]\nurl = "{url(instance)}"\n']
    for name, values in tables.items():
        lines.append(f"[{name}]")
        for key, value in values.items():
            lines.append(f"{key} = {json.dumps(value)}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_offboard_hover(tmp_path):
    with vehicle(40):
        run = flightstack(
            "fly", "--connect", url(40), "--trajectory", "hover", "--param", "hover_s=6",
            "--log", str(tmp_path), "--json",
        )  # fmt: skip
    assert run.returncode == 0, run.stderr
    summary = last_json(run.stdout)
    assert summary["outcome"] == "completed" and summary["landed"] is True
    assert summary["metrics_against"] == "truth"
    assert summary["pos_rmse_m"] < 0.15 and summary["att_rmse_deg"] < 3.0
    assert summary["setpoints_sent"] > 500
    # Timing quality is tools/bench_companion.py's; here only: never a failsafe-sized gap.
    assert summary["max_setpoint_gap_ms"] < 1000 * COM_OF_LOSS_T_S
    assert (tmp_path / "flight.tlog").stat().st_size > 100_000
    report = flightstack("report", str(tmp_path), "--json")
    assert report.returncode == 0, report.stderr
    assert last_json(report.stdout)["pos_rmse_m"] == pytest.approx(summary["pos_rmse_m"], 1e-3)
    assert (tmp_path / "position.png").exists()


def test_helix_in_wind_tracks_as_well_as_in_process():
    from flightstack.airframe import load_airframe
    from flightstack.controllers.catalog import build_controller
    from sitl import evaluation

    seed = 3
    with vehicle(41, "--wind-mps", "5", "--wind-dir-deg", "270", "--seed", str(seed)):
        run = flightstack(
            "fly", "--connect", url(41), "--trajectory", "helix", "--controller", "asmc",
            "--json",
        )  # fmt: skip
    assert run.returncode == 0, run.stderr
    companion = last_json(run.stdout)
    assert companion["outcome"] == "completed" and companion["landed"] is True
    # The same helix, wind, seed, controller and estimator, flown in one process.
    iris = load_airframe("iris")
    scenario = evaluation.Scenario("helix_wind5", evaluation.HELIX, 40.0, wind_speed_mps=5.0)
    contender = evaluation.Contender(
        "asmc", lambda a: build_controller("asmc", a), evaluation.navigation_filter
    )
    log = evaluation.run(scenario, contender, iris, seed, wind_from_deg=270.0)
    in_process = evaluation.score(log, scenario, iris)["pos_rmse_m"]
    assert companion["pos_rmse_m"] <= 1.5 * in_process, (companion["pos_rmse_m"], in_process)


def tlog_messages(path: Path, kinds: list[str]) -> list:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match(type=kinds)) is not None:
        out.append(m)
    return out


def test_the_vehicle_fails_safe_when_the_companion_is_killed(tmp_path):
    config = write_config(
        tmp_path / "fly.toml", 42, flight={"trajectory": "hover"}, trajectory={"hover_s": 60.0}
    )
    with vehicle(42, "--log", str(tmp_path / "vehicle")):
        daemon = start_daemon(config)
        try:
            wait_for_event(daemon, "pattern")
            daemon.send_signal(signal.SIGKILL)
            daemon.wait(timeout=10)
            time.sleep((COM_OF_LOSS_T_S + 2.0) / SPEEDUP + 1.0)
        finally:
            daemon.kill()
    messages = tlog_messages(
        tmp_path / "vehicle" / "onboard.tlog", ["SET_ATTITUDE_TARGET", "STATUSTEXT", "HEARTBEAT"]
    )
    last_setpoint = max(m._timestamp for m in messages if m.get_type() == "SET_ATTITUDE_TARGET")
    failsafe = [
        m._timestamp
        for m in messages
        if m.get_type() == "STATUSTEXT" and "No offboard signal" in m.text
    ]
    assert failsafe, "the vehicle never reported the offboard loss"
    # Stamps are the vehicle's simulation time: the failsafe within COM_OF_LOSS_T + a period.
    assert 0.9 < failsafe[0] - last_setpoint <= COM_OF_LOSS_T_S + PERIOD_S
    modes = [m.custom_mode for m in messages if m.get_type() == "HEARTBEAT"
             and m._timestamp > failsafe[0] and m.get_srcComponent() == 1]  # fmt: skip
    assert modes and modes[0] == 0x03040000  # the offboard-loss action: AUTO.LOITER (Hold)


def test_sigterm_lands_the_vehicle_and_the_daemon_exits_0(tmp_path):
    config = write_config(
        tmp_path / "fly.toml", 43, flight={"trajectory": "hover", "on_signal": "land"},
        trajectory={"hover_s": 60.0},
    )  # fmt: skip
    with vehicle(43):
        daemon = start_daemon(config)
        try:
            wait_for_event(daemon, "pattern")
            daemon.send_signal(signal.SIGTERM)
            out, err = daemon.communicate(timeout=120)
        finally:
            daemon.kill()
    assert daemon.returncode == 0, err
    records = [json.loads(line) for line in out.splitlines()]
    assert any(r["event"] == "handover" and r["mode"] == "AUTO.LAND" for r in records)
    summary = records[-1]
    assert summary["event"] == "summary" and summary["outcome"] == "handover"
    assert summary["landed"] is True and summary["disarmed"] is True


def test_the_daemon_refuses_an_unhealthy_vehicle(tmp_path):
    config = write_config(
        tmp_path / "fly.toml", 44, flight={"trajectory": "hover"}, health={"max_eph_m": 0.2}
    )
    with vehicle(44, "--gnss", "standard"):  # 0.5 m single-point GNSS, the job wants 0.2 m
        daemon = start_daemon(config)
        out, _err = daemon.communicate(timeout=120)
    assert daemon.returncode == 1
    summary = json.loads(out.splitlines()[-1])
    assert summary["outcome"] == "refused"
    assert (
        "refusing to engage: GNSS horizontal accuracy 0.50 m is worse than the 0.2 m"
        in (summary["reason"])
    )
    assert summary["setpoints_sent"] == 0
