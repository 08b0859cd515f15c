"""Coverage statistics (mission.coverage): photos, footprints, coverage, time, battery."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from mission.area import load_area
from mission.coverage import (
    HOVER_POWER_W,
    LAND_SPEED_MPS,
    PACK_ENERGY_WH,
    PACK_USABLE_FRACTION,
    TAKEOFF_SPEED_MPS,
    coverage_pct,
    footprint_polygons,
    photos,
    survey_stats,
)
from mission.survey import TURN_ACCEL_MPS2, Entry, SurveySettings, camera_calc, plan_path

AREAS = Path(__file__).resolve().parents[1] / "mission" / "areas"
RECT = Polygon([(0, 0), (300, 0), (300, 200), (0, 200)])
HOLED = Polygon([(0, 0), (150, 0), (150, 120), (0, 120)], [[(50, 40), (90, 40), (70, 80)]])


def test_strips_are_the_union_of_the_footprints():
    for s in (SurveySettings(), SurveySettings(trigger_in_turnaround=False),
              SurveySettings(hover_capture=True, front_overlap_pct=10)):  # fmt: skip
        path = plan_path(HOLED, s)
        shots = photos(path, s)
        exact = shapely.union_all(footprint_polygons(shots, camera_calc(s)))
        strips = shapely.union_all(list(shots.strips))
        assert exact.symmetric_difference(strips).area < 1e-6 * exact.area


def test_photos_every_trigger_distance_along_each_transect():
    s = SurveySettings(angle_deg=0.0, trigger_in_turnaround=False, entry=Entry.BOTTOM_LEFT)
    calc = camera_calc(s)
    path = plan_path(RECT, s)
    shots = photos(path, s)
    per_leg = math.floor(300 / calc.trigger_m) + 1  # one at the start, then every d
    assert len(shots) == per_leg * len(path.transects)
    first = shots.centres_ne_m[:per_leg]
    assert np.allclose(np.diff(first[:, 0]), calc.trigger_m)
    assert np.allclose(shots.headings_ne[0], [1.0, 0.0])


def test_trigger_in_turnaround_shoots_along_the_whole_path():
    s = SurveySettings(angle_deg=0.0)
    path = plan_path(RECT, s)
    shots = photos(path, s)
    d = camera_calc(s).trigger_m
    # The same rule, applied independently on the path sampled every 5 cm: PX4's camera
    # trigger shoots when the vehicle is d from the last shot in a straight line.
    dense = np.vstack([np.linspace(a, b, max(2, int(np.hypot(*(b - a)) / 0.05)))
                       for a, b in zip(path.waypoints_ne_m[:-1], path.waypoints_ne_m[1:],
                                       strict=True)])  # fmt: skip
    last, count = dense[0], 1
    for p in dense[1:]:
        if np.hypot(*(p - last)) >= d:
            last, count = p, count + 1
    assert abs(len(shots) - count) <= 3
    gaps = np.linalg.norm(np.diff(shots.centres_ne_m, axis=0), axis=1)
    assert gaps.min() >= d * (1 - 1e-6)
    assert len(shots) < path.length_m / d  # the turns cost shots, as on the vehicle


def test_coverage_meets_the_target_on_the_one_km2_area():
    area = load_area(AREAS / "wadi_bend_1km2.geojson").local()
    s = SurveySettings(alt_m=30.0)
    path = plan_path(area, s, np.zeros(2))
    assert coverage_pct(area, photos(path, s)) >= 99.5


def test_coverage_falls_when_the_footprint_is_narrower_than_planned():
    s = SurveySettings(side_overlap_pct=0.0, front_overlap_pct=0.0)
    path = plan_path(RECT, s)
    assert coverage_pct(RECT, photos(path, s)) >= 99.5
    # The same path flown with a camera half as wide leaves half the gaps uncovered.
    narrow = replace(s.camera, sensor_width_mm=s.camera.sensor_width_mm / 2)
    seen = coverage_pct(RECT, photos(path, replace(s, camera=narrow)))
    assert 40.0 < seen < 70.0


def test_stats_figures():
    s = SurveySettings(angle_deg=0.0, speed_mps=4.0)
    path = plan_path(RECT, s)
    home = np.array([-100.0, 0.0])
    st = survey_stats(RECT, path, s, home)
    calc = camera_calc(s)
    assert st.area_m2 == pytest.approx(60_000)
    assert st.gsd_cm == pytest.approx(calc.gsd_m * 100)
    assert st.path_m == pytest.approx(path.length_m)
    to_and_from = np.hypot(*(path.waypoints_ne_m[0] - home)) + np.hypot(
        *(path.waypoints_ne_m[-1] - home)
    )
    assert st.mission_path_m == pytest.approx(path.length_m + to_and_from)
    expected = (30 / TAKEOFF_SPEED_MPS + st.mission_path_m / 4.0
                + path.turns * 4.0 / TURN_ACCEL_MPS2 + 30 / LAND_SPEED_MPS)  # fmt: skip
    assert st.flight_time_s == pytest.approx(expected)
    assert st.battery_wh == pytest.approx(HOVER_POWER_W * expected / 3600)
    assert st.batteries == math.ceil(st.battery_wh / (PACK_ENERGY_WH * PACK_USABLE_FRACTION))
    assert st.photos == len(photos(path, s))
    assert st.coverage_pct >= 99.5
    assert path.turns == 2 * (len(path.transects) - 1)  # two 90° turns between transects
    d = st.as_dict()
    for key in ("area_m2", "path_m", "photos", "gsd_cm", "coverage_pct", "flight_time_s"):
        assert key in d


def test_hover_capture_adds_the_holds():
    s = SurveySettings(angle_deg=0.0, hover_capture=True)
    path = plan_path(RECT, s)
    moving = survey_stats(RECT, path, replace(s, hover_capture=False))
    holding = survey_stats(RECT, path, s)
    assert holding.flight_time_s > moving.flight_time_s + 4.0 * holding.photos
