"""From a recording to a calibration.

Shared steps, for every triad: :func:`reduce` streams a :class:`~fieldcal.recording.Recording`
into blocks and :func:`detect` finds its static poses. Then each sensor's steps (the
accelerometer's today): :func:`analyse_accel` judges the poses (units, coverage, advice: what
``inspect`` shows), :func:`fit_accel` fits them and drops outliers, and :func:`accel_result`
turns the run into the :class:`~fieldcal.calibration.AccelResult` that files and users get.
``fieldcal.api.calibrate`` runs them all.

Pure apart from reading the recording chunk by chunk; weak results are FieldcalWarnings.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fieldcal import coverage, normfit, static, stats, units, wording
from fieldcal.calibration import (
    AccelQuality,
    AccelResult,
    CoverageSummary,
    Dip,
    DroppedPose,
    ErrorSummary,
    GyroResult,
    MagCoverage,
    MagQuality,
    MagResult,
    RateTableQuality,
    RotationQuality,
)
from fieldcal.errors import (
    FieldcalWarning,
    FitError,
    InputError,
    InsufficientDataError,
    option,
)
from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import AccelModel, ModelKind
from fieldcal.normfit import NormFit
from fieldcal.recording import MIN_RATE_HZ, Chunk, Recording

if TYPE_CHECKING:
    from fieldcal import gyro, mag
    from fieldcal import points as points_

#: Triads static detection runs on, by preference: at rest each reads a fixed vector.
DETECTED_ON = ("accel", "mag")

#: Smallest typical accelerometer norm fieldcal computes with (squares stay normal floats).
SMALLEST_READING = 1e-100

#: Above this cond(H) a forced fit returns noise for some parameters and may not converge
#: (faces alone leave the angles unobserved at cond ~ 4000): --force is not suggested.
FORCE_HELPS_BELOW = 1000.0

#: Largest share of poses the robust step may drop.
MAX_DROPPED_SHARE = 0.2

#: A Birge ratio above this means the poses, not the noise, explain the residuals.
BIRGE_WARNING = 10.0

#: Time steps this much shorter (median) than the mean step are bursts of shared stamps.
BURST_RATIO = 0.5


# -- shared steps ------------------------------------------------------------------------------
class Reduced(NamedTuple):
    """A recording reduced to blocks for detection (``static.Blocks``), with its rate."""

    blocks: static.Blocks
    rate_hz: float | None  #: samples per second; None for an untimed recording
    source: str
    gyro_units: str = "auto"  #: raw unit of the gyro columns, as stated ('auto' when not)
    primary: str = "accel"  #: the triad whose statistics the blocks keep (``Blocks.mean``)
    #: The stamps come in bursts: a sample's time is ``index / rate_hz`` from the first.
    uniform_time: bool = False
    #: The samples around the log's motions, kept as it streamed (a gyro log): the gyro's
    #: pass reads them instead of the log when they cover its motion windows.
    kept: KeptSamples | None = None

    @property
    def timed(self) -> bool:
        """The samples have times (a time column or a given rate)."""
        return self.rate_hz is not None


def reduce(recording: Recording, settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
           *, per_sample: bool = False, keep_motions: bool = True,
           slow_ok: bool = False) -> Reduced:
    """Stream a recording into blocks; the rate comes from the first chunk's time stamps.

    The detector's triad (``Reduced.primary``) is the accelerometer, or without one the
    magnetometer: at rest both read a fixed vector. Every other triad gets its block means.
    ``per_sample`` makes every block one sample (a point set: every row an observation).
    ``keep_motions`` keeps the samples around a timed accel+gyro log's motions
    (``Reduced.kept``) for :func:`analyse_gyro`: pass False when the gyro is not calibrated.
    ``slow_ok`` accepts stamps slower than static detection needs (the caller then detects
    nothing at that rate: the magnetometer's fit needs no rests).
    """
    primary = next((name for name in DETECTED_ON if name in recording.triads), None)
    if primary is None:
        raise InputError(f"{recording.source} holds only a gyroscope: telling rest from motion "
                         "needs an accelerometer (ax, ay, az) or a magnetometer (mx, my, mz).")
    chunks = iter(recording.chunks())
    first = next(chunks, None)
    if first is None:
        raise InputError(f"{recording.source} has no samples.")
    rate, bursty = recording.rate_hz, False
    if recording.time == "column":
        rate, bursty = _rate_from_stamps(first.t, recording.source, recording.clock_known,
                                         slow_ok=slow_ok)
    accumulator = static.BlockAccumulator(1 if per_sample else static.block_length(rate, settings))
    keeper = None
    if (keep_motions and rate is not None and not per_sample
            and {"accel", "gyro"} <= set(recording.triads)):
        margin_s = settings.window_s / 2 + settings.settle_s + KEEP_MARGIN_S
        keeper = _SampleKeeper(accumulator.length, math.ceil(margin_s * rate / accumulator.length),
                               rate_hz=rate if bursty else None)
    row_by_row = rate is None or per_sample
    for chunk in itertools.chain([first], chunks):
        # Raw gyro: the detector recognises its unit and gates on it.
        accumulator.feed(chunk.t, chunk.triads[primary],
                         {name: values for name, values in chunk.triads.items()
                          if name != primary})
        if keeper is not None:
            keeper.feed(chunk)
        if row_by_row and accumulator.sample_count > ROW_BY_ROW_MAX:
            raise InputError(_too_many_rows(recording.source, per_sample))
    blocks = accumulator.finish()
    _check_signal(blocks, recording.source, primary)
    return Reduced(blocks=blocks, rate_hz=rate, source=recording.source,
                   gyro_units=recording.units.get("gyro", "auto"), primary=primary,
                   uniform_time=bursty, kept=None if keeper is None else keeper.finish())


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
#: motions (7 float64 columns: 56 MB); a log that moves more is read again for its motions.
KEEP_PRUNE_ROWS, KEEP_MAX_ROWS = 100_000, 1_000_000


@dataclass(eq=False)
class KeptSamples:
    """The samples a streamed gyro log kept around its motions, for the gyro's pass.

    Not frozen: the pass takes the pieces as it goes (:meth:`take`), so that they are freed
    while the motions are cut from them.
    """

    pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  #: (t, gyro, accel) runs
    dropped: np.ndarray  #: (D, 2) first and last time of each run of rows not kept
    complete: bool  #: False when the motions outgrew KEEP_MAX_ROWS: nothing was kept
    taken: bool = False  #: the pieces were taken: a later pass reads the log

    def cover(self, windows: list[tuple[float, float]]) -> bool:
        """Every row of every window (start, end time) is kept, and still here."""
        if not self.complete or self.taken:
            return False
        return not any(np.any((self.dropped[:, 0] <= end) & (self.dropped[:, 1] >= start))
                       for start, end in windows)

    def take(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The pieces in order, each let go as it is handed out."""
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
        self._row += len(t)
        self._pending.append((t, chunk.triads["gyro"], chunk.triads["accel"]))
        self._pending_rows += len(t)
        if self._pending_rows >= KEEP_PRUNE_ROWS:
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
        floor = np.median(np.concatenate(self._ranges), axis=0)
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
        if self._complete and self._pending_rows:
            self._prune(final=True)
        return KeptSamples(pieces=self._kept if self._complete else [],
                           dropped=np.array(self._dropped).reshape(-1, 2),
                           complete=self._complete)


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
    """Static poses of a reduced recording: detected, or over the given ``intervals``."""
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
                                        + _vetoed(detection) + ".")
        raise InsufficientDataError(
            f"{reduced.source}: no static pose found. Hold the device still for at least "
            f"{shortest} in each orientation (see docs/recording.md).{hint}")
    return detection


# -- the accelerometer -------------------------------------------------------------------------
class Dropped(NamedTuple):
    """A pose the robust step left out, and why."""

    pose: static.Pose
    reason: str


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelRun:
    """What one accelerometer calibration run found; ``calibration`` is None until fitted."""

    detection: static.Detection
    poses: list[static.Pose]
    coverage: coverage.Coverage
    noise_per_sample: np.ndarray  #: pooled per-axis variance, raw units²
    scale: RawScale  #: the raw unit, and what reads the norm before calibration
    gravity: float
    kind: ModelKind
    calibration: NormFit | None = None
    dropped: list[Dropped] = field(default_factory=list)
    #: Per pose: leaving it out leaves poses that cannot observe every parameter (cond(H) > 20).
    weak_folds: np.ndarray | None = None
    #: How the recording compares with docs/recording.md, one line each.
    notes: list[str] = field(default_factory=list)
    #: The gyro's unit was stated (not recognised from the data).
    gyro_units_given: bool = False
    source: str = ""  #: where the samples came from
    reduced: Reduced | None = None  #: the reduction the poses were found in

    @property
    def units(self) -> str:
        """The raw unit of the accelerometer."""
        return self.scale.units

    @property
    def before(self) -> np.ndarray | None:
        """Norm error of the used poses before calibration, m/s², when a scale is known."""
        return self.scale.norm_error(np.array([p.mean for p in self.poses]), self.gravity)


def choose_model(centre: coverage.Centre, means: np.ndarray) -> tuple[ModelKind, str]:
    """The model poses call for when none was asked for, and a note when it is not the full one.

    Faces only that hold all six faces (the six-position design) observe bias and scale on
    every axis but none of the angles between the axes: the full model is refused on them,
    bias-scale is what they determine (exactly, with six poses).
    """
    if coverage.six_faces(centre.directions(means)):
        return ModelKind.BIAS_SCALE, (
            "model bias-scale, chosen: the poses are faces only, which cannot observe the "
            "angles between the axes, so orthogonal axes are assumed; add corner poses to fit "
            "the full model")
    return ModelKind.FULL, ""


def analyse_accel(reduced: Reduced, detection: static.Detection, *, gravity: float,
                  kind: ModelKind | None = ModelKind.FULL, raw_units: str = "auto",
                  settings: static.DetectorSettings = static.DEFAULT_SETTINGS) -> AccelRun:
    """Judge the accelerometer's static poses (units, coverage, notes) without fitting.

    ``kind`` None chooses the model (:func:`choose_model`).
    """
    poses = detection.poses
    means = np.array([p.mean for p in poses])
    unused = [(r.mean, f"at {_span(r.t_start, r.t_end, detection.timed)}, not used: {r.reason}")
              for r in detection.rejected]
    centre = coverage.estimate_centre(means)
    chosen = ""
    if kind is None:
        kind, chosen = choose_model(centre, means)
    judged = coverage.assess(means, n_columns=kind.n_parameters, centre=centre, unused=unused)
    scale = _raw_scale(means, judged, raw_units, gravity)
    blocks = reduced.blocks
    _check_accel_noise(poses, blocks.quantum, settings.accel_noise)
    noise = static.pooled_noise(poses, floor=blocks.quantum**2 / 12 + settings.accel_noise**2)
    return AccelRun(detection=detection, poses=poses, coverage=judged,
                    noise_per_sample=noise, scale=scale, gravity=gravity, kind=kind,
                    notes=[*([chosen] if chosen else []), *recording_notes(detection, poses)],
                    gyro_units_given=reduced.gyro_units != "auto", source=reduced.source,
                    reduced=reduced)


#: A datasheet noise (--accel-noise) over this many times the scatter the holds show (or
#: their LSB) is in another unit, or a density: the holds cannot be that quiet.
NOISE_OVER_SCATTER = 10.0


def _check_accel_noise(poses: list[static.Pose], quantum: np.ndarray,
                       accel_noise: float) -> None:
    """Refuse an --accel-noise the holds contradict: it would floor every pose's noise far
    above what they show, and the 1σ with it (a noise of 1e6 gave bias 1σ of 7e4 m/s²)."""
    if not accel_noise > 0:
        return
    shown = np.sqrt(static.pooled_noise(poses, floor=quantum**2 / 12))
    scatter = float(max(np.max(shown), np.max(quantum)))
    if accel_noise > NOISE_OVER_SCATTER * scatter:
        raise InputError(
            f"{option('accel_noise')} {accel_noise:g} is {accel_noise / scatter:.3g}x the "
            f"scatter the holds show ({scatter:.3g} raw units per sample): give the noise per "
            "sample in the log's raw unit (not a density, nor in another unit), or leave it "
            "out.")


def _span(start: float, end: float, timed: bool) -> str:
    return f"{start:.1f}-{end:.1f} s" if timed else f"samples {start:.0f}-{end:.0f}"


class RawScale(NamedTuple):
    """The raw unit of an accelerometer and what reads its norm before calibration."""

    units: str
    raw_per_m_s2: float | None  #: when the unit is physical
    nominal_per_m_s2: float | None  #: counts: a standard sensitivity, when one fits
    nominal_zero: float  #: counts: the zero (0 or mid-scale) of that reading
    before_unavailable: str  #: why there is no "before" figure ('' when there is)

    def norm_error(self, raw: np.ndarray, gravity: float) -> np.ndarray | None:
        """|raw| read at the nominal zero and sensitivity, minus gravity, m/s², (N,); None
        without a scale."""
        per_m_s2 = self.raw_per_m_s2 if self.raw_per_m_s2 is not None else self.nominal_per_m_s2
        if per_m_s2 is None:
            return None
        return np.linalg.norm(raw - self.nominal_zero, axis=1) / per_m_s2 - gravity


def _raw_scale(means: np.ndarray, judged: coverage.Coverage, raw_units: str,
               gravity: float) -> RawScale:
    if raw_units == "auto":
        raw_units = units.guess_accel_units(float(stats.median(np.linalg.norm(means, axis=1))))
    raw_per_m_s2 = units.accel_raw_per_m_s2(raw_units)
    if raw_per_m_s2 is not None:
        _check_gravity_level(means, raw_per_m_s2, gravity, raw_units)
        return RawScale(raw_units, raw_per_m_s2, None, 0.0, "")
    nominal_per_m_s2, zero = None, 0.0
    counts_per_g, unavailable = coverage.standard_sensitivity(
        float(stats.median(judged.centre.distances(means))))
    if counts_per_g is not None:
        found, unavailable = coverage.nominal_zero(judged.centre.point, counts_per_g)
        if found is not None:
            nominal_per_m_s2, zero = counts_per_g / STANDARD_GRAVITY_M_S2, found
    return RawScale(raw_units, None, nominal_per_m_s2, zero, unavailable)


def predicted_sigma(run: AccelRun) -> np.ndarray | None:
    """1-σ of every parameter that these poses can deliver, before any fit (docs/method.md).

    The Cramér-Rao bound at a nominal model (bias at the centre of the pose means, equal
    scales from their median distance to it, orthogonal axes) for the pose directions about
    that centre (``run.coverage.centre``) and the measured noise.
    """
    if not math.isfinite(run.coverage.condition_number):
        return None  # the rank test of the pose directions: some parameter is not observed
    means = np.array([p.mean for p in run.poses])
    centre = run.coverage.centre
    radius = float(stats.median(centre.distances(means)))
    if not radius > 0:  # one pose, or all alike: no nominal scale to bound
        return None
    nominal = AccelModel(bias=centre.point, scale=np.full(3, radius / run.gravity),
                         alpha=0.0, beta=0.0, gamma=0.0)
    kind = run.kind
    # An information matrix that fails the rank test gives an infinite bound (normfit.cramer_rao).
    bound = normfit.cramer_rao(nominal, run.gravity * centre.directions(means),
                             _pose_noise(run, run.poses), run.gravity, kind)
    diagonal = np.diag(bound)
    if not np.all(np.isfinite(diagonal)) or np.any(diagonal[kind.free] <= 0):
        return None
    return np.sqrt(np.clip(diagonal, 0.0, None))


#: Hold time docs/recording.md recommends, seconds.
RECOMMENDED_HOLD_S = 5.0


def _vetoed(detection: static.Detection) -> str:
    """The gyro gate's part in what was not used, naming the option that may be wrong."""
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


def recording_notes(detection: static.Detection, poses: list[static.Pose]) -> list[str]:
    """Where the recording falls short of docs/recording.md (empty when it does not)."""
    notes = []
    given, recognised = detection.gyro_units, detection.gyro_units_recognised
    if given and recognised and recognised not in ("unknown", given):
        notes.append(f"the gyro was read as {given}, but its data look like {recognised} "
                     f"({detection.gyro_units_reason}): check {option('gyro_units')}")
    if detection.gyro_vetoed:
        notes.append(_vetoed(detection))
    if detection.timed and poses:
        held = stats.median(np.array([p.t_end - p.t_start for p in poses]))
        if held < RECOMMENDED_HOLD_S:
            notes.append(f"poses are held a median {held:.1f} s (after trimming); hold each "
                         f"{RECOMMENDED_HOLD_S:g}-20 s for smaller errors")
    if detection.too_short:
        notes.append(f"{wording.count(detection.too_short, 'still stretches')} "
                     f"{'was' if detection.too_short == 1 else 'were'} too short to use (under "
                     f"{option('min_pose')} after trimming); hold each pose longer")
    creeps = sum(r.reason.startswith("creep") for r in detection.rejected)
    if creeps:
        notes.append(f"{wording.count(creeps, 'stretches')} crept (slow tipping): support the "
                     "device rigidly while it is held")
    saturated = sum(r.reason.startswith("saturated") for r in detection.rejected)
    if saturated:
        notes.append(f"{wording.count(saturated, 'poses')} hit the sensor's range limit: use a "
                     "range of at least ±2 g")
    if len(poses) < len(coverage.CANONICAL):
        notes.append(f"{wording.count(len(poses), 'poses')}; the recommended set is the "
                     f"{len(coverage.CANONICAL)} orientations of 6 faces and 8 corners")
    return notes


def _check_gravity_level(means: np.ndarray, raw_per_m_s2: float, gravity: float,
                         raw_units: str) -> None:
    level = float(stats.median(np.linalg.norm(means, axis=1))) / raw_per_m_s2
    # Scale errors of real sensors are a few per cent; 20 % off means a wrong unit or range.
    if not 0.8 * gravity < level < 1.2 * gravity:
        raise InputError(
            f"The static poses read {level:.3g} m/s^2 in {raw_units}, far from gravity "
            f"({gravity:.5g}): wrong {option('accel_units')}, or the device was not at rest.")


def _pose_noise(run: AccelRun, poses: list[static.Pose]) -> np.ndarray:
    return static.pose_mean_variance(poses, run.noise_per_sample)


def fit_accel(run: AccelRun, *, force: bool = False, robust: bool = True) -> AccelRun:
    """Fit the run's poses; refuse insufficient coverage unless ``force``; drop outliers.

    The robust step drops, one at a time, the pose whose held-out norm error (the fit without
    it) no noise explains, while at least p + 3 poses and enough coverage remain and at most
    a fifth of the poses have gone. Weak results (marginal coverage, a large Birge ratio) are
    reported as FieldcalWarnings.
    """
    if run.coverage.verdict is coverage.Verdict.INSUFFICIENT and not force:
        rejected = run.detection.rejected
        why = (f" ({wording.count(len(rejected), 'intervals')} "
               f"{'was' if len(rejected) == 1 else 'were'} rejected, first: "
               f"{rejected[0].reason})"
               if rejected else "")
        fittable = (len(run.poses) >= normfit.minimum_poses(run.kind)
                    and run.coverage.condition_number < FORCE_HELPS_BELOW)
        remedy = (f"Record more orientations (inspect gives advice) or pass {option('force')}"
                  if fittable else "Record more orientations (inspect gives advice)")
        raise InsufficientDataError(
            "Pose coverage is insufficient: " + "; ".join(run.coverage.reasons) + why
            + ". " + remedy + ".")
    poses = list(run.poses)
    dropped: list[Dropped] = []
    n_columns = run.kind.n_parameters
    budget = int(MAX_DROPPED_SHARE * len(poses))
    while True:
        means = np.array([p.mean for p in poses])
        try:
            result = normfit.fit(means, _pose_noise(run, poses), run.gravity,
                                     kind=run.kind)
        except FitError as err:
            raise InsufficientDataError(f"The fit failed: {err}") from err
        if not robust or len(dropped) >= budget or len(poses) < run.kind.n_parameters + 3:
            break
        worst, reason = _outlier(result)
        if worst is None:
            break
        remaining = np.delete(means, worst, axis=0)
        if (not force and coverage.assess(remaining, n_columns=n_columns,
                                          centre=run.coverage.centre).verdict
                is coverage.Verdict.INSUFFICIENT):
            break  # keep the pose rather than lose the coverage
        dropped.append(Dropped(pose=poses.pop(worst), reason=reason))
    weak = (coverage.leave_one_out_conditions(means, n_columns, centre=run.coverage.centre)
            > coverage.REFUSE_ABOVE)
    if result.cross_validated is not None and weak.any():
        # Without such a pose the others cannot determine the model: no prediction.
        result = dataclasses.replace(
            result, cross_validated=np.where(weak, np.nan, result.cross_validated))
    fitted = dataclasses.replace(
        run, poses=poses, weak_folds=weak, calibration=result, dropped=dropped,
        coverage=(coverage.assess(means, n_columns=n_columns, centre=run.coverage.centre)
                  if dropped else run.coverage))
    _warn_if_weak(fitted)
    return fitted


def _warn_if_weak(run: AccelRun) -> None:
    if run.coverage.verdict is not coverage.Verdict.GOOD:
        warnings.warn(FieldcalWarning(f"pose coverage is {run.coverage.verdict.value}: "
                                      + "; ".join(run.coverage.reasons)), stacklevel=3)
    birge = run.calibration.birge_ratio if run.calibration else math.nan
    if birge > BIRGE_WARNING:
        warnings.warn(FieldcalWarning(
            f"the poses disagree {birge:.0f}x beyond their noise (Birge ratio): some were not "
            "at rest, or the sensor is not linear; check each pose with inspect"),
            stacklevel=3)


def _outlier(result: NormFit) -> tuple[int | None, str]:
    """The pose whose held-out norm error the other poses cannot explain, if any.

    Deleted residuals, not fitted ones: with few spare poses the fit bends towards a bad pose
    and hides it. The candidate is the largest |z| = |error| / predicted spread; it is an
    outlier when |z| exceeds the Bonferroni limit at 1 % times the misfit (Birge ratio, at
    least 1) of the fit without it, so unmodelled effects common to all poses (coloured noise,
    temperature) do not make every pose an outlier.
    """
    errors, variance = result.cross_validated, result.cross_validated_variance
    chi2 = result.cross_validated_chi2
    if errors is None or variance is None or chi2 is None or not np.any(np.isfinite(errors)):
        return None, ""
    z = np.where(np.isfinite(errors), errors / np.sqrt(variance), 0.0)
    worst = int(np.argmax(np.abs(z)))
    count = int(np.sum(np.isfinite(errors)))
    dof = len(errors) - 1 - result.kind.n_parameters
    misfit = math.sqrt(max(1.0, chi2[worst] / dof)) if dof > 0 else 1.0
    limit = max(3.5, stats.normal_quantile(0.005 / count))
    if abs(z[worst]) <= limit * misfit:
        return None, ""
    return worst, (f"held-out norm error {errors[worst]:+.3g} m/s^2 is "
                   f"{abs(z[worst]) / misfit:.0f}x its expected spread (disturbed: bumped, "
                   "moving or not settled)")


def coverage_summary(cov: coverage.Coverage) -> CoverageSummary:
    """The result's summary of a coverage assessment."""
    return CoverageSummary(poses=cov.poses, condition_number=cov.condition_number,
                           verdict=cov.verdict.value, octants=cov.octants,
                           advice=tuple(cov.advice), reasons=tuple(cov.reasons))


def accel_result(run: AccelRun) -> AccelResult:
    """The accelerometer result of a fitted run."""
    cal = run.calibration
    if cal is None:
        raise ValueError("The run has not been fitted (fit_accel).")
    quality = AccelQuality(
        residual=ErrorSummary.of(cal.residuals),
        cross_validated=ErrorSummary.of(cal.cross_validated),
        weak_folds=0 if run.weak_folds is None else int(run.weak_folds.sum()),
        before=ErrorSummary.of(run.before),
        coverage=coverage_summary(run.coverage),
        dropped=tuple(DroppedPose(interval=(d.pose.t_start, d.pose.t_end), reason=d.reason)
                      for d in run.dropped),
        birge_ratio=cal.birge_ratio, inflated=cal.inflated)
    return AccelResult(model=cal.model, kind=cal.kind, covariance=cal.covariance,
                       units=run.scale.units, reference_norm=run.gravity,
                       intervals=tuple(span for p in run.poses for span in p.spans),
                       intervals_unit="s" if run.detection.timed else "samples",
                       quality=quality)


# -- the accelerometer from a point set ---------------------------------------------------------
def point_set_verdict(reduced: Reduced, points: bool | None) -> points_.PointSetVerdict | None:
    """Whether to calibrate every row as an observation (a point set): None for held poses.

    ``points`` True forces it, False refuses it; None recognises untimed point sets.
    """
    if points is False or (points is None and reduced.timed):
        return None
    from fieldcal import points as points_  # noqa: PLC0415 - only untimed logs need it

    verdict = points_.looks_like_point_set(reduced.blocks.mean)
    if points:
        return verdict
    return verdict if verdict.is_point_set else None


class PointRun(NamedTuple):
    """An accelerometer calibrated from a point set; ``fit`` is None until fitted."""

    reduced: Reduced
    verdict: points_.PointSetVerdict
    coverage: coverage.Coverage
    scale: RawScale
    gravity: float
    kind: ModelKind
    fit: points_.PointCalibration | None = None

    @property
    def source(self) -> str:
        """Where the samples came from."""
        return self.reduced.source

    @property
    def samples(self) -> np.ndarray:
        """Every row, raw units, (N, 3)."""
        return self.reduced.blocks.mean

    @property
    def before(self) -> np.ndarray | None:
        """Norm error of the kept rows before calibration, m/s², when a scale is known."""
        rows = self.samples if self.fit is None else self.samples[self.fit.kept]
        return self.scale.norm_error(rows, self.gravity)


def analyse_points(reduced: Reduced, verdict: points_.PointSetVerdict, *, gravity: float,
                   kind: ModelKind = ModelKind.FULL, raw_units: str = "auto") -> PointRun:
    """Judge a point set (units, coverage of its directions) without fitting."""
    samples = reduced.blocks.mean
    judged = coverage.assess(samples, n_columns=kind.n_parameters, noun="rows")
    return PointRun(reduced=reduced, verdict=verdict, coverage=judged,
                    scale=_raw_scale(samples, judged, raw_units, gravity), gravity=gravity,
                    kind=kind)


def fit_points(run: PointRun, *, force: bool = False) -> PointRun:
    """Fit every row with equal weight, rejecting rows a knock spoiled (``points``)."""
    if run.coverage.verdict is coverage.Verdict.INSUFFICIENT and not force:
        fittable = run.coverage.condition_number < FORCE_HELPS_BELOW
        raise InsufficientDataError(
            "The point set's directions cover too little of the sphere: "
            + "; ".join(run.coverage.reasons) + ". Turn the device through more orientations"
            + (f" or pass {option('force')}." if fittable else "."))
    from fieldcal import points as points_  # noqa: PLC0415

    fit = points_.calibrate_points(run.samples, run.gravity, kind=run.kind)
    if fit.rejection_capped:
        warnings.warn(FieldcalWarning(
            f"{len(fit.rejected_rows)} rows ({100 * len(fit.rejected_rows) / len(run.samples):.0f}"
            " %) were rejected, the most allowed, and more exceed the limit: much of the "
            "recording is disturbed (motion, a motor, a steel desk)"), stacklevel=2)
    fitted = run._replace(fit=fit)
    if run.coverage.verdict is not coverage.Verdict.GOOD:
        warnings.warn(FieldcalWarning(f"coverage of the point set is "
                                      f"{run.coverage.verdict.value}: "
                                      + "; ".join(run.coverage.reasons)), stacklevel=2)
    return fitted


def point_result(run: PointRun) -> AccelResult:
    """The accelerometer result of a fitted point set."""
    from fieldcal.points import row_spans  # noqa: PLC0415 - point sets only

    fit = run.fit
    if fit is None:
        raise ValueError("The point set has not been fitted (fit_points).")
    kept = np.flatnonzero(fit.kept)
    reason = fit.rejection_reason()
    quality = AccelQuality(
        residual=ErrorSummary.of(fit.residuals[fit.kept]),
        cross_validated=ErrorSummary.of(fit.cross_validated),
        before=ErrorSummary.of(run.before),
        coverage=coverage_summary(run.coverage),
        dropped=tuple(DroppedPose(interval=(float(a), float(b)), reason=reason)
                      for a, b in row_spans(fit.rejected_rows)),
        birge_ratio=math.nan, inflated=True)
    return AccelResult(model=fit.model, kind=fit.kind, covariance=fit.covariance,
                       units=run.scale.units, reference_norm=run.gravity,
                       intervals=tuple((float(a), float(b)) for a, b in row_spans(kept)),
                       intervals_unit="samples", quality=quality)


# -- the gyroscope, from the motions between the accelerometer's poses -------------------------
class GyroRun(NamedTuple):
    """The motions of a log between its accelerometer poses, judged; ``fit`` once fitted."""

    motions: tuple[gyro.Motion, ...]
    #: On a rate table NaN until :func:`fit_gyro` (every hold reads the table's rate).
    bias: gyro.StillBias | gyro.EarthRateBias
    observability: gyro.Observability
    units: str  #: the gyro's raw unit, as given or recognised ('unknown' when neither)
    skipped: tuple[str, ...]  #: motions not used, one line each (over a gap in the stamps)
    source: str
    holds: tuple[np.ndarray, ...]  #: each pose's gyro block means, raw units
    ups: np.ndarray  #: each pose's calibrated 'up', accelerometer platform frame, (P, 3)
    latitude_deg: float | None = None  #: for the vertical Earth rate in the bias
    fit: gyro.GyroFit | None = None
    #: What the paper's rate-norm method (the Earth rate as the reference in static poses)
    #: would achieve on these poses: which method applies to this gyro.
    rate_norm: gyro.RatePrecision | None = None
    #: On a rate table: its signed rate about 'up', rad/s; the poses' means are then fitted
    #: (``table``), not the motions (none are read).
    rate_table_rad_s: float | None = None
    table: gyro.RateTableFit | None = None
    hold_samples: tuple[int, ...] = ()  #: each pose's still samples behind ``holds``
    #: The gyro model the motions chose (or the one asked for), with its reason for the summary.
    choice: gyro.ModelChoice | None = None


#: A time step this many times the typical one is a gap: a motion over it is not integrated.
GAP_STEPS = 5.0


def _blocks_within(blocks: static.Blocks, spans: tuple[tuple[float, float], ...]) -> np.ndarray:
    """Indices of the blocks that start and end within one of the spans [start, end] (s).

    The readers refuse time that goes back, so each span's blocks are one run, found by
    bisection: a mask over every block for every pose grew with poses x log length (10 GB
    for 10,000 poses).
    """
    runs = [np.arange(np.searchsorted(blocks.t_start, a, "left"),
                      np.searchsorted(blocks.t_end, b, "right")) for a, b in spans]
    return np.unique(np.concatenate(runs)) if runs else np.empty(0, dtype=int)


def analyse_gyro(recording: Recording, run: AccelRun, *, latitude_deg: float | None = None,
                 rate_table_rad_s: float | None = None) -> GyroRun:
    """The gyro's bias from the accelerometer's poses and its motions between them.

    The full-rate samples between consecutive poses only (the holds enter through their block
    means), with the calibrated accelerometer's direction at each sample for the guess-free
    start: from those :func:`reduce` kept, else from a second pass over the recording. On a
    rate table (``rate_table_rad_s``) the poses are all :func:`fit_gyro` needs: no pass.
    """
    from fieldcal import gyro  # noqa: PLC0415 - only a gyro calibration needs it

    reduced = run.reduced
    if (run.calibration is None or reduced is None or reduced.rate_hz is None
            or "gyro" not in recording.triads):
        raise InputError(f"{recording.source}: calibrating the gyro needs a gyro, time stamps "
                         "or a sample rate, and the accelerometer fitted first.")
    blocks = reduced.blocks
    gyro_means = blocks.means["gyro"]
    # Only the still spans of a pose: a knock between two spans is no part of the hold.
    still = [_blocks_within(blocks, p.spans) for p in run.poses]
    holds = [gyro_means[mask] for mask in still]
    hold_samples = tuple(int(blocks.n[mask].sum()) for mask in still)
    model = run.calibration.model
    ups = [_unit(model.apply(p.mean)) for p in run.poses]
    units = run.detection.gyro_units or "unknown"
    if rate_table_rad_s is not None:
        # Every hold reads the table's rate: the bias is the rate-norm fit's (fit_gyro).
        unknown = gyro.StillBias(bias=np.full(3, math.nan), sigma=np.full(3, math.nan),
                                 n_samples=int(sum(len(h) for h in holds)))
        return GyroRun(motions=(), bias=unknown, observability=gyro.assess([], unknown.bias),
                       units=units, skipped=(), source=recording.source, holds=tuple(holds),
                       ups=np.array(ups), latitude_deg=latitude_deg,
                       rate_table_rad_s=float(rate_table_rad_s), hold_samples=hold_samples)
    bias = gyro.still_bias([h for h in holds if len(h)])
    windows = [(a.spans[-1][1], b.spans[0][0]) for a, b in zip(run.poses, run.poses[1:],
                                                                 strict=False)]
    step = 1.0 / reduced.rate_hz
    # Each window is reduced to its motion as soon as the stream has passed it: the log is
    # never held, only the turning samples of each motion (and the window being read).
    found: list[tuple[str, gyro.Motion | str, np.ndarray]] = []
    for k, (t, raw, acc) in enumerate(_motion_windows(recording, windows, reduced)):
        name = f"motion {k + 1} ({windows[k][0]:.2f}-{windows[k][1]:.2f} s)"
        extremes = _extremes(raw)
        if len(t) < 3:
            found.append((name, "has no samples", extremes))
        elif np.max(np.diff(t)) > GAP_STEPS * step:
            found.append((name, "spans a gap in the time stamps: not integrated", extremes))
        else:
            active = _active(t, raw, bias.bias)
            # Copies: views would keep the whole window alive, its still ends too (a third
            # of the motions' memory).
            found.append((name, gyro.Motion(t_s=t[active].copy(), gyro_raw=raw[active].copy(),
                                            up_before=ups[k], up_after=ups[k + 1],
                                            accel_up=model.apply(acc[active])), extremes))
    # A range limit: the lowest (highest) reading over all motions, held by several samples.
    every = np.array([e for _, _, e in found]).reshape(-1, 3, 4)
    lowest, highest = every[:, :, 0].min(axis=0, initial=math.inf), every[:, :, 2].max(
        axis=0, initial=-math.inf)
    motions, skipped = [], []
    for name, motion, (low, low_run, high, high_run) in ((n, m, e.T) for n, m, e in found):
        clipped = [axis for axis in range(3)
                   if (low[axis] == lowest[axis] and low_run[axis] >= RAIL_SAMPLES)
                   or (high[axis] == highest[axis] and high_run[axis] >= RAIL_SAMPLES)]
        if isinstance(motion, str):
            skipped.append(f"{name} {motion}")
        elif clipped:
            skipped.append(f"{name}: gyro axis {', '.join('xyz'[a] for a in clipped)} sat on "
                           "its range limit (turn more slowly, or use a larger range)")
        else:
            motions.append(motion)
    return GyroRun(motions=tuple(motions), bias=bias,
                   observability=gyro.assess(motions, bias.bias), units=units,
                   skipped=tuple(skipped), source=recording.source, holds=tuple(holds),
                   ups=np.array(ups), latitude_deg=latitude_deg, hold_samples=hold_samples)


#: A motion starts and ends where its rate crosses this share of its peak (or six times the
#: still scatter at its ends, if more), widened by MOTION_MARGIN on each side.
MOTION_THRESHOLD = 0.01
#: Seconds kept on each side of a motion's active part, and the share of its duration.
MOTION_MARGIN_S, MOTION_MARGIN_SHARE = 0.1, 0.1


def _active(t: np.ndarray, raw: np.ndarray, bias: np.ndarray) -> slice:
    """The samples of a motion window that turn, with margins: the still samples at its ends
    add only their noise to the integrated rotation.

    The margins cover the ramps under the threshold (a smooth move gains less than 1e-4 of its
    angle there), so nothing of the rotation is cut.
    """
    rate = np.linalg.norm(raw - bias, axis=1)
    edge = max(3, len(rate) // 10)
    ends = np.concatenate([rate[:edge], rate[-edge:]])
    noise = 1.4826 * float(stats.median(np.abs(ends - stats.median(ends))))
    turning = np.flatnonzero(rate > max(MOTION_THRESHOLD * rate.max(), 6 * noise))
    if len(turning) < 2:
        return slice(0, len(t))
    start, stop = t[turning[0]], t[turning[-1]]
    margin = max(MOTION_MARGIN_S, MOTION_MARGIN_SHARE * (stop - start))
    first = int(np.searchsorted(t, start - margin, side="left"))
    last = int(np.searchsorted(t, stop + margin, side="right"))
    return slice(first, max(last, first + 2))


#: Consecutive samples at exactly the extreme reading that make an axis saturated (noise
#: does not hold one value that long at the peak of a fast turn).
RAIL_SAMPLES = 3


def _longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((stops - starts).max()) if len(starts) else 0


def _extremes(raw: np.ndarray) -> np.ndarray:
    """Per axis (3, 4): the lowest reading, its longest run, the highest, its longest run."""
    if not len(raw):
        return np.tile([math.inf, 0.0, -math.inf, 0.0], (3, 1))
    low, high = raw.min(axis=0), raw.max(axis=0)
    return np.array([[low[a], _longest_run(raw[:, a] == low[a]),
                      high[a], _longest_run(raw[:, a] == high[a])] for a in range(3)])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _motion_windows(recording: Recording, windows: list[tuple[float, float]],
                    reduced: Reduced) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Time, raw gyro and raw accel of the samples in each window, in order, each as soon as
    the streamed recording has passed its end (windows sorted and disjoint): from the samples
    :func:`reduce` kept when they cover the windows, else from a second read.

    Bursty stamps (several samples share one) are replaced by ``index / rate``: integration
    needs each sample's own time.
    """
    assert reduced.rate_hz is not None
    starts = np.array([w[0] for w in windows])
    ends = np.array([w[1] for w in windows])
    open_pieces: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    done, first_t, row = 0, math.nan, 0

    def joined(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts = open_pieces.pop(k, [])
        if not parts:
            return np.empty(0), np.empty((0, 3)), np.empty((0, 3))
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))

    # The samples kept in the first pass when they hold every window (timed already), else a
    # second read of the log.
    kept = reduced.kept is not None and reduced.kept.cover(windows)
    pieces: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]
    if reduced.kept is not None and kept:
        pieces = reduced.kept.take()
    else:
        pieces = ((c.t, c.triads["gyro"], c.triads["accel"]) for c in recording.chunks())
    for t, gyro_raw, acc in pieces:
        if not kept:
            if row == 0 and len(t):
                first_t = float(t[0])
            if reduced.uniform_time:
                t = first_t + (row + np.arange(len(t))) / reduced.rate_hz
            row += len(t)
        if not len(t):
            continue
        first = int(np.searchsorted(ends, t[0], side="left"))
        last = int(np.searchsorted(starts, t[-1], side="right"))
        for k in range(max(first, done), last):
            lo = int(np.searchsorted(t, starts[k], side="left"))
            hi = int(np.searchsorted(t, ends[k], side="right"))
            if hi > lo:
                open_pieces.setdefault(k, []).append((t[lo:hi], gyro_raw[lo:hi], acc[lo:hi]))
        while done < len(windows) and ends[done] < t[-1]:
            yield joined(done)
            done += 1
    while done < len(windows):
        yield joined(done)
        done += 1


def fit_gyro(run: GyroRun, *, force: bool = False, model: str = "auto") -> GyroRun:
    """Fit the gyro matrix to the motions; refuse motions that cannot determine it unless
    ``force`` (with at least the minimum number of motions).

    ``model``: 'auto', the one ``gyro.select`` keeps (the full nine terms unless a motion would
    decide more than one of them and a reduced model's AICc on the motions is clearly lower),
    or one of ``gyro.GYRO_MODELS`` (``fieldcal report`` refits a file's own model).
    """
    from fieldcal import gyro  # noqa: PLC0415

    if model != "auto" and model not in gyro.GYRO_MODELS:
        raise InputError(f"Unknown gyro model {model!r}: give auto or one of "
                         f"{', '.join(gyro.GYRO_MODELS)}.")
    models = gyro.GYRO_MODELS if model == "auto" else (model,)
    if run.rate_table_rad_s is not None:
        return _fit_rate_table(run, run.rate_table_rad_s, force=force)
    seen = run.observability
    if not seen.ok and (not force or len(run.motions) < gyro.MIN_MOTIONS):
        advice = f" {' '.join(seen.advice)}" if seen.advice else ""
        remedy = (f" (or pass {option('force')})"
                  if len(run.motions) >= gyro.MIN_MOTIONS and math.isfinite(seen.condition)
                  else "")
        unused = ""
        if run.skipped:
            more = f"; and {len(run.skipped) - 1} more" if len(run.skipped) > 1 else ""
            unused = f" {len(run.skipped)} not used ({run.skipped[0]}{more})."
        raise InsufficientDataError(
            "The motions between the poses cannot determine the gyro: "
            + "; ".join(r.rstrip(".") for r in seen.reasons) + "." + unused + advice + remedy)
    try:
        choice = gyro.select(run.motions, run.bias.bias, models=models)
        fitted, bias = choice.fit, run.bias
        if run.latitude_deg is not None:
            # The vertical Earth rate in each pose, in raw units through the fitted gyro.
            kept = [(h, u) for h, u in zip(run.holds, run.ups, strict=True) if len(h)]
            bias = gyro.earth_rate_bias([h for h, _ in kept], np.array([u for _, u in kept]),
                                        run.latitude_deg,
                                        raw_per_rad_s=np.linalg.inv(fitted.correction))
            fitted = gyro.fit(run.motions, bias.bias, start=fitted.correction,
                              model=choice.model)
            # The model stays the one the still bias chose; its figures say so.
            choice = dataclasses.replace(
                choice, fit=fitted,
                criterion={**choice.criterion,
                           choice.model: gyro.information_criterion(fitted)},
                reason=f"{choice.reason}, chosen before the Earth rate left the bias")
    except InsufficientDataError as err:
        raise InsufficientDataError(f"The gyro fit failed: {err}") from err
    _check_unit(run.units, fitted.scale)
    if not fitted.converged:
        warnings.warn(FieldcalWarning("the gyro fit stopped before it converged; its result may "
                                      "be off"), stacklevel=2)
    return run._replace(fit=fitted, bias=bias, rate_norm=_rate_norm_prediction(run, fitted),
                        choice=choice)


#: A physical gyro unit's fitted scale may differ from the nominal by this share (MEMS gyros
#: are within a few per cent); beyond it the unit is wrong.
UNIT_SCALE_TOLERANCE = 0.2


def _check_unit(raw_units: str, scale: np.ndarray) -> None:
    """Refuse a fitted scale (raw units per rad/s, (3,)) that contradicts a physical raw unit:
    the file would call the raw readings rad/s (deg/s) when they are not."""
    per_unit = units.GYRO_RAD_S_PER_UNIT.get(raw_units)
    if per_unit is None:
        return
    fitted = float(np.mean(np.abs(scale)))
    if abs(fitted * per_unit - 1) <= UNIT_SCALE_TOLERANCE:
        return
    matching = [name for name, factor in units.GYRO_RAD_S_PER_UNIT.items()
                if abs(fitted * factor - 1) <= UNIT_SCALE_TOLERANCE]
    unit = matching[0] if matching else "counts"
    raise InputError(f"The gyro was read as {raw_units}, but its motions give {fitted:.4g} raw "
                     f"units per rad/s ({raw_units} gives {1 / per_unit:.4g}), as {unit} would: "
                     f"check {option('gyro_units')}.")


def _fit_rate_table(run: GyroRun, rate_rad_s: float, *, force: bool) -> GyroRun:
    """The rate-norm fit of the pose means on a rate table; refused, with the predicted scale
    1σ, when their noise drowns the table's rate (unless ``force``)."""
    from fieldcal import gyro  # noqa: PLC0415

    held = [(h, u) for h, u in zip(run.holds, run.ups, strict=True) if len(h) >= 2]
    if len(held) < 10:
        raise InsufficientDataError(
            f"The rate-table gyro calibration needs 10 static attitudes or more on the table, "
            f"got {len(held)}: mount the device in more attitudes.")
    means = np.array([h.mean(axis=0) for h, _ in held])
    # Block means of white noise: the variance of a pose's mean is theirs over their count.
    variance = np.array([np.var(h, axis=0, ddof=1) / len(h) for h, _ in held])
    per_unit = units.GYRO_RAD_S_PER_UNIT.get(run.units)
    reference = gyro.rate_table_reference(rate_rad_s, run.latitude_deg)
    # A unit-free sensitivity for counts: the means span the ellipsoid's diameter.
    nominal = (1.0 / per_unit if per_unit is not None
               else float(np.mean(np.ptp(means, axis=0))) / (2 * reference))
    table = gyro.fit_rate_table(means, variance, np.array([u for _, u in held]), rate_rad_s,
                                latitude_deg=run.latitude_deg, raw_per_rad_s=nominal,
                                force=force)
    _check_unit(run.units, table.scale)
    bias = gyro.StillBias(bias=table.offset, sigma=table.bias_sigma,
                          n_samples=run.bias.n_samples)
    return run._replace(table=table, bias=bias)


def _rate_norm_prediction(run: GyroRun, fitted: gyro.GyroFit) -> gyro.RatePrecision | None:
    """The rate-norm method's precision on these poses, at the fitted sensitivity."""
    from fieldcal import gyro  # noqa: PLC0415

    held = [(h, u) for h, u in zip(run.holds, run.ups, strict=True) if len(h) >= 2]
    if len(held) < 10:
        return None
    # Block means of white noise: the variance of a pose's mean is theirs over their count.
    variance = np.array([np.var(h, axis=0, ddof=1) / len(h) for h, _ in held])
    scale = float(np.mean(np.abs(fitted.scale)))
    return gyro.predict_rate_norm(variance, np.array([u for _, u in held]),
                                  gyro.EARTH_RATE_RAD_S, raw_per_rad_s=scale)


def gyro_result(run: GyroRun) -> GyroResult:
    """The gyroscope result of a fitted gyro run."""
    table = run.table
    if table is not None:
        # No motions: the rotation block stays empty, the rate-norm fit judges the result.
        norm = table.norm_fit
        norm_error = ErrorSummary.of(norm.residual_rad_s)
        frame_error = ErrorSummary.of(np.degrees(table.frame_residual_rad))
        assert norm_error is not None and frame_error is not None and run.rate_table_rad_s
        quality = RateTableQuality(
            rate_deg_s=math.degrees(run.rate_table_rad_s),
            reference_rad_s=norm.reference_rate_rad_s, poses=len(norm.residual_rad_s),
            samples=sum(n for h, n in zip(run.holds, run.hold_samples, strict=True)
                        if len(h) >= 2),
            norm_error=norm_error,
            norm_error_cross_validated=ErrorSummary.of(norm.cross_validated_rad_s),
            frame_error_deg=frame_error, birge_ratio=norm.birge_ratio,
            inflated=norm.inflated, predicted_scale_sigma=norm.prediction.scale_sigma,
            noise_to_rate=norm.prediction.noise_to_rate)
        return GyroResult(
            correction=table.correction, offset=table.offset, units=run.units,
            scale=table.scale, scale_sigma=table.scale_sigma,
            misalignment=table.misalignment, misalignment_sigma=table.misalignment_sigma,
            bias_sigma=table.bias_sigma, correction_covariance=table.correction_covariance,
            rotation=RotationQuality(fitted=None, cross_validated=None, motions=0),
            rate_table=quality)
    fit = run.fit
    if fit is None:
        raise ValueError("The gyro run has not been fitted (fit_gyro).")
    return GyroResult(
        correction=fit.correction, offset=fit.offset, units=run.units,
        scale=fit.scale, scale_sigma=fit.scale_sigma, misalignment=fit.misalignment,
        misalignment_sigma=fit.misalignment_sigma, bias_sigma=run.bias.sigma,
        correction_covariance=fit.correction_covariance,
        rotation=RotationQuality(fitted=ErrorSummary.of(fit.residual_deg),
                                 cross_validated=ErrorSummary.of(fit.loo_residual_deg),
                                 motions=len(run.motions), skipped=len(run.skipped)),
        kind=fit.model)


# -- a whole run ---------------------------------------------------------------------------------
# -- the magnetometer, from its samples (and the accelerometer's gravity for its frame) -------
class ReferenceField(NamedTuple):
    """The field norm a magnetometer is calibrated to."""

    norm: float  #: in ``units``
    units: str  #: 'uT', or '1' for a unit-norm field
    reference: str  #: where the norm comes from, in words ('given', a model and place, 'unit')


#: Unit-norm field: neither a field strength nor a place was given.
UNIT_FIELD = ReferenceField(norm=1.0, units="1", reference="unit")

#: Most magnetometer samples fitted: a longer log is thinned evenly (every other sample, as often
#: as it takes), which keeps its coverage and costs no bias (averaging samples of a turning
#: device would).
MAG_MAX_SAMPLES = 100_000

#: A point-set row pairs its accelerometer with the field for the alignment when the
#: calibrated gravity norm is within this share of the reference (the device held quiet).
QUIET_SHARE = 0.03


#: An uncalibrated accelerometer's row may be fitted for gravity when its norm is within this
#: share of the median (bias and scale errors of a few % included).
RAW_QUIET_SHARE = 0.1


class MagSamples(NamedTuple):
    """What the magnetometer is fitted on: its samples (each hold as its mean) in time order,
    and the accelerometer–magnetometer pairs that fix its frame."""

    raw: np.ndarray  #: (N, 3) raw readings: samples between holds, and each hold's mean
    at: np.ndarray  #: (N,) each one's time (s) or row index
    thinned: int  #: about one sample in ``thinned`` kept between the holds (1: all)
    pair_up: np.ndarray | None  #: (P, 3) calibrated gravity directions, accel platform frame
    pair_raw: np.ndarray | None  #: (P, 3) raw magnetometer at the same instants
    rest_noise: float | None  #: raw noise per sample and axis in the holds, when there are any
    #: (P, 3) raw accelerometer rows at ``pair_raw``'s instants when no accelerometer
    #: calibration gives their gravity (``pair_up`` None): fit_mag finds it from them.
    pair_accel: np.ndarray | None = None


class MagRun(NamedTuple):
    """A magnetometer's samples and reference field; ``fit`` once fitted."""

    samples: MagSamples
    field: ReferenceField
    units: str  #: raw unit as stated ('unknown' when not)
    timed: bool
    source: str
    fit: mag.MagFit | None = None
    coverage: mag.FieldCoverage | None = None  #: of the calibrated directions, once fitted
    alignment: mag.Alignment | None = None
    #: Why the frame is not the accelerometer's, when it is not (one phrase).
    unaligned: str = ""
    #: Where the gravity of the alignment came from when the accelerometer was not calibrated
    #: (one phrase; '' when it was).
    gravity_from: str = ""


def analyse_mag(recording: Recording, accel_run: AccelRun | PointRun | None = None, *,
                accel_result: AccelResult | None = None,
                field: ReferenceField = UNIT_FIELD,
                settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
                gravity_rows: bool = False) -> MagRun:
    """Collect a magnetometer's samples in one streamed pass.

    Holds (the accelerometer's poses, or the magnetometer's own rests in a log without an
    accelerometer) enter as one mean each, so a long rest does not outweigh the turns; they
    also give the noise. With a fitted accelerometer, its gravity direction in each hold (or,
    for a point set, in every quiet row) pairs with the field for the alignment. Without one,
    ``gravity_rows`` (the accelerometer was refused, say for want of held poses in a tumble)
    keeps the raw accelerometer rows between the holds, for fit_mag to find gravity in.
    """
    if "mag" not in recording.triads:
        raise InputError(f"{recording.source} has no magnetometer columns mx, my, mz.")
    holds: list[static.Pose] = []
    if isinstance(accel_run, AccelRun):
        holds = accel_run.poses
    elif accel_run is None and recording.timed:
        # The rests only weight the fit: a log too slow to find them in is fitted sample by
        # sample, not refused.
        reduced = reduce(recording, settings, keep_motions=False, slow_ok=True)
        if reduced.rate_hz is not None and reduced.rate_hz >= MIN_RATE_HZ:
            holds = static.detect(reduced.blocks, timed=True, rate_hz=reduced.rate_hz,
                                  settings=settings, gyro_units=reduced.gyro_units).poses
    point_rows = isinstance(accel_run, PointRun)
    raw_rows = gravity_rows and accel_result is None and "accel" in recording.triads
    # A hold is its still spans: a knock between two spans is no part of it (its samples
    # still read the field, so they join the others).
    spans = [(a, b, k) for k, pose in enumerate(holds) for a, b in pose.spans or
             [(pose.t_start, pose.t_end)]]
    span_start = np.array([a for a, _, _ in spans])
    span_end = np.array([b for _, b, _ in spans])
    span_pose = np.array([k for _, _, k in spans], dtype=int)
    hold_sum = np.zeros((len(holds), 3))
    hold_sq = np.zeros((len(holds), 3))
    hold_n = np.zeros(len(holds))
    hold_t = np.array([0.5 * (p.t_start + p.t_end) for p in holds])
    raw_parts: list[np.ndarray] = []
    at_parts: list[np.ndarray] = []
    accel_parts: list[np.ndarray] = []
    row, stride = 0, 1
    for chunk in recording.chunks():
        n = len(chunk.t)
        values = chunk.triads["mag"]
        inside = np.zeros(n, dtype=bool)
        if spans:
            which = np.searchsorted(span_start, chunk.t, side="right") - 1
            inside = (which >= 0) & (chunk.t <= span_end[np.maximum(which, 0)])
            k = span_pose[which[inside]]
            np.add.at(hold_sum, k, values[inside])
            np.add.at(hold_sq, k, values[inside] ** 2)
            np.add.at(hold_n, k, 1)
        keep = ~inside & ((row + np.arange(n)) % stride == 0)
        raw_parts.append(values[keep])
        at_parts.append(chunk.t[keep])
        if (point_rows and accel_result is not None) or raw_rows:
            accel_parts.append(chunk.triads["accel"][keep])
        row += n
        if sum(map(len, raw_parts)) > MAG_MAX_SAMPLES:
            stride *= 2
            raw_parts, at_parts, accel_parts = (_halve(raw_parts), _halve(at_parts),
                                                _halve(accel_parts))
    used = hold_n > 0
    means = hold_sum[used] / hold_n[used, None]
    raw = np.concatenate([*raw_parts, means])
    at = np.concatenate([*at_parts, hold_t[used]])
    order = np.argsort(at, kind="stable")
    rest_noise = None
    if np.any(hold_n > 1):
        variance = (hold_sq[used] - hold_n[used, None] * means**2) / np.maximum(
            hold_n[used, None] - 1, 1)
        rest_noise = math.sqrt(max(float(stats.median(variance[hold_n[used] > 1])), 0.0))
    pair_up = pair_raw = pair_accel = None
    unaligned = ""
    if raw_rows and accel_parts:
        pair_accel, pair_raw = np.concatenate(accel_parts), np.concatenate(raw_parts)
    elif accel_result is None:
        unaligned = ("no accelerometer in the log" if "accel" not in recording.triads
                     else "the accelerometer was not calibrated with it")
    elif point_rows:
        rows = np.concatenate(accel_parts)
        up = accel_result.apply(rows)
        norm = np.linalg.norm(up, axis=1)
        quiet = np.abs(norm / accel_result.reference_norm - 1) < QUIET_SHARE
        pair_up, pair_raw = up[quiet] / norm[quiet, None], np.concatenate(raw_parts)[quiet]
    elif len(holds):
        up = accel_result.apply(np.array([p.mean for p in holds]))[used]
        pair_up = up / np.linalg.norm(up, axis=1, keepdims=True)
        pair_raw = means
    units_ = recording.units.get("mag", "auto")
    return MagRun(samples=MagSamples(raw=raw[order], at=at[order], thinned=stride,
                                     pair_up=pair_up, pair_raw=pair_raw, rest_noise=rest_noise,
                                     pair_accel=pair_accel),
                  field=field, units="unknown" if units_ == "auto" else units_,
                  timed=recording.timed, source=recording.source, unaligned=unaligned)


def _halve(parts: list[np.ndarray]) -> list[np.ndarray]:
    """Every other sample of the pieces, joined (none: none)."""
    return [np.concatenate(parts)[::2]] if parts else []


def fit_mag(run: MagRun, *, force: bool = False) -> MagRun:
    """Fit the magnetometer's ellipsoid, then align it to the accelerometer's frame when
    there are pairs; refuse a fit the samples' coverage cannot support unless ``force``."""
    from fieldcal import mag  # noqa: PLC0415 - only a magnetometer calibration needs it

    samples = run.samples
    fitted = mag.fit(samples.raw, field=run.field.norm, noise=samples.rest_noise)
    judged = mag.coverage(fitted.apply(samples.raw[fitted.kept]))
    if judged.verdict == "insufficient" and not force:
        raise InsufficientDataError(
            f"{run.source}: the magnetometer's samples cover {100 * judged.share:.0f} % of "
            f"the sphere, too little to trust the fit: {judged.advice}; or pass "
            f"{option('force')}.")
    if judged.verdict != "good":
        warnings.warn(FieldcalWarning(f"magnetometer coverage is {judged.verdict} "
                                      f"({100 * judged.share:.0f} % of the sphere): "
                                      f"{judged.advice}"), stacklevel=2)
    for note in fitted.notes:
        warnings.warn(FieldcalWarning(f"magnetometer: {note}"), stacklevel=2)
    alignment, unaligned, gravity_from = None, run.unaligned, ""
    pair_up, pair_raw = samples.pair_up, samples.pair_raw
    if pair_up is None and samples.pair_accel is not None and pair_raw is not None:
        pair_up, pair_raw, gravity_from = _gravity_from_rows(samples.pair_accel, pair_raw)
    if pair_up is not None and pair_raw is not None:
        try:
            # Gravity points down: minus the accelerometer's reading at rest.
            alignment = mag.align(-pair_up, fitted.apply(pair_raw), matrix=fitted.matrix)
        except (InsufficientDataError, FitError) as err:
            unaligned = str(err.args[0]).rstrip(".")
        if unaligned:
            warnings.warn(FieldcalWarning(f"the magnetometer is not aligned to the "
                                          f"accelerometer: {unaligned}"), stacklevel=2)
        elif gravity_from:
            warnings.warn(FieldcalWarning(f"the magnetometer is aligned to the accelerometer "
                                          f"with gravity from {gravity_from}"), stacklevel=2)
    return run._replace(fit=fitted, coverage=judged, alignment=alignment, unaligned=unaligned,
                        gravity_from=gravity_from if alignment is not None else "")


def _gravity_from_rows(accel: np.ndarray, raw: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, str]:
    """Gravity directions (up, unit) of an uncalibrated accelerometer's quiet rows, the
    magnetometer rows paired with them, and how they were found (one phrase).

    Rows within RAW_QUIET_SHARE of the median norm (an uncalibrated accelerometer's norm
    varies with its bias and scale too) are fitted as a point set, which rejects the rows a
    hand's acceleration spoils and puts gravity in the accelerometer's platform frame; the rows
    then within QUIET_SHARE of 1 g pair with the field. When they cannot be fitted,
    their raw directions stand in: the accelerometer's own axes, off by
    its bias over g and its scale and axis errors (bench/mag_tumble.py measures the cost).
    """
    from fieldcal import points as points_  # noqa: PLC0415 - only a tumble without poses

    norm = np.linalg.norm(accel, axis=1)
    quiet = np.abs(norm / max(float(np.median(norm)), 1e-300) - 1) < RAW_QUIET_SHARE
    rows, raw = accel[quiet], raw[quiet]
    try:
        fitted = points_.calibrate_points(rows, 1.0, folds=0)
    except (InsufficientDataError, FitError, InputError) as err:
        return (rows / np.linalg.norm(rows, axis=1, keepdims=True), raw,
                f"the raw accelerometer's direction in {len(rows)} quiet rows, uncalibrated "
                f"(a point-set fit of them failed: {str(err.args[0]).rstrip('.')})")
    up = (rows - fitted.model.bias) @ fitted.model.correction.T
    norm = np.linalg.norm(up, axis=1)
    kept = fitted.kept & (np.abs(norm - 1) < QUIET_SHARE)
    return (up[kept] / norm[kept, None], raw[kept],
            f"a point-set fit of {int(kept.sum())} quiet accelerometer rows (there are no held "
            f"poses to calibrate it with; {option('points')} calibrates and keeps it)")


def _aligned_sigma(alignment: mag.Alignment, fitted: mag.MagFit) -> np.ndarray:
    """1σ of R·M's entries, to first order: M's own 1σ turned by R, and R's about each axis."""
    rotated = np.sqrt((alignment.rotation**2) @ fitted.matrix_sigma**2)
    turned = np.zeros((3, 3))
    for axis, sigma_deg in enumerate(alignment.rotation_sigma_deg):
        cross = np.cross(np.eye(3)[axis], alignment.matrix.T).T  # [e_axis]x · R M
        turned += (math.radians(sigma_deg) * cross) ** 2
    return np.sqrt(rotated**2 + turned)


def mag_result(run: MagRun) -> MagResult:
    """The magnetometer result of a fitted run."""
    fit_, alignment, judged = run.fit, run.alignment, run.coverage
    if fit_ is None or judged is None:
        raise ValueError("The magnetometer has not been fitted (fit_mag).")
    correction, sigma = fit_.matrix, fit_.matrix_sigma
    dip = None
    if alignment is not None:
        correction, sigma = alignment.matrix, _aligned_sigma(alignment, fit_)
        dip = Dip(angle_deg=alignment.dip_deg, scatter_deg=alignment.dip_scatter_deg,
                  pairs=len(alignment.residuals_deg))
    raw = run.samples.raw[fit_.kept]
    radius = np.linalg.norm(raw - raw.mean(axis=0), axis=1)
    quality = MagQuality(
        spread=fit_.norm_spread, cross_validated=_finite_or_none(fit_.norm_spread_cv),
        before=_finite_or_none(float(np.std(radius) / np.mean(radius))),
        samples=int(fit_.kept.sum()),
        coverage=MagCoverage(share=judged.share, verdict=judged.verdict,
                             gaps=tuple(gap.name for gap in judged.gaps),
                             advice=(judged.advice,) if judged.advice else ()),
        method="als" if fit_.method == "adjusted-least-squares" else "lg", dip=dip,
        dropped=tuple(DroppedPose(interval=(float(run.samples.at[d.start]),
                                            float(run.samples.at[d.stop - 1])), reason=d.reason)
                      for d in fit_.dropped))
    return MagResult(correction=correction, offset=fit_.offset, units=run.units,
                     calibrated_units=run.field.units, reference_norm=run.field.norm,
                     reference=run.field.reference, aligned=alignment is not None,
                     offset_sigma=fit_.offset_sigma, correction_sigma=sigma,
                     intervals_unit="s" if run.timed else "samples", quality=quality)


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


#: Triads fieldcal calibrates.
SENSORS = ("accel", "gyro", "mag")


def analyse(recording: Recording, *, gravity: float, kind: ModelKind | None = ModelKind.FULL,
            settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
            intervals: list[tuple[float, float]] | None = None,
            points: bool | None = None, keep_motions: bool = True) -> AccelRun | PointRun:
    """Reduce a recording and judge its accelerometer: held poses, or a point set.

    ``points``: None recognises point sets among untimed logs, True forces point mode, False
    forbids it. Given ``intervals`` are static poses. ``keep_motions``: see :func:`reduce`.
    ``kind`` None chooses the model for held poses (:func:`choose_model`), full for a point set.
    """
    if "accel" not in recording.triads:
        raise InputError(f"{recording.source} has no accelerometer columns ax, ay, az to "
                         f"calibrate (it holds {', '.join(recording.triads)}); gyroscope and "
                         "magnetometer calibration are not available yet.")
    if intervals is not None and points:
        raise InputError(f"{option('points')} and {option('intervals')} exclude each other: "
                         "a point set has no static intervals.")
    if not recording.timed:
        given = [option(name) for name, field_ in (("window", "window_s"),
                                                   ("min_pose", "min_pose_s"))
                 if getattr(settings, field_) != getattr(static.DEFAULT_SETTINGS, field_)]
        if given:
            raise InputError(f"{' and '.join(given)} are durations in seconds, and "
                             f"{recording.source} has no time: give its sample rate with "
                             f"{option('rate')}, or leave them out.")
    raw_units = recording.units.get("accel", "auto")
    reduced = reduce(recording, settings, per_sample=bool(points), keep_motions=keep_motions)
    verdict = None if intervals is not None else point_set_verdict(reduced, points)
    if verdict is not None:
        return analyse_points(reduced, verdict, gravity=gravity, kind=kind or ModelKind.FULL,
                              raw_units=raw_units)
    detection = detect(reduced, settings, intervals=intervals)
    return analyse_accel(reduced, detection, gravity=gravity, kind=kind, raw_units=raw_units,
                         settings=settings)


def fit(run: AccelRun | PointRun, *, force: bool = False) -> AccelRun | PointRun:
    """Fit a judged run (:func:`fit_accel` or :func:`fit_points`)."""
    return fit_points(run, force=force) if isinstance(run, PointRun) else fit_accel(run,
                                                                                   force=force)


def result(run: AccelRun | PointRun) -> AccelResult:
    """The accelerometer result of a fitted run."""
    return point_result(run) if isinstance(run, PointRun) else accel_result(run)
