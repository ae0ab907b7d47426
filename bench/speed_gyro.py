#!/usr/bin/env python3
"""What calibrating the gyro too costs: ``fieldcal calibrate --sensors accel,gyro`` against the
accelerometer alone and a fresh ``np.loadtxt`` of the same CSV, fresh processes, interleaved.

    python3 bench/speed_gyro.py [--reps 10] [--big-reps 3] [--out bench/results/speed_gyro.md]

Three sizes: the 500 s, 100 Hz log of bench/speed.py, a 10-minute and its 1-hour 1 kHz log;
wall time and peak RSS of each command, and fieldcal's CSV reader alone (what of the time is
reading). Logs are written by bench/speed.py's own writer, in a temporary folder.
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
#: Every chunk of the log through fieldcal's own reader, and nothing else.
READ = ("from fieldcal.io import formats; "
        "all(chunk.t.size >= 0 for chunk in formats.read('{log}').chunks())")


def measured(command: list[str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MiB) of one child process."""
    start = time.perf_counter()
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{command} failed: {child.stderr.read().decode()[-400:]}")
    return wall, usage.ru_maxrss / 1024


def write_log(path: Path, n_poses: int, hold_s: float, rate_hz: float) -> int:
    """Write the log; its row count."""
    done = subprocess.run([sys.executable, str(HERE / "speed.py"), "--probe-write", str(path),
                           str(n_poses), str(hold_s), str(rate_hz), "1"], check=True,
                          capture_output=True, text=True)
    return int(done.stdout.split()[0])


#: (label, poses, hold s, rate Hz); reps: --reps for the first, --big-reps for the others.
SIZES = (("500 s at 100 Hz", 30, 14.6, 100.0), ("10 min at 1 kHz", 30, 16.6, 1000.0),
         ("1 h at 1 kHz", 100, 33.97, 1000.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=10)
    parser.add_argument("--big-reps", type=int, default=3)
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
    tables = []
    try:
        for k, (label, poses, hold, rate) in enumerate(SIZES):
            log = folder / f"log{k}.csv"
            rows = f"{write_log(log, poses, hold, rate):,}".replace(",", " ")
            out = folder / "out.cal.json"
            commands = {
                "accel and gyro": [fieldcal, "calibrate", str(log), "-o", str(out), "-q",
                                   "--sensors", "accel,gyro"],
                "accel only": [fieldcal, "calibrate", str(log), "-o", str(out), "-q",
                               "--sensors", "accel"],
                "fieldcal's reader alone": [sys.executable, "-c", READ.format(log=log)],
                "np.loadtxt": [sys.executable, "-c", LOADTXT.format(log=log)],
            }
            runs: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
            for _ in range(args.reps if k == 0 else args.big_reps):
                for name, command in commands.items():
                    out.unlink(missing_ok=True)
                    runs[name].append(measured(command))
            wall = {name: statistics.median(w for w, _ in v) for name, v in runs.items()}
            rss = {name: max(r for _, r in v) for name, v in runs.items()}
            reps = len(runs["np.loadtxt"])
            tables += [f"{label} ({rows} rows, t, ax..az, gx..gz), median of {reps}:", "",
                       "| command | median s | / np.loadtxt | peak RSS MiB |",
                       "|---|---|---|---|",
                       *(f"| {name} | {wall[name]:.3f} | {wall[name] / wall['np.loadtxt']:.2f} "
                         f"| {rss[name]:.0f} |" for name in commands), ""]
            log.unlink()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    head = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    text = "\n".join([
        "# The gyro's cost in `fieldcal calibrate`", "",
        f"- `python3 bench/speed_gyro.py --reps {args.reps} --big-reps {args.big_reps}` at git "
        f"{head}; fresh processes, interleaved; medians of wall time, the largest peak RSS; "
        f"{os.cpu_count()} CPUs", "", *tables])
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
