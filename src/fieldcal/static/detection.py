"""Static poses found in blocks: the motion statistic, its noise reference and threshold.

Also the gyro gate, and what each pose must pass (the package docstring lists them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fieldcal import stats
from fieldcal.errors import InputError, InsufficientDataError, option
from fieldcal.static.blocks import PIECE_BLOCKS, Blocks, centred_pieces, window_stats
from fieldcal.static.gyro_units import GYRO_UNITS, recognise_gyro_units
from fieldcal.static.poses import (
    Pose,
    Rejection,
    pose_from_blocks,
    rejection_of_blocks,
    scatter_of_blocks,
)
from fieldcal.units import GYRO_RAD_S_PER_UNIT


@dataclass(frozen=True, kw_only=True)
class DetectorSettings:
    """Settings of the detector; durations in seconds, or samples for logs without time."""

    window_s: float = 1.0  #: motion-statistic window
    settle_s: float = 0.25  #: trimmed from both ends of every static stretch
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
        """Refuse settings beyond any plausible value (a typo), which would overflow."""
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


class Detection(NamedTuple):
    """What the detector found in a recording: the poses, the intervals not used, and the gyro gate.

    Variances are of the accelerometer's raw readings (raw units²), times are seconds (sample
    indices for a log without time).
    """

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


def block_length(rate_hz: float | None, settings: DetectorSettings) -> int:
    """Count the samples per block: a window spans about ``blocks_per_window`` blocks.

    Parameters
    ----------
    rate_hz : float or None
        Sample rate; None for a log without time (one sample per block).
    settings : DetectorSettings

    Returns
    -------
    int
    """
    if rate_hz is None:
        return 1
    # Rounded, not cut: a median time step gives 999.9999999 Hz for a 1 kHz log.
    return max(1, nearest_count(settings.window_s * rate_hz / settings.blocks_per_window))


#: Relative error of a rate estimated from time stamps (parsed text, nanosecond stamps, a
#: first sample elsewhere) far above the rounding of its steps and far below any real rate
#: difference: a count this near a whole (or half) number is that number.
RATE_NOISE = 1e-9


def nearest_count(x: float) -> int:
    """Round a count derived from a rate to the nearest whole number, halves up.

    A count within RATE_NOISE of a half (0.25 s of blocks of 0.1 s: 2.5) is that half, so
    999.99999999 Hz and 1000.0000001 Hz, the same log read from two formats, give one count.
    Halves go up (3 blocks, 0.3 s trimmed for a settling time of 0.25 s), as most logs' rates
    estimated from their stamps went (a hair over the nominal rate); an exact rate's went to
    even (Python's round).

    Parameters
    ----------
    x : float
        A non-negative count (samples, blocks), derived from an estimated rate.

    Returns
    -------
    int
    """
    twice = round(2 * x)
    if abs(2 * x - twice) <= RATE_NOISE * max(1.0, 2 * x):
        return (twice + 1) // 2
    return round(x)


def least_count(x: float) -> int:
    """Give the fewest whole samples that reach a count derived from a rate (``n >= x``).

    A count within RATE_NOISE of a whole number is that number (see :func:`nearest_count`).

    Parameters
    ----------
    x : float
        A non-negative count of samples, derived from an estimated rate.

    Returns
    -------
    int
    """
    whole = round(x)
    if abs(x - whole) <= RATE_NOISE * max(1.0, x):
        return whole
    return math.ceil(x)


#: A hold noisier than the still noise is still a hold while its window variance stays under
#: this many times the threshold (accel SD up to 4x the still noise); beyond, it is motion.
NOISY_WINDOW_RATIO = 16.0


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
    settings : DetectorSettings
        The detector's windows, thresholds and gates.
    gyro_units : {'auto', 'rad/s', 'deg/s', 'counts'}
        Unit of the raw gyro; 'auto' recognises it (:func:`recognise_gyro_units`). With 'counts'
        (or a unit not recognised) the gate is unit-free.

    Returns
    -------
    Detection
        The poses in time order, the intervals not used and why, and what the gyro gate did.
    """
    if gyro_units not in GYRO_UNITS:
        raise InputError(f"Unknown gyro units {gyro_units!r}: give one of {', '.join(GYRO_UNITS)}.")
    length = blocks.length
    if not timed or not rate_hz:
        half = max(1, settings.window_samples_untimed // 2)
        return _detect_untimed(blocks, window_stats(blocks, half)[2], half, settings)
    # Every count from the rate is a whole number, the same for any rate within RATE_NOISE.
    window_samples = window_samples_of(rate_hz, settings)
    settle_blocks = nearest_count(settings.settle_s * rate_hz / length)
    min_samples = least_count(settings.min_pose_s * rate_hz)
    half, wmean, wvar, full, ratio, reference = _still_windows(blocks, rate_hz, settings)
    threshold = ratio * reference
    still = full & (wvar < threshold)
    near_still = full & (wvar < NOISY_WINDOW_RATIO * threshold)

    quiet = np.ones(len(still), dtype=bool)
    gate = None
    if blocks.gyro_mean is not None:
        gate = _gyro_gate(blocks, wmean, still, near_still, full, half, rate_hz, gyro_units,
                          settings, creep_samples=max(min_samples, least_count(3 * window_samples)))
        quiet = gate.quiet

    kept, short = _held(blocks, still & quiet, settle_blocks, min_samples, window_samples)
    vetoed: list[tuple[int, int]] = []
    if gate is not None:
        # A gyro-gated stretch lies inside the accel-only stretch it came from.
        vetoed = [(a, b) for a, b in _held(blocks, still, settle_blocks, min_samples,
                                            window_samples)[0]
                  if not any(first < b and last > a for first, last in kept)]
    noisy, unsteady = _steady_noisier_holds(
        blocks, _noisier_holds(blocks, near_still & quiet, kept, settle_blocks, min_samples,
                               threshold), kept, wvar, 2 * half + 1, reference, settings)
    kept = [stretch for stretch in kept if not _overlaps(stretch, noisy)]
    too_short = sum(not _overlaps(stretch, noisy) for stretch in short)
    poses, spoiled = _grouped_poses(blocks, kept, noisy, wvar, 3 * (2 * half + 1),
                                    settings.creep_deg)
    rejected = [*([] if gate is None else gate.rejected), *unsteady, *spoiled]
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


def _steady_noisier_holds(blocks: Blocks, candidates: list[tuple[int, int]],
                          kept: list[tuple[int, int]], wvar: np.ndarray, window_blocks: int,
                          reference: float, settings: DetectorSettings
                          ) -> tuple[list[tuple[int, int]], list[Rejection]]:
    """Keep the candidate noisier holds [first, last) steady enough to be poses.

    Also say why each of the others (that the ordinary poses ``kept`` do not overlap) is not.
    """
    noisy, rejected = [], []
    for (first, last), reason in zip(candidates, _spoiled(blocks, candidates, wvar,
                                                          settings.creep_deg), strict=True):
        reason = reason or _unsteady(blocks, first, last, window_blocks, settings.false_alarm)
        if not reason:
            noisy.append((first, last))
        elif not _overlaps((first, last), kept):
            # With pieces of it still enough for the ordinary detector, those pieces serve.
            rejected.append(rejection_of_blocks(blocks, first, last, reason + _noisier_figures(
                blocks, first, last, reference)))
    return noisy, rejected


def _grouped_poses(blocks: Blocks, kept: list[tuple[int, int]], noisy: list[tuple[int, int]],
                   wvar: np.ndarray, max_gap_blocks: int, creep_deg: float
                   ) -> tuple[list[Pose], list[Rejection]]:
    """Make poses in time order from the still stretches and the noisier holds.

    ``kept`` are the ordinary still stretches and ``noisy`` the noisier holds (weighted by their
    own noise); stretches that continue one orientation after a short interruption join one
    pose. Also returns the still stretches creep or saturation spoiled.
    """
    rejected = []
    groups: list[list[tuple[int, int]]] = []
    for (first, last), reason in zip(kept, _spoiled(blocks, kept, wvar, creep_deg),
                                     strict=True):
        if reason:
            rejected.append(rejection_of_blocks(blocks, first, last, reason))
        elif groups and _same_orientation(blocks, groups[-1], (first, last), max_gap_blocks):
            groups[-1].append((first, last))
        else:
            groups.append([(first, last)])
    poses = [pose_from_blocks(blocks, group) for group in groups]
    noisy_groups: list[list[tuple[int, int]]] = []
    for stretch in noisy:
        if noisy_groups and _same_orientation(blocks, noisy_groups[-1], stretch, max_gap_blocks):
            noisy_groups[-1].append(stretch)
        else:
            noisy_groups.append([stretch])
    poses += [dataclasses.replace(pose_from_blocks(blocks, group), own_noise=True)
              for group in noisy_groups]
    poses.sort(key=lambda pose: pose.start)
    return poses, rejected


def _vetoed_turn(gate: _GyroGate | None, vetoed: list[tuple[int, int]]) -> float:
    """Median rate across gravity over the vetoed stretches, °/s (NaN when unit-free)."""
    if gate is None or gate.turn_deg_s is None or not vetoed:
        return math.nan
    return float(stats.median(np.concatenate([gate.turn_deg_s[a:b] for a, b in vetoed])))


def _held(blocks: Blocks, static: np.ndarray, settle_blocks: int, min_samples: int,
          window_samples: float) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Trim the stretches of static blocks by the settling, [first, last).

    Returns those long enough to be poses, and the holds too short to use.
    """
    kept, short = [], []
    for first, last in _stretches(static):
        # A block is static when the window centred on it is: the stretch already excludes the
        # half window next to motion; trim the settling on top.
        held = int(blocks.n[first:last].sum())
        trimmed = first + settle_blocks, last - settle_blocks
        n = int(blocks.n[trimmed[0]:trimmed[1]].sum()) if trimmed[1] > trimmed[0] else 0
        if n >= min_samples:
            kept.append(trimmed)
        elif held >= least_count(0.3 * window_samples):
            # A stretch starts half a window into the hold and ends half a window before its end:
            # still that long beyond the window, it was a hold too short to use, not a pause.
            short.append((first, last))
    return kept, short


def _overlaps(stretch: tuple[int, int], others: list[tuple[int, int]]) -> bool:
    return any(first < stretch[1] and last > stretch[0] for first, last in others)


def _noisier_holds(blocks: Blocks, relaxed: np.ndarray, kept: list[tuple[int, int]],
                   settle_blocks: int, min_samples: int,
                   threshold: float) -> list[tuple[int, int]]:
    """Stretches that may be holds noisier than the still noise, [first, last) of blocks.

    A stretch of ``relaxed`` windows (quiet gyro, variance under NOISY_WINDOW_RATIO times the
    threshold), trimmed and long enough to be a pose, of which the ordinary poses cover less
    than half, and whose variance trace exceeds the window threshold: noisier than a still
    window may be. Ordinary holds are covered almost whole, and a stretch no noisier than
    they are (a piece of a knocked hold) is left to the ordinary detector, so ordinary holds
    never switch to their own noise.
    """
    found = []
    for first, last in _stretches(relaxed):
        first, last = first + settle_blocks, last - settle_blocks
        if last <= first:
            continue
        n = float(blocks.n[first:last].sum())
        if n < min_samples:
            continue
        covered = sum(float(blocks.n[max(a, first):min(b, last)].sum())
                      for a, b in kept if a < last and b > first)
        if covered < 0.5 * n and scatter_of_blocks(blocks, first, last)[2].sum() > threshold:
            found.append((int(first), int(last)))
    return found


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
    pose = pose_from_blocks(blocks, [(first, last)])
    wander = float(pose.batch_variance.sum() / max(pose.variance.sum(), 1e-300))
    if wander > stats.chi2_ratio_quantile(max(pose.batch_dof, 2), false_alarm):
        return (f"moving: the mean wanders beyond the noise (batch means scatter {wander:.1f}x "
                "the samples)")
    count = last - first
    parts = max(2, count // window_blocks)
    edges = first + (np.arange(parts + 1) * count) // parts
    traces, dofs = np.empty(parts), np.empty(parts)
    for k in range(parts):
        n, _, variance = scatter_of_blocks(blocks, int(edges[k]), int(edges[k + 1]))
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
    variance = scatter_of_blocks(blocks, first, last)[2]
    return (f" (a hold noisier than the rest: accel SD {math.sqrt(variance.sum() / 3):.3g} "
            f"against {math.sqrt(reference / 3):.3g} in the still windows, "
            f"{float(blocks.t_end[last - 1] - blocks.t_start[first]):.1f} s)")


def _still_windows(blocks: Blocks, rate_hz: float | None, settings: DetectorSettings
                   ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Compute the detector's windows and its threshold.

    Returns the half-width in blocks, window means (B, 3), variance traces (B,), which windows
    are complete, the χ² ratio threshold and the still-noise reference.
    """
    half = max(1, nearest_count(window_samples_of(rate_hz, settings) / blocks.length) // 2)
    nw, wmean, wvar = window_stats(blocks, half)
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
    """Give the detector's window in samples.

    Parameters
    ----------
    rate_hz : float or None
        Sample rate; None for a log without time.
    settings : DetectorSettings

    Returns
    -------
    float
    """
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
    stretches = [(int(first) + trim, int(last) - trim) for first, last in zip(edges[:-1], edges[1:],
                                                                         strict=True)
            if last - first - 2 * trim >= settings.min_samples_untimed]
    poses, rejected = [], []
    for (first, last), reason in zip(stretches,
                                     _spoiled(blocks, stretches, wvar, settings.creep_deg),
                                     strict=True):
        if reason:
            rejected.append(rejection_of_blocks(blocks, first, last, reason))
        else:
            poses.append(pose_from_blocks(blocks, [(first, last)]))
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
    """Count the stretches of an untimed log that move smoothly from row to row.

    They are the motions between the holds of a continuous recording (its time left out); a
    concatenation of still poses has none. In a concatenation a pose change is one jump, so the
    readings' difference over ``lag`` rows is above noise for exactly ``lag`` consecutive rows
    around it; in a continuous recording the reading turns over many rows, and that stretch is
    longer than the motion. Over each lag of ``_MOTION_LAGS`` (a fast log moves little from one
    row to the next), a stretch of more than twice ``lag`` + 5 moving differences counts;
    repeated rows (a logger faster than its sensor) are dropped first.

    Parameters
    ----------
    samples : numpy.ndarray, shape (N, 3)
        The rows, raw units.
    floor : float
        The differences' noise floor, raw units (the quantisation).

    Returns
    -------
    int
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
               settings: DetectorSettings, *, creep_samples: int) -> _GyroGate:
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
    for a, b, (sums, n) in centred_pieces(len(gyro), half, rows):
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
        for first, last in _stretches(slow):
            if int(blocks.n[first:last].sum()) >= creep_samples:
                rejected.append(rejection_of_blocks(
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
        for first, last in _stretches(near_still & moving):
            if int(blocks.n[first:last].sum()) >= creep_samples:
                rejected.append(rejection_of_blocks(
                    blocks, first, last,
                    f"creep: the gyro shows turning about a horizontal axis at "
                    f"{float(stats.median(z[first:last])):.0f}x its still scatter (gyro in "
                    f"{used}: no rate in °/s)"))
    return _GyroGate(units=used, recognised=recognised, reason=reason, quiet=~moving,
                     turn_deg_s=None if per_unit is None else np.degrees(turn),
                     level=level, bias_rad_s=None if per_unit is None else level * per_unit,
                     rejected=rejected)


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """[first, last) of every stretch of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def _spoiled(blocks: Blocks, stretches: list[tuple[int, int]], wvar: np.ndarray,
             creep_deg: float) -> list[str]:
    """Why each still stretch [first, last) of blocks cannot serve as a pose ('' when it can).

    All stretches at once: extremes by reduceat, the means of each stretch's first and last
    thirds by cumulative sums.
    """
    if not stretches:
        return []
    firsts, lasts = np.array(stretches).T
    # Stretch by stretch: reduceat over every block needed a copy of the extremes (48 MB at
    # 10^7 rows).
    low = np.array([blocks.low[first:last].min(axis=0) for first, last in stretches])
    high = np.array([blocks.high[first:last].max(axis=0) for first, last in stretches])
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
    for k in range(len(stretches)):
        if np.any(stuck[k]):
            axes = ", ".join("xyz"[i] for i in np.flatnonzero(stuck[k]))
            reasons.append(f"saturated: axis {axes} sits on its range limit")
        elif creeping[k]:
            reasons.append(f"creep: the accel direction drifted {drift_deg[k]:.1f}° during "
                           "the pose")
        else:
            reasons.append("")
    return reasons


def _same_orientation(blocks: Blocks, group: list[tuple[int, int]], stretch: tuple[int, int],
                      max_gap_blocks: int) -> bool:
    """Whether a still stretch continues the previous pose after a short interruption.

    The interruption may last up to three windows (a knock, then settling). Counting both
    halves of an interrupted hold as two poses would flatter the pose count,
    the coverage and the leave-one-out validation (leaving one half out does not leave the
    orientation out).
    """
    if stretch[0] - group[-1][1] > max_gap_blocks:
        return False
    before, after = pose_from_blocks(blocks, group), pose_from_blocks(blocks, [stretch])
    standard_error = np.sqrt(before.batch_variance / before.n + after.batch_variance / after.n)
    return bool(np.all(np.abs(before.mean - after.mean) <= 5 * standard_error))


#: A given interval whose scatter exceeds the log's still noise this many times moved.
MOVING_SCATTER_RATIO = 10.0


def poses_from_intervals(blocks: Blocks, intervals: Iterable[tuple[float, float]], *,
                         rate_hz: float | None = None,
                         settings: DetectorSettings = DEFAULT_SETTINGS) -> list[Pose]:
    """Make poses over given [start, end] intervals (the ``--intervals`` option), checked.

    Checked: no overlaps, inside the log, and still (scatter under ten times the log's still
    noise).

    Parameters
    ----------
    blocks : Blocks
    intervals : iterable of (float, float)
        [start, end] times, s (sample indices for a log without time).
    rate_hz : float or None
        Sample rate; None for a log without time.
    settings : DetectorSettings

    Returns
    -------
    list of Pose
        In time order.

    Raises
    ------
    InputError
        Overlapping intervals, outside the log, or holding one sample or none.
    InsufficientDataError
        An interval that is not still.
    """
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
        pose = pose_from_blocks(blocks, [(int(inside[0]), int(inside[-1]) + 1)])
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


