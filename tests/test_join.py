"""A recording in one file per sensor (``calibrate ACC --gyro GYRO [--mag MAG]``), and the
calibration file's record of how its log was read (``apply`` and ``report`` without options)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import numbers

from fieldcal.cli import run

ROOT = Path(__file__).resolve().parent.parent
BAZHIN = ROOT / "tests" / "data" / "bazhin_mag" / "mag_out.txt"
COLUMNS = ["t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"]


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> np.ndarray:
    """A simulated 100 Hz log of accel, gyro and mag: columns COLUMNS."""
    folder = tmp_path_factory.mktemp("sim")
    path = folder / "sim.csv"
    assert run(["simulate", "-o", str(path), "--truth", str(folder / "truth.json"),
                "--mag"]) == 0
    return np.loadtxt(path, delimiter=",", skiprows=1)


def write(path: Path, data: np.ndarray, names: list[str] | None, delimiter: str = ",") -> Path:
    """``data`` as text, every value exactly; ``names`` the header (None: headerless)."""
    with path.open("w", encoding="utf-8") as stream:
        if names is not None:
            stream.write(delimiter.join(names) + "\n")
        for row in data.tolist():
            stream.write(delimiter.join(map(repr, row)) + "\n")
    return path


def columns(data: np.ndarray, *names: str) -> np.ndarray:
    return data[:, [COLUMNS.index(n) for n in names]]


def calibrated(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    status = run(["calibrate", *args])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def cal(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def assert_same_calibration(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for name in a:
        x, y = np.array(numbers(a[name])), np.array(numbers(b[name]))
        assert x.shape == y.shape, name
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-300, err_msg=name)


def one_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("joined", [("gyro",), ("gyro", "mag")])
def test_files_of_one_recording_calibrate_as_the_same_data_in_one_csv(log, tmp_path, capsys,
                                                                       joined):
    triads = {"accel": ("ax", "ay", "az"), "gyro": ("gx", "gy", "gz"),
              "mag": ("mx", "my", "mz")}
    kept = ["accel", *joined]
    one = write(tmp_path / "one.csv", columns(log, "t", *[c for n in kept for c in triads[n]]),
                ["t", *[c for n in kept for c in triads[n]]])
    files = {name: write(tmp_path / f"{name}.csv", columns(log, "t", *triads[name]),
                         ["t", *triads[name]]) for name in kept}
    assert calibrated(capsys, str(one), "-o", str(tmp_path / "one.cal.json"))[0] == 0
    status, out, err = calibrated(capsys, str(files["accel"]), "-o", str(tmp_path / "j.cal.json"),
                                  *[arg for n in joined for arg in (f"--{n}", str(files[n]))])
    assert status == 0, err
    assert "summary.csv" not in out and not (tmp_path / "summary.csv").exists()
    joined_doc, one_doc = cal(tmp_path / "j.cal.json"), cal(tmp_path / "one.cal.json")
    assert list(joined_doc["sensors"]) == kept
    assert_same_calibration(joined_doc["sensors"], one_doc["sensors"])
    assert joined_doc["input"]["joined"] == {n: f"{n}.csv" for n in joined}


def test_different_rates_and_start_times_join_within_each_files_span(log, tmp_path, capsys):
    one = write(tmp_path / "one.csv", log, COLUMNS)
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"),
                ["time", "ax", "ay", "az"])
    # The gyro starts 1.005 s late and stops 2 s early; the magnetometer runs at 50 Hz, its
    # stamps halfway between the accelerometer's.
    late = (log[:, 0] >= 1.005) & (log[:, 0] <= log[-1, 0] - 2)
    gyro = write(tmp_path / "gyro.csv", columns(log[late], "t", "gx", "gy", "gz"),
                 ["time", "wx", "wy", "wz"])
    half = columns(log[::2], "t", "mx", "my", "mz")
    half[:, 0] += 0.005
    mag = write(tmp_path / "mag.csv", half, ["time", "mx", "my", "mz"])
    assert calibrated(capsys, str(one), "-o", str(tmp_path / "one.cal.json"))[0] == 0
    status, out, err = calibrated(capsys, str(acc), "--gyro", str(gyro), "--mag", str(mag),
                                  "--columns", "t=time,gx=wx,gy=wy,gz=wz",
                                  "-o", str(tmp_path / "j.cal.json"))
    assert status == 0, err
    assert "verdict   gyro good" in out and "verdict   mag good" in out
    joined = cal(tmp_path / "j.cal.json")["sensors"]
    whole = cal(tmp_path / "one.cal.json")["sensors"]
    for name in ("gyro", "mag"):
        m = np.array(joined[name]["correction"]["matrix"])
        m_whole = np.array(whole[name]["correction"]["matrix"])
        assert np.abs(m - m_whole).max() < 1e-3 * np.abs(m_whole).max(), name
    capsys.readouterr()
    assert run(["inspect", str(acc), "--gyro", str(gyro), "--mag", str(mag), "--columns",
                "t=time,gx=wx,gy=wy,gz=wz"]) == 0
    assert ("format    CSV; gyro <- gyro.csv; mag <- mag.csv: interpolated linearly onto "
            "acc.csv's time stamps (exact where they agree), gaps over 2.5 steps not "
            "bridged") in capsys.readouterr().out


def test_a_gap_in_one_file_is_not_bridged(log, tmp_path, capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    hole = (log[:, 0] > 30) & (log[:, 0] < 31)  # 99 samples missing
    gyro = write(tmp_path / "gyro.csv", columns(log[~hole], "t", "gx", "gy", "gz"),
                 ["t", "gx", "gy", "gz"])
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(gyro), "-o",
                                str(tmp_path / "j.cal.json"))
    assert status == 0
    assert (f"warning: {gyro} has gaps (more than 2.5 of its steps between samples): 99 of "
            f"{acc}'s rows there were left out, not interpolated") in err.splitlines()


def test_headerless_files_with_a_rate_pair_row_by_row(log, tmp_path, capsys):
    one = write(tmp_path / "one.csv", columns(log, "ax", "ay", "az", "gx", "gy", "gz"),
                ["ax", "ay", "az", "gx", "gy", "gz"])
    acc = write(tmp_path / "acc.txt", columns(log, "ax", "ay", "az"), None)
    gyro = write(tmp_path / "gyro.txt", columns(log, "gx", "gy", "gz"), None)
    assert calibrated(capsys, str(one), "--rate", "100", "-o", str(tmp_path / "one.cal.json")
                      )[0] == 0
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(gyro), "--rate", "100", "-o",
                                str(tmp_path / "j.cal.json"))
    assert status == 0, err
    assert_same_calibration(cal(tmp_path / "j.cal.json")["sensors"],
                            cal(tmp_path / "one.cal.json")["sensors"])


def test_imu_tk_files_join_as_one_csv(log, tmp_path, capsys):
    """imu_tk's own layout: headerless ``t x y z``, whitespace, a .mat extension on text."""
    acc = write(tmp_path / "acc.mat", columns(log, "t", "ax", "ay", "az"), None, " ")
    gyro = write(tmp_path / "gyro.mat", columns(log, "t", "gx", "gy", "gz"), None, "   ")
    one = write(tmp_path / "one.csv", columns(log, *COLUMNS[:7]), COLUMNS[:7])
    assert calibrated(capsys, str(one), "-o", str(tmp_path / "one.cal.json"))[0] == 0
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(gyro), "-o",
                                str(tmp_path / "j.cal.json"))
    assert status == 0, err
    assert_same_calibration(cal(tmp_path / "j.cal.json")["sensors"],
                            cal(tmp_path / "one.cal.json")["sensors"])


def test_an_untimed_file_cannot_be_joined(log, tmp_path, capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    gyro = write(tmp_path / "gyro.csv", columns(log, "gx", "gy", "gz"), ["gx", "gy", "gz"])
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(gyro))
    assert status == 2
    assert one_error(err) == (f"error: {gyro} has no time stamps: joining files on time needs "
                              "a t column in each (or --rate HZ when none has one and they "
                              "start together).")


def test_files_that_do_not_overlap_in_time_are_refused(log, tmp_path, capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    later = columns(log, "t", "gx", "gy", "gz")
    later[:, 0] += 1000
    gyro = write(tmp_path / "gyro.csv", later, ["t", "gx", "gy", "gz"])
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(gyro), "-o",
                                str(tmp_path / "j.cal.json"))
    end = log[-1, 0]
    assert status == 2 and not (tmp_path / "j.cal.json").exists()
    assert one_error(err) == (f"error: The files do not overlap in time ({acc} 0.000-{end:.3f} "
                              f"s; {gyro} 1000.000-{end + 1000:.3f} s): give files of one "
                              "recording, their t columns in seconds on one clock.")


def test_a_file_without_its_triad_or_with_several_inputs(log, tmp_path, capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(acc))
    assert status == 2 and one_error(err) == (
        f"error: {acc}, given with --gyro, holds no gyro (gx,gy,gz; it holds accel): name its "
        "columns or map them with --columns.")
    both = write(tmp_path / "both.csv", columns(log, *COLUMNS[:7]), COLUMNS[:7])
    status, _, err = calibrated(capsys, str(both), "--gyro", str(both))
    assert status == 2 and one_error(err) == (
        f"error: {both} holds a gyro triad (gx,gy,gz) and --gyro gives another: drop one of "
        "them.")
    status, _, err = calibrated(capsys, str(acc), str(both), "--gyro", str(both))
    assert status == 2 and one_error(err) == (
        "error: --gyro and --mag give the other files of one recording: give one INPUT, the "
        "accelerometer's log (fieldcal calibrate ACC --gyro GYRO).")


def test_the_first_file_given_again_as_the_gyro_is_refused(log, tmp_path, capsys):
    """imu_tk's acc.mat given as --gyro too would be read as a gyro (headerless t x y z): the
    accelerometer's samples taken for rates, refused as a mistake instead."""
    acc = write(tmp_path / "acc.mat", columns(log, "t", "ax", "ay", "az"), None, " ")
    again = f"{tmp_path}/./acc.mat"
    status, _, err = calibrated(capsys, str(acc), "--gyro", again, "-o", str(tmp_path / "c"))
    assert status == 2 and one_error(err) == (
        f"error: {acc}, given with --gyro, is the log it would be joined to: give the gyro's "
        "own file of the recording.")
    capsys.readouterr()
    assert run(["inspect", str(acc), "--mag", str(acc)]) == 2
    assert one_error(capsys.readouterr().err) == (
        f"error: {acc}, given with --mag, is the log it would be joined to: give the mag's "
        "own file of the recording.")


def test_a_gyro_file_in_other_names_is_told_the_gyros_mapping(log, tmp_path, capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    gyro = write(tmp_path / "rates.csv", columns(log, "t", "gx", "gy", "gz"),
                 ["t", "rate_x", "rate_y", "rate_z"])
    status, _, err = calibrated(capsys, str(acc), "--gyro", str(gyro))
    assert status == 2 and one_error(err) == (
        f"error: {gyro} has no complete sensor triad (ax,ay,az / gx,gy,gz / mx,my,mz); its "
        "header is: t, rate_x, rate_y, rate_z. Rename the columns or map them with --columns "
        "gx=NAME,... (rate_x, rate_y, rate_z look like one: --columns "
        "gx=rate_x,gy=rate_y,gz=rate_z reads it as the gyro)")


def test_sensors_naming_only_a_joined_triad_reads_the_first_file_as_the_accel(log, tmp_path,
                                                                              capsys):
    """imu_tk's files with --sensors mag: the headerless acc.mat is still the accelerometer's
    (it was read as the mag, and refused as holding a mag beside --mag's)."""
    acc = write(tmp_path / "acc.mat", columns(log, "t", "ax", "ay", "az"), None, " ")
    mag = write(tmp_path / "mag.mat", columns(log, "t", "mx", "my", "mz"), None, " ")
    made, alone = tmp_path / "j.cal.json", tmp_path / "alone.cal.json"
    status, _, err = calibrated(capsys, str(acc), "--mag", str(mag), "--sensors", "mag", "-o",
                                str(made))
    assert status == 0, err
    assert cal(made)["input"]["headerless"] == "accel" and list(cal(made)["sensors"]) == ["mag"]
    both = write(tmp_path / "both.csv", columns(log, "t", "ax", "ay", "az", "mx", "my", "mz"),
                 ["t", "ax", "ay", "az", "mx", "my", "mz"])
    assert calibrated(capsys, str(both), "--sensors", "mag", "-o", str(alone))[0] == 0
    assert_same_calibration(cal(made)["sensors"]["mag"]["correction"],
                            cal(alone)["sensors"]["mag"]["correction"])
    pytest.importorskip("matplotlib")
    capsys.readouterr()
    assert run(["report", str(made), str(acc), "--mag", str(mag), "--sensors", "mag", "-o",
                str(tmp_path / "r.html")]) == 0, capsys.readouterr().err


def test_apply_reads_a_headerless_magneto_file_with_no_option(tmp_path, capsys):
    made = tmp_path / "mag.cal.json"
    assert calibrated(capsys, str(BAZHIN), "--sensors", "mag", "-o", str(made))[0] == 0
    assert cal(made)["input"]["headerless"] == "mag"
    out = tmp_path / "out.csv"
    assert run(["apply", str(made), str(BAZHIN), "-o", str(out)]) == 0
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert out.read_text(encoding="utf-8").startswith("mx,my,mz\n") and data.shape == (347, 3)
    assert np.median(np.abs(np.linalg.norm(data, axis=1) - 1)) < 0.02
    # A file written before the record: its one triad names the headerless file's.
    older = cal(made)
    del older["input"]
    old = tmp_path / "old.cal.json"
    old.write_text(json.dumps(older), encoding="utf-8")
    again = tmp_path / "again.csv"
    assert run(["apply", str(old), str(BAZHIN), "-o", str(again)]) == 0
    assert again.read_text(encoding="utf-8") == out.read_text(encoding="utf-8")


def test_apply_of_a_headerless_triad_with_several_calibrated_says_what_apply_takes(
        log, tmp_path, capsys):
    """A Magneto-style file under a calibration of several triads: which one it is cannot be
    told, and the advice is apply's (it has no --sensors, calibrate's way to say it)."""
    whole = write(tmp_path / "whole.csv", log, COLUMNS)
    made = tmp_path / "whole.cal.json"
    assert calibrated(capsys, str(whole), "-o", str(made))[0] == 0
    capsys.readouterr()
    assert run(["apply", str(made), str(BAZHIN), "-o", str(tmp_path / "out.csv")]) == 2
    assert one_error(capsys.readouterr().err) == (
        f"error: {BAZHIN} does not say which sensor its three columns are, and whole.cal.json "
        "holds accel, gyro, mag: add a header that names the triad (mx,my,mz or ax,ay,az) to "
        "apply that one.")


def test_the_record_reads_the_log_again_for_apply_and_report(log, tmp_path, capsys):
    # An untimed log in other names: calibrate needs --columns and --rate.
    data = columns(log, "ax", "ay", "az", "gx", "gy", "gz")
    names = ["acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]
    other = write(tmp_path / "other.csv", data, names)
    mapping = "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z"
    made = tmp_path / "other.cal.json"
    status, _, err = calibrated(capsys, str(other), "--columns", mapping, "--rate", "100",
                                "--accel-units", "m/s^2", "-o", str(made))
    assert status == 0, err
    record = cal(made)["input"]
    assert record == {
        "time": "rate", "format": "CSV", "rate_hz": 100.0, "rate": "given",
        "columns": dict(item.split("=") for item in mapping.split(",")), "points": False,
        "units": {"accel": {"given": "m/s^2", "resolved": "m/s^2"},
                  "gyro": {"given": "auto", "resolved": "rad/s"}}}
    out = tmp_path / "out.csv"
    capsys.readouterr()
    assert run(["apply", str(made), str(other), "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8").splitlines()[0] == "ax,ay,az,gx,gy,gz"
    assert capsys.readouterr().err == ""
    # An option given that differs from the record is used, with a note.
    assert run(["apply", str(made), str(other), "-o", str(out), "--overwrite",
                "--rate", "50"]) == 0
    assert capsys.readouterr().err == (f"note: --rate 50 given, where {made.name} records that "
                                       "its log was read with --rate 100: --rate 50 is used\n")
    pytest.importorskip("matplotlib")
    page = tmp_path / "report.html"
    assert run(["report", str(made), str(other), "-o", str(page)]) == 0
    assert "gyro" in page.read_text(encoding="utf-8")
    # Another log of the unit, in the canonical layout: the recorded options do not fit it.
    canonical = write(tmp_path / "canonical.csv", columns(log, *COLUMNS[:7]), COLUMNS[:7])
    capsys.readouterr()
    assert run(["report", str(made), str(canonical), "-o", str(tmp_path / "c.html")]) == 0
    assert capsys.readouterr().err == (f"note: {canonical} is not read as {made.name} records "
                                       "its log was: the options given are used alone\n")
    assert run(["report", str(made), str(other), "-o", str(tmp_path / "q.html"), "-q",
                "--rate", "50"]) in (0, 3)
    assert capsys.readouterr().err == ""
    # Without the record the same command cannot read the log.
    older = cal(made)
    del older["input"]
    old = tmp_path / "old.cal.json"
    old.write_text(json.dumps(older), encoding="utf-8")
    capsys.readouterr()
    assert run(["report", str(old), str(other), "-o", str(tmp_path / "old.html")]) == 2


def test_report_and_apply_take_the_files_of_a_joined_recording(log, tmp_path, capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    gyro = write(tmp_path / "gyro.csv", columns(log, "t", "gx", "gy", "gz"),
                 ["t", "gx", "gy", "gz"])
    made = tmp_path / "j.cal.json"
    assert calibrated(capsys, str(acc), "--gyro", str(gyro), "-o", str(made))[0] == 0
    out = tmp_path / "out.csv"
    assert run(["apply", str(made), str(acc), "--gyro", str(gyro), "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8").splitlines()[0] == "t,ax,ay,az,gx,gy,gz"
    pytest.importorskip("matplotlib")
    page = tmp_path / "report.html"
    assert run(["report", str(made), str(acc), "--gyro", str(gyro), "-o", str(page)]) == 0


def test_the_join_streams_in_chunks_of_any_size(log, tmp_path):
    """Read in chunks of 7 rows (the other files in their own chunks), the joined recording is
    the one read whole, its mag at 50 Hz interpolated where the stamps fall between."""
    from conftest import whole

    from fieldcal.io import formats

    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    half = columns(log[1::2], "t", "mx", "my", "mz")
    mag = write(tmp_path / "mag.csv", half, ["t", "mx", "my", "mz"])
    recording = formats.read(acc, joined={"mag": mag})
    t, triads = whole(recording)
    t7, triads7 = whole(recording, rows=7)
    np.testing.assert_array_equal(t, t7)
    np.testing.assert_array_equal(triads["mag"], triads7["mag"])
    # The first row, before the mag's first stamp, is left out; the last is the mag's own.
    np.testing.assert_array_equal(t, log[1:, 0])
    np.testing.assert_array_equal(triads["mag"][::2], half[:, 1:])
    between = (half[:-1, 1:] + half[1:, 1:]) / 2  # stamps halfway between two of the mag's
    np.testing.assert_allclose(triads["mag"][1::2], between, rtol=0, atol=1e-9)


def test_apply_and_report_say_which_files_of_a_joined_recording_are_missing(log, tmp_path,
                                                                             capsys):
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    gyro = write(tmp_path / "gyro.csv", columns(log, "t", "gx", "gy", "gz"),
                 ["t", "gx", "gy", "gz"])
    made = tmp_path / "j.cal.json"
    assert calibrated(capsys, str(acc), "--gyro", str(gyro), "--gyro-units", "rad/s", "-o",
                      str(made))[0] == 0
    assert cal(made)["input"]["headerless"] == "accel"
    assert cal(made)["input"]["units"]["gyro"] == {"given": "rad/s", "resolved": "rad/s"}
    out = tmp_path / "out.csv"
    assert run(["apply", str(made), str(acc), "-o", str(out)]) == 0
    assert capsys.readouterr().err == ("note: j.cal.json was made from a recording in several "
                                       "files (--gyro gyro.csv): give --gyro again to read the "
                                       "gyro too\n")
    assert out.read_text(encoding="utf-8").splitlines()[0] == "t,ax,ay,az"


def test_a_log_that_holds_the_joined_triads_needs_no_files_again(log, tmp_path, capsys):
    """A joined recording's calibration applied to (or reported with) one file that holds
    every triad: nothing is missing, so no note asks for --gyro again."""
    acc = write(tmp_path / "acc.csv", columns(log, "t", "ax", "ay", "az"), ["t", "ax", "ay", "az"])
    gyro = write(tmp_path / "gyro.csv", columns(log, "t", "gx", "gy", "gz"),
                 ["t", "gx", "gy", "gz"])
    made = tmp_path / "j.cal.json"
    assert calibrated(capsys, str(acc), "--gyro", str(gyro), "-o", str(made))[0] == 0
    whole = write(tmp_path / "whole.csv", columns(log, *COLUMNS[:7]), COLUMNS[:7])
    out = tmp_path / "out.csv"
    capsys.readouterr()
    assert run(["apply", str(made), str(whole), "-o", str(out)]) == 0
    assert capsys.readouterr().err == ""
    assert out.read_text(encoding="utf-8").splitlines()[0] == "t,ax,ay,az,gx,gy,gz"
    pytest.importorskip("matplotlib")
    assert run(["report", str(made), str(whole), "-o", str(tmp_path / "r.html")]) == 0
    assert "several files" not in capsys.readouterr().err


def test_the_record_is_checked_by_the_schema(tmp_path, capsys):
    made = tmp_path / "mag.cal.json"
    assert calibrated(capsys, str(BAZHIN), "--sensors", "mag", "-o", str(made))[0] == 0
    doc = cal(made)
    doc["input"]["time"] = "sometimes"
    bad = tmp_path / "bad.cal.json"
    bad.write_text(json.dumps(doc), encoding="utf-8")
    capsys.readouterr()
    assert run(["apply", str(bad), str(BAZHIN), "-o", str(tmp_path / "out.csv")]) == 2
    assert one_error(capsys.readouterr().err) == (
        f"error: {bad}: not a valid fieldcal calibration: data.input.time must be one of "
        "['column', 'rate', 'index']")


@pytest.mark.parametrize("rows", [997, 20_000, 123_457])
def test_the_gap_step_does_not_depend_on_how_the_other_file_is_split(rows):
    """The other file's typical step comes from its first STEP_SAMPLES stamps, not its first
    chunk: a gyro at 100 Hz for 20,000 samples, then 50 Hz with one sample missing (0.04 s).
    Its step is 0.02 s however it is split, so the 0.04 s (2 steps) is bridged; from a first
    chunk of 997 or 20,000 rows it was 0.01 s, and the 50 Hz rows' 0.04 s (4 steps) a gap."""
    import dataclasses

    from fieldcal.io import join
    from fieldcal.recording import Recording

    t_gyro = np.delete(np.concatenate([np.arange(20_000) * 0.01,
                                       199.99 + np.arange(1, 100_001) * 0.02]), 60_000)
    assert 20_000 < join.STEP_SAMPLES < 123_457
    gyro = Recording.from_arrays(t=t_gyro, gyro=np.column_stack([np.sin(t_gyro)] * 3))
    t = np.arange(0.0, t_gyro[-1], 0.005)
    base = Recording.from_arrays(t=t, accel=np.tile([0.0, 0.0, 9.8], (len(t), 1)))
    read = gyro.chunks
    split = dataclasses.replace(gyro, _read=lambda _rows: read(rows))
    joined = join._joined(base, {"gyro": split}, {"gyro": Path("gyro.csv")})
    chunks = list(joined.chunks())
    got = np.concatenate([c.t for c in chunks])
    np.testing.assert_array_equal(got, t)  # nothing left out: no gap
    values = np.concatenate([c.triads["gyro"] for c in chunks])
    np.testing.assert_allclose(values[:, 0], np.interp(t, t_gyro, np.sin(t_gyro)), rtol=0,
                               atol=1e-15)
