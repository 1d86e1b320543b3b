"""``cslam-hil fusion-node --config node.toml``: the fleet's fusion node.

Listens on the fleet link (MAVLink 2 TUNNEL frames, signed), and at every fusion time asks
each configured boat to close its sub-map, fuses the sub-maps that come (CLSF, into the
global map), and sends each boat its fused origin and (``fusion.send_global_map``) the
global map. Records the fusion summaries, the global map, every received sub-map and the
link's health to MCAP; a recording that fails (a full disk) is said on stderr and the node
fuses on, recording again in a new segment when space returns (or in
``mcap.spill_directory``). Stops cleanly on SIGINT or SIGTERM. Check the file with
``cslam-hil fusion-node --config node.toml --check``.

``--resume OLD.mcap`` takes over from another node's recording (a killed node's too): the
global map is rebuilt by re-fusing its logged sub-maps exactly as that node did, sub-maps
already fused are not fused again when a boat resends them, and the rounds continue.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "fusion-node",
        help="run the fusion node (sub-maps in over the link -> CLSF -> origins out)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="fusion node configuration (TOML)")
    parser.add_argument("--mcap", help="recording path (default: mcap.directory)")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument(
        "--resume",
        metavar="OLD_MCAP",
        help="take over from this fusion node recording (rebuild the global map from it)",
    )
    parser.add_argument(
        "--check", action="store_true", help="check the configuration (and key file), then exit"
    )
    parser.add_argument("--dump", action="store_true", help="print the configuration, then exit")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import asyncio  # here, not at the top: --help stays fast
    import signal

    from cslam_hil.config import ConfigError, dump_toml, link_key, load_node_config

    try:
        cfg = load_node_config(args.config)
        link_key(cfg.link)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 1
    if args.dump:
        sys.stdout.write(dump_toml(cfg))
        return 0
    if args.check:
        boats = ", ".join(f"{n} ({v.vehicle_id})" for n, v in cfg.vehicles.items())
        print(f"{args.config}: OK: fusion node {cfg.system_id} on {cfg.link.url}; boats: {boats}")
        return 0

    from cslam_hil.core.clsf import FusionOptions
    from cslam_hil.recording import McapRecorder
    from cslam_hil.runtime.boat_link import signing_state_path
    from cslam_hil.runtime.clock import WallClock
    from cslam_hil.runtime.fusion_node import FusionNode, FusionNodeOptions
    from cslam_hil.runtime.fusion_node_service import FusionNodeService

    clock = WallClock()
    path = Path(args.mcap) if args.mcap else _recording_path(cfg.mcap.directory, cfg.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = cfg.mcap
    live = None
    if cfg.live.enabled:
        from cslam_hil.recording.live import LiveServer

        lv = cfg.live
        live = LiveServer(
            lv.host, lv.port, name=cfg.name, backlog=lv.backlog, max_rate_hz=lv.max_rate_hz
        )
    recorder = McapRecorder(
        path,
        chunk_size=m.chunk_size_kib * 1024,
        flush_interval_ns=int(m.flush_interval_s * 1e9),
        compression=m.compression,
        fsync=m.fsync,
        metadata={"config": dump_toml(cfg), "vehicle": cfg.name, "role": "fusion-node"},
        threaded=False,
        keep_going=True,  # the boats' origins never wait for the recording
        spill_directory=m.spill_directory or None,
        mirror=live,
    )
    f = cfg.fusion
    # The boats join with their first sub-map (FusionNodeService), at its own origin.
    vehicles = {n: v.vehicle_id for n, v in cfg.vehicles.items()}
    node = FusionNode(
        {},
        FusionNodeOptions(
            period_s=f.period_s,
            first_s=f.first_s,
            fusion=FusionOptions(association=f.association),
        ),
        recorder,
    )

    async def main() -> int:
        try:
            service = FusionNodeService(
                node,
                cfg.system_id,
                cfg.link,
                clock,
                collect_timeout_s=f.collect_timeout_s,
                vehicles=vehicles,
                send_global_map=f.send_global_map,
                signing_state=signing_state_path(cfg.link, cfg.system_id, path.parent),
                status=lambda text: print(f"{cfg.name}: {text}", file=sys.stderr, flush=True),
                name=cfg.name,
            )
        except ValueError as exc:  # a damaged signing state file, named
            print(f"{cfg.name}: {exc}", file=sys.stderr)
            return 1
        if args.resume:
            try:
                r = service.resume(args.resume)
            except ValueError as exc:
                print(f"{cfg.name}: cannot resume: {exc}", file=sys.stderr)
                return 1
            cut = "" if r.complete else f" (cut short: {r.error or 'no footer'})"
            print(
                f"{cfg.name}: resumed from {r.path}{cut}: {r.fusions} fusions of "
                f"{r.submaps_fused} sub-maps redone, {r.global_features} features, "
                f"{r.submaps_pending} sub-maps pending, next round {r.round + 1}",
                file=sys.stderr,
                flush=True,
            )
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await service.start()
        print(
            f"{cfg.name}: system {cfg.system_id} on {cfg.link.url} (port "
            f"{service.udp.local_port}); fusing {', '.join(vehicles)} every {f.period_s} s "
            f"from {f.first_s} s",
            file=sys.stderr,
            flush=True,
        )
        try:
            await service.run(stop, args.duration)
        finally:
            service.record_health(force=True)
            await service.close()
        s = service.stats
        print(
            f"{cfg.name}: {s.rounds} rounds, {s.submaps_fused} sub-maps fused, "
            f"{s.origins_sent} origins and {s.global_maps_sent} global maps sent, "
            f"recorded to {path}",
            file=sys.stderr,
        )
        return 0

    try:
        return asyncio.run(main())
    finally:
        recorder.close()
        if live is not None:
            live.close()


def _recording_path(directory: str, name: str) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    return Path(directory) / f"{name}_{stamp}.mcap"
