"""Long still recordings with noise of known size, for ``fieldcal noise``'s tests and bench.

Each axis is ``bias + white + bias instability + rate random walk``:

* white noise of density N (unit/√Hz): N √rate per sample;
* bias instability B (unit): a sum of first-order Gauss–Markov processes with correlation
  times half a decade apart, which imitates flicker noise (a flat Allan deviation of
  0.664 B) across a band of cluster times;
* rate random walk K (unit/s/√Hz): a running sum of K √(1/rate) per sample.

:meth:`NoiseModel.allan_variance` is the model's Allan variance in closed form, the truth
the figures are checked against. Outside the core: nothing in fieldcal imports it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.noise import FLICKER_FACTOR

Array = NDArray[np.float64]

#: Ratio of consecutive Gauss–Markov correlation times: half a decade keeps the flat part
#: within a few per cent.
GM_SPACING = math.sqrt(10.0)
#: A Gauss–Markov process's Allan deviation peaks near τ = 1.89 T.
GM_PEAK = 1.89


def gauss_markov_avar(tau_s: Array, correlation_s: float, variance: float) -> Array:
    """Allan variance of a first-order Gauss–Markov process (IEEE Std 952, Annex C).

    Parameters
    ----------
    tau_s : array_like, shape (T,)
        Cluster times, s.
    correlation_s : float
        Correlation time T, s.
    variance : float
        The process's variance, unit².

    Returns
    -------
    ndarray, shape (T,)
        2 q T/τ [1 − T/(2τ) (3 − 4 e^(−τ/T) + e^(−2τ/T))], unit².
    """
    x = np.asarray(tau_s, dtype=float) / correlation_s
    bracket = -4.0 * np.expm1(-x) + np.expm1(-2.0 * x)  # 3 − 4e^−x + e^−2x, kept exact
    inner = np.where(x < 1e-4, x**2 / 3.0 - x**3 / 4.0, 1.0 - bracket / (2.0 * x))
    return 2.0 * variance / x * inner


@dataclass(frozen=True, kw_only=True)
class NoiseModel:
    """The noise of one axis (every axis of a triad alike).

    Attributes
    ----------
    white : float
        N, unit/√Hz.
    bias_instability : float
        B, unit (flat Allan deviation 0.664 B across ``flicker_band_s``).
    random_walk : float
        K, unit/s/√Hz.
    flicker_band_s : tuple of float
        Cluster times (s) the Gauss–Markov sum imitates flicker over.
    """

    white: float
    bias_instability: float = 0.0
    random_walk: float = 0.0
    flicker_band_s: tuple[float, float] = (1.0, 1000.0)

    def gauss_markov(self) -> tuple[Array, Array]:
        """Correlation times (s) and variances (unit²) of the bias-instability processes."""
        low, high = self.flicker_band_s
        count = max(1, math.ceil(math.log(high / low) / math.log(GM_SPACING)) + 1)
        times = np.asarray(low / GM_PEAK * GM_SPACING ** np.arange(count), dtype=np.float64)
        if self.bias_instability == 0:
            return times, np.zeros(count, dtype=np.float64)
        centre = math.sqrt(low * high)
        unit = sum(float(gauss_markov_avar(np.array([centre]), t, 1.0)[0]) for t in times)
        target = (FLICKER_FACTOR * self.bias_instability) ** 2
        return times, np.full(count, target / unit, dtype=np.float64)

    def allan_variance(self, tau_s: Array, rate_hz: float) -> Array:
        """Return the model's Allan variance at ``tau_s`` (s) for samples at ``rate_hz``, unit².

        White: N²/τ; random walk of steps K √τ₀: K² τ/3 (1 + 1/(2m²)) for m = τ/τ₀ samples
        (the sampled walk's exact value); Gauss–Markov: :func:`gauss_markov_avar`.
        """
        tau = np.asarray(tau_s, dtype=float)
        m = tau * rate_hz
        total = self.white**2 / tau + self.random_walk**2 * tau / 3.0 * (1 + 0.5 / m**2)
        for correlation, variance in zip(*self.gauss_markov(), strict=True):
            total = total + gauss_markov_avar(tau, float(correlation), float(variance))
        return np.asarray(total)


class NoiseStream:
    """Samples of a :class:`NoiseModel` on ``axes`` axes, chunk after chunk (state kept).

    Parameters
    ----------
    model : NoiseModel
    rate_hz : float
        Sample rate, Hz.
    axes : int
    rng : numpy.random.Generator
    """

    def __init__(self, model: NoiseModel, rate_hz: float, axes: int,
                 rng: np.random.Generator) -> None:
        self.model, self.rate_hz, self.axes, self.rng = model, rate_hz, axes, rng
        times, variances = model.gauss_markov()
        self._phi = np.exp(-1.0 / (rate_hz * times))
        self._drive = np.sqrt(variances * (1.0 - self._phi**2))
        # Each process starts in its stationary distribution: no warm-up transient.
        self._state = rng.normal(size=(len(times), axes)) * np.sqrt(variances)[:, None]
        self._walk = np.zeros(axes)

    def chunk(self, rows: int) -> Array:
        """Return the next ``rows`` samples, shape (rows, axes), unit."""
        from scipy.signal import lfilter  # noqa: PLC0415 - the simulator's only scipy use

        model, rng = self.model, self.rng
        out = rng.normal(size=(rows, self.axes)) * (model.white * math.sqrt(self.rate_hz))
        if model.random_walk:
            steps = rng.normal(size=(rows, self.axes)) * (model.random_walk
                                                          / math.sqrt(self.rate_hz))
            walk = self._walk + np.cumsum(steps, axis=0)
            self._walk = walk[-1].copy()
            out += walk
        if model.bias_instability:
            for k, (phi, drive) in enumerate(zip(self._phi, self._drive, strict=True)):
                # b[n] = φ b[n−1] + d w[n], from the state carried over (zi = φ b[−1]).
                values, _ = lfilter([1.0], [1.0, -phi], rng.normal(size=(rows, self.axes))
                                       * drive, axis=0, zi=(phi * self._state[k])[None, :])
                self._state[k] = values[-1]
                out += values
        return out


@dataclass(frozen=True, kw_only=True)
class StillTruth:
    """What a simulated still recording holds."""

    rate_hz: float
    samples: int
    accel: NoiseModel  # m/s²
    gyro: NoiseModel  # rad/s
    accel_bias_m_s2: tuple[float, float, float]
    gyro_bias_rad_s: tuple[float, float, float]


def still_chunks(truth: StillTruth, *, seed: int = 0,
                 chunk_rows: int = 100_000) -> Iterator[tuple[Array, Array, Array]]:
    """``(t_s, accel_m_s2, gyro_rad_s)`` chunks of a still recording (z axis up)."""
    rng = np.random.default_rng(seed)
    accel = NoiseStream(truth.accel, truth.rate_hz, 3, rng)
    gyro = NoiseStream(truth.gyro, truth.rate_hz, 3, rng)
    gravity = np.array([0.0, 0.0, STANDARD_GRAVITY_M_S2]) + np.array(truth.accel_bias_m_s2)
    for start in range(0, truth.samples, chunk_rows):
        rows = min(chunk_rows, truth.samples - start)
        t = np.arange(start, start + rows) / truth.rate_hz
        yield (t, gravity + accel.chunk(rows),
               np.array(truth.gyro_bias_rad_s) + gyro.chunk(rows))


def write_still_csv(path: str | Path, truth: StillTruth, *, seed: int = 0) -> None:
    """Write a still recording as the canonical CSV (t,ax,ay,az,gx,gy,gz; m/s², rad/s)."""
    with open(path, "w", encoding="utf-8", newline="") as stream:
        stream.write("t,ax,ay,az,gx,gy,gz\n")
        for t, accel, gyro in still_chunks(truth, seed=seed):
            np.savetxt(stream, np.column_stack([t, accel, gyro]), delimiter=",",
                       fmt=["%.6f"] + ["%.10g"] * 6)
