"""When the camera shoots: PX4's camera_trigger distance mode and the MAVLink camera
protocol's interval captures, in any flight mode.

- Distance (camera_trigger.cpp, MAV_CMD_DO_SET_CAM_TRIGG_DIST): param1 metres (0 stops),
  param3 = 1 shoots once at once; then a shot whenever the vehicle is that far
  (horizontally) from the last shot.
- Interval (MAV_CMD_IMAGE_START_CAPTURE): param2 seconds between images, param3 count (0:
  until IMAGE_STOP_CAPTURE; an interval of 0 takes one image); the first image at once.
  Missed shots are dropped, not bunched.

Mission items and COMMAND_LONGs set the same schedule, so a companion flying OFFBOARD can
run the camera as a mission does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.state import VehicleState


@dataclass(frozen=True)
class CameraTrigger:
    """Take a picture now (CAMERA_TRIGGER / CAMERA_IMAGE_CAPTURED): ``index`` counts from 0."""

    time_s: float
    pos_ned_m: tuple[float, float, float]
    index: int
    source: str  # "distance" (DO_SET_CAM_TRIGG_DIST) or "interval" (IMAGE_START_CAPTURE)


def _finite(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


class CaptureSchedule:
    """The camera's triggering state; ``update`` returns the shots due."""

    def __init__(self) -> None:
        self.image_index = 0
        self._pending: list[CameraTrigger] = []  # shots taken at once, returned by update
        self.stop()

    @property
    def active(self) -> bool:
        return self.trigger_distance_m > 0.0 or self._captures_left is not None

    def stop(self) -> None:
        """Stop both modes (on landing, as PX4 does when the mission ends)."""
        self.trigger_distance_m = 0.0
        self._last_shot_ne: np.ndarray | None = None
        self.capture_interval_s = 0.0
        self._captures_left: int | None = None  # None: no interval capture running
        self._next_capture_s = 0.0

    def set_distance(
        self, distance_m: float, shoot_now: float, time_s: float, est: VehicleState | None
    ) -> bool:
        """DO_SET_CAM_TRIGG_DIST; False (nothing changed) for a non-finite distance."""
        if not math.isfinite(distance_m):
            return False
        self.trigger_distance_m = max(distance_m, 0.0)
        self._last_shot_ne = None
        if self.trigger_distance_m > 0.0 and est is not None:
            self._last_shot_ne = np.asarray(est.pos_ned_m[:2], dtype=float).copy()
            if _finite(shoot_now, 0.0) == 1.0:
                self._shoot(time_s, est, "distance")
        return True

    def start_interval(self, interval_s: float, count: float, time_s: float) -> None:
        """IMAGE_START_CAPTURE (params 2 and 3)."""
        interval = max(_finite(interval_s, 0.0), 0.0)
        images = max(int(min(_finite(count, 0.0), 1e9)), 0)
        self.capture_interval_s = interval
        if interval <= 0.0:
            self._captures_left = 1  # a single image
        elif images == 0:
            self._captures_left = -1  # until IMAGE_STOP_CAPTURE
        else:
            self._captures_left = images
        self._next_capture_s = time_s

    def stop_interval(self) -> None:
        """IMAGE_STOP_CAPTURE."""
        self._captures_left = None
        self.capture_interval_s = 0.0

    def update(self, time_s: float, est: VehicleState) -> list[CameraTrigger]:
        """The shots due at ``time_s`` with the vehicle at ``est`` (and any taken at once)."""
        if self.trigger_distance_m > 0.0:
            here = np.asarray(est.pos_ned_m[:2], dtype=float)
            if self._last_shot_ne is None:
                self._last_shot_ne = here.copy()
            elif float(np.linalg.norm(here - self._last_shot_ne)) >= self.trigger_distance_m:
                self._shoot(time_s, est, "distance")
                self._last_shot_ne = here.copy()
        if self._captures_left is not None and time_s >= self._next_capture_s:
            self._shoot(time_s, est, "interval")
            if self._captures_left > 0:
                self._captures_left -= 1
                if self._captures_left == 0:
                    self._captures_left = None
            self._next_capture_s += self.capture_interval_s
            if self._next_capture_s <= time_s:  # missed shots are dropped, not bunched
                self._next_capture_s = time_s + self.capture_interval_s
        shots, self._pending = self._pending, []
        return shots

    def _shoot(self, time_s: float, est: VehicleState, source: str) -> None:
        pos = np.asarray(est.pos_ned_m, dtype=float)
        self._pending.append(
            CameraTrigger(
                time_s, (float(pos[0]), float(pos[1]), float(pos[2])), self.image_index, source
            )
        )
        self.image_index += 1
