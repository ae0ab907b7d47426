"""The live page's share of the latency and load: serialising the state, serving it, showing it.

For states of three sizes (the accelerometer's 14 poses alone; all three sensors with 500 and
with 2000 magnetometer samples, the engine's cap): the cost of ``as_json``, the round trip of
``GET /state`` through ``LiveServer`` (keep-alive, as the page polls), and in headless
Chromium the time from the state changing in the process to the page's DOM showing it,
with the polls the page makes per second and the CPU the process spends serving them.
The session's own share (a sample read, fitted and put into the state) is measured by the
session's benchmark; the page's latency here adds to it.

    python3 bench/live_page.py [--changes 60]

Writes bench/results/live_page.md.
"""

from __future__ import annotations

import argparse
import http.client
import os
import random
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _common import git_commit  # noqa: E402

from fieldcal.live.server import HOST, LiveServer, StateJson, as_json  # noqa: E402
from tests.test_live_page import CHROMIUM, Browser  # noqa: E402


def state_of(mag: int, decimals: int | None = None, seed: int = 0) -> dict[str, Any]:
    """A state as the engine makes it: unit directions, rounded to ``decimals`` if given."""
    rng = np.random.default_rng(seed)

    def units(n: int) -> list[list[float]]:
        v = rng.normal(size=(n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        return (v if decimals is None else np.round(v, decimals)).tolist()

    def sensor(directions: list[list[float]]) -> dict[str, Any]:
        return {"poses": len(directions), "directions": directions,
                "current": directions[-1] if directions else None,
                "coverage": {"level": "marginal", "words": "cond(H) = 7.9: add two corners"},
                "next": {"words": "hold the device with corner +X-Y-Z up",
                         "direction": [0.577, -0.577, -0.577]},
                "parameters": [{"name": name, "value": rng.normal(size=3).tolist(),
                                "sigma": np.abs(rng.normal(size=3)).tolist(), "unit": "m/s²"}
                               for name in ("bias", "scale", "angles")],
                "norm_error": {"before": 0.31, "after": 0.011, "unit": "m/s²"},
                "verdict": {"level": "caution", "words": "coverage marginal"}}

    sensors = {"accel": sensor(units(14))}
    if mag:
        sensors["gyro"] = {**sensor([]), "next": None}
        sensors["mag"] = sensor(units(mag))
    return {"version": 1, "source": "bench", "elapsed_s": 1.0, "samples": 0, "rate_hz": 1000.0,
            "hold": "steady", "hold_s": 1.0, "message": None, "connected": True,
            "sensors": sensors, "done": False, "saved": None}


def quantiles(ms: list[float]) -> str:
    return f"{np.median(ms):.2f} | {np.percentile(ms, 99):.2f}"


def serialise(state: dict[str, Any], reps: int = 200) -> tuple[int, list[float], list[float]]:
    """Bytes; ms of as_json; ms of the server's StateJson on polls of the same lists."""
    plain, polled, polls = [], [], StateJson()
    polls(state)
    for _ in range(reps):
        started = time.perf_counter()
        body = as_json(state)
        plain.append(1e3 * (time.perf_counter() - started))
        started = time.perf_counter()
        polls({**state, "samples": state["samples"] + 1})  # a shallow copy, as the session's
        polled.append(1e3 * (time.perf_counter() - started))
    return len(body), plain, polled


def round_trips(state: dict[str, Any], reps: int = 300) -> list[float]:
    server = LiveServer(lambda: state, lambda: {})
    server.start()
    port = int(server.url.rsplit(":", 1)[1].strip("/"))
    connection = http.client.HTTPConnection(HOST, port)
    times = []
    try:
        for _ in range(reps):
            started = time.perf_counter()
            connection.request("GET", "/state")
            connection.getresponse().read()
            times.append(1e3 * (time.perf_counter() - started))
    finally:
        connection.close()
        server.close()
    return times


#: Records when the page's header shows each sample count (Date.now(), ms since the epoch).
WATCH = """(() => {
  window.seen = {};
  const stats = document.getElementById('stats');
  new MutationObserver(() => {
    const m = stats.textContent.match(/(\\d+) samples/);
    if (m && !(m[1] in window.seen)) window.seen[m[1]] = Date.now();
  }).observe(stats, {childList: true, characterData: true, subtree: true});
  return true;
})()"""


def page(state: dict[str, Any], changes: int, folder: Path) -> dict[str, Any]:
    """Latency from a change of the state to the page showing it; polls and CPU meanwhile."""
    lock, polls = threading.Lock(), [0]
    current = dict(state)

    def served() -> dict[str, Any]:
        with lock:
            polls[0] += 1
            return current

    server = LiveServer(served, lambda: {})
    server.start()
    folder.mkdir()
    shown = Browser(folder, server.url)
    try:
        shown.wait("document.body.dataset.state === 'shown'", "the page")
        shown.eval(WATCH)
        changed: dict[int, float] = {}
        cpu, wall, polls[0] = time.process_time(), time.monotonic(), 0
        for k in range(1, changes + 1):
            time.sleep(random.uniform(0.2, 0.5))  # changes at random phases of the polls
            with lock:
                current = {**current, "samples": k}
                changed[k] = time.time() * 1e3
        time.sleep(1.5)
        cpu, wall = time.process_time() - cpu, time.monotonic() - wall
        seen = shown.eval("window.seen")
    finally:
        shown.close()
        server.close()
    late = [seen[str(k)] - t for k, t in changed.items() if str(k) in seen]
    return {"latency": late, "missed": changes - len(late), "polls_s": polls[0] / wall,
            "cpu": cpu / wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--changes", type=int, default=60)
    args = parser.parse_args()
    random.seed(1)
    sizes = {"accel, 14 poses": (0, None), "accel+gyro+mag, 500 mag samples": (500, None),
             "accel+gyro+mag, 2000 mag samples": (2000, None),
             "accel+gyro+mag, 2000 mag samples to 4 decimals (as the engine sends them)":
                 (2000, 4)}
    lines = ["# The live page: serialising, serving and showing the state", "",
             f"`python3 bench/live_page.py --changes {args.changes}` at {git_commit()}, "
             f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the start "
             "(the machine is shared: times are upper bounds).", "",
             "Times in ms, median and 99th percentile. *Page* is from the state changing in the "
             "process to the page's DOM showing it (Chromium, headless): the page polls every "
             "100 ms, or 20 times the server's cost of an answer when that is longer. *CPU* is "
             "the process's CPU time over wall time while the page polls (the test double's "
             "state costs nothing to make: the session's own `state()` adds its cost). The "
             "state changes every 0.2-0.5 s; a change followed by the next one before a poll is "
             "never shown (counted). *StateJson* is what the server serialises per poll between "
             "two refreshes of the fit (the directions are the same list objects: only the rest "
             "is serialised); *GET /state* and *page* run with it.", "",
             "| state | JSON bytes | as_json median | p99 | StateJson median | p99 | "
             "GET /state median | p99 | page median | p99 | polls/s | CPU |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    with tempfile.TemporaryDirectory() as folder:
        for number, (name, (mag, decimals)) in enumerate(sizes.items()):
            state = state_of(mag, decimals)
            size, dumped, polled = serialise(state)
            trips = round_trips(state)
            if CHROMIUM is None:
                shown = "(no chromium)"
            else:
                seen = page(state, args.changes, Path(folder) / str(number))
                shown = (f"{quantiles(seen['latency'])} | {seen['polls_s']:.1f} | "
                         f"{100 * seen['cpu']:.1f} %")
                if seen["missed"]:
                    shown += f" ({seen['missed']} changes never shown)"
            lines.append(f"| {name} | {size} | {quantiles(dumped)} | {quantiles(polled)} | "
                         f"{quantiles(trips)} | {shown} |")
            print(lines[-1], flush=True)
    lines += ["", f"Load average at the end: {os.getloadavg()[0]:.1f}.", ""]
    out = HERE / "results" / "live_page.md"
    out.write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
