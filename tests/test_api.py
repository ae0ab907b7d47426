"""The public Python API (README "Python API"), its doctests, and the module layering."""

from __future__ import annotations

import doctest
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

import fieldcal
from fieldcal import api, calibration, recording
from fieldcal.errors import FieldcalWarning, InsufficientDataError

ROOT = Path(__file__).resolve().parents[1]
G = 9.80665


def test_the_readme_example_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    result = doctest.testfile(str(ROOT / "README.md"), module_relative=False,
                              optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted >= 10 and result.failed == 0


@pytest.mark.parametrize("module", [fieldcal, calibration, recording, api])
def test_module_doctests(module):
    assert doctest.testmod(module).failed == 0


def _static_samples(rng, per_pose: int, model: fieldcal.AccelModel) -> np.ndarray:
    faces = np.vstack([np.eye(3), -np.eye(3)])
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T / np.sqrt(3)
    up = np.repeat(np.vstack([faces, corners]), per_pose, axis=0)
    return model.to_raw(G * up) + rng.normal(scale=0.01, size=up.shape)


def test_raw_samples_are_reduced_in_bounded_memory(truth):
    # 17 100 untimed samples once went to the pose-level fit whole: 6.5 GiB of leave-one-out.
    samples = _static_samples(np.random.default_rng(1), 1222, truth)[:17_100]
    tracemalloc.start()
    cal = fieldcal.calibrate(samples)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert cal.accel.quality.coverage.poses == 14
    assert np.allclose(cal.accel.model.bias, truth.bias, atol=2e-3)
    assert peak < 50e6  # the samples themselves are 0.4 MB


def test_a_timed_array_log_and_its_recording_agree(truth):
    from fieldcal.simulate import SimConfig, simulate

    sim = simulate(SimConfig(hold_s=6), np.random.default_rng(2))
    by_array = fieldcal.calibrate(sim.accel_raw, rate_hz=100.0)
    by_recording = fieldcal.calibrate(fieldcal.Recording.from_arrays(
        t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw))
    assert by_array.accel.quality.coverage.poses >= 12
    assert np.allclose(by_array.accel.model.scale, by_recording.accel.model.scale, rtol=1e-3)


def test_weak_results_warn_and_refusals_speak_the_api(truth):
    rng = np.random.default_rng(3)
    up = rng.normal(size=(11, 3))  # one pose short of the 12 the full model needs
    up = np.repeat(up / np.linalg.norm(up, axis=1, keepdims=True), 60, axis=0)
    samples = truth.to_raw(G * up) + rng.normal(scale=0.01, size=up.shape)
    with pytest.raises(InsufficientDataError) as refused:
        fieldcal.calibrate(samples)
    assert "force=True" in str(refused.value) and "--force" not in str(refused.value)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fieldcal.calibrate(samples, force=True)
    assert any(issubclass(w.category, FieldcalWarning) for w in caught)


def test_unknown_sensors_and_bad_arrays_are_refused():
    with pytest.raises(fieldcal.FieldcalError, match="Cannot calibrate compass: fieldcal "
                       "calibrates accel, gyro, mag"):
        fieldcal.calibrate(np.zeros((100, 3)), sensors=("compass",))
    with pytest.raises(fieldcal.FieldcalError, match="arrays has no mag to calibrate"):
        fieldcal.calibrate(np.zeros((100, 3)), sensors=("mag",))
    with pytest.raises(fieldcal.FieldcalError, match=r"shape \(N, 3\)"):
        fieldcal.calibrate(np.zeros((100, 2)))


def test_arguments_the_api_cannot_use_are_refused_in_one_line(tmp_path):
    from fieldcal.errors import InputError

    samples = _static_samples(np.random.default_rng(5), 60, fieldcal.AccelModel(
        bias=[0, 0, 0], scale=[1, 1, 1], alpha=0, beta=0, gamma=0))
    recording = fieldcal.Recording.from_arrays(accel=samples)
    for bad, match in [(dict(sensors="accel"), "sequence of triad names"),
                       (dict(sensors=()), "sequence of triad names"),
                       (dict(kind="bias_scale"), "Unknown model"),
                       (dict(intervals=[(1, 2, 3)]), r"\(start, end\)"),
                       (dict(intervals=[(2.0, float("nan"))]), r"\(start, end\)"),
                       (dict(rate_hz=100.0), "a Recording already has"),
                       (dict(units={"accel": "furlongs"}), "Unknown accel unit"),
                       (dict(units={"gyro": "deg/s"}), "no gyro triad")]:
        with pytest.raises(InputError, match=match):
            fieldcal.calibrate(recording, **bad)
    assert dict(recording.units) == {"accel": "auto"}
    with pytest.raises(TypeError):
        recording.units["accel"] = "g"  # a frozen recording's units are read-only


def test_a_mag_section_in_another_sensors_layout_is_refused(tmp_path):
    import json

    from fieldcal.errors import FormatError

    samples = _static_samples(np.random.default_rng(6), 60, fieldcal.AccelModel(
        bias=[0, 0, 0], scale=[1, 1, 1], alpha=0, beta=0, gamma=0))
    path = tmp_path / "a.cal.json"
    fieldcal.calibrate(samples).save(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc["sensors"] = {"mag": doc["sensors"]["accel"]}
    path.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(FormatError, match="sensors.mag"):
        fieldcal.load(path)
