"""Format detection from content, dispatch, and apply's CSV or Parquet output."""

import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from fieldcal import api, simulate
from fieldcal.apply import apply, format_rows
from fieldcal.errors import FormatError, InputError
from fieldcal.io import formats
from fieldcal.recording import Recording

HEADS = {
    "ROS 1 bag": b"#ROSBAG V2.0\nE\x00\x00\x00",
    "MCAP": b"\x89MCAP0\r\n\x01\x02",
    "ULog": b"ULog\x01\x12\x35\x01\x00",
    "Parquet": b"PAR1\x15\x04",
    "Feather": b"ARROW1\x00\x00",
    "HDF5": b"\x89HDF\r\n\x1a\n\x00\x00",
    "MATLAB v5": b"MATLAB 5.0 MAT-file, Platform: GLNXA64".ljust(128, b" "),
    "MATLAB v7.3": b"MATLAB 7.3 MAT-file, Platform: PCWIN64".ljust(512, b" ")
                   + b"\x89HDF\r\n\x1a\n",
    "DataFlash": b"\xa3\x95\x80" + bytes(86) + b"\xa3\x95\x80",
    "CSV": b"t,ax,ay,az\n0,1,2,3\n",
}


@pytest.mark.parametrize("kind", list(HEADS))
def test_the_format_is_told_from_the_content_not_the_name(tmp_path, kind):
    path = tmp_path / "log.csv"  # the extension says CSV for all of them
    path.write_bytes(HEADS[kind])
    assert formats.detect(path) == kind


def test_a_ros2_bag_is_a_folder_with_metadata(tmp_path):
    (tmp_path / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (tmp_path / "bag_0.db3").write_bytes(b"SQLite format 3\x00")
    assert formats.detect(tmp_path) == "ROS 2 bag"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="folder with no log"):
        formats.detect(empty)


def test_robotics_logs_go_to_their_reader_by_name(tmp_path, monkeypatch):
    path = tmp_path / "flight.ulg"
    path.write_bytes(HEADS["ULog"])
    calls = []

    def read(source, *, topic=None, instance=None):
        calls.append((source, topic, instance))
        return Recording.from_arrays(t=np.arange(3) / 10, accel=np.ones((3, 3)),
                                     source=str(source))

    monkeypatch.setitem(sys.modules, "fieldcal.io.ulog", types.SimpleNamespace(read=read))
    recording, source = formats.open_source(path, topic="sensor_accel", instance=1,
                                            units={"accel": "m/s^2", "gyro": "auto"})
    assert calls == [(path, "sensor_accel", 1)]
    assert recording.units["accel"] == "m/s^2" and source.format == "ULog"
    with pytest.raises(InputError, match=r"ULog log: rate_hz=\.\.\. does not apply"):
        formats.read(path, rate_hz=100.0)


def test_a_reader_not_yet_installed_is_one_line(tmp_path, monkeypatch):
    path = tmp_path / "log.bin"
    path.write_bytes(HEADS["DataFlash"])
    monkeypatch.setitem(sys.modules, "fieldcal.io.dataflash", None)  # import fails
    with pytest.raises(FormatError, match="cannot read DataFlash logs yet"):
        formats.read(path)


def test_csv_passes_its_options_and_refuses_the_others(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("n,acc_x,acc_y,acc_z\n" + "".join(f"{i},1,2,3\n" for i in range(20)))
    recording = formats.read(path, columns={"ax": "acc_x", "ay": "acc_y", "az": "acc_z"},
                             rate_hz=50.0, units={"accel": "g", "gyro": "auto"})
    assert recording.time == "rate" and recording.units["accel"] == "g"
    assert np.allclose(next(recording.chunks()).t, np.arange(20) / 50)
    with pytest.raises(InputError, match=r"CSV log: topic=\.\.\. does not apply to it \(it "
                       r"takes columns=\{\.\.\.\}, rate_hz=\.\.\., sensors=\(\.\.\.\)\)"):
        formats.read(path, topic="/imu")


def test_format_refusals_spell_options_as_the_command_line_does(tmp_path, capsys):
    from fieldcal.cli import run

    csv = tmp_path / "log.csv"
    csv.write_text("t,ax,ay,az\n" + "".join(f"{i / 100},0,0,9.8\n" for i in range(20)))
    ulog = tmp_path / "log.ulg"
    ulog.write_bytes(HEADS["ULog"])
    for path, given, refused, takes in [
            (csv, ["--topic", "/imu"], "--topic", "--columns, --rate, --sensors"),
            (csv, ["--instance", "1"], "--instance", "--columns, --rate, --sensors"),
            (ulog, ["--rate", "100"], "--rate", "--topic, --instance, --sensors")]:
        assert run(["inspect", str(path), *given]) == 2
        err = capsys.readouterr().err.strip()
        assert f"log: {refused} does not apply to it (it takes {takes})" in err, err
        assert "=..." not in err and "\n" not in err


def test_the_csv_path_imports_no_optional_module(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t,ax,ay,az\n0,0,0,9.8\n0.01,0,0,9.8\n")
    code = ("import sys; from pathlib import Path; from fieldcal.io import formats; "
            f"list(formats.read(Path({str(path)!r})).chunks()); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'pyarrow', 'h5py', 'scipy'}))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "[]"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    sim = simulate.simulate(simulate.SimConfig(), np.random.default_rng(3))
    data = np.column_stack([sim.t_s, sim.accel_raw, sim.gyro_raw])
    path = tmp_path_factory.mktemp("apply") / "log.csv"
    path.write_text("t,ax,ay,az,gx,gy,gz\n" + format_rows(data, ["%r"] * 7))
    recording = formats.read(path)
    return api.calibrate(recording), recording, data


def test_apply_writes_parquet_by_extension_and_csv_otherwise(tmp_path, calibrated):
    pytest.importorskip("pyarrow")
    calibration, recording, data = calibrated
    rows = apply(calibration, recording, tmp_path / "out.parquet", progress=False)
    assert rows == len(data)
    assert formats.detect(tmp_path / "out.parquet") == "Parquet"
    parquet = formats.read(tmp_path / "out.parquet")
    chunk = next(parquet.chunks(len(data)))
    assert np.array_equal(chunk.t, data[:, 0])
    assert np.array_equal(chunk.triads["accel"], calibration.accel.apply(data[:, 1:4]))
    assert np.array_equal(chunk.triads["gyro"], calibration.gyro.apply(data[:, 4:7]))
    apply(calibration, recording, tmp_path / "out.csv", progress=False)
    text = formats.read(tmp_path / "out.csv")
    accel = np.concatenate([c.triads["accel"] for c in text.chunks()])
    assert np.array_equal(accel, chunk.triads["accel"])  # every value exact


@pytest.mark.parametrize("fast", [False, True])
def test_apply_writes_csv_values_exactly_with_either_writer(tmp_path, calibrated, monkeypatch,
                                                            fast):
    if fast:
        pytest.importorskip("pyarrow")
    calibration, recording, data = calibrated
    monkeypatch.setattr("fieldcal.io.csv.FAST_MIN_BYTES", 0 if fast else 1 << 62)
    if not fast:  # a small input, and no pyarrow imported yet: Python's writer
        monkeypatch.delitem(sys.modules, "pyarrow", raising=False)
    apply(calibration, recording, tmp_path / "out.csv", progress=False)
    lines = (tmp_path / "out.csv").read_text().splitlines()
    assert lines[0] == "t,ax,ay,az,gx,gy,gz" and len(lines) == len(data) + 1
    # pyarrow spells an integral value without ".0"; Python's repr with it
    assert lines[1].startswith("0," if fast else "0.0,")
    back = np.loadtxt(lines[1:], delimiter=",")
    assert np.array_equal(back[:, 0], data[:, 0])
    assert np.array_equal(back[:, 1:4], calibration.accel.apply(data[:, 1:4]))
    assert np.array_equal(back[:, 4:7], calibration.gyro.apply(data[:, 4:7]))


def test_apply_never_writes_over_its_input(calibrated):
    calibration, recording, _ = calibrated
    before = Path(recording.source).read_bytes()
    with pytest.raises(InputError, match="is the input file"):
        apply(calibration, recording, Path(recording.source), replace=True)
    assert Path(recording.source).read_bytes() == before


def test_a_failure_midway_leaves_no_output_and_the_old_file_whole(tmp_path, calibrated):
    calibration, recording, _ = calibrated

    def broken(rows):
        yield from recording.chunks(1000)
        raise FormatError("log.bin: truncated")

    failing = Recording(source="broken", triads=recording.triads, _read=broken)
    for name in ("out.parquet", "out.csv"):
        output = tmp_path / name
        output.write_text("earlier output")
        with pytest.raises(FormatError, match="truncated"):
            apply(calibration, failing, output, replace=True, progress=False)
        assert output.read_text() == "earlier output"
        assert {p.name for p in tmp_path.iterdir()} <= {"out.csv", "out.parquet"}


def test_apply_shows_progress_on_request(tmp_path, calibrated, capsys, monkeypatch):
    calibration, recording, data = calibrated
    monkeypatch.setattr("fieldcal.io.files.Progress.PERIOD_S", 0.0)
    apply(calibration, recording, tmp_path / "out.csv", progress=True, total=len(data))
    err = capsys.readouterr().err
    assert f"\rapply     {len(data)} rows of {len(data)} (100%)" in err and err.endswith("\n")
    apply(calibration, recording, tmp_path / "quiet.csv")  # stderr is no terminal here
    assert capsys.readouterr().err == ""


def test_a_json_file_is_named_as_json_not_read_as_a_csv(tmp_path):
    path = tmp_path / "shots.json"
    path.write_text('\ufeff  [{"mag": [1, 2, 3], "grav": [0, 0, -1]}]\n', encoding="utf-8")
    with pytest.raises(FormatError, match=r"is JSON, which fieldcal does not read: write its"):
        formats.detect(path)
