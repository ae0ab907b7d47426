#!/usr/bin/env python3
"""The magnetometer core on the team's real recordings, against Magneto's method and a plain fit.

Loads ../shared/data with plain numpy (the project's readers come later) and, on every point set,
compares the calibrated norm spread (std/mean of |calibrated|) of:

* fieldcal: `mag.fit(samples)` (robust on, method chosen automatically), fitted and
  cross-validated (5 contiguous blocks);
* Magneto 1.4's method, reimplemented here from its description: a plain Li-Griffiths k = 4
  fit on the raw samples, no outlier handling, normalised to the field (its matrix is the
  symmetric square root of the shape);
* a plain algebraic ellipsoid fit: the quadric's 10 coefficients as the smallest right singular
  vector of the design matrix (‖v‖ = 1, no constraint), on the same samples;
* where the data's authors ship their own result (qmc5883l), that result applied as given.

The spreads are all over every sample of the set, so that dropping samples cannot flatter
fieldcal; its spread over its kept samples is listed apart. Alignment (mag.align) on the sets
with gravity: furbrain's 9 devices (mag + grav shots) and ck_accmag (samples with |accel|
within 2 % of 1 g, raw accelerometer normalised).

Usage: python3 bench/mag_real.py [--data ../shared/data] [--out PATH]
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
from pathlib import Path

import mag_qmc
import numpy as np
from _common import git_commit, shared_data

from fieldcal import mag
from fieldcal.errors import FieldcalError


def magneto(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offset and symmetric matrix of a Li-Griffiths k = 4 fit, as Magneto 1.4 computes them."""
    x, y, z = samples.T
    d = np.column_stack([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y,
                         2 * x, 2 * y, 2 * z, np.ones_like(x)])
    s = d.T @ d
    s11, s12, s22 = s[:6, :6], s[:6, 6:], s[6:, 6:]
    reduced = s11 - s12 @ np.linalg.solve(s22, s12.T)
    c = np.zeros((6, 6))
    c[:3, :3] = 1.0  # k = 4: t = k/2 − 1 = 1
    np.fill_diagonal(c[:3, :3], -1.0)
    c[3:, 3:] = -4.0 * np.eye(3)
    lam, vec = np.linalg.eig(np.linalg.solve(c, reduced))
    v1 = np.real(vec[:, np.argmax(np.real(lam))])
    v2 = -np.linalg.solve(s22, s12.T @ v1)
    return _offset_matrix(v1, v2)


def plain(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Offset and symmetric matrix of the unconstrained algebraic fit (‖v‖ = 1)."""
    x, y, z = samples.T
    d = np.column_stack([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y,
                         2 * x, 2 * y, 2 * z, np.ones_like(x)])
    v = np.linalg.svd(d, full_matrices=False)[2][-1]
    return _offset_matrix(v[:6], v[6:])


def _offset_matrix(v1: np.ndarray, v2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c, f, g, h = v1
    q = np.array([[a, h, g], [h, b, f], [g, f, c]])
    centre = -np.linalg.solve(q, v2[:3])
    k = v2[:3] @ np.linalg.solve(q, v2[:3]) - v2[3]
    e, vec = np.linalg.eigh(q / k)
    if e[0] <= 0:
        raise ValueError("not an ellipsoid")
    return centre, (vec * np.sqrt(e)) @ vec.T


def spread(samples: np.ndarray, offset: np.ndarray, matrix: np.ndarray) -> float:
    n = np.linalg.norm((samples - offset) @ matrix.T, axis=1)
    return float(np.std(n) / np.mean(n))


def load(data: Path) -> tuple[dict[str, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]]:
    sets, pairs = {}, {}
    for name in ("noisy", "filtered"):
        raw = np.loadtxt(data / "qmc5883l_mag" / f"{name}_raw_data.csv", delimiter=",",
                         skiprows=3)
        sets[f"qmc5883l {name} (after 60 s rest)"] = raw[3000:]
    sets["bazhin_mag"] = np.loadtxt(data / "bazhin_mag" / "mag_out.txt")
    for path in sorted((data / "furbrain_mag_grav" / "tests" / "fixtures" / "cal_data")
                       .glob("*.json")):
        shots = json.loads(path.read_text())["shots"]
        m = np.array(shots["mag"], dtype=float)
        g = np.array(shots["grav"], dtype=float)
        n = min(len(m), len(g)) // 3
        m, g = m[: 3 * n].reshape(n, 3), g[: 3 * n].reshape(n, 3)
        # The fixtures pad unused shot slots with NaN.
        ok = np.all(np.isfinite(m), axis=1) & np.all(np.isfinite(g), axis=1)
        sets[f"furbrain {path.stem}"] = m[ok]
        pairs[f"furbrain {path.stem}"] = (g[ok], m[ok])
    ck = np.loadtxt(data / "ck_accmag" / "acc_mag_log.csv", delimiter=",", skiprows=1)
    sets["ck_accmag"] = ck[:, 3:]
    still = np.abs(np.linalg.norm(ck[:, :3], axis=1) - 1.0) < 0.02
    pairs["ck_accmag"] = (ck[still, :3], ck[still, 3:])
    return sets, pairs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parent
    parser.add_argument("--data", help="the real recordings (default: the team's shared/data)")
    parser.add_argument("--out", default=str(here / "results" / "mag_real.md"))
    args = parser.parse_args()
    data = shared_data(args.data)
    sets, pairs = load(data)
    commit = git_commit()
    lines = ["# The magnetometer core on real recordings", "",
             f"- date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; code: git "
             f"{commit}; Python {platform.python_version()}, numpy {np.__version__}",
             "- command: `python3 bench/mag_real.py`", "",
             "Norm spread = std/mean of the calibrated norm over **all** samples of the set "
             "(fieldcal's own kept-sample figure in its column). Lower is better.", "",
             "| set | N | fieldcal (all) | fieldcal kept / cross-val. | fieldcal, method "
             "li-griffiths (all) | Magneto (LG k=4) | plain LS | fieldcal method, k | dropped "
             "| noise (raw) | cond(H) | coverage |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    fits = {}
    for name, samples in sets.items():
        try:
            fit = mag.fit(samples)
        except FieldcalError as err:
            lines.append(f"| {name} | {len(samples)} | refused: {err} |||||||||")
            continue
        fits[name] = fit
        cov = mag.coverage(fit.apply(samples[fit.kept]))
        ours = spread(samples, fit.offset, fit.matrix)
        try:
            theirs = spread(samples, *magneto(samples))
        except (ValueError, np.linalg.LinAlgError):
            theirs = float("nan")
        try:
            ls = spread(samples, *plain(samples))
        except (ValueError, np.linalg.LinAlgError):
            ls = float("nan")
        lg_fit = mag.fit(samples, method="li-griffiths")
        lg = spread(samples, lg_fit.offset, lg_fit.matrix)
        cv = "–" if fit.norm_spread_cv is None else f"{fit.norm_spread_cv:.4f}"
        dropped = int((~fit.kept).sum())
        lines.append(
            f"| {name} | {len(samples)} | {ours:.5f}{' ✗' if ours > theirs else ''} "
            f"| {fit.norm_spread:.4f} / {cv} | {lg:.5f} | {theirs:.5f} | {ls:.4f} "
            f"| {fit.method}, {fit.k:.3g} | {dropped} in {len(fit.dropped)} ranges "
            f"| {fit.noise:.3g} | {fit.condition:.3g} | {cov.verdict}, {100 * cov.share:.0f} % |")
        print(lines[-1], flush=True)
    ref = np.loadtxt(data / "qmc5883l_mag" / "reference" / "paramters_mag.csv")
    noisy = sets["qmc5883l noisy (after 60 s rest)"]
    cal = noisy @ ref[:9].reshape(3, 3).T + ref[9:]
    n = np.linalg.norm(cal, axis=1)
    lines += ["", f"qmc5883l noisy, the authors' own parameters (reference/paramters_mag.csv) "
              f"applied to the same samples: norm spread {np.std(n) / np.mean(n):.6f} "
              "(the issue quotes 0.0595 for their method, 0.0635 for a plain ellipsoid fit, "
              "0.18 for the `magcal` package).", ""]
    auto = fits["qmc5883l noisy (after 60 s rest)"]
    lg_fit = mag.fit(noisy, method="li-griffiths")
    authors = float(np.std(n) / np.mean(n))
    lines += [
        f"On that recording fieldcal's default picks `{auto.method}` ({auto.method_reason}); "
        f"its spread {spread(noisy, auto.offset, auto.matrix):.6f} is "
        f"{100 * (spread(noisy, auto.offset, auto.matrix) / authors - 1):+.2f} % against the "
        "authors'. The bias correction undoes the shrinkage a least-squares fit gets from "
        "absorbing noise, so its in-sample spread is the larger, by design. "
        f"`method='li-griffiths'` (norm-residual least squares, the authors' criterion) gives "
        f"{spread(noisy, lg_fit.offset, lg_fit.matrix):.6f}, below the authors' by a hair: "
        "both sit at the least-squares floor of the norm residual on these samples (a full "
        "matrix cannot go lower than a symmetric one: a rotation leaves the norms unchanged).",
        ""]
    for name, fit in fits.items():
        if fit.dropped:
            lines.append(f"- {name}: dropped " + "; ".join(
                f"{d.start}–{d.stop - 1} ({d.reason})" for d in fit.dropped[:4])
                + (f"; … {len(fit.dropped) - 4} more" if len(fit.dropped) > 4 else ""))
    lines += ["", "## Alignment to gravity (mag.align)", "",
              "Gravity (pointing down) = furbrain's `grav` as stored (it points down: the dip "
              "comes out ≈ +66°, as in the UK where these cave-survey devices are made; with "
              "the opposite sign it is −66°), and minus ck_accmag's accelerometer reading (an "
              "accelerometer at rest reads up). Field = the fit's calibrated vectors. Dip "
              "scatter before alignment: the same pairs with R = I.", "",
              "| set | pairs | dip (°) | dip scatter (°) | rotation 1σ (°, x/y/z) "
              "| rotation angle from identity (°) | dip scatter before alignment (°) |",
              "|---|---|---|---|---|---|---|"]
    gravity_sign = {name: (-1.0 if name == "ck_accmag" else 1.0) for name in pairs}
    for name, (grav, raw) in pairs.items():
        fit = fits.get(name)
        if fit is None:
            continue
        keep = fit.kept if len(fit.kept) == len(raw) and name != "ck_accmag" else None
        if name == "ck_accmag":
            full = sets["ck_accmag"]
            still = np.abs(np.linalg.norm(np.loadtxt(
                data / "ck_accmag" / "acc_mag_log.csv", delimiter=",", skiprows=1)[:, :3],
                axis=1) - 1.0) < 0.02
            keep = fit.kept[still]
            del full
        g, m = gravity_sign[name] * grav[keep], fit.apply(raw[keep])
        before = np.degrees(np.arcsin(np.sum(g * m, 1) / np.linalg.norm(g, axis=1)
                                      / np.linalg.norm(m, axis=1)))
        try:
            al = mag.align(g, m, fit.matrix)
        except FieldcalError as err:
            lines.append(f"| {name} | {len(g)} | refused: {err} ||||||")
            continue
        angle = np.degrees(np.arccos(np.clip((np.trace(al.rotation) - 1) / 2, -1, 1)))
        lines.append(f"| {name} | {len(g)} | {al.dip_deg:.2f} | {al.dip_scatter_deg:.3f} | "
                     + "/".join(f"{s:.3f}" for s in al.rotation_sigma_deg)
                     + f" | {angle:.2f} | {np.std(before):.3f} |")
        print(lines[-1], flush=True)
    lines += ["", *mag_qmc.judges(data)]
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
