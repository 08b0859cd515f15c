"""Flight modes and their PX4 MAVLink encoding.

``custom_mode`` follows PX4's ``union px4_custom_mode { struct { uint16_t reserved;
uint8_t main_mode; uint8_t sub_mode; }; uint32_t data; }`` (``src/modules/commander/
px4_custom_mode.h``), i.e. ``main << 16 | sub << 24``. ``base_mode`` is what PX4's HEARTBEAT
stream sets (``get_mavlink_navigation_mode`` in ``src/modules/mavlink/mavlink_messages.cpp`` /
``streams/HEARTBEAT.hpp``): CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, and by
navigation state MANUAL_INPUT|STABILIZE (manual on a multicopter), MANUAL_INPUT|STABILIZE|GUIDED
(position), AUTO|GUIDED|STABILIZE (every AUTO sub-mode and offboard).
"""

from __future__ import annotations

from enum import Enum, IntFlag

# PX4_CUSTOM_MAIN_MODE_* and PX4_CUSTOM_SUB_MODE_AUTO_* (px4_custom_mode.h).
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO = 1, 2, 3, 4
MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED, MAIN_RATTITUDE = 5, 6, 7, 8
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION = 1, 2, 3, 4
SUB_AUTO_RTL, SUB_AUTO_LAND, SUB_AUTO_RTGS, SUB_AUTO_FOLLOW_TARGET = 5, 6, 7, 8
SUB_AUTO_PRECLAND = 9


class MavModeFlag(IntFlag):
    """MAV_MODE_FLAG (MAVLink common.xml)."""

    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


_AUTO_FLAGS = MavModeFlag.AUTO_ENABLED | MavModeFlag.STABILIZE_ENABLED | MavModeFlag.GUIDED_ENABLED


class FlightMode(Enum):
    """The modes the simulated vehicle flies; value = (PX4 main mode, sub mode)."""

    MANUAL = (MAIN_MANUAL, 0)
    POSCTL = (MAIN_POSCTL, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    AUTO_TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    AUTO_LOITER = (MAIN_AUTO, SUB_AUTO_LOITER)
    AUTO_MISSION = (MAIN_AUTO, SUB_AUTO_MISSION)
    AUTO_RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    AUTO_LAND = (MAIN_AUTO, SUB_AUTO_LAND)

    @property
    def main_mode(self) -> int:
        return self.value[0]

    @property
    def sub_mode(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: ``main << 16 | sub << 24``."""
        return (self.main_mode << 16) | (self.sub_mode << 24)

    @property
    def is_auto(self) -> bool:
        return self.main_mode == MAIN_AUTO

    @property
    def px4_name(self) -> str:
        """The name pymavlink's ``mavutil.px4_map`` / ``interpret_px4_mode`` uses."""
        return _PX4_NAMES[self]

    def base_mode(self, armed: bool) -> int:
        """HEARTBEAT.base_mode as PX4 sets it for this mode on a multicopter (from a table
        built once: the snapshot asks for it at the telemetry rate)."""
        return _BASE_MODES[self, bool(armed)]

    def _base_mode_flags(self, armed: bool) -> int:
        flags = MavModeFlag.CUSTOM_MODE_ENABLED
        if armed:
            flags |= MavModeFlag.SAFETY_ARMED
        if self is FlightMode.MANUAL:
            flags |= MavModeFlag.MANUAL_INPUT_ENABLED | MavModeFlag.STABILIZE_ENABLED
        elif self is FlightMode.POSCTL:
            flags |= (
                MavModeFlag.MANUAL_INPUT_ENABLED
                | MavModeFlag.STABILIZE_ENABLED
                | MavModeFlag.GUIDED_ENABLED
            )
        else:  # every AUTO sub-mode and OFFBOARD
            flags |= _AUTO_FLAGS
        return int(flags)

    @classmethod
    def from_px4(cls, main_mode: int, sub_mode: int = 0) -> FlightMode | None:
        """Decode DO_SET_MODE's (main, sub) as PX4's commander does, None if unsupported.

        Sub-mode matters only for AUTO, where 0 means MISSION (Commander.cpp
        ``VEHICLE_CMD_DO_SET_MODE``); POSCTL's sub-modes (orbit, slow) fold into POSCTL.
        """
        main, sub = int(main_mode), int(sub_mode)
        if main == MAIN_AUTO:
            if sub == 0:
                return cls.AUTO_MISSION
            return _AUTO_BY_SUB.get(sub)
        return _BY_MAIN.get(main)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        """Decode HEARTBEAT.custom_mode."""
        return cls.from_px4((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    @classmethod
    def from_base_mode(cls, base_mode: int) -> FlightMode | None:
        """DO_SET_MODE without CUSTOM_MODE_ENABLED: PX4's base-mode fallback.

        AUTO flag → mission; MANUAL_INPUT with GUIDED → position; MANUAL_INPUT alone → manual
        (PX4 picks STABILIZED when STABILIZE is set, which this vehicle does not fly).
        """
        flags = MavModeFlag(base_mode & 0xFF)
        if flags & MavModeFlag.AUTO_ENABLED:
            return cls.AUTO_MISSION
        if flags & MavModeFlag.MANUAL_INPUT_ENABLED:
            if flags & MavModeFlag.GUIDED_ENABLED:
                return cls.POSCTL
            if flags & MavModeFlag.STABILIZE_ENABLED:
                return None
            return cls.MANUAL
        return None

    @classmethod
    def from_px4_name(cls, name: str) -> FlightMode | None:
        """Inverse of ``px4_name`` (pymavlink / MAVProxy mode names)."""
        return _BY_NAME.get(name.upper())


_PX4_NAMES = {
    FlightMode.MANUAL: "MANUAL",
    FlightMode.POSCTL: "POSCTL",
    FlightMode.OFFBOARD: "OFFBOARD",
    FlightMode.AUTO_TAKEOFF: "TAKEOFF",
    FlightMode.AUTO_LOITER: "LOITER",
    FlightMode.AUTO_MISSION: "MISSION",
    FlightMode.AUTO_RTL: "RTL",
    FlightMode.AUTO_LAND: "LAND",
}
_BY_NAME = {name: mode for mode, name in _PX4_NAMES.items()}
_BY_MAIN = {m.main_mode: m for m in FlightMode if m.main_mode != MAIN_AUTO}
_AUTO_BY_SUB = {m.sub_mode: m for m in FlightMode if m.main_mode == MAIN_AUTO}
_BASE_MODES = {(m, armed): m._base_mode_flags(armed) for m in FlightMode for armed in (False, True)}
