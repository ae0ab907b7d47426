"""One rule for every verb's outputs (issue 16) and the output defects of issue 17 (#7, #8,
#11, #12, #15): an existing file is replaced only with --overwrite; never an input, another
output of the run, or anything but a regular file; all of a run's outputs or none."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from fieldcal import interrupts
from fieldcal.cli import run

ALREADY = "already exists: choose another output path or pass --overwrite."


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A simulated log (t, accel, gyro) and its calibration."""
    folder = tmp_path_factory.mktemp("sim")
    log, cal = folder / "log.csv", folder / "log.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--seed", "4",
                "--hold", "3"]) == 0
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    return log, cal


def _error(capsys: pytest.CaptureFixture[str], argv: list[object], code: int = 2) -> str:
    """Run ``argv``: exit ``code`` and exactly one 'error:' line, which is returned."""
    capsys.readouterr()
    got = run([str(a) for a in argv])
    lines = capsys.readouterr().err.splitlines()
    lines = [line for line in lines if not line.startswith("warning: ")]
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert got == code, lines[0]
    return lines[0]


def _state(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def _verbs(sim: tuple[Path, Path], tmp: Path) -> dict[str, tuple[list[object], Path]]:
    """For each verb's output option: the command line, and the output it names."""
    log, cal = sim
    figures = tmp / "figs"
    figures.mkdir(exist_ok=True)
    units = tmp / "units"
    units.mkdir(exist_ok=True)
    return {
        "calibrate -o": (["calibrate", log, "-o", tmp / "c.json", "-q"], tmp / "c.json"),
        "calibrate --report": (["calibrate", log, "-o", tmp / "c2.json", "--report",
                                tmp / "r.html", "-q"], tmp / "r.html"),
        "calibrate --figures": (["calibrate", log, "-o", tmp / "c3.json", "--figures",
                                 figures, "-q"], figures / "accel_norm_error.png"),
        "batch unit": (["calibrate", log, sim[0].parent / "t.json", "-o", units, "-q"],
                       units / "log.cal.json"),
        "batch --summary": (["calibrate", log, log.with_name("t.json"), "-o", units,
                             "--summary", tmp / "s.csv", "-q"], tmp / "s.csv"),
        "apply": (["apply", cal, log, "-o", tmp / "a.csv"], tmp / "a.csv"),
        "export -o": (["export", cal, "--format", "px4", "-o", tmp / "e.params"],
                      tmp / "e.params"),
        "report -o": (["report", cal, "-o", tmp / "p.html", "-q"], tmp / "p.html"),
        "simulate -o": (["simulate", "-o", tmp / "sim.csv", "--truth", tmp / "st.json",
                         "--hold", "2"], tmp / "sim.csv"),
        "simulate --truth": (["simulate", "-o", tmp / "sim2.csv", "--truth", tmp / "st2.json",
                              "--hold", "2"], tmp / "st2.json"),
    }


@pytest.mark.parametrize("verb", ["calibrate -o", "calibrate --report", "calibrate --figures",
                                  "batch unit", "batch --summary", "apply", "export -o",
                                  "report -o", "simulate -o", "simulate --truth"])
def test_every_verb_replaces_an_existing_output_only_with_overwrite(sim, tmp_path, capsys,
                                                                    verb):
    argv, target = _verbs(sim, tmp_path)[verb]
    target.write_bytes(b"precious\n")
    before = _state(target.parent)
    message = _error(capsys, argv)
    assert message == f"error: {target} {ALREADY}"
    assert _state(target.parent) == before, "refused before any work: nothing written"
    status = run([str(a) for a in argv] + ["--overwrite"])
    assert status in (0, 4)  # batch: the truth file given as a second log is unusable
    assert target.read_bytes() != b"precious\n"
    assert not list(tmp_path.rglob(".*.tmp"))


@pytest.mark.parametrize("verb", ["calibrate -o", "apply", "export -o", "report -o",
                                  "simulate -o"])
def test_a_device_is_never_replaced_even_with_overwrite(sim, tmp_path, capsys, verb):
    argv, target = _verbs(sim, tmp_path)[verb]
    argv = [Path(os.devnull) if a == target else a for a in argv] + ["--overwrite"]
    message = _error(capsys, argv)
    assert message == ("error: The output /dev/null is not a regular file (a character device):"
                       " fieldcal replaces regular files only; use a regular file path"
                       + (", or omit -o to print to stdout." if verb == "export -o" else "."))
    assert stat.S_ISCHR(os.stat(os.devnull).st_mode)


def test_a_fifo_or_the_processs_stdout_is_refused_as_an_output(sim, tmp_path, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for target, kind in ((fifo, "a FIFO"), (Path("/dev/stdout"),
                                             "a device or a stream of this process")):
        message = _error(capsys, ["export", sim[1], "--format", "json", "-o", target,
                                  "--overwrite"])
        assert message == (f"error: The output {target} is not a regular file ({kind}): "
                           "fieldcal replaces regular files only; use a regular file path, or "
                           "omit -o to print to stdout.")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_a_summary_that_is_a_units_calibration_is_refused(sim, tmp_path, capsys):
    log = sim[0]
    other = tmp_path / "b.csv"
    other.write_bytes(log.read_bytes())
    earlier = tmp_path / "log.cal.json"
    earlier.write_bytes(sim[1].read_bytes())
    before = _state(tmp_path)
    message = _error(capsys, ["calibrate", log, other, "-o", tmp_path, "--summary", earlier,
                              "--overwrite"])
    assert message == (f"error: {earlier} is named twice as an output (unit log's calibration "
                       "and --summary): give each output its own path.")
    assert _state(tmp_path) == before
    message = _error(capsys, ["calibrate", log, other, "-o", tmp_path, "--summary", other,
                              "--overwrite"])
    assert message == (f"error: The output {other} is the input file: choose another path "
                       "(fieldcal never writes over its input).")


@pytest.mark.parametrize("option", ["--report", "--figures"])
def test_outputs_of_one_run_may_not_be_one_file(sim, tmp_path, capsys, option):
    figures = tmp_path / "figs"
    figures.mkdir()
    target = tmp_path / "c.json" if option == "--report" else figures / "accel_log.png"
    other = target if option == "--report" else figures
    message = _error(capsys, ["calibrate", sim[0], "-o", target, option, other, "--overwrite"])
    assert message == (f"error: {target} is named twice as an output (-o and {option}): give "
                       "each output its own path.")
    assert not target.exists()


def test_a_report_that_cannot_be_written_leaves_the_calibration_as_it_was(sim, tmp_path):
    """The report's file is refused by the disk (here a file-size limit: as a full disk)."""
    log, cal = sim
    out = tmp_path / "c.json"
    out.write_bytes(b'{"earlier": true}\n')
    script = ("import resource, signal, sys\n"
              "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
              "resource.setrlimit(resource.RLIMIT_FSIZE, (60000, 60000))\n"
              "sys.argv[0] = 'fieldcal'\n"
              "from fieldcal.__main__ import main\n"
              "main()\n")
    done = subprocess.run([sys.executable, "-c", script, "calibrate", str(log), "-o", str(out),
                           "--report", str(tmp_path / "r.html"), "--overwrite", "-q"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines() == [f"error: Could not write {tmp_path / 'r.html'}: File "
                                        "too large."]
    assert out.read_bytes() == b'{"earlier": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]


def test_an_unwritable_report_folder_is_refused_before_any_work(sim, tmp_path, capsys,
                                                                monkeypatch):
    folder = tmp_path / "ro"
    folder.mkdir()
    out = tmp_path / "c.json"
    out.write_bytes(b"earlier\n")
    real = os.access
    # As root a read-only folder is still writable: say what a read-only medium says.
    monkeypatch.setattr(os, "access", lambda p, mode: real(p, mode) and Path(p) != folder)
    message = _error(capsys, ["calibrate", sim[0], "-o", out, "--report", folder / "r.html",
                              "--overwrite"])
    assert message == (f"error: Could not write {folder / 'r.html'}: its folder {folder} is not "
                       "writable (read-only or not yours): choose another output path.")
    assert out.read_bytes() == b"earlier\n"


def test_a_signal_while_the_report_is_drawn_replaces_nothing(sim, tmp_path, capsys,
                                                             monkeypatch):
    import fieldcal.htmlreport

    out = tmp_path / "c.json"
    out.write_bytes(b"earlier\n")

    def interrupted(*args, **kwargs):
        raise interrupts.Interrupted(15)

    monkeypatch.setattr(fieldcal.htmlreport, "build", interrupted)
    message = _error(capsys, ["calibrate", sim[0], "-o", out, "--report", tmp_path / "r.html",
                              "--overwrite"])
    assert message == "error: interrupted (SIGTERM): no output was written"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]
    assert out.read_bytes() == b"earlier\n"


def test_a_signal_whose_exception_was_lost_still_replaces_nothing(sim, tmp_path, capsys,
                                                                  monkeypatch):
    """A library swallowed the exception (or took the signal): the record still counts."""
    import fieldcal.htmlreport

    out = tmp_path / "c.json"
    out.write_bytes(b"earlier\n")
    build = fieldcal.htmlreport.build

    def swallowed(*args, **kwargs):
        interrupts.received.append(15)
        return build(*args, **kwargs)

    monkeypatch.setattr(fieldcal.htmlreport, "build", swallowed)
    try:
        message = _error(capsys, ["calibrate", sim[0], "-o", out, "--report",
                                  tmp_path / "r.html", "--overwrite"])
    finally:
        interrupts.received.clear()
    assert message == "error: interrupted (SIGTERM): no output was written"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]


@pytest.mark.parametrize("length", [241, 250, 255])
def test_an_output_name_up_to_the_file_systems_limit_is_written(sim, tmp_path, length):
    target = tmp_path / ("c" * (length - 5) + ".json")
    assert run(["calibrate", str(sim[0]), "-o", str(target), "-q"]) == 0
    assert json.loads(target.read_text(encoding="utf-8"))["fieldcal"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [target.name]


def test_an_output_name_over_the_limit_or_a_link_loop_is_one_line(sim, tmp_path, capsys):
    long = tmp_path / ("c" * 256)
    assert _error(capsys, ["calibrate", sim[0], "-o", long]) == (
        f"error: The output name {'c' * 40}... is 256 bytes long, over the 255 its file system "
        "allows: choose a shorter name.")
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    for argv in (["calibrate", sim[0], "-o", loop], ["export", sim[1], "--format", "json",
                                                    "-o", loop, "--overwrite"]):
        assert _error(capsys, argv) == (f"error: {loop} is a symbolic link loop: choose another "
                                        "output path.")


def test_a_manifest_log_that_is_a_link_loop_is_that_units_one_line(sim, tmp_path, capsys):
    loop = tmp_path / "loop.csv"
    loop.symlink_to(loop)
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"unit,log\nu1,{loop}\nu2,{sim[0]}\n", encoding="utf-8")
    assert run(["calibrate", "--manifest", str(manifest), "-o", str(tmp_path / "out"),
                "-q"]) == 4
    rows = (tmp_path / "out" / "summary.csv").read_text(encoding="utf-8").splitlines()
    assert rows[1].startswith(f"u1,unusable,,,,,,,,,{loop} is a symbolic link to nothing or a "
                              "link loop: check the path.,")
    assert _error(capsys, ["calibrate", loop, "-o", tmp_path / "x.json"]) == (
        f"error: {loop} is a symbolic link to nothing or a link loop: check the path.")


def test_python_m_fieldcal_is_the_command(sim, tmp_path):
    done = subprocess.run([sys.executable, "-m", "fieldcal", "export", str(sim[1]),
                           "--format", "json"], capture_output=True, text=True, timeout=60,
                          check=False)
    assert done.returncode == 0 and json.loads(done.stdout)
    done = subprocess.run([sys.executable, "-m", "fieldcal", "calibrate", str(sim[0]), "-o",
                           str(sim[1])], capture_output=True, text=True, timeout=60,
                          check=False)
    assert (done.returncode, done.stderr) == (2, f"error: {sim[1]} {ALREADY}\n")
