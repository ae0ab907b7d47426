#!/usr/bin/env python3
"""Benchmark of fieldcal.points: Cramér-Rao efficiency, honesty of σ, Magneto, 100 000 rows.

* Monte-Carlo on simulated point sets (random orientations, a slow spiral turn, knocks):
  RMSE / √CRLB per parameter, where the CRLB of a run is normfit.cramer_rao(true model, true
  accelerations of the rows that were not knocked, per-row noise variance, g); share of errors
  inside the reported 1σ and 2σ; noise-per-sample estimate / truth; rejected rows.
* Magneto (Li-Griffiths, symmetric correction; tests/test_points.magneto, written from its
  description) against fieldcal: spread std/mean of the calibrated norm on the rows fieldcal
  keeps, on real point sets and on the simulated knocked sets.
* looks_like_point_set on the real files.
* 100 000 rows: wall time and tracemalloc peak of calibrate_points with default settings.

Usage: python3 bench/points.py [--runs N] [--seed S] [--out PATH]
Writes Markdown to bench/results/points.md (or --out) and prints it. Needs the test extras
(it imports the Magneto reference from tests/test_points.py) and reads the real files from
../shared/data when present.
"""

from __future__ import annotations

import argparse
import datetime
import math
import platform
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_points import magneto, spiral  # noqa: E402

from fieldcal import normfit, points  # noqa: E402
from fieldcal.io.csv import open_log  # noqa: E402
from fieldcal.model import PARAMETER_NAMES  # noqa: E402
from fieldcal.simulate import default_accel_model  # noqa: E402

G = 9.80665
SHARED = ROOT.parent.parent / "shared" / "data"
if not SHARED.exists():
    SHARED = Path("/work/shared/data")


def unit_rows(n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


SCENARIOS = {
    "a": ("500 random orientations, σ = 0.02 m/s² per axis, clean", 500, "random", 0.02, 0.0),
    "b": ("500 random orientations, σ = 0.02 m/s², 2 % knocked by 0.3–3 m/s²", 500, "random",
          0.02, 0.02),
    "c": ("slow spiral turn, 2000 rows (≈0.3° per row), σ = 0.02 m/s², clean", 2000, "spiral",
          0.02, 0.0),
    "d": ("50 random orientations (survey shots), σ = 0.05 m/s², clean", 50, "random", 0.05,
          0.0),
}


def run_scenario(key: str, runs: int, seed: int) -> tuple[str, list[str]]:
    title, n, layout, noise, knock_share = SCENARIOS[key]
    truth = default_accel_model()
    errors, sigmas, bounds, noise_ratio = [], [], [], []
    rejected, false_rejections, missed, ours_theirs, folds_ratio = [], [], [], [], []
    for i in range(runs):
        rng = np.random.default_rng([seed, ord(key), i])
        u = unit_rows(n, rng) if layout == "random" else spiral(n, 8)
        a = G * u
        raw = truth.to_raw(a) + rng.normal(scale=noise, size=a.shape)
        knocked = np.sort(rng.choice(n, int(round(knock_share * n)), replace=False))
        raw[knocked] += unit_rows(len(knocked), rng) * rng.uniform(0.3, 3.0, (len(knocked), 1))
        cal = points.calibrate_points(raw, G)
        clean = np.ones(n, dtype=bool)
        clean[knocked] = False
        bound = normfit.cramer_rao(truth, a[clean], np.full(int(clean.sum()), noise**2), G)
        errors.append(cal.model.as_vector() - truth.as_vector())
        sigmas.append(cal.sigma)
        bounds.append(np.diag(bound))
        noise_ratio.append(cal.noise_per_sample / noise)
        rejected.append(len(cal.rejected_rows))
        false_rejections.append(int(np.sum(clean[cal.rejected_rows])))
        effect = np.abs(np.linalg.norm(truth.apply(raw[knocked]), axis=1) - G)
        missed.append(int(np.sum(cal.kept[knocked[effect > cal.rejection_limit]])))
        correction, centre = magneto(raw, G)
        ours = np.linalg.norm(cal.model.apply(raw), axis=1)[cal.kept]
        theirs = np.linalg.norm((raw - centre) @ correction.T, axis=1)[cal.kept]
        ours_theirs.append((np.std(ours) / np.mean(ours)) / (np.std(theirs) / np.mean(theirs)))
        summary = cal.cross_validated_summary()
        if summary is not None:
            folds_ratio.append(summary[0] / cal.residual_rms_max()[0])
    e, s, b = np.array(errors), np.array(sigmas), np.array(bounds)
    lines = [f"## ({key}) {title}", "",
             f"Runs: {runs}. Noise per sample estimate / truth: {np.mean(noise_ratio):.3f} ± "
             f"{np.std(noise_ratio):.3f} (sd over runs). Rejected rows per run: mean "
             f"{np.mean(rejected):.2f}, of them not knocked: {np.sum(false_rejections)} in all "
             f"runs; knocks whose true norm effect exceeded the limit but were kept: "
             f"{np.sum(missed)} in all runs (of {len(knocked) * runs} knocks).",
             f"Spread std/mean of the calibrated norm on the kept rows, fieldcal / Magneto: mean "
             f"{np.mean(ours_theirs):.6f}, best {np.min(ours_theirs):.6f}, worst "
             f"{np.max(ours_theirs):.6f}; fieldcal ≤ Magneto in "
             f"{100 * np.mean(np.array(ours_theirs) <= 1):.0f} % of runs.",
             "k-fold (10 contiguous blocks) held-out RMS / fitted RMS: "
             + (f"mean {np.mean(folds_ratio):.3f}" if folds_ratio else "not run (too few rows)")
             + ".", "",
             "| parameter | RMSE | √mean CRLB | ratio | σ/CRLB | \\|e\\|<1σ | \\|e\\|<2σ |",
             "|---|---|---|---|---|---|---|"]
    for k, name in enumerate(PARAMETER_NAMES):
        rmse = math.sqrt(float(np.mean(e[:, k] ** 2)))
        crlb = math.sqrt(float(np.mean(b[:, k])))
        lines.append(f"| {name} | {rmse:.3g} | {crlb:.3g} | {rmse / crlb:.3f} | "
                     f"{math.sqrt(float(np.mean(s[:, k] ** 2))) / crlb:.3f} | "
                     f"{100 * np.mean(np.abs(e[:, k]) < s[:, k]):.1f} % | "
                     f"{100 * np.mean(np.abs(e[:, k]) < 2 * s[:, k]):.1f} % |")
    z = e / np.sqrt(b)
    lines += ["", f"All parameters: ratio √mean(e²/CRLB) = {math.sqrt(float(np.mean(z**2))):.3f}, "
              f"inside 1σ {100 * np.mean(np.abs(e) < s):.1f} %, inside 2σ "
              f"{100 * np.mean(np.abs(e) < 2 * s):.1f} % (expected 68.3 %, 95.4 %).", ""]
    return key, lines


def read_triad(path: Path, triad: str) -> np.ndarray:
    return np.concatenate([chunk.triads[triad] for chunk in open_log(path).chunks()])


def real_sets() -> list[tuple[str, np.ndarray]]:
    sets = [("ck_accmag/acc_log.csv accel (held poses)",
             read_triad(ROOT / "examples" / "ck_acc_log" / "acc_log.csv", "accel"))]
    tumble = SHARED / "ck_accmag" / "acc_mag_log.csv"
    if tumble.exists():
        sets.append(("ck_accmag/acc_mag_log.csv accel (gentle tumble)",
                     read_triad(tumble, "accel")))
        sets.append(("ck_accmag/acc_mag_log.csv mag (gentle tumble)", read_triad(tumble, "mag")))
    sets.append(("bazhin_mag/mag_out.txt (tumbling, integer counts)",
                 np.loadtxt(ROOT / "tests" / "data" / "bazhin_mag" / "mag_out.txt")))
    return sets


def real_table() -> list[str]:
    lines = ["## Real files", "",
             "Reference norm 1 (the unit of the output is the field's norm). Spreads are std/mean "
             "of the calibrated norm on the rows fieldcal keeps; Magneto fits all rows.", "",
             "| file | rows | verdict | rejected | noise/sample (raw) | fitted RMS | k-fold RMS / "
             "max | spread fieldcal | spread Magneto | time |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name, x in real_sets():
        verdict = points.looks_like_point_set(x)
        start = time.perf_counter()
        cal = points.calibrate_points(x, 1.0)
        elapsed = time.perf_counter() - start
        correction, centre = magneto(x, 1.0)
        ours = np.linalg.norm(cal.model.apply(x), axis=1)[cal.kept]
        theirs = np.linalg.norm((x - centre) @ correction.T, axis=1)[cal.kept]
        summary = cal.cross_validated_summary()
        kfold = "-" if summary is None else f"{summary[0]:.4g} / {summary[1]:.4g}"
        lines.append(f"| {name} | {len(x)} | {'point set' if verdict.is_point_set else 'held'} "
                     f"| {len(cal.rejected_rows)} | {cal.noise_per_sample:.3g} | "
                     f"{cal.residual_rms_max()[0]:.4g} | {kfold} | "
                     f"{np.std(ours) / np.mean(ours):.6f} | "
                     f"{np.std(theirs) / np.mean(theirs):.6f} | {elapsed:.2f} s |")
        notes.append(f"- {name}: {verdict.reason}."
                     + (f" Rejected rows: {points.row_ranges(cal.rejected_rows, limit=6)}."
                        if len(cal.rejected_rows) else ""))
    return lines + ["", *notes, ""]


def big_run(seed: int) -> list[str]:
    truth = default_accel_model()
    rng = np.random.default_rng([seed, 100_000])
    a = G * unit_rows(100_000, rng)
    raw = truth.to_raw(a) + rng.normal(scale=0.02, size=a.shape)
    tracemalloc.start()
    start = time.perf_counter()
    cal = points.calibrate_points(raw, G)
    elapsed = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return ["## 100 000 rows", "",
            f"Default settings (10 folds, Bonferroni limit {cal.rejection_sigmas:.2f} σ): "
            f"{elapsed:.2f} s under tracemalloc, peak traced memory {peak / 1e6:.0f} MB "
            f"(the input itself is {raw.nbytes / 1e6:.1f} MB); {len(cal.rejected_rows)} rows "
            "rejected.", ""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "points.md")
    args = parser.parse_args()
    started = time.perf_counter()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    body: list[str] = []
    for key in SCENARIOS:
        body += run_scenario(key, args.runs, args.seed)[1]
    body += real_table()
    body += big_run(args.seed)
    header = ["# Point-set benchmark (fieldcal.points)", "",
              f"- date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC",
              f"- command: `python3 bench/points.py --runs {args.runs} --seed {args.seed}`",
              f"- machine: {platform.machine()}, Python {platform.python_version()}, numpy "
              f"{np.__version__}; wall time {time.perf_counter() - started:.0f} s",
              f"- code: git {commit}",
              "- truth: simulate.default_accel_model() in m/s²; run i of scenario X uses "
              "`default_rng([seed, ord(X), i])`",
              "- ratio = RMSE / √mean(CRLB), CRLB from normfit.cramer_rao on the rows not knocked; "
              "σ/CRLB = √mean(σ²) / √mean(CRLB), σ the reported (χ²/dof-scaled) 1σ. Monte-Carlo "
              "standard error of a ratio ≈ ratio/√(2·runs) (7 % at 100 runs), of a coverage share "
              "≈ 4.7 points.", "",
              "Magneto is re-implemented from its description (tests/test_points.py: Li-Griffiths "
              "k = 4 on the raw samples, A⁻¹ = norm·sqrtm(Q/(nᵀQ⁻¹n − d)), centre −Q⁻¹n).", ""]
    text = "\n".join(header + body)
    args.out.write_text(text + "\n", encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
