"""What a planned survey achieves: photos, footprints, coverage, path, time and battery.

Photos follow the mission the vehicle flies: with ``DO_SET_CAM_TRIGG_DIST`` one photo when
triggering starts (param3 = 1) and one every trigger distance along the flown path (over
the whole survey when ``CameraTriggerInTurnAround`` is on, QGC's default, else along each
transect); with hover-and-capture one photo at each capture waypoint. Each footprint is the
camera's ground rectangle (``flightstack.camera``, nadir, landscape: the image width across
the track) turned to the leg's heading, as PX4 faces the next waypoint (``MPC_YAW_MODE`` 0).

Coverage is the share of the area (holes excluded) under the union of the footprints
(shapely). Consecutive photos on one straight leg overlap along track whenever the trigger
distance is at most the footprint (any front overlap ≥ 0), so their union is one rectangle
from the first photo's rear edge to the last one's front edge; the union is taken over
those per-leg strips, which is the same set and far cheaper than 10⁴ rectangles.

Time: climb at ``MPC_TKO_SPEED``, the horizontal path at the survey speed plus a stop-and-go
``v / a`` per turn (``MPC_ACC_HOR``), the hover-and-capture holds, the return at the same
speed and the descent at ``MPC_LAND_SPEED``. Energy: the hover power of the default Iris
(≈ 213 W, ``sitl/vehicle/battery.py``) over that time; a pack is the default 4S 5000 mAh
with 20 % kept in reserve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from mission.survey import (
    HOVER_CAPTURE_HOLD_S,
    TURN_ACCEL_MPS2,
    CameraCalc,
    SurveyPath,
    SurveySettings,
    camera_calc,
    path_length_m,
    shot_offsets,
)

#: PX4 defaults: take-off climb and landing descent speeds (m/s).
TAKEOFF_SPEED_MPS = 1.5
LAND_SPEED_MPS = 0.7
#: Electrical hover power of the default Iris on its 4S pack (``sitl/vehicle/battery.py``).
HOVER_POWER_W = 213.0
#: The default pack: 4S (14.8 V nominal) 5000 mAh, 20 % kept for the return and landing.
PACK_ENERGY_WH = 14.8 * 5.0
PACK_USABLE_FRACTION = 0.8


@dataclass(frozen=True)
class Photos:
    """Photo centres ``(N, 2)`` (north, east m), unit headings ``(N, 2)``, and the
    per-leg strips their footprints sweep (local polygons)."""

    centres_ne_m: np.ndarray
    headings_ne: np.ndarray
    strips: tuple[Polygon, ...]

    def __len__(self) -> int:
        return len(self.centres_ne_m)


@dataclass(frozen=True)
class SurveyStats:
    """The figures ``mission plan survey --json`` prints (SI units, keys with units)."""

    area_m2: float
    path_m: float
    mission_path_m: float
    photos: int
    gsd_cm: float
    coverage_pct: float
    flight_time_s: float
    battery_wh: float
    batteries: int
    spacing_m: float
    trigger_m: float
    footprint_side_m: float
    footprint_front_m: float
    angle_deg: float
    transects: int
    cells: int
    turns: int

    def as_dict(self) -> dict[str, float | int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _rect(
    centre: np.ndarray, u: np.ndarray, half_along: float, half_across: float, back: float = 0.0
) -> np.ndarray:
    """Corners of a rectangle along unit ``u``; ``back`` stretches it backwards."""
    v = np.array([-u[1], u[0]])
    rear = centre - u * (half_along + back)
    front = centre + u * half_along
    return np.array(
        [rear - v * half_across, front - v * half_across, front + v * half_across,
         rear + v * half_across]
    )  # fmt: skip


def footprint_polygons(photos: Photos, calc: CameraCalc) -> list[Polygon]:
    """Every photo's ground rectangle (local ``(north, east)``)."""
    half_l, half_w = calc.footprint_front_m / 2.0, calc.footprint_side_m / 2.0
    return [
        Polygon(_rect(c, u, half_l, half_w))
        for c, u in zip(photos.centres_ne_m, photos.headings_ne, strict=True)
    ]


def photos(path: SurveyPath, settings: SurveySettings, calc: CameraCalc | None = None) -> Photos:
    """Where the camera fires on ``path`` (see the module notes)."""
    calc = calc or camera_calc(settings)
    pts = path.waypoints_ne_m
    half_l, half_w = calc.footprint_front_m / 2.0, calc.footprint_side_m / 2.0
    centres: list[np.ndarray] = []
    headings: list[np.ndarray] = []
    strips: list[Polygon] = []

    def leg_photos(i: int, offsets: np.ndarray) -> None:
        a, b = pts[i], pts[i + 1]
        length = float(np.hypot(*(b - a)))
        u = (b - a) / length
        if len(offsets) == 0:
            return
        cs = a + offsets[:, None] * u
        centres.extend(cs)
        headings.extend(np.repeat(u[None, :], len(cs), axis=0))
        strips.append(
            Polygon(_rect(cs[-1], u, half_l, half_w, back=float(offsets[-1] - offsets[0])))
        )

    for i, offsets in shot_offsets(path, settings, calc):
        leg_photos(i, offsets)
    if not centres:
        return Photos(np.zeros((0, 2)), np.zeros((0, 2)), ())
    return Photos(np.array(centres), np.array(headings), tuple(strips))


def coverage_pct(area_ne: Polygon | MultiPolygon, shots: Photos) -> float:
    """Share of ``area_ne`` (holes excluded) under the photos' footprints, in percent."""
    if not shots.strips or area_ne.area <= 0.0:
        return 0.0
    covered = shapely.union_all(list(shots.strips)).intersection(area_ne)
    return 100.0 * covered.area / area_ne.area


def survey_stats(
    area_ne: Polygon | MultiPolygon,
    path: SurveyPath,
    settings: SurveySettings,
    home_ne: np.ndarray | None = None,
) -> SurveyStats:
    """Every figure of a planned survey; ``home_ne`` adds the legs to and from home."""
    calc = camera_calc(settings)
    shots = photos(path, settings, calc)
    survey_m = path.length_m
    pts = path.waypoints_ne_m
    mission_m = survey_m
    if home_ne is not None:
        home = np.asarray(home_ne, dtype=float)
        mission_m += float(np.hypot(*(pts[0] - home))) + float(np.hypot(*(pts[-1] - home)))
    v = settings.speed_mps
    time_s = (
        settings.alt_m / TAKEOFF_SPEED_MPS
        + mission_m / v
        + path.turns * v / TURN_ACCEL_MPS2
        + settings.alt_m / LAND_SPEED_MPS
    )
    if settings.hover_capture:
        time_s += len(shots) * (HOVER_CAPTURE_HOLD_S + v / TURN_ACCEL_MPS2)
    energy_wh = HOVER_POWER_W * time_s / 3600.0
    return SurveyStats(
        area_m2=float(area_ne.area),
        path_m=survey_m,
        mission_path_m=mission_m,
        photos=len(shots),
        gsd_cm=calc.gsd_m * 100.0,
        coverage_pct=coverage_pct(area_ne, shots),
        flight_time_s=time_s,
        battery_wh=energy_wh,
        batteries=max(1, math.ceil(energy_wh / (PACK_ENERGY_WH * PACK_USABLE_FRACTION))),
        spacing_m=calc.spacing_m,
        trigger_m=calc.trigger_m,
        footprint_side_m=calc.footprint_side_m,
        footprint_front_m=calc.footprint_front_m,
        angle_deg=path.angle_deg,
        transects=len(path.transects),
        cells=path.cells,
        turns=path.turns,
    )


__all__ = [
    "Photos",
    "SurveyStats",
    "coverage_pct",
    "footprint_polygons",
    "path_length_m",
    "photos",
    "survey_stats",
]
