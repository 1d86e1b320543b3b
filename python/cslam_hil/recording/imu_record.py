"""The record of a high-rate IMU's decoded frames: ``cslam.ImuBatch``, protobuf columns.

A 1 kHz FOG's frames are recorded every 100 ms as one message of columns (a value per
frame), in protobuf with its descriptor as the MCAP schema: any protobuf reader (the
``mcap`` project's, Foxglove's plots) reads it from the file alone. JSON text of a
thousand frames a second cost the daemon more than decoding them, almost all of it in
writing the floats as decimals; here the doubles are copied as they are. The fields are
those of the per-frame ``ImuSample`` messages:

- ``sensor``, ``source`` (the decoder's name of the unit), ``delta``: the rotation columns
  hold delta angles (rad) when true, angular rates (rad/s) otherwise;
- ``host_mono_ns``, ``host_utc_ns``: the arrival of each frame's read; ``device_ns`` the
  unit's own time of each frame, empty when the unit gives none;
- ``rotation_x/y/z``; ``acceleration_x/y/z`` in m/s^2 (empty for a unit without
  accelerometers); ``valid`` (bits 0-2 gyro x, y, z valid, 4-6 accelerometers x, y, z),
  ``status`` (the raw byte), ``sequence``, ``missed_before``, ``temperature_c``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from itertools import chain
from typing import Any

import numpy as np

from cslam_hil.messages import ImuBatch
from cslam_hil.messages.imu import STANDARD_GRAVITY_MPS2
from cslam_hil.recording.proto_schema import FieldType, flat_message

__all__ = ["IMU_BATCH_SCHEMA", "SCHEMA_NAME", "encode_imu_batches"]

SCHEMA_NAME = "cslam.ImuBatch"

_F = FieldType
_FIELDS = (
    ("sensor", _F.TYPE_STRING, False),
    ("source", _F.TYPE_STRING, False),
    ("delta", _F.TYPE_BOOL, False),
    ("host_mono_ns", _F.TYPE_INT64, True),
    ("host_utc_ns", _F.TYPE_INT64, True),
    ("device_ns", _F.TYPE_INT64, True),
    ("rotation_x", _F.TYPE_DOUBLE, True),
    ("rotation_y", _F.TYPE_DOUBLE, True),
    ("rotation_z", _F.TYPE_DOUBLE, True),
    ("acceleration_x", _F.TYPE_DOUBLE, True),
    ("acceleration_y", _F.TYPE_DOUBLE, True),
    ("acceleration_z", _F.TYPE_DOUBLE, True),
    ("valid", _F.TYPE_UINT32, True),
    ("status", _F.TYPE_UINT32, True),
    ("sequence", _F.TYPE_UINT32, True),
    ("missed_before", _F.TYPE_UINT32, True),
    ("temperature_c", _F.TYPE_DOUBLE, True),
)


IMU_BATCH_SCHEMA, _ImuBatchRecord = flat_message(SCHEMA_NAME, _FIELDS)


def _column(parts: Iterable[Sequence[Any]]) -> list[Any]:
    return list(chain.from_iterable(parts))


def encode_imu_batches(sensor: str, batches: Sequence[ImuBatch]) -> bytes:
    """The frames of ``batches`` (reads of one sensor, in order) as one record. Each column
    is gathered over the reads first and handed to protobuf in one call (a call per read
    and column cost more than the copy)."""
    full = [b for b in batches if len(b)]
    rec = _ImuBatchRecord(
        sensor=sensor,
        source=full[0].source if full else "",
        delta=full[0].delta if full else False,
    )
    if not full:
        return bytes(rec.SerializeToString())
    rec.host_mono_ns.extend(_column([b.host_mono_ns] * len(b) for b in full))
    rec.host_utc_ns.extend(_column([b.host_utc_ns] * len(b) for b in full))
    if all(b.device_ns is not None for b in full):
        rec.device_ns.extend(_column([b.device_ns] * len(b) for b in full))
    rec.rotation_x.extend(_column(b.rotation[0] for b in full))
    rec.rotation_y.extend(_column(b.rotation[1] for b in full))
    rec.rotation_z.extend(_column(b.rotation[2] for b in full))
    if full[0].acceleration_g is not None:  # one unit: all reads have them, or none
        # The same products as ImuBatch.acceleration_mps2 (IEEE, element by element).
        g = np.array(
            [_column(b.acceleration_g[k] for b in full if b.acceleration_g) for k in range(3)],
            dtype=np.float64,
        )
        ax, ay, az = (g * STANDARD_GRAVITY_MPS2).tolist()
        rec.acceleration_x.extend(ax)
        rec.acceleration_y.extend(ay)
        rec.acceleration_z.extend(az)
    rec.valid.extend(_column(b.valid for b in full))
    rec.status.extend(_column(b.status for b in full))
    rec.sequence.extend(_column(b.sequence for b in full))
    rec.missed_before.extend(_column(b.missed_before for b in full))
    rec.temperature_c.extend(_column(b.temperature_c for b in full))
    return bytes(rec.SerializeToString())
