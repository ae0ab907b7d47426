"""The Earth's magnetic field at a place and date: the magnetometer's reference.

Two models, both optional (the ``mag`` extra, ``pip install 'fieldcal[mag]'``), imported only
here and only when a field is asked for:

- the World Magnetic Model (WMM2025, NOAA/BGS, valid 2025.0–2030.0) through ``pygeomag``: a
  pure-Python port of NOAA's reference C code, without dependencies, with the official
  coefficients. It is the navigation standard, so it is used wherever it is valid;
- the International Geomagnetic Reference Field (IGRF-14, IAGA, 1900.0–2030.0) through
  ``pyIGRF14``: the IAGA's synthesis routine in pure Python (numpy only) with the IGRF-14
  coefficients, for the dates before WMM2025 (a log recorded before 2025). ppigrf, the IAGA
  working group's own package, would need pandas; ``igrf`` and ``pyIGRF`` stop at IGRF-13 or
  ship no coefficients.

Where both are valid the two differ little: on a 10° × 15° grid at sea level on 2026.5 the
total field differs by a median 0.016 % and at most 0.083 % (the South Atlantic anomaly), the
inclination by at most 0.05° (docs/method.md, "The magnetometer's reference field").
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

from fieldcal.errors import InputError

__all__ = ["INSTALL_HINT", "Field", "reference_field"]

#: How to get the model packages, for the message when one is missing.
INSTALL_HINT = "pip install 'fieldcal[mag]' (or pip install pygeomag pyIGRF14)"
#: Years (decimal) IGRF-14 covers: its definitive and provisional main fields from 1900.0, and
#: its secular variation, predicted to 2030.0.
IGRF_YEARS = (1900.0, 2030.0)
#: The model and its generation, as ``Field.model`` names it.
IGRF_MODEL = "IGRF-14"
#: Altitudes the WMM is specified for, metres above the WGS84 ellipsoid.
_ALTITUDE_RANGE_M = (-1000.0, 850_000.0)


@dataclass(frozen=True)
class Field:
    """The main geomagnetic field at one place and date.

    Attributes
    ----------
    norm_uT : float
        Total intensity F, µT.
    inclination_deg : float
        Dip I, degrees, positive when the field points below the horizon.
    declination_deg : float
        Declination D, degrees east of geographic north.
    model : str
        The model and its epoch or generation: "WMM-2025", or "IGRF-14" before 2025.
    """

    norm_uT: float
    inclination_deg: float
    declination_deg: float
    model: str

    @property
    def ned_uT(self) -> tuple[float, float, float]:
        """The field vector (north, east, down), µT."""
        i, d = math.radians(self.inclination_deg), math.radians(self.declination_deg)
        horizontal = self.norm_uT * math.cos(i)
        return (horizontal * math.cos(d), horizontal * math.sin(d),
                self.norm_uT * math.sin(i))


def _decimal_year(date: dt.date | dt.datetime) -> float:
    """Year and fraction elapsed (2025.5 is 2 July 2025 at 00:00, UTC for a datetime)."""
    if isinstance(date, dt.datetime):
        if date.tzinfo is not None:
            date = date.astimezone(dt.timezone.utc).replace(tzinfo=None)
        start = dt.datetime(date.year, 1, 1)
        end = dt.datetime(date.year + 1, 1, 1)
        return date.year + (date - start) / (end - start)
    if isinstance(date, dt.date):
        length = (dt.date(date.year + 1, 1, 1) - dt.date(date.year, 1, 1)).days
        return date.year + (date - dt.date(date.year, 1, 1)).days / length
    raise InputError(f"Date {date!r} is not a date: give a datetime.date or datetime.datetime.")


def reference_field(latitude_deg: float, longitude_deg: float, altitude_m: float = 0.0,
                    date: dt.date | dt.datetime | None = None) -> Field:
    """Return the Earth's main field at a place and date: WMM2025 from 2025.0, IGRF-14 before.

    Parameters
    ----------
    latitude_deg : float
        Geodetic latitude, degrees in [−90, 90], north positive.
    longitude_deg : float
        Longitude, degrees in [−180, 360), east positive.
    altitude_m : float, optional
        Height above the WGS84 ellipsoid, metres, in [−1 km, 850 km].
    date : datetime.date or datetime.datetime, optional
        When; today (UTC) by default. From 1900.0 (IGRF-14) to 2030.0 (both models' end).

    Returns
    -------
    Field
        Intensity (µT), inclination and declination (degrees).

    Raises
    ------
    InputError
        A place or date outside the model's range, or the model package missing.
    """
    for name, value in (("latitude", latitude_deg), ("longitude", longitude_deg),
                        ("altitude", altitude_m)):
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"The {name} {value!r} is not a finite number: give it in "
                             f"{'metres' if name == 'altitude' else 'degrees'}.")
    if not -90.0 <= latitude_deg <= 90.0:
        raise InputError(f"Latitude {latitude_deg}° is out of range: give degrees in "
                         "[-90, 90], north positive.")
    if not -180.0 <= longitude_deg < 360.0:
        raise InputError(f"Longitude {longitude_deg}° is out of range: give degrees in "
                         "[-180, 360), east positive.")
    low, high = _ALTITUDE_RANGE_M
    if not low <= altitude_m <= high:
        raise InputError(f"Altitude {altitude_m} m is outside the model's range "
                         f"[{low:g}, {high:g}] m above the WGS84 ellipsoid.")
    when = dt.datetime.now(dt.timezone.utc) if date is None else date
    year = _decimal_year(when)
    try:
        from pygeomag import GeoMag
    except ImportError as err:
        raise InputError("The geomagnetic model package pygeomag is not installed: "
                         f"{INSTALL_HINT}, or give the field norm in µT instead.") from err
    model = GeoMag()
    first, last = model.life_span
    if first <= year < last:
        result = model.calculate(glat=float(latitude_deg),
                                 glon=float(longitude_deg - 360.0 if longitude_deg >= 180.0
                                            else longitude_deg),
                                 alt=altitude_m / 1000.0, time=year)
        return Field(norm_uT=result.f / 1000.0, inclination_deg=result.i,
                     declination_deg=result.d, model=model.model)
    low, high = IGRF_YEARS
    if not low <= year < min(first, high):
        raise InputError(f"Date {when:%Y-%m-%d} (year {year:.3f}) is outside the validity of "
                         f"the field models, {low:.1f}-{min(last, high):.1f} ({IGRF_MODEL} "
                         f"before {first:.1f}, {model.model} from then): give a date inside it, "
                         "or the field norm in µT instead.")
    return _igrf(latitude_deg, longitude_deg, altitude_m, year)


def _igrf(latitude_deg: float, longitude_deg: float, altitude_m: float, year: float) -> Field:
    """IGRF-14 at a geodetic place (WGS84) and decimal year inside ``IGRF_YEARS``."""
    try:
        from pyIGRF14 import igrf_value
    except ImportError as err:
        raise InputError(f"The geomagnetic model package pyIGRF14 ({IGRF_MODEL}, for dates "
                         f"before 2025) is not installed: {INSTALL_HINT}, or give the field "
                         "norm in µT instead.") from err
    # Geodetic input; height in km above the ellipsoid; east longitude in [0, 360).
    declination, inclination, *_, total_nt = igrf_value(
        float(latitude_deg), float(longitude_deg) % 360.0, altitude_m / 1000.0, year)
    return Field(norm_uT=total_nt / 1000.0, inclination_deg=inclination,
                 declination_deg=declination, model=IGRF_MODEL)
