"""The shared vocabulary of cslam-hil: frozen, time-stamped message dataclasses.

This is the only package that drivers and the runtime share. It depends on the standard
library (and numpy for array fields) only and imports nothing else of ours. Besides the
sensor messages it holds what crosses the boat core's boundary (events.py: the published
estimate, the fleet link's events) and the decoders' typed options (decoder_options.py),
which the configuration fills and the drivers read.

Every message carries integer-nanosecond stamps: ``host_mono_ns`` (host monotonic clock
when its last byte arrived), ``host_utc_ns`` (host UTC at the same instant) and
``device_ns`` (the sensor's own time, UTC nanoseconds, when it stamps its data; else None).
Units and frames are in the field names (``velocity_mps`` with its ``frame``,
``yaw_rate_radps``). Angles are radians unless the name says ``_deg``.
"""

from cslam_hil.messages.autopilot import AutopilotTime, LocalPosition
from cslam_hil.messages.base import Message, Stamp
from cslam_hil.messages.dvl import (
    DvlDeadReckoning,
    DvlFrame,
    DvlTracking,
    DvlVelocity,
    Pd0BottomTrack,
    Pd0Ensemble,
    Pd0FixedLeader,
    Pd0VariableLeader,
)
from cslam_hil.messages.events import (
    CloseSubmapEvent,
    EstimateOut,
    LinkEvent,
    OriginEvent,
    link_event_from_json,
    link_event_json,
)
from cslam_hil.messages.gnss import (
    FaaMode,
    FixMode,
    FixQuality,
    GpsDop,
    GpsErrorEstimate,
    GpsFix,
    GpsTime,
    GpsVelocity,
)
from cslam_hil.messages.heading import Attitude, GlobalPosition, Heading, HeadingReference, YawRate
from cslam_hil.messages.imu import ImuBatch, ImuSample
from cslam_hil.messages.laser import LaserScan, PointCloud
from cslam_hil.messages.submap import ClosedSubmap

__all__ = [
    "Attitude",
    "AutopilotTime",
    "CloseSubmapEvent",
    "ClosedSubmap",
    "DvlDeadReckoning",
    "DvlFrame",
    "DvlTracking",
    "DvlVelocity",
    "EstimateOut",
    "FaaMode",
    "FixMode",
    "FixQuality",
    "GlobalPosition",
    "GpsDop",
    "GpsErrorEstimate",
    "GpsFix",
    "GpsTime",
    "GpsVelocity",
    "Heading",
    "HeadingReference",
    "ImuBatch",
    "ImuSample",
    "LaserScan",
    "LinkEvent",
    "LocalPosition",
    "Message",
    "OriginEvent",
    "Pd0BottomTrack",
    "Pd0Ensemble",
    "Pd0FixedLeader",
    "Pd0VariableLeader",
    "PointCloud",
    "Stamp",
    "YawRate",
    "link_event_from_json",
    "link_event_json",
]
