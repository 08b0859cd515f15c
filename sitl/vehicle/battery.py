"""A simulated LiPo pack: power drawn by the rotors, voltage sag, coulomb counting, warnings.

Power. The electrical power is the rotors' shaft power over a motor+ESC efficiency plus a
constant avionics load. Shaft power comes from momentum theory with a figure of merit,
``P_i = T_i^{3/2} / (FM * sqrt(2 rho A))`` with ``T_i = k_f ω_i²`` (Leishman, *Principles of
Helicopter Aerodynamics*, ch. 2–3). The alternative, the drag-torque power ``Σ k_m ω³``, is
not used: the airframe's ``torque_coefficient`` is Gazebo's yaw-torque fit (``momentConstant``
0.06 m, about four times a real 10-inch propeller's), and with it an Iris would need ~700 W
shaft power in hover, several times what Iris-class vehicles draw.

Voltage. Each cell's open-circuit voltage is a typical LiPo discharge curve over state of
charge (resting-voltage table below), less ``I R_cell``; the current solves the constant-power
load ``P = n (OCV - I R) I``.

Remaining and warnings. As PX4's ``src/lib/battery/battery.cpp`` does when ``BAT1_CAPACITY``
is known: ``discharged_mah`` integrates the current (``sumDischarged``), ``remaining = 1 -
discharged / capacity``; ``determineWarning`` gives EMERGENCY / CRITICAL / LOW below
``BAT_EMERGEN_THR`` / ``BAT_CRIT_THR`` / ``BAT_LOW_THR``. (PX4 also fuses a voltage-based
estimate, weighted by 3e-2 (1 - soc); with a simulated pack the coulomb count is the truth.)
The BAT parameters are read once at construction, as PX4 marks them ``reboot_required``.

What an Iris gets (``tests/test_battery.py`` measures it): on the default 4S 5000 mAh pack,
FM 0.55 and 70 % motor+ESC efficiency, hover draws ≈ 213 W electrical (≈ 146 W shaft + 5 W
avionics), 13 A at 16.3 V on a full pack rising to 17 A at 12.7 V empty; the low warning
(15 %) comes after 18.3 min, critical (7 %) after 19.9 min, empty after 21.3 min.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from flightstack.airframe import Airframe
from sitl.vehicle.params import ParamStore

# Resting LiPo cell voltage by state of charge, 0 %..100 % in 5 % steps (the widely used
# hobby LiPo chart; 4.20 V full, ~3.27 V at the knee of a fully discharged cell).
_FLOAT_MAX = float(np.finfo(float).max)
_SOC_POINTS = np.linspace(0.0, 1.0, 21)
_OCV_POINTS_V = np.array([
    3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
    3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20,
])  # fmt: skip


def cell_open_circuit_voltage(soc: float) -> float:
    """Resting voltage of one LiPo cell at state of charge ``soc`` (clamped to 0..1)."""
    return float(np.interp(min(max(soc, 0.0), 1.0), _SOC_POINTS, _OCV_POINTS_V))


class BatteryWarning(IntEnum):
    """PX4 ``battery_status.warning``; MAV_BATTERY_CHARGE_STATE is ``value + 1``."""

    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3

    @property
    def mav_charge_state(self) -> int:
        """BATTERY_STATUS.charge_state: OK 1, LOW 2, CRITICAL 3, EMERGENCY 4."""
        return int(self) + 1


@dataclass(frozen=True)
class BatteryModel:
    """Physical properties of the simulated pack and drive train (not PX4 parameters)."""

    cell_resistance_ohm: float = 0.006
    figure_of_merit: float = 0.55
    motor_esc_efficiency: float = 0.70
    avionics_power_w: float = 5.0
    air_density_kgpm3: float = 1.225
    initial_soc: float = 1.0

    def __post_init__(self) -> None:
        for name in ("cell_resistance_ohm", "figure_of_merit", "motor_esc_efficiency",
                     "air_density_kgpm3"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"BatteryModel.{name} must be finite and > 0, got {v!r}")
        if not (0.0 < self.figure_of_merit <= 1.0 and 0.0 < self.motor_esc_efficiency <= 1.0):
            raise ValueError("figure_of_merit and motor_esc_efficiency must lie in (0, 1]")
        if not (math.isfinite(self.avionics_power_w) and self.avionics_power_w >= 0.0):
            raise ValueError("avionics_power_w must be finite and >= 0")
        if not 0.0 <= self.initial_soc <= 1.0:
            raise ValueError("initial_soc must lie in [0, 1]")


@dataclass(frozen=True)
class BatteryState:
    """One sample, as BATTERY_STATUS / SYS_STATUS report it."""

    voltage_v: float
    current_a: float
    remaining: float
    consumed_mah: float
    warning: BatteryWarning
    power_w: float = 0.0


def rotor_shaft_power_w(
    rotor_speeds_radps: np.ndarray, airframe: Airframe, model: BatteryModel
) -> float:
    """Σ T_i^{3/2} / (FM sqrt(2 ρ A)): momentum-theory shaft power of all rotors (W)."""
    k = airframe.thrust_coefficient
    total = 0.0
    for w in np.asarray(rotor_speeds_radps, dtype=float).tolist():
        if not math.isfinite(w):
            w = 0.0 if math.isnan(w) else math.copysign(_FLOAT_MAX, w)  # as np.nan_to_num
        total += (k * (w * w)) ** 1.5
    disc_area = math.pi * airframe.rotor_radius_m**2
    ideal = total / math.sqrt(2.0 * model.air_density_kgpm3 * disc_area)
    return float(ideal / model.figure_of_merit)


class Battery:
    """The vehicle's pack: ``update`` it with the rotor speeds each step."""

    def __init__(self, params: ParamStore, model: BatteryModel | None = None) -> None:
        self.model = model or BatteryModel()
        self.n_cells = params.get_int("BAT1_N_CELLS")
        capacity = params.get_float("BAT1_CAPACITY")
        if capacity <= 0.0:
            raise ValueError("BAT1_CAPACITY must be set (> 0 mAh) for the simulated pack")
        self.capacity_mah = capacity
        self.low_thr = params.get_float("BAT_LOW_THR")
        self.crit_thr = params.get_float("BAT_CRIT_THR")
        self.emergen_thr = params.get_float("BAT_EMERGEN_THR")
        self.consumed_mah = (1.0 - self.model.initial_soc) * capacity
        self._last_time_s: float | None = None
        self._state = self._sample(0.0)

    @property
    def state(self) -> BatteryState:
        return self._state

    @property
    def remaining(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    def determine_warning(self, remaining: float) -> BatteryWarning:
        """PX4 ``Battery::determineWarning``."""
        if remaining < self.emergen_thr:
            return BatteryWarning.EMERGENCY
        if remaining < self.crit_thr:
            return BatteryWarning.CRITICAL
        if remaining < self.low_thr:
            return BatteryWarning.LOW
        return BatteryWarning.NONE

    def update(
        self, time_s: float, rotor_speeds_radps: np.ndarray, airframe: Airframe
    ) -> BatteryState:
        """Draw the power the rotors need since the last call; return the new sample.

        The first call only starts the clock. A non-finite or backwards time is ignored.
        """
        if not math.isfinite(time_s):
            return self._state
        dt = 0.0 if self._last_time_s is None else time_s - self._last_time_s
        if dt < 0.0:
            return self._state
        self._last_time_s = time_s
        power = (
            rotor_shaft_power_w(rotor_speeds_radps, airframe, self.model)
            / self.model.motor_esc_efficiency
            + self.model.avionics_power_w
        )
        state = self._sample(power)
        # PX4 sumDischarged: mAh += I[A] * 1000 * dt / 3600.
        self.consumed_mah += state.current_a * 1e3 * dt / 3600.0
        self._state = self._sample(power)
        return self._state

    def _sample(self, power_w: float) -> BatteryState:
        remaining = self.remaining
        ocv = self.n_cells * cell_open_circuit_voltage(remaining)
        r = self.n_cells * self.model.cell_resistance_ohm
        # P = (OCV - I R) I  →  I = (OCV - sqrt(OCV² - 4 R P)) / 2R; beyond the pack's maximum
        # power (OCV²/4R) it delivers its maximum-power current.
        disc = ocv * ocv - 4.0 * r * power_w
        current = (ocv - math.sqrt(disc)) / (2.0 * r) if disc > 0.0 else ocv / (2.0 * r)
        voltage = ocv - current * r
        return BatteryState(
            voltage_v=voltage,
            current_a=current,
            remaining=remaining,
            consumed_mah=self.consumed_mah,
            warning=self.determine_warning(remaining),
            power_w=voltage * current,
        )
