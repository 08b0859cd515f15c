"""The vehicle's mission storage: PX4's two banks, item validation and the mission id.

PX4 keeps the active mission in one dataman bank and receives an upload into the other; it
switches banks only when the last item arrived and passed its checks (`mavlink_mission.cpp`
`handle_mission_item_both`, then `update_active_mission`). ``MissionStore`` keeps that
contract in memory: the active mission is an immutable tuple, replaced only as a whole by
``replace`` after every item validated, so a failed or abandoned upload never leaves a
half-written mission behind.

``validate`` answers, for one item, the MAV_MISSION_RESULT code a MISSION_ACK would carry.
It follows PX4's ``parse_mavlink_mission_item`` for frames and commands, restricted to the
commands this vehicle executes (``sitl.vehicle.mission_items``), and adds range checks PX4
leaves to its feasibility checker (latitude, negative radii and hold times, infinities).

The mission id is PX4's CRC32 (`crc32_for_mission_item`): per item, in seq order, over the
packed little-endian record ``frame u8, command u16, autocontinue u8, param1..4 f32,
x i32, y i32, z f32`` (PX4 stores MISSION_ITEM_INT's x/y bits in its float slots, so the
bytes are the int32's), chained with PX4's ``crc32part`` (the reflected 0xEDB88320 CRC with
no initial or final inversion). It is 0 for an empty mission, as PX4 sets it on a clear.
This equals PX4's id for a mission uploaded with MISSION_ITEM_INT; PX4 would hash a legacy
float upload's x/y float bits instead, here the id always uses the int form.

Pure code: no I/O, no clock.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Iterable

from sitl.vehicle.mission_items import (
    DO_CHANGE_SPEED,
    DO_SET_CAM_TRIGG_DIST,
    FRAME_MISSION,
    GLOBAL_FRAMES,
    IMAGE_START_CAPTURE,
    IMAGE_STOP_CAPTURE,
    MISSION_TYPE_MISSION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RELATIVE_ALT_FRAMES,
    MissionItem,
)

# MAV_MISSION_RESULT (MAVLink common.xml).
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID = 5
MAV_MISSION_INVALID_PARAM1 = 6
MAV_MISSION_INVALID_PARAM2 = 7
MAV_MISSION_INVALID_PARAM3 = 8
MAV_MISSION_INVALID_PARAM4 = 9
MAV_MISSION_INVALID_PARAM5_X = 10
MAV_MISSION_INVALID_PARAM6_Y = 11
MAV_MISSION_INVALID_PARAM7 = 12
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15

#: Items a mission may hold: PX4's NUM_MISSIONS_SUPPORTED under SITL (__PX4_POSIX builds,
#: navigation.h: UINT16_MAX - 1, allocated as needed); flight controllers hold 2000.
MAX_MISSION_ITEMS = 65534

#: Commands that fly to a position: they need a global frame and a valid lat/lon/alt.
POSITION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF})
#: Commands without a position: PX4 accepts them only in MAV_FRAME_MISSION.
MISSION_FRAME_COMMANDS = frozenset(
    {NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED, DO_SET_CAM_TRIGG_DIST, IMAGE_START_CAPTURE,
     IMAGE_STOP_CAPTURE}
)  # fmt: skip
SUPPORTED_COMMANDS = POSITION_COMMANDS | MISSION_FRAME_COMMANDS

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_LAT_MAX_E7 = 900_000_000
_LON_MAX_E7 = 1_800_000_000
#: Altitude bounds (m) for position items, AMSL or relative: below the Dead Sea shore to
#: well above any survey ceiling. Anything outside is a unit error (mm, feet*1000, ...).
_ALT_MIN_M, _ALT_MAX_M = -1000.0, 10000.0

_CRC_RECORD = struct.Struct("<BHB4fiif")

_PARAM_CODES = (
    MAV_MISSION_INVALID_PARAM1,
    MAV_MISSION_INVALID_PARAM2,
    MAV_MISSION_INVALID_PARAM3,
    MAV_MISSION_INVALID_PARAM4,
)


class MissionRejected(ValueError):
    """A mission ``replace`` refused: ``result`` is the MAV_MISSION_RESULT, ``index`` the item."""

    def __init__(self, result: int, index: int, message: str) -> None:
        super().__init__(message)
        self.result = result
        self.index = index


def crc32part(data: bytes, prev: int) -> int:
    """PX4's ``crc32part``: table CRC-32 (poly 0xEDB88320) continuing from ``prev``, no xor."""
    return zlib.crc32(data, prev ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


def _f32(value: float) -> float:
    """``value`` as the nearest float32 (what travels on the wire); ±inf if it overflows."""
    try:
        return struct.unpack("<f", struct.pack("<f", value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)


def crc32_for_item(item: MissionItem, prev: int = 0) -> int:
    """Continue the mission CRC over one item, as PX4's ``crc32_for_mission_item``."""
    record = _CRC_RECORD.pack(
        item.frame & 0xFF,
        item.command & 0xFFFF,
        item.autocontinue & 0xFF,
        _f32(item.param1),
        _f32(item.param2),
        _f32(item.param3),
        _f32(item.param4),
        _clamp_int32(item.x),
        _clamp_int32(item.y),
        _f32(item.z),
    )
    return crc32part(record, prev)


def mission_crc32(items: Iterable[MissionItem]) -> int:
    """PX4's mission id for ``items`` (in order); 0 for an empty mission."""
    crc = 0
    for item in items:
        crc = crc32_for_item(item, crc)
    return crc


def _clamp_int32(v: int) -> int:
    return max(_INT32_MIN, min(_INT32_MAX, int(v)))


def _is_real(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


_F32_MAX = 3.4028234663852886e38


def _bad(v: float, *, allow_nan: bool = True) -> bool:
    """True if ``v`` is infinite or too large for float32, or NaN when NaN is not allowed."""
    if math.isnan(v):
        return not allow_nan
    return not -_F32_MAX <= v <= _F32_MAX


def validate_item(
    item: MissionItem, expected_seq: int | None = None, capacity: int = MAX_MISSION_ITEMS
) -> int:
    """The MAV_MISSION_RESULT a vehicle running this stack answers for ``item``.

    Checks, in PX4's order where PX4 has one: sequence (and capacity), mission type, frame,
    command, command/frame agreement, then each field. NaN in param1..4 means "default"
    (MAVLink, PX4) and is accepted where the command has a default; infinities never are.
    """
    fields = (item.seq, item.frame, item.command, item.current, item.autocontinue,
              item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
              item.mission_type)  # fmt: skip
    if not all(_is_real(f) for f in fields):
        return MAV_MISSION_INVALID
    for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
        if not isinstance(getattr(item, name), int):
            return MAV_MISSION_INVALID
    if item.seq < 0 or (expected_seq is not None and item.seq != expected_seq):
        return MAV_MISSION_INVALID_SEQUENCE
    if item.seq >= capacity:
        return MAV_MISSION_NO_SPACE
    if item.mission_type != MISSION_TYPE_MISSION:
        return MAV_MISSION_ERROR
    global_frame = item.frame in GLOBAL_FRAMES
    if not global_frame and item.frame != FRAME_MISSION:
        return MAV_MISSION_UNSUPPORTED_FRAME
    if item.command not in SUPPORTED_COMMANDS:
        return MAV_MISSION_UNSUPPORTED
    if global_frame != (item.command in POSITION_COMMANDS):
        return MAV_MISSION_UNSUPPORTED_FRAME
    if item.current not in (0, 1) or item.autocontinue not in (0, 1):
        return MAV_MISSION_INVALID

    params = (item.param1, item.param2, item.param3, item.param4)
    for code, p in zip(_PARAM_CODES, params, strict=True):
        if _bad(p):
            return code
    if _bad(item.z):
        return MAV_MISSION_INVALID_PARAM7

    if global_frame:
        code = _check_position(item)
    else:
        code = _check_mission_frame(item)
    if code != MAV_MISSION_ACCEPTED:
        return code
    return _check_params(item)


def _check_position(item: MissionItem) -> int:
    if not -_LAT_MAX_E7 <= item.x <= _LAT_MAX_E7:
        return MAV_MISSION_INVALID_PARAM5_X
    if not -_LON_MAX_E7 <= item.y <= _LON_MAX_E7:
        return MAV_MISSION_INVALID_PARAM6_Y
    z = item.z
    if math.isnan(z):
        # A landing may leave the altitude to the vehicle (it descends to the ground).
        return MAV_MISSION_ACCEPTED if item.command == NAV_LAND else MAV_MISSION_INVALID_PARAM7
    if not _ALT_MIN_M <= z <= _ALT_MAX_M:
        return MAV_MISSION_INVALID_PARAM7
    if item.command == NAV_TAKEOFF and item.frame in RELATIVE_ALT_FRAMES and z <= 0.0:
        return MAV_MISSION_INVALID_PARAM7
    return MAV_MISSION_ACCEPTED


def _check_mission_frame(item: MissionItem) -> int:
    # x/y carry param5/6 verbatim in the MISSION frame; any int32 is representable.
    if not _INT32_MIN <= item.x <= _INT32_MAX:
        return MAV_MISSION_INVALID_PARAM5_X
    if not _INT32_MIN <= item.y <= _INT32_MAX:
        return MAV_MISSION_INVALID_PARAM6_Y
    return MAV_MISSION_ACCEPTED


def _neg(v: float) -> bool:
    return not math.isnan(v) and v < 0.0


def _check_params(item: MissionItem) -> int:
    cmd, p1, p2, p3 = item.command, item.param1, item.param2, item.param3
    if cmd == NAV_WAYPOINT:
        if _neg(p1):  # hold time, s
            return MAV_MISSION_INVALID_PARAM1
        if _neg(p2):  # acceptance radius, m
            return MAV_MISSION_INVALID_PARAM2
    elif cmd == NAV_LOITER_TIME:
        if math.isnan(p1) or p1 < 0.0:  # loiter time, s: no default
            return MAV_MISSION_INVALID_PARAM1
    elif cmd == NAV_LAND:
        if not math.isnan(p2) and p2 not in (0.0, 1.0, 2.0):  # PRECISION_LAND_MODE
            return MAV_MISSION_INVALID_PARAM2
    elif cmd == DO_CHANGE_SPEED:
        if not math.isnan(p1) and p1 not in (0.0, 1.0, 2.0, 3.0):  # SPEED_TYPE
            return MAV_MISSION_INVALID_PARAM1
        if not math.isnan(p2) and p2 < 0.0 and p2 not in (-1.0, -2.0):  # m/s, -1/-2 special
            return MAV_MISSION_INVALID_PARAM2
        if not math.isnan(p3) and not (0.0 <= p3 <= 100.0 or p3 in (-1.0, -2.0)):  # throttle %
            return MAV_MISSION_INVALID_PARAM3
    elif cmd == DO_SET_CAM_TRIGG_DIST:
        if math.isnan(p1) or p1 < 0.0:  # distance, m (0 stops)
            return MAV_MISSION_INVALID_PARAM1
        if not math.isnan(p2) and p2 < -1.0:  # shutter integration, ms (-1/0 ignore)
            return MAV_MISSION_INVALID_PARAM2
        if not math.isnan(p3) and p3 not in (0.0, 1.0):  # trigger once now (MAV_BOOL)
            return MAV_MISSION_INVALID_PARAM3
    elif cmd == IMAGE_START_CAPTURE:
        if _neg(p2):  # interval, s
            return MAV_MISSION_INVALID_PARAM2
        if not math.isnan(p3) and (p3 < 0.0 or p3 != math.floor(p3)):  # total images
            return MAV_MISSION_INVALID_PARAM3
    return MAV_MISSION_ACCEPTED


def validate_mission(
    items: Iterable[MissionItem], capacity: int = MAX_MISSION_ITEMS
) -> tuple[int, int]:
    """``(result, index)`` for a whole mission: the first failing item, or ``(ACCEPTED, -1)``."""
    index = -1
    for index, item in enumerate(items):
        if index >= capacity:
            return MAV_MISSION_NO_SPACE, index
        code = validate_item(item, expected_seq=index, capacity=capacity)
        if code != MAV_MISSION_ACCEPTED:
            return code, index
    return MAV_MISSION_ACCEPTED, -1


class MissionStore:
    """The active mission, swapped only as a whole (PX4's dataman double bank).

    ``items`` is the active mission (a tuple), ``mission_id`` its CRC32 (see the module
    doc), ``current_seq`` the item the mission runs or resumes at. ``replace`` installs a
    complete, validated mission; ``clear`` empties it. The transfer lock stands in for
    PX4's static ``_transfer_in_progress``: several MAVLink links (one ``MissionServer``
    each) share one store, and only one upload may run at a time.
    """

    def __init__(self, capacity: int = MAX_MISSION_ITEMS) -> None:
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        self.capacity = capacity
        self._items: tuple[MissionItem, ...] = ()
        self._mission_id = 0
        self._current_seq = 0
        self._transfer_owner: object | None = None

    @property
    def items(self) -> tuple[MissionItem, ...]:
        return self._items

    @property
    def mission_id(self) -> int:
        return self._mission_id

    @property
    def current_seq(self) -> int:
        return self._current_seq

    def __len__(self) -> int:
        return len(self._items)

    def validate(self, item: MissionItem, expected_seq: int | None = None) -> int:
        """MAV_MISSION_RESULT for one item (``expected_seq``: the seq it must carry)."""
        return validate_item(item, expected_seq=expected_seq, capacity=self.capacity)

    def replace(self, items: Iterable[MissionItem]) -> int:
        """Install ``items`` as the active mission and return its mission id.

        All or nothing: raises ``MissionRejected`` (with the MAV_MISSION_RESULT and item
        index) and keeps the old mission if any item fails ``validate`` or the seqs are not
        0..n-1. The current item is the last one flagged ``current`` (PX4 keeps the last
        flagged seq of an upload), else 0. An empty sequence clears the mission.
        """
        new = tuple(items)
        code, index = validate_mission(new, capacity=self.capacity)
        if code != MAV_MISSION_ACCEPTED:
            raise MissionRejected(code, index, f"mission item {index} rejected: result {code}")
        current = 0
        for item in new:
            if item.current:
                current = item.seq
        self._items = new
        self._mission_id = mission_crc32(new)
        self._current_seq = current
        return self._mission_id

    def clear(self) -> None:
        """Empty the active mission (mission id 0, current 0), as PX4's count-0 upload."""
        self._items = ()
        self._mission_id = 0
        self._current_seq = 0

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item; False (and no change) if it is not in the mission."""
        if isinstance(seq, bool) or not isinstance(seq, int):
            return False
        if not 0 <= seq < len(self._items):
            return False
        self._current_seq = seq
        return True

    # -- one upload at a time across links (PX4 `_transfer_in_progress`) --------------

    def acquire_transfer(self, owner: object) -> bool:
        """Take the upload lock for ``owner``; False if another owner holds it."""
        if self._transfer_owner is None or self._transfer_owner is owner:
            self._transfer_owner = owner
            return True
        return False

    def release_transfer(self, owner: object) -> None:
        """Release the upload lock if ``owner`` holds it."""
        if self._transfer_owner is owner:
            self._transfer_owner = None

    @property
    def transfer_in_progress(self) -> bool:
        return self._transfer_owner is not None
