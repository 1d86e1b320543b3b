"""A few bytes of line noise that look like a frame header with a huge length (PD0, CoLa-B):
the decoder must not wait for that length while intact frames arrive behind it. Each frame
behind the false header comes out of the very ``feed`` that completed it, stamped with its
own arrival; on main they were held until the false length had arrived (seconds at a DVL's
or a scanner's data rate), then released in a burst stamped late."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from cslam_drivers.dvl.pd0 import Pd0Decoder
from cslam_drivers.framing import Resyncing
from cslam_drivers.laser.sick import ColaBDecoder
from cslam_hil.messages import Message, Stamp

DATA = Path(__file__).resolve().parents[1] / "data"


def _frames(data: bytes, sync: bytes, decoder: type[Resyncing]) -> list[bytes]:
    """The stream cut into its frames, at the sync pattern each frame starts with (checked:
    every piece decodes alone)."""
    starts = []
    pos = data.find(sync)
    while pos >= 0:
        starts.append(pos)
        pos = data.find(sync, pos + 1)
    cuts = [s for s in starts if _decodes(decoder, data[s:])]
    pieces = [data[a:b] for a, b in zip(cuts, [*cuts[1:], len(data)], strict=True)]
    assert all(_decodes(decoder, p) for p in pieces)
    return pieces


def _decodes(decoder: type[Resyncing], frame: bytes) -> bool:
    dec = decoder()  # type: ignore[call-arg]
    out = dec.feed(frame, Stamp(0, 0))  # type: ignore[attr-defined]
    return bool(out) and dec.stats.errors == 0 and dec.stats.skipped_bytes == 0


CASES = {
    # 7F 7F, nbytes 65534, a spare byte, one data type at offset 8: eight bytes of noise.
    "pd0": (
        DATA / "pd0" / "good.pd0",
        b"\x7f\x7f",
        Pd0Decoder,
        b"\x7f\x7f\xfe\xff\x00\x01\x08\x00",
    ),
    # 02 02 02 02 and a length of 1 MB (the largest the decoder believes).
    "cola-b": (
        DATA / "cola-b" / "good.bin",
        b"\x02\x02\x02\x02",
        ColaBDecoder,
        b"\x02\x02\x02\x02\x00\x10\x00\x00",
    ),
}


@pytest.mark.parametrize("fmt", list(CASES))
@pytest.mark.parametrize("where", ["before", "inside-garbage"])
def test_frames_behind_a_false_header_come_out_when_they_arrive(fmt: str, where: str) -> None:
    path, sync, decoder, noise = CASES[fmt]
    frames = _frames(path.read_bytes(), sync, decoder)
    assert len(frames) >= 3
    reference = decoder()  # type: ignore[call-arg]
    expected_per_frame = [len(reference.feed(f, Stamp(0, 0))) for f in frames]  # type: ignore[attr-defined]

    dec = decoder()  # type: ignore[call-arg]
    rng = random.Random(3)
    lead = noise if where == "before" else bytes(rng.randrange(256) for _ in range(5)) + noise
    # The noise arrives with the end of frame 0, then one frame per read, 0.2 s apart.
    reads = [frames[0] + lead, *frames[1:]]
    outputs: list[list[Message]] = []
    for i, chunk in enumerate(reads):
        stamp = Stamp(host_mono_ns=i * 200_000_000, host_utc_ns=i * 200_000_000)
        outputs.append(dec.feed(chunk, stamp))  # type: ignore[attr-defined]
    outputs[-1] += dec.flush(Stamp(len(reads) * 200_000_000, 0))  # type: ignore[attr-defined]
    # Every frame is decoded by the read that completed it, with that read's stamp.
    assert [len(o) for o in outputs] == expected_per_frame
    for i, out in enumerate(outputs):
        assert all(m.host_mono_ns == i * 200_000_000 for m in out)
    assert dec.stats.error_kinds == {"length not confirmed": 1}  # type: ignore[attr-defined]
    assert dec.stats.skipped_bytes == len(lead)  # type: ignore[attr-defined]


@pytest.mark.parametrize("fmt", list(CASES))
def test_false_header_counts_the_same_whole_or_chunked(fmt: str) -> None:
    path, sync, decoder, noise = CASES[fmt]
    frames = _frames(path.read_bytes(), sync, decoder)
    # A false header with a short length: whole, its span is complete and its checksum fails;
    # chunked, the frame inside its span completes first. Both are the same error.
    short = bytearray(noise)
    span = len(frames[1]) + 40
    if fmt == "pd0":
        short[2:4] = (span - 2).to_bytes(2, "little")
    else:
        short[4:8] = (span - 9).to_bytes(4, "big")
    stream = frames[0] + bytes(short) + b"".join(frames[1:])
    whole = decoder()  # type: ignore[call-arg]
    out_whole = whole.feed(stream, Stamp(0, 0)) + whole.flush(Stamp(0, 0))  # type: ignore[attr-defined]
    chunked = decoder()  # type: ignore[call-arg]
    out_chunked: list[Message] = []
    for i in range(0, len(stream), 97):
        out_chunked += chunked.feed(stream[i : i + 97], Stamp(0, 0))  # type: ignore[attr-defined]
    out_chunked += chunked.flush(Stamp(0, 0))  # type: ignore[attr-defined]
    assert out_chunked == out_whole
    assert chunked.stats == whole.stats  # type: ignore[attr-defined]
    assert whole.stats.error_kinds == {"length not confirmed": 1}  # type: ignore[attr-defined]
