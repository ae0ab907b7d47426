"""Tests of fieldcal.simulate: the simulator must reproduce its own stated truth exactly."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fieldcal.model import AccelModel
from fieldcal.simulate import (
    EARTH_RATE_RAD_S,
    POSE_SETS,
    SimConfig,
    Simulation,
    default_accel_model,
    pose_directions,
    raw_per_m_s2,
    simulate,
)

G = 9.80665
TRIM_S = 0.2

#: Noise-free, translation-free recording: every reading is an exact function of the pose.
CLEAN = dict(accel_noise=0.0, gyro_noise_rad_s=0.0, translation_m_s2=0.0)


def run(seed: int = 0, **kwargs: object) -> Simulation:
    return simulate(SimConfig(**kwargs), np.random.default_rng(seed))


def hold_rows(sim: Simulation, k: int, trim_s: float = TRIM_S) -> np.ndarray:
    start, end = sim.holds[k]
    return (sim.t_s >= start + trim_s) & (sim.t_s < end - trim_s)


def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(rotvec)
    if angle == 0:
        return np.eye(3)
    kx, ky, kz = rotvec / angle
    k = np.array([[0, -kz, ky], [kz, 0, -kx], [-ky, kx, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


# -- layout --------------------------------------------------------------------------------
@pytest.mark.parametrize("poses,count", [("faces-corners", 14), ("faces", 6), ("corners", 8),
                                         ("edges", 12)])
def test_shapes_and_timeline(poses: str, count: int) -> None:
    cfg = SimConfig(poses=poses, rate_hz=50.0, hold_s=4.0, rest_s=3.0, move_s=1.5)
    sim = simulate(cfg, np.random.default_rng(1))
    n = len(sim.t_s)
    assert n == round(cfg.duration_s * cfg.rate_hz)
    assert sim.accel_raw.shape == (n, 3) and sim.gyro_raw is not None
    assert sim.gyro_raw.shape == (n, 3)
    assert sim.t_s[0] == 0.0
    np.testing.assert_allclose(np.diff(sim.t_s), 1 / cfg.rate_hz, rtol=1e-9)
    assert sim.holds.shape == (count, 2) and sim.directions.shape == (count, 3)
    assert sim.creeping.shape == sim.disturbed.shape == sim.bump_start_s.shape == (count,)
    np.testing.assert_allclose(np.linalg.norm(sim.directions, axis=1), 1.0, atol=1e-12)
    # Holds are ordered, separated by one move each, and the first includes the rest.
    np.testing.assert_allclose(sim.holds[:, 1] - sim.holds[:, 0],
                               [cfg.rest_s + cfg.hold_s] + [cfg.hold_s] * (count - 1))
    np.testing.assert_allclose(sim.holds[1:, 0] - sim.holds[:-1, 1], cfg.move_s)
    assert sim.holds[0, 0] == 0.0 and sim.holds[-1, 1] == pytest.approx(cfg.duration_s)
    assert sim.t_s[-1] < sim.holds[-1, 1]
    assert np.all(np.isfinite(sim.accel_raw)) and np.all(np.isfinite(sim.gyro_raw))
    assert not sim.accel_raw.flags.writeable


def test_without_gyro() -> None:
    assert run(gyro=False).gyro_raw is None


def test_same_seed_same_recording() -> None:
    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a.accel_raw, b.accel_raw)
    np.testing.assert_array_equal(a.gyro_raw, b.gyro_raw)
    assert not np.array_equal(a.accel_raw, c.accel_raw)


# -- accelerometer -------------------------------------------------------------------------
def test_hold_readings_equal_model_of_gravity() -> None:
    sim = run(**CLEAN, hand_tremor_m_s2=0.0)
    model = sim.config.accel_model
    assert isinstance(model, AccelModel)
    for k in range(len(sim.holds)):
        expected = model.to_raw(G * sim.directions[k])
        readings = sim.accel_raw[hold_rows(sim, k)]
        np.testing.assert_allclose(readings.mean(axis=0), expected, rtol=0, atol=1e-9)
        np.testing.assert_allclose(readings, np.broadcast_to(expected, readings.shape),
                                   rtol=0, atol=1e-9)


def test_hold_directions_follow_pose_set() -> None:
    # Each hold's 'up' is its nominal edge direction, tilted by at most tilt_deg.
    sim = run(5, poses="edges", tilt_deg=2.0)
    nominal = pose_directions("edges", None, np.random.default_rng(0), tilt_deg=0.0)
    tilt = [angle_deg(u, v) for u, v in zip(sim.directions, nominal, strict=True)]
    assert max(tilt) <= 2.0 + 1e-9 and min(tilt) > 0.0


def test_calibrated_norm_is_gravity_everywhere_without_translation() -> None:
    # Pure rotation about the sensor never changes the specific-force norm, moves included.
    sim = run(**CLEAN, gravity_m_s2=9.81)
    norm = np.linalg.norm(sim.config.accel_model.apply(sim.accel_raw), axis=1)
    np.testing.assert_allclose(norm, 9.81, rtol=0, atol=1e-9)
    # ...whereas the raw norm is off by the error model.
    assert np.max(np.abs(np.linalg.norm(sim.accel_raw, axis=1) - 9.81)) > 0.1


def test_translation_shows_only_during_moves() -> None:
    sim = run(accel_noise=0.0, translation_m_s2=0.5)
    error = np.abs(np.linalg.norm(sim.config.accel_model.apply(sim.accel_raw), axis=1) - G)
    in_hold = np.zeros(len(sim.t_s), dtype=bool)
    for k in range(len(sim.holds)):
        in_hold |= hold_rows(sim, k, trim_s=0.0)
    assert np.max(error[in_hold]) < 1e-9
    assert 0.1 < np.max(error[~in_hold]) <= 0.5 + 1e-9


def test_noise_std_in_raw_units() -> None:
    sim = run(2, accel_units="counts", accel_noise=0.02, translation_m_s2=0.0)
    sigma = sim.truth()["accel"]["noise_std"]
    assert sigma == pytest.approx(0.02 * 2048 / G)
    residuals = np.vstack([sim.accel_raw[hold_rows(sim, k)] - sim.accel_raw[hold_rows(sim, k)]
                           .mean(axis=0) for k in range(len(sim.holds))])
    np.testing.assert_allclose(residuals.std(axis=0), sigma, rtol=0.05)


def test_hand_tremor_passes_through_the_sensor_model() -> None:
    sim = run(accel_noise=0.0, hand_tremor_m_s2=0.05)
    calibrated = sim.config.accel_model.apply(sim.accel_raw[hold_rows(sim, 3)])
    spread = calibrated - G * sim.directions[3]
    assert np.std(spread, axis=0) == pytest.approx(np.full(3, 0.05), rel=0.1)


def test_quantisation_gives_multiples_of_the_quantum() -> None:
    quantum = 0.0383
    sim = run(accel_quantum=quantum)
    steps = sim.accel_raw / quantum
    np.testing.assert_allclose(steps, np.round(steps), rtol=0, atol=1e-9)
    assert len(np.unique(sim.accel_raw[:, 2])) > 10


def test_saturation_clips() -> None:
    sim = run(accel_range=8.0)
    assert np.max(np.abs(sim.accel_raw)) == 8.0
    assert np.sum(np.abs(sim.accel_raw) == 8.0) > 100
    unclipped = run(accel_range=math.inf)
    assert np.max(np.abs(unclipped.accel_raw)) > 8.0
    untouched = np.abs(unclipped.accel_raw) < 8.0
    np.testing.assert_array_equal(sim.accel_raw[untouched], unclipped.accel_raw[untouched])


@pytest.mark.parametrize("units,nominal", [("m/s^2", G), ("g", 1.0), ("counts", 2048.0)])
def test_units(units: str, nominal: float) -> None:
    sim = run(accel_units=units, **CLEAN)
    assert sim.config.accel_model.allclose(default_accel_model(units))
    norm = np.linalg.norm(sim.accel_raw, axis=1)
    # Bias ≤ 0.04 g and scale within 2 %: the raw norm stays within 6 % of one g.
    np.testing.assert_allclose(norm, nominal, rtol=0.06)
    calibrated = np.linalg.norm(sim.config.accel_model.apply(sim.accel_raw), axis=1)
    np.testing.assert_allclose(calibrated, G, rtol=1e-12)


def test_raw_per_m_s2_rejects_unknown_unit() -> None:
    assert raw_per_m_s2("g") == pytest.approx(1 / G)
    with pytest.raises(ValueError, match="Expected `units`"):
        raw_per_m_s2("mg")


# -- gyroscope -----------------------------------------------------------------------------
def test_gyro_hold_mean_is_bias_plus_earth_rate() -> None:
    bias = np.array([0.003, -0.002, 0.004])
    sim = run(**CLEAN, latitude_deg=30.0)
    for k in range(len(sim.holds)):
        rate = sim.gyro_raw[hold_rows(sim, k)].mean(axis=0) - bias
        assert np.linalg.norm(rate) == pytest.approx(EARTH_RATE_RAD_S, abs=1e-12)
        # The component along 'up' is the vertical Earth rate ω·sin(latitude).
        assert rate @ sim.directions[k] == pytest.approx(EARTH_RATE_RAD_S * 0.5, abs=1e-12)


def test_gyro_without_earth_rate_reads_bias_at_rest() -> None:
    sim = run(**CLEAN, earth_rate=False)
    rows = hold_rows(sim, 0)
    np.testing.assert_allclose(sim.gyro_raw[rows], np.broadcast_to(
        sim.config.gyro_bias_rad_s, (rows.sum(), 3)), atol=1e-15)


@pytest.mark.parametrize("poses", ["faces-corners", "edges"])
def test_integrated_gyro_reproduces_up_change(poses: str) -> None:
    sim = run(7, poses=poses, **CLEAN, earth_rate=False, gyro_bias_rad_s=(0.0, 0.0, 0.0),
              gyro_scale=(1.0, 1.0, 1.0))
    dt = 1 / sim.config.rate_hz
    angles = []
    for k in range(1, len(sim.holds)):
        rows = (sim.t_s >= sim.holds[k - 1, 1]) & (sim.t_s < sim.holds[k, 0])
        delta = np.eye(3)
        for omega in sim.gyro_raw[rows]:
            delta = delta @ rotation_matrix(omega * dt)
        predicted = delta.T @ sim.directions[k - 1]
        assert angle_deg(predicted, sim.directions[k]) < 0.1
        angles.append(angle_deg(sim.directions[k - 1], sim.directions[k]))
    # The moves are real rotations, and they use more than one gyro axis.
    assert min(angles) > 30.0
    moving = np.abs(sim.gyro_raw) > 0.1
    assert np.all(moving.any(axis=0))


def test_gyro_scale_applies_to_rate() -> None:
    base = run(**CLEAN, earth_rate=False, gyro_bias_rad_s=(0.0, 0.0, 0.0))
    scaled = run(**CLEAN, earth_rate=False, gyro_bias_rad_s=(0.0, 0.0, 0.0),
                 gyro_scale=(1.1, 0.9, 1.05))
    np.testing.assert_allclose(scaled.gyro_raw, base.gyro_raw * [1.1, 0.9, 1.05], atol=1e-15)


# -- creep and knocks ----------------------------------------------------------------------
def test_creeping_hold_rotates_at_the_creep_rate() -> None:
    sim = run(11, **CLEAN, creep_poses=3, creep_rate_deg_s=1.5, earth_rate=False,
              gyro_bias_rad_s=(0.0, 0.0, 0.0))
    assert sim.creeping.sum() == 3 and not sim.creeping[0]
    model = sim.config.accel_model
    for k in range(len(sim.holds)):
        rows = np.flatnonzero(hold_rows(sim, k, trim_s=0.0))
        first, last = model.apply(sim.accel_raw[rows[[0, -1]]])
        turned = angle_deg(first, last)
        gyro_mean = sim.gyro_raw[rows].mean(axis=0)
        if sim.creeping[k]:
            elapsed = sim.t_s[rows[-1]] - sim.t_s[rows[0]]
            assert turned == pytest.approx(1.5 * elapsed, abs=1e-6)
            assert math.degrees(np.linalg.norm(gyro_mean)) == pytest.approx(1.5, abs=1e-9)
            # About a horizontal axis: the gyro rate is perpendicular to 'up'.
            assert abs(gyro_mean @ sim.directions[k]) < 1e-12
        else:
            assert turned < 1e-6
            assert np.linalg.norm(gyro_mean) < 1e-15


def test_gyro_and_accel_agree_through_creeps() -> None:
    # Integrate the gyro over the whole recording: every hold's 'up' must follow, so creeps
    # are carried into the next move rather than undone by a jump.
    sim = run(17, **CLEAN, creep_poses=4, creep_rate_deg_s=1.5, earth_rate=False,
              gyro_bias_rad_s=(0.0, 0.0, 0.0))
    dt = 1 / sim.config.rate_hz
    starts = np.searchsorted(sim.t_s, sim.holds[:, 0])
    up = sim.directions[0]
    for k in range(1, len(sim.holds)):
        for omega in sim.gyro_raw[starts[k - 1]:starts[k]]:
            up = rotation_matrix(omega * dt).T @ up
        assert angle_deg(up, sim.directions[k]) < 0.1
    calibrated = sim.config.accel_model.apply(sim.accel_raw)
    step = np.degrees(np.arccos(np.clip(np.sum(calibrated[1:] * calibrated[:-1], axis=1) / G**2,
                                        -1, 1)))
    assert step.max() < 2.5  # the fastest move, 180°·1.875/2 s, turns 1.7° per sample


def test_disturbed_hold_has_one_short_knock() -> None:
    sim = run(13, **CLEAN, disturbed_poses=2, bump_m_s2=4.0, bump_s=0.2)
    assert sim.disturbed.sum() == 2 and not sim.disturbed[0]
    model = sim.config.accel_model
    for k in range(len(sim.holds)):
        rows = hold_rows(sim, k, trim_s=0.0)
        error = np.linalg.norm(model.apply(sim.accel_raw[rows]) - G * sim.directions[k], axis=1)
        if sim.disturbed[k]:
            start = sim.bump_start_s[k]
            assert sim.holds[k, 0] < start < sim.holds[k, 1] - 0.2
            knocked = (sim.t_s[rows] >= start) & (sim.t_s[rows] < start + 0.2)
            assert 3.5 < error.max() <= 4.0 + 1e-9
            assert np.max(error[~knocked]) < 1e-9
        else:
            assert math.isnan(sim.bump_start_s[k])
            assert error.max() < 1e-9


# -- pose sets -----------------------------------------------------------------------------
@pytest.mark.parametrize("kind,count", [("faces", 6), ("corners", 8), ("faces-corners", 14),
                                        ("edges", 12)])
def test_fixed_pose_sets(kind: str, count: int) -> None:
    exact = pose_directions(kind, None, np.random.default_rng(0), tilt_deg=0.0)
    assert exact.shape == (count, 3)
    np.testing.assert_allclose(np.linalg.norm(exact, axis=1), 1.0, atol=1e-15)
    assert len({tuple(np.round(v, 9)) for v in exact}) == count
    tilted = pose_directions(kind, count, np.random.default_rng(0), tilt_deg=3.0)
    tilt = np.degrees(np.arccos(np.clip(np.sum(exact * tilted, axis=1), -1, 1)))
    assert np.all(tilt <= 3.0 + 1e-9) and np.all(tilt > 0.0)
    np.testing.assert_allclose(np.linalg.norm(tilted, axis=1), 1.0, atol=1e-15)


def test_nominal_fixed_sets() -> None:
    rng = np.random.default_rng(0)
    faces = pose_directions("faces", None, rng, tilt_deg=0.0)
    np.testing.assert_allclose(np.sort(np.abs(faces), axis=1), [[0, 0, 1]] * 6, atol=1e-15)
    corners = pose_directions("corners", None, rng, tilt_deg=0.0)
    np.testing.assert_allclose(np.abs(corners), 1 / math.sqrt(3), atol=1e-15)
    edges = pose_directions("edges", None, rng, tilt_deg=0.0)
    np.testing.assert_allclose(np.sort(np.abs(edges), axis=1),
                               [[0, 1 / math.sqrt(2), 1 / math.sqrt(2)]] * 12, atol=1e-15)


def test_random_pose_set_covers_the_sphere() -> None:
    directions = pose_directions("random", 4000, np.random.default_rng(0))
    assert directions.shape == (4000, 3)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(directions.mean(axis=0), 0.0, atol=0.05)
    octants = (directions > 0) @ [1, 2, 4]
    assert np.bincount(octants, minlength=8).min() > 400


@pytest.mark.parametrize("cap_deg", [20.0, 60.0])
def test_cap_stays_within_cap(cap_deg: float) -> None:
    directions = pose_directions("cap", 2000, np.random.default_rng(0), cap_deg=cap_deg)
    assert directions.shape == (2000, 3)
    polar = np.degrees(np.arccos(np.clip(directions[:, 2], -1, 1)))
    assert polar.max() <= cap_deg
    assert polar.max() > 0.95 * cap_deg
    # Uniform on the cap: the median polar angle halves the cap's area.
    expected = math.degrees(math.acos((1 + math.cos(math.radians(cap_deg))) / 2))
    assert np.median(polar) == pytest.approx(expected, abs=1.5)


def test_cap_recording_stays_within_cap() -> None:
    sim = run(poses="cap", n_poses=15, cap_deg=45.0)
    assert len(sim.holds) == 15
    assert np.all(np.degrees(np.arccos(sim.directions[:, 2])) <= 45.0)


def test_pose_set_names() -> None:
    rng = np.random.default_rng(0)
    for kind in POSE_SETS:
        assert len(pose_directions(kind, 5 if kind in ("random", "cap") else None, rng)) > 0
    with pytest.raises(ValueError, match="Expected `kind`"):
        pose_directions("sphere", 5, rng)
    with pytest.raises(ValueError, match="positive number of poses"):
        pose_directions("random", None, rng)
    with pytest.raises(ValueError, match="None or 6"):
        pose_directions("faces", 7, rng)


# -- configuration and truth ---------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    (dict(poses="sphere"), "`poses`"),
    (dict(poses="random"), "positive `n_poses`"),
    (dict(poses="faces", n_poses=5), "`n_poses`"),
    (dict(accel_units="mg"), "`units`"),
    (dict(hold_s=0.0), "`hold_s` > 0"),
    (dict(accel_noise=-1.0), "`accel_noise` >= 0"),
    (dict(poses="faces", creep_poses=6), "`creep_poses` <= 5"),
    (dict(disturbed_poses=1, hold_s=0.3), "`bump_s`"),
    (dict(gyro_bias_rad_s=(0.0, 0.0)), "3 values"),
])
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SimConfig(**kwargs)


def test_default_model_follows_units() -> None:
    model = SimConfig(accel_units="g").accel_model
    assert model.allclose(default_accel_model("g"))
    np.testing.assert_allclose(model.bias, np.array([0.25, -0.15, 0.35]) / G)
    np.testing.assert_allclose(model.scale, np.array([1.01, 0.985, 1.02]) / G)
    custom = AccelModel(bias=np.zeros(3), scale=np.ones(3), alpha=0.0, beta=0.0, gamma=0.0)
    assert SimConfig(accel_model=custom).accel_model is custom


def test_truth_is_json_and_complete() -> None:
    sim = run(creep_poses=1, disturbed_poses=1, accel_units="counts", accel_quantum=1.0)
    truth = json.loads(json.dumps(sim.truth(), allow_nan=False))
    cfg = sim.config
    assert set(truth["config"]) == {f.name for f in dataclasses.fields(SimConfig)}
    assert truth["config"]["accel_range"] is None
    assert truth["config"]["accel_units"] == "counts"
    accel = truth["accel"]
    assert accel["units"] == {"raw": "counts", "calibrated": "m/s^2"}
    assert accel["reference_norm"] == G
    recovered = AccelModel.from_correction(np.array(accel["correction"]["matrix"]),
                                           np.array(accel["correction"]["offset"]))
    assert recovered.allclose(cfg.accel_model)
    np.testing.assert_allclose(accel["correction"]["matrix"], cfg.accel_model.correction)
    assert accel["model"]["nonorthogonality"]["gamma"] == pytest.approx(math.radians(0.8))
    assert accel["noise_std"] == pytest.approx(cfg.accel_noise * 2048 / G)
    assert truth["gyro"]["model"]["bias"] == list(cfg.gyro_bias_rad_s)
    assert truth["gyro"]["earth_rate_rad_s"] == EARTH_RATE_RAD_S
    np.testing.assert_allclose(truth["holds_s"], sim.holds)
    np.testing.assert_allclose(truth["directions"], sim.directions)
    assert truth["creeping"] == sim.creeping.tolist() and sum(truth["creeping"]) == 1
    assert sum(b is not None for b in truth["bump_start_s"]) == 1
    assert run(gyro=False).truth()["gyro"] is None


def test_import_does_not_load_scipy() -> None:
    code = "import sys, fieldcal.simulate; print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=None)
    assert out.stdout.strip() == "False"
