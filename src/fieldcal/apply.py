"""Apply a calibration to a recording, streamed chunk by chunk into a new CSV or Parquet file.

The output has the canonical CSV's columns: ``t`` (when the recording has time stamps) and
every triad of the recording, those the calibration holds in calibrated units, the others as
read. Every value is written exactly: a CSV holds the shortest text that reads back to the
same double, so CSV and Parquet outputs hold the same values to the bit.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fieldcal import stats
from fieldcal.calibration import Calibration, GyroResult
from fieldcal.errors import FieldcalWarning, InputError
from fieldcal.io import csv
from fieldcal.io.files import AtomicWriter, Progress, check_output
from fieldcal.recording import TRIADS, Recording

#: Largest relative distance of the median calibrated norm of the first LEVEL_ROWS rows from
#: the reference: beyond it the calibration belongs to another sensor or unit.
NORM_TOLERANCE = 0.3
#: Rows the calibrated accelerometer's level is judged on, the first of the recording however
#: it is split into chunks (the first chunk's were 27,455 rows of a CSV, 50,000 of Parquet).
LEVEL_ROWS = 50_000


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
          replace: bool = False, progress: bool | None = None,
          total: int | None = None) -> int:
    """Write ``recording`` to ``output`` with its calibrated triads.

    The output's extension chooses its format: ``.parquet`` (or ``.pq``) Parquet, one row
    group per chunk (needs pyarrow), anything else CSV. It is streamed chunk by chunk into a
    temporary file moved into place when complete, and never written over the recording's
    own file.

    Parameters
    ----------
    calibration : Calibration
        Its triads that the recording has are calibrated (``calibrated = M (raw − b)``); the
        others are written as read.
    recording : Recording
        The log, read chunk by chunk.
    output : Path
        The CSV or Parquet file to write.
    replace : bool
        Replace an ``output`` that appears while the recording is written; without it, such
        a file is left alone (InputError).
    progress : bool or None
        Draw the rows written on stderr (default: when stderr is a terminal).
    total : int or None
        The rows to expect, for the progress bar.

    Returns
    -------
    int
        The rows written.

    Raises
    ------
    InputError
        When the recording has none of the calibrated triads, or its calibrated
        accelerometer reads nowhere near the calibration's gravity over its first LEVEL_ROWS
        rows (the calibration is for another sensor, range or unit); the output is then left
        as it was.
    """
    applied = [name for name in recording.triads if name in calibration.sensors]
    if not applied:
        raise InputError(f"{recording.source} has none of the calibrated triads "
                         f"({', '.join(calibration.sensors)}).")
    if Path(recording.source).exists():
        check_output(output, Path(recording.source))
    sensitive = _g_sensitive(calibration, recording, applied)
    thermal = _Thermal(calibration, recording, applied)
    timed = recording.time == "column"
    header = (["t"] if timed else []) + [c for name in recording.triads for c in TRIADS[name]]
    parquet = output.suffix.lower() in PARQUET_SUFFIXES
    sink: _Sink = (_ParquetSink(header, output) if parquet
                   else _CsvSink(header, fast=_fast_csv(recording)))
    bar = Progress(total) if (sys.stderr.isatty() if progress is None else progress) else None
    rows = 0
    level = _LevelCheck(calibration.accel.reference_norm if "accel" in applied else None,
                        recording.source)
    with AtomicWriter(output, replace=replace, binary=sink.binary) as writer:
        sink.open(writer)
        try:
            for chunk in recording.chunks():
                columns = [chunk.t[:, None]] if timed else []
                accel = (thermal.accel(calibration.accel, chunk.triads["accel"],
                                       chunk.temperature) if "accel" in applied else None)
                for name in recording.triads:
                    values = thermal.at_reference(name, chunk.triads[name], chunk.temperature)
                    if name == "gyro" and sensitive:
                        # ω = M (raw − b) − G f, f the calibrated accelerometer row by row.
                        values = calibration.gyro.apply(values, accel)
                    elif name == "gyro" and name in applied:
                        # Without G on purpose: _g_sensitive warned once for the log already.
                        values = calibration.gyro.apply(values, without_g=True)
                    elif name == "accel" and accel is not None:
                        values = accel
                        level.add(values)
                    elif name in applied:
                        values = calibration.sensors[name].apply(values)
                    columns.append(values)
                sink.write(np.hstack(columns))
                rows += len(chunk.t)
                if bar:
                    bar.show(rows)
            level.judge()  # a recording under LEVEL_ROWS rows: on all of them
        finally:
            sink.close()
            if bar:
                bar.end()
    thermal.warn_clamped()
    return rows


class _Thermal:
    """The temperature terms of the applied triads, and the samples clamped to their range.

    With terms, a reading is corrected at its own temperature (docs/calibration-file.md):
    the gyro's brought to the reference temperature before its correction, the
    accelerometer's through the terms' own matrix and scale. Without a temperature in the
    log, at the reference temperature (warned once).
    """

    def __init__(self, calibration: Calibration, recording: Recording,
                 applied: list[str]) -> None:
        self.terms = {name: terms for name in applied
                      if (terms := getattr(calibration.sensors[name], "thermal", None))
                      is not None}
        self.clamped = dict.fromkeys(self.terms, 0)
        self.source = recording.source
        if self.terms and recording.temperature is None:
            warnings.warn(FieldcalWarning(
                f"{recording.source} has no temperature column: "
                + " and ".join(f"the {name} corrected at its reference temperature "
                               f"{terms.reference_c:.1f} °C" for name, terms in self.terms.items())
                + " (its temperature terms need the sensor's temperature, a column temp)"),
                stacklevel=3)

    def _tau(self, name: str, rows: int, temperature_c: np.ndarray | None) -> np.ndarray:
        terms = self.terms[name]
        if temperature_c is None:
            return np.zeros(rows)
        tau, clamped = terms.tau(temperature_c)
        self.clamped[name] += clamped
        return tau

    def at_reference(self, name: str, raw: np.ndarray, temperature_c: np.ndarray | None
                     ) -> np.ndarray:
        """Return the gyro's raw readings (N, 3) moved to its reference temperature."""
        if name != "gyro" or name not in self.terms:
            return raw
        terms = self.terms[name]
        tau = self._tau(name, len(raw), temperature_c)
        return np.asarray(raw - terms.bias_at(tau) + terms.bias[0])

    def accel(self, result: Any, raw: np.ndarray, temperature_c: np.ndarray | None
              ) -> np.ndarray:
        """Return calibrated accelerations (N, 3), m/s², at the samples' temperatures."""
        terms = self.terms.get("accel")
        if terms is None:
            return np.asarray(result.apply(raw))
        tau = self._tau("accel", len(raw), temperature_c)
        # A file may hold terms without their matrix: the correction's then.
        matrix = result.matrix if terms.matrix is None else terms.matrix
        return np.asarray(((raw - terms.bias_at(tau)) / terms.growth(tau)) @ matrix.T)

    def warn_clamped(self) -> None:
        """Warn once per triad of the samples whose temperature was outside the range."""
        for name, count in self.clamped.items():
            if count:
                low, high = self.terms[name].range_c
                warnings.warn(FieldcalWarning(
                    f"{self.source}: {count} samples outside the {name}'s calibrated "
                    f"{low:.1f} to {high:.1f} °C: corrected at the nearer end of the range "
                    "(the temperature terms are not extrapolated)"), stacklevel=3)


def _g_sensitive(calibration: Calibration, recording: Recording, applied: list[str]) -> bool:
    """Whether the gyro is corrected with its g-sensitivity (warned when it cannot be).

    It needs the calibrated accelerometer at the same instants: the recording's accelerometer
    columns and the calibration's accelerometer.
    """
    gyro = calibration.sensors.get("gyro")
    record = gyro.g_sensitivity if isinstance(gyro, GyroResult) else None
    if "gyro" not in applied or record is None or not record.chosen:
        return False
    if "accel" in recording.triads and "accel" in calibration.sensors:
        return True
    warnings.warn(FieldcalWarning(
        f"{recording.source}: the gyro's g-sensitivity needs the accelerometer's columns and "
        "its calibration: the gyro is corrected without it (ω = M (raw − b))"), stacklevel=3)
    return False


#: Output extensions written as Parquet.
PARQUET_SUFFIXES = (".parquet", ".pq")


class _Sink(Protocol):
    binary: bool  #: written as bytes (AtomicWriter's bytes mode), else as text

    def open(self, writer: AtomicWriter) -> None: ...
    def write(self, values: np.ndarray) -> None: ...
    def close(self) -> None: ...


def _fast_csv(recording: Recording) -> bool:
    """Tell whether to write CSV with pyarrow.

    Whether to write CSV with pyarrow: installed, and already imported (a Parquet input) or
    worth its import (an input file of csv.FAST_MIN_BYTES or more).
    """
    if "pyarrow" not in sys.modules:
        source = Path(recording.source)
        try:
            if not source.is_file() or source.stat().st_size < csv.FAST_MIN_BYTES:
                return False
        except OSError:
            return False
    try:
        import pyarrow.csv  # noqa: F401, PLC0415 - large outputs only
    except ImportError:
        return False
    return True


class _CsvSink:
    """The canonical CSV, every value as the shortest text that reads back to it.

    ``fast``: written by pyarrow's CSV writer (~2.5x Python's ``repr`` per value), else by
    :func:`format_rows`. The two spell some numbers differently (``0`` and ``0.0``, ``1e-7``
    and ``1e-07``, ``1.5e+14`` and ``150000000000000.0``); the values they hold are the same.
    """

    def __init__(self, header: list[str], fast: bool) -> None:
        self.header = header
        self.fast = self.binary = fast

    def open(self, writer: AtomicWriter) -> None:
        self.stream = writer.stream
        line = ",".join(self.header) + "\n"
        if not self.fast:
            self.stream.write(line)
            return
        import pyarrow as pa  # noqa: PLC0415 - large outputs only
        import pyarrow.csv as pcsv  # noqa: PLC0415

        self.stream.write(line.encode())
        self.pyarrow = pa
        self.writer = pcsv.CSVWriter(
            self.stream, pa.schema([(name, pa.float64()) for name in self.header]),
            write_options=pcsv.WriteOptions(include_header=False, quoting_style="none"))

    def write(self, values: np.ndarray) -> None:
        if self.fast:
            self.writer.write_batch(self.pyarrow.record_batch(
                [self.pyarrow.array(values[:, i]) for i in range(values.shape[1])],
                names=self.header))
        else:
            self.stream.write(format_rows(values, ["%r"] * values.shape[1]))

    def close(self) -> None:
        """Pyarrow's writer flushed; the AtomicWriter closes the stream."""
        if self.fast and hasattr(self, "writer"):
            self.writer.close()


class _ParquetSink:
    """Parquet, float64 columns named as the canonical CSV's, a row group per chunk."""

    def __init__(self, header: list[str], output: Path) -> None:
        from fieldcal.io.tables import need  # noqa: PLC0415 - for Parquet output only

        self.pyarrow = need("pyarrow", f"{output} (Parquet output)")
        self.parquet = need("pyarrow.parquet", f"{output} (Parquet output)")
        self.header = header
        self.writer: Any = None
        self.binary = True

    def open(self, writer: AtomicWriter) -> None:
        schema = self.pyarrow.schema([(name, self.pyarrow.float64()) for name in self.header])
        self.writer = self.parquet.ParquetWriter(writer.stream, schema)

    def write(self, values: np.ndarray) -> None:
        self.writer.write_batch(self.pyarrow.record_batch(
            [self.pyarrow.array(values[:, i]) for i in range(values.shape[1])],
            names=self.header))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class _LevelCheck:
    """The calibrated accelerometer's level over the first LEVEL_ROWS rows, judged once.

    The rows are gathered across chunks, so the verdict does not depend on how the recording
    is split; it is given as soon as they are in (the output is still a temporary file, left
    out when refused), or at the end of a shorter recording.
    """

    def __init__(self, reference_norm: float | None, source: str) -> None:
        self.reference_norm = reference_norm
        self.source = source
        self.norms: list[np.ndarray] = []
        self.count = 0
        self.judged = reference_norm is None

    def add(self, calibrated: np.ndarray) -> None:
        """Take a chunk's calibrated rows, shape (n, 3); judge once LEVEL_ROWS are in."""
        if self.judged:
            return
        taken = calibrated[:LEVEL_ROWS - self.count]
        self.norms.append(np.linalg.norm(taken, axis=1))
        self.count += len(taken)
        if self.count >= LEVEL_ROWS:
            self.judge()

    def judge(self) -> None:
        """Refuse a calibration whose accelerometer reads nowhere near its gravity."""
        if self.judged or not self.norms:
            return
        self.judged = True
        assert self.reference_norm is not None
        level = float(stats.median(np.concatenate(self.norms)))
        self.norms = []
        if abs(level / self.reference_norm - 1) > NORM_TOLERANCE:
            raise InputError(
                f"Calibrated, {self.source} reads a median {level:.3g} m/s^2 where gravity is "
                f"{self.reference_norm:.5g}: the calibration is for another sensor, range or "
                "unit.")
