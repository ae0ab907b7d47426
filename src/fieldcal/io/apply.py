"""Apply a calibration to a log, streamed chunk by chunk into a new file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fieldcal import stats
from fieldcal.errors import FormatError, InputError
from fieldcal.io.csv import CHUNK_ROWS, TRIADS, CsvLog, _line_of, _parse, read_lines
from fieldcal.io.files import AtomicWriter, open_text
from fieldcal.model import AccelModel


def format_rows(values: np.ndarray) -> str:
    """CSV text of a 2-D float array, 9 significant digits, one row per line."""
    if len(values) == 0:
        return ""
    width = values.shape[1]
    fmt = ",".join(["%.9g"] * width) + "\n"
    return "".join(fmt % tuple(row) for row in values.tolist())


#: Largest relative distance of the first chunk's median calibrated norm from the reference:
#: beyond it the calibration belongs to another sensor or unit.
NORM_TOLERANCE = 0.3


def apply_accel(log: CsvLog, model: AccelModel, output: Path, *,
                reference_norm: float | None = None) -> int:
    """Copy ``log`` to ``output`` with ax, ay, az replaced by M·(raw − b) in m/s²; returns rows.

    With ``reference_norm`` (m/s²), refuse a log whose calibrated readings are nowhere near it:
    a calibration for another sensor, range or unit.
    """
    if "accel" not in log.triads:
        raise FormatError(f"{log.path} has no accelerometer columns ax, ay, az to calibrate.")
    positions = [log.indices[c] for c in TRIADS["accel"]]
    rows = 0
    with open_text(log.path) as stream, AtomicWriter(output) as writer:
        writer.stream.write(stream.readline())
        while True:
            lines = [line for line in read_lines(stream, CHUNK_ROWS, log.path)
                     if line.rstrip("\r\n")]
            if not lines:
                break
            raw = _parse(lines, log.delimiter, positions, rows, log.path)
            if not np.all(np.isfinite(raw)):
                bad = _line_of(log.path, rows + int(np.argmax(~np.all(np.isfinite(raw), axis=1))))
                raise FormatError(f"{log.path}: line {bad} has a NaN or infinite accel value.")
            calibrated = model.apply(raw)
            if rows == 0 and reference_norm is not None:
                level = float(stats.median(np.linalg.norm(calibrated, axis=1)))
                if abs(level / reference_norm - 1) > NORM_TOLERANCE:
                    raise InputError(
                        f"Calibrated, {log.path} reads a median {level:.3g} m/s^2 where gravity "
                        f"is {reference_norm:.5g}: the calibration is for another sensor, range "
                        "or unit.")
            out = []
            for text, values in zip(lines, calibrated.tolist(), strict=True):
                fields = text.rstrip("\r\n").split(log.delimiter)
                for position, value in zip(positions, values, strict=True):
                    fields[position] = f"{value:.9g}"
                out.append(log.delimiter.join(fields))
            writer.stream.write("\n".join(out) + "\n")
            rows += len(lines)
    if rows == 0:
        raise FormatError(f"{log.path} has a header but no data rows.")
    return rows
