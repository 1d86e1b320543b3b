"""Fast construction of frozen slotted message dataclasses in hot parser loops.

A frozen dataclass's generated ``__init__`` sets every field through
``object.__setattr__(self, name, value)``, which dominates the cost of building a message
with twenty fields at NMEA rates. :func:`constructor` generates, once per class, a function
with the same keyword-only signature and defaults that stores each field through its slot
descriptor directly. The result is an ordinary instance of the class (equal, hashable,
frozen as usual); classes with ``__post_init__`` are refused.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


def constructor(cls: type[T]) -> Callable[..., T]:
    """A keyword-only constructor of ``cls`` equivalent to ``cls(**kwargs)``."""
    if not dataclasses.is_dataclass(cls) or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__name__} is not a slotted dataclass")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has __post_init__")
    fields = dataclasses.fields(cls)
    env: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    params = []
    body = ["    o = _new(_cls)"]
    for i, f in enumerate(fields):
        owner = next(c for c in cls.__mro__ if f.name in c.__dict__)
        env[f"_set{i}"] = owner.__dict__[f.name].__set__
        if f.default is not dataclasses.MISSING:
            env[f"_default{i}"] = f.default
            params.append(f"{f.name}=_default{i}")
        elif f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name} has a default factory")
        else:
            params.append(f.name)
        body.append(f"    _set{i}(o, {f.name})")
    src = f"def make(*, {', '.join(params)}):\n" + "\n".join(body) + "\n    return o\n"
    exec(src, env)  # generated like dataclasses' own __init__
    make: Callable[..., T] = env["make"]
    make.__doc__ = f"Build a {cls.__name__} (fast path of {cls.__name__}(**kwargs))."
    return make
