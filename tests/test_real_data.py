"""Real recordings through the command line, as a user would run them (no ground truth)."""

import json
from pathlib import Path

import numpy as np

from fieldcal.cli import run
from fieldcal.io import calfile

ROOT = Path(__file__).resolve().parents[1]
CK = ROOT / "examples" / "ck_acc_log" / "acc_log.csv"
IMUCAL = ROOT / "tests" / "data" / "imucal_ferraris"
IMUCAL_ARGS = ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z",
               "--rate", "102.4", "--gyro-units", "deg/s"]


def test_ck_explorer_static_set(tmp_path, capsys):
    out = tmp_path / "ck.cal.json"
    assert run(["calibrate", str(CK), "-o", str(out)]) == 0
    accel = calfile.read(out)["sensors"]["accel"]
    quality = accel["quality"]
    assert accel["units"]["raw"] == "g"
    assert quality["coverage"]["verdict"] == "good" and quality["coverage"]["poses"] >= 150
    # About 15x smaller norm error, on the poses held out too.
    assert quality["before"]["rms"] > 0.1
    assert quality["cross_validated"]["rms"] < 0.015
    assert quality["residual"]["rms"] <= quality["cross_validated"]["rms"]
    # A bias of ~0.02 g and scale within 0.5 % of nominal: a plausible MEMS part.
    assert np.all(np.abs(accel["model"]["bias"]) < 0.05)
    assert np.allclose(np.array(accel["model"]["scale"]) * 9.80665, 1.0, atol=0.005)
    assert "cross-validated" in capsys.readouterr().out


def test_imucal_six_faces_refuse_the_full_model(tmp_path, capsys):
    log = IMUCAL / "example_ferraris_session.csv"
    out = tmp_path / "imu.cal.json"
    assert run(["calibrate", str(log), "-o", str(out), *IMUCAL_ARGS]) == 3
    assert "faces only" in capsys.readouterr().err
    assert not out.exists()


def test_imucal_six_faces_with_the_reduced_model(tmp_path):
    log = IMUCAL / "example_ferraris_session.csv"
    out = tmp_path / "imu.cal.json"
    assert run(["calibrate", str(log), "-o", str(out), "--model", "bias-scale",
                *IMUCAL_ARGS]) == 0
    accel = calfile.read(out)["sensors"]["accel"]
    assert accel["model"]["kind"] == "bias-scale"
    assert accel["quality"]["residual"]["rms"] < 0.01
    assert accel["quality"]["before"]["rms"] > 0.3
    # Every static face imucal's authors segmented by hand holds a detected pose.
    sections = json.loads((IMUCAL / "example_ferraris_session_list.json").read_text())
    intervals = np.array(accel["intervals"])
    for name in ("x_p", "x_a", "y_p", "y_a", "z_p", "z_a"):
        start, end = sections[name]["start"] / 102.4, sections[name]["end"] / 102.4
        assert np.any((intervals[:, 0] < end) & (intervals[:, 1] > start)), name
    # The held-once faces leave an axis unobserved when held out, and the file says so.
    assert accel["quality"]["cross_validated_weak_folds"] == 3
