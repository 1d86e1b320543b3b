"""Equality for messages that hold numpy arrays.

A dataclass's generated ``__eq__`` compares field tuples, which is ambiguous for numpy
arrays; messages with array fields use :func:`fields_equal` instead, so a replay can be
checked message by message with ``==``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


def fields_equal(a: Any, b: Any) -> bool:
    """True when ``a`` and ``b`` are the same message type with equal fields (NaN == NaN)."""
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):
        x = getattr(a, f.name)
        y = getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not (isinstance(x, np.ndarray) and isinstance(y, np.ndarray)):
                return False
            if x.shape != y.shape or x.dtype != y.dtype:
                return False
            if not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"):
                return False
        elif x != y:
            return False
    return True


def frozen_array(values: Any, dtype: Any) -> np.ndarray[Any, Any]:
    """A read-only array, so a frozen message cannot be changed through its arrays."""
    out = np.array(values, dtype=dtype)
    out.setflags(write=False)
    return out
