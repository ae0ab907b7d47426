import dataclasses

import numpy as np
import pytest

from fieldcal import pipeline, static
from fieldcal.simulate import SimConfig, simulate

G = 9.80665


def analysed(seed: int, **config) -> pipeline.AccelRun:
    sim = simulate(SimConfig(**config), np.random.default_rng(seed))
    blocks, rate = pipeline.reduce_chunks([(sim.t_s, sim.accel_raw, sim.gyro_raw)],
                                          static.DEFAULT_SETTINGS, timed=True)
    return pipeline.analyse_blocks(blocks, rate, timed=True, gravity=G)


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
    result = pipeline.calibrate(run)
    assert [d.pose for d in result.dropped] == [bad]
    assert "held-out norm error" in result.dropped[0].reason
    truth = analysed(1)
    clean = pipeline.calibrate(truth)
    assert np.allclose(result.calibration.model.scale, clean.calibration.model.scale, rtol=2e-4)


def test_clean_runs_rarely_drop_a_pose():
    drops = sum(len(pipeline.calibrate(analysed(seed)).dropped) for seed in range(20))
    assert drops <= 1


def test_dropping_never_makes_coverage_insufficient():
    # 12 poses: dropping any would leave 11 < 12, which the coverage gate refuses.
    run = disturb(analysed(2, poses="random", n_poses=12), 0, 1.05)
    result = pipeline.calibrate(run)
    assert result.dropped == [] and result.coverage.verdict.value != "insufficient"


def test_predicted_sigma_matches_the_fitted_one():
    run = analysed(3)
    fitted = pipeline.calibrate(run).calibration.sigma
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
