"""The fuzzers' seed corpus (tests/data/fuzz, see its README.md): every entry through its
protocol's parser and stream decoder, whole and in chunks. An entry that found a bug once
(``bug-*``) must stay fixed: the decoder counts what it cannot parse and goes on."""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest
from frames import PROTOCOLS, STAMP, Protocol

from cslam_drivers.framing import ParseError

CORPUS = Path(__file__).resolve().parents[1] / "data" / "fuzz"
ENTRIES = [
    (p, path)
    for p in PROTOCOLS
    for path in sorted((CORPUS / p.name).iterdir() if (CORPUS / p.name).is_dir() else [])
]


def test_every_fuzzed_protocol_has_a_small_corpus() -> None:
    assert {p.name for p, _ in ENTRIES} == {p.name for p in PROTOCOLS}
    for proto in PROTOCOLS:
        assert sum(p is proto for p, _ in ENTRIES) >= 3, proto.name
    total = sum(path.stat().st_size for _, path in ENTRIES)
    assert total < 256 * 1024


@pytest.mark.parametrize(
    ("proto", "path"), ENTRIES, ids=[f"{p.name}/{path.name}" for p, path in ENTRIES]
)
def test_a_corpus_entry_passes_its_decoder_without_raising(proto: Protocol, path: Path) -> None:
    data = path.read_bytes()
    with contextlib.suppress(ParseError):
        proto.parse(data)
    whole = proto.decoder()
    out = whole.feed(data, STAMP) + whole.flush(STAMP)
    split = proto.decoder()
    third = max(len(data) // 3, 1)
    chunked = [split.feed(data[i : i + third], STAMP) for i in range(0, len(data), third)]
    assert [m for c in chunked for m in c] + split.flush(STAMP) == out
    assert split.stats == whole.stats
    s = whole.stats
    if "-frame" in path.name or "good" in path.name:
        assert out, "a real frame decodes"
    if path.name.startswith("bug-"):
        # What broke once is counted now, and the good frame behind a false header (the
        # stale-length inputs) comes out.
        assert s.errors + s.resyncs + s.skipped_bytes > 0 or out
