"""Classes of real logs (issue "Real recordings that fieldcal refuses or mishandles"), each
made by the simulator and run through the command line as a user would."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fieldcal.cli import run


def simulated(folder: Path, name: str, *options: str) -> tuple[Path, dict]:
    log, truth = folder / f"{name}.csv", folder / f"{name}.truth.json"
    assert run(["simulate", "-o", str(log), "--truth", str(truth), *options]) == 0
    return log, json.loads(truth.read_text(encoding="utf-8"))


def calibrated(log: Path, *options: str) -> dict:
    out = log.with_suffix(".cal.json")
    assert run(["calibrate", str(log), "-o", str(out), "-q", *options]) == 0
    return json.loads(out.read_text(encoding="utf-8"))["sensors"]["accel"]


def test_bursty_time_stamps_give_the_true_rate_and_a_warning(tmp_path, capsys):
    log, truth = simulated(tmp_path, "bursty", "--bursty", "8", "--rate", "99.4", "--seed", "3")
    stamps = np.loadtxt(log, delimiter=",", skiprows=1, usecols=0)
    assert np.median(np.diff(stamps)) == 0  # shared stamps: the median step says nothing
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "b.cal.json")]) == 0
    captured = capsys.readouterr()
    assert "(99.4" in captured.out and "Hz)" in captured.out
    assert "warning:" in captured.err and "bursts" in captured.err
    assert captured.err.count("warning:") == 1
    clean, _ = simulated(tmp_path, "clean", "--rate", "99.4", "--seed", "3")
    a, b = calibrated(log), calibrated(clean)
    assert a["quality"]["coverage"]["poses"] == b["quality"]["coverage"]["poses"] == 14
    assert np.allclose(a["model"]["scale"], truth["accel"]["model"]["scale"], rtol=2e-4)


def test_a_log_with_gaps_keeps_the_median_rate(tmp_path, capsys):
    log, _ = simulated(tmp_path, "gaps", "--seed", "4")
    lines = log.read_text(encoding="utf-8").splitlines()
    # Cut out two stretches of the log: its time stamps jump, the rate stays 100 Hz.
    kept = lines[:3000] + lines[3400:9000] + lines[9600:]
    log.write_text("\n".join(kept) + "\n", encoding="utf-8")
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "g.cal.json")]) == 0
    captured = capsys.readouterr()
    assert "(100 Hz)" in captured.out and "bursts" not in captured.err


@pytest.mark.parametrize("poses, expect_force", [("10", True), ("6", False)])
def test_force_is_suggested_only_where_it_can_help(tmp_path, capsys, poses, expect_force):
    log, _ = simulated(tmp_path, "few", "--poses", "random", "--n-poses", poses, "--hold", "4")
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "f.cal.json")]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert ("--force" in err) is expect_force
    if expect_force:
        assert run(["calibrate", str(log), "-o", str(tmp_path / "f.cal.json"), "--force",
                    "-q"]) == 0


def test_a_point_set_is_recognised_and_its_knocked_rows_named(tmp_path, capsys):
    log, truth = simulated(tmp_path, "points", "--points", "300", "--point-outliers", "5")
    knocked = np.flatnonzero(truth["outliers"])
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "p.cal.json")]) == 0
    out = capsys.readouterr().out
    assert "point set, every row one observation" in out
    assert f"295 of 300 rows used; 5 rejected: samples {', '.join(map(str, knocked))}" in out
    accel = json.loads((tmp_path / "p.cal.json").read_text(encoding="utf-8"))["sensors"]["accel"]
    error = np.array(accel["model"]["bias"]) - np.array(truth["accel"]["model"]["bias"])
    assert np.all(np.abs(error) < 4 * np.array(accel["uncertainty"]["bias"]))
    assert accel["intervals_unit"] == "samples" and len(accel["quality"]["dropped"]) == 5
    # Forced into held poses, the same file cannot be calibrated: said, not crashed.
    assert run(["calibrate", str(log), "-o", str(tmp_path / "q.cal.json"), "--no-points"]) == 3


def test_held_poses_without_time_stay_poses(tmp_path, capsys):
    example = Path(__file__).resolve().parents[1] / "examples" / "ck_acc_log" / "acc_log.csv"
    assert run(["inspect", str(example)]) == 0
    out = capsys.readouterr().out
    assert "171 static poses used" in out and "point set" not in out


def test_an_interval_of_one_sample_is_refused_in_one_line(tmp_path, capsys):
    example = Path(__file__).resolve().parents[1] / "examples" / "ck_acc_log" / "acc_log.csv"
    intervals = tmp_path / "one.csv"
    intervals.write_text("start,end\n3,3.5\n", encoding="utf-8")
    assert run(["calibrate", str(example), "--intervals", str(intervals), "-o",
                str(tmp_path / "o.cal.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "single sample" in err and "--points" in err


@pytest.mark.parametrize("factor, message", [(1e-150, "reads almost nothing"),
                                             (1.0, None)])
def test_tiny_values_and_one_huge_spike(tmp_path, capsys, factor, message):
    log, _ = simulated(tmp_path, "scaled", "--hold", "4")
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    data[:, 1:4] *= factor
    if message is None:
        data[2000, 1] = 1e20  # one corrupt reading: a spike, not a silent sensor
    np.savetxt(log, data, delimiter=",", header="t,ax,ay,az,gx,gy,gz", comments="")
    capsys.readouterr()
    status = run(["calibrate", str(log), "-o", str(tmp_path / "s.cal.json"), "-q"])
    err = capsys.readouterr().err
    assert "Traceback" not in err and "RuntimeWarning" not in err
    if message is None:
        assert status == 0 and "reads almost nothing" not in err
    else:
        assert status == 2 and message in err and err.count("\n") == 1


def test_force_is_not_suggested_for_faces_that_cannot_observe_the_angles(tmp_path, capsys):
    log, _ = simulated(tmp_path, "faces", "--poses", "faces", "--hold", "4")
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "f.cal.json"), "--model",
                "full"]) == 3
    err = capsys.readouterr().err
    assert "faces only" in err and "--model bias-scale" in err and "--force" not in err


def _summary(log: Path, capsys, *options: str) -> str:
    capsys.readouterr()
    assert run(["inspect", str(log), *options]) == 0
    return capsys.readouterr().out


def test_offset_binary_counts_are_judged_like_the_same_log_at_zero(tmp_path, capsys):
    common = ("--units", "counts", "--counts-per-g", "4096", "--quantum", "1", "--poses",
              "random", "--n-poses", "40", "--hold", "4", "--seed", "7")
    zero, _ = simulated(tmp_path, "zero", *common)
    offset, _ = simulated(tmp_path, "offset", *common, "--accel-offset", "32768")
    at_zero, at_offset = _summary(zero, capsys), _summary(offset, capsys)
    coverage = [line for line in at_zero.splitlines() if line.startswith("coverage")]
    assert coverage and coverage[0] in at_offset and "good" in coverage[0]
    a, b = calibrated(zero), calibrated(offset)
    cov_a, cov_b = a["quality"]["coverage"], b["quality"]["coverage"]
    assert cov_b["condition_number"] == pytest.approx(cov_a["condition_number"], rel=1e-9)
    assert {k: v for k, v in cov_a.items() if k != "condition_number"} == {
        k: v for k, v in cov_b.items() if k != "condition_number"}
    assert b["quality"]["cross_validated_weak_folds"] == 0
    assert b["quality"]["before"]["rms"] == pytest.approx(a["quality"]["before"]["rms"], rel=1e-6)
    assert np.allclose(np.array(b["model"]["bias"]) - 32768, a["model"]["bias"], atol=1e-6)


def test_a_gyro_in_offset_counts_gates_like_one_in_rad_s(tmp_path, capsys):
    rad, _ = simulated(tmp_path, "rad", "--creep", "2", "--hold", "6")
    counts, _ = simulated(tmp_path, "counts", "--creep", "2", "--hold", "6", "--gyro-units",
                          "counts", "--gyro-offset", "32768")
    in_rad, in_counts = _summary(rad, capsys), _summary(counts, capsys)
    assert "gyro counts (recognised)" in in_counts
    assert in_rad.splitlines()[2] == in_counts.splitlines()[2]  # the same poses and rejections
    # Told the counts are rad/s, the gate finds nothing still, and says which option to check.
    capsys.readouterr()
    status = run(["calibrate", str(counts), "-o", str(tmp_path / "c.cal.json"),
                  "--gyro-units", "rad/s"])
    captured = capsys.readouterr()
    assert status == 3 and "rejected by the gyro gate" in captured.err
    assert "--gyro-units" in captured.err and "Hold the device still" not in captured.err


def test_noisier_holds_are_used_with_their_own_noise(tmp_path, capsys):
    log, truth = simulated(tmp_path, "noisy", "--noisy", "3", "--noisy-factor", "2.5",
                           "--seed", "4")
    out = _summary(log, capsys, "--poses")
    assert "14 static poses used (3 noisier than the rest" in out
    assert out.count("own (noisier hold)") == 3
    accel = calibrated(log)
    error = np.array(accel["model"]["scale"]) - np.array(truth["accel"]["model"]["scale"])
    assert np.all(np.abs(error) < 4 * np.array(accel["uncertainty"]["scale"]))


def test_time_stamps_that_never_advance_or_a_slow_log(tmp_path, capsys):
    constant = tmp_path / "constant.csv"
    constant.write_text("t,ax,ay,az\n" + "".join(f"0,0,{i % 3 * 0.1},9.8\n" for i in range(50)),
                        encoding="utf-8")
    capsys.readouterr()
    assert run(["calibrate", str(constant), "-o", str(tmp_path / "c.cal.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not advance" in err
    slow, _ = simulated(tmp_path, "slow", "--rate", "1", "--hold", "30")
    assert run(["calibrate", str(slow), "-o", str(tmp_path / "s.cal.json")]) == 2
    err = capsys.readouterr().err
    assert "1 Hz if seconds" in err and "record at 5 Hz or more" in err


def test_advice_never_asks_for_an_orientation_the_log_holds_without_saying_why(tmp_path,
                                                                               capsys):
    log, truth = simulated(tmp_path, "creep", "--creep", "4", "--hold", "6", "--seed", "0")
    out = _summary(log, capsys)
    advice = [line for line in out.splitlines() if line.strip().startswith("advice:")]
    assert advice
    # An advised orientation that a creeping hold holds names that hold and the reason.
    from fieldcal.coverage import ADVICE_PREFIX, CANONICAL

    creeping = np.array(truth["directions"])[np.array(truth["creeping"], dtype=bool)]
    for line in advice:
        name = line.split("advice: ")[1].removeprefix(ADVICE_PREFIX).split(" (")[0]
        held = np.max(creeping @ CANONICAL[name]) > np.cos(np.radians(20))
        assert ("the log holds it at" in line and "not used: creep" in line) == held
    assert any("the log holds it" in line for line in advice)


def test_durations_are_refused_for_a_log_without_time(tmp_path, capsys):
    example = Path(__file__).resolve().parents[1] / "examples" / "ck_acc_log" / "acc_log.csv"
    capsys.readouterr()
    assert run(["inspect", str(example), "--min-pose", "50"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--min-pose are durations in seconds" in err
    assert "--rate" in err


def test_a_point_set_too_small_counts_rows(tmp_path, capsys):
    log, _ = simulated(tmp_path, "few", "--points", "8")
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "f.cal.json")]) == 3
    err = capsys.readouterr().err
    assert "only 8 rows" in err and "poses" not in err
