#!/usr/bin/env python3
"""Peak memory of whole ``fieldcal calibrate`` processes against the pose count and the rows.

    python3 bench/memory.py                         # every case; logs simulated into /tmp
    python3 bench/memory.py --quick                 # the small cases only (minutes)
    python3 bench/memory.py --before /work/main/src --quick   # and another tree beside it

Cases (issue 17, items 2 and 3): timed logs of random poses with 140 to 10,000 poses (the
largest 10^7 rows), all sensors and ``--sensors accel``; logs without time of 5 x 10^5 and 10^7
rows (the timed log's t column cut off), and the 10^7 one again with ``--rate``. Every log is
written by ``fieldcal simulate`` (streamed, 100,000 rows at a time) into ``--logs`` (default
/tmp/fieldcal-memory), not the repository, and kept there for the next run.

Each calibrate runs in a fresh process started by a fresh Python, whose
``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss`` after the child exits is the child's peak
RSS: the whole process, interpreter, numpy and pyarrow included. Rows of the results file
(bench/results/memory.md) are written as they are measured. ``--before SRC`` runs the cases
small enough for the old quadratic code (at most 2,000 poses, 5 x 10^5 rows) with SRC first on
the path too.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "memory.md"
SRC = Path(__file__).resolve().parent.parent / "src"

#: Runs ``fieldcal ARGS`` in a child and prints its exit status, seconds and peak RSS (MB).
MEASURE = """
import resource, subprocess, sys, time
start = time.perf_counter()
done = subprocess.run([sys.executable, "-c", "import sys; from fieldcal.cli import run; "
                       "sys.exit(run(sys.argv[1:]))", *sys.argv[1:]],
                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
took = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
last = (done.stderr.strip().splitlines() or [""])[-1]
print(done.returncode, took, peak, last.replace("|", "/")[:160], sep="|")
"""


class Case(NamedTuple):
    name: str
    log: str  #: file name in the logs folder
    options: tuple[str, ...]
    old_ok: bool  #: small enough for the quadratic code of before


def simulate(path: Path, poses: int, hold_s: float, src: Path) -> None:
    """A timed log of ``poses`` random poses at 100 Hz, held ``hold_s`` each (2 s moves)."""
    if path.exists():
        return
    env = {**os.environ, "PYTHONPATH": str(src)}
    subprocess.run([sys.executable, "-c", "import sys; from fieldcal.cli import run; "
                    "sys.exit(run(sys.argv[1:]))", "simulate", "-o", str(path), "--truth",
                    str(path.with_suffix(".json")), "--poses", "random", "--n-poses",
                    str(poses), "--hold", str(hold_s), "--rate", "100", "--overwrite"],
                   check=True, env=env, stdout=subprocess.DEVNULL)


def untimed(timed: Path, path: Path, rows: int | None) -> None:
    """``timed`` without its t column, its first ``rows`` rows (all when None)."""
    if path.exists():
        return
    with timed.open(encoding="utf-8") as source, path.open("w", encoding="utf-8") as out:
        for count, line in enumerate(source):
            if rows is not None and count > rows:
                break
            out.write(line.split(",", 1)[1])


def measure(log: Path, options: tuple[str, ...], src: Path, folder: Path
            ) -> tuple[int, float, float, str]:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = folder / "out.cal.json"
    out.unlink(missing_ok=True)
    done = subprocess.run([sys.executable, "-c", MEASURE, "calibrate", str(log), "-o",
                           str(out), "-q", *options], env=env, capture_output=True, text=True,
                          check=True)
    code, took, peak, last = done.stdout.strip().split("|", 3)
    return int(code), float(took), float(peak), last


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=Path, default=Path("/tmp/fieldcal-memory"))
    parser.add_argument("--quick", action="store_true", help="only the cases under 10^6 rows")
    parser.add_argument("--before", type=Path, help="another source tree to run beside")
    parser.add_argument("--no-results", action="store_true", help="print, do not write")
    args = parser.parse_args()
    args.logs.mkdir(parents=True, exist_ok=True)

    timed = {140: 3.0, 560: 3.0, 1120: 3.0, 2000: 3.0}
    if not args.quick:
        timed[10_000] = 8.0  # 10 s a pose at 100 Hz: 10^7 rows
    cases = []
    for poses, hold in timed.items():
        name = f"random{poses}.csv"
        simulate(args.logs / name, poses, hold, SRC)
        rows = sum(1 for _ in (args.logs / name).open()) - 1
        for options in ((), ("--sensors", "accel")):
            cases.append((Case(f"timed, {poses:,} poses", name, options, poses <= 2000), rows))
    untimed(args.logs / "random2000.csv", args.logs / "untimed5e5.csv", 500_000)
    cases.append((Case("no time", "untimed5e5.csv", (), True), 500_000))
    if not args.quick:
        untimed(args.logs / "random10000.csv", args.logs / "untimed1e7.csv", None)
        rows = sum(1 for _ in (args.logs / "untimed1e7.csv").open()) - 1
        cases.append((Case("no time", "untimed1e7.csv", (), False), rows))
        cases.append((Case("no time, given --rate", "untimed1e7.csv", ("--rate", "100"),
                           False), rows))

    header = ["| case | options | rows | exit | peak RSS (MB) | wall (s) |"
              + (" before: exit | before: peak RSS (MB) |" if args.before else ""),
              "|---|---|---:|---:|---:|---:|" + ("---:|---:|" if args.before else "")]
    lines = ["# Peak memory of `fieldcal calibrate` (bench/memory.py)", "",
             f"Commit {git_commit() or '?'}, {_dt.date.today()}, Python "
             f"{platform.python_version()}, {os.cpu_count()} cores (shared with other jobs: "
             "compare memory, not time). Peak RSS of the whole process; logs simulated at "
             "100 Hz (t, accel, gyro), random poses held 3 s (8 s at 10,000 poses) with 2 s "
             "moves.", "", *header]
    notes = []

    def write() -> None:
        text = "\n".join([*lines, "", *notes]) + "\n"
        print(text)
        if not args.no_results:
            RESULTS.write_text(text, encoding="utf-8")

    for case, rows in cases:
        log = args.logs / case.log
        code, took, peak, last = measure(log, case.options, SRC, args.logs)
        row = (f"| {case.name} | {' '.join(case.options) or 'all sensors'} | {rows:,} | "
               f"{code} | {peak:.0f} | {took:.0f} |")
        if args.before:
            if case.old_ok:
                old_code, _, old_peak, _ = measure(log, case.options, args.before, args.logs)
                row += f" {old_code} | {old_peak:.0f} |"
            else:
                row += " not run (quadratic) | |"
        lines.append(row)
        if code != 0:
            notes.append(f"- {case.name} ({case.log}): {last}")
        write()


if __name__ == "__main__":
    main()
