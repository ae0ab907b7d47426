"""One damped least-squares solver for every nonlinear fit, with its covariance and leave-one-out.

:func:`solve` minimises ``‖r(x)‖²`` over parameters ``x`` of any form (a vector, a matrix, a
pair of arrays): the caller says how a step of n numbers moves ``x`` (``update``), so a fit on
a manifold (a rotation, a matrix kept in a model's form) steps in its own coordinates. Two
modes:

- Levenberg–Marquardt (``damping`` a number): the step solves
  ``(JᵀJ + λ·diag(JᵀJ))·δ = −Jᵀr``; a step that lowers the cost (or keeps it) is taken and λ
  divided by 10 (down to ``min_damping``), one that does not multiplies λ by 10, and the fit
  gives up once λ passes ``max_damping``. The test ``converged(δ, (JᵀJ)⁻¹, x)`` is applied before
  a step is taken, on a current Jacobian: the converged step is not taken. A Jacobian that
  costs (finite differences) may be kept over steps: ``jacobian`` and ``is_current`` say how.
- Gauss–Newton (``damping=None``): every step ``δ = −(JᵀJ)⁻¹Jᵀr`` is taken, the inverse by
  :func:`fieldcal.rank.inverse_information`; ``converged`` is tested on each step taken.

:func:`covariance` and :func:`leave_one_out` read a :class:`Solution`: the Jacobian scaled by
the residual variance, and each observation's residual under the fit without it to first
order (one Gauss–Newton step from the full fit).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from fieldcal import rank
from fieldcal.errors import FitError

__all__ = ["Solution", "covariance", "leave_one_out", "solve"]

X = TypeVar("X")

#: Residuals (m,) and, when it comes at no extra cost, their Jacobian (m, n) at a point.
Evaluate = Callable[[X], tuple[np.ndarray, np.ndarray | None]]


@dataclass(frozen=True, eq=False)
class Solution(Generic[X]):
    """The end point of :func:`solve`.

    Attributes
    ----------
    x : any
        The parameters, in the caller's form.
    residuals : numpy.ndarray, shape (m,)
        ``r(x)``.
    jacobian : numpy.ndarray, shape (m, n)
        ``∂r/∂δ`` at ``x`` in the coordinates of the steps (taken at ``x``, or at a point the
        caller's ``is_current`` accepts as as good).
    cost : float
        ``‖r(x)‖²``.
    iterations : int
        Steps computed (taken or not).
    steps : int
        Steps taken.
    converged : bool
        The last step computed passed ``converged``.
    """

    x: X
    residuals: np.ndarray
    jacobian: np.ndarray
    cost: float
    iterations: int
    steps: int
    converged: bool

    @property
    def normal(self) -> np.ndarray:
        """The normal (information) matrix ``JᵀJ``, shape (n, n)."""
        return np.asarray(self.jacobian.T @ self.jacobian)


def _jacobian_at(x: X, r: np.ndarray, given: np.ndarray | None,
                 jacobian: Callable[[X, np.ndarray], np.ndarray] | None) -> np.ndarray:
    if given is not None:
        return given
    if jacobian is None:
        raise ValueError("Expected `jacobian` when `evaluate` gives no Jacobian.")
    return jacobian(x, r)


def solve(x0: X, evaluate: Evaluate[X], update: Callable[[X, np.ndarray], X],
          converged: Callable[[np.ndarray, np.ndarray, X], bool], *, max_iterations: int,
          damping: float | None = 1e-3, min_damping: float = 1e-9, max_damping: float = 1e12,
          jacobian: Callable[[X, np.ndarray], np.ndarray] | None = None,
          start_jacobian: np.ndarray | None = None,
          is_current: Callable[[X, X], bool] | None = None,
          refresh_below: float = np.inf,
          feasible: Callable[[X], bool] | None = None,
          singular: str = "the observations cannot determine every parameter (singular "
                          "normal matrix)",
          stop_when_singular: bool = False) -> Solution[X]:
    """Minimise ``‖r(x)‖²`` by Levenberg–Marquardt or Gauss–Newton (module docstring).

    Parameters
    ----------
    x0 : any
        Starting parameters, in the caller's form.
    evaluate : callable ``x -> (r, J or None)``
        Residuals, shape (m,), and their Jacobian, shape (m, n), when it is cheap; None asks
        ``jacobian`` for it.
    update : callable ``(x, δ) -> x``
        ``x`` moved by a step ``δ``, shape (n,).
    converged : callable ``(δ, (JᵀJ)⁻¹, x) -> bool``
        Whether the step ``δ`` computed at ``x`` is negligible; ``(JᵀJ)⁻¹`` gives the standard
        errors of the steps' coordinates (times the residual's σ).
    max_iterations : int
        Most steps computed.
    damping : float or None
        Starting λ of Levenberg–Marquardt; None for Gauss–Newton.
    min_damping, max_damping : float
        λ never falls below the first; the fit stops once it passes the second.
    jacobian : callable ``(x, r) -> J``, optional
        The Jacobian at ``x`` where ``evaluate`` gives none (Levenberg–Marquardt only).
    start_jacobian : numpy.ndarray, shape (m, n), optional
        The Jacobian at ``x0`` when the caller has it (a refit from an earlier end point with
        its rows reweighted, say): taken as current there instead of asking ``jacobian``
        (Levenberg–Marquardt only).
    is_current : callable ``(x, taken_at) -> bool``, optional
        Whether a Jacobian taken at ``taken_at`` is as good at ``x`` as one taken there; without
        it only one taken at ``x`` is. A step is judged converged, and a failed step raises λ,
        only on a current Jacobian; a failed step on an old one re-takes it instead.
    refresh_below : float
        A step taken whose largest entry is below this re-takes an old Jacobian (the fit is
        nearly done); inf re-takes it after every step.
    feasible : callable ``x -> bool``, optional
        A trial point outside the domain counts as a failed step (Levenberg–Marquardt).
    singular : str
        The FitError raised when ``JᵀJ`` fails the rank test
        (:func:`fieldcal.rank.inverse_information`).
    stop_when_singular : bool
        Stop there instead of raising (the caller refuses by its own test).

    Returns
    -------
    Solution
    """
    if damping is None:
        if start_jacobian is not None:
            raise ValueError("Expected no `start_jacobian` for Gauss–Newton: `evaluate` gives "
                             "every Jacobian.")
        return _gauss_newton(x0, evaluate, update, converged, max_iterations, singular,
                             stop_when_singular)
    return _levenberg_marquardt(x0, evaluate, update, converged, max_iterations, damping,
                                (min_damping, max_damping), jacobian, start_jacobian, is_current,
                                refresh_below, feasible, singular, stop_when_singular)


def _levenberg_marquardt(x0: X, evaluate: Evaluate[X], update: Callable[[X, np.ndarray], X],
                         converged: Callable[[np.ndarray, np.ndarray, X], bool],
                         max_iterations: int, damping: float, bounds: tuple[float, float],
                         jacobian: Callable[[X, np.ndarray], np.ndarray] | None,
                         start_jacobian: np.ndarray | None,
                         is_current: Callable[[X, X], bool] | None, refresh_below: float,
                         feasible: Callable[[X], bool] | None, singular: str,
                         stop_when_singular: bool) -> Solution[X]:
    min_damping, max_damping = bounds
    x = x0
    r, given = evaluate(x)
    jac = _jacobian_at(x, r, given if start_jacobian is None else start_jacobian, jacobian)
    taken_at = x
    cost = float(r @ r)

    def current() -> bool:
        return taken_at is x or (is_current is not None and is_current(x, taken_at))

    done = False
    iterations = steps = 0
    while iterations < max_iterations:
        iterations += 1
        normal = jac.T @ jac
        inverse = rank.inverse_information(normal)
        if inverse is None:
            if stop_when_singular:
                break
            raise FitError(singular)
        # Full rank: the damped matrix is positive definite, so solve cannot fail.
        step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -(jac.T @ r))
        if converged(step, inverse, x) and current():
            done = True
            break
        trial = update(x, step)
        trial_r, trial_jac, trial_cost = r, None, np.inf
        if feasible is None or feasible(trial):
            trial_r, trial_jac = evaluate(trial)
            trial_cost = float(trial_r @ trial_r)
        if trial_cost <= cost:
            x, r, cost = trial, trial_r, trial_cost
            damping = max(damping / 10.0, min_damping)
            steps += 1
            if trial_jac is not None:
                jac, taken_at = trial_jac, x
            elif float(np.max(np.abs(step))) < refresh_below and not current():
                jac, taken_at = _jacobian_at(x, r, None, jacobian), x
        elif not current():
            jac, taken_at = _jacobian_at(x, r, None, jacobian), x
        else:
            damping *= 10.0
            if damping > max_damping:
                break
    if not current():
        jac = _jacobian_at(x, r, None, jacobian)
    return Solution(x=x, residuals=r, jacobian=jac, cost=cost, iterations=iterations,
                    steps=steps, converged=done)


def _gauss_newton(x: X, evaluate: Evaluate[X], update: Callable[[X, np.ndarray], X],
                  converged: Callable[[np.ndarray, np.ndarray, X], bool], max_iterations: int,
                  singular: str, stop_when_singular: bool) -> Solution[X]:
    r, jac = evaluate(x)
    if jac is None:
        raise ValueError("Expected `evaluate` to give the Jacobian for Gauss–Newton.")
    done = False
    iterations = 0
    while iterations < max_iterations:
        normal = jac.T @ jac
        inverse = rank.inverse_information(normal)
        if inverse is None:
            if stop_when_singular:
                break
            raise FitError(singular)
        iterations += 1
        step = np.asarray(-(inverse @ (jac.T @ r)))
        small = converged(step, inverse, x)
        x = update(x, step)
        r, jac = evaluate(x)
        assert jac is not None
        if small:
            done = True
            break
    return Solution(x=x, residuals=r, jacobian=jac, cost=float(r @ r), iterations=iterations,
                    steps=iterations, converged=done)


def covariance(solution: Solution[X], dof: int) -> tuple[np.ndarray, float]:
    """Compute the covariance of the step coordinates.

    The Jacobian's inverse information scaled by the residual variance.

    Parameters
    ----------
    solution : Solution
        A least-squares end point whose Jacobian has full column rank.
    dof : int
        Degrees of freedom of the residual: observations less parameters.

    Returns
    -------
    covariance : numpy.ndarray, shape (n, n)
        ``σ²·(JᵀJ)⁻¹``, squared units of the step coordinates.
    variance : float
        ``σ² = ‖r‖²/dof``, squared units of the residuals.
    """
    variance = solution.cost / dof
    return variance * np.linalg.inv(solution.normal), variance


def leave_one_out(solution: Solution[X], rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Each observation's residual under the fit without it, to first order, and its leverage.

    An observation is ``rows`` consecutive residuals (a motion's three angles, say). Left out,
    the fit moves by one Gauss–Newton step from the full fit on the others' normal equations,
    exact to first order in the residuals.

    Parameters
    ----------
    solution : Solution
        The fit to all observations; ``m = K·rows`` residuals.
    rows : int
        Residuals per observation.

    Returns
    -------
    residuals : numpy.ndarray, shape (K, rows)
        Each observation's residuals under the fit without it, units of the residuals.
    leverage : numpy.ndarray, shape (K,)
        Trace of each observation's block of the hat matrix ``J (JᵀJ)⁻¹ Jᵀ``: how many of the
        n parameters its own residuals decide (they sum to n).
    """
    jac, res = solution.jacobian, solution.residuals
    count, n = len(res) // rows, jac.shape[1]
    normal = jac.T @ jac
    inverse = np.linalg.inv(normal)
    res_k = res.reshape(count, rows)
    jac_k = jac.reshape(count, rows, n)
    leverage = np.einsum("kan,nm,kam->k", jac_k, inverse, jac_k)
    gradient = jac.T @ res
    held_out = np.empty((count, rows))
    for i in range(count):
        reduced = normal - jac_k[i].T @ jac_k[i]
        step = -np.linalg.lstsq(reduced, gradient - jac_k[i].T @ res_k[i], rcond=None)[0]
        held_out[i] = res_k[i] + jac_k[i] @ step
    return held_out, leverage
