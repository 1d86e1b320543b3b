"""Fixtures of the link tests: one desk-rig fleet run per link variant (shared by the
tests), real closed sub-maps from its logs, a signing key file."""

from __future__ import annotations

from pathlib import Path

import pytest
from link_helpers import FLEET, KEY, Fleets, closed_submaps

from cslam_hil.messages import ClosedSubmap
from cslam_hil.sim.network_rig import run_fleet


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
