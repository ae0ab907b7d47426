from pathlib import Path

import numpy as np
import pytest

from fieldcal.errors import FormatError
from fieldcal.io import csv
from fieldcal.io.csv import open_log, read


@pytest.fixture(autouse=True, params=["numpy", "pyarrow"])
def parser(request, monkeypatch):
    """Every test reads through numpy's path and through pyarrow's (used for large files)."""
    if request.param == "pyarrow":
        pytest.importorskip("pyarrow")
    monkeypatch.setattr(csv, "FAST_MIN_BYTES", 0 if request.param == "pyarrow" else 1 << 62)
    return request.param


def test_the_fast_path_reads_clean_blocks_without_numpy(tmp_path, parser, monkeypatch):
    lines = ["t,ax,ay,az"] + [f"{i / 100},1,2,3" for i in range(100)]
    lines.insert(60, "")  # one block falls back to numpy's path
    path = _log(tmp_path, lines)
    calls = []
    parse = csv.CsvLog._read_rows
    monkeypatch.setattr(csv.CsvLog, "_read_rows",
                        lambda self, *args: calls.append(args[2]) or parse(self, *args))
    chunks = list(read(path).chunks(rows=10))
    assert sum(len(c.t) for c in chunks) == 100
    assert len(calls) == 1 if parser == "pyarrow" else len(calls) > 1


def _log(tmp_path: Path, lines: list[str]) -> Path:
    path = tmp_path / "log.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_chunked_reading_reproduces_the_file(tmp_path):
    # numpy must leave the stream at the next row after max_rows; blank lines are skipped.
    rng = np.random.default_rng(0)
    data = np.column_stack([np.arange(103) / 10, rng.normal(size=(103, 3))])
    lines = ["t,ax,ay,az"] + [",".join(f"{v:.17g}" for v in row) for row in data]
    lines.insert(40, "")
    lines.insert(77, "")
    log = open_log(_log(tmp_path, lines))
    for size in (1, 7, 50, 1000):
        chunks = list(log.chunks(rows=size))
        t = np.concatenate([c.t for c in chunks])
        accel = np.concatenate([c.triads["accel"] for c in chunks])
        assert np.array_equal(t, data[:, 0]) and np.array_equal(accel, data[:, 1:])


def test_line_numbers_count_blank_lines(tmp_path):
    lines = ["t,ax,ay,az", "0,1,2,3", "", "0.1,1,2,3", "0.2,1,nan,3"]
    log = open_log(_log(tmp_path, lines))
    with pytest.raises(FormatError, match="line 5 has a NaN"):
        list(log.chunks(rows=2))


def test_a_bad_line_in_a_later_chunk_is_named(tmp_path):
    lines = ["t,ax,ay,az"] + [f"{i / 100},1,2,3" for i in range(10)] + ["0.1,1,x,3"]
    log = open_log(_log(tmp_path, lines))
    with pytest.raises(FormatError,
                       match=r"line 12 is not numeric CSV.*'0.1,1,x,3'.*column 'ay' holds 'x'"):
        list(log.chunks(rows=3))


def test_untimed_logs_get_sample_indices_or_the_given_rate(tmp_path):
    lines = ["ax,ay,az"] + [f"{i},2,3" for i in range(5)]
    path = _log(tmp_path, lines)
    assert np.array_equal(next(open_log(path).chunks()).t, np.arange(5.0))
    timed = open_log(path, rate_hz=50.0)
    assert timed.timed and np.allclose(next(timed.chunks()).t, np.arange(5) / 50.0)


def test_columns_map_other_layouts(tmp_path):
    path = _log(tmp_path, ["n,acc_x,acc_y,acc_z", "0,1,2,3"])
    log = open_log(path, columns={"ax": "acc_x", "ay": "acc_y", "az": "acc_z"})
    assert np.array_equal(next(log.chunks()).triads["accel"], [[1.0, 2.0, 3.0]])


def test_a_line_of_spaces_is_not_a_blank_line(tmp_path):
    log = open_log(_log(tmp_path, ["t,ax,ay,az", "0,1,2,3", "   ", "0.1,1,2,3"]))
    with pytest.raises(FormatError, match="line 3 is not numeric"):
        list(log.chunks())


@pytest.mark.parametrize("row", ["0,1,2", "0,1,2,3,4"])
def test_rows_that_all_disagree_with_the_header_are_refused(tmp_path, row):
    # numpy takes the column count from the first row: it must be the header's.
    log = open_log(_log(tmp_path, ["t,ax,ay,az"] + [row] * 5))
    with pytest.raises(FormatError, match=r"line 2 .*field"):
        list(log.chunks())


def test_a_logger_preamble_is_skipped_and_its_rate_used(tmp_path):
    path = _log(tmp_path, ["Fs,50.00", "Initialization time,60", "mx,my,mz", "1,2,3", "4,5,6"])
    recording = read(path)
    assert recording.triads == ("mag",) and recording.rate_hz == 50.0
    assert recording.time == "rate"
    chunk = next(recording.chunks())
    np.testing.assert_array_equal(chunk.triads["mag"], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(chunk.t, [0.0, 0.02])
    assert any("preamble" in note for note in recording.notes)
    assert any("50 Hz" in note for note in recording.notes)


def test_a_given_rate_wins_over_the_preamble(tmp_path):
    path = _log(tmp_path, ["Fs,50", "mx,my,mz", "1,2,3"])
    assert read(path, rate_hz=100.0).rate_hz == 100.0


def test_a_headerless_file_of_three_columns_needs_its_triad_named(tmp_path):
    path = _log(tmp_path, ["-163 64  1", "-168 64 6", "-165\t66 1"])
    with pytest.raises(FormatError, match="no header line.*mag"):
        read(path)
    recording = read(path, headerless="mag")
    assert recording.triads == ("mag",) and recording.time == "index"
    np.testing.assert_array_equal(next(recording.chunks()).triads["mag"][:2],
                                  [[-163, 64, 1], [-168, 64, 6]])


def test_a_headerless_file_saved_with_a_byte_order_mark_reads(tmp_path):
    path = tmp_path / "magneto.csv"  # as Windows tools save Magneto's input
    path.write_bytes(b"\xef\xbb\xbf-163,64,1\n-168,64,6\n")
    recording = read(path, headerless="mag")
    np.testing.assert_array_equal(next(recording.chunks()).triads["mag"],
                                  [[-163, 64, 1], [-168, 64, 6]])


def test_a_headerless_file_of_other_widths_is_refused(tmp_path):
    # 3, 4, 7 and 10 columns are layouts (tests/test_io_layouts.py); 5 is none of them.
    path = _log(tmp_path, ["1,2,3,4,5", "5,6,7,8,9"])
    with pytest.raises(FormatError) as err:
        read(path, headerless="mag")
    assert str(err.value) == (
        f"{path} has no header line, and its 5 numeric columns are no layout fieldcal reads "
        "without one (3: one triad; 4: t and one triad, as imu_tk writes; 7: t, accel, gyro; "
        "10: t, accel, gyro, mag): add a header (t, ax, ay, az, gx, ..., mz).")


def test_space_separated_columns_with_a_header(tmp_path):
    path = _log(tmp_path, ["ax  ay az", "1   2 3", "4 5    6"])
    np.testing.assert_array_equal(next(read(path).chunks()).triads["accel"], [[1, 2, 3],
                                                                              [4, 5, 6]])
