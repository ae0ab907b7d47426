#!/usr/bin/env python3
"""The gyro fit on the team's real recordings, judged on motions it was not fitted to.

Every log is read through fieldcal's own readers (``formats.read``: a CSV with its columns
mapped, a folder of MATLAB v7.3 files) with the options a user would pass on the command line
(shown per log), then analysed as ``fieldcal calibrate`` does (accelerometer first, then the
motions between its poses). Per log:

* fitted: the rotation residual per motion (angle between the measured 'up' after a motion and
  the one predicted through the calibrated gyro) of the fit on every motion;
* leave one motion out: each motion predicted by a fit on all the others, refitted (not the
  one-step figure the calibration file carries, which is listed beside it);
* held-out halves: the motions split into two halves, fitted on one and judged on the other,
  both ways; the even/odd split (motions alternate in kind along a Ferraris session), then
  ``--splits`` random splits (the median and the worst of their held-out RMS);
* on imucal's session: imucal's own Ferraris estimate of the same recording (imucal 2.6.0 run
  on it with its section list, expected angle -360°, stored below), applied to the same
  motions: a gyro calibration judged on motions neither fitted.

Usage: python3 bench/gyro_real.py [--data ../shared/data] [--splits 200] [--out PATH]
"""

from __future__ import annotations

import argparse
import math
import platform
import subprocess
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal import gyro, pipeline, static
from fieldcal.errors import FieldcalError
from fieldcal.io import formats
from fieldcal.model import ModelKind

HERE = Path(__file__).resolve().parent

IMUCAL_COLUMNS = {"ax": "acc_x", "ay": "acc_y", "az": "acc_z",
                  "gx": "gyr_x", "gy": "gyr_y", "gz": "gyr_z"}

#: imucal 2.6.0's FerrarisCalibration(grav=9.80665, expected_angle=-360).compute(regions of
#: example_ferraris_session_list.json, sampling_rate_hz=102.4, from_acc_unit="m/s^2",
#: from_gyr_unit="deg/s") on example_ferraris_session.csv: its gyro part, deg/s in and out
#: (gyr = R_g⁻¹ K_g⁻¹ (raw − K_ga·acc − b_g)).
IMUCAL_GYRO = {
    "K_g": [1.0279243264, 0.9824277738, 0.9983104874],
    "R_g": [[9.9997934253e-01, -4.5421361800e-04, -6.4115682313e-03],
            [-2.2220540636e-04, 9.9999610095e-01, -2.7836494879e-03],
            [9.7140044985e-03, 7.6410932929e-03, 9.9992362299e-01]],
    "b_g": [-0.5996686297, -0.3698431347, 0.0587739355],
}

#: (name, path under --data, reader options, detector and model options, the CLI line).
LOGS: tuple[tuple[str, str, dict[str, Any], dict[str, Any], str], ...] = (
    ("imucal example_ferraris_session (102.4 Hz, table-top Ferraris session moved by hand)",
     "imucal_ferraris/example_data/example_ferraris_session.csv",
     {"columns": IMUCAL_COLUMNS, "rate_hz": 102.4,
      "units": {"accel": "m/s^2", "gyro": "deg/s"}},
     {"kind": ModelKind.BIAS_SCALE},
     "fieldcal calibrate example_ferraris_session.csv --columns ax=acc_x,ay=acc_y,az=acc_z,"
     "gx=gyr_x,gy=gyr_y,gz=gyr_z --rate 102.4 --accel-units m/s^2 --gyro-units deg/s "
     "--model bias-scale"),
    # The gyro stated as counts, for the unit-free gate: left to the reader it is recognised
    # as deg/s from the tumble's tilt (9f1acfb), as the next case states it.
    ("mpu6050_hmc5883l set-2/full-sphere (99 Hz, hand-held tumbling)",
     "mpu6050_hmc5883l/set-2/full-sphere",
     {"units": {"accel": "g", "gyro": "counts"}, "sensors": ["accel", "gyro"]},
     {"kind": ModelKind.BIAS_SCALE, "min_pose_s": 0.3, "window_s": 0.5, "force": True},
     "fieldcal calibrate set-2/full-sphere --sensors accel,gyro --accel-units g "
     "--gyro-units counts --min-pose 0.3 --window 0.5 --model bias-scale --force"),
    ("mpu6050_hmc5883l set-2/full-sphere, the gyro's unit stated (deg/s, its README's)",
     "mpu6050_hmc5883l/set-2/full-sphere",
     {"units": {"accel": "g", "gyro": "deg/s"}, "sensors": ["accel", "gyro"]},
     {"kind": ModelKind.BIAS_SCALE, "min_pose_s": 0.3, "window_s": 0.5, "force": True},
     "fieldcal calibrate set-2/full-sphere --sensors accel,gyro --accel-units g "
     "--gyro-units deg/s --min-pose 0.3 --window 0.5 --model bias-scale --force"),
)


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else math.nan


def imucal_correction() -> np.ndarray:
    """imucal's gyro model as fieldcal's M (rad/s per raw deg/s), its g-sensitivity left out."""
    k = np.diag(IMUCAL_GYRO["K_g"])
    r = np.array(IMUCAL_GYRO["R_g"])
    return math.radians(1.0) * np.linalg.inv(r) @ np.linalg.inv(k)


#: The gyro models judged: the one the fitted motions choose (what ``fieldcal calibrate`` does),
#: then each forced.
MODELS = ("auto", *gyro.GYRO_MODELS)


def fit_model(motions: Sequence[gyro.Motion], bias: np.ndarray, model: str,
              start: np.ndarray | None = None) -> gyro.GyroFit:
    """The fit of ``model``; 'auto' chooses it on these motions alone (gyro.select)."""
    if model == "auto":
        return gyro.select(motions, bias, start).fit
    return gyro.fit(motions, bias, start, model=model)


def held_out(motions: Sequence[gyro.Motion], bias: np.ndarray, train: np.ndarray,
             model: str) -> np.ndarray | None:
    """Residuals (deg) of the motions outside ``train`` through a fit on those inside (the
    model chosen on those inside only, for 'auto'); None when they cannot determine it."""
    fit_on = [m for m, used in zip(motions, train, strict=True) if used]
    judged = [m for m, used in zip(motions, train, strict=True) if not used]
    try:
        fitted = fit_model(fit_on, bias, model)
    except FieldcalError:
        return None
    return gyro.rotation_residual_deg(judged, bias, fitted.correction)


def leverage(motions: Sequence[gyro.Motion], bias: np.ndarray, fitted: gyro.GyroFit
             ) -> np.ndarray:
    """Per motion, the trace of its 3×3 block of the hat matrix J (JᵀJ)⁻¹ Jᵀ: the share of the
    model's terms its own residual decides (they sum to the terms; 2 is the most a motion's
    two equations can take, and its left-out residual is then unbounded)."""
    batch = gyro.motions._batch(motions, bias)
    res = gyro.motions._residual_vector(batch, fitted.correction)
    jac = gyro.motions._jacobian(batch, fitted.correction, res, fitted.model)
    hat = jac @ np.linalg.pinv(jac.T @ jac) @ jac.T
    return np.array([np.trace(hat[3 * i:3 * i + 3, 3 * i:3 * i + 3])
                     for i in range(len(motions))])


def judge_models(motions: Sequence[gyro.Motion], bias: np.ndarray, tilting: np.ndarray,
                 splits: int) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """The table of fitted and held-out residuals, one row per model."""
    k = len(motions)
    lines = ["| model | terms | fitted RMS (tilting) | leave one out, refitted: RMS (tilting), "
             "max | even/odd halves RMS | random halves: median, worst RMS (failed) |",
             "|---|---|---|---|---|---|"]
    figures: dict[str, dict[str, Any]] = {}
    rng = np.random.default_rng(1)
    trains = []
    for _ in range(splits):
        train = np.zeros(k, dtype=bool)
        train[rng.permutation(k)[:k // 2]] = True
        trains.append(train)
    even = np.arange(k) % 2 == 0
    for model in MODELS:
        try:
            fitted = fit_model(motions, bias, model)
        except FieldcalError as err:
            lines.append(f"| {model} | | refused: {err} | | | |")
            continue
        loo = np.full(k, math.nan)
        for i in range(k):
            out = held_out(motions, bias, np.arange(k) != i, model)
            if out is not None:
                loo[i] = out[0]
        both = [held_out(motions, bias, even, model), held_out(motions, bias, ~even, model)]
        halves = (f"{rms(np.concatenate(both)):.3f}" if all(x is not None for x in both)
                  else "failed")
        split_rms = [rms(out) for out in (held_out(motions, bias, t, model) for t in trains)
                     if out is not None]
        failed = splits - len(split_rms)
        random_halves = (f"{np.median(split_rms):.3f}, {np.max(split_rms):.3f} ({failed})"
                         if split_rms else f"all {splits} failed")
        terms = gyro.MODEL_TERMS[fitted.model]
        label = f"auto: {fitted.model}" if model == "auto" else model
        finite = np.isfinite(loo)
        lines.append(f"| {label} | {terms} | {rms(fitted.residual_deg):.3f} "
                     f"({rms(fitted.residual_deg[tilting]):.3f}) | {rms(loo[finite]):.3f} "
                     f"({rms(loo[finite & tilting]):.3f}), {float(np.nanmax(loo)):.3f} | "
                     f"{halves} | {random_halves} |")
        figures[model] = {"fit": fitted, "loo": loo}
    return lines, figures


def diagnose(recording: Any, run: Any, gyro_run: Any, tilts: list[float]) -> list[str]:
    """Why the left-out motions fare worse than the fitted ones on imucal's session."""
    motions, bias = gyro_run.motions, gyro_run.bias.bias
    full = gyro.fit(motions, bias, model="full")
    chosen = gyro.select(motions, bias).fit
    lines = ["### Why held-out is worse than fitted", "",
             "Per motion: tilt of 'up', degrees turned, duration, peak rate; residual fitted / "
             "left out (refitted) and leverage for the full model, then for the chosen one:", "",
             "| motion | tilt ° | turned ° | s | peak °/s | full: fitted, left out, leverage | "
             f"{chosen.model}: fitted, left out, leverage |", "|---|---|---|---|---|---|---|"]
    lev_full, lev_chosen = leverage(motions, bias, full), leverage(motions, bias, chosen)
    k = len(motions)
    loo = {}
    for name, f in (("full", full), ("chosen", chosen)):
        values = np.full(k, math.nan)
        for i in range(k):
            out = held_out(motions, bias, np.arange(k) != i, f.model)
            values[i] = math.nan if out is None else out[0]
        loo[name] = values
    for i, m in enumerate(motions):
        raw = m.gyro_raw - bias
        turned = float(np.linalg.norm(np.sum(0.5 * (raw[1:] + raw[:-1])
                                             * np.diff(m.t_s)[:, None], axis=0)))
        peak = float(np.max(np.linalg.norm(raw, axis=1)))
        lines.append(f"| {i + 1} | {tilts[i]:.0f} | {turned:.0f} | {m.t_s[-1] - m.t_s[0]:.2f} "
                     f"| {peak:.0f} | {full.residual_deg[i]:.2f}, {loo['full'][i]:.2f}, "
                     f"{lev_full[i]:.2f} | {chosen.residual_deg[i]:.2f}, "
                     f"{loo['chosen'][i]:.2f}, {lev_chosen[i]:.2f} |")
    # Bias drift: each hold's own mean, interpolated over the motion between two holds.
    holds = [h.mean(axis=0) for h in gyro_run.holds]
    drift = np.array([np.linalg.norm(b - a) for a, b in zip(holds, holds[1:], strict=False)])

    def rebiased(m: gyro.Motion, i: int) -> gyro.Motion:
        w = ((m.t_s - m.t_s[0]) / (m.t_s[-1] - m.t_s[0]))[:, None]
        local = (1 - w) * holds[i] + w * holds[i + 1]
        return gyro.Motion(t_s=m.t_s, gyro_raw=m.gyro_raw - local + bias,
                           up_before=m.up_before, up_after=m.up_after, accel_up=m.accel_up)

    def loo_rms(ms: Sequence[gyro.Motion], model: str) -> float:
        out = [held_out(ms, bias, np.arange(len(ms)) != i, model) for i in range(len(ms))]
        return rms(np.array([o[0] for o in out if o is not None]))

    lines += ["", "Candidates, each measured on the left-out RMS (refitted, full model / the "
              f"chosen {chosen.model}):", ""]
    lines.append(f"- the baseline: {loo_rms(motions, 'full'):.3f} / "
                 f"{loo_rms(motions, chosen.model):.3f}°.")
    if len(holds) == k + 1:
        ms = [rebiased(m, i) for i, m in enumerate(motions)]
        lines.append(f"- bias drift: the holds' own means differ from the pooled bias by "
                     f"{float(np.median(drift)):.4f} raw (median, {float(np.max(drift)):.4f} max "
                     f"between neighbours, {gyro_run.units}: the Earth rate alone is 0.0042 °/s); "
                     f"a bias interpolated between the two holds of each motion gives "
                     f"{loo_rms(ms, 'full'):.3f} / {loo_rms(ms, chosen.model):.3f}°: no gain.")
    stretched = [gyro.Motion(t_s=m.t_s[0] + (m.t_s - m.t_s[0]) * 102.4 / 100.0,
                             gyro_raw=m.gyro_raw, up_before=m.up_before, up_after=m.up_after,
                             accel_up=m.accel_up) for m in motions]
    other = gyro.fit(stretched, bias, model=chosen.model)
    lines.append(f"- sample rate: stamps at 100 Hz instead of 102.4 Hz change the residuals by "
                 f"{float(np.max(np.abs(other.residual_deg - chosen.residual_deg))):.1e}° at "
                 f"most and every scale by {float(np.mean(other.scale / chosen.scale)):.4f}: a "
                 "rate error is a common scale, absorbed; an offset between the gyro's and the "
                 "accelerometer's stamps does not enter (the 'up' directions are those of the "
                 "holds, before and after).")

    def upsampled(m: gyro.Motion, n: int = 4) -> gyro.Motion:
        # Cubic Hermite interpolation of the rate (central-difference slopes), n per step.
        t, g = m.t_s, m.gyro_raw
        slope = np.gradient(g, t, axis=0)
        s = (np.arange(n) / n)[None, :, None]
        h = np.diff(t)[:, None, None]
        p0, p1, m0, m1 = g[:-1, None], g[1:, None], slope[:-1, None] * h, slope[1:, None] * h
        values = ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0
                  + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1).reshape(-1, 3)
        times = (t[:-1, None] + s[..., 0] * h[..., 0]).ravel()
        return gyro.Motion(t_s=np.append(times, t[-1]), gyro_raw=np.vstack([values, g[-1:]]),
                           up_before=m.up_before, up_after=m.up_after)

    fine = [upsampled(m) for m in motions]
    half = [gyro.Motion(t_s=m.t_s[::2], gyro_raw=m.gyro_raw[::2], up_before=m.up_before,
                        up_after=m.up_after) for m in motions]
    at = chosen.correction
    base = gyro.rotation_residual_deg(motions, bias, at)
    lines.append(f"- the integrator: through the same calibration, the rate interpolated "
                 f"(cubic) to 4× the rate changes the residuals by at most "
                 f"{float(np.max(np.abs(gyro.rotation_residual_deg(fine, bias, at) - base))):.3f}"
                 f"°, every other sample dropped by "
                 f"{float(np.max(np.abs(gyro.rotation_residual_deg(half, bias, at) - base))):.3f}"
                 "° (second order: a quarter of that at the full rate, on the 900 °/s flips): "
                 "not the limit.")
    # Raw accel units; the bias-scale model changes the angle by a part in a few hundred only.
    pose_noise = [math.degrees(math.sqrt(float(np.sum(p.variance)) / p.n)
                               / float(np.linalg.norm(p.mean))) for p in run.poses]
    lines.append(f"- the poses' 'up': white noise of their means {np.median(pose_noise):.4f}° "
                 "(median): nothing; an accelerometer non-orthogonality is not fitted "
                 "(bias-scale model: the session's poses are the six faces only) and enters "
                 "every 'up' as a systematic error of its size.")
    tilt_mask = np.array(tilts) >= 10
    equations = 2 * int(tilt_mask.sum())
    floor = {f.model: math.sqrt(float(np.sum(f.residual_deg[tilt_mask] ** 2))
                                / (equations - gyro.MODEL_TERMS[f.model]) * 2)
             for f in (full, chosen)}
    lines.append(f"- the motions' own error: the tilting motions' residuals over their degrees "
                 f"of freedom ({equations} equations less the terms) give "
                 f"{floor['full']:.2f}° (full) and {floor[chosen.model]:.2f}° "
                 f"({chosen.model}) per motion, two equations each: the level a motion left out "
                 "cannot beat however many motions are fitted, and about imu_tk's 0.6°.")
    top = np.argsort(lev_full)[::-1][:2]
    ratios = loo["full"][top] / full.residual_deg[top]
    lines.append(f"- leverage: {k} motions, of which {sum(t >= 10 for t in tilts)} tilt 'up' "
                 f"(2 equations each, {2 * sum(t >= 10 for t in tilts)} in all) for 9 terms; the "
                 "turns about the vertical by 360° carry nothing (leverage "
                 f"{float(np.max(lev_full[np.array(tilts) < 10])):.2f} at most). With the full "
                 f"model motions {top[0] + 1} and {top[1] + 1} take {lev_full[top[0]]:.2f} and "
                 f"{lev_full[top[1]]:.2f} of the 2 a motion can: the fit all but passes through "
                 f"them and their left-out residual is {ratios.min():.0f}-{ratios.max():.0f}× "
                 f"the fitted one. With the {chosen.model} model the largest leverage is "
                 f"{float(np.max(lev_chosen)):.2f}.")
    return [*lines, ""]


def mpu_holds(data: Path) -> list[str]:
    """Whether the MPU6050 tumble's holds are still: their gyro about the bias of the same
    device's unmoved recordings (each a single long hold), perpendicular to gravity."""
    folder = data / "mpu6050_hmc5883l" / "set-2"
    read = {"units": {"accel": "g", "gyro": "deg/s"}, "sensors": ["accel", "gyro"]}

    def samples(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        chunks = list(formats.read(path, **read).chunks())
        return (np.concatenate([c.t for c in chunks]),
                np.concatenate([c.triads["gyro"] for c in chunks]),
                np.concatenate([c.triads["accel"] for c in chunks]))

    unmoved = sorted(folder.glob("unmoved-*"))
    if not unmoved or not (folder / "full-sphere").exists():
        return []
    biases = np.array([gyro.still_bias([samples(p)[1]]).bias for p in unmoved])
    bias = biases.mean(axis=0)
    settings = static.DetectorSettings(min_pose_s=0.3, window_s=0.5)
    # The gyro stated as counts: the unit-free gate this section is about. Left to the reader,
    # the tumble's tilt makes the gyro deg/s (9f1acfb) and that gate finds no hold at all.
    recording = formats.read(folder / "full-sphere", units={"accel": "g", "gyro": "counts"},
                             sensors=["accel", "gyro"])
    run = pipeline.analyse(recording, gravity=9.80665, kind=ModelKind.BIAS_SCALE,
                           settings=settings)
    assert isinstance(run, pipeline.AccelRun)
    t, raw, acc = samples(folder / "full-sphere")
    turn, offset, held = [], [], []
    for pose in run.poses:
        rows = (t >= pose.t_start) & (t <= pose.t_end)
        up = acc[rows].mean(axis=0)
        up /= np.linalg.norm(up)
        rate = raw[rows] - bias
        perpendicular = rate - np.outer(rate @ up, up)
        turn.append(float(np.linalg.norm(perpendicular.mean(axis=0))))
        offset.append(float(np.linalg.norm(raw[rows].mean(axis=0) - bias)))
        held.append(pose.t_end - pose.t_start)
    return [
        "## Are the MPU6050 tumble's holds still?", "",
        f"The bias of the same gyro on its {len(unmoved)} unmoved recordings (one long hold "
        f"each, deg/s): {np.round(biases, 3).tolist()}; their mean "
        f"{np.round(bias, 3).tolist()}. About it, the {len(run.poses)} holds the "
        "accelerometer and the unit-free gyro gate find in the tumble (the gyro read as "
        f"counts) last a median {np.median(held):.2f} s and turn, perpendicular to gravity, "
        f"at a median {np.median(turn):.2f} °/s (from {min(turn):.2f} to {max(turn):.2f}; "
        f"the gate's limit is {math.degrees(static.DetectorSettings().gyro_gate_rad_s):g} "
        f"°/s); their mean rate is {np.median(offset):.2f} °/s (median) off that bias. "
        "With the unit stated the deg/s gate rejects them for that turning, not for the "
        "bias (the gate subtracts the still windows' median level; "
        "tests/test_static.py::test_a_large_gyro_bias_in_a_stated_unit_leaves_every_hold_"
        "still): these holds are not still, and no bias taken from them is the gyro's.", ""]


def judge(name: str, path: Path, read: dict[str, Any], options: dict[str, Any], cli: str,
          splits: int) -> list[str]:
    lines = [f"## {name}", "", f"`{cli}`", ""]
    settings = static.DetectorSettings(**{k: options[k] for k in ("min_pose_s", "window_s")
                                          if k in options})
    try:
        recording = formats.read(path, **read)
        run = pipeline.analyse(recording, gravity=9.80665, kind=options["kind"],
                               settings=settings)
        assert isinstance(run, pipeline.AccelRun)
        run = pipeline.fit_accel(run, force=options.get("force", False))
        gyro_run = pipeline.fit_gyro(pipeline.analyse_gyro(recording, run),
                                     force=options.get("force", False))
    except FieldcalError as err:
        return [*lines, f"refused: {err}", ""]
    fitted = gyro_run.fit
    assert fitted is not None and gyro_run.choice is not None
    motions, bias = gyro_run.motions, gyro_run.bias.bias
    k = len(motions)
    tilts = [math.degrees(math.acos(float(np.clip(m.up_before @ m.up_after, -1, 1))))
             for m in motions]
    tilting = np.array(tilts) >= 10
    lines += [f"- {len(run.poses)} poses, {k} motions ({int(tilting.sum())} tilting gravity by "
              f"10° or more; the rest are turns about the vertical, which 'up' does not see), "
              f"{len(gyro_run.skipped)} skipped" + (f": {'; '.join(gyro_run.skipped)}"
                                                      if gyro_run.skipped else ""),
              f"- model: {gyro_run.choice.reason}",
              f"- scale (raw per rad/s) {np.round(fitted.scale, 4).tolist()}, misalignment (°) "
              f"{np.round(np.degrees(fitted.misalignment), 3).tolist()}, bias (raw) "
              f"{np.round(bias, 4).tolist()}",
              f"- the file's one-step leave-one-out RMS: {rms(fitted.loo_residual_deg):.3f}°", "",
              "Residual per motion, degrees; 'auto' chooses the model on the motions it is "
              "fitted to (for a held-out motion or half, on the others only):", ""]
    table, _ = judge_models(motions, bias, tilting, splits)
    lines += table
    if "imucal" in name:
        theirs = gyro.rotation_residual_deg(motions, np.array(IMUCAL_GYRO["b_g"]),
                                            imucal_correction())
        lines += ["", f"imucal's own estimate of this recording, applied to the same motions "
                  f"(held out: it fits the rotations about the vertical to 360°): RMS "
                  f"{rms(theirs):.3f}° (tilting {rms(theirs[tilting]):.3f}°), max "
                  f"{float(np.max(theirs)):.3f}°."]
        ours_deg = fitted.scale / math.degrees(1.0)
        lines += ["", "Scale, raw deg/s per true deg/s: fieldcal "
                  f"{np.round(ours_deg, 5).tolist()}, imucal K_g "
                  f"{IMUCAL_GYRO['K_g']}; bias, deg/s: fieldcal {np.round(bias, 5).tolist()}, "
                  f"imucal b_g {IMUCAL_GYRO['b_g']}.", ""]
        lines += diagnose(recording, run, gyro_run, tilts)
    else:
        lines += ["", "Per motion (tilt of 'up', fitted):", "",
                  " ".join(f"{t:.0f}°: {r:.2f}" for t, r
                           in zip(tilts, fitted.residual_deg, strict=True)), ""]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # ../shared/data beside the repository (a worktree sits one folder deeper).
    shared = [up / "shared" / "data" for up in (HERE.parent.parent, HERE.parent.parent.parent)]
    parser.add_argument("--data", type=Path,
                        default=next((p for p in shared if p.exists()), shared[0]))
    parser.add_argument("--splits", type=int, default=200)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "gyro_real.md")
    args = parser.parse_args()
    warnings.simplefilter("ignore")  # the forced fits warn; their figures are the point
    head = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    lines = ["# The gyro on real recordings: motions held out of the fit", "",
             f"- `python3 bench/gyro_real.py --splits {args.splits}` at git {head}, "
             f"Python {platform.python_version()}, numpy {np.__version__}", ""]
    for name, rel, read, options, cli in LOGS:
        path = args.data / rel
        if not path.exists():
            lines += [f"## {name}", "", f"not found: {path}", ""]
            continue
        lines += judge(name, path, read, options, cli, args.splits)
    lines += mpu_holds(args.data)
    lines += [
        "## Against imu_tk's figure", "",
        "imu_tk (Tedaldi et al. 2014) reports about 0.6° RMS per motion on its 100 Hz Xsens MTi "
        "recording (issue 10's figure; whether on fitted or held-out motions it does not say). "
        "imu_tk was not run here: its source would "
        "have to be rebuilt file by file (no clone), and its viewer needs Qt4, which Debian 12 "
        "no longer packages. The comparable log is imucal's session: 102.4 Hz, a "
        "factory-scaled MEMS unit, moved by hand between static poses as in imu_tk's protocol, "
        "but 12 motions (8 that tilt gravity) against imu_tk's few dozen.", "",
        "What the diagnosis above finds (the figures of this commit): held-out is worse than "
        "fitted on that log because of leverage, not of drift, timing, the integrator or the "
        "poses. Sixteen equations for nine terms let two motions decide almost two terms each; "
        "a model of fewer terms, chosen by AICc on the fitted motions alone (the rotation-scale"
        " model: orthogonal gyro axes turned about 1.2° about z against the accelerometer's), "
        "cuts the left-out RMS from 0.92° to 0.68° (tilting motions: 1.12° to 0.83°) and the "
        "random halves' median from 1.9° to 1.1°. imu_tk's 0.6° is beaten on fitted motions "
        "(0.45°, tilting 0.54°) but not on held-out ones: the motions' own error, about 0.65° "
        "per motion from the fitted residuals and their degrees of freedom, is already at that "
        "level, so a left-out motion of this log cannot come under it; more tilting motions "
        "would bring the held-out figure down to that floor, not below.", "",
        "The MPU6050 tumble is no comparison: its holds turn (section above), last about a "
        "second, and its gyro saturates; with its unit stated the deg/s gate finds no still "
        "pose, forced on the unit-free gate it fits to tens of degrees.", ""]
    text = "\n".join(lines)
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
