"""``flightstack fly`` / ``daemon`` / ``report``: bad input is refused with one clear line
before anything is sent to a vehicle."""

from __future__ import annotations

import pytest

from flightstack.__main__ import build_parser, main
from flightstack.companion.daemon import load_config
from flightstack.companion.errors import ConfigError


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--connect", "udp:/14540"], "cannot read vehicle URL 'udp:/14540'"),
        (["--connect", "udpin://0.0.0.0:99999"], "port 99999 out of range"),
        (["--trajectory", "circle"], "neither hover, helix, bowtie, mission nor an existing"),
        (["--param", "helix_radius_m=-2"], "helix_radius_m must be finite and > 0, got -2"),
        (["--param", "radius=2"], "unknown trajectory parameter(s) radius"),
        (["--rate", "50"], "rate_hz must be between 100 and 250, got 50"),
        (["--airframe", "zeppelin"], "airframe:"),
    ],
)
def test_fly_refuses_bad_input_before_connecting(capsys, argv, message):
    code, _out, err = run(capsys, "fly", *argv)
    assert code == 1
    assert err.startswith("flightstack: error: ") and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_bad_waypoint_file_names_the_file_and_the_entry(capsys, tmp_path):
    route = tmp_path / "route.toml"
    route.write_text("[[waypoint]]\nn = 1.0\ne = 2.0\nd = 3.0\n")
    code, _out, err = run(capsys, "fly", "--trajectory", str(route))
    assert code == 1 and f"{route}: waypoint 1: waypoint altitude -3 m" in err


def test_the_fly_contract_options_exist():
    args = build_parser().parse_args(
        ["fly", "--connect", "udpin://0.0.0.0:14541", "--trajectory", "bowtie", "--controller",
         "se3", "--estimator", "none", "--log", "out", "--no-arm", "--json"]
    )  # fmt: skip
    assert (args.connect, args.trajectory, args.controller, args.estimator) == (
        "udpin://0.0.0.0:14541", "bowtie", "se3", "none",
    )  # fmt: skip
    assert args.no_arm and args.json and args.log == "out"
    demo = build_parser().parse_args(["demo", "--duration", "20", "--json"])  # unchanged
    assert demo.duration == 20.0 and demo.controller == "asmc"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[flight]\ntrajectory = 'helix'\nspeed = 3\n", "unknown key flight.speed"),
        ("[flight]\narm = 'yes'\n", "flight.arm must be true or false, got 'yes'"),
        ("[vehicle]\nurl = 'udpin://:14540x'\n", "cannot read vehicle URL"),
        ("[trajectory]\naltitude_m = 'high'\n", "altitude_m must be a number, got 'high'"),
        ("[health]\nmax_eph = 1\n", "unknown key health.max_eph"),
        ("[flight]\non_signal = 'panic'\n", "on_signal must be 'hold' or 'land', got 'panic'"),
        ("[timeouts]\ntelemetry_timeout_s = 2.0\n", "below COM_OF_LOSS_T"),
        ("[weather]\nwind = 3\n", "unknown table(s) weather"),
        ("[flight\n", "not valid TOML"),
        ("[vehicle]\nsystem_id = 300\n", "system_id must be a MAVLink id 1-255, got 300"),
        ("[vehicle]\ncomponent_id = 0\n", "component_id must be a MAVLink id 1-255, got 0"),
        ("[vehicle]\nsystem_id = 2.5\n", "vehicle.system_id must be an integer, got 2.5"),
        ("[health]\nmax_eph_m = nan\n", "health.max_eph_m must be a finite number >= 0"),
        ("[health]\nmin_battery_pct = -5\n", "health.min_battery_pct must be a finite"),
    ],
)
def test_bad_configuration_files_name_file_key_and_value(tmp_path, text, message):
    path = tmp_path / "companion.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_the_example_configuration_is_valid():
    from pathlib import Path

    config = load_config(Path(__file__).parents[1] / "docs" / "companion.example.toml")
    assert config.trajectory == "helix" and config.on_signal == "land"


def test_daemon_with_a_bad_config_exits_1_with_one_line(capsys, tmp_path):
    path = tmp_path / "companion.toml"
    path.write_text("[flight]\ncontroller = 'lqr'\n")
    code, out, err = run(capsys, "daemon", "--config", str(path))
    assert code == 1 and "unknown controller 'lqr'" in err and out == ""


def test_report_of_a_missing_log_is_one_line(capsys, tmp_path):
    code, _out, err = run(capsys, "report", str(tmp_path / "nothing.csv"))
    assert code == 1 and "no flight log at" in err
