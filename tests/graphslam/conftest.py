"""The shared ACES log, read once for the graph-SLAM tests (a few seconds to decompress), and
the single-session result of its first 600 scans."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from cslam_hil.graphslam import LaserLog, read_carmen
from cslam_hil.graphslam.pipeline import run_graph_slam
from cslam_hil.graphslam.result import GraphSlamResult


@pytest.fixture(scope="session")
def aces_log(shared_data: Path) -> LaserLog:
    return read_carmen(shared_data / "carmen_laser_logs" / "aces.clf.bz2")


@pytest.fixture(scope="session")
def aces_segment(aces_log: LaserLog) -> tuple[LaserLog, GraphSlamResult]:
    # The first 600 scans (about 110 s): the robot leaves the start room and comes back.
    segment = replace(aces_log, records=aces_log.records[:600])
    return segment, run_graph_slam(segment)
