"""The command lines as a user runs them: real processes, real files, exit codes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd=ROOT):
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def test_demo_flies_and_writes_a_plot_and_a_log(tmp_path):
    out = tmp_path / "demo"
    result = run("-m", "flightstack", "demo", "--out", str(out), "--duration", "16", "--json")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["sim_time_s"] > 15.9
    assert 4.5 < figures["max_altitude_m"] < 6.5
    assert 0 < figures["takeoff_time_to_95pct_s"] < 6
    assert figures["helix_rmse_m"] < 1.5
    assert (out / "position.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "flight_log.npz").stat().st_size > 1000


def test_demo_summary_is_readable_without_json(tmp_path):
    result = run(
        "-m", "flightstack", "demo", "--out", str(tmp_path), "--duration", "16", "--wind", "0"
    )
    assert result.returncode == 0, result.stderr
    assert "helix tracking RMSE" in result.stdout


def test_demo_refuses_bad_options(tmp_path):
    result = run("-m", "flightstack", "demo", "--out", str(tmp_path), "--duration", "-1")
    assert result.returncode == 2 and "must be > 0" in result.stderr
    result = run("-m", "flightstack", "demo", "--out", str(tmp_path), "--duration", "12")
    assert result.returncode == 1 and "duration must exceed 15 s" in result.stderr
    result = run("-m", "flightstack", "demo", "--out", str(tmp_path), "--airframe", "nope")
    assert result.returncode == 1 and "neither a file nor a built-in airframe" in result.stderr


def test_sitl_airframe_validates_files(tmp_path):
    good = run("-m", "sitl", "airframe", "x500", "--json")
    assert good.returncode == 0
    assert json.loads(good.stdout)["thrust_to_weight"] > 1.5
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (ROOT / "flightstack/airframes/iris.toml").read_text().replace("mass_kg = 1.5", "")
    )
    result = run("-m", "sitl", "airframe", str(bad))
    assert result.returncode == 1
    assert "field 'mass_kg' is missing" in result.stderr


def test_bench_prints_its_figures_as_json():
    result = run(
        "tools/bench_sitl.py", "--steps", "3000", "--batch-steps", "3", "--rotorpy-steps", "20"
    )
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["rtf_1khz"] > 1  # an order of magnitude only: timing is the benchmark's job
    assert figures["batched_steps_per_s"] > 1000


def test_vehicle_bench_breaks_a_cycle_down_by_part():
    result = run("tools/bench_vehicle.py", "--skip-speedup", "--cold", "--breakdown")
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["headless_mission_ok"] and figures["headless_rtf"] > 1
    parts = figures["breakdown_us_per_cycle"]
    top = {k: v for k, v in parts.items() if "." not in k and k != "other"}
    assert set(top) == {"poll", "sense", "control", "wind", "plant", "publish"}
    assert all(v > 0 for v in top.values())
    inner = sum(v for k, v in parts.items() if k.startswith("control."))
    assert 0 < inner < parts["control"]  # the navigator and loops run inside the cycle
    assert sum(top.values()) < figures["breakdown_cycle_us"]


def test_vehicle_bench_flies_the_instruction_counts_flight_and_needs_valgrind(tmp_path):
    result = run("tools/bench_vehicle.py", "--fly-for", "0.2")  # what callgrind runs
    assert result.returncode == 0, result.stderr
    result = run(
        "-c",
        "import shutil, sys; sys.path.insert(0, 'tools'); import bench_vehicle; "
        "shutil.which = lambda name: None; bench_vehicle.instructions_per_cycle()",
    )
    assert result.returncode == 1
    assert "--instructions needs valgrind" in result.stderr
    result = run("tools/bench_vehicle.py", "--fly-for", "nan")
    assert result.returncode == 2 and "--fly-for must be a number of seconds" in result.stderr
    sys.path.insert(0, str(ROOT / "tools"))
    from bench_vehicle import _callgrind_total

    out = tmp_path / "run.callgrind"
    out.write_text("events: Ir\nsummary: 123456\ntotals: 123456\n")
    assert _callgrind_total(out) == 123456
    out.write_text("events: Ir\n")
    with pytest.raises(SystemExit, match="no summary line"):
        _callgrind_total(out)


def test_companion_bench_flies_and_says_what_the_machine_took():
    result = run(
        "tools/bench_companion.py", "--seconds", "2", "--instance", "46",
        "--realtime-priority", "0",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures["control_step_us_median"] > 0
    (flight,) = figures["flights"]
    assert flight["setpoints"] > 1000  # a 100 Hz hover of ~20 s of vehicle time
    assert 0 < flight["within_one_period_pct"] <= 100
    assert flight["max_setpoint_gap_ms"] < 1000  # never a failsafe-sized gap
    assert flight["host_steal_ms"] >= 0 and flight["companion_involuntary_switches"] >= 0
    assert "host steal" in result.stdout


@pytest.mark.parametrize("option", ["--flights=0", "--seconds=inf", "--rate=nan", "--speedup=-1"])
def test_companion_bench_refuses_bad_options_naming_them(option):
    result = run("tools/bench_companion.py", option, "--skip-flight")
    assert result.returncode == 2
    assert f"{option.split('=')[0]} must be a positive number" in result.stderr
