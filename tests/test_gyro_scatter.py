"""The gyro's 1σ scaled by the scatter of its holds (pipeline.gyro, gyro.hold_scatter)."""

from __future__ import annotations

import numpy as np

from fieldcal import api, gyro, pipeline
from fieldcal.recording import Recording
from fieldcal.simulate import SimConfig, simulate
from tests.test_gyro import HAND

#: A bias that wanders from hold to hold by this much (1σ, rad/s per axis): 20x the white
#: noise of a 2 s hold's mean, as a real MEMS gyro's in-run instability does.
WANDER_RAD_S = 2e-4


def calibrated(seed: int, wander_rad_s: float) -> tuple[pipeline.GyroRun, np.ndarray]:
    """Fit a simulated gyro (no Earth rate, no G tried) whose bias steps by N(0, wander) per hold.

    Returns the fitted run and the true constant bias (raw rad/s) that the steps scatter about.
    """
    rng = np.random.default_rng(seed)
    sim = simulate(SimConfig(**{**HAND, "hold_s": 3.0, "earth_rate": False}), rng)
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
