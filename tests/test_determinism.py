"""The same log gives the same calibration from every format and however it is split (issue 20).

The samples are a simulated accel + gyro + mag log as a ROS 2 bag gives them back (time
``sec + nanosec·1e-9``, the field in µT), written again as CSV (shortest round-trip text),
Parquet, Feather and HDF5, so every file holds the same doubles. Each is calibrated whole and
read in other chunk sizes; the calibration files must be equal, every number to the bit,
apart from where they came from (``created``, ``source``, ``input``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fieldcal import api
from fieldcal.apply import LEVEL_ROWS, apply, format_rows
from fieldcal.errors import InputError
from fieldcal.io import formats
from fieldcal.recording import Recording
from fieldcal.simulate import MagConfig, SimConfig, simulate

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
feather = pytest.importorskip("pyarrow.feather")
h5py = pytest.importorskip("h5py")
pytest.importorskip("rosbags")

from test_io_ros import write_bag  # noqa: E402

from fieldcal.io import ros  # noqa: E402

NAMES = ["t", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"]
SENSORS = ("accel", "gyro", "mag")
UNITS = {"accel": "m/s^2", "gyro": "rad/s", "mag": "uT"}
RATES = (100.0, 1000.0)


def _chunked(recording: Recording, rows: int) -> Recording:
    """The recording read ``rows`` at a time, whatever its callers ask for."""
    read = recording.chunks
    return dataclasses.replace(recording, _read=lambda _rows: read(rows))


def _calibrated(recording: Recording) -> dict:
    """The calibration file's content, without where it came from."""
    doc = api.calibrate(recording, sensors=SENSORS).to_dict()
    for key in ("created", "source", "input"):
        doc.pop(key, None)
    return doc


def _samples(recording: Recording) -> np.ndarray:
    chunks = list(recording.chunks())
    return np.column_stack([np.concatenate([c.t for c in chunks])]
                           + [np.concatenate([c.triads[n] for c in chunks])
                              for n in ("accel", "gyro", "mag")])


@pytest.fixture(scope="module", params=RATES, ids=lambda rate: f"{rate:g}Hz")
def files(request, tmp_path_factory) -> dict[str, Path]:
    """One log in every format: the ROS 2 bag first, then the same doubles in table files."""
    rate = request.param
    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, rate_hz=rate,
                             mag=MagConfig()), np.random.default_rng(4))
    folder = tmp_path_factory.mktemp(f"log{rate:g}")
    bag = write_bag("sqlite3", folder / "bag", {
        "/imu/data": (ros.IMU, sim.t_s, np.hstack([sim.accel_raw, sim.gyro_raw])),
        "/imu/mag": (ros.MAGNETIC_FIELD, sim.t_s, sim.mag_raw * 1e-6)})
    data = _samples(formats.read(bag))
    (folder / "log.csv").write_text(",".join(NAMES) + "\n" + format_rows(data, ["%r"] * 10),
                                    encoding="utf-8")
    table = pa.table({n: data[:, i] for i, n in enumerate(NAMES)})
    pq.write_table(table, folder / "log.parquet", row_group_size=7919)
    feather.write_feather(table, folder / "log.feather", chunksize=12_345)
    with h5py.File(folder / "log.h5", "w") as file:
        for i, name in enumerate(NAMES):
            file.create_dataset(name, data=data[:, i], chunks=(4096,))
    return {"bag": bag, **{suffix: folder / f"log.{suffix}"
                           for suffix in ("csv", "parquet", "feather", "h5")}}


def _recording(path: Path) -> Recording:
    recording = formats.read(path)
    return recording if path.is_dir() else recording.with_units(**UNITS)


def test_every_format_and_chunking_gives_the_same_calibration(files):
    reference = _calibrated(_recording(files["bag"]))
    assert set(reference["sensors"]) == set(SENSORS)
    for name, path in files.items():
        recording = _recording(path)
        assert np.array_equal(_samples(recording), _samples(_recording(files["bag"]))), name
        # Every chunking of the CSV, whose reader sizes its chunks by the line length.
        for rows in (None, 997, 20_000, 123_457) if name == "csv" else (None, 20_000):
            got = _calibrated(recording if rows is None else _chunked(recording, rows))
            assert got == reference, (name, rows)


@pytest.fixture(scope="module")
def small():
    """A 100 Hz accel + gyro + mag log in memory, with its calibration read whole."""
    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, mag=MagConfig()),
                   np.random.default_rng(5))
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                      mag=sim.mag_raw, units=UNITS)
    return recording, _calibrated(recording)


@settings(max_examples=8, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.integers(min_value=50, max_value=60_000))
def test_any_chunk_size_gives_the_same_calibration(small, rows):
    recording, reference = small
    assert _calibrated(_chunked(recording, rows)) == reference


def test_the_magnetometer_keeps_the_same_samples_when_thinned(monkeypatch):
    """Thinned to a cap the samples between holds cross at different chunks: the same kept."""
    from fieldcal.pipeline import mag as mag_pipeline

    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, mag=MagConfig()),
                   np.random.default_rng(6))
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                      mag=sim.mag_raw, units=UNITS)
    monkeypatch.setattr(mag_pipeline, "MAG_MAX_SAMPLES", 700)
    kept = [mag_pipeline.analyse_mag(r).samples
            for r in (recording, _chunked(recording, 333), _chunked(recording, 4_001))]
    assert kept[0].thinned > 1
    for other in kept[1:]:
        assert other.thinned == kept[0].thinned
        assert np.array_equal(other.raw, kept[0].raw) and np.array_equal(other.at, kept[0].at)


def test_a_knocked_hold_needs_no_second_read():
    """A window over a hold the detector rejects was a second read of the whole log."""
    sim = simulate(SimConfig(disturbed_poses=6, hold_s=6.0), np.random.default_rng(3))
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw)
    read, reads = recording.chunks, []

    def counted(rows):
        reads.append(rows)
        yield from read(rows)

    calibration = api.calibrate(dataclasses.replace(recording, _read=counted),
                                sensors=("accel", "gyro"))
    assert calibration.gyro is not None and calibration.gyro.rotation.motions > 0
    assert len(reads) == 1


@pytest.mark.parametrize("triads", [("accel", "gyro", "mag"), ("mag",), ("gyro", "mag")])
def test_a_log_with_a_magnetometer_is_read_once(triads):
    """The magnetometer's holds are known once the log is detected: its rows were kept."""
    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, mag=MagConfig(),
                             accel="accel" in triads, gyro="gyro" in triads),
                   np.random.default_rng(7))
    recording = Recording.from_arrays(
        t=sim.t_s, units={name: UNITS[name] for name in triads},
        **{name: getattr(sim, f"{name}_raw") for name in triads})
    read, reads = recording.chunks, []

    def counted(rows):
        reads.append(rows)
        yield from read(rows)

    calibration = api.calibrate(dataclasses.replace(recording, _read=counted),
                                sensors=("accel", "mag") if "accel" in triads else ("mag",))
    assert calibration.mag is not None
    assert len(reads) == 1


def test_the_magnetometer_reads_the_log_again_for_rows_not_kept():
    """A reduction without ``keep_mag`` costs the magnetometer a read, not its samples."""
    from fieldcal import pipeline

    sim = simulate(SimConfig(hold_s=3.0, rest_s=2.0, move_s=1.0, mag=MagConfig()),
                   np.random.default_rng(8))
    recording = Recording.from_arrays(t=sim.t_s, accel=sim.accel_raw, gyro=sim.gyro_raw,
                                      mag=sim.mag_raw, units=UNITS)
    kept, read = (pipeline.analyse_mag(recording, pipeline.analyse(
        recording, gravity=9.81, keep_mag=keep)).samples for keep in (True, False))
    assert len(read.raw) > 100 and read.rest_noise is not None
    assert np.array_equal(kept.raw, read.raw) and np.array_equal(kept.at, read.at)
    assert kept.rest_noise == read.rest_noise and kept.thinned == read.thinned


def test_apply_writes_the_same_samples_from_every_format_and_chunking(files, tmp_path):
    """``apply`` of one calibration to the log in each format and chunk size: one output."""
    calibration = api.calibrate(_recording(files["bag"]), sensors=SENSORS)
    reference = None
    for name, path in files.items():
        recording = _recording(path)
        for rows in (None, 997, 20_000, 123_457):
            output = tmp_path / f"{name}-{rows}.parquet"
            apply(calibration, recording if rows is None else _chunked(recording, rows), output)
            table = pq.read_table(output)
            got = np.column_stack([table.column(n).to_numpy() for n in table.column_names])
            if reference is None:
                reference = got
            assert np.array_equal(got, reference), (name, rows)


@pytest.mark.parametrize("far_first", [False, True], ids=["far-later", "far-first"])
def test_apply_judges_the_level_on_the_same_rows_however_split(small, tmp_path, far_first):
    """The level check's rows are the first LEVEL_ROWS, not the first chunk's.

    130,000 rows, 30,000 of them reading twice gravity once calibrated: first (refused, the
    first LEVEL_ROWS rows read a median 2 g) or after (accepted). Judged on the first chunk,
    997 rows of the first were refused and 123,457 accepted, and the other way round.
    """
    recording, _ = small
    calibration = api.calibrate(recording, sensors=("accel",))
    raw = np.resize(np.concatenate([c.triads["accel"] for c in recording.chunks()]),
                    (130_000, 3))
    far = np.arange(len(raw)) < 30_000 if far_first else np.arange(len(raw)) >= 30_000
    assert 30_000 < LEVEL_ROWS < 123_457
    offset = calibration.accel.offset
    raw[far] = offset + 2.0 * (raw[far] - offset)
    log = Recording.from_arrays(rate_hz=100.0, accel=raw, units={"accel": UNITS["accel"]})
    written = []
    for rows in (997, 20_000, 123_457):
        output = tmp_path / f"{rows}.parquet"
        if far_first:
            with pytest.raises(InputError, match="reads a median 19.6 m/s.2 where gravity"):
                apply(calibration, _chunked(log, rows), output)
            assert not output.exists()
            continue
        assert apply(calibration, _chunked(log, rows), output) == len(raw)
        table = pq.read_table(output)
        written.append(np.column_stack([c.to_numpy() for c in table.columns]))
    for other in written[1:]:
        assert np.array_equal(other, written[0])


def test_a_temperature_from_a_bag_or_a_csv_column_gives_the_same_calibration(tmp_path):
    """A ROS 2 bag's Temperature topic and a CSV's temp_c column of the same doubles: one
    calibration, its temperature terms included (issue 23)."""
    sim = simulate(SimConfig(poses="random", n_poses=20, hold_s=3.0, rate_hz=50.0,
                             temperature_c=(10.0, 50.0),
                             accel_temp_bias=(0.01, -0.02, 0.005, *[0.0] * 6)),
                   np.random.default_rng(5))
    bag = write_bag("sqlite3", tmp_path / "bag", {
        "/imu/data": (ros.IMU, sim.t_s, np.hstack([sim.accel_raw, sim.gyro_raw])),
        "/imu/temperature": (ros.TEMPERATURE, sim.t_s[::5], sim.temperature_c[::5, None])})
    from_bag = formats.read(bag)
    chunks = list(from_bag.chunks())
    data = np.column_stack([np.concatenate([c.t for c in chunks])]
                           + [np.concatenate([c.triads[n] for c in chunks])
                              for n in ("accel", "gyro")]
                           + [np.concatenate([c.temperature for c in chunks])])
    csv = tmp_path / "log.csv"
    csv.write_text("t,ax,ay,az,gx,gy,gz,temp_c\n" + format_rows(data, ["%r"] * 8),
                   encoding="utf-8")
    from_csv = formats.read(csv).with_units(accel="m/s^2", gyro="rad/s")
    options = {"sensors": ("accel", "gyro")}
    docs = [api.calibrate(r, **options).to_dict() for r in (from_bag, from_csv)]
    for doc in docs:
        for key in ("created", "source", "input"):
            doc.pop(key, None)
    assert docs[0]["sensors"]["accel"]["thermal"]["order"] >= 1
    assert docs[0] == docs[1]
