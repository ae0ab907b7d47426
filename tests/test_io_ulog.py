"""fieldcal.io.ulog: PX4 ULog files, the committed sample and logs written by pyulog."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pyulog = pytest.importorskip("pyulog")

from conftest import numbers, whole  # noqa: E402

from fieldcal import api  # noqa: E402
from fieldcal.cli import run  # noqa: E402
from fieldcal.errors import FormatError, InputError  # noqa: E402
from fieldcal.io import formats, ulog  # noqa: E402
from fieldcal.recording import Recording  # noqa: E402
from fieldcal.simulate import SimConfig, simulate  # noqa: E402

SAMPLE = Path(__file__).parent / "data" / "px4_ulog" / "sample_log_small.ulg"
TOPICS = ["sensor_accel", "sensor_gyro", "sensor_mag"]
SENSORS = ("accel", "gyro")
START_US = 30_000_000  # after the sample's own data (21 s to 26 s)


def replaced(data: object, stamps_us: np.ndarray, xyz: np.ndarray,
             temperature_c: np.ndarray | None = None) -> None:
    """Give a pyulog data set new samples (its other fields zero, its temperature NaN: PX4's
    unknown, unless given)."""
    fields = data.data  # type: ignore[attr-defined]
    for name, values in list(fields.items()):
        fields[name] = np.zeros(len(stamps_us), dtype=values.dtype)
    fields["temperature"] = (np.full(len(stamps_us), np.nan, dtype=np.float32)
                             if temperature_c is None else temperature_c.astype(np.float32))
    fields["timestamp"] = stamps_us.astype(np.uint64)
    fields["timestamp_sample"] = stamps_us.astype(np.uint64)
    for k, axis in enumerate("xyz"):
        fields[axis] = xyz[:, k].astype(np.float32)


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """A ULog written by pyulog: the sample's definitions, instance 0 replaced by a simulation
    (accel and gyro on the same stamps, the field at 10 Hz on its own clock)."""
    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, rate_hz=50.0),
                   np.random.default_rng(3))
    stamps = START_US + np.round(sim.t_s * 1e6).astype(np.int64)
    mag_stamps = np.arange(START_US - 50_000, stamps[-1] + 150_000, 100_000)
    mag = np.column_stack([0.2 * np.cos(mag_stamps * 1e-6), 0.2 * np.sin(mag_stamps * 1e-6),
                           0.4 + 0 * mag_stamps])
    log = pyulog.ULog(str(SAMPLE), TOPICS)
    for data in log.data_list:
        if data.multi_id == 0:
            replaced(data, *{"sensor_accel": (stamps, sim.accel_raw),
                             "sensor_gyro": (stamps, sim.gyro_raw),
                             "sensor_mag": (mag_stamps, mag)}[data.name])
    path = tmp_path_factory.mktemp("ulog") / "sim.ulg"
    log.write_ulog(str(path))
    return path, sim, stamps, mag_stamps, mag


def test_round_trip_gives_the_csv_calibration(written) -> None:  # type: ignore[no-untyped-def]
    path, sim, stamps, mag_stamps, mag = written
    recording = ulog.read(path)
    assert recording.triads == ("accel", "gyro", "mag")
    assert recording.temperature is None
    assert recording.notes == (f"temperature not read: sensor_accel instance 0 gives NaN "
                               f"(unknown) in {len(stamps)} of {len(stamps)} messages",)
    assert dict(recording.units) == {"accel": "m/s^2", "gyro": "rad/s", "mag": "gauss"}
    t, triads = whole(recording, rows=700)
    accel = sim.accel_raw.astype(np.float32).astype(float)
    gyro = sim.gyro_raw.astype(np.float32).astype(float)
    np.testing.assert_array_equal(t, stamps * 1e-6)
    np.testing.assert_array_equal(triads["accel"], accel)
    np.testing.assert_array_equal(triads["gyro"], gyro)
    stored = mag.astype(np.float32).astype(float)
    expected = np.column_stack([np.interp(t, mag_stamps * 1e-6, stored[:, k]) for k in range(3)])
    np.testing.assert_allclose(triads["mag"], expected, rtol=1e-12)

    csv_side = Recording.from_arrays(t=stamps * 1e-6, accel=accel, gyro=gyro,
                                     units={"accel": "m/s^2", "gyro": "rad/s"})
    want = numbers(api.calibrate(csv_side, sensors=SENSORS).to_dict()["sensors"])
    got = numbers(api.calibrate(recording, sensors=SENSORS).to_dict()["sensors"])
    assert len(got) == len(want) > 20
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-300)


def test_a_temperature_ramp_calibrates_as_the_csv_with_its_column(tmp_path: Path) -> None:
    """sensor_accel's temperature travels as the CSV's temp column does: the same fit, its
    temperature terms included."""
    sim = simulate(SimConfig(poses="random", n_poses=20, hold_s=3.0, rate_hz=50.0,
                             temperature_c=(10.0, 50.0),
                             accel_temp_bias=(0.01, -0.02, 0.005, *[0.0] * 6)),
                   np.random.default_rng(5))
    stamps = START_US + np.round(sim.t_s * 1e6).astype(np.int64)
    log = pyulog.ULog(str(SAMPLE), ["sensor_accel", "sensor_gyro"])
    for data in log.data_list:
        if data.multi_id == 0:
            raw = sim.accel_raw if data.name == "sensor_accel" else sim.gyro_raw
            replaced(data, stamps, raw, sim.temperature_c)
    path = tmp_path / "warm.ulg"
    log.write_ulog(str(path))
    recording = ulog.read(path)
    assert recording.temperature == "stated" and recording.notes == ()
    temperature = sim.temperature_c.astype(np.float32).astype(float)
    gyro_only = ulog.read(path, topic="sensor_gyro")  # the gyro's own field
    np.testing.assert_array_equal(np.concatenate([c.temperature for c in gyro_only.chunks()]),
                                  temperature)
    got_t = np.concatenate([c.temperature for c in recording.chunks(333)])
    np.testing.assert_array_equal(got_t, temperature)
    csv_side = Recording.from_arrays(t=stamps * 1e-6, accel=sim.accel_raw.astype(np.float32),
                                     gyro=sim.gyro_raw.astype(np.float32),
                                     units={"accel": "m/s^2", "gyro": "rad/s"},
                                     temperature_c=temperature)
    want = api.calibrate(csv_side, sensors=SENSORS).to_dict()
    got = api.calibrate(recording, sensors=SENSORS).to_dict()
    assert got["sensors"]["accel"]["thermal"]["order"] >= 1
    np.testing.assert_allclose(numbers(got["sensors"]), numbers(want["sensors"]), rtol=1e-9,
                               atol=1e-300)


def test_the_px4_sample_reads_with_its_topics_instances_and_units() -> None:
    assert ulog.streams(SAMPLE) == {"sensor_accel": (0, 1, 2), "sensor_gyro": (0, 1, 2),
                                    "sensor_mag": (0, 1)}
    raw = {(d.name, d.multi_id): d.data for d in pyulog.ULog(str(SAMPLE), TOPICS).data_list}
    recording = ulog.read(SAMPLE, instance=1)
    assert dict(recording.units) == {"accel": "m/s^2", "gyro": "rad/s", "mag": "gauss"}
    t, triads = whole(recording)
    accel_t = raw["sensor_accel", 1]["timestamp"] * 1e-6
    # accel is the time base; gyro and mag cover only the accel stamps within their spans.
    inside = np.ones(len(accel_t), dtype=bool)
    for other in ("sensor_gyro", "sensor_mag"):
        other_t = raw[other, 1]["timestamp"] * 1e-6
        inside &= (accel_t >= other_t[0]) & (accel_t <= other_t[-1])
    assert 3 <= inside.sum() <= 6
    np.testing.assert_array_equal(t, accel_t[inside])
    np.testing.assert_array_equal(
        triads["accel"], np.column_stack([raw["sensor_accel", 1][a] for a in "xyz"])[inside])
    # Gravity in m/s^2, rates of a vehicle at rest in rad/s, the Earth's field in gauss.
    assert np.allclose(np.linalg.norm(triads["accel"], axis=1), 9.8, atol=0.3)
    assert np.all(np.abs(triads["gyro"]) < 0.1)
    assert np.all((np.linalg.norm(triads["mag"], axis=1) > 0.2)
                  & (np.linalg.norm(triads["mag"], axis=1) < 0.7))
    assert ulog.read(SAMPLE, instance=2).triads == ("accel", "gyro")
    assert ulog.read(SAMPLE, topic="sensor_mag").triads == ("mag",)


def test_a_thinned_flight_log_is_refused_without_time_unit_advice(tmp_path: Path) -> None:
    # The sample's topics come at 1 Hz; its µs stamps leave no doubt about the unit.
    with pytest.raises(InputError, match=r"a sample every 1 s \(1 Hz\).*log the sensor") as err:
        api.calibrate(SAMPLE)
    assert "divide by" not in str(err.value) and "t column" not in str(err.value)


def test_a_missing_instance_lists_those_there_are() -> None:
    with pytest.raises(InputError, match=r"no instance 3 of sensor_accel, sensor_gyro or "
                                         r"sensor_mag; instances: sensor_accel: 0, 1, 2; "
                                         r"sensor_gyro: 0, 1, 2; sensor_mag: 0, 1\."):
        ulog.read(SAMPLE, instance=3)
    with pytest.raises(InputError, match=r"no instance 2 of 'sensor_mag'"):
        ulog.read(SAMPLE, topic="sensor_accel,sensor_mag", instance=2)


def test_a_missing_topic_lists_those_there_are() -> None:
    with pytest.raises(InputError, match=r"no topic 'sensor_baro' to read; topics: "
                                         r"'sensor_accel', 'sensor_gyro', 'sensor_mag'\."):
        ulog.read(SAMPLE, topic="sensor_baro")


@pytest.mark.parametrize("keep", [0.5, 0.999, 1000 / 921631])
def test_a_truncated_log_is_a_format_error(keep: float, tmp_path: Path) -> None:
    data = SAMPLE.read_bytes()
    path = tmp_path / "cut.ulg"
    path.write_bytes(data[:int(len(data) * keep)])
    with pytest.raises(FormatError, match="truncated or corrupt"):
        ulog.read(path)


def test_not_a_ulog(tmp_path: Path) -> None:
    path = tmp_path / "x.ulg"
    path.write_bytes(b"t,ax,ay,az\n" * 10)
    with pytest.raises(FormatError, match="not a readable PX4 ULog file"):
        ulog.read(path)


def test_without_pyulog_it_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(InputError, match=r"install it with pip install 'fieldcal\[px4\]'"):
        ulog.read(SAMPLE)


def mangled(data: bytes, seed: int) -> bytes:
    """``data`` with a few random bytes changed, and cut short one time in three."""
    rng = np.random.default_rng(seed)
    out = bytearray(data)
    for at in rng.integers(0, len(out), rng.integers(1, 20)):
        out[at] = int(rng.integers(0, 256))
    return bytes(out[:int(rng.integers(1, len(out)))] if seed % 3 == 0 else out)


@pytest.mark.parametrize("seed", range(12))
def test_a_mangled_log_reads_or_fails_in_one_line(seed: int, tmp_path: Path) -> None:
    path = tmp_path / "mangled.ulg"
    path.write_bytes(mangled(SAMPLE.read_bytes(), seed))
    try:
        for _ in ulog.read(path).chunks():
            pass
    except InputError as err:  # FormatError, or a topic or instance lost
        assert "\n" not in str(err)


def definition_headers(data: bytes) -> list[int]:
    """Offsets of the message headers of a ULog's definitions section (after the 16-byte
    file header, up to the first subscription or logging message)."""
    at, found = 16, []
    while data[at + 2] not in b"ALC":
        found.append(at)
        at += 3 + int.from_bytes(data[at:at + 2], "little")
    return found


def with_definition(data: bytes, at: int, length: int, kind: int, keep: int | None = None) -> bytes:
    """``data`` with the definition header at byte ``at`` made (length, kind), cut ``keep``
    bytes after that header."""
    out = bytearray(data)
    out[at:at + 3] = length.to_bytes(2, "little") + bytes([kind])
    return bytes(out if keep is None else out[:at + 3 + keep])


def test_a_definition_pyulog_loops_on_is_refused(tmp_path: Path) -> None:
    """A corrupt header (unknown type 0, 20000 bytes) cut by the file's end 100 bytes on made
    pyulog step back over what it had read, forever (3 of 500 fuzzed logs): refused first."""
    data = SAMPLE.read_bytes()
    at = next(h for h in definition_headers(data) if h > 30_000)
    path = tmp_path / "loops.ulg"
    path.write_bytes(with_definition(data, at, 20_000, 0, keep=100))
    # In a child process: without the check, this test would never end.
    done = subprocess.run([sys.executable, "-c", "import sys; from fieldcal.cli import run; "
                           "sys.exit(run(sys.argv[1:]))", "inspect", str(path)],
                          capture_output=True, text=True, timeout=300)
    assert (done.returncode, done.stderr) == (2, (
        f"error: {path} is truncated or corrupt in its definitions (a message header at byte "
        f"{at}: type 0, 20000 bytes): download the log again from the flight controller.\n"))


@pytest.mark.parametrize(("length", "kind", "keep"), [
    (0, ord("X"), None), (0, 0, None), (10_001, ord("X"), None), (60_000, ord("F"), 50)])
def test_a_corrupt_definition_is_one_line_exit_2(length: int, kind: int, keep: int | None,
                                                 tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Zero or oversized lengths of an unknown type, a definition past the file's end."""
    data = SAMPLE.read_bytes()
    at = definition_headers(data)[-3]
    path = tmp_path / "bad.ulg"
    path.write_bytes(with_definition(data, at, length, kind, keep=keep))
    assert run(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path} is truncated or corrupt in its definitions (a message "
                          f"header at byte {at}: type {kind}, {length} bytes")
    assert err.count("\n") == 1


def test_a_fifo_is_refused_by_the_reader(tmp_path: Path) -> None:
    fifo = tmp_path / "log.ulg"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="is a FIFO"):
        formats.read(fifo)
