"""The desk rig: simulated sensors -> emulators (ptys, TCP) -> boat daemons from config files.

Every sensor of every boat gets the emulator its real installation needs (a pseudo-terminal
for serial devices, a TCP server for the SICK scanner). Each boat is a
:class:`~cslam_hil.runtime.daemon.Daemon` built from a configuration file that names those
endpoints (``/dev/pts/N``, ``127.0.0.1:PORT``); its transports, decoders, reorder buffer,
estimator, health and MCAP recording are the ones ``cslam-hil run`` uses. The boats share
this process; the fleet link is in memory: at each fusion the rig asks every daemon to
close its sub-map, hands the closed sub-maps to the :class:`FusionNode` and gives each
daemon its fused origin back, all as the daemons' link events (recorded, replayable).

Pacing is in virtual time, in lock step: the rig advances its clock to the end of the next
step, writes every chunk due in that step into its emulator, waits until each daemon has
read and processed all of it, then ticks every daemon (the daemons' own wall-clock tick is
off). The drivers see real bytes through real ptys and sockets, read boundaries included,
but the stamps are the simulated arrival times (quantized to the step), so a run is as fast
as the machine allows and bit-for-bit repeatable, which a wall-clock replay on a loaded
machine is not.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from cslam_drivers.transport import Capture, PtyEmulator, TcpServerEmulator
from cslam_drivers.transport.base import ByteStream
from cslam_hil.messages import ClosedSubmap, CloseSubmapEvent, Stamp
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.sim.wire import SensorStream

__all__ = ["CountedStream", "Endpoint", "FleetRun", "SimClock", "open_endpoints", "run_lockstep"]


class SimClock:
    """The rig's clock: ``host_mono_ns`` is the sim time, UTC is the scenario start + it."""

    def __init__(self, start_utc_ns: int) -> None:
        self.start_utc_ns = start_utc_ns
        self.t_ns = 0

    def now(self) -> Stamp:
        return Stamp(host_mono_ns=self.t_ns, host_utc_ns=self.start_utc_ns + self.t_ns)

    def monotonic_ns(self) -> int:
        return self.t_ns


@dataclass
class Endpoint:
    """One emulated sensor: its byte stream and the emulator serving it."""

    vehicle: str
    stream: SensorStream
    emulator: Any  # PtyEmulator | TcpServerEmulator
    sent: int = 0
    cursor: int = 0

    @property
    def address(self) -> dict[str, Any]:
        """The sensor's transport keys for a boat configuration file."""
        if isinstance(self.emulator, PtyEmulator):
            return {"transport": "serial", "port": self.emulator.path}
        return {"transport": "tcp", "host": "127.0.0.1", "net_port": self.emulator.port}


class CountedStream(ByteStream):
    """A transport that counts what its reader has taken, so the rig knows when a daemon
    has processed a step's bytes (the daemon handles a chunk before its next ``read()``)."""

    def __init__(self, inner: ByteStream) -> None:
        super().__init__(inner.name)
        self.inner = inner
        self.stats = inner.stats
        self.consumed = 0
        self.progressed = asyncio.Event()

    async def open(self) -> None:
        await self.inner.open()

    async def read(self) -> bytes:
        data = await self.inner.read()
        self.consumed += len(data)
        self.progressed.set()
        return data

    async def close(self) -> None:
        await self.inner.close()
        await super().close()

    async def _release(self) -> None:
        return None


async def open_endpoints(streams: dict[str, list[SensorStream]]) -> list[Endpoint]:
    """Start an emulator for every stream (a pty for serial devices, a TCP server)."""
    out = []
    empty = Capture(chunks=(), timed=True)
    for vehicle, ss in streams.items():
        for s in ss:
            emulator: Any
            if s.transport == "pty":
                emulator = PtyEmulator(empty)
            elif s.transport == "tcp":
                emulator = TcpServerEmulator(empty)
            else:
                raise ValueError(f"unknown transport {s.transport!r}")
            await emulator.start()
            out.append(Endpoint(vehicle, s, emulator))
    return out


@dataclass
class FleetRun:
    """What happened in :func:`run_lockstep`."""

    fusions: int = 0
    node: FusionNode | None = None
    counts: dict[str, dict[str, Any]] = field(default_factory=dict)  # filled by the caller


async def run_lockstep(
    daemons: dict[str, Daemon],
    endpoints: list[Endpoint],
    clock: SimClock,
    end_ns: int,
    node: FusionNode | None = None,
    step_ns: int = 20_000_000,
    progress: Callable[[int, int], None] | None = None,
    read_timeout_s: float = 10.0,
    fuse: Callable[[Stamp, FleetRun], Awaitable[None]] | None = None,
) -> FleetRun:
    """Drive the daemons through ``end_ns`` of sim time; shuts them down at the end.

    ``fuse`` replaces the in-memory link at each fusion due (the network link: it returns
    once the origins are applied, the sim clock standing still meanwhile)."""
    if step_ns <= 0:
        raise ValueError("step_ns must be positive")
    counted: dict[tuple[str, str], CountedStream] = {}
    for vehicle, d in daemons.items():
        for name, transport in d.transports.items():
            if not isinstance(transport, CountedStream):
                raise ValueError(f"{vehicle}/{name}: the rig needs CountedStream transports")
            counted[(vehicle, name)] = transport
    run = FleetRun(node=node)
    try:
        for d in daemons.values():
            d.start(ticker=False)
        for ep in endpoints:
            if isinstance(ep.emulator, TcpServerEmulator):
                await ep.emulator.await_reader()  # the scanner streams once a client is on
        t = 0
        while t < end_ns:
            t = min(t + step_ns, end_ns)
            clock.t_ns = t
            touched = []
            for ep in endpoints:
                chunks = ep.stream.chunks
                k = ep.cursor
                data = bytearray()
                while k < len(chunks) and chunks[k][0] <= t:
                    data += chunks[k][1]
                    k += 1
                ep.cursor = k
                if data:
                    ep.sent += len(data)
                    await ep.emulator.send(bytes(data))
                    touched.append(ep)
            for ep in touched:
                c = counted[(ep.vehicle, ep.stream.sensor)]
                while c.consumed < ep.sent:
                    c.progressed.clear()
                    try:
                        await asyncio.wait_for(c.progressed.wait(), timeout=read_timeout_s)
                    except TimeoutError:
                        raise RuntimeError(
                            f"{ep.vehicle}/{ep.stream.sensor}: the daemon read {c.consumed} "
                            f"of {ep.sent} bytes within {read_timeout_s} s"
                        ) from None
            stamp = clock.now()
            for d in daemons.values():
                d.core.on_tick(stamp)
            if node is not None and node.due(t):
                if fuse is not None:
                    await fuse(stamp, run)
                else:
                    _fuse(daemons, node, stamp, run)
            if node is not None and node.recorder is not None:
                node.recorder.maybe_flush(t)
            if progress is not None:
                progress(t, end_ns)
    finally:
        for d in daemons.values():
            with contextlib.suppress(Exception):
                await d.shutdown()
        for ep in endpoints:
            with contextlib.suppress(Exception):
                await ep.emulator.close()
        await asyncio.sleep(0)  # let the servers' connection handlers finish
    return run


def _fuse(daemons: dict[str, Daemon], node: FusionNode, stamp: Stamp, run: FleetRun) -> None:
    """One CLSF fusion over the in-memory link: close, fuse, origins back."""
    closed: dict[str, ClosedSubmap] = {}
    for vehicle, d in daemons.items():
        c = d.core.on_link(CloseSubmapEvent(), stamp)
        if c is not None:
            closed[vehicle] = c
    if not closed:
        return
    replies = node.fuse(closed, stamp.host_utc_ns)
    for vehicle, event in replies.items():
        daemons[vehicle].core.on_link(event, stamp)
    run.fusions += 1
