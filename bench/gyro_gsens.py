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
  today's fit against the fit that keeps G when chosen;
* G's errors against two Cramér–Rao bounds: of the holds alone (:func:`holds_bound`) and of
  the joint fit's holds and motions together (:func:`joint_bound`).

The matrix's 1σ against the holds' Birge ratio (issue 19's "bias and matrix 1σ scaled"): on
tests/test_gyro_scatter.py's sessions, a bias that wanders between holds and two clean gyros
(without and with an Earth rate that is not removed), the share of the scale and
misalignment errors inside the matrix's 1σ, unscaled and scaled by the Birge ratio.

The real recordings with a gyro (bench/gyro_real.py's LOGS, read from ../shared/data):
the choice on the whole session through the pipeline, then the same judge, fitted on the
first half of the holds and motions and scored on the second half's motions.

Usage: python3 bench/gyro_gsens.py [--runs N] [--seed S] [--coverage-seeds N] [--out PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _common import git_commit, shared_data  # noqa: E402
from gyro_monte_carlo import _misalignment  # noqa: E402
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
from tests.test_gyro_scatter import WANDER_RAD_S, session  # noqa: E402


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


def joint_bound(sim, motions: list[gyro.Motion], holds: gsens.HoldMeans,
                still: list[np.ndarray]) -> np.ndarray:
    """Cramér–Rao 1σ (3, 3) of G from the holds and the motions together, at the truth.

    Fisher information ``Jᵀ Σ⁻¹ J`` of the joint fit's residuals (:mod:`fieldcal.gyro.gsens`:
    each motion's residual rotation vector, each hold's mean) over M, b and G, J at the true
    M, b and G (the ups are the true accelerometer calibration's, so the frame is the true
    platform frame). Σ from white noise only:

    * a motion's residual: the gyro noise integrated by the trapezoid, ``σ_ω² dt² (N − 1.5)``
      per axis, across the measured 'up' (its component along it is zero); and each pose's
      'up' error, ``σ_a / (|f| √n)`` in each of the two directions across it, which the two
      motions that share the pose see with opposite signs (correlated; its effect on the
      residuals by finite differences);
    * a hold's mean: ``σ_ω² D Dᵀ / n`` in raw units (D the true raw units per rad/s).

    Left out: the holds' horizontal Earth rate (a systematic per hold, not noise), the
    accelerometer noise in the holds' f (1e-3 of the hold noise through H) and the 0.1 s the
    motions' windows overlap the holds.
    """
    config = sim.config
    d = np.array(sim.truth()["gyro"]["model"]["matrix"])
    m, b = np.linalg.inv(d), np.array(sim.truth()["gyro"]["model"]["bias"])
    g = np.reshape(config.gyro_g_sensitivity, (3, 3)) if config.gyro_g_sensitivity else (
        np.zeros((3, 3)))
    unit_b = gsens._RATE_UNIT_RAD_S * float(np.mean(np.abs(np.diag(d))))
    problem = gsens._Problem(
        samples=gsens._padded(motions, force=True), hold_raw=holds.gyro_raw,
        hold_force=holds.force_m_s2, hold_earth=holds.earth_rad_s,
        model="full", g_terms="full", unit_b=unit_b, sigma_motion=1.0, sigma_hold=1.0)
    x = (m, b, g)
    res = gsens._whitened(problem, x)
    jac = gsens._jacobian(problem, x, res)
    k, p = len(motions), len(holds.gyro_raw)
    # Across the measured 'up' after each motion: two directions (the third row is zero).
    across = [np.linalg.svd(np.eye(3) - np.outer(u, u))[0][:, :2].T
              for u in (mo.up_after / np.linalg.norm(mo.up_after) for mo in motions)]
    t = np.zeros((2 * k, 3 * k))
    for i, a in enumerate(across):
        t[2 * i:2 * i + 2, 3 * i:3 * i + 3] = a
    dt = 1.0 / config.rate_hz
    steps = np.array([len(mo.t_s) - 1.5 for mo in motions])
    sigma_phi2 = config.gyro_noise_rad_s**2 * dt**2 * steps
    cov = np.diag(np.repeat(sigma_phi2, 2))
    # Each pose's 'up' error moves the residuals of the motion before and after it.
    ups = [motions[0].up_before] + [mo.up_after for mo in motions]
    base = gsens._raw_residuals(problem, x)[0].ravel()
    delta = 1e-6
    for q, up in enumerate(ups):
        unit = up / np.linalg.norm(up)
        sigma_e = config.accel_noise / (np.linalg.norm(up) * np.sqrt(len(still[q])))
        for e in np.linalg.svd(np.eye(3) - np.outer(unit, unit))[0][:, :2].T:
            moved = unit + delta * e
            shifted = [dataclasses.replace(
                mo, up_before=moved if i == q else mo.up_before,
                up_after=moved if i + 1 == q else mo.up_after) for i, mo in enumerate(motions)]
            column = t @ (gsens._raw_residuals(dataclasses.replace(
                problem, samples=gsens._padded(shifted, force=True)), x)[0].ravel()
                          - base) / delta
            cov += sigma_e**2 * np.outer(column, column)
    motion_j = t @ jac[:3 * k]
    information = motion_j.T @ np.linalg.solve(cov, motion_j)
    hold_cov = config.gyro_noise_rad_s**2 * d @ d.T
    for q in range(p):
        rows = jac[3 * k + 3 * q:3 * k + 3 * q + 3]
        information += len(still[q]) * rows.T @ np.linalg.solve(hold_cov, rows)
    n = gsens.MODEL_TERMS["full"] + 3
    unit_g = gsens._RATE_UNIT_RAD_S / gsens.STANDARD_GRAVITY
    return unit_g * np.sqrt(np.diag(np.linalg.inv(information))[n:]).reshape(3, 3)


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
                joint=joint_bound(sim, motions, holds, still_samples).ravel(),
                chosen=choice.chosen, half_chosen=half_choice.chosen,
                today=rms(plain), new=rms(new))


def coverage_run(seed: int, wander_rad_s: float, earth_rate: bool) -> dict:
    """The matrix's errors against its 1σ, unscaled and scaled by the holds' Birge ratio.

    A session of tests/test_gyro_scatter.py (3 s holds, no G tried, no latitude): the scale
    errors against the true D_ii, the misalignment errors against the truth in the fitted
    accelerometer frame (bench/gyro_monte_carlo.py: D·Rᵀ, R the rotation of the fitted
    accelerometer against the true one).
    """
    run, sim, accel = session(seed, wander_rad_s, earth_rate=earth_rate)
    fit, scatter = run.fit, run.hold_scatter
    assert fit is not None and scatter is not None and accel.calibration is not None
    d = np.array(sim.truth()["gyro"]["model"]["matrix"])
    turn = accel.calibration.model.correction @ np.linalg.inv(
        np.array(sim.truth()["accel"]["correction"]["matrix"]))
    u, _, vt = np.linalg.svd(turn)
    error = np.concatenate([fit.scale - np.diag(d),
                            fit.misalignment - _misalignment(d @ (u @ vt).T)])
    sigma = np.concatenate([fit.scale_sigma, fit.misalignment_sigma])
    birge = scatter.birge_ratio
    return dict(z=error / sigma, birge=birge, inflated=scatter.inflated,
                rule=birge if scatter.inflated else 1.0)


def coverage_table(name: str, rows: list[dict]) -> list[str]:
    z = np.array([r["z"] for r in rows])
    birge = np.array([r["birge"] for r in rows])
    rule = np.array([r["rule"] for r in rows])[:, None]
    always = np.maximum(birge, 1.0)[:, None]

    def inside(scale: np.ndarray | float) -> str:
        shown = np.abs(z) / scale
        return (f"{np.mean(shown[:, :3] < 1):.0%} / {np.mean(shown[:, 3:] < 1):.0%} "
                f"(mean z² {np.mean(shown**2):.2f})")

    return [f"| {name} | {len(rows)} | {np.min(birge):.2f}–{np.max(birge):.2f} | "
            f"{np.mean([r['inflated'] for r in rows]):.0%} | {inside(1.0)} | {inside(rule)} | "
            f"{inside(always)} |"]


def table(name: str, rows: list[dict]) -> list[str]:
    z = np.concatenate([r["z"] for r in rows])
    today = np.array([r["today"] for r in rows])
    new = np.array([r["new"] for r in rows])
    bound = np.mean([r["bound"] for r in rows], axis=0)
    joint = np.mean([r["joint"] for r in rows], axis=0)
    rmse = np.sqrt(np.mean([r["error"] ** 2 for r in rows], axis=0))
    sigma = np.mean([r["sigma"] for r in rows], axis=0)
    return [f"| {name} | {len(rows)} | {np.mean(z**2):.2f} | {np.mean(np.abs(z) < 1):.0%} | "
            f"{np.mean([r['chosen'] for r in rows]):.0%} | "
            f"{np.mean([r['half_chosen'] for r in rows]):.0%} | {np.median(today):.4f}° | "
            f"{np.median(new):.4f}° | {np.mean(new < today):.0%} | "
            f"{np.max(new / today):.3f} | {np.median(rmse / bound):.2f} | "
            f"{np.median(sigma / bound):.2f} | {np.median(rmse / joint):.2f} | "
            f"{np.median(sigma / joint):.2f} | {np.median(joint / bound):.2f} |"]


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
    parser.add_argument("--coverage-seeds", type=int, default=20,
                        help="sessions per gyro of the matrix-1σ coverage (seeds 0, 1, ...)")
    parser.add_argument("--real-only", action="store_true", help="skip the simulations")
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
             "of each G entry from the holds alone with white noise only and M known. CRB "
             "(holds + motions): the bound of the joint fit, M, b and G together, from the "
             "holds and the motions (joint_bound: the gyro noise integrated over each motion "
             "and each pose's 'up' noise, shared by the two motions beside it); neither "
             "includes the holds' horizontal Earth rate, which adds scatter. Each ratio: the "
             "median over the nine entries of the RMSE over runs, or of the mean reported 1σ, "
             "over the bound.", "",
             "| gyro | runs | mean z² | |z| < 1 | G chosen (all) | G chosen (half) | "
             "held-out today (median) | held-out new (median) | new better | worst new/today | "
             "RMSE / CRB (holds) | 1σ / CRB (holds) | RMSE / CRB (holds + motions) | "
             "1σ / CRB (holds + motions) | CRB (holds + motions) / CRB (holds) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, g in () if args.real_only else (("g-sensitive", G_TRUE),
                                               ("no g-sensitivity", None)):
        rows = [one(args.seed + i, g) for i in range(args.runs)]
        lines += table(name, rows)
        print(lines[-1], flush=True)
    lines += ["", "## The matrix's 1σ and the holds' Birge ratio", "",
              f"{args.coverage_seeds} sessions per gyro (tests/test_gyro_scatter.py's: 31 poses "
              "held 3 s, no G tried, no latitude), seeds 0 to "
              f"{args.coverage_seeds - 1}: the share of the scale errors / misalignment errors "
              "(fitted frame) inside the matrix's reported 1σ (68 % when honest), as reported "
              "(unscaled), scaled by the holds' Birge ratio where χ² fails its 99th percentile "
              "(the bias's rule), and scaled by it always (never down). A wandering bias steps "
              f"by N(0, {WANDER_RAD_S:g} rad/s) per hold.", "",
              "| gyro | sessions | Birge ratio | χ² fails | unscaled | scaled where χ² fails | "
              "scaled always |", "|---|---|---|---|---|---|---|"]
    scenarios = () if args.real_only else (
        ("bias wandering between holds", WANDER_RAD_S, False),
        ("clean, no Earth rate", 0.0, False),
        ("clean, Earth rate at 45° (not removed)", 0.0, True))
    for name, wander, earth in scenarios:
        rows = [coverage_run(seed, wander, earth) for seed in range(args.coverage_seeds)]
        lines += coverage_table(name, rows)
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
