"""Every decoder format on the captures committed in tests/data (no ../shared/data needed).

Each format has a good capture (its values are checked against an oracle in the format's
own test module: gpsd's output for NMEA, OOI's decoded records for PD0, pymavlink for
MAVLink, hand-read fields otherwise) and a corrupt twin made from it by the mutations its
SOURCE.md lists. Here: the corrupt one gives the errors and resynchronizations those
mutations must cause, loses only the damaged frames, and decodes the frames after the
damage as the good capture does, whatever the chunking.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import pytest
from frames import is_subsequence
from gpsd_oracle import gpsfake_bytes

from cslam_drivers.captures import load_capture
from cslam_drivers.formats import DECODERS, decoder_for
from cslam_drivers.framing import StreamDecoder
from cslam_hil.messages import ImuSample, Message, Stamp
from cslam_hil.messages.decoder_options import VelodyneOptions

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

STAMP = Stamp(host_mono_ns=3, host_utc_ns=4)
MAX_CAPTURE_BYTES = 100_000


def _chunks(fmt: str, path: Path) -> list[bytes]:
    """The capture's chunks as the decoder receives them: a gpsd log without its comment
    lines (as gpsfake feeds it), a pcap or tlog as its datagrams or records, a raw stream
    whole."""
    if fmt == "nmea":
        return [gpsfake_bytes(path)]
    if path.suffix in (".pcap", ".tlog"):
        return [c.data for c in load_capture(fmt, path)]
    return [path.read_bytes()]


def _decode(fmt: str, chunks: list[bytes]) -> tuple[StreamDecoder, list[Message]]:
    # Frame by frame: a Velodyne turn that lost a packet is a smaller cloud, not the good
    # capture's cloud, so the packets are compared one cloud each.
    options = VelodyneOptions(per_revolution=False) if fmt == "velodyne" else None
    dec = decoder_for(fmt, options)
    out = [m for c in chunks for m in dec.feed(c, STAMP)]
    return dec, out + dec.flush(STAMP)


# Format -> its good and corrupt capture in tests/data/<format>/.
FILES = {
    "nmea": ("good.log", "corrupt.log"),
    "gpsd_json": ("good.jsonl", "corrupt.jsonl"),
    "pd0": ("good.pd0", "corrupt.pd0"),
    "pd6": ("good.txt", "corrupt.txt"),
    "waterlinked": ("good.jsonl", "corrupt.jsonl"),
    "kvh": ("good.bin", "corrupt.bin"),
    "cola-b": ("good.bin", "corrupt.bin"),
    "cola-a": ("good.txt", "corrupt.txt"),
    "velodyne": ("good.pcap", "corrupt.bin"),
    "mavlink": ("good.bin", "corrupt.bin"),
    "tlog": ("good.tlog", "corrupt.tlog"),
}


def _files(root: Path, fmt: str) -> tuple[Path, Path]:
    folder = root / fmt
    good, corrupt = FILES[fmt]
    return folder / good, folder / corrupt


def _no_gap_count(m: Message) -> Message:
    # A KVH sample after lost frames says how many (missed_before): the good capture's
    # twin of that sample said 0.
    return replace(m, missed_before=0) if isinstance(m, ImuSample) else m


@dataclass(frozen=True)
class Damage:
    """What a corrupt capture's mutations do (see its SOURCE.md)."""

    frames_lost: int
    errors: dict[str, int]
    resyncs: int
    same: Callable[[Message], Message] = lambda m: m  # what "decoded the same" compares


DAMAGE = {
    "nmea": Damage(2, {"checksum mismatch": 1}, 2),
    "gpsd_json": Damage(1, {"not JSON": 1}, 1),
    "pd0": Damage(1, {"checksum mismatch": 1, "truncated ensemble": 1}, 3),
    "pd6": Damage(0, {"bad number '+2x4'": 1}, 1),
    "waterlinked": Damage(1, {"not JSON": 1}, 1),
    "kvh": Damage(7, {"CRC mismatch": 2}, 3, _no_gap_count),
    "cola-b": Damage(1, {"checksum mismatch": 1}, 2),
    "cola-a": Damage(1, {"bad channel value": 1}, 2),
    "velodyne": Damage(2, {}, 3),
    "mavlink": Damage(2, {"crc": 2, "unknown_msgid": 2}, 3),
    "tlog": Damage(2, {"crc": 2, "unknown_msgid": 2}, 3),
}


def test_every_format_has_a_small_good_and_corrupt_capture_with_its_source(
    test_data: Path,
) -> None:
    assert set(DAMAGE) == set(FILES) == set(DECODERS)
    for fmt in DECODERS:
        good, corrupt = _files(test_data, fmt)
        for path in good.parent.iterdir():
            assert 0 < path.stat().st_size < MAX_CAPTURE_BYTES, path
        note = (good.parent / "SOURCE.md").read_text()
        assert corrupt.name in note
        assert good.name in note
        assert "Licence: " in note


@pytest.mark.parametrize("fmt", sorted(DAMAGE))
def test_good_capture_decodes_cleanly(test_data: Path, fmt: str) -> None:
    good, _ = _files(test_data, fmt)
    dec, out = _decode(fmt, _chunks(fmt, good))
    assert dec.stats.errors == 0
    assert dec.stats.resyncs == 0
    assert dec.stats.frames > 0
    assert out


@pytest.mark.parametrize("fmt", sorted(DAMAGE))
def test_corrupt_capture_loses_only_the_damaged_frames(test_data: Path, fmt: str) -> None:
    damage = DAMAGE[fmt]
    good, corrupt = _files(test_data, fmt)
    good_dec, expected = _decode(fmt, _chunks(fmt, good))
    chunks = _chunks(fmt, corrupt)
    dec, out = _decode(fmt, chunks)
    assert dec.stats.error_kinds == damage.errors
    assert dec.stats.resyncs == damage.resyncs
    if fmt == "kvh":
        # The frames lost to damage are also the counter's gaps.
        assert getattr(dec, "missed_frames", None) == damage.frames_lost
    assert dec.stats.frames == good_dec.stats.frames - damage.frames_lost
    # What is decoded is what the good capture gives, in order; the last frame (after all
    # the damage) among it.
    same = [damage.same(m) for m in out]
    assert is_subsequence(same, [damage.same(m) for m in expected])
    assert same[-1] == damage.same(expected[-1])
    # Whatever the chunking (split anywhere, down to single bytes).
    data = b"".join(chunks)
    rng = random.Random(fmt)
    pieces, pos = [], 0
    while pos < len(data):
        step = rng.choice([1, 2, 7, 64, 500, 3000])
        pieces.append(data[pos : pos + step])
        pos += step
    if len(chunks) == 1:
        again, out_again = _decode(fmt, pieces)
        assert out_again == out
        assert again.stats == dec.stats
