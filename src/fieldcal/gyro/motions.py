"""Gyroscope calibration from the motions between static poses.

The model is the one of every fieldcal triad (docs/model.md)::

    raw = D · ω + b + noise          ω = M · (raw − b),   M = D⁻¹

with ``ω`` the angular rate in rad/s in the *accelerometer's* platform frame, ``b`` the bias in
raw units and ``D`` a full 3×3 (three scales, six misalignment terms: the gyro's
non-orthogonality and its rotation against the accelerometer).

A motion ``k`` joins two static poses whose calibrated accelerometer gives the unit 'up'
(specific force) directions ``u_before`` and ``u_after``, platform frame. The rotation
``R_k = Exp(θ_1)·Exp(θ_2)···`` integrated from ``M·(raw − b)`` over the motion maps the platform
frame at its end to the one at its start, so

    R_k · u_after = u_before.

The rotation about gravity is invisible to the accelerometer; each motion gives two equations.

Steps, each a pure function of arrays:

1. :func:`still_bias`: ``b`` from the static holds (a mean about the median raw gyro).
2. :func:`first_estimate`: a linear least-squares ``M`` that needs no guess, so raw counts of
   unknown scale, axes of either sign and offset-binary gyros all work. The 'up' direction
   obeys ``du/dt = u × ω`` in the body frame, so ``u_after − u_before = ∫ u × (M·r) dt`` with
   ``r = raw − b``; with ``u(t)`` the calibrated accelerometer direction during the motion
   (hand translation makes it approximate, which only the start tolerates) this is linear in
   the nine entries of ``M``.
3. :func:`fit`: Levenberg–Marquardt on the angles between the predicted and the measured
   'up' after each motion, re-integrating at the full rate; 1σ from the Jacobian scaled by
   the residual variance, per-motion and leave-one-motion-out residuals in degrees.
4. :func:`assess`: whether the motions determine ``M`` at all (too few, axes too alike, turns
   about gravity only): a verdict with reasons, never an exception.

The rotations are integrated as :func:`fieldcal.gyro.rotation.integrate` does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldcal import lsq
from fieldcal.errors import InputError, InsufficientDataError
from fieldcal.gyro.jacobian import _Batch, _check_up, _Directions, _motion_jacobian, _residuals
from fieldcal.gyro.rotation import (
    _check_samples,
    _polar,
    _qexp,
    _qmatrix,
    _skew,
    _steps,
    _unit,
)
from fieldcal.stats import chi2_ratio_quantile, median

#: Order of the six misalignment terms ``C_ij = D_ij / D_ii`` (as ``SimConfig.gyro_misalignment``).
MISALIGNMENT_TERMS = ("xy", "xz", "yx", "yz", "zx", "zy")
_OFF_DIAGONAL = (np.array([0, 0, 1, 1, 2, 2]), np.array([1, 2, 0, 2, 0, 1]))
#: Fewest motions: nine unknowns, two equations per motion, and some left for the residual.
MIN_MOTIONS = 6
#: A motion whose 'up' turns by less than this (degrees) tells nearly nothing.
_TILT_DEG = 10.0
#: Smallest eigenvalue of the mean outer product of the unit rotation axes (1/3 when isotropic).
_AXIS_SPREAD = 0.02
#: Largest condition number of the column-normalised linear system.
_MAX_CONDITION = 1e6
#: Step of the finite differences of the small maps (steps to matrix and to parameters).
_FD_STEP = 1e-6
#: The fit has converged when a step on a current Jacobian is below this.
_STEP_TOLERANCE = 1e-10
#: Steps below this re-take the Jacobian at the new point: the fit is nearly done.
_REFRESH_BELOW = 1e-6


# -- inputs and results --------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Motion:
    """One motion between two static poses.

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,)
        Sample times, s, non-decreasing, N ≥ 2; from the last still samples before the motion
        to the first still samples after it (still samples add only their noise).
    gyro_raw : numpy.ndarray, shape (N, 3)
        Raw gyro readings, raw units, sensor frame.
    up_before, up_after : numpy.ndarray, shape (3,)
        Unit 'up' (calibrated specific-force direction) of the static poses before and after,
        accelerometer platform frame.
    accel_up : numpy.ndarray, shape (N, 3), or None
        Calibrated specific force at each sample, platform frame (any norm: only
        the direction is used). Needed by :func:`first_estimate` only.
    """

    t_s: np.ndarray
    gyro_raw: np.ndarray
    up_before: np.ndarray
    up_after: np.ndarray
    accel_up: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class StillBias:
    """The gyro bias from static holds.

    Attributes
    ----------
    bias : numpy.ndarray, shape (3,)
        Mean raw reading of the still samples within 4 robust standard deviations of their
        median, raw units (the zero offset of an offset-binary gyro included; Earth rate not
        removed: up to 7.3e-5 rad/s, depending on the poses).
    sigma : numpy.ndarray, shape (3,)
        1σ of that mean from the robust scatter (1.4826 × median absolute deviation) of the
        samples about their hold's median, raw units (white noise assumed).
    n_samples : int
        Still samples used.
    """

    bias: np.ndarray
    sigma: np.ndarray
    n_samples: int


@dataclass(frozen=True, eq=False)
class Observability:
    """Whether a set of motions determines the gyro matrix.

    Attributes
    ----------
    ok : bool
        True when nothing below is wrong.
    reasons : tuple of str
        One line each: what cannot be observed and why.
    advice : tuple of str
        One line each: which motion to add.
    n_motions : int
        Motions given.
    n_tilting : int
        Motions whose 'up' turns by at least 10°: the others are turns about gravity, which the
        accelerometer cannot see.
    axis_spread : numpy.ndarray, shape (3,)
        Eigenvalues, ascending, of the mean outer product of the unit raw rotation axes (sensor
        frame); 1/3 each when the axes are spread evenly, near 0 for a direction never turned
        about.
    condition : float
        Condition number of the column-normalised linear system of :func:`first_estimate`
        (inf when singular or when there are no accelerometer directions).
    """

    ok: bool
    reasons: tuple[str, ...]
    advice: tuple[str, ...]
    n_motions: int
    n_tilting: int
    axis_spread: np.ndarray
    condition: float


@dataclass(frozen=True, eq=False)
class GyroFit:
    """A fitted gyro calibration ``ω = M·(raw − b)``.

    Attributes
    ----------
    correction : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit, sensor frame in, accelerometer platform frame out.
    offset : numpy.ndarray, shape (3,)
        ``b``, raw units (as given to :func:`fit`).
    correction_covariance : numpy.ndarray, shape (9, 9)
        Covariance of ``M``'s entries, row-major, (rad/s per raw unit)².
    scale, scale_sigma : numpy.ndarray, shape (3,)
        The diagonal of ``D = M⁻¹`` and its 1σ, raw units per rad/s.
    misalignment, misalignment_sigma : numpy.ndarray, shape (6,)
        ``C_ij = D_ij / D_ii`` in the order of :data:`MISALIGNMENT_TERMS` and its 1σ,
        dimensionless (radians for small angles).
    residual_deg : numpy.ndarray, shape (K,)
        Per motion, the angle between the measured 'up' after it and the one predicted from
        the 'up' before it and the calibrated gyro, degrees.
    loo_residual_deg : numpy.ndarray, shape (K,)
        The same with the motion left out of the fit (one Gauss–Newton step from the full fit
        without it, exact to first order in the residuals), degrees.
    residual_sigma_rad : float
        Residual standard deviation per equation, ``√(Σ angle² / (2K − n))`` for the n terms of
        ``model``, rad; it scales the covariance.
    iterations : int
        Levenberg–Marquardt iterations.
    converged : bool
        The last step changed ``M`` by less than 1e-10 relative.
    model : str
        The terms fitted (:data:`GYRO_MODELS`).
    leverage : numpy.ndarray, shape (K,)
        Per motion, the trace of its block of the hat matrix ``J (JᵀJ)⁻¹ Jᵀ``: how many of the
        terms its own residual decides. They sum to the terms; a motion gives two equations,
        so 2 is the most, where its left-out residual is unbounded.
    """

    correction: np.ndarray
    offset: np.ndarray
    correction_covariance: np.ndarray
    scale: np.ndarray
    scale_sigma: np.ndarray
    misalignment: np.ndarray
    misalignment_sigma: np.ndarray
    residual_deg: np.ndarray
    loo_residual_deg: np.ndarray
    residual_sigma_rad: float
    iterations: int
    converged: bool
    model: str = "full"
    leverage: np.ndarray | None = None


# -- the batch of motions ------------------------------------------------------------------
def _batch(motions: Sequence[Motion], bias_raw: np.ndarray) -> _Batch:
    bias = np.asarray(bias_raw, dtype=float)
    if bias.shape != (3,) or not np.all(np.isfinite(bias)):
        raise InputError(f"Expected a finite gyro bias of 3 values, got {bias_raw!r}.")
    # Every motion checked first (the first bad one is named), then its steps written into
    # the padded arrays one motion at a time: a list of all the steps beside them held the
    # motions' samples twice over (some 100 MB at 10,000 motions).
    for m in motions:
        _check_samples(m.t_s, np.asarray(m.gyro_raw, dtype=float) - bias, "gyro readings")
    length = max((len(m.t_s) - 1 for m in motions), default=1)
    linear = np.zeros((3, len(motions), length))
    coning = np.zeros((3, len(motions), length))
    for k, m in enumerate(motions):
        lin, con = _steps(*_check_samples(m.t_s, np.asarray(m.gyro_raw, dtype=float) - bias,
                                          "gyro readings"))
        linear[:, k, :len(lin)] = lin.T
        coning[:, k, :len(con)] = con.T
    up_before = np.array([_check_up(m.up_before, "up_before") for m in motions]).reshape(-1, 3)
    up_after = np.array([_check_up(m.up_after, "up_after") for m in motions]).reshape(-1, 3)
    return _Batch(linear_parts=linear, coning_parts=coning, up_before=up_before,
                  up_after=up_after)


# -- bias ----------------------------------------------------------------------------------
def still_bias(holds_gyro_raw: Sequence[np.ndarray]) -> StillBias:
    """Estimate the gyro bias from the static holds: a mean about the median, robust to spikes.

    Parameters
    ----------
    holds_gyro_raw : sequence of numpy.ndarray, each shape (N_j, 3)
        Raw gyro readings of each static hold, raw units.

    Returns
    -------
    StillBias

    Raises
    ------
    InsufficientDataError
        No still samples.
    """
    holds = [np.asarray(h, dtype=float).reshape(-1, 3) for h in holds_gyro_raw]
    holds = [h for h in holds if len(h)]
    if not holds:
        raise InsufficientDataError("No still gyro samples for the bias; record at least one "
                                    "static hold.")
    pooled = np.concatenate(holds)
    if not np.all(np.isfinite(pooled)):
        raise InputError("Expected finite gyro readings in the static holds.")
    # About each hold's own median, so that the Earth rate (which differs between poses) and
    # drift do not count as noise.
    deviations = np.concatenate([h - median(h, axis=0) for h in holds])
    noise = 1.4826 * median(np.abs(deviations), axis=0)
    # The median locates, a mean of the samples near it estimates: the median of integer
    # counts is itself an integer (or half), a bias of up to half a count.
    centre = median(pooled, axis=0)
    kept = np.abs(pooled - centre) <= np.maximum(4.0 * noise, 1e-300)
    kept |= pooled == centre
    count = kept.sum(axis=0)
    bias = np.where(kept, pooled, 0.0).sum(axis=0) / count
    return StillBias(bias=bias, sigma=noise / np.sqrt(count), n_samples=len(pooled))


@dataclass(frozen=True, eq=False)
class HoldScatter:
    """How far the static holds' means scatter about the gyro model, against their noise.

    Attributes
    ----------
    birge_ratio : float
        ``√(χ²/dof)`` of the holds' means about the model's prediction, each axis weighted by
        its mean's variance from the hold's own noise; NaN with no degrees of freedom.
    dof : int
        Three per hold less the model's terms the holds fit (the three of the bias, or 12
        with a g-sensitivity).
    inflated : bool
        χ² above its 99th percentile for ``dof`` (the accelerometer's rule): the bias 1σ is
        scaled by ``birge_ratio``.
    """

    birge_ratio: float
    dof: int
    inflated: bool


def hold_scatter(means_raw: np.ndarray, variance_raw2: np.ndarray,
                 predicted_raw: np.ndarray, *, terms: int = 3) -> HoldScatter:
    """Judge the holds' means against the model with the accelerometer's Birge-ratio rule.

    A bias that wanders from hold to hold (temperature, in-run instability) moves each hold's
    mean by more than its white noise allows; the constant bias then misses by that much.

    Parameters
    ----------
    means_raw : numpy.ndarray, shape (N, 3)
        Each hold's mean reading, raw units.
    variance_raw2 : numpy.ndarray, shape (N, 3)
        The variance of each mean from the hold's own noise, raw units².
    predicted_raw : numpy.ndarray, shape (N, 3)
        What the model says each hold reads: the bias, plus the vertical Earth rate where it
        was removed (and ``H f`` with a g-sensitivity), raw units.
    terms : int
        The model's terms the holds fit, taken off the degrees of freedom: 3 for the bias,
        12 with a g-sensitivity.

    Returns
    -------
    HoldScatter
    """
    means = np.asarray(means_raw, dtype=float).reshape(-1, 3)
    variance = np.asarray(variance_raw2, dtype=float).reshape(-1, 3)
    usable = np.all(variance > 0, axis=1) & np.all(np.isfinite(means), axis=1)
    dof = 3 * int(usable.sum()) - terms
    if dof <= 0:
        return HoldScatter(birge_ratio=math.nan, dof=max(dof, 0), inflated=False)
    residual = means[usable] - np.asarray(predicted_raw, dtype=float).reshape(-1, 3)[usable]
    cost = float(np.sum(residual * residual / variance[usable]))
    return HoldScatter(birge_ratio=math.sqrt(cost / dof), dof=dof,
                       inflated=cost > dof * chi2_ratio_quantile(dof, 0.01))


def _linear_system(motions: Sequence[Motion], bias_raw: np.ndarray) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """Rows A (3K, 9) and y (3K,) of ``A · vec(M) = y``, vec row-major (module docstring, 2)."""
    bias = np.asarray(bias_raw, dtype=float)
    rows, rhs = [], []
    for m in motions:
        if m.accel_up is None:
            raise InputError("Expected the accelerometer directions `accel_up` during every "
                             "motion for the linear first estimate.")
        t, raw = _check_samples(m.t_s, np.asarray(m.gyro_raw, dtype=float) - bias,
                                "gyro readings")
        _, up = _check_samples(t, m.accel_up, "accelerometer directions")
        up = _unit(up)
        dt = np.diff(t)
        weight = np.zeros(len(t))  # trapezoid weights
        weight[:-1] += dt / 2
        weight[1:] += dt / 2
        # (u × (M r))_a = Σ_bc [u]×_ab M_bc r_c
        rows.append((_skew(up).reshape(-1, 9).T @ (raw * weight[:, None])).reshape(3, 9))
        rhs.append(_check_up(m.up_after, "up_after") - _check_up(m.up_before, "up_before"))
    return np.concatenate(rows), np.concatenate(rhs)


def _normalised_condition(a: np.ndarray) -> float:
    norms = np.linalg.norm(a, axis=0)
    if a.shape[0] < a.shape[1] or not np.all(norms > 0):
        return math.inf
    singular = np.linalg.svd(a / norms, compute_uv=False)
    return math.inf if singular[-1] == 0 else float(singular[0] / singular[-1])


def _determining(jac: np.ndarray) -> np.ndarray:
    """``jac`` when its condition number says the motions determine the gyro matrix."""
    if _normalised_condition(jac) > _MAX_CONDITION:
        raise InsufficientDataError("The motions do not determine the gyro matrix; check "
                                    "fieldcal.gyro.assess for what to add.")
    return jac


def first_estimate(motions: Sequence[Motion], bias_raw: np.ndarray) -> np.ndarray:
    """Solve a linear least-squares ``M`` with no initial guess (module docstring, step 2).

    Parameters
    ----------
    motions : sequence of Motion
        With ``accel_up``.
    bias_raw : numpy.ndarray, shape (3,)
        Gyro bias, raw units (:func:`still_bias`).

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit; accurate to the share of hand translation in the
        accelerometer during the motions (a few per cent), enough to start :func:`fit`.

    Raises
    ------
    InsufficientDataError
        The motions do not determine ``M`` (:func:`assess` says why).
    """
    a, y = _linear_system(motions, bias_raw)
    if _normalised_condition(a) > _MAX_CONDITION:
        raise InsufficientDataError("The motions do not determine the gyro matrix; check "
                                    "fieldcal.gyro.assess for what to add.")
    norms = np.linalg.norm(a, axis=0)
    solution = np.linalg.lstsq(a / norms, y, rcond=None)[0] / norms
    return np.asarray(solution.reshape(3, 3))


# -- observability -------------------------------------------------------------------------
_AXIS_NAMES = ("X", "Y", "Z")


def _axis_name(direction: np.ndarray) -> str:
    i = int(np.argmax(np.abs(direction)))
    return _AXIS_NAMES[i]


def assess(motions: Sequence[Motion], bias_raw: np.ndarray) -> Observability:
    """Whether the motions determine the gyro matrix: a verdict with reasons and advice.

    Checks the number of motions, how many of them tilt gravity (turns about gravity are
    invisible to the accelerometer), the spread of the raw rotation axes, and the condition
    of the linear system of :func:`first_estimate` (when ``accel_up`` is given).

    Parameters
    ----------
    motions : sequence of Motion
    bias_raw : numpy.ndarray, shape (3,)
        Gyro bias, raw units.

    Returns
    -------
    Observability

    Raises
    ------
    InputError
        Malformed arrays only; an unobservable set is a verdict, not an error.
    """
    k = len(motions)
    reasons: list[str] = []
    advice: list[str] = []
    spread = np.zeros(3)
    n_tilting = 0
    if k:
        batch = _batch(motions, bias_raw)
        tilt = np.degrees(np.arccos(np.clip(np.sum(batch.up_before * batch.up_after, axis=1),
                                            -1.0, 1.0)))
        n_tilting = int(np.sum(tilt >= _TILT_DEG))
        turned = np.linalg.norm(batch.raw_rotation, axis=1) > 0
        axes = _unit(batch.raw_rotation[turned]) if turned.any() else np.zeros((0, 3))
        if len(axes):
            spread, vectors = np.linalg.eigh(axes.T @ axes / len(axes))
            spread = np.clip(spread, 0.0, None)
            weak = [vectors[:, i] for i in range(3) if spread[i] < _AXIS_SPREAD]
            if len(weak) >= 2:
                reasons.append(f"Every motion turns about one axis (near the sensor's "
                               f"{_axis_name(vectors[:, 2])} axis): the other two gyro axes "
                               "are never excited.")
            elif weak:
                reasons.append("The rotation axes are too alike: no motion turns about the "
                               f"sensor's {_axis_name(weak[0])} axis.")
            advice.extend(f"Add turns about the sensor's {_axis_name(v)} axis, held "
                          "horizontal (a turn about gravity is invisible)." for v in weak)
    if k < MIN_MOTIONS:
        reasons.append(f"Too few motions: {k}, need at least {MIN_MOTIONS} (nine gyro terms, "
                       "two equations per motion); 12 or more are advised.")
        advice.append("Add motions between static poses, each tilting the device by 45° or "
                      "more.")
    if k and n_tilting < MIN_MOTIONS:
        reasons.append(f"Only {n_tilting} of {k} motions tilt gravity by {_TILT_DEG:g}° or more; "
                       "turns about gravity are invisible to the accelerometer.")
        advice.append("Tilt the device between poses (over an edge or a corner) rather than "
                      "turning it flat on the table.")
    condition = math.inf
    if k and all(m.accel_up is not None for m in motions):
        condition = _normalised_condition(_linear_system(motions, bias_raw)[0])
        if condition > _MAX_CONDITION and not reasons:
            reasons.append(f"The motions do not determine every gyro term (condition number "
                           f"{condition:.3g} of the linear system).")
            advice.append("Add motions about other axes, each tilting the device.")
    return Observability(ok=not reasons, reasons=tuple(reasons), advice=tuple(advice),
                         n_motions=k, n_tilting=n_tilting, axis_spread=spread,
                         condition=condition)


# -- refinement ----------------------------------------------------------------------------
def _residual_vector(batch: _Batch, m: np.ndarray) -> np.ndarray:
    """Residuals (3K,) at ``M``."""
    return _residuals(batch, m[None]).ravel()


#: The gyro models the motions are fitted with, most terms first (:data:`MODEL_TERMS`):
#: ``full``, any 3×3 ``D`` (three scales, six misalignment terms); ``rotation-scale``,
#: orthogonal gyro axes with their own scales, turned against the accelerometer's frame
#: (``M = R·diag``: three scales, three angles); ``scale``, gyro axes along the
#: accelerometer's (``M`` diagonal: three scales).
GYRO_MODELS = ("full", "rotation-scale", "scale")
#: Terms each model fits.
MODEL_TERMS = {"full": 9, "rotation-scale": 6, "scale": 3}


def _update(m: np.ndarray, steps: np.ndarray, model: str) -> np.ndarray:
    """Move matrices (B, 3, 3) ``M`` by steps (B, n) of ``model``'s terms, staying in it.

    ``(I + E)·M`` (full), ``Exp(φ)·M·diag(1 + s)`` (rotation-scale), ``M·diag(1 + s)``
    (scale).
    """
    if model == "full":
        return np.asarray((np.eye(3) + steps.reshape(-1, 3, 3)) @ m)
    scaled = m * (1.0 + steps[:, -3:])[:, None, :]
    if model == "scale":
        return scaled
    return _qmatrix(_qexp(steps[:, :3])) @ scaled


def _update_directions(m: np.ndarray, model: str) -> np.ndarray:
    """δM (n, 3, 3) of a unit step in each of ``model``'s n terms at ``M`` (:func:`_update`).

    Exact to first order: ``E·M`` (full, E the unit matrix of the term, row-major),
    ``[e_j]×·M`` then ``M·diag(e_j)`` (rotation-scale), ``M·diag(e_j)`` (scale).
    """
    if model == "full":
        return np.asarray(np.eye(9).reshape(9, 3, 3) @ m)
    scales = m[None] * np.eye(3)[:, None, :]
    if model == "scale":
        return np.asarray(scales)
    return np.concatenate([_skew(np.eye(3)) @ m, scales])


def _jacobian(batch: _Batch, m: np.ndarray, res: np.ndarray,
              model: str = "full") -> np.ndarray:
    """Take the Jacobian (3K, n) of the residuals at ``M``, first order (gyro.jacobian).

    In the steps of ``model``'s n terms (:func:`_update`; for the full model E in
    M(E) = (I + E)·M). ``res`` is not needed: the Jacobian is analytic.
    """
    jac = _motion_jacobian(batch, m, _Directions(d_m=_update_directions(m, model)))
    return jac.reshape(-1, MODEL_TERMS[model])


def _near(m: np.ndarray, taken_at: np.ndarray) -> bool:
    """Tell whether a Jacobian taken at ``taken_at`` is as good at ``M`` as one taken there.

    It is when they differ by less than 1e-6 relative (``_FD_STEP``): the Jacobian moves by
    about as much, below what its use needs (a step's direction, the 1σ to a few digits).
    """
    return float(np.max(np.abs(m @ np.linalg.inv(taken_at) - np.eye(3)))) <= _FD_STEP


def rotation_residual_deg(motions: Sequence[Motion], bias_raw: np.ndarray,
                          correction: np.ndarray) -> np.ndarray:
    """Measure how well a gyro calibration holds on motions it was not fitted to.

    Per motion, the angle between the measured 'up' after it and the one predicted through
    ``correction``, degrees.

    Parameters
    ----------
    motions : sequence of Motion
    bias_raw : numpy.ndarray, shape (3,)
        Gyro bias, raw units.
    correction : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit (:attr:`GyroFit.correction`).

    Returns
    -------
    numpy.ndarray, shape (K,)
    """
    m = np.asarray(correction, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise InputError(f"Expected a finite 3×3 gyro matrix, got shape {m.shape}.")
    if not motions:
        return np.empty(0)
    res = _residuals(_batch(motions, bias_raw), m[None])[0]
    return np.asarray(np.degrees(np.linalg.norm(res, axis=-1)))


def _parameters(m: np.ndarray) -> np.ndarray:
    """Scales (3,) and misalignment terms (6,) of D = M⁻¹."""
    d = np.linalg.inv(m)
    scale = np.diag(d).copy()
    return np.concatenate([scale, (d / scale[:, None])[_OFF_DIAGONAL]])


def _reduced_start(m: np.ndarray, model: str) -> np.ndarray:
    """Return the matrix of ``model`` nearest a full ``M`` (its first estimate).

    The diagonal, or the rotation of the polar decomposition times the diagonal it leaves
    (axis signs kept).
    """
    if model == "full":
        return m
    if model == "scale":
        return np.diag(np.diag(m))
    signs = np.where(np.diag(m) < 0, -1.0, 1.0)
    rot = _polar(m * signs[None, :])
    return np.asarray(rot @ np.diag(np.diag(rot.T @ m)))


def fit(motions: Sequence[Motion], bias_raw: np.ndarray, start: np.ndarray | None = None, *,
        model: str = "full", max_iterations: int = 50) -> GyroFit:
    """Refine ``M`` by Levenberg–Marquardt on the per-motion 'up' angles (module docstring).

    Parameters
    ----------
    motions : sequence of Motion
        At least :data:`MIN_MOTIONS`; ``accel_up`` is needed only without ``start``.
    bias_raw : numpy.ndarray, shape (3,)
        Gyro bias, raw units, held fixed.
    start : numpy.ndarray, shape (3, 3), optional
        Starting ``M``; :func:`first_estimate` when None. A reduced ``model`` starts from the
        nearest matrix of its form.
    model : {'full', 'rotation-scale', 'scale'}
        The terms fitted (:data:`GYRO_MODELS`); the others are held at zero (their 1σ is
        zero), as the accelerometer's bias-scale model holds its angles.
    max_iterations : int, optional
        Limit of Levenberg–Marquardt iterations.

    Returns
    -------
    GyroFit

    Raises
    ------
    InsufficientDataError
        Too few motions, or motions that do not determine ``M`` (check :func:`assess` first).
    """
    if model not in MODEL_TERMS:
        raise InputError(f"Unknown gyro model {model!r}: give one of {', '.join(GYRO_MODELS)}.")
    k = len(motions)
    if k < MIN_MOTIONS:
        raise InsufficientDataError(f"Too few motions for the gyro fit: {k}, need at least "
                                    f"{MIN_MOTIONS}.")
    m = _starting_matrix(motions, bias_raw, start, model)
    batch = _batch(motions, bias_raw)
    return _result(_refine(batch, m, model, max_iterations), bias_raw, model)


def _starting_matrix(motions: Sequence[Motion], bias_raw: np.ndarray, start: np.ndarray | None,
                     model: str) -> np.ndarray:
    """``start`` (or the first estimate) checked and moved to the nearest matrix of ``model``."""
    m = first_estimate(motions, bias_raw) if start is None else np.array(start, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) == 0:
        raise InputError(f"Expected an invertible finite 3×3 starting matrix, got {start!r}.")
    m = _reduced_start(m, model)
    if abs(np.linalg.det(m)) == 0:
        raise InsufficientDataError(f"The gyro's axes are too far from the accelerometer's for "
                                    f"the {model} model; fit the full model.")
    return m


def _refine(batch: _Batch, m: np.ndarray, model: str,
            max_iterations: int) -> lsq.Solution[np.ndarray]:
    """Levenberg–Marquardt on the residual angles from ``M``, in the steps of ``model``."""

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, None]:
        return _residual_vector(batch, x), None

    def jacobian(x: np.ndarray, res: np.ndarray) -> np.ndarray:
        return _determining(_jacobian(batch, x, res, model))

    # The Jacobian is re-taken only when a step fails or the fit seems done (each costs a few
    # integrations' work; one taken within 1e-6 of the point is as good as one taken at it,
    # _near), so convergence is judged on a current Jacobian.
    return lsq.solve(m, evaluate, lambda x, step: _update(x, step[None], model)[0],
                     lambda step, _, __: float(np.max(np.abs(step))) < _STEP_TOLERANCE,
                     max_iterations=max_iterations, damping=1e-3, min_damping=1e-9,
                     jacobian=jacobian, is_current=_near, refresh_below=_REFRESH_BELOW)


def _result(solution: lsq.Solution[np.ndarray], bias_raw: np.ndarray, model: str) -> GyroFit:
    """Add the 1σ (covariance scaled by the residual variance) and the left-out residuals."""
    m, n = solution.x, MODEL_TERMS[model]
    k = len(solution.residuals) // 3
    cov_step, sigma2 = lsq.covariance(solution, 2 * k - n)
    # First order in the steps: vec(δM) = to_m·δp, and the parameters likewise.
    base = _parameters(m)
    moved = _update(m, _FD_STEP * np.eye(n), model)
    to_m = (moved - m).reshape(n, 9).T / _FD_STEP
    to_p = np.stack([(_parameters(x) - base) / _FD_STEP for x in moved], axis=1)
    cov_m = to_m @ cov_step @ to_m.T
    cov_p = to_p @ cov_step @ to_p.T
    sigma_p = np.sqrt(np.clip(np.diag(cov_p), 0.0, None))
    held_out, leverage = lsq.leave_one_out(solution, 3)
    loo = np.array([float(np.linalg.norm(r)) for r in held_out])
    res3 = solution.residuals.reshape(k, 3)
    return GyroFit(correction=m, offset=np.asarray(bias_raw, dtype=float).copy(),
                   correction_covariance=cov_m, scale=base[:3], scale_sigma=sigma_p[:3],
                   misalignment=base[3:], misalignment_sigma=sigma_p[3:],
                   residual_deg=np.degrees(np.linalg.norm(res3, axis=1)),
                   loo_residual_deg=np.degrees(loo), residual_sigma_rad=math.sqrt(sigma2),
                   iterations=solution.iterations, converged=solution.converged, model=model,
                   leverage=leverage)
