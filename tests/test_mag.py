"""The magnetometer core (fieldcal.mag): fit, coverage and alignment against known truth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal import ellipsoid, mag
from fieldcal.errors import FitError, InputError, InsufficientDataError


def rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def directions(rng: np.random.Generator, n: int) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1)[:, None]


def tumble(n: int) -> np.ndarray:
    """Unit field directions along a smooth path that covers the sphere, in time order."""
    t = np.linspace(0, 1, n)
    theta, phi = np.arccos(1 - 2 * t), 2 * np.pi * 23 * t
    return np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                            np.cos(theta)])


def truth(rng: np.random.Generator, ratio: float = 3.0, hard: float = 5.0, gain: float = 10.0
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, h, M_true): raw = A·m + h for ‖m‖ = 1; M_true = (A Aᵀ)^(−1/2), symmetric."""
    q = rotation(rng)
    soft = q @ np.diag([1.0, np.sqrt(ratio), ratio]) @ q.T / np.cbrt(ratio**1.5)
    a = gain * soft @ rotation(rng)
    h = rng.normal(size=3)
    h *= hard * gain / np.linalg.norm(h)
    e, v = np.linalg.eigh(a @ a.T)
    return a, h, (v / np.sqrt(e)) @ v.T


def simulate(rng, n=2000, sigma=0.01, ratio=3.0, path=True):
    a, h, m_true = truth(rng, ratio)
    u = tumble(n) if path else directions(rng, n)
    raw = u @ a.T + h + 10.0 * sigma * rng.normal(size=(n, 3))
    return raw, h, m_true


# --- fit --------------------------------------------------------------------------------------

def test_noise_free_samples_give_the_truth_exactly():
    raw, h, m_true = simulate(np.random.default_rng(1), n=500, sigma=0.0)
    fit = mag.fit(raw, field=50.0)
    np.testing.assert_allclose(fit.offset, h, atol=1e-7)
    np.testing.assert_allclose(fit.matrix, 50.0 * m_true, rtol=1e-8, atol=1e-10)
    assert fit.norm_spread < 1e-9
    assert fit.method == "li-griffiths" and fit.k > 4  # ratio 3 needs the k search
    assert not fit.dropped and fit.kept.all()
    with pytest.raises(ValueError):
        fit.offset[0] = 0.0  # results are frozen, arrays included


def test_elongated_tumble_recovers_hard_and_soft_iron_within_the_reported_sigma():
    raw, h, m_true = simulate(np.random.default_rng(2), sigma=0.005)
    fit = mag.fit(raw)
    assert fit.method == "li-griffiths"
    assert np.all(np.abs(fit.offset - h) < 5 * fit.offset_sigma)
    assert np.all(np.abs(fit.matrix - m_true) < 5 * fit.matrix_sigma + 1e-12)
    assert fit.noise == pytest.approx(0.05, rel=0.1) and fit.noise_source == "fit residual"
    assert fit.norm_spread_cv is not None
    assert fit.norm_spread < fit.norm_spread_cv < 1.2 * fit.norm_spread
    np.testing.assert_allclose(fit.apply(raw), (raw - fit.offset) @ fit.matrix.T)


def test_reported_sigma_is_honest_over_repeated_runs():
    z = []
    for seed in range(40):
        raw, h, _ = simulate(np.random.default_rng([3, seed]), n=300, sigma=0.005, path=False)
        fit = mag.fit(raw, robust=False, folds=0)
        z.append((fit.offset - h) / fit.offset_sigma)
    inside = np.mean(np.abs(np.concatenate(z)) < 1)
    assert 0.55 < inside < 0.8, inside


def test_noisy_streams_get_the_bias_corrected_fit_which_removes_the_lg_bias():
    rng = np.random.default_rng(4)
    a, h, m_true = truth(rng, ratio=1.1)
    raw = tumble(20000) @ a.T + h + 10.0 * 0.05 * rng.normal(size=(20000, 3))
    auto = mag.fit(raw, robust=False, folds=0)
    lg = mag.fit(raw, robust=False, folds=0, method="li-griffiths")
    assert auto.method == "adjusted-least-squares" and "noise/field" in auto.method_reason

    def scale(fit):
        return np.mean(np.linalg.svd(fit.matrix @ a, compute_uv=False)) - 1

    # METHODS §3: LG carries ≈ +c·(σ/field)², 0.4 % here; ALS none (1σ ≈ 0.12 % at this N).
    assert abs(scale(auto)) < 0.002
    assert abs(scale(lg)) > 0.003


def test_method_choice_is_recorded():
    quiet = mag.fit(simulate(np.random.default_rng(5), sigma=0.002)[0])
    assert quiet.method == "li-griffiths" and "≤ 0.01" in quiet.method_reason
    few = mag.fit(simulate(np.random.default_rng(5), n=150, sigma=0.05, ratio=1.1)[0])
    assert few.method == "li-griffiths" and "only 150 samples" in few.method_reason
    with pytest.raises(InputError, match="method"):
        mag.fit(simulate(np.random.default_rng(5), n=100)[0], method="magneto")


def test_given_noise_is_used_and_a_larger_residual_is_noted():
    raw = simulate(np.random.default_rng(6), sigma=0.004)[0]
    fit = mag.fit(raw, noise=0.01)
    assert fit.noise_source == "given"
    assert any("exceeds the given noise" in note for note in fit.notes)
    assert fit.noise == pytest.approx(0.04, rel=0.15)


def test_an_outlier_burst_is_dropped_and_named():
    rng = np.random.default_rng(7)
    raw, h, m_true = simulate(rng, sigma=0.005)
    clean = mag.fit(raw)
    raw = raw.copy()
    raw[700:850] += 10.0 * np.array([0.6, -0.3, 0.2])  # steel nearby: a shifted field
    fit = mag.fit(raw)
    assert len(fit.dropped) == 1
    burst = fit.dropped[0]
    assert burst.start <= 700 + 3 and burst.stop >= 850 - 3
    assert burst.stop - burst.start < 170
    assert "off the ellipsoid" in burst.reason
    assert not fit.kept[710:840].any() and fit.kept[:690].all()
    assert np.all(np.abs(fit.offset - clean.offset) < 4 * clean.offset_sigma)
    unprotected = mag.fit(raw, robust=False)
    assert unprotected.norm_spread > 3 * fit.norm_spread


def test_a_huge_burst_far_off_the_field_is_dropped_in_one_range():
    raw, h, _ = simulate(np.random.default_rng(8), sigma=0.005)
    raw = raw.copy()
    rng = np.random.default_rng(9)
    raw[1000:1600] = h + 10.0 * 30 * rng.normal(size=(600, 3))  # a motor: 30× the field
    fit = mag.fit(raw)
    assert [(d.start, d.stop) for d in fit.dropped] == [(1000, 1600)]
    assert np.all(np.abs(fit.offset - h) < 5 * fit.offset_sigma)


def test_a_burst_of_most_samples_is_refused():
    raw, h, _ = simulate(np.random.default_rng(10), n=400, sigma=0.005, path=False)
    raw = raw.copy()
    raw[20:] = h + 300 * np.random.default_rng(11).normal(size=(380, 3))
    with pytest.raises(FitError, match="do not lie on an ellipsoid"):
        mag.fit(raw)


def test_saturated_axis_readings_are_dropped_naming_the_axis():
    raw, h, _ = simulate(np.random.default_rng(12), sigma=0.005)
    rail = np.quantile(raw[:, 1], 0.93)
    raw = raw.copy()
    raw[:, 1] = np.minimum(raw[:, 1], rail)
    fit = mag.fit(raw)
    saturated = [d for d in fit.dropped if "saturated" in d.reason]
    assert saturated and all("axis y" in d.reason for d in saturated)
    assert not fit.kept[raw[:, 1] == rail].any()
    assert np.all(np.abs(fit.offset - h) < 5 * fit.offset_sigma)


def test_mostly_saturated_readings_are_refused():
    raw, _, _ = simulate(np.random.default_rng(13), n=400, sigma=0.005)
    raw = np.clip(raw, np.quantile(raw, 0.49, axis=0), np.quantile(raw, 0.51, axis=0))
    with pytest.raises(InsufficientDataError, match="saturated"):
        mag.fit(raw)


def test_a_few_dozen_samples_of_a_short_turn_are_refused():
    raw = simulate(np.random.default_rng(14), n=2000, sigma=0.005)[0][:36]
    with pytest.raises(InsufficientDataError, match=r"one plane|cond\(H\)"):
        mag.fit(raw)


def test_too_few_samples_are_refused():
    raw = simulate(np.random.default_rng(15), n=11, path=False)[0]
    with pytest.raises(InsufficientDataError, match="at least 12 samples, got 11"):
        mag.fit(raw)


def test_samples_in_one_plane_are_refused():
    rng = np.random.default_rng(16)
    a, h, _ = truth(rng)
    phi = np.linspace(0, 2 * np.pi, 500)
    ring = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
    raw = ring @ a.T + h + 0.01 * rng.normal(size=(500, 3))
    with pytest.raises(InsufficientDataError, match="one plane"):
        mag.fit(raw)


def test_readings_that_never_change_are_unusable():
    with pytest.raises(InputError, match="readings are the same"):
        mag.fit(np.tile([120.0, -40.0, 300.0], (500, 1)))


def test_a_sensor_that_was_not_turned_is_refused():
    still = np.array([120.0, -40.0, 300.0]) + np.random.default_rng(17).normal(size=(500, 3))
    with pytest.raises(FitError, match=r"norm spread \d+ %"):
        mag.fit(still)


@pytest.mark.parametrize("bad", [np.zeros((100, 2)), np.full((100, 3), np.nan)])
def test_malformed_samples_are_unusable(bad):
    with pytest.raises(InputError):
        mag.fit(bad)


def test_point_sets_too_small_for_three_folds_have_no_cross_validation():
    raw = simulate(np.random.default_rng(18), n=30, sigma=0.002, path=False)[0]
    fit = mag.fit(raw)
    assert fit.norm_spread_cv is None
    assert any("outlier rejection" in note for note in fit.notes)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.01, 100.0),
       shift=st.floats(-1000.0, 1000.0))
def test_fit_is_equivariant_to_rotating_scaling_and_shifting_the_samples(seed, scale, shift):
    rng = np.random.default_rng(seed)
    raw = simulate(rng, n=400, sigma=0.005)[0]
    rot = rotation(rng)
    moved = scale * raw @ rot.T + shift
    a, b = mag.fit(raw, folds=0), mag.fit(moved, folds=0)
    assert a.method == b.method
    np.testing.assert_allclose(b.offset, scale * rot @ a.offset + shift,
                               atol=1e-6 * scale * (1 + np.abs(a.offset).max()))
    np.testing.assert_allclose(b.matrix, rot @ a.matrix @ rot.T / scale,
                               rtol=1e-6, atol=1e-8 * np.abs(a.matrix).max() / scale)
    assert b.norm_spread == pytest.approx(a.norm_spread, rel=1e-6)
    np.testing.assert_array_equal(a.kept, b.kept)


# --- ellipsoid (adjusted least squares) -------------------------------------------------------

def test_adjusted_least_squares_is_exact_on_exact_points_and_keeps_the_lg_fit():
    raw, h, m_true = simulate(np.random.default_rng(19), n=300, sigma=0.0, ratio=1.5)
    quadric = ellipsoid.fit_als(raw, 0.0)
    np.testing.assert_allclose(quadric.centre, h, atol=1e-7)
    np.testing.assert_allclose(quadric.shape, m_true @ m_true, rtol=1e-7, atol=1e-12)
    lg, k = ellipsoid.fit_with_k(raw)
    assert k == 4.0
    np.testing.assert_allclose(lg.shape, ellipsoid.fit(raw).shape)


# --- coverage ---------------------------------------------------------------------------------

def test_coverage_of_a_full_tumble_is_good():
    cov = mag.coverage(tumble(2000))
    assert cov.verdict == "good" and cov.share == 1.0 and not cov.gaps
    assert cov.cells == 60 and cov.condition < 3


def test_coverage_names_the_missing_half():
    u = directions(np.random.default_rng(20), 2000)
    u = u[u[:, 2] > 0.2]
    cov = mag.coverage(u)
    assert cov.verdict in ("marginal", "insufficient")
    assert cov.share < 0.65
    assert cov.gaps[0].name in ("-Z", "+X-Z", "-X-Z", "+Y-Z", "-Y-Z")
    assert all(g.direction[2] < 0.3 for g in cov.gaps)
    assert "-Z" in cov.advice and "field" in cov.advice


def test_a_cap_of_directions_is_insufficient():
    u = directions(np.random.default_rng(21), 500)
    cov = mag.coverage(u[u[:, 0] > 0.8])
    assert cov.verdict == "insufficient" and cov.condition > 20


# --- alignment --------------------------------------------------------------------------------

def pairs(rng, n, rot_true, dip_deg=60.0, noise=0.0):
    world_field = np.array([np.cos(np.radians(dip_deg)), 0.0, np.sin(np.radians(dip_deg))])
    atts = [rotation(rng) for _ in range(n)]
    gravity = np.array([c.T @ [0.0, 0.0, 1.0] for c in atts])
    field_platform = np.array([c.T @ world_field for c in atts])
    field_sensor = field_platform @ rot_true  # R_trueᵀ·m: what the symmetric fit leaves
    return gravity + noise * rng.normal(size=gravity.shape), field_sensor


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dip=st.floats(-80.0, 80.0))
def test_align_recovers_a_known_rotation(seed, dip):
    rng = np.random.default_rng(seed)
    rot_true = rotation(rng)
    g, m = pairs(rng, 30, rot_true, dip)
    m_sym = np.diag([1.0, 2.0, 3.0])
    al = mag.align(5.0 * g, 40.0 * m, m_sym)
    np.testing.assert_allclose(al.rotation, rot_true, atol=1e-8)
    np.testing.assert_allclose(al.matrix, rot_true @ m_sym, atol=1e-8)
    assert al.dip_deg == pytest.approx(dip, abs=1e-6)
    assert al.dip_scatter_deg < 1e-6 and np.all(np.abs(al.residuals_deg) < 1e-6)


def test_align_sigma_matches_the_rotation_error():
    errors, sigmas = [], []
    for seed in range(30):
        rng = np.random.default_rng([22, seed])
        rot_true = rotation(rng)
        g, m = pairs(rng, 30, rot_true, noise=0.005)
        al = mag.align(g, m)
        d = al.rotation @ rot_true.T
        errors.append(np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / 2)
        sigmas.append(np.radians(al.rotation_sigma_deg))
        assert al.dip_scatter_deg == pytest.approx(np.degrees(0.005) * 0.8, rel=0.5)
    inside = np.mean(np.abs(np.array(errors)) < np.array(sigmas))
    assert 0.5 < inside < 0.85, inside


def test_align_refuses_gravity_directions_all_alike():
    rng = np.random.default_rng(23)
    rot_true = rotation(rng)
    yaw = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    field_world = np.array([0.5, 0.0, np.sqrt(0.75)])
    platform = np.array([[np.cos(a) * field_world[0], -np.sin(a) * field_world[0],
                          field_world[2]] for a in yaw])
    gravity = np.tile([0.0, 0.0, 1.0], (40, 1)) + 1e-3 * rng.normal(size=(40, 3))
    with pytest.raises(InsufficientDataError, match="cannot fix the magnetometer's rotation"):
        mag.align(gravity, platform @ rot_true)


def test_align_input_errors():
    with pytest.raises(InputError):
        mag.align(np.ones((20, 3)), np.ones((21, 3)))
    with pytest.raises(InsufficientDataError, match="at least 12"):
        mag.align(np.ones((5, 3)), np.ones((5, 3)))
