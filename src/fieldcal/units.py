"""Units of the raw sensor columns: the one table every module converts with.

Raw data come in whatever the sensor gives. Physical units have a fixed factor to SI;
``counts`` have a sensitivity that only the calibration finds (and any offset).
"""

from __future__ import annotations

import math

from fieldcal.gravity import STANDARD_GRAVITY_M_S2

#: Raw accelerometer units; ``auto`` guesses from the norm of the static poses.
ACCEL_UNITS = ("m/s^2", "g", "counts")
#: Raw gyroscope units; ``auto`` guesses from the still level and scatter.
GYRO_UNITS = ("rad/s", "deg/s", "counts")
#: Raw magnetometer units, as stated (the fit needs none).
MAG_UNITS = ("uT", "gauss", "mG", "nT", "counts")

#: m/s² per raw unit, for the physical accelerometer units.
ACCEL_M_S2_PER_UNIT = {"m/s^2": 1.0, "g": STANDARD_GRAVITY_M_S2}
#: rad/s per raw unit, for the physical gyroscope units.
GYRO_RAD_S_PER_UNIT = {"rad/s": 1.0, "deg/s": math.pi / 180.0}


def accel_raw_per_m_s2(units: str) -> float | None:
    """Return the raw units per m/s² of a physical accelerometer unit.

    Parameters
    ----------
    units : str
        One of :data:`ACCEL_UNITS`.

    Returns
    -------
    float or None
        1.0 for ``m/s^2``, 1/9.80665 for ``g``; None for ``counts``, whose sensitivity only
        the calibration finds.
    """
    factor = ACCEL_M_S2_PER_UNIT.get(units)
    return None if factor is None else 1.0 / factor


def guess_accel_units(mean_norm: float) -> str:
    """Guess an accelerometer's raw unit from the typical norm of its static readings.

    Real scale errors are a few per cent, so a norm within ±10 % of gravity in a unit is
    that unit; anything else is counts.

    Parameters
    ----------
    mean_norm : float
        The typical norm of the static pose means, raw units.

    Returns
    -------
    str
        ``'m/s^2'``, ``'g'`` or ``'counts'``.
    """
    if 8.8 < mean_norm < 10.8:
        return "m/s^2"
    if 0.9 < mean_norm < 1.1:
        return "g"
    return "counts"
