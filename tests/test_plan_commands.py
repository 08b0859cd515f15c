"""``mission plan ...``: the command line, its bad-input errors, and MAVSDK's importer."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from sitl_process import sitl_vehicle

from flightstack.camera import camera_by_name
from mission.__main__ import main
from mission.area import load_area, parse_geojson
from mission.plan import load_plan
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_store import validate_mission

AREAS = Path(__file__).resolve().parents[1] / "mission" / "areas"
FIELD = str(AREAS / "field_small.kml")
KEYS = ("area_m2", "path_m", "photos", "gsd_cm", "coverage_pct", "flight_time_s")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_survey_json_summary_and_files(capsys, tmp_path):
    plan = tmp_path / "survey.plan"
    gj, kml = tmp_path / "s.geojson", tmp_path / "s.kml"
    code, out, err = run(capsys, "plan", "survey", FIELD, "-o", str(plan), "--json",
                         "--geojson", str(gj), "--kml", str(kml))  # fmt: skip
    assert code == 0, err
    data = last_json(out)
    for key in KEYS:
        assert key in data
    assert data["coverage_pct"] >= 99.5 and data["photos"] > 100
    assert data["area_m2"] == pytest.approx(56_500, rel=1e-3)
    assert "coverage" in out and "wrote" in out  # the readable summary comes first
    loaded = load_plan(plan)
    assert len(loaded.items) == data["items"] and validate_mission(loaded.items) == (0, -1)
    features = json.loads(gj.read_text())["features"]
    kinds = [f["properties"]["kind"] for f in features]
    assert kinds[:2] == ["area", "path"] and kinds.count("footprint") == data["photos"]
    root = ET.fromstring(kml.read_text())
    assert sum(1 for e in root.iter() if e.tag.endswith("Placemark")) == 2 + data["photos"]
    again = load_area(plan)  # the written plan reads back as the same area: holes are fences
    assert (
        again.holes == 1
        and again.geometry.symmetric_difference(load_area(FIELD).geometry).area < 1e-12
    )
    area = parse_geojson(features[0]["geometry"])  # the exported area reads back, hole and all
    assert area.holes == 1 and area.geometry.equals_exact(load_area(FIELD).geometry, 1e-7)


def test_gsd_sets_the_altitude_and_custom_camera(capsys, tmp_path):
    code, out, err = run(capsys, "plan", "survey", FIELD, "-o", str(tmp_path / "a.plan"),
                         "--gsd-cm", "1.5", "--camera", "Sony ILCE-QX1", "--json")  # fmt: skip
    assert code == 0, err
    data = last_json(out)
    assert data["alt_m"] == pytest.approx(camera_by_name("Sony ILCE-QX1").distance_for_gsd_m(0.015))
    assert data["gsd_cm"] == pytest.approx(1.5)
    code, out, err = run(capsys, "plan", "survey", FIELD, "-o", str(tmp_path / "b.plan"),
                         "--sensor-mm", "6.17", "4.63", "--focal-mm", "8",
                         "--image-px", "2048", "1536", "--alt", "40", "--angle", "45",
                         "--entry", "bottom-right", "--json")  # fmt: skip
    assert code == 0, err
    data = last_json(out)
    assert data["angle_deg"] == 45.0 and data["entry"] == 3 and data["alt_m"] == 40.0


def test_hover_capture_and_per_transect_trigger(capsys, tmp_path):
    plan = tmp_path / "h.plan"
    code, out, _ = run(capsys, "plan", "survey", FIELD, "-o", str(plan), "--hover-capture",
                       "--side-overlap", "30", "--front-overlap", "30", "--json")  # fmt: skip
    assert code == 0
    cmds = [i.command for i in load_plan(plan).items]
    assert cmds.count(mi.IMAGE_START_CAPTURE) == last_json(out)["photos"]
    code, _, _ = run(capsys, "plan", "survey", FIELD, "-o", str(plan), "--no-turnaround-trigger")
    assert code == 0
    assert [i.command for i in load_plan(plan).items].count(mi.DO_SET_CAM_TRIGG_DIST) > 2


def _broken(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_bad_input_is_one_line_and_exit_1(capsys, tmp_path):
    bowtie = json.dumps(
        {
            "type": "Polygon",
            "coordinates": [
                [[41.85, 9.60], [41.86, 9.61], [41.86, 9.60], [41.85, 9.61], [41.85, 9.60]]
            ],
        }
    )
    tiny = json.dumps({"type": "Polygon", "coordinates": [
        [[41.85, 9.60], [41.85001, 9.60], [41.85001, 9.60001], [41.85, 9.60]]]})  # fmt: skip
    cases = [
        ([_broken(tmp_path, "x.geojson", bowtie)], "Self-intersection"),
        ([_broken(tmp_path, "e.geojson", '{"type": "Polygon", "coordinates": [[]]}')],
         "distinct vertices"),
        ([_broken(tmp_path, "t.geojson", tiny)], "too small for one transect"),
        ([FIELD, "--side-overlap", "100"], "side overlap 100 %"),
        ([FIELD, "--front-overlap", "120"], "front overlap 120 %"),
        ([FIELD, "--alt", "5"], "below the safe minimum"),
        ([FIELD, "--camera", "Hasselblad"], "unknown camera 'Hasselblad'"),
        ([FIELD, "--sensor-mm", "6", "4"], "needs all of"),
        ([FIELD, "--angle", "steep"], "--angle 'steep'"),
        ([FIELD, "--home", "9.6"], "--home '9.6'"),
        ([FIELD, "--speed", "nan"], "--speed must be a finite"),
        ([_broken(tmp_path, "m.plan", '{"fileType": "Plan", "mission": ')], "not valid JSON"),
        ([_broken(tmp_path, "m.kml", "<kml><Polygon>")], "not valid KML"),
        ([_broken(tmp_path, "g.geojson", '{"type": "Point", "coordinates": [1, 2]}')],
         "'Point' is not an area"),
        ([str(tmp_path / "absent.geojson")], "cannot read"),
    ]  # fmt: skip
    for argv, fragment in cases:
        out_plan = tmp_path / "never.plan"
        code, out, err = run(capsys, "plan", "survey", *argv, "-o", str(out_plan))
        assert code == 1, (argv, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and fragment in lines[0], (argv, err)
        assert not out_plan.exists()


def test_bad_input_from_a_real_process_has_no_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "mission", "plan", "survey", FIELD, "--alt", "3",
         "-o", str(tmp_path / "x.plan")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 1
    assert "Traceback" not in result.stderr and "safe minimum" in result.stderr


def test_patterns_and_waypoints(capsys, tmp_path):
    helix = tmp_path / "helix.plan"
    code, out, err = run(capsys, "plan", "helix", "-o", str(helix), "--alt", "8", "--json",
                         "--geojson", str(tmp_path / "h.geojson"))  # fmt: skip
    assert code == 0, err
    data = last_json(out)
    assert data["pattern"] == "helix" and data["waypoints"] == 49
    assert data["top_alt_m"] == pytest.approx(8 + 0.2 * 40)
    items = load_plan(helix).items
    assert validate_mission(items) == (0, -1)
    assert items[1].command == mi.DO_CHANGE_SPEED
    assert items[1].param2 == pytest.approx(math.hypot(2 * math.pi * 3 / 20, 0.2))
    kml = tmp_path / "b.kml"
    code, out, err = run(capsys, "plan", "bowtie", "-o", str(tmp_path / "b.plan"),
                         "--centre", "9.6005,41.8505", "--kml", str(kml))  # fmt: skip
    assert code == 0, err
    ET.fromstring((tmp_path / "b.kml").read_text())
    wps = tmp_path / "w.plan"
    code, out, err = run(capsys, "plan", "waypoints", "9.601,41.85", "9.601,41.851,20",
                         "--speed", "4", "-o", str(wps), "--json")  # fmt: skip
    assert code == 0, err
    items = load_plan(wps).items
    assert [i.command for i in items] == [22, 178, 16, 16, 20]
    assert (items[2].z, items[3].z) == (10.0, 20.0)
    code, _, err = run(capsys, "plan", "waypoints", "91,41.85", "-o", str(wps))
    assert code == 1 and "waypoint 1" in err
    code, _, err = run(capsys, "plan", "helix", "--radius-m", "-1", "-o", str(wps))
    assert code == 1 and "radius_m" in err


def test_plan_without_pattern_prints_help(capsys):
    code, _, err = run(capsys, "plan")
    assert code == 2 and "survey" in err


# -- MAVSDK's importer and the SITL vehicle (instance 20) ---------------------------------

INSTANCE = 20


def test_mavsdk_imports_the_written_survey_and_the_vehicle_takes_it(capsys, tmp_path):
    os.environ.setdefault("MAVLINK20", "1")
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    plan_path = tmp_path / "survey.plan"
    code, _, err = run(capsys, "plan", "survey", FIELD, "-o", str(plan_path))
    assert code == 0, err
    ours = load_plan(plan_path).items

    async def check() -> None:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(f"udpin://0.0.0.0:{14540 + INSTANCE}")
            drone = await sdk.first_autopilot(timeout_s=20.0)
            assert drone is not None
            mission = MissionRawAsync(drone)
            imported = await mission.import_qgroundcontrol_mission(str(plan_path))
            items = imported.mission_items
            assert len(items) == len(ours)
            for theirs, mine in zip(items, ours, strict=True):
                assert (theirs.seq, theirs.frame, theirs.command, theirs.x, theirs.y) == (
                    mine.seq, mine.frame, mine.command, mine.x, mine.y)  # fmt: skip
                for a, b in ((theirs.param1, mine.param1), (theirs.param4, mine.param4),
                             (theirs.z, mine.z)):  # fmt: skip
                    assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-6)
            await mission.upload_mission(items)
            downloaded = await mission.download_mission()
            assert [(d.command, d.x, d.y) for d in downloaded] == [
                (m.command, m.x, m.y) for m in ours
            ]

    with sitl_vehicle(INSTANCE, 2.0, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL):
        asyncio.run(asyncio.wait_for(check(), 120))
