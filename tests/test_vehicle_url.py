"""MAVSDK-style vehicle URLs become the pymavlink devices they mean."""

import pytest

from flightstack.vehicle_url import DEFAULT_VEHICLE_URL, VehicleUrlError, parse_vehicle_url


@pytest.mark.parametrize(
    ("url", "device", "listening"),
    [
        (DEFAULT_VEHICLE_URL, "udpin:0.0.0.0:14540", True),
        ("udp://:14541", "udpin:0.0.0.0:14541", True),
        ("udpout://127.0.0.1:14580", "udpout:127.0.0.1:14580", False),
        ("tcpout://10.0.0.2:5760", "tcp:10.0.0.2:5760", False),
        ("tcp://localhost:5760", "tcp:localhost:5760", False),
        ("tcpin://0.0.0.0:5760", "tcpin:0.0.0.0:5760", True),
    ],
)
def test_network_urls(url: str, device: str, listening: bool) -> None:
    parsed = parse_vehicle_url(url)
    assert (parsed.device, parsed.is_listening) == (device, listening)


def test_serial_url_with_and_without_baud() -> None:
    assert parse_vehicle_url("serial:///dev/ttyACM0:921600").baud == 921600
    assert parse_vehicle_url("serial:///dev/ttyUSB0").device == "/dev/ttyUSB0"


@pytest.mark.parametrize(
    ("url", "problem"),
    [
        ("14540", "expected udpin"),
        ("http://host:80", "unknown scheme 'http'"),
        ("udpin://0.0.0.0:70000", "port 70000 out of range"),
        ("udpout://:14540", "needs a host"),
        ("serial://ttyUSB0", "expected udpin"),
    ],
)
def test_bad_urls_say_what_is_wrong(url: str, problem: str) -> None:
    with pytest.raises(VehicleUrlError, match=problem):
        parse_vehicle_url(url)
