"""The ``fieldcal`` command. The only module that touches argv, stdout, stderr and exit codes.

Exit status (README, "Commands"): 0 success; 2 unusable input or arguments; 3 input usable but the
calibration refused; 4 a batch in which some units failed; 1 only for a bug. Heavy modules are
imported inside the commands so that ``fieldcal --help`` and start-up stay fast.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from fieldcal import __version__
from fieldcal.cli_options import (
    CLI_OPTIONS,
    BuiltCommand,
    detector_options,
    reading_notes,
    reading_option,
    simulate_params,
)
from fieldcal.errors import FieldcalError, FieldcalWarning, InputError, detail, render
from fieldcal.interrupts import Interrupted
from fieldcal.livecli import live_command
from fieldcal.noisecli import diff_command, noise_command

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



def _input_path(path: str, folder: bool = False) -> Path:
    """Check that an input exists; a folder only where ``folder`` allows one.

    A folder is a ROS 2 bag, or a recording of table files.
    """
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


def _api_options(opts: dict[str, Any]) -> dict[str, Any]:
    """Translate the command's options to the API's analysis options."""
    from fieldcal import static
    from fieldcal.io.columns import parse_columns
    from fieldcal.io.csv import read_intervals

    sensors = [s.strip() for s in (opts["sensors"] or "").split(",") if s.strip()]
    settings = static.DetectorSettings(window_s=opts["window_s"], min_pose_s=opts["min_pose_s"],
                                       accel_noise=opts["accel_noise"])
    intervals = (read_intervals(_input_path(opts["intervals_file"]))
                 if opts["intervals_file"] else None)
    return dict(sensors=sensors or None, gravity=opts["gravity"], latitude=opts["latitude"],
                altitude=opts["altitude"], longitude=opts["longitude"], date=opts["date"],
                field=opts["field"], kind=opts["model_kind"], rate_hz=opts["rate_hz"],
                topic=opts["topic"], instance=opts["instance"], rate_table=opts["rate_table"],
                columns=None if opts["columns"] is None else parse_columns(opts["columns"]),
                units={"accel": opts["accel_units"], "gyro": opts["gyro_units"],
                       "mag": opts["mag_units"]},
                intervals=intervals, settings=settings, points=opts["points"],
                joined=_joined_files(opts))


def _joined_files(opts: dict[str, Any]) -> dict[str, Path] | None:
    """Check the ``--gyro``/``--mag`` files of one recording (triad -> path), or None."""
    files = {name: _input_path(opts[f"{name}_file"]) for name in ("gyro", "mag")
             if opts.get(f"{name}_file") is not None}
    return files or None


def _analyse(input_path: str, opts: dict[str, Any], *,
             progress: Callable[[int], None] | None = None, **overrides: Any) -> Any:
    """Analyse INPUT with the command's options (calibrate, inspect)."""
    from fieldcal import api

    return api.analyse(_input_path(input_path, folder=True), progress=progress,
                       **{**_api_options(opts), **overrides})


@contextlib.contextmanager
def _reading(shown: bool) -> Iterator[Callable[[int], None] | None]:
    """Yield a callback drawing the rows read on stderr (apply's progress line).

    Only when ``shown`` and stderr is a terminal; else None.
    """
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
    orientations, record, and calibrate the log.
    """  # noqa: D205 - the --help text


cli.add_command(noise_command)  # fieldcal noise and fieldcal diff: docs/noise.md
cli.add_command(diff_command)
cli.add_command(live_command)  # fieldcal live: docs/live.md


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
@click.option("--unit", "one_unit", is_flag=True, help="The INPUTs are logs of one unit (at "
              "different temperatures, say): one calibration of all their poses, named after "
              "the first.")
@detector_options
def calibrate_command(inputs: tuple[str, ...], output: str | None, manifest: str | None,
                      jobs: int, dask_address: str | None, summary_path: str | None,
                      force: bool, quiet: bool, report_path: str | None,
                      figures_dir: str | None, overwrite: bool, one_unit: bool,
                      **opts: Any) -> None:
    """Calibrate the accelerometer, gyro and magnetometer of a log (or of many units' logs).

    With several INPUTs or a manifest, every unit is calibrated (in parallel), one file each,
    and one summary table is printed and written; the exit status is 4 when any unit failed
    (0: all calibrated). A recording in one file per sensor is one INPUT, the accelerometer's,
    with --gyro GYRO_LOG and --mag MAG_LOG: joined on its time stamps. With --unit, several
    INPUTs are one unit's logs, calibrated together into one file.
    """
    if one_unit and (manifest is not None or dask_address is not None
                     or opts["gyro_file"] is not None or opts["mag_file"] is not None):
        raise InputError("--unit joins the INPUTs of one unit into one calibration: without "
                         "--manifest, --dask, --gyro or --mag.")
    if not one_unit and (manifest is not None or len(inputs) > 1 or dask_address is not None):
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
    from fieldcal.calibration import calfile
    from fieldcal.io.files import Outputs

    input_path = inputs[0]
    source = _input_path(input_path, folder=True)
    target = Path(output) if output else Path(source.stem + ".cal.json")
    others = [_input_path(path, folder=True) for path in inputs[1:]]  # --unit's
    outputs = Outputs([source, *others, *_option_inputs(opts)], overwrite=overwrite)
    outputs.add(target)
    report = _report_outputs(outputs, "--report", report_path, figures_dir)
    with outputs:
        with _reading(not quiet) as progress:
            done, raised = _fitted(_analyse(input_path, opts, progress=progress,
                                            unit=others), force)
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
    """List the files the detector options read (--intervals, --gyro, --mag): no output."""
    return [Path(opts[name]) for name in ("intervals_file", "gyro_file", "mag_file")
            if opts.get(name)]


class _ReportOutputs:
    """Where the report and its figures go, and what was written."""

    def __init__(self, report: Path | None, figures: Path | None) -> None:
        self.report, self.figures = report, figures
        self.written: list[Path] = []


def _report_outputs(outputs: Any, role: str, report_path: str | None,
                    figures_dir: str | None, *, drawn: bool = True) -> _ReportOutputs | None:
    """Add the report's outputs to ``outputs``.

    ``outputs`` is a fieldcal.io.files.Outputs, checked before any work; the page as the option
    ``role``; matplotlib is checked too (the report extra) when figures are ``drawn``.
    """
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
    """Fit the analysis (``fit``: api.fit's other options), and return the warnings raised.

    The warnings are kept for the report, and shown on stderr once the fit is done (or refused),
    in the order raised.
    """
    from fieldcal import api

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            done = api.fit(analysis, force=force, **fit)
    finally:
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno, w.file, w.line)
    return done, [w.message.render(CLI_OPTIONS) for w in caught
                  if isinstance(w.message, FieldcalWarning)]


def _write_report(outputs: Any, report: _ReportOutputs, calibration: Any, done: Any, *,
                  cal_name: str, log_name: str | None, warnings: list[str], quiet: bool,
                  without_log: str = "", lacking: tuple[str, ...] = ()) -> None:
    """Write the HTML report and the PNG figures into ``outputs``.

    They are put in place with the run's other outputs.
    """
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
            summaries = batch.calibrate_dask(units, options, address=dask_address, force=force,
                                       names=CLI_OPTIONS, done=progress, overwrite=overwrite)
        else:
            summaries = batch.calibrate_local(units, options, jobs=jobs, force=force,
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
@detector_options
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
            lines += report.mag_lines(api.fit(analysis.mag_alone(), force=True).mag)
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
@reading_option("columns", "Map other headers to canonical names (as for calibrate).")
@reading_option("rate_hz", "Sample rate in Hz for a log without t.")
@reading_option("topic", "Stream to read in a bag or flight log (as for calibrate).")
@reading_option("instance", "Sensor instance of a flight log.")
@reading_option("gyro_file", "The gyro's own file of the same recording, joined on INPUT's "
                "time stamps.")
@reading_option("mag_file", "The magnetometer's own file, joined on INPUT's time stamps.")
@click.option("--overwrite", is_flag=True, help="Replace OUTPUT if it exists.")
def apply_command(calibration: str, input_path: str, output: str, columns: str | None,
                  rate_hz: float | None, topic: str | None, instance: int | None,
                  gyro_file: str | None, mag_file: str | None, overwrite: bool) -> None:
    """Write INPUT's samples with the calibrated triads corrected (accel in m/s^2, gyro in
    rad/s, mag in the calibration's field unit). INPUT is read as the calibration file
    records that its log was read (columns, rate, stream, a headerless file's triad): the
    options are needed only where INPUT differs.
    """  # noqa: D205 - the --help text
    from fieldcal import apply as apply_io
    from fieldcal import refit
    from fieldcal.errors import FormatError, option
    from fieldcal.io import formats
    from fieldcal.io.columns import parse_columns
    from fieldcal.io.files import Outputs

    cal_path = _input_path(calibration)
    source, target = _input_path(input_path, folder=True), Path(output)
    joined = _joined_files({"gyro_file": gyro_file, "mag_file": mag_file})
    # One output, streamed: apply_io.apply puts it in place itself, under the same rule.
    Outputs([source, cal_path, *(joined or {}).values()], overwrite=overwrite).add(target)
    cal = _calibration_first(cal_path, "apply takes CAL.json first, then the log (fieldcal "
                             "apply CAL.json LOG -o OUT)")
    given = {"columns": None if columns is None else parse_columns(columns),
             "rate_hz": rate_hz, "topic": topic, "instance": instance}
    options = dict(given)
    recorded = refit.reading(cal, options)
    for note in reading_notes(recorded.differing, columns, cal_path.name):
        _note(note)

    def opened(options: dict[str, Any]) -> Any:
        headerless = recorded.headerless
        csv: dict[str, Any] = {"headerless": headerless} if headerless and (
            joined or formats.detect(source) == "CSV") else {}
        return formats.open_source(source, columns=options["columns"] or None,
                                   rate_hz=options["rate_hz"], topic=options["topic"],
                                   instance=options["instance"], joined=joined, **csv)

    try:
        recording, described = opened(options)
    except InputError as err:
        if option("sensors") in str(err.args[0]):
            # The reader's advice names calibrate's --sensors, which apply lacks.
            raise FormatError(
                f"{source} does not say which sensor its three columns are, and "
                f"{cal_path.name} holds {', '.join(cal.sensors)}: add a header that names "
                "the triad (mx,my,mz or ax,ay,az) to apply that one.") from None
        if options == given:
            raise
        # Another log, laid out otherwise: read with the options given only.
        recording, described = opened(given)
        _note(f"{source} is not read as {cal_path.name} records its log was: the options "
              "given are used alone")
    joined_note = refit.joined_note(cal, joined, cal_path.name, recording.triads)
    if joined_note is not None:
        _note(render(joined_note, CLI_OPTIONS))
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
@detector_options
def report_command(calibration: str, log: str | None, output: str, figures_dir: str | None,
                   overwrite: bool, quiet: bool, **opts: Any) -> None:
    """Write the report of CAL.json: verdict, advice, parameters; with the LOG it was made
    from (or another log of the same sensor), the figures: norm errors, poses on the sphere,
    coverage, the log over time (the log is read with calibrate's options).
    """  # noqa: D205 - the --help text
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
    done, raised, without, lacking = None, list[str](), "", tuple[str, ...]()
    if log_path is not None:
        done, raised, without, lacking = _refit(cal, cal_path, log_path, opts, quiet)
    with outputs:
        _write_report(outputs, page, cal, done, cal_name=cal_path.name,
                      log_name=None if log_path is None else log_path.name, warnings=raised,
                      quiet=quiet, without_log=without, lacking=lacking)
    if not quiet:
        click.echo(f"wrote {', '.join(str(p) for p in page.written)}")


#: The options whose default is an explicit choice (auto), as fieldcal.errors.API_OPTIONS
#: names them: a report's refit takes the file's where they are left at their default.
_CHOICES = {"model_kind": "model", "accel_units": "accel_units", "gyro_units": "gyro_units",
            "mag_units": "mag_units"}


def _refit(cal: Any, cal_path: Path, log_path: Path, opts: dict[str, Any], quiet: bool
           ) -> tuple[Any, list[str], str, tuple[str, ...]]:
    """Refit LOG as the calibration file records it was made (fieldcal.refit).

    Returns the fitted log (None when its fit is refused, with why, for the page), the warnings it
    raised and the calibration's sensors the log lacks.
    """
    from click.core import ParameterSource

    from fieldcal import refit
    from fieldcal.errors import InsufficientDataError

    context = click.get_current_context()
    options = _api_options(opts)
    plan = refit.fit_options(cal, options, {name for param, name in _CHOICES.items()
                                            if context.get_parameter_source(param)
                                            not in (ParameterSource.DEFAULT, None)})
    given = dict(options)
    reading = refit.reading(cal, options)
    for note in reading_notes(reading.differing, opts["columns"], cal_path.name):
        if not quiet:
            _note(note)
    recorded = reading.headerless is not None or reading.intervals is not None
    with _reading(not quiet) as progress:
        try:
            analysed = refit.analyse_log(log_path, options, plan.units, progress,
                                         headerless=reading.headerless,
                                         intervals=reading.intervals)
        except InsufficientDataError as err:
            # No pose in the recorded units (a gyro gate in rad/s on a counts gyro): is the
            # log another sensor's, rather than an option the user did not give?
            raise refit.unlike(err, log_path, options, plan.units, cal_path.name) from None
        except InputError as err:
            if given == options and not recorded:
                raise refit.unlike(err, log_path, options, plan.units, cal_path.name) from None
            # Another log, laid out otherwise: read with the options given only.
            try:
                analysed = refit.analyse_log(log_path, given, plan.units, progress)
            except InputError as again:
                raise refit.unlike(again, log_path, given, plan.units, cal_path.name) from None
            if not quiet:
                _note(f"{log_path} is not read as {cal_path.name} records its log was: "
                      "the options given are used alone")
        joined_note = refit.joined_note(cal, options["joined"], cal_path.name,
                                        analysed.recording.triads)
        if joined_note is not None and not quiet:
            _note(render(joined_note, CLI_OPTIONS))
        analysis, lacking = refit.calibrations_sensors(analysed, cal, log_path, cal_path.name)
        try:
            done, raised = _fitted(analysis, force=plan.force, gyro_model=plan.gyro_model)
        except FieldcalError as err:
            if isinstance(err, InputError):
                raise
            return None, [], (f"The log could not be analysed, so there are no figures: "
                              f"{err.render(CLI_OPTIONS)}"), lacking
    return done, raised, "", lacking


def _calibration_first(path: Path, usage: str) -> Any:
    """Load the calibration in ``path``.

    A file that is no JSON object at all (a log given where CAL.json goes) is refused with the
    verb's ``usage``, the order of its arguments.
    """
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


def _note(text: str) -> None:
    """One ``note:`` line on stderr: something the user should know, not a problem."""
    click.echo(f"note: {text}", err=True)


@cli.command("simulate", cls=BuiltCommand, build=simulate_params)
def simulate_command(output: str, truth_path: str, seed: int, overwrite: bool,
                     **opts: Any) -> None:
    """Write a simulated recording (or point set) with known truth."""
    import json

    import numpy as np

    from fieldcal import simulate as sim
    from fieldcal.io.files import Outputs
    from fieldcal.simulate import command

    target, truth_target = Path(output), Path(truth_path)
    outputs = Outputs(overwrite=overwrite)
    outputs.add(target)
    outputs.add(truth_target, "--truth")
    try:
        config = command.from_options(opts)
    except ValueError as err:
        message = str(err)
        for name, option in command.option_flags().items():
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
    """Print one ``warning:`` line per warning of a run, each text once.

    A log read twice (inspect's magnetometer, a report's refit) says the same thing once.
    """
    shown: set[str] = set()

    def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
        text = message.render(CLI_OPTIONS) if isinstance(message, FieldcalWarning) else message
        if str(text) not in shown:
            shown.add(str(text))
            click.echo(f"warning: {text}", err=True)

    return show

