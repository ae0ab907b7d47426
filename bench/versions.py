#!/usr/bin/env python3
"""Two fieldcal source trees side by side: ``fieldcal calibrate -q`` as fresh processes,
interleaved with ``np.loadtxt`` of the same log, on a wide and a narrow simulated log.

    python3 bench/versions.py --before OLD/src [--reps 30] [--out FILE.md]

The ratio of each version to the numpy read, and of the new to the old (pairwise, the most
robust to the machine's drift), measured in one run.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOADTXT = "import numpy as np; np.loadtxt('{log}', delimiter=',', skiprows=1)"


def timed(command: list[str], env: dict[str, str] | None) -> float:
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, env=env)
    if done.returncode != 0:
        raise SystemExit(f"{command} failed: {done.stderr.decode()[-500:]}")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True, help="src folder of the old tree")
    parser.add_argument("--reps", type=int, default=30)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        wide = folder / "wide.csv"
        subprocess.run([sys.executable, "-c", "from fieldcal.__main__ import main; main()",
                        "simulate", "--poses", "random", "--n-poses", "30", "--hold", "14.6",
                        "--seed", "1", "-o", str(wide), "--truth", str(folder / "t.json")],
                       check=True, capture_output=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT / "src")))
        narrow = folder / "narrow.csv"
        narrow.write_text("".join(",".join(line.split(",")[:4]).rstrip("\n") + "\n"
                                  for line in wide.read_text().splitlines(True)))
        for src in (args.before, ROOT / "src"):
            subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True)
        for log in (wide, narrow):
            out = folder / "out.cal.json"
            commands = {
                "before": ([sys.executable, "-c", "from fieldcal.__main__ import main; main()",
                            "calibrate", str(log), "-o", str(out), "-q"],
                           dict(os.environ, PYTHONPATH=str(args.before))),
                "now": ([sys.executable, "-c", "from fieldcal.__main__ import main; main()",
                         "calibrate", str(log), "-o", str(out), "-q"],
                        dict(os.environ, PYTHONPATH=str(ROOT / "src"))),
                "loadtxt": ([sys.executable, "-c", LOADTXT.format(log=log)], None),
            }
            times: dict[str, list[float]] = {name: [] for name in commands}
            for _ in range(args.reps):
                for name, (command, env) in commands.items():
                    out.unlink(missing_ok=True)
                    times[name].append(timed(command, env))
            med = {name: statistics.median(values) for name, values in times.items()}
            pair = statistics.median(a / b for a, b in zip(times["now"], times["before"],
                                                          strict=True))
            rows.append(f"| {log.stem} | {med['before'] * 1e3:.0f} | {med['now'] * 1e3:.0f} | "
                        f"{med['loadtxt'] * 1e3:.0f} | {med['before'] / med['loadtxt']:.2f} | "
                        f"{med['now'] / med['loadtxt']:.2f} | {pair:.2f} |")
            print(rows[-1], flush=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    text = "\n".join([
        "# fieldcal before and now, side by side", "",
        f"- `python3 bench/versions.py --before OLD/src --reps {args.reps}` at git {head}; "
        "medians of fresh processes, interleaved",
        "- wide: `t,ax,ay,az,gx,gy,gz`, 50 100 rows (500 s at 100 Hz); narrow: its `t,ax,ay,az`",
        "", "| log | before ms | now ms | loadtxt ms | before / loadtxt | now / loadtxt | "
        "now / before (median pairwise) |", "|---|---|---|---|---|---|---|", *rows]) + "\n"
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
