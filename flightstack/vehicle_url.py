"""Vehicle connection URLs in MAVSDK's syntax, translated to pymavlink devices.

MAVSDK (``src/mavsdk/core/cli_arg.cpp``) accepts ``udpin://HOST:PORT`` (listen),
``udpout://HOST:PORT`` (send first), ``tcpin://HOST:PORT``, ``tcpout://HOST:PORT`` and
``serial://DEVICE[:BAUD]``; the older ``udp://[HOST]:PORT`` means listen and
``tcp://HOST:PORT`` means connect. pymavlink's ``mavlink_connection`` wants
``udpin:HOST:PORT``, ``udpout:…``, ``tcpin:…``, ``tcp:…`` or a device path and a baud rate.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_VEHICLE_URL = "udpin://0.0.0.0:14540"
DEFAULT_BAUD = 57600

_SCHEMES = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcpin": "tcpin",
    "tcpout": "tcp",
    "tcp": "tcp",
}
_NETWORK_URL = re.compile(r"^(?P<scheme>[a-z]+)://(?P<host>[^:/\s]*):(?P<port>\d+)$")
_SERIAL_URL = re.compile(r"^serial://(?P<device>/[^:\s]+)(?::(?P<baud>\d+))?$")


class VehicleUrlError(ValueError):
    """A connection URL that names no usable endpoint; the message says what is wrong."""


@dataclass(frozen=True)
class VehicleUrl:
    """A parsed URL: ``device`` and ``baud`` are what ``mavutil.mavlink_connection`` takes."""

    url: str
    device: str
    baud: int = DEFAULT_BAUD

    @property
    def is_listening(self) -> bool:
        """True when this side waits for the vehicle to speak first."""
        return self.device.startswith(("udpin:", "tcpin:"))


def parse_vehicle_url(url: str) -> VehicleUrl:
    """Parse ``url``; ``VehicleUrlError`` explains any malformed part."""
    text = url.strip()
    serial = _SERIAL_URL.match(text)
    if serial:
        baud = int(serial["baud"] or DEFAULT_BAUD)
        if baud <= 0:
            raise VehicleUrlError(f"bad baud rate in {url!r}")
        return VehicleUrl(text, serial["device"], baud)
    network = _NETWORK_URL.match(text)
    if network is None:
        raise VehicleUrlError(
            f"cannot read vehicle URL {url!r}: expected udpin://HOST:PORT, udpout://HOST:PORT, "
            "tcpin://HOST:PORT, tcpout://HOST:PORT or serial:///dev/DEVICE[:BAUD]"
        )
    scheme, host, port = network["scheme"], network["host"], int(network["port"])
    if scheme not in _SCHEMES:
        raise VehicleUrlError(f"unknown scheme {scheme!r} in vehicle URL {url!r}")
    if not 0 < port < 65536:
        raise VehicleUrlError(f"port {port} out of range 1-65535 in vehicle URL {url!r}")
    mode = _SCHEMES[scheme]
    if not host:
        if mode != "udpin":
            raise VehicleUrlError(f"vehicle URL {url!r} needs a host to connect to")
        host = "0.0.0.0"
    return VehicleUrl(text, f"{mode}:{host}:{port}")
