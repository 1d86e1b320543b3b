"""The shared ACES log, read once for the graph-SLAM tests (a few seconds to decompress)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cslam_hil.graphslam import LaserLog, read_carmen


@pytest.fixture(scope="session")
def aces_log(shared_data: Path) -> LaserLog:
    return read_carmen(shared_data / "carmen_laser_logs" / "aces.clf.bz2")
