"""The motions' analytic Jacobian (fieldcal.gyro.jacobian) against central finite differences.

On simulated motions of every raw-data class a gyro fit meets: rad/s, counts, deg/s,
offset-binary counts, bursty stamps (repeated time stamps: zero steps), uneven-noise holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from fieldcal import gyro
from fieldcal.gyro import gsens, jacobian, motions
from fieldcal.simulate import SimConfig, simulate
from tests.test_gyro import HAND, motions_of
from tests.test_gyro_gsens import G_TRUE, g_config, observations

#: Raw-data classes: SimConfig options on top of the hand motions (fewer, shorter poses).
CLASSES = {
    "rad/s": {},
    "counts": {"gyro_units": "counts", "gyro_offset": 40.0},
    "deg/s": {"gyro_units": "deg/s"},
    "offset-binary": {"gyro_units": "counts", "gyro_offset": 32768.0},
    "bursty": {"bursty": 8, "rate_hz": 99.4},
    "uneven noise": {"noisy_poses": 4, "noisy_factor": 4.0},
}
#: Central differences: truncation O(h²) and rounding O(ε/h) both far below 1e-5 relative.
_H = 1e-5


def _sim(name: str, seed: int):
    config = {**HAND, "n_poses": 12, **g_config(G_TRUE), **CLASSES[name]}
    return simulate(SimConfig(**config), np.random.default_rng(seed))


def _relative(analytic: np.ndarray, numeric: np.ndarray) -> float:
    return float(np.linalg.norm(analytic - numeric) / np.linalg.norm(numeric))


@pytest.mark.parametrize("name", list(CLASSES))
@pytest.mark.parametrize("model", gyro.GYRO_MODELS)
def test_the_plain_fits_jacobian_is_the_central_difference(name: str, model: str) -> None:
    sim = _sim(name, 11)
    found, still = motions_of(sim)
    bias = gyro.still_bias(still).bias
    batch = motions._batch(found, bias)
    # Away from the optimum (residuals of a few degrees) and off the model's own form for the
    # reduced ones: the Jacobian is tested where the fit starts, not only where it ends.
    m = motions._reduced_start(motions.first_estimate(found, bias), model)
    n = gyro.MODEL_TERMS[model]
    numeric = np.stack([(motions._residual_vector(batch, motions._update(m, _H * e[None], model)[0])
                         - motions._residual_vector(batch,
                                                    motions._update(m, -_H * e[None], model)[0]))
                        / (2 * _H) for e in np.eye(n)], axis=1)
    analytic = motions._jacobian(batch, m, motions._residual_vector(batch, m), model)
    assert analytic.shape == numeric.shape
    assert _relative(analytic, numeric) <= 1e-5


@pytest.mark.parametrize("name", list(CLASSES))
@pytest.mark.parametrize("g_terms", ["full", "isotropic"])
def test_the_g_sensitive_jacobian_is_the_central_difference(name: str, g_terms: str) -> None:
    sim = _sim(name, 12)
    found, holds, today = observations(sim)
    b0, h0 = gsens.hold_start(holds, today.correction)
    x = (today.correction, b0, today.correction @ h0)
    problem = gsens._Problem(
        samples=jacobian._padded(found, force=True), hold_raw=holds.gyro_raw,
        hold_force=holds.force_m_s2, hold_earth=holds.earth_rad_s, model=today.model,
        g_terms=g_terms, unit_b=1e-3 * float(np.mean(np.abs(np.diag(np.linalg.inv(x[0]))))),
        sigma_motion=1e-3, sigma_hold=0.5 * float(np.mean(np.abs(b0))) + 1e-3)
    numeric = np.stack([(gsens._whitened(problem, gsens._step(problem, x, _H * e))
                         - gsens._whitened(problem, gsens._step(problem, x, -_H * e)))
                        / (2 * _H) for e in np.eye(problem.terms)], axis=1)
    analytic = gsens._jacobian(problem, x, gsens._whitened(problem, x))
    k = len(found)
    # The motions' rows and the holds' rows each. The holds' are exact (linear): what is left
    # is the differences' rounding, ε·|raw|/h, 5e-8 of the Jacobian at 32768 offset counts.
    assert _relative(analytic[:3 * k], numeric[:3 * k]) <= 1e-5
    assert _relative(analytic[3 * k:], numeric[3 * k:]) <= 1e-6


def test_suffix_products_are_the_products_of_the_steps_after_each() -> None:
    rng = np.random.default_rng(5)
    for length in (1, 2, 3, 5, 8, 13):
        q = rng.normal(size=(4, 2, length))
        q /= np.linalg.norm(q, axis=0)
        after = np.stack(jacobian._suffixes(tuple(q)), axis=-1)  # (2, length, 4)
        for i in range(length):
            expected = np.array([[1.0, 0.0, 0.0, 0.0]] * 2)
            for j in range(length - 1, i, -1):  # Q_{i+1}···Q_L, built from the right
                expected = np.stack(jacobian._qmul_parts(tuple(q[:, :, j]),
                                                         tuple(expected.T)), axis=-1)
            assert np.allclose(after[:, i], expected, atol=1e-14)
