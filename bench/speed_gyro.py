#!/usr/bin/env python3
"""What calibrating the gyro too costs: ``fieldcal calibrate --sensors accel,gyro`` against the
accelerometer alone and a fresh ``np.loadtxt`` of the same CSV, fresh processes, interleaved.

    python3 bench/speed_gyro.py [--reps 10] [--out bench/results/speed_gyro.md]

The 500 s, 100 Hz log of bench/speed.py for time, and its 1-hour, 1 kHz log for wall time and
peak RSS (one run each, with np.loadtxt of it for the ratio). Logs are written by bench/speed.py's
own writer, in a temporary folder.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
LOADTXT = "import numpy as np; np.loadtxt('{log}', delimiter=',', skiprows=1)"


def measured(command: list[str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MiB) of one child process."""
    start = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{command} failed: {child.stderr.read().decode()[-400:]}")
    return wall, usage.ru_maxrss / 1024


def write_log(path: Path, n_poses: int, hold_s: float, rate_hz: float) -> None:
    subprocess.run([sys.executable, str(HERE / "speed.py"), "--probe-write", str(path),
                    str(n_poses), str(hold_s), str(rate_hz), "1"], check=True,
                   capture_output=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=10)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "speed_gyro.md")
    args = parser.parse_args()
    # What an installed wheel has: byte-compiled modules (without them, and with
    # PYTHONDONTWRITEBYTECODE set, every start-up recompiles fieldcal).
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(HERE.parent / "src")],
                   check=True)
    fieldcal = shutil.which("fieldcal")
    if fieldcal is None:
        raise SystemExit("the fieldcal command is not on PATH")
    folder = Path(tempfile.mkdtemp(prefix="fieldcal-gyro-speed-"))
    try:
        log, big_log = folder / "log500.csv", folder / "log1h.csv"
        write_log(log, 30, 14.6, 100.0)
        out = folder / "out.cal.json"
        commands = {
            "accel and gyro": [fieldcal, "calibrate", str(log), "-o", str(out), "-q",
                               "--sensors", "accel,gyro"],
            "accel only": [fieldcal, "calibrate", str(log), "-o", str(out), "-q"],
            "np.loadtxt": [sys.executable, "-c", LOADTXT.format(log=log)],
        }
        times: dict[str, list[float]] = {name: [] for name in commands}
        for _ in range(args.reps):
            for name, command in commands.items():
                out.unlink(missing_ok=True)
                times[name].append(measured(command)[0])
        med = {name: statistics.median(values) for name, values in times.items()}
        rows = [f"| {name} | {1e3 * med[name]:.0f} | {med[name] / med['np.loadtxt']:.2f} |"
                for name in commands]
        write_log(big_log, 100, 33.97, 1000.0)
        big: dict[str, tuple[float, float]] = {}
        for name, command in (
                ("accel and gyro", [fieldcal, "calibrate", str(big_log), "-o", str(out), "-q",
                                    "--sensors", "accel,gyro"]),
                ("accel only", [fieldcal, "calibrate", str(big_log), "-o", str(out), "-q"]),
                ("np.loadtxt", [sys.executable, "-c", LOADTXT.format(log=big_log)])):
            out.unlink(missing_ok=True)
            big[name] = measured(command)
        big_rows = [f"| {name} | {wall:.2f} | {wall / big['np.loadtxt'][0]:.2f} | {rss:.0f} |"
                    for name, (wall, rss) in big.items()]
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    head = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    text = "\n".join([
        "# The gyro's cost in `fieldcal calibrate`", "",
        f"- `python3 bench/speed_gyro.py --reps {args.reps}` at git {head}; fresh processes, "
        "interleaved; medians", "",
        "500 s at 100 Hz (50 100 rows, t, ax..az, gx..gz):", "",
        "| command | median ms | / np.loadtxt |", "|---|---|---|", *rows, "",
        "1 h at 1 kHz (3 600 000 rows), one run each:", "",
        "| command | wall s | / np.loadtxt | peak RSS MiB |", "|---|---|---|---|", *big_rows,
        ""])
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
