"""A stream's lines read by the CSV reader's rules, or as MotionCal's ``Raw:`` lines.

The layout is fixed by the first lines, as :func:`fieldcal.io.csv.open_log` fixes a file's
(a header naming the triads, or ``--columns``, or a header-less layout); MotionCal's serial
format (``Raw:ax,ay,az,gx,gy,gz,mx,my,mz``, integers, as the calibration sketches of Adafruit's
and PJRC's sensor libraries print it) is recognised by its prefix. Every data line is then
parsed by the reader's own row parser; a line it refuses is set aside with the reader's
message, not the stream.

What is kept is the log the session writes: the stream's header and data lines as they came,
so that ``fieldcal calibrate LOG`` reads the very values the session saw. A stream without
time (MotionCal's, a CSV without a ``t`` column or rate) gets each line's arrival time as a
first column ``t``: bursts of a USB port's buffer then share a stamp, which the reader's rate
estimate already takes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fieldcal.errors import FormatError
from fieldcal.io import csv
from fieldcal.recording import MAX_ABS_VALUE, TRIADS

#: MotionCal's line prefix of raw readings, and the prefixes of its other lines (calibrated
#: values, the calibration it sends back), which carry nothing to calibrate.
MOTIONCAL_RAW = "Raw:"
MOTIONCAL_OTHER = ("Uni:", "Cal1:", "Cal2:", "Ori:", "Ori ")
MOTIONCAL_HEADER = "t,ax,ay,az,gx,gy,gz,mx,my,mz"


@dataclass
class Parsed:
    """What a batch of lines gave."""

    log_lines: list[str] = field(default_factory=list)  #: to append to the log, in order
    t: np.ndarray = field(default_factory=lambda: np.empty(0))  #: (n,) time, s
    triads: dict[str, np.ndarray] = field(default_factory=dict)  #: name -> (n, 3) raw
    problems: list[str] = field(default_factory=list)  #: one message per line set aside
    unread: int = 0  #: lines set aside


class LineParser:
    """Turn a stream's text lines into rows, and the lines of the log that holds them.

    Parameters
    ----------
    name : str
        The stream, for messages (``serial /dev/ttyACM0``).
    columns, rate_hz, headerless
        As for :func:`fieldcal.io.csv.open_log`.
    """

    def __init__(self, name: str, *, columns: dict[str, str] | None = None,
                 rate_hz: float | None = None, headerless: str | None = None) -> None:
        self.name = name
        self.columns, self.rate_hz, self.headerless = columns, rate_hz, headerless
        self.log: csv.CsvLog | None = None
        self.motioncal = False
        self.stamped = False  #: the log's t column is the arrival time
        self.header_lines: list[str] = []  #: the log's first lines (preamble, header)
        self.triads: tuple[str, ...] = ()
        self._first: list[str] = []
        self._usecols: list[int] = []
        self._wanted: list[str] = []
        self._rows = 0
        self._last_t = -np.inf
        self._stream_header: str | None = None
        self.refusal = ""  #: why the first lines fix no layout yet (empty once they do)

    @property
    def lines_looked_at(self) -> int:
        """First lines looked at for the layout so far."""
        return len(self._first)

    @property
    def ready(self) -> bool:
        """The layout is known."""
        return self.motioncal or self.log is not None

    def feed(self, lines: list[str], arrived_s: float) -> Parsed:
        """Parse lines that arrived at ``arrived_s`` (s since the session started)."""
        out = Parsed()
        if not self.ready:
            lines = self._find_layout(lines, out)
            if not self.ready:
                return out
        if self.motioncal:
            self._motioncal(lines, arrived_s, out)
        else:
            self._csv(lines, arrived_s, out)
        return out

    def _find_layout(self, lines: list[str], out: Parsed) -> list[str]:
        """Collect the first lines until they fix a layout; return the lines after them."""
        for index, line in enumerate(lines):
            if line.startswith(MOTIONCAL_RAW):
                self.motioncal, self.stamped = True, True
                self.triads = ("accel", "gyro", "mag")
                self.header_lines = [MOTIONCAL_HEADER]
                out.log_lines.append(MOTIONCAL_HEADER)
                return lines[index:]
            if not line.strip() or line.startswith(MOTIONCAL_OTHER):
                continue
            self._first.append(line)
            if self._try_open(out):
                return lines[index + 1:]
        return []

    def _try_open(self, out: Parsed) -> bool:
        """Map the first lines as the CSV reader maps a file's, skipping any cut first lines."""
        first = self._first[-csv.PREAMBLE_LINES:]
        for start in range(len(first)):
            try:
                log = csv.open_lines(first[start:], Path(self.name), columns=self.columns,
                                     rate_hz=self.rate_hz, headerless=self.headerless)
            except FormatError as err:
                self.refusal = str(err)
                continue
            if log.skip > len(first) - start or (log.skip == 0 and len(first) - start < 2):
                continue  # the header is the last line read (or a lone first row): wait
            self._open(log, first[start:], out)
            return True
        return False

    def _open(self, log: csv.CsvLog, first: list[str], out: Parsed) -> None:
        self.log, self.refusal = log, ""
        self.triads = tuple(log.triads)
        self._wanted = [c for c in ("t",) if c in log.indices]
        for triad in self.triads:
            self._wanted.extend(TRIADS[triad])
        self._usecols = [log.indices[c] for c in self._wanted]
        self.stamped = "t" not in log.indices and log.rate_hz is None
        header = first[log.skip - 1] if log.skip else None
        self._stream_header = header
        if self.stamped:
            header = log.delimiter.join(["t", *log.header]) if header is not None else None
        self.header_lines = ([f"rate,{log.rate_hz!r}"] if "t" not in log.indices
                             and log.rate_hz is not None else [])
        self.header_lines += [header] if header is not None else []
        out.log_lines += self.header_lines
        self._csv(first[log.skip:], None, out)

    def _csv(self, lines: list[str], arrived_s: float | None, out: Parsed) -> None:
        log = self.log
        assert log is not None
        # A device that restarts prints its header again: no row.
        lines = [line for line in lines if line.strip() and line != self._stream_header]
        if not lines:
            return
        data, kept = self._rows_of(lines, out)
        if not len(data):
            return
        values = dict(zip(self._wanted, data.T, strict=True))
        if "t" in values:
            t = values["t"] / log.named.ticks_per_s
        elif log.rate_hz is not None:
            t = (self._rows + np.arange(len(data))) / log.rate_hz
        else:
            t = np.full(len(data), arrived_s if arrived_s is not None else 0.0)
        t, data, kept = self._forward(t, data, kept, out)
        start = len(self._wanted) - 3 * len(self.triads)
        out.t = np.concatenate([out.t, t])
        for k, triad in enumerate(self.triads):
            part = data[:, start + 3 * k:start + 3 * k + 3]
            out.triads[triad] = (np.concatenate([out.triads[triad], part])
                                 if triad in out.triads else part)
        if self.stamped:
            out.log_lines += [f"{at:.6f}{log.delimiter}{line}"
                              for at, line in zip(t, kept, strict=True)]
        else:
            out.log_lines += kept
        self._rows += len(kept)

    def _rows_of(self, lines: list[str], out: Parsed) -> tuple[np.ndarray, list[str]]:
        """Parse lines with the CSV reader's row parser; a line it refuses is set aside."""
        log = self.log
        assert log is not None
        try:
            # The reader's own parser and checks (fields, numbers, finite values).
            return log._read_rows(lines, self._usecols, self._rows + 1)[0], lines
        except FormatError:
            pass
        rows, kept = [], []
        for line in lines:
            try:
                rows.append(log._read_rows([line], self._usecols, self._rows + 1)[0])
                kept.append(line)
            except FormatError as err:
                out.problems.append(_reworded(str(err), line))
                out.unread += 1
        data = np.concatenate(rows) if rows else np.empty((0, len(self._usecols)))
        return data, kept

    def _forward(self, t: np.ndarray, data: np.ndarray, kept: list[str], out: Parsed
                 ) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Set aside rows whose time goes back (the reader refuses a log where it does)."""
        stamps = np.maximum.accumulate(np.concatenate([[self._last_t], t]))[:-1]
        ok = t >= stamps
        if not ok.all():
            for index in np.flatnonzero(~ok)[:3]:
                out.problems.append(f"a line's time goes back ({t[index]:g} s after "
                                    f"{stamps[index]:g} s): set aside ({kept[index][:60]})")
            out.unread += int((~ok).sum())
            t, data = t[ok], data[ok]
            kept = [line for line, good in zip(kept, ok, strict=True) if good]
        if len(t):
            self._last_t = float(t[-1])
        return t, data, kept

    def _motioncal(self, lines: list[str], arrived_s: float, out: Parsed) -> None:
        rows, kept = [], []
        for line in lines:
            if not line.strip() or line.startswith(MOTIONCAL_OTHER):
                continue
            values = _motioncal_values(line)
            if values is None:
                out.problems.append(f"a line is no MotionCal Raw: line of nine integers: set "
                                    f"aside ({line[:60]!r})")
                out.unread += 1
                continue
            rows.append(values)
            kept.append(line[len(MOTIONCAL_RAW):].strip())
        if not rows:
            return
        data = np.array(rows, dtype=float)
        out.t = np.concatenate([out.t, np.full(len(rows), arrived_s)])
        for k, triad in enumerate(self.triads):
            out.triads[triad] = data[:, 3 * k:3 * k + 3]
        out.log_lines += [f"{arrived_s:.6f},{line}" for line in kept]
        self._rows += len(kept)


def _motioncal_values(line: str) -> list[int] | None:
    """Read the nine integers of a ``Raw:`` line (None when it holds no nine)."""
    if not line.startswith(MOTIONCAL_RAW):
        return None
    fields = line[len(MOTIONCAL_RAW):].split(",")
    if len(fields) != 9:
        return None
    try:
        values = [int(f) for f in fields]
    except ValueError:
        return None
    return values if all(abs(v) <= MAX_ABS_VALUE for v in values) else None


def _reworded(message: str, line: str) -> str:
    """Word the reader's message about one line of a stream (which has no line numbers)."""
    text = re.sub(r"\bline \d+\b", "a line", message.split(": ", 1)[-1]).rstrip(".")
    text = text.removesuffix(": fix or remove it")
    return f"{text}: set aside" if "a line" in text else f"a line ({line[:60]!r}) {text}: set aside"
