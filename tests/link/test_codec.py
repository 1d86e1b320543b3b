"""The link's message codec: layouts, exact round trips after quantization, clear errors."""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from cslam_hil.link.codec import (
    VERSION,
    CloseRequest,
    Kind,
    OriginUpdate,
    SubmapMessage,
    decode,
    encode,
    quantize,
)
from cslam_hil.messages import ClosedSubmap, OriginEvent, link_event_json


def _submap(nf: int = 1, seed: int = 0) -> ClosedSubmap:
    rng = np.random.default_rng(seed)
    n = 3 + 2 * nf
    A = rng.normal(size=(n, n))
    return ClosedSubmap(
        vehicle_id=7,
        sequence=3,
        opened_ns=1_000,
        closed_ns=-5,
        origin=(1234.5678901234, -0.1, 3.0),
        origin_covariance=tuple((np.eye(3) * 0.01 + 1e-17).reshape(-1)),
        state=tuple(rng.normal(size=n) * 100.0),
        covariance=tuple((A @ A.T).reshape(-1)),
        feature_ids=tuple(range(10, 10 + nf)),
        reason="fusion",
        feature_confirmed=tuple(i % 3 != 0 for i in range(nf)),
        vehicle_state_dim=3,
    )


def test_submap_layout_is_the_documented_one() -> None:
    c = _submap(nf=1)
    kind, data = encode(SubmapMessage(c, round=9))
    assert kind is Kind.SUBMAP
    # head 33 + "fusion" 6 + 12 f64 + 1 i32 id + 1 bitmap byte + 5 f32 + 15 f32 (upper 5x5)
    assert len(data) == 33 + 6 + 96 + 4 + 1 + 20 + 60
    assert struct.unpack_from("<BBIIqqBHHBB", data) == (VERSION, 7, 3, 9, 1000, -5, 3, 5, 1, 1, 6)
    assert data[33:39] == b"fusion"
    assert struct.unpack_from("<3d", data, 39) == c.origin  # float64: exact
    assert struct.unpack_from("<i", data, 135) == (10,)
    assert data[139] == 0b0  # feature 0: i % 3 == 0 -> not confirmed
    state = struct.unpack_from("<5f", data, 140)
    assert state == tuple(float(np.float32(v)) for v in c.state)
    P = np.asarray(c.covariance).reshape(5, 5)
    upper = struct.unpack_from("<15f", data, 160)
    assert upper[:5] == tuple(float(np.float32(v)) for v in P[0])  # row 0 of the triangle
    assert upper[5:9] == tuple(float(np.float32(v)) for v in P[1, 1:])


def test_submap_round_trip_is_the_quantized_submap_bit_for_bit() -> None:
    c = _submap(nf=40, seed=1)
    message = decode(*encode(SubmapMessage(c, round=2)))
    assert isinstance(message, SubmapMessage)
    q = quantize(c)
    assert message == SubmapMessage(q, 2)
    assert q.origin == c.origin
    assert q.origin_covariance == c.origin_covariance
    assert q.feature_ids == c.feature_ids
    assert q.feature_confirmed == c.feature_confirmed
    state, state32 = np.asarray(c.state), np.asarray(q.state)
    assert np.all(np.abs(state32 - state) <= np.abs(state) * 2.0**-24)  # float32 rounding
    assert np.abs(state32 - state).max() > 0
    P32 = q.covariance_array
    assert np.array_equal(P32, P32.T)
    # The quantized covariance rounds each entry of the (symmetric) original once.
    P = c.covariance_array
    assert np.all(np.abs(P32 - P) <= np.abs(P) * 2.0**-24)
    # Encoding it again changes nothing: quantization is idempotent.
    assert quantize(q) == q


def test_real_submaps_round_trip(real_submaps: list[tuple[int, ClosedSubmap]]) -> None:
    for _, c in real_submaps:
        kind, data = encode(SubmapMessage(c, 1))
        n = len(c.state)
        assert len(data) == 33 + len(c.reason) + 96 + 4 * len(c.feature_ids) + (
            len(c.feature_ids) + 7
        ) // 8 + 4 * n + 2 * n * (n + 1)
        got = decode(kind, data)
        assert isinstance(got, SubmapMessage)
        assert got.submap == quantize(c)


def test_empty_feature_confirmed_and_no_features_round_trip() -> None:
    c = dataclasses.replace(
        _submap(nf=0), feature_confirmed=(), reason="", covariance=tuple(np.eye(3).reshape(-1))
    )
    got = decode(*encode(SubmapMessage(c)))
    assert isinstance(got, SubmapMessage)
    assert got.submap.feature_confirmed == ()
    assert got.submap.state == tuple(float(np.float32(v)) for v in c.state)


def test_small_messages_round_trip_exactly() -> None:
    req = CloseRequest(round=4_000_000_000, fusion_utc_ns=-(2**62))
    assert decode(*encode(req)) == req
    origin = OriginUpdate(3, 12, 5, (1e6 + 1e-9, -2.5, math.pi), tuple(float(i) for i in range(9)))
    kind, data = encode(origin)
    assert kind is Kind.ORIGIN
    assert len(data) == 1 + 1 + 4 + 4 + 96
    assert decode(kind, data) == origin
    event = origin.as_link_event()
    assert event == OriginEvent(12, (1e6 + 1e-9, -2.5, math.pi), origin.covariance, round=5)
    assert link_event_json(event) == {
        "kind": "origin",
        "submap": 12,
        "origin": [1e6 + 1e-9, -2.5, math.pi],
        "covariance": [float(i) for i in range(9)],
        "round": 5,
    }


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d[:20], "shorter than its 33-byte head"),
        (lambda d: d[:-1], "is 220 bytes, got 219"),
        (lambda d: d + b"\0", "is 220 bytes, got 221"),
        (lambda d: bytes([9]) + d[1:], "version 9"),
        (lambda d: d[:26] + bytes([4]) + d[27:], "state size"),  # vehicle_state_dim 4
        (lambda d: d[:31] + bytes([2]) + d[32:], "unknown sub-map flags"),
        (lambda d: d[:33] + b"\xff" + d[34:], "not UTF-8"),
        (lambda d: d[:140] + struct.pack("<f", math.nan) + d[144:], "non-finite"),
        (lambda d: d[:39] + struct.pack("<d", math.inf) + d[47:], "non-finite"),
    ],
)
def test_bad_submap_bytes_raise_a_clear_error(mutate: object, message: str) -> None:
    _, data = encode(SubmapMessage(_submap(nf=1)))
    with pytest.raises(ValueError, match=message):
        decode(Kind.SUBMAP, mutate(data))  # type: ignore[operator]


def test_bad_small_messages_and_kinds_raise() -> None:
    _, data = encode(CloseRequest(1, 2))
    with pytest.raises(ValueError, match="close request is 12 bytes, expected 13"):
        decode(Kind.CLOSE_REQUEST, data[:-1])
    with pytest.raises(ValueError, match="origin update is"):
        decode(Kind.ORIGIN, data)
    with pytest.raises(ValueError, match="unknown message kind 42"):
        decode(42, data)
    with pytest.raises(ValueError, match="empty"):
        decode(Kind.ORIGIN, b"")


def test_values_the_layout_cannot_carry_are_refused_on_encode() -> None:
    c = _submap(nf=1)
    with pytest.raises(ValueError, match="not finite as float32"):
        encode(SubmapMessage(dataclasses.replace(c, state=(1e39, *c.state[1:]))))
    with pytest.raises(ValueError, match="covariance has 24 values, expected 25"):
        encode(SubmapMessage(dataclasses.replace(c, covariance=c.covariance[:-1])))
    with pytest.raises(ValueError, match=r"vehicle_id must be in 0\.\.255"):
        encode(SubmapMessage(dataclasses.replace(c, vehicle_id=300)))
    with pytest.raises(ValueError, match="state has 5 values"):
        encode(SubmapMessage(dataclasses.replace(c, feature_ids=(1, 2))))
    with pytest.raises(ValueError, match="origin has non-finite"):
        encode(OriginUpdate(1, 1, 1, (math.nan, 0.0, 0.0), (0.0,) * 9))
