"""The canonical sample file of SPEC.md: CSV, one header line, columns t, ax ay az, gx gy gz...

Read in chunks of lines so a long log never sits in memory whole. Other layouts are mapped onto
the canonical names with ``columns`` (``{"ax": "acc_x", ...}``); a log without ``t`` may be given
a sample rate, which makes its time ``index / rate``.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from fieldcal.errors import FormatError, InputError
from fieldcal.io.files import open_text
from fieldcal.recording import CHUNK_ROWS, TRIADS, Chunk, Recording

#: Larger magnitudes are corrupt data (and would overflow the statistics), not readings.
MAX_ABS_VALUE = 1e100


@dataclass(frozen=True, kw_only=True)
class CsvLog:
    """An opened sample file: its header mapped to canonical columns."""

    path: Path
    delimiter: str
    header: list[str]
    indices: dict[str, int]  #: canonical column name -> position in the row
    rate_hz: float | None = None
    columns: dict[str, str] = field(default_factory=dict)

    @property
    def timed(self) -> bool:
        """True when the log has a time column or a given sample rate."""
        return "t" in self.indices or self.rate_hz is not None

    @property
    def triads(self) -> list[str]:
        return [name for name, cols in TRIADS.items() if all(c in self.indices for c in cols)]

    def chunks(self, rows: int = CHUNK_ROWS) -> Iterator[Chunk]:
        """Yield the data in chunks, checking values and time order as they come."""
        wanted = [c for c in ("t",) if c in self.indices]
        for triad in self.triads:
            wanted.extend(TRIADS[triad])
        usecols = [self.indices[c] for c in wanted]
        starts = {name: wanted.index(TRIADS[name][0]) for name in self.triads}
        last_t = -np.inf
        row = 0
        with open_text(self.path) as stream:
            stream.readline()
            while True:
                data = self._read_rows(stream, usecols, rows, row)
                if data.shape[0] == 0:
                    break
                # One pass: NaN fails every comparison, inf and absurd values this one.
                if not np.all(np.abs(data) <= MAX_ABS_VALUE):
                    raise self._bad_value(data, row)
                values = dict(zip(wanted, data.T, strict=True))
                if "t" in values:
                    t = values["t"]
                    back = np.flatnonzero(np.diff(np.concatenate([[last_t], t])) < 0)
                    if len(back):
                        line = _line_of(self.path, row + int(back[0]))
                        raise FormatError(f"{self.path}: time goes back at line {line} "
                                          f"(t = {t[back[0]]:g} s): sort the log or split it.")
                    last_t = t[-1]
                elif self.rate_hz is not None:
                    t = (row + np.arange(len(data))) / self.rate_hz
                else:
                    t = (row + np.arange(len(data))).astype(float)
                # The triads were parsed in column order: slices of ``data``, not copies.
                triads = {name: data[:, start:start + 3] for name, start in starts.items()}
                yield Chunk(first_row=row, t=t, triads=triads)
                row += len(data)
        if row == 0:
            raise FormatError(f"{self.path} has a header but no data rows: record a log first.")


    def _bad_value(self, data: np.ndarray, row: int) -> FormatError:
        """The error for the first row with a NaN, infinite or absurd value."""
        finite = np.all(np.isfinite(data), axis=1)
        if not np.all(finite):
            line = _line_of(self.path, row + int(np.argmax(~finite)))
            return FormatError(f"{self.path}: line {line} has a NaN or infinite value: remove "
                               "or repair such rows.")
        line = _line_of(self.path, row + int(np.argmax(np.any(np.abs(data) > MAX_ABS_VALUE,
                                                               axis=1))))
        return FormatError(f"{self.path}: line {line} has a value beyond {MAX_ABS_VALUE:g}, "
                           "no sensor reading or time: repair it.")

    def _read_rows(self, stream: TextIO, usecols: list[int], rows: int,
                   row: int) -> np.ndarray:
        """Up to ``rows`` data rows from ``stream`` (numpy reads the file's lines one by one,
        so the stream stays at the next row; blank lines are skipped)."""
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # numpy: "input contained no data"
                return np.loadtxt(stream, delimiter=self.delimiter, usecols=usecols, ndmin=2,
                                  dtype=float, max_rows=rows, comments=None)
        except UnicodeDecodeError as err:
            raise FormatError(f"{self.path} holds bytes that are not UTF-8 text (binary data?): "
                              "export the log as CSV or remove the corrupt rows.") from err
        except ValueError as err:
            raise _bad_line(self.path, self.delimiter, usecols, row, err) from err


def _line_of(path: Path, data_row: int) -> int:
    """Line number in the file (header = 1) of a data row counted from 0, blank lines skipped."""
    with open_text(path) as stream:
        stream.readline()
        seen = -1
        for number, line in enumerate(stream, start=2):
            if line.rstrip("\r\n"):
                seen += 1
                if seen == data_row:
                    return number
    return data_row + 2


def _bad_line(path: Path, delimiter: str, usecols: list[int], first_row: int,
              err: Exception) -> FormatError:
    """The error naming the first unparsable line at or after data row ``first_row``."""
    start = _line_of(path, first_row)
    with open_text(path) as stream:
        for number, line in enumerate(stream, start=1):
            if number < start or not line.rstrip("\r\n"):
                continue
            if _first_bad_line([line], delimiter, usecols) is not None:
                text = line.strip()
                shown = text[:60] + ("..." if len(text) > 60 else "")
                return FormatError(f"{path}: line {number} is not numeric CSV in the expected "
                                   f"columns ({shown!r}): fix or remove it.")
    return FormatError(f"{path}: a line is not numeric CSV in the expected columns "
                       f"({_short(err)}): fix or remove it.")


def read_lines(stream: TextIO, rows: int, path: Path) -> list[str]:
    """The next ``rows`` lines of a text stream; binary bytes in them are a FormatError."""
    try:
        return list(itertools.islice(stream, rows))
    except UnicodeDecodeError as err:
        raise FormatError(f"{path} holds bytes that are not UTF-8 text (binary data?): export "
                          "the log as CSV or remove the corrupt rows.") from err


def _parse(lines: list[str], delimiter: str, usecols: list[int], row: int,
           path: Path) -> np.ndarray:
    """Parse lines holding data rows ``row`` onwards (counted from 0, blank lines skipped)."""
    try:
        return np.loadtxt(lines, delimiter=delimiter, usecols=usecols, ndmin=2, dtype=float,
                          comments=None)
    except ValueError as err:
        raise _bad_line(path, delimiter, usecols, row, err) from err


def _first_bad_line(lines: list[str], delimiter: str, usecols: list[int]) -> int | None:
    for i, line in enumerate(lines):
        if not line.rstrip("\r\n"):
            continue  # numpy skips empty lines (but not lines of spaces)
        fields = line.rstrip("\r\n").split(delimiter)
        try:
            [float(fields[c]) for c in usecols]
        except (ValueError, IndexError):
            return i
    return None


def _short(err: Exception) -> str:
    return str(err).splitlines()[0][:120]


def open_log(path: Path, *, columns: dict[str, str] | None = None,
             rate_hz: float | None = None) -> CsvLog:
    """Open a sample file and map its header (no data is read yet).

    Parameters
    ----------
    path : Path
    columns : dict, optional
        Canonical name -> header name, for other layouts (``{"ax": "acc_x"}``).
    rate_hz : float, optional
        Sample rate for a log without a ``t`` column.
    """
    try:
        with open_text(path) as stream:
            header_line = stream.readline()
    except UnicodeDecodeError as err:
        raise FormatError(f"{path} is not a UTF-8 text CSV (binary data?): export the log "
                          "as CSV.") from err
    if not header_line.strip():
        raise FormatError(f"{path} is empty: it needs a header line and data rows.")
    if "\x00" in header_line:
        raise FormatError(f"{path} is not a text CSV (it holds binary data).")
    delimiter = max([",", ";", "\t"], key=header_line.count)
    header = [name.strip().strip('"') for name in header_line.rstrip("\r\n").split(delimiter)]
    columns = dict(columns or {})
    unknown = [src for src in columns.values() if src not in header]
    if unknown:
        raise InputError(f"{path} has no column {', '.join(unknown)} (header: "
                         f"{', '.join(header[:12])}).")
    indices = {}
    for canonical in ["t", *itertools.chain(*TRIADS.values())]:
        source = columns.get(canonical, canonical)
        if source in header:
            indices[canonical] = header.index(source)
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"The sample rate must be positive, got {rate_hz}.")
    if rate_hz is not None and "t" in indices:
        raise InputError(f"{path} has a time column t: --rate is only for logs without one.")
    log = CsvLog(path=path, delimiter=delimiter, header=header, indices=indices,
                 rate_hz=rate_hz, columns=columns)
    if not log.triads:
        raise FormatError(f"{path} has no complete sensor triad (ax,ay,az / gx,gy,gz / mx,my,mz); "
                          f"its header is: {', '.join(header[:12])}. Rename the columns or map "
                          "them with --columns ax=NAME,...")
    return log


def read_intervals(path: Path) -> list[tuple[float, float]]:
    """A ``start,end`` CSV of static intervals (seconds), validated."""
    try:
        with open_text(path) as stream:
            header = [h.strip() for h in stream.readline().strip().split(",")]
            if header != ["start", "end"]:
                raise FormatError(f"{path} must have the header 'start,end', got "
                                  f"'{','.join(header)}'.")
            lines = [line for line in stream if line.strip()]
    except UnicodeDecodeError as err:
        raise FormatError(f"{path} is not a UTF-8 text CSV.") from err
    if not lines:
        raise FormatError(f"{path} lists no intervals.")
    try:
        data = np.loadtxt(lines, delimiter=",", ndmin=2)
    except ValueError as err:
        raise FormatError(f"{path}: intervals must be two numbers per line ({_short(err)}).") \
            from err
    if data.shape[1] != 2 or not np.all(np.isfinite(data)) or np.any(data[:, 1] <= data[:, 0]):
        raise FormatError(f"{path}: every interval needs finite start < end.")
    return [(float(a), float(b)) for a, b in data]


def parse_columns(text: str | None) -> dict[str, str]:
    """``"ax=acc_x,ay=acc_y"`` -> ``{"ax": "acc_x", "ay": "acc_y"}``."""
    if not text:
        return {}
    known = {"t", *itertools.chain(*TRIADS.values())}
    mapping = {}
    for item in text.split(","):
        name, sep, source = item.partition("=")
        if not sep or name.strip() not in known or not source.strip():
            raise InputError(f"--columns expects NAME=HEADER pairs with NAME in "
                             f"{', '.join(sorted(known))}; got '{item}'.")
        if name.strip() in mapping:
            raise InputError(f"--columns names {name.strip()} twice.")
        mapping[name.strip()] = source.strip()
    sources = list(mapping.values())
    shared = sorted({src for src in sources if sources.count(src) > 1})
    if shared:
        raise InputError(f"--columns maps several names to the column {shared[0]}: each "
                         "column may be one axis only.")
    return mapping


def read(path: Path, *, columns: dict[str, str] | None = None, rate_hz: float | None = None,
         units: dict[str, str] | None = None) -> Recording:
    """The :class:`Recording` of a sample file (SPEC's canonical CSV, or mapped ``columns``).

    Parameters
    ----------
    path : Path
    columns : dict, optional
        Canonical name -> header name, for other layouts (``{"ax": "acc_x"}``).
    rate_hz : float, optional
        Sample rate for a log without a ``t`` column.
    units : dict, optional
        Triad name -> raw unit (``{"accel": "g"}``); ``auto`` for the others.
    """
    log = open_log(path, columns=columns, rate_hz=rate_hz)
    time = "column" if "t" in log.indices else "rate" if rate_hz is not None else "index"
    recording = Recording(source=str(path), triads=tuple(log.triads), time=time,
                          rate_hz=rate_hz, _read=lambda rows: log.chunks(rows))
    stated = {name: unit for name, unit in (units or {}).items()
              if unit != "auto" and name in log.triads}
    return recording.with_units(**stated) if stated else recording
