#!/usr/bin/env python3
"""Issue 20's rows: fieldcal against its floor, side by side in one run, as ratios.

    python3 bench/floors.py [--reps 7] [--before OLD/src] [--big-reps 1] [--logs DIR]

Every figure is a median over ``--reps`` fresh processes, interleaved (A, B, A, B, ...) so the
machine's load falls on both alike. With ``--before`` the same rows run on another source tree
too (the checkout before issue 20's changes), in the same interleaved loop.

- ``calibrate`` of an Xsens-like log (51,000 rows, t + accel + gyro, 100 Hz), accelerometer
  only and accelerometer + gyro, against ``np.loadtxt`` of the file;
- OpenBLAS threads: ``w @ m.T`` on (10^5, 3) @ (3, 3), and ``mag.fit`` on 10^4 and 10^5
  samples, with OpenBLAS's default threads and with one (as the ``fieldcal`` command sets it),
  against a plain algebraic ellipsoid fit (ten-term quadric, ``np.linalg.lstsq``) of the same
  samples, in wall time and in the process's CPU time (what a loaded machine leaves alone);
- how often the gyro's pass reads the log a second time, and what a pass over it costs;
- ``calibrate`` of a 10^7-row 1 kHz accel + gyro + mag log, CPU time of the whole process
  against that of a ``pyarrow.csv.read_csv`` of the file (``--big-reps 0`` leaves it out).

Writes bench/results/floors.md. Scratch files live in a temporary folder; the 10^7-row log
(1.3 GB) is written by ``fieldcal simulate`` into ``--logs`` (default /tmp/fieldcal-floors)
and kept there for the next run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import CHILD, git_commit

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
RESULTS = HERE / "results" / "floors.md"

LOADTXT = "import numpy as np; np.loadtxt({log!r}, delimiter=',', skiprows=1)"

#: In a fresh process: the mean time of ``w @ m.T`` at 10^5 rows, and of mag.fit and of a
#: plain algebraic fit on N samples (seconds), printed as 'name value' lines.
SMALL_PRODUCTS = r"""
import time, numpy as np
from fieldcal import mag
rng = np.random.default_rng(1)
w, m = rng.normal(size=(100_000, 3)), rng.normal(size=(3, 3))
w @ m.T
start = time.perf_counter()
for _ in range(200):
    w @ m.T
print("product", (time.perf_counter() - start) / 200)
u = rng.normal(size=(100_000, 3))
u /= np.linalg.norm(u, axis=1, keepdims=True)
raw = u * [40.0, 36.0, 44.0] + [300.0, -120.0, 80.0] + rng.normal(scale=0.4, size=u.shape)
# One call first, on other samples: a process's first fit also pays one-time costs (lazy
# imports, LAPACK's set-up: 12 ms, 1.3 µs a sample at 10^4), which are no cost per sample.
cpu = time.process_time()
mag.fit(raw[-1000:], field=50.0)
print("firstcpu", time.process_time() - cpu)
for n in (10_000, 100_000):
    x = raw[:n]
    start, cpu = time.perf_counter(), time.process_time()
    mag.fit(x, field=50.0)
    print(f"fit{n}", time.perf_counter() - start)
    print(f"fitcpu{n}", time.process_time() - cpu)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(10):
        a, b, c = x.T
        design = np.column_stack([a * a, b * b, c * c, a * b, a * c, b * c, a, b, c])
        np.linalg.lstsq(design, np.ones(n), rcond=None)
    print(f"plain{n}", (time.perf_counter() - start) / 10)
    print(f"plaincpu{n}", (time.process_time() - cpu) / 10)
"""


ARROW = "import pyarrow.csv as c, sys; c.read_csv(sys.argv[1])"

#: The 10^7-row log: 400 random poses held 23 s at 1 kHz, with a magnetometer.
BIG = {"rate_hz": 1000.0, "poses": "random", "n_poses": 400, "hold_s": 23.0}

#: In a fresh process: calibrate a log and count the reads of it (passes over its chunks).
PASSES = r"""
import sys, time
from fieldcal import api
from fieldcal.errors import FieldcalError
from fieldcal.io import formats
recording = formats.read(sys.argv[1])
read, passes = recording.chunks, []
def counted(rows):
    passes.append(1)
    yield from read(rows)
import dataclasses
recording = dataclasses.replace(recording, _read=counted)
try:
    api.calibrate(recording, force=True)
except FieldcalError as err:  # a refused sensor: its passes still count
    print("refused", 1)
start = time.perf_counter()
for _ in read(50_000):
    pass
print("passes", len(passes))
print("pass_s", time.perf_counter() - start)
"""


NOTE_ON_PASSES = (
    "The magnetometer keeps its rows as the log streams (every stride-th, bounded by "
    "MAG_KEEP_ROWS) with each block's spread: its holds, the accelerometer's poses, are known "
    "only once the whole log is detected, and then it needs no second read. A second read by "
    "the gyro comes only when the samples its first pass kept miss a motion window (a log "
    "over KEEP_PRUNE_ROWS rows whose window crosses a hold the detector rejects).")


def _env(src: Path, threads: str | None = None) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(src)}
    env.pop("OPENBLAS_NUM_THREADS", None)
    if threads is not None:
        env["OPENBLAS_NUM_THREADS"] = threads
    return env


def _timed(argv: list[str], env: dict[str, str]) -> float:
    start = dt.datetime.now()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return (dt.datetime.now() - start).total_seconds()


def _figures(argv: list[str], env: dict[str, str]) -> dict[str, float]:
    done = subprocess.run(argv, env=env, check=True, capture_output=True, text=True)
    return {line.split()[0]: float(line.split()[1]) for line in done.stdout.splitlines()
            if len(line.split()) == 2}


#: Logs whose passes are counted: name -> SimConfig's arguments. The first is the Xsens-like
#: log the processes calibrate (bench/speed.py's: 30 random poses held 14.6 s, 100 Hz).
LOGS = {
    "xsens-like": {"poses": "random", "n_poses": 30, "hold_s": 14.6},
    "creep-bumps": {"creep_poses": 2, "disturbed_poses": 2, "hold_s": 4.0},
    "six knocked holds": {"disturbed_poses": 6, "hold_s": 6.0},
    "bursty 99.4 Hz": {"bursty": 8, "rate_hz": 99.4, "hold_s": 3.0},
    "1 kHz + mag, 10 min": {"rate_hz": 1000.0, "poses": "random", "n_poses": 40,
                            "hold_s": 10.0, "mag": True},
}


def _logs(folder: Path) -> dict[str, Path]:
    """Write every log of LOGS as a CSV, as ``fieldcal simulate`` writes it."""
    sys.path.insert(0, str(SRC))
    import numpy as np  # noqa: PLC0415

    from fieldcal import simulate  # noqa: PLC0415

    paths = {}
    for k, (name, options) in enumerate(LOGS.items()):
        options = dict(options)
        if options.pop("mag", False):
            options["mag"] = simulate.MagConfig()
        sim = simulate.simulate(simulate.SimConfig(**options), np.random.default_rng(1 + k))
        paths[name] = folder / f"log{k}.csv"
        with paths[name].open("w", encoding="utf-8") as stream:
            simulate.write_csv(sim, stream)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=7)
    parser.add_argument("--before", type=Path, help="another source tree, measured alongside")
    parser.add_argument("--big-reps", type=int, default=1,
                        help="runs of the 10^7-row calibrate per tree (0: leave it out)")
    parser.add_argument("--logs", type=Path, default=Path("/tmp/fieldcal-floors"))
    args = parser.parse_args()
    trees = {"after": SRC, **({"before": args.before.resolve()} if args.before else {})}
    for src in trees.values():
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True)
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        logs = _logs(folder)
        log = logs["xsens-like"]
        rows = sum(1 for _ in log.open()) - 1
        runs: dict[str, list[float]] = {}
        floor = [sys.executable, "-c", LOADTXT.format(log=str(log))]
        for _ in range(args.reps):
            runs.setdefault("loadtxt", []).append(_timed(floor, _env(SRC)))
            for tree, src in trees.items():
                for sensors in ("accel", "accel,gyro"):
                    argv = [sys.executable, "-m", "fieldcal", "calibrate", str(log), "-o",
                            str(folder / "out.json"), "-q", "--overwrite", "--sensors", sensors]
                    runs.setdefault(f"{tree} {sensors}", []).append(_timed(argv, _env(src)))
        small: dict[str, dict[str, list[float]]] = {}
        for _ in range(max(3, args.reps // 2)):
            for tree, src in trees.items():
                for threads in (None, "1"):
                    got = _figures([sys.executable, "-c", SMALL_PRODUCTS], _env(src, threads))
                    for key, value in got.items():
                        small.setdefault(f"{tree} {key}", {}).setdefault(
                            threads or "default", []).append(value)
        passes = {(name, tree): _figures([sys.executable, "-c", PASSES, str(path)], _env(src))
                  for name, path in logs.items() for tree, src in trees.items()}
        big = _big(trees, args.logs, args.big_reps, folder) if args.big_reps else {}
    _write(rows, runs, small, passes, big, args.reps)


def _big(trees: dict[str, Path], logs: Path, reps: int, folder: Path
         ) -> dict[str, dict[str, list[float]]]:
    """Calibrate the 10^7-row log with every tree and read it with pyarrow, interleaved."""
    log = logs / "big1e7.csv"
    if not log.exists():
        _write_big(log)
    got: dict[str, dict[str, list[float]]] = {}
    for _ in range(reps):
        runs = {"pyarrow.csv": ([sys.executable, "-c", ARROW, str(log)], SRC)}
        runs |= {tree: ([sys.executable, "-m", "fieldcal", "calibrate", str(log), "-o",
                         str(folder / "big.json"), "-q", "--overwrite", "--force"], src)
                 for tree, src in trees.items()}
        for name, (argv, src) in runs.items():
            for key, value in _figures([sys.executable, "-c", CHILD, *argv], _env(src)).items():
                got.setdefault(name, {}).setdefault(key, []).append(value)
    got["rows"] = {"rows": [float(sum(1 for _ in log.open()) - 1)]}
    return got


def _write_big(log: Path) -> None:
    """Simulate the 10^7-row log and write it with pyarrow's CSV writer (shortest round-trip
    digits), in minutes where ``fieldcal simulate``'s Python formatting takes most of an hour.
    """
    sys.path.insert(0, str(SRC))
    import numpy as np  # noqa: PLC0415
    import pyarrow as pa  # noqa: PLC0415
    import pyarrow.csv as pa_csv  # noqa: PLC0415

    from fieldcal import simulate  # noqa: PLC0415

    sim = simulate.simulate(simulate.SimConfig(**BIG, mag=simulate.MagConfig()),
                            np.random.default_rng(3))
    parts = [sim.t_s[:, None], sim.accel_raw, sim.gyro_raw, sim.mag_raw]
    columns = [column for part in parts for column in np.asarray(part).T]
    log.parent.mkdir(parents=True, exist_ok=True)
    partial = log.with_suffix(".part")
    pa_csv.write_csv(pa.table(dict(zip(simulate.csv_columns(sim), columns, strict=True))),
                     partial)
    partial.rename(log)


def _write(rows: int, runs: dict[str, list[float]], small: dict[str, dict[str, list[float]]],
           passes: dict[tuple[str, str], dict[str, float]],
           big: dict[str, dict[str, list[float]]], reps: int) -> None:
    median = {key: statistics.median(values) for key, values in runs.items()}
    floor = median["loadtxt"]
    lines = [
        "# Issue 20: fieldcal against its floor",
        "",
        f"`python3 bench/floors.py --reps {reps}` at {git_commit() or 'a checkout'}, "
        f"{dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores "
        f"(shared with other work, load {os.getloadavg()[0]:.1f}: compare ratios, not "
        "seconds).",
        "",
        f"## calibrate of an Xsens-like log ({rows:,} rows, t + accel + gyro, 100 Hz)",
        "",
        f"Fresh processes, interleaved, median of {reps}; the floor is "
        f"`np.loadtxt` of the file, {floor:.3f} s.",
        "",
        "| tree | sensors | wall (s) | ratio to loadtxt | goal |",
        "|---|---|---|---|---|",
    ]
    for key, value in median.items():
        if key == "loadtxt":
            continue
        tree, sensors = key.split(" ")
        goal = "≤ 1.5" if sensors == "accel" else "≤ 2"
        lines.append(f"| {tree} | {sensors} | {value:.3f} | {value / floor:.2f} | {goal} |")
    lines += _small_lines(small)
    lines += ["", "## Passes over the log", "",
              "How many times `calibrate --force` (every sensor) reads the log, and what one "
              "read costs (fieldcal's reader, no work).", "",
              "| log | tree | reads | one read (s) |", "|---|---|---|---|"]
    for (name, tree), got in passes.items():
        lines.append(f"| {name} | {tree} | {got['passes']:.0f} | {got['pass_s']:.3f} |")
    lines += ["", NOTE_ON_PASSES]
    lines += _big_lines(big)
    RESULTS.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(RESULTS.read_text(encoding="utf-8"))


def _small_lines(small: dict[str, dict[str, list[float]]]) -> list[str]:
    lines = ["", "## OpenBLAS threads on small products", "",
             "Fresh processes; OpenBLAS's default thread count against one thread "
             "(`OPENBLAS_NUM_THREADS=1`, what the `fieldcal` command sets); medians. Wall "
             "time, and CPU time of the process (on a loaded machine the wall time of a long "
             "task grows more than a short one's: compare the CPU figures).", "",
             "| work | tree | default threads | one thread | one thread, CPU | per sample, "
             "one thread, CPU | floor (plain algebraic fit, one thread, CPU) | "
             "ratio to the floor (CPU) |", "|---|---|---|---|---|---|---|---|"]
    med = {key: {k: statistics.median(v) for k, v in by.items()} for key, by in small.items()}
    product = med["after product"]
    lines.append(f"| `w @ m.T`, (10^5, 3) @ (3, 3) | after | {1e3 * product['default']:.2f} ms "
                 f"| {1e3 * product['1']:.2f} ms | | | | |")
    trees = sorted({key.split(" ")[0] for key in med})
    for n in (10_000, 100_000):
        for tree in trees:
            fit, cpu = med[f"{tree} fit{n}"], med[f"{tree} fitcpu{n}"]
            plain = med[f"{tree} plaincpu{n}"]["1"]
            lines.append(f"| `mag.fit`, {n:,} samples | {tree} | {fit['default']:.3f} s | "
                         f"{fit['1']:.3f} s | {cpu['1']:.3f} s | {1e6 * cpu['1'] / n:.1f} µs "
                         f"(goal ≤ 3) | {1e3 * plain:.2f} ms | {cpu['1'] / plain:.0f} |")
    return lines


def _big_lines(big: dict[str, dict[str, list[float]]]) -> list[str]:
    if not big:
        return []
    rows = big.pop("rows")["rows"][0]
    reps = len(big["pyarrow.csv"]["cpu"])
    floor = statistics.median(big["pyarrow.csv"]["cpu"])
    lines = ["", f"## calibrate of a {rows:,.0f}-row 1 kHz accel + gyro + mag log", "",
             f"`fieldcal calibrate LOG --force` (every sensor), fresh processes, median of "
             f"{reps}; CPU is user + system of the whole process (pyarrow reads on both "
             f"cores); the floor is a `pyarrow.csv.read_csv` of the file, {floor:.1f} s of "
             "CPU.", "",
             "| run | wall (s) | CPU (s) | CPU ratio to pyarrow.csv | goal |",
             "|---|---|---|---|---|"]
    for name, got in big.items():
        cpu = statistics.median(got["cpu"])
        goal = "" if name == "pyarrow.csv" else "≤ 1.2"
        lines.append(f"| {name} | {statistics.median(got['wall']):.1f} | {cpu:.1f} | "
                     f"{cpu / floor:.2f} | {goal} |")
    return lines


if __name__ == "__main__":
    main()
