"""Static-interval detection on continuous logs (after imu_tk, with the fixes of docs/method.md).

The recording is first reduced to fixed-length blocks of samples (count, mean, sum of squared
deviations, min, max per axis, mean gyro), chunk by chunk, so a long log is detected in memory
proportional to its duration divided by the block length, not to its sample count. Everything
else works on blocks:

- motion statistic: trace of the per-axis accel variance over a centred window;
- noise reference: the median statistic of the windows judged static, iterated from the
  quietest tenth, floored by quantisation (a 1-LSB flicker on every axis is noise) and by a
  user-given noise density, so quantised logs and handling at the start do not break it;
- threshold: the χ² variance-ratio quantile at a small false-alarm probability, not a hand-set
  k. It uses one axis's degrees of freedom (≈ 1.7 for 101 samples at 1e-5), as if one axis
  carried all the noise: the conservative case, and some allowance for coloured noise;
- gyro units (when a gyro is present): recognised from the still level and the still noise
  density of the raw gyro (:func:`recognise_gyro_units`) or given;
- gyro gate: the window-mean rate, still level removed, perpendicular to the measured gravity
  direction must stay under ``gyro_gate_rad_s`` (rad/s and deg/s), or, for a gyro in counts or
  in an unknown unit, within the χ²(2) quantile of its own still-window scatter; turning about
  gravity does not move the accelerometer's reading and is allowed;
- runs of static windows are trimmed by ``settle_s`` at both ends, kept when long enough, and
  rejected when the accel direction creeps or an axis sits on its rail (saturation);
- noisier holds: a stretch long enough to be a pose, with a quiet gyro (or, without a gyro, a
  stationary scatter), whose accel variance is above the threshold but steady, is a pose
  weighted by its own noise (``Pose.own_noise``) or a :class:`Rejection` that says why.
"""

from __future__ import annotations

import dataclasses
import math
import mmap
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fieldcal import stats
from fieldcal.errors import InputError, InsufficientDataError, option
from fieldcal.units import GYRO_RAD_S_PER_UNIT
from fieldcal.units import GYRO_UNITS as RAW_GYRO_UNITS


@dataclass(frozen=True, kw_only=True)
class DetectorSettings:
    """Settings of the detector; durations in seconds, or samples for logs without time."""

    window_s: float = 1.0  #: motion-statistic window
    settle_s: float = 0.25  #: trimmed from both ends of every static run
    min_pose_s: float = 1.0  #: shortest pose kept, after trimming
    window_samples_untimed: int = 21  #: window for logs without time
    min_samples_untimed: int = 30  #: shortest pose for logs without time
    false_alarm: float = 1e-5  #: per-window probability that a still window is called moving
    gyro_gate_rad_s: float = math.radians(0.5)  #: largest rate perpendicular to gravity
    creep_deg: float = 1.0  #: largest change of accel direction within a pose
    accel_noise: float = 0.0  #: datasheet noise floor, raw units per sample (0 = none)
    blocks_per_window: int = 10  #: resolution of the detector within a window (0.1 s at 1 s)

    def __post_init__(self) -> None:
        # Beyond these a setting is a typo, and its square or its count of blocks overflows.
        for name, option_name, low, high in (("window_s", "window", 1e-3, 1e4),
                                             ("min_pose_s", "min_pose", 1e-3, 1e5)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise InputError(f"{option(option_name)} must be between {low:g} and {high:g} "
                                 f"seconds, got {value:g}.")
        if not (math.isfinite(self.accel_noise) and 0 <= self.accel_noise <= 1e50):
            raise InputError(f"{option('accel_noise')} must be a noise level ≥ 0 in raw units "
                             f"per sample, got {self.accel_noise:g}.")


DEFAULT_SETTINGS = DetectorSettings()


@dataclass(frozen=True, kw_only=True, eq=False)
class Blocks:
    """Per-block statistics of a recording; B blocks of ``length`` samples (the last may be short).

    ``start``/``end`` are sample indices [start, end); ``t_start``/``t_end`` are seconds (or
    sample indices for a log without time). Accel arrays are raw units, shape (B, 3).
    """

    length: int
    start: np.ndarray
    end: np.ndarray
    t_start: np.ndarray
    t_end: np.ndarray
    n: np.ndarray
    mean: np.ndarray
    m2: np.ndarray
    low: np.ndarray
    high: np.ndarray
    #: Per-block mean of every other triad (gyro, mag), raw units, shape (B, 3) each.
    means: Mapping[str, np.ndarray]
    quantum: np.ndarray  #: estimated LSB per axis (0 when not quantised)
    gyro_quantum: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: gyro LSB per axis
    gyro_integer: bool = False  #: every gyro reading looked at is a whole number

    @property
    def gyro_mean(self) -> np.ndarray | None:
        """Per-block gyro mean, raw units, (B, 3); None without a gyro."""
        return self.means.get("gyro")


@dataclass(frozen=True, kw_only=True, eq=False)
class Pose:
    """One static pose: sample range [start, end), time span, accel mean and scatter (raw units)."""

    start: int
    end: int
    t_start: float
    t_end: float
    n: int
    mean: np.ndarray  #: shape (3,)
    variance: np.ndarray  #: per-axis sample variance, shape (3,)
    batch_variance: np.ndarray  #: per-sample variance implied by batch means, shape (3,)
    batch_dof: int
    #: The still stretches averaged, [t_start, t_end] each: more than one when a knock or a
    #: moment of motion interrupted a hold that then went on in the same orientation.
    spans: tuple[tuple[float, float], ...] = ()
    #: A hold noisier than the log's still noise (hand-held), weighted by its own batch
    #: variance rather than the pooled noise (:func:`pose_mean_variance`).
    own_noise: bool = False


class Rejection(NamedTuple):
    """A candidate interval that was not used, and why (one line for a person)."""

    t_start: float
    t_end: float
    reason: str
    mean: np.ndarray  #: raw accel mean of the interval, shape (3,): the orientation it held


class Detection(NamedTuple):
    poses: list[Pose]
    rejected: list[Rejection]
    threshold: float  #: accepted window variance (trace), raw units²
    noise_reference: float  #: median still-window variance (trace), raw units²
    timed: bool
    rate_hz: float | None
    sample_count: int
    #: Gyro still level (median over accel-still windows), rad/s; None without a gyro or when
    #: its unit is not physical (counts, unknown).
    gyro_bias: np.ndarray | None = None
    #: Still stretches shorter than the shortest pose kept (min_pose_s after trimming).
    too_short: int = 0
    #: Gyro unit the gate used: 'rad/s', 'deg/s', 'counts' or 'unknown' (None without a gyro);
    #: with 'counts' and 'unknown' the gate is unit-free.
    gyro_units: str | None = None
    #: What the data say ('rad/s', 'deg/s', 'counts', 'unknown'), also when the unit was given:
    #: a given unit that differs from it deserves a warning.
    gyro_units_recognised: str | None = None
    gyro_units_reason: str = ""  #: one line: the figures behind ``gyro_units_recognised``
    gyro_level: np.ndarray | None = None  #: gyro still level, raw units, shape (3,)
    #: Accel-still stretches, long enough to be poses, in which the gyro gate left no pose:
    #: their number and total seconds (samples without time). Many of them point at wrong
    #: gyro units or at creep.
    gyro_vetoed: int = 0
    gyro_vetoed_s: float = 0.0
    #: Median rate across gravity (still level removed) in the vetoed stretches, °/s; NaN
    #: with a unit-free gate (counts, unknown) or nothing vetoed.
    gyro_vetoed_deg_s: float = math.nan
    gyro_gate_deg_s: float = math.nan  #: the gate on that rate, °/s (NaN when unit-free)
    #: The gyro unit was stated (not recognised from the data).
    gyro_units_given: bool = False


class BlockAccumulator:
    """Reduce a recording fed in chunks to :class:`Blocks` of ``length`` samples.

    One triad (the accelerometer) gets the full statistics the detector tests; every other
    triad fed (gyro, mag) gets its per-block mean.
    """

    def __init__(self, length: int) -> None:
        self.length = length
        self._columns: dict[str, _Column] = {}
        self._blocks = 0
        self._carry: tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]] | None = None
        self._offset = 0
        self._quantum: np.ndarray | None = None
        self._gyro_grid: tuple[np.ndarray, bool] | None = None
        self.sample_count = 0

    def feed(self, t: np.ndarray, accel: np.ndarray,
             others: Mapping[str, np.ndarray] | None = None) -> None:
        """Add samples; ``t`` shape (n,), ``accel`` (n, 3), ``others`` name -> (n, 3)."""
        others = dict(others or {})
        if self._quantum is None and len(accel):
            # The grid shows in a few thousand samples; sorting a whole chunk is start-up time.
            self._quantum = _quantum(accel[:5000])
        gyro = others.get("gyro")
        if self._gyro_grid is None and gyro is not None and len(gyro):
            head = gyro[:5000]
            self._gyro_grid = (_quantum(head),
                               bool(np.all(head == np.round(head)) and np.any(head != 0)))
        if self._carry is not None:
            ct, ca, co = self._carry
            t = np.concatenate([ct, t])
            accel = np.concatenate([ca, accel])
            others = {name: np.concatenate([co[name], values])
                      for name, values in others.items() if name in co}
            self._carry = None
        whole = (len(t) // self.length) * self.length
        if whole < len(t):
            self._carry = (t[whole:].copy(), accel[whole:].copy(),
                           {name: values[whole:].copy() for name, values in others.items()})
        if whole:
            self._add(t[:whole], accel[:whole],
                      {name: values[:whole] for name, values in others.items()})

    def _add(self, t: np.ndarray, accel: np.ndarray, others: dict[str, np.ndarray]) -> None:
        """Whole blocks of ``length`` samples, or one short final block."""
        if self.length == 1:
            # A block per sample (untimed logs, point sets): its mean is the sample, and the
            # rest follows from it in finish(); 7 arrays per row less.
            part = {"t_start": t, "mean": accel}
            for name, values in others.items():
                part[f"mean:{name}"] = values
            self._append(part)
            self._offset += len(t)
            self.sample_count += len(t)
            return
        size = self.length if len(t) % self.length == 0 else len(t)
        starts = np.arange(0, len(t), size)
        # Sums over blocks by reduceat on contiguous rows (a reduction along a short middle
        # axis is ~5x slower); deviations from the first sample keep Σd² − (Σd)²/n exact.
        deviation = accel - accel[0]
        total = np.add.reduceat(deviation, starts, axis=0)
        mean = total / size
        m2 = np.add.reduceat(deviation * deviation, starts, axis=0) - total * mean
        part = {
            "start": self._offset + starts,
            "t_start": t[starts], "t_end": t[starts + size - 1],
            "n": np.full(len(starts), size), "mean": mean + accel[0],
            "m2": np.maximum(m2, 0.0),
            "low": np.minimum.reduceat(accel, starts, axis=0),
            "high": np.maximum.reduceat(accel, starts, axis=0),
        }
        for name, values in others.items():
            part[f"mean:{name}"] = np.add.reduceat(values, starts, axis=0) / size
        self._append(part)
        self._offset += len(t)
        self.sample_count += len(t)

    def finish(self) -> Blocks:
        if self._carry is not None:
            ct, ca, co = self._carry
            self._carry = None
            self._add(ct, ca, co)
        if not self._blocks:
            raise InsufficientDataError("The recording has no samples.")
        # A key missing from some chunk has fewer rows than there are blocks: left out.
        cat = {key: column.array() for key, column in self._columns.items()
               if column.count == self._blocks}
        if self.length == 1:
            # Read-only stand-ins that take no memory per row: one sample per block, no
            # scatter within it, its extremes the sample itself.
            count = len(cat["mean"])
            cat["start"] = np.arange(count)
            cat["n"] = np.broadcast_to(np.int64(1), (count,))
            cat["m2"] = np.broadcast_to(0.0, (count, 3))
            cat["low"] = cat["high"] = cat["mean"]
            cat["t_end"] = cat["t_start"]
        return Blocks(length=self.length, start=cat["start"], end=cat["start"] + cat["n"],
                      t_start=cat["t_start"], t_end=cat["t_end"], n=cat["n"],
                      mean=cat["mean"], m2=cat["m2"], low=cat["low"], high=cat["high"],
                      means={key.removeprefix("mean:"): values for key, values in cat.items()
                             if key.startswith("mean:")},
                      quantum=np.zeros(3) if self._quantum is None else self._quantum,
                      gyro_quantum=np.zeros(3) if self._gyro_grid is None else self._gyro_grid[0],
                      gyro_integer=self._gyro_grid is not None and self._gyro_grid[1])

    def _append(self, part: dict[str, np.ndarray]) -> None:
        """Copy a chunk's blocks into the columns (a view would keep the parsed chunk alive)."""
        if not self._blocks:
            self._columns = {key: _Column() for key in part}
        for key, values in part.items():
            if key in self._columns:
                self._columns[key].extend(values)
        self._blocks += len(part["t_start"])


class _Column:
    """One per-block array that grows as the chunks come, in its own anonymous memory map.

    Kept as one small array per chunk and joined at the end, the blocks of a 10^7-row log
    were held twice (160 MB each): the freed pieces stayed in the C heap, too scattered for the
    joined arrays. A map's pages are the system's again when it is dropped, and those past the
    count are never touched, so doubling the capacity costs no resident memory.
    """

    def __init__(self) -> None:
        self.count = 0
        self._data: np.ndarray | None = None

    def extend(self, values: np.ndarray) -> None:
        need = self.count + len(values)
        if self._data is None or need > len(self._data):
            capacity = max(need, 2 * (0 if self._data is None else len(self._data)), 4096)
            shape = (capacity, *values.shape[1:])
            size = math.prod(shape) * values.dtype.itemsize
            grown = np.frombuffer(mmap.mmap(-1, size), dtype=values.dtype).reshape(shape)
            if self._data is not None:
                grown[:self.count] = self._data[:self.count]
            self._data = grown
        self._data[self.count:need] = values
        self.count = need

    def array(self) -> np.ndarray:
        assert self._data is not None
        return self._data[:self.count]


def _quantum(accel: np.ndarray) -> np.ndarray:
    """Per-axis LSB when the values sit on a grid much coarser than float rounding, else 0."""
    result = np.zeros(3)
    for k in range(3):
        values = np.sort(accel[:, k])  # not np.unique, which imports numpy.ma (start-up)
        steps = np.diff(values)
        steps = steps[steps > 0]
        if len(steps) == 0:
            continue
        smallest = steps.min()
        if smallest > 1e-9 * max(np.abs(values).max(), 1e-300):
            result[k] = smallest
    return result


def block_length(rate_hz: float | None, settings: DetectorSettings) -> int:
    """Samples per block: a window spans about ``blocks_per_window`` blocks."""
    if rate_hz is None:
        return 1
    # round, not int: a median time step gives 999.9999999 Hz for a 1 kHz log.
    return max(1, round(settings.window_s * rate_hz / settings.blocks_per_window))


#: Blocks whose window sums are taken at once: the work arrays of a piece are a few MB, not
#: several copies of the log's blocks (10^6 blocks at 10^7 rows).
PIECE_BLOCKS = 1 << 14


def _centred_pieces(count: int, half: int, rows: Callable[[int, int], list[np.ndarray]]
                    ) -> Iterator[tuple[int, int, list[np.ndarray]]]:
    """Sums of rows j−half..j+half for blocks j in pieces [a, b) of ``PIECE_BLOCKS``.

    ``rows(lo, hi)`` gives the rows [lo, hi) of each summed array. The sums are differences
    of one cumulative sum over all blocks, carried from piece to piece: the additions are
    those of a single pass, bit for bit, without holding a copy of every block at once.
    """
    carries: list[np.ndarray] | None = None
    for a in range(0, count, PIECE_BLOCKS):
        b = min(a + PIECE_BLOCKS, count)
        first, stop = max(a - half, 0), min(b + half, count)
        index = np.arange(a, b)
        lo = np.clip(index - half, 0, count) - first
        hi = np.clip(index + half + 1, 0, count) - first
        values = rows(first, stop)
        if carries is None:
            carries = [np.zeros(v.shape[1:]) for v in values]
        following = max(b - half, 0) - first  # where the next piece's cumulative sum starts
        sums = []
        for k, v in enumerate(values):
            cumulative = np.empty((len(v) + 1,) + v.shape[1:])
            cumulative[0] = carries[k]
            cumulative[1:] = v
            np.cumsum(cumulative, axis=0, out=cumulative)
            total = cumulative[hi]
            total -= cumulative[lo]
            sums.append(total)
            carries[k] = cumulative[following].copy()
        yield a, b, sums


def _centred_sums(values: np.ndarray, half: int) -> np.ndarray:
    """Sum of rows j−half..j+half of ``values`` (B, ...) for every block j, by cumulative sums."""
    sums = np.empty(values.shape)
    for a, b, (total,) in _centred_pieces(len(values), half, lambda lo, hi: [values[lo:hi]]):
        sums[a:b] = total
    return sums


def _window_stats(blocks: Blocks, half: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples, mean (B, 3) and variance trace (B,) over blocks j−half..j+half."""
    ref = blocks.mean[0]  # sums of deviations from it keep Σx² − (Σx)²/n exact

    def rows(lo: int, hi: int) -> list[np.ndarray]:
        n = blocks.n[lo:hi].astype(float)
        s = blocks.mean[lo:hi] - ref
        q = s * s  # n s² + m2, the within-block scatter about ref
        q *= n[:, None]
        q += blocks.m2[lo:hi]
        return [n, n[:, None] * s, q]

    count = len(blocks.n)
    nw, mean, trace = np.empty(count), np.empty((count, 3)), np.empty(count)
    for a, b, (n, sw, qw) in _centred_pieces(count, half, rows):
        m = sw / n[:, None]
        var = np.clip(qw - sw * m, 0.0, None) / np.maximum(n - 1, 1)[:, None]
        nw[a:b], mean[a:b], trace[a:b] = n, m + ref, var.sum(axis=1)
    return nw, mean, trace


#: Values accepted for ``gyro_units``; 'auto' recognises the unit from the data.
GYRO_UNITS = ("auto", *RAW_GYRO_UNITS)
#: Still noise density (raw units/√Hz) between rad/s and deg/s. MEMS gyros have 0.003-0.015
#: °/s/√Hz, i.e. 5e-5-2.6e-4 rad/s/√Hz: 1e-3 is 4x the noisiest in rad/s and 3x under the
#: quietest in deg/s.
RAD_DEG_NOISE_DENSITY = 1e-3
#: Still level (raw units) beyond which rad/s is implausible: 20 °/s of bias.
MAX_RAD_S_LEVEL = 0.35
#: Still level beyond which no physical unit is plausible (50 °/s of bias): counts.
MAX_DEG_S_LEVEL = 50.0
#: Still noise density beyond which deg/s is implausible (20x a poor MEMS gyro): counts.
MAX_DEG_S_NOISE_DENSITY = 0.3
#: A hold noisier than the still noise is still a hold while its window variance stays under
#: this many times the threshold (accel SD up to 4x the still noise); beyond, it is motion.
NOISY_WINDOW_RATIO = 16.0


def recognise_gyro_units(blocks: Blocks, still: np.ndarray, rate_hz: float) -> tuple[str, str]:
    """The unit of the raw gyro from its still level and still noise density, with the reason.

    Parameters
    ----------
    blocks : Blocks
        With ``gyro_mean`` (raw units).
    still : numpy.ndarray of bool, shape (B,)
        Blocks the accelerometer alone judges still.
    rate_hz : float
        Sample rate.

    Returns
    -------
    unit : str
        'counts' (a still level beyond any rate bias, whole-number readings, or a still noise
        beyond any gyro in deg/s), 'deg/s' (a level or a noise density implausible in rad/s),
        'rad/s', or 'unknown' (too little still data, or whole numbers that do not move).
    reason : str
        One line with the figures.

    Notes
    -----
    The noise density comes from differences of consecutive still block means, which cancels
    the bias, its drift and the Earth rate; the quantisation floors it (rounding alone has
    variance q²/12 per sample), so a gyro quieter than its LSB keeps the LSB's evidence.
    """
    gyro = blocks.gyro_mean
    if gyro is None:
        return "unknown", "no gyro"
    length = blocks.length
    pair = still[:-1] & still[1:] & (blocks.n[:-1] == length) & (blocks.n[1:] == length)
    if np.count_nonzero(pair) < 10:
        return "unknown", "too few still stretches to read the gyro's level and noise"
    level = stats.median(gyro[still], axis=0)
    peak = float(np.max(np.abs(level)))
    diff = np.diff(gyro, axis=0)[pair]
    sigma = 1.4826 * stats.median(np.abs(diff - stats.median(diff, axis=0)), axis=0) / math.sqrt(2)
    sigma = np.maximum(sigma, blocks.gyro_quantum / math.sqrt(12 * length))
    # A mean over T seconds of white noise of density η (units/√Hz) has variance η²/(2T).
    density = float(stats.median(sigma * math.sqrt(2 * length / rate_hz)))
    figures = f"still level {peak:.3g}, still noise {density:.2g}/√Hz"
    if peak > MAX_DEG_S_LEVEL:
        return "counts", f"{figures}: a level beyond any rate bias, so counts with an offset"
    if blocks.gyro_integer:
        lsb = float(stats.median(sigma * math.sqrt(length) / np.maximum(blocks.gyro_quantum,
                                                                        1e-300)))
        if lsb < 0.5 and peak < 1:
            return "unknown", f"{figures}: whole numbers that barely move at rest"
        return "counts", f"{figures}: whole-number readings scattering {lsb:.1f} LSB, so counts"
    if density > MAX_DEG_S_NOISE_DENSITY:
        turning = _still_turn(blocks, still, rate_hz)
        if turning is None:
            return "counts", f"{figures}: noisier than any gyro in deg/s, so counts"
        ratio, tilt = turning
        # The accel-still stretches tilt: the gyro's rate across gravity per tilt rate is
        # the unit's scale to rad/s (1, 57.3, or a counts sensitivity of hundreds or more).
        moving = (f"{figures}, but the accel-still stretches tilt at {math.degrees(tilt):.2g}"
                  f" °/s, and the gyro reads {ratio:.3g} per rad/s of it")
        for unit, per_rad in (("rad/s", 1.0), ("deg/s", 180 / math.pi)):
            if 0.5 < ratio / per_rad < 2.0:
                return unit, f"{moving}: {unit}, turning, not noise"
        if ratio > MIN_COUNTS_PER_RAD_S:
            return "counts", f"{moving}: counts"
        return "unknown", f"{moving}: no unit"
    if peak > MAX_RAD_S_LEVEL or density > RAD_DEG_NOISE_DENSITY:
        return "deg/s", (f"{figures}: deg/s (in rad/s, {math.degrees(peak):.3g} °/s of bias and "
                         f"{math.degrees(density):.2g} °/s/√Hz of noise)")
    return "rad/s", f"{figures}: rad/s"


#: The fewest counts per rad/s of a MEMS gyro (16.4 LSB per °/s at ±2000 °/s is 940), halved.
MIN_COUNTS_PER_RAD_S = 450.0
#: Blocks over which the tilt of the accel-still stretches is read (0.5 s at 100 Hz).
TILT_LAG_BLOCKS = 5
#: The tilt rate must be this many times what the accel's own noise would show (a still
#: device shows about 1).
TILT_SIGNIFICANCE = 3.0


def _still_turn(blocks: Blocks, still: np.ndarray, rate_hz: float
                ) -> tuple[float, float] | None:
    """(gyro rate across gravity per rad/s of tilt, median tilt rate in rad/s) of the
    accel-still stretches, or None when they do not tilt beyond the accel's noise.

    A hand-held hold can turn slowly enough for the accelerometer's variance to call it still:
    its gravity direction then turns at ω (rad/s) while the gyro reads k·ω across gravity, k
    the gyro's raw units per rad/s. Over ``TILT_LAG_BLOCKS`` the direction's change of still
    pairs gives ω; the block means' own scatter (accel variance / n) gives the tilt that noise
    alone would show.
    """
    gyro = blocks.gyro_mean
    lag = TILT_LAG_BLOCKS
    full = still & (blocks.n == blocks.length)
    pair = full[:-lag] & full[lag:]
    if gyro is None or np.count_nonzero(pair) < 10:
        return None
    norm = np.linalg.norm(blocks.mean, axis=1, keepdims=True)
    up = blocks.mean / norm
    seconds = lag * blocks.length / rate_hz
    tilt = np.arccos(np.clip(np.sum(up[:-lag] * up[lag:], axis=1), -1.0, 1.0))[pair] / seconds
    # Per-component direction noise of one block mean; a 2-D difference of two has median
    # 1.177·√2 of it (Rayleigh).
    sigma = np.sqrt(np.sum(blocks.m2, axis=1) / 3 / np.maximum(blocks.n - 1, 1)
                    / blocks.n) / norm[:, 0]
    noise = 1.177 * math.sqrt(2) * float(stats.median(sigma[:-lag][pair])) / seconds
    measured = float(stats.median(tilt))
    if not measured > TILT_SIGNIFICANCE * noise:
        return None
    rate = math.sqrt(measured**2 - noise**2)  # the noise adds to the tilt in quadrature
    level = stats.median(gyro[full], axis=0)
    sums = np.cumsum(np.vstack([np.zeros(3), gyro - level]), axis=0)
    mean = (sums[lag:] - sums[:-lag])[:len(pair)][pair] / lag
    across = mean - np.sum(mean * up[:-lag][pair], axis=1, keepdims=True) * up[:-lag][pair]
    return float(stats.median(np.linalg.norm(across, axis=1))) / rate, rate


def detect(blocks: Blocks, *, timed: bool, rate_hz: float | None,
           settings: DetectorSettings = DEFAULT_SETTINGS, gyro_units: str = "auto") -> Detection:
    """Find static poses in a reduced recording.

    Parameters
    ----------
    blocks : Blocks
        From :class:`BlockAccumulator`, the gyro in its raw units.
    timed : bool
        Whether the log has a time column (durations in settings are then seconds).
    rate_hz : float or None
        Sample rate; None for a log without time.
    gyro_units : {'auto', 'rad/s', 'deg/s', 'counts'}
        Unit of the raw gyro; 'auto' recognises it (:func:`recognise_gyro_units`). With 'counts'
        (or a unit not recognised) the gate is unit-free.
    """
    if gyro_units not in GYRO_UNITS:
        raise InputError(f"Unknown gyro units {gyro_units!r}: give one of {', '.join(GYRO_UNITS)}.")
    length = blocks.length
    if not timed or not rate_hz:
        half = max(1, settings.window_samples_untimed // 2)
        return _detect_untimed(blocks, _window_stats(blocks, half)[2], half, settings)
    window_samples = window_samples_of(rate_hz, settings)
    settle_blocks = int(round(settings.settle_s * rate_hz / length))
    min_samples = settings.min_pose_s * rate_hz
    half, wmean, wvar, full, ratio, reference = _still_windows(blocks, rate_hz, settings)
    threshold = ratio * reference
    still = full & (wvar < threshold)
    near_still = full & (wvar < NOISY_WINDOW_RATIO * threshold)

    quiet = np.ones(len(still), dtype=bool)
    rejected: list[Rejection] = []
    gate = None
    if blocks.gyro_mean is not None:
        gate = _gyro_gate(blocks, wmean, still, near_still, full, half, rate_hz, gyro_units,
                          settings, creep_samples=max(min_samples, 3 * window_samples))
        quiet = gate.quiet
        rejected.extend(gate.rejected)

    kept, short = _held(blocks, still & quiet, settle_blocks, min_samples, window_samples)
    vetoed: list[tuple[int, int]] = []
    if gate is not None:
        # A gyro-gated run lies inside the accel-only run it came from.
        vetoed = [(a, b) for a, b in _held(blocks, still, settle_blocks, min_samples,
                                            window_samples)[0]
                  if not any(first < b and last > a for first, last in kept)]
    candidates = _noisier_holds(blocks, near_still & quiet, kept, settle_blocks, min_samples,
                                threshold)
    noisy = []
    for (first, last), reason in zip(candidates, _spoiled(blocks, candidates, wvar,
                                                          settings.creep_deg), strict=True):
        reason = reason or _unsteady(blocks, first, last, 2 * half + 1, settings.false_alarm)
        if not reason:
            noisy.append((first, last))
        elif not _overlaps((first, last), kept):
            # With pieces of it still enough for the ordinary detector, those pieces serve.
            rejected.append(_rejection(blocks, first, last, reason + _noisier_figures(
                blocks, first, last, reference)))
    kept = [run for run in kept if not _overlaps(run, noisy)]
    too_short = sum(not _overlaps(run, noisy) for run in short)

    groups: list[list[tuple[int, int]]] = []
    for (first, last), reason in zip(kept, _spoiled(blocks, kept, wvar, settings.creep_deg),
                                     strict=True):
        if reason:
            rejected.append(_rejection(blocks, first, last, reason))
        elif groups and _same_orientation(blocks, groups[-1], (first, last),
                                          3 * (2 * half + 1)):
            groups[-1].append((first, last))
        else:
            groups.append([(first, last)])
    poses = [_pose(blocks, group) for group in groups]
    noisy_groups: list[list[tuple[int, int]]] = []
    for run in noisy:
        if noisy_groups and _same_orientation(blocks, noisy_groups[-1], run, 3 * (2 * half + 1)):
            noisy_groups[-1].append(run)
        else:
            noisy_groups.append([run])
    poses += [dataclasses.replace(_pose(blocks, group), own_noise=True) for group in noisy_groups]
    poses.sort(key=lambda pose: pose.start)
    rejected.sort(key=lambda rejection: rejection.t_start)
    return Detection(poses=poses, rejected=rejected, threshold=threshold,
                     noise_reference=reference, timed=timed, rate_hz=rate_hz,
                     sample_count=int(blocks.n.sum()),
                     gyro_bias=None if gate is None else gate.bias_rad_s,
                     too_short=too_short,
                     gyro_units=None if gate is None else gate.units,
                     gyro_units_recognised=None if gate is None else gate.recognised,
                     gyro_units_reason="" if gate is None else gate.reason,
                     gyro_level=None if gate is None else gate.level,
                     gyro_vetoed=len(vetoed),
                     gyro_vetoed_s=sum(float(blocks.t_end[b - 1] - blocks.t_start[a])
                                       for a, b in vetoed),
                     gyro_vetoed_deg_s=_vetoed_turn(gate, vetoed),
                     gyro_gate_deg_s=math.degrees(settings.gyro_gate_rad_s),
                     gyro_units_given=gyro_units != "auto")


def _vetoed_turn(gate: _GyroGate | None, vetoed: list[tuple[int, int]]) -> float:
    """Median rate across gravity over the vetoed stretches, °/s (NaN when unit-free)."""
    if gate is None or gate.turn_deg_s is None or not vetoed:
        return math.nan
    return float(stats.median(np.concatenate([gate.turn_deg_s[a:b] for a, b in vetoed])))


def _held(blocks: Blocks, static: np.ndarray, settle_blocks: int, min_samples: float,
          window_samples: float) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Runs of static blocks trimmed by the settling, [first, last): those long enough to be
    poses, and the holds too short to use."""
    kept, short = [], []
    for first, last in _runs(static):
        # A block is static when the window centred on it is: the run already excludes the
        # half window next to motion; trim the settling on top.
        held = int(blocks.n[first:last].sum())
        trimmed = first + settle_blocks, last - settle_blocks
        n = int(blocks.n[trimmed[0]:trimmed[1]].sum()) if trimmed[1] > trimmed[0] else 0
        if n >= min_samples:
            kept.append(trimmed)
        elif held >= 0.3 * window_samples:
            # A run starts half a window into the hold and ends half a window before its end:
            # still that long beyond the window, it was a hold too short to use, not a pause.
            short.append((first, last))
    return kept, short


def _overlaps(run: tuple[int, int], others: list[tuple[int, int]]) -> bool:
    return any(first < run[1] and last > run[0] for first, last in others)


def _noisier_holds(blocks: Blocks, relaxed: np.ndarray, kept: list[tuple[int, int]],
                   settle_blocks: int, min_samples: float,
                   threshold: float) -> list[tuple[int, int]]:
    """Stretches that may be holds noisier than the still noise, [first, last) of blocks.

    A run of ``relaxed`` windows (quiet gyro, variance under NOISY_WINDOW_RATIO times the
    threshold), trimmed and long enough to be a pose, of which the ordinary poses cover less
    than half, and whose variance trace exceeds the window threshold: noisier than a still
    window may be. Ordinary holds are covered almost whole, and a stretch no noisier than
    they are (a piece of a knocked hold) is left to the ordinary detector, so ordinary holds
    never switch to their own noise.
    """
    found = []
    for first, last in _runs(relaxed):
        first, last = first + settle_blocks, last - settle_blocks
        if last <= first:
            continue
        n = float(blocks.n[first:last].sum())
        if n < min_samples:
            continue
        covered = sum(float(blocks.n[max(a, first):min(b, last)].sum())
                      for a, b in kept if a < last and b > first)
        if covered < 0.5 * n and _scatter(blocks, first, last)[2].sum() > threshold:
            found.append((int(first), int(last)))
    return found


def _scatter(blocks: Blocks, first: int, last: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Samples, mean (3,) and per-axis sample variance (3,) of blocks [first, last)."""
    n = blocks.n[first:last].astype(float)
    means = blocks.mean[first:last]
    total = n.sum()
    mean = (n[:, None] * means).sum(axis=0) / total
    m2 = blocks.m2[first:last].sum(axis=0) + (n[:, None] * (means - mean) ** 2).sum(axis=0)
    return total, mean, m2 / max(total - 1, 1)


def _rejection(blocks: Blocks, first: int, last: int, reason: str) -> Rejection:
    return Rejection(t_start=float(blocks.t_start[first]), t_end=float(blocks.t_end[last - 1]),
                     reason=reason, mean=_scatter(blocks, first, last)[1])


def _unsteady(blocks: Blocks, first: int, last: int, window_blocks: int,
              false_alarm: float) -> str:
    """Why the scatter of blocks [first, last) is not that of a device at rest ('' when it is).

    Two tests, each at ``false_alarm`` with one axis's degrees of freedom (the conservative
    case, as in the detector's threshold):

    - steady: the stretch is cut into window-long segments; each segment's variance trace,
      against the stretch's pooled one, must lie within the χ² variance-ratio quantiles
      (Bonferroni over the segments). A push or settling shows as a segment far louder (or
      the rest far quieter) than the stretch;
    - not wandering: the scatter of the pose's batch means (≈20 batches), as a per-sample
      variance, against the sample variance must stay under the χ²(batches − 1) ratio
      quantile. White noise gives a ratio near 1; a hand moving the device back and forth
      moves the batch means far more than the samples scatter.
    """
    pose = _pose(blocks, [(first, last)])
    wander = float(pose.batch_variance.sum() / max(pose.variance.sum(), 1e-300))
    if wander > stats.chi2_ratio_quantile(max(pose.batch_dof, 2), false_alarm):
        return (f"moving: the mean wanders beyond the noise (batch means scatter {wander:.1f}x "
                "the samples)")
    count = last - first
    parts = max(2, count // window_blocks)
    edges = first + (np.arange(parts + 1) * count) // parts
    traces, dofs = np.empty(parts), np.empty(parts)
    for k in range(parts):
        n, _, variance = _scatter(blocks, int(edges[k]), int(edges[k + 1]))
        traces[k], dofs[k] = variance.sum(), max(n - 1, 2)
    ratios = traces / max(float(np.sum(dofs * traces) / dofs.sum()), 1e-300)
    p = false_alarm / parts
    high = np.array([stats.chi2_ratio_quantile(d, p) for d in dofs])
    low = np.array([max(stats.chi2_ratio_quantile(d, 1 - p), 0.0) for d in dofs])
    if np.all((ratios <= high) & (ratios >= low)):
        return ""
    return (f"unsteady: the accel scatter varied {ratios.max() / max(ratios.min(), 1e-300):.1f}x "
            "within the stretch (moving, not held)")


def _noisier_figures(blocks: Blocks, first: int, last: int, reference: float) -> str:
    """' (a hold noisier than the rest: accel SD … against … still, … s)'."""
    variance = _scatter(blocks, first, last)[2]
    return (f" (a hold noisier than the rest: accel SD {math.sqrt(variance.sum() / 3):.3g} "
            f"against {math.sqrt(reference / 3):.3g} in the still windows, "
            f"{float(blocks.t_end[last - 1] - blocks.t_start[first]):.1f} s)")


def _still_windows(blocks: Blocks, rate_hz: float | None, settings: DetectorSettings
                   ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """The detector's windows: half-width in blocks, window means (B, 3), variance traces (B,),
    which windows are complete, the χ² ratio threshold and the still-noise reference."""
    half = max(1, int(round(window_samples_of(rate_hz, settings) / blocks.length)) // 2)
    nw, wmean, wvar = _window_stats(blocks, half)
    full = nw >= 0.9 * (2 * half + 1) * blocks.length
    ratio = stats.chi2_ratio_quantile(max(nw.max() - 1, 2.0), settings.false_alarm)
    return half, wmean, wvar, full, ratio, _noise_reference(blocks, wvar, full, ratio, settings)


def _noise_reference(blocks: Blocks, wvar: np.ndarray, full: np.ndarray, ratio: float,
                     settings: DetectorSettings) -> float:
    """Median variance trace of the still windows, iterated from the quietest tenth."""
    floor = float(np.sum(blocks.quantum**2) / 4 + 3 * settings.accel_noise**2)
    candidates = wvar[full]
    if not len(candidates):
        raise InputError(f"The recording ({blocks.t_end[-1] - blocks.t_start[0]:g} s long) is "
                         "shorter than one detection window: record longer holds or give a "
                         f"shorter {option('window')}.")
    reference = max(stats.quantile(candidates, 0.1), floor, 1e-300)
    for _ in range(5):
        still = candidates[candidates < ratio * reference]
        if not len(still):
            break
        reference = max(float(stats.median(still)), floor, 1e-300)
    return reference


def window_samples_of(rate_hz: float | None, settings: DetectorSettings) -> float:
    """Detector window in samples."""
    return settings.window_s * rate_hz if rate_hz else settings.window_samples_untimed


#: Windows whose median :func:`_detect_untimed` takes at once.
MEDIAN_ROWS = 1 << 16


def _detect_untimed(blocks: Blocks, wvar: np.ndarray, half: int,
                    settings: DetectorSettings) -> Detection:
    """Split a log without time, whose samples are all declared static, at its pose changes.

    Such a file is a concatenation of still poses, so no sample is judged by its
    noise level (hand-held poses are noisier, not moving); a pose change is a step between
    consecutive samples far larger than the local step size (6× the median step over the
    surrounding window, which adapts to poses of different noise).
    """
    samples = blocks.mean
    step = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    width = 2 * half + 1
    padded = np.pad(step, (half, half), mode="edge")
    # The median of each window, MEDIAN_ROWS windows at a time: all at once copies
    # ``width`` floats per row (170 MB for a million rows).
    windows = np.lib.stride_tricks.sliding_window_view(padded, width)
    local = np.concatenate([stats.median(windows[first:first + MEDIAN_ROWS], axis=1)
                            for first in range(0, len(windows), MEDIAN_ROWS)] or [np.empty(0)])
    floor = math.sqrt(float(np.sum(blocks.quantum**2)) + 3 * settings.accel_noise**2)
    jumps = np.flatnonzero(step > np.maximum(6 * local, 3 * floor))
    edges = np.concatenate([[0], jumps + 1, [len(samples)]])
    trim = 2
    runs = [(int(first) + trim, int(last) - trim) for first, last in zip(edges[:-1], edges[1:],
                                                                         strict=True)
            if last - first - 2 * trim >= settings.min_samples_untimed]
    poses, rejected = [], []
    for (first, last), reason in zip(runs, _spoiled(blocks, runs, wvar, settings.creep_deg),
                                     strict=True):
        if reason:
            rejected.append(_rejection(blocks, first, last, reason))
        else:
            poses.append(_pose(blocks, [(first, last)]))
    reference = float(stats.median(wvar))
    return Detection(poses=poses, rejected=rejected, threshold=float("nan"),
                     noise_reference=reference, timed=False, rate_hz=None,
                     sample_count=int(blocks.n.sum()))


#: Row lags over which an untimed log's motions are looked for (at most half the shortest
#: untimed pose, so that one pose change spans at most ``lag`` moving differences).
_MOTION_LAGS = (1, 3, 7, 15)
#: A difference over a lag "moves" beyond this many times the quietest quarter's level.
_MOTION_OVER_QUIET = 6.0


def motion_stretches(samples: np.ndarray, floor: float = 0.0) -> int:
    """How many stretches of an untimed log move smoothly from row to row: the motions
    between the holds of a continuous recording (its time left out), 0 for a concatenation of
    still poses.

    In a concatenation a pose change is one jump, so the readings' difference over ``lag``
    rows is above noise for exactly ``lag`` consecutive rows around it; in a continuous
    recording the reading turns over many rows, and that run is longer than the motion. Over
    each lag of ``_MOTION_LAGS`` (a fast log moves little from one row to the next), a run of
    more than twice ``lag`` + 5 moving differences counts; repeated rows (a logger faster than
    its sensor) are dropped first. ``floor``: the differences' noise floor, raw units (the
    quantisation).
    """
    x = samples[np.r_[True, np.any(np.diff(samples, axis=0) != 0, axis=1)]]
    found = 0
    for lag in _MOTION_LAGS:
        if len(x) <= 4 * lag:
            break
        moved = np.linalg.norm(x[lag:] - x[:-lag], axis=1)
        quiet = max(stats.quantile(moved, 0.25), floor, 1e-300)
        edges = np.flatnonzero(np.diff(np.r_[0, (moved > _MOTION_OVER_QUIET * quiet), 0]))
        found = max(found, int(np.sum(edges[1::2] - edges[::2] >= 2 * lag + 5)))
    return found


class _GyroGate(NamedTuple):
    units: str  #: the unit the gate used
    recognised: str
    reason: str
    quiet: np.ndarray  #: (B,) windows the gyro lets through
    turn_deg_s: np.ndarray | None  #: (B,) rate across gravity, °/s; None when unit-free
    level: np.ndarray  #: still level, raw units, (3,)
    bias_rad_s: np.ndarray | None
    rejected: list[Rejection]


def _gyro_gate(blocks: Blocks, wmean: np.ndarray, still: np.ndarray, near_still: np.ndarray,
               full: np.ndarray, half: int, rate_hz: float, units: str,
               settings: DetectorSettings, *, creep_samples: float) -> _GyroGate:
    """Which windows the gyro lets through, and the creep it names.

    ``still`` (B,) are the accel-still windows, ``near_still`` those under NOISY_WINDOW_RATIO
    times the threshold. In rad/s and deg/s, each window's turn rate perpendicular to the
    measured gravity direction (still level removed) must stay under ``gyro_gate_rad_s``. In
    counts or an unknown unit no rate in rad/s exists: the perpendicular rate, divided by the
    robust scatter of the still windows' rates about their level (floored at half an LSB, under
    which rounding cannot be told from turning), is ~χ²(2)-distributed squared on a still
    device, and must stay under the χ²(2) quantile at ``false_alarm``, √(−2 ln p) (4.8 at
    1e-5).
    """
    recognised, reason = recognise_gyro_units(blocks, still, rate_hz)
    used = recognised if units == "auto" else units
    gyro = blocks.gyro_mean
    assert gyro is not None

    def rows(lo: int, hi: int) -> list[np.ndarray]:
        n = blocks.n[lo:hi].astype(float)
        return [n[:, None] * gyro[lo:hi], n]

    rate = np.empty(gyro.shape)
    for a, b, (sums, n) in _centred_pieces(len(gyro), half, rows):
        rate[a:b] = sums / n[:, None]
    level = stats.median(rate[still], axis=0) if np.any(still) else stats.median(rate, axis=0)

    def perpendicular(v: np.ndarray) -> np.ndarray:
        """|v| across the window's gravity direction, (B,), in pieces of PIECE_BLOCKS."""
        out = np.empty(len(v))
        for a in range(0, len(v), PIECE_BLOCKS):
            w, g = v[a:a + PIECE_BLOCKS], wmean[a:a + PIECE_BLOCKS]
            up = g / np.linalg.norm(g, axis=1, keepdims=True)
            out[a:a + PIECE_BLOCKS] = np.linalg.norm(w - np.sum(w * up, axis=1, keepdims=True)
                                                     * up, axis=1)
        return out

    rejected = []
    per_unit = GYRO_RAD_S_PER_UNIT.get(used)
    if per_unit is not None:
        rate -= level  # the still level removed, in place: a copy is 24 MB at 10^7 rows
        rate *= per_unit
        turn = perpendicular(rate)
        moving = turn > settings.gyro_gate_rad_s
        # Turning slowly for longer than a move takes (moves last a few seconds at tens of
        # °/s; a small one can be slow) is creep: name it, whether or not the accelerometer's
        # variance noticed.
        slow = full & moving & (turn < math.radians(5.0))
        for first, last in _runs(slow):
            if int(blocks.n[first:last].sum()) >= creep_samples:
                rejected.append(_rejection(
                    blocks, first, last,
                    f"creep: the gyro shows turning at "
                    f"{math.degrees(float(stats.median(turn[first:last]))):.2f} °/s about a "
                    "horizontal axis"))
    else:
        rate -= level
        deviation = rate
        reference = deviation[still] if np.count_nonzero(still) >= 10 else deviation
        spread = 1.4826 * stats.median(np.abs(reference), axis=0)
        scatter = max(float(np.sqrt(np.mean(spread**2))),
                      float(np.max(blocks.gyro_quantum)) / 2, 1e-300)
        z = perpendicular(deviation) / scatter
        moving = z > math.sqrt(-2.0 * math.log(settings.false_alarm))
        # Without a rate in °/s, moves and creep differ by what the accelerometer sees: a
        # stretch it calls nearly still (a move's variance is thousands of times the noise)
        # in which the gyro turns is creep.
        for first, last in _runs(near_still & moving):
            if int(blocks.n[first:last].sum()) >= creep_samples:
                rejected.append(_rejection(
                    blocks, first, last,
                    f"creep: the gyro shows turning about a horizontal axis at "
                    f"{float(stats.median(z[first:last])):.0f}x its still scatter (gyro in "
                    f"{used}: no rate in °/s)"))
    return _GyroGate(units=used, recognised=recognised, reason=reason, quiet=~moving,
                     turn_deg_s=None if per_unit is None else np.degrees(turn),
                     level=level, bias_rad_s=None if per_unit is None else level * per_unit,
                     rejected=rejected)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[first, last) of every run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _spoiled(blocks: Blocks, runs: list[tuple[int, int]], wvar: np.ndarray,
             creep_deg: float) -> list[str]:
    """Why each still run [first, last) of blocks cannot serve as a pose ('' when it can).

    All runs at once: extremes by reduceat, the means of each run's first and last thirds by
    cumulative sums.
    """
    if not runs:
        return []
    firsts, lasts = np.array(runs).T
    # Run by run: reduceat over every block needed a copy of the extremes (48 MB at 10^7 rows).
    low = np.array([blocks.low[first:last].min(axis=0) for first, last in runs])
    high = np.array([blocks.high[first:last].max(axis=0) for first, last in runs])
    rail_low, rail_high = blocks.low.min(axis=0), blocks.high.max(axis=0)
    # On its rail an axis stops moving while the others keep their noise; a quantised sensor
    # quieter than its LSB holds still on every axis, and is not saturated for that.
    still = high - low <= 0
    stuck = (still & ((high >= rail_high) | (low <= rail_low)) & (rail_high - rail_low > 0)
             & ~np.all(still, axis=1, keepdims=True))
    n = blocks.n.astype(float)
    cn = np.concatenate([[0.0], np.cumsum(n)])
    weighted = blocks.mean - blocks.mean[0]
    weighted *= n[:, None]
    cs = np.zeros((len(n) + 1, 3))  # the cumulative sum written in place, not joined after
    np.cumsum(weighted, axis=0, out=cs[1:])
    del weighted
    cv = np.concatenate([[0.0], np.cumsum(wvar)])
    third = (lasts - firsts) // 3
    head = np.minimum(firsts + np.maximum(third, 1), lasts)
    tail = np.maximum(lasts - np.maximum(third, 1), firsts)
    a = (cs[head] - cs[firsts]) / (cn[head] - cn[firsts])[:, None] + blocks.mean[0]
    b = (cs[lasts] - cs[tail]) / (cn[lasts] - cn[tail])[:, None] + blocks.mean[0]
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    drift_deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    noise = np.sqrt((cv[lasts] - cv[firsts]) / (lasts - firsts))
    significant = np.linalg.norm(a - b, axis=1) > 5 * noise * np.sqrt(2 / (cn[head] - cn[firsts]))
    creeping = (third >= 2) & (drift_deg > creep_deg) & significant
    reasons = []
    for k in range(len(runs)):
        if np.any(stuck[k]):
            axes = ", ".join("xyz"[i] for i in np.flatnonzero(stuck[k]))
            reasons.append(f"saturated: axis {axes} sits on its range limit")
        elif creeping[k]:
            reasons.append(f"creep: the accel direction drifted {drift_deg[k]:.1f}° during "
                           "the pose")
        else:
            reasons.append("")
    return reasons


def _same_orientation(blocks: Blocks, group: list[tuple[int, int]], run: tuple[int, int],
                      max_gap_blocks: int) -> bool:
    """Whether a still run continues the previous pose after a short interruption.

    The interruption may last up to three windows (a knock, then settling). Counting both
    halves of an interrupted hold as two poses would flatter the pose count,
    the coverage and the leave-one-out validation (leaving one half out does not leave the
    orientation out).
    """
    if run[0] - group[-1][1] > max_gap_blocks:
        return False
    before, after = _pose(blocks, group), _pose(blocks, [run])
    standard_error = np.sqrt(before.batch_variance / before.n + after.batch_variance / after.n)
    return bool(np.all(np.abs(before.mean - after.mean) <= 5 * standard_error))


def _pose(blocks: Blocks, ranges: list[tuple[int, int]]) -> Pose:
    """Pose statistics from block ranges [first, last); batch means (≈20 batches per pose)
    capture coloured noise."""
    index = np.concatenate([np.arange(first, last) for first, last in ranges])
    n = blocks.n[index].astype(float)
    means = blocks.mean[index]
    total = n.sum()
    mean = (n[:, None] * means).sum(axis=0) / total
    m2 = blocks.m2[index].sum(axis=0) + (n[:, None] * (means - mean) ** 2).sum(axis=0)
    variance = m2 / max(total - 1, 1)
    count = len(index)
    per_batch = max(1, count // 20)
    batches = count // per_batch
    if batches >= 3:
        cut = batches * per_batch
        bn = n[:cut].reshape(batches, per_batch).sum(axis=1)
        bm = (n[:cut, None] * means[:cut]).reshape(batches, per_batch, 3).sum(axis=1) / bn[:, None]
        bmean = (bn[:, None] * bm).sum(axis=0) / bn.sum()
        batch_variance = (bn[:, None] * (bm - bmean) ** 2).sum(axis=0) / (batches - 1)
        dof = batches - 1
    else:
        batch_variance, dof = variance, int(total - 1)
    first, last = ranges[0][0], ranges[-1][1]
    spans = tuple((float(blocks.t_start[a]), float(blocks.t_end[b - 1])) for a, b in ranges)
    return Pose(start=int(blocks.start[first]), end=int(blocks.end[last - 1]),
                t_start=float(blocks.t_start[first]), t_end=float(blocks.t_end[last - 1]),
                n=int(total), mean=mean, variance=variance,
                batch_variance=batch_variance, batch_dof=int(dof), spans=spans)


#: A given interval whose scatter exceeds the log's still noise this many times moved.
MOVING_SCATTER_RATIO = 10.0


def poses_from_intervals(blocks: Blocks, intervals: Iterable[tuple[float, float]], *,
                         rate_hz: float | None = None,
                         settings: DetectorSettings = DEFAULT_SETTINGS) -> list[Pose]:
    """Poses over given [start, end] intervals (the ``--intervals`` option), checked: no
    overlaps, inside the log, and still (scatter under ten times the log's still noise)."""
    ordered = sorted(intervals)
    for (a0, a1), (b0, b1) in zip(ordered, ordered[1:], strict=False):
        if b0 < a1:
            raise InputError(f"The intervals [{a0}, {a1}] and [{b0}, {b1}] overlap: each sample "
                             "may serve one pose only.")
    first_t, last_t = float(blocks.t_start[0]), float(blocks.t_end[-1])
    poses = []
    for t0, t1 in ordered:
        if t0 < first_t or t1 > last_t:
            raise InputError(f"The interval [{t0:.6f}, {t1:.6f}] reaches outside the log "
                             f"[{first_t:.6f}, {last_t:.6f}].")
        inside = np.flatnonzero((blocks.t_start >= t0) & (blocks.t_end <= t1))
        if len(inside) == 0:
            raise InputError(
                f"The interval [{t0}, {t1}] holds no complete block of samples.")
        pose = _pose(blocks, [(int(inside[0]), int(inside[-1]) + 1)])
        if pose.n < 2:
            raise InputError(f"The interval [{t0}, {t1}] holds a single sample: a pose needs "
                             "at least two, whose scatter gives its noise (for one sample per "
                             f"orientation, use {option('points')}).")
        poses.append(pose)
    still = _still_windows(blocks, rate_hz, settings)[5]
    for pose in poses:
        scatter = float(pose.variance.sum()) / still
        if scatter > MOVING_SCATTER_RATIO:
            raise InsufficientDataError(
                f"The interval [{pose.t_start:g}, {pose.t_end:g}] is not still: its accel "
                f"scatter is {scatter:.0f}x the log's still noise. Give intervals in which the "
                "device was at rest.")
    return poses


def pooled_noise(poses: list[Pose], floor: np.ndarray | float = 0.0) -> np.ndarray:
    """Per-sample accel variance per axis, pooled over poses (median, robust to a bad pose).

    The median of χ²(ν)/ν is ≈ (1 − 2/(9ν))³; dividing by it makes the pool unbiased.
    ``floor`` (raw units²) keeps a quantised sensor quieter than its LSB from claiming no
    noise at all: rounding alone has variance q²/12. Poses weighted by their own noise
    (``own_noise``) are left out of the pool unless every pose is one.
    """
    ordinary = [p for p in poses if not p.own_noise] or poses
    values = np.array([p.batch_variance for p in ordinary])
    dof = float(stats.median(np.array([p.batch_dof for p in ordinary])))
    pooled = stats.median(values, axis=0) / (1 - 2 / (9 * dof)) ** 3
    pooled = np.maximum(pooled, floor)
    if not np.all(pooled > 0):
        raise InsufficientDataError(
            "The static poses show no noise at all on some axis, so no uncertainty can be "
            f"estimated: give the sensor's noise per sample with {option('accel_noise')}.")
    return pooled


def pose_mean_variance(poses: list[Pose], noise_per_sample: np.ndarray) -> np.ndarray:
    """Variance of each pose's mean per axis, raw units², shape (N, 3), for the fit.

    ``noise_per_sample`` (3,) is the pooled noise (:func:`pooled_noise`): ordinary poses get
    it over their sample count; a noisier hold (``own_noise``) gets its own batch variance over
    its sample count, never less than the pooled noise.
    """
    noise = np.asarray(noise_per_sample, dtype=float)
    return np.array([(np.maximum(p.batch_variance, noise) if p.own_noise else noise) / p.n
                     for p in poses]).reshape(len(poses), 3)
