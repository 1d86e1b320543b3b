"""Laser graph SLAM for one session: laser logs in, keyframe pose graph and map out.

``sources`` reads CARMEN and MCAP laser logs into :class:`LaserRecord` values (one scan, the
odometry pose at it, the laser's mount); ``pipeline`` builds and optimizes the keyframe graph
from them.
"""

from cslam_hil.graphslam.sources import (
    LaserLog,
    LaserRecord,
    LineIssue,
    LogFormat,
    open_laser_log,
    read_carmen,
    read_mcap_laser,
)

__all__ = [
    "LaserLog",
    "LaserRecord",
    "LineIssue",
    "LogFormat",
    "open_laser_log",
    "read_carmen",
    "read_mcap_laser",
]
