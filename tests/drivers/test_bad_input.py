"""Bad input for every parser and stream decoder (hypothesis): random bytes and mutated
valid frames make parse_* raise ParseError or return, never anything else; decoders never
raise, give the same result whatever the chunking, and find the first intact frame after
garbage."""

from __future__ import annotations

import contextlib
import random
from typing import Any

import pytest
from frames import PROTOCOLS, STAMP, Protocol, is_subsequence, nmea
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cslam_drivers.dvl.waterlinked import parse_waterlinked
from cslam_drivers.framing import ParseError
from cslam_drivers.gps.protocol import parse_nmea
from cslam_hil.messages import Message

# Only computes: runs in the parallel pass of make test (tests/conftest.py).
pytestmark = pytest.mark.cpu_bound

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
IDS = [p.name for p in PROTOCOLS]


def _mutate(data: bytes, ops: list[tuple[int, int, int]]) -> bytes:
    out = bytearray(data)
    for kind, where, value in ops:
        if not out:
            out.append(value & 0xFF)
            continue
        i = where % len(out)
        if kind == 0:
            out[i] ^= 1 << (value % 8)  # bit flip
        elif kind == 1:
            out[i] = value & 0xFF  # byte replaced
        elif kind == 2:
            del out[i:]  # truncated
        elif kind == 3:
            out.insert(i, value & 0xFF)  # byte inserted
        else:
            del out[i]  # byte dropped
    return bytes(out)


MUTATIONS = st.lists(
    st.tuples(st.integers(0, 4), st.integers(0, 1 << 16), st.integers(0, 255)),
    min_size=1,
    max_size=4,
)


def _parse_only_parse_error(proto: Protocol, data: bytes) -> None:
    with contextlib.suppress(ParseError):
        proto.parse(data)


def _decode(proto: Protocol, chunks: list[bytes]) -> tuple[list[Message], Any]:
    dec = proto.decoder()
    out: list[Message] = []
    for c in chunks:
        out += dec.feed(c, STAMP)
    out += dec.flush(STAMP)
    return out, dec.stats


def _split(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    chunks, last = [], 0
    for p in points:
        chunks.append(data[last:p])
        last = p
    chunks.append(data[last:])
    return chunks


@pytest.mark.parametrize("proto", PROTOCOLS, ids=IDS)
@SETTINGS
@given(data=st.binary(max_size=2000))
def test_parse_random_bytes_raises_only_parse_error(proto: Protocol, data: bytes) -> None:
    _parse_only_parse_error(proto, data)


@pytest.mark.parametrize("proto", PROTOCOLS, ids=IDS)
@SETTINGS
@given(seed=st.integers(0, 1 << 30), ops=MUTATIONS)
def test_parse_mutated_frames_raises_only_parse_error(
    proto: Protocol, seed: int, ops: list[tuple[int, int, int]]
) -> None:
    frame = proto.frame(random.Random(seed))
    proto.parse(frame)  # the unmutated frame is valid
    _parse_only_parse_error(proto, _mutate(frame, ops))


@pytest.mark.parametrize("proto", PROTOCOLS, ids=IDS)
@SETTINGS
@given(
    seed=st.integers(0, 1 << 30),
    garbage=st.lists(st.binary(max_size=300), min_size=1, max_size=4),
    ops=MUTATIONS,
    cuts=st.lists(st.integers(0, 1 << 20), max_size=12),
)
def test_decoder_never_raises_chunking_does_not_matter_and_resyncs(
    proto: Protocol,
    seed: int,
    garbage: list[bytes],
    ops: list[tuple[int, int, int]],
    cuts: list[int],
) -> None:
    rng = random.Random(seed)
    frames = [proto.frame(rng) for _ in range(len(garbage))]
    bad = _mutate(proto.frame(rng), ops)
    # Garbage before each intact frame, a mutated frame at the end.
    stream = b"".join(g + f for g, f in zip(garbage, frames, strict=True)) + bad
    whole, stats = _decode(proto, [stream])
    chunked, chunked_stats = _decode(proto, _split(stream, cuts))
    assert chunked == whole
    assert chunked_stats == stats
    # Every intact frame after garbage is decoded: the messages of the clean frames appear
    # in order (decoded together, so context such as the NMEA date is the same).
    expected, _ = _decode(proto, [b"".join(frames)])
    assert is_subsequence(expected, whole)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 1 << 30),
    bad=st.lists(st.tuples(st.integers(0, 30), MUTATIONS), max_size=6),
    cuts=st.lists(st.integers(0, 1 << 20), max_size=8),
)
def test_nmea_bulk_checks_agree_with_sentence_by_sentence(
    seed: int, bad: list[tuple[int, list[tuple[int, int, int]]]], cuts: list[int]
) -> None:
    # Many lines in one chunk take the bulk (numpy) checksum path; one byte at a time takes
    # the per-sentence path: results and counters must not differ.
    proto = next(p for p in PROTOCOLS if p.name == "nmea")
    rng = random.Random(seed)
    lines = [proto.frame(rng) for _ in range(rng.randint(8, 30))]
    for where, ops in bad:
        i = where % len(lines)
        lines[i] = _mutate(lines[i], ops)
    stream = b"".join(lines)
    whole, stats = _decode(proto, [stream])
    single, single_stats = _decode(proto, [stream[i : i + 1] for i in range(len(stream))])
    assert single == whole
    assert single_stats == stats
    assert _decode(proto, _split(stream, cuts)) == (whole, stats)


def test_out_of_range_dates_and_times_are_parse_errors() -> None:
    with pytest.raises(ParseError, match="date"):
        parse_nmea(nmea("GPZDA,201530.00,04,07,99999999999999999999,00,00"), STAMP)
    with pytest.raises(ParseError, match="zone"):
        parse_nmea(nmea("GPZDA,201530.00,04,07,2024,99,00"), STAMP)
    report = (
        b'{"type":"position_local","ts":1e305,"x":0,"y":0,"z":0,"std":0,'
        b'"roll":0,"pitch":0,"yaw":0,"status":0}'
    )
    with pytest.raises(ParseError, match="ts"):
        parse_waterlinked(report, STAMP)
