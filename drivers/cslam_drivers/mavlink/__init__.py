"""MAVLink: stream framing over pymavlink's dialect classes, tlog files, message mapping."""

from cslam_drivers.mavlink.decoder import MAPPED_MESSAGES, MavlinkDecoder, MavlinkOptions
from cslam_drivers.mavlink.protocol import (
    MavlinkFrame,
    MavlinkFramer,
    load_dialect,
    parse_mavlink,
    x25_crc,
)
from cslam_drivers.mavlink.tlog import TlogRecord, TlogStats, iter_tlog, read_tlog_capture

__all__ = [
    "MAPPED_MESSAGES",
    "MavlinkDecoder",
    "MavlinkFrame",
    "MavlinkFramer",
    "MavlinkOptions",
    "TlogRecord",
    "TlogStats",
    "iter_tlog",
    "load_dialect",
    "parse_mavlink",
    "read_tlog_capture",
    "x25_crc",
]
