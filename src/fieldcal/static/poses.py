"""Static poses and the intervals not used: their statistics from blocks, and their noise."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fieldcal import stats
from fieldcal.errors import InsufficientDataError, option
from fieldcal.static.blocks import TEMPERATURE, Blocks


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
    #: The mean temperature over the pose, °C, when the recording has one.
    temperature_c: float | None = None


class Rejection(NamedTuple):
    """A candidate interval that was not used, and why (one line for a person)."""

    t_start: float
    t_end: float
    reason: str
    mean: np.ndarray  #: raw accel mean of the interval, shape (3,): the orientation it held


def scatter_of_blocks(blocks: Blocks, first: int, last: int
                      ) -> tuple[float, np.ndarray, np.ndarray]:
    """Give the samples, mean (3,) and per-axis sample variance (3,) of blocks [first, last)."""
    n = blocks.n[first:last].astype(float)
    means = blocks.mean[first:last]
    total = n.sum()
    mean = (n[:, None] * means).sum(axis=0) / total
    m2 = blocks.m2[first:last].sum(axis=0) + (n[:, None] * (means - mean) ** 2).sum(axis=0)
    return total, mean, m2 / max(total - 1, 1)


def rejection_of_blocks(blocks: Blocks, first: int, last: int, reason: str) -> Rejection:
    """Record blocks [first, last) as not used, for ``reason`` (one line for a person)."""
    return Rejection(t_start=float(blocks.t_start[first]), t_end=float(blocks.t_end[last - 1]),
                     reason=reason, mean=scatter_of_blocks(blocks, first, last)[1])


def pose_from_blocks(blocks: Blocks, ranges: list[tuple[int, int]]) -> Pose:
    """Compute a pose's statistics from block ranges [first, last).

    Batch means (≈20 batches per pose) capture coloured noise.
    """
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
    temps = blocks.means.get(TEMPERATURE)
    temperature = None if temps is None else float(n @ temps[index, 0] / total)
    return Pose(start=int(blocks.start[first]), end=int(blocks.end[last - 1]),
                t_start=float(blocks.t_start[first]), t_end=float(blocks.t_end[last - 1]),
                n=int(total), mean=mean, variance=variance,
                batch_variance=batch_variance, batch_dof=int(dof), spans=spans,
                temperature_c=temperature)


def pooled_noise(poses: list[Pose], floor: np.ndarray | float = 0.0) -> np.ndarray:
    """Pool the per-sample accel variance per axis over poses (median, robust to a bad pose).

    The median of χ²(ν)/ν is ≈ (1 − 2/(9ν))³; dividing by it makes the pool unbiased. Poses
    weighted by their own noise (``own_noise``) are left out of the pool unless every pose is
    one.

    Parameters
    ----------
    poses : list of Pose
    floor : numpy.ndarray, shape (3,), or float
        Raw units²: keeps a quantised sensor quieter than its LSB from claiming no noise at all
        (rounding alone has variance q²/12).

    Returns
    -------
    numpy.ndarray, shape (3,)
        Raw units².

    Raises
    ------
    InsufficientDataError
        No noise at all on some axis.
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
    """Give the variance of each pose's mean per axis, for the fit.

    Ordinary poses get the pooled noise over their sample count; a noisier hold
    (``own_noise``) gets its own batch variance over its sample count, never less than the
    pooled noise.

    Parameters
    ----------
    poses : list of Pose
    noise_per_sample : numpy.ndarray, shape (3,)
        The pooled noise (:func:`pooled_noise`), raw units².

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Raw units².
    """
    noise = np.asarray(noise_per_sample, dtype=float)
    return np.array([(np.maximum(p.batch_variance, noise) if p.own_noise else noise) / p.n
                     for p in poses]).reshape(len(poses), 3)
