"""The gyroscope through the command line: motions between the accelerometer's poses."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import calibrate_log as calibrate

from fieldcal.calibration import Calibration
from fieldcal.cli import run


def simulated(folder: Path, name: str, *options: str) -> tuple[Path, dict]:
    log, truth = folder / f"{name}.csv", folder / f"{name}.truth.json"
    assert run(["simulate", "-o", str(log), "--truth", str(truth), *options]) == 0
    return log, json.loads(truth.read_text(encoding="utf-8"))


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
    assert gyro["quality"]["rate_table"] is None  # from the motions, not a rate table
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


# -- the rate table: static attitudes, turning at a known rate about the vertical -----------------
EARTH_RATE_RAD_S = 7.292115e-5


def _rotvec(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    angle = float(np.linalg.norm(v))
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / max(angle, 1e-300)
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def rate_table_log(path: Path, *, rate_deg_s: float, gyro_noise_rad_s: float, seed: int,
                   n_poses: int = 14, latitude_deg: float = 45.0, rate_hz: float = 50.0,
                   hold_s: float | None = None) -> dict[str, np.ndarray]:
    """A log in rad/s and m/s² of attitudes held for ``hold_s`` each (default one whole turn of
    the table: the horizontal Earth rate averages out), joined by 2 s re-mountings; returns the
    gyro truth (raw = D·ω + b, D in the accelerometer's frame)."""
    rng = np.random.default_rng(seed)
    c = np.eye(3)
    c[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = np.radians(rng.uniform(-0.5, 0.5, 6))
    d = np.diag(1 + rng.normal(0, 0.01, 3)) @ c
    bias = rng.uniform(-0.02, 0.02, 3)
    rate = math.radians(rate_deg_s)
    lat = math.radians(latitude_deg)
    earth = EARTH_RATE_RAD_S * np.array([0.0, math.cos(lat), math.sin(lat)])
    attitudes = [_rotvec(rng.normal(size=3) * 2.0) for _ in range(n_poses)]  # platform → world
    g = np.array([0.0, 0.0, 9.80665])
    hold = 2 * math.pi / abs(rate) if hold_s is None else hold_s
    pieces, t0 = [], 0.0
    for k, r0 in enumerate(attitudes):
        t = np.arange(0.0, hold, 1 / rate_hz)
        cz, sz = np.cos(rate * t), np.sin(rate * t)
        # The table's own frame turns by rate·t about world z: Earth rate seen from it, then the
        # platform mounted at r0 on it.
        on_table = np.column_stack([cz * earth[0] + sz * earth[1], -sz * earth[0] + cz * earth[1],
                                    np.full_like(t, earth[2] + rate)])
        omega = on_table @ r0
        accel = np.tile(r0.T @ g, (len(t), 1)) + 0.01 * rng.standard_normal((len(t), 3))
        pieces.append((t0 + t, accel, omega))
        t0 += hold
        if k + 1 < n_poses:
            # Re-mounting: the specific force swings to the next attitude over 2 s.
            s = np.arange(0.0, 2.0, 1 / rate_hz)
            w = (0.5 - 0.5 * np.cos(math.pi * s / 2.0))[:, None]
            swing = (1 - w) * (r0.T @ g) + w * (attitudes[k + 1].T @ g)
            swing *= 9.80665 / np.linalg.norm(swing, axis=1, keepdims=True)
            pieces.append((t0 + s, swing, np.tile([0.0, 0.0, 0.5], (len(s), 1))))
            t0 += 2.0
    t = np.concatenate([p[0] for p in pieces])
    accel = np.concatenate([p[1] for p in pieces])
    gyro = (np.concatenate([p[2] for p in pieces]) @ d.T + bias
            + gyro_noise_rad_s * rng.standard_normal((len(t), 3)))
    np.savetxt(path, np.column_stack([t, accel, gyro]), delimiter=",",
               header="t,ax,ay,az,gx,gy,gz", comments="", fmt="%.12g")
    return {"d": d, "bias": bias}


def test_a_rate_table_calibrates_the_gyro_from_its_rate_norm(tmp_path, capsys):
    log = tmp_path / "table.csv"
    truth = rate_table_log(log, rate_deg_s=20.0, gyro_noise_rad_s=2e-4, seed=1)
    status, out, err, doc = calibrate(log, capsys, "--rate-table", "20", "--latitude", "45",
                                      "--gravity", "9.80665", "--gyro-units", "rad/s")
    assert status == 0, err
    assert "gyro      rate table at 20.00" in out and "rate norm error [rad/s]: fitted" in out
    gyro = doc["sensors"]["gyro"]
    assert gyro["quality"]["rotation"]["motions"] == 0
    d = truth["d"]
    scale = np.array(gyro["model"]["scale"])
    scale_sigma = np.array(gyro["uncertainty"]["scale"])
    terms = ("xy", "xz", "yx", "yz", "zx", "zy")
    mis = np.array([gyro["model"]["misalignment"][k] for k in terms])
    mis_sigma = np.array([gyro["uncertainty"]["misalignment"][k] for k in terms])
    true_mis = (d / d.diagonal()[:, None])[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]]
    offset = np.array(gyro["correction"]["offset"])
    bias_sigma = np.array(gyro["uncertainty"]["bias"])
    # 14 attitudes, 18 s each at 50 Hz, 2e-4 rad/s per sample against 0.35 rad/s: scale to
    # ~1e-5, errors within 4σ of the reported 1σ.
    assert np.all(np.abs(scale - d.diagonal()) < 4 * scale_sigma)
    assert np.all(scale_sigma < 1e-4)
    assert np.all(np.abs(mis - true_mis) < 4 * mis_sigma)
    assert np.all(mis_sigma < math.radians(0.01))
    assert np.all(np.abs(offset - truth["bias"]) < 4 * bias_sigma)
    # The file's M maps the raw gyro of a pose to the table rate along its 'up'.
    m = np.array(gyro["correction"]["matrix"])
    assert np.allclose(m @ d, np.eye(3), atol=1e-4)
    # What a user needs to trust it: the norm fit judged, fitted and on held-out attitudes,
    # against what the noise predicted.
    table = gyro["quality"]["rate_table"]
    assert table["rate_deg_s"] == 20.0 and table["poses"] == 14
    assert table["samples"] > 14 * 15 * 50  # ~18 s of still samples at 50 Hz per attitude
    reference = table["reference_rad_s"]
    assert abs(reference - math.radians(20.0)) < 2 * EARTH_RATE_RAD_S  # plus the vertical
    fitted, held_out = table["norm_error_rad_s"]["fitted"], table["norm_error_rad_s"][
        "cross_validated"]
    # 2e-4 rad/s per sample over ~900 samples: each attitude's mean to ~7e-6 rad/s.
    assert 1e-6 < fitted["rms"] < 2e-5 and fitted["rms"] <= held_out["rms"] < 4e-5
    assert table["spread"]["fitted"] == pytest.approx(fitted["rms"] / reference)
    assert table["spread"]["cross_validated"] == pytest.approx(held_out["rms"] / reference)
    assert table["frame_error_deg"]["max_abs"] < 0.03 and 0.3 < table["birge_ratio"] < 3
    predicted = np.array(table["predicted"]["scale_sigma"])
    assert np.all(predicted < 1e-4) and table["predicted"]["noise_to_rate"] < 1e-3
    # The noise explains the norm errors: the reported 1σ is the predicted one.
    assert not table["inflated"] and np.allclose(scale_sigma / scale, predicted, rtol=0.05)
    loaded = Calibration.load(log.with_suffix(".cal.json")).sensors["gyro"]
    assert loaded.rate_table is not None and loaded.rate_table.poses == 14
    assert loaded.rate_table.to_dict() == table
    assert "encountered" not in err  # no numpy warning leaks out
    # The same table in offset-binary counts (no nominal unit): the same scale, in counts.
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    data[:, 4:7] = np.round(data[:, 4:7] * 3752.0 + 32768)
    counts = tmp_path / "counts.csv"
    np.savetxt(counts, data, delimiter=",", header="t,ax,ay,az,gx,gy,gz", comments="",
               fmt="%.12g")
    status, out, err, doc = calibrate(counts, capsys, "--rate-table", "20", "--latitude", "45",
                                      "--gravity", "9.80665", "--gyro-units", "counts")
    assert status == 0, err
    in_counts = doc["sensors"]["gyro"]
    assert np.all(np.abs(np.array(in_counts["model"]["scale"]) - 3752.0 * d.diagonal())
                  < 4 * np.array(in_counts["uncertainty"]["scale"]))
    assert np.allclose(in_counts["model"]["scale"], 3752.0 * scale, rtol=1e-3)


def test_a_rate_table_too_slow_for_the_gyro_noise_is_refused_with_the_figure(tmp_path, capsys):
    log = tmp_path / "slow.csv"
    # A consumer MEMS gyro (0.005 rad/s per sample at 100 Hz) held 20 s per attitude on a table
    # turning at 0.1 °/s: each pose mean is 6 % of the rate.
    rate_table_log(log, rate_deg_s=0.1, gyro_noise_rad_s=0.005, seed=2, n_poses=14,
                   rate_hz=100.0, hold_s=20.0)
    before = log.read_bytes()
    status, out, err, _ = calibrate(log, capsys, "--rate-table", "0.1", "--gyro-units", "rad/s")
    line = err.splitlines()[-1]  # after the accelerometer's coverage warning
    assert status == 3 and line.startswith("error: The rate-norm gyro calibration cannot work "
                                           "on these 14 poses: predicted scale 1σ")
    assert "(ratio 0.068); hold each attitude longer, or turn the table faster." in line
    assert "Traceback" not in err and log.read_bytes() == before
    assert not log.with_suffix(".cal.json").exists()


def test_a_rate_table_needs_a_rate(tmp_path, capsys):
    log = tmp_path / "zero.csv"
    rate_table_log(log, rate_deg_s=30.0, gyro_noise_rad_s=1e-3, seed=3, n_poses=10)
    status, out, err, _ = calibrate(log, capsys, "--rate-table", "0")
    assert status == 2 and err.count("\n") == 1 and "--rate-table must be" in err
    status, out, err, _ = calibrate(log, capsys, "--rate-table", "30", "--sensors", "accel")
    assert status == 2 and "--rate-table calibrates the gyro" in err


def test_a_gyro_in_deg_s_declared_as_rad_s_is_refused_in_one_line(tmp_path, capsys):
    log, truth = simulated(tmp_path, "deg", "--hold", "6", "--gyro-units", "deg/s")
    before = log.read_bytes()
    status, out, err, _ = calibrate(log, capsys, "--sensors", "accel,gyro", "--gyro-units",
                                    "rad/s")
    assert status == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("error: The gyro was read as rad/s, but its motions give 57.3 raw "
                          "units per rad/s (rad/s gives 1), as deg/s would: check --gyro-units.")
    assert log.read_bytes() == before and not log.with_suffix(".cal.json").exists()
    # Read as what it is, the same log calibrates.
    status, out, err, doc = calibrate(log, capsys, "--sensors", "accel,gyro", "--gyro-units",
                                      "deg/s")
    assert status == 0 and abs(np.mean(doc["sensors"]["gyro"]["model"]["scale"])
                               - 180 / math.pi) < 0.05 * 180 / math.pi


def test_a_log_with_no_motions_between_its_poses_is_refused_in_one_line(tmp_path, capsys):
    # The logger paused while the device was turned: every motion spans a gap in the stamps.
    log, truth = simulated(tmp_path, "paused", "--hold", "6")
    lines = log.read_text(encoding="utf-8").splitlines()
    t = np.array([float(line.split(",")[0]) for line in lines[1:]])
    held = np.zeros(len(t), dtype=bool)
    for a, b in truth["holds_s"]:
        held |= (t >= a) & (t <= b)
    log.write_text("\n".join([lines[0]] + [line for line, keep in zip(lines[1:], held,
                                                                        strict=True) if keep])
                   + "\n", encoding="utf-8")
    before = log.read_bytes()
    status, out, err, _ = calibrate(log, capsys, "--sensors", "accel,gyro")
    assert status == 3 and err.count("\n") == 1 and "Traceback" not in err
    assert "cannot determine the gyro" in err and "Too few motions: 0" in err
    assert "13 not used (motion 1 (" in err and "spans a gap in the time stamps" in err
    assert log.read_bytes() == before and not log.with_suffix(".cal.json").exists()
