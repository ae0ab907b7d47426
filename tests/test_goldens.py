"""Goldens of what users see: calibrate's summary and file for every simulated raw-data class
and every real recording the tests may use, each exporter's output, inspect, apply and the
report's text. They prove that a restructuring changes nothing visible; a deliberate change
rewrites them with ``pytest tests/test_goldens.py --update-goldens`` (tests/goldens/README.md).
"""

from __future__ import annotations

import html.parser
import json
from pathlib import Path

import pytest
from golden import Goldens, Paths, normalised_doc, text_diff

from fieldcal.cli import run

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = HERE / "data"
SHARED = next((p for p in (ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data")
               if p.exists()), None)

#: Simulated raw-data classes: the simulate options (small, fixed seeds), then calibrate's.
SIMULATED: dict[str, tuple[list[str], list[str]]] = {
    "accel": (["--no-gyro", "--hold", "3", "--seed", "1"], []),
    "accel-g": (["--no-gyro", "--units", "g", "--hold", "3", "--seed", "2"], []),
    "accel-gyro": (["--hold", "3", "--seed", "3"], []),
    "accel-gyro-mag": (["--mag", "--hold", "3", "--seed", "4"], []),
    "offset-binary": (["--units", "counts", "--accel-offset", "32768", "--quantum", "1",
                       "--hold", "3", "--seed", "5"], []),
    "gyro-counts": (["--gyro-units", "counts", "--gyro-offset", "40", "--hold", "3",
                     "--seed", "6"], []),
    "gyro-deg-s": (["--gyro-units", "deg/s", "--hold", "3", "--seed", "7"], []),
    "gyro-wrong-unit": (["--gyro-units", "deg/s", "--hold", "3", "--seed", "7"],
                        ["--gyro-units", "rad/s"]),
    "gyro-misaligned": (["--gyro-scale", "1.01,0.99,1.02", "--gyro-misalignment",
                         "0.01,-0.005,0.002,0.004,-0.003,0.006", "--hold", "3",
                         "--seed", "8"], []),
    "uneven-noise": (["--noisy", "3", "--noisy-factor", "4", "--hold", "3", "--seed", "9"], []),
    "creep-bumps": (["--creep", "2", "--bumps", "2", "--hold", "4", "--seed", "10"], []),
    "creep-bumps-forced": (["--creep", "2", "--bumps", "2", "--hold", "4", "--seed", "10"],
                           ["--force"]),
    "bursty": (["--bursty", "8", "--rate", "99.4", "--hold", "3", "--seed", "11"], []),
    "saturated": (["--range", "9.9", "--hold", "3", "--seed", "12"], []),
    "six-face": (["--poses", "faces", "--hold", "3", "--seed", "13"], []),
    "six-face-full": (["--poses", "faces", "--hold", "3", "--seed", "13"],
                      ["--model", "full"]),
    "corners": (["--poses", "corners", "--hold", "3", "--seed", "14"], []),
    "edges": (["--poses", "edges", "--hold", "3", "--seed", "15"], []),
    "random": (["--poses", "random", "--n-poses", "20", "--hold", "3", "--seed", "16"], []),
    "cap": (["--poses", "cap", "--n-poses", "15", "--cap", "50", "--hold", "3",
             "--seed", "17"], []),
    "cap-forced": (["--poses", "cap", "--n-poses", "15", "--cap", "50", "--hold", "3",
                    "--seed", "17"], ["--force"]),
    "bias-scale": (["--hold", "3", "--seed", "18"], ["--model", "bias-scale"]),
    "points": (["--points", "150", "--seed", "19"], []),
    "points-mag": (["--points", "150", "--mag", "--no-gyro", "--seed", "29"], []),
    "points-path-outliers": (["--points", "150", "--point-spread", "path",
                              "--point-outliers", "6", "--seed", "20"], []),
    "tumble": (["--tumble", "--tumble-duration", "30", "--seed", "21"], []),
    "tumble-mag": (["--tumble", "--tumble-duration", "30", "--mag", "--seed", "21"],
                   ["--field", "50"]),
    "tumble-points": (["--tumble", "--tumble-duration", "30", "--mag", "--seed", "21"],
                      ["--points"]),
    "tumble-mag-bursts": (["--no-accel", "--tumble", "--tumble-duration", "30",
                           "--mag-bursts", "2", "--mag-burst-field", "500", "--seed", "28"],
                          []),
    "tumble-yaw-mag": (["--tumble", "--tumble-coverage", "yaw", "--tumble-duration", "30",
                        "--mag", "--seed", "22"], []),
    "mag-counts-bursts": (["--mag", "--mag-units", "counts", "--mag-bursts", "3",
                           "--hold", "3", "--seed", "23"], []),
    "mag-gauss": (["--mag", "--mag-units", "gauss", "--hold", "3", "--seed", "24"],
                  ["--mag-units", "gauss", "--field", "50"]),
    "mag-only": (["--mag", "--no-accel", "--no-gyro", "--hold", "3", "--seed", "25"], []),
    "gyro-mag-no-accel": (["--mag", "--no-accel", "--hold", "3", "--seed", "26"], []),
    "mag-geomag": (["--mag", "--hold", "3", "--seed", "27"],
                   ["--latitude", "48.1", "--longitude", "11.6", "--altitude", "500",
                    "--date", "2025-06-01"]),
}

IMUCAL = ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z"]
MPU_OPTIONS = ["--sensors", "accel,gyro", "--accel-units", "g", "--min-pose", "0.3",
               "--window", "0.5", "--model", "bias-scale", "--gyro-units", "counts"]

#: Real recordings: the log (repo-relative, or shared: under ../shared/data), calibrate's options.
REAL: dict[str, tuple[str, list[str]]] = {
    "imucal-ferraris": ("tests/data/imucal_ferraris/example_ferraris_session.csv",
                        [*IMUCAL, "--rate", "102.4", "--gyro-units", "deg/s"]),
    "imucal-ferraris-full": ("tests/data/imucal_ferraris/example_ferraris_session.csv",
                             [*IMUCAL, "--rate", "102.4", "--gyro-units", "deg/s",
                              "--model", "full"]),
    "imucal-annotated": ("tests/data/imucal_ferraris/annotated_session.csv",
                         [*IMUCAL, "--rate", "204.8"]),
    "ck-accmag": ("tests/data/ck_accmag/acc_mag_log.csv", []),
    "ck-acc-example": ("examples/ck_acc_log/acc_log.csv", []),
    "bazhin-mag": ("tests/data/bazhin_mag/mag_out.txt", []),
    "bazhin-mag-sensors": ("tests/data/bazhin_mag/mag_out.txt", ["--sensors", "mag"]),
    "px4-ulog": ("tests/data/px4_ulog/sample_log_small.ulg", []),
    "px4-ulog-mag": ("tests/data/px4_ulog/sample_log_small.ulg", ["--sensors", "mag"]),
    "shared-qmc5883l-noisy": ("shared:qmc5883l_mag/noisy_raw_data.csv", []),
    "shared-qmc5883l-filtered": ("shared:qmc5883l_mag/filtered_raw_data.csv", []),
    # ../shared/data's ck_accmag, imucal_ferraris, bazhin_mag and px4_ulog are the files above.
    "shared-furbrain-json": ("shared:furbrain_mag_grav/tests/fixtures/cal_data/ab.json", []),
    "shared-mpu6050-sphere-default": ("shared:mpu6050_hmc5883l/set-2/full-sphere", []),
    "shared-mpu6050-sphere": ("shared:mpu6050_hmc5883l/set-2/full-sphere", MPU_OPTIONS),
    "shared-mpu6050-sphere-forced": ("shared:mpu6050_hmc5883l/set-2/full-sphere",
                                     [*MPU_OPTIONS, "--force"]),
    "shared-mpu6050-unmoved": ("shared:mpu6050_hmc5883l/set-2/unmoved-with-x-pointing-forward",
                               []),
    "shared-mpu6050-rotate-x": (
        "shared:mpu6050_hmc5883l/set-2/rotate-ccw-around-x-pointing-forward", []),
}

EXPORTS = ["px4", "ardupilot", "imu_tk", "imu_calib", "fusion", "c-header", "json"]


def _paths(tmp: Path, calibrations: dict[str, Path] | None = None) -> Paths:
    folder = None if calibrations is None else calibrations["log"].parent
    return Paths(tmp=tmp, cal=folder, repo=ROOT, shared=SHARED)


def _run(capsys, paths: Paths, *argv: str | Path) -> str:
    """``fieldcal ARGV`` in-process: the command, exit status, stdout and stderr, normalised."""
    args = [str(a) for a in argv]
    capsys.readouterr()
    status = run(args)
    captured = capsys.readouterr()
    return paths.text(f"$ fieldcal {' '.join(args)}\nexit {status}\n--- stdout\n"
                      f"{captured.out}--- stderr\n{captured.err}")


def _file(path: Path, paths: Paths) -> dict | None:
    if not path.exists():
        return None
    return normalised_doc(json.loads(path.read_text(encoding="utf-8")), paths)


def _simulated(folder: Path, name: str, options: list[str], capsys, goldens,
               paths: Paths) -> Path:
    """Simulate NAME into FOLDER (the cwd): its log, the command's output and truth checked."""
    log = Path(f"{name}.csv")
    text = _run(capsys, paths, "simulate", "-o", log, "--truth", f"{name}.truth.json",
                *options)
    goldens.text(f"simulate-{name}.txt", text)
    goldens.json(f"simulate-{name}.truth.json", _file(folder / f"{name}.truth.json", paths))
    return log


def _calibrated(log: Path | str, name: str, options: list[str], capsys, goldens,
                paths: Paths, tmp: Path) -> Path:
    out = tmp / f"{name}.cal.json"
    goldens.text(f"calibrate-{name}.txt", _run(capsys, paths, "calibrate", log, "-o", out,
                                               *options))
    goldens.json(f"calibrate-{name}.file.json", _file(out, paths))
    return out


@pytest.mark.parametrize("name", list(SIMULATED))
def test_calibrate_a_simulated_class(name, tmp_path, monkeypatch, capsys, goldens):
    monkeypatch.chdir(tmp_path)  # the files are named as a user names them: relative
    paths = _paths(tmp_path)
    simulate, calibrate = SIMULATED[name]
    log = _simulated(tmp_path, name, simulate, capsys, goldens, paths)
    _calibrated(log, name, calibrate, capsys, goldens, paths, tmp_path)


@pytest.mark.parametrize("name", list(REAL))
def test_calibrate_a_real_recording(name, tmp_path, capsys, goldens):
    where, options = REAL[name]
    if where.startswith("shared:"):
        if SHARED is None or not (SHARED / where[7:]).exists():
            pytest.skip("../shared/data is not here")
        log = SHARED / where[7:]
    else:
        log = ROOT / where
    _calibrated(log, name, options, capsys, goldens, _paths(tmp_path), tmp_path)


def test_calibrate_one_file_per_sensor(tmp_path, monkeypatch, capsys, goldens):
    # The 9-axis simulation's columns split into an accel, a gyro and a mag file, joined on
    # the accel's time stamps (--gyro, --mag).
    monkeypatch.chdir(tmp_path)
    assert run(["simulate", "-o", "nine.csv", "--truth", "nine.truth.json",
                *SIMULATED["accel-gyro-mag"][0]]) == 0
    lines = (tmp_path / "nine.csv").read_text(encoding="utf-8").splitlines()
    for name, columns in (("acc", (0, 1, 2, 3)), ("gyr", (0, 4, 5, 6)), ("mag", (0, 7, 8, 9))):
        rows = [",".join(line.split(",")[k] for k in columns) for line in lines]
        (tmp_path / f"{name}.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    _calibrated("acc.csv", "split-files", ["--gyro", "gyr.csv", "--mag", "mag.csv"], capsys,
                goldens, _paths(tmp_path), tmp_path)


@pytest.fixture(scope="module")
def calibrations(tmp_path_factory) -> dict[str, Path]:
    """Three calibration files: a simulated 9-axis one (its mag's unit not stated), imucal's
    real 6-axis one, and a simulated 9-axis one with its mag in gauss (exported as a unit)."""
    tmp_path = tmp_path_factory.mktemp("calibrations")
    log = tmp_path / "nine.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "nine.truth.json"),
                *SIMULATED["accel-gyro-mag"][0]]) == 0
    assert run(["calibrate", str(log), "-o", str(tmp_path / "nine.cal.json"), "-q"]) == 0
    assert run(["calibrate", str(ROOT / REAL["imucal-ferraris"][0]), "-o",
                str(tmp_path / "imucal.cal.json"), "-q", *REAL["imucal-ferraris"][1]]) == 0
    simulate, calibrate = SIMULATED["mag-gauss"]
    assert run(["simulate", "-o", str(tmp_path / "gauss.csv"), "--truth",
                str(tmp_path / "gauss.truth.json"), *simulate]) == 0
    assert run(["calibrate", str(tmp_path / "gauss.csv"), "-o", str(tmp_path / "gauss.cal.json"),
                "-q", *calibrate]) == 0
    return {"nine": tmp_path / "nine.cal.json", "imucal": tmp_path / "imucal.cal.json",
            "gauss": tmp_path / "gauss.cal.json", "log": log}


@pytest.mark.parametrize("which", ["nine", "imucal", "gauss"])
@pytest.mark.parametrize("target", EXPORTS)
def test_export(target, which, calibrations, tmp_path, capsys, goldens):
    paths = _paths(tmp_path, calibrations)
    cal = calibrations[which]
    if target == "imu_tk":  # files, one per sensor
        text = _run(capsys, paths, "export", cal, "--format", target, "-o", tmp_path / "tk")
        for calib in sorted(tmp_path.glob("tk_*.calib")):
            text += f"--- {calib.name}\n{calib.read_text(encoding='utf-8')}"
    else:
        text = _run(capsys, paths, "export", cal, "--format", target)
    goldens.text(f"export-{which}-{target}.txt", text)


@pytest.mark.parametrize("which", ["nine", "imucal"])
def test_export_strict(which, calibrations, tmp_path, capsys, goldens):
    text = _run(capsys, _paths(tmp_path, calibrations), "export", calibrations[which],
                "--format", "px4", "--strict")
    goldens.text(f"export-{which}-px4-strict.txt", text)


INSPECTED: dict[str, list[str]] = {
    "accel-gyro-mag": ["--poses"],
    "offset-binary": [],
    "points": [],
    "creep-bumps": ["--poses"],
    "bursty": [],
    "cap": [],
    "gyro-counts": [],
    "six-face": ["--poses"],
    "uneven-noise": ["--poses"],
    "mag-only": [],
    "tumble-mag": [],
}


@pytest.mark.parametrize("name", list(INSPECTED))
def test_inspect_a_simulated_class(name, tmp_path, monkeypatch, capsys, goldens):
    monkeypatch.chdir(tmp_path)
    paths = _paths(tmp_path)
    log = tmp_path / f"{name}.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "t.json"),
                *SIMULATED[name][0]]) == 0
    goldens.text(f"inspect-{name}.txt",
                 _run(capsys, paths, "inspect", log.name, *INSPECTED[name]))


@pytest.mark.parametrize("name", ["imucal-annotated", "ck-accmag", "bazhin-mag", "px4-ulog"])
def test_inspect_a_real_recording(name, tmp_path, capsys, goldens):
    where, options = REAL[name]
    goldens.text(f"inspect-{name}.txt", _run(capsys, _paths(tmp_path), "inspect", ROOT / where,
                                             "--poses", *options))


def test_apply(calibrations, tmp_path, capsys, goldens):
    out = tmp_path / "applied.csv"
    text = _run(capsys, _paths(tmp_path, calibrations), "apply", calibrations["nine"],
                calibrations["log"], "-o", out)
    head = "".join(out.read_text(encoding="utf-8").splitlines(keepends=True)[:12])
    goldens.text("apply-nine.txt", f"{text}--- head of the CSV\n{head}")


class _Text(html.parser.HTMLParser):
    """The visible text of an HTML page, one line per text node (images, styles dropped)."""

    def __init__(self) -> None:
        super().__init__()
        self.lines: list[str] = []
        self.hidden = 0

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self.hidden += tag in ("style", "script")

    def handle_endtag(self, tag: str) -> None:
        self.hidden -= tag in ("style", "script")

    def handle_data(self, data: str) -> None:
        if not self.hidden and data.strip():
            self.lines.append(" ".join(data.split()))


@pytest.mark.parametrize("which", ["nine", "imucal"])
def test_report_text(which, calibrations, tmp_path, capsys, goldens):
    # The HTML page without the log: its figures (PNG bytes, matplotlib's) are not compared,
    # its text is.
    paths = _paths(tmp_path, calibrations)
    page = tmp_path / "report.html"
    text = _run(capsys, paths, "report", calibrations[which], "-o", page)
    parser = _Text()
    parser.feed(page.read_text(encoding="utf-8") if page.exists() else "")
    goldens.text(f"report-{which}.txt",
                 text + "--- text of the page\n" + paths.text("\n".join(parser.lines)) + "\n")


def test_report_text_with_the_log(calibrations, tmp_path, capsys, goldens):
    # With the log: the figures' captions and the tables drawn from the log (intervals, the
    # gyro's motions) too; the figures themselves are matplotlib's PNG bytes, not compared.
    paths = _paths(tmp_path, calibrations)
    page = tmp_path / "report.html"
    text = _run(capsys, paths, "report", calibrations["nine"], calibrations["log"], "-o", page)
    parser = _Text()
    parser.feed(page.read_text(encoding="utf-8") if page.exists() else "")
    goldens.text("report-nine-with-log.txt",
                 text + "--- text of the page\n" + paths.text("\n".join(parser.lines)) + "\n")


def test_batch_summary(tmp_path, monkeypatch, capsys, goldens):
    monkeypatch.chdir(tmp_path)
    paths = _paths(tmp_path)
    logs = []
    for name in ("accel-gyro", "cap"):
        assert run(["simulate", "-o", f"{name}.csv", "--truth", f"{name}.truth.json",
                    *SIMULATED[name][0]]) == 0
        logs.append(f"{name}.csv")
    text = _run(capsys, paths, "calibrate", *logs, "-o", "units", "--jobs", "1")
    summary = (tmp_path / "units" / "summary.csv").read_text(encoding="utf-8")
    goldens.text("batch.txt", f"{text}--- units/summary.csv\n{summary}")
    for name in ("accel-gyro", "cap"):
        goldens.json(f"batch-{name}.file.json", _file(tmp_path / "units" / f"{name}.cal.json",
                                                     paths))


@pytest.mark.parametrize(("golden", "now"), [
    ("RMS 0.000522, max 0.00836", "RMS 0.000523, max 0.00835"),
    ("± 4e-05 and 9.99 and 0.43", "± 3.9e-05 and 10.0 and 0.431"),
    ("offset 0.2502748415479375", "offset 0.25027484154793"),
])
def test_a_printed_number_may_move_by_one_unit_in_its_last_digit(golden, now):
    assert text_diff(golden, now, "x") == ""


def test_a_sentence_wrapped_elsewhere_because_a_path_is_longer_is_the_same():
    golden = "note      the accel: <shared>/a/b: no\n            static pose found"
    now = "note      the accel: <shared>/a/b:\n            no static pose found"
    assert text_diff(golden, now, "x") == ""
    assert text_diff(golden, now.replace("no static", "no  static"), "x") != ""


@pytest.mark.parametrize(("golden", "now"), [
    ("RMS 0.000522, max 0.00836", "RMS 0.000524, max 0.00836"),  # two units
    ("14 static poses used", "15 static poses used"),  # a count
    ("scale 1 ± 0.1", "scale 1.9 ± 0.1"),
    ("before: RMS 0.287", "before:  RMS 0.287"),  # a space
    ("a\nb", "a\nb\nc"),  # a line added
])
def test_any_other_change_of_text_fails_with_a_diff(golden, now, tmp_path, monkeypatch):
    monkeypatch.setattr("golden.GOLDENS", tmp_path)
    (tmp_path / "x.txt").write_text(golden, encoding="utf-8")
    with pytest.raises(AssertionError, match="changed:\n--- golden x.txt\n"):
        Goldens(update=False).text("x.txt", now)


@pytest.mark.parametrize("now", [
    {"a": [1.0, 2.00000001], "b": "g"}, {"a": [1.0, 2.0], "b": "m/s^2"},
    {"b": "g", "a": [1.0, 2.0]}, {"a": [1.0, 2.0, 3.0], "b": "g"}, {"a": [1, 2.0], "b": "g"},
])
def test_a_file_fails_on_a_value_beyond_rel_1e_9_or_any_other_change(now, tmp_path,
                                                                      monkeypatch):
    monkeypatch.setattr("golden.GOLDENS", tmp_path)
    (tmp_path / "x.json").write_text(json.dumps({"a": [1.0, 2.0], "b": "g"}), encoding="utf-8")
    Goldens(update=False).json("x.json", {"a": [1.0, 2.0 * (1 + 1e-10)], "b": "g"})
    with pytest.raises(AssertionError, match="x.json changed"):
        Goldens(update=False).json("x.json", now)
