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

Routes are learnt only from frames the framing accepted (well signed, newer than their
stream's last, not from the future), so a replayed capture cannot redirect our
acknowledgements. Each source address that is nobody's route may send
:attr:`SourceLimits.rejected_per_s` datagrams that yield no accepted frame (garbage,
unsigned, forged, replayed), with a burst of :attr:`SourceLimits.burst`; beyond that its
datagrams are dropped unread (``rate_limited``) until its budget refills, so a flood costs
a dictionary look-up a datagram and does not starve the sockets of the boats. With
``state_path`` the signing timestamps are kept across restarts
(:mod:`cslam_hil.link.signing_state`).

The poller task and the handling of each received datagram are supervised
(:mod:`cslam_hil.supervision`): an exception nobody expected (in the endpoint, in the
owner's ``on_message`` or ``after_io``) is counted in ``task_failures`` and handed to the
owner's ``on_failure`` with the task's name, "link-poll" or "link-receive"; the poller
starts again, the next datagram is handled as usual. It never silently ends the link.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cslam_hil.config.link_values import parse_udp_url
from cslam_hil.link.codec import LinkMessage
from cslam_hil.link.endpoint import LinkEndpoint, Received
from cslam_hil.link.signing_state import SigningStateFile
from cslam_hil.supervision import FailureHandler, Supervisor

__all__ = ["SourceLimits", "UdpLink", "UdpStats", "parse_udp_url"]


@dataclass
class UdpStats:
    datagrams_received: int = 0
    datagrams_sent: int = 0
    no_route: int = 0
    send_errors: int = 0
    rate_limited: int = 0
    """Datagrams dropped unread: their source address was over its budget of rejects."""
    limited_sources: int = 0
    """Times a source address ran out of its budget."""
    state_saves: int = 0
    state_save_errors: int = 0
    task_failures: int = 0
    """Unexpected exceptions in the poller or a datagram's handling (each reported)."""


@dataclass(frozen=True)
class SourceLimits:
    """Per source address, the datagrams without an accepted frame it may send."""

    rejected_per_s: float = 20.0
    burst: float = 100.0
    max_sources: int = 4096
    """Addresses tracked (the least recently heard is forgotten first)."""


class _Budget:
    __slots__ = ("tokens", "when_ns")

    def __init__(self, tokens: float, when_ns: int) -> None:
        self.tokens = tokens
        self.when_ns = when_ns


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpLink) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        owner, source = self.owner, (str(addr[0]), int(addr[1]))
        owner.supervisor.call("link-receive", owner._on_datagram, data, source)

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
        *,
        limits: SourceLimits | None = None,
        state_path: str | Path | None = None,
        on_failure: FailureHandler | None = None,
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
        self.limits = limits or SourceLimits()
        self._budgets: OrderedDict[tuple[str, int], _Budget] = OrderedDict()
        self._route_addrs: set[tuple[str, int]] = set()
        self.state = None if state_path is None else SigningStateFile(state_path)
        self._on_failure = on_failure
        self.supervisor = Supervisor(self._failed, stopped=lambda: self._closing)
        self._closing = False
        if self.state is not None:
            # ValueError naming the file for a damaged one: before any socket is open.
            self.state.load(endpoint.framing)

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
        self._closing = False
        self._task = self.supervisor.spawn("link-poll", self._poller)

    def _failed(self, name: str, exc: Exception) -> None:
        self.stats.task_failures += 1
        if self._on_failure is not None:
            self._on_failure(name, exc)

    async def close(self) -> None:
        self._closing = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self.state is not None:
            self.state.save(self.endpoint.framing)
            self._count_state()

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
        now = self.monotonic_ns()
        for target, frame in self.endpoint.poll(now, self.utc_ns()):
            self._sendto(target, frame)
        if self.state is not None:
            self.state.save_if_due(self.endpoint.framing, now)
            self._count_state()

    def _count_state(self) -> None:
        assert self.state is not None
        self.stats.state_saves = self.state.saves
        self.stats.state_save_errors = self.state.save_errors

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
        now = self.monotonic_ns()
        # The address of a valid session (a boat, or a router carrying several) is not
        # limited: its damaged and reordered frames are its peers' traffic, not a flood.
        budget = None if addr in self._route_addrs else self._budget(addr, now)
        if budget is not None and budget.tokens < 1.0:
            self.stats.rate_limited += 1
            return
        received = self.endpoint.receive(data, now, self.utc_ns())
        if budget is not None and not self.endpoint.last_sources:
            budget.tokens -= 1.0
            if budget.tokens < 1.0:
                self.stats.limited_sources += 1
        moved = [s for s in self.endpoint.last_sources if self.routes.get(s) != addr]
        if moved:
            for system in moved:
                self.routes[system] = addr
            self._route_addrs = set(self.routes.values())
        if self.state is not None:
            self.state.save_if_due(self.endpoint.framing, now)
        for r in received:
            self.on_message(r)
        if self.after_io is not None:
            self.after_io()
        self._wake.set()  # acknowledgements to send

    def _budget(self, addr: tuple[str, int], now_ns: int) -> _Budget:
        lim = self.limits
        b = self._budgets.get(addr)
        if b is None:
            b = self._budgets[addr] = _Budget(lim.burst, now_ns)
            while len(self._budgets) > lim.max_sources:
                self._budgets.popitem(last=False)
        else:
            self._budgets.move_to_end(addr)
            gained = lim.rejected_per_s * (now_ns - b.when_ns) / 1e9
            b.tokens = min(lim.burst, b.tokens + max(gained, 0.0))
            b.when_ns = now_ns
        return b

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
