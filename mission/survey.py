"""Lawn-mower survey planning: camera-spaced transects over a polygon with no-fly holes.

The idea is QGroundControl's (``SurveyComplexItem::_rebuildTransectsPhase1Worker``):
parallel lines ``AdjustedFootprintSide`` apart across the area at the grid angle, clipped
to the polygon, each extended by the turnaround distance, flown back and forth, the camera
triggered every ``AdjustedFootprintFrontal`` metres (``CameraCalc::_recalcTriggerDistance``).
Where QGC keeps only the two outermost crossings of each line, this planner is correct for
concave polygons and holes:

- every line is cut into the intervals where it lies inside the area (even-odd scanline
  over all rings), widened to the area's extent over the line's strip of width ``spacing``
  (sampled on five sub-lines) so that slanted edges and vertex tips between two lines are
  still under a footprint, and cut where it would pass within ``nofly_margin_m`` of a hole;
- the intervals of consecutive lines that overlap one to one form cells (a boustrophedon
  decomposition); cells are flown in turn, each back and forth, the next cell chosen
  greedily as the nearest entry;
- a leg between transects that would cross a no-fly hole is replaced by the shortest path
  around it (a visibility graph over the holes' buffered vertices);
- the grid angle can be chosen automatically: the one minimising the estimated flight time
  (path length over speed plus a stop-and-go cost per turn), searched over 5° steps and the
  area's edge directions, then refined.

Angles are transect directions in degrees clockwise from north (QGC's grid angle); the local
plane is ``(north_m, east_m)`` (``mission.area.to_local``).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry

from flightstack.camera import DEFAULT_CAMERA, Camera
from flightstack.geodetic import DEFAULT_HOME, Home
from mission.area import SurveyArea, points_to_lonlat, to_local
from mission.plan import LATLON_SCALE, Plan, empty_document, parse_plan, simple_item_json
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem

#: Lowest altitude above ground the planner accepts: clear of trees and bush (acacia up to
#: ~8 m in the Horn of Africa's locust breeding areas), with margin.
MIN_SAFE_ALT_M = 10.0
#: The common regulatory ceiling for small drones (EASA open category, FAA part 107).
MAX_ALT_M = 120.0
#: QGC's upper bound for both overlaps (``CameraCalc.FactMetaData.json``).
MAX_OVERLAP_PCT = 85.0
#: PX4's default ``MPC_XY_VEL_MAX``.
MAX_SPEED_MPS = 12.0
#: QGC's hover-and-capture hold (``TransectStyleComplexItem::_hoverAndCaptureDelaySeconds``).
HOVER_CAPTURE_HOLD_S = 4.0
#: Horizontal acceleration assumed at each turn (PX4 ``MPC_ACC_HOR`` default 3 m/s²).
TURN_ACCEL_MPS2 = 3.0

_SUB_LINES = (-0.5, -0.25, 0.0, 0.25, 0.5)
_MIN_INTERVAL_M = 0.5


class SurveyError(ValueError):
    """Survey settings or an area that cannot be planned; the message names the problem."""


#: The longest survey planned, in km of transects (area / spacing). 2 000 km is about
#: 400 000 photos and 400 multicopter batteries, planned in ~5 s and 0.5 GB; larger areas
#: (most often a polygon with swapped or wrong-unit coordinates) would take minutes and
#: gigabytes, so they are refused, with their size, before any planning.
MAX_TRANSECTS_KM = 2000.0


class Entry(IntEnum):
    """QGC's ``SurveyComplexItem::EntryLocation``: the corner the survey starts from.

    Corners are in the grid's own frame: transects run left → right, and "bottom" is the
    first transect on the left-hand side of the transect direction.
    """

    TOP_LEFT = 0
    TOP_RIGHT = 1
    BOTTOM_LEFT = 2
    BOTTOM_RIGHT = 3


@dataclass(frozen=True)
class SurveySettings:
    """What a survey asks for. ``angle_deg=None`` chooses the angle; ``entry=None`` the
    corner nearest home."""

    camera: Camera = DEFAULT_CAMERA
    alt_m: float = 30.0
    speed_mps: float = 5.0
    front_overlap_pct: float = 70.0
    side_overlap_pct: float = 70.0
    angle_deg: float | None = None
    turnaround_m: float = 10.0
    entry: Entry | None = None
    hover_capture: bool = False
    trigger_in_turnaround: bool = True
    landscape: bool = True
    nofly_margin_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("alt_m", "speed_mps", "front_overlap_pct", "side_overlap_pct",
                     "turnaround_m", "nofly_margin_m"):  # fmt: skip
            value = getattr(self, name)
            if not math.isfinite(value):
                raise SurveyError(f"{name} must be a finite number, got {value!r}")
        if self.alt_m < MIN_SAFE_ALT_M:
            raise SurveyError(
                f"altitude {self.alt_m:g} m is below the safe minimum of {MIN_SAFE_ALT_M:g} m AGL"
            )
        if self.alt_m > MAX_ALT_M:
            raise SurveyError(f"altitude {self.alt_m:g} m is above the {MAX_ALT_M:g} m AGL limit")
        if not 0.0 < self.speed_mps <= MAX_SPEED_MPS:
            raise SurveyError(
                f"speed {self.speed_mps:g} m/s must be > 0 and at most {MAX_SPEED_MPS:g} m/s"
            )
        for name in ("front_overlap_pct", "side_overlap_pct"):
            value = getattr(self, name)
            if not 0.0 <= value <= MAX_OVERLAP_PCT:
                raise SurveyError(
                    f"{name.replace('_pct', '').replace('_', ' ')} {value:g} % must be within "
                    f"0..{MAX_OVERLAP_PCT:g} % (QGC's maximum)"
                )
        if self.turnaround_m < 0.0:
            raise SurveyError(f"turnaround distance {self.turnaround_m:g} m must be >= 0")
        if self.nofly_margin_m < 0.0:
            raise SurveyError(f"no-fly margin {self.nofly_margin_m:g} m must be >= 0")
        if self.angle_deg is not None and not math.isfinite(self.angle_deg):
            raise SurveyError(f"grid angle must be finite, got {self.angle_deg!r}")


def altitude_for_gsd(camera: Camera, gsd_cm: float) -> float:
    """The altitude (m AGL) at which ``camera`` resolves ``gsd_cm`` per pixel."""
    if not (math.isfinite(gsd_cm) and gsd_cm > 0.0):
        raise SurveyError(f"GSD {gsd_cm!r} cm/px must be a positive number")
    return camera.distance_for_gsd_m(gsd_cm / 100.0)


@dataclass(frozen=True)
class CameraCalc:
    """QGC's ``CameraCalc`` figures for a survey (metres)."""

    gsd_m: float
    footprint_side_m: float
    footprint_front_m: float
    spacing_m: float
    trigger_m: float


def camera_calc(settings: SurveySettings) -> CameraCalc:
    """GSD, footprints, transect spacing and trigger distance (``_recalcTriggerDistance``)."""
    across, along = settings.camera.footprint_m(settings.alt_m)
    if not settings.landscape:
        across, along = along, across
    spacing = across * (100.0 - settings.side_overlap_pct) / 100.0
    trigger = along * (100.0 - settings.front_overlap_pct) / 100.0
    return CameraCalc(settings.camera.gsd_m(settings.alt_m), across, along, spacing, trigger)


@dataclass(frozen=True)
class SurveyPath:
    """The planned flight in the local ``(north_m, east_m)`` plane.

    ``waypoints_ne_m`` is every waypoint in order; ``transects`` the ``(i, i + 1)`` waypoint
    index pairs of the camera legs (inside the area; the turnarounds are the legs before
    and after).
    """

    waypoints_ne_m: np.ndarray
    transects: tuple[tuple[int, int], ...]
    angle_deg: float
    entry: Entry
    cells: int
    turns: int = field(default=0)

    @property
    def length_m(self) -> float:
        return path_length_m(self.waypoints_ne_m)


def path_length_m(points: np.ndarray) -> float:
    if len(points) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


# -- intervals on scanlines ------------------------------------------------------------------


def _rings(geometry: BaseGeometry) -> list[np.ndarray]:
    polys = [geometry] if isinstance(geometry, Polygon) else list(getattr(geometry, "geoms", []))
    out = []
    for p in polys:
        if not isinstance(p, Polygon) or p.is_empty:
            continue
        out.append(np.asarray(p.exterior.coords))
        out.extend(np.asarray(r.coords) for r in p.interiors)
    return out


def _edges(rings: Sequence[np.ndarray]) -> np.ndarray:
    if not rings:
        return np.zeros((0, 4))
    return np.vstack([np.column_stack([r[:-1], r[1:]]) for r in rings])


def _scan(edges: np.ndarray, ys: np.ndarray) -> list[list[tuple[float, float]]]:
    """Even-odd inside intervals ``(k, 2)`` of each horizontal line ``y = ys[m]``."""
    if len(edges) == 0:
        return [[] for _ in ys]
    x1, y1, x2, y2 = edges.T
    y = ys[:, None]
    cross = (y1 <= y) != (y2 <= y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    x = np.where(cross, x, np.inf)
    x.sort(axis=1)
    counts = cross.sum(axis=1)
    rows = x.tolist()
    return [
        list(zip(row[0:c:2], row[1:c:2], strict=True))
        for row, c in zip(rows, counts.tolist(), strict=True)
    ]


def _union(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            if b > out[-1][1]:
                out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def _subtract(
    intervals: list[tuple[float, float]], cuts: list[tuple[float, float]]
) -> list[tuple[float, float]]:
    out = []
    for a, b in intervals:
        pieces = [(a, b)]
        for c, d in cuts:
            nxt = []
            for p, q in pieces:
                if d <= p or c >= q:
                    nxt.append((p, q))
                    continue
                if c > p:
                    nxt.append((p, c))
                if d < q:
                    nxt.append((d, q))
            pieces = nxt
        out.extend(pieces)
    return [(a, b) for a, b in out if b - a >= _MIN_INTERVAL_M]


@dataclass
class _Run:
    """One transect on line ``k``: the core (over the area) and the turnaround extension."""

    k: int
    y: float
    a: float
    b: float
    ext_a: float
    ext_b: float


def _rotation(angle_deg: float) -> np.ndarray:
    """Rows: the transect direction and its left normal, in ``(north, east)``."""
    psi = math.radians(angle_deg)
    return np.array([[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])


@dataclass(frozen=True)
class _Prepared:
    area: Polygon | MultiPolygon
    nofly: BaseGeometry  # holes buffered by the margin (for cuts and detour nodes)
    nofly_core: BaseGeometry  # holes buffered by half the margin (for crossing tests)
    area_rings: tuple[np.ndarray, ...]
    nofly_rings: tuple[np.ndarray, ...]


def _prepare(area: Polygon | MultiPolygon, margin_m: float) -> _Prepared:
    polys = [area] if isinstance(area, Polygon) else list(area.geoms)
    holes = [Polygon(r) for p in polys for r in p.interiors]
    if holes:
        raw = shapely.union_all(holes)
        nofly = raw.buffer(margin_m, quad_segs=4) if margin_m > 0 else raw
        core = raw.buffer(margin_m / 2.0, quad_segs=4) if margin_m > 0 else raw
        nofly = shapely.simplify(nofly, 0.05)
    else:
        nofly = core = Polygon()
    shapely.prepare(core)
    return _Prepared(area, nofly, core, tuple(_rings(area)), tuple(_rings(nofly)))


def _runs(prep: _Prepared, angle_deg: float, spacing: float, turnaround: float) -> list[_Run]:
    rot = _rotation(angle_deg)
    area_rings = [r @ rot.T for r in prep.area_rings]
    edges = _edges(area_rings)
    nofly_edges = _edges([r @ rot.T for r in prep.nofly_rings])
    ymin = min(float(r[:, 1].min()) for r in area_rings)
    ymax = max(float(r[:, 1].max()) for r in area_rings)
    width = ymax - ymin
    n = max(1, math.ceil(width / spacing - 1e-9))
    y0 = ymin + (width - (n - 1) * spacing) / 2.0
    ys = y0 + spacing * np.arange(n)
    eps = 1e-6 * max(width, 1.0)
    subs = np.clip(ys[:, None] + spacing * np.array(_SUB_LINES)[None, :], ymin + eps, ymax - eps)
    sub_iv = _scan(edges, subs.ravel())
    cut_iv = _scan(nofly_edges, ys)
    runs: list[_Run] = []
    per = len(_SUB_LINES)
    for k in range(n):
        merged = _union([iv for m in range(k * per, (k + 1) * per) for iv in sub_iv[m]])
        cuts = cut_iv[k]
        pieces = _subtract(merged, cuts)
        # Join pieces whose gap is open (no hole) and shorter than two turnarounds.
        joined: list[tuple[float, float]] = []
        for a, b in pieces:
            if joined:
                pa, pb = joined[-1]
                blocked = any(c < a and d > pb for c, d in cuts)
                if not blocked and a - pb <= 2.0 * turnaround:
                    joined[-1] = (pa, b)
                    continue
            joined.append((a, b))
        for i, (a, b) in enumerate(joined):
            lo = a - turnaround
            hi = b + turnaround
            for c, d in cuts:
                if d <= a + 1e-9:
                    lo = max(lo, d)
                if c >= b - 1e-9:
                    hi = min(hi, c)
            if i > 0:
                lo = max(lo, (joined[i - 1][1] + a) / 2.0)
            if i + 1 < len(joined):
                hi = min(hi, (b + joined[i + 1][0]) / 2.0)
            runs.append(_Run(k, float(ys[k]), a, b, min(lo, a), max(hi, b)))
    return runs


def _cells(runs: list[_Run]) -> list[list[_Run]]:
    """Chains of runs on consecutive lines that overlap one to one."""
    by_line: dict[int, list[int]] = {}
    for i, r in enumerate(runs):
        by_line.setdefault(r.k, []).append(i)
    up: dict[int, list[int]] = {i: [] for i in range(len(runs))}
    down: dict[int, list[int]] = {i: [] for i in range(len(runs))}
    for k, members in by_line.items():
        for i in members:
            for j in by_line.get(k + 1, []):
                if min(runs[i].b, runs[j].b) > max(runs[i].a, runs[j].a):
                    up[i].append(j)
                    down[j].append(i)
    nxt = {i: up[i][0] for i in up if len(up[i]) == 1 and len(down[up[i][0]]) == 1}
    has_prev = set(nxt.values())
    cells = []
    for i in range(len(runs)):
        if i in has_prev:
            continue
        chain = [i]
        while chain[-1] in nxt:
            chain.append(nxt[chain[-1]])
        cells.append([runs[c] for c in chain])
    return cells


def _cell_points(cell: list[_Run], reverse_k: bool, start_b: bool) -> list[tuple[float, float]]:
    """Rotated-frame points of a cell flown back and forth: ext, a, b, ext per run."""
    pts: list[tuple[float, float]] = []
    order = cell[::-1] if reverse_k else cell
    forward = not start_b
    for r in order:
        seq = [(r.ext_a, r.y), (r.a, r.y), (r.b, r.y), (r.ext_b, r.y)]
        pts.extend(seq if forward else seq[::-1])
        forward = not forward
    return pts


def _route(
    cells: list[list[_Run]], start_xy: np.ndarray | None, entry: Entry | None
) -> tuple[list[tuple[float, float]], Entry]:
    """Greedy cell order; returns rotated-frame points (4 per run) and the entry used."""
    remaining = list(range(len(cells)))
    modes = [(rk, sb) for rk in (False, True) for sb in (False, True)]

    def ends(c: int, mode: tuple[bool, bool]) -> tuple[np.ndarray, np.ndarray]:
        cell = cells[c]
        reverse_k, start_b = mode
        first, last = (cell[-1], cell[0]) if reverse_k else (cell[0], cell[-1])
        last_forward = (not start_b) == (len(cell) % 2 == 1)
        p0 = (first.ext_b if start_b else first.ext_a, first.y)
        p1 = (last.ext_b if last_forward else last.ext_a, last.y)
        return np.array(p0), np.array(p1)

    if entry is not None:
        top = entry in (Entry.TOP_LEFT, Entry.TOP_RIGHT)
        right = entry in (Entry.TOP_RIGHT, Entry.BOTTOM_RIGHT)
        k_key = [(-max(r.k for r in cells[c]) if top else min(r.k for r in cells[c])) for c in
                 remaining]  # fmt: skip
        best_k = min(k_key)
        candidates = [c for c, kk in zip(remaining, k_key, strict=True) if kk == best_k]

        def corner(c: int) -> float:
            run = cells[c][-1] if top else cells[c][0]
            return run.ext_b if right else -run.ext_a

        first = max(candidates, key=corner)
        first_mode = (top, right)
        used = entry
    else:
        origin = np.zeros(2) if start_xy is None else start_xy
        first, first_mode = min(
            ((c, m) for c in remaining for m in modes),
            key=lambda cm: float(np.linalg.norm(ends(*cm)[0] - origin)),
        )
        used = Entry(
            (0 if first_mode[0] else 2) + (1 if first_mode[1] else 0)
        )  # top when flown from the highest line down
    points = _cell_points(cells[first], *first_mode)
    remaining.remove(first)
    while remaining:
        here = np.array(points[-1])
        c, mode = min(
            ((c, m) for c in remaining for m in modes),
            key=lambda cm: float(np.linalg.norm(ends(*cm)[0] - here)),
        )
        points.extend(_cell_points(cells[c], *mode))
        remaining.remove(c)
    return points, used


def _dedupe(points: np.ndarray, flags: list[bool]) -> tuple[np.ndarray, list[bool]]:
    """Drop zero-length legs (zero turnaround), keeping which legs are camera legs."""
    moving = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6
    kept = np.concatenate([[True], moving])
    return points[kept], [f for f, m in zip(flags, moving.tolist(), strict=True) if m]


def _layout(
    prep: _Prepared,
    angle_deg: float,
    calc: CameraCalc,
    settings: SurveySettings,
    start_ne: np.ndarray | None,
) -> tuple[np.ndarray, list[bool], Entry, int]:
    runs = _runs(prep, angle_deg, calc.spacing_m, settings.turnaround_m)
    if not runs or max(r.b - r.a for r in runs) < calc.trigger_m:
        raise SurveyError(
            f"the area is too small for one transect: no line across it is longer than the "
            f"trigger distance {calc.trigger_m:.2f} m"
        )
    cells = _cells(runs)
    rot = _rotation(angle_deg)
    start_xy = None if start_ne is None else rot @ start_ne
    pts, used = _route(cells, start_xy, settings.entry)
    ne = np.array(pts) @ rot  # rotated frame back to (north, east)
    camera = [(i % 4) == 1 for i in range(len(pts) - 1)]  # a → b of each run
    ne, camera = _dedupe(ne, camera)
    return ne, camera, used, len(cells)


def _turns(points: np.ndarray) -> int:
    if len(points) < 3:
        return 0
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return int((np.einsum("ij,ij->i", d[:-1], d[1:]) < math.cos(math.radians(20.0))).sum())


def _cost_s(points: np.ndarray, speed_mps: float) -> float:
    """Estimated time: the path at ``speed`` plus a stop-and-go ``v / a`` per turn."""
    return path_length_m(points) / speed_mps + _turns(points) * speed_mps / TURN_ACCEL_MPS2


def _avoid_nofly(prep: _Prepared, points: np.ndarray, camera: list[bool]) -> tuple[
    np.ndarray, list[bool]
]:  # fmt: skip
    """Reroute every non-camera leg that crosses a no-fly hole around it."""
    if prep.nofly_core.is_empty:
        return points, camera
    graph = _VisibilityGraph(prep)
    out = [points[0]]
    flags: list[bool] = []
    for i, flag in enumerate(camera):
        a, b = points[i], points[i + 1]
        if not flag and prep.nofly_core.intersects(LineString([a, b])):
            via = graph.path(a, b)
            for p in via[1:-1]:
                out.append(p)
                flags.append(False)
        out.append(b)
        flags.append(flag)
    return np.array(out), flags


class _VisibilityGraph:
    """Shortest paths around the no-fly holes through their buffered vertices."""

    def __init__(self, prep: _Prepared) -> None:
        self.core = prep.nofly_core
        polys = (
            [prep.nofly] if isinstance(prep.nofly, Polygon) else list(prep.nofly.geoms)  # type: ignore[attr-defined]
        )
        nodes = [np.asarray(p.exterior.coords)[:-1] for p in polys]
        self.nodes = np.vstack(nodes) if nodes else np.zeros((0, 2))
        n = len(self.nodes)
        self.adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
        for i in range(n):
            for j in range(i + 1, n):
                if self._visible(self.nodes[i], self.nodes[j]):
                    d = float(np.hypot(*(self.nodes[i] - self.nodes[j])))
                    self.adj[i].append((j, d))
                    self.adj[j].append((i, d))

    def _visible(self, a: np.ndarray, b: np.ndarray) -> bool:
        return not self.core.intersects(LineString([a, b]))

    def path(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        n = len(self.nodes)
        src, dst = n, n + 1
        extra: dict[int, list[tuple[int, float]]] = {src: [], dst: []}
        for i in range(n):
            for end, key in ((a, src), (b, dst)):
                if self._visible(end, self.nodes[i]):
                    extra[key].append((i, float(np.hypot(*(end - self.nodes[i])))))
        dist = {src: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, src)]
        targets = {i: d for i, d in extra[dst]}
        best_end = (math.inf, -1)
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist.get(u, math.inf) or d >= best_end[0]:
                continue
            if u in targets and d + targets[u] < best_end[0]:
                best_end = (d + targets[u], u)
            edges = extra[src] if u == src else self.adj[u]
            for v, w in edges:
                nd = d + w
                if nd < dist.get(v, math.inf):
                    dist[v] = nd
                    prev[v] = u
                    heapq.heappush(heap, (nd, v))
        if best_end[1] < 0:
            return [a, b]  # no way round (should not happen): keep the straight leg
        chain = [best_end[1]]
        while chain[-1] in prev and prev[chain[-1]] != src:
            chain.append(prev[chain[-1]])
        return [a, *[self.nodes[i] for i in reversed(chain)], b]


# -- the planner -----------------------------------------------------------------------------


def _candidate_angles(area: Polygon | MultiPolygon) -> list[float]:
    angles = {float(a) for a in range(0, 180, 5)}
    hull = np.asarray(area.convex_hull.exterior.coords)
    d = np.diff(hull, axis=0)
    for dn, de in d:
        if math.hypot(dn, de) > 1e-6:
            angles.add(round(math.degrees(math.atan2(de, dn)) % 180.0, 6))
    return sorted(angles)


def plan_path(
    area_ne: Polygon | MultiPolygon,
    settings: SurveySettings,
    start_ne: np.ndarray | None = None,
) -> SurveyPath:
    """Plan the survey of ``area_ne`` (local ``(north_m, east_m)``) from ``start_ne``.

    Raises ``SurveyError`` if the area is too small for one transect.
    """
    if area_ne.is_empty or area_ne.area <= 0.0:
        raise SurveyError("the survey area is empty")
    calc = camera_calc(settings)
    if calc.spacing_m <= 0.0 or calc.trigger_m <= 0.0:
        raise SurveyError("the overlaps leave no transect spacing or trigger distance")
    transects_km = area_ne.area / calc.spacing_m / 1000.0
    if transects_km > MAX_TRANSECTS_KM:
        raise SurveyError(
            f"the area ({area_ne.area / 1e6:,.1f} km²) needs about {transects_km:,.0f} km of "
            f"transects {calc.spacing_m:.1f} m apart, more than the {MAX_TRANSECTS_KM:,.0f} km "
            "one plan takes: split it, or check the polygon's coordinates (lon, lat degrees)"
        )
    prep = _prepare(area_ne, settings.nofly_margin_m)
    start = None if start_ne is None else np.asarray(start_ne, dtype=float)

    def cost(angle: float) -> float:
        pts, _, _, _ = _layout(prep, angle, calc, settings, start)
        return _cost_s(pts, settings.speed_mps)

    if settings.angle_deg is None:
        scored = [(cost(a), a) for a in _candidate_angles(area_ne)]
        best_cost, best = min(scored)
        for step in (1.0, 0.25):
            for a in (best - 2 * step, best - step, best + step, best + 2 * step):
                c = cost(a % 180.0)
                if c < best_cost:
                    best_cost, best = c, a % 180.0
        angle = best
    else:
        angle = settings.angle_deg % 180.0
    pts, camera, entry, cells = _layout(prep, angle, calc, settings, start)
    pts, camera = _avoid_nofly(prep, pts, camera)
    transects = tuple((i, i + 1) for i, f in enumerate(camera) if f)
    return SurveyPath(pts, transects, float(angle), entry, cells, _turns(pts))


def shot_offsets(
    path: SurveyPath, settings: SurveySettings, calc: CameraCalc | None = None
) -> list[tuple[int, np.ndarray]]:
    """Where the camera fires: ``(leg, offsets_m)`` for each leg ``i → i + 1`` with photos.

    ``DO_SET_CAM_TRIGG_DIST`` (param3 = 1) shoots once when triggering starts, then, as
    PX4's ``camera_trigger`` distance mode, whenever the vehicle is a trigger distance (in a
    straight line) from the last shot: over the whole survey with ``trigger_in_turnaround``,
    else along each transect. Hover-and-capture shoots at ``hover_capture_offsets``.
    """
    calc = calc or camera_calc(settings)
    pts = path.waypoints_ne_m
    out: list[tuple[int, np.ndarray]] = []
    if settings.hover_capture:
        for i, _ in path.transects:
            length = float(np.hypot(*(pts[i + 1] - pts[i])))
            out.append((i, hover_capture_offsets(length, calc.trigger_m)))
        return out
    ranges = [(0, len(pts) - 1)] if settings.trigger_in_turnaround else list(path.transects)
    d = calc.trigger_m
    for first, last in ranges:
        last_shot = pts[first]
        out.append((first, np.zeros(1)))  # param3 = 1: one shot where triggering starts
        for i in range(first, last):
            a, b = pts[i], pts[i + 1]
            length = float(np.hypot(*(b - a)))
            u = (b - a) / length
            w = a - last_shot
            # PX4 camera_trigger (distance mode) shoots when the vehicle is d from the last
            # shot in a straight line: the first t with |w + t u| = d, then every d.
            wu = float(w @ u)
            t0 = -wu + math.sqrt(max(wu * wu - float(w @ w) + d * d, 0.0))
            if i == first:
                t0 = d
            if t0 > length + 1e-9:
                continue
            offsets = t0 + d * np.arange(math.floor((length - t0) / d + 1e-9) + 1)
            out.append((i, offsets))
            last_shot = a + offsets[-1] * u
    return out


def hover_capture_offsets(length_m: float, trigger_m: float) -> np.ndarray:
    """Capture points along a transect of ``length_m``: both ends, at most ``trigger_m`` apart."""
    n = max(2, math.ceil(length_m / trigger_m - 1e-9) + 1)
    return np.linspace(0.0, length_m, n)


# -- mission items and the .plan document ------------------------------------------------------


@dataclass(frozen=True)
class SurveyPlan:
    """A planned survey: the local path, its origin and home, and the ``.plan`` ``Plan``."""

    area: SurveyArea
    settings: SurveySettings
    home: Home
    path: SurveyPath
    home_ne_m: np.ndarray
    plan: Plan

    @property
    def origin(self) -> tuple[float, float]:
        return self.area.origin


def _item(
    command: int, frame: int, params: Sequence[float], lat: float = 0.0, lon: float = 0.0,
    z: float = 0.0,
) -> MissionItem:  # fmt: skip
    p = list(params) + [0.0] * (4 - len(params))
    if frame == mi.FRAME_MISSION:
        x, y = int(lat), int(lon)
    else:
        x, y = round(lat * LATLON_SCALE), round(lon * LATLON_SCALE)
    return MissionItem(0, frame, command, 0, 1, p[0], p[1], p[2], p[3], x, y, z)


def survey_items(
    path: SurveyPath, settings: SurveySettings, origin: tuple[float, float]
) -> list[MissionItem]:
    """The survey's own items, as QGC's ``TransectStyleComplexItem`` emits them."""
    calc = camera_calc(settings)
    lonlat = points_to_lonlat(path.waypoints_ne_m, origin)
    alt = settings.alt_m
    rel = mi.FRAME_GLOBAL_RELATIVE_ALT

    def wp(lon: float, lat: float, hold_s: float = 0.0) -> MissionItem:
        return _item(mi.NAV_WAYPOINT, rel, [hold_s, 0.0, 0.0, math.nan], lat, lon, alt)

    def trigger(distance_m: float) -> MissionItem:
        return _item(mi.DO_SET_CAM_TRIGG_DIST, mi.FRAME_MISSION, [distance_m, 0.0, 1.0, 0.0])

    items: list[MissionItem] = []
    starts = {i for i, _ in path.transects}
    ends = {j for _, j in path.transects}
    if settings.hover_capture:
        pts = path.waypoints_ne_m
        for i, (lon, lat) in enumerate(lonlat):
            if i in starts:
                a, b = pts[i], pts[i + 1]
                length = float(np.hypot(*(b - a)))
                offsets = hover_capture_offsets(length, calc.trigger_m)
                shots = points_to_lonlat(a + offsets[:, None] * (b - a) / length, origin)
                for slon, slat in shots:
                    items.append(wp(slon, slat, HOVER_CAPTURE_HOLD_S))
                    items.append(
                        _item(mi.IMAGE_START_CAPTURE, mi.FRAME_MISSION, [0.0, 0.0, 1.0, 0.0])
                    )
            elif i in ends:
                continue  # the last capture point is the transect's end
            else:
                items.append(wp(lon, lat))
        return items
    for i, (lon, lat) in enumerate(lonlat):
        items.append(wp(lon, lat))
        if settings.trigger_in_turnaround:
            if i == 0:
                items.append(trigger(calc.trigger_m))
        elif i in starts:
            items.append(trigger(calc.trigger_m))
        elif i in ends:
            items.append(trigger(0.0))
    if settings.trigger_in_turnaround:
        items.append(trigger(0.0))
    return items


def _latlon_ring(ring: np.ndarray) -> list[list[float]]:
    return [[round(float(lat), 8), round(float(lon), 8)] for lon, lat in ring[:-1]]


def survey_document(
    area: SurveyArea,
    settings: SurveySettings,
    home: Home,
    path: SurveyPath,
    cruise_speed_mps: float = 15.0,
) -> dict[str, Any]:
    """The ``.plan`` JSON: take-off, speed, the survey ComplexItem, return to launch.

    The ComplexItem carries QGC's survey v5 / TransectStyleComplexItem v2 / CameraCalc v1
    fields (``SurveyComplexItem::_saveWorker``, ``TransectStyleComplexItem::_save``,
    ``CameraCalc::save``) with the flattened ``Items``. QGC's survey polygon has no holes: it
    gets the largest part's outer ring, and every hole becomes a geofence exclusion polygon.
    """
    calc = camera_calc(settings)
    doc = empty_document(
        (home.lat_deg, home.lon_deg, home.alt_m), cruise_speed_mps, settings.speed_mps
    )
    rel = mi.FRAME_GLOBAL_RELATIVE_ALT
    takeoff = _item(
        mi.NAV_TAKEOFF, rel, [0.0, 0.0, 0.0, math.nan], home.lat_deg, home.lon_deg, settings.alt_m
    )
    speed = _item(mi.DO_CHANGE_SPEED, mi.FRAME_MISSION, [1.0, settings.speed_mps, -1.0, 0.0])
    rtl = _item(mi.NAV_RETURN_TO_LAUNCH, mi.FRAME_MISSION, [0.0, 0.0, 0.0, 0.0])
    sub = survey_items(path, settings, area.origin)
    lonlat = points_to_lonlat(path.waypoints_ne_m, area.origin)
    polys = [area.geometry] if isinstance(area.geometry, Polygon) else list(area.geometry.geoms)
    largest = max(polys, key=lambda p: p.area)
    shots = sum(len(offsets) for _, offsets in shot_offsets(path, settings, calc))
    complex_item = {
        "TransectStyleComplexItem": {
            "CameraCalc": {
                "AdjustedFootprintFrontal": calc.trigger_m,
                "AdjustedFootprintSide": calc.spacing_m,
                "CameraName": "Custom Camera",
                "DistanceToSurface": settings.alt_m,
                "DistanceToSurfaceRelative": True,
                "FixedOrientation": False,
                "FocalLength": settings.camera.focal_length_mm,
                "FrontalOverlap": settings.front_overlap_pct,
                "ImageDensity": calc.gsd_m * 100.0,
                "ImageHeight": settings.camera.image_height_px,
                "ImageWidth": settings.camera.image_width_px,
                "Landscape": settings.landscape,
                "MinTriggerInterval": 0,
                "SensorHeight": settings.camera.sensor_height_mm,
                "SensorWidth": settings.camera.sensor_width_mm,
                "SideOverlap": settings.side_overlap_pct,
                "ValueSetIsDistance": True,
                "version": 1,
            },
            "CameraShots": shots,
            "CameraTriggerInTurnAround": settings.trigger_in_turnaround,
            "HoverAndCapture": settings.hover_capture,
            "Items": [simple_item_json(item, n + 3, top_level=False) for n, item in enumerate(sub)],
            "Refly90Degrees": False,
            "TurnAroundDistance": settings.turnaround_m,
            "VisualTransectPoints": [
                [round(float(lat), 8), round(float(lon), 8)] for lon, lat in lonlat
            ],
            "version": 2,
        },
        "angle": round(path.angle_deg, 6),
        "complexItemType": "survey",
        "entryLocation": int(path.entry),
        "flyAlternateTransects": False,
        "polygon": _latlon_ring(np.asarray(largest.exterior.coords)),
        "splitConcavePolygons": True,
        "type": "ComplexItem",
        "version": 5,
    }
    doc["mission"]["items"] = [
        simple_item_json(takeoff, 1),
        simple_item_json(speed, 2),
        complex_item,
        simple_item_json(rtl, len(sub) + 3),
    ]
    doc["geoFence"]["polygons"] = [
        {"inclusion": False, "polygon": _latlon_ring(np.asarray(r.coords)), "version": 1}
        for p in polys
        for r in p.interiors
    ]
    return doc


def plan_survey(
    area: SurveyArea, settings: SurveySettings, home: Home = DEFAULT_HOME
) -> SurveyPlan:
    """Plan ``area`` from ``home``: the path, its mission items and the ``.plan`` document."""
    local = area.local()
    home_ne = to_local(Point(home.lon_deg, home.lat_deg), area.origin)
    home_ne_m = np.array(home_ne.coords[0])
    path = plan_path(local, settings, home_ne_m)
    doc = survey_document(area, settings, home, path)
    plan = parse_plan(doc, source="<survey>")
    return SurveyPlan(area, settings, home, path, home_ne_m, plan)
