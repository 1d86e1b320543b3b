"""JSON text of the boat's records, built for speed where a sensor's rate makes it count.

``jsonable`` is the careful conversion (NaN -> null, arrays -> lists, enums -> values,
dataclasses -> objects); the other functions write the same text as ``json`` would of that
conversion, faster: ``batch_json`` for a batch of decoded messages,
``imu_batch_columns_json`` for the frames of a high-rate IMU.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cslam_hil.messages import EstimateOut, ImuBatch, ImuSample
from cslam_hil.messages.imu import STANDARD_GRAVITY_MPS2

__all__ = [
    "batch_json",
    "encode_json",
    "estimate_json",
    "field_names",
    "imu_batch_columns",
    "imu_batch_columns_json",
    "jsonable",
]

encode_json = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def jsonable(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return [v if math.isfinite(v) else None for v in value.tolist()]
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return [jsonable(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    return str(value)


def field_names(cls: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    return names


def _enum_value(value: object) -> object:
    if isinstance(value, enum.Enum):
        return value.value
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


# Enums (a DVL's frame, a heading's reference) as their values within the encoder's one
# pass; before, every batch holding one failed and was converted value by value.
_ENCODE_BATCH_JSON = json.JSONEncoder(
    separators=(",", ":"), allow_nan=False, default=_enum_value
).encode


def batch_json(obj: dict[str, Any], columns: dict[str, list[Any]]) -> str:
    """A decoded batch record ``{**obj, "fields": columns}`` as JSON text: what the careful
    conversion (``jsonable`` of every value: NaN -> null, arrays -> lists, enums -> their
    values) gives, taking the encoder's one pass when it can (no NaN, no arrays)."""
    try:
        return _ENCODE_BATCH_JSON({**obj, "fields": columns})
    except (TypeError, ValueError):  # arrays, NaN: the careful conversion
        return json.dumps(
            {**obj, "fields": {n: [jsonable(v) for v in c] for n, c in columns.items()}},
            separators=(",", ":"),
            allow_nan=False,
        )


_TRIPLE = "[%r,%r,%r]"
# "[true,false,true]" for the axis bits 0..7 (x, y, z valid).
_BITS_JSON = tuple(
    "[" + ",".join("true" if s >> k & 1 else "false" for k in range(3)) + "]" for s in range(8)
)


def _bits(mask: int) -> list[bool]:
    return [bool(mask & 1), bool(mask & 2), bool(mask & 4)]


def imu_batch_columns(batches: Sequence[ImuBatch]) -> dict[str, list[Any]]:
    """The frames of ``batches`` as the columns of their ``ImuSample`` messages (field ->
    the frames' values, lists for tuples), the reference of ``imu_batch_columns_json``."""
    samples = [s for b in batches for s in b.samples()]
    names = [n for n in field_names(ImuSample) if n != "sensor"]
    return {
        n: [list(v) if isinstance(v, tuple) else v for v in (getattr(s, n) for s in samples)]
        for n in names
    }


def imu_batch_columns_json(batches: Sequence[ImuBatch]) -> str:
    """``imu_batch_columns(batches)`` as compact JSON text, the same characters as
    ``batch_json`` writes for the per-frame messages (NaN and infinities as null).

    Written column by column with %-formatting and join instead of building the lists of
    lists first and walking them with the encoder: for a 1 kHz unit's 100-frame records
    that halves the cost (what remains is mostly Python's float repr, the same digits the
    encoder writes). All batches are of one sensor: one kind of rotation, accelerometers
    or not. Non-finite values (a decoder normally drops such frames) take the careful
    conversion.
    """
    full = [b for b in batches if len(b)]
    n = sum(len(b) for b in full)
    accel = bool(full) and full[0].acceleration_g is not None
    # Finite values (float32 from a device) cannot overflow a double sum: it is finite iff
    # they all are.
    total = sum([sum(c) for b in full for c in b.rotation])
    if accel:
        total += sum([sum(c) for b in full for c in b.acceleration_g or ()])
    if n == 0 or not math.isfinite(total):
        columns = imu_batch_columns(batches)
        return encode_json({k: [jsonable(v) for v in c] for k, c in columns.items()})
    rot_text = ",".join([_TRIPLE % t for b in full for t in zip(*b.rotation, strict=True)])
    nulls = ",".join(["null"] * n)
    valid = [v for b in full for v in b.valid]
    if accel:
        g = STANDARD_GRAVITY_MPS2
        accel_text = ",".join(
            [
                _TRIPLE % (x * g, y * g, z * g)
                for b in full
                for x, y, z in zip(*(b.acceleration_g or ((), (), ())), strict=True)
            ]
        )
        accel_valid = ",".join([_BITS_JSON[v >> 4 & 7] for v in valid])
    else:
        accel_text = accel_valid = nulls
    texts: dict[str | int | None, str] = {}  # a source's name or a device stamp, once

    def per_frame(value: str | int | None) -> str:
        text = texts.get(value)
        if text is None:
            text = texts[value] = encode_json(value)
        return text

    mono = ",".join([",".join([str(b.host_mono_ns)] * len(b)) for b in full])
    utc = ",".join([",".join([str(b.host_utc_ns)] * len(b)) for b in full])
    device = ",".join([",".join([per_frame(b.device_ns)] * len(b)) for b in full])
    source = ",".join([",".join([per_frame(b.source)] * len(b)) for b in full])
    delta = full[0].delta
    parts = (
        ("host_mono_ns", mono),
        ("host_utc_ns", utc),
        ("device_ns", device),
        ("angular_rate_radps", nulls if delta else rot_text),
        ("delta_angle_rad", rot_text if delta else nulls),
        ("acceleration_mps2", accel_text),
        ("gyro_valid", ",".join([_BITS_JSON[v & 7] for v in valid])),
        ("accel_valid", accel_valid),
        ("status", ",".join([str(s) for b in full for s in b.status])),
        ("sequence", ",".join([str(s) for b in full for s in b.sequence])),
        ("missed_before", ",".join([str(m) for b in full for m in b.missed_before])),
        ("temperature_c", ",".join([repr(t) for b in full for t in b.temperature_c])),
        ("source", source),
    )
    return "{" + ",".join([f'"{name}":[{text}]' for name, text in parts]) + "}"


_FLOAT_REPR = float.__repr__  # what the encoder writes for a float (a numpy float64 too)


def _floats(values: Sequence[float]) -> str:
    return "[" + ",".join(map(_FLOAT_REPR, values)) + "]"


def estimate_json(est: EstimateOut) -> str:
    """The ``/estimate`` record of a publication: the text ``encode_json`` gives for its
    object (same keys, same order, same digits), formatted directly. Written 60 times a
    second or more (every update of GNSS, heading and laser, and the pose timer), where the
    encoder's walk of forty floats in nested tuples was a visible share of the daemon's
    CPU. A non-finite value takes the encoder, which refuses it as it always did."""
    floats = (
        *est.pose_local,
        *est.covariance_local,
        *est.pose,
        *est.covariance,
        *est.origin,
        *est.velocity_body_mps,
    )
    try:
        finite = math.isfinite(math.fsum(floats))
    except (OverflowError, ValueError):  # a sum past 1e308, or infinities of both signs
        finite = False
    if not finite:
        return encode_json(_estimate_object(est))
    return (
        f'{{"time_ns":{int(est.time_ns)},"time_utc_ns":{int(est.time_utc_ns)},'
        f'"submap":{int(est.submap)},"pose_local":{_floats(est.pose_local)},'
        f'"covariance_local":{_floats(est.covariance_local)},'
        f'"pose_global":{_floats(est.pose)},"covariance_pose":{_floats(est.covariance)},'
        f'"origin":{_floats(est.origin)},"num_features":{int(est.num_features)},'
        f'"velocity_body_mps":{_floats(est.velocity_body_mps)},'
        f'"degraded":{"true" if est.degraded else "false"},'
        f'"trigger":{encode_json(est.trigger_sensor)}}}'
    )


def _estimate_object(est: EstimateOut) -> dict[str, Any]:
    """The ``/estimate`` object (the reference of :func:`estimate_json`)."""
    return {
        "time_ns": est.time_ns,
        "time_utc_ns": est.time_utc_ns,
        "submap": est.submap,
        # Tuples are JSON arrays (the encoder writes them as lists).
        "pose_local": est.pose_local,
        "covariance_local": est.covariance_local,
        "pose_global": est.pose,
        "covariance_pose": est.covariance,
        "origin": est.origin,
        "num_features": est.num_features,
        "velocity_body_mps": est.velocity_body_mps,
        "degraded": est.degraded,
        "trigger": est.trigger_sensor,
    }
