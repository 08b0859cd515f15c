"""The vehicle's direct stream encoding (``PayloadCodec`` + ``Link.send_payload``) gives the
frames pymavlink gives: every stream decoded by pymavlink carries the values of the
pymavlink message built from the same snapshot."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sitl.mavlink import telemetry
from sitl.mavlink.codec import PayloadCodec
from sitl.mavlink.link import Link, pack_payload
from sitl.mavlink.transport import LoopbackTransport
from sitl.vehicle.simulator import Simulator, SimulatorConfig


@pytest.fixture(scope="module")
def snapshot() -> telemetry.VehicleSnapshot:
    sim = Simulator(SimulatorConfig())
    for _ in range(300):  # EKF initialised, GPS fix: every stream has something to say
        sim.cycle()
    return sim.snapshot()


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    if isinstance(a, list | tuple):
        return isinstance(b, list | tuple) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _variants(s: telemetry.VehicleSnapshot) -> list[tuple[str, telemetry.Fields | None]]:
    out = [(name, spec.fields(s)) for name, spec in telemetry.STREAMS.items()]
    for mag in (False, True):
        for baro in (False, True):
            out.append(("HIGHRES_IMU", telemetry.highres_imu_fields(s, mag, baro)))
    return out


def test_every_stream_decodes_to_the_pymavlink_message_values(snapshot):
    (vehicle, client) = LoopbackTransport.pair()
    link = Link("gcs", vehicle, 7, component_id=1)
    link.mav.seq = 250  # the sequence wraps on the way
    parser = mavlink2.MAVLink(None, 255, 190)
    checked = 0
    for name, fields in _variants(snapshot):
        assert fields is not None, name
        spec = telemetry.STREAMS[name]
        reference = spec.codec.message(fields)  # what pymavlink itself builds and packs
        payload = spec.codec.pack(fields)
        assert payload == pack_payload(reference, link.mav), name
        if name != "HIGHRES_IMU":  # the public builders: the same message
            built = telemetry.BUILDERS[name](snapshot)
            assert built is not None and pack_payload(built, link.mav) == payload, name
        link.send_payload(spec.codec, fields, payload)
        frames = client.receive()
        assert len(frames) == 1
        decoded = parser.parse_buffer(frames[0][0])
        assert decoded is not None and len(decoded) == 1, name
        message = decoded[0]
        assert message.get_type() == name
        assert message.get_srcSystem() == 7 and message.get_srcComponent() == 1
        expected = parser.decode(bytearray(reference.pack(mavlink2.MAVLink(None, 7, 1))))
        for field_name in reference.get_fieldnames():
            assert _same(getattr(message, field_name), getattr(expected, field_name)), (
                name,
                field_name,
            )
        checked += 1
    assert checked == len(telemetry.STREAMS) + 4
    assert link.mav.seq == (250 + checked) & 0xFF and link.stats.sent == checked
    assert parser.total_receive_errors == 0


def test_codec_fills_extension_defaults_and_refuses_char_arrays():
    codec = PayloadCodec(mavlink2.MAVLink_sys_status_message)
    short = (1, 2, 3, 0, 16000, 120, 90, 0, 0, 0, 0, 0, 0)
    assert codec.pack(short) == pack_payload(
        mavlink2.MAVLink_sys_status_message(*short), mavlink2.MAVLink(None, 1, 1)
    )
    with pytest.raises(ValueError, match="fields"):
        codec.pack((1, 2))
    with pytest.raises(ValueError, match="char"):
        PayloadCodec(mavlink2.MAVLink_statustext_message)


def test_trailing_zeros_are_trimmed_but_one_byte_stays():
    codec = PayloadCodec(mavlink2.MAVLink_extended_sys_state_message)
    assert codec.pack((0, 0)) == b"\x00"
    assert codec.pack((0, 1)) == b"\x00\x01"
