#!/usr/bin/env python3
"""WMM2025 against IGRF-14 where both are valid, and IGRF-14 against NOAA's WMM2010 test values.

fieldcal takes the magnetometer's reference field from WMM2025 (pygeomag) for 2025.0-2030.0
and from IGRF-14 (pyIGRF14) before (src/fieldcal/geomag.py). This measures what that choice
changes: the two models on a 10° x 15° grid at sea level on one date (total field F,
inclination I, declination D below 70° latitude, where D is well defined), and IGRF-14 at
2010.0 against the WMM2010 test values NOAA/NGDC and BGS published (WMM2010testvalues.pdf).

Usage: python3 bench/geomag_models.py [--year 2026.5]; writes bench/results/geomag_models.md.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from _common import HERE, git_commit
from pygeomag import GeoMag
from pyIGRF14 import igrf_value

#: WMM2010testvalues.pdf: 2010.0, 0 km, (latitude, longitude): X, Y, Z in nT.
WMM2010_TEST = {(80.0, 0.0): (6649.5, -714.6, 54346.2), (0.0, 120.0): (39428.8, 664.9, -11683.8)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--year", type=float, default=2026.5)
    year = parser.parse_args().year
    wmm = GeoMag()
    f_rel, di, dd = [], [], []
    for lat in range(-80, 81, 10):
        for lon in range(-180, 180, 15):
            w = wmm.calculate(glat=float(lat), glon=float(lon), alt=0.0, time=year)
            d, i, *_, f = igrf_value(float(lat), lon % 360.0, 0.0, year)
            f_rel.append(abs(f - w.f) / w.f)
            di.append(abs(i - w.i))
            if abs(lat) < 70:
                dd.append(abs((d - w.d + 180.0) % 360.0 - 180.0))
    lines = [f"# WMM2025 and IGRF-14 (commit {git_commit()})", "",
             f"Grid: latitude -80..80 step 10°, longitude -180..165 step 15°, sea level, "
             f"{year}: {len(f_rel)} points.", "",
             "| quantity | median | max |", "|---|---|---|",
             f"| F, relative | {100 * np.median(f_rel):.3f} % | {100 * np.max(f_rel):.3f} % |",
             f"| I | {np.median(di):.3f}° | {np.max(di):.3f}° |",
             f"| D (below 70° latitude) | {np.median(dd):.3f}° | {np.max(dd):.3f}° |", "",
             "IGRF-14 at 2010.0 against NOAA's WMM2010 test values:", "",
             "| place | F published (nT) | F IGRF-14 (nT) | difference |", "|---|---|---|---|"]
    for (lat, lon), xyz in WMM2010_TEST.items():
        published = math.hypot(*xyz)
        f = igrf_value(lat, lon, 0.0, 2010.0)[-1]
        lines.append(f"| {lat:g}°, {lon:g}° | {published:.1f} | {f:.1f} | "
                     f"{100 * (f - published) / published:+.4f} % |")
    text = "\n".join(lines) + "\n"
    (HERE / "results" / "geomag_models.md").write_text(text, encoding="utf-8")
    print(text, end="")


if __name__ == "__main__":
    main()
