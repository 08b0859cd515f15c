"""PX4's multicopter land detector, reduced to what the simulator knows.

Follows ``src/modules/land_detector/MulticopterLandDetector.cpp`` and ``LandDetector.cpp``:
three chained hysteresis stages, each needing its condition for a while before it turns on
and dropping at once when the condition fails (``set_hysteresis_time_from(false, T)``):

1. ground contact (350 ms): collective thrust at or below 30 % of the way from MPC_THR_MIN to
   the hover thrust, no vertical movement (``|vz| <= min(0.45 MPC_LAND_SPEED,
   LNDMC_Z_VEL_MAX)``) and no horizontal movement (``|v_xy| <= LNDMC_XY_VEL_MAX``);
2. maybe landed (250 ms): thrust at or below 10 % of that range, roll/pitch rate within
   LNDMC_ROT_MAX, and ground contact;
3. landed (300 ms): maybe landed.

For 2 s after maybe-landed the vertical-speed and rotation thresholds widen by 2.5
(``LAND_DETECTOR_LAND_PHASE_TIME_US``). Disarmed, the vehicle is landed.

Left out: free-fall detection (no specific force in the estimate), PX4's "commanded descent"
requirement for ground contact in climb-rate-controlled modes (no setpoint here), ground
effect and the altitude limit.

EXTENDED_SYS_STATE.landed_state. PX4's stream reports ON_GROUND when landed, else IN_AIR, and
TAKEOFF / LANDING while an AUTO mode flies a takeoff / land setpoint. Give ``mode`` (AUTO_TAKEOFF
→ TAKEOFF, AUTO_LAND → LANDING) or ``auto_phase`` (the navigator's current setpoint, e.g. a
mission's takeoff item) to get PX4's answer. With neither, a motion rule stands in: TAKEOFF
from lift-off while climbing until MIS_TAKEOFF_ALT (90 %) is reached, LANDING while descending
faster than LNDMC_Z_VEL_MAX below MIS_TAKEOFF_ALT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from flightstack.state import VehicleState
from sitl.vehicle.modes import FlightMode
from sitl.vehicle.params import ParamStore

GROUND_CONTACT_TRIGGER_TIME_S = 0.35
MAYBE_LAND_DETECTOR_TRIGGER_TIME_S = 0.25
LAND_DETECTOR_TRIGGER_TIME_S = 0.30
LAND_DETECTOR_LAND_PHASE_TIME_S = 2.0


class LandState(IntEnum):
    """MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass
class Hysteresis:
    """PX4 ``systemlib::Hysteresis``: the state follows the request after a dwell time."""

    state: bool
    time_to_true_s: float = 0.0
    time_to_false_s: float = 0.0
    _requested: bool | None = None
    _since_s: float = 0.0

    def update(self, requested: bool, time_s: float) -> bool:
        if requested != self._requested:
            self._requested = requested
            self._since_s = time_s
        if requested != self.state:
            dwell = self.time_to_true_s if requested else self.time_to_false_s
            if time_s - self._since_s >= dwell:
                self.state = requested
        return self.state


def _nan_to_zero(values: np.ndarray) -> np.ndarray:
    """``np.nan_to_num(values, nan=0.0)``, without its cost when every value is finite (the
    usual case: the array itself is returned, not changed)."""
    v = np.asarray(values, dtype=float)
    if math.isfinite(sum(v.tolist()) if v.ndim == 1 else float(np.add.reduce(v))):
        return v
    return np.nan_to_num(v, nan=0.0)


class LandDetector:
    """Landed / maybe-landed / ground-contact flags and the MAVLink landed state."""

    def __init__(self, params: ParamStore, hover_thrust: float = 0.5) -> None:
        """``hover_thrust``: normalised collective that hovers (PX4 MPC_THR_HOVER, 0.5)."""
        if not (math.isfinite(hover_thrust) and 0.0 < hover_thrust < 1.0):
            raise ValueError(f"hover_thrust must lie in (0, 1), got {hover_thrust!r}")
        self.params = params
        self.hover_thrust = hover_thrust
        self._ground_contact = Hysteresis(True, GROUND_CONTACT_TRIGGER_TIME_S)
        self._maybe_landed = Hysteresis(True, MAYBE_LAND_DETECTOR_TRIGGER_TIME_S)
        self._landed = Hysteresis(True, LAND_DETECTOR_TRIGGER_TIME_S)
        self._landed_time_s: float | None = None
        self._taking_off = False
        self.state = LandState.ON_GROUND

    @property
    def landed(self) -> bool:
        return self._landed.state

    @property
    def maybe_landed(self) -> bool:
        return self._maybe_landed.state

    @property
    def ground_contact(self) -> bool:
        return self._ground_contact.state

    def update(
        self,
        time_s: float,
        estimate: VehicleState,
        thrust_fraction: float,
        armed: bool,
        mode: FlightMode | None = None,
        auto_phase: LandState | None = None,
        home_down_m: float = 0.0,
    ) -> LandState:
        """One detector cycle; returns (and stores in ``state``) the landed state."""
        p = self.params
        vel = _nan_to_zero(estimate.vel_ned_mps)
        rates = _nan_to_zero(estimate.omega_frd_radps)
        thrust = float(thrust_fraction) if math.isfinite(thrust_fraction) else 1.0
        thr_min = p.get_float("MPC_THR_MIN")
        land_speed = p.get_float("MPC_LAND_SPEED")
        z_vel_max = p.get_float("LNDMC_Z_VEL_MAX")
        in_land_phase = (
            self._landed_time_s is not None
            and time_s - self._landed_time_s < LAND_DETECTOR_LAND_PHASE_TIME_S
        )
        widen = 2.5 if in_land_phase else 1.0

        if armed:
            max_climb = min(0.9 * max(land_speed, 0.1) * 0.5, z_vel_max)
            if in_land_phase:
                max_climb = z_vel_max * 2.5
            vertical_movement = abs(vel[2]) > max_climb
            horizontal_movement = math.hypot(vel[0], vel[1]) > p.get_float("LNDMC_XY_VEL_MAX")
            low_thrust = thrust <= thr_min + (self.hover_thrust - thr_min) * 0.3
            contact = low_thrust and not vertical_movement and not horizontal_movement
        else:
            contact = True
        self._ground_contact.update(contact, time_s)

        if armed:
            minimal_thrust = thrust <= thr_min + (self.hover_thrust - thr_min) * 0.1
            rot_max = math.radians(p.get_float("LNDMC_ROT_MAX")) * widen
            rotating = math.hypot(rates[0], rates[1]) > rot_max
            maybe = minimal_thrust and not rotating and self._ground_contact.state
        else:
            maybe = True
        self._maybe_landed.update(maybe, time_s)

        if not self._maybe_landed.state:
            self._landed_time_s = None
        elif self._landed_time_s is None:
            self._landed_time_s = time_s

        was_landed = self._landed.state
        self._landed.update(self._maybe_landed.state if armed else True, time_s)

        self.state = self._landed_state(was_landed, vel, estimate, mode, auto_phase, home_down_m)
        return self.state

    def _landed_state(
        self,
        was_landed: bool,
        vel: np.ndarray,
        estimate: VehicleState,
        mode: FlightMode | None,
        auto_phase: LandState | None,
        home_down_m: float,
    ) -> LandState:
        if self._landed.state:
            self._taking_off = False
            return LandState.ON_GROUND
        if auto_phase in (LandState.TAKEOFF, LandState.LANDING):
            return LandState(auto_phase)
        if mode is not None or auto_phase is not None:
            if mode is FlightMode.AUTO_TAKEOFF:
                return LandState.TAKEOFF
            if mode is FlightMode.AUTO_LAND:
                return LandState.LANDING
            return LandState.IN_AIR
        # Motion rule (no navigator information).
        p = self.params
        altitude = home_down_m - float(np.nan_to_num(estimate.pos_ned_m[2]))
        takeoff_alt = p.get_float("MIS_TAKEOFF_ALT")
        z_vel_max = p.get_float("LNDMC_Z_VEL_MAX")
        if was_landed:
            self._taking_off = True
        if self._taking_off and (altitude >= 0.9 * takeoff_alt or vel[2] > -z_vel_max):
            self._taking_off = False
        if self._taking_off:
            return LandState.TAKEOFF
        if vel[2] > z_vel_max and altitude < takeoff_alt:
            return LandState.LANDING
        return LandState.IN_AIR
