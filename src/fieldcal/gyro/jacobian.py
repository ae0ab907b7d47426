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
    _check_samples,
    _cofactor,
    _compose_parts,
    _qexp_parts,
    _qmatrix,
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
