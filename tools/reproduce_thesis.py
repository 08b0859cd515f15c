"""Reproduce the thesis's comparison (Tables 4.2, 4.3, chapter 6) in-process, seeded.

Every scenario of ``sitl.evaluation.THESIS_SCENARIOS`` is flown by PID, SMC, ASMC without a
Kalman filter, ASMC with it and SE(3), all on the Iris-like airframe with sensor noise. It
writes ``DIR/results.json`` (scenario → controller → metrics), ``DIR/results.md`` (tables
beside the thesis's figures) and PNG figures like the thesis's 5.1–5.18.

    python tools/reproduce_thesis.py --out DIR [--seeds N] [--jobs J]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from flightstack import plots
from flightstack.airframe import load_airframe
from flightstack.controllers.pid import pid_controller
from flightstack.controllers.se3 import se3_controller
from flightstack.controllers.sliding_mode import asmc_controller, smc_controller
from sitl.closed_loop import FlightLog
from sitl.evaluation import (
    THESIS_SCENARIOS,
    Contender,
    attitude_errors,
    channel_kalman,
    navigation_filter,
    raw_measurements,
    run,
    score,
)

CONTENDERS = {
    c.name: c
    for c in (
        Contender("pid", pid_controller, navigation_filter),
        Contender("smc", smc_controller, navigation_filter),
        Contender("asmc", asmc_controller, raw_measurements),
        Contender("asmc_kf", asmc_controller, navigation_filter),
        Contender("se3", se3_controller, navigation_filter),
        Contender("asmc_channel_kf", asmc_controller, channel_kalman),
    )
}

# The thesis's own figures (Tables 4.2, 4.3 and chapter 6), for the side-by-side tables.
THESIS = {
    "pos_rmse_m": {"pid": 0.45, "smc": 0.32, "asmc_kf": 0.18},
    "settling_s": {"pid": 4.2, "smc": 2.8, "asmc_kf": 1.5},
    "overshoot_pct": {"pid": 12.5, "smc": 8.3, "asmc_kf": 3.2},
    "chattering": {"smc": 0.25, "asmc_kf": 0.08},
    "roll_rmse_rad": {"asmc": 0.085, "asmc_kf": 0.032},
    "pitch_rmse_rad": {"asmc": 0.079, "asmc_kf": 0.029},
    "yaw_rmse_rad": {"asmc": 0.092, "asmc_kf": 0.035},
}

METRIC_TEXT = {
    "pos_rmse_m": "position RMSE over the scoring window (after the start-up transient), m",
    "pos_max_m": "largest position error in the window, m",
    "att_rmse_deg": "RMSE of the angle between flown and commanded attitude, deg",
    "roll_rmse_rad": "RMSE of the roll error (flown − commanded, Z-Y-X Euler), rad",
    "pitch_rmse_rad": "RMSE of the pitch error, rad",
    "yaw_rmse_rad": "RMSE of the yaw error, rad",
    "chattering": "rotor-command total variation per second over the speed range "
    "(1 = every rotor sweeping its full range once a second)",
    "hf_share": "share of the rotor-command variance above 10 Hz",
    "effort": "∫ Σ (ω_cmd / ω_max)² dt over the window, s",
    "settling_s": "time after the 1 m step until every axis stays within 5 % of the step "
    "around its final value",
    "overshoot_pct": "largest excursion past the final value along the step, % of the step",
}


def fly(
    task: tuple[str, str, int, str],
) -> tuple[str, str, int, dict[str, float], FlightLog | None]:
    scenario_name, contender_name, seed, airframe_name = task
    airframe = load_airframe(airframe_name)
    scenario = THESIS_SCENARIOS[scenario_name]
    log = run(scenario, CONTENDERS[contender_name], airframe, seed)
    keep = log if seed == 1 else None  # figures come from the first seed
    return scenario_name, contender_name, seed, score(log, scenario, airframe), keep


def aggregate(runs: list[dict[str, float]]) -> dict:
    keys = runs[0].keys()
    result: dict = {k: float(np.mean([r[k] for r in runs])) for k in keys}
    if len(runs) > 1:
        result["std"] = {k: float(np.std([r[k] for r in runs], ddof=1)) for k in keys}
    return result


def _cell(entry: dict, key: str) -> str:
    value = entry[key]
    text = f"{value:.3f}" if abs(value) < 100 else f"{value:.1f}"
    if "std" in entry:
        text += f" ± {entry['std'][key]:.3f}"
    return text


def write_markdown(results: dict, seeds: int, path: Path) -> None:
    lines = [
        "# The thesis's comparison, reproduced",
        "",
        f"Iris-like airframe, sensor noise (RTK GNSS unless the scenario says otherwise), "
        f"{seeds} seed(s){' (mean ± std)' if seeds > 1 else ''}. Controllers: `pid` (PX4-style "
        "cascade), `smc` (classical sliding mode), `asmc` (adaptive fuzzy sliding mode fed raw "
        "measurements, no Kalman filter), `asmc_kf` (the same fed the Kalman estimate), `se3` "
        "(Lee et al. 2010). Every controller except `asmc` flies on the same estimate.",
        "",
    ]
    for scenario, by_controller in results.items():
        names = list(by_controller)
        metrics = [m for m in METRIC_TEXT if m in by_controller[names[0]]]
        lines += [f"## {scenario}", "", "| metric | " + " | ".join(names) + " |"]
        lines.append("|---" * (len(names) + 1) + "|")
        for metric in metrics:
            row = [_cell(by_controller[n], metric) for n in names]
            lines.append(f"| {metric} | " + " | ".join(row) + " |")
        lines.append("")
    lines += ["## The thesis's figures beside ours", ""]
    lines += ["| metric | controller | thesis | ours (scenario) |", "|---|---|---|---|"]
    for metric, by_controller in THESIS.items():
        scenario = "step" if metric in ("settling_s", "overshoot_pct") else "helix_wind"
        for controller, theirs in by_controller.items():
            ours = results.get(scenario, {}).get(controller, {}).get(metric)
            shown = "—" if ours is None else f"{ours:.3f} ({scenario})"
            lines.append(f"| {metric} | {controller} | {theirs} | {shown} |")
    lines += ["", "## Metrics, defined once for every controller", ""]
    lines += [f"- `{k}`: {v}" for k, v in METRIC_TEXT.items()]
    lines += ["", "Scenarios: " + ", ".join(f"`{s}`" for s in results), ""]
    path.write_text("\n".join(lines), encoding="utf-8")


def write_figures(logs: dict[str, dict[str, FlightLog]], out: Path) -> list[Path]:
    written = []
    for scenario, by_controller in logs.items():
        path = out / f"{scenario}_path3d.png"
        plots.plot_path_3d(by_controller, path, f"{scenario}: 3-D path")
        written.append(path)
        path = out / f"{scenario}_errors.png"
        plots.plot_error_comparison(by_controller, path, f"{scenario}: position error")
        written.append(path)
        best = by_controller.get("asmc_kf")
        if best is None:
            continue
        _, euler = attitude_errors(best)
        path = out / f"{scenario}_asmc_kf_position_attitude.png"
        plots.plot_position_attitude(best, euler, path, f"{scenario}: ASMC + KF")
        written.append(path)
        path = out / f"{scenario}_asmc_kf_quaternion.png"
        plots.plot_quaternions(best, path, f"{scenario}: ASMC + KF quaternion")
        written.append(path)
        gains = [k for k in best.diagnostics if k.startswith("k_")]
        if gains:
            path = out / f"{scenario}_asmc_kf_gains.png"
            plots.plot_diagnostics(best, gains, path, f"{scenario}: ASMC adaptive gains")
            written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--seeds", type=int, default=1, help="Monte Carlo seeds (default 1)")
    parser.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    parser.add_argument("--airframe", default="iris")
    parser.add_argument("--scenarios", default=",".join(THESIS_SCENARIOS))
    parser.add_argument("--controllers", default=",".join(CONTENDERS))  # incl. asmc_channel_kf
    parser.add_argument("--json", action="store_true", help="end with one JSON line of figures")
    args = parser.parse_args(argv)
    scenarios = [s for s in args.scenarios.split(",") if s]
    controllers = [c for c in args.controllers.split(",") if c]
    unknown = [s for s in scenarios if s not in THESIS_SCENARIOS] + [
        c for c in controllers if c not in CONTENDERS
    ]
    if unknown:
        parser.error(f"unknown scenario or controller: {', '.join(unknown)}")
    if args.seeds < 1 or args.jobs < 1:
        parser.error("--seeds and --jobs must be >= 1")
    load_airframe(args.airframe)  # fail early on a bad airframe
    args.out.mkdir(parents=True, exist_ok=True)

    tasks = [
        (s, c, seed, args.airframe)
        for seed in range(1, args.seeds + 1)
        for s in scenarios
        for c in controllers
    ]
    started = time.perf_counter()
    scores: dict[str, dict[str, list[dict[str, float]]]] = {}
    logs: dict[str, dict[str, FlightLog]] = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for done, (s, c, _, result, log) in enumerate(pool.map(fly, tasks), start=1):
            scores.setdefault(s, {}).setdefault(c, []).append(result)
            if log is not None:
                logs.setdefault(s, {})[c] = log
            print(
                f"[{done}/{len(tasks)}] {s:16} {c:8} pos RMSE {result['pos_rmse_m']:.3f} m",
                file=sys.stderr,
            )
    results = {s: {c: aggregate(scores[s][c]) for c in controllers} for s in scenarios}
    (args.out / "results.json").write_text(json.dumps(results, indent=2), encoding="utf-8")
    write_markdown(results, args.seeds, args.out / "results.md")
    figures = write_figures(logs, args.out)
    wall = time.perf_counter() - started

    summary: dict[str, float | int | str] = {"runs": len(tasks), "wall_s": round(wall, 1)}
    for s in scenarios:
        for c in controllers:
            summary[f"{s}.{c}.pos_rmse_m"] = round(results[s][c]["pos_rmse_m"], 4)
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{len(tasks)} runs in {wall:.0f} s; wrote results.json, results.md and "
            f"{len(figures)} figures to {args.out}"
        )
        print((args.out / "results.md").read_text(encoding="utf-8").split("## The thesis")[0])
    return 0 if all(math.isfinite(v) for v in summary.values() if isinstance(v, float)) else 1


if __name__ == "__main__":
    raise SystemExit(main())
