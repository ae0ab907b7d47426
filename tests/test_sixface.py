"""Six-face recordings: the six-position (Ferraris) design, fitted with bias and scale (issue 16).

Six faces held once determine the six terms of the bias-scale model exactly: calibrated without
--force, the model chosen by the poses, no pose left to check the fit (cross-validation null),
and the 1σ from the within-pose noise alone.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import recording_of

from fieldcal import coverage, normfit, pipeline
from fieldcal.cli import run
from fieldcal.errors import FieldcalWarning
from fieldcal.model import AccelModel, ModelKind
from fieldcal.simulate import SimConfig, simulate

G = 9.80665
FACES = np.vstack([np.eye(3), -np.eye(3)])
CORNERS = np.array([u for name, u in coverage.CANONICAL.items() if name.startswith("corner")])
IMUCAL = Path(__file__).parent / "data" / "imucal_ferraris"
ANNOTATED = ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z",
             "--rate", "204.8"]
#: Orthogonal axes: the bias-scale model is then the truth, and its 1σ can be checked.
ORTHOGONAL = AccelModel(bias=np.array([0.25, -0.15, 0.35]), scale=np.array([1.01, 0.985, 1.02]),
                        alpha=0.0, beta=0.0, gamma=0.0)


def tilted(directions, degrees, seed=0):
    rng = np.random.default_rng(seed)
    u = directions + math.radians(degrees) * rng.normal(size=directions.shape) / math.sqrt(2)
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def test_six_faces_are_recognised_held_by_hand():
    assert coverage.six_faces(tilted(FACES, 3.0))
    assert coverage.faces_only(tilted(FACES, 3.0))
    assert not coverage.six_faces(FACES[:5])  # -Z missing
    assert not coverage.six_faces(np.vstack([FACES[:5], FACES[:1]]))
    assert not coverage.six_faces(np.vstack([FACES, CORNERS[:1]]))
    assert not coverage.faces_only(tilted(FACES, 25.0, seed=2))


def test_six_faces_held_once_are_exactly_determined_for_bias_and_scale():
    result = coverage.assess(tilted(FACES, 3.0) * 9.8, n_columns=6)
    assert result.verdict is coverage.Verdict.MARGINAL
    assert result.reasons == ["exactly determined: no pose is left to check the fit (6 poses, "
                              "one per face, for 6 parameters)"]
    assert any("corner" in line for line in result.advice)
    # Six poses that are not the faces are still too few; the full model is refused on faces.
    other = coverage.assess(np.vstack([FACES[:5], CORNERS[:1]]) * 9.8, n_columns=6)
    assert other.verdict is coverage.Verdict.INSUFFICIENT
    assert other.reasons[0] == "only 6 poses; at least 7 are needed"
    assert "faces only" in coverage.assess(FACES * 9.8).reasons[-1]


def test_the_model_is_chosen_by_the_poses():
    centre = coverage.estimate_centre(FACES * 9.8)
    kind, note = pipeline.choose_model(centre, tilted(FACES, 2.0) * 9.8)
    assert kind is ModelKind.BIAS_SCALE
    assert note.startswith("model bias-scale, chosen: the poses are faces only")
    canonical = np.vstack([FACES, CORNERS]) * 9.8
    assert pipeline.choose_model(coverage.estimate_centre(canonical), canonical) == (
        ModelKind.FULL, "")


def test_an_exactly_determined_fit_has_no_residual_and_no_cross_validation():
    means = ORTHOGONAL.to_raw(G * tilted(FACES, 3.0))
    noise = np.full((6, 3), 1e-6)
    fit = normfit.fit(means, noise, G, kind=ModelKind.BIAS_SCALE)
    assert np.allclose(fit.model.as_vector(), ORTHOGONAL.as_vector(), atol=1e-9)
    assert np.max(np.abs(fit.residuals)) < 1e-12
    assert fit.cross_validated is None and math.isnan(fit.birge_ratio) and not fit.inflated
    # The 1σ are the pose noise propagated, nothing else: the bound at the truth.
    bound = normfit.cramer_rao(ORTHOGONAL, G * tilted(FACES, 3.0), noise, G, ModelKind.BIAS_SCALE)
    assert np.allclose(fit.sigma[:6], np.sqrt(np.diag(bound))[:6], rtol=1e-6)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_simulated_six_face_log_is_calibrated_within_its_1_sigma(seed):
    config = SimConfig(poses="faces", hold_s=8.0, accel_model=ORTHOGONAL, gyro=False)
    sim = simulate(config, np.random.default_rng(seed))
    reduced = pipeline.reduce(recording_of(sim))
    analysed = pipeline.analyse_accel(reduced, pipeline.detect(reduced), gravity=G, kind=None)
    assert analysed.kind is ModelKind.BIAS_SCALE and len(analysed.poses) == 6
    predicted = pipeline.predicted_sigma(analysed)
    with pytest.warns(FieldcalWarning, match="exactly determined"):
        fitted = pipeline.fit_accel(analysed)
    cal = fitted.calibration
    error = (cal.model.as_vector() - ORTHOGONAL.as_vector())[:6]
    # 4σ: a 1-in-16000 event per parameter for a true 1σ; bench/sixface.py checks the
    # 68 % / 95 % shares over 200 seeds.
    assert np.all(np.abs(error) < 4 * cal.sigma[:6])
    # Before the fit (at a nominal model) and after it, the same noise gives the same 1σ.
    assert predicted is not None
    assert np.allclose(predicted[:6], cal.sigma[:6], rtol=0.1)


def test_six_faces_through_the_command_line(tmp_path, capsys):
    log, out = tmp_path / "faces.csv", tmp_path / "faces.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "t.json"), "--poses",
                "faces", "--hold", "6", "--no-gyro", "--seed", "4"]) == 0
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert ("warning: pose coverage is marginal: exactly determined: no pose is left to check "
            "the fit (6 poses, one per face, for 6 parameters)") in captured.err
    # A long verdict goes on in lines indented by 12: read it as one line.
    summary = captured.out.replace("\n" + " " * 12, " ")
    assert ("  recording: model bias-scale, chosen: the poses are faces only, which cannot "
            "observe the angles between the axes, so orthogonal axes are assumed; add corner "
            "poses to fit the full model") in summary
    assert "after (fitted poses): 0 by construction" in summary
    assert ("cross-validated (leave one pose out): impossible, no pose is left to hold out"
            in summary)
    assert ("note      exactly determined: no pose is left to check the fit (6 poses for 6 "
            "parameters); the 1σ are the within-pose noise of each pose mean propagated "
            "through the solution, with no residuals to check or scale them, and hold only for "
            "orthogonal axes (axes 0.5-0.8° off, on faces held 3° off level, give errors about "
            "10x larger)") in summary
    assert ("verdict   accel usable with care: Six faces, one pose each, determine bias and "
            "scale exactly: no pose is left to check the fit, and the 1σ rest on the "
            "within-pose noise alone.") in summary
    accel_doc = json.loads(out.read_text(encoding="utf-8"))["sensors"]["accel"]
    assert accel_doc["model"]["kind"] == "bias-scale"
    assert accel_doc["quality"]["cross_validated"] is None
    assert accel_doc["quality"]["coverage"]["verdict"] == "marginal"
    # Asked for, the full model is still refused on faces only.
    assert run(["calibrate", str(log), "-o", str(tmp_path / "full.json"), "--model",
                "full"]) == 3
    assert "faces only" in capsys.readouterr().err


def test_the_html_report_says_cross_validation_is_impossible(tmp_path):
    log, out = tmp_path / "faces.csv", tmp_path / "faces.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "t.json"), "--poses",
                "faces", "--hold", "6", "--no-gyro", "--seed", "5"]) == 0
    page = tmp_path / "faces.html"
    assert run(["calibrate", str(log), "-o", str(out), "--report", str(page), "-q"]) == 0
    assert ("cross-validated: impossible, no pose is left to hold out (exactly determined)"
            in page.read_text(encoding="utf-8"))


def _imucal_snapshot() -> tuple[np.ndarray, np.ndarray]:
    """imucal's own estimate of annotated_session.csv (its tests/snapshots/example_cal.json):
    bias b_a (counts) and the diagonal of K_a·R_a (counts per m/s² for its g = 9.81)."""
    snap = json.loads((IMUCAL / "example_cal.json").read_text(encoding="utf-8"))
    return np.array(snap["b_a"]), np.diag(snap["K_a"]) * np.diag(np.array(snap["R_a"]))


def test_imucal_annotated_six_faces_agree_with_imucal_within_the_1_sigma(tmp_path, capsys):
    out = tmp_path / "annotated.cal.json"
    assert run(["calibrate", str(IMUCAL / "annotated_session.csv"), *ANNOTATED, "-o",
                str(out)]) == 0
    summary = capsys.readouterr().out
    assert "model bias-scale, chosen" in summary and "6 static poses used" in summary
    # The rotations turn about gravity, which the accelerometer cannot see: not motions.
    assert "the gyro was not calibrated" in summary
    doc = json.loads(out.read_text(encoding="utf-8"))["sensors"]["accel"]
    bias, scale = np.array(doc["model"]["bias"]), np.array(doc["model"]["scale"])
    bias_sigma, scale_sigma = (np.array(doc["uncertainty"]["bias"]),
                               np.array(doc["uncertainty"]["scale"]))
    imucal_bias, imucal_scale = _imucal_snapshot()
    # imucal's six-position formulas take each face as exactly level: b = (up + down)/2 and
    # K·R = (up − down)/2g along the axis, so a face tilted by θ reads g·cos θ there. The norm
    # fit sees the tilt; predicted from fieldcal's own result and pose means, imucal's
    # estimate differs by the cos θ terms (0.5 counts of z bias on this recording, where the
    # −Z face is tilted 2°):
    means = np.array([p.mean for p in _poses(doc)])
    up_g = (means - bias) / scale / G
    cos_tilt = np.sqrt(1 - (np.sum(up_g**2, axis=1, keepdims=True) - up_g**2))
    predicted_bias, predicted_scale = np.empty(3), np.empty(3)
    for k in range(3):
        plus, minus = np.argmax(up_g[:, k]), np.argmin(up_g[:, k])
        predicted_bias[k] = bias[k] + scale[k] * G * (cos_tilt[plus, k] - cos_tilt[minus, k]) / 2
        predicted_scale[k] = scale[k] * G / 9.81 * (cos_tilt[plus, k] + cos_tilt[minus, k]) / 2
    # What is left is which samples each tool averaged (imucal the hand-cut sections whole,
    # fieldcal the still part of each): within 3σ of fieldcal's 1σ (measured: 0.5, 1.1,
    # 0.7σ for the bias, 1.1, 1.3, 0.8σ for the scale; before the tilt terms 0.3, 1.2, 3.0σ
    # and 4.7, 0.5, 3.0σ).
    assert np.all(np.abs(imucal_bias - predicted_bias) < 3 * bias_sigma)
    assert np.all(np.abs(imucal_scale - predicted_scale) < 3 * scale_sigma * G / 9.81)


def _poses(doc: dict) -> list:
    """The poses the calibration used, from its intervals (seconds at 204.8 Hz)."""
    from fieldcal import api
    analysis = api.analyse(IMUCAL / "annotated_session.csv", columns=dict(
        item.split("=") for item in ANNOTATED[1].split(",")), rate_hz=204.8)
    assert [list(span) for p in analysis.accel.poses for span in p.spans] == doc["intervals"]
    return analysis.accel.poses
