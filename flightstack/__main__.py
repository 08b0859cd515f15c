"""``flightstack``: the companion computer's command line."""

from __future__ import annotations

import argparse
import json
import sys

from flightstack.airframe import AirframeError
from flightstack.controllers.catalog import CONTROLLERS


def _demo(args: argparse.Namespace) -> int:
    from flightstack.demo import run_demo

    result = run_demo(
        args.out,
        args.airframe,
        args.wind,
        args.wind_from,
        args.seed,
        args.duration,
        args.controller,
        args.estimator,
    )
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"Demo flight of '{args.airframe}' with {summary['controller']} on {summary['estimator']} "
        f"({summary['sim_time_s']} s simulated in {summary['wall_time_s']} s, "
        f"{summary['real_time_factor']}x real time)"
    )
    print(
        f"  takeoff to 95 % of 5 m in {summary['takeoff_time_to_95pct_s']} s, "
        f"max altitude {summary['max_altitude_m']} m"
    )
    print(
        f"  helix tracking RMSE {summary['helix_rmse_m']} m, max error {summary['max_error_m']} m, "
        f"estimate RMSE {summary['estimate_rmse_m']} m"
    )
    print(
        f"  wind {summary['wind_speed_mps']} m/s with turbulence and the thesis gust "
        f"({summary['wind_flown_mean_mps']} m/s on average along the flight)"
    )
    print(f"  plots: {summary['plots']}\n  log:   {summary['log']}")
    return 0


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flightstack", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="fly the in-process demo and plot it")
    demo.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    demo.add_argument("--airframe", default="iris", help="built-in airframe name or TOML file")
    demo.add_argument("--wind", type=_non_negative, default=5.0, help="mean wind speed, m/s")
    demo.add_argument("--wind-from", type=float, default=270.0, help="wind direction (from), deg")
    demo.add_argument("--seed", type=int, default=1, help="random seed (turbulence, gusts)")
    demo.add_argument("--duration", type=_positive, default=40.0, help="simulated seconds")
    demo.add_argument("--controller", default="asmc", choices=sorted(CONTROLLERS))
    demo.add_argument(
        "--estimator", default="ekf", choices=("ekf", "truth"), help="what the controller sees"
    )
    demo.add_argument("--json", action="store_true", help="end with one JSON line of figures")
    demo.set_defaults(run=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (AirframeError, ValueError, OSError) as exc:
        print(f"flightstack: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
