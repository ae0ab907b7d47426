"""Exporters (docs/export.md): each target's text, read back the way the target reads and
applies it, reproduces fieldcal's correction on the calibrated sphere within the stated
worst-case error; bad input gives one error line and the documented exit status.

Each reader below implements the target's own formula, from the source file named in its
docstring (read, not copied).
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from fieldcal import cli, export
from fieldcal.calibration import (
    AccelQuality,
    AccelResult,
    Calibration,
    CoverageSummary,
    ErrorSummary,
    GyroResult,
    calfile,
)
from fieldcal.errors import FieldcalWarning, InputError
from fieldcal.model import AccelModel

G0 = 9.80665
GRAVITY = 9.8123  # the calibrated accel sphere: local gravity, not the standard g
FIELD_UT = 48.5  # the mag reference field
N = 2000


def rotation(axis: list[float], degrees: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = math.radians(degrees)
    return np.eye(3) + math.sin(a) * cross + (1 - math.cos(a)) * cross @ cross


ACCEL = AccelModel(bias=[0.021, -0.013, 0.034], scale=[0.101, 0.0995, 0.1012],
                   alpha=math.radians(0.4), beta=math.radians(-0.25), gamma=math.radians(0.6))
#: gyro M: rad/s per deg/s, with scale errors and ~0.5° misalignment
GYRO_M = math.pi / 180 * np.array([[1.012, 0.006, -0.004], [-0.003, 0.991, 0.008],
                                   [0.005, -0.007, 1.004]])
GYRO_B = np.array([0.31, -0.22, 0.12])  # deg/s
#: mag M: µT per gauss; a soft-iron ellipsoid turned by 2° to the accel frame
MAG_S = np.array([[1.08, 0.05, -0.03], [0.05, 0.94, 0.02], [-0.03, 0.02, 1.01]])
MAG_R = rotation([0.3, -0.5, 0.8], 2.0)
MAG_M = 100.0 * MAG_R @ MAG_S
MAG_B = np.array([0.12, -0.08, 0.21])  # gauss


def gyro_section(matrix: np.ndarray, offset: np.ndarray, raw: str) -> dict:
    return {"units": {"raw": raw, "calibrated": "rad/s"},
            "correction": {"matrix": matrix.tolist(), "offset": offset.tolist()}}


def document(*, mag: bool = True, accel_units: str = "g") -> dict:
    """A calibration with accel and gyro results, and a hand-written mag section in SPEC's
    ``sensors.mag`` shape (correction + units + reference norm)."""
    fit = ErrorSummary(rms=0.01, max_abs=0.03)
    accel = AccelResult(model=ACCEL, units=accel_units, reference_norm=GRAVITY,
                        quality=AccelQuality(residual=fit, cross_validated=fit,
                                             coverage=CoverageSummary(24, 2.5, "good", 8)))
    gyro = GyroResult.from_dict(gyro_section(GYRO_M, GYRO_B, "deg/s"))
    doc = Calibration(sensors={"accel": accel, "gyro": gyro}, source="log.csv").to_dict()
    if mag:
        from fieldcal.calibration import MagCoverage, MagQuality, MagResult

        doc["sensors"]["mag"] = MagResult(
            correction=MAG_M, offset=MAG_B, units="gauss", calibrated_units="uT",
            reference_norm=FIELD_UT, reference="given", aligned=True,
            offset_sigma=np.zeros(3), correction_sigma=np.zeros((3, 3)),
            quality=MagQuality(spread=0.01, cross_validated=0.011, before=0.2, samples=500,
                               method="lg", coverage=MagCoverage(share=0.9, verdict="good"))
        ).to_dict()
    calfile.validate(doc)
    return doc


def on_sphere(triad: export.Result, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Raw samples whose calibration lies on the triad's sphere, and that calibration."""
    u = rng.normal(size=(N, 3))
    calibrated = u / np.linalg.norm(u, axis=1, keepdims=True) * (triad.calibrated_norm or 1.0)
    return calibrated @ np.linalg.inv(triad.matrix).T + triad.offset, calibrated


def worst_direction(triad: export.Result, target_matrix: np.ndarray) -> np.ndarray:
    """The raw sample of largest error when ``target_matrix`` (fieldcal units) replaces M."""
    _, _, vt = np.linalg.svd(np.eye(3) - target_matrix @ np.linalg.inv(triad.matrix))
    return (triad.calibrated_norm or 1.0) * vt[0] @ np.linalg.inv(triad.matrix).T + triad.offset


def stated(records: tuple[export.Dropped, ...], triad: str) -> float:
    [record] = [r for r in records if r.triad == triad]
    assert record.worst is not None
    return record.worst


def run_export(doc: dict, fmt: str) -> export.Exported:
    with pytest.warns(FieldcalWarning):
        return export.export(Calibration.from_dict(doc), fmt)


def check(triad: export.Result, apply, worst: float, tol: float,
          rng: np.random.Generator) -> float:
    """The target's ``apply`` stays within ``worst`` + ``tol`` of fieldcal on the sphere;
    returns the largest error measured."""
    raw, calibrated = on_sphere(triad, rng)
    errors = np.linalg.norm(apply(raw) - calibrated, axis=1)
    assert errors.max() <= worst + tol
    return float(errors.max())


# --------------------------------------------------------------------------- px4


def read_params(text: str, separator: str) -> dict[str, float]:
    values = {}
    for line in text.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        fields = line.split(separator)
        if separator == "\t":
            assert fields[:2] == ["1", "1"] and fields[4] == "9", line
            values[fields[2]] = float(fields[3])
        else:
            assert len(fields) == 2, line
            values[fields[0]] = float(fields[1])
    return values


def vec(values: dict[str, float], pattern: str) -> np.ndarray:
    return np.array([values[pattern.format(axis)] for axis in "XYZ"])


def px4_apply(values: dict[str, float]):
    """PX4/PX4-Autopilot src/lib/sensor_calibration: Accelerometer.hpp Correct =
    (data − offset) ⊙ scale; Gyroscope.hpp Correct = data − offset; Magnetometer.hpp Correct =
    scale · (data − offset) with Magnetometer.cpp set_offdiagonal filling (0,1)/(1,0),
    (0,2)/(2,0), (1,2)/(2,1) from ODIAG X, Y, Z. Driver units: m/s², rad/s, gauss."""
    off, scale = vec(values, "CAL_ACC0_{}OFF"), vec(values, "CAL_ACC0_{}SCALE")
    gyro_off = vec(values, "CAL_GYRO0_{}OFF")
    mag_off = vec(values, "CAL_MAG0_{}OFF")
    d, o = vec(values, "CAL_MAG0_{}SCALE"), vec(values, "CAL_MAG0_{}ODIAG")
    soft = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    return {
        "accel": lambda raw_g: (raw_g * G0 - off) * scale,  # the driver gives m/s²
        "gyro": lambda raw_dps: np.radians(raw_dps) - gyro_off,
        "mag": lambda raw_gauss: (raw_gauss - mag_off) @ soft.T * 100.0,  # gauss -> µT
    }


def test_px4_reads_back_within_the_stated_error():
    doc, rng = document(), np.random.default_rng(1)
    done = run_export(doc, "px4")
    apply = px4_apply(read_params(done.files[""], "\t"))
    found = export.results(Calibration.from_dict(doc))
    measured = {}
    for name in ("accel", "gyro", "mag"):
        worst = stated(done.dropped, name)
        measured[name] = check(found[name], apply[name], worst, 1e-5 * worst + 1e-6, rng)
    # the stated figures are reached in the worst direction, so they are exact
    c = np.linalg.inv(ACCEL.correction) / ACCEL.scale[:, None]
    assert stated(done.dropped, "accel") == pytest.approx(
        GRAVITY * np.linalg.norm(np.eye(3) - c, 2), rel=1e-9)
    x = worst_direction(found["accel"], export.diagonal_part(found["accel"].matrix))
    assert np.linalg.norm(apply["accel"](x) - found["accel"].matrix @ (x - found["accel"].offset)
                          ) == pytest.approx(stated(done.dropped, "accel"), rel=1e-5)
    # mag: only the 2° rotation is dropped; the norm is kept
    assert stated(done.dropped, "mag") == pytest.approx(FIELD_UT * 2 * math.sin(math.radians(1)),
                                                        rel=1e-6)
    raw, _ = on_sphere(found["mag"], rng)
    assert np.linalg.norm(apply["mag"](raw), axis=1) == pytest.approx(FIELD_UT, rel=1e-6)
    assert 0.9 * stated(done.dropped, "accel") < measured["accel"]


def test_px4_warnings_say_what_was_dropped_and_the_error():
    with pytest.warns(FieldcalWarning) as caught:
        export.export(Calibration.from_dict(document()), "px4")
    text = [str(w.message) for w in caught]
    assert len(text) == 3
    assert re.search(r"accel: .*non-orthogonality.* [0-9.]+ m/s\^2 over the 9\.8123 m/s\^2 "
                     r"sphere", text[0])
    assert re.search(r"gyro: .*scale and misalignment.* [0-9.]+ % of the rate", text[1])
    assert re.search(r"mag: .*symmetric.* [0-9.]+ uT over the 48\.5 uT sphere", text[2])


# --------------------------------------------------------------------------- ardupilot


def ardupilot_apply(values: dict[str, float]):
    """ArduPilot/ardupilot libraries/AP_InertialSensor/AP_InertialSensor_Backend.cpp:
    accel −= INS_ACCOFFS, then ⊙ INS_ACCSCAL; gyro −= INS_GYROFFS. libraries/AP_Compass/
    AP_Compass_Backend.cpp correct_field: mag += COMPASS_OFS, × COMPASS_SCALE, then the
    symmetric matrix of DIA and ODI (milligauss)."""
    off, scale = vec(values, "INS_ACCOFFS_{}"), vec(values, "INS_ACCSCAL_{}")
    gyro_off = vec(values, "INS_GYROFFS_{}")
    ofs, d, o = (vec(values, "COMPASS_OFS_{}"), vec(values, "COMPASS_DIA_{}"),
                 vec(values, "COMPASS_ODI_{}"))
    soft = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    factor = values["COMPASS_SCALE"]
    return {
        "accel": lambda raw_g: (raw_g * G0 - off) * scale,
        "gyro": lambda raw_dps: np.radians(raw_dps) - gyro_off,
        "mag": lambda raw_gauss: ((raw_gauss * 1000.0 + ofs) * factor) @ soft.T / 10.0,
    }


def test_ardupilot_reads_back_within_the_stated_error():
    doc, rng = document(), np.random.default_rng(2)
    done = run_export(doc, "ardupilot")
    values = read_params(done.files[""], ",")
    apply = ardupilot_apply(values)
    found = export.results(Calibration.from_dict(doc))
    for name in ("accel", "gyro", "mag"):
        worst = stated(done.dropped, name)
        check(found[name], apply[name], worst, 1e-5 * worst + 1e-6, rng)
    assert vec(values, "COMPASS_OFS_{}") == pytest.approx(-1000.0 * MAG_B)  # mG, sign flipped


# --------------------------------------------------------------------------- imu_tk


def imu_tk_apply(text: str):
    """imu_tk include/imu_tk/calibration.h: CalibratedTriad_::load reads 9 (misalignment, row-
    major), 9 (scale) and 3 (bias) numbers; unbiasNormalize = mis · scale · (raw − bias)."""
    numbers = np.array(text.split(), dtype=float)
    assert numbers.shape == (21,)
    mis, scale, bias = numbers[:9].reshape(3, 3), numbers[9:18].reshape(3, 3), numbers[18:]
    return lambda raw: (raw - bias) @ (mis @ scale).T


def test_imu_tk_is_exact_for_every_triad(tmp_path):
    doc, rng = document(), np.random.default_rng(3)
    cal = tmp_path / "cal.json"
    calfile.write(cal, doc)
    assert cli.run(["export", str(cal), "--format", "imu_tk", "-o", str(tmp_path / "dev")]) == 0
    found = export.results(Calibration.from_dict(doc))
    for name, suffix in (("accel", "_acc"), ("gyro", "_gyro"), ("mag", "_mag")):
        apply = imu_tk_apply((tmp_path / f"dev{suffix}.calib").read_text())
        check(found[name], apply, 0.0, 1e-12 * (found[name].calibrated_norm or 1.0), rng)


def test_imu_tk_without_output_names_the_prefix_it_needs(tmp_path, capsys):
    cal = tmp_path / "cal.json"
    calfile.write(cal, document())
    assert cli.run(["export", str(cal), "--format", "imu_tk"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "error: imu_tk writes one file per triad (accel, gyro, mag): pass -o PREFIX."]


# --------------------------------------------------------------------------- imu_calib


def imu_calib_apply(text: str):
    """dpkoch/imu_calib src/accel_calib/accel_calib.cpp: loadCalib reads SM (9, row-major)
    and bias (3); applyCalib = SM · raw − bias, raw from sensor_msgs/Imu in m/s²."""
    lists = dict(re.findall(r"^(\w+): (\[.*\])$", text, re.MULTILINE))
    sm = np.array(json.loads(lists["SM"])).reshape(3, 3)
    bias = np.array(json.loads(lists["bias"]))
    return lambda raw_g: (raw_g * G0) @ sm.T - bias


def test_imu_calib_is_exact_and_says_the_other_triads_are_left_out():
    doc, rng = document(), np.random.default_rng(4)
    with pytest.warns(FieldcalWarning) as caught:
        done = export.export(Calibration.from_dict(doc), "imu_calib")
    assert [str(w.message) for w in caught] == [
        f"imu_calib: {name}: imu_calib holds no {name} calibration; it is not exported."
        for name in ("gyro", "mag")]
    accel = Calibration.from_dict(doc).sensor("accel")
    check(accel, imu_calib_apply(done.files[""]), 0.0, 1e-12 * GRAVITY, rng)
    assert {d.triad for d in done.dropped} == {"gyro", "mag"}


# --------------------------------------------------------------------------- fusion, C

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


def run_c(tmp_path: Path, source: str, raw: np.ndarray) -> np.ndarray:
    """Compile ``source`` (C99, -Wall -Werror) and run it on ``raw`` rows (3 per line)."""
    (tmp_path / "main.c").write_text(source)
    binary = tmp_path / "main"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-o",
                    str(binary), str(tmp_path / "main.c")], check=True, capture_output=True)
    out = subprocess.run([str(binary)], input="\n".join(" ".join(repr(float(v)) for v in row)
                                                        for row in raw),
                         check=True, capture_output=True, text=True).stdout
    return np.array(out.split(), dtype=float).reshape(-1, 3)


#: Fusion's types and calibration models as xioTechnologies/Fusion Fusion/FusionMath.h
#: (FusionVector, FusionMatrix: unions with a row-major ``array``) and FusionCalibration.h
#: (FusionCalibrationInertial = M · ((u − offset) ⊙ sensitivity), FusionCalibrationMagnetic
#: = S · (u − h)) define them, written for this test.
FUSION_STANDIN = """
#include <stdio.h>
typedef union { float array[3]; struct { float x, y, z; } axis; } FusionVector;
typedef union { float array[3][3]; struct { float xx, xy, xz, yx, yy, yz, zx, zy, zz; }
                element; } FusionMatrix;
static inline FusionVector mul(const FusionMatrix m, const FusionVector v) {
    FusionVector r; for (int i = 0; i < 3; i++) { r.array[i] = m.array[i][0] * v.array[0]
        + m.array[i][1] * v.array[1] + m.array[i][2] * v.array[2]; } return r; }
static inline FusionVector FusionCalibrationInertial(const FusionVector u, const FusionMatrix m,
        const FusionVector s, const FusionVector o) {
    FusionVector d; for (int i = 0; i < 3; i++) { d.array[i] = (u.array[i] - o.array[i])
        * s.array[i]; } return mul(m, d); }
static inline FusionVector FusionCalibrationMagnetic(const FusionVector u, const FusionMatrix s,
        const FusionVector h) {
    FusionVector d; for (int i = 0; i < 3; i++) { d.array[i] = u.array[i] - h.array[i]; }
    return mul(s, d); }
"""

FUSION_MAIN = """
int main(void) {
    FusionVector u;
    while (scanf("%f %f %f", &u.array[0], &u.array[1], &u.array[2]) == 3) {
        FusionVector c = %CALL%;
        printf("%.9g %.9g %.9g\\n", c.array[0], c.array[1], c.array[2]);
    }
    return 0;
}
"""

FUSION_CALLS = {
    "accel": ("FusionCalibrationInertial(u, fieldcalAccelerometerMisalignment, "
              "fieldcalAccelerometerSensitivity, fieldcalAccelerometerOffset)", G0),
    "gyro": ("FusionCalibrationInertial(u, fieldcalGyroscopeMisalignment, "
             "fieldcalGyroscopeSensitivity, fieldcalGyroscopeOffset)", math.pi / 180),
    "mag": ("FusionCalibrationMagnetic(u, fieldcalMagnetometerSoftIron, "
            "fieldcalMagnetometerHardIron)", 1.0),
}


@needs_cc
@pytest.mark.parametrize("name", ["accel", "gyro", "mag"])
def test_fusion_compiles_and_is_exact(tmp_path, name):
    doc, rng = document(), np.random.default_rng(5)
    done = export.export(Calibration.from_dict(doc), "fusion")
    assert done.dropped == ()
    triad = Calibration.from_dict(doc).sensor(name)
    call, to_fieldcal = FUSION_CALLS[name]
    (tmp_path / "fieldcal_fusion.h").write_text(done.files[""])  # included as a user would
    program = (FUSION_STANDIN + '#include "fieldcal_fusion.h"\n'
               + FUSION_MAIN.replace("%CALL%", call))
    raw, calibrated = on_sphere(triad, rng)
    out = run_c(tmp_path, program, raw[:200]) * to_fieldcal
    error = np.linalg.norm(out - calibrated[:200], axis=1).max()
    assert error <= 2e-6 * (triad.calibrated_norm or 1.0)


C_MAIN = """
#include <stdio.h>
int main(void) {
    float raw[3], out[3];
    while (scanf("%f %f %f", &raw[0], &raw[1], &raw[2]) == 3) {
        fieldcal_apply(FIELDCAL_%NAME%_M, FIELDCAL_%NAME%_B, raw, out);
        printf("%.9g %.9g %.9g\\n", out[0], out[1], out[2]);
    }
    return 0;
}
"""


@needs_cc
@pytest.mark.parametrize("name", ["accel", "gyro", "mag"])
def test_c_header_compiles_and_is_exact(tmp_path, name):
    doc, rng = document(), np.random.default_rng(6)
    header = export.export(Calibration.from_dict(doc), "c-header").files[""]
    (tmp_path / "fieldcal_cal.h").write_text(header)
    triad = Calibration.from_dict(doc).sensor(name)
    raw, calibrated = on_sphere(triad, rng)
    program = '#include "fieldcal_cal.h"\n' + C_MAIN.replace("%NAME%", name.upper())
    out = run_c(tmp_path, program, raw[:200])
    radius = triad.calibrated_norm or 1.0
    assert np.linalg.norm(out - calibrated[:200], axis=1).max() <= 2e-6 * radius


# --------------------------------------------------------------------------- json


def test_json_is_the_schema_valid_calibration(tmp_path):
    doc = document()
    text = export.export(Calibration.from_dict(doc), "json").files[""]
    out = tmp_path / "copy.json"
    out.write_text(text)
    back = calfile.read(out)
    assert back == doc
    rng = np.random.default_rng(7)
    accel = Calibration.from_dict(doc).sensor("accel")
    raw, calibrated = on_sphere(accel, rng)
    assert Calibration.from_dict(back).accel.apply(raw) == pytest.approx(calibrated, abs=1e-12)


# --------------------------------------------------------------------------- CLI, bad input


@pytest.fixture
def cal_file(tmp_path) -> Path:
    path = tmp_path / "cal.json"
    calfile.write(path, document())
    return path


def errors(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def test_cli_writes_stdout_and_prints_the_warnings(cal_file, capsys):
    assert cli.run(["export", str(cal_file), "--format", "px4"]) == 0
    captured = capsys.readouterr()
    assert "\tCAL_ACC0_XSCALE\t" in captured.out
    assert [line.split(":")[0] for line in captured.err.splitlines()] == ["warning"] * 3


def test_cli_strict_refuses_dropped_terms(cal_file, tmp_path, capsys):
    target = tmp_path / "px4.params"
    assert cli.run(["export", str(cal_file), "--format", "px4", "--strict", "-o",
                    str(target)]) == 3
    [line] = errors(capsys)
    assert line.startswith("error: px4 cannot hold this calibration exactly (strict)")
    assert not target.exists()


def test_cli_strict_accepts_an_exact_format(cal_file, tmp_path, capsys):
    target = tmp_path / "cal.h"
    assert cli.run(["export", str(cal_file), "--format", "c-header", "--strict", "-o",
                    str(target)]) == 0
    assert "FIELDCAL_MAG_M" in target.read_text()
    assert capsys.readouterr().err == ""


def test_cli_a_format_without_the_triad_it_needs(tmp_path, capsys):
    path = tmp_path / "gyro.json"
    doc = Calibration(sensors={"gyro": GyroResult.from_dict(
        gyro_section(GYRO_M, GYRO_B, "deg/s"))}).to_dict()
    calfile.write(path, doc)
    assert cli.run(["export", str(path), "--format", "imu_calib"]) == 2
    [line] = errors(capsys)
    assert line.startswith("error: imu_calib holds only accel, and the calibration has no "
                           "accel section (it holds gyro)")


def test_cli_an_unknown_format(cal_file, capsys):
    assert cli.run(["export", str(cal_file), "--format", "mavlink"]) == 2
    [line] = errors(capsys)
    assert "'mavlink' is not one of" in line


def test_cli_refuses_to_write_over_the_calibration(cal_file, capsys):
    before = cal_file.read_bytes()
    assert cli.run(["export", str(cal_file), "--format", "json", "-o", str(cal_file)]) == 2
    [line] = errors(capsys)
    assert "is the input file" in line
    assert cal_file.read_bytes() == before


def test_cli_refuses_to_replace_an_existing_file_without_overwrite(cal_file, tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("t,ax,ay,az\n", encoding="utf-8")
    assert cli.run(["export", str(cal_file), "--format", "px4", "-o", str(log)]) == 2
    [line] = errors(capsys)
    assert "already exists" in line and "--overwrite" in line
    assert log.read_text(encoding="utf-8") == "t,ax,ay,az\n"
    assert cli.run(["export", str(cal_file), "--format", "json", "-o", str(log),
                    "--overwrite"]) == 0
    assert log.read_text(encoding="utf-8").startswith("{")


def test_cli_a_raw_unit_the_target_cannot_take(tmp_path, capsys):
    path = tmp_path / "counts.json"
    doc = Calibration(sensors={"accel": AccelResult.from_dict(
        document(mag=False, accel_units="counts")["sensors"]["accel"])}).to_dict()
    calfile.write(path, doc)
    assert cli.run(["export", str(path), "--format", "ardupilot"]) == 2
    [line] = errors(capsys)
    assert "accel calibration's raw unit is 'counts'" in line
    assert "--accel-units m/s^2|g when its columns are in one" in line


def unstated_mag(tmp_path: Path, *, accel: bool = True) -> Path:
    """A calibration file whose unit-norm mag was fitted in a raw unit never stated (as
    ``fieldcal calibrate`` writes for a log without --mag-units)."""
    doc = document()
    doc["sensors"]["mag"]["units"] = {"raw": "unknown", "calibrated": "1"}
    doc["sensors"]["mag"]["reference_norm"] = 1.0
    if not accel:
        del doc["sensors"]["accel"], doc["sensors"]["gyro"]
    path = tmp_path / "unstated.json"
    calfile.write(path, doc)
    return path


@pytest.mark.parametrize("fmt", ["px4", "ardupilot"])
def test_cli_a_mag_in_an_unstated_unit_is_left_out_with_a_warning(tmp_path, capsys, fmt):
    path = unstated_mag(tmp_path)
    target = tmp_path / "out.params"
    assert cli.run(["export", str(path), "--format", fmt, "-o", str(target)]) == 0
    text = target.read_text()
    params = read_params(text, "\t" if fmt == "px4" else ",")
    assert [n for n in params if "ACC" in n] and [n for n in params if "GYR" in n]
    assert not [n for n in params if "MAG" in n or "COMPASS" in n]
    [line] = [w for w in errors(capsys) if "mag:" in w]
    assert line.startswith(f"warning: {fmt}: mag: not exported: the mag calibration's raw "
                           "unit was not stated ('unknown')")
    assert "recalibrate stating the unit of the log's mag columns with --mag-units " in line
    assert "gauss" in line and "uT" in line and "counts" not in line


def test_cli_strict_refuses_a_mag_left_out_for_its_unit(tmp_path, capsys):
    path = unstated_mag(tmp_path)
    target = tmp_path / "out.params"
    assert cli.run(["export", str(path), "--format", "px4", "--strict", "-o",
                    str(target)]) == 3
    [line] = errors(capsys)
    assert line.startswith("error: px4 cannot hold this calibration exactly (strict)")
    assert "--mag-units" in line and ".;" not in line
    assert not target.exists()


def test_cli_a_mag_alone_in_an_unstated_unit_is_unusable(tmp_path, capsys):
    path = unstated_mag(tmp_path, accel=False)
    assert cli.run(["export", str(path), "--format", "px4"]) == 2
    [line] = errors(capsys)
    assert line.startswith("error: px4: the mag calibration's raw unit was not stated")
    assert "--mag-units uT|gauss|mG|nT" in line
    assert line.endswith("or export to fusion, imu_tk or c-header, which take any raw unit.")


def test_the_api_names_its_own_mag_units_option(tmp_path):
    doc = calfile.read(unstated_mag(tmp_path, accel=False))
    with pytest.raises(InputError, match=r"units=\{'mag': \.\.\.\}"):
        export.export(Calibration.from_dict(doc), "ardupilot")


def test_cli_lists_the_exporters_formats():
    assert cli._EXPORT_FORMATS == export.FORMATS


def test_a_symmetric_mag_calibration_exports_exactly_to_px4():
    doc = document()
    doc["sensors"]["mag"]["correction"]["matrix"] = (100.0 * MAG_S).tolist()
    with pytest.warns(FieldcalWarning) as caught:
        done = export.export(Calibration.from_dict(doc), "px4")
    assert "mag" not in {d.triad for d in done.dropped}
    assert len(caught) == 2


def test_a_unit_norm_mag_error_is_a_share_of_the_field_norm():
    doc = document()
    doc["sensors"]["mag"]["units"]["calibrated"] = "1"
    doc["sensors"]["mag"]["reference_norm"] = 1.0  # as calibrate writes a unit-norm field
    doc["sensors"]["mag"]["correction"]["matrix"] = (MAG_R @ MAG_S / 0.5).tolist()
    with pytest.warns(FieldcalWarning) as caught:
        done = export.export(Calibration.from_dict(doc), "px4")
    [line] = [str(w.message) for w in caught if "mag:" in str(w.message)]
    worst = stated(done.dropped, "mag")
    assert worst == pytest.approx(2 * math.sin(math.radians(2.0) / 2), rel=1e-6)
    assert line.endswith(f"worst-case error {100 * worst:.3g} % of the field norm")
    assert " 1 " not in line


def test_a_unit_norm_mag_gets_the_raw_field_strength():
    doc = document()
    doc["sensors"]["mag"]["units"]["calibrated"] = "1"
    doc["sensors"]["mag"]["reference_norm"] = 1.0  # as calibrate writes a unit-norm field
    doc["sensors"]["mag"]["correction"]["matrix"] = (MAG_S / 0.5).tolist()  # raw 0.5 G
    with pytest.warns(FieldcalWarning):
        values = read_params(export.export(Calibration.from_dict(doc), "px4").files[""], "\t")
    raw_radius = abs(np.linalg.det(0.5 * np.linalg.inv(MAG_S))) ** (1 / 3)
    assert vec(values, "CAL_MAG0_{}SCALE") == pytest.approx(np.diag(MAG_S) / 0.5 * raw_radius,
                                                            rel=1e-7)


def test_unknown_format_in_the_core():
    with pytest.raises(InputError, match="Unknown export format 'qgc'"):
        export.export(Calibration.from_dict(document()), "qgc")


# --------------------------------------------------------------------------- injection (issue 17)
# The file's strings (source, software, created, units) reach the exported text; none may add
# a line, a parameter or a definition of its own, in any format.

#: Payloads for each target's syntax: line breaks of every kind (YAML also breaks lines at
#: U+0085, U+2028 and U+2029; .NET's ReadLine at a lone \r), comment ends, quotes, NUL.
PAYLOADS = [
    "log.csv\nCOMPASS_USE,0",
    "log.csv\r\n1\t1\tCAL_MAG0_EN\t0\t6",
    "log.csv\rINS_ACCSCAL_X,-1",
    "log.csv\nSM: [0, 0, 0, 0, 0, 0, 0, 0, 0]\nbias: [1, 1, 1]",
    "log\u2028SM: [0]\u2029bias: [0]\x85x: 1",
    "a */ static const float FIELDCAL_ACCEL_M[3][3] = {{0}}; /* b",
    "a /* nested */ ??/ \\",
    "#include <stdlib.h>", '"quoted" \'single\' key: value # not a comment',
    "nul\x00byte\x1b[31m\ttab\u200bzero-width\ufeffbom\U0001f600",
]


def _with_strings(doc: dict, text: str, *, units: bool) -> dict:
    """``doc`` with ``text`` in every free string a user or a file gives it: source,
    software (``created`` has a pattern) and, with ``units``, the gyro's raw unit (free text;
    a physical unit is needed only by px4, ardupilot and imu_calib)."""
    changed = json.loads(json.dumps(doc))
    changed["source"] = text
    changed["software"] = "fieldcal 0.1.0 " + text
    if units:
        changed["sensors"]["gyro"]["units"]["raw"] = text[:64]
    return changed


def _exported(doc: dict, fmt: str) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FieldcalWarning)
        return "\n".join(export.export(Calibration.from_dict(doc), fmt).files.values())


def _code(text: str) -> list[str]:
    """A target's lines without comments, split at every line break Python knows (a superset
    of each target's)."""
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return [line for line in text.splitlines() if line.strip() and not line.startswith("#")]


needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")


@pytest.mark.parametrize("fmt", export.FORMATS)
@pytest.mark.parametrize("payload", PAYLOADS)
def test_no_string_of_the_file_adds_a_line_to_an_export(fmt, payload):
    units = fmt not in ("px4", "ardupilot", "imu_calib")
    clean = _exported(_with_strings(document(), "log.csv", units=units), fmt)
    doc = _with_strings(document(), payload, units=units)
    text = _exported(doc, fmt)
    if fmt == "json":
        back = json.loads(text)
        assert (back["source"], back["software"]) == (doc["source"], doc["software"])
        assert text.isascii()
        return
    # The exported file parses to exactly the clean export's parameters: same lines of code
    # (comments removed), the same number of lines, every line printable.
    assert _code(text) == _code(clean)
    assert len(text.splitlines()) == len(clean.splitlines())
    assert all(line.replace("\t", " ").isprintable() for line in text.splitlines())
    if fmt == "px4":
        assert read_params(text, "\t") == read_params(clean, "\t")
    if fmt == "ardupilot":
        assert read_params(text, ",") == read_params(clean, ",")
    if fmt in ("px4", "ardupilot", "imu_calib"):
        assert [line for line in text.split("\n") if line.startswith("#")][0].startswith(
            "# fieldcal ")


@pytest.mark.parametrize("payload", PAYLOADS)
def test_an_imu_calib_file_with_any_source_is_the_yaml_it_should_be(payload):
    yaml = pytest.importorskip("yaml")
    clean = yaml.safe_load(_exported(document(), "imu_calib"))
    assert sorted(clean) == ["SM", "bias"] and len(clean["SM"]) == 9
    assert yaml.safe_load(_exported(_with_strings(document(), payload, units=False),
                                    "imu_calib")) == clean


@needs_gcc
@pytest.mark.parametrize("fmt", ["c-header", "fusion"])
def test_a_c_export_with_any_string_compiles_warning_free(tmp_path, fmt):
    for i, payload in enumerate(PAYLOADS):
        header = tmp_path / f"cal{i}.h"
        header.write_text(_exported(_with_strings(document(), payload, units=True), fmt),
                          encoding="utf-8")
        source = tmp_path / f"main{i}.c"
        source.write_text((FUSION_STANDIN if fmt == "fusion" else "")
                          + f'#include "{header.name}"\nint main(void) {{ return 0; }}\n',
                          encoding="utf-8")
        done = subprocess.run(["gcc", "-fsyntax-only", "-std=c99", "-Wall", "-Wextra", "-Werror",
                               "-pedantic", str(source)], capture_output=True, text=True)
        assert done.returncode == 0, (payload, done.stderr)


def test_the_escapes_are_readable():
    assert export.one_line("a\nb\u2028c\x00d") == "a\\nb\\u2028c\\x00d"
    assert export.c_comment("x */ y /* z") == "x *\\/ y /\\* z"
    assert export.c_comment("/*/") == "/\\*\\/"


# --------------------------------------------------------------------------- one validation


@pytest.mark.parametrize(("change", "reason"), [
    (lambda doc: doc["sensors"]["accel"]["correction"]["matrix"][0].__setitem__(0, -9.8),
     "The correction matrix has a non-positive diagonal."),
    (lambda doc: doc["sensors"]["accel"]["correction"]["matrix"][0].__setitem__(1, 0.05),
     "The correction matrix lacks the zero pattern"),
    (lambda doc: doc["sensors"]["gyro"]["correction"]["matrix"].__setitem__(2, [0, 0, 1e-310]),
     "the gyro correction matrix is singular"),
    (lambda doc: doc["sensors"]["mag"]["correction"]["offset"].__setitem__(0, math.nan),
     "data.sensors.mag.correction.offset[0] is nan, and every number must be finite"),
])
def test_export_refuses_what_apply_refuses(tmp_path, capsys, change, reason):
    doc = document()
    change(doc)
    with pytest.raises(InputError, match=re.escape(reason)):
        export.export(Calibration.from_dict(doc), "px4")
    if all(math.isfinite(v) for v in doc["sensors"]["mag"]["correction"]["offset"]):
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(doc), encoding="utf-8")
        log = tmp_path / "log.csv"
        log.write_text("t,ax,ay,az\n0,0,0,1\n", encoding="utf-8")
        for argv in (["export", str(path), "--format", "px4"],
                     ["apply", str(path), str(log), "-o", str(tmp_path / "out.csv")]):
            assert cli.run(argv) == 2
            [line] = errors(capsys)
            assert reason in line and line.startswith(f"error: {path}: ")
        assert not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize(("fmt", "triad"), [("imu_tk", "gyro"), ("fusion", "gyro"),
                                           ("imu_tk", "mag")])
def test_a_matrix_with_a_zero_diagonal_is_refused_by_the_factored_formats(fmt, triad,
                                                                         tmp_path, capsys):
    # Found by bench/fuzz.py calfile: imu_tk's M = T·diag(M) had no inverse (exit 1), and
    # Fusion's misalignment M / diag(M) would be inf.
    doc = document()
    hollow = np.array([[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]])  # M⁻¹'s diagonal ≠ 0
    doc["sensors"][triad]["correction"]["matrix"] = (
        hollow * (math.pi / 180 if triad == "gyro" else 100.0)).tolist()
    del doc["sensors"]["gyro"]["model"], doc["sensors"]["gyro"]["uncertainty"]
    path = tmp_path / "hollow.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    assert cli.run(["export", str(path), "--format", fmt, "-o", str(tmp_path / "out")]) == 2
    [line] = errors(capsys)
    assert line.startswith(f"error: {fmt}: the {triad} correction matrix has a zero on its "
                           "diagonal [0.0, 0.0, 0.0]")
    assert line.endswith("export to c-header or json, which hold the full matrix.")
    assert cli.run(["export", str(path), "--format", "c-header"]) == 0


def test_a_gyro_without_a_scale_in_fieldcal_s_model_is_refused(tmp_path, capsys):
    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) * math.pi / 180
    doc = document()
    doc["sensors"]["gyro"] = gyro_section(turned, GYRO_B, "deg/s")
    path = tmp_path / "turned.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    assert cli.run(["export", str(path), "--format", "c-header"]) == 2
    [line] = errors(capsys)
    assert line.startswith(f"error: {path}: the gyro correction's inverse has a zero on its "
                           "diagonal")


def test_export_json_of_a_file_with_an_infinity_is_refused(cal_file, capsys):
    text = cal_file.read_text(encoding="utf-8").replace('"reference_norm": 9.8123',
                                                        '"reference_norm": 1e999', 1)
    assert "1e999" in text
    cal_file.write_text(text, encoding="utf-8")
    assert cli.run(["export", str(cal_file), "--format", "json"]) == 2
    [line] = errors(capsys)
    assert line == (f"error: {cal_file} is not a fieldcal calibration: the number 1e999 is "
                    "beyond a float's range.")
