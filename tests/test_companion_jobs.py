"""The companion's jobs: phases, the thesis patterns, waypoint routes and waypoint files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightstack.companion.errors import ConfigError
from flightstack.companion.jobs import (
    JobParams,
    Waypoint,
    WaypointRoute,
    build_job,
    load_waypoints,
)
from flightstack.geodetic import DEFAULT_HOME
from flightstack.reference import Helix


def test_a_job_climbs_from_the_ground_settles_flies_the_pattern_and_holds():
    params = JobParams()
    job = build_job("helix", (1.0, 2.0, 0.0), 0.0, params)
    assert job(0.0).pos_ned_m == pytest.approx([1.0, 2.0, 0.0])
    assert job(0.0).vel_ned_mps == pytest.approx([0.0, 0.0, 0.0])
    start = job.pattern_start_s
    assert job.phase(0.5) == "takeoff" and job.phase(start - 0.5) == "settle"
    assert job(start - 0.5).pos_ned_m == pytest.approx([1.0, 2.0, -5.0])
    # The pattern is the thesis helix (sitl.evaluation.HELIX) around the take-off point.
    helix = Helix((-2.0, 2.0, -5.0), 3.0, 20.0, 0.2, start)
    for t in (start, start + 7.3, start + 39.0):
        assert job(t).pos_ned_m == pytest.approx(helix(t).pos_ned_m)
        assert job.phase(t) == "pattern"
    end = start + params.helix_duration_s
    assert job.phase(end + 0.5) == "hold" and not job.finished(end + 0.5)
    assert job(end + 0.5).vel_ned_mps == pytest.approx(np.zeros(3))
    assert job.finished(end + params.hold_after_s)


def test_bad_trajectory_parameters_are_named():
    with pytest.raises(ConfigError, match="helix_radius_m must be finite and > 0, got -1"):
        JobParams(helix_radius_m=-1.0)
    with pytest.raises(ConfigError, match=r"unknown trajectory parameter.*radius"):
        JobParams.from_mapping({"radius": 2.0}, "--param")
    with pytest.raises(ConfigError, match="altitude_m 500 is above the 120 m ceiling"):
        JobParams(altitude_m=500.0)
    with pytest.raises(ConfigError, match="unknown trajectory 'loop'"):
        build_job("loop", (0, 0, 0), 0.0, JobParams())


@pytest.mark.parametrize(
    ("params", "message"),
    [
        # A 1 ns period: beyond any vehicle (the defaults ask 0.30 and 0.49 m/s² at most).
        ({"bowtie_period_s": 1e-9}, "bowtie parameters ask for a peak speed"),
        ({"helix_period_s": 3.0}, r"helix parameters ask for a peak acceleration of 13.2 m/s²"),
        ({"helix_radius_m": 30.0, "helix_period_s": 12.0}, "helix parameters ask for a peak speed"),
        ({"takeoff_speed_mps": 5.0}, "takeoff parameters ask for a peak climb of 5 m/s"),
        ({"waypoint_acc_mps2": 20.0}, "more than the vehicle's 9.81 m/s²"),
    ],
)
def test_patterns_beyond_the_vehicle_are_refused(params, message):
    with pytest.raises(ConfigError, match=message):
        JobParams(**params)
    JobParams()  # the thesis's own patterns fly


def test_a_route_accepts_new_waypoints_while_flying_after_the_current_leg():
    route = WaypointRoute((0.0, 0.0, -5.0), [Waypoint((10.0, 0.0, -5.0))], 0.0, 3.0, 2.0)
    assert route(0.0).pos_ned_m == pytest.approx([0.0, 0.0, -5.0])
    mid = route(2.0)
    assert 0.0 < mid.pos_ned_m[0] < 10.0 and mid.vel_ned_mps[0] > 0
    # Mid-leg, an inspection pass is inserted: the leg being flown still ends at (10, 0).
    route.insert(0, [Waypoint((10.0, 5.0, -5.0), speed_mps=1.0, hold_s=2.0)])
    route.replace_pending([*route.pending, Waypoint((0.0, 0.0, -6.0))])
    t = 2.0
    visited = []
    while not route.finished(t) and t < 200:
        visited.append(route(t).pos_ned_m.copy())
        t += 0.1
    visited_arr = np.array(visited)
    corners = [(10.0, 0.0, -5.0), (10.0, 5.0, -5.0), (0.0, 0.0, -6.0)]
    for corner in corners:
        assert np.min(np.linalg.norm(visited_arr - corner, axis=1)) < 0.02
    assert route.reached == 3
    assert route(t + 5).pos_ned_m == pytest.approx(corners[-1])


def test_waypoint_files_in_toml_json_and_csv(tmp_path):
    toml = tmp_path / "route.toml"
    toml.write_text(
        "[[waypoint]]\nn = 5.0\ne = 0.0\nd = -4.0\nspeed_mps = 2.0\n\n"
        "[[waypoint]]\nlat = 9.6001\nlon = 41.85\nalt_m = 6.0\nhold_s = 1.5\n"
    )
    points = load_waypoints(toml, DEFAULT_HOME)
    assert points[0] == Waypoint((5.0, 0.0, -4.0), 2.0, 0.0, None)
    assert points[1].pos_ned_m[0] == pytest.approx(11.06, abs=0.05)
    assert points[1].pos_ned_m[2] == pytest.approx(-6.0, abs=0.01)
    js = tmp_path / "route.json"
    js.write_text(json.dumps({"waypoints": [{"n": 1, "e": 2, "d": -3, "yaw_deg": 90}]}))
    assert load_waypoints(js)[0].yaw_rad == pytest.approx(np.pi / 2)
    csv = tmp_path / "route.csv"
    csv.write_text("n,e,d,speed_mps\n1,2,-3,1.5\n4,5,-6,\n")
    assert [w.speed_mps for w in load_waypoints(csv)] == [1.5, None]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[[waypoint]]\nn = 1.0\ne = 0.0\n", "waypoint 1: a waypoint needs n, e, d"),
        ("[[waypoint]]\nn = 1.0\ne = 0.0\nd = 2.0\n", "waypoint 1: waypoint altitude -2 m"),
        ("[[waypoint]]\nn = 1\ne = 0\nd = -3\nspeed_mps = 99\n", "speed_mps must be in"),
        ("[[waypoint]]\nn = 'x'\ne = 0\nd = -3\n", "n must be a finite number, got 'x'"),
        ("[[waypoint]]\nn = 1\ne = 0\nd = -3\nheight = 2\n", "unknown key\\(s\\) height"),
        ("waypoint = [\n", "not a valid toml waypoint file"),
        ("title = 'nothing'\n", "no waypoints"),
        ("[[waypoint]]\nlat = 9.6\nlon = 41.8\nalt_m = 5\n", "needs the vehicle's home"),
    ],
)
def test_bad_waypoint_files_name_file_entry_and_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_waypoints(path)
    assert str(path) in str(info.value)
