"""Rotation algebra for the gyro fits: quaternions, rotation matrices and the integration.

Integration (:func:`integrate`): each sample step uses the rotation vector of a rate that is
linear between samples, ``θ = ½(ω_i + ω_{i+1})·Δt + (1/12)·(ω_i × ω_{i+1})·Δt²`` (trapezoid plus
the two-sample coning term of the Bortz equation), mapped exactly by the exponential map and
composed as quaternions (one implementation, component by component, for a single stretch
as for a batch of motions). The local error is O(Δt³) (the trapezoid's ``ω̈·Δt³/12``), the global
one O(Δt²): second order. Composition is a pairwise tree of quaternion products, so a batch of
motions is integrated in log₂(N) vectorised steps.
"""

from __future__ import annotations

import numpy as np

from fieldcal.errors import InputError

# -- quaternions [w, x, y, z], component by component (contiguous arrays of one shape) ------
#: Largest step angle (rad) for the series of exp (its first omitted terms are below 1e-13).
_SERIES_ANGLE = 0.2


def _qexp_parts(tx: np.ndarray, ty: np.ndarray, tz: np.ndarray, *,
                series: bool = True) -> tuple[np.ndarray, ...]:
    """Map rotation vectors (tx, ty, tz), rad, to unit quaternions (w, x, y, z).

    Component by component (contiguous arrays of any one shape).

    With ``series``, a power series when every angle is within :data:`_SERIES_ANGLE`: the
    integration's many small steps, where sin, cos and sqrt cost. Without it, the
    trigonometric form: the few rotations of a fit's steps, whose finite differences the
    fitted results were computed with.
    """
    a2 = tx * tx + ty * ty + tz * tz
    if series and float(a2.max(initial=0.0)) <= _SERIES_ANGLE**2:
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
    """Multiply quaternions in time order along the last axis: unit quaternions (..., 4).

    The components (w, x, y, z) are each (..., L).
    """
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
    return np.asarray(out / np.linalg.norm(out, axis=-1, keepdims=True))


def _qexp(theta: np.ndarray) -> np.ndarray:
    """Map rotation vectors (..., 3), rad, to unit quaternions (..., 4).

    :func:`_qexp_parts` in its trigonometric form.
    """
    return np.stack(_qexp_parts(theta[..., 0], theta[..., 1], theta[..., 2], series=False),
                    axis=-1)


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
    """Integrate a stretch of gyro samples into a rotation (second order, module docstring).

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
    theta = (linear + coning / 12.0).T
    return _qmatrix(_compose_parts(_qexp_parts(theta[0], theta[1], theta[2], series=False)))


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v / np.linalg.norm(v, axis=-1, keepdims=True))


def _skew(v: np.ndarray) -> np.ndarray:
    x, y, z = np.moveaxis(v, -1, 0)
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def _polar(k: np.ndarray) -> np.ndarray:
    """Return the rotation nearest to ``k`` (Frobenius), det = +1."""
    u, _, vt = np.linalg.svd(k)
    return np.asarray(u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt)
