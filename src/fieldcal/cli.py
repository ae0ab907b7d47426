"""The ``fieldcal`` command. The only module that touches argv, stdout, stderr and exit codes.

Exit status (README, "Commands"): 0 success; 2 unusable input or arguments; 3 input usable but the
calibration refused; 4 a batch in which some units failed; 1 only for a bug. Heavy modules are
imported inside the commands so that ``fieldcal --help`` and start-up stay fast.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from fieldcal import __version__
from fieldcal.errors import FieldcalError, FieldcalWarning, InputError, detail, render
from fieldcal.interrupts import Interrupted
from fieldcal.noisecli import diff_command, noise_command
from fieldcal.units import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS

EXIT_OK, EXIT_BUG, EXIT_UNUSABLE, EXIT_REFUSED = 0, 1, 2, 3
#: A batch ran, but some of its units were not calibrated: their summary rows say why.
EXIT_UNITS_FAILED = 4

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
    "gyro_units": "--gyro-units", "mag_units": "--mag-units", "columns": "--columns",
    "rate": "--rate",
    "window": "--window", "min_pose": "--min-pose", "accel_noise": "--accel-noise",
    "intervals": "--intervals", "points": "--points", "gravity": "--gravity",
    "latitude": "--latitude", "altitude": "--altitude", "overwrite": "--overwrite",
    "sensors": "--sensors", "field": "--field", "longitude": "--longitude", "date": "--date",
    "topic": "--topic", "instance": "--instance", "rate_table": "--rate-table",
    "gyro_file": "--gyro", "mag_file": "--mag",
}


def _input_path(path: str, folder: bool = False) -> Path:
    """An input that exists; a folder only where ``folder`` (a ROS 2 bag, a recording of
    table files)."""
    from fieldcal.io.files import missing

    source = Path(path)
    if not source.exists():
        raise missing(source)
    if source.is_dir() and not folder:
        raise InputError(f"{source} is a folder, not a file.")
    if not source.is_dir():
        from fieldcal.io.formats import regular  # noqa: PLC0415 - start-up stays light

        regular(source)  # a FIFO would block the read forever: calibrations, manifests too
    return source


class _Range(click.FloatRange):
    """A number within [low, high] (an end open where asked): NaN is refused too, which
    click's FloatRange lets through. Every numeric option has one, or is in CORE_CHECKED."""

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if math.isnan(number):
            self.fail(f"expected a number, got {value!r}", param, ctx)
        return number

    def _describe_range(self) -> str:
        # "x<=1e+06", not "-inf<=x<=1000000.0": an infinite end is no bound to state.
        low = "" if self.min is None or self.min == -math.inf else (
            f"{self.min:g}{'<' if self.min_open else '<='}")
        high = "" if self.max is None or self.max == math.inf else (
            f"{'<' if self.max_open else '<='}{self.max:g}")
        return f"{low}x{high}"


#: Numeric options whose range the core checks, with its own message naming the option and
#: the range (static.DetectorSettings, gravity, geomag, api): NaN, inf and 1e308 exit 2 there
#: (tests/test_options.py runs them).
CORE_CHECKED = frozenset({"window_s", "min_pose_s", "accel_noise", "gravity", "latitude",
                          "altitude", "longitude", "field", "rate_table"})
#: Highest sample rate an option accepts, Hz (beyond any IMU; the block length overflows at 1e308).
MAX_RATE_HZ = 1e6
#: --rate: the readers refuse rates under MIN_RATE_HZ, NaN included, with their own message.
_RATE = _Range(-math.inf, MAX_RATE_HZ)
#: --instance: flight logs number their sensors from 0 (a handful at most).
_INSTANCE = click.IntRange(0, 255)


def _detector_options(func: Any) -> Any:
    options = [
        click.option("--columns", help="Map other headers to canonical names: "
                     "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,..."),
        click.option("--rate", "rate_hz", type=_RATE,
                     help="Sample rate in Hz for a log without a t column."),
        click.option("--gyro", "gyro_file", type=click.Path(), metavar="GYRO_LOG",
                     help="The gyro's own file of the same recording (imu_tk's gyro.mat: "
                     "t x y z), joined on INPUT's time stamps."),
        click.option("--mag", "mag_file", type=click.Path(), metavar="MAG_LOG",
                     help="The magnetometer's own file of the same recording, joined on "
                     "INPUT's time stamps."),
        click.option("--topic", help="Stream to read: a ROS topic (or two, IMU,MAG), a ULog "
                     "or DataFlash message, an HDF5 group [default: the one there is]."),
        click.option("--instance", type=_INSTANCE,
                     help="Sensor instance of a flight log (ULog, DataFlash) [default: 0]."),
        click.option("--accel-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *ACCEL_UNITS]),
                     help="Unit of the raw accel columns (auto: guessed from the norm)."),
        click.option("--gyro-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *GYRO_UNITS]),
                     help="Unit of the gyro columns, which gate the static detector (auto: "
                     "recognised from the still level and scatter; counts: any offset)."),
        click.option("--mag-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *MAG_UNITS]),
                     help="Unit of the raw mag columns: the fit needs none, but exports to PX4 "
                     "and ArduPilot need a physical one (auto: not stated)."),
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
        click.option("--model", "model_kind", default="auto", show_default=True,
                     type=click.Choice(["auto", "full", "bias-scale"]),
                     help="full: bias, scale, 3 angles; bias-scale: orthogonal axes assumed; "
                          "auto: bias-scale for the six faces only, else full."),
        click.option("--gravity", type=float, help="Local gravity, m/s^2 [default: 9.80665]."),
        click.option("--latitude", type=float, help="Latitude, degrees (WGS84 normal gravity)."),
        click.option("--altitude", type=float, help="Altitude above the ellipsoid, metres."),
        click.option("--rate-table", "rate_table", type=float, metavar="DEG_S",
                     help="The poses were held on a rate table turning at DEG_S °/s about the "
                     "vertical: calibrate the gyro from the norm of its pose means."),
        click.option("--sensors",
                     help="Triads to calibrate, from accel, gyro (from the motions between "
                     "poses) and mag [default: every triad of the log; one that cannot be "
                     "calibrated is noted]."),
        click.option("--field", type=float,
                     help="Magnetometer reference field strength, uT [default: from "
                     "--latitude/--longitude/--date with a geomagnetic model, else unit norm]."),
        click.option("--longitude", type=float,
                     help="Longitude, degrees east (with --latitude: the field strength)."),
        click.option("--date", help="Date of the recording, YYYY-MM-DD, for the field strength "
                     "[default: today]."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def _api_options(opts: dict[str, Any]) -> dict[str, Any]:
    """The API's analysis options from the command's (calibrate and inspect)."""
    from fieldcal import static
    from fieldcal.io.csv import parse_columns, read_intervals

    sensors = [s.strip() for s in (opts["sensors"] or "").split(",") if s.strip()]
    settings = static.DetectorSettings(window_s=opts["window_s"], min_pose_s=opts["min_pose_s"],
                                       accel_noise=opts["accel_noise"])
    intervals = (read_intervals(_input_path(opts["intervals_file"]))
                 if opts["intervals_file"] else None)
    return dict(sensors=sensors or None, gravity=opts["gravity"], latitude=opts["latitude"],
                altitude=opts["altitude"], longitude=opts["longitude"], date=opts["date"],
                field=opts["field"], kind=opts["model_kind"], rate_hz=opts["rate_hz"],
                topic=opts["topic"], instance=opts["instance"], rate_table=opts["rate_table"],
                columns=parse_columns(opts["columns"]),
                units={"accel": opts["accel_units"], "gyro": opts["gyro_units"],
                       "mag": opts["mag_units"]},
                intervals=intervals, settings=settings, points=opts["points"],
                joined=_joined_files(opts))


def _joined_files(opts: dict[str, Any]) -> dict[str, Path] | None:
    """The ``--gyro``/``--mag`` files of one recording (triad -> path), or None."""
    files = {name: _input_path(opts[f"{name}_file"]) for name in ("gyro", "mag")
             if opts.get(f"{name}_file") is not None}
    return files or None


def _analyse(input_path: str, opts: dict[str, Any], *,
             progress: Callable[[int], None] | None = None, **overrides: Any) -> Any:
    """The API's analysis of INPUT with the command's options (calibrate, inspect, report)."""
    from fieldcal import api

    return api.analyse(_input_path(input_path, folder=True), progress=progress,
                       **{**_api_options(opts), **overrides})


@contextlib.contextmanager
def _reading(shown: bool) -> Iterator[Callable[[int], None] | None]:
    """A callback drawing the rows read on stderr (apply's progress line), when ``shown`` and
    stderr is a terminal; else None."""
    if not (shown and sys.stderr.isatty()):
        yield None
        return
    from fieldcal.io.files import Progress

    bar, read = Progress(None, label="read"), [0]

    def count(rows: int) -> None:
        read[0] += rows
        bar.show(read[0])

    try:
        yield count
    finally:
        bar.end()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fieldcal")
def cli() -> None:
    """Field calibration of inertial sensors: hold the device still in a dozen or more
    orientations, record, and calibrate the log."""


cli.add_command(noise_command)  # fieldcal noise and fieldcal diff: docs/noise.md
cli.add_command(diff_command)


@cli.command("calibrate")
@click.argument("inputs", metavar="INPUT...", nargs=-1)
@click.option("-o", "--output", type=click.Path(), help="Calibration file to write "
              "[default: INPUT's name with .cal.json, in the current folder]; with several "
              "INPUTs or a manifest, the folder to write one file per unit in.")
@click.option("--manifest", type=click.Path(), help="CSV 'unit,log' of units to calibrate, "
              "one per row (each written as UNIT.cal.json).")
@click.option("--jobs", type=click.IntRange(0, 1024), default=0,
              help="Units calibrated at once on this machine [default: one per core].")
@click.option("--dask", "dask_address", metavar="ADDRESS",
              help="Calibrate the units on this Dask scheduler instead (the dask extra).")
@click.option("--summary", "summary_path", type=click.Path(),
              help="With several units: the summary table to write [default: "
              "summary.csv in the output folder].")
@click.option("--force", is_flag=True, help="Calibrate even when pose coverage is insufficient.")
@click.option("--quiet", "-q", is_flag=True, help="No summary on stdout.")
@click.option("--report", "report_path", type=click.Path(), metavar="REPORT.html",
              help="Also write the calibration report: one self-contained HTML page with the "
              "verdict, figures and parameters (the report extra: matplotlib).")
@click.option("--figures", "figures_dir", type=click.Path(), metavar="DIR",
              help="Also write the report's figures as PNG files into DIR.")
@click.option("--overwrite", is_flag=True, help="Replace the output files if they exist.")
@_detector_options
def calibrate_command(inputs: tuple[str, ...], output: str | None, manifest: str | None,
                      jobs: int, dask_address: str | None, summary_path: str | None,
                      force: bool, quiet: bool, report_path: str | None,
                      figures_dir: str | None, overwrite: bool, **opts: Any) -> None:
    """Calibrate the accelerometer, gyro and magnetometer of a log (or of many units' logs).

    With several INPUTs or a manifest, every unit is calibrated (in parallel), one file each,
    and one summary table is printed and written; the exit status is 4 when any unit failed
    (0: all calibrated). A recording in one file per sensor is one INPUT, the accelerometer's,
    with --gyro GYRO_LOG and --mag MAG_LOG: joined on its time stamps.
    """
    if manifest is not None or len(inputs) > 1 or dask_address is not None:
        if opts["gyro_file"] is not None or opts["mag_file"] is not None:
            raise InputError("--gyro and --mag give the other files of one recording: give "
                             "one INPUT, the accelerometer's log (fieldcal calibrate ACC --gyro "
                             "GYRO).")
        if report_path is not None or figures_dir is not None:
            raise InputError("--report and --figures take one log: with several, run "
                             "fieldcal report UNIT.cal.json LOG for each unit.")
        _calibrate_many(inputs, output, manifest, jobs, dask_address, summary_path, force,
                        quiet, overwrite, opts)
        return
    if not inputs:
        raise InputError("Give the log to calibrate (or several, or --manifest FILE).")
    from fieldcal.io import calfile
    from fieldcal.io.files import Outputs

    input_path = inputs[0]
    source = _input_path(input_path, folder=True)
    target = Path(output) if output else Path(source.stem + ".cal.json")
    outputs = Outputs([source, *_option_inputs(opts)], overwrite=overwrite)
    outputs.add(target)
    report = _report_outputs(outputs, "--report", report_path, figures_dir)
    with outputs:
        with _reading(not quiet) as progress:
            done, raised = _fitted(_analyse(input_path, opts, progress=progress), force)
        for note in done.notes:  # a triad left out is said on stderr too: -q must not hide it
            click.echo(f"warning: {render(note, CLI_OPTIONS)}", err=True)
        outputs.write(target, calfile.dumps(done.calibration.to_dict()))
        if report is not None:
            _write_report(outputs, report, done.calibration, done, cal_name=target.name,
                          log_name=source.name, warnings=raised, quiet=quiet)
    if not quiet:
        from fieldcal import report as summary

        lines = summary.summary_lines(done, str(source))
        lines.append(f"wrote     {target}")
        lines += [f"wrote     {path}" for path in report.written] if report else []
        click.echo(render("\n".join(lines), CLI_OPTIONS))


def _option_inputs(opts: dict[str, Any]) -> list[Path]:
    """The files the detector options read (--intervals, --gyro, --mag): never an output."""
    return [Path(opts[name]) for name in ("intervals_file", "gyro_file", "mag_file")
            if opts.get(name)]


class _ReportOutputs:
    """Where the report and its figures go, and what was written."""

    def __init__(self, report: Path | None, figures: Path | None) -> None:
        self.report, self.figures = report, figures
        self.written: list[Path] = []


def _report_outputs(outputs: Any, role: str, report_path: str | None,
                    figures_dir: str | None, *, drawn: bool = True) -> _ReportOutputs | None:
    """The report's outputs, added to ``outputs`` (fieldcal.io.files.Outputs: checked before
    any work), the page as the option ``role``; matplotlib is checked too (the report extra)
    when figures are ``drawn``."""
    if report_path is None and figures_dir is None:
        return None
    from fieldcal import figures, htmlreport

    report = Path(report_path) if report_path is not None else None
    if report is not None:
        outputs.add(report, role)
    folder = Path(figures_dir) if figures_dir is not None else None
    if folder is not None:
        if not folder.is_dir():
            raise InputError(f"--figures names a folder for the PNG files: {folder} is not "
                             "one (create it).")
        for name in htmlreport.FIGURES:
            outputs.add(folder / f"{name}.png", "--figures")
    if drawn:
        figures.matplotlib_module()
    return _ReportOutputs(report, folder)


def _fitted(analysis: Any, force: bool, **fit: Any) -> tuple[Any, list[str]]:
    """The fitted analysis (``fit``: api.fitted's other options), and the warnings it raised:
    kept for the report, and shown on stderr once the fit is done (or refused), in the order
    raised."""
    from fieldcal import api

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            done = api.fitted(analysis, force=force, **fit)
    finally:
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno, w.file, w.line)
    return done, [w.message.render(CLI_OPTIONS) for w in caught
                  if isinstance(w.message, FieldcalWarning)]


def _write_report(outputs: Any, report: _ReportOutputs, calibration: Any, done: Any, *,
                  cal_name: str, log_name: str | None, warnings: list[str], quiet: bool,
                  without_log: str = "", lacking: tuple[str, ...] = ()) -> None:
    """Write the HTML report and the PNG figures into ``outputs`` (put in place with the
    run's other outputs)."""
    from fieldcal import figures, htmlreport

    if sys.stderr.isatty() and not quiet:
        click.echo("report    drawing the figures", err=True)
    made = htmlreport.build(calibration, done, cal_name=cal_name, log_name=log_name,
                            warnings=warnings, without_log=without_log, lacking=lacking,
                            names=CLI_OPTIONS)
    if report.report is not None:
        outputs.write(report.report, made.html)
        report.written.append(report.report)
    if report.figures is not None:
        for name, fig in made.figures.items():
            path = report.figures / f"{name}.png"
            outputs.write(path, figures.png(fig))
            report.written.append(path)


class _UnitsFailed(click.exceptions.Exit):
    """Batch mode's exit when a unit failed: its own status (2, 3 or 1) is in the summary."""


def _calibrate_many(inputs: tuple[str, ...], output: str | None, manifest: str | None,
                    jobs: int, dask_address: str | None, summary_path: str | None, force: bool,
                    quiet: bool, overwrite: bool, opts: dict[str, Any]) -> None:
    from fieldcal import batch, interrupts
    from fieldcal.io.files import Outputs

    folder = Path(output) if output else Path.cwd()
    if folder.exists() and not folder.is_dir():
        raise InputError(f"With several units, -o names a folder for their calibrations: "
                         f"{folder} is a file (choose a folder).")
    if manifest is not None and inputs:
        raise InputError("Give the logs either as INPUTs or in --manifest, not both.")
    manifest_path = _input_path(manifest) if manifest is not None else None
    units = (batch.read_manifest(manifest_path, folder) if manifest_path is not None
             else batch.units_from_logs([Path(p) for p in inputs], folder))
    table = Path(summary_path) if summary_path else folder / "summary.csv"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"Could not create the folder {folder}: {err.strerror or err}.") from err
    # Every unit's calibration and the summary, checked together before any work: none is
    # an input or another's path, and an existing one is replaced only with --overwrite.
    outputs = Outputs([unit.log for unit in units] + [p for p in [manifest_path] if p]
                      + _option_inputs(opts), overwrite=overwrite)
    for unit in units:
        outputs.add(unit.output, f"unit {unit.name}'s calibration")
    outputs.add(table, "--summary")
    options = _api_options(opts)

    def progress(summary: Any) -> None:
        if not summary.failed:  # written: what an interrupt from now on says it left
            interrupts.written.append(summary.output)
        if sys.stderr.isatty() and not quiet:
            click.echo(f"  {summary.unit}: {summary.status}", err=True)

    with outputs:
        if dask_address is not None:
            summaries = batch.run_dask(units, options, address=dask_address, force=force,
                                       names=CLI_OPTIONS, done=progress, overwrite=overwrite)
        else:
            summaries = batch.run_local(units, options, jobs=jobs, force=force,
                                        names=CLI_OPTIONS, done=progress, overwrite=overwrite)
        outputs.write(table, batch.summary_text(summaries))
    for summary in summaries:
        if not summary.failed and summary.message:
            # A triad of a unit left out: on stderr as for one log, so that -q cannot hide it.
            click.echo(f"warning: {summary.unit}: {summary.message}", err=True)
    if not quiet:
        click.echo("\n".join(batch.table_lines(summaries)))
        click.echo(f"wrote     {table}")
    failed = sum(s.failed for s in summaries)
    if failed:
        raise _UnitsFailed(EXIT_UNITS_FAILED)


@cli.command("inspect")
@click.argument("input_path", metavar="INPUT")
@click.option("--poses", "show_poses", is_flag=True, help="List every pose.")
@_detector_options
def inspect_command(input_path: str, show_poses: bool, **opts: Any) -> None:
    """Show detected static intervals, pose coverage and advice; writes nothing."""
    from fieldcal import pipeline, report

    analysis = _analyse(input_path, opts)
    run = analysis.accel
    lines = [f"fieldcal {__version__} inspect {input_path}"]
    if analysis.described:
        lines.append(f"format    {analysis.described}")
    lines += [f"read      {note}" for note in analysis.recording.notes]
    if run is not None:
        predicted = (None if isinstance(run, pipeline.PointRun)
                     else pipeline.predicted_sigma(run))
        lines += report.inspect_lines(run, predicted, show_poses=show_poses)
    elif analysis.accel_refused:
        lines += report.wrapped(f"note      the accel cannot be calibrated: "
                                f"{analysis.accel_refused}")
    if "mag" in analysis.sensors:
        from fieldcal import api

        # Its coverage and spread need the fit; the alignment (an accel fit) is calibrate's.
        # Inspecting shows what there is: a magnetometer that cannot be fitted is a note.
        try:
            lines += report.mag_lines(api.fitted(analysis._replace(sensors=("mag",), accel=None),
                                                 force=True).mag)
        except FieldcalError as err:
            if isinstance(err, InputError):
                raise
            lines += report.wrapped(f"note      the mag cannot be calibrated: {err.args[0]}")
    click.echo(render("\n".join(lines), CLI_OPTIONS))


@cli.command("apply")
@click.argument("calibration", metavar="CAL.json")
@click.argument("input_path", metavar="INPUT")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="File to write, CSV (or Parquet for .parquet, .pq): t and every triad, the "
              "calibrated ones in calibrated units.")
@click.option("--columns", help="Map other headers to canonical names (as for calibrate).")
@click.option("--rate", "rate_hz", type=_RATE, help="Sample rate in Hz for a log without t.")
@click.option("--topic", help="Stream to read in a bag or flight log (as for calibrate).")
@click.option("--instance", type=_INSTANCE, help="Sensor instance of a flight log.")
@click.option("--gyro", "gyro_file", type=click.Path(), metavar="GYRO_LOG",
              help="The gyro's own file of the same recording, joined on INPUT's time stamps.")
@click.option("--mag", "mag_file", type=click.Path(), metavar="MAG_LOG",
              help="The magnetometer's own file, joined on INPUT's time stamps.")
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
def apply_command(calibration: str, input_path: str, output: str, columns: str | None,
                  rate_hz: float | None, topic: str | None, instance: int | None,
                  gyro_file: str | None, mag_file: str | None, overwrite: bool) -> None:
    """Write INPUT's samples with the calibrated triads corrected (accel in m/s^2, gyro in
    rad/s, mag in the calibration's field unit). INPUT is read as the calibration file
    records that its log was read (columns, rate, stream, a headerless file's triad): the
    options are needed only where INPUT differs."""
    from fieldcal.errors import FormatError, option
    from fieldcal.io import apply as apply_io
    from fieldcal.io import formats
    from fieldcal.io.csv import parse_columns
    from fieldcal.io.files import Outputs

    cal_path = _input_path(calibration)
    source, target = _input_path(input_path, folder=True), Path(output)
    joined = _joined_files({"gyro_file": gyro_file, "mag_file": mag_file})
    # One output, streamed: apply_io.apply puts it in place itself, under the same rule.
    Outputs([source, cal_path, *(joined or {}).values()], overwrite=overwrite).add(target)
    cal = _calibration_first(cal_path, "apply takes CAL.json first, then the log (fieldcal "
                             "apply CAL.json LOG -o OUT)")
    given = {"columns": columns, "rate_hz": rate_hz, "topic": topic, "instance": instance,
             "gyro_file": gyro_file, "mag_file": mag_file}
    opts = dict(given)
    recorded, notes = _read_as_recorded(cal, opts, cal_path.name)
    for note in notes:
        _note(note)

    def opened(options: dict[str, Any], headerless: str | None) -> Any:
        csv: dict[str, Any] = {"headerless": headerless} if headerless and (
            joined or formats.detect(source) == "CSV") else {}
        return formats.open_source(source, columns=parse_columns(options["columns"]) or None,
                                   rate_hz=options["rate_hz"], topic=options["topic"],
                                   instance=options["instance"], joined=joined, **csv)

    try:
        recording, described = opened(opts, recorded.get("headerless"))
    except InputError as err:
        if option("sensors") in str(err.args[0]):
            # The reader's advice names calibrate's --sensors, which apply lacks.
            raise FormatError(
                f"{source} does not say which sensor its three columns are, and "
                f"{cal_path.name} holds {', '.join(cal.sensors)}: add a header that names "
                "the triad (mx,my,mz or ax,ay,az) to apply that one.") from None
        if opts == given:
            raise
        # Another log, laid out otherwise: read with the options given only.
        recording, described = opened(given, recorded.get("headerless"))
        _note(f"{source} is not read as {cal_path.name} records its log was: the options "
              "given are used alone")
    joined_note = _joined_note(cal, opts, cal_path.name, recording.triads)
    if joined_note is not None:
        _note(joined_note)
    rows = apply_io.apply(cal, recording, target, replace=overwrite, total=described.samples)
    applied = ", ".join(name for name in recording.triads if name in cal.sensors)
    from fieldcal import wording

    click.echo(f"wrote {target}: {wording.count(rows, 'rows')}, {applied} calibrated")


@cli.command("report")
@click.argument("calibration", metavar="CAL.json")
@click.argument("log", metavar="[LOG]", required=False)
@click.option("-o", "--output", required=True, type=click.Path(), metavar="REPORT.html",
              help="The HTML page to write (self-contained: open it offline, on a phone, "
              "or print it).")
@click.option("--figures", "figures_dir", type=click.Path(), metavar="DIR",
              help="Also write the figures as PNG files into DIR.")
@click.option("--overwrite", is_flag=True, help="Replace existing output files.")
@click.option("--quiet", "-q", is_flag=True,
              help="Print nothing but errors and warnings (on stderr).")
@_detector_options
def report_command(calibration: str, log: str | None, output: str, figures_dir: str | None,
                   overwrite: bool, quiet: bool, **opts: Any) -> None:
    """Write the report of CAL.json: verdict, advice, parameters; with the LOG it was made
    from (or another log of the same sensor), the figures: norm errors, poses on the sphere,
    coverage, the log over time (the log is read with calibrate's options)."""
    from fieldcal.errors import FieldcalError, InsufficientDataError

    if figures_dir is not None and log is None:
        raise InputError("--figures needs the LOG: the figures are drawn from it (fieldcal "
                         "report CAL.json LOG -o REPORT.html --figures DIR).")
    from fieldcal.io.files import Outputs

    cal_path = _input_path(calibration)
    log_path = _input_path(log, folder=True) if log is not None else None
    outputs = Outputs([cal_path, *([log_path] if log_path is not None else []),
                       *_option_inputs(opts)], overwrite=overwrite)
    page = _report_outputs(outputs, "-o", output, figures_dir, drawn=log_path is not None)
    assert page is not None
    cal = _calibration_first(cal_path, "report takes CAL.json first, then the log (fieldcal "
                             "report CAL.json [LOG] -o REPORT.html)")
    done, without = None, ""
    raised: list[str] = []
    lacking: tuple[str, ...] = ()
    if log_path is not None:
        refit, recorded_units = _as_recorded(cal, opts)
        given = dict(opts)
        reading, notes = _read_as_recorded(cal, opts, cal_path.name)
        for note in notes if not quiet else ():
            _note(note)
        with _reading(not quiet) as progress:
            try:
                analysed = _analyse_with_units(log_path, opts, recorded_units, progress,
                                               **reading)
            except InsufficientDataError as err:
                # No pose in the recorded units (a gyro gate in rad/s on a counts gyro): is the
                # log another sensor's, rather than an option the user did not give?
                raise _unlike(err, log_path, opts, recorded_units, cal_path) from None
            except InputError as err:
                if given == opts and not reading:
                    raise _unlike(err, log_path, opts, recorded_units, cal_path) from None
                # Another log, laid out otherwise: read with the options given only.
                try:
                    analysed = _analyse_with_units(log_path, given, recorded_units, progress)
                except InputError as again:
                    raise _unlike(again, log_path, given, recorded_units, cal_path) from None
                if not quiet:
                    _note(f"{log_path} is not read as {cal_path.name} records its log was: "
                          "the options given are used alone")
            joined_note = _joined_note(cal, opts, cal_path.name, analysed.recording.triads)
            if joined_note is not None and not quiet:
                _note(joined_note)
            analysis, lacking = _calibrations_sensors(analysed, cal, log_path, cal_path)
            try:
                done, raised = _fitted(analysis, **refit)
            except FieldcalError as err:
                if isinstance(err, InputError):
                    raise
                without = (f"The log could not be analysed, so there are no figures: "
                           f"{err.render(CLI_OPTIONS)}")
    with outputs:
        _write_report(outputs, page, cal, done, cal_name=cal_path.name,
                      log_name=None if log_path is None else log_path.name, warnings=raised,
                      quiet=quiet, without_log=without, lacking=lacking)
    if not quiet:
        click.echo(f"wrote {', '.join(str(p) for p in page.written)}")


def _calibration_first(path: Path, usage: str) -> Any:
    """The calibration in ``path``; a file that is no JSON object at all (a log given where
    CAL.json goes) is refused with the verb's ``usage``, the order of its arguments."""
    from fieldcal.calibration import Calibration
    from fieldcal.errors import FormatError

    try:
        return Calibration.load(path)
    except FormatError as err:
        import json

        with path.open("rb") as stream:
            head = stream.read(4096).lstrip(b"\xef\xbb\xbf \t\r\n")
        # A damaged calibration (JSON that breaks off) or binary data: their own message.
        if head[:1] == b"{" or not isinstance(err.__cause__, json.JSONDecodeError):
            raise
        raise FormatError(f"{path} is not a calibration file: {usage}.") from err


def _as_recorded(calibration: Any, opts: dict[str, Any]
                 ) -> tuple[dict[str, Any], dict[str, str]]:
    """The report's refit of LOG as calibrate made ``calibration``: the options left at their
    defaults take what the file records (models, gravity, field, rate table), set in ``opts``;
    returns the fit's options (force only where the file's coverage needed it) and the raw
    units the file records for the triads whose unit was left to auto."""
    from click.core import ParameterSource

    context = click.get_current_context()

    def unset(name: str) -> bool:
        return context.get_parameter_source(name) in (ParameterSource.DEFAULT, None)

    sensors, forced, units = calibration.sensors, False, {}
    if "accel" in sensors:
        accel = sensors["accel"]
        if unset("model_kind"):
            opts["model_kind"] = accel.kind.value
        if unset("accel_units") and accel.units in ACCEL_UNITS:
            units["accel"] = accel.units
        if opts["gravity"] is None and opts["latitude"] is None:
            opts["gravity"] = accel.reference_norm
        coverage = accel.quality.coverage
        forced = coverage is not None and coverage.verdict == "insufficient"
    gyro_model = "auto"
    if "gyro" in sensors:
        gyro = sensors["gyro"]
        gyro_model = gyro.kind
        if unset("gyro_units") and gyro.units in GYRO_UNITS:
            units["gyro"] = gyro.units
        if opts["rate_table"] is None and gyro.rate_table is not None:
            opts["rate_table"] = gyro.rate_table.rate_deg_s
    if "mag" in sensors:
        mag = sensors["mag"]
        if unset("mag_units") and mag.units in MAG_UNITS:
            units["mag"] = mag.units
        if opts["field"] is None and opts["longitude"] is None and mag.calibrated_units != "1":
            opts["field"] = mag.reference_norm
        forced = forced or mag.quality.coverage.verdict == "insufficient"
    return {"force": forced, "gyro_model": gyro_model}, units


def _analyse_with_units(log: Path, opts: dict[str, Any], units: dict[str, str],
                        progress: Callable[[int], None] | None, *,
                        headerless: str | None = None,
                        intervals: list[tuple[float, float]] | None = None) -> Any:
    """``_analyse`` of LOG with ``units`` stated for those of its triads it holds (a report
    may show another log of the calibration's sensors, without some of them); ``headerless``
    and ``intervals`` as the calibration file records them, when no option gives them."""
    from fieldcal import api

    options = _api_options(opts)
    sensors = options["sensors"]
    if options["intervals"] is None:
        options["intervals"] = intervals
    joined = options.pop("joined")
    recording = api.read(log, columns=options.pop("columns"), rate_hz=options.pop("rate_hz"),
                         units=options.pop("units"), topic=options.pop("topic"),
                         instance=options.pop("instance"), joined=joined,
                         headerless=sensors[0] if sensors and len(sensors) == 1
                         and sensors[0] not in (joined or {}) else
                         (headerless if headerless and _is_csv(log) else None))
    stated = {name: unit for name, unit in units.items() if name in recording.triads}
    return api.analyse(recording.with_units(**stated), progress=progress, **options)


def _unlike(err: FieldcalError, log: Path, opts: dict[str, Any], recorded: dict[str, str],
            cal_path: Path) -> FieldcalError:
    """Why LOG, read in the raw units the calibration records, is unusable: ``err``, unless
    its accelerometer reads well in a unit of its own (a log of another sensor, or of another
    logger setting), which is then what is wrong (not an option the user did not give)."""
    if "accel" not in recorded:
        return err
    try:
        run = _analyse_with_units(log, opts, {}, None).accel
    except FieldcalError:
        return err
    if run is None or run.units == recorded["accel"]:
        return err
    return InputError(f"{log} does not match {cal_path.name}: its accelerometer reads in "
                      f"{run.units}, the calibration's in {recorded['accel']} (another sensor, "
                      "or another logger setting): give the log the calibration was made from, "
                      "or another log of the same sensor.")


#: Options that read a log (as ``opts`` names them) -> how the command line spells them.
_READING = {"columns": "--columns", "rate_hz": "--rate", "topic": "--topic",
            "instance": "--instance", "points": "--points"}


def _read_as_recorded(calibration: Any, opts: dict[str, Any], cal_name: str
                      ) -> tuple[dict[str, Any], list[str]]:
    """Read a log of ``calibration`` as its file's ``input`` records that its log was read:
    the reading options of ``opts`` left unset (None) take the recorded ones, in place; one
    given that differs is used, with a note. Returns the recorded headerless triad (else the
    calibration's one triad) and given intervals, as far as recorded (the keywords of
    ``_analyse_with_units``), and the notes for stderr."""
    from fieldcal.io.csv import parse_columns

    record = calibration.input or {}
    notes = []
    columns = record.get("columns")
    recorded = {"columns": ",".join(f"{k}={v}" for k, v in columns.items()) if columns else None,
                "rate_hz": record.get("rate_hz") if record.get("rate") == "given" else None,
                "topic": record.get("topic"), "instance": record.get("instance"),
                "points": record.get("points")}
    for key, value in recorded.items():
        if key not in opts or value is None:
            continue
        if opts[key] is None:
            opts[key] = value
            continue
        same = (parse_columns(opts[key]) == columns if key == "columns"
                else opts[key] == value)
        if not same:
            notes.append(f"{_spelled(key, opts[key])} given, where {cal_name} records that its log "
                  f"was read with {_spelled(key, value)}: {_spelled(key, opts[key])} is used")
    found: dict[str, Any] = {}
    triads = tuple(calibration.sensors)
    headerless = record.get("headerless") or (triads[0] if len(triads) == 1 else None)
    if headerless is not None:
        found["headerless"] = headerless
    if record.get("intervals") and "intervals_file" in opts:
        found["intervals"] = [(float(a), float(b)) for a, b in record["intervals"]]
    return found, notes


def _joined_note(calibration: Any, opts: dict[str, Any], cal_name: str,
                 triads: tuple[str, ...]) -> str | None:
    """The note that ``calibration`` was made from a recording in several files whose
    --gyro/--mag files were not given again, for the triads the log read (``triads``) lacks
    (a log that holds them all needs none: the note would be wrong)."""
    joined = (calibration.input or {}).get("joined") or {}
    missing = [name for name in joined
               if opts.get(f"{name}_file") is None and name not in triads]
    if not missing:
        return None
    return (f"{cal_name} was made from a recording in several files (" + ", ".join(
        f"--{name} {joined[name]}" for name in missing) + "): give "
        f"{' and '.join('--' + name for name in missing)} again to read the "
        f"{' and '.join(missing)} too")


def _spelled(key: str, value: Any) -> str:
    """A reading option as typed: ``--rate 100``, ``--no-points``."""
    if key == "points":
        return "--points" if value else "--no-points"
    return f"{_READING[key]} {value:g}" if isinstance(value, float) else f"{_READING[key]} {value}"


def _note(text: str) -> None:
    """One ``note:`` line on stderr: something the user should know, not a problem."""
    click.echo(f"note: {text}", err=True)


def _is_csv(path: Path) -> bool:
    from fieldcal.io import formats

    return formats.detect(path) == "CSV"


def _calibrations_sensors(analysis: Any, calibration: Any, log: Path | None,
                          cal_path: Path) -> tuple[Any, tuple[str, ...]]:
    """The analysis of the calibration's sensors only (what the page shows), and those of
    them the log lacks; InputError when it has none of them."""
    kept = tuple(name for name in analysis.sensors if name in calibration.sensors)
    lacking = tuple(name for name in calibration.sensors
                    if name not in analysis.recording.triads)
    if not kept:
        named = ", ".join(calibration.sensors)
        raise InputError(f"{log} has none of {cal_path.name}'s sensors ({named}): give the log "
                         "it was made from, or another log of the same sensors."
                         if len(lacking) == len(calibration.sensors) else
                         f"--sensors names none of {cal_path.name}'s sensors ({named}).")
    return analysis._replace(
        sensors=kept, accel=analysis.accel if "accel" in kept else None,
        accel_refused=analysis.accel_refused if "accel" in kept else ""), lacking


class _Floats(click.ParamType):
    """A fixed number of finite numbers separated by commas, each within ±``limit``, as a
    tuple of floats."""

    def __init__(self, count: int, metavar: str, limit: float) -> None:
        self.count, self.metavar, self.name, self.limit = count, metavar, metavar, limit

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
        if len(numbers) != self.count or not all(abs(x) <= self.limit for x in numbers):
            self.fail(f"expected {self.count} finite numbers within ±{self.limit:g} separated "
                      f"by commas ({self.metavar}), got {value!r}", param, ctx)
        return numbers


@cli.command("simulate")
@click.option("-o", "--output", required=True, type=click.Path(), help="CSV log to write.")
@click.option("--truth", "truth_path", required=True, type=click.Path(),
              help="JSON file for the true parameters.")
@click.option("--poses", default="faces-corners", show_default=True,
              type=click.Choice(["faces-corners", "faces", "corners", "random", "cap", "edges"]))
@click.option("--n-poses", type=click.IntRange(1, 10**6),
              help="Number of poses for random and cap.")
@click.option("--hold", "hold_s", type=_Range(0, 86400, min_open=True),
              default=10.0, show_default=True,
              help="Seconds held still in each pose.")
@click.option("--rate", "rate_hz", type=_Range(0, MAX_RATE_HZ, min_open=True),
              default=100.0, show_default=True,
              help="True sample rate, Hz.")
@click.option("--units", "accel_units", default="m/s^2", show_default=True,
              type=click.Choice(list(ACCEL_UNITS)))
@click.option("--counts-per-g", "accel_counts_per_g", type=_Range(0, 1e9, min_open=True),
              default=2048.0,
              show_default=True, help="Accel sensitivity of --units counts.")
@click.option("--accel-offset", type=_Range(-1e9, 1e9), default=0.0,
              help="Zero offset added to the accel readings, raw units (32768: offset binary).")
@click.option("--noise", "accel_noise", type=_Range(0, 100), default=0.01, show_default=True,
              help="Accel white noise per sample, m/s^2.")
@click.option("--quantum", "accel_quantum", type=_Range(0, 1e6), default=0.0,
              help="Accel LSB in raw units (0: no quantisation).")
@click.option("--range", "accel_range", type=_Range(0, math.inf, min_open=True),
              default=math.inf,
              help="Accel saturation limit in raw units, before --accel-offset.")
@click.option("--gyro-units", default="rad/s", show_default=True,
              type=click.Choice(list(GYRO_UNITS)),
              help="Unit of the gyro columns (counts are integers).")
@click.option("--gyro-counts-per-dps", type=_Range(0, 1e9, min_open=True),
              default=131.0, show_default=True,
              help="Gyro sensitivity of --gyro-units counts, counts per deg/s.")
@click.option("--gyro-offset", type=_Range(-1e9, 1e9), default=0.0,
              help="Zero offset added to the gyro readings, raw units.")
@click.option("--gyro-scale", type=_Floats(3, "SX,SY,SZ", 1e3),
              help="True gyro scale factors, dimensionless [default: 1,1,1].")
@click.option("--gyro-misalignment", type=_Floats(6, "XY,XZ,YX,YZ,ZX,ZY", 1.0),
              help="True gyro misalignment terms, radians: XY is how much of the platform y "
              "rate the x axis senses [default: 0,0,0,0,0,0].")
@click.option("--gyro-noise", "gyro_noise_rad_s", type=_Range(0, 10),
              metavar="RAD_S", help="Gyro white noise per sample, rad/s [default: 0.0005].")
@click.option("--gyro-bias", "gyro_bias_rad_s", type=_Floats(3, "BX,BY,BZ", 100.0),
              help="True gyro bias, rad/s [default: 0.003,-0.002,0.004].")
@click.option("--creep", "creep_poses", type=click.IntRange(0, 10**6),
              default=0, help="Poses that slowly creep.")
@click.option("--bumps", "disturbed_poses", type=click.IntRange(0, 10**6),
              default=0, help="Poses that get a knock.")
@click.option("--noisy", "noisy_poses", type=click.IntRange(0, 10**6), default=0,
              help="Poses with --noisy-factor times the noise of the others.")
@click.option("--noisy-factor", type=_Range(1, 100), default=2.5, show_default=True,
              help="Noise of a --noisy pose over that of the others.")
@click.option("--points", "n_points", type=click.IntRange(1, 10**8),
              help="Write an untimed point set of this many rows instead (no t column).")
@click.option("--point-spread", default="random", show_default=True,
              type=click.Choice(["random", "path"]),
              help="Point-set orientations: uniform on the sphere, or one slow turn over it.")
@click.option("--point-outliers", type=click.IntRange(0, 10**8), default=0,
              help="Point-set rows disturbed by a knock.")
@click.option("--bursty", type=click.IntRange(0, 10**6), default=0,
              help="Stamp samples in bursts of about this many (USB/BLE loggers); 0: off.")
@click.option("--no-gyro", is_flag=True, help="Leave out the gyro columns.")
@click.option("--no-accel", is_flag=True,
              help="Leave out the accel columns (the recording is the same).")
@click.option("--tumble", "motion", flag_value="tumble", default="poses",
              help="After the rest, one continuous slow tumble instead of static poses.")
@click.option("--tumble-coverage", default="sphere", show_default=True,
              type=click.Choice(["sphere", "cap", "yaw"]),
              help="What the tumble covers: the sphere, a --cap, or yaw within --tilt.")
@click.option("--tumble-duration", "tumble_s", type=_Range(0, 86400, min_open=True),
              default=60.0, show_default=True,
              help="Seconds of tumbling.")
@click.option("--tumble-turns", type=_Range(0, 1e4, min_open=True), default=8.0, show_default=True,
              help="Turns of the spiral swept by 'up' during the tumble.")
@click.option("--cap", "cap_deg", type=_Range(0, 180, min_open=True),
              default=60.0, show_default=True,
              help="Half-angle in degrees of --poses cap and --tumble-coverage cap.")
@click.option("--tilt", "tilt_deg", type=_Range(0, 90), default=3.0, show_default=True,
              help="Hand-placement tilt of the fixed pose sets and of --tumble-coverage yaw, "
              "degrees.")
@click.option("--mag", "with_mag", is_flag=True,
              help="Add magnetometer columns mx,my,mz (implied by any --mag-* option).")
@click.option("--mag-field", "mag_field_uT", type=_Range(0, 1e4, min_open=True), metavar="UT",
              help="Earth field norm, uT [default: 50].")
@click.option("--mag-dip", "mag_dip_deg", type=_Range(-90, 90), metavar="DEG",
              help="Inclination, degrees, positive down [default: 60].")
@click.option("--mag-declination", "mag_declination_deg", type=_Range(-180, 180),
              metavar="DEG", help="Declination, degrees east [default: 0].")
@click.option("--mag-hard-iron", "mag_hard_iron_uT", type=_Floats(3, "HX,HY,HZ", 1e5),
              help="Hard iron, uT [default: 12,-30,45].")
@click.option("--mag-soft-iron", "mag_soft_iron", type=_Floats(3, "S1,S2,S3", 100.0),
              help="Principal scales of the symmetric soft iron [default: 1.12,0.93,1].")
@click.option("--mag-soft-iron-axes", "mag_soft_iron_axes_deg", type=_Floats(3, "RX,RY,RZ", 360.0),
              help="Rotation vector of the soft iron's axes, degrees [default: 20,-35,50].")
@click.option("--mag-alignment", "mag_alignment_deg", type=_Floats(3, "RX,RY,RZ", 360.0),
              help="Rotation vector, degrees, from the accel platform frame to the mag's "
              "[default: 1,-0.8,2].")
@click.option("--mag-noise", "mag_noise_uT", type=_Range(0, 1e4), metavar="UT",
              help="Mag white noise per sample, uT [default: 0.3].")
@click.option("--mag-units", type=click.Choice(["uT", "gauss", "counts"]),
              help="Unit of the mag columns (counts are integers) [default: uT].")
@click.option("--mag-counts-per-ut", "mag_counts_per_uT", type=_Range(0, 1e9, min_open=True),
              help="Mag sensitivity of --mag-units counts, counts per uT [default: 6.667].")
@click.option("--mag-offset", type=_Range(-1e9, 1e9),
              help="Zero offset added to the mag readings, raw units [default: 0].")
@click.option("--mag-quantum", type=_Range(0, 1e6),
              help="Mag LSB in raw units [default: 0, or 1 for counts].")
@click.option("--mag-bursts", type=click.IntRange(0, 10**6),
              help="Outlier bursts: runs of samples with an extra "
              "field (a motor) [default: 0].")
@click.option("--mag-burst-samples", type=click.IntRange(1, 10**7),
              help="Samples (rows) per burst [default: 100].")
@click.option("--mag-burst-field", "mag_burst_uT", type=_Range(0, 1e5), metavar="UT",
              help="Norm of a burst's extra field, uT [default: 40].")
@click.option("--seed", type=click.IntRange(0, 2**64 - 1), default=0, show_default=True)
@click.option("--overwrite", is_flag=True, help="Replace the output files if they exist.")
def simulate_command(output: str, truth_path: str, seed: int, no_gyro: bool, no_accel: bool,
                     with_mag: bool, overwrite: bool, **opts: Any) -> None:
    """Write a simulated recording (or point set) with known truth."""
    import json

    import numpy as np

    from fieldcal import simulate as sim
    from fieldcal.io.files import Outputs

    target, truth_target = Path(output), Path(truth_path)
    outputs = Outputs(overwrite=overwrite)
    outputs.add(target)
    outputs.add(truth_target, "--truth")
    for name in ("n_poses", "n_points", "gyro_scale", "gyro_misalignment", "gyro_noise_rad_s",
                 "gyro_bias_rad_s"):
        if opts[name] is None:
            opts.pop(name)
    mag_opts = {name[len("mag_"):]: opts.pop(name) for name in list(opts)
                if name.startswith("mag_")}
    mag_opts = {name: value for name, value in mag_opts.items() if value is not None}
    try:
        mag = sim.MagConfig(**mag_opts) if with_mag or mag_opts else None
        config = sim.SimConfig(gyro=not no_gyro, accel=not no_accel, mag=mag,
                               point_set="n_points" in opts, **opts)
    except ValueError as err:
        message = str(err)
        for name, option in _SIM_OPTIONS.items():
            message = message.replace(f"`{name}`", option)
        raise InputError(f"simulate: {message} Fix the option (see fieldcal simulate --help)."
                         ) from err
    result = sim.simulate(config, np.random.default_rng(seed))
    with outputs:
        with outputs.open(target) as stream:
            rows = sim.write_csv(result, stream)
        outputs.write(truth_target, json.dumps(result.truth(), indent=2) + "\n")
    if result.holds is None:
        made = f"{rows} points"
    elif config.motion == "tumble":
        made = f"{rows} samples, tumbling"
    else:
        from fieldcal import wording

        made = f"{rows} samples, {wording.count(len(result.holds), 'poses')}"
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
                "gyro_noise_rad_s": "--gyro-noise", "gyro_bias_rad_s": "--gyro-bias",
                "accel": "--no-accel", "gyro": "--no-gyro", "mag": "--mag",
                "motion": "--tumble", "tumble_coverage": "--tumble-coverage",
                "tumble_s": "--tumble-duration", "tumble_turns": "--tumble-turns",
                "cap_deg": "--cap", "tilt_deg": "--tilt",
                "mag.field_uT": "--mag-field", "mag.dip_deg": "--mag-dip",
                "mag.declination_deg": "--mag-declination",
                "mag.hard_iron_uT": "--mag-hard-iron", "mag.soft_iron": "--mag-soft-iron",
                "mag.soft_iron_axes_deg": "--mag-soft-iron-axes",
                "mag.alignment_deg": "--mag-alignment", "mag.noise_uT": "--mag-noise",
                "mag.units": "--mag-units", "mag.counts_per_uT": "--mag-counts-per-ut",
                "mag.offset": "--mag-offset", "mag.quantum": "--mag-quantum",
                "mag.bursts": "--mag-bursts", "mag.burst_samples": "--mag-burst-samples",
                "mag.burst_uT": "--mag-burst-field"}


#: fieldcal.export.FORMATS, spelled here so that the CLI starts without numpy.
_EXPORT_FORMATS = ("px4", "ardupilot", "imu_tk", "imu_calib", "fusion", "c-header", "json")


@cli.command("export")
@click.argument("calibration", metavar="CAL.json")
@click.option("--format", "fmt", required=True, type=click.Choice(_EXPORT_FORMATS),
              help="Target format (docs/export.md says what each holds and drops).")
@click.option("-o", "--output", type=click.Path(),
              help="File to write [default: stdout]; for imu_tk a prefix: PREFIX_acc.calib, "
              "PREFIX_gyro.calib, PREFIX_mag.calib.")
@click.option("--strict", is_flag=True,
              help="Refuse (exit 3) when the format cannot hold every term of the calibration.")
@click.option("--overwrite", is_flag=True, help="Replace the output file(s) if they exist.")
def export_command(calibration: str, fmt: str, output: str | None, strict: bool,
                   overwrite: bool) -> None:
    """Write CAL.json in a flight stack's, toolkit's or firmware's format."""
    from fieldcal import export
    from fieldcal.calibration import Calibration
    from fieldcal.io.files import Outputs

    cal_path = _input_path(calibration)
    if output is None:
        targets = None
    elif fmt == "imu_tk":
        prefix = output[:-len(".calib")] if output.endswith(".calib") else output
        targets = {name: Path(prefix + suffix)
                   for name, suffix in export.IMU_TK_SUFFIXES.items()}
    else:
        targets = {"": Path(output)}
    outputs = Outputs([cal_path], overwrite=overwrite)
    for target in (targets or {}).values():
        outputs.add(target, stdout=True)
    done = export.export(Calibration.load(cal_path), fmt, strict=strict)
    if targets is None:
        if len(done.files) > 1:
            raise InputError(f"{fmt} writes one file per triad ({', '.join(done.files)}): "
                             "pass -o PREFIX.")
        click.echo(next(iter(done.files.values())), nl=False)
        return
    written = []
    with outputs:
        for name, text in done.files.items():
            outputs.write(targets[name], text)
            written.append(str(targets[name]))
    click.echo(f"wrote {', '.join(written)}")


def run(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (never raises for user errors).

    SIGINT and SIGTERM stop it with exit 2 and one ``error:`` line; the outputs are then the
    earlier ones, or (a signal after they were put in place) the complete new ones. The
    handlers (fieldcal.interrupts) are restored on return, unless they were already set (by
    fieldcal.__main__).
    """
    from fieldcal import interrupts

    previous = None if interrupts.installed() else interrupts.install()
    if previous is not None:
        interrupts.received.clear()
    interrupts.written.clear()
    try:
        return _run(argv)
    except (Interrupted, KeyboardInterrupt) as err:  # a signal after _run's own handlers
        return _interrupted(err)
    finally:
        interrupts.restore(previous)


def _interrupted(err: BaseException) -> int:
    from fieldcal import interrupts

    click.echo(interrupts.line(err.signum if isinstance(err, Interrupted) else signal.SIGINT),
               err=True)
    return EXIT_UNUSABLE


def _run(argv: list[str] | None) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("always", FieldcalWarning)
        warnings.showwarning = _warning_printer()
        try:
            # Without standalone mode click returns an Exit's status (batch calibrate's).
            status = cli.main(args=argv, prog_name="fieldcal", standalone_mode=False)
            if isinstance(status, int):
                return status
        except click.exceptions.Exit as done:
            return int(done.exit_code)
        except click.exceptions.NoArgsIsHelpError:
            click.echo("error: no command given: run fieldcal --help for the commands",
                       err=True)
            return EXIT_UNUSABLE
        except click.ClickException as err:
            # The help of the verb the mistake is in (its context's), else the program's.
            context = getattr(err, "ctx", None)
            where = context.command_path if context is not None else "fieldcal"
            click.echo(f"error: {err.format_message()} (see {where} --help)", err=True)
            return EXIT_UNUSABLE
        except click.exceptions.Abort:
            click.echo("error: aborted", err=True)
            return EXIT_UNUSABLE
        except FieldcalError as err:
            click.echo(f"error: {err.render(CLI_OPTIONS)}", err=True)
            return next(code for kind, code in EXIT_CODES if isinstance(err, kind))
        except (Interrupted, KeyboardInterrupt) as err:
            return _interrupted(err)
        except Exception as err:  # noqa: BLE001 - a bug must still not show a traceback
            if os.environ.get("FIELDCAL_DEBUG"):
                raise
            click.echo(f"error: internal error ({type(err).__name__}: {detail(err)}); please "
                       "report it with the input (FIELDCAL_DEBUG=1 shows the traceback)", err=True)
            return EXIT_BUG
    return EXIT_OK


def _warning_printer() -> Callable[..., None]:
    """One ``warning:`` line per warning of a run; a log read twice (inspect's magnetometer,
    a report's refit) says the same thing once."""
    shown: set[str] = set()

    def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
        text = message.render(CLI_OPTIONS) if isinstance(message, FieldcalWarning) else message
        if str(text) not in shown:
            shown.add(str(text))
            click.echo(f"warning: {text}", err=True)

    return show


def main() -> None:
    """The console entry point of launchers installed before pyproject named
    fieldcal.__main__:main (whose handlers come earlier, before click is imported)."""
    from fieldcal.__main__ import main as entry

    entry()
