"""The link over UDP, in an asyncio loop: a :class:`LinkEndpoint` on a datagram socket.

Addresses are pymavlink connection strings:

- ``udpout:HOST:PORT`` sends to HOST:PORT from an ephemeral port and receives the replies
  there (a boat talking to a fusion node or a MAVLink router);
- ``udpin:HOST:PORT`` (or ``udp:HOST:PORT``) listens on HOST:PORT and answers each system
  at the address its last accepted (well-signed) frame came from, as a router does;
  frames for a system not heard yet are counted (``no_route``) and dropped, and broadcast
  frames (heartbeats) go to every system heard.

Every datagram is one MAVLink frame. The timers (resends, rate budget, heartbeats) run on
``monotonic_ns``; ``utc_ns`` stamps signatures. Both are the caller's clocks.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from cslam_hil.config.link_values import parse_udp_url
from cslam_hil.link.codec import LinkMessage
from cslam_hil.link.endpoint import LinkEndpoint, Received

__all__ = ["UdpLink", "UdpStats", "parse_udp_url"]


@dataclass
class UdpStats:
    datagrams_received: int = 0
    datagrams_sent: int = 0
    no_route: int = 0
    send_errors: int = 0


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpLink) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.owner._on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        self.owner.stats.send_errors += 1  # ICMP port unreachable: the peer is not up yet


class UdpLink:
    """See the module docstring; ``on_message`` gets every received message."""

    def __init__(
        self,
        endpoint: LinkEndpoint,
        url: str,
        on_message: Callable[[Received], None],
        monotonic_ns: Callable[[], int],
        utc_ns: Callable[[], int],
        poll_interval_s: float = 0.01,
    ) -> None:
        self.endpoint = endpoint
        self.listen, self.host, self.port = parse_udp_url(url)
        self.on_message = on_message
        self.monotonic_ns = monotonic_ns
        self.utc_ns = utc_ns
        self.poll_interval_s = poll_interval_s
        self.stats = UdpStats()
        self.routes: dict[int, tuple[str, int]] = {}
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()
        self.after_io: Callable[[], None] | None = None
        """Called after every send round and received datagram (transfer outcomes)."""

    @property
    def local_port(self) -> int:
        assert self._transport is not None
        return int(self._transport.get_extra_info("sockname")[1])

    async def start(self) -> None:
        """Open the socket and start sending (no effect when already started)."""
        if self._transport is not None:
            return
        loop = asyncio.get_running_loop()
        if self.listen:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(self.host, self.port)
            )
        else:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=("0.0.0.0", 0)
            )
        self._transport = transport
        self._task = asyncio.create_task(self._poller(), name="link-poll")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def send(self, target_system: int, message: LinkMessage) -> int:
        """Queue ``message``; it leaves at the next poll (within the rate budget)."""
        transfer = self.endpoint.send(target_system, message, self.monotonic_ns())
        self._wake.set()
        return transfer

    def send_encoded(self, target_system: int, encoded: tuple[int, bytes]) -> int:
        """:meth:`send` of a message already encoded (``codec.encode``'s kind and bytes)."""
        transfer = self.endpoint.send_encoded(target_system, encoded, self.monotonic_ns())
        self._wake.set()
        return transfer

    def reachable(self, target_system: int) -> bool:
        """Whether a frame for ``target_system`` has somewhere to go (``udpout``: always;
        listening: once the system was heard)."""
        return not self.listen or target_system in self.routes

    def flush(self) -> None:
        """Send what the endpoint has to send now."""
        if self._transport is None:
            return
        for target, frame in self.endpoint.poll(self.monotonic_ns(), self.utc_ns()):
            self._sendto(target, frame)

    def _sendto(self, target: int, frame: bytes) -> None:
        assert self._transport is not None
        if not self.listen:
            addrs = [(self.host, self.port)]
        elif target == 0:
            addrs = list(self.routes.values())
        elif target in self.routes:
            addrs = [self.routes[target]]
        else:
            self.stats.no_route += 1
            return
        for addr in addrs:
            try:
                self._transport.sendto(frame, addr)
                self.stats.datagrams_sent += 1
            except OSError:
                self.stats.send_errors += 1

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        self.stats.datagrams_received += 1
        received = self.endpoint.receive(data, self.monotonic_ns(), self.utc_ns())
        for system in self.endpoint.last_sources:
            self.routes[system] = addr
        for r in received:
            self.on_message(r)
        if self.after_io is not None:
            self.after_io()
        self._wake.set()  # acknowledgements to send

    async def _poller(self) -> None:
        # A timer handle per round rather than wait_for (a task and a timer each time, at
        # 100 Hz a visible share of a daemon's CPU); received datagrams and sends wake it.
        loop = asyncio.get_running_loop()
        while True:
            self.flush()
            if self.after_io is not None:
                self.after_io()
            self._wake.clear()
            timer = loop.call_later(self.poll_interval_s, self._wake.set)
            await self._wake.wait()
            timer.cancel()
