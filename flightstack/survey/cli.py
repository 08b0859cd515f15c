"""``flightstack survey``: the options, the run, the summary (and ``--json``'s last line)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from flightstack.controllers.catalog import CONTROLLERS
from flightstack.option_types import integer, number, seed
from flightstack.survey.scenario import (
    DEFAULT_WORLD_SEED,
    TURBULENCE,
    InspectionSettings,
    Scenario,
    ScenarioError,
    with_camera,
)


def add_parser(commands: Any) -> None:
    p = commands.add_parser(
        "survey",
        help="the whole job: vehicle, plan, OFFBOARD survey, detection, inspection, report",
        description="Fly a desert-locust survey end to end and write the report (docs/survey.md).",
    )
    p.add_argument(
        "--area",
        type=Path,
        metavar="FILE",
        help="survey area (GeoJSON, KML, .plan); default: the embedded 1 ha field near Dire Dawa",
    )
    p.add_argument(
        "--world-seed",
        type=seed,
        default=DEFAULT_WORLD_SEED,
        metavar="N",
        help=f"seed of the simulated world's locusts (default {DEFAULT_WORLD_SEED})",
    )
    p.add_argument("--wind-mps", type=number(0, 20), default=5.0, help="mean wind, m/s (5)")
    p.add_argument("--wind-dir-deg", type=float, default=270.0, help="wind from, deg (270)")
    p.add_argument("--turbulence", choices=TURBULENCE, default="light")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default="asmc")
    p.add_argument("--airframe", default="iris", help="built-in airframe or TOML file")
    p.add_argument(
        "--speedup",
        type=number(0, 50, strict_low=True),
        default=4.0,
        help="vehicle time / wall time (default 4)",
    )
    p.add_argument("--instance", type=int, default=0, help="SITL instance (ports 14540+I...)")
    p.add_argument(
        "--connect",
        metavar="URL",
        help="fly an already running vehicle at URL "
        "(no vehicle is started; ground truth may be absent)",
    )
    p.add_argument(
        "--connect-timeout",
        type=number(1, 600),
        default=30.0,
        metavar="S",
        help="seconds to wait for the first heartbeat of the --connect vehicle (30); one the "
        "survey starts may take up to 300 s (its first run compiles the simulator)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("survey_out"),
        metavar="DIR",
        help="report folder (default survey_out)",
    )
    p.add_argument("--alt", type=number(10, 120), default=30.0, help="survey altitude AGL, m")
    p.add_argument("--speed", type=number(0.5, 12), default=5.0, help="survey speed, m/s")
    p.add_argument("--front-overlap", type=number(0, 85), default=50.0, help="percent (50)")
    p.add_argument("--side-overlap", type=number(0, 85), default=30.0, help="percent (30)")
    p.add_argument("--camera", default=None, help="camera preset (default: the SITL's 2K)")
    p.add_argument("--weights", type=Path, default=None, help="CNN weights (.pt) to detect with")
    p.add_argument("--seed", type=seed, default=1, help="vehicle noise and turbulence seed")
    p.add_argument(
        "--inspect-alt",
        type=number(10, 120),
        default=20.0,
        help="inspection pass altitude AGL, m (20)",
    )
    p.add_argument(
        "--max-inspections", type=integer(0), default=3, help="inspection passes at most"
    )
    p.add_argument("--no-inspect", action="store_true", help="never insert inspection passes")
    p.add_argument("--json", action="store_true", help="end with one JSON line of figures")
    p.set_defaults(run=run)


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    inspection = InspectionSettings(
        enabled=not args.no_inspect,
        alt_m=args.inspect_alt,
        max_inspections=args.max_inspections,
    )
    scenario = Scenario(
        area_file=args.area,
        world_seed=args.world_seed,
        wind_mps=args.wind_mps,
        wind_dir_deg=args.wind_dir_deg,
        turbulence=args.turbulence,
        controller=args.controller,
        airframe=args.airframe,
        speedup=args.speedup,
        instance=args.instance,
        connect=args.connect,
        connect_timeout_s=args.connect_timeout,
        out_dir=args.out,
        seed=args.seed,
        alt_m=args.alt,
        speed_mps=args.speed,
        front_overlap_pct=args.front_overlap,
        side_overlap_pct=args.side_overlap,
        weights=args.weights,
        inspection=inspection,
    )
    if args.camera:
        scenario = with_camera(scenario, args.camera)
    return replace(scenario)


def print_summary(summary: dict[str, Any], record: dict[str, Any] | None = None) -> None:
    s = summary
    why = s["interrupted"] or s["error"] or s["status"]
    state = "complete" if s["complete"] else f"INCOMPLETE ({why})"
    print(f"survey {state}: {s['vehicle_s']} s of flight in {s['wall_s']} s wall")
    print(
        f"  photos {s['photos']} ({s['failed_photos']} failed), detected {s['detected_frames']}"
        f" ({s['undetected_frames']} left undetected), {s['detections']} positive tiles, "
        f"{s['patches']} infested areas"
    )
    if s["patches"] == 0:
        print("  no locusts were found")
    if s["patch_recall"] is not None:
        precision = "n/a" if s["precision"] is None else f"{100 * s['precision']:.1f} %"
        print(
            f"  patch recall {100 * s['patch_recall']:.1f} % ({s['recalled']}/"
            f"{s['true_patches_scored']}), precision {precision}, geolocation p95 "
            f"{s['geoloc_p95_m']} m (median {s['geoloc_median_m']} m)"
        )
    elif s["true_patches_scored"] == 0:
        print("  no true patch inside the area to score recall against")
    print(
        f"  position RMSE {s['pos_rmse_m']} m (max {s['pos_max_m']} m), attitude RMSE "
        f"{s['att_rmse_deg']} deg, against the {s['metrics_against']}; landed: {s['landed']}"
    )
    print(
        f"  inspections {s['inspections']} ({s['inspected_confirmed']} confirmed by the low pass)"
    )
    for row in (record or {}).get("inspections", []):
        print(
            f"    #{row['inspection']} at N {row['centroid_ne_m'][0]} E {row['centroid_ne_m'][1]}"
            f": low pass {row['low_pass_frames']} frames, {row['low_pass_detections']} tiles, "
            f"density {row['density_per_m2_low_pass']} /m² (true "
            f"{row['true_density_per_m2']})"
        )
    for problem in s["camera_problems"]:
        print(f"  camera: {problem}")
    print(f"  report: {s['report']}")


def run(args: argparse.Namespace) -> int:
    from flightstack.companion.supervisor import StopRequest
    from flightstack.survey.orchestrator import install_signals, run_survey
    from flightstack.survey.progress import Progress
    from flightstack.survey.report import write_report

    try:
        scenario = scenario_from_args(args)
    except ScenarioError as exc:
        print(f"flightstack survey: error: {exc}", file=sys.stderr)
        return 1
    stop = StopRequest()
    restore = install_signals(stop)
    progress = Progress(sys.stderr)
    try:
        try:
            outcome = run_survey(scenario, progress, stop)
        except ScenarioError as exc:
            print(f"flightstack survey: error: {exc}", file=sys.stderr)
            return 1
        summary = write_report(outcome)
    finally:
        restore()
    record = json.loads((outcome.out_dir / "summary.json").read_text())
    print_summary(summary, record)
    if outcome.error:
        print(f"flightstack survey: error: {outcome.error}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    if outcome.complete:
        return 0
    return 130 if outcome.interrupted else 1
