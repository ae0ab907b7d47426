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


def _right_jacobian_parts(theta: Sequence[np.ndarray]) -> list[list[np.ndarray]]:
    """``J_r(θ)``'s entries [row][column] of rotation vectors θ (3 components, any one shape).

    ``Exp(θ + δ) ≈ Exp(θ)·Exp(J_r·δ)`` with ``J_r = I − β[θ]× + γ[θ]×²``, written entry by
    entry through ``[θ]×² = θθᵀ − |θ|²I`` (no 3×3 products per step); β = (1 − cos a)/a²,
    γ = (a − sin a)/a³, their series to a⁶ for the integration's small steps (first omitted
    terms below 1e-12 at a = 0.2).
    """
    t0, t1, t2 = theta
    a2 = t0 * t0 + t1 * t1 + t2 * t2
    if float(a2.max(initial=0.0)) <= _SERIES_ANGLE**2:
        beta = 0.5 - a2 * (1 / 24 - a2 * (1 / 720 - a2 / 40320))
        gamma = 1 / 6 - a2 * (1 / 120 - a2 * (1 / 5040 - a2 / 362880))
    else:
        a = np.sqrt(a2)
        big = a > 1e-3
        safe = np.where(big, a, 1.0)
        beta = np.where(big, (1 - np.cos(a)) / safe**2, 0.5 - a2 / 24)
        gamma = np.where(big, (a - np.sin(a)) / safe**3, 1 / 6 - a2 / 120)
    diagonal = 1.0 - gamma * a2
    b0, b1, b2 = beta * t0, beta * t1, beta * t2
    g0, g1 = gamma * t0, gamma * t1
    g01, g02, g12 = g0 * t1, g0 * t2, g1 * t2
    return [[diagonal + g0 * t0, b2 + g01, g02 - b1],
            [g01 - b2, diagonal + g1 * t1, b0 + g12],
            [b1 + g02, g12 - b0, diagonal + gamma * t2 * t2]]


def _step_moments(theta: Sequence[np.ndarray], after: tuple[np.ndarray, ...],
                  weights: np.ndarray) -> np.ndarray:
    """``Σ_i A_i ⊗ w_i`` with ``A_i = S_iᵀ J_r(θ_i)``: (G, 3, 3, m) of one group of motions.

    Parameters
    ----------
    theta : sequence of numpy.ndarray
        The steps' rotation vectors, 3 components each (G, L), rad.
    after : tuple of numpy.ndarray
        The suffix products ``S_i`` (:func:`_suffixes`), quaternion components each (G, L).
    weights : numpy.ndarray, shape (G, L, m)
        The per-step vectors ``w_i``.

    Returns
    -------
    numpy.ndarray, shape (G, 3, 3, m)
    """
    w, x, y, z = after
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    # R(S_i)'s entries [row][column]: Aᵢ's row p reads R's column p.
    rot = [[1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
           [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
           [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)]]
    jr = _right_jacobian_parts(theta)
    g, length = w.shape
    # Entry by entry into one (G, 9, L) array: the moments are then one batched product.
    a = np.empty((g, 9, length))
    for p in range(3):
        for c in range(3):
            a[:, 3 * p + c] = rot[0][p] * jr[0][c] + rot[1][p] * jr[1][c] + rot[2][p] * jr[2][c]
    return np.asarray((a @ weights).reshape(g, 3, 3, -1))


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
    over the steps of ``A_i = S_iᵀ J_r(θ_i)`` times a per-step vector. Every such sum is taken
    at once, one batched product per group of motions (:func:`_step_moments`), and ``M`` and
    ``cof(M)/12`` applied to the sums rather than to every ``A_i``; the directions are then
    contracted with the sums, never with the steps.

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
    rates = directions.d_b is not None and padded is not None and rate is not None
    forces = rates and directions.d_h is not None and padded is not None and (
        padded.force is not None)
    k, length = batch.linear_parts.shape[1:]
    groups = max(1, math.ceil(k * length / _GROUP_STEPS))
    group = max(1, math.ceil(k / groups))
    out = np.empty((k, 3, len(d_m)))
    for first in range(0, k, group):
        part = slice(first, first + group)
        lin, con = batch.linear_parts[:, part], batch.coning_parts[:, part]
        theta = [m[i, 0] * lin[0] + m[i, 1] * lin[1] + m[i, 2] * lin[2]
                 + c12[i, 0] * con[0] + c12[i, 1] * con[1] + c12[i, 2] * con[2]
                 for i in range(3)]
        q = _qexp_parts(*theta)
        after = _suffixes(q)
        # The per-step vectors, one row each (contiguous writes): lin, con, then the rates'.
        weights = np.empty((lin.shape[1], 6 + (4 if rates else 0) + (12 if forces else 0),
                            length))
        weights[:, 0:3] = np.swapaxes(lin, 0, 1)
        weights[:, 3:6] = np.swapaxes(con, 0, 1)
        if rates:
            assert padded is not None and rate is not None
            _rate_weights(weights[:, 6:], padded, rate, part)
        moments = _step_moments(theta, after, np.swapaxes(weights, 1, 2))
        phi = (np.einsum("gpab,nab->gpn", moments[..., 0:3], d_m)
               + np.einsum("gpab,nab->gpn", moments[..., 3:6], d_c))
        if rates:
            phi += _rate_terms(moments[..., 6:], m, c12, directions)
        # R = Q_1·S_1: the suffix products already hold the rest of the motion.
        total = np.stack(_qmul_parts(tuple(c[:, 0] for c in q), tuple(c[:, 0] for c in after)),
                         axis=-1)
        rotation = _qmatrix(total / np.linalg.norm(total, axis=-1, keepdims=True))
        predicted = np.einsum("kji,kj->ki", rotation, batch.up_before[part])
        d_res = _residual_derivative(predicted, batch.up_after[part])
        out[part] = d_res @ _skew(predicted) @ phi
    return out


def _rate_weights(out: np.ndarray, padded: _Padded, rate: np.ndarray, part: slice) -> None:
    """Write the per-step vectors of the corrected rates' moves into ``out`` (G, 4 or 16, L).

    Rows: ``Δt_i``; ``(r_{i+1} − r_i)·Δt_i²``; with the forces, ``flin_i = ½(f_i + f_{i+1})·Δt_i``
    and ``(r_{i+1} ⊗ f_i − r_i ⊗ f_{i+1})·Δt_i²`` (row-major), as :func:`_rate_terms` reads them.
    """
    dt = padded.dt[part]
    dt2 = dt**2
    r0, r1 = rate[:, part, :-1], rate[:, part, 1:]
    out[:, 0] = dt
    for c in range(3):
        out[:, 1 + c] = (r1[c] - r0[c]) * dt2
    if out.shape[1] > 4 and padded.force is not None:
        f = padded.force[part]
        f0, f1 = f[:, :-1], f[:, 1:]
        for c in range(3):
            out[:, 4 + c] = 0.5 * (f0[..., c] + f1[..., c]) * dt
        for q in range(3):
            for b in range(3):
                out[:, 7 + 3 * q + b] = (r1[q] * f0[..., b] - r0[q] * f1[..., b]) * dt2


def _rate_terms(moments: np.ndarray, m: np.ndarray, c12: np.ndarray,
                directions: _Directions) -> np.ndarray:
    """δφ (G, 3, n) of one group of motions through the corrected rates: δr = −δb − δH·f.

    Linear part: ``M·δlin_i = −M·(δb·Δt_i + δH·flin_i)``; coning part: ``cof(M)/12·δcon_i``
    with ``δcon_i = (Δr_i × δb + r_{i+1} × δH·f_i − r_i × δH·f_{i+1})·Δt_i²``, the cross
    products with the moved vector written through ε. ``moments`` (G, 3, 3, 4 or 16) are
    ``Σ_i A_i ⊗ w_i`` of :func:`_rate_weights`' vectors; ``A_i·M`` and ``A_i·cof(M)/12``
    summed are these times ``M`` and ``cof(M)/12``.
    """
    d_b = directions.d_b
    assert d_b is not None
    t_m = moments[..., 0] @ m
    v_b = np.einsum("gxsq,sp,pqa->gxa", moments[..., 1:4], c12, _EPSILON)
    phi = np.einsum("gxa,na->gxn", v_b - t_m, d_b)
    if directions.d_h is not None and moments.shape[-1] > 4:
        g = len(moments)
        u_m = np.einsum("gxqc,qb->gxbc", moments[..., 4:7], m)
        w_b = np.einsum("gxsqb,sp,pqa->gxab", moments[..., 7:].reshape(g, 3, 3, 3, 3), c12,
                        _EPSILON)
        phi += np.einsum("gxab,nab->gxn", w_b - u_m, directions.d_h)
    return np.asarray(phi)
