"""KVH DSP-1760 standard binary frame (36 bytes, big-endian).

Layout (docs/protocols.md, KVH): header FE 81 FF 55; X, Y, Z rotation as IEEE float32 (rad/s here:
the device is configured for rate output in radians); 12 reserved bytes (accelerations on
the 1750/1775 IMUs, zero on the 1760); status (bits 0-2 gyro X/Y/Z valid, bits 3 and 7
always 0); sequence 0..127; temperature int16 (whole degrees C); CRC-32/MPEG-2 (poly
0x04C11DB7, init 0xFFFFFFFF, no reflection, no final xor) of bytes 0..31, big-endian.
"""

from __future__ import annotations

import struct

from cslam_hil.sim.sensors import FogReading

__all__ = ["KVH_HEADER", "crc32_mpeg2", "encode_kvh"]

KVH_HEADER = b"\xfe\x81\xff\x55"


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 24
        for _ in range(8):
            c = ((c << 1) ^ 0x04C11DB7) if c & 0x80000000 else (c << 1)
        table.append(c & 0xFFFFFFFF)
    return table


_TABLE = _crc_table()


def crc32_mpeg2(data: bytes) -> int:
    """CRC-32/MPEG-2; check value of b"123456789" is 0x0376E6E7."""
    crc = 0xFFFFFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFFFFFF) ^ _TABLE[((crc >> 24) ^ b) & 0xFF]
    return crc


def encode_kvh(r: FogReading) -> bytes:
    status = 0x07 if r.valid else 0x00
    body = (
        KVH_HEADER
        + struct.pack(">fff", *r.rate_radps)
        + bytes(12)
        + struct.pack(">BBh", status, r.sequence & 0x7F, r.temperature_c)
    )
    return body + struct.pack(">I", crc32_mpeg2(body))
