"""The accelerometer's raw unit and its coverage summary, shared by held poses and point sets.

Both of the accelerometer's paths (:mod:`~fieldcal.pipeline.accel`, held poses, and
:mod:`~fieldcal.pipeline.points`, point sets) read their raw unit and what reads the norm
before calibration here, and turn their coverage into the result's summary.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fieldcal import coverage, stats, units
from fieldcal.calibration import CoverageSummary
from fieldcal.errors import InputError, option
from fieldcal.gravity import STANDARD_GRAVITY_M_S2

#: Above this cond(H) a forced fit returns noise for some parameters and may not converge
#: (faces alone leave the angles unobserved at cond ~ 4000): --force is not suggested.
FORCE_HELPS_BELOW = 1000.0


class RawScale(NamedTuple):
    """The raw unit of an accelerometer and what reads its norm before calibration."""

    units: str
    raw_per_m_s2: float | None  #: when the unit is physical
    nominal_per_m_s2: float | None  #: counts: a standard sensitivity, when one fits
    nominal_zero: float  #: counts: the zero (0 or mid-scale) of that reading
    before_unavailable: str  #: why there is no "before" figure ('' when there is)

    def norm_error(self, raw: np.ndarray, gravity: float) -> np.ndarray | None:
        """Give the norm error before calibration, read at the nominal zero and sensitivity.

        Parameters
        ----------
        raw : numpy.ndarray, shape (N, 3)
            Raw accelerometer readings, sensor frame.
        gravity : float
            The reference norm, m/s².

        Returns
        -------
        numpy.ndarray, shape (N,), or None
            m/s²; None without a scale (counts whose sensitivity no standard one fits).
        """
        per_m_s2 = self.raw_per_m_s2 if self.raw_per_m_s2 is not None else self.nominal_per_m_s2
        if per_m_s2 is None:
            return None
        error: np.ndarray = np.linalg.norm(raw - self.nominal_zero, axis=1) / per_m_s2 - gravity
        return error


def raw_scale(means: np.ndarray, judged: coverage.Coverage, raw_units: str,
              gravity: float) -> RawScale:
    """Find the accelerometer's raw unit and what reads its norm before calibration.

    Parameters
    ----------
    means : numpy.ndarray, shape (N, 3)
        Raw readings (pose means or point-set rows), sensor frame.
    judged : coverage.Coverage
        Their coverage, whose centre gives a counts sensor's nominal zero.
    raw_units : str
        The unit as stated, or 'auto' to guess it from the median norm.
    gravity : float
        The reference norm, m/s².

    Returns
    -------
    RawScale

    Raises
    ------
    InputError
        A physical unit whose readings are far (over 20 %) from gravity.
    """
    if raw_units == "auto":
        raw_units = units.guess_accel_units(float(stats.median(np.linalg.norm(means, axis=1))))
    raw_per_m_s2 = units.accel_raw_per_m_s2(raw_units)
    if raw_per_m_s2 is not None:
        _check_gravity_level(means, raw_per_m_s2, gravity, raw_units)
        return RawScale(raw_units, raw_per_m_s2, None, 0.0, "")
    nominal_per_m_s2, zero = None, 0.0
    counts_per_g, unavailable = coverage.standard_sensitivity(
        float(stats.median(judged.centre.distances(means))))
    if counts_per_g is not None:
        found, unavailable = coverage.nominal_zero(judged.centre.point, counts_per_g)
        if found is not None:
            nominal_per_m_s2, zero = counts_per_g / STANDARD_GRAVITY_M_S2, found
    return RawScale(raw_units, None, nominal_per_m_s2, zero, unavailable)


def _check_gravity_level(means: np.ndarray, raw_per_m_s2: float, gravity: float,
                         raw_units: str) -> None:
    level = float(stats.median(np.linalg.norm(means, axis=1))) / raw_per_m_s2
    # Scale errors of real sensors are a few per cent; 20 % off means a wrong unit or range.
    if not 0.8 * gravity < level < 1.2 * gravity:
        raise InputError(
            f"The static poses read {level:.3g} m/s^2 in {raw_units}, far from gravity "
            f"({gravity:.5g}): wrong {option('accel_units')}, or the device was not at rest.")


def coverage_summary(cov: coverage.Coverage) -> CoverageSummary:
    """Summarise a coverage assessment for the result.

    Parameters
    ----------
    cov : coverage.Coverage

    Returns
    -------
    CoverageSummary
    """
    return CoverageSummary(poses=cov.poses, condition_number=cov.condition_number,
                           verdict=cov.verdict.value, octants=cov.octants,
                           advice=tuple(cov.advice), reasons=tuple(cov.reasons))
