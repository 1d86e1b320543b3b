"""Fixtures of the link tests: one desk-rig fleet run per link variant (shared by the
tests), real closed sub-maps from its logs, a signing key file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from cslam_hil.recording import read_messages
from cslam_hil.runtime.estimator import ClosedSubmap
from cslam_hil.sim.demo import DemoOptions
from cslam_hil.sim.network_rig import FleetResult, run_fleet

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
                ClosedSubmap(
                    **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
                ),
            )
        )
    return out


@pytest.fixture(scope="session")
def key_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("key") / "fleet.key"
    path.write_bytes(KEY)
    return path


@pytest.fixture(scope="session")
def fleets(tmp_path_factory: pytest.TempPathFactory, key_file: Path) -> Fleets:
    base = tmp_path_factory.mktemp("fleet")
    memory = run_fleet(base / "memory", FLEET, "memory")
    udp = run_fleet(base / "udp", FLEET, "udp", key_file=key_file)
    return Fleets(memory, udp, key_file)


@pytest.fixture(scope="session")
def real_submaps(fleets: Fleets) -> list[tuple[int, ClosedSubmap]]:
    """Every boat's closed sub-maps of the in-memory run (float64, as the filter had them)."""
    out = []
    for mcap in fleets.memory.mcaps.values():
        out += closed_submaps(mcap)
    assert len(out) == 2 * fleets.memory.fusions
    return out
