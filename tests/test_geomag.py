"""Tests of fieldcal.geomag against NOAA's published WMM2025 and WMM2010 test values."""

from __future__ import annotations

import builtins
import datetime as dt
import math
import subprocess
import sys

import pytest

from fieldcal.errors import InputError
from fieldcal.geomag import Field, reference_field


@pytest.mark.parametrize("when,altitude_km,lat,lon,f_nt,d_deg,i_deg", [
    # Rows of WMM2025_TestValues.txt, shipped by NOAA NCEI with the WMM2025 coefficients
    # (WMM2025COF.zip): decimal year, height above the ellipsoid (km), latitude, longitude,
    # then F (nT), D and I (degrees).
    (dt.date(2025, 1, 1), 28.0, 89.0, -121.0, 56214.419888, -99.7746, 88.46658),
    (dt.date(2025, 1, 1), 65.0, 43.0, 93.0, 55626.621348, 0.496358, 64.09661),
])
def test_published_wmm2025_values(when: dt.date, altitude_km: float, lat: float, lon: float,
                                  f_nt: float, d_deg: float, i_deg: float) -> None:
    field = reference_field(lat, lon, altitude_km * 1000.0, when)
    assert field.model == "WMM-2025"
    assert field.norm_uT == pytest.approx(f_nt / 1000.0, abs=1e-5)
    assert field.declination_deg == pytest.approx(d_deg, abs=1e-4)
    assert field.inclination_deg == pytest.approx(i_deg, abs=1e-5)


def test_secular_variation_follows_the_date() -> None:
    # The same file: 2025.5 (2 July 2025, 12:00), 63 km, 26 N 81 E has X = 34802.613433 nT.
    field = reference_field(26.0, 81.0, 63_000.0, dt.datetime(2025, 7, 2, 12))
    assert field.ned_uT[0] == pytest.approx(34.802613433, abs=1e-6)
    north, east, down = field.ned_uT
    assert math.hypot(north, east, down) == pytest.approx(field.norm_uT, rel=1e-12)


def test_datetime_longitude_east_and_default_date() -> None:
    noon = dt.datetime(2026, 3, 1, 12, tzinfo=dt.timezone(dt.timedelta(hours=2)))
    west = reference_field(48.0, -122.0, 0.0, noon)
    assert reference_field(48.0, 238.0, 0.0, noon) == west
    assert 20.0 < reference_field(0.0, 0.0).norm_uT < 70.0  # today, inside 2025-2030 here
    assert isinstance(west, Field)


@pytest.mark.parametrize("args,words", [
    ((91.0, 0.0), "Latitude 91.0° is out of range"),
    ((45.0, 400.0), "Longitude 400.0° is out of range"),
    ((45.0, 0.0, 2e6), "Altitude 2000000.0 m is outside"),
    ((math.nan, 0.0), "latitude nan is not a finite number"),
    ((45.0, 0.0, 0.0, dt.date(1899, 12, 31)),
     r"Date 1899-12-31 \(year 1899.997\) is outside the validity of the field models, "
     r"1900.0-2030.0 \(IGRF-14 before 2025.0, WMM-2025 from then\): give a date inside it, or "
     "the field norm in µT instead."),
    ((45.0, 0.0, 0.0, dt.date(2030, 1, 1)), "outside the validity of the field models"),
    ((45.0, 0.0, 0.0, "2026-01-01"), "is not a date"),
])
def test_invalid_inputs_say_what_is_wrong(args: tuple, words: str) -> None:
    with pytest.raises(InputError, match=words) as info:
        reference_field(*args)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("lat,lon,north_nt,east_nt,down_nt", [
    # NOAA/NGDC and BGS, WMM2010testvalues.pdf (published with the WMM2010 coefficients): 2010.0,
    # height 0 km above the ellipsoid, X, Y, Z in nT. IGRF-14's DGRF-2010 is a different model
    # of the same field: its total intensity agrees within 0.1 %.
    (80.0, 0.0, 6649.5, -714.6, 54346.2),
    (0.0, 120.0, 39428.8, 664.9, -11683.8),
])
def test_dates_before_2025_take_igrf(lat: float, lon: float, north_nt: float, east_nt: float,
                                     down_nt: float) -> None:
    field = reference_field(lat, lon, 0.0, dt.date(2010, 1, 1))
    assert field.model == "IGRF-14"
    assert field.norm_uT == pytest.approx(math.hypot(north_nt, east_nt, down_nt) / 1000.0,
                                          rel=1e-3)
    assert field.ned_uT == pytest.approx((north_nt / 1e3, east_nt / 1e3, down_nt / 1e3),
                                         abs=0.05)


def test_the_models_meet_at_2025() -> None:
    before = reference_field(45.0, 7.0, 0.0, dt.datetime(2024, 12, 31, 23))
    after = reference_field(45.0, 7.0, 0.0, dt.date(2025, 1, 1))
    assert (before.model, after.model) == ("IGRF-14", "WMM-2025")
    assert before.norm_uT == pytest.approx(after.norm_uT, rel=1e-3)
    assert reference_field(-90.0, 0.0, 0.0, dt.date(1900, 1, 1)).model == "IGRF-14"


def test_missing_package_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_pygeomag(name: str, *args: object, **kwargs: object) -> object:
        if name.startswith("pygeomag"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "pygeomag", raising=False)
    monkeypatch.setattr(builtins, "__import__", no_pygeomag)
    with pytest.raises(InputError, match=r"pip install 'fieldcal\[mag\]'"):
        reference_field(45.0, 0.0, 0.0, dt.date(2026, 1, 1))


def test_imported_lazily() -> None:
    code = ("import fieldcal.geomag, sys; "
            "print('pygeomag' in sys.modules or 'pyIGRF14' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_missing_igrf_package_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_igrf(name: str, *args: object, **kwargs: object) -> object:
        if name.startswith("pyIGRF14"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "pyIGRF14", raising=False)
    monkeypatch.setattr(builtins, "__import__", no_igrf)
    with pytest.raises(InputError, match=r"pyIGRF14 \(IGRF-14, for dates before 2025\) is not "
                                         r"installed: pip install 'fieldcal\[mag\]'"):
        reference_field(45.0, 0.0, 0.0, dt.date(2010, 1, 1))
    assert reference_field(45.0, 0.0, 0.0, dt.date(2026, 1, 1)).model == "WMM-2025"
