"""Observability is decided by rank tests, never by whether LAPACK raises (issue 16).

numpy 2.4.6 with OpenBLAS 0.3.31 inverts an exactly singular information matrix to finite
garbage instead of raising. The fixture ``lapack_never_raises`` makes every build behave like
that (inv and solve by pseudo-inverse), so these tests catch a decision left to the exception
on any BLAS.
"""

import numpy as np
import pytest

from fieldcal import coverage, ellipsoid, normfit, pipeline, points, rank
from fieldcal.calibration import GyroResult
from fieldcal.errors import FitError, FormatError
from fieldcal.model import AccelModel, ModelKind

G = 9.80665


@pytest.fixture
def lapack_never_raises(monkeypatch):
    real_pinv = np.linalg.pinv
    monkeypatch.setattr(np.linalg, "inv", lambda a: real_pinv(a))
    monkeypatch.setattr(np.linalg, "solve",
                        lambda a, b: np.matmul(real_pinv(a), b))


def _singular(values, seed=0):
    """A symmetric matrix with these singular values, turned by a random rotation."""
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(len(values),) * 2))
    return q @ np.diag(values) @ q.T


def test_a_matrix_with_singular_values_1_and_1e_17_is_rank_deficient():
    # inv of it returns entries of about 1e17 on numpy 2.4.6/OpenBLAS 0.3.31 without raising.
    matrix = _singular([1.0, 1e-17])
    assert rank.information_condition(matrix) > rank.MAX_INFORMATION_CONDITION
    assert not rank.is_observable(matrix)
    assert rank.inverse_information(matrix) is None


def test_a_zero_diagonal_entry_is_a_parameter_nothing_observes():
    assert rank.inverse_information(np.diag([1.0, 0.0, 2.0])) is None


def test_a_full_rank_matrix_in_mixed_units_is_inverted():
    # Parameters in counts beside radians: diagonal from 1e-6 to 1e6, correlated.
    scale = np.array([1e-6, 1.0, 1e3, 1e6])
    matrix = _singular([4.0, 2.0, 1.0, 0.5], seed=3) * scale[:, None] * scale[None, :]
    inverse = rank.inverse_information(matrix)
    assert inverse is not None
    assert np.allclose(inverse, np.linalg.inv(matrix), rtol=1e-9, atol=0)


def test_full_column_rank_sees_points_on_a_plane():
    angle = np.linspace(0, 2 * np.pi, 30)
    circle = np.column_stack([np.cos(angle), np.sin(angle), np.full(30, 0.3)])
    assert not rank.full_column_rank(np.column_stack([circle, np.ones(30)]))
    sphere = np.random.default_rng(1).normal(size=(30, 3))
    assert rank.full_column_rank(np.column_stack([sphere, np.ones(30)]))


def _faces() -> np.ndarray:
    return np.array([u for name, u in coverage.CANONICAL.items() if not name.startswith("corner")])


def test_the_bound_of_nine_parameters_from_six_faces_is_infinite(lapack_never_raises):
    nominal = AccelModel(bias=np.zeros(3), scale=np.ones(3), alpha=0.0, beta=0.0, gamma=0.0)
    bound = normfit.cramer_rao(nominal, G * _faces(), np.full((6, 3), 1e-6), G, ModelKind.FULL)
    assert np.all(np.isinf(np.diag(bound)))


def test_the_bound_of_six_parameters_from_six_faces_is_finite(lapack_never_raises):
    nominal = AccelModel(bias=np.zeros(3), scale=np.ones(3), alpha=0.0, beta=0.0, gamma=0.0)
    bound = normfit.cramer_rao(nominal, G * _faces(), np.full((6, 3), 1e-6), G,
                             ModelKind.BIAS_SCALE)
    assert np.all(np.isfinite(np.diag(bound))) and np.all(np.diag(bound)[:6] > 0)


def test_predicted_sigma_is_none_for_six_faces_when_inv_does_not_raise(lapack_never_raises):
    from test_pipeline import analysed
    assert pipeline.predicted_sigma(analysed(4, poses="faces")) is None


def test_refine_refuses_poses_that_cannot_determine_the_model(lapack_never_raises):
    # Every pose in the x-y plane: nothing moves the z bias or scale.
    angle = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    means = np.column_stack([np.cos(angle), np.sin(angle), np.zeros(12)])
    start = AccelModel(bias=np.zeros(3), scale=np.full(3, 1 / G), alpha=0.0, beta=0.0,
                       gamma=0.0)
    with pytest.raises(FitError, match="cannot determine the model"):
        normfit.refine(start, means, np.full((12, 3), 1e-6), G, ModelKind.BIAS_SCALE)


def test_points_on_a_plane_have_no_ellipsoid(lapack_never_raises):
    angle = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    circle = np.column_stack([np.cos(angle), np.sin(angle), np.full(40, 0.2)])
    with pytest.raises(FitError, match="plane or a line"):
        ellipsoid.fit(circle)
    for kind in ModelKind:
        with pytest.raises(FitError, match="lie on a plane or a line"):
            points.calibrate_points(circle, 1.0, kind=kind)


def test_a_gyro_correction_that_is_singular_to_rounding_is_refused():
    # np.linalg.inv of diag(1, 1, 1e-17) returns 1e17 without raising on every build.
    section = {"units": {"raw": "rad/s", "calibrated": "rad/s"},
               "correction": {"matrix": np.diag([1.0, 1.0, 1e-17]).tolist(),
                              "offset": [0.0, 0.0, 0.0]}}
    with pytest.raises(FormatError, match="the gyro correction matrix is singular"):
        GyroResult.from_dict(section)


def test_a_cylinder_is_not_an_ellipsoid_when_solve_does_not_raise(lapack_never_raises):
    # x² + y² = 1 up to rounding: A is singular, so the quadric has no centre and no shape.
    cylinder = ellipsoid.Quadric(a=np.diag([1.0, 1.0, 1e-17]), p=np.zeros(3), h=-1.0)
    assert not cylinder.is_ellipsoid()
    with pytest.raises(FitError, match="not positive definite"):
        ellipsoid.structured_factor(np.diag([1.0, 1.0, 1e-17]))
