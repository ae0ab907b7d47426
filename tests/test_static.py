from pathlib import Path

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
    # A piece exactly --min-pose long (100 samples) is a pose at any rate estimate (issue 20).
    assert len(kept) < 5 or any("creep" in r.reason for r in detection.rejected)
    assert len([p for p in detection.poses if not inside(p, creeping)]) == len(sim.holds) - 2


def test_quantised_logs_are_still_found():
    # Noise below one LSB: the window variance is ~0 (docs/method.md, step 1 pitfall 4).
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


# -- gyro units, noisier holds ------------------------------------------------------------
# These build blocks with the detector's own accumulator, raw gyro in, as detect() takes it.
def detect_raw(sim, accel=None, gyro="rad/s", **kwargs):
    """Detect on a simulation whose gyro is re-expressed in ``gyro`` (or None: no gyro)."""
    rate = sim.config.rate_hz
    raw = None if gyro is None else _gyro_in(sim.gyro_raw, gyro)
    accumulator = static.BlockAccumulator(static.block_length(rate, SETTINGS))
    accumulator.feed(sim.t_s, sim.accel_raw if accel is None else accel,
                     None if raw is None else {"gyro": raw})
    blocks = accumulator.finish()
    return static.detect(blocks, timed=True, rate_hz=rate, settings=SETTINGS, **kwargs)


def _gyro_in(rad_s, units):
    deg_s = np.degrees(rad_s)
    return {"rad/s": rad_s, "deg/s": deg_s,
            # An offset-binary 16-bit logger at 131 LSB per °/s (±250 °/s), and a signed one.
            "offset counts": np.round(32768 + 131 * deg_s),
            "signed counts": np.round(131 * deg_s)}[units]


def rows_of(sim, k):
    return (sim.t_s >= sim.holds[k, 0]) & (sim.t_s < sim.holds[k, 1])


def noisier(sim, factors, seed):
    """The accel with extra white noise on chosen holds: hold k's noise SD becomes
    factors[k] times the simulated one."""
    rng = np.random.default_rng(seed)
    accel = sim.accel_raw.copy()
    for k, factor in factors.items():
        rows = rows_of(sim, k)
        extra = np.sqrt(factor**2 - 1) * sim.config.accel_noise
        accel[rows] += extra * rng.standard_normal((rows.sum(), 3))
    return accel


def same_poses(a, b, tolerance_s):
    assert len(a.poses) == len(b.poses)
    for p, q in zip(a.poses, b.poses, strict=True):
        assert abs(p.t_start - q.t_start) <= tolerance_s and abs(p.t_end - q.t_end) <= tolerance_s
        assert np.allclose(p.mean, q.mean, atol=5 * np.sqrt(p.variance.max() / min(p.n, q.n)))


@pytest.mark.parametrize("units, recognised, words", [
    ("rad/s", "rad/s", ": rad/s"),
    ("deg/s", "deg/s", "°/s of bias"),
    ("offset counts", "counts", "counts with an offset"),
    ("signed counts", "counts", "whole-number readings"),
])
def test_gyro_units_are_recognised_and_the_poses_do_not_change(units, recognised, words):
    sim = simulate(SimConfig(hold_s=5.0), np.random.default_rng(31))
    reference = detect_raw(sim, gyro="rad/s", gyro_units="rad/s")
    detection = detect_raw(sim, gyro=units)
    assert (detection.gyro_units, detection.gyro_units_recognised) == (recognised, recognised)
    assert words in detection.gyro_units_reason
    assert detection.rejected == [] and detection.gyro_vetoed == 0
    if recognised == "counts":
        # The unit-free gate is stricter at the edges of moves: a block or two of trimming.
        same_poses(detection, reference, tolerance_s=0.3)
        assert detection.gyro_bias is None
        assert np.allclose(detection.gyro_level, _gyro_in(np.array(sim.config.gyro_bias_rad_s),
                                                          units), atol=2)
    else:
        same_poses(detection, reference, tolerance_s=0.0)
        assert np.allclose(detection.gyro_bias, reference.gyro_bias, atol=1e-12)


@pytest.mark.parametrize("units, bias_deg_s", [
    ("deg/s", (4.7, -3.0, 2.0)),  # the MPU6050 set's 4.7 °/s, and more on the other axes
    ("rad/s", (15.0, -12.0, 9.0)),  # under MAX_RAD_S_LEVEL's 20 °/s, beyond any rate gate
])
def test_a_large_gyro_bias_in_a_stated_unit_leaves_every_hold_still(units, bias_deg_s):
    # The gate judges each window's turn rate about the still windows' median level, not
    # the absolute rate: a constant bias of many gate widths (0.5 °/s) moves no hold.
    bias = np.radians(bias_deg_s)
    sim = simulate(SimConfig(hold_s=5.0, gyro_bias_rad_s=tuple(bias)),
                   np.random.default_rng(35))
    reference = detect_raw(simulate(SimConfig(hold_s=5.0), np.random.default_rng(35)),
                           gyro=units, gyro_units=units)
    detection = detect_raw(sim, gyro=units, gyro_units=units)
    assert detection.gyro_units == units and detection.gyro_vetoed == 0
    assert detection.rejected == [] and len(detection.poses) == len(sim.holds)
    same_poses(detection, reference, tolerance_s=0.0)
    # The still level is the bias (plus the Earth rate, 7.3e-5 rad/s at most).
    assert np.allclose(detection.gyro_bias, bias, rtol=0, atol=2e-4)


def test_a_wrong_gyro_unit_is_reported_as_the_gyro_vetoing_still_stretches():
    # A noisy gyro (0.11 °/s per sample at 100 Hz): in deg/s read as rad/s, its window means
    # scatter over the 0.5 °/s gate.
    sim = simulate(SimConfig(hold_s=5.0, gyro_noise_rad_s=0.002), np.random.default_rng(32))
    assert detect_raw(sim, gyro="deg/s").gyro_units == "deg/s"
    detection = detect_raw(sim, gyro="deg/s", gyro_units="rad/s")
    assert detection.gyro_units == "rad/s" and detection.gyro_units_recognised == "deg/s"
    lost = len(sim.holds) - len(detection.poses)
    assert lost >= len(sim.holds) // 2
    assert detection.gyro_vetoed >= lost
    assert detection.gyro_vetoed_s >= 3.0 * lost  # 5 s holds, less the windows and settling


def test_creep_is_rejected_by_the_unit_free_gate():
    sim = simulate(SimConfig(creep_poses=2, creep_rate_deg_s=1.5), np.random.default_rng(3))
    detection = detect_raw(sim, gyro="offset counts")
    assert detection.gyro_units == "counts"
    creeping = sim.holds[sim.creeping]
    assert not any(inside(p, creeping) for p in detection.poses)
    assert len(detection.poses) == len(sim.holds) - 2
    named = [r for r in detection.rejected if r.reason.startswith("creep: the gyro shows")]
    assert len(named) == 2 and all("still scatter" in r.reason for r in named)
    for rejection in named:
        k = int(np.argmax([min(rejection.t_end, b) - max(rejection.t_start, a)
                           for a, b in sim.holds]))
        assert sim.creeping[k]


@pytest.mark.parametrize("gyro", ["rad/s", None])
def test_noisier_holds_are_used_with_their_own_noise(gyro):
    sim = simulate(SimConfig(hold_s=5.0), np.random.default_rng(33))
    factors = {3: 2.0, 7: 2.5, 11: 3.0}
    detection = detect_raw(sim, accel=noisier(sim, factors, 1), gyro=gyro)
    assert detection.rejected == []
    assert len(detection.poses) == len(sim.holds)
    noise = static.pooled_noise(detection.poses)
    assert np.allclose(noise, sim.config.accel_noise**2, rtol=0.2)
    variance = static.pose_mean_variance(detection.poses, noise)
    for k, pose in enumerate(detection.poses):
        assert inside(pose, sim.holds[k:k + 1])
        assert pose.own_noise == (k in factors)
        expected = factors.get(k, 1.0) ** 2 * sim.config.accel_noise**2 / pose.n
        # A batch variance with 19 degrees of freedom: ±32 % per axis.
        assert 0.6 < variance[k].mean() / expected < 1.6
    ordinary = [k for k in range(len(sim.holds)) if k not in factors]
    assert np.array_equal(variance[ordinary],
                          [noise / detection.poses[k].n for k in ordinary])


def test_noisier_holds_calibrate_about_as_well_as_a_clean_log():
    # 3 of 14 holds with 2.5x the noise: the Cramér-Rao bound grows ~1.2x. Weighted by their
    # own noise the error stays near the clean log's and the σ honest; the pooled weights
    # would make it ~1.5x and over-confident (RMS e/σ ≈ 1.5 measured).
    from fieldcal import normfit

    config = SimConfig(hold_s=5.0)
    truth = config.accel_model.as_vector()
    errors: dict[str, list] = {"clean": [], "noisier": []}
    normalised = []
    for seed in range(24):
        sim = simulate(config, np.random.default_rng(1000 + seed))
        for name, samples in (("clean", None), ("noisier", noisier(sim, {3: 2.5, 7: 2.5,
                                                                          11: 2.5}, seed))):
            detection = detect_raw(sim, accel=samples)
            assert len(detection.poses) == len(sim.holds)
            means = np.array([p.mean for p in detection.poses])
            variance = static.pose_mean_variance(detection.poses,
                                                 static.pooled_noise(detection.poses))
            g = config.gravity_m_s2
            model, information, _ = normfit.refine(normfit.closed_form(means, g), means, variance,
                                                   g, normfit.ModelKind.FULL)
            errors[name].append(model.as_vector() - truth)
            if name == "noisier":
                normalised.append(errors[name][-1] / np.sqrt(np.diag(np.linalg.inv(information))))
    rmse = {name: np.sqrt(np.mean(np.square(e), axis=0)) for name, e in errors.items()}
    ratio = np.sqrt(np.mean((rmse["noisier"] / rmse["clean"]) ** 2))
    assert 1.0 < ratio < 1.5  # 1.25 measured
    assert 0.8 < np.sqrt(np.mean(np.square(normalised))) < 1.25  # 1.04 measured


@pytest.mark.parametrize("gyro", ["rad/s", None])
def test_moving_stretches_do_not_become_noisier_holds(gyro):
    sim = simulate(SimConfig(hold_s=10.0), np.random.default_rng(21))
    samples = noisier(sim, {4: 2.5, 10: 2.5}, 5)
    # Hold 4: the hand sways the device 1 cm back and forth (3 s period), without turning it.
    rows = rows_of(sim, 4)
    t = sim.t_s[rows] - sim.holds[4, 0]
    samples[rows] += 0.05 * np.outer(np.sin(2 * np.pi * t / 3.0), [0.6, 0.8, 0.0])
    # Hold 10: a push of 0.3 m/s² for 1 s in its middle.
    push = rows_of(sim, 10) & (sim.t_s >= sim.holds[10, 0] + 4) & (sim.t_s < sim.holds[10, 0] + 5)
    samples[push] += 0.3 * np.outer(np.sin(2 * np.pi * (sim.t_s[push] - sim.t_s[push][0])),
                                    [1.0, 0.0, 0.0])
    detection = detect_raw(sim, accel=samples, gyro=gyro)
    assert not any(inside(p, sim.holds[4:5]) for p in detection.poses)
    [swayed] = detection.rejected
    assert swayed.reason.startswith("moving: the mean wanders")
    assert "against" in swayed.reason and " s)" in swayed.reason
    assert sim.holds[4, 0] < swayed.t_start < swayed.t_end < sim.holds[4, 1]
    assert np.allclose(swayed.mean, sim.accel_raw[rows].mean(axis=0), atol=0.01)
    # The pushed hold is one pose around the push, which it does not average.
    [pushed] = [p for p in detection.poses if inside(p, sim.holds[10:11])]
    assert pushed.own_noise and len(pushed.spans) == 2
    assert pushed.spans[0][1] < sim.t_s[push][0] and sim.t_s[push][-1] < pushed.spans[1][0]
    assert len(detection.poses) == len(sim.holds) - 1


def test_noisier_creeping_holds_are_rejected_without_a_gyro():
    sim = simulate(SimConfig(gyro=False, creep_poses=2, creep_rate_deg_s=0.5, hold_s=8.0),
                   np.random.default_rng(34))
    creeping = np.flatnonzero(sim.creeping)
    detection = detect_raw(sim, accel=noisier(sim, {int(k): 2.5 for k in creeping}, 2),
                           gyro=None)
    # Any piece kept of a creeping hold spans under 2° of the creep.
    kept = [p for p in detection.poses if inside(p, sim.holds[creeping])]
    assert all((p.t_end - p.t_start) * 0.5 < 2.0 for p in kept)
    assert sum(r.reason.startswith("creep") for r in detection.rejected) >= 2 - len(kept)
    assert len(detection.poses) - len(kept) == len(sim.holds) - 2


def test_real_hand_held_hold_is_used_and_the_gyro_read_as_deg_s():
    # imucal's Ferraris session (m/s², gyro in deg/s): the +y hold after the y rotation
    # (82.6-85.1 s) scatters 0.02-0.04 m/s² against 0.014 elsewhere, with a quiet gyro.
    from pathlib import Path

    from fieldcal.io.csv import open_log

    path = Path(__file__).parent / "data" / "imucal_ferraris" / "example_ferraris_session.csv"
    log = open_log(path, columns=dict(ax="acc_x", ay="acc_y", az="acc_z", gx="gyr_x",
                                      gy="gyr_y", gz="gyr_z"), rate_hz=102.4)
    accumulator = static.BlockAccumulator(static.block_length(102.4, SETTINGS))
    for chunk in log.chunks():
        accumulator.feed(chunk.t, chunk.triads["accel"], {"gyro": chunk.triads["gyro"]})
    detection = static.detect(accumulator.finish(), timed=True, rate_hz=102.4, settings=SETTINGS)
    assert detection.gyro_units == "deg/s"
    [held] = [p for p in detection.poses if p.t_start < 84 < p.t_end]
    assert held.own_noise and held.mean[1] > 9
    assert np.sqrt(held.variance.sum() / 3) > 1.2 * np.sqrt(detection.noise_reference / 3)
    assert sum(p.own_noise for p in detection.poses) == 2 and len(detection.poses) == 13
    # Forced to rad/s, the gyro vetoes most still stretches and the detection says so.
    forced = static.detect(accumulator.finish(), timed=True, rate_hz=102.4, settings=SETTINGS,
                           gyro_units="rad/s")
    assert forced.gyro_units_recognised == "deg/s" and forced.gyro_vetoed >= 5


def test_a_stated_gyro_unit_is_not_questioned_when_the_holds_turn():
    # Holds 1-3 turn at 3 °/s across gravity with an accelerometer that does not see it: with
    # deg/s stated, the gyro found them moving; the message gives the rate and the gate, and
    # what to do, not "check --gyro-units".
    from fieldcal.errors import render

    sim = simulate(SimConfig(hold_s=5.0), np.random.default_rng(31))
    gyro = np.degrees(sim.gyro_raw)
    for k in (1, 2, 3):
        rows = rows_of(sim, k)
        up = sim.accel_raw[rows].mean(axis=0)
        across = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 * np.linalg.norm(up)
                          else [0.0, 1.0, 0.0])
        gyro[rows] += 3.0 * across / np.linalg.norm(across)
    accumulator = static.BlockAccumulator(static.block_length(sim.config.rate_hz, SETTINGS))
    accumulator.feed(sim.t_s, sim.accel_raw, {"gyro": gyro})
    detection = static.detect(accumulator.finish(), timed=True, rate_hz=sim.config.rate_hz,
                              settings=SETTINGS, gyro_units="deg/s")
    assert detection.gyro_vetoed == 3 and detection.gyro_units_given
    assert detection.gyro_vetoed_deg_s == pytest.approx(3.0, abs=0.1)
    [note] = [render(n, {"min_pose": "--min-pose", "window": "--window"})
              for n in pipeline.recording_notes(detection, detection.poses) if "gyro" in n]
    assert "the gyro (in deg/s as stated) finds moving: they turn a median 3 °/s across " \
           "gravity about its still level, beyond the gate's 0.5 °/s" in note
    assert note.endswith("hold each pose still (rest it on something) and longer, or detect "
                         "shorter holds with --min-pose and --window")
    assert "so counts" not in note and "gyro_units" not in note


_SET2 = Path(__file__).resolve().parents[3] / "shared" / "data" / "mpu6050_hmc5883l" / "set-2"


@pytest.mark.skipif(not _SET2.exists(), reason="../shared/data is not here")
@pytest.mark.parametrize("name, words", [
    ("full-sphere", "the accel-still stretches tilt at 4 °/s, and the gyro reads 61.6 per rad/s"),
    ("unmoved-with-x-pointing-forward", "still noise 0.013/√Hz: deg/s"),
])
def test_the_mpu6050_gyro_is_deg_s_whether_its_holds_turn_or_not(name, words):
    # The tumble's accel-still stretches turn at ~4 °/s: a "noise" of 1.7/√Hz that is
    # motion, which the accelerometer's tilt shows at 57 gyro units per rad/s (deg/s).
    import warnings

    from fieldcal import api

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reduced = pipeline.reduce(api.read(_SET2 / name), SETTINGS, keep_motions=False)
    detection = static.detect(reduced.blocks, timed=True, rate_hz=reduced.rate_hz,
                              settings=SETTINGS)
    assert detection.gyro_units_recognised == "deg/s"
    assert words in detection.gyro_units_reason


def test_the_package_states_its_public_names():
    # static.X keeps working for every caller: the blocks, the poses, and the detector.
    assert all(hasattr(static, name) for name in static.__all__)
    assert static.Blocks.__module__ == "fieldcal.static.blocks"
    assert static.Pose.__module__ == "fieldcal.static.poses"
    assert static.detect.__module__ == "fieldcal.static.detection"
