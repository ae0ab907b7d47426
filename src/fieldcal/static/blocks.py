"""A recording reduced to blocks, and sums over windows of them.

The recording is reduced to fixed-length blocks of samples (count, mean, sum of squared
deviations, min, max per axis, mean of every other triad), chunk by chunk, so a long log
is detected in memory proportional to its duration divided by the block length, not to
its sample count. The detector's window statistics are sums over centred stretches of blocks.
"""

from __future__ import annotations

import math
import mmap
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from fieldcal.errors import InsufficientDataError

#: The key of the per-block mean temperature (°C, shape (B, 1)) in ``Blocks.means``.
TEMPERATURE = "temperature"


@dataclass(frozen=True, kw_only=True, eq=False)
class Blocks:
    """Per-block statistics of a recording; B blocks of ``length`` samples (the last may be short).

    ``start``/``end`` are sample indices [start, end); ``t_start``/``t_end`` are seconds (or
    sample indices for a log without time). The "accel" arrays are those of the triad the
    detector works on (the accelerometer, or without one the magnetometer), raw units,
    sensor frame.
    """

    length: int  #: samples per block
    start: np.ndarray  #: (B,) first sample index of each block
    end: np.ndarray  #: (B,) one past its last sample index
    t_start: np.ndarray  #: (B,) time of its first sample, s (sample index without time)
    t_end: np.ndarray  #: (B,) time of its last sample
    n: np.ndarray  #: (B,) samples in each block
    mean: np.ndarray  #: (B, 3) accel mean, raw units
    m2: np.ndarray  #: (B, 3) sum of squared deviations from that mean, raw units²
    low: np.ndarray  #: (B, 3) lowest accel reading, raw units
    high: np.ndarray  #: (B, 3) highest accel reading, raw units
    #: Per-block mean of every other triad (gyro, mag), raw units, shape (B, 3) each; and of
    #: the temperature (``TEMPERATURE``), °C, shape (B, 1), when the recording has one.
    means: Mapping[str, np.ndarray]
    quantum: np.ndarray  #: estimated LSB per axis (0 when not quantised)
    gyro_quantum: np.ndarray = field(default_factory=lambda: np.zeros(3))  #: gyro LSB per axis
    gyro_integer: bool = False  #: every gyro reading looked at is a whole number
    #: Per-block sum of squared deviations from ``means`` of the other triads asked for
    #: (:class:`BlockAccumulator`'s ``spread``), raw units², shape (B, 3) each.
    m2s: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def gyro_mean(self) -> np.ndarray | None:
        """Per-block gyro mean, raw units, (B, 3); None without a gyro."""
        return self.means.get("gyro")


class BlockAccumulator:
    """Reduce a recording fed in chunks to :class:`Blocks` of ``length`` samples.

    One triad (the accelerometer) gets the full statistics the detector tests; every other
    triad fed (gyro, mag) gets its per-block mean, and those named in ``spread`` the sum of
    squared deviations from it too (a hold's noise, from its blocks).
    """

    def __init__(self, length: int, spread: tuple[str, ...] = ()) -> None:
        self.length = length
        self._spread = spread
        #: Each spread triad's first sample: its sums are of deviations from it.
        self._others_reference: dict[str, np.ndarray] = {}
        self._columns: dict[str, _Column] = {}
        self._blocks = 0
        self._carry: tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]] | None = None
        self._offset = 0
        # The first GRID_ROWS rows of the accelerometer and the gyro, however they were split.
        self._heads: dict[str, list[np.ndarray]] = {"accel": [], "gyro": []}
        self._head_rows = 0
        #: The log's first accelerometer sample: every block's sums are of deviations from it.
        self._reference: np.ndarray | None = None
        self.sample_count = 0

    def feed(self, t: np.ndarray, accel: np.ndarray,
             others: Mapping[str, np.ndarray] | None = None) -> None:
        """Add samples; ``t`` shape (n,), ``accel`` (n, 3), ``others`` name -> (n, 3)."""
        others = dict(others or {})
        if self._head_rows < GRID_ROWS and len(accel):
            take = GRID_ROWS - self._head_rows
            self._heads["accel"].append(accel[:take].copy())
            if "gyro" in others:
                self._heads["gyro"].append(others["gyro"][:take].copy())
            self._head_rows += min(take, len(accel))
        if self._reference is None and len(accel):
            self._reference = accel[0].copy()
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
        assert self._reference is not None
        deviation = accel - self._reference
        total = np.add.reduceat(deviation, starts, axis=0)
        mean = total / size
        m2 = np.add.reduceat(deviation * deviation, starts, axis=0) - total * mean
        part = {
            "start": self._offset + starts,
            "t_start": t[starts], "t_end": t[starts + size - 1],
            "n": np.full(len(starts), size), "mean": mean + self._reference,
            "m2": np.maximum(m2, 0.0),
            "low": np.minimum.reduceat(accel, starts, axis=0),
            "high": np.maximum.reduceat(accel, starts, axis=0),
        }
        for name, values in others.items():
            part[f"mean:{name}"] = np.add.reduceat(values, starts, axis=0) / size
            if name in self._spread:
                reference = self._others_reference.setdefault(name, values[0].copy())
                deviation = values - reference
                total = np.add.reduceat(deviation, starts, axis=0)
                part[f"m2:{name}"] = np.maximum(
                    np.add.reduceat(deviation * deviation, starts, axis=0) - total * total / size,
                    0.0)
        self._append(part)
        self._offset += len(t)
        self.sample_count += len(t)

    def finish(self) -> Blocks:
        """Close the last (short) block and return the blocks.

        Returns
        -------
        Blocks

        Raises
        ------
        InsufficientDataError
            No samples were fed.
        """
        if self._carry is not None:
            ct, ca, co = self._carry
            self._carry = None
            self._add(ct, ca, co)
        return self.snapshot()

    def snapshot(self) -> Blocks:
        """Return the whole blocks so far, leaving the accumulator open to more samples.

        What :meth:`finish` returns without the short block it closes: the live session
        (``fieldcal live``) detects on the blocks of a stream while it goes on. The arrays are
        views of the columns, whose rows so far never change.

        Returns
        -------
        Blocks

        Raises
        ------
        InsufficientDataError
            No whole block yet.
        """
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
            for name in self._spread:
                if f"mean:{name}" in cat:
                    cat[f"m2:{name}"] = cat["m2"]
        head = np.concatenate(self._heads["accel"])
        gyro = np.concatenate(self._heads["gyro"]) if self._heads["gyro"] else None
        return Blocks(length=self.length, start=cat["start"], end=cat["start"] + cat["n"],
                      t_start=cat["t_start"], t_end=cat["t_end"], n=cat["n"],
                      mean=cat["mean"], m2=cat["m2"], low=cat["low"], high=cat["high"],
                      means={key.removeprefix("mean:"): values for key, values in cat.items()
                             if key.startswith("mean:")},
                      m2s={key.removeprefix("m2:"): values for key, values in cat.items()
                           if key.startswith("m2:")},
                      quantum=_quantum(head),
                      gyro_quantum=np.zeros(3) if gyro is None else _quantum(gyro),
                      gyro_integer=gyro is not None and bool(np.all(gyro == np.round(gyro))
                                                             and np.any(gyro != 0)))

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


#: Rows whose readings show the grid of the values (the LSB): a few thousand do, and sorting
#: a whole chunk is start-up time.
GRID_ROWS = 5000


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


#: Blocks whose window sums are taken at once: the work arrays of a piece are a few MB, not
#: several copies of the log's blocks (10^6 blocks at 10^7 rows).
PIECE_BLOCKS = 1 << 14


def centred_pieces(count: int, half: int, rows: Callable[[int, int], list[np.ndarray]]
                    ) -> Iterator[tuple[int, int, list[np.ndarray]]]:
    """Yield the sums of rows j−half..j+half for blocks j, in pieces [a, b) of ``PIECE_BLOCKS``.

    The sums are differences of one cumulative sum over all blocks, carried from piece to
    piece: the additions are those of a single pass, bit for bit, without holding a copy of
    every block at once.

    Parameters
    ----------
    count : int
        Blocks, B.
    half : int
        Half-width of the window, blocks.
    rows : callable
        ``rows(lo, hi)`` gives the rows [lo, hi) of each summed array.

    Yields
    ------
    a, b : int
        The piece's blocks [a, b).
    sums : list of numpy.ndarray
        One per summed array, rows b − a.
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


def window_stats(blocks: Blocks, half: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compute the samples, mean and variance trace over the window of blocks j−half..j+half.

    Parameters
    ----------
    blocks : Blocks
    half : int
        Half-width of the window, blocks.

    Returns
    -------
    samples : numpy.ndarray, shape (B,)
    mean : numpy.ndarray, shape (B, 3)
        Raw units.
    trace : numpy.ndarray, shape (B,)
        Trace of the per-axis sample variance, raw units².
    """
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
    for a, b, (n, sw, qw) in centred_pieces(count, half, rows):
        m = sw / n[:, None]
        var = np.clip(qw - sw * m, 0.0, None) / np.maximum(n - 1, 1)[:, None]
        nw[a:b], mean[a:b], trace[a:b] = n, m + ref, var.sum(axis=1)
    return nw, mean, trace
