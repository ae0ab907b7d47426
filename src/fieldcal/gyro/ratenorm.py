"""The seed paper's rate-norm gyro calibration, in Earth-rate mode or on a rate table.

For fibre-optic and ring-laser gyros only (docs/method.md): in every static pose the gyro senses
a rate of known norm, the Earth's (``Ω = 7.292115e-5`` rad/s) or a rate table's, so the pose
means lie on an ellipsoid fitted exactly as the accelerometer's (:func:`fit_rate_norm`, through
:func:`fieldcal.normfit.fit`). Its Cramér–Rao precision is predicted from the pose noise first
(:func:`predict_rate_norm`), and a pose set that cannot deliver a scale (any MEMS gyro in
Earth-rate mode) is refused with that figure. :func:`rate_norm_frame` turns the fit's own frame
into the accelerometer's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fieldcal import lsq
from fieldcal.errors import FitError, InputError, InsufficientDataError, option
from fieldcal.gyro.earthrate import EARTH_RATE_RAD_S, _latitude
from fieldcal.gyro.motions import _FD_STEP, _parameters
from fieldcal.gyro.rotation import _polar, _qexp, _qmatrix, _skew, _unit
from fieldcal.model import AccelModel, ModelKind
from fieldcal.normfit import cramer_rao
from fieldcal.normfit import fit as accel_fit
from fieldcal.stats import median

#: Largest predicted relative scale 1σ the rate-norm method is allowed to deliver by default.
RATE_NORM_SCALE_LIMIT = 0.01
_EARTH_RATE_REMEDY = ("calibrate this gyro from the motions between poses, or hold longer or on "
                      "a rate table")


@dataclass(frozen=True, eq=False)
class RatePrecision:
    """What the rate-norm fit can achieve on a set of poses (:func:`predict_rate_norm`).

    Attributes
    ----------
    ok : bool
        The predicted relative scale 1σ is within ``limit`` on every axis.
    message : str
        One line with the figures when not ``ok``; empty otherwise.
    rate_rad_s : float
        The reference rate, rad/s: the norm of the sensed rate in every pose.
    pose_sigma_rad_s : numpy.ndarray, shape (N,)
        1σ of each pose mean, rad/s, RMS over the axes (bias instability included).
    noise_to_rate : float
        Median of ``pose_sigma_rad_s`` over ``rate_rad_s``: ≲ 0.01 works, ≳ 0.1 does not
        (docs/method.md, Limits).
    scale_sigma : numpy.ndarray, shape (3,)
        Predicted relative 1σ of the three scale factors (Cramér–Rao, dimensionless); inf when
        the poses cannot determine the model.
    bias_sigma_rad_s : numpy.ndarray, shape (3,)
        Predicted 1σ of the bias, rad/s.
    angle_sigma_rad : numpy.ndarray, shape (3,)
        Predicted 1σ of the three non-orthogonality angles, rad (zero for the bias-scale model).
    limit : float
        The relative scale 1σ asked for.
    """

    ok: bool
    message: str
    rate_rad_s: float
    pose_sigma_rad_s: np.ndarray
    noise_to_rate: float
    scale_sigma: np.ndarray
    bias_sigma_rad_s: np.ndarray
    angle_sigma_rad: np.ndarray
    limit: float


@dataclass(frozen=True, eq=False)
class RateNormFit:
    """A gyro calibration ``ω = M·(raw − b)`` from the norm of a known rate in static poses.

    Attributes
    ----------
    model : fieldcal.model.AccelModel
        The triad model of the fit, read for a gyro: ``bias`` raw units, ``scale`` raw units per
        rad/s, ``alpha, beta, gamma`` rad. Its frame is the gyro's own (z on the gyro's z axis,
        x in its x-z plane): a norm cannot see how the gyro is turned against the
        accelerometer.
    correction : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit, that frame.
    offset : numpy.ndarray, shape (3,)
        ``b``, raw units.
    covariance : numpy.ndarray, shape (9, 9)
        Of ``model.as_vector()``; rows and columns of fixed parameters are zero.
    sigma : numpy.ndarray, shape (9,)
        Its 1σ.
    reference_rate_rad_s : float
        The norm fitted to, rad/s.
    residual_rad_s : numpy.ndarray, shape (N,)
        Norm error of each pose after calibration, rad/s.
    cross_validated_rad_s : numpy.ndarray, shape (N,), or None
        Norm error of each pose under the fit without it, rad/s.
    birge_ratio : float
        √(χ²/dof) of the weighted residuals; ≈ 1 when the pose noise explains them (bias
        instability and g-sensitivity raise it).
    inflated : bool
        The χ² test failed and the covariance was scaled up by χ²/dof.
    prediction : RatePrecision
        The precision predicted before the fit.
    """

    model: AccelModel
    correction: np.ndarray
    offset: np.ndarray
    covariance: np.ndarray
    sigma: np.ndarray
    reference_rate_rad_s: float
    residual_rad_s: np.ndarray
    cross_validated_rad_s: np.ndarray | None
    birge_ratio: float
    inflated: bool
    prediction: RatePrecision


def rate_table_reference(rate_table_rad_s: float, latitude_deg: float | None = None) -> float:
    """Return the norm of a gyro's pose mean on a rate table turning about the vertical, rad/s.

    The table adds ``r·u`` to the Earth rate, ``u`` the 'up' of the pose. Over whole turns the
    horizontal Earth rate ``Ω cos φ`` averages out of the body-frame mean and the vertical part
    adds to the table's, so the mean's norm is ``|r + Ω sin φ|`` (``r`` signed, positive
    anticlockwise seen from above). Without the latitude it is ``|r|``, wrong by up to
    ``Ω = 7.3e-5`` rad/s (4e-4 relative at 10 °/s). A pose held over a fraction of a turn keeps
    up to ``Ω cos φ / (π·turns)`` of the horizontal part.

    Parameters
    ----------
    rate_table_rad_s : float
        The table's rate about 'up', rad/s, signed.
    latitude_deg : float, optional
        Geodetic latitude, degrees.
    """
    rate = float(rate_table_rad_s)
    if not math.isfinite(rate) or rate == 0:
        raise InputError(f"Expected a non-zero finite rate-table rate, got {rate_table_rad_s!r}.")
    if latitude_deg is None:
        return abs(rate)
    return abs(rate + EARTH_RATE_RAD_S * math.sin(math.radians(_latitude(latitude_deg))))


def _pose_arrays(means_raw: np.ndarray, noise_var: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    means = np.asarray(means_raw, dtype=float)
    var = np.asarray(noise_var, dtype=float)
    if var.ndim == 1:
        var = np.repeat(var[:, None], 3, axis=1)
    if means.ndim != 2 or means.shape[1] != 3 or var.shape != means.shape:
        raise InputError(f"Expected pose means and their variances of shape (N, 3), got "
                         f"{means.shape} and {var.shape}.")
    if not (np.all(np.isfinite(means)) and np.all(np.isfinite(var)) and np.all(var > 0)):
        raise InputError("Expected finite pose means and positive finite variances.")
    return means, var


def predict_rate_norm(noise_var: np.ndarray, directions: np.ndarray, rate_rad_s: float, *,
                      raw_per_rad_s: float = 1.0, bias_instability_rad_s: float = 0.0,
                      kind: ModelKind = ModelKind.FULL,
                      limit: float = RATE_NORM_SCALE_LIMIT,
                      remedy: str = _EARTH_RATE_REMEDY) -> RatePrecision:
    """Predict the precision of :func:`fit_rate_norm` from the pose noise, before fitting.

    The Cramér–Rao bound of the accelerometer's norm fit (:func:`fieldcal.normfit.cramer_rao`,
    pose directions eliminated) for a nominal gyro of ``raw_per_rad_s`` raw units per rad/s
    sensing ``rate_rad_s`` along ``directions``. A bias does not change it (the norm fit is
    invariant to a shift), and neither do small scale errors, so the nominal gyro suffices.
    The bound is the linearised one: once ``noise_to_rate`` passes ~0.1 the fit does worse
    (docs/method.md, Limits), so a figure ≫ 1 means "no scale at all".

    Parameters
    ----------
    noise_var : numpy.ndarray, shape (N, 3) or (N,)
        Variance of each pose mean, raw units² (the within-pose variance over the samples).
    directions : numpy.ndarray, shape (N, 3)
        Direction of the sensed rate in each pose, sensor frame (any norm). On a rate table
        turning about the vertical: the accelerometer's 'up' times the sign of the rate. In
        Earth-rate mode the horizontal part depends on the unknown heading: the 'up'
        directions then stand in for the geometry of the pose set.
    rate_rad_s : float
        The norm of the sensed rate: :data:`EARTH_RATE_RAD_S` or :func:`rate_table_reference`.
    raw_per_rad_s : float
        Nominal sensitivity, raw units per rad/s (1 for rad/s, 180/π for deg/s).
    bias_instability_rad_s : float
        Bias wander within a pose, rad/s, added to each pose mean's noise in quadrature
        (averaging cannot beat it).
    kind : ModelKind
        FULL (9 parameters) or BIAS_SCALE (6).
    limit : float
        Largest acceptable relative scale 1σ.
    remedy : str
        What the refusal tells the user to do instead (Earth-rate mode's advice by default).

    Returns
    -------
    RatePrecision
    """
    means, var = _pose_arrays(np.asarray(directions, dtype=float), noise_var)
    rate, k = float(rate_rad_s), float(raw_per_rad_s)
    if not (rate > 0 and math.isfinite(rate) and k > 0 and math.isfinite(k)):
        raise InputError(f"Expected a positive rate and sensitivity, got {rate_rad_s!r} rad/s "
                         f"and {raw_per_rad_s!r} raw units per rad/s.")
    norms = np.linalg.norm(means, axis=1)
    if not np.all(norms > 0):
        raise InputError("Expected non-zero rate directions.")
    var = var + (k * float(bias_instability_rad_s)) ** 2
    pose_sigma = np.sqrt(var.mean(axis=1)) / k
    ratio = float(median(pose_sigma)) / rate
    nominal = AccelModel(bias=np.zeros(3), scale=np.full(3, k), alpha=0.0, beta=0.0, gamma=0.0)
    # Poses that fail the rank test get an infinite bound (fieldcal.normfit.cramer_rao).
    bound = cramer_rao(nominal, rate * means / norms[:, None], var, rate, kind)
    sigma = np.sqrt(np.clip(np.diag(bound), 0.0, None))
    scale_sigma = sigma[3:6] / k
    worst = float(np.max(scale_sigma))
    ok = bool(worst <= limit)
    message = "" if ok else (
        f"The rate-norm gyro calibration cannot work on these {len(means)} poses: predicted "
        f"scale 1σ {100 * worst:.3g} % (limit {100 * limit:.3g} %), from a pose-mean noise of "
        f"{median(pose_sigma):.2g} rad/s against a rate of {rate:.4g} rad/s "
        f"(ratio {ratio:.2g}); {remedy}.")
    return RatePrecision(ok=ok, message=message, rate_rad_s=rate, pose_sigma_rad_s=pose_sigma,
                         noise_to_rate=ratio, scale_sigma=scale_sigma,
                         bias_sigma_rad_s=sigma[:3] / k, angle_sigma_rad=sigma[6:],
                         limit=float(limit))


def fit_rate_norm(means_raw: np.ndarray, noise_var: np.ndarray, rate_rad_s: float, *,
                  directions: np.ndarray, raw_per_rad_s: float = 1.0,
                  bias_instability_rad_s: float = 0.0, kind: ModelKind = ModelKind.FULL,
                  limit: float = RATE_NORM_SCALE_LIMIT, force: bool = False,
                  remedy: str = _EARTH_RATE_REMEDY) -> RateNormFit:
    """Calibrate a gyro as the seed paper: the pose means lie on an ellipsoid of known radius.

    In every static pose a gyro senses one rate of known norm: the Earth rate
    (:data:`EARTH_RATE_RAD_S`) or a rate table's (:func:`rate_table_reference`). The pose means
    are fitted exactly as the accelerometer's (:func:`fieldcal.normfit.fit`: Li–Griffiths closed
    form, no guess, then maximum likelihood with the pose noise, 1σ, leave-one-out), after
    :func:`predict_rate_norm` has said the poses can deliver a scale to ``limit``. Only fibre-
    optic and ring-laser gyros pass in Earth-rate mode (docs/method.md, Limits).

    Parameters
    ----------
    means_raw : numpy.ndarray, shape (N, 3)
        Gyro pose means, raw units, N ≥ 10 (FULL) or 6 (BIAS_SCALE; six exactly determined,
        without leave-one-out).
    noise_var : numpy.ndarray, shape (N, 3) or (N,)
        Variance of each pose mean, raw units².
    rate_rad_s : float
        The reference norm, rad/s.
    directions, raw_per_rad_s, bias_instability_rad_s, kind, limit, remedy
        As for :func:`predict_rate_norm`.
    force : bool
        Fit even when the prediction refuses.

    Returns
    -------
    RateNormFit

    Raises
    ------
    InsufficientDataError
        The prediction refuses (its one-line message), or too few poses.
    FitError
        The means lie on no ellipsoid (forced on noise that drowns the rate).
    """
    means, var = _pose_arrays(means_raw, noise_var)
    prediction = predict_rate_norm(var, directions, rate_rad_s, raw_per_rad_s=raw_per_rad_s,
                                   bias_instability_rad_s=bias_instability_rad_s, kind=kind,
                                   limit=limit, remedy=remedy)
    if not prediction.ok and not force:
        raise InsufficientDataError(prediction.message)
    var = var + (float(raw_per_rad_s) * float(bias_instability_rad_s)) ** 2
    result = accel_fit(means, var, prediction.rate_rad_s, kind=kind)
    model = result.model
    return RateNormFit(model=model, correction=model.correction, offset=model.bias,
                       covariance=result.covariance, sigma=result.sigma,
                       reference_rate_rad_s=prediction.rate_rad_s,
                       residual_rad_s=result.residuals,
                       cross_validated_rad_s=result.cross_validated,
                       birge_ratio=result.birge_ratio, inflated=result.inflated,
                       prediction=prediction)


@dataclass(frozen=True, eq=False)
class RateTableFit:
    """A gyro calibration ``ω = M·(raw − b)`` from static attitudes on a rate table.

    In the accelerometer's platform frame (:func:`fit_rate_table`).

    Attributes
    ----------
    correction : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit, accelerometer platform frame.
    offset : numpy.ndarray, shape (3,)
        ``b``, raw units.
    correction_covariance : numpy.ndarray, shape (9, 9)
        Of M's entries, row-major: the norm fit's and the frame rotation's parts.
    scale, scale_sigma : numpy.ndarray, shape (3,)
        The diagonal of ``D = M⁻¹`` and its 1σ, raw units per rad/s.
    misalignment, misalignment_sigma : numpy.ndarray, shape (6,)
        ``C_ij = D_ij / D_ii`` (order :data:`MISALIGNMENT_TERMS`) and its 1σ.
    bias_sigma : numpy.ndarray, shape (3,)
        1σ of ``b``, raw units.
    frame_residual_rad : numpy.ndarray, shape (N,)
        Angle between each pose's calibrated rate and the table axis, rad.
    norm_fit : RateNormFit
        The ellipsoid fit in the gyro's own frame (norm residuals, prediction, Birge ratio).
    """

    correction: np.ndarray
    offset: np.ndarray
    correction_covariance: np.ndarray
    scale: np.ndarray
    scale_sigma: np.ndarray
    misalignment: np.ndarray
    misalignment_sigma: np.ndarray
    bias_sigma: np.ndarray
    frame_residual_rad: np.ndarray
    norm_fit: RateNormFit


def fit_rate_table(means_raw: np.ndarray, noise_var: np.ndarray, up: np.ndarray,
                   rate_table_rad_s: float, *, latitude_deg: float | None = None,
                   raw_per_rad_s: float = 1.0, kind: ModelKind = ModelKind.FULL,
                   limit: float = RATE_NORM_SCALE_LIMIT, force: bool = False) -> RateTableFit:
    """Calibrate a gyro by its rate norm on a rate table turning about the local vertical.

    The result is in the accelerometer's frame.

    In each static attitude on the table the gyro's mean senses ``(r + Ω sin φ)·û``
    (:func:`rate_table_reference`): :func:`fit_rate_norm` fits the ellipsoid (refusing, with
    the predicted figure, poses whose noise drowns the rate), :func:`rate_norm_frame` turns its
    frame into the accelerometer's. The 1σ of M adds the rotation's own (Wahba's problem: the
    scatter of the calibrated rate directions about the table axis over their spread).

    Parameters
    ----------
    means_raw : numpy.ndarray, shape (N, 3)
        Gyro pose means, raw units.
    noise_var : numpy.ndarray, shape (N, 3) or (N,)
        Variance of each pose mean, raw units².
    up : numpy.ndarray, shape (N, 3)
        'Up' of each pose, accelerometer platform frame.
    rate_table_rad_s : float
        The table's rate about 'up', rad/s, signed (positive anticlockwise seen from above).
    latitude_deg : float, optional
        Adds the vertical Earth rate to the table's.
    raw_per_rad_s, kind, limit, force
        As for :func:`fit_rate_norm`.

    Returns
    -------
    RateTableFit

    Raises
    ------
    InsufficientDataError
        The prediction refuses (its one-line message).
    """
    reference = rate_table_reference(rate_table_rad_s, latitude_deg)
    ups = _unit(np.asarray(up, dtype=float).reshape(-1, 3))
    signed = float(rate_table_rad_s) + (0.0 if latitude_deg is None else EARTH_RATE_RAD_S
                                        * math.sin(math.radians(_latitude(latitude_deg))))
    sign = math.copysign(1.0, signed)
    means = np.asarray(means_raw, dtype=float)
    norm_fit = fit_rate_norm(means, noise_var, reference, directions=sign * ups,
                             raw_per_rad_s=raw_per_rad_s, kind=kind, limit=limit, force=force,
                             remedy="hold each attitude longer, or turn the table faster")
    rot = rate_norm_frame(norm_fit, means, ups, latitude_deg=latitude_deg,
                          rate_table_rad_s=rate_table_rad_s)
    m = rot @ norm_fit.correction
    omega = _unit((means - norm_fit.offset) @ m.T)
    cross = np.cross(omega, sign * ups)
    frame_residual = np.arctan2(np.linalg.norm(cross, axis=1),
                                np.sum(omega * sign * ups, axis=1))
    # Wahba's rotation: each direction gives two equations, three unknowns.
    dof = max(2 * len(ups) - 3, 1)
    spread = np.sum(np.eye(3) - np.einsum("ni,nj->nij", ups, ups), axis=0)
    cov_phi = float(np.sum(frame_residual**2)) / dof * np.linalg.inv(spread)
    # M = Exp(φ)·R·M_fit(θ): vec(δM) = J_θ δθ + J_φ δφ, the two parts independent.
    theta = norm_fit.model.as_vector()
    j_theta = np.empty((9, 9))
    for j in range(9):
        step = np.zeros(9)
        step[j] = _FD_STEP * max(1.0, abs(theta[j]))
        shifted = AccelModel.from_vector(theta + step).correction
        j_theta[:, j] = (rot @ shifted - m).ravel() / step[j]
    j_phi = np.stack([(_skew(axis) @ m).ravel() for axis in np.eye(3)], axis=1)
    cov_m = (j_theta @ norm_fit.covariance @ j_theta.T + j_phi @ cov_phi @ j_phi.T)
    base = _parameters(m)
    to_p = np.empty((9, 9))
    for j in range(9):
        step = np.zeros(9)
        step[j] = _FD_STEP * max(1.0, float(np.max(np.abs(m))))
        to_p[:, j] = (_parameters(m + step.reshape(3, 3)) - base) / step[j]
    sigma_p = np.sqrt(np.clip(np.diag(to_p @ cov_m @ to_p.T), 0.0, None))
    return RateTableFit(correction=m, offset=norm_fit.offset, correction_covariance=cov_m,
                        scale=base[:3], scale_sigma=sigma_p[:3], misalignment=base[3:],
                        misalignment_sigma=sigma_p[3:], bias_sigma=norm_fit.sigma[:3],
                        frame_residual_rad=frame_residual, norm_fit=norm_fit)


def rate_norm_frame(fitted: RateNormFit, means_raw: np.ndarray, up: np.ndarray, *,
                    latitude_deg: float | None = None,
                    rate_table_rad_s: float | None = None) -> np.ndarray:
    """Find the rotation from a rate-norm fit's own frame to the accelerometer's platform frame.

    With it, ``R @ fitted.correction`` is the file's full ``M`` (calibrated gyro and
    accelerometer in one frame). ``ω_i = M·(mean_i − b)`` in the fit's frame:

    - on a rate table turning about the vertical, ``R ω_i = (r + Ω sin φ)·û_i``: the rotation
      of Wahba's problem, in closed form (SVD);
    - in Earth-rate mode only ``û_iᵀ R ω_i = Ω sin φ`` is known (the heading is not): a
      linear least-squares ``K`` over the nine entries (no guess), its nearest rotation, then
      Gauss–Newton on SO(3) (:func:`fieldcal.lsq.solve`). It needs 9 poses or more and
      ``latitude_deg``; the first-order sensitivity is ``Ω cos φ``, so it fails only at the
      poles.

    Parameters
    ----------
    fitted : RateNormFit
    means_raw : numpy.ndarray, shape (N, 3)
        The gyro pose means it was fitted to, raw units.
    up : numpy.ndarray, shape (N, 3)
        'Up' of each pose, accelerometer platform frame.
    latitude_deg : float, optional
        Degrees; needed in Earth-rate mode, refines a rate table's norm.
    rate_table_rad_s : float, optional
        The table's signed rate about 'up', rad/s; None in Earth-rate mode.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``R``, rotation, fit frame in, accelerometer platform frame out.

    Raises
    ------
    InsufficientDataError
        Earth-rate mode without the latitude, at a pole, or on poses that do not determine R.
    """
    omega = (np.asarray(means_raw, dtype=float) - fitted.offset) @ fitted.correction.T
    ups = np.asarray(up, dtype=float).reshape(-1, 3)
    if ups.shape != omega.shape:
        raise InputError(f"Expected one 'up' per pose mean, got {ups.shape} and {omega.shape}.")
    ups = _unit(ups)
    if rate_table_rad_s is not None:
        sign = math.copysign(1.0, float(rate_table_rad_s)
                             + (0.0 if latitude_deg is None else
                                EARTH_RATE_RAD_S * math.sin(math.radians(latitude_deg))))
        return _polar((sign * ups).T @ omega)
    if latitude_deg is None:
        raise InsufficientDataError(f"Turning the Earth-rate gyro fit into the accelerometer's "
                                    f"frame needs the latitude: give {option('latitude')}.")
    latitude = math.radians(_latitude(latitude_deg))
    if len(ups) < 9 or math.cos(latitude) < 1e-3:
        raise InsufficientDataError("The Earth rate cannot align the gyro with the "
                                    "accelerometer here: it needs 9 poses or more away from "
                                    "the poles.")
    target = EARTH_RATE_RAD_S * math.sin(latitude)
    rows = np.einsum("ni,nj->nij", ups, omega).reshape(-1, 9)
    if abs(target) > 1e-3 * EARTH_RATE_RAD_S:
        k = np.linalg.lstsq(rows, np.full(len(rows), target), rcond=None)[0]
    else:
        # At the equator the equations are homogeneous: the null vector, scaled below.
        k = np.linalg.svd(rows)[2][-1]
    def evaluate(rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        residual = np.einsum("ni,ij,nj->n", ups, rot, omega) - target
        # d(uᵀ Exp(φ) R ω)/dφ = uᵀ [−(Rω)]× = ((Rω) × u)ᵀ
        return residual, np.cross(omega @ rot.T, ups)

    try:
        solution = lsq.solve(_polar(k.reshape(3, 3)), evaluate,
                             lambda rot, step: _qmatrix(_qexp(step)) @ rot,
                             lambda step, _inverse, _rot: float(np.max(np.abs(step))) < 1e-12,
                             max_iterations=20, damping=None)
    except FitError as err:
        raise InsufficientDataError("The poses do not determine the gyro's rotation against the "
                                    "accelerometer; add poses of other attitudes.") from err
    return solution.x
