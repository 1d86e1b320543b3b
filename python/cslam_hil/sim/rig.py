"""The desk rig: simulated sensors -> emulators (ptys, TCP) -> the real drivers.

Every sensor of every boat gets the emulator its real installation needs (a pseudo-terminal
for serial devices, a TCP server for the SICK scanner) and is read by the real transport
(``SerialStream`` on the pty path, ``TcpClientStream`` on the port) and decoder of its wire
format, inside a ``SensorSource`` that stamps each read with the rig's clock.

Pacing is in virtual time, in lock step: the rig advances its clock to the end of the next
step, writes every chunk due in that step into its emulator, and waits until each source has
read and decoded all of it before the next step. The drivers see real bytes through real
ptys and sockets, read boundaries included, but the stamps are the simulated arrival times
(quantized to the step), so a run is as fast as the machine allows and bit-for-bit
repeatable, which a wall-clock replay on a loaded machine is not.

The emulators' own ``run()`` paces a whole capture by the wall clock; the rig instead drives
their delivery (``start``, the client wait of TCP, ``send``) step by step.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

from cslam_drivers.formats import decoder_for
from cslam_drivers.framing import StreamDecoder
from cslam_drivers.source import SensorSource
from cslam_drivers.transport import (
    Capture,
    PtyEmulator,
    SerialStream,
    TcpClientStream,
    TcpServerEmulator,
)
from cslam_hil.messages import Message, Stamp
from cslam_hil.sim.wire import SensorStream

__all__ = ["RigStep", "SimClock", "run_lockstep"]


class SimClock:
    """The rig's clock: ``host_mono_ns`` is the sim time, UTC is the scenario start + it."""

    def __init__(self, start_utc_ns: int) -> None:
        self.start_utc_ns = start_utc_ns
        self.t_ns = 0

    def now(self) -> Stamp:
        return Stamp(host_mono_ns=self.t_ns, host_utc_ns=self.start_utc_ns + self.t_ns)


@dataclass
class _Feed:
    vehicle: str
    stream: SensorStream
    emulator: Any
    source: SensorSource
    sent: int = 0
    consumed: int = 0
    inbox: list[Message] = field(default_factory=list)
    raw: list[tuple[int, bytes]] = field(default_factory=list)  # (utc ns, bytes) per read
    progressed: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task[None] | None = None


@dataclass(frozen=True)
class RigStep:
    """What the drivers produced during one step, per vehicle, in a deterministic order."""

    t_ns: int  # end of the step (sim clock)
    messages: dict[str, list[Message]]
    raw: dict[str, list[tuple[str, int, bytes]]]  # vehicle -> (sensor, utc ns, bytes)


async def _consume(feed: _Feed) -> None:
    async for batch in feed.source.batches():
        if batch.raw is not None:
            feed.consumed += len(batch.raw.data)
            feed.raw.append((batch.raw.stamp.host_utc_ns, batch.raw.data))
        feed.inbox.extend(batch.messages)
        feed.progressed.set()


def _decoder(fmt: str) -> StreamDecoder:
    """The decoder of ``fmt``, configured as the simulated devices are set up."""
    if fmt == "kvh":
        # The DSP-1760 is set to rate output in radians (=ROTFMT,RATE; =ROTUNITS,RAD); it has
        # no accelerometers (the 1750 IMU's bytes are reserved on the 1760).
        from cslam_drivers.fog.protocol import KvhConfig, KvhDecoder, KvhOutput

        return KvhDecoder(KvhConfig(output=KvhOutput.RATE, accelerometers=False))
    return decoder_for(fmt)


async def _open_feed(vehicle: str, stream: SensorStream, clock: SimClock) -> _Feed:
    empty = Capture(chunks=(), timed=True)
    emulator: Any
    transport: Any
    if stream.transport == "pty":
        emulator = PtyEmulator(empty)
        await emulator.start()
        transport = SerialStream(emulator.path, name=f"{vehicle}/{stream.sensor}")
    elif stream.transport == "tcp":
        emulator = TcpServerEmulator(empty)
        await emulator.start()
        transport = TcpClientStream("127.0.0.1", emulator.port, name=f"{vehicle}/{stream.sensor}")
    else:
        raise ValueError(f"unknown transport {stream.transport!r}")
    source = SensorSource(stream.sensor, transport, _decoder(stream.format), clock)
    feed = _Feed(vehicle, stream, emulator, source)
    feed.task = asyncio.create_task(_consume(feed))
    if stream.transport == "tcp":
        await emulator.await_reader()  # the scanner streams once its client has connected
    return feed


async def run_lockstep(
    streams: dict[str, list[SensorStream]],
    clock: SimClock,
    end_ns: int,
    step_ns: int = 20_000_000,
    progress: Callable[[int, int], None] | None = None,
    read_timeout_s: float = 10.0,
) -> AsyncIterator[RigStep]:
    """Yield one :class:`RigStep` per ``step_ns`` of sim time up to ``end_ns``."""
    if step_ns <= 0:
        raise ValueError("step_ns must be positive")
    feeds: list[_Feed] = []
    try:
        for vehicle, ss in streams.items():
            for s in ss:
                feeds.append(await _open_feed(vehicle, s, clock))
        cursors = [0] * len(feeds)
        t = 0
        while t < end_ns:
            t = min(t + step_ns, end_ns)
            clock.t_ns = t
            touched = []
            for i, f in enumerate(feeds):
                chunks = f.stream.chunks
                k = cursors[i]
                data = bytearray()
                while k < len(chunks) and chunks[k][0] <= t:
                    data += chunks[k][1]
                    k += 1
                cursors[i] = k
                if data:
                    f.sent += len(data)
                    await f.emulator.send(bytes(data))
                    touched.append(f)
            for f in touched:
                while f.consumed < f.sent:
                    f.progressed.clear()
                    try:
                        await asyncio.wait_for(f.progressed.wait(), timeout=read_timeout_s)
                    except asyncio.TimeoutError:
                        raise RuntimeError(
                            f"{f.vehicle}/{f.stream.sensor}: the driver read {f.consumed} of "
                            f"{f.sent} bytes within {read_timeout_s} s"
                        ) from None
            msgs: dict[str, list[Message]] = {v: [] for v in streams}
            raw: dict[str, list[tuple[str, int, bytes]]] = {v: [] for v in streams}
            for f in feeds:  # feed order (vehicle, sensor) makes the merge deterministic
                if f.inbox:
                    msgs[f.vehicle].extend(f.inbox)
                    f.inbox.clear()
                if f.raw:
                    raw[f.vehicle].extend((f.stream.sensor, u, d) for u, d in f.raw)
                    f.raw.clear()
            yield RigStep(t, msgs, raw)
            if progress is not None:
                progress(t, end_ns)
    finally:
        for f in feeds:
            # The emulator first: it closes its side of a TCP connection only while the
            # client is still connected (its handler forgets a connection the peer closed).
            with contextlib.suppress(Exception):
                await f.emulator.close()
            with contextlib.suppress(Exception):
                await f.source.close()
            if f.task is not None:
                f.task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await f.task
        await asyncio.sleep(0)  # let the server's connection handlers finish


def source_health(feeds: list[_Feed]) -> dict[str, Any]:
    return {f"{f.vehicle}/{f.stream.sensor}": f.source.health() for f in feeds}
