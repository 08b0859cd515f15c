"""Links to a vehicle for ``mission.transfer``: pymavlink over a MAVSDK-style URL, or an
in-memory simulated vehicle with seeded packet loss for tests and statistics.

``VehicleLink.connect(url, timeout_s)`` opens the URL (``flightstack.vehicle_url``), waits
for an autopilot's HEARTBEAT and takes the target system and component from it, as MAVSDK
does (``has_autopilot`` needs component 1; reference/mavlink_px4.md §1). The client speaks
as system 255, component 190 (MISSIONPLANNER, which PX4's mission manager accepts like its
own id). On URLs where the vehicle cannot know our address yet (``udpout``, ``tcp``,
serial) it sends a GCS HEARTBEAT each second until the vehicle answers.

``SimulatedVehicleLink`` is the vehicle's real mission server
(``sitl.mavlink.mission_protocol.MissionServer``) behind an in-memory channel that packs
and parses every MAVLink 2 frame, drops each one with probability ``loss`` in either
direction (a seeded numpy Generator) and runs on a simulated clock: the vehicle polls its
link every ``poll_period_s`` (the SITL's 4 ms control period) and the client's waits
advance that clock, so a transfer that takes minutes of retries runs in milliseconds.
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections import deque
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink: MAVLink 2 framing from the start

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.vehicle_url import VehicleUrl, VehicleUrlError, parse_vehicle_url
from sitl.mavlink.mission_protocol import MissionServer
from sitl.vehicle.mission_store import MissionStore

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
AUTOPILOT_COMPONENT_ID = 1
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
RECEIVE_BUFFER_BYTES = 1 << 20


class LinkError(Exception):
    """The vehicle cannot be reached: bad URL, port in use, no heartbeat; says which."""


class VehicleLink:
    """A pymavlink connection to one autopilot, satisfying ``transfer.MavlinkTransport``."""

    def __init__(self, connection: Any, url: VehicleUrl, heartbeat: Any) -> None:
        self._connection = connection
        self.url = url
        self.heartbeat = heartbeat
        self._target = (int(heartbeat.get_srcSystem()), int(heartbeat.get_srcComponent()))

    # -- opening --------------------------------------------------------------------------

    @classmethod
    def connect(
        cls,
        url: str,
        timeout_s: float,
        *,
        system_id: int | None = None,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = GCS_COMPONENT_ID,
    ) -> VehicleLink:
        """Open ``url`` and wait up to ``timeout_s`` for an autopilot's HEARTBEAT (of
        ``system_id`` if given). Raises ``LinkError`` naming the URL and the problem."""
        try:
            parsed = parse_vehicle_url(url)
        except VehicleUrlError as exc:
            raise LinkError(str(exc)) from None
        _resolve(parsed)
        try:
            connection = mavutil.mavlink_connection(
                parsed.device,
                baud=parsed.baud,
                source_system=source_system,
                source_component=source_component,
                autoreconnect=False,
            )
        except Exception as exc:  # pymavlink raises OSError, serial errors, ValueError
            raise LinkError(f"cannot open {url}: {exc}") from None
        port = getattr(connection, "port", None)
        if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
            # Telemetry arrives at hundreds of messages a second; a roomy buffer keeps a
            # busy client from dropping the one answer it waits for.
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        try:
            heartbeat = _wait_heartbeat(connection, parsed, timeout_s, system_id)
        except BaseException:
            connection.close()
            raise
        return cls(connection, parsed, heartbeat)

    # -- MavlinkTransport -----------------------------------------------------------------

    @property
    def source_system(self) -> int:
        return int(self._connection.mav.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self._connection.mav.srcComponent)

    @property
    def target_system(self) -> int:
        return self._target[0]

    @property
    def target_component(self) -> int:
        return self._target[1]

    def send(self, message: Any) -> None:
        self._connection.mav.send(message)

    def receive(self, timeout_s: float) -> Any | None:
        return _receive(self._connection, timeout_s)

    def now(self) -> float:
        return time.monotonic()

    def close(self) -> None:
        self._connection.close()

    def __enter__(self) -> VehicleLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _resolve(parsed: VehicleUrl) -> None:
    """Name an unknown host now; pymavlink would swallow the error on every send."""
    kind, _, rest = parsed.device.partition(":")
    if kind not in ("udpin", "udpout", "tcp", "tcpin"):
        return
    host = rest.rpartition(":")[0]
    try:
        socket.getaddrinfo(host, None)
    except OSError as exc:
        raise LinkError(f"cannot resolve host {host!r} of {parsed.url}: {exc}") from None


def _receive(connection: Any, timeout_s: float) -> Any | None:
    end = time.monotonic() + max(timeout_s, 0.0)
    while True:
        try:
            message = connection.recv_msg()
        except OSError as exc:
            raise LinkError(f"link to the vehicle failed: {exc}") from None
        if message is not None and message.get_type() != "BAD_DATA":
            return message
        remaining = end - time.monotonic()
        if remaining <= 0:
            return None
        connection.select(min(remaining, 0.05))


def _is_autopilot(message: Any) -> bool:
    return bool(
        message.get_type() == "HEARTBEAT"
        and message.type != MAV_TYPE_GCS
        and message.autopilot != MAV_AUTOPILOT_INVALID
    )


def _wait_heartbeat(
    connection: Any, parsed: VehicleUrl, timeout_s: float, system_id: int | None
) -> Any:
    end = time.monotonic() + timeout_s
    next_beat = time.monotonic()
    fallback = None  # an autopilot heartbeat from a component other than 1
    while True:
        now = time.monotonic()
        if not parsed.is_listening and now >= next_beat:
            connection.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_beat = now + 1.0
        remaining = end - now
        if remaining <= 0:
            if fallback is not None:
                return fallback
            who = f"system {system_id}" if system_id is not None else "an autopilot"
            raise LinkError(
                f"no heartbeat from {who} on {parsed.url} within {timeout_s:g} s "
                "(is the vehicle running and sending to this address?)"
            )
        message = _receive(connection, min(remaining, max(next_beat - now, 0.01)))
        if message is None or not _is_autopilot(message):
            continue
        if system_id is not None and message.get_srcSystem() != system_id:
            continue
        if message.get_srcComponent() == AUTOPILOT_COMPONENT_ID:
            return message
        fallback = fallback or message


# -- the simulated vehicle ------------------------------------------------------------------


class _Buffer:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> None:
        self.data += data

    def take(self) -> bytes:
        out = bytes(self.data)
        self.data.clear()
        return out


class SimulatedVehicleLink:
    """A vehicle's ``MissionServer`` over a lossy in-memory channel on a simulated clock.

    ``loss`` is the probability that any one frame is dropped, drawn independently per
    frame and direction from ``rng``. Client frames reach the vehicle at its next poll at
    least ``latency_s`` after they were sent; the vehicle's answers are delivered at once.
    ``on_command(message) -> MAV_RESULT`` answers COMMAND_LONG if given; ``drop(direction,
    message)`` (direction ``"up"`` to the vehicle, ``"down"`` to the client) drops chosen
    messages on top of the random loss.
    """

    def __init__(
        self,
        store: MissionStore | None = None,
        *,
        loss: float = 0.0,
        rng: np.random.Generator | None = None,
        poll_period_s: float = 0.004,
        latency_s: float = 0.0005,
        system_id: int = 1,
        component_id: int = AUTOPILOT_COMPONENT_ID,
        on_command: Callable[[Any], int] | None = None,
        drop: Callable[[str, Any], bool] | None = None,
    ) -> None:
        if not (math.isfinite(loss) and 0.0 <= loss < 1.0):
            raise ValueError(f"loss must be in [0, 1), got {loss!r}")
        if not (math.isfinite(poll_period_s) and poll_period_s > 0):
            raise ValueError(f"poll_period_s must be > 0, got {poll_period_s!r}")
        self.store = store if store is not None else MissionStore()
        self.loss = loss
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.poll_period_s = poll_period_s
        self.latency_s = latency_s
        self.on_command = on_command
        self.drop = drop
        self._to_client = _Buffer()
        self._vehicle_mav = mavlink2.MAVLink(self._to_client, system_id, component_id)
        self._vehicle_parser = mavlink2.MAVLink(None, system_id, component_id)
        self._client_out = _Buffer()
        self._client_mav = mavlink2.MAVLink(self._client_out, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        self._client_parser = mavlink2.MAVLink(None, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        self.server = MissionServer(self.store, self._vehicle_mav, statustext=False)
        self._time_s = 0.0
        self._next_poll_s = poll_period_s
        self._in_flight: deque[tuple[float, bytes]] = deque()
        self._inbox: deque[Any] = deque()
        self.frames_sent = 0
        self.frames_dropped = 0

    @property
    def source_system(self) -> int:
        return GCS_SYSTEM_ID

    @property
    def source_component(self) -> int:
        return GCS_COMPONENT_ID

    @property
    def target_system(self) -> int:
        return int(self._vehicle_mav.srcSystem)

    @property
    def target_component(self) -> int:
        return int(self._vehicle_mav.srcComponent)

    def now(self) -> float:
        return self._time_s

    def send(self, message: Any) -> None:
        self._client_mav.send(message)
        frame = self._client_out.take()
        self.frames_sent += 1
        if self._lost() or (self.drop is not None and self.drop("up", message)):
            self.frames_dropped += 1
            return
        self._in_flight.append((self._time_s + self.latency_s, frame))

    def receive(self, timeout_s: float) -> Any | None:
        deadline = self._time_s + max(timeout_s, 0.0)
        while not self._inbox:
            if self._next_poll_s > deadline:
                self._time_s = max(self._time_s, deadline)
                return None
            self._time_s = self._next_poll_s
            self._next_poll_s += self.poll_period_s
            self._poll()
        return self._inbox.popleft()

    def advance(self, duration_s: float) -> None:
        """Let ``duration_s`` of simulated time pass, discarding what the client missed."""
        end = self._time_s + duration_s
        while self.receive(end - self._time_s) is not None:
            pass

    def _lost(self) -> bool:
        return self.loss > 0 and float(self.rng.random()) < self.loss

    def _poll(self) -> None:
        t = self._time_s
        while self._in_flight and self._in_flight[0][0] <= t:
            _, frame = self._in_flight.popleft()
            for message in self._vehicle_parser.parse_buffer(frame) or []:
                if not self.server.handle(message, t):
                    self._other(message)
        self.server.tick(t)
        for message in self._client_parser.parse_buffer(self._to_client.take()) or []:
            self.frames_sent += 1
            if self._lost() or (self.drop is not None and self.drop("down", message)):
                self.frames_dropped += 1
            else:
                self._inbox.append(message)

    def _other(self, message: Any) -> None:
        if message.get_type() != "COMMAND_LONG" or self.on_command is None:
            return
        result = int(self.on_command(message))
        self._vehicle_mav.command_ack_send(
            message.command, result, 0, 0, message.get_srcSystem(), message.get_srcComponent()
        )
