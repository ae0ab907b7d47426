"""The accelerometer from held poses, and the entry that chooses held poses or a point set."""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fieldcal import coverage, normfit, static, stats, wording
from fieldcal.calibration import AccelQuality, AccelResult, DroppedPose, ErrorSummary
from fieldcal.errors import FieldcalWarning, FitError, InputError, InsufficientDataError, option
from fieldcal.model import AccelModel, ModelKind
from fieldcal.normfit import NormFit
from fieldcal.pipeline.points import (
    PointRun,
    analyse_points,
    fit_points,
    point_result,
    point_set_verdict,
)
from fieldcal.pipeline.rawscale import FORCE_HELPS_BELOW, RawScale, coverage_summary, raw_scale
from fieldcal.pipeline.stream import Reduced, detect, reduce, vetoed_note
from fieldcal.recording import Recording

if TYPE_CHECKING:
    from fieldcal.calibration.thermal import ThermalTerms

#: Largest share of poses the robust step may drop.
MAX_DROPPED_SHARE = 0.2

#: A Birge ratio above this means the poses, not the noise, explain the residuals.
BIRGE_WARNING = 10.0


class OutlierPose(NamedTuple):
    """A pose the robust step of :func:`fit_accel` left out as an outlier, and why."""

    pose: static.Pose
    reason: str


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelRun:
    """The accelerometer's run from held poses: the poses judged, and once fitted their fit.

    Made by :func:`analyse_accel` (``calibration`` None), fitted by :func:`fit_accel`, turned
    into the result by :func:`accel_result`. Pose means and the noise are in the sensor's raw
    units and frame.
    """

    detection: static.Detection
    poses: list[static.Pose]
    coverage: coverage.Coverage
    noise_per_sample: np.ndarray  #: pooled per-axis variance, raw units²
    scale: RawScale  #: the raw unit, and what reads the norm before calibration
    gravity: float
    kind: ModelKind
    calibration: NormFit | None = None
    dropped: list[OutlierPose] = field(default_factory=list)
    #: Per pose: leaving it out leaves poses that cannot observe every parameter (cond(H) > 20).
    weak_folds: np.ndarray | None = None
    #: How the recording compares with docs/recording.md, one line each.
    notes: list[str] = field(default_factory=list)
    #: The gyro's unit was stated (not recognised from the data).
    gyro_units_given: bool = False
    source: str = ""  #: where the samples came from
    reduced: Reduced | None = None  #: the reduction the poses were found in
    #: The temperature terms the fitted poses chose (None: no temperature, or none chosen).
    thermal: ThermalTerms | None = None

    @property
    def units(self) -> str:
        """The raw unit of the accelerometer."""
        return self.scale.units

    @property
    def before(self) -> np.ndarray | None:
        """Norm error of the used poses before calibration, m/s², when a scale is known."""
        return self.scale.norm_error(np.array([p.mean for p in self.poses]), self.gravity)


def choose_model(centre: coverage.Centre, means: np.ndarray) -> tuple[ModelKind, str]:
    """Choose the model the poses call for when none was asked for.

    Faces only that hold all six faces (the six-position design) observe bias and scale on
    every axis but none of the angles between the axes: the full model is refused on them,
    bias-scale is what they determine (exactly, with six poses).

    Parameters
    ----------
    centre : coverage.Centre
        The centre of the pose means (``coverage.estimate_centre``), raw units.
    means : numpy.ndarray, shape (P, 3)
        The pose means, raw units, sensor frame.

    Returns
    -------
    kind : ModelKind
    note : str
        Why, when the model is not the full one ('' when it is).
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

    Parameters
    ----------
    reduced : Reduced
        The recording's blocks (:func:`~fieldcal.pipeline.stream.reduce`).
    detection : static.Detection
        Its poses (:func:`~fieldcal.pipeline.stream.detect`).
    gravity : float
        The local gravity, m/s²: the norm every pose reads once calibrated.
    kind : ModelKind or None
        The model to fit; None chooses it (:func:`choose_model`).
    raw_units : str
        The accelerometer's raw unit as stated, or 'auto'.
    settings : static.DetectorSettings
        Its ``accel_noise`` floors the pooled noise.

    Returns
    -------
    AccelRun
        Not fitted (``calibration`` None).

    Raises
    ------
    InputError
        A physical unit far from gravity, or an ``accel_noise`` the holds contradict.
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
    scale = raw_scale(means, judged, raw_units, gravity)
    blocks = reduced.blocks
    _check_accel_noise(poses, blocks.quantum, settings.accel_noise)
    if reduced.temperature is not None:
        from fieldcal.pipeline.thermal import pose_temperatures  # noqa: PLC0415

        # Refused, or said to be constant, before any fit.
        pose_temperatures(poses, reduced.source, reduced.temperature, warn=True)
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
    """Refuse an --accel-noise the holds contradict.

    It would floor every pose's noise far above what they show, and the 1σ with it (a noise of
    1e6 gave bias 1σ of 7e4 m/s²).
    """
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


def predicted_sigma(run: AccelRun) -> np.ndarray | None:
    """Predict the 1σ of every parameter these poses can deliver, before any fit (docs/method.md).

    The Cramér-Rao bound at a nominal model (bias at the centre of the pose means, equal
    scales from their median distance to it, orthogonal axes) for the pose directions about
    that centre (``run.coverage.centre``) and the measured noise.

    Parameters
    ----------
    run : AccelRun
        Judged (fitted or not).

    Returns
    -------
    numpy.ndarray, shape (9,), or None
        In the order of ``model.PARAMETER_NAMES`` (bias in raw units, scales in raw units per
        m/s², angles in rad); None when some parameter is not observed.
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
    sigma: np.ndarray = np.sqrt(np.clip(diagonal, 0.0, None))
    return sigma


#: Hold time docs/recording.md recommends, seconds.
RECOMMENDED_HOLD_S = 5.0


def recording_notes(detection: static.Detection, poses: list[static.Pose]) -> list[str]:
    """Say where the recording falls short of docs/recording.md.

    Parameters
    ----------
    detection : static.Detection
    poses : list of static.Pose
        The poses used.

    Returns
    -------
    list of str
        One line each, empty when it does not fall short.
    """
    notes = []
    given, recognised = detection.gyro_units, detection.gyro_units_recognised
    if given and recognised and recognised not in ("unknown", given):
        notes.append(f"the gyro was read as {given}, but its data look like {recognised} "
                     f"({detection.gyro_units_reason}): check {option('gyro_units')}")
    if detection.gyro_vetoed:
        notes.append(vetoed_note(detection))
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


def _pose_noise(run: AccelRun, poses: list[static.Pose]) -> np.ndarray:
    return static.pose_mean_variance(poses, run.noise_per_sample)


def fit_accel(run: AccelRun, *, force: bool = False, robust: bool = True) -> AccelRun:
    """Fit the run's poses, refusing insufficient coverage unless forced, and drop outliers.

    The robust step drops, one at a time, the pose whose held-out norm error (the fit without
    it) no noise explains, while at least p + 3 poses and enough coverage remain and at most
    a fifth of the poses have gone. Weak results (marginal coverage, a large Birge ratio) are
    reported as FieldcalWarnings.

    Parameters
    ----------
    run : AccelRun
        From :func:`analyse_accel`.
    force : bool
        Fit coverage judged insufficient.
    robust : bool
        Drop outliers.

    Returns
    -------
    AccelRun
        A new run with ``calibration`` and the poses dropped.

    Raises
    ------
    InsufficientDataError
        Insufficient coverage (unless ``force``), or a fit that failed.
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
    dropped: list[OutlierPose] = []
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
        dropped.append(OutlierPose(pose=poses.pop(worst), reason=reason))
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
    if run.reduced is not None and run.reduced.temperature is not None:
        from fieldcal.pipeline.thermal import accel_terms  # noqa: PLC0415 - with a temperature

        fitted = dataclasses.replace(fitted, thermal=accel_terms(
            poses, run.noise_per_sample, start=result.model, kind=result.kind,
            gravity=run.gravity, source=run.source, unit=run.reduced.temperature))
    _warn_if_weak(fitted)
    return fitted


def _warn_if_weak(run: AccelRun) -> None:
    if run.coverage.verdict is not coverage.Verdict.GOOD:
        warnings.warn(FieldcalWarning(f"pose coverage is {run.coverage.verdict.value}: "
                                      + "; ".join(run.coverage.reasons)), stacklevel=3)
    birge = run.calibration.birge_ratio if run.calibration else math.nan
    if run.thermal is not None:
        # The poses' disagreement left once their temperature is taken into account.
        birge = run.thermal.birge_ratio
    if birge > BIRGE_WARNING:
        warnings.warn(FieldcalWarning(
            f"the poses disagree {birge:.0f}x beyond their noise (Birge ratio): some were not "
            "at rest, or the sensor is not linear; check each pose with inspect"),
            stacklevel=3)


def _outlier(result: NormFit) -> tuple[int | None, str]:
    """Find the pose whose held-out norm error the other poses cannot explain, if any.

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


def accel_result(run: AccelRun) -> AccelResult:
    """Turn a fitted run into the accelerometer's result.

    Parameters
    ----------
    run : AccelRun
        From :func:`fit_accel`.

    Returns
    -------
    AccelResult
        The model (raw units to m/s², sensor frame), its covariance and its quality.

    Raises
    ------
    ValueError
        The run has not been fitted.
    """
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
                       quality=quality, thermal=run.thermal)


def analyse(recording: Recording, *, gravity: float, kind: ModelKind | None = ModelKind.FULL,
            settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
            intervals: list[tuple[float, float]] | None = None,
            points: bool | None = None, keep_motions: bool = True,
            keep_mag: bool = False) -> AccelRun | PointRun:
    """Reduce a recording and judge its accelerometer: held poses, or a point set.

    Parameters
    ----------
    recording : Recording
        With an accelerometer (ax, ay, az).
    gravity : float
        The local gravity, m/s².
    kind : ModelKind or None
        The model; None chooses it for held poses (:func:`choose_model`), full for a point set.
    settings : static.DetectorSettings
        The detector's settings.
    intervals : list of (float, float), optional
        Static poses given as [start, end] times (s, or sample indices without time).
    points : bool or None
        None recognises point sets among untimed logs, True forces point mode, False forbids it.
    keep_motions, keep_mag : bool
        See :func:`~fieldcal.pipeline.stream.reduce`.

    Returns
    -------
    AccelRun or PointRun
        Judged, not fitted.

    Raises
    ------
    InputError
        No accelerometer, options that exclude each other, or durations for an untimed log.
    """
    if "accel" not in recording.triads:
        # fieldcal.api calls this only for a log with an accelerometer: this is for callers of
        # the pipeline itself.
        raise InputError(f"{recording.source} has no accelerometer columns ax, ay, az to "
                         f"calibrate (it holds {', '.join(recording.triads)}): a magnetometer "
                         "is calibrated without one (analyse_mag), a gyro needs one for its "
                         "poses.")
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
    reduced = reduce(recording, settings, per_sample=bool(points), keep_motions=keep_motions,
                     keep_mag=keep_mag)
    verdict = None if intervals is not None else point_set_verdict(reduced, points)
    if verdict is not None:
        return analyse_points(reduced, verdict, gravity=gravity, kind=kind or ModelKind.FULL,
                              raw_units=raw_units)
    detection = detect(reduced, settings, intervals=intervals)
    return analyse_accel(reduced, detection, gravity=gravity, kind=kind, raw_units=raw_units,
                         settings=settings)


def fit(run: AccelRun | PointRun, *, force: bool = False) -> AccelRun | PointRun:
    """Fit a judged accelerometer run (:func:`fit_accel` or :func:`fit_points`).

    Parameters
    ----------
    run : AccelRun or PointRun
    force : bool
        Fit coverage judged insufficient.

    Returns
    -------
    AccelRun or PointRun
        Of the type given, fitted.
    """
    return fit_points(run, force=force) if isinstance(run, PointRun) else fit_accel(run,
                                                                                   force=force)


def result(run: AccelRun | PointRun) -> AccelResult:
    """Turn a fitted accelerometer run into its result (:func:`accel_result`, :func:`point_result`).

    Parameters
    ----------
    run : AccelRun or PointRun

    Returns
    -------
    AccelResult
    """
    return point_result(run) if isinstance(run, PointRun) else accel_result(run)
