"""Real recordings through the command line, as a user would run them (no ground truth)."""

import json
import re
from pathlib import Path

import numpy as np

from fieldcal.calibration import Calibration, calfile
from fieldcal.cli import run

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


def test_imucal_six_faces_refuse_the_full_model_asked_for(tmp_path, capsys):
    log = IMUCAL / "example_ferraris_session.csv"
    out = tmp_path / "imu.cal.json"
    assert run(["calibrate", str(log), "-o", str(out), "--model", "full", *IMUCAL_ARGS]) == 3
    assert "faces only" in capsys.readouterr().err
    assert not out.exists()


def test_imucal_faces_only_are_fitted_with_bias_and_scale_by_default(tmp_path, capsys):
    out = tmp_path / "imu.cal.json"
    assert run(["calibrate", str(IMUCAL / "example_ferraris_session.csv"), "-o", str(out),
                *IMUCAL_ARGS]) == 0
    assert "model bias-scale, chosen: the poses are faces only" in capsys.readouterr().out
    accel = calfile.read(out)["sensors"]["accel"]
    assert accel["model"]["kind"] == "bias-scale"
    # The accelerometer's six terms are the gyro's frame: the motions between the faces.
    assert calfile.read(out)["sensors"]["gyro"]["quality"]["rotation"]["motions"] == 12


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


ANNOTATED = ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z",
             "--rate", "204.8", "--model", "bias-scale"]


def test_gyro_in_counts_is_recognised_and_the_six_faces_found(tmp_path, capsys):
    # Accel and gyro in raw counts: the gyro gate once read counts as rad/s, found nothing
    # still and blamed the recording.
    log = IMUCAL / "annotated_session.csv"
    assert run(["inspect", str(log), *ANNOTATED, "--poses"]) == 0
    out = capsys.readouterr().out
    assert "gyro counts (recognised)" in out and "6 static poses used" in out
    rows = [re.match(r"\s*\d+\s+[\d.]+-\s*[\d.]+ s\s+\d+\s+(\S+) (\S+) (\S+)", line)
            for line in out.splitlines()]
    means = np.array([[float(v) for v in m.groups()] for m in rows if m])
    # Each pose is a face: one axis near ±1 g (about 2050 counts), the others near zero.
    assert len(means) == 6
    assert sorted(np.argmax(np.abs(means), axis=1).tolist()) == [0, 0, 1, 1, 2, 2]
    assert np.all(np.abs(means).max(axis=1) > 1900)
    # Six faces held once determine bias and scale exactly: calibrated, no --force
    # (tests/test_sixface.py checks the result against imucal's).
    assert run(["calibrate", str(log), *ANNOTATED, "-o", str(tmp_path / "a.json")]) == 0
    assert "exactly determined" in capsys.readouterr().out
    # Read as rad/s, the gate rejects what the accelerometer finds still, and says so.
    capsys.readouterr()
    assert run(["inspect", str(log), *ANNOTATED, "--gyro-units", "rad/s"]) in (0, 3)
    captured = capsys.readouterr()
    assert "--gyro-units" in captured.out + captured.err


def test_a_gently_tumbled_log_is_a_point_set(tmp_path, capsys):
    log = ROOT / "tests" / "data" / "ck_accmag" / "acc_mag_log.csv"
    out = tmp_path / "tumble.cal.json"
    assert run(["calibrate", str(log), "-o", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "point set, every row one observation" in summary
    accel = calfile.read(out)["sensors"]["accel"]
    assert accel["units"]["raw"] == "g" and accel["intervals_unit"] == "samples"
    assert 0 < len(accel["quality"]["dropped"]) and accel["uncertainty"]["inflated"]


def test_imucal_gyro_from_the_motions_between_its_poses(tmp_path, capsys):
    # The README's gyro example: deg/s, so an ideal scale is 57.30 raw per rad/s.
    out = tmp_path / "gyro.cal.json"
    assert run(["calibrate", str(IMUCAL / "example_ferraris_session.csv"), *IMUCAL_ARGS[:4],
                "--model", "bias-scale", "--sensors", "accel,gyro", "-o", str(out)]) == 0
    out_text = capsys.readouterr().out
    assert "12 motions between the poses; raw unit deg/s" in out_text
    assert "  model     rotation-scale (6 terms), chosen by the motions' AICc" in out_text
    gyro = calfile.read(out)["sensors"]["gyro"]
    rotation = gyro["quality"]["rotation"]
    assert rotation["motions"] == 12
    assert rotation["fitted_deg"]["rms"] < 0.5 and rotation["cross_validated_deg"]["rms"] < 0.75
    assert np.allclose(gyro["model"]["scale"], 180 / np.pi, rtol=0.03)
    # 8 tilting motions for 9 terms: two would decide almost two each, so a smaller model.
    assert gyro["model"]["kind"] == "rotation-scale"
    assert Calibration.load(out).gyro.kind == "rotation-scale"
