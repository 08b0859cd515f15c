"""Survey and pattern planning subcommands (``mission plan ...``).

``mission plan survey AREA -o survey.plan``, ``mission plan helix``, ``mission plan bowtie``
and ``mission plan waypoints``: each writes a QGC ``.plan``, prints a readable summary and,
with ``--json``, ends with one JSON object line. Bad input is one line on stderr and exit
code 1 (usage errors: argparse's 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from flightstack.camera import CAMERAS, Camera, CameraError, camera_by_name
from flightstack.geodetic import DEFAULT_HOME, Home, geodetic_to_ned
from flightstack.reference import BowTie, Helix
from mission import export
from mission.area import AreaError, load_area
from mission.coverage import survey_stats
from mission.patterns import (
    PatternError,
    bowtie_speed_mps,
    bowtie_waypoints_ned,
    geodetic_waypoints_ned,
    helix_speed_mps,
    helix_waypoints_ned,
    pattern_plan,
    sample_spacing_m,
)
from mission.plan import Plan, PlanError, write_plan
from mission.survey import (
    Entry,
    SurveyError,
    SurveySettings,
    altitude_for_gsd,
    plan_survey,
)

#: What a PX4 flight controller stores (navigation.h NUM_MISSIONS_SUPPORTED; the SITL
#: vehicle, like PX4 SITL, holds 65534).
VEHICLE_MAX_ITEMS = 2000
_ENTRIES = {"top-left": Entry.TOP_LEFT, "top-right": Entry.TOP_RIGHT,
            "bottom-left": Entry.BOTTOM_LEFT, "bottom-right": Entry.BOTTOM_RIGHT}  # fmt: skip
_ERRORS = (AreaError, SurveyError, PlanError, CameraError, PatternError, export.ExportError)


class _InputError(ValueError):
    pass


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add these subcommands to the ``mission`` parser."""
    plan = subparsers.add_parser(
        "plan", help="plan a survey or a test pattern into a QGC .plan file",
        description="Plan a survey or a test pattern into a QGC .plan file.",
    )  # fmt: skip
    sub = plan.add_subparsers(dest="pattern", metavar="PATTERN")
    plan.set_defaults(func=lambda args: _usage(plan))

    survey = sub.add_parser(
        "survey", help="camera-spaced transects over an area (GeoJSON, KML or .plan)",
        description="Lawn-mower survey of AREA (holes are no-fly zones) at the camera's "
        "overlaps; writes a QGC .plan with the survey as a ComplexItem.",
    )  # fmt: skip
    survey.add_argument("area", metavar="AREA", help="GeoJSON, KML or QGC .plan with a polygon")
    _common(survey, default_output="survey.plan")
    alt = survey.add_mutually_exclusive_group()
    alt.add_argument("--alt", type=float, metavar="M", help="altitude above ground (default 30)")
    alt.add_argument("--gsd-cm", type=float, metavar="G", help="target GSD; sets the altitude")
    survey.add_argument("--speed", type=float, default=5.0, metavar="MPS", help="default 5")
    survey.add_argument(
        "--camera", metavar="NAME",
        help="camera preset: " + ", ".join(repr(c.name) for c in CAMERAS.values()),
    )  # fmt: skip
    survey.add_argument("--sensor-mm", type=float, nargs=2, metavar=("W", "H"))
    survey.add_argument("--focal-mm", type=float, metavar="F")
    survey.add_argument("--image-px", type=int, nargs=2, metavar=("W", "H"))
    survey.add_argument("--portrait", action="store_true", help="image height across track")
    survey.add_argument("--front-overlap", type=float, default=70.0, metavar="PCT")
    survey.add_argument("--side-overlap", type=float, default=70.0, metavar="PCT")
    survey.add_argument(
        "--angle", default="auto", metavar="DEG",
        help="transect direction, degrees clockwise from north, or 'auto' (default)",
    )  # fmt: skip
    survey.add_argument("--turnaround-m", type=float, default=10.0, metavar="M")
    survey.add_argument("--entry", choices=["auto", *_ENTRIES], default="auto",
                        help="start corner (default: the one nearest home)")  # fmt: skip
    survey.add_argument("--hover-capture", action="store_true",
                        help="stop, hold 4 s and capture at each photo point")  # fmt: skip
    survey.add_argument(
        "--no-turnaround-trigger",
        action="store_true",
        help="trigger only along the transects (QGC: CameraTriggerInTurnAround)",
    )
    survey.add_argument("--nofly-margin-m", type=float, default=2.0, metavar="M",
                        help="clearance kept from the area's holes (default 2)")  # fmt: skip
    survey.add_argument("--no-footprints", action="store_true",
                        help="leave the photo footprints out of --geojson/--kml")  # fmt: skip
    survey.set_defaults(func=_survey)

    helix = sub.add_parser("helix", help="the thesis's climbing circle (§5.1)")
    _common(helix, default_output="helix.plan")
    _centre(helix)
    helix.add_argument("--radius-m", type=float, default=3.0)
    helix.add_argument("--period-s", type=float, default=20.0)
    helix.add_argument("--climb-mps", type=float, default=0.2)
    helix.add_argument("--turns", type=float, default=2.0)
    helix.add_argument("--points-per-turn", type=int, default=24)
    helix.set_defaults(func=_helix)

    bowtie = sub.add_parser("bowtie", help="the thesis's bow-tie / figure-eight (§5.2)")
    _common(bowtie, default_output="bowtie.plan")
    _centre(bowtie)
    bowtie.add_argument("--half-length-m", type=float, default=4.0)
    bowtie.add_argument("--half-width-m", type=float, default=2.0)
    bowtie.add_argument("--period-s", type=float, default=24.0)
    bowtie.add_argument("--loops", type=float, default=1.0)
    bowtie.add_argument("--points-per-loop", type=int, default=32)
    bowtie.set_defaults(func=_bowtie)

    wps = sub.add_parser("waypoints", help="a plain list of waypoints")
    _common(wps, default_output="waypoints.plan")
    wps.add_argument("points", nargs="+", metavar="LAT,LON[,ALT]",
                     help="waypoints; ALT above home defaults to --alt")  # fmt: skip
    wps.add_argument("--alt", type=float, default=10.0, metavar="M", help="default 10")
    wps.add_argument("--speed", type=float, metavar="MPS")
    wps.add_argument("--hold-s", type=float, default=0.0)
    wps.add_argument("--no-rtl", action="store_true", help="end at the last waypoint")
    wps.set_defaults(func=_waypoints)


def _common(p: argparse.ArgumentParser, default_output: str) -> None:
    p.add_argument("-o", "--output", default=default_output, metavar="PLAN",
                   help=f"the .plan file to write (default {default_output})")  # fmt: skip
    p.add_argument(
        "--home",
        metavar="LAT,LON[,ALT]",
        help="planned home; ALT AMSL (default: the project's home near Dire Dawa)",
    )
    p.add_argument("--geojson", metavar="FILE", help="also write the path as GeoJSON")
    p.add_argument("--kml", metavar="FILE", help="also write the path as KML")
    p.add_argument("--json", action="store_true", help="end with one JSON object line")


def _centre(p: argparse.ArgumentParser) -> None:
    p.add_argument("--centre", "--center", dest="centre", metavar="LAT,LON",
                   help="pattern centre (default: home)")  # fmt: skip
    p.add_argument("--alt", type=float, default=10.0, metavar="M",
                   help="altitude above home of the centre (default 10)")  # fmt: skip


def _usage(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def _run(args: argparse.Namespace, body: Any) -> int:
    try:
        return int(body(args))
    except _ERRORS as exc:
        print(f"mission plan: error: {exc}", file=sys.stderr)
        return 1
    except _InputError as exc:
        print(f"mission plan: error: {exc}", file=sys.stderr)
        return 1


def _numbers(text: str, option: str, counts: tuple[int, ...]) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise _InputError(f"{option} {text!r}: expected numbers separated by commas") from None
    if len(values) not in counts or not all(math.isfinite(v) for v in values):
        want = " or ".join(str(c) for c in counts)
        raise _InputError(f"{option} {text!r}: expected {want} finite numbers")
    return values


def _home(args: argparse.Namespace) -> Home:
    if not args.home:
        return DEFAULT_HOME
    v = _numbers(args.home, "--home", (2, 3))
    try:
        return Home(v[0], v[1], v[2] if len(v) == 3 else DEFAULT_HOME.alt_m)
    except ValueError as exc:
        raise _InputError(f"--home {args.home!r}: {exc}") from None


def _camera(args: argparse.Namespace) -> Camera:
    custom = (args.sensor_mm, args.focal_mm, args.image_px)
    if any(v is not None for v in custom):
        if args.camera:
            raise _InputError("give either --camera or --sensor-mm/--focal-mm/--image-px")
        if any(v is None for v in custom):
            raise _InputError("a custom camera needs all of --sensor-mm W H, --focal-mm F, "
                              "--image-px W H")  # fmt: skip
        return Camera("Custom Camera", args.sensor_mm[0], args.sensor_mm[1], args.focal_mm,
                      args.image_px[0], args.image_px[1])  # fmt: skip
    return camera_by_name(args.camera) if args.camera else camera_by_name("SITL survey 2K")


def _finite(name: str, value: float | None) -> None:
    if value is not None and not math.isfinite(value):
        raise _InputError(f"{name} must be a finite number, got {value!r}")


def _survey(args: argparse.Namespace) -> int:
    return _run(args, _survey_body)


def _survey_body(args: argparse.Namespace) -> int:
    camera = _camera(args)
    for name in ("alt", "gsd_cm", "speed", "front_overlap", "side_overlap", "turnaround_m"):
        _finite(f"--{name.replace('_', '-')}", getattr(args, name))
    if args.gsd_cm is not None:
        alt = altitude_for_gsd(camera, args.gsd_cm)
    else:
        alt = 30.0 if args.alt is None else args.alt
    if args.angle.strip().lower() == "auto":
        angle = None
    else:
        try:
            angle = float(args.angle)
        except ValueError:
            raise _InputError(f"--angle {args.angle!r}: expected degrees or 'auto'") from None
    settings = SurveySettings(
        camera=camera,
        alt_m=alt,
        speed_mps=args.speed,
        front_overlap_pct=args.front_overlap,
        side_overlap_pct=args.side_overlap,
        angle_deg=angle,
        turnaround_m=args.turnaround_m,
        entry=None if args.entry == "auto" else _ENTRIES[args.entry],
        hover_capture=args.hover_capture,
        trigger_in_turnaround=not args.no_turnaround_trigger,
        landscape=not args.portrait,
        nofly_margin_m=args.nofly_margin_m,
    )
    home = _home(args)
    area = load_area(args.area)
    survey = plan_survey(area, settings, home)
    stats = survey_stats(survey.area.local(), survey.path, settings, survey.home_ne_m)
    write_plan(survey.plan, args.output)
    if args.geojson or args.kml:
        geometry = export.from_survey(survey, with_footprints=not args.no_footprints)
        if args.geojson:
            export.write_geojson(geometry, args.geojson)
        if args.kml:
            export.write_kml(geometry, args.kml)
    items = len(survey.plan.items)
    trigger_interval_s = stats.trigger_m / settings.speed_mps
    lines = [
        f"survey of {area.source}: {stats.area_m2:,.0f} m² ({stats.area_m2 / 1e4:.2f} ha), "
        f"{area.holes} no-fly hole(s)",
        f"camera {camera.name}: {stats.gsd_cm:.2f} cm/px at {settings.alt_m:.1f} m AGL, "
        f"footprint {stats.footprint_side_m:.1f} × {stats.footprint_front_m:.1f} m",
        f"grid {stats.angle_deg:.1f}° from north, entry {survey.path.entry.name.lower()}, "
        f"{stats.cells} cell(s), {stats.transects} transects {stats.spacing_m:.2f} m apart",
        f"camera every {stats.trigger_m:.2f} m ({trigger_interval_s:.2f} s at "
        f"{settings.speed_mps:g} m/s)" + (", hover-and-capture" if settings.hover_capture else ""),
        f"{stats.photos} photos, coverage {stats.coverage_pct:.2f} %",
        f"path {stats.path_m / 1000:.2f} km ({stats.mission_path_m / 1000:.2f} km from home and "
        f"back), flight time {_hms(stats.flight_time_s)}, {stats.battery_wh:.0f} Wh "
        f"(~{stats.batteries} pack(s))",
        f"wrote {args.output}: {items} mission items",
    ]
    if items > VEHICLE_MAX_ITEMS:
        lines.append(
            f"warning: {items} items exceed the {VEHICLE_MAX_ITEMS} a PX4 flight controller "
            "stores; split the area for real vehicles"
        )
    if trigger_interval_s < 1.0:
        lines.append(f"warning: the camera must shoot every {trigger_interval_s:.2f} s")
    print("\n".join(lines))
    if args.json:
        out: dict[str, Any] = {**stats.as_dict(), "alt_m": settings.alt_m,
                               "speed_mps": settings.speed_mps, "items": items,
                               "entry": int(survey.path.entry), "plan": args.output}  # fmt: skip
        print(json.dumps(out))
    return 0


def _hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _centre_ned(args: argparse.Namespace, home: Home) -> tuple[float, float, float]:
    _finite("--alt", args.alt)
    if not args.centre:
        return (0.0, 0.0, -args.alt)
    v = _numbers(args.centre, "--centre", (2,))
    try:
        n, e, _ = geodetic_to_ned(v[0], v[1], home.alt_m, home)
    except ValueError as exc:
        raise _InputError(f"--centre {args.centre!r}: {exc}") from None
    return (float(n), float(e), -args.alt)


def _finish_pattern(args: argparse.Namespace, plan: Plan, name: str, extra: dict[str, Any]) -> int:
    write_plan(plan, args.output)
    geometry = export.from_plan(plan, name)
    if args.geojson:
        export.write_geojson(geometry, args.geojson)
    if args.kml:
        export.write_kml(geometry, args.kml)
    pts = geometry.path_lonlatalt
    waypoints = sum(1 for i in plan.items if i.command == 16)
    print(f"{name}: {waypoints} waypoints, " + ", ".join(f"{k} {v:.3g}" for k, v in extra.items()
          if isinstance(v, float)))  # fmt: skip
    print(f"wrote {args.output}: {len(plan.items)} mission items")
    if args.json:
        print(json.dumps({"pattern": name, "items": len(plan.items), "waypoints": waypoints,
                          "points": len(pts), "plan": args.output, **extra}))  # fmt: skip
    return 0


def _helix(args: argparse.Namespace) -> int:
    def body(args: argparse.Namespace) -> int:
        home = _home(args)
        try:
            helix = Helix(_centre_ned(args, home), args.radius_m, args.period_s, args.climb_mps)
        except ValueError as exc:
            raise PatternError(f"helix: {exc}") from None
        pts = helix_waypoints_ned(helix, args.turns, args.points_per_turn)
        speed = helix_speed_mps(helix)
        plan = pattern_plan(pts, home, speed, acceptance_m=max(0.2, 0.3 * sample_spacing_m(pts)))
        top = float(-pts[:, 2].min())
        return _finish_pattern(args, plan, "helix", {"speed_mps": speed, "top_alt_m": top,
                                                     "radius_m": args.radius_m})  # fmt: skip

    return _run(args, body)


def _bowtie(args: argparse.Namespace) -> int:
    def body(args: argparse.Namespace) -> int:
        home = _home(args)
        try:
            bt = BowTie(_centre_ned(args, home), args.half_length_m, args.half_width_m,
                        args.period_s)  # fmt: skip
        except ValueError as exc:
            raise PatternError(f"bow-tie: {exc}") from None
        pts = bowtie_waypoints_ned(bt, args.loops, args.points_per_loop)
        speed = bowtie_speed_mps(bt)
        plan = pattern_plan(pts, home, speed, acceptance_m=max(0.2, 0.3 * sample_spacing_m(pts)))
        return _finish_pattern(args, plan, "bowtie", {"speed_mps": speed,
                                                      "alt_m": float(args.alt)})  # fmt: skip

    return _run(args, body)


def _waypoints(args: argparse.Namespace) -> int:
    def body(args: argparse.Namespace) -> int:
        home = _home(args)
        _finite("--alt", args.alt)
        points = []
        for text in args.points:
            v = _numbers(text, "waypoint", (2, 3))
            points.append((v[0], v[1], v[2] if len(v) == 3 else args.alt))
        pts = geodetic_waypoints_ned(points, home)
        plan = pattern_plan(pts, home, args.speed, hold_s=args.hold_s,
                            return_to_launch=not args.no_rtl)  # fmt: skip
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0
        return _finish_pattern(args, plan, "waypoints", {"path_m": length})

    return _run(args, body)
