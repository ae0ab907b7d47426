"""Local gravity from WGS84 normal gravity (NIMA TR8350.2, eq. 4-1 and 4-3)."""

from __future__ import annotations

import math

from fieldcal.errors import InputError, option

STANDARD_GRAVITY_M_S2 = 9.80665

_EQUATOR_M_S2 = 9.7803253359  # normal gravity at the equator
_SOMIGLIANA_K = 0.00193185265241
_E2 = 0.00669437999013  # first eccentricity squared
_A_M = 6378137.0  # semi-major axis
_F = 1.0 / 298.257223563  # flattening
_M = 0.00344978650684  # ω²a²b/GM


def normal_gravity(latitude_deg: float, altitude_m: float = 0.0) -> float:
    """Return WGS84 normal gravity at a geodetic latitude and ellipsoidal height.

    Somigliana's closed formula on the ellipsoid, then the second-order free-air term.
    Accuracy against real gravity is ~1e-4 relative (local anomalies are not modelled).

    Parameters
    ----------
    latitude_deg : float
        Geodetic latitude, degrees in [−90, 90].
    altitude_m : float, optional
        Height above the WGS84 ellipsoid, metres in [−1000, 50000].

    Returns
    -------
    float
        The magnitude of gravity, m/s².

    Raises
    ------
    InputError
        For a latitude or altitude out of range.

    Examples
    --------
    >>> round(normal_gravity(45.0), 6)
    9.806198
    >>> round(normal_gravity(0.0, 1000.0), 5)
    9.77724
    """
    if not -90.0 <= latitude_deg <= 90.0:
        raise InputError(f"Latitude must be within -90..90 degrees, got {latitude_deg}.")
    if not -1000.0 <= altitude_m <= 50000.0:
        raise InputError(f"Altitude must be within -1000..50000 m, got {altitude_m}.")
    s2 = math.sin(math.radians(latitude_deg)) ** 2
    on_ellipsoid = _EQUATOR_M_S2 * (1 + _SOMIGLIANA_K * s2) / math.sqrt(1 - _E2 * s2)
    free_air = 1 - 2 / _A_M * (1 + _F + _M - 2 * _F * s2) * altitude_m + 3 * altitude_m**2 / _A_M**2
    return on_ellipsoid * free_air


def check_gravity(gravity_m_s2: float) -> float:
    """Refuse gravity values no place on Earth has (9.76..9.84 m/s², with margin).

    Parameters
    ----------
    gravity_m_s2 : float
        Local gravity, m/s².

    Returns
    -------
    float
        ``gravity_m_s2``, unchanged.

    Raises
    ------
    InputError
        Outside 9.7..9.9 m/s², or not finite.
    """
    if not (math.isfinite(gravity_m_s2) and 9.7 <= gravity_m_s2 <= 9.9):
        raise InputError(f"Gravity {gravity_m_s2} m/s^2 is impossible on Earth: give a value "
                         f"between 9.7 and 9.9 or give {option('latitude')}.")
    return gravity_m_s2


def local_gravity(gravity_m_s2: float | None = None, latitude_deg: float | None = None,
                  altitude_m: float | None = None) -> float:
    """Choose local gravity: as given, or from latitude and altitude, or standard gravity.

    Given together, the gravity is used as given and the latitude serves only what needs it
    besides gravity (the Earth rate of a gyro calibration); it is still checked.

    Parameters
    ----------
    gravity_m_s2 : float, optional
        Local gravity, m/s², as measured or known.
    latitude_deg : float, optional
        Geodetic latitude, degrees, for :func:`normal_gravity`.
    altitude_m : float, optional
        Height above the WGS84 ellipsoid, metres; needs ``latitude_deg``.

    Returns
    -------
    float
        Gravity, m/s²: :data:`STANDARD_GRAVITY_M_S2` when nothing is given.

    Raises
    ------
    InputError
        An altitude without a latitude, or a value out of range.
    """
    if altitude_m is not None and latitude_deg is None:
        raise InputError(f"{option('altitude')} needs {option('latitude')}.")
    if latitude_deg is not None:
        normal = normal_gravity(latitude_deg, altitude_m or 0.0)
        return normal if gravity_m_s2 is None else check_gravity(gravity_m_s2)
    return check_gravity(gravity_m_s2 if gravity_m_s2 is not None else STANDARD_GRAVITY_M_S2)
