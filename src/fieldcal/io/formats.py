r"""Which reader a log needs, told from its content (not only its extension), and the dispatch.

=================  ==========================================================  ================
format             recognised by                                               reader
=================  ==========================================================  ================
ROS 1 bag          ``#ROSBAG V2.0`` at the start                               io.ros
ROS 2 bag          a folder holding ``metadata.yaml`` and ``.db3``/``.mcap``   io.ros
MCAP               ``\x89MCAP0\r\n`` at the start                              io.ros
ULog               ``ULog\x01\x12\x35`` at the start                           io.ulog
DataFlash .bin     messages starting ``0xA3 0x95`` (the first two, in a row)   io.dataflash
Parquet            ``PAR1`` at the start                                       io.tables
Feather / Arrow    ``ARROW1`` at the start                                     io.tables
MATLAB v7.3        HDF5 signature at byte 512, text header ``MATLAB 7.3``      io.tables
HDF5               ``\x89HDF\r\n\x1a\n`` at the start                          io.tables
MATLAB v5          text header ``MATLAB 5.0 MAT-file``                         io.tables
folder of tables   a folder of .mat/.h5/.parquet/.feather files                io.tables
CSV                anything else                                               io.csv
=================  ==========================================================  ================

The robotics readers are imported by name when a file needs them, and the optional modules
(pyarrow, h5py, scipy) only by the reader of a file in their format: reading a CSV imports
none of them.
"""

from __future__ import annotations

import importlib
import stat
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from fieldcal.errors import API_OPTIONS, FormatError, InputError, option
from fieldcal.recording import TRIADS, Chunk, Recording

#: Format name -> module reading it (a ``read(path, *, topic, instance) -> Recording``).
ROBOTICS = {"ROS 1 bag": "ros", "ROS 2 bag": "ros", "MCAP": "ros", "ULog": "ulog",
            "DataFlash": "dataflash"}
#: Formats read by fieldcal.io.tables.
TABLES = ("Parquet", "Feather", "HDF5", "MATLAB v7.3", "MATLAB v5")
#: Extensions of the files a recording folder is made of.
TABLE_SUFFIXES = (".mat", ".h5", ".hdf5", ".he5", ".parquet", ".pq", ".feather", ".arrow")

_HDF5 = b"\x89HDF\r\n\x1a\n"
_MAGIC = ((b"#ROSBAG V2.0", "ROS 1 bag"), (b"\x89MCAP0\r\n", "MCAP"),
          (b"ULog\x01\x12\x35", "ULog"), (b"PAR1", "Parquet"), (b"ARROW1", "Feather"),
          (_HDF5, "HDF5"))


@dataclass(frozen=True, kw_only=True)
class Source:
    """What a log is, for ``fieldcal inspect``'s ``format`` line.

    Attributes
    ----------
    format : str
        One of the module table's format names (``"MATLAB v7.3"``), or ``"folder"`` of them.
    where : Mapping
        Triad -> where in the file(s) it is read (``"accelBuffer (10528x4: t,x,y,z)"``).
    samples : int or None
        Sample count, when the file says it without being read (None for CSV and robotics).
    paired : str
        How triads on different time bases were paired ('' when they share one).
    """

    format: str
    where: Mapping[str, str] = field(default_factory=dict)
    samples: int | None = None
    paired: str = ""

    def line(self) -> str:
        """``format    Parquet: accel <- columns ax,ay,az; 120000 samples`` (one line)."""
        parts = [f"{name} <- {where}" for name, where in self.where.items()]
        text = f"format    {self.format}" + (": " + "; ".join(parts) if parts else "")
        if self.samples is not None:
            text += f"; {self.samples} samples"
        return text + (f"; {self.paired}" if self.paired else "")


def detect(path: Path) -> str:
    """Tell the format of the log at ``path`` from its first bytes (a folder: from its files).

    Parameters
    ----------
    path : Path
        A log file or a folder.

    Returns
    -------
    str
        A format name of the module's table (``"Parquet"``, ``"ROS 2 bag"``), ``"folder"``
        for a folder of table files, ``"CSV"`` for anything else.

    Raises
    ------
    InputError
        The path does not exist, cannot be read, is no regular file, or is a folder of
        nothing fieldcal reads.
    FormatError
        The file is JSON.
    """
    if path.is_dir():
        if (path / "metadata.yaml").is_file() and any(
                p.suffix in (".db3", ".mcap") for p in path.iterdir()):
            return "ROS 2 bag"
        if _table_files(path):
            return "folder"
        raise InputError(f"{path} is a folder with no log fieldcal reads (a ROS 2 bag, or "
                         f"{', '.join(TABLE_SUFFIXES)} files): give a log file.")
    try:
        regular(path)
        with open(path, "rb") as stream:
            head = stream.read(528)
    except FileNotFoundError as err:
        raise InputError(f"{path} does not exist: check the path.") from err
    except OSError as err:
        raise InputError(f"Could not read {path}: {err.strerror or err}.") from err
    for magic, name in _MAGIC:
        if head.startswith(magic):
            return name
    # v7.3 is HDF5 after a 512-byte text header; the HDF5 signature decides, as some writers
    # leave the v5 text in that header.
    if head.startswith(b"MATLAB ") and head[512:520] == _HDF5:
        return "MATLAB v7.3"
    if head.startswith(b"MATLAB 5.0 MAT-file"):
        return "MATLAB v5"
    if _dataflash(head):
        return "DataFlash"
    if head.lstrip(b"\xef\xbb\xbf \t\r\n")[:1] in (b"{", b"["):
        raise FormatError(f"{path} is JSON, which fieldcal does not read: write its samples as "
                          "a CSV (t, ax, ay, az, ... or mx, my, mz), or give a log in one of the "
                          "formats fieldcal reads (CSV, Parquet, Feather, HDF5, MATLAB, ROS "
                          "bags, MCAP, PX4 ULog, ArduPilot DataFlash).")
    return "CSV"


def regular(path: Path) -> None:
    """Refuse an input (a log, a calibration file...) that is no regular file.

    A FIFO or a socket would block the reader forever, a device would be read without end.

    Parameters
    ----------
    path : Path
        An existing path.

    Raises
    ------
    InputError
        ``path`` is a FIFO, a socket, a device or otherwise not a regular file.
    """
    mode = path.stat().st_mode
    if not stat.S_ISREG(mode):
        kind = ("a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a socket" if
                stat.S_ISSOCK(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
                else "not a regular file")
        raise InputError(f"{path} is {kind}: fieldcal reads its inputs from regular files "
                         "only; save the stream to a file first.")


def _dataflash(head: bytes) -> bool:
    """Tell whether ``head`` starts with two DataFlash messages in a row.

    A message is 0xA3 0x95 and a type; for the FMT message that opens every log (type 0x80,
    89 bytes long) the next header must follow right after it.
    """
    if not head.startswith(b"\xa3\x95"):
        return False
    return len(head) < 91 or head[2] != 0x80 or head[89:91] == b"\xa3\x95"


def _table_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir()
                  if p.is_file() and p.suffix.lower() in TABLE_SUFFIXES
                  and not p.name.startswith("."))


def read(path: Path | str | Sequence[Path | str], *, columns: Mapping[str, str] | None = None,
         rate_hz: float | None = None, units: Mapping[str, str] | None = None,
         topic: str | None = None, instance: int | None = None,
         sensors: Sequence[str] | None = None, **csv_options: Any) -> Recording:
    """Read a log in any format fieldcal reads (see the module's table).

    Parameters
    ----------
    path : Path, or a sequence of them
        A log file, a recording folder, or several table files making one recording.
    columns : Mapping, optional
        Canonical name -> the file's column (CSV, Parquet, Feather, HDF5 and MATLAB vectors).
    rate_hz : float, optional
        Sample rate of a log without time stamps (CSV and tables).
    units : Mapping, optional
        Triad -> raw unit; units of triads the log does not hold are ignored when ``auto``.
    topic : str, optional
        ROS topic, ULog message or DataFlash message to read; the group of an HDF5 file.
    instance : int, optional
        Multi-instance sensor to read (ULog, DataFlash).
    sensors : sequence of str, optional
        Read only these triads; in tables, a magnetometer on its own time base is then not
        paired to the accelerometer's.
    **csv_options
        Passed to :func:`fieldcal.io.csv.read` for a CSV.

    Returns
    -------
    Recording
        Time in seconds (or untimed with ``rate_hz``) and the triads the log holds, each
        shape (N, 3) in the log's raw units and sensor frame, read chunk by chunk.

    Raises
    ------
    InputError
        The path cannot be read, an option does not apply to the format, or a triad or
        unit asked for is not there.
    FormatError
        The file's content is not in a layout its format's reader reads.
    """
    return open_source(path, columns=columns, rate_hz=rate_hz, units=units, topic=topic,
                       instance=instance, sensors=sensors, **csv_options)[0]


def describe(path: Path | str | Sequence[Path | str], **options: Any) -> Source:
    """Describe a log without reading its samples.

    Parameters
    ----------
    path : Path, or a sequence of them
        As :func:`read`'s.
    **options
        :func:`read`'s options.

    Returns
    -------
    Source
        Its format, where each triad is read from, and its sample count when known.
    """
    return open_source(path, **options)[1]


def open_source(path: Path | str | Sequence[Path | str], *,
                columns: Mapping[str, str] | None = None, rate_hz: float | None = None,
                units: Mapping[str, str] | None = None, topic: str | None = None,
                instance: int | None = None, sensors: Sequence[str] | None = None,
                joined: Mapping[str, Path | str] | None = None,
                **csv_options: Any) -> tuple[Recording, Source]:
    """Open a log once, for :func:`read`'s Recording and :func:`describe`'s Source.

    Parameters
    ----------
    path, columns, rate_hz, units, topic, instance, sensors, **csv_options
        As for :func:`read`.
    joined : Mapping of str to path, optional
        Triad -> file (``{"gyro": "gyro.mat"}``): triads recorded in files of their own,
        joined on the log's time stamps (:mod:`fieldcal.io.join`).

    Returns
    -------
    tuple of (Recording, Source)
        The recording, as :func:`read` returns it, and what the log is.
    """
    paths = [Path(p) for p in path] if isinstance(path, Sequence) and not isinstance(
        path, str) else [Path(path)]
    if not paths:
        raise InputError("Give a log file or folder to read.")
    units = _units(units)
    if joined:
        from fieldcal.io import join  # noqa: PLC0415 - a recording in several files only

        if len(paths) > 1:
            raise InputError("Files joined on time go with one log: give one.")
        recording, source = join.open_joined(open_source, detect, paths[0], joined,
                                             columns=columns, rate_hz=rate_hz, topic=topic,
                                             instance=instance, **csv_options)
        return _with_units(_only(recording, sensors), units), source
    kind = detect(paths[0]) if len(paths) == 1 else "files"
    given = {"columns": columns or None, "rate": rate_hz, "topic": topic,
             "instance": instance, "sensors": sensors, **csv_options}
    if kind == "CSV":
        _refuse(kind, paths[0], given, allowed=("columns", "rate", "sensors", *csv_options))
        from fieldcal.io import csv  # noqa: PLC0415 - the reader of this format only

        recording = csv.read(paths[0], columns=dict(columns or {}), rate_hz=rate_hz,
                             units=units, **csv_options)
        recording = _with_units(_only(recording, sensors), units)
        return recording, Source(format="CSV")
    if kind in ROBOTICS:
        _refuse(kind, paths[0], given, allowed=("topic", "instance", "sensors"))
        module = _robotics(kind)
        recording = _only(module.read(paths[0], topic=topic, instance=instance), sensors)
        source = Source(format=kind, where={n: recording.source for n in recording.triads})
        return _with_units(recording, units), source
    _refuse(kind, paths[0], given, allowed=("columns", "rate", "sensors")
            + (("topic",) if kind in ("HDF5", "MATLAB v7.3", "folder", "files") else ()))
    from fieldcal.io import tables  # noqa: PLC0415 - the reader of these formats only

    files = _table_files(paths[0]) if kind == "folder" else paths
    found: list[tables.Table] = []
    for file in files:
        file_kind = kind if kind in TABLES else detect(file)
        if file_kind not in TABLES:
            raise FormatError(f"{file} is {'a ' + file_kind if file_kind != 'CSV' else 'no'} "
                              "table file (Parquet, Feather, HDF5, MATLAB): read it on its own.")
        found += _tables(tables, file, file_kind, dict(columns or {}), topic)
    if not found:
        shown = ", ".join(p.name for p in files[:8])
        raise FormatError(f"{', '.join(map(str, paths))} holds no sensor triad ({shown}): name "
                          "the arrays ax,ay,az,... or accel/gyro/mag (see fieldcal.io.tables), "
                          f"or map them with {option('columns')}.")
    label = str(paths[0]) if len(paths) == 1 else ", ".join(map(str, paths))
    recording = tables.recording(found, source=label, rate_hz=rate_hz, sensors=sensors,
                                 units=units)
    where = {}
    for table in found:
        for name, text in table.where.items():
            if name in recording.triads:
                where[name] = (f"{table.path.name}: {text}" if len(files) > 1 else text)
    where = {name: where[name] for name in recording.triads}
    kept = [t for t in found if any(n in recording.triads for n in t.where)]
    paired = ""
    if len(kept) > 1:
        others = [n for t in kept if recording.triads[0] not in t.where
                  for n in t.where if n in recording.triads]
        paired = (f"{', '.join(others)} linearly interpolated onto {recording.triads[0]}'s "
                  "time stamps (exact where the stamps agree), cut to the span all cover")
    source = Source(format=kind if len(files) == 1 or kind not in ("folder", "files")
                    else f"{kind} of {_kinds(files)}",
                    where=where, samples=kept[0].count if len(kept) == 1 else None,
                    paired=paired)
    return _with_units(recording, units), source


def _kinds(files: Sequence[Path]) -> str:
    return ", ".join(sorted({detect(f) for f in files}))


def _tables(tables: Any, path: Path, kind: str, columns: dict[str, str],
            topic: str | None) -> list[Any]:
    if kind == "Parquet":
        return [tables.parquet_table(path, columns)]
    if kind == "Feather":
        return [tables.feather_table(path, columns)]
    if kind == "MATLAB v5":
        from fieldcal.io import matlab  # noqa: PLC0415 - the reader of this format only

        return list(matlab.mat5_tables(path, columns))
    return list(tables.hdf5_tables(path, columns, topic, kind=kind))


def _only(recording: Recording, sensors: Sequence[str] | None) -> Recording:
    """Keep only the triads in ``sensors`` (all when None)."""
    if sensors is None or tuple(sensors) == recording.triads:
        return recording
    missing = [name for name in sensors if name not in recording.triads]
    if missing:
        raise InputError(f"{recording.source} has no {', '.join(missing)} (it holds "
                         f"{', '.join(recording.triads)}).")
    kept = tuple(name for name in recording.triads if name in sensors)

    def read(rows: int) -> Iterator[Chunk]:
        for chunk in recording.chunks(rows):
            yield Chunk(t=chunk.t, triads={name: chunk.triads[name] for name in kept})

    return replace(recording, triads=kept, _read=read,
                   units={n: u for n, u in recording.units.items() if n in kept})


def _units(units: Mapping[str, str] | None) -> dict[str, str]:
    """Check the units option: triad names from TRIADS only (a typo is not ignored)."""
    units = dict(units or {})
    unknown = [name for name in units if name not in TRIADS]
    if unknown:
        raise InputError(f"Units are given per triad ({', '.join(TRIADS)}), got "
                         f"{', '.join(map(repr, unknown))}: use {option('accel_units')}.")
    return units


def _with_units(recording: Recording, units: Mapping[str, str]) -> Recording:
    # "auto" leaves the unit the reader found (a flight log's, a CSV's column names) alone.
    stated = {name: unit for name, unit in units.items() if unit != "auto"}
    absent = [name for name, unit in stated.items() if name not in recording.triads]
    if absent:
        raise InputError(f"{recording.source} has no {', '.join(absent)} triad to give a unit "
                         f"(it holds {', '.join(recording.triads)}).")
    return recording.with_units(**stated) if stated else recording


def _refuse(kind: str, path: Path, given: Mapping[str, Any], allowed: Sequence[str]) -> None:
    """Refuse, in one line, the first option this format cannot use.

    Every option is spelled as the interface that shows the message spells it
    (``topic=...`` or ``--topic``).
    """
    for name, value in given.items():
        if value is not None and name not in allowed:
            takes = ", ".join(map(_spelled, allowed))
            raise InputError(f"{path} is a {kind} log: {_spelled(name)} does not apply to it "
                             f"({'it takes ' + takes if allowed else 'drop it'}).")


def _spelled(name: str) -> str:
    """Mark an option for the message (:func:`fieldcal.errors.option`).

    A reader's own keyword (``headerless``, API only) stays as it is.
    """
    return option(name) if name in API_OPTIONS else name


def _robotics(kind: str) -> Any:
    name = f"fieldcal.io.{ROBOTICS[kind]}"
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as err:
        if err.name != name:
            raise
        raise FormatError(f"This fieldcal cannot read {kind} logs yet (no {name}): export the "
                          "log as CSV.") from err
