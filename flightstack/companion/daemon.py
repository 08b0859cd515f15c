"""Running flights: from command-line options or, unattended, from a TOML configuration.

``load_config`` reads the configuration file (docs/companion.example.toml shows every key)
and validates every value before anything is sent to the vehicle; ``prepare_flight`` checks
the URL and the trajectory (a waypoint FILE is parsed here); ``run_flight`` flies it;
``flight_summary`` gives the figures the CLI prints (``pos_rmse_m``, ``att_rmse_deg``,
``setpoints_sent``, ``max_setpoint_gap_ms``, ``landed``, ...). ``JsonLinesLog`` writes the
structured log the daemon keeps (one JSON object per line: time, event, fields), which
journald or any log shipper can read.
"""

from __future__ import annotations

import json
import math
import os
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from flightstack.airframe import AirframeError, load_airframe
from flightstack.companion.errors import ConfigError, LinkError
from flightstack.companion.jobs import TRAJECTORIES, JobParams, Waypoint, load_waypoints
from flightstack.companion.link import VehicleLink, open_transport
from flightstack.companion.loop import collector_paused
from flightstack.companion.report import timing_metrics, tracking_metrics
from flightstack.companion.supervisor import (
    DEFAULT_STREAMS,
    ESTIMATORS,
    HANDOVER_MODES,
    FlightConfig,
    FlightResult,
    HealthLimits,
    Pilot,
    StopRequest,
)
from flightstack.controllers.catalog import CONTROLLERS
from flightstack.scheduling import (
    hold_wakeup_latency,
    request_realtime_priority,
    request_short_slice,
)
from flightstack.vehicle_url import VehicleUrlError, parse_vehicle_url

FLIGHT_KEYS = {
    "trajectory", "controller", "estimator", "arm", "rate_hz", "rate_feedforward", "log_dir",
    "failsafe_action", "on_signal", "realtime_priority",
}  # fmt: skip
TIMEOUT_KEYS = {
    "connect_timeout_s", "reconnect_timeout_s", "proof_of_life_s", "arm_timeout_s",
    "land_timeout_s", "telemetry_timeout_s", "max_estimate_age_s", "max_position_error_m",
}  # fmt: skip


class JsonLinesLog:
    """Structured log: ``{"time": ISO-8601 UTC, "event": ..., **fields}`` per line."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream

    def __call__(self, event: str, values: dict[str, Any]) -> None:
        record = {"time": datetime.now(UTC).isoformat(timespec="milliseconds"), "event": event}
        record.update(values)
        self.stream.write(json.dumps(record, default=str) + "\n")
        self.stream.flush()


def validate(config: FlightConfig) -> FlightConfig:
    """``ConfigError`` for anything that cannot be flown; the URL, controller, estimator,
    airframe and modes are checked here, a waypoint FILE by ``prepare_flight``."""
    try:
        parse_vehicle_url(config.url)
    except VehicleUrlError as exc:
        raise ConfigError(str(exc)) from None
    if config.controller not in CONTROLLERS:
        raise ConfigError(
            f"unknown controller {config.controller!r}: choose one of {', '.join(CONTROLLERS)}"
        )
    if config.estimator not in ESTIMATORS:
        raise ConfigError(f"unknown estimator {config.estimator!r}: choose kf or none")
    for name in ("failsafe_action", "on_signal"):
        value = getattr(config, name)
        if value not in HANDOVER_MODES:
            raise ConfigError(f"{name} must be 'hold' or 'land', got {value!r}")
    if not (math.isfinite(config.rate_hz) and 100.0 <= config.rate_hz <= 250.0):
        raise ConfigError(f"rate_hz must be between 100 and 250, got {config.rate_hz!r}")
    try:
        load_airframe(config.airframe)
    except AirframeError as exc:
        raise ConfigError(f"airframe: {exc}") from None
    for name in TIMEOUT_KEYS:
        value = getattr(config, name)
        if not (isinstance(value, int | float) and value >= 0 and not math.isnan(value)):
            raise ConfigError(f"{name} must be a number >= 0, got {value!r}")
    for stream, rate in config.streams.items():
        if not (isinstance(rate, int | float) and 0 <= rate <= 1000):
            raise ConfigError(f"streams.{stream} must be a rate in Hz (0..1000), got {rate!r}")
    if not (isinstance(config.realtime_priority, int) and 0 <= config.realtime_priority <= 99):
        raise ConfigError(
            f"realtime_priority must be 0 (off) or a SCHED_FIFO priority 1-99, "
            f"got {config.realtime_priority!r}"
        )
    for name in ("system_id", "component_id"):
        value = getattr(config, name)
        # MAVLink ids are bytes, and 0 addresses everyone: a sender needs 1-255.
        if not (isinstance(value, int) and 1 <= value <= 255):
            raise ConfigError(f"{name} must be a MAVLink id 1-255, got {value!r}")
    for limit in fields(HealthLimits):
        value = getattr(config.health, limit.name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ConfigError(f"health.{limit.name} must be a finite number >= 0, got {value!r}")
    if config.telemetry_timeout_s >= 1.0:
        raise ConfigError("telemetry_timeout_s must be below COM_OF_LOSS_T (1 s)")
    return config


def _table(doc: dict[str, Any], name: str, path: Path) -> dict[str, Any]:
    value = doc.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{path}: [{name}] must be a table")
    return value


def _typed(value: Any, like: Any, where: str) -> Any:
    if isinstance(like, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(like, int | float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if isinstance(like, str) and not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return value


def load_config(path: str | Path) -> FlightConfig:
    """The TOML configuration (see the module docstring); ``ConfigError`` names file, table,
    key and value."""
    file = Path(path)
    try:
        doc = tomllib.loads(file.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read configuration {file}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{file}: not valid TOML: {exc}") from None
    known_tables = {"vehicle", "flight", "trajectory", "health", "timeouts", "streams"}
    unknown = sorted(set(doc) - known_tables)
    if unknown:
        raise ConfigError(f"{file}: unknown table(s) {', '.join(unknown)}")
    base = FlightConfig()
    values: dict[str, Any] = {}
    vehicle = _table(doc, "vehicle", file)
    for key, value in vehicle.items():
        if key not in ("url", "airframe", "system_id", "component_id"):
            raise ConfigError(f"{file}: unknown key vehicle.{key}")
        like = getattr(base, key)
        typed = _typed(value, like, f"{file}: vehicle.{key}")
        if isinstance(like, int) and typed != int(typed):
            raise ConfigError(f"{file}: vehicle.{key} must be an integer, got {value!r}")
        values[key] = int(typed) if isinstance(like, int) else typed
    for table, keys in (("flight", FLIGHT_KEYS), ("timeouts", TIMEOUT_KEYS)):
        for key, value in _table(doc, table, file).items():
            if key not in keys:
                raise ConfigError(f"{file}: unknown key {table}.{key}")
            if key == "log_dir":
                if not isinstance(value, str):
                    raise ConfigError(f"{file}: flight.log_dir must be a path string")
                values[key] = Path(value)
                continue
            typed = _typed(value, getattr(base, key), f"{file}: {table}.{key}")
            if key == "realtime_priority":
                typed = int(typed)
            values[key] = typed
    trajectory = _table(doc, "trajectory", file)
    values["job"] = JobParams.from_mapping(trajectory, f"{file}: [trajectory]")
    health = _table(doc, "health", file)
    health_fields = {f.name for f in fields(HealthLimits)}
    for key in health:
        if key not in health_fields:
            raise ConfigError(f"{file}: unknown key health.{key}")
    values["health"] = HealthLimits(
        **{k: _typed(v, 0.0, f"{file}: health.{k}") for k, v in health.items()}
    )
    streams = dict(DEFAULT_STREAMS)
    for key, value in _table(doc, "streams", file).items():
        streams[key] = _typed(value, 0.0, f"{file}: streams.{key}")
    values["streams"] = streams
    try:
        config = replace(base, **values)
        return validate(config)
    except ConfigError as exc:
        raise ConfigError(f"{file}: {exc}") from None


@dataclass
class PreparedFlight:
    config: FlightConfig
    waypoints: list[Waypoint] | None
    waypoint_file: Path | None


def prepare_flight(config: FlightConfig) -> PreparedFlight:
    """Validate ``config``; parse a waypoint FILE (NED ones fully; lat/lon ones need home)."""
    validate(config)
    if config.trajectory in TRAJECTORIES:
        if config.trajectory == "mission":
            try:
                import mission.transfer  # noqa: F401  # the mission-protocol client
            except ImportError:  # pragma: no cover - the client ships with the project
                raise ConfigError(
                    "the mission job needs the mission download client (mission/transfer.py), "
                    "which this installation lacks"
                ) from None
        return PreparedFlight(config, None, None)
    file = Path(config.trajectory)
    if not file.exists():
        raise ConfigError(
            f"trajectory {config.trajectory!r} is neither hover, helix, bowtie, mission nor "
            "an existing waypoint file"
        )
    try:
        waypoints = load_waypoints(file)
    except ConfigError as exc:
        if "needs the vehicle's home" not in str(exc):
            raise
        return PreparedFlight(config, None, file)  # lat/lon: checked once home is known
    return PreparedFlight(config, waypoints, file)


def run_flight(
    prepared: PreparedFlight, events: JsonLinesLog | Any, stop: StopRequest
) -> FlightResult:
    """Connect and fly ``prepared``; the result always comes back (no exception for what the
    vehicle does); ``LinkError`` only if the link cannot even be opened."""
    config = prepared.config
    with realtime_mode(config.realtime_priority, events):
        return _fly(prepared, config, events, stop)


@contextmanager
def realtime_mode(priority: int, events: Any) -> Iterator[None]:
    """This thread (and the threads it starts) in the companion's real-time mode for the
    block: SCHED_FIFO ``priority`` and the wake-up latency request (``priority`` 0: neither),
    else the fair scheduler's shortest slice; the thread's earlier scheduling after it."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    wakeup_request = None
    if priority > 0:
        apply_realtime_priority(priority, events)
        wakeup_request = apply_wakeup_latency(events)
    apply_short_slice(events)  # nothing to do if SCHED_FIFO was granted
    try:
        yield
    finally:
        if wakeup_request is not None:
            wakeup_request.close()
        if os.sched_getscheduler(0) != policy:
            os.sched_setscheduler(0, policy, param)


def _fly(
    prepared: PreparedFlight, config: FlightConfig, events: JsonLinesLog | Any, stop: StopRequest
) -> FlightResult:
    url = parse_vehicle_url(config.url)
    transport = open_transport(url)
    link = VehicleLink(transport, system_id=config.system_id, component_id=config.component_id)
    if config.connect_timeout_s == 0:
        config = replace(config, connect_timeout_s=math.inf)
    pilot = Pilot(config, link, prepared.waypoints, events, stop)
    file = prepared.waypoint_file
    if file is not None and prepared.waypoints is None:
        pilot.waypoint_loader = lambda home: load_waypoints(file, home)
    try:
        with collector_paused():
            return pilot.run()
    finally:
        link.close()


def apply_realtime_priority(priority: int, events: Any) -> None:
    """Run this process under SCHED_FIFO ``priority`` (reliability.md §4: a time-shared
    Python loop on a busy computer is late by whole scheduler slices; a real-time one is
    not). Refused (no CAP_SYS_NICE): logged, and the flight goes on at normal priority."""
    error = request_realtime_priority(priority)
    if error is not None:
        events("realtime_priority_refused", {"priority": priority, "error": error})
        return
    events("realtime_priority", {"priority": priority})


def apply_wakeup_latency(events: Any) -> IO[bytes] | None:
    """Keep idle CPUs quick to wake while this flight runs (``scheduling``: a real-time loop
    still waits for a halted CPU); refused (not root): logged, the flight goes on."""
    request, error = hold_wakeup_latency()
    if error is not None:
        events("wakeup_latency_refused", {"error": error})
        return None
    events("wakeup_latency", {"max_us": 0})
    return request


def apply_short_slice(events: Any) -> None:
    """The fair scheduler's shortest slice for this thread (``scheduling``): unprivileged,
    it is what keeps a time-shared companion's setpoints flowing on a loaded computer."""
    error = request_short_slice()
    if error is not None:
        events("short_slice_unavailable", {"error": error})


def flight_summary(result: FlightResult, config: FlightConfig) -> dict[str, Any]:
    """The figures of a flight (the CLI's JSON line)."""
    summary: dict[str, Any] = {
        "outcome": result.outcome,
        "reason": result.reason,
        "trajectory": config.trajectory,
        "controller": config.controller,
        "estimator": config.estimator,
    }
    score_after = result.job.score_after_s if result.job is not None else config.job.score_after_s
    if result.columns is not None:
        summary.update(tracking_metrics(result.columns, score_after))
    else:
        summary.update(pos_rmse_m=None, att_rmse_deg=None, metrics_against=None)
    summary["setpoints_sent"] = result.setpoints_sent
    summary["max_setpoint_gap_ms"] = result.timing["max_setpoint_gap_ms"]
    summary["landed"] = result.landed
    summary["disarmed"] = result.disarmed
    for key in (
        "within_one_period_pct", "estimate_age_ms_p50", "estimate_age_ms_p99",
        "estimate_age_ms_max", "deadline_misses", "period_ms_mean", "period_jitter_ms_std",
    ):  # fmt: skip
        summary[key] = result.timing[key]
    if result.columns is not None:
        summary["timing_from_log"] = timing_metrics(result.columns, config.rate_hz)
    summary["logs"] = [str(p) for p in result.log_files]
    return summary


def flight_log_dir(base: Path) -> Path:
    """A fresh per-flight folder under ``base`` (UTC time stamp) for the daemon's flights."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    folder = base / stamp
    n = 1
    while folder.exists():
        n += 1
        folder = base / f"{stamp}-{n}"
    return folder


def run_daemon(config_path: str | Path, stream: IO[str], stop: StopRequest) -> int:
    """``flightstack daemon --config FILE``: one unattended flight, JSON-lines log on
    ``stream``. Exit status 0 when the job was flown or handed over, 1 otherwise."""
    log = JsonLinesLog(stream)
    config = load_config(config_path)
    if config.log_dir is not None:
        config = replace(config, log_dir=flight_log_dir(config.log_dir))
    prepared = prepare_flight(config)
    log("starting", {"config": str(config_path), "url": config.url,
                     "trajectory": config.trajectory, "log_dir": str(config.log_dir)})  # fmt: skip
    started = time.monotonic()
    try:
        result = run_flight(prepared, log, stop)
    except LinkError as exc:
        log("error", {"error": str(exc)})
        return 1
    summary = flight_summary(result, config)
    summary["wall_s"] = round(time.monotonic() - started, 2)
    log("summary", summary)
    return 0 if result.ok else 1
