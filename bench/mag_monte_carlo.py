#!/usr/bin/env python3
"""Monte-Carlo benchmark of the magnetometer core (fieldcal.mag) against known truth.

Each run draws a soft-iron matrix (axis ratio as the row says, random axes), a random sensor
rotation, a hard iron of 5× the field in a random direction and a gain of 10 counts/µT, then
simulates attitudes (uniform random) with the field (50 µT, dip 60°) and gravity in the body
frame: raw = A·m_body + h + noise, gravity measured with 0.002 rad of direction noise.
fieldcal.mag.fit gives (b, M), fieldcal.mag.align(gravity, M·(raw − b)) gives R; errors:

* hard iron |b − h| in µT; soft-iron error ‖R·M·A − I‖_F (the full matrix against truth) and the
  symmetric matrix error ‖M − M_true‖_F / ‖M_true‖_F, M_true = (A·Aᵀ)^(−1/2);
* alignment: rotation angle of polar(R·M·A); field direction: RMS angle between R·M·(y − b)
  and m_body over 500 fresh noise-free attitudes (platform frame);
* honesty: z = error / reported 1σ for b (3 axes), M (6 elements) and R (3 axes), share inside
  1σ and 2σ, pooled over axes and runs;
* ALS vs LG bias at σ/field = 5 %: mean relative scale error (mean singular value of M·A − 1).

Usage: python3 bench/mag_monte_carlo.py [--runs 200] [--seed S] [--out PATH]
"""

from __future__ import annotations

import argparse
import datetime
import platform
import time
from pathlib import Path

import numpy as np
from _common import git_commit

from fieldcal import mag
from fieldcal.errors import FieldcalError

FIELD_UT = 50.0
GAIN = 10.0  # counts per µT
DIP = np.radians(60.0)
HARD = 5.0  # × field


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) [w, x, y, z]."""
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)


def truth(rng: np.random.Generator, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    q = random_rotation(rng)
    soft = q @ np.diag([1.0, np.sqrt(ratio), ratio]) @ q.T
    soft /= np.cbrt(np.linalg.det(soft))
    a = GAIN * soft @ random_rotation(rng)  # raw counts per µT of body field
    h = rng.normal(size=3)
    return a, HARD * FIELD_UT * GAIN * h / np.linalg.norm(h)


def body(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    world_field = FIELD_UT * np.array([np.cos(DIP), 0.0, np.sin(DIP)])  # NED, field down
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    rots = quaternion_matrix(q)
    return rots.transpose(0, 2, 1) @ world_field, rots.transpose(0, 2, 1) @ np.array([0, 0, 1.0])


def log_so3(r: np.ndarray) -> np.ndarray:
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return axis * (0.5 / np.sinc(angle / np.pi)) if angle > 1e-12 else 0.5 * axis


def polar(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def sqrtm_inv(s: np.ndarray) -> np.ndarray:
    e, v = np.linalg.eigh(s)
    return (v / np.sqrt(e)) @ v.T


def one_run(rng: np.random.Generator, ratio: float, n: int, sigma_ut: float, method=None,
            noise=None):
    a, h = truth(rng, ratio)
    m_b, g_b = body(rng, n)
    raw = m_b @ a.T + h + GAIN * sigma_ut * rng.normal(size=(n, 3))
    grav = g_b + 0.002 * rng.normal(size=(n, 3))
    fit = mag.fit(raw, field=FIELD_UT, method=method, noise=noise)
    al = mag.align(grav, fit.apply(raw), fit.matrix)
    m_true = sqrtm_inv(a @ a.T)
    full = al.matrix @ a
    rot_err = log_so3(polar(full))
    fresh, _ = body(rng, 500)
    est = ((fresh @ a.T + h) - fit.offset) @ al.matrix.T
    cosang = np.sum(est * fresh, axis=1) / np.linalg.norm(est, axis=1) / FIELD_UT
    idx = [(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]
    m_err = np.array([fit.matrix[i, j] - m_true[i, j] for i, j in idx])
    m_sig = np.array([fit.matrix_sigma[i, j] for i, j in idx])
    return {
        "hard_ut": np.linalg.norm(fit.offset - h) / GAIN,
        "soft": np.linalg.norm(full - np.eye(3)),
        "sym": np.linalg.norm(fit.matrix - m_true) / np.linalg.norm(m_true),
        "align_deg": np.degrees(np.linalg.norm(rot_err)),
        "dir_deg": np.degrees(np.sqrt(np.mean(np.arccos(np.clip(cosang, -1, 1)) ** 2))),
        "zb": (fit.offset - h) / fit.offset_sigma,
        "zm": m_err / m_sig,
        "zr": np.degrees(rot_err) / al.rotation_sigma_deg,
        "scale": float(np.mean(np.linalg.svd(fit.matrix @ a, compute_uv=False)) - 1),
        "method": fit.method,
        "dip_scatter": al.dip_scatter_deg,
        "spread": fit.norm_spread,
        "cv": fit.norm_spread_cv,
    }


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def inside(z: list[np.ndarray]) -> str:
    if not z:
        return "–"
    a = np.abs(np.concatenate(z))
    return f"{100 * np.mean(a < 1):.0f} / {100 * np.mean(a < 2):.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20261214)
    parser.add_argument("--out",
                        default=str(Path(__file__).parent / "results" / "mag_monte_carlo.md"))
    args = parser.parse_args()
    rows = [  # name, ratio, N, σ per sample or pose mean (µT)
        ("tumbling, ratio 1.1, N = 2000, σ = 0.5 µT", 1.1, 2000, 0.5),
        ("tumbling, ratio 3, N = 2000, σ = 0.5 µT", 3.0, 2000, 0.5),
        ("static poses, ratio 1.1, N = 30, σ = 0.1 µT", 1.1, 30, 0.1),
        ("static poses, ratio 3, N = 30, σ = 0.1 µT", 3.0, 30, 0.1),
        ("static poses, ratio 1.1, N = 12, σ = 0.1 µT", 1.1, 12, 0.1),
        ("static poses, ratio 3, N = 12, σ = 0.1 µT", 3.0, 12, 0.1),
    ]
    started = time.time()
    lines = ["# Monte-Carlo benchmark of the magnetometer core", ""]
    commit = git_commit()
    lines += [
        f"- date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC",
        f"- command: `python3 bench/mag_monte_carlo.py --runs {args.runs} --seed {args.seed}`",
        f"- machine: {platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}; code: git {commit}",
        f"- truth per run: soft iron of the row's axis ratio (random axes, det 1), random sensor "
        f"rotation, hard iron {HARD:g}× field in a random direction, {GAIN:g} counts/µT; field "
        f"{FIELD_UT:g} µT, dip 60°; attitudes uniform; gravity direction noise 0.002 rad",
        "- `mag.fit(raw, field=50)` (robust on, method chosen automatically), then "
        "`mag.align(gravity, fit.apply(raw), fit.matrix)`",
        "- errors RMS over runs; honesty = share of |error| inside reported 1σ / 2σ (%), "
        "pooled over axes (b: 3, M: 6 elements, R: 3) and runs; ideal 68 / 95; "
        f"standard error of a share ≈ {100 * np.sqrt(0.68 * 0.32 / args.runs):.1f} pp per axis",
        "",
        "| scenario | runs ok | method | hard iron (µT) | symmetric M rel. error "
        "| full R·M·A − I (F) | alignment (°) | field direction (°) | b in 1σ/2σ "
        "| M in 1σ/2σ | R in 1σ/2σ |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, ratio, n, sigma in rows:
        results, failures = [], []
        for i in range(args.runs):
            rng = np.random.default_rng([args.seed, int(ratio * 10), n, i])
            try:
                results.append(one_run(rng, ratio, n, sigma))
            except FieldcalError as err:
                failures.append(str(err))
        methods = sorted({r["method"] for r in results})
        lines.append(
            f"| {name} | {len(results)}/{args.runs} | {', '.join(methods)} "
            f"| {rms([r['hard_ut'] for r in results]):.3g} "
            f"| {rms([r['sym'] for r in results]):.2e} "
            f"| {rms([r['soft'] for r in results]):.2e} "
            f"| {rms([r['align_deg'] for r in results]):.3g} "
            f"| {rms([r['dir_deg'] for r in results]):.3g} "
            f"| {inside([r['zb'] for r in results])} | {inside([r['zm'] for r in results])} "
            f"| {inside([r['zr'] for r in results])} |")
        if failures:
            lines.append(f"|  | refused: {failures[0][:120]} ({len(failures)}×) |||||||||")
        print(lines[-1], flush=True)
    lines += ["", "METHODS §5 (its own study, 200 runs, units µT): full attitudes N = 30: "
              "alignment 0.077°, field direction 0.11°, hard iron 0.06 µT; N = 12: 0.37°, "
              "0.62°, 0.50 µT. Its pose noise is not stated, so compare orders of magnitude.",
              "",
              "Runs refused at N = 12 are random pose sets whose cond(H) exceeds 20 (METHODS "
              "§6: random 12-pose sets have a median inflation of 3.9, with a long tail). "
              "With N = 12 the noise is estimated from a residual with 3 degrees of freedom, "
              "so |error|/σ follows Student's t with 3 dof (61 % / 86 % inside 1σ / 2σ), not "
              "the normal law: pass `noise=` (the within-pose noise / √samples) to get normal "
              "coverage there.", ""]

    lines += ["## ALS vs Li-Griffiths bias at σ/field = 5 %", "",
              "2000 samples, ratio 1.1, σ = 2.5 µT per axis; scale bias = mean over runs of the "
              "mean singular value of M·A minus 1 (0 when unbiased). METHODS §3: LG +3750 ppm, "
              "ALS −3 ppm.", "",
              "| method | runs | scale bias (ppm) | its standard error (ppm) "
              "| hard iron RMS (µT) |",
              "|---|---|---|---|---|"]
    for method, noise in (("li-griffiths", None), ("adjusted-least-squares", None),
                          ("adjusted-least-squares", GAIN * 2.5)):
        res = []
        for i in range(args.runs):
            rng = np.random.default_rng([args.seed, 99, i])
            res.append(one_run(rng, 1.1, 2000, 2.5, method=method, noise=noise))
        scale = np.array([r["scale"] for r in res]) * 1e6
        label = method + (", σ given" if noise else ", σ estimated")
        lines.append(f"| {label} | {len(res)} | {scale.mean():+.0f} | "
                     f"{scale.std() / np.sqrt(len(scale)):.0f} | "
                     f"{rms([r['hard_ut'] for r in res]):.3g} |")
        print(lines[-1], flush=True)
    lines += ["", "The sign is that of M (field per raw unit): LG's raw ellipsoid comes out too "
              "large, so M·A is below 1 (METHODS quotes the raw scale, above 1). With `method` "
              "left to choose, these runs all get the bias-corrected fit.",
              "", f"Wall time {time.time() - started:.0f} s.", ""]
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
