"""Scheduling requests (companion, paced vehicle) and the UDP transport's arrival stamps."""

from __future__ import annotations

import os
import socket
import sys
import time

import pytest

from flightstack.companion.link import UdpTransport
from flightstack.scheduling import request_realtime_priority, request_short_slice


def test_the_short_slice_is_requested_without_privilege_or_explained():
    before = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    error = request_short_slice()
    assert error is None or isinstance(error, str)
    if sys.platform == "linux":
        assert error is None  # Linux takes the call at any version and privilege
        assert os.sched_getscheduler(0) == before  # still time-shared


def test_an_impossible_realtime_priority_is_explained_not_raised():
    assert isinstance(request_realtime_priority(1000), str)


@pytest.mark.skipif(sys.platform != "linux", reason="SO_TIMESTAMPNS is Linux's")
def test_udp_datagrams_know_how_long_they_waited_to_be_read():
    transport = UdpTransport("127.0.0.1", 0, listen=True)
    port = transport._socket.getsockname()[1]
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sender.sendto(b"\xfd", ("127.0.0.1", port))
        time.sleep(0.03)
        assert transport.receive(0.5) == [b"\xfd"]
        assert 0.025 < transport.waited_s < 1.0
        assert transport.remote is not None
    finally:
        sender.close()
        transport.close()
