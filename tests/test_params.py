"""Vehicle parameters: PX4 names, defaults, ranges, order, bytewise encoding, validation."""

from __future__ import annotations

import math
import struct

import pytest

from flightstack.controllers.pid import PID_PARAMETERS, PidGains
from sitl.vehicle.params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamError,
    ParamSpec,
    ParamStore,
    decode_value,
    encode_value,
    pid_gains_from_params,
    vehicle_params,
)

PX4_DEFAULTS = {
    "COM_DISARM_LAND": 2.0,
    "COM_DISARM_PRFLT": 10.0,
    "COM_OF_LOSS_T": 1.0,
    "COM_OBL_RC_ACT": 0,
    "COM_ARM_WO_GPS": 1,
    "COM_FAIL_ACT_T": 5.0,
    "COM_LOW_BAT_ACT": 0,
    "MIS_TAKEOFF_ALT": 2.5,
    "MPC_TKO_SPEED": 1.5,
    "MPC_LAND_SPEED": 0.7,
    "MPC_XY_CRUISE": 5.0,
    "MPC_XY_VEL_MAX": 12.0,
    "MPC_Z_VEL_MAX_UP": 3.0,
    "MPC_Z_VEL_MAX_DN": 1.5,
    # multicopter set-defaults of ROMFS rc.mc_defaults (module defaults 10, 60, 30)
    "NAV_ACC_RAD": 2.0,
    "RTL_RETURN_ALT": 30.0,
    "RTL_DESCEND_ALT": 10.0,
    "RTL_LAND_DELAY": 0.0,
    "BAT1_V_CHARGED": 4.05,
    "BAT1_V_EMPTY": 3.6,
    "BAT_LOW_THR": 0.15,
    "BAT_CRIT_THR": 0.07,
    "BAT_EMERGEN_THR": 0.05,
    "LNDMC_Z_VEL_MAX": 0.25,
    "LNDMC_XY_VEL_MAX": 1.5,
    "LNDMC_ROT_MAX": 20.0,
    "MAV_SYS_ID": 1,
    # Simulated pack instead of PX4's "unset" 0 / -1.
    "BAT1_N_CELLS": 4,
    "BAT1_CAPACITY": 5000.0,
}


@pytest.fixture
def store() -> ParamStore:
    return vehicle_params()


def test_px4_defaults(store: ParamStore) -> None:
    for name, default in PX4_DEFAULTS.items():
        assert store.get(name) == default, name


def test_kinds(store: ParamStore) -> None:
    ints = {"COM_OBL_RC_ACT", "COM_ARM_WO_GPS", "COM_LOW_BAT_ACT", "BAT1_N_CELLS", "MAV_SYS_ID",
            "SYS_AUTOSTART"}  # fmt: skip
    for spec in store:
        assert spec.kind == ("INT32" if spec.name in ints else "REAL32"), spec.name
        assert isinstance(store.get(spec.name), int if spec.kind == "INT32" else float)


def test_pid_gains_reuse_pid_parameters(store: ParamStore) -> None:
    gains = PidGains()
    for name, (lo, hi, unit) in PID_PARAMETERS.items():
        spec = store.spec(name.upper())
        assert spec is not None
        assert (spec.min, spec.max, spec.unit) == (lo, hi, unit)
        assert spec.default == getattr(gains, name)
    assert pid_gains_from_params(store) == gains
    assert store.set("MC_ROLL_P", 6.5).ok
    assert pid_gains_from_params(store).mc_roll_p == 6.5


def test_ordering_names_and_indices(store: ParamStore) -> None:
    names = store.names()
    assert names == sorted(names, key=lambda n: n.encode())  # strcmp order, as PX4's table
    assert names.index("BAT1_CAPACITY") < names.index("BAT_CRIT_THR")  # '1' < '_'
    assert all(len(n) <= 16 for n in names)
    assert store.count == len(names) == len(set(names))
    for i, name in enumerate(names):
        assert store.index_of(name) == i
        assert store.by_index(i).name == name
    assert store.index_of("NOPE") is None
    assert store.by_index(-1) is None and store.by_index(store.count) is None


def test_specs_validate_their_own_declaration() -> None:
    with pytest.raises(ValueError):
        ParamSpec("A_VERY_LONG_NAME_X", 1.0, 0.0, 2.0, "REAL32", "", "")
    with pytest.raises(ValueError):
        ParamSpec("X", 3.0, 0.0, 2.0, "REAL32", "", "")
    with pytest.raises(ValueError):
        ParamSpec("X", 1.5, 0, 2, "INT32", "", "")
    with pytest.raises(ValueError):
        ParamStore([ParamSpec("X", 1, 0, 2, "INT32", "", ""),
                    ParamSpec("X", 1, 0, 2, "INT32", "", "")])  # fmt: skip


@pytest.mark.parametrize(
    ("name", "value", "status"),
    [
        ("NO_SUCH_PARAM", 1.0, ParamError.DOES_NOT_EXIST),
        ("MPC_XY_CRUISE", 25.0, ParamError.VALUE_OUT_OF_RANGE),
        ("MPC_XY_CRUISE", math.nan, ParamError.VALUE_OUT_OF_RANGE),
        ("MPC_XY_CRUISE", math.inf, ParamError.VALUE_OUT_OF_RANGE),
        ("MPC_XY_CRUISE", "fast", ParamError.TYPE_MISMATCH),
        ("COM_OBL_RC_ACT", 2.5, ParamError.TYPE_MISMATCH),
        ("COM_OBL_RC_ACT", 6, ParamError.VALUE_OUT_OF_RANGE),  # Terminate: unsupported
        ("BAT1_N_CELLS", 0, ParamError.VALUE_OUT_OF_RANGE),
    ],
)
def test_bad_client_values_return_a_status(store, name, value, status) -> None:
    before = store.values()
    result = store.set(name, value)
    assert result.status == status and not result.ok and result.message
    assert store.values() == before


def test_set_accepts_bounds_and_notifies(store: ParamStore) -> None:
    heard = []
    store.add_listener(lambda n, v: heard.append((n, v)))
    assert store.set("BAT_LOW_THR", 0.4).ok  # max, also when compared in float32
    assert store.set("COM_OBL_RC_ACT", 4.0).value == 4  # integral float for INT32
    assert store.set("COM_OBL_RC_ACT", 4).ok  # unchanged: no notification
    assert heard == [("BAT_LOW_THR", 0.4), ("COM_OBL_RC_ACT", 4)]
    assert store.reset("BAT_LOW_THR").ok and store.get("BAT_LOW_THR") == 0.15


def test_int32_is_sent_bytewise(store: ParamStore) -> None:
    spec = store.spec("SYS_AUTOSTART")
    wire = encode_value(spec, 10015)
    assert struct.pack("<f", wire) == struct.pack("<i", 10015)  # the int's bits, not 10015.0
    assert decode_value(spec, wire) == 10015
    value, ptype, count, index = store.encoded("MAV_SYS_ID")
    assert ptype == MAV_PARAM_TYPE_INT32 and count == store.count
    assert index == store.index_of("MAV_SYS_ID")
    assert struct.unpack("<i", struct.pack("<f", value))[0] == 1


@pytest.mark.parametrize("value", [0, 1, -1, 7, 123456, -(2**31), 2**31 - 1])
def test_int32_round_trip(value: int) -> None:
    spec = ParamSpec("X", 0, -(2**31), 2**31 - 1, "INT32", "", "")
    assert decode_value(spec, encode_value(spec, value)) == value


def test_real32_round_trip_reads_back_as_typed(store: ParamStore) -> None:
    for spec in store:
        if spec.kind == "REAL32":
            assert decode_value(spec, encode_value(spec, spec.default)) == spec.default
    spec = store.spec("BAT_LOW_THR")
    assert store.encoded("BAT_LOW_THR")[1] == MAV_PARAM_TYPE_REAL32
    assert decode_value(spec, encode_value(spec, 0.17)) == 0.17


def test_set_from_mavlink(store: ParamStore) -> None:
    spec = store.spec("COM_OBL_RC_ACT")
    ok = store.set_from_mavlink("COM_OBL_RC_ACT", encode_value(spec, 3), MAV_PARAM_TYPE_INT32)
    assert ok.ok and store.get("COM_OBL_RC_ACT") == 3
    wrong = store.set_from_mavlink("COM_OBL_RC_ACT", 4.0, MAV_PARAM_TYPE_REAL32)
    assert wrong.status == ParamError.TYPE_MISMATCH and store.get("COM_OBL_RC_ACT") == 3
    real = store.set_from_mavlink("MIS_TAKEOFF_ALT", 10.0, MAV_PARAM_TYPE_REAL32)
    assert real.ok and store.get("MIS_TAKEOFF_ALT") == 10.0
    assert store.set_from_mavlink("NOPE", 1.0, 9).status == ParamError.DOES_NOT_EXIST
