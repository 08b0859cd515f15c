"""One MAVLink 2 link of the vehicle: framing over a transport, and its telemetry streams.

PX4 runs several links with their own stream rates (an onboard/API link to 14540+i and a
GCS link to 14550); ``Link`` is one of them. Incoming bytes that do not parse (bad CRC,
random payloads, unknown messages) are counted and dropped: they never raise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from sitl.mavlink.transport import Address, Transport


@dataclass
class LinkStats:
    received: int = 0
    sent: int = 0
    bad_frames: int = 0
    unknown: int = 0


@dataclass
class Stream:
    """A periodic message: its interval in simulation seconds and when it is next due."""

    interval_s: float
    next_s: float = 0.0


class _TransportFile:
    """The file-like sink pymavlink's ``MAVLink`` writes packed frames to."""

    def __init__(self, link: Link) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        frame = bytes(data)
        self.link.transport.send(frame)
        self.link.stats.sent += 1
        if self.link.recorder is not None:
            self.link.recorder(frame)


@dataclass
class Link:
    name: str
    transport: Transport
    system_id: int
    component_id: int = 1
    rates_hz: dict[str, float] = field(default_factory=dict)  # message name -> default rate
    stats: LinkStats = field(default_factory=LinkStats)
    recorder: Callable[[bytes], None] | None = None  # every frame sent and received (tlog)

    def __post_init__(self) -> None:
        self.mav = self._fresh_parser()
        self.streams: dict[str, Stream] = {
            name: Stream(1.0 / rate) for name, rate in self.rates_hz.items() if rate > 0
        }

    def receive(self) -> list[tuple[mavlink2.MAVLink_message, Address]]:
        """Every message that arrived since the last call, with the address it came from."""
        messages = []
        for data, address in self.transport.receive():
            try:
                parsed = self.mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises assorted errors on hostile input
                self.stats.bad_frames += 1
                self.mav = self._fresh_parser()
                continue
            for message in parsed:
                if message.get_type() == "BAD_DATA":
                    self.stats.bad_frames += 1
                    continue
                self.stats.received += 1
                messages.append((message, address))
                if self.recorder is not None:
                    self.recorder(bytes(message.get_msgbuf()))
            self._drop_partial_frame()
        return messages

    def _drop_partial_frame(self) -> None:
        """A MAVLink frame never spans UDP datagrams: whatever is left unparsed at the end of
        one is garbage, and must not swallow the frames of the next."""
        mav = self.mav
        if mav.buf_len() > 0:
            self.stats.bad_frames += 1
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False

    def _fresh_parser(self) -> mavlink2.MAVLink:
        mav = mavlink2.MAVLink(_TransportFile(self), self.system_id, self.component_id)
        mav.robust_parsing = True
        if hasattr(self, "mav"):
            mav.seq = self.mav.seq
        return mav

    def send(self, message: mavlink2.MAVLink_message) -> None:
        self.mav.send(message)

    def set_interval(self, message_name: str, interval_s: float | None) -> None:
        """Stream ``message_name`` every ``interval_s``; None stops it."""
        if interval_s is None:
            self.streams.pop(message_name, None)
        else:
            self.streams[message_name] = Stream(interval_s)

    def default_interval(self, message_name: str) -> float | None:
        rate = self.rates_hz.get(message_name, 0.0)
        return 1.0 / rate if rate > 0 else None

    def due(self, time_s: float) -> list[str]:
        """The streams due at ``time_s``; each is rescheduled one interval on."""
        names = []
        for name, stream in self.streams.items():
            if time_s + 1e-9 >= stream.next_s:
                names.append(name)
                # Keep the grid but never fall behind by more than one interval.
                stream.next_s = max(stream.next_s + stream.interval_s, time_s)
        return names

    def close(self) -> None:
        self.transport.close()
