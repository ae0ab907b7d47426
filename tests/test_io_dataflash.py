"""fieldcal.io.dataflash: ArduPilot DataFlash logs written with pymavlink's own message packer.

pymavlink has no DataFlash log writer, but its DFMessage packs a message (``get_msgbuf``) of a
DFFormat: a log here is FMT messages (describing FMT itself, then IMU and MAG with ArduPilot's
own field lists) followed by the data messages, as ArduPilot writes them.
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from conftest import numbers, whole  # noqa: E402
from pymavlink.DFReader import DFFormat, DFMessage  # noqa: E402

from fieldcal import api  # noqa: E402
from fieldcal.errors import FormatError, InputError  # noqa: E402
from fieldcal.io import dataflash  # noqa: E402
from fieldcal.recording import Recording  # noqa: E402
from fieldcal.simulate import SimConfig, simulate  # noqa: E402

FMT = DFFormat(0x80, "FMT", 89, "BBnNZ", "Type,Length,Name,Format,Columns")
#: ArduPilot's IMU and MAG formats (libraries/AP_Logger), and an old numbered IMU2.
FORMATS = {
    "IMU": (1, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
    "MAG": (2, "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S"),
    "ACC": (3, "QBQfff", "TimeUS,I,SampleUS,AccX,AccY,AccZ"),
    "IMU2": (4, "Qffffff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ"),
}
SENSORS = ("accel", "gyro")


def formats() -> dict[str, DFFormat]:
    return {name: DFFormat(mtype, name, 3 + struct.calcsize(DFFormat(
        mtype, name, 0, fmt, columns).msg_struct), fmt, columns)
        for name, (mtype, fmt, columns) in FORMATS.items()}


def packed(fmt: DFFormat, **values: object) -> bytes:
    """One message of ``fmt`` (fields not given are zero), packed by pymavlink."""
    elements = [values.get(column, 0) for column in fmt.columns]
    buffer = DFMessage(fmt, elements, False, None).get_msgbuf()
    assert buffer is not None and len(buffer) == fmt.len
    return buffer


def write_log(path: Path, messages: list[tuple[int, str, dict[str, object]]]) -> Path:
    """A .bin of FMT messages and ``messages`` (TimeUS, name, fields), in time order."""
    defs = formats()
    out = [packed(FMT, Type=0x80, Length=89, Name="FMT", Format="BBnNZ",
                  Columns="Type,Length,Name,Format,Columns")]
    out += [packed(FMT, Type=f.type, Length=f.len, Name=name, Format=f.format,
                   Columns=",".join(f.columns)) for name, f in defs.items()]
    for time_us, name, fields in sorted(messages, key=lambda m: m[0]):
        out.append(packed(defs[name], TimeUS=time_us, **fields))
    path.write_bytes(b"".join(out))
    return path


def imu_messages(stamps_us: np.ndarray, accel: np.ndarray, gyro: np.ndarray, instance: int = 0,
                 name: str = "IMU", temperature_c: np.ndarray | None = None,
                 column: str = "T") -> list[tuple[int, str, dict[str, object]]]:
    """IMU messages; their temperature ``column`` is ``temperature_c`` (default 0, unset)."""
    keys = ("AccX", "AccY", "AccZ", "GyrX", "GyrY", "GyrZ")
    extra = {} if name == "IMU2" else {"I": instance}
    if temperature_c is None:
        temperature_c = np.zeros(len(stamps_us))
    return [(int(t), name, {**extra, **dict(zip(keys, map(float, row), strict=True)),
                            column: float(temp)})
            for t, row, temp in zip(stamps_us, np.hstack([accel, gyro]), temperature_c,
                                    strict=True)]


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """A log of a simulation as IMU instance 0, a second IMU, and MAG at 10 Hz (milligauss)."""
    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, rate_hz=50.0),
                   np.random.default_rng(5))
    stamps = 5_000_000 + np.round(sim.t_s * 1e6).astype(np.int64)
    mag_stamps = np.arange(stamps[0] - 30_000, stamps[-1] + 100_000, 100_000)
    mag = np.round(np.column_stack([200 * np.cos(mag_stamps * 1e-6),
                                    200 * np.sin(mag_stamps * 1e-6),
                                    400 + 0 * mag_stamps])).astype(int)
    messages = imu_messages(stamps, sim.accel_raw, sim.gyro_raw)
    messages += imu_messages(stamps[::10], -sim.accel_raw[::10], sim.gyro_raw[::10], instance=1)
    messages += [(int(t), "MAG", {"I": 0, "MagX": int(x), "MagY": int(y), "MagZ": int(z)})
                 for t, (x, y, z) in zip(mag_stamps, mag, strict=True)]
    path = write_log(tmp_path_factory.mktemp("df") / "sim.bin", messages)
    return path, sim, stamps, mag_stamps, mag


def test_round_trip_gives_the_csv_calibration(written) -> None:  # type: ignore[no-untyped-def]
    path, sim, stamps, mag_stamps, mag = written
    assert dataflash.streams(path) == {"IMU": (0, 1), "MAG": (0,)}
    recording = dataflash.read(path)
    assert recording.triads == ("accel", "gyro", "mag")
    assert recording.temperature is None  # T = 0 throughout: ArduPilot's "none read"
    assert recording.notes == ("temperature not read: IMU instance 0 logs T = 0 throughout (its "
                               "driver reads no temperature)",)
    assert dict(recording.units) == {"accel": "m/s^2", "gyro": "rad/s", "mag": "mG"}
    t, triads = whole(recording, rows=500)
    accel = sim.accel_raw.astype(np.float32).astype(float)
    gyro = sim.gyro_raw.astype(np.float32).astype(float)
    np.testing.assert_array_equal(t, stamps * 1e-6)
    np.testing.assert_array_equal(triads["accel"], accel)
    np.testing.assert_array_equal(triads["gyro"], gyro)
    expected = np.column_stack([np.interp(t, mag_stamps * 1e-6, mag[:, k]) for k in range(3)])
    np.testing.assert_allclose(triads["mag"], expected, rtol=1e-12)

    csv_side = Recording.from_arrays(t=stamps * 1e-6, accel=accel, gyro=gyro,
                                     units={"accel": "m/s^2", "gyro": "rad/s"})
    want = numbers(api.calibrate(csv_side, sensors=SENSORS).to_dict()["sensors"])
    got = numbers(api.calibrate(recording, sensors=SENSORS).to_dict()["sensors"])
    assert len(got) == len(want) > 20
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-300)


@pytest.mark.parametrize("column", ["T", "Temp"])
def test_the_imu_temperature_calibrates_as_the_csv_with_its_column(
        column: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """IMU's T (Temp before ArduPilot 4.0) travels as the CSV's temp column does: the same
    fit, its temperature terms included; an instance's own temperature, not another's."""
    if column == "Temp":  # ArduPilot 3.3's IMU, instances as numbered messages
        monkeypatch.setitem(FORMATS, "IMU", (1, "QffffffIIfBB", "TimeUS,GyrX,GyrY,GyrZ,AccX,"
                                             "AccY,AccZ,ErrG,ErrA,Temp,GyHlt,AcHlt"))
    sim = simulate(SimConfig(poses="random", n_poses=20, hold_s=3.0, rate_hz=50.0,
                             temperature_c=(10.0, 50.0),
                             accel_temp_bias=(0.01, -0.02, 0.005, *[0.0] * 6)),
                   np.random.default_rng(5))
    stamps = 5_000_000 + np.round(sim.t_s * 1e6).astype(np.int64)
    messages = imu_messages(stamps, sim.accel_raw, sim.gyro_raw, temperature_c=sim.temperature_c,
                            column=column)
    if column == "T":
        messages += imu_messages(stamps, sim.accel_raw, sim.gyro_raw, instance=1,
                                 temperature_c=0 * sim.temperature_c + 70.0)
    recording = dataflash.read(write_log(tmp_path / "warm.bin", messages), topic="IMU")
    assert recording.temperature == "stated" and recording.notes == ()
    temperature = sim.temperature_c.astype(np.float32).astype(float)
    np.testing.assert_array_equal(np.concatenate([c.temperature for c in recording.chunks(333)]),
                                  temperature)
    csv_side = Recording.from_arrays(t=stamps * 1e-6, accel=sim.accel_raw.astype(np.float32),
                                     gyro=sim.gyro_raw.astype(np.float32),
                                     units={"accel": "m/s^2", "gyro": "rad/s"},
                                     temperature_c=temperature)
    want = api.calibrate(csv_side, sensors=SENSORS).to_dict()
    got = api.calibrate(recording, sensors=SENSORS).to_dict()
    assert got["sensors"]["accel"]["thermal"]["order"] >= 1
    np.testing.assert_allclose(numbers(got["sensors"]), numbers(want["sensors"]), rtol=1e-9,
                               atol=1e-300)


def test_a_nan_temperature_is_not_read_and_noted(tmp_path: Path) -> None:
    stamps = np.arange(20) * 10_000 + 1_000_000
    accel = np.tile([0.0, 0.0, 9.8], (20, 1))
    temperature = np.full(20, 30.0)
    temperature[7] = np.nan
    path = write_log(tmp_path / "nan.bin", imu_messages(stamps, accel, 0 * accel,
                                                         temperature_c=temperature))
    recording = dataflash.read(path)
    assert recording.temperature is None
    assert recording.notes == ("temperature not read: IMU instance 0 has a NaN or infinite T "
                               "in 1 of 20 messages",)
    assert all(chunk.temperature is None for chunk in recording.chunks())


def test_a_constant_temperature_is_read_and_fits_no_terms(written, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A log at one temperature is read as it is; calibrate warns, as for a CSV column."""
    _, sim, stamps, _, _ = written
    path = write_log(tmp_path / "c.bin", imu_messages(stamps, sim.accel_raw, sim.gyro_raw,
                                                       temperature_c=0 * stamps + 31.5))
    recording = dataflash.read(path)
    assert recording.temperature == "stated" and recording.notes == ()
    with pytest.warns(UserWarning, match=r"temperature is constant \(31.50 °C\)"):
        doc = api.calibrate(recording, sensors=SENSORS).to_dict()
    assert "thermal" not in doc["sensors"]["accel"]


def test_instance_chooses_the_imu(written) -> None:  # type: ignore[no-untyped-def]
    path, sim, stamps, _, _ = written
    recording = dataflash.read(path, instance=1)
    assert recording.triads == ("accel", "gyro")  # MAG has no instance 1
    t, triads = whole(recording)
    np.testing.assert_array_equal(t, stamps[::10] * 1e-6)
    np.testing.assert_array_equal(triads["accel"],
                                  -sim.accel_raw[::10].astype(np.float32).astype(float))
    assert dataflash.read(path, topic="MAG").triads == ("mag",)


def test_numbered_messages_of_old_logs_are_instances(tmp_path: Path) -> None:
    stamps = np.arange(0, 1_000_000, 10_000)
    accel = np.tile([0.0, 0.0, 9.8], (len(stamps), 1))
    gyro = np.tile([0.01, 0.0, 0.0], (len(stamps), 1))
    path = write_log(tmp_path / "old.bin",
                     imu_messages(stamps, accel, gyro, name="IMU2")
                     + imu_messages(stamps, 2 * accel, gyro))
    assert dataflash.streams(path) == {"IMU": (0, 1)}
    _, triads = whole(dataflash.read(path, instance=1))
    np.testing.assert_allclose(triads["accel"], accel, rtol=1e-7)


def test_a_missing_instance_or_message_lists_those_there_are(written) -> None:  # type: ignore[no-untyped-def]
    path = written[0]
    with pytest.raises(InputError, match=r"no instance 2 of IMU, ACC, GYR or MAG; instances: "
                                         r"IMU: 0, 1; MAG: 0\."):
        dataflash.read(path, instance=2)
    with pytest.raises(InputError, match=r"no instance 1 of 'MAG'"):
        dataflash.read(path, topic="IMU,MAG", instance=1)
    with pytest.raises(InputError, match=r"no message 'BARO' to read; messages: 'IMU', 'MAG'\."):
        dataflash.read(path, topic="BARO")


def test_two_messages_of_one_triad_are_refused(tmp_path: Path) -> None:
    stamps = np.arange(0, 500_000, 10_000)
    accel = np.tile([0.0, 0.0, 9.8], (len(stamps), 1))
    acc = [(int(t), "ACC", {"I": 0, "AccX": 0.0, "AccY": 0.0, "AccZ": 9.8}) for t in stamps]
    path = write_log(tmp_path / "both.bin", imu_messages(stamps, accel, 0 * accel) + acc)
    assert dataflash.read(path).triads == ("accel", "gyro")  # IMU by default
    with pytest.raises(InputError, match="give a triad twice: choose IMU or ACC,GYR"):
        dataflash.read(path, topic="IMU,ACC")


@pytest.mark.parametrize("cut", [5, 20_000])
def test_a_truncated_log_is_a_format_error(cut: int, written, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    data = written[0].read_bytes()
    path = tmp_path / "cut.bin"
    path.write_bytes(data[:len(data) - cut])
    with pytest.raises(FormatError, match=r"is truncated: it ends inside an? (IMU|MAG) message"):
        dataflash.read(path)


def test_not_a_dataflash_log(tmp_path: Path) -> None:
    path = tmp_path / "x.bin"
    path.write_bytes(b"\x00" * 100)
    with pytest.raises(FormatError, match="not an ArduPilot DataFlash log"):
        dataflash.read(path)


def test_without_pymavlink_it_says_how_to_install(monkeypatch: pytest.MonkeyPatch,
                                                  written) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setitem(sys.modules, "pymavlink.DFReader", None)
    with pytest.raises(InputError, match=r"install it with pip install 'fieldcal\[ardupilot\]'"):
        dataflash.read(written[0])


@pytest.mark.parametrize("seed", range(12))
def test_a_mangled_log_reads_or_fails_in_one_line(seed: int, written, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                  capfd: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(seed)
    data = bytearray(written[0].read_bytes())
    for at in rng.integers(0, len(data), rng.integers(1, 20)):
        data[at] = int(rng.integers(0, 256))
    path = tmp_path / "mangled.bin"
    path.write_bytes(bytes(data[:int(rng.integers(1, len(data)))] if seed % 3 == 0 else data))
    try:
        for _ in dataflash.read(path).chunks():
            pass
    except InputError as err:  # FormatError, or a topic or instance lost
        assert "\n" not in str(err)
    assert capfd.readouterr() == ("", "")  # nothing printed by DFReader


def log_with_imu_format(path: Path, fmt: str, columns: str, count: int = 50) -> Path:
    """A log whose FMT of IMU is ``fmt`` (format codes) and ``columns`` as given, written by
    hand: they need not agree, as in a corrupt log; ``count`` IMU messages of zeros."""
    size = 3 + struct.calcsize("<" + "".join({"Q": "Q", "f": "f", "B": "B"}[c] for c in fmt))
    body = DFFormat(1, "IMU", size, fmt, ",".join(f"c{i}" for i in range(len(fmt))))
    out = [packed(FMT, Type=0x80, Length=89, Name="FMT", Format="BBnNZ",
                  Columns="Type,Length,Name,Format,Columns"),
           packed(FMT, Type=1, Length=size, Name="IMU", Format=fmt, Columns=columns)]
    out += [packed(body, c0=1000 * i) for i in range(count)]
    path.write_bytes(b"".join(out))
    return path


@pytest.mark.parametrize(("fmt", "columns", "message"), [
    ("Qffffff", "TimeUS,GyrX,GyrY,GyrZ,AcX,AcY,AcZ",
     "IMU has no AccX, AccY, AccZ field: not the ArduPilot message fieldcal reads (or a corrupt "
     "FMT); read another with --topic."),
    ("Qfff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ",
     "the FMT of IMU gives 4 format codes for 7 columns: the log is corrupt."),
    ("Qfffffff", "TimeUS,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,AccX",
     "the FMT of IMU names the column AccX twice: the log is corrupt."),
])
def test_a_format_the_reader_cannot_use_is_one_line_exit_2(fmt: str, columns: str, message: str,
                                                          tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    """These ended in numpy's ValueError (exit 1)."""
    from fieldcal.cli import run

    path = log_with_imu_format(tmp_path / "odd.bin", fmt, columns)
    assert run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err == f"error: {path}: {message}\n"
