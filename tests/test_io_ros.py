"""fieldcal.io.ros: ROS 1 bags, ROS 2 bags (sqlite3, mcap) and MCAP files, written by rosbags."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from conftest import numbers, whole  # noqa: E402
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from fieldcal import api  # noqa: E402
from fieldcal.errors import FormatError, InputError  # noqa: E402
from fieldcal.io import ros  # noqa: E402
from fieldcal.recording import Recording  # noqa: E402
from fieldcal.simulate import SimConfig, simulate  # noqa: E402

KINDS = ("ros1", "sqlite3", "mcap", "mcap-file")
SENSORS = ("accel", "gyro")


@pytest.fixture(scope="module")
def sim():  # type: ignore[no-untyped-def]
    return simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, rate_hz=50.0),
                    np.random.default_rng(7))


def stamps(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sec, nanosec, the seconds they stand for) of time stamps ``t``."""
    sec = np.floor(t).astype(np.int64)
    nanosec = np.round((t - sec) * 1e9).astype(np.int64)
    return sec, nanosec, sec + nanosec * 1e-9


def field_tesla(t: np.ndarray) -> np.ndarray:
    """A made-up magnetic field, tesla (about 50 µT), smooth in time."""
    return 5e-5 * np.column_stack([np.cos(0.3 * t), np.sin(0.3 * t), 0.5 + 0 * t])


def write_bag(kind: str, path: Path, streams: dict[str, tuple[str, np.ndarray, np.ndarray]],
              recorded: np.ndarray | None = None) -> Path:
    """A bag of ``streams``: topic -> (Imu, MagneticField or Temperature, t (n,), values
    (n, 6, 3 or 1)), recorded in stamp order, or of one stream at times ``recorded`` (s)."""
    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.LATEST)
    types = store.types
    header, stamp = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    vector, quaternion = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]

    def message(msgtype: str, sec: int, nanosec: int, values: np.ndarray) -> object:
        extra = {"seq": 0} if kind == "ros1" else {}
        head = header(stamp=stamp(sec=int(sec), nanosec=int(nanosec)), frame_id="imu", **extra)
        if msgtype == ros.TEMPERATURE:
            return types[msgtype](header=head, temperature=float(values[0]), variance=0.0)
        v = [vector(x=float(a), y=float(b), z=float(c)) for a, b, c in values.reshape(-1, 3)]
        if msgtype == ros.IMU:
            return types[msgtype](header=head, orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                                  orientation_covariance=np.zeros(9), linear_acceleration=v[0],
                                  linear_acceleration_covariance=np.zeros(9),
                                  angular_velocity=v[1], angular_velocity_covariance=np.zeros(9))
        return types[msgtype](header=head, magnetic_field=v[0],
                              magnetic_field_covariance=np.zeros(9))

    events = []
    for topic, (msgtype, t, values) in streams.items():
        sec, nanosec, _ = stamps(t)
        events += [(int(s) * 10**9 + int(n), topic, msgtype, s, n, row)
                   for s, n, row in zip(sec, nanosec, values, strict=True)]
    if recorded is None:
        events.sort(key=lambda event: event[0])
    else:
        events = [(int(at * 1e9), *event[1:]) for at, event in zip(recorded, events, strict=True)]
    if kind == "ros1":
        writer: Writer1 | Writer2 = Writer1(path.with_suffix(".bag"))
        serialize = store.serialize_ros1
    else:
        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.SQLITE3
                         if kind == "sqlite3" else StoragePlugin.MCAP)
        serialize = store.serialize_cdr
    with writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=store)
                       for topic, (msgtype, _, _) in streams.items()}
        for logtime, topic, msgtype, sec, nanosec, row in events:
            writer.write(connections[topic], logtime,
                         serialize(message(msgtype, sec, nanosec, row), msgtype))
    if kind == "ros1":
        return path.with_suffix(".bag")
    if kind == "mcap-file":
        return next(path.glob("*.mcap"))
    return path


def imu_bag(kind: str, path: Path, sim, mag: bool = False) -> Path:  # type: ignore[no-untyped-def]
    streams = {"/imu/data": (ros.IMU, sim.t_s, np.hstack([sim.accel_raw, sim.gyro_raw]))}
    if mag:
        streams["/imu/mag"] = (ros.MAGNETIC_FIELD, sim.t_s, field_tesla(sim.t_s))
    return write_bag(kind, path, streams)


@pytest.fixture(scope="module")
def reference(sim):  # type: ignore[no-untyped-def]
    """The calibration of the simulation's samples in memory, as a CSV would give them."""
    t = stamps(sim.t_s)[2]
    recording = Recording.from_arrays(t=t, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                      units={"accel": "m/s^2", "gyro": "rad/s"})
    return numbers(api.calibrate(recording, sensors=SENSORS).to_dict()["sensors"])


@pytest.mark.parametrize("kind", KINDS)
def test_round_trip_gives_the_csv_calibration(kind: str, sim, reference,  # type: ignore[no-untyped-def]
                                              tmp_path: Path) -> None:
    path = imu_bag(kind, tmp_path / "bag", sim, mag=True)
    recording = ros.read(path)
    assert recording.triads == ("accel", "gyro", "mag")
    assert dict(recording.units) == {"accel": "m/s^2", "gyro": "rad/s", "mag": "uT"}
    t, triads = whole(recording, rows=1000)
    np.testing.assert_array_equal(t, stamps(sim.t_s)[2])
    np.testing.assert_array_equal(triads["accel"], sim.accel_raw)
    np.testing.assert_allclose(triads["mag"], field_tesla(sim.t_s) * 1e6, rtol=1e-12)
    got = numbers(api.calibrate(recording, sensors=SENSORS).to_dict()["sensors"])
    assert len(got) == len(reference) > 20
    np.testing.assert_allclose(got, reference, rtol=1e-9, atol=1e-300)


@pytest.mark.parametrize("batch", [1, 7, 64])
def test_messages_taken_a_few_at_a_time_read_as_all_at_once(batch: int, sim, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    # Imu and MagneticField interleaved, so a batch of rosbags' messages holds both, one or
    # neither, and splits a chunk's rows anywhere.
    path = imu_bag("sqlite3", tmp_path / "bag", sim, mag=True)
    expected_t, expected = whole(ros.read(path), rows=1000)
    monkeypatch.setattr(ros, "_BATCH", batch)
    for rows in (97, 1000):
        t, triads = whole(ros.read(path), rows=rows)
        np.testing.assert_array_equal(t, expected_t)
        assert triads.keys() == expected.keys()
        for name, values in triads.items():
            np.testing.assert_array_equal(values, expected[name])


def test_field_on_its_own_clock_is_interpolated_onto_the_imu_stamps(tmp_path: Path) -> None:
    t = np.arange(0, 4, 0.01)
    imu = np.column_stack([np.sin(t), np.cos(t), 9.8 + 0 * t, 0 * t, 0 * t, 0.1 + 0 * t])
    t_mag = np.arange(0.137, 3.5, 0.04)
    path = write_bag("sqlite3", tmp_path / "bag", {
        "/imu": (ros.IMU, t, imu), "/mag": (ros.MAGNETIC_FIELD, t_mag, field_tesla(t_mag))})
    got_t, triads = whole(ros.read(path), rows=64)
    t_s, t_mag_s = stamps(t)[2], stamps(t_mag)[2]
    inside = (t_s >= t_mag_s[0]) & (t_s <= t_mag_s[-1])
    np.testing.assert_array_equal(got_t, t_s[inside])
    np.testing.assert_array_equal(triads["gyro"], imu[inside, 3:])
    expected = np.column_stack([np.interp(got_t, t_mag_s, field_tesla(t_mag)[:, k] * 1e6)
                                for k in range(3)])
    np.testing.assert_allclose(triads["mag"], expected, rtol=1e-12)


def test_topic_chooses_among_two_imus_and_none_is_refused(sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    six = np.hstack([sim.accel_raw, sim.gyro_raw])
    path = write_bag("mcap", tmp_path / "bag", {"/imu0": (ros.IMU, sim.t_s, six),
                                                "/imu1": (ros.IMU, sim.t_s, 2 * six)})
    assert ros.topics(path) == {"/imu0": ros.IMU, "/imu1": ros.IMU}
    with pytest.raises(InputError, match=r"2 Imu topics \('/imu0', '/imu1'\): pass --topic"):
        ros.read(path)
    _, triads = whole(ros.read(path, topic="/imu1"))
    np.testing.assert_array_equal(triads["accel"], 2 * sim.accel_raw)
    with pytest.raises(InputError, match="at most one of each"):
        ros.read(path, topic="/imu0,/imu1")


def test_a_missing_topic_lists_those_there_are(sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = imu_bag("ros1", tmp_path / "bag", sim, mag=True)
    with pytest.raises(InputError, match=r"no Imu, MagneticField or Temperature topic '/imu'; "
                                         r"those it has: '/imu/data', '/imu/mag'"):
        ros.read(path, topic="/imu")
    only_mag = ros.read(path, topic="/imu/mag")
    assert only_mag.triads == ("mag",)


def warm_bag(kind: str, path: Path, extra: dict | None = None):  # type: ignore[no-untyped-def]
    """A bag of a temperature ramp: Imu at 50 Hz, Temperature at 5 Hz on its own stamps."""
    sim = simulate(SimConfig(poses="random", n_poses=20, hold_s=3.0, rate_hz=50.0,
                             temperature_c=(10.0, 50.0),
                             accel_temp_bias=(0.01, -0.02, 0.005, *[0.0] * 6)),
                   np.random.default_rng(5))
    slow = sim.t_s[::10] + 0.003
    ramp = np.interp(slow, sim.t_s, sim.temperature_c)
    streams = {"/imu/data": (ros.IMU, sim.t_s, np.hstack([sim.accel_raw, sim.gyro_raw])),
               "/imu/temperature": (ros.TEMPERATURE, slow, ramp[:, None]), **(extra or {})}
    return write_bag(kind, path, streams), sim, stamps(slow)[2], ramp


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_a_temperature_topic_calibrates_as_the_csv_with_its_column(
        kind: str, tmp_path: Path) -> None:
    """The Temperature topic, joined onto the Imu stamps, travels as the CSV's temp column:
    the same fit as that CSV, its temperature terms included."""
    path, sim, slow, ramp = warm_bag(kind, tmp_path / "bag")
    recording = ros.read(path)
    assert recording.temperature == "stated" and recording.notes == ()
    assert ros.read(path, topic="/imu/data").temperature is None  # --topic names what is read
    chunks = list(recording.chunks(333))
    t = np.concatenate([c.t for c in chunks])
    temperature = np.concatenate([c.temperature for c in chunks])
    inside = (stamps(sim.t_s)[2] >= slow[0]) & (stamps(sim.t_s)[2] <= slow[-1])
    np.testing.assert_array_equal(t, stamps(sim.t_s)[2][inside])
    np.testing.assert_allclose(temperature, np.interp(t, slow, ramp), rtol=1e-12)
    csv_side = Recording.from_arrays(t=t, accel=sim.accel_raw[inside],
                                     gyro=sim.gyro_raw[inside],
                                     units={"accel": "m/s^2", "gyro": "rad/s"},
                                     temperature_c=temperature)
    want = api.calibrate(csv_side, sensors=SENSORS).to_dict()
    got = api.calibrate(recording, sensors=SENSORS).to_dict()
    assert got["sensors"]["accel"]["thermal"]["order"] >= 1
    np.testing.assert_allclose(numbers(got["sensors"]), numbers(want["sensors"]), rtol=1e-9,
                               atol=1e-300)


def test_a_nan_or_a_second_temperature_topic_is_noted_not_read(tmp_path: Path) -> None:
    t = np.arange(0, 2, 0.01)
    imu = (ros.IMU, t, np.tile([0.0, 0.0, 9.8, 0.0, 0.0, 0.0], (len(t), 1)))
    nan = np.full((len(t), 1), 25.0)
    nan[3] = np.nan
    path = write_bag("ros1", tmp_path / "nan", {"/imu": imu, "/temp": (ros.TEMPERATURE, t, nan)})
    recording = ros.read(path)
    assert recording.temperature is None
    assert recording.notes == ("temperature not read: topic /temp is NaN or infinite in 1 of "
                               f"{len(t)} messages",)
    assert len(whole(recording)[0]) == len(t)
    two = write_bag("ros1", tmp_path / "two", {
        "/imu": imu, "/cpu": (ros.TEMPERATURE, t, np.full((len(t), 1), 60.0)),
        "/temp": (ros.TEMPERATURE, t, np.full((len(t), 1), 25.0))})
    recording = ros.read(two)
    assert recording.temperature is None
    assert recording.notes == ("temperature not read: 2 Temperature topics ('/cpu', '/temp'); "
                               "name the IMU's in --topic to read it",)
    named = ros.read(two, topic="/imu,/temp")
    assert named.temperature == "stated"
    np.testing.assert_array_equal(np.concatenate([c.temperature for c in named.chunks()]),
                                  np.full(len(t), 25.0))
    with pytest.raises(InputError, match="without an Imu topic"):
        ros.read(two, topic="/temp")
    unstamped = write_bag("ros1", tmp_path / "zero", {
        "/imu": (ros.IMU, t + 100.0, imu[2]),
        "/temp": (ros.TEMPERATURE, 0 * t, np.ones((len(t), 1)))})
    recording = ros.read(unstamped)
    assert recording.temperature is None and len(whole(recording)[0]) == len(t)
    assert recording.notes == ("temperature not read: topic /temp ends (t = 0.000 s) before "
                               "topic /imu starts (t = 100.000 s): its stamps are on another "
                               "clock",)


def test_instance_is_refused(sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError, match="no sensor instances"):
        ros.read(imu_bag("sqlite3", tmp_path / "bag", sim), instance=1)


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap-file"])
def test_a_truncated_bag_is_a_format_error(kind: str, sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = imu_bag(kind, tmp_path / "bag", sim)
    storage = path if path.is_file() else next(p for p in path.iterdir() if p.suffix == ".db3")
    storage.write_bytes(storage.read_bytes()[:storage.stat().st_size // 2])
    with pytest.raises(FormatError, match="truncated or corrupt") as err:
        list(ros.read(path).chunks())
    assert "\n" not in str(err.value)


def test_time_going_back_is_a_format_error(tmp_path: Path) -> None:
    t = np.array([1.0, 1.01, 1.02, 1.015, 1.03])
    imu = np.tile([0, 0, 9.8, 0, 0, 0], (5, 1)).astype(float)
    path = write_bag("sqlite3", tmp_path / "bag", {"/imu": (ros.IMU, t, imu)},
                     recorded=np.arange(5.0))
    with pytest.raises(FormatError, match=r"topic /imu time goes back at sample 3"):
        list(ros.read(path).chunks())


def test_not_a_bag(tmp_path: Path) -> None:
    path = tmp_path / "x.bag"
    path.write_text("t,ax,ay,az\n")
    with pytest.raises(FormatError, match="neither a ROS 1 bag"):
        ros.read(path)


def test_without_rosbags_it_says_how_to_install(monkeypatch: pytest.MonkeyPatch,
                                                tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "rosbags", None)
    with pytest.raises(InputError, match=r"install it with pip install 'fieldcal\[ros\]'"):
        ros.read(tmp_path / "x.bag")


@pytest.mark.parametrize("kind", ["ros1", "cdr", "cdr-big-endian"])
def test_decoding_in_bulk_matches_rosbags_deserialiser(kind: str) -> None:
    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.LATEST)
    types, rng = store.types, np.random.default_rng(2)
    raws, expected = {ros.IMU: [], ros.MAGNETIC_FIELD: []}, {ros.IMU: [], ros.MAGNETIC_FIELD: []}
    for i, frame in enumerate(["", "a", "imu", "imu_link", "base_imu_link_0", "x" * 9] * 3):
        values = rng.normal(size=6)
        sec, nanosec = 1_700_000_000 + i, int(rng.integers(0, 10**9))
        head = types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame,
            **({"seq": i} if kind == "ros1" else {}))
        vec = [types["geometry_msgs/msg/Vector3"](x=a, y=b, z=c) for a, b, c in
               values.reshape(2, 3)]
        noise = rng.normal(size=9)
        messages = {
            ros.IMU: types[ros.IMU](
                header=head, orientation=types["geometry_msgs/msg/Quaternion"](
                    x=0.1, y=0.2, z=0.3, w=0.9), orientation_covariance=noise,
                angular_velocity=vec[1], angular_velocity_covariance=noise,
                linear_acceleration=vec[0], linear_acceleration_covariance=noise),
            ros.MAGNETIC_FIELD: types[ros.MAGNETIC_FIELD](
                header=head, magnetic_field=vec[0], magnetic_field_covariance=noise)}
        for msgtype, msg in messages.items():
            raw = (store.serialize_ros1(msg, msgtype) if kind == "ros1" else
                   store.serialize_cdr(msg, msgtype, little_endian=kind == "cdr"))
            raws[msgtype].append(bytes(raw))
            row = [*values] if msgtype == ros.IMU else [*values[:3]]
            expected[msgtype].append([sec + nanosec * 1e-9, *row])
    deserialize = store.deserialize_ros1 if kind == "ros1" else store.deserialize_cdr
    calls = []

    def counted(raw: bytes, msgtype: str) -> object:
        calls.append(msgtype)
        return deserialize(raw, msgtype)

    for msgtype in raws:
        got = ros._decode(raws[msgtype], msgtype, kind == "ros1", counted)
        np.testing.assert_array_equal(got, expected[msgtype])
    # Little-endian messages in bulk; big-endian ones, one by one, by rosbags.
    assert len(calls) == (36 if kind == "cdr-big-endian" else 0)


def test_a_folder_without_metadata_is_no_bag(tmp_path: Path) -> None:
    with pytest.raises(FormatError, match="folder without metadata.yaml, not a ROS 2 bag"):
        ros.read(tmp_path)


@pytest.mark.parametrize("seed", range(8))
def test_a_mangled_bag_reads_or_fails_in_one_line(seed: int, sim, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = imu_bag("ros1" if seed % 2 else "mcap-file", tmp_path / "bag", sim, mag=True)
    rng = np.random.default_rng(seed)
    data = bytearray(path.read_bytes())
    for at in rng.integers(0, len(data), rng.integers(1, 20)):
        data[at] = int(rng.integers(0, 256))
    path.write_bytes(bytes(data[:int(rng.integers(1, len(data)))] if seed % 3 == 0 else data))
    try:
        for _ in ros.read(path).chunks():
            pass
    except InputError as err:  # FormatError, or a topic or instance lost
        assert "\n" not in str(err)


@pytest.mark.parametrize("value", [1e200, -1e101])
def test_a_value_beyond_1e100_is_refused_as_in_a_csv(value: float, tmp_path: Path) -> None:
    """The robotics readers took 1e200 where a CSV refuses values beyond 1e100."""
    t = np.arange(5.0) * 0.01 + 1.0
    imu = np.tile([0, 0, 9.8, 0, 0, 0], (5, 1)).astype(float)
    imu[3, 1] = value
    path = write_bag("mcap-file", tmp_path / "bag", {"/imu": (ros.IMU, t, imu)})
    with pytest.raises(FormatError) as err:
        list(ros.read(path).chunks())
    assert str(err.value) == (f"{path}: topic /imu sample 3 holds a NaN or infinite value, or "
                              "one beyond 1e+100: repair or trim the log.")


@pytest.mark.parametrize(("record", "length", "shown"), [
    ("inner", 2**64 - 1, "Python int too large to convert to C ssize_t"),
    ("header", 2**62, "MemoryError")])
def test_an_mcap_record_length_past_any_file_is_a_format_error(record: str, length: int,
                                                              shown: str, sim,  # type: ignore[no-untyped-def]
                                                              tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]
                                                              ) -> None:
    """A record given a length no file has: the first record of the first (uncompressed)
    chunk, whose seek raised OverflowError in rosbags, or the file's Header record, whose read
    raised MemoryError (both exit 1)."""
    import struct

    from fieldcal.cli import run

    path = imu_bag("mcap-file", tmp_path / "bag", sim)
    data = bytearray(path.read_bytes())
    at = 8  # after the magic: records of an opcode byte, a u64 length and their content
    if record == "inner":
        while data[at] != 0x06:  # the first Chunk
            at += 9 + struct.unpack_from("<Q", data, at + 1)[0]
        content = at + 9
        compression = struct.unpack_from("<I", data, content + 28)[0]
        assert data[content + 32:content + 32 + compression] == b""  # records as they are
        at = content + 32 + compression + 8
    data[at + 1:at + 9] = struct.pack("<Q", length)
    path.write_bytes(bytes(data))
    assert run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err == (f"error: {path} is truncated or corrupt ({shown}): "
                                       "recover it (mcap recover) or record it again.\n")


def test_a_duration_of_text_in_the_metadata_is_a_format_error(sim, tmp_path: Path,  # type: ignore[no-untyped-def]
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    """The fuzzer's ROS 2 bag: its metadata.yaml gave the duration as text, which rosbags adds
    a number to (TypeError, exit 1)."""
    import re

    from fieldcal.cli import run

    path = imu_bag("sqlite3", tmp_path / "bag", sim)
    metadata = path / "metadata.yaml"
    text, count = re.subn(r"(duration:\s*nanoseconds:) *\d+", r"\1 55(8", metadata.read_text(),
                          count=1)
    assert count == 1
    metadata.write_text(text)
    assert run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {path} is truncated or corrupt (")
