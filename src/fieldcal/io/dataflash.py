"""ArduPilot DataFlash logs (``.bin``), indexed with pymavlink's DFReader.

pymavlink is an optional dependency: ``pip install 'fieldcal[ardupilot]'``.

The triads come from these messages, in ArduPilot's units:

========= ==================================== ==========================================
message   triads                               unit
========= ==================================== ==========================================
IMU       accel (AccX..Z), gyro (GyrX..Z)       m/s^2, rad/s
ACC, GYR  accel (AccX..Z), gyro (GyrX..Z)       m/s^2, rad/s (the fast batch-sampler logs)
MAG       mag (MagX..Z)                         milligauss (``mG``)
========= ==================================== ==========================================

Each message has one *instance* per sensor: its ``I`` field, or in old logs a numbered
message (``IMU2`` is instance 1 of IMU). ``instance`` chooses it, the same for every message
read (default 0). ``topic`` names the messages to read, comma-separated (``"ACC,GYR"``);
by default IMU (or, without IMU, ACC and GYR) and MAG, each that has the instance. To
calibrate a compass of another instance than the IMU's, read it alone (``topic="MAG"``).

Time is ``TimeUS`` (µs since boot) in seconds. IMU carries accel and gyro on one stamp; MAG
(and GYR against ACC) is sampled on its own, so it is joined onto the first message's time
base: interpolated linearly at its stamps, its samples before the start or after the end of
the other message dropped (see ``fieldcal.io._streams``).

The sensor's temperature is the IMU message's ``T`` (``Temp`` in logs before ArduPilot 4.0),
°C, when IMU is read; a log with a NaN there, or 0 throughout (a driver that reads none), has
no temperature (a ``read`` note says so).

DFReader indexes the file (where each message starts); the samples themselves are decoded
here with numpy, a chunk of messages at a time. A log that ends inside a message (a power
cut while logging) is refused: it may have lost more than its end.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal.errors import FormatError, InputError, detail, option
from fieldcal.io._streams import Merger, choices, library
from fieldcal.recording import Chunk, Recording

#: Message -> (triad, its columns) pairs, in column order.
MESSAGES = {
    "IMU": (("accel", ("AccX", "AccY", "AccZ")), ("gyro", ("GyrX", "GyrY", "GyrZ"))),
    "ACC": (("accel", ("AccX", "AccY", "AccZ")),),
    "GYR": (("gyro", ("GyrX", "GyrY", "GyrZ")),),
    "MAG": (("mag", ("MagX", "MagY", "MagZ")),),
}
UNITS = {"accel": "m/s^2", "gyro": "rad/s", "mag": "mG"}
#: The IMU message's temperature field, °C: ``T`` since ArduPilot 4.0, ``Temp`` before.
TEMPERATURE_COLUMNS = ("T", "Temp")
_HEAD = b"\xa3\x95\x80"  # every DataFlash log starts with a FMT message
_NUMBERED = re.compile(r"^(IMU|ACC|GYR|MAG)([2-9])$")
_NUMPY = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4",
          "q": "<i8", "Q": "<u8", "f": "<f4", "d": "<f8", "e": "<f2"}


@contextlib.contextmanager
def _silenced() -> Iterator[None]:
    """Discard what is printed meanwhile, by Python or by C code.

    DFReader's Cython indexer prints each bad byte of a corrupt log.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null, contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


@dataclass(frozen=True)
class _Source:
    """Where the samples of one message instance are: a message type, maybe filtered on I."""

    mtype: int
    dtype: np.dtype
    length: int  #: bytes of a message, its 3-byte header included
    scale: dict[str, float]  #: column -> multiplier of the format
    instance: int | None  #: the I value to keep, None for a numbered message


class _Log:
    """A DataFlash file indexed by DFReader: each message's format and where it starts."""

    def __init__(self, path: Path) -> None:
        dfreader = library("pymavlink.DFReader", "pymavlink", "ardupilot",
                           "ArduPilot DataFlash logs")
        if not path.is_file():
            raise InputError(f"{path} does not exist or is not a file.")
        with path.open("rb") as stream:
            if stream.read(3) != _HEAD:
                raise FormatError(f"{path} is not an ArduPilot DataFlash log (.bin): it does "
                                  "not start with a FMT message.")
        class Indexed(dfreader.DFReader_binary):  # type: ignore[name-defined]
            """DFReader's index without its clock.

            Working the clock out of a log without GPS parses every message in Python, and
            fieldcal reads TimeUS itself.
            """

            def init_clock(self) -> None:
                self._rewind(keep_messages=True)

        try:  # DFReader prints what it finds wrong; the errors below say it in one line
            with _silenced():
                self.reader = Indexed(str(path))
        except Exception as err:  # DFReader raises bare Exceptions and struct errors
            raise FormatError(f"{path} is not a readable DataFlash log ({detail(err)}).") from err
        self.path = path
        self.data = np.frombuffer(self.reader.data_map, dtype=np.uint8)
        self.sources: dict[str, dict[int, _Source]] = {}
        self.offsets: dict[int, np.ndarray] = {}
        try:
            self._index()
        except BaseException:
            self.close()
            raise

    def _index(self) -> None:
        """Find the messages fieldcal reads, and each one's instances."""
        path = self.path
        for name, mtype in self.reader.name_to_id.items():
            numbered = _NUMBERED.match(name)
            base = numbered[1] if numbered else name
            if base not in MESSAGES or not self.reader.offsets[mtype]:
                continue
            offsets = np.asarray(self.reader.offsets[mtype], dtype=np.int64)
            fmt = self.reader.formats[mtype]
            if offsets[-1] + fmt.len > len(self.data):
                raise FormatError(f"{path} is truncated: it ends inside a {name} message "
                                  f"(at byte {len(self.data)}): download the log again.")
            self.offsets[mtype] = offsets
            source = self._source(name, mtype, fmt)
            if numbered:
                self.sources.setdefault(base, {})[int(numbered[2]) - 1] = source
            elif "I" in fmt.columns:
                for value in np.unique(self._column(mtype, source.dtype, "I")):
                    self.sources.setdefault(base, {})[int(value)] = _Source(
                        mtype, source.dtype, source.length, source.scale, int(value))
            else:
                self.sources.setdefault(base, {})[0] = source

    def _source(self, name: str, mtype: int, fmt: Any) -> _Source:
        from pymavlink.DFReader import FORMAT_TO_STRUCT  # noqa: PLC0415 - optional library

        columns = list(fmt.columns)
        if len(fmt.format) != len(columns):
            raise FormatError(f"{self.path}: the FMT of {name} gives {len(fmt.format)} format "
                              f"codes for {len(columns)} columns: the log is corrupt.")
        repeated = sorted({c for c in columns if columns.count(c) > 1})
        if repeated:
            raise FormatError(f"{self.path}: the FMT of {name} names the column "
                              f"{', '.join(repeated)} twice: the log is corrupt.")
        base = _NUMBERED.sub(r"\1", name)
        missing = [c for _, cols in MESSAGES[base] for c in cols if c not in columns]
        if missing:
            raise FormatError(f"{self.path}: {name} has no {', '.join(missing)} field: not the "
                              "ArduPilot message fieldcal reads (or a corrupt FMT); read "
                              f"another with {option('topic')}.")
        unknown = sorted({code for code in fmt.format if code not in FORMAT_TO_STRUCT})
        if unknown:
            raise FormatError(f"{self.path}: the FMT of {name} has unknown format codes "
                              f"{''.join(unknown)!r}: the log is corrupt.")
        formats, scale = [], {}
        for column, code in zip(columns, fmt.format, strict=True):
            packed = FORMAT_TO_STRUCT[code][0]
            formats.append(_NUMPY.get(packed, f"S{packed[:-1]}"))
            if FORMAT_TO_STRUCT[code][1] is not None:
                scale[column] = FORMAT_TO_STRUCT[code][1]
        dtype = np.dtype({"names": columns, "formats": formats})
        if dtype.itemsize != fmt.len - 3:
            raise FormatError(f"{self.path}: the FMT of {name} says {fmt.len} bytes but its "
                              f"fields take {dtype.itemsize + 3}: the log is corrupt.")
        if "TimeUS" not in (dtype.names or ()):
            raise FormatError(f"{self.path}: {name} has no TimeUS field (a log before "
                              "ArduPilot 3.3?): fieldcal needs microsecond time stamps.")
        return _Source(mtype, dtype, fmt.len, scale, None)

    def _records(self, mtype: int, dtype: np.dtype, offsets: np.ndarray) -> np.ndarray:
        span = offsets[:, None] + 3 + np.arange(dtype.itemsize)
        return self.data[span].view(dtype).ravel()

    def _column(self, mtype: int, dtype: np.dtype, column: str) -> np.ndarray:
        return np.concatenate([self._records(mtype, dtype, part)[column]
                               for part in np.array_split(self.offsets[mtype],
                                                          max(1, len(self.offsets[mtype])
                                                              // 50_000))])

    def samples(self, source: _Source, columns: list[str],
                rows: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(t (n,) s, values (n, len(columns))) of a source, ``rows`` messages at a time."""
        offsets = self.offsets[source.mtype]
        for start in range(0, len(offsets), rows):
            records = self._records(source.mtype, source.dtype, offsets[start:start + rows])
            if source.instance is not None:
                records = records[records["I"] == source.instance]
            values = np.column_stack([records[c].astype(float) * source.scale.get(c, 1.0)
                                      for c in columns])
            yield records["TimeUS"].astype(float) * 1e-6, values

    def close(self) -> None:
        # The samples are copies (fancy indexing); only this view holds the file's mmap.
        self.data = np.empty(0, dtype=np.uint8)
        self.reader.close()


def streams(path: Path) -> dict[str, tuple[int, ...]]:
    """Messages of the log that fieldcal reads (IMU, ACC, GYR, MAG) -> their instances."""
    log = _Log(path)
    try:
        return {name: tuple(sorted(log.sources[name])) for name in MESSAGES
                if name in log.sources}
    finally:
        log.close()


def _choose(log: _Log, topic: str | None, wanted: int) -> list[str]:
    listing = "; ".join(f"{name}: {', '.join(map(str, sorted(ids)))}"
                        for name, ids in log.sources.items())
    if not log.sources:
        raise FormatError(f"{log.path} logs none of IMU, ACC, GYR, MAG: enable them "
                          "(LOG_BITMASK IMU, INS_LOG_BAT_*) and record again.")
    if topic is None:
        has = [name for name in MESSAGES if wanted in log.sources.get(name, {})]
        names = [name for name in has if name == "MAG" or name == "IMU" or "IMU" not in has]
        if not names:
            raise InputError(f"{log.path} has no instance {wanted} of IMU, ACC, GYR or MAG; "
                             f"instances: {listing}.")
        return names
    names = [name.strip().upper() for name in topic.split(",") if name.strip()]
    unknown = [name for name in names if name not in log.sources]
    if unknown or not names:
        raise InputError(f"{log.path} has no message {choices(unknown or [topic])} to read; "
                         f"messages: {choices(log.sources)}.")
    triads = [triad for name in names for triad, _ in MESSAGES[name]]
    if len(set(triads)) != len(triads):
        raise InputError(f"The messages {topic!r} give a triad twice: choose IMU or ACC,GYR.")
    missing = [name for name in names if wanted not in log.sources[name]]
    if missing:
        raise InputError(f"{log.path} has no instance {wanted} of {choices(missing)}; "
                         f"instances: {listing}.")
    return sorted(names, key=list(MESSAGES).index)


def read(path: Path, *, topic: str | None = None, instance: int | None = None) -> Recording:
    """Read an ArduPilot DataFlash log.

    Parameters
    ----------
    path : Path
        A DataFlash ``.bin`` log.
    topic : str, optional
        Comma-separated messages to read, from IMU, ACC, GYR, MAG; default IMU (else ACC,GYR)
        and MAG, each that has ``instance``.
    instance : int, optional
        The sensor instance of every message read; default 0.

    Returns
    -------
    Recording
        Time in seconds (``TimeUS``, µs since boot) of the first message read, the others
        interpolated onto it; accel in m/s², gyro in rad/s, mag in mG, each shape (N, 3) in
        the frame ArduPilot logs the message in. Read again from the file on every pass.

    Raises
    ------
    InputError
        The file is missing, pymavlink is not installed, or no message has ``instance``.
    FormatError
        The file is not a DataFlash log, is corrupt, or ends inside a message.
    """
    wanted = 0 if instance is None else instance
    log = _Log(path)
    notes: list[str] = []
    try:
        names = _choose(log, topic, wanted)
        temperature = _temperature(log, names[0], wanted, notes)
    finally:
        log.close()
    triads = tuple(triad for name in names for triad, _ in MESSAGES[name])

    def chunks(rows: int) -> Iterator[Chunk]:
        log = _Log(path)
        try:
            yield from _merged(log, names, wanted, rows, temperature)
        finally:
            log.close()

    return Recording(source=str(path), triads=triads, time="column",
                     units={triad: UNITS[triad] for triad in triads},
                     clock_known=True, _read=chunks, notes=tuple(notes),
                     temperature=None if temperature is None else "stated")


def _temperature(log: _Log, name: str, wanted: int, notes: list[str]) -> str | None:
    """Return the IMU message's temperature column (``T``, or ``Temp`` before 4.0), or None.

    Only the IMU message carries one (ACC, GYR and MAG do not), so only a read whose first
    message is IMU has it. A NaN or infinite value in it leaves it unread, with a note, rather
    than refusing a log whose triads read, and so does 0 in every message: ArduPilot logs 0
    for a sensor whose driver reads no temperature. The column is read once here to find out.
    """
    if name != "IMU":
        return None
    source = log.sources[name][wanted]
    column = next((c for c in TEMPERATURE_COLUMNS if c in (source.dtype.names or ())), None)
    if column is None:
        return None
    bad = count = warm = 0
    for start in range(0, len(log.offsets[source.mtype]), 50_000):
        # One pass over the messages for both fields (two of _column cost twice that).
        records = log._records(source.mtype, source.dtype,
                               log.offsets[source.mtype][start:start + 50_000])
        values = records[column] if source.instance is None else \
            records[column][records["I"] == source.instance]
        bad += int(np.count_nonzero(~np.isfinite(values.astype(float))))
        count += len(values)
        warm += int(np.count_nonzero(values))
    if bad or not warm:
        notes.append(f"temperature not read: {name} instance {wanted} "
                     + (f"has a NaN or infinite {column} in {bad} of {count} messages" if bad
                        else f"logs {column} = 0 throughout (its driver reads no temperature)"))
        return None
    return column


def _merged(log: _Log, names: list[str], wanted: int, rows: int,
            temperature: str | None) -> Iterator[Chunk]:
    """Yield the messages' samples on the first one's time base, ``rows`` at a time.

    ``temperature``, the first message's temperature column, rides along as its last column.
    """
    merger = Merger(str(log.path), {name: f"{name} instance {wanted}" for name in names})
    columns = {name: [c for _, cols in MESSAGES[name] for c in cols] for name in names}
    if temperature is not None:
        columns[names[0]].append(temperature)
    pending = {name: log.samples(log.sources[name][wanted], columns[name], rows)
               for name in names}
    # Push the stream that is furthest behind in time, so that every buffer stays short.
    while pending:
        name = min(pending, key=lambda n: merger.latest(n))
        batch = next(pending[name], None)
        if batch is None:
            del pending[name]
            continue
        merger.push(name, *batch)
        yield from _split(merger.pop(rows), names, temperature is not None)
    yield from _split(merger.pop(rows, final=True), names, temperature is not None)
    merger.check_done()


def _split(chunks: Iterator[Chunk], names: list[str], temperature: bool) -> Iterator[Chunk]:
    """Chunks keyed by message split into triads (and the first's last column, a temperature)."""
    for chunk in chunks:
        triads = {}
        for name in names:
            values = chunk.triads[name]
            for k, (triad, _) in enumerate(MESSAGES[name]):
                triads[triad] = values[:, 3 * k:3 * k + 3]
        yield Chunk(t=chunk.t, triads=triads,
                    temperature=chunk.triads[names[0]][:, -1] if temperature else None)
