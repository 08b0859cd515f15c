"""The survey job's scenario: area, world, wind, vehicle and camera settings, and its plan.

The embedded default is a 1.05 ha desert field 15-115 m north and 10-115 m east of the
project's home near Dire Dawa, Ethiopia (9.6 N, 41.85 E; desert locust outbreaks of
2020), flown at 30 m AGL with the SITL's 2K survey camera, in 5 m/s wind from the west
with light Dryden turbulence. Front overlap 50 % puts every ground point in two frames
along the track (the detector's confirmation rule needs two); side overlap 30 % is enough
for detection, which needs no photogrammetric tie points.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.camera import DEFAULT_CAMERA, Camera, camera_by_name
from flightstack.companion.jobs import MAX_VERTICAL_SPEED_MPS, Waypoint
from flightstack.geodetic import DEFAULT_HOME, Home, geodetic_to_ned
from mission.area import AreaError, SurveyArea, load_area, parse_geojson, points_to_lonlat
from mission.survey import SurveyError, SurveyPlan, SurveySettings, camera_calc, plan_survey

#: The default field (lon, lat), counter-clockwise; N 15-115 m, E 10-115 m of DEFAULT_HOME.
DEFAULT_AREA_GEOJSON: dict[str, Any] = {
    "type": "Feature",
    "properties": {"name": "Dire Dawa desert field (default survey scenario)"},
    "geometry": {
        "type": "Polygon",
        "coordinates": [
            [
                [41.8500911, 9.6001356],
                [41.8510474, 9.6001356],
                [41.8510474, 9.6010395],
                [41.8500911, 9.6010395],
                [41.8500911, 9.6001356],
            ]
        ],
    },
}
#: World seed of the default run: six gregarious patches (hopper bands and settled swarms,
#: 35-508 m²) inside the field and five more around it (docs/survey.md).
DEFAULT_WORLD_SEED = 12
#: Patches are drawn over the area's hull plus this margin (sitl's --world-area rule).
WORLD_MARGIN_M = 40.0
MAX_HOME_DISTANCE_M = 2000.0
TURBULENCE = ("none", "light", "moderate", "severe")


class ScenarioError(ValueError):
    """A scenario that cannot be flown; the message names the option or file."""


@dataclass(frozen=True)
class InspectionSettings:
    """When a detected patch is confirmed, and the low pass flown over it."""

    enabled: bool = True
    alt_m: float = 20.0  # the CNN was trained on 20-40 m frames (docs/detection.md)
    confirm_frames: int = 2
    confirm_confidence: float = 0.9
    max_inspections: int = 3
    min_area_m2: float = 10.0  # smaller confirmed patches are not worth the detour
    speed_mps: float = 4.0
    front_overlap_pct: float = 50.0
    margin_m: float = 3.0  # beyond the patch's outline on every side
    max_legs: int = 1  # one low line through the patch: 15 m wide at 20 m

    def __post_init__(self) -> None:
        if not 10.0 <= self.alt_m <= 120.0:
            raise ScenarioError(f"inspection altitude {self.alt_m:g} m must be within 10-120 m")
        if self.confirm_frames < 1:
            raise ScenarioError("confirm_frames must be at least 1")
        if not 0.0 < self.confirm_confidence < 1.0:
            raise ScenarioError("confirm_confidence must be within (0, 1)")
        if self.max_inspections < 0:
            raise ScenarioError("max_inspections must be >= 0")


@dataclass(frozen=True)
class Scenario:
    """Everything a survey run needs; ``connect`` None starts our own SITL vehicle."""

    area_file: Path | None = None  # None: the embedded default field
    world_seed: int = DEFAULT_WORLD_SEED
    wind_mps: float = 5.0
    wind_dir_deg: float = 270.0
    turbulence: str = "light"
    controller: str = "asmc"
    airframe: str = "iris"
    speedup: float = 4.0
    instance: int = 0
    connect: str | None = None
    connect_timeout_s: float = 30.0
    out_dir: Path = Path("survey_out")
    seed: int = 1
    home: Home = DEFAULT_HOME
    camera: Camera = DEFAULT_CAMERA
    alt_m: float = 30.0
    speed_mps: float = 5.0
    front_overlap_pct: float = 50.0
    side_overlap_pct: float = 30.0
    turnaround_m: float = 5.0
    takeoff_speed_mps: float = 3.0
    weights: Path | None = None
    inspection: InspectionSettings = field(default_factory=InspectionSettings)

    def __post_init__(self) -> None:
        for name in ("wind_mps", "speedup", "alt_m", "speed_mps", "takeoff_speed_mps"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ScenarioError(f"--{name.replace('_', '-')} must be a finite number >= 0")
        if self.speedup <= 0:
            raise ScenarioError("--speedup must be > 0 (the companion needs a paced vehicle)")
        if self.turbulence not in TURBULENCE:
            raise ScenarioError(f"--turbulence must be one of {', '.join(TURBULENCE)}")
        if not 0 <= self.instance <= 99:
            raise ScenarioError(f"--instance {self.instance} must be 0-99 (PX4 SITL ports)")
        if not 0.0 < self.takeoff_speed_mps <= MAX_VERTICAL_SPEED_MPS:
            raise ScenarioError(f"takeoff speed must be within (0, {MAX_VERTICAL_SPEED_MPS:g}] m/s")

    @property
    def vehicle_url(self) -> str:
        return self.connect or f"udpin://0.0.0.0:{14540 + self.instance}"

    def survey_settings(self) -> SurveySettings:
        try:
            return SurveySettings(
                camera=self.camera,
                alt_m=self.alt_m,
                speed_mps=self.speed_mps,
                front_overlap_pct=self.front_overlap_pct,
                side_overlap_pct=self.side_overlap_pct,
                turnaround_m=self.turnaround_m,
            )
        except SurveyError as exc:
            raise ScenarioError(str(exc)) from None


def with_camera(scenario: Scenario, name: str) -> Scenario:
    try:
        return replace(scenario, camera=camera_by_name(name))
    except ValueError as exc:
        raise ScenarioError(f"--camera: {exc}") from None


def load_scenario_area(scenario: Scenario) -> SurveyArea:
    """The survey area (the embedded default or ``--area FILE``); ``ScenarioError`` names
    the file and what is wrong with it."""
    if scenario.area_file is None:
        return parse_geojson(DEFAULT_AREA_GEOJSON, source="<default field near Dire Dawa>")
    path = scenario.area_file
    if not path.exists():
        raise ScenarioError(f"--area: no such file: {path}")
    if path.is_dir():
        raise ScenarioError(f"--area: {path} is a directory, not an area file")
    try:
        return load_area(path)
    except AreaError as exc:
        raise ScenarioError(f"--area: {exc}") from None
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"--area: {path}: {exc}") from None


def write_area_geojson(area: SurveyArea, path: Path) -> Path:
    """The area as GeoJSON (what the vehicle's ``--world-area`` reads)."""
    from shapely.geometry import mapping

    doc = {
        "type": "Feature",
        "properties": {"source": area.source},
        "geometry": mapping(area.geometry),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc) + "\n")
    return path


def plan(scenario: Scenario, area: SurveyArea, home: Home) -> SurveyPlan:
    """The camera-spaced survey of ``area`` from ``home``; ``ScenarioError`` if it cannot
    be planned or lies too far from home."""
    try:
        survey = plan_survey(area, scenario.survey_settings(), home)
    except SurveyError as exc:
        raise ScenarioError(f"cannot plan the survey: {exc}") from None
    far = float(np.max(np.linalg.norm(survey.path.waypoints_ne_m - survey.home_ne_m, axis=1)))
    if far > MAX_HOME_DISTANCE_M:
        raise ScenarioError(
            f"the survey area reaches {far / 1000:.1f} km from the vehicle's home "
            f"({home.lat_deg:.5f}, {home.lon_deg:.5f}); the limit is "
            f"{MAX_HOME_DISTANCE_M / 1000:g} km"
        )
    return survey


def survey_points_ned(survey: SurveyPlan, home: Home) -> np.ndarray:
    """The survey's waypoints (K, 3) NED around ``home`` at the survey altitude."""
    lonlat = points_to_lonlat(survey.path.waypoints_ne_m, survey.origin)
    alt = home.alt_m + survey.settings.alt_m
    return np.array([geodetic_to_ned(lat, lon, alt, home) for lon, lat in lonlat])


def survey_waypoints(survey: SurveyPlan, home: Home, yaw_now_rad: float = 0.0) -> list[Waypoint]:
    """The route the companion flies: every survey waypoint, the nose along the transects
    (the image's width across the track, as the planner's landscape footprint assumes),
    forwards or backwards, whichever is nearer ``yaw_now_rad`` (the footprint is the same)."""
    yaw = math.radians(survey.path.angle_deg)
    if abs(math.remainder(yaw - yaw_now_rad, 2 * math.pi)) > math.pi / 2:
        yaw += math.pi
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    speed = survey.settings.speed_mps
    return [
        Waypoint((float(p[0]), float(p[1]), float(p[2])), speed, 0.0, yaw)
        for p in survey_points_ned(survey, home)
    ]


def trigger_distance_m(scenario: Scenario) -> float:
    return camera_calc(scenario.survey_settings()).trigger_m


def area_local_ned(area: SurveyArea, home: Home) -> Any:
    """The area polygon in N, E metres around ``home`` (shapely)."""
    from mission.area import to_local

    return to_local(area.geometry, (home.lon_deg, home.lat_deg))
