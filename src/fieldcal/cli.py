"""The ``fieldcal`` command. The only module that touches argv, stdout, stderr and exit codes.

Exit status (README, "Commands"): 0 success; 2 unusable input or arguments; 3 input usable but the
calibration refused; 1 only for a bug. Heavy modules are imported inside the commands so that
``fieldcal --help`` and start-up stay fast.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import warnings
from pathlib import Path
from typing import Any

import click

from fieldcal import __version__
from fieldcal.errors import FieldcalError, FieldcalWarning, InputError, render
from fieldcal.units import ACCEL_UNITS, GYRO_UNITS

EXIT_OK, EXIT_BUG, EXIT_UNUSABLE, EXIT_REFUSED = 0, 1, 2, 3

#: The one mapping from error types to exit codes (most specific first): InputError and its
#: FormatError are unusable input; every other FieldcalError (InsufficientDataError,
#: FitError) is a refused calibration.
EXIT_CODES: list[tuple[type[BaseException], int]] = [
    (InputError, EXIT_UNUSABLE),
    (FieldcalError, EXIT_REFUSED),
]

#: How the command line spells the options the core's messages suggest (errors.option).
CLI_OPTIONS = {
    "force": "--force", "model": "--model bias-scale", "accel_units": "--accel-units",
    "gyro_units": "--gyro-units", "columns": "--columns", "rate": "--rate",
    "window": "--window", "min_pose": "--min-pose", "accel_noise": "--accel-noise",
    "intervals": "--intervals", "points": "--points", "gravity": "--gravity",
    "latitude": "--latitude", "altitude": "--altitude", "overwrite": "--overwrite",
    "sensors": "--sensors", "rate_table": "--rate-table",
}


def _input_path(path: str) -> Path:
    source = Path(path)
    if not source.exists():
        raise InputError(f"{source} does not exist: check the path.")
    if source.is_dir():
        raise InputError(f"{source} is a folder, not a log file.")
    return source


def _detector_options(func: Any) -> Any:
    options = [
        click.option("--columns", help="Map other headers to canonical names: "
                     "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,..."),
        click.option("--rate", "rate_hz", type=float,
                     help="Sample rate in Hz for a log without a t column."),
        click.option("--accel-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *ACCEL_UNITS]),
                     help="Unit of the raw accel columns (auto: guessed from the norm)."),
        click.option("--gyro-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *GYRO_UNITS]),
                     help="Unit of the gyro columns, which gate the static detector (auto: "
                     "recognised from the still level and scatter; counts: any offset)."),
        click.option("--window", "window_s", type=float, default=1.0, show_default=True,
                     help="Static-detector window, seconds."),
        click.option("--min-pose", "min_pose_s", type=float, default=1.0, show_default=True,
                     help="Shortest static pose kept, seconds."),
        click.option("--accel-noise", type=float, default=0.0,
                     help="Datasheet accel noise per sample in raw units (floors the detector "
                     "and the pose noise)."),
        click.option("--points/--no-points", default=None,
                     help="Every row is one observation (a point set, as Magneto reads it) / "
                     "rows are held poses [default: recognised for logs without time]."),
        click.option("--intervals", "intervals_file", type=click.Path(),
                     help="CSV 'start,end' of static intervals to use instead of detecting."),
        click.option("--model", "model_kind", default="full", show_default=True,
                     type=click.Choice(["full", "bias-scale"]),
                     help="full: bias, scale, 3 angles; bias-scale: orthogonal axes assumed."),
        click.option("--gravity", type=float, help="Local gravity, m/s^2 [default: 9.80665]."),
        click.option("--latitude", type=float, help="Latitude, degrees (WGS84 normal gravity)."),
        click.option("--altitude", type=float, help="Altitude above the ellipsoid, metres."),
        click.option("--sensors",
                     help="Triads to calibrate: accel, or accel,gyro (the gyro from the motions "
                     "between poses) [default: accel]."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def _analyse(input_path: str, opts: dict[str, Any], rate_table: float | None = None) -> Any:
    """The API's analysis of INPUT with the command's options (calibrate and inspect)."""
    from fieldcal import api, static
    from fieldcal.io.csv import parse_columns, read_intervals

    sensors = [s.strip() for s in (opts["sensors"] or "").split(",") if s.strip()]
    settings = static.DetectorSettings(window_s=opts["window_s"], min_pose_s=opts["min_pose_s"],
                                       accel_noise=opts["accel_noise"])
    intervals = (read_intervals(_input_path(opts["intervals_file"]))
                 if opts["intervals_file"] else None)
    return api.analyse(_input_path(input_path), sensors=sensors or None,
                       gravity=opts["gravity"], latitude=opts["latitude"],
                       altitude=opts["altitude"], kind=opts["model_kind"],
                       rate_hz=opts["rate_hz"], columns=parse_columns(opts["columns"]),
                       units={"accel": opts["accel_units"], "gyro": opts["gyro_units"]},
                       intervals=intervals, settings=settings, points=opts["points"],
                       rate_table=rate_table)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fieldcal")
def cli() -> None:
    """Field calibration of inertial sensors: hold the device still in a dozen or more
    orientations, record, and calibrate the log."""


@cli.command("calibrate")
@click.argument("input_path", metavar="INPUT")
@click.option("-o", "--output", type=click.Path(), help="Calibration file to write "
              "[default: INPUT's name with .cal.json, in the current folder].")
@click.option("--force", is_flag=True, help="Calibrate even when pose coverage is insufficient.")
@click.option("--quiet", "-q", is_flag=True, help="No summary on stdout.")
@click.option("--rate-table", "rate_table", type=float, metavar="DEG_S", help="The poses were "
              "held on a rate table turning at DEG_S °/s about the vertical: calibrate the gyro "
              "from the norm of its pose means.")
@_detector_options
def calibrate_command(input_path: str, output: str | None, force: bool, quiet: bool,
                      rate_table: float | None, **opts: Any) -> None:
    """Calibrate the accelerometer of a log, and its gyro from the motions between poses."""
    from fieldcal import api
    from fieldcal.io.files import check_output

    source = _input_path(input_path)
    target = Path(output) if output else Path(source.stem + ".cal.json")
    check_output(target, source)
    _refuse_foreign(target)
    done = api.fitted(_analyse(input_path, opts, rate_table), force=force)
    done.calibration.save(target)
    if not quiet:
        from fieldcal import report

        lines = [f"fieldcal {__version__} calibrate {source}"]
        lines += report.calibrate_lines(done.accel)
        lines += report.gyro_lines(done.gyro, done.notes)
        lines.append(f"wrote     {target}")
        click.echo(render("\n".join(lines), CLI_OPTIONS))


def _refuse_foreign(target: Path) -> None:
    """Replace an earlier calibration file, but never another file the user has there."""
    if not target.exists():
        return
    from fieldcal.calibration import Calibration

    try:
        Calibration.load(target)
    except FieldcalError as err:
        raise InputError(f"{target} exists and is not a fieldcal calibration: choose another "
                         "output path (fieldcal does not overwrite other files).") from err


@cli.command("inspect")
@click.argument("input_path", metavar="INPUT")
@click.option("--poses", "show_poses", is_flag=True, help="List every pose.")
@_detector_options
def inspect_command(input_path: str, show_poses: bool, **opts: Any) -> None:
    """Show detected static intervals, pose coverage and advice; writes nothing."""
    from fieldcal import pipeline, report

    run = _analyse(input_path, opts).accel
    lines = [f"fieldcal {__version__} inspect {input_path}"]
    predicted = None if isinstance(run, pipeline.PointRun) else pipeline.predicted_sigma(run)
    lines += report.inspect_lines(run, predicted, show_poses=show_poses)
    click.echo(render("\n".join(lines), CLI_OPTIONS))


@cli.command("apply")
@click.argument("calibration", metavar="CAL.json")
@click.argument("input_path", metavar="INPUT")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="CSV to write: t and every triad, the calibrated ones in calibrated units.")
@click.option("--columns", help="Map other headers to canonical names (as for calibrate).")
@click.option("--rate", "rate_hz", type=float, help="Sample rate in Hz for a log without t.")
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
def apply_command(calibration: str, input_path: str, output: str, columns: str | None,
                  rate_hz: float | None, overwrite: bool) -> None:
    """Write INPUT's samples with the calibrated triads corrected (accel in m/s^2)."""
    from fieldcal.calibration import Calibration
    from fieldcal.io import apply as apply_io
    from fieldcal.io.csv import parse_columns, read
    from fieldcal.io.files import check_new, check_output

    cal_path, source, target = _input_path(calibration), _input_path(input_path), Path(output)
    check_output(target, source, cal_path)
    if not overwrite:
        check_new(target)
    cal = Calibration.load(cal_path)
    recording = read(source, columns=parse_columns(columns), rate_hz=rate_hz)
    rows = apply_io.apply(cal, recording, target, replace=overwrite)
    applied = ", ".join(name for name in recording.triads if name in cal.sensors)
    click.echo(f"wrote {target}: {rows} rows, {applied} calibrated")


class _Floats(click.ParamType):
    """A fixed number of finite numbers separated by commas, as a tuple of floats."""

    def __init__(self, count: int, metavar: str) -> None:
        self.count, self.metavar, self.name = count, metavar, metavar

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return self.metavar

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> tuple[float, ...]:
        if isinstance(value, tuple):
            return value
        try:
            numbers = tuple(float(part) for part in str(value).split(","))
        except ValueError:
            numbers = ()
        if len(numbers) != self.count or not all(math.isfinite(x) for x in numbers):
            self.fail(f"expected {self.count} finite numbers separated by commas "
                      f"({self.metavar}), got {value!r}", param, ctx)
        return numbers


def _finite(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"expected a finite number, got {value}", ctx, param)
    return value


@cli.command("simulate")
@click.option("-o", "--output", required=True, type=click.Path(), help="CSV log to write.")
@click.option("--truth", "truth_path", required=True, type=click.Path(),
              help="JSON file for the true parameters.")
@click.option("--poses", default="faces-corners", show_default=True,
              type=click.Choice(["faces-corners", "faces", "corners", "random", "cap", "edges"]))
@click.option("--n-poses", type=int, help="Number of poses for random and cap.")
@click.option("--hold", "hold_s", type=float, default=10.0, show_default=True,
              help="Seconds held still in each pose.")
@click.option("--rate", "rate_hz", type=float, default=100.0, show_default=True,
              help="True sample rate, Hz.")
@click.option("--units", "accel_units", default="m/s^2", show_default=True,
              type=click.Choice(list(ACCEL_UNITS)))
@click.option("--counts-per-g", "accel_counts_per_g", type=float, default=2048.0,
              show_default=True, help="Accel sensitivity of --units counts.")
@click.option("--accel-offset", type=float, default=0.0,
              help="Zero offset added to the accel readings, raw units (32768: offset binary).")
@click.option("--noise", "accel_noise", type=float, default=0.01, show_default=True,
              help="Accel white noise per sample, m/s^2.")
@click.option("--quantum", "accel_quantum", type=float, default=0.0,
              help="Accel LSB in raw units (0: no quantisation).")
@click.option("--range", "accel_range", type=float, default=math.inf,
              help="Accel saturation limit in raw units, before --accel-offset.")
@click.option("--gyro-units", default="rad/s", show_default=True,
              type=click.Choice(list(GYRO_UNITS)),
              help="Unit of the gyro columns (counts are integers).")
@click.option("--gyro-counts-per-dps", type=float, default=131.0, show_default=True,
              help="Gyro sensitivity of --gyro-units counts, counts per deg/s.")
@click.option("--gyro-offset", type=float, default=0.0,
              help="Zero offset added to the gyro readings, raw units.")
@click.option("--gyro-scale", type=_Floats(3, "SX,SY,SZ"),
              help="True gyro scale factors, dimensionless [default: 1,1,1].")
@click.option("--gyro-misalignment", type=_Floats(6, "XY,XZ,YX,YZ,ZX,ZY"),
              help="True gyro misalignment terms, radians: XY is how much of the platform y "
              "rate the x axis senses [default: 0,0,0,0,0,0].")
@click.option("--gyro-noise", "gyro_noise_rad_s", type=float, callback=_finite,
              metavar="RAD_S", help="Gyro white noise per sample, rad/s [default: 0.0005].")
@click.option("--gyro-bias", "gyro_bias_rad_s", type=_Floats(3, "BX,BY,BZ"),
              help="True gyro bias, rad/s [default: 0.003,-0.002,0.004].")
@click.option("--creep", "creep_poses", type=int, default=0, help="Poses that slowly creep.")
@click.option("--bumps", "disturbed_poses", type=int, default=0, help="Poses that get a knock.")
@click.option("--noisy", "noisy_poses", type=int, default=0,
              help="Poses with --noisy-factor times the noise of the others.")
@click.option("--noisy-factor", type=float, default=2.5, show_default=True,
              help="Noise of a --noisy pose over that of the others.")
@click.option("--points", "n_points", type=int,
              help="Write an untimed point set of this many rows instead (no t column).")
@click.option("--point-spread", default="random", show_default=True,
              type=click.Choice(["random", "path"]),
              help="Point-set orientations: uniform on the sphere, or one slow turn over it.")
@click.option("--point-outliers", type=int, default=0,
              help="Point-set rows disturbed by a knock.")
@click.option("--bursty", type=int, default=0,
              help="Stamp samples in bursts of about this many (USB/BLE loggers); 0: off.")
@click.option("--no-gyro", is_flag=True, help="Leave out the gyro columns.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--overwrite", is_flag=True, help="Replace the output files if they exist.")
def simulate_command(output: str, truth_path: str, seed: int, no_gyro: bool, overwrite: bool,
                     **opts: Any) -> None:
    """Write a simulated recording (or point set) with known truth."""
    import json

    import numpy as np

    from fieldcal import simulate as sim
    from fieldcal.io.files import check_new, check_output, write_atomic

    target, truth_target = Path(output), Path(truth_path)
    check_output(target)
    check_output(truth_target, target)
    if not overwrite:
        check_new(target)
        check_new(truth_target)
    for name in ("n_poses", "n_points", "gyro_scale", "gyro_misalignment", "gyro_noise_rad_s",
                 "gyro_bias_rad_s"):
        if opts[name] is None:
            opts.pop(name)
    try:
        config = sim.SimConfig(gyro=not no_gyro, point_set="n_points" in opts, **opts)
    except ValueError as err:
        message = str(err)
        for name, option in _SIM_OPTIONS.items():
            message = message.replace(f"`{name}`", option)
        raise InputError(f"simulate: {message} Fix the option (see fieldcal simulate --help)."
                         ) from err
    result = sim.simulate(config, np.random.default_rng(seed))
    columns, names = [result.accel_raw], ["ax", "ay", "az"]
    if result.t_s is not None:
        columns.insert(0, result.t_s[:, None])
        names.insert(0, "t")
    if result.gyro_raw is not None:
        columns.append(result.gyro_raw)
        names += ["gx", "gy", "gz"]
    from fieldcal.io.apply import format_rows

    write_atomic(target, ",".join(names) + "\n" + format_rows(np.hstack(columns)),
                 replace=overwrite)
    write_atomic(truth_target, json.dumps(result.truth(), indent=2) + "\n", replace=overwrite)
    if result.holds is None:
        made = f"{len(result.accel_raw)} points"
    else:
        made = f"{len(result.accel_raw)} samples, {len(result.holds)} poses"
    click.echo(f"wrote {target} ({made}) and {truth_target}")


#: SimConfig field -> simulate option, for error messages.
_SIM_OPTIONS = {"n_poses": "--n-poses", "hold_s": "--hold", "rate_hz": "--rate",
                "accel_noise": "--noise", "accel_quantum": "--quantum", "accel_range": "--range",
                "creep_poses": "--creep", "disturbed_poses": "--bumps", "accel_units": "--units",
                "accel_counts_per_g": "--counts-per-g", "accel_offset": "--accel-offset",
                "gyro_units": "--gyro-units", "gyro_counts_per_dps": "--gyro-counts-per-dps",
                "gyro_offset": "--gyro-offset", "noisy_poses": "--noisy",
                "noisy_factor": "--noisy-factor", "n_points": "--points",
                "point_set": "--points", "point_spread": "--point-spread",
                "point_outliers": "--point-outliers", "bursty": "--bursty",
                "gyro_scale": "--gyro-scale", "gyro_misalignment": "--gyro-misalignment",
                "gyro_noise_rad_s": "--gyro-noise", "gyro_bias_rad_s": "--gyro-bias"}


class _Terminated(BaseException):
    """SIGTERM, raised where the program is: outputs being written are removed as for Ctrl-C.

    A BaseException, so that no ``except Exception`` on the way swallows it.
    """


def _on_sigterm(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not interrupt the cleanup
    raise _Terminated


def run(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (never raises for user errors).

    SIGINT and SIGTERM stop it with exit 2 and one ``error:`` line, after removing any
    half-written output; the previous SIGTERM handler is restored on return.
    """
    # Only the main thread may set handlers; in another one, signals are not ours to handle.
    installed = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if installed else None
    try:
        return _run(argv)
    finally:
        if installed:
            signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def _run(argv: list[str] | None) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("always", FieldcalWarning)
        warnings.showwarning = _show_warning
        try:
            cli.main(args=argv, prog_name="fieldcal", standalone_mode=False)
        except click.exceptions.Exit as done:
            return int(done.exit_code)
        except click.exceptions.NoArgsIsHelpError:
            click.echo("error: no command given: run fieldcal --help for the commands",
                       err=True)
            return EXIT_UNUSABLE
        except click.ClickException as err:
            click.echo(f"error: {err.format_message()} (see fieldcal --help)", err=True)
            return EXIT_UNUSABLE
        except click.exceptions.Abort:
            click.echo("error: aborted", err=True)
            return EXIT_UNUSABLE
        except FieldcalError as err:
            click.echo(f"error: {err.render(CLI_OPTIONS)}", err=True)
            return next(code for kind, code in EXIT_CODES if isinstance(err, kind))
        except KeyboardInterrupt:
            click.echo("error: interrupted", err=True)
            return EXIT_UNUSABLE
        except _Terminated:
            click.echo("error: terminated (SIGTERM): unfinished output removed", err=True)
            return EXIT_UNUSABLE
        except Exception as err:  # noqa: BLE001 - a bug must still not show a traceback
            if os.environ.get("FIELDCAL_DEBUG"):
                raise
            click.echo(f"error: internal error ({type(err).__name__}: {err}); please report it "
                       "with the input (FIELDCAL_DEBUG=1 shows the traceback)", err=True)
            return EXIT_BUG
    return EXIT_OK


def _show_warning(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
    text = message.render(CLI_OPTIONS) if isinstance(message, FieldcalWarning) else message
    click.echo(f"warning: {text}", err=True)


def main() -> None:
    """Console entry point."""
    sys.exit(run())
