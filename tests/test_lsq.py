"""Tests of fieldcal.lsq, the damped least-squares solver every nonlinear fit uses."""

import numpy as np
import pytest

from fieldcal import lsq
from fieldcal.errors import FitError

T = np.linspace(0.0, 2.0, 25)
TRUE = np.array([2.0, -1.3])
NOISE = np.random.default_rng(4).normal(0.0, 0.01, len(T))


def _decay(x):
    """Residuals of a·exp(k·t) against noisy data, and their Jacobian."""
    model = x[0] * np.exp(x[1] * T)
    data = TRUE[0] * np.exp(TRUE[1] * T) + NOISE
    return model - data, np.column_stack([np.exp(x[1] * T), x[0] * T * np.exp(x[1] * T)])


def _small(step, _inverse, _x):
    return bool(np.max(np.abs(step)) < 1e-12)


def _add(x, step):
    return x + step


def test_levenberg_marquardt_and_gauss_newton_reach_the_same_minimum():
    damped = lsq.solve(np.array([1.0, -0.5]), _decay, _add, _small, max_iterations=100)
    plain = lsq.solve(np.array([1.9, -1.2]), _decay, _add, _small, max_iterations=100,
                      damping=None)
    assert damped.converged and plain.converged
    assert np.allclose(damped.x, plain.x, rtol=1e-10)
    assert np.allclose(damped.x, TRUE, atol=0.03)
    # At the minimum the gradient vanishes.
    assert np.max(np.abs(damped.jacobian.T @ damped.residuals)) < 1e-10
    assert damped.cost == pytest.approx(float(damped.residuals @ damped.residuals))


def test_a_finite_difference_jacobian_may_be_kept_over_steps():
    evaluate = lambda x: (_decay(x)[0], None)  # noqa: E731
    calls = []

    def jacobian(x, r):
        calls.append(x)
        return _decay(x)[1]

    kept = lsq.solve(np.array([1.0, -0.5]), evaluate, _add, _small, max_iterations=100,
                     jacobian=jacobian, is_current=lambda x, at: bool(np.allclose(x, at)),
                     refresh_below=1e-6)
    fresh = lsq.solve(np.array([1.0, -0.5]), _decay, _add, _small, max_iterations=100)
    assert kept.converged
    assert np.allclose(kept.x, fresh.x, rtol=1e-9)
    assert len(calls) < kept.steps + 1


def test_a_refit_may_start_from_the_jacobian_it_ended_with():
    evaluate = lambda x: (_decay(x)[0], None)  # noqa: E731
    calls = []

    def jacobian(x, r):
        calls.append(x)
        return _decay(x)[1]

    first = lsq.solve(np.array([1.0, -0.5]), evaluate, _add, _small, max_iterations=100,
                      jacobian=jacobian)
    taken = len(calls)
    # Rows reweighted (as a whitened refit does): the old Jacobian rescaled is the new one.
    weights = np.linspace(0.5, 2.0, len(T))
    weighted = lambda x: (weights * _decay(x)[0], None)  # noqa: E731
    refit = lsq.solve(first.x, weighted, _add, _small, max_iterations=100,
                      jacobian=lambda x, r: weights[:, None] * jacobian(x, r),
                      start_jacobian=weights[:, None] * first.jacobian)
    calls_before = len(calls)
    fresh = lsq.solve(first.x, weighted, _add, _small, max_iterations=100,
                      jacobian=lambda x, r: weights[:, None] * jacobian(x, r))
    assert refit.converged and np.allclose(refit.x, fresh.x, rtol=1e-12)
    # The same path, one Jacobian fewer: none asked for at the start.
    assert calls_before - taken == len(calls) - calls_before - 1
    with pytest.raises(ValueError, match="start_jacobian"):
        lsq.solve(first.x, _decay, _add, _small, max_iterations=10, damping=None,
                  start_jacobian=first.jacobian)


def test_an_infeasible_trial_counts_as_a_failed_step():
    solution = lsq.solve(np.array([1.0, -0.5]), _decay, _add, _small, max_iterations=200,
                         feasible=lambda x: bool(x[0] < 1.5))
    # The minimum (a ≈ 2) is out of bounds: the fit stays inside.
    free = lsq.solve(np.array([1.0, -0.5]), _decay, _add, _small, max_iterations=200)
    assert solution.x[0] < 1.5 and solution.cost > free.cost


def test_covariance_and_leave_one_out_of_a_linear_fit_are_exact():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(30, 3))
    y = a @ np.array([1.0, 2.0, 3.0]) + rng.normal(0, 0.1, 30)
    linear = lambda x: (a @ x - y, a)  # noqa: E731
    solution = lsq.solve(np.zeros(3), linear, _add, _small, max_iterations=10, damping=None)
    cov, variance = lsq.covariance(solution, 30 - 3)
    assert variance == pytest.approx(solution.cost / 27)
    assert np.allclose(cov, variance * np.linalg.inv(a.T @ a))
    held_out, leverage = lsq.leave_one_out(solution, 1)
    assert leverage.sum() == pytest.approx(3.0)
    for i in (0, 7, 29):
        keep = np.arange(30) != i
        refit = np.linalg.lstsq(a[keep], y[keep], rcond=None)[0]
        assert held_out[i, 0] == pytest.approx(a[i] @ refit - y[i], rel=1e-10)


def test_parameters_no_observation_moves_are_refused_or_stop_the_fit():
    flat = lambda x: (x[0] * np.ones(5) - 1.0, np.column_stack([np.ones(5), np.zeros(5)]))  # noqa: E731
    for damping in (1e-3, None):
        with pytest.raises(FitError, match="cannot determine"):
            lsq.solve(np.zeros(2), flat, _add, _small, max_iterations=10, damping=damping,
                      singular="the data cannot determine every parameter")
        stopped = lsq.solve(np.zeros(2), flat, _add, _small, max_iterations=10,
                            damping=damping, stop_when_singular=True)
        assert stopped.steps == 0 and not stopped.converged
