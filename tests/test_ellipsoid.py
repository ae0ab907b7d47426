import numpy as np
import pytest
from conftest import G, sphere
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal import ellipsoid, normfit
from fieldcal.errors import FitError
from fieldcal.model import AccelModel


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.5, 3.0), st.floats(-5, 5))
def test_noise_free_points_give_the_exact_model(seed, unit, offset):
    # Any unit (scale of D) and any bias: the closed form is exact without a guess.
    rng = np.random.default_rng(seed)
    alpha, beta, gamma = 0.02 * rng.normal(size=3)
    true = AccelModel(bias=offset + rng.normal(size=3),
                      scale=unit * (1 + 0.05 * rng.normal(size=3)),
                      alpha=alpha, beta=beta, gamma=gamma)
    points = true.to_raw(G * sphere(15, rng))
    got = normfit.closed_form(points, G)
    assert np.allclose(got.as_vector(), true.as_vector(), rtol=1e-7, atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(1e-3, 1e3), st.floats(-1, 1))
def test_quadric_normalisation_is_independent_of_scale_and_sign(seed, factor, sign):
    rng = np.random.default_rng(seed)
    q = ellipsoid.fit(3 * sphere(20, rng) + 1)
    s = factor * (1 if sign >= 0 else -1)
    scaled = ellipsoid.Quadric(a=s * q.a, p=s * q.p, h=s * q.h)
    assert np.allclose(scaled.shape, q.shape) and np.allclose(scaled.centre, q.centre)


def test_structured_factor_has_the_pattern_and_reproduces_the_shape():
    e = np.array([[1.1, 0, 0.02], [0.03, 0.9, -0.01], [0, 0, 1.05]])
    f = e.T @ e
    got = ellipsoid.structured_factor(f)
    assert np.allclose(got, e) and np.allclose(got.T @ got, f)


def test_elongated_ellipsoid_is_fitted_by_the_k_search():
    # Axis ratio 4: k = 4 alone gives a 66 % radius error (docs/method.md, step 2).
    rng = np.random.default_rng(3)
    radii = np.array([1.0, 4.0, 1.5])
    points = sphere(300, rng) * radii + rng.normal(scale=1e-4, size=(300, 3))
    q = ellipsoid.fit(points)
    got = np.sort(1 / np.sqrt(np.linalg.eigvalsh(q.shape)))
    assert np.allclose(got, np.sort(radii), rtol=2e-3)


def test_too_few_points_are_refused():
    with pytest.raises(FitError, match="at least 10"):
        ellipsoid.fit(np.eye(3))


def test_similarity_equivariance():
    # LG uses rotation invariants only: fitting rotated, shifted points gives the rotated fit.
    rng = np.random.default_rng(5)
    points = sphere(30, rng) * [1.0, 1.05, 0.97] + rng.normal(scale=0.01, size=(30, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    a = ellipsoid.fit(points)
    b = ellipsoid.fit(points @ q.T * 7.0 + 2.0)
    assert np.allclose(b.shape, q @ a.shape @ q.T / 49.0, rtol=1e-9, atol=1e-12)
