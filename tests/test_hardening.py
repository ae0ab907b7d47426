"""Bad input that used to slip through (issue 5): each case exits 2 with one ``error:`` line,
no traceback, no warning, inputs untouched and no output or temporary file left behind."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fieldcal.cli import run
from fieldcal.errors import InputError
from fieldcal.io.files import write_atomic


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A simulated 100 Hz log (t, accel, gyro) and its calibration."""
    folder = tmp_path_factory.mktemp("sim")
    log, cal = folder / "log.csv", folder / "log.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--seed", "2",
                "--poses", "faces-corners", "--hold", "4"]) == 0
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    return log, cal


def _lines(log: Path) -> list[str]:
    return log.read_text(encoding="utf-8").splitlines()


def _write(path: Path, lines: list[str], tail: bytes = b"") -> Path:
    path.write_bytes(("\n".join(lines) + "\n").encode() + tail)
    return path


def _snapshot(folder: Path) -> dict[str, tuple[int, int, bytes]]:
    """Size, modification time and (small files) content of each file in ``folder``."""
    return {p.name: (p.stat().st_size, p.stat().st_mtime_ns,
                     p.read_bytes() if p.stat().st_size < 10**7 else b"")
            for p in folder.iterdir() if p.is_file()}


def refused(capsys: pytest.CaptureFixture[str], argv: list[object], match: str,
            code: int = 2) -> str:
    """Run ``argv``: exit ``code``, exactly one printable 'error:' line matching ``match``."""
    folder = Path(str(argv[1])).parent
    before = _snapshot(folder)
    capsys.readouterr()
    got = run([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "internal error" not in err and "Traceback" not in err + out
    assert lines[0].isprintable(), f"control characters in {lines[0]!r}"
    assert re.search(match, lines[0]), f"{match!r} not in {lines[0]!r}"
    assert got == code, lines[0]
    assert _snapshot(folder) == before, "a file was changed, left behind or written"
    return lines[0]


# --- signals ---------------------------------------------------------------------------------

def test_sigterm_during_apply_leaves_nothing(sim, tmp_path):
    log, cal = sim
    lines = _lines(log)
    big = _write(tmp_path / "big.csv", lines[:1] + lines[1:] * 25)  # ~330 000 rows
    out = tmp_path / "out.csv"
    process = subprocess.Popen([sys.executable, "-m", "fieldcal",
                                "apply", str(cal), str(big), "-o", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):
        assert process.poll() is None and time.monotonic() < deadline, "apply never started"
        time.sleep(0.005)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 2, err
    assert err.splitlines() == ["error: interrupted (SIGTERM): no output was written"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.csv"]


def test_run_restores_the_sigterm_handler(sim, tmp_path):
    def mine(signum: int, frame: object) -> None:
        pass

    previous = signal.signal(signal.SIGTERM, mine)
    try:
        assert run(["inspect", str(sim[0])]) == 0
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, previous)


# --- lines too long for memory ---------------------------------------------------------------

def test_a_huge_line_is_refused_by_its_length(sim, tmp_path, capsys):
    lines = _lines(sim[0])
    log = _write(tmp_path / "nul.csv", [*lines[:50], "\x00" * 1_000_000, *lines[50:]])
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"],
            r"line 51 is longer than 65536 characters")
    refused(capsys, ["apply", sim[1], log, "-o", tmp_path / "o.csv"],
            r"longer than 65536 characters")


def test_a_sparse_2_gb_file_is_refused_at_its_first_line(tmp_path, capsys):
    log = tmp_path / "sparse.csv"
    with open(log, "wb") as stream:
        stream.truncate(2 * 1024**3)  # a hole: no disk space used
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"],
            r"first line is longer than 65536 characters")
    refused(capsys, ["inspect", log], r"first line is longer than 65536")


# --- numbers numpy refuses -------------------------------------------------------------------

@pytest.mark.parametrize("token", ["1_000", "\u0661\u0662", "\uff11", "0x10"])
def test_a_token_float_accepts_but_numpy_refuses_names_line_and_column(sim, tmp_path, capsys,
                                                                       token):
    lines = _lines(sim[0])
    fields = lines[600].split(",")
    fields[2] = token
    lines[600] = ",".join(fields)
    lines.insert(300, "")  # a blank line before it still counts
    # Invalid UTF-8 in a later chunk: the error must come from the bad line, not from reading on.
    lines += lines[1:] * (60_000 // len(lines) + 1)
    log = _write(tmp_path / "digits.csv", lines, tail=b"\xff\xfe\x00\n")
    message = refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"],
                      r"line 602 is not numeric CSV.*column 'ay' holds")
    assert repr(token) in message or ascii(token) in message


# --- columns ---------------------------------------------------------------------------------

def test_two_axes_reading_one_column_are_refused(sim, tmp_path, capsys):
    refused(capsys, ["calibrate", sim[0], "-o", tmp_path / "o.json", "--columns", "ax=ay"],
            r"ax and ay would all read the column ay")


def test_duplicate_header_names_are_refused(sim, tmp_path, capsys):
    lines = _lines(sim[0])
    lines[0] = "t,ax,ay,az,gx,gx,gz"
    log = _write(tmp_path / "dup.csv", lines)
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"],
            r"names the column gx more than once")


@pytest.mark.parametrize("row, fields", [("4.99,1,2,3,0,0,0,7", 8), ("4.99,1,2,3,0,0", 6)])
def test_a_row_with_extra_or_missing_fields_is_refused(sim, tmp_path, capsys, row, fields):
    lines = _lines(sim[0])
    lines[500] = row
    log = _write(tmp_path / "extra.csv", lines)
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"],
            rf"line 501 is not numeric CSV.*has {fields} field\(s\) where the header has 7")


def test_intervals_with_three_columns_say_so(sim, tmp_path, capsys):
    intervals = _write(tmp_path / "iv.csv", ["start,end", "1,2", "3,4,5"])
    refused(capsys, ["calibrate", sim[0], "-o", tmp_path / "o.json", "--intervals", intervals],
            r"iv.csv: line 3 \('3,4,5'\) has 3 fields: each interval is two numbers")


# --- time units ------------------------------------------------------------------------------

@pytest.mark.parametrize("factor, offset, unit, divisor", [
    (1e9, 1.7e18, "nanoseconds", "1e9"),
    (1e6, 1.7e15, "microseconds", "1e6"),
    (1e3, 0.0, "milliseconds", "1000"),
    (1e9, 0.0, "nanoseconds", "1e9"),
])
def test_time_in_other_units_gets_the_right_divisor(sim, tmp_path, capsys, factor, offset, unit,
                                                    divisor):
    lines = _lines(sim[0])
    rows = [lines[0]]
    for line in lines[1:2000]:
        t, rest = line.split(",", 1)
        rows.append(f"{offset + factor * float(t):.17g},{rest}")
    log = _write(tmp_path / "epoch.csv", rows)
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"],
            rf"must be in seconds \({unit}\? divide by {divisor}, which gives 100 Hz\)")


def test_a_slow_rate_is_refused_on_untimed_logs(sim, tmp_path, capsys):
    untimed = _write(tmp_path / "untimed.csv", [line.split(",", 1)[1] for line in _lines(sim[0])])
    refused(capsys, ["inspect", untimed, "--rate", "2"], r"at least 5 Hz.*got --rate 2")
    capsys.readouterr()
    assert run(["inspect", str(untimed), "--rate", "5"]) == 0


# --- messages and warnings -------------------------------------------------------------------

def test_a_nul_filled_line_is_not_printed_raw(sim, tmp_path, capsys):
    lines = _lines(sim[0])
    lines[200] = "\x00" * 500 + "\x1b[31m"
    log = _write(tmp_path / "nul.csv", lines)
    message = refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json"], r"line 201")
    assert "\\x00" in message and len(message) < 400


@pytest.mark.parametrize("value", ["1e200", "-1e308"])
def test_apply_refuses_absurd_values_without_overflow_warnings(sim, tmp_path, capsys, value):
    lines = _lines(sim[0])
    fields = lines[4000].split(",")
    fields[1] = value
    lines[4000] = ",".join(fields)
    log = _write(tmp_path / "huge.csv", lines)
    refused(capsys, ["apply", sim[1], log, "-o", tmp_path / "o.csv"],
            r"line 4001 has a value beyond 1e\+100")


# --- no replacing a file that appears meanwhile ----------------------------------------------

_WRITER = """
import sys, time
from pathlib import Path
from fieldcal.errors import InputError
from fieldcal.io.files import write_atomic
while time.time() < float(sys.argv[2]):
    pass
try:
    write_atomic(Path(sys.argv[1]), sys.argv[3] * 100_000, replace=False)
except InputError as err:
    print(err)
    sys.exit(2)
"""


def test_concurrent_no_replace_writes_leave_exactly_one_winner(tmp_path):
    target = tmp_path / "out.csv"
    start = time.time() + 1.0  # all six past their imports, then released together
    processes = [subprocess.Popen([sys.executable, "-c", _WRITER, str(target), str(start),
                                   f"{k}"], stdout=subprocess.PIPE, text=True) for k in range(6)]
    codes = [p.wait(timeout=30) for p in processes]
    messages = [p.stdout.read() for p in processes if p.stdout]
    assert sorted(codes) == [0, 2, 2, 2, 2, 2], messages
    winner = str(codes.index(0))
    assert target.read_text(encoding="utf-8") == winner * 100_000
    assert all("already exists" in m and "overwrite" in m for m in messages if m)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_no_replace_without_hard_links_still_refuses(tmp_path, monkeypatch):
    def no_links(source: object, target: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    target = tmp_path / "out.csv"
    write_atomic(target, "first\n", replace=False)
    with pytest.raises(InputError, match="already exists.*overwrite=True"):
        write_atomic(target, "second\n", replace=False)
    assert target.read_text(encoding="utf-8") == "first\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_concurrent_apply_to_one_new_path(sim, tmp_path):
    log, cal = sim
    target = tmp_path / "out.csv"
    processes = [subprocess.Popen(["fieldcal", "apply", str(cal), str(log), "-o", str(target)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                 for _ in range(6)]
    codes = sorted(p.wait(timeout=60) for p in processes)
    assert codes == [0, 2, 2, 2, 2, 2]


def test_an_interrupt_while_the_temporary_file_is_made_leaves_nothing(tmp_path, monkeypatch):
    from fieldcal.io import files

    def interrupted(*args, **kwargs):  # Ctrl-C landing right after the file was created
        raise KeyboardInterrupt

    monkeypatch.setattr(files.os, "fdopen", interrupted)
    with pytest.raises(KeyboardInterrupt):
        with files.AtomicWriter(tmp_path / "out.csv"):
            pass
    assert list(tmp_path.iterdir()) == []


# --- issue 17: readers -----------------------------------------------------------------------

@pytest.mark.parametrize("rate", ["1e308", "1e7", "inf"])
def test_a_rate_beyond_1_mhz_is_refused(sim, tmp_path, capsys, rate):
    """--rate 1e308 made the time steps subnormal and ended in a TypeError (exit 1)."""
    untimed = _write(tmp_path / "untimed.csv", [line.split(",", 1)[1] for line in _lines(sim[0])])
    # The command line's range says it first; the readers keep the same bound for the API.
    refused(capsys, ["inspect", untimed, "--rate", rate],
            r"Invalid value for '--rate': .* is not in the range x<=1e\+06\.")
    from fieldcal.errors import InputError
    from fieldcal.io import formats

    with pytest.raises(InputError, match=rf"at least 5 Hz \(what static detection needs\) and "
                       rf"at most 1e\+06 Hz: got .*{re.escape(format(float(rate), 'g'))}\."):
        formats.read(untimed, rate_hz=float(rate))


def test_a_preamble_rate_beyond_1_mhz_is_refused(sim, tmp_path, capsys):
    untimed = [line.split(",", 1)[1] for line in _lines(sim[0])]
    log = _write(tmp_path / "pre.csv", ["Fs,1e308", *untimed])
    message = refused(capsys, ["inspect", log], "preamble")
    assert message == (f"error: {log}: the preamble line 'Fs,1e308' states 1e+308 Hz, beyond "
                       "1e+06 Hz: correct it, or give the rate with --rate.")


def test_a_fifo_as_the_log_is_refused_without_blocking(tmp_path):
    """Opening a FIFO with no writer blocks forever: it is refused from its type."""
    fifo = tmp_path / "log.csv"
    os.mkfifo(fifo)
    done = subprocess.run([sys.executable, "-c", "import sys; from fieldcal.cli import run; "
                           "sys.exit(run(sys.argv[1:]))", "inspect", str(fifo)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr == (f"error: {fifo} is a FIFO (named pipe): fieldcal reads its inputs "
                           "from regular files only; save the stream to a file first.\n")


def test_a_device_as_the_log_is_refused(tmp_path, capsys):
    assert run(["calibrate", "/dev/zero", "-o", str(tmp_path / "c.json")]) == 2
    assert capsys.readouterr().err == ("error: /dev/zero is a device: fieldcal reads its inputs "
                                       "from regular files only; save the stream to a file "
                                       "first.\n")
    assert not (tmp_path / "c.json").exists()


def test_a_fifo_as_the_calibration_is_refused(sim, tmp_path, capsys):
    fifo = tmp_path / "cal.json"
    os.mkfifo(fifo)
    assert run(["apply", str(fifo), str(sim[0]), "-o", str(tmp_path / "out.csv")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {fifo} is a FIFO (named pipe)")


def test_a_dask_address_that_is_none_is_one_line(sim, tmp_path, capsys):
    pytest.importorskip("distributed")
    other = tmp_path / "b.csv"
    other.write_bytes(sim[0].read_bytes())
    refused(capsys, ["calibrate", other, sim[0], "-o", tmp_path / "out", "--dask", "not a url"],
            r"Could not reach the Dask scheduler at not a url \(missing port number in address "
            r"'not a url'\): give a running scheduler's address, such as tcp://HOST:8786\.$")


def test_other_libraries_messages_are_escaped_and_capped():
    from fieldcal.errors import FormatError, detail

    err = ValueError("thrift: \x00\x1b[31m\u2028" + "x" * 1000 + "\nsecond line")
    text = detail(err)
    assert text.startswith("thrift: \\x00\\x1b[31m\\u2028x") and text.endswith("x...")
    assert len(text) == 203 and text.isprintable()
    assert detail(ValueError("")) == "ValueError"
    assert str(FormatError("name\nCAL_MAG0_EN,0")) == "name\\nCAL_MAG0_EN,0"
