"""Closing the loop: the route as flown, the confirmation rule and the low inspection pass.

``SurveyRoute`` mirrors the companion's ``WaypointRoute`` entry by entry (survey waypoint,
inspection waypoint, return to the survey), so that each arrival says what the camera must
do next and where the survey stands. ``confirmed`` applies the rule (a patch seen in at
least ``confirm_frames`` frames, each with a tile of at least ``confirm_confidence``), and
``inspection_pass`` lays a small grid at the inspection altitude over the patch, then a
climb back to where the survey left off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from flightstack.camera import Camera
from flightstack.companion.jobs import Waypoint, WaypointRoute
from flightstack.survey.detector import PatchSummary
from flightstack.survey.scenario import InspectionSettings
from mission.detection import TileDetection


@dataclass(frozen=True)
class RouteEntry:
    """One waypoint of the route and what happens when the vehicle gets there.

    ``camera_after_m``: the trigger distance from this waypoint on (0 stops the camera,
    None leaves it as it is)."""

    waypoint: Waypoint
    kind: str  # "survey", "inspect" or "return"
    camera_after_m: float | None
    survey_index: int = -1
    inspection: int = -1


@dataclass
class Arrival:
    entry: RouteEntry
    index: int  # in the route's entry list


class SurveyRoute:
    """The entries of a ``WaypointRoute`` in flying order (see the module docstring)."""

    def __init__(self, route: WaypointRoute, entries: Sequence[RouteEntry]) -> None:
        self.route = route
        self.entries = list(entries)
        self._seen = 0  # arrivals reported so far
        self.finished_reported = False
        survey = [e for e in self.entries if e.kind == "survey"]
        pts = np.array([e.waypoint.pos_ned_m[:2] for e in survey], dtype=float)
        self._survey_pts = pts
        self._leg_m = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
        self.survey_length_m = float(self._leg_m.sum())

    @property
    def popped(self) -> int:
        """Waypoints the route has started flying to (its ``reached`` count)."""
        return self.route.reached

    def arrivals(self, time_s: float) -> list[Arrival]:
        """Entries the vehicle has got to since the last call (in order)."""
        popped = self.popped
        # Popping entry k starts the leg to it, so entry k - 1 was reached.
        reached = popped - 1
        if self.route.finished(time_s):
            reached = popped
        out = [Arrival(self.entries[i], i) for i in range(self._seen, max(reached, 0))]
        self._seen = max(self._seen, reached)
        return out

    def first_pending_survey(self) -> int:
        """Index of the first entry not yet started that is a survey waypoint (or len)."""
        for i in range(self.popped, len(self.entries)):
            if self.entries[i].kind == "survey":
                return i
        return len(self.entries)

    def detour_point(
        self, target_ne_m: tuple[float, float], lookahead: int
    ) -> tuple[int, RouteEntry]:
        """Where to fly a detour to ``target_ne_m``: after the survey waypoint nearest it
        among the one being flown to and the next ``lookahead`` (a leg being flown always
        finishes first). Returns (insertion index, that waypoint: where the survey resumes)."""
        start = max(self.popped - 1, 0)
        options = [i for i in range(start, len(self.entries)) if self.entries[i].kind == "survey"][
            : lookahead + 1
        ]
        if not options:  # the survey's last leg is done: come back to where it ended
            last = max(i for i, e in enumerate(self.entries) if e.kind == "survey")
            return max(self.popped, last + 1), self.entries[last]
        target = np.asarray(target_ne_m, dtype=float)
        best = min(
            options,
            key=lambda i: float(
                np.linalg.norm(np.asarray(self.entries[i].waypoint.pos_ned_m[:2]) - target)
            ),
        )
        at = best + 1
        while at < len(self.entries) and self.entries[at].kind != "survey":
            at += 1  # after the detours already planned from there
        return max(at, self.popped), self.entries[best]

    def resume_entry(self) -> RouteEntry:
        """The survey waypoint where the survey stands (the last one started)."""
        for i in range(min(self.popped, len(self.entries)) - 1, -1, -1):
            if self.entries[i].kind == "survey":
                return self.entries[i]
        return next(e for e in self.entries if e.kind == "survey")

    def insert(self, at: int, entries: Sequence[RouteEntry]) -> None:
        """Insert ``entries`` before entry ``at`` (which must not have been started)."""
        if at < self.popped:
            raise ValueError("cannot insert before a waypoint already flown to")
        self.route.insert(at - self.popped, [e.waypoint for e in entries])
        self.entries[at:at] = list(entries)

    def survey_done_m(self, pos_ne_m: np.ndarray) -> float:
        """Survey path length flown: finished survey legs plus the current one's share."""
        if len(self._survey_pts) < 2:
            return 0.0
        started = [e.survey_index for e in self.entries[: self.popped] if e.kind == "survey"]
        if not started:
            return 0.0
        target = max(started)  # the survey waypoint being flown to (or last reached)
        if target == 0:
            return 0.0
        done = float(self._leg_m[: target - 1].sum())
        if self.route.finished(math.inf) and target == len(self._survey_pts) - 1:
            return self.survey_length_m
        if self.entries[self.popped - 1].kind != "survey":
            # Away on an inspection: detours leave from a survey waypoint once it is reached.
            return done + float(self._leg_m[target - 1])
        a, b = self._survey_pts[target - 1], self._survey_pts[target]
        length = self._leg_m[target - 1]
        if length <= 0:
            return done
        t = float(np.clip(np.dot(pos_ne_m - a, (b - a) / length), 0.0, length))
        return done + t


def survey_entries(waypoints: Sequence[Waypoint], trigger_m: float) -> list[RouteEntry]:
    """The survey route: the camera on from the first waypoint, off at the last (QGC's
    ``CameraTriggerInTurnAround``)."""
    last = len(waypoints) - 1
    return [
        RouteEntry(w, "survey", 0.0 if i == last else (trigger_m if i == 0 else None), i)
        for i, w in enumerate(waypoints)
    ]


def confirmed(patch: PatchSummary, settings: InspectionSettings) -> bool:
    """The confirmation rule: seen in ``confirm_frames`` frames with a confident tile."""
    return (
        len(patch.strong_frames) >= settings.confirm_frames
        and patch.area_m2 >= settings.min_area_m2
    )


@dataclass
class Inspection:
    """One inspection pass: the patch that triggered it, and what the low pass saw."""

    number: int
    polygon_ne_m: Polygon
    centroid_ne_m: tuple[float, float]
    frames_at_confirmation: list[int]
    confidence: float
    confirmed_at_s: float  # vehicle time
    area_m2: float
    start_s: float | None = None  # vehicle time at the grid's first point
    end_s: float | None = None  # ... and its last
    low_frames: list[int] = field(default_factory=list)
    low_detections: list[TileDetection] = field(default_factory=list)
    _regions: dict[float, BaseGeometry] = field(default_factory=dict, repr=False)

    @property
    def flown(self) -> bool:
        return self.start_s is not None and self.end_s is not None

    @property
    def confirmed_low(self) -> bool:
        return bool(self.low_detections)

    @property
    def density_per_m2(self) -> float | None:
        """Insects per m² of positive-tile ground in the low pass (as ``Patch``)."""
        if not self.low_detections:
            return None
        d = [t.insects / max((t.gsd_m * 128) ** 2, 1e-9) for t in self.low_detections]
        return float(np.mean(d))

    def region(self, margin_m: float) -> BaseGeometry:
        cached = self._regions.get(margin_m)
        if cached is None:
            cached = self._regions[margin_m] = self.polygon_ne_m.buffer(margin_m)
        return cached


def already_inspected(
    patch: PatchSummary, inspections: Sequence[Inspection], margin_m: float
) -> bool:
    return any(patch.polygon_ne_m.intersects(i.region(margin_m)) for i in inspections)


def in_area(patch: PatchSummary, area_ne_m: BaseGeometry) -> bool:
    return bool(area_ne_m.contains(Point(patch.centroid_ne_m)))


def inspection_pass(
    polygon_ne_m: Polygon,
    resume: RouteEntry,
    yaw_rad: float,
    camera: Camera,
    settings: InspectionSettings,
    number: int,
    camera_back_m: float,
    ground_down_m: float = 0.0,
) -> list[RouteEntry]:
    """A small grid over ``polygon_ne_m`` at the inspection altitude, legs along ``yaw_rad``
    (the survey's heading: the footprint's width across the legs), then back up to
    ``resume`` at the survey altitude, the camera back at ``camera_back_m``."""
    across_m, along_m = camera.footprint_m(settings.alt_m)
    trigger = along_m * (1.0 - settings.front_overlap_pct / 100.0)
    u = np.array([math.cos(yaw_rad), math.sin(yaw_rad)])  # along the legs (N, E)
    v = np.array([-u[1], u[0]])
    region = polygon_ne_m.buffer(settings.margin_m)
    xy = np.asarray(region.exterior.coords)
    a, c = xy @ u, xy @ v
    a0, a1 = float(a.min()), float(a.max())
    if a1 - a0 < 2 * trigger:  # at least three frames along each leg
        mid = 0.5 * (a0 + a1)
        a0, a1 = mid - trigger, mid + trigger
    c0, c1 = float(c.min()), float(c.max())
    legs = min(settings.max_legs, max(1, math.ceil((c1 - c0) / (0.8 * across_m))))
    offsets = (
        [0.5 * (c0 + c1)]
        if legs == 1
        else list(np.linspace(c0 + across_m * 0.4, c1 - across_m * 0.4, legs))
    )
    down = ground_down_m - settings.alt_m
    points: list[tuple[float, float, float]] = []
    for k, off in enumerate(offsets):
        ends = (a0, a1) if k % 2 == 0 else (a1, a0)
        for s in ends:
            ne = s * u + off * v
            points.append((float(ne[0]), float(ne[1]), down))
    camera_back = camera_back_m
    entries = []
    for i, p in enumerate(points):
        last = i == len(points) - 1
        entries.append(
            RouteEntry(
                Waypoint(p, settings.speed_mps, 0.0, yaw_rad),
                "inspect",
                camera_back if last else trigger,
                inspection=number,
            )
        )
    back = resume.waypoint
    entries.append(
        RouteEntry(
            Waypoint(back.pos_ned_m, back.speed_mps, 0.0, back.yaw_rad),
            "return",
            camera_back,
            inspection=number,
        )
    )
    return entries


def inspection_trigger_m(camera: Camera, settings: InspectionSettings) -> float:
    return camera.footprint_m(settings.alt_m)[1] * (1.0 - settings.front_overlap_pct / 100.0)
