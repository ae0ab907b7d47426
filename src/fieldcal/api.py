"""The Python API: read a log, calibrate it, save, load and apply calibrations.

In the style of scipy's Rotation and imucal's calibration objects: functions build objects,
objects apply and serialise themselves. See the README for a worked example.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from fieldcal import pipeline, static
from fieldcal.calibration import Calibration
from fieldcal.errors import InputError, option
from fieldcal.gravity import local_gravity
from fieldcal.model import ModelKind
from fieldcal.recording import Recording


def read(path: str | Path, *, columns: Mapping[str, str] | None = None,
         rate_hz: float | None = None, units: Mapping[str, str] | None = None) -> Recording:
    """Open a log (the canonical CSV: ``t``, ``ax ay az``, ``gx gy gz``, ``mx my mz``).

    Parameters
    ----------
    path : str or Path
    columns : Mapping, optional
        Canonical name -> the file's header name (``{"ax": "acc_x", "t": "time"}``).
    rate_hz : float, optional
        Sample rate of a log without a ``t`` column.
    units : Mapping, optional
        Triad -> raw unit (``{"accel": "g", "gyro": "deg/s"}``); guessed when not given.
    """
    from fieldcal.io import csv  # noqa: PLC0415 - only when a file is read

    return csv.read(Path(path), columns=dict(columns or {}), rate_hz=rate_hz,
                    units=dict(units or {}))


def calibrate(data: Recording | str | Path | np.ndarray, *, force: bool = False,
              **options: Any) -> Calibration:
    """Calibrate a recording, a log file, or raw accelerometer samples.

    Parameters
    ----------
    data : Recording, path, or array_like of shape (N, 3)
        An array is raw accelerometer samples: a continuous log when ``rate_hz`` is given,
        else untimed static samples, split at their pose changes. It is reduced in chunks,
        so a long log costs little memory.
    sensors : sequence of str, optional
        Triads to calibrate: ("accel",), the default, or ("accel", "gyro"): the gyroscope too,
        from the motions between the poses of a timed log (refused when they cannot determine
        it).
    gravity, latitude, altitude : float, optional
        Local gravity in m/s², or a latitude (degrees) and altitude (m) to compute it
        (WGS84); default 9.80665.
    kind : {"full", "bias-scale"}
        Model of the accelerometer.
    rate_hz, units, columns
        For a file or an array: the sample rate of a log without time, the raw unit of each
        triad (``{"accel": "counts"}``; ``units`` also applies to a Recording), and for a
        file the header of each canonical column (``{"ax": "acc_x"}``).
    intervals : sequence of (start, end), optional
        Static intervals to use instead of detecting them (seconds, or sample indices).
    points : bool, optional
        True: every row is one observation (a point set, as Magneto reads it); False: held
        poses. Default: recognised for untimed data whose consecutive rows differ far beyond
        the noise.
    rate_table : float, optional
        The poses were held on a rate table turning at this rate (°/s, signed, about the
        vertical): the gyro (implied) is fitted from the norm of its pose means, not the
        motions; refused with the predicted scale 1σ when the noise drowns the rate.
    force : bool
        Calibrate even when the pose coverage (or the motions, for the gyro) is insufficient.

    Warns
    -----
    FieldcalWarning
        When the calibration is weak (marginal coverage, poses that disagree beyond noise).
    """
    return fitted(analyse(data, **options), force=force).calibration


class Analysis(NamedTuple):
    """A recording read and its accelerometer judged, before any fit (:func:`analyse`)."""

    accel: pipeline.AccelRun | pipeline.PointRun
    recording: Recording
    sensors: tuple[str, ...]  #: the triads to calibrate
    latitude_deg: float | None = None  #: for the Earth rate in the gyro's bias
    rate_table_deg_s: float | None = None  #: the gyro is calibrated on a rate table at this rate


class Fitted(NamedTuple):
    """The fitted runs (what a summary reports) and their calibration (:func:`fitted`)."""

    accel: pipeline.AccelRun | pipeline.PointRun
    gyro: pipeline.GyroRun | None
    calibration: Calibration
    notes: tuple[str, ...]  #: how to calibrate a triad of the log that was not, one line each


def analyse(data: Recording | str | Path | np.ndarray, *,
            sensors: Sequence[str] | None = None, gravity: float | None = None,
            latitude: float | None = None, altitude: float | None = None,
            kind: str | ModelKind = ModelKind.FULL, rate_hz: float | None = None,
            units: Mapping[str, str] | None = None, columns: Mapping[str, str] | None = None,
            intervals: Sequence[tuple[float, float]] | None = None,
            settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
            points: bool | None = None, rate_table: float | None = None) -> Analysis:
    """:func:`calibrate` up to the fit: the judged poses (or point set), their coverage and
    advice; what ``fieldcal inspect`` shows. The arguments are those :func:`calibrate`
    documents, but ``force``."""
    recording = _recording(data, rate_hz=rate_hz, units=units, columns=columns)
    if rate_table is not None:
        if not (math.isfinite(rate_table) and rate_table != 0):
            raise InputError(f"{option('rate_table')} must be the table's non-zero rate in °/s, "
                             f"got {rate_table:g}.")
        # The table turns the poses about gravity: the detector's gyro gate does not apply.
        settings = dataclasses.replace(settings, gyro_gate_rad_s=math.inf)
        sensors = sensors or ("accel", "gyro")
    if isinstance(sensors, str) or (sensors is not None and not sensors):
        raise InputError(f"sensors must be a sequence of triad names such as ('accel',), got "
                         f"{sensors!r}.")
    unsupported = [name for name in sensors or () if name not in pipeline.SENSORS]
    if unsupported:
        raise InputError(f"Cannot calibrate {', '.join(unsupported)}: fieldcal calibrates "
                         f"{' and '.join(pipeline.SENSORS)} (magnetometers come later).")
    missing = [name for name in sensors or () if name not in recording.triads]
    if missing:
        raise InputError(f"{recording.source} has no {', '.join(missing)} to calibrate.")
    if "gyro" in (sensors or ()) and not recording.timed:
        raise InputError(f"The gyro of {recording.source} cannot be calibrated: the log has no "
                         f"time, and integrating the gyro needs {option('rate')}.")
    try:
        model = ModelKind(kind)
    except ValueError as err:
        raise InputError(f"Unknown model {kind!r}: give 'full' or 'bias-scale'.") from err
    run = pipeline.analyse(recording, gravity=local_gravity(gravity, latitude, altitude),
                           kind=model, settings=settings, intervals=_intervals(intervals),
                           points=points)
    if rate_table is not None and "gyro" not in (sensors or ()):
        raise InputError(f"{option('rate_table')} calibrates the gyro: add it to "
                         f"{option('sensors')}.")
    return Analysis(accel=run, recording=recording, sensors=tuple(sensors or ("accel",)),
                    latitude_deg=latitude, rate_table_deg_s=rate_table)


def fitted(analysis: Analysis, *, force: bool = False) -> Fitted:
    """Fit an analysis: the accelerometer, then, when asked, the gyroscope from the motions
    between the accelerometer's poses (refused when it cannot be calibrated). A gyro in the
    log that was not asked for gets a note saying how to calibrate it."""
    run = pipeline.fit(analysis.accel, force=force)
    results: dict[str, Any] = {"accel": pipeline.result(run)}
    gyro_run, notes = None, []
    if "gyro" in analysis.sensors:
        why = _no_gyro(analysis.recording, run)
        if why or not isinstance(run, pipeline.AccelRun):
            raise InputError(f"The gyro cannot be calibrated: {why}.")
        table = analysis.rate_table_deg_s
        gyro_run = pipeline.fit_gyro(pipeline.analyse_gyro(
            analysis.recording, run, latitude_deg=analysis.latitude_deg,
            rate_table_rad_s=None if table is None else math.radians(table)), force=force)
        results["gyro"] = pipeline.gyro_result(gyro_run)
    elif "gyro" in analysis.recording.triads and not _no_gyro(analysis.recording, run):
        notes.append(f"the log has a gyro: {option('sensors')} accel,gyro also calibrates it, "
                     "from the motions between the poses")
    return Fitted(accel=run, gyro=gyro_run, notes=tuple(notes),
                  calibration=Calibration(sensors=results, source=Path(run.source).name))


def _no_gyro(recording: Recording, run: pipeline.AccelRun | pipeline.PointRun) -> str:
    """Why the gyro of this recording cannot be calibrated ('' when it can be tried)."""
    if isinstance(run, pipeline.PointRun):
        return "a point set has no motions between held poses"
    if not recording.timed:
        return f"the log has no time: integrating the gyro needs {option('rate')}"
    return ""


def _recording(data: Recording | str | Path | np.ndarray, *, rate_hz: float | None,
               units: Mapping[str, str] | None,
               columns: Mapping[str, str] | None) -> Recording:
    if isinstance(data, Recording):
        if rate_hz is not None or columns:
            raise InputError("rate_hz and columns describe a file or an array; a Recording "
                             "already has its time and triads.")
        return data.with_units(**dict(units)) if units else data
    if isinstance(data, (str, Path)):
        return read(data, rate_hz=rate_hz, units=units, columns=columns)
    if columns:
        raise InputError("columns maps a file's header; an array has no header.")
    samples = np.asarray(data, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 3:
        raise InputError(f"Expected raw accelerometer samples of shape (N, 3), got "
                         f"{samples.shape}.")
    return Recording.from_arrays(accel=samples, rate_hz=rate_hz, units=units)


def _intervals(intervals: Sequence[tuple[float, float]] | None
               ) -> list[tuple[float, float]] | None:
    if intervals is None:
        return None
    spans = []
    for span in intervals:
        values = tuple(float(v) for v in span)
        if len(values) != 2 or not all(math.isfinite(v) for v in values) or \
                values[1] <= values[0]:
            raise InputError(f"Every interval must be (start, end) with finite start < end, "
                             f"got {span!r}.")
        spans.append((values[0], values[1]))
    return spans


def load(path: str | Path) -> Calibration:
    """Read and validate a calibration file."""
    return Calibration.load(path)
