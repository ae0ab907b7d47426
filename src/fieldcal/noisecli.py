"""The ``fieldcal noise`` and ``fieldcal diff`` commands (docs/noise.md).

Registered on the ``fieldcal`` group by :mod:`fieldcal.cli`, which maps their errors to the
exit codes in one place. Heavy modules are imported inside the commands.
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from fieldcal.cli_options import reading_option
from fieldcal.errors import FieldcalWarning, InputError, InsufficientDataError, option
from fieldcal.units import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS

if TYPE_CHECKING:
    import numpy as np

#: ``fieldcal diff --fail-on-change``: some parameter changed beyond its error bars (the
#: batch's "some units failed" code, SPEC's 4).
EXIT_CHANGED = 4


def _existing(path: str, folder: bool = False) -> Path:
    """Check an input exists (a folder only where ``folder``) and is no FIFO or device."""
    from fieldcal.io.files import missing  # noqa: PLC0415
    from fieldcal.io.formats import regular  # noqa: PLC0415

    source = Path(path)
    if not source.exists():
        raise missing(source)
    if source.is_dir():
        if not folder:
            raise InputError(f"{source} is a folder, not a file.")
    else:
        regular(source)
    return source


@click.command("noise")
@click.argument("log", metavar="LOG")
@click.option("-o", "--output", type=click.Path(), metavar="NOISE.json",
              help="Noise file to write [default: LOG's name with .noise.json, in the current "
              "folder].")
@click.option("--kalibr", "kalibr_path", type=click.Path(), metavar="IMU.yaml",
              help="Also write Kalibr's imu.yaml: the worst axis of the accelerometer's and "
              "gyro's noise density and random walk, in SI units.")
@click.option("--rostopic", default="/imu0", show_default=True,
              help="The IMU topic --kalibr's file names.")
@click.option("--report", "report_path", type=click.Path(), metavar="PAGE.html",
              help="Also write the Allan-deviation page with the fitted slopes (the report "
              "extra: matplotlib).")
@click.option("--cal", "cal_path", type=click.Path(), metavar="CAL.json",
              help="Apply this calibration first: its triads in m/s^2, rad/s and its field "
              "unit.")
@reading_option("columns", "Map other headers to canonical names (as for calibrate).")
@reading_option("rate_hz", "Sample rate in Hz for a log without a t column.")
@reading_option("topic", "Stream to read in a bag, flight log or HDF5 file.")
@reading_option("instance", "Sensor instance of a flight log [default: 0].")
@reading_option("gyro_file", "The gyro's own file of the same recording, joined on LOG's time "
                "stamps.")
@reading_option("mag_file", "The magnetometer's own file, joined on LOG's time stamps.")
@click.option("--sensors", help="Triads to analyse, from accel, gyro, mag [default: every "
              "triad of the log].")
@click.option("--accel-units", default="auto", show_default=True,
              type=click.Choice(["auto", *ACCEL_UNITS]),
              help="Unit of the raw accel columns (auto: recognised from the norm).")
@click.option("--gyro-units", default="auto", show_default=True,
              type=click.Choice(["auto", *GYRO_UNITS]),
              help="Unit of the raw gyro columns (auto: recognised from the level and noise).")
@click.option("--mag-units", default="auto", show_default=True,
              type=click.Choice(["auto", *MAG_UNITS]), help="Unit of the raw mag columns.")
@click.option("--per-octave", type=click.IntRange(1, 16), default=1, show_default=True,
              help="Cluster times per octave.")
@click.option("--force", is_flag=True, help="Analyse a log that is not still (with a warning).")
@click.option("--quiet", "-q", is_flag=True, help="No summary on stdout.")
@click.option("--overwrite", is_flag=True, help="Replace the output files if they exist.")
def noise_command(log: str, output: str | None, kalibr_path: str | None, rostopic: str,
                  report_path: str | None, cal_path: str | None, per_octave: int,
                  force: bool, quiet: bool, overwrite: bool, **reading: Any) -> None:
    """Measure each axis's noise from a long still recording (docs/noise.md).

    From the overlapping Allan deviation: white noise N (at τ = 1 s on the −½ slope), bias
    instability B (the flat minimum / 0.664) and rate random walk K (at τ = 3 s on the +½
    slope), each with its 68.3 % interval.

    Leave the device resting, untouched, for as long as K needs (the output says how long:
    hours for MEMS sensors). A log that moves is refused (exit 3) unless --force.
    """
    from fieldcal import noisereport  # noqa: PLC0415
    from fieldcal.calibration import Calibration  # noqa: PLC0415
    from fieldcal.io.files import Outputs  # noqa: PLC0415

    source = _existing(log, folder=True)
    joined = {name: _existing(reading[f"{name}_file"]) for name in ("gyro", "mag")
              if reading[f"{name}_file"] is not None}
    cal_file = _existing(cal_path) if cal_path is not None else None
    outputs = Outputs([source, *joined.values(), *([cal_file] if cal_file else [])],
                      overwrite=overwrite)
    target = outputs.add(Path(output) if output else Path(source.stem + ".noise.json"))
    kalibr = outputs.add(Path(kalibr_path), "--kalibr") if kalibr_path else None
    page = outputs.add(Path(report_path), "--report") if report_path else None
    calibration = Calibration.load(cal_file) if cal_file is not None else None
    run = _measure(source, joined, calibration, cal_file, reading, per_octave)
    _check_still(run, force)
    kalibr_text = noisereport.kalibr_yaml(run, rostopic) if kalibr is not None else None
    page_text = noisereport.page(run) if page is not None else None
    with outputs:
        outputs.write(target, json.dumps(noisereport.document(run, _utc_now()), indent=2,
                                         allow_nan=False) + "\n")
        if kalibr is not None and kalibr_text is not None:
            outputs.write(kalibr, kalibr_text)
        if page is not None and page_text is not None:
            outputs.write(page, page_text)
    if not quiet:
        lines = noisereport.summary_lines(run)
        lines += [f"wrote     {path}" for path in (target, kalibr, page) if path is not None]
        click.echo("\n".join(lines))


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _check_still(run: Any, force: bool) -> None:
    """Refuse (or, with --force, warn about) a record whose deviation shows motion."""
    from fieldcal.noise import MOTION_RATIO  # noqa: PLC0415

    for name, noise in run.sensors.items():
        moved = noise.moved
        if moved is None:
            continue
        text = (f"{run.source} is not still: the {name}'s {'xyz'[moved.axis]} axis deviates "
                f"{moved.ratio:.0f}x its white noise at τ = {moved.tau_s:.3g} s (a still "
                f"sensor stays within {MOTION_RATIO:g}x). Record with the device resting "
                "untouched on a firm, vibration-free surface, or cut the log to its still part")
        if not force:
            raise InsufficientDataError(f"{text}; {option('force')} analyses it anyway.")
        warnings.warn(FieldcalWarning(f"{text}: its figures are not the sensor's noise."),
                      stacklevel=2)


def _open(source: Path, joined: Mapping[str, Path], reading: Mapping[str, Any]) -> Any:
    from fieldcal.io import formats  # noqa: PLC0415
    from fieldcal.io.columns import parse_columns  # noqa: PLC0415

    sensors = [s.strip() for s in (reading["sensors"] or "").split(",") if s.strip()]
    units = {"accel": reading["accel_units"], "gyro": reading["gyro_units"],
             "mag": reading["mag_units"]}
    return formats.read(source, columns=parse_columns(reading["columns"]) or None,
                        rate_hz=reading["rate_hz"], units=units, topic=reading["topic"],
                        instance=reading["instance"], sensors=sensors or None,
                        **({"joined": dict(joined)} if joined else {}))


def _measure(source: Path, joined: Mapping[str, Path], calibration: Any,
             cal_file: Path | None, reading: Mapping[str, Any], per_octave: int) -> Any:
    """Read the log once, accumulating every triad's Allan variance; then the figures."""
    import numpy as np  # noqa: PLC0415 - start-up (fieldcal --help) stays without numpy

    from fieldcal.noise import AllanAccumulator, SensorNoise  # noqa: PLC0415
    from fieldcal.noisereport import NoiseRun  # noqa: PLC0415

    recording = _open(source, joined, reading)
    if not recording.timed:
        raise InputError(f"{source} has no time stamps: give its sample rate with "
                         f"{option('rate')}.")
    triads = recording.triads
    applied = [n for n in triads if calibration is not None and n in calibration.sensors]
    accumulator = AllanAccumulator(3 * len(triads), per_octave=per_octave)
    sums = np.zeros(3 * len(triads))
    whole = np.ones(len(triads), dtype=bool)
    first_t = last_t = math.nan
    for chunk in recording.chunks():
        columns = []
        for k, name in enumerate(triads):
            values = chunk.triads[name]
            whole[k] &= bool(np.all(values == np.round(values)))
            if name == "gyro" and name in applied:
                # Without G on purpose: on a still log G f is constant, which moves no Allan
                # deviation (and G carries 1e-3 of the gyro's noise from the accelerometer's).
                values = calibration.gyro.apply(values, without_g=True)
            elif name in applied:
                values = calibration.sensor(name).apply(values)
            columns.append(values)
        block = np.hstack(columns)
        accumulator.add(block)
        sums += block.sum(axis=0)
        if len(chunk.t):
            first_t = chunk.t[0] if math.isnan(first_t) else first_t
            last_t = float(chunk.t[-1])
    count = accumulator.samples
    if count < 16:
        raise InsufficientDataError(f"{source} holds {count} samples: an Allan deviation "
                                    "needs a long still record (hours for a MEMS sensor).")
    rate_hz = (recording.rate_hz if recording.time == "rate"
               else (count - 1) / (last_t - first_t) if last_t > first_t else math.nan)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"{source}'s time stamps do not advance: give its sample rate with "
                         f"{option('rate')}.")
    curve = accumulator.curve(rate_hz)
    means = sums / count
    sensors, reasons = {}, {}
    for k, name in enumerate(triads):
        part = curve.axes(slice(3 * k, 3 * k + 3))
        if name in applied:
            unit = _calibrated_unit(calibration.sensor(name))
            reasons[name] = f"calibrated with {cal_file.name if cal_file else 'CAL.json'}"
            scale = 1.0
        else:
            unit, scale, reasons[name] = _unit(name, recording.units[name], part,
                                               means[3 * k:3 * k + 3], bool(whole[k]))
        sensors[name] = SensorNoise.of(name, unit, part.axes(slice(0, 3), scale))
    return NoiseRun(source=source.name, rate_hz=float(rate_hz), samples=count,
                    sensors=sensors, units_reason=reasons,
                    calibration=cal_file.name if cal_file is not None else None)


def _calibrated_unit(result: Any) -> str:
    return {"accel": "m/s^2", "gyro": "rad/s"}.get(result.SENSOR) or result.calibrated_units


def _unit(name: str, stated: str, curve: Any, mean: np.ndarray,
          integer: bool) -> tuple[str, float, str]:
    """Find the unit the figures are in, the factor to it from the raw readings, and why.

    Physical units become SI (g -> m/s^2, deg/s -> rad/s); an ``auto`` accelerometer is
    recognised from its still norm, an ``auto`` gyro from its still level and noise density
    (the thresholds of calibrate's recognition, fieldcal.static).
    """
    import numpy as np  # noqa: PLC0415

    from fieldcal import units  # noqa: PLC0415
    from fieldcal.static import gyro_units  # noqa: PLC0415

    reason = "as stated"
    if stated == "auto" and name == "accel":
        stated = units.guess_accel_units(float(np.linalg.norm(mean)))
        reason = f"recognised from the still norm {np.linalg.norm(mean):.4g}"
    elif stated == "auto" and name == "gyro":
        from fieldcal.noise import noise_figures  # noqa: PLC0415

        level = float(np.max(np.abs(mean)))
        density = float(np.median([axis.white.value for axis in noise_figures(curve)]))
        if (integer or level > gyro_units.MAX_DEG_S_LEVEL
                or density > gyro_units.MAX_DEG_S_NOISE_DENSITY):
            stated = "counts"
        elif level > gyro_units.MAX_RAD_S_LEVEL or density > gyro_units.RAD_DEG_NOISE_DENSITY:
            stated = "deg/s"
        else:
            stated = "rad/s"
        reason = f"recognised from the still level {level:.3g} and noise {density:.2g}/√Hz"
    if name == "accel" and stated in units.ACCEL_M_S2_PER_UNIT:
        return "m/s^2", units.ACCEL_M_S2_PER_UNIT[stated], f"raw {stated}, {reason}"
    if name == "gyro" and stated in units.GYRO_RAD_S_PER_UNIT:
        return "rad/s", units.GYRO_RAD_S_PER_UNIT[stated], f"raw {stated}, {reason}"
    unit = "raw" if stated == "auto" else stated
    return unit, 1.0, f"raw {unit}, {reason}" if stated != "auto" else "raw, unit not stated"


@click.command("diff")
@click.argument("first", metavar="A.cal.json")
@click.argument("second", metavar="B.cal.json")
@click.option("--fail-on-change", is_flag=True,
              help=f"Exit with status {EXIT_CHANGED} when a parameter changed significantly "
              "(beyond 3σ of the two 1σ combined), for a production line.")
@click.option("--all", "every", is_flag=True, help="List every parameter, not only those "
              "that differ.")
def diff_command(first: str, second: str, fail_on_change: bool, every: bool) -> None:
    """Show each parameter's change from calibration A to B, in its unit and in σ.

    σ is the two 1σ combined; a change beyond 3σ is significant: the unit drifted beyond its
    error bars (3σ: some 30 parameters are compared at once, so 2σ would flag 3 in 4
    unchanged units by chance; 3σ flags 1 in 12).

    Exit status 0 (also when something changed, unless --fail-on-change), 2 for an unusable
    file, 4 with --fail-on-change when a change is significant.
    """
    from fieldcal import caldiff, noisereport  # noqa: PLC0415
    from fieldcal.calibration import Calibration  # noqa: PLC0415

    paths = [_existing(first), _existing(second)]
    a, b = (Calibration.load(path) for path in paths)
    comparison = caldiff.compare(a, b)
    if not comparison.changes:
        raise InputError(f"{paths[0]} and {paths[1]} have no sensor in common to compare "
                         f"({', '.join(a.sensors)} against {', '.join(b.sensors)}).")
    click.echo("\n".join(noisereport.diff_lines(comparison, str(paths[0]), str(paths[1]),
                                                every=every)))
    if fail_on_change and comparison.significant:
        raise click.exceptions.Exit(EXIT_CHANGED)
