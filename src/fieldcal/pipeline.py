"""From a log to an accelerometer calibration: reduce, detect, check coverage, fit, drop outliers.

Pure apart from reading the log through ``fieldcal.io.csv`` chunk by chunk.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fieldcal import accel, coverage, static, stats
from fieldcal.accel import AccelCalibration, ModelKind
from fieldcal.errors import FitError, InputError, InsufficientDataError
from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.io.csv import Chunk, CsvLog
from fieldcal.model import AccelModel

#: Slowest sample rate the static detector works at (a 1 s window needs samples to judge).
MIN_RATE_HZ = 5.0

#: Largest share of poses the robust step may drop.
MAX_DROPPED_SHARE = 0.2


class Dropped(NamedTuple):
    """A pose the robust step left out, and why."""

    pose: static.Pose
    reason: str


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelRun:
    """Everything one accelerometer calibration run found; ``calibration`` is None for inspect."""

    detection: static.Detection
    poses: list[static.Pose]
    coverage: coverage.Coverage
    noise_per_sample: np.ndarray  #: pooled per-axis variance, raw units²
    units: str
    raw_per_m_s2: float | None  #: raw units per m/s² when the raw unit is physical
    gravity: float
    kind: ModelKind
    calibration: AccelCalibration | None = None
    dropped: list[Dropped] = field(default_factory=list)
    #: Per pose: leaving it out leaves poses that cannot observe every parameter (cond(H) > 20).
    weak_folds: np.ndarray | None = None
    #: How the recording compares with docs/recording.md, one line each.
    notes: list[str] = field(default_factory=list)
    #: Counts: the nominal sensitivity (counts per m/s²) and zero (counts) of a standard part.
    nominal_per_m_s2: float | None = None
    nominal_zero: float = 0.0
    #: Why ``before`` is None, one line ("" when it is not).
    before_unavailable: str = ""

    @property
    def before(self) -> np.ndarray | None:
        """Norm error of the used poses, m/s², read with the nominal zero and sensitivity."""
        per_m_s2 = self.raw_per_m_s2 if self.raw_per_m_s2 is not None else self.nominal_per_m_s2
        if per_m_s2 is None:
            return None
        means = np.array([p.mean for p in self.poses]) - self.nominal_zero
        return np.linalg.norm(means, axis=1) / per_m_s2 - self.gravity


UNITS_PER_M_S2 = {"m/s^2": 1.0, "g": 1 / STANDARD_GRAVITY_M_S2}


def guess_units(mean_norm: float) -> str:
    """'m/s^2', 'g' or 'counts' from the mean norm of the pose means."""
    if 8.8 < mean_norm < 10.8:
        return "m/s^2"
    if 0.9 < mean_norm < 1.1:
        return "g"
    return "counts"


def reduce(log: CsvLog, settings: static.DetectorSettings, *,
           gyro_rad_s_per_unit: float = 1.0) -> tuple[static.Blocks, float | None]:
    """Stream the log into blocks; returns them and the sample rate (None without time).

    ``gyro_rad_s_per_unit`` converts the gyro columns to rad/s here, at the boundary.
    """
    if "accel" not in log.triads:
        raise InputError(f"{log.path} has no accelerometer columns ax, ay, az.")
    def gyro_rad_s(chunk: Chunk) -> np.ndarray | None:
        gyro = chunk.triads.get("gyro")
        return gyro if gyro is None or gyro_rad_s_per_unit == 1.0 else gyro * gyro_rad_s_per_unit

    chunks = ((c.t, c.triads["accel"], gyro_rad_s(c)) for c in log.chunks())
    timed_by_column = "t" in log.indices
    return reduce_chunks(chunks, settings, timed=log.timed, rate_hz=log.rate_hz,
                         rate_from_time=timed_by_column, name=str(log.path))


def reduce_chunks(chunks: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray | None]],
                  settings: static.DetectorSettings, *, timed: bool, rate_hz: float | None = None,
                  rate_from_time: bool = True, name: str = "the log",
                  ) -> tuple[static.Blocks, float | None]:
    """Blocks from (t, accel, gyro) chunks; the rate comes from the first chunk's time steps."""
    iterator = iter(chunks)
    first = next(iterator)
    rate = rate_hz
    if timed and rate is None and rate_from_time:
        dt = np.diff(first[0])
        if len(dt) == 0:
            raise InputError(f"{name} has a single sample: record a log.")
        rate = 1.0 / float(stats.median(dt))
        if rate < MIN_RATE_HZ:
            raise InputError(f"{name}: time steps of {1 / rate:g} s ({rate:.3g} Hz); the t column "
                             "must be in seconds (milliseconds? divide by 1000), and static "
                             f"detection needs at least {MIN_RATE_HZ:g} Hz.")
    accumulator = static.BlockAccumulator(static.block_length(rate if timed else None, settings))
    for t, acc, gyro in itertools.chain([first], iterator):
        accumulator.feed(t, acc, gyro)
    blocks = accumulator.finish()
    _check_signal(blocks, name)
    return blocks, rate if timed else None


def _check_signal(blocks: static.Blocks, name: str) -> None:
    low, high = blocks.low.min(axis=0), blocks.high.max(axis=0)
    flat = np.flatnonzero(high - low <= 0)
    if len(flat):
        raise InputError(f"{name}: accel axis {', '.join('xyz'[k] for k in flat)} is "
                         "constant over the whole log (stuck or disconnected sensor?).")
    norms = np.linalg.norm(blocks.mean, axis=1)
    if stats.median(norms) <= 1e-12 * max(float(np.max(np.abs(high))), 1e-300):
        raise InputError(f"{name}: the accelerometer reads zero (no gravity).")


def analyse(log: CsvLog, *, gravity: float, kind: ModelKind = ModelKind.FULL,
            units: str = "auto", settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
            intervals: list[tuple[float, float]] | None = None,
            gyro_rad_s_per_unit: float = 1.0) -> AccelRun:
    """Detect (or take) the static poses of a log and assess their coverage, without fitting."""
    blocks, rate = reduce(log, settings, gyro_rad_s_per_unit=gyro_rad_s_per_unit)
    return analyse_blocks(blocks, rate, timed=log.timed, gravity=gravity, kind=kind, units=units,
                          settings=settings, intervals=intervals, name=str(log.path))


def analyse_blocks(blocks: static.Blocks, rate_hz: float | None, *, timed: bool, gravity: float,
                   kind: ModelKind = ModelKind.FULL, units: str = "auto",
                   settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
                   intervals: list[tuple[float, float]] | None = None,
                   name: str = "the log") -> AccelRun:
    """:func:`analyse` on a reduced recording (arrays in, no files)."""
    if intervals is not None:
        poses = static.poses_from_intervals(blocks, intervals, rate_hz=rate_hz,
                                            settings=settings)
        detection = static.Detection(poses=poses, rejected=[], threshold=math.nan,
                                     noise_reference=math.nan, timed=timed, rate_hz=rate_hz,
                                     sample_count=int(blocks.n.sum()))
    else:
        detection = static.detect(blocks, timed=timed, rate_hz=rate_hz, settings=settings)
        poses = detection.poses
    if not poses:
        shortest = (f"{settings.min_pose_s:g} s" if timed
                    else f"{settings.min_samples_untimed} samples")
        hint = ("" if timed else " A log without a t column is read as still samples split at "
                "pose changes: map its time column with --columns t=NAME or give --rate.")
        raise InsufficientDataError(
            f"{name}: no static pose found. Hold the device still for at least {shortest} "
            f"in each orientation (see docs/recording.md).{hint}")
    means = np.array([p.mean for p in poses])
    if units == "auto":
        units = guess_units(float(stats.median(np.linalg.norm(means, axis=1))))
    raw_per_m_s2 = UNITS_PER_M_S2.get(units)
    if raw_per_m_s2 is not None:
        _check_gravity_level(means, raw_per_m_s2, gravity, units)
    noise = static.pooled_noise(poses, floor=blocks.quantum**2 / 12 + settings.accel_noise**2)
    judged = coverage.assess(means, n_columns=kind.n_parameters)
    nominal_per_m_s2, zero, unavailable = None, 0.0, ""
    if raw_per_m_s2 is None:
        counts_per_g, unavailable = coverage.standard_sensitivity(
            float(stats.median(judged.centre.distances(means))))
        if counts_per_g is not None:
            found, unavailable = coverage.nominal_zero(judged.centre.point, counts_per_g)
            if found is not None:
                nominal_per_m_s2, zero = counts_per_g / STANDARD_GRAVITY_M_S2, found
    return AccelRun(detection=detection, poses=poses, coverage=judged,
                    noise_per_sample=noise, units=units,
                    raw_per_m_s2=raw_per_m_s2, gravity=gravity, kind=kind,
                    notes=recording_notes(detection, poses), nominal_per_m_s2=nominal_per_m_s2,
                    nominal_zero=zero, before_unavailable=unavailable)


def predicted_sigma(run: AccelRun) -> np.ndarray | None:
    """1-σ of every parameter that these poses can deliver, before any fit (METHODS §6).

    The Cramér-Rao bound at a nominal model (bias at the centre of the pose means, equal
    scales from their median distance to it, orthogonal axes) for the pose directions about
    that centre (``run.coverage.centre``) and the measured noise.
    """
    means = np.array([p.mean for p in run.poses])
    centre = run.coverage.centre
    radius = float(stats.median(centre.distances(means)))
    nominal = AccelModel(bias=centre.point, scale=np.full(3, radius / run.gravity),
                         alpha=0.0, beta=0.0, gamma=0.0)
    kind = run.kind
    try:
        bound = accel.cramer_rao(nominal, run.gravity * centre.directions(means),
                                 _pose_noise(run, run.poses), run.gravity, kind)
    except np.linalg.LinAlgError:
        return None
    diagonal = np.diag(bound)
    if not np.all(np.isfinite(diagonal)) or np.any(diagonal[kind.free] <= 0):
        return None
    return np.sqrt(np.clip(diagonal, 0.0, None))


#: Hold time docs/recording.md recommends, seconds.
RECOMMENDED_HOLD_S = 5.0


#: A gyro at rest reading more than this (after unit conversion) has its units wrong.
IMPLAUSIBLE_GYRO_BIAS_RAD_S = math.radians(10.0)


def recording_notes(detection: static.Detection, poses: list[static.Pose]) -> list[str]:
    """Where the recording falls short of docs/recording.md (empty when it does not)."""
    notes = []
    if detection.gyro_bias is not None:
        bias = float(np.linalg.norm(detection.gyro_bias))
        if bias > IMPLAUSIBLE_GYRO_BIAS_RAD_S:
            notes.append(f"the gyro reads {math.degrees(bias):.3g} °/s at rest: are its units "
                         "right (--gyro-units rad/s or deg/s)?")
    if detection.timed and poses:
        held = stats.median(np.array([p.t_end - p.t_start for p in poses]))
        if held < RECOMMENDED_HOLD_S:
            notes.append(f"poses are held a median {held:.1f} s (after trimming); hold each "
                         f"{RECOMMENDED_HOLD_S:g}-20 s for smaller errors")
    if detection.too_short:
        notes.append(f"{detection.too_short} still stretches were too short to use (under "
                     "--min-pose after trimming); hold each pose longer")
    creeps = sum(r.reason.startswith("creep") for r in detection.rejected)
    if creeps:
        notes.append(f"{creeps} stretches crept (slow tipping): support the device rigidly "
                     "while it is held")
    saturated = sum(r.reason.startswith("saturated") for r in detection.rejected)
    if saturated:
        notes.append(f"{saturated} poses hit the sensor's range limit: use a range of at "
                     "least ±2 g")
    if len(poses) < len(coverage.CANONICAL):
        notes.append(f"{len(poses)} poses; the recommended set is the "
                     f"{len(coverage.CANONICAL)} orientations of 6 faces and 8 corners")
    return notes


def _check_gravity_level(means: np.ndarray, raw_per_m_s2: float, gravity: float,
                         units: str) -> None:
    level = float(stats.median(np.linalg.norm(means, axis=1))) / raw_per_m_s2
    # Scale errors of real sensors are a few per cent; 20 % off means a wrong unit or range.
    if not 0.8 * gravity < level < 1.2 * gravity:
        raise InputError(
            f"The static poses read {level:.3g} m/s^2 in {units}, far from gravity "
            f"({gravity:.5g}): wrong --accel-units, or the device was not at rest.")


def _pose_noise(run: AccelRun, poses: list[static.Pose]) -> np.ndarray:
    return np.array([run.noise_per_sample / p.n for p in poses])


def calibrate(run: AccelRun, *, force: bool = False, robust: bool = True) -> AccelRun:
    """Fit the run's poses; refuse insufficient coverage unless ``force``; drop outliers.

    The robust step drops, one at a time, the pose whose held-out norm error (the fit without
    it) no noise explains, while at least p + 3 poses and enough coverage remain and at most
    a fifth of the poses have gone.
    """
    if run.coverage.verdict is coverage.Verdict.INSUFFICIENT and not force:
        rejected = run.detection.rejected
        why = (f" ({len(rejected)} intervals were rejected, first: {rejected[0].reason})"
               if rejected else "")
        raise InsufficientDataError(
            "Pose coverage is insufficient: " + "; ".join(run.coverage.reasons) + why
            + ". Record more orientations (fieldcal inspect gives advice) or pass --force.")
    poses = list(run.poses)
    dropped: list[Dropped] = []
    n_columns = run.kind.n_parameters
    budget = int(MAX_DROPPED_SHARE * len(poses))
    while True:
        means = np.array([p.mean for p in poses])
        try:
            result = accel.calibrate(means, _pose_noise(run, poses), run.gravity,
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
    return dataclasses.replace(
        run, poses=poses, weak_folds=weak, calibration=result, dropped=dropped,
        coverage=(coverage.assess(means, n_columns=n_columns, centre=run.coverage.centre)
                  if dropped else run.coverage))


def _outlier(result: AccelCalibration) -> tuple[int | None, str]:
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
