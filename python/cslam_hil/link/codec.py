"""The link's messages as bytes: closed sub-maps out; close requests, origins and the global
map in.

Every message starts with a version byte (:data:`VERSION`); all fields are little-endian.
A closed sub-map is the big one, and bandwidth is the budget on a radio link, so its local
state goes as float32 and its covariance as the float32 upper triangle (row by row,
``n (n + 1) / 2`` values for ``n`` states); what must survive exactly stays exact: the
sub-map's origin and origin covariance (float64, where a float32 would move a boat's
global pose by centimetres kilometres from the plane's origin), times (int64 ns), ids.
:func:`quantize` gives the :class:`ClosedSubmap` a receiver decodes, so the sender knows
bit for bit what the fusion node fuses.

Sub-map layout (``SUBMAP``)::

    u8 version  u8 vehicle_id  u32 sequence  u32 round  i64 opened_ns  i64 closed_ns
    u8 vehicle_state_dim  u16 n_state  u16 n_features  u8 flags  u8 reason_len
    reason[reason_len] (UTF-8)  f64 origin[3]  f64 origin_covariance[9]
    i32 feature_ids[n_features]  u8 confirmed[ceil(n_features / 8)] (bit i of byte i // 8)
    f32 state[n_state]  f32 covariance_upper[n_state (n_state + 1) / 2]

``round`` is the fusion round whose close request closed the sub-map (0: closed by the
boat's own policy). ``flags`` bit 0: ``feature_confirmed`` present (else empty).

Close request (``CLOSE_REQUEST``): ``u8 version  u32 round  i64 fusion_utc_ns``.
Origin (``ORIGIN``): ``u8 version  u8 vehicle_id  u32 submap  u32 round  f64 origin[3]
f64 covariance[9]`` (the fused origin of sub-map ``submap``, ENU, 3x3 row-major).

Global map (``GLOBAL_MAP``, the node's map after a fusion, for the boats to show)::

    u8 version  u32 round  i64 fusion_utc_ns  u32 n_features
    f32 position_enu_m[2 n_features] (x, y per feature)
    f32 covariance_m2[3 n_features] (xx, xy, yy per feature)

float32 is enough here (the map is displayed, not fused: at 10 km from the plane's origin a
float32 position is within 1 mm); 20 bytes a feature plus a 17-byte head.

Decoding checks every size and value and raises :class:`ValueError` saying what is wrong.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cslam_hil.messages import ClosedSubmap, OriginEvent

__all__ = [
    "VERSION",
    "CloseRequest",
    "GlobalMap",
    "Kind",
    "LinkMessage",
    "OriginUpdate",
    "SubmapMessage",
    "decode",
    "encode",
    "quantize",
]

VERSION = 1
_FEATURE_DIM = 2  # x, y of a point feature in the sub-map frame

_SUBMAP_HEAD = struct.Struct("<BBIIqqBHHBB")
_F64x12 = struct.Struct("<12d")
_CLOSE = struct.Struct("<BIq")
_ORIGIN = struct.Struct("<BBII12d")
_GLOBAL_MAP_HEAD = struct.Struct("<BIqI")
_MAX_MAP_FEATURES = 2**32 - 1
_I32_MIN, _I32_MAX = -(2**31), 2**31 - 1


class Kind(enum.IntEnum):
    """What a link message is (the transfer header's kind)."""

    SUBMAP = 1
    CLOSE_REQUEST = 2
    ORIGIN = 3
    GLOBAL_MAP = 4


@dataclass(frozen=True, slots=True)
class SubmapMessage:
    """A closed sub-map on its way to the fusion node."""

    submap: ClosedSubmap
    round: int = 0
    """Fusion round whose close request closed it; 0 when the boat's policy did."""


@dataclass(frozen=True, slots=True)
class CloseRequest:
    """The fusion node asks a boat to close its sub-map now (fusion round ``round``)."""

    round: int
    fusion_utc_ns: int


@dataclass(frozen=True, slots=True)
class OriginUpdate:
    """The fused origin of a boat's sub-map ``submap`` (ENU, yaw ccw from east)."""

    vehicle_id: int
    submap: int
    round: int
    origin: tuple[float, float, float]
    covariance: tuple[float, ...]  # 3x3 row-major

    def as_link_event(self) -> OriginEvent:
        """The event :meth:`cslam_hil.runtime.boat_core.BoatCore.on_link` applies."""
        return OriginEvent(self.submap, self.origin, self.covariance, self.round)


@dataclass(frozen=True, slots=True)
class GlobalMap:
    """The fusion node's global map after fusion round ``round`` (ENU plane, metres): for the
    boats to record and show, never to fuse (float32 on the link)."""

    round: int
    fusion_utc_ns: int
    positions_enu_m: tuple[float, ...]
    """x0, y0, x1, y1, ...: 2 values a feature."""
    covariances_m2: tuple[float, ...]
    """xx, xy, yy of each feature's 2x2 position covariance: 3 values a feature."""

    @property
    def num_features(self) -> int:
        return len(self.positions_enu_m) // 2

    def features(self) -> list[tuple[float, float, list[list[float]]]]:
        """(x, y, 2x2 covariance) per feature, as ``scene_update_features`` takes them."""
        p, c = self.positions_enu_m, self.covariances_m2
        return [
            (p[2 * k], p[2 * k + 1], [[c[3 * k], c[3 * k + 1]], [c[3 * k + 1], c[3 * k + 2]]])
            for k in range(self.num_features)
        ]

    @classmethod
    def from_features(
        cls,
        round: int,
        fusion_utc_ns: int,
        features: list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]],
    ) -> GlobalMap:
        """From (position (2,), covariance (2, 2)) pairs, rounded to float32 as the boats
        receive them (so the sender records what they get)."""
        n = len(features)
        pos = np.array([p for p, _ in features], dtype=np.float64).reshape(n, 2)
        cov = np.array([[P[0, 0], P[0, 1], P[1, 1]] for _, P in features], dtype=np.float64)
        return cls(
            round,
            fusion_utc_ns,
            tuple(_f32(pos.reshape(-1), "positions_enu_m").astype(np.float64).tolist()),
            tuple(_f32(cov.reshape(-1), "covariances_m2").astype(np.float64).tolist()),
        )


LinkMessage = SubmapMessage | CloseRequest | OriginUpdate | GlobalMap


def _u(value: int, bits: int, name: str) -> int:
    if not 0 <= value < 2**bits:
        raise ValueError(f"{name} must be in 0..{2**bits - 1}, got {value}")
    return value


def _finite64(values: tuple[float, ...] | list[float], n: int, name: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != n:
        raise ValueError(f"{name} must have {n} values, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} has non-finite values")
    return out


def _f32(values: npt.NDArray[np.float64], name: str) -> npt.NDArray[np.float32]:
    with np.errstate(over="ignore"):  # too large for float32: inf, refused just below
        out = values.astype("<f4")
    if not np.isfinite(out).all():
        raise ValueError(f"{name} has values that are not finite as float32")
    return out


def encode(message: LinkMessage) -> tuple[Kind, bytes]:
    """The message's kind and bytes; :class:`ValueError` for values the layout cannot
    carry (non-finite, out of range, inconsistent sizes)."""
    if isinstance(message, SubmapMessage):
        return Kind.SUBMAP, _encode_submap(message)
    if isinstance(message, CloseRequest):
        _u(message.round, 32, "round")
        return Kind.CLOSE_REQUEST, _CLOSE.pack(VERSION, message.round, message.fusion_utc_ns)
    if isinstance(message, OriginUpdate):
        origin = _finite64(message.origin, 3, "origin")
        cov = _finite64(message.covariance, 9, "covariance")
        return Kind.ORIGIN, _ORIGIN.pack(
            VERSION,
            _u(message.vehicle_id, 8, "vehicle_id"),
            _u(message.submap, 32, "submap"),
            _u(message.round, 32, "round"),
            *origin,
            *cov,
        )
    if isinstance(message, GlobalMap):
        return Kind.GLOBAL_MAP, _encode_global_map(message)
    raise TypeError(f"not a link message: {type(message).__name__}")


def _encode_global_map(m: GlobalMap) -> bytes:
    n = len(m.positions_enu_m) // 2
    if len(m.positions_enu_m) != 2 * n:
        raise ValueError(f"positions_enu_m has {len(m.positions_enu_m)} values, not 2 a feature")
    if len(m.covariances_m2) != 3 * n:
        raise ValueError(f"covariances_m2 has {len(m.covariances_m2)} values, expected {3 * n}")
    if n > _MAX_MAP_FEATURES:
        raise ValueError(f"a global map carries at most {_MAX_MAP_FEATURES} features")
    pos = _f32(np.asarray(m.positions_enu_m, dtype=np.float64), "positions_enu_m")
    cov = _f32(np.asarray(m.covariances_m2, dtype=np.float64), "covariances_m2")
    _check_map_covariances(cov)
    head = _GLOBAL_MAP_HEAD.pack(VERSION, _u(m.round, 32, "round"), m.fusion_utc_ns, n)
    return head + pos.tobytes() + cov.tobytes()


def _check_map_covariances(cov: npt.NDArray[np.float32]) -> None:
    c = cov.reshape(-1, 3)
    if (c[:, 0] < 0).any() or (c[:, 2] < 0).any():
        raise ValueError("global map covariance has a negative variance")


def _decode_global_map(data: bytes) -> GlobalMap:
    if len(data) < _GLOBAL_MAP_HEAD.size:
        raise ValueError(
            f"global map is {len(data)} bytes, shorter than its {_GLOBAL_MAP_HEAD.size}-byte head"
        )
    _, rnd, utc, n = _GLOBAL_MAP_HEAD.unpack_from(data)
    expected = _GLOBAL_MAP_HEAD.size + 20 * n
    if len(data) != expected:
        raise ValueError(f"global map of {n} features is {expected} bytes, got {len(data)}")
    off = _GLOBAL_MAP_HEAD.size
    pos = np.frombuffer(data, dtype="<f4", count=2 * n, offset=off)
    cov = np.frombuffer(data, dtype="<f4", count=3 * n, offset=off + 8 * n)
    if not (np.isfinite(pos).all() and np.isfinite(cov).all()):
        raise ValueError("global map has non-finite values")
    _check_map_covariances(cov)
    return GlobalMap(
        rnd,
        utc,
        tuple(pos.astype(np.float64).tolist()),
        tuple(cov.astype(np.float64).tolist()),
    )


def _encode_submap(message: SubmapMessage) -> bytes:
    c = message.submap
    n = len(c.state)
    nf = len(c.feature_ids)
    if n != c.vehicle_state_dim + _FEATURE_DIM * nf:
        raise ValueError(
            f"state has {n} values, expected vehicle_state_dim {c.vehicle_state_dim} + "
            f"{_FEATURE_DIM} x {nf} features"
        )
    if len(c.covariance) != n * n:
        raise ValueError(f"covariance has {len(c.covariance)} values, expected {n * n}")
    if c.feature_confirmed and len(c.feature_confirmed) != nf:
        raise ValueError(f"feature_confirmed has {len(c.feature_confirmed)} values, expected {nf}")
    if any(not _I32_MIN <= i <= _I32_MAX for i in c.feature_ids):
        raise ValueError("feature_ids must fit in int32")
    reason = c.reason.encode()
    head = _SUBMAP_HEAD.pack(
        VERSION,
        _u(c.vehicle_id, 8, "vehicle_id"),
        _u(c.sequence, 32, "sequence"),
        _u(message.round, 32, "round"),
        c.opened_ns,
        c.closed_ns,
        _u(c.vehicle_state_dim, 8, "vehicle_state_dim"),
        _u(n, 16, "state size"),
        _u(nf, 16, "feature count"),
        1 if c.feature_confirmed else 0,
        _u(len(reason), 8, "reason length"),
    )
    origin = _F64x12.pack(
        *_finite64(c.origin, 3, "origin"), *_finite64(c.origin_covariance, 9, "origin_covariance")
    )
    ids = np.asarray(c.feature_ids, dtype="<i4").tobytes()
    bits = np.packbits(
        np.asarray(c.feature_confirmed or [False] * nf, dtype=bool), bitorder="little"
    )
    state = _f32(np.asarray(c.state, dtype=np.float64), "state")
    P = np.asarray(c.covariance, dtype=np.float64).reshape(n, n)
    upper = _f32(P[np.triu_indices(n)], "covariance")
    return b"".join((head, reason, origin, ids, bits.tobytes(), state.tobytes(), upper.tobytes()))


def decode(kind: int, data: bytes) -> LinkMessage:
    """The message of ``kind`` in ``data``; :class:`ValueError` saying what is wrong."""
    if not data:
        raise ValueError("empty message")
    if data[0] != VERSION:
        raise ValueError(f"message version {data[0]}, this link speaks {VERSION}")
    if kind == Kind.SUBMAP:
        return _decode_submap(data)
    if kind == Kind.CLOSE_REQUEST:
        if len(data) != _CLOSE.size:
            raise ValueError(f"close request is {len(data)} bytes, expected {_CLOSE.size}")
        _, rnd, utc = _CLOSE.unpack(data)
        return CloseRequest(rnd, utc)
    if kind == Kind.ORIGIN:
        if len(data) != _ORIGIN.size:
            raise ValueError(f"origin update is {len(data)} bytes, expected {_ORIGIN.size}")
        _, vid, submap, rnd, *values = _ORIGIN.unpack(data)
        origin = _finite64(values[:3], 3, "origin")
        cov = _finite64(values[3:], 9, "covariance")
        return OriginUpdate(vid, submap, rnd, (origin[0], origin[1], origin[2]), cov)
    if kind == Kind.GLOBAL_MAP:
        return _decode_global_map(data)
    raise ValueError(f"unknown message kind {kind}")


def _decode_submap(data: bytes) -> SubmapMessage:
    if len(data) < _SUBMAP_HEAD.size:
        raise ValueError(
            f"sub-map is {len(data)} bytes, shorter than its {_SUBMAP_HEAD.size}-byte head"
        )
    (_, vid, seq, rnd, opened, closed, vdim, n, nf, flags, rlen) = _SUBMAP_HEAD.unpack_from(data)
    if n != vdim + _FEATURE_DIM * nf:
        raise ValueError(f"sub-map state size {n} != {vdim} + {_FEATURE_DIM} x {nf} features")
    if flags & ~1:
        raise ValueError(f"unknown sub-map flags 0x{flags:02x}")
    nbits = (nf + 7) // 8
    expected = (
        _SUBMAP_HEAD.size + rlen + _F64x12.size + 4 * nf + nbits + 4 * n + 4 * (n * (n + 1) // 2)
    )
    if len(data) != expected:
        raise ValueError(
            f"sub-map of {n} states and {nf} features is {expected} bytes, got {len(data)}"
        )
    off = _SUBMAP_HEAD.size
    try:
        reason = data[off : off + rlen].decode()
    except UnicodeDecodeError:
        raise ValueError("sub-map reason is not UTF-8") from None
    off += rlen
    values = _F64x12.unpack_from(data, off)
    off += _F64x12.size
    origin = _finite64(values[:3], 3, "origin")
    origin_cov = _finite64(values[3:], 9, "origin_covariance")
    ids = np.frombuffer(data, dtype="<i4", count=nf, offset=off)
    off += 4 * nf
    bits = np.frombuffer(data, dtype=np.uint8, count=nbits, offset=off)
    off += nbits
    confirmed = np.unpackbits(bits, count=nf, bitorder="little").astype(bool).tolist()
    state = np.frombuffer(data, dtype="<f4", count=n, offset=off)
    off += 4 * n
    upper = np.frombuffer(data, dtype="<f4", count=n * (n + 1) // 2, offset=off)
    if not (np.isfinite(state).all() and np.isfinite(upper).all()):
        raise ValueError("sub-map state or covariance has non-finite values")
    P = np.zeros((n, n), dtype=np.float64)
    iu = np.triu_indices(n)
    P[iu] = upper
    P.T[iu] = upper
    submap = ClosedSubmap(
        vehicle_id=vid,
        sequence=seq,
        opened_ns=opened,
        closed_ns=closed,
        origin=(origin[0], origin[1], origin[2]),
        origin_covariance=origin_cov,
        state=tuple(state.astype(np.float64).tolist()),
        covariance=tuple(P.reshape(-1).tolist()),
        feature_ids=tuple(int(i) for i in ids.tolist()),
        reason=reason,
        feature_confirmed=tuple(bool(b) for b in confirmed) if flags & 1 else (),
        vehicle_state_dim=vdim,
    )
    return SubmapMessage(submap, rnd)


def quantize(submap: ClosedSubmap) -> ClosedSubmap:
    """``submap`` as the fusion node receives it: state and covariance through float32, the
    covariance symmetric from its upper triangle; everything else unchanged."""
    message = decode(Kind.SUBMAP, encode(SubmapMessage(submap))[1])
    assert isinstance(message, SubmapMessage)
    return message.submap
