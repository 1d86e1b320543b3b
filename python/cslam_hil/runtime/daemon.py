"""The onboard daemon's asyncio loop: sensor sources -> :class:`BoatCore`, plus the tick.

One task per sensor awaits its source's next read (runtime/wiring.py builds the sources and
their transports from the configuration) and hands each chunk, stamped by the runtime
clock the moment it returned, to the core; one task ticks every ``tick_ms`` and
reports transport link changes (a pty closed, a TCP peer gone) as connection events before
the tick. Transports reconnect by themselves (drivers' transport layer). Everything the core
does is single-threaded in the event loop, so the order of events is the order the core
sees, the order recorded, and the order a replay feeds back.

Every task is supervised: an exception nobody expected (a decoder bug, a transport that
raised what it should have handled) is reported with the task's name on every output
(STATUSTEXT, stderr), on ``/log`` and in ``/health``, and the task starts again after a
pause that doubles while it keeps failing (cslam_hil/supervision.py, shared with the fleet
link's tasks, which report the same way). One sensor's fault never silently ends that
sensor for the rest of the run, nor the tick that sends HEARTBEAT.

A link lost and back between two ticks (a USB adapter reset, a pty re-created at once) is
still a disconnection: the tick compares the transport's disconnect counter too, so
``/health`` counts it and the recording has its close and open events.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import gc
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from cslam_drivers.source import SensorSource
from cslam_drivers.transport.base import ByteStream
from cslam_hil.config import BoatConfig, dump_toml
from cslam_hil.recording import McapRecorder
from cslam_hil.runtime.boat_core import BoatCore, Output
from cslam_hil.runtime.clock import Clock, WallClock
from cslam_hil.runtime.wiring import build_sources, build_transport
from cslam_hil.supervision import Supervisor

if TYPE_CHECKING:
    from cslam_hil.recording.live import LiveServer
    from cslam_hil.runtime.boat_link import BoatLink

__all__ = ["Daemon", "DaemonResult", "recording_path"]


def recording_path(cfg: BoatConfig, utc_ns: int) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(utc_ns / 1e9))
    return Path(cfg.outputs.mcap.directory) / f"{cfg.display_name}_{stamp}.mcap"


def _frame_metadata(cfg: BoatConfig) -> dict[str, str]:
    """The plane's origin for post-analysis (GNSS fixes to ENU), when it is configured."""
    if cfg.frame.origin != "configured":
        return {}
    return {
        "origin_lat_deg": repr(cfg.frame.origin_lat_deg),
        "origin_lon_deg": repr(cfg.frame.origin_lon_deg),
    }


@dataclass(frozen=True, slots=True)
class DaemonResult:
    mcap_path: Path | None
    events: int
    publishes: int


class Daemon:
    """``cslam-hil run``: see the module docstring."""

    def __init__(
        self,
        cfg: BoatConfig,
        *,
        clock: Clock | None = None,
        mcap_path: str | Path | None = None,
        outputs: list[Output] | None = None,
        transports: dict[str, ByteStream] | None = None,
        measure_latency: bool = False,
        metadata: dict[str, str] | None = None,
        link_clock: Clock | None = None,
    ) -> None:
        self.cfg = cfg
        self.clock: Clock = clock if clock is not None else WallClock()
        self.recorder: McapRecorder | None = None
        self.live: LiveServer | None = None
        if cfg.outputs.live.enabled:
            from cslam_hil.recording.live import LiveServer

            lv = cfg.outputs.live
            self.live = LiveServer(
                lv.host,
                lv.port,
                name=cfg.display_name,
                backlog=lv.backlog,
                max_rate_hz=lv.max_rate_hz,
            )
        recording_dir = Path(mcap_path).parent if mcap_path else Path(cfg.outputs.mcap.directory)
        if cfg.outputs.mcap.enabled:
            path = (
                Path(mcap_path) if mcap_path else recording_path(cfg, self.clock.now().host_utc_ns)
            )
            path.parent.mkdir(parents=True, exist_ok=True)
            m = cfg.outputs.mcap
            self.recorder = McapRecorder(
                path,
                chunk_size=m.chunk_size_kib * 1024,
                flush_interval_ns=int(m.flush_interval_s * 1e9),
                compression=m.compression,
                fsync=m.fsync,
                metadata={
                    "config": dump_toml(cfg),
                    "vehicle_id": str(cfg.vehicle_id),
                    "vehicle": cfg.display_name,
                    **_frame_metadata(cfg),
                    **(metadata or {}),
                },
                threaded=False,  # a writer thread measured no better: the GIL is shared
                keep_going=True,  # navigation never waits for the recording
                spill_directory=m.spill_directory or None,
                mirror=self.live,
            )
        outs: list[Output] = list(outputs or [])
        self._mavlink = None
        if cfg.outputs.mavlink.enabled:
            from cslam_hil.runtime.mavlink_out import MavlinkOutput

            # The frame's plane is the estimator's (configured, or from the first fix).
            self._mavlink = MavlinkOutput(
                cfg.outputs.mavlink,
                cfg.vehicle_id,
                frame_origin=lambda: self.core.estimator.ltp,
                monotonic_ns=self.clock.monotonic_ns,
            )
            outs.append(self._mavlink)
        self.transports = transports or {
            name: build_transport(name, s) for name, s in cfg.sensors.items()
        }
        self.sources = build_sources(cfg, self.clock, self.transports)
        self.core = BoatCore(
            cfg,
            self.sources,
            self.recorder,
            outs,
            latency_clock=self.clock.monotonic_ns if measure_latency else None,
        )
        self._connected = dict.fromkeys(self.transports, False)
        self._disconnects = dict.fromkeys(self.transports, 0)
        self.stop_event = asyncio.Event()
        self.supervisor = Supervisor(self._task_failed, stopped=self.stop_event.is_set)
        # The fleet link (cfg.link.enabled); its timers run on link_clock (default: ours).
        self.link: BoatLink | None = None
        self._link_start: asyncio.Task[None] | None = None
        if cfg.link.enabled:
            from cslam_hil.runtime.boat_link import BoatLink

            self.link = BoatLink(
                cfg, self.core, self.clock, link_clock or self.clock, recording_dir
            )
        self._tasks: list[asyncio.Task[None]] = []

    async def _reader(self, name: str, source: SensorSource) -> None:
        core = self.core
        transport = self.transports[name]
        pause = self.cfg.sensors[name].read_interval_ms / 1000.0
        while not self.stop_event.is_set():
            if pause > 0:
                await asyncio.sleep(pause)
            chunk = await source.read_chunk()
            if chunk is None:
                return
            data, stamp = chunk.data, chunk.stamp
            if not self._connected[name] and transport.stats.connected:
                self._connected[name] = True
                core.on_connection(name, True, stamp)
            if not data:  # a finite stream (file) ended
                self._connected[name] = False
                core.on_connection(name, False, stamp)
                return
            core.on_data(name, data, stamp)

    def _task_failed(self, name: str, exc: Exception) -> None:
        self.core.task_failed(name, exc, self.clock.now())

    async def _ticker(self) -> None:
        period = self.cfg.tick_ms / 1000.0
        while not self.stop_event.is_set():
            # A plain sleep: wait_for(stop_event.wait()) made a task and a timer per tick
            # (100 a second), a measurable share of the daemon's CPU; run() cancels us.
            await asyncio.sleep(period)
            if self.stop_event.is_set():
                return  # shutting down: closing our own ports is not a sensor fault
            stamp = self.clock.now()
            for name, t in self.transports.items():
                up = t.stats.connected
                lost = t.stats.disconnects
                if lost != self._disconnects[name]:
                    self._disconnects[name] = lost
                    if self._connected[name] and up:  # lost and back since the last tick
                        self.core.on_connection(name, False, stamp)
                        self._connected[name] = False
                if up != self._connected[name]:
                    self._connected[name] = up
                    self.core.on_connection(name, up, stamp)
            self.core.on_tick(stamp)

    def start(self, ticker: bool = True) -> None:
        """Start the reader tasks (and the tick, unless the caller ticks the core itself,
        as the lock-step desk rig does); :meth:`shutdown` ends them."""
        # Everything built so far (modules, config, core) lives as long as the daemon: out
        # of the collector's sight, the full collections triggered by the loop's short-lived
        # objects no longer walk it.
        gc.freeze()
        sup = self.supervisor
        self._tasks = [
            asyncio.create_task(sup.run(n, functools.partial(self._reader, n, s)), name=f"read-{n}")
            for n, s in self.sources.items()
        ]
        if ticker:
            self._tasks.append(sup.spawn("tick", self._ticker))
        if self._mavlink is not None:
            self._mavlink.attach(asyncio.get_running_loop(), sup)
        if self.link is not None:
            self._link_start = asyncio.create_task(self.link.start(), name="link-start")

    async def shutdown(self) -> DaemonResult:
        """Stop reading, close the ports, let the core finish, close the recording."""
        self.stop_event.set()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        for t in self.transports.values():
            await t.close()
        if self.link is not None:
            if self._link_start is not None:
                await asyncio.gather(self._link_start, return_exceptions=True)
            await self.link.close()
        self.core.finish(self.clock.now())
        if self.recorder is not None:
            self.recorder.close()
        if self.live is not None:
            self.live.close()
        if self._mavlink is not None:
            self._mavlink.close()
        return DaemonResult(
            self.recorder.path if self.recorder else None,
            self.core.stats.events,
            self.core.stats.publishes,
        )

    async def run(self, duration_s: float | None = None) -> DaemonResult:
        self.start()
        try:
            if self._link_start is not None:
                await self._link_start  # a link that cannot open (port in use) stops us
            if duration_s is None:
                await self.stop_event.wait()
            else:
                with contextlib.suppress(asyncio.TimeoutError):
                    await asyncio.wait_for(self.stop_event.wait(), timeout=duration_s)
        finally:
            result = await self.shutdown()
        return result

    def stop(self) -> None:
        self.stop_event.set()
