"""Noise parameters of an inertial sensor from a long still recording: Allan deviation.

The overlapping Allan deviation of each axis (IEEE Std 952-1997, Annex C; NIST SP 1065,
Riley 2008, eq. 11) is accumulated chunk by chunk in flat memory (:class:`AllanAccumulator`),
then read as the three figures every estimator is tuned with (:func:`noise_figures`):

* white noise ``N`` (angle or velocity random walk, ``unit/√Hz``): the −½-slope line
  σ(τ) = N / √τ fitted where the curve falls as τ^−½, read at τ = 1 s;
* bias instability ``B`` (``unit``): the flat minimum, B = σ_min / √(2 ln 2 / π)
  (σ_min = 0.664 B for flicker noise);
* rate random walk ``K`` (``unit/s/√Hz`` = ``unit·√Hz``): the +½-slope line
  σ(τ) = K √(τ / 3) fitted where the curve rises as τ^+½, read at τ = 3 s.

Each figure carries a confidence interval from the equivalent degrees of freedom of the
Allan variance at the τ it is read at (:func:`edf_overlapping`, NIST SP 1065 Table 5 after
Howe, Allan & Barnes 1981), which grow with the number of clusters N/m.

The module is pure: arrays in, frozen results out; it reads no file and prints nothing.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(1)
>>> rate_hz, density = 100.0, 0.01  # unit/√Hz
>>> samples = rng.normal(scale=density * np.sqrt(rate_hz), size=(200_000, 3))
>>> curve = allan_deviation(samples, rate_hz)
>>> figures = noise_figures(curve)
>>> bool(abs(figures[0].white.value / density - 1) < 0.02)
True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: σ_min / B for flicker (bias instability) noise: √(2 ln 2 / π) = 0.6643 (IEEE Std 952).
FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: τ the −½ line is read at for the white noise N, seconds (σ(1 s) = N).
WHITE_TAU_S = 1.0
#: τ the +½ line is read at for the rate random walk K, seconds (σ(3 s) = K).
RANDOM_WALK_TAU_S = 3.0
#: Octaves of m computed exactly (every start); beyond, a level of stride 2^L serves octave
#: EXACT_OCTAVES + L, so the stride stays at most m / 2^EXACT_OCTAVES: the estimate keeps
#: 2^EXACT_OCTAVES starts per cluster length, and each level's memory is bounded.
EXACT_OCTAVES = 10
#: Phase points each level keeps at least: a new level (octave EXACT_OCTAVES + L) is seeded
#: from the level below, which must still hold the record from its start.
TAIL_POINTS = 2 ** (EXACT_OCTAVES + 2)
#: A slope counts as −½ or +½ within this much (log σ per log τ).
SLOPE_TOLERANCE = 0.15
#: Fewest clusters (N/m) a τ needs to enter a fit; the curve itself goes on to N/m = 2.
MIN_CLUSTERS = 3.0
#: Fewest clusters a τ needs to be B's minimum: IEEE Std 952's error 1/√(2(K − 1)) is 25 %.
MINIMUM_CLUSTERS = 9.0
#: Coverage of the confidence intervals: 68.27 %, one standard deviation of a normal.
CONFIDENCE = 0.6827
#: Noise kinds of the EDF formulas, by the exponent α of the frequency PSD f^α.
WHITE_FM, FLICKER_FM, RANDOM_WALK_FM = 0, -1, -2
#: Figure statuses.
MEASURED, UPPER_BOUND, NOT_MEASURED = "measured", "upper bound", "not measured"


def edf_overlapping(n_phase: int, m: int, alpha: int) -> float:
    """Equivalent degrees of freedom of an overlapping Allan variance.

    Parameters
    ----------
    n_phase : int
        Phase points (samples + 1).
    m : int
        Averaging factor, τ = m τ₀.
    alpha : {0, -1, -2}
        Exponent of the frequency (rate) PSD: 0 white (the −½ slope), −1 flicker (the flat
        bias instability), −2 random walk (the +½ slope).

    Returns
    -------
    float
        The EDF ν, at least 1: ν σ̂² / σ² is close to χ² with ν degrees of freedom.

    Notes
    -----
    The simple formulas of NIST SP 1065 (Riley 2008), Table 5, after Howe, Allan & Barnes
    (1981) and Stein (1985), with N phase points:

    * white FM: ν = [3(N−1)/(2m) − 2(N−2)/N] · 4m² / (4m² + 5)
    * flicker FM: ν = 2(N−2)/(2.3N − 4.9) for m = 1, else 5N² / (4m(N + 3m))
    * random-walk FM: ν = (N−2)/(m(N−3)²) · ((N−1)² − 3m(N−1) + 4m²)

    For the IEEE Std 952 rule of thumb, σ̂ has a relative error of 1/√(2(N/m − 1)) with N/m
    clusters; these formulas refine it per noise kind.
    """
    n, mm = float(n_phase), float(m)
    if alpha == WHITE_FM:
        edf = (3 * (n - 1) / (2 * mm) - 2 * (n - 2) / n) * (4 * mm**2) / (4 * mm**2 + 5)
    elif alpha == FLICKER_FM:
        edf = 2 * (n - 2) / (2.3 * n - 4.9) if m == 1 else 5 * n**2 / (4 * mm * (n + 3 * mm))
    elif alpha == RANDOM_WALK_FM:
        edf = (n - 2) / (mm * (n - 3) ** 2) * ((n - 1) ** 2 - 3 * mm * (n - 1) + 4 * mm**2)
    else:
        raise ValueError(f"Expected `alpha` to be 0, -1 or -2, got {alpha!r}.")
    return max(edf, 1.0)


def _chi2_quantile(edf: float, z: float) -> float:
    """Approximate the χ² quantile at the normal deviate ``z`` (Wilson & Hilferty 1931).

    Within 1 % of the exact quantile for ν ≥ 3 at |z| ≤ 2, with numpy alone.
    """
    base = 1.0 - 2.0 / (9.0 * edf) + z * math.sqrt(2.0 / (9.0 * edf))
    return edf * max(base, 1e-6) ** 3


def deviation_interval(deviation: float, edf: float,
                       confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Return the ``confidence`` interval of a true deviation σ from its estimate and EDF.

    Parameters
    ----------
    deviation : float
        σ̂, any unit.
    edf : float
        Equivalent degrees of freedom of σ̂² (:func:`edf_overlapping`).
    confidence : float
        Two-sided coverage, 0..1.

    Returns
    -------
    low, high : float
        σ̂ √(ν / χ²_{1−p/2}(ν)) and σ̂ √(ν / χ²_{p/2}(ν)), p = 1 − confidence.
    """
    z = _normal_deviate(0.5 + confidence / 2.0)
    return (deviation * math.sqrt(edf / _chi2_quantile(edf, z)),
            deviation * math.sqrt(edf / _chi2_quantile(edf, -z)))


def _normal_deviate(p: float) -> float:
    """Return the standard normal quantile at ``p`` (bisection on erf: exact to 1e-12)."""
    low, high = -10.0, 10.0
    for _ in range(80):
        mid = (low + high) / 2.0
        if 0.5 * (1.0 + math.erf(mid / math.sqrt(2.0))) < p:
            low = mid
        else:
            high = mid
    return (low + high) / 2.0


@dataclass(frozen=True, kw_only=True, eq=False)
class AllanCurve:
    """Overlapping Allan deviation of each axis of one sensor.

    Attributes
    ----------
    tau_s : ndarray, shape (T,)
        Cluster times τ = m / rate, seconds, increasing.
    m : ndarray of int, shape (T,)
        Averaging factors.
    deviation : ndarray, shape (T, A)
        σ(τ) per axis, in the samples' unit.
    terms : ndarray of int, shape (T,)
        Second differences averaged at each τ.
    samples : int
        Samples per axis.
    rate_hz : float
        Sample rate, Hz.
    """

    tau_s: Array
    m: NDArray[np.int64]
    deviation: Array
    terms: NDArray[np.int64]
    samples: int
    rate_hz: float

    def __post_init__(self) -> None:
        """Copy the arrays, read-only."""
        for name in ("tau_s", "m", "deviation", "terms"):
            value = np.array(getattr(self, name))
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def clusters(self) -> Array:
        """N / m at each τ, shape (T,): the independent clusters of the record."""
        return np.asarray(self.samples / self.m, dtype=float)

    def edf(self, alpha: int) -> Array:
        """EDF at each τ for noise kind ``alpha`` (:func:`edf_overlapping`), shape (T,)."""
        return np.array([edf_overlapping(self.samples + 1, int(m), alpha) for m in self.m])

    def axes(self, columns: slice, scale: float = 1.0) -> AllanCurve:
        """Return the curve of some axes (``columns`` of ``deviation``), times ``scale``.

        ``scale`` converts units: the deviation is linear in the samples.
        """
        return AllanCurve(tau_s=self.tau_s, m=self.m, deviation=self.deviation[:, columns] * scale,
                          terms=self.terms, samples=self.samples, rate_hz=self.rate_hz)


class _Level:
    """Phase points of stride ``stride``, shape (A, k), and the factors m = M·stride they serve.

    ``tail`` keeps the last max(2·max(M), TAIL_POINTS) points.
    """

    def __init__(self, stride: int, big_m: NDArray[np.int64], axes: int) -> None:
        self.stride, self.big_m, self.axes = stride, big_m, axes
        self.keep = max(2 * int(big_m[-1]), TAIL_POINTS)
        self.tail: Array = np.zeros((axes, 0))
        self.last_index = -1  # global phase index of tail[:, -1]
        self.sums = np.zeros((len(big_m), axes))
        self.terms = np.zeros(len(big_m), dtype=np.int64)
        self._work: Array = np.zeros((2, axes, 0))

    def add(self, phase: Array, first_index: int, step: int = 1) -> None:
        """Take the points of ``phase`` whose index is a multiple of the stride.

        ``phase`` has shape (A, n), at global indices ``first_index + j·step`` (``step``
        divides the stride).
        """
        lowest = max(first_index, self.last_index + 1)
        start = -(-lowest // self.stride) * self.stride
        skip = (start - first_index) // step
        if skip >= phase.shape[1]:
            return
        points = phase[:, skip::self.stride // step]
        self.last_index = start + (points.shape[1] - 1) * self.stride
        buffer = np.concatenate([self.tail, points], axis=1)
        old, end = self.tail.shape[1], buffer.shape[1]
        if self._work.shape[2] < end:
            self._work = np.empty((2, self.axes, end))
        for k, big in enumerate(self.big_m.tolist()):
            first = max(old, 2 * big)
            if first >= end:
                continue
            # x[i+2M] − 2x[i+M] + x[i] as a difference of lag-M differences, in one buffer
            # (fresh arrays of this size would cost a page fault per 4 KiB).
            lag = np.subtract(buffer[:, first - big:], buffer[:, first - 2 * big:end - big],
                              out=self._work[0, :, :end - first + big])
            second = np.subtract(lag[:, big:], lag[:, :-big],
                                 out=self._work[1, :, :end - first])
            self.sums[k] += np.einsum("ij,ij->i", second, second)
            self.terms[k] += end - first
        self.tail = buffer[:, -self.keep:].copy()

    @property
    def first_held(self) -> int:
        """Global index of ``tail[:, 0]`` (0 when nothing is held yet)."""
        return max(0, self.last_index - (int(self.tail.shape[1]) - 1) * self.stride)


def _octave_factors(octave: int, per_octave: int, stride: int) -> list[int]:
    """Averaging factors of one octave [2^octave, 2^(octave+1)), multiples of ``stride``."""
    found = {stride * max(1, round(2 ** (octave + j / per_octave) / stride))
             for j in range(per_octave)}
    return sorted(m for m in found if 2**octave <= m < 2 ** (octave + 1))


class AllanAccumulator:
    """Streaming overlapping Allan variance of (n, A) samples, in flat memory.

    Feed chunks with :meth:`add`, then read :meth:`curve`. Level 0 keeps every phase point
    and serves m < 2^(EXACT_OCTAVES+1); level L keeps every 2^L-th and serves the octave
    EXACT_OCTAVES + L. Phase decimates exactly (it is a running sum), so no averaging filter
    is needed; each level holds 2^(EXACT_OCTAVES+2) points per axis.

    Parameters
    ----------
    axes : int
        Columns of each chunk.
    per_octave : int
        τ values per octave (1: octave-spaced).
    """

    def __init__(self, axes: int = 3, *, per_octave: int = 1) -> None:
        if per_octave < 1:
            raise ValueError(f"Expected `per_octave` >= 1, got {per_octave}.")
        self.axes, self.per_octave = axes, per_octave
        self.samples = 0
        self._levels: list[_Level] = []
        self._last = np.zeros(axes)  # phase at index `samples`
        self._offset: Array | None = None

    def _level(self, index: int) -> _Level:
        if index == 0:
            factors = [m for octave in range(EXACT_OCTAVES + 1)
                       for m in _octave_factors(octave, self.per_octave, 1)]
        else:
            stride = 2**index
            factors = _octave_factors(EXACT_OCTAVES + index, self.per_octave, stride)
            factors = [m // stride for m in factors]
        return _Level(stride=2**index, big_m=np.array(sorted(set(factors)), dtype=np.int64),
                      axes=self.axes)

    def add(self, chunk: Array) -> None:
        """Add consecutive samples, shape (n, A), in the sensor's unit."""
        values = np.asarray(chunk, dtype=float)
        if values.ndim != 2 or values.shape[1] != self.axes:
            raise ValueError(f"Expected `chunk` to have shape (n, {self.axes}), got "
                             f"{values.shape}.")
        if len(values) == 0:
            return
        if self._offset is None:
            # The level removed keeps the running sum small: its rounding then stays far
            # below the second differences (a constant cancels in them anyway).
            self._offset = values.mean(axis=0)
        phase = np.cumsum((values - self._offset).T, axis=1)
        phase += self._last[:, None]
        first = self.samples + 1
        if self.samples == 0:
            phase, first = np.hstack([np.zeros((self.axes, 1)), phase]), 0
        self.samples += len(values)
        self._last = phase[:, -1].copy()
        # Level L starts once the record passes half its shortest cluster time: the level
        # below then still holds all of the history (TAIL_POINTS of its stride).
        while not self._levels or self.samples > 2 ** (EXACT_OCTAVES + len(self._levels) - 1):
            level = self._level(len(self._levels))
            if self._levels and self._levels[-1].last_index >= 0:
                below = self._levels[-1]
                if below.first_held != 0:
                    raise AssertionError("a new level must see the record from its start")
                level.add(below.tail, 0, below.stride)
            self._levels.append(level)
        for level in self._levels:
            level.add(phase, first)

    def curve(self, rate_hz: float) -> AllanCurve:
        """Return the Allan deviation so far, at sample rate ``rate_hz`` (Hz)."""
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"Expected a positive `rate_hz`, got {rate_hz!r}.")
        m_all: list[int] = []
        deviations: list[Array] = []
        terms: list[int] = []
        for level in self._levels:
            for k, big in enumerate(level.big_m):
                m = int(big) * level.stride
                if level.terms[k] == 0 or m in m_all:
                    continue
                m_all.append(m)
                deviations.append(np.sqrt(level.sums[k] / (2.0 * m**2 * level.terms[k])))
                terms.append(int(level.terms[k]))
        order = np.argsort(m_all)
        m_arr = np.array(m_all, dtype=np.int64)[order]
        return AllanCurve(tau_s=m_arr / rate_hz, m=m_arr,
                          deviation=np.array(deviations).reshape(-1, self.axes)[order],
                          terms=np.array(terms, dtype=np.int64)[order], samples=self.samples,
                          rate_hz=float(rate_hz))


def allan_deviation(samples: Array, rate_hz: float, *, per_octave: int = 1,
                    chunk_rows: int = 50_000) -> AllanCurve:
    """Overlapping Allan deviation of in-memory samples.

    Parameters
    ----------
    samples : array_like, shape (N, A)
        Consecutive samples of A axes, evenly spaced, any unit.
    rate_hz : float
        Sample rate, Hz.
    per_octave : int
        τ values per octave.
    chunk_rows : int
        Rows fed at a time (the result does not depend on it).

    Returns
    -------
    AllanCurve
    """
    values = np.asarray(samples, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    accumulator = AllanAccumulator(values.shape[1], per_octave=per_octave)
    for start in range(0, len(values), chunk_rows):
        accumulator.add(values[start:start + chunk_rows])
    return accumulator.curve(rate_hz)


#: Figure kinds and the noise whose EDF formula their points take.
KINDS: dict[str, int] = {"white": WHITE_FM, "bias_instability": FLICKER_FM,
                         "random_walk": RANDOM_WALK_FM}


def _factor(kind: str, tau_s: Array) -> Array:
    """g(τ) with figure = σ(τ) · g(τ): √τ for N (σ = N/√τ), 1/0.664 for B, √(3/τ) for K."""
    if kind == "white":
        return np.sqrt(tau_s / WHITE_TAU_S) * math.sqrt(WHITE_TAU_S)
    if kind == "random_walk":
        return np.sqrt(RANDOM_WALK_TAU_S / tau_s)
    return np.full_like(tau_s, 1.0 / FLICKER_FACTOR)


def _weights(kind: str, curve: AllanCurve, index: NDArray[np.intp]) -> Array:
    """Return the EDF of the points ``index`` for the figure ``kind``.

    B's is at most the clusters − 1 (IEEE Std 952's 1/√(2(K − 1)) error): B is the lowest of
    several noisy points, which reads low, and the flicker formula's 1.25 K would not allow
    for it.
    """
    edf = curve.edf(KINDS[kind])[index]
    if kind == "bias_instability":
        edf = np.maximum(np.minimum(edf, curve.clusters[index] - 1.0), 1.0)
    return np.asarray(edf, dtype=float)


@dataclass(frozen=True, kw_only=True)
class Figure:
    """One noise figure of one axis, read from the Allan deviation.

    Attributes
    ----------
    kind : {"white", "bias_instability", "random_walk"}
        N (unit/√Hz), B (unit) or K (unit/s/√Hz).
    value, low, high : float
        The figure and its CONFIDENCE interval; NaN when not measured.
    status : {"measured", "upper bound", "not measured"}
    tau_s : float
        τ the figure is read at: 1 s for N, the minimum's τ for B, 3 s for K; NaN if none.
    points : tuple of int
        Indices into the curve's τ of the points it was fitted on (one for B).
    edf : float
        Equivalent degrees of freedom of the points, weighted as in the fit.
    note : str
        Why a figure is an upper bound or missing, and what record would measure it.
    """

    kind: str
    value: float
    low: float
    high: float
    status: str
    tau_s: float
    points: tuple[int, ...]
    edf: float
    note: str = ""

    def evaluate(self, curve: AllanCurve, axis: int) -> float:
        """Apply this figure's formula to another curve's ``axis`` (same τ grid).

        At the same points and weights: what the fit gives on a true curve, for instance.
        """
        if not self.points:
            return math.nan
        index = np.array(self.points)
        weights = _weights(self.kind, curve, index)
        logs = np.log(curve.deviation[index, axis] * _factor(self.kind, curve.tau_s[index]))
        return float(np.exp(np.sum(weights * logs) / np.sum(weights)))


@dataclass(frozen=True, kw_only=True)
class AxisNoise:
    """The three figures of one axis (units: N unit/√Hz, B unit, K unit/s/√Hz)."""

    white: Figure
    bias_instability: Figure
    random_walk: Figure


def _fitted(kind: str, curve: AllanCurve, axis: int, points: Sequence[int],
            confidence: float, *, status: str = MEASURED, note: str = "") -> Figure:
    """Average the points' estimates g(τ)σ(τ) in log, with weights = EDF, into a figure.

    The points overlap (every cluster time shares data with its neighbours), so their
    errors are strongly correlated: the interval is the weighted mean of the points' own
    log-intervals, the bound for fully correlated points, never narrower than the truth.
    """
    index = np.array(points, dtype=int)
    weights = _weights(kind, curve, index)
    factor = _factor(kind, curve.tau_s[index])
    sigma = curve.deviation[index, axis]
    bounds = np.array([deviation_interval(float(s), float(e), confidence)
                       for s, e in zip(sigma, weights, strict=True)])
    total = float(np.sum(weights))
    logs = np.log(sigma * factor)
    value = float(np.sum(weights * logs) / total)
    down = float(np.sum(weights * (logs - np.log(bounds[:, 0] * factor))) / total)
    up = float(np.sum(weights * (np.log(bounds[:, 1] * factor) - logs)) / total)
    tau = {"white": WHITE_TAU_S, "random_walk": RANDOM_WALK_TAU_S}.get(
        kind, float(curve.tau_s[index[0]]))
    return Figure(kind=kind, value=math.exp(value), low=math.exp(value - down),
                  high=math.exp(value + up), status=status, tau_s=tau,
                  points=tuple(int(i) for i in index),
                  edf=float(np.sum(weights * weights) / total), note=note)


def _missing(kind: str, note: str) -> Figure:
    return Figure(kind=kind, value=math.nan, low=math.nan, high=math.nan,
                  status=NOT_MEASURED, tau_s=math.nan, points=(), edf=math.nan, note=note)


#: A rate random walk is read two octaves past the minimum with 9 clusters (IEEE Std 952:
#: 1/√(2·8) = 25 % error): a record this many times the minimum's τ.
RANDOM_WALK_RECORD = 4 * 9


def _slopes(curve: AllanCurve, axis: int, usable: NDArray[np.intp]) -> Array:
    logs = np.log(curve.deviation[usable, axis])
    return np.gradient(logs, np.log(curve.tau_s[usable])) if len(usable) > 1 else np.zeros(1)


def axis_noise(curve: AllanCurve, axis: int, confidence: float = CONFIDENCE) -> AxisNoise:
    """N, B and K of one axis (module docstring), with their intervals.

    Parameters
    ----------
    curve : AllanCurve
    axis : int
        Column of ``curve.deviation``.
    confidence : float
        Coverage of the intervals.

    Returns
    -------
    AxisNoise

    Notes
    -----
    Only τ with at least MIN_CLUSTERS clusters enter. B is the deviation's minimum over
    those with MINIMUM_CLUSTERS (an upper bound while the curve still falls at the longest
    of them); N is fitted on the
    points at or before the minimum whose local slope is −½ within SLOPE_TOLERANCE (the one
    nearest −½ when none is), K on those after it at +½ (not measured when none is).
    """
    usable = np.flatnonzero((curve.clusters >= MIN_CLUSTERS)
                            & (curve.deviation[:, axis] > 0))
    if len(usable) == 0:
        note = "too short a record for any cluster time"
        return AxisNoise(white=_missing("white", note),
                         bias_instability=_missing("bias_instability", note),
                         random_walk=_missing("random_walk", note))
    slopes = _slopes(curve, axis, usable)
    # The minimum is sought where the deviation is known to 25 % (a spurious dip among the
    # last, few-cluster points would hide the +½ slope); the slopes may use all of them.
    searched = max(1, int(np.count_nonzero(curve.clusters[usable] >= MINIMUM_CLUSTERS)))
    lowest = int(np.argmin(curve.deviation[usable[:searched], axis]))
    tau_min = float(curve.tau_s[usable[lowest]])
    record_s = curve.samples / curve.rate_hz
    falling = lowest == searched - 1 and slopes[lowest] < 0
    bias = _fitted("bias_instability", curve, axis, [int(usable[lowest])], confidence,
                   status=UPPER_BOUND if falling else MEASURED,
                   note=(f"the deviation still falls at the longest τ ({tau_min:.3g} s): B is "
                         "at most this; a longer record shows the minimum") if falling else "")
    before = [i for i in range(lowest + 1) if abs(slopes[i] + 0.5) <= SLOPE_TOLERANCE]
    if before:
        white = _fitted("white", curve, axis, [int(usable[i]) for i in before], confidence)
    else:
        nearest = int(np.argmin(np.abs(slopes[:lowest + 1] + 0.5)))
        where = float(curve.tau_s[usable[nearest]])
        white = _fitted("white", curve, axis, [int(usable[nearest])], confidence,
                        note=(f"no −½ slope: read where the slope is nearest it "
                              f"({slopes[nearest]:+.2f} at τ = {where:.3g} s)"))
    after = [i for i in range(lowest + 1, len(usable)) if abs(slopes[i] - 0.5) <= SLOPE_TOLERANCE]
    if after:
        walk = _fitted("random_walk", curve, axis, [int(usable[i]) for i in after], confidence)
    else:
        needed = RANDOM_WALK_RECORD * tau_min
        walk = _missing("random_walk",
                        f"no +½ slope after the minimum at τ = {tau_min:.3g} s in a "
                        f"{_duration(record_s)} record: the rate random walk needs a record of at "
                        f"least {_duration(needed)} ({RANDOM_WALK_RECORD}× the minimum's τ)")
    return AxisNoise(white=white, bias_instability=bias, random_walk=walk)


def _duration(seconds: float) -> str:
    """``90 s``, ``25 min``, ``3.2 h``."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def noise_figures(curve: AllanCurve, confidence: float = CONFIDENCE) -> tuple[AxisNoise, ...]:
    """:func:`axis_noise` of every axis of ``curve``."""
    return tuple(axis_noise(curve, axis, confidence) for axis in range(curve.deviation.shape[1]))


#: Cluster times (s) a still record's deviation is checked over for motion: a hand that
#: turns or carries the sensor moves it within seconds.
MOTION_TAU_S = (0.5, 20.0)
#: A still sensor's deviation there stays within this factor of its white-noise line drawn
#: from the shortest τ: the still MPU6050/HMC5883L recordings of ../shared/data reach 13 (a
#: magnetometer interpolated onto the accelerometer's clock, whose σ(τ₀) is smoothed), the
#: moving ones of the same sensors 67 and more.
MOTION_RATIO = 30.0


@dataclass(frozen=True, kw_only=True)
class Movement:
    """Where a record is not still: the deviation far above its white-noise line.

    Attributes
    ----------
    axis : int
    tau_s : float
        Cluster time of the largest excess, s.
    ratio : float
        σ(τ) over the white-noise line σ(τ₀) √(τ₀/τ) there.
    """

    axis: int
    tau_s: float
    ratio: float


def motion(curve: AllanCurve) -> Movement | None:
    """Find the largest excess over MOTION_RATIO within MOTION_TAU_S (None: still).

    Parameters
    ----------
    curve : AllanCurve
        Of one sensor; its first τ is one sample.

    Returns
    -------
    Movement or None
    """
    low, high = MOTION_TAU_S
    inside = np.flatnonzero((curve.tau_s >= low) & (curve.tau_s <= high)
                            & (curve.clusters >= MIN_CLUSTERS))
    first = curve.deviation[0]
    if len(inside) == 0 or not np.all(first > 0):
        return None
    line = first[None, :] * np.sqrt(curve.tau_s[0] / curve.tau_s[inside])[:, None]
    ratios = curve.deviation[inside] / line
    worst = np.unravel_index(int(np.argmax(ratios)), ratios.shape)
    ratio = float(ratios[worst])
    if ratio <= MOTION_RATIO:
        return None
    return Movement(axis=int(worst[1]), tau_s=float(curve.tau_s[inside[worst[0]]]), ratio=ratio)


@dataclass(frozen=True, kw_only=True)
class SensorNoise:
    """The noise of one triad of a record.

    Attributes
    ----------
    sensor : {"accel", "gyro", "mag"}
    unit : str
        Of the samples the curve was computed from (m/s^2, rad/s, a raw unit).
    curve : AllanCurve
        Three axes, in ``unit``.
    axes : tuple of AxisNoise
        x, y, z.
    moved : Movement or None
        Where the record is not still.
    """

    sensor: str
    unit: str
    curve: AllanCurve
    axes: tuple[AxisNoise, ...]
    moved: Movement | None

    @staticmethod
    def of(sensor: str, unit: str, curve: AllanCurve,
           confidence: float = CONFIDENCE) -> SensorNoise:
        """Read the figures of ``curve`` and check it for motion."""
        return SensorNoise(sensor=sensor, unit=unit, curve=curve,
                           axes=noise_figures(curve, confidence), moved=motion(curve))

    @property
    def units(self) -> dict[str, str]:
        """Unit of each figure: N ``unit/sqrt(Hz)``, B ``unit``, K ``unit/s/sqrt(Hz)``.

        K is ``m/s^3/sqrt(Hz)`` or ``rad/s^2/sqrt(Hz)`` for SI samples, as Kalibr writes it.
        """
        walk = {"m/s^2": "m/s^3", "rad/s": "rad/s^2"}.get(self.unit, f"{self.unit}/s")
        return {"white": f"{self.unit}/sqrt(Hz)", "bias_instability": self.unit,
                "random_walk": f"{walk}/sqrt(Hz)"}
