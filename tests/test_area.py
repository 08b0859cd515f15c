"""Survey areas (mission.area): GeoJSON, KML and .plan input, holes, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from mission.area import (
    AreaError,
    area_from_lonlat,
    load_area,
    parse_geojson,
    parse_kml,
    parse_plan_area,
    points_to_lonlat,
    to_local,
    to_lonlat,
)

AREAS = Path(__file__).resolve().parents[1] / "mission" / "areas"
SQUARE = [[41.85, 9.60], [41.86, 9.60], [41.86, 9.61], [41.85, 9.61], [41.85, 9.60]]
HOLE = [[41.853, 9.603], [41.853, 9.605], [41.855, 9.605], [41.855, 9.603], [41.853, 9.603]]


def polygon(*rings):
    return {"type": "Polygon", "coordinates": [list(r) for r in rings]}


def test_geojson_polygon_with_a_hole():
    area = parse_geojson(json.dumps(polygon(SQUARE, HOLE)))
    assert area.holes == 1
    local = area.local()
    # 0.01° × 0.01° at 9.6° N: 1105.6 m of latitude × 1097.7 m of longitude, less the hole.
    hole_m2 = 0.002 * 110_560 * 0.002 * 109_770
    assert local.area == pytest.approx(1105.6 * 1097.7 - hole_m2, rel=2e-3)
    assert not local.contains(to_local(Point(41.854, 9.604), area.origin))


def test_feature_collection_no_fly_feature_and_multipolygon():
    far = [[41.87, 9.60], [41.872, 9.60], [41.872, 9.602], [41.87, 9.602], [41.87, 9.60]]
    doc = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": {}, "geometry": {
                "type": "MultiPolygon", "coordinates": [[SQUARE], [far]]}},
            {"type": "Feature", "properties": {"no_fly": True}, "geometry": polygon(HOLE)},
        ],
    }  # fmt: skip
    area = parse_geojson(doc)
    assert area.geometry.geom_type == "MultiPolygon"
    assert area.holes == 1
    assert len(area.geometry.geoms) == 2


def test_kml_with_inner_boundary(tmp_path):
    area = load_area(AREAS / "field_small.kml")
    assert area.holes == 1
    assert area.local().area == pytest.approx(56_500, rel=1e-3)
    # No namespace, extra whitespace, altitude-less coordinates.
    ring = " ".join(f"{lon},{lat}" for lon, lat in SQUARE)
    text = f"<kml><Placemark><Polygon><outerBoundaryIs><LinearRing><coordinates>\n {ring}\n"
    text += "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></kml>"
    path = tmp_path / "a.kml"
    path.write_text(text)
    assert load_area(path).holes == 0


def test_plan_survey_polygon_less_exclusion_fences_and_inclusion_fence():
    survey = load_area(AREAS / "block_fence.plan")
    assert survey.local().area == pytest.approx(40_000, rel=1e-3)
    doc = {
        "fileType": "Plan",
        "geoFence": {"polygons": [
            {"inclusion": False, "polygon": [[lat, lon] for lon, lat in HOLE[:-1]], "version": 1},
        ], "circles": [], "version": 2},
        "mission": {"items": [{"type": "ComplexItem", "complexItemType": "survey",
                               "polygon": [[lat, lon] for lon, lat in SQUARE[:-1]]}]},
    }  # fmt: skip
    area = parse_plan_area(doc)
    assert area.holes == 1


def test_example_area_is_one_square_km_concave_with_a_hole():
    area = load_area(AREAS / "wadi_bend_1km2.geojson")
    local = area.local()
    assert local.area == pytest.approx(1e6, rel=1e-4)
    assert area.holes == 1
    assert local.convex_hull.area > 1.1 * local.area  # concave
    lon, lat = area.origin
    assert abs(lat - 9.6) < 0.05 and abs(lon - 41.85) < 0.05


def test_local_frame_is_north_east_and_round_trips():
    origin = (41.85, 9.6)
    p = to_local(Point(41.85, 9.601), origin)
    assert p.x == pytest.approx(110.6, rel=1e-3) and abs(p.y) < 1e-6  # x is north
    q = to_local(Point(41.851, 9.6), origin)
    assert q.y == pytest.approx(109.8, rel=2e-3) and abs(q.x) < 0.01  # y is east
    poly = Polygon(SQUARE)
    back = to_lonlat(to_local(poly, origin), origin)
    assert np.allclose(
        np.asarray(back.exterior.coords), np.asarray(poly.exterior.coords), atol=1e-10
    )
    pts = points_to_lonlat(np.array([[0.0, 0.0], [110.6, 0.0]]), origin)
    assert np.allclose(pts, [[41.85, 9.6], [41.85, 9.601]], atol=1e-6)


@pytest.mark.parametrize(
    ("doc", "fragments"),
    [
        (polygon([[41.85, 9.60], [41.86, 9.61], [41.86, 9.60], [41.85, 9.61], [41.85, 9.60]]),
         ["invalid polygon", "Self-intersection"]),
        (polygon([]), ["0 distinct vertices"]),
        (polygon([[41.85, 9.6], [41.86, 9.6], [41.85, 9.6]]), ["2 distinct vertices"]),
        (polygon([[41.85, 9.6], [41.86, 9.6], [41.87, 9.6], [41.85, 9.6]]),
         ["invalid polygon"]),
        (polygon([[241.85, 9.6], [41.86, 9.6], [41.86, 9.7], [241.85, 9.6]]),
         ["not a lon, lat"]),
        (polygon([[41.85, "north"], [41.86, 9.6], [41.86, 9.7]]),
         ["coordinates[0][0]", "[lon, lat]"]),
        ({"type": "Point", "coordinates": [41.85, 9.6]}, ["'Point' is not an area"]),
        ({"type": "Polygon"}, ["coordinates", "linear rings"]),
        ({"type": "FeatureCollection", "features": []}, ["no polygon"]),
        ({"type": "Feature", "geometry": None}, ["without geometry"]),
        ({"type": "FeatureCollection", "features": [
            {"type": "Feature", "geometry": polygon(SQUARE)},
            {"type": "Feature", "properties": {"no_fly": True}, "geometry": polygon(SQUARE)}]},
         ["empty once the no-fly zones"]),
    ],
)  # fmt: skip
def test_bad_geojson_names_the_problem(doc, fragments):
    with pytest.raises(AreaError) as exc:
        parse_geojson(json.dumps(doc), source="a.geojson")
    message = str(exc.value)
    assert message.startswith("a.geojson: ")
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("<kml><Polygon>", "not valid KML"),
        ("<kml><Placemark/></kml>", "no Polygon"),
        ("<kml><Polygon><outerBoundaryIs><LinearRing><coordinates>1,2 x,y 3,4"
         "</coordinates></LinearRing></outerBoundaryIs></Polygon></kml>", "coordinate 2 'x,y'"),
        ("<kml><Polygon><innerBoundaryIs/></Polygon></kml>", "one outerBoundaryIs"),
    ],
)  # fmt: skip
def test_bad_kml(text, fragment):
    with pytest.raises(AreaError, match=r"a\.kml") as exc:
        parse_kml(text, source="a.kml")
    assert fragment in str(exc.value)


def test_bad_files(tmp_path):
    with pytest.raises(AreaError, match="cannot read"):
        load_area(tmp_path / "missing.geojson")
    bad = tmp_path / "bad.geojson"
    bad.write_text('{"type": "Polygon", ')
    with pytest.raises(AreaError, match=r"bad\.geojson: not valid JSON"):
        load_area(bad)
    plan = tmp_path / "empty.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "mission": {"items": []}, "geoFence": {}}))
    with pytest.raises(AreaError, match="no survey polygon"):
        load_area(plan)
    with pytest.raises(AreaError, match="not a QGC plan"):
        parse_plan_area("{}")


def test_area_from_lonlat_checks_the_rings():
    area = area_from_lonlat(SQUARE[:-1], [HOLE[:-1]])
    assert area.holes == 1
    with pytest.raises(AreaError, match="hole 1"):
        area_from_lonlat(SQUARE[:-1], [[(41.853, 9.603), (41.853, 9.603), (41.855, 9.605)]])
