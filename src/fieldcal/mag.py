"""Magnetometer calibration: hard iron, soft iron, coverage and alignment to the accelerometer.

Model (METHODS §5): raw = M⁻¹·m + b + n, with b the hard-iron offset (raw units), M a symmetric
positive definite soft-iron matrix and ‖m‖ = ``field``. :func:`fit` finds (b, M) so that
calibrated = M·(raw − b) has norm ≈ ``field``; a symmetric M leaves a rotation free, which
:func:`align` fixes from the constant dip angle between the field and gravity. :func:`coverage`
says which field directions the samples never saw.

Pure numerics: arrays in, frozen dataclasses out; no scipy on this path.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from typing import NamedTuple

import numpy as np

from fieldcal import coverage as pose_coverage
from fieldcal import ellipsoid, lsq, rank
from fieldcal.errors import FitError, InputError, InsufficientDataError
from fieldcal.magalign import REFUSE_ROTATION_SIGMA_DEG as REFUSE_ROTATION_SIGMA_DEG
from fieldcal.magalign import Alignment as Alignment
from fieldcal.magalign import align as align

#: Fewest samples for a fit: the ellipsoid's 9 parameters with 3 spare (METHODS §6).
MIN_SAMPLES = 12
#: The bias-corrected fit is chosen above this noise-to-field ratio (METHODS §3: the LG bias
#: 1.5·(σ/field)² exceeds 1.5e−4 there, the order of the statistical error of a few thousand
#: samples), and only with at least ALS_MIN_SAMPLES samples (ALS fails near the minimal N).
ALS_ABOVE = 0.01
ALS_MIN_SAMPLES = 300
#: A sample is an outlier beyond this many robust standard deviations of the geometric residual.
OUTLIER_SIGMAS = 4.5
#: Fewest samples for outlier rejection: with fewer, the residual's scale is not estimable
#: robustly next to 9 fitted parameters (static pose sets get their own pose tests).
ROBUST_MIN_SAMPLES = 40
#: Outliers closer than this many samples apart are one burst, with the samples between them.
BURST_GAP = 5
#: cond(H) of the calibrated directions above which the fit is refused (METHODS §6).
REFUSE_CONDITION = 20.0
#: Samples whose thinnest principal spread is under this share of the widest lie in one plane.
PLANAR_BELOW = 0.05
#: A calibrated norm spread (std/mean) above this means the samples are not on an ellipsoid.
REFUSE_SPREAD = 0.2


def _freeze(*arrays: np.ndarray) -> None:
    for array in arrays:
        array.flags.writeable = False


@dataclass(frozen=True)
class DroppedRange:
    """Samples ``start`` to ``stop − 1`` (indices into the input) left out of the fit, and why."""

    start: int
    stop: int
    reason: str


@dataclass(frozen=True, eq=False)
class MagFit:
    """A symmetric magnetometer calibration: calibrated = matrix · (raw − offset).

    Attributes
    ----------
    offset : ndarray, shape (3,)
        Hard-iron offset b, raw units.
    matrix : ndarray, shape (3, 3)
        Symmetric positive definite M, field units per raw unit.
    offset_sigma : ndarray, shape (3,)
        1σ of ``offset``, raw units.
    matrix_sigma : ndarray, shape (3, 3)
        1σ of each element of ``matrix``.
    covariance : ndarray, shape (9, 9)
        Of [b_x, b_y, b_z, M_xx, M_yy, M_zz, M_yz, M_xz, M_xy] for white raw noise ``noise``
        (see _covariance); samples with correlated noise make it optimistic.
    field : float
        The norm calibrated vectors have (the reference field, any unit; 1 when unknown).
    kept : ndarray of bool, shape (N,)
        The samples the fit used.
    dropped : tuple of DroppedRange
        The samples it left out, in index ranges with reasons.
    norm_spread : float
        std/mean of the calibrated norm over the kept samples.
    norm_spread_cv : float or None
        The same over held-out samples: k-fold over contiguous blocks of kept samples, each
        block calibrated by a fit on the others. None when too few samples for three folds
        of 12 (a larger held-out share would test extrapolation to unseen directions).
    noise : float
        Raw noise standard deviation per axis used for the 1σ and the method choice, raw units.
    noise_source : str
        'given' (the larger of it and the fit residual's), 'fit residual' (RMS distance to the
        ellipsoid, corrected for the 9 fitted parameters) or, for the bias-corrected fit,
        'ALS moment matrix singular' (the σ at which the corrected moment matrix turns
        singular: consistent, where a residual is biased low by the noise the fit absorbed).
    method : str
        'li-griffiths' (k-search, then Gauss-Newton on the norm residual) or
        'adjusted-least-squares' (bias-corrected; no refinement, which would bring the bias back).
    method_reason : str
        Why that method was chosen.
    k : float
        The Li-Griffiths constraint parameter of the closed-form start (4 unless elongated).
    condition : float
        cond(H) of the calibrated directions (METHODS §6): observability of the 9 parameters.
    notes : tuple of str
        What the user should know: no outlier rejection on a small set, a residual above the
        given noise.
    """

    offset: np.ndarray
    matrix: np.ndarray
    offset_sigma: np.ndarray
    matrix_sigma: np.ndarray
    covariance: np.ndarray
    field: float
    kept: np.ndarray
    dropped: tuple[DroppedRange, ...]
    norm_spread: float
    norm_spread_cv: float | None
    noise: float
    noise_source: str
    method: str
    method_reason: str
    k: float
    condition: float
    notes: tuple[str, ...] = dataclass_field(default=())

    def __post_init__(self) -> None:
        """Make the arrays read-only."""
        _freeze(self.offset, self.matrix, self.offset_sigma, self.matrix_sigma, self.covariance,
                self.kept)

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated vectors M·(raw − b), shape (N, 3), in the units of ``field``."""
        columns = (np.asarray(raw, dtype=float) - self.offset).T
        return np.ascontiguousarray(_turned(self.matrix, columns).T)


# Symmetric basis S_k for the 6 free elements [xx, yy, zz, yz, xz, xy].
_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
_SYM = np.zeros((6, 3, 3))
for _k, (_i, _j) in enumerate(_PAIRS):
    _SYM[_k, _i, _j] = _SYM[_k, _j, _i] = 1.0


def _sym_from_quadric(quadric: ellipsoid.Quadric, field: float) -> tuple[np.ndarray, np.ndarray]:
    shape = quadric.shape
    if not np.all(np.isfinite(shape)):
        raise FitError("The fitted quadric is degenerate.")
    eig, vec = np.linalg.eigh(0.5 * (shape + shape.T))
    if eig[0] <= 0:
        raise FitError("The fitted quadric is not an ellipsoid (its shape matrix is not "
                       "positive definite).")
    return quadric.centre, field * (vec * np.sqrt(eig)) @ vec.T


def _turned(m: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Give m·x for a (3, 3) matrix and vectors in the columns of a (3, N) array, without BLAS.

    A threaded BLAS starts its threads for this small product (27 ms at 10⁵ vectors, against
    0.5 ms on one thread: issue 20); numpy's own einsum loop costs about the one-thread product.
    """
    return np.asarray(np.einsum("ij,jn->in", m, columns))


def _norms(columns: np.ndarray) -> np.ndarray:
    """Give the norm of each column of a (3, N) array."""
    return np.asarray(np.sqrt(np.einsum("in,in->n", columns, columns)))


def _geometry(columns: np.ndarray, b: np.ndarray, m: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For samples in the columns (3, N): w = raw − b, û = Mw/‖Mw‖, ‖Mw‖ and Mᵀû, per column."""
    w = columns - b[:, None]
    v = _turned(m, w)
    norm = _norms(v)
    u = v / norm
    return w, u, norm, _turned(m.T, u)


def _residuals(columns: np.ndarray, b: np.ndarray, m: np.ndarray, field: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Norm residual ‖M w‖ − field of each sample, its Jacobian and its sensitivity to noise.

    The samples are the columns of ``columns`` (3, N). With w = raw − b and û = Mw/‖Mw‖, the
    Jacobian (N, 9) is over [b, M_xx, M_yy, M_zz, M_yz, M_xz, M_xy]; the sensitivity
    s = ‖Mᵀû‖ turns raw noise along the ellipsoid's normal into norm residual, so residual/s
    is the distance from the sample to the ellipsoid in raw units (to first order).
    """
    w, u, norm, grad = _geometry(columns, b, m)
    # (9, N), one parameter a row: each row is written in one contiguous pass.
    rows = np.empty((9, columns.shape[1]))
    np.negative(grad, out=rows[:3])
    for k, (i, j) in enumerate(_PAIRS):  # ∂‖Mw‖/∂M_k = ûᵀ S_k w
        np.multiply(u[i], w[j], out=rows[3 + k])
        if i != j:
            rows[3 + k] += u[j] * w[i]
    return norm - field, rows.T, _norms(grad)


def _moved(x: tuple[np.ndarray, np.ndarray], step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(b, M) moved by a step of [b, M_xx, M_yy, M_zz, M_yz, M_xz, M_xy] (9,)."""
    m = x[1] + np.einsum("k,kij->ij", step[3:], _SYM)
    if np.linalg.eigvalsh(m)[0] <= 0:
        raise FitError("the refined soft-iron matrix is not positive definite")
    return x[0] + step[:3], m


def _refine(columns: np.ndarray, b: np.ndarray, m: np.ndarray, field: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the norm residual from the closed-form start; samples the columns (3, N).

    The norm residual, not the geometric distance: it is the error the calibrated vectors
    show, and its least squares is the smallest norm spread a symmetric M can give.
    """

    def evaluate(x: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        res, jac, _ = _residuals(columns, x[0], x[1], field)
        return res, jac

    def negligible(step: np.ndarray, _: np.ndarray, x: tuple[np.ndarray, np.ndarray]) -> bool:
        # Against the matrix the step moves to.
        m = x[1] + np.einsum("k,kij->ij", step[3:], _SYM)
        return bool(np.max(np.abs(step[3:])) < 1e-12 * np.max(np.abs(m)))

    solution = lsq.solve((b, m), evaluate, _moved, negligible, max_iterations=10, damping=None,
                         singular="the samples cannot determine every parameter (singular "
                                  "normal matrix)")
    return solution.x


def _covariance(jac: np.ndarray, sensitivity: np.ndarray, sigma: float, method: str
                ) -> np.ndarray:
    """Covariance of [b, M] (9, 9) for raw noise σ per axis.

    Adjusted least squares is near-efficient: the Fisher information of the geometric residual,
    σ⁻² Σ JᵢᵀJᵢ/sᵢ². The norm-residual least squares weighs samples by 1 instead of 1/sᵢ², so its
    covariance is the sandwich (JᵀJ)⁻¹ Jᵀ diag(σ² sᵢ²) J (JᵀJ)⁻¹.
    """
    weighted = jac / sensitivity[:, None] if method == "adjusted-least-squares" else jac
    inverse = rank.inverse_information(weighted.T @ weighted)
    if inverse is None:
        raise InsufficientDataError("The samples cannot observe all nine parameters.")
    if method == "adjusted-least-squares":
        return sigma**2 * inverse
    meat = (jac * (sigma * sensitivity)[:, None] ** 2).T @ jac
    return np.asarray(inverse @ meat @ inverse)


def _closed_form(moments: ellipsoid.Moments, field: float
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """Li-Griffiths' b, M and k from the samples' moments (no refinement)."""
    quadric, k = ellipsoid.fit_with_k(moments)
    b, m = _sym_from_quadric(quadric, field)
    return b, m, k


def _fit_method(columns: np.ndarray, moments: ellipsoid.Moments, field: float, method: str,
                noise: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Fit samples (the columns (3, N), and their moments) by ``method``; b, M and k."""
    if method == "adjusted-least-squares":
        b, m = _sym_from_quadric(ellipsoid.fit_als(moments, noise), field)
        return b, m, 4.0
    b, m, k = _closed_form(moments, field)
    return (*_refine(columns, b, m, field), k)


def _moments(columns: np.ndarray) -> tuple[np.ndarray, ellipsoid.Moments]:
    """Give the monomials (10, N) of samples (columns (3, N)) in their frame, and their moments."""
    frame = ellipsoid.frame(columns.T)
    monomials = ellipsoid.monomials(columns.T, *frame)
    return monomials, ellipsoid.Moments(monomials @ monomials.T, *frame)


def _runs(mask: np.ndarray, gap: int = 1) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of True in ``mask``, merging runs closer than ``gap``."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > gap)
    starts = np.r_[idx[0], idx[breaks + 1]]
    stops = np.r_[idx[breaks], idx[-1]] + 1
    return [(int(s), int(e)) for s, e in zip(starts, stops, strict=True)]


def _saturated(samples: np.ndarray) -> tuple[np.ndarray, list[DroppedRange]]:
    """Find samples with an axis stuck at a rail: many readings equal to that axis's extreme.

    A rail piles readings up on one value; a free axis reaches its extreme once or, quantised,
    about as often as the neighbouring values.
    """
    bad = np.zeros(len(samples), dtype=bool)
    ranges = []
    for axis, name in enumerate("xyz"):
        column = samples[:, axis]
        span = float(np.ptp(column))
        if span == 0:
            continue
        for extreme in (column.max(), column.min()):
            at = column == extreme
            near = (np.abs(column - extreme) <= 0.01 * span) & ~at
            count = int(at.sum())
            if count >= max(5, 0.005 * len(samples)) and count > 4 * int(near.sum()):
                bad |= at
                reason = (f"axis {name} stuck at its rail value {extreme:g} "
                          f"({count} readings): saturated")
                ranges += [DroppedRange(s, e, reason) for s, e in _runs(at)]
    return bad, ranges


def _check_input(samples: np.ndarray) -> None:
    if samples.ndim != 2 or samples.shape[1] != 3:
        raise InputError(f"Magnetometer samples must have shape (N, 3), got {samples.shape}.")
    if not np.all(np.isfinite(samples)):
        bad = int(np.sum(~np.all(np.isfinite(samples), axis=1)))
        raise InputError(f"{bad} magnetometer samples are not finite numbers: remove them.")
    if len(samples) < MIN_SAMPLES:
        raise InsufficientDataError(
            f"A magnetometer fit needs at least {MIN_SAMPLES} samples, got {len(samples)}: "
            "record while turning the device through all orientations.")
    centred = samples - samples.mean(axis=0)
    scale = max(float(np.max(np.abs(samples))), 1e-300)
    if float(np.sqrt(np.mean(np.sum(centred**2, axis=1)))) <= 1e-9 * scale:
        raise InputError(
            f"All {len(samples)} magnetometer readings are the same ({_vec(samples[0])}): "
            "the sensor reads no changing field; check it is on and turn the device while logging.")


def _vec(v: np.ndarray) -> str:
    return ", ".join(f"{x:g}" for x in v)


def _planar(samples: np.ndarray) -> None:
    # The principal spreads from the 3×3 scatter matrix: an SVD of the (N, 3) samples costs
    # twenty times more at 10⁵ samples for the same ratio to 1e-13.
    centred = samples - samples.mean(axis=0)
    scatter = np.linalg.eigvalsh(centred.T @ centred)
    ratio = math.sqrt(max(float(scatter[0]), 0.0) / float(scatter[-1]))
    if ratio < PLANAR_BELOW:
        raise InsufficientDataError(
            f"The magnetometer samples lie in one plane (thickness {100 * ratio:.1f} % of their "
            "extent): the device turned about one axis only; tilt it through all orientations.")


def _distance(columns: np.ndarray, b: np.ndarray, m: np.ndarray, field: float) -> np.ndarray:
    """Signed distance from each sample (a column (3, N)) to the ellipsoid, raw units."""
    v = _turned(m, columns - b[:, None])
    norm = _norms(v)
    # ‖Mᵀû‖ = ‖Mᵀv‖/‖v‖: no pass to make û.
    return np.asarray((norm - field) * norm / _norms(_turned(m.T, v)))


def _outliers(samples: np.ndarray, field: float, kept: np.ndarray
              ) -> tuple[np.ndarray, list[DroppedRange]]:
    """Reject samples off the ellipsoid, refitting iteratively; grouped into bursts."""
    index = np.flatnonzero(kept)
    columns = np.ascontiguousarray(samples[index].T)
    # Each refit is the closed form of a subset: its moments from the monomials of its samples.
    monomials, moments = _moments(columns)

    def fitted(inner: np.ndarray) -> np.ndarray:
        part = monomials[:, inner]
        b, m, _ = _closed_form(moments._replace(gram=part @ part.T), field)
        return _distance(columns, b, m, field)

    # A burst far off the ellipsoid drags the first fit; the worst tenth is left out of it.
    b, m, _ = _closed_form(moments, field)
    res = _distance(columns, b, m, field)
    dev = np.abs(res - np.median(res))
    inner = dev <= np.quantile(dev, 0.9)
    outlier = np.zeros(len(samples), dtype=bool)
    for _ in range(10):
        res = fitted(inner)
        centre = np.median(res[inner])
        # √(n/(n − 9)): the fitted parameters shrink the residuals of the samples fitted.
        robust_sigma = (1.4826 * np.median(np.abs(res[inner] - centre))
                        * math.sqrt(inner.sum() / (inner.sum() - 9)))
        flagged = np.zeros(len(samples), dtype=bool)
        flagged[index[np.abs(res - centre) > OUTLIER_SIGMAS * max(robust_sigma, 1e-12 * field)]] \
            = True
        new = np.zeros(len(samples), dtype=bool)
        for s, e in _runs(flagged, BURST_GAP):
            new[s:e] = True
        new &= kept
        if np.array_equal(new, outlier):
            break
        outlier = new
        inner = ~outlier[index]
        if inner.sum() < MIN_SAMPLES:
            break
    ranges = []
    full_res = np.zeros(len(samples))
    full_res[index] = res
    for s, e in _runs(outlier):
        worst = float(np.max(np.abs(full_res[s:e] - centre)))
        ranges.append(DroppedRange(
            s, e, f"off the ellipsoid by up to {worst / robust_sigma:.0f}× the residual's robust "
                  f"σ ({worst:.3g} raw units): a disturbance (motor, steel nearby)"))
    return outlier, ranges


def _condition(directions: np.ndarray) -> float:
    """cond(H) of unit directions (N, 3), as coverage.condition_number gives it, from HᵀH.

    The SVD of an (N, 9) H costs ten times its 9×9 Gram matrix at 10⁵ samples; a cond(H) up
    to the refusal's 20 reads the same to 1e-13 from either.
    """
    design = pose_coverage.design(directions, 9)
    eig = np.linalg.eigvalsh(design.T @ design)
    return float(np.sqrt(eig[-1] / eig[0])) if eig[0] > 0 else math.inf


def _norm_spread(norm: np.ndarray) -> float:
    """std/mean of calibrated norms."""
    return float(np.std(norm) / np.mean(norm))


def _check_spread(norm: np.ndarray) -> float:
    spread = _norm_spread(norm)
    if not spread <= REFUSE_SPREAD:
        raise FitError(
            f"The magnetometer samples do not lie on an ellipsoid (calibrated norm spread "
            f"{100 * spread:.0f} %): the field changed while logging, or the device was not "
            "turned; record again away from steel, turning through all orientations.")
    return spread


class _Whole(NamedTuple):
    """The fit to every sample, where each cross-validation fold's fit starts."""

    b: np.ndarray  #: (3,)
    m: np.ndarray  #: (3, 3)
    residuals: np.ndarray  #: (N,) norm residuals at (b, M)
    jacobian: np.ndarray  #: (N, 9) their Jacobian


def _cross_validated(columns: np.ndarray, monomials: np.ndarray, moments: ellipsoid.Moments,
                     whole: _Whole, field: float, method: str, noise: float, folds: int
                     ) -> float | None:
    """Give the norm spread of contiguous held-out blocks, each calibrated by a fit to the others.

    Samples are the columns (3, N), with their monomials (10, N) and moments, and ``whole``
    their fit. A fold's sums (its moments, and its normal equations at ``whole``) are those of
    the other blocks (no pass over its samples, and no cancellation as total minus held-out
    would have): the adjusted least squares is its 10×10 moments' eigenproblem; Li-Griffiths'
    Gauss-Newton starts from ``whole``, its first step from those normal equations, which
    saves the closed form and one pass of its iterations (the fold's fixed point is the same).
    """
    # Each held-out block at most a third: a half-sphere fit says nothing of the other half.
    folds = min(folds, columns.shape[1] // MIN_SAMPLES)
    if folds < 3:
        return None
    edges = np.linspace(0, columns.shape[1], folds + 1).astype(int)
    blocks = list(zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True))
    fitted = (_fold_als(monomials, moments, blocks, field, noise)
              if method == "adjusted-least-squares"
              else _fold_lg(columns, whole, blocks, field))
    held = []
    for (lo, hi), fit_ in zip(blocks, fitted, strict=True):
        if fit_ is None:  # the rank tests of the fits: this fold cannot be fitted
            return None
        b, m = fit_
        held.append(_norms(_turned(m, columns[:, lo:hi] - b[:, None])))
    return _norm_spread(np.concatenate(held))


def _others(parts: list[np.ndarray], fold: int) -> np.ndarray:
    """Sum of the parts of every block but ``fold``'s."""
    return np.asarray(np.sum([p for other, p in enumerate(parts) if other != fold], axis=0))


def _fold_als(monomials: np.ndarray, moments: ellipsoid.Moments,
              blocks: list[tuple[int, int]], field: float, noise: float
              ) -> Iterator[tuple[np.ndarray, np.ndarray] | None]:
    """Each fold's adjusted least squares (b, M), from the other blocks' moments."""
    grams = [monomials[:, lo:hi] @ monomials[:, lo:hi].T for lo, hi in blocks]
    for fold in range(len(blocks)):
        try:
            quadric = ellipsoid.fit_als(moments._replace(gram=_others(grams, fold)), noise)
            yield _sym_from_quadric(quadric, field)
        except FitError:
            yield None


def _fold_lg(columns: np.ndarray, whole: _Whole, blocks: list[tuple[int, int]], field: float
             ) -> Iterator[tuple[np.ndarray, np.ndarray] | None]:
    """Each fold's refined Li-Griffiths (b, M), by Gauss-Newton from the whole fit."""
    jac, res = whole.jacobian, whole.residuals
    normals = [jac[lo:hi].T @ jac[lo:hi] for lo, hi in blocks]
    gradients = [jac[lo:hi].T @ res[lo:hi] for lo, hi in blocks]
    for fold, (lo, hi) in enumerate(blocks):
        inverse = rank.inverse_information(_others(normals, fold))
        try:
            if inverse is None:
                raise FitError("singular normal matrix")
            b, m = _moved((whole.b, whole.m), -(inverse @ _others(gradients, fold)))
            train = np.concatenate([columns[:, :lo], columns[:, hi:]], axis=1)
            yield _refine(train, b, m, field)
        except FitError:
            yield None


def fit(samples: np.ndarray, *, field: float = 1.0, noise: float | None = None,
        robust: bool = True, folds: int = 5, method: str | None = None) -> MagFit:
    """Hard- and soft-iron calibration from raw magnetometer samples.

    Parameters
    ----------
    samples : array_like, shape (N, 3)
        Raw readings in any unit (counts, gauss, µT): a point set, static pose means or a
        tumbling log's samples in time order (order matters only for outlier bursts and the
        contiguous cross-validation blocks).
    field : float
        Norm of the calibrated vectors: the local field strength in the unit wanted, 1 if unknown.
    noise : float, optional
        Raw noise standard deviation per axis, raw units. Estimated from the fit's geometric
        residual when not given.
    robust : bool
        Drop bursts of samples off the ellipsoid (iterated fit, 4.5 robust σ of the geometric
        residual, outliers within 5 samples of each other merged into one burst). Saturated
        readings are always dropped.
    folds : int
        Number of contiguous blocks for the cross-validated norm spread.
    method : {None, 'li-griffiths', 'adjusted-least-squares'}
        None chooses: the bias-corrected fit when noise/field > 1 % with ≥ 300 samples.

    Returns
    -------
    MagFit

    Raises
    ------
    InputError
        Wrong shape, non-finite values, or readings that never change.
    InsufficientDataError
        Too few samples, samples in one plane, or directions that cannot observe all nine
        parameters (cond(H) above 20).
    FitError
        No ellipsoid fits the samples (norm spread above 20 %).
    """
    try:
        return _fit(np.asarray(samples, dtype=float), field, noise, robust, folds, method)
    except (FitError, np.linalg.LinAlgError) as err:
        if isinstance(err, FitError) and str(err).startswith("The magnetometer"):
            raise
        raise FitError(
            f"No ellipsoid fits the magnetometer samples ({str(err).rstrip('.')}): the field "
            "changed while logging, or the device was not turned; record again away from "
            "steel, turning through all orientations.") from err


def _check_arguments(samples: np.ndarray, field: float, noise: float | None,
                     method: str | None) -> None:
    _check_input(samples)
    if not field > 0 or not math.isfinite(field):
        raise InputError(f"The reference field must be a positive number, got {field}.")
    if noise is not None and not noise >= 0:
        raise InputError(f"The magnetometer noise must be zero or positive, got {noise}.")
    if method not in (None, "li-griffiths", "adjusted-least-squares"):
        raise InputError(f"Unknown magnetometer fit method {method!r}: use 'li-griffiths' or "
                         "'adjusted-least-squares', or leave it out to choose automatically.")


def _kept(samples: np.ndarray, field: float, robust: bool
          ) -> tuple[np.ndarray, list[DroppedRange], list[str]]:
    """Choose the samples to fit (N,) bool: not saturated, not outliers; ranges dropped; notes."""
    saturated, dropped = _saturated(samples)
    kept = ~saturated
    if kept.sum() < MIN_SAMPLES:
        raise InsufficientDataError(
            f"Only {int(kept.sum())} of {len(samples)} magnetometer samples are not saturated "
            f"({dropped[0].reason}): lower the sensor's gain or move it away from the magnet.")
    _planar(samples[kept])
    notes = []
    if robust and kept.sum() < ROBUST_MIN_SAMPLES:
        notes.append(f"no outlier rejection: it needs at least {ROBUST_MIN_SAMPLES} samples")
    elif robust:
        outlier, ranges = _outliers(samples, field, kept)
        if kept.sum() - outlier.sum() < MIN_SAMPLES:
            raise InsufficientDataError(
                f"{int(outlier.sum())} of {int(kept.sum())} magnetometer samples lie off the "
                "ellipsoid: too few remain; record away from motors and steel.")
        kept &= ~outlier
        dropped += ranges
    return kept, dropped, notes


def _fit_for_noise(used: np.ndarray, moments: ellipsoid.Moments, b: np.ndarray, m: np.ndarray,
                   field: float, noise: float | None, method: str | None, notes: list[str]
                   ) -> tuple[np.ndarray, np.ndarray, float, str, str, str]:
    """Estimate the noise σ and fit by the method its level calls for.

    ``used`` are the samples, columns (3, N), with their ``moments``. Returns b, M, σ (raw
    units), the σ's source, the method and why; appends to ``notes``.
    """
    n = used.shape[1]
    residual_sigma = float(np.sqrt(np.sum(_distance(used, b, m, field) ** 2) / max(n - 9, 1)))
    if noise is None:
        sigma, source = residual_sigma, "fit residual"
    else:
        sigma, source = max(noise, residual_sigma), "given"
        if residual_sigma > 1.5 * noise:
            notes.append(f"the residual ({residual_sigma:.3g}) exceeds the given noise "
                         f"({noise:.3g}): 1σ computed from the residual")
    radius = float(np.exp(-np.mean(np.log(np.linalg.eigvalsh(m / field)))))  # raw per field
    ratio = sigma / radius
    auto = ratio > ALS_ABOVE and n >= ALS_MIN_SAMPLES
    if method == "adjusted-least-squares" or (method is None and auto):
        reason = ("asked for" if method else f"noise/field {ratio:.3g} > {ALS_ABOVE} with "
                  f"{n} samples: bias-corrected fit")
        method = "adjusted-least-squares"
        if noise is None:
            # The residual of a fit shrinks with the noise it absorbed; the σ that makes the
            # ALS moment matrix singular does not (Kukush et al.).
            sigma = ellipsoid.als_noise(moments, 2 * residual_sigma)
            source = "ALS moment matrix singular"
        try:
            b, m, _ = _fit_method(used, moments, field, method, sigma)
        except FitError:
            method = "li-griffiths"
            reason += " failed (not an ellipsoid); Li-Griffiths kept"
    else:
        reason = ("asked for" if method else f"noise/field {ratio:.3g} ≤ {ALS_ABOVE}"
                  if ratio <= ALS_ABOVE else
                  f"only {n} samples (< {ALS_MIN_SAMPLES}) for the bias-corrected fit")
        method = "li-griffiths"
    return b, m, sigma, source, method, reason


def _fit(samples: np.ndarray, field: float, noise: float | None, robust: bool, folds: int,
         method: str | None) -> MagFit:
    _check_arguments(samples, field, noise, method)
    kept, dropped, notes = _kept(samples, field, robust)
    # The samples as columns (3, N): every pass over them then reads contiguous rows.
    used = np.ascontiguousarray(samples[kept].T)
    monomials, moments = _moments(used)
    b, m, k = _closed_form(moments, field)
    _check_spread(_norms(_turned(m, used - b[:, None])))
    b, m = _refine(used, b, m, field)
    b, m, sigma, source, method, reason = _fit_for_noise(used, moments, b, m, field, noise,
                                                         method, notes)
    calibrated = _turned(m, used - b[:, None])
    norm = _norms(calibrated)
    spread = _check_spread(norm)
    condition = _condition((calibrated / norm).T)
    if condition > REFUSE_CONDITION:
        raise InsufficientDataError(
            f"The magnetometer samples cover too few directions to fix the calibration "
            f"(cond(H) = {condition:.3g} > {REFUSE_CONDITION:g}): turn the device through all "
            "orientations, including upside down.")
    res, jac, sensitivity = _residuals(used, b, m, field)
    covariance = _covariance(jac, sensitivity, sigma, method)
    std = np.sqrt(np.diag(covariance))
    matrix_sigma = np.einsum("k,kij->ij", std[3:], _SYM)
    cv = _cross_validated(used, monomials, moments, _Whole(b, m, res, jac), field, method,
                          sigma, folds)
    return MagFit(
        offset=b, matrix=m, offset_sigma=std[:3], matrix_sigma=matrix_sigma,
        covariance=covariance, field=float(field), kept=kept,
        dropped=tuple(sorted(dropped, key=lambda d: d.start)),
        norm_spread=spread, norm_spread_cv=cv, noise=sigma, noise_source=source, method=method,
        method_reason=reason, k=k, condition=condition, notes=tuple(notes))


# --- coverage -------------------------------------------------------------------------------

def _named_directions() -> dict[str, np.ndarray]:
    named = {}
    for v in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
        if not v.any():
            continue
        name = "".join(f"{'+' if c > 0 else '-'}{axis}" for c, axis in zip(v, "XYZ", strict=True)
                       if c)
        named[name] = v / np.linalg.norm(v)
    return named


#: The 26 named directions (6 axes, 12 edges, 8 corners) gaps are reported by.
NAMED_DIRECTIONS = _named_directions()


def _cells(n: int) -> np.ndarray:
    """N near-equal-area cell centres on the unit sphere (Fibonacci lattice), shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + math.sqrt(5)) * i
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


@dataclass(frozen=True)
class Gap:
    """Field directions (sensor frame) no sample saw, around a named direction like '+X-Z'.

    Names use ASCII signs, as coverage.CANONICAL does.
    """

    name: str
    direction: tuple[float, float, float]
    share: float


@dataclass(frozen=True)
class FieldCoverage:
    """How much of the sphere of field directions the samples cover.

    share : covered share of equal-area cells (as many cells as half the samples, 12 to 60);
    condition : cond(H) of the directions (METHODS §6); gaps : largest first;
    verdict : 'good' | 'marginal' | 'insufficient'; advice : one line for the user.
    """

    share: float
    cells: int
    condition: float
    gaps: tuple[Gap, ...]
    verdict: str
    advice: str


def coverage(directions: np.ndarray) -> FieldCoverage:
    """Judge how well calibrated field directions cover the sphere.

    Verdict: 'insufficient' when cond(H) > 20 (the fit is refused), 'marginal' when cond(H) ≥ 5
    or under half the cells are covered, 'good' otherwise.

    Parameters
    ----------
    directions : array_like, shape (N, 3)
        Calibrated field vectors, sensor frame, any norm.

    Returns
    -------
    FieldCoverage

    Raises
    ------
    InputError
        Not a non-empty (N, 3) array.
    """
    u = np.asarray(directions, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3 or len(u) == 0:
        raise InputError(f"Directions must have shape (N, 3), got {u.shape}.")
    u = u / np.linalg.norm(u, axis=1)[:, None]
    n_cells = int(np.clip(len(u) // 2, 12, 60))
    centres = _cells(n_cells)
    hit = np.zeros(n_cells, dtype=bool)
    hit[np.unique(np.argmax(u @ centres.T, axis=1))] = True
    share = float(hit.mean())
    condition = pose_coverage.condition_number(u, 9)
    names = list(NAMED_DIRECTIONS)
    vectors = np.array(list(NAMED_DIRECTIONS.values()))
    missing = centres[~hit]
    nearest = np.argmax(missing @ vectors.T, axis=1) if len(missing) else np.array([], int)
    gaps = []
    for index in np.unique(nearest):
        group = missing[nearest == index]
        mean = group.mean(axis=0)
        mean /= np.linalg.norm(mean)
        gaps.append(Gap(names[index], (float(mean[0]), float(mean[1]), float(mean[2])),
                        len(group) / n_cells))
    gaps.sort(key=lambda g: -g.share)
    if condition > REFUSE_CONDITION:
        verdict = "insufficient"
    elif condition >= 5 or share < 0.5:
        verdict = "marginal"
    else:
        verdict = "good"
    if not gaps:
        advice = "every direction is covered"
    else:
        listed = ", ".join(g.name for g in gaps[:4])
        advice = (f"no samples with the field along {listed} (sensor axes): turn the device so "
                  "those axes point along the field (magnetic north, tilted down by the dip)")
    return FieldCoverage(share, n_cells, condition, tuple(gaps), verdict, advice)
