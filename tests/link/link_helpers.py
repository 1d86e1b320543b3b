"""Helpers of the link tests: the fleet run's options, its results, its sub-maps."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cslam_hil.config import LinkProtocolConfig
from cslam_hil.messages import ClosedSubmap, Stamp
from cslam_hil.recording import read_messages
from cslam_hil.runtime.clock import ReplayClock
from cslam_hil.runtime.fusion_node import FusionNode
from cslam_hil.runtime.fusion_node_service import FusionNodeService
from cslam_hil.sim.demo import DemoOptions
from cslam_hil.sim.network_rig import FleetResult

# Short and seeded: GNSS until 20 s, then a fusion every 5 s (5 rounds of 2 boats).
FLEET = DemoOptions(vehicles=2, duration_s=40.0, seed=3, gps_withheld_after_s=20.0)
KEY = bytes(range(1, 33))
NODE_FLEET = {"boat1": 1, "boat2": 2}  # the node-service tests' fleet


@dataclass(frozen=True)
class Fleets:
    memory: FleetResult
    udp: FleetResult
    key_file: Path


def closed_submaps(mcap: Path) -> list[tuple[int, ClosedSubmap]]:
    """The ``/submap/closed`` records of a boat log as (log time, sub-map), float64."""
    out = []
    for m in read_messages(mcap, topics=["/submap/closed"])[0]:
        d = m.json()
        out.append(
            (
                m.log_time_ns,
                ClosedSubmap(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}),
            )
        )
    return out


def offline_service(node: FusionNode, vehicles: dict[str, int] | None = None) -> FusionNodeService:
    """A fusion node service with its clock standing still and a link that is never
    started: its bookkeeping is driven by hand through the tests."""
    link = LinkProtocolConfig(url="udpin:127.0.0.1:0", require_signing=False)
    clock = ReplayClock(Stamp(host_mono_ns=0, host_utc_ns=1))
    return FusionNodeService(
        node, 250, link, clock, vehicles=vehicles if vehicles is not None else NODE_FLEET
    )


def node_toml(port: int, key_file: Path, directory: Path, *mcap: str, first_s: float = 1.0) -> str:
    """A fusion node configuration: boat ``testboat`` (vehicle 7), a fusion every second
    from ``first_s``, the signed link listening on 127.0.0.1:``port``, recording to
    ``directory`` (plus the ``mcap`` lines)."""
    return "\n".join(
        [
            'system_id = 250\nname = "shore"',
            "[vehicles.testboat]\nvehicle_id = 7",
            f"[fusion]\nperiod_s = 1.0\nfirst_s = {first_s}\ncollect_timeout_s = 0.5",
            f'[link]\nurl = "udpin:127.0.0.1:{port}"\nkey_file = "{key_file}"',
            "ack_timeout_s = 0.2\nrate_bytes_per_s = 100000.0",
            f'[mcap]\ndirectory = "{directory}"',
            *mcap,
        ]
    )
