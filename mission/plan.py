"""QGroundControl ``.plan`` files: read them into the vehicle's mission items, and write them.

The format is QGC's (``docs/en/qgc-dev-guide/file_formats/plan.md``; the code writes survey
version 5 and TransectStyleComplexItem version 2). The reading rules are MAVSDK's importer
(``src/mavsdk/plugins/mission_raw/mission_import.cpp``), so a file this module accepts is
one MAVSDK's ``import_qgroundcontrol_mission`` accepts, with the same items:

- top level ``version`` 1, ``mission.version`` 2, ``geoFence`` and ``rallyPoints`` present
  with ``version`` 2 (QGC's ``fileType`` "Plan" is checked too);
- ``SimpleItem``: ``command``, ``frame``, ``params`` (7 entries, ``null`` → NaN),
  ``autoContinue``; param5/6 are lat/lon × 1e7 (rounded) except in MAV_FRAME_MISSION,
  where they are truncated to integers; ``null`` there is 0; z = ``params[6]``;
- ``ComplexItem``: only ``complexItemType`` "survey" version 5, read from its flattened
  ``TransectStyleComplexItem.Items`` (the polygon and camera settings are not replanned);
- items are numbered 0..n-1 and the first is the current one, as MAVSDK marks it.

Stricter than MAVSDK where it would guess: a bad survey sub-item is an error (MAVSDK drops
it silently), ``params`` must have 7 entries, numbers must be finite, lat/lon in range, and
QGC's required ``plannedHomePosition``, ``cruiseSpeed`` and ``hoverSpeed`` must be present.
Every problem raises ``PlanError`` naming the file and the JSON path of the item.

The parsed JSON is kept in ``Plan.raw`` so a writer can round-trip what it does not model
(geofence, rally points, survey settings).

Writing (``write_plan``) is the inverse: ``raw`` is written unchanged while it still
describes the plan's items (so a survey ComplexItem survives read → write → read), else the
items are written as QGC ``SimpleItem`` entries (``SimpleMissionItem::save``: lat/lon back to
degrees, NaN as ``null``, ``Altitude``/``AltitudeMode`` on positioned items).
``plan_from_items`` builds a ``Plan`` from bare items, e.g. a mission downloaded from a
vehicle.
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import astuple, dataclass, field
from pathlib import Path
from typing import Any

from flightstack.files import write_atomically
from sitl.vehicle.mission_items import FRAME_MISSION, GLOBAL_FRAMES, MissionItem

PLAN_FILE_TYPE = "Plan"
PLAN_VERSION = 1
MISSION_VERSION = 2
GEOFENCE_VERSION = 2
RALLY_POINTS_VERSION = 2
SURVEY_COMPLEX_ITEM_TYPE = "survey"
SURVEY_VERSION = 5
#: Scale of param5/6 (lat/lon degrees) into MISSION_ITEM_INT x/y outside the MISSION frame.
LATLON_SCALE = 1e7

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


class PlanError(ValueError):
    """A ``.plan`` file that cannot be read: the message names the file and the item."""


@dataclass(frozen=True)
class Plan:
    """A mission read from a ``.plan`` file.

    ``items`` are the mission as the vehicle stores it (seq 0..n-1, the first current);
    ``planned_home`` is ``(lat_deg, lon_deg, alt_m AMSL)``; speeds are in m/s; ``raw`` is
    the whole parsed JSON document.
    """

    items: tuple[MissionItem, ...]
    planned_home: tuple[float, float, float]
    cruise_speed_mps: float
    hover_speed_mps: float
    raw: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)


def load_plan(path: str | os.PathLike[str]) -> Plan:
    """Read the QGC ``.plan`` file at ``path``; raises ``PlanError`` on any problem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"{p}: cannot read plan file: {exc}") from exc
    return parse_plan(text, source=str(p))


def parse_plan(document: str | bytes | Mapping[str, Any], source: str = "<plan>") -> Plan:
    """Parse a ``.plan`` document (JSON text or an already-decoded mapping)."""
    if isinstance(document, str | bytes | bytearray):
        try:
            raw = json.loads(document, parse_constant=_reject_constant)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PlanError(f"{source}: not valid JSON: {exc}") from exc
        except ValueError as exc:  # from _reject_constant
            raise PlanError(f"{source}: not valid JSON: {exc}") from exc
    else:
        raw = document
    return _Reader(source).plan(raw)


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, where: str, problem: str) -> PlanError:
        return PlanError(
            f"{self.source}: {where}: {problem}" if where else f"{self.source}: {problem}"
        )

    # -- typed access -------------------------------------------------------------

    def obj(self, value: Any, where: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.error(where, f"expected a JSON object, got {_kind(value)}")
        return value

    def key(self, obj: Mapping[str, Any], name: str, where: str) -> Any:
        if name not in obj:
            raise self.error(where, f"missing key {name!r}")
        return obj[name]

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(where, f"expected a number, got {_kind(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise self.error(where, f"expected a finite number, got {value!r}")
        return v

    def integer(self, value: Any, where: str, lo: int, hi: int) -> int:
        v = self.number(value, where)
        if v != math.floor(v):
            raise self.error(where, f"expected an integer, got {value!r}")
        if not lo <= v <= hi:
            raise self.error(where, f"{int(v)} is outside {lo}..{hi}")
        return int(v)

    def version(self, obj: Mapping[str, Any], expected: int, where: str) -> None:
        w = f"{where}.version" if where else "version"
        v = self.key(obj, "version", where or "top level")
        if isinstance(v, bool) or not isinstance(v, int | float) or v != expected:
            raise self.error(w, f"unsupported version {v!r}, expected {expected}")

    # -- document -----------------------------------------------------------------

    def plan(self, raw: Any) -> Plan:
        top = self.obj(raw, "top level")
        file_type = self.key(top, "fileType", "top level")
        if file_type != PLAN_FILE_TYPE:
            raise self.error("fileType", f"expected {PLAN_FILE_TYPE!r}, got {file_type!r}")
        self.version(top, PLAN_VERSION, "")
        for section, expected in (("geoFence", GEOFENCE_VERSION),
                                  ("rallyPoints", RALLY_POINTS_VERSION)):  # fmt: skip
            self.version(self.obj(self.key(top, section, "top level"), section), expected, section)
        mission = self.obj(self.key(top, "mission", "top level"), "mission")
        self.version(mission, MISSION_VERSION, "mission")

        home = self.key(mission, "plannedHomePosition", "mission")
        where = "mission.plannedHomePosition"
        if not isinstance(home, list) or len(home) != 3:
            raise self.error(where, f"expected [lat, lon, alt], got {home!r}")
        lat, lon, alt = (self.number(v, f"{where}[{i}]") for i, v in enumerate(home))
        if not -90.0 <= lat <= 90.0:
            raise self.error(f"{where}[0]", f"latitude {lat} outside [-90, 90]")
        if not -180.0 <= lon <= 180.0:
            raise self.error(f"{where}[1]", f"longitude {lon} outside [-180, 180]")
        cruise = self.number(self.key(mission, "cruiseSpeed", "mission"), "mission.cruiseSpeed")
        hover = self.number(self.key(mission, "hoverSpeed", "mission"), "mission.hoverSpeed")

        items_json = self.key(mission, "items", "mission")
        if not isinstance(items_json, list):
            raise self.error("mission.items", f"expected a list, got {_kind(items_json)}")
        fields: list[dict[str, Any]] = []
        for i, entry in enumerate(items_json):
            where = f"mission.items[{i}]"
            entry = self.obj(entry, where)
            kind = self.key(entry, "type", where)
            if kind == "SimpleItem":
                fields.append(self.simple_item(entry, where))
            elif kind == "ComplexItem":
                fields.extend(self.complex_item(entry, where))
            else:
                raise self.error(f"{where}.type", f"unknown item type {kind!r}")

        items = tuple(
            MissionItem(seq=seq, current=1 if seq == 0 else 0, **f) for seq, f in enumerate(fields)
        )
        return Plan(
            items=items,
            planned_home=(lat, lon, alt),
            cruise_speed_mps=cruise,
            hover_speed_mps=hover,
            raw=dict(top),
        )

    def simple_item(self, entry: Mapping[str, Any], where: str) -> dict[str, Any]:
        command = self.integer(self.key(entry, "command", where), f"{where}.command", 0, 65535)
        frame = self.integer(self.key(entry, "frame", where), f"{where}.frame", 0, 255)
        auto = self.key(entry, "autoContinue", where)
        if not isinstance(auto, bool) and auto not in (0, 1):
            raise self.error(f"{where}.autoContinue", f"expected true/false, got {auto!r}")
        params = self.key(entry, "params", where)
        if not isinstance(params, list) or len(params) != 7:
            raise self.error(f"{where}.params", f"expected a list of 7 params, got {params!r}")
        p = [
            math.nan if v is None else self.number(v, f"{where}.params[{k}]")
            for k, v in enumerate(params)
        ]
        x = self.latlon_int(params[4], p[4], frame, f"{where}.params[4]", 90.0)
        y = self.latlon_int(params[5], p[5], frame, f"{where}.params[5]", 180.0)
        return {
            "frame": frame,
            "command": command,
            "autocontinue": 1 if auto else 0,
            "param1": p[0],
            "param2": p[1],
            "param3": p[2],
            "param4": p[3],
            "x": x,
            "y": y,
            "z": p[6],
        }

    def latlon_int(self, raw: Any, value: float, frame: int, where: str, limit: float) -> int:
        """param5/6 as MISSION_ITEM_INT x/y, by MAVSDK's ``set_int32``."""
        if raw is None:
            return 0
        if frame == FRAME_MISSION:
            v = int(value)  # MAVSDK: static_cast<int32_t>(asFloat()), truncation
        else:
            if frame in GLOBAL_FRAMES and not -limit <= value <= limit:
                name = "latitude" if limit == 90.0 else "longitude"
                raise self.error(where, f"{name} {value} outside [-{limit:g}, {limit:g}]")
            v = round(value * LATLON_SCALE)
        if not _INT32_MIN <= v <= _INT32_MAX:
            raise self.error(where, f"{value} does not fit MISSION_ITEM_INT (int32)")
        return v

    def complex_item(self, entry: Mapping[str, Any], where: str) -> list[dict[str, Any]]:
        kind = self.key(entry, "complexItemType", where)
        if kind != SURVEY_COMPLEX_ITEM_TYPE:
            raise self.error(
                f"{where}.complexItemType",
                f"unsupported complexItemType {kind!r} (only {SURVEY_COMPLEX_ITEM_TYPE!r})",
            )
        self.version(entry, SURVEY_VERSION, where)
        transect = self.obj(
            self.key(entry, "TransectStyleComplexItem", where), f"{where}.TransectStyleComplexItem"
        )
        where_items = f"{where}.TransectStyleComplexItem.Items"
        sub = self.key(transect, "Items", f"{where}.TransectStyleComplexItem")
        if not isinstance(sub, list) or not sub:
            raise self.error(where_items, "expected a non-empty list of survey mission items")
        out = []
        for k, sub_entry in enumerate(sub):
            w = f"{where_items}[{k}]"
            sub_entry = self.obj(sub_entry, w)
            kind = sub_entry.get("type", "SimpleItem")
            if kind != "SimpleItem":
                raise self.error(f"{w}.type", f"expected 'SimpleItem', got {kind!r}")
            out.append(self.simple_item(sub_entry, w))
        return out


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, Mapping):
        return "an object"
    return type(value).__name__


# -- writing --------------------------------------------------------------------------

#: What QGC writes for a multicopter PX4 plan (MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR).
FIRMWARE_TYPE_PX4 = 12
VEHICLE_TYPE_QUADROTOR = 2
#: ``QGroundControlQmlGlobal::AltitudeMode``: 1 relative to home, 2 AMSL, 4 terrain frame.
ALTITUDE_MODE_RELATIVE = 1
ALTITUDE_MODE_ABSOLUTE = 2
ALTITUDE_MODE_TERRAIN_FRAME = 4
_FRAME_GLOBAL_TERRAIN_ALT = 10
_ALTITUDE_MODE_BY_FRAME = {
    0: ALTITUDE_MODE_ABSOLUTE,
    5: ALTITUDE_MODE_ABSOLUTE,
    3: ALTITUDE_MODE_RELATIVE,
    6: ALTITUDE_MODE_RELATIVE,
    _FRAME_GLOBAL_TERRAIN_ALT: ALTITUDE_MODE_TERRAIN_FRAME,
    11: ALTITUDE_MODE_TERRAIN_FRAME,
}
GROUND_STATION = "locust-flightstack"


def empty_document(
    planned_home: tuple[float, float, float], cruise_speed_mps: float, hover_speed_mps: float
) -> dict[str, Any]:
    """A ``.plan`` document with no items, the fields in QGC's order (``PlanMasterController``)."""
    return {
        "fileType": PLAN_FILE_TYPE,
        "geoFence": {"circles": [], "polygons": [], "version": GEOFENCE_VERSION},
        "groundStation": GROUND_STATION,
        "mission": {
            "cruiseSpeed": _json_number(cruise_speed_mps),
            "firmwareType": FIRMWARE_TYPE_PX4,
            "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
            "hoverSpeed": _json_number(hover_speed_mps),
            "items": [],
            "plannedHomePosition": [_json_number(v) for v in planned_home],
            "vehicleType": VEHICLE_TYPE_QUADROTOR,
            "version": MISSION_VERSION,
        },
        "rallyPoints": {"points": [], "version": RALLY_POINTS_VERSION},
        "version": PLAN_VERSION,
    }


def simple_item_json(item: MissionItem, do_jump_id: int, top_level: bool = True) -> dict[str, Any]:
    """One ``SimpleItem`` as QGC's ``SimpleMissionItem::save`` writes it.

    The inverse of the reader: lat/lon back to degrees (``x / 1e7``) outside the MISSION
    frame, NaN params as ``null``. Top-level items with a global frame carry QGC's
    ``Altitude`` / ``AltitudeMode`` / ``AMSLAltAboveTerrain`` (survey sub-items do not, as in
    ``MissionItem::save``).
    """
    if item.frame == FRAME_MISSION:
        p5: float | int = item.x
        p6: float | int = item.y
    else:
        p5, p6 = item.x / LATLON_SCALE, item.y / LATLON_SCALE
    params = [item.param1, item.param2, item.param3, item.param4, p5, p6, item.z]
    out: dict[str, Any] = {}
    if top_level and item.frame in _ALTITUDE_MODE_BY_FRAME:
        out["AMSLAltAboveTerrain"] = None
        out["Altitude"] = _json_param(item.z, item.seq)
        out["AltitudeMode"] = _ALTITUDE_MODE_BY_FRAME[item.frame]
    out.update(
        {
            "autoContinue": bool(item.autocontinue),
            "command": item.command,
            "doJumpId": do_jump_id,
            "frame": item.frame,
            "params": [_json_param(v, item.seq) for v in params],
            "type": "SimpleItem",
        }
    )
    return out


def plan_from_items(
    items: Sequence[MissionItem],
    planned_home: tuple[float, float, float],
    cruise_speed_mps: float = 15.0,
    hover_speed_mps: float = 5.0,
) -> Plan:
    """A ``Plan`` of simple items (e.g. a mission downloaded from a vehicle).

    The items are renumbered 0..n-1 with the first current, as ``load_plan`` numbers them;
    ``raw`` is the document ``write_plan`` will write. Raises ``PlanError`` for values a
    ``.plan`` cannot hold (non-finite params other than NaN, lat/lon out of range).
    """
    doc = empty_document(planned_home, cruise_speed_mps, hover_speed_mps)
    doc["mission"]["items"] = [simple_item_json(item, n + 1) for n, item in enumerate(items)]
    return parse_plan(doc, source="<mission items>")


def plan_document(plan: Plan) -> dict[str, Any]:
    """The JSON document for ``plan``.

    ``plan.raw`` is written as it is when it still describes ``plan`` (so survey
    ComplexItems, geofence and rally points survive a read → write → read); otherwise the
    items are written as simple items, keeping ``raw``'s geofence and rally points.
    """
    if plan.raw:
        try:
            again = parse_plan(plan.raw, source="<plan.raw>")
        except PlanError:
            again = None
        if again is not None and _same_plan(again, plan):
            return copy.deepcopy(plan.raw)
    doc = plan_from_items(
        plan.items, plan.planned_home, plan.cruise_speed_mps, plan.hover_speed_mps
    ).raw
    for section in ("geoFence", "rallyPoints"):
        if isinstance(plan.raw.get(section), Mapping):
            doc[section] = copy.deepcopy(dict(plan.raw[section]))
    return doc


def write_plan(plan: Plan, path: str | os.PathLike[str]) -> None:
    """Write ``plan`` as a QGC ``.plan`` file (atomically: a temporary file, then a rename).

    Raises ``PlanError`` naming the file when it cannot be written; an existing file is
    left as it was.
    """
    text = json.dumps(plan_document(plan), indent=4, allow_nan=False) + "\n"
    try:
        write_atomically(path, text)
    except OSError as exc:
        raise PlanError(f"{path}: cannot write plan file: {exc}") from exc


def _same_plan(a: Plan, b: Plan) -> bool:
    return (
        _items_key(a.items) == _items_key(b.items)
        and a.planned_home == b.planned_home
        and a.cruise_speed_mps == b.cruise_speed_mps
        and a.hover_speed_mps == b.hover_speed_mps
    )


def _items_key(items: Sequence[MissionItem]) -> list[tuple[Any, ...]]:
    """Items compared field by field with NaN equal to NaN."""
    return [
        tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in astuple(i))
        for i in items
    ]


def _json_number(value: float) -> float | int:
    """Integral floats as JSON integers, as QGC writes them (``20``, not ``20.0``)."""
    v = float(value)
    if not math.isfinite(v):
        raise PlanError(f"cannot write {value!r} into a .plan file")
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


def _json_param(value: float | int, seq: int) -> float | int | None:
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, float) and not math.isfinite(value):
        raise PlanError(f"mission item {seq}: {value!r} cannot be written into a .plan file")
    return _json_number(value)
