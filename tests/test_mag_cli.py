"""The magnetometer through the command line: simulated truth, real layouts, bad input."""

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import calibrate_log as calibrate

from fieldcal.cli import run

FIELD_UT = 50.0


def simulated(tmp_path: Path, name: str, *options: str) -> tuple[Path, dict]:
    log, truth = tmp_path / f"{name}.csv", tmp_path / f"{name}.json"
    assert run(["simulate", "-o", str(log), "--truth", str(truth), "--mag", "--no-gyro",
                "--mag-soft-iron", "1.5,1,0.7", *options]) == 0
    return log, json.loads(truth.read_text(encoding="utf-8"))["mag"]


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_poses_with_an_accelerometer_give_the_aligned_truth(tmp_path, capsys):
    log, truth = simulated(tmp_path, "poses")
    status, out, _, doc = calibrate(log, capsys, "--field", str(FIELD_UT))
    assert status == 0 and "frame     the accelerometer's, from 14 pairs" in out
    mag = doc["sensors"]["mag"]
    assert mag["frame"] == "accel-platform" and mag["units"]["calibrated"] == "uT"
    m, m_true = np.array(mag["correction"]["matrix"]), np.array(truth["correction"]["matrix"])
    sigma = np.array(mag["uncertainty"]["matrix"])
    assert np.all(np.abs(m - m_true) < 4 * sigma) and np.abs(m - m_true).max() < 1e-3
    b, b_true = np.array(mag["correction"]["offset"]), np.array(truth["correction"]["offset"])
    assert np.all(np.abs(b - b_true) < 4 * np.array(mag["uncertainty"]["offset"]))
    assert mag["quality"]["dip"]["angle_deg"] == pytest.approx(truth["dip_deg"], abs=0.1)
    # apply: the calibrated field has the reference norm in every attitude
    corrected = tmp_path / "corrected.csv"
    assert run(["apply", str(log.with_suffix(".cal.json")), str(log), "-o", str(corrected)]) == 0
    header = corrected.read_text(encoding="utf-8").splitlines()[0].split(",")
    data = np.loadtxt(corrected, delimiter=",", skiprows=1)
    norm = np.linalg.norm(data[:, [header.index(c) for c in ("mx", "my", "mz")]], axis=1)
    assert np.median(np.abs(norm / FIELD_UT - 1)) < 0.01


def test_a_magnetometer_alone_is_symmetric_and_scaled_to_unit_norm(tmp_path, capsys):
    log, truth = simulated(tmp_path, "alone", "--no-accel", "--tumble")
    status, out, _, doc = calibrate(log, capsys)
    assert status == 0 and "not aligned: no accelerometer in the log" in out
    mag = doc["sensors"]["mag"]
    assert mag["frame"] == "symmetric" and mag["units"]["calibrated"] == "1"
    assert mag["reference_norm"] == 1.0
    m = np.array(mag["correction"]["matrix"])
    np.testing.assert_allclose(m, m.T, atol=1e-12)
    m_true = np.array(truth["symmetric_matrix"]) / truth["field_norm_uT"]  # to unit norm
    assert np.abs(m - m_true).max() < 0.002 * np.abs(m_true).max()


def rotation_deg(m: np.ndarray, m_true: np.ndarray) -> float:
    """Angle of the rotation between two calibration matrices (of any common scale)."""
    u, _, vt = np.linalg.svd(m @ np.linalg.inv(m_true))
    return float(np.degrees(np.arccos(np.clip((np.trace(u @ vt) - 1) / 2, -1, 1))))


def test_a_tumbling_log_whose_accel_cannot_be_calibrated_notes_it(tmp_path, capsys):
    log, truth = simulated(tmp_path, "tumble", "--tumble")
    status, out, err, doc = calibrate(log, capsys, "--field", str(FIELD_UT))
    assert status == 0 and set(doc["sensors"]) == {"mag"}
    assert "note      the accel was not calibrated: Pose coverage is insufficient" in out
    # Aligned all the same: gravity from a point-set fit of the accelerometer's quiet rows.
    assert "gravity from a point-set fit of" in err and "--points calibrates and keeps it" in err
    assert "  gravity   from a point-set fit of" in out  # the summary says it too
    mag = doc["sensors"]["mag"]
    assert mag["frame"] == "accel-platform"
    m_true = np.array(truth["correction"]["matrix"])
    assert rotation_deg(np.array(mag["correction"]["matrix"]), m_true) < 0.15
    assert mag["quality"]["dip"]["angle_deg"] == pytest.approx(truth["dip_deg"], abs=0.05)
    assert run(["calibrate", str(log), "--sensors", "accel,mag", "-o",
                str(tmp_path / "named.cal.json")]) == 3  # named: refused, not noted
    assert not (tmp_path / "named.cal.json").exists()


def test_a_headerless_point_set_reads_with_sensors_mag(tmp_path, capsys):
    log, truth = simulated(tmp_path, "points", "--no-accel", "--points", "400")
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    bare = tmp_path / "magneto.txt"
    np.savetxt(bare, data[:, -3:], fmt="%.6f", delimiter=" ")
    capsys.readouterr()
    assert run(["calibrate", str(bare), "-o", str(tmp_path / "bare.cal.json")]) == 2
    assert "--sensors mag" in one_error_line(capsys.readouterr().err)
    status, out, _, doc = calibrate(bare, capsys, "--sensors", "mag")
    assert status == 0 and "no header: the 3 columns read as mx, my, mz" in out
    assert doc["sensors"]["mag"]["quality"]["spread"]["fitted"] < 0.02


def test_the_field_from_a_place_and_a_date(tmp_path, capsys):
    geomag = pytest.importorskip("fieldcal.geomag")
    pytest.importorskip("pygeomag")
    import datetime

    log, _ = simulated(tmp_path, "place", "--no-accel", "--tumble")
    status, _, _, doc = calibrate(log, capsys, "--latitude", "48.1", "--longitude", "11.6",
                                  "--date", "2026-06-01")
    expected = geomag.reference_field(48.1, 11.6, 0.0, datetime.date(2026, 6, 1)).norm_uT
    assert status == 0 and doc["sensors"]["mag"]["reference_norm"] == pytest.approx(expected)
    assert "WMM" in doc["sensors"]["mag"]["reference"]
    for bad, match in [(["--date", "1.6.2026", "--latitude", "48", "--longitude", "11"],
                        "--date takes a date as YYYY-MM-DD"),
                       (["--longitude", "11"], "--longitude needs --latitude"),
                       (["--field", "-3"], "positive number of µT")]:
        status, _, err, _ = calibrate(log, capsys, *bad)
        assert status == 2 and match in one_error_line(err)


def _mag_only(tmp_path: Path, name: str, mag: np.ndarray) -> Path:
    path = tmp_path / f"{name}.csv"
    np.savetxt(path, mag, delimiter=",", header="mx,my,mz", comments="", fmt="%.6f")
    return path


def test_bad_magnetometer_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    rng = np.random.default_rng(4)
    u = rng.normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    planar = u.copy()
    planar[:, 2] = 0.0
    planar /= np.linalg.norm(planar, axis=1, keepdims=True)
    cases = {
        "few": (u[:10] * 40 + 5, 3),
        "plane": (planar * 40 + 5 + rng.normal(scale=0.1, size=planar.shape), 3),
        "still": (np.full((3000, 3), 12.5) + rng.normal(scale=1e-3, size=(3000, 3)), None),
    }
    for name, (values, expected) in cases.items():
        path = _mag_only(tmp_path, name, values)
        before = path.read_bytes()
        status, _, err, _ = calibrate(path, capsys, "--sensors", "mag")
        assert status in (2, 3) and (expected is None or status == expected), (name, err)
        one_error_line(err)
        assert path.read_bytes() == before and not path.with_suffix(".cal.json").exists()


def test_bursts_and_a_rail_are_dropped_and_named(tmp_path, capsys):
    log, truth = simulated(tmp_path, "bursts", "--no-accel", "--tumble", "--mag-bursts", "2",
                           "--mag-burst-field", "500")
    status, out, _, doc = calibrate(log, capsys)
    assert status == 0 and "dropped" in out
    dropped = doc["sensors"]["mag"]["quality"]["dropped"]
    assert dropped and all(span["reason"] for span in dropped)
    bursts = [(o["start_s"], o["end_s"]) for o in truth["outliers"]]
    assert all(any(a - 0.5 <= span["interval"][0] <= b + 0.5 for a, b in bursts)
               for span in dropped)
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    rail = np.quantile(data[:, 1], 0.9)
    data[:, 1] = np.minimum(data[:, 1], rail)  # the x axis saturates
    clipped = tmp_path / "clipped.csv"
    np.savetxt(clipped, data, delimiter=",", header="t,mx,my,mz", comments="", fmt="%.9g")
    status, out, _, doc = calibrate(clipped, capsys)
    assert status == 0 and "axis x" in out
    assert doc["sensors"]["mag"]["quality"]["spread"]["fitted"] < 0.02


def test_a_tumble_whose_accel_rows_cannot_be_fitted_aligns_on_their_raw_direction(
        tmp_path, capsys, monkeypatch):
    from fieldcal import points
    from fieldcal.errors import FitError

    def failing(*args, **kwargs):
        raise FitError("The rows do not lie on an ellipsoid.")

    log, truth = simulated(tmp_path, "tumble", "--tumble")
    monkeypatch.setattr(points, "calibrate_points", failing)
    status, _, err, doc = calibrate(log, capsys, "--field", str(FIELD_UT))
    assert status == 0
    assert ("gravity from the raw accelerometer's direction in" in err
            and "uncalibrated (a point-set fit of them failed: The rows do not lie" in err)
    # The raw direction is off by the accelerometer's bias/g (0.25-0.35 m/s²: 1.5-2°) and
    # scale errors; the rotation is still near the truth, but not as near as when fitted.
    angle = rotation_deg(np.array(doc["sensors"]["mag"]["correction"]["matrix"]),
                         np.array(truth["correction"]["matrix"]))
    assert 0.2 < angle < 3


def test_named_magnetometer_alone_is_not_aligned_to_an_accelerometer_it_was_not_given(
        tmp_path, capsys):
    log, _ = simulated(tmp_path, "tumble", "--tumble")
    status, out, _, doc = calibrate(log, capsys, "--sensors", "mag")
    assert status == 0 and doc["sensors"]["mag"]["frame"] == "symmetric"
    assert "not aligned: the accelerometer was not calibrated with it" in out


def test_inspect_shows_a_log_whose_magnetometer_cannot_be_fitted(tmp_path, capsys):
    log = tmp_path / "two.csv"
    assert run(["simulate", "--mag", "--poses", "random", "--n-poses", "2", "-o", str(log),
                "--truth", str(tmp_path / "two.json")]) == 0
    capsys.readouterr()
    assert run(["inspect", str(log)]) == 0  # what there is, not a refusal
    out = capsys.readouterr().out
    assert "2 static poses" in out
    assert ("note      the mag cannot be calibrated: The magnetometer samples lie in one "
            "plane") in out


def test_a_slow_log_calibrates_its_magnetometer_alone(tmp_path, capsys):
    # 1 Hz is too slow for static detection, which the magnetometer's fit does not need.
    rng = np.random.default_rng(7)
    u = rng.normal(size=(300, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    soft = np.array([[1.4, 0.05, 0.0], [0.05, 1.0, 0.02], [0.0, 0.02, 0.8]])
    mag = 0.5 * u @ soft.T + [0.1, -0.05, 0.2] + 1e-3 * rng.normal(size=(300, 3))
    accel = np.array([0.0, 0.0, 1.0]) + 0.01 * rng.normal(size=(300, 3))
    log = tmp_path / "slow.csv"
    table = np.column_stack([np.arange(300.0), accel, mag])
    np.savetxt(log, table, delimiter=",", header="t,ax,ay,az,mx,my,mz", comments="")
    status, out, err, doc = calibrate(log, capsys, "--sensors", "mag")
    assert status == 0, err
    assert doc is not None and set(doc["sensors"]) == {"mag"}
    assert doc["sensors"]["mag"]["quality"]["samples"] == 300


def test_a_flight_log_of_six_samples_is_refused_for_its_samples_not_its_rate(tmp_path, capsys):
    log = Path(__file__).parent / "data" / "px4_ulog" / "sample_log_small.ulg"
    status, _, err, _ = calibrate(log, capsys, "--sensors", "mag")
    line = one_error_line(err)
    assert status == 3 and "Hz" not in line
    assert line.startswith("error: A magnetometer fit needs at least 12 samples, got ")


def test_a_log_read_twice_warns_once(tmp_path, capsys):
    log = tmp_path / "bursty.csv"  # inspect reads it for the poses, then for the magnetometer
    assert run(["simulate", "--mag", "--bursty", "4", "-o", str(log),
                "--truth", str(tmp_path / "b.json")]) == 0
    capsys.readouterr()
    assert run(["inspect", str(log)]) == 0
    assert capsys.readouterr().err.count("time stamps come in bursts") == 1
