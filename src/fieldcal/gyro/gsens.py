"""The gyro bias that moves with the specific force (g-sensitivity), fitted with the matrix.

MEMS and many tactical-grade gyros read a rate that is linear in the specific force they feel
(0.01–0.2 °/s per g). The model, calibrated frame (the accelerometer's platform frame)::

    ω = M · (raw − b) − G · f

with ``f`` the calibrated specific force, m/s², from the accelerometer at the same instant, and
``G`` 3×3 in rad/s per m/s². It is fitted in the raw form ``raw − b − H·f`` with
``H = M⁻¹·G`` (raw units per m/s²): ``H`` moves the bias, so the motions are integrated as
:mod:`fieldcal.gyro.motions` integrates them, from the per-sample corrected readings.

Two kinds of observation, both three rows each:

- each hold's gyro mean ``h_p = b + H·f_p (+ M⁻¹·e_p)``, ``f_p`` its calibrated specific force
  and ``e_p`` the known (vertical) Earth rate when the latitude is given: three equations per
  hold, so the holds alone determine ``b`` and ``H`` (:func:`hold_start`, the closed-form
  start: a linear least squares of the means on ``[1, f]``);
- each motion's residual rotation vector (:mod:`fieldcal.gyro.motions`), whose integrated
  rate now includes ``−G·f`` along the turn.

Each group is whitened by its own residual standard deviation (the holds in raw units, the
motions in radians) and the two are fitted together by Levenberg–Marquardt
(:func:`fieldcal.lsq.solve`); the covariance is the whitened Jacobian's, scaled by the
residual variance. :func:`select_g_sensitivity` fits the model with and without ``G`` on the
same observations and keeps ``G`` only when the corrected Akaike criterion (one variance per
group) and the leave-one-out prediction of whole holds, and of whole motions, all say so;
otherwise the caller keeps the gyro fit it had, unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldcal import lsq
from fieldcal.errors import InputError, InsufficientDataError
from fieldcal.gyro.choice import AICC_MARGIN
from fieldcal.gyro.earthrate import EARTH_RATE_RAD_S
from fieldcal.gyro.jacobian import (
    _Batch,
    _batch_of,
    _corrected,
    _Directions,
    _motion_jacobian,
    _Padded,
    _padded,
    _residuals,
)
from fieldcal.gyro.motions import (
    _FD_STEP,
    MODEL_TERMS,
    GyroFit,
    Motion,
    _parameters,
    _update,
    _update_directions,
)
from fieldcal.gyro.motions import rotation_residual_deg as _motion_residual_deg

__all__ = ["G_TERMS", "MIN_HOLDS", "GSensitivity", "GSensitivityChoice", "HoldMeans",
           "fit_g_sensitivity", "g_information_criterion", "g_sensitive_residual_deg",
           "hold_start", "select_g_sensitivity"]

#: Standard gravity, m/s² per g: the summary's °/s per g.
STANDARD_GRAVITY = 9.80665
#: Fewest holds: twelve unknowns (b, H), three equations per hold, some left for the residual.
MIN_HOLDS = 6
#: A step whose every coordinate is below this share of its standard error ends the fit.
_STEP_SHARE = 1e-6
#: Coordinates of b and H steps: this rate (rad/s) through the gyro's mean sensitivity.
_RATE_UNIT_RAD_S = 1e-3


@dataclass(frozen=True, eq=False)
class HoldMeans:
    """The static holds as the g-sensitive fit reads them.

    Attributes
    ----------
    gyro_raw : numpy.ndarray, shape (P, 3)
        Each hold's mean gyro reading, raw units, sensor frame.
    force_m_s2 : numpy.ndarray, shape (P, 3)
        Each hold's mean calibrated specific force, m/s², accelerometer platform frame.
    earth_rad_s : numpy.ndarray, shape (P, 3), or None
        The Earth rate each hold reads that is known (its vertical part, from the latitude),
        rad/s, platform frame; None when the latitude is not given (the vertical Earth rate,
        ``Ω sin φ / g`` per m/s² along 'up', then shows in ``G``: 0.004 °/s per g at 45°).
    """

    gyro_raw: np.ndarray
    force_m_s2: np.ndarray
    earth_rad_s: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class GSensitivity:
    """A joint fit of ``ω = M·(raw − b) − G·f`` (module docstring).

    Attributes
    ----------
    fit : GyroFit
        ``M``, ``b`` and their figures from the joint fit (``residual_deg`` and
        ``loo_residual_deg`` per motion, with ``G`` applied when fitted).
    matrix : numpy.ndarray, shape (3, 3)
        ``G``, rad/s per m/s², platform frame (zero when not fitted).
    covariance : numpy.ndarray, shape (9, 9)
        Covariance of ``G``'s entries, row-major, (rad/s per m/s²)² (zero when not fitted).
    sigma : numpy.ndarray, shape (3, 3)
        1σ of each entry of ``G``, rad/s per m/s².
    bias_sigma : numpy.ndarray, shape (3,)
        1σ of ``b`` from the joint fit, raw units.
    g_terms : str
        The terms of ``G`` fitted (:data:`G_TERMS`).
    hold_residual_raw : numpy.ndarray, shape (P, 3)
        Each hold's mean less the model's prediction, raw units.
    loo_hold_residual_raw : numpy.ndarray, shape (P, 3)
        The same with the hold left out of the fit (first order), raw units.
    sigma_hold_raw, sigma_motion_rad : float
        The residual standard deviation of each group (per equation) that whitened it.
    """

    fit: GyroFit
    matrix: np.ndarray
    covariance: np.ndarray
    sigma: np.ndarray
    bias_sigma: np.ndarray
    g_terms: str
    hold_residual_raw: np.ndarray
    loo_hold_residual_raw: np.ndarray
    sigma_hold_raw: float
    sigma_motion_rad: float

    @property
    def largest(self) -> tuple[float, float, str]:
        """The largest entry of ``G`` in magnitude, its 1σ (both °/s per g) and its name 'xy'."""
        i, j = np.unravel_index(int(np.argmax(np.abs(self.matrix))), (3, 3))
        per_g = math.degrees(1.0) * STANDARD_GRAVITY
        return (float(self.matrix[i, j]) * per_g, float(self.sigma[i, j]) * per_g,
                "xyz"[i] + "xyz"[j])


@dataclass(frozen=True, eq=False)
class GSensitivityChoice:
    """Whether the holds and motions support ``G`` (:func:`select_g_sensitivity`).

    Attributes
    ----------
    chosen : bool
        True when ``G`` predicts the held-out holds and, separately, the held-out motions
        better, its AICc is lower by more than :data:`AICC_MARGIN`, and its largest gain
        exceeds what the Earth rate can mimic (:func:`select_g_sensitivity`).
    with_g, without_g : GSensitivity
        The joint fits with every term of ``G`` and without it (without the Earth rate in
        the holds, with the isotropic term that stands for its unknown vertical part).
    criterion : dict of str to float
        AICc of each (``"with"``, ``"without"``), one variance per group; lower is better.
    held_out : dict of str to float
        Sums of squares of the left-out residuals (first order) of the holds and of the
        motions, with and without ``G`` (``"holds with"``, ``"motions without"``...), each
        over the variance of its group in the fit without ``G`` (one yardstick for both);
        lower is better.
    reason : str
        One line for the summary.
    """

    chosen: bool
    with_g: GSensitivity
    without_g: GSensitivity
    criterion: dict[str, float]
    held_out: dict[str, float]
    reason: str


def _checked_holds(holds: HoldMeans) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    raw = np.asarray(holds.gyro_raw, dtype=float)
    force = np.asarray(holds.force_m_s2, dtype=float)
    earth = (np.zeros_like(force) if holds.earth_rad_s is None
             else np.asarray(holds.earth_rad_s, dtype=float))
    if raw.ndim != 2 or raw.shape[1:] != (3,) or force.shape != raw.shape or (
            earth.shape != raw.shape):
        raise InputError(f"Expected the holds' gyro means, specific forces and Earth rates as "
                         f"(P, 3) each, got {raw.shape}, {force.shape} and {earth.shape}.")
    if not (np.all(np.isfinite(raw)) and np.all(np.isfinite(force))
            and np.all(np.isfinite(earth))):
        raise InputError("Expected finite hold means.")
    return raw, force, earth


def hold_start(holds: HoldMeans, correction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fit the holds' means linearly on their specific force: the closed-form start.

    Parameters
    ----------
    holds : HoldMeans
        At least :data:`MIN_HOLDS`, their forces spread in direction.
    correction : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit: turns the known Earth rate into raw units.

    Returns
    -------
    bias : numpy.ndarray, shape (3,)
        ``b``, raw units.
    h : numpy.ndarray, shape (3, 3)
        ``H = M⁻¹·G``, raw units per m/s².

    Raises
    ------
    InsufficientDataError
        Too few holds, or forces too alike to separate ``H`` from ``b``.
    """
    raw, force, earth = _checked_holds(holds)
    if len(raw) < MIN_HOLDS:
        raise InsufficientDataError(f"Too few holds for the g-sensitivity: {len(raw)}, need at "
                                    f"least {MIN_HOLDS}.")
    design = np.column_stack([np.ones(len(raw)), force])
    singular = np.linalg.svd(design / np.linalg.norm(design, axis=0), compute_uv=False)
    if singular[-1] < 1e-6 * singular[0]:
        raise InsufficientDataError("The holds' specific forces are too alike to tell a "
                                    "g-sensitive bias from a constant one.")
    target = raw - earth @ np.linalg.inv(correction).T
    solution = np.linalg.lstsq(design, target, rcond=None)[0]
    return solution[0].copy(), solution[1:].T.copy()


@dataclass(frozen=True, eq=False)
class _Problem:
    """What the residuals need: the motions, the holds, the whitening and the coordinates."""

    samples: _Padded  # the motions' raw gyro and specific forces, checked once
    hold_raw: np.ndarray  # (P, 3)
    hold_force: np.ndarray  # (P, 3)
    hold_earth: np.ndarray  # (P, 3) rad/s
    model: str
    g_terms: str  # a key of G_TERMS
    unit_b: float  # raw units per step coordinate of b
    sigma_motion: float  # rad
    sigma_hold: float  # raw

    @property
    def terms(self) -> int:
        return MODEL_TERMS[self.model] + 3 + G_TERMS[self.g_terms]


#: How ``G`` is fitted: every entry; ``s·I`` only (what the vertical Earth rate at an unknown
#: latitude looks like in the holds: ``Ω sin φ`` along 'up', ``f/|f|``); not at all.
G_TERMS = {"full": 9, "isotropic": 1, "none": 0}
_Point = tuple[np.ndarray, np.ndarray, np.ndarray]  # M (3, 3), b (3,), G (3, 3)
_Formed = tuple[np.ndarray, _Batch]  # corrected rates (3, K, L + 1) and steps, at a point


def _step(problem: _Problem, x: _Point, step: np.ndarray) -> _Point:
    m, b, g = x
    n = MODEL_TERMS[problem.model]
    moved = _update(m, step[None, :n], problem.model)[0]
    b = b + problem.unit_b * step[n:n + 3]
    unit_g = _RATE_UNIT_RAD_S / STANDARD_GRAVITY
    if problem.g_terms == "full":
        g = g + unit_g * step[n + 3:].reshape(3, 3)
    elif problem.g_terms == "isotropic":
        g = g + unit_g * step[n + 3] * np.eye(3)
    return moved, b, g


def _formed(problem: _Problem, x: _Point) -> _Formed:
    """Form the corrected rates (3, K, L + 1), raw units, and the motions' steps at ``x``."""
    m, b, g = x
    rate = _corrected(problem.samples, b, np.linalg.solve(m, g))
    return rate, _batch_of(problem.samples, rate)


def _raw_residuals(problem: _Problem, x: _Point,
                   formed: _Formed | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Motion residual rotation vectors (K, 3), rad, and hold residuals (P, 3), raw units.

    ``formed``: :func:`_formed` at ``x``, when the caller has it.
    """
    m, b, g = x
    h = np.linalg.solve(m, g)
    _, batch = _formed(problem, x) if formed is None else formed
    motion = _residuals(batch, m[None])[0]
    predicted = b + problem.hold_force @ h.T + problem.hold_earth @ np.linalg.inv(m).T
    return motion, problem.hold_raw - predicted


def _whitened(problem: _Problem, x: _Point,
              formed: _Formed | None = None) -> np.ndarray:
    motion, hold = _raw_residuals(problem, x, formed)
    return np.concatenate([motion.ravel() / problem.sigma_motion,
                           hold.ravel() / problem.sigma_hold])


def _directions(problem: _Problem, x: _Point) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                       np.ndarray]:
    """δM, δb, δG and δH of a unit step in each coordinate of :func:`_step`, at ``x``.

    Shapes (n, 3, 3), (n, 3), (n, 3, 3), (n, 3, 3) for the n terms; ``H = M⁻¹·G`` moves
    with both: ``δH = M⁻¹·(δG − δM·H)``.
    """
    m, _, g = x
    n, terms = MODEL_TERMS[problem.model], problem.terms
    d_m = np.zeros((terms, 3, 3))
    d_m[:n] = _update_directions(m, problem.model)
    d_b = np.zeros((terms, 3))
    d_b[n:n + 3] = problem.unit_b * np.eye(3)
    d_g = np.zeros((terms, 3, 3))
    unit_g = _RATE_UNIT_RAD_S / STANDARD_GRAVITY
    if problem.g_terms == "full":
        d_g[n + 3:] = unit_g * np.eye(9).reshape(9, 3, 3)
    elif problem.g_terms == "isotropic":
        d_g[n + 3] = unit_g * np.eye(3)
    inverse = np.linalg.inv(m)
    d_h = inverse @ (d_g - d_m @ (inverse @ g))
    return d_m, d_b, d_g, d_h


def _jacobian(problem: _Problem, x: _Point, res: np.ndarray,
              formed: _Formed | None = None) -> np.ndarray:
    """Take the Jacobian (3K + 3P, n) of the whitened residuals at ``x``, first order.

    The motions' rows analytic (:func:`fieldcal.gyro.jacobian._motion_jacobian`), the
    holds' exact: ``δ(h_p − b − H·f_p − M⁻¹·e_p) = −δb − δH·f_p + M⁻¹·δM·M⁻¹·e_p``. ``res``
    is not needed; ``formed``: :func:`_formed` at ``x``, when the caller has it.
    """
    m = x[0]
    d_m, d_b, _, d_h = _directions(problem, x)
    rate, batch = _formed(problem, x) if formed is None else formed
    motion = _motion_jacobian(batch, m, _Directions(d_m, d_b, d_h), padded=problem.samples,
                              rate=rate)
    inverse = np.linalg.inv(m)
    earth = problem.hold_earth @ inverse.T  # (P, 3): M⁻¹·e_p
    hold = (-d_b[:, None, :] - np.einsum("nab,pb->npa", d_h, problem.hold_force)
            + np.einsum("ab,nbc,pc->npa", inverse, d_m, earth))
    return np.concatenate([motion.reshape(-1, problem.terms) / problem.sigma_motion,
                           np.moveaxis(hold, 0, -1).reshape(-1, problem.terms)
                           / problem.sigma_hold])


def _solve(problem: _Problem, x0: _Point,
           start_jacobian: np.ndarray | None = None) -> lsq.Solution[_Point]:
    # lsq asks for a Jacobian at the point it evaluated last (the start, a step taken): the
    # rates and steps formed there are kept for it rather than formed again.
    last: list[tuple[_Point, _Formed]] = []

    def evaluate(x: _Point) -> tuple[np.ndarray, None]:
        last[:] = [(x, _formed(problem, x))]
        return _whitened(problem, x, last[0][1]), None

    def jacobian(x: _Point, r: np.ndarray) -> np.ndarray:
        return _jacobian(problem, x, r, last[0][1] if last and last[0][0] is x else None)

    def converged(step: np.ndarray, inverse: np.ndarray, _: _Point) -> bool:
        return bool(np.all(np.abs(step) <= _STEP_SHARE * np.sqrt(np.diag(inverse))))

    return lsq.solve(x0, evaluate, lambda x, s: _step(problem, x, s), converged,
                     max_iterations=50, damping=1e-3,
                     jacobian=jacobian,
                     start_jacobian=start_jacobian,
                     singular="the holds and motions cannot determine the g-sensitive gyro")


def _group_sigmas(motion: np.ndarray, hold: np.ndarray) -> tuple[float, float]:
    """Residual standard deviation per equation of each group (motions: two per motion).

    Of the motions' residual rotation vectors (K, 3), rad, and the holds' residuals (P, 3),
    raw units.
    """
    sm = math.sqrt(float(np.sum(motion**2)) / (2 * len(motion)))
    sh = math.sqrt(float(np.sum(hold**2)) / hold.size)
    # A noise-free simulation fits exactly: the smallest positive scatter stands in.
    return max(sm, 1e-300), max(sh, 1e-300)


def fit_g_sensitivity(motions: Sequence[Motion], holds: HoldMeans, start: GyroFit, *,
                      g_terms: str = "full") -> GSensitivity:
    """Fit ``M``, ``b`` and ``G`` jointly to the holds and the motions.

    Parameters
    ----------
    motions : sequence of Motion
        With ``accel_up``: the calibrated specific force, m/s², at each sample.
    holds : HoldMeans
        At least :data:`MIN_HOLDS`.
    start : GyroFit
        The fit without ``G`` (:func:`fieldcal.gyro.fit`): its matrix starts ``M``, its model
        is kept; ``b`` and ``H`` start from :func:`hold_start`.
    g_terms : {'full', 'isotropic', 'none'}
        The terms of ``G`` fitted (:data:`G_TERMS`); the fewer are the yardstick for ``G``.

    Returns
    -------
    GSensitivity

    Raises
    ------
    InsufficientDataError
        Too few holds, forces too alike, or observations that do not determine the terms.
    """
    if any(mo.accel_up is None for mo in motions):
        raise InputError("Expected the calibrated specific force `accel_up` during every "
                         "motion for the g-sensitivity.")
    if g_terms not in G_TERMS:
        raise InputError(f"Unknown g-sensitivity terms {g_terms!r}: give one of "
                         f"{', '.join(G_TERMS)}.")
    raw, force, earth = _checked_holds(holds)
    b0, h0 = hold_start(holds, start.correction)
    g0 = start.correction @ h0
    if g_terms != "full":
        b0 = np.mean(raw - earth @ np.linalg.inv(start.correction).T, axis=0)
        g0 = np.zeros((3, 3))
    unit_b = _RATE_UNIT_RAD_S * float(np.mean(np.abs(np.diag(np.linalg.inv(start.correction)))))
    problem = _Problem(samples=_padded(motions, force=True), hold_raw=raw, hold_force=force,
                       hold_earth=earth, model=start.model, g_terms=g_terms, unit_b=unit_b,
                       sigma_motion=1.0, sigma_hold=1.0)
    # Whitened by each group's scatter at the start, then once more at the fit: the weights
    # of a joint fit of two kinds of residual are their variances, estimated from the data.
    x0: _Point = (start.correction, b0, g0)
    sm, sh = _group_sigmas(*_raw_residuals(problem, x0))
    problem = dataclasses.replace(problem, sigma_motion=sm, sigma_hold=sh)
    first = _solve(problem, x0)
    rows = 3 * len(motions)
    motion, hold = first.residuals[:rows] * sm, first.residuals[rows:] * sh
    sm, sh = _group_sigmas(motion.reshape(-1, 3), hold.reshape(-1, 3))
    # The refit starts where the first fit ended, and only the weights change: the Jacobian
    # there is the first fit's end Jacobian (lsq takes it at the end point when no
    # `is_current` is given), each group's rows rescaled.
    start_jacobian = np.concatenate([first.jacobian[:rows] * (problem.sigma_motion / sm),
                                     first.jacobian[rows:] * (problem.sigma_hold / sh)])
    problem = dataclasses.replace(problem, sigma_motion=sm, sigma_hold=sh)
    return _result(problem, _solve(problem, first.x, start_jacobian))


def _result(problem: _Problem, solution: lsq.Solution[_Point]) -> GSensitivity:
    """Compute a joint fit's figures: covariance through the step coordinates, left-out rows."""
    m, b, g = solution.x
    k, p = len(problem.samples.dt), len(problem.hold_raw)
    n, terms = MODEL_TERMS[problem.model], problem.terms
    cov_step, _ = lsq.covariance(solution, 2 * k + 3 * p - terms)
    moved = [_step(problem, solution.x, s) for s in _FD_STEP * np.eye(terms)]
    to_m = np.stack([(x[0] - m).ravel() for x in moved], axis=1) / _FD_STEP
    to_g = np.stack([(x[2] - g).ravel() for x in moved], axis=1) / _FD_STEP
    base = _parameters(m)
    to_p = np.stack([_parameters(x[0]) - base for x in moved], axis=1) / _FD_STEP
    sigma_p = np.sqrt(np.clip(np.diag(to_p @ cov_step @ to_p.T), 0.0, None))
    cov_g = to_g @ cov_step @ to_g.T
    held_out, leverage = lsq.leave_one_out(solution, 3)
    motion = solution.residuals[:3 * k].reshape(k, 3) * problem.sigma_motion
    loo_motion = held_out[:k] * problem.sigma_motion
    fit = GyroFit(correction=m, offset=b, correction_covariance=to_m @ cov_step @ to_m.T,
                  scale=base[:3], scale_sigma=sigma_p[:3], misalignment=base[3:],
                  misalignment_sigma=sigma_p[3:],
                  residual_deg=np.degrees(np.linalg.norm(motion, axis=1)),
                  loo_residual_deg=np.degrees(np.linalg.norm(loo_motion, axis=1)),
                  residual_sigma_rad=problem.sigma_motion, iterations=solution.iterations,
                  converged=solution.converged, model=problem.model, leverage=leverage[:k])
    bias_sigma = problem.unit_b * np.sqrt(np.clip(np.diag(cov_step)[n:n + 3], 0.0, None))
    return GSensitivity(
        fit=fit, matrix=g, covariance=cov_g,
        sigma=np.sqrt(np.clip(np.diag(cov_g), 0.0, None)).reshape(3, 3), bias_sigma=bias_sigma,
        g_terms=problem.g_terms,
        hold_residual_raw=solution.residuals[3 * k:].reshape(p, 3) * problem.sigma_hold,
        loo_hold_residual_raw=held_out[k:] * problem.sigma_hold,
        sigma_hold_raw=problem.sigma_hold, sigma_motion_rad=problem.sigma_motion)


def g_information_criterion(result: GSensitivity) -> float:
    """Return the AICc of a joint fit, one Gaussian variance per group.

    ``Σ_g n_g·ln(RSS_g/n_g) + 2k + 2k(k + 1)/(n − k − 1)`` with ``n_g`` = 2K (motions) and
    3P (holds) and k the terms plus the two variances; inf when ``n ≤ k + 1``.

    Parameters
    ----------
    result : GSensitivity

    Returns
    -------
    float
        AICc, dimensionless (lower is better).
    """
    motion = np.radians(result.fit.residual_deg)
    hold = result.hold_residual_raw
    n_m, n_h = 2 * len(motion), hold.size
    k = MODEL_TERMS[result.fit.model] + 3 + G_TERMS[result.g_terms] + 2
    n = n_m + n_h
    if n <= k + 1:
        return math.inf
    log = (n_m * math.log(max(float(np.sum(motion**2)), 1e-300) / n_m)
           + n_h * math.log(max(float(np.sum(hold**2)), 1e-300) / n_h))
    return log + 2 * k + 2 * k * (k + 1) / (n - k - 1)


def _held_out(result: GSensitivity, yardstick: GSensitivity) -> tuple[float, float]:
    """Sum the left-out holds' and motions' squares, over the yardstick's variances."""
    motion = np.radians(result.fit.loo_residual_deg) / yardstick.sigma_motion_rad
    hold = result.loo_hold_residual_raw / yardstick.sigma_hold_raw
    return float(np.sum(hold**2)), float(np.sum(motion**2))


def select_g_sensitivity(motions: Sequence[Motion], holds: HoldMeans,
                         start: GyroFit) -> GSensitivityChoice:
    """Fit with and without ``G`` and keep ``G`` only where the data support it.

    Chosen when its AICc (:func:`g_information_criterion`) is lower by more than
    :data:`AICC_MARGIN`, the holds, and the motions, each left out in turn, are predicted
    better (:attr:`GSensitivityChoice.held_out`), and its largest gain (spectral norm)
    exceeds ``Ω/|g|`` (0.0043 °/s per g), the most the Earth rate, which a hold sees turned
    with its attitude, can mimic. Not chosen, the caller keeps ``start``.

    Parameters
    ----------
    motions, holds, start
        As for :func:`fit_g_sensitivity`.

    Returns
    -------
    GSensitivityChoice

    Raises
    ------
    InsufficientDataError
        As :func:`fit_g_sensitivity` (too few holds: no choice can be made).
    """
    # Without the latitude the holds see the vertical Earth rate as an isotropic G: the
    # yardstick then fits that term, so only a g-sensitivity beyond it is kept.
    without = fit_g_sensitivity(motions, holds, start,
                                g_terms="none" if holds.earth_rad_s is not None else "isotropic")
    with_g = fit_g_sensitivity(motions, holds, start, g_terms="full")
    criterion = {"with": g_information_criterion(with_g),
                 "without": g_information_criterion(without)}
    held_out: dict[str, float] = {}
    held_out["holds with"], held_out["motions with"] = _held_out(with_g, without)
    held_out["holds without"], held_out["motions without"] = _held_out(without, without)
    # A g-sensitivity shows first in the holds (three equations each): motions alone that
    # fit better with nine more terms are more often a systematic error of the motions.
    # The Earth rate (Ω) seen in a hold turns with its attitude as f does: a G whose largest
    # gain is below Ω/|g| could be the Earth rate alone, and is not told from it.
    beyond_earth = float(np.linalg.norm(with_g.matrix, 2)) > EARTH_RATE_RAD_S / STANDARD_GRAVITY
    chosen = (criterion["with"] < criterion["without"] - AICC_MARGIN
              and held_out["holds with"] < held_out["holds without"]
              and held_out["motions with"] < held_out["motions without"] and beyond_earth)
    value, sigma, name = with_g.largest
    reason = (f"{'kept' if chosen else 'not kept'}"
              f"{'' if beyond_earth else ' (no larger than the Earth rate can make)'}: "
              f"AICc {criterion['with']:.1f} with G, "
              f"{criterion['without']:.1f} without; left out, the holds "
              f"{held_out['holds with']:.1f} with, {held_out['holds without']:.1f} without, the "
              f"motions {held_out['motions with']:.1f} with, {held_out['motions without']:.1f} "
              f"without (largest term G_{name} {value:.3g} ± {sigma:.2g} °/s per g)")
    return GSensitivityChoice(chosen=chosen, with_g=with_g, without_g=without,
                              criterion=criterion, held_out=held_out, reason=reason)


def g_sensitive_residual_deg(motions: Sequence[Motion], correction: np.ndarray,
                             offset: np.ndarray, g_sensitivity: np.ndarray) -> np.ndarray:
    """Measure a g-sensitive calibration on motions it was not fitted to.

    Parameters
    ----------
    motions : sequence of Motion
        With ``accel_up``: the calibrated specific force, m/s², at each sample.
    correction : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit.
    offset : numpy.ndarray, shape (3,)
        ``b``, raw units.
    g_sensitivity : numpy.ndarray, shape (3, 3)
        ``G``, rad/s per m/s² (zeros: the gyro without it).

    Returns
    -------
    numpy.ndarray, shape (K,)
        Per motion, the angle between the measured 'up' after it and the predicted one,
        degrees (:func:`fieldcal.gyro.rotation_residual_deg`).
    """
    h = np.linalg.inv(np.asarray(correction, dtype=float)) @ np.asarray(g_sensitivity, float)
    if any(mo.accel_up is None for mo in motions):
        raise InputError("Expected the calibrated specific force `accel_up` during every "
                         "motion.")
    shifted = [Motion(t_s=mo.t_s, gyro_raw=np.asarray(mo.gyro_raw, dtype=float)
                      - np.asarray(mo.accel_up, dtype=float) @ h.T,
                      up_before=mo.up_before, up_after=mo.up_after) for mo in motions]
    return _motion_residual_deg(shifted, offset, correction)
