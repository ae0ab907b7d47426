#!/usr/bin/env python3
"""The real recordings of the team's data folder through ``fieldcal calibrate``, as a user runs
them, optionally side by side with another fieldcal source tree (an earlier commit).

    python3 bench/real_data.py --data ../shared/data [--before OLD/src] [--out FILE.md]

Each case runs in a fresh process (``python -c 'from fieldcal.__main__ import main; main()'`` with
PYTHONPATH set to the tree's ``src``), so the two versions never mix. The table gives the exit
status, the poses used and the norm errors, or the error line.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (name, file under the data folder, extra calibrate options)
CASES = [
    ("CK acc_log (g, untimed, held poses)", "ck_accmag/acc_log.csv", []),
    ("CK acc_mag_log accel (g, untimed, tumbled gently)", "ck_accmag/acc_mag_log.csv", []),
    ("imucal Ferraris session (m/s², deg/s, 102.4 Hz), bias-scale",
     "imucal_ferraris/example_data/example_ferraris_session.csv",
     ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z", "--rate", "102.4",
      "--gyro-units", "deg/s", "--model", "bias-scale"]),
    ("imucal annotated session (counts, gyro in counts), bias-scale",
     "imucal_ferraris/example_data/annotated_session.csv",
     ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z", "--rate", "204.8",
      "--model", "bias-scale"]),
    ("QMC5883L magnetometer (counts, preamble lines)", "qmc5883l_mag/noisy_raw_data.csv", []),
    ("bazhin magnetometer (headerless x y z)", "bazhin_mag/mag_out.txt", []),
    ("PX4 ULog", "px4_ulog/sample_log_small.ulg", []),
]


def run_case(src: Path, log: Path, options: list[str], folder: Path) -> dict:
    out = folder / "out.cal.json"
    out.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(src))
    command = [sys.executable, "-c", "from fieldcal.__main__ import main; main()", "calibrate",
               str(log), "-o", str(out), *options]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300,
                          cwd=folder)
    result: dict = {"status": done.returncode, "stdout": done.stdout, "stderr": done.stderr}
    if done.returncode == 0:
        accel = json.loads(out.read_text(encoding="utf-8"))["sensors"]["accel"]
        result["accel"] = accel
    return result


def summary(result: dict) -> str:
    if result["status"] != 0:
        lines = [line for line in result["stderr"].splitlines() if line.startswith("error")]
        text = (lines[0] if lines else result["stderr"].strip().splitlines()[-1])[:220]
        return f"exit {result['status']}: {text}"
    quality = result["accel"]["quality"]

    def errors(key: str) -> str:
        value = quality.get(key)
        return "n/a" if value is None else f"{value['rms']:.3g}"

    coverage = quality["coverage"]
    return (f"exit 0: {coverage['poses']} poses, {coverage['verdict']}; norm error RMS "
            f"before {errors('before')} → fitted {errors('residual')} → cross-validated "
            f"{errors('cross_validated')} m/s²")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--before", type=Path, help="src folder of another fieldcal tree")
    parser.add_argument("--before-label", default="before",
                        help="what the --before tree is (e.g. a commit)")
    parser.add_argument("--out", type=Path, help="Markdown file to write")
    args = parser.parse_args()
    trees = [(args.before_label, args.before)] if args.before else []
    trees.append(("now", ROOT / "src"))
    header = "| recording | " + " | ".join(name for name, _ in trees) + " |"
    rows = [header, "|" + "---|" * (len(trees) + 1)]
    with tempfile.TemporaryDirectory() as tmp:
        for name, relative, options in CASES:
            log = args.data / relative
            if not log.exists():
                rows.append(f"| {name} | " + " | ".join("(missing)" for _ in trees) + " |")
                continue
            cells = [summary(run_case(src, log, options, Path(tmp))) for _, src in trees]
            rows.append(f"| {name} | " + " | ".join(c.replace("|", "/") for c in cells) + " |")
            print(rows[-1], flush=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    before = f" --before SRC --before-label {args.before_label}" if args.before else ""
    text = "\n".join([
        "# The team's real recordings through `fieldcal calibrate`", "",
        f"- command: `python3 bench/real_data.py{before}` at git {head}; data: the team's data "
        "folder (see its README for provenance)",
        "- cells: exit status, then the poses (rows, for a point set) used, the coverage "
        "verdict and the norm error RMS before calibration, on the fitted poses and "
        "cross-validated; or the error line", "", *rows]) + "\n"
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    else:
        print(text)


if __name__ == "__main__":
    main()
