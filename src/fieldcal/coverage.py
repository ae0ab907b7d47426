"""Pose coverage: can these orientations observe every parameter? (docs/method.md, coverage).

For each pose the direction û of its mean about the centre of the pose means (see
:func:`estimate_centre`) gives a row
h(û) = [ûx, ûy, ûz, ûx², ûy², ûz², ûxûz, ûxûy, ûyûz] of H (N × 9), each column scaled by its
RMS under an ideal uniform pose set. cond(H) predicts the inflation of the worst parameter's
standard deviation over an ideal set of the same size (≈ 0.53·cond^0.93).

Directions are taken about the centre, not the origin, so that every judgement here is the same
for a recording and for the same recording with any constant offset (offset-binary counts read
about mid-scale, 32768 for a 16-bit unsigned part) or in any unit.
"""

from __future__ import annotations

import enum
import itertools
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from fieldcal import ellipsoid, normfit, wording
from fieldcal.errors import FitError, option
from fieldcal.model import AccelModel

GOOD_BELOW = 5.0
REFUSE_ABOVE = 20.0
MIN_POSES_FULL = 12

# RMS of each column of h(û) for û uniform on the sphere: E[u²] = 1/3, E[u⁴] = 1/5, E[u²v²] = 1/15.
_UNIFORM_RMS = np.sqrt([1 / 3] * 3 + [1 / 5] * 3 + [1 / 15] * 3)

#: Fewest poses for the axis-aligned centre (6 unknowns, one spare) and the full ellipsoid's.
MIN_POSES_AXIS_ALIGNED = 7
MIN_POSES_ELLIPSOID = ellipsoid.MIN_POINTS

#: A richer centre model is fitted only when the previous one's directions give cond(H) of its
#: columns below this: twice the refusal limit, the largest error seen in the sphere's and the
#: axis-aligned fit's cond(H) (a factor 1.7) with margin. Above it the poses cannot observe
#: that model, and its fit would put the centre where the noise says (faces only: skewed axes).
_RICHER_MODEL_BELOW = 2 * REFUSE_ABOVE


class Verdict(enum.Enum):
    """What a pose set's coverage allows: every parameter, most of them, or too few."""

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
    """Build the design matrix H of unit directions.

    Parameters
    ----------
    directions : array_like, shape (N, 3)
        Unit directions of the poses about their centre, sensor frame.
    n_columns : int
        9 for the full model, 6 for bias-scale.

    Returns
    -------
    numpy.ndarray, shape (N, n_columns)
        Columns x, y, z, x², y², z², xz, xy, yz, each scaled by its RMS on a uniform sphere.
    """
    u = np.asarray(directions, dtype=float)
    x, y, z = u.T
    h = np.column_stack([x, y, z, x * x, y * y, z * z, x * z, x * y, y * z])
    return (h / _UNIFORM_RMS)[:, :n_columns]


def condition_number(directions: np.ndarray, n_columns: int = 9) -> float:
    """Compute cond(H), the observability of the parameters (docs/method.md, coverage).

    Parameters
    ----------
    directions : array_like, shape (N, 3)
        Unit directions of the poses about their centre.
    n_columns : int
        9 for the full model, 6 for bias-scale.

    Returns
    -------
    float
        cond(H); inf when the poses cannot observe every parameter.
    """
    if len(directions) < n_columns:
        return float("inf")
    s = np.linalg.svd(design(directions, n_columns), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 1e-12 * s[0] else float("inf")


# -- the centre of the pose means ---------------------------------------------------------------
class Centre(NamedTuple):
    """Where the pose means are centred and how they are made round, before any fit.

    Attributes
    ----------
    point : ndarray, shape (3,)
        Centre of the ellipsoid of the pose means, raw units (an estimate of the bias b).
    correction : ndarray, shape (3, 3)
        Per raw unit: the calibrated direction of a mean y is that of correction·(y − point).
        A multiple of the closed-form M, scaled so that those vectors have norms about 1.
    method : str
        "ellipsoid" (Li-Griffiths, 9 parameters), "axis-aligned" (bias and three scales),
        "sphere" (bias and one radius) or "given".
    """

    point: np.ndarray
    correction: np.ndarray
    method: str

    @staticmethod
    def from_model(model: AccelModel) -> Centre:
        """Take the centre and shape of a known (fitted) model: its bias and correction M."""
        correction = model.correction * float(np.median(model.scale))
        return Centre(point=model.bias.copy(), correction=correction, method="given")

    def distances(self, means: np.ndarray) -> np.ndarray:
        """|y − point| of each mean, shape (N,), raw units (no shape correction)."""
        return np.asarray(np.linalg.norm(np.asarray(means, dtype=float) - self.point, axis=1))

    def directions(self, means: np.ndarray) -> np.ndarray:
        """Return the unit calibrated directions of the means (N, 3) about the centre, (N, 3).

        A mean on the centre has no direction: its row is zero.
        """
        rounded = (np.asarray(means, dtype=float).reshape(-1, 3) - self.point) @ self.correction.T
        norms = np.linalg.norm(rounded, axis=1, keepdims=True)
        return np.asarray(np.divide(rounded, norms, out=np.zeros_like(rounded), where=norms > 0))


def _normalised(means: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Means about their mean over their RMS radius: the fits below see no offset or unit."""
    mid = means.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((means - mid) ** 2, axis=1))))
    return (means - mid) / (spread if spread > 0 else 1.0), mid, spread if spread > 0 else 1.0


def _sphere(means: np.ndarray) -> Centre:
    """Algebraic sphere fit: the centre c minimising Σ(|y − c|² − ρ²)², linear in (c, ρ² − |c|²).

    With fewer than 4 poses, or poses in one plane, the centre is not determined along some
    directions; the least-norm solution leaves it at the poses' mean there (the midpoint of
    two poses, the circumcentre of three), so it stays equivariant.
    """
    u, mid, spread = _normalised(means)
    lhs = np.column_stack([2 * u, np.ones(len(u))])
    solution, *_ = np.linalg.lstsq(lhs, np.sum(u * u, axis=1), rcond=None)
    return Centre(point=mid + spread * solution[:3], correction=np.eye(3) / spread,
                  method="sphere")


def estimate_centre(means: np.ndarray) -> Centre:
    """Centre and shape of the pose means (N, 3), any unit, without a guess or a fit of the model.

    The richest model the poses can observe: the algebraic sphere (any N; exact for N ≥ 4 poses
    not in one plane); then, with at least 7 poses whose directions about that centre observe
    bias and scale, the axis-aligned ellipsoid (:func:`fieldcal.normfit.closed_form_bias_scale`);
    then, with at least 10 whose directions observe all nine parameters, the Li-Griffiths
    ellipsoid (:func:`fieldcal.normfit.closed_form`). A fit that fails keeps the previous centre.

    Every step works on the means about their mean over their RMS radius, so the centre is
    translation- and scale-equivariant: centre(a·means + c) = a·centre(means) + c, and the
    directions are unchanged.

    Parameters
    ----------
    means : array_like, shape (N, 3)
        Static pose means, raw units.

    Returns
    -------
    Centre
    """
    means = np.asarray(means, dtype=float).reshape(-1, 3)
    if len(means) == 0:
        return Centre(point=np.zeros(3), correction=np.eye(3), method="sphere")
    centre = _sphere(means)
    u, mid, spread = _normalised(means)
    # Unit-free gravity of 1 on the normalised means: the correction comes out per raw unit.
    steps = ((MIN_POSES_AXIS_ALIGNED, 6, "axis-aligned", normfit.closed_form_bias_scale),
             (MIN_POSES_ELLIPSOID, 9, "ellipsoid", normfit.closed_form))
    for min_poses, columns, method, closed_form in steps:
        if (len(means) < min_poses
                or not condition_number(centre.directions(means), columns) < _RICHER_MODEL_BELOW):
            break
        try:
            fitted = closed_form(u, 1.0)
        # Observability was decided above by cond(H); FitError is "not an ellipsoid", and
        # LinAlgError only a last resort for an eigen-solver that does not converge.
        except (FitError, np.linalg.LinAlgError, ValueError):
            break
        centre = Centre(point=mid + spread * fitted.bias, correction=fitted.correction / spread,
                        method=method)
    return centre


def _centre_of(means: np.ndarray, centre: Centre | np.ndarray | None) -> Centre:
    if centre is None:
        return estimate_centre(means)
    if isinstance(centre, Centre):
        return centre
    point = np.asarray(centre, dtype=float)
    if point.shape != (3,):
        raise ValueError(f"Expected `centre` of shape (3,), got {point.shape}.")
    return Centre(point=point, correction=np.eye(3), method="given")


def leave_one_out_conditions(means: np.ndarray, n_columns: int = 9, *,
                             centre: Centre | np.ndarray | None = None) -> np.ndarray:
    """cond(H) of the poses without each pose in turn, shape (N,); inf when unobservable.

    Directions are about ``centre`` (a :class:`Centre`, a point (3,) in raw units, or None for
    :func:`estimate_centre` of all the means): one centre for every fold, since leaving a pose
    out changes which directions are held, not where the sensor's zero is.

    Parameters
    ----------
    means : array_like, shape (N, 3)
        Pose means, raw units.
    n_columns : int
        9 for the full model, 6 for bias-scale.
    centre : Centre or numpy.ndarray of shape (3,) or None
        Where the directions are taken about.

    Returns
    -------
    numpy.ndarray, shape (N,)
    """
    means = np.asarray(means, dtype=float).reshape(-1, 3)
    u = _centre_of(means, centre).directions(means)
    count = len(u)
    if count - 1 < n_columns:
        return np.full(count, np.inf)
    h = design(u, n_columns)
    # Without pose i, H's Gram matrix is Rᵀ(I − qᵢqᵢᵀ)R (H = QR, qᵢ row i of Q), so H without
    # row i has the singular values of (I − cᵢqᵢqᵢᵀ)R = R − cᵢqᵢhᵢᵀ, cᵢ = 1/(1 + √(1 − |qᵢ|²)):
    # N small SVDs, memory O(N p²) (the N copies of H took 7 GB for 10⁴ poses).
    q, r = np.linalg.qr(h)
    whole = np.linalg.svd(r, compute_uv=False)
    if not whole[-1] > 1e-12 * whole[0]:
        return np.full(count, np.inf)  # leaving a pose out cannot make H observe more
    rest = 1.0 - np.sum(q * q, axis=1)
    c = 1.0 / (1.0 + np.sqrt(np.clip(rest, 0.0, None)))
    s = np.linalg.svd(r[None] - c[:, None, None] * q[:, :, None] * h[:, None, :],
                      compute_uv=False)
    # A pose the others can hardly do without (1 − |qᵢ|² near rounding) is left out for real.
    for i in np.flatnonzero(rest < 1e-4):
        s[i] = np.linalg.svd(np.delete(h, i, axis=0), compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.where(s[:, -1] > 1e-12 * s[:, 0], s[:, 0] / s[:, -1], np.inf)


class Coverage(NamedTuple):
    """Verdict of :func:`assess`; ``centre`` is where the directions were taken from."""

    poses: int
    condition_number: float
    octants: int
    verdict: Verdict
    reasons: list[str]
    advice: list[str]
    centre: Centre


def assess(means: np.ndarray, *, n_columns: int = 9,
           centre: Centre | np.ndarray | None = None,
           unused: Sequence[tuple[np.ndarray, str]] = (), noun: str = "poses") -> Coverage:
    """Verdict on a pose set from its raw means (N, 3), with advice on what to add.

    Thresholds (docs/method.md, coverage): at least 12 poses for the full model; cond(H) < 5 good,
    5-20 marginal (a warning), above 20 insufficient. Directions and octants are about
    ``centre`` (a :class:`Centre`, a point (3,) in raw units, or None for
    :func:`estimate_centre`), so a constant offset or a change of unit changes nothing.
    ``unused`` lists still stretches of the log that are not poses: (raw mean (3,), where
    and why, one phrase); advice to hold an orientation one of them holds says so. ``noun``
    names the observations in messages ("rows" for a point set).

    Parameters
    ----------
    means : array_like, shape (N, 3)
        Pose means, raw units, sensor frame.
    n_columns : int
        9 for the full model, 6 for bias-scale.
    centre : Centre or numpy.ndarray of shape (3,) or None
        Where the directions are taken about.
    unused : sequence of (numpy.ndarray of shape (3,), str)
        Still stretches that are not poses: raw mean and one phrase on where and why.
    noun : str
        What the observations are called in messages.

    Returns
    -------
    Coverage
    """
    means = np.asarray(means, dtype=float).reshape(-1, 3)
    frame = _centre_of(means, centre)
    directions = frame.directions(means)
    cond = condition_number(directions, n_columns)
    held = directions[np.any(directions != 0, axis=1)]
    # A component within rounding of zero (a face held exactly) counts as negative whatever
    # sign the offset's rounding left on it.
    octants = len({tuple(d > 1e-9) for d in held})
    min_poses = MIN_POSES_FULL if n_columns == 9 else n_columns + 1
    # The six faces held once determine bias and scale exactly: valid, with nothing to check.
    exact = len(means) == n_columns == 6 and six_faces(directions)
    reasons = []
    if len(means) < min_poses and not exact:
        reasons.append(f"only {wording.count(len(means), noun)}; at least {min_poses} are needed")
    if not np.isfinite(cond) or cond > REFUSE_ABOVE:
        reasons.append(_unobservable(directions, n_columns, cond, noun))
    if reasons:
        verdict = Verdict.INSUFFICIENT
    elif exact:
        verdict = Verdict.MARGINAL
        reasons.append(f"{EXACTLY_DETERMINED} ({len(means)} {noun}, one per face, for "
                       f"{n_columns} parameters)")
    elif cond >= GOOD_BELOW:
        verdict = Verdict.MARGINAL
        reasons.append(f"cond(H) = {cond:.1f} (good is < {GOOD_BELOW:g}): expect the worst "
                       f"parameter's error about {0.53 * cond**0.93:.1f}x that of a good set")
    else:
        verdict = Verdict.GOOD
    advice = suggest(held, n_columns) if verdict is not Verdict.GOOD else []
    if unused and advice:
        advice = _explain(advice, frame.directions(np.array([m for m, _ in unused])),
                          [why for _, why in unused])
    return Coverage(poses=len(means), condition_number=cond, octants=octants, verdict=verdict,
                    reasons=reasons, advice=advice, centre=frame)


#: An unused stretch within this angle of an advised orientation holds it.
HELD_WITHIN_DEG = 20.0


def _explain(advice: list[str], unused: np.ndarray, why: list[str]) -> list[str]:
    """Advice lines, each naming the unused stretch of the log that holds its orientation."""
    explained = []
    for line in advice:
        name = line.removeprefix(ADVICE_PREFIX)
        closeness = unused @ CANONICAL[name]
        best = int(np.argmax(closeness))
        if closeness[best] > np.cos(np.radians(HELD_WITHIN_DEG)):
            line += f" (the log holds it {why[best]})"
        explained.append(line)
    return explained


def faces_only(directions: np.ndarray) -> bool:
    """Tell whether every direction (N, 3) is a face (an axis straight up or down), N ≥ 6.

    Judged on the cross terms of H (ûxûz, ûxûy, ûyûz over their uniform RMS, each below
    0.5: within about 7.5° of a face): those are what observe the three angles.

    Parameters
    ----------
    directions : array_like, shape (N, 3)
        Unit directions of the poses about their centre.

    Returns
    -------
    bool
    """
    directions = np.asarray(directions, dtype=float).reshape(-1, 3)
    return (len(directions) >= 6 and bool(np.all(np.any(directions != 0, axis=1)))
            and bool(np.max(np.abs(design(directions)[:, 6:])) < 0.5))


def six_faces(directions: np.ndarray) -> bool:
    """Tell whether the directions (N, 3) are faces only and hold all six of them.

    The classic six-position design (Ferraris; imucal): bias and scale are observed on every
    axis, the angles between the axes on none. Exactly six such poses determine the six terms
    of the ``bias-scale`` model with nothing to spare.

    Parameters
    ----------
    directions : array_like, shape (N, 3)
        Unit directions of the poses about their centre.

    Returns
    -------
    bool
    """
    directions = np.asarray(directions, dtype=float).reshape(-1, 3)
    if not faces_only(directions):
        return False
    nearest = np.argmax(np.abs(directions), axis=1)
    held = {(int(axis), bool(directions[i, axis] > 0)) for i, axis in enumerate(nearest)}
    return len(held) == 6


#: The reason a set of the six faces, one pose each, fitted with bias and scale, is marginal.
EXACTLY_DETERMINED = "exactly determined: no pose is left to check the fit"


def _unobservable(directions: np.ndarray, n_columns: int, cond: float, noun: str) -> str:
    if n_columns == 9 and faces_only(directions):
        return (f"the {noun} are faces only (each axis straight up or down): the three "
                "non-orthogonality angles cannot be observed; add corner poses, or fit "
                f"bias and scale only with {option('model')}")
    if not np.isfinite(cond):
        return f"the {noun} cannot observe every parameter (too few or all in one plane)"
    return (f"cond(H) = {cond:.1f} > {REFUSE_ABOVE:g}: the {noun} are bunched (errors would be "
            f"inflated about {0.53 * cond**0.93:.0f}x over a good set)")


def suggest(directions: np.ndarray, n_columns: int = 9, count: int = 4) -> list[str]:
    """Canonical orientations to add, best first (greedy on cond(H)).

    ``directions`` (N, 3) are the unit directions held, about the centre of the pose means
    (:meth:`Centre.directions`), not raw means about the origin.

    Parameters
    ----------
    directions : array_like, shape (N, 3)
        Unit directions held.
    n_columns : int
        9 for the full model, 6 for bias-scale.
    count : int
        Most orientations suggested.

    Returns
    -------
    list of str
        Advice lines, best first: :data:`ADVICE_PREFIX` and a name of :data:`CANONICAL`.
    """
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
    return [f"{ADVICE_PREFIX}{name}" for name in chosen]


#: Every advice line is this, then a name of CANONICAL.
ADVICE_PREFIX = "hold the device with "


# -- the nominal scale and zero of a counts sensor ----------------------------------------------
#: Sensitivities of digital accelerometers, counts per g: the powers of two of 8- to 16-bit
#: parts over ±2 g to ±16 g ranges, and 1000 (parts that report milli-g).
STANDARD_COUNTS_PER_G = (64.0, 128.0, 256.0, 512.0, 1000.0, 1024.0, 2048.0, 4096.0, 8192.0,
                         16384.0, 32768.0)
#: How far a sensor's gravity reading may be from its nominal sensitivity: datasheets give
#: ±3 % sensitivity tolerance, and temperature and ageing add a little.
SENSITIVITY_TOLERANCE = 0.05
#: How far the centre may sit from the nominal zero, in g per axis: zero-g offsets of MEMS parts
#: are specified within ±0.1 g to ±0.15 g, and old or mistreated ones drift further.
ZERO_TOLERANCE_G = 0.25


def standard_sensitivity(norm_counts: float) -> tuple[float | None, str]:
    """Name the standard sensitivity (counts per g) a gravity reading of ``norm_counts`` is.

    Parameters
    ----------
    norm_counts : float
        Median norm of the pose means about their centre (:meth:`Centre.distances`), counts.

    Returns
    -------
    (counts_per_g, reason)
        The entry of STANDARD_COUNTS_PER_G within SENSITIVITY_TOLERANCE of ``norm_counts`` and
        "" ; or None and, as one line, why none is: no entry is that close, or two are about as
        close (1000 and 1024 are 2.4 % apart), where one is not twice as near as the other.
    """
    if not (math.isfinite(norm_counts) and norm_counts > 0):
        return None, f"the gravity reading of {norm_counts:g} counts is not a positive number"
    off = sorted((abs(math.log(norm_counts / k)), k) for k in STANDARD_COUNTS_PER_G)
    (nearest_off, nearest), (second_off, second) = off[0], off[1]
    limit = math.log1p(SENSITIVITY_TOLERANCE)
    if nearest_off > limit:
        return None, (f"gravity reads {norm_counts:.5g} counts, not within "
                      f"{100 * SENSITIVITY_TOLERANCE:g} % of a standard sensitivity "
                      f"(nearest {nearest:g} counts per g)")
    if second_off <= limit and second_off < 2 * nearest_off:
        return None, (f"gravity reads {norm_counts:.5g} counts, which could be {nearest:g} or "
                      f"{second:g} counts per g")
    return nearest, ""


def nominal_zero(point_counts: np.ndarray, counts_per_g: float) -> tuple[float | None, str]:
    """Name the nominal zero-g reading of a counts sensor whose means centre on ``point_counts``.

    Two's-complement parts read 0 at zero g; offset-binary ones (unsigned ADCs, older IMUs) read
    mid-scale, 2^(n−1) for an n-bit output. The zero is the one of those (n = 8 to 24, with
    a range of at least ±2 g) within ZERO_TOLERANCE_G of the centre on every axis.

    Parameters
    ----------
    point_counts : array_like, shape (3,)
        Centre of the pose means (:attr:`Centre.point`), counts.
    counts_per_g : float
        Nominal sensitivity (:func:`standard_sensitivity`).

    Returns
    -------
    (zero, reason)
        The nominal zero, counts, and ""; or None and why there is none, as one line.
    """
    point = np.asarray(point_counts, dtype=float)
    limit = ZERO_TOLERANCE_G * counts_per_g
    mid_scales = (2.0 ** (bits - 1) for bits in range(8, 25))
    for zero in (0.0, *(m for m in mid_scales if m >= 2 * counts_per_g)):
        if np.all(np.abs(point - zero) <= limit):
            return zero, ""
    shown = ", ".join(f"{v:.6g}" for v in point)
    return None, (f"the pose means centre on ({shown}) counts, more than {ZERO_TOLERANCE_G:g} g "
                  "from zero and from any mid-scale 2^(n-1) on some axis: the sensor's nominal "
                  "zero is unknown")
