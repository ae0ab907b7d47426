"""The known-norm fit: a triad from static pose means that all have one norm.

The accelerometer's (the norm is gravity, m/s²) and the rate-norm gyro's
(:mod:`fieldcal.gyro.ratenorm`: the Earth rate or a rate table's, rad/s); ``gravity`` below is
that reference norm, whichever it is.

Closed form first (Li-Griffiths ellipsoid, normalised quadric, structured factor;
docs/method.md), then a maximum-likelihood refinement of the norm residual started from it,
then the covariance from the Fisher information and a leave-one-pose-out validation
(docs/method.md, step 3).

Noise model: each pose mean ``y_i = D u_i + b + n_i`` with ``|u_i| = g`` and ``n_i`` zero-mean
with covariance ``diag(noise_var[i])`` (raw units²). To first order the norm residual
``r_i = |M (y_i − b)| − g`` has variance ``(Mᵀẑ_i)ᵀ Σ_i (Mᵀẑ_i)``, and weighted least squares on
it is the maximum-likelihood estimate with the pose directions eliminated; its normal matrix is
the Fisher information ``I(θ) = Σ Jᵢᵀ nᵢ nᵢᵀ Jᵢ / σᵢ²`` of docs/method.md, step 3.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fieldcal import ellipsoid, lsq, rank, stats
from fieldcal.errors import FieldcalWarning, FitError, InsufficientDataError
from fieldcal.model import AccelModel, ModelKind, corrections


@dataclass(frozen=True, kw_only=True, eq=False)
class NormFit:
    """Result of :func:`fit`.

    Attributes
    ----------
    model : AccelModel
        The estimate.
    covariance : ndarray, shape (9, 9)
        Of ``model.as_vector()``; rows and columns of fixed parameters are zero.
    kind : ModelKind
    reference_norm : float
        g, m/s^2.
    residuals : ndarray, shape (N,)
        Norm error of each fitted pose after calibration, m/s^2.
    cross_validated : ndarray, shape (N,) or None
        Norm error of each pose predicted by a fit without it, m/s^2 (None when too few poses;
        NaN for a pose without which the others cannot determine the model).
    cross_validated_variance : ndarray, shape (N,) or None
        Predicted variance of each of those errors (pose noise plus fold-fit uncertainty).
    cross_validated_chi2 : ndarray, shape (N,) or None
        Weighted cost χ² of each fold's fit on its own N − 1 poses.
    birge_ratio : float
        sqrt(χ²/dof) of the weighted residuals; ≈ 1 when the noise model explains them.
    inflated : bool
        True when the χ² test failed (p < 0.01) and the covariance was scaled by χ²/dof.
    """

    model: AccelModel
    covariance: np.ndarray
    kind: ModelKind
    reference_norm: float
    residuals: np.ndarray
    cross_validated: np.ndarray | None
    cross_validated_variance: np.ndarray | None
    cross_validated_chi2: np.ndarray | None
    birge_ratio: float
    inflated: bool

    @property
    def sigma(self) -> np.ndarray:
        """1-σ of ``model.as_vector()``, shape (9,)."""
        return np.asarray(np.sqrt(np.clip(np.diag(self.covariance), 0.0, None)))


# -- closed forms -----------------------------------------------------------------------------
def closed_form(means: np.ndarray, gravity: float) -> AccelModel:
    """Fit the full model with no guess (docs/method.md): LG fit, normalise, structured factor.

    Parameters
    ----------
    means : array_like, shape (N, 3)
        Static pose means, raw units, N ≥ 10.
    gravity : float
        Local gravity, m/s^2.
    """
    quadric = ellipsoid.fit(means)
    if not quadric.is_ellipsoid():
        raise FitError("The pose means do not lie on an ellipsoid.")
    # F = EᵀE/g², so the structured factor of F is E/g.
    correction = gravity * ellipsoid.structured_factor(quadric.shape)
    return AccelModel.from_correction(correction, quadric.centre)


def closed_form_bias_scale(means: np.ndarray, gravity: float) -> AccelModel:
    """Fit an axis-aligned model with no guess: least squares on a x² + b y² + c z² + 2pᵀx = 1.

    Parameters
    ----------
    means : numpy.ndarray, shape (N, 3)
        Pose means, raw units, N ≥ 6.
    gravity : float
        The reference norm (m/s² for gravity).

    Returns
    -------
    AccelModel
        Bias and scales; zero angles.

    Raises
    ------
    FitError
        The means lie on no axis-aligned ellipsoid.
    """
    x = np.asarray(means, dtype=float)
    centre = x.mean(axis=0)
    radius = float(np.sqrt(np.mean(np.sum((x - centre) ** 2, axis=1))))
    u = (x - centre) / radius
    design = np.column_stack([u**2, 2 * u])
    coef, *_ = np.linalg.lstsq(design, np.ones(len(u)), rcond=None)
    diag, lin = coef[:3], coef[3:]
    if not np.all(diag > 0):
        raise FitError("The pose means do not lie on an axis-aligned ellipsoid.")
    centre_u = -lin / diag
    k = 1.0 + np.sum(lin**2 / diag)
    scale = radius * np.sqrt(k / diag) / gravity
    return AccelModel(bias=centre + radius * centre_u, scale=scale, alpha=0.0, beta=0.0,
                      gamma=0.0)


# -- maximum likelihood -----------------------------------------------------------------------
def _batch(thetas: np.ndarray, means: np.ndarray, noise_var: np.ndarray,
           gravity: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (K, N), Jacobians (K, N, 9) and variances (K, N) for K parameter vectors.

    Written out per component on (K, N) arrays, with M's zeros (:func:`model.corrections`)
    left out: :func:`leave_one_out` evaluates N² pairs. The Jacobian is a view of a
    (K, 9, N) array, so that a parameter's column over the poses is contiguous.
    """
    m = corrections(thetas)
    m00, m02, m10, m11, m12, m22 = (m[:, i, j, None] for i, j in
                                    ((0, 0), (0, 2), (1, 0), (1, 1), (1, 2), (2, 2)))
    y0, y1, y2 = (means[None, :, i] - thetas[:, i, None] for i in range(3))
    z0, z1, z2 = m00 * y0 + m02 * y2, m10 * y0 + m11 * y1 + m12 * y2, m22 * y2
    norm = np.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    u0, u1, u2 = z0 / norm, z1 / norm, z2 / norm
    row = (u0 * m00 + u1 * m10, u1 * m11, u0 * m02 + u1 * m12 + u2 * m22)  # ẑᵀM = ∂r/∂y
    jac = np.empty((len(thetas), 9, len(means)))
    for k in range(3):
        np.negative(row[k], out=jac[:, k])
    # dM = −M dD M, so dz = −M dD z and dr = −ẑᵀ M dD z; D = [[sx, 0, sx α], [sy β, sy, sy γ],
    # [0, 0, sz]] (model.AccelModel), so each ∂D/∂θ z has one or two terms.
    sx, sy, alpha, beta, gamma = (thetas[:, k, None] for k in (3, 4, 6, 7, 8))
    jac[:, 3] = -row[0] * (z0 + alpha * z2)
    jac[:, 4] = -row[1] * (beta * z0 + z1 + gamma * z2)
    jac[:, 5] = -row[2] * z2
    jac[:, 6] = -row[0] * sx * z2
    jac[:, 7] = -row[1] * sy * z0
    jac[:, 8] = -row[1] * sy * z2
    variance = sum(row[k] * row[k] * noise_var[None, :, k] for k in range(3))
    return norm - gravity, jac.transpose(0, 2, 1), variance


def residuals_and_jacobian(theta: np.ndarray, means: np.ndarray, noise_var: np.ndarray,
                           gravity: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compute the norm residuals, their Jacobian and their variances at one parameter vector.

    Parameters
    ----------
    theta : numpy.ndarray, shape (9,)
        ``AccelModel.as_vector()``: bias (raw units), scales (raw units per unit of the norm),
        angles (rad).
    means : numpy.ndarray, shape (N, 3)
        Pose means, raw units, sensor frame.
    noise_var : numpy.ndarray, shape (N, 3)
        Per-axis variance of each pose mean, raw units².
    gravity : float
        The reference norm (m/s² for gravity).

    Returns
    -------
    residuals : numpy.ndarray, shape (N,)
        ``|M (y_i − b)| − gravity``, units of the norm.
    jacobian : numpy.ndarray, shape (N, 9)
        Their derivatives in ``theta``.
    variance : numpy.ndarray, shape (N,)
        Their first-order variances from ``noise_var``, units of the norm squared.
    """
    r, jac, var = _batch(np.asarray(theta, dtype=float)[None], means, noise_var, gravity)
    return r[0], jac[0], var[0]


def refine(start: AccelModel, means: np.ndarray, noise_var: np.ndarray, gravity: float,
           kind: ModelKind, *, max_iterations: int = 100) -> tuple[AccelModel, np.ndarray, float]:
    """Maximum-likelihood estimate by Levenberg-Marquardt on the weighted norm residual.

    The weights 1/var(r_i) depend on θ only through the direction of each pose, weakly; they
    are held fixed during each Levenberg-Marquardt pass (so that the cost the pass compares is
    one function) and updated between passes, until a pass starts converged. This is the
    fixed point :func:`leave_one_out` reaches too. The passes run :func:`fieldcal.lsq.solve`.

    Parameters
    ----------
    start : AccelModel
        Starting model (a closed form); a ``bias-scale`` fit holds its angles at zero.
    means : numpy.ndarray, shape (N, 3)
        Pose means, raw units, sensor frame.
    noise_var : numpy.ndarray, shape (N, 3)
        Per-axis variance of each pose mean, raw units².
    gravity : float
        The reference norm (m/s² for gravity).
    kind : ModelKind
        The parameters fitted.
    max_iterations : int
        Levenberg-Marquardt iterations over all passes; a warning when they run out.

    Returns
    -------
    model : AccelModel
        The maximum-likelihood estimate.
    fisher : numpy.ndarray, shape (9, 9)
        Fisher information over the free parameters (zero elsewhere), units of ``theta``⁻².
    cost : float
        The weighted cost χ².

    Raises
    ------
    FitError
        The poses cannot determine the model (singular normal matrix).
    """
    free = kind.free
    theta = start.as_vector()
    if kind is ModelKind.BIAS_SCALE:
        theta[6:] = 0.0

    def moved(th: np.ndarray, step: np.ndarray) -> np.ndarray:
        trial = th.copy()
        trial[free] += step
        return trial

    def negligible(step: np.ndarray, inverse: np.ndarray, _: np.ndarray) -> bool:
        # A negligible fraction of each parameter's standard error: closer than that,
        # rounding decides whether the cost still falls.
        return bool(np.all(np.abs(step) <= 1e-4 * np.sqrt(np.diag(inverse))))

    iterations = 0
    while iterations < max_iterations:
        _, _, var = residuals_and_jacobian(theta, means, noise_var, gravity)
        sqrt_w = np.sqrt(1.0 / var)

        def evaluate(th: np.ndarray, sqrt_w: np.ndarray = sqrt_w
                     ) -> tuple[np.ndarray, np.ndarray | None]:
            r, jac, _ = residuals_and_jacobian(th, means, noise_var, gravity)
            return r * sqrt_w, jac[:, free] * sqrt_w[:, None]

        solution = lsq.solve(theta, evaluate, moved, negligible,
                             max_iterations=max_iterations - iterations, damping=1e-6,
                             min_damping=1e-12, feasible=lambda th: bool(np.all(th[3:6] > 0)),
                             singular="The poses cannot determine the model (singular normal "
                                      "matrix).")
        theta, cost, jw = solution.x, solution.cost, solution.jacobian
        iterations += solution.iterations
        if solution.steps == 0:
            break
    else:
        warnings.warn(f"The maximum-likelihood fit stopped after {max_iterations} iterations "
                      "without converging; its result may be off.", FieldcalWarning,
                      stacklevel=2)
    fisher = np.zeros((9, 9))
    fisher[np.ix_(free, free)] = jw.T @ jw
    return AccelModel.from_vector(theta), fisher, cost


def minimum_poses(kind: ModelKind) -> int:
    """Fewest poses a fit of ``kind`` accepts: as many as its parameters.

    With exactly that many the fit passes through every pose: its residuals are zero, no pose
    can be held out, and its covariance is the pose noise propagated through the solution
    (no χ² to scale it by). Whether such a set is worth fitting is the coverage's call
    (:func:`fieldcal.coverage.assess`: the six faces for ``bias-scale``).

    Parameters
    ----------
    kind : ModelKind
        The model.

    Returns
    -------
    int
        The number of its free parameters.
    """
    return kind.n_parameters


def _initial(means: np.ndarray, gravity: float, kind: ModelKind) -> AccelModel:
    if kind is ModelKind.FULL:
        return closed_form(means, gravity)
    return closed_form_bias_scale(means, gravity)


def fit(means: np.ndarray, noise_var: np.ndarray, gravity: float, *,
              kind: ModelKind = ModelKind.FULL, cross_validate: bool = True) -> NormFit:
    """Calibrate an accelerometer from static pose means; no initial guess.

    Parameters
    ----------
    means : array_like, shape (N, 3)
        Pose means, raw units (any: counts, g, m/s^2), sensor frame.
    noise_var : array_like, shape (N, 3) or (N,)
        Variance of each pose mean per axis, raw units² (from the within-pose scatter).
    gravity : float
        Local gravity, m/s^2.
    kind : ModelKind
        FULL (9 parameters, N ≥ 10) or BIAS_SCALE (6 parameters, N ≥ 6; with 6 exactly
        determined: zero residuals, no leave-one-out, the covariance from ``noise_var`` alone).
    cross_validate : bool
        Compute the leave-one-pose-out norm errors.

    Returns
    -------
    NormFit

    Raises
    ------
    InsufficientDataError
        Too few poses for ``kind``, or poses that cannot determine every parameter.
    FitError
        The means lie on no ellipsoid.
    """
    means = np.asarray(means, dtype=float)
    noise_var = np.asarray(noise_var, dtype=float)
    if noise_var.ndim == 1:
        noise_var = np.repeat(noise_var[:, None], 3, axis=1)
    if means.ndim != 2 or means.shape[1] != 3 or noise_var.shape != means.shape:
        raise ValueError(f"Expected `means` and `noise_var` of shape (N, 3), got {means.shape} "
                         f"and {noise_var.shape}.")
    need = max(minimum_poses(kind), ellipsoid.MIN_POINTS if kind is ModelKind.FULL else 0)
    if len(means) < need:
        raise InsufficientDataError(
            f"The {kind.value} model needs at least {need} static poses, got {len(means)}.")
    if not np.all(noise_var > 0):
        raise ValueError("Expected positive pose-mean variances.")
    start = _initial(means, gravity, kind)
    model, fisher, cost = refine(start, means, noise_var, gravity, kind)
    free = kind.free
    covariance = np.zeros((9, 9))
    inverse = rank.inverse_information(fisher[np.ix_(free, free)])
    if inverse is None:
        raise InsufficientDataError("The poses cannot determine every parameter.")
    covariance[np.ix_(free, free)] = inverse
    dof = len(means) - kind.n_parameters
    birge = math.sqrt(cost / dof) if dof > 0 else float("nan")
    inflated = dof > 0 and cost > dof * stats.chi2_ratio_quantile(dof, 0.01)
    if inflated:
        covariance *= cost / dof
    residual, _, _ = residuals_and_jacobian(model.as_vector(), means, noise_var, gravity)
    loo = (leave_one_out(model, means, noise_var, gravity, kind)
           if cross_validate and len(means) > need else None)
    return NormFit(model=model, covariance=covariance, kind=kind,
                            reference_norm=float(gravity), residuals=residual,
                            cross_validated=None if loo is None else loo.errors,
                            cross_validated_variance=None if loo is None else loo.variance,
                            cross_validated_chi2=None if loo is None else loo.fold_chi2,
                            birge_ratio=birge, inflated=bool(inflated))


def cramer_rao(model: AccelModel, accel_m_s2: np.ndarray, noise_var: np.ndarray, gravity: float,
               kind: ModelKind = ModelKind.FULL) -> np.ndarray:
    """Compute the Cramér-Rao bound of :func:`fit` for poses of known true values.

    The pose directions are nuisance parameters, eliminated as in docs/method.md. Fixed
    parameters get zero rows. Poses whose information fails the rank test
    (:func:`fieldcal.rank.inverse_information`) bound the free parameters by inf: some
    combination of them is not observed at all.

    Parameters
    ----------
    model : AccelModel
        The true model.
    accel_m_s2 : numpy.ndarray, shape (N, 3)
        True value of each pose, platform frame, norm ``gravity`` (m/s² for an accelerometer).
    noise_var : numpy.ndarray, shape (N, 3) or (N,)
        Variance of each pose mean, raw units².
    gravity : float
        The reference norm.
    kind : ModelKind
        The parameters fitted.

    Returns
    -------
    numpy.ndarray, shape (9, 9)
        The bound on the covariance of ``model.as_vector()``.
    """
    noise_var = np.asarray(noise_var, dtype=float)
    if noise_var.ndim == 1:
        noise_var = np.repeat(noise_var[:, None], 3, axis=1)
    points = model.to_raw(accel_m_s2)
    _, jac, var = residuals_and_jacobian(model.as_vector(), points, noise_var, gravity)
    free = kind.free
    jw = jac[:, free] / np.sqrt(var)[:, None]
    bound = np.zeros((9, 9))
    inverse = rank.inverse_information(jw.T @ jw)
    if inverse is None:
        index = np.flatnonzero(free)
        bound[index, index] = np.inf
    else:
        bound[np.ix_(free, free)] = inverse
    return bound


class HeldOut(NamedTuple):
    """Leave-one-pose-out predictions; NaN where the other poses cannot determine the model."""

    errors: np.ndarray  #: norm error of each pose under the fit without it, m/s^2, (N,)
    variance: np.ndarray  #: its predicted variance: pose noise plus fold-fit uncertainty, (N,)
    fold_chi2: np.ndarray  #: weighted cost of each fold's fit on its own poses, (N,)


#: (fold, pose) pairs :func:`leave_one_out` evaluates at once: ~20 floats each, so ~20 MB
#: whatever the pose count (all N² pairs at once took 24 GB for 8,190 poses).
FOLD_PAIRS = 1 << 17


def _fold_equations(thetas: np.ndarray, first: int, means: np.ndarray, noise_var: np.ndarray,
                    gravity: float, free: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray]:
    """Set up the normal equations of folds ``first`` to ``first + K − 1`` at ``thetas`` (K, 9).

    Residuals, variances, Jacobians (free parameters, (K, p, N)), weights and each fold's
    normal matrix and gradient; pose i has no weight in fold i.
    """
    r, jac, var = _batch(thetas, means, noise_var, gravity)
    folds = np.arange(len(thetas))
    weight = 1.0 / var
    weight[folds, first + folds] = 0.0
    j = jac.transpose(0, 2, 1)[:, free]  # (K, p, N), each parameter's row contiguous
    jw = j * np.sqrt(weight)[:, None, :]
    normal = np.matmul(jw, jw.transpose(0, 2, 1))
    gradient = np.matmul(j, (weight * r)[..., None])[..., 0]
    return r, var, j, weight, normal, gradient


def leave_one_out(model: AccelModel, means: np.ndarray, noise_var: np.ndarray, gravity: float,
                  kind: ModelKind, *, iterations: int = 6,
                  fold_pairs: int = FOLD_PAIRS) -> HeldOut:
    """Norm error of each pose under the model fitted to all the others.

    All N folds are refitted by Gauss-Newton on the weighted norm residual, fold i with pose
    i's weight set to zero, each started from the full fit ``model`` (next to every fold's
    maximum, so it converges in two or three steps). The folds step together, a slice of about
    ``fold_pairs`` / N folds at a time (memory O(fold_pairs), time O(N²)), until every fold's
    step is negligible. The variance of a held-out error is var(r_i) + J_i Cov_(i) J_iᵀ, so
    errors divided by its root are N(0, 1) for good poses: the deleted-residual test of the
    robust step.

    Parameters
    ----------
    model : AccelModel
        The fit to every pose.
    means, noise_var, gravity, kind
        As for :func:`refine`.
    iterations : int
        Most Gauss-Newton steps of the folds.
    fold_pairs : int
        (fold, pose) pairs evaluated at once: the memory bound.

    Returns
    -------
    HeldOut
        NaN for a pose without which the others cannot determine the model.
    """
    free = kind.free
    count = len(means)
    size = max(1, fold_pairs // count)
    slices = [slice(first, min(first + size, count)) for first in range(0, count, size)]
    thetas = np.repeat(model.as_vector()[None], count, axis=0)
    observable = np.ones(count, dtype=bool)

    for _ in range(iterations):
        converged = True
        for part in slices:
            _, _, _, _, normal, gradient = _fold_equations(thetas[part], part.start, means,
                                                           noise_var, gravity, free)
            # A fold whose poses cannot determine the model (a face held once) gets NaN. Judged
            # on the correlation form D^-1/2 N D^-1/2, so the units of the parameters do not
            # matter.
            scale = np.sqrt(np.abs(np.diagonal(normal, axis1=1, axis2=2))) + 1e-300
            observable[part] &= (np.linalg.cond(normal / scale[:, :, None] / scale[:, None, :])
                                 < rank.MAX_INFORMATION_CONDITION)
            unobservable = ~observable[part]
            normal[unobservable] = np.eye(normal.shape[1])
            steps = -np.linalg.solve(normal, gradient[..., None])[..., 0]
            steps[unobservable] = 0.0
            standard_error = np.sqrt(np.diagonal(np.linalg.inv(normal), axis1=1, axis2=2))
            thetas[part, free] += steps
            converged &= bool(np.all(np.abs(steps) <= 1e-4 * standard_error))
        if converged:
            break
    errors, variance, fold_chi2 = (np.full(count, np.nan) for _ in range(3))
    for part in slices:
        r, var, j, weight, normal, _ = _fold_equations(thetas[part], part.start, means,
                                                       noise_var, gravity, free)
        here = observable[part]
        normal[~here] = np.eye(normal.shape[1])
        folds = np.arange(part.stop - part.start)
        own = j[folds, :, part.start + folds]  # J of pose i in fold i, (K, p)
        spread = np.einsum("ki,ki->k", own, np.linalg.solve(normal, own[..., None])[..., 0])
        diagonal = part.start + folds
        errors[part] = np.where(here, r[folds, diagonal], np.nan)
        variance[part] = np.where(here, var[folds, diagonal] + spread, np.nan)
        fold_chi2[part] = np.where(here, np.sum(weight * r * r, axis=1), np.nan)
    return HeldOut(errors=errors, variance=variance, fold_chi2=fold_chi2)
