#!/usr/bin/env python3
"""`fieldcal calibrate` on the real magnetometer sets, as a user runs it.

Each set goes through the console script in a subprocess (the `fieldcal` next to this Python,
else the one on PATH), with the options a user would need and nothing else; the table has the
wall time of the whole command, the exit status, the magnetometer's fit method, its norm spread
fitted and over held-out blocks, the coverage verdict, the dip angle and its scatter where an
accelerometer fixes the frame, and where that frame's gravity came from. On qmc5883l the file's
calibration is also applied to the samples after the 60 s rest, the samples the other tools
were measured on (their authors' parameters: 0.059475 there, bench/results/mag_real.md).

furbrain_mag_grav (JSON shot lists) has no reader: bench/mag_real.py covers it.

Usage: python3 bench/mag_cli.py [--data ../shared/data] [--out bench/results/mag_cli.md]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import git_commit, shared_data

#: (name, path under the data folder, options, rows to skip before the tumble, or None)
SETS = [
    ("qmc5883l noisy", "qmc5883l_mag/noisy_raw_data.csv", [], 3000),
    ("qmc5883l filtered", "qmc5883l_mag/filtered_raw_data.csv", [], 3000),
    ("bazhin_mag (headerless)", "bazhin_mag/mag_out.txt", ["--sensors", "mag"], None),
    ("ck_accmag acc_mag_log (untimed point set)", "ck_accmag/acc_mag_log.csv", [], None),
    ("ck_accmag acc_mag_log, --rate 100 (a timed tumble)", "ck_accmag/acc_mag_log.csv",
     ["--rate", "100"], None),
    ("mpu6050_hmc5883l full-sphere (MATLAB v7.3 folder)", "mpu6050_hmc5883l/set-2/full-sphere",
     [], None),
]


def console_script() -> str:
    here = Path(sys.executable).parent / "fieldcal"
    found = str(here) if here.exists() else shutil.which("fieldcal")
    if found is None:
        raise SystemExit("no fieldcal console script: pip install -e . first")
    return found


def gravity_source(stderr: str, doc: dict) -> str:
    if "gravity from a point-set fit" in stderr:
        return "point-set fit of the quiet accel rows"
    if "gravity from the raw accelerometer" in stderr:
        return "raw accel directions"
    if doc["sensors"]["mag"]["frame"] == "accel-platform":
        return "the calibrated accel"
    return "– (symmetric)"


def qmc_tumble_spread(data: Path, relative: str, skip: int, mag: dict) -> float:
    raw = np.loadtxt(data / relative, delimiter=",", skiprows=3)[skip:]
    m, b = np.array(mag["correction"]["matrix"]), np.array(mag["correction"]["offset"])
    n = np.linalg.norm((raw - b) @ m.T, axis=1)
    return float(np.std(n) / np.mean(n))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parent
    parser.add_argument("--data", help="the real recordings (default: the team's shared/data)")
    parser.add_argument("--out", default=str(here / "results" / "mag_cli.md"))
    args = parser.parse_args()
    data = shared_data(args.data)
    script = console_script()
    commit = git_commit()
    version = subprocess.run([script, "--version"], capture_output=True, text=True).stdout
    lines = ["# `fieldcal calibrate` on the real magnetometer sets", "",
             f"- date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; code: git "
             f"{commit}; {version.strip()}; Python {platform.python_version()}, "
             f"{platform.machine()}",
             "- command: `python3 bench/mag_cli.py` (each set: `fieldcal calibrate SET -o "
             "OUT.json [options]` in a subprocess; wall time of the whole command, start-up and "
             "reading included; best of 3)", "",
             *__doc__.split("\n\n")[1:3], "",
             "| set | options | exit | wall (s) | method | samples | spread fitted | "
             "held-out | coverage | dip (°) ± scatter | frame's gravity |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    extra = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, relative, options, skip in SETS:
            out = Path(tmp) / "out.cal.json"
            walls = []
            for _ in range(3):
                out.unlink(missing_ok=True)
                start = time.perf_counter()
                done = subprocess.run([script, "calibrate", str(data / relative), "-o",
                                       str(out), *options], capture_output=True, text=True)
                walls.append(time.perf_counter() - start)
            shown = " ".join(options) or "–"
            if done.returncode != 0:
                lines.append(f"| {name} | {shown} | {done.returncode} | {min(walls):.2f} | "
                             f"{done.stderr.strip()} |||||||")
                continue
            doc = json.loads(out.read_text())
            mag = doc["sensors"]["mag"]
            q = mag["quality"]
            dip = q.get("dip")
            dip_text = "–" if not dip else f"{dip['angle_deg']:.2f} ± {dip['scatter_deg']:.2f}"
            held = q["spread"]["cross_validated"]
            lines.append(
                f"| {name} | {shown} | 0 | {min(walls):.2f} | {q['method']} | {q['samples']} "
                f"| {q['spread']['fitted']:.5f} | {'–' if held is None else f'{held:.5f}'} "
                f"| {q['coverage']['verdict']}, {100 * q['coverage']['share']:.0f} % "
                f"| {dip_text} | {gravity_source(done.stderr, doc)} |")
            if skip is not None:
                extra.append(f"- {name}: the file's calibration applied to the {relative} "
                             f"samples after the rest (row {skip} on): norm spread "
                             f"{qmc_tumble_spread(data, relative, skip, mag):.5f}")
            print(lines[-1], flush=True)
    extra.append("- mpu6050_hmc5883l: its README says the accelerometer reads −1 g on the upward "
                 "axis (it reads gravity, not the specific force), so minus its reading points "
                 "up and the dip comes out with the opposite sign: −65.4° here is +65.4° down.")
    lines += ["", *extra, ""]
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
