"""Mangled logs through the reader and ``inspect``/``calibrate``/``apply`` (bench/fuzz.py is the
long form): exit 0, 2 or 3, never 1, one printable ``error:`` line, no traceback."""

from __future__ import annotations

import random
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fieldcal.cli import run
from fieldcal.errors import FormatError, InputError
from fieldcal.io.csv import open_log

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from fuzz import READERS, check, commands, make_seeds, mangle, mutate_seed, reader_commands  # noqa: E402


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, Path, Path]:
    folder = tmp_path_factory.mktemp("fuzz")
    log, cal = folder / "base.csv", folder / "base.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--hold", "3",
                "--rate", "20", "--seed", "3"]) == 0
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    return log.read_bytes(), cal, folder


# No deadline: this test is about crashes, and a loaded CI machine took 9–21 s for an example
# that takes 0.3 s alone; time per log is bench/fuzz.py's.
@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_mangled_logs_never_crash(base, capsys, seed):
    data, cal, folder = base
    log, out = folder / "fuzz.csv", folder / "out.csv"
    log.write_bytes(mangle(data, random.Random(seed)))
    try:  # the reader alone: typed errors only
        for _ in open_log(log).chunks(rows=97):
            pass
    except (FormatError, InputError):
        pass
    for argv in commands(log, cal, out):
        capsys.readouterr()
        code = run([*argv, *(["--overwrite"] if argv[0] == "apply" else [])])
        problem = check(code, capsys.readouterr().err)
        assert problem is None, f"{argv[0]} on {log.read_bytes()[:300]!r}: {problem}"


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, list[Path]], Path, Path]:
    """bench/fuzz.py's seed file of each format, and a calibration to apply."""
    for module in ("pyarrow", "h5py", "scipy", "pyulog", "pymavlink", "rosbags"):
        pytest.importorskip(module)
    folder = tmp_path_factory.mktemp("seeds")
    make_seeds(folder)
    cal = folder / "seed.cal.json"
    assert run(["calibrate", str(folder / READERS["CSV"][0]), "-o", str(cal), "-q"]) == 0
    return {name: [folder / f for f in files] for name, files in READERS.items()}, cal, folder


@pytest.mark.parametrize("reader", list(READERS))
def test_every_reader_takes_its_mutated_seeds_in_one_line(seeds, capsys, reader):
    """The short form of ``bench/fuzz.py readers``: a few mutated files per reader, in process."""
    paths, cal, folder = seeds
    rng = random.Random(reader)
    for seed in paths[reader] * 2:
        run(["inspect", str(seed)])  # each seed itself reads
        assert capsys.readouterr().err == ""
        target = folder / ("fuzz_" + seed.name)
        mutate_seed(seed, target, rng)
        argv = reader_commands(target, cal, folder / "out.csv", rng)
        (folder / "out.json").unlink(missing_ok=True)
        code = run(argv)
        problem = check(code, capsys.readouterr().err)
        assert problem is None, f"{argv}: {problem}"
