"""Pose coverage: can these orientations observe every parameter? (METHODS §6)

For each pose the raw measured direction û = y/|y| gives a row
h(û) = [ûx, ûy, ûz, ûx², ûy², ûz², ûxûz, ûxûy, ûyûz] of H (N × 9), each column scaled by its
RMS under an ideal uniform pose set. cond(H) predicts the inflation of the worst parameter's
standard deviation over an ideal set of the same size (≈ 0.53·cond^0.93).
"""

from __future__ import annotations

import enum
import itertools
from dataclasses import dataclass

import numpy as np

GOOD_BELOW = 5.0
REFUSE_ABOVE = 20.0
MIN_POSES_FULL = 12

# RMS of each column of h(û) for û uniform on the sphere: E[u²] = 1/3, E[u⁴] = 1/5, E[u²v²] = 1/15.
_UNIFORM_RMS = np.sqrt([1 / 3] * 3 + [1 / 5] * 3 + [1 / 15] * 3)


class Verdict(enum.Enum):
    GOOD = "good"
    MARGINAL = "marginal"
    INSUFFICIENT = "insufficient"


def _faces_and_corners() -> dict[str, np.ndarray]:
    named = {}
    for axis, sign in itertools.product(range(3), (1, -1)):
        u = np.zeros(3)
        u[axis] = sign
        named[f"{'+' if sign > 0 else '-'}{'XYZ'[axis]} up"] = u
    for signs in itertools.product((1, -1), repeat=3):
        label = "".join(f"{'+' if s > 0 else '-'}{a}" for s, a in zip(signs, "XYZ", strict=True))
        named[f"corner {label} up"] = np.array(signs) / np.sqrt(3.0)
    return named


#: The recommended 14 orientations (6 faces + 8 corners), as unit 'up' directions.
CANONICAL = _faces_and_corners()


def design(directions: np.ndarray, n_columns: int = 9) -> np.ndarray:
    """H for unit directions, shape (N, n_columns); 9 for the full model, 6 for bias-scale."""
    u = np.asarray(directions, dtype=float)
    x, y, z = u.T
    h = np.column_stack([x, y, z, x * x, y * y, z * z, x * z, x * y, y * z])
    return (h / _UNIFORM_RMS)[:, :n_columns]


def condition_number(directions: np.ndarray, n_columns: int = 9) -> float:
    """cond(H); inf when the poses cannot observe every parameter."""
    if len(directions) < n_columns:
        return float("inf")
    s = np.linalg.svd(design(directions, n_columns), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 1e-12 * s[0] else float("inf")


def leave_one_out_conditions(means: np.ndarray, n_columns: int = 9) -> np.ndarray:
    """cond(H) of the poses without each pose in turn, shape (N,); inf when unobservable."""
    u = np.asarray(means, dtype=float)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    count = len(u)
    if count - 1 < n_columns:
        return np.full(count, np.inf)
    h = design(u, n_columns)
    others = np.array([np.delete(h, i, axis=0) for i in range(count)])  # (N, N-1, p)
    s = np.linalg.svd(others, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.where(s[:, -1] > 1e-12 * s[:, 0], s[:, 0] / s[:, -1], np.inf)


@dataclass(frozen=True, kw_only=True, eq=False)
class Coverage:
    poses: int
    condition_number: float
    octants: int
    verdict: Verdict
    reasons: list[str]
    advice: list[str]


def assess(means: np.ndarray, *, n_columns: int = 9) -> Coverage:
    """Verdict on a pose set from its raw means (N, 3), with advice on what to add.

    Thresholds (METHODS §6): at least 12 poses for the full model; cond(H) < 5 good,
    5-20 marginal (a warning), above 20 insufficient.
    """
    means = np.asarray(means, dtype=float)
    directions = means / np.linalg.norm(means, axis=1, keepdims=True) if len(means) else means
    cond = condition_number(directions, n_columns)
    octants = len({tuple(np.sign(d) > 0) for d in directions})
    min_poses = MIN_POSES_FULL if n_columns == 9 else n_columns + 1
    reasons = []
    if len(means) < min_poses:
        reasons.append(f"only {len(means)} poses; at least {min_poses} are needed")
    if not np.isfinite(cond) or cond > REFUSE_ABOVE:
        reasons.append(_unobservable(directions, n_columns, cond))
    if reasons:
        verdict = Verdict.INSUFFICIENT
    elif cond >= GOOD_BELOW:
        verdict = Verdict.MARGINAL
        reasons.append(f"cond(H) = {cond:.1f} (good is < {GOOD_BELOW:g}): expect the worst "
                       f"parameter's error about {0.53 * cond**0.93:.1f}x that of a good set")
    else:
        verdict = Verdict.GOOD
    advice = suggest(directions, n_columns) if verdict is not Verdict.GOOD else []
    return Coverage(poses=len(means), condition_number=cond, octants=octants, verdict=verdict,
                    reasons=reasons, advice=advice)


def _unobservable(directions: np.ndarray, n_columns: int, cond: float) -> str:
    if n_columns == 9 and len(directions) >= 6:
        cross = design(directions)[:, 6:]
        if np.max(np.abs(cross)) < 0.5:
            return ("the poses are faces only (each axis straight up or down): the three "
                    "non-orthogonality angles cannot be observed; add corner poses, or fit "
                    "bias and scale only with --model bias-scale")
    if not np.isfinite(cond):
        return "the poses cannot observe every parameter (too few or all in one plane)"
    return (f"cond(H) = {cond:.1f} > {REFUSE_ABOVE:g}: the poses are bunched (errors would be "
            f"inflated about {0.53 * cond**0.93:.0f}x over a good set)")


def suggest(directions: np.ndarray, n_columns: int = 9, count: int = 4) -> list[str]:
    """Canonical orientations to add, best first (greedy on cond(H))."""
    chosen: list[str] = []
    current = np.asarray(directions, dtype=float).reshape(-1, 3)
    for _ in range(count):
        best, best_cond = None, np.inf
        for name, u in CANONICAL.items():
            if name in chosen:
                continue
            if len(current) and np.max(current @ u) > np.cos(np.radians(20)):
                continue  # already held
            trial = condition_number(np.vstack([current, u]), n_columns)
            score = trial if np.isfinite(trial) else 1e12 - np.min(np.arccos(
                np.clip(current @ u, -1, 1)) if len(current) else 0.0)
            if score < best_cond:
                best, best_cond = name, score
        if best is None:
            break
        chosen.append(best)
        current = np.vstack([current, CANONICAL[best]])
    return [f"hold the device with {name}" for name in chosen]
