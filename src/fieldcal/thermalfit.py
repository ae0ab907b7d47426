"""The temperature dependence of a triad's bias (and scale): a polynomial in T, chosen by AICc.

Each pose (a hold of the accelerometer or the gyro) has a mean reading and a mean temperature
T. About the reference temperature ``T_ref`` (the middle of the range the poses cover),
``τ = T − T_ref`` and the bias is

    b(T) = c₀ + c₁ τ + c₂ τ² + c₃ τ³          (raw units; c_k in raw units per °C^k)

with the order K (0 to 3) chosen by the corrected Akaike information criterion, the rule of
``gyro.choice``: a higher order replaces the best lower one only when its AICc is lower by
more than :data:`AICC_MARGIN`. K = 0 is the calibration without temperature, so a log whose
temperature hardly moves (or whose bias does not) keeps it. The accelerometer's scale may
also change: ``D(T) = diag(1 + s τ) · D``, tried once the order is chosen, by the same rule.

- The accelerometer (:func:`fit_accel`): the known-norm fit of :mod:`fieldcal.normfit` on
  the pose means brought to ``T_ref``, ``y' = b₀ + (y − b(T)) / (1 + s τ)``, every parameter
  (the model's and the thermal terms) fitted jointly by :func:`fieldcal.lsq.solve`, the
  weights of the model's own fit.
- The gyro (:func:`fit_bias`): each hold's mean is its bias at its temperature (the Earth
  rate left in it is scatter about the polynomial, which the AICc's noise variance and the
  residual-scaled 1σ take in): weighted linear least squares per axis. The Earth rate turns
  with the heading, which follows itself from pose to pose: the residuals' lag-1 correlation
  in time order counts them as fewer independent ones in the AICc and the 1σ
  (:func:`_serial_inflation`).

The 1σ come from the inverse information scaled by χ²/dof (the residuals' variance, per axis
for the gyro): the poses' own scatter holds the temperature's drift within each of them.
Internally τ is divided by the half range, so that the powers are of order 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fieldcal import lsq, normfit, rank
from fieldcal.errors import FitError
from fieldcal.model import AccelModel, ModelKind

#: The highest order of the bias polynomial (PX4's and ArduPilot's: 3).
MAX_ORDER = 3
#: How much lower a richer model's AICc must be to replace a simpler one (gyro.choice's).
AICC_MARGIN = 2.0


@dataclass(frozen=True, kw_only=True, eq=False)
class ThermalFit:
    """The temperature terms a set of poses supports (:func:`fit_accel`, :func:`fit_bias`).

    Attributes
    ----------
    reference_c : float
        T_ref, °C: the middle of ``range_c``.
    range_c : tuple of float
        The lowest and highest pose temperature, °C.
    order : int
        K, the order chosen (0: no temperature dependence is supported).
    bias : numpy.ndarray, shape (K + 1, 3)
        c_k, raw units per °C^k; row 0 is the bias at T_ref.
    bias_sigma : numpy.ndarray, shape (K + 1, 3)
        Their 1σ.
    scale : numpy.ndarray, shape (3,), or None
        s, the relative scale change per °C, when chosen.
    scale_sigma : numpy.ndarray, shape (3,), or None
        Its 1σ.
    model : AccelModel or None
        The accelerometer's model at T_ref (the joint fit's); None for :func:`fit_bias`.
    criterion : tuple of float
        AICc of each order 0..3 tried (inf where the poses cannot determine it), then of the
        chosen order with the scale (inf when not tried).
    poses : int
        The poses fitted.
    birge_ratio : float
        √(χ²/dof) of the chosen fit (NaN without spare poses): about 1 when the pose noise
        explains what the terms leave.
    """

    reference_c: float
    range_c: tuple[float, float]
    order: int
    bias: np.ndarray
    bias_sigma: np.ndarray
    scale: np.ndarray | None
    scale_sigma: np.ndarray | None
    model: AccelModel | None
    criterion: tuple[float, ...]
    poses: int
    birge_ratio: float = math.nan


def _birge(cost: float, dof: int) -> float:
    return math.sqrt(cost / dof) if dof > 0 else math.nan


def information_criterion(cost: float, n: int, terms: int) -> float:
    """Return the AICc ``n·ln(RSS/n) + 2k + 2k(k + 1)/(n − k − 1)``, k = terms + 1 (the noise).

    Parameters
    ----------
    cost : float
        The (weighted) residual sum of squares.
    n : int
        Residuals.
    terms : int
        Parameters fitted.

    Returns
    -------
    float
        Dimensionless, lower is better; inf when ``n ≤ k + 1``.
    """
    k = terms + 1
    if n <= k + 1 or not math.isfinite(cost):
        return math.inf
    return n * math.log(max(cost, 1e-300) / n) + 2 * k + 2 * k * (k + 1) / (n - k - 1)


def _reference(temperature_c: np.ndarray) -> tuple[float, float, float]:
    """Return T_ref, the half range (≥ a small floor: no division by 0) and the minimum, °C."""
    low, high = float(np.min(temperature_c)), float(np.max(temperature_c))
    return 0.5 * (low + high), max(0.5 * (high - low), 1e-6), low


def _powers(u: np.ndarray, order: int) -> np.ndarray:
    """Return u^1..u^order, shape (N, order)."""
    return np.stack([u**k for k in range(1, order + 1)], axis=1) if order else np.empty((len(u), 0))


def _choose(criteria: list[float]) -> int:
    """Index of the chosen model among nested ones of growing size (AICC_MARGIN rule)."""
    best = 0
    for index in range(1, len(criteria)):
        if criteria[index] < criteria[best] - AICC_MARGIN:
            best = index
    return best


def _scaled(covariance: np.ndarray, cost: float, dof: int) -> np.ndarray:
    """Scale a covariance by χ²/dof, both ways (its noise from the residuals).

    Not only up, as normfit does: a pose's own scatter holds the drift of the temperature
    during it (its batch means follow the ramp), so the poses' noise overstates the noise of
    their means, and the 1σ from it alone came out 1.8x too large (bench/results/thermal.md).
    """
    return covariance * (cost / dof) if dof > 0 else covariance


# -- the gyro: linear ------------------------------------------------------------------------
def fit_bias(means: np.ndarray, variance: np.ndarray, temperature_c: np.ndarray, *,
             covered_c: np.ndarray | None = None) -> ThermalFit:
    """Fit the bias polynomial of holds: mean reading (N, 3) and its variance (N, 3), raw units.

    Parameters
    ----------
    means : numpy.ndarray, shape (N, 3)
        Each hold's mean reading, raw units.
    variance : numpy.ndarray, shape (N, 3)
        The variance of each mean, raw units² (> 0).
    temperature_c : numpy.ndarray, shape (N,)
        Each hold's mean temperature, °C.
    covered_c : numpy.ndarray, optional
        The temperatures whose range sets T_ref and ``range_c`` (default ``temperature_c``):
        all the poses', so that the gyro's terms share the accelerometer's.

    Returns
    -------
    ThermalFit
        Order 0 when no slope is supported; 1σ scaled by the residuals (the Earth rate and
        any drift are in them).
    """
    means = np.asarray(means, dtype=float)
    weights = 1.0 / np.asarray(variance, dtype=float)
    temperature_c = np.asarray(temperature_c, dtype=float)
    covered = temperature_c if covered_c is None else np.asarray(covered_c, dtype=float)
    reference, half, _ = _reference(covered)
    u = (temperature_c - reference) / half
    n = means.size
    fits: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for order in range(MAX_ORDER + 1):
        design = np.column_stack([np.ones(len(u)), _powers(u, order)])
        solved = _weighted_axes(design, means, weights)
        if solved is None:
            break
        fits.append(solved)
    # The richest fit's residuals are the closest to the noise whatever the order: their
    # serial correlation is every candidate's.
    inflation = _serial_inflation(fits[-1][3])
    criteria = [_axes_criterion(f[2], len(means), len(f[0]), inflation) for f in fits]
    order = _choose(criteria)
    coefficients, covariances, costs, _ = fits[order]
    dof = len(means) - (order + 1)
    sigma = np.sqrt(np.clip(covariances, 0.0, None) * (costs / dof if dof > 0 else 1.0)
                    * inflation)
    cost = float(np.sum(costs))
    scale_back = half ** -np.arange(order + 1)[:, None]
    return ThermalFit(reference_c=reference, range_c=_range(covered), order=order,
                      bias=coefficients * scale_back, bias_sigma=sigma * scale_back,
                      scale=None, scale_sigma=None, model=None,
                      criterion=tuple(criteria + [math.inf] * (MAX_ORDER + 2 - len(criteria))),
                      poses=len(means), birge_ratio=_birge(cost, n - 3 * (order + 1)))


def _serial_inflation(residuals: np.ndarray) -> np.ndarray:
    """Return ``(1 + ρ)/(1 − ρ)`` per axis (3,), ρ the lag-1 correlation of the residuals (N, 3).

    The holds in time order: the horizontal Earth rate in each turns with the heading, which
    moves by a bounded yaw from pose to pose (the simulator's ±90°: ρ ≈ 2/π), so neighbouring
    holds share it, and with the temperature following the time it passes for a slope (6 of 24
    logs without any dependence chose one, bench/results/thermal.md). AR(1) residuals of
    correlation ρ carry ``(1 − ρ)/(1 + ρ)`` of their count in independent information on a
    smooth regressor (a power of τ): the AICc's likelihood and the 1σ are scaled by it. ρ is
    held to [0, 0.9]: negative values (a noise the fit overshoots) earn no credit.
    """
    r = residuals - residuals.mean(axis=0)
    denominator = np.sum(r**2, axis=0)
    rho = np.sum(r[1:] * r[:-1], axis=0) / np.where(denominator > 0, denominator, 1.0)
    rho = np.clip(np.where(denominator > 0, rho, 0.0), 0.0, 0.9)
    return np.asarray((1.0 + rho) / (1.0 - rho))


def _axes_criterion(costs: np.ndarray, n: int, terms: int, inflation: np.ndarray) -> float:
    """Return the AICc of three axes fitted alike, each with its own noise variance.

    The Earth rate's share of the scatter differs between the vertical and the horizontal
    axes. ``n`` residuals and ``terms`` coefficients per axis; ``inflation`` (3,) divides
    each axis's log-likelihood (:func:`_serial_inflation`: fewer independent residuals).
    """
    k = 3 * (terms + 1)
    total = 3 * n
    if total <= k + 1 or not np.all(np.isfinite(costs)):
        return math.inf
    fit = sum(n / float(f) * math.log(max(float(c), 1e-300) / n)
              for c, f in zip(costs, inflation, strict=True))
    return fit + 2 * k + 2 * k * (k + 1) / (total - k - 1)


def _weighted_axes(design: np.ndarray, means: np.ndarray, weights: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Weighted least squares per axis.

    Returns coefficients (P, 3), their variances (P, 3), χ² (3,) and the weighted residuals
    (N, 3); None when the design cannot determine them.
    """
    coefficients = np.empty((design.shape[1], 3))
    variances = np.empty_like(coefficients)
    cost = np.zeros(3)
    residuals = np.empty_like(means)
    for axis in range(3):
        w = np.sqrt(weights[:, axis])
        a = design * w[:, None]
        inverse = rank.inverse_information(a.T @ a)
        if inverse is None or len(means) <= design.shape[1]:
            return None
        coefficients[:, axis] = inverse @ (a.T @ (means[:, axis] * w))
        variances[:, axis] = np.diag(inverse)
        residuals[:, axis] = a @ coefficients[:, axis] - means[:, axis] * w
        cost[axis] = float(np.sum(residuals[:, axis] ** 2))
    return coefficients, variances, cost, residuals


def _range(temperature_c: np.ndarray) -> tuple[float, float]:
    return float(np.min(temperature_c)), float(np.max(temperature_c))


# -- the accelerometer: joint with the known-norm fit ----------------------------------------
class _Joint:
    """The accelerometer's norm residuals of the model and thermal terms at given poses.

    Parameters are the model's free ones (``kind.free`` of the 9), then the bias
    coefficients of u^1..u^K (3 per order, x, y, z), then, with ``scale``, s per unit u.
    """

    def __init__(self, means: np.ndarray, noise_var: np.ndarray, u: np.ndarray,
                 gravity: float, kind: ModelKind, order: int, scale: bool,
                 sqrt_w: np.ndarray) -> None:
        self.means, self.noise_var, self.u, self.gravity = means, noise_var, u, gravity
        self.free, self.order, self.scale = np.flatnonzero(kind.free), order, scale
        self.sqrt_w = sqrt_w
        self.powers = _powers(u, order)  # (N, K)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return θ (9,), the coefficients (K, 3) and s (3,) of the vector ``x``."""
        theta, k = x[:9], 9 + 3 * self.order
        return theta, x[9:k].reshape(self.order, 3), x[k:k + 3] if self.scale else np.zeros(3)

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the weighted residuals (N,) and their Jacobian (N, free terms)."""
        theta, coefficients, s = self.split(x)
        bias = theta[:3]
        growth = 1.0 + np.outer(self.u, s)  # (N, 3)
        moved = self.means - bias - self.powers @ coefficients  # y − b(T), (N, 3)
        at_reference = bias + moved / growth
        r, jac, _ = normfit.residuals_and_jacobian(theta, at_reference, self.noise_var,
                                                   self.gravity)
        d_y = -jac[:, :3]  # ∂r/∂y' (the bias columns are −∂r/∂y')
        columns = [jac[:, self.free].copy()]
        # y' = b + (y − b − P c)/g: ∂y'/∂b = 1 − 1/g on top of θ's own bias columns.
        columns[0][:, :3] += d_y * (1.0 - 1.0 / growth)
        for k in range(self.order):
            columns.append(-d_y * self.powers[:, k:k + 1] / growth)
        if self.scale:
            columns.append(-d_y * moved * self.u[:, None] / growth**2)
        return r * self.sqrt_w, np.column_stack(columns) * self.sqrt_w[:, None]

    def moved(self, x: np.ndarray, step: np.ndarray) -> np.ndarray:
        """Return ``x`` moved by a step in the free coordinates."""
        trial = x.copy()
        trial[self.free] += step[:len(self.free)]
        trial[9:] += step[len(self.free):]
        return trial


def _fit_joint(start: AccelModel, means: np.ndarray, noise_var: np.ndarray, u: np.ndarray,
               gravity: float, kind: ModelKind, order: int, scale: bool
               ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Fit one candidate: parameters, the inverse information, χ²; None when not determined."""
    _, _, var = normfit.residuals_and_jacobian(start.as_vector(), means, noise_var, gravity)
    joint = _Joint(means, noise_var, u, gravity, kind, order, scale, np.sqrt(1.0 / var))
    x0 = np.concatenate([start.as_vector(), np.zeros(3 * order + (3 if scale else 0))])
    if kind is ModelKind.BIAS_SCALE:
        x0[6:9] = 0.0
    terms = kind.n_parameters + 3 * order + (3 if scale else 0)
    if len(means) <= terms:
        return None

    def negligible(step: np.ndarray, inverse: np.ndarray, _: np.ndarray) -> bool:
        return bool(np.all(np.abs(step) <= 1e-4 * np.sqrt(np.diag(inverse))))

    try:
        solution = lsq.solve(x0, joint.evaluate, joint.moved, negligible, max_iterations=100,
                             damping=1e-6, min_damping=1e-12,
                             feasible=lambda x: bool(np.all(x[3:6] > 0)),
                             singular="singular")
    except FitError:
        return None
    inverse = rank.inverse_information(solution.normal)
    if inverse is None:
        return None
    return solution.x, inverse, solution.cost


def fit_accel(start: AccelModel, means: np.ndarray, noise_var: np.ndarray,
              temperature_c: np.ndarray, gravity: float, kind: ModelKind) -> ThermalFit:
    """Fit the accelerometer's model with the thermal terms its poses support.

    Parameters
    ----------
    start : AccelModel
        The model fitted without temperature (the start, and the weights' model).
    means : numpy.ndarray, shape (N, 3)
        Pose means, raw units, sensor frame.
    noise_var : numpy.ndarray, shape (N, 3)
        Per-axis variance of each pose mean, raw units².
    temperature_c : numpy.ndarray, shape (N,)
        Each pose's mean temperature, °C.
    gravity : float
        The reference norm, m/s².
    kind : ModelKind
        The model's terms (the plain fit's).

    Returns
    -------
    ThermalFit
        Order 0 and no scale when the poses support no temperature term.
    """
    temperature_c = np.asarray(temperature_c, dtype=float)
    reference, half, _ = _reference(temperature_c)
    u = (temperature_c - reference) / half
    n = len(means)
    fits: list[tuple[np.ndarray, np.ndarray, float]] = []
    criteria: list[float] = []
    for order in range(MAX_ORDER + 1):
        found = _fit_joint(start, means, noise_var, u, gravity, kind, order, False)
        if found is None:
            break
        fits.append(found)
        criteria.append(information_criterion(found[2], n, len(found[1])))
    order = _choose(criteria) if criteria else 0
    with_scale = _fit_joint(start, means, noise_var, u, gravity, kind, order, True)
    scale_criterion = (math.inf if with_scale is None
                       else information_criterion(with_scale[2], n, len(with_scale[1])))
    chosen = fits[order] if fits else None
    scaled = chosen is None or scale_criterion < criteria[order] - AICC_MARGIN
    if scaled:
        chosen = with_scale
    criterion = tuple(criteria + [math.inf] * (MAX_ORDER + 1 - len(criteria))
                      + [scale_criterion])
    if chosen is None:
        return ThermalFit(reference_c=reference, range_c=_range(temperature_c), order=0,
                          bias=start.bias[None].copy(), bias_sigma=np.zeros((1, 3)), scale=None,
                          scale_sigma=None, model=start, criterion=criterion, poses=n)
    return _accel_fit(chosen, kind, order, scaled, n, half,
                      (reference, _range(temperature_c), criterion))


def _accel_fit(chosen: tuple[np.ndarray, np.ndarray, float], kind: ModelKind, order: int,
               scaled: bool, n: int, half: float,
               about: tuple[float, tuple[float, float], tuple[float, ...]]) -> ThermalFit:
    """Make the ThermalFit of a joint fit, its coefficients per °C^k (not per unit u)."""
    x, inverse, cost = chosen
    terms = len(inverse)
    covariance = _scaled(inverse, cost, n - terms)
    sigma = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    free = kind.n_parameters
    theta = x[:9]
    coefficients = x[9:9 + 3 * order].reshape(order, 3)
    coefficient_sigma = sigma[free:free + 3 * order].reshape(order, 3)
    bias_sigma = sigma[:3]  # the bias is free in every kind, first
    per_c = half ** -np.arange(1, order + 1)[:, None]
    scale = scale_sigma = None
    if scaled:
        scale, scale_sigma = x[9 + 3 * order:] / half, sigma[free + 3 * order:] / half
    reference, range_c, criterion = about
    return ThermalFit(reference_c=reference, range_c=range_c, order=order,
                      bias=np.vstack([theta[:3], coefficients * per_c]),
                      bias_sigma=np.vstack([bias_sigma, coefficient_sigma * per_c]),
                      scale=scale, scale_sigma=scale_sigma, model=AccelModel.from_vector(theta),
                      criterion=criterion, poses=n, birge_ratio=_birge(cost, n - terms))
