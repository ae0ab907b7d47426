"""Fuzz the CSV reader and the ``inspect``, ``calibrate`` and ``apply`` commands with mangled logs.

    python3 bench/fuzz.py [--examples N] [--seed S] [--timeout S]

Each example mangles a small simulated log (byte flips, truncation, odd tokens, extra or missing
fields, CRLF, BOM) and runs the three commands through ``fieldcal.cli.run`` in a child process
with a time limit. A run passes when it exits 0, 2 or 3, never 1, within the limit, with no
traceback and at most one ``error:`` line. Prints a summary; exits 1 if any example failed.
tests/test_fuzz.py runs the same mangling in-process on fewer examples.
"""

from __future__ import annotations

import argparse
import random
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


if __name__ == "__main__":
    sys.exit(main())
