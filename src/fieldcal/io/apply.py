"""Apply a calibration to a recording, streamed chunk by chunk into a new CSV file.

The output is the canonical CSV: ``t`` (when the recording has time stamps) and every
triad of the recording, those the calibration holds in calibrated units, the others as read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fieldcal import stats
from fieldcal.calibration import Calibration
from fieldcal.errors import InputError
from fieldcal.io.files import AtomicWriter
from fieldcal.recording import TRIADS, Recording

#: Largest relative distance of the first chunk's median calibrated norm from the reference:
#: beyond it the calibration belongs to another sensor or unit.
NORM_TOLERANCE = 0.3


def format_rows(values: np.ndarray, formats: list[str] | None = None) -> str:
    """CSV text of a 2-D float array, one row per line.

    ``formats`` gives a printf format per column (default 9 significant digits); ``%r``
    writes the shortest text that reads back to the same float.
    """
    if len(values) == 0:
        return ""
    fmt = ",".join(formats or ["%.9g"] * values.shape[1]) + "\n"
    return "".join(fmt % tuple(row) for row in values.tolist())


def apply(calibration: Calibration, recording: Recording, output: Path, *,
          replace: bool = False) -> int:
    """Write ``recording`` to ``output`` with its calibrated triads; returns the row count.

    A recording whose calibrated accelerometer reads nowhere near the calibration's gravity
    is refused: the calibration is for another sensor, range or unit. Without ``replace``,
    an ``output`` that appears while the recording is written is left alone (InputError).
    """
    applied = [name for name in recording.triads if name in calibration.sensors]
    if not applied:
        raise InputError(f"{recording.source} has none of the calibrated triads "
                         f"({', '.join(calibration.sensors)}).")
    timed = recording.time == "column"
    header = (["t"] if timed else []) + [c for name in recording.triads for c in TRIADS[name]]
    # Values read are written back exactly (%r); calibrated ones to 9 digits (below any
    # sensor's resolution).
    formats = (["%r"] if timed else []) + [
        fmt for name in recording.triads for fmt in (["%.9g" if name in applied else "%r"] * 3)]
    rows = 0
    with AtomicWriter(output, replace=replace) as writer:
        writer.stream.write(",".join(header) + "\n")
        for chunk in recording.chunks():
            columns = [chunk.t[:, None]] if timed else []
            for name in recording.triads:
                values = chunk.triads[name]
                if name in applied:
                    values = calibration.sensors[name].apply(values)
                    if rows == 0 and name == "accel":
                        _check_level(values, calibration.accel.reference_norm,
                                     recording.source)
                columns.append(values)
            writer.stream.write(format_rows(np.hstack(columns), formats))
            rows += len(chunk.t)
    return rows


def _check_level(calibrated: np.ndarray, reference_norm: float, source: str) -> None:
    level = float(stats.median(np.linalg.norm(calibrated, axis=1)))
    if abs(level / reference_norm - 1) > NORM_TOLERANCE:
        raise InputError(
            f"Calibrated, {source} reads a median {level:.3g} m/s^2 where gravity is "
            f"{reference_norm:.5g}: the calibration is for another sensor, range or unit.")
