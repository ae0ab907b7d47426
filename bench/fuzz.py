"""Fuzz the CSV reader and the ``inspect``, ``calibrate`` and ``apply`` commands with mangled logs.

    python3 bench/fuzz.py [--examples N] [--seed S] [--timeout S]
    python3 bench/fuzz.py calfile [--inputs N] [--seed S] [--timeout S] [--keep DIR]

Each example mangles a small simulated log (byte flips, truncation, odd tokens, extra or missing
fields, CRLF, BOM) and runs the three commands through ``fieldcal.cli.run`` in a child process
with a time limit. A run passes when it exits 0, 2 or 3, never 1, within the limit, with no
traceback and at most one ``error:`` line. Prints a summary; exits 1 if any example failed.
tests/test_fuzz.py runs the same mangling in-process on fewer examples.

``calfile`` fuzzes calibration files through apply, report and export (see
:func:`calfile_main`).
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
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
    if any(not line.startswith(("error: ", "warning: ")) for line in lines):
        return f"stray stderr: {err[:300]!r}"
    return None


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

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {fmt: {line for body in export.export(json.loads(text), fmt).files.values()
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

    parser = argparse.ArgumentParser(prog="fuzz.py calfile", description=calfile_main.__doc__)
    parser.add_argument("--inputs", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds per input")
    parser.add_argument("--keep", type=Path, help="copy each failing input into this folder")
    args = parser.parse_args(argv)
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
        import fieldcal.cli  # noqa: F401, PLC0415 - imported once, before the forks
        import fieldcal.export  # noqa: F401, PLC0415
        import fieldcal.htmlreport  # noqa: F401, PLC0415
        import fieldcal.io.apply  # noqa: F401, PLC0415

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


if __name__ == "__main__":
    sys.exit(calfile_main(sys.argv[2:]) if sys.argv[1:2] == ["calfile"] else main())
