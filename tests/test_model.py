import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal.errors import FitError
from fieldcal.model import AccelModel, identity

angle = st.floats(-0.1, 0.1)
scale = st.floats(0.2, 5.0)
bias = st.floats(-100, 100)


@settings(max_examples=200, deadline=None)
@given(st.tuples(bias, bias, bias), st.tuples(scale, scale, scale), angle, angle, angle)
def test_correction_is_the_inverse_and_round_trips(b, s, alpha, beta, gamma):
    model = AccelModel(bias=b, scale=s, alpha=alpha, beta=beta, gamma=gamma)
    assert np.allclose(model.correction @ model.distortion, np.eye(3), atol=1e-12)
    back = AccelModel.from_correction(model.correction, model.bias)
    assert back.allclose(model, rtol=1e-10, atol=1e-12)


def test_correction_has_the_spec_zero_pattern(truth):
    m = truth.correction
    assert m[0, 1] == 0 and m[2, 0] == 0 and m[2, 1] == 0
    assert np.all(np.diag(m) > 0)


def test_identity_applies_as_identity():
    x = np.array([[1.0, -2.0, 3.0]])
    assert np.allclose(identity().apply(x), x)


def test_apply_and_simulate_are_inverse(truth):
    a = np.array([[0.0, 0.0, 9.8], [1.0, 2.0, 3.0]])
    assert np.allclose(truth.apply(truth.to_raw(a)), a)


def test_geometric_angles_of_an_orthogonal_triad_are_right_angles():
    geo = identity().geometric()
    assert geo["angle_xy"] == pytest.approx(90) and geo["angle_yz"] == pytest.approx(90)


def test_geometric_reading_is_exact(truth):
    # docs/method.md, step 2: exact parameters from the rows of D.
    d = truth.distortion
    geo = truth.geometric()
    assert geo["scale_x"] == pytest.approx(np.linalg.norm(d[0]))
    assert np.radians(geo["alpha"]) == pytest.approx(np.arctan2(d[0, 2], d[0, 0]))
    assert np.radians(geo["gamma"]) == pytest.approx(np.arcsin(d[1, 2] / np.linalg.norm(d[1])))


def test_from_correction_refuses_a_full_matrix():
    with pytest.raises(FitError, match="zero pattern"):
        AccelModel.from_correction(np.ones((3, 3)) + np.eye(3), np.zeros(3))


def test_apply_checks_shape(truth):
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        truth.apply(np.zeros((4, 2)))


def test_negative_scale_is_refused():
    with pytest.raises(ValueError, match="positive scale"):
        AccelModel(bias=[0, 0, 0], scale=[1, -1, 1], alpha=0, beta=0, gamma=0)


def test_the_package_exports_its_api_lazily():
    import doctest
    import subprocess
    import sys

    import fieldcal
    assert fieldcal.AccelModel is AccelModel and "calibrate" in fieldcal.__all__
    light = subprocess.run([sys.executable, "-c", "import sys, fieldcal; "
                            "print('numpy' in sys.modules)"], capture_output=True, text=True)
    assert light.stdout.strip() == "False"
    assert doctest.testmod(fieldcal).failed == 0
