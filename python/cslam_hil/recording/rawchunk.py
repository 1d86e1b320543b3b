"""The raw-channel record: bytes exactly as one transport read returned them, with stamps.

Binary, because it is written for every read of every sensor (1000 per second for a FOG):
``u8 event (0 data, 1 open, 2 close) | i64 host_mono_ns | i64 host_utc_ns | data``, all
little-endian. Channels ``/raw/<sensor>`` carry it with message encoding
:data:`RAW_ENCODING` and no schema (MCAP schemaless channel); the chunk's stamps are those
the runtime clock read when ``read()`` returned, so a replay feeds the decoders the same
chunks at the same times.
"""

from __future__ import annotations

import struct

__all__ = ["RAW_ENCODING", "decode_raw", "encode_raw"]

RAW_ENCODING = "cslam.raw.v1"
_HEADER = struct.Struct("<Bqq")
_EVENTS = ("data", "open", "close")


def encode_raw(event: str, host_mono_ns: int, host_utc_ns: int, data: bytes = b"") -> bytes:
    return _HEADER.pack(_EVENTS.index(event), host_mono_ns, host_utc_ns) + data


def decode_raw(payload: bytes) -> tuple[str, int, int, bytes]:
    """(event, host_mono_ns, host_utc_ns, data); ValueError on a short or unknown record."""
    if len(payload) < _HEADER.size:
        raise ValueError("raw record shorter than its header")
    code, mono, utc = _HEADER.unpack_from(payload)
    if code >= len(_EVENTS):
        raise ValueError(f"unknown raw event code {code}")
    return _EVENTS[code], mono, utc, payload[_HEADER.size :]
