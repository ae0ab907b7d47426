#!/usr/bin/env python3
"""Ingest speed per format and ``apply`` throughput with peak memory.

    python3 bench/ingest.py               # ~6 min on 2 cores, writes bench/results/ingest.md
    python3 bench/ingest.py --quick       # small sizes, no results file (smoke test)

Part 1 (ingest): one simulated accel + gyro log (t, ax..gz: 7 float64 columns), tiled to
``--rows`` rows with time shifted so it keeps increasing, written by each ecosystem's own
writer: CSV (pyarrow.csv.write_csv, shortest round-trip floats), Parquet (pyarrow, snappy,
64 k row groups), Feather (pyarrow, lz4-free), HDF5 (h5py, chunked N x 3 datasets), MATLAB v7.3
(h5py with the 512-byte MATLAB header, 4 x N matrices t,x,y,z per triad, as the MPU6050 files)
and MATLAB v5 (scipy.io.savemat). Each is read in a fresh process through
``fieldcal.io.formats.read(...).chunks()`` (every sample checked, as calibrate reads it);
reported: wall time of the read, MB/s of the file's bytes, rows/s and the process's peak RSS.
The CSV is read with each of the reader's parsers (pyarrow's, used from csv.FAST_MIN_BYTES on
when pyarrow is installed, and numpy's, the fallback), also at several file sizes (where
pyarrow's import starts to pay, and memory at 4x the size); it is profiled (cProfile, top
functions) and compared with numpy.loadtxt of the whole file and pyarrow's streaming CSV
reader.

Part 2 (apply): ``fieldcal.apply.apply`` of a calibration (fitted on the simulated log)
from Parquet to Parquet and from CSV to CSV (with pyarrow's parser and writer, and with numpy's
parser and Python's writer, as without pyarrow), 1 and 4 million rows, in fresh processes:
rows/s and peak RSS. bench/ingest_big.py measures 1e7 and 1e8 rows.

Scratch files live in a temporary folder, deleted at the end.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "ingest.md"
NAMES = ["t", "ax", "ay", "az", "gx", "gy", "gz"]

#: Peak resident memory of this process since its exec (ru_maxrss would include the forking
#: parent's pages), MiB.
PEAK = "int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) / 1024"

READ = """
import sys, time
from pathlib import Path
from fieldcal.io import csv, formats
if len(sys.argv) > 2:
    csv.FAST_MIN_BYTES = int(sys.argv[2])
start = time.perf_counter()
rows = sum(len(c.t) for c in formats.read(Path(sys.argv[1])).chunks())
took = time.perf_counter() - start
print(rows, took, PEAK)
""".replace("PEAK", PEAK)

APPLY = """
import sys, time
from pathlib import Path
from fieldcal.calibration import Calibration
from fieldcal import apply
from fieldcal.io import csv, formats
if len(sys.argv) > 4:
    csv.FAST_MIN_BYTES = int(sys.argv[4])
cal = Calibration.load(sys.argv[1])
start = time.perf_counter()
rows = apply.apply(cal, formats.read(Path(sys.argv[2])), Path(sys.argv[3]), replace=True,
                   progress=False)
took = time.perf_counter() - start
print(rows, took, PEAK)
""".replace("PEAK", PEAK)

#: The CSV reader's two parsers, by the size from which pyarrow's is used (argv[2] of READ).
CSV_PATHS = {"pyarrow": "0", "numpy": str(1 << 62)}
#: File sizes (MB) at which both parsers are timed, to place csv.FAST_MIN_BYTES.
THRESHOLD_MB = (1, 4, 16, 64)

#: Other readers of the CSV, timed as the fieldcal read is (imports excluded).
BASELINES = {
    "numpy.loadtxt, whole file": (
        "import numpy as np", "np.loadtxt(sys.argv[1], delimiter=',', skiprows=1)"),
    "numpy.loadtxt, blocks of 50 000 lines": (
        "import numpy as np, itertools",
        "f = open(sys.argv[1]); f.readline()\n"
        "while len(np.loadtxt(list(itertools.islice(f, 50_000)), delimiter=',', ndmin=2)): pass"),
    "numpy.fromstring, 8 MiB blocks, line breaks made commas": (
        "import numpy as np",
        "f = open(sys.argv[1], 'rb'); f.readline(); table = bytes.maketrans(b'\\n', b',')\n"
        "while b := f.read(1 << 23):\n"
        "    b += f.readline()\n"
        "    np.fromstring(b.translate(table), sep=',').reshape(-1, 7)"),
    "pyarrow.csv.read_csv of each 8 MiB block (fieldcal's fast parser)": (
        "import io, pyarrow.csv as c",
        "f = open(sys.argv[1], 'rb'); f.readline()\n"
        "while b := f.read(1 << 23):\n"
        "    c.read_csv(io.BytesIO(b + f.readline()), "
        "read_options=c.ReadOptions(autogenerate_column_names=True))"),
    "pyarrow.csv.open_csv, streamed, 2 threads": (
        "import pyarrow.csv as c", "for b in c.open_csv(sys.argv[1]): pass"),
    "pyarrow.csv.open_csv, streamed, 1 thread": (
        "import pyarrow, pyarrow.csv as c\npyarrow.set_cpu_count(1)",
        "for b in c.open_csv(sys.argv[1], read_options=c.ReadOptions(use_threads=False)): "
        "pass"),
}


def simulated() -> np.ndarray:
    from fieldcal import simulate

    sim = simulate.simulate(simulate.SimConfig(), np.random.default_rng(1))
    return np.column_stack([sim.t_s, sim.accel_raw, sim.gyro_raw])


def tiled(base: np.ndarray, rows: int, start: int = 0) -> np.ndarray:
    """Rows ``start:start+rows`` of the log repeated end to end, its time kept increasing."""
    span = base[-1, 0] + (base[1, 0] - base[0, 0])
    index = np.arange(start, start + rows)
    out = base[index % len(base)].copy()
    out[:, 0] += (index // len(base)) * span
    return out


def write(kind: str, path: Path, base: np.ndarray, rows: int) -> None:
    """The log of ``rows`` rows in ``kind``, written a block at a time where the writer can."""
    block = 500_000
    if kind in ("CSV", "Parquet", "Feather"):
        import pyarrow as pa
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        def batches():
            for start in range(0, rows, block):
                data = tiled(base, min(block, rows - start), start)
                yield pa.record_batch([pa.array(data[:, i]) for i in range(7)], names=NAMES)

        schema = pa.schema([(n, pa.float64()) for n in NAMES])
        if kind == "CSV":
            with pcsv.CSVWriter(str(path), schema,
                                write_options=pcsv.WriteOptions(quoting_style="none")) as out:
                for batch in batches():
                    out.write_batch(batch)
        elif kind == "Parquet":
            with pq.ParquetWriter(str(path), schema) as out:
                for batch in batches():
                    out.write_table(pa.Table.from_batches([batch]), row_group_size=65_536)
        else:
            with pa.ipc.new_file(str(path), schema) as out:
                for batch in batches():
                    out.write_batch(batch)
        return
    if kind == "MATLAB v5":
        import scipy.io

        data = tiled(base, rows)
        scipy.io.savemat(path, {"t": data[:, 0], "accel": data[:, 1:4], "gyro": data[:, 4:7]})
        return
    import h5py

    mat = kind == "MATLAB v7.3"
    with h5py.File(path, "w", userblock_size=512 if mat else 0) as file:
        if mat:
            sets = {n: file.create_dataset(n, (4, rows), "f8", chunks=(4, 16_384))
                    for n in ("accelBuffer", "gyroBuffer")}
        else:
            sets = {"t": file.create_dataset("t", (rows,), "f8", chunks=(65_536,)),
                    "accel": file.create_dataset("accel", (rows, 3), "f8",
                                             chunks=(65_536, 3)),
                    "gyro": file.create_dataset("gyro", (rows, 3), "f8",
                                            chunks=(65_536, 3))}
        for start in range(0, rows, block):
            data = tiled(base, min(block, rows - start), start)
            stop = start + len(data)
            if mat:
                sets["accelBuffer"][:, start:stop] = data[:, [0, 1, 2, 3]].T
                sets["gyroBuffer"][:, start:stop] = data[:, [0, 4, 5, 6]].T
            else:
                sets["t"][start:stop] = data[:, 0]
                sets["accel"][start:stop] = data[:, 1:4]
                sets["gyro"][start:stop] = data[:, 4:7]
    if mat:
        with open(path, "r+b") as stream:
            stream.write(b"MATLAB 7.3 MAT-file, Platform: bench, HDF5 schema 1.00 .".ljust(116))


def child(code: str, *args: str) -> tuple[int, float, float]:
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(done.stderr)
    rows, took, rss = done.stdout.split()
    return int(rows), float(took), float(rss)


def timed(setup: str, code: str, *args: str) -> float:
    """Seconds ``code`` takes in a fresh process after ``setup`` (imports)."""
    script = (f"import sys, time\n{setup}\nstart = time.perf_counter()\n{code}\n"
              "print(time.perf_counter() - start)")
    done = subprocess.run([sys.executable, "-c", script, *args], capture_output=True,
                          text=True, check=True)
    return float(done.stdout)


def csv_imports(path: Path) -> str:
    code = ("import sys\nfrom pathlib import Path\nfrom fieldcal.io import formats\n"
            "for c in formats.read(Path(sys.argv[1])).chunks(): break\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'pyarrow', 'h5py', 'scipy'}))")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                          text=True, check=True)
    return done.stdout.strip().replace("[]", "none")


def import_ms(module: str) -> float:
    """Cumulative import time of ``module`` (median of 5 fresh processes), ms."""
    times = []
    for _ in range(5):
        done = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                              capture_output=True, text=True, check=True)
        line = next(row for row in done.stderr.splitlines() if row.endswith(f"| {module}"))
        times.append(int(line.split("|")[1]) / 1000)
    return statistics.median(times)


def profile_csv(path: Path) -> list[str]:
    code = ("import cProfile, pstats, sys\nfrom pathlib import Path\n"
            "from fieldcal.io import formats\n"
            "p = cProfile.Profile(); p.enable()\n"
            "for c in formats.read(Path(sys.argv[1])).chunks(): pass\n"
            "p.disable(); s = pstats.Stats(p); s.sort_stats('tottime')\n"
            "total = sum(v[2] for v in s.stats.values())\n"
            "for f, v in sorted(s.stats.items(), key=lambda kv: -kv[1][2])[:8]:\n"
            "    print(f'{v[2]:.2f}|{100 * v[2] / total:.0f}|{f[2]} ({Path(f[0]).name}:{f[1]})')")
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                          text=True, check=True)
    return done.stdout.splitlines()


def git_hash() -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, cwd=HERE)
    return done.stdout.strip() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rows", type=int, default=2_000_000)
    parser.add_argument("--reps", type=int, default=3, help="ingest runs per format (median)")
    args = parser.parse_args()
    rows = 100_000 if args.quick else args.rows
    apply_sizes = {"Parquet": (50_000, 200_000), "CSV": (50_000, 200_000)} if args.quick else {
        "Parquet": (1_000_000, 4_000_000), "CSV": (1_000_000, 4_000_000)}
    base = simulated()
    lines = ["# fieldcal ingest and apply benchmark", "",
             f"- date: {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}",
             f"- git: {git_hash()}",
             f"- machine: {os.cpu_count()} cores, {platform.platform()}",
             f"- python {platform.python_version()}, numpy {np.__version__}",
             f"- command: `python3 bench/ingest.py{' --quick' if args.quick else ''}`", "",
             f"## 1. Ingest: {rows} rows of t, ax..gz (7 float64 columns)", "",
             f"Fresh process each, median of {args.reps} runs (the machine is noisy: the same "
             "read varies by up to 30 % between runs); `formats.read(path).chunks()` to the end "
             "(every sample checked), imports included (pyarrow's is ~0.15 s). MB/s is of the "
             "file's bytes; a binary file is ~2.3x smaller than the CSV "
             "of the same samples, so rows/s compares formats.", "",
             "| format | file MB | read s | MB/s | rows/s | peak RSS MiB |",
             "|---|---|---|---|---|---|"]
    results = {}
    with tempfile.TemporaryDirectory(prefix="fieldcal-ingest-") as folder:
        scratch = Path(folder)
        suffix = {"CSV": "csv", "Parquet": "parquet", "Feather": "feather", "HDF5": "h5",
                  "MATLAB v7.3": "mat", "MATLAB v5": "v5.mat"}
        for kind, ext in suffix.items():
            path = scratch / f"log.{ext}"
            write(kind, path, base, rows)
            size = path.stat().st_size / 1e6
            for label, extra in ({f"CSV, {name} parser": [at] for name, at in CSV_PATHS.items()}
                                 if kind == "CSV" else {kind: []}).items():
                runs = [child(READ, str(path), *extra) for _ in range(args.reps)]
                assert all(run[0] == rows for run in runs), kind
                took = statistics.median(run[1] for run in runs)
                rss = max(run[2] for run in runs)
                results[label] = (size, took, rss)
                lines.append(f"| {label} | {size:.0f} | {took:.2f} | {size / took:.0f} | "
                             f"{rows / took:,.0f} | {rss:.0f} |")
                print(lines[-1], flush=True)
            if kind != "CSV":
                path.unlink()
        csv = scratch / "log.csv"
        lines += ["", "### The CSV parsers by file size (where pyarrow's starts to pay)", "",
                  "Each file the head of the log above; fresh process each, median of "
                  f"{args.reps}, pyarrow's import included. Memory at 4x the size above: the "
                  "last row.", "",
                  "| file MB | rows | pyarrow s | pyarrow MB/s | pyarrow peak MiB | numpy s "
                  "| numpy MB/s | numpy peak MiB |", "|---|---|---|---|---|---|---|---|"]
        per_row = results["CSV, numpy parser"][0] * 1e6 / rows
        for target in ((1, 4) if args.quick else THRESHOLD_MB) + (
                4 * results["CSV, numpy parser"][0],):
            count = int(target * 1e6 / per_row)
            head = scratch / "head.csv"
            write("CSV", head, base, count)
            size = head.stat().st_size / 1e6
            cells = [f"{size:.0f}", f"{count:,}"]
            for at in CSV_PATHS.values():
                runs = [child(READ, str(head), at) for _ in range(args.reps)]
                took = statistics.median(run[1] for run in runs)
                cells += [f"{took:.3f}", f"{size / took:.0f}", f"{max(r[2] for r in runs):.0f}"]
            lines.append(f"| {' | '.join(cells)} |")
            print(lines[-1], flush=True)
            head.unlink()
        lines += ["", "### Where the CSV read's time goes", "",
                  "Other readers of the same file (fresh process, imports excluded):", "",
                  "| reader | s | MB/s |", "|---|---|---|"]
        for name, (setup, code) in BASELINES.items():
            took = statistics.median(timed(setup, code, str(csv)) for _ in range(args.reps))
            size = results["CSV, numpy parser"][0]
            lines.append(f"| {name} | {took:.2f} | {size / took:.0f} |")
            print(lines[-1], flush=True)
        small = scratch / "small.csv"
        write("CSV", small, base, 7_000)
        lines += ["", "Start-up on the CSV path: optional modules imported by `formats.read` "
                  f"of a {small.stat().st_size / 1e6:.1f} MB CSV: {csv_imports(small)}, of the "
                  f"{results['CSV, numpy parser'][0]:.0f} MB one: {csv_imports(csv)}; "
                  "`-X importtime` of "
                  f"`import fieldcal.io.formats`: {import_ms('fieldcal.io.formats'):.1f} ms "
                  f"cumulative (`fieldcal.io.csv`: {import_ms('fieldcal.io.csv'):.1f} ms).",
                  "", "cProfile of the fieldcal CSV read, pyarrow's parser (tottime, top "
                  "functions):", "",
                  "| s | % | function |", "|---|---|---|"]
        lines += [f"| {' | '.join(row.split('|'))} |" for row in profile_csv(csv)]
        csv.unlink()

        from fieldcal import api
        from fieldcal.recording import Recording

        calibration = scratch / "cal.json"
        api.calibrate(Recording.from_arrays(t=base[:, 0], accel=base[:, 1:4],
                                            gyro=base[:, 4:7])).save(calibration)
        lines += ["", "## 2. Apply: rows/s and peak memory at several sizes", "",
                  "`apply.apply(cal, formats.read(IN), OUT)`, fresh process each; a row is t "
                  "and 6 values (accel calibrated, gyro passed through).", "",
                  "| input -> output | rows | s | rows/s | peak RSS MiB | 1e8 rows at this rate |",
                  "|---|---|---|---|---|---|"]
        runs = [("Parquet", "parquet", "", [])] + [
            ("CSV", "csv", f", {name} parser and writer", [at]) for name, at in CSV_PATHS.items()]
        for kind, ext, how, extra in runs:
            for size in apply_sizes[kind]:
                source, target = scratch / f"in.{ext}", scratch / f"out.{ext}"
                write(kind, source, base, size)
                got, took, rss = child(APPLY, str(calibration), str(source), str(target),
                                       *extra)
                assert got == size
                lines.append(f"| {kind} -> {kind}{how} | {size:,} | {took:.1f} | "
                             f"{size / took:,.0f} | {rss:.0f} | "
                             f"{1e8 / (size / took) / 60:.0f} min |")
                print(lines[-1], flush=True)
                source.unlink()
                target.unlink()
    if not args.quick:
        RESULTS.write_text("\n".join(lines) + "\n", encoding="utf-8")
        print(f"wrote {RESULTS}")
    print(json.dumps({k: round(v[0] / v[1], 1) for k, v in results.items()}))


if __name__ == "__main__":
    main()
