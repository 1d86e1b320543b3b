"""What a process that keeps going on a failed recording says about it: the one wording and
``/health`` entry of the boat daemon and the fusion node.

The recorder (``McapRecorder(keep_going=True)``) survives a failed write (a full disk, an
unplugged USB stick): it closes the file where it broke, counts what it drops, and goes on
in a new segment when it can (recording/writer.py). :class:`RecordingWatch` turns its state
into the lines an operator reads (STATUSTEXT, stderr, ``/log``) when the state changes, and
into the ``recording`` entry of ``/health`` once a fault happened.
"""

from __future__ import annotations

from cslam_hil.recording import McapRecorder

__all__ = ["RecordingWatch"]


class RecordingWatch:
    """See the module docstring; ``goes_on`` says what the process keeps doing
    ("navigation goes on")."""

    def __init__(self, mcap: McapRecorder, goes_on: str) -> None:
        self.mcap = mcap
        self.goes_on = goes_on
        self._fault: str | None = None

    def change(self) -> tuple[int, str] | None:
        """(MAVLink severity, text) when the recording failed or resumed since the last
        call, else None."""
        fault = self.mcap.fault
        if fault == self._fault:
            return None
        self._fault = fault
        if fault is not None:
            return 3, f"recording failed: {fault}; {self.goes_on}"
        m = self.mcap
        return 4, f"recording resumed: {m.path.name}, {m.lost_messages} messages lost"

    def health(self) -> dict[str, object] | None:
        """The ``recording`` entry of ``/health``: only after a failed write (a healthy
        recording adds nothing to read, and a replay's ``/health`` stays the live run's)."""
        return self.mcap.status() if self.mcap.faults else None
