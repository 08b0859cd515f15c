"""Survey areas: polygons with no-fly holes, read from GeoJSON, KML or a QGC ``.plan``.

An area is WGS-84 geometry (shapely, x = longitude, y = latitude, degrees) with holes that
are no-fly zones. The readers accept:

- GeoJSON (RFC 7946): a Polygon or MultiPolygon, a Feature or a FeatureCollection of them;
  interior rings are holes, and a Feature whose properties say ``"no_fly": true`` is cut
  out of the others;
- KML: every ``Polygon`` (``outerBoundaryIs`` / ``innerBoundaryIs`` linear rings);
- QGC ``.plan``: the ``polygon`` of its survey ComplexItems, else the geofence's inclusion
  polygons; either less the geofence's exclusion polygons (``GeoFenceController``'s
  ``polygons`` list), which is how ``mission.survey`` writes an area's holes.

Planning happens in a local tangent plane: ``to_local`` maps lon/lat to ``(north_m,
east_m)`` around an origin (pymap3d, as ``flightstack.geodetic``), so shapely's x is north
and y is east, the NED convention's horizontal axes.

Every problem raises ``AreaError`` naming the file and the part of it at fault.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

LonLat = tuple[float, float]


class AreaError(ValueError):
    """A survey area that cannot be read or used: the message names the file and the part."""


@dataclass(frozen=True)
class SurveyArea:
    """The area to survey: ``geometry`` in lon/lat degrees (holes are no-fly zones)."""

    geometry: Polygon | MultiPolygon
    source: str = "<area>"

    @property
    def origin(self) -> LonLat:
        """The local frame's origin: the centre of the bounding box (lon, lat)."""
        lon0, lat0, lon1, lat1 = self.geometry.bounds
        return (lon0 + lon1) / 2.0, (lat0 + lat1) / 2.0

    def local(self) -> Polygon | MultiPolygon:
        """The area in the local ``(north_m, east_m)`` plane around ``origin``."""
        return to_local(self.geometry, self.origin)  # type: ignore[return-value]

    @property
    def holes(self) -> int:
        return sum(len(p.interiors) for p in _polygons(self.geometry))


def to_local(geometry: BaseGeometry, origin: LonLat) -> BaseGeometry:
    """Lon/lat geometry to ``(north_m, east_m)`` around ``origin`` (lon, lat)."""
    lon0, lat0 = origin

    def forward(coords: np.ndarray) -> np.ndarray:
        e, n, _ = pymap3d.geodetic2enu(coords[:, 1], coords[:, 0], 0.0, lat0, lon0, 0.0)
        return np.column_stack([n, e])

    return shapely.transform(geometry, forward)


def to_lonlat(geometry: BaseGeometry, origin: LonLat) -> BaseGeometry:
    """``(north_m, east_m)`` geometry around ``origin`` back to lon/lat degrees."""
    lon0, lat0 = origin

    def inverse(coords: np.ndarray) -> np.ndarray:
        lat, lon, _ = pymap3d.enu2geodetic(coords[:, 1], coords[:, 0], 0.0, lat0, lon0, 0.0)
        return np.column_stack([lon, lat])

    return shapely.transform(geometry, inverse)


def points_to_lonlat(points_ne_m: np.ndarray, origin: LonLat) -> np.ndarray:
    """``(N, 2)`` local ``(north, east)`` points to ``(N, 2)`` ``(lon, lat)``."""
    pts = np.asarray(points_ne_m, dtype=float).reshape(-1, 2)
    lon0, lat0 = origin
    lat, lon, _ = pymap3d.enu2geodetic(pts[:, 1], pts[:, 0], 0.0, lat0, lon0, 0.0)
    return np.column_stack([np.atleast_1d(lon), np.atleast_1d(lat)])


# -- reading ------------------------------------------------------------------------------


def load_area(path: str | os.PathLike[str]) -> SurveyArea:
    """Read a survey area from a ``.geojson``/``.json``, ``.kml`` or ``.plan`` file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AreaError(f"{p}: cannot read area file: {exc}") from exc
    suffix = p.suffix.lower()
    if suffix == ".kml":
        return parse_kml(text, source=str(p))
    if suffix == ".plan":
        return parse_plan_area(text, source=str(p))
    if suffix in (".geojson", ".json"):
        return parse_geojson(text, source=str(p))
    stripped = text.lstrip()
    if stripped.startswith("<"):
        return parse_kml(text, source=str(p))
    if '"fileType"' in text and '"Plan"' in text:
        return parse_plan_area(text, source=str(p))
    return parse_geojson(text, source=str(p))


def area_from_lonlat(
    outer: Sequence[LonLat], holes: Sequence[Sequence[LonLat]] = (), source: str = "<area>"
) -> SurveyArea:
    """An area from an outer ring and hole rings of ``(lon, lat)`` vertices."""
    return _finish([_polygon(outer, holes, source, "polygon")], [], source)


def parse_geojson(document: str | Mapping[str, Any], source: str = "<geojson>") -> SurveyArea:
    """A GeoJSON Polygon, MultiPolygon, Feature or FeatureCollection (RFC 7946)."""
    data = _json(document, source) if isinstance(document, str) else document
    keep: list[Polygon] = []
    cut: list[Polygon] = []
    _geojson_object(data, source, "top level", keep, cut)
    return _finish(keep, cut, source)


def _geojson_object(
    obj: Any, source: str, where: str, keep: list[Polygon], cut: list[Polygon]
) -> None:
    if not isinstance(obj, Mapping):
        raise AreaError(f"{source}: {where}: expected a GeoJSON object, got {type(obj).__name__}")
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise AreaError(f"{source}: {where}.features: expected a list")
        for i, feature in enumerate(features):
            _geojson_object(feature, source, f"{where}.features[{i}]", keep, cut)
    elif kind == "Feature":
        props = obj.get("properties") or {}
        no_fly = isinstance(props, Mapping) and bool(props.get("no_fly", False))
        geometry = obj.get("geometry")
        if geometry is None:
            raise AreaError(f"{source}: {where}.geometry: a Feature without geometry")
        _geojson_object(geometry, source, f"{where}.geometry", cut if no_fly else keep, cut)
    elif kind == "Polygon":
        keep.append(_geojson_rings(obj.get("coordinates"), source, f"{where}.coordinates"))
    elif kind == "MultiPolygon":
        coords = obj.get("coordinates")
        if not isinstance(coords, list) or not coords:
            raise AreaError(f"{source}: {where}.coordinates: expected a list of polygons")
        for i, rings in enumerate(coords):
            keep.append(_geojson_rings(rings, source, f"{where}.coordinates[{i}]"))
    elif kind == "GeometryCollection":
        for i, g in enumerate(obj.get("geometries") or []):
            _geojson_object(g, source, f"{where}.geometries[{i}]", keep, cut)
    else:
        raise AreaError(
            f"{source}: {where}.type: {kind!r} is not an area "
            "(expected Polygon, MultiPolygon, Feature or FeatureCollection)"
        )


def _geojson_rings(rings: Any, source: str, where: str) -> Polygon:
    if not isinstance(rings, list) or not rings:
        raise AreaError(f"{source}: {where}: expected a list of linear rings")
    parsed = [_ring(r, source, f"{where}[{i}]") for i, r in enumerate(rings)]
    return _polygon(parsed[0], parsed[1:], source, where)


def _ring(ring: Any, source: str, where: str) -> list[LonLat]:
    if not isinstance(ring, list):
        raise AreaError(f"{source}: {where}: expected a list of [lon, lat] positions")
    out = []
    for i, pos in enumerate(ring):
        if (
            not isinstance(pos, list | tuple)
            or len(pos) < 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pos[:2])
        ):
            raise AreaError(f"{source}: {where}[{i}]: expected [lon, lat], got {pos!r}")
        out.append((float(pos[0]), float(pos[1])))
    return out


def parse_kml(text: str, source: str = "<kml>") -> SurveyArea:
    """Every KML ``Polygon`` (outer boundary less its inner boundaries)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise AreaError(f"{source}: not valid KML (XML): {exc}") from exc
    polygons = []
    for n, element in enumerate(e for e in root.iter() if _local(e.tag) == "Polygon"):
        where = f"Polygon #{n + 1}"
        outer = [e for e in element if _local(e.tag) == "outerBoundaryIs"]
        if len(outer) != 1:
            raise AreaError(f"{source}: {where}: expected one outerBoundaryIs")
        holes = [
            _kml_ring(b, source, f"{where} innerBoundaryIs #{k + 1}")
            for k, b in enumerate(e for e in element if _local(e.tag) == "innerBoundaryIs")
        ]
        polygons.append(
            _polygon(_kml_ring(outer[0], source, f"{where} outerBoundaryIs"), holes, source, where)
        )
    if not polygons:
        raise AreaError(f"{source}: no Polygon in the KML")
    return _finish(polygons, [], source)


def _kml_ring(boundary: ET.Element, source: str, where: str) -> list[LonLat]:
    coords = [e for e in boundary.iter() if _local(e.tag) == "coordinates"]
    if len(coords) != 1 or not (coords[0].text or "").strip():
        raise AreaError(f"{source}: {where}: expected one LinearRing with coordinates")
    out = []
    for i, token in enumerate((coords[0].text or "").split()):
        parts = token.split(",")
        try:
            lon, lat = float(parts[0]), float(parts[1])
        except (ValueError, IndexError):
            raise AreaError(
                f"{source}: {where}: coordinate {i + 1} {token!r} is not lon,lat[,alt]"
            ) from None
        out.append((lon, lat))
    return out


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def parse_plan_area(text: str | Mapping[str, Any], source: str = "<plan>") -> SurveyArea:
    """The survey polygon of a QGC ``.plan``, else its geofence polygons."""
    data = _json(text, source) if isinstance(text, str) else text
    if not isinstance(data, Mapping) or data.get("fileType") != "Plan":
        raise AreaError(f"{source}: not a QGC plan (fileType 'Plan' missing)")
    mission = data.get("mission")
    items = mission.get("items") if isinstance(mission, Mapping) else None
    keep: list[Polygon] = []
    cut: list[Polygon] = []
    for i, item in enumerate(items if isinstance(items, list) else []):
        if isinstance(item, Mapping) and item.get("complexItemType") == "survey":
            where = f"mission.items[{i}].polygon"
            keep.append(
                _polygon(_latlon_ring(item.get("polygon"), source, where), [], source, where)
            )
    survey = bool(keep)
    fence = data.get("geoFence")
    fence_polygons = fence.get("polygons") if isinstance(fence, Mapping) else None
    for i, entry in enumerate(fence_polygons if isinstance(fence_polygons, list) else []):
        where = f"geoFence.polygons[{i}]"
        if not isinstance(entry, Mapping):
            raise AreaError(f"{source}: {where}: expected an object")
        ring = _latlon_ring(entry.get("polygon"), source, f"{where}.polygon")
        inclusion = entry.get("inclusion", True)
        if inclusion and survey:
            continue  # the survey polygon is the area; a fence only cuts holes into it
        (keep if inclusion else cut).append(_polygon(ring, [], source, where))
    if not keep:
        raise AreaError(f"{source}: no survey polygon and no inclusion geofence polygon")
    return _finish(keep, cut, source)


def _latlon_ring(ring: Any, source: str, where: str) -> list[LonLat]:
    if not isinstance(ring, list):
        raise AreaError(f"{source}: {where}: expected a list of [lat, lon] vertices")
    out = []
    for i, v in enumerate(ring):
        if (
            not isinstance(v, list)
            or len(v) < 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v[:2])
        ):
            raise AreaError(f"{source}: {where}[{i}]: expected [lat, lon], got {v!r}")
        out.append((float(v[1]), float(v[0])))
    return out


def _json(text: str, source: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise AreaError(f"{source}: not valid JSON: {exc}") from exc


# -- checks -------------------------------------------------------------------------------


def _polygon(
    outer: Sequence[LonLat], holes: Iterable[Sequence[LonLat]], source: str, where: str
) -> Polygon:
    rings = [list(outer), *[list(h) for h in holes]]
    for k, ring in enumerate(rings):
        name = "outer ring" if k == 0 else f"hole {k}"
        for lon, lat in ring:
            if not (math.isfinite(lon) and math.isfinite(lat)):
                raise AreaError(f"{source}: {where}: {name}: non-finite coordinate")
            if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
                raise AreaError(
                    f"{source}: {where}: {name}: ({lon}, {lat}) is not a lon, lat in degrees"
                )
        distinct = {(round(lon, 9), round(lat, 9)) for lon, lat in ring}
        if len(distinct) < 3:
            raise AreaError(
                f"{source}: {where}: {name} has {len(distinct)} distinct vertices; "
                "a polygon needs at least 3"
            )
    polygon = Polygon(rings[0], rings[1:])
    if not polygon.is_valid:
        reason = shapely.is_valid_reason(polygon)
        raise AreaError(f"{source}: {where}: invalid polygon: {reason}")
    if polygon.area <= 0.0:
        raise AreaError(f"{source}: {where}: the polygon is empty (zero area)")
    return polygon


def _finish(keep: list[Polygon], cut: list[Polygon], source: str) -> SurveyArea:
    if not keep:
        raise AreaError(f"{source}: no polygon found")
    geometry = shapely.union_all(keep)
    if cut:
        geometry = geometry.difference(shapely.union_all(cut))
    polygons = _polygons(geometry)
    if geometry.is_empty or not polygons:
        raise AreaError(f"{source}: the area is empty once the no-fly zones are cut out")
    merged: Polygon | MultiPolygon = polygons[0] if len(polygons) == 1 else MultiPolygon(polygons)
    return SurveyArea(shapely.normalize(merged), source)


def _polygons(geometry: BaseGeometry) -> list[Polygon]:
    if isinstance(geometry, Polygon):
        return [] if geometry.is_empty else [geometry]
    return [g for g in getattr(geometry, "geoms", []) if isinstance(g, Polygon) and g.area > 0]
