#!/usr/bin/env python3
"""``fieldcal apply`` on logs of 10^7 and 10^8 rows: rows/s and peak memory at each size.

    python3 bench/ingest_big.py                      # Parquet and CSV, 1e7 and 1e8 rows
    python3 bench/ingest_big.py --kinds CSV --rows 1000000 --no-results   # smoke test

A row is t and accel + gyro (7 float64 values; 10^8 rows are 7 x 10^8 samples), the simulated
log of bench/ingest.py tiled end to end. Each input is written by pyarrow (CSV: shortest
round-trip text, 13 GB at 10^8 rows; Parquet: snappy, 64 k row groups), then
``fieldcal apply CAL INPUT -o OUTPUT`` runs through ``fieldcal.cli.run`` in a fresh process
(the calibration fitted on the untiled log), timed; its peak RSS is the process's VmHWM. The
output's row count is checked, then input and output are deleted before the next size. Each
row of the results file (bench/results/ingest_big_KINDS.md) is written as soon as it is
measured (a long run may be cut short).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ingest  # noqa: E402 - the same log and writers as the ingest benchmark

RESULTS = Path(__file__).resolve().parent / "results"

APPLY = """
import sys, time
from fieldcal.cli import run
start = time.perf_counter()
code = run(["apply", sys.argv[1], sys.argv[2], "-o", sys.argv[3], "--overwrite"])
took = time.perf_counter() - start
assert code == 0, code
print(0, took, PEAK)
""".replace("PEAK", ingest.PEAK)


def rows_in(path: Path, kind: str) -> int:
    """Data rows of an apply output (header excluded)."""
    if kind == "Parquet":
        import pyarrow.parquet as pq

        return int(pq.ParquetFile(path).metadata.num_rows)
    with open(path, "rb") as stream:
        return sum(block.count(b"\n") for block in iter(lambda: stream.read(1 << 24), b"")) - 1


def child(*args: str) -> tuple[float, float]:
    """Seconds and peak RSS (MiB) of the apply (its own report on stdout comes first)."""
    done = subprocess.run([sys.executable, "-c", APPLY, *args], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(done.stderr)
    _, took, rss = done.stdout.split()[-3:]
    return float(took), float(rss)


def git_hash() -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, cwd=Path(__file__).parent)
    return done.stdout.strip() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kinds", nargs="+", default=["Parquet", "CSV"])
    parser.add_argument("--rows", nargs="+", type=float, default=[1e7, 1e8])
    parser.add_argument("--folder", default=None, help="scratch folder [a temporary one]")
    parser.add_argument("--no-results", action="store_true")
    args = parser.parse_args()
    lines = ["# fieldcal apply on 10^7 and 10^8 rows", "",
             f"- date: {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}",
             f"- git: {git_hash()}",
             f"- machine: {os.cpu_count()} cores, {platform.platform()}",
             f"- python {platform.python_version()}, numpy {np.__version__}",
             f"- command: `python3 bench/ingest_big.py {' '.join(sys.argv[1:])}`".rstrip(), "",
             "`fieldcal apply CAL IN -o OUT` in a fresh process; a row is t and 6 values (accel "
             "calibrated, gyro passed through), so samples/s is 7 x rows/s.", "",
             "| input -> output | rows | input GB | output GB | s | rows/s | samples/s "
             "| peak RSS MiB |", "|---|---|---|---|---|---|---|---|"]

    def save() -> None:
        if not args.no_results:
            name = f"ingest_big_{'_'.join(args.kinds).lower()}.md"
            (RESULTS / name).write_text("\n".join(lines) + "\n", encoding="utf-8")

    base = ingest.simulated()
    with tempfile.TemporaryDirectory(prefix="fieldcal-big-", dir=args.folder) as folder:
        scratch = Path(folder)
        from fieldcal import api
        from fieldcal.recording import Recording

        calibration = scratch / "cal.json"
        api.calibrate(Recording.from_arrays(t=base[:, 0], accel=base[:, 1:4],
                                            gyro=base[:, 4:7])).save(calibration)
        for kind in args.kinds:
            ext = {"CSV": "csv", "Parquet": "parquet"}[kind]
            for size in map(int, args.rows):
                source, target = scratch / f"in.{ext}", scratch / f"out.{ext}"
                began = time.perf_counter()
                ingest.write(kind, source, base, size)
                print(f"wrote {size:,} rows of {kind} in {time.perf_counter() - began:.0f} s",
                      flush=True)
                took, rss = child(str(calibration), str(source), str(target))
                got = rows_in(target, kind)
                assert got == size, (got, size)
                lines.append(f"| {kind} -> {kind} | {size:,} | {source.stat().st_size / 1e9:.2f} "
                             f"| {target.stat().st_size / 1e9:.2f} | {took:.0f} | "
                             f"{size / took:,.0f} | {7 * size / took:,.0f} | {rss:.0f} |")
                print(lines[-1], flush=True)
                save()
                source.unlink()
                target.unlink()
    save()


if __name__ == "__main__":
    main()
