"""The g-sensitive gyro through the command line: simulate, calibrate, the file, apply, export."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import calibrate_log as calibrate

from fieldcal import export
from fieldcal.calibration import Calibration
from fieldcal.cli import run
from fieldcal.errors import FieldcalWarning
from fieldcal.export import ExportRefused

#: Up to 0.06 °/s per g, rad/s per m/s², row by row (as tests/test_gyro_gsens.py's G_TRUE).
G_DEG_S_PER_G = (0.05, 0.01, -0.02, -0.01, 0.06, 0.015, 0.02, -0.01, -0.04)
G_OPTION = ",".join(f"{math.radians(x) / 9.80665:.9g}" for x in G_DEG_S_PER_G)


def simulated(folder: Path, name: str, *options: str) -> tuple[Path, dict]:
    log, truth = folder / f"{name}.csv", folder / f"{name}.truth.json"
    assert run(["simulate", "-o", str(log), "--truth", str(truth), "--hold", "4",
                "--poses", "random", "--n-poses", "31", *options]) == 0
    return log, json.loads(truth.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def sensitive(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gsens")
    log, truth = simulated(folder, "sensitive", "--gyro-g-sensitivity", G_OPTION)
    return folder, log, truth


def test_the_simulator_writes_the_g_sensitivity_in_its_truth(sensitive):
    _, _, truth = sensitive
    assert np.allclose(np.ravel(truth["gyro"]["g_sensitivity"]),
                       [float(x) for x in G_OPTION.split(",")])
    assert "gyro_g_sensitivity" in truth["config"]


def test_a_g_sensitive_gyro_calibrates_with_g_in_its_file(sensitive, capsys):
    folder, log, truth = sensitive
    status, out, _, doc = calibrate(log, capsys, "--sensors", "accel,gyro", "--latitude", "45")
    assert status == 0, out
    assert "calibrated = M (raw - b) - G f" in out and "°/s per g" in out
    record = doc["sensors"]["gyro"]["g_sensitivity"]
    assert record["chosen"] is True and record["units"] == "rad/s per m/s^2"
    z = (np.array(record["matrix"]) - np.array(truth["gyro"]["g_sensitivity"])) / np.array(
        record["sigma"])
    assert np.all(np.abs(z) < 4), z
    back = Calibration.from_dict(doc).gyro.g_sensitivity
    assert back is not None and back.chosen
    assert np.array_equal(back.matrix, record["matrix"])
    # The holds about the model with G: 31 holds less its 12 terms, and no 1σ scaled (the
    # joint fit's come from its residuals); a clean simulated gyro's scatter is its noise.
    holds = doc["sensors"]["gyro"]["quality"]["holds"]
    assert holds["dof"] == 3 * 31 - 12 and holds["bias_scaled"] is False
    assert 0.7 < holds["birge_ratio"] < 1.3
    assert "scale up" not in out and "scaled up" not in out


def test_a_gyro_without_g_sensitivity_keeps_its_file(tmp_path, capsys):
    log, truth = simulated(tmp_path, "plain")
    assert "g_sensitivity" not in truth["gyro"] and "gyro_g_sensitivity" not in truth["config"]
    status, out, _, doc = calibrate(log, capsys, "--sensors", "accel,gyro", "--latitude", "45")
    assert status == 0 and "g_sensitivity" not in doc["sensors"]["gyro"]
    assert "g-sens" not in out and "- G f" not in out


def test_apply_takes_g_f_off_the_gyro_and_warns_without_the_accelerometer(sensitive, capsys):
    folder, log, _ = sensitive
    cal_path = log.with_suffix(".cal.json")
    if not cal_path.exists():
        calibrate(log, capsys, "--sensors", "accel,gyro", "--latitude", "45")
    cal = Calibration.from_dict(json.loads(cal_path.read_text(encoding="utf-8")))
    out = folder / "applied.csv"
    assert run(["apply", str(cal_path), str(log), "-o", str(out), "--overwrite"]) == 0
    raw = np.loadtxt(log, delimiter=",", skiprows=1)
    applied = np.loadtxt(out, delimiter=",", skiprows=1)
    force = cal.accel.apply(raw[:, 1:4])
    g = cal.gyro.g_sensitivity
    assert g is not None
    expected = cal.gyro.apply(raw[:, 4:7], without_g=True) - force @ g.matrix.T
    assert np.allclose(applied[:, 4:7], expected, rtol=0, atol=1e-12)
    # Without the accelerometer's columns: a warning, and the gyro without G.
    gyro_only = folder / "gyro_only.csv"
    np.savetxt(gyro_only, raw[:, [0, 4, 5, 6]], delimiter=",", header="t,gx,gy,gz",
               comments="", fmt="%.17g")
    out2 = folder / "applied_gyro.csv"
    capsys.readouterr()
    assert run(["apply", str(cal_path), str(gyro_only), "-o", str(out2), "--overwrite"]) == 0
    assert "g-sensitivity needs the accelerometer" in capsys.readouterr().err
    alone = np.loadtxt(out2, delimiter=",", skiprows=1)
    assert np.allclose(alone[:, 1:4], cal.gyro.apply(raw[:, 4:7], without_g=True), rtol=0,
                       atol=1e-12)


def test_the_api_warns_when_a_chosen_g_is_applied_without_the_specific_force():
    from fieldcal.calibration import GyroGSensitivity, GyroResult, RotationQuality

    g = np.array(G_DEG_S_PER_G).reshape(3, 3) * math.radians(1) / 9.80665
    fields = dict(correction=0.01 * np.eye(3), offset=np.ones(3), units="counts",
                  scale=100 * np.ones(3), scale_sigma=np.zeros(3), misalignment=np.zeros(6),
                  misalignment_sigma=np.zeros(6), bias_sigma=np.zeros(3),
                  correction_covariance=np.zeros((9, 9)),
                  rotation=RotationQuality(fitted=None, cross_validated=None, motions=0))
    raw, force = np.array([[11.0, 1.0, -9.0]]), np.array([[0.0, 0.0, 9.80665]])
    plain = 0.01 * (raw - 1.0)
    sensitive = GyroResult(**fields, g_sensitivity=GyroGSensitivity(matrix=g,
                                                                     sigma=np.zeros((3, 3))))
    with pytest.warns(FieldcalWarning, match="g-sensitivity needs the calibrated accelerometer"):
        alone = sensitive.apply(raw)
    assert np.array_equal(alone, plain)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.allclose(sensitive.apply(raw, force), plain - force @ g.T, rtol=0, atol=1e-15)
        assert np.array_equal(sensitive.apply(raw, without_g=True), plain)
        # Not chosen, or no G at all: nothing to warn about.
        unchosen = GyroResult(**fields, g_sensitivity=GyroGSensitivity(
            matrix=g, sigma=np.zeros((3, 3)), chosen=False))
        assert np.array_equal(unchosen.apply(raw), plain)
        assert np.array_equal(GyroResult(**fields).apply(raw), plain)


def test_exports_carry_g_where_their_form_allows_and_drop_it_otherwise(sensitive, capsys):
    _, log, _ = sensitive
    cal_path = log.with_suffix(".cal.json")
    if not cal_path.exists():
        calibrate(log, capsys, "--sensors", "accel,gyro", "--latitude", "45")
    doc = Calibration.from_dict(json.loads(cal_path.read_text(encoding="utf-8")))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        header = export.export(doc, "c-header").files[""]
        assert "FIELDCAL_GYRO_G[3][3]" in header
        assert "g_sensitivity" in export.export(doc, "json").files[""]
    for fmt in ("fusion", "imu_tk"):
        with pytest.warns(FieldcalWarning, match="g-sensitivity G"):
            done = export.export(doc, fmt)
        assert any("g-sensitivity" in d.what for d in done.dropped)
        with pytest.raises(ExportRefused, match="g-sensitivity"):
            export.export(doc, fmt, strict=True)
