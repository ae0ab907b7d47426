#!/usr/bin/env python3
"""The test suite's wall time serial and spread over pytest-xdist workers, side by side.

    python3 bench/suite_time.py [--workers 2] [--rounds 1] [--modes serial,load,loadscope]
                                [TEST_PATHS...]

Runs the same tests (default: the whole suite) with ``-n 0`` (serial), then ``-n WORKERS``
with ``--dist load`` and with ``--dist loadscope``, ``--rounds`` times in turn (serial, load,
loadscope, serial, ...), so the load of a shared machine falls on each alike. Prints each run's
wall time, the tests it passed and the 1-minute load average before and after it. The numbers
go into bench/results/suite_time.md by hand, with the profile they were taken with.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODES = {"serial": ["-n", "0"], "load": ["-n", "{w}", "--dist", "load"],
         "loadscope": ["-n", "{w}", "--dist", "loadscope"]}


def _run(args: list[str]) -> tuple[float, str]:
    """One pytest run: its wall time (s) and its last line (the counts)."""
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.monotonic() - started
    lines = done.stdout.strip().splitlines()
    return wall, lines[-1] if lines else done.stderr.strip()[-200:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--modes", default=",".join(MODES), help="of: " + ", ".join(MODES))
    parser.add_argument("paths", nargs="*", default=["tests"])
    options = parser.parse_args()
    for round_ in range(options.rounds):
        for mode in options.modes.split(","):
            args = [flag.format(w=options.workers) for flag in MODES[mode]] + options.paths
            before = os.getloadavg()[0]
            wall, counts = _run(args)
            counts = re.sub(r" in [\d.]+s.*", "", counts)
            print(f"round {round_ + 1} {mode:<9} {wall:7.1f} s  load {before:.1f} -> "
                  f"{os.getloadavg()[0]:.1f}  {counts}", flush=True)


if __name__ == "__main__":
    main()
