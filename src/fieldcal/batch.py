"""Many units at once: one log per unit, calibrated in parallel, one summary table.

A production line records one log per unit. :func:`calibrate_unit` is the whole job for one
unit (its log in; its calibration file and a :class:`UnitSummary` out), and a failure is that
unit's summary, never an exception, so that one bad log does not stop the others. The same
function runs in a pool of local processes (:func:`calibrate_local`) or on a Dask cluster
(:func:`calibrate_dask`, the ``dask`` extra).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

from fieldcal.calibration import calfile
from fieldcal.errors import FieldcalError, FieldcalWarning, FormatError, InputError, detail, render
from fieldcal.units import ACCEL_M_S2_PER_UNIT

#: Summary table columns, in order (docs: README, "Many units").
COLUMNS = ("unit", "status", "sensors", "verdict", "accel_cv_rms", "gyro_cv_rms_deg",
           "mag_cv_spread", "accel_bias", "accel_scale", "flags", "message", "log", "output")

#: How each outcome reads in the table's ``status`` column.
OK, REFUSED, UNUSABLE, FAILED = "ok", "refused", "unusable", "failed"


class Unit(NamedTuple):
    """One unit to calibrate: its name, its log and where its calibration goes."""

    name: str
    log: Path
    output: Path


class UnitSummary(NamedTuple):
    """One row of the summary table (see COLUMNS); numbers are None where they do not apply."""

    unit: str
    status: str  #: ok, refused (exit 3 alone), unusable (exit 2 alone) or failed (a bug)
    sensors: str = ""  #: triads calibrated, comma-separated
    verdict: str = ""  #: the least trusted triad's verdict (calibration.verdicts), lower case
    accel_cv_rms: float | None = None  #: leave-one-pose-out norm error, m/s²
    gyro_cv_rms_deg: float | None = None  #: leave-one-motion-out rotation residual, degrees
    mag_cv_spread: float | None = None  #: held-out norm spread, std/mean
    accel_bias: str = ""  #: bx by bz, raw units
    #: sx sy sz: scale factors (1 = ideal) for a raw unit of g or m/s², else raw per m/s²
    accel_scale: str = ""
    flags: str = ""  #: the warnings of the fit, '; '-separated
    message: str = ""  #: why it failed
    log: str = ""
    output: str = ""  #: the calibration written ('' when none was)

    @property
    def failed(self) -> bool:
        """Whether the unit was not calibrated (any status but ok)."""
        return self.status != OK


def units_from_logs(logs: Sequence[Path], folder: Path) -> list[Unit]:
    """One unit per log, named by its file name, calibration ``folder/NAME.cal.json``."""
    names: dict[str, Path] = {}
    for log in logs:
        name = log.name.split(".")[0] or log.name
        if name in names:
            raise InputError(f"{names[name]} and {log} would both write {name}.cal.json: name "
                             "the units in a manifest (unit,log) instead.")
        names[name] = log
    return [Unit(name=name, log=log, output=folder / f"{name}.cal.json")
            for name, log in names.items()]


def read_manifest(path: Path, folder: Path) -> list[Unit]:
    """Read the units of a manifest: a CSV with the header ``unit,log``, one unit per row.

    A relative log path is relative to the manifest's folder.
    """
    import csv  # noqa: PLC0415 - only a manifest needs it

    from fieldcal.io.files import open_text  # noqa: PLC0415

    try:
        with open_text(path) as stream:
            rows = list(csv.reader(stream))
    except (UnicodeDecodeError, csv.Error) as err:
        raise FormatError(f"{path} is not a UTF-8 CSV manifest (unit,log): {err}.") from err
    header = [name.strip() for name in rows[0]] if rows else []
    if header[:2] != ["unit", "log"]:
        raise InputError(f"{path} must be a CSV with the header 'unit,log' (one unit per row), "
                         f"got {','.join(header)[:60]!r}.")
    units, seen = [], set()
    for number, row in enumerate(rows[1:], start=2):
        if not any(field.strip() for field in row):
            continue
        if len(row) < 2 or not row[0].strip() or not row[1].strip():
            raise InputError(f"{path}: line {number} needs a unit name and a log path.")
        name, log = row[0].strip(), Path(row[1].strip())
        if name in seen:
            raise InputError(f"{path}: line {number} names the unit {name!r} a second time.")
        if "\0" in row[1]:
            raise InputError(f"{path}: line {number}: the log path holds a NUL character.")
        if any(char in name for char in "/\\\0") or name in (".", ".."):
            raise InputError(f"{path}: line {number}: the unit name {name!r} must be usable "
                             "as a file name (no slashes).")
        seen.add(name)
        units.append(Unit(name=name, log=log if log.is_absolute() else path.parent / log,
                          output=folder / f"{name}.cal.json"))
    if not units:
        raise InputError(f"{path} lists no units.")
    return units


def calibrate_unit(unit: Unit, options: Mapping[str, Any], force: bool = False,
                   names: Mapping[str, str] | None = None,
                   overwrite: bool = False) -> UnitSummary:
    """Calibrate one unit's log and write its calibration file; never raises for its log.

    ``options`` are :func:`fieldcal.api.analyse`'s; ``names`` spell the options in messages
    (the CLI's flags). An existing calibration file is replaced only with ``overwrite``.
    """
    from fieldcal import api  # noqa: PLC0415 - the worker imports what it runs
    from fieldcal.io.files import check_output, missing, write_atomic  # noqa: PLC0415

    spelled = names or {}
    base = UnitSummary(unit=unit.name, status=FAILED, log=str(unit.log), output=str(unit.output))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FieldcalWarning)
        try:
            if not unit.log.exists():
                raise missing(unit.log)
            check_output(unit.output, unit.log)
            done = api.fit(api.analyse(unit.log, **options), force=force)
            write_atomic(unit.output, calfile.dumps(done.calibration.to_dict()),
                         replace=overwrite)
        except FieldcalError as err:
            status = UNUSABLE if isinstance(err, InputError) else REFUSED
            return base._replace(status=status, message=_one_line(err.render(spelled)),
                                 output="")
        except Exception as err:  # noqa: BLE001 - one unit's bug must not stop the others
            return base._replace(message=f"internal error ({type(err).__name__}: {err})",
                                 output="")
    flags = "; ".join(render(str(w.message.args[0]), spelled) for w in caught
                      if isinstance(w.message, FieldcalWarning))
    return _summary(base, done, flags, spelled)


def _one_line(message: str) -> str:
    """Join a message of several lines (one reason per triad) into the line of a table row."""
    return " ".join(line.strip() for line in message.splitlines())


def _summary(base: UnitSummary, done: Any, flags: str, spelled: Mapping[str, str]
             ) -> UnitSummary:
    from fieldcal.calibration import verdicts  # noqa: PLC0415 - the verdict rules

    sensors = done.calibration.sensors
    row = base._replace(status=OK, sensors=",".join(sensors), flags=flags,
                        message="; ".join(render(note, spelled) for note in done.notes))
    if "accel" in sensors:
        accel = sensors["accel"]
        cv = accel.quality.cross_validated
        per_unit = ACCEL_M_S2_PER_UNIT.get(accel.units, 1.0)  # m/s² per raw unit
        row = row._replace(accel_cv_rms=None if cv is None else cv.rms,
                           accel_bias=" ".join(f"{v:.6g}" for v in accel.model.bias),
                           accel_scale=" ".join(f"{v * per_unit:.6g}" for v in accel.model.scale))
    if "gyro" in sensors:
        cv = sensors["gyro"].rotation.cross_validated
        row = row._replace(gyro_cv_rms_deg=None if cv is None else cv.rms)
    if "mag" in sensors:
        quality = sensors["mag"].quality
        row = row._replace(mag_cv_spread=quality.cross_validated)
    judged = verdicts.worst(done.calibration)
    return row if judged is None else row._replace(verdict=verdicts.LEVELS[judged.level].lower())


def calibrate_local(units: Sequence[Unit], options: Mapping[str, Any], *, jobs: int = 0,
              force: bool = False, names: Mapping[str, str] | None = None,
              done: Callable[[UnitSummary], None] | None = None,
              overwrite: bool = False) -> list[UnitSummary]:
    """Calibrate every unit on local cores (``jobs`` processes; 0: one per core), in order.

    ``done`` is called with each summary as it finishes (progress); ``overwrite``: as for
    :func:`calibrate_unit`.
    """
    workers = min(jobs or os.cpu_count() or 1, len(units))
    if workers <= 1:
        return _collect((calibrate_unit(unit, options, force, names, overwrite)
                         for unit in units), done)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(calibrate_unit, unit, dict(options), force, dict(names or {}),
                               overwrite)
                   for unit in units]
        try:
            return _collect((future.result() for future in futures), done)
        except BaseException:
            # Interrupted (a signal): the units not started are not calibrated at all; the
            # pool's exit would otherwise wait for every one of them.
            pool.shutdown(wait=True, cancel_futures=True)
            raise


def calibrate_dask(units: Sequence[Unit], options: Mapping[str, Any], *, address: str,
             force: bool = False, names: Mapping[str, str] | None = None,
             done: Callable[[UnitSummary], None] | None = None,
             overwrite: bool = False) -> list[UnitSummary]:
    """Calibrate every unit on the Dask cluster at ``address`` (its scheduler), in order.

    The workers must see the logs and the output folder at the same paths (a shared file
    system) and have fieldcal installed.
    """
    try:
        from distributed import Client  # noqa: PLC0415 - the optional dask extra
    except ImportError as err:
        raise InputError("--dask needs the dask extra: pip install 'fieldcal[dask]'.") from err
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as err:  # ValueError: not an address
        raise InputError(f"Could not reach the Dask scheduler at {address} ({detail(err)}): "
                         "give a running scheduler's address, such as tcp://HOST:8786.") from err
    with client:
        futures = client.map(calibrate_unit, list(units), options=dict(options), force=force,
                             names=dict(names or {}), overwrite=overwrite, pure=False)
        return _collect((future.result() for future in futures), done)


def _collect(results: Iterable[UnitSummary],
             done: Callable[[UnitSummary], None] | None) -> list[UnitSummary]:
    collected = []
    for summary in results:
        if done is not None:
            done(summary)
        collected.append(summary)
    return collected


def table_lines(summaries: Sequence[UnitSummary]) -> list[str]:
    """Lay out the summary table for a terminal.

    One line per unit, with the columns of summary.csv that fit a line (the cross-validated
    figures of every triad) and a note.
    """
    def figure(value: float | None, scale: float, unit: str) -> str:
        return "" if value is None else f"{scale * value:.3g}{unit}"

    columns = [
        ("unit", [s.unit for s in summaries]),
        ("status", [s.status for s in summaries]),
        ("sensors", [s.sensors for s in summaries]),
        ("verdict", [s.verdict for s in summaries]),
        ("accel CV rms", [figure(s.accel_cv_rms, 1, " m/s^2") for s in summaries]),
        ("gyro CV rms", [figure(s.gyro_cv_rms_deg, 1, "°") for s in summaries]),
        ("mag CV", [figure(s.mag_cv_spread, 100, " %") for s in summaries]),
    ]
    widths = [max(len(title), *(len(value) for value in values)) for title, values in columns]
    lines = ["  ".join(f"{title:<{width}}" for (title, _), width in zip(columns, widths,
                                                                         strict=True))
             + "  note"]
    for row, s in enumerate(summaries):
        note = s.message if s.failed else s.flags or s.message
        cells = [f"{values[row]:<{width}}" for (_, values), width in zip(columns, widths,
                                                                         strict=True)]
        lines.append(("  ".join(cells) + f"  {note}").rstrip())
    failed = sum(s.failed for s in summaries)
    lines.append(f"{len(summaries) - failed} of {len(summaries)} units calibrated"
                 + (f", {failed} failed" if failed else ""))
    return lines


def summary_text(summaries: Sequence[UnitSummary]) -> str:
    """Write the summary table as CSV text (COLUMNS)."""
    import csv  # noqa: PLC0415
    import io  # noqa: PLC0415

    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(COLUMNS)
    for s in summaries:
        writer.writerow(["" if value is None else f"{value:.6g}" if isinstance(value, float)
                         else value for value in s])
    return text.getvalue()
