"""Table readers: each ecosystem's own writer gives the samples, and the calibration, of a CSV."""

from pathlib import Path

import numpy as np
import pytest

from fieldcal import api, cli, simulate
from fieldcal.apply import format_rows
from fieldcal.errors import FormatError, InputError
from fieldcal.io import formats

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
feather = pytest.importorskip("pyarrow.feather")
h5py = pytest.importorskip("h5py")
scipy_io = pytest.importorskip("scipy.io")

MPU = Path("/work/shared/data/mpu6050_hmc5883l/set-2")
NAMES = ["t", "ax", "ay", "az", "gx", "gy", "gz"]


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A simulated accel + gyro log: its samples and the same samples as a canonical CSV."""
    sim = simulate.simulate(simulate.SimConfig(), np.random.default_rng(7))
    data = np.column_stack([sim.t_s, sim.accel_raw, sim.gyro_raw])
    path = tmp_path_factory.mktemp("log") / "log.csv"
    path.write_text(",".join(NAMES) + "\n" + format_rows(data, ["%r"] * 7), encoding="utf-8")
    return data, path


@pytest.fixture(scope="module")
def reference(log):
    return api.calibrate(formats.read(log[1]))


def _samples(recording, rows=1000):
    chunks = list(recording.chunks(rows))
    return np.column_stack([np.concatenate([c.t for c in chunks])]
                           + [np.concatenate([c.triads[n] for c in chunks])
                              for n in recording.triads])


def _same_calibration(recording, reference):
    fitted = api.calibrate(recording).accel.model
    for name in ("bias", "scale", "alpha", "beta", "gamma"):
        got = np.asarray(getattr(fitted, name))
        want = np.asarray(getattr(reference.accel.model, name))
        assert np.allclose(got, want, rtol=1e-9, atol=0), name


def test_parquet_written_by_pyarrow_reads_as_its_csv(tmp_path, log, reference):
    data, csv = log
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({n: data[:, i] for i, n in enumerate(NAMES)}), path,
                   row_group_size=4000)
    recording = formats.read(path)
    assert recording.triads == ("accel", "gyro") and recording.time == "column"
    assert np.array_equal(_samples(recording), _samples(formats.read(csv)))
    assert np.array_equal(_samples(recording, rows=777), data)
    _same_calibration(recording, reference)


def test_feather_written_by_pyarrow_reads_as_its_csv(tmp_path, log):
    data, _ = log
    path = tmp_path / "log.feather"
    feather.write_feather(pa.table({n: data[:, i] for i, n in enumerate(NAMES)}), path,
                          chunksize=5000)
    assert np.array_equal(_samples(formats.read(path), rows=3000), data)


def test_hdf5_written_by_h5py_reads_as_its_csv(tmp_path, log, reference):
    data, _ = log
    path = tmp_path / "log.h5"
    with h5py.File(path, "w") as file:
        group = file.create_group("imu")
        group["time"] = data[:, 0]
        group.create_dataset("accel", data=data[:, 1:4], chunks=(1000, 3))
        group["gyroscope"] = data[:, 4:7].T  # 3 x N reads as N x 3
    recording = formats.read(path, topic="/imu", columns={"t": "time"})
    assert np.array_equal(_samples(recording, rows=999), data)
    _same_calibration(recording, reference)
    with pytest.raises(InputError, match="only the groups imu: read one with --topic"):
        formats.read(path, columns={"t": "time"})


@pytest.mark.parametrize("rows", [997, 4096, 20_000])
def test_hdf5_vectors_of_every_shape_and_type_read_in_any_slices(tmp_path, log, rows):
    """Chunked, compressed, (N,), (N, 1) and (1, N), float32 and int16: read as float64.

    Slices of any length cross the datasets' chunks (4096 samples) anywhere; a triad with its
    own stamps (N x 4) in the same file is read alongside the vectors from one open file.
    """
    data, _ = log
    counts = np.round(data[:, 4:7] * 1000).astype(np.int16)
    path = tmp_path / "shapes.h5"
    with h5py.File(path, "w") as file:
        file.create_dataset("t", data=data[:, 0], chunks=(4096,), compression="gzip")
        file.create_dataset("ax", data=data[:, 1:2], chunks=(4096, 1))
        file.create_dataset("ay", data=data[None, :, 2], chunks=(1, 4096))
        file.create_dataset("az", data=data[:, 3].astype(np.float32), chunks=(4096,))
        for i, name in enumerate(["gx", "gy", "gz"]):
            file.create_dataset(name, data=counts[:, i], chunks=(4096,), shuffle=True)
        file.create_dataset("mag", data=np.column_stack([data[::2, 0], data[::2, 1:4]]),
                            chunks=(1500, 4))
    want = np.column_stack([data[:, :3], data[:, 3].astype(np.float32), counts])
    recording = formats.read(path, sensors=["accel", "gyro"])
    assert np.array_equal(_samples(recording, rows=rows), want)
    both = formats.read(path)
    assert both.triads == ("accel", "gyro", "mag")
    got = _samples(both, rows=rows)
    assert np.array_equal(got[:, :7], want[:len(got)])
    assert np.allclose(got[::2, 7:], data[::2, 1:4][:len(got[::2])])


def test_matlab_text_is_no_triad(tmp_path, log):
    data, _ = log
    path = tmp_path / "labelled.h5"
    with h5py.File(path, "w") as file:
        file["accel"] = data[:, 1:4]
        # A 3 x 5 char matrix (three names) would read as 5 samples of a second accel.
        label = file.create_dataset("accelNames", data=np.full((3, 5), ord("a"), "<u2"))
        label.attrs["MATLAB_class"] = np.bytes_(b"char")
    assert formats.describe(path).where == {"accel": f"accel ({len(data)}x3)"}


def test_hdf5_columns_as_named_vectors(tmp_path, log):
    data, _ = log
    path = tmp_path / "columns.h5"
    with h5py.File(path, "w") as file:
        for i, name in enumerate(["t", "acc_x", "acc_y", "acc_z"]):
            file[name] = data[:, i]
    recording = formats.read(path, columns={"ax": "acc_x", "ay": "acc_y", "az": "acc_z"})
    assert np.array_equal(_samples(recording), data[:, :4])


def test_mat5_written_by_savemat_reads_as_its_csv(tmp_path, log, reference):
    data, _ = log
    path = tmp_path / "log.mat"
    scipy_io.savemat(path, {"t": data[:, 0], "accel": data[:, 1:4], "gyro": data[:, 4:7]})
    recording = formats.read(path)
    assert np.array_equal(_samples(recording), data)
    _same_calibration(recording, reference)


def test_triads_on_their_own_time_bases_are_interpolated_onto_accel(tmp_path):
    t_accel = np.arange(0, 10, 0.01)
    t_mag = np.arange(0.013, 9.5, 1 / 75)
    accel = np.column_stack([np.sin(t_accel), np.cos(t_accel), t_accel])
    mag = np.column_stack([t_mag, 2 * t_mag, -t_mag])  # linear: interpolation is exact
    (tmp_path / "rec").mkdir()
    with h5py.File(tmp_path / "rec" / "a.h5", "w") as file:
        file["accelBuffer"] = np.vstack([t_accel, accel.T])  # 4 x N: t, x, y, z
    with h5py.File(tmp_path / "rec" / "m.h5", "w") as file:
        file["compass"] = np.column_stack([t_mag, mag])  # N x 4
    recording, source = formats.open_source(tmp_path / "rec")
    got = _samples(recording, rows=97)
    inside = (t_accel >= t_mag[0]) & (t_accel <= t_mag[-1])
    assert np.array_equal(got[:, :4], np.column_stack([t_accel, accel])[inside])
    assert np.allclose(got[:, 4:], np.column_stack([t_accel, 2 * t_accel, -t_accel])[inside],
                       rtol=0, atol=1e-12)
    assert "mag linearly interpolated onto accel" in source.line()
    alone = formats.read(tmp_path / "rec", sensors=["mag"])
    assert np.array_equal(_samples(alone), np.column_stack([t_mag, mag]))


@pytest.mark.skipif(not MPU.is_dir(), reason="mpu6050_hmc5883l data set absent")
def test_real_matlab_73_recording_folder():
    folder = MPU / "full-sphere"
    recording, source = formats.open_source(folder, units={"accel": "g", "gyro": "deg/s"})
    assert recording.triads == ("accel", "gyro", "mag")
    with h5py.File(folder / "mpu6050_accelerometer.mat") as file:
        accel = file["accelBuffer"][()].T
    with h5py.File(folder / "hmc5883l_compass.mat") as file:
        mag = file["compassBuffer"][()].T
    got = _samples(recording, rows=2048)
    kept = accel[:, 0] >= mag[0, 0]  # the compass starts 4 ms after the accelerometer
    assert np.array_equal(got[:, :4], accel[kept])
    expected = np.column_stack([np.interp(accel[kept, 0], mag[:, 0], mag[:, k])
                                for k in (1, 2, 3)])
    assert np.allclose(got[:, 7:], expected, rtol=0, atol=1e-15)
    assert source.format == "folder of MATLAB v7.3" and "compassBuffer" in source.line()
    single = formats.describe(folder / "mpu6050_gyroscope.mat")
    assert single.samples == 10528 and single.where == {"gyro": "gyroBuffer (10528x4: t,x,y,z)"}


def test_parquet_without_the_columns_says_which_it_has(tmp_path):
    path = tmp_path / "other.parquet"
    pq.write_table(pa.table({"time": [0.0, 0.1], "acc_x": [1.0, 2.0]}), path)
    with pytest.raises(FormatError, match=r"no complete sensor triad.*time, acc_x") as err:
        formats.read(path)
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match="has no column acc_q"):
        formats.read(path, columns={"ax": "acc_q"})


@pytest.mark.parametrize("kind", ["parquet", "h5"])
def test_a_truncated_file_is_one_line_exit_2(tmp_path, log, kind, capsys):
    data, _ = log
    path = tmp_path / f"log.{kind}"
    if kind == "parquet":
        pq.write_table(pa.table({n: data[:, i] for i, n in enumerate(NAMES)}), path)
    else:
        with h5py.File(path, "w") as file:
            file["accel"] = data[:, 1:4]
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(FormatError, match="truncated") as err:
        list(formats.read(path).chunks())
    assert "\n" not in str(err.value)


def test_nan_in_a_table_names_the_sample(tmp_path):
    values = np.ones((10, 3))
    values[6, 1] = np.nan
    path = tmp_path / "nan.parquet"
    pq.write_table(pa.table({"ax": values[:, 0], "ay": values[:, 1], "az": values[:, 2]}), path)
    with pytest.raises(FormatError, match="accel at sample 6 is NaN"):
        list(formats.read(path).chunks(4))


def test_a_missing_extra_names_the_pip_install(tmp_path, monkeypatch, log):
    data, _ = log
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({n: data[:10, i] for i, n in enumerate(NAMES)}), path)
    import importlib

    real = importlib.import_module

    def without_pyarrow(name, *args):
        if name.startswith("pyarrow"):
            raise ImportError(f"No module named {name!r}")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", without_pyarrow)
    with pytest.raises(InputError, match=r"needs pyarrow.*pip install 'fieldcal\[parquet\]'"):
        formats.read(path)


def test_wrong_units_are_one_line_and_lose_nothing(tmp_path, log, reference):
    data, _ = log
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({n: data[:, i] for i, n in enumerate(NAMES)}), path)
    for units, message in (({"accel": "furlongs"}, "Unknown accel unit 'furlongs'"),
                           ({"acel": "g"}, "Units are given per triad"),
                           ({"mag": "uT"}, "has no mag triad")):
        with pytest.raises(InputError, match=message) as err:
            formats.read(path, units=units)
        assert "\n" not in str(err.value)
    # Through the command line: exit 2, and the calibration file already there is kept.
    calibration = tmp_path / "log.cal.json"
    reference.save(calibration)
    before = calibration.read_bytes()
    code = cli.run(["calibrate", str(log[1]), "-o", str(calibration), "--accel-units", "furlong"])
    assert code == 2 and calibration.read_bytes() == before


# Issue 17: bad tables exit 2 in one line, never a wrong output or an internal error


def _calibration(tmp_path, log):
    cal = tmp_path / "log.cal.json"
    assert cli.run(["calibrate", str(log[1]), "-o", str(cal), "-q"]) == 0
    return cal


@pytest.mark.parametrize("kind", ["parquet", "feather"])
def test_a_repeated_column_name_is_refused_naming_it(tmp_path, log, kind, capsys):
    """t,ax,...,gz,ax made apply write calibrated ax into ay (Parquet), exit 1 (Feather)."""
    data, _ = log
    cal = _calibration(tmp_path, log)
    table = pa.table([pa.array(data[:, i]) for i in range(7)] + [pa.array(data[:, 1])],
                     names=[*NAMES, "ax"])
    path = tmp_path / f"dup.{kind}"
    (pq.write_table if kind == "parquet" else feather.write_feather)(table, path)
    out = tmp_path / "out.csv"
    capsys.readouterr()
    assert cli.run(["apply", str(cal), str(path), "-o", str(out)]) == 2
    assert capsys.readouterr().err == (f"error: {path} has 2 columns named ax: which one is ax "
                                       "is ambiguous; rename the others.\n")
    assert not out.exists()


def test_columns_equal_but_for_case_are_refused_too(tmp_path, log):
    data, _ = log
    path = tmp_path / "case.parquet"
    pq.write_table(pa.table({"t": data[:, 0], "AX": data[:, 1], "Ax": data[:, 1],
                             "ay": data[:, 2], "az": data[:, 3]}), path)
    # The column spellings see it first: two columns that both read as ax.
    with pytest.raises(InputError, match="the columns AX and Ax both read as ax: choose one"):
        formats.read(path)


@pytest.mark.parametrize("kind", ["parquet", "feather"])
@pytest.mark.parametrize(("values", "shown"), [
    (["1.0"] * 5, "string"), ([[1.0]] * 5, "list<"),
    ([{"a": 1.0}] * 5, "struct<a: double>"), ([b"\x00"] * 5, "binary"), ([True] * 5, "bool")])
def test_a_column_of_non_numbers_is_one_line_exit_2(tmp_path, kind, values, shown, capsys):
    path = tmp_path / f"text.{kind}"
    table = pa.table({"ax": np.ones(5), "ay": pa.array(values), "az": np.ones(5)})
    (pq.write_table if kind == "parquet" else feather.write_feather)(table, path)
    assert cli.run(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: column ay holds {shown}") and err.endswith(
        " values, not numbers: write it as integers or floats (time as seconds).\n")


def test_a_rate_beyond_1_mhz_is_refused_for_a_table(tmp_path, log, capsys):
    data, _ = log
    path = tmp_path / "untimed.parquet"
    pq.write_table(pa.table({n: data[:, i] for i, n in enumerate(NAMES) if n != "t"}), path)
    assert cli.run(["inspect", str(path), "--rate", "1e308"]) == 2
    assert "'--rate': 1e+308 is not in the range x<=1e+06." in capsys.readouterr().err
    with pytest.raises(InputError, match=r"at most 1e\+06 Hz: got .*1e\+308"):
        formats.read(path, rate_hz=1e308)


def test_pyarrow_messages_reach_the_error_line_printable_and_short(tmp_path, log, monkeypatch,
                                                                  capsys):
    """pyarrow's thrift errors quote raw bytes of the file: escaped, and capped."""
    data, _ = log
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({n: data[:10, i] for i, n in enumerate(NAMES)}), path)

    def broken(*args, **kwargs):
        raise pa.ArrowInvalid("Couldn't deserialize thrift: \x00\x1b[31m\x07" + "\x01" * 5000)

    monkeypatch.setattr(pq, "ParquetFile", broken)
    assert cli.run(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path} is not a readable Parquet file (Couldn't deserialize "
                          "thrift: \\x00\\x1b[31m\\x07\\x01")
    assert err.count("\n") == 1 and err[:-1].isprintable() and len(err) < 400


def test_a_mat5_decompression_bomb_is_refused_before_it_is_inflated(tmp_path, capsys):
    """1.5 MB of compressed zeros reached 18.9 GB in scipy.io; here 24 MB from 25 kB."""
    path = tmp_path / "bomb.mat"
    scipy_io.savemat(path, {"accel": np.zeros((1_000_000, 3))}, do_compression=True)
    assert path.stat().st_size < 100_000
    assert cli.run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err == (
        f"error: {path}: its compressed variables inflate to more than 64 times the file's size "
        "(or 1 GiB), the most a MATLAB v5 file is inflated in memory: a decompression bomb, or "
        "too large for v5; save it as v7.3 (save -v7.3, read a slice at a time) or as a CSV.\n")


def test_a_mat5_file_within_the_limit_still_reads(tmp_path, log):
    data, _ = log
    path = tmp_path / "ok.mat"
    scipy_io.savemat(path, {"t": data[:, 0], "accel": data[:, 1:4]}, do_compression=True)
    from fieldcal.io import matlab

    assert 0 < matlab._mat5_inflated(path) < 64 * path.stat().st_size
    assert np.array_equal(_samples(formats.read(path))[:, 1:4], data[:, 1:4])


def test_a_corrupt_compressed_mat5_variable_is_one_line_exit_2(tmp_path, log, capsys):
    data, _ = log
    path = tmp_path / "bad.mat"
    scipy_io.savemat(path, {"accel": data[:, 1:4]}, do_compression=True)
    raw = bytearray(path.read_bytes())
    raw[300] ^= 0xFF  # inside the zlib stream of the first variable (at byte 128)
    path.write_bytes(bytes(raw))
    assert cli.run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err.startswith(
        f"error: {path}: the compressed variable at byte 128 is corrupt (Error -3 while "
        "decompressing data")


def test_a_v73_file_whose_text_header_says_v5_reads_as_hdf5(tmp_path, log):
    data, _ = log
    path = tmp_path / "v73.mat"
    with h5py.File(path, "w", userblock_size=512) as file:
        file["accel"] = data[:, 1:4].T
    with open(path, "r+b") as stream:
        stream.write(b"MATLAB 5.0 MAT-file, Platform: GLNXA64".ljust(116))
    assert formats.detect(path) == "MATLAB v7.3"
    assert np.array_equal(_samples(formats.read(path))[:, 1:], data[:, 1:4])


def test_a_v5_header_with_the_v73_version_and_no_hdf5_is_one_line(tmp_path, log, capsys):
    data, _ = log
    path = tmp_path / "v.mat"
    scipy_io.savemat(path, {"accel": data[:, 1:4]})
    raw = bytearray(path.read_bytes())
    raw[124:126] = b"\x00\x02"  # version 0x0200, v7.3's, little-endian as 'IM' says
    path.write_bytes(bytes(raw))
    assert cli.run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err == (f"error: {path} has a MATLAB v5 text header but not the "
                                       "v5 version and byte order marks after it: it is "
                                       "corrupt; save it again.\n")


@pytest.mark.parametrize("error", [RuntimeError, KeyError, ValueError, TypeError])
def test_what_h5py_raises_on_a_corrupt_file_is_one_line_exit_2(tmp_path, log, monkeypatch,
                                                               capsys, error):
    """The fuzzer's v7.3 file with a broken symbol table made h5py raise RuntimeError (exit 1)."""
    data, _ = log
    path = tmp_path / "log.h5"
    with h5py.File(path, "w") as file:
        file["accel"] = data[:, 1:4]

    def broken(*args, **kwargs):
        raise error("Unable to get group info (bad symbol table node signature)")

    monkeypatch.setattr(h5py, "File", broken)
    assert cli.run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {path} is not a readable HDF5 file (")


def test_a_variable_of_an_undefined_data_type_is_refused_before_scipy_crashes(tmp_path, log,
                                                                              capsys):
    """The fuzzer's file: the data part of an uncompressed variable given type 265. scipy.io
    indexes its type table with it: a segmentation fault (exit -11)."""
    data, _ = log
    path = tmp_path / "odd.mat"
    scipy_io.savemat(path, {"accel": data[:, 1:4]})
    raw = bytearray(path.read_bytes())
    # miMATRIX at 128: its flags (16 bytes), dimensions (16), name 'accel' (16), then the data
    at = 128 + 8 + 16 + 16 + 16
    assert raw[at:at + 4] == (9).to_bytes(4, "little")  # miDOUBLE
    raw[at:at + 4] = (265).to_bytes(4, "little")
    path.write_bytes(bytes(raw))
    assert cli.run(["inspect", str(path)]) == 2
    assert capsys.readouterr().err == (f"error: {path}: the variable part at byte {at} has the "
                                       "data type 265, which MATLAB does not define: the file "
                                       "is corrupt; save it again.\n")


@pytest.mark.parametrize("compressed", [False, True])
def test_cells_structs_and_text_beside_the_samples_still_read(tmp_path, log, compressed):
    data, _ = log
    path = tmp_path / "mixed.mat"
    scipy_io.savemat(path, {"accel": data[:, 1:4], "note": "calibration run",
                            "meta": {"rate": 100.0, "name": "imu"},
                            "parts": np.array([[1.0, "x"]], dtype=object)},
                     do_compression=compressed)
    assert np.array_equal(_samples(formats.read(path))[:, 1:], data[:, 1:4])
