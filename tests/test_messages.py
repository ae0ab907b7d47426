"""The command's messages and behaviours of issue 16, each checked by its exact text.

Through ``fieldcal.cli.run``: an untimed continuous recording asks for its rate; a log of which
nothing can be calibrated gives each triad's reason; ``-q`` does not hide a triad left out;
swapped arguments, missing triads, usage errors and another sensor's log say what is wrong;
counts agree with their nouns; long verdicts are wrapped; ``dir(fieldcal)``; batch's table.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fieldcal
from fieldcal import report, static
from fieldcal.calibration import verdicts
from fieldcal.cli import run
from fieldcal.wording import count

ROOT = Path(__file__).resolve().parents[1]


def _simulate(folder: Path, name: str, *extra: str) -> Path:
    log = folder / f"{name}.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / f"{name}.truth.json"),
                *extra]) == 0
    return log


def _run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, list[str]]:
    """Exit status, stdout, and the stderr lines of ``fieldcal argv``."""
    capsys.readouterr()
    status = run([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return status, out, err.splitlines()


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("messages")


@pytest.fixture(scope="module")
def log(folder: Path) -> Path:
    """A continuous recording, 100 Hz: 14 held poses and the motions between them."""
    return _simulate(folder, "sim")


@pytest.fixture(scope="module")
def cal(folder: Path, log: Path) -> Path:
    path = folder / "sim.cal.json"
    assert run(["calibrate", str(log), "-o", str(path), "-q"]) == 0
    return path


# --- an untimed continuous recording -----------------------------------------------------------

def test_a_continuous_log_without_time_asks_for_its_rate(log, tmp_path, capsys):
    untimed = tmp_path / "untimed.csv"
    untimed.write_text("".join(line.split(",", 1)[1] + "\n"
                               for line in log.read_text(encoding="utf-8").splitlines()),
                       encoding="utf-8")
    assert untimed.read_text(encoding="utf-8").startswith("ax,ay,az,gx,gy,gz\n")
    status, out, err = _run(capsys, "calibrate", untimed, "-o", tmp_path / "u.cal.json")
    assert status == 2 and out == ""
    # The rest before the first pose and the 13 moves between the 14 poses.
    assert err == [f"error: {untimed} has no time column and looks like a continuous recording "
                   "(14 stretches of motion over many rows, where held poses change in one "
                   "jump): give its sample rate in Hz with --rate, or its time column with "
                   "--columns t=NAME."]
    assert not (tmp_path / "u.cal.json").exists()
    status, _, _ = _run(capsys, "calibrate", untimed, "--rate", "100", "-o",
                        tmp_path / "u.cal.json", "-q")
    assert status == 0  # given its rate, the same rows calibrate


def test_imucals_session_without_its_rate_asks_for_it(tmp_path, capsys):
    # imucal's annotated Ferraris session (tests/data/imucal_ferraris, MIT): 204.8 Hz, its
    # sample numbers but no time; before, a refusal blamed the coverage.
    log = ROOT / "tests" / "data" / "imucal_ferraris" / "annotated_session.csv"
    status, _, err = _run(capsys, "calibrate", log, "--columns",
                          "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z", "-o",
                          tmp_path / "i.cal.json")
    assert status == 2 and len(err) == 1
    assert err[0].startswith(f"error: {log} has no time column and looks like a continuous "
                             "recording (")
    assert err[0].endswith("give its sample rate in Hz with --rate, or its time column with "
                           "--columns t=NAME.")


def test_untimed_still_poses_are_not_taken_for_a_continuous_recording():
    # The layout an untimed log is read in: still poses one after the other, split at the
    # jumps between them (white or correlated noise, or quantised readings).
    rng = np.random.default_rng(3)
    faces = np.vstack([np.eye(3), -np.eye(3)])
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T / 3**0.5
    for rows in (30, 500):
        noise = rng.normal(scale=0.02, size=(14 * rows, 3))
        for k in range(1, len(noise)):
            noise[k] += 0.9 * noise[k - 1] if k % rows else 0.0
        poses = np.repeat(9.8 * np.vstack([faces, corners]), rows, axis=0) + noise
        assert static.motion_stretches(poses) == 0
        assert static.motion_stretches(np.round(poses / 0.05) * 0.05, 0.05) == 0
    example = np.loadtxt(ROOT / "examples" / "ck_acc_log" / "acc_log.csv", delimiter=",",
                         skiprows=1)
    assert static.motion_stretches(example[:, :3]) == 0  # the README's demo log


# --- nothing calibrated; a triad left out under -q ---------------------------------------------

def test_nothing_calibrated_gives_each_triads_reason_and_exit_3(folder, tmp_path, capsys):
    few = _simulate(folder, "few", "--poses", "random", "--n-poses", "2", "--mag")
    status, out, err = _run(capsys, "calibrate", few, "-o", tmp_path / "few.cal.json")
    assert status == 3 and out == ""
    assert err[:3] == [
        f"error: {few}: no triad could be calibrated:",
        "  accel: Pose coverage is insufficient: only 2 poses; at least 12 are needed; the "
        "poses cannot observe every parameter (too few or all in one plane). Record more "
        "orientations (inspect gives advice).",
        "  gyro: The gyro is calibrated from the motions between the accelerometer's poses, "
        "and the accelerometer was not calibrated."]
    assert len(err) == 4 and err[3].startswith("  mag: ")
    # The same reasons as inspect gives them.
    status, shown, _ = _run(capsys, "inspect", few)
    assert status == 0
    assert all(len(line) <= report.WIDTH for line in shown.splitlines()
               if line.startswith("note      "))
    shown = shown.replace("\n" + " " * 12, " ")  # a long note goes on over indented lines
    assert f"note      the mag cannot be calibrated: {err[3][len('  mag: '):]}" in shown
    assert "  only 2 poses; at least 12 are needed" in shown


def test_quiet_does_not_hide_a_triad_left_out(folder, tmp_path, capsys):
    tumble = _simulate(folder, "tumble", "--tumble", "--mag")
    status, out, err = _run(capsys, "calibrate", tumble, "-o", tmp_path / "t.cal.json", "-q")
    assert status == 0 and out == ""
    assert ("warning: the accel was not calibrated: Pose coverage is insufficient: only 1 pose; "
            "at least 12 are needed; the poses cannot observe every parameter (too few or all "
            "in one plane). Record more orientations (inspect gives advice)") in err
    assert ("warning: the gyro was not calibrated: The gyro is calibrated from the motions "
            "between the accelerometer's poses, and the accelerometer was not calibrated") in err
    assert set(json.loads((tmp_path / "t.cal.json").read_text(encoding="utf-8"))["sensors"]) \
        == {"mag"}


# --- messages --------------------------------------------------------------------------------

@pytest.mark.parametrize("verb, usage", [
    ("apply", "apply takes CAL.json first, then the log (fieldcal apply CAL.json LOG -o OUT)"),
    ("report", "report takes CAL.json first, then the log (fieldcal report CAL.json [LOG] -o "
               "REPORT.html)"),
])
def test_a_log_given_where_the_calibration_goes_names_the_order(log, cal, tmp_path, capsys,
                                                                verb, usage):
    status, _, err = _run(capsys, verb, log, cal, "-o", tmp_path / "out.html")
    assert status == 2
    assert err == [f"error: {log} is not a calibration file: {usage}."]


def test_a_triad_the_log_lacks_is_to_be_dropped_from_sensors(log, tmp_path, capsys):
    status, _, err = _run(capsys, "calibrate", log, "--sensors", "accel,mag", "-o",
                          tmp_path / "o.cal.json")
    assert status == 2
    assert err == [f"error: {log} has no mag to calibrate (it holds accel, gyro): drop mag from "
                   "--sensors."]


def test_a_usage_error_points_to_the_verbs_help(log, capsys):
    status, _, err = _run(capsys, "calibrate", log, "--sensor", "accel")
    assert status == 2 and len(err) == 1
    assert err[0].startswith("error: No such option '--sensor'.")
    assert err[0].endswith(" (see fieldcal calibrate --help)")
    assert _run(capsys, "apply", "x.cal.json")[2] == [
        "error: Missing argument 'INPUT'. (see fieldcal apply --help)"]
    assert _run(capsys, "calibrat")[2] == [
        "error: No such command 'calibrat'. Did you mean 'calibrate'? (see fieldcal --help)"]


def test_a_report_of_a_log_in_another_unit_says_it_does_not_match(folder, cal, tmp_path,
                                                                  capsys):
    in_g = _simulate(folder, "in_g", "--units", "g")
    status, _, err = _run(capsys, "report", cal, in_g, "-o", tmp_path / "r.html")
    assert status == 2
    assert err == [f"error: {in_g} does not match sim.cal.json: its accelerometer reads in g, "
                   "the calibration's in m/s^2 (another sensor, or another logger setting): "
                   "give the log the calibration was made from, or another log of the same "
                   "sensor."]
    assert not (tmp_path / "r.html").exists()


def test_a_report_of_a_counts_log_where_no_pose_is_found_says_it_does_not_match(cal, tmp_path,
                                                                                capsys):
    """imucal's counts recording against a calibration in m/s^2 and rad/s: read in the recorded
    rad/s, its gyro finds no pose (exit 3, 'check --gyro-units', an option never given); the
    log is another sensor's, and the error says so."""
    counts = ROOT / "tests" / "data" / "imucal_ferraris" / "annotated_session.csv"
    status, _, err = _run(capsys, "report", cal, counts, "--rate", "204.8", "-o",
                          tmp_path / "r.html")
    assert status == 2
    assert err == [f"error: {counts} does not match sim.cal.json: its accelerometer reads in "
                   "counts, the calibration's in m/s^2 (another sensor, or another logger "
                   "setting): give the log the calibration was made from, or another log of "
                   "the same sensor."]


def test_a_recording_shorter_than_a_window_says_seconds(log, tmp_path, capsys):
    short = tmp_path / "short.csv"
    short.write_text("\n".join(log.read_text(encoding="utf-8").splitlines()[:4]) + "\n",
                     encoding="utf-8")
    assert _run(capsys, "calibrate", short, "-o", tmp_path / "s.cal.json")[2] == [
        "error: The recording (0.02 s long) is shorter than one detection window: record "
        "longer holds or give a shorter --window."]


def test_counts_agree_with_their_nouns():
    assert [count(n, "poses") for n in (0, 1, 2)] == ["0 poses", "1 pose", "2 poses"]
    assert count(1, "still stretches") == "1 still stretch"
    assert count(1, "intervals") == "1 interval" and count(7, "stretches") == "7 stretches"


def test_long_verdicts_are_wrapped_with_a_hanging_indent(tmp_path, capsys):
    log = ROOT / "tests" / "data" / "ck_accmag" / "acc_mag_log.csv"
    cal = tmp_path / "ck.cal.json"
    status, out, _ = _run(capsys, "calibrate", log, "-o", cal)
    assert status == 0
    lines = out.splitlines()
    first = next(k for k, line in enumerate(lines) if line.startswith("verdict   accel "))
    rest = []
    for line in lines[first + 1:]:
        if not line.startswith(" " * 12):
            break
        rest.append(line)
    assert lines[first].startswith("verdict   accel usable with care: The norm error stays")
    assert rest and all(len(line) <= report.WIDTH for line in [lines[first], *rest])
    words = verdicts.verdict(fieldcal.load(cal).accel).words
    assert " ".join(line.strip() for line in [lines[first], *rest]) == \
        f"verdict accel usable with care: {words}".replace("verdict ", "verdict   ", 1)
    assert lines[first + 1 + len(rest)] == "verdict   mag good"


@pytest.mark.parametrize("name", ["annotated_session.csv", "example_ferraris_session.csv"])
def test_the_accelerometers_notes_are_wrapped_like_the_verdicts(tmp_path, capsys, name):
    """The six faces' note (exactly determined), the weak folds' and the Birge ratio's: each
    within the summary's width, the rest indented, the sentence whole when joined."""
    log = ROOT / "tests" / "data" / "imucal_ferraris" / name
    rate = "204.8" if name.startswith("annotated") else "102.4"
    status, out, _ = _run(capsys, "calibrate", log, "--rate", rate, "-o", tmp_path / "c.json")
    assert status == 0
    lines = out.splitlines()
    notes = [k for k, line in enumerate(lines) if line.startswith("note      ")]
    assert notes and all(len(lines[k]) <= report.WIDTH for k in notes)
    assert all(len(line) <= report.WIDTH for line in lines if line.startswith("  recording: "))
    joined = out.replace("\n" + " " * 12, " ")
    if name.startswith("annotated"):
        assert "note      exactly determined: no pose is left to check the fit (6 poses for 6 " \
               "parameters); the 1σ are the within-pose noise" in joined
    else:
        assert "note      3 of 13 poses cannot be predicted by the others (an orientation held " \
               "only once leaves a parameter unobserved); the cross-validated figures leave " \
               "them out" in joined
        # Short enough for one line, as the README's demo prints it.
        assert ("note      residuals exceed the within-pose noise (Birge ratio 5): the 1σ "
                "scaled up to match") in lines


def test_the_magnetometers_advice_is_wrapped(tmp_path, capsys):
    log = ROOT / "tests" / "data" / "bazhin_mag" / "mag_out.txt"
    status, out, _ = _run(capsys, "calibrate", log, "--sensors", "mag", "-o", tmp_path / "m.json")
    assert status == 0
    lines = out.splitlines()
    first = next(k for k, line in enumerate(lines) if line.startswith("  advice    "))
    assert len(lines[first]) <= report.WIDTH and lines[first + 1].startswith(" " * 12)
    assert "no samples with the field along" in out and "(sensor axes): turn the device" in \
        out.replace("\n" + " " * 12, " ")


def test_report_quiet_keeps_the_warnings_as_its_help_says(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    log = ROOT / "tests" / "data" / "imucal_ferraris" / "annotated_session.csv"
    cal = tmp_path / "six.cal.json"
    assert _run(capsys, "calibrate", log, "--rate", "204.8", "-o", cal, "-q")[0] == 0
    status, out, err = _run(capsys, "report", cal, log, "-o", tmp_path / "r.html", "-q")
    assert status == 0 and out == ""
    assert err and all(line.startswith("warning: ") for line in err)
    status, out, _ = _run(capsys, "report", "--help")
    assert "Print nothing but errors and warnings (on stderr)." in " ".join(out.split())


# --- the package; batch ---------------------------------------------------------------------

def test_dir_lists_the_public_names_without_importing_them():
    assert set(fieldcal.__all__) <= set(dir(fieldcal))
    assert {"import_module", "Any", "_LAZY"}.isdisjoint(dir(fieldcal))
    done = subprocess.run([sys.executable, "-c", "import sys, fieldcal; names = dir(fieldcal); "
                           "print('calibrate' in names, 'fieldcal.api' in sys.modules)"],
                          capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["True", "False"]


def test_batch_table_shows_every_triads_cross_validation(folder, log, tmp_path, capsys):
    status, out, _ = _run(capsys, "calibrate", log, _simulate(folder, "withmag", "--mag"),
                          "-o", tmp_path, "--jobs", "1")
    assert status == 0
    header, *rows = out.splitlines()
    assert header.split("  ")[:1] == ["unit"] and "accel CV rms" in header
    assert header.index("accel CV rms") < header.index("gyro CV rms") < header.index("mag CV")
    with (tmp_path / "summary.csv").open(encoding="utf-8") as stream:
        table = list(csv.DictReader(stream))
    for row, line in zip(table, rows, strict=False):
        assert line.startswith(row["unit"])
        gyro = line[header.index("gyro CV rms"):header.index("mag CV")].strip()
        assert gyro == f"{float(row['gyro_cv_rms_deg']):.3g}°"
    assert table[1]["mag_cv_spread"] and "%" in rows[1][header.index("mag CV"):]


def test_a_log_of_2010_is_scaled_to_that_years_field(folder, tmp_path, capsys):
    # Issue 16: the field model refused dates before 2025. NOAA/NGDC's WMM2010 test values
    # (WMM2010testvalues.pdf) give X, Y, Z = 6649.5, -714.6, 54346.2 nT at 80° N, 0° E, 0 km,
    # 2010.0: F = 54756.1 nT; IGRF-14 is within 0.1 % of it.
    log = _simulate(folder, "mag2010", "--mag")
    cal = tmp_path / "m.cal.json"
    status, out, _ = _run(capsys, "calibrate", log, "-o", cal, "--latitude", "80",
                          "--longitude", "0", "--date", "2010-01-01")
    assert status == 0
    assert "field 54.76 uT (IGRF-14 at 80°, 0°, 0 m on 2010-01-01)" in out
    mag = json.loads(cal.read_text(encoding="utf-8"))["sensors"]["mag"]
    assert mag["reference_norm"] == pytest.approx(54.7561, rel=1e-3)
