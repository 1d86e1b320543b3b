"""The record of every published estimate: ``cslam.Estimate`` on ``/estimate``, protobuf.

The daemon publishes some 60 estimates a second. As JSON text each cost more than the
rest of its publication together (writing 30 doubles as shortest decimals); here the
doubles are copied as they are, into a protobuf message with its descriptor as the MCAP
schema, so any protobuf reader (the ``mcap`` project's decoder, Foxglove's plots, whose
message paths name the same fields) reads it from the file alone. Recordings made before
hold the same fields as JSON; :func:`estimate_document` gives either as one document.

Fields, as the JSON records had them: ``time_ns`` (the filter's measurement time, host
monotonic), ``time_utc_ns`` (the same instant in UTC), ``submap``, ``pose_local`` and
``covariance_local`` (x, y, yaw in the sub-map and its 3x3 row-major covariance),
``pose_global`` and ``covariance_pose`` (in the plane, ENU), ``origin`` (the sub-map's
origin in the plane), ``num_features``, ``velocity_body_mps`` (forward, port),
``degraded`` and ``trigger`` (the sensor whose update caused it; empty for the rate
timer). The encoder writes what protobuf's own serializer writes (fields in number order,
doubles packed, zero values left out), checked against it in the tests.
"""

from __future__ import annotations

import json
import struct
from typing import Any

from cslam_hil.messages import EstimateOut
from cslam_hil.recording.proto_schema import FieldType, flat_message

__all__ = ["ESTIMATE_SCHEMA", "SCHEMA_NAME", "encode_estimate", "estimate_document"]

SCHEMA_NAME = "cslam.Estimate"

_F = FieldType
# (name, type, repeated), numbered from 1 in this order (the encoder's order too).
_FIELDS = (
    ("time_ns", _F.TYPE_INT64, False),
    ("time_utc_ns", _F.TYPE_INT64, False),
    ("submap", _F.TYPE_INT64, False),
    ("pose_local", _F.TYPE_DOUBLE, True),
    ("covariance_local", _F.TYPE_DOUBLE, True),
    ("pose_global", _F.TYPE_DOUBLE, True),
    ("covariance_pose", _F.TYPE_DOUBLE, True),
    ("origin", _F.TYPE_DOUBLE, True),
    ("num_features", _F.TYPE_INT64, False),
    ("velocity_body_mps", _F.TYPE_DOUBLE, True),
    ("degraded", _F.TYPE_BOOL, False),
    ("trigger", _F.TYPE_STRING, False),
)
_REPEATED = tuple(name for name, _, repeated in _FIELDS if repeated)


ESTIMATE_SCHEMA, _EstimateRecord = flat_message(SCHEMA_NAME, _FIELDS)

_DOUBLES = [struct.Struct(f"<{n}d") for n in range(10)]  # packed doubles, by count


def _varint(value: int) -> bytes:
    """A protobuf varint; a negative int64 as its 64-bit two's complement (10 bytes)."""
    if value < 0:
        value += 1 << 64
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _packed(number: int, values: tuple[float, ...]) -> bytes:
    n = len(values)
    if n == 0:
        return b""
    # Tag (wire type 2) and length fit a byte each for the field numbers and sizes here.
    return bytes((number << 3 | 2, 8 * n)) + _DOUBLES[n].pack(*values)


def _int(number: int, value: int) -> bytes:
    return bytes((number << 3,)) + _varint(value) if value else b""


def encode_estimate(est: EstimateOut) -> bytes:
    """``est`` as a ``cslam.Estimate`` message (see the module docstring)."""
    trigger = est.trigger_sensor.encode()
    return b"".join(
        (
            _int(1, est.time_ns),
            _int(2, est.time_utc_ns),
            _int(3, est.submap),
            _packed(4, est.pose_local),
            _packed(5, est.covariance_local),
            _packed(6, est.pose),
            _packed(7, est.covariance),
            _packed(8, est.origin),
            _int(9, est.num_features),
            _packed(10, est.velocity_body_mps),
            b"\x58\x01" if est.degraded else b"",
            b"\x62" + _varint(len(trigger)) + trigger if trigger else b"",
        )
    )


def estimate_document(message_encoding: str, data: bytes) -> dict[str, Any]:
    """A ``/estimate`` record as the document of its fields (lists for the repeated ones),
    whether it is protobuf or JSON (recordings made before); ValueError when it parses as
    neither."""
    if message_encoding == "json":
        doc = json.loads(data)
        if not isinstance(doc, dict):
            raise ValueError("a JSON estimate that is not an object")
        return doc
    if message_encoding != "protobuf":
        raise ValueError(f"estimate records of encoding {message_encoding!r} are unknown")
    msg = _EstimateRecord()
    try:
        msg.ParseFromString(data)
    except Exception as exc:  # protobuf's DecodeError
        raise ValueError(f"a cslam.Estimate record does not parse: {exc}") from exc
    doc = {name: getattr(msg, name) for name, _, _ in _FIELDS}
    for name in _REPEATED:
        doc[name] = list(doc[name])
    return doc
