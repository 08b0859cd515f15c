"""The fast path for the high-rate telemetry: pymavlink's messages, byte for byte, or none."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.companion.framing import HOT_MESSAGES, FrameDecoder
from flightstack.companion.link import VehicleLink

SAMPLES = [
    M.MAVLink_highres_imu_message(
        123_456_789, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 950.0, 0.0, 100.0, 25.0,
        0x1FFF,
    ),
    M.MAVLink_hil_state_quaternion_message(
        123_456_789, [0.9, 0.1, -0.3, 0.2], 0.1, 0.2, 0.3, 96_000_000, 418_500_000, 1_200_000,
        1, -2, 3, 0, 0, 0, 0, 0,
    ),  # trailing zero fields: MAVLink 2 trims them from the payload
    M.MAVLink_gps_raw_int_message(5_000, 3, 96_000_000, 418_500_000, 1_200_000, 70, 90, 150,
                                  9_000, 12, 0, 20, 30, 0, 0, 0),
]  # fmt: skip


def frame(message, seq: int = 7, system: int = 1, component: int = 1) -> bytes:
    mav = M.MAVLink(None, system, component)
    mav.seq = seq
    return message.pack(mav)


def same(a, b) -> bool:
    da, db = dict(a.__dict__), dict(b.__dict__)
    return da.pop("_header").__dict__ == db.pop("_header").__dict__ and da == db


def test_the_hot_messages_decode_exactly_as_pymavlink_decodes_them():
    assert {m.id for m in HOT_MESSAGES} == {m.get_msgId() for m in SAMPLES}
    decoder = FrameDecoder()
    for message in SAMPLES:
        data = frame(message)
        reference = M.MAVLink(None, 0, 0).parse_buffer(data)[0]
        decoded, rest = decoder.decode(data)
        assert rest == b"" and len(decoded) == 1
        assert same(decoded[0], reference), message.get_type()
    assert decoder.decoded == len(SAMPLES)


def test_several_frames_in_one_datagram_stop_at_the_first_one_not_taken():
    heartbeat = M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    data = frame(SAMPLES[0]) + frame(SAMPLES[1]) + frame(heartbeat) + frame(SAMPLES[2])
    decoded, rest = FrameDecoder().decode(data)
    assert [m.get_type() for m in decoded] == ["HIGHRES_IMU", "HIL_STATE_QUATERNION"]
    assert rest == frame(heartbeat) + frame(SAMPLES[2])


@pytest.mark.parametrize("damage", ["crc", "signed", "partial", "garbage"])
def test_anything_unusual_is_left_to_pymavlink(damage):
    data = bytearray(frame(SAMPLES[0]))
    if damage == "crc":
        data[-1] ^= 0xFF
    elif damage == "signed":
        data[2] = 0x01  # incompat flag SIGNED (the signature block itself is missing)
    elif damage == "partial":
        data = data[:-5]
    else:
        data = bytearray(b"\x00\x01\x02") + data
    decoded, rest = FrameDecoder().decode(bytes(data))
    assert decoded == [] and rest == bytes(data)


class Datagrams:
    def __init__(self, datagrams: list[bytes]) -> None:
        self.datagrams = datagrams

    def send(self, data: bytes) -> None:
        pass

    def receive(self, timeout_s: float) -> list[bytes]:
        out, self.datagrams = self.datagrams, []
        return out

    def close(self) -> None:
        pass


def test_the_link_delivers_fast_and_pymavlink_frames_in_order_and_counts_bad_ones():
    heartbeat = M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    bad = bytearray(frame(SAMPLES[0]))
    bad[-1] ^= 0xFF
    tcp_like = frame(SAMPLES[2])  # a frame split across two chunks of a stream
    link = VehicleLink(Datagrams([
        frame(SAMPLES[0]) + frame(heartbeat), bytes(bad), tcp_like[:20], tcp_like[20:],
        frame(SAMPLES[1]),
    ]))  # fmt: skip
    kinds = [m.get_type() for m in link.poll(0.0)]
    assert kinds == ["HIGHRES_IMU", "HEARTBEAT", "GPS_RAW_INT", "HIL_STATE_QUATERNION"]
    assert link.stats.bad_frames == 1 and link.frames.decoded == 2
