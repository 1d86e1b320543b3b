"""The shared vocabulary of cslam-hil: frozen, time-stamped message dataclasses.

This is the only module that drivers and the runtime share. It depends on the standard
library (and numpy for array fields) only and imports nothing else of ours.

Every message carries integer-nanosecond stamps: ``host_mono_ns`` (host monotonic clock
when its last byte arrived), ``host_utc_ns`` (host UTC at the same instant) and
``device_ns`` (the sensor's own time, UTC nanoseconds, when it stamps its data; else None).
Units and frames are in the field names (``velocity_body_mps``, ``yaw_rate_radps``).
"""

from cslam_hil.messages.base import Message, Stamp

__all__ = ["Message", "Stamp"]
