"""The gyro on real recordings, through fieldcal's readers and command line.

imucal's example session (MIT) is in tests/data; the MPU6050 set (EUPL) is read from
../shared/data and its tests skip when it is absent (bench/gyro_real.py has the figures).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fieldcal.cli import run

HERE = Path(__file__).resolve().parent
IMUCAL = HERE / "data" / "imucal_ferraris" / "example_ferraris_session.csv"
SHARED = next((p for p in (HERE.parent.parent / "shared" / "data",
                           HERE.parent.parent.parent / "shared" / "data") if p.exists()), None)
MPU = None if SHARED is None else SHARED / "mpu6050_hmc5883l" / "set-2" / "full-sphere"

#: imucal 2.6.0's Ferraris estimate of the same session (bench/gyro_real.py): raw deg/s per
#: deg/s, and the bias in deg/s.
IMUCAL_K_G = np.array([1.0279243264, 0.9824277738, 0.9983104874])
IMUCAL_B_G = np.array([-0.5996686297, -0.3698431347, 0.0587739355])


def calibrate(log: Path, out: Path, capsys, *options: str) -> tuple[int, str, dict | None]:
    capsys.readouterr()
    status = run(["calibrate", str(log), "-o", str(out), *options])
    captured = capsys.readouterr()
    doc = json.loads(out.read_text(encoding="utf-8")) if status == 0 else None
    return status, captured.out + captured.err, doc


def test_imucals_session_calibrates_its_gyro_as_imucal_does(tmp_path, capsys):
    status, text, doc = calibrate(
        IMUCAL, tmp_path / "imucal.cal.json", capsys,
        "--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z", "--rate", "102.4",
        "--accel-units", "m/s^2", "--gyro-units", "deg/s", "--model", "bias-scale")
    assert status == 0, text
    gyro = doc["sensors"]["gyro"]
    rotation = gyro["quality"]["rotation"]
    assert rotation["motions"] == 12 and rotation["skipped"] == 0
    # The motions choose the rotation-scale model (orthogonal gyro axes turned 1.2° about z
    # against the accelerometer's): measured fitted 0.45° RMS, each motion left out 0.68°
    # (the nine terms: 0.35° and 0.89°).
    assert rotation["fitted_deg"]["rms"] < 0.5
    assert rotation["fitted_deg"]["rms"] < rotation["cross_validated_deg"]["rms"] < 0.75
    misalignment = gyro["model"]["misalignment"]
    assert math.isclose(misalignment["xy"], -misalignment["yx"], rel_tol=1e-3)
    # The bias agrees with imucal's to 0.003 deg/s; the scales to 1.2 % (y), 0.3 % (x, z).
    assert np.allclose(gyro["correction"]["offset"], IMUCAL_B_G, rtol=0, atol=0.005)
    per_deg = np.array(gyro["model"]["scale"]) / math.degrees(1.0)
    assert np.all(np.abs(per_deg / IMUCAL_K_G - 1) < 0.015)


@pytest.mark.skipif(MPU is None or not MPU.exists(), reason="../shared/data is not here")
def test_the_mpu6050_tumble_reads_as_a_folder_and_its_gyro_fit_says_it_is_poor(tmp_path,
                                                                               capsys):
    assert MPU is not None
    # Hand-held tumbling: holds of about a second that creep, and a gyro that saturates. Only
    # forced does it calibrate, and the file then says how poor the gyro is.
    # Its holds tilt at 4 °/s (the gyro is recognised as deg/s from that), over the deg/s
    # gate: only the unit-free gate of counts lets them through.
    options = ("--sensors", "accel,gyro", "--accel-units", "g", "--min-pose", "0.3",
               "--window", "0.5", "--model", "bias-scale", "--gyro-units", "counts")
    status, text, doc = calibrate(MPU, tmp_path / "mpu.cal.json", capsys, *options)
    assert status == 3 and "pass --force" in text and text.count("\n") <= 2
    status, text, doc = calibrate(MPU, tmp_path / "mpu.cal.json", capsys, *options, "--force")
    assert status == 0, text
    assert "gyro axis x sat on its range limit" in text
    rotation = doc["sensors"]["gyro"]["quality"]["rotation"]
    assert rotation["skipped"] == 1 and rotation["fitted_deg"]["rms"] > 5
