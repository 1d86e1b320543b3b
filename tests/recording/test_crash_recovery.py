"""A recording process killed with SIGKILL loses at most the last second of data."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.recording.rawchunk import RAW_ENCODING, decode_raw, encode_raw

# The child writes 200 messages per second, each carrying its own host-monotonic write time,
# and prints the time of every message it wrote so the parent knows the last one.
_CHILD = r"""
import sys, time
from cslam_hil.recording import McapRecorder
rec = McapRecorder(sys.argv[1], flush_interval_ns=500_000_000, threaded=sys.argv[2] == "1")
i = 0
while True:
    now = time.monotonic_ns()
    rec.write_json("/cslam/tick", "cslam.Tick", {"host_mono_ns": now, "host_utc_ns": 0},
                   log_time_ns=time.time_ns())
    rec.maybe_flush(now)
    if i % 20 == 0:
        print(now, flush=True)
    i += 1
    time.sleep(0.005)
"""


@pytest.mark.parametrize("threaded", [False, True])
def test_sigkill_loses_at_most_the_last_second(tmp_path: Path, threaded: bool) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), "1" if threaded else "0"],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None
    stamps = []
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        line = child.stdout.readline()
        if not line:
            break
        stamps.append(int(line))
        if len(stamps) >= 25:  # ~2.5 s of recording
            break
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=10)
    child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    killed_after_ns = stamps[-1]

    messages, report = read_messages(path)
    assert not report.complete  # no footer: the linear scan recovered it
    assert len(messages) > 200
    written = [m.json()["host_mono_ns"] for m in messages]
    assert written == sorted(written)
    # Everything up to one second before the last confirmed write survived.
    assert written[-1] >= killed_after_ns - 1_000_000_000
    # And the recovered part has no holes: 5 ms apart, with scheduling jitter.
    gaps = [b - a for a, b in itertools.pairwise(written)]
    assert max(gaps) < 200_000_000


def test_closed_file_is_complete_and_indexed(tmp_path: Path) -> None:
    path = tmp_path / "closed.mcap"
    with McapRecorder(path) as rec:
        for i in range(10):
            rec.write_json("/pose", "cslam.Message", {"i": i}, log_time_ns=1000 + i)
            rec.write(
                "/raw/gps",
                "",
                encode_raw("data", i, 1000 + i, b"$GP"),
                log_time_ns=1000 + i,
                publish_time_ns=5,
                message_encoding=RAW_ENCODING,
            )
    messages, report = read_messages(path, topics=["/pose"])
    assert report.complete
    assert [m.json()["i"] for m in messages] == list(range(10))
    assert {m.schema_name for m in messages} == {"cslam.Message"}
    raw, _ = read_messages(path, topics=["/raw/gps"])
    assert [m.publish_time_ns for m in raw] == [5] * 10
    assert [m.sequence for m in raw] == list(range(10))
    assert [decode_raw(m.data) for m in raw][3] == ("data", 3, 1003, b"$GP")
    assert {m.schema_name for m in raw} == {""}
