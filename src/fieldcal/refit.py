"""Read and fit a log again as its calibration file records that it was made.

``fieldcal report`` draws its figures from the log a calibration was made from (or another
log of the same sensors), and ``fieldcal apply`` corrects a log of them: the log is read and
fitted as the file records, wherever the caller left an option unset. The options are the
keywords of :func:`fieldcal.api.analyse`; the policy is here, so that every shell follows it.
"""

from __future__ import annotations

from collections.abc import Callable, Container, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from fieldcal.api import Analysis, analyse, read
from fieldcal.calibration import Calibration
from fieldcal.errors import FieldcalError, InputError, option
from fieldcal.units import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS

#: The reading keywords of :func:`fieldcal.api.analyse` that a calibration file's ``input``
#: records, in the order their notes are given.
READING = ("columns", "rate_hz", "topic", "instance", "points")


class Refit(NamedTuple):
    """How to fit a log as its calibration was fitted (:func:`fit_options`)."""

    force: bool  #: the file's coverage was insufficient, so its fit was forced
    gyro_model: str  #: the gyro's model, 'auto' without a gyro
    units: dict[str, str]  #: triad -> the raw unit the file records, for units left to auto


def fit_options(calibration: Calibration, options: dict[str, Any],
                given: Container[str]) -> Refit:
    """Fit as ``calibration`` was fitted, where the options leave it open.

    Parameters
    ----------
    calibration : Calibration
        The calibration whose log is fitted again.
    options : dict
        :func:`fieldcal.api.analyse`'s keywords, changed in place: the accelerometer's model
        (``kind``) unless given, its reference ``gravity`` unless it or a ``latitude`` is
        given, the gyro's ``rate_table`` and the magnetometer's reference ``field`` (unless
        it or a ``longitude`` is given) as the file records them.
    given : Container of str
        The options set by the caller, as :data:`fieldcal.errors.API_OPTIONS` names them
        (``"model"``, ``"accel_units"``...): a raw unit given is used, even ``"auto"``.

    Returns
    -------
    Refit
        The fit's other options, and the raw units the file records.
    """
    sensors, forced, units = calibration.sensors, False, {}
    if "accel" in sensors:
        accel = calibration.accel
        if "model" not in given:
            options["kind"] = accel.kind.value
        if "accel_units" not in given and accel.units in ACCEL_UNITS:
            units["accel"] = accel.units
        if options["gravity"] is None and options["latitude"] is None:
            options["gravity"] = accel.reference_norm
        coverage = accel.quality.coverage
        forced = coverage is not None and coverage.verdict == "insufficient"
    gyro_model = "auto"
    if "gyro" in sensors:
        gyro = calibration.gyro
        gyro_model = gyro.kind
        if "gyro_units" not in given and gyro.units in GYRO_UNITS:
            units["gyro"] = gyro.units
        if options["rate_table"] is None and gyro.rate_table is not None:
            options["rate_table"] = gyro.rate_table.rate_deg_s
    if "mag" in sensors:
        mag = calibration.mag
        if "mag_units" not in given and mag.units in MAG_UNITS:
            units["mag"] = mag.units
        if options["field"] is None and options["longitude"] is None and \
                mag.calibrated_units != "1":
            options["field"] = mag.reference_norm
        forced = forced or mag.quality.coverage.verdict == "insufficient"
    return Refit(force=forced, gyro_model=gyro_model, units=units)


class Reading(NamedTuple):
    """How the calibration file records that its log was read (:func:`reading`)."""

    #: The triad of a headerless CSV: the recorded one, else the calibration's only triad.
    headerless: str | None
    #: The static intervals given to the calibration, (start, end) each; None when none were.
    intervals: list[tuple[float, float]] | None
    #: (keyword, given, recorded) for every reading option given that the file records
    #: otherwise: the given one is used.
    differing: tuple[tuple[str, Any, Any], ...]


def reading(calibration: Calibration, options: dict[str, Any]) -> Reading:
    """Read a log as ``calibration``'s file records that its log was read.

    Parameters
    ----------
    calibration : Calibration
        The calibration; its ``input`` record says how its log was read.
    options : dict
        Reading keywords of :func:`fieldcal.api.analyse` (those of :data:`READING` present,
        and ``intervals``), changed in place: each left unset (None) takes the recorded
        value. A keyword absent is not the caller's to set (``apply`` detects no poses).

    Returns
    -------
    Reading
        The recorded headerless triad and intervals, and the options given that differ.
    """
    record = calibration.input or {}
    recorded = {"columns": record.get("columns") or None,
                "rate_hz": record.get("rate_hz") if record.get("rate") == "given" else None,
                "topic": record.get("topic"), "instance": record.get("instance"),
                "points": record.get("points")}
    differing = []
    for key in READING:
        value = recorded[key]
        if key not in options or value is None:
            continue
        if options[key] is None:
            options[key] = dict(value) if key == "columns" else value
        elif options[key] != value:
            differing.append((key, options[key], value))
    triads = tuple(calibration.sensors)
    headerless = record.get("headerless") or (triads[0] if len(triads) == 1 else None)
    intervals = None
    if record.get("intervals") and "intervals" in options:
        intervals = [(float(a), float(b)) for a, b in record["intervals"]]
    return Reading(headerless=headerless, intervals=intervals, differing=tuple(differing))


def analyse_log(log: Path, options: Mapping[str, Any], units: Mapping[str, str],
                progress: Callable[[int], None] | None = None, *,
                headerless: str | None = None,
                intervals: list[tuple[float, float]] | None = None) -> Analysis:
    """:func:`fieldcal.api.analyse` of ``log`` with ``units`` stated for the triads it holds.

    A report may show another log of the calibration's sensors, without some of them;
    ``headerless`` and ``intervals`` apply as the calibration file records them (a
    :class:`Reading`'s), where ``options`` give none.
    """
    options = dict(options)
    sensors = options["sensors"]
    if options["intervals"] is None:
        options["intervals"] = intervals
    joined = options.pop("joined")
    recording = read(log, columns=options.pop("columns"), rate_hz=options.pop("rate_hz"),
                     units=options.pop("units"), topic=options.pop("topic"),
                     instance=options.pop("instance"), joined=joined,
                     headerless=sensors[0] if sensors and len(sensors) == 1
                     and sensors[0] not in (joined or {}) else
                     (headerless if headerless and _is_csv(log) else None))
    stated = {name: unit for name, unit in units.items() if name in recording.triads}
    return analyse(recording.with_units(**stated), progress=progress, **options)


def unlike(err: FieldcalError, log: Path, options: Mapping[str, Any],
           recorded: Mapping[str, str], cal_name: str) -> FieldcalError:
    """Why ``log``, read in the raw units the calibration records, is unusable.

    ``err``, unless its accelerometer reads well in a unit of its own (a log of another
    sensor, or of another logger setting), which is then what is wrong (not an option the
    user did not give).
    """
    if "accel" not in recorded:
        return err
    try:
        # Any: an AccelRun or a PointRun, which lacks units (a known bug, left as it was).
        judged: Any = analyse_log(log, options, {}).accel
    except FieldcalError:
        return err
    if judged is None or judged.units == recorded["accel"]:
        return err
    return InputError(f"{log} does not match {cal_name}: its accelerometer reads in "
                      f"{judged.units}, the calibration's in {recorded['accel']} (another "
                      "sensor, or another logger setting): give the log the calibration was "
                      "made from, or another log of the same sensor.")


def joined_note(calibration: Calibration, joined: Mapping[str, Any] | None, cal_name: str,
                triads: tuple[str, ...]) -> str | None:
    """Word the note that ``calibration`` was made from a recording in several files.

    Given when the files of some triads were not ``joined`` again and the log read (holding
    ``triads``) lacks them; a log that holds them all needs none (the note would be wrong).
    """
    files = (calibration.input or {}).get("joined") or {}
    missing = [name for name in files if name not in (joined or {}) and name not in triads]
    if not missing:
        return None
    flags = [option(f"{name}_file") for name in missing]
    return (f"{cal_name} was made from a recording in several files (" + ", ".join(
        f"{flag} {files[name]}" for flag, name in zip(flags, missing, strict=True))
        + f"): give {' and '.join(flags)} again to read the {' and '.join(missing)} too")


def calibrations_sensors(analysis: Analysis, calibration: Calibration, log: Path | None,
                         cal_name: str) -> tuple[Analysis, tuple[str, ...]]:
    """Restrict the analysis to the calibration's sensors (what a report shows).

    Returns it and those of the sensors the log lacks; InputError when it has none of them.
    """
    kept = tuple(name for name in analysis.sensors if name in calibration.sensors)
    lacking = tuple(name for name in calibration.sensors
                    if name not in analysis.recording.triads)
    if not kept:
        named = ", ".join(calibration.sensors)
        raise InputError(f"{log} has none of {cal_name}'s sensors ({named}): give the log "
                         "it was made from, or another log of the same sensors."
                         if len(lacking) == len(calibration.sensors) else
                         f"{option('sensors')} names none of {cal_name}'s sensors ({named}).")
    return analysis.restricted(kept), lacking


def _is_csv(path: Path) -> bool:
    from fieldcal.io import formats  # noqa: PLC0415 - only when a file is read

    return formats.detect(path) == "CSV"
