"""JSON text of the boat's records, built for speed where a sensor's rate makes it count.

``jsonable`` is the careful conversion (NaN -> null, arrays -> lists, enums -> values,
dataclasses -> objects); the other functions write the same text as ``json`` would of that
conversion, faster: ``batch_json`` for a batch of decoded messages, ``estimate_json`` for
a publication.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cslam_hil.messages import EstimateOut

__all__ = [
    "batch_json",
    "encode_json",
    "estimate_json",
    "field_names",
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
