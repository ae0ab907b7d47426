"""SIGINT and SIGTERM at every moment of a run (issue 17, #1 and #13): exit 2 with one line,
no traceback, the earlier output intact or the complete new one said so. A few dozen trials;
bench/signals.py runs hundreds (bench/results/signals.md)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fieldcal.cli import run

pytestmark = pytest.mark.skipif(not Path("/proc/self/status").exists(),
                                reason="tells when fieldcal's handlers are set from /proc")

COMMAND = [sys.executable, "-m", "fieldcal"]


def _default_sigint() -> None:
    # A background job (pytest run with &) starts with SIGINT ignored, and keeps it so.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _handles_sigterm(pid: int) -> bool:
    """Whether fieldcal's handlers are set in process ``pid`` (Python sets none for SIGTERM)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            caught = next(line for line in status if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1)


@pytest.fixture(scope="module")
def big(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes, float]:
    """A log of more than 8 MiB (parsed by pyarrow), its calibration's bytes, and the wall
    time of one calibrate run of it, seconds."""
    folder = tmp_path_factory.mktemp("big")
    log = folder / "big.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--rate", "280",
                "--hold", "25", "--seed", "5"]) == 0
    assert log.stat().st_size >= 8 << 20
    started = time.monotonic()
    subprocess.run([*COMMAND, "calibrate", str(log), "-o", str(folder / "c.json"), "-q"],
                   check=True, capture_output=True, timeout=120)
    return log, (folder / "c.json").read_bytes(), time.monotonic() - started


def _trial(big: tuple[Path, bytes, float], folder: Path, signum: int, delay_s: float) -> None:
    log, old, _ = big
    out = folder / "out.json"
    out.write_bytes(old)
    started = time.monotonic()
    process = subprocess.Popen([*COMMAND, "calibrate", str(log), "-o", str(out), "--overwrite",
                                "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=_default_sigint)
    time.sleep(max(0.0, delay_s - (time.monotonic() - started)))
    ours = _handles_sigterm(process.pid)
    if process.poll() is not None:
        process.communicate()
        return  # done before the signal: no trial
    process.send_signal(signum)
    _, err = process.communicate(timeout=120)
    assert not list(folder.glob(".*.tmp")), "a temporary file was left"
    if not ours:
        # The interpreter's own start-up, before any fieldcal code: Python's handling, and
        # nothing was written yet.
        assert out.read_bytes() == old
        return
    name = signal.Signals(signum).name
    lines = err.splitlines()
    assert process.returncode == 2 and len(lines) == 1, (delay_s, process.returncode, err)
    if "after writing" in lines[0]:
        assert lines[0] == f"error: interrupted ({name}) after writing {out}: those are complete"
        assert json.loads(out.read_text(encoding="utf-8"))["fieldcal"] == 1
    else:
        assert lines[0] == f"error: interrupted ({name}): no output was written", lines[0]
        assert out.read_bytes() == old


def test_sigterm_at_every_phase_of_a_large_parse(big, tmp_path):
    # Start-up, imports, pyarrow's parse of the 9 MB log, the fit, the write, the exit.
    for fraction in np.linspace(0.05, 0.98, 8):
        _trial(big, tmp_path, signal.SIGTERM, fraction * big[2])


def test_sigint_at_start_up_is_one_line_and_no_traceback(big, tmp_path):
    for delay in np.random.default_rng(1).uniform(0, 0.3, 16):
        _trial(big, tmp_path, signal.SIGINT, delay)


def test_the_handlers_come_before_anything_heavy_is_imported():
    done = subprocess.run([*COMMAND, "--version"], capture_output=True, text=True, timeout=60,
                          check=True, env={**os.environ, "PYTHONPROFILEIMPORTTIME": "1"})
    modules = [line.split("|")[-1].strip() for line in done.stderr.splitlines()
               if line.startswith("import time:") and "|" in line]
    before = modules[:modules.index("fieldcal.interrupts")]
    assert not {"click", "numpy", "typing", "pathlib", "fieldcal.cli"} & set(before), before


def _wrapped(body: str, *argv: str) -> subprocess.CompletedProcess[str]:
    """The command, with ``body`` run around fieldcal.cli.run (``real``: the real one)."""
    script = ("import os, signal, fieldcal.cli as cli\n"
              "from fieldcal import interrupts\n"
              "real = cli.run\n"
              f"{body}\n"
              "from fieldcal.__main__ import main\n"
              "main()\n")
    return subprocess.run([sys.executable, "-c", script, *argv], capture_output=True,
                          text=True, timeout=120, check=False, preexec_fn=_default_sigint)


def test_a_sigint_just_after_export_wrote_its_file_is_exit_2_saying_so(tmp_path, big):
    cal = tmp_path / "c.json"
    cal.write_bytes(big[1])
    out = tmp_path / "cal.params"
    done = _wrapped("def later(argv=None):\n"
                    "    status = real(argv)\n"
                    "    os.kill(os.getpid(), signal.SIGINT)\n"
                    "    return status\n"
                    "cli.run = later",
                    "export", str(cal), "--format", "px4", "-o", str(out))
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines()[-1] == (f"error: interrupted (SIGINT) after writing {out}: "
                                            "those are complete")
    assert "CAL_ACC0_XOFF" in out.read_text(encoding="utf-8")


def test_a_signal_recorded_at_the_very_end_is_exit_2():
    done = _wrapped("def later(argv=None):\n"
                    "    status = real(['--version'])\n"
                    "    interrupts.received.append(signal.SIGTERM)\n"
                    "    return status\n"
                    "cli.run = later")
    assert done.returncode == 2
    assert done.stderr == "error: interrupted (SIGTERM): no output was written\n"


def test_pyarrows_cancellation_is_the_interrupt_not_an_unreadable_block(big, tmp_path,
                                                                       monkeypatch, capsys):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.csv

    def cancelled(*args, **kwargs):
        raise pa.ArrowCancelled("Operation cancelled", signum=signal.SIGTERM)

    monkeypatch.setattr(pyarrow.csv, "read_csv", cancelled)
    out = tmp_path / "c.json"
    assert run(["calibrate", str(big[0]), "-o", str(out)]) == 2
    assert capsys.readouterr().err == "error: interrupted (SIGTERM): no output was written\n"
    assert not out.exists() and not list(tmp_path.iterdir())
