"""Survey planning (mission.survey): camera maths, transects, holes, angle, entry, items."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from flightstack.camera import camera_by_name
from mission.area import load_area
from mission.coverage import coverage_pct, photos
from mission.survey import (
    MAX_OVERLAP_PCT,
    MAX_TRANSECTS_KM,
    MIN_SAFE_ALT_M,
    Entry,
    SurveyError,
    SurveySettings,
    altitude_for_gsd,
    camera_calc,
    plan_path,
    plan_survey,
)
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_store import validate_mission

AREAS = Path(__file__).resolve().parents[1] / "mission" / "areas"

# A 600 m × 400 m block (north × east) and a concave U with a hole in its base.
RECT = Polygon([(0, 0), (600, 0), (600, 400), (0, 400)])
U_HOLE = Polygon(
    [(0, 0), (500, 0), (500, 450), (350, 450), (350, 150), (150, 150), (150, 450), (0, 450)],
    [[(200, 40), (300, 40), (300, 110), (200, 110)]],
)
HOLE = Polygon(U_HOLE.interiors[0])


def test_camera_calc_is_qgc_cameracalc():
    # QGC's Sony ILCE-QX1 example: 23.2 mm sensor, 5456 px, 16 mm: GSD 0.0266 cm/px per m.
    s = SurveySettings(camera=camera_by_name("Sony ILCE-QX1"), alt_m=100.0,
                       front_overlap_pct=70, side_overlap_pct=60)  # fmt: skip
    c = camera_calc(s)
    assert c.gsd_m * 100 == pytest.approx(100 * 23.2 * 100 / (5456 * 16))
    assert c.footprint_side_m == pytest.approx(5456 * c.gsd_m)
    assert c.footprint_front_m == pytest.approx(3632 * c.gsd_m)
    assert c.spacing_m == pytest.approx(c.footprint_side_m * 0.4)
    assert c.trigger_m == pytest.approx(c.footprint_front_m * 0.3)
    portrait = camera_calc(SurveySettings(camera=s.camera, alt_m=100.0, landscape=False))
    assert portrait.footprint_side_m == pytest.approx(c.footprint_front_m)
    assert altitude_for_gsd(s.camera, 0.5) == pytest.approx(18.8, abs=0.05)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"alt_m": MIN_SAFE_ALT_M - 0.5}, "below the safe minimum"),
        ({"alt_m": 500.0}, "above the 120 m"),
        ({"side_overlap_pct": 100.0}, "side overlap 100 %"),
        ({"front_overlap_pct": MAX_OVERLAP_PCT + 1}, "front overlap 86 %"),
        ({"front_overlap_pct": -5.0}, "front overlap -5 %"),
        ({"speed_mps": 0.0}, "speed 0 m/s"),
        ({"speed_mps": 30.0}, "speed 30 m/s"),
        ({"turnaround_m": -1.0}, "turnaround"),
        ({"alt_m": math.nan}, "alt_m must be a finite"),
        ({"angle_deg": math.inf}, "grid angle"),
    ],
)
def test_bad_settings(kwargs, fragment):
    with pytest.raises(SurveyError, match=fragment):
        SurveySettings(**kwargs)
    with pytest.raises(SurveyError, match="GSD"):
        altitude_for_gsd(camera_by_name("Sony ILCE-QX1"), 0.0)


def _camera_legs(path):
    pts = path.waypoints_ne_m
    return [(pts[i], pts[j]) for i, j in path.transects]


def test_rectangle_at_angle_zero_is_a_lawnmower():
    s = SurveySettings(angle_deg=0.0, entry=Entry.BOTTOM_LEFT)
    c = camera_calc(s)
    path = plan_path(RECT, s, np.array([0.0, 0.0]))
    legs = _camera_legs(path)
    assert len(legs) == math.ceil(400 / c.spacing_m)
    easts = sorted({round(float(a[1]), 6) for a, _ in legs})
    assert np.allclose(np.diff(easts), c.spacing_m)
    assert easts[0] == pytest.approx(400 - easts[-1])  # centred across the block
    for a, b in legs:  # north-south, over the whole block, alternating
        assert a[1] == pytest.approx(b[1])
        assert {round(a[0], 6), round(b[0], 6)} == {0.0, 600.0}
    assert legs[0][0][0] < legs[0][1][0] and legs[1][0][0] > legs[1][1][0]
    pts = path.waypoints_ne_m  # the turnaround: 10 m before the first transect
    assert pts[0][0] == pytest.approx(-s.turnaround_m) and pts[1][0] == pytest.approx(0.0)
    assert path.cells == 1


@pytest.mark.parametrize(
    ("entry", "north", "east_low"),
    [(Entry.BOTTOM_LEFT, -10, True), (Entry.BOTTOM_RIGHT, 610, True),
     (Entry.TOP_LEFT, -10, False), (Entry.TOP_RIGHT, 610, False)],
)  # fmt: skip
def test_entry_corners(entry, north, east_low):
    path = plan_path(RECT, SurveySettings(angle_deg=0.0, entry=entry))
    first = path.waypoints_ne_m[0]
    assert first[0] == pytest.approx(north)
    assert (first[1] < 200) == east_low
    assert path.entry == entry


def test_automatic_entry_is_the_corner_nearest_home():
    home = np.array([650.0, 450.0])
    path = plan_path(RECT, SurveySettings(angle_deg=0.0), home)
    corners = {
        e: np.hypot(*(plan_path(RECT, SurveySettings(angle_deg=0.0, entry=e)).waypoints_ne_m[0]
                      - home))
        for e in Entry
    }  # fmt: skip
    assert path.entry == min(corners, key=corners.__getitem__) == Entry.TOP_RIGHT
    assert np.hypot(*(path.waypoints_ne_m[0] - home)) == pytest.approx(min(corners.values()))


def test_concave_area_with_hole_is_split_and_never_flies_over_the_hole():
    s = SurveySettings(angle_deg=90.0)  # lines east-west: they cut the U's arms and the hole
    path = plan_path(U_HOLE, s, np.array([-20.0, -20.0]))
    assert path.cells >= 4
    line = LineString(path.waypoints_ne_m)
    assert not line.intersects(HOLE)
    assert line.distance(HOLE) >= s.nofly_margin_m / 2
    gap = Polygon([(360, 160), (490, 160), (490, 440), (360, 440)]).buffer(0)
    notch = Polygon([(160, 160), (340, 160), (340, 440), (160, 440)])
    assert not any(LineString([a, b]).intersects(notch.buffer(-15)) for a, b in _camera_legs(path))
    assert gap.area > 0
    shots = photos(path, s)
    assert coverage_pct(U_HOLE, shots) >= 99.5


def test_detours_go_around_the_hole():
    # Lines north-south hit the hole: the turnarounds stop at its margin and every leg that
    # would cut across it goes round.
    for angle in (0.0, 30.0, 90.0, 135.0):
        path = plan_path(U_HOLE, SurveySettings(angle_deg=angle), np.array([-50.0, 250.0]))
        assert not LineString(path.waypoints_ne_m).intersects(HOLE), angle


def test_auto_angle_follows_a_long_thin_block():
    strip = shapely.affinity.rotate(Polygon([(0, 0), (1000, 0), (1000, 120), (0, 120)]), 30,
                                    origin=(0, 0))  # fmt: skip
    path = plan_path(strip, SurveySettings())
    # The strip's long side runs at 30° from the x (north) axis: 30° clockwise from north.
    assert min(abs(path.angle_deg - 30.0), abs(path.angle_deg - 210.0)) < 2.0


def test_auto_angle_path_is_within_5_percent_of_a_brute_force_sweep():
    area = load_area(AREAS / "wadi_bend_1km2.geojson").local()
    s = SurveySettings(alt_m=60.0)  # wider spacing keeps the sweep quick
    auto = plan_path(area, s, np.zeros(2))
    best = min(
        plan_path(area, SurveySettings(alt_m=60.0, angle_deg=float(a)), np.zeros(2)).length_m
        for a in range(0, 180, 2)
    )
    assert auto.length_m <= 1.05 * best


def test_area_too_small_for_one_transect():
    tiny = Point(0, 0).buffer(1.5)
    with pytest.raises(SurveyError, match="too small for one transect"):
        plan_path(tiny, SurveySettings())
    with pytest.raises(SurveyError, match="empty"):
        plan_path(Polygon(), SurveySettings())


def test_an_area_too_large_to_plan_is_refused_at_once():
    # 0.5° a side near the equator: 3 000 km², 437 000 km of transects (a polygon in the
    # wrong units, say); refused before planning, where it would take gigabytes.
    spacing_m = camera_calc(SurveySettings()).spacing_m
    side_m = math.sqrt(MAX_TRANSECTS_KM * 1000 * spacing_m) * 1.01
    with pytest.raises(SurveyError, match=r"km of transects .* split it"):
        plan_path(Polygon([(0, 0), (side_m, 0), (side_m, side_m), (0, side_m)]), SurveySettings())
    with pytest.raises(SurveyError, match=r"the area \(3,025\.0 km²\)"):
        plan_path(Polygon([(0, 0), (55e3, 0), (55e3, 55e3), (0, 55e3)]), SurveySettings())


def test_zero_turnaround_has_no_extension():
    path = plan_path(RECT, SurveySettings(angle_deg=0.0, turnaround_m=0.0, entry=Entry.BOTTOM_LEFT))
    assert len(path.waypoints_ne_m) == 2 * len(path.transects)
    assert path.waypoints_ne_m[:, 0].min() == pytest.approx(0.0)


def _survey(**kwargs):
    area = load_area(AREAS / "field_small.kml")
    return plan_survey(area, SurveySettings(**kwargs))


def test_survey_mission_items():
    survey = _survey(speed_mps=4.0)
    items = survey.plan.items
    calc = camera_calc(survey.settings)
    assert items[0].command == mi.NAV_TAKEOFF and items[0].z == 30.0
    assert (items[1].command, items[1].param2) == (mi.DO_CHANGE_SPEED, 4.0)
    assert items[-1].command == mi.NAV_RETURN_TO_LAUNCH
    triggers = [i for i in items if i.command == mi.DO_SET_CAM_TRIGG_DIST]
    assert [(t.param1, t.param3) for t in triggers] == [(calc.trigger_m, 1.0), (0.0, 1.0)]
    waypoints = [i for i in items if i.command == mi.NAV_WAYPOINT]
    assert len(waypoints) == len(survey.path.waypoints_ne_m)
    assert all(w.frame == mi.FRAME_GLOBAL_RELATIVE_ALT and w.z == 30.0 for w in waypoints)
    assert validate_mission(items) == (0, -1)
    assert survey.plan.items == _survey(speed_mps=4.0).plan.items  # deterministic


def test_per_transect_trigger_and_hover_capture_items():
    per = _survey(trigger_in_turnaround=False)
    triggers = [i.param1 for i in per.plan.items if i.command == mi.DO_SET_CAM_TRIGG_DIST]
    assert len(triggers) == 2 * len(per.path.transects)
    assert triggers[0] > 0 and triggers[1] == 0.0
    hover = _survey(hover_capture=True)
    cmds = [i.command for i in hover.plan.items]
    assert mi.DO_SET_CAM_TRIGG_DIST not in cmds
    captures = [k for k, c in enumerate(cmds) if c == mi.IMAGE_START_CAPTURE]
    assert len(captures) == len(photos(hover.path, hover.settings))
    for k in captures:
        before = hover.plan.items[k - 1]
        assert before.command == mi.NAV_WAYPOINT and before.param1 == 4.0
        assert hover.plan.items[k].param3 == 1.0


def _random_area(rng: np.random.Generator) -> Polygon:
    n = int(rng.integers(5, 12))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    radii = rng.uniform(120, 300, n)
    outer = np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
    hole = Point(rng.uniform(-40, 40, 2)).buffer(float(rng.uniform(10, 35)), quad_segs=3)
    poly = Polygon(outer).difference(hole)
    assert poly.is_valid and poly.geom_type == "Polygon"
    return poly


@pytest.mark.parametrize("seed", range(6))
def test_random_areas_are_covered_and_holes_avoided(seed):
    rng = np.random.default_rng(seed)
    area = _random_area(rng)
    s = SurveySettings(alt_m=float(rng.uniform(20, 60)),
                       side_overlap_pct=float(rng.uniform(20, 80)),
                       front_overlap_pct=float(rng.uniform(20, 80)))  # fmt: skip
    path = plan_path(area, s, np.array([-400.0, 0.0]))
    hole = Polygon(area.interiors[0])
    assert not LineString(path.waypoints_ne_m).intersects(hole)
    assert coverage_pct(area, photos(path, s)) >= 99.5
