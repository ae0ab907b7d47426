"""The raw gyro's unit, recognised from its still level and still noise density."""

from __future__ import annotations

import math

import numpy as np

from fieldcal import stats
from fieldcal.static.blocks import Blocks
from fieldcal.units import GYRO_UNITS as RAW_GYRO_UNITS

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


def recognise_gyro_units(blocks: Blocks, still: np.ndarray, rate_hz: float) -> tuple[str, str]:
    """Recognise the raw gyro's unit from its still level and still noise density.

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
    """Measure how the accel-still stretches tilt, and what the gyro reads across gravity then.

    Returns (gyro rate across gravity per rad/s of tilt, median tilt rate in rad/s), or None
    when they do not tilt beyond the accel's noise. A hand-held hold can turn slowly enough for
    the accelerometer's variance to call it still: its gravity direction then turns at ω
    (rad/s) while the gyro reads k·ω across gravity, k the gyro's raw units per rad/s. Over
    ``TILT_LAG_BLOCKS`` the direction's change of still pairs gives ω; the block means' own
    scatter (accel variance / n) gives the tilt that noise alone would show.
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
