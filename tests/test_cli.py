"""End-to-end tests of the ``fieldcal`` command (SPEC.md "Command line").

Every user error must give exactly one ``error: ...`` line on stderr saying what is wrong, no
traceback, exit 2 (unusable input or arguments) or 3 (usable, calibration refused), and leave the
input files as they were. Most tests go through ``fieldcal.cli.run``; a few through the installed
console script in a real subprocess.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from fieldcal import __version__
from fieldcal.calibration import calfile
from fieldcal.cli import run

G = 9.80665


@dataclass(frozen=True)
class Sim:
    folder: Path
    log: Path
    truth_path: Path
    truth: dict
    cal: Path  #: calibration of ``log``, made once

    @property
    def lines(self) -> list[str]:
        return self.log.read_text(encoding="utf-8").splitlines()


def _simulate(folder: Path, name: str, *extra: str) -> tuple[Path, Path]:
    log, truth = folder / f"{name}.csv", folder / f"{name}.truth.json"
    code = run(["simulate", "-o", str(log), "--truth", str(truth), "--seed", "1", *extra])
    assert code == 0, f"simulate {extra} failed"
    return log, truth


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Sim:
    folder = tmp_path_factory.mktemp("sim")
    log, truth_path = _simulate(folder, "log")
    cal = folder / "log.cal.json"
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    return Sim(folder=folder, log=log, truth_path=truth_path,
               truth=json.loads(truth_path.read_text(encoding="utf-8")), cal=cal)


def _snapshot(*paths: Path) -> dict[Path, tuple[bytes, int] | None]:
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) if p.exists() else None for p in paths}


def _listing(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def expect_error(capsys: pytest.CaptureFixture[str], argv: list[str], code: int, match: str,
                 *untouched: Path) -> str:
    """Run ``argv``; check exit ``code``, one 'error: ' line matching ``match``, inputs intact."""
    before = _snapshot(*untouched)
    capsys.readouterr()
    got = run([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one stderr line, got: {err!r}"
    assert lines[0].startswith("error: "), lines[0]
    assert re.search(match, lines[0], re.IGNORECASE), f"{match!r} not in {lines[0]!r}"
    assert "internal error" not in lines[0]
    assert got == code, f"exit {got} (want {code}): {lines[0]}"
    assert _snapshot(*untouched) == before, "an input file was changed"
    return lines[0]


def _write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _scale_columns(lines: list[str], columns: slice, factor: float) -> list[str]:
    """The log's lines with some columns multiplied by ``factor``."""
    rows = [lines[0]]
    for line in lines[1:]:
        fields = line.split(",")
        fields[columns] = [f"{factor * float(v):.9g}" for v in fields[columns]]
        rows.append(",".join(fields))
    return rows


def _replace_row(sim: Sim, path: Path, index: int, row: str) -> Path:
    lines = sim.lines
    lines[index] = row
    return _write_lines(path, lines)


# --- unusable input files (exit 2) -----------------------------------------------------------

def test_empty_file(tmp_path, capsys):
    log = tmp_path / "empty.csv"
    log.write_bytes(b"")
    out = tmp_path / "out.json"
    expect_error(capsys, ["calibrate", log, "-o", out], 2, r"empty", log)
    assert not out.exists()


def test_header_only_file(tmp_path, capsys):
    log = tmp_path / "header.csv"
    log.write_text("t,ax,ay,az\n", encoding="utf-8")
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2, r"no data rows", log)


def test_missing_accel_columns(tmp_path, capsys):
    log = _write_lines(tmp_path / "cols.csv", ["t,foo,bar", "0,1,2", "0.01,1,2"])
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"no complete sensor triad.*t, foo, bar", log)


def test_gyro_only_log_has_no_accel(tmp_path, capsys):
    rows = [f"{i / 100},0.001,0.002,0.003" for i in range(300)]
    log = _write_lines(tmp_path / "gyro.csv", ["t,gx,gy,gz", *rows])
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"no accelerometer columns ax, ay, az", log)


def test_text_garbage_in_a_data_row(sim, tmp_path, capsys):
    log = _replace_row(sim, tmp_path / "text.csv", 500, "4.99,abc,1,2,0,0,0")
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"line 501 is not numeric", log)


def test_short_data_row(sim, tmp_path, capsys):
    log = _replace_row(sim, tmp_path / "short.csv", 500, "4.99,1,2")
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"line 501 is not numeric", log)


def test_binary_garbage_file(tmp_path, capsys):
    rng = np.random.default_rng(7)
    log = tmp_path / "binary.csv"
    log.write_bytes(b"\x00\xff\xfe" + rng.bytes(4000) + b"\x00\xc3\x28")
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"not a UTF-8 text CSV|binary", log)


def test_binary_garbage_after_a_good_header(sim, tmp_path, capsys):
    """Invalid UTF-8 in the data rows (a torn SD-card write), not in the header."""
    rng = np.random.default_rng(8)
    head = "\n".join(sim.lines[:300]).encode() + b"\n"
    tail = "\n".join(sim.lines[300:]).encode() + b"\n"
    log = tmp_path / "torn.csv"
    log.write_bytes(head + rng.bytes(600) + b"\x00\xff\xc3\x28\n" + tail)
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2, r"not UTF-8|binary",
                 log)
    expect_error(capsys, ["inspect", log], 2, r"not UTF-8|binary", log)


def test_nul_byte_in_a_data_row(sim, tmp_path, capsys):
    log = _replace_row(sim, tmp_path / "nul.csv", 40, "0.39\x00,1,2,3,0,0,0")
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2, r"line 41", log)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_row(sim, tmp_path, capsys, value):
    lines = sim.lines
    fields = lines[700].split(",")
    fields[2] = value
    log = _replace_row(sim, tmp_path / f"{value}.csv", 700, ",".join(fields))
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"line 701 has a NaN or infinite value", log)


def test_time_going_backwards(sim, tmp_path, capsys):
    fields = sim.lines[900].split(",")
    fields[0] = "1.5"
    log = _replace_row(sim, tmp_path / "back.csv", 900, ",".join(fields))
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"time goes back at line 901", log)


def test_constant_signal(tmp_path, capsys):
    rows = [f"{i / 100:.2f},0.12,-0.05,9.81" for i in range(3000)]
    log = _write_lines(tmp_path / "const.csv", ["t,ax,ay,az", *rows])
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2, r"constant", log)


def test_missing_input_file(tmp_path, capsys):
    out = tmp_path / "o.json"
    expect_error(capsys, ["calibrate", tmp_path / "nope.csv", "-o", out], 2, r"does not exist")
    expect_error(capsys, ["inspect", tmp_path / "nope.csv"], 2, r"does not exist")
    assert not out.exists()


def test_input_is_a_folder(tmp_path, capsys):
    expect_error(capsys, ["calibrate", tmp_path, "-o", tmp_path / "o.json"], 2, r"is a folder")


def test_utf8_bom_header_keeps_the_time_column(sim, tmp_path, capsys):
    """Spreadsheet exports start with a BOM; the 't' column must still be found."""
    log = tmp_path / "bom.csv"
    log.write_bytes(b"\xef\xbb\xbf" + sim.log.read_bytes())
    out = tmp_path / "bom.cal.json"
    assert run(["calibrate", str(log), "-o", str(out)]) == 0
    assert "(100 Hz)" in capsys.readouterr().out
    intervals = calfile.read(out)["sensors"]["accel"]["intervals"]
    assert intervals[-1][1] < 200  # seconds, not sample indices (~17000)


# --- usable input, calibration refused (exit 3) or impossible settings -----------------------

def test_saturated_signal(tmp_path, capsys):
    log, truth = _simulate(tmp_path, "sat", "--range", "9.0")
    out = tmp_path / "sat.cal.json"
    expect_error(capsys, ["calibrate", log, "-o", out], 3,
                 r"coverage is insufficient.*rejected.*saturated", log, truth)
    assert not out.exists()
    assert run(["inspect", str(log)]) == 0
    assert "saturated" in capsys.readouterr().out


def test_too_few_poses(tmp_path, capsys):
    log, _ = _simulate(tmp_path, "few", "--poses", "random", "--n-poses", "8")
    out = tmp_path / "few.cal.json"
    expect_error(capsys, ["calibrate", log, "-o", out], 3, r"only 8 poses", log)
    assert not out.exists()


def test_poses_in_one_cap_refused_then_forced(tmp_path, capsys):
    log, _ = _simulate(tmp_path, "cap", "--poses", "cap", "--n-poses", "20")
    out = tmp_path / "cap.cal.json"
    expect_error(capsys, ["calibrate", log, "-o", out], 3,
                 r"coverage is insufficient.*--force", log)
    assert not out.exists()
    before = _snapshot(log)
    assert run(["calibrate", str(log), "-o", str(out), "--force"]) == 0
    err = capsys.readouterr().err
    assert "warning: pose coverage is insufficient" in err and "Traceback" not in err
    doc = calfile.read(out)
    assert doc["sensors"]["accel"]["quality"]["coverage"]["verdict"] == "insufficient"
    assert _snapshot(log) == before


@pytest.mark.parametrize("args, match", [
    (["--gravity", "3"], r"Gravity 3(\.0)? m/s\^2 is impossible"),
    (["--gravity", "nan"], r"impossible"),
    (["--latitude", "95"], r"Latitude must be within"),
    (["--gravity", "9.8", "--latitude", "95"], r"Latitude must be within"),
    (["--altitude", "100"], r"--altitude needs --latitude"),
])
def test_impossible_gravity_options(sim, tmp_path, capsys, args, match):
    out = tmp_path / "o.json"
    expect_error(capsys, ["calibrate", sim.log, "-o", out, *args], 2, match, sim.log)
    assert not out.exists()


@pytest.mark.parametrize("factor", [0.45, 0.75, 1.25])
def test_log_in_m_s2_far_from_gravity(sim, tmp_path, capsys, factor):
    """A log said to be in m/s^2 whose static norm is 25 % or more off cannot be at rest."""
    log = _write_lines(tmp_path / "weak.csv", _scale_columns(sim.lines, slice(1, 4), factor))
    out = tmp_path / "o.json"
    expect_error(capsys, ["calibrate", log, "-o", out, "--accel-units", "m/s^2"], 2,
                 r"far from gravity", log)
    assert not out.exists()


# --- output paths ----------------------------------------------------------------------------

def test_output_equal_to_input(sim, tmp_path, capsys, monkeypatch):
    log = tmp_path / "log.csv"
    shutil.copyfile(sim.log, log)
    expect_error(capsys, ["calibrate", log, "-o", log], 2, r"is the input file", log)
    monkeypatch.chdir(tmp_path)  # the same file spelt differently
    expect_error(capsys, ["calibrate", "log.csv", "-o", "./sub/../log.csv"], 2,
                 r"is the input file", log)
    link = tmp_path / "link.csv"
    link.symlink_to(log)
    expect_error(capsys, ["calibrate", log, "-o", link], 2, r"is the input file", log)


def test_output_in_missing_folder(sim, tmp_path, capsys):
    out = tmp_path / "missing" / "cal.json"
    expect_error(capsys, ["calibrate", sim.log, "-o", out], 2, r"folder .* does not exist",
                 sim.log)
    assert not out.parent.exists()


def test_output_is_a_folder(sim, tmp_path, capsys):
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path], 2, r"is a folder", sim.log)


@pytest.mark.parametrize("command", ["calibrate", "apply", "simulate"])
def test_unwritable_output_folder(sim, tmp_path, capsys, monkeypatch, command):
    """The folder exists but no file can be made in it (permissions, read-only medium)."""
    import fieldcal.io.files

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(fieldcal.io.files.os, "open", refuse)
    out = tmp_path / "out"
    argv = {"calibrate": ["calibrate", sim.log, "-o", out],
            "apply": ["apply", sim.cal, sim.log, "-o", out],
            "simulate": ["simulate", "-o", out, "--truth", tmp_path / "t.json"]}[command]
    expect_error(capsys, argv, 2, r"Could not write .*Permission denied", sim.log, sim.cal)
    assert _listing(tmp_path) == set()


def test_existing_foreign_file_is_not_overwritten(sim, tmp_path, capsys):
    notes = tmp_path / "notes.json"
    notes.write_text('{"my": "precious notes"}\n', encoding="utf-8")
    expect_error(capsys, ["calibrate", sim.log, "-o", notes], 2,
                 r"notes.json already exists: choose another output path or pass --overwrite\.$",
                 notes, sim.log)


def test_existing_calibration_is_replaced_only_with_overwrite(sim, tmp_path, capsys):
    # One rule in every verb (issue 16): calibrate no longer replaces even its own file.
    out = tmp_path / "cal.json"
    shutil.copyfile(sim.cal, out)
    doc = json.loads(out.read_text(encoding="utf-8"))
    doc["created"] = "2000-01-01T00:00:00Z"
    out.write_text(json.dumps(doc), encoding="utf-8")
    expect_error(capsys, ["calibrate", sim.log, "-o", out], 2, r"already exists.*--overwrite",
                 out, sim.log)
    assert run(["calibrate", str(sim.log), "-o", str(out), "-q", "--overwrite"]) == 0
    assert calfile.read(out)["created"] != "2000-01-01T00:00:00Z"


@pytest.mark.parametrize("argv, match", [
    (["calibrate", "--bogus", "LOG"], r"No such option"),
    (["calibrate"], r"Give the log to calibrate"),
    (["frobnicate"], r"No such command"),
    (["calibrate", "LOG", "--model", "cubic"], r"Invalid value"),
    (["calibrate", "LOG", "--window", "abc"], r"Invalid value"),
    (["calibrate", "LOG", "--window", "0"], r"--window must be between 0.001 and 10000 s"),
    (["calibrate", "LOG", "--window", "1e-99"], r"--window must be between"),
    (["calibrate", "LOG", "--min-pose", "inf"], r"--min-pose must be between"),
    (["calibrate", "LOG", "--accel-noise", "1e300"], r"--accel-noise must be a noise level"),
    (["calibrate", "LOG", "--sensors", "mag"], r"log.csv has no mag to calibrate"),
    (["calibrate", "LOG", "--sensors", "compass"], r"Cannot calibrate compass: fieldcal"),
    (["calibrate", "LOG", "--columns", "ax"], r"--columns expects NAME=HEADER"),
    (["calibrate", "LOG", "--columns", "ax=acc_x"], r"no column acc_x"),
    (["inspect", "LOG", "--rate", "-1"], r"sample rate must be positive"),
])
def test_bad_arguments(sim, tmp_path, capsys, argv, match):
    argv = [str(sim.log) if a == "LOG" else a for a in argv]
    before = _listing(tmp_path)
    expect_error(capsys, argv, 2, match, sim.log)
    assert _listing(tmp_path) == before


@pytest.mark.parametrize("args, match", [
    (["--poses", "random", "--n-poses", "0"], r"--n-poses"),
    (["--rate", "-5"], r"--rate"),
    (["--hold", "0"], r"--hold"),
    (["--noise", "-1"], r"--noise"),
])
def test_simulate_bad_options(tmp_path, capsys, args, match):
    out = tmp_path / "s.csv"
    expect_error(capsys, ["simulate", "-o", out, "--truth", tmp_path / "t.json", *args], 2, match)
    assert _listing(tmp_path) == set()


def test_simulate_truth_equal_to_output(tmp_path, capsys):
    out = tmp_path / "s.csv"
    expect_error(capsys, ["simulate", "-o", out, "--truth", out], 2,
                 r"s.csv is named twice as an output \(-o and --truth\): give each output its "
                 r"own path\.$")
    assert not out.exists()


# --- apply -----------------------------------------------------------------------------------

def test_apply_output_equal_to_input(sim, tmp_path, capsys):
    log = tmp_path / "log.csv"
    shutil.copyfile(sim.log, log)
    expect_error(capsys, ["apply", sim.cal, log, "-o", log], 2, r"is the input file", log,
                 sim.cal)
    expect_error(capsys, ["apply", sim.cal, log, "-o", sim.cal], 2, r"is the input file", log,
                 sim.cal)


def test_apply_corrupt_calibration(sim, tmp_path, capsys):
    cal = tmp_path / "broken.cal.json"
    cal.write_text(sim.cal.read_text(encoding="utf-8")[:200], encoding="utf-8")
    out = tmp_path / "out.csv"
    expect_error(capsys, ["apply", cal, sim.log, "-o", out], 2, r"is not JSON", cal, sim.log)
    assert not out.exists()


def test_apply_calibration_failing_schema(sim, tmp_path, capsys):
    doc = json.loads(sim.cal.read_text(encoding="utf-8"))
    doc["sensors"]["accel"]["correction"]["matrix"] = [[1, 0], [0, 1]]
    cal = tmp_path / "bad.cal.json"
    cal.write_text(json.dumps(doc), encoding="utf-8")
    out = tmp_path / "out.csv"
    expect_error(capsys, ["apply", cal, sim.log, "-o", out], 2,
                 r"not a valid fieldcal calibration", cal, sim.log)
    assert not out.exists()


def test_apply_binary_calibration(sim, tmp_path, capsys):
    cal = tmp_path / "bin.cal.json"
    cal.write_bytes(b"\xff\xfe\x00\x01garbage")
    expect_error(capsys, ["apply", cal, sim.log, "-o", tmp_path / "o.csv"], 2,
                 r"not a UTF-8 JSON", cal)


def test_apply_torn_log_leaves_no_output(sim, tmp_path, capsys):
    head = "\n".join(sim.lines[:300]).encode() + b"\n"
    log = tmp_path / "torn.csv"
    log.write_bytes(head + b"\xff\xfe\x00\xc3\x28\n" + head)
    out = tmp_path / "out.csv"
    expect_error(capsys, ["apply", sim.cal, log, "-o", out], 2, r"not UTF-8|binary", log)
    assert _listing(tmp_path) == {"torn.csv"}  # no output, no temporary file left behind


# --- intervals -------------------------------------------------------------------------------

def _intervals_file(path: Path, holds: list[list[float]], trim: float = 0.5,
                    header: str = "start,end") -> Path:
    rows = [f"{a + trim:g},{b - trim:g}" for a, b in holds]
    return _write_lines(path, [header, *rows])


@pytest.mark.parametrize("header", ["begin,finish", "end,start", "start;end", ""])
def test_intervals_bad_header(sim, tmp_path, capsys, header):
    intervals = _intervals_file(tmp_path / "iv.csv", sim.truth["holds_s"], header=header)
    out = tmp_path / "o.json"
    expect_error(capsys, ["calibrate", sim.log, "-o", out, "--intervals", intervals], 2,
                 r"header 'start,end'", intervals, sim.log)
    assert not out.exists()


def test_intervals_bad_values(sim, tmp_path, capsys):
    intervals = _write_lines(tmp_path / "iv.csv", ["start,end", "10,5"])
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--intervals",
                          intervals], 2, r"start < end", intervals)
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--intervals",
                          tmp_path / "none.csv"], 2, r"does not exist")


def test_intervals_file_as_output_is_refused(sim, tmp_path, capsys):
    intervals = _intervals_file(tmp_path / "iv.csv", sim.truth["holds_s"])
    expect_error(capsys, ["calibrate", sim.log, "-o", intervals, "--intervals", intervals], 2,
                 r"not a fieldcal calibration|input", intervals)


def test_intervals_from_truth(sim, tmp_path, capsys):
    holds = sim.truth["holds_s"]
    intervals = _intervals_file(tmp_path / "iv.csv", holds)
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(sim.log), "-o", str(out), "--intervals", str(intervals)]) == 0
    used = calfile.read(out)["sensors"]["accel"]["intervals"]
    assert len(used) == len(holds)
    for (a, b), (start, end) in zip(holds, used, strict=True):
        assert a + 0.5 - 1e-9 <= start < end <= b - 0.5 + 1e-9
    _check_matches_truth(calfile.read(out), sim.truth)


# --- positive end-to-end ---------------------------------------------------------------------

def _check_matches_truth(doc: dict, truth: dict, tol: float = 3e-3) -> None:
    got = doc["sensors"]["accel"]["correction"]
    want = truth["accel"]["correction"]
    matrix, offset = np.array(got["matrix"]), np.array(got["offset"])
    true_matrix, true_offset = np.array(want["matrix"]), np.array(want["offset"])
    assert np.max(np.abs(matrix - true_matrix)) < tol * np.linalg.norm(true_matrix, 2)
    assert np.linalg.norm(offset - true_offset) < tol * np.linalg.norm(true_offset)
    assert matrix[0, 1] == 0 and matrix[2, 0] == 0 and matrix[2, 1] == 0  # SPEC zero pattern


def test_calibrate_recovers_truth(sim, tmp_path, capsys):
    before = _snapshot(sim.log)
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(sim.log), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "error" not in captured.err and f"wrote     {out}" in captured.out
    doc = calfile.read(out)
    accel = doc["sensors"]["accel"]
    assert doc["fieldcal"] == 1 and accel["reference_norm"] == pytest.approx(G)
    assert accel["quality"]["coverage"]["verdict"] == "good"
    assert accel["quality"]["coverage"]["poses"] == 14
    _check_matches_truth(doc, sim.truth)
    assert _listing(tmp_path) == {"cal.json"}  # the temporary file was renamed
    assert _snapshot(sim.log) == before


def test_calibrate_default_output_in_current_folder(sim, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run(["calibrate", str(sim.log), "-q"]) == 0
    assert capsys.readouterr().out == ""
    calfile.read(tmp_path / "log.cal.json")


def test_latitude_sets_reference_norm(sim, tmp_path):
    out = tmp_path / "cal.json"
    assert run(["calibrate", str(sim.log), "-o", str(out), "--latitude", "45", "-q"]) == 0
    norm = calfile.read(out)["sensors"]["accel"]["reference_norm"]
    assert norm == pytest.approx(9.80620, abs=2e-5)
    assert abs(norm - G) > 3e-4


def test_inspect_prints_coverage_and_writes_nothing(sim, capsys):
    before_files, before = _listing(sim.folder), _snapshot(sim.log, sim.cal)
    assert run(["inspect", str(sim.log), "--poses"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"coverage\s+good: 14 poses", out)
    assert "14 static poses" in out
    assert _listing(sim.folder) == before_files and _snapshot(sim.log, sim.cal) == before


def test_apply_calibrates_to_gravity(sim, tmp_path, capsys):
    before = _snapshot(sim.log, sim.cal)
    out = tmp_path / "corrected.csv"
    assert run(["apply", str(sim.cal), str(sim.log), "-o", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    raw = np.loadtxt(sim.log, delimiter=",", skiprows=1)
    text = out.read_text(encoding="utf-8")
    assert text.splitlines()[0] == sim.lines[0]
    fixed = np.loadtxt(out, delimiter=",", skiprows=1)
    assert fixed.shape == raw.shape
    np.testing.assert_array_equal(fixed[:, 0], raw[:, 0])
    from fieldcal.calibration import Calibration

    np.testing.assert_allclose(fixed[:, 4:7], Calibration.load(sim.cal).gyro.apply(raw[:, 4:7]),
                               rtol=1e-8, atol=1e-12)  # the gyro is calibrated too, rad/s
    t = raw[:, 0]
    rest = np.zeros(len(t), dtype=bool)
    for a, b in sim.truth["holds_s"]:
        rest |= (t >= a + 0.5) & (t <= b - 0.5)
    norms_raw = np.linalg.norm(raw[rest, 1:4], axis=1)
    norms = np.linalg.norm(fixed[rest, 1:4], axis=1)
    assert abs(np.median(norms_raw) - G) > 0.05  # the raw log is visibly off
    assert np.all(np.abs(norms - G) < 0.05)  # single samples: noise 0.01 m/s^2
    for a, b in sim.truth["holds_s"]:  # per pose, the mean is within 0.01
        pose = (t[rest] >= a) & (t[rest] <= b)
        assert abs(np.mean(norms[pose]) - G) < 0.01
    assert _snapshot(sim.log, sim.cal) == before


def test_simulate_writes_both_files(tmp_path, capsys):
    log, truth = tmp_path / "s.csv", tmp_path / "s.json"
    argv = ["simulate", "-o", str(log), "--truth", str(truth), "--poses", "faces", "--hold", "2",
            "--no-gyro", "--seed", "3"]
    assert run(argv) == 0
    assert "6 poses" in capsys.readouterr().out
    lines = log.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "t,ax,ay,az" and len(lines) > 6 * 2 * 100
    doc = json.loads(truth.read_text(encoding="utf-8"))
    assert len(doc["holds_s"]) == 6 and "correction" in doc["accel"]
    assert _listing(tmp_path) == {"s.csv", "s.json"}


def test_version(capsys):
    assert run(["--version"]) == 0
    assert __version__ in capsys.readouterr().out


def test_help_exits_zero(capsys):
    assert run(["calibrate", "--help"]) == 0
    assert "--intervals" in capsys.readouterr().out


# --- real subprocess through the console script ----------------------------------------------

FIELDCAL = shutil.which("fieldcal")
needs_script = pytest.mark.skipif(FIELDCAL is None, reason="fieldcal console script not on PATH")


def _script(*args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "FIELDCAL_DEBUG"}
    return subprocess.run([FIELDCAL, *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          timeout=60, env=env, check=False)


def _one_error_line(result: subprocess.CompletedProcess[str], match: str) -> None:
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert re.search(match, lines[0], re.IGNORECASE), lines[0]


@needs_script
def test_script_unknown_option(tmp_path):
    result = _script("calibrate", "--no-such-thing", "x.csv", cwd=tmp_path)
    assert result.returncode == 2
    _one_error_line(result, r"No such option")


@needs_script
def test_script_missing_file_and_binary(tmp_path):
    result = _script("calibrate", "absent.csv", cwd=tmp_path)
    assert result.returncode == 2
    _one_error_line(result, r"does not exist")
    binary = tmp_path / "b.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    result = _script("inspect", binary, cwd=tmp_path)
    assert result.returncode == 2
    _one_error_line(result, r"UTF-8|binary")
    assert _listing(tmp_path) == {"b.csv"}


@needs_script
def test_script_calibrate_and_refuse(sim, tmp_path):
    result = _script("calibrate", sim.log, "-o", "cal.json", "-q", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stderr == "" and result.stdout == ""
    _check_matches_truth(calfile.read(tmp_path / "cal.json"), sim.truth)
    result = _script("calibrate", sim.log, "-o", "cal.json", "--gravity", "3", "--overwrite",
                     cwd=tmp_path)
    assert result.returncode == 2
    _one_error_line(result, r"impossible")


@needs_script
def test_script_version():
    result = subprocess.run([FIELDCAL, "--version"], capture_output=True, text=True, timeout=60,
                            check=False)
    assert result.returncode == 0 and __version__ in result.stdout


def test_apply_refuses_an_existing_output_unless_told(sim, tmp_path, capsys):
    out = tmp_path / "mine.csv"
    out.write_text("precious\n", encoding="utf-8")
    expect_error(capsys, ["apply", sim.cal, sim.log, "-o", out], 2, r"already exists.*--overwrite",
                 sim.log, out)
    assert out.read_text(encoding="utf-8") == "precious\n"
    assert run(["apply", str(sim.cal), str(sim.log), "-o", str(out), "--overwrite"]) == 0
    assert out.read_text(encoding="utf-8").startswith("t,ax,ay,az")


def test_no_command_is_one_line(capsys):
    expect_error(capsys, [], 2, r"no command given")


def test_interval_outside_the_log_is_a_bad_argument(sim, tmp_path, capsys):
    intervals = _write_lines(tmp_path / "iv.csv", ["start,end", "5000,5010"])
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--intervals",
                          intervals], 2, r"reaches outside the log", sim.log)


def test_parse_error_names_the_line_and_shows_it(sim, tmp_path, capsys):
    log = _replace_row(sim, tmp_path / "bad.csv", 99, "0.99,1.0,abc,9.8,0,0,0")
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"line 100 is not numeric.*'0\.99,1\.0,abc", log)


def test_inspect_checks_the_log_against_the_recording_guide(tmp_path, capsys):
    log, _ = _simulate(tmp_path, "short", "--hold", "3", "--poses", "faces")
    capsys.readouterr()
    assert run(["inspect", str(log)]) == 0
    out = capsys.readouterr().out
    assert "hold each 5-20 s" in out
    assert "faces only" in out and "advice: hold the device with corner" in out
    clipped, _ = _simulate(tmp_path, "clipped", "--range", "9.7")
    capsys.readouterr()
    assert run(["inspect", str(clipped)]) == 0
    assert "range limit: use a range of at least" in capsys.readouterr().out


def test_simulate_never_replaces_a_file_unless_told(tmp_path, capsys):
    mine = tmp_path / "mine.csv"
    mine.write_text("precious\n", encoding="utf-8")
    expect_error(capsys, ["simulate", "-o", mine, "--truth", tmp_path / "t.json"], 2,
                 r"already exists.*--overwrite", mine)
    expect_error(capsys, ["simulate", "-o", tmp_path / "new.csv", "--truth", mine], 2,
                 r"already exists", mine)
    assert mine.read_text(encoding="utf-8") == "precious\n"
    assert run(["simulate", "-o", str(mine), "--truth", str(tmp_path / "t.json"),
                "--overwrite", "--hold", "2"]) == 0


def test_time_in_milliseconds_is_refused(sim, tmp_path, capsys):
    lines = sim.lines
    rows = [lines[0]] + [",".join([f"{1000 * float(line.split(',')[0]):.6g}",
                                   *line.split(",")[1:]]) for line in lines[1:]]
    log = _write_lines(tmp_path / "ms.csv", rows)
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"must be in seconds \(milliseconds\?", log)


def test_rate_with_a_time_column_is_refused(sim, tmp_path, capsys):
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--rate", "100"], 2,
                 r"has a time column t: --rate is only for logs without one", sim.log)


def test_given_intervals_skip_detection(sim, tmp_path, capsys):
    # A 20 s window finds no still 10 s hold; the given intervals need no judging.
    holds = sim.truth["holds_s"]
    intervals = _intervals_file(tmp_path / "iv.csv", holds)
    out = tmp_path / "o.json"
    assert run(["calibrate", str(sim.log), "-o", str(out), "--intervals", str(intervals),
                "--window", "20"]) == 0
    doc = calfile.read(out)["sensors"]["accel"]
    assert len(doc["intervals"]) == len(holds) and doc["intervals_unit"] == "s"


def test_gyro_in_deg_s(tmp_path, capsys):
    log, _ = _simulate(tmp_path, "creep", "--creep", "2")
    lines = log.read_text(encoding="utf-8").splitlines()
    degrees = _write_lines(tmp_path / "deg.csv", _scale_columns(lines, slice(4, 7), 180 / np.pi))
    capsys.readouterr()
    assert run(["inspect", str(log)]) == 0
    in_rad = capsys.readouterr().out
    assert run(["inspect", str(degrees), "--gyro-units", "deg/s"]) == 0
    in_deg = capsys.readouterr().out
    assert "gyro deg/s (as given; the data agree)" in in_deg
    assert "gyro rad/s (recognised)" in in_rad
    # The same detection, creep named at the same rate, once converted at the boundary.
    assert in_rad.split("\n", 2)[2] == in_deg.split("\n", 2)[2]
    assert "gyro shows turning at 1.5" in in_deg
    assert run(["inspect", str(degrees)]) == 0  # recognised without the option
    assert "gyro deg/s (recognised)" in capsys.readouterr().out
    assert run(["inspect", str(degrees), "--gyro-units", "rad/s"]) == 0
    out = capsys.readouterr().out
    assert "read as rad/s, but its data look like deg/s" in out and "--gyro-units" in out


def test_apply_and_calibrate_name_the_same_bad_line(sim, tmp_path, capsys):
    lines = sim.lines
    lines.insert(50, "")
    lines[120] = "1.0,2.0,oops,3.0,0,0,0"
    log = _write_lines(tmp_path / "bad.csv", lines)
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2, r"line 121 ", log)
    expect_error(capsys, ["apply", sim.cal, log, "-o", tmp_path / "o.csv"], 2, r"line 121 ", log)


def test_overlapping_intervals_are_refused(sim, tmp_path, capsys):
    holds = sim.truth["holds_s"]
    twice = _intervals_file(tmp_path / "iv.csv", holds + holds)
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--intervals", twice],
                 2, r"overlap: each sample may serve one pose only", sim.log)


def test_intervals_that_run_into_motion_are_refused(sim, tmp_path, capsys):
    long = [[a, b + 1.5] for a, b in sim.truth["holds_s"][:-1]]
    intervals = _intervals_file(tmp_path / "iv.csv", long)
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--intervals",
                          intervals], 3, r"is not still: its accel scatter", sim.log)


def test_raw_counts_of_any_size_keep_their_cross_validation(sim, tmp_path, capsys):
    log = _write_lines(tmp_path / "big.csv", _scale_columns(sim.lines, slice(1, 4), 1e6))
    out = tmp_path / "o.json"
    assert run(["calibrate", str(log), "-o", str(out), "-q"]) == 0
    quality = calfile.read(out)["sensors"]["accel"]["quality"]
    reference = calfile.read(sim.cal)["sensors"]["accel"]["quality"]
    assert quality["cross_validated"]["rms"] == pytest.approx(
        reference["cross_validated"]["rms"], rel=1e-3)


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_bad_accel_noise_is_refused(sim, tmp_path, capsys, value):
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--accel-noise",
                          value], 2, r"--accel-noise must be a noise level", sim.log)


def test_apply_refuses_a_calibration_for_another_unit(sim, tmp_path, capsys):
    example = Path(__file__).resolve().parents[1] / "examples" / "ck_acc_log" / "acc_log.csv"
    out = tmp_path / "g.cal.json"
    assert run(["calibrate", str(example), "-o", str(out), "-q"]) == 0
    expect_error(capsys, ["apply", out, sim.log, "-o", tmp_path / "o.csv"], 2,
                 r"is for another sensor, range or unit", sim.log)
    assert not (tmp_path / "o.csv").exists()


def test_apply_refuses_a_matrix_outside_the_convention(sim, tmp_path, capsys):
    doc = json.loads(sim.cal.read_text(encoding="utf-8"))
    doc["sensors"]["accel"]["correction"]["matrix"][0][1] = 0.01
    cal = tmp_path / "full.cal.json"
    cal.write_text(json.dumps(doc), encoding="utf-8")
    expect_error(capsys, ["apply", cal, sim.log, "-o", tmp_path / "o.csv"], 2,
                 r"full.cal.json: .*zero pattern.*fieldcal's convention", sim.log)


@pytest.mark.parametrize("columns, match", [
    ("ax=ax,ay=ax,az=az", r"several names to the column ax"),
    ("t=t,t=t", r"names t twice"),
])
def test_bad_column_maps_are_refused(sim, tmp_path, capsys, columns, match):
    expect_error(capsys, ["calibrate", sim.log, "-o", tmp_path / "o.json", "--columns",
                          columns], 2, match, sim.log)


def test_logs_too_short_to_judge_are_unusable(sim, tmp_path, capsys):
    two = _write_lines(tmp_path / "two.csv", sim.lines[:3])
    expect_error(capsys, ["calibrate", two, "-o", tmp_path / "o.json"], 2,
                 r"shorter than one detection window", two)


def test_absurd_values_are_one_line(sim, tmp_path, capsys):
    log = _write_lines(tmp_path / "huge.csv", _scale_columns(sim.lines, slice(1, 4), 1e200))
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"line 2 has a value beyond", log)


def test_an_untimed_continuous_log_asks_for_its_rate(sim, tmp_path, capsys):
    # Issue 16: a continuous recording without its time is unusable input (its rate is missing),
    # not a refused calibration.
    rows = [",".join(line.split(",")[1:]) for line in sim.lines]
    rows[0] = "ax,ay,az,gx,gy,gz"
    log = _write_lines(tmp_path / "untimed.csv", rows)
    expect_error(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], 2,
                 r"no time column and looks like a continuous recording.*--rate", log)


def test_poses_that_disagree_beyond_their_noise_are_warned_about(sim, tmp_path, capsys):
    rows = [sim.lines[0]]
    for line in sim.lines[1:]:
        fields = line.split(",")
        if float(fields[0]) > 80:  # the sensor's gain changed half way: not one linear model
            fields[1:4] = [f"{1.01 * float(v):.9g}" for v in fields[1:4]]
        rows.append(",".join(fields))
    log = _write_lines(tmp_path / "gain.csv", rows)
    assert run(["calibrate", str(log), "-o", str(tmp_path / "o.json"), "-q"]) == 0
    assert "beyond their noise (Birge ratio)" in capsys.readouterr().err


def test_the_command_line_spells_every_option_the_core_may_suggest():
    from fieldcal.cli import CLI_OPTIONS, cli
    from fieldcal.errors import API_OPTIONS
    from fieldcal.simulate import POSE_SETS

    assert set(CLI_OPTIONS) == set(API_OPTIONS)
    flags = {opt for command in cli.commands.values() for param in command.params
             for opt in param.opts + param.secondary_opts}
    assert {spelling.split()[0] for spelling in CLI_OPTIONS.values()} <= flags
    poses = next(p for p in cli.commands["simulate"].params if p.name == "poses")
    assert tuple(poses.type.choices) == POSE_SETS
