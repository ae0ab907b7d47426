"""Batch calibration: N simulated units, `fieldcal calibrate LOG... --jobs J` against a shell
loop of single `fieldcal calibrate LOG` runs, side by side in one run.

    python3 bench/batch.py [--units 200] [--jobs 2] [--out bench/results/batch.md]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fieldcal.cli import run


def simulate(folder: Path, units: int) -> list[Path]:
    logs = []
    for seed in range(units):
        log = folder / f"unit{seed:04d}.csv"
        with contextlib.redirect_stdout(io.StringIO()):
            status = run(["simulate", "-o", str(log), "--truth", str(folder / f"t{seed}.json"),
                          "--hold", "3", "--seed", str(seed), "--units", "counts",
                          "--counts-per-g", "4096", "--gyro-units", "counts"])
        assert status == 0
        logs.append(log)
    return logs


def timed(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=200)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    fieldcal = str(Path(sys.executable).with_name("fieldcal"))
    if not Path(fieldcal).exists():
        fieldcal = "fieldcal"
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        logs = simulate(folder, args.units)
        out_loop, out_batch = folder / "loop", folder / "batch"
        out_loop.mkdir()
        out_batch.mkdir()
        start = time.perf_counter()
        for log in logs:
            subprocess.run([fieldcal, "calibrate", str(log), "-q", "-o",
                            str(out_loop / f"{log.stem}.cal.json")], check=True)
        loop = time.perf_counter() - start
        one_job = timed([fieldcal, "calibrate", *map(str, logs), "-q", "--jobs", "1", "-o",
                         str(out_batch)])
        batch = timed([fieldcal, "calibrate", *map(str, logs), "-q", "--jobs", str(args.jobs),
                       "-o", str(out_batch)])
        rows = (out_batch / "summary.csv").read_text(encoding="utf-8").splitlines()[1:]
        ok = sum(row.split(",")[1] == "ok" for row in rows)
        size = sum(1 for _ in logs[0].open()) - 1
    lines = [
        f"# Batch calibration: {args.units} units",
        "",
        f"Each unit: a simulated accel + gyro log in counts, 14 poses held 3 s, 100 Hz "
        f"({size} rows), both triads calibrated. Machine: {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}.",
        "",
        "| run | wall time | per unit | vs the loop |",
        "|---|---|---|---|",
        f"| shell loop of single `fieldcal calibrate LOG` | {loop:.1f} s | "
        f"{1000 * loop / args.units:.0f} ms | 1 |",
        f"| `fieldcal calibrate LOG... --jobs 1` | {one_job:.1f} s | "
        f"{1000 * one_job / args.units:.0f} ms | {loop / one_job:.2f}× faster |",
        f"| `fieldcal calibrate LOG... --jobs {args.jobs}` | {batch:.1f} s | "
        f"{1000 * batch / args.units:.0f} ms | {loop / batch:.2f}× faster |",
        "",
        f"{ok} of {args.units} units calibrated in the batch. The loop pays the start-up "
        "(Python, numpy, click) once per unit; the batch pays it once per worker.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
