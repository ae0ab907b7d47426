"""Point sets: recognition, equal-weight fit with robust rejection, k-fold over blocks, and the
comparison with Magneto (the common tool for such files)."""

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from conftest import G, sphere
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal import normfit, points
from fieldcal.errors import FitError, InputError, InsufficientDataError
from fieldcal.io.csv import open_log
from fieldcal.normfit import ModelKind

ROOT = Path(__file__).resolve().parents[1]
CK_STATIC = ROOT / "examples" / "ck_acc_log" / "acc_log.csv"
CK_TUMBLE = ROOT / "tests" / "data" / "ck_accmag" / "acc_mag_log.csv"
BAZHIN = ROOT / "tests" / "data" / "bazhin_mag" / "mag_out.txt"


def read_accel(path: Path) -> np.ndarray:
    return np.concatenate([chunk.triads["accel"] for chunk in open_log(path).chunks()])


def bazhin() -> np.ndarray:
    return np.loadtxt(BAZHIN)


def magneto(samples: np.ndarray, field_norm: float) -> tuple[np.ndarray, np.ndarray]:
    """Magneto's calibration, written from its description: Li-Griffiths (k = 4) on the raw
    samples, then the symmetric correction A⁻¹ = field_norm·sqrtm(Q / (nᵀQ⁻¹n − d)) and the
    centre −Q⁻¹n of the quadric xᵀQx + 2nᵀx + d = 0; calibrated = A⁻¹(x − centre)."""
    x, y, z = np.asarray(samples, dtype=float).T
    design = np.array([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y,
                       2 * x, 2 * y, 2 * z, np.ones_like(x)])
    s = design @ design.T
    s11, s12, s22 = s[:6, :6], s[:6, 6:], s[6:, 6:]
    constraint = np.zeros((6, 6))
    constraint[:3, :3] = [[-1, 1, 1], [1, -1, 1], [1, 1, -1]]
    constraint[3:, 3:] = -4 * np.eye(3)
    reduced = s11 - s12 @ np.linalg.inv(s22) @ s12.T
    values, vectors = np.linalg.eig(np.linalg.inv(constraint) @ reduced)
    v1 = np.real(vectors[:, np.argmax(np.real(values))])
    v1 = -v1 if v1[0] < 0 else v1
    v2 = -np.linalg.inv(s22) @ s12.T @ v1
    a, b, c, f, g, h = v1
    q = np.array([[a, h, g], [h, b, f], [g, f, c]])
    n, d = v2[:3], v2[3]
    w, u = np.linalg.eigh(q / (n @ np.linalg.solve(q, n) - d))
    return field_norm * (u * np.sqrt(w)) @ u.T, -np.linalg.solve(q, n)


def spread(norms: np.ndarray) -> float:
    return float(np.std(norms) / np.mean(norms))


def spiral(n: int, turns: float) -> np.ndarray:
    """Unit vectors along a spherical spiral from pole to pole: a slow continuous turn."""
    theta = np.linspace(0.05, np.pi - 0.05, n)
    phi = 2 * np.pi * turns * theta / np.pi
    return np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                            np.cos(theta)])


def held_poses(rng: np.random.Generator, poses: int, length: int, noise: float) -> np.ndarray:
    """A concatenation of held poses of unit radius, white noise ``noise`` per axis."""
    return np.repeat(sphere(poses, rng), length, axis=0) + rng.normal(
        scale=noise, size=(poses * length, 3))


def point_set(truth, rng, n, noise, outliers=0):
    """Raw rows of random orientations; ``outliers`` rows knocked by 0.3–3 m/s^2."""
    a = G * sphere(n, rng)
    raw = truth.to_raw(a) + rng.normal(scale=noise, size=a.shape)
    bad = np.sort(rng.choice(n, outliers, replace=False))
    raw[bad] += sphere(outliers, rng) * rng.uniform(0.3, 3.0, size=(outliers, 1))
    return raw, a, bad


# -- recognition ------------------------------------------------------------------------------
def test_real_held_poses_are_not_a_point_set():
    verdict = points.looks_like_point_set(read_accel(CK_STATIC))
    assert not verdict.is_point_set
    assert verdict.reason.startswith("held poses")
    assert verdict.turn_rad < points.TURN_RAD / 4  # measured: 0.37° over 15 rows, 1.9× the step


def test_real_gentle_tumble_is_a_point_set():
    verdict = points.looks_like_point_set(read_accel(CK_TUMBLE))
    assert verdict.is_point_set and "continuous turn" in verdict.reason
    assert verdict.turn_rad > 4 * points.TURN_RAD  # measured: 8.4° over 15 rows, 3.9× the step


def test_real_magnetometer_tumble_is_a_point_set():
    verdict = points.looks_like_point_set(bazhin())
    assert verdict.is_point_set and "separate orientation" in verdict.reason
    assert verdict.step_rad > points.SEPARATE_ROWS_RAD  # measured: 11.3° between rows


def test_slow_turn_and_repeated_rows_are_point_sets():
    rng = np.random.default_rng(3)
    turn = spiral(3000, 8) + rng.normal(scale=0.002, size=(3000, 3))  # ~0.3°/row
    verdict = points.looks_like_point_set(turn)
    assert verdict.is_point_set and "continuous turn" in verdict.reason
    # A logger five times faster than its sensor repeats every reading.
    repeated = np.repeat(spiral(600, 8), 5, axis=0)
    assert points.looks_like_point_set(repeated).is_point_set


def test_noisy_held_poses_are_not_a_turn():
    # 2 % noise moves the reading 3° over 15 rows, but no more than from row to row.
    rng = np.random.default_rng(4)
    verdict = points.looks_like_point_set(held_poses(rng, 20, 60, 0.02))
    assert verdict.turn_rad > points.TURN_RAD and not verdict.is_point_set


@settings(max_examples=25, deadline=None)
@given(poses=st.integers(6, 40), length=st.integers(30, 200),
       noise=st.floats(1e-5, 5e-3), seed=st.integers(0, 2**32 - 1))
def test_held_poses_are_never_point_sets(poses, length, noise, seed):
    samples = held_poses(np.random.default_rng(seed), poses, length, noise)
    assert not points.looks_like_point_set(samples).is_point_set


@settings(max_examples=25, deadline=None)
@given(n=st.integers(12, 2000), seed=st.integers(0, 2**32 - 1))
def test_random_orientations_are_point_sets(n, seed):
    rng = np.random.default_rng(seed)
    assert points.looks_like_point_set(3.0 + 100 * sphere(n, rng)).is_point_set


def test_recognition_rejects_unusable_input():
    with pytest.raises(ValueError, match="shape"):
        points.looks_like_point_set(np.zeros((10, 2)))
    with pytest.raises(InputError, match="non-finite"):
        points.looks_like_point_set(np.full((10, 3), np.nan))
    with pytest.raises(InputError, match="at least 3 rows"):
        points.looks_like_point_set(np.ones((2, 3)))
    assert not points.looks_like_point_set(np.ones((50, 3))).is_point_set


# -- the fit ----------------------------------------------------------------------------------
def test_simulated_point_set_with_knocks(truth):
    rng = np.random.default_rng(11)
    raw, _, bad = point_set(truth, rng, 2000, 0.02, outliers=20)
    cal = points.calibrate_points(raw, G)
    assert cal.rows_used == 2000 - len(cal.rejected_rows)
    # Every rejected row is a knocked one, and every knock that changed the norm by clearly
    # more than the limit is caught (a knock across the field hardly changes it).
    assert set(cal.rejected_rows) <= set(bad)
    effect = np.abs(np.linalg.norm(truth.apply(raw[bad]), axis=1) - G)
    assert set(bad[effect > 1.2 * cal.rejection_limit]) <= set(cal.rejected_rows)
    assert len(cal.rejected_rows) >= 15  # measured: 16 of 20
    assert np.array_equal(np.flatnonzero(~cal.kept), cal.rejected_rows)
    assert abs(cal.noise_per_sample / 0.02 - 1) < 0.05
    assert np.all(np.abs(cal.model.as_vector() - truth.as_vector()) < 4 * cal.sigma)
    rms, largest = cal.residual_rms_max()
    assert rms < 0.03 < largest * 2
    assert cal.folds == 10 and cal.fold_rms is not None and np.all(np.isfinite(cal.fold_rms))
    summary = cal.cross_validated_summary()
    assert summary is not None
    assert rms < summary[0] < 1.1 * rms and summary[2] == pytest.approx(rms / G, rel=0.1)
    assert "robust σ" in cal.rejection_reason()


def test_blocks_are_contiguous():
    # Rows in order from pole to pole: holding out half of them holds out a hemisphere, which
    # the other half must extrapolate to; interleaved folds would not notice.
    rng = np.random.default_rng(5)
    raw = 2.0 + 50 * spiral(400, 6) + rng.normal(scale=0.05, size=(400, 3))
    cal = points.calibrate_points(raw, 1.0, folds=2)
    cross, fold_rms = cal.cross_validated, cal.fold_rms
    assert cross is not None and fold_rms is not None and len(fold_rms) == 2
    for block, rms in zip(np.array_split(np.flatnonzero(cal.kept), 2), fold_rms, strict=True):
        assert rms == pytest.approx(np.sqrt(np.mean(cross[block] ** 2)))
    leaky = []
    for j in range(2):
        held = np.arange(len(raw)) % 2 == j
        model, _, _ = normfit.refine(cal.model, raw[~held], np.ones((int((~held).sum()), 3)), 1.0,
                                   ModelKind.FULL)
        leaky.append(np.sqrt(np.mean((np.linalg.norm(model.apply(raw[held]), axis=1) - 1) ** 2)))
    # measured: 0.00161, 0.00151 against interleaved 0.00102, 0.00091
    assert np.min(fold_rms) > 1.3 * np.max(leaky)


def test_rejection_is_capped(truth):
    rng = np.random.default_rng(6)
    raw, _, bad = point_set(truth, rng, 300, 0.02, outliers=60)
    cal = points.calibrate_points(raw, G, max_reject_share=0.1)
    assert cal.rejection_capped and len(cal.rejected_rows) == 30
    assert set(cal.rejected_rows) <= set(bad)
    assert "cap" in cal.rejection_reason()


def test_bias_scale_model_and_clean_set(truth):
    rng = np.random.default_rng(7)
    raw, _, _ = point_set(truth, rng, 500, 0.01)
    cal = points.calibrate_points(raw, G, kind=ModelKind.BIAS_SCALE)
    assert cal.kind is ModelKind.BIAS_SCALE and np.all(cal.sigma[6:] == 0)
    assert cal.model.alpha == cal.model.beta == cal.model.gamma == 0.0
    assert cal.rejection_reason() == "" or len(cal.rejected_rows) < 3


def test_unusable_point_sets():
    with pytest.raises(InsufficientDataError, match="at least 10 rows"):
        points.calibrate_points(100 * sphere(9, np.random.default_rng(0)), 1.0)
    with pytest.raises(InputError, match="non-finite"):
        points.calibrate_points(np.full((20, 3), np.nan), 1.0)
    flat = 100 * sphere(50, np.random.default_rng(1))
    flat[:, 2] = 0.0  # a circle: no ellipsoid
    with pytest.raises(FitError):
        points.calibrate_points(flat, 1.0)


def test_few_rows_skip_cross_validation():
    rng = np.random.default_rng(2)
    cal = points.calibrate_points(100 * sphere(20, rng) + rng.normal(size=(20, 3)), 1.0)
    assert cal.folds == 0 and cal.cross_validated is None
    assert cal.cross_validated_summary() is None


def test_row_ranges():
    assert points.row_ranges(np.array([3, 7, 8, 9, 12])) == "3, 7-9, 12"
    assert points.row_ranges(np.array([], dtype=int)) == ""
    assert points.row_ranges(np.arange(0, 40, 2), limit=2) == "0, 2, ... (+18 more rows)"


def test_memory_is_linear_in_rows(truth):
    # 100 000 rows: N×N float64 would be 80 GB; the fit should stay within a few dozen MB.
    rng = np.random.default_rng(8)
    raw, _, _ = point_set(truth, rng, 100_000, 0.02)
    tracemalloc.start()
    cal = points.calibrate_points(raw, G)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert cal.rows_used > 99_900
    assert peak < 120e6  # measured: 46 MB (a 100 000 × 9 Jacobian and its temporaries)


def test_parameter_errors_reach_the_cramer_rao_bound(truth):
    # 40 point sets of 300 random rows; errors against the truth and the bound of those rows.
    rng = np.random.default_rng(9)
    noise = 0.02
    z, inside = [], []
    for _ in range(40):
        raw, a, _ = point_set(truth, rng, 300, noise)
        cal = points.calibrate_points(raw, G, folds=0)
        bound = np.sqrt(np.diag(normfit.cramer_rao(truth, a, np.full(300, noise**2), G)))
        error = cal.model.as_vector() - truth.as_vector()
        z.append(error / bound)
        inside.append(np.abs(error) < cal.sigma)
    ratio = np.sqrt(np.mean(np.square(z), axis=0))  # RMSE / CRLB per parameter
    # measured: ratio 0.85-1.11, mean 0.95; 69.7 % inside 1σ (SE of a ratio at 40 runs: 11 %)
    assert np.all(ratio < 1.35) and np.mean(ratio) < 1.1
    assert 0.6 < np.mean(inside) < 0.76


# -- against Magneto --------------------------------------------------------------------------
def compare_with_magneto(samples: np.ndarray, norm: float) -> tuple[float, float]:
    cal = points.calibrate_points(samples, norm)
    correction, centre = magneto(samples, norm)
    ours = np.linalg.norm(cal.model.apply(samples), axis=1)[cal.kept]
    theirs = np.linalg.norm((samples - centre) @ correction.T, axis=1)[cal.kept]
    return spread(ours), spread(theirs)


def test_magneto_reference_is_the_closed_form():
    # The same ellipsoid, read as a symmetric instead of a structured matrix: same norms.
    rng = np.random.default_rng(10)
    samples = 3.0 + np.array([1.1, 0.9, 1.0]) * 40 * sphere(200, rng) + rng.normal(size=(200, 3))
    correction, centre = magneto(samples, 1.0)
    start = normfit.closed_form(samples, 1.0)
    np.testing.assert_allclose(centre, start.bias, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm((samples - centre) @ correction.T, axis=1),
                               np.linalg.norm(start.apply(samples), axis=1), rtol=1e-6)


def test_spread_no_larger_than_magneto_on_bazhin():
    ours, theirs = compare_with_magneto(bazhin(), 1.0)
    assert ours <= theirs  # measured: 0.020584 vs 0.020598


def test_spread_no_larger_than_magneto_on_gentle_tumble():
    ours, theirs = compare_with_magneto(read_accel(CK_TUMBLE), 1.0)
    assert ours <= theirs  # measured: 0.040047 vs 0.040100 (72 rows rejected)


def test_spread_smaller_than_magneto_with_knocks(truth):
    raw, _, _ = point_set(truth, np.random.default_rng(12), 1000, 0.02, outliers=20)
    ours, theirs = compare_with_magneto(raw, G)
    assert ours < 0.98 * theirs


def test_spread_matches_magneto_on_clean_set(truth):
    # Without spoiled rows both fit the same ellipsoid family; maximum likelihood minimises the
    # noise-weighted norm error, not std/mean, so the spreads agree to a few ppm either way
    # (bench/points.py: fieldcal/Magneto 0.99968 to 1.000006 over 100 sets of 500 rows).
    raw, _, _ = point_set(truth, np.random.default_rng(13), 500, 0.02)
    ours, theirs = compare_with_magneto(raw, G)
    assert ours <= theirs * (1 + 1e-4)
