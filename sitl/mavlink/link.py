"""One MAVLink 2 link of the vehicle: framing over a transport, and its telemetry streams.

PX4 runs several links with their own stream rates (an onboard/API link to 14540+i and a
GCS link to 14550); ``Link`` is one of them. Incoming bytes that do not parse (bad CRC,
random payloads, unknown messages) are counted and dropped: they never raise.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

from sitl.mavlink.codec import PayloadCodec
from sitl.mavlink.transport import Address, Transport

_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


@njit(cache=True)
def x25_crc(data: bytes, crc_extra: int) -> int:
    """MAVLink's checksum of ``data`` then the message's CRC_EXTRA byte (pymavlink's x25crc,
    which runs a Python loop per byte: the hottest part of packing a telemetry frame)."""
    accum = 0xFFFF
    for i in range(len(data) + 1):
        b = data[i] if i < len(data) else crc_extra
        tmp = (b ^ (accum & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        accum = ((accum >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return accum


def _return_payload(
    mav: Any, crc_extra: int, payload: bytes, force_mavlink1: bool = False
) -> bytes:
    return payload


def pack_payload(message: mavlink2.MAVLink_message, mav: mavlink2.MAVLink) -> bytes:
    """The message's MAVLink 2 payload, trailing zeros trimmed. It does not depend on the
    link (sequence and ids live in the header), so a message going out on several links is
    packed once and framed per link."""
    message._pack = _return_payload  # type: ignore[method-assign]  # this instance only
    try:
        payload: bytes = message.pack(mav)
    finally:
        del message._pack
    plen = len(payload)
    if plen > 1 and payload[plen - 1] == 0:  # MAVLink 2 trims trailing zeros
        payload = payload.rstrip(b"\x00") or payload[:1]
    return payload


def frame_payload(
    payload: bytes, msg_id: int, crc_extra: int, seq: int, src_system: int, src_component: int
) -> bytes:
    """The unsigned MAVLink 2 frame of a (trimmed) ``payload``: header, payload, checksum."""
    header = _HEADER_V2.pack(
        253, len(payload), 0, 0, seq, src_system, src_component, msg_id & 0xFFFF, msg_id >> 16
    )
    return header + payload + _CRC.pack(x25_crc(header[1:] + payload, crc_extra))


def frame_v2(
    message: mavlink2.MAVLink_message, mav: mavlink2.MAVLink, payload: bytes | None = None
) -> bytes:
    """The unsigned MAVLink 2 frame pymavlink's ``message.pack(mav)`` gives, byte for byte
    (tests/test_vehicle_server.py checks it), with the message's packing state set alike.
    ``payload``: the message's ``pack_payload``, if already packed for another link."""
    if payload is None:
        payload = pack_payload(message, mav)
    plen = len(payload)
    msg_id = message._header.msgId
    seq, src_system, src_component = mav.seq, mav.srcSystem, mav.srcComponent
    frame = frame_payload(payload, msg_id, message.crc_extra, seq, src_system, src_component)
    message._payload = payload
    message._header = mavlink2.MAVLink_header(msg_id, 0, 0, plen, seq, src_system,
                                              src_component)  # fmt: skip
    message._msgbuf = bytearray(frame)
    message._crc = _CRC.unpack_from(frame, len(frame) - 2)[0]
    return frame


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
        self._next_due_s = 0.0  # the earliest next_s of the streams (due() is 250 Hz)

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

    def send(self, message: mavlink2.MAVLink_message, payload: bytes | None = None) -> None:
        """Frame and send ``message``; ``payload`` is its ``pack_payload`` if already known."""
        mav = self.mav
        if mav.signing.sign_outgoing or mav.send_callback is not None:
            mav.send(message)
            return
        # What MAVLink.send does, with the frame packed by frame_v2.
        self._sent(frame_v2(message, mav, payload))

    def send_payload(self, codec: PayloadCodec, fields: Sequence[Any], payload: bytes) -> None:
        """Frame and send the message of ``fields``, packed by ``codec`` into ``payload``
        (packed once for every link), without a pymavlink message object."""
        mav = self.mav
        if mav.signing.sign_outgoing or mav.send_callback is not None:
            mav.send(codec.message(fields))
            return
        self._sent(
            frame_payload(
                payload, codec.msg_id, codec.crc_extra, mav.seq, mav.srcSystem, mav.srcComponent
            )
        )

    def _sent(self, frame: bytes) -> None:
        """Send ``frame`` and account for it as ``MAVLink.send`` does."""
        self.transport.send(frame)
        self.stats.sent += 1
        if self.recorder is not None:
            self.recorder(frame)
        mav = self.mav
        mav.seq = (mav.seq + 1) & 0xFF
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)

    def set_interval(self, message_name: str, interval_s: float | None) -> None:
        """Stream ``message_name`` every ``interval_s``; None stops it."""
        if interval_s is None:
            self.streams.pop(message_name, None)
        else:
            self.streams[message_name] = Stream(interval_s)
        self._next_due_s = min((s.next_s for s in self.streams.values()), default=0.0)

    def default_interval(self, message_name: str) -> float | None:
        rate = self.rates_hz.get(message_name, 0.0)
        return 1.0 / rate if rate > 0 else None

    def due(self, time_s: float) -> list[str]:
        """The streams due at ``time_s``; each is rescheduled one interval on."""
        if time_s + 1e-9 < self._next_due_s:
            return []
        names = []
        next_due = math.inf
        reached = time_s + 1e-9
        for name, stream in self.streams.items():
            next_s = stream.next_s
            if reached >= next_s:
                names.append(name)
                # Keep the grid but never fall behind by more than one interval.
                next_s = stream.next_s = max(next_s + stream.interval_s, time_s)
            if next_s < next_due:
                next_due = next_s
        self._next_due_s = next_due
        return names

    def close(self) -> None:
        self.transport.close()
