"""A reader for the numeric matrices of MATLAB level-5 MAT-files (the format of the 2001-era
Victoria Park ``.mat`` files).

Why our own and not scipy: the two files the evaluation reads hold a handful of real
double/int32 matrices, which the level-5 layout stores as self-describing tagged elements
(MathWorks, "MAT-File Format", R2019b, ch. 1). Reading them takes ~100 lines, while scipy
would become a runtime dependency of the ``eval`` command for this alone.

Supported: uncompressed and zlib-compressed (``miCOMPRESSED``) top-level ``miMATRIX``
elements of numeric classes (double, single, int8..uint64), real, 2-D, little- or
big-endian files. Anything else (cells, structs, sparse, complex, char) raises
``MatFileError`` naming the variable, so a caller never gets a silently wrong array.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import numpy.typing as npt

__all__ = ["MatFileError", "read_mat"]

# Data types of tagged elements (MAT-File Format, table 1-1).
_MI_INT8 = 1
_MI_INT32 = 5
_MI_UINT32 = 6
_MI_MATRIX = 14
_MI_COMPRESSED = 15
_NUMPY_OF_MI = {
    1: "i1",
    2: "u1",
    3: "i2",
    4: "u2",
    5: "i4",
    6: "u4",
    7: "f4",
    9: "f8",
    12: "i8",
    13: "u8",
}
# Array classes that hold plain numbers (mxDOUBLE_CLASS .. mxUINT64_CLASS).
_NUMERIC_CLASSES = range(6, 16)
_FLAG_COMPLEX = 0x0800
_HEADER_BYTES = 128


class MatFileError(ValueError):
    """The file is not a level-5 MAT-file or holds a variable this reader does not support."""


def read_mat(path: str | Path) -> dict[str, npt.NDArray[np.generic]]:
    """Return every numeric matrix in the file, by variable name, as a 2-D array in MATLAB's
    shape (rows, columns) with the class MATLAB stored (double, int32, ...)."""
    data = Path(path).read_bytes()
    if len(data) < _HEADER_BYTES or data[:6] != b"MATLAB":
        raise MatFileError(f"{path}: not a MATLAB level-5 MAT-file (no 'MATLAB' header text)")
    endian_mark = data[126:128]
    if endian_mark == b"IM":
        order = "<"
    elif endian_mark == b"MI":
        order = ">"
    else:
        raise MatFileError(f"{path}: unknown endian indicator {endian_mark!r}")
    variables: dict[str, npt.NDArray[np.generic]] = {}
    offset = _HEADER_BYTES
    while offset + 8 <= len(data):
        mi_type, payload, offset = _next_element(data, offset, order, str(path))
        if mi_type == _MI_COMPRESSED:
            inner = zlib.decompress(payload)
            mi_type, payload, _ = _next_element(inner, 0, order, str(path))
        if mi_type != _MI_MATRIX:
            raise MatFileError(f"{path}: top-level element of type {mi_type} is not a matrix")
        name, array = _parse_matrix(payload, order, str(path))
        variables[name] = array
    return variables


def _next_element(data: bytes, offset: int, order: str, where: str) -> tuple[int, bytes, int]:
    """Read the tagged element at ``offset``: (type, payload, offset of the next element).

    Small elements pack type and size into the first 4 bytes (the upper 16 bits hold the
    size) with the payload in the next 4; others have an 8-byte tag and pad to 8 bytes.
    Compressed elements are not padded.
    """
    if offset + 8 > len(data):
        raise MatFileError(f"{where}: truncated element tag at byte {offset}")
    (first,) = struct.unpack_from(order + "I", data, offset)
    if first >> 16:
        mi_type, size = first & 0xFFFF, first >> 16
        return mi_type, data[offset + 4 : offset + 4 + size], offset + 8
    mi_type, size = struct.unpack_from(order + "II", data, offset)
    start = offset + 8
    end = start + size
    if end > len(data):
        raise MatFileError(f"{where}: element of {size} bytes at byte {offset} is truncated")
    padded_end = end if mi_type == _MI_COMPRESSED else start + ((size + 7) // 8) * 8
    return mi_type, data[start:end], padded_end


def _parse_matrix(payload: bytes, order: str, where: str) -> tuple[str, npt.NDArray[np.generic]]:
    flags_type, flags, offset = _next_element(payload, 0, order, where)
    if flags_type != _MI_UINT32 or len(flags) < 8:
        raise MatFileError(f"{where}: matrix without an array-flags subelement")
    (flag_word,) = struct.unpack_from(order + "I", flags, 0)
    array_class = flag_word & 0xFF
    dims_type, dims_bytes, offset = _next_element(payload, offset, order, where)
    name_type, name_bytes, offset = _next_element(payload, offset, order, where)
    name = name_bytes.decode("ascii", errors="replace") if name_type == _MI_INT8 else "?"
    if dims_type != _MI_INT32:
        raise MatFileError(f"{where}: variable {name!r} has dimensions of type {dims_type}")
    dims = tuple(int(d) for d in np.frombuffer(dims_bytes, dtype=order + "i4"))
    if array_class not in _NUMERIC_CLASSES or flag_word & _FLAG_COMPLEX or len(dims) != 2:
        raise MatFileError(
            f"{where}: variable {name!r} is not a real 2-D numeric matrix "
            f"(class {array_class}, flags {flag_word:#x}, dims {dims})"
        )
    real_type, real_bytes, _ = _next_element(payload, offset, order, where)
    if real_type not in _NUMPY_OF_MI:
        raise MatFileError(f"{where}: variable {name!r} stores values of type {real_type}")
    values = np.frombuffer(real_bytes, dtype=order + _NUMPY_OF_MI[real_type])
    if values.size != dims[0] * dims[1]:
        raise MatFileError(
            f"{where}: variable {name!r} holds {values.size} values for dimensions {dims}"
        )
    # MATLAB stores columns first; values keep the stored type (MATLAB may store a double
    # matrix's values as a smaller integer type, which loads back as double).
    target = _class_dtype(array_class)
    array = values.reshape(dims, order="F").astype(target)
    return name, array


def _class_dtype(array_class: int) -> np.dtype[np.generic]:
    by_class = {
        6: "f8",
        7: "f4",
        8: "i1",
        9: "u1",
        10: "i2",
        11: "u2",
        12: "i4",
        13: "u4",
        14: "i8",
        15: "u8",
    }
    return np.dtype(by_class[array_class])
