"""The Earth's magnetic field at a place and date: the magnetometer's reference.

The World Magnetic Model (WMM2025, NOAA/BGS, valid 2025.0–2030.0) through ``pygeomag``: a
pure-Python port of NOAA's reference C code, without dependencies, that ships the official
coefficients (250 kB); ppigrf (IGRF) needs pandas, NOAA's own wmm-calculator needs a 3 MB
geomaglib. It is an optional extra (``pip install 'fieldcal[mag]'``), imported only here and
only when a field is asked for.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

from fieldcal.errors import InputError

__all__ = ["INSTALL_HINT", "Field", "reference_field"]

#: How to get the model package, for the message when it is missing.
INSTALL_HINT = "pip install 'fieldcal[mag]' (or pip install pygeomag)"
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
        The model and its epoch, e.g. "WMM-2025".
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
    """The WMM2025 field at a place and date.

    Parameters
    ----------
    latitude_deg : float
        Geodetic latitude, degrees in [−90, 90], north positive.
    longitude_deg : float
        Longitude, degrees in [−180, 360), east positive.
    altitude_m : float, optional
        Height above the WGS84 ellipsoid, metres, in [−1 km, 850 km].
    date : datetime.date or datetime.datetime, optional
        When; today (UTC) by default. It must lie in the model's validity, 2025.0–2030.0.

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
    if not first <= year < last:
        raise InputError(f"Date {when:%Y-%m-%d} (year {year:.2f}) is outside the validity of "
                         f"{model.model}, {first:.1f}-{last:.1f}: give a date inside it, or "
                         "the field norm in µT instead.")
    result = model.calculate(glat=float(latitude_deg),
                             glon=float(longitude_deg - 360.0 if longitude_deg >= 180.0
                                        else longitude_deg),
                             alt=altitude_m / 1000.0, time=year)
    return Field(norm_uT=result.f / 1000.0, inclination_deg=result.i,
                 declination_deg=result.d, model=model.model)
