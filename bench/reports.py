#!/usr/bin/env python3
"""The calibration report of every real recording in the team's data folder, as a user makes
it: ``fieldcal calibrate LOG --report NAME.html``, in a fresh process each.

    python3 bench/reports.py [--data ../shared/data] [--out bench/results/reports]

Writes NAME.html and NAME.cal.json for each recording fieldcal calibrates, and index.md: what
each one is, the command's status (or its error line), the time it took and the page's size.
The options are those bench/real_data.py and bench/mag_real.py use for the same files.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMUCAL = ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z"]

#: (page name, what it is, file under the data folder, calibrate options)
CASES = [
    ("ck_acc_log", "CK acc_log: accel in g, untimed, ~160 held poses",
     "ck_accmag/acc_log.csv", []),
    ("ck_acc_mag_log", "CK acc_mag_log: accel + mag, untimed, tumbled gently (point set)",
     "ck_accmag/acc_mag_log.csv", []),
    ("imucal_ferraris", "imucal Ferraris session: m/s², deg/s, 102.4 Hz, 6 faces + 3 turns",
     "imucal_ferraris/example_data/example_ferraris_session.csv",
     [*IMUCAL, "--rate", "102.4", "--gyro-units", "deg/s", "--model", "bias-scale"]),
    ("imucal_annotated", "imucal annotated session: counts, 204.8 Hz",
     "imucal_ferraris/example_data/annotated_session.csv",
     [*IMUCAL, "--rate", "204.8", "--model", "bias-scale"]),
    ("qmc5883l_noisy", "QMC5883L magnetometer, counts, 50 Hz: 60 s rest, then tumbling",
     "qmc5883l_mag/noisy_raw_data.csv", []),
    ("qmc5883l_filtered", "QMC5883L magnetometer, the same filtered",
     "qmc5883l_mag/filtered_raw_data.csv", []),
    ("bazhin_mag", "bazhin magnetometer: headerless x y z counts, 347 samples",
     "bazhin_mag/mag_out.txt", ["--sensors", "mag"]),
    ("mpu6050_full_sphere", "MPU6050 + HMC5883L (MATLAB v7.3 folder): full-sphere tumbling",
     "mpu6050_hmc5883l/set-2/full-sphere", []),
    ("px4_ulog", "PX4 ULog flight log (not a calibration), ~1 Hz",
     "px4_ulog/sample_log_small.ulg", []),
]
#: Reports left out of the repository (bench/results/reports/.gitignore): the data folder's
#: README says this EUPL-1.2 set may not be copied into the project, and a report holds its
#: pose means.
LOCAL_ONLY = {"mpu6050_full_sphere"}
#: Recordings fieldcal's readers do not read, and why.
UNREAD = [("furbrain_mag_grav", "JSON shot lists of a cave-survey tool: no fieldcal reader "
           "reads JSON (bench/mag_real.py loads them itself)")]


def run_case(log: Path, options: list[str], out: Path, name: str) -> dict:
    page, cal = out / f"{name}.html", out / f"{name}.cal.json"
    page.unlink(missing_ok=True)
    command = [sys.executable, "-c", "from fieldcal.__main__ import main; main()", "calibrate",
               str(log), "-o", str(cal), "--report", str(page), "-q", *options]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=out)
    seconds = time.perf_counter() - started
    errors = [line for line in done.stderr.splitlines() if line.startswith("error")]
    return {"status": done.returncode, "seconds": seconds, "error": errors[0] if errors else "",
            "size": page.stat().st_size if page.exists() else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "reports")
    args = parser.parse_args()
    data = args.data if args.data.is_dir() else Path("/work/shared/data")
    args.out.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=ROOT).stdout.strip()
    lines = ["# Calibration reports of the real recordings", "",
             f"- date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; code: git "
             f"{commit}; Python {platform.python_version()}",
             "- command: `python3 bench/reports.py` (each: `fieldcal calibrate LOG --report "
             "NAME.html` with the options of bench/real_data.py, in a fresh process; the time "
             "includes reading, fitting, drawing and writing)",
             "- data: unmodified files of ../shared/data (its README.md gives provenance and "
             "licences: CK-Explorer Apache-2.0, imucal, QMC5883L and bazhin MIT); each page "
             "names its source file", "",
             "| report | recording | status | time | size |", "|---|---|---|---|---|"]
    for name, what, relative, options in CASES:
        log = data / relative
        if not log.exists():
            lines.append(f"| {name} | {what} | not in {data} | | |")
            continue
        result = run_case(log, options, args.out, name)
        status = ("written" if result["status"] == 0
                  else f"exit {result['status']}: {result['error']}")
        size = "" if result["size"] is None else f"{result['size'] / 1024:.0f} KiB"
        link = (f"{name} (local only: EUPL-1.2 data)" if name in LOCAL_ONLY
                else f"[{name}]({name}.html)" if result["size"] else name)
        lines.append(f"| {link} | {what} | {status} | {result['seconds']:.1f} s | {size} |")
        print(lines[-1], flush=True)
    lines += ["", "Not read:", ""] + [f"- {name}: {why}" for name, why in UNREAD]
    (args.out / "index.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {args.out / 'index.md'}")


if __name__ == "__main__":
    main()
