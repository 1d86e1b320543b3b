"""The recorder's lean message path writes the same file as mcap's own add_message."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from cslam_hil.recording import McapRecorder, read_messages
from cslam_hil.recording.rawchunk import RAW_ENCODING, encode_raw


def _record(path: Path, fast: bool, compression: str) -> None:
    rng = random.Random(11)
    rec = McapRecorder(path, chunk_size=4096, compression=compression, metadata={"k": "v"})
    assert rec._writer.fast  # the installed mcap has the state the lean path expects
    rec._writer.fast = fast
    t = 1_700_000_000_000_000_000
    for i in range(3000):
        t += rng.randint(-2_000_000, 9_000_000)  # log times not monotonic
        kind = rng.random()
        if kind < 0.4:
            data = encode_raw("data", i, t, rng.randbytes(rng.randint(0, 3000)))
            rec.write("/raw/fog", "", data, t, sequence=i, message_encoding=RAW_ENCODING)
        elif kind < 0.8:
            rec.write_json("/cslam/tick", "cslam.Tick", {"host_mono_ns": i, "host_utc_ns": t}, t)
        else:
            rec.write_json("/log", "foxglove.Log", {"n": i}, t, publish_time_ns=t - 5)
        if i % 97 == 0:
            rec.flush()
    rec.close()


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_lean_add_message_writes_the_stock_writers_bytes(tmp_path: Path, compression: str) -> None:
    fast, stock = tmp_path / "fast.mcap", tmp_path / "stock.mcap"
    _record(fast, True, compression)
    _record(stock, False, compression)
    assert fast.read_bytes() == stock.read_bytes()
    messages, report = read_messages(fast)
    assert report.complete
    assert len(messages) == 3000
