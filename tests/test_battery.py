"""The simulated pack: drain with rotor power, voltage sag, coulomb counting, PX4 warnings."""

from __future__ import annotations

import numpy as np
import pytest

from flightstack.airframe import load_airframe
from sitl.vehicle.battery import (
    Battery,
    BatteryModel,
    BatteryWarning,
    cell_open_circuit_voltage,
    rotor_shaft_power_w,
)
from sitl.vehicle.params import vehicle_params


@pytest.fixture(scope="module")
def iris():
    return load_airframe("iris")


def hover(iris):
    return np.full(4, iris.hover_rotor_speed_radps)


def test_ocv_curve_is_monotonic() -> None:
    socs = np.linspace(0.0, 1.0, 101)
    v = [cell_open_circuit_voltage(s) for s in socs]
    assert np.all(np.diff(v) >= 0.0)
    assert v[-1] == pytest.approx(4.2) and v[0] < 3.4


def test_drains_monotonically_and_sags_under_load(iris) -> None:
    bat = Battery(vehicle_params())
    idle = bat.update(0.0, np.zeros(4), iris)
    assert idle.remaining == 1.0 and idle.voltage_v == pytest.approx(16.8, abs=0.05)
    prev = idle
    for t in range(1, 300):
        s = bat.update(float(t), hover(iris), iris)
        assert s.remaining <= prev.remaining and s.consumed_mah >= prev.consumed_mah
        assert s.voltage_v <= prev.voltage_v + 1e-9
        prev = s
    assert prev.current_a > 10.0 and prev.voltage_v < 16.8
    loaded_v = prev.voltage_v
    rest = bat.update(300.0, np.zeros(4), iris)
    assert rest.voltage_v > loaded_v  # the sag recovers without load
    assert rest.current_a < 1.0  # avionics only


def test_power_grows_with_thrust(iris) -> None:
    m = BatteryModel()
    p_hover = rotor_shaft_power_w(hover(iris), iris, m)
    p_more = rotor_shaft_power_w(hover(iris) * 1.2, iris, m)
    assert p_more == pytest.approx(p_hover * 1.2**3, rel=1e-9)  # T^1.5 ∝ ω^3
    assert 100.0 < p_hover < 250.0


def test_iris_hover_endurance(iris) -> None:
    """A 5000 mAh 4S Iris hovers about 18 min to the low warning, about 21 min to empty."""
    bat = Battery(vehicle_params())
    w = hover(iris)
    first = {}
    t = 0.0
    while bat.state.remaining > 0.0 and t < 3600.0:
        s = bat.update(t, w, iris)
        first.setdefault(s.warning, t)
        t += 1.0
    low_min = first[BatteryWarning.LOW] / 60.0
    empty_min = t / 60.0
    assert 15.0 <= low_min <= 20.0
    assert 18.0 <= empty_min <= 24.0
    assert first[BatteryWarning.LOW] < first[BatteryWarning.CRITICAL] < first[
        BatteryWarning.EMERGENCY]  # fmt: skip


def test_warnings_at_thresholds() -> None:
    params = vehicle_params()
    bat = Battery(params)
    assert bat.determine_warning(0.151) == BatteryWarning.NONE
    assert bat.determine_warning(0.149) == BatteryWarning.LOW
    assert bat.determine_warning(0.069) == BatteryWarning.CRITICAL
    assert bat.determine_warning(0.049) == BatteryWarning.EMERGENCY
    assert BatteryWarning.CRITICAL.mav_charge_state == 3
    params.set("BAT_LOW_THR", 0.3)
    assert Battery(params).determine_warning(0.25) == BatteryWarning.LOW


def test_partial_pack_and_capacity(iris) -> None:
    params = vehicle_params()
    params.set("BAT1_CAPACITY", 2500.0)
    bat = Battery(params, BatteryModel(initial_soc=0.5))
    s = bat.update(0.0, np.zeros(4), iris)
    assert s.remaining == pytest.approx(0.5) and s.consumed_mah == pytest.approx(1250.0)
    s = bat.update(3600.0, np.zeros(4), iris)  # an hour of avionics only
    assert s.consumed_mah == pytest.approx(1250.0 + 1000.0 * s.current_a, rel=0.01)
    params.set("BAT1_CAPACITY", -1.0)
    with pytest.raises(ValueError):
        Battery(params)


def test_bad_time_is_ignored(iris) -> None:
    bat = Battery(vehicle_params())
    bat.update(10.0, hover(iris), iris)
    s = bat.update(5.0, hover(iris), iris)  # backwards
    assert s.consumed_mah == 0.0
    assert bat.update(float("nan"), hover(iris), iris) == s
