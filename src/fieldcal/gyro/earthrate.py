"""The static gyro bias with the Earth rate's vertical part removed.

:func:`earth_rate_bias` is the static bias with the Earth rate's vertical part, the only part
the accelerometer's 'up' reveals, removed pose by pose.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldcal.errors import InputError, InsufficientDataError
from fieldcal.gyro.rotation import _unit
from fieldcal.stats import median

#: Earth's rotation rate, rad/s (WGS 84).
EARTH_RATE_RAD_S = 7.292115e-5


def _latitude(latitude_deg: float) -> float:
    latitude = float(latitude_deg)
    if not (math.isfinite(latitude) and -90.0 <= latitude <= 90.0):
        raise InputError(f"Expected a latitude in [-90, 90] degrees, got {latitude_deg!r}.")
    return latitude


# -- Earth rate in the static bias ---------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EarthRateBias:
    """The gyro bias from static holds with the known (vertical) part of the Earth rate removed.

    Attributes
    ----------
    bias : numpy.ndarray, shape (3,)
        Raw units: the sample-weighted mean of the pose means less ``removed``.
    sigma : numpy.ndarray, shape (3,)
        1σ, raw units: ``noise_sigma`` and ``heading_sigma`` in quadrature.
    noise_sigma : numpy.ndarray, shape (3,)
        The white-noise part, raw units (robust within-hold scatter over √samples).
    heading_sigma : numpy.ndarray, shape (3,)
        The part of the horizontal Earth rate left in the average when the headings are
        independent and uniform, raw units (see :func:`earth_rate_bias`).
    removed : numpy.ndarray, shape (N, 3)
        Vertical Earth rate taken from each pose's mean, raw units.
    remainder_bound_rad_s : float
        ``Ω cos φ``, rad/s: the norm of what is left in each pose, and the most that can be
        left in their average (all headings alike).
    n_samples : int
        Still samples used.
    """

    bias: np.ndarray
    sigma: np.ndarray
    noise_sigma: np.ndarray
    heading_sigma: np.ndarray
    removed: np.ndarray
    remainder_bound_rad_s: float
    n_samples: int


def _distortion(raw_per_rad_s: float | np.ndarray) -> np.ndarray:
    d = np.asarray(raw_per_rad_s, dtype=float)
    d = d * np.eye(3) if d.ndim == 0 else d
    if d.shape != (3, 3) or not np.all(np.isfinite(d)) or abs(np.linalg.det(d)) == 0:
        raise InputError(f"Expected a sensitivity (raw units per rad/s) or an invertible 3×3 "
                         f"matrix D, got {raw_per_rad_s!r}.")
    return d


def vertical_earth_rate(up: np.ndarray, latitude_deg: float) -> np.ndarray:
    """Return the Earth rate along each pose's 'up', platform frame, rad/s, shape (N, 3).

    ``Ω sin φ · û``: all the accelerometer's gravity direction tells of the Earth rate. The
    rest, ``Ω cos φ`` towards north, lies in the horizontal plane at the unknown heading.

    Parameters
    ----------
    up : numpy.ndarray, shape (N, 3) or (3,)
        'Up' (specific-force direction at rest) of each pose, platform frame, any norm.
    latitude_deg : float
        Geodetic latitude, degrees.
    """
    u = np.asarray(up, dtype=float).reshape(-1, 3)
    norms = np.linalg.norm(u, axis=1, keepdims=True)
    if not (np.all(np.isfinite(norms)) and np.all(norms > 0)):
        raise InputError("Expected non-zero finite 'up' directions.")
    vertical = EARTH_RATE_RAD_S * math.sin(math.radians(_latitude(latitude_deg))) * u / norms
    return np.asarray(vertical)


def remove_vertical_earth_rate(means_raw: np.ndarray, up: np.ndarray, latitude_deg: float, *,
                               raw_per_rad_s: float | np.ndarray = 1.0) -> np.ndarray:
    """Pose means with their vertical Earth rate taken out, raw units, shape (N, 3).

    What remains of the Earth rate in each is ``D·h_i``, ``h_i`` horizontal with
    ``|h_i| = Ω cos φ`` exactly (to the error of 'up').

    Parameters
    ----------
    means_raw : numpy.ndarray, shape (N, 3)
        Gyro pose means, raw units.
    up : numpy.ndarray, shape (N, 3)
        'Up' of each pose, accelerometer platform frame.
    latitude_deg : float
        Degrees.
    raw_per_rad_s : float or numpy.ndarray, shape (3, 3)
        The gyro's sensitivity: nominal (1 for rad/s, 180/π for deg/s), or ``D = M⁻¹`` of a
        fit (raw units per rad/s, platform frame in); its error scales only the small
        correction (1 % of 7e-5 rad/s for a 1 % scale error).
    """
    means = np.asarray(means_raw, dtype=float)
    vertical = vertical_earth_rate(up, latitude_deg)
    if means.shape != vertical.shape:
        raise InputError(f"Expected one 'up' per pose mean, got {vertical.shape} and "
                         f"{means.shape}.")
    return np.asarray(means - vertical @ _distortion(raw_per_rad_s).T)


def earth_rate_bias(holds_gyro_raw: Sequence[np.ndarray], up: np.ndarray, latitude_deg: float,
                    *, raw_per_rad_s: float | np.ndarray = 1.0) -> EarthRateBias:
    """Estimate the gyro bias from static holds, the vertical Earth rate removed pose by pose.

    Each hold's mean (of the samples within 4 robust standard deviations of its median) less
    :func:`vertical_earth_rate`, averaged weighted by the samples. What is left is the
    horizontal Earth rate, ``Ω cos φ`` in every pose towards north, which the heading turns:

    - in one pose, or in poses of one heading (turned about the north axis only), all of
      ``Ω cos φ`` stays: 5.2e-5 rad/s at 45°;
    - two poses of one 'up' and opposite headings cancel it;
    - independent uniform headings leave a random remainder of covariance
      ``(Ω cos φ)²/2·(I − ûᵢûᵢᵀ)`` per pose, averaged with the weights:
      ``heading_sigma``, about ``Ω cos φ/√(3N)`` per axis for N equal well-spread poses.

    ``sigma`` counts it as noise. Headings that follow each other (small turns about the
    vertical between poses) are not independent and leave more than ``heading_sigma``, up to
    ``Ω cos φ`` (on the simulator's ±90° yaw per move, errors over 1σ spread 1.4); a bias wanted
    below it needs the headings (a magnetometer) or a rate-norm fit.

    Parameters
    ----------
    holds_gyro_raw : sequence of numpy.ndarray, each shape (N_j, 3)
        Raw gyro readings of each static hold, raw units; one 'up' per hold.
    up : numpy.ndarray, shape (P, 3)
        'Up' of each hold, accelerometer platform frame.
    latitude_deg : float
        Degrees.
    raw_per_rad_s : float or numpy.ndarray, shape (3, 3)
        As for :func:`remove_vertical_earth_rate`.

    Returns
    -------
    EarthRateBias

    Raises
    ------
    InsufficientDataError
        No still samples.
    InputError
        Not one 'up' per hold, or non-finite readings.
    """
    holds = [np.asarray(h, dtype=float).reshape(-1, 3) for h in holds_gyro_raw]
    ups = np.asarray(up, dtype=float).reshape(-1, 3)
    if len(ups) != len(holds):
        raise InputError(f"Expected one 'up' per hold, got {len(ups)} for {len(holds)} holds.")
    keep = [i for i, h in enumerate(holds) if len(h)]
    if not keep:
        raise InsufficientDataError("No still gyro samples for the bias; record at least one "
                                    "static hold.")
    holds, ups = [holds[i] for i in keep], ups[keep]
    if not all(np.all(np.isfinite(h)) for h in holds):
        raise InputError("Expected finite gyro readings in the static holds.")
    d = _distortion(raw_per_rad_s)
    centres = [median(h, axis=0) for h in holds]
    deviations = np.concatenate([h - c for h, c in zip(holds, centres, strict=True)])
    noise = 1.4826 * median(np.abs(deviations), axis=0)
    means = np.empty((len(holds), 3))
    counts = np.empty((len(holds), 3))
    for i, (h, c) in enumerate(zip(holds, centres, strict=True)):
        kept = (np.abs(h - c) <= np.maximum(4.0 * noise, 1e-300)) | (h == c)
        counts[i] = kept.sum(axis=0)
        means[i] = np.where(kept, h, 0.0).sum(axis=0) / counts[i]
    removed = vertical_earth_rate(ups, latitude_deg) @ d.T
    weights = counts / counts.sum(axis=0)
    bias = np.sum(weights * (means - removed), axis=0)
    horizontal = EARTH_RATE_RAD_S * math.cos(math.radians(latitude_deg))
    u = _unit(ups)
    plane = np.eye(3) - u[:, :, None] * u[:, None, :]
    # Per axis a: Var = Σ w_ia² (D·(Ω cos φ)²/2·(I − ûûᵀ)·Dᵀ)_aa.
    per_pose = horizontal**2 / 2 * np.einsum("aj,njk,ak->na", d, plane, d)
    heading_sigma = np.sqrt(np.sum(weights**2 * per_pose, axis=0))
    noise_sigma = noise / np.sqrt(counts.sum(axis=0))
    return EarthRateBias(bias=bias, sigma=np.hypot(noise_sigma, heading_sigma),
                         noise_sigma=noise_sigma, heading_sigma=heading_sigma,
                         removed=removed, remainder_bound_rad_s=horizontal,
                         n_samples=int(sum(len(h) for h in holds)))
