#!/usr/bin/env python3
"""Where the time of ``fieldcal report CAL LOG`` goes, phase by phase, for one or two trees.

    python3 bench/report_phases.py [--reps 3] [--before OLD/src]

The log is bench/floors_io.py's 12,000-row point set. Each rep is a fresh process per tree
(interleaved) that times, in CPU seconds of that process (the machine is shared: wall time
moves with the other work, CPU time much less): Python's start-up and the CLI's import,
reading and re-fitting the log, building each figure (the first includes matplotlib's
import) and saving it as SVG (with the layout it makes), and the whole command. Also timed
apart: importing numpy alone and numpy with matplotlib's figure module, and the same log's
``fieldcal calibrate``. Writes bench/results/report_phases.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import git_commit

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
RESULTS = HERE / "results" / "report_phases.md"

#: In a fresh process: the report of argv[1] (CAL) and argv[2] (LOG), timed phase by phase
#: through the CLI's and the figure module's own functions; prints the phases as JSON.
PHASES = r"""
import json, sys, time
clock = time.process_time
phases = {}
def add(name, since):
    phases[name] = phases.get(name, 0.0) + clock() - since
from fieldcal import cli, figures
add("Python start-up + import the CLI", 0.0)
def timed(module, attribute, name):
    inner = getattr(module, attribute)
    def wrapper(*args, **kwargs):
        since = clock()
        try:
            return inner(*args, **kwargs)
        finally:
            add(name(args) if callable(name) else name, since)
    setattr(module, attribute, wrapper)
timed(cli, "_refit", "read + re-fit the log")
for made in ("accel_norm_errors", "accel_sphere", "accel_coverage"):
    timed(figures, made, f"build {made}")
timed(figures, "svg", lambda args: f"save {args[1]} (SVG)")
since = clock()
cli.run(["report", sys.argv[1], sys.argv[2], "-o", sys.argv[3], "-q", "--overwrite"])
add("the report command", since)
phases["whole process"] = clock()
print(json.dumps(phases))
"""
#: In a fresh process: CPU seconds of importing what argv[1] names.
IMPORT = r"""
import time, sys
exec(sys.argv[1])
print('{"seconds": %r}' % time.process_time())
"""


def _run(code: list[str], src: Path) -> dict[str, float]:
    done = subprocess.run([sys.executable, *code], env={**os.environ, "PYTHONPATH": str(src)},
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--before", type=Path, help="another source tree, measured alongside")
    args = parser.parse_args()
    trees = {"after": SRC, **({"before": args.before.resolve()} if args.before else {})}
    for src in trees.values():
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True)
    runs: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        log, cal = folder / "points.csv", folder / "points.json"
        env = {**os.environ, "PYTHONPATH": str(SRC)}
        subprocess.run([sys.executable, "-m", "fieldcal", "simulate", "-o", str(log), "--truth",
                        str(folder / "truth.json"), "--points", "12000", "--no-gyro"],
                       env=env, check=True, stdout=subprocess.DEVNULL)
        subprocess.run([sys.executable, "-m", "fieldcal", "calibrate", str(log), "-o", str(cal),
                        "-q"], env=env, check=True)
        calibrate = ("import sys; from fieldcal import cli; "
                     f"cli.run(['calibrate', {str(log)!r}, '-o', {str(folder / 'again.json')!r},"
                     " '-q', '--overwrite'])")
        for _ in range(args.reps):
            for what, code in (("numpy imported", "import numpy"),
                               ("numpy + matplotlib.figure imported",
                                "import numpy, matplotlib; matplotlib.use('Agg'); "
                                "import matplotlib.figure")):
                runs.setdefault(("-", what), []).append(
                    _run(["-c", IMPORT, code], SRC)["seconds"])
            for tree, src in trees.items():
                runs.setdefault((tree, "calibrate, whole process"), []).append(
                    _run(["-c", IMPORT, calibrate], src)["seconds"])
                phases = _run(["-c", PHASES, str(cal), str(log), str(folder / "page.html")], src)
                for name, seconds in phases.items():
                    runs.setdefault((tree, name), []).append(seconds)
    _write(runs, trees, args)


def _write(runs: dict[tuple[str, str], list[float]], trees: dict[str, Path],
           args: argparse.Namespace) -> None:
    median = {key: statistics.median(values) for key, values in runs.items()}
    now = dt.datetime.now(dt.timezone.utc)
    names = list(dict.fromkeys(name for tree, name in runs if tree != "-"))
    lines = ["# Where a report's time goes (bench/report_phases.py)", "",
             f"`python3 bench/report_phases.py --reps {args.reps}"
             + (" --before BEFORE/src" if "before" in trees else "")
             + f"` at {git_commit() or 'a checkout'}, {now:%Y-%m-%d %H:%M} UTC, "
             f"{os.cpu_count()} cores (shared with other work, load "
             f"{os.getloadavg()[0]:.1f}). CPU seconds of fresh processes, medians of "
             f"{args.reps}; `before` is the tree given with --before. The log: a 12,000-row "
             "point set (bench/floors_io.py's); a figure's build includes what it imports "
             "first (matplotlib, for the first).", "",
             "| phase | " + " | ".join(f"{tree} (s)" for tree in trees) + " |",
             "|---|" + "---|" * len(trees)]
    for name in names:
        lines.append(f"| {name} | " + " | ".join(
            f"{median[(tree, name)]:.3f}" if (tree, name) in median else "-" for tree in trees)
            + " |")
    for name in ("numpy imported", "numpy + matplotlib.figure imported"):
        lines.append(f"| {name} (no fieldcal) | {median[('-', name)]:.3f} |"
                     + " |" * (len(trees) - 1))
    RESULTS.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
