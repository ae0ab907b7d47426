"""Calibration from a point set: one untimed sample per orientation (Magneto-style files).

A point set is a list of readings in which every row is its own observation of the field: survey
shots, or a log taken while the device turns slowly, with no held poses to average. Each row is
fitted with the same weight (the field model of :mod:`fieldcal.normfit`, structured M), rows that
a knock, vibration or a nearby motor spoiled are rejected by a robust limit on their norm error,
and the noise per sample is estimated from the residuals of the others, so the covariance is
scaled to χ²/dof = 1. The fit is checked by k-fold cross-validation over contiguous blocks of
rows: neighbouring rows of a slow turn are nearly the same sample, so a fold that held out every
k-th row would leak its neighbours into the fit and flatter it.

The noise per sample assumes independent rows. A sensor filtered well below its output rate
gives neighbouring rows correlated noise; the 1-σ values are then too small, and the held-out
errors of the contiguous blocks, larger than the fitted ones, are the sign of it.

Memory is linear in the number of rows (nothing N×N), so 100 000 rows are fine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fieldcal import ellipsoid, normfit, rank, stats
from fieldcal.errors import FitError, InputError, InsufficientDataError
from fieldcal.model import AccelModel, ModelKind

# The thresholds lean towards "point set": held poses fitted as a point set lose little (every
# row is still a sample of the field, only the noise of a pose's rows is correlated), while a
# point set split as held poses becomes one meaningless pose.
#: Consecutive rows at least this far apart (median, radians) are separate orientations.
SEPARATE_ROWS_RAD = 0.1
#: A turn moves the reading at least this far (median, radians) over ``lag`` rows ...
TURN_RAD = 0.03
#: ... and at least this many times the row-to-row step, which bounds the noise.
TURN_OVER_STEP = 2.5
#: Rows over which a turn must show; the untimed splitter's shortest pose is 30 samples, so a
#: log of held poses has most such windows inside one pose.
TURN_LAG_ROWS = 15

#: Consistency factor of the MAD for a normal distribution.
_MAD_TO_SIGMA = 1.482602218505602


@dataclass(frozen=True, kw_only=True)
class PointSetVerdict:
    """Whether an untimed log is a point set rather than a concatenation of held poses.

    Attributes
    ----------
    is_point_set : bool
    reason : str
        One line with the figures that decided.
    step_rad : float
        Median angle between consecutive rows, radians (chord over radius).
    turn_rad : float
        Median angle over ``lag`` rows, radians.
    turn_over_step : float
        ``turn_rad / step_rad``: about 1 for white noise on held poses, a few for coloured
        noise, and grows with ``lag`` for a continuous turn.
    lag : int
        Rows spanned by ``turn_rad``.
    """

    is_point_set: bool
    reason: str
    step_rad: float
    turn_rad: float
    turn_over_step: float
    lag: int


def _radius(samples: np.ndarray) -> float:
    """Estimate the scale of the sphere, raw units.

    The larger of the RMS distance from the mean (the radius when the orientations cover the
    sphere) and the median norm (the radius of a sensor with a small offset, whatever the
    coverage); the larger makes angles smaller, i.e. conservative.
    """
    centred = samples - samples.mean(axis=0)
    rms = math.sqrt(float(np.mean(np.sum(centred**2, axis=1))))
    return max(rms, float(stats.median(np.linalg.norm(samples, axis=1))))


def _angle(chord: float, radius: float) -> float:
    return 2.0 * math.asin(min(1.0, chord / (2.0 * radius)))


def looks_like_point_set(samples: np.ndarray, *, lag: int = TURN_LAG_ROWS) -> PointSetVerdict:
    """Recognise a point set among untimed logs, from the steps between rows.

    Parameters
    ----------
    samples : array_like, shape (N, 3)
        Raw readings in file order, any unit.
    lag : int
        Rows over which a continuous turn must show; keep it under half the shortest held pose
        (30 rows for the untimed splitter).

    Returns
    -------
    PointSetVerdict

    Notes
    -----
    A log of held poses has most row-to-row steps at noise level, and over ``lag`` rows (inside
    one pose, for most rows) the reading stays at noise level too: its wander saturates, even
    when the noise is coloured. A point set is recognised when either

    - consecutive rows are far apart (median angle ≥ ``SEPARATE_ROWS_RAD``): every row is a new
      orientation, as in survey shots or a sparse tumble; or
    - the reading moves steadily (median angle over ``lag`` rows ≥ ``TURN_RAD`` and ≥
      ``TURN_OVER_STEP`` times the median row-to-row step, which bounds the noise from above):
      a slow continuous turn, without plateaus. The ratio keeps a very noisy held pose, whose
      row-to-row steps are as large as its wander, from passing as a turn; repeated rows (a
      logger faster than its sensor) make the row-to-row step zero and the ratio infinite, which
      is right for a turn and harmless for held poses, whose wander is below ``TURN_RAD``.
    """
    x = np.asarray(samples, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"Expected `samples` of shape (N, 3), got {x.shape}.")
    if not np.all(np.isfinite(x)):
        raise InputError("The point set has non-finite values; remove those rows.")
    if len(x) < 3:
        raise InputError(f"Recognising a point set needs at least 3 rows, got {len(x)}.")
    radius = _radius(x)
    if radius == 0:
        return PointSetVerdict(is_point_set=False, reason="all rows are equal", step_rad=0.0,
                               turn_rad=0.0, turn_over_step=float("nan"), lag=0)
    lag = max(1, min(lag, (len(x) - 1) // 2))
    step = _angle(float(stats.median(np.linalg.norm(np.diff(x, axis=0), axis=1))), radius)
    turn = _angle(float(stats.median(np.linalg.norm(x[lag:] - x[:-lag], axis=1))), radius)
    ratio = turn / step if step > 0 else (float("inf") if turn > 0 else float("nan"))
    deg = math.degrees
    if step >= SEPARATE_ROWS_RAD:
        decision = True
        reason = (f"point set: consecutive rows are {deg(step):.1f}° apart (median), each row "
                  "a separate orientation")
    elif turn >= TURN_RAD and ratio >= TURN_OVER_STEP:
        decision = True
        reason = (f"point set: the reading turns {deg(turn):.1f}° over {lag} rows (median), "
                  f"{ratio:.1f}× the {deg(step):.2f}° row-to-row step: a continuous turn "
                  "without held poses")
    else:
        decision = False
        reason = (f"held poses: over {lag} rows the reading moves {deg(turn):.2f}° (median), "
                  f"{ratio:.1f}× the {deg(step):.2f}° row-to-row step: plateaus at noise level")
    return PointSetVerdict(is_point_set=decision, reason=reason, step_rad=step, turn_rad=turn,
                           turn_over_step=ratio, lag=lag)


@dataclass(frozen=True, kw_only=True, eq=False)
class PointCalibration:
    """Result of :func:`calibrate_points`.

    Attributes
    ----------
    model : AccelModel
        The estimate: ``calibrated = M (raw − b)`` with ``|calibrated| = reference_norm``.
    covariance : ndarray, shape (9, 9)
        Of ``model.as_vector()``, scaled so that χ²/dof = 1 (the noise per sample is estimated
        from the residuals); rows and columns of fixed parameters are zero.
    kind : ModelKind
    reference_norm : float
        Field norm the calibration maps to (gravity in m/s^2, or any field unit).
    residuals : ndarray, shape (N,)
        Norm error of every input row under ``model``, units of ``reference_norm``, rejected
        rows included.
    kept : ndarray of bool, shape (N,)
        Rows the fit used.
    rejected_rows : ndarray of int, shape (R,)
        Indices (0-based, into the input rows) of the rejected rows, ascending.
    rejection_limit : float
        A row is rejected when its norm error is further than this from the median norm error
        of the kept rows, units of ``reference_norm``: ``rejection_sigmas`` robust σ.
    rejection_sigmas : float
    rejection_capped : bool
        More rows exceeded the limit than ``max_reject_share`` allows; only the worst went.
    noise_per_sample : float
        1-σ noise of one row per axis, raw units, from the residuals of the kept rows.
    folds : int
        Contiguous blocks of the k-fold cross-validation (0 when it was not run).
    cross_validated : ndarray, shape (N,) or None
        Norm error of each kept row under the fit without its block, units of
        ``reference_norm``; NaN for rejected rows and for a block whose fit failed.
    fold_rms : ndarray, shape (folds,) or None
        RMS of the held-out norm errors of each block (NaN for a failed block).
    """

    model: AccelModel
    covariance: np.ndarray
    kind: ModelKind
    reference_norm: float
    residuals: np.ndarray
    kept: np.ndarray
    rejected_rows: np.ndarray
    rejection_limit: float
    rejection_sigmas: float
    rejection_capped: bool
    noise_per_sample: float
    folds: int
    cross_validated: np.ndarray | None
    fold_rms: np.ndarray | None

    @property
    def sigma(self) -> np.ndarray:
        """1-σ of ``model.as_vector()``, shape (9,)."""
        return np.asarray(np.sqrt(np.clip(np.diag(self.covariance), 0.0, None)))

    @property
    def rows_used(self) -> int:
        """Rows the fit kept."""
        return int(self.kept.sum())

    def residual_rms_max(self) -> tuple[float, float]:
        """(RMS, max |·|) of the kept rows' norm errors, units of ``reference_norm``."""
        summary = stats.rms_and_max(self.residuals[self.kept])
        assert summary is not None  # at least the minimum number of rows is kept
        return summary

    def cross_validated_summary(self) -> tuple[float, float, float] | None:
        """Summarise the held-out norm errors: (RMS, max |·|, spread).

        The spread is std/mean of the held-out calibrated norms. None when not cross-validated
        or every block failed.
        """
        if self.cross_validated is None:
            return None
        errors = self.cross_validated[np.isfinite(self.cross_validated)]
        if len(errors) < 2:
            return None
        summary = stats.rms_and_max(errors)
        assert summary is not None  # errors are finite and not empty
        rms, largest = summary
        norms = self.reference_norm + errors
        return rms, largest, float(np.std(norms) / np.mean(norms))

    def rejection_reason(self) -> str:
        """Why the rejected rows went, one line ('' when none)."""
        if len(self.rejected_rows) == 0:
            return ""
        capped = (" (more exceeded it; only the worst were rejected, at the cap)"
                  if self.rejection_capped else "")
        return (f"norm error beyond {self.rejection_sigmas:.1f} robust σ "
                f"({self.rejection_limit:.3g}) of the other rows: a knock, vibration or a "
                f"disturbing field{capped}")


def row_spans(indices: np.ndarray) -> list[tuple[int, int]]:
    """Group row indices into runs of consecutive rows.

    Parameters
    ----------
    indices : array_like of int, shape (K,)
        Row indices, ascending.

    Returns
    -------
    list of (int, int)
        Inclusive (first, last) pairs.
    """
    rows = np.asarray(indices, dtype=int)
    if len(rows) == 0:
        return []
    runs = np.split(rows, np.flatnonzero(np.diff(rows) != 1) + 1)
    return [(int(run[0]), int(run[-1])) for run in runs]


def row_ranges(indices: np.ndarray, *, limit: int = 12) -> str:
    """Write row indices as ranges, e.g. ``"12, 400-405, 999"``.

    Parameters
    ----------
    indices : array_like of int, shape (K,)
        Row indices, ascending.
    limit : int
        Most ranges written, then ``"... (+N more rows)"``.

    Returns
    -------
    str
    """
    spans = row_spans(indices)
    text = [f"{a}" if a == b else f"{a}-{b}" for a, b in spans[:limit]]
    if len(spans) > limit:
        text.append(f"... (+{sum(b - a + 1 for a, b in spans[limit:])} more rows)")
    return ", ".join(text)


def _norm_errors(model: AccelModel, samples: np.ndarray, reference_norm: float) -> np.ndarray:
    return np.asarray(np.linalg.norm(model.apply(samples), axis=1) - reference_norm)


def _minimum_rows(kind: ModelKind) -> int:
    # One spare row at least: the noise per sample is estimated from the residuals.
    return max(kind.n_parameters + 1, ellipsoid.MIN_POINTS if kind is ModelKind.FULL else 0)


def calibrate_points(samples: np.ndarray, reference_norm: float, *,
                     kind: ModelKind = ModelKind.FULL, rejection_sigmas: float | None = None,
                     max_reject_share: float = 0.1, folds: int = 10,
                     max_rounds: int = 10) -> PointCalibration:
    """Calibrate a triad from a point set: every row one sample of a field of known norm.

    Parameters
    ----------
    samples : array_like, shape (N, 3)
        Raw readings, any unit, in file order (the order defines the cross-validation blocks).
    reference_norm : float
        Norm of the field, in the unit the calibration should output (gravity in m/s^2, or 1).
    kind : ModelKind
        FULL (9 parameters, N ≥ 10) or BIAS_SCALE (6 parameters, N ≥ 7).
    rejection_sigmas : float, optional
        Robust σ (1.4826 × the MAD of the kept rows' norm errors) beyond which a row is
        rejected. Default: the two-sided normal quantile at 1 %/N (Bonferroni), so that a
        clean Gaussian set of any size loses no row with 99 % probability (4.2 σ for 350 rows,
        5.3 σ for 100 000).
    max_reject_share : float
        Most rows rejected, as a share of N; beyond it only the worst go.
    folds : int
        Contiguous blocks for the k-fold cross-validation; 0 or 1 skips it.
    max_rounds : int
        Rounds of fit-and-reject (≥ 1) before the kept set is taken as final; each round
        refits the kept rows and judges every row, so a row rejected early can come back.

    Raises
    ------
    InsufficientDataError
        Too few rows for ``kind``.
    FitError
        The rows do not lie on an ellipsoid, or cannot determine the model.
    """
    x = _checked_rows(samples, reference_norm, kind, max_reject_share, max_rounds)
    count = len(x)
    sigmas = (stats.normal_quantile(0.005 / count) if rejection_sigmas is None
              else float(rejection_sigmas))
    cap = min(int(max_reject_share * count), count - _minimum_rows(kind))
    rounds = _fit_and_reject(x, reference_norm, kind, sigmas, cap, max_rounds)
    kept = rounds.kept
    # With unit noise variance the weighted cost is in raw units², so χ²/dof is the per-axis
    # noise variance of one row, and the covariance is the inverse Fisher information times it.
    noise_var = rounds.cost / (int(kept.sum()) - kind.n_parameters)
    free = kind.free
    covariance = np.zeros((9, 9))
    inverse = rank.inverse_information(rounds.fisher[np.ix_(free, free)])
    if inverse is None:
        raise InsufficientDataError("The rows cannot determine every parameter: turn the device "
                                    "through more orientations.")
    covariance[np.ix_(free, free)] = inverse * noise_var
    model = rounds.model
    cross, fold_rms, used_folds = _k_fold(model, x, kept, reference_norm, kind, folds)
    return PointCalibration(
        model=model, covariance=covariance, kind=kind, reference_norm=float(reference_norm),
        residuals=rounds.errors, kept=kept, rejected_rows=np.flatnonzero(~kept),
        rejection_limit=rounds.limit, rejection_sigmas=sigmas, rejection_capped=rounds.capped,
        noise_per_sample=math.sqrt(noise_var), folds=used_folds, cross_validated=cross,
        fold_rms=fold_rms)


def _checked_rows(samples: np.ndarray, reference_norm: float, kind: ModelKind,
                  max_reject_share: float, max_rounds: int) -> np.ndarray:
    """Check the arguments of :func:`calibrate_points`; the point set (N, 3) as floats."""
    x = np.asarray(samples, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"Expected `samples` of shape (N, 3), got {x.shape}.")
    if not np.all(np.isfinite(x)):
        raise InputError("The point set has non-finite values; remove those rows.")
    if not reference_norm > 0:
        raise ValueError(f"Expected a positive reference norm, got {reference_norm}.")
    if not 0 <= max_reject_share < 0.5:
        raise ValueError(f"Expected 0 ≤ max_reject_share < 0.5, got {max_reject_share}.")
    if max_rounds < 1:
        raise ValueError(f"Expected max_rounds ≥ 1, got {max_rounds}.")
    need = _minimum_rows(kind)
    if len(x) < need:
        raise InsufficientDataError(
            f"The {kind.value} model needs at least {need} rows, got {len(x)}; record more "
            "orientations.")
    return x


class _Rounds(NamedTuple):
    """Where the fit-and-reject rounds of :func:`calibrate_points` ended."""

    model: AccelModel
    fisher: np.ndarray  # (9, 9), of the kept rows at unit noise variance
    cost: float
    errors: np.ndarray  # (N,), norm error of every row, units of reference_norm
    kept: np.ndarray  # (N,) bool
    limit: float  # the last round's rejection limit, units of reference_norm
    capped: bool  # more rows were beyond it than may be rejected


def _fit_and_reject(x: np.ndarray, reference_norm: float, kind: ModelKind, sigmas: float,
                    cap: int, max_rounds: int) -> _Rounds:
    """Refit the kept rows and reject those beyond ``sigmas`` robust σ, until the set holds."""
    count = len(x)
    kept = np.ones(count, dtype=bool)
    model = _closed_form(x, reference_norm, kind)
    for _ in range(max_rounds):
        model, fisher, cost = _refine(model, x[kept], reference_norm, kind)
        errors = _norm_errors(model, x, reference_norm)
        centre = float(stats.median(errors[kept]))
        deviation = np.abs(errors - centre)
        # A floor keeps noise-free (simulated) sets from rejecting rounding.
        mad = max(_MAD_TO_SIGMA * float(stats.median(deviation[kept])), 1e-12 * reference_norm)
        limit = sigmas * mad
        outside = deviation > limit
        capped = int(outside.sum()) > cap
        if capped:
            outside = np.zeros(count, dtype=bool)
            if cap > 0:
                outside[np.argpartition(deviation, count - cap)[count - cap:]] = True
        if np.array_equal(~outside, kept):
            break
        kept = ~outside
    else:
        model, fisher, cost = _refine(model, x[kept], reference_norm, kind)
        errors = _norm_errors(model, x, reference_norm)
    return _Rounds(model=model, fisher=fisher, cost=cost, errors=errors, kept=kept,
                   limit=float(limit), capped=bool(capped))


_PLANAR = ("The rows do not determine an ellipsoid (they lie on a plane or a line): turn the "
           "device about more than one axis.")


def _closed_form(rows: np.ndarray, reference_norm: float, kind: ModelKind) -> AccelModel:
    # A set turned about one axis only lies on a circle: no ellipsoid goes through it. The
    # rank test on [x, y, z, 1] says so whatever the fits below would make of it.
    if not rank.full_column_rank(np.column_stack([rows, np.ones(len(rows))])):
        raise FitError(_PLANAR)
    if kind is ModelKind.FULL:
        return normfit.closed_form(rows, reference_norm)
    return normfit.closed_form_bias_scale(rows, reference_norm)


def _refine(start: AccelModel, rows: np.ndarray, reference_norm: float,
            kind: ModelKind) -> tuple[AccelModel, np.ndarray, float]:
    """Fit by equal-weight maximum likelihood (unit noise variance on every axis of every row).

    Started from ``start``: the previous round's fit, next to this round's.
    """
    try:
        return normfit.refine(start, rows, np.ones_like(rows), reference_norm, kind)
    except FitError as err:  # refine's rank test: the kept rows cannot determine the model
        raise FitError(_PLANAR) from err


def _k_fold(model: AccelModel, x: np.ndarray, kept: np.ndarray, reference_norm: float,
            kind: ModelKind, folds: int) -> tuple[np.ndarray | None, np.ndarray | None, int]:
    """Cross-validate over ``folds`` contiguous blocks of the kept rows.

    Returns the held-out norm errors (N,), the RMS of each block, and the number of blocks (0
    when too few rows to hold a block out).

    Each fold's fit is one Gauss-Newton step from the fit on every kept row, with the block's
    rows taken out of the normal equations: the fold optimum is a noise-sized shift away, where
    the norm residual is linear in θ to far better than that shift, so one step lands on it
    (tests compare with a full refit) at the cost of one Jacobian for all folds. Each training
    set must have twice the rows the model needs: with fewer, the fold fits interpolate noise
    and their errors say little about the calibration.
    """
    rows = np.flatnonzero(kept)
    folds = min(folds, len(rows))
    if folds < 2 or len(rows) - math.ceil(len(rows) / folds) < 2 * _minimum_rows(kind):
        return None, None, 0
    free = kind.free
    theta = model.as_vector()
    r, jac, var = normfit.residuals_and_jacobian(theta, x[rows], np.ones((len(rows), 3)),
                                               reference_norm)
    jw = jac[:, free] / np.sqrt(var)[:, None]
    rw = r / np.sqrt(var)
    normal, gradient = jw.T @ jw, jw.T @ rw
    held_out = np.full(len(x), np.nan)
    fold_rms = np.full(folds, np.nan)
    start = 0
    for j, block in enumerate(np.array_split(rows, folds)):
        part = slice(start, start + len(block))
        start += len(block)
        fold_normal = normal - jw[part].T @ jw[part]
        # Judged on the correlation form, so the units of the parameters do not matter.
        scale = np.sqrt(np.diag(fold_normal).clip(1e-300))
        if (np.linalg.cond(fold_normal / scale[:, None] / scale[None, :])
                > rank.MAX_INFORMATION_CONDITION):
            continue  # the other rows cannot determine the model: no prediction
        fold_theta = theta.copy()
        fold_theta[free] -= np.linalg.solve(fold_normal, gradient - jw[part].T @ rw[part])
        if not np.all(fold_theta[3:6] > 0):
            continue
        fold_model = AccelModel.from_vector(fold_theta)
        held_out[block] = _norm_errors(fold_model, x[block], reference_norm)
        fold_rms[j] = math.sqrt(float(np.mean(held_out[block] ** 2)))
    return held_out, fold_rms, folds
