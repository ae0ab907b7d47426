"""Small statistics without scipy, and without numpy functions that import numpy.ma.

scipy costs ~0.4 s of start-up and np.median/np.quantile pull in numpy.ma (~10 ms) on first
use; ``fieldcal calibrate`` should feel instant, so its hot path uses these instead.
"""

from __future__ import annotations

import math

import numpy as np


def erfinv(y: float) -> float:
    """Invert the error function, by Newton's method on math.erf.

    Parameters
    ----------
    y : float
        A value of erf, |y| < 1.

    Returns
    -------
    float
        x with erf(x) = y, to about 1e-15.
    """
    x = 0.0
    for _ in range(60):
        err = math.erf(x) - y
        x -= err / (2.0 / math.sqrt(math.pi) * math.exp(-x * x))
        if abs(err) < 1e-15:
            break
    return x


def normal_quantile(p: float) -> float:
    """Return the upper p-quantile of the standard normal distribution.

    Parameters
    ----------
    p : float
        A probability in (0, 1).

    Returns
    -------
    float
        z with P(Z > z) = p for a standard normal Z.
    """
    return math.sqrt(2.0) * erfinv(1.0 - 2.0 * p)


def chi2_ratio_quantile(dof: float, p: float) -> float:
    """Return the upper p-quantile of χ²(dof)/dof (Wilson-Hilferty).

    Parameters
    ----------
    dof : float
        Degrees of freedom, > 0; the approximation is within ~1 % for dof ≥ 3.
    p : float
        A probability in (0, 1).

    Returns
    -------
    float
        q with P(χ²(dof)/dof > q) ≈ p.
    """
    z = normal_quantile(p)
    return (1.0 - 2.0 / (9.0 * dof) + z * math.sqrt(2.0 / (9.0 * dof))) ** 3


def median(values: np.ndarray, axis: int | None = None) -> np.ndarray:
    """Return the median along an axis, as np.median.

    Parameters
    ----------
    values : array_like
        Any shape.
    axis : int, optional
        The axis to reduce; all values when None.

    Returns
    -------
    ndarray or float
        ``values``' shape without ``axis`` (a numpy scalar when ``axis`` is None), in
        ``values``' units.

    Raises
    ------
    ValueError
        When there are no values along ``axis``.
    """
    x = np.asarray(values, dtype=float)
    if axis is None:
        x, axis = x.ravel(), 0
    n = x.shape[axis]
    if n == 0:
        raise ValueError("median of an empty array")
    half = n // 2
    part = np.partition(x, [half - 1, half] if n % 2 == 0 else [half], axis=axis)
    upper = np.take(part, half, axis=axis)
    middle: np.ndarray = upper if n % 2 else 0.5 * (upper + np.take(part, half - 1, axis=axis))
    return middle


def quantile(values: np.ndarray, q: float) -> float:
    """Return the q-quantile of all values, interpolated linearly as np.quantile's default.

    Parameters
    ----------
    values : array_like
        Any shape, at least one value; flattened.
    q : float
        The quantile, in [0, 1].

    Returns
    -------
    float
        In ``values``' units.
    """
    x = np.asarray(values, dtype=float).ravel()
    position = q * (len(x) - 1)
    low = int(math.floor(position))
    high = min(low + 1, len(x) - 1)
    part = np.partition(x, [low, high])
    return float(part[low] + (position - low) * (part[high] - part[low]))


def rms_and_max(values: np.ndarray | None) -> tuple[float, float] | None:
    """Return the RMS and the largest magnitude of the finite values.

    Parameters
    ----------
    values : array_like or None
        Any shape; NaN and infinite values are left out.

    Returns
    -------
    tuple of (float, float), or None
        (RMS, max |value|) in ``values``' units; None when ``values`` is None or has no
        finite value.
    """
    if values is None:
        return None
    finite = np.asarray(values, dtype=float)
    finite = finite[np.isfinite(finite)]
    if len(finite) == 0:
        return None
    return math.sqrt(float(np.mean(finite**2))), float(np.max(np.abs(finite)))
