"""The vehicle's parameters, declared once, as PX4 declares and serves them.

Each parameter is a ``ParamSpec`` (name, default, min, max, kind, unit, description) under its
PX4 name with PX4's default. ``ParamStore`` holds the values and is what the MAVLink parameter
protocol serves:

- Order and indices: PX4's build sorts the parameter table by name (``px_generate_params.py``,
  then ``param_find`` bisects it with ``strcmp``), so ``param_index`` is the position in the
  byte-wise (ASCII) sorted list. ``ParamStore`` sorts the same way.
- Names are at most 16 characters (``PARAM_VALUE.param_id`` is char[16]; PX4's
  ``battery.cpp`` builds names into ``char param_name[17]``).
- Encoding: PX4 advertises ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`` and puts the
  int32's bits in the float field (``src/modules/mavlink/mavlink_parameters.cpp``,
  ``send_param``: ``memcpy(&msg.param_value, &val, sizeof(int32_t))``); REAL32 travels as the
  float32 itself. ``encode_value``/``decode_value`` do both.
- Client input never raises: ``set`` and ``set_from_mavlink`` return a ``ParamSetResult`` whose
  ``status`` is a MAVLink ``MAV_PARAM_ERROR`` code the endpoint can report (or log while it
  answers with the unchanged PARAM_VALUE, as PX4 does).

Where PX4 declares no minimum or maximum, the spec's bound is ours and says so in its
description. PX4 defaults that mean "unset" on a real board (``BAT1_N_CELLS`` 0,
``BAT1_CAPACITY`` -1) are replaced by the simulated pack's values, as a PX4 airframe script's
``param set-default`` would. Likewise NAV_ACC_RAD, RTL_RETURN_ALT and RTL_DESCEND_ALT take the
multicopter values of ``ROMFS/px4fmu_common/init.d/rc.mc_defaults`` (2 m, 30 m, 10 m; the
module defaults are 10, 60, 30 m): that is what a PX4 SITL quadrotor reports over MAVLink.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Literal

import numpy as np

from flightstack.controllers.pid import PID_PARAMETERS, PidGains

ParamKind = Literal["REAL32", "INT32"]
ParamValue = float | int

# MAV_PARAM_TYPE (MAVLink common.xml).
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_MAV_TYPE = {"INT32": MAV_PARAM_TYPE_INT32, "REAL32": MAV_PARAM_TYPE_REAL32}

PARAM_NAME_MAX_LEN = 16
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


class ParamError(IntEnum):
    """Outcome of a parameter write; values are MAVLink ``MAV_PARAM_ERROR`` codes."""

    NO_ERROR = 0
    DOES_NOT_EXIST = 1
    VALUE_OUT_OF_RANGE = 2
    READ_ONLY = 5
    TYPE_UNSUPPORTED = 6
    TYPE_MISMATCH = 7


def _f32(x: float) -> float:
    """``x`` rounded to the nearest float32 (what PX4 stores and sends)."""
    return float(np.float32(x))


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4 name, default, inclusive range, MAVLink kind, unit, description."""

    name: str
    default: ParamValue
    min: ParamValue
    max: ParamValue
    kind: ParamKind
    unit: str
    description: str

    def __post_init__(self) -> None:
        if not (0 < len(self.name) <= PARAM_NAME_MAX_LEN) or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r} must be 1-16 ASCII characters")
        if self.name != self.name.upper() or " " in self.name:
            raise ValueError(f"parameter name {self.name!r} must be upper case, no spaces")
        if self.kind not in _MAV_TYPE:
            raise ValueError(f"{self.name}: kind must be 'REAL32' or 'INT32', got {self.kind!r}")
        for label in ("default", "min", "max"):
            v = getattr(self, label)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{self.name}: {label} must be a finite number, got {v!r}")
            if self.kind == "INT32" and (float(v) != int(v) or not _INT32_MIN <= v <= _INT32_MAX):
                raise ValueError(f"{self.name}: INT32 {label} must be an int32, got {v!r}")
        if not self.min <= self.default <= self.max:
            raise ValueError(
                f"{self.name}: default {self.default} outside [{self.min}, {self.max}]"
            )

    @property
    def mav_param_type(self) -> int:
        """MAV_PARAM_TYPE of this parameter (INT32 = 6, REAL32 = 9)."""
        return _MAV_TYPE[self.kind]

    def check(self, value: object) -> tuple[ParamError, ParamValue | None, str]:
        """Validate a client value: (status, normalised value or None, reason)."""
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, int | float | np.integer | np.floating):
            return ParamError.TYPE_MISMATCH, None, f"{self.name}: not a number: {value!r}"
        v = float(value)
        if not math.isfinite(v):
            return ParamError.VALUE_OUT_OF_RANGE, None, f"{self.name}: value is not finite"
        if self.kind == "INT32":
            if v != math.floor(v):
                return ParamError.TYPE_MISMATCH, None, f"{self.name} is INT32, got {value!r}"
            iv = int(v)
            if not self.min <= iv <= self.max:
                return (
                    ParamError.VALUE_OUT_OF_RANGE,
                    None,
                    f"{self.name}: {iv} outside [{self.min}, {self.max}] {self.unit}".rstrip(),
                )
            return ParamError.NO_ERROR, iv, ""
        # REAL32: compare in float32, so a bound sent back as float32 is still inside.
        if not _f32(self.min) <= _f32(v) <= _f32(self.max):
            return (
                ParamError.VALUE_OUT_OF_RANGE,
                None,
                f"{self.name}: {v:g} outside [{self.min:g}, {self.max:g}] {self.unit}".rstrip(),
            )
        return ParamError.NO_ERROR, v, ""


def encode_value(spec: ParamSpec, value: ParamValue) -> float:
    """The float for PARAM_VALUE/PARAM_SET ``param_value``, PX4 bytewise encoding.

    INT32: the int32's bytes reinterpreted as a float32 (may be a denormal or NaN pattern; the
    caller must pack it with ``struct`` as float32 without arithmetic). REAL32: the float32.
    """
    if spec.kind == "INT32":
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return struct.unpack("<f", struct.pack("<f", float(value)))[0]


def decode_value(spec: ParamSpec, wire: float) -> ParamValue:
    """Inverse of ``encode_value``: the parameter value carried by a wire float.

    REAL32 comes back as the shortest decimal that round-trips through float32 (0.15, not
    0.15000000596), so a value a client typed reads back as typed.
    """
    raw = struct.pack("<f", wire)
    if spec.kind == "INT32":
        return struct.unpack("<i", raw)[0]
    f = np.frombuffer(raw, dtype="<f4")[0]
    if not np.isfinite(f):
        return float(f)
    return float(np.format_float_positional(f, unique=True))


@dataclass(frozen=True)
class ParamSetResult:
    """What a write did: ``status`` (MAV_PARAM_ERROR), the value now held, and why."""

    status: ParamError
    name: str
    value: ParamValue | None
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == ParamError.NO_ERROR


ParamListener = Callable[[str, ParamValue], None]


class ParamStore:
    """Parameter values by name and by PX4 index (name order), validated on every write."""

    def __init__(self, specs: Iterable[ParamSpec]) -> None:
        ordered = sorted(specs, key=lambda s: s.name.encode("ascii"))
        names = [s.name for s in ordered]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"parameters declared twice: {', '.join(duplicates)}")
        self._specs: tuple[ParamSpec, ...] = tuple(ordered)
        self._index = {s.name: i for i, s in enumerate(ordered)}
        self._values: dict[str, ParamValue] = {s.name: s.default for s in ordered}
        self._listeners: list[ParamListener] = []

    # --- lookup -----------------------------------------------------------------------------
    @property
    def count(self) -> int:
        """Number of parameters (PARAM_VALUE.param_count)."""
        return len(self._specs)

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(self._specs)

    def names(self) -> list[str]:
        return [s.name for s in self._specs]

    def spec(self, name: str) -> ParamSpec | None:
        """The spec of ``name``, or None if there is no such parameter."""
        i = self._index.get(name)
        return None if i is None else self._specs[i]

    def index_of(self, name: str) -> int | None:
        """PX4 ``param_index`` of ``name`` (its position in name order), None if unknown."""
        return self._index.get(name)

    def by_index(self, index: int) -> ParamSpec | None:
        """The spec at ``param_index``, or None if out of range (client input)."""
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            return None
        return self._specs[index] if 0 <= index < len(self._specs) else None

    # --- values -----------------------------------------------------------------------------
    def get(self, name: str) -> ParamValue:
        """Current value; KeyError for a name the code never declared (a programming error)."""
        try:
            return self._values[name]
        except KeyError:
            raise KeyError(f"no parameter named {name!r}") from None

    def get_float(self, name: str) -> float:
        return float(self.get(name))

    def get_int(self, name: str) -> int:
        return int(self.get(name))

    def values(self) -> dict[str, ParamValue]:
        return dict(self._values)

    def is_default(self, name: str) -> bool:
        spec = self.spec(name)
        return spec is not None and self._values[name] == spec.default

    def set(self, name: str, value: object) -> ParamSetResult:
        """Validate and store ``value``; listeners hear of a change. Never raises."""
        spec = self.spec(name) if isinstance(name, str) else None
        if spec is None:
            return ParamSetResult(ParamError.DOES_NOT_EXIST, str(name), None, f"unknown {name!r}")
        status, checked, message = spec.check(value)
        if status != ParamError.NO_ERROR or checked is None:
            return ParamSetResult(status, name, self._values[name], message)
        changed = checked != self._values[name]
        self._values[name] = checked
        if changed:
            for listener in list(self._listeners):
                listener(name, checked)
        return ParamSetResult(ParamError.NO_ERROR, name, checked)

    def set_from_mavlink(self, name: str, wire: float, param_type: int) -> ParamSetResult:
        """PARAM_SET: decode by the parameter's own kind; a different MAV_PARAM_TYPE is a
        mismatch, as PX4's ``mavlink_parameters.cpp`` refuses it ("param types mismatch")."""
        spec = self.spec(name) if isinstance(name, str) else None
        if spec is None:
            return ParamSetResult(ParamError.DOES_NOT_EXIST, str(name), None, f"unknown {name!r}")
        if param_type != spec.mav_param_type:
            return ParamSetResult(
                ParamError.TYPE_MISMATCH,
                name,
                self._values[name],
                f"{name} is {spec.kind} (MAV_PARAM_TYPE {spec.mav_param_type}), got {param_type}",
            )
        return self.set(name, decode_value(spec, wire))

    def encoded(self, name: str) -> tuple[float, int, int, int]:
        """(param_value, param_type, param_count, param_index) for PARAM_VALUE."""
        spec = self.spec(name)
        if spec is None:
            raise KeyError(f"no parameter named {name!r}")
        return (
            encode_value(spec, self._values[name]),
            spec.mav_param_type,
            self.count,
            self._index[name],
        )

    def reset(self, name: str) -> ParamSetResult:
        spec = self.spec(name)
        if spec is None:
            return ParamSetResult(ParamError.DOES_NOT_EXIST, name, None, f"unknown {name!r}")
        return self.set(name, spec.default)

    def reset_all(self) -> None:
        for spec in self._specs:
            self.set(spec.name, spec.default)

    # --- change hook -----------------------------------------------------------------------
    def add_listener(self, listener: ParamListener) -> None:
        """Call ``listener(name, new_value)`` after every write that changes a value."""
        self._listeners.append(listener)

    def remove_listener(self, listener: ParamListener) -> None:
        self._listeners.remove(listener)


def _r(name: str, default: float, lo: float, hi: float, unit: str, text: str) -> ParamSpec:
    return ParamSpec(name, float(default), float(lo), float(hi), "REAL32", unit, text)


def _i(name: str, default: int, lo: int, hi: int, unit: str, text: str) -> ParamSpec:
    return ParamSpec(name, int(default), int(lo), int(hi), "INT32", unit, text)


# PX4 sources: commander_params.c (COM_*), mission_params.c (MIS_*), mc_pos_control_params.c
# (MPC_*), navigator_params.c (NAV_*), rtl_params.c (RTL_*), lib/battery/module.yaml and
# battery_params_common.c (BAT*), land_detector_params_mc.yaml (LNDMC_*), mavlink_params.c.
_VEHICLE_SPECS: tuple[ParamSpec, ...] = (
    _r(
        "COM_DISARM_LAND",
        2.0,
        -1.0,
        20.0,
        "s",
        "Auto-disarm this long after landing is detected; <= 0 disables (PX4 sets no bounds; "
        "ours).",
    ),
    _r(
        "COM_DISARM_PRFLT",
        10.0,
        -1.0,
        60.0,
        "s",
        "Auto-disarm this long after arming if no takeoff; <= 0 disables (bounds ours).",
    ),
    _r(
        "COM_OF_LOSS_T",
        1.0,
        0.0,
        60.0,
        "s",
        "Offboard setpoints older than this count as lost; then COM_OBL_RC_ACT.",
    ),
    _i(
        "COM_OBL_RC_ACT",
        0,
        0,
        5,
        "",
        "Offboard loss action: 0 Position, 1 Altitude, 2 Stabilized (no RC in the sim: these "
        "fall back to Hold, as PX4's failsafe chain does), 3 Return, 4 Land, 5 Hold. PX4's "
        "6 Terminate and 7 Disarm are not supported.",
    ),
    _i(
        "COM_ARM_WO_GPS",
        1,
        0,
        2,
        "",
        "GNSS arming check: 0 deny arming without a GPS fix, 1 warning only, 2 disabled.",
    ),
    _r(
        "COM_FAIL_ACT_T",
        5.0,
        0.0,
        25.0,
        "s",
        "Failsafe holds this long before its action (PX4 failsafe framework); 0 acts at once.",
    ),
    _i(
        "COM_LOW_BAT_ACT",
        0,
        0,
        3,
        "",
        "Battery failsafe: 0 warning, 2 Land at critical, 3 Return at critical and Land at "
        "emergency (1 behaves as 3, as PX4's old Return value).",
    ),
    _r(
        "MIS_TAKEOFF_ALT",
        2.5,
        0.0,
        1000.0,
        "m",
        "Takeoff altitude above home when NAV_TAKEOFF gives none (max ours).",
    ),
    _r(
        "MIS_DIST_1WP",
        900.0,
        -1.0,
        10000.0,
        "m",
        "A mission whose first waypoint is this far or farther from the vehicle does not "
        "start (a mission left from another site); <= 0 disables.",
    ),
    _r("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "m/s", "Climb speed of an automatic takeoff."),
    _r(
        "MPC_LAND_SPEED",
        0.7,
        0.6,
        4.0,
        "m/s",
        "Descent speed of the final landing phase (max ours).",
    ),
    _r("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "m/s", "Horizontal speed in AUTO modes."),
    _r(
        "NAV_ACC_RAD",
        2.0,
        0.05,
        200.0,
        "m",
        "Waypoint acceptance radius (module default 10; 2 from ROMFS rc.mc_defaults).",
    ),
    _r(
        "RTL_RETURN_ALT",
        30.0,
        0.0,
        1000.0,
        "m",
        "Minimum altitude above home for the return flight (module default 60; 30 from ROMFS "
        "rc.mc_defaults; max ours).",
    ),
    _r(
        "RTL_DESCEND_ALT",
        10.0,
        0.0,
        1000.0,
        "m",
        "Altitude above home to descend to before landing in Return (module default 30; 10 "
        "from ROMFS rc.mc_defaults; max ours).",
    ),
    _r(
        "RTL_LAND_DELAY",
        0.0,
        -1.0,
        300.0,
        "s",
        "Loiter this long at RTL_DESCEND_ALT before landing; -1 loiters forever.",
    ),
    _i(
        "BAT1_N_CELLS",
        4,
        1,
        16,
        "",
        "Cells in series (PX4 default 0 = unset; 4 for the simulated 4S pack).",
    ),
    _r(
        "BAT1_CAPACITY",
        5000.0,
        -1.0,
        100000.0,
        "mAh",
        "Pack capacity (PX4 default -1 = unknown; 5000 for the simulated pack).",
    ),
    _r("BAT1_V_CHARGED", 4.05, 3.0, 4.5, "V", "Full cell voltage under 5C load (bounds ours)."),
    _r("BAT1_V_EMPTY", 3.6, 2.5, 4.2, "V", "Empty cell voltage under 5C load (bounds ours)."),
    _r("BAT_LOW_THR", 0.15, 0.12, 0.4, "norm", "Remaining fraction reported as low."),
    _r("BAT_CRIT_THR", 0.07, 0.05, 0.1, "norm", "Remaining fraction reported as critical."),
    _r("BAT_EMERGEN_THR", 0.05, 0.03, 0.07, "norm", "Remaining fraction reported as emergency."),
    _r(
        "LNDMC_Z_VEL_MAX",
        0.25,
        0.0,
        4.0,
        "m/s",
        "Land detector: vertical speed below which the vehicle may be landed (max ours).",
    ),
    _r(
        "LNDMC_XY_VEL_MAX",
        1.5,
        0.0,
        10.0,
        "m/s",
        "Land detector: horizontal speed allowed when landed (bounds ours).",
    ),
    _r(
        "LNDMC_ROT_MAX",
        20.0,
        0.0,
        360.0,
        "deg/s",
        "Land detector: roll/pitch rate allowed when landed (bounds ours).",
    ),
    _i("MAV_SYS_ID", 1, 1, 250, "", "MAVLink system id of this vehicle."),
    _i(
        "SYS_AUTOSTART",
        10015,
        0,
        9999999,
        "",
        "Airframe id (PX4 default 0; 10015 is PX4 SITL's Gazebo-Classic Iris).",
    ),
)


def pid_parameter_specs() -> list[ParamSpec]:
    """PX4's cascade gains, upper-cased from ``PID_PARAMETERS``, defaults from ``PidGains``."""
    defaults = PidGains()
    specs = []
    for name, (lo, hi, unit) in PID_PARAMETERS.items():
        specs.append(
            _r(name.upper(), getattr(defaults, name), lo, hi, unit,
               f"PX4 multicopter cascade gain {name.upper()} (flightstack.controllers.pid).")
        )  # fmt: skip
    return specs


def vehicle_specs() -> list[ParamSpec]:
    """Every parameter the simulated vehicle declares."""
    return [*_VEHICLE_SPECS, *pid_parameter_specs()]


def vehicle_params() -> ParamStore:
    """A fresh store of the vehicle's parameters at their defaults."""
    return ParamStore(vehicle_specs())


def pid_gains_from_params(store: ParamStore) -> PidGains:
    """``PidGains`` from the store's current values (hover thrust still from the airframe)."""
    names = {f.name for f in fields(PidGains)} & set(PID_PARAMETERS)
    return PidGains(**{n: store.get_float(n.upper()) for n in names})
