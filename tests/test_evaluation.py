"""The evaluation harness and the thesis-reproduction tool, on short real runs."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightstack.controllers.pd import pd_controller
from sitl import evaluation as ev

ROOT = Path(__file__).resolve().parents[1]
METRICS = {
    "pos_rmse_m", "pos_max_m", "att_rmse_deg", "roll_rmse_rad", "pitch_rmse_rad",
    "yaw_rmse_rad", "chattering", "effort",
}  # fmt: skip


def test_scenarios_are_the_thesis_set():
    assert set(ev.THESIS_SCENARIOS) == {
        "step", "helix_calm", "helix_gust", "helix_wind", "bowtie_wind", "helix_wind_gnss",
    }  # fmt: skip
    assert ev.THESIS_SCENARIOS["helix_wind_gnss"].gnss == "standard"


def test_step_scores_include_settling_and_overshoot(iris):
    scenario = ev.THESIS_SCENARIOS["step"]
    log = ev.run(scenario, ev.Contender("pd", pd_controller, None), iris, seed=1)
    scores = ev.score(log, scenario, iris)
    assert METRICS | {"settling_s", "overshoot_pct"} <= set(scores)
    assert 0.5 < scores["settling_s"] < 8.0
    assert np.allclose(log.pos_ned_m[-1], ev.STEP_END_NED_M, atol=0.05)


def test_runs_are_deterministic_for_a_seed(iris):
    scenario = ev.THESIS_SCENARIOS["helix_wind"]
    short = ev.Scenario("short", scenario.reference, 3.0, 5.0, True, True, score_after_s=1.0)
    contender = ev.Contender("pd", pd_controller, ev.navigation_filter)
    a, b = (ev.run(short, contender, iris, seed=4) for _ in range(2))
    c = ev.run(short, contender, iris, seed=5)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.estimate, b.estimate)
    assert not np.array_equal(a.state, c.state)


def test_estimate_not_truth_reaches_the_controller(iris):
    scenario = ev.Scenario("hover", ev.HELIX, 2.0, score_after_s=0.5)
    log = ev.run(scenario, ev.Contender("pd", pd_controller, ev.navigation_filter), iris, seed=2)
    truth = log.state[:, :3]
    assert not np.array_equal(log.estimate[:, :3], truth)
    assert np.abs(log.estimate[50:, :3] - truth[50:]).max() < 0.2


@pytest.mark.parametrize("args", [["--scenarios", "nope"], ["--seeds", "0"]])
def test_reproduce_tool_refuses_bad_options(tmp_path, args):
    result = subprocess.run(
        [sys.executable, "tools/reproduce_thesis.py", "--out", str(tmp_path), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2


def test_reproduce_tool_writes_results_tables_and_figures(tmp_path):
    result = subprocess.run(
        [
            sys.executable, "tools/reproduce_thesis.py", "--out", str(tmp_path), "--json",
            "--scenarios", "step", "--controllers", "asmc_kf,smc", "--seeds", "2",
        ],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["runs"] == 4
    results = json.loads((tmp_path / "results.json").read_text())
    entry = results["step"]["asmc_kf"]
    assert METRICS | {"settling_s", "overshoot_pct"} <= set(entry)
    assert set(entry["std"]) >= METRICS  # two seeds: mean ± std
    assert "| pos_rmse_m |" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "step_path3d.png").stat().st_size > 10_000
