#!/usr/bin/env python3
"""Six faces held once, fitted with bias and scale: are the reported 1σ honest?

Each run simulates one continuous recording of the six faces (fieldcal.simulate: rest, hand
tilt of 3°, smooth rotations between the holds), reduces and detects it with the project's
pipeline, lets the poses choose the model (``analyse_accel(kind=None)``: bias-scale for the six
faces) and fits it. Six poses for six terms leave no residual to scale the covariance by, so
the 1σ are the within-pose noise propagated through the solution alone; this measures whether
they hold:

* inside 1σ / 2σ: the share of |error| within the reported 1σ and 2σ (target 68 % / 95 %);
* ratio: RMSE over the RMS of the reported 1σ (target 1);
* before/after: the predicted 1σ of ``inspect`` (Cramér-Rao at a nominal model, before any
  fit) over the reported one.

Scenario (c) has the default simulated sensor, whose axes are 0.5°, -0.3° and 0.8° off
orthogonal: the bias-scale model is then not the truth, and the shares show what that costs;
(d) holds its faces square instead of 3° off by hand.

Usage: python3 bench/sixface.py [--runs N] [--seed S] [--workers W] [--out PATH]
Writes Markdown to bench/results/sixface.md (or --out) and prints it.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from _common import git_commit

from fieldcal import pipeline
from fieldcal.errors import FieldcalWarning
from fieldcal.model import AccelModel, ModelKind
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, default_accel_model, raw_per_m_s2, simulate

G = 9.80665
NAMES = ("bx", "by", "bz", "sx", "sy", "sz")
ORTHOGONAL = AccelModel(bias=np.array([0.25, -0.15, 0.35]), scale=np.array([1.01, 0.985, 1.02]),
                        alpha=0.0, beta=0.0, gamma=0.0)


def _counts_model() -> AccelModel:
    """ORTHOGONAL in counts of a 1024 counts-per-g part."""
    per = raw_per_m_s2("counts", 1024.0)
    return AccelModel(bias=ORTHOGONAL.bias * per, scale=ORTHOGONAL.scale * per, alpha=0.0,
                      beta=0.0, gamma=0.0)


SCENARIOS: dict[str, tuple[str, SimConfig]] = {
    "a": ("six faces, 10 s each, 100 Hz, σ = 0.01 m/s², orthogonal axes",
          SimConfig(poses="faces", hold_s=10.0, accel_noise=0.01, accel_model=ORTHOGONAL)),
    "b": ("as (a) in counts of a 1024 counts/g part, σ = 0.005 m/s² (0.52 counts), quantised "
          "to 1 count",
          SimConfig(poses="faces", hold_s=10.0, accel_noise=0.005, accel_units="counts",
                    accel_counts_per_g=1024.0, accel_quantum=1.0, accel_model=_counts_model())),
    "c": ("as (a) with the default sensor: axes 0.5°, -0.3°, 0.8° off orthogonal",
          SimConfig(poses="faces", hold_s=10.0, accel_noise=0.01,
                    accel_model=default_accel_model())),
    "d": ("as (c) with every face held square (no hand tilt)",
          SimConfig(poses="faces", hold_s=10.0, accel_noise=0.01, tilt_deg=0.0,
                    accel_model=default_accel_model())),
}


def one_run(scenario: str, index: int, seed: int) -> dict:
    warnings.simplefilter("ignore", FieldcalWarning)  # every run is marginal: exactly determined
    cfg = SCENARIOS[scenario][1]
    sim = simulate(cfg, np.random.default_rng([seed, ord(scenario), index]))
    reduced = pipeline.reduce(Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw,
                                                    gyro=sim.gyro_raw))
    analysed = pipeline.analyse_accel(reduced, pipeline.detect(reduced), gravity=G, kind=None)
    out = {"poses": len(analysed.poses), "kind": analysed.kind.value, "ok": False}
    if analysed.kind is not ModelKind.BIAS_SCALE or len(analysed.poses) != 6:
        return out
    predicted = pipeline.predicted_sigma(analysed)
    cal = pipeline.fit_accel(analysed).calibration
    assert cal is not None
    out.update(ok=True, error=(cal.model.as_vector() - cfg.accel_model.as_vector())[:6],
               sigma=cal.sigma[:6],
               predicted=None if predicted is None else predicted[:6],
               cross_validated=cal.cross_validated is None)
    return out


def _job(args: tuple[str, int, int]) -> dict:
    return one_run(*args)


def summarise(results: list[dict]) -> dict:
    ok = [r for r in results if r["ok"]]
    if not ok:
        return {"n": len(results), "ok": 0}
    error = np.array([r["error"] for r in ok])
    sigma = np.array([r["sigma"] for r in ok])
    z = np.abs(error) / sigma
    predicted = np.array([r["predicted"] for r in ok if r["predicted"] is not None])
    return {"n": len(results), "ok": len(ok),
            "inside1": np.mean(z < 1, axis=0), "inside2": np.mean(z < 2, axis=0),
            "rmse": np.sqrt(np.mean(error**2, axis=0)),
            "sigma": np.sqrt(np.mean(sigma**2, axis=0)),
            "ratio": np.sqrt(np.mean(error**2, axis=0)) / np.sqrt(np.mean(sigma**2, axis=0)),
            "predicted_over_reported": (np.median(predicted / sigma[:len(predicted)], axis=0)
                                        if len(predicted) == len(ok) else None),
            "no_cv": all(r["cross_validated"] for r in ok),
            "other": sorted({(r["kind"], r["poses"]) for r in results if not r["ok"]})}


def _row(values: np.ndarray, percent: bool, pooled: bool = True) -> str:
    """The six values, then their mean over the parameters ('—' where a mean means nothing)."""
    cells = [f"{100 * v:.1f} %" if percent else f"{v:.3g}" for v in values]
    mean = float(np.mean(values))
    return " | ".join([*cells, (f"{100 * mean:.1f} %" if percent else f"{mean:.3g}")
                       if pooled else "—"])


def render(summaries: dict[str, dict], args: argparse.Namespace, elapsed: float) -> str:
    lines = ["# Six faces held once, bias-scale: the 1σ against known truth (bench/sixface.py)",
             "",
             f"- date {datetime.date.today().isoformat()}, commit {git_commit() or '?'}; "
             f"{args.runs} runs a scenario, seed {args.seed}",
             f"- machine: {os.cpu_count()} cores ({platform.machine()}, Python "
             f"{platform.python_version()}, numpy {np.__version__}); wall time {elapsed:.0f} s",
             "- every run: simulate → reduce → detect → the poses choose the model → fit; the "
             "1σ are the within-pose noise propagated (zero degrees of freedom: no χ² scaling, "
             "no leave-one-out)", ""]
    header = "| | " + " | ".join(NAMES) + " | all |"
    rule = "|---" * (len(NAMES) + 2) + "|"
    for key, summary in summaries.items():
        lines += [f"## ({key}) {SCENARIOS[key][0]}", ""]
        lines.append(f"{summary['ok']} of {summary['n']} runs found six poses and chose "
                     "bias-scale" + (f" (the others: {summary['other']})"
                                     if summary.get("other") else "") + ".")
        if not summary["ok"]:
            lines.append("")
            continue
        lines += ["", header, rule,
                  f"| inside 1σ | {_row(summary['inside1'], True)} |",
                  f"| inside 2σ | {_row(summary['inside2'], True)} |",
                  f"| RMSE (raw unit) | {_row(summary['rmse'], False, pooled=False)} |",
                  f"| RMS reported 1σ | {_row(summary['sigma'], False, pooled=False)} |",
                  f"| RMSE / RMS 1σ | {_row(summary['ratio'], False)} |"]
        if summary["predicted_over_reported"] is not None:
            lines.append(f"| predicted 1σ (inspect) / reported | "
                         f"{_row(summary['predicted_over_reported'], False)} |")
        lines += ["", "Cross-validation: " + ("null in every run (no pose is left to hold "
                                              "out)." if summary["no_cv"] else "present?!"), ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20261218)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--scenarios", default="abcd")
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).resolve().parent / "results" / "sixface.md")
    args = parser.parse_args(argv)
    start = time.time()
    summaries = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for key in args.scenarios:
            t0 = time.time()
            results = list(pool.map(_job, [(key, i, args.seed) for i in range(args.runs)],
                                    chunksize=4))
            summaries[key] = summarise(results)
            print(f"[{key}] {args.runs} runs in {time.time() - t0:.0f} s", file=sys.stderr)
    text = render(summaries, args, time.time() - start)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
