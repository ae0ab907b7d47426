"""The Python API: read a log, calibrate it, save, load and apply calibrations.

In the style of scipy's Rotation and imucal's calibration objects: functions build objects,
objects apply and serialise themselves. See the README for a worked example.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fieldcal import pipeline, static
from fieldcal.calibration import Calibration
from fieldcal.errors import InputError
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


def calibrate(data: Recording | str | Path | np.ndarray, *,
              sensors: Sequence[str] | None = None, gravity: float | None = None,
              latitude: float | None = None, altitude: float | None = None,
              kind: str | ModelKind = ModelKind.FULL, rate_hz: float | None = None,
              units: Mapping[str, str] | None = None,
              intervals: Sequence[tuple[float, float]] | None = None,
              settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
              points: bool | None = None, force: bool = False) -> Calibration:
    """Calibrate a recording, a log file, or raw accelerometer samples.

    Parameters
    ----------
    data : Recording, path, or array_like of shape (N, 3)
        An array is raw accelerometer samples: a continuous log when ``rate_hz`` is given,
        else untimed static samples, split at their pose changes. It is reduced in chunks,
        so a long log costs little memory.
    sensors : sequence of str, optional
        Triads to calibrate; default every triad present that fieldcal can calibrate.
    gravity, latitude, altitude : float, optional
        Local gravity in m/s², or a latitude (degrees) and altitude (m) to compute it
        (WGS84); default 9.80665.
    kind : {"full", "bias-scale"}
        Model of the accelerometer.
    rate_hz, units
        For an array; ``units`` also states the raw unit of a recording's triads.
    intervals : sequence of (start, end), optional
        Static intervals to use instead of detecting them (seconds, or sample indices).
    points : bool, optional
        True: every row is one observation (a point set, as Magneto reads it); False: held
        poses. Default: recognised for untimed data whose consecutive rows differ far beyond
        the noise.
    force : bool
        Calibrate even when the pose coverage is insufficient.

    Warns
    -----
    FieldcalWarning
        When the calibration is weak (marginal coverage, poses that disagree beyond noise).
    """
    if isinstance(data, Recording):
        recording = data.with_units(**dict(units)) if units else data
    elif isinstance(data, (str, Path)):
        recording = read(data, rate_hz=rate_hz, units=units)
    else:
        samples = np.asarray(data, dtype=float)
        if samples.ndim != 2 or samples.shape[1] != 3:
            raise InputError(f"Expected raw accelerometer samples of shape (N, 3), got "
                             f"{samples.shape}.")
        recording = Recording.from_arrays(accel=samples, rate_hz=rate_hz, units=units)
    wanted = tuple(sensors) if sensors is not None else tuple(
        name for name in pipeline.SENSORS if name in recording.triads)
    unsupported = [name for name in wanted if name not in pipeline.SENSORS]
    if unsupported:
        raise InputError(f"Cannot calibrate {', '.join(unsupported)}: only accelerometer "
                         "calibration exists yet (sensors=('accel',)).")
    run = pipeline.analyse(recording, gravity=local_gravity(gravity, latitude, altitude),
                           kind=ModelKind(kind), settings=settings,
                           intervals=None if intervals is None else list(intervals),
                           points=points)
    run = pipeline.fit(run, force=force)
    source = Path(recording.source).name if isinstance(data, (str, Path)) else None
    return Calibration(sensors={"accel": pipeline.result(run)}, source=source)


def load(path: str | Path) -> Calibration:
    """Read and validate a calibration file."""
    return Calibration.load(path)
