#!/usr/bin/env python3
"""Issue 22's latency and load: fieldcal live on a TCP stream at 100 Hz, 1 kHz and 10 kHz.

    python3 bench/live.py [--seconds 30] [--rates 100,1000,10000] [--poll-ms 250] [--hours 1]

For each rate a simulated recording with all three sensors (accelerometer, gyro,
magnetometer; 14 poses held 3 s) is sent over TCP by a separate process, paced in batches
every 2 ms at its recorded rate. This process runs the session (the source's thread, the
loop, the raw log, the fit's thread) and the page's server; a third process polls
``GET /state`` every ``--poll-ms`` as the page does (250 ms).

- Latency: for every sample, from its batch being sent to the session's state counting it
  (the state ``GET /state`` serves from then on); the page sees it at its next poll, plus
  the time the server takes to answer (also measured, from the poller's side).
- CPU: this process's user + system time over the stream's wall time (one core = 100 %).

Then ``--hours`` of a 1 kHz stream (synthetic poses) are fed straight to the engine as fast as
it takes them, a refresh every 10 s of stream, to show memory and the refresh's cost as a
session grows (the session refreshes at most every REFRESH_COST times that cost).

Needs ``fieldcal.live.server`` (the page's server) in the tree for the HTTP figures. Writes
bench/results/live.md. Scratch files live in a temporary folder.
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

#: The page's poller, in its own process: GET URL/state every PERIOD s, until STOP exists;
#: writes [[sent, answered, samples, bytes]...].
POLLER = r"""
import json, os, sys, time, urllib.request
url, period, out, stop = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
polls = []
while not os.path.exists(stop):
    asked = time.monotonic()
    with urllib.request.urlopen(url + "state") as reply:
        body = reply.read()
    polls.append((asked, time.monotonic(), json.loads(body)["samples"], len(body)))
    time.sleep(period)
json.dump(polls, open(out, "w"))
"""


def _recording(folder: Path, rate: float) -> Path:
    """Simulate in another process: its memory is not the session's."""
    log = folder / f"rec{rate:g}.csv"
    subprocess.run([sys.executable, "-m", "fieldcal", "simulate", "-o", str(log), "--truth",
                    str(folder / "truth.json"), "--seed", "1", "--rate", f"{rate:g}", "--mag",
                    "--hold", "3", "--overwrite"], check=True, capture_output=True)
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
    updates = _recorded(session)
    server_class, polls, stop = _server(), [], folder / f"stop{rate:g}"
    server = poller = None
    if server_class is not None:
        server = server_class(session.state, session.save)
        server.start()
        poller = subprocess.Popen([sys.executable, "-c", POLLER, server.url, str(poll_s),
                                   str(folder / f"polls{rate:g}.json"), str(stop)])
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
    sent = json.loads(sent_file.read_text())
    cpu = (after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime) / wall
    serve = np.array([answered - asked for asked, answered, _, _ in polls]) * 1000
    return {"rate": rate, "latency": _latencies(sent, updates, rate), "cpu": cpu, "wall": wall,
            "load": os.getloadavg()[0],
            "rss_mb": rss_mb, "samples": session.state()["samples"],
            "refresh_ms": 1000 * session.engine.cost_s, "http": server is not None,
            "serve_median_ms": float(np.median(serve)) if len(serve) else None,
            "serve_p99_ms": float(np.percentile(serve, 99)) if len(serve) else None,
            "state_kb": max((p[3] for p in polls), default=0) / 1024, "polls": len(polls)}


def _recorded(session: object) -> list:
    """Record (time, samples) each time the session's state takes new samples in."""
    updates = []
    take = session._take

    def recording(items: list) -> None:
        take(items)
        updates.append((time.monotonic(), session.state()["samples"]))

    session._take = recording
    return updates


def _latencies(sent: list, updates: list, rate: float) -> dict:
    """Per sample, from its batch's send to the first state that counts it (after 3 s)."""
    poll_t = np.array([p[0] for p in updates])
    # The count only grows: the first state with samples > k, for every sample k.
    seen = np.maximum.accumulate(np.array([p[1] for p in updates]))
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
    lines = [
        "# fieldcal live: latency and load (issue 22)", "",
        f"`python3 bench/live.py --seconds {args.seconds:g} --poll-ms {args.poll_ms:g} "
        f"--hours {args.hours:g}` at {git_commit() or 'this tree'}, "
        f"{dt.date.today().isoformat()}, on the team's shared 2-core machine (other jobs "
        f"running).{(' ' + args.note) if args.note else ''} Simulated recordings with "
        "accelerometer, gyro and magnetometer, sent over TCP on 127.0.0.1 by another process "
        f"in batches every 2 ms, {args.seconds:g} s each.", "",
        "- latency: from a sample's batch being sent to the session's state counting it "
        "(what `GET /state` serves from then on; samples of the first 3 s left out: the "
        "engine's 2 s rate window);",
        f"- serve: `GET /state` answered, seen from another process polling every "
        f"{args.poll_ms:g} ms as the page does (the page shows a sample at its first poll "
        "after the latency, then the serve time later);",
        "- CPU: this process's user + system time over the stream's wall time (100 % = one "
        "core): the source's thread, the loop, the raw log, the fit's refreshes, the server.",
        "- load: the machine's 1-minute load average at the end of the stream (2 cores).",
        "", "| rate | samples | latency median | p99 | max | serve median | p99 | state | "
        "CPU (one core) | peak RSS | load |", "| --- | --- | --- | --- | --- | --- | --- | --- "
        "| --- | --- | --- |"]
    for r in results:
        lat = r["latency"]
        serve = ("no server" if r["serve_median_ms"] is None else
                 f"{r['serve_median_ms']:.1f} ms | {r['serve_p99_ms']:.1f} ms")
        lines.append(f"| {r['rate']:g} Hz | {r['samples']} | {lat['median_ms']:.1f} ms | "
                     f"{lat['p99_ms']:.1f} ms | {lat['max_ms']:.1f} ms | {serve} | "
                     f"{r['state_kb']:.0f} KB | {100 * r['cpu']:.1f} % | {r['rss_mb']:.0f} MB | "
                     f"{r['load']:.1f} |")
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
    parser.add_argument("--poll-ms", type=float, default=250.0)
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
