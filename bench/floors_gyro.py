#!/usr/bin/env python3
"""Issue 20's accel + gyro row: the gyro's fits against their floor, side by side in one run.

    python3 bench/floors_gyro.py [--reps 5] [--before OLD/src] [--mid-poses 60] [--mid-reps 1]

Every figure is a median over ``--reps`` fresh processes, interleaved (A, B, A, B, ...) so the
machine's load falls on every tree alike; ``--before`` measures another source tree in the
same loop.

- ``calibrate`` of bench/floors.py's Xsens-like log (30 random poses held 14.6 s, 100 Hz,
  t + accel + gyro), accelerometer only and accelerometer + gyro, against ``np.loadtxt``;
- ``calibrate --force`` (every sensor) of a smaller version of floors.py's 10^7-row 1 kHz
  accel + gyro + mag log (``--mid-poses`` random poses held 23 s instead of 400), CPU time of
  the whole process against a ``pyarrow.csv.read_csv`` of the file (``--mid-reps 0``: left out);
- cProfile of ``gyro.select_g_sensitivity`` as ``calibrate`` calls it on each log, per tree:
  its CPU time, how many times the motions are integrated, and where the time goes.

Writes its section of bench/results/floors.md (between its markers; the rest is kept).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import CHILD, git_commit, write_section

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
RESULTS = HERE / "results" / "floors.md"
BEGIN, END = "<!-- bench/floors_gyro.py: begin -->", "<!-- bench/floors_gyro.py: end -->"

LOADTXT = "import numpy as np; np.loadtxt({log!r}, delimiter=',', skiprows=1)"
ARROW = "import pyarrow.csv as c, sys; c.read_csv(sys.argv[1])"
#: In a fresh process: calibrate a log with select_g_sensitivity under cProfile; print its
#: CPU seconds, the integrations of the motions (calls of _rotations) and the top functions.
PROFILE = r"""
import cProfile, io, os, pstats, sys, time
os.environ["OPENBLAS_NUM_THREADS"] = "1"
from fieldcal import api, gyro
from fieldcal.io import formats
inner, stats = gyro.select_g_sensitivity, []
def profiled(*args, **kwargs):
    profile = cProfile.Profile(time.process_time)
    out = profile.runcall(inner, *args, **kwargs)
    stats.append(pstats.Stats(profile))
    return out
gyro.select_g_sensitivity = profiled
api.calibrate(formats.read(sys.argv[1]), force=True)
total = stats[0]
for more in stats[1:]:
    total.add(more)
print("calls", len(stats))
print("cpu", total.total_tt)
print("integrations", sum(n for (f, _, name), (_, n, *_) in total.stats.items()
                          if name == "_rotations"))
print("jacobians", sum(n for (f, _, name), (_, n, *_) in total.stats.items()
                       if name == "_jacobian" and f.endswith("gsens.py")))
text = io.StringIO()
total.stream = text
total.sort_stats("tottime").print_stats(8)
rows = text.getvalue().splitlines()
head = next(i for i, line in enumerate(rows) if line.strip().startswith("ncalls"))
for line in rows[head + 1:]:
    if line.strip():
        print("top", line.strip())
"""
#: bench/floors.py's logs: the Xsens-like one, and its 1 kHz one with fewer poses.
XSENS = {"poses": "random", "n_poses": 30, "hold_s": 14.6}
MID = {"rate_hz": 1000.0, "poses": "random", "hold_s": 23.0}


def _env(src: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(src)}


def _timed(argv: list[str], env: dict[str, str]) -> float:
    start = dt.datetime.now()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return (dt.datetime.now() - start).total_seconds()


def _figures(argv: list[str], env: dict[str, str]) -> tuple[dict[str, float], list[str]]:
    done = subprocess.run(argv, env=env, check=True, capture_output=True, text=True)
    lines = done.stdout.splitlines()
    numbers = {line.split()[0]: float(line.split()[1]) for line in lines
               if len(line.split()) == 2 and line.split()[0] != "top"}
    return numbers, [line[4:] for line in lines if line.startswith("top ")]


def _write_logs(folder: Path, mid_poses: int) -> dict[str, Path]:
    """The Xsens-like log as bench/floors.py writes it (seed 1), and the 1 kHz one (seed 3)."""
    sys.path.insert(0, str(SRC))
    import numpy as np  # noqa: PLC0415
    import pyarrow as pa  # noqa: PLC0415
    import pyarrow.csv as pa_csv  # noqa: PLC0415

    from fieldcal import simulate  # noqa: PLC0415

    logs = {"xsens": folder / "xsens.csv"}
    sim = simulate.simulate(simulate.SimConfig(**XSENS), np.random.default_rng(1))
    with logs["xsens"].open("w", encoding="utf-8") as stream:
        simulate.write_csv(sim, stream)
    if mid_poses:
        # pyarrow's writer (shortest round-trip digits), as bench/floors.py writes its 10^7 rows.
        sim = simulate.simulate(simulate.SimConfig(**MID, n_poses=mid_poses,
                                                   mag=simulate.MagConfig()),
                                np.random.default_rng(3))
        parts = [sim.t_s[:, None], sim.accel_raw, sim.gyro_raw, sim.mag_raw]
        columns = [column for part in parts for column in np.asarray(part).T]
        logs["mid"] = folder / "mid.csv"
        pa_csv.write_csv(pa.table(dict(zip(simulate.csv_columns(sim), columns, strict=True))),
                         logs["mid"])
    return logs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--before", type=Path, help="another source tree, measured alongside")
    parser.add_argument("--mid-poses", type=int, default=60)
    parser.add_argument("--mid-reps", type=int, default=1)
    args = parser.parse_args()
    trees = {"after": SRC, **({"before": args.before.resolve()} if args.before else {})}
    for src in trees.values():
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True)
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        logs = _write_logs(folder, args.mid_poses if args.mid_reps else 0)
        sizes = {name: sum(1 for _ in path.open()) - 1 for name, path in logs.items()}
        runs: dict[str, list[float]] = {}
        for _ in range(args.reps):
            runs.setdefault("loadtxt", []).append(_timed(
                [sys.executable, "-c", LOADTXT.format(log=str(logs["xsens"]))], _env(SRC)))
            for tree, src in trees.items():
                for sensors in ("accel", "accel,gyro"):
                    argv = [sys.executable, "-m", "fieldcal", "calibrate", str(logs["xsens"]),
                            "-o", str(folder / "out.json"), "-q", "--overwrite", "--sensors",
                            sensors]
                    runs.setdefault(f"{tree} {sensors}", []).append(_timed(argv, _env(src)))
        mid: dict[str, dict[str, list[float]]] = {}
        for _ in range(args.mid_reps if "mid" in logs else 0):
            work = {"pyarrow.csv": ([sys.executable, "-c", ARROW, str(logs["mid"])], SRC)}
            work |= {tree: ([sys.executable, "-m", "fieldcal", "calibrate", str(logs["mid"]),
                             "-o", str(folder / "mid.json"), "-q", "--overwrite", "--force"],
                            src) for tree, src in trees.items()}
            for name, (argv, src) in work.items():
                got, _ = _figures([sys.executable, "-c", CHILD, *argv], _env(src))
                for key, value in got.items():
                    mid.setdefault(name, {}).setdefault(key, []).append(value)
        profiles = {(log, tree): _figures([sys.executable, "-c", PROFILE, str(path)], _env(src))
                    for log, path in logs.items() for tree, src in trees.items()}
    _write(args, sizes, runs, mid, profiles)


def _write(args: argparse.Namespace, sizes: dict[str, int], runs: dict[str, list[float]],
           mid: dict[str, dict[str, list[float]]],
           profiles: dict[tuple[str, str], tuple[dict[str, float], list[str]]]) -> None:
    median = {key: statistics.median(values) for key, values in runs.items()}
    floor = median.pop("loadtxt")
    now = dt.datetime.now(dt.timezone.utc)
    lines = [
        BEGIN,
        "## The gyro's fits (bench/floors_gyro.py)",
        "",
        f"`python3 bench/floors_gyro.py --reps {args.reps}"
        + (" --before BEFORE/src" if args.before else "")
        + f" --mid-poses {args.mid_poses} --mid-reps {args.mid_reps}` at "
        f"{git_commit() or 'a checkout'}, {now:%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores "
        f"(shared with other work, load {os.getloadavg()[0]:.1f}: compare ratios, not "
        f"seconds). Fresh processes, interleaved, medians of {args.reps}; `before` is the tree "
        "given with --before.",
        "",
        f"### calibrate of the Xsens-like log ({sizes['xsens']:,} rows, t + accel + gyro, "
        "100 Hz)",
        "",
        f"The floor is `np.loadtxt` of the file, {floor:.3f} s.",
        "",
        "| tree | sensors | wall (s) | ratio to loadtxt | goal |",
        "|---|---|---|---|---|",
    ]
    for key, value in median.items():
        tree, sensors = key.split(" ")
        goal = "≤ 1.5" if sensors == "accel" else "≤ 2"
        lines.append(f"| {tree} | {sensors} | {value:.3f} | {value / floor:.2f} | {goal} |")
    if mid:
        cpu_floor = statistics.median(mid["pyarrow.csv"]["cpu"])
        lines += ["", f"### calibrate --force of a {sizes['mid']:,}-row 1 kHz accel + gyro + "
                  f"mag log ({args.mid_poses} poses held 23 s)", "",
                  f"CPU is user + system of the whole process; the floor is a "
                  f"`pyarrow.csv.read_csv` of the file, {cpu_floor:.1f} s of CPU; median of "
                  f"{args.mid_reps}.", "",
                  "| run | wall (s) | CPU (s) | CPU ratio to pyarrow.csv | goal |",
                  "|---|---|---|---|---|"]
        for name, got in mid.items():
            cpu = statistics.median(got["cpu"])
            lines.append(f"| {name} | {statistics.median(got['wall']):.1f} | {cpu:.1f} | "
                         f"{cpu / cpu_floor:.2f} | {'' if name == 'pyarrow.csv' else '≤ 1.2'} |")
    lines += _profile_lines(profiles, sizes)
    lines += [END]
    write_section(RESULTS, lines)
    print("\n".join(lines))


def _profile_lines(profiles: dict[tuple[str, str], tuple[dict[str, float], list[str]]],
                   sizes: dict[str, int]) -> list[str]:
    lines = ["", "### cProfile of `gyro.select_g_sensitivity` as calibrate calls it", "",
             "CPU time under the profiler (which inflates Python-heavy code), one thread; "
             "integrations are the calls of the motions' integration (`_rotations`, each "
             "of all the motions' samples), Jacobians those of the g-sensitive fit's.", "",
             "| log | tree | calls | CPU (s) | integrations | Jacobians |",
             "|---|---|---|---|---|---|"]
    for (log, tree), (got, _) in profiles.items():
        lines.append(f"| {log} ({sizes[log]:,} rows) | {tree} | {got['calls']:.0f} | "
                     f"{got['cpu']:.2f} | {got['integrations']:.0f} | "
                     f"{got['jacobians']:.0f} |")
    for (log, tree), (_, top) in profiles.items():
        # Module paths from the package or site-packages on: no checkout's own folders.
        top = [re.sub(r"\S*/(?:site-packages|src)/", "", line) for line in top]
        lines += ["", f"Top functions by own time, {log}, {tree} (ncalls, tottime, "
                  "percall, cumtime, percall, function):", "", "```", *top, "```"]
    return lines


if __name__ == "__main__":
    main()
