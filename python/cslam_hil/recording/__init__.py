"""MCAP recording and reading: raw sensor bytes, decoded messages, Foxglove views."""

from cslam_hil.recording.reader import ReadReport, RecordedMessage, read_messages
from cslam_hil.recording.writer import McapRecorder

__all__ = ["McapRecorder", "ReadReport", "RecordedMessage", "read_messages"]
