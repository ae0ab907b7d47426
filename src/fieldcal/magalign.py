"""Alignment of a magnetometer to the accelerometer's frame, from the constant dip angle.

A symmetric soft-iron matrix (:func:`fieldcal.mag.fit`) leaves a rotation free: the field's
calibrated direction is right up to a rotation of the whole sphere. Gravity fixes it: the
angle between the field and gravity (the dip) is the same in every orientation (METHODS §5).
:mod:`fieldcal.mag` gives these names too.

Pure numerics: arrays in, frozen dataclasses out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fieldcal import lsq
from fieldcal.errors import InputError, InsufficientDataError

#: Fewest gravity/field pairs: as many as the magnetometer fit's fewest samples.
MIN_PAIRS = 12


@dataclass(frozen=True, eq=False)
class Alignment:
    """Rotation R taking symmetric-fit magnetometer vectors into the accelerometer's frame.

    rotation : (3, 3), R; matrix : (3, 3), R·M (the full calibration matrix, when
    :func:`align` was given M, else R); dip_deg : mean dip angle asin(ĝ·R·m̂), positive when the
    field points along ``gravity`` (down); dip_scatter_deg : its std over pairs;
    rotation_sigma_deg : (3,), 1σ of R about the platform x, y, z axes; residuals_deg : (N,),
    each pair's dip minus the mean.
    """

    rotation: np.ndarray
    matrix: np.ndarray
    dip_deg: float
    dip_scatter_deg: float
    rotation_sigma_deg: np.ndarray
    residuals_deg: np.ndarray

    def __post_init__(self) -> None:
        """Make the arrays read-only."""
        for array in (self.rotation, self.matrix, self.rotation_sigma_deg, self.residuals_deg):
            array.flags.writeable = False


#: The rotation is refused when its 1σ exceeds this (degrees).
REFUSE_ROTATION_SIGMA_DEG = 5.0


def _exp(phi: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(phi))
    k = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if angle < 1e-12:
        return np.asarray(np.eye(3) + k)
    k /= angle
    return np.asarray(np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k)


def align(gravity: np.ndarray, field: np.ndarray, matrix: np.ndarray | None = None
          ) -> Alignment:
    """Find the rotation a symmetric soft-iron matrix leaves free, from the constant dip angle.

    Parameters
    ----------
    gravity : array_like, shape (N, 3)
        Gravity directions in the platform (calibrated accelerometer) frame, pointing down:
        minus the accelerometer's at-rest reading. Any norm.
    field : array_like, shape (N, 3)
        Calibrated magnetometer vectors from :func:`fit` at the same instants, any norm.
    matrix : array_like, shape (3, 3), optional
        The symmetric fit's M; ``Alignment.matrix`` is then R·M.

    Notes
    -----
    METHODS §5: the SVD null vector of rows [(ĝᵢ ⊗ m̂ᵢ)ᵀ, −1] gives [vec K; μ] (sign with
    det K > 0), R₀ = polar(K), then Gauss-Newton on rᵢ = ĝᵢᵀ·Exp(δφ)·R·m̂ᵢ − μ.

    Raises
    ------
    InputError
        Shapes differ or values are not finite or zero.
    InsufficientDataError
        Fewer than 12 pairs, or pairs that cannot fix the rotation (gravity directions alike).
    """
    g, mv = _unit_pairs(gravity, field)
    spread = float(np.degrees(np.arccos(np.clip(np.min(g @ np.mean(g, axis=0)
                                                       / np.linalg.norm(np.mean(g, axis=0))),
                                               -1, 1))))
    solution = _refine_rotation(g, mv, *_rotation_start(g, mv))
    rot, mu = solution.x
    rm = mv @ rot.T
    info = solution.normal
    sigma2 = float(np.sum(solution.residuals**2) / max(len(g) - 4, 1))
    eig = np.linalg.eigvalsh(info)
    if eig[0] <= 1e-9 * eig[-1]:
        sigma_deg = np.full(3, np.inf)
    else:
        sigma_deg = np.degrees(np.sqrt(sigma2 * np.diag(np.linalg.inv(info))[:3]))
    if not np.all(sigma_deg <= REFUSE_ROTATION_SIGMA_DEG):
        raise InsufficientDataError(
            f"The gravity/field pairs cannot fix the magnetometer's rotation (1σ "
            f"{np.max(sigma_deg):.3g}° > {REFUSE_ROTATION_SIGMA_DEG:g}°; gravity directions "
            f"within {spread:.0f}° of each other): hold the device in orientations tilted "
            "differently, upside down included.")
    dips = np.degrees(np.arcsin(np.clip(np.einsum("ni,ni->n", g, rm), -1, 1)))
    dip = float(np.degrees(np.arcsin(np.clip(mu, -1, 1))))
    full = rot if matrix is None else rot @ np.asarray(matrix, dtype=float)
    return Alignment(rotation=rot, matrix=full, dip_deg=dip,
                     dip_scatter_deg=float(np.std(dips)), rotation_sigma_deg=sigma_deg,
                     residuals_deg=dips - dip)


def _unit_pairs(gravity: np.ndarray, field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check the gravity and field directions (N, 3) and make them unit vectors."""
    g = np.asarray(gravity, dtype=float)
    mv = np.asarray(field, dtype=float)
    if g.shape != mv.shape or g.ndim != 2 or g.shape[1] != 3:
        raise InputError(f"Gravity and field must both have shape (N, 3), got {g.shape} and "
                         f"{mv.shape}.")
    gn, mn = np.linalg.norm(g, axis=1), np.linalg.norm(mv, axis=1)
    if not (np.all(np.isfinite(gn)) and np.all(np.isfinite(mn)) and np.all(gn > 0)
            and np.all(mn > 0)):
        raise InputError("Gravity and field vectors must be finite and non-zero.")
    if len(g) < MIN_PAIRS:
        raise InsufficientDataError(
            f"Aligning the magnetometer needs at least {MIN_PAIRS} gravity/field pairs, got "
            f"{len(g)}.")
    return g / gn[:, None], mv / mn[:, None]


def _rotation_start(g: np.ndarray, mv: np.ndarray) -> tuple[np.ndarray, float]:
    """R₀ and μ₀ with no guess: the SVD null vector of rows [(ĝᵢ ⊗ m̂ᵢ)ᵀ, −1], polar(K)."""
    rows = np.column_stack([np.einsum("ni,nj->nij", g, mv).reshape(-1, 9), -np.ones(len(g))])
    null = np.linalg.svd(rows, full_matrices=False)[2][-1]
    kmat = null[:9].reshape(3, 3)
    if np.linalg.det(kmat) < 0:
        kmat = -kmat
    u, _, vt = np.linalg.svd(kmat)
    rot = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    return rot, float(np.mean(np.einsum("ni,ij,nj->n", g, rot, mv)))


def _refine_rotation(g: np.ndarray, mv: np.ndarray, rot: np.ndarray, mu: float
                     ) -> lsq.Solution[tuple[np.ndarray, float]]:
    """Gauss-Newton on rᵢ = ĝᵢᵀ·Exp(δφ)·R·m̂ᵢ − μ over (δφ, δμ)."""

    def evaluate(x: tuple[np.ndarray, float]) -> tuple[np.ndarray, np.ndarray]:
        rm = mv @ x[0].T
        res = np.einsum("ni,ni->n", g, rm) - x[1]
        return res, np.column_stack([np.cross(rm, g), -np.ones(len(g))])

    def moved(x: tuple[np.ndarray, float], step: np.ndarray) -> tuple[np.ndarray, float]:
        return _exp(step[:3]) @ x[0], x[1] + step[3]

    # Pairs that cannot fix the rotation stop the iteration: refused by the caller, by the same
    # information.
    return lsq.solve((rot, mu), evaluate, moved,
                     lambda step, _, __: bool(np.max(np.abs(step)) < 1e-13), max_iterations=20,
                     damping=None, stop_when_singular=True)
