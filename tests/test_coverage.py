import numpy as np
import pytest

from fieldcal import coverage

FACES = np.vstack([np.eye(3), -np.eye(3)])
CORNERS = np.array([u for name, u in coverage.CANONICAL.items() if name.startswith("corner")])


def test_six_faces_and_eight_corners_are_good():
    cond = coverage.condition_number(np.vstack([FACES, CORNERS]))
    assert 1.3 < cond < 1.7  # METHODS §6: inflation 1.02
    assert coverage.assess(np.vstack([FACES, CORNERS]) * 9.8).verdict is coverage.Verdict.GOOD


def test_six_faces_cannot_observe_the_angles():
    assert coverage.condition_number(FACES) == np.inf
    assert coverage.condition_number(FACES, n_columns=6) < 5  # but bias and scale they can
    result = coverage.assess(np.vstack([FACES, FACES]) * 9.8)
    assert result.verdict is coverage.Verdict.INSUFFICIENT
    assert "faces only" in result.reasons[-1]
    assert any("corner" in item for item in result.advice)


def test_eight_corners_cannot_separate_the_scales():
    assert coverage.condition_number(CORNERS) == np.inf


def test_a_cap_of_poses_is_refused():
    rng = np.random.default_rng(0)
    tilt = np.radians(rng.uniform(0, 30, 20))
    yaw = rng.uniform(0, 2 * np.pi, 20)
    cap = np.column_stack([np.sin(tilt) * np.cos(yaw), np.sin(tilt) * np.sin(yaw), np.cos(tilt)])
    result = coverage.assess(cap)
    assert result.condition_number > coverage.REFUSE_ABOVE
    assert result.verdict is coverage.Verdict.INSUFFICIENT and result.octants <= 4


@pytest.mark.parametrize("count", [10, 11])
def test_fewer_than_twelve_poses_are_insufficient_for_the_full_model(count):
    rng = np.random.default_rng(count)
    u = rng.normal(size=(count, 3))
    result = coverage.assess(u)
    assert result.verdict is coverage.Verdict.INSUFFICIENT
    assert f"only {count} poses" in result.reasons[0]


def test_advice_targets_the_missing_half_of_the_sphere():
    upper = np.array([u for u in np.vstack([FACES, CORNERS]) if u[2] >= 0])
    advice = coverage.suggest(upper)
    assert advice and all("-Z" in item for item in advice)
