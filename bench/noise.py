#!/usr/bin/env python3
"""Speed, memory and interval coverage of ``fieldcal noise`` (docs/noise.md).

    python3 bench/noise.py                     # 10^8 samples, 60 coverage runs, real data
    python3 bench/noise.py --samples 1e7 --runs 10 --no-results

1. Speed and memory: 10^8 samples of 3 axes (white noise, generated 10^5 rows at a time)
   through :class:`fieldcal.noise.AllanAccumulator`; the time of the accumulation alone, and
   the process's peak RSS after 10^6, 10^7 and 10^8 samples (flat memory: it stops growing).
2. Against allantools: the time of ``allantools.oadev`` and of fieldcal on 10^6 samples, the
   same octave τ; their largest relative difference.
3. Coverage: ``--runs`` simulated records (fieldcal.simulate.noise, 4 x 10^5 samples at 100 Hz, the
   tests' model) x 3 axes; how often each figure's 68.3 % interval holds the truth (the same
   reading on the model's own Allan deviation), and the median half-width.
4. The real still recordings (MPU6050, ../shared/data): figures and the largest difference
   from allantools.
5. The command end to end: ``fieldcal noise`` on a simulated CSV of 10^6 rows (t, accel,
   gyro) in a child process: wall time and the child's peak RSS.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "src"))
from _common import git_commit, shared_data  # noqa: E402

from fieldcal import noise  # noqa: E402
from fieldcal.simulate.noise import NoiseModel, NoiseStream  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "noise.md"
RATE_HZ = 100.0
#: tests/test_noise.py's model: white to ~2 s, a short flat part, +½ from ~100 s.
MODEL = NoiseModel(white=1e-3, bias_instability=2e-4, random_walk=1e-4,
                   flicker_band_s=(2.0, 50.0))
STILL = ("unmoved-with-x-pointing-forward", "unmoved-with-z-pointing-front-and-x-up",
         "unmoved-with-z-pointing-front-and-y-down")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def speed(samples: int) -> list[str]:
    rng = np.random.default_rng(0)
    accumulator = noise.AllanAccumulator(3)
    rows, spent, done = 100_000, 0.0, 0
    checkpoints, lines = {10**6, 10**7, 10**8, samples}, []
    start_rss = _rss_mb()
    while done < samples:
        chunk = rng.standard_normal((min(rows, samples - done), 3))
        began = time.perf_counter()
        accumulator.add(chunk)
        spent += time.perf_counter() - began
        done += len(chunk)
        if done in checkpoints:
            held = sum(level.tail.nbytes + level._work.nbytes for level in accumulator._levels)
            lines.append(f"| {done:,} | {spent:.1f} | {done / spent / 1e6:.2f} | "
                         f"{_rss_mb():.0f} | {held / 2**20:.1f} | {len(accumulator._levels)} |")
            print(lines[-1], flush=True)
    curve = accumulator.curve(RATE_HZ)
    return [f"Process peak RSS before: {start_rss:.0f} MB. Longest τ: {curve.tau_s[-1]:.3g} s "
            f"({len(curve.tau_s)} octaves).", "",
            "| samples (x 3 axes) | accumulate (s) | M samples/s | peak RSS (MB) | "
            "held by the accumulator (MiB) | levels |", "|---:|---:|---:|---:|---:|---:|",
            *lines]


def against_allantools() -> list[str]:
    import allantools

    values = NoiseStream(MODEL, RATE_HZ, 1, np.random.default_rng(1)).chunk(10**6)[:, 0]
    began = time.perf_counter()
    curve = noise.allan_deviation(values[:, None], RATE_HZ)
    ours = time.perf_counter() - began
    began = time.perf_counter()
    taus, deviation, _, _ = allantools.oadev(values, rate=RATE_HZ, data_type="freq",
                                             taus=curve.tau_s)
    theirs = time.perf_counter() - began
    worst = float(np.max(np.abs(curve.deviation[:len(taus), 0] / deviation - 1)))
    return [f"10⁶ samples, one axis, {len(taus)} octave τ: fieldcal {ours:.2f} s, "
            f"allantools {allantools.__version__} oadev {theirs:.2f} s; largest relative "
            f"difference {worst:.1e}."]


def coverage(runs: int) -> list[str]:
    hits = {kind: 0 for kind in noise.KINDS}
    counts = dict(hits)
    widths: dict[str, list[float]] = {kind: [] for kind in noise.KINDS}
    for seed in range(runs):
        curve = noise.allan_deviation(
            NoiseStream(MODEL, RATE_HZ, 3, np.random.default_rng(1000 + seed)).chunk(400_000),
            RATE_HZ)
        sigma = np.sqrt(MODEL.allan_variance(curve.tau_s, RATE_HZ))
        true = noise.AllanCurve(tau_s=curve.tau_s, m=curve.m,
                                deviation=np.tile(sigma[:, None], 3), terms=curve.terms,
                                samples=curve.samples, rate_hz=RATE_HZ)
        for axis, figures in enumerate(noise.noise_figures(curve)):
            for kind in noise.KINDS:
                figure = getattr(figures, kind)
                if figure.status == noise.NOT_MEASURED:
                    continue
                counts[kind] += 1
                hits[kind] += figure.low <= figure.evaluate(true, axis) <= figure.high
                widths[kind].append(math.log(figure.high / figure.low) / 2)
    lines = ["| figure | measured | interval held the truth | median half-width (log) |",
             "|---|---:|---:|---:|"]
    for kind in noise.KINDS:
        rate = hits[kind] / max(counts[kind], 1)
        lines.append(f"| {kind} | {counts[kind]} of {3 * runs} | {hits[kind]} ({rate:.0%}) | "
                     f"{float(np.median(widths[kind])):.3f} |")
    return lines


def real() -> list[str]:
    import allantools

    from fieldcal.io import formats

    lines = ["| recording | triad | axis | N | B | K | largest difference from allantools |",
             "|---|---|---|---:|---:|---:|---:|"]
    for name in STILL:
        folder = shared_data() / "mpu6050_hmc5883l" / "set-2" / name
        if not folder.is_dir():
            return [f"(../shared/data is absent: {folder})"]
        recording = formats.read(folder)
        chunks = list(recording.chunks())
        t = np.concatenate([c.t for c in chunks])
        rate = (len(t) - 1) / (t[-1] - t[0])
        for triad in recording.triads:
            values = np.concatenate([c.triads[triad] for c in chunks])
            curve = noise.allan_deviation(values, rate)
            for axis, figures in enumerate(noise.noise_figures(curve)):
                _, deviation, _, _ = allantools.oadev(values[:, axis], rate=rate,
                                                      data_type="freq", taus=curve.tau_s)
                worst = np.max(np.abs(curve.deviation[:len(deviation), axis] / deviation - 1))
                shown = [_figure(getattr(figures, kind)) for kind in noise.KINDS]
                lines.append(f"| {name} | {triad} (raw) | {'xyz'[axis]} | "
                             + " | ".join(shown) + f" | {worst:.1e} |")
    return lines


def command() -> list[str]:
    import subprocess
    import tempfile

    from fieldcal.simulate.noise import StillTruth, write_still_csv

    folder = Path(tempfile.mkdtemp(prefix="fieldcal-noise-"))
    log = folder / "still.csv"
    write_still_csv(log, StillTruth(rate_hz=RATE_HZ, samples=10**6, accel=MODEL, gyro=MODEL,
                                    accel_bias_m_s2=(0.0, 0.0, 0.0),
                                    gyro_bias_rad_s=(0.0, 0.0, 0.0)))
    child = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
             "code = subprocess.run(sys.argv[1:]).returncode; "
             "print(code, time.perf_counter() - t, "
             "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)")
    done = subprocess.run([sys.executable, "-c", child, sys.executable, "-m", "fieldcal",
                           "noise", str(log), "-o", str(folder / "n.json"), "-q",
                           "--report", str(folder / "p.html")],
                          capture_output=True, text=True, check=True)
    code, wall, rss = done.stdout.split()
    size = log.stat().st_size / 2**20
    return [f"`fieldcal noise still.csv -o n.json --report p.html` on 10⁶ rows ({size:.0f} MiB "
            f"CSV, 6 columns and t): exit {code}, {float(wall):.1f} s, peak RSS "
            f"{float(rss):.0f} MB (the readers' speed: bench/results/ingest.md)."]


def _figure(figure: noise.Figure) -> str:
    if figure.status == noise.NOT_MEASURED:
        return "not measured"
    prefix = "≤ " if figure.status == noise.UPPER_BOUND else ""
    return f"{prefix}{figure.value:.3g} [{figure.low:.3g}, {figure.high:.3g}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=float, default=1e8)
    parser.add_argument("--runs", type=int, default=60)
    parser.add_argument("--no-results", action="store_true")
    args = parser.parse_args()
    sections = [
        "# Speed, memory and interval coverage of `fieldcal noise` (bench/noise.py)", "",
        f"{_dt.date.today()}, commit {git_commit()}, Python {platform.python_version()}, "
        "numpy " + np.__version__ + ", 2 cores shared with other jobs (times are upper "
        "bounds).", "",
        "## 1. 10⁸ samples in flat memory", "", *speed(int(args.samples)), "",
        "## 2. Against allantools", "", *against_allantools(), "",
        f"## 3. Interval coverage: {args.runs} records of 4 × 10⁵ samples × 3 axes", "",
        "Model (rad/s): N = 1e-3/√Hz, B = 2e-4, K = 1e-4/s/√Hz (Gauss–Markov band 2–50 s), "
        "100 Hz. Nominal coverage 68.3 %.", "", *coverage(args.runs), "",
        "## 4. Real still recordings (MPU6050 + HMC5883L, raw units, 68.3 % intervals)", "",
        *real(), "",
        "## 5. The command end to end", "", *command(), ""]
    text = "\n".join(sections)
    print(text)
    if not args.no_results:
        RESULTS.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
