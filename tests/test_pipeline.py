import dataclasses

import numpy as np
import pytest
from conftest import recording_of

from fieldcal import pipeline
from fieldcal.errors import FieldcalWarning, InputError
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, simulate

G = 9.80665


def analysed(seed: int, **config) -> pipeline.AccelRun:
    sim = simulate(SimConfig(**config), np.random.default_rng(seed))
    reduced = pipeline.reduce(recording_of(sim))
    return pipeline.analyse_accel(reduced, pipeline.detect(reduced), gravity=G)


def disturb(run: pipeline.AccelRun, index: int, factor: float) -> pipeline.AccelRun:
    poses = list(run.poses)
    poses[index] = dataclasses.replace(poses[index], mean=poses[index].mean * factor)
    return dataclasses.replace(run, poses=poses)


@pytest.mark.parametrize("factor", [1.002, 1.05, 0.97])
def test_a_disturbed_pose_is_dropped_from_the_recommended_set(factor):
    # 14 poses for 9 parameters: the fitted residual of a bad pose is absorbed by the fit;
    # its held-out error is not.
    run = disturb(analysed(1), 5, factor)
    bad = run.poses[5]
    result = pipeline.fit_accel(run)
    assert [d.pose for d in result.dropped] == [bad]
    assert "held-out norm error" in result.dropped[0].reason
    truth = analysed(1)
    clean = pipeline.fit_accel(truth)
    assert np.allclose(result.calibration.model.scale, clean.calibration.model.scale, rtol=2e-4)


def test_clean_runs_rarely_drop_a_pose():
    drops = sum(len(pipeline.fit_accel(analysed(seed)).dropped) for seed in range(20))
    assert drops <= 1


def test_dropping_never_makes_coverage_insufficient():
    # 12 poses: dropping any would leave 11 < 12, which the coverage gate refuses.
    run = disturb(analysed(2, poses="random", n_poses=12), 0, 1.05)
    with pytest.warns(FieldcalWarning, match="Birge ratio"):  # the bad pose had to stay
        result = pipeline.fit_accel(run)
    assert result.dropped == [] and result.coverage.verdict.value != "insufficient"


def test_predicted_sigma_matches_the_fitted_one():
    run = analysed(3)
    fitted = pipeline.fit_accel(run).calibration.sigma
    assert np.allclose(pipeline.predicted_sigma(run), fitted, rtol=0.1)


def test_predicted_sigma_is_none_for_six_faces():
    assert pipeline.predicted_sigma(analysed(4, poses="faces")) is None


def test_leave_one_out_conditions_match_one_at_a_time():
    from fieldcal import coverage
    means = np.array([p.mean for p in analysed(5).poses])
    fast = coverage.leave_one_out_conditions(means, centre=np.zeros(3))
    slow = [coverage.condition_number(np.delete(means, i, axis=0) /
                                      np.linalg.norm(np.delete(means, i, axis=0), axis=1,
                                                     keepdims=True)) for i in range(len(means))]
    assert np.allclose(fast, slow)


def test_an_offset_binary_log_is_judged_and_calibrated_as_the_same_log_minus_mid_scale():
    # A 16-bit unsigned part: 32768 + 4096 counts per g (simulate's counts are 2048 per g).
    sim = simulate(SimConfig(poses="random", n_poses=40, accel_units="counts"),
                   np.random.default_rng(7))
    runs = []
    for offset in (0.0, 32768.0):
        reduced = pipeline.reduce(Recording.from_arrays(
            t=sim.t_s, accel=2 * sim.accel_raw + offset, gyro=sim.gyro_raw))
        run = pipeline.analyse_accel(reduced, pipeline.detect(reduced), gravity=G)
        runs.append((run, pipeline.predicted_sigma(run), pipeline.fit_accel(run)))
    (plain, plain_sigma, plain_fit), (shifted, shifted_sigma, shifted_fit) = runs
    assert shifted.coverage.verdict is plain.coverage.verdict
    assert plain.coverage.verdict.value != "insufficient"
    assert shifted.coverage.condition_number == pytest.approx(plain.coverage.condition_number,
                                                              rel=1e-6)
    assert shifted.coverage.octants == plain.coverage.octants
    assert np.allclose(shifted_sigma, plain_sigma, rtol=1e-6)
    assert np.allclose(shifted_sigma, shifted_fit.calibration.sigma, rtol=0.1)
    assert not shifted_fit.weak_folds.any() and np.all(np.isfinite(
        shifted_fit.calibration.cross_validated))
    assert shifted.scale.nominal_zero == 32768.0 and plain.scale.nominal_zero == 0.0
    assert np.allclose(shifted.before, plain.before, rtol=1e-6)
    assert 0.05 < np.sqrt(np.mean(shifted.before**2)) < 1.0  # m/s², the uncalibrated error


def test_every_triad_is_reduced_alongside_the_accelerometer():
    sim = simulate(SimConfig(hold_s=4), np.random.default_rng(11))
    mag = np.random.default_rng(12).normal(size=sim.accel_raw.shape)
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw, mag=mag)
    blocks = pipeline.reduce(recording).blocks
    assert set(blocks.means) == {"gyro", "mag"}
    for k in (0, 7, len(blocks.n) - 1):
        rows = slice(int(blocks.start[k]), int(blocks.end[k]))
        assert np.allclose(blocks.means["mag"][k], mag[rows].mean(axis=0))
        assert np.allclose(blocks.gyro_mean[k], sim.gyro_raw[rows].mean(axis=0))


def test_detection_runs_on_a_magnetometer_when_there_is_no_accelerometer():
    # At rest a magnetometer reads a fixed vector too: the shared step serves a mag-only log.
    sim = simulate(SimConfig(hold_s=5), np.random.default_rng(13))
    recording = Recording.from_arrays(t=sim.t_s, mag=sim.accel_raw / 20.0, gyro=sim.gyro_raw)
    reduced = pipeline.reduce(recording)
    assert reduced.primary == "mag" and set(reduced.blocks.means) == {"gyro"}
    assert len(pipeline.detect(reduced).poses) == len(sim.holds)
    gyro_only = Recording.from_arrays(t=sim.t_s, gyro=sim.gyro_raw)
    with pytest.raises(InputError, match="only a gyroscope"):
        pipeline.reduce(gyro_only)


def test_analysing_a_log_without_an_accelerometer_says_what_calibrates_it():
    # fieldcal.calibrate never asks (it skips the accelerometer); a caller of the pipeline may.
    sim = simulate(SimConfig(hold_s=4), np.random.default_rng(14))
    recording = Recording.from_arrays(t=sim.t_s, mag=sim.accel_raw / 20.0, gyro=sim.gyro_raw)
    with pytest.raises(InputError, match=r"\): a magnetometer is calibrated without one "
                                         r"\(analyse_mag\), a gyro needs one") as caught:
        pipeline.analyse(recording, gravity=G)
    assert "not available" not in str(caught.value)


def test_the_package_states_today_s_names_each_from_one_sensor_s_module():
    # Callers outside the pipeline keep `pipeline.X`; each name is defined in one module.
    modules = {name: getattr(pipeline, name).__module__ for name in pipeline.__all__
               if hasattr(getattr(pipeline, name), "__module__")}
    assert {"analyse", "AccelRun", "PointRun", "GyroRun", "MagRun", "reduce"} <= set(modules)
    assert modules["accel_result"] == "fieldcal.pipeline.accel"
    assert modules["point_result"] == "fieldcal.pipeline.points"
    assert modules["gyro_result"] == "fieldcal.pipeline.gyro"
    assert modules["mag_result"] == "fieldcal.pipeline.mag"
    assert modules["reduce"] == modules["detect"] == "fieldcal.pipeline.stream"
