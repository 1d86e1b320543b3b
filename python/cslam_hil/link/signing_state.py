"""The link's signing timestamps on disk, so that replay protection survives a restart.

A MAVLink 2 receiver rejects a signed frame whose timestamp is not newer than the last one
of its stream; kept in memory only, that record dies with the process, and a capture of
the last minute replayed to the restarted node would be taken as new (a sub-map recorded as
the boat's, ACKs sent to the replaying address). :class:`SigningStateFile` keeps
:meth:`TunnelFraming.signing_state` in a small JSON file, rewritten atomically (a
temporary file, fsync, rename) whenever :attr:`TunnelFraming.state_due` says a stream ran
more than a second past the saved value, and at close; a SIGKILL or a power cut leaves the
previous complete file.

A file that cannot be written (a full disk) is counted, not raised: the link keeps
working with the protection of the last good file plus the one-minute window of new
streams.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from cslam_hil.link.framing import TunnelFraming

__all__ = ["SigningStateFile"]

_MAX_BYTES = 1 << 20  # 255 systems x 256 components of a few links fit many times


class SigningStateFile:
    """``path``: the state file (its directory is created when first written)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.saves = 0
        self.save_errors = 0
        self.last_error = ""
        self._retry_ns: int | None = None

    def load(self, framing: TunnelFraming) -> bool:
        """Restore ``framing`` from the file; False when there is none yet.
        :class:`ValueError` naming the file when it is not a signing state (remove it to
        start afresh, with only the one-minute window against replays)."""
        try:
            with self.path.open("rb") as f:
                raw = f.read(_MAX_BYTES + 1)
        except FileNotFoundError:
            return False
        except OSError as exc:
            raise ValueError(f"signing state {self.path}: cannot read: {exc.strerror}") from None
        try:
            if len(raw) > _MAX_BYTES:
                raise ValueError(f"larger than {_MAX_BYTES} bytes")
            state = json.loads(raw)
            if not isinstance(state, dict):
                raise ValueError("not a JSON object")
            framing.restore_signing_state(state)
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            raise ValueError(
                f"signing state {self.path}: {exc} (remove the file to start afresh)"
            ) from None
        return True

    def save_if_due(self, framing: TunnelFraming, now_ns: int) -> None:
        """:meth:`save` when the framing says so (after a failed write, once a second at
        most: a full disk must not cost a failed open per datagram)."""
        if self._retry_ns is not None and now_ns < self._retry_ns:
            return
        if framing.state_due:
            self._retry_ns = None if self.save(framing) else now_ns + 1_000_000_000

    def save(self, framing: TunnelFraming) -> bool:
        """Write the state now (atomically); False with the OSError counted in
        ``save_errors``."""
        state = framing.signing_state()
        text = json.dumps(state, separators=(",", ":"))
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with tmp.open("w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
            framing.state_saved(state)
            self.saves += 1
            return True
        except OSError as exc:
            self.save_errors += 1
            self.last_error = str(exc)
            return False
