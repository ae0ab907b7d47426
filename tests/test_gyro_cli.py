"""The gyroscope through the command line: motions between the accelerometer's poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fieldcal.cli import run


def simulated(folder: Path, name: str, *options: str) -> tuple[Path, dict]:
    log, truth = folder / f"{name}.csv", folder / f"{name}.truth.json"
    assert run(["simulate", "-o", str(log), "--truth", str(truth), *options]) == 0
    return log, json.loads(truth.read_text(encoding="utf-8"))


def calibrate(log: Path, capsys, *options: str) -> tuple[int, str, str, dict | None]:
    out = log.with_suffix(".cal.json")
    capsys.readouterr()
    status = run(["calibrate", str(log), "-o", str(out), *options])
    captured = capsys.readouterr()
    doc = json.loads(out.read_text(encoding="utf-8")) if status == 0 else None
    return status, captured.out, captured.err, doc


def test_an_accel_and_gyro_log_calibrates_both(tmp_path, capsys):
    log, truth = simulated(tmp_path, "both", "--hold", "6", "--units", "counts",
                           "--gyro-units", "counts", "--gyro-offset", "32768")
    status, out, err, doc = calibrate(log, capsys, "--sensors", "accel")
    assert status == 0 and "gyro" not in doc["sensors"]
    status, out, err, doc = calibrate(log, capsys)  # every triad of the log by default
    assert status == 0 and "gyro      13 motions" in out
    gyro = doc["sensors"]["gyro"]
    assert gyro["units"]["calibrated"] == "rad/s" and gyro["quality"]["rotation"]["motions"] == 13
    m = np.array(gyro["correction"]["matrix"])
    m_true = np.array(truth["gyro"]["correction"]["matrix"])
    assert np.abs(m / m_true.diagonal()[:, None] - m_true / m_true.diagonal()[:, None]).max() < 1e-3
    assert np.allclose(gyro["correction"]["offset"], truth["gyro"]["correction"]["offset"],
                       rtol=0, atol=0.5)  # counts
    assert gyro["quality"]["rotation"]["fitted_deg"]["rms"] < 0.1
    # apply writes the gyro in rad/s: the still samples of the log read the Earth rate, about 0
    corrected = tmp_path / "corrected.csv"
    assert run(["apply", str(log.with_suffix(".cal.json")), str(log), "-o", str(corrected)]) == 0
    data = np.loadtxt(corrected, delimiter=",", skiprows=1)
    t = data[:, 0]
    still = np.zeros(len(t), dtype=bool)
    for a, b in truth["holds_s"]:
        still |= (t > a + 1) & (t < b - 1)
    assert np.all(np.abs(np.median(data[still, 4:7], axis=0)) < 2e-4)  # rad/s


def _clip_gyro(log: Path, limit_share: float) -> None:
    """Clip the gyro columns at a share of the log's largest rate: a sensor of that range."""
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    limit = limit_share * np.abs(data[:, 4:7]).max()
    data[:, 4:7] = np.clip(data[:, 4:7], -limit, limit)
    np.savetxt(log, data, delimiter=",", header="t,ax,ay,az,gx,gy,gz", comments="", fmt="%.9g")


def test_too_few_motions_are_refused_with_the_reason(tmp_path, capsys):
    # A gyro of too small a range: most motions saturate, too few are left.
    log, _ = simulated(tmp_path, "small", "--hold", "6")
    _clip_gyro(log, 0.2)
    status, out, err, _ = calibrate(log, capsys, "--sensors", "accel,gyro")
    assert status == 3 and err.count("\n") == 1 and "cannot determine the gyro" in err
    assert "Too few motions" in err


def test_a_log_without_time_cannot_calibrate_its_gyro(tmp_path, capsys):
    log, _ = simulated(tmp_path, "timed", "--hold", "6")
    lines = log.read_text(encoding="utf-8").splitlines()
    untimed = tmp_path / "untimed.csv"
    untimed.write_text("\n".join(",".join(line.split(",")[1:]) for line in lines) + "\n",
                       encoding="utf-8")
    status, out, err, _ = calibrate(untimed, capsys, "--sensors", "accel,gyro")
    assert status == 2 and "no time" in err and "--rate" in err


def test_a_motion_over_a_gap_is_skipped_and_said(tmp_path, capsys):
    log, truth = simulated(tmp_path, "gap", "--hold", "6")
    lines = log.read_text(encoding="utf-8").splitlines()
    (_, b), (c, _) = truth["holds_s"][3], truth["holds_s"][4]
    t = np.array([float(line.split(",")[0]) for line in lines[1:]])
    middle = (b + c) / 2
    keep = [0] + [i + 1 for i, v in enumerate(t) if not middle - 0.2 < v < middle + 0.2]
    log.write_text("\n".join(lines[i] for i in keep) + "\n", encoding="utf-8")
    status, out, err, doc = calibrate(log, capsys, "--sensors", "accel,gyro")
    assert status == 0 and "spans a gap in the time stamps" in out
    assert doc["sensors"]["gyro"]["quality"]["rotation"]["skipped"] == 1


def test_a_saturated_motion_is_skipped_and_said(tmp_path, capsys):
    # A range just under the fastest turn: that motion clips, the others do not.
    log, _ = simulated(tmp_path, "sat", "--hold", "6")
    _clip_gyro(log, 0.9)
    status, out, err, doc = calibrate(log, capsys, "--sensors", "accel,gyro")
    assert status == 0 and "sat on its range limit" in out
    rotation = doc["sensors"]["gyro"]["quality"]["rotation"]
    assert rotation["skipped"] >= 1 and rotation["motions"] + rotation["skipped"] == 13
    assert rotation["cross_validated_deg"]["rms"] < 0.1  # no clipped turn spoils the fit


def test_the_latitude_removes_the_vertical_earth_rate_and_the_rate_norm_is_judged(tmp_path,
                                                                                  capsys):
    log, truth = simulated(tmp_path, "earth", "--hold", "6")
    status, out, err, plain = calibrate(log, capsys, "--sensors", "accel,gyro")
    assert "rate-norm (Earth rate in the static poses): predicted scale 1σ" in out
    assert "cannot work for this gyro" in out  # a MEMS gyro: the motions are its method
    status, out, err, with_latitude = calibrate(log, capsys, "--latitude", "45",
                                                "--gravity", "9.80665", "--sensors", "accel,gyro")
    assert status == 0 and "vertical part removed from the bias at latitude 45°" in out
    true_bias = np.array(truth["gyro"]["bias_rad_s"])
    error = np.array(with_latitude["sensors"]["gyro"]["correction"]["offset"]) - true_bias
    sigma = np.array(with_latitude["sensors"]["gyro"]["uncertainty"]["bias"])
    # The horizontal Earth rate that stays is counted in the 1σ: the errors are within 3σ.
    assert np.all(np.abs(error) < 3 * sigma)
    assert np.all(sigma > np.array(plain["sensors"]["gyro"]["uncertainty"]["bias"]))
