"""Fuzz the CSV reader and the ``inspect``, ``calibrate`` and ``apply`` commands with mangled logs.

    python3 bench/fuzz.py [--examples N] [--seed S] [--timeout S]
    python3 bench/fuzz.py calfile [--inputs N] [--seed S] [--timeout S] [--keep DIR]
    python3 bench/fuzz.py readers [--inputs N] [--seed S] [--timeout S] [--keep DIR]

Each example mangles a small simulated log (byte flips, truncation, odd tokens, extra or missing
fields, CRLF, BOM) and runs the three commands through ``fieldcal.cli.run`` in a child process
with a time limit. A run passes when it exits 0, 2 or 3, never 1, within the limit, with no
traceback and at most one ``error:`` line. Prints a summary; exits 1 if any example failed.
tests/test_fuzz.py runs the same mangling in-process on fewer examples.

``calfile`` fuzzes calibration files through apply, report and export (see
:func:`calfile_main`).

``readers`` fuzzes every reader (see :func:`readers_main`): mutated seed files of each format
through one command each, with a time limit, the peak memory of each run measured.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import pkgutil
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

TOKENS = ["inf", "-inf", "nan", "-nan", "1e309", "-1e309", "1e99", "1e308", "1_000", "\x00",
          "\ufeff", "\u0661\u0662\u0663", "\uff11", "", " ", "0x10", "1e", "--1", "\r", "\t",
          ",", ";", "\u2028", "\x1b[31m", "9" * 400]


def mangle(data: bytes, rng: random.Random) -> bytes:
    """One to three random edits of a log's bytes."""
    for _ in range(rng.randint(1, 3)):
        kind = rng.choice(["flip", "truncate", "token", "extra", "missing", "crlf", "bom",
                           "duplicate", "delete"])
        lines = data.split(b"\n")
        index = rng.randrange(len(lines))
        if kind == "flip" and data:
            at = rng.randrange(len(data))
            data = data[:at] + bytes([rng.randrange(256)]) + data[at + 1:]
        elif kind == "truncate":
            data = data[:rng.randrange(len(data) + 1)]
        elif kind == "token":
            fields = lines[index].split(b",")
            fields[rng.randrange(len(fields))] = rng.choice(TOKENS).encode()
            lines[index] = b",".join(fields)
            data = b"\n".join(lines)
        elif kind == "extra":
            lines[index] += b",1"
            data = b"\n".join(lines)
        elif kind == "missing":
            lines[index] = lines[index].rpartition(b",")[0]
            data = b"\n".join(lines)
        elif kind == "crlf":
            data = data.replace(b"\n", b"\r\n")
        elif kind == "bom":
            data = b"\xef\xbb\xbf" + data
        elif kind == "duplicate":
            lines.insert(index, lines[index])
            data = b"\n".join(lines)
        elif kind == "delete":
            del lines[index]
            data = b"\n".join(lines)
    return data


def base_log(folder: Path) -> tuple[bytes, Path]:
    """A short simulated log and its calibration."""
    from fieldcal.cli import run

    log, cal = folder / "base.csv", folder / "base.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--hold", "3",
                "--rate", "20", "--seed", "3"]) == 0
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    return log.read_bytes(), cal


def commands(log: Path, cal: Path, out: Path) -> list[list[str]]:
    return [["inspect", str(log)], ["calibrate", str(log), "-o", str(out.with_suffix(".json")),
                                    "-q"], ["apply", str(cal), str(log), "-o", str(out)]]


def check(code: int, err: str) -> str | None:
    """What is wrong with a run's outcome, or None."""
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error: ")]
    if code not in (0, 2, 3):
        return f"exit {code}: {err.strip()[-300:]}"
    if "Traceback" in err:
        return "traceback"
    if code != 0 and len(errors) != 1:
        return f"{len(errors)} error lines: {err[:300]!r}"
    if any(not line.isprintable() for line in lines):
        return f"unprintable stderr: {err[:200]!r}"
    # An error may go on in indented lines (each triad's reason: errors.CONTINUATION).
    if any(not line.startswith(("error: ", "warning: ", "note: "))
           and not (line.startswith("  ") and index > 0) for index, line in enumerate(lines)):
        return f"stray stderr: {err[:300]!r}"
    return None


def subcommand_args(name: str, doc: str | None, argv: list[str], *, inputs: int,
                    per: str) -> argparse.Namespace:
    """The options every fuzzing subcommand takes: --inputs, --seed, --timeout (seconds per
    ``per``) and --keep."""
    parser = argparse.ArgumentParser(prog=f"fuzz.py {name}", description=doc)
    parser.add_argument("--inputs", type=int, default=inputs)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=30.0, help=f"seconds per {per}")
    parser.add_argument("--keep", type=Path, help="copy each failing input into this folder")
    return parser.parse_args(argv)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per command")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    failures, codes = [], {0: 0, 2: 0, 3: 0}
    started = time.monotonic()
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        data, cal = base_log(folder)
        for example in range(args.examples):
            log = folder / "fuzz.csv"
            log.write_bytes(mangle(data, rng))
            for argv in commands(log, cal, folder / "out.csv"):
                try:
                    done = subprocess.run(
                        [sys.executable, "-c", "import sys; from fieldcal.cli import run; "
                         "sys.exit(run(sys.argv[1:]))", *argv, *(["--overwrite"] if
                                                              argv[0] == "apply" else [])],
                        capture_output=True, text=True, errors="replace", timeout=args.timeout)
                except subprocess.TimeoutExpired:
                    failures.append((example, argv[0], "hang", log.read_bytes()[:200]))
                    continue
                problem = check(done.returncode, done.stderr)
                codes[done.returncode] = codes.get(done.returncode, 0) + 1
                if problem:
                    failures.append((example, argv[0], problem, log.read_bytes()[:200]))
    seconds = time.monotonic() - started
    print(f"{args.examples} examples x 3 commands, seed {args.seed}, {seconds:.0f} s; "
          f"exit codes {codes}; {len(failures)} failures")
    for example, command, problem, head in failures[:20]:
        print(f"  example {example} {command}: {problem}\n    log starts {head!r}")
    return 1 if failures else 0


# ---------------------------------------------------------------------------------------------
# Calibration files: a real calibration's document mangled, read by apply, report and export

#: Number tokens written over a number of the file: what JSON forbids but Python's reader
#: takes, numbers beyond a float, subnormals, and magnitudes that overflow a correction.
CAL_NUMBERS = ["NaN", "Infinity", "-Infinity", "1e400", "-1e400", "1e-400", "5e-324", "1e-310",
               "1e300", "-1e300", "1e100", "0", "-0.0", "-1", "1.7976931348623157e308",
               "1" + "0" * 400, "7" * 5000, "-" + "9" * 4400, "3.0", "2"]
#: JSON values written over any value: other types, ragged and empty arrays, hostile text.
CAL_VALUES = ['"x"', '""', "null", "true", "false", "[]", "{}", "[1, 2]", "[[1, 2, 3], [4, 5]]",
              '[["a", "b", "c"], [1, 2, 3], [1, 2, 3]]', "[0, 0, 0]",
              "[[0, 0, 0], [0, 0, 0], [0, 0, 1]]", "[[1e-310, 0, 0], [0, 1, 0], [0, 0, 1]]",
              '"log.csv\\nCOMPASS_USE,0\\r\\n1\\t1\\tCAL_MAG0_EN\\t0\\t6"',
              '"a */ int x; /* \\u2028SM: [0]\\u0085# \\" \' : \\u0000"', '"\\ud800"',
              '"' + "s" * 5000 + '"', "[" + ", ".join(["[0.0, 1.0]"] * 3000) + "]",
              '"' + "\\n" * 2000 + '"']


def _paths(value: object, trail: tuple = ()) -> list[tuple]:
    """Every key path in a JSON value (dict keys and list indices)."""
    found = [trail]
    if isinstance(value, dict):
        for key, item in value.items():
            found += _paths(item, (*trail, key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            found += _paths(item, (*trail, index))
    return found


def _at(doc: object, path: tuple) -> object:
    for key in path:
        doc = doc[key]  # type: ignore[index]
    return doc


def mangle_calfile(text: str, rng: random.Random) -> bytes:
    """One to three edits of a calibration file: a number or a value replaced (CAL_NUMBERS,
    CAL_VALUES), a key deleted or added, a correction matrix made singular, subnormal, huge,
    negative or unstructured, deep nesting, a string made hostile; or the bytes edited (flips,
    truncation, BOM, invalid UTF-8, a repeated key)."""
    import json  # noqa: PLC0415

    doc = json.loads(text)
    fragments: dict[str, str] = {}

    def put(path: tuple, fragment: str) -> None:
        marker = f"@@fuzz{len(fragments)}@@"
        fragments[marker] = fragment
        if path:
            _at(doc, path[:-1])[path[-1]] = marker  # type: ignore[index]

    for _ in range(rng.randint(1, 3)):
        paths = _paths(doc)
        numbers = [p for p in paths if isinstance(_at(doc, p), int | float)
                   and not isinstance(_at(doc, p), bool)]
        kind = rng.choice(["number", "number", "value", "delete", "add", "matrix", "deep",
                           "string"])
        if kind == "number" and numbers:
            put(rng.choice(numbers), rng.choice(CAL_NUMBERS))
        elif kind == "value" and len(paths) > 1:
            put(rng.choice(paths[1:]), rng.choice(CAL_VALUES))
        elif kind == "delete":
            keyed = [p for p in paths[1:] if isinstance(p[-1], str)]
            if keyed:
                path = rng.choice(keyed)
                del _at(doc, path[:-1])[path[-1]]  # type: ignore[attr-defined]
        elif kind == "add":
            dicts = [p for p in paths if isinstance(_at(doc, p), dict)]
            put((*rng.choice(dicts), "fuzz"), rng.choice(CAL_VALUES + CAL_NUMBERS))
        elif kind == "matrix":
            sensor = rng.choice(list(doc.get("sensors", {})) or ["accel"])
            try:
                matrix = doc["sensors"][sensor]["correction"]["matrix"]
                import numpy as np  # noqa: PLC0415

                m = np.array(matrix, dtype=float)
                with np.errstate(over="ignore"):  # inf entries are one of the edits
                    changed = [m * 1e-310, m * 1e200, -m, m.T,
                               np.where(np.eye(3) > 0, m, 0.5), np.vstack([m[:2], m[0]]),
                               m * 0, np.diag([1.0, 1.0, 1e-300]) @ m]
                doc["sensors"][sensor]["correction"]["matrix"] = rng.choice(changed).tolist()
            except (KeyError, TypeError, ValueError):
                pass
        elif kind == "deep":
            depth = rng.choice([10, 500, 990, 5000, 100_000])
            dicts = [p for p in paths if isinstance(_at(doc, p), dict)]
            put((*rng.choice(dicts), "deep"), "[" * depth + "]" * depth)
        elif kind == "string":
            strings = [p for p in paths if isinstance(_at(doc, p), str)]
            exported = [p for p in strings if p[0] in ("source", "software")
                        or p[-2:-1] == ("units",)]  # the strings an export writes
            if exported and rng.random() < 0.5:
                strings = exported
            if strings:
                put(rng.choice(strings), rng.choice(CAL_VALUES[13:17] + CAL_VALUES[-1:]))
    out = json.dumps(doc, indent=rng.choice([None, 1, 2]))
    for marker, fragment in fragments.items():
        out = out.replace(f'"{marker}"', fragment)
    data = out.encode("utf-8", "surrogatepass")
    if rng.random() < 0.15:
        at = rng.randrange(len(data))
        edit = rng.choice(["flip", "truncate", "bom", "utf8", "repeat"])
        if edit == "flip":
            data = data[:at] + bytes([rng.randrange(256)]) + data[at + 1:]
        elif edit == "truncate":
            data = data[:at]
        elif edit == "bom":
            data = b"\xef\xbb\xbf" + data
        elif edit == "utf8":
            data = data[:at] + b"\xff\xfe" + data[at:]
        else:
            data = data.replace(b'"sensors": {', b'"sensors": {"accel": 1, ', 1)
    return data


CAL_FORMATS = ("px4", "ardupilot", "imu_tk", "imu_calib", "fusion", "c-header", "json")
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?f?")


def code_lines(fmt: str, text: str) -> set[str]:
    """The lines of an exported file as its target reads them, comments removed (``#`` lines,
    C's ``/* */``), split at every line break Python knows (a superset of each target's), with
    each number written N."""
    if fmt in ("fusion", "c-header"):
        text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return {_NUMBER.sub("N", line) for line in text.splitlines()
            if line.strip() and not (fmt not in ("fusion", "c-header") and line[0] == "#")}


def export_problem(fmt: str, path: Path, expected: dict[str, set[str]]) -> str | None:
    """A line of an exported file (see :func:`code_lines`) that the same export of the real
    calibration does not have: something a calibration file's strings added to it."""
    if fmt == "json" or not path.exists():
        return None
    extra = code_lines(fmt, path.read_text(encoding="utf-8")) - expected[fmt]
    return f"{fmt}: a line of its own: {sorted(extra)[0][:120]!r}" if extra else None


def expected_lines(text: str) -> dict[str, set[str]]:
    """:func:`code_lines` of each format's export of the real calibration ``text``."""
    import json  # noqa: PLC0415
    import warnings  # noqa: PLC0415

    from fieldcal import export  # noqa: PLC0415
    from fieldcal.calibration import Calibration  # noqa: PLC0415

    calibration = Calibration.from_dict(json.loads(text))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {fmt: {line for body in export.export(calibration, fmt).files.values()
                      for line in code_lines(fmt, body)} for fmt in CAL_FORMATS}


def calfile_commands(cal: Path, log: Path, folder: Path) -> list[tuple[str, list[str]]]:
    """apply, report and export in every format, each replacing its earlier output."""
    return [("apply", ["apply", str(cal), str(log), "-o", str(folder / "out.csv"),
                       "--overwrite"]),
            ("report", ["report", str(cal), "-o", str(folder / "r.html"), "--overwrite", "-q"]),
            *((f"export {fmt}", ["export", str(cal), "--format", fmt, "-o",
                                 str(folder / f"out.{fmt}"), "--overwrite"])
              for fmt in CAL_FORMATS)]


def _calfile_child(cal: Path, log: Path, folder: Path, results: Path,
                   expected: dict[str, set[str]]) -> None:
    """In a forked child: every command on ``cal``, one result line each into ``results``
    (name, status, problem), written as it finishes, so that a hang names its command."""
    import io  # noqa: PLC0415
    import json  # noqa: PLC0415

    from fieldcal.cli import run  # noqa: PLC0415

    with open(results, "w", encoding="utf-8") as out:
        for name, argv in calfile_commands(cal, log, folder):
            for stale in folder.glob("out.*"):
                stale.unlink()
            sys.stderr, sys.stdout = io.StringIO(), io.StringIO()
            status = run(argv)
            err = sys.stderr.getvalue()
            problem = check(status, err)
            if problem is None and name.startswith("export") and status == 0:
                fmt = name.split()[1]
                problem = export_problem(fmt, folder / f"out.{fmt}", expected)
            out.write(json.dumps([name, status, problem]) + "\n")
            out.flush()


def calfile_main(argv: list[str]) -> int:
    """Calibration files fuzzed: ``--inputs`` mangled copies (:func:`mangle_calfile`) of a
    real calibration of accel, gyro and mag, each read by apply, report and export in every
    format (:func:`calfile_commands`) in one forked child per input, with a time limit per
    input. A run passes when :func:`check` does and an exported file has no line the export of
    the real calibration lacks (:func:`export_problem`). Prints a markdown table of outcomes
    per command and the largest peak memory; exits 1 if any run failed."""
    import json  # noqa: PLC0415

    args = subcommand_args("calfile", calfile_main.__doc__, argv, inputs=3000, per="input")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    rng = random.Random(args.seed)
    names = ["apply", "report", *(f"export {fmt}" for fmt in CAL_FORMATS)]
    stats: dict[str, dict[str, int]] = {name: {} for name in names}
    failures: list[tuple[int, str, str]] = []
    peak = 0
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        log, base = folder / "base.csv", folder / "base.cal.json"
        made = subprocess.run(  # in a child: this process must stay free of threads to fork
            [sys.executable, "-c", "import sys; from fieldcal.cli import run; "
             "sys.exit(run(sys.argv[1:]))", "simulate",
             "-o", str(log), "--truth", str(folder / "t.json"), "--hold", "3", "--rate", "20",
             "--seed", "3", "--mag"], capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        made = subprocess.run(
            [sys.executable, "-c", "import sys; from fieldcal.cli import run; "
             "sys.exit(run(sys.argv[1:]))", "calibrate", str(log), "-o", str(base), "-q",
             "--sensors", "accel,gyro,mag", "--field", "50"], capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        text = base.read_text(encoding="utf-8")
        expected = expected_lines(text)
        import fieldcal.apply  # noqa: F401, PLC0415
        import fieldcal.cli  # noqa: F401, PLC0415 - imported once, before the forks
        import fieldcal.export  # noqa: F401, PLC0415
        import fieldcal.htmlreport  # noqa: F401, PLC0415

        cal, results = folder / "fuzz.cal.json", folder / "results.txt"
        started = time.monotonic()
        for index in range(args.inputs):
            data = mangle_calfile(text, rng)
            cal.write_bytes(data)
            results.unlink(missing_ok=True)
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    _calfile_child(cal, log, folder, results, expected)
                    code = 0
                finally:
                    os._exit(code)
            deadline = time.monotonic() + args.timeout
            while True:
                done, raw, usage = os.wait4(pid, os.WNOHANG)
                if done:
                    break
                if time.monotonic() > deadline:
                    os.kill(pid, signal.SIGKILL)
                    _, raw, usage = os.wait4(pid, 0)
                    break
                time.sleep(0.002)
            peak = max(peak, usage.ru_maxrss)
            lines = results.read_text(encoding="utf-8").splitlines() if results.exists() else []
            finished = [json.loads(line) for line in lines]
            for command, status, problem in finished:
                outcome = f"exit {status}" if problem is None or status not in (0, 2, 3) \
                    else "bad output"
                stats[command][outcome] = stats[command].get(outcome, 0) + 1
                if problem:
                    failures.append((index, command, problem))
            if len(finished) < len(names):
                command = names[len(finished)]
                hung = not done
                outcome = "hang" if hung else "child died"
                stats[command][outcome] = stats[command].get(outcome, 0) + 1
                failures.append((index, command, outcome))
            if args.keep and failures and failures[-1][0] == index:
                args.keep.mkdir(parents=True, exist_ok=True)
                (args.keep / f"{index}.cal.json").write_bytes(data)
        seconds = time.monotonic() - started
    outcomes = ["exit 0", "exit 2", "exit 3", "exit 1", "hang", "bad output", "child died"]
    print(f"{args.inputs} calibration files x {len(names)} commands, seed {args.seed}, "
          f"{args.timeout:g} s limit per file, {seconds:.0f} s; largest peak memory of a "
          f"child {peak / 1024:.0f} MiB")
    print("| command | " + " | ".join(outcomes) + " |\n|" + "---|" * (len(outcomes) + 1))
    for command in names:
        print(f"| {command} | " + " | ".join(str(stats[command].get(o, 0)) for o in outcomes)
              + " |")
    for index, command, problem in failures[:30]:
        print(f"  input {index} {command}: {str(problem)[:300]!r}")
    return 1 if failures else 0




# ---------------------------------------------------------------------------------------------
# Every reader: seed files of each format, generated here, mutated, read through the CLI

#: Reader -> file names of its seeds (a folder for ROS 2 bags): Parquet and MATLAB v5 both
#: compressed (the writers' default) and not, so that mutations reach the values too.
READERS = {"CSV": ("log.csv",), "Parquet": ("log.parquet", "plain.parquet"),
           "Feather": ("log.feather",), "HDF5": ("log.h5",),
           "MATLAB v5": ("log.mat", "plain.mat"), "MATLAB v7.3": ("log73.mat",),
           "ULog": ("log.ulg",), "DataFlash": ("log.bin",), "ROS 1 bag": ("log.bag",),
           "ROS 2 sqlite3": ("bag_sqlite3",), "ROS 2 MCAP": ("bag_mcap",),
           "MCAP": ("log.mcap",)}
#: Values written over a field: lengths and counts at their limits, readings far too large.
EXTREMES = [b"\x00\x00\x00\x00", b"\xff\xff\xff\xff", b"\xff\xff\xff\x7f", b"\x00\x00\x00\x80",
            b"\x01\x00", b"\xff\xff", b"\x00\x00",
            *(struct.pack("<d", v) for v in (1e200, -1e200, math.inf, math.nan, 0.0)),
            *(struct.pack("<f", v) for v in (3e38, math.inf, math.nan))]


def make_seeds(folder: Path) -> dict[str, Path]:
    """A small log of each format, written by the libraries (and tests' writers) that make
    them: a simulation (50 Hz, 14 poses of 3 s: accel and gyro, a field for the bags)."""
    import h5py  # noqa: PLC0415 - the optional readers' libraries, as the tests use them
    import numpy as np  # noqa: PLC0415
    import pyarrow as pa  # noqa: PLC0415
    import pyarrow.feather as feather  # noqa: PLC0415
    import pyarrow.parquet as parquet  # noqa: PLC0415
    import pyulog  # noqa: PLC0415
    import scipy.io  # noqa: PLC0415

    tests = Path(__file__).resolve().parents[1] / "tests"
    sys.path.insert(0, str(tests))
    import test_io_dataflash as df  # noqa: PLC0415 - the suite's own log writers
    import test_io_ros as ros  # noqa: PLC0415
    import test_io_ulog as ul  # noqa: PLC0415

    from fieldcal.simulate import SimConfig, simulate  # noqa: PLC0415

    sim = simulate(SimConfig(hold_s=3.0, rest_s=1.0, move_s=1.0, rate_hz=50.0),
                   np.random.default_rng(11))
    paths = {name: folder / files[0] for name, files in READERS.items()}
    columns = {"t": sim.t_s, **{f"a{k}": sim.accel_raw[:, i] for i, k in enumerate("xyz")},
               **{f"g{k}": sim.gyro_raw[:, i] for i, k in enumerate("xyz")}}
    lines = ["t,ax,ay,az,gx,gy,gz"] + [",".join(f"{v:.9g}" for v in row)
                                        for row in np.column_stack(list(columns.values()))]
    paths["CSV"].write_text("\n".join(lines) + "\n")
    table = pa.table(columns)
    parquet.write_table(table, paths["Parquet"], row_group_size=1000)
    parquet.write_table(table, folder / "plain.parquet", row_group_size=1000,
                        compression="none")
    feather.write_feather(table, paths["Feather"], chunksize=1000)
    with h5py.File(paths["HDF5"], "w") as file:
        file["t"] = sim.t_s
        file["accel"] = sim.accel_raw
        file["gyro"] = sim.gyro_raw
    scipy.io.savemat(paths["MATLAB v5"], {"t": sim.t_s, "accel": sim.accel_raw,
                                         "gyro": sim.gyro_raw}, do_compression=True)
    scipy.io.savemat(folder / "plain.mat", {"t": sim.t_s, "accel": sim.accel_raw,
                                           "gyro": sim.gyro_raw})
    with h5py.File(paths["MATLAB v7.3"], "w", userblock_size=512) as file:
        file["t"] = sim.t_s[None, :]
        file["accel"] = sim.accel_raw.T  # MATLAB stores a matrix transposed
    with open(paths["MATLAB v7.3"], "r+b") as stream:
        stream.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: fuzz".ljust(116))
    stamps = 30_000_000 + np.round(sim.t_s * 1e6).astype(np.int64)
    log = pyulog.ULog(str(ul.SAMPLE), ul.TOPICS)
    mag_stamps = np.arange(stamps[0] - 50_000, stamps[-1] + 150_000, 100_000)
    mag = np.column_stack([0.2 * np.cos(mag_stamps * 1e-6), 0.2 * np.sin(mag_stamps * 1e-6),
                           0.4 + 0 * mag_stamps])
    for data in log.data_list:  # as tests/test_io_ulog.py writes its log
        if data.multi_id == 0:
            ul.replaced(data, *{"sensor_accel": (stamps, sim.accel_raw),
                                "sensor_gyro": (stamps, sim.gyro_raw),
                                "sensor_mag": (mag_stamps, mag)}[data.name])
    log.write_ulog(str(paths["ULog"]))
    df.write_log(paths["DataFlash"], df.imu_messages(stamps, sim.accel_raw, sim.gyro_raw))
    for name, kind in (("ROS 1 bag", "ros1"), ("ROS 2 sqlite3", "sqlite3"),
                       ("ROS 2 MCAP", "mcap"), ("MCAP", "mcap-file")):
        made = ros.imu_bag(kind, folder / f"ros_{kind}", sim, mag=True)
        made.rename(paths[name])
    return paths


def mutate(data: bytes, rng: random.Random) -> bytes:
    """One to eight edits of a binary file: byte flips, a field overwritten with an extreme
    value (lengths 0 or 2^32-1, readings 1e200, NaN, inf), a span deleted, repeated or zeroed,
    the end cut. Half the edits fall in the first tenth of the file, where headers, schemas,
    definitions and indexes are (the ULog hang was a definition's length)."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        if not out:
            break
        head = rng.random() < 0.5
        at = rng.randrange(max(1, len(out) // 10) if head else len(out))
        kind = rng.choice(["flip", "flip", "extreme", "extreme", "delete", "repeat", "zero",
                           "cut"])
        if kind == "flip":
            out[at] = rng.randrange(256)
        elif kind == "extreme":
            value = rng.choice(EXTREMES)
            out[at:at + len(value)] = value
        elif kind == "delete":
            del out[at:at + rng.randint(1, 64)]
        elif kind == "repeat":
            out[at:at] = out[at:at + rng.randint(1, 256)]
        elif kind == "zero":
            span = rng.randint(1, 64)
            out[at:at + span] = bytes(len(out[at:at + span]))
        elif rng.random() < 0.3:
            del out[at:]
    return bytes(out)


def mutate_seed(seed: Path, target: Path, rng: random.Random) -> None:
    """``target``: a mutated copy of ``seed`` (a folder: its storage file mutated, or
    sometimes its metadata.yaml; a CSV: :func:`mangle`'s text edits half the time)."""
    if target.is_dir():
        shutil.rmtree(target)
    elif target.exists():
        target.unlink()
    if seed.is_dir():
        shutil.copytree(seed, target)
        files = sorted(p for p in target.iterdir() if p.suffix in (".db3", ".mcap"))
        victim = target / "metadata.yaml" if rng.random() < 0.1 else files[0]
        victim.write_bytes(mutate(victim.read_bytes(), rng))
    elif seed.suffix == ".csv" and rng.random() < 0.5:
        target.write_bytes(mangle(seed.read_bytes(), rng))
    else:
        target.write_bytes(mutate(seed.read_bytes(), rng))


def forked_run(argv: list[str], timeout: float, output: Path) -> tuple[int | None, str, int]:
    """(exit status or None when killed at ``timeout`` s, stderr, peak resident memory of the
    run in KiB) of ``fieldcal.cli.run(argv)`` in a forked child: the command line without the
    interpreter's start-up (this process has imported fieldcal and the readers' libraries).
    The peak is the child's ru_maxrss, which counts the memory it shares with this process."""
    from fieldcal.cli import run  # noqa: PLC0415

    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: the command, stderr into a file, nothing else
        code = 1
        try:
            with open(output, "wb") as err, open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), 1)
                os.dup2(err.fileno(), 2)
                sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115 - the child's own stderr
                sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
                code = run(argv)
                sys.stderr.flush()
        finally:
            os._exit(code)
    deadline = time.monotonic() + timeout
    status = None
    while True:
        done, raw, usage = os.wait4(pid, os.WNOHANG)
        if done:
            status = os.waitstatus_to_exitcode(raw)
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            _, raw, usage = os.wait4(pid, 0)
            break
        time.sleep(0.005)
    return status, output.read_text(errors="replace"), usage.ru_maxrss


def reader_commands(log: Path, cal: Path, out: Path, rng: random.Random) -> list[str]:
    """One of inspect, calibrate and apply on ``log``."""
    return rng.choice([["inspect", str(log)],
                       ["calibrate", str(log), "-o", str(out.with_suffix(".json")), "-q"],
                       ["apply", str(cal), str(log), "-o", str(out), "--overwrite"]])


def readers_main(argv: list[str]) -> int:
    """Every reader fuzzed: ``--inputs`` mutated files, taken in turn from each format's seed
    (:func:`make_seeds`), each read by one command (:func:`reader_commands`) in a forked
    child with a time limit. Prints a markdown table of outcomes and peak memory per reader
    every 1000 inputs and at the end; exits 1 if any run exited 1, hung, or broke the rules
    of :func:`check`."""
    args = subcommand_args("readers", readers_main.__doc__, argv, inputs=1200, per="run")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core per run, as on a CI worker
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        # The seeds are written in a child: writing Parquet starts pyarrow's thread pool, and
        # a process with threads must not fork the runs.
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                make_seeds(folder)
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        assert os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0, "seeds not written"
        seeds = {name: [folder / file for file in files] for name, files in READERS.items()}
        _preload()
        cal = folder / "seed.cal.json"
        status, err, _ = forked_run(["calibrate", str(seeds["CSV"][0]), "-o", str(cal), "-q"],
                                    args.timeout, folder / "stderr.txt")
        assert status == 0, err
        _, _, baseline = forked_run(["--version"], args.timeout, folder / "stderr.txt")
        stats: dict[str, dict[str, int]] = {name: {} for name in READERS}
        peaks = dict.fromkeys(READERS, 0)
        failures: list[tuple[str, int, str]] = []
        started = time.monotonic()
        names = list(READERS)
        for index in range(args.inputs):
            reader = names[index % len(names)]
            seed = seeds[reader][index // len(names) % len(seeds[reader])]
            target = folder / ("fuzz_" + seed.name)
            mutate_seed(seed, target, rng)
            argv = reader_commands(target, cal, folder / "out.csv", rng)
            (folder / "out.json").unlink(missing_ok=True)  # calibrate does not replace it
            status, err, peak = forked_run(argv, args.timeout, folder / "stderr.txt")
            outcome = "hang" if status is None else f"exit {status}"
            problem = "hang" if status is None else check(status, err)
            if problem and outcome != "hang" and status in (0, 2, 3):
                outcome = "bad stderr"
            stats[reader][outcome] = stats[reader].get(outcome, 0) + 1
            peaks[reader] = max(peaks[reader], peak)
            if problem:
                failures.append((reader, index, f"{argv[0]}: {problem}"))
                if args.keep:
                    args.keep.mkdir(parents=True, exist_ok=True)
                    kept = args.keep / f"{index}_{target.name}"
                    (shutil.copytree if target.is_dir() else shutil.copy)(target, kept)
            if (index + 1) % 1000 == 0 or index + 1 == args.inputs:
                _report(stats, peaks, baseline, failures, index + 1,
                        time.monotonic() - started, args)
    return 1 if failures else 0


def _preload() -> None:
    """Import what the commands and readers import, once, so that each forked run starts
    from it (a run then costs what the command does, not the imports)."""
    import h5py  # noqa: F401, PLC0415
    import pyarrow.parquet  # noqa: F401, PLC0415
    import pymavlink.DFReader  # noqa: F401, PLC0415
    import pyulog  # noqa: F401, PLC0415
    import rosbags.rosbag1  # noqa: F401, PLC0415
    import rosbags.rosbag2  # noqa: F401, PLC0415
    import scipy.io  # noqa: F401, PLC0415

    import fieldcal  # noqa: PLC0415

    for module in pkgutil.walk_packages(fieldcal.__path__, "fieldcal."):
        importlib.import_module(module.name)  # the commands import their modules lazily


def _report(stats: dict[str, dict[str, int]], peaks: dict[str, int], baseline: int,
            failures: list[tuple[str, int, str]], done: int, seconds: float,
            args: argparse.Namespace) -> None:
    outcomes = ["exit 0", "exit 2", "exit 3", "exit 1", "hang", "bad stderr"]
    others = sorted({o for counts in stats.values() for o in counts} - set(outcomes))
    header = ["reader", "inputs", *outcomes, *others, "peak memory MiB"]
    print(f"\n{done} inputs, seed {args.seed}, {args.timeout:g} s limit, {seconds:.0f} s; "
          f"peak memory of a run doing nothing (fieldcal --version): {baseline / 1024:.0f} MiB")
    print("| " + " | ".join(header) + " |\n|" + "---|" * len(header))
    totals: dict[str, int] = {}
    for reader, counts in stats.items():
        row = [reader, str(sum(counts.values()))]
        row += [str(counts.get(o, 0)) for o in [*outcomes, *others]]
        print("| " + " | ".join(row) + f" | {peaks[reader] / 1024:.0f} |")
        for outcome, count in counts.items():
            totals[outcome] = totals.get(outcome, 0) + count
    row = ["all", str(sum(totals.values())), *(str(totals.get(o, 0))
                                               for o in [*outcomes, *others])]
    print("| " + " | ".join(row) + f" | {max(peaks.values()) / 1024:.0f} |")
    for reader, index, problem in failures[:30]:
        print(f"  input {index} ({reader}) {problem[:300]!r}")
    sys.stdout.flush()


if __name__ == "__main__":
    SUBCOMMANDS = {"calfile": calfile_main, "readers": readers_main}
    sys.exit(SUBCOMMANDS[sys.argv[1]](sys.argv[2:]) if sys.argv[1:2] and sys.argv[1] in SUBCOMMANDS
             else main())
