#!/usr/bin/env python3
"""fieldcal against Magneto 1.4's own solution on a hand-turned 300-sample ICM-20948 point set.

The set is jremington/ICM_20948-AHRS, example_calibration_data/icm_20948_cal_mag.csv (commit
f2a325a): 300 magnetometer readings in raw counts, taken while the board was turned slowly by
hand, in Magneto's input form (three columns, no header). The same folder's cal_mag_1.lis is
Magneto 1.4's session on that file: it rejects 10 samples (|norm − mean| > 2σ) and prints the
bias B and the matrix Ainv below. The repository carries no license, so the file is not in this
project: fetch it yourself and pass its path.

fieldcal runs as a user runs it (`fieldcal calibrate FILE --sensors mag`, outlier rejection on);
both solutions are then judged by the calibrated norm spread (std/mean) on the same samples: all
300, Magneto's kept 290, fieldcal's kept, and the samples both keep.

Usage: python3 bench/magneto_icm20948.py FILE [--out PATH]
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import git_commit

import fieldcal

MAGNETO_B = np.array([-156.70, -52.79, -141.07])
MAGNETO_AINV = np.array([[1.12823, -0.01142, 0.00980],
                         [-0.01142, 1.09539, 0.00927],
                         [0.00980, 0.00927, 1.10625]])
#: 0-based sample numbers cal_mag_1.lis lists as rejected.
MAGNETO_REJECTED = (73, 74, 100, 101, 102, 238, 239, 240, 241, 242)


def spread(calibrated: np.ndarray) -> float:
    norm = np.linalg.norm(calibrated, axis=1)
    return float(norm.std() / norm.mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", type=Path)
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).parent / "results" / "magneto_icm20948.md")
    args = parser.parse_args()
    raw = np.loadtxt(args.file, delimiter=",")
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "mag.cal.json"
        start = time.perf_counter()
        done = subprocess.run(["fieldcal", "calibrate", str(args.file), "--sensors", "mag",
                               "-o", str(target)], capture_output=True, text=True, check=True)
        seconds = time.perf_counter() - start
        result = fieldcal.load(target).mag
    assert result is not None
    dropped = sorted({int(i) for d in result.quality.dropped
                      for i in range(int(d.interval[0]), int(d.interval[1]) + 1)})
    every = np.arange(len(raw))
    sets = {"all": every,
            "Magneto's kept": np.setdiff1d(every, MAGNETO_REJECTED),
            "fieldcal's kept": np.setdiff1d(every, dropped),
            "kept by both": np.setdiff1d(every, [*MAGNETO_REJECTED, *dropped])}
    rows = []
    for name, index in sets.items():
        theirs = spread((raw[index] - MAGNETO_B) @ MAGNETO_AINV.T)
        ours = spread(result.apply(raw[index]))
        rows.append(f"| {name} | {len(index)} | {theirs:.5f} | {ours:.5f} | "
                    f"{100 * (ours / theirs - 1):+.2f} % |")
    commit = git_commit()
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = "\n".join([
        "# fieldcal against Magneto 1.4 on a hand-turned ICM-20948 point set", "",
        f"- date: {now}; code: git {commit}; Python {platform.python_version()}, "
        f"numpy {np.__version__}",
        "- command: `python3 bench/magneto_icm20948.py icm_20948_cal_mag.csv`; data: "
        "jremington/ICM_20948-AHRS example_calibration_data (commit f2a325a, no license: "
        "not in the repo)",
        f"- `fieldcal calibrate FILE --sensors mag`: {seconds:.2f} s whole process; method "
        f"{result.quality.method}, {result.quality.samples} samples kept, dropped "
        f"{', '.join(map(str, dropped)) or 'none'}; spread it reports "
        f"{result.quality.spread:.5f}, held-out blocks {result.quality.cross_validated:.5f}",
        "- Magneto 1.4 (cal_mag_1.lis): rejection at 2σ of the raw norm, 10 samples "
        "rejected, its B and Ainv applied as printed", "",
        "Norm spread (std/mean of the calibrated norm) on the same samples; lower is better.", "",
        "| samples | N | Magneto 1.4 | fieldcal | fieldcal vs Magneto |",
        "|---|---|---|---|---|", *rows, "",
        "fieldcal's summary:", "", "```", done.stdout.strip(), "```", ""])
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
