#!/usr/bin/env python3
"""Peak memory and time of ``report`` and ``export`` on calibration files up to the size limit.

    python3 bench/calfile_size.py [--out bench/results/calfile_size.md]

A calibration file is untrusted input read whole: ``fieldcal.calibration.calfile.MAX_BYTES`` and
``MAX_VALUES`` bound it, and the schema bounds its strings and arrays (docs/calibration-file.md,
what fieldcal refuses). This measures what a reader costs at those bounds: a real calibration
(accel, gyro, mag of a simulated log), one with 10⁴ poses as calibrate writes it, files at the
limits shaped to cost the most once parsed (the most intervals, dropped spans, small JSON
values, a long string), and files over them (empty lists up to 16 MiB, 1 GB). Each command
runs in its own process; its peak resident memory is the child's ru_maxrss.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import git_commit  # noqa: E402

from fieldcal.calibration.calfile import MAX_BYTES, MAX_VALUES  # noqa: E402

RUN = "import sys; from fieldcal.cli import run; sys.exit(run(sys.argv[1:]))"


def measured(argv: list[str]) -> tuple[int, float, int, str]:
    """(status, seconds, peak resident memory in KiB, last stderr line) of ``fieldcal argv``."""
    started = time.monotonic()
    process = subprocess.Popen([sys.executable, "-c", RUN, *argv], stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True, errors="replace")
    assert process.stderr is not None
    err = process.stderr.read()
    _, raw, usage = os.wait4(process.pid, 0)  # reaped here, for its own resource usage
    process.returncode = os.waitstatus_to_exitcode(raw)
    seconds = time.monotonic() - started
    return process.returncode, seconds, usage.ru_maxrss, (err.strip().splitlines() or [""])[-1]


def values(text: str) -> int:
    """JSON values as fieldcal.calibration.calfile counts them (MAX_VALUES)."""
    return text.count(",") + text.count("[") + text.count("{")


def filled(doc: dict, key_path: tuple, item: object, *, most: int = 200_000,
           limit: int = MAX_VALUES) -> dict:
    """``doc`` with the list at ``key_path`` holding as many ``item`` as keep its compact JSON
    text under MAX_BYTES and ``limit`` values, and at most ``most`` (the schema's 200 000 for
    its arrays)."""
    text = json.dumps(doc, separators=(",", ":"))
    item_text = json.dumps(item, separators=(",", ":")) + ","
    count = min(most, (MAX_BYTES - 4096 - len(text)) // len(item_text),
                (limit - values(text) - 10) // values(item_text))
    target = doc
    for key in key_path[:-1]:
        target = target[key]
    target[key_path[-1]] = [item] * count
    return doc


def cases(real: dict, folder: Path) -> list[tuple[str, Path]]:
    made = []

    def write(name: str, doc: dict, *, indent: int | None = None) -> None:
        path = folder / f"{len(made)}.cal.json"
        path.write_text(json.dumps(doc, indent=indent, separators=None if indent else
                                   (",", ":")), encoding="utf-8")
        made.append((name, path))

    write("a real calibration (accel, gyro, mag)", real, indent=2)
    poses = json.loads(json.dumps(real))
    accel = poses["sensors"]["accel"]
    accel["intervals"] = [[10.0 * i + 0.125, 10.0 * i + 7.375] for i in range(10_000)]
    accel["quality"]["dropped"] = [{"interval": [10.0 * i, 10.0 * i + 7.5],
                                    "reason": "its norm error is 9.1 σ from the others'"}
                                   for i in range(1000)]
    accel["quality"]["coverage"]["poses"] = 10_000
    write("10⁴ poses, 10³ dropped, as calibrate writes it", poses, indent=2)
    write("the most intervals (200 000)",
          filled(json.loads(json.dumps(real)), ("sensors", "accel", "intervals"),
                 [123456.125, 123459.875]))
    write("the most dropped spans (200 000)",
          filled(json.loads(json.dumps(real)), ("sensors", "accel", "quality", "dropped"),
                 {"interval": [1.5, 2.5], "reason": "its norm error is 9.1 σ from the "
                  "others' (a knock, vibration or a disturbing field)"}))
    write("an unknown key: the most empty lists (10⁶ values)",
          filled(dict(json.loads(json.dumps(real)), extra=None), ("extra",), [],
                 most=MAX_BYTES))
    write("an unknown key: the most floats (10⁶ values)",
          filled(dict(json.loads(json.dumps(real)), extra=None), ("extra",), 1.5,
                 most=MAX_BYTES))
    write("an unknown key: one string of the limit's size",
          dict(json.loads(json.dumps(real)), extra="x" * (MAX_BYTES - 24_000)))
    write("an unknown key: empty lists up to the size limit (over the value limit)",
          filled(dict(json.loads(json.dumps(real)), extra=None), ("extra",), [],
                 most=MAX_BYTES, limit=MAX_BYTES))
    huge = folder / "huge.cal.json"
    with huge.open("wb") as stream:  # sparse: 1 GB without writing it
        stream.write(b'{"fieldcal": 1, "extra": "')
        stream.truncate(2**30)
    made.append(("1 GB (over the limit)", huge))
    return made


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="markdown file to write (default: stdout)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        log, cal = folder / "log.csv", folder / "real.cal.json"
        for argv in (["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--hold",
                      "3", "--rate", "20", "--seed", "3", "--mag"],
                     ["calibrate", str(log), "-o", str(cal), "-q", "--sensors",
                      "accel,gyro,mag", "--field", "50"]):
            assert measured(argv)[0] == 0
        real = json.loads(cal.read_text(encoding="utf-8"))
        _, _, baseline, _ = measured(["--version"])
        for what, path in cases(real, folder):
            size = path.stat().st_size
            for command in (["report", str(path), "-o", str(folder / "r.html"), "--overwrite",
                             "-q"], ["export", str(path), "--format", "json", "-o",
                                     str(folder / "e.json"), "--overwrite"]):
                (folder / "r.html").unlink(missing_ok=True)
                status, seconds, peak, err = measured(command)
                page = folder / "r.html"
                out = page.stat().st_size if command[0] == "report" and page.exists() else None
                rows.append((what, size, command[0], status, seconds, peak, out,
                             err.replace(str(path), "FILE")[:90]))
    lines = ["# Calibration files up to the size limit: peak memory of report and export",
             "",
             f"`python3 bench/calfile_size.py` at {git_commit() or 'a checkout'} "
             f"({platform.machine()}, Python {platform.python_version()}); the limit is "
             f"{MAX_BYTES // 2**20} MiB and {MAX_VALUES:,} values. A process doing nothing "
             f"(`fieldcal --version`) peaks at {baseline / 1024:.0f} MiB.", "",
             "| file | size | command | exit | time s | peak MiB | page | error line |",
             "|---|---|---|---|---|---|---|---|"]
    for what, size, command, status, seconds, peak, out, err in rows:
        lines.append(f"| {what} | {size / 2**20:.2f} MiB | {command} | {status} | "
                     f"{seconds:.2f} | {peak / 1024:.0f} | "
                     f"{'' if out is None else f'{out / 1024:.0f} KiB'} | {err} |")
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
