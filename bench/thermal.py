#!/usr/bin/env python3
"""The temperature terms (issue 23, "Must show"), on simulated temperature ramps.

* Recovery: each run simulates 40 random poses while the temperature ramps 10 → 50 °C, with a
  linear accelerometer bias slope (ACCEL_SLOPE, m/s² per °C) and gyro bias slope
  (GYRO_SLOPE, rad/s per °C), and calibrates it through ``fieldcal.api``. Per slope the error
  over its reported 1σ (z); the mean z² (1 when the 1σ are honest) and the share of |z| < 1
  (68 % when honest), over every axis of every run; how often order 1 was chosen.
* Held out: a unit recorded five times, each at a plateau (10, 20, 30, 40, 50 °C, ±1 °C of
  ramp), the thermal terms about one reference (30 °C). Leave one recording out: calibrate the
  other four together (``recording.chain``, as ``calibrate --unit``) with their temperature
  and without it (the same samples, no temperature column), then compare each calibration's
  bias at the held-out recording's temperatures with the truth there (the accelerometer's,
  raw units; RMS over its poses' temperatures and the three axes).
* The choice: the ramp with no temperature terms (how often any is chosen), and ramps of
  0.5 and 0.1 °C with the slopes (how often so narrow a range supports them).
* The raw-data classes with the ramp: offset-binary counts, a gyro in counts, uneven-noise
  holds, bursty stamps: the slopes' z and the order chosen.

Usage: python3 bench/thermal.py [--runs N] [--seed S] [--out PATH] [--sections recovery,...]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _common import git_commit  # noqa: E402

from fieldcal import api  # noqa: E402
from fieldcal.recording import Recording, chain  # noqa: E402
from fieldcal.simulate import SimConfig, simulate  # noqa: E402

ACCEL_SLOPE = (0.01, -0.02, 0.005)  #: m/s² per °C
GYRO_SLOPE = (1e-4, 0.0, -2e-4)  #: rad/s per °C
BASE = SimConfig(poses="random", n_poses=40, temperature_c=(10.0, 50.0),
                 accel_temp_bias=(*ACCEL_SLOPE, *[0.0] * 6),
                 gyro_temp_bias_rad_s=(*GYRO_SLOPE, *[0.0] * 6))
CLASSES = {
    "m/s^2, rad/s (plain)": {},
    "offset-binary counts": dict(accel_units="counts", accel_quantum=1.0, accel_range=32767.0,
                                 accel_offset=32768.0, accel_model=None,
                                 accel_temp_bias=(2.0, -4.0, 1.0, *[0.0] * 6)),
    "gyro in counts": dict(gyro_units="counts", gyro_offset=32768.0),
    "uneven-noise holds": dict(noisy_poses=8),
    "bursty stamps": dict(bursty=8),
}


def recording(sim, temperature: bool = True) -> Recording:
    """The simulation as a Recording, with its temperature column or without."""
    return Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                 units={"accel": sim.config.accel_units,
                                        "gyro": sim.config.gyro_units},
                                 temperature_c=sim.temperature_c if temperature else None)


def calibrated(rec: Recording):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return api.calibrate(rec)


def slope_z(cal, truth) -> tuple[list[float], list[float], int, int]:
    """z of the accel and gyro slopes (raw units per °C) and the orders chosen (-1: none)."""
    za, zg, orders = [], [], []
    for name, z in (("accel", za), ("gyro", zg)):
        terms = cal.sensors[name].thermal
        if terms is None:
            orders.append(-1)
            continue
        orders.append(terms.order)
        if terms.order >= 1:
            true = np.asarray(truth["thermal"][name]["bias"][0])
            z += ((terms.bias[1] - true) / terms.bias_sigma[1]).tolist()
    return za, zg, orders[0], orders[1]


def recovery(runs: int, seed: int) -> list[str]:
    za: list[float] = []
    zg: list[float] = []
    chosen = [0, 0]
    for run in range(runs):
        sim = simulate(BASE, np.random.default_rng(seed + run))
        a, g, oa, og = slope_z(calibrated(recording(sim)), sim.truth())
        za += a
        zg += g
        chosen[0] += oa == 1
        chosen[1] += og == 1
    lines = ["## Recovery (ramp 10 → 50 °C, 40 random poses)", "",
             "| sensor | runs with order 1 | mean z² | share of abs(z) < 1 | largest abs(z) |",
             "|---|---|---|---|---|"]
    for name, z, count in (("accel", za, chosen[0]), ("gyro", zg, chosen[1])):
        arr = np.array(z)
        lines.append(f"| {name} | {count} of {runs} | {np.mean(arr**2):.2f} | "
                     f"{100 * np.mean(np.abs(arr) < 1):.0f} % ({len(arr)} slopes) | "
                     f"{np.max(np.abs(arr)):.2f} |")
    return lines


def plateaus(seed: int) -> list:
    sims = []
    for k, centre in enumerate((10.0, 20.0, 30.0, 40.0, 50.0)):
        config = dataclasses.replace(BASE, poses="faces-corners", n_poses=None,
                                     temperature_c=(centre - 1, centre + 1),
                                     temperature_reference_c=30.0)
        sims.append(simulate(config, np.random.default_rng(seed + 100 * k)))
    return sims


def held_out(seed: int, repeats: int) -> list[str]:
    errors: dict[int, dict[str, list[float]]] = {}
    for repeat in range(repeats):
        sims = plateaus(seed + 1000 * repeat)
        for out in range(len(sims)):
            rest = [s for k, s in enumerate(sims) if k != out]
            with_t = calibrated(chain([recording(s) for s in rest], "unit")).accel
            without = calibrated(chain([recording(s, False) for s in rest], "unit")).accel
            sim = sims[out]
            truth = sim.truth()
            poses = sim.truth()["holds_s"]
            temps = np.array([float(np.mean(sim.temperature_c[
                (sim.t_s >= a) & (sim.t_s < b)])) for a, b in poses])
            tau_true = temps - truth["thermal"]["reference_c"]
            true_bias = (np.asarray(truth["accel"]["model"]["bias"])
                         + np.outer(tau_true, truth["thermal"]["accel"]["bias"][0]))
            terms = with_t.thermal
            if terms is None:
                estimate = np.tile(with_t.offset, (len(temps), 1))
            else:
                estimate = terms.bias_at(terms.tau(temps)[0])
            plain = np.tile(without.offset, (len(temps), 1))
            slot = errors.setdefault(out, {"thermal": [], "plain": []})
            slot["thermal"].append(float(np.sqrt(np.mean((estimate - true_bias) ** 2))))
            slot["plain"].append(float(np.sqrt(np.mean((plain - true_bias) ** 2))))
    lines = ["## Held out: leave one recording (plateau) out, accelerometer bias error",
             "", f"RMS over the held-out recording's 14 poses and 3 axes, m/s², mean of "
             f"{repeats} units; the other four calibrated together, with and without "
             "their temperature.", "",
             "| held out | plain calibration | thermal calibration | ratio | note |",
             "|---|---|---|---|---|"]
    for out, centre in enumerate((10, 20, 30, 40, 50)):
        plain, thermal = np.mean(errors[out]["plain"]), np.mean(errors[out]["thermal"])
        note = ("outside the range the others cover: clamped to its end" if out in (0, 4)
                else "inside the range")
        lines.append(f"| {centre} °C | {plain:.4g} | {thermal:.4g} | {plain / thermal:.3g}x "
                     f"| {note} |")
    return lines


def choice(runs: int, seed: int) -> list[str]:
    flat = dataclasses.replace(BASE, accel_temp_bias=(0.0,) * 9,
                               gyro_temp_bias_rad_s=(0.0,) * 9)
    recordings = {"no dependence, 10 → 50 °C": flat}
    for width in (0.5, 0.1):
        recordings[f"the slopes, 25 → {25 + width:g} °C"] = dataclasses.replace(
            BASE, temperature_c=(25.0, 25.0 + width))
    counts = {label: [0, 0] for label in recordings}
    for run in range(runs):
        for label, config in recordings.items():
            cal = calibrated(recording(simulate(config, np.random.default_rng(seed + run))))
            for k, name in enumerate(("accel", "gyro")):
                counts[label][k] += cal.sensors[name].thermal is not None
    lines = ["## The choice", "", "| recording | accel terms chosen | gyro terms chosen |",
             "|---|---|---|"]
    lines += [f"| {label} | {a} of {runs} | {g} of {runs} |"
              for label, (a, g) in counts.items()]
    return lines


def classes(runs: int, seed: int) -> list[str]:
    lines = ["## The raw-data classes with the ramp", "",
             "| class | accel order chosen | accel mean z² | gyro order chosen | gyro mean z² |",
             "|---|---|---|---|---|"]
    for label, change in CLASSES.items():
        config = dataclasses.replace(BASE, **change)
        za: list[float] = []
        zg: list[float] = []
        orders: list[tuple[int, int]] = []
        for run in range(runs):
            sim = simulate(config, np.random.default_rng(seed + run))
            a, g, oa, og = slope_z(calibrated(recording(sim)), sim.truth())
            za += a
            zg += g
            orders.append((oa, og))
        lines.append(f"| {label} | {sorted({o[0] for o in orders})} | "
                     f"{np.mean(np.square(za)):.2f} | {sorted({o[1] for o in orders})} | "
                     f"{np.mean(np.square(zg)):.2f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "thermal.md")
    parser.add_argument("--sections", default="recovery,held-out,choice,classes",
                        help="Which sections to run, comma-separated.")
    args = parser.parse_args()
    sections = set(args.sections.split(","))
    lines = ["# Temperature terms on simulated ramps (bench/thermal.py)", "",
             f"Commit {git_commit()}, {args.runs} runs from seed {args.seed}. Truth: accel bias "
             f"slope {ACCEL_SLOPE} m/s² per °C, gyro {GYRO_SLOPE} rad/s per °C, linear; "
             "noise 0.01 m/s² and 5e-4 rad/s per sample at 100 Hz, 10 s holds, Earth rate on.",
             ""]
    if "recovery" in sections:
        lines += recovery(args.runs, args.seed) + [""]
    if "held-out" in sections:
        lines += held_out(args.seed, max(2, args.runs // 8)) + [""]
    if "choice" in sections:
        lines += choice(args.runs, args.seed) + [""]
    if "classes" in sections:
        lines += classes(max(4, args.runs // 4), args.seed) + [""]
    args.out.write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
