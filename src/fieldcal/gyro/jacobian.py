"""The motions as padded arrays: their steps, rotations and residuals, formed once and reused.

A fit evaluates the motions' residuals many times at new parameters. What does not change
between evaluations — the raw gyro samples, the specific forces, the time steps, the 'up'
directions — is checked and laid out once, component by component, as contiguous
(3, K, L + 1) arrays of K motions padded to one length; each evaluation then forms the
corrected rates, the steps (:func:`fieldcal.gyro.rotation._steps`' linear and coning parts)
and the rotations with whole-array operations. A padded step has Δt = 0: its linear and
coning parts are exactly zero, so it integrates to the identity and moves nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from fieldcal.errors import InputError
from fieldcal.gyro.rotation import (
    _SERIES_ANGLE,
    _check_samples,
    _cofactor,
    _compose_parts,
    _qexp_parts,
    _qmatrix,
    _qmul_parts,
    _skew,
)


class _Stretch(Protocol):
    """What is read of a motion (:class:`fieldcal.gyro.motions.Motion`, which imports this)."""

    @property
    def t_s(self) -> np.ndarray: ...
    @property
    def gyro_raw(self) -> np.ndarray: ...
    @property
    def up_before(self) -> np.ndarray: ...
    @property
    def up_after(self) -> np.ndarray: ...
    @property
    def accel_up(self) -> np.ndarray | None: ...


#: Integration steps per group of motions integrated at once (bounds the work arrays).
_GROUP_STEPS = 1 << 16


def _check_up(value: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    norm = float(np.linalg.norm(v)) if v.shape == (3,) else 0.0
    if not (math.isfinite(norm) and norm > 0):
        raise InputError(f"Expected `{name}` to be a non-zero finite 3-vector, got {value!r}.")
    return v / norm


@dataclass(frozen=True, eq=False)
class _Batch:
    """Motions' steps padded to one length L with null steps (identity rotations).

    Component by component: (3, K, L) contiguous arrays, what the integration reads.
    """

    linear_parts: np.ndarray  # (3, K, L) raw·s
    coning_parts: np.ndarray  # (3, K, L) raw²·s²
    up_before: np.ndarray  # (K, 3)
    up_after: np.ndarray   # (K, 3)

    @property
    def raw_rotation(self) -> np.ndarray:
        """Σ of the linear parts per motion, (K, 3): the integrated raw rate, raw·s."""
        return np.asarray(self.linear_parts.sum(axis=2).T)


@dataclass(frozen=True, eq=False)
class _Padded:
    """Motions' samples padded to one length L + 1, component by component, checked once.

    Attributes
    ----------
    raw : numpy.ndarray, shape (3, K, L + 1)
        Raw gyro readings, raw units, sensor frame; zero in the padding.
    force : numpy.ndarray, shape (K, L + 1, 3), or None
        Calibrated specific force at each sample, m/s², platform frame (``Motion.accel_up``);
        zero in the padding; None when not asked for. Sample by sample, not component by
        component: ``H·f`` is then one (N, 3) @ (3, 3) product, the one a single motion's
        samples get, so the corrected rates are those of each motion corrected alone.
    dt : numpy.ndarray, shape (K, L)
        Time steps, s; zero in the padding (null steps).
    up_before, up_after : numpy.ndarray, shape (K, 3)
        Unit 'up' before and after each motion, platform frame.
    """

    raw: np.ndarray
    force: np.ndarray | None
    dt: np.ndarray
    up_before: np.ndarray
    up_after: np.ndarray


def _padded(motions: Sequence[_Stretch], *, force: bool = False) -> _Padded:
    """Check the motions' samples once and lay them out as :class:`_Padded` arrays.

    Parameters
    ----------
    motions : sequence of Motion
        With ``accel_up`` when ``force``.
    force : bool
        Keep the specific forces (``accel_up``) too.

    Returns
    -------
    _Padded

    Raises
    ------
    InputError
        Shapes, non-finite values or time stamps that go back (the first bad motion's).
    """
    length = max((len(m.t_s) - 1 for m in motions), default=1)
    k = len(motions)
    raw = np.zeros((3, k, length + 1))
    forces = np.zeros((k, length + 1, 3)) if force else None
    dt = np.zeros((k, length))
    for i, m in enumerate(motions):
        t, gyro = _check_samples(m.t_s, m.gyro_raw, "gyro readings")
        raw[:, i, :len(t)] = gyro.T
        dt[i, :len(t) - 1] = np.diff(t)
        if forces is not None:
            if m.accel_up is None:
                raise InputError("Expected the calibrated specific force `accel_up` during "
                                 "every motion.")
            forces[i, :len(t)] = _check_samples(t, m.accel_up, "specific forces")[1]
    up_before = np.array([_check_up(m.up_before, "up_before") for m in motions]).reshape(-1, 3)
    up_after = np.array([_check_up(m.up_after, "up_after") for m in motions]).reshape(-1, 3)
    return _Padded(raw=raw, force=forces, dt=dt, up_before=up_before, up_after=up_after)


def _corrected(padded: _Padded, bias_raw: np.ndarray, h: np.ndarray | None) -> np.ndarray:
    """Rates ``raw − b − H·f`` (3, K, L + 1), raw units (``H`` None: ``raw − b``)."""
    rate = padded.raw.copy()
    if h is not None and padded.force is not None:
        rate -= np.moveaxis(padded.force @ h.T, -1, 0)
    for c in range(3):
        rate[c] -= bias_raw[c]
    return rate


def _batch_of(padded: _Padded, rate: np.ndarray) -> _Batch:
    """Form the steps of corrected rates (3, K, L + 1) as :func:`fieldcal.gyro.rotation._steps`.

    Linear part ½(r_i + r_{i+1})·Δt and coning part (r_i × r_{i+1})·Δt², component by
    component; zero on the padding's null steps.
    """
    dt = padded.dt
    first, second = rate[:, :, :-1], rate[:, :, 1:]
    linear = 0.5 * (first + second) * dt
    dt2 = dt**2
    coning = np.empty_like(linear)
    for c in range(3):
        a, b = (c + 1) % 3, (c + 2) % 3
        coning[c] = (first[a] * second[b] - first[b] * second[a]) * dt2
    return _Batch(linear_parts=linear, coning_parts=coning, up_before=padded.up_before,
                  up_after=padded.up_after)


def _rotations(batch: _Batch, matrices: np.ndarray) -> np.ndarray:
    """Integrated rotations (B, K, 3, 3) of every motion for each of B matrices M (B, 3, 3).

    One matrix at a time, a few motions at a time: the work arrays stay under
    ``_GROUP_STEPS`` steps, however long the log.
    """
    cofactor = _cofactor(matrices) / 12.0
    k, length = batch.linear_parts.shape[1:]
    # Groups of equal size: no group of one motion left over.
    groups = max(1, math.ceil(k * length / _GROUP_STEPS))
    group = max(1, math.ceil(k / groups))
    out = np.empty((len(matrices), k, 4))
    for b, (m, c) in enumerate(zip(matrices, cofactor, strict=True)):
        for first in range(0, k, group):
            part = slice(first, first + group)
            lin, con = batch.linear_parts[:, part], batch.coning_parts[:, part]
            # θ = M·linear + cof(M)·coning/12 per step, component by component.
            theta = [m[i, 0] * lin[0] + m[i, 1] * lin[1] + m[i, 2] * lin[2]
                     + c[i, 0] * con[0] + c[i, 1] * con[1] + c[i, 2] * con[2] for i in range(3)]
            out[b, first:first + group] = _compose_parts(_qexp_parts(*theta))
    return _qmatrix(out)


def _residuals(batch: _Batch, matrices: np.ndarray) -> np.ndarray:
    """Residual rotation vectors (B, K, 3), rad: from the measured to the predicted 'up' after.

    Perpendicular to the measured 'up'; the norm is the angle between the two.
    """
    predicted = np.einsum("bkji,kj->bki", _rotations(batch, matrices), batch.up_before)
    measured = np.broadcast_to(batch.up_after, predicted.shape)
    cross = np.cross(measured, predicted)
    sin = np.linalg.norm(cross, axis=-1, keepdims=True)
    cos = np.sum(measured * predicted, axis=-1, keepdims=True)
    angle = np.arctan2(sin, cos)
    return cross * np.where(sin > 1e-12, angle / np.where(sin > 1e-12, sin, 1.0), 1.0)


# -- the first-order Jacobian ----------------------------------------------------------------
#: Levi-Civita symbol ε_pqa: (v × e_a)_p = Σ_q ε_pqa v_q.
_EPSILON = np.zeros((3, 3, 3))
_EPSILON[0, 1, 2] = _EPSILON[1, 2, 0] = _EPSILON[2, 0, 1] = 1.0
_EPSILON[0, 2, 1] = _EPSILON[2, 1, 0] = _EPSILON[1, 0, 2] = -1.0
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class _Directions:
    """Parameter directions, each a first-order move of ``M``, ``b`` and ``H``.

    Attributes
    ----------
    d_m : numpy.ndarray, shape (n, 3, 3)
        δM per direction, rad/s per raw unit.
    d_b : numpy.ndarray, shape (n, 3), or None
        δb, raw units (None: ``b`` held fixed).
    d_h : numpy.ndarray, shape (n, 3, 3), or None
        δH of ``raw − b − H·f``, raw units per m/s² (None: no ``H``).
    """

    d_m: np.ndarray
    d_b: np.ndarray | None = None
    d_h: np.ndarray | None = None


def _suffixes(q: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """Products of the steps after each one, ``S_i = Q_{i+1}···Q_L``, as quaternions.

    Component by component, each (G, L), time along the last axis. The pairwise tree of
    :func:`fieldcal.gyro.rotation._compose_parts` swept up (the products of pairs, level by
    level, an odd level padded with the identity) and down (each node's product of what lies
    right of it: the left child's is its right sibling's product times the parent's): O(L)
    work in log₂(L) vectorised levels.
    """
    length = q[0].shape[-1]
    levels = []
    while True:
        n = q[0].shape[-1]
        if n % 2 and n > 1:
            q = tuple(np.concatenate([c, np.full(c.shape[:-1] + (1,), one)], axis=-1)
                      for c, one in zip(q, _IDENTITY_Q, strict=True))
        levels.append(q)
        if n == 1:
            break
        q = _qmul_parts(tuple(c[..., 0::2] for c in q), tuple(c[..., 1::2] for c in q))
    after = tuple(np.full(q[0].shape, one) for one in _IDENTITY_Q)
    for level in reversed(levels[:-1]):
        # The level above may end in a padding node, which has no children here.
        after = tuple(c[..., :level[0].shape[-1] // 2] for c in after)
        left = _qmul_parts(tuple(c[..., 1::2] for c in level), after)
        out = tuple(np.empty(c.shape) for c in level)
        for o, a, b in zip(out, left, after, strict=True):
            o[..., 0::2] = a
            o[..., 1::2] = b
        after = out
    return tuple(c[..., :length] for c in after)


def _right_jacobian(theta: np.ndarray) -> np.ndarray:
    """``J_r(θ)`` (..., 3, 3) of rotation vectors θ (3, ...): Exp(θ + δ) ≈ Exp(θ)·Exp(J_r·δ).

    ``J_r = I − β[θ]× + γ[θ]×²``, β = (1 − cos a)/a², γ = (a − sin a)/a³; their series to a⁶
    for the integration's small steps (first omitted terms below 1e-12 at a = 0.2).
    """
    a2 = theta[0] ** 2 + theta[1] ** 2 + theta[2] ** 2
    if float(a2.max(initial=0.0)) <= _SERIES_ANGLE**2:
        beta = 0.5 - a2 * (1 / 24 - a2 * (1 / 720 - a2 / 40320))
        gamma = 1 / 6 - a2 * (1 / 120 - a2 * (1 / 5040 - a2 / 362880))
    else:
        a = np.sqrt(a2)
        big = a > 1e-3
        safe = np.where(big, a, 1.0)
        beta = np.where(big, (1 - np.cos(a)) / safe**2, 0.5 - a2 / 24)
        gamma = np.where(big, (a - np.sin(a)) / safe**3, 1 / 6 - a2 / 120)
    skew = _skew(np.moveaxis(theta, 0, -1))
    return np.asarray(np.eye(3) - beta[..., None, None] * skew
                      + gamma[..., None, None] * (skew @ skew))


def _moment(a: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``Σ_i a_i ⊗ w_i`` over the steps: (G, L, 3, 3) and (G, L, m) to (G, 3, 3, m)."""
    g, length = a.shape[:2]
    out = np.swapaxes(a.reshape(g, length, 9), 1, 2) @ w
    return np.asarray(out.reshape(g, 3, 3, -1))


def _residual_derivative(predicted: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """``∂res/∂p`` (K, 3, 3) of :func:`_residuals`' map from the predicted 'up' p to res.

    ``res = c·α/s`` with ``c = m × p``, ``s = |c|``, ``α = atan2(s, m·p)`` (m the measured
    'up'); where ``s`` is below 1e-12 ``res = c``, as :func:`_residuals` has it.
    """
    cross = np.cross(measured, predicted)
    sin = np.linalg.norm(cross, axis=-1)
    cos = np.sum(measured * predicted, axis=-1)
    angle = np.arctan2(sin, cos)
    d_cross = _skew(measured)  # ∂(m × p)/∂p
    small = sin <= 1e-12
    s = np.where(small, 1.0, sin)
    unit = cross / s[:, None]
    d_sin = np.einsum("ki,kij->kj", unit, d_cross)
    d_angle = (cos[:, None] * d_sin - sin[:, None] * measured) / (sin**2 + cos**2)[:, None]
    ratio = angle / s
    d_ratio = d_angle / s[:, None] - (ratio / s)[:, None] * d_sin
    full = ratio[:, None, None] * d_cross + cross[:, :, None] * d_ratio[:, None, :]
    return np.asarray(np.where(small[:, None, None], d_cross, full))


def _motion_jacobian(batch: _Batch, m: np.ndarray, directions: _Directions, *,
                     padded: _Padded | None = None,
                     rate: np.ndarray | None = None) -> np.ndarray:
    """Take the first-order Jacobian of :func:`_residuals` at ``M`` along each direction.

    A move δθ_i of step i turns the motion's rotation ``R = Q_1···Q_L`` into
    ``R·Exp(δφ)``, ``δφ = Σ_i S_iᵀ J_r(θ_i) δθ_i`` (``S_i`` the product of the steps after i,
    :func:`_suffixes`), and the predicted 'up' ``p = Rᵀ·u_before`` by ``p × δφ``. The step
    ``θ_i = M·lin_i + cof(M)·con_i/12`` moves with δM directly and, through the corrected
    rates ``r = raw − b − H·f``, with δb and δH (linear and coning parts alike): each a sum
    over the steps of ``A_i = S_iᵀ J_r(θ_i)`` times a per-step vector, taken once per motion
    (:func:`_moment`) and then contracted with every direction.

    Parameters
    ----------
    batch : _Batch
        The motions' steps at the point (as :func:`_residuals` reads them).
    m : numpy.ndarray, shape (3, 3)
        ``M``, rad/s per raw unit.
    directions : _Directions
        The n moves; δb and δH need ``padded`` and ``rate``.
    padded : _Padded, optional
        The samples (``dt``, and ``force`` for δH).
    rate : numpy.ndarray, shape (3, K, L + 1), optional
        The corrected rates the steps were formed from (:func:`_corrected`), raw units.

    Returns
    -------
    numpy.ndarray, shape (K, 3, n)
        ∂(residual rotation vector)/∂(direction), rad per unit of each direction.
    """
    d_m = directions.d_m
    d_c = (_cofactor(m + d_m) - _cofactor(m - d_m)) / 24.0  # linear part of cof(M)/12
    c12 = _cofactor(m) / 12.0
    k, length = batch.linear_parts.shape[1:]
    groups = max(1, math.ceil(k * length / _GROUP_STEPS))
    group = max(1, math.ceil(k / groups))
    out = np.empty((k, 3, len(d_m)))
    for first in range(0, k, group):
        part = slice(first, first + group)
        lin, con = batch.linear_parts[:, part], batch.coning_parts[:, part]
        theta = np.stack([m[i, 0] * lin[0] + m[i, 1] * lin[1] + m[i, 2] * lin[2]
                          + c12[i, 0] * con[0] + c12[i, 1] * con[1] + c12[i, 2] * con[2]
                          for i in range(3)])
        q = _qexp_parts(*theta)
        a = np.swapaxes(_qmatrix(np.stack(_suffixes(q), axis=-1)), -1, -2) @ (
            _right_jacobian(theta))
        phi = (np.einsum("gpab,nab->gpn", _moment(a, np.moveaxis(lin, 0, -1)), d_m)
               + np.einsum("gpab,nab->gpn", _moment(a, np.moveaxis(con, 0, -1)), d_c))
        if directions.d_b is not None and padded is not None and rate is not None:
            phi += _rate_terms(a, m, c12, directions, padded, rate, part)
        rotation = _qmatrix(_compose_parts(q))
        predicted = np.einsum("kji,kj->ki", rotation, batch.up_before[part])
        d_res = _residual_derivative(predicted, batch.up_after[part])
        out[part] = d_res @ _skew(predicted) @ phi
    return out


def _rate_terms(a: np.ndarray, m: np.ndarray, c12: np.ndarray, directions: _Directions,
                padded: _Padded, rate: np.ndarray, part: slice) -> np.ndarray:
    """δφ (G, 3, n) of one group of motions through the corrected rates: δr = −δb − δH·f.

    Linear part: ``M·δlin_i = −M·(δb·Δt_i + δH·flin_i)``, ``flin_i = ½(f_i + f_{i+1})·Δt_i``;
    coning part: ``cof(M)/12·δcon_i`` with ``δcon_i = (Δr_i × δb + r_{i+1} × δH·f_i
    − r_i × δH·f_{i+1})·Δt_i²``, the cross products with the moved vector written through ε.
    """
    dt = padded.dt[part]
    dt2 = (dt**2)[..., None]
    r = np.moveaxis(rate[:, part], 0, -1)  # (G, L + 1, 3)
    am, ac = a @ m, a @ c12
    d_b = directions.d_b
    assert d_b is not None
    t_m = _moment(am, dt[..., None])[..., 0]
    v_b = np.einsum("gxpq,pqa->gxa", _moment(ac, (r[:, 1:] - r[:, :-1]) * dt2), _EPSILON)
    phi = np.einsum("gxa,na->gxn", v_b - t_m, d_b)
    if directions.d_h is not None and padded.force is not None:
        f = padded.force[part]
        g, length = dt.shape
        u_m = _moment(am, 0.5 * (f[:, :-1] + f[:, 1:]) * dt[..., None])
        x = (r[:, 1:, :, None] * f[:, :-1, None, :] - r[:, :-1, :, None] * f[:, 1:, None, :])
        x = (x * dt2[..., None]).reshape(g, length, 9)
        w_b = np.einsum("gxpqb,pqa->gxab", _moment(ac, x).reshape(g, 3, 3, 3, 3), _EPSILON)
        phi += np.einsum("gxab,nab->gxn", w_b - u_m, directions.d_h)
    return np.asarray(phi)
