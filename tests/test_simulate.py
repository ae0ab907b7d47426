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
    MagConfig,
    SimConfig,
    Simulation,
    default_accel_model,
    pose_directions,
    raw_per_m_s2,
    simulate,
)
from fieldcal.simulate.result import THERMAL_FIELDS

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


MISALIGNMENT = (0.01, -0.005, 0.012, 0.003, -0.008, 0.006)


def test_gyro_misalignment_applies_the_full_matrix() -> None:
    clean = dict(**CLEAN, earth_rate=False, gyro_bias_rad_s=(0.0, 0.0, 0.0),
                 gyro_scale=(1.1, 0.9, 1.05))
    base = run(**clean)
    skewed = run(**clean, gyro_misalignment=MISALIGNMENT)
    d = skewed.config.gyro_matrix
    assert d[0, 1] == 1.1 * 0.01 and d[2, 1] == 1.05 * 0.006 and d[1, 1] == 0.9
    # The same draws, so the same true rate: only D changes.
    np.testing.assert_allclose(skewed.gyro_raw, base.gyro_raw / [1.1, 0.9, 1.05] @ d.T,
                               atol=1e-14)
    truth = skewed.truth()["gyro"]
    assert truth["model"]["misalignment"] == list(MISALIGNMENT)
    np.testing.assert_allclose(np.array(truth["correction"]["matrix"]) @ truth["model"]["matrix"],
                               np.eye(3), atol=1e-14)


def test_gyro_misalignment_in_counts_is_in_the_truth() -> None:
    sim = run(gyro_units="counts", gyro_offset=32768.0, gyro_misalignment=MISALIGNMENT)
    truth = sim.truth()["gyro"]
    k = truth["raw_per_rad_s"]
    np.testing.assert_allclose(truth["model"]["matrix"], k * sim.config.gyro_matrix)
    np.testing.assert_allclose(np.array(truth["correction"]["matrix"]),
                               np.linalg.inv(k * sim.config.gyro_matrix))


def test_truth_names_the_rotation_of_every_move() -> None:
    sim = run(21, **CLEAN, earth_rate=False, gyro_bias_rad_s=(0.0, 0.0, 0.0),
              gyro_misalignment=MISALIGNMENT)
    motions = json.loads(json.dumps(sim.truth()))["motions"]
    assert len(motions) == len(sim.holds) - 1 == len(sim.motion_rotvecs)
    correction = np.linalg.inv(sim.config.gyro_matrix)
    dt = 1 / sim.config.rate_hz
    for k, motion in enumerate(motions):
        assert motion["poses"] == [k, k + 1]
        assert motion["start_s"] == sim.holds[k, 1] and motion["end_s"] == sim.holds[k + 1, 0]
        turn = rotation_matrix(np.array(motion["rotvec_rad"]))
        # Exp(rotvec) takes the 'up' after the move to the 'up' before it...
        assert angle_deg(turn @ sim.directions[k + 1], sim.directions[k]) < 1e-9
        # ...and is what the calibrated gyro integrates to over the move.
        rows = (sim.t_s >= motion["start_s"]) & (sim.t_s < motion["end_s"])
        integrated = np.eye(3)
        for omega in sim.gyro_raw[rows] @ correction.T:
            integrated = integrated @ rotation_matrix(omega * dt)
        assert math.degrees(np.linalg.norm(integrated - turn)) < 0.2
    assert run(point_set=True).truth()["motions"] is None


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
    (dict(gyro_misalignment=(0.0,) * 5), "6 values"),
    (dict(gyro_misalignment=(math.nan,) * 6), "all finite"),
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
    # G only for a g-sensitive gyro, the thermal fields only with a temperature: the other
    # truths stay as they were.
    assert set(truth["config"]) == {f.name for f in dataclasses.fields(SimConfig)} - {
        "gyro_g_sensitivity", *THERMAL_FIELDS}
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


# -- layouts of real logs (issue 5) --------------------------------------------------------
#: A 16-bit, ±8 g accelerometer written as offset binary.
OFFSET_BINARY = dict(accel_units="counts", accel_counts_per_g=4096.0, accel_offset=32768.0,
                     accel_quantum=1.0, accel_range=32767.0)


def test_offset_binary_counts() -> None:
    sim = run(**OFFSET_BINARY)
    raw = sim.accel_raw
    np.testing.assert_array_equal(raw, np.round(raw))
    assert raw.min() >= 0 and raw.max() <= 65535
    # Every axis swings about mid-scale by about one g (4096 counts), never near the rails.
    assert np.all(np.abs(np.median(raw, axis=0) - 32768) < 1000)
    norm = np.linalg.norm(raw - 32768, axis=1)
    np.testing.assert_allclose(np.median(norm), 4096, rtol=0.06)
    # The truth that includes the offset calibrates the readings to gravity.
    model = sim.config.raw_accel_model
    np.testing.assert_allclose(model.bias, sim.config.accel_model.bias + 32768)
    calibrated = np.linalg.norm(model.apply(raw[hold_rows(sim, 0)]).mean(axis=0))
    assert calibrated == pytest.approx(G, abs=0.01)
    # Same underlying recording as without the offset: it only changes how values are written.
    plain = run(**{**OFFSET_BINARY, "accel_offset": 0.0})
    np.testing.assert_array_equal(raw, plain.accel_raw + 32768)
    accel = sim.truth()["accel"]
    assert accel["zero_offset"] == 32768 and accel["counts_per_g"] == 4096
    np.testing.assert_allclose(accel["correction"]["offset"], model.bias)


def test_offset_binary_saturates_inside_the_word() -> None:
    # 32768 counts per g: every 1 g reading overflows the signed range and clips at a rail.
    sim = run(**{**OFFSET_BINARY, "accel_counts_per_g": 32768.0})
    assert sim.accel_raw.min() == 1 and sim.accel_raw.max() == 65535
    assert np.mean((sim.accel_raw == 1) | (sim.accel_raw == 65535)) > 0.05


def test_gyro_in_deg_s_is_the_rad_s_recording_in_degrees() -> None:
    base, sim = run(), run(gyro_units="deg/s")
    np.testing.assert_allclose(sim.gyro_raw, np.degrees(base.gyro_raw), rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(sim.accel_raw, base.accel_raw)
    gyro = sim.truth()["gyro"]
    assert gyro["units"] == {"raw": "deg/s", "calibrated": "rad/s"}
    assert gyro["raw_per_rad_s"] == pytest.approx(180 / math.pi)
    assert gyro["counts_per_dps"] is None
    # A 'rad/s' gyro column that reads 57x too much: moves reach far beyond 2π "rad/s".
    assert np.abs(sim.gyro_raw).max() > 2 * math.pi * 10


def test_gyro_offset_binary_counts() -> None:
    base = run(**CLEAN)
    sim = run(**CLEAN, gyro_units="counts", gyro_counts_per_dps=131.0, gyro_offset=32768.0)
    raw = sim.gyro_raw
    np.testing.assert_array_equal(raw, np.round(raw))
    assert 0 <= raw.min() and raw.max() <= 65535
    np.testing.assert_array_equal(raw, np.round(131.0 * np.degrees(base.gyro_raw)) + 32768)
    # The truth's correction takes counts back to rad/s within half a count.
    gyro = sim.truth()["gyro"]
    assert gyro["units"]["raw"] == "counts" and gyro["counts_per_dps"] == 131.0
    assert gyro["zero_offset"] == 32768.0
    assert gyro["raw_per_rad_s"] == pytest.approx(131.0 * 180 / math.pi)
    rate = (raw - gyro["correction"]["offset"]) @ np.array(gyro["correction"]["matrix"]).T
    lsb_rad_s = math.radians(1 / 131.0)
    assert np.max(np.abs(rate - (base.gyro_raw - sim.config.gyro_bias_rad_s))) <= 0.5 * lsb_rad_s
    assert gyro["bias_rad_s"] == list(sim.config.gyro_bias_rad_s)


def test_noisy_holds_have_the_factor_times_the_noise() -> None:
    sim = run(4, noisy_poses=3, noisy_factor=2.5)
    assert sim.noisy.sum() == 3 and not sim.noisy[0]
    accel_std = np.array([sim.accel_raw[hold_rows(sim, k)].std(axis=0).mean()
                          for k in range(len(sim.holds))])
    gyro_std = np.array([sim.gyro_raw[hold_rows(sim, k)].std(axis=0).mean()
                         for k in range(len(sim.holds))])
    quiet = accel_std[~sim.noisy].mean()
    np.testing.assert_allclose(accel_std[sim.noisy] / quiet, 2.5, rtol=0.08)
    np.testing.assert_allclose(accel_std[~sim.noisy] / quiet, 1.0, rtol=0.08)
    np.testing.assert_allclose(gyro_std[sim.noisy] / gyro_std[~sim.noisy].mean(), 2.5, rtol=0.08)
    truth = sim.truth()
    assert truth["noisy"] == sim.noisy.tolist()
    assert truth["accel"]["noisy_noise_std"] == pytest.approx(2.5 * truth["accel"]["noise_std"])
    # The noise is white motion around the pose: the hold's mean 'up' is still the pose, within
    # 4 standard errors of a mean of 2.5·0.01 m/s^2 noise.
    for k in np.flatnonzero(sim.noisy):
        rows = hold_rows(sim, k)
        mean = sim.config.accel_model.apply(sim.accel_raw[rows]).mean(axis=0)
        assert angle_deg(mean, sim.directions[k]) < math.degrees(
            4 * 0.025 / math.sqrt(rows.sum()) / G)


def test_noisy_holds_leave_the_rest_unchanged() -> None:
    assert run(noisy_poses=0, noisy_factor=3.0).noisy.sum() == 0
    plain = run(noisy_poses=0)
    np.testing.assert_array_equal(plain.accel_raw, run().accel_raw)


@pytest.mark.parametrize("spread", ["random", "path"])
def test_point_set_rows_are_independent_static_samples(spread: str) -> None:
    sim = run(3, point_set=True, n_points=400, point_spread=spread, accel_noise=0.01)
    assert sim.t_s is None and sim.holds is None
    assert sim.accel_raw.shape == sim.gyro_raw.shape == sim.directions.shape == (400, 3)
    assert sim.outliers.shape == sim.noisy.shape == (400,) and not sim.outliers.any()
    calibrated = sim.config.accel_model.apply(sim.accel_raw)
    residual = calibrated - G * sim.directions
    np.testing.assert_allclose(residual.std(axis=0), 0.01, rtol=0.15)
    np.testing.assert_allclose(residual.mean(axis=0), 0.0, atol=0.003)
    # Consecutive rows are different orientations: far beyond the noise.
    step = np.linalg.norm(np.diff(calibrated, axis=0), axis=1)
    assert np.min(step) > 50 * 0.01
    # Both spreads cover the whole sphere.
    np.testing.assert_allclose(sim.directions.mean(axis=0), 0.0, atol=0.1)
    assert np.bincount((sim.directions > 0) @ [1, 2, 4], minlength=8).min() > 25
    turns = [angle_deg(a, b) for a, b in zip(sim.directions[:-1], sim.directions[1:],
                                             strict=True)]
    if spread == "path":  # one slow, even turn: every step about the spacing of the points
        spacing = math.degrees(2 * math.sqrt(math.pi / 400))
        assert spacing * 0.8 < min(turns) and max(turns) < spacing * 1.2
    else:
        assert np.median(turns) > 60


def test_point_set_outliers() -> None:
    sim = run(5, point_set=True, n_points=100, point_outliers=4, bump_m_s2=3.0, **CLEAN)
    assert sim.outliers.sum() == 4
    error = np.linalg.norm(sim.config.accel_model.apply(sim.accel_raw) - G * sim.directions,
                           axis=1)
    np.testing.assert_allclose(error[sim.outliers], 3.0, atol=1e-9)
    assert np.max(error[~sim.outliers]) < 1e-9
    assert sim.truth()["outliers"] == sim.outliers.tolist()


def test_point_set_gyro_reads_bias_and_earth_rate() -> None:
    sim = run(point_set=True, n_points=50, **CLEAN, latitude_deg=30.0)
    rate = sim.gyro_raw - np.array(sim.config.gyro_bias_rad_s)
    np.testing.assert_allclose(np.linalg.norm(rate, axis=1), EARTH_RATE_RAD_S, rtol=1e-9)
    np.testing.assert_allclose(np.sum(rate * sim.directions, axis=1), EARTH_RATE_RAD_S * 0.5,
                               rtol=1e-9)


@pytest.mark.parametrize("burst", [2, 8, 25])
def test_bursty_stamps_keep_the_mean_rate(burst: int) -> None:
    sim = run(rate_hz=99.4, bursty=burst)
    plain = run(rate_hz=99.4)
    np.testing.assert_array_equal(sim.accel_raw, plain.accel_raw)
    np.testing.assert_array_equal(sim.gyro_raw, plain.gyro_raw)
    n = len(sim.t_s)
    diff = np.diff(sim.t_s)
    assert np.all(diff >= 0)
    # About (K − 1)/K of the differences are zero; the jumps are K/rate on average.
    assert np.mean(diff == 0) == pytest.approx(1 - 1 / burst, abs=0.03)
    assert np.mean(diff[diff > 0]) == pytest.approx(burst / 99.4, rel=0.05)
    if burst > 2:
        assert np.median(diff) == 0
    assert (n - 1) / (sim.t_s[-1] - sim.t_s[0]) == pytest.approx(99.4, rel=2 * burst / n)
    # A stamp is never before its sample and at most one burst later.
    true_t = np.arange(n) / 99.4
    lateness = sim.t_s - true_t
    assert lateness.min() >= 0 and lateness.max() < 1.5 * burst / 99.4
    assert sim.truth()["timestamps"] == {"rate_hz": 99.4, "bursty": burst,
                                         "stamp": "time of the last sample of its burst"}


def test_truth_of_the_new_layouts_is_json() -> None:
    for sim in (run(point_set=True, n_points=20, point_outliers=2, gyro_units="counts"),
                run(noisy_poses=2, bursty=5, **OFFSET_BINARY, gyro_units="deg/s")):
        truth = json.loads(json.dumps(sim.truth(), allow_nan=False))
        assert set(truth["config"]) == {f.name for f in dataclasses.fields(SimConfig)} - {
            "gyro_g_sensitivity", *THERMAL_FIELDS}  # only for a g-sensitive gyro, a temperature
        assert len(truth["noisy"]) == len(truth["outliers"]) == len(truth["directions"])
    assert truth["timestamps"]["bursty"] == 5 and sum(truth["noisy"]) == 2
    points = run(point_set=True, n_points=20).truth()
    assert points["holds_s"] is None and points["timestamps"] is None
    assert run().truth()["timestamps"]["stamp"] == "i / rate_hz"


@pytest.mark.parametrize("kwargs,match", [
    (dict(accel_counts_per_g=0.0), "`accel_counts_per_g` > 0"),
    (dict(accel_offset=math.nan), "finite `accel_offset`"),
    (dict(gyro_units="rpm"), "`gyro_units`"),
    (dict(gyro_counts_per_dps=-1.0), "`gyro_counts_per_dps` > 0"),
    (dict(noisy_factor=0.5), "`noisy_factor` >= 1"),
    (dict(noisy_poses=14), "`noisy_poses` <= 13"),
    (dict(noisy_poses=1, accel_noise=0.0), "`accel_noise` > 0"),
    (dict(bursty=1), "`bursty`"),
    (dict(bursty=-3), "`bursty` >= 0"),
    (dict(point_outliers=2), "without `point_set`"),
    (dict(point_set=True, n_points=0), "positive `n_points`"),
    (dict(point_set=True, creep_poses=1), "`creep_poses` = 0 with `point_set`"),
    (dict(point_set=True, bursty=4), "`bursty` = 0 with `point_set`"),
    (dict(point_set=True, n_points=3, point_outliers=4), "`point_outliers` <= `n_points`"),
    (dict(point_set=True, point_spread="grid"), "`point_spread`"),
])
def test_config_validation_of_the_new_layouts(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SimConfig(**kwargs)


# -- the command ---------------------------------------------------------------------------
def _cli(tmp_path, *args: str) -> tuple[list[str], np.ndarray, dict]:
    from fieldcal.cli import run as cli_run

    log, truth = tmp_path / "s.csv", tmp_path / "s.json"
    assert cli_run(["simulate", "-o", str(log), "--truth", str(truth), "--hold", "3",
                    *args]) == 0
    lines = log.read_text(encoding="utf-8").splitlines()
    values = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return lines[0].split(","), values, json.loads(truth.read_text(encoding="utf-8"))


def test_cli_writes_offset_binary_counts(tmp_path) -> None:
    header, values, truth = _cli(tmp_path, "--units", "counts", "--counts-per-g", "4096",
                                 "--accel-offset", "32768", "--quantum", "1", "--range",
                                 "32767", "--gyro-units", "counts", "--gyro-offset", "32768",
                                 "--gyro-counts-per-dps", "65.5")
    assert header == ["t", "ax", "ay", "az", "gx", "gy", "gz"]
    counts = values[:, 1:]
    np.testing.assert_array_equal(counts, np.round(counts))
    assert counts.min() >= 0 and counts.max() <= 65535
    assert truth["accel"]["zero_offset"] == 32768 and truth["accel"]["counts_per_g"] == 4096
    assert truth["gyro"]["units"]["raw"] == "counts" and truth["gyro"]["counts_per_dps"] == 65.5


def test_cli_writes_an_untimed_point_set(tmp_path, capsys) -> None:
    header, values, truth = _cli(tmp_path, "--points", "60", "--point-outliers", "3",
                                 "--point-spread", "path", "--no-gyro")
    assert "60 points" in capsys.readouterr().out
    assert header == ["ax", "ay", "az"] and values.shape == (60, 3)
    assert truth["holds_s"] is None and sum(truth["outliers"]) == 3
    assert truth["config"]["point_spread"] == "path"


def test_cli_writes_bursty_stamps_and_noisy_holds(tmp_path) -> None:
    header, values, truth = _cli(tmp_path, "--bursty", "10", "--noisy", "2", "--noisy-factor",
                                 "3", "--gyro-units", "deg/s", "--rate", "99.4")
    assert header[0] == "t"
    diff = np.diff(values[:, 0])
    assert np.median(diff) == 0 and np.all(diff >= 0)
    assert (len(diff)) / (values[-1, 0] - values[0, 0]) == pytest.approx(99.4, rel=0.01)
    assert sum(truth["noisy"]) == 2 and truth["config"]["noisy_factor"] == 3.0
    assert truth["gyro"]["units"]["raw"] == "deg/s"


@pytest.mark.parametrize("args,match", [
    (["--bursty", "1"], "--bursty"),
    (["--noisy-factor", "0.5"], "'--noisy-factor': 0.5 is not in the range 1<=x<=100"),
    (["--noisy", "20"], "--noisy <= 13"),
    (["--points", "0"], "--points"),
    (["--points", "5", "--creep", "1"], "--creep = 0 with --points"),
    (["--point-outliers", "2"], "--point-outliers = 0 without --points"),
    (["--counts-per-g", "0"], "'--counts-per-g': 0.0 is not in the range 0<x<=1e+09"),
    (["--gyro-counts-per-dps", "-1"], "-1.0 is not in the range 0<x<=1e+09"),
    (["--accel-offset", "inf"], "'--accel-offset': inf is not in the range -1e+09<=x<=1e+09"),
    (["--gyro-scale", "1,1"], "'--gyro-scale': expected 3 finite numbers"),
    (["--gyro-scale", "1,x,1"], "'--gyro-scale': expected 3 finite numbers"),
    (["--gyro-scale", "1,-0.5,1"], "positive --gyro-scale"),
    (["--gyro-misalignment", "0,0,0,0,0,nan"], "'--gyro-misalignment': expected 6 finite"),
    (["--gyro-misalignment", "0,0,0,0,0,0,0"], "'--gyro-misalignment': expected 6 finite"),
    (["--gyro-bias", "0.1,0.2,inf"], "'--gyro-bias': expected 3 finite numbers"),
    (["--gyro-bias", ""], "'--gyro-bias': expected 3 finite numbers"),
    (["--gyro-noise", "-0.001"], "'--gyro-noise': -0.001 is not in the range 0<=x<=10"),
    (["--gyro-noise", "inf"], "'--gyro-noise': inf is not in the range 0<=x<=10"),
])
def test_cli_rejects_bad_layouts(tmp_path, capsys, args: list[str], match: str) -> None:
    from fieldcal.cli import run as cli_run

    out = tmp_path / "s.csv"
    assert cli_run(["simulate", "-o", str(out), "--truth", str(tmp_path / "t.json"),
                    *args]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


GYRO_TRUTH = ["--gyro-scale", "1.02,0.97,1.005", "--gyro-misalignment",
              "0.004,-0.002,0.003,0.001,-0.005,0.002"]


def test_cli_writes_the_gyro_truth(tmp_path) -> None:
    # Noise and bias off in both runs: with one seed, the flagged gyro must be D_g times the
    # default one, sample for sample, and the truth file must say so.
    quiet = ["--gyro-noise", "0", "--gyro-bias", "0,0,0", "--seed", "3"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _, plain, _ = _cli(tmp_path / "a", *quiet)
    _, flagged, truth = _cli(tmp_path / "b", *quiet, *GYRO_TRUTH)
    d = np.array(truth["gyro"]["model"]["matrix"])
    np.testing.assert_allclose(np.diag(d), [1.02, 0.97, 1.005])
    np.testing.assert_allclose(d[0, 1] / d[0, 0], 0.004)
    np.testing.assert_allclose(d[2, 0] / d[2, 2], -0.005)
    np.testing.assert_array_equal(plain[:, :4], flagged[:, :4])  # t and accel untouched
    np.testing.assert_allclose(flagged[:, 4:], plain[:, 4:] @ d.T, rtol=1e-7, atol=1e-12)
    assert np.abs(plain[:, 4:]).max() > 0.5  # the moves turn at rad/s rates


def test_cli_writes_the_gyro_bias_and_noise(tmp_path) -> None:
    _, values, truth = _cli(tmp_path, "--gyro-bias", "0.05,-0.02,0.01", "--gyro-noise", "0.002")
    first = (values[:, 0] >= 0.5) & (values[:, 0] < truth["holds_s"][0][1] - 0.5)
    still = values[first, 4:]
    # The Earth rate (7.3e-5 rad/s) and the mean's noise (0.002/√700) sit under the tolerance.
    np.testing.assert_allclose(still.mean(axis=0), [0.05, -0.02, 0.01], atol=3e-4)
    np.testing.assert_allclose(still.std(axis=0), 0.002, rtol=0.1)
    assert truth["gyro"]["bias_rad_s"] == [0.05, -0.02, 0.01]
    assert truth["gyro"]["noise_std"] == 0.002


def test_cli_gyro_defaults_are_the_simulators(tmp_path) -> None:
    from fieldcal.cli import cli

    _, _, truth = _cli(tmp_path)
    defaults = SimConfig()
    options = {p.name: p for p in cli.commands["simulate"].params}
    for name in ("gyro_scale", "gyro_misalignment", "gyro_noise_rad_s", "gyro_bias_rad_s"):
        value = getattr(defaults, name)
        assert truth["config"][name] == (list(value) if isinstance(value, tuple) else value)
        # The help states the default that the option leaves to SimConfig.
        text = ",".join(f"{x:g}" for x in value) if isinstance(value, tuple) else f"{value:g}"
        assert f"[default: {text}]" in (options[name].help or ""), name


# -- magnetometer and tumbling -------------------------------------------------------------
#: Noise-free magnetometer: its readings are exact functions of the attitude.
CLEAN_MAG = MagConfig(noise_uT=0.0)


def mag_calibrated(sim: Simulation, matrix: str = "correction") -> np.ndarray:
    """M·(raw − b) with the truth's correction (or its "aligned_matrix"/"symmetric_matrix")."""
    truth = json.loads(json.dumps(sim.truth()))["mag"]
    m = np.array(truth["correction"]["matrix"] if matrix == "correction" else truth[matrix])
    return (sim.mag_raw - np.array(truth["correction"]["offset"])) @ m.T


def dip_deg(mag: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Inclination of each mag vector below the plane normal to the specific force."""
    cos = np.sum(mag * accel, axis=1) / np.linalg.norm(mag, axis=1) / np.linalg.norm(accel, axis=1)
    return np.degrees(np.arcsin(-cos))


@pytest.mark.parametrize("layout", [
    dict(), dict(motion="tumble"), dict(motion="tumble", tumble_coverage="cap"),
    dict(motion="tumble", tumble_coverage="yaw"), dict(point_set=True, n_points=300),
    dict(point_set=True, n_points=50, gyro=False)])
def test_mag_truth_gives_the_field_norm_and_dip(layout: dict) -> None:
    mag = dataclasses.replace(CLEAN_MAG, field_uT=48.0, dip_deg=-35.0, declination_deg=12.0)
    sim = run(7, **CLEAN, **layout, mag=mag, rest_s=1.0, hold_s=2.0, tumble_s=20.0)
    calibrated = mag_calibrated(sim)
    np.testing.assert_allclose(np.linalg.norm(calibrated, axis=1), 48.0, rtol=1e-12)
    # Aligned to the accel platform frame: the angle to gravity is the dip, whatever the attitude.
    np.testing.assert_allclose(dip_deg(calibrated, sim.config.accel_model.apply(sim.accel_raw)),
                               -35.0, atol=1e-9)
    # Without R_ma the frame is the magnetometer's: the dip is off by up to the alignment.
    symmetric = mag_calibrated(sim, "symmetric_matrix")
    np.testing.assert_allclose(np.linalg.norm(symmetric, axis=1), 48.0, rtol=1e-12)
    off = np.abs(dip_deg(symmetric, sim.config.accel_model.apply(sim.accel_raw)) + 35.0)
    assert 0.3 < off.max() < np.linalg.norm(mag.alignment_deg) + 1e-9


def test_mag_leaves_the_other_triads_as_they_were() -> None:
    plain, with_mag = run(3, bursty=4), run(3, bursty=4, mag=MagConfig(bursts=2))
    np.testing.assert_array_equal(plain.accel_raw, with_mag.accel_raw)
    np.testing.assert_array_equal(plain.gyro_raw, with_mag.gyro_raw)
    np.testing.assert_array_equal(plain.t_s, with_mag.t_s)
    assert "mag" not in plain.truth() and plain.mag_raw is None
    points = run(3, point_set=True), run(3, point_set=True, mag=MagConfig())
    np.testing.assert_array_equal(points[0].gyro_raw, points[1].gyro_raw)


def test_mag_only_log_is_the_same_recording_with_a_symmetric_truth() -> None:
    full = run(5, mag=MagConfig(), motion="tumble", tumble_s=10.0)
    alone = run(5, mag=MagConfig(), motion="tumble", tumble_s=10.0, accel=False)
    assert alone.accel_raw is None
    np.testing.assert_array_equal(alone.mag_raw, full.mag_raw)
    np.testing.assert_array_equal(alone.gyro_raw, full.gyro_raw)
    alone = run(5, mag=MagConfig(), motion="tumble", tumble_s=10.0, accel=False, gyro=False)
    assert alone.accel_raw is None and alone.gyro_raw is None
    truth = alone.truth()
    assert truth["accel"] is None and truth["mag"]["frame"] == "symmetric"
    matrix = np.array(truth["mag"]["correction"]["matrix"])
    np.testing.assert_allclose(matrix, matrix.T, atol=1e-15)
    np.testing.assert_allclose(matrix, truth["mag"]["symmetric_matrix"])
    assert full.truth()["mag"]["correction"]["matrix"] == full.truth()["mag"]["aligned_matrix"]
    with pytest.raises(ValueError, match="at least one triad"):
        SimConfig(accel=False, gyro=False)


def test_mag_noise_units_quantisation_and_offset() -> None:
    base = dict(hard_iron_uT=(400.0, -250.0, 600.0), soft_iron=(1.5, 0.5, 1.0))
    sim = run(2, **CLEAN, mag=MagConfig(**base, noise_uT=0.4, units="gauss"))
    clean = run(2, **CLEAN, mag=MagConfig(**base, noise_uT=0.0, units="gauss"))
    # The noise is the sensor's, in raw units per axis (the correction then shapes it).
    assert sim.truth()["mag"]["noise_std"] == pytest.approx(0.004)
    np.testing.assert_allclose(np.std(sim.mag_raw - clean.mag_raw, axis=0), 0.004, rtol=0.05)
    # The raw ellipsoid has the axis ratio asked for, around a hard iron of 15 field norms.
    axes = np.linalg.svd(np.linalg.inv(sim.truth()["mag"]["correction"]["matrix"]),
                         compute_uv=False)
    assert axes.max() / axes.min() == pytest.approx(3.0)
    assert np.all(np.abs(sim.mag_raw.mean(axis=0)) > 2.0)  # gauss: 200 µT
    np.testing.assert_allclose(clean.mag_raw, 0.01 * run(2, **CLEAN, mag=MagConfig(
        **base, noise_uT=0.0)).mag_raw, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(mag_calibrated(clean), axis=1), 50.0, rtol=1e-12)
    counts = run(2, **CLEAN, mag=MagConfig(**base, noise_uT=0.0, units="counts", offset=32768.0))
    assert np.all(counts.mag_raw == np.round(counts.mag_raw))
    assert counts.truth()["mag"]["correction"]["offset"][0] == pytest.approx(
        400.0 / 0.15 + 32768.0)
    # Rounding to 0.15 µT per count leaves at most half a count per axis.
    error = np.abs(np.linalg.norm(mag_calibrated(counts), axis=1) - 50.0)
    assert 0.0 < error.max() < 0.5 * math.sqrt(3) * 0.15 / 0.5
    coarse = run(2, **CLEAN, mag=MagConfig(noise_uT=0.0, quantum=0.5))
    np.testing.assert_allclose(coarse.mag_raw / 0.5, np.round(coarse.mag_raw / 0.5), atol=1e-9)


@pytest.mark.parametrize("layout", [dict(), dict(motion="tumble", tumble_s=20.0),
                                    dict(point_set=True, n_points=400, point_spread="path")])
def test_mag_bursts_are_where_the_truth_says(layout: dict) -> None:
    mag = MagConfig(noise_uT=0.0, bursts=3, burst_samples=40, burst_uT=25.0)
    sim = run(4, **CLEAN, **layout, mag=mag)
    truth = sim.truth()["mag"]["outliers"]
    rows = np.array([o["rows"] for o in truth])
    assert len(rows) == 3 and np.all(rows[:, 1] - rows[:, 0] == 40)
    assert np.all(rows[1:, 0] >= rows[:-1, 1])  # in order, never overlapping
    first = 0 if sim.t_s is None else round(sim.config.rest_s * sim.config.rate_hz)
    assert rows[0, 0] >= first
    inside = np.zeros(len(sim.mag_raw), dtype=bool)
    for start, end in rows:
        inside[start:end] = True
    clean = run(4, **CLEAN, **layout, mag=dataclasses.replace(mag, burst_uT=0.0))
    extra = mag_calibrated(sim) - mag_calibrated(clean)
    np.testing.assert_allclose(extra[~inside], 0.0, atol=1e-9)
    for outlier, (start, end) in zip(truth, rows, strict=True):
        np.testing.assert_allclose(extra[start:end], np.tile(outlier["field_uT"], (40, 1)),
                                   atol=1e-9)
        assert np.linalg.norm(outlier["field_uT"]) == pytest.approx(25.0)
        if sim.t_s is not None:
            assert outlier["start_s"] == pytest.approx(start / sim.config.rate_hz)
    with pytest.raises(ValueError, match="mag.bursts"):
        SimConfig(point_set=True, n_points=100, mag=MagConfig(bursts=2, burst_samples=60))


@pytest.mark.parametrize("coverage,limit_deg", [("sphere", 180.0), ("cap", 40.0), ("yaw", 5.0)])
def test_tumble_covers_what_it_is_asked_to(coverage: str, limit_deg: float) -> None:
    layout = dict(motion="tumble", tumble_coverage=coverage, cap_deg=40.0, tilt_deg=5.0,
                  rate_hz=25.0)
    sim = run(6, **CLEAN, **layout)
    assert len(sim.t_s) == round((sim.config.rest_s + 60.0) * 25.0)
    up = _unit_rows(sim.config.accel_model.apply(sim.accel_raw))
    tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))
    if coverage == "sphere":
        # Every octant visited, the directions spread in every axis.
        octants = {tuple(row) for row in (up > 0).astype(int)}
        assert len(octants) == 8
        assert np.linalg.eigvalsh(up.T @ up / len(up)).min() > 0.15
    else:
        assert tilt.max() <= limit_deg + 1e-6 and tilt.max() > 0.9 * limit_deg
        # The heading turns: the horizontal field is seen from every side.
        field = _unit_rows(mag_calibrated(run(6, **CLEAN, **layout, mag=CLEAN_MAG)))
        azimuth = np.degrees(np.arctan2(field[:, 1], field[:, 0]))
        assert np.ptp(np.sort(azimuth)) > 350 and np.diff(np.sort(azimuth)).max() < 10
    # A slow rotation: under 60 °/s, continuous, starting and ending at rest (Earth rate).
    rate = np.linalg.norm(sim.gyro_raw - np.array(sim.config.gyro_bias_rad_s), axis=1)
    assert np.degrees(rate).max() < 60.0
    assert np.degrees(np.abs(np.diff(rate))).max() < 2.5  # °/s per sample at 25 Hz
    assert np.degrees(rate[-1]) < 0.1 and np.degrees(rate[: 25 * 5]).max() < 0.01


def test_tumble_gyro_integrates_to_the_attitude() -> None:
    sim = run(8, **CLEAN, motion="tumble", tumble_s=20.0, earth_rate=False)
    omega = sim.gyro_raw - np.array(sim.config.gyro_bias_rad_s)
    up = _unit_rows(sim.config.accel_model.apply(sim.accel_raw))
    r = np.eye(3)  # platform at the start -> platform now, integrated on the mean rate
    for k in range(len(omega) - 1):
        r = r @ rotation_matrix(0.5 * (omega[k] + omega[k + 1]) / sim.config.rate_hz)
    # 'up' now is the start's 'up' seen from the platform now.
    assert angle_deg(r.T @ up[0], up[-1]) < 0.05


def _unit_rows(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_cli_writes_a_mag_only_tumble(tmp_path, capsys) -> None:
    from fieldcal.cli import run as cli_run

    log, truth_path = tmp_path / "m.csv", tmp_path / "m.json"
    assert cli_run(["simulate", "-o", str(log), "--truth", str(truth_path), "--tumble",
                    "--tumble-duration", "10", "--no-accel", "--no-gyro", "--mag-units",
                    "counts", "--mag-offset", "32768", "--mag-bursts", "1", "--mag-field",
                    "47.5", "--mag-dip", "64", "--mag-hard-iron", "300,-120,80"]) == 0
    assert "tumbling" in capsys.readouterr().out
    header = log.read_text().splitlines()[0]
    assert header == "t,mx,my,mz"
    data = np.loadtxt(log, delimiter=",", skiprows=1)
    truth = json.loads(truth_path.read_text())
    mag = truth["mag"]
    assert (mag["field_norm_uT"], mag["dip_deg"], mag["units"]["raw"]) == (47.5, 64.0, "counts")
    assert truth["config"]["mag"]["hard_iron_uT"] == [300.0, -120.0, 80.0]
    assert len(mag["outliers"]) == 1 and mag["frame"] == "symmetric"
    start, end = mag["outliers"][0]["rows"]
    calibrated = (data[:, 1:] - mag["correction"]["offset"]) @ np.array(
        mag["correction"]["matrix"]).T
    norm = np.delete(np.linalg.norm(calibrated, axis=1), np.s_[start:end])
    assert np.abs(norm - 47.5).max() < 3.0  # 0.3 µT noise, 0.15 µT counts
    assert np.abs(norm.mean() - 47.5) < 0.05


def test_cli_mag_with_accel_and_points(tmp_path, capsys) -> None:
    from fieldcal.cli import run as cli_run

    log, truth_path = tmp_path / "p.csv", tmp_path / "p.json"
    assert cli_run(["simulate", "-o", str(log), "--truth", str(truth_path), "--points", "80",
                    "--mag", "--no-gyro"]) == 0
    assert log.read_text().splitlines()[0] == "ax,ay,az,mx,my,mz"
    truth = json.loads(truth_path.read_text())
    assert truth["mag"]["frame"] == "accel platform"
    assert truth["config"]["mag"] == json.loads(json.dumps(dataclasses.asdict(MagConfig())))
    assert cli_run(["simulate", "-o", str(tmp_path / "x.csv"), "--truth",
                    str(tmp_path / "x.json"), "--mag-dip", "95"]) == 2
    assert "'--mag-dip': 95.0 is not in the range -90<=x<=90" in capsys.readouterr().err
    assert cli_run(["simulate", "-o", str(tmp_path / "x.csv"), "--truth",
                    str(tmp_path / "x.json"), "--tumble", "--creep", "1"]) == 2
    assert "--creep = 0 with --tumble" in capsys.readouterr().err
