#!/usr/bin/env python3
"""Fair judges of the qmc5883l noisy recording: fieldcal against its authors' method.

The in-sample norm spread rewards a least-squares fit for absorbing the noise (its ellipsoid
grows by the noise, its matrix shrinks), so it cannot judge a bias-corrected fit. Four judges
that do not reward that, each measured here:

(a) cross-recording: the soft-iron matrix fitted on the noisy recording, carried to the
    filtered recording of the same module (same repository, same sketch, same units; the hard
    iron differs between the two recordings, see the table, so each method's offset is
    re-fitted there with its matrix held);
(b) held-out contiguous blocks (5 folds), fieldcal refitted without each block, the authors'
    parameters as shipped (fitted on every block: this favours them);
(c) the 60 s "rest" at the start: its 1 s block means (noise averaged out) calibrated; the
    device turned slowly during it, which leaves |B| unchanged, so each calibration should read
    the norm it claims (1) there;
(d) simulation matched to the recording: truth = fieldcal's fit, then the authors' parameters;
    the recording's own calibrated directions in time order, its white noise (58.5 raw, as
    the rest's sample-to-sample differences give: 57-61 per axis), N = 19743; parameter
    error and the norm spread of the noise-free samples calibrated (the calibration's own
    error) for each method.

The authors' kind of method is Dorveaux et al. (2009), reimplemented from the paper: repeat
"project the calibrated points on the unit sphere, solve the affine least squares map onto
the projections", a full 3×3 matrix and an offset.

Usage: python3 bench/mag_qmc.py [--data ../shared/data] [--runs 20]; prints Markdown lines,
which bench/mag_real.py appends to bench/results/mag_real.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _common import shared_data

from fieldcal import mag

ALS, LG = "adjusted-least-squares", "li-griffiths"
ALS_NAME = "fieldcal default (ALS)"


def dorveaux(raw: np.ndarray, iterations: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Full matrix A and offset B with calibrated = A·raw + B (Dorveaux et al. 2009)."""
    centre = raw.mean(axis=0)
    scale = 1.0 / np.sqrt(np.mean(np.sum((raw - centre) ** 2, axis=1)))
    a, b = scale * np.eye(3), -scale * centre
    design = np.column_stack([raw, np.ones(len(raw))])
    for _ in range(iterations):
        y = raw @ a.T + b
        target = y / np.linalg.norm(y, axis=1, keepdims=True)
        theta = np.linalg.lstsq(design, target, rcond=None)[0]
        a_new, b_new = theta[:3].T, theta[3]
        done = np.max(np.abs(a_new - a)) < 1e-12 * np.max(np.abs(a))
        a, b = a_new, b_new
        if done:
            break
    return a, b


def spread(cal: np.ndarray) -> float:
    n = np.linalg.norm(cal, axis=1)
    return float(np.std(n) / np.mean(n))


def refit_offset(raw: np.ndarray, a: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Offset b minimising Σ(‖A(raw − b)‖ − c)² with A held and c free (Gauss-Newton)."""
    b = start.astype(float).copy()
    for _ in range(30):
        v = (raw - b) @ a.T
        n = np.linalg.norm(v, axis=1)
        jac = np.column_stack([-(v / n[:, None]) @ a, -np.ones(len(raw))])
        step = np.linalg.lstsq(jac, -(n - n.mean()), rcond=None)[0]
        b += step[:3]
        if np.max(np.abs(step[:3])) < 1e-9:
            break
    return b


def methods(raw: np.ndarray, noise: float | None = None
            ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each method's (matrix A, offset b) with calibrated = A·(raw − b)."""
    out = {}
    for name, method in (("fieldcal default (ALS)", ALS), ("fieldcal li-griffiths", LG)):
        fit = mag.fit(raw, method=method, noise=noise)
        out[name] = (fit.matrix, fit.offset)
    a, b = dorveaux(raw)
    out["Dorveaux (the authors' kind)"] = (a, -np.linalg.solve(a, b))
    return out


def load(data: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    folder = data / "qmc5883l_mag"
    noisy = np.loadtxt(folder / "noisy_raw_data.csv", delimiter=",", skiprows=3)
    filtered = np.loadtxt(folder / "filtered_raw_data.csv", delimiter=",", skiprows=3)
    ref = np.loadtxt(folder / "reference" / "paramters_mag.csv")
    return noisy, filtered, ref[:9].reshape(3, 3), ref[9:]


def judges(data: Path, runs: int = 20, seed: int = 0) -> list[str]:
    noisy, filtered, ref_a, ref_b = load(data)
    rest, tumble, target = noisy[:3000], noisy[3000:], filtered[3000:]
    fits = methods(tumble)
    fits["the authors' parameters (shipped)"] = (ref_a, -np.linalg.solve(ref_a, ref_b))
    own, noisy_fit = mag.fit(target), mag.fit(tumble)
    shift = np.abs(noisy_fit.offset - own.offset)
    radius = float(np.exp(-np.mean(np.log(np.linalg.eigvalsh(own.matrix)))))
    sigma = float(np.max(np.hypot(noisy_fit.offset_sigma, own.offset_sigma)))
    lines = ["## qmc5883l noisy: judges that do not reward shrinkage (bench/mag_qmc.py)", "",
             "In-sample spread on the noisy samples, then (a) the matrix carried to the filtered "
             "recording (offset re-fitted there with the matrix held; the offsets fitted on "
             f"each recording differ by {', '.join(f'{x:.0f}' for x in shift)} raw units on "
             f"x, y, z, up to {100 * shift.max() / radius:.1f} % of the radius, where the 1σ of "
             f"their difference is ≤ {sigma:.1f}: the hard iron moved between recordings; the "
             "filtered recording's "
             f"own fit reaches {own.norm_spread:.5f}, the floor), (b) held-out blocks, (c) the "
             "rest's calibrated norm (1 s block means; each calibration claims 1). Lower spread "
             "is better; for (c) nearer 1 is better.", "",
             "| method | in-sample spread | (a) spread on filtered, offset re-fitted | "
             "(a) with the noisy offset kept | (b) held-out spread, 5 blocks | "
             "(c) rest norm, mean ± std of 60 block means |", "|---|---|---|---|---|---|"]
    blocks = rest.reshape(60, 50, 3).mean(axis=1)
    folds = np.array_split(np.arange(len(tumble)), 5)
    measured: dict[str, tuple[float, float, float, float]] = {}
    for name, (a, b) in fits.items():
        inside = spread((tumble - b) @ a.T)
        carried = spread((target - refit_offset(target, a, own.offset)) @ a.T)
        kept = spread((target - b) @ a.T)
        held = []
        for fold in folds:
            if name.startswith("the authors"):
                fa, fb = a, b
            else:
                train = np.delete(tumble, fold, axis=0)
                fa, fb = methods(train)[name]
            held.append(np.linalg.norm((tumble[fold] - fb) @ fa.T, axis=1))
        pooled = np.concatenate(held)
        rest_norm = np.linalg.norm((blocks - b) @ a.T, axis=1)
        measured[name] = (inside, carried, float(np.std(pooled) / np.mean(pooled)),
                          float(rest_norm.mean()))
        lines.append(f"| {name} | {inside:.5f} | {carried:.5f} | {kept:.5f} | "
                     f"{np.std(pooled) / np.mean(pooled):.5f} | "
                     f"{rest_norm.mean():.4f} ± {rest_norm.std():.4f} |")
        print(lines[-1], flush=True)
    ours, theirs = measured["fieldcal default (ALS)"], measured["the authors' parameters (shipped)"]
    lines += ["", "Verdict against the authors' shipped parameters, judge by judge: in-sample "
              f"{_verdict(ours[0], theirs[0])}; (a) {_verdict(ours[1], theirs[1])}; (b) "
              f"{_verdict(ours[2], theirs[2])} (their parameters were fitted on the held-out "
              "blocks too, and held-out noisy samples still reward shrinkage: not a fair judge "
              f"of a bias correction either); (c) |1 − norm| {abs(1 - ours[3]):.4f} against "
              f"{abs(1 - theirs[3]):.4f}, "
              f"{'fieldcal nearer' if abs(1 - ours[3]) < abs(1 - theirs[3]) else 'theirs nearer'}"
              " (one small patch of directions only).", "",
              "Against the other tools the issue quotes, by the only measure quoted for them "
              f"(in-sample spread): fieldcal's default {ours[0]:.5f} is below a plain ellipsoid "
              "fit (0.0635 quoted; the plain LS and Magneto columns above measure it here) and "
              "the `magcal` package (0.18 quoted); `method='li-griffiths'` "
              f"{measured['fieldcal li-griffiths'][0]:.6f} ties the authors' {theirs[0]:.6f} "
              "(both at the least-squares floor).", ""]
    lines += simulation(tumble, noisy_fit.matrix, noisy_fit.offset, noisy_fit.noise,
                        "fieldcal's fit of the noisy recording", runs, seed)
    lines += simulation(tumble, _symmetric(ref_a), -np.linalg.solve(ref_a, ref_b),
                        noisy_fit.noise, "the authors' shipped parameters (their symmetric "
                        "factor)", max(runs // 2, 1), seed + 1)
    return lines


def _verdict(ours: float, theirs: float) -> str:
    word = "fieldcal lower" if ours < theirs else "theirs lower"
    return f"{ours:.5f} against {theirs:.5f} ({100 * (ours / theirs - 1):+.2f} %, {word})"


def simulation(tumble: np.ndarray, matrix: np.ndarray, offset: np.ndarray, sigma: float,
               label: str, runs: int, seed: int) -> list[str]:
    """(d): a truth (symmetric matrix, offset), the recording's directions and its noise."""
    directions = (tumble - offset) @ matrix.T
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    clean = directions @ np.linalg.inv(matrix).T + offset
    rng = np.random.default_rng(seed)
    errors: dict[str, list[tuple[float, float, float, float, float]]] = {}
    for _ in range(runs):
        raw = clean + sigma * rng.standard_normal(clean.shape)
        found = methods(raw)
        found["the truth itself"] = (matrix, offset)
        for name, (a, b) in found.items():
            # Compare the symmetric part (a rotation is not observable from norms alone).
            s = _symmetric(a)
            errors.setdefault(name, []).append((
                float(np.linalg.norm(b - offset)),
                float(np.linalg.norm(s - matrix) / np.linalg.norm(matrix)),
                spread((clean - b) @ a.T),
                float(np.mean(np.linalg.norm((clean - b) @ a.T, axis=1)) - 1),
                spread((raw - b) @ a.T)))
    lines = [f"### (d) Simulation matched to the recording, truth: {label}", "",
             f"Truth: {label} (offset "
             f"{', '.join(f'{x:.0f}' for x in offset)} raw; matrix eigenvalues "
             f"{', '.join(f'{x:.3e}' for x in np.linalg.eigvalsh(matrix))} per raw unit); "
             f"the recording's {len(tumble)} calibrated directions in time order; white noise "
             f"{sigma:.1f} raw per axis (noise/field "
             f"{sigma * np.exp(np.mean(np.log(np.linalg.eigvalsh(matrix)))):.3f}); "
             f"{runs} runs. Mean over runs (± std); the true-norm spread is the norm spread of "
             "the noise-free samples calibrated: the calibration's own error, what a user's "
             "heading sees.", "",
             "| method | offset error (raw) | matrix error (relative, symmetric part) | "
             "true-norm spread | true-norm mean − 1 | in-sample spread (noisy) |",
             "|---|---|---|---|---|---|"]
    for name, rows in errors.items():
        arr = np.array(rows)
        mean, std = arr.mean(axis=0), arr.std(axis=0)
        lines.append(f"| {name} | {mean[0]:.2f} ± {std[0]:.2f} | {mean[1]:.5f} ± {std[1]:.5f} "
                     f"| {mean[2]:.5f} ± {std[2]:.5f} | {mean[3]:+.5f} ± {std[3]:.5f} "
                     f"| {mean[4]:.5f} |")
        print(lines[-1], flush=True)
    mean = {name: np.mean(np.array(rows), axis=0) for name, rows in errors.items()}
    truth, lg = mean["the truth itself"], mean["fieldcal li-griffiths"]
    lines += ["", f"The true parameters themselves score {truth[4]:.5f} in-sample; the "
              f"norm-residual least squares (li-griffiths, Dorveaux) {lg[4]:.5f}, lower, by "
              f"shrinking the field (true-norm mean {lg[3]:+.4f}) at "
              f"{lg[2] / mean[ALS_NAME][2]:.1f}× the calibration error of the bias-corrected "
              "fit. An in-sample spread below the truth's is reached only by such shrinkage: "
              "no accurate estimator can beat the least-squares floor in-sample, and fieldcal "
              "does not try to."]
    return lines + [""]


def _symmetric(a: np.ndarray) -> np.ndarray:
    """The symmetric positive factor S of A = R·S (polar decomposition)."""
    e, v = np.linalg.eigh(a.T @ a)
    return (v * np.sqrt(e)) @ v.T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="the real recordings (default: the team's shared/data)")
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    data = shared_data(args.data)
    print("\n".join(judges(data, args.runs)))


if __name__ == "__main__":
    main()
