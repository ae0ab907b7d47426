import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fieldcal import coverage
from fieldcal.model import AccelModel

FACES = np.vstack([np.eye(3), -np.eye(3)])
CORNERS = np.array([u for name, u in coverage.CANONICAL.items() if name.startswith("corner")])
CANONICAL = np.vstack([FACES, CORNERS])
G = 9.80665
COUNTS_PER_M_S2 = 4096 / G  # a ±8 g, 16-bit part


def test_six_faces_and_eight_corners_are_good():
    cond = coverage.condition_number(CANONICAL)
    assert 1.3 < cond < 1.7  # docs/method.md, coverage: inflation 1.02
    assert coverage.assess(CANONICAL * 9.8).verdict is coverage.Verdict.GOOD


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
    upper = np.array([u for u in CANONICAL if u[2] >= 0])
    advice = coverage.suggest(upper)
    assert advice and all("-Z" in item for item in advice)


# -- the centre of the pose means ---------------------------------------------------------------
def unit(v):
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sensor(rng, counts_per_m_s2=COUNTS_PER_M_S2):
    """A realistic triad: bias up to 0.5 m/s², scales within 4 %, angles within 1°."""
    return AccelModel(bias=counts_per_m_s2 * rng.uniform(-0.5, 0.5, 3),
                      scale=counts_per_m_s2 * rng.uniform(0.96, 1.04, 3),
                      alpha=math.radians(rng.uniform(-1, 1)), beta=math.radians(rng.uniform(-1, 1)),
                      gamma=math.radians(rng.uniform(-1, 1)))


def pose_means(directions, rng, noise_g=2e-4):
    """Pose means in counts of a realistic sensor held at ``directions``, with noise."""
    model = sensor(rng)
    means = model.to_raw(G * directions)
    return means + rng.normal(0, noise_g * G * COUNTS_PER_M_S2, means.shape), model


def offset_binary_40():
    """40 random poses of a 16-bit offset-binary part: 32768 + 4096 counts/g."""
    rng = np.random.default_rng(40)
    directions = unit(rng.normal(size=(40, 3)))
    means, model = pose_means(directions, rng)
    return means + 32768, model, directions


def pose_set(kind, n, rng):
    if kind == "uniform":
        return unit(rng.normal(size=(n, 3)))
    if kind == "hemisphere":
        u = unit(rng.normal(size=(n, 3)))
        return u * np.where(u[:, 2:] < 0, -1, 1)
    if kind == "cap":
        tilt = np.radians(rng.uniform(0, rng.uniform(15, 80), n))
        yaw = rng.uniform(0, 2 * np.pi, n)
        return np.column_stack([np.sin(tilt) * np.cos(yaw), np.sin(tilt) * np.sin(yaw),
                                np.cos(tilt)])
    return unit(CANONICAL[rng.integers(0, 14, n)] + 0.05 * rng.normal(size=(n, 3)))


def same_judgement(a: coverage.Coverage, b: coverage.Coverage) -> None:
    assert a.verdict is b.verdict
    assert a.octants == b.octants
    assert a.advice == b.advice
    # As in same_conditions: the offset's rounding grows with cond(H), so far above the refusal
    # limit only the first digits agree (1.03e-6 apart at cond 7.4e4, offsets of 16384 g).
    usable = a.condition_number < 5 * coverage.REFUSE_ABOVE
    assert a.condition_number == pytest.approx(b.condition_number, rel=1e-6 if usable else 1e-3)


def same_conditions(a, b):
    # Rounding of the offset is amplified by cond(H): far above the refusal limit only the
    # first digits, and beyond ~1e4 only the judgement (hopeless either way), must agree.
    finite = np.isfinite(a)
    assert np.array_equal(finite, np.isfinite(b))
    usable = finite & (a < 5 * coverage.REFUSE_ABOVE)
    assert np.allclose(a[usable], b[usable], rtol=1e-6, atol=0)
    poor = finite & ~usable & (a < 1e4)
    assert np.allclose(a[poor], b[poor], rtol=1e-3, atol=0)
    assert np.all(b[finite & ~usable & ~poor] > 100 * coverage.REFUSE_ABOVE)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(4, 30),
       kind=st.sampled_from(["uniform", "hemisphere", "cap", "clustered"]),
       columns=st.sampled_from([6, 9]),
       offset=st.lists(st.floats(-1e5, 1e5), min_size=3, max_size=3),
       factor=st.floats(1e-3, 1e3))
@example(seed=231306100, n=9, kind="hemisphere", columns=9, offset=[0.0, 8192.0, 16384.0],
         factor=0.001)
def test_the_judgement_ignores_a_constant_offset_and_the_unit(seed, n, kind, columns, offset,
                                                                factor):
    rng = np.random.default_rng(seed)
    means, _ = pose_means(pose_set(kind, n, rng), rng)
    moved = factor * means + np.array(offset) * COUNTS_PER_M_S2 * G  # offsets up to 1e5 g
    same_judgement(coverage.assess(means, n_columns=columns),
                   coverage.assess(moved, n_columns=columns))
    same_conditions(coverage.leave_one_out_conditions(means, columns),
                    coverage.leave_one_out_conditions(moved, columns))


@settings(max_examples=20, deadline=None)
@given(offset=st.lists(st.floats(-1e5, 1e5), min_size=3, max_size=3),
       factor=st.floats(1e-3, 1e3), noisy=st.booleans(), columns=st.sampled_from([6, 9]))
def test_the_canonical_fourteen_are_judged_alike_about_any_offset(offset, factor, noisy, columns):
    rng = np.random.default_rng(14)
    means = pose_means(CANONICAL, rng)[0] if noisy else G * CANONICAL
    moved = factor * means + np.array(offset) * G
    result = coverage.assess(moved, n_columns=columns)
    same_judgement(coverage.assess(means, n_columns=columns), result)
    assert result.verdict is coverage.Verdict.GOOD and result.octants == 8
    same_conditions(coverage.leave_one_out_conditions(means, columns),
                    coverage.leave_one_out_conditions(moved, columns))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 30),
       offset=st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
       factor=st.floats(1e-3, 1e3))
def test_the_centre_is_translation_and_scale_equivariant(seed, n, offset, factor):
    rng = np.random.default_rng(seed)
    means, _ = pose_means(pose_set("uniform", n, rng), rng)
    radius = 4096.0
    shift = np.array(offset) * radius
    plain, moved = coverage.estimate_centre(means), coverage.estimate_centre(factor * means + shift)
    assert moved.method == plain.method
    assert np.allclose(moved.point, factor * plain.point + shift, rtol=0,
                       atol=1e-9 * factor * radius * (1 + np.max(np.abs(offset))))
    assert np.allclose(moved.directions(factor * means + shift), plain.directions(means),
                       atol=1e-7)


def test_an_offset_binary_recording_is_judged_as_the_same_recording_minus_mid_scale():
    means, model, directions = offset_binary_40()
    shifted, centred = coverage.assess(means), coverage.assess(means - 32768)
    same_judgement(shifted, centred)
    assert shifted.verdict is coverage.Verdict.GOOD and shifted.octants == 8
    # About the Li-Griffiths centre the directions are the calibrated ones: cond(H) as for the
    # true directions (2.29), where about the origin all 40 means point one way (cond 9e6).
    assert shifted.centre.method == "ellipsoid"
    assert shifted.condition_number == pytest.approx(coverage.condition_number(directions),
                                                     rel=1e-3)
    assert np.allclose(shifted.centre.point, model.bias + 32768, atol=2.0)  # counts
    about_origin = coverage.assess(means, centre=np.zeros(3))
    assert about_origin.condition_number > 1e6 and about_origin.octants == 1
    same_conditions(coverage.leave_one_out_conditions(means),
                    coverage.leave_one_out_conditions(means - 32768))


def test_a_known_centre_moves_with_the_offset():
    means, model, _ = offset_binary_40()
    given_point = coverage.assess(means, centre=model.bias + 32768)
    same_judgement(given_point, coverage.assess(means - 32768, centre=model.bias))
    fitted = coverage.Centre.from_model(AccelModel(
        bias=model.bias + 32768, scale=model.scale, alpha=model.alpha, beta=model.beta,
        gamma=model.gamma))
    assert np.allclose(fitted.directions(means), unit(model.apply(means - 32768)))
    assert coverage.assess(means, centre=fitted).condition_number == pytest.approx(
        coverage.assess(means).condition_number, rel=1e-3)


def test_the_centre_model_is_the_richest_the_poses_observe():
    rng = np.random.default_rng(3)
    tilted = unit(np.vstack([FACES, FACES]) + 0.02 * rng.normal(size=(12, 3)))
    faces, _ = pose_means(tilted, rng)
    # Faces cannot observe the angles, so no Li-Griffiths fit skews their directions.
    assert coverage.estimate_centre(faces + 32768).method == "axis-aligned"
    result = coverage.assess(faces + 32768)
    assert "faces only" in result.reasons[-1]
    assert coverage.assess(faces + 32768, n_columns=6).verdict is coverage.Verdict.GOOD
    tilt, yaw = np.radians(rng.uniform(0, 25, 20)), rng.uniform(0, 2 * np.pi, 20)
    cap, _ = pose_means(np.column_stack([np.sin(tilt) * np.cos(yaw), np.sin(tilt) * np.sin(yaw),
                                         np.cos(tilt)]), rng)
    assert coverage.estimate_centre(cap).method == "sphere"
    assert coverage.estimate_centre(pose_means(CANONICAL[:6], rng)[0]).method == "sphere"


def test_with_fewer_than_four_poses_the_centre_is_the_smallest_sphere_through_them():
    two = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 7.0]])
    assert np.allclose(coverage.estimate_centre(two).point, [2.0, 2.0, 5.0])
    three = np.array([[1.0, 0.0, 5.0], [-1.0, 0.0, 5.0], [0.0, 1.0, 5.0]])
    assert np.allclose(coverage.estimate_centre(three).point, [0.0, 0.0, 5.0])
    one = coverage.assess(np.array([[1.0, 2.0, 3.0]]))
    assert one.verdict is coverage.Verdict.INSUFFICIENT and one.octants == 0 and one.advice


def test_leave_one_out_conditions_match_one_at_a_time():
    means, _, _ = offset_binary_40()
    centre = coverage.estimate_centre(means)
    fast = coverage.leave_one_out_conditions(means)
    slow = [coverage.condition_number(np.delete(centre.directions(means), i, axis=0))
            for i in range(len(means))]
    assert np.allclose(fast, slow)


# -- nominal sensitivity and zero of a counts sensor -----------------------------------------------
@pytest.mark.parametrize(("norm", "expected"), [
    (4096 * 1.02, 4096.0), (4000.0, 4096.0), (16384 * 0.96, 16384.0), (256.0, 256.0),
    (1003.0, 1000.0), (2048 * 0.98, 2048.0)])
def test_a_standard_sensitivity_is_recognised(norm, expected):
    assert coverage.standard_sensitivity(norm) == (expected, "")


@pytest.mark.parametrize(("norm", "words"), [
    (3000.0, "not within 5 %"), (1012.0, "could be 1024 or 1000"), (0.0, "not a positive")])
def test_a_non_standard_sensitivity_is_none_with_the_reason(norm, words):
    sensitivity, reason = coverage.standard_sensitivity(norm)
    assert sensitivity is None and words in reason


def test_the_nominal_zero_is_zero_or_mid_scale():
    assert coverage.nominal_zero([30.0, -200.0, 410.0], 4096) == (0.0, "")
    assert coverage.nominal_zero(np.array([100.0, -300.0, 600.0]) + 32768, 4096) == (32768.0, "")
    assert coverage.nominal_zero([2048 + 40, 2048 - 60, 2048], 256) == (2048.0, "")
    zero, reason = coverage.nominal_zero([20000.0, 20000.0, 20000.0], 4096)
    assert zero is None and "nominal zero is unknown" in reason
