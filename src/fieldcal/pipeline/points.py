"""The accelerometer from a point set: every row an observation (a slow tumble)."""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fieldcal import coverage
from fieldcal.calibration import AccelQuality, AccelResult, DroppedPose, ErrorSummary
from fieldcal.errors import FieldcalWarning, InsufficientDataError, option
from fieldcal.model import ModelKind
from fieldcal.pipeline.rawscale import FORCE_HELPS_BELOW, RawScale, coverage_summary, raw_scale
from fieldcal.pipeline.stream import Reduced

if TYPE_CHECKING:
    from fieldcal import points as points_


def point_set_verdict(reduced: Reduced, points: bool | None) -> points_.PointSetVerdict | None:
    """Decide whether to calibrate every row as an observation (a point set).

    Parameters
    ----------
    reduced : Reduced
        Reduced one block per sample.
    points : bool or None
        True forces a point set, False refuses it; None recognises untimed point sets.

    Returns
    -------
    points.PointSetVerdict or None
        None for held poses.
    """
    if points is False or (points is None and reduced.timed):
        return None
    from fieldcal import points as points_  # noqa: PLC0415 - only untimed logs need it

    verdict = points_.looks_like_point_set(reduced.blocks.mean)
    if points:
        return verdict
    return verdict if verdict.is_point_set else None


class PointRun(NamedTuple):
    """The accelerometer's run from a point set: every row judged, and once fitted its ``fit``.

    Made by :func:`analyse_points`, fitted by :func:`fit_points`, turned into the result by
    :func:`point_result`.
    """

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
    """Judge a point set (units, coverage of its directions) without fitting.

    Parameters
    ----------
    reduced : Reduced
        One block per row, raw units, sensor frame.
    verdict : points.PointSetVerdict
        Why it is a point set (:func:`point_set_verdict`).
    gravity : float
        The local gravity, m/s².
    kind : ModelKind
        The model to fit.
    raw_units : str
        The accelerometer's raw unit as stated, or 'auto'.

    Returns
    -------
    PointRun
        Not fitted (``fit`` None).
    """
    samples = reduced.blocks.mean
    judged = coverage.assess(samples, n_columns=kind.n_parameters, noun="rows")
    return PointRun(reduced=reduced, verdict=verdict, coverage=judged,
                    scale=raw_scale(samples, judged, raw_units, gravity), gravity=gravity,
                    kind=kind)


def fit_points(run: PointRun, *, force: bool = False) -> PointRun:
    """Fit every row with equal weight, rejecting rows a knock spoiled (``points``).

    Parameters
    ----------
    run : PointRun
        From :func:`analyse_points`.
    force : bool
        Fit directions whose coverage is judged insufficient.

    Returns
    -------
    PointRun
        A new run with its ``fit``.

    Raises
    ------
    InsufficientDataError
        The directions cover too little of the sphere (unless ``force``).
    """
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
    """Turn a fitted point set into the accelerometer's result.

    Parameters
    ----------
    run : PointRun
        From :func:`fit_points`.

    Returns
    -------
    AccelResult
        Its intervals are the rows kept, as sample indices.

    Raises
    ------
    ValueError
        The point set has not been fitted.
    """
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
