"""JSON text of the boat's records, built for speed where a sensor's rate makes it count.

``jsonable`` is the careful conversion (NaN -> null, arrays -> lists, enums -> values,
dataclasses -> objects); the other functions write the same text as ``json`` would of that
conversion, faster: ``batch_json`` for a batch of decoded messages.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from typing import Any

import numpy as np

__all__ = [
    "batch_json",
    "encode_json",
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
