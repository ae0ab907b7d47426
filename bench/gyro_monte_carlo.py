#!/usr/bin/env python3
"""Monte-Carlo benchmark of the automatic gyroscope calibration (issue 10, "Must show").

Each run draws a MEMS gyro truth (scale errors, six misalignment terms, bias), simulates a
hand-held session of 31 static poses joined by 30 motions (fieldcal.simulate, Earth rate on),
and calibrates it exactly as a user would, with no guess and no option:

    fieldcal.api.fit(fieldcal.api.analyse(Recording.from_arrays(t=..., accel=..., gyro=...),
                                             sensors=("accel", "gyro")))

It compares the file's ``sensors.gyro`` with the truth:

* scale error, ppm: fitted D_ii / true D_ii − 1 (D in raw units per rad/s);
* misalignment error, degrees: fitted C_ij − true C_ij (C_ij = D_ij / D_ii, radians → degrees);
* bias error against its noise floor: (fitted b − true b) / reported 1σ, and the reported 1σ
  against the white-noise floor σ_noise / √(still samples used);
* honesty: the share of |error| inside the reported 1σ and 2σ (≈ 68 % and 95 % when honest);
* a run that raises, or whose gyro is left out (a note), is a failure: counted and reported.

The bias fieldcal reports is the mean still reading, which holds the Earth rate (7.3e-5 rad/s)
projected on each pose (pipeline.analyse_gyro, gyro.still_bias). The table also gives the bias
error after removing the true Earth-rate mean over the poses, to show what that term costs.

Usage: python3 bench/gyro_monte_carlo.py [--runs N] [--seed S] [--workers W] [--out PATH]
Writes Markdown to bench/results/gyro_monte_carlo.md (or --out) and prints it.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from dataclasses import replace
from pathlib import Path

import numpy as np

from fieldcal import api, gyro
from fieldcal.errors import FieldcalWarning
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, simulate

#: MPU-6050 datasheet total RMS noise, 0.05 °/s at 100 Hz bandwidth, doubled: rad/s per sample.
MEMS_NOISE_RAD_S = math.radians(0.1)
#: Spread of the drawn truth: scale errors (1σ), misalignment (uniform ±), bias (uniform ±).
SCALE_SPREAD = 0.01
MISALIGNMENT_DEG = 0.5
BIAS_RAD_S = math.radians(3.0)

#: The hand-held session: 31 random poses held 5 s, 2 s motions with up to ±90° of yaw and a
#: 1 m/s² push of the hand, 0.02 m/s² tremor in the holds, a MEMS accelerometer noise.
SESSION = SimConfig(poses="random", n_poses=31, hold_s=5.0, move_s=2.0, rate_hz=100.0,
                    accel_noise=0.02, hand_tremor_m_s2=0.02, translation_m_s2=1.0,
                    gyro_noise_rad_s=MEMS_NOISE_RAD_S, earth_rate=True, latitude_deg=45.0)

SCENARIOS: dict[str, tuple[str, SimConfig]] = {
    "rad/s": ("gyro in rad/s, accel in m/s²", SESSION),
    "counts": ("offset-binary counts: gyro 65.5 counts per °/s (±500 °/s) + 32768, accel "
               "4096 counts per g (±8 g) + 32768, both integers",
               replace(SESSION, gyro_units="counts", gyro_counts_per_dps=65.5,
                       gyro_offset=32768.0, accel_units="counts", accel_counts_per_g=4096.0,
                       accel_offset=32768.0, accel_quantum=1.0, accel_range=32767.0,
                       accel_model=None)),
}


# -- one run ---------------------------------------------------------------------------------
def draw_truth(cfg: SimConfig, rng: np.random.Generator) -> SimConfig:
    """The session with one MEMS gyro's errors drawn from ``rng``."""
    scale = 1.0 + SCALE_SPREAD * rng.standard_normal(3)
    misalignment = np.radians(rng.uniform(-MISALIGNMENT_DEG, MISALIGNMENT_DEG, size=6))
    bias = rng.uniform(-BIAS_RAD_S, BIAS_RAD_S, size=3)
    return replace(cfg, gyro_scale=tuple(scale), gyro_misalignment=tuple(misalignment),
                   gyro_bias_rad_s=tuple(bias))


def _still_rows(t_s: np.ndarray, poses: list) -> np.ndarray:
    """Samples inside the used poses' spans, shape (N,) bool."""
    rows = np.zeros(len(t_s), dtype=bool)
    for pose in poses:
        rows |= (t_s >= pose.t_start) & (t_s <= pose.t_end)
    return rows


def _misalignment(d: np.ndarray) -> np.ndarray:
    """The six C_ij = D_ij / D_ii of a 3×3 D, in the order of gyro.MISALIGNMENT_TERMS."""
    return (d / np.diag(d)[:, None])[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]]


def one_run(scenario: str, index: int, seed: int, latitude: bool = False) -> dict:
    # Weak runs are counted in the tables; their warnings would only flood the terminal.
    warnings.simplefilter("ignore", FieldcalWarning)
    key = sum(map(ord, scenario))
    cfg = draw_truth(SCENARIOS[scenario][1], np.random.default_rng([seed, key, index, 0]))
    sim = simulate(cfg, np.random.default_rng([seed, key, index, 1]))
    out: dict = {"scenario": scenario, "index": index, "ok": False}
    start = time.perf_counter()
    try:
        place = (dict(gravity=cfg.gravity_m_s2, latitude=cfg.latitude_deg) if latitude
                 else {})
        done = api.fit(api.analyse(Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw,
                                                            gyro=sim.gyro_raw),
                                      sensors=("accel", "gyro"), **place))
    except Exception as err:  # noqa: BLE001 - counted and reported, never hidden
        out["error"] = f"{type(err).__name__}: {err}"
        out["error_type"] = type(err).__name__
        out["traceback"] = traceback.format_exc(limit=3)
        return out
    out["seconds"] = time.perf_counter() - start
    result = done.calibration.sensors.get("gyro")
    if result is None or done.gyro is None or done.gyro.fit is None:
        out["error"] = "gyro not calibrated: " + "; ".join(done.notes)
        out["error_type"] = "NotCalibrated"
        return out
    truth = sim.truth()["gyro"]
    scale_true = np.diag(np.array(truth["model"]["matrix"]))
    misalignment_true = np.array(truth["model"]["misalignment"])
    bias_true = np.array(truth["model"]["bias"])
    k = truth["raw_per_rad_s"]

    # The Earth rate in the still samples, raw units: the same recording (the Earth rate draws
    # nothing from the generator) without it, subtracted, over the samples of the used poses.
    flat = simulate(replace(cfg, earth_rate=False), np.random.default_rng([seed, key, index, 1]))
    assert sim.t_s is not None and sim.gyro_raw is not None and flat.gyro_raw is not None
    still = _still_rows(sim.t_s, done.accel.poses)
    earth = np.mean(sim.gyro_raw[still] - flat.gyro_raw[still], axis=0)

    run = done.gyro
    fit = run.fit
    # The gyro is calibrated into the *fitted* accelerometer frame (SPEC), which the accel's
    # own errors rotate against the true one by R, the rotation part of M_fit·M_true⁻¹: the
    # truth in that frame is D·Rᵀ.
    m_accel = done.accel.calibration.model.correction @ np.linalg.inv(
        np.array(sim.truth()["accel"]["correction"]["matrix"]))
    u, _, vt = np.linalg.svd(m_accel)
    misalignment_frame = _misalignment(np.array(truth["model"]["matrix"]) @ (u @ vt).T)
    diagnostic: dict = {}
    if len(run.motions) == len(sim.directions) - 1:
        # The same motions with the simulator's true 'up' directions: what the accelerometer's
        # errors in the ups cost the gyro's 1σ.
        ups = sim.directions
        exact = gyro.fit([dataclasses.replace(m, up_before=ups[i], up_after=ups[i + 1])
                          for i, m in enumerate(run.motions)], run.bias.bias)
        diagnostic = {"mis_z_true_ups": (exact.misalignment - misalignment_true)
                      / exact.misalignment_sigma,
                      "scale_z_true_ups": (exact.scale - scale_true) / exact.scale_sigma}
    error_bias = result.offset - bias_true
    out.update({
        "ok": True,
        "scale_err_ppm": 1e6 * (result.scale / scale_true - 1.0),
        "scale_z": (result.scale - scale_true) / result.scale_sigma,
        "mis_err_deg": np.degrees(result.misalignment - misalignment_true),
        "mis_z": (result.misalignment - misalignment_true) / result.misalignment_sigma,
        "mis_err_frame_deg": np.degrees(result.misalignment - misalignment_frame),
        "mis_z_frame": (result.misalignment - misalignment_frame) / result.misalignment_sigma,
        **diagnostic,
        "window_s": float(np.mean([m.t_s[-1] - m.t_s[0] for m in run.motions])),
        "bias_err_rad_s": error_bias / k,
        "bias_sigma_rad_s": result.bias_sigma / k,
        "bias_z": error_bias / result.bias_sigma,
        "bias_z_earth_removed": (error_bias - earth) / result.bias_sigma,
        "earth_rad_s": earth / k,
        # White noise of the still samples the bias averages: its floor.
        "bias_floor_rad_s": cfg.gyro_noise_rad_s / math.sqrt(int(still.sum())),
        "motions": len(run.motions),
        "skipped": len(run.skipped),
        "poses": len(done.accel.poses),
        "residual_rms_deg": float(np.sqrt(np.mean(fit.residual_deg**2))),
        "loo_rms_deg": float(np.sqrt(np.mean(fit.loo_residual_deg**2))),
        "converged": bool(fit.converged),
        "units": result.units,
    })
    return out


def _job(args: tuple[str, int, int]) -> dict:
    return one_run(*args)


# -- summaries -------------------------------------------------------------------------------
#: Parameter groups: result key of the error, of its z = error / reported 1σ, names, unit.
GROUPS = {
    "scale": ("scale_err_ppm", "scale_z", ("x", "y", "z"), "ppm"),
    "misalignment": ("mis_err_deg", "mis_z", ("xy", "xz", "yx", "yz", "zx", "zy"), "°"),
    "bias": ("bias_err_rad_s", "bias_z", ("x", "y", "z"), "rad/s"),
}


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _g(x: float) -> str:
    return f"{x:.3g}"


def summarise(results: list[dict]) -> dict:
    ok = [r for r in results if r["ok"]]
    failures: dict[str, int] = {}
    for r in results:
        if not r["ok"]:
            failures[r["error_type"]] = failures.get(r["error_type"], 0) + 1
    s: dict = {"n": len(results), "ok": len(ok), "failures": failures,
               "messages": sorted({r["error"] for r in results if not r["ok"]})[:5]}
    if not ok:
        return s
    for name, (err_key, z_key, _, _) in GROUPS.items():
        e = np.abs(np.array([r[err_key] for r in ok]))
        z = np.abs(np.array([r[z_key] for r in ok]))
        s[name] = {"median": float(np.median(e)), "p95": float(np.quantile(e, 0.95)),
                   "rms": float(np.sqrt(np.mean(e**2))),
                   "cov1": float(np.mean(z < 1)), "cov2": float(np.mean(z < 2)),
                   "z_rms": float(np.sqrt(np.mean(z**2))),
                   "per": [{"median": float(np.median(e[:, i])),
                            "p95": float(np.quantile(e[:, i], 0.95)),
                            "cov1": float(np.mean(z[:, i] < 1)),
                            "cov2": float(np.mean(z[:, i] < 2)),
                            "z_rms": float(np.sqrt(np.mean(z[:, i] ** 2)))}
                           for i in range(e.shape[1])]}
    s["extra"] = {}
    for label, err_key, z_key in (
            ("misalignment vs the fitted accel frame (°)", "mis_err_frame_deg", "mis_z_frame"),
            ("misalignment, same motions with the true ups (diagnostic)", None,
             "mis_z_true_ups"),
            ("scale, same motions with the true ups (diagnostic)", None, "scale_z_true_ups"),
            ("bias − true Earth-rate mean (rad/s)", None, "bias_z_earth_removed")):
        rows = [r for r in ok if z_key in r]
        if not rows:
            continue
        z = np.abs(np.array([r[z_key] for r in rows]))
        extra = {"runs": len(rows), "cov1": float(np.mean(z < 1)),
                 "cov2": float(np.mean(z < 2)), "z_rms": float(np.sqrt(np.mean(z**2)))}
        if err_key:
            e = np.abs(np.array([r[err_key] for r in rows]))
            extra.update(median=float(np.median(e)), p95=float(np.quantile(e, 0.95)),
                         rms=float(np.sqrt(np.mean(e**2))))
        s["extra"][label] = extra
    sigma = np.array([r["bias_sigma_rad_s"] for r in ok])
    floor = np.array([r["bias_floor_rad_s"] for r in ok])
    earth = np.abs(np.array([r["earth_rad_s"] for r in ok]))
    s["bias_sigma_median"] = float(np.median(sigma))
    s["bias_floor_median"] = float(np.median(floor))
    s["sigma_over_floor"] = float(np.median(sigma / floor[:, None]))
    s["earth_median"] = float(np.median(earth))
    s["earth_over_sigma"] = float(np.median(earth / sigma))
    for key in ("motions", "poses", "skipped", "residual_rms_deg", "loo_rms_deg", "seconds",
                "window_s"):
        s[key] = float(np.mean([r[key] for r in ok]))
    s["motions_min"] = min(r["motions"] for r in ok)
    s["not_converged"] = sum(not r["converged"] for r in ok)
    s["units"] = sorted({r["units"] for r in ok})
    return s


def _revision() -> str:
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, cwd=here, check=False)
        dirty = subprocess.run(["git", "status", "--porcelain", "src"], capture_output=True,
                               text=True, cwd=here, check=False)
    except OSError:
        return "unknown"
    return head.stdout.strip() + (" + uncommitted changes in src/" if dirty.stdout.strip()
                                  else "")


def render(summaries: dict[str, dict], args: argparse.Namespace, elapsed: float) -> str:
    lines: list[str] = []
    add = lines.append
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    add("# Monte-Carlo benchmark of the automatic gyroscope calibration")
    add("")
    add(f"- date: {now}")
    add(f"- command: `python3 bench/gyro_monte_carlo.py --runs {args.runs} --seed {args.seed} "
        f"--workers {args.workers}{' --latitude' if args.latitude else ''}`")
    add(f"- machine: {os.cpu_count()} cores ({platform.machine()}, Python "
        f"{platform.python_version()}, numpy {np.__version__}); wall time {elapsed:.0f} s "
        f"with {args.workers} workers")
    add(f"- code: git {_revision()}")
    place = (", gravity=..., latitude=... (the simulated place)" if args.latitude
             else "")
    add("- pipeline, as a user calls it, no guess: "
        "`api.fit(api.analyse(Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, "
        f"gyro=sim.gyro_raw), sensors=('accel', 'gyro'){place}))`, then the calibration's "
        "`sensors['gyro']`")
    add(f"- session: 31 random poses held {SESSION.hold_s:g} s (the first "
        f"{SESSION.hold_s + SESSION.rest_s:g} s), 30 motions of {SESSION.move_s:g} s at "
        f"{SESSION.rate_hz:g} Hz (smallest tilt plus a yaw uniform in ±{SESSION.move_yaw_deg:g}°, "
        f"a {SESSION.translation_m_s2:g} m/s² push of the hand), hand tremor "
        f"{SESSION.hand_tremor_m_s2:g} m/s² in the holds, accel noise "
        f"{SESSION.accel_noise:g} m/s², default accel errors; Earth rate on at "
        f"{SESSION.latitude_deg:g}° latitude")
    add(f"- gyro truth, drawn per run: scale 1 + N(0, {SCALE_SPREAD:g}) per axis, six "
        f"misalignment terms uniform in ±{MISALIGNMENT_DEG:g}°, bias uniform in "
        f"±{math.degrees(BIAS_RAD_S):g} °/s; white noise {SESSION.gyro_noise_rad_s:.3g} rad/s "
        f"({math.degrees(SESSION.gyro_noise_rad_s):.2g} °/s) per sample (twice the MPU-6050's "
        "0.05 °/s RMS at 100 Hz)")
    add(f"- run i uses `default_rng([seed, sum(map(ord, scenario)), i, 0])` for the truth and "
        f"`[..., 1]` for the recording. N = {args.runs} runs per scenario: the standard error "
        f"of a share near 68 % is ≈ {100 * math.sqrt(0.68 * 0.32 / args.runs):.1f} pp per "
        "parameter (less when pooled over the axes of one run, which are not independent)")
    add("- errors: scale D_ii(fit)/D_ii(true) − 1 in ppm; misalignment C_ij(fit) − C_ij(true) "
        "in degrees (C_ij = D_ij/D_ii); bias b(fit) − b(true), raw units → rad/s. |e| pooled "
        "over the axes (terms) and runs; z = e / reported 1σ")
    add("- bias noise floor: σ_noise / √(still samples in the used poses); the Earth rate "
        "in the still samples is measured by simulating the same recording without it")
    add("")
    add("Targets (issue 10): median scale error ≤ 200 ppm, misalignment ≤ 0.01°, bias at its "
        "noise floor, honest 1σ (≈ 68 % / 95 % inside 1σ / 2σ).")
    add("")
    for key, s in summaries.items():
        add(f"## {key}: {SCENARIOS[key][0]}")
        add("")
        failures = ", ".join(f"{k}: {v}" for k, v in s["failures"].items()) or "none"
        add(f"Runs: {s['n']}, calibrated {s['ok']}; failures: {failures}.")
        for message in s["messages"]:
            add(f"  - e.g. `{message[:300]}`")
        add("")
        if not s["ok"]:
            continue
        add(f"Per run: {s['poses']:.2f} poses and {s['motions']:.2f} motions used "
            f"(min {s['motions_min']}), {s['skipped']:.2f} skipped; per-motion rotation "
            f"residual RMS {s['residual_rms_deg']:.4f}° fitted, {s['loo_rms_deg']:.4f}° "
            f"leave-one-motion-out; motion window {s['window_s']:.2f} s for "
            f"{SESSION.move_s:g} s of true motion; not converged: {s['not_converged']}; "
            f"gyro unit reported: {', '.join(s['units'])}; mean fit time {s['seconds']:.2f} s.")
        add("")
        add("| group | median \\|e\\| | 95th pct \\|e\\| | RMS e | \\|e\\|<1σ (≈68 %) "
            "| \\|e\\|<2σ (≈95 %) | RMS of e/σ (≈1) |")
        add("|---|---|---|---|---|---|---|")
        for name, (_, _, _, unit) in GROUPS.items():
            g = s[name]
            add(f"| {name} ({unit}) | {_g(g['median'])} | {_g(g['p95'])} | {_g(g['rms'])} "
                f"| {_pct(g['cov1'])} | {_pct(g['cov2'])} | {g['z_rms']:.2f} |")
        for label, x in s["extra"].items():
            runs = "" if x["runs"] == s["ok"] else f" ({x['runs']} runs)"
            values = (f"{_g(x['median'])} | {_g(x['p95'])} | {_g(x['rms'])}" if "median" in x
                      else " | | ")
            add(f"| {label}{runs} | {values} | {_pct(x['cov1'])} | {_pct(x['cov2'])} "
                f"| {x['z_rms']:.2f} |")
        add("")
        add(f"Bias: reported 1σ median {_g(s['bias_sigma_median'])} rad/s "
            f"({_g(math.degrees(s['bias_sigma_median']) * 3600)} °/h); white-noise floor "
            f"{_g(s['bias_floor_median'])} rad/s; reported 1σ / floor {s['sigma_over_floor']:.3f}."
            f" Earth rate left in the bias: median |·| {_g(s['earth_median'])} rad/s per axis, "
            f"{s['earth_over_sigma']:.2f} × the reported 1σ.")
        add("")
        add("| parameter | median \\|e\\| | 95th pct \\|e\\| | \\|e\\|<1σ | \\|e\\|<2σ "
            "| RMS of e/σ |")
        add("|---|---|---|---|---|---|")
        for name, (_, _, terms, unit) in GROUPS.items():
            for term, p in zip(terms, s[name]["per"], strict=True):
                add(f"| {name} {term} ({unit}) | {_g(p['median'])} | {_g(p['p95'])} "
                    f"| {_pct(p['cov1'])} | {_pct(p['cov2'])} | {p['z_rms']:.2f} |")
        add("")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--latitude", action="store_true",
                        help="give the simulated latitude (and gravity): the vertical Earth rate "
                        "is removed from the bias")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--scenarios", default=",".join(SCENARIOS),
                        help=f"comma-separated, of {', '.join(SCENARIOS)}")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results"
                        / "gyro_monte_carlo.md")
    args = parser.parse_args(argv)
    chosen = [name.strip() for name in args.scenarios.split(",") if name.strip()]
    unknown = [name for name in chosen if name not in SCENARIOS]
    if unknown or args.runs < 1 or args.workers < 1:
        parser.error(f"give --runs ≥ 1, --workers ≥ 1 and scenarios of {', '.join(SCENARIOS)}"
                     f" (unknown: {', '.join(unknown) or 'none'})")
    jobs = [(name, i, args.seed, args.latitude) for name in chosen for i in range(args.runs)]
    start = time.perf_counter()
    if args.workers == 1:
        results = [_job(job) for job in jobs]
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            results = list(pool.map(_job, jobs, chunksize=4))
    elapsed = time.perf_counter() - start
    summaries = {name: summarise([r for r in results if r["scenario"] == name])
                 for name in chosen}
    text = render(summaries, args, elapsed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    sys.stdout.write(text)
    for r in results:
        if not r["ok"] and "traceback" in r:
            sys.stderr.write(f"{r['scenario']} run {r['index']}: {r['traceback']}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
