"""JSON text of the boat's records, built for speed where a sensor's rate makes it count.

``jsonable`` is the careful conversion (NaN -> null, arrays -> lists, enums -> values,
dataclasses -> objects); the other functions write the same text as ``json`` would of that
conversion, faster: ``ranges_json_text`` for a scanner's ranges, ``batch_json`` for a
batch of decoded messages, ``imu_batch_columns_json`` for the frames of a high-rate IMU.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from cslam_hil.messages import ImuBatch, ImuSample
from cslam_hil.messages.imu import STANDARD_GRAVITY_MPS2

__all__ = [
    "batch_json",
    "encode_json",
    "field_names",
    "imu_batch_columns",
    "imu_batch_columns_json",
    "jsonable",
    "ranges_json_text",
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


def _ranges_json(ranges: Any) -> list[float | None]:
    # Millimetres are the scanners' resolution; short decimals also encode much faster.
    a = np.round(np.asarray(ranges, dtype=np.float64), 4)
    out: list[float | None] = a.tolist()
    if not np.isfinite(a).all():
        out = [v if v - v == 0.0 else None for v in a.tolist()]
    return out


_SPACE, _COMMA, _DOT, _ZERO = 32, 44, 46, 48
_MAX_TENTHS_MM = 10**15  # 100 km: beyond it (or negative) the general path


def ranges_json_text(ranges: Any) -> str:
    """``_ranges_json(ranges)`` as JSON text, built with array operations.

    The numbers are written as fixed-width decimals with four places (``"  5.1230"``,
    JSON allows the padding), which parse to exactly the floats ``_ranges_json`` gives
    (``round(r * 1e4) / 1e4`` is the double nearest the decimal); non-finite ranges are
    ``null``. Encoding a 541-beam scan this way costs a few percent of ``json``'s
    shortest-repr conversion of every float, the largest single cost of a 25 Hz scanner.
    Negative, negative-zero and huge values take the general path.
    """
    a = np.asarray(ranges, dtype=np.float64).reshape(-1)
    n = a.shape[0]
    finite = np.isfinite(a)
    q = np.rint(np.where(finite, a, 0.0) * 1e4)
    if n == 0 or np.signbit(a[finite]).any() or q.max() >= _MAX_TENTHS_MM:
        return json.dumps(_ranges_json(a), separators=(",", ":"), allow_nan=False)
    qi = q.astype(np.int64)
    whole, tenths_mm = np.divmod(qi, 10_000)
    top = int(whole.max())
    if top >= 10_000:
        return _ranges_text_digits(qi, finite)
    # Ranges below 10 km: "  12." and "3456," looked up as text for the integer part and
    # the four places, one copy per beam and field (a structured array of two strings).
    digits = len(str(top))
    width = digits + 5
    rows = np.empty(n, dtype=[("whole", f"S{digits + 1}"), ("places", "S5")])
    rows["whole"] = _whole_table(digits)[whole]
    rows["places"] = _PLACES[tenths_mm]
    if not finite.all():
        text = rows.view(np.uint8).reshape(n, width + 1)
        text[~finite, :width] = np.frombuffer(b"null".rjust(width), dtype=np.uint8)
    return "[" + rows.tobytes()[:-1].decode("ascii") + "]"


_PLACES = np.array([f"{i:04d},".encode() for i in range(10_000)], dtype="S5")
_WHOLE: dict[int, Any] = {}


def _whole_table(digits: int) -> Any:
    """``"  0."`` .. ``"999."`` for ``digits`` 3: integer parts right-aligned, with the dot."""
    table = _WHOLE.get(digits)
    if table is None:
        table = _WHOLE[digits] = np.array(
            [f"{i:{digits}d}.".encode() for i in range(10**digits)], dtype=f"S{digits + 1}"
        )
    return table


def _ranges_text_digits(qi: Any, finite: Any) -> str:
    """``ranges_json_text`` for ranges in tenths of a millimetre ``qi`` (>= 0), digit by
    digit: the general path, for ranges of 10 km and more (and the reference of the
    table lookups in tests)."""
    n = qi.shape[0]
    digits = len(str(int(qi.max()) // 10_000))
    width = max(digits + 5, 4)  # "null" fits
    # Every digit at once: qi // 10^p % 10 for the integer digits then the four places.
    powers = 10 ** np.arange(digits + 3, -1, -1, dtype=np.int64)
    d = (qi[:, None] // powers % 10).astype(np.uint8) + np.uint8(_ZERO)
    # Leading zeros of the integer part blank; the units digit always shown.
    shown = qi[:, None] >= np.where(powers > 10_000, powers, 0)[:digits]
    d[:, :digits][~shown] = _SPACE
    buf = np.full((n, width + 1), _SPACE, dtype=np.uint8)
    lead = width - (digits + 5)
    buf[:, lead : lead + digits] = d[:, :digits]
    buf[:, lead + digits] = _DOT
    buf[:, lead + digits + 1 : width] = d[:, digits:]
    buf[:, width] = _COMMA
    if not finite.all():
        buf[~finite, :width] = np.frombuffer(b"null".rjust(width), dtype=np.uint8)
    return "[" + buf.reshape(-1)[:-1].tobytes().decode("ascii") + "]"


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
