"""The gyro's 1σ scaled by the scatter of its holds (pipeline.gyro, gyro.hold_scatter)."""

from __future__ import annotations

import numpy as np

from fieldcal import api, gyro, pipeline
from fieldcal.calibration import Calibration, GyroResult, calfile
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, Simulation, simulate
from tests.test_gyro import HAND

#: A bias that wanders from hold to hold by this much (1σ, rad/s per axis): 20x the white
#: noise of a 2 s hold's mean, as a real MEMS gyro's in-run instability does.
WANDER_RAD_S = 2e-4


def session(seed: int, wander_rad_s: float, *, earth_rate: bool = False
            ) -> tuple[pipeline.GyroRun, Simulation, pipeline.AccelRun]:
    """Fit a simulated gyro (no G tried) whose bias steps by N(0, wander) per hold.

    Returns the fitted run, the simulation and the accelerometer's run (its frame).
    """
    rng = np.random.default_rng(seed)
    sim = simulate(SimConfig(**{**HAND, "hold_s": 3.0, "earth_rate": earth_rate}), rng)
    assert sim.gyro_raw is not None and sim.holds is not None and sim.t_s is not None
    steps = rng.normal(0.0, wander_rad_s, size=(len(sim.holds), 3))
    # Each hold reads its own bias; the moves between them ramp from one to the next.
    edges, levels = np.ravel(sim.holds), np.repeat(steps, 2, axis=0)
    wander = np.column_stack([np.interp(sim.t_s, edges, levels[:, a]) for a in range(3)])
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw + wander,
                                      units={"accel": "m/s^2", "gyro": "rad/s"})
    # The accelerometer fitted as api.fit fits it; api.fit's own gyro fit (which tries G, 90 %
    # of the time of a seed) is not the one under test.
    analysis = api.analyse(recording, sensors=("accel", "gyro"))
    assert analysis.accel is not None
    accel = pipeline.fit(analysis.accel)
    assert isinstance(accel, pipeline.AccelRun)
    # A wandering bias can pass for a g-sensitive one, whose 1σ see the scatter already: the
    # constant-bias gyro is the one under test.
    run = pipeline.fit_gyro(pipeline.analyse_gyro(recording, accel), g_sensitivity=False)
    return run, sim, accel


def calibrated(seed: int, wander_rad_s: float) -> tuple[pipeline.GyroRun, np.ndarray]:
    """Fit a simulated gyro (no Earth rate, no G tried) whose bias steps by N(0, wander) per hold.

    Returns the fitted run and the true constant bias (raw rad/s) that the steps scatter about.
    """
    run, sim, _ = session(seed, wander_rad_s)
    return run, np.array(sim.config.gyro_bias_rad_s)


def test_a_wandering_bias_gets_1_sigma_that_cover_it_over_20_seeds() -> None:
    inside_today, inside, z = [], [], []
    for seed in range(20):
        run, truth = calibrated(seed, WANDER_RAD_S)
        scatter = run.hold_scatter
        assert scatter is not None and scatter.inflated and scatter.birge_ratio > 3
        error = np.abs(run.bias.bias - truth)
        inside.extend(error < run.bias.sigma)
        inside_today.extend(error < run.bias.sigma / scatter.birge_ratio)
        z.extend(error / run.bias.sigma)
        # The matrix's 1σ, scaled by the motions' residuals, cover it already (2/3 of the
        # errors on these seeds; scaled by the holds' Birge ratio too, all of them).
        assert run.fit is not None and run.choice is not None and run.fit is run.choice.fit
    print(f"bias coverage today {np.mean(inside_today):.2f}, scaled {np.mean(inside):.2f}, "
          f"mean z² {np.mean(np.square(z)):.2f}")
    assert np.mean(inside_today) < 0.3
    assert 0.5 <= np.mean(inside) <= 0.85


def test_a_clean_gyro_keeps_todays_1_sigma() -> None:
    run, _ = calibrated(1, 0.0)
    scatter = run.hold_scatter
    assert scatter is not None and not scatter.inflated and 0.7 < scatter.birge_ratio < 1.3
    assert np.array_equal(run.bias.sigma, gyro.still_bias([h for h in run.holds if len(h)]).sigma)


def test_the_summary_says_when_the_1_sigma_were_scaled() -> None:
    from fieldcal.report import gyro_lines

    run, _ = calibrated(2, WANDER_RAD_S)
    text = " ".join(" ".join(gyro_lines(run, ())).split())
    assert "the holds' means scatter beyond their noise (Birge ratio" in text
    assert "the bias 1σ scaled up to match" in text


def test_the_file_records_the_holds_birge_ratio_and_whether_the_bias_1_sigma_was_scaled() -> None:
    for seed, wander, scaled in ((2, WANDER_RAD_S, True), (1, 0.0, False)):
        run, _ = calibrated(seed, wander)
        scatter = run.hold_scatter
        assert scatter is not None
        result = pipeline.gyro_result(run)
        document = Calibration(sensors={"gyro": result}).to_dict()
        calfile.validate(document)
        holds = document["sensors"]["gyro"]["quality"]["holds"]
        usable = sum(len(h) >= 2 for h in run.holds)
        assert holds == {"birge_ratio": scatter.birge_ratio, "dof": 3 * usable - 3,
                         "bias_scaled": scaled}
        still = gyro.still_bias([h for h in run.holds if len(h)]).sigma
        assert np.allclose(result.bias_sigma, still * (scatter.birge_ratio if scaled else 1.0))
        back = GyroResult.from_dict(document["sensors"]["gyro"])
        assert back.holds == result.holds and back.hold_residuals is None
    # A file written before the record reads without it.
    del document["sensors"]["gyro"]["quality"]["holds"]
    calfile.validate(document)
    assert GyroResult.from_dict(document["sensors"]["gyro"]).holds is None


def test_the_holds_residuals_are_the_means_about_the_fit_in_deg_s() -> None:
    run, truth = calibrated(2, WANDER_RAD_S)
    residuals = pipeline.gyro_result(run).hold_residuals
    assert residuals is not None and run.fit is not None
    held = [h for h in run.holds if len(h) >= 2]
    means = np.array([h.mean(axis=0) for h in held])
    expected = np.degrees((means - run.fit.offset) @ run.fit.correction.T)
    # No G tried: the 'after' is the 'before', both the means about the constant bias.
    assert np.allclose(residuals.before_deg_s, expected, rtol=0, atol=1e-12)
    assert np.array_equal(residuals.after_deg_s, residuals.before_deg_s)
    # The scatter over the noise drawn is the Birge ratio the file records (about 5 here).
    scatter = run.hold_scatter
    assert scatter is not None and scatter.birge_ratio > 3
    ratio = np.sqrt(np.mean((residuals.before_deg_s / residuals.noise_deg_s) ** 2))
    assert abs(ratio / scatter.birge_ratio - 1) < 0.05


def test_the_holds_residuals_are_in_deg_s_whatever_the_raw_unit() -> None:
    """Offset-binary counts and rad/s of one simulated session: the same residuals and noise
    in °/s (the counts' quantum aside), so the figure's axes are the gyro's rate."""
    drawn = {}
    for units in ("rad/s", "counts"):
        extra = {"gyro_units": units, "gyro_offset": 32768.0} if units == "counts" else {}
        sim = simulate(SimConfig(**{**HAND, "hold_s": 3.0, **extra}), np.random.default_rng(7))
        recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                          units={"accel": "m/s^2", "gyro": units})
        done = api.fit(api.analyse(recording, sensors=("accel", "gyro")))
        assert done.calibration.gyro.hold_residuals is not None and done.gyro is not None
        drawn[units] = done.calibration.gyro.hold_residuals
        samples = np.array([n for h, n in zip(done.gyro.holds, done.gyro.hold_samples,
                                              strict=True) if len(h) >= 2])
    rad, counts = drawn["rad/s"], drawn["counts"]
    assert np.allclose(counts.noise_deg_s, rad.noise_deg_s, rtol=0.1)
    assert np.allclose(counts.after_deg_s, rad.after_deg_s, rtol=0,
                       atol=float(np.median(rad.noise_deg_s)))
    # The simulator's 0.0005 rad/s per sample over each hold's still samples.
    expected = np.degrees(5e-4 / np.sqrt(samples))
    assert np.allclose(np.median(rad.noise_deg_s / expected[:, None]), 1.0, atol=0.15)
