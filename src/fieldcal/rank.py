"""Rank tests for the normal (information) matrices of the fits: is every parameter observed.

Whether LAPACK raises on a singular matrix depends on the build: ``np.linalg.inv`` of a matrix
that is singular in exact arithmetic usually meets a tiny non-zero pivot from rounding and
returns finite garbage (numpy 2.4 with OpenBLAS 0.3.31 gives a 1σ of about 1e4 for a six-pose
set fitted with nine parameters). So every observability decision here is a condition number
against a stated limit, never the exception.
"""

from __future__ import annotations

import math

import numpy as np

#: Largest condition number of an information matrix, in correlation form, that still counts
#: as full rank. Forming N = JᵀJ in float64 leaves each eigenvalue uncertain by about
#: p·eps·λmax (p parameters, eps = 2.2e-16), so an N that is singular in exact arithmetic
#: reads cond ≈ 1e14 to 1e17 depending on the BLAS (2.5e16 for six poses fitted with nine
#: parameters here), while every pose, row and sample set of the test suite that can be
#: fitted gives at most 4e4. 1e12 sits between, with a margin of 100 or more on either side.
MAX_INFORMATION_CONDITION = 1e12


def information_condition(normal: np.ndarray) -> float:
    """Condition number of a symmetric positive semi-definite matrix in correlation form.

    The form D^-1/2 N D^-1/2 (D the diagonal of N) has unit diagonal, so the units of the
    parameters (raw counts beside radians) do not enter.

    Parameters
    ----------
    normal : array_like, shape (p, p)
        The information matrix N = JᵀJ of p parameters, in their own units.

    Returns
    -------
    float
        The ratio of the largest to the smallest singular value of the correlation form;
        inf for a zero or non-finite diagonal entry (a parameter no observation moves) or an
        exactly singular form.
    """
    n = np.asarray(normal, dtype=float)
    diagonal = np.diag(n)
    if not (np.all(np.isfinite(n)) and np.all(diagonal > 0)):
        return math.inf
    scale = np.sqrt(diagonal)
    singular = np.linalg.svd(n / scale[:, None] / scale[None, :], compute_uv=False)
    return math.inf if singular[-1] == 0 else float(singular[0] / singular[-1])


def is_observable(normal: np.ndarray) -> bool:
    """Tell whether every parameter of an information matrix is observed.

    Parameters
    ----------
    normal : array_like, shape (p, p)
        The information matrix N = JᵀJ.

    Returns
    -------
    bool
        True when its condition number (:func:`information_condition`) is at most
        :data:`MAX_INFORMATION_CONDITION`.
    """
    return information_condition(normal) <= MAX_INFORMATION_CONDITION


def inverse_information(normal: np.ndarray) -> np.ndarray | None:
    """Invert an information matrix, unless some combination of parameters is not observed.

    The inverse is taken in correlation form and scaled back, which keeps its rounding to
    about cond·eps whatever the units of the parameters.

    Parameters
    ----------
    normal : array_like, shape (p, p)
        A symmetric positive semi-definite information matrix N.

    Returns
    -------
    ndarray, shape (p, p), or None
        N⁻¹ (the parameters' covariance for unit noise), in the parameters' units squared;
        None when :func:`is_observable` says N is not of full rank.
    """
    if not is_observable(normal):
        return None
    n = np.asarray(normal, dtype=float)
    scale = np.sqrt(np.diag(n))
    inverse = np.linalg.inv(n / scale[:, None] / scale[None, :])
    return np.asarray(inverse / scale[:, None] / scale[None, :])


def full_column_rank(a: np.ndarray) -> bool:
    """Tell whether the columns of a matrix are independent.

    Parameters
    ----------
    a : array_like, shape (m, p)
        A design matrix: m observations of p parameters.

    Returns
    -------
    bool
        True when ``a`` is finite, has m >= p, and its smallest singular value is above
        max(m, p)·eps times its largest (the tolerance of ``np.linalg.matrix_rank``).
    """
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[0] < a.shape[1] or not np.all(np.isfinite(a)):
        return False
    singular = np.linalg.svd(a, compute_uv=False)
    return bool(singular[-1] > singular[0] * max(a.shape) * np.finfo(float).eps)
