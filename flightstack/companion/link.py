"""The MAVLink connection to the vehicle: transport, framing, heartbeat, streams, commands, modes.

The transport is injectable (``Transport``: datagrams or byte chunks in and out), so the
protocol logic below is unit-tested without sockets. What the link does, and where the rule
comes from (reference/mavlink_px4.md):

- MAVLink 2 framing (pymavlink's v20 dialect), robust parsing: bad bytes are counted, never
  raised. The high-rate telemetry takes ``framing.FrameDecoder``'s fast path; pymavlink
  parses everything else.
- The autopilot is the first component 1 whose HEARTBEAT names a real autopilot (MAVSDK
  ``get_autopilot_id``: compid 1); the companion sends its own 1 Hz HEARTBEAT as an onboard
  controller with ``custom_mode`` 0 and no CUSTOM flag (MAVSDK decodes flight modes from any
  heartbeat of the system that carries the flag).
- COMMAND_LONG with NaN for unset parameters (PX4), resent every ``command_timeout_s`` (0.5 s)
  up to ``command_retries`` times with the same ``confirmation`` counter as MAVSDK
  ``mavlink_command_sender.cpp``; IN_PROGRESS extends the wait to 3 s.
- Streams by SET_MESSAGE_INTERVAL (511: p1 message id, p2 interval µs, -1 off).
- Modes by DO_SET_MODE with PX4's ``custom_mode = main << 16 | sub << 24``
  (``px4_custom_mode.h``): p1 = CUSTOM_MODE_ENABLED, p2 = main, p3 = sub.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink2

from flightstack.companion.errors import CommandFailed, LinkError
from flightstack.companion.framing import FrameDecoder
from flightstack.vehicle_url import VehicleUrl

M = mavlink2
Message = Any  # pymavlink's messages carry their fields as dynamic attributes

DEFAULT_SYSTEM_ID = 245  # MAVSDK's ground-station default; never the vehicle's own id
DEFAULT_COMPONENT_ID = M.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
AUTOPILOT_COMPONENT = 1
COMMAND_TIMEOUT_S = 0.5  # MAVSDK mavlink_command_sender.cpp
COMMAND_RETRIES = 3
IN_PROGRESS_TIMEOUT_S = 3.0
HEARTBEAT_PERIOD_S = 1.0

CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_COMPONENT_ARM_DISARM = 400
CMD_DO_SET_MODE = 176
CMD_NAV_LAND = 21

# PX4 custom modes (main, sub), px4_custom_mode.h; names as PX4's commander prints them.
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
}

RESULT_NAMES = {
    M.MAV_RESULT_ACCEPTED: "ACCEPTED",
    M.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    M.MAV_RESULT_DENIED: "DENIED",
    M.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    M.MAV_RESULT_FAILED: "FAILED",
    M.MAV_RESULT_IN_PROGRESS: "IN_PROGRESS",
}


def custom_mode_of(mode: str) -> int:
    """PX4 ``custom_mode`` of a mode name (``"OFFBOARD"``, ``"AUTO.LAND"``, ...)."""
    try:
        main, sub = PX4_MODES[mode]
    except KeyError:
        raise ValueError(
            f"unknown PX4 mode {mode!r}: choose one of {', '.join(PX4_MODES)}"
        ) from None
    return (main << 16) | (sub << 24)


def mode_name(custom_mode: int) -> str:
    """The PX4 mode name of a HEARTBEAT ``custom_mode`` (AUTO with sub 0 is MISSION, as PX4)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4 and sub == 0:
        sub = 4
    for name, (m, s) in PX4_MODES.items():
        if m == main and (s == sub or main != 4):
            return name
    return f"UNKNOWN({custom_mode:#x})"


class Transport(Protocol):
    """Bytes to and from the vehicle: datagrams (UDP) or stream chunks (TCP, serial). One
    that knows sets ``waited_s``: how long the newest datagram of the last ``receive`` had
    been waiting on this computer before it was read (``VehicleLink.arrival_wall_s``)."""

    def send(self, data: bytes) -> None: ...

    def receive(self, timeout_s: float) -> list[bytes]:
        """Wait up to ``timeout_s`` for data, then return everything waiting (maybe nothing)."""
        ...

    def close(self) -> None: ...


class UdpTransport:
    """UDP as MAVSDK: ``udpin`` listens and answers whoever spoke last, ``udpout`` sends first.

    No SO_REUSEADDR: a port another process holds is an error here, not a silent split of
    the vehicle's datagrams between two listeners.
    """

    MAX_DATAGRAM = 65_535
    MAX_BATCH = 512  # datagrams per receive call: the caller gets to run between batches

    def __init__(self, host: str, port: int, listen: bool) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.remote: tuple[str, int] | None = None
        self.waited_s = 0.0
        self._stamped = _receive_timestamps(self._socket)
        try:
            if listen:
                self._socket.bind((host, port))
            else:
                self.remote = (socket.gethostbyname(host), port)
        except OSError as exc:
            self._socket.close()
            raise LinkError(f"cannot open UDP {host}:{port}: {exc.strerror or exc}") from None
        self._socket.setblocking(False)

    def send(self, data: bytes) -> None:
        if self.remote is None:
            return  # udpin: nobody to answer yet
        try:
            self._socket.sendto(data, self.remote)
        except OSError:  # ICMP refused or a full buffer: the link supervision notices
            pass

    def receive(self, timeout_s: float) -> list[bytes]:
        if timeout_s > 0:
            ready, _, _ = select.select([self._socket], [], [], timeout_s)
            if not ready:
                return []
        out: list[bytes] = []
        ancillary: list[tuple[int, int, bytes]] = []
        while len(out) < self.MAX_BATCH:
            try:
                if self._stamped:
                    data, ancillary, _, address = self._socket.recvmsg(
                        self.MAX_DATAGRAM, _STAMP_SPACE
                    )
                else:
                    data, address = self._socket.recvfrom(self.MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable reported on a later call
                continue
            self.remote = (address[0], address[1])
            out.append(data)
        self.waited_s = 0.0
        for level, kind, value in ancillary:  # the newest datagram's kernel receive time
            if (level, kind) == (socket.SOL_SOCKET, SO_TIMESTAMPNS) and len(value) >= 16:
                seconds, nanoseconds = _TIMESPEC.unpack_from(value)
                self.waited_s = max(time.time() - (seconds + nanoseconds * 1e-9), 0.0)
        return out

    def close(self) -> None:
        self._socket.close()


SO_TIMESTAMPNS = 35  # Linux: each datagram's receive time (CLOCK_REALTIME), ancillary data
_TIMESPEC = struct.Struct("=qq")  # struct timespec on 64-bit Linux: tv_sec, tv_nsec
_STAMP_SPACE = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0


def _receive_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp every datagram as it arrives (Linux); False where it cannot."""
    if sys.platform != "linux" or not _STAMP_SPACE:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


class MavutilTransport:
    """TCP and serial through pymavlink's ``mavutil`` files (raw bytes only; we parse)."""

    def __init__(self, device: str, baud: int) -> None:
        from pymavlink import mavutil

        try:
            self._conn: Any = mavutil.mavlink_connection(device, baud=baud, autoreconnect=True)
        except (OSError, ValueError) as exc:
            raise LinkError(f"cannot open {device}: {exc}") from None

    def send(self, data: bytes) -> None:
        try:
            self._conn.write(data)
        except OSError:
            pass

    def receive(self, timeout_s: float) -> list[bytes]:
        fd = getattr(self._conn, "fd", None)
        if fd is not None and timeout_s > 0:
            ready, _, _ = select.select([fd], [], [], timeout_s)
            if not ready:
                return []
        try:
            data = self._conn.recv(4096)
        except OSError:
            return []
        return [bytes(data)] if data else []

    def close(self) -> None:
        self._conn.close()


def open_transport(url: VehicleUrl) -> Transport:
    """The transport for a parsed vehicle URL (``flightstack.vehicle_url``)."""
    kind, _, rest = url.device.partition(":")
    if kind in ("udpin", "udpout"):
        host, _, port = rest.rpartition(":")
        return UdpTransport(host, int(port), listen=kind == "udpin")
    return MavutilTransport(url.device, url.baud)


@dataclass(frozen=True)
class Heartbeat:
    system_id: int
    component_id: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return mode_name(self.custom_mode)


@dataclass
class PendingCommand:
    """A COMMAND_LONG in flight: resent until acknowledged or out of attempts."""

    command: int
    params: tuple[float, ...]
    deadline_wall_s: float
    attempts: int = 1
    result: int | None = None
    progress: int | None = None
    gave_up: bool = False

    @property
    def done(self) -> bool:
        return self.result is not None or self.gave_up


@dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    bad_frames: int = 0
    command_retries: int = 0
    setpoints_sent: int = 0


@dataclass
class VehicleLink:
    """One MAVLink connection to one vehicle (see the module docstring)."""

    transport: Transport
    system_id: int = DEFAULT_SYSTEM_ID
    component_id: int = DEFAULT_COMPONENT_ID
    clock: Callable[[], float] = time.monotonic
    recorder: Callable[[bytes, bool], None] | None = None  # (frame, outgoing): the .tlog
    command_timeout_s: float = COMMAND_TIMEOUT_S
    command_retries: int = COMMAND_RETRIES
    stats: LinkStats = field(default_factory=LinkStats)

    def __post_init__(self) -> None:
        self.mav = M.MAVLink(_Sink(self), self.system_id, self.component_id)
        self.mav.robust_parsing = True
        self.frames = FrameDecoder()
        self.target_system: int | None = None
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_wall_s: float | None = None
        self.last_receive_wall_s: float | None = None
        self.arrival_wall_s: float | None = None  # when the newest datagram arrived
        self._pending: list[PendingCommand] = []
        self._next_heartbeat_wall_s = -math.inf

    # --- bytes ------------------------------------------------------------------------------
    def _write(self, frame: bytes) -> None:
        self.transport.send(frame)
        self.stats.sent += 1
        if self.recorder is not None:
            self.recorder(frame, True)

    def send(self, message: Message) -> None:
        self.mav.send(message)

    def poll(self, timeout_s: float) -> list[Message]:
        """Receive for up to ``timeout_s``, parse, track heartbeat and acks, resend commands."""
        messages: list[Message] = []
        datagrams = self.transport.receive(timeout_s)
        if datagrams:
            waited = getattr(self.transport, "waited_s", 0.0)
            self.arrival_wall_s = self.clock() - waited
        for data in datagrams:
            parsed: list[Message] = []
            if self.mav.buf_len() == 0:  # not inside a frame pymavlink is reassembling
                parsed, data = self.frames.decode(data)
            if data:
                try:
                    parsed += self.mav.parse_buffer(data) or []
                except Exception:  # pymavlink raises assorted errors on hostile input
                    self.stats.bad_frames += 1
            for message in parsed:
                if message.get_type() == "BAD_DATA":
                    self.stats.bad_frames += 1
                    continue
                self.stats.received += 1
                if self.recorder is not None:
                    self.recorder(bytes(message.get_msgbuf()), False)
                self._track(message)
                messages.append(message)
        now = self.clock()
        if messages:
            self.last_receive_wall_s = now
        self._service_commands(now)
        if now >= self._next_heartbeat_wall_s:
            self._next_heartbeat_wall_s = now + HEARTBEAT_PERIOD_S
            self.send(
                M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_ONBOARD_CONTROLLER,
                    M.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    M.MAV_STATE_ACTIVE,
                    3,
                )
            )
        return messages

    def _track(self, message: Message) -> None:
        kind = message.get_type()
        if kind == "HEARTBEAT":
            if (
                message.get_srcComponent() == AUTOPILOT_COMPONENT
                and message.autopilot != M.MAV_AUTOPILOT_INVALID
                and (self.target_system is None or message.get_srcSystem() == self.target_system)
            ):
                self.target_system = message.get_srcSystem()
                self.heartbeat = Heartbeat(
                    message.get_srcSystem(), message.get_srcComponent(), message.autopilot,
                    message.base_mode, message.custom_mode, message.system_status,
                )  # fmt: skip
                self.heartbeat_wall_s = self.clock()
        elif kind == "COMMAND_ACK":
            if message.get_srcSystem() != self.target_system:
                return
            if getattr(message, "target_system", 0) not in (0, self.system_id):
                return  # an ack for someone else (MAVSDK receive_command_ack)
            for pending in self._pending:
                if pending.command == message.command and pending.result is None:
                    if message.result == M.MAV_RESULT_IN_PROGRESS:
                        pending.progress = int(message.progress)
                        pending.deadline_wall_s = self.clock() + IN_PROGRESS_TIMEOUT_S
                    else:
                        pending.result = int(message.result)
                    break
            self._pending = [p for p in self._pending if not p.done]

    # --- commands ---------------------------------------------------------------------------
    def _send_command(self, pending: PendingCommand) -> None:
        if self.target_system is None:
            return
        p = list(pending.params) + [math.nan] * (7 - len(pending.params))
        self.send(
            M.MAVLink_command_long_message(
                self.target_system,
                AUTOPILOT_COMPONENT,
                pending.command,
                pending.attempts - 1,
                *p,
            )
        )

    def start_command(self, command: int, *params: float) -> PendingCommand:
        """Send COMMAND_LONG ``command`` now; ``poll`` resends it and collects the ack."""
        pending = PendingCommand(command, tuple(params), self.clock() + self.command_timeout_s)
        # A newer request of the same command replaces an older one still waiting.
        for old in self._pending:
            if old.command == command:
                old.gave_up = True
        self._pending = [p for p in self._pending if not p.done] + [pending]
        self._send_command(pending)
        return pending

    def _service_commands(self, now: float) -> None:
        for pending in self._pending:
            if pending.done or now < pending.deadline_wall_s:
                continue
            if pending.attempts > self.command_retries:
                pending.gave_up = True
                continue
            pending.attempts += 1
            pending.deadline_wall_s = now + self.command_timeout_s
            self.stats.command_retries += 1
            self._send_command(pending)
        self._pending = [p for p in self._pending if not p.done]

    def run_until(
        self,
        done: Callable[[], bool],
        timeout_s: float,
        pump: Callable[[float], object] | None = None,
    ) -> bool:
        """Poll (through ``pump``, if the caller must keep working meanwhile) until ``done``;
        False on timeout (wall seconds)."""
        deadline = self.clock() + timeout_s
        step = pump or self.poll
        while not done():
            remaining = deadline - self.clock()
            if remaining <= 0:
                return False
            step(min(remaining, 0.005))
        return True

    def command(
        self,
        command: int,
        *params: float,
        pump: Callable[[float], object] | None = None,
        name: str | None = None,
    ) -> int:
        """COMMAND_LONG with ack and retries; the MAV_RESULT, or ``CommandFailed`` if no ack."""
        pending = self.start_command(command, *params)
        budget = (self.command_retries + 1) * self.command_timeout_s + IN_PROGRESS_TIMEOUT_S
        self.run_until(lambda: pending.done, budget, pump)
        if pending.result is None:
            label = name or f"command {command}"
            raise CommandFailed(
                f"the vehicle did not acknowledge {label} after {pending.attempts} attempts"
            )
        return pending.result

    def require(
        self,
        command: int,
        *params: float,
        name: str,
        pump: Callable[[float], object] | None = None,
    ) -> None:
        """``command`` that must be ACCEPTED; ``CommandFailed`` names the result otherwise."""
        result = self.command(command, *params, pump=pump, name=name)
        if result != M.MAV_RESULT_ACCEPTED:
            raise CommandFailed(f"the vehicle refused {name}: {RESULT_NAMES.get(result, result)}")

    # --- the vehicle's services -------------------------------------------------------------
    def wait_heartbeat(
        self, timeout_s: float, pump: Callable[[float], object] | None = None
    ) -> Heartbeat:
        """The autopilot's heartbeat; ``LinkError`` if none arrives within ``timeout_s``."""
        if not self.run_until(lambda: self.heartbeat is not None, timeout_s, pump):
            raise LinkError(f"no autopilot heartbeat within {timeout_s:g} s")
        assert self.heartbeat is not None
        return self.heartbeat

    def heartbeat_age_s(self) -> float:
        if self.heartbeat_wall_s is None:
            return math.inf
        return self.clock() - self.heartbeat_wall_s

    def set_message_interval(
        self, message_id: int, rate_hz: float, pump: Callable[[float], object] | None = None
    ) -> int:
        """Stream ``message_id`` at ``rate_hz`` (0: off); the MAV_RESULT."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return self.command(
            CMD_SET_MESSAGE_INTERVAL, float(message_id), interval_us, pump=pump,
            name=f"SET_MESSAGE_INTERVAL({message_id})",
        )  # fmt: skip

    def request_message(
        self, message_id: int, pump: Callable[[float], object] | None = None
    ) -> int:
        return self.command(
            CMD_REQUEST_MESSAGE, float(message_id), pump=pump,
            name=f"REQUEST_MESSAGE({message_id})",
        )  # fmt: skip

    def set_mode(self, mode: str, pump: Callable[[float], object] | None = None) -> None:
        main, sub = PX4_MODES[mode]
        armed = self.heartbeat is not None and self.heartbeat.armed
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        self.require(
            CMD_DO_SET_MODE, float(base), float(main), float(sub), pump=pump, name=f"mode {mode}"
        )

    def start_set_mode(self, mode: str) -> PendingCommand:
        """DO_SET_MODE without waiting (failsafes and signal handlers)."""
        main, sub = PX4_MODES[mode]
        return self.start_command(
            CMD_DO_SET_MODE, float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)
        )

    def arm(self, pump: Callable[[float], object] | None = None) -> None:
        self.require(CMD_COMPONENT_ARM_DISARM, 1.0, pump=pump, name="arming")

    def send_attitude_target(
        self,
        time_boot_ms: int,
        q_frd_to_ned: tuple[float, float, float, float],
        thrust_normalised: float,
        body_rate_frd_radps: tuple[float, float, float] | None,
    ) -> None:
        """SET_ATTITUDE_TARGET; rates None sets the ignore-rates bits (MAVSDK's 0x07)."""
        if self.target_system is None:
            return
        mask = 0x07 if body_rate_frd_radps is None else 0
        rates = body_rate_frd_radps or (0.0, 0.0, 0.0)
        self.send(
            M.MAVLink_set_attitude_target_message(
                time_boot_ms & 0xFFFFFFFF,
                self.target_system,
                AUTOPILOT_COMPONENT,
                mask,
                list(q_frd_to_ned),
                rates[0],
                rates[1],
                rates[2],
                thrust_normalised,
            )
        )
        self.stats.setpoints_sent += 1

    def close(self) -> None:
        self.transport.close()


class _Sink:
    """The file-like object pymavlink's ``MAVLink`` writes packed frames to."""

    def __init__(self, link: VehicleLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        self.link._write(bytes(data))
