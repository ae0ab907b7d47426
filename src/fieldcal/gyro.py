"""Gyroscope calibration from the motions between static poses: the numerical core.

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

Integration (:func:`integrate`): each sample step uses the rotation vector of a rate that is
linear between samples, ``θ = ½(ω_i + ω_{i+1})·Δt + (1/12)·(ω_i × ω_{i+1})·Δt²`` (trapezoid plus
the two-sample coning term of the Bortz equation), mapped exactly by the exponential map and
composed as quaternions. The local error is O(Δt³) (the trapezoid's ``ω̈·Δt³/12``), the global
one O(Δt²): second order. Composition is a pairwise tree of quaternion products, so a batch of
motions is integrated in log₂(N) vectorised steps.

The seed paper's rate-norm method, for fibre-optic and ring-laser gyros only (docs/method.md): in
every static pose the gyro senses a rate of known norm, the Earth's (``Ω = 7.292115e-5``
rad/s) or a rate table's, so the pose means lie on an ellipsoid fitted exactly as the
accelerometer's (:func:`fit_rate_norm`, through :func:`fieldcal.accel.fit`). Its Cramér–Rao
precision is predicted from the pose noise first (:func:`predict_rate_norm`), and a pose set
that cannot deliver a scale (any MEMS gyro in Earth-rate mode) is refused with that figure.
:func:`rate_norm_frame` turns the fit's own frame into the accelerometer's.
:func:`earth_rate_bias` is the static bias with the Earth rate's vertical part, the only part
the accelerometer's 'up' reveals, removed pose by pose.

Pure numpy; no scipy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldcal.accel import cramer_rao
from fieldcal.accel import fit as accel_fit
from fieldcal.errors import InputError, InsufficientDataError, option
from fieldcal.model import AccelModel, ModelKind
from fieldcal.stats import median

__all__ = [
    "EARTH_RATE_RAD_S",
    "GYRO_MODELS",
    "LEVERAGE_LIMIT",
    "MISALIGNMENT_TERMS",
    "MODEL_TERMS",
    "RATE_NORM_SCALE_LIMIT",
    "EarthRateBias",
    "GyroFit",
    "ModelChoice",
    "Motion",
    "Observability",
    "RateNormFit",
    "RatePrecision",
    "RateTableFit",
    "StillBias",
    "assess",
    "earth_rate_bias",
    "first_estimate",
    "fit",
    "fit_rate_norm",
    "fit_rate_table",
    "information_criterion",
    "integrate",
    "predict_rate_norm",
    "rate_norm_frame",
    "rate_table_reference",
    "remove_vertical_earth_rate",
    "select",
    "still_bias",
    "vertical_earth_rate",
]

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
_FD_STEP = 1e-6
#: Integration steps per group of motions integrated at once (bounds the work arrays).
_GROUP_STEPS = 1 << 16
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


# -- quaternions, batched over leading axes ------------------------------------------------
def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product [w, x, y, z] over the last axis; the matrix of p⊗q is R(p)·R(q)."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def _qexp(theta: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3), rad."""
    angle = np.linalg.norm(theta, axis=-1, keepdims=True)
    # sin(a/2)/a, by its series where a is small enough for the division to lose digits.
    factor = np.where(angle > 1e-4, np.sin(angle / 2) / np.where(angle > 1e-4, angle, 1.0),
                      0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(angle / 2), factor * theta], axis=-1)


def _compose(q: np.ndarray) -> np.ndarray:
    """Time-ordered product q_0⊗q_1⊗…⊗q_{L−1} along axis −2: (..., L, 4) → (..., 4)."""
    while q.shape[-2] > 1:
        if q.shape[-2] % 2:
            identity = np.zeros(q.shape[:-2] + (1, 4))
            identity[..., 0] = 1.0
            q = np.concatenate([q, identity], axis=-2)
        q = _qmul(q[..., 0::2, :], q[..., 1::2, :])
    q = q[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _qmatrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _cofactor(m: np.ndarray) -> np.ndarray:
    """Cofactor matrices (..., 3, 3): (M·a) × (M·b) = cof(M)·(a × b), for any M."""
    c0, c1, c2 = m[..., :, 0], m[..., :, 1], m[..., :, 2]
    return np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=-1)


def _check_samples(t_s: np.ndarray, values: np.ndarray, name: str) -> tuple[np.ndarray,
                                                                          np.ndarray]:
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.ndim != 1 or v.shape != (len(t), 3) or len(t) < 2:
        raise InputError(f"Expected {name} of shape (N, 3) with N ≥ 2 time stamps, got "
                         f"{v.shape} and {t.shape}.")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise InputError(f"Expected finite time stamps and {name}; integrate only finite "
                         "stretches.")
    if np.any(np.diff(t) < 0):
        raise InputError("Expected non-decreasing time stamps for the integration; sort the "
                         "samples or split the motion at the step back.")
    return t, v


def _steps(t: np.ndarray, rate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per step, the linear part ½(r_i + r_{i+1})·Δt and the coning part (r_i × r_{i+1})·Δt²."""
    dt = np.diff(t)[:, None]
    return 0.5 * (rate[:-1] + rate[1:]) * dt, np.cross(rate[:-1], rate[1:]) * dt**2


def integrate(t_s: np.ndarray, omega_rad_s: np.ndarray) -> np.ndarray:
    """The rotation over a stretch of gyro samples (second order, see the module docstring).

    Parameters
    ----------
    t_s : numpy.ndarray, shape (N,)
        Sample times, s, non-decreasing; N ≥ 2. A zero step adds no rotation.
    omega_rad_s : numpy.ndarray, shape (N, 3)
        Body angular rate, rad/s, body frame.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        ``R`` mapping the body frame at ``t_s[-1]`` to the one at ``t_s[0]``: a vector fixed in
        the world, seen as ``v_end`` at the end, is ``R @ v_end`` at the start.

    Raises
    ------
    InputError
        Shapes, non-finite values or time stamps that go back.
    """
    t, omega = _check_samples(t_s, omega_rad_s, "rates")
    linear, coning = _steps(t, omega)
    return _qmatrix(_compose(_qexp(linear + coning / 12.0)))


# -- the batch of motions ------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Batch:
    """Motions padded to one length L with null steps (identity rotations), component by
    component: (3, K, L) contiguous arrays, what the integration reads."""

    linear_parts: np.ndarray  # (3, K, L) raw·s
    coning_parts: np.ndarray  # (3, K, L) raw²·s²
    up_before: np.ndarray  # (K, 3)
    up_after: np.ndarray   # (K, 3)
    raw_rotation: np.ndarray  # (K, 3) Σ linear: the integrated raw rate, raw·s


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _check_up(value: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    norm = float(np.linalg.norm(v)) if v.shape == (3,) else 0.0
    if not (math.isfinite(norm) and norm > 0):
        raise InputError(f"Expected `{name}` to be a non-zero finite 3-vector, got {value!r}.")
    return v / norm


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
                  up_after=up_after, raw_rotation=linear.sum(axis=2).T)


#: Largest step angle (rad) for the series of exp (its first omitted terms are below 1e-13).
_SERIES_ANGLE = 0.2


def _qexp_parts(tx: np.ndarray, ty: np.ndarray, tz: np.ndarray) -> tuple[np.ndarray, ...]:
    """The unit quaternion (w, x, y, z) of each rotation vector (tx, ty, tz), rad, component
    by component (contiguous arrays of any one shape)."""
    a2 = tx * tx + ty * ty + tz * tz
    if float(a2.max(initial=0.0)) <= _SERIES_ANGLE**2:
        # cos(a/2) and sin(a/2)/a to a^6: the steps are small, and sin, cos and sqrt cost.
        w = 1.0 - a2 * (1 / 8 - a2 * (1 / 384 - a2 / 46080))
        f = 0.5 - a2 * (1 / 48 - a2 * (1 / 3840 - a2 / 645120))
    else:
        angle = np.sqrt(a2)
        safe = np.where(angle > 1e-4, angle, 1.0)
        w = np.cos(angle / 2)
        f = np.where(angle > 1e-4, np.sin(angle / 2) / safe, 0.5 - a2 / 48.0)
    return w, f * tx, f * ty, f * tz


def _qmul_parts(p: tuple[np.ndarray, ...], q: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Hamilton product of quaternions given component by component."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw)


def _compose_parts(q: tuple[np.ndarray, ...]) -> np.ndarray:
    """Time-ordered product along the last axis of quaternion components (w, x, y, z), each
    (..., L): the unit quaternions (..., 4)."""
    # Pairs multiplied level by level; at an odd length the last factor waits aside: the
    # product is then (product of the pairs) ⊗ last, so the ones set aside multiply in last,
    # latest level first.
    aside: list[tuple[np.ndarray, ...]] = []
    while q[0].shape[-1] > 1:
        n = q[0].shape[-1]
        if n % 2:
            aside.append(tuple(c[..., n - 1] for c in q))
            q = tuple(c[..., :n - 1] for c in q)
        q = _qmul_parts(tuple(c[..., 0::2] for c in q), tuple(c[..., 1::2] for c in q))
    product = tuple(c[..., 0] for c in q)
    for last in reversed(aside):
        product = _qmul_parts(product, last)
    out = np.stack(product, axis=-1)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _rotations(batch: _Batch, matrices: np.ndarray) -> np.ndarray:
    """Integrated rotations (B, K, 3, 3) of every motion for each of B matrices M (B, 3, 3).

    One matrix at a time, a few motions at a time: the work arrays stay under
    ``_GROUP_STEPS`` steps, however long the log.
    """
    cofactor = _cofactor(matrices) / 12.0
    k, length = batch.linear_parts.shape[1:]
    # Groups of equal size: no group of one motion left over.
    groups = max(1, math.ceil(k * length / _GROUP_STEPS))
    group = max(1, math.ceil(k / groups))
    out = np.empty((len(matrices), k, 4))
    for b, (m, c) in enumerate(zip(matrices, cofactor, strict=True)):
        for first in range(0, k, group):
            part = slice(first, first + group)
            lin, con = batch.linear_parts[:, part], batch.coning_parts[:, part]
            # θ = M·linear + cof(M)·coning/12 per step, component by component.
            theta = [m[i, 0] * lin[0] + m[i, 1] * lin[1] + m[i, 2] * lin[2]
                     + c[i, 0] * con[0] + c[i, 1] * con[1] + c[i, 2] * con[2] for i in range(3)]
            out[b, first:first + group] = _compose_parts(_qexp_parts(*theta))
    return _qmatrix(out)


def _residuals(batch: _Batch, matrices: np.ndarray) -> np.ndarray:
    """Residual rotation vectors (B, K, 3), rad: from the measured to the predicted 'up' after.

    Perpendicular to the measured 'up'; the norm is the angle between the two.
    """
    predicted = np.einsum("bkji,kj->bki", _rotations(batch, matrices), batch.up_before)
    measured = np.broadcast_to(batch.up_after, predicted.shape)
    cross = np.cross(measured, predicted)
    sin = np.linalg.norm(cross, axis=-1, keepdims=True)
    cos = np.sum(measured * predicted, axis=-1, keepdims=True)
    angle = np.arctan2(sin, cos)
    return cross * np.where(sin > 1e-12, angle / np.where(sin > 1e-12, sin, 1.0), 1.0)


# -- bias ----------------------------------------------------------------------------------
def still_bias(holds_gyro_raw: Sequence[np.ndarray]) -> StillBias:
    """The gyro bias from the static holds: a mean about the median, robust to spikes.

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


# -- linear start --------------------------------------------------------------------------
def _skew(v: np.ndarray) -> np.ndarray:
    x, y, z = np.moveaxis(v, -1, 0)
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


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
    """A linear least-squares ``M`` with no initial guess (module docstring, step 2).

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
    return solution.reshape(3, 3)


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
    """Matrices (B, 3, 3) ``M`` moved by the steps (B, n) of ``model``'s terms, staying in it:
    ``(I + E)·M`` (full), ``Exp(φ)·M·diag(1 + s)`` (rotation-scale), ``M·diag(1 + s)``
    (scale)."""
    if model == "full":
        return (np.eye(3) + steps.reshape(-1, 3, 3)) @ m
    scaled = m * (1.0 + steps[:, -3:])[:, None, :]
    if model == "scale":
        return scaled
    return _qmatrix(_qexp(steps[:, :3])) @ scaled


def _jacobian(batch: _Batch, m: np.ndarray, res: np.ndarray,
              model: str = "full") -> np.ndarray:
    """Jacobian (3K, n) of the residuals ``res`` at ``M`` in the steps of ``model``'s n terms
    (:func:`_update`; for the full model E in M(E) = (I + E)·M)."""
    n = MODEL_TERMS[model]
    shifted = _residuals(batch, _update(m, _FD_STEP * np.eye(n), model)).reshape(n, -1)
    return (shifted - res).T / _FD_STEP


def _near(m: np.ndarray, taken_at: np.ndarray) -> bool:
    """A Jacobian taken at ``taken_at`` is as good at ``M`` as one taken there: they differ by
    less than the finite-difference step."""
    return float(np.max(np.abs(m @ np.linalg.inv(taken_at) - np.eye(3)))) <= _FD_STEP


def rotation_residual_deg(motions: Sequence[Motion], bias_raw: np.ndarray,
                          correction: np.ndarray) -> np.ndarray:
    """Per motion, the angle between the measured 'up' after it and the one predicted through
    a given gyro calibration, degrees: how well ``correction`` holds on motions it was not
    fitted to.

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
    return np.degrees(np.linalg.norm(res, axis=-1))


def _parameters(m: np.ndarray) -> np.ndarray:
    """Scales (3,) and misalignment terms (6,) of D = M⁻¹."""
    d = np.linalg.inv(m)
    scale = np.diag(d).copy()
    return np.concatenate([scale, (d / scale[:, None])[_OFF_DIAGONAL]])


def _reduced_start(m: np.ndarray, model: str) -> np.ndarray:
    """The matrix of ``model`` nearest a full ``M`` (its first estimate): the diagonal, or the
    rotation of the polar decomposition times the diagonal it leaves (axis signs kept)."""
    if model == "full":
        return m
    if model == "scale":
        return np.diag(np.diag(m))
    signs = np.where(np.diag(m) < 0, -1.0, 1.0)
    rot = _polar(m * signs[None, :])
    return rot @ np.diag(np.diag(rot.T @ m))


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
    n = MODEL_TERMS[model]
    k = len(motions)
    if k < MIN_MOTIONS:
        raise InsufficientDataError(f"Too few motions for the gyro fit: {k}, need at least "
                                    f"{MIN_MOTIONS}.")
    m = first_estimate(motions, bias_raw) if start is None else np.array(start, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) == 0:
        raise InputError(f"Expected an invertible finite 3×3 starting matrix, got {start!r}.")
    m = _reduced_start(m, model)
    if abs(np.linalg.det(m)) == 0:
        raise InsufficientDataError(f"The gyro's axes are too far from the accelerometer's for "
                                    f"the {model} model; fit the full model.")
    batch = _batch(motions, bias_raw)
    res = _residual_vector(batch, m)
    jac = _determining(_jacobian(batch, m, res, model))
    cost = float(res @ res)
    # Where the Jacobian was taken: it is re-taken only when a step fails or the fit seems
    # done (each costs n integrations; one taken within the finite-difference step of the
    # point is as good as one taken at it), so convergence is judged on a current Jacobian.
    taken_at = m
    damping = 1e-3
    converged = False
    iterations = 0
    while iterations < max_iterations:
        iterations += 1
        normal = jac.T @ jac
        # jac passed the rank test (_determining), so the damped matrix is positive definite.
        step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -(jac.T @ res))
        size = float(np.max(np.abs(step)))
        if size < _STEP_TOLERANCE and _near(m, taken_at):
            converged = True
            break
        candidate = _update(m, step[None], model)[0]
        new_res = _residual_vector(batch, candidate)
        new_cost = float(new_res @ new_res)
        if new_cost <= cost:
            m, res, cost = candidate, new_res, new_cost
            damping = max(damping / 10.0, 1e-9)
            if size < _REFRESH_BELOW and not _near(m, taken_at):
                jac, taken_at = _determining(_jacobian(batch, m, res, model)), m
        elif not _near(m, taken_at):
            jac, taken_at = _determining(_jacobian(batch, m, res, model)), m
        else:
            damping *= 10.0
            if damping > 1e12:
                break
    if not _near(m, taken_at):
        jac = _jacobian(batch, m, res, model)

    jac = _determining(jac)
    normal = jac.T @ jac
    inverse = np.linalg.inv(normal)
    dof = 2 * k - n
    sigma2 = cost / dof
    cov_step = sigma2 * inverse
    # First order in the steps: vec(δM) = to_m·δp, and the parameters likewise.
    base = _parameters(m)
    moved = _update(m, _FD_STEP * np.eye(n), model)
    to_m = (moved - m).reshape(n, 9).T / _FD_STEP
    to_p = np.stack([(_parameters(x) - base) / _FD_STEP for x in moved], axis=1)
    cov_m = to_m @ cov_step @ to_m.T
    cov_p = to_p @ cov_step @ to_p.T
    sigma_p = np.sqrt(np.clip(np.diag(cov_p), 0.0, None))

    res3 = res.reshape(k, 3)
    jac3 = jac.reshape(k, 3, n)
    # Trace of each motion's block of the hat matrix J (JᵀJ)⁻¹ Jᵀ.
    leverage = np.einsum("kan,nm,kam->k", jac3, inverse, jac3)
    loo = np.empty(k)
    for i in range(k):
        reduced = normal - jac3[i].T @ jac3[i]
        step = -np.linalg.lstsq(reduced, jac.T @ res - jac3[i].T @ res3[i], rcond=None)[0]
        loo[i] = float(np.linalg.norm(res3[i] + jac3[i] @ step))
    return GyroFit(correction=m, offset=np.asarray(bias_raw, dtype=float).copy(),
                   correction_covariance=cov_m, scale=base[:3], scale_sigma=sigma_p[:3],
                   misalignment=base[3:], misalignment_sigma=sigma_p[3:],
                   residual_deg=np.degrees(np.linalg.norm(res3, axis=1)),
                   loo_residual_deg=np.degrees(loo), residual_sigma_rad=math.sqrt(sigma2),
                   iterations=iterations, converged=converged, model=model,
                   leverage=leverage)


@dataclass(frozen=True, eq=False)
class ModelChoice:
    """The gyro model the fitted motions support best (:func:`select`).

    Attributes
    ----------
    fit : GyroFit
        The chosen model's fit.
    model : str
        Its name (:data:`GYRO_MODELS`).
    criterion : dict of str to float
        The corrected Akaike information criterion of each model tried (lower is better; inf
        when the motions give too few equations for its terms), on the fitted motions only.
    reason : str
        One line for the summary: the model chosen and why.
    """

    fit: GyroFit
    model: str
    criterion: dict[str, float]
    reason: str


#: Largest leverage of one motion (the terms its own residual decides) at which the full model
#: counts as well determined and :func:`select` tries no other (30 well-spread hand motions:
#: 0.55-0.72; imucal's 12, 8 of them tilting: 1.77).
LEVERAGE_LIMIT = 1.0


def information_criterion(result: GyroFit) -> float:
    """AICc of a fit (Hurvich & Tsai): ``n·ln(RSS/n) + 2k + 2k(k + 1)/(n − k − 1)`` with
    n = 2K equations (two per motion, as the residual's dof) and k the model's terms plus the
    noise variance it also estimates; inf when ``n ≤ k + 1``."""
    n = 2 * len(result.residual_deg)
    k = MODEL_TERMS[result.model] + 1
    rss = float(np.sum(np.radians(result.residual_deg) ** 2))
    if n <= k + 1:
        return math.inf
    # A perfect fit (simulated, noise-free) has no log: the smallest positive RSS stands in.
    return n * math.log(max(rss, 1e-300) / n) + 2 * k + 2 * k * (k + 1) / (n - k - 1)


#: How much lower a reduced model's AICc must be to replace the full model: within 2 the
#: motions support both (Burnham & Anderson), and the full model's 1σ hold whichever is true.
AICC_MARGIN = 2.0


def select(motions: Sequence[Motion], bias_raw: np.ndarray, start: np.ndarray | None = None,
           *, models: Sequence[str] = GYRO_MODELS) -> ModelChoice:
    """Fit the gyro models and keep the one of least AICc on the fitted motions.

    Nine terms from a dozen motions, some of them turns about gravity that the accelerometer
    cannot see, are poorly determined: each motion then pulls the fit towards itself, and it
    predicts motions it was not fitted to much worse than its residuals suggest. A model with
    fewer terms (:data:`GYRO_MODELS`) fits such motions a little worse and predicts them
    better; the corrected Akaike criterion weighs the two on the fitted motions alone (no
    motion is held out to choose). The full model is fitted first; when no motion's leverage
    exceeds :data:`LEVERAGE_LIMIT` it is well determined and kept without trying the others
    (on many well-spread motions it would win by far: AICc margins of 190 and more on the
    Monte Carlo's 30 motions).

    Parameters
    ----------
    motions, bias_raw, start
        As for :func:`fit` (``start`` is the full model's; the others start from their
        nearest matrix).
    models : sequence of str
        The models to try; one model fits only that.

    Returns
    -------
    ModelChoice

    Raises
    ------
    InsufficientDataError
        No model can be fitted (as :func:`fit`).
    """
    if start is None:
        start = first_estimate(motions, bias_raw)
    fits: dict[str, GyroFit] = {}
    failure: InsufficientDataError | None = None
    for model in models:
        try:
            fits[model] = fit(motions, bias_raw, start, model=model)
        except InsufficientDataError as err:
            failure = failure or err
        first = fits.get("full")
        if (model == "full" and first is not None and first.leverage is not None
                and float(np.max(first.leverage)) <= LEVERAGE_LIMIT):
            # No motion decides the full model alone: it is well determined, and the reduced
            # models (a fit each, as long as the full one) are not tried.
            return ModelChoice(
                fit=first, model="full", criterion={"full": information_criterion(first)},
                reason=(f"full (9 terms): every motion decides at most "
                        f"{float(np.max(first.leverage)):.2f} of them (leverage; reduced models "
                        f"are tried above {LEVERAGE_LIMIT:g})"))
    if not fits:
        assert failure is not None
        raise failure
    criterion = {name: information_criterion(f) for name, f in fits.items()}
    best = min(fits, key=lambda name: (criterion[name], -MODEL_TERMS[name]))
    if "full" in fits and criterion["full"] - criterion[best] <= AICC_MARGIN:
        best = "full"
    chosen = fits[best]
    if len(fits) == 1:
        reason = f"{best} ({MODEL_TERMS[best]} terms), as asked"
    else:
        others = ", ".join(f"{name} {criterion[name]:.1f}" for name in fits if name != best)
        reason = (f"{best} ({MODEL_TERMS[best]} terms), chosen by the motions' AICc "
                  f"{criterion[best]:.1f} (lower is better, the full model kept within "
                  f"{AICC_MARGIN:g}; {others})")
    return ModelChoice(fit=chosen, model=best, criterion=criterion, reason=reason)

# -- the rate-norm method for high-grade gyros ---------------------------------------------
#: Earth's rotation rate, rad/s (WGS 84).
EARTH_RATE_RAD_S = 7.292115e-5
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
    """The norm a gyro's pose mean has on a rate table turning about the local vertical, rad/s.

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


def _latitude(latitude_deg: float) -> float:
    latitude = float(latitude_deg)
    if not (math.isfinite(latitude) and -90.0 <= latitude <= 90.0):
        raise InputError(f"Expected a latitude in [-90, 90] degrees, got {latitude_deg!r}.")
    return latitude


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

    The Cramér–Rao bound of the accelerometer's norm fit (:func:`fieldcal.accel.cramer_rao`,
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
    # Poses that fail the rank test get an infinite bound (fieldcal.accel.cramer_rao).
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
    """The seed paper's gyro calibration: the pose means lie on an ellipsoid of known radius.

    In every static pose a gyro senses one rate of known norm: the Earth rate
    (:data:`EARTH_RATE_RAD_S`) or a rate table's (:func:`rate_table_reference`). The pose means
    are fitted exactly as the accelerometer's (:func:`fieldcal.accel.fit`: Li–Griffiths closed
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
    """A gyro calibration ``ω = M·(raw − b)`` from static attitudes on a rate table, in the
    accelerometer's platform frame (:func:`fit_rate_table`).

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
    """The rate-norm calibration on a rate table turning about the local vertical, in the
    accelerometer's frame.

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


# -- Earth rate in the static bias ---------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EarthRateBias:
    """The gyro bias from static holds with the known (vertical) part of the Earth rate removed.

    Attributes
    ----------
    bias : numpy.ndarray, shape (3,)
        Raw units: the sample-weighted mean of the pose means less ``removed``.
    sigma : numpy.ndarray, shape (3,)
        1σ, raw units: ``noise_sigma`` and ``heading_sigma`` in quadrature.
    noise_sigma : numpy.ndarray, shape (3,)
        The white-noise part, raw units (robust within-hold scatter over √samples).
    heading_sigma : numpy.ndarray, shape (3,)
        The part of the horizontal Earth rate left in the average when the headings are
        independent and uniform, raw units (see :func:`earth_rate_bias`).
    removed : numpy.ndarray, shape (N, 3)
        Vertical Earth rate taken from each pose's mean, raw units.
    remainder_bound_rad_s : float
        ``Ω cos φ``, rad/s: the norm of what is left in each pose, and the most that can be
        left in their average (all headings alike).
    n_samples : int
        Still samples used.
    """

    bias: np.ndarray
    sigma: np.ndarray
    noise_sigma: np.ndarray
    heading_sigma: np.ndarray
    removed: np.ndarray
    remainder_bound_rad_s: float
    n_samples: int


def _distortion(raw_per_rad_s: float | np.ndarray) -> np.ndarray:
    d = np.asarray(raw_per_rad_s, dtype=float)
    d = d * np.eye(3) if d.ndim == 0 else d
    if d.shape != (3, 3) or not np.all(np.isfinite(d)) or abs(np.linalg.det(d)) == 0:
        raise InputError(f"Expected a sensitivity (raw units per rad/s) or an invertible 3×3 "
                         f"matrix D, got {raw_per_rad_s!r}.")
    return d


def vertical_earth_rate(up: np.ndarray, latitude_deg: float) -> np.ndarray:
    """The part of the Earth rate along each pose's 'up', platform frame, rad/s, shape (N, 3).

    ``Ω sin φ · û``: all the accelerometer's gravity direction tells of the Earth rate. The
    rest, ``Ω cos φ`` towards north, lies in the horizontal plane at the unknown heading.

    Parameters
    ----------
    up : numpy.ndarray, shape (N, 3) or (3,)
        'Up' (specific-force direction at rest) of each pose, platform frame, any norm.
    latitude_deg : float
        Geodetic latitude, degrees.
    """
    u = np.asarray(up, dtype=float).reshape(-1, 3)
    norms = np.linalg.norm(u, axis=1, keepdims=True)
    if not (np.all(np.isfinite(norms)) and np.all(norms > 0)):
        raise InputError("Expected non-zero finite 'up' directions.")
    return EARTH_RATE_RAD_S * math.sin(math.radians(_latitude(latitude_deg))) * u / norms


def remove_vertical_earth_rate(means_raw: np.ndarray, up: np.ndarray, latitude_deg: float, *,
                               raw_per_rad_s: float | np.ndarray = 1.0) -> np.ndarray:
    """Pose means with their vertical Earth rate taken out, raw units, shape (N, 3).

    What remains of the Earth rate in each is ``D·h_i``, ``h_i`` horizontal with
    ``|h_i| = Ω cos φ`` exactly (to the error of 'up').

    Parameters
    ----------
    means_raw : numpy.ndarray, shape (N, 3)
        Gyro pose means, raw units.
    up : numpy.ndarray, shape (N, 3)
        'Up' of each pose, accelerometer platform frame.
    latitude_deg : float
        Degrees.
    raw_per_rad_s : float or numpy.ndarray, shape (3, 3)
        The gyro's sensitivity: nominal (1 for rad/s, 180/π for deg/s), or ``D = M⁻¹`` of a
        fit (raw units per rad/s, platform frame in); its error scales only the small
        correction (1 % of 7e-5 rad/s for a 1 % scale error).
    """
    means = np.asarray(means_raw, dtype=float)
    vertical = vertical_earth_rate(up, latitude_deg)
    if means.shape != vertical.shape:
        raise InputError(f"Expected one 'up' per pose mean, got {vertical.shape} and "
                         f"{means.shape}.")
    return means - vertical @ _distortion(raw_per_rad_s).T


def earth_rate_bias(holds_gyro_raw: Sequence[np.ndarray], up: np.ndarray, latitude_deg: float,
                    *, raw_per_rad_s: float | np.ndarray = 1.0) -> EarthRateBias:
    """The gyro bias from static holds with the vertical Earth rate removed pose by pose.

    Each hold's mean (of the samples within 4 robust standard deviations of its median) less
    :func:`vertical_earth_rate`, averaged weighted by the samples. What is left is the
    horizontal Earth rate, ``Ω cos φ`` in every pose towards north, which the heading turns:

    - in one pose, or in poses of one heading (turned about the north axis only), all of
      ``Ω cos φ`` stays: 5.2e-5 rad/s at 45°;
    - two poses of one 'up' and opposite headings cancel it;
    - independent uniform headings leave a random remainder of covariance
      ``(Ω cos φ)²/2·(I − ûᵢûᵢᵀ)`` per pose, averaged with the weights:
      ``heading_sigma``, about ``Ω cos φ/√(3N)`` per axis for N equal well-spread poses.

    ``sigma`` counts it as noise. Headings that follow each other (small turns about the
    vertical between poses) are not independent and leave more than ``heading_sigma``, up to
    ``Ω cos φ`` (on the simulator's ±90° yaw per move, errors over 1σ spread 1.4); a bias wanted
    below it needs the headings (a magnetometer) or a rate-norm fit.

    Parameters
    ----------
    holds_gyro_raw : sequence of numpy.ndarray, each shape (N_j, 3)
        Raw gyro readings of each static hold, raw units; one 'up' per hold.
    up : numpy.ndarray, shape (P, 3)
        'Up' of each hold, accelerometer platform frame.
    latitude_deg : float
        Degrees.
    raw_per_rad_s : float or numpy.ndarray, shape (3, 3)
        As for :func:`remove_vertical_earth_rate`.

    Returns
    -------
    EarthRateBias

    Raises
    ------
    InsufficientDataError
        No still samples.
    InputError
        Not one 'up' per hold, or non-finite readings.
    """
    holds = [np.asarray(h, dtype=float).reshape(-1, 3) for h in holds_gyro_raw]
    ups = np.asarray(up, dtype=float).reshape(-1, 3)
    if len(ups) != len(holds):
        raise InputError(f"Expected one 'up' per hold, got {len(ups)} for {len(holds)} holds.")
    keep = [i for i, h in enumerate(holds) if len(h)]
    if not keep:
        raise InsufficientDataError("No still gyro samples for the bias; record at least one "
                                    "static hold.")
    holds, ups = [holds[i] for i in keep], ups[keep]
    if not all(np.all(np.isfinite(h)) for h in holds):
        raise InputError("Expected finite gyro readings in the static holds.")
    d = _distortion(raw_per_rad_s)
    centres = [median(h, axis=0) for h in holds]
    deviations = np.concatenate([h - c for h, c in zip(holds, centres, strict=True)])
    noise = 1.4826 * median(np.abs(deviations), axis=0)
    means = np.empty((len(holds), 3))
    counts = np.empty((len(holds), 3))
    for i, (h, c) in enumerate(zip(holds, centres, strict=True)):
        kept = (np.abs(h - c) <= np.maximum(4.0 * noise, 1e-300)) | (h == c)
        counts[i] = kept.sum(axis=0)
        means[i] = np.where(kept, h, 0.0).sum(axis=0) / counts[i]
    removed = vertical_earth_rate(ups, latitude_deg) @ d.T
    weights = counts / counts.sum(axis=0)
    bias = np.sum(weights * (means - removed), axis=0)
    horizontal = EARTH_RATE_RAD_S * math.cos(math.radians(latitude_deg))
    u = _unit(ups)
    plane = np.eye(3) - u[:, :, None] * u[:, None, :]
    # Per axis a: Var = Σ w_ia² (D·(Ω cos φ)²/2·(I − ûûᵀ)·Dᵀ)_aa.
    per_pose = horizontal**2 / 2 * np.einsum("aj,njk,ak->na", d, plane, d)
    heading_sigma = np.sqrt(np.sum(weights**2 * per_pose, axis=0))
    noise_sigma = noise / np.sqrt(counts.sum(axis=0))
    return EarthRateBias(bias=bias, sigma=np.hypot(noise_sigma, heading_sigma),
                         noise_sigma=noise_sigma, heading_sigma=heading_sigma,
                         removed=removed, remainder_bound_rad_s=horizontal,
                         n_samples=int(sum(len(h) for h in holds)))


def _polar(k: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``k`` (Frobenius), det = +1."""
    u, _, vt = np.linalg.svd(k)
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


def rate_norm_frame(fitted: RateNormFit, means_raw: np.ndarray, up: np.ndarray, *,
                    latitude_deg: float | None = None,
                    rate_table_rad_s: float | None = None) -> np.ndarray:
    """The rotation from a rate-norm fit's own frame to the accelerometer's platform frame.

    With it, ``R @ fitted.correction`` is the file's full ``M`` (calibrated gyro and
    accelerometer in one frame). ``ω_i = M·(mean_i − b)`` in the fit's frame:

    - on a rate table turning about the vertical, ``R ω_i = (r + Ω sin φ)·û_i``: the rotation
      of Wahba's problem, in closed form (SVD);
    - in Earth-rate mode only ``û_iᵀ R ω_i = Ω sin φ`` is known (the heading is not): a
      linear least-squares ``K`` over the nine entries (no guess), its nearest rotation, then
      Gauss–Newton on SO(3). It needs 9 poses or more and ``latitude_deg``; the first-order
      sensitivity is ``Ω cos φ``, so it fails only at the poles.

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
    rot = _polar(k.reshape(3, 3))
    for _ in range(20):
        residual = np.einsum("ni,ij,nj->n", ups, rot, omega) - target
        # d(uᵀ Exp(φ) R ω)/dφ = uᵀ [−(Rω)]× = ((Rω) × u)ᵀ
        jac = np.cross(omega @ rot.T, ups)
        if np.linalg.matrix_rank(jac) < 3:
            raise InsufficientDataError("The poses do not determine the gyro's rotation "
                                        "against the accelerometer; add poses of other "
                                        "attitudes.")
        step = -np.linalg.lstsq(jac, residual, rcond=None)[0]
        rot = _qmatrix(_qexp(step)) @ rot
        if float(np.max(np.abs(step))) < 1e-12:
            break
    return rot
