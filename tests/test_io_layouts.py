"""The logs people have, read as they are: each layout, written by the test from one simulated
recording, calibrates exactly as the same numbers in the canonical CSV (t,ax,ay,az,...)."""

from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from conftest import calibrate_log

from fieldcal.cli import run
from fieldcal.errors import FormatError, InputError, render
from fieldcal.io import csv, formats
from fieldcal.io.columns import spelling

CANONICAL = ["t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"]
ACCEL, ACCEL_GYRO, ALL = (0, 1, 2, 3), tuple(range(7)), tuple(range(10))
ACCEL_MAG = (0, 1, 2, 3, 7, 8, 9)


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> list[list[str]]:
    """A simulated accel + gyro + mag recording, as the decimal text of its canonical CSV."""
    folder = tmp_path_factory.mktemp("sim")
    log = folder / "sim.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "truth.json"), "--mag",
                "--hold", "4"]) == 0
    lines = log.read_text(encoding="utf-8").splitlines()
    assert lines[0].split(",") == CANONICAL
    return [line.split(",") for line in lines[1:]]


@pytest.fixture(scope="module")
def rows_g_dps(tmp_path_factory) -> list[list[str]]:
    """An accel (g) + gyro (deg/s) recording's canonical CSV text."""
    folder = tmp_path_factory.mktemp("sim_g")
    log = folder / "sim.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "truth.json"), "--units",
                "g", "--gyro-units", "deg/s", "--hold", "4"]) == 0
    return [line.split(",") for line in log.read_text(encoding="utf-8").splitlines()[1:]]


def write(path: Path, header: str | None, rows: list[list[str]], columns: tuple[int, ...],
          sep: str = ",", before: tuple[str, ...] = (), time_scale: int = 1) -> Path:
    """Write ``columns`` of ``rows`` (their exact text) under ``header`` (None: no header),
    after the lines ``before``; the time column multiplied by ``time_scale`` exactly."""
    def field(row: list[str], index: int) -> str:
        if index == 0 and time_scale != 1:
            return str(Decimal(row[0]) * time_scale)
        return row[index]

    lines = [*before, *([header] if header is not None else [])]
    lines += [sep.join(field(row, i) for i in columns) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def calibrated(log: Path, capsys, *options: str) -> tuple[str, dict]:
    """The summary and the corrections (triad -> correction and units) of a calibration
    that must succeed."""
    status, out, err, doc = calibrate_log(log, capsys, *options)
    assert status == 0, err
    assert doc is not None
    return out, {name: (sensor["correction"], sensor["units"])
                 for name, sensor in doc["sensors"].items()}


@pytest.fixture(scope="module")
def references() -> dict:
    return {}


def reference(tmp_path: Path, rows, columns: tuple[int, ...], capsys, references: dict,
              *options: str) -> dict:
    """The corrections of the same numbers in the canonical CSV (computed once per layout)."""
    key = (id(rows), columns, options)
    if key not in references:
        log = write(tmp_path / "canonical.csv", ",".join(CANONICAL[i] for i in columns), rows,
                    columns)
        references[key] = calibrated(log, capsys, *options)[1]
    return references[key]


def notes(recording) -> tuple[str, ...]:
    """A recording's notes as the Python API spells them."""
    return tuple(map(render, recording.notes))


def read_lines(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("read ")]


def error_line(capsys, args: list[str]) -> str:
    capsys.readouterr()
    assert run(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


# -- imu_tk's layout: headerless t x y z, one sensor per file, named .mat -------------------

def test_imu_tk_accelerometer_file_calibrates_as_its_csv(tmp_path, rows, capsys, references):
    acc = write(tmp_path / "acc.mat", None, [[f"  {v}" for v in r] for r in rows], ACCEL, "   ")
    gyro = write(tmp_path / "gyro.mat", None, rows, (0, 4, 5, 6), " ")
    assert formats.detect(acc) == "CSV"  # text, whatever its extension
    out, got = calibrated(acc, capsys)
    assert got == reference(tmp_path, rows, ACCEL, capsys, references)
    assert read_lines(out) == ["read      no header: the 4 columns read as t, ax, ay, az "
                               "(another triad: --sensors gyro or mag)"]
    # The gyro's file, read as the gyro: the same samples as the canonical CSV's.
    recording = csv.read_as(gyro, "gyro")
    assert recording.triads == ("gyro",) and recording.time == "column"
    want = np.array([[float(r[i]) for i in (0, 4, 5, 6)] for r in rows])
    chunk = next(recording.chunks(len(rows)))
    assert np.array_equal(np.column_stack([chunk.t, chunk.triads["gyro"]]), want)


@pytest.mark.parametrize("sep", [" ", "\t", ",", ";"])
def test_a_headerless_file_of_t_and_one_triad_is_read_as_the_named_triad(tmp_path, rows, sep):
    path = write(tmp_path / "mag.txt", None, rows[:50], (0, 7, 8, 9), sep)
    recording = csv.read(path, headerless="mag")
    assert recording.triads == ("mag",) and recording.time == "column"
    assert recording.notes == ("no header: the 4 columns read as t, mx, my, mz",)
    chunk = next(recording.chunks())
    assert np.array_equal(chunk.triads["mag"], [[float(r[i]) for i in (7, 8, 9)]
                                                for r in rows[:50]])
    assert csv.read(path).triads == ("accel",)  # unnamed: the accelerometer


@pytest.mark.parametrize("columns", [ACCEL_GYRO, ALL], ids=["7 columns", "10 columns"])
def test_headerless_files_of_every_triad_calibrate_as_their_csv(tmp_path, rows, capsys,
                                                                references, columns):
    log = write(tmp_path / "imu.txt", None, rows, columns, " ")
    out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows, columns, capsys, references)
    names = ", ".join(CANONICAL[i] for i in columns)
    assert read_lines(out) == [f"read      no header: the {len(columns)} columns read as {names}"]


def test_comment_lines_before_headerless_data_are_skipped(tmp_path, rows):
    path = write(tmp_path / "acc.txt", None, rows[:20], ACCEL, " ",
                 before=("# imu_tk export", "# rate 100 Hz"))
    recording = csv.read(path)
    assert notes(recording) == ("no header: the 4 columns read as t, ax, ay, az (another triad: "
                               "sensors=(...) gyro or mag)",
                               "skipped 2 comment lines before the data")
    assert len(next(recording.chunks()).t) == 20


def test_read_as_refuses_a_file_without_that_triad(tmp_path, rows):
    path = write(tmp_path / "acc.csv", "t,ax,ay,az", rows[:5], ACCEL)
    with pytest.raises(FormatError) as err:
        csv.read_as(path, "gyro")
    assert str(err.value) == (f"{path} holds no gyro (it holds accel): give the gyro's file, "
                              "or name its columns gx, gy, gz.")


def test_a_header_of_bare_axes_reads_as_the_named_triad(tmp_path, rows):
    path = write(tmp_path / "gyro.csv", "time,x,y,z", rows[:5], (0, 4, 5, 6))
    recording = csv.read_as(path, "gyro")
    assert recording.triads == ("gyro",) and notes(recording) == (
        "the columns x, y, z read as the gyro",)
    default = csv.read(path)
    assert default.triads == ("accel",) and notes(default) == (
        "the columns x, y, z read as the accel (another triad: sensors=(...) gyro or mag)",)
    untimed = write(tmp_path / "mag.csv", "x,y,z", rows[:5], (7, 8, 9))
    with pytest.raises(FormatError) as err:
        csv.read(untimed)
    assert render(str(err.value)) == (f"{untimed}: its columns x, y, z could be any sensor; name "
                                      "it with sensors=(...) mag (or accel), or name them "
                                      "mx,my,mz.")
    assert csv.read(untimed, headerless="mag").triads == ("mag",)


# -- a header after '#' ---------------------------------------------------------------------

@pytest.mark.parametrize(("header", "sep"), [("# t ax ay az gx gy gz", " "),
                                             ("#t,ax,ay,az,gx,gy,gz", ","),
                                             ("#\tt\tax\tay\taz\tgx\tgy\tgz", "\t")])
def test_a_header_after_a_hash_calibrates_as_its_csv(tmp_path, rows, capsys, references,
                                                     header, sep):
    log = write(tmp_path / "hash.txt", header, rows, ACCEL_GYRO, sep,
                before=("# logger v2", "# rate 100 Hz"))
    out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows, ACCEL_GYRO, capsys, references)
    assert read_lines(out) == ["read      skipped 2 preamble lines before the header"]


@pytest.mark.parametrize(("mark", "sep"), [("%", " "), ("%", ","), ("//", " "), ("//", "\t")])
def test_a_header_after_a_matlab_or_c_comment_calibrates_as_its_csv(tmp_path, rows, capsys,
                                                                    references, mark, sep):
    # Issue 16: MATLAB's '%' and C's '//' mark a header (and preamble) as '#' does.
    header = f"{mark} " + sep.join(CANONICAL[i] for i in ACCEL_GYRO)
    log = write(tmp_path / "comment.txt", header, rows, ACCEL_GYRO, sep,
                before=(f"{mark} logger v2", f"{mark} rate 100 Hz"))
    out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows, ACCEL_GYRO, capsys, references)
    assert read_lines(out) == ["read      skipped 2 preamble lines before the header"]


def test_a_percent_before_a_name_is_rostopics_time_column_not_a_comment(tmp_path, rows):
    path = write(tmp_path / "ros.csv", "%time,ax,ay,az", rows[:10], ACCEL, time_scale=10**9)
    recording = csv.read(path)
    assert notes(recording) == ("time column %time in ns, from its name: divided by 1e+09 to "
                                "seconds",)
    assert np.allclose(next(recording.chunks()).t, [float(r[0]) for r in rows[:10]])


def test_a_hash_preamble_states_the_rate_of_a_log_without_time(tmp_path, rows):
    path = write(tmp_path / "untimed.csv", "# ax ay az", rows[:10], (1, 2, 3), " ",
                 before=("# logger v2", "# rate 100 Hz"))
    recording = csv.read(path)
    assert recording.rate_hz == 100.0 and recording.time == "rate"
    assert recording.notes[-1] == "sample rate 100 Hz from the preamble line '# rate 100 Hz'"


def test_euroc_style_header_with_units_and_ns_time_calibrates_as_its_csv(
        tmp_path, rows, capsys, references):
    header = ("#timestamp [ns],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2],"
              "w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1]")
    log = write(tmp_path / "data.csv", header, rows, ACCEL_GYRO, time_scale=10**9)
    out, got = calibrated(log, capsys)
    want = reference(tmp_path, rows, ACCEL_GYRO, capsys, references)
    assert _close(got, want)
    assert read_lines(out) == [
        "read      time column timestamp [ns] in ns, from its name: divided by 1e+09 to seconds",
        "read      accel unit m/s^2, from the column names (a_RS_S_x [m s^-2], a_RS_S_y [m s^-2], "
        "a_RS_S_z [m s^-2])",
        "read      gyro unit rad/s, from the column names (w_RS_S_x [rad s^-1], w_RS_S_y [rad "
        "s^-1], w_RS_S_z [rad s^-1])"]


def _close(got: dict, want: dict, rtol: float = 1e-12) -> bool:
    """The same triads and units, corrections equal to ``rtol`` (time divided by 10^k is
    rounded once more than time written in seconds)."""
    if got.keys() != want.keys():
        return False
    for name, (correction, units) in got.items():
        if units != want[name][1]:
            return False
        for key in ("matrix", "offset"):
            a, b = np.asarray(correction[key]), np.asarray(want[name][0][key])
            if not np.allclose(a, b, rtol=rtol, atol=rtol * np.abs(b).max()):
                return False
    return True


# -- other spellings --------------------------------------------------------------------------

SPELLINGS = [
    "time,AccX,AccY,AccZ,GyrX,GyrY,GyrZ,MagX,MagY,MagZ",
    "timestamp,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z,mag_x,mag_y,mag_z",
    "Time (s),accel_x,accel_y,accel_z,gyr_x,gyr_y,gyr_z,Mx,My,Mz",
    "seconds,ACC_X,ACC_Y,ACC_Z,Gx,Gy,Gz,magnetic_field.x,magnetic_field.y,magnetic_field.z",
    "time_s,imu.linear_acceleration.x,imu.linear_acceleration.y,imu.linear_acceleration.z,"
    "imu.angular_velocity.x,imu.angular_velocity.y,imu.angular_velocity.z,"
    "field.magnetic_field.x,field.magnetic_field.y,field.magnetic_field.z",
    "t,AccelerometerX,AccelerometerY,AccelerometerZ,accX,accY,accZ,compass_x,compass_y,compass_z",
]


@pytest.mark.parametrize("header", SPELLINGS, ids=[h.split(",")[1] for h in SPELLINGS])
def test_common_spellings_calibrate_as_the_canonical_csv(tmp_path, rows, capsys, references,
                                                         header):
    if header.startswith("t,Accelerometer"):  # accX is the gyro's column here: mapped
        log = write(tmp_path / "log.csv", header, rows, ALL)
        out, got = calibrated(log, capsys, "--columns", "gx=accX,gy=accY,gz=accZ")
    else:
        log = write(tmp_path / "log.csv", header, rows, ALL)
        out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows, ALL, capsys, references)
    assert read_lines(out) == []


def test_accel_and_mag_in_other_spellings_are_both_calibrated(tmp_path, rows, capsys,
                                                              references):
    # The case: the accelerometer is never dropped.
    log = write(tmp_path / "accmag.csv", "t,AccX,AccY,AccZ,MagX,MagY,MagZ", rows, ACCEL_MAG)
    out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows, ACCEL_MAG, capsys, references)
    assert "verdict   accel good" in out and "verdict   mag good" in out


def test_units_from_the_names_are_those_given_by_option(tmp_path, rows_g_dps, capsys,
                                                        references):
    log = write(tmp_path / "log.csv", "t,ax_g,ay_g,az_g,gx_dps,gy_dps,gz_dps", rows_g_dps,
                ACCEL_GYRO)
    out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows_g_dps, ACCEL_GYRO, capsys, references,
                            "--accel-units", "g", "--gyro-units", "deg/s")
    assert read_lines(out) == [
        "read      accel unit g, from the column names (ax_g, ay_g, az_g)",
        "read      gyro unit deg/s, from the column names (gx_dps, gy_dps, gz_dps)"]
    assert "accel units g" in out


def test_a_unit_given_by_option_wins_over_the_names(tmp_path, rows, capsys, references):
    log = write(tmp_path / "log.csv", "t,ax_g,ay_g,az_g", rows, ACCEL)
    out, got = calibrated(log, capsys, "--accel-units", "m/s^2")
    assert got == reference(tmp_path, rows, ACCEL, capsys, references)
    assert read_lines(out) == ["read      accel unit m/s^2, as given (--accel-units), not g as "
                               "the column names say (ax_g, ay_g, az_g)"]


def test_a_magnetometer_unit_in_its_names(tmp_path, rows, capsys, references):
    log = write(tmp_path / "log.csv", "t,ax,ay,az,mag_x_uT,mag_y_uT,mag_z_uT", rows, ACCEL_MAG)
    out, got = calibrated(log, capsys)
    assert got == reference(tmp_path, rows, ACCEL_MAG, capsys, references, "--mag-units", "uT")
    assert read_lines(out) == ["read      mag unit uT, from the column names (mag_x_uT, "
                               "mag_y_uT, mag_z_uT)"]


@pytest.mark.parametrize(("name", "scale", "unit"), [("t_ms", 10**3, "ms"),
                                                     ("time_us", 10**6, "µs"),
                                                     ("timestamp_ns", 10**9, "ns"),
                                                     ("TimeUS", 10**6, "µs")])
def test_a_time_column_in_ms_us_or_ns_by_name_is_converted(tmp_path, rows, capsys, references,
                                                           name, scale, unit):
    log = write(tmp_path / "log.csv", f"{name},ax,ay,az,gx,gy,gz", rows, ACCEL_GYRO,
                time_scale=scale)
    out, got = calibrated(log, capsys)
    assert _close(got, reference(tmp_path, rows, ACCEL_GYRO, capsys, references))
    assert read_lines(out) == [f"read      time column {name} in {unit}, from its name: "
                               f"divided by {float(scale):g} to seconds"]


@pytest.mark.parametrize(("name", "canonical", "unit"), [
    # docs/input.md's examples, each spelling and unit it lists
    ("AccX", "ax", None), ("acc_x", "ax", None), ("accel_x", "ax", None), ("Ax", "ax", None),
    ("ACC_X", "ax", None), ("accX", "ax", None), ("AccelerometerX", "ax", None),
    ("Acceleration x (m/s^2)", "ax", "m/s^2"), ("imu.linear_acceleration.x", "ax", None),
    ("GyrY", "gy", None), ("gyro_y", "gy", None), ("gyr_y", "gy", None), ("Gy", "gy", None),
    ("wz", "gz", None), ("imu.angular_velocity.z", "gz", None), ("MagX", "mx", None),
    ("mag_x", "mx", None), ("Mx", "mx", None), ("magnetic_field.x", "mx", None),
    ("field.magnetic_field.x", "mx", None), ("compass_z", "mz", None),
    ("ax_G", "ax", "g"), ("ax (g)", "ax", "g"), ("ax_ms2", "ax", "m/s^2"),
    ("ax_mps2", "ax", "m/s^2"), ("a_RS_S_x [m s^-2]", "ax", "m/s^2"), ("ax_mg", "ax", "mg"),
    ("ax_counts", "ax", "counts"), ("ax_lsb", "ax", "counts"), ("ax_adc", "ax", "counts"),
    ("gx_dps", "gx", "deg/s"), ("gx_degps", "gx", "deg/s"), ("gx_deg_s", "gx", "deg/s"),
    ("gx (deg/s)", "gx", "deg/s"), ("gx (°/s)", "gx", "deg/s"), ("gx_rads", "gx", "rad/s"),
    ("gx_rad_s", "gx", "rad/s"), ("gx_radps", "gx", "rad/s"), ("gx (rad/s)", "gx", "rad/s"),
    ("w_RS_S_x [rad s^-1]", "gx", "rad/s"), ("gx_lsb", "gx", "counts"),
    ("mx_uT", "mx", "uT"), ("mx (µT)", "mx", "uT"), ("mx_G", "mx", "gauss"),
    ("mx_gauss", "mx", "gauss"), ("mx_Gs", "mx", "gauss"), ("mx_mG", "mx", "mG"),
    ("mx_mgauss", "mx", "mG"), ("mx_nT", "mx", "nT"), ("mx_counts", "mx", "counts"),
    ("time", "t", None), ("timestamp", "t", None), ("time_stamp", "t", None), ("ts", "t", None),
    ("seconds", "t", None), ("elapsed_time", "t", None), ("time_s", "t", 1.0),
    ("Time (s)", "t", 1.0), ("t_sec", "t", 1.0), ("t_ms", "t", 1e3), ("t_msec", "t", 1e3),
    ("time_us", "t", 1e6), ("time_usec", "t", 1e6), ("TimeUS", "t", 1e6),
    ("timestamp_ns", "t", 1e9), ("t_nsec", "t", 1e9), ("timestamp [ns]", "t", 1e9),
    ("%time", "t", 1e9),
])
def test_the_documented_spellings(name, canonical, unit):
    spelled = spelling(name)
    assert spelled is not None and (spelled.canonical, spelled.unit) == (canonical, unit)


@pytest.mark.parametrize("name", ["temp", "status", "max", "field.orientation.x", "x", "acc_x2",
                                  "acc_x_raw", "gyro_temp", "seconds_elapsed", "n" * 200])
def test_names_that_are_no_spelling(name):
    assert spelling(name) is None


def test_g_is_gravity_on_an_accelerometer_and_gauss_on_a_magnetometer():
    assert spelling("ax_G").unit == spelling("Ax (g)").unit == "g"
    assert spelling("mx_G").unit == spelling("mag_x_gauss").unit == "gauss"
    assert spelling("mx_mG").unit == spelling("mx_mg").unit == "mG"
    assert spelling("acc_x_mg").unit == "mg"
    assert spelling("gx_g") is None  # no gyro unit: not a spelling fieldcal knows


def test_an_accelerometer_in_milli_g_is_read_as_counts(tmp_path, rows):
    path = write(tmp_path / "log.csv", "t,ax_mg,ay_mg,az_mg", rows[:5], ACCEL)
    recording = csv.read(path)
    assert recording.units["accel"] == "counts"
    assert notes(recording) == ("accel unit mg (milli-g), read as counts (the calibration finds "
                               "the scale), from the column names (ax_mg, ay_mg, az_mg)",)


# -- ambiguity, unread columns, long names ----------------------------------------------------

def test_two_columns_spelling_one_axis_are_refused_with_the_choice(tmp_path, rows, capsys):
    log = write(tmp_path / "log.csv", "t,acc_x,acc_y,acc_z,accel_x,accel_y,accel_z", rows[:10],
                (0, 1, 2, 3, 1, 2, 3))
    assert error_line(capsys, ["calibrate", str(log), "-o", str(tmp_path / "o.json")]) == (
        f"error: {log}: the columns acc_x and accel_x both read as ax: choose one with "
        "--columns ax=acc_x,ay=acc_y,az=acc_z.")
    # The canonical name wins over a spelling, as it always did.
    both = write(tmp_path / "both.csv", "t,ax,ay,az,acc_x,acc_y,acc_z", rows[:10],
                 (0, 1, 2, 3, 1, 2, 3))
    assert csv.read(both).triads == ("accel",)


def test_two_time_columns_are_refused(tmp_path, rows, capsys):
    log = write(tmp_path / "log.csv", "time,timestamp,ax,ay,az", rows[:10], (0, 0, 1, 2, 3))
    assert error_line(capsys, ["calibrate", str(log), "-o", str(tmp_path / "o.json")]) == (
        f"error: {log}: the columns time and timestamp both read as t: choose one with "
        "--columns t=time.")


def test_numeric_columns_not_read_are_named_with_the_option(tmp_path, rows, capsys):
    # (A column temp is the sensor's temperature, read: tests/test_thermal.py.)
    log = write(tmp_path / "log.csv", "t,ax,ay,az,seq,n", rows, (0, 1, 2, 3, 4, 5))
    out, _ = calibrated(log, capsys)
    assert read_lines(out) == ["read      columns not read: seq, n (to read one, map it with "
                               "--columns, such as gx=seq)"]


def test_columns_that_look_like_a_triad_are_named(tmp_path, rows, capsys):
    log = write(tmp_path / "log.csv", "t,ax,ay,az,foo_x,foo_y,foo_z", rows, (0, 1, 2, 3, 4, 5, 6))
    out, _ = calibrated(log, capsys)
    assert read_lines(out) == ["read      columns not read: foo_x, foo_y, foo_z (foo_x, foo_y, "
                               "foo_z look like a triad: --columns gx=foo_x,gy=foo_y,gz=foo_z "
                               "reads it as the gyro)"]


def test_an_incomplete_triad_is_named(tmp_path, rows):
    path = write(tmp_path / "log.csv", "t,ax,ay,az,MagX,MagY", rows[:5], (0, 1, 2, 3, 7, 8))
    assert notes(csv.read(path)) == (
        "columns not read: MagX, MagY (MagX and MagY read as mx, my, but no column reads as "
        "mz: map the mag with columns={...} mx=NAME,my=NAME,mz=NAME)",)


def test_many_unread_columns_make_one_short_note(tmp_path):
    extra = [f"c{i}" for i in range(30)]
    path = tmp_path / "log.csv"
    path.write_text(",".join(["t", "ax", "ay", "az", *extra]) + "\n"
                    + ",".join(["0"] * 34) + "\n", encoding="utf-8")
    (note,) = notes(csv.read(path))
    assert note == ("columns not read: c0, c1, c2, c3, c4, c5, c6, c7, ... (30 in all) (to read "
                    "one, map it with columns={...}, such as gx=c0)")


def test_no_triad_but_one_that_looks_like_it(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("t,acc1_x,acc1_y,acc1_z\n0,1,2,3\n", encoding="utf-8")
    assert error_line(capsys, ["calibrate", str(log), "-o", str(tmp_path / "o.json")]) == (
        f"error: {log} has no complete sensor triad (ax,ay,az / gx,gy,gz / mx,my,mz); its header "
        "is: t, acc1_x, acc1_y, acc1_z. Rename the columns or map them with --columns "
        "ax=NAME,... (acc1_x, acc1_y, acc1_z look like one: --columns "
        "ax=acc1_x,ay=acc1_y,az=acc1_z reads it as the accel)")


@pytest.mark.parametrize("case", ["header", "columns", "duplicate"])
def test_a_huge_column_name_gives_a_short_message(tmp_path, capsys, case):
    huge = "n" * (60_000 if case != "duplicate" else 30_000)  # a line holds 65 536 at most
    log = tmp_path / "log.csv"
    header = {"header": f"t,{huge},b", "columns": "t,ax,ay,az",
              "duplicate": f"t,ax,ay,az,{huge},{huge}"}[case]
    log.write_text(header + "\n" + ",".join(["0"] * len(header.split(","))) + "\n",
                   encoding="utf-8")
    args = ["calibrate", str(log), "-o", str(tmp_path / "o.json")]
    if case == "columns":
        args += ["--columns", f"gx={huge},gy=a,gz=b"]
    line = error_line(capsys, args)
    assert len(line) < 400, line[:400]
    assert "n" * 30 + "..." in line


# -- the same names in a table format ---------------------------------------------------------

def test_a_parquet_file_reads_the_same_spellings(tmp_path, rows):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    names = ["Time (s)", "AccX", "AccY", "AccZ", "gyro_x", "gyro_y", "gyro_z"]
    data = np.array([[float(r[i]) for i in ACCEL_GYRO] for r in rows])
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({n: data[:, i] for i, n in enumerate(names)}), path)
    recording = formats.read(path)
    assert recording.triads == ("accel", "gyro") and recording.time == "column"
    chunk = next(recording.chunks(len(rows)))
    assert np.array_equal(np.column_stack([chunk.t, chunk.triads["accel"],
                                           chunk.triads["gyro"]]), data)
    pq.write_table(pa.table({"acc_x": data[:, 1], "accel_x": data[:, 1], "acc_y": data[:, 2],
                             "acc_z": data[:, 3]}), path)
    with pytest.raises(InputError) as err:
        formats.read(path)
    assert str(err.value) == (f"{path}: the columns acc_x and accel_x both read as ax: choose "
                              "one with columns={...} ax=acc_x,ay=acc_y,az=acc_z.")
    # Issue 16: a time column named in ms is divided into seconds, as in a CSV (it was refused).
    pq.write_table(pa.table({"t_ms": data[:, 0] * 1e3, "ax": data[:, 1], "ay": data[:, 2],
                             "az": data[:, 3]}), path)
    recording = formats.read(path)
    assert np.allclose(next(recording.chunks(len(rows))).t, data[:, 0], rtol=1e-15, atol=0)
    assert notes(recording) == ("time column t_ms in ms, from its name: divided by 1000 to "
                                "seconds",)


def _table_file(path: Path, header: str, rows: list[list[str]], columns: tuple[int, ...],
                time_scale: int = 1) -> Path:
    """``write``'s numbers as a Parquet (.parquet), Feather (.feather) or HDF5 (.h5, one 1-D
    dataset a column) file: each column the float of its CSV text, the time multiplied by
    ``time_scale`` exactly first."""
    values = {name: [float(Decimal(row[i]) * (time_scale if i == 0 else 1)) for row in rows]
              for name, i in zip(header.split(","), columns, strict=True)}
    if path.suffix == ".h5":
        with pytest.importorskip("h5py").File(path, "w") as file:
            for name, column in values.items():
                file[name] = np.array(column)
        return path
    pa = pytest.importorskip("pyarrow")
    if path.suffix == ".parquet":
        pytest.importorskip("pyarrow.parquet").write_table(pa.table(values), path)
    else:
        pytest.importorskip("pyarrow.feather").write_feather(pa.table(values), path)
    return path


@pytest.mark.parametrize("suffix", [".parquet", ".feather", ".h5"])
def test_a_table_with_units_in_its_names_calibrates_as_its_csv(tmp_path, rows_g_dps, capsys,
                                                               suffix):
    # Issue 16: the time in ms and the triads' units are read from a table's names as a CSV's.
    header = "t_ms,ax_g,ay_g,az_g,gx_dps,gy_dps,gz_dps"
    log = write(tmp_path / "log.csv", header, rows_g_dps, ACCEL_GYRO, time_scale=1000)
    csv_out, want = calibrated(log, capsys)
    table = _table_file(tmp_path / f"log{suffix}", header, rows_g_dps, ACCEL_GYRO, 1000)
    out, got = calibrated(table, capsys)
    assert _close(got, want) and got["accel"][1]["raw"] == "g"
    assert got["gyro"][1]["raw"] == "deg/s"
    assert read_lines(out) == read_lines(csv_out) == [
        "read      time column t_ms in ms, from its name: divided by 1000 to seconds",
        "read      accel unit g, from the column names (ax_g, ay_g, az_g)",
        "read      gyro unit deg/s, from the column names (gx_dps, gy_dps, gz_dps)"]


def test_a_unit_given_by_option_wins_over_a_tables_names(tmp_path, rows, capsys, references):
    table = _table_file(tmp_path / "log.parquet", "t,ax_g,ay_g,az_g", rows, ACCEL)
    out, got = calibrated(table, capsys, "--accel-units", "m/s^2")
    assert _close(got, reference(tmp_path, rows, ACCEL, capsys, references))
    assert read_lines(out) == ["read      accel unit m/s^2, as given (--accel-units), not g as "
                               "the column names say (ax_g, ay_g, az_g)"]


# -- one recording, every layout: one calibration, one applied output ------------------------

def test_one_recording_in_every_layout_gives_one_calibration_and_one_output(tmp_path, rows,
                                                                            capsys, references):
    """The same numbers as the canonical CSV, spelled names, a header after #, headerless, one
    file per sensor and Parquet: the same corrections, and apply (with no option, reading as
    the calibration records) writes the same calibrated samples."""
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    canonical = write(tmp_path / "canonical.csv", ",".join(CANONICAL), rows, ALL)
    want = calibrated(canonical, capsys)[1]
    assert want == reference(tmp_path, rows, ALL, capsys, references)
    parquet = tmp_path / "log.parquet"
    data = np.array([[float(r[i]) for i in ALL] for r in rows])
    pq.write_table(pa.table({name: data[:, i] for i, name in enumerate(
        ["time", "AccX", "AccY", "AccZ", "gyro_x", "gyro_y", "gyro_z", "mag_x", "mag_y",
         "mag_z"])}), parquet)
    layouts = {
        "spelled": [write(tmp_path / "spelled.csv", SPELLINGS[0], rows, ALL)],
        "hash": [write(tmp_path / "hash.txt", "# " + " ".join(CANONICAL), rows, ALL, " ")],
        "headerless": [write(tmp_path / "headerless.txt", None, rows, ALL, "\t")],
        "files": [write(tmp_path / "acc.mat", None, rows, ACCEL, " "),
                  "--gyro", write(tmp_path / "gyro.mat", None, rows, (0, 4, 5, 6), " "),
                  "--mag", write(tmp_path / "mag.mat", None, rows, (0, 7, 8, 9), " ")],
        "parquet": [parquet],
    }
    applied = tmp_path / "canonical.out.csv"
    assert run(["apply", str(canonical.with_suffix(".cal.json")), str(canonical), "-o",
                str(applied)]) == 0
    expected = applied.read_text(encoding="utf-8")
    for name, (log, *options) in layouts.items():
        assert calibrated(log, capsys, *map(str, options))[1] == want, name
        out = tmp_path / f"{name}.out.csv"
        capsys.readouterr()
        assert run(["apply", str(log.with_suffix(".cal.json")), str(log), *map(str, options),
                    "-o", str(out)]) == 0, capsys.readouterr().err
        assert out.read_text(encoding="utf-8") == expected, name
        assert capsys.readouterr().err == "", name
