"""MATLAB v5 ``.mat`` files, read whole with scipy.io (the format has no chunked layout).

Their variables are named and viewed as :mod:`fieldcal.io.tables` says (vectors per axis,
triad matrices in either orientation); a v7.3 file is HDF5 and read by ``io.tables``. The
compressed variables are inflated and counted before scipy.io sees them, so a decompression
bomb or a corrupt variable is refused in one line.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal.errors import FormatError, detail
from fieldcal.io.tables import Table, _array_tables, _sample_view, need

#: A MATLAB v5 file's compressed variables may inflate to this many times the file's size...
MAT5_INFLATE_RATIO = 64
#: ... and to this many bytes at most: scipy.io holds every variable inflated at once.
MAT5_INFLATE_BYTES = 1 << 30
_MAT5_COMPRESSED = 15  # miCOMPRESSED: a zlib stream holding one variable
_MAT5_MATRIX = 14  # miMATRIX: one variable
#: The data types of MATLAB v5 (miINT8 ... miUTF32; 8, 10 and 11 are reserved).
_MAT5_TYPES = frozenset({1, 2, 3, 4, 5, 6, 7, 9, 12, 13, 14, 15, 16, 17, 18})
_MAT5_VERSION = 0x0100


def _mat5_inflated(path: Path) -> int:
    """Count the bytes the compressed variables of a MATLAB v5 file inflate to.

    They are inflated a piece at a time and kept nowhere: refused past the module's limit,
    before scipy.io (which inflates everything: a 1.5 MB file reached 18.9 GB). A broken
    zlib stream, a version other than v5's or an uncompressed variable scipy.io would crash
    on (:func:`_check_matrix`) is a FormatError.
    """
    size = path.stat().st_size
    limit = min(MAT5_INFLATE_RATIO * size, MAT5_INFLATE_BYTES)
    total = 0
    with open(path, "rb") as stream:
        header = stream.read(128)
        order = "<" if header[126:128] == b"IM" else ">"
        version = int.from_bytes(header[124:126], "little" if order == "<" else "big")
        if len(header) < 128 or header[126:128] not in (b"IM", b"MI") or \
                version != _MAT5_VERSION:
            raise FormatError(f"{path} has a MATLAB v5 text header but not the v5 version and "
                              "byte order marks after it: it is corrupt; save it again.")
        at = 128
        while at + 8 <= size:
            stream.seek(at)
            kind, length = struct.unpack(order + "II", stream.read(8))
            if kind >> 16:  # a small element: its data is in the tag's second half
                at += 8
                continue
            if kind == _MAT5_COMPRESSED:
                total += _inflated(stream, path, at, length, limit - total)
            elif kind == _MAT5_MATRIX:
                _check_matrix(stream, path, order, at + 8, min(at + 8 + length, size))
            at += 8 + length
    return total


def _check_matrix(stream: Any, path: Path, order: str, at: int, end: int) -> None:
    """Refuse an uncompressed variable with a part of a data type MATLAB does not define.

    The parts are its flags, dimensions, name, data, and the variables of a cell or struct.
    scipy.io indexes its table of types with the type, and crashed (a segmentation fault) on
    a fuzzed type 265.
    """
    while at + 8 <= end:
        stream.seek(at)
        kind, length = struct.unpack(order + "II", stream.read(8))
        small = kind >> 16
        if small:
            kind, length = kind & 0xFFFF, small
        if kind not in _MAT5_TYPES or small > 4:
            raise FormatError(f"{path}: the variable part at byte {at} has the data type "
                              f"{kind}, which MATLAB does not define: the file is corrupt; save "
                              "it again.")
        if kind == _MAT5_MATRIX:
            _check_matrix(stream, path, order, at + 8, min(at + 8 + length, end))
        at += 8 if small else 8 + length + -length % 8


def _inflated(stream: Any, path: Path, at: int, length: int, room: int) -> int:
    """Count the bytes the zlib stream of ``length`` bytes at the position inflates to.

    A FormatError once more than ``room``.
    """
    inflater, total, left = zlib.decompressobj(), 0, length
    try:
        while left > 0 and not inflater.eof:
            data = stream.read(min(left, 1 << 20))
            if not data:
                break
            left -= len(data)
            while data:
                total += len(inflater.decompress(data, 1 << 24))
                data = inflater.unconsumed_tail
                if total > room:
                    raise FormatError(
                        f"{path}: its compressed variables inflate to more than "
                        f"{MAT5_INFLATE_RATIO} times the file's size (or "
                        f"{MAT5_INFLATE_BYTES >> 30} GiB), the most a MATLAB v5 file is "
                        "inflated in memory: a decompression bomb, or too large for v5; save "
                        "it as v7.3 (save -v7.3, read a slice at a time) or as a CSV.")
    except zlib.error as err:
        raise FormatError(f"{path}: the compressed variable at byte {at} is corrupt "
                          f"({detail(err)}): save the file again.") from err
    return total


def mat5_tables(path: Path, columns: Mapping[str, str]) -> list[Table]:
    """Read a MATLAB v5 file's variables as Tables.

    The file is read whole (the format has no chunked layout), its compressed variables
    inflated at most to the module's limit.

    Parameters
    ----------
    path : Path
        A MATLAB v5 ``.mat`` file.
    columns : Mapping of str to str
        Canonical name -> the variable's name, for variables their names do not tell.

    Returns
    -------
    list of Table
        As :func:`fieldcal.io.tables.hdf5_tables`'.
    """
    scipy_io = need("scipy.io", f"{path} (MATLAB v5)")
    _mat5_inflated(path)
    try:
        variables = scipy_io.loadmat(str(path))
    except Exception as err:  # scipy.io raises ValueError, TypeError, zlib, struct errors...
        raise FormatError(f"{path} is not a readable MATLAB v5 file ({detail(err)}): "
                          "is it truncated? Save it again.") from err
    arrays = []
    for name, value in variables.items():
        if name.startswith("__") or not isinstance(value, np.ndarray) or \
                value.dtype.kind not in "fiu":
            continue
        array = _sample_view(name, value.shape, _indexer(value))
        if array is not None:
            arrays.append(array)
    return _array_tables(path, arrays, columns, "")


def _indexer(value: np.ndarray) -> Callable[[tuple[slice, ...]], np.ndarray]:
    def take(index: tuple[slice, ...]) -> np.ndarray:
        return value[index]
    return take
