"""fieldcal noise and fieldcal diff, end to end (docs/noise.md)."""

import dataclasses
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from fieldcal.calibration import Calibration
from fieldcal.cli import run
from fieldcal.simulate.noise import NoiseModel, StillTruth, write_still_csv

#: A gyro and an accelerometer whose three regions all show within 1000 s at 100 Hz.
GYRO = NoiseModel(white=1e-4, bias_instability=2e-5, random_walk=4e-5, flicker_band_s=(2.0, 50.0))
ACCEL = NoiseModel(white=1e-3, bias_instability=2e-4, random_walk=4e-4,
                   flicker_band_s=(2.0, 50.0))


def _still(folder: Path, samples: int = 100_000, name: str = "still.csv") -> Path:
    path = folder / name
    write_still_csv(path, StillTruth(rate_hz=100.0, samples=samples, accel=ACCEL, gyro=GYRO,
                                     accel_bias_m_s2=(0.1, -0.05, 0.2),
                                     gyro_bias_rad_s=(0.01, 0.0, -0.02)), seed=7)
    return path


@pytest.fixture(scope="module")
def still(tmp_path_factory) -> Path:
    return _still(tmp_path_factory.mktemp("still"))


def _error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def test_noise_writes_the_file_kalibr_and_page(still, tmp_path, capsys):
    fastjsonschema = pytest.importorskip("fastjsonschema")
    yaml = pytest.importorskip("yaml")
    out, kalibr, page = tmp_path / "n.json", tmp_path / "imu.yaml", tmp_path / "p.html"
    assert run(["noise", str(still), "-o", str(out), "--kalibr", str(kalibr),
                "--report", str(page), "--rostopic", "/imu/data"]) == 0
    shown = capsys.readouterr().out
    assert "white noise N" in shown and f"wrote     {kalibr}" in shown
    doc = json.loads(out.read_text())
    schema = json.loads(resources.files("fieldcal").joinpath("noise-1.json").read_text())
    fastjsonschema.compile(schema)(doc)
    gyro = doc["sensors"]["gyro"]
    assert gyro["units"] == {"samples": "rad/s", "white": "rad/s/sqrt(Hz)",
                             "bias_instability": "rad/s", "random_walk": "rad/s^2/sqrt(Hz)"}
    for axis in "xyz":
        white = gyro["axes"][axis]["white"]
        assert white["value"] == pytest.approx(GYRO.white, rel=0.02)
        assert white["low"] < white["value"] < white["high"]
    settings = yaml.safe_load(kalibr.read_text())
    assert settings["rostopic"] == "/imu/data" and settings["update_rate"] == pytest.approx(100)
    for key, sensor, kind in (("gyroscope_noise_density", "gyro", "white"),
                              ("gyroscope_random_walk", "gyro", "random_walk"),
                              ("accelerometer_noise_density", "accel", "white"),
                              ("accelerometer_random_walk", "accel", "random_walk")):
        worst = max(doc["sensors"][sensor]["axes"][a][kind]["value"] for a in "xyz")
        assert settings[key] == pytest.approx(worst, rel=1e-5), key
    assert "inflat" in kalibr.read_text()
    text = page.read_text()
    assert text.startswith("<!DOCTYPE html>") and text.count("<svg") == 2


def test_outputs_are_not_replaced_without_overwrite(still, tmp_path, capsys):
    out = tmp_path / "n.json"
    out.write_text("keep")
    assert run(["noise", str(still), "-o", str(out)]) == 2
    assert "already exists" in _error(capsys) and out.read_text() == "keep"
    assert run(["noise", str(still), "-o", str(out), "--overwrite", "-q"]) == 0
    assert json.loads(out.read_text())["fieldcal_noise"] == 1


def test_bad_input(tmp_path, capsys):
    assert run(["noise", str(tmp_path / "absent.csv")]) == 2
    assert "does not exist" in _error(capsys)
    untimed = tmp_path / "untimed.csv"
    untimed.write_text("gx,gy,gz\n" + "\n".join(f"{x},0.1,0.2" for x in
                                                np.random.default_rng(0).normal(size=300)))
    assert run(["noise", str(untimed), "-o", str(tmp_path / "u.json")]) == 2
    assert "--rate" in _error(capsys)
    assert run(["noise", str(untimed), "-o", str(tmp_path / "u.json"), "--rate", "100",
                "-q", "--gyro-units", "rad/s"]) == 0
    assert run(["diff", str(untimed), str(untimed)]) == 2
    _error(capsys)


def test_a_short_log_says_how_long_kalibr_needs(tmp_path, capsys):
    short = _still(tmp_path, samples=3_000, name="short.csv")
    code = run(["noise", str(short), "-o", str(tmp_path / "n.json"), "--kalibr",
                str(tmp_path / "imu.yaml")])
    assert code == 3
    assert "needs a record of at least" in _error(capsys)
    assert not (tmp_path / "n.json").exists() and not (tmp_path / "imu.yaml").exists()


def test_a_moving_log_is_refused_unless_forced(tmp_path, capsys):
    rows = 6_000
    t = np.arange(rows) / 100.0
    rng = np.random.default_rng(3)
    turn = 0.5 * np.sin(2 * np.pi * t / 6.0)  # rad/s: turned to and fro
    gyro = rng.normal(scale=1e-3, size=(rows, 3)) + np.column_stack([turn, 0 * t, 0 * t])
    log = tmp_path / "moving.csv"
    np.savetxt(log, np.column_stack([t, gyro]), delimiter=",", header="t,gx,gy,gz",
               comments="")
    out = tmp_path / "n.json"
    assert run(["noise", str(log), "-o", str(out), "--gyro-units", "rad/s"]) == 3
    assert "is not still" in _error(capsys) and not out.exists()
    assert run(["noise", str(log), "-o", str(out), "--gyro-units", "rad/s", "--force"]) == 0
    assert "warning: " in capsys.readouterr().err and out.exists()


@pytest.fixture(scope="module")
def two_calibrations(tmp_path_factory) -> tuple[Path, Path]:
    """Two calibrations of one simulated unit: its poses recorded twice (seeds 1 and 2).

    The accelerometer only: the simulated gyro's bias differs between such runs by 4-6 of
    its stated 1σ (the Earth rate the simulator adds is not in calibrate's bias σ), which
    diff rightly reports as significant."""
    folder = tmp_path_factory.mktemp("unit")
    paths = []
    for seed in (1, 2):
        log, cal = folder / f"log{seed}.csv", folder / f"run{seed}.cal.json"
        assert run(["simulate", "-o", str(log), "--truth", str(folder / f"t{seed}.json"),
                    "--seed", str(seed), "--no-gyro"]) == 0
        assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
        paths.append(cal)
    return paths[0], paths[1]


def test_noise_applies_a_calibration(still, two_calibrations, tmp_path, capsys):
    cal = two_calibrations[0]
    out = tmp_path / "n.json"
    assert run(["noise", str(still), "-o", str(out), "--cal", str(cal), "-q"]) == 0
    accel = json.loads(out.read_text())["sensors"]["accel"]
    assert accel["units_from"] == f"calibrated with {cal.name}"
    # Calibrated = M (raw − b): each axis's white noise is its row of M's norm times the raw's.
    rows = np.linalg.norm(Calibration.load(cal).accel.matrix, axis=1)
    for axis, row in zip("xyz", rows, strict=True):
        value = accel["axes"][axis]["white"]["value"]
        assert value == pytest.approx(ACCEL.white * row, rel=0.02)


def test_diff_of_one_unit_finds_no_significant_change(two_calibrations, capsys):
    a, b = two_calibrations
    capsys.readouterr()
    assert run(["diff", str(a), str(b), "--fail-on-change"]) == 0
    out = capsys.readouterr().out
    assert "no significant change" in out and "3σ" in out


def test_diff_names_a_shifted_bias_in_sigma(two_calibrations, tmp_path, capsys):
    a, b = two_calibrations
    cal = Calibration.load(b)
    accel = cal.accel
    shift = 6 * accel.sigma[0]
    model = dataclasses.replace(accel.model, bias=accel.model.bias + [shift, 0.0, 0.0])
    shifted = tmp_path / "shifted.cal.json"
    Calibration(sensors={**cal.sensors, "accel": dataclasses.replace(accel, model=model)},
                source=cal.source).save(shifted)
    capsys.readouterr()
    assert run(["diff", str(a), str(shifted)]) == 0
    out = capsys.readouterr().out
    verdict = next(line for line in out.splitlines() if line.startswith("verdict"))
    assert "changed: 1 of" in verdict and "accel bx" in verdict
    combined = float(np.hypot(Calibration.load(a).accel.sigma[0], accel.sigma[0]))
    before = Calibration.load(a).accel.model.bias[0]
    expected = (accel.model.bias[0] + shift - before) / combined
    assert f"({expected:+.1f}σ)" in verdict
    assert run(["diff", str(a), str(shifted), "--fail-on-change"]) == 4


def test_diff_help_states_the_exit_code(capsys):
    assert run(["diff", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--fail-on-change" in text and "4" in text and "3σ" in text


def test_registering_the_commands_keeps_start_up_light():
    """fieldcal --help imports no numpy: noisecli imports its heavy modules in the commands."""
    import subprocess
    import sys

    code = "import sys, fieldcal.cli; sys.exit('numpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
