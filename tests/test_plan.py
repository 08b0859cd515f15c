"""QGC .plan files (mission.plan): the survey_locust.md §1.2 example, errors, writing."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import astuple, replace
from pathlib import Path

import pytest

from mission.plan import (
    Plan,
    PlanError,
    load_plan,
    parse_plan,
    plan_document,
    plan_from_items,
    write_plan,
)
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_store import MissionStore, validate_mission


def simple(command, frame, params, jump):
    return {"type": "SimpleItem", "command": command, "frame": frame, "params": params,
            "autoContinue": True, "doJumpId": jump}  # fmt: skip


EXAMPLE = {
    "fileType": "Plan",
    "version": 1,
    "groundStation": "locust-planner",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "rallyPoints": {"points": [], "version": 2},
    "mission": {
        "version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15,
        "hoverSpeed": 5, "globalPlanAltitudeMode": 1,
        "plannedHomePosition": [18.080, -15.960, 10],
        "items": [
            simple(22, 3, [0, 0, 0, None, 0, 0, 20], 1),
            simple(178, 2, [1, 5, -1, 0, 0, 0, 0], 2),
            {
                "type": "ComplexItem", "complexItemType": "survey", "version": 5, "angle": 0,
                "entryLocation": 0, "flyAlternateTransects": False,
                "splitConcavePolygons": True,
                "polygon": [[18.081, -15.961], [18.081, -15.955], [18.077, -15.955],
                            [18.077, -15.961]],
                "TransectStyleComplexItem": {
                    "version": 2, "TurnAroundDistance": 10, "CameraTriggerInTurnAround": True,
                    "HoverAndCapture": False, "Refly90Degrees": False, "CameraShots": 0,
                    "CameraCalc": {"version": 1, "CameraName": "Manual (no camera specs)",
                                   "DistanceToSurface": 20, "DistanceToSurfaceRelative": True,
                                   "AdjustedFootprintSide": 8.7,
                                   "AdjustedFootprintFrontal": 5.8},
                    "VisualTransectPoints": [[18.081, -15.961], [18.077, -15.961]],
                    "Items": [
                        simple(16, 3, [0, 0, 0, None, 18.081, -15.961, 20], 3),
                        simple(206, 2, [5.8, 0, 1, 0, 0, 0, 0], 4),
                        simple(16, 3, [0, 0, 0, None, 18.077, -15.961, 20], 5),
                        simple(206, 2, [0, 0, 1, 0, 0, 0, 0], 6),
                    ],
                },
            },
            simple(20, 2, [0, 0, 0, 0, 0, 0, 0], 7),
        ],
    },
}  # fmt: skip


@pytest.fixture
def plan_file(tmp_path):
    path = tmp_path / "survey.plan"
    path.write_text(json.dumps(EXAMPLE, indent=2))
    return path


def test_example_plan_loads(plan_file):
    plan = load_plan(plan_file)
    assert isinstance(plan, Plan)
    items = plan.items
    assert [i.seq for i in items] == list(range(7))
    assert [i.current for i in items] == [1, 0, 0, 0, 0, 0, 0]
    assert [i.command for i in items] == [22, 178, 16, 206, 16, 206, 20]
    assert [i.frame for i in items] == [3, 2, 3, 2, 3, 2, 2]
    assert all(i.autocontinue == 1 and i.mission_type == 0 for i in items)
    takeoff, speed, wp1, trig, wp2 = items[:5]
    assert math.isnan(takeoff.param4) and (takeoff.x, takeoff.y, takeoff.z) == (0, 0, 20.0)
    assert (speed.param1, speed.param2, speed.param3) == (1.0, 5.0, -1.0)
    assert (wp1.x, wp1.y, wp1.z) == (180810000, -159610000, 20.0)
    assert (wp2.x, wp2.y) == (180770000, -159610000)
    assert trig.param1 == 5.8 and (trig.x, trig.y) == (0, 0)
    assert plan.planned_home == (18.08, -15.96, 10.0)
    assert (plan.cruise_speed_mps, plan.hover_speed_mps) == (15.0, 5.0)
    assert plan.raw == EXAMPLE


def test_example_plan_is_a_valid_vehicle_mission(plan_file):
    plan = load_plan(plan_file)
    assert validate_mission(plan.items) == (0, -1)
    store = MissionStore()
    store.replace(plan.items)
    assert store.items == plan.items and store.current_seq == 0


def test_mission_frame_params_are_not_scaled():
    doc = copy.deepcopy(EXAMPLE)
    doc["mission"]["items"] = [simple(2000, mi.FRAME_MISSION, [0, 2, 10, 0, 3.9, -2.5, None], 1)]
    (item,) = parse_plan(json.dumps(doc)).items
    assert (item.x, item.y) == (3, -2)  # truncated, as MAVSDK's static_cast<int32_t>
    assert math.isnan(item.z)


def _broken(mutate):
    doc = copy.deepcopy(EXAMPLE)
    mutate(doc)
    return json.dumps(doc)


def _survey_items(doc):
    return doc["mission"]["items"][2]["TransectStyleComplexItem"]["Items"]


@pytest.mark.parametrize(
    ("mutate", "fragments"),
    [
        (lambda d: d["mission"]["items"][3].pop("command"), ["mission.items[3]", "'command'"]),
        (lambda d: d["mission"]["items"][1].update(params="fast"),
         ["mission.items[1].params", "7 params"]),
        (lambda d: d["mission"]["items"][0]["params"].__setitem__(6, "high"),
         ["mission.items[0].params[6]", "expected a number"]),
        (lambda d: d["mission"]["items"][0].update(command=22.5),
         ["mission.items[0].command", "integer"]),
        (lambda d: d["mission"]["items"][2].update(complexItemType="structureScan"),
         ["mission.items[2].complexItemType", "structureScan", "unsupported"]),
        (lambda d: d["mission"]["items"][2].update(version=4),
         ["mission.items[2].version", "4"]),
        (lambda d: _survey_items(d)[1].pop("frame"),
         ["mission.items[2].TransectStyleComplexItem.Items[1]", "'frame'"]),
        (lambda d: d["mission"]["items"][2]["TransectStyleComplexItem"].update(Items=[]),
         ["TransectStyleComplexItem.Items", "non-empty"]),
        (lambda d: _survey_items(d)[0]["params"].__setitem__(4, 95.0),
         ["Items[0].params[4]", "latitude 95"]),
        (lambda d: d["mission"]["items"][1].update(type="Waypoint"),
         ["mission.items[1].type", "Waypoint"]),
        (lambda d: d["mission"]["items"][1].update(autoContinue="yes"),
         ["mission.items[1].autoContinue"]),
        (lambda d: d.update(version=2), ["version", "unsupported version 2"]),
        (lambda d: d.update(fileType="Mission"), ["fileType", "Mission"]),
        (lambda d: d.pop("geoFence"), ["'geoFence'"]),
        (lambda d: d["rallyPoints"].update(version=1), ["rallyPoints.version"]),
        (lambda d: d["mission"].update(version=1), ["mission.version"]),
        (lambda d: d["mission"].pop("plannedHomePosition"), ["'plannedHomePosition'"]),
        (lambda d: d["mission"].update(plannedHomePosition=[1, 2]), ["plannedHomePosition"]),
        (lambda d: d["mission"].update(items={}), ["mission.items", "list"]),
        (lambda d: d["mission"]["items"].__setitem__(0, 7), ["mission.items[0]", "object"]),
    ],
)  # fmt: skip
def test_plan_errors_name_the_problem(mutate, fragments):
    with pytest.raises(PlanError) as exc:
        parse_plan(_broken(mutate), source="x.plan")
    message = str(exc.value)
    assert message.startswith("x.plan: ")
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.parametrize("text", ['{"fileType": "Plan", ', "[1, 2", "", '{"version": NaN}'])
def test_bad_json(text):
    with pytest.raises(PlanError, match=r"x\.plan"):
        parse_plan(text, source="x.plan")


def test_overflowing_number_is_refused():
    text = json.dumps(EXAMPLE).replace("[0, 0, 0, null, 0, 0, 20]", "[0, 0, 0, null, 0, 0, 1e999]")
    with pytest.raises(PlanError, match=r"mission.items\[0\].params\[6\]: expected a finite"):
        parse_plan(text)


def test_top_level_must_be_an_object():
    with pytest.raises(PlanError, match="top level: expected a JSON object"):
        parse_plan("[]", source="x.plan")


def test_unreadable_file(tmp_path):
    with pytest.raises(PlanError, match="cannot read"):
        load_plan(tmp_path / "missing.plan")
    bad = tmp_path / "bad.plan"
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(PlanError, match=r"bad\.plan"):
        load_plan(bad)


def test_empty_mission_is_fine():
    doc = copy.deepcopy(EXAMPLE)
    doc["mission"]["items"] = []
    assert parse_plan(json.dumps(doc)).items == ()


def test_parse_accepts_a_decoded_document():
    assert len(parse_plan(copy.deepcopy(EXAMPLE)).items) == 7


# -- writing (write_plan, plan_from_items) -------------------------------------------------

AREAS = Path(__file__).resolve().parents[1] / "mission" / "areas"


def _key(items):
    return [tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in astuple(i))
            for i in items]  # fmt: skip


def _same(a: Plan, b: Plan) -> None:
    assert _key(a.items) == _key(b.items)
    assert (a.planned_home, a.cruise_speed_mps, a.hover_speed_mps) == (
        b.planned_home, b.cruise_speed_mps, b.hover_speed_mps)  # fmt: skip


def test_read_write_read_is_lossless_and_keeps_the_survey(plan_file, tmp_path):
    plan = load_plan(plan_file)
    out = tmp_path / "again.plan"
    write_plan(plan, out)
    again = load_plan(out)
    _same(plan, again)
    assert again.raw == EXAMPLE  # the ComplexItem, geofence and rally points survive


def test_survey_plan_round_trip(tmp_path):
    from mission.area import load_area
    from mission.survey import SurveySettings, plan_survey

    survey = plan_survey(load_area(AREAS / "field_small.kml"), SurveySettings())
    first = tmp_path / "a.plan"
    write_plan(survey.plan, first)
    one = load_plan(first)
    _same(survey.plan, one)
    second = tmp_path / "b.plan"
    write_plan(one, second)
    assert first.read_text() == second.read_text()
    doc = json.loads(first.read_text())
    complex_item = doc["mission"]["items"][2]
    transect = complex_item["TransectStyleComplexItem"]
    versions = (complex_item["version"], transect["version"], transect["CameraCalc"]["version"])
    assert versions == (5, 2, 1)
    assert doc["geoFence"]["polygons"][0]["inclusion"] is False  # the hole, as a no-fly fence


def test_plan_from_items_round_trip(tmp_path):
    items = [
        mi.MissionItem(7, mi.FRAME_GLOBAL_RELATIVE_ALT, 22, 0, 1, 0.0, 0.0, 0.0, math.nan,
                       96000000, 418500000, 12.5),
        mi.MissionItem(8, mi.FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 1, 1, 2.0, 1.0, 0.0, 45.0,
                       -96000011, -418500019, 12.5),
        mi.MissionItem(9, mi.FRAME_MISSION, 206, 0, 0, 5.2, 0.0, 1.0, 0.0, 3, -2, math.nan),
        mi.MissionItem(10, mi.FRAME_GLOBAL, 16, 0, 1, 0.0, 0.0, 0.0, math.nan, 1, 2, 1230.0),
        mi.MissionItem(11, mi.FRAME_MISSION, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0),
    ]  # fmt: skip
    plan = plan_from_items(items, (9.6, 41.85, 1200.0), 12.0, 4.5)
    assert [i.seq for i in plan.items] == list(range(5))
    assert [i.current for i in plan.items] == [1, 0, 0, 0, 0]
    renumbered = [replace(i, seq=k, current=int(k == 0)) for k, i in enumerate(items)]
    assert _key(plan.items) == _key(renumbered)
    out = tmp_path / "download.plan"
    write_plan(plan, out)
    again = load_plan(out)
    _same(plan, again)
    assert (again.cruise_speed_mps, again.hover_speed_mps) == (12.0, 4.5)
    assert validate_mission(again.items)[0] == 0


def test_changed_items_are_written_as_simple_items_keeping_the_fences(plan_file):
    plan = load_plan(plan_file)
    moved = replace(plan, items=plan.items[:2])
    doc = plan_document(moved)
    assert [i["type"] for i in doc["mission"]["items"]] == ["SimpleItem", "SimpleItem"]
    assert doc["geoFence"] == EXAMPLE["geoFence"]
    _same(parse_plan(doc), moved)


def test_write_errors(tmp_path, plan_file):
    plan = load_plan(plan_file)
    with pytest.raises(PlanError, match="cannot write"):
        write_plan(plan, tmp_path / "missing" / "x.plan")
    target = tmp_path / "keep.plan"
    target.write_text("old")
    bad = mi.MissionItem(0, 3, 16, 1, 1, math.inf, 0.0, 0.0, 0.0, 1, 1, 10.0)
    with pytest.raises(PlanError, match="inf"):
        write_plan(replace(plan, items=(bad,), raw={}), target)
    assert target.read_text() == "old"
    with pytest.raises(PlanError, match="latitude"):
        plan_from_items([mi.MissionItem(0, 3, 16, 1, 1, 0, 0, 0, 0, 950_000_000, 0, 10.0)],
                        (0.0, 0.0, 0.0))  # fmt: skip
