"""The g-sensitive gyro (fieldcal.gyro.gsens) on the simulator's known truth."""

from __future__ import annotations

import numpy as np

from fieldcal import gyro
from fieldcal.gyro import gsens
from fieldcal.simulate import SimConfig, Simulation, simulate
from tests.test_gyro import HAND, motions_of

#: A MEMS-like g-sensitivity, rad/s per m/s²: up to 0.06 °/s per g, cross terms too.
G_TRUE = np.radians(np.array([[0.05, 0.01, -0.02],
                              [-0.01, 0.06, 0.015],
                              [0.02, -0.01, -0.04]])) / gsens.STANDARD_GRAVITY


def g_config(g: np.ndarray | None) -> dict[str, object]:
    """The simulator's option for a gyro of g-sensitivity ``g`` (rad/s per m/s²), or none."""
    return {} if g is None else {"gyro_g_sensitivity": tuple(np.ravel(g))}


def observations(sim: Simulation, trim_s: float = 0.2, *, latitude: bool = True
                 ) -> tuple[list[gyro.Motion], gsens.HoldMeans, gyro.GyroFit]:
    motions, still = motions_of(sim)
    t = sim.t_s
    force = sim.config.raw_accel_model.apply(sim.accel_raw)
    forces = np.array([force[(t >= a + trim_s) & (t < b - trim_s)].mean(axis=0)
                       for a, b in sim.holds])
    means = np.array([s.mean(axis=0) for s in still])
    # The simulator's Earth rate at its latitude: the vertical part is known from 'up'.
    earth = gyro.vertical_earth_rate(forces, sim.config.latitude_deg)
    bias = gyro.still_bias(still)
    today = gyro.fit(motions, bias.bias)
    holds = gsens.HoldMeans(gyro_raw=means, force_m_s2=forces,
                            earth_rad_s=earth if latitude else None)
    return motions, holds, today


def run(seed: int, g: np.ndarray | None, *, latitude: bool = True, **kwargs: object):
    sim = simulate(SimConfig(**{**HAND, **g_config(g), **kwargs}), np.random.default_rng(seed))
    return observations(sim, latitude=latitude)


def test_hold_start_recovers_b_and_h_from_noise_free_holds() -> None:
    rng = np.random.default_rng(1)
    m = np.diag([0.01, 0.011, 0.009])
    h = np.linalg.inv(m) @ G_TRUE
    force = rng.normal(size=(12, 3))
    force *= 9.81 / np.linalg.norm(force, axis=1, keepdims=True)
    bias = np.array([3.0, -2.0, 1.0])
    holds = gsens.HoldMeans(gyro_raw=bias + force @ h.T, force_m_s2=force)
    b0, h0 = gsens.hold_start(holds, m)
    assert np.allclose(b0, bias) and np.allclose(h0, h)


def test_recovers_g_within_its_sigma_and_is_chosen() -> None:
    motions, holds, today = run(3, G_TRUE)
    choice = gsens.select_g_sensitivity(motions, holds, today)
    assert choice.chosen, choice.reason
    z = (choice.with_g.matrix - G_TRUE) / choice.with_g.sigma
    assert np.all(np.abs(z) < 4), z
    # The motions fit better with G than today's fit does.
    assert np.sqrt(np.mean(choice.with_g.fit.residual_deg**2)) < np.sqrt(
        np.mean(today.residual_deg**2))


def test_no_g_sensitivity_is_not_chosen() -> None:
    motions, holds, today = run(4, None)
    choice = gsens.select_g_sensitivity(motions, holds, today)
    assert not choice.chosen, choice.reason


def test_without_the_latitude_the_vertical_earth_rate_is_not_taken_for_g() -> None:
    # Seed 4 chose G at 0.0034 ± 0.001 °/s per g (isotropic: the vertical Earth rate) when
    # the yardstick had no isotropic term.
    motions, holds, today = run(4, None, latitude=False)
    choice = gsens.select_g_sensitivity(motions, holds, today)
    assert not choice.chosen, choice.reason
    motions, holds, today = run(3, G_TRUE, latitude=False)
    assert gsens.select_g_sensitivity(motions, holds, today).chosen


def test_g_sigma_is_honest_over_20_sessions() -> None:
    z = []
    for seed in range(20):
        motions, holds, today = run(100 + seed, G_TRUE, n_poses=21)
        fitted = gsens.fit_g_sensitivity(motions, holds, today)
        z.append(((fitted.matrix - G_TRUE) / fitted.sigma).ravel())
    z = np.concatenate(z)
    # 180 entries: the share inside 1σ is 68 % ± 3.5 % when honest, the mean z² 1 ± 0.1.
    assert 0.58 < np.mean(np.abs(z) < 1) < 0.78, np.mean(np.abs(z) < 1)
    assert 0.7 < np.mean(z**2) < 1.4, np.mean(z**2)


def calibrated(seed: int, g: np.ndarray | None, **kwargs: object):
    from fieldcal import api
    from fieldcal.recording import Recording

    sim = simulate(SimConfig(**{**HAND, "hold_s": 3.0, **g_config(g), **kwargs}),
                   np.random.default_rng(seed))
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                      units={"accel": "m/s^2", "gyro": "rad/s"})
    return recording, api.fit(api.analyse(recording, sensors=("accel", "gyro"),
                                             latitude=45.0))


def test_the_pipeline_keeps_g_where_the_gyro_has_it_and_says_so() -> None:
    from fieldcal.report import gyro_lines

    _, done = calibrated(5, G_TRUE)
    run = done.gyro
    assert run is not None and run.g_sensitivity is not None and run.g_sensitivity.chosen
    fitted = run.g_sensitivity.with_g
    assert np.all(np.abs(fitted.matrix - G_TRUE) < 4 * fitted.sigma)
    assert run.fit is fitted.fit and np.array_equal(run.bias.bias, fitted.fit.offset)
    text = "\n".join(gyro_lines(run, ()))
    assert "calibrated = M (raw - b) - G f" in text and "g-sens    G" in text
    assert "°/s per g" in text


def test_the_pipeline_without_g_is_todays_gyro() -> None:
    from fieldcal import pipeline
    from fieldcal.report import gyro_lines

    recording, done = calibrated(6, None)
    run = done.gyro
    assert run is not None and run.g_sensitivity is not None and not run.g_sensitivity.chosen
    assert run.fit is not None and run.choice is not None and run.fit is run.choice.fit
    # Bit for bit the fit that never tries G.
    assert isinstance(done.accel, pipeline.AccelRun)
    again = pipeline.fit_gyro(pipeline.analyse_gyro(recording, done.accel, latitude_deg=45.0),
                              g_sensitivity=False)
    assert again.fit is not None and again.g_sensitivity is None
    assert np.array_equal(again.fit.correction, run.fit.correction)
    assert np.array_equal(again.bias.bias, run.bias.bias)
    assert np.array_equal(again.bias.sigma, run.bias.sigma)
    text = "\n".join(gyro_lines(run, ()))
    assert "g-sens" not in text and "- G f" not in text
