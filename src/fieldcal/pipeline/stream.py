"""Shared steps of every sensor: a recording streamed into blocks, and its static poses.

:func:`reduce` streams a :class:`~fieldcal.recording.Recording` into blocks (keeping the
samples around a gyro log's motions as it goes) and :func:`detect` finds its static poses.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fieldcal import static, stats, wording
from fieldcal.errors import FieldcalWarning, InputError, InsufficientDataError, option
from fieldcal.recording import MIN_RATE_HZ, Chunk, Recording

#: Triads static detection works on, by preference: at rest each reads a fixed vector.
DETECTED_ON = ("accel", "mag")

#: Smallest typical accelerometer norm fieldcal computes with (squares stay normal floats).
SMALLEST_READING = 1e-100

#: Time steps this much shorter (median) than the mean step are bursts of shared stamps.
BURST_RATIO = 0.5


class Reduced(NamedTuple):
    """A recording reduced to blocks for detection (``static.Blocks``), with its rate."""

    blocks: static.Blocks
    rate_hz: float | None  #: samples per second; None for an untimed recording
    source: str  #: where the samples came from (a file name), for messages
    gyro_units: str = "auto"  #: raw unit of the gyro columns, as stated ('auto' when not)
    primary: str = "accel"  #: the triad whose statistics the blocks keep (``Blocks.mean``)
    #: The stamps come in bursts: a sample's time is ``index / rate_hz`` from the first.
    uniform_time: bool = False
    #: The samples around the log's motions, kept as it streamed (a gyro log): the gyro's
    #: pass reads them instead of the log when they cover its motion windows.
    kept: KeptSamples | None = None
    #: The recording's temperature (``Recording.temperature``: None, stated or assumed °C).
    temperature: str | None = None
    #: The magnetometer's rows, kept as it streamed (``keep_mag``): its pass reads them
    #: instead of the log.
    mag: MagRows | None = None

    @property
    def timed(self) -> bool:
        """The samples have times (a time column or a given rate)."""
        return self.rate_hz is not None


def reduce(recording: Recording, settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
           *, per_sample: bool = False, keep_motions: bool = True,
           slow_ok: bool = False, keep_mag: bool = False) -> Reduced:
    """Stream a recording into blocks, the rate from its first RATE_ROWS time stamps.

    The detector's triad (``Reduced.primary``) is the accelerometer, or without one the
    magnetometer: at rest both read a fixed vector. Every other triad gets its block means.

    Parameters
    ----------
    recording : Recording
        The samples, read chunk by chunk (once, or twice for a gyro log whose motions were
        not all kept).
    settings : static.DetectorSettings
        The detector's window sets the block length (``static.block_length``).
    per_sample : bool
        Make every block one sample (a point set: every row an observation).
    keep_motions : bool
        Keep the samples around a timed accel+gyro log's motions (``Reduced.kept``) for
        :func:`~fieldcal.pipeline.gyro.analyse_gyro`: pass False when the gyro is not
        calibrated.
    slow_ok : bool
        Accept stamps slower than static detection needs (the caller then detects nothing at
        that rate: the magnetometer's fit needs no rests).
    keep_mag : bool
        Keep the magnetometer's rows (``Reduced.mag``, thinned to MAG_KEEP_ROWS) and its
        per-block spread, for :func:`~fieldcal.pipeline.mag.analyse_mag`: its holds are known
        only once the whole log is detected, and then it needs no second read.

    Returns
    -------
    Reduced
        The blocks, in the recording's raw units, with the rate in Hz (None without time).

    Raises
    ------
    InputError
        A log of a gyroscope only, without samples, with a constant or vanishing triad, with
        time stamps too slow for detection, or too long to keep row by row.
    """
    primary = next((name for name in DETECTED_ON if name in recording.triads), None)
    if primary is None:
        raise InputError(f"{recording.source} holds only a gyroscope: telling rest from motion "
                         "needs an accelerometer (ax, ay, az) or a magnetometer (mx, my, mz).")
    chunks = iter(recording.chunks())
    head = _head(chunks)
    if not head:
        raise InputError(f"{recording.source} has no samples.")
    rate, bursty = recording.rate_hz, False
    if recording.time == "column":
        stamps = np.concatenate([chunk.t for chunk in head])[:RATE_ROWS]
        rate, bursty = _rate_from_stamps(stamps, recording.source, recording.clock_known,
                                         slow_ok=slow_ok)
    keep_mag = keep_mag and "mag" in recording.triads
    # The magnetometer's spread per block, for its holds' noise, whether its rows are kept here
    # or read again (mag_rows).
    accumulator = static.BlockAccumulator(1 if per_sample else static.block_length(rate, settings),
                                          spread=("mag",) if "mag" in recording.triads else ())
    mag_keeper = _MagKeeper(accumulator.length) if keep_mag else None
    keeper = None
    if (keep_motions and rate is not None and not per_sample
            and {"accel", "gyro"} <= set(recording.triads)):
        margin_s = settings.window_s / 2 + settings.settle_s + KEEP_MARGIN_S
        keeper = _SampleKeeper(accumulator.length, math.ceil(margin_s * rate / accumulator.length),
                               rate_hz=rate if bursty else None)
    row_by_row = rate is None or per_sample
    for chunk in itertools.chain(head, chunks):
        # Raw gyro: the detector recognises its unit and gates on it.
        others = {name: values for name, values in chunk.triads.items() if name != primary}
        if chunk.temperature is not None:
            others[static.TEMPERATURE] = chunk.temperature[:, None]  # its block means, as a triad's
        accumulator.feed(chunk.t, chunk.triads[primary], others)
        if keeper is not None:
            keeper.feed(chunk)
        if mag_keeper is not None:
            mag_keeper.feed(chunk)
        if row_by_row and accumulator.sample_count > ROW_BY_ROW_MAX:
            raise InputError(_too_many_rows(recording.source, per_sample))
    blocks = accumulator.finish()
    _check_signal(blocks, recording.source, primary)
    return Reduced(blocks=blocks, rate_hz=rate, source=recording.source,
                   gyro_units=recording.units.get("gyro", "auto"), primary=primary,
                   uniform_time=bursty, kept=None if keeper is None else keeper.finish(),
                   temperature=recording.temperature,
                   mag=None if mag_keeper is None else mag_keeper.finish())


#: Time stamps the rate is estimated from: the first this many of the log, however its reader
#: splits it into chunks (the first chunk's were 27,455 rows of a CSV and 50,000 of the same
#: log's Parquet, 1e-13 apart in rate, enough to flip a count of blocks: issue 20).
RATE_ROWS = 50_000


def _head(chunks: Iterator[Chunk]) -> list[Chunk]:
    """Read chunks until they hold RATE_ROWS samples, or the log ends."""
    head: list[Chunk] = []
    rows = 0
    while rows < RATE_ROWS and (chunk := next(chunks, None)) is not None:
        head.append(chunk)
        rows += len(chunk.t)
    return head


#: Most rows of a log read row by row (without time, or a point set): each is kept, some
#: 250 bytes with a gyro's means and the detector's work arrays, so a million took 350 MB in
#: all and half a million stay near 200 MB (bench/memory.py); a timed log streams in blocks.
ROW_BY_ROW_MAX = 500_000


def _too_many_rows(source: str, point_set: bool) -> str:
    """Why a log read row by row is refused for its length, and what to do."""
    if point_set:
        return (f"{source}: a point set of more than {ROW_BY_ROW_MAX:,} rows, each of which "
                "would be kept: keep every k-th row (neighbouring rows of a slow turn are "
                "nearly the same sample), or calibrate its held poses without "
                f"{option('points')}.")
    return (f"{source} has no time and more than {ROW_BY_ROW_MAX:,} rows, each of which "
            f"would be kept: give its sample rate with {option('rate')} (a timed log is read "
            "in blocks, in bounded memory), or split it.")


#: Seconds kept on each side of a moving block beyond the detector's half window and settling
#: time (a still span starts no nearer a motion), so that a motion window is kept whole.
KEEP_MARGIN_S = 0.25
#: A block moves when the range of its accelerometer or gyro readings exceeds this many times
#: the median block's (the holds': they fill most of a calibration log).
KEEP_RANGE_RATIO = 4.0
#: Rows read before the still blocks among them are dropped, and the most rows kept around the
#: motions (7 float64 columns: 224 MB); a log that moves more is read again for its motions.
#: 400 turns of 2 s at 1 kHz keep 1.04 million rows: at a million, such a 10^7-row log was
#: read twice (a second parse of its 1.9 GB CSV, a sixth of its calibration's time).
KEEP_PRUNE_ROWS, KEEP_MAX_ROWS = 100_000, 4_000_000


@dataclass(eq=False)
class KeptSamples:
    """The samples a streamed gyro log kept around its motions, for the gyro's pass.

    Not frozen: the pass takes the pieces as it goes (:meth:`take`), so that they are freed
    while the motions are cut from them.
    """

    #: Stretches of consecutive rows kept: (n,) time (s), (n, 3) raw gyro, (n, 3) raw accelerometer.
    pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
    dropped: np.ndarray  #: (D, 2) first and last time of each stretch of rows not kept
    complete: bool  #: False when the motions outgrew KEEP_MAX_ROWS: nothing was kept
    taken: bool = False  #: the pieces were taken: a later pass reads the log

    def cover(self, windows: list[tuple[float, float]]) -> bool:
        """Tell whether every row of every window (start, end time, s) is kept, and still here."""
        if not self.complete or self.taken:
            return False
        return not any(np.any((self.dropped[:, 0] <= end) & (self.dropped[:, 1] >= start))
                       for start, end in windows)

    def take(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Hand out the pieces in order, letting each go as it is handed out."""
        self.taken = True
        self.pieces.reverse()
        while self.pieces:
            yield self.pieces.pop()


class _SampleKeeper:
    """Keep the rows of a streamed log near blocks that move, drop the holds' rows.

    Blocks are the accumulator's (``length`` rows from row 0). A block moves when its
    accelerometer or gyro range is over KEEP_RANGE_RATIO times the median so far; a block is
    kept when one within ``margin`` blocks moves. Which blocks moved is only a guess at the
    detector's verdict: :meth:`KeptSamples.cover` checks the guess against the motion windows.
    ``rate_hz`` (bursty stamps) times the rows as ``index / rate`` from the first stamp, as the
    gyro's pass does.
    """

    def __init__(self, length: int, margin: int, *, rate_hz: float | None) -> None:
        self.length, self.margin, self.rate_hz = length, margin, rate_hz
        self._pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._pending_rows = 0
        self._first_block = 0  # index of the first pending block (rows are whole blocks)
        self._moving: list[np.ndarray] = []  # per block, from block 0
        self._ranges: list[np.ndarray] = []  # (B, 2) accel and gyro range per block
        self._kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._kept_rows = 0
        self._dropped: list[tuple[float, float]] = []
        self._first_t: float | None = None
        self._row = 0
        self._complete = True

    def feed(self, chunk: Chunk) -> None:
        t = chunk.t
        if not len(t) or not self._complete:
            return
        if self._first_t is None:
            self._first_t = float(t[0])
        if self.rate_hz is not None:
            t = self._first_t + (self._row + np.arange(len(t))) / self.rate_hz
        gyro_raw, acc = chunk.triads["gyro"], chunk.triads["accel"]
        # Pruned after every KEEP_PRUNE_ROWS rows of the log, not at chunk ends: the blocks
        # it ranges, and so those it keeps, are the same however the log was split.
        start = 0
        while start < len(t) and self._complete:
            stop = min(len(t), start + KEEP_PRUNE_ROWS - self._row % KEEP_PRUNE_ROWS)
            self._pending.append((t[start:stop], gyro_raw[start:stop], acc[start:stop]))
            self._pending_rows += stop - start
            self._row += stop - start
            start = stop
            if self._row % KEEP_PRUNE_ROWS == 0:
                self._prune(final=False)

    def _prune(self, *, final: bool) -> None:
        t, gyro_raw, acc = (np.concatenate([p[i] for p in self._pending]) for i in range(3))
        length = self.length
        whole = len(t) if final else (len(t) // length) * length
        # Range per block: (B, L, 3) reductions of the whole blocks, then the short last one.
        edges = np.arange(0, whole, length)
        ranges = np.column_stack([(np.maximum.reduceat(v[:whole], edges, axis=0)
                                   - np.minimum.reduceat(v[:whole], edges, axis=0)).max(axis=1)
                                  for v in (acc, gyro_raw)]) if whole else np.empty((0, 2))
        self._ranges.append(ranges)
        floor = stats.median(np.concatenate(self._ranges), axis=0)
        self._moving.append(np.any(ranges > KEEP_RANGE_RATIO * floor, axis=1))
        moving = np.concatenate(self._moving)
        # A block is decided once the blocks within the margin after it are known.
        first = self._first_block
        decided = len(moving) if final else max(first, len(moving) - self.margin)
        spread = np.convolve(moving.astype(np.int64), np.ones(2 * self.margin + 1, np.int64),
                             mode="same")[first:decided] > 0
        edges_kept = np.diff(np.concatenate([[0], spread.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges_kept == 1), np.flatnonzero(edges_kept == -1)
        for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
            lo, hi = a * length, min(b * length, len(t))
            self._kept.append((t[lo:hi].copy(), gyro_raw[lo:hi].copy(), acc[lo:hi].copy()))
            self._kept_rows += hi - lo
        gaps = np.concatenate([[0], stops]), np.concatenate([starts, [len(spread)]])
        for a, b in zip(*(g.tolist() for g in gaps), strict=True):
            lo, hi = a * length, min(b * length, len(t))
            if hi > lo:
                self._dropped.append((float(t[lo:hi].min()), float(t[lo:hi].max())))
        rest = (decided - first) * length
        self._pending = [(t[rest:].copy(), gyro_raw[rest:].copy(), acc[rest:].copy())]
        self._pending_rows = len(t) - rest
        self._first_block = decided
        # The undecided blocks are ranged again with the next rows.
        self._ranges[-1] = ranges[:decided - first]
        self._moving[-1] = self._moving[-1][:decided - first]
        if self._kept_rows > KEEP_MAX_ROWS:
            self._complete = False
            self._pending, self._kept = [], []

    def finish(self) -> KeptSamples:
        if self._complete and self._pending_rows and not self._ranges:
            # A log shorter than KEEP_PRUNE_ROWS is kept whole: its rows are held already, and
            # a window over a hold the detector rejects (a knock) then needs no second read.
            t, gyro_raw, acc = (np.concatenate([p[i] for p in self._pending]) for i in range(3))
            self._kept, self._pending = [(t, gyro_raw, acc)], []
        elif self._complete and self._pending_rows:
            self._prune(final=True)
        return KeptSamples(pieces=self._kept if self._complete else [],
                           dropped=np.array(self._dropped).reshape(-1, 2),
                           complete=self._complete)


#: Most rows a streamed log keeps for the magnetometer: those whose index is a multiple of a
#: stride that doubles while more are kept. Each is its time, block, magnetometer and
#: accelerometer (8 numbers: 64 MB at most). Its holds are known
#: only once the whole log is detected: what is kept between them is thinned again then
#: (``pipeline.mag``'s MAG_MAX_SAMPLES), so a log of up to this many rows keeps the samples
#: that a second read would; a longer one keeps the share of them that falls between the
#: holds (400,000 rows left a 10^7-row log whose holds fill most of it 45,331 samples between
#: them, where a second read kept 90,263).
MAG_KEEP_ROWS = 1_000_000


@dataclass(frozen=True, eq=False)
class MagRows:
    """The rows of a log kept for the magnetometer: every ``stride``-th row, from row 0."""

    t: np.ndarray  #: (K,) time, s (the row index without time)
    block: np.ndarray  #: (K,) the block each row is in (row index // block length)
    mag: np.ndarray  #: (K, 3) raw magnetometer
    accel: np.ndarray | None  #: (K, 3) raw accelerometer at the same rows; None without one
    stride: int  #: a power of two


class _MagKeeper:
    """Keep every ``stride``-th row of a streamed log; the stride doubles past MAG_KEEP_ROWS.

    Rows are numbered from the log's first, so the same rows are kept however it was split.
    """

    def __init__(self, length: int) -> None:
        self.length = length
        self.stride = 1
        self._row = 0
        self._parts: list[list[np.ndarray]] = [[], [], [], []]  # t, block, mag, accel

    def feed(self, chunk: Chunk) -> None:
        rows = self._row + np.arange(len(chunk.t))
        keep = np.flatnonzero(rows % self.stride == 0)
        self._row += len(chunk.t)
        pieces = [chunk.t[keep], rows[keep] // self.length, chunk.triads["mag"][keep]]
        if "accel" in chunk.triads:
            pieces.append(chunk.triads["accel"][keep])
        for part, piece in zip(self._parts, pieces, strict=False):
            part.append(piece)
        while sum(map(len, self._parts[0])) > MAG_KEEP_ROWS:
            self.stride *= 2
            self._parts = [[np.concatenate(part)[::2]] if part else [] for part in self._parts]

    def finish(self) -> MagRows:
        t, block, mag, accel = (np.concatenate(part) if part else None for part in self._parts)
        assert t is not None and block is not None and mag is not None
        return MagRows(t=t, block=block, mag=mag.reshape(-1, 3), accel=accel,
                       stride=self.stride)


def mag_rows(recording: Recording, length: int) -> MagRows:
    """Read the magnetometer's rows as :func:`reduce` keeps them, in one pass over the log.

    For a recording not reduced with ``keep_mag``; ``length`` is its blocks' length.

    Parameters
    ----------
    recording : Recording
        With a magnetometer.
    length : int
        Samples per block of the recording's reduction (1 without one).

    Returns
    -------
    MagRows
    """
    keeper = _MagKeeper(length)
    for chunk in recording.chunks():
        keeper.feed(chunk)
    return keeper.finish()


def blocks_within(blocks: static.Blocks, spans: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Find the blocks that start and end within one of the spans [start, end] (s).

    The readers refuse time that goes back, so each span's blocks are consecutive, found by
    bisection: a mask over every block for every pose grew with poses x log length (10 GB
    for 10,000 poses).

    Parameters
    ----------
    blocks : static.Blocks
        A reduction's blocks.
    spans : tuple of (float, float)
        A pose's still spans (``static.Pose.spans``).

    Returns
    -------
    numpy.ndarray of int
        The blocks' indices, sorted, each once.
    """
    ranges = [np.arange(np.searchsorted(blocks.t_start, a, "left"),
                        np.searchsorted(blocks.t_end, b, "right")) for a, b in spans]
    if not ranges:
        return np.empty(0, dtype=int)
    # Sorted and deduplicated as np.unique would, which imports numpy.ma (12 ms of start-up).
    found = np.sort(np.concatenate(ranges))
    unique: np.ndarray = found[np.concatenate([[True], found[1:] != found[:-1]])]
    return unique


def _rate_from_stamps(t: np.ndarray, name: str, clock_known: bool = False, *,
                      slow_ok: bool = False) -> tuple[float, bool]:
    """Sample rate from time stamps (Hz), robust to gaps and to bursts of shared stamps.

    USB and BLE loggers stamp samples in bursts: several share one stamp, then a jump. The
    median step then measures the spacing within a burst, not the rate; the mean step over
    the stretch (gaps of more than ten times the typical jump left out) does.
    """
    dt = np.diff(t)
    if len(dt) == 0:
        raise InputError(f"{name} has a single sample: record a log.")
    median = float(stats.median(dt))
    positive = dt[dt > 0]
    if not len(positive):
        raise InputError(f"{name}: every time stamp of the first {len(t)} samples is "
                         f"{t[0]:g}: the t column does not advance (a constant or a wrong "
                         "column?).")
    typical = float(stats.quantile(positive, 0.9)) if len(positive) else 0.0
    kept = dt[dt <= 10 * typical] if typical > 0 else dt
    mean = float(kept.sum()) / len(kept) if len(kept) and kept.sum() > 0 else math.inf
    if median < BURST_RATIO * mean:
        rate = 1.0 / mean
        shared = float(np.mean(dt <= BURST_RATIO * mean))
        warnings.warn(FieldcalWarning(
            f"{name}: time stamps come in bursts ({100 * shared:.0f} % of steps are under half "
            f"the mean step, as USB and BLE loggers stamp them): the rate, {rate:.4g} Hz, is "
            "taken from the span"), stacklevel=3)
    else:
        rate = 1.0 / median
    if not rate >= MIN_RATE_HZ and not slow_ok:
        if clock_known:
            raise InputError(f"{name}: a sample every {1 / rate:.3g} s ({rate:.3g} Hz), and "
                             f"static detection needs at least {MIN_RATE_HZ:g} Hz: log the sensor "
                             "faster (flight logs often thin their topics: log the raw sensor at "
                             "its full rate).")
        raise InputError(_slow_time(name, 1 / rate, float(t[0])))
    return rate, median < BURST_RATIO * mean


def _slow_time(name: str, step: float, first: float) -> str:
    """Why time steps of ``step`` are too slow for seconds, naming the likely unit."""
    # Divisors that turn the step into a plausible IMU rate; an epoch-sized first time stamp
    # (years 2001-2286 in that unit) settles the choice, else the rate nearest 100 Hz does.
    candidates = [(unit, shown, divisor) for unit, shown, divisor in
                  (("milliseconds", "1000", 1e3), ("microseconds", "1e6", 1e6),
                   ("nanoseconds", "1e9", 1e9)) if MIN_RATE_HZ <= divisor / step <= 100_000]
    epoch = [c for c in candidates if 1e9 * c[2] <= abs(first) < 1e10 * c[2]]
    candidates = epoch or sorted(candidates, key=lambda c: abs(math.log10(c[2] / step / 100)))
    if candidates and (epoch or step > 1.0):
        unit, shown, divisor = candidates[0]
        advice = f"({unit}? divide by {shown}, which gives {divisor / step:.4g} Hz)"
    elif candidates:
        # A step of a second or less is as likely a slow log in seconds as a fast one in ms.
        unit, shown, divisor = candidates[0]
        advice = (f"(if it is, record at {MIN_RATE_HZ:g} Hz or more; if it is in {unit}, "
                  f"divide by {shown}, which gives {divisor / step:.4g} Hz)")
    else:
        advice = f"(then record at {MIN_RATE_HZ:g} Hz or more)"
    return (f"{name}: time steps of {step:g} ({1 / step:.3g} Hz if seconds); the t column must "
            f"be in seconds {advice}, and static detection needs at least {MIN_RATE_HZ:g} Hz.")


def _check_signal(blocks: static.Blocks, name: str, triad: str) -> None:
    low, high = blocks.low.min(axis=0), blocks.high.max(axis=0)
    flat = np.flatnonzero(high - low <= 0)
    if len(flat):
        raise InputError(f"{name}: {triad} axis {', '.join('xyz'[k] for k in flat)} is "
                         "constant over the whole log (stuck or disconnected sensor?).")
    # A typical reading, not the largest: one spike must not make the rest look like zero.
    level = float(stats.median(np.linalg.norm(blocks.mean, axis=1)))
    if not level > SMALLEST_READING:
        raise InputError(f"{name}: the {triad} reads almost nothing (median norm "
                         f"{level:.3g}): a disconnected sensor, or values in a unit too small to "
                         "compute with; rescale them.")


def detect(reduced: Reduced, settings: static.DetectorSettings = static.DEFAULT_SETTINGS, *,
           intervals: list[tuple[float, float]] | None = None) -> static.Detection:
    """Find the static poses of a reduced recording, or take them over given intervals.

    Parameters
    ----------
    reduced : Reduced
        From :func:`reduce`.
    settings : static.DetectorSettings
        The detector's windows, thresholds and gates.
    intervals : list of (float, float), optional
        Static poses given as [start, end] times (s, or sample indices without time); None
        detects them.

    Returns
    -------
    static.Detection
        The poses in time order (accelerometer raw units), and the intervals not used.

    Raises
    ------
    InsufficientDataError
        No static pose was found (the message says why: too short, moving, or the gyro gate).
    InputError
        An untimed log that looks continuous: without its time no pose is right.
    """
    blocks = reduced.blocks
    if intervals is None and not reduced.timed:
        # Untimed rows are split into poses at jumps; a recording whose motions turn the
        # reading over many rows has no jumps to split at: without its time, no pose is right.
        moves = static.motion_stretches(blocks.mean, float(np.sqrt(np.sum(blocks.quantum**2))))
        if moves >= 2:
            raise InputError(f"{reduced.source} has no time column and looks like a continuous "
                             f"recording ({moves} stretches of motion over many rows, where held "
                             "poses change in one jump): give its sample rate in Hz with "
                             f"{option('rate')}, or its time column with {option('columns')} "
                             "t=NAME.")
    if intervals is None:
        detection = static.detect(blocks, timed=reduced.timed, rate_hz=reduced.rate_hz,
                                  settings=settings, gyro_units=reduced.gyro_units)
    else:
        poses = static.poses_from_intervals(blocks, intervals, rate_hz=reduced.rate_hz,
                                            settings=settings)
        detection = static.Detection(poses=poses, rejected=[], threshold=math.nan,
                                     noise_reference=math.nan, timed=reduced.timed,
                                     rate_hz=reduced.rate_hz, sample_count=int(blocks.n.sum()))
    if not detection.poses:
        shortest = (f"{settings.min_pose_s:g} s" if reduced.timed
                    else f"{settings.min_samples_untimed} samples")
        hint = ("" if reduced.timed else " A log without a t column is read as still samples "
                f"split at pose changes: map its time column with {option('columns')} t=NAME "
                f"or give {option('rate')}.")
        if detection.gyro_vetoed:
            raise InsufficientDataError(f"{reduced.source}: no static pose found: "
                                        + vetoed_note(detection) + ".")
        raise InsufficientDataError(
            f"{reduced.source}: no static pose found. Hold the device still for at least "
            f"{shortest} in each orientation (see docs/recording.md).{hint}")
    return detection


def vetoed_note(detection: static.Detection) -> str:
    """Say what the gyro gate left out, naming the option that may be wrong.

    Parameters
    ----------
    detection : static.Detection
        A detection whose gyro gate vetoed stretches (``gyro_vetoed`` > 0).

    Returns
    -------
    str
        One phrase, no final stop: the stretches, their length, and the rate the gyro read.
    """
    seconds = (f"{detection.gyro_vetoed_s:.1f} s" if detection.timed
               else f"{detection.gyro_vetoed_s:.0f} samples")
    contradicted = detection.gyro_units_recognised not in (detection.gyro_units, "unknown")
    if not contradicted and math.isfinite(detection.gyro_vetoed_deg_s):
        # The unit is the user's, or the data's: the gyro saw the holds turn.
        how = ("as stated" if detection.gyro_units_given
               else f"as recognised ({detection.gyro_units_reason}; if the device was at rest "
               f"there, state {option('gyro_units')})")
        return (f"{wording.count(detection.gyro_vetoed, 'stretches')} ({seconds}) that the "
                f"accelerometer finds still, the gyro (in {detection.gyro_units} {how}) finds "
                f"moving: they turn a median {detection.gyro_vetoed_deg_s:.2g} °/s across "
                f"gravity about its still level, beyond the gate's "
                f"{detection.gyro_gate_deg_s:.2g} °/s: hold each pose still (rest it on "
                "something) and longer, or detect shorter holds with "
                f"{option('min_pose')} and {option('window')}")
    return (f"{wording.count(detection.gyro_vetoed, 'stretches')} ({seconds}) that the "
            f"accelerometer finds still {'was' if detection.gyro_vetoed == 1 else 'were'} "
            f"rejected by the gyro gate, with the gyro read as {detection.gyro_units} "
            f"({detection.gyro_units_reason}): if the device was at rest there, check "
            f"{option('gyro_units')}")


#: Triads fieldcal calibrates.
SENSORS = ("accel", "gyro", "mag")
