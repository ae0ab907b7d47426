#!/usr/bin/env python3
"""Issue 22's latency and load: fieldcal live on a TCP stream at 100 Hz, 1 kHz and 10 kHz.

    python3 bench/live.py [--seconds 30] [--rates 100,1000,10000] [--poll-ms 20] [--hours 1]

For each rate a simulated recording with all three sensors (accelerometer, gyro,
magnetometer; 14 poses held 3 s) is sent over TCP by a separate process, paced in batches
every 2 ms at its recorded rate; this process runs the session (the source's thread, the
engine, the raw log) and the page's server, and a third process polls ``GET /state`` every
``--poll-ms`` as the page does. For every sample, the latency is the time from its batch
being sent to the first poll whose ``samples`` includes it (the poll's period adds up to that
much). CPU is this process's user+system time over the wall time of the stream (one core =
100 %), the server's replies included. Without ``fieldcal.live.server`` in the tree, the
poller is a thread calling the state directly, and the results say so.

Then ``--hours`` of a 1 kHz stream (synthetic poses) are fed straight to the engine as fast as
it takes them, refreshing every 10 s of stream time, to show memory and the refresh's cost as
a session grows (the session refreshes at most every REFRESH_COST times that cost).

Writes bench/results/live.md. Scratch files live in a temporary folder.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the fieldcal command sets it

import numpy as np  # noqa: E402 - after the thread count, which numpy reads when it loads
from _common import git_commit  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "live.md"

#: The sender, in its own process: a TCP server on 127.0.0.1 that sends LOG's lines paced at
#: RATE per second in batches every 2 ms for SECONDS, then writes [[first, count, time]...].
SENDER = r"""
import json, socket, sys, time
log, out, ready = sys.argv[1], sys.argv[4], sys.argv[5]
rate, seconds = float(sys.argv[2]), float(sys.argv[3])
lines = open(log).read().splitlines()
header, rows = lines[0], lines[1:1 + int(rate * seconds)]
listener = socket.create_server(("127.0.0.1", 0))
open(ready, "w").write(str(listener.getsockname()[1]))
conn, _ = listener.accept()
conn.sendall((header + "\n").encode())
sent, start, index = [], time.monotonic(), 0
while index < len(rows):
    due = int((time.monotonic() - start) * rate) + 1
    if due > index:
        batch = rows[index:due]
        conn.sendall(("\n".join(batch) + "\n").encode())
        sent.append((index, len(batch), time.monotonic()))
        index = due
    time.sleep(0.002)
conn.close()
json.dump(sent, open(out, "w"))
"""

#: The page's poller, in its own process: GET URL/state every PERIOD s, until STOP exists.
POLLER = r"""
import json, os, sys, time, urllib.request
url, period, out, stop = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
polls = []
while not os.path.exists(stop):
    with urllib.request.urlopen(url + "state") as reply:
        state = json.loads(reply.read())
    polls.append((time.monotonic(), state["samples"]))
    time.sleep(period)
json.dump(polls, open(out, "w"))
"""


def _recording(folder: Path, rate: float) -> Path:
    from fieldcal.cli import run

    log = folder / f"rec{rate:g}.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "truth.json"), "--seed", "1",
                "--rate", f"{rate:g}", "--mag", "--hold", "3", "--overwrite"]) == 0
    return log


def _session(folder: Path, port: int) -> object:
    from fieldcal import pipeline, static
    from fieldcal.live.engine import Engine
    from fieldcal.live.parse import LineParser
    from fieldcal.live.session import Session
    from fieldcal.live.sources import TcpSource

    source = TcpSource("127.0.0.1", port)

    def make(triads: tuple[str, ...]) -> Engine:
        return Engine(source.name, triads, settings=static.DEFAULT_SETTINGS, gravity=9.80665,
                      kind=None, field=pipeline.UNIT_FIELD,
                      units={"accel": "auto", "gyro": "auto", "mag": "auto"})

    log = folder / f"live{port}.csv"
    return Session(source, LineParser(source.name), make, open(log, "w"), log,
                   say=lambda text: None)


def _server():
    try:
        from fieldcal.live.server import LiveServer
    except ImportError:
        return None
    return LiveServer


def run_rate(folder: Path, rate: float, seconds: float, poll_s: float) -> dict:
    log = _recording(folder, rate)
    sent_file, ready = folder / f"sent{rate:g}.json", folder / f"ready{rate:g}"
    sender = subprocess.Popen([sys.executable, "-c", SENDER, str(log), str(rate), str(seconds),
                               str(sent_file), str(ready)])
    while not ready.exists() or not ready.read_text():
        time.sleep(0.01)
    session = _session(folder, int(ready.read_text()))
    server_class, polls, stop = _server(), [], folder / f"stop{rate:g}"
    server = poller = None
    if server_class is not None:
        server = server_class(session.state, session.save)
        server.start()
        poller = subprocess.Popen([sys.executable, "-c", POLLER, server.url, str(poll_s),
                                   str(folder / f"polls{rate:g}.json"), str(stop)])
    else:
        def poll() -> None:
            while not stop.exists():
                polls.append((time.monotonic(), session.state()["samples"]))
                time.sleep(poll_s)

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
    before, wall = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    session.run()  # until the sender closes the connection
    after, wall = resource.getrusage(resource.RUSAGE_SELF), time.monotonic() - wall
    rss_mb = after.ru_maxrss / 1024
    time.sleep(3 * poll_s)
    stop.write_text("")
    sender.wait()
    if server is not None:
        poller.wait()
        polls = json.loads((folder / f"polls{rate:g}.json").read_text())
        server.close()
    else:
        poller.join()
    sent = json.loads(sent_file.read_text())
    cpu = (after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime) / wall
    return {"rate": rate, "latency": _latencies(sent, polls, rate), "cpu": cpu, "wall": wall,
            "rss_mb": rss_mb, "samples": session.state()["samples"],
            "refresh_ms": 1000 * session.engine.cost_s, "http": server is not None}


def _latencies(sent: list, polls: list, rate: float) -> dict:
    """Per sample, from its batch's send to the first poll that counts it (after 3 s)."""
    poll_t = np.array([p[0] for p in polls])
    poll_n = np.array([p[1] for p in polls])
    # The count only grows: the first poll with samples > k, for every sample k.
    seen = np.maximum.accumulate(poll_n)
    latency = []
    for first, count, at in sent:
        if first < 3 * rate:  # the engine's first 2 s are its rate window
            continue
        k = np.arange(first, first + count)
        index = np.searchsorted(seen, k, side="right")
        ok = index < len(poll_t)
        latency.append(poll_t[index[ok]] - at)
    values = np.concatenate(latency) * 1000
    return {"median_ms": float(np.median(values)), "p99_ms": float(np.percentile(values, 99)),
            "max_ms": float(values.max()), "count": int(len(values))}


def run_hours(hours: float) -> list[dict]:
    """Feed ``hours`` of a 1 kHz accel+gyro+mag stream to the engine; memory and refresh cost."""
    from fieldcal import pipeline, static
    from fieldcal.live.engine import Engine

    engine = Engine("synthetic", ("accel", "gyro", "mag"), settings=static.DEFAULT_SETTINGS,
                    gravity=9.80665, kind=None, field=pipeline.UNIT_FIELD,
                    units={"accel": "auto", "gyro": "auto", "mag": "auto"})
    rng = np.random.default_rng(5)
    rate, chunk_s, rows = 1000.0, 10.0, []
    up = rng.normal(size=(64, 3))
    up /= np.linalg.norm(up, axis=1)[:, None]
    checkpoints = {int(m * 60 / chunk_s) for m in (1, 10, 30, 60, 120, 240) if m <= hours * 60}
    for step in range(int(hours * 3600 / chunk_s)):
        t = (step * chunk_s * rate + np.arange(int(chunk_s * rate))) / rate
        # Held 8 s, then 2 s turning to the next orientation.
        a, b = up[step % 64], up[(step + 1) % 64]
        w = np.clip((t - t[0] - 8.0) / 2.0, 0, 1)[:, None]
        direction = (1 - w) * a + w * b
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        accel = 9.81 * direction + 0.01 * rng.normal(size=(len(t), 3))
        gyro = 0.001 * rng.normal(size=(len(t), 3)) + (w > 0) * (w < 1) * 0.3
        mag = 50 * direction[:, [1, 2, 0]] + 0.2 * rng.normal(size=(len(t), 3))
        engine.feed(t, {"accel": accel, "gyro": gyro, "mag": mag})
        engine.refresh()
        if step + 1 in checkpoints:
            usage = resource.getrusage(resource.RUSAGE_SELF)
            rows.append({"minutes": (step + 1) * chunk_s / 60, "samples": engine.samples,
                         "rss_mb": _rss_mb(), "peak_mb": usage.ru_maxrss / 1024,
                         "refresh_ms": 1000 * engine.cost_s})
    return rows


def _rss_mb() -> float:
    with open("/proc/self/statm") as stream:
        return int(stream.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def write(results: list[dict], hours: list[dict], args: argparse.Namespace) -> None:
    http = all(r["http"] for r in results)
    lines = [
        "# fieldcal live: latency and load (issue 22)", "",
        f"`python3 bench/live.py --seconds {args.seconds:g} --poll-ms {args.poll_ms:g} "
        f"--hours {args.hours:g}` at {git_commit() or 'this tree'}, "
        f"{dt.date.today().isoformat()}, on the team's shared 2-core machine (other jobs "
        f"running).{(' ' + args.note) if args.note else ''} Simulated recordings with "
        "accelerometer, gyro and magnetometer sent over TCP on 127.0.0.1 by another process in batches every 2 ms.", "",
        ("Latency: from a sample's batch being sent to the first `GET /state` (another process, "
         f"every {args.poll_ms:g} ms, through the page's server) whose `samples` counts it. "
         if http else
         "Latency: from a sample's batch being sent to the first read of the state dict "
         f"(`Session.state()`, a thread every {args.poll_ms:g} ms) that counts it — the page's "
         "server was not in this tree, so no HTTP. "),
        f"The poll period adds up to {args.poll_ms:g} ms (half of it on average). Samples of "
        "the first 3 s are left out (the engine's 2 s rate window). CPU: this process's user + "
        "system time over the stream's wall time (100 % = one core): the source's thread, the "
        "session, the raw log, the engine's refreshes" + (", the server's replies." if http
                                                          else "."), "",
        "| rate | samples | latency median | p99 | max | CPU (one core) | last refresh | "
        "peak RSS |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        lat = r["latency"]
        lines.append(f"| {r['rate']:g} Hz | {r['samples']} | {lat['median_ms']:.1f} ms | "
                     f"{lat['p99_ms']:.1f} ms | {lat['max_ms']:.1f} ms | {100 * r['cpu']:.1f} % | "
                     f"{r['refresh_ms']:.0f} ms | {r['rss_mb']:.0f} MB |")
    lines += ["", "Aim (issue 22): under 100 ms and under 10 % of one core at 1 kHz.", ""]
    if hours:
        lines += [f"A {args.hours:g} h stream at 1 kHz (synthetic: 64 orientations held 8 s, "
                  "2 s turns), fed to the engine as fast as it takes it, a refresh every 10 s "
                  "of stream:", "",
                  "| stream time | samples | RSS | peak RSS | refresh cost |",
                  "| --- | --- | --- | --- | --- |"]
        lines += [f"| {h['minutes']:g} min | {h['samples']:,} | {h['rss_mb']:.0f} MB | "
                  f"{h['peak_mb']:.0f} MB | {h['refresh_ms']:.0f} ms |" for h in hours]
        lines += ["", "The session refreshes at most every REFRESH_COST (9) times a refresh's "
                  "cost, so a costlier refresh keeps the fit's share of a core near a tenth "
                  "and shows the new poses later.", ""]
    RESULTS.write_text("\n".join(lines))
    print("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--rates", default="100,1000,10000")
    parser.add_argument("--poll-ms", type=float, default=20.0)
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--note", default="", help="A sentence for the results (the tree).")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        results = [run_rate(Path(scratch), float(rate), args.seconds, args.poll_ms / 1000)
                   for rate in args.rates.split(",")]
    hours = run_hours(args.hours) if args.hours > 0 else []
    write(results, hours, args)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
