#!/usr/bin/env python3
"""What aligning the magnetometer costs when the accelerometer has no held poses (a tumble).

Simulated logs (`fieldcal simulate --mag --no-gyro`, default truths: accel bias 0.25, −0.15,
0.35 m/s², scales 1.01/0.985/1.02, axis angles 0.3–0.8°; mag alignment 1, −0.8, 2°), calibrated
with `fieldcal calibrate --field 50` in process (fieldcal.cli.run), each row over the seeds:

* poses: the default pose set, the accelerometer calibrated from its held poses (the baseline);
* tumble, point-set gravity: `--tumble`; the accelerometer is refused (one held pose), so the
  magnetometer's alignment fits the accelerometer's quiet rows as a point set (the default);
* tumble, raw gravity: the same logs with that point-set fit made to fail, so that the raw
  accelerometer directions stand in (the fallback);
* tumble, --points: the accelerometer calibrated as a point set by the user's choice.

Alignment error: the rotation angle of polar(M·M_true⁻¹), M the file's mag correction (platform
frame), M_true the simulation's. Dip error: the file's dip − the true dip.

Usage: python3 bench/mag_tumble.py [--seeds 10] [--out bench/results/mag_tumble.md]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import json
import platform
import tempfile
import warnings
from pathlib import Path
from unittest import mock

import numpy as np
from _common import git_commit

from fieldcal import points
from fieldcal.cli import run
from fieldcal.errors import FitError


def rotation_angle_deg(m: np.ndarray, m_true: np.ndarray) -> float:
    u, _, vt = np.linalg.svd(m @ np.linalg.inv(m_true))
    r = u @ vt
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def calibrate(log: Path, out: Path, *options: str) -> dict:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore")
        status = run(["calibrate", str(log), "-o", str(out), "--field", "50", *options])
    if status != 0:
        raise RuntimeError(f"calibrate {log} exited {status}")
    return json.loads(out.read_text())["sensors"]["mag"]


def _failing(*args: object, **kwargs: object) -> None:
    raise FitError("made to fail by bench/mag_tumble.py")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parent
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--out", default=str(here / "results" / "mag_tumble.md"))
    args = parser.parse_args()
    rows: dict[str, list[tuple[float, float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for seed in range(args.seeds):
            for kind, sim in (("poses", ()), ("tumble", ("--tumble",))):
                log, truth_path = folder / f"{kind}{seed}.csv", folder / f"{kind}{seed}.json"
                with contextlib.redirect_stdout(io.StringIO()):
                    assert run(["simulate", "-o", str(log), "--truth", str(truth_path), "--mag",
                                "--no-gyro", "--seed", str(seed), *sim]) == 0
                truth = json.loads(truth_path.read_text())["mag"]
                m_true = np.array(truth["correction"]["matrix"])
                cases: list[tuple[str, tuple[str, ...], bool]] = (
                    [("poses, accel from its held poses (baseline)", (), False)]
                    if kind == "poses" else
                    [("tumble, gravity from a point-set fit of the quiet rows (default)", (),
                      False),
                     ("tumble, raw accel directions (the fallback)", (), True),
                     ("tumble, --points (the user calibrates the accel as a point set)",
                      ("--points",), False)])
                for case, (name, options, fail) in enumerate(cases):
                    # One file per case: calibrate refuses to overwrite an earlier output.
                    out = folder / f"{kind}{seed}-{case}.cal.json"
                    patch = (mock.patch.object(points, "calibrate_points", _failing) if fail
                             else contextlib.nullcontext())
                    with patch:
                        doc = calibrate(log, out, *options)
                    dip = doc["quality"]["dip"]
                    rows.setdefault(name, []).append((
                        rotation_angle_deg(np.array(doc["correction"]["matrix"]), m_true),
                        dip["angle_deg"] - truth["dip_deg"], dip["scatter_deg"]))
            print(seed, flush=True)
    commit = git_commit()
    lines = ["# Aligning the magnetometer in a tumble (no held poses for the accelerometer)", "",
             f"- date: {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC; code: git "
             f"{commit}; Python {platform.python_version()}, numpy {np.__version__}",
             f"- command: `python3 bench/mag_tumble.py --seeds {args.seeds}`", "",
             *__doc__.split("\n\n")[1:3], "",
             "| case | runs | alignment error (°), RMS | max | dip error (°), mean ± std "
             "| dip scatter (°) |", "|---|---|---|---|---|---|"]
    for name, values in rows.items():
        arr = np.array(values)
        lines.append(f"| {name} | {len(arr)} | {np.sqrt(np.mean(arr[:, 0] ** 2)):.3f} "
                     f"| {arr[:, 0].max():.3f} | {arr[:, 1].mean():+.3f} ± {arr[:, 1].std():.3f} "
                     f"| {arr[:, 2].mean():.3f} |")
    lines.append("")
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
