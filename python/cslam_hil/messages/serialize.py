"""Messages as plain JSON-ready dictionaries (``cslam-hil decode`` output, logs, tests).

``to_dict(msg)`` gives ``{"type": "GpsFix", "lat_deg": ..., ...}``: every dataclass field
by name; enums by value; numpy arrays and tuples as lists; nested dataclasses (PD0 leaders)
as dictionaries; non-finite floats as None, since JSON has no NaN.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

import numpy as np

__all__ = ["to_dict"]


def _plain(value: Any) -> Any:
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, enum.Enum):
        return _plain(value.value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "f":
            return (
                [_plain(float(v)) for v in value.ravel()]
                if value.ndim == 1
                else [_plain(row) for row in value]
            )
        return value.tolist()
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    raise TypeError(f"cannot serialize {type(value).__name__}")


def to_dict(message: Any) -> dict[str, Any]:
    """A message as a dictionary with its class name under ``type``."""
    if not dataclasses.is_dataclass(message) or isinstance(message, type):
        raise TypeError("not a message dataclass")
    out: dict[str, Any] = {"type": type(message).__name__}
    out.update(_plain(message))
    return out
