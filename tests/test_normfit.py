import numpy as np
import pytest
from conftest import G, sphere

from fieldcal import normfit
from fieldcal.errors import InsufficientDataError
from fieldcal.normfit import ModelKind


def noisy(truth, n, sigma, rng):
    u = G * sphere(n, rng)
    return truth.to_raw(u) + rng.normal(scale=sigma, size=(n, 3)), np.full((n, 3), sigma**2)


def test_ideal_data_give_the_identity():
    rng = np.random.default_rng(0)
    u = G * sphere(20, rng)
    cal = normfit.fit(u, np.full((20, 3), 1e-8), G)
    assert np.allclose(cal.model.correction, np.eye(3), atol=1e-9)
    assert np.allclose(cal.model.bias, 0, atol=1e-9)


def test_ml_refinement_keeps_the_closed_form_on_exact_data(truth):
    rng = np.random.default_rng(1)
    points = truth.to_raw(G * sphere(14, rng))
    cal = normfit.fit(points, np.full((14, 3), 1e-6), G)
    assert cal.model.allclose(truth, rtol=1e-8, atol=1e-9)
    assert np.max(np.abs(cal.residuals)) < 1e-9


def test_reported_sigma_is_honest_over_monte_carlo(truth):
    # z-scores of the errors must be ~N(0, 1): about 68 % inside 1σ, 95 % inside 2σ.
    rng = np.random.default_rng(2)
    z = []
    for _ in range(150):
        means, var = noisy(truth, 20, 0.003, rng)
        cal = normfit.fit(means, var, G, cross_validate=False)
        z.append((cal.model.as_vector() - truth.as_vector()) / cal.sigma)
    z = np.abs(np.array(z))
    assert 0.62 < np.mean(z < 1) < 0.74
    assert 0.92 < np.mean(z < 2) < 0.98


def test_cross_validated_error_exceeds_the_fitted_one(truth):
    rng = np.random.default_rng(3)
    means, var = noisy(truth, 16, 0.005, rng)
    cal = normfit.fit(means, var, G)
    rms_in = np.sqrt(np.mean(cal.residuals**2))
    rms_out = np.sqrt(np.mean(cal.cross_validated**2))
    assert rms_out > rms_in > 0


def test_bias_scale_model_fits_six_faces():
    rng = np.random.default_rng(4)
    from fieldcal.model import AccelModel
    true = AccelModel(bias=[0.1, -0.2, 0.3], scale=[1.01, 0.99, 1.02], alpha=0, beta=0, gamma=0)
    faces = np.vstack([np.eye(3), -np.eye(3)]) * G
    tilt = faces + rng.normal(scale=0.2, size=faces.shape)
    tilt = G * tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
    points = np.vstack([true.to_raw(tilt), true.to_raw(faces[:2] * 0.8 + faces[2:4] * 0.6)])
    cal = normfit.fit(points, np.full(points.shape, 1e-8), G, kind=ModelKind.BIAS_SCALE)
    assert np.allclose(cal.model.as_vector(), true.as_vector(), atol=1e-7)
    assert cal.sigma[6:].tolist() == [0, 0, 0]


def test_too_few_poses_are_refused(truth):
    rng = np.random.default_rng(5)
    means, var = noisy(truth, 9, 0.001, rng)
    with pytest.raises(InsufficientDataError, match="at least 10 static poses"):
        normfit.fit(means, var, G)


def test_units_do_not_matter(truth):
    # Raw counts: the same fit, scales in counts per m/s².
    rng = np.random.default_rng(6)
    means, var = noisy(truth, 20, 0.002, rng)
    a = normfit.fit(means, var, G, cross_validate=False)
    b = normfit.fit(means * 208.8, var * 208.8**2, G, cross_validate=False)
    assert np.allclose(b.model.scale / 208.8, a.model.scale, rtol=1e-9)
    assert np.allclose(b.model.bias / 208.8, a.model.bias, rtol=1e-8)


@pytest.mark.parametrize("kind, n", [(ModelKind.FULL, 11), (ModelKind.FULL, 14),
                                     (ModelKind.FULL, 30), (ModelKind.BIAS_SCALE, 12)])
def test_batched_leave_one_out_matches_one_refit_per_fold(truth, kind, n):
    rng = np.random.default_rng(7)
    means, var = noisy(truth, n, 0.01, rng)
    cal = normfit.fit(means, var, G, kind=kind, cross_validate=False)
    batched = normfit.leave_one_out(cal.model, means, var, G, kind)
    for i in range(n):
        keep = np.arange(n) != i
        start = normfit.closed_form(means[keep], G) if kind is ModelKind.FULL else cal.model
        fold, _, _ = normfit.refine(start, means[keep], var[keep], G, kind)
        # Both stop within 1e-4 of a standard error: agreement to ~1e-6 m/s² here.
        expected = np.linalg.norm(fold.apply(means[i])) - G
        assert batched.errors[i] == pytest.approx(expected, abs=1e-5)


def test_held_out_errors_are_standard_normal_over_their_predicted_spread(truth):
    rng = np.random.default_rng(8)
    z = []
    for _ in range(60):
        means, var = noisy(truth, 16, 0.005, rng)
        cal = normfit.fit(means, var, G)
        z.extend(cal.cross_validated / np.sqrt(cal.cross_validated_variance))
    assert np.std(z) == pytest.approx(1.0, abs=0.08)


def test_a_fold_that_cannot_determine_the_model_is_nan():
    # Six exact faces plus two repeats: leaving out a face held once leaves its axis unknown.
    faces = np.vstack([np.eye(3), -np.eye(3), np.eye(3)[:2]]) * G
    cal = normfit.fit(faces, np.full(faces.shape, 1e-8), G, kind=ModelKind.BIAS_SCALE)
    assert np.isnan(cal.cross_validated[2]) and np.isnan(cal.cross_validated[5])
    assert np.all(np.isfinite(cal.cross_validated[[0, 6]]))
