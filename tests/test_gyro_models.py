"""The gyro's reduced models and their choice by the fitted motions (gyro.select)."""

from __future__ import annotations

import numpy as np
import pytest
from test_gyro import HAND, motions_of, true_parameters

from fieldcal import gyro
from fieldcal.errors import InputError
from fieldcal.simulate import SimConfig, simulate

#: Orthogonal gyro axes turned against the accelerometer's by (0.4°, -0.3°, 1.2°) about x, y,
#: z: rows of D along the rows of that rotation Q, so C_ij = Q_ij / Q_ii (≈ -C_ji).
_Q = gyro.rotation._qmatrix(gyro.rotation._qexp(np.radians([0.4, -0.3, 1.2])))
TURNED = tuple(float(_Q[i, j] / _Q[i, i]) for i, j in zip([0, 0, 1, 1, 2, 2],
                                                           [1, 2, 0, 2, 0, 1], strict=True))


def session(seed: int, n_poses: int, misalignment: tuple[float, ...]):
    sim = simulate(SimConfig(**{**HAND, "n_poses": n_poses,
                                "gyro_misalignment": misalignment}),
                   np.random.default_rng(seed))
    motions, still = motions_of(sim)
    return sim, motions, gyro.still_bias(still).bias


def test_thirty_motions_of_a_non_orthogonal_gyro_keep_the_full_model() -> None:
    sim, motions, bias = session(11, 31, HAND["gyro_misalignment"])
    choice = gyro.select(motions, bias)
    # Well determined (measured: largest leverage 0.68): the reduced models are not tried...
    assert choice.model == "full" and set(choice.criterion) == {"full"}
    assert choice.fit.leverage is not None
    assert float(np.max(choice.fit.leverage)) <= gyro.LEVERAGE_LIMIT
    assert "full (9 terms): every motion decides at most" in choice.reason
    np.testing.assert_allclose(choice.fit.leverage.sum(), 9.0, rtol=1e-6)
    # ...and would lose by far (measured: AICc -1050 full against -532 and -539).
    for model in ("rotation-scale", "scale"):
        reduced = gyro.information_criterion(gyro.fit(motions, bias, model=model))
        assert choice.criterion["full"] < reduced - 100
    _, _, misalignment = true_parameters(sim)
    assert np.max(np.abs(np.degrees(choice.fit.misalignment - misalignment))) < 0.03


@pytest.mark.parametrize("flip", [(1.0, 1.0, 1.0), (1.0, -1.0, -1.0)])
def test_a_dozen_motions_of_a_turned_orthogonal_gyro_choose_rotation_scale(flip) -> None:
    sim, motions, bias = session(12, 13, TURNED)
    sign = np.array(flip)
    motions = [gyro.Motion(t_s=m.t_s, gyro_raw=m.gyro_raw * sign, up_before=m.up_before,
                           up_after=m.up_after, accel_up=m.accel_up) for m in motions]
    choice = gyro.select(motions, bias * sign)
    # Measured: AICc -419 rotation-scale against -411 full and -195 scale.
    assert choice.model == "rotation-scale"
    result = choice.fit
    assert result.model == "rotation-scale" and result.converged
    _, scale, misalignment = true_parameters(sim)
    # The fitted terms are the truth within 3σ; the axes stay orthogonal (C_ij = -C_ji).
    z_scale = (np.abs(result.scale) - scale) / result.scale_sigma
    z_turn = (result.misalignment - misalignment) / result.misalignment_sigma
    assert np.all(np.abs(z_scale) < 3) and np.all(np.abs(z_turn) < 3)
    np.testing.assert_allclose(result.misalignment[[0, 1, 3]], -result.misalignment[[2, 4, 5]],
                               atol=2e-4)
    # Six terms, six dof more than the full model's: its covariance has rank 6.
    assert np.linalg.matrix_rank(result.correction_covariance, tol=1e-12
                                 * np.abs(result.correction_covariance).max()) == 6


def test_the_scale_model_holds_the_axes_and_reports_them_without_spread() -> None:
    _, motions, bias = session(13, 13, (0.0,) * 6)
    result = gyro.fit(motions, bias, model="scale")
    assert np.count_nonzero(result.correction - np.diag(np.diag(result.correction))) == 0
    assert np.all(result.misalignment == 0) and np.all(result.misalignment_sigma == 0)
    assert gyro.select(motions, bias, models=("scale",)).reason == "scale (3 terms), as asked"


def test_an_unknown_model_is_refused_and_too_few_equations_rank_last() -> None:
    _, motions, bias = session(14, 7, (0.0,) * 6)
    with pytest.raises(InputError, match="Unknown gyro model 'diagonal'"):
        gyro.fit(motions, bias, model="diagonal")
    # Six motions give 12 equations: the nine terms leave 3, AICc's correction 90 (measured:
    # -121 full against -206 scale, the truth's model).
    six = gyro.select(motions[:6], bias)
    assert six.model == "scale" and six.criterion["full"] > six.criterion["scale"] + 60
