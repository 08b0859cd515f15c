"""Mission items as the vehicle stores them: MAVLink MISSION_ITEM_INT fields, one per step."""

from __future__ import annotations

from dataclasses import dataclass

# MAV_CMD values the vehicle executes in AUTO.MISSION (MAVLink common.xml).
NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
DO_SET_CAM_TRIGG_DIST = 206
IMAGE_START_CAPTURE = 2000
IMAGE_STOP_CAPTURE = 2001

# MAV_FRAME values: global positions (lat/lon ×1e7) and the position-less MISSION frame.
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
GLOBAL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT,
                           FRAME_GLOBAL_RELATIVE_ALT_INT})  # fmt: skip
RELATIVE_ALT_FRAMES = frozenset({FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT})

MISSION_TYPE_MISSION = 0


@dataclass(frozen=True)
class MissionItem:
    """One mission step, with MISSION_ITEM_INT's fields and meaning.

    ``x``/``y`` are latitude/longitude in degrees × 1e7 for global frames (unused in the
    MISSION frame); ``z`` is altitude in metres, relative to home in the relative frames.
    NaN params mean "default", as MAVLink and PX4 use them.
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION_TYPE_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7
