"""Our protobuf records' schemas: one flat message, its descriptor and its message class.

``cslam.ImuBatch`` and ``cslam.Estimate`` are protobuf so that their numbers are copied,
not written as decimals; their MCAP schema is the FileDescriptorSet built here, so any
protobuf reader reads them from the file alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

__all__ = ["FieldType", "flat_message"]

FieldType = descriptor_pb2.FieldDescriptorProto


def flat_message(full_name: str, fields: Sequence[tuple[str, int, bool]]) -> tuple[bytes, Any]:
    """``(FileDescriptorSet bytes, message class)`` of the proto3 message ``full_name``
    ("package.Name") with ``fields`` (name, ``FieldType.TYPE_*``, repeated) numbered from 1
    in their order."""
    package, name = full_name.rsplit(".", 1)
    f = descriptor_pb2.FileDescriptorProto(
        name=f"{package}/{name}.proto", package=package, syntax="proto3"
    )
    message = f.message_type.add(name=name)
    for number, (field, kind, repeated) in enumerate(fields, start=1):
        message.field.add(
            name=field,
            number=number,
            type=kind,
            label=FieldType.LABEL_REPEATED if repeated else FieldType.LABEL_OPTIONAL,
        )
    schema = descriptor_pb2.FileDescriptorSet(file=[f]).SerializeToString()
    pool = descriptor_pool.DescriptorPool()
    pool.Add(f)
    return schema, message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))
