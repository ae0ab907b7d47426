"""The Python API: read a log, calibrate it, save, load and apply calibrations.

In the style of scipy's Rotation and imucal's calibration objects: functions build objects,
objects apply and serialise themselves. See the README for a worked example.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from fieldcal import pipeline, static
from fieldcal.calibration import Calibration
from fieldcal.errors import FieldcalError, InputError, InsufficientDataError, option
from fieldcal.gravity import local_gravity
from fieldcal.model import ModelKind
from fieldcal.recording import Chunk, Recording, chain


def read(path: str | Path, *, columns: Mapping[str, str] | None = None,
         rate_hz: float | None = None, units: Mapping[str, str] | None = None,
         headerless: str | None = None, topic: str | None = None,
         instance: int | None = None,
         joined: Mapping[str, str | Path] | None = None) -> Recording:
    """Open a log as a :class:`~fieldcal.recording.Recording`.

    The canonical CSV (``t``, ``ax ay az``, ``gx gy gz``, ``mx my mz``), or any
    format :mod:`fieldcal.io.formats` reads (Parquet, Feather, HDF5, MATLAB, ROS bags, PX4 ULog,
    ArduPilot DataFlash), recognised from its content.

    Parameters
    ----------
    path : str or Path
        A log file, or a folder (a ROS 2 bag, or table files making one recording).
    columns : Mapping, optional
        Canonical name -> the file's column name (``{"ax": "acc_x", "t": "time"}``).
    rate_hz : float, optional
        Sample rate of a log without time stamps.
    units : Mapping, optional
        Triad -> raw unit (``{"accel": "g", "gyro": "deg/s"}``); guessed when not given.
    headerless : str, optional
        The triad (``"mag"``) a CSV of three numeric columns without a header holds.
    topic, instance : optional
        The stream to read in a bag or flight log (``"/imu/data"``; instance 0, 1, ...).
    joined : Mapping, optional
        Triad -> a file of its own (``{"gyro": "gyro.mat", "mag": "mag.mat"}``): a recording
        in one file per sensor, joined on ``path``'s time stamps (:mod:`fieldcal.io.join`).

    Returns
    -------
    Recording
        The log's time (s) and triads, raw units, sensor frames; read in chunks when used.

    Raises
    ------
    InputError
        The file is missing, or cannot be read as a log (FormatError) with these options.
    """
    return _source(path, columns=columns, rate_hz=rate_hz, units=units, headerless=headerless,
                   topic=topic, instance=instance, joined=joined)[0]


def _source(path: str | Path, *, columns: Mapping[str, str] | None,
            rate_hz: float | None, units: Mapping[str, str] | None, headerless: str | None,
            topic: str | None, instance: int | None,
            joined: Mapping[str, str | Path] | None = None) -> tuple[Recording, str]:
    """Read the recording of a file, and say what was read, in words (``fieldcal inspect``)."""
    from fieldcal.io import formats  # noqa: PLC0415 - only when a file is read

    csv_options = {"headerless": headerless} if headerless and formats.detect(
        Path(path)) == "CSV" else {}
    recording, source = formats.open_source(Path(path), columns=dict(columns or {}) or None,
                                            rate_hz=rate_hz, units=dict(units or {}),
                                            topic=topic, instance=instance,
                                            joined=joined, **csv_options)
    # A CSV needs no words; another format says what was read from it.
    return recording, ("" if source.format == "CSV" and not source.paired
                       else source.line().removeprefix("format").strip())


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
        Triads to calibrate, from "accel", "gyro" (from the motions between the accelerometer's
        poses of a timed log) and "mag". Default: every triad of the log; then a triad that
        cannot be calibrated gets a note (``Calibrated.notes``) instead of a refusal, as long as
        another one is calibrated.
    field : float, optional
        The magnetometer's reference field strength, µT. Else computed by a geomagnetic model
        from ``latitude``, ``longitude``, ``altitude`` and ``date`` (ISO 8601; default today)
        when a longitude is given; else the calibrated field has unit norm.
    gravity, latitude, altitude : float, optional
        Local gravity in m/s², or a latitude (degrees) and altitude (m) to compute it
        (WGS84); default 9.80665.
    kind : {"auto", "full", "bias-scale"}
        Model of the accelerometer. "auto" (the default): full, or bias-scale when the poses
        are faces only and hold all six faces (they cannot observe the angles between the
        axes; a note says so).
    topic, instance
        For a bag or flight log: the stream to read (``fieldcal.read``).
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
    joined : Mapping, optional
        For a file: triad -> a file of its own (``{"gyro": "gyro.mat"}``), joined on the
        file's time stamps (``fieldcal.read``).
    force : bool
        Calibrate even when the pose coverage (or the motions, for the gyro) is insufficient.

    Returns
    -------
    Calibration
        One result per calibrated triad (``cal.accel``, ``cal.gyro``, ``cal.mag``): each
        corrects raw readings (..., 3) into calibrated units (m/s², rad/s, the field's unit),
        in the accelerometer's platform frame where it was calibrated too, with the 1σ of
        its parameters and its quality.

    Raises
    ------
    InputError
        Unusable input or arguments (the command line's exit 2).
    FieldcalError
        The data cannot support a calibration (InsufficientDataError, FitError: exit 3).

    Warns
    -----
    FieldcalWarning
        When the calibration is weak (marginal coverage, poses that disagree beyond noise).

    See Also
    --------
    analyse, fit : the same in two steps, with what was judged and fitted.
    """
    return fit(analyse(data, **options), force=force).calibration


class Analysis(NamedTuple):
    """A recording read and its accelerometer judged, before any fit (:func:`analyse`).

    Built by :func:`analyse`, fitted by :func:`fit`; read-only like every NamedTuple
    (:meth:`restricted` and :meth:`mag_alone` return changed copies). The fields are
    documented where they are declared.
    """

    accel: pipeline.AccelRun | pipeline.PointRun | None  #: None without an accelerometer
    recording: Recording
    sensors: tuple[str, ...]  #: the triads to calibrate
    latitude_deg: float | None = None  #: for the Earth rate in the gyro's bias
    field: pipeline.ReferenceField = pipeline.UNIT_FIELD  #: the magnetometer's reference
    #: The triads were not named: those that cannot be calibrated are noted, not refused.
    defaulted: bool = False
    #: Why the accelerometer could not be judged (a defaulted log with other triads).
    accel_refused: str = ""
    described: str = ""  #: what was read: format, streams, samples (a file's)
    rate_table_deg_s: float | None = None  #: the gyro is calibrated on a rate table at this rate
    #: How the log was read, the calibration file's ``input`` (:func:`fit` completes it).
    read: Mapping[str, Any] | None = None

    def restricted(self, sensors: tuple[str, ...]) -> Analysis:
        """Restrict the analysis to some of its triads.

        Parameters
        ----------
        sensors : tuple of str
            The triads to fit, among ``self.sensors``.

        Returns
        -------
        Analysis
            Fitting only ``sensors``: the accelerometer's judgement (and why it could not be
            judged) kept only when "accel" is among them.
        """
        return self._replace(sensors=sensors,
                             accel=self.accel if "accel" in sensors else None,
                             accel_refused=self.accel_refused if "accel" in sensors else "")

    def mag_alone(self) -> Analysis:
        """Fit the magnetometer alone, without the accelerometer's fit.

        Its coverage and spread need no accelerometer (``fieldcal inspect`` shows them); why
        the accelerometer could not be judged stays, for the message of a refusal.
        """
        return self._replace(sensors=("mag",), accel=None)


class Calibrated(NamedTuple):
    """A fitted analysis: the fitted runs (what a summary reports) and their calibration.

    Returned by :func:`fit`. ``accel``, ``gyro`` and ``mag`` are the pipeline's fitted runs
    (None for a triad not calibrated): what the summary and the report show, such as each
    pose's norm error. ``calibration`` is what ``calibrate`` returns and the file holds.
    """

    accel: pipeline.AccelRun | pipeline.PointRun | None
    gyro: pipeline.GyroRun | None
    calibration: Calibration
    notes: tuple[str, ...]  #: why a triad of the log was not calibrated, one line each
    mag: pipeline.MagRun | None = None
    recording_notes: tuple[str, ...] = ()  #: what the reader inferred about the log


def analyse(data: Recording | str | Path | np.ndarray, *,
            sensors: Sequence[str] | None = None, gravity: float | None = None,
            latitude: float | None = None, altitude: float | None = None,
            longitude: float | None = None, date: str | None = None,
            field: float | None = None,
            kind: str | ModelKind = "auto", rate_hz: float | None = None,
            units: Mapping[str, str] | None = None, columns: Mapping[str, str] | None = None,
            intervals: Sequence[tuple[float, float]] | None = None,
            settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
            points: bool | None = None, topic: str | None = None,
            instance: int | None = None, rate_table: float | None = None,
            joined: Mapping[str, str | Path] | None = None,
            progress: Callable[[int], None] | None = None,
            unit: Sequence[str | Path] = ()) -> Analysis:
    """Read a log and judge its poses: :func:`calibrate` up to the fit.

    Parameters
    ----------
    data : Recording, path, or array_like of shape (N, 3)
        As for :func:`calibrate`.
    sensors, gravity, latitude, altitude, longitude, date, field, kind : optional
        As for :func:`calibrate`.
    rate_hz, units, columns, intervals, points, topic, instance, rate_table, joined : optional
        As for :func:`calibrate`.
    settings : DetectorSettings, optional
        The static detector's window (s), shortest pose (s) and datasheet accel noise (raw
        units per sample).
    progress : callable, optional
        Called with the row count of every chunk read (by this analysis and its :func:`fit`).
    unit : sequence of path, optional
        More logs of the same unit (at other temperatures, say), read as ``data`` is and
        joined after it (``recording.chain``): one calibration of all their poses.

    Returns
    -------
    Analysis
        The recording and the accelerometer's judged poses (or point set), their coverage and
        advice, before any fit: what ``fieldcal inspect`` shows.

    Raises
    ------
    InputError
        Unusable input or arguments.
    FieldcalError
        The accelerometer's poses cannot support a calibration (InsufficientDataError).
    """
    sensors, settings = _checked(sensors, rate_table, settings)
    # One sensor named reads a headerless file as it, unless its own file is joined to this one.
    headerless = (sensors[0] if sensors is not None and len(sensors) == 1
                  and sensors[0] not in (joined or {}) else None)
    recording, described = _recording(data, rate_hz=rate_hz, units=units, columns=columns,
                                      headerless=headerless, topic=topic, instance=instance,
                                      joined=joined)
    if unit:
        if not isinstance(data, (str, Path)):
            raise InputError("unit gives more log files of the unit of a log file.")
        others = [_recording(path, rate_hz=rate_hz, units=units, columns=columns,
                             headerless=headerless, topic=topic, instance=instance)[0]
                  for path in unit]
        recording = chain([recording, *others], f"{recording.source} (+{len(others)} logs "
                          "of the unit)")
    if progress is not None:
        recording = _counted(recording, progress)
    missing = [name for name in sensors or () if name not in recording.triads]
    if missing:
        raise InputError(f"{recording.source} has no {' or '.join(missing)} to calibrate (it "
                         f"holds {', '.join(recording.triads) or 'no triad'}): drop "
                         f"{' and '.join(missing)} from {option('sensors')}.")
    chosen = tuple(sensors) if sensors else tuple(recording.triads)
    if "gyro" in chosen and not recording.timed and sensors:
        raise InputError(f"The gyro of {recording.source} cannot be calibrated: the log has no "
                         f"time, and integrating the gyro needs {option('rate')}.")
    try:
        model = None if kind == "auto" else ModelKind(kind)
    except ValueError as err:
        raise InputError(f"Unknown model {kind!r}: give 'auto', 'full' or 'bias-scale'.") from err
    reference = _reference_field(field, latitude, longitude, altitude, date)
    run, refused = None, ""
    if "accel" in chosen:
        run, refused = _judged_accel(
            recording, chosen, defaulted=not sensors,
            gravity=local_gravity(gravity, latitude, altitude), kind=model, settings=settings,
            intervals=intervals, points=points,
            keep_motions="gyro" in chosen and rate_table is None, keep_mag="mag" in chosen)
    elif "gyro" in chosen and sensors:
        raise InputError(_no_accel_for_gyro(recording))
    read = _read_record(data, recording, rate_hz=rate_hz, units=units, columns=columns,
                        headerless=headerless, topic=topic, instance=instance,
                        intervals=intervals, joined=joined)
    if unit:
        read["unit"] = [Path(path).name for path in unit]
    return Analysis(accel=run, recording=recording, sensors=chosen, latitude_deg=latitude,
                    field=reference, defaulted=not sensors, accel_refused=refused,
                    described=described, rate_table_deg_s=rate_table, read=read)


def _checked(sensors: Sequence[str] | None, rate_table: float | None,
             settings: static.DetectorSettings
             ) -> tuple[Sequence[str] | None, static.DetectorSettings]:
    """Check the triads named and the rate table's rate; a rate table implies the gyro."""
    if isinstance(sensors, str) or (sensors is not None and not sensors):
        raise InputError(f"sensors must be a sequence of triad names such as ('accel',), got "
                         f"{sensors!r}.")
    unsupported = [name for name in sensors or () if name not in pipeline.SENSORS]
    if unsupported:
        raise InputError(f"Cannot calibrate {', '.join(unsupported)}: fieldcal calibrates "
                         f"{', '.join(pipeline.SENSORS)}.")
    if rate_table is not None:
        if not (math.isfinite(rate_table) and 1e-3 <= abs(rate_table) <= 1e4):
            raise InputError(f"{option('rate_table')} must be the table's non-zero rate in °/s, "
                             f"0.001 to 10000 either way, got {rate_table:g}.")
        if sensors is not None and "gyro" not in sensors:
            raise InputError(f"{option('rate_table')} calibrates the gyro: add it to "
                             f"{option('sensors')}.")
        # The table turns the poses about gravity: the detector's gyro gate does not apply.
        settings = dataclasses.replace(settings, gyro_gate_rad_s=math.inf)
        sensors = sensors or ("accel", "gyro")
    return sensors, settings


def _judged_accel(recording: Recording, chosen: tuple[str, ...], *, defaulted: bool,
                  gravity: float, kind: ModelKind | None, settings: static.DetectorSettings,
                  intervals: Sequence[tuple[float, float]] | None, points: bool | None,
                  keep_motions: bool, keep_mag: bool
                  ) -> tuple[pipeline.AccelRun | pipeline.PointRun | None, str]:
    """Judge the accelerometer's poses.

    When it cannot be and other triads may be calibrated (the triads were not named), say why
    it cannot (else the error is raised).
    """
    try:
        return pipeline.analyse(recording, gravity=gravity, kind=kind, settings=settings,
                                intervals=_intervals(intervals), points=points,
                                keep_motions=keep_motions, keep_mag=keep_mag), ""
    except FieldcalError as err:
        if not defaulted or "mag" not in chosen or isinstance(err, InputError):
            raise
        return None, str(err.args[0])


def _read_record(data: Recording | str | Path | np.ndarray, recording: Recording, *,
                 rate_hz: float | None, units: Mapping[str, str] | None,
                 columns: Mapping[str, str] | None, headerless: str | None,
                 topic: str | None, instance: int | None,
                 intervals: Sequence[tuple[float, float]] | None,
                 joined: Mapping[str, str | Path] | None) -> dict[str, Any]:
    """Record how the log was read: the calibration file's ``input``, as far as reading tells.

    See docs/calibration-file.md: what ``apply`` and ``report`` need to read the log again as it
    was read.
    """
    record: dict[str, Any] = {"time": recording.time}
    if isinstance(data, (str, Path)):
        from fieldcal.io import formats  # noqa: PLC0415 - only when a file is read

        record["format"] = formats.detect(Path(data))
        # The first of joined files is the accelerometer's (fieldcal.io.join).
        triad = headerless or ("accel" if joined else None)
        if triad and record["format"] == "CSV":
            record["headerless"] = triad
    if recording.rate_hz is not None:
        record["rate_hz"] = recording.rate_hz
        record["rate"] = "given" if rate_hz is not None else "stated"
    if columns:
        record["columns"] = dict(columns)
    if joined:
        record["joined"] = {name: Path(file).name for name, file in joined.items()}
    if topic is not None:
        record["topic"] = topic
    if instance is not None:
        record["instance"] = instance
    given = dict(units or {})
    record["units"] = {name: {"given": given.get(name, "auto")} for name in recording.triads}
    if intervals is not None:
        record["intervals"] = [list(span) for span in _intervals(intervals) or []]
    return record


def _completed_record(analysis: Analysis, results: Mapping[str, Any]) -> dict[str, Any] | None:
    """Complete the ``input`` record with what the analysis and the fits found.

    The points mode, the rate estimated from the stamps, each calibrated triad's raw unit as
    resolved.
    """
    if analysis.read is None:
        return None
    record = {**analysis.read,
              "units": {name: dict(unit) for name, unit in analysis.read["units"].items()}}
    if analysis.accel is not None:
        record["points"] = isinstance(analysis.accel, pipeline.PointRun)
        reduced = analysis.accel.reduced
        if "rate_hz" not in record and reduced is not None and reduced.rate_hz is not None:
            record["rate_hz"], record["rate"] = float(reduced.rate_hz), "estimated"
    for name, result in results.items():
        if name in record["units"]:
            record["units"][name]["resolved"] = result.units
    return record


def fit(analysis: Analysis, *, force: bool = False, gyro_model: str = "auto") -> Calibrated:
    """Fit an analysis: each triad of it, in turn.

    The accelerometer, then the gyroscope from the motions between the accelerometer's poses,
    then the magnetometer (in the accelerometer's frame when it was calibrated too).

    A triad named in ``sensors`` that cannot be calibrated is refused; one calibrated because
    the log has it (``sensors`` not given) gets a note saying why it was not, as long as some
    other triad was calibrated.

    Parameters
    ----------
    analysis : Analysis
        What :func:`analyse` returned.
    force : bool
        Calibrate even when the pose coverage (or the motions, for the gyro) is insufficient.
    gyro_model : str
        One of ``gyro.GYRO_MODELS``, or "auto": the one the motions choose
        (``pipeline.fit_gyro``); a report refits a calibration file's with its own.

    Returns
    -------
    Calibrated
        The fitted runs, the calibration and the notes of the triads left out.

    Raises
    ------
    InputError
        No triad to calibrate, or one named that the log cannot give.
    FieldcalError
        A named triad's calibration is refused (InsufficientDataError, FitError).

    Warns
    -----
    FieldcalWarning
        When a calibration is weak.
    """
    results: dict[str, Any] = {}
    notes: list[str] = []
    refusals: list[tuple[str, FieldcalError]] = []
    run = gyro_run = mag_run = None

    def refused(name: str, err: FieldcalError) -> None:
        if not analysis.defaulted:
            raise err
        refusals.append((name, err))
        notes.append(f"the {name} was not calibrated: {str(err.args[0]).rstrip('.')}")

    if analysis.accel_refused:
        notes.append(f"the accel was not calibrated: {analysis.accel_refused.rstrip('.')}")
    if analysis.accel is not None:
        try:
            run = pipeline.fit(analysis.accel, force=force)
            results["accel"] = pipeline.result(run)
        except FieldcalError as err:
            if "mag" not in analysis.sensors:
                raise
            refused("accel", err)
    if "gyro" in analysis.sensors:
        try:
            gyro_run = _fit_gyro(analysis, run, force=force, model=gyro_model)
            results["gyro"] = pipeline.gyro_result(gyro_run)
        except FieldcalError as err:
            refused("gyro", err)
    if "mag" in analysis.sensors:
        try:
            mag_run = pipeline.fit_mag(pipeline.analyse_mag(
                analysis.recording, run or analysis.accel, accel_result=results.get("accel"),
                field=analysis.field, gravity_rows="accel" in analysis.sensors), force=force)
            results["mag"] = pipeline.mag_result(mag_run)
        except FieldcalError as err:
            refused("mag", err)
    if not results:
        raise _nothing_calibrated(analysis, refusals)
    return Calibrated(accel=run, gyro=gyro_run, mag=mag_run, notes=tuple(notes),
                      recording_notes=analysis.recording.notes,
                      calibration=Calibration(sensors=results,
                                              source=Path(analysis.recording.source).name,
                                              input=_completed_record(analysis, results)))


def _fit_gyro(analysis: Analysis, accel: pipeline.AccelRun | pipeline.PointRun | None, *,
              force: bool, model: str) -> pipeline.GyroRun:
    """Fit the gyro from the motions between the fitted accelerometer's poses.

    On a rate table, from the norm of its pose means.
    """
    if accel is None:
        raise InputError(_no_accel_for_gyro(analysis.recording))
    why = _no_gyro(analysis.recording, accel)
    if why or not isinstance(accel, pipeline.AccelRun):
        raise InputError(f"The gyro cannot be calibrated: {why}.")
    table = analysis.rate_table_deg_s
    return pipeline.fit_gyro(pipeline.analyse_gyro(
        analysis.recording, accel, latitude_deg=analysis.latitude_deg,
        rate_table_rad_s=None if table is None else math.radians(table)), force=force,
        model=model)


def _nothing_calibrated(analysis: Analysis, refusals: list[tuple[str, FieldcalError]]
                        ) -> FieldcalError:
    """Say why no triad of the log was calibrated.

    Each triad's own reason on a line, as inspect gives them; a refusal (exit 3) when some
    triad's data could be judged, else unusable input. A single triad's error is its own.
    """
    if not refusals:
        return InputError(f"{analysis.recording.source} has none of the triads to calibrate "
                          f"({', '.join(analysis.sensors) or 'none named'}).")
    if len(refusals) == 1 and not analysis.accel_refused:
        return refusals[0][1]
    reasons = ([("accel", analysis.accel_refused)] if analysis.accel_refused else []) + [
        (name, str(err.args[0])) for name, err in refusals]
    text = (f"{analysis.recording.source}: no triad could be calibrated:\n"
            + "\n".join(f"  {name}: {reason}" for name, reason in reasons))
    judged = analysis.accel_refused or any(not isinstance(err, InputError)
                                           for _, err in refusals)
    return InsufficientDataError(text) if judged else InputError(text)


def _counted(recording: Recording, progress: Callable[[int], None]) -> Recording:
    """Wrap the recording to call ``progress`` with the rows of every chunk it yields."""
    read = recording.chunks

    def chunks(rows: int) -> Iterator[Chunk]:
        for chunk in read(rows):
            progress(len(chunk.t))
            yield chunk

    return dataclasses.replace(recording, _read=chunks)


def _no_accel_for_gyro(recording: Recording) -> str:
    """Why a gyro without a calibrated accelerometer is not calibrated."""
    if "accel" not in recording.triads:
        return (f"{recording.source} has no accelerometer columns ax, ay, az: the gyro is "
                "calibrated from the motions between the accelerometer's poses, so record both.")
    return ("The gyro is calibrated from the motions between the accelerometer's poses, and the "
            "accelerometer was not calibrated.")


def _no_gyro(recording: Recording, run: pipeline.AccelRun | pipeline.PointRun) -> str:
    """Why the gyro of this recording cannot be calibrated ('' when it can be tried)."""
    if isinstance(run, pipeline.PointRun):
        return "a point set has no motions between held poses"
    if not recording.timed:
        return f"the log has no time: integrating the gyro needs {option('rate')}"
    return ""


def _reference_field(field: float | None, latitude: float | None, longitude: float | None,
                     altitude: float | None, date: str | None) -> pipeline.ReferenceField:
    """Choose the magnetometer's reference field.

    A given norm (µT), a geomagnetic model's at a place and date, or a unit norm.
    """
    if field is not None:
        # 1 nT to 10 mT: beyond, the figure is in another unit (or a typo), and squares of
        # the field overflow or vanish in the fit.
        if not (math.isfinite(field) and 1e-3 <= field <= 1e4):
            raise InputError(f"The field strength must be a positive number of µT, from 0.001 "
                             f"(1 nT) to 10000 (10 mT), got {option('field')} {field:g}.")
        if longitude is not None or date is not None:
            raise InputError(f"{option('field')} gives the field strength: leave out "
                             f"{option('longitude')} and {option('date')}, which compute it.")
        return pipeline.ReferenceField(norm=float(field), units="uT", reference="given")
    if longitude is None:
        if date is not None:
            raise InputError(f"{option('date')} needs {option('latitude')} and "
                             f"{option('longitude')} to compute the field there.")
        return pipeline.UNIT_FIELD
    if latitude is None:
        raise InputError(f"{option('longitude')} needs {option('latitude')} too.")
    import datetime  # noqa: PLC0415 - only when the field is computed

    from fieldcal import geomag  # noqa: PLC0415

    try:
        day = datetime.date.fromisoformat(date) if date else datetime.date.today()
    except ValueError as err:
        raise InputError(f"{option('date')} takes a date as YYYY-MM-DD, got {date!r}.") from err
    computed = geomag.reference_field(latitude, longitude, altitude or 0.0, day)
    return pipeline.ReferenceField(
        norm=computed.norm_uT, units="uT",
        reference=f"{computed.model} at {latitude:g}°, {longitude:g}°, "
                  f"{altitude or 0.0:g} m on {day.isoformat()}")


def _recording(data: Recording | str | Path | np.ndarray, *, rate_hz: float | None,
               units: Mapping[str, str] | None, columns: Mapping[str, str] | None,
               headerless: str | None = None, topic: str | None = None,
               instance: int | None = None,
               joined: Mapping[str, str | Path] | None = None) -> tuple[Recording, str]:
    if not isinstance(data, (str, Path)) and (topic is not None or instance is not None):
        raise InputError("topic and instance choose a stream in a file.")
    if not isinstance(data, (str, Path)) and joined:
        raise InputError("joined gives files to join with a log file.")
    if isinstance(data, Recording):
        if rate_hz is not None or columns:
            raise InputError("rate_hz and columns describe a file or an array; a Recording "
                             "already has its time and triads.")
        return (data.with_units(**dict(units)) if units else data), ""
    if isinstance(data, (str, Path)):
        return _source(data, rate_hz=rate_hz, units=units, columns=columns,
                       headerless=headerless, topic=topic, instance=instance, joined=joined)
    if columns:
        raise InputError("columns maps a file's header; an array has no header.")
    samples = np.asarray(data, dtype=float)
    if samples.ndim != 2 or samples.shape[1] != 3:
        raise InputError(f"Expected raw accelerometer samples of shape (N, 3), got "
                         f"{samples.shape}.")
    return Recording.from_arrays(accel=samples, rate_hz=rate_hz, units=units), ""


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
    """Read and validate a calibration file.

    Parameters
    ----------
    path : str or Path
        A calibration file (``fieldcal calibrate``'s ``.cal.json``, docs/calibration-file.md).

    Returns
    -------
    Calibration
        As :func:`calibrate` returned it when the file was saved.

    Raises
    ------
    FormatError
        The file is not a valid calibration file (its schema, or its values).
    """
    return Calibration.load(path)
