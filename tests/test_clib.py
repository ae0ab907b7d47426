"""The C library (c/) against the Python implementation.

It is built with CMake into a temporary folder, its cmocka unit tests run by ctest, and its
example fit_csv and its apply functions are checked against fieldcal on recordings made by the
simulator, one per class of raw data. scripts/test installs cmake, a C compiler and cmocka
(libcmocka-dev); without cmake or a compiler the module is skipped and says why.

Tolerances (float32 interfaces, double inside):

- poses: the same poses, the same sample counts, the same first and last sample (times to
  float32 rounding, 1e-6 relative), means to 1e-6 relative of the largest (float32 storage);
- refined: within 0.01σ of Python's maximum-likelihood result (0.06σ for offset-binary counts:
  float32 pose means), its 1σ within 1 %;
- closed form: parameters within 1e-5 relative of ``normfit.closed_form`` on the same means (the
  issue's target; float32 output alone is 6e-8, the fit's conditioning adds a factor 10-100); the
  bias within 1e-5 of the sphere's radius in raw units (b itself may be ~0);
- apply: M (raw − b) in float32, within 6 float32 roundings of Σ|M||raw − b| per component
  (one subtraction, three products, two sums).
"""

from __future__ import annotations

import functools
import io
import json
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from fieldcal import cli, coverage, ellipsoid, export, mag, normfit, pipeline, read, simulate
from fieldcal.calibration import Calibration, calfile
from fieldcal.simulate import SimConfig

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "c"
CMAKE = shutil.which("cmake")
CC = shutil.which("cc") or shutil.which("gcc")
G0 = 9.80665
F32_EPS = 2.0**-24

pytestmark = pytest.mark.skipif(
    CMAKE is None or CC is None,
    reason="needs cmake and a C compiler (scripts/test installs them with apt-get: cmake gcc "
           "libcmocka-dev)")


#: The library is built once, with AddressSanitizer and UndefinedBehaviorSanitizer (any
#: finding aborts the program with another exit status), so every test below also checks that
#: no input drives it to undefined behaviour; programs linked with it take the same flags.
SANITIZE = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all"]


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The library, its tests, fit_csv and the firmware example, optimised and sanitized."""
    out = tmp_path_factory.mktemp("clib")
    assert CMAKE is not None
    for command in ([CMAKE, "-S", str(C_DIR), "-B", str(out), "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
                     "-DFC_SANITIZE=ON"], [CMAKE, "--build", str(out), "-j2"]):
        done = subprocess.run(command, capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr
    return out


def test_the_unit_tests_pass(build: Path) -> None:
    done = subprocess.run(["ctest", "--output-on-failure"], cwd=build, capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "100% tests passed" in done.stdout


def test_hostile_streams_are_clean_under_the_sanitizers(build: Path) -> None:
    """fit_csv on extreme values, a simulated log with damaged rows and a constant stream:
    exit 0, 2 or 3 and no sanitizer report (one would abort with another status)."""
    rng = np.random.default_rng(11)
    extreme = [1e38, -1e38, 3.4e38, 1e-45, 0.0, -0.0, 5e-324, 1e39]
    rows = [",".join(["t,ax,ay,az,gx,gy,gz"])] + [
        ",".join(repr(v) for v in [i * 0.01, *rng.choice(extreme, 3), *rng.normal(size=3)])
        for i in range(3000)]
    lines = csv_text(CLASSES["offset-binary counts"]).splitlines()
    for i in rng.choice(len(lines) - 1, 50, replace=False) + 1:
        lines[i] = lines[i][: rng.integers(len(lines[i]))]
    streams = ["\n".join(rows), "\n".join(lines), "t,ax,ay,az\n" + "0,1,2,3\n" * 5000]
    environment = {"ASAN_OPTIONS": "abort_on_error=0:exitcode=99",
                   "UBSAN_OPTIONS": "halt_on_error=1:exitcode=98"}
    for text in streams:
        for args in ([], ["--points"]):
            done = subprocess.run([str(build / "fit_csv"), *args], input=text,
                                  capture_output=True, text=True, env=environment)
            assert done.returncode in (0, 2, 3), done.stderr[-2000:]


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm (binutils)")
def test_the_library_needs_only_sqrt_class_libm(build: Path) -> None:
    done = subprocess.run(["nm", str(build / "libfieldcal.a")], capture_output=True,
                          text=True, check=True)
    symbols = [line.split() for line in done.stdout.splitlines() if len(line.split()) >= 2]
    defined = {s[-1] for s in symbols if s[-2] != "U"}
    undefined = {s[-1] for s in symbols if s[-2] == "U" and not s[-1].startswith(
        ("__asan", "__ubsan", "__sanitizer"))} - defined
    assert undefined <= {"sqrt", "fabs", "atan2", "floor", "ceil", "memset", "memcpy"}, undefined


def test_the_smallest_configuration_compiles_cleanly() -> None:
    """Every feature of fieldcal/fc_config.h off, one batch size: the library's sources and
    the firmware example that follows the macros, with the build's warnings as errors (a
    syntax-only pass: bench/clib.py links and measures this configuration)."""
    assert CC is not None
    sources = sorted(str(path) for path in (C_DIR / "src").glob("fc_*.c"))
    done = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow",
                           "-Wconversion", "-Wno-sign-conversion", "-fsyntax-only",
                           "-DFC_WITH_NOISY_HOLDS=0", "-DFC_WITH_COVERAGE=0",
                           "-DFC_WITH_REFINE=0", "-DFC_WITH_MAG=0", "-DFC_BATCHES=1",
                           f"-I{C_DIR / 'include'}", f"-I{C_DIR / 'src'}",
                           *[s for s in sources if not s.endswith(("fc_coverage.c",
                                                                   "fc_refine.c", "fc_mag.c"))],
                           str(C_DIR / "examples" / "firmware.c")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_exporter_writes_the_library_struct() -> None:
    header = (C_DIR / "include" / "fieldcal" / "fc_cal.h").read_text(encoding="utf-8")
    block = re.search(r"/\* fieldcal:fc_triad_cal_f32 begin \*/.*?"
                      r"/\* fieldcal:fc_triad_cal_f32 end \*/", header, re.S)
    assert block is not None and block.group(0) == export.FC_TRIAD_CAL_F32


# --------------------------------------------------------------------------- fit_csv

#: One recording per class of raw data.
CLASSES = {
    "m/s^2, faces and corners": SimConfig(),
    "offset-binary counts": SimConfig(accel_units="counts", accel_quantum=1.0,
                                      accel_range=32767.0, accel_offset=32768.0),
    "g, 20 random poses": SimConfig(accel_units="g", poses="random", n_poses=20),
    "bursty stamps": SimConfig(bursty=8),
    "uneven noise": SimConfig(poses="random", n_poses=20, noisy_poses=3),
}


@functools.cache
def csv_text(config: SimConfig, seed: int = 3) -> str:
    """The simulated recording as CSV, made once per (class, seed) for the whole module."""
    buffer = io.StringIO()
    simulate.write_csv(simulate.simulate(config, np.random.default_rng(seed)), buffer)
    return buffer.getvalue()


def python_poses(path: Path) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pipeline.detect(pipeline.reduce(read(path))).poses


def run_fit_csv(build: Path, text: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(build / "fit_csv"), *args], input=text, capture_output=True,
                          text=True)


def assert_closed_form_equal(section: dict, means: np.ndarray) -> None:
    """fit_csv's accel section equals normfit.closed_form on ``means`` (module tolerances)."""
    want = normfit.closed_form(means, G0)
    model = section["model"]
    radius = float(np.max(want.scale)) * G0
    assert np.allclose(model["scale"], want.scale, rtol=1e-5, atol=0)
    assert np.allclose(model["bias"], want.bias, rtol=0, atol=1e-5 * (radius + np.abs(want.bias)))
    got = [model["nonorthogonality"][k] for k in ("alpha", "beta", "gamma")]
    assert np.allclose(got, [want.alpha, want.beta, want.gamma], rtol=0, atol=1e-5)
    matrix = np.array(section["correction"]["matrix"])
    assert np.allclose(matrix, want.correction, rtol=0, atol=1e-5 * np.abs(want.correction).max())


@pytest.mark.parametrize("name", list(CLASSES))
def test_fit_csv_finds_pythons_poses_and_fits_its_closed_form(build: Path, tmp_path: Path,
                                                              name: str) -> None:
    text = csv_text(CLASSES[name])
    log = tmp_path / "log.csv"
    log.write_text(text)
    poses = python_poses(log)
    done = run_fit_csv(build, text, "--closed-form", "--poses-csv", str(tmp_path / "poses.csv"))
    assert done.returncode == 0, done.stderr
    found = np.loadtxt(tmp_path / "poses.csv", delimiter=",", skiprows=1, ndmin=2)
    expected = poses
    assert len(found) == len(expected)
    # The noisier holds (static._noisier_holds), weighted by their own noise, are Python's.
    assert np.array_equal(found[:, 9], [pose.own_noise for pose in expected])
    assert np.array_equal(found[:, 2], [pose.n for pose in expected])
    times = np.array([[pose.t_start, pose.t_end] for pose in expected])
    assert np.allclose(found[:, :2], times, rtol=1e-6, atol=1e-6)
    means = np.array([pose.mean for pose in expected])
    assert np.abs(found[:, 3:6] - means).max() <= 1e-6 * np.abs(means).max()
    # Each pose's noise is Python's batch variance, with its degrees of freedom, to 1e-3
    # relative (measured ≤ 2e-4): the ring keeps block means in float about the stream's first
    # sample, rounded to ~1e-7 of up to 2 g, against batch means that scatter by σ/√(batch).
    assert np.array_equal(found[:, 10], [pose.batch_dof for pose in expected])
    batch = np.array([pose.batch_variance for pose in expected])
    assert np.allclose(found[:, 6:9], batch, rtol=1e-3, atol=0)
    section = json.loads(done.stdout)["sensors"]["accel"]
    assert section["quality"]["coverage"]["poses"] == len(expected)
    assert np.allclose(section["intervals"], times, rtol=1e-6, atol=1e-6)
    assert_closed_form_equal(section, means)



@pytest.mark.parametrize("rate", ["100", "99.99999999", "100.0000001"])
def test_an_exact_rate_gives_pythons_poses(build: Path, tmp_path: Path, rate: str) -> None:
    """A firmware gives the detector its nominal rate: 0.25 s of settling is then 2.5 blocks
    of 0.1 s exactly, which static.nearest_count takes up to 3 whatever the rate's last bits."""
    text = csv_text(CLASSES["m/s^2, faces and corners"])
    log = tmp_path / "log.csv"
    log.write_text(text)
    poses = python_poses(log)
    done = run_fit_csv(build, text, "--closed-form", "--rate", rate, "--poses-csv",
                       str(tmp_path / "poses.csv"))
    assert done.returncode == 0, done.stderr
    found = np.loadtxt(tmp_path / "poses.csv", delimiter=",", skiprows=1, ndmin=2)
    assert np.array_equal(found[:, 2], [pose.n for pose in poses])

#: Pose sets from good to unobservable (coverage.assess's three verdicts).
COVERAGE_SETS = {
    "faces and corners": SimConfig(),
    "12 edges": SimConfig(poses="edges"),
    "20 random": SimConfig(poses="random", n_poses=20),
    "12 random": SimConfig(poses="random", n_poses=12),
    "10 random": SimConfig(poses="random", n_poses=10),
    "cap of 60 degrees": SimConfig(poses="cap", n_poses=20),
    "six faces": SimConfig(poses="faces"),
}


@pytest.mark.parametrize("name", list(COVERAGE_SETS))
def test_coverage_gives_pythons_verdict_and_advice(build: Path, tmp_path: Path,
                                                   name: str) -> None:
    """cond(H) to 1e-5 relative (double inside, printed as float32), the same verdict and
    the same orientations advised in the same order."""
    text = csv_text(COVERAGE_SETS[name], seed=5)
    log = tmp_path / "log.csv"
    log.write_text(text)
    judged = coverage.assess(np.array([pose.mean for pose in python_poses(log)]))
    done = run_fit_csv(build, text)
    advice = [line.removeprefix("advice: ") for line in done.stderr.splitlines()
              if line.startswith("advice: ")]
    assert advice == judged.advice
    if judged.verdict is coverage.Verdict.INSUFFICIENT:
        assert done.returncode == 3 and "insufficiently" in done.stderr
        return
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)["sensors"]["accel"]["quality"]["coverage"]
    assert found["verdict"] == judged.verdict.value
    assert found["condition_number"] == pytest.approx(judged.condition_number, rel=1e-5)


def parameters(section: dict, key: str) -> np.ndarray:
    """[b, S, α, β, γ] of a calibration file's accel ``model`` or ``uncertainty``."""
    part = section[key]
    return np.concatenate([part["bias"], part["scale"],
                           [part["nonorthogonality"][k] for k in ("alpha", "beta", "gamma")]])


#: Distance allowed between fit_csv's refined result and Python's, in Python's 1σ. Both weigh
#: each pose by its batch variance and pool the ordinary poses' as Python does (measured
#: ≤ 0.004σ, noisier holds included: bench/results/clib.md). Offset-binary counts: the pose
#: means are float32 (fc_pose_f32), whose rounding at 32768 counts is up to 0.04 of a pose's
#: standard error, and that moves the result 0.042σ.
REFINED_SIGMA = {"offset-binary counts": 0.06}


@pytest.mark.parametrize("name", list(CLASSES))
def test_the_refined_fit_is_pythons(build: Path, tmp_path: Path, name: str) -> None:
    """fit_csv's maximum-likelihood result within 0.01σ of `fieldcal calibrate`'s (the issue
    asks 0.1σ; REFINED_SIGMA where float32 pose means cost more), and its 1σ within 1 % of
    Python's (measured 1.000)."""
    text = csv_text(CLASSES[name])
    log = tmp_path / "log.csv"
    log.write_text(text)
    cal = tmp_path / "cal.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli.run(["calibrate", str(log), "-o", str(cal), "--sensors", "accel"]) == 0
    want = calfile.read(cal)["sensors"]["accel"]
    done = run_fit_csv(build, text)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout)["sensors"]["accel"]
    sigma = parameters(want, "uncertainty")
    assert np.all(np.abs(parameters(got, "model") - parameters(want, "model"))
                  <= REFINED_SIGMA.get(name, 0.01) * sigma)
    assert np.allclose(parameters(got, "uncertainty"), sigma, rtol=0.01, atol=0)


def test_one_sample_per_orientation_streams_into_the_moments(build: Path) -> None:
    sim = simulate.simulate(SimConfig(point_set=True, n_points=200, accel_units="counts",
                                      accel_quantum=1.0, accel_offset=32768.0),
                            np.random.default_rng(4))
    buffer = io.StringIO()
    simulate.write_csv(sim, buffer)
    done = run_fit_csv(build, buffer.getvalue(), "--points")
    assert done.returncode == 0, done.stderr
    section = json.loads(done.stdout)["sensors"]["accel"]
    assert section["quality"]["coverage"]["poses"] == 200
    assert sim.accel_raw is not None
    assert_closed_form_equal(section, sim.accel_raw.astype(np.float32).astype(float))


def test_a_real_session_with_pythons_noise_reference(build: Path) -> None:
    """imucal's Ferraris session (real, 102.4 Hz, gyro in deg/s): given Python's still-noise
    reference and threshold, the C detector finds Python's first 12 poses exactly, its two
    noisier holds included, and differs on the last (below); with six faces only, both refuse
    the full model."""
    log = ROOT / "tests" / "data" / "imucal_ferraris" / "example_ferraris_session.csv"
    columns = {"ax": "acc_x", "ay": "acc_y", "az": "acc_z", "gx": "gyr_x", "gy": "gyr_y",
               "gz": "gyr_z"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        detection = pipeline.detect(pipeline.reduce(read(
            log, columns=columns, rate_hz=102.4, units={"gyro": "deg/s"})))
    raw = np.loadtxt(log, delimiter=",", skiprows=1)  # n_samples, gyr_x..z, acc_x..z
    rows = ["t,ax,ay,az,gx,gy,gz"] + [
        ",".join(repr(float(v)) for v in (i / 102.4, *row[4:7], *row[1:4]))
        for i, row in enumerate(raw)]
    done = run_fit_csv(build, "\n".join(rows), "--rate", "102.4", "--gyro-units", "deg/s",
                       "--noise-reference", repr(float(detection.noise_reference)),
                       "--ratio", repr(float(detection.threshold / detection.noise_reference)),
                       "--poses-csv", str(build / "imucal-poses.csv"))
    assert done.returncode == 3 and "insufficiently" in done.stderr
    found = np.loadtxt(build / "imucal-poses.csv", delimiter=",", skiprows=1, ndmin=2)
    assert len(found) == len(detection.poses) == 13
    same, last = detection.poses[:12], detection.poses[12]
    assert np.array_equal(found[:12, 9], [pose.own_noise for pose in same])
    assert sum(pose.own_noise for pose in same) == 2
    assert np.array_equal(found[:12, 2], [pose.n for pose in same])
    assert np.allclose(found[:12, :2], [[p.t_start, p.t_end] for p in same], rtol=1e-6)
    # The last hold (93.7-100.6 s) ends louder: Python cuts it into 71 // 11 = 6 equal parts,
    # the last 2.0x the pooled trace (over its bound 1.72: unsteady), and keeps the quiet
    # middle as an ordinary pose; C's window-long segments put the loud end into a 16-block
    # last segment (1.6x, under 1.76) and keep the whole hold as a noisier one.
    assert not last.own_noise and found[12, 9] == 1
    assert found[12, 0] < last.t_start and found[12, 1] > last.t_end


def test_a_real_point_set(build: Path) -> None:
    """ck_accmag (accel in g, every row one observation): Python's closed form on its rows."""
    log = ROOT / "tests" / "data" / "ck_accmag" / "acc_mag_log.csv"
    done = run_fit_csv(build, log.read_text(), "--points")
    assert done.returncode == 0, done.stderr
    rows = np.loadtxt(log, delimiter=",", skiprows=1, usecols=(0, 1, 2))
    assert_closed_form_equal(json.loads(done.stdout)["sensors"]["accel"],
                             rows.astype(np.float32).astype(float))


@pytest.mark.parametrize(("text", "code", "message"), [
    ("", 2, "empty input"),
    ("x,y\n1,2\n", 2, "the header lacks t, ax, ay or az"),
    ("t,ax,ay,az\n0,1,2,3\n0.01,1,nan,3\n", 2, "line 3: not a row of finite numbers"),
    ("t,ax,ay,az\n0,1,2,3\n0.01,1,2,x\n", 2, "line 3: not a row of finite numbers"),
    ("t,ax,ay,az\n0,1,2,3\n0.01,1,2,1e39\n", 2, "line 3: not a row of finite numbers"),
    ("t,ax,ay,az\n1,1,2,3\n0.5,1,2,3\n", 2, "time goes backwards"),
    ("t,ax,ay,az\n0,0,0,9.8\n0.01,0,0,9.8\n", 3, "calibration refused: the 0 poses"),
])
def test_fit_csv_exit_codes(build: Path, text: str, code: int, message: str) -> None:
    done = run_fit_csv(build, text)
    assert done.returncode == code
    assert message in done.stderr and done.stdout == ""


def test_fit_csv_refuses_bad_arguments(build: Path) -> None:
    for args in (["--gravity", "-1"], ["--rate"], ["--gyro-units", "rpm"], ["--what"]):
        done = run_fit_csv(build, "t,ax,ay,az\n", *args)
        assert done.returncode == 2 and done.stderr.startswith("error:")


# --------------------------------------------------------------------------- apply

APPLY_MAIN = r"""
#include <stdio.h>
#include "fieldcal/fieldcal.h"
#include "cal.h"

/* Offset-binary counts in, then the same as int16 about mid-scale with b moved alike. */
int main(void)
{
    fc_triad_cal_f32 centred = FIELDCAL_ACCEL;
    float raw[3], out[3];
    int16_t counts[3];
    int k;
    for (k = 0; k < 3; k++) {
        centred.b[k] -= 32768.0f;
    }
    while (scanf("%f %f %f", &raw[0], &raw[1], &raw[2]) == 3) {
        if (fc_apply_array_f32(&FIELDCAL_ACCEL, raw, out, 1) != FC_OK) {
            return 1;
        }
        printf("%.9g %.9g %.9g", out[0], out[1], out[2]);
        for (k = 0; k < 3; k++) {
            counts[k] = (int16_t)(raw[k] - 32768.0f);
        }
        if (fc_apply_array_i16(&centred, counts, out, 1) != FC_OK) {
            return 1;
        }
        printf(" %.9g %.9g %.9g\n", out[0], out[1], out[2]);
    }
    return 0;
}
"""


def test_the_exported_header_applies_with_the_library_as_python(build: Path,
                                                                tmp_path: Path) -> None:
    """A calibration of offset-binary counts, exported, compiled with the library's header."""
    log = tmp_path / "log.csv"
    log.write_text(csv_text(CLASSES["offset-binary counts"]))
    cal = tmp_path / "cal.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert cli.run(["calibrate", str(log), "-o", str(cal), "--sensors", "accel"]) == 0
    calibration = Calibration.load(cal)
    (tmp_path / "cal.h").write_text(export.export(calibration, "c-header").files[""])
    source = tmp_path / "main.c"
    source.write_text(APPLY_MAIN)
    binary = tmp_path / "main"
    assert CC is not None
    done = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", *SANITIZE,
                           f"-I{C_DIR / 'include'}", f"-I{tmp_path}", "-o", str(binary),
                           str(source), str(build / "libfieldcal.a"), "-lm"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    raw = np.round(np.random.default_rng(8).uniform(30000, 35500, size=(300, 3)))
    out = subprocess.run([str(binary)], input="\n".join(" ".join(f"{v:.0f}" for v in row)
                                                        for row in raw),
                         capture_output=True, text=True, check=True).stdout
    got = np.array(out.split(), dtype=float).reshape(-1, 6)
    accel = calibration.accel
    m, b = (np.asarray(v, dtype=np.float32).astype(float) for v in (accel.matrix, accel.offset))
    want = (raw - b) @ m.T  # the header's float32 M and b, in double
    bound = 6 * F32_EPS * (np.abs(raw - b) @ np.abs(m).T)
    assert np.all(np.abs(got[:, :3] - want) <= bound)
    # Near mid-scale, raw − b is exact in float32 both ways (Sterbenz): the int16 path agrees.
    assert np.array_equal(got[:, :3], got[:, 3:])


# --------------------------------------------------------------------------- magnetometer

MAG_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fieldcal/fieldcal.h"

/* Samples (3 per line) on stdin into the moments; M and b of fc_mag_fit on stdout. */
int main(int argc, char **argv)
{
    static fc_moments moments;
    fc_triad_cal_f32 cal;
    float x[3];
    int i;
    fc_moments_init(&moments);
    while (scanf("%f %f %f", &x[0], &x[1], &x[2]) == 3) {
        fc_moments_add(&moments, x);
    }
    if (argc < 2 || fc_mag_fit(&moments, (float)atof(argv[1]), &cal) != FC_OK) {
        return 3;
    }
    for (i = 0; i < 3; i++) {
        printf("%.9g %.9g %.9g\n", cal.m[i][0], cal.m[i][1], cal.m[i][2]);
    }
    printf("%.9g %.9g %.9g\n", cal.b[0], cal.b[1], cal.b[2]);
    return 0;
}
"""


@pytest.fixture(scope="module")
def mag_fit(build: Path) -> Path:
    source = build / "mag_main.c"
    source.write_text(MAG_MAIN)
    binary = build / "mag_main"
    assert CC is not None
    done = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", *SANITIZE,
                           f"-I{C_DIR / 'include'}", "-o", str(binary), str(source),
                           str(build / "libfieldcal.a"), "-lm"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return binary


def mag_samples() -> dict[str, tuple[np.ndarray, float]]:
    """A simulated tumble in offset counts (strong soft iron) and the real bazhin_mag set."""
    config = SimConfig(mag=simulate.MagConfig(units="counts", offset=32768.0, quantum=1.0),
                       motion="tumble", tumble_s=30.0, rate_hz=50.0)
    sim = simulate.simulate(config, np.random.default_rng(9))
    assert sim.mag_raw is not None
    real = np.loadtxt(ROOT / "tests" / "data" / "bazhin_mag" / "mag_out.txt")
    return {"simulated tumble, offset counts": (sim.mag_raw, 50.0),
            "bazhin_mag (real, counts)": (real, 1.0)}


@pytest.mark.parametrize("name", list(mag_samples()))
def test_the_mag_closed_form_is_pythons(mag_fit: Path, name: str) -> None:
    """Hard iron within 1e-5 of the field's radius in raw units, M within 1e-5 relative of
    ``mag._sym_from_quadric(ellipsoid.fit(samples))`` (the closed form before Python's
    geometric refinement, which the C side does not have)."""
    samples, field = mag_samples()[name]
    samples = samples.astype(np.float32).astype(float)
    done = subprocess.run([str(mag_fit), repr(field)], input="\n".join(
        " ".join(repr(float(v)) for v in row) for row in samples), capture_output=True,
        text=True, check=True)
    got = np.array(done.stdout.split(), dtype=float).reshape(4, 3)
    want_b, want_m = mag._sym_from_quadric(ellipsoid.fit(samples), field)
    radius = field / float(np.linalg.eigvalsh(want_m)[0])
    assert np.allclose(got[3], want_b, rtol=0, atol=1e-5 * (radius + np.abs(want_b)))
    assert np.allclose(got[:3], want_m, rtol=0, atol=1e-5 * np.abs(want_m).max())
