"""The desk rig's fleet over the real link: boat daemons and the fusion node on UDP sockets.

The same simulated harbour, emulators and boat daemons as :func:`cslam_hil.sim.demo.run_demo`
(lock step, virtual time), with the fleet link either in memory (``link="memory"``, the
rig's own: closed sub-maps handed over as Python objects) or the network link
(``link="udp"``): every daemon runs its :class:`~cslam_hil.runtime.boat_link.BoatLink`
(``[link]`` in its configuration file, ``udpout`` to the node), the fusion node its
:class:`~cslam_hil.runtime.fusion_node_service.FusionNodeService` (``udpin`` on 127.0.0.1),
all talking signed MAVLink 2 TUNNEL frames through the kernel. At each fusion the sim clock
stands still while the node asks, the boats close and send, the node fuses and the origins
come back (the link's timers run on the wall clock), so both variants see the same event
stream and differ only by what the link carries: float32 sub-maps instead of float64.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from cslam_drivers.transport.base import ByteStream
from cslam_hil.config import LinkProtocolConfig, load_config, toml_value
from cslam_hil.messages import Stamp
from cslam_hil.recording.writer import McapRecorder
from cslam_hil.runtime.clock import WallClock
from cslam_hil.runtime.daemon import Daemon
from cslam_hil.runtime.fusion_node import FusionNode, FusionNodeOptions
from cslam_hil.runtime.fusion_node_service import FusionNodeService
from cslam_hil.runtime.wiring import build_transport
from cslam_hil.sim.boat_configs import boat_config, write_boat_config
from cslam_hil.sim.demo import DemoOptions
from cslam_hil.sim.rig import CountedStream, FleetRun, SimClock, open_endpoints, run_lockstep
from cslam_hil.sim.scenario import ScenarioOptions, build_scenario
from cslam_hil.sim.wire import sensor_streams

__all__ = ["FleetResult", "run_fleet"]

NODE_SYSTEM_ID = 250


@dataclass
class FleetResult:
    mcaps: dict[str, Path]
    fusion_mcap: Path
    configs: dict[str, Path]
    fusions: int
    node_events: list[dict[str, Any]]
    link_health: dict[str, Any] = field(default_factory=dict)
    """Per boat (and ``node``): the link counters at the end (udp only)."""
    elapsed_s: float = 0.0


def run_fleet(
    out: Path,
    options: DemoOptions,
    link: Literal["memory", "udp"] = "memory",
    key_file: Path | None = None,
    rate_bytes_per_s: float = 400_000.0,
) -> FleetResult:
    """Run the fleet of ``options`` (see the module docstring) into ``out``."""
    options.validate()
    t0 = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    sopts = ScenarioOptions(
        n_vehicles=options.vehicles, duration_s=options.duration_s, seed=options.seed
    )
    scenario = build_scenario(sopts)
    streams = {
        v.name: sensor_streams(v, sopts.start_utc_ns, options.sensors) for v in scenario.vehicles
    }
    names = [v.name for v in scenario.vehicles]
    clock = SimClock(sopts.start_utc_ns)
    wall = WallClock()
    fusion_mcap = out / "fusion.mcap"
    link_keys = {
        "key_file": str(key_file) if key_file else "",
        "require_signing": key_file is not None,
        "rate_bytes_per_s": rate_bytes_per_s,
        "burst_bytes": 4096,
        "ack_timeout_s": 0.2,
    }

    async def drive() -> FleetResult:
        endpoints = await open_endpoints(streams)
        node_rec = McapRecorder(fusion_mcap, metadata={"vehicle": "fusion-node", "link": link})
        daemons: dict[str, Daemon] = {}
        service: FusionNodeService | None = None
        try:
            node = FusionNode(
                {n: i + 1 for i, n in enumerate(names)},
                FusionNodeOptions(
                    period_s=options.fusion_period_s, first_s=options.gps_withheld_after_s
                ),
                node_rec,
            )
            extra = ""
            if link == "udp":
                service = FusionNodeService(
                    node,
                    NODE_SYSTEM_ID,
                    LinkProtocolConfig(url="udpin:127.0.0.1:0", **link_keys),  # type: ignore[arg-type]
                    clock,
                    link_clock=wall,
                )
                await service.start()
                port = service.udp.local_port
                keys = {
                    "enabled": True,
                    "url": f"udpout:127.0.0.1:{port}",
                    "node_system_id": NODE_SYSTEM_ID,
                    **link_keys,
                }
                extra = "\n[link]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in keys.items())
            configs = {n: out / "config" / f"{n}.toml" for n in names}
            for i, name in enumerate(names):
                eps = {ep.stream.sensor: ep for ep in endpoints if ep.vehicle == name}
                text = boat_config(
                    i + 1, name, scenario.ltp, eps, options.gps_withheld_after_s, out
                )
                cfg = load_config(write_boat_config(configs[name], text + extra))
                transports: dict[str, ByteStream] = {
                    s: CountedStream(build_transport(s, sc)) for s, sc in cfg.sensors.items()
                }
                daemons[name] = Daemon(
                    cfg,
                    clock=clock,
                    mcap_path=out / f"{name}.mcap",
                    transports=transports,
                    metadata={"label": "clsf", "link": link},
                    link_clock=wall,
                )
            fuse = None
            if service is not None:
                fuse = _network_fuse(daemons, service)
                for d in daemons.values():
                    assert d.link is not None
                    await d.link.start()
                await _until(lambda: len(service.udp.routes) == len(names), 10.0, "boats heard")
            run = await run_lockstep(
                daemons,
                endpoints,
                clock,
                int(options.duration_s * 1e9),
                node,
                int(options.step_ms * 1e6),
                fuse=fuse,
            )
            health: dict[str, Any] = {}
            if service is not None:
                health = {n: d.link.health() for n, d in daemons.items() if d.link is not None}
                health["node"] = service.health()
            return FleetResult(
                {n: out / f"{n}.mcap" for n in names},
                fusion_mcap,
                configs,
                run.fusions,
                node.events,
                health,
            )
        finally:
            if service is not None:
                await service.close()
            node_rec.close()

    result = asyncio.run(drive())
    result.elapsed_s = time.monotonic() - t0
    return result


async def _until(predicate: Any, timeout_s: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not predicate():
        if loop.time() > deadline:
            raise RuntimeError(f"network rig: {what} not within {timeout_s} s")
        await asyncio.sleep(0.002)


def _network_fuse(daemons: dict[str, Daemon], service: FusionNodeService) -> Any:
    async def fuse(stamp: Stamp, run: FleetRun) -> None:
        def answered(name: str) -> int:
            link = daemons[name].link
            assert link is not None
            return link.stats.origins_applied + link.stats.origins_stale

        before = {n: answered(n) for n in daemons}
        replies = await service.fusion_round()
        if not replies:
            return
        await _until(lambda: all(answered(n) > before[n] for n in replies), 10.0, "origins applied")
        run.fusions += 1

    return fuse
