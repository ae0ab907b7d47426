"""Rotations and the pose sets of a simulated recording (see :mod:`fieldcal.simulate`)."""

from __future__ import annotations

import itertools
import math

import numpy as np

#: Names accepted by :func:`pose_directions`.
POSE_SETS = ("faces-corners", "faces", "corners", "random", "cap", "edges")
#: How the orientations of a point set are spread over the sphere (see :class:`SimConfig`).
POINT_SPREADS = ("random", "path")

Z_AXIS = np.array([0.0, 0.0, 1.0])


# -- rotations ---------------------------------------------------------------------------
def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: the 3x3 matrix of a rotation vector (axis·angle, rad)."""
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.eye(3)
    kx, ky, kz = rotvec / angle
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.asarray(np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k))


def rotate(axis: np.ndarray, angle: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate each row of ``v`` (M, 3) by its ``angle`` (M,) rad about one unit ``axis``."""
    c = np.cos(angle)[:, None]
    s = np.sin(angle)[:, None]
    return np.asarray(v * c + np.cross(axis, v) * s + np.outer(v @ axis, axis) * (1.0 - c))


def rotvec_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the smallest rotation vector taking unit vector ``a`` onto unit vector ``b``."""
    cross = np.cross(a, b)
    sin = float(np.linalg.norm(cross))
    cos = float(a @ b)
    if sin > 1e-12:
        return cross * (math.atan2(sin, cos) / sin)
    if cos > 0:
        return np.zeros(3)
    # Antiparallel: every axis perpendicular to `a` is minimal; take one well conditioned.
    perpendicular = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
    return np.asarray(perpendicular * (math.pi / np.linalg.norm(perpendicular)))


def quaternion(rotvec: np.ndarray) -> np.ndarray:
    """Return the unit quaternion [w, x, y, z] of a rotation vector."""
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(angle / 2)], rotvec * (math.sin(angle / 2) / angle)])


def quaternion_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product, so that the matrix of ``p ⊗ q`` is ``R(p) @ R(q)``."""
    pw, pv = p[0], p[1:]
    qw, qv = q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion; stable up to and including half a turn."""
    if q[0] < 0:
        q = -q
    sin_half = float(np.linalg.norm(q[1:]))
    if sin_half < 1e-12:
        return np.asarray(2.0 * q[1:] / q[0])
    return q[1:] * (2.0 * math.atan2(sin_half, q[0]) / sin_half)


def minimum_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of the move done at normalised time ``tau`` in [0, 1], and its derivative.

    Zero velocity and acceleration at both ends, so the gyro and accelerometer see no steps.
    """
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    return s, ds


def unit(v: np.ndarray) -> np.ndarray:
    """Return ``v`` (..., 3) scaled to unit norm along its last axis."""
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


# -- pose sets -----------------------------------------------------------------------------
def _faces() -> np.ndarray:
    # ±x, ±y, ±z in this order, so that consecutive faces are 90° apart.
    return np.vstack([np.eye(3), -np.eye(3)])


def _corners() -> np.ndarray:
    return np.array(list(itertools.product((1.0, -1.0), repeat=3))) / math.sqrt(3.0)


def _edges() -> np.ndarray:
    rows = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        for si, sj in itertools.product((1.0, -1.0), repeat=2):
            row = np.zeros(3)
            row[i], row[j] = si, sj
            rows.append(row)
    return np.array(rows) / math.sqrt(2.0)


FIXED_SETS = {
    "faces": _faces,
    "corners": _corners,
    "faces-corners": lambda: np.vstack([_faces(), _corners()]),
    "edges": _edges,
}


def fixed_set_size(kind: str) -> int:
    """Return the number of poses of a fixed pose set (a key of FIXED_SETS)."""
    return len(FIXED_SETS[kind]())


def pose_directions(kind: str, n: int | None, rng: np.random.Generator, *,
                    cap_deg: float = 60.0, tilt_deg: float = 3.0) -> np.ndarray:
    """Return the unit 'up' directions of a pose set in the platform frame.

    'Up' is the direction of the specific force measured at rest, i.e. the world +z axis seen
    from the platform.

    Parameters
    ----------
    kind : str
        One of :data:`POSE_SETS`. ``"faces"``: ±x, ±y, ±z (6). ``"corners"``:
        (±1, ±1, ±1)/√3 (8). ``"faces-corners"``: both (14). ``"edges"``: the 12 permutations of
        (±1, ±1, 0)/√2. ``"random"``: ``n`` uniform on the sphere. ``"cap"``: ``n`` uniform on
        the spherical cap within ``cap_deg`` of +z.
    n : int or None
        Number of poses; required for ``"random"`` and ``"cap"``, otherwise None or the size of
        the set.
    rng : numpy.random.Generator
        Source of the tilts and the random directions.
    cap_deg : float, optional
        Half-angle of the ``"cap"`` set, degrees.
    tilt_deg : float, optional
        The fixed sets are tilted, each direction independently and uniformly over a disc of
        this radius in degrees, as a hand places a device; 0 gives the exact set.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Unit vectors, platform frame.
    """
    if kind in FIXED_SETS:
        nominal = FIXED_SETS[kind]()
        if n is not None and n != len(nominal):
            raise ValueError(f"Expected `n` to be None or {len(nominal)} for {kind!r}, got {n}.")
        # A random direction perpendicular to each pose, then a tilt uniform over the disc.
        sideways = rng.standard_normal(nominal.shape)
        sideways = unit(sideways - np.sum(sideways * nominal, axis=1, keepdims=True) * nominal)
        tilt = np.radians(tilt_deg) * np.sqrt(rng.uniform(size=(len(nominal), 1)))
        return np.asarray(np.cos(tilt) * nominal + np.sin(tilt) * sideways)
    if kind not in POSE_SETS:
        raise ValueError(f"Expected `kind` to be one of {POSE_SETS}, got {kind!r}.")
    if n is None or n < 1:
        raise ValueError(f"Expected a positive number of poses `n` for {kind!r}, got {n}.")
    if kind == "random":
        return unit(rng.standard_normal((n, 3)))
    # Uniform on a cap: cos(polar angle) is uniform (Archimedes' hat-box theorem).
    cos_polar = rng.uniform(math.cos(math.radians(cap_deg)), 1.0, size=n)
    sin_polar = np.sqrt(1.0 - cos_polar**2)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, size=n)
    return np.column_stack([sin_polar * np.cos(azimuth), sin_polar * np.sin(azimuth), cos_polar])


def point_directions(spread: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Return the unit 'up' of the ``n`` rows of a point set, platform frame, shape (n, 3).

    ``"random"``: independent and uniform on the sphere, as survey shots. ``"path"``: one slow
    continuous turn from pole to pole, as a hand rotates a device while a logger takes points:
    the spiral z = 1 − (2i + 1)/n, azimuth = √(nπ)·arccos z, whose turns are as far apart as
    its consecutive points, so the whole sphere is covered evenly; then a random rotation.
    """
    if spread == "random":
        return pose_directions("random", n, rng)
    z = 1.0 - (2.0 * np.arange(n) + 1.0) / n
    azimuth = math.sqrt(n * math.pi) * np.arccos(z)
    rho = np.sqrt(1.0 - z**2)
    spiral = np.column_stack([rho * np.cos(azimuth), rho * np.sin(azimuth), z])
    # A uniform random rotation: the matrix of a normalised 4-D Gaussian quaternion.
    turn = rotation_matrix(to_rotvec(unit(rng.standard_normal(4))))
    return np.asarray(spiral @ turn.T)
