"""Survey planner benchmark: plan the 1 km² concave area with a hole at 30 m AGL.

Figures: the wall time of ``plan_survey`` (automatic grid angle, items and .plan document;
best and median of ``--repeat`` runs), of the coverage statistics, the achieved coverage,
and the path length against the best a brute-force sweep over grid angles finds (every
``--sweep-step`` degrees, the same planner at fixed angles). With ``--fly``, the SITL
vehicle (in-process, no sockets) also flies a small survey planned the same way, and the
photos the planner predicts are compared with the images the vehicle's camera trigger took
(about a minute). Last line: one JSON object.

    .venv/bin/python tools/bench_planner.py [--repeat 5] [--sweep-step 1] [--fly]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from mission.area import area_from_lonlat, load_area
from mission.coverage import photos, survey_stats
from mission.survey import SurveySettings, plan_path, plan_survey

ROOT = Path(__file__).resolve().parents[1]
AREA = ROOT / "mission" / "areas" / "wadi_bend_1km2.geojson"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--sweep-step", type=float, default=1.0, help="degrees")
    parser.add_argument("--alt", type=float, default=30.0)
    parser.add_argument("--fly", action="store_true", help="also fly a small survey in the SITL")
    args = parser.parse_args(argv)

    area = load_area(AREA)
    settings = SurveySettings(alt_m=args.alt)
    plan_survey(area, settings)  # warm-up: imports, numpy and shapely first calls
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        survey = plan_survey(area, settings)
        times.append(time.perf_counter() - t0)
    local = area.local()
    t0 = time.perf_counter()
    stats = survey_stats(local, survey.path, settings, survey.home_ne_m)
    stats_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    angles = np.arange(0.0, 180.0, args.sweep_step)
    sweep = [
        plan_path(local, SurveySettings(alt_m=args.alt, angle_deg=float(a)), survey.home_ne_m)
        for a in angles
    ]
    sweep_s = time.perf_counter() - t0
    lengths = [p.length_m for p in sweep]
    best = int(np.argmin(lengths))
    path_vs_best = 100.0 * (survey.path.length_m / lengths[best] - 1.0)

    print(f"area {stats.area_m2:,.0f} m², {area.holes} hole(s), {args.alt:g} m AGL, "
          f"spacing {stats.spacing_m:.2f} m, trigger {stats.trigger_m:.2f} m")  # fmt: skip
    print(f"plan_survey: best {min(times):.3f} s, median {statistics.median(times):.3f} s "
          f"over {args.repeat} runs; {len(survey.plan.items)} items")  # fmt: skip
    print(
        f"statistics: {stats_s:.3f} s; {stats.photos} photos, coverage {stats.coverage_pct:.3f} %"
    )
    print(f"auto angle {survey.path.angle_deg:.2f}°: path {survey.path.length_m / 1000:.3f} km; "
          f"sweep best {angles[best]:.1f}°: {lengths[best] / 1000:.3f} km "
          f"({path_vs_best:+.2f} %), sweep of {len(angles)} angles in {sweep_s:.1f} s")  # fmt: skip
    flown = _fly() if args.fly else {}
    print(
        json.dumps(
            {
                **flown,
                "plan_1km2_s": round(min(times), 4),
                "plan_1km2_median_s": round(statistics.median(times), 4),
                "stats_s": round(stats_s, 4),
                "coverage_pct": round(stats.coverage_pct, 4),
                "path_vs_best_pct": round(path_vs_best, 3),
                "path_m": round(survey.path.length_m, 1),
                "best_sweep_path_m": round(lengths[best], 1),
                "area_m2": round(stats.area_m2, 1),
                "photos": stats.photos,
                "items": len(survey.plan.items),
            }
        )
    )
    return 0


def _fly() -> dict[str, float | int | bool]:
    """Fly a 44 m × 33 m survey with a hole at 15 m AGL on the in-process SITL vehicle."""
    from sitl.mavlink.server import VehicleServer
    from sitl.pacing import Pacer
    from sitl.runner import VehicleRunner, fly_plan
    from sitl.vehicle.simulator import Simulator, SimulatorConfig

    area = area_from_lonlat(
        [(41.8502, 9.6002), (41.8506, 9.6002), (41.8506, 9.6005), (41.8502, 9.6005)],
        [[(41.8503, 9.6003), (41.8504, 9.6003), (41.8504, 9.6004)]],
    )
    settings = SurveySettings(alt_m=15.0, side_overlap_pct=40.0, front_overlap_pct=40.0)
    survey = plan_survey(area, settings)
    predicted = len(photos(survey.path, settings))
    sim = Simulator(SimulatorConfig())
    shots: list[int] = []
    navigator = sim.autopilot.navigator
    shoot = navigator._shoot  # count the vehicle's camera triggers as they happen

    def counting(*a: object, **k: object) -> None:
        shots.append(1)
        shoot(*a, **k)  # type: ignore[arg-type]

    navigator._shoot = counting  # type: ignore[method-assign]
    report = fly_plan(VehicleRunner(sim, VehicleServer(sim, []), Pacer(0.0)), survey.plan.items)
    print(f"flown: {report.items_reached}/{report.items_total} items, landed {report.landed}, "
          f"{len(shots)} images taken, {predicted} predicted, {report.sim_s:.0f} s simulated "
          f"in {report.wall_s:.0f} s")  # fmt: skip
    return {"fly_ok": report.ok, "fly_items_reached": report.items_reached,
            "fly_items": report.items_total, "fly_images": len(shots),
            "fly_predicted_photos": predicted}  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
