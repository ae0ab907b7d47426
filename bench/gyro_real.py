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
    ("mpu6050_hmc5883l set-2/full-sphere (99 Hz, hand-held tumbling)",
     "mpu6050_hmc5883l/set-2/full-sphere",
     {"units": {"accel": "g"}, "sensors": ["accel", "gyro"]},
     {"kind": ModelKind.BIAS_SCALE, "min_pose_s": 0.3, "window_s": 0.5, "force": True},
     "fieldcal calibrate set-2/full-sphere --sensors accel,gyro --accel-units g "
     "--min-pose 0.3 --window 0.5 --model bias-scale --force"),
)


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if len(values) else math.nan


def imucal_correction() -> np.ndarray:
    """imucal's gyro model as fieldcal's M (rad/s per raw deg/s), its g-sensitivity left out."""
    k = np.diag(IMUCAL_GYRO["K_g"])
    r = np.array(IMUCAL_GYRO["R_g"])
    return math.radians(1.0) * np.linalg.inv(r) @ np.linalg.inv(k)


def held_out(motions: Sequence[gyro.Motion], bias: np.ndarray, train: np.ndarray,
             start: np.ndarray) -> np.ndarray | None:
    """Residuals (deg) of the motions outside ``train`` through a fit on those inside; None
    when the training half cannot determine the gyro."""
    fit_on = [m for m, used in zip(motions, train, strict=True) if used]
    judged = [m for m, used in zip(motions, train, strict=True) if not used]
    try:
        fitted = gyro.fit(fit_on, bias, start=start)
    except FieldcalError:
        return None
    return gyro.rotation_residual_deg(judged, bias, fitted.correction)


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
    assert fitted is not None
    motions, bias = gyro_run.motions, gyro_run.bias.bias
    k = len(motions)
    tilts = [math.degrees(math.acos(float(np.clip(m.up_before @ m.up_after, -1, 1))))
             for m in motions]
    informative = sum(t >= 10 for t in tilts)
    lines += [f"- {len(run.poses)} poses, {k} motions ({informative} tilting gravity by 10° "
              f"or more; the rest are turns about the vertical, which 'up' does not see), "
              f"{len(gyro_run.skipped)} skipped" + (f": {'; '.join(gyro_run.skipped)}"
                                                      if gyro_run.skipped else ""),
              f"- scale (raw per rad/s) {np.round(fitted.scale, 4).tolist()}, bias (raw) "
              f"{np.round(bias, 4).tolist()}", ""]
    loo = np.full(k, math.nan)
    for i in range(k):
        out = held_out(motions, bias, np.arange(k) != i, fitted.correction)
        if out is not None:
            loo[i] = out[0]
    rows = [("fitted (all motions)", fitted.residual_deg),
            ("leave one motion out, one-step (the file's)", fitted.loo_residual_deg),
            ("leave one motion out, refitted", loo[np.isfinite(loo)])]
    tilting = np.array(tilts) >= 10
    even = np.arange(k) % 2 == 0
    both = [held_out(motions, bias, even, fitted.correction),
            held_out(motions, bias, ~even, fitted.correction)]
    if all(b is not None for b in both):
        rows.append(("held-out halves, even/odd, both ways", np.concatenate(both)))
    rng = np.random.default_rng(1)
    split_rms, failed = [], 0
    for _ in range(splits):
        train = np.zeros(k, dtype=bool)
        train[rng.permutation(k)[:k // 2]] = True
        out = held_out(motions, bias, train, fitted.correction)
        if out is None:
            failed += 1
        else:
            split_rms.append(rms(out))
    lines += ["| residual per motion, deg | motions | RMS | max | RMS, tilting motions only |",
              "|---|---|---|---|---|"]
    for label, values in rows:
        tilted = values[tilting[:len(values)]] if len(values) == k else values
        lines.append(f"| {label} | {len(values)} | {rms(values):.3f} | "
                     f"{float(np.max(values)):.3f} | {rms(tilted):.3f} |")
    if split_rms:
        lines.append(f"| {len(split_rms)} random halves (held-out RMS per split): median, "
                     f"worst | {k - k // 2} each | {np.median(split_rms):.3f} | "
                     f"{np.max(split_rms):.3f} | |")
    if failed:
        lines.append(f"\n{failed} of {splits} random halves could not determine the gyro "
                     "(too few tilting motions in the half).")
    if "imucal" in name:
        theirs = gyro.rotation_residual_deg(motions, np.array(IMUCAL_GYRO["b_g"]),
                                            imucal_correction())
        lines.append(f"| imucal's own estimate of this recording (held out: it fits the "
                     f"rotations about the vertical to 360°) | {k} | {rms(theirs):.3f} | "
                     f"{float(np.max(theirs)):.3f} | {rms(theirs[tilting]):.3f} |")
        ours_deg = fitted.scale / math.degrees(1.0)
        lines += ["", "Scale, raw deg/s per true deg/s: fieldcal "
                  f"{np.round(ours_deg, 5).tolist()}, imucal K_g "
                  f"{IMUCAL_GYRO['K_g']}; bias, deg/s: fieldcal {np.round(bias, 5).tolist()}, "
                  f"imucal b_g {IMUCAL_GYRO['b_g']}."]
    lines += ["", "Per motion (tilt of 'up', fitted, refitted leave-one-out):", "",
              " ".join(f"{t:.0f}°: {r:.2f}/{v:.2f}" for t, r, v
                       in zip(tilts, fitted.residual_deg, loo, strict=True)), ""]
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
    lines += [
        "## Against imu_tk's figure", "",
        "imu_tk (Tedaldi et al. 2014) reports about 0.6° RMS per motion on its 100 Hz Xsens MTi "
        "recording. imu_tk was not run here: its source would have to be rebuilt file by file "
        "(no clone), and its viewer needs Qt4, which Debian 12 no longer packages (Eigen and "
        "Ceres 2.1 install from apt). The comparable log is imucal's session: 102.4 Hz against "
        "100 Hz, a factory-scaled MEMS unit, moved by hand between static poses as in imu_tk's "
        "protocol; but 12 motions (8 that tilt gravity) against imu_tk's few dozen, so a motion "
        "left out removes more of what determines the nine terms. The MPU6050 tumble is no "
        "comparison: its holds creep and last about a second, and its gyro saturates.", ""]
    text = "\n".join(lines)
    args.out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
