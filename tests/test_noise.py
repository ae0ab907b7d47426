"""fieldcal.noise: the streaming Allan deviation, its figures and their intervals."""

import math

import numpy as np
import pytest

from fieldcal import noise
from fieldcal.simulate.noise import NoiseModel, NoiseStream, gauss_markov_avar

RATE_HZ = 100.0
#: White to ~2 s, a short flat part, +½ from ~100 s: all three within a 1000 s record.
MODEL = NoiseModel(white=1e-3, bias_instability=2e-4, random_walk=1e-4,
                   flicker_band_s=(2.0, 50.0))


def _samples(model: NoiseModel, rows: int, seed: int) -> np.ndarray:
    return NoiseStream(model, RATE_HZ, 3, np.random.default_rng(seed)).chunk(rows)


def _true_curve(curve: noise.AllanCurve, model: NoiseModel) -> noise.AllanCurve:
    """The model's own Allan deviation on ``curve``'s τ grid (same m, samples)."""
    sigma = np.sqrt(model.allan_variance(curve.tau_s, curve.rate_hz))
    return noise.AllanCurve(tau_s=curve.tau_s, m=curve.m, deviation=np.tile(sigma[:, None], 3),
                            terms=curve.terms, samples=curve.samples, rate_hz=curve.rate_hz)


def test_matches_allantools_exactly_and_after_decimation():
    allantools = pytest.importorskip("allantools")
    values = _samples(MODEL, 300_000, seed=3)
    curve = noise.allan_deviation(values, RATE_HZ, chunk_rows=7_777)
    for axis in range(3):
        taus, deviation, _, _ = allantools.oadev(values[:, axis], rate=RATE_HZ,
                                                 data_type="freq", taus=curve.tau_s)
        ours = curve.deviation[:len(taus), axis]
        exact = curve.m[:len(taus)] < 2 ** (noise.EXACT_OCTAVES + 1)
        np.testing.assert_allclose(ours[exact], deviation[exact], rtol=1e-10)
        # Past the exact octaves every 2^L-th start is kept, 1024 starts per cluster at least.
        np.testing.assert_allclose(ours[~exact], deviation[~exact], rtol=2e-3)


def test_chunking_does_not_change_the_curve():
    values = _samples(MODEL, 60_000, seed=4)
    one = noise.allan_deviation(values, RATE_HZ, chunk_rows=60_000)
    many = noise.allan_deviation(values, RATE_HZ, chunk_rows=997)
    np.testing.assert_array_equal(one.m, many.m)
    np.testing.assert_allclose(many.deviation, one.deviation, rtol=1e-9)


def test_denser_grid_holds_the_octaves():
    values = _samples(MODEL, 20_000, seed=5)
    octave = noise.allan_deviation(values, RATE_HZ)
    dense = noise.allan_deviation(values, RATE_HZ, per_octave=4)
    assert len(dense.m) > 3 * len(octave.m)
    common = np.isin(dense.m, octave.m)
    np.testing.assert_allclose(dense.deviation[common], octave.deviation, rtol=1e-12)


def test_edf_formulas_are_nist_table_5():
    allantools = pytest.importorskip("allantools")
    for alpha in (noise.WHITE_FM, noise.FLICKER_FM, noise.RANDOM_WALK_FM):
        for m in (1, 2, 16, 1000):
            # Floored at 1: flicker's m = 1 formula gives 0.87.
            assert noise.edf_overlapping(100_001, m, alpha) == pytest.approx(
                max(1.0, allantools.edf_simple(100_001, m, alpha)), rel=1e-12)


def test_interval_is_the_chi_squared_one():
    scipy_stats = pytest.importorskip("scipy.stats")
    low, high = noise.deviation_interval(1.0, 10.0)
    exact = (math.sqrt(10 / scipy_stats.chi2.ppf(0.5 + noise.CONFIDENCE / 2, 10)),
             math.sqrt(10 / scipy_stats.chi2.ppf(0.5 - noise.CONFIDENCE / 2, 10)))
    assert (low, high) == pytest.approx(exact, rel=5e-3)


def test_figures_of_the_true_curve_are_the_model():
    """On a model's own curve (no estimation noise), with its three regions apart, the
    reading rules give its N and K within a few per cent, and B within 15 %: the
    Gauss-Markov sum rolls off towards its band's ends, where the minimum is read."""
    model = NoiseModel(white=1e-4, bias_instability=2e-4, random_walk=1e-6,
                       flicker_band_s=(1.0, 1e4))
    samples = 10**10
    m = np.unique(np.round(2 ** np.arange(0, 34, 0.5))).astype(np.int64)
    m = m[m <= samples // 4]
    tau = m / RATE_HZ
    sigma = np.sqrt(model.allan_variance(tau, RATE_HZ))
    curve = noise.AllanCurve(tau_s=tau, m=m, deviation=np.tile(sigma[:, None], 3),
                             terms=np.full(len(m), samples), samples=samples, rate_hz=RATE_HZ)
    figures = noise.axis_noise(curve, 0)
    assert figures.white.value == pytest.approx(model.white, rel=0.01)
    assert figures.bias_instability.value == pytest.approx(model.bias_instability, rel=0.15)
    assert figures.random_walk.value == pytest.approx(model.random_walk, rel=0.05)


def test_intervals_cover_the_truth_over_many_runs():
    """24 simulated records, 3 axes each: every figure's 68.3 % interval holds the truth (the
    same reading on the model's own curve) at least at its nominal rate, less binomial slack."""
    hits = {kind: 0 for kind in noise.KINDS}
    runs = {kind: 0 for kind in noise.KINDS}
    widths = {kind: [] for kind in noise.KINDS}
    for seed in range(24):
        curve = noise.allan_deviation(_samples(MODEL, 100_000, seed), RATE_HZ)
        true = _true_curve(curve, MODEL)
        for axis, figures in enumerate(noise.noise_figures(curve)):
            for kind in noise.KINDS:
                figure = getattr(figures, kind)
                if figure.status == noise.NOT_MEASURED:
                    continue
                truth = figure.evaluate(true, axis)
                runs[kind] += 1
                hits[kind] += figure.low <= truth <= figure.high
                widths[kind].append(math.log(figure.high / figure.low) / 2)
    assert runs["white"] == runs["bias_instability"] == 72
    assert runs["random_walk"] >= 40
    for kind in noise.KINDS:
        rate = hits[kind] / runs[kind]
        # Nominal 0.683; 3 binomial standard deviations of slack at these counts.
        assert rate >= noise.CONFIDENCE - 3 * math.sqrt(0.683 * 0.317 / runs[kind]), (kind, rate)
    # Not so wide as to say nothing: N to a fraction of a per cent, B and K to tens of.
    assert np.median(widths["white"]) < 0.01
    assert np.median(widths["bias_instability"]) < 0.4
    assert np.median(widths["random_walk"]) < 0.8


def test_a_short_record_says_how_long_k_needs():
    slow = NoiseModel(white=1e-3, bias_instability=2e-4, random_walk=1e-6,
                      flicker_band_s=(5.0, 200.0))
    curve = noise.allan_deviation(_samples(slow, 20_000, seed=1), RATE_HZ)
    walk = noise.axis_noise(curve, 0).random_walk
    assert walk.status == noise.NOT_MEASURED and math.isnan(walk.value)
    assert "needs a record of at least" in walk.note


def test_a_record_still_falling_gives_an_upper_bound():
    white_only = NoiseModel(white=1e-3)
    curve = noise.allan_deviation(_samples(white_only, 20_000, seed=2), RATE_HZ)
    bias = noise.axis_noise(curve, 1).bias_instability
    assert bias.status == noise.UPPER_BOUND and "at most" in bias.note


def test_motion_is_found_and_stillness_passes():
    values = _samples(MODEL, 30_000, seed=6)
    assert noise.motion(noise.allan_deviation(values, RATE_HZ)) is None
    t = np.arange(len(values)) / RATE_HZ
    moved = values.copy()
    moved[:, 2] += 0.5 * np.sin(2 * np.pi * t / 8.0)  # turned back and forth every 8 s
    found = noise.motion(noise.allan_deviation(moved, RATE_HZ))
    assert found is not None and found.axis == 2 and found.ratio > noise.MOTION_RATIO


def test_gauss_markov_limits():
    tau = np.array([1e-3, 1e4])
    avar = gauss_markov_avar(tau, 1.0, 2.0)
    assert avar[0] == pytest.approx(2 * 2.0 * 1e-3 / 3, rel=1e-3)  # 2 q τ / (3 T)
    assert avar[1] == pytest.approx(2 * 2.0 / 1e4, rel=1e-3)  # 2 q T / τ


def test_bad_arguments():
    with pytest.raises(ValueError, match="shape"):
        noise.AllanAccumulator(3).add(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="rate_hz"):
        noise.AllanAccumulator(3).curve(0.0)
    with pytest.raises(ValueError, match="alpha"):
        noise.edf_overlapping(100, 1, 2)
