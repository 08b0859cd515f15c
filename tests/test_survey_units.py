"""flightstack.survey's pure parts: scenario and plan, route mirror, inspection passes,
the confirmation rule, the progress line, port checks, capture records."""

import io
import math
import os
import socket
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from flightstack.camera import DEFAULT_CAMERA
from flightstack.companion.jobs import Waypoint, WaypointRoute
from flightstack.geodetic import DEFAULT_HOME
from flightstack.survey.detector import PatchSummary, capture_record
from flightstack.survey.inspection import (
    RouteEntry,
    SurveyRoute,
    confirmed,
    in_area,
    inspection_pass,
    survey_entries,
)
from flightstack.survey.progress import Progress
from flightstack.survey.scenario import (
    InspectionSettings,
    Scenario,
    ScenarioError,
    area_local_ned,
    load_scenario_area,
    plan,
    survey_waypoints,
    trigger_distance_m,
)
from flightstack.survey.vehicle import busy_ports, check_ports, port_free


def test_the_default_scenario_is_a_hectare_near_dire_dawa_at_30_m():
    s = Scenario()
    area = load_scenario_area(s)
    local = area_local_ned(area, DEFAULT_HOME)
    assert 0.9e4 < local.area < 1.2e4  # m²
    survey = plan(s, area, DEFAULT_HOME)
    assert survey.settings.alt_m == 30.0
    # 50 % front overlap: every ground point in two frames along the track.
    along = DEFAULT_CAMERA.footprint_m(30.0)[1]
    assert trigger_distance_m(s) == pytest.approx(along / 2)
    wps = survey_waypoints(survey, DEFAULT_HOME)
    assert all(w.pos_ned_m[2] == pytest.approx(-30.0, abs=0.01) for w in wps)
    assert 500 < survey.path.length_m < 1200


def test_the_survey_heading_is_the_one_nearer_the_vehicle():
    s = Scenario()
    survey = plan(s, load_scenario_area(s), DEFAULT_HOME)
    a = survey_waypoints(survey, DEFAULT_HOME, 0.0)[0].yaw_rad
    b = survey_waypoints(survey, DEFAULT_HOME, math.pi)[0].yaw_rad
    assert abs(math.remainder(a - b, 2 * math.pi)) == pytest.approx(math.pi)
    assert abs(math.remainder(a - 0.0, 2 * math.pi)) <= math.pi / 2 + 1e-9


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"type": "Polygon", "coordinates": [[[41.85, 9.6], [41.851, 9.6]]]}', "ring"),
        ("not json at all", ""),
        ('{"type": "Point", "coordinates": [41.85, 9.6]}', ""),
    ],
)
def test_malformed_areas_are_one_clear_error(tmp_path, text, message):
    path = tmp_path / "area.geojson"
    path.write_text(text)
    with pytest.raises(ScenarioError, match="--area") as info:
        load_scenario_area(Scenario(area_file=path))
    assert message in str(info.value)


def test_a_missing_area_file_names_it(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario_area(Scenario(area_file=tmp_path / "nope.kml"))


def test_an_area_far_from_home_is_refused(tmp_path):
    path = tmp_path / "far.geojson"
    path.write_text(
        '{"type": "Polygon", "coordinates": [[[41.95, 9.6], [41.951, 9.6], [41.951, 9.601],'
        " [41.95, 9.601], [41.95, 9.6]]]}"
    )
    s = Scenario(area_file=path)
    with pytest.raises(ScenarioError, match="km from the vehicle's home"):
        plan(s, load_scenario_area(s), DEFAULT_HOME)


def test_scenario_checks_its_numbers():
    with pytest.raises(ScenarioError, match="speedup"):
        Scenario(speedup=0.0)
    with pytest.raises(ScenarioError, match="turbulence"):
        Scenario(turbulence="gale")
    with pytest.raises(ScenarioError, match="inspection altitude"):
        InspectionSettings(alt_m=5.0)


def _route(points):
    wps = [Waypoint((n, e, -30.0), 5.0, 0.0, 0.0) for n, e in points]
    route = WaypointRoute((0.0, 0.0, -30.0), wps, 0.0, 5.0, 2.0)
    return SurveyRoute(route, survey_entries(wps, 8.0))


def test_the_route_mirror_reports_arrivals_and_the_camera_plan():
    r = _route([(10.0, 0.0), (10.0, 40.0), (30.0, 40.0)])
    assert [e.camera_after_m for e in r.entries] == [8.0, None, 0.0]
    assert r.arrivals(0.0) == []
    t, seen = 0.0, []
    while not r.route.finished(t):
        r.route(t)
        seen += [a.index for a in r.arrivals(t)]
        t += 0.1
    r.route(t)
    seen += [a.index for a in r.arrivals(t)]
    assert seen == [0, 1, 2]
    assert r.survey_done_m(np.array([30.0, 40.0])) == pytest.approx(r.survey_length_m)


def test_inserting_an_inspection_keeps_the_mirror_in_step_with_the_route():
    r = _route([(10.0, 0.0), (10.0, 40.0), (30.0, 40.0)])
    r.route(0.01)  # flying to the first waypoint
    assert r.popped == 1
    at = r.first_pending_survey()
    assert at == 1
    extra = [
        RouteEntry(Waypoint((12.0, 5.0, -20.0)), "inspect", 4.0, inspection=0),
        RouteEntry(Waypoint((10.0, 0.0, -30.0)), "return", 8.0, inspection=0),
    ]
    r.insert(at, extra)
    assert [w.pos_ned_m for w in r.route.pending] == [e.waypoint.pos_ned_m for e in r.entries[1:]]
    with pytest.raises(ValueError):
        r.insert(0, extra)


def test_survey_progress_never_goes_back_during_an_inspection():
    r = _route([(10.0, 0.0), (10.0, 40.0), (30.0, 40.0)])
    extra = [
        RouteEntry(Waypoint((20.0, 35.0, -20.0)), "inspect", 4.0, inspection=0),
        RouteEntry(Waypoint((10.0, 40.0, -30.0)), "return", 8.0, inspection=0),
    ]
    t, done, inserted = 0.0, [], False
    while not r.route.finished(t):
        pos = np.asarray(r.route(t).pos_ned_m[:2])
        if not inserted and r.popped == 2 and np.linalg.norm(pos - [10.0, 40.0]) < 0.5:
            r.insert(2, extra)
            inserted = True
        done.append(r.survey_done_m(pos))
        t += 0.05
    assert inserted
    assert (np.diff(done) >= -1e-6).all()
    assert done[-1] == pytest.approx(r.survey_length_m, abs=0.5)


def test_an_inspection_pass_is_a_low_grid_over_the_patch_then_back_up():
    patch = box(40.0, 10.0, 52.0, 30.0)  # N 40-52, E 10-30
    resume = RouteEntry(Waypoint((60.0, 20.0, -30.0), 5.0, 0.0, 0.0), "survey", None, 3)
    settings = InspectionSettings()
    entries = inspection_pass(patch, resume, 0.0, DEFAULT_CAMERA, settings, 0, 8.0)
    grid = [e for e in entries if e.kind == "inspect"]
    assert 2 <= len(grid) <= 2 * settings.max_legs
    wide = inspection_pass(
        patch, resume, 0.0, DEFAULT_CAMERA, InspectionSettings(max_legs=3), 1, 8.0
    )
    # 26 m across with the margins, 15.4 m per leg at 80 %: three legs, six points.
    assert len([e for e in wide if e.kind == "inspect"]) == 6
    assert all(e.waypoint.pos_ned_m[2] == -settings.alt_m for e in grid)
    assert entries[-1].kind == "return" and entries[-1].waypoint.pos_ned_m == (60.0, 20.0, -30.0)
    assert grid[-1].camera_after_m == 8.0  # the survey's distance again on the way back
    assert all(e.camera_after_m < 8.0 for e in grid[:-1])
    lo = np.array([e.waypoint.pos_ned_m[:2] for e in grid])
    assert lo[:, 0].min() <= 40.0 and lo[:, 0].max() >= 52.0  # along the legs: all of it


def _summary(frames, centroid=(50.0, 50.0)):
    poly = Polygon([(0, 0), (1, 0), (1, 1)])
    return PatchSummary(poly, centroid, 10.0, 0.99, tuple(frames), 4)


def test_the_confirmation_rule_needs_two_confident_frames_inside_the_area():
    s = InspectionSettings()
    assert not confirmed(_summary([3]), s)
    assert confirmed(_summary([3, 4]), s)
    area = box(0, 0, 100, 100)
    assert in_area(_summary([3, 4]), area)
    assert not in_area(_summary([3, 4], (150.0, 50.0)), area)


def test_progress_writes_lines_when_not_a_terminal():
    stream = io.StringIO()
    p = Progress(stream, log_period_s=0.0)
    p.update(phase="pattern", survey_pct=42.0, photos=7, battery_pct=88, wind="5 m/s")
    p.message("event")
    text = stream.getvalue()
    assert "survey  42.0 %" in text and "photos 7" in text and "battery 88 %" in text
    assert "\r" not in text and "event\n" in text


def test_a_port_in_use_is_named():
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 14580 + 58))
    try:
        assert not port_free("127.0.0.1", 14580 + 58)
        assert busy_ports(58) == [(14638, "the vehicle's API link")]
        with pytest.raises(ScenarioError, match="UDP 14638"):
            check_ports(58)
    finally:
        holder.close()
    check_ports(58)


def test_a_camera_message_becomes_a_detector_record():
    m = SimpleNamespace(
        image_index=4, time_boot_ms=12_500, time_utc=1_767_225_600_000_000, lat=96_000_000,
        lon=418_500_000, alt=1_230_000, relative_alt=30_000, q=[1.0, 0.0, 0.0, 0.0],
        file_url=b"file:///tmp/frame_00004.jpg\x00\x00", capture_result=1,
    )  # fmt: skip
    r = capture_record(m)
    assert r["image_index"] == 4 and r["time_usec"] == 12_500_000
    assert r["lat_deg"] == pytest.approx(9.6) and r["relative_alt_m"] == pytest.approx(30.0)
    assert r["file_url"] == "file:///tmp/frame_00004.jpg"


def test_a_detour_starts_from_the_survey_waypoint_nearest_the_patch():
    # Transects north and south: a patch seen near the start of the first is inspected
    # from the bottom of the second, not by flying back from the top of the first.
    r = _route([(0.0, 0.0), (100.0, 0.0), (100.0, 10.0), (0.0, 10.0), (0.0, 20.0)])
    r.route(0.01)
    r.route(30.0)  # flying up the first transect
    assert r.popped == 2
    at, resume = r.detour_point((5.0, 2.0), 4)
    assert resume.survey_index == 3 and at == 4
    at, resume = r.detour_point((95.0, 2.0), 4)
    assert resume.survey_index == 1 and at == 2


def test_a_new_run_replaces_only_an_earlier_runs_products(tmp_path):
    from flightstack.survey.out_dir import RUN_MARKER, OutDirError, prepare_out_dir

    out = tmp_path / "report"
    assert prepare_out_dir(out) == []
    assert (out / RUN_MARKER).is_file()
    (out / "flight").mkdir()
    (out / "flight" / "flight.csv").write_text("old flight\n")
    (out / "summary.json").write_text("{}\n")
    (out / "notes.txt").write_text("the user's own file\n")
    assert sorted(prepare_out_dir(out)) == ["flight", "summary.json"]
    assert not (out / "flight").exists() and (out / "notes.txt").is_file()

    foreign = tmp_path / "photos"
    (foreign / "frames").mkdir(parents=True)
    with pytest.raises(OutDirError, match="frames from something other than a survey"):
        prepare_out_dir(foreign)
    assert (foreign / "frames").is_dir()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_started_vehicle_ends_when_the_survey_process_dies(tmp_path):
    # A parent that starts a long-lived child the survey's way, then dies by SIGKILL.
    script = (
        "import sys, time; from pathlib import Path;"
        "from flightstack.survey.vehicle import VehicleProcess;"
        "v = VehicleProcess.start([sys.executable, '-c', 'import time; time.sleep(60)'],"
        f" Path({str(tmp_path / 'v.log')!r})); print(v.pid, flush=True); time.sleep(60)"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _alive(child):
        time.sleep(0.05)
    assert not _alive(child)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by init) counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False
