"""Tests of fieldcal.gyro on analytic rotations and on the simulator's known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal import gyro
from fieldcal.errors import InputError, InsufficientDataError
from fieldcal.simulate import SimConfig, Simulation, simulate

#: MEMS-like gyro: 1 % scale errors, six misalignment terms up to 0.8°.
MISALIGNMENT = tuple(math.radians(x) for x in (0.5, -0.3, 0.8, 0.2, -0.6, 0.4))
HAND = dict(poses="random", n_poses=31, hold_s=2.0, rest_s=2.0, move_s=1.0,
            gyro_scale=(1.01, 0.99, 1.02), gyro_misalignment=MISALIGNMENT)


def rotation(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle == 0:
        return np.eye(3)
    k = np.cross(np.eye(3), rotvec / angle)
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def angle_deg(r: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))


def motions_of(sim: Simulation, margin_s: float = 0.3, trim_s: float = 0.2
               ) -> tuple[list[gyro.Motion], list[np.ndarray]]:
    """Motions between consecutive holds, 'up' from the true accelerometer calibration."""
    t = sim.t_s
    assert t is not None and sim.holds is not None and sim.gyro_raw is not None
    accel = sim.config.raw_accel_model.apply(sim.accel_raw)
    ups, still = [], []
    for start, end in sim.holds:
        rows = (t >= start + trim_s) & (t < end - trim_s)
        ups.append(accel[rows].mean(axis=0))
        still.append(sim.gyro_raw[rows])
    motions = []
    for k in range(len(sim.holds) - 1):
        rows = (t >= sim.holds[k, 1] - margin_s) & (t < sim.holds[k + 1, 0] + margin_s)
        motions.append(gyro.Motion(t_s=t[rows], gyro_raw=sim.gyro_raw[rows], up_before=ups[k],
                                   up_after=ups[k + 1], accel_up=accel[rows]))
    return motions, still


def true_parameters(sim: Simulation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    truth = sim.truth()["gyro"]
    d = np.array(truth["model"]["matrix"])
    return d, np.diag(d), np.array(truth["model"]["misalignment"])


# -- integration ---------------------------------------------------------------------------
def coning(rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R(t) = Exp(a·t·z)·Exp(b·t·x), 300 and 200 °/s for 1 s: body rate up to 361 °/s."""
    a, b = math.radians(300.0), math.radians(200.0)
    t = np.arange(int(rate_hz) + 1) / rate_hz
    omega = np.array([rotation(-b * s * np.array([1.0, 0, 0])) @ [0, 0, a] + [b, 0, 0]
                      for s in t])
    return t, omega, rotation(np.array([0, 0, a])) @ rotation(np.array([b, 0, 0]))


def test_integrate_is_second_order_on_a_fast_coning_motion() -> None:
    errors = {}
    for rate_hz in (100.0, 1000.0):
        t, omega, exact = coning(rate_hz)
        errors[rate_hz] = angle_deg(gyro.integrate(t, omega).T @ exact)
    # Measured: 0.0305° at 100 Hz, 3.05e-4° at 1 kHz over 1 s of 300-361 °/s.
    assert errors[100.0] < 0.04
    assert errors[1000.0] < 4e-4
    assert errors[100.0] / errors[1000.0] == pytest.approx(100.0, rel=0.05)


def test_integrate_is_exact_about_a_fixed_axis_with_jittered_stamps() -> None:
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.005, 0.015, size=150))
    axis = np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)
    omega = np.outer(np.full(len(t), math.radians(400.0)), axis)
    expected = rotation(axis * math.radians(400.0) * (t[-1] - t[0]))
    np.testing.assert_allclose(gyro.integrate(t, omega), expected, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 60), st.data())
def test_integrate_composes_and_reverses_exactly(seed: int, n: int, data: st.DataObject) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.0, 0.02, size=n))
    omega = rng.normal(0.0, 6.0, size=(n, 3))
    whole = gyro.integrate(t, omega)
    split = data.draw(st.integers(1, n - 2))
    # The stretch is the product of its parts, and running it backwards undoes it.
    np.testing.assert_allclose(whole, gyro.integrate(t[:split + 1], omega[:split + 1])
                               @ gyro.integrate(t[split:], omega[split:]), atol=1e-12)
    np.testing.assert_allclose(whole @ gyro.integrate(-t[::-1], -omega[::-1]), np.eye(3),
                               atol=1e-12)
    np.testing.assert_allclose(whole @ whole.T, np.eye(3), atol=1e-12)


def test_integrate_refuses_time_going_back() -> None:
    with pytest.raises(InputError, match="non-decreasing"):
        gyro.integrate(np.array([0.0, 0.02, 0.01]), np.zeros((3, 3)))


def test_integrated_moves_are_the_simulators_rotations() -> None:
    sim = simulate(SimConfig(**HAND, accel_noise=0.0, gyro_noise_rad_s=0.0, earth_rate=False,
                             gyro_bias_rad_s=(0.0, 0.0, 0.0)), np.random.default_rng(3))
    motions, _ = motions_of(sim)
    correction = np.array(sim.truth()["gyro"]["correction"]["matrix"])
    for motion, rotvec in zip(motions, sim.motion_rotvecs, strict=True):
        r = gyro.integrate(motion.t_s, motion.gyro_raw @ correction.T)
        assert angle_deg(r.T @ rotation(rotvec)) < 0.05
        # The convention of fieldcal.gyro: R·u_after = u_before.
        assert math.degrees(math.acos(min(1.0, float(
            (r @ motion.up_after) @ motion.up_before)))) < 0.05


# -- bias ----------------------------------------------------------------------------------
def test_still_bias_resolves_counts_below_one_count_and_ignores_spikes() -> None:
    rng = np.random.default_rng(5)
    true = np.array([32768.3, 32767.6, 32770.45])
    holds = [np.round(true + 3.0 * rng.standard_normal((400, 3))) for _ in range(5)]
    holds[2][17] = [60000.0, 0.0, 60000.0]
    result = gyro.still_bias(holds)
    assert result.n_samples == 2000
    assert np.all(np.abs(result.bias - true) < 3 * result.sigma)
    np.testing.assert_allclose(result.sigma, 3.0 / math.sqrt(2000), rtol=0.15)


def test_still_bias_needs_samples() -> None:
    with pytest.raises(InsufficientDataError, match="static hold"):
        gyro.still_bias([np.zeros((0, 3))])


# -- recovery on the simulator -------------------------------------------------------------
def recover(seed: int, **kwargs: object) -> tuple[np.ndarray, np.ndarray, gyro.GyroFit,
                                                  np.ndarray, gyro.Observability]:
    config = SimConfig(**{**HAND, **kwargs})
    sim = simulate(config, np.random.default_rng(seed))
    motions, still = motions_of(sim)
    bias = gyro.still_bias(still).bias
    verdict = gyro.assess(motions, bias)
    start = gyro.first_estimate(motions, bias)
    result = gyro.fit(motions, bias)
    d, scale, misalignment = true_parameters(sim)
    scale_ppm = (result.scale / scale - 1.0) * 1e6
    # Relative start error: how far M₀·D is from the identity.
    start_error = np.abs(start @ d - np.eye(3)).max()
    assert verdict.ok, verdict.reasons
    return (scale_ppm, np.degrees(result.misalignment - misalignment), result,
            np.array([start_error]), verdict)


@pytest.mark.parametrize("layout", [
    dict(),
    dict(gyro_units="counts", gyro_offset=32768.0),
])
def test_recovers_scale_and_misalignment_from_30_hand_motions(layout: dict) -> None:
    scale_ppm, misalignment_deg, z_scores, residuals, loo = [], [], [], [], []
    for seed in range(3):
        scale, misalignment, result, start_error, _ = recover(seed, **layout)
        # No guess: the linear start lands within 2 % of the truth, raw counts included.
        assert start_error[0] < 0.02
        assert result.converged
        scale_ppm.append(scale)
        misalignment_deg.append(misalignment)
        z_scores.extend(scale * 1e-6 * result.scale / result.scale_sigma)
        z_scores.extend(np.radians(misalignment) / result.misalignment_sigma)
        residuals.append(result.residual_deg)
        loo.append(result.loo_residual_deg)
    # Measured (rad/s; counts): median |scale error| 18.5; 17.7 ppm (max 83), median
    # |misalignment error| 0.0011° (max 0.0044°), per-motion rms 0.011°, leave-one-out rms
    # 0.013°, 70 % of the errors inside 1σ and 96 % inside 2σ.
    assert np.median(np.abs(scale_ppm)) < 200.0
    assert np.max(np.abs(scale_ppm)) < 400.0
    assert np.median(np.abs(misalignment_deg)) < 0.01
    assert np.max(np.abs(misalignment_deg)) < 0.03
    residual = np.concatenate(residuals)
    held_out = np.concatenate(loo)
    assert math.sqrt(np.mean(residual**2)) < 0.03
    assert np.all(held_out >= residual - 1e-9)
    assert math.sqrt(np.mean(held_out**2)) < 1.5 * math.sqrt(np.mean(residual**2))
    # The 1σ are honest: about 68 % / 95 % of the 27 errors inside 1σ / 2σ.
    z = np.abs(np.array(z_scores))
    assert 0.4 < np.mean(z < 1.0) < 0.9
    assert np.mean(z < 2.0) > 0.8


def test_recovers_at_1_khz_and_with_axes_of_either_sign() -> None:
    config = SimConfig(**{**HAND, "rate_hz": 1000.0, "gyro_noise_rad_s": 0.0005 * math.sqrt(10),
                          "gyro_units": "counts"})
    sim = simulate(config, np.random.default_rng(4))
    motions, still = motions_of(sim)
    # A gyro mounted with its y and z axes reversed: the fit needs no sign convention.
    flip = np.array([1.0, -1.0, -1.0])
    motions = [gyro.Motion(t_s=m.t_s, gyro_raw=m.gyro_raw * flip, up_before=m.up_before,
                           up_after=m.up_after, accel_up=m.accel_up) for m in motions]
    bias = gyro.still_bias([s * flip for s in still]).bias
    result = gyro.fit(motions, bias)
    d, scale, misalignment = true_parameters(sim)
    np.testing.assert_allclose(result.correction * flip, np.linalg.inv(d), rtol=0,
                               atol=5e-4 * np.abs(np.linalg.inv(d)).max())
    np.testing.assert_allclose(np.abs(result.scale), scale, rtol=2e-4)
    assert result.residual_deg.max() < 0.03


# -- observability -------------------------------------------------------------------------
def synthetic(axes: np.ndarray, angles_deg: np.ndarray, ups: np.ndarray) -> list[gyro.Motion]:
    """Constant-rate motions of 1 s at 100 Hz about platform ``axes`` from 'up' ``ups``."""
    t = np.arange(101) / 100.0
    motions = []
    for axis, angle, up in zip(axes, np.radians(angles_deg), ups, strict=True):
        axis = axis / np.linalg.norm(axis)
        along = np.array([rotation(axis * angle * s).T @ up for s in t])
        motions.append(gyro.Motion(t_s=t, gyro_raw=np.tile(axis * angle, (len(t), 1)),
                                   up_before=up, up_after=along[-1], accel_up=along))
    return motions


def random_units(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_spread_motions_are_observable_and_fit_exactly() -> None:
    rng = np.random.default_rng(8)
    motions = synthetic(random_units(rng, 12), rng.uniform(60, 150, 12), random_units(rng, 12))
    verdict = gyro.assess(motions, np.zeros(3))
    assert verdict.ok and verdict.reasons == () and verdict.n_tilting >= 10
    result = gyro.fit(motions, np.zeros(3))
    np.testing.assert_allclose(result.correction, np.eye(3), atol=1e-9)
    assert result.residual_deg.max() < 1e-6 and result.converged
    # Given a start, the fit needs no accelerometer during the motions.
    bare = [gyro.Motion(t_s=m.t_s, gyro_raw=m.gyro_raw, up_before=m.up_before,
                        up_after=m.up_after) for m in motions]
    restarted = gyro.fit(bare, np.zeros(3), start=1.05 * np.eye(3))
    np.testing.assert_allclose(restarted.correction, np.eye(3), atol=1e-9)
    with pytest.raises(InputError, match="accel_up"):
        gyro.first_estimate(bare, np.zeros(3))
    assert gyro.assess(bare, np.zeros(3)).ok


def test_motions_about_one_axis_are_refused_with_advice() -> None:
    rng = np.random.default_rng(9)
    axes = np.tile([1.0, 0.0, 0.0], (12, 1)) + 0.01 * rng.standard_normal((12, 3))
    motions = synthetic(axes, rng.uniform(60, 150, 12), random_units(rng, 12))
    verdict = gyro.assess(motions, np.zeros(3))
    assert not verdict.ok
    assert any("one axis" in r and "X axis" in r for r in verdict.reasons)
    assert {"Add turns about the sensor's Y axis, held horizontal (a turn about gravity is "
            "invisible).",
            "Add turns about the sensor's Z axis, held horizontal (a turn about gravity is "
            "invisible)."} <= set(verdict.advice)
    assert verdict.axis_spread[1] < 0.02
    # Exactly one axis: the other columns of M are not in the equations at all, and the fit
    # says so rather than returning them.
    exact = synthetic(np.tile([1.0, 0.0, 0.0], (12, 1)), rng.uniform(60, 150, 12),
                      random_units(rng, 12))
    assert gyro.assess(exact, np.zeros(3)).condition == math.inf
    with pytest.raises(InsufficientDataError, match="assess"):
        gyro.fit(exact, np.zeros(3))


def test_motions_about_two_axes_only_are_refused() -> None:
    rng = np.random.default_rng(10)
    axes = np.column_stack([rng.standard_normal(12), rng.standard_normal(12), np.zeros(12)])
    verdict = gyro.assess(synthetic(axes, rng.uniform(60, 150, 12), random_units(rng, 12)),
                          np.zeros(3))
    assert not verdict.ok
    assert verdict.reasons == ("The rotation axes are too alike: no motion turns about the "
                               "sensor's Z axis.",)


def test_turns_about_gravity_only_are_refused() -> None:
    rng = np.random.default_rng(11)
    ups = random_units(rng, 12)
    verdict = gyro.assess(synthetic(ups, rng.uniform(60, 150, 12), ups), np.zeros(3))
    assert not verdict.ok and verdict.n_tilting == 0
    assert any("turns about gravity are invisible" in r for r in verdict.reasons)


def test_too_few_motions_are_a_verdict_not_an_error() -> None:
    rng = np.random.default_rng(12)
    motions = synthetic(random_units(rng, 4), rng.uniform(60, 150, 4), random_units(rng, 4))
    verdict = gyro.assess(motions, np.zeros(3))
    assert not verdict.ok and verdict.n_motions == 4
    assert any("Too few motions: 4" in r for r in verdict.reasons)
    assert not gyro.assess([], np.zeros(3)).ok
    with pytest.raises(InsufficientDataError, match="Too few motions"):
        gyro.fit(motions, np.zeros(3))


# -- the rate-norm method, the precision prediction and the Earth rate in the bias ----------
#: A fibre-optic gyro: 1e-6 rad/s per sample, bias of a few 0.1 °/h, scale errors of 0.1 %.
FOG = dict(poses="random", n_poses=20, hold_s=5.0, rest_s=1.0, move_s=1.0,
           gyro_noise_rad_s=1e-6, gyro_bias_rad_s=(2e-6, -1e-6, 3e-6),
           gyro_scale=(1.002, 0.998, 1.001), gyro_misalignment=MISALIGNMENT, latitude_deg=45.0)
#: A consumer MEMS gyro: 0.005 rad/s per sample, 0.01 rad/s bias.
MEMS = dict(poses="random", n_poses=20, hold_s=10.0, rest_s=1.0, move_s=1.0,
            gyro_noise_rad_s=0.005, gyro_bias_rad_s=(0.01, -0.01, 0.005), latitude_deg=45.0)


def hold_stats(sim: Simulation, trim_s: float = 0.3
               ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Gyro mean (P, 3), variance of that mean (P, 3) and samples of every hold."""
    t = sim.t_s
    assert t is not None and sim.holds is not None and sim.gyro_raw is not None
    holds = [sim.gyro_raw[(t >= start + trim_s) & (t < end - trim_s)] for start, end in sim.holds]
    means = np.array([h.mean(axis=0) for h in holds])
    var = np.array([h.var(axis=0, ddof=1) / len(h) for h in holds])
    return means, var, holds


def row_norms(d: np.ndarray) -> np.ndarray:
    """Scale of each sensing axis: invariant to the frame a norm fit cannot see."""
    return np.linalg.norm(d, axis=1)


def test_earth_rate_constant_is_the_simulators() -> None:
    from fieldcal.simulate import EARTH_RATE_RAD_S

    assert gyro.EARTH_RATE_RAD_S == EARTH_RATE_RAD_S


def test_fog_in_earth_rate_mode_recovers_scale_and_bias_to_their_sigma() -> None:
    z_scale, z_bias, ratio = [], [], []
    for seed in range(4):
        sim = simulate(SimConfig(**FOG), np.random.default_rng(seed))
        means, var, _ = hold_stats(sim)
        fitted = gyro.fit_rate_norm(means, var, gyro.EARTH_RATE_RAD_S, directions=sim.directions)
        assert fitted.prediction.ok
        assert fitted.prediction.noise_to_rate < 1e-3
        scale = row_norms(np.linalg.inv(fitted.correction))
        z_scale.extend((scale - row_norms(sim.config.gyro_matrix)) / fitted.sigma[3:6])
        z_bias.extend((fitted.offset - np.array(FOG["gyro_bias_rad_s"])) / fitted.sigma[:3])
        # The prediction (with 'up' standing in for the Earth-rate directions) is the fit's 1σ
        # to within the geometry the proxy misses.
        ratio.extend(fitted.prediction.scale_sigma / fitted.sigma[3:6])
        assert np.max(np.abs(fitted.residual_rad_s)) < 1e-6
        assert fitted.reference_rate_rad_s == gyro.EARTH_RATE_RAD_S
    # Scale to a few 1e-4 on a 1e-6 rad/s gyro in 5 s holds, errors consistent with the 1σ.
    assert np.sqrt(np.mean(np.square(z_scale))) < 2.0
    assert np.sqrt(np.mean(np.square(z_bias))) < 2.0
    assert 0.25 < np.median(ratio) < 4.0


def rate_table_means(rng: np.random.Generator, d: np.ndarray, bias: np.ndarray, rate: float,
                     pose_sigma: float, n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Pose means on a rate table turning at ``rate`` about 'up'; returns means and 'up'."""
    ups = random_units(rng, n)
    return (rate * ups) @ d.T + bias + pose_sigma * rng.standard_normal((n, 3)), ups


def test_rate_table_scale_errors_match_the_predicted_sigma() -> None:
    rng = np.random.default_rng(7)
    c = np.eye(3)
    c[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = MISALIGNMENT
    d = np.diag([1.01, 0.99, 1.02]) @ c * (180 / math.pi)  # a gyro in deg/s
    bias = np.array([0.5, -0.3, 0.2])  # deg/s
    rate = math.radians(10.0)
    pose_sigma = 1e-4 * 180 / math.pi  # deg/s: σ/r = 5.7e-4
    errors, predicted = [], []
    for _ in range(60):
        means, ups = rate_table_means(rng, d, bias, rate, pose_sigma)
        fitted = gyro.fit_rate_norm(means, np.full((20, 3), pose_sigma**2), rate,
                                    directions=ups, raw_per_rad_s=180 / math.pi)
        errors.append(row_norms(np.linalg.inv(fitted.correction)) / row_norms(d) - 1)
        predicted.append(fitted.prediction.scale_sigma)
    spread = np.std(errors, axis=0)
    assert np.all(np.abs(spread / np.median(predicted, axis=0) - 1) < 0.35)
    assert np.all(np.abs(np.mean(errors, axis=0)) < 3 * spread / math.sqrt(60))
    assert np.all(spread < 1e-3)


def test_rate_table_reference_is_the_norm_of_a_pose_mean_over_whole_turns() -> None:
    latitude = math.radians(45.0)
    earth = gyro.EARTH_RATE_RAD_S * np.array([0.0, math.cos(latitude), math.sin(latitude)])
    for rate in (math.radians(1.0), -math.radians(1.0), 1e-3):
        t = np.linspace(0.0, 3 * 2 * math.pi / abs(rate), 30001)[:-1]  # three whole turns
        # The table turns about world up; the device's 'up' is tilted on it by a fixed R0.
        r0 = rotation(np.array([0.7, -0.4, 0.2]))
        world = np.array([0.0, 0.0, rate]) + earth
        c, s = np.cos(rate * t), np.sin(rate * t)
        on_table = np.column_stack([c * world[0] + s * world[1], -s * world[0] + c * world[1],
                                    np.full_like(t, world[2])])
        body = on_table @ r0  # r0ᵀ·v for each row v
        expected = gyro.rate_table_reference(rate, 45.0)
        assert abs(np.linalg.norm(body.mean(axis=0)) - expected) < 1e-12
        assert abs(gyro.rate_table_reference(rate) - abs(rate)) == 0
        assert abs(expected - abs(rate)) > 0.5 * gyro.EARTH_RATE_RAD_S * math.sin(latitude)
    with pytest.raises(InputError):
        gyro.rate_table_reference(0.0)
    with pytest.raises(InputError):
        gyro.rate_table_reference(1.0, 91.0)


def test_mems_in_earth_rate_mode_is_refused_with_the_predicted_figure() -> None:
    sim = simulate(SimConfig(**MEMS), np.random.default_rng(3))
    means, var, _ = hold_stats(sim)
    prediction = gyro.predict_rate_norm(var, sim.directions, gyro.EARTH_RATE_RAD_S)
    assert not prediction.ok
    # 0.005 rad/s over 10 s at 100 Hz: 1.6e-4 rad/s per pose mean, twice the Earth rate.
    assert 1.5 < prediction.noise_to_rate < 3.0
    assert np.min(prediction.scale_sigma) > 0.5 and np.max(prediction.scale_sigma) > 1.0
    with pytest.raises(InsufficientDataError) as refused:
        gyro.fit_rate_norm(means, var, gyro.EARTH_RATE_RAD_S, directions=sim.directions)
    message = str(refused.value)
    assert message == prediction.message and "\n" not in message
    assert f"{100 * np.max(prediction.scale_sigma):.3g} %" in message
    assert "motions between poses" in message


def test_bias_instability_floors_the_prediction() -> None:
    ups = random_units(np.random.default_rng(2), 20)
    quiet = gyro.predict_rate_norm(np.full((20, 3), 1e-20), ups, gyro.EARTH_RATE_RAD_S)
    # A tactical MEMS: 0.5 °/h of bias wander keeps the scale near 3 % however long the hold.
    floored = gyro.predict_rate_norm(np.full((20, 3), 1e-20), ups, gyro.EARTH_RATE_RAD_S,
                                     bias_instability_rad_s=math.radians(0.5) / 3600)
    assert quiet.ok and np.max(quiet.scale_sigma) < 1e-5
    assert not floored.ok and 0.01 < np.max(floored.scale_sigma) < 0.2


def test_prediction_refuses_poses_that_cannot_determine_the_model() -> None:
    faces = np.repeat(np.vstack([np.eye(3), -np.eye(3)]), 2, axis=0)
    prediction = gyro.predict_rate_norm(np.full((12, 3), 1e-16), faces, 1.0)
    assert not prediction.ok and np.all(np.isinf(prediction.scale_sigma) |
                                        (prediction.scale_sigma > 1))


def earth_holds(rng: np.random.Generator, rotations: list[np.ndarray], bias: np.ndarray,
                noise: float, latitude_deg: float, samples: int = 200
                ) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Gyro holds (rad/s) at platform→world rotations; returns holds, 'up' and body north."""
    lat = math.radians(latitude_deg)
    earth = gyro.EARTH_RATE_RAD_S * np.array([0.0, math.cos(lat), math.sin(lat)])
    holds = [r.T @ earth + bias + noise * rng.standard_normal((samples, 3)) for r in rotations]
    ups = np.array([r.T @ np.array([0.0, 0.0, 1.0]) for r in rotations])
    north = np.array([r.T @ np.array([0.0, 1.0, 0.0]) for r in rotations])
    return holds, ups, north


def test_vertical_earth_rate_removal_leaves_the_horizontal_part_in_each_pose() -> None:
    rng = np.random.default_rng(5)
    rotations = [rotation(v) for v in rng.normal(size=(12, 3))]
    bias = np.array([1e-3, -2e-3, 5e-4])
    holds, ups, north = earth_holds(rng, rotations, bias, 0.0, 30.0, samples=1)
    means = np.array([h[0] for h in holds])
    left = gyro.remove_vertical_earth_rate(means, 2.0 * ups, 30.0) - bias
    horizontal = gyro.EARTH_RATE_RAD_S * math.cos(math.radians(30.0))
    np.testing.assert_allclose(left, horizontal * north, atol=1e-18)
    np.testing.assert_allclose(np.linalg.norm(left, axis=1), horizontal, rtol=1e-12)
    np.testing.assert_allclose(np.sum(left * ups, axis=1), 0.0, atol=1e-18)
    # In deg/s through a full D, the same in raw units.
    d = np.diag([1.01, 0.99, 1.0]) * 180 / math.pi
    raw = gyro.remove_vertical_earth_rate(means @ d.T, ups, 30.0, raw_per_rad_s=d)
    np.testing.assert_allclose(raw - bias @ d.T, left @ d.T, atol=1e-15)


def test_earth_rate_bias_averages_the_horizontal_rate_by_heading() -> None:
    rng = np.random.default_rng(11)
    bias = np.array([2e-4, -1e-4, 3e-4])
    latitude = 45.0
    horizontal = gyro.EARTH_RATE_RAD_S * math.cos(math.radians(latitude))
    tilts = [rotation(v) for v in rng.normal(size=(8, 3))]
    yaw = [rotation(np.array([0.0, 0.0, a])) for a in rng.uniform(-math.pi, math.pi, 8)]
    half_turn = rotation(np.array([0.0, 0.0, math.pi]))

    # Paired opposite headings at each 'up': the horizontal rate cancels, and the vertical
    # part is removed, so the bias comes out at its noise floor.
    paired = [y @ t for y, t in zip(yaw, tilts, strict=True)]
    paired += [half_turn @ y @ t for y, t in zip(yaw, tilts, strict=True)]
    holds, ups, _ = earth_holds(rng, paired, bias, 1e-6, latitude)
    cancelled = gyro.earth_rate_bias(holds, ups, latitude)
    assert np.all(np.abs(cancelled.bias - bias) < 4 * cancelled.noise_sigma)
    np.testing.assert_allclose(cancelled.remainder_bound_rad_s, horizontal)
    raw = gyro.still_bias(holds)
    assert np.max(np.abs(raw.bias - bias)) > 10 * np.max(cancelled.noise_sigma)

    # Turned about the north axis only: the body north is the same in every pose, so all of
    # Ω cos φ stays, the most there can be.
    rolls = [rotation(np.array([0.0, a, 0.0])) for a in np.linspace(0, 2 * math.pi, 12)[:-1]]
    holds, ups, north = earth_holds(rng, rolls, bias, 1e-6, latitude)
    one_heading = gyro.earth_rate_bias(holds, ups, latitude)
    np.testing.assert_allclose(one_heading.bias - bias, horizontal * north[0], atol=1e-6 * 0.05)
    assert math.isclose(float(np.linalg.norm(one_heading.bias - bias)), horizontal, rel_tol=0.01)

    # Independent uniform headings: the remainder is random with the predicted heading_sigma.
    z = []
    for _ in range(200):
        rotations = [rotation(np.array([0.0, 0.0, a])) @ rotation(v) for a, v in
                     zip(rng.uniform(-math.pi, math.pi, 10), rng.normal(size=(10, 3)),
                         strict=True)]
        holds, ups, _ = earth_holds(rng, rotations, bias, 1e-7, latitude, samples=20)
        estimate = gyro.earth_rate_bias(holds, ups, latitude)
        assert np.all(np.abs(estimate.bias - bias) <= horizontal + 1e-6)
        z.append((estimate.bias - bias) / estimate.sigma)
    assert 0.8 < float(np.std(z)) < 1.2
    assert np.all(estimate.heading_sigma < horizontal / math.sqrt(10))


def test_earth_rate_bias_on_the_simulator_stays_within_its_sigma() -> None:
    sim = simulate(SimConfig(**FOG), np.random.default_rng(1))
    _, _, holds = hold_stats(sim)
    estimate = gyro.earth_rate_bias(holds, sim.directions, FOG["latitude_deg"])
    error = estimate.bias - np.array(FOG["gyro_bias_rad_s"])
    assert np.all(np.abs(error) < 3 * estimate.sigma)
    # On a fibre-optic gyro the unknown headings, not the noise, limit the static bias.
    assert np.all(estimate.heading_sigma > 100 * estimate.noise_sigma)
    assert estimate.n_samples == sum(len(h) for h in holds)


def test_earth_rate_bias_refuses_bad_input() -> None:
    with pytest.raises(InsufficientDataError):
        gyro.earth_rate_bias([np.zeros((0, 3))], np.array([[0.0, 0.0, 1.0]]), 45.0)
    with pytest.raises(InputError):
        gyro.earth_rate_bias([np.zeros((5, 3))], np.zeros((2, 3)), 45.0)
    with pytest.raises(InputError):
        gyro.remove_vertical_earth_rate(np.zeros((2, 3)), np.zeros((2, 3)), 45.0)


def test_rate_norm_frame_turns_the_fit_into_the_accelerometers_frame() -> None:
    sim = simulate(SimConfig(**FOG), np.random.default_rng(0))
    means, var, _ = hold_stats(sim)
    fitted = gyro.fit_rate_norm(means, var, gyro.EARTH_RATE_RAD_S, directions=sim.directions)
    truth = np.linalg.inv(sim.config.gyro_matrix)
    # The fit's own frame is off by the misalignment's rotation part (~0.5°) ...
    assert np.max(np.abs(fitted.correction - truth)) > 3e-3
    rot = gyro.rate_norm_frame(fitted, means, sim.directions, latitude_deg=45.0)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    # ... and to the noise (5e-4 relative in scale) once turned: the full M of the SPEC.
    assert np.max(np.abs(rot @ fitted.correction - truth)) < 2e-3
    u, _, vt = np.linalg.svd(rot @ fitted.correction @ np.linalg.inv(truth))
    assert angle_deg(u @ vt) < 0.1  # 0.03° here, 0.01°-0.11° over 8 seeds
    with pytest.raises(InsufficientDataError, match="latitude"):
        gyro.rate_norm_frame(fitted, means, sim.directions)

    rng = np.random.default_rng(4)
    c = np.eye(3)
    c[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = MISALIGNMENT
    d = np.diag([1.01, 0.99, 1.02]) @ c
    for rate in (0.2, -0.2):
        table, ups = rate_table_means(rng, d, np.array([1e-3, 2e-3, -1e-3]), rate, 1e-5)
        fitted = gyro.fit_rate_norm(table, np.full((20, 3), 1e-10), abs(rate), directions=ups)
        rot = gyro.rate_norm_frame(fitted, table, ups, rate_table_rad_s=rate)
        assert np.max(np.abs(rot @ fitted.correction - np.linalg.inv(d))) < 5e-4


def test_the_package_states_one_public_api_over_its_methods():
    import ast
    from pathlib import Path

    from fieldcal.gyro import choice, earthrate, gsens, motions, ratenorm, rotation

    methods = (choice, earthrate, gsens, motions, ratenorm, rotation)
    for name in gyro.__all__:
        owners = [m for m in methods if name in vars(m) and getattr(m, name) is getattr(gyro, name)]
        assert owners, name
    # The rotation algebra is written once: no other module defines a quaternion function.
    for module in (choice, earthrate, gsens, motions, ratenorm):
        tree = ast.parse(Path(module.__file__).read_text(encoding="utf-8"))
        defined = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert not {n for n in defined if n.startswith(("_q", "_compose", "_polar"))}, module
