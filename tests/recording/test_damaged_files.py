"""Damaged and crashed MCAP files (issue 17, item 5): a flipped bit costs its chunk only,
zeros over the middle are reported, and a SIGKILLed recording is made whole again for
the ``mcap`` package's indexed reader."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cslam_hil.analysis.mcap_load import load_logs
from cslam_hil.cli.main import main
from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.recording.recover import recover_mcap

N = 2000


def _recording(path: Path) -> Path:
    """N messages on two topics in many small chunks (a flush every 50 messages)."""
    with McapRecorder(path, flush_interval_ns=1) as rec:
        for i in range(N):
            topic = "/a" if i % 2 else "/b"
            rec.write_json(topic, "cslam.Tick", {"i": i, "pad": "x" * 40}, log_time_ns=1000 + i)
            if i % 50 == 49:
                rec.maybe_flush(i * 1000)
    return path


def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def _indices(path: Path) -> list[int]:
    messages, _ = read_messages(path)
    return [m.json()["i"] for m in messages]


def _damage(path: Path, offset: int, data: bytes) -> None:
    with path.open("r+b") as f:
        f.seek(offset)
        f.write(data)


def test_a_flipped_bit_costs_one_chunk(tmp_path: Path) -> None:
    path = _recording(tmp_path / "log.mcap")
    chunks = _chunk_offsets(path)
    assert len(chunks) >= 30
    start, length = chunks[len(chunks) // 3]
    with path.open("r+b") as f:
        f.seek(start + length - 40)  # inside the compressed records
        byte = f.read(1)
        f.seek(start + length - 40)
        f.write(bytes((byte[0] ^ 0x10,)))
    got = _indices(path)
    lost = sorted(set(range(N)) - set(got))
    # One chunk's messages (50, a flush's worth), nothing after it.
    assert 0 < len(lost) <= 60
    assert lost == list(range(lost[0], lost[-1] + 1))
    assert got[-1] == N - 1
    _, report = read_messages(path)
    assert not report.complete
    assert report.error is not None
    assert "damaged chunk" in report.error
    assert any(f"at offset {start}" in s for s in report.skipped)


def test_a_damaged_first_chunk_keeps_the_topics_of_the_rest(tmp_path: Path) -> None:
    path = _recording(tmp_path / "log.mcap")
    start, length = _chunk_offsets(path)[0]
    _damage(path, start + length // 2, b"\xff" * 8)
    messages, _ = read_messages(path)
    assert len(messages) >= N - 110  # the first chunk holds the first two flushes
    assert {m.topic for m in messages} == {"/a", "/b"}  # channels from the summary


def test_zeros_over_the_middle_are_reported_and_the_rest_is_read(tmp_path: Path) -> None:
    path = _recording(tmp_path / "log.mcap")
    size = path.stat().st_size
    middle = size // 2
    _damage(path, middle, bytes(4096))
    got = _indices(path)
    _, report = read_messages(path)
    assert report.skipped, "the zeros went unreported"
    assert any(
        middle - 5000 <= int(s.split("offset ")[1].split(":")[0]) <= middle + 4096
        for s in report.skipped
    )
    lost = N - len(got)
    assert 0 < lost < N // 4
    assert got[-1] == N - 1


def test_a_damaged_length_field_resynchronizes_on_the_next_chunk(tmp_path: Path) -> None:
    path = _recording(tmp_path / "log.mcap")
    chunks = _chunk_offsets(path)
    start, _ = chunks[10]
    _damage(path, start + 1, (10**15).to_bytes(8, "little"))  # the chunk's record length
    with path.open("r+b") as f:  # and no summary: only the scan reads it
        f.truncate(chunks[-1][0] + chunks[-1][1])
    got = _indices(path)
    assert N - 60 <= len(got) < N
    assert got[-1] == N - 1


def test_analyze_reads_past_a_damaged_chunk(tmp_path: Path) -> None:
    path = _recording(tmp_path / "log.mcap")
    start, length = _chunk_offsets(path)[5]
    _damage(path, start + length // 2, b"\x00\x01\x02\x03")
    data = load_logs([path])
    assert data.truncated_files
    assert "damaged chunk" in data.truncated_files[0]


_CHILD = r"""
import sys, time
from cslam_hil.recording import McapRecorder
rec = McapRecorder(sys.argv[1], flush_interval_ns=100_000_000, metadata={"vehicle": "b1"})
i = 0
while True:
    now = time.monotonic_ns()
    rec.write_json("/tick", "cslam.Tick", {"i": i}, log_time_ns=time.time_ns())
    rec.maybe_flush(now)
    if i % 50 == 0:
        print(i, flush=True)
    i += 1
    time.sleep(0.002)
"""


def _killed_recording(path: Path) -> None:
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE)
    assert child.stdout is not None
    deadline = time.monotonic() + 20.0
    lines = 0
    while time.monotonic() < deadline and lines < 8:  # ~1 s of recording
        if not child.stdout.readline():
            break
        lines += 1
    time.sleep(0.25)  # past a flush
    os.kill(child.pid, signal.SIGKILL)
    child.wait(timeout=10)
    child.stdout.close()
    assert child.returncode == -signal.SIGKILL


def _indexed(path: Path) -> list[int]:
    import json

    with path.open("rb") as f:
        return [json.loads(m.data)["i"] for _, _, m in make_reader(f).iter_messages()]


def test_a_sigkilled_recording_is_recovered_for_the_indexed_reader(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    killed = tmp_path / "killed.mcap"
    _killed_recording(killed)
    try:
        before = _indexed(killed)
    except Exception:
        before = []
    assert before == []  # what the issue saw: the indexed reader reads nothing
    ours = _indices(killed)
    assert len(ours) > 200
    fixed = tmp_path / "fixed.mcap"
    assert main(["mcap", "recover", str(killed), str(fixed)]) == 0
    out = capsys.readouterr()
    assert f"{len(ours)} messages" in out.out
    assert "cut short" in out.err or "torn record" in out.err
    assert _indexed(fixed) == ours
    with fixed.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        assert [m.metadata for m in reader.iter_metadata()] == [{"vehicle": "b1"}]
    assert read_messages(fixed)[1].complete


def test_recover_refuses_to_overwrite_its_source(tmp_path: Path) -> None:
    path = _recording(tmp_path / "log.mcap")
    with pytest.raises(ValueError, match="is the source"):
        recover_mcap(path, path)
