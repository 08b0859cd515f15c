"""Vehicle-facing ``mission`` subcommands: upload, download, clear, start, status.

Each connects with ``--connect URL`` (MAVSDK syntax; default ``udpin://0.0.0.0:14540``,
where PX4 SITL instance 0 sends), waits ``--timeout S`` for the autopilot's heartbeat and
for each answer of the protocol, prints a readable summary and, with ``--json``, ends with
one JSON object line. Errors are one line on stderr and exit status 1; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from flightstack.option_types import integer, number
from flightstack.vehicle_url import DEFAULT_VEHICLE_URL
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem

DEFAULT_TIMEOUT_S = 5.0
EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
MAV_CMD_REQUEST_MESSAGE = 512
HOME_POSITION_ID = 242
MISSION_STATE_COMPLETE = 5
_BAR_WIDTH = 24
_EARTH_RADIUS_M = 6_371_000.0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the vehicle-facing subcommands to the ``mission`` parser."""
    upload = _add(subparsers, "upload", "upload a .plan to the vehicle", _upload)
    upload.add_argument("plan", metavar="PLAN", help="QGC .plan file")
    download = _add(subparsers, "download", "download the vehicle's mission", _download)
    download.add_argument("-o", "--output", required=True, metavar="PLAN", help=".plan to write")
    _add(subparsers, "clear", "remove the vehicle's mission", _clear)
    start = _add(subparsers, "start", "start the uploaded mission (AUTO.MISSION)", _start)
    start.add_argument("--arm", action="store_true", help="arm first if disarmed")
    start.add_argument(
        "--method", choices=("mode", "command"), default="mode",
        help="DO_SET_MODE AUTO.MISSION (MAVSDK) or MAV_CMD_MISSION_START (default: mode)",
    )  # fmt: skip
    start.add_argument("--from-item", type=integer(0), metavar="SEQ", help="continue from item SEQ")
    status = _add(subparsers, "status", "show mission progress until it finishes", _status)
    status.add_argument("--once", action="store_true", help="print one line and exit")


def _add(
    subparsers: argparse._SubParsersAction,  # type: ignore[type-arg]
    name: str,
    summary: str,
    func: Callable[[argparse.Namespace], int],
) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = subparsers.add_parser(name, help=summary, description=summary)
    parser.add_argument(
        "--connect", default=DEFAULT_VEHICLE_URL, metavar="URL",
        help=f"vehicle URL, MAVSDK syntax (default {DEFAULT_VEHICLE_URL})",
    )  # fmt: skip
    parser.add_argument(
        "--timeout", type=number(0, strict_low=True), default=DEFAULT_TIMEOUT_S, metavar="S",
        help=f"wait this long for the heartbeat and each answer (default {DEFAULT_TIMEOUT_S:g})",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="end with one JSON object line")
    parser.set_defaults(func=lambda args: _guarded(name, func, args))
    return parser


class _Failed(Exception):
    """A handled failure: ``message`` for stderr, ``summary`` for the JSON line."""

    def __init__(self, message: str, summary: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.summary = summary or {}


def _guarded(name: str, func: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    from mission.plan import PlanError
    from mission.transfer import TransferError
    from mission.vehicle_link import LinkError

    try:
        return func(args)
    except KeyboardInterrupt:
        print(f"mission {name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Failed as exc:
        message, summary = str(exc), exc.summary
    except (LinkError, TransferError, PlanError, OSError, ValueError) as exc:
        message, summary = str(exc), {}
    print(f"mission {name}: error: {message}", file=sys.stderr)
    if args.json:
        print(json.dumps({**summary, "error": message}))
    return EXIT_FAILED


def _connect(args: argparse.Namespace) -> Any:
    from mission.vehicle_link import VehicleLink

    return VehicleLink.connect(args.connect, args.timeout)


def _policy(args: argparse.Namespace) -> Any:
    from mission.transfer import RetryPolicy

    return RetryPolicy(patience_s=args.timeout)


def _emit(args: argparse.Namespace, text: str, summary: dict[str, Any]) -> int:
    print(text)
    if args.json:
        print(json.dumps(summary))
    return EXIT_OK


# -- upload / download / clear ----------------------------------------------------------------


def _upload(args: argparse.Namespace) -> int:
    from mission.plan import load_plan
    from mission.transfer import TransferError, upload_mission

    plan = load_plan(args.plan)
    items = list(plan.items)
    with _connect(args) as link:
        try:
            report = upload_mission(link, items, policy=_policy(args))
        except KeyboardInterrupt:
            print("mission upload: interrupted; the vehicle keeps its previous mission",
                  file=sys.stderr)  # fmt: skip
            return EXIT_INTERRUPTED
        except TransferError as exc:
            raise _Failed(
                f"upload of {args.plan} failed: {exc}; the vehicle keeps its previous mission",
                {"items": len(items), "uploaded": False, "previous_mission_kept": True},
            ) from None
    stats = report.stats
    return _emit(
        args,
        f"uploaded {report.items} items from {args.plan} to vehicle {link.target_system} in "
        f"{stats.elapsed_s:.2f} s ({stats.sent} messages, {stats.resent} re-sent, "
        f"{stats.attempts} attempt{'s' if stats.attempts > 1 else ''})",
        {"items": report.items, "upload_s": round(stats.elapsed_s, 4), "uploaded": True,
         "sent": stats.sent, "resent": stats.resent, "attempts": stats.attempts},
    )  # fmt: skip


def _download(args: argparse.Namespace) -> int:
    from mission.plan import plan_from_items, write_plan
    from mission.transfer import TransferStats, download_mission

    stats = TransferStats()
    with _connect(args) as link:
        items = download_mission(link, policy=_policy(args), stats=stats)
        home = _home(link, items, min(args.timeout, 2.0))
    plan = plan_from_items(items, home)
    write_plan(plan, args.output)
    return _emit(
        args,
        f"downloaded {len(items)} items from vehicle {link.target_system} in "
        f"{stats.elapsed_s:.2f} s into {args.output}",
        {"items": len(items), "download_s": round(stats.elapsed_s, 4), "output": args.output},
    )


def _home(link: Any, items: Sequence[MissionItem], wait_s: float) -> tuple[float, float, float]:
    """The vehicle's HOME_POSITION (asked for with REQUEST_MESSAGE) as the plan's planned
    home; failing that, the first positioned item at altitude 0, as QGC does."""
    from mission.transfer import RetryPolicy, TransferError, send_command

    try:
        send_command(
            link, MAV_CMD_REQUEST_MESSAGE, (HOME_POSITION_ID,),
            policy=RetryPolicy(patience_s=wait_s), timeout_s=wait_s,
        )  # fmt: skip
        end = link.now() + wait_s
        while link.now() < end:
            message = link.receive(end - link.now())
            if message is not None and message.get_type() == "HOME_POSITION":
                return message.latitude * 1e-7, message.longitude * 1e-7, message.altitude * 1e-3
    except TransferError:
        pass
    for item in items:
        if item.frame in mi.GLOBAL_FRAMES:
            return item.lat_deg, item.lon_deg, 0.0
    return 0.0, 0.0, 0.0


def _clear(args: argparse.Namespace) -> int:
    from mission.transfer import clear_mission

    with _connect(args) as link:
        stats = clear_mission(link, policy=_policy(args))
    return _emit(
        args,
        f"cleared the mission of vehicle {link.target_system} in {stats.elapsed_s:.2f} s",
        {"cleared": True, "clear_s": round(stats.elapsed_s, 4)},
    )


# -- start ------------------------------------------------------------------------------------


def _start(args: argparse.Namespace) -> int:
    from mission.transfer import arm, set_current_item, start_mission

    policy = _policy(args)
    started = time.monotonic()
    with _connect(args) as link:
        was_armed = bool(link.heartbeat.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
        if args.from_item is not None:
            set_current_item(link, args.from_item, policy=policy)
        if args.arm and not was_armed:
            arm(link, wait_s=max(args.timeout, 30.0), policy=policy)
        start_mission(link, method=args.method, policy=policy)
    armed = was_armed or args.arm
    note = "" if armed else " (disarmed: it flies once the vehicle is armed)"
    return _emit(
        args,
        f"mission started on vehicle {link.target_system}{note}",
        {"started": True, "armed": armed, "method": args.method,
         "start_s": round(time.monotonic() - started, 4)},
    )  # fmt: skip


# -- status -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProgressView:
    """One line of ``mission status``: ``current`` is the item being flown (0-based)."""

    current: int | None
    total: int | None
    reached: int | None
    distance_m: float | None
    eta_s: float | None
    mode: str | None
    armed: bool | None
    finished: bool


class MissionProgress:
    """Mission progress from telemetry: MISSION_CURRENT, MISSION_ITEM_REACHED,
    GLOBAL_POSITION_INT and HEARTBEAT of the target, against the downloaded ``items``.

    Finished when MISSION_CURRENT says COMPLETE, when the last item was reached (PX4 and
    MAVSDK's ``is_mission_finished``), or when the vehicle, seen armed in the mission,
    has disarmed (landed). The ETA is the remaining path (to the current item, then leg
    by leg) over the ground speed, or over the planned speed while hovering.
    """

    def __init__(self, items: Sequence[MissionItem], target: tuple[int, int]) -> None:
        self.items = list(items)
        self.target = target
        self.current: int | None = None
        self.total: int | None = len(self.items) or None
        self.reached: int | None = None
        self.mode: str | None = None
        self.armed: bool | None = None
        self._complete = False
        self._flew = False
        self._landed_after = False
        self._position: tuple[float, float, float, float] | None = None  # lat, lon, rel, amsl
        self._speed_mps = 0.0

    def update(self, message: Any) -> bool:
        """Take one message; True if it was about the mission or the vehicle."""
        try:
            source = (message.get_srcSystem(), message.get_srcComponent())
        except AttributeError:
            return False
        if source[0] != self.target[0]:
            return False
        kind = message.get_type()
        if kind == "MISSION_CURRENT":
            self.current = int(message.seq)
            self.total = None if message.total == 65535 else int(message.total)
            self._complete |= getattr(message, "mission_state", 0) == MISSION_STATE_COMPLETE
        elif kind == "MISSION_ITEM_REACHED":
            self.reached = (
                int(message.seq) if self.reached is None else max(self.reached, message.seq)
            )
        elif kind == "GLOBAL_POSITION_INT":
            self._position = (
                message.lat * 1e-7, message.lon * 1e-7,
                message.relative_alt * 1e-3, message.alt * 1e-3,
            )  # fmt: skip
            self._speed_mps = math.hypot(message.vx, message.vy) * 0.01
        elif kind == "HEARTBEAT" and source == self.target:
            from pymavlink import mavutil

            self.armed = bool(message.base_mode & 128)
            self.mode = str(mavutil.interpret_px4_mode(message.base_mode, message.custom_mode))
            if self.armed and self.mode in ("MISSION", "RTL", "LAND"):
                self._flew = True
            elif self._flew and not self.armed:
                self._landed_after = True
        else:
            return False
        return True

    @property
    def has_position(self) -> bool:
        return self._position is not None

    @property
    def finished(self) -> bool:
        last = (self.total or 0) - 1
        reached_last = self.reached is not None and last >= 0 and self.reached >= last
        return self._complete or reached_last or self._landed_after

    def _target_point(self, item: MissionItem) -> tuple[float, float, float] | None:
        if item.frame not in mi.GLOBAL_FRAMES or (item.x == 0 and item.y == 0):
            return None
        return item.lat_deg, item.lon_deg, item.z

    def _distance(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        # Equirectangular: well under 0.1 % error over the few km of a survey.
        lat = math.radians((a[0] + b[0]) / 2)
        dn = math.radians(b[0] - a[0]) * _EARTH_RADIUS_M
        de = math.radians(b[1] - a[1]) * _EARTH_RADIUS_M * math.cos(lat)
        return math.hypot(dn, de)

    def _planned_speed(self, upto: int) -> float | None:
        speed = None
        for item in self.items[: upto + 1]:
            if item.command == mi.DO_CHANGE_SPEED and item.param2 > 0:
                speed = float(item.param2)
        return speed

    def view(self) -> ProgressView:
        distance = eta = None
        if self.current is not None and self._position is not None and self.items:
            here = self._position[:2]
            ahead = [
                point
                for item in self.items[self.current :]
                if (point := self._target_point(item)) is not None
            ]
            if ahead:
                distance = self._distance(here, ahead[0][:2])
                remaining = distance + sum(
                    self._distance(p[:2], q[:2]) for p, q in itertools.pairwise(ahead)
                )
                speed = self._speed_mps
                if speed < 1.0:
                    speed = self._planned_speed(self.current) or 0.0
                eta = remaining / speed if speed > 0 else None
        finished = self.finished
        if finished:
            distance, eta = (distance, 0.0) if distance is not None else (None, 0.0)
        return ProgressView(
            self.current, self.total, self.reached, distance, eta, self.mode, self.armed, finished
        )


def format_progress(view: ProgressView) -> str:
    """``[#######.........] item 5/12  next 42 m  ETA 1:05  MISSION armed``."""
    total = view.total or 0
    done = total if view.finished else (view.current or 0)
    filled = round(_BAR_WIDTH * done / total) if total else 0
    bar = "[" + "#" * filled + "." * (_BAR_WIDTH - filled) + "]"
    item = (
        f"item {view.current + 1}/{total}" if view.current is not None and total else "no mission"
    )
    next_m = f"next {view.distance_m:.0f} m" if view.distance_m is not None else "next -"
    if view.eta_s is None:
        eta = "ETA -"
    else:
        minutes, seconds = divmod(round(view.eta_s), 60)
        eta = f"ETA {minutes}:{seconds:02d}"
    state = {None: "", True: " armed", False: " disarmed"}[view.armed]
    tail = "  finished" if view.finished else ""
    return f"{bar} {item}  {next_m}  {eta}  {view.mode or '?'}{state}{tail}"


def _status(args: argparse.Namespace) -> int:
    from mission.transfer import RetryPolicy, TransferError, download_mission

    with _connect(args) as link:
        try:
            items = download_mission(
                link, policy=RetryPolicy(patience_s=min(args.timeout, 3.0)), timeout_s=args.timeout
            )
        except TransferError as exc:
            print(
                f"mission status: cannot download the mission ({exc}); no distances",
                file=sys.stderr,
            )
            items = []
        progress = MissionProgress(items, (link.target_system, link.target_component))
        progress.update(link.heartbeat)
        tty = sys.stdout.isatty()
        last_heard = last_print = time.monotonic()
        printed = ""
        try:
            while True:
                message = link.receive(0.2)
                now = time.monotonic()
                if message is not None and progress.update(message):
                    last_heard = now
                elif now - last_heard > args.timeout:
                    raise _Failed(f"no telemetry from the vehicle for {args.timeout:g} s")
                view = progress.view()
                ready = view.current is not None and progress.has_position
                if args.once and (ready or now - last_print > args.timeout):
                    printed = format_progress(view)
                    break
                if view.finished or (ready and now - last_print >= 1.0):
                    printed = format_progress(view)
                    print(("\r" + printed) if tty else printed, end="" if tty else "\n", flush=True)
                    last_print = now
                if view.finished:
                    break
        except KeyboardInterrupt:
            if tty:
                print()
            raise
    if tty and not args.once:
        print()
    elif args.once:
        print(printed)
    if args.json:
        summary = asdict(progress.view())
        for key in ("distance_m", "eta_s"):
            if summary[key] is not None:
                summary[key] = round(summary[key], 1)
        print(json.dumps(summary))
    return EXIT_OK
