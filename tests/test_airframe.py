"""Airframe files: built-in ones carry their published values; bad files say what is wrong."""

import math

import pytest

from flightstack.airframe import AirframeError, builtin_airframes, load_airframe, parse_airframe


def test_builtin_airframes_have_published_values():
    assert {"iris", "x500"} <= set(builtin_airframes())
    iris, x500 = load_airframe("iris"), load_airframe("x500")
    assert iris.mass_kg == 1.5 and x500.mass_kg == 2.0
    assert iris.thrust_coefficient == 5.84e-6 and x500.thrust_coefficient == 8.54858e-6
    assert iris.torque_coefficient == pytest.approx(0.06 * 5.84e-6)
    assert x500.torque_coefficient == pytest.approx(0.016 * 8.54858e-6, rel=1e-5)
    assert (iris.motor_time_constant_up_s, iris.motor_time_constant_down_s) == (0.0125, 0.025)
    assert 1.5 < iris.max_thrust_n / iris.weight_n < 2.5


def test_quad_x_geometry_follows_px4_motor_order(iris):
    front_right, rear_left, front_left, rear_right = iris.rotors
    assert front_right.position_frd_m[0] > 0 and front_right.position_frd_m[1] > 0
    assert rear_left.position_frd_m[0] < 0 and rear_left.position_frd_m[1] < 0
    assert front_left.position_frd_m[0] > 0 and front_left.position_frd_m[1] < 0
    assert rear_right.position_frd_m[0] < 0 and rear_right.position_frd_m[1] > 0
    assert [r.spin for r in iris.rotors] == [1, 1, -1, -1]
    for rotor in iris.rotors:
        assert math.hypot(*rotor.position_frd_m[:2]) == pytest.approx(0.25)


def test_user_file_loads_by_path(tmp_path):
    path = tmp_path / "mine.toml"
    text = load_text("iris").replace('name = "iris"', 'name = "mine"').replace("1.5\n", "1.2\n", 1)
    path.write_text(text)
    assert load_airframe(path).name == "mine"


def load_text(name):
    from flightstack.airframe import AIRFRAME_DIR

    return (AIRFRAME_DIR / f"{name}.toml").read_text()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.pop("mass_kg"), "'mass_kg' is missing"),
        (lambda t: t.update(mass_kg=-1.0), "'mass_kg' must be finite and > 0"),
        (lambda t: t.update(mass_kg="heavy"), "'mass_kg' must be a number"),
        (lambda t: t.update(mass_kg=True), "'mass_kg' must be a number"),
        (lambda t: t.update(mass_kg=math.nan), "'mass_kg' must be finite"),
        (lambda t: t.update(inertia_kgm2=[0.1, 0.1]), "'inertia_kgm2' must be a list of 3"),
        (lambda t: t.update(inertia_kgm2=[0.01, 0.01, 0.5]), "triangle inequality"),
        (lambda t: t["rotors"].pop("thrust_coefficient"), "'rotors.thrust_coefficient' is missing"),
        (lambda t: t["rotors"].update(frame="hexa_x"), "'rotors.frame' must be one of"),
        (lambda t: t["rotors"].update(speed_max_radps=0.0), "'rotors.speed_max_radps' must be"),
        (
            lambda t: t["rotors"].update(speed_min_radps=2000.0),
            "must exceed 'rotors.speed_min_radps'",
        ),
        (lambda t: t["rotors"].update(time_constant_up_s=0), "'rotors.time_constant_up_s' must be"),
        (lambda t: t["rotors"].update(speed_max_radps=500.0), "cannot lift the vehicle"),
        (
            lambda t: t["aerodynamics"].update(linear_drag_nspm=[0.1, -0.1, 0.1]),
            "'aerodynamics.linear_drag_nspm[1]'",
        ),
        (lambda t: t.update(colour="red"), "'colour' is not a known field"),
        (lambda t: t.pop("rotors"), "'rotors' is missing"),
    ],
)
def test_invalid_airframe_names_the_field(iris_table, edit, message):
    edit(iris_table)
    with pytest.raises(AirframeError, match=message.replace("[", r"\[").replace("(", r"\(")):
        parse_airframe(iris_table, "test.toml")


def test_unreadable_files_give_clear_errors(tmp_path):
    with pytest.raises(AirframeError, match="neither a file nor a built-in airframe"):
        load_airframe("no-such-frame")
    broken = tmp_path / "broken.toml"
    broken.write_text("mass_kg = = 1")
    with pytest.raises(AirframeError, match="not valid TOML"):
        load_airframe(broken)
