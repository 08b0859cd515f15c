"""A planned mission for GIS tools: GeoJSON (RFC 7946) and KML.

GeoJSON: a FeatureCollection in WGS-84 with ``[lon, lat(, alt)]`` positions rounded to
7 decimals (~1 cm), exterior rings counter-clockwise and holes clockwise (RFC 7946 §3.1.6).
Features carry ``kind``: ``area`` (the survey polygon, holes are no-fly zones), ``path``
(the flown line, altitude above home), ``footprint`` (one per photo, with its index).
KML 2.2: the same as Placemarks (path ``relativeToGround``), footprints in a Folder.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any
from xml.sax.saxutils import escape

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from flightstack.files import write_atomically
from mission.area import points_to_lonlat, to_lonlat
from mission.coverage import footprint_polygons, photos
from mission.plan import Plan
from mission.survey import SurveyPlan, camera_calc
from sitl.vehicle import mission_items as mi


class ExportError(ValueError):
    """An export file that cannot be written."""


@dataclass(frozen=True)
class MissionGeometry:
    """What is exported: all lon/lat degrees; ``path_lonlatalt`` altitudes above home."""

    name: str
    path_lonlatalt: np.ndarray
    area: Polygon | MultiPolygon | None = None
    footprints: Sequence[Polygon] = field(default_factory=tuple)
    properties: dict[str, Any] = field(default_factory=dict)


def _r(v: float) -> float:
    return round(float(v), 7)


def _ring(coords: Any) -> list[list[float]]:
    return [[_r(x), _r(y)] for x, y in np.asarray(coords)[:, :2]]


def _polygon_coords(p: Polygon) -> list[list[list[float]]]:
    p = orient(p, sign=1.0)
    return [_ring(p.exterior.coords), *[_ring(r.coords) for r in p.interiors]]


def to_geojson(m: MissionGeometry) -> dict[str, Any]:
    features: list[dict[str, Any]] = []
    if m.area is not None:
        polys = [m.area] if isinstance(m.area, Polygon) else list(m.area.geoms)
        geometry: dict[str, Any] = (
            {"type": "Polygon", "coordinates": _polygon_coords(polys[0])}
            if len(polys) == 1
            else {"type": "MultiPolygon", "coordinates": [_polygon_coords(p) for p in polys]}
        )
        features.append(
            {
                "type": "Feature",
                "properties": {"kind": "area", "name": m.name},
                "geometry": geometry,
            }
        )
    path = [[_r(lon), _r(lat), round(float(alt), 2)] for lon, lat, alt in m.path_lonlatalt]
    features.append(
        {
            "type": "Feature",
            "properties": {"kind": "path", "name": m.name, **m.properties},
            "geometry": {"type": "LineString", "coordinates": path},
        }
    )
    for i, fp in enumerate(m.footprints):
        features.append(
            {
                "type": "Feature",
                "properties": {"kind": "footprint", "index": i},
                "geometry": {"type": "Polygon", "coordinates": _polygon_coords(fp)},
            }
        )
    return {"type": "FeatureCollection", "features": features}


def _kml_coords(coords: Any, alt: float | None = None) -> str:
    arr = np.asarray(coords)
    if alt is None and arr.shape[1] >= 3:
        return " ".join(f"{_r(x)},{_r(y)},{round(float(z), 2)}" for x, y, z in arr[:, :3])
    return " ".join(f"{_r(x)},{_r(y)},{alt or 0}" for x, y in arr[:, :2])


def _kml_polygon(p: Polygon) -> str:
    p = orient(p, sign=1.0)
    inner = "".join(
        f"<innerBoundaryIs><LinearRing><coordinates>{_kml_coords(r.coords)}</coordinates>"
        "</LinearRing></innerBoundaryIs>"
        for r in p.interiors
    )
    return (
        "<Polygon><outerBoundaryIs><LinearRing><coordinates>"
        f"{_kml_coords(p.exterior.coords)}</coordinates></LinearRing></outerBoundaryIs>"
        f"{inner}</Polygon>"
    )


def to_kml(m: MissionGeometry) -> str:
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>',
        f"<name>{escape(m.name)}</name>",
        '<Style id="area"><LineStyle><color>ff00a5ff</color><width>2</width></LineStyle>'
        "<PolyStyle><color>3300a5ff</color></PolyStyle></Style>",
        '<Style id="path"><LineStyle><color>ff0000ff</color><width>2</width></LineStyle></Style>',
        '<Style id="footprint"><LineStyle><color>80ffffff</color></LineStyle>'
        "<PolyStyle><fill>0</fill></PolyStyle></Style>",
    ]
    if m.area is not None:
        polys = [m.area] if isinstance(m.area, Polygon) else list(m.area.geoms)
        body = "".join(_kml_polygon(p) for p in polys)
        if len(polys) > 1:
            body = f"<MultiGeometry>{body}</MultiGeometry>"
        parts.append(
            f"<Placemark><name>survey area</name><styleUrl>#area</styleUrl>{body}</Placemark>"
        )
    parts.append(
        "<Placemark><name>flight path</name><styleUrl>#path</styleUrl><LineString>"
        "<altitudeMode>relativeToGround</altitudeMode><coordinates>"
        f"{_kml_coords(m.path_lonlatalt)}</coordinates></LineString></Placemark>"
    )
    if m.footprints:
        parts.append("<Folder><name>photo footprints</name>")
        parts.extend(
            f"<Placemark><name>{i}</name><styleUrl>#footprint</styleUrl>{_kml_polygon(fp)}"
            "</Placemark>"
            for i, fp in enumerate(m.footprints)
        )
        parts.append("</Folder>")
    parts.append("</Document></kml>")
    return "\n".join(parts) + "\n"


def from_survey(survey: SurveyPlan, with_footprints: bool = True) -> MissionGeometry:
    """A planned survey: its area, the flight from home and back, each photo's footprint."""
    origin = survey.origin
    home = np.array([[survey.home.lon_deg, survey.home.lat_deg, 0.0]])
    pts = to_lonlat(_line(survey.path.waypoints_ne_m), origin)
    lonlat = np.asarray(pts.coords)
    body = np.column_stack([lonlat, np.full(len(lonlat), survey.settings.alt_m)])
    path = np.vstack([home, body, home])
    footprints: list[Polygon] = []
    if with_footprints:
        shots = photos(survey.path, survey.settings)
        local = footprint_polygons(shots, camera_calc(survey.settings))
        if local:
            corners = np.array([np.asarray(fp.exterior.coords) for fp in local])
            flat = points_to_lonlat(corners.reshape(-1, 2), origin).reshape(corners.shape)
            footprints = list(shapely.polygons(flat))
    props = {"alt_m": survey.settings.alt_m, "angle_deg": survey.path.angle_deg}
    return MissionGeometry("locust survey", path, survey.area.geometry, footprints, props)


def from_plan(plan: Plan, name: str = "mission") -> MissionGeometry:
    """The positions of a mission's items that have one (home first and, after RTL, last)."""
    lat0, lon0, _ = plan.planned_home
    rows = [[lon0, lat0, 0.0]]
    for item in plan.items:
        if item.frame in mi.GLOBAL_FRAMES and (item.x, item.y) != (0, 0):
            rows.append([item.lon_deg, item.lat_deg, item.z])
        elif item.command == mi.NAV_RETURN_TO_LAUNCH:
            rows.append([lon0, lat0, rows[-1][2]])
    return MissionGeometry(name, np.array(rows, dtype=float))


def _line(points: np.ndarray) -> LineString:
    return LineString(points) if len(points) > 1 else LineString([points[0], points[0]])


def _write(path: str | os.PathLike[str], text: str) -> None:
    try:
        write_atomically(path, text)
    except OSError as exc:
        raise ExportError(f"{path}: cannot write: {exc}") from exc


def write_geojson(m: MissionGeometry, path: str | os.PathLike[str]) -> None:
    _write(path, json.dumps(to_geojson(m), separators=(",", ":")) + "\n")


def write_kml(m: MissionGeometry, path: str | os.PathLike[str]) -> None:
    _write(path, to_kml(m))


__all__ = [
    "ExportError",
    "MissionGeometry",
    "from_plan",
    "from_survey",
    "to_geojson",
    "to_kml",
    "write_geojson",
    "write_kml",
]
