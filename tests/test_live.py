"""fieldcal live (issue 22): sources, the incremental engine, the verb, save and bad input.

No hardware: a pseudo-terminal stands for the serial device, a local TCP server and a replayed
file for the others, all carrying simulated recordings. The page's server is replaced by a
stand-in that keeps the session's state callable, so that a test reads what /state serves.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest

from fieldcal.cli import run
from fieldcal.live import engine, parse, session, sources
from fieldcal.livecli import status_line


class _Page:
    """Stand-in for fieldcal.live.server.LiveServer: the same constructor and methods."""

    made: list[_Page] = []

    def __init__(self, state, save, port=None):
        self.state, self.save, self.port = state, save, port
        self.url = "http://127.0.0.1:1/"
        self.started = self.closed = False
        _Page.made.append(self)

    def start(self):
        self.started = True

    def close(self, wait_s: float = 0.0):
        self.closed = True


@pytest.fixture
def page(monkeypatch):
    _Page.made.clear()
    try:
        module = importlib.import_module("fieldcal.live.server")
    except ImportError:
        module = types.ModuleType("fieldcal.live.server")
        monkeypatch.setitem(sys.modules, "fieldcal.live.server", module)
    monkeypatch.setattr(module, "LiveServer", _Page, raising=False)
    return _Page


def _simulate(tmp_path: Path, name: str, *options: str) -> Path:
    log = tmp_path / name
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / f"{name}.truth.json"),
                "--seed", "3", *options]) == 0
    return log


def _calibration(path: Path) -> dict:
    data = json.loads(path.read_text())
    for key in ("created", "source", "input"):
        data.pop(key, None)
    return data


def _offline_equal(tmp_path: Path, cal: Path, log: Path, *options: str) -> None:
    again = tmp_path / "offline.json"
    assert run(["calibrate", str(log), "-o", str(again), "-q", *options]) == 0
    assert _calibration(cal) == _calibration(again)


def _serve_lines(lines: list[str], *, rate: float, burst: int = 1, stall_after: int | None = None,
                 stall_s: float = 0.0, garbage: dict[int, bytes] | None = None
                 ) -> tuple[int, threading.Thread]:
    """A TCP server on 127.0.0.1 that sends ``lines`` at ``rate`` per second, then closes."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def send() -> None:
        conn, _ = listener.accept()
        start = time.monotonic()
        with conn, contextlib.suppress(OSError):  # the session may stop before the end
            for index in range(0, len(lines), burst):
                if stall_after is not None and index == stall_after:
                    time.sleep(stall_s)
                    start += stall_s
                delay = start + index / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if garbage and index in garbage:
                    conn.sendall(garbage[index])
                conn.sendall("".join(f"{line}\n" for line in lines[index:index + burst]).encode())
        listener.close()

    thread = threading.Thread(target=send, daemon=True)
    thread.start()
    return port, thread


# -- the line parser and the engine ---------------------------------------------------------------
def test_a_csv_stream_is_read_by_the_csv_readers_rules():
    parser = parse.LineParser("tcp test")
    got = parser.feed(["# logger v1", "time_s,acc_x,acc_y,acc_z", "0.00,1,2,3", "0.01,1,2,x",
                       "0.02,1,2,4", "time_s,acc_x,acc_y,acc_z", "0.01,1,2,5"], 0.0)
    assert parser.triads == ("accel",)
    assert got.log_lines == ["time_s,acc_x,acc_y,acc_z", "0.00,1,2,3", "0.02,1,2,4"]
    np.testing.assert_array_equal(got.t, [0.0, 0.02])
    assert got.unread == 2  # the letter, and the time that went back; the repeated header
    assert "acc_z" in got.problems[0] and "set aside" in got.problems[0]


def test_motioncal_raw_lines_are_recognised_and_stamped_on_arrival():
    parser = parse.LineParser("serial test")
    got = parser.feed(["garbled half line", "Raw:1,2,3,4,5,6,7,8,9", "Uni:0.1,0.2",
                       "Raw:1,2,3", "Raw:-1,-2,-3,-4,-5,-6,-7,-8,-9"], 1.5)
    assert parser.motioncal and parser.triads == ("accel", "gyro", "mag")
    assert got.log_lines == [parse.MOTIONCAL_HEADER, "1.500000,1,2,3,4,5,6,7,8,9",
                             "1.500000,-1,-2,-3,-4,-5,-6,-7,-8,-9"]
    np.testing.assert_array_equal(got.triads["mag"], [[7, 8, 9], [-7, -8, -9]])
    assert got.unread == 1


def test_a_stream_without_time_gets_the_arrival_time_as_t():
    parser = parse.LineParser("stdin")
    got = parser.feed(["ax,ay,az", "1,2,3"], 2.25)
    assert got.log_lines == ["t,ax,ay,az", "2.250000,1,2,3"]


def test_the_splitter_sets_aside_bytes_that_are_no_text():
    splitter = sources.LineSplitter()
    items = splitter.feed(b"t,ax\n\xff\xfe\x00\x81garbage\n0,1", 0.0)
    assert items[0].lines == ["t,ax"] and items[1].count == 12
    assert splitter.flush(1.0)[0].lines == ["0,1"]


def test_thinning_keeps_the_same_samples_however_the_stream_is_cut():
    values = np.random.default_rng(1).normal(size=(10_000, 3))
    whole, parts = engine.Thinned(500), engine.Thinned(500)
    whole.feed(values)
    for start in range(0, len(values), 333):
        parts.feed(values[start:start + 333])
    assert len(whole.values) <= 500
    np.testing.assert_array_equal(whole.values, parts.values)


def test_until_is_good_or_seconds():
    assert session.check_until("good") == (True, None)
    assert session.check_until("90") == (False, 90.0)
    with pytest.raises(Exception, match="--until takes"):
        session.check_until("soon")


# -- the verb: replay, TCP, until good ----------------------------------------------------------
def test_a_replayed_recording_is_saved_as_calibrate_makes_it(tmp_path, page, capsys):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3", "--mag")
    cal = tmp_path / "cal.json"
    assert run(["live", str(rec), "--replay", "--replay-speed", "40", "-o", str(cal),
                "--no-browser", "-q"]) == 0
    log = tmp_path / "cal.log.csv"
    assert log.read_text() == rec.read_text()  # every row, as it came
    _offline_equal(tmp_path, cal, log)
    state = page.made[0].state()
    assert state["done"] and state["saved"] == {"calibration": str(cal), "log": str(log)}
    assert state["sensors"]["accel"]["poses"] == 14 and state["samples"] == 7300
    assert "replay" in capsys.readouterr().err


@pytest.mark.parametrize("raw", [
    ("--units", "counts", "--accel-offset", "32768", "--gyro-units", "counts"),  # offset binary
    ("--gyro-units", "deg/s", "--mag", "--mag-units", "counts"),
    ("--noisy", "3"),  # uneven-noise holds
    ("--bursty", "8"),  # stamps in bursts, as USB and BLE loggers write them
], ids=["offset-binary", "gyro-deg-mag-counts", "uneven-noise", "bursty"])
def test_raw_data_classes_replayed_equal_calibrate_on_the_log(tmp_path, page, raw):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3", *raw)
    cal = tmp_path / "cal.json"
    assert run(["live", str(rec), "--replay", "--replay-speed", "40", "-o", str(cal),
                "--no-browser", "-q"]) == 0
    log = tmp_path / "cal.log.csv"
    assert log.read_text() == rec.read_text()
    _offline_equal(tmp_path, cal, log)
    accel = page.made[0].state()["sensors"]["accel"]
    assert accel["poses"] == 14 and accel["verdict"]["level"] == "good"


def test_until_good_stops_within_a_few_poses_of_the_offline_verdict(tmp_path, page):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3", "--poses", "random", "--n-poses", "24")
    lines = rec.read_text().splitlines()
    port, sender = _serve_lines(lines, rate=500.0, burst=5)  # 5x the recorded 100 Hz
    cal = tmp_path / "cal.json"
    assert run(["live", f"tcp://127.0.0.1:{port}", "-o", str(cal), "--until", "good",
                "--no-browser", "-q", "--sensors", "accel"]) == 0
    log = tmp_path / "cal.log.csv"
    _offline_equal(tmp_path, cal, log, "--sensors", "accel")
    live_poses = len(json.loads(cal.read_text())["sensors"]["accel"]["intervals"])
    assert live_poses < 24
    # The first pose count at which calibrate's verdict on the recording so far is good.
    t = np.loadtxt(rec, delimiter=",", skiprows=1, usecols=0)
    full = tmp_path / "full.json"
    assert run(["calibrate", str(rec), "-o", str(full), "-q", "--sensors", "accel"]) == 0
    ends = [end for _, end in json.loads(full.read_text())["sensors"]["accel"]["intervals"]]
    first_good = None
    for count, end in enumerate(ends, start=1):
        if count < 12:
            continue
        prefix = tmp_path / f"prefix{count}.csv"
        rows = int(np.searchsorted(t, end + 0.5)) + 1
        prefix.write_text("\n".join(lines[:rows + 1]) + "\n")
        out = tmp_path / f"prefix{count}.json"
        from fieldcal.calibration import Calibration, verdicts
        if run(["calibrate", str(prefix), "-o", str(out), "-q", "--sensors", "accel"]) == 0:
            if verdicts.verdict(Calibration.load(out).accel).level == "good":
                first_good = count
                break
    assert first_good is not None
    assert first_good <= live_poses <= first_good + 3
    sender.join(timeout=5)


# -- the serial port: a pseudo-terminal -----------------------------------------------------------
def _pty_writer(master: int, chunks: list[bytes], *, pause_s: float = 0.0) -> threading.Thread:
    def write() -> None:
        while not _Page.made:  # the port is open (opening it flushes what came before)
            time.sleep(0.01)
        for chunk in chunks:
            os.write(master, chunk)
            time.sleep(pause_s)
        time.sleep(0.3)
        os.close(master)  # the device is unplugged

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    return thread


def test_a_pty_unplugged_mid_recording_keeps_the_log_and_calibrates_it(tmp_path, page, capsys):
    pytest.importorskip("serial")
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3")
    lines = rec.read_text().splitlines()
    cut = len(lines) * 3 // 4  # the device is lost three quarters of the way through
    master, slave = os.openpty()
    chunks = [("\n".join(lines[i:i + 200]) + "\n").encode() for i in range(0, cut, 200)]
    chunks.insert(5, b"!!garbage from a reset!!\nnot,a,row\n")
    writer = _pty_writer(master, chunks, pause_s=0.01)
    cal = tmp_path / "cal.json"
    code = run(["live", os.ttyname(slave), "-o", str(cal), "--no-browser", "-q"])
    writer.join(timeout=5)
    os.close(slave)
    err = capsys.readouterr().err
    assert "device unplugged" in err and "Traceback" not in err
    assert "set aside" in err
    # Ten of the fourteen poses came: calibrate refuses them (exit 3), the log is kept whole.
    state = page.made[0].state()
    assert code == 3 and not cal.exists() and state["unread_lines"] == 2
    assert state["message"].startswith("not calibrated") and "--force" in state["message"]
    log = tmp_path / "cal.log.csv"
    assert log.read_text().splitlines() == lines[:-(-cut // 200) * 200]  # all it sent
    assert run(["calibrate", str(log), "-o", str(cal), "-q", "--force"]) == 0


def test_a_wrong_baud_rate_says_so_and_keeps_what_was_read(tmp_path, page, capsys):
    pytest.importorskip("serial")
    master, slave = os.openpty()
    noise = bytes(np.random.default_rng(2).integers(128, 256, 4000, dtype=np.uint8))
    writer = _pty_writer(master, [noise[i:i + 500] for i in range(0, 4000, 500)])
    cal = tmp_path / "cal.json"
    code = run(["live", os.ttyname(slave), "-o", str(cal), "--no-browser", "-q",
                "--baud", "9600"])
    writer.join(timeout=5)
    os.close(slave)
    err = capsys.readouterr().err
    assert "--baud" in err and "9600" in err and "Traceback" not in err
    assert code == 2 and not cal.exists()
    assert (tmp_path / "cal.log.csv").exists()


def test_without_pyserial_a_serial_source_is_one_clear_line(tmp_path, page, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "serial", None)
    master, slave = os.openpty()
    try:
        code = run(["live", os.ttyname(slave), "-o", str(tmp_path / "cal.json"), "--no-browser"])
    finally:
        os.close(master)
        os.close(slave)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err and "fieldcal[live]" in err[0]


# -- bad input on a TCP stream --------------------------------------------------------------------
def test_bursts_a_stall_and_garbage_are_said_and_the_log_calibrates(tmp_path, page, capsys):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3")
    lines = rec.read_text().splitlines()
    port, sender = _serve_lines(lines, rate=2000.0, burst=100, stall_after=3000,
                                stall_s=session.STALL_S + 1.0,
                                garbage={1000: b"\x00\x01binary\xff\n", 2000: b"1,2\n"})
    cal = tmp_path / "cal.json"
    assert run(["live", f"tcp://127.0.0.1:{port}", "-o", str(cal), "--no-browser"]) == 0
    sender.join(timeout=5)
    out, err = capsys.readouterr()
    assert "no data from tcp://127.0.0.1" in err and "sending again" in err
    assert "no text lines" in err and "set aside" in err and "Traceback" not in err
    assert "accel" in out  # the plain progress lines, then calibrate's summary
    log = tmp_path / "cal.log.csv"
    assert log.read_text().splitlines() == lines
    _offline_equal(tmp_path, cal, log)


def test_outputs_are_never_overwritten_unless_asked(tmp_path, page, capsys):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3")
    cal = tmp_path / "cal.json"
    cal.write_text("mine")
    assert run(["live", str(rec), "--replay", "-o", str(cal), "--no-browser"]) == 2
    assert cal.read_text() == "mine"
    assert "--overwrite" in capsys.readouterr().err


def test_options_of_a_file_on_disk_are_refused(tmp_path, page, capsys):
    assert run(["live", "tcp://127.0.0.1:9", "-o", str(tmp_path / "c.json"), "--topic", "x"]) == 2
    assert "--topic" in capsys.readouterr().err


def test_the_status_line_says_poses_coverage_and_verdict():
    state = {"elapsed_s": 12.0, "samples": 1200, "hold": "steady", "hold_s": 2.5,
             "sensors": {"accel": {"poses": 7, "coverage": {"level": "marginal"},
                                   "verdict": None}}}
    assert status_line(state) == ("12 s, 1200 samples | accel 7 poses, coverage marginal, "
                                  "verdict - | hold steady 2.5 s")


# -- the other stops and sources ------------------------------------------------------------------
def _once_posed(poses: int, then) -> threading.Thread:
    """Call ``then()`` once the session's state holds ``poses`` accelerometer poses."""
    def wait() -> None:
        while not _Page.made:
            time.sleep(0.05)
        while (page := _Page.made[0]).state()["sensors"].get("accel", {}).get("poses", 0) < poses:
            time.sleep(0.05)
        then(page)

    thread = threading.Thread(target=wait, daemon=True)
    thread.start()
    return thread


def test_ctrl_c_stops_and_saves(tmp_path, page, capsys):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3", "--poses", "random", "--n-poses", "30")
    lines = rec.read_text().splitlines()
    # 10x the recorded rate, and the connection held open before the last line: on a loaded
    # machine the refreshes (each waits 9 times its cost) lag the stream, which must not end
    # before the state shows 12 poses (a 30- and a 60-pose stream did, at loads of 4 and 5).
    port, _ = _serve_lines(lines, rate=1000.0, stall_after=len(lines) - 1, stall_s=300.0)
    presser = _once_posed(12, lambda page: os.kill(os.getpid(), signal.SIGINT))
    cal = tmp_path / "cal.json"
    code = run(["live", f"tcp://127.0.0.1:{port}", "-o", str(cal), "--no-browser", "-q",
                "--force"])
    presser.join(timeout=30)
    assert code == 0 and "stopped (Ctrl-C)" in capsys.readouterr().err
    log = tmp_path / "cal.log.csv"
    assert 600 < len(log.read_text().splitlines()) < len(lines)
    _offline_equal(tmp_path, cal, log, "--force")


def test_save_on_the_page_stops_and_answers_with_the_files(tmp_path, page):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3", "--poses", "random", "--n-poses", "30")
    lines = rec.read_text().splitlines()
    # As test_ctrl_c_stops_and_saves: the stream never ends before the state shows 12 poses.
    port, _ = _serve_lines(lines, rate=1000.0, stall_after=len(lines) - 1, stall_s=300.0)
    answers = []
    presser = _once_posed(12, lambda page: answers.append(page.save()))
    cal = tmp_path / "cal.json"
    code = run(["live", f"tcp://127.0.0.1:{port}", "-o", str(cal), "--no-browser", "-q",
                "--force", "--sensors", "accel"])
    presser.join(timeout=30)
    assert code == 0
    assert answers[0]["saved"] == {"calibration": str(cal), "log": str(tmp_path / "cal.log.csv")}
    assert page.made[0].started and page.made[0].closed


def test_until_seconds_and_a_udp_source(tmp_path, page):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3")
    lines = rec.read_text().splitlines()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    stop = threading.Event()

    def send() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            # 50 lines every 20 ms: 25 times the recorded rate, all of it within 6 s.
            for index in range(0, len(lines), 50):
                if stop.wait(0.02):
                    return
                out.sendto(("\n".join(lines[index:index + 50]) + "\n").encode(),
                           ("127.0.0.1", port))

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    cal, log = tmp_path / "cal.json", tmp_path / "udp.csv"
    started = time.monotonic()
    code = run(["live", f"udp://127.0.0.1:{port}", "-o", str(cal), "--log", str(log),
                "--until", "6", "--no-browser", "-q", "--force", "--sensors", "accel"])
    stop.set()
    assert code == 0 and 6.0 <= time.monotonic() - started < 60
    assert page.made[0].state()["samples"] > 500
    _offline_equal(tmp_path, cal, log, "--force", "--sensors", "accel")


STDIN_PROBE = """
import sys, types
module = types.ModuleType("fieldcal.live.server")
class LiveServer:
    def __init__(self, state, save, port=None): self.url = "http://127.0.0.1:1/"
    def start(self): pass
    def close(self, wait_s=0.0): pass
module.LiveServer = LiveServer
try:
    import fieldcal.live.server
except ImportError:
    sys.modules["fieldcal.live.server"] = module
else:
    fieldcal.live.server.LiveServer = LiveServer
from fieldcal.cli import run
sys.exit(run(sys.argv[1:]))
"""


def test_standard_input_is_a_source(tmp_path):
    rec = _simulate(tmp_path, "rec.csv", "--hold", "3")
    cal = tmp_path / "cal.json"
    with rec.open("rb") as stream:
        done = subprocess.run([sys.executable, "-c", STDIN_PROBE, "live", "-", "-o", str(cal),
                               "--no-browser"], stdin=stream, capture_output=True, text=True,
                              timeout=300)
    assert done.returncode == 0, done.stderr
    assert "standard input ended" in done.stderr and "wrote" in done.stdout
    _offline_equal(tmp_path, cal, tmp_path / "cal.log.csv")


def test_a_motioncal_stream_is_logged_with_arrival_times_and_calibrates(tmp_path, page):
    # MotionCal's sketches send no time: each line is stamped as it arrives, so the stream is
    # sent in real time (twice as fast, with the detector's windows halved to match).
    rec = _simulate(tmp_path, "rec.csv", "--poses", "faces", "--hold", "3", "--units", "counts",
                    "--gyro-units", "counts", "--mag", "--mag-units", "counts", "--rate", "100")
    rows = np.loadtxt(rec, delimiter=",", skiprows=1)[:, 1:].astype(int)
    lines = ["Raw:" + ",".join(map(str, row)) for row in rows]
    lines[100:100] = ["Uni:0.01,0.02,9.80", "Cal1:0,0,0"]  # MotionCal's other lines: no rows
    port, sender = _serve_lines(lines, rate=200.0, burst=8)
    cal = tmp_path / "cal.json"
    options = ["--sensors", "accel,mag", "--window", "0.5", "--min-pose", "0.3"]
    assert run(["live", f"tcp://127.0.0.1:{port}", "-o", str(cal), "--no-browser", "-q",
                *options]) == 0
    sender.join(timeout=5)
    log = (tmp_path / "cal.log.csv").read_text().splitlines()
    assert log[0] == "t,ax,ay,az,gx,gy,gz,mx,my,mz" and len(log) == len(rows) + 1
    assert 0 <= float(log[1].split(",")[0]) < float(log[-1].split(",")[0]) < 60
    assert log[1].split(",", 1)[1] == ",".join(map(str, rows[0]))
    assert page.made[0].state()["unread_lines"] == 0
    _offline_equal(tmp_path, cal, tmp_path / "cal.log.csv", *options)
    assert json.loads(cal.read_text())["sensors"]["accel"]["model"]["kind"] == "bias-scale"


def test_the_engine_fed_in_pieces_previews_what_calibrate_fits(tmp_path):
    from fieldcal import pipeline, static
    from fieldcal.calibration import Calibration

    rec = _simulate(tmp_path, "rec.csv", "--hold", "3", "--mag")
    cal = tmp_path / "cal.json"
    assert run(["calibrate", str(rec), "-o", str(cal), "-q"]) == 0
    offline = Calibration.load(cal)
    data = np.loadtxt(rec, delimiter=",", skiprows=1)
    fed = engine.Engine("test", ("accel", "gyro", "mag"), settings=static.DEFAULT_SETTINGS,
                        gravity=9.80665, kind=None, field=pipeline.UNIT_FIELD,
                        units={"accel": "auto", "gyro": "auto", "mag": "auto"})
    for start in range(0, len(data), 997):
        part = data[start:start + 997]
        fed.feed(part[:, 0], {"accel": part[:, 1:4], "gyro": part[:, 4:7], "mag": part[:, 7:10]})
    hold, sensors = fed.refresh()
    # The same blocks, detector and fit as calibrate's: the same poses and parameters.
    accel = {p["name"]: p for p in sensors["accel"]["parameters"]}
    np.testing.assert_allclose(accel["bias"]["value"], offline.accel.model.bias, rtol=1e-9)
    np.testing.assert_allclose(accel["bias"]["sigma"], offline.accel.sigma[:3], rtol=1e-9)
    assert sensors["accel"]["poses"] == 14 and hold["hold"] == "steady"
    # The gyro's still level: its bias within 3σ (the offline fit adds the motions).
    level = sensors["gyro"]["parameters"][0]
    assert np.all(np.abs(np.subtract(level["value"], offline.gyro.offset))
                  < 3 * np.hypot(level["sigma"], offline.gyro.bias_sigma))
    # The magnetometer from 2000 of its samples: the hard iron within 3σ of all of them.
    iron = sensors["mag"]["parameters"][0]
    assert np.all(np.abs(np.subtract(iron["value"], offline.mag.offset))
                  < 3 * np.array(iron["sigma"]))
    assert len(sensors["mag"]["directions"]) <= engine.MAG_KEPT
    assert sensors["mag"]["verdict"]["level"] == "good"


def test_stamps_too_slow_for_detection_are_one_line_and_the_log_is_kept(tmp_path, page, capsys):
    lines = ["t,ax,ay,az"] + [f"{k},0.1,0.2,9.8" for k in range(6)]  # 1 Hz
    port, sender = _serve_lines(lines, rate=50.0)
    cal = tmp_path / "cal.json"
    assert run(["live", f"tcp://127.0.0.1:{port}", "-o", str(cal), "--no-browser", "-q"]) == 2
    sender.join(timeout=5)
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "5 Hz" in err[-1] and "kept in" in err[-1]
    assert not cal.exists()
    assert (tmp_path / "cal.log.csv").read_text().splitlines()[:4] == lines[:4]
