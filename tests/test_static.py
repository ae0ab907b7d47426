import numpy as np
import pytest
from conftest import recording_of

from fieldcal import pipeline, static
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, simulate

SETTINGS = static.DetectorSettings()


def run(sim, *, chunk=None, timed=True):
    reduced = pipeline.reduce(recording_of(sim, chunk=chunk, timed=timed), SETTINGS)
    blocks = reduced.blocks
    return static.detect(blocks, timed=timed, rate_hz=reduced.rate_hz, settings=SETTINGS), blocks


def inside(pose, holds):
    return any(pose.t_start >= a - 1e-9 and pose.t_end <= b + 1e-9 for a, b in holds)


def test_every_hold_is_found_and_nothing_else():
    sim = simulate(SimConfig(), np.random.default_rng(1))
    detection, _ = run(sim)
    assert len(detection.poses) == len(sim.holds)
    assert all(inside(p, sim.holds) for p in detection.poses)


def test_chunking_does_not_change_the_blocks():
    sim = simulate(SimConfig(hold_s=5), np.random.default_rng(2))
    _, whole = run(sim)
    _, pieces = run(sim, chunk=997)
    assert np.allclose(whole.mean, pieces.mean) and np.allclose(whole.m2, pieces.m2)
    assert np.array_equal(whole.n, pieces.n)


def test_creeping_poses_are_rejected_by_the_gyro_gate():
    sim = simulate(SimConfig(creep_poses=2, creep_rate_deg_s=1.5), np.random.default_rng(3))
    detection, _ = run(sim)
    creeping = sim.holds[sim.creeping]
    for pose in detection.poses:
        assert not inside(pose, creeping)
    gated = [r for r in detection.rejected if "gyro shows turning at 1.5" in r.reason]
    assert len(gated) == 2
    assert all(any(a - 1 <= r.t_start and r.t_end <= b + 1 for a, b in creeping) for r in gated)


def test_creep_is_caught_without_a_gyro():
    sim = simulate(SimConfig(gyro=False, creep_poses=2, creep_rate_deg_s=0.5, accel_noise=0.02),
                   np.random.default_rng(4))
    detection, _ = run(sim)
    creeping = sim.holds[sim.creeping]
    # What creep harms is the arc averaged over (the mean shrinks by g·θ²/24): any piece of a
    # creeping hold that is kept must span less than 2°, i.e. < 1.5e-4 m/s² of shrink.
    kept = [p for p in detection.poses if inside(p, creeping)]
    assert all((p.t_end - p.t_start) * 0.5 < 2.0 for p in kept)
    assert len(kept) < 4 or any("creep" in r.reason for r in detection.rejected)
    assert len([p for p in detection.poses if not inside(p, creeping)]) == len(sim.holds) - 2


def test_quantised_logs_are_still_found():
    # Noise below one LSB: the window variance is ~0 (METHODS §7 pitfall 4).
    sim = simulate(SimConfig(accel_units="counts", accel_noise=0.001, accel_quantum=1.0,
                             gyro=False), np.random.default_rng(5))
    detection, _ = run(sim)
    assert len(detection.poses) == len(sim.holds)


def test_saturated_poses_are_rejected():
    sim = simulate(SimConfig(accel_range=9.5, gyro=False), np.random.default_rng(6))
    detection, _ = run(sim)
    assert any("saturated" in r.reason for r in detection.rejected)


def test_untimed_static_sets_split_at_pose_changes():
    rng = np.random.default_rng(7)
    up = rng.normal(size=(30, 3))
    up = 9.8 * up / np.linalg.norm(up, axis=1, keepdims=True)
    noise = rng.normal(scale=0.01, size=(30, 100, 3)) * rng.uniform(1, 3, size=(30, 1, 1))
    samples = (up[:, None, :] + noise).reshape(-1, 3)
    blocks = pipeline.reduce(Recording.from_arrays(accel=samples), SETTINGS).blocks
    detection = static.detect(blocks, timed=False, rate_hz=None, settings=SETTINGS)
    assert len(detection.poses) == 30
    assert np.allclose([p.mean for p in detection.poses], up, atol=0.02)


def test_given_intervals_are_used_exactly():
    sim = simulate(SimConfig(hold_s=5), np.random.default_rng(8))
    _, blocks = run(sim)
    holds = [(a + 0.5, b - 0.5) for a, b in sim.holds]
    poses = static.poses_from_intervals(blocks, holds)
    assert len(poses) == len(holds)
    assert all(a <= p.t_start and p.t_end <= b for p, (a, b) in zip(poses, holds, strict=True))


def test_pooled_noise_matches_the_simulated_noise():
    sim = simulate(SimConfig(accel_noise=0.02), np.random.default_rng(9))
    detection, _ = run(sim)
    assert np.allclose(static.pooled_noise(detection.poses), 0.02**2, rtol=0.15)


def test_a_log_shorter_than_a_window_is_refused():
    from fieldcal.errors import InputError
    t = np.arange(20) / 100.0
    reduced = pipeline.reduce(Recording.from_arrays(
        t=t, accel=np.tile([0, 0, 9.8], (20, 1)) + np.random.default_rng(0).normal(size=(20, 3))),
        SETTINGS)
    blocks, rate = reduced.blocks, reduced.rate_hz
    with pytest.raises(InputError, match="shorter than one detection window"):
        static.detect(blocks, timed=True, rate_hz=rate, settings=SETTINGS)


def test_clean_logs_raise_no_false_rejections():
    # Random poses can be close together, so some moves are small and slow: not creep.
    for seed in range(10):
        sim = simulate(SimConfig(poses="random", n_poses=20, hold_s=5.0, accel_noise=0.04),
                       np.random.default_rng(100 + seed))
        detection, _ = run(sim)
        assert detection.rejected == []
        assert len(detection.poses) == len(sim.holds)


def test_a_knocked_hold_stays_one_pose():
    sim = simulate(SimConfig(disturbed_poses=2), np.random.default_rng(11))
    detection, _ = run(sim)
    assert len(detection.poses) == len(sim.holds)
    knocked = [p for p in detection.poses if inside(p, sim.holds[sim.disturbed])]
    assert len(knocked) == 2 and all(len(p.spans) == 2 for p in knocked)
    bumps = sim.bump_start_s[sim.disturbed]
    for pose in knocked:  # the knock itself is not averaged
        assert not any(a <= b <= c for a, c in pose.spans for b in bumps)
