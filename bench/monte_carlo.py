#!/usr/bin/env python3
"""Monte-Carlo benchmark of the automatic accelerometer pipeline against the Cramér-Rao bound.

Each run simulates one continuous recording (fieldcal.simulate), reduces and detects it with the
project's pipeline (reduce -> detect -> analyse_accel -> fit_accel) and compares the estimate with
the truth:

* efficiency: RMSE / sqrt(mean CRLB) per parameter, where the CRLB of a run is
  normfit.cramer_rao(true model, g * true 'up' of the poses actually used, true per-sample noise
  variance / n samples of each used pose, g);
* honesty: share of |error| < 1 sigma and < 2 sigma with the reported cal.sigma;
* for the paper scenario: before / after (in-sample) / leave-one-pose-out norm errors;
* for the creep+knock scenario: what happened to the creeping and knocked holds.

Usage: python3 bench/monte_carlo.py [--runs N] [--seed S] [--workers W] [--out PATH]
Writes Markdown to bench/results/monte_carlo.md (or --out) and prints it.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import platform
import subprocess
import sys
import time
import traceback
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from fieldcal import normfit, pipeline, static, stats
from fieldcal.errors import FieldcalWarning
from fieldcal.model import PARAMETER_NAMES, AccelModel
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, raw_per_m_s2, simulate

GROUPS = {"bias": (0, 1, 2), "scale": (3, 4, 5), "angles": (6, 7, 8)}

PAPER_MODEL = AccelModel(bias=np.array([0.12, -0.28, 0.37]),
                         scale=np.array([1.008, 0.991, 1.006]),
                         alpha=math.radians(0.3), beta=math.radians(-0.6),
                         gamma=math.radians(1.0))

SCENARIOS: dict[str, tuple[str, SimConfig]] = {
    "a": ("faces-corners (14), 10 s, 100 Hz, σ=0.01 m/s², default model",
          SimConfig(poses="faces-corners", hold_s=10.0, rate_hz=100.0, accel_noise=0.01)),
    "b": ("random 20, 10 s, 100 Hz, σ=0.01 m/s², default model",
          SimConfig(poses="random", n_poses=20, hold_s=10.0, rate_hz=100.0, accel_noise=0.01)),
    "c": ("paper: random 20, 20 s, 100 Hz, σ=0.042 m/s², b=(0.12,-0.28,0.37)",
          SimConfig(poses="random", n_poses=20, hold_s=20.0, rate_hz=100.0, accel_noise=0.042,
                    accel_model=PAPER_MODEL)),
    "d": ("faces-corners (14) + creep_poses=2 + disturbed_poses=1, 10 s, 100 Hz, σ=0.01",
          SimConfig(poses="faces-corners", hold_s=10.0, rate_hz=100.0, accel_noise=0.01,
                    creep_poses=2, disturbed_poses=1)),
    "e": ("as (d) without a gyroscope (accel-only detection)",
          SimConfig(poses="faces-corners", hold_s=10.0, rate_hz=100.0, accel_noise=0.01,
                    creep_poses=2, disturbed_poses=1, gyro=False)),
    "f": ("as (d) with slow creep 0.2 °/s (under the 0.5 °/s gyro gate; docs/method.md)",
          SimConfig(poses="faces-corners", hold_s=10.0, rate_hz=100.0, accel_noise=0.01,
                    creep_poses=2, disturbed_poses=1, creep_rate_deg_s=0.2)),
}


# -- one run ---------------------------------------------------------------------------------
def _overlap(t0: float, t1: float, holds: np.ndarray) -> np.ndarray:
    return np.clip(np.minimum(t1, holds[:, 1]) - np.maximum(t0, holds[:, 0]), 0.0, None)


def _match(t0: float, t1: float, holds: np.ndarray) -> int:
    """Index of the true hold overlapping [t0, t1] most; -1 when none overlaps."""
    ov = _overlap(t0, t1, holds)
    return int(np.argmax(ov)) if ov.max() > 0 else -1


def one_run(scenario: str, index: int, seed: int) -> dict:
    # Weak runs are counted in the tables; their warnings would only flood the terminal.
    warnings.simplefilter("ignore", FieldcalWarning)
    cfg = SCENARIOS[scenario][1]
    rng = np.random.default_rng([seed, ord(scenario), index])
    sim = simulate(cfg, rng)
    g = cfg.gravity_m_s2
    out: dict = {"scenario": scenario, "index": index, "ok": False}
    try:
        settings = static.DetectorSettings()
        reduced = pipeline.reduce(Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw,
                                                        gyro=sim.gyro_raw), settings)
        run0 = pipeline.analyse_accel(reduced, pipeline.detect(reduced, settings), gravity=g,
                                      settings=settings)
        out["detected"] = len(run0.poses)
        run = pipeline.fit_accel(run0)
    except Exception as err:  # noqa: BLE001 - counted and reported, never hidden
        out["error"] = f"{type(err).__name__}: {err}"
        out["error_type"] = type(err).__name__
        out["traceback"] = traceback.format_exc(limit=3)
        return out
    cal = run.calibration
    truth = cfg.accel_model
    noise_raw = cfg.accel_noise * raw_per_m_s2(cfg.accel_units)

    hold_of = np.array([_match(p.t_start, p.t_end, sim.holds) for p in run.poses])
    if np.any(hold_of < 0):
        out["error"] = "a used pose overlaps no true hold"
        out["error_type"] = "Unmatched"
        return out
    ups = sim.directions[hold_of]
    n_samples = np.array([p.n for p in run.poses], dtype=float)
    crlb = normfit.cramer_rao(truth, g * ups, noise_raw**2 / n_samples, g)
    # The bound had every true hold been used whole (creeping and knocked ones included):
    # what the detector's trimming and rejections cost.
    hold_n = np.round((sim.holds[:, 1] - sim.holds[:, 0]) * cfg.rate_hz)
    crlb_all = normfit.cramer_rao(truth, g * sim.directions, noise_raw**2 / hold_n, g)

    # What the detector / robust step did with each true hold.
    p = len(sim.holds)
    used = np.bincount(hold_of, minlength=p)
    rejected_of = [_match(r.t_start, r.t_end, sim.holds) for r in run.detection.rejected]
    dropped_of = [_match(d.pose.t_start, d.pose.t_end, sim.holds) for d in run.dropped]
    detected_of = [_match(q.t_start, q.t_end, sim.holds) for q in run0.poses]
    holds_fate = []
    for k in range(p):
        kind = ("creep+knock" if sim.creeping[k] and sim.disturbed[k] else "creep"
                if sim.creeping[k] else "knock" if sim.disturbed[k] else "clean")
        holds_fate.append({
            "kind": kind,
            "used": int(used[k]),
            "detected": int(sum(1 for h in detected_of if h == k)),
            "rejected": int(sum(1 for h in rejected_of if h == k)),
            "dropped": int(sum(1 for h in dropped_of if h == k)),
        })
    # Used poses whose true direction moved: creep over the pose's own span.
    used_creep = int(sum(sim.creeping[h] for h in hold_of))
    used_knock_spans = 0
    for q, h in zip(run.poses, hold_of, strict=True):
        if sim.disturbed[h]:
            b0 = sim.bump_start_s[h]
            if any(a < b0 + cfg.bump_s and b > b0 for a, b in q.spans):
                used_knock_spans += 1

    out.update({
        "ok": True,
        "error_vec": cal.model.as_vector() - truth.as_vector(),
        "sigma": cal.sigma,
        "crlb": np.diag(crlb),
        "crlb_all": np.diag(crlb_all),
        "n_used": len(run.poses),
        "n_dropped": len(run.dropped),
        "n_rejected": len(run.detection.rejected),
        "dropped_reasons": [d.reason for d in run.dropped],
        "rejected_reasons": [r.reason for r in run.detection.rejected],
        "birge": cal.birge_ratio,
        "inflated": cal.inflated,
        "noise_ratio": float(np.mean(run.noise_per_sample) / noise_raw**2),
        "before": run.before,
        "residuals": cal.residuals,
        "loo": cal.cross_validated,
        "holds_fate": holds_fate,
        "used_creep": used_creep,
        "used_knock_spans": used_knock_spans,
        "mean_pose_s": float(np.mean(n_samples) / cfg.rate_hz),
        "hold_s": cfg.hold_s,
    })
    return out


def _job(args: tuple[str, int, int]) -> dict:
    return one_run(*args)


# -- summaries -------------------------------------------------------------------------------
def _fmt(x: float, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "—"
    return f"{x:.{digits}g}"


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def summarise(scenario: str, results: list[dict]) -> dict:
    ok = [r for r in results if r["ok"]]
    errors: dict[str, int] = {}
    for r in results:
        if not r["ok"]:
            errors[r["error_type"]] = errors.get(r["error_type"], 0) + 1
    s = {"n": len(results), "ok": len(ok), "errors": errors,
         "messages": sorted({r["error"] for r in results if not r["ok"]})[:5]}
    if not ok:
        return s
    e = np.array([r["error_vec"] for r in ok])
    sig = np.array([r["sigma"] for r in ok])
    crlb = np.array([r["crlb"] for r in ok])
    rmse = np.sqrt(np.mean(e**2, axis=0))
    bound = np.sqrt(np.mean(crlb, axis=0))
    ratio = rmse / bound
    ratio_norm = np.sqrt(np.mean(e**2 / crlb, axis=0))  # docs/method.md, step 3's √mean(e²/CRLB)
    ratio_all = rmse / np.sqrt(np.mean([r["crlb_all"] for r in ok], axis=0))
    z = np.abs(e) / sig
    s.update({
        "rmse": rmse, "bound": bound, "ratio": ratio, "ratio_norm": ratio_norm,
        "sigma_over_bound": np.sqrt(np.mean(sig**2, axis=0)) / bound,
        "mean_bias": np.mean(e, axis=0) / bound,
        "cov1": np.mean(z < 1, axis=0), "cov2": np.mean(z < 2, axis=0),
        "z_rms": np.sqrt(np.mean(z**2, axis=0)),
        "groups": {},
        "n_used": np.mean([r["n_used"] for r in ok]),
        "n_used_min": min(r["n_used"] for r in ok),
        "dropped_runs": sum(r["n_dropped"] > 0 for r in ok),
        "dropped_total": sum(r["n_dropped"] for r in ok),
        "rejected_total": sum(r["n_rejected"] for r in ok),
        "birge": np.mean([r["birge"] for r in ok]),
        "inflated": np.mean([r["inflated"] for r in ok]),
        "noise_ratio": np.mean([r["noise_ratio"] for r in ok]),
        "noise_ratio_sd": np.std([r["noise_ratio"] for r in ok]),
        "mean_pose_s": np.mean([r["mean_pose_s"] for r in ok]),
    })
    for name, idx in GROUPS.items():
        idx = list(idx)
        s["groups"][name] = {
            "ratio": float(np.sqrt(np.mean(ratio[idx] ** 2))),
            "ratio_norm": float(np.sqrt(np.mean(ratio_norm[idx] ** 2))),
            "ratio_all": float(np.sqrt(np.mean(ratio_all[idx] ** 2))),
            "sigma_over_bound": float(np.sqrt(np.mean(s["sigma_over_bound"][idx] ** 2))),
            "cov1": float(np.mean(z[:, idx] < 1)), "cov2": float(np.mean(z[:, idx] < 2)),
            "z_rms": float(np.sqrt(np.mean(z[:, idx] ** 2))),
        }
    # Norm errors (before / in-sample / LOO), per run RMS and max.
    def per_run(key: str) -> tuple[np.ndarray, np.ndarray]:
        # NaN marks a held-out pose the others cannot predict (pipeline.fit_accel).
        summaries = [stats.rms_and_max(r[key]) for r in ok if r[key] is not None]
        summaries = [x for x in summaries if x is not None]
        return (np.array([x[0] for x in summaries]), np.array([x[1] for x in summaries]))
    s["norms"] = {k: per_run(k) for k in ("before", "residuals", "loo")}
    s["unpredicted_folds"] = int(sum(np.sum(~np.isfinite(r["loo"])) for r in ok
                                     if r["loo"] is not None))
    s["folds"] = int(sum(len(r["loo"]) for r in ok if r["loo"] is not None))
    # Fate of the creeping / knocked holds.
    fate = {}
    for kind in ("creep", "knock", "creep+knock", "clean"):
        holds = [h for r in ok for h in r["holds_fate"] if h["kind"] == kind]
        if not holds:
            continue
        fate[kind] = {
            "holds": len(holds),
            "no_pose_detected": sum(h["detected"] == 0 and h["rejected"] == 0 for h in holds),
            "rejected": sum(h["rejected"] > 0 for h in holds),
            "dropped": sum(h["dropped"] > 0 for h in holds),
            "used": sum(h["used"] > 0 for h in holds),
            "used_poses": sum(h["used"] for h in holds),
            "split": sum(h["detected"] > 1 for h in holds),
        }
    s["fate"] = fate
    s["used_creep"] = sum(r["used_creep"] for r in ok)
    s["used_knock_spans"] = sum(r["used_knock_spans"] for r in ok)
    reasons: dict[str, int] = {}
    for r in ok:
        for text in r["rejected_reasons"]:
            key = "rejected: " + text.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        for _text in r["dropped_reasons"]:
            key = "dropped (norm-residual outlier)"
            reasons[key] = reasons.get(key, 0) + 1
    s["reasons"] = reasons
    return s


def render(summaries: dict[str, dict], args: argparse.Namespace, elapsed: float,
           per_scenario_s: dict[str, float]) -> str:
    lines: list[str] = []
    add = lines.append
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=Path(__file__).resolve().parent, check=False)
        dirty = subprocess.run(["git", "status", "--porcelain", "src"], capture_output=True,
                               text=True, cwd=Path(__file__).resolve().parent, check=False)
        rev = head.stdout.strip() + (" + uncommitted changes in src/" if dirty.stdout.strip()
                                     else "")
    except OSError:
        rev = "unknown"
    add("# Monte-Carlo benchmark of the automatic accelerometer pipeline")
    add("")
    add(f"- date: {now}")
    add(f"- command: `python3 bench/monte_carlo.py --runs {args.runs} --seed {args.seed}"
        f" --workers {args.workers}`")
    add(f"- N = {args.runs} runs per scenario, seed {args.seed} "
        "(run i of scenario X uses `default_rng([seed, ord(X), i])`)")
    add(f"- machine: 2 cores ({platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}); wall time {elapsed:.0f} s "
        f"({', '.join(f'{k}: {v:.0f} s' for k, v in per_scenario_s.items())})")
    add(f"- code: git {rev}")
    add("- pipeline: simulate → Recording.from_arrays → pipeline.reduce → pipeline.detect → "
        "pipeline.analyse_accel(gravity=g) → pipeline.fit_accel(run) (robust, default settings)")
    add("- CRLB per run: normfit.cramer_rao(true model, g·true up of each *used* pose "
        "(matched to the true hold by time overlap), σ²_true/n_pose, g)")
    add("- ratio = RMSE / √mean(CRLB) (1 = efficient); ratio* = √mean(e²/CRLB) (docs/method.md); "
        "group = RMS over its 3 members. Monte-Carlo standard error of a ratio ≈ ratio/√(2N) "
        f"≈ {100 / math.sqrt(2 * args.runs):.0f} %; of a coverage share ≈ "
        f"{100 * math.sqrt(0.68 * 0.32 / args.runs):.1f} pp per parameter.")
    add("- ratio vs all holds whole = RMSE / √CRLB had every true hold (creeping and knocked "
        "ones too) been used over its whole length: the information the detector's trimming "
        "and losses cost.")
    add("- σ/CRLB = √mean(cal.sigma²) / √mean(CRLB): how big the reported σ is relative "
        "to the bound.")
    add("")
    for key, s in summaries.items():
        title = SCENARIOS[key][0]
        add(f"## ({key}) {title}")
        add("")
        err_text = ", ".join(f"{k}: {v}" for k, v in s["errors"].items()) or "none"
        add(f"Runs: {s['n']}, succeeded {s['ok']}, raised/failed: {err_text}.")
        for m in s.get("messages", []):
            add(f"  - e.g. `{m[:200]}`")
        if not s["ok"]:
            add("")
            continue
        add(f"Used poses per run: mean {s['n_used']:.2f} (min {s['n_used_min']}); "
            f"mean used pose length {s['mean_pose_s']:.2f} s of a "
            f"{SCENARIOS[key][1].hold_s:g} s hold; "
            f"runs with a dropped pose: {s['dropped_runs']} ({s['dropped_total']} poses); "
            f"detector rejections: {s['rejected_total']}. "
            f"Pooled noise estimate / truth (variance): {s['noise_ratio']:.3f} "
            f"± {s['noise_ratio_sd']:.3f} (sd over runs); mean Birge ratio {s['birge']:.3f}; "
            f"covariance inflated in {_pct(s['inflated'])} of runs.")
        add("")
        add("| parameter | RMSE | √mean CRLB | ratio | ratio* | σ/CRLB | mean e/√CRLB "
            "| \\|e\\|<1σ | \\|e\\|<2σ |")
        add("|---|---|---|---|---|---|---|---|---|")
        for i, name in enumerate(PARAMETER_NAMES):
            unit = 1.0
            add(f"| {name} | {_fmt(s['rmse'][i] * unit)} | {_fmt(s['bound'][i] * unit)} "
                f"| {s['ratio'][i]:.3f} | {s['ratio_norm'][i]:.3f} "
                f"| {s['sigma_over_bound'][i]:.3f} | {s['mean_bias'][i]:+.3f} "
                f"| {_pct(s['cov1'][i])} | {_pct(s['cov2'][i])} |")
        add("")
        add("| group | ratio (target ≤ 1.1) | ratio* | ratio vs all holds whole | σ/CRLB "
            "| \\|e\\|<1σ (≈68 %) | \\|e\\|<2σ (≈95 %) | RMS of e/σ |")
        add("|---|---|---|---|---|---|---|---|")
        for name, gsum in s["groups"].items():
            add(f"| {name} | {gsum['ratio']:.3f} | {gsum['ratio_norm']:.3f} "
                f"| {gsum['ratio_all']:.3f} | {gsum['sigma_over_bound']:.3f} "
                f"| {_pct(gsum['cov1'])} | {_pct(gsum['cov2'])} | {gsum['z_rms']:.3f} |")
        add("")
        if key == "c":
            add("Paper vs ours (norm error |a| − g, m/s²; per run RMS and max |·| over its "
                "poses, then mean (median) over runs):")
            add("")
            add("| | paper | ours before (run.before) | ours after, in-sample "
                "(cal.residuals) | ours after, leave-one-pose-out (cal.cross_validated) |")
            add("|---|---|---|---|---|")
            nb, nr, nl = (s["norms"][k] for k in ("before", "residuals", "loo"))

            def mm(a: np.ndarray) -> str:
                return f"{np.mean(a):.4g} ({np.median(a):.4g})" if len(a) else "—"
            add(f"| RMS | before 0.1247 → after 7.023e-4 | {mm(nb[0])} | {mm(nr[0])} "
                f"| {mm(nl[0])} |")
            add(f"| max | before 0.4077 → after 0.0031 | {mm(nb[1])} | {mm(nr[1])} "
                f"| {mm(nl[1])} |")
            add("")
            ratio_max = nr[1] / nr[0]
            add(f"Leave-one-out folds whose other poses could not be used (cond(H) > 20 "
                f"without the pose; left out of the figures): {s['unpredicted_folds']} of "
                f"{s['folds']}.")
            add("")
            add(f"In-sample max/RMS: mean {np.mean(ratio_max):.2f}, 99th percentile "
                f"{np.quantile(ratio_max, 0.99):.2f}, share of runs with max ≥ 4.4×RMS "
                f"(the paper's 0.0031/7.0e-4): {_pct(np.mean(ratio_max >= 4.4))}; "
                f"share of runs with max ≥ 0.0031: {_pct(np.mean(nr[1] >= 0.0031))}.")
            add("")
        if s.get("fate") and (s["fate"].get("creep") or s["fate"].get("knock")):
            add("Fate of the disturbed holds (counted over all successful runs; a knocked hold "
                "gives two still stretches, kept as one pose of two spans when they agree):")
            add("")
            add("| hold kind | holds | no static run found | rejected by detector "
                "| dropped by robust step | used (≥1 pose) | used poses | used as ≥2 poses |")
            add("|---|---|---|---|---|---|---|---|")
            for kind, f in s["fate"].items():
                add(f"| {kind} | {f['holds']} | {f['no_pose_detected']} | {f['rejected']} "
                    f"| {f['dropped']} | {f['used']} | {f['used_poses']} | {f['split']} |")
            add("")
            add(f"Used poses that lie on a creeping hold: {s['used_creep']}; used poses that "
                f"average the knock itself: {s['used_knock_spans']}. "
                f"Reasons: {s['reasons'] or 'none'}.")
            add("")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--scenarios", default="abcdef")
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).resolve().parent / "results" / "monte_carlo.md")
    args = parser.parse_args(argv)
    start = time.time()
    summaries: dict[str, dict] = {}
    per_scenario_s: dict[str, float] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for key in args.scenarios:
            t0 = time.time()
            jobs = [(key, i, args.seed) for i in range(args.runs)]
            results = list(pool.map(_job, jobs, chunksize=4))
            per_scenario_s[key] = time.time() - t0
            summaries[key] = summarise(key, results)
            print(f"[{key}] {args.runs} runs in {per_scenario_s[key]:.0f} s", file=sys.stderr)
    text = render(summaries, args, time.time() - start, per_scenario_s)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
