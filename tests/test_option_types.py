"""The options' value types, and every command line refusing a bad seed before it starts."""

import argparse

import pytest

from flightstack.__main__ import build_parser as flightstack_parser
from flightstack.option_types import integer, number, seed
from mission.__main__ import build_parser as mission_parser
from sitl.__main__ import build_parser as sitl_parser


def test_seed_is_a_non_negative_integer():
    assert seed("0") == 0 and seed("123456789012345678901234") == 123456789012345678901234
    for bad, why in (("-1", "must be a seed >= 0"), ("1.5", "integer seed"), ("x", "integer")):
        with pytest.raises(argparse.ArgumentTypeError, match=why):
            seed(bad)


def test_integer_and_number_name_their_bounds():
    assert integer(0)("7") == 7 and integer(1, 3)("3") == 3
    with pytest.raises(argparse.ArgumentTypeError, match="must be 1-3, got 4"):
        integer(1, 3)("4")
    with pytest.raises(argparse.ArgumentTypeError, match="not an integer"):
        integer(0)("2.0")
    assert number(0)("0") == 0.0 and number(0, 20)("20") == 20.0
    with pytest.raises(argparse.ArgumentTypeError, match="must be > 0, got 0"):
        number(0, strict_low=True)("0")
    with pytest.raises(argparse.ArgumentTypeError, match="must be >= 0 and <= 20, got 21"):
        number(0, 20)("21")
    for bad in ("inf", "nan", "-inf"):
        with pytest.raises(argparse.ArgumentTypeError, match="must be >= 0"):
            number(0)(bad)


@pytest.mark.parametrize(
    ("parser", "argv", "option"),
    [
        (sitl_parser, ["--seed", "-1"], "--seed"),
        (sitl_parser, ["--world", "-4"], "--world"),
        (sitl_parser, ["--camera", "nope"], "--camera"),
        (flightstack_parser, ["demo", "--seed", "-2"], "--seed"),
        (flightstack_parser, ["demo", "--wind", "inf"], "--wind"),
        (flightstack_parser, ["survey", "--seed", "-1"], "--seed"),
        (flightstack_parser, ["survey", "--world-seed", "-1"], "--world-seed"),
        (flightstack_parser, ["survey", "--max-inspections", "-1"], "--max-inspections"),
        (mission_parser, ["train", "--seed", "-1"], "--seed"),
        (mission_parser, ["train", "--torch-seed", "-1"], "--torch-seed"),
    ],
)
def test_bad_values_are_usage_errors_naming_the_option(capsys, parser, argv, option):
    with pytest.raises(SystemExit) as exit_:
        parser().parse_args(argv)
    assert exit_.value.code == 2
    assert f"argument {option}:" in capsys.readouterr().err
