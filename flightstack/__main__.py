"""``flightstack``: the companion computer's command line."""

from __future__ import annotations

import argparse
import json
import sys

from flightstack.airframe import AirframeError
from flightstack.companion.errors import CompanionError
from flightstack.controllers.catalog import CONTROLLERS
from flightstack.option_types import number, seed
from flightstack.scheduling import DEFAULT_REALTIME_PRIORITY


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


def _install_stop_handlers():  # type: ignore[no-untyped-def]
    """SIGINT and SIGTERM ask the flight to hand over (it then exits 0), never a traceback."""
    import signal

    from flightstack.companion.supervisor import StopRequest

    stop = StopRequest()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, _frame: stop.request(signal.Signals(number).name))
    return stop


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def _print_flight(summary: dict, as_json: bool) -> None:  # type: ignore[type-arg]
    print(f"flight: {summary['outcome']} ({summary['reason']})")
    if summary.get("pos_rmse_m") is not None:
        against = summary.get("metrics_against")
        print(
            f"  {summary['trajectory']} with {summary['controller']} on {summary['estimator']}: "
            f"position RMSE {summary['pos_rmse_m']} m (max {summary.get('pos_max_m')} m), "
            f"attitude RMSE {summary['att_rmse_deg']} deg, against the {against}"
        )
    print(
        f"  {summary['setpoints_sent']} setpoints, max gap {summary['max_setpoint_gap_ms']} ms, "
        f"{summary['within_one_period_pct']} % within one period of their estimate, "
        f"{summary['deadline_misses']} deadline misses; landed: {summary['landed']}"
    )
    if summary["logs"]:
        print(f"  logs: {', '.join(summary['logs'])}")
    if as_json:
        print(json.dumps(summary))


def _fly(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flightstack.companion.daemon import flight_summary, prepare_flight, run_flight
    from flightstack.companion.jobs import JobParams
    from flightstack.companion.supervisor import FlightConfig

    params = JobParams.from_mapping(dict(args.param or []), "--param")
    config = FlightConfig(
        url=args.connect, trajectory=args.trajectory, controller=args.controller,
        estimator=args.estimator, airframe=args.airframe,
        log_dir=Path(args.log) if args.log else None, arm=not args.no_arm, rate_hz=args.rate,
        job=params, failsafe_action=args.failsafe, on_signal=args.on_signal,
        realtime_priority=args.realtime_priority,
    )  # fmt: skip
    prepared = prepare_flight(config)  # every input checked before anything is sent
    stop = _install_stop_handlers()

    def events(event: str, fields: dict) -> None:  # type: ignore[type-arg]
        if event == "vehicle_text":
            print(f"  vehicle: {fields['text']}", file=sys.stderr)
        elif event in ("connected", "healthy", "engaged", "phase", "landing", "handover",
                       "reconnecting", "reconnected"):  # fmt: skip
            detail = ", ".join(f"{k}={v}" for k, v in fields.items())
            print(f"  {event}{': ' + detail if detail else ''}", file=sys.stderr)

    result = run_flight(prepared, events, stop)
    summary = flight_summary(result, config)
    if result.outcome == "refused":
        print(f"flightstack: error: {result.reason}", file=sys.stderr)
        if args.json:
            print(json.dumps(summary))
        return 1
    _print_flight(summary, args.json)
    return 0 if result.ok else 2


def _daemon(args: argparse.Namespace) -> int:
    from flightstack.companion.daemon import run_daemon

    stop = _install_stop_handlers()
    return run_daemon(args.config, sys.stdout, stop)


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from flightstack.companion.records import read_flight_csv
    from flightstack.companion.report import timing_metrics, tracking_metrics, write_figures

    path = Path(args.log)
    if path.is_dir():
        path = path / "flight.csv"
    if not path.exists():
        raise ValueError(f"no flight log at {path}")
    columns = read_flight_csv(path)
    figures: dict[str, object] = dict(tracking_metrics(columns, args.score_after))
    figures.update(timing_metrics(columns, args.rate))
    out = Path(args.out) if args.out else path.parent
    files = [str(f) for f in write_figures(columns, out, f"companion flight {path.parent.name}")]
    figures["figures"] = files
    print(f"flight log {path}: {figures['scored_samples']} scored samples "
          f"(against the {figures['metrics_against']})")  # fmt: skip
    print(f"  position RMSE {figures['pos_rmse_m']} m, max {figures.get('pos_max_m')} m; "
          f"attitude RMSE {figures['att_rmse_deg']} deg")  # fmt: skip
    print(f"  {figures['setpoints_logged']} setpoints, "
          f"max gap {figures['max_setpoint_gap_ms']} ms, "
          f"estimate age median {figures['estimate_age_ms_p50']} ms, "
          f"{figures['within_one_period_pct']} % within one period, "
          f"{figures['deadline_misses']} deadline misses")  # fmt: skip
    print(f"  figures: {', '.join(files)}")
    if args.json:
        print(json.dumps(figures))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flightstack", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="fly the in-process demo and plot it")
    demo.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    demo.add_argument("--airframe", default="iris", help="built-in airframe name or TOML file")
    demo.add_argument("--wind", type=number(0), default=5.0, help="mean wind speed, m/s")
    demo.add_argument("--wind-from", type=float, default=270.0, help="wind direction (from), deg")
    demo.add_argument("--seed", type=seed, default=1, help="random seed (turbulence, gusts)")
    demo.add_argument(
        "--duration", type=number(0, strict_low=True), default=40.0, help="simulated seconds"
    )
    demo.add_argument("--controller", default="asmc", choices=sorted(CONTROLLERS))
    demo.add_argument(
        "--estimator", default="ekf", choices=("ekf", "truth"), help="what the controller sees"
    )
    demo.add_argument("--json", action="store_true", help="end with one JSON line of figures")
    demo.set_defaults(run=_demo)

    from flightstack.vehicle_url import DEFAULT_VEHICLE_URL

    fly = commands.add_parser("fly", help="fly a job in OFFBOARD over MAVLink (companion)")
    fly.add_argument(
        "--connect",
        default=DEFAULT_VEHICLE_URL,
        metavar="URL",
        help=f"vehicle URL, MAVSDK style (default {DEFAULT_VEHICLE_URL})",
    )
    fly.add_argument(
        "--trajectory",
        default="hover",
        metavar="hover|helix|bowtie|mission|FILE",
        help="what to fly: a built-in job or a waypoint file (.toml/.json/.csv)",
    )
    fly.add_argument("--controller", default="asmc", choices=sorted(CONTROLLERS))
    fly.add_argument("--estimator", default="kf", choices=("kf", "none"))
    fly.add_argument("--airframe", default="iris", help="the vehicle's airframe (thrust scale)")
    fly.add_argument("--log", metavar="DIR", help="write DIR/flight.tlog and DIR/flight.csv")
    fly.add_argument("--no-arm", action="store_true", help="wait for someone else to arm")
    fly.add_argument("--rate", type=float, default=100.0, help="setpoint rate, Hz (100-250)")
    fly.add_argument(
        "--param",
        type=_param,
        action="append",
        metavar="NAME=VALUE",
        help="trajectory parameter (e.g. altitude_m=8); repeatable",
    )
    fly.add_argument(
        "--on-signal",
        default="hold",
        choices=("hold", "land"),
        help="what SIGINT/SIGTERM hands the vehicle over to",
    )
    fly.add_argument(
        "--failsafe",
        default="hold",
        choices=("hold", "land"),
        help="what a companion failsafe commands",
    )
    fly.add_argument(
        "--realtime-priority",
        type=int,
        default=DEFAULT_REALTIME_PRIORITY,
        metavar="N",
        help="real-time mode: SCHED_FIFO priority N (1-99) and idle CPUs kept quick to wake "
        f"(default {DEFAULT_REALTIME_PRIORITY}; needs root or CAP_SYS_NICE, else logged and "
        "the flight goes on time-shared); 0: off",
    )
    fly.add_argument("--json", action="store_true", help="end with one JSON line of figures")
    fly.set_defaults(run=_fly)

    daemon = commands.add_parser("daemon", help="fly unattended from a TOML configuration")
    daemon.add_argument("--config", required=True, metavar="FILE", help="configuration (TOML)")
    daemon.set_defaults(run=_daemon)

    report = commands.add_parser("report", help="metrics and figures of a companion flight log")
    report.add_argument("log", metavar="LOG", help="flight.csv, or the folder holding it")
    report.add_argument("--out", metavar="DIR", help="figure folder (default: the log's)")
    report.add_argument(
        "--score-after",
        type=number(0),
        default=5.0,
        help="seconds of the pattern left out of the metrics (default 5)",
    )
    report.add_argument(
        "--rate", type=number(0, strict_low=True), default=100.0, help="the flight's rate, Hz"
    )
    report.add_argument("--json", action="store_true", help="end with one JSON line")
    report.set_defaults(run=_report)

    from flightstack.survey.cli import add_parser as add_survey

    add_survey(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (AirframeError, ValueError, OSError, CompanionError) as exc:
        print(f"flightstack: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
