"""Thesis patterns and waypoint lists as missions (mission.patterns)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.geodetic import DEFAULT_HOME, geodetic_to_ned
from flightstack.reference import BowTie, Helix
from mission.patterns import (
    PatternError,
    bowtie_speed_mps,
    bowtie_waypoints_ned,
    geodetic_waypoints_ned,
    helix_speed_mps,
    helix_waypoints_ned,
    pattern_plan,
    waypoint_items,
)
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_store import validate_mission


def test_helix_samples_lie_on_the_climbing_circle():
    helix = Helix((5.0, -3.0, -10.0), radius_m=3.0, period_s=20.0, climb_rate_mps=0.2)
    pts = helix_waypoints_ned(helix, turns=2.0, points_per_turn=24)
    assert len(pts) == 49
    r = np.hypot(pts[:, 0] - 5.0, pts[:, 1] + 3.0)
    assert np.allclose(r, 3.0)
    assert np.allclose(pts[0], [8.0, -3.0, -10.0])
    assert pts[-1, 2] == pytest.approx(-10.0 - 0.2 * 40.0)  # two periods of climb
    assert helix_speed_mps(helix) == pytest.approx(math.hypot(2 * math.pi * 3 / 20, 0.2))


def test_bowtie_samples_cross_the_centre_and_span_the_lobes():
    bt = BowTie((0.0, 0.0, -10.0), half_length_m=4.0, half_width_m=2.0, period_s=24.0)
    pts = bowtie_waypoints_ned(bt, loops=1.0, points_per_loop=32)
    assert np.allclose(pts[0], [0, 0, -10]) and np.allclose(pts[-1], [0, 0, -10], atol=1e-9)
    assert pts[:, 0].max() == pytest.approx(4.0) and pts[:, 0].min() == pytest.approx(-4.0)
    assert np.abs(pts[:, 1]).max() == pytest.approx(1.0, abs=0.01)
    assert np.allclose(pts[:, 2], -10.0)
    assert 0.5 < bowtie_speed_mps(bt) < 2.0


def test_pattern_plan_items():
    pts = np.array([[0.0, 0.0, -10.0], [20.0, 0.0, -12.0], [20.0, 20.0, -12.0]])
    plan = pattern_plan(pts, DEFAULT_HOME, speed_mps=3.0, acceptance_m=1.0, hold_s=2.0)
    cmds = [i.command for i in plan.items]
    assert cmds == [mi.NAV_TAKEOFF, mi.DO_CHANGE_SPEED, 16, 16, 16, mi.NAV_RETURN_TO_LAUNCH]
    assert plan.items[0].z == 10.0
    wp = plan.items[3]
    n, e, _ = geodetic_to_ned(wp.lat_deg, wp.lon_deg, DEFAULT_HOME.alt_m)
    assert (n, e) == (pytest.approx(20.0, abs=0.02), pytest.approx(0.0, abs=0.02))
    assert (wp.z, wp.param1, wp.param2) == (12.0, 2.0, 1.0)
    assert validate_mission(plan.items) == (0, -1)
    no_rtl = waypoint_items(pts, return_to_launch=False)
    assert no_rtl[-1].command == mi.NAV_WAYPOINT and len(no_rtl) == 4  # no speed item


def test_geodetic_waypoints_round_trip():
    pts = geodetic_waypoints_ned([(9.601, 41.85, 15.0)])
    assert pts[0, 0] == pytest.approx(110.6, rel=1e-3) and pts[0, 2] == -15.0
    with pytest.raises(PatternError, match="waypoint 1"):
        geodetic_waypoints_ned([(95.0, 41.85, 15.0)])


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: waypoint_items(np.array([[0, 0, -1.0]])), "altitude 1 m"),
        (lambda: waypoint_items(np.array([[0, 0, -500.0]])), "altitude 500 m"),
        (lambda: waypoint_items(np.zeros((0, 3))), "at least one"),
        (lambda: waypoint_items(np.array([[math.nan, 0, -10.0]])), "finite"),
        (lambda: waypoint_items(np.array([[0, 0, -10.0]]), speed_mps=50.0), "speed"),
        (lambda: waypoint_items(np.array([[0, 0, -10.0]]), hold_s=-1.0), "hold"),
        (lambda: helix_waypoints_ned(Helix((0, 0, -10)), turns=0.0), "turns"),
        (lambda: helix_waypoints_ned(Helix((0, 0, -10)), points_per_turn=2), "points per turn"),
        (lambda: bowtie_waypoints_ned(BowTie((0, 0, -10)), loops=-1.0), "loops"),
    ],
)
def test_bad_pattern_input(call, fragment):
    with pytest.raises(PatternError, match=fragment):
        call()
