#!/usr/bin/env python3
"""Monte Carlo of the g-sensitive gyro (issue 19, "Must show"), on simulated hand-held sessions.

Each run simulates 31 poses joined by 30 motions (tests/test_gyro.py's HAND session: 1 %
scale errors, misalignment up to 0.8°, Earth rate on at 45°, its vertical part given), with a
g-sensitive gyro (``SimConfig.gyro_g_sensitivity`` = G_TRUE: up to 0.06 °/s per g) or without
one, and measures:

* G: each entry's error over its reported 1σ (z); the mean z² (1 when the 1σ are honest) and
  the share of |z| < 1 (68 % when honest) over every entry of every run;
* how often G is chosen (fieldcal.gyro.gsens.choose), with and without g-sensitivity;
* held out: fitted on the first half (15 motions, 16 holds), scored on the second half's
  motions (the angle between the predicted and the measured 'up' after each), RMS per motion,
  today's fit against the fit that keeps G when chosen.

The real recordings with a gyro (bench/gyro_real.py's LOGS, read from ../shared/data):
the choice on the whole session through the pipeline, then the same judge, fitted on the
first half of the holds and motions and scored on the second half's motions.

Usage: python3 bench/gyro_gsens.py [--runs N] [--seed S] [--out PATH]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _common import git_commit, shared_data  # noqa: E402
from gyro_real import LOGS  # noqa: E402

from fieldcal import (  # noqa: E402
    gyro,  # noqa: E402
    pipeline,
    static,
)
from fieldcal.errors import FieldcalError  # noqa: E402
from fieldcal.gyro import gsens  # noqa: E402
from fieldcal.io import formats  # noqa: E402
from fieldcal.simulate import SimConfig, simulate  # noqa: E402
from tests.test_gyro import HAND, motions_of  # noqa: E402
from tests.test_gyro_gsens import G_TRUE, g_config, observations  # noqa: E402


def halves(motions, holds):
    k = len(motions) // 2
    first = gsens.HoldMeans(gyro_raw=holds.gyro_raw[:k + 1], force_m_s2=holds.force_m_s2[:k + 1],
                            earth_rad_s=holds.earth_rad_s[:k + 1])
    return motions[:k], first, motions[k:]


def holds_bound(sim, still: list[np.ndarray], forces: np.ndarray) -> np.ndarray:
    """Cramér–Rao 1σ (3, 3) of G from the holds alone, white noise only, M known.

    Hold p's mean on axis i is ``b_i + H_i·f_p`` with variance σ²/n_p, so ``H``'s rows share
    ``C = σ²·((Σ n_p x xᵀ)⁻¹)[1:, 1:]``, ``x = [1, f_p]``; ``G = M·H`` gives
    ``var(G_ij) = (M Mᵀ)_ii · C_jj``.
    """
    x = np.column_stack([np.ones(len(forces)), forces])
    n = np.array([len(h) for h in still], dtype=float)
    noise = sim.config.gyro_noise_rad_s * sim.config.gyro_raw_per_rad_s
    c = noise**2 * np.linalg.inv((x * n[:, None]).T @ x)[1:, 1:]
    m = np.linalg.inv(sim.config.gyro_raw_per_rad_s * sim.config.gyro_matrix)
    return np.sqrt(np.outer(np.diag(m @ m.T), np.diag(c)))


def one(seed: int, g: np.ndarray | None) -> dict:
    sim = simulate(SimConfig(**HAND, **g_config(g)), np.random.default_rng(seed))
    motions, holds, today = observations(sim)
    _, still_samples = motions_of(sim)
    choice = gsens.select_g_sensitivity(motions, holds, today)
    z = ((choice.with_g.matrix - (0 if g is None else g)) / choice.with_g.sigma).ravel()
    fit_m, fit_h, score = halves(motions, holds)
    still = gyro.fit(fit_m, gyro.still_bias(still_samples[:len(fit_h.gyro_raw)]).bias)
    half_choice = gsens.select_g_sensitivity(fit_m, fit_h, still)
    plain = gyro.rotation_residual_deg(score, still.offset, still.correction)
    kept = half_choice.with_g if half_choice.chosen else None
    new = plain if kept is None else gsens.g_sensitive_residual_deg(
        score, kept.fit.correction, kept.fit.offset, kept.matrix)
    error = (choice.with_g.matrix - (0 if g is None else g)).ravel()
    return dict(z=z, error=error, sigma=choice.with_g.sigma.ravel(),
                bound=holds_bound(sim, still_samples, holds.force_m_s2).ravel(),
                chosen=choice.chosen, half_chosen=half_choice.chosen,
                today=rms(plain), new=rms(new))


def table(name: str, rows: list[dict]) -> list[str]:
    z = np.concatenate([r["z"] for r in rows])
    today = np.array([r["today"] for r in rows])
    new = np.array([r["new"] for r in rows])
    bound = np.mean([r["bound"] for r in rows], axis=0)
    rmse = np.sqrt(np.mean([r["error"] ** 2 for r in rows], axis=0))
    sigma = np.mean([r["sigma"] for r in rows], axis=0)
    return [f"| {name} | {len(rows)} | {np.mean(z**2):.2f} | {np.mean(np.abs(z) < 1):.0%} | "
            f"{np.mean([r['chosen'] for r in rows]):.0%} | "
            f"{np.mean([r['half_chosen'] for r in rows]):.0%} | {np.median(today):.4f}° | "
            f"{np.median(new):.4f}° | {np.mean(new < today):.0%} | "
            f"{np.max(new / today):.3f} | {np.median(rmse / bound):.2f} | "
            f"{np.median(sigma / bound):.2f} |"]


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def real(name: str, path: Path, read: dict, options: dict) -> list[str]:
    """The whole session's choice, then fitted on the first half, scored on the second."""
    settings = static.DetectorSettings(**{k: options[k] for k in ("min_pose_s", "window_s")
                                          if k in options})
    try:
        recording = formats.read(path, **read)
        run = pipeline.fit_accel(pipeline.analyse(recording, gravity=9.80665,
                                                  kind=options["kind"], settings=settings),
                                 force=options.get("force", False))
        whole = pipeline.analyse_gyro(recording, run)
        fitted = pipeline.fit_gyro(whole, force=options.get("force", False))
    except FieldcalError as err:
        return [f"| {name} | refused: {err} | | | |"]
    choice = fitted.g_sensitivity
    said = "not tried (too few holds)" if choice is None else choice.reason
    k = len(whole.motions) // 2
    first = whole._replace(motions=whole.motions[:k], holds=whole.holds[:k + 1],
                           ups=whole.ups[:k + 1], forces=whole.forces[:k + 1],
                           hold_samples=whole.hold_samples[:k + 1])
    # The bias from the first half's holds only: nothing of the second half in the fit.
    first = first._replace(bias=gyro.still_bias([h for h in first.holds if len(h)]))
    score = whole.motions[k:]
    try:
        plain = pipeline.fit_gyro(first, force=True, g_sensitivity=False).fit
        half = pipeline.fit_gyro(first, force=True)
    except FieldcalError as err:
        return [f"| {name} | {said} | half refused: {err} | | |"]
    assert plain is not None and half.fit is not None
    today = rms(gyro.rotation_residual_deg(score, plain.offset, plain.correction))
    g = half.g_sensitivity
    with_g = "not tried"
    if g is not None:
        kept = g.with_g
        new = rms(gsens.g_sensitive_residual_deg(score, kept.fit.correction, kept.fit.offset,
                                                 kept.matrix))
        with_g = f"{new:.3f}° ({'chosen' if g.chosen else 'not chosen'})"
    return [f"| {name} | {said} | {len(whole.motions)} motions, {len(whole.holds)} holds | "
            f"{today:.3f}° | {with_g} |"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--real-only", action="store_true", help="skip the Monte Carlo")
    parser.add_argument("--out", default=str(HERE / "results" / "gyro_gsens.md"))
    args = parser.parse_args()
    lines = ["# The g-sensitive gyro on simulated hand-held sessions (bench/gyro_gsens.py)", "",
             f"Commit {git_commit()}, {args.runs} runs each, seeds from {args.seed}. G_TRUE "
             "(°/s per g): " + np.array2string(np.degrees(G_TRUE) * gsens.STANDARD_GRAVITY,
                                               precision=3).replace("\n", ""), "",
             "z: (fitted − true G entry) / its reported 1σ over all nine entries of every run "
             "(without g-sensitivity the truth is 0). Held out: fitted on the first 15 motions "
             "and 16 holds, RMS per motion over the last 15 motions; 'new' keeps G when the "
             "first half chooses it, else it is today's fit. CRB (holds): the Cramér–Rao 1σ "
             "of each G entry from the holds alone with white noise only and M known (the "
             "motions add information; the holds' horizontal Earth rate adds noise); the "
             "median over the nine entries of the RMSE over runs, and of the mean reported 1σ, "
             "over it.", "",
             "| gyro | runs | mean z² | |z| < 1 | G chosen (all) | G chosen (half) | "
             "held-out today (median) | held-out new (median) | new better | worst new/today | "
             "RMSE / CRB (holds) | 1σ / CRB (holds) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, g in () if args.real_only else (("g-sensitive", G_TRUE),
                                               ("no g-sensitivity", None)):
        rows = [one(args.seed + i, g) for i in range(args.runs)]
        lines += table(name, rows)
        print(lines[-1], flush=True)
    lines += ["", "## Real recordings", "",
              "| recording | G on the whole session | size | held-out second half, today | "
              "with G (whether the first half chose it) |", "|---|---|---|---|---|"]
    data = shared_data()
    for name, rel, read, options, _ in LOGS:
        if (data / rel).exists():
            lines += real(name, data / rel, read, options)
        else:
            lines.append(f"| {name} | not found under {data} | | | |")
        print(lines[-1], flush=True)
    Path(args.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
