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
import threading
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from fieldcal import __version__
from fieldcal.errors import FieldcalError, FieldcalWarning, InputError, detail, render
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
}


def _input_path(path: str, folder: bool = False) -> Path:
    """An input that exists; a folder only where ``folder`` (a ROS 2 bag, a recording of
    table files)."""
    source = Path(path)
    if not source.exists():
        raise InputError(f"{source} does not exist: check the path.")
    if source.is_dir() and not folder:
        raise InputError(f"{source} is a folder, not a file.")
    if not source.is_dir():
        from fieldcal.io.formats import regular  # noqa: PLC0415 - start-up stays light

        regular(source)  # a FIFO would block the read forever: calibrations, manifests too
    return source


def _detector_options(func: Any) -> Any:
    options = [
        click.option("--columns", help="Map other headers to canonical names: "
                     "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,..."),
        click.option("--rate", "rate_hz", type=float,
                     help="Sample rate in Hz for a log without a t column."),
        click.option("--topic", help="Stream to read: a ROS topic (or two, IMU,MAG), a ULog "
                     "or DataFlash message, an HDF5 group [default: the one there is]."),
        click.option("--instance", type=click.IntRange(min=0),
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
        click.option("--model", "model_kind", default="full", show_default=True,
                     type=click.Choice(["full", "bias-scale"]),
                     help="full: bias, scale, 3 angles; bias-scale: orthogonal axes assumed."),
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
                intervals=intervals, settings=settings, points=opts["points"])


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


@cli.command("calibrate")
@click.argument("inputs", metavar="INPUT...", nargs=-1)
@click.option("-o", "--output", type=click.Path(), help="Calibration file to write "
              "[default: INPUT's name with .cal.json, in the current folder]; with several "
              "INPUTs or a manifest, the folder to write one file per unit in.")
@click.option("--manifest", type=click.Path(), help="CSV 'unit,log' of units to calibrate, "
              "one per row (each written as UNIT.cal.json).")
@click.option("--jobs", type=click.IntRange(min=0), default=0,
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
@_detector_options
def calibrate_command(inputs: tuple[str, ...], output: str | None, manifest: str | None,
                      jobs: int, dask_address: str | None, summary_path: str | None,
                      force: bool, quiet: bool, report_path: str | None,
                      figures_dir: str | None, **opts: Any) -> None:
    """Calibrate the accelerometer, gyro and magnetometer of a log (or of many units' logs).

    With several INPUTs or a manifest, every unit is calibrated (in parallel), one file each,
    and one summary table is printed and written; the exit status is 4 when any unit failed
    (0: all calibrated).
    """
    if manifest is not None or len(inputs) > 1 or dask_address is not None:
        if report_path is not None or figures_dir is not None:
            raise InputError("--report and --figures take one log: with several, run "
                             "fieldcal report UNIT.cal.json LOG for each unit.")
        _calibrate_many(inputs, output, manifest, jobs, dask_address, summary_path, force,
                        quiet, opts)
        return
    if not inputs:
        raise InputError("Give the log to calibrate (or several, or --manifest FILE).")
    from fieldcal.io.files import check_output

    input_path = inputs[0]
    source = _input_path(input_path, folder=True)
    target = Path(output) if output else Path(source.stem + ".cal.json")
    check_output(target, source)
    from fieldcal.io.calfile import refuse_foreign

    refuse_foreign(target)
    outputs = _report_outputs(report_path, figures_dir, source, target)
    with _reading(not quiet) as progress:
        done, raised = _fitted(_analyse(input_path, opts, progress=progress), force)
    done.calibration.save(target)
    if outputs is not None:
        _write_report(outputs, done.calibration, done, cal_name=target.name,
                      log_name=source.name, warnings=raised, quiet=quiet)
    if not quiet:
        from fieldcal import report

        lines = report.summary_lines(done, str(source))
        lines.append(f"wrote     {target}")
        lines += [f"wrote     {path}" for path in outputs.written] if outputs else []
        click.echo(render("\n".join(lines), CLI_OPTIONS))


class _ReportOutputs:
    """Where the report and its figures go (checked before any work), whether an existing file
    may be replaced, and what was written."""

    def __init__(self, report: Path | None, figures: Path | None, replace: bool) -> None:
        self.report, self.figures, self.replace = report, figures, replace
        self.written: list[Path] = []


def _report_outputs(report_path: str | None, figures_dir: str | None, *inputs: Path,
                    overwrite: bool | None = None, drawn: bool = True) -> _ReportOutputs | None:
    """The report's outputs, refused before any work when they are inputs or lie in missing
    folders; an existing one is refused unless it is an earlier report or figure (``overwrite``
    None: calibrate, as for its calibration file), or unless ``overwrite`` (fieldcal report,
    as export and apply). matplotlib is checked too (the report extra) when figures are
    ``drawn``."""
    if report_path is None and figures_dir is None:
        return None
    from fieldcal import figures, htmlreport
    from fieldcal.io.files import check_new, check_output

    def refuse_existing(path: Path, ours: Callable[[bytes], bool]) -> None:
        if overwrite is None:
            _refuse_foreign(path, ours)
        elif not overwrite:
            check_new(path)

    report = Path(report_path) if report_path is not None else None
    if report is not None:
        check_output(report, *inputs)
        refuse_existing(report, htmlreport.is_report)
    folder = Path(figures_dir) if figures_dir is not None else None
    if folder is not None:
        if not folder.is_dir():
            raise InputError(f"--figures names a folder for the PNG files: {folder} is not "
                             "one (create it).")
        for name in htmlreport.FIGURES:
            check_output(folder / f"{name}.png", *inputs)
            refuse_existing(folder / f"{name}.png", figures.is_figure)
    if drawn:
        figures.matplotlib_module()
    return _ReportOutputs(report, folder, replace=overwrite is not False)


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


def _write_report(outputs: _ReportOutputs, calibration: Any, done: Any, *, cal_name: str,
                  log_name: str | None, warnings: list[str], quiet: bool,
                  without_log: str = "", lacking: tuple[str, ...] = ()) -> None:
    """Write the HTML report and the PNG figures, atomically (``_report_outputs`` checked
    what they may replace)."""
    from fieldcal import figures, htmlreport
    from fieldcal.io.files import write_atomic

    if sys.stderr.isatty() and not quiet:
        click.echo("report    drawing the figures", err=True)
    made = htmlreport.build(calibration, done, cal_name=cal_name, log_name=log_name,
                            warnings=warnings, without_log=without_log, lacking=lacking,
                            names=CLI_OPTIONS)
    pictures = {}
    if outputs.figures is not None:
        pictures = {outputs.figures / f"{name}.png": figures.png(fig)
                    for name, fig in made.figures.items()}
    if outputs.report is not None:
        write_atomic(outputs.report, made.html, replace=outputs.replace)
        outputs.written.append(outputs.report)
    for path, data in pictures.items():
        write_atomic(path, data, replace=outputs.replace)
        outputs.written.append(path)


def _refuse_foreign(path: Path, ours: Callable[[bytes], bool]) -> None:
    """An existing output may be replaced when it is fieldcal's own (``ours`` of its first
    bytes)."""
    if not path.exists():
        return
    try:
        with path.open("rb") as stream:
            head = stream.read(4096)
    except OSError:
        head = b""
    if not ours(head):
        raise InputError(f"{path} exists and is not a fieldcal report or figure: remove it or "
                         "choose another path.")


class _UnitsFailed(click.exceptions.Exit):
    """Batch mode's exit when a unit failed: its own status (2, 3 or 1) is in the summary."""


def _calibrate_many(inputs: tuple[str, ...], output: str | None, manifest: str | None,
                    jobs: int, dask_address: str | None, summary_path: str | None, force: bool,
                    quiet: bool, opts: dict[str, Any]) -> None:
    from fieldcal import batch

    folder = Path(output) if output else Path.cwd()
    if folder.exists() and not folder.is_dir():
        raise InputError(f"With several units, -o names a folder for their calibrations: "
                         f"{folder} is a file (choose a folder).")
    if manifest is not None and inputs:
        raise InputError("Give the logs either as INPUTs or in --manifest, not both.")
    units = (batch.read_manifest(_input_path(manifest), folder) if manifest is not None
             else batch.units_from_logs([Path(p) for p in inputs], folder))
    table = Path(summary_path) if summary_path else folder / "summary.csv"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"Could not create the folder {folder}: {err.strerror or err}.") from err
    _refuse_foreign_table(table, [unit.log for unit in units])
    options = _api_options(opts)

    def progress(summary: Any) -> None:
        if sys.stderr.isatty() and not quiet:
            click.echo(f"  {summary.unit}: {summary.status}", err=True)

    if dask_address is not None:
        summaries = batch.run_dask(units, options, address=dask_address, force=force,
                                   names=CLI_OPTIONS, done=progress)
    else:
        summaries = batch.run_local(units, options, jobs=jobs, force=force, names=CLI_OPTIONS,
                                    done=progress)
    batch.write_summary(table, summaries)
    if not quiet:
        click.echo("\n".join(batch.table_lines(summaries)))
        click.echo(f"wrote     {table}")
    failed = sum(s.failed for s in summaries)
    if failed:
        raise _UnitsFailed(EXIT_UNITS_FAILED)


def _refuse_foreign_table(table: Path, logs: list[Path]) -> None:
    """The summary may replace an earlier summary, never a log or another file."""
    from fieldcal import batch
    from fieldcal.io.files import check_output

    check_output(table, *logs)
    if table.exists():
        with table.open("rb") as stream:
            first = stream.readline(4096).decode("utf-8", "replace").strip()
        if first != ",".join(batch.COLUMNS):
            raise InputError(f"{table} exists and is not a fieldcal summary: choose another "
                             "--summary path (fieldcal does not overwrite other files).")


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
        lines.append(f"note      the accel cannot be calibrated: {analysis.accel_refused}")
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
            lines.append(f"note      the mag cannot be calibrated: {err.args[0]}")
    click.echo(render("\n".join(lines), CLI_OPTIONS))


@cli.command("apply")
@click.argument("calibration", metavar="CAL.json")
@click.argument("input_path", metavar="INPUT")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="File to write, CSV (or Parquet for .parquet, .pq): t and every triad, the "
              "calibrated ones in calibrated units.")
@click.option("--columns", help="Map other headers to canonical names (as for calibrate).")
@click.option("--rate", "rate_hz", type=float, help="Sample rate in Hz for a log without t.")
@click.option("--topic", help="Stream to read in a bag or flight log (as for calibrate).")
@click.option("--instance", type=click.IntRange(min=0), help="Sensor instance of a flight log.")
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
def apply_command(calibration: str, input_path: str, output: str, columns: str | None,
                  rate_hz: float | None, topic: str | None, instance: int | None,
                  overwrite: bool) -> None:
    """Write INPUT's samples with the calibrated triads corrected (accel in m/s^2, gyro in
    rad/s, mag in the calibration's field unit)."""
    from fieldcal.calibration import Calibration
    from fieldcal.io import apply as apply_io
    from fieldcal.io import formats
    from fieldcal.io.csv import parse_columns
    from fieldcal.io.files import check_new, check_output

    cal_path = _input_path(calibration)
    source, target = _input_path(input_path, folder=True), Path(output)
    check_output(target, source, cal_path)
    if not overwrite:
        check_new(target)
    cal = Calibration.load(cal_path)
    recording, described = formats.open_source(source, columns=parse_columns(columns) or None,
                                               rate_hz=rate_hz, topic=topic, instance=instance)
    rows = apply_io.apply(cal, recording, target, replace=overwrite, total=described.samples)
    applied = ", ".join(name for name in recording.triads if name in cal.sensors)
    click.echo(f"wrote {target}: {rows} rows, {applied} calibrated")


@cli.command("report")
@click.argument("calibration", metavar="CAL.json")
@click.argument("log", metavar="[LOG]", required=False)
@click.option("-o", "--output", required=True, type=click.Path(), metavar="REPORT.html",
              help="The HTML page to write (self-contained: open it offline, on a phone, "
              "or print it).")
@click.option("--figures", "figures_dir", type=click.Path(), metavar="DIR",
              help="Also write the figures as PNG files into DIR.")
@click.option("--overwrite", is_flag=True, help="Replace existing output files.")
@click.option("--quiet", "-q", is_flag=True, help="Print nothing but errors.")
@_detector_options
def report_command(calibration: str, log: str | None, output: str, figures_dir: str | None,
                   overwrite: bool, quiet: bool, **opts: Any) -> None:
    """Write the report of CAL.json: verdict, advice, parameters; with the LOG it was made
    from (or another log of the same sensor), the figures: norm errors, poses on the sphere,
    coverage, the log over time (the log is read with calibrate's options)."""
    from fieldcal.calibration import Calibration
    from fieldcal.errors import FieldcalError

    if figures_dir is not None and log is None:
        raise InputError("--figures needs the LOG: the figures are drawn from it (fieldcal "
                         "report CAL.json LOG -o REPORT.html --figures DIR).")
    cal_path = _input_path(calibration)
    log_path = _input_path(log, folder=True) if log is not None else None
    outputs = _report_outputs(output, figures_dir, cal_path,
                              *([log_path] if log_path is not None else []),
                              overwrite=overwrite, drawn=log_path is not None)
    assert outputs is not None
    cal = Calibration.load(cal_path)
    done, without = None, ""
    raised: list[str] = []
    lacking: tuple[str, ...] = ()
    if log_path is not None:
        refit, recorded_units = _as_recorded(cal, opts)
        with _reading(not quiet) as progress:
            analysis, lacking = _calibrations_sensors(
                _analyse_with_units(log_path, opts, recorded_units, progress), cal, log_path,
                cal_path)
            try:
                done, raised = _fitted(analysis, **refit)
            except FieldcalError as err:
                if isinstance(err, InputError):
                    raise
                without = (f"The log could not be analysed, so there are no figures: "
                           f"{err.render(CLI_OPTIONS)}")
    _write_report(outputs, cal, done, cal_name=cal_path.name,
                  log_name=None if log_path is None else log_path.name, warnings=raised,
                  quiet=quiet, without_log=without, lacking=lacking)
    if not quiet:
        click.echo(f"wrote {', '.join(str(p) for p in outputs.written)}")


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
                        progress: Callable[[int], None] | None) -> Any:
    """``_analyse`` of LOG with ``units`` stated for those of its triads it holds (a report
    may show another log of the calibration's sensors, without some of them)."""
    from fieldcal import api

    options = _api_options(opts)
    sensors = options["sensors"]
    recording = api.read(log, columns=options.pop("columns"), rate_hz=options.pop("rate_hz"),
                         units=options.pop("units"), topic=options.pop("topic"),
                         instance=options.pop("instance"),
                         headerless=sensors[0] if sensors and len(sensors) == 1 else None)
    stated = {name: unit for name, unit in units.items() if name in recording.triads}
    return api.analyse(recording.with_units(**stated), progress=progress, **options)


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
@click.option("--no-accel", is_flag=True,
              help="Leave out the accel columns (the recording is the same).")
@click.option("--tumble", "motion", flag_value="tumble", default="poses",
              help="After the rest, one continuous slow tumble instead of static poses.")
@click.option("--tumble-coverage", default="sphere", show_default=True,
              type=click.Choice(["sphere", "cap", "yaw"]),
              help="What the tumble covers: the sphere, a --cap, or yaw within --tilt.")
@click.option("--tumble-duration", "tumble_s", type=float, default=60.0, show_default=True,
              help="Seconds of tumbling.")
@click.option("--tumble-turns", type=float, default=8.0, show_default=True,
              help="Turns of the spiral swept by 'up' during the tumble.")
@click.option("--cap", "cap_deg", type=float, default=60.0, show_default=True,
              help="Half-angle in degrees of --poses cap and --tumble-coverage cap.")
@click.option("--tilt", "tilt_deg", type=float, default=3.0, show_default=True,
              help="Hand-placement tilt of the fixed pose sets and of --tumble-coverage yaw, "
              "degrees.")
@click.option("--mag", "with_mag", is_flag=True,
              help="Add magnetometer columns mx,my,mz (implied by any --mag-* option).")
@click.option("--mag-field", "mag_field_uT", type=float, callback=_finite, metavar="UT",
              help="Earth field norm, uT [default: 50].")
@click.option("--mag-dip", "mag_dip_deg", type=float, callback=_finite, metavar="DEG",
              help="Inclination, degrees, positive down [default: 60].")
@click.option("--mag-declination", "mag_declination_deg", type=float, callback=_finite,
              metavar="DEG", help="Declination, degrees east [default: 0].")
@click.option("--mag-hard-iron", "mag_hard_iron_uT", type=_Floats(3, "HX,HY,HZ"),
              help="Hard iron, uT [default: 12,-30,45].")
@click.option("--mag-soft-iron", "mag_soft_iron", type=_Floats(3, "S1,S2,S3"),
              help="Principal scales of the symmetric soft iron [default: 1.12,0.93,1].")
@click.option("--mag-soft-iron-axes", "mag_soft_iron_axes_deg", type=_Floats(3, "RX,RY,RZ"),
              help="Rotation vector of the soft iron's axes, degrees [default: 20,-35,50].")
@click.option("--mag-alignment", "mag_alignment_deg", type=_Floats(3, "RX,RY,RZ"),
              help="Rotation vector, degrees, from the accel platform frame to the mag's "
              "[default: 1,-0.8,2].")
@click.option("--mag-noise", "mag_noise_uT", type=float, callback=_finite, metavar="UT",
              help="Mag white noise per sample, uT [default: 0.3].")
@click.option("--mag-units", type=click.Choice(["uT", "gauss", "counts"]),
              help="Unit of the mag columns (counts are integers) [default: uT].")
@click.option("--mag-counts-per-ut", "mag_counts_per_uT", type=float, callback=_finite,
              help="Mag sensitivity of --mag-units counts, counts per uT [default: 6.667].")
@click.option("--mag-offset", type=float, callback=_finite,
              help="Zero offset added to the mag readings, raw units [default: 0].")
@click.option("--mag-quantum", type=float, callback=_finite,
              help="Mag LSB in raw units [default: 0, or 1 for counts].")
@click.option("--mag-bursts", type=int, help="Outlier bursts: runs of samples with an extra "
              "field (a motor) [default: 0].")
@click.option("--mag-burst-samples", type=int, help="Samples (rows) per burst [default: 100].")
@click.option("--mag-burst-field", "mag_burst_uT", type=float, callback=_finite, metavar="UT",
              help="Norm of a burst's extra field, uT [default: 40].")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--overwrite", is_flag=True, help="Replace the output files if they exist.")
def simulate_command(output: str, truth_path: str, seed: int, no_gyro: bool, no_accel: bool,
                     with_mag: bool, overwrite: bool, **opts: Any) -> None:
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
    columns: list[np.ndarray] = []
    names: list[str] = []
    for triad, raw in (("t", None if result.t_s is None else result.t_s[:, None]),
                       ("a", result.accel_raw), ("g", result.gyro_raw), ("m", result.mag_raw)):
        if raw is not None:
            columns.append(raw)
            names += ["t"] if triad == "t" else [triad + axis for axis in "xyz"]
    from fieldcal.io.apply import format_rows

    write_atomic(target, ",".join(names) + "\n" + format_rows(np.hstack(columns)),
                 replace=overwrite)
    write_atomic(truth_target, json.dumps(result.truth(), indent=2) + "\n", replace=overwrite)
    rows = len(columns[-1])
    if result.holds is None:
        made = f"{rows} points"
    elif config.motion == "tumble":
        made = f"{rows} samples, tumbling"
    else:
        made = f"{rows} samples, {len(result.holds)} poses"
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
    from fieldcal.io import calfile
    from fieldcal.io.files import check_new, check_output, write_atomic

    cal_path = _input_path(calibration)
    if output is None:
        targets = None
    elif fmt == "imu_tk":
        prefix = output[:-len(".calib")] if output.endswith(".calib") else output
        targets = {name: Path(prefix + suffix)
                   for name, suffix in export.IMU_TK_SUFFIXES.items()}
    else:
        targets = {"": Path(output)}
    for target in (targets or {}).values():
        check_output(target, cal_path)
        if not overwrite:
            check_new(target)
    done = export.export(calfile.read(cal_path), fmt, strict=strict)
    if targets is None:
        if len(done.files) > 1:
            raise InputError(f"{fmt} writes one file per triad ({', '.join(done.files)}): "
                             "pass -o PREFIX.")
        click.echo(next(iter(done.files.values())), nl=False)
        return
    written = []
    for name, text in done.files.items():
        write_atomic(targets[name], text, replace=overwrite)
        written.append(str(targets[name]))
    click.echo(f"wrote {', '.join(written)}")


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
    """Console entry point."""
    sys.exit(run())
