"""The temperature terms: the fit, the reading of a temperature, calibrate, apply, --unit."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal import api, cli, static, thermalfit
from fieldcal.calibration import Calibration, calfile
from fieldcal.calibration.thermal import ThermalTerms
from fieldcal.errors import InputError
from fieldcal.model import ModelKind
from fieldcal.recording import Recording, chain
from fieldcal.simulate import SimConfig, simulate, write_csv

ACCEL_SLOPE = (0.01, -0.02, 0.005)
GYRO_SLOPE = (1e-4, 0.0, -2e-4)
RAMP = SimConfig(poses="random", n_poses=30, hold_s=4.0, temperature_c=(10.0, 50.0),
                 accel_temp_bias=(*ACCEL_SLOPE, *[0.0] * 6),
                 gyro_temp_bias_rad_s=(*GYRO_SLOPE, *[0.0] * 6))


def recording_of(sim, temperature: bool = True) -> Recording:
    return Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                 units={"accel": sim.config.accel_units,
                                        "gyro": sim.config.gyro_units},
                                 temperature_c=sim.temperature_c if temperature else None)


def quiet_calibrate(data, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return api.calibrate(data, **options)


def write(sim, path: Path) -> Path:
    with path.open("w", encoding="utf-8") as stream:
        write_csv(sim, stream)
    return path


# -- the fit -----------------------------------------------------------------------------------
def synthetic_poses(rng: np.random.Generator, slope: np.ndarray, poses: int = 40,
                    sigma: float = 3e-4):
    """Pose means of a unit-scale accelerometer whose bias moves with T, and their noise."""
    ups = rng.standard_normal((poses, 3))
    ups /= np.linalg.norm(ups, axis=1)[:, None]
    temps = np.linspace(10.0, 50.0, poses)
    bias = np.array([0.2, -0.1, 0.3])
    means = 9.80665 * ups + bias + np.outer(temps - 30.0, slope)
    means += sigma * rng.standard_normal(means.shape)
    return means, np.full((poses, 3), sigma**2), temps


def test_the_accelerometer_s_slopes_are_recovered_within_their_1_sigma():
    """Over 40 seeds the slopes' z-scores have a mean square near 1 (honest 1σ)."""
    slope = np.array(ACCEL_SLOPE)
    z, orders = [], []
    for seed in range(40):
        means, variance, temps = synthetic_poses(np.random.default_rng(seed), slope)
        plain = thermalfit.normfit.fit(means, variance, 9.80665, cross_validate=False)
        fit = thermalfit.fit_accel(plain.model, means, variance, temps, 9.80665,
                                   ModelKind.FULL)
        assert fit.order >= 1 and fit.reference_c == pytest.approx(30.0)
        orders.append(fit.order)
        # c₁ is the slope at T_ref whatever the order: with a spurious c₂ its 1σ grows.
        z += ((fit.bias[1] - slope) / fit.bias_sigma[1]).tolist()
    assert 0.5 < np.mean(np.square(z)) < 2.0
    # A higher order than the truth's by the AICc margin of 2 on 3 terms: a few % of seeds.
    assert orders.count(1) >= 34


def test_no_dependence_chooses_order_0_and_a_quadratic_is_found():
    rng = np.random.default_rng(5)
    means, variance, temps = synthetic_poses(rng, np.zeros(3))
    plain = thermalfit.normfit.fit(means, variance, 9.80665, cross_validate=False)
    assert thermalfit.fit_accel(plain.model, means, variance, temps, 9.80665,
                                ModelKind.FULL).order == 0
    curved = means + np.outer((temps - 30.0) ** 2, [2e-4, 0.0, -1e-4])
    plain = thermalfit.normfit.fit(curved, variance, 9.80665, cross_validate=False)
    fit = thermalfit.fit_accel(plain.model, curved, variance, temps, 9.80665, ModelKind.FULL)
    assert fit.order == 2
    assert np.allclose(fit.bias[2], [2e-4, 0.0, -1e-4], atol=5 * fit.bias_sigma[2].max())


def test_a_scale_that_moves_with_temperature_is_chosen_and_recovered():
    rng = np.random.default_rng(8)
    means, variance, temps = synthetic_poses(rng, np.zeros(3), poses=60)
    growth = 1 + np.outer(temps - 30.0, [5e-4, -3e-4, 0.0])
    bias = np.array([0.2, -0.1, 0.3])
    means = bias + (means - bias) * growth
    plain = thermalfit.normfit.fit(means, variance, 9.80665, cross_validate=False)
    fit = thermalfit.fit_accel(plain.model, means, variance, temps, 9.80665, ModelKind.FULL)
    assert fit.scale is not None and fit.scale_sigma is not None
    assert np.all(np.abs(fit.scale - [5e-4, -3e-4, 0.0]) < 4 * fit.scale_sigma)


@settings(max_examples=30, deadline=None)
@given(st.floats(-1e-3, 1e-3), st.floats(-5e-5, 5e-5), st.floats(5.0, 40.0))
def test_the_gyro_s_polynomial_is_exact_on_noise_free_holds(c1, c2, span):
    temps = np.linspace(20.0, 20.0 + span, 12)
    tau = temps - (20.0 + span / 2)
    means = np.array([1e-3, -2e-3, 5e-4]) + np.outer(tau, [c1, 0, -c1]) + np.outer(tau**2,
                                                                                  [0, c2, 0])
    means += 1e-9 * np.random.default_rng(0).standard_normal(means.shape)
    fit = thermalfit.fit_bias(means, np.full(means.shape, 1e-18), temps)
    if fit.order:
        assert np.allclose(fit.bias[1], [c1, 0, -c1], atol=1e-8)
    assert fit.range_c == (20.0, 20.0 + span)


FLAT = dataclasses.replace(RAMP, n_poses=40, hold_s=10.0, accel_temp_bias=(0.0,) * 9,
                           gyro_temp_bias_rad_s=(0.0,) * 9)


@pytest.mark.parametrize("seed", [6, 15, 17, 18])
def test_a_gyro_without_a_dependence_chooses_no_terms_despite_the_earth_rate(seed):
    # Seeds whose turning Earth rate passed for a slope before the holds' serial correlation
    # and own noise were counted (bench/thermal.py's "no dependence" logs: 6 of 24 then).
    sim = simulate(FLAT, np.random.default_rng(seed))
    cal = quiet_calibrate(recording_of(sim))
    assert cal.sensors["gyro"].thermal is None
    assert cal.sensors["accel"].thermal is None


def test_the_information_criterion_is_hurvich_and_tsai_s():
    assert thermalfit.information_criterion(4.0, 10, 2) == pytest.approx(
        10 * math.log(0.4) + 6 + 2 * 3 * 4 / 6)
    assert thermalfit.information_criterion(1.0, 4, 2) == math.inf


# -- reading a temperature ---------------------------------------------------------------------
@pytest.mark.parametrize(("name", "unit", "kind"), [
    ("temp", "auto", "assumed"), ("temperature", "auto", "assumed"), ("temp_c", "C", "stated"),
    ("Temperature (°C)", "C", "stated"), ("imu_temp_f", "F", "stated")])
def test_a_csv_s_temperature_column_is_read_in_celsius(tmp_path, name, unit, kind):
    from fieldcal.io import csv

    path = tmp_path / "log.csv"
    path.write_text(f"t,ax,ay,az,{name}\n0,0,0,9.8,77\n0.01,0,0,9.8,77\n", encoding="utf-8")
    rec = csv.read(path)
    assert rec.temperature == kind
    temp = next(iter(rec.chunks())).temperature
    assert temp is not None
    assert temp[0] == pytest.approx(25.0 if unit == "F" else 77.0)
    assert not any("not read" in note for note in rec.notes)


def test_two_temperature_columns_are_neither_read(tmp_path):
    from fieldcal.io import csv

    path = tmp_path / "log.csv"
    path.write_text("t,ax,ay,az,temp,temperature\n0,0,0,9.8,20,21\n", encoding="utf-8")
    rec = csv.read(path)
    assert rec.temperature is None
    assert any("temperature not read" in note for note in rec.notes)


def test_a_log_without_a_temperature_reads_and_calibrates_as_before(tmp_path):
    """A constant temperature column changes nothing but a warning: the same sensors."""
    sim = simulate(dataclasses.replace(RAMP, temperature_c=None, accel_temp_bias=(0.0,) * 9,
                                       gyro_temp_bias_rad_s=(0.0,) * 9),
                   np.random.default_rng(3))
    plain = quiet_calibrate(recording_of(sim))
    constant = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                     temperature_c=np.full(len(sim.t_s), 25.0))
    with pytest.warns(Warning, match="the temperature is constant"):
        same = api.calibrate(constant)
    assert same.to_dict()["sensors"] == plain.to_dict()["sensors"]
    assert "thermal" not in plain.to_dict()["sensors"]["accel"]


# -- calibrate -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ramp_run():
    sim = simulate(RAMP, np.random.default_rng(11))
    return sim, quiet_calibrate(recording_of(sim))


def test_calibrate_fits_both_sensors_terms_and_the_file_round_trips(ramp_run):
    sim, cal = ramp_run
    truth = sim.truth()["thermal"]
    for name in ("accel", "gyro"):
        terms = cal.sensors[name].thermal
        assert terms is not None and terms.order == 1
        true = np.asarray(truth[name]["bias"][0])
        assert np.all(np.abs(terms.bias[1] - true) < 4 * terms.bias_sigma[1])
        low, high = terms.range_c
        assert 10.0 < low < high < 50.0 and terms.reference_c == pytest.approx((low + high) / 2)
    doc = cal.to_dict()
    again = Calibration.from_dict(json.loads(calfile.dumps(doc)))
    assert again.to_dict()["sensors"] == doc["sensors"]
    assert np.array_equal(again.gyro.thermal.bias[0], cal.gyro.offset)


def test_the_summary_has_a_thermal_line_per_sensor(tmp_path, capsys):
    sim = simulate(RAMP, np.random.default_rng(11))
    log = write(sim, tmp_path / "ramp.csv")
    assert cli.run(["calibrate", str(log), "-o", str(tmp_path / "ramp.cal.json")]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("thermal")]
    assert [line.split()[1] for line in lines] == ["accel", "gyro"]
    assert "bias per °C x +0.01" in lines[0]
    assert "°C, reference" in out


@pytest.mark.parametrize("change", [
    dict(accel_units="counts", accel_quantum=1.0, accel_range=32767.0, accel_offset=32768.0,
         accel_model=None, accel_temp_bias=(2.0, -4.0, 1.0, *[0.0] * 6)),
    dict(gyro_units="counts", gyro_offset=32768.0),
    dict(noisy_poses=6),
    dict(bursty=8)], ids=["offset-binary", "gyro-counts", "uneven-noise", "bursty"])
def test_the_raw_data_classes_with_a_ramp(tmp_path, change):
    sim = simulate(dataclasses.replace(RAMP, **change), np.random.default_rng(4))
    log = write(sim, tmp_path / "log.csv")
    cal = quiet_calibrate(log)
    truth = sim.truth()["thermal"]
    for name in ("accel", "gyro"):
        terms = cal.sensors[name].thermal
        # The AICc rule may add an order the truth lacks (a few % of logs): c₁ stays the slope.
        assert terms is not None and terms.order >= 1, name
        z = (terms.bias[1] - np.asarray(truth[name]["bias"][0])) / terms.bias_sigma[1]
        assert np.all(np.abs(z) < 4), (name, z)


def test_bad_temperatures_are_one_clear_line(tmp_path, capsys):
    sim = simulate(RAMP, np.random.default_rng(2))
    log = write(sim, tmp_path / "log.csv")
    text = log.read_text(encoding="utf-8").splitlines()
    fahrenheit = tmp_path / "fahrenheit.csv"
    rows = [text[0]] + [",".join([*line.split(",")[:-1],
                                  f"{float(line.split(',')[-1]) * 1.8 + 32:.3f}"])
                        for line in text[1:]]
    fahrenheit.write_text("\n".join(rows) + "\n", encoding="utf-8")
    assert cli.run(["calibrate", str(fahrenheit), "-o", str(tmp_path / "f.json")]) == 2
    err = capsys.readouterr().err
    assert "looks like °F" in err and "temp_f" in err and len(err.strip().splitlines()) == 1
    nan = tmp_path / "nan.csv"
    nan.write_text("\n".join([text[0], *[",".join([*line.split(",")[:-1], "nan"])
                                         for line in text[1:]]]) + "\n", encoding="utf-8")
    assert cli.run(["calibrate", str(nan), "-o", str(tmp_path / "n.json")]) == 2
    assert "NaN" in capsys.readouterr().err
    stamps = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw,
                                   temperature_c=np.full(len(sim.t_s), np.nan))
    with pytest.raises(InputError, match="temperature is NaN"):
        quiet_calibrate(stamps, sensors=["accel"])


# -- apply ---------------------------------------------------------------------------------------
def test_apply_corrects_at_each_temperature_and_clamps_outside_the_range(tmp_path, ramp_run,
                                                                        capsys):
    sim, cal = ramp_run
    cal_path = tmp_path / "cal.json"
    cal.save(cal_path)
    out = tmp_path / "out.csv"
    assert cli.run(["apply", str(cal_path), str(write(sim, tmp_path / "log.csv")), "-o",
                    str(out)]) == 0
    clamped = [line for line in capsys.readouterr().err.splitlines() if "outside" in line]
    terms = cal.accel.thermal
    expected = int(np.sum((sim.temperature_c < terms.range_c[0])
                          | (sim.temperature_c > terms.range_c[1])))
    assert len([m for m in clamped if "accel" in m]) == 1
    assert f"{expected} samples outside the accel's" in clamped[0]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    still = np.zeros(len(data), bool)
    for start, end in sim.holds:
        still |= (data[:, 0] > start + 0.5) & (data[:, 0] < end - 0.5)
    norm = np.linalg.norm(data[still, 1:4], axis=1)
    assert np.sqrt(np.mean((norm - 9.80665) ** 2)) < 0.02  # the noise is 0.01 m/s² per sample
    plain = calfile.read(cal_path)
    for sensor in plain["sensors"].values():
        sensor.pop("thermal")
    calfile.write(tmp_path / "plain.json", plain)
    assert cli.run(["apply", str(tmp_path / "plain.json"), str(tmp_path / "log.csv"), "-o",
                    str(tmp_path / "plain.csv")]) == 0
    plain_norm = np.linalg.norm(np.loadtxt(tmp_path / "plain.csv", delimiter=",",
                                           skiprows=1)[still, 1:4], axis=1)
    assert np.sqrt(np.mean((plain_norm - 9.80665) ** 2)) > 5 * np.sqrt(
        np.mean((norm - 9.80665) ** 2))


def test_apply_without_a_temperature_warns_and_uses_the_reference(tmp_path, ramp_run, capsys):
    sim, cal = ramp_run
    cal_path = tmp_path / "cal.json"
    cal.save(cal_path)
    bare = dataclasses.replace(sim, temperature_c=None)
    assert cli.run(["apply", str(cal_path), str(write(bare, tmp_path / "bare.csv")), "-o",
                    str(tmp_path / "out.csv")]) == 0
    err = capsys.readouterr().err
    assert "no temperature column: the accel corrected at its reference temperature" in err
    assert err.count("warning:") == 1
    data = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1)
    terms = cal.accel.thermal
    expected = (data[:3, 1:4])
    raw = sim.accel_raw[:3]
    assert np.allclose(expected, (raw - terms.bias[0]) @ terms.matrix.T, rtol=1e-12)


def test_thermal_terms_clamp_and_evaluate():
    terms = ThermalTerms(reference_c=30.0, range_c=(10.0, 50.0), order=2,
                         bias=[[1, 2, 3], [0.1, 0, 0], [0, 0.01, 0]],
                         bias_sigma=np.zeros((3, 3)))
    tau, clamped = terms.tau(np.array([0.0, 30.0, 40.0, 60.0]))
    assert clamped == 2 and tau.tolist() == [-20.0, 0.0, 10.0, 20.0]
    assert terms.bias_at(np.array([10.0]))[0].tolist() == pytest.approx([2.0, 3.0, 3.0])
    with pytest.raises(ValueError, match="outside the range"):
        ThermalTerms(reference_c=5.0, range_c=(10.0, 50.0), order=0, bias=[[0, 0, 0]],
                     bias_sigma=[[0, 0, 0]])


# -- several logs of one unit --------------------------------------------------------------------
def plateau(centre: float, seed: int):
    config = dataclasses.replace(RAMP, poses="faces-corners", n_poses=None,
                                 temperature_c=(centre - 1, centre + 1),
                                 temperature_reference_c=30.0)
    return simulate(config, np.random.default_rng(seed))


def test_unit_joins_logs_into_one_calibration_and_without_it_they_are_units(tmp_path, capsys):
    logs = [str(write(plateau(c, k), tmp_path / f"at{c:.0f}.csv"))
            for k, c in enumerate((10.0, 30.0, 50.0))]
    target = tmp_path / "unit.cal.json"
    assert cli.run(["calibrate", *logs, "--unit", "-o", str(target), "-q"]) == 0
    doc = calfile.read(target)
    assert doc["input"]["unit"] == ["at30.csv", "at50.csv"]
    terms = doc["sensors"]["accel"]["thermal"]
    assert terms["order"] == 1 and terms["reference_c"] == pytest.approx(30.0, abs=0.5)
    sigma = np.array(terms["bias"]["sigma"][1])
    assert np.all(np.abs(np.array(terms["bias"]["coefficients"][1]) - ACCEL_SLOPE) < 4 * sigma)
    capsys.readouterr()
    folder = tmp_path / "units"
    assert cli.run(["calibrate", *logs, "-o", str(folder), "-q", "--jobs", "1"]) == 0
    assert sorted(p.name for p in folder.glob("*.cal.json")) == [
        "at10.cal.json", "at30.cal.json", "at50.cal.json"]


def test_chained_logs_continue_in_time_after_a_gap():
    sims = [plateau(10.0, 1), plateau(30.0, 2)]
    joined = chain([recording_of(s) for s in sims], "unit")
    t = np.concatenate([chunk.t for chunk in joined.chunks()])
    assert np.all(np.diff(t) >= 0)
    step = np.diff(t)
    assert step.max() == pytest.approx(60.0, abs=1e-6)  # CHAIN_GAP_S, end to start
    assert joined.temperature == "stated"
    bare = chain([recording_of(sims[0]), recording_of(sims[1], temperature=False)], "unit")
    assert bare.temperature is None
    assert all(chunk.temperature is None for chunk in bare.chunks())


def test_poses_carry_their_mean_temperature():
    sim = simulate(RAMP, np.random.default_rng(6))
    from fieldcal.pipeline import stream

    detection = stream.detect(stream.reduce(recording_of(sim)))
    for pose in detection.poses:
        inside = (sim.t_s >= pose.t_start) & (sim.t_s <= pose.t_end)
        assert pose.temperature_c == pytest.approx(float(np.mean(sim.temperature_c[inside])),
                                                   abs=0.05)
    assert static.TEMPERATURE == "temperature"


# -- the simulator -------------------------------------------------------------------------------
def test_the_simulator_s_ramp_and_its_truth():
    sim = simulate(RAMP, np.random.default_rng(1))
    assert sim.temperature_c is not None
    assert sim.temperature_c[0] == 10.0 and sim.temperature_c[-1] == pytest.approx(50.0, abs=0.1)
    truth = sim.truth()
    assert truth["thermal"]["reference_c"] == 30.0
    assert truth["thermal"]["accel"]["bias"][0] == list(ACCEL_SLOPE)
    assert truth["config"]["temperature_c"] == [10.0, 50.0]
    plain = simulate(dataclasses.replace(RAMP, temperature_c=None, accel_temp_bias=(0.0,) * 9,
                                         gyro_temp_bias_rad_s=(0.0,) * 9),
                     np.random.default_rng(1)).truth()
    # Without a temperature the truth is the one it was before the thermal fields came.
    assert "thermal" not in plain and "temperature_c" not in plain["config"]
    assert "accel_temp_bias" not in plain["config"]


@pytest.mark.parametrize(("change", "message"), [
    (dict(temperature_c=None), "`temperature_c` for a temperature dependence"),
    (dict(point_set=True), "static poses"),
    (dict(temperature_c=(10.0, math.nan)), "2 finite values")])
def test_the_simulator_refuses_inconsistent_temperatures(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(RAMP, **change)


def test_simulate_s_temperature_options_come_from_the_config(tmp_path):
    out, truth = tmp_path / "log.csv", tmp_path / "truth.json"
    assert cli.run(["simulate", "-o", str(out), "--truth", str(truth), "--hold", "3",
                    "--temperature", "20,40", "--accel-temp-bias", "0.01,0,0,0,0,0,0,0,0",
                    "--temperature-reference", "25"]) == 0
    assert out.read_text(encoding="utf-8").splitlines()[0].endswith(",temp")
    thermal = json.loads(truth.read_text(encoding="utf-8"))["thermal"]
    assert thermal["reference_c"] == 25.0 and thermal["range_c"] == [20.0, 40.0]


def test_the_report_page_shows_the_temperature_terms(tmp_path, ramp_run):
    from fieldcal import htmlreport

    _, cal = ramp_run
    page = htmlreport.build(cal, cal_name="cal.json", log_name=None, warnings=[],
                            names={}).html
    assert page.count("Temperature terms (± 1σ)") == 2
    assert "bias c1 x" in page and "chosen by AICc" in page


def test_a_thermal_block_that_does_not_hold_together_is_refused(tmp_path, ramp_run, capsys):
    _, cal = ramp_run
    doc = cal.to_dict()
    doc["sensors"]["accel"]["thermal"]["order"] = 2  # two rows of coefficients given
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    assert cli.run(["export", str(path), "--format", "json"]) == 2
    assert "thermal block does not hold together" in capsys.readouterr().err
