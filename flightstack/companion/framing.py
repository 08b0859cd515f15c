"""The hot telemetry's MAVLink 2 frames decoded with precompiled structs.

pymavlink parses byte by byte through a general state machine (10-17 µs a message); at
``--speedup 10`` the companion receives thousands of messages a second, nearly all of a
few ids. ``FrameDecoder`` takes the complete, unsigned MAVLink 2 frames of those ids at the
start of a datagram, checks their checksum (with the message's CRC_EXTRA), unpacks the
payload (zero-extended where MAVLink 2 trimmed it) in one ``struct`` call and builds
pymavlink's own message object, with the header, frame and CRC pymavlink would give it
(about 4 µs). At the first frame it does not take (another id, signed, MAVLink 1, a bad
checksum, a partial frame, garbage) it stops and returns the rest for pymavlink, which
keeps every other behaviour: robust parsing, BAD_DATA, unknown ids, stream reassembly.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator import mavcrc

M = mavlink2
MARKER_V2 = 0xFD
HEADER_LEN = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid (3 bytes)
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")

HOT_MESSAGES: tuple[type[Any], ...] = (
    M.MAVLink_highres_imu_message,
    M.MAVLink_hil_state_quaternion_message,
    M.MAVLink_gps_raw_int_message,
)


def checksum(data: bytes, crc_extra: int) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``data`` then ``crc_extra`` (pymavlink's ``x25crc``)."""
    fast = mavcrc.mcrf4xx
    if fast is not None:
        return int(fast(bytes((crc_extra,)), fast(data, 0xFFFF)))
    crc = mavcrc.x25crc(data)
    crc.accumulate(bytes((crc_extra,)))
    return int(crc.crc)


@dataclass(frozen=True)
class _Layout:
    """How one message id's payload unpacks into its constructor's arguments."""

    cls: type[Any]
    crc_extra: int
    unpacker: struct.Struct
    pick: Callable[[tuple[Any, ...]], tuple[Any, ...]]  # wire order -> declared order
    arrays: tuple[tuple[int, int, int], ...]  # (argument, start in the unpacked tuple, length)

    @classmethod
    def of(cls, message: type[Any]) -> _Layout:
        lengths, orders = list(message.lengths), list(message.orders)
        starts = [sum(lengths[:i]) for i in range(len(lengths))]
        pick = operator.itemgetter(*(starts[o] for o in orders))
        arrays = tuple((i, starts[o], lengths[o]) for i, o in enumerate(orders) if lengths[o] > 1)
        return cls(message, message.crc_extra, message.unpacker, pick, arrays)

    def arguments(self, payload: bytes) -> list[Any]:
        size = self.unpacker.size
        if len(payload) != size:  # trimmed zeros, or extensions newer than the dialect
            payload = (payload + bytes(size))[:size]
        values = self.unpacker.unpack(payload)
        out = list(self.pick(values))
        for i, start, length in self.arrays:
            out[i] = list(values[start : start + length])
        return out


class FrameDecoder:
    """Decodes the leading frames of a datagram that are of ``messages`` (module doc)."""

    def __init__(self, messages: Iterable[type[Any]] = HOT_MESSAGES) -> None:
        self._layouts = {m.id: _Layout.of(m) for m in messages}
        self.decoded = 0

    def decode(self, data: bytes) -> tuple[list[Any], bytes]:
        """The messages decoded from the start of ``data``, and what is left for pymavlink."""
        data = bytes(data)
        out: list[Any] = []
        offset, end = 0, len(data)
        layouts = self._layouts
        while end - offset >= HEADER_LEN + 2 and data[offset] == MARKER_V2:
            _, plen, incompat, compat, seq, system, component, low, high = _HEADER.unpack_from(
                data, offset
            )
            msg_id = low | high << 16
            layout = layouts.get(msg_id)
            stop = offset + HEADER_LEN + plen + 2
            if layout is None or incompat != 0 or stop > end:
                break  # another id, signed or unknown flags, or a partial frame
            (crc,) = _CRC.unpack_from(data, stop - 2)
            if crc != checksum(data[offset + 1 : stop - 2], layout.crc_extra):
                break  # pymavlink reports it as bad data
            try:
                message = layout.cls(*layout.arguments(data[offset + HEADER_LEN : stop - 2]))
            except (struct.error, TypeError, ValueError):
                break
            frame = bytearray(data[offset:stop])
            message._msgbuf = frame
            message._payload = frame[6:-2]  # as pymavlink's decode sets it
            message._crc = crc
            message._header = M.MAVLink_header(
                msg_id, incompat, compat, plen, seq, system, component
            )
            out.append(message)
            offset = stop
        self.decoded += len(out)
        return out, data[offset:] if offset else data
