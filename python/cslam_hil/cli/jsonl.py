"""Messages as JSON objects: ``{"type": class name, field: value, ...}``, one per line.

Enums print as their values, arrays and tuples as lists, NaN and infinities as null, bytes as
hex, so every line is strict JSON.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from typing import Any

from cslam_hil.recording.json_text import field_names

__all__ = ["jsonable", "message_json", "report_json"]


def jsonable(value: Any) -> Any:
    """A JSON-ready copy of a message field value."""
    # Exact type checks first: this runs for every field of every message a log holds.
    t = type(value)
    if t is float:
        return value if math.isfinite(value) else None
    if t is int or t is str or t is bool or value is None:
        return value
    if t is tuple or t is list:
        return [jsonable(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).hex()
    if isinstance(value, (tuple, list)):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if tolist is not None:
        return jsonable(tolist())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return str(value)


def message_json(message: Any, stamps: bool = True) -> dict[str, Any]:
    """``{"type": class name, field: value, ...}`` for one message."""
    cls = type(message)
    out: dict[str, Any] = {"type": cls.__name__}
    for name in field_names(cls):
        if not stamps and (name == "host_mono_ns" or name == "host_utc_ns"):
            continue
        out[name] = jsonable(getattr(message, name))
    return out


def report_json(report: Any) -> str:
    """A command's ``--json`` report as strict JSON text: a non-finite number (an error
    that diverged, a rate over no time) is ``null``, never ``Infinity`` or ``NaN``, which
    JSON does not have and strict parsers refuse."""
    return json.dumps(jsonable(report), indent=2, allow_nan=False)
