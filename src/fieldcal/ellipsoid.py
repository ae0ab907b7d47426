"""Ellipsoid-specific least squares (Li & Griffiths 2004) and its reading as a triad model.

The quadric is ``xᵀ A x + 2 pᵀ x + h = 0``. The fit is done on points centred on their mean and
scaled by their RMS radius; the Li-Griffiths constraint uses only rotation invariants of A, so
this normalisation changes the conditioning, not the answer (docs/method.md, step 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from fieldcal import rank
from fieldcal.errors import FitError

#: Smallest number of points for the 10-coefficient quadric with redundancy.
MIN_POINTS = 10


class Quadric(NamedTuple):
    """``xᵀ A x + 2 pᵀ x + h = 0``; A shape (3, 3) symmetric, p shape (3,), h a float.

    The overall scale and sign are arbitrary.
    """

    a: np.ndarray
    p: np.ndarray
    h: float

    @property
    def centre(self) -> np.ndarray:
        """g₀ = −A⁻¹p, shape (3,), units of the points."""
        return -np.linalg.solve(self.a, self.p)

    @property
    def shape(self) -> np.ndarray:
        """F = A/k with k = pᵀA⁻¹p − h, so that (x − g₀)ᵀ F (x − g₀) = 1 (docs/method.md)."""
        k = self.p @ np.linalg.solve(self.a, self.p) - self.h
        return self.a / k

    def is_ellipsoid(self) -> bool:
        """Tell whether the normalised shape matrix is positive definite.

        A must be definite first, by a rank test (no eigenvalue within rounding of zero):
        a singular A is a cylinder or a paraboloid, whose centre and shape do not exist.
        """
        a = np.asarray(self.a, dtype=float)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(self.p))
                and np.isfinite(self.h)):
            return False
        eig = np.linalg.eigvalsh(a)
        limit = 3 * np.finfo(float).eps * float(np.max(np.abs(eig)))
        if not (np.all(eig > limit) or np.all(eig < -limit)):
            return False
        shape = self.shape
        return bool(np.all(np.isfinite(shape)) and np.all(np.linalg.eigvalsh(shape) > 0))


def _constraint(k: float) -> np.ndarray:
    """C₁(k) with v₁ᵀC₁v₁ = kJ − I² for v₁ = [a, b, c, f, g, h] (docs/method.md, step 2)."""
    t = k / 2.0 - 1.0
    c1 = np.zeros((6, 6))
    c1[:3, :3] = t
    np.fill_diagonal(c1[:3, :3], -1.0)
    c1[3:, 3:] = -k * np.eye(3)
    return c1


def _best_v1(m_red: np.ndarray, c1: np.ndarray) -> np.ndarray:
    """Minimise v₁ᵀ M_red v₁ subject to v₁ᵀ C₁ v₁ = 1: the unique positive-μ eigenvector."""
    mu = None
    # Cholesky only for an M_red that is positive definite by the rank test (its smallest
    # eigenvalue above rounding of its largest), not for whichever one LAPACK happens to take.
    eig = np.linalg.eigvalsh(m_red)
    if eig[0] > len(eig) * np.finfo(float).eps * eig[-1]:
        lower_inv = np.linalg.inv(np.linalg.cholesky(m_red))
        mu, w = np.linalg.eigh(lower_inv @ c1 @ lower_inv.T)
    if mu is not None and mu[-1] > 0:
        v1 = lower_inv.T @ w[:, -1]
    else:
        # Noise-free points make M_red singular: solve C₁⁻¹ M_red v = λ v instead.
        lam, vecs = np.linalg.eig(np.linalg.solve(c1, m_red))
        vecs = np.real(vecs)
        feasible = np.einsum("ij,ik,kj->j", vecs, c1, vecs) > 0
        if not np.any(feasible):
            raise FitError("No ellipsoid fits these points (the constraint has no solution).")
        index = np.flatnonzero(feasible)[np.argmin(np.abs(np.real(lam[feasible])))]
        v1 = vecs[:, index]
    return np.asarray(v1 / np.sqrt(v1 @ c1 @ v1))


class _Reduced(NamedTuple):
    """The reduced problem of a Li-Griffiths fit, which does not depend on k.

    ``m_red`` (6, 6) is the quadratic coefficients' normal matrix with the linear ones
    eliminated; ``linear`` gives the four linear coefficients that go with six quadratic ones.
    """

    m_red: np.ndarray
    linear: Callable[[np.ndarray], np.ndarray]


def _reduced(points: np.ndarray) -> _Reduced:
    x, y, z = points.T
    d1 = np.column_stack([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y])
    d2 = np.column_stack([2 * x, 2 * y, 2 * z, np.ones_like(x)])
    # Points on a plane or a line leave [x, y, z, 1] rank-deficient: no quadric is determined.
    if not rank.full_column_rank(d2):
        raise FitError("The points lie on a plane or a line: no ellipsoid goes through them.")
    q, r = np.linalg.qr(d2)
    # M_red = S11 − S12 S22⁻¹ S21 without inverting S22: project D1 off the span of D2.
    z_res = d1 - q @ (q.T @ d1)
    return _Reduced(z_res.T @ z_res, lambda v1: -np.linalg.solve(r, q.T @ (d1 @ v1)))


def _quadric(reduced: _Reduced, k: float) -> Quadric:
    v1 = _best_v1(reduced.m_red, _constraint(k))
    v2 = reduced.linear(v1)
    a, b, c, f, g, h = v1
    return Quadric(a=np.array([[a, h, g], [h, b, f], [g, f, c]]), p=v2[:3], h=float(v2[3]))


def _axis_ratio(quadric: Quadric) -> float:
    eig = np.linalg.eigvalsh(quadric.shape)
    return float(np.sqrt(eig[-1] / eig[0]))


def fit(points: np.ndarray) -> Quadric:
    """Fit an ellipsoid to points by Li & Griffiths' ellipsoid-specific least squares.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points on (or near) an ellipsoid, any unit, N ≥ 10.

    Returns
    -------
    Quadric
        In the units of ``points``.

    Notes
    -----
    k = 4 guarantees an ellipsoid but biases fits whose shortest radius is under half the
    longest (docs/method.md); when the k = 4 fit is that elongated, k is raised by bisection to the
    largest value that still gives an ellipsoid.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"Expected `points` to have shape (N, 3), got {points.shape}.")
    if len(points) < MIN_POINTS:
        raise FitError(f"An ellipsoid needs at least {MIN_POINTS} points, got {len(points)}.")
    centre = points.mean(axis=0)
    radius = np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1)))
    if not np.isfinite(radius) or radius == 0:
        raise FitError("All points coincide: no ellipsoid can be fitted.")
    return _denormalise(_lg(_reduced((points - centre) / radius))[0], centre, radius)


def _lg(reduced: _Reduced) -> tuple[Quadric, float]:
    """Fit the Li-Griffiths ellipsoid of a reduced problem; return it and the k it settled on."""
    quadric = _quadric(reduced, 4.0)
    if not quadric.is_ellipsoid():
        raise FitError("The fitted quadric is not an ellipsoid.")
    k = 4.0
    if _axis_ratio(quadric) > 1.8:
        quadric = _search_k(reduced, quadric)
        a = quadric.a
        trace, second = np.trace(a), 0.5 * (np.trace(a) ** 2 - np.trace(a @ a))
        # v₁ᵀC₁(k)v₁ = kJ − I² = 1 fixes the k the search ended on.
        k = float((1.0 + trace**2) / second) if second > 0 else k
    return quadric, k


def _search_k(reduced: _Reduced, best: Quadric) -> Quadric:
    """Largest k (≥ 4) whose Li-Griffiths solution is still an ellipsoid (bisection)."""
    low, high = 4.0, 8.0
    while high < 1e6:
        trial = _quadric(reduced, high)
        if not trial.is_ellipsoid():
            break
        best, low, high = trial, high, high * 2
    else:
        return best
    for _ in range(30):
        middle = 0.5 * (low + high)
        trial = _quadric(reduced, middle)
        if trial.is_ellipsoid():
            best, low = trial, middle
        else:
            high = middle
    return best


def _denormalise(quadric: Quadric, centre: np.ndarray, radius: float) -> Quadric:
    """Quadric in u = (x − c)/s  →  quadric in x."""
    a = quadric.a / radius**2
    p = quadric.p / radius - a @ centre
    h = centre @ quadric.a @ centre / radius**2 - 2 * quadric.p @ centre / radius + quadric.h
    return Quadric(a=a, p=p, h=float(h))


def structured_factor(shape: np.ndarray) -> np.ndarray:
    """E with EᵀE = F and the zero pattern [[*,0,*],[*,*,*],[0,0,*]], positive diagonal.

    The pattern is P·U·P with U upper triangular and P the x↔y swap, so P·F·P = RᵀR (upper
    Cholesky) and E = P·R·P (docs/method.md, step 2). Unique once the diagonal is positive.

    Parameters
    ----------
    shape : numpy.ndarray, shape (3, 3)
        F, symmetric positive definite.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        E.
    """
    swap = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    eig = np.linalg.eigvalsh(shape)
    if not eig[0] > 3 * np.finfo(float).eps * abs(eig[-1]):
        raise FitError("The fitted shape matrix is not positive definite.")
    upper = np.linalg.cholesky(swap @ shape @ swap).T
    return np.asarray(swap @ upper @ swap)


def fit_with_k(points: np.ndarray | Moments) -> tuple[Quadric, float]:
    """Fit as :func:`fit` does, also returning the constraint parameter k it settled on.

    Parameters
    ----------
    points : array_like, shape (N, 3), or Moments
        Points near an ellipsoid, any unit, N ≥ :data:`MIN_POINTS`, or their moments: the
        same fit from the 10×10 normal matrix, which a subset's fit (a cross-validation fold)
        gets by summing its parts'.

    Returns
    -------
    quadric : Quadric
        The fit.
    k : float
        The Li-Griffiths constraint parameter: 4 unless the ellipsoid is elongated.
    """
    if not isinstance(points, Moments):
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < MIN_POINTS:
            return fit(points), 4.0  # fit raises the right error for these
        points = moments(points)
    gram, centre, radius = _own_frame(points)
    quadric, k = _lg(_reduced_from_gram(gram))
    return _denormalise(quadric, centre, radius), k


# Exponents (x, y, z) of the monomials of the design row d, and their factors.
_EXPONENTS = np.array([[2, 0, 0], [0, 2, 0], [0, 0, 2], [0, 1, 1], [1, 0, 1], [1, 1, 0],
                       [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]])
_FACTORS = np.array([1.0, 1, 1, 2, 2, 2, 2, 2, 2, 1])
# θᵀWθ = ‖A‖²_F + ‖p‖² + h²: invariant under rotations of the (centred, scaled) points.
_ROTATION_INVARIANT_NORM = np.array([1.0, 1, 1, 2, 2, 2, 1, 1, 1, 1])
#: The axes (i, j) of the six quadratic monomials, in the design row's order.
_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


class Moments(NamedTuple):
    """Every moment up to degree 4 of a set of points: what the fits here need of them.

    ``gram`` (10, 10) is Σ m(y) m(y)ᵀ over the points, with m(y) = [y₁², y₂², y₃², y₂y₃, y₁y₃,
    y₁y₂, y₁, y₂, y₃, 1] the monomials of y = (x − ``origin``)/``scale`` (``gram[9, 9]`` is the
    count). The moments of a union of point sets in one frame are the sum of theirs, so a fit
    to most of a large set costs a 10×10 sum, not a pass over its points. Made by
    :func:`moments`, or from :func:`monomials` for parts of one set.
    """

    gram: np.ndarray
    origin: np.ndarray  #: (3,), units of the points
    scale: float  #: units of the points


def frame(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Give the points' mean and RMS distance from it: the frame the fits normalise to.

    Parameters
    ----------
    points : numpy.ndarray, shape (N, 3)
        Points, any unit.

    Returns
    -------
    centre : numpy.ndarray, shape (3,)
        Their mean, units of the points.
    radius : float
        Their RMS distance from it, units of the points.

    Raises
    ------
    FitError
        All points coincide.
    """
    centre = points.mean(axis=0)
    radius = float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))))
    if not np.isfinite(radius) or radius == 0:
        raise FitError("All points coincide: no ellipsoid can be fitted.")
    return centre, radius


def monomials(points: np.ndarray, origin: np.ndarray, scale: float) -> np.ndarray:
    """Compute the monomials m(y) of :class:`Moments` of each point, one point a column.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points, any unit.
    origin : array_like, shape (3,)
        The frame's origin, units of the points.
    scale : float
        The frame's unit length, units of the points.

    Returns
    -------
    numpy.ndarray, shape (10, N)
        Columns m(y) for y = (x − origin)/scale; ``c @ c.T`` is their :attr:`Moments.gram`.
    """
    y = ((np.asarray(points, dtype=float) - origin) / scale).T
    rows = np.empty((10, y.shape[1]))
    for k, (i, j) in enumerate(_PAIRS):
        np.multiply(y[i], y[j], out=rows[k])
    rows[6:9] = y
    rows[9] = 1.0
    return rows


def moments(points: np.ndarray) -> Moments:
    """Sum the moments of points in their own frame: about their mean, per their RMS radius.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Points, any unit.

    Returns
    -------
    Moments

    Raises
    ------
    FitError
        All points coincide.
    """
    points = np.asarray(points, dtype=float)
    centre, radius = frame(points)
    columns = monomials(points, centre, radius)
    return Moments(columns @ columns.T, centre, radius)


def _own_frame(moments_: Moments) -> tuple[np.ndarray, np.ndarray, float]:
    """Move the Gram matrix to the points' own frame; return it, that centre and radius.

    A fit to a subset normalises to the subset, as a fit to its points would: the
    Li-Griffiths fit does not depend on the frame, the adjusted least squares' constraint
    does. Monomials of y' = (y − d)/ρ are a linear map T of those of y, so the Gram matrix
    becomes T·G·Tᵀ.
    """
    gram = moments_.gram
    count = gram[9, 9]
    if count < MIN_POINTS:
        raise FitError(f"An ellipsoid needs at least {MIN_POINTS} points, got {count:.0f}.")
    d = gram[6:9, 9] / count
    rho = math.sqrt(max((gram[0, 9] + gram[1, 9] + gram[2, 9]) / count - float(d @ d), 0.0))
    if not rho > 0 or not math.isfinite(rho):
        raise FitError("All points coincide: no ellipsoid can be fitted.")
    t = np.zeros((10, 10))
    for k, (i, j) in enumerate(_PAIRS):  # y'ᵢy'ⱼ = (yᵢyⱼ − dⱼyᵢ − dᵢyⱼ + dᵢdⱼ)/ρ²
        t[k, k] = 1.0
        t[k, 6 + i] -= d[j]
        t[k, 6 + j] -= d[i]
        t[k, 9] = d[i] * d[j]
    t[:6] /= rho**2
    t[6:9, 6:9] = np.eye(3) / rho
    t[6:9, 9] = -d / rho
    t[9, 9] = 1.0
    return t @ gram @ t.T, moments_.origin + moments_.scale * d, moments_.scale * rho


def _reduced_from_gram(gram: np.ndarray) -> _Reduced:
    """:func:`_reduced` from the normalised points' Gram matrix, S22 eliminated by its inverse.

    Normalised points keep S22 (the linear monomials' normal matrix) well conditioned.
    """
    s = gram * _FACTORS[:, None] * _FACTORS[None, :]
    inverse = rank.inverse_information(s[6:, 6:])
    if inverse is None:
        raise FitError("The points lie on a plane or a line: no ellipsoid goes through them.")
    back = inverse @ s[6:, :6]  # (4, 6): the linear coefficients that go with v₁ are −back·v₁
    reduced = s[:6, :6] - s[:6, 6:] @ back
    return _Reduced(0.5 * (reduced + reduced.T), lambda v1: -(back @ v1))


def _moment_index() -> tuple[np.ndarray, ...]:
    """For every exponent triple of degree ≤ 4, one entry (p, q) of the Gram matrix holding it."""
    found: dict[tuple[int, int, int], tuple[int, int]] = {}
    for p in range(10):
        for q in range(10):
            a, b, c = (int(e) for e in _EXPONENTS[p] + _EXPONENTS[q])
            found.setdefault((a, b, c), (p, q))
    return tuple(np.array(column) for column in zip(*((*e, *pq) for e, pq in found.items()),
                                                    strict=True))


_MOMENT_INDEX = _moment_index()
#: Exponents of the product of the design row's monomials j and k, (10, 10) per axis.
_PRODUCT_EXPONENTS = tuple((_EXPONENTS[:, None, :] + _EXPONENTS[None, :, :])[..., axis]
                           for axis in range(3))


def _power_means(gram: np.ndarray) -> np.ndarray:
    """Mean of y₁ᵃy₂ᵇy₃ᶜ at [a, b, c] for a + b + c ≤ 4 (0 above), shape (5, 5, 5)."""
    a, b, c, p, q = _MOMENT_INDEX
    means = np.zeros((5, 5, 5))
    means[a, b, c] = gram[p, q] / gram[9, 9]
    return means


def _als_theta(means: np.ndarray, s2: float) -> tuple[float, np.ndarray]:
    """Smallest eigenvalue and eigenvector θ of the ALS moment matrix for noise variance s2.

    ``means`` are the points' power means (:func:`_power_means`).
    """
    # Row n holds tₙ's coefficients (n = 0…4): E tₙ(x₀ + e) = x₀ⁿ for e ~ N(0, s2), so the
    # mean of Π tₑ(u_d) is a combination of the power means.
    t = np.array([[1.0, 0, 0, 0, 0], [0, 1, 0, 0, 0], [-s2, 0, 1, 0, 0], [0, -3 * s2, 0, 1, 0],
                  [3 * s2**2, 0, -6 * s2, 0, 1]])
    corrected = np.einsum("ck,abk->abc", t, np.einsum("bj,ajk->abk", t,
                                                      np.einsum("ai,ijk->ajk", t, means)))
    psi = _FACTORS[:, None] * _FACTORS[None, :] * corrected[_PRODUCT_EXPONENTS]
    w = 1.0 / np.sqrt(_ROTATION_INVARIANT_NORM)
    lam, vecs = np.linalg.eigh(w[:, None] * psi * w[None, :])
    return float(lam[0]), w * vecs[:, 0]


def _as_moments(points: np.ndarray | Moments) -> Moments:
    if isinstance(points, Moments):
        return points
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"Expected `points` to have shape (N, 3), got {points.shape}.")
    if len(points) < MIN_POINTS:
        raise FitError(f"An ellipsoid needs at least {MIN_POINTS} points, got {len(points)}.")
    return moments(points)


def als_noise(points: np.ndarray | Moments, upper: float) -> float:
    """Noise σ per axis at which the ALS moment matrix turns singular (Kukush et al. 2004).

    The noise-free moment matrix of points on an ellipsoid is singular, and the ALS correction
    for the true σ makes the noisy one singular in the limit: its smallest eigenvalue, which
    falls as the assumed σ grows, crosses zero there. Bisection on [0, ``upper``] (units of the
    points); returns ``upper`` when it does not cross below it.

    Parameters
    ----------
    points : array_like, shape (N, 3), or Moments
        Noisy points near an ellipsoid, any unit, or their moments.
    upper : float
        Largest σ searched, units of the points.

    Returns
    -------
    float
        σ per axis, units of the points.
    """
    gram, _, radius = _own_frame(_as_moments(points))
    means = _power_means(gram)
    low, high = 0.0, upper / radius
    if _als_theta(means, high**2)[0] > 0:
        return upper
    for _ in range(24):  # 6e−8 of the upper bound: far below the estimate's own scatter
        middle = 0.5 * (low + high)
        if _als_theta(means, middle**2)[0] > 0:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high) * radius


def fit_als(points: np.ndarray | Moments, sigma: float) -> Quadric:
    """Fit by adjusted least squares (Markovsky, Kukush & Van Huffel 2004): consistent in σ.

    Every product of monomials in the moment matrix DᵀD/N is replaced by its unbiased estimate
    under isotropic Gaussian noise of standard deviation ``sigma`` per axis (xⁿ → the Hermite-like
    tₙ(x) with E tₙ(x₀ + e) = x₀ⁿ), so the bias of order (σ/radius)² that LG and every plain
    algebraic fit carry vanishes as N grows (docs: METHODS §3, bias regime).

    Parameters
    ----------
    points : array_like, shape (N, 3), or Moments
        Points near an ellipsoid, any unit, or their moments.
    sigma : float
        Noise standard deviation per axis, in the units of ``points``.

    Returns
    -------
    Quadric
        In the units of ``points``.

    Raises
    ------
    FitError
        When the solution is not an ellipsoid (too few points or ``sigma`` far too large).
    """
    gram, centre, radius = _own_frame(_as_moments(points))
    theta = _als_theta(_power_means(gram), (sigma / radius) ** 2)[1]
    a, b, c, f, g, h, p, q, r, h0 = theta
    quadric = Quadric(a=np.array([[a, h, g], [h, b, f], [g, f, c]]), p=np.array([p, q, r]),
                      h=float(h0))
    if not quadric.is_ellipsoid():
        raise FitError("The bias-corrected fit is not an ellipsoid.")
    return _denormalise(quadric, centre, radius)
