"""Decoding the recorded Foxglove views back: protobuf against the file's own schema.

The views (recording/schemas.py) are protobuf messages whose MCAP schema is the
FileDescriptorSet foxglove-sdk gave the recorder. They are decoded with the maintained
decoder of the ``mcap`` project (``mcap-protobuf-support``) from that schema record, not
from a copy of the definitions here: a reader needs nothing but the file. Recordings made
before the views were protobuf hold them as JSON; :func:`decode_record` gives those as the
parsed JSON document.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from mcap.records import Schema

__all__ = ["decode_record"]

# Decoders by (schema name, descriptor bytes): the schema ids of two files may collide.
_DECODERS: dict[tuple[str, bytes], Callable[[bytes], Any]] = {}


def decode_record(schema: Schema | None, message_encoding: str, data: bytes) -> Any:
    """A record's message: a protobuf message (its fields as attributes) for a protobuf
    channel, the parsed document for a JSON one. ValueError for any other encoding, a
    protobuf channel without its schema, or bytes that do not parse."""
    if message_encoding == "json":
        return json.loads(data)
    if message_encoding != "protobuf":
        raise ValueError(f"records of encoding {message_encoding!r} are not messages")
    if schema is None or schema.encoding != "protobuf":
        raise ValueError("a protobuf record without its protobuf schema")
    key = (schema.name, schema.data)
    decode = _DECODERS.get(key)
    if decode is None:
        from mcap_protobuf.decoder import DecoderFactory  # protobuf loads only when needed

        try:
            found = DecoderFactory().decoder_for("protobuf", schema)
        except Exception as exc:  # the descriptor set itself is damaged
            raise ValueError(f"schema {schema.name!r}: {exc}") from exc
        if found is None:
            raise ValueError(f"no protobuf decoder for schema {schema.name!r}")
        decode = _DECODERS[key] = found
    try:
        return decode(data)
    except Exception as exc:  # protobuf's DecodeError, and what a damaged message raises
        raise ValueError(f"a {schema.name} record does not parse: {exc}") from exc
