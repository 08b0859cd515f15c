"""Hostile MAVLink input for the tests."""

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc


def valid_frame(msg_id: int, payload: bytes, seq: int = 0) -> bytes:
    """A MAVLink 2 frame whose CRC is right for ``msg_id`` but whose payload is arbitrary."""
    header = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, 245, 190]) + msg_id.to_bytes(3, "little")
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([mavlink2.mavlink_map[msg_id].crc_extra]))
    return header + payload + crc.crc.to_bytes(2, "little")
