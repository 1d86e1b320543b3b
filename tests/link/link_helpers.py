"""Helpers of the link tests: the fleet run's options, its results, its sub-maps."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cslam_hil.messages import ClosedSubmap
from cslam_hil.recording import read_messages
from cslam_hil.sim.demo import DemoOptions
from cslam_hil.sim.network_rig import FleetResult

# Short and seeded: GNSS until 20 s, then a fusion every 5 s (5 rounds of 2 boats).
FLEET = DemoOptions(vehicles=2, duration_s=40.0, seed=3, gps_withheld_after_s=20.0)
KEY = bytes(range(1, 33))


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
