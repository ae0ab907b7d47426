#!/usr/bin/env python3
"""One recording in one file per sensor against the same data in one CSV: time and peak memory.

    python3 bench/join.py                          # 10^6 rows (and the 17 100-row calibrate)
    python3 bench/join.py --rows 200000 --no-results   # smoke test

The simulated 100 Hz log of ``fieldcal simulate --mag`` (accel, gyro, mag) is tiled end to end
to ``--rows`` rows and written twice: as one canonical CSV, and as ``acc.csv``, ``gyro.csv``
(the same stamps) and ``mag.csv`` (every other row: 50 Hz, its stamps 5 ms later, so every value
is interpolated). ``fieldcal apply CAL ...`` streams each through ``fieldcal.cli.run`` in a fresh
process; its wall time and peak RSS (VmHWM) are measured. ``calibrate`` of the untiled log is
timed the same way, one CSV against the three files. Results: bench/results/join.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
PEAK = "int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) / 1024"
CHILD = f"""
import sys, time
from fieldcal.cli import run
start = time.perf_counter()
code = run(sys.argv[1:])
took = time.perf_counter() - start
assert code == 0, code
print(took, {PEAK})
"""


def child(*args: str) -> tuple[float, float]:
    done = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True,
                          check=False)
    if done.returncode:
        raise SystemExit(done.stderr)
    took, peak = done.stdout.split()[-2:]
    return float(took), float(peak)


def write(path: Path, data: np.ndarray, names: list[str]) -> None:
    with path.open("w", encoding="utf-8") as stream:
        stream.write(",".join(names) + "\n")
        np.savetxt(stream, data, delimiter=",", fmt="%.17g")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=float, default=1e6)
    parser.add_argument("--no-results", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        here = Path(folder)
        from fieldcal.cli import run

        assert run(["simulate", "-o", str(here / "sim.csv"), "--truth",
                    str(here / "truth.json"), "--mag"]) == 0
        sim = np.loadtxt(here / "sim.csv", delimiter=",", skiprows=1)
        rows = int(args.rows)
        step = sim[1, 0] - sim[0, 0]
        copies = -(-rows // len(sim))
        time_only = np.eye(sim.shape[1])[0]  # each copy shifted in t only
        tiled = np.concatenate([sim + k * (sim[-1, 0] + step) * time_only
                                for k in range(copies)])[:rows]
        names = ["t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"]
        measured = []
        for label, data in (("calibrate", sim), ("apply", tiled)):
            one = here / f"{label}_one.csv"
            write(one, data, names)
            write(here / f"{label}_acc.csv", data[:, :4], names[:4])
            write(here / f"{label}_gyro.csv", data[:, [0, 4, 5, 6]], ["t", "gx", "gy", "gz"])
            mag = data[::2][:, [0, 7, 8, 9]].copy()
            mag[:, 0] += step / 2
            write(here / f"{label}_mag.csv", mag, ["t", "mx", "my", "mz"])
            joined = [str(here / f"{label}_acc.csv"), "--gyro", str(here / f"{label}_gyro.csv"),
                      "--mag", str(here / f"{label}_mag.csv")]
            cal = str(here / "one.cal.json")  # calibrate's of the one CSV, then applied
            for how, inputs in (("one CSV", [str(one)]), ("three files", joined)):
                if label == "calibrate":
                    target = cal if how == "one CSV" else str(here / "three.cal.json")
                    took, peak = child("calibrate", *inputs, "-q", "-o", target)
                else:
                    took, peak = child("apply", cal, *inputs, "-o", str(here / "out.csv"),
                                       "--overwrite")
                measured.append((label, how, len(data), took, peak))
                print(f"{label:9s} {how:11s} {len(data):>9,d} rows {took:7.2f} s "
                      f"{peak:6.0f} MiB", flush=True)
    if args.no_results:
        return
    lines = ["# One file per sensor against one CSV", "",
             f"- date: {_dt.datetime.now(_dt.UTC).isoformat(timespec='seconds')}",
             f"- git: {git_commit()}",
             f"- machine: {platform.platform()}, python {platform.python_version()}, "
             f"numpy {np.__version__}",
             f"- command: `python3 bench/join.py --rows {int(args.rows)}`", "",
             "Fresh process per run; three files: acc and gyro on the same stamps, mag at 50 Hz "
             "with its stamps 5 ms later (every value interpolated).", "",
             "| command | input | rows | s | peak RSS MiB |", "|---|---|---|---|---|"]
    lines += [f"| {label} | {how} | {n:,} | {took:.2f} | {peak:.0f} |"
              for label, how, n, took, peak in measured]
    (RESULTS / "join.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
