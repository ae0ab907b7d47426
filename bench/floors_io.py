#!/usr/bin/env python3
"""Issue 20's reader and report rows: fieldcal against its floor, side by side in one run.

    python3 bench/floors_io.py [--reps 3] [--before OLD/src] [--rows 1e6] [--h5-rows 1e7]
                               [--only hdf5 bags report]

Every figure is a median over ``--reps`` fresh processes, interleaved (floor, after, before,
floor, ...) so the machine's load falls on all alike:

- HDF5: every chunk of ``formats.read`` of a file of t and nine triad columns (1-D float64
  datasets, chunks of 65,536 samples, 10^7 rows: 800 MB), against h5py reading every dataset
  whole (``dataset[()]``);
- ROS 2 bags, sqlite3 and MCAP storage: every chunk of ``formats.read`` of ``--rows`` Imu
  messages at 1 kHz and a tenth as many MagneticField messages at 100 Hz, against rosbags'
  own iteration of the raw messages (``Reader.messages()``, nothing decoded);
- the report of a 12,000-row point set (``fieldcal report CAL LOG -o PAGE``) against its
  ``fieldcal calibrate LOG -o CAL``; beside it, what any report pays before drawing its own
  figures: Python, numpy and matplotlib imported and one minimal SVG figure saved.

The files are written into a temporary folder (the bag's messages are one message serialised
by rosbags, copied with the stamps and values patched). Writes its section of
bench/results/floors.md (bench/floors.py's sections are kept as they are).
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import git_commit, write_section

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
RESULTS = HERE / "results" / "floors.md"
#: The results' section in floors.md, one per set of works measured (``--only``).
MARK = "<!-- bench/floors_io.py{only}: {edge} -->"

#: In a fresh process, what each work reads; printed 'rows N'.
READ_ALL = r"""
import sys
from fieldcal.io import formats
print("rows", sum(len(chunk.t) for chunk in formats.read(sys.argv[1]).chunks()))
"""
H5PY_ALL = r"""
import sys, h5py
with h5py.File(sys.argv[1], "r") as file:
    print("rows", len([file[name][()] for name in file][0]))
"""
ROSBAGS_ALL = r"""
import sys
from pathlib import Path
from rosbags.rosbag2 import Reader
with Reader(Path(sys.argv[1])) as reader:
    print("rows", sum(1 for _ in reader.messages()))
"""
#: A report's floor: matplotlib imported as fieldcal.figures imports it, one SVG figure saved.
MINIMAL_SVG = r"""
import io, matplotlib
matplotlib.use("Agg")
from matplotlib.figure import Figure
fig = Figure(figsize=(7.5, 3.0))
fig.subplots().plot([0.0, 1.0], [0.0, 1.0])
fig.savefig(io.StringIO(), format="svg")
print("rows", 2)
"""
NAMES = ["t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"]


def write_h5(path: Path, rows: int) -> None:
    """t and nine columns of float64, chunked as h5py users chunk long series."""
    import h5py  # noqa: PLC0415 - the bench's own needs

    rng = np.random.default_rng(1)
    with h5py.File(path, "w") as file:
        for name in NAMES:
            column = np.arange(rows) / 1000.0 if name == "t" else rng.normal(size=rows)
            file.create_dataset(name, data=column, chunks=(65_536,))


def _template(store: object, msgtype: str) -> bytes:
    types = store.types  # type: ignore[attr-defined]
    head = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="imu")
    v = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    if msgtype.endswith("Imu"):
        msg = types[msgtype](
            header=head, orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                           w=1.0),
            orientation_covariance=np.zeros(9), linear_acceleration=v,
            linear_acceleration_covariance=np.zeros(9), angular_velocity=v,
            angular_velocity_covariance=np.zeros(9))
    else:
        msg = types[msgtype](header=head, magnetic_field=v, magnetic_field_covariance=np.zeros(9))
    return bytes(store.serialize_cdr(msg, msgtype))  # type: ignore[attr-defined]


def write_bag(path: Path, rows: int, storage: str) -> None:
    """A ROS 2 bag: ``rows`` Imu at 1 kHz, rows / 10 MagneticField at 100 Hz, in stamp order."""
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    store = get_typestore(Stores.LATEST)
    rng = np.random.default_rng(1)
    streams = []
    for topic, msgtype, count, rate, picked, tail in (
            ("/imu/data", "sensor_msgs/msg/Imu", rows, 1000.0, [25, 26, 27, 13, 14, 15], 37),
            ("/imu/mag", "sensor_msgs/msg/MagneticField", rows // 10, 100.0, [0, 1, 2], 12)):
        raw = np.frombuffer(_template(store, msgtype), np.uint8)
        block = np.tile(raw, (count, 1))
        t = 1.7e9 + np.arange(count) / rate
        sec = np.floor(t).astype(np.int64)
        nanosec = np.minimum(np.round((t - sec) * 1e9).astype(np.int64), 10**9 - 1)
        block[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(-1, 4)
        block[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(-1, 4)
        floats = block[:, len(raw) - 8 * tail:].copy().view("<f8")
        floats[:, picked] = rng.normal(size=(count, len(picked)))
        block[:, len(raw) - 8 * tail:] = floats.view(np.uint8)
        streams.append((topic, msgtype, sec * 10**9 + nanosec, block))
    events = sorted((int(at), k, i) for k, (_, _, stamps, _) in enumerate(streams)
                    for i, at in enumerate(stamps))
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connections = [writer.add_connection(topic, msgtype, typestore=store)
                       for topic, msgtype, _, _ in streams]
        for at, k, i in events:
            writer.write(connections[k], at, streams[k][3][i].tobytes())


def _env(src: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(src)}


def _timed(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of a fresh process, s."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = dt.datetime.now()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    wall = (dt.datetime.now() - start).total_seconds()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _point_set(folder: Path) -> tuple[Path, Path]:
    log, cal = folder / "points.csv", folder / "points.json"
    subprocess.run([sys.executable, "-m", "fieldcal", "simulate", "-o", str(log), "--truth",
                    str(folder / "points.truth.json"), "--points", "12000", "--no-gyro"],
                   env=_env(SRC), check=True, stdout=subprocess.DEVNULL)
    subprocess.run([sys.executable, "-m", "fieldcal", "calibrate", str(log), "-o", str(cal),
                    "-q"], env=_env(SRC), check=True)
    return log, cal


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--before", type=Path, help="another source tree, measured alongside")
    parser.add_argument("--rows", type=float, default=1e6, help="Imu messages of the bags")
    parser.add_argument("--h5-rows", type=float, default=1e7, help="rows of the HDF5 file")
    parser.add_argument("--only", nargs="+", choices=("hdf5", "bags", "report"),
                        default=("hdf5", "bags", "report"), help="the works measured")
    args = parser.parse_args()
    trees = {"after": SRC, **({"before": args.before.resolve()} if args.before else {})}
    for src in trees.values():
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True)
    py = sys.executable
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        works: dict[str, tuple[list[str], list[str]]] = {}
        sizes: dict[str, int] = {}
        if "hdf5" in args.only:
            h5 = folder / "log.h5"
            write_h5(h5, int(args.h5_rows))
            works["hdf5"] = ([py, "-c", H5PY_ALL, str(h5)], [py, "-c", READ_ALL, str(h5)])
            sizes["hdf5"] = h5.stat().st_size
        for storage in ("sqlite3", "mcap") if "bags" in args.only else ():
            path = folder / f"bag-{storage}"
            write_bag(path, int(args.rows), storage)
            works[f"bag {storage}"] = ([py, "-c", ROSBAGS_ALL, str(path)],
                                       [py, "-c", READ_ALL, str(path)])
            sizes[f"bag {storage}"] = sum(f.stat().st_size for f in path.iterdir())
        if "report" in args.only:
            log, cal = _point_set(folder)
            works["report"] = ([py, "-m", "fieldcal", "calibrate", str(log), "-o",
                                str(folder / "again.json"), "-q", "--overwrite"],
                               [py, "-m", "fieldcal", "report", str(cal), str(log), "-o",
                                str(folder / "page.html"), "-q", "--overwrite"])
        runs: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for _ in range(args.reps):
            for work, (floor, ours) in works.items():
                # A library's floor is the same for every tree; the report's is the tree's own
                # calibrate.
                if work != "report":
                    runs.setdefault((work, "floor"), []).append(_timed(floor, _env(SRC)))
                for tree, src in trees.items():
                    if work == "report":
                        runs.setdefault((work, f"{tree} floor"), []).append(
                            _timed(floor, _env(src)))
                    runs.setdefault((work, tree), []).append(_timed(ours, _env(src)))
            if "report" in works:
                runs.setdefault(("matplotlib", "floor"), []).append(
                    _timed([py, "-c", MINIMAL_SVG], _env(SRC)))
    _write(runs, sizes, trees, args)


def _write(runs: dict[tuple[str, str], list[tuple[float, float]]], sizes: dict[str, int],
           trees: dict[str, Path], args: argparse.Namespace) -> None:
    median = {key: statistics.median(wall for wall, _ in values) for key, values in runs.items()}
    cpu = {key: statistics.median(used for _, used in values) for key, values in runs.items()}
    rows = int(args.rows)
    now = dt.datetime.now(dt.timezone.utc)
    only = "" if len(args.only) == 3 else f" --only {' '.join(args.only)}"
    begin, end = MARK.format(only=only, edge="begin"), MARK.format(only=only, edge="end")
    lines = [
        begin,
        "## Readers and the report (bench/floors_io.py)",
        "",
        f"`python3 bench/floors_io.py --reps {args.reps}"
        + (" --before BEFORE/src" if "before" in trees else "")
        + only
        + f"` at {git_commit() or 'a checkout'}, {now:%Y-%m-%d %H:%M} UTC, "
        f"{os.cpu_count()} cores (shared with other work, load "
        f"{os.getloadavg()[0]:.1f}: compare ratios, not seconds). Fresh processes, "
        f"interleaved, medians of {args.reps}; `before` is the tree given with --before. "
        "Wall time, and the CPU time (user + system) of the process, which a loaded machine "
        "inflates less.",
        "",
        "| work | floor | floor (s) | floor CPU (s) | tree | fieldcal (s) | fieldcal CPU (s) "
        "| ratio | CPU ratio | goal |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    mb = {work: size / 1e6 for work, size in sizes.items()}
    what = {
        "hdf5": (f"HDF5 read, {mb.get('hdf5', 0):.0f} MB ({int(args.h5_rows):,} rows x 10 "
                 "columns)", "h5py read-all", "≤ 1.5"),
        "bag sqlite3": (f"ROS 2 bag (sqlite3) read, {rows:,} Imu + {rows // 10:,} "
                        f"MagneticField ({mb.get('bag sqlite3', 0):.0f} MB)",
                        "rosbags' raw iteration", "≤ 1.3"),
        "bag mcap": (f"ROS 2 bag (MCAP) read, same messages ({mb.get('bag mcap', 0):.0f} MB)",
                     "rosbags' raw iteration", "≤ 1.3"),
        "report": ("report of a 12,000-row point set", "its calibrate", "≤ 1.5"),
    }
    for work, (label, floor_name, goal) in what.items():
        if (work, "after") not in runs:
            continue
        for tree in trees:
            base = (work, f"{tree} floor") if work == "report" else (work, "floor")
            floor, ours = median[base], median[(work, tree)]
            lines.append(f"| {label} | {floor_name} | {floor:.2f} | {cpu[base]:.2f} | {tree} | "
                         f"{ours:.2f} | {cpu[(work, tree)]:.2f} | {ours / floor:.2f} | "
                         f"{cpu[(work, tree)] / cpu[base]:.2f} | {goal} |")
    if ("matplotlib", "floor") in runs:
        # What no report can go below: the same ratio for matplotlib's import and one figure.
        base, mpl = ("report", "after floor"), ("matplotlib", "floor")
        lines.append(f"| Python, numpy, matplotlib imported, one minimal SVG figure saved (no "
                     f"fieldcal) | after's calibrate | {median[base]:.2f} | {cpu[base]:.2f} | - "
                     f"| {median[mpl]:.2f} | {cpu[mpl]:.2f} | "
                     f"{median[mpl] / median[base]:.2f} | {cpu[mpl] / cpu[base]:.2f} | - |")
    lines += [end]
    write_section(RESULTS, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
