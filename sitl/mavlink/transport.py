"""Datagram transports for the vehicle's MAVLink links: real UDP, or an in-memory pair.

A link sends to its configured remote address (PX4 SITL sends to 14540+i and 14550 whether
or not anyone listens) and also answers every peer that has talked to it, as PX4 does.
Transports are injectable so protocol logic is tested without sockets.
"""

from __future__ import annotations

import socket
from collections import deque
from typing import Protocol

Address = tuple[str, int]


class Transport(Protocol):
    def send(self, data: bytes) -> None:
        """Send one datagram to the remote and to every peer heard from."""
        ...

    def receive(self) -> list[tuple[bytes, Address]]:
        """Every datagram waiting now, without blocking."""
        ...

    def close(self) -> None: ...


class UdpTransport:
    """A non-blocking UDP socket bound to ``local``, sending to ``remote`` and known peers."""

    MAX_DATAGRAM = 65_535
    MAX_PEERS = 16

    def __init__(self, local: Address, remote: Address | None) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for a second or more of a companion's setpoints while the vehicle is busy
        # (the kernel's ~200 kB default holds ~300 datagrams).
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._socket.bind(local)
        self._socket.setblocking(False)
        self.remote = remote
        self.peers: list[Address] = []
        self.dropped_sends = 0

    @property
    def local_address(self) -> Address:
        host, port = self._socket.getsockname()[:2]
        return host, port

    def send(self, data: bytes) -> None:
        targets = list(self.peers)
        if self.remote is not None and self.remote not in targets:
            targets.append(self.remote)
        for target in targets:
            try:
                self._socket.sendto(data, target)
            except OSError:  # nobody listening (ICMP refused) or a full buffer: not fatal
                self.dropped_sends += 1

    def receive(self) -> list[tuple[bytes, Address]]:
        datagrams = []
        while True:
            try:
                data, address = self._socket.recvfrom(self.MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                continue
            peer = (address[0], address[1])
            if peer not in self.peers and len(self.peers) < self.MAX_PEERS:
                self.peers.append(peer)
            datagrams.append((data, peer))
        return datagrams

    def close(self) -> None:
        self._socket.close()


class LoopbackTransport:
    """One end of an in-memory datagram pipe; ``LoopbackTransport.pair()`` makes both ends."""

    def __init__(self, name: Address) -> None:
        self.name = name
        self.inbox: deque[tuple[bytes, Address]] = deque()
        self.other: LoopbackTransport | None = None

    @classmethod
    def pair(cls) -> tuple[LoopbackTransport, LoopbackTransport]:
        a, b = cls(("loopback", 1)), cls(("loopback", 2))
        a.other, b.other = b, a
        return a, b

    def send(self, data: bytes) -> None:
        if self.other is not None:
            self.other.inbox.append((data, self.name))

    def receive(self) -> list[tuple[bytes, Address]]:
        if not self.inbox:  # the usual poll (250 Hz per link): nothing came
            return []
        datagrams = list(self.inbox)
        self.inbox.clear()
        return datagrams

    def close(self) -> None:
        self.other = None
