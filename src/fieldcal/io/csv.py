"""The canonical sample file (README, "Commands"): CSV, one header line, t, ax ay az, gx gy gz...

Read in chunks of lines so a long log never sits in memory whole; a file of FAST_MIN_BYTES or
more is parsed by pyarrow when it is installed (3x numpy's parse), each block it cannot vouch
for by numpy, so results and messages do not depend on it. Other layouts are mapped onto
the canonical names with ``columns`` (``{"ax": "acc_x", ...}``); a log without ``t`` may be given
a sample rate, which makes its time ``index / rate``.

Loggers write more than the canonical file, so the reader also takes:

- a preamble of up to PREAMBLE_LINES lines before the header (``Fs,50.00``): skipped, and a
  ``key,value`` line naming the sample rate (``Fs``, ``rate``, ``sample rate`` …, in Hz) gives
  the rate of a log without ``t``;
- no header at all, three numeric columns (Magneto's input): the triad they hold is named by
  the caller (``fieldcal calibrate --sensors mag``);
- columns separated by commas, semicolons, tabs or spaces (runs of spaces count as one).
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
import re
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import BinaryIO, TextIO

import numpy as np

from fieldcal.errors import FormatError, InputError, option
from fieldcal.io.columns import (
    ColumnMap,
    excerpt,
    map_columns,
    names_a_triad,
    shown,
    shown_names,
    triad_hint,
    triad_like,
    unit_notes,
)
from fieldcal.io.files import open_bytes, open_text
from fieldcal.recording import (
    CHUNK_ROWS,
    MAX_ABS_VALUE,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    TRIADS,
    Chunk,
    Recording,
    check_rate,
)

#: Longest line read, line break included (header too): a longer one is binary data or a missing
#: line break, and reading it whole would cost memory in proportion to its length.
MAX_LINE_CHARS = 65_536
#: Most characters read at once (a chunk of rows).
MAX_BLOCK_CHARS = 1 << 23
#: Most lines looked at for the header: a logger's preamble (rate, start time) comes first.
PREAMBLE_LINES = 20
#: A preamble line ``key,value`` whose key names the sample rate in Hz.
RATE_KEY = re.compile(r"(fs|rate|sample[ _]?rate|sampling[ _](rate|frequency)|frequency|odr)"
                      r"([ _]?\(?hz\)?)?", re.IGNORECASE)


@dataclass(frozen=True, kw_only=True)
class CsvLog:
    """An opened sample file: its header mapped to canonical columns."""

    path: Path
    delimiter: str
    header: list[str]
    indices: dict[str, int]  #: canonical column name -> position in the row
    rate_hz: float | None = None
    #: File lines before the first data row: the preamble and the header (0: no header).
    skip: int = 1
    notes: tuple[str, ...] = ()  #: what the reader inferred (preamble, rate, no header)
    #: How the header was mapped: units and the time unit its names state.
    named: ColumnMap = field(default_factory=lambda: ColumnMap(found={}))

    @property
    def timed(self) -> bool:
        """True when the log has a time column or a given sample rate."""
        return "t" in self.indices or self.rate_hz is not None

    @property
    def triads(self) -> list[str]:
        """The triads whose three columns the header has, in ``TRIADS`` order."""
        return [name for name, cols in TRIADS.items() if all(c in self.indices for c in cols)]

    def chunks(self, rows: int = CHUNK_ROWS) -> Iterator[Chunk]:
        """Yield the data as Chunks of up to ``rows`` rows: time in s, triads (n, 3) raw.

        Fields, values and time order are checked as they come (a FormatError names the line).
        """
        wanted = ["t"] * ("t" in self.indices) + [c for tr in self.triads for c in TRIADS[tr]]
        wanted += ["temp"] * ("temp" in self.indices)  # °C, or °F: converted below
        usecols = [self.indices[c] for c in wanted]
        starts = {name: wanted.index(TRIADS[name][0]) for name in self.triads}
        last_t = -np.inf
        row, line = 0, self.skip + 1  # data rows so far; file line number of the next line
        fast = _fast_parser(self.path, self.delimiter, len(self.header), usecols)
        # Bytes, decoded a block at a time: a text stream decodes several times slower.
        with open_bytes(self.path) as stream:
            width = 0
            for _ in range(self.skip):
                width = len(stream.readline(MAX_LINE_CHARS + 1))
            # About ``rows`` lines a block, if they are as long as the header; bounded.
            chars = min(max(1, rows) * max(64, width), MAX_BLOCK_CHARS)
            first = self.skip == 0  # a headerless file: its first data line may carry a BOM
            while block := _read_block(stream, chars, self.path, line):
                if first:
                    block, first = block.removeprefix(b"\xef\xbb\xbf"), False
                count = block.count(b"\n") + (not block.endswith(b"\n"))  # file lines
                parsed = fast(block, count) if fast else None
                if parsed is None:
                    data, line_at = self._read_rows(_lines(block, self.path), usecols, line)
                else:
                    data, line_at = parsed, functools.partial(operator.add, line)
                line += count
                if data.shape[0] == 0:
                    continue  # blank lines only
                values = dict(zip(wanted, data.T, strict=True))
                if "t" in values:
                    t = values["t"]
                    if self.named.ticks_per_s != 1.0:
                        t = t / self.named.ticks_per_s  # t_ms, time_us: seconds
                    back = np.flatnonzero(np.diff(np.concatenate([[last_t], t])) < 0)
                    if len(back):
                        raise FormatError(f"{self.path}: time goes back at line "
                                          f"{line_at(int(back[0]))} (t = {t[back[0]]:g} s): "
                                          "sort the log or split it.")
                    last_t = t[-1]
                elif self.rate_hz is not None:
                    t = (row + np.arange(len(data))) / self.rate_hz
                else:
                    t = (row + np.arange(len(data))).astype(float)
                # The triads were parsed in column order: slices of ``data``, not copies.
                triads = {name: data[:, start:start + 3] for name, start in starts.items()}
                temp = values.get("temp")
                if temp is not None and self.named.temperature_unit == "F":
                    temp = (temp - 32.0) / 1.8
                yield Chunk(t=t, triads=triads, temperature=temp)
                row += len(data)
        if row == 0:
            raise FormatError(f"{self.path} has a header but no data rows: record a log first.")

    def _read_rows(self, lines: list[str], usecols: list[int],
                   first_line: int) -> tuple[np.ndarray, Callable[[int], int]]:
        """Parse ``lines``: file lines from number ``first_line`` on; blank lines are skipped.

        Returns the (n, len(usecols)) values and the file line number of each parsed row.
        Every row must have the header's number of fields and finite values within
        MAX_ABS_VALUE.
        """
        fields = len(self.header)
        if self.delimiter == " ":
            lines = [" ".join(line.split()) for line in lines]
        if len(usecols) == fields:
            # Parsing whole rows, numpy itself refuses a row with more or fewer fields than
            # the first, and skips blank lines: the good path needs no check of its own.
            data = _parse_lines(lines, self.delimiter, usecols, every_column=True)
            if data is not None and data.shape == (len(lines), fields):
                _check_values(data, self.path, lambda i: first_line + i)
                return data, lambda i: first_line + i
        _refuse_long_lines(lines, first_line, self.path)
        kept = _data_lines(lines, self.delimiter, self.header, lambda i: first_line + i,
                           self.path)
        if kept is not None:
            lines = [lines[i] for i in kept]

        def line_at(index: int) -> int:
            return first_line + (index if kept is None else kept[index])

        data = _parse_lines(lines, self.delimiter, usecols, every_column=len(usecols) == fields)
        if data is None:
            index = _first_bad_line(lines, self.delimiter, usecols)
            raise _bad_line(self.path, self.delimiter, usecols, line_at(index), lines[index],
                            self.header)
        _check_values(data, self.path, line_at)
        return data, line_at


def _refuse_long_lines(lines: list[str], first_line: int, path: Path) -> None:
    """Refuse a line longer than MAX_LINE_CHARS with a FormatError naming it.

    Checked where a block fails, so the good path does not pay for it.
    """
    if lines and max(map(len, lines)) > MAX_LINE_CHARS:
        index = next(i for i, line in enumerate(lines) if len(line) > MAX_LINE_CHARS)
        raise _too_long(path, f"line {first_line + index}")


def _check_values(data: np.ndarray, path: Path, line_at: Callable[[int], int]) -> None:
    """Refuse NaN, infinite and absurd values (``line_at``: row index -> file line number)."""
    # One pass: NaN fails every comparison, inf and absurd values this one.
    if np.all(np.abs(data) <= MAX_ABS_VALUE):
        return
    finite = np.all(np.isfinite(data), axis=1)
    if not np.all(finite):
        raise FormatError(f"{path}: line {line_at(int(np.argmax(~finite)))} has a NaN or "
                          "infinite value: remove or repair such rows.")
    huge = np.any(np.abs(data) > MAX_ABS_VALUE, axis=1)
    raise FormatError(f"{path}: line {line_at(int(np.argmax(huge)))} has a value beyond "
                      f"{MAX_ABS_VALUE:g}, no sensor reading or time: repair it.")


def _bad_line(path: Path, delimiter: str, usecols: list[int], number: int, line: str,
              header: list[str] | None = None) -> FormatError:
    """Word the error for file line ``number``, which numpy cannot parse: which column, why."""
    fields = line.rstrip("\r\n").split(delimiter)
    where = f"{path}: line {number} is not numeric CSV in the expected columns ({excerpt(line)})"
    if len(fields) <= max(usecols):
        return FormatError(f"{where}: it has {len(fields)} fields, too few for the columns "
                           "used: fix or remove it.")
    for column in usecols:
        if _parse_lines([line], delimiter, [column]) is None:
            name = header[column] if header else f"{column + 1}"
            return FormatError(f"{where}: column {excerpt(name, 30)} holds "
                               f"{excerpt(fields[column])}, not a number (ASCII digits, '.', "
                               "'e', sign; no '_'): fix or remove it.")
    return FormatError(f"{where}: fix or remove it.")


def _read_block(stream: BinaryIO, size: int, path: Path, first_line: int) -> bytes:
    """Read the next whole lines of about ``size`` bytes, line breaks included; empty at the end.

    Read as one block, not line by line (several times faster), and cut at a line break, so no
    UTF-8 character is split; a line longer than MAX_LINE_CHARS is a FormatError, so memory
    stays bounded whatever the file holds.
    """
    data = stream.read(size)
    if data and not data.endswith(b"\n"):
        tail = stream.readline(MAX_LINE_CHARS + 1)
        if len(tail) > MAX_LINE_CHARS:
            where = first_line + data.count(b"\n")
            raise _too_long(path, f"a line from line {where} on")
        data += tail
    return data


def _lines(block: bytes, path: Path) -> list[str]:
    """Decode a block's lines, without their line breaks."""
    try:
        text = block.decode("utf-8")
    except UnicodeDecodeError as err:
        raise _not_utf8(path) from err
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    return lines


#: Smallest file read with pyarrow's CSV parser when pyarrow is installed: below it, importing
#: pyarrow (0.04-0.15 s, ~40 MiB) costs more than numpy's slower parse saves. Measured, fresh
#: processes: the two break even at 4-16 MB, pyarrow's is 1.4x faster at 8 MB and 1.4-2x at
#: 16 MB (bench/results/ingest.md).
FAST_MIN_BYTES = 8 << 20


def _fast_parser(path: Path, delimiter: str, fields: int, usecols: list[int]
                 ) -> Callable[[bytes, int], np.ndarray | None] | None:
    """Make pyarrow's parser of a block for a large file, when pyarrow is installed, else None.

    The parser returns the (lines, len(usecols)) values of a block of ``lines`` file lines,
    or None for any block it cannot vouch for: not ASCII, a blank line, a field count or value
    pyarrow refuses, a value :func:`_check_values` would refuse, a line longer than
    MAX_LINE_CHARS. numpy's path then reads that block, so every message (and its line
    number) is numpy's, and every value the fast path returns is the one numpy would: both
    parse decimal text to the nearest double (tests/test_io_csv.py checks it to the bit).
    """
    try:
        if path.stat().st_size < FAST_MIN_BYTES:
            return None
        import pyarrow as pa  # noqa: PLC0415 - large CSV files only
        import pyarrow.csv as pcsv  # noqa: PLC0415
    except (OSError, ImportError):
        return None
    import signal  # noqa: PLC0415 - what the fast path's signal handling needs, kept with it

    from fieldcal import interrupts  # noqa: PLC0415

    if interrupts.installed():
        # pyarrow's own handler would take SIGINT and SIGTERM while read_csv runs, and pass
        # them on from another thread, at times after read_csv has returned: then nobody sees
        # them (issue 17, 11 of 812 signals lost). The command's handler must see every one;
        # it acts once a block's parse is done (a few tens of ms).
        pa.enable_signal_handlers(False)
    names = [f"f{i}" for i in range(fields)]
    picked = [names[i] for i in usecols]
    read = functools.partial(
        pcsv.read_csv,
        read_options=pcsv.ReadOptions(column_names=names, block_size=MAX_BLOCK_CHARS * 2),
        # No quotes and no null spellings: numpy reads neither.
        parse_options=pcsv.ParseOptions(delimiter=delimiter, quote_char=False,
                                        ignore_empty_lines=False),
        convert_options=pcsv.ConvertOptions(
            column_types=dict.fromkeys(picked, pa.float64()), include_columns=picked,
            null_values=[], strings_can_be_null=False, quoted_strings_can_be_null=False))
    every_column = len(usecols) == fields

    def parse(block: bytes, lines: int) -> np.ndarray | None:
        if not block.isascii():
            return None
        # numpy's path checks line lengths when it picks columns (and on failure only when it
        # parses whole rows, which it then cannot: a line that long is no row of numbers).
        if not every_column and len(block) > MAX_LINE_CHARS and np.diff(
                np.flatnonzero(np.frombuffer(b"\n" + block, np.uint8) == 10)).max(
                    initial=0) > MAX_LINE_CHARS + 1:
            return None
        try:
            table = read(pa.py_buffer(block))
        except pa.ArrowCancelled as err:
            # A signal pyarrow took (its handlers are on outside the command): the run is
            # interrupted, the block is not unreadable.
            raise interrupts.Interrupted(err.signum or signal.SIGINT) from err
        except pa.ArrowException:
            return None
        if table.num_rows != lines:
            return None  # a blank line or a lone carriage return
        data = np.empty((lines, len(picked)))
        for index, name in enumerate(picked):
            data[:, index] = table.column(name).to_numpy()
        if not np.all(np.abs(data) <= MAX_ABS_VALUE):
            return None
        return data

    return parse


def _read_lines(stream: TextIO, path: Path, first_line: int) -> list[str]:
    """Read the rest of a small text file's lines (an intervals file).

    ``first_line`` is the file line number of the first; binary bytes or a line longer than
    MAX_LINE_CHARS are a FormatError.
    """
    try:
        lines = list(iter(functools.partial(stream.readline, MAX_LINE_CHARS + 1), ""))
    except UnicodeDecodeError as err:
        raise _not_utf8(path) from err
    _refuse_long_lines(lines, first_line, path)
    return lines


def _too_long(path: Path, where: str) -> FormatError:
    return FormatError(f"{path}: {where} is longer than {MAX_LINE_CHARS} characters, the most "
                       "fieldcal reads (binary data or missing line breaks?): fix or remove it.")


def _not_utf8(path: Path) -> FormatError:
    return FormatError(f"{path} holds bytes that are not UTF-8 text (binary data?): export the "
                       "log as CSV or remove the corrupt rows.")


def _parse_lines(lines: list[str], delimiter: str, usecols: list[int], *,
                 every_column: bool = False) -> np.ndarray | None:
    """Parse the lines with numpy; None when it refuses them.

    ``every_column``: the lines have exactly ``len(usecols)`` fields, all of them used, so
    numpy may parse whole rows (a third faster than picking columns) and the columns are put
    in ``usecols``' order afterwards.
    """
    if not lines:
        return np.empty((0, len(usecols)))
    whole = every_column and sorted(usecols) == list(range(len(usecols)))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy: "input contained no data"
            data = np.loadtxt(lines, delimiter=delimiter, usecols=None if whole else usecols,
                              ndmin=2, dtype=float, comments=None)
    except ValueError:
        return None
    if whole and data.shape[1] == len(usecols) and usecols != sorted(usecols):
        data = data[:, usecols]
    return data


def _first_bad_line(lines: list[str], delimiter: str, usecols: list[int]) -> int:
    """Index of the first line numpy refuses, in lines it refuses as a whole.

    Bisection with numpy itself, so that what counts as a number is numpy's rule (which is
    stricter than ``float``: no ``_`` separators, ASCII digits only): about two parses.
    """
    low, high = 0, len(lines)  # lines[:low] parse, lines[low:high] do not
    while high - low > 1:
        middle = (low + high) // 2
        if _parse_lines(lines[low:middle], delimiter, usecols) is None:
            high = middle
        else:
            low = middle
    return low


def _data_lines(lines: list[str], delimiter: str, header: list[str],
                line_at: Callable[[int], int], path: Path) -> list[int] | None:
    """Check that every non-blank line has the header's number of fields.

    Returns None when no line is blank, else the indices of the non-blank lines.
    """
    if set(map(str.count, lines, itertools.repeat(delimiter))) == {len(header) - 1}:
        return None
    kept = []
    for index, line in enumerate(lines):
        if not line.rstrip("\r\n"):
            continue  # numpy skips empty lines (but not lines of spaces)
        fields = line.count(delimiter) + 1
        if fields != len(header):
            raise FormatError(f"{path}: line {line_at(index)} is not numeric CSV in the "
                              f"expected columns ({excerpt(line)}): it has {fields} field(s) where "
                              f"the header has {len(header)}: fix or remove it.")
        kept.append(index)
    return kept


def _names(names: list[str]) -> str:
    """Quote header names for a message: the first twelve, each cut to 30 characters.

    Their control characters are escaped, and a 60 000-character name must not make a 60 KB
    message.
    """
    return shown_names(names)


def open_log(path: Path, *, columns: dict[str, str] | None = None,
             rate_hz: float | None = None, headerless: str | None = None) -> CsvLog:
    """Open a sample file and map its header (no data is read yet).

    Parameters
    ----------
    path : Path
    columns : dict, optional
        Canonical name -> header name, for layouts fieldcal does not recognise
        (``{"ax": "acc_x"}``); the spellings of :mod:`fieldcal.io.columns` need none.
    rate_hz : float, optional
        Sample rate for a log without a ``t`` column, at least MIN_RATE_HZ.
    headerless : str, optional
        The triad (``"mag"``) a file of one sensor holds: the three numeric columns of a file
        without a header (Magneto's input), the last three of four (``t x y z``, imu_tk's
        layout), or the columns a header names only ``x, y, z``. Default for the last two:
        ``"accel"``.
    """
    if headerless is not None and headerless not in TRIADS:
        raise InputError(f"Unknown triad {headerless!r}: give one of {', '.join(TRIADS)}.")
    return open_lines(_first_lines(path), path, columns=columns, rate_hz=rate_hz,
                      headerless=headerless)


def open_lines(lines: list[str], path: Path, *, columns: dict[str, str] | None = None,
               rate_hz: float | None = None, headerless: str | None = None) -> CsvLog:
    """Map the header among first lines read already (a stream's), as :func:`open_log`."""
    columns = dict(columns or {})
    bare = headerless or "accel"
    found = _find_header(lines, columns, bare)
    notes: list[str] = []
    numeric = None
    if found is None:
        delimiter, header, skip = _headerless(path, lines, headerless)
        hint = (f" (another triad: {option('sensors')} gyro or mag)"
                if len(header) == 4 and headerless is None else "")
        notes.append(f"no header: the {len(header)} columns read as {', '.join(header)}{hint}")
        if skip:
            notes.append(f"skipped {skip} comment line{'s' if skip > 1 else ''} before the data")
    else:
        delimiter, header, skip = found
        if skip > 1:
            notes.append(f"skipped {skip - 1} preamble line{'s' if skip > 2 else ''} before "
                         "the header")
        numeric = _numeric_fields(lines, skip, delimiter, len(header))
    twice = sorted(name for name, count in Counter(header).items() if name and count > 1)
    if twice:
        raise FormatError(f"{path}: the header names the column {_names(twice[:1])} more than "
                          "once: rename the columns so that each name is unique.")
    named = map_columns(header, columns, source=str(path), bare=bare, numeric=numeric)
    if named.bare and headerless is None and "t" not in named.found:
        # As three columns without a header: without time, nothing tells the sensor.
        raise FormatError(f"{path}: its columns {', '.join(map(shown, named.bare))} could be any "
                          f"sensor; name it with {option('sensors')} mag (or accel), or name "
                          "them mx,my,mz.")
    if named.bare and found is not None:
        notes.append(f"the columns {', '.join(map(shown, named.bare))} read as the {bare}"
                     + ("" if headerless else f" (another triad: {option('sensors')} gyro or "
                        "mag)"))
    notes += named.notes
    indices = {canonical: header.index(name) for canonical, name in named.found.items()}
    indices |= {"temp": header.index(named.temperature)} if named.temperature else {}
    if rate_hz is not None:
        check_rate(rate_hz)
        if "t" in indices:
            raise InputError(f"{path} has a time column {shown(header[indices['t']])}: "
                             f"{option('rate')} is only for logs without one.")
    elif "t" not in indices and found is not None:
        rate_hz = _preamble_rate(lines[:skip - 1], notes, path)
    log = CsvLog(path=path, delimiter=delimiter, header=header, indices=indices,
                 rate_hz=rate_hz, skip=skip, notes=tuple(notes), named=named)
    if not log.triads:
        hint = triad_hint(triad_like([name for name in header
                                      if name not in named.found.values()]), bare)
        raise FormatError(f"{path} has no complete sensor triad (ax,ay,az / gx,gy,gz / mx,my,mz); "
                          f"its header is: {_names(header)}. Rename the columns or map "
                          f"them with {option('columns')} {TRIADS[bare][0]}=NAME,...{hint}")
    return log


def _first_lines(path: Path) -> list[str]:
    """Up to PREAMBLE_LINES first lines of the file, checked to be text."""
    lines: list[str] = []
    try:
        with open_text(path) as stream:
            for _ in range(PREAMBLE_LINES):
                line = stream.readline(MAX_LINE_CHARS + 1)
                if not line:
                    break
                if len(line) > MAX_LINE_CHARS:
                    where = f"line {len(lines) + 1}" if lines else "its first line"
                    raise FormatError(
                        f"{path}: {where} is longer than {MAX_LINE_CHARS} "
                        "characters, the most fieldcal reads, so it is no CSV header (binary "
                        "data or missing line breaks?): export the log as CSV.")
                if "\x00" in line:
                    raise FormatError(f"{path} is not a text CSV (it holds binary data).")
                lines.append(line.rstrip("\r\n"))
    except UnicodeDecodeError as err:
        raise FormatError(f"{path} is not a UTF-8 text CSV (binary data?): export the log "
                          "as CSV.") from err
    if not any(line.strip() for line in lines):
        raise FormatError(f"{path} is empty: it needs a header line and data rows.")
    return lines


def _split(line: str) -> tuple[str, list[str]]:
    """Split a line at its delimiter (comma, semicolon, tab, else spaces) into fields."""
    delimiter = max([",", ";", "\t"], key=line.count)
    if not line.count(delimiter) and len(line.split()) > 1:
        return " ", line.split()
    return delimiter, [name.strip().strip('"') for name in line.split(delimiter)]


#: The comment mark loggers write before their header: ``# t ax ay az``, MATLAB's ``% t ax``, C's
#: ``// t ax``. A ``%`` only before a space: ``%time`` is rostopic's time column (ns), no comment.
COMMENT = re.compile(r"\s*(?:#+|//+|%+(?=\s|$))")


def _uncommented(line: str) -> str:
    """Drop the comment mark (``#``, ``%``, ``//``) many loggers write before their header."""
    mark = COMMENT.match(line)
    # The space or tab after the mark is no empty first column.
    return line[mark.end():].lstrip() if mark else line


def _first_data(lines: list[str]) -> int:
    """Index of the first line that is neither blank nor a comment (0 if none is)."""
    return next((number for number, line in enumerate(lines)
                 if line.strip() and not COMMENT.match(line)), 0)


def _find_header(lines: list[str], columns: dict[str, str], bare: str
                 ) -> tuple[str, list[str], int] | None:
    """Find the header: its delimiter, its names and the line count up to it.

    The header is the first line that names a complete triad (directly, through
    ``columns``, or by a spelling of :mod:`fieldcal.io.columns`; after a ``#``, or not).
    With none, the first line that is no ``#`` comment is the header if it is not numeric
    (so the error names it); None for a file of numbers only (and comments before them).
    """
    for number, line in enumerate(lines):
        delimiter, names = _split(_uncommented(line))
        if names_a_triad(names, columns, bare=bare):
            return delimiter, names, number + 1
    first = _first_data(lines)
    delimiter, names = _split(lines[first])
    if _parse_lines([" ".join(names)], " ", list(range(len(names)))) is None:
        return delimiter, names, first + 1
    return None


#: Canonical columns of a file without a header, by its number of columns (4: imu_tk's
#: ``t x y z``, the triad named by the caller; 3: the triad alone, which must be named).
HEADERLESS = {7: ["t", *TRIADS["accel"], *TRIADS["gyro"]],
              10: ["t", *TRIADS["accel"], *TRIADS["gyro"], *TRIADS["mag"]]}


def _headerless(path: Path, lines: list[str], triad: str | None) -> tuple[str, list[str], int]:
    """Lay out a header-less file of numbers: delimiter, canonical names, comment lines first."""
    first = _first_data(lines)
    delimiter, fields = _split(lines[first])
    if len(fields) == 3 and triad is None:
        raise FormatError(f"{path} has no header line: its three numeric columns could be "
                          f"any sensor; name it with {option('sensors')} mag (or accel), or "
                          "add a header such as mx,my,mz.")
    names = {3: list(TRIADS[triad or "accel"]), 4: ["t", *TRIADS[triad or "accel"]],
             **HEADERLESS}.get(len(fields))
    if names is None:
        raise FormatError(f"{path} has no header line, and its {len(fields)} numeric columns "
                          "are no layout fieldcal reads without one (3: one triad; 4: t and one "
                          "triad, as imu_tk writes; 7: t, accel, gyro; 10: t, accel, gyro, mag):"
                          " add a header (t, ax, ay, az, gx, ..., mz).")
    return delimiter, names, first


def _numeric_fields(lines: list[str], start: int, delimiter: str, width: int
                    ) -> list[bool] | None:
    """Tell which fields of the first data row (from ``lines[start]`` on) are numbers.

    None when that row is not among ``lines`` or has another width than the header.
    """
    for line in lines[start:]:
        if line.strip():
            fields = line.split() if delimiter == " " else line.split(delimiter)
            if len(fields) != width:
                return None
            return [_is_number(text) for text in fields]
    return None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


#: A preamble line stating the sample rate: ``Fs,50``, ``# rate 100 Hz``, ``sample rate: 200``.
RATE_LINE = re.compile(rf"\s*(?:{RATE_KEY.pattern})\s*[,;:=\t ]\s*(?P<value>[-+0-9.eE]+)\s*"
                       r"(?:hz)?\s*", re.IGNORECASE)


def _preamble_rate(preamble: list[str], notes: list[str], path: Path) -> float | None:
    """Read the sample rate a preamble line states (``Fs,50``, ``# rate 100 Hz``); None: none."""
    for line in preamble:
        match = RATE_LINE.fullmatch(_uncommented(line))
        if match is None:
            continue
        try:
            rate = float(match["value"])
        except ValueError:
            continue
        if math.isfinite(rate) and rate > MAX_RATE_HZ:
            raise FormatError(f"{path}: the preamble line {excerpt(line, 30)} states "
                              f"{rate:g} Hz, beyond {MAX_RATE_HZ:g} Hz: correct it, or give "
                              f"the rate with {option('rate')}.")
        if math.isfinite(rate) and rate >= MIN_RATE_HZ:
            notes.append(f"sample rate {rate:g} Hz from the preamble line {excerpt(line, 30)}")
            return rate
    return None


def read_intervals(path: Path) -> list[tuple[float, float]]:
    """Read a CSV of static intervals: the header ``start,end``, then one interval a line.

    Returns the (start, end) pairs in seconds of the recording's time, each finite start
    before its end; any other content is a FormatError naming the line.
    """
    with open_text(path) as stream:
        try:
            header_line = stream.readline(MAX_LINE_CHARS + 1)
        except UnicodeDecodeError as err:
            raise FormatError(f"{path} is not a UTF-8 text CSV.") from err
        header = [h.strip() for h in header_line.strip().split(",")]
        if header != ["start", "end"]:
            raise FormatError(f"{path} must have the header 'start,end', got "
                              f"{excerpt(','.join(header))}.")
        lines = _read_lines(stream, path, first_line=2)
    numbers = [number for number, line in enumerate(lines, start=2) if line.strip()]
    if not numbers:
        raise FormatError(f"{path} lists no intervals.")
    lines = [lines[number - 2] for number in numbers]
    for number, line in zip(numbers, lines, strict=True):
        if line.count(",") != 1:
            raise FormatError(f"{path}: line {number} ({excerpt(line)}) has {line.count(',') + 1}"
                              " fields: each interval is two numbers, start,end in seconds.")
    data = _parse_lines(lines, ",", [0, 1])
    if data is None:
        index = _first_bad_line(lines, ",", [0, 1])
        raise _bad_line(path, ",", [0, 1], numbers[index], lines[index], header)
    wrong = ~np.isfinite(data).all(axis=1) | (data[:, 1] <= data[:, 0])
    if np.any(wrong):
        raise FormatError(f"{path}: line {numbers[int(np.argmax(wrong))]}: every interval needs "
                          "finite start < end, in seconds.")
    return [(float(a), float(b)) for a, b in data]


def read(path: Path, *, columns: dict[str, str] | None = None, rate_hz: float | None = None,
         units: dict[str, str] | None = None, headerless: str | None = None) -> Recording:
    """Read a sample file: the canonical CSV, or one whose ``columns`` are mapped.

    Parameters
    ----------
    path, columns, rate_hz, headerless
        As for :func:`open_log`.
    units : dict, optional
        Triad -> raw unit (``{"accel": "g"}``); ``auto`` or absent: the unit the column names
        state (``gx_dps``), else the reader's guess.

    Returns
    -------
    Recording
        Time in seconds (untimed without a ``t`` column or ``rate_hz``) and the triads the
        header names, each shape (N, 3) in raw units and the sensor's frame, re-read from
        the file chunk by chunk.

    Raises
    ------
    InputError
        The file cannot be read, or an option is out of range.
    FormatError
        The header names no triad, or a line is not a row of its layout.
    """
    return _recording(open_log(path, columns=columns, rate_hz=rate_hz, headerless=headerless),
                      units)


def read_as(path: Path, triad: str, *, columns: dict[str, str] | None = None,
            rate_hz: float | None = None, units: dict[str, str] | None = None) -> Recording:
    """Read the ``triad`` of a file of one sensor, such as each of imu_tk's files.

    imu_tk's files (``acc.mat``, ``gyro.mat``) are plain text whatever their extension.

    The file may have no header: three numeric columns ``x y z`` (untimed unless
    ``rate_hz``), or four, ``t x y z`` with ``t`` in seconds (imu_tk's layout); columns
    separated by spaces, tabs, commas or semicolons. Or a header naming the triad in any
    spelling :mod:`fieldcal.io.columns` knows (``t,gx,gy,gz``, ``time,GyrX,GyrY,GyrZ``), or
    only ``x, y, z`` (``t,x,y,z``). Other triads of the file are not read.

    Parameters
    ----------
    path : Path
        The file.
    triad : {"accel", "gyro", "mag"}
        The sensor the file holds.
    columns, rate_hz, units
        As for :func:`read`.

    Returns
    -------
    Recording
        Time in seconds (or untimed) and ``triad`` alone, shape (N, 3) in raw units.

    Raises
    ------
    FormatError
        The file holds no ``triad`` (or is unreadable, as for :func:`read`).
    """
    log = open_log(path, columns=columns, rate_hz=rate_hz, headerless=triad)
    if triad not in log.triads:
        raise FormatError(f"{path} holds no {triad} (it holds {', '.join(log.triads)}): give "
                          f"the {triad}'s file, or name its columns {', '.join(TRIADS[triad])}.")
    kept = {name: index for name, index in log.indices.items()
            if name in ("t", "temp") or name in TRIADS[triad]}
    return _recording(replace(log, indices=kept), units)


def _recording(log: CsvLog, units: dict[str, str] | None) -> Recording:
    """Make the Recording of an opened log, each triad's unit the given one, else its names'."""
    time = "column" if "t" in log.indices else "rate" if log.rate_hz is not None else "index"
    given = {name: unit for name, unit in (units or {}).items()
             if unit != "auto" and name in log.triads}
    named = {name: unit for name, unit in log.named.raw_units.items() if name in log.triads}
    notes = log.notes + tuple(unit_notes(log.named, given))
    return Recording(source=str(log.path), triads=tuple(log.triads), time=time,
                     rate_hz=log.rate_hz, notes=notes, units={**named, **given},
                     temperature=None if "temp" not in log.indices else
                     "assumed" if log.named.temperature_unit == "auto" else "stated",
                     _read=lambda rows: log.chunks(rows))
