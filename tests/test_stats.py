import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fieldcal import stats


@settings(max_examples=200, deadline=None)
@given(arrays(float, st.tuples(st.integers(1, 30), st.integers(1, 4)),
              elements=st.floats(-1e6, 1e6)), st.integers(0, 1))
def test_median_matches_numpy(x, axis):
    assert np.allclose(stats.median(x, axis=axis), np.median(x, axis=axis))
    assert np.isclose(stats.median(x), np.median(x))


@settings(max_examples=200, deadline=None)
@given(arrays(float, st.integers(1, 50), elements=st.floats(-1e6, 1e6)), st.floats(0, 1))
def test_quantile_matches_numpy(x, q):
    assert np.isclose(stats.quantile(x, q), np.quantile(x, q))


@pytest.mark.parametrize("dof, p", [(3, 0.01), (10, 0.01), (100, 1e-5), (300, 1e-3)])
def test_chi2_quantile_matches_scipy(dof, p):
    from scipy.stats import chi2
    assert stats.chi2_ratio_quantile(dof, p) == pytest.approx(chi2.isf(p, dof) / dof, rel=0.01)


@pytest.mark.parametrize("p", [0.5, 0.1, 0.01, 1e-5, 1e-9])
def test_normal_quantile(p):
    assert 0.5 * math.erfc(stats.normal_quantile(p) / math.sqrt(2)) == pytest.approx(p, rel=1e-9)
