"""The CSV reader's two parsers, pyarrow's (large files) and numpy's: the same samples to the
bit, the same refusals with the same messages."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from fieldcal.errors import FormatError  # noqa: E402
from fieldcal.io import csv  # noqa: E402
from fieldcal.io.csv import read  # noqa: E402

DATA = Path(__file__).parent / "data"
FIXTURES = {  # real logs: file -> read options
    "imucal_ferraris/annotated_session.csv": {  # a text column, not read
        "columns": {"ax": "acc_x", "ay": "acc_y", "az": "acc_z",
                    "gx": "gyr_x", "gy": "gyr_y", "gz": "gyr_z"}},
    "imucal_ferraris/example_ferraris_session.csv": {  # columns out of order
        "columns": {"ax": "acc_x", "ay": "acc_y", "az": "acc_z",
                    "gx": "gyr_x", "gy": "gyr_y", "gz": "gyr_z"}},
    "ck_accmag/acc_mag_log.csv": {},
    "bazhin_mag/mag_out.txt": {"headerless": "mag"},  # space separated, runs of spaces
}


def _chunks(path: Path, fast: bool, rows: int = 50_000, **options) -> list:
    """The chunks of ``path`` read with (``fast``) or without pyarrow's parser, or the error
    message."""
    saved = csv.FAST_MIN_BYTES
    csv.FAST_MIN_BYTES = 0 if fast else 1 << 62
    try:
        return list(read(path, **options).chunks(rows))
    except FormatError as err:
        return [str(err)]
    finally:
        csv.FAST_MIN_BYTES = saved


def _same(fast: list, slow: list) -> bool:
    """Chunks equal to the bit (-0.0 and 0.0 differ), or the same message."""
    if len(fast) != len(slow):
        return False
    for a, b in zip(fast, slow, strict=True):
        if isinstance(a, str) or isinstance(b, str):
            if a != b:
                return False
            continue
        arrays = [(a.t, b.t)] + [(a.triads[n], b.triads[n]) for n in b.triads]
        if a.triads.keys() != b.triads.keys() or not all(
                x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in arrays):
            return False
    return True


@pytest.mark.parametrize("name", FIXTURES)
def test_the_fast_path_reads_the_real_logs_to_the_bit(name):
    path = DATA / name
    slow = _chunks(path, False, rows=1000, **FIXTURES[name])
    assert not isinstance(slow[0], str) and _same(_chunks(path, True, rows=1000,
                                                          **FIXTURES[name]), slow)


def test_the_fast_path_parses_every_spelling_of_a_double_as_numpy(tmp_path):
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.normal(size=300) * 10.0 ** rng.integers(-30, 30, 300),
                             [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e100,
                              0.1, 1 / 3, 2**53 + 1.0, 9007199254740993.0]]).tolist()
    texts = ([repr(v) for v in values] + [f"{v:.9g}" for v in values]
             + [f"{v:.20e}" for v in values] + [f"{v:.3f}" for v in values[:50]]
             + ["1", "-7", "+1.5", ".5", "5.", "1E5", "1e-400", "007", "0.30000000000000004",
                "2.4703282292062327e-324", "2.4703282292062328e-324", "1" * 40])
    path = tmp_path / "log.csv"
    path.write_text("t,ax,ay,az\n" + "".join(f"{i},{a},{b},{a}\n" for i, (a, b) in enumerate(
        zip(texts, reversed(texts), strict=True))))
    slow = _chunks(path, False, rows=64)
    assert not isinstance(slow[0], str) and _same(_chunks(path, True, rows=64), slow)


@pytest.mark.parametrize("token", [
    " 1.5", "1.5 ", "1,5", "", "nan", "NaN", "inf", "-Infinity", "1e999", "1e100", "1.1e100",
    "1_0", "0x10", "1e", "e5", "--1", "1.5.2", '"1.5"', "'1'", "1d5", "١", "#1", "1\r",
    "1\r2", "\x00", "null", "NA", "True", "1/2"])
def test_the_fast_path_accepts_and_refuses_what_numpy_does(tmp_path, token):
    rows = [f"{i / 10},{i},2,3" for i in range(30)]
    rows[17] = f"1.7,{token},2,3"
    for delimiter, name in [(",", "comma"), (";", "semicolon"), ("\t", "tab"), (" ", "space")]:
        path = tmp_path / f"{name}.csv"
        lines = ["t,ax,ay,az"] + rows
        path.write_bytes("\n".join(line.replace(",", delimiter) for line in lines)
                         .encode("utf-8", "surrogateescape") + b"\n")
        assert _same(_chunks(path, True, rows=8), _chunks(path, False, rows=8)), (token, name)
