"""The live page's server (127.0.0.1 only, /state, /save, 404) and the page in a real browser.

The browser tests drive headless Chromium over the DevTools protocol (CDP) on a websocket,
through tornado's websocket client (installed with fieldcal[dask]'s distributed): several
snapshots of one page's life, a click on its save button, and its console's errors.
"""

from __future__ import annotations

import asyncio
import http.client
import itertools
import json
import math
import re
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal.errors import InputError
from fieldcal.live.server import HOST, LiveServer, StateJson, as_json


class States:
    """A test double of the session: a state whose poses the test adds, and a save that counts."""

    FACES = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    CORNERS = [[x / 3 ** 0.5, y / 3 ** 0.5, z / 3 ** 0.5]
               for x, y, z in itertools.product((1, -1), repeat=3)]

    def __init__(self) -> None:
        self.poses = 0
        self.message: str | None = None
        self.saves = 0
        self.lock = threading.Lock()
        self.override: dict[str, Any] | None = None

    def state(self) -> dict[str, Any]:
        with self.lock:
            return self.override if self.override is not None else self.built()

    def built(self) -> dict[str, Any]:
        """The state of the poses so far."""
        held = (self.FACES + self.CORNERS)[:self.poses]
        # The magnetometer's samples: a ring about Z that widens with the poses.
        mag = [[math.cos(a) * math.cos(e), math.sin(a) * math.cos(e), math.sin(e)]
               for a in [i * 0.3 for i in range(21)]
               for e in [j * 0.25 - 0.1 * self.poses for j in range(self.poses + 1)]]
        sensor = {"poses": self.poses, "directions": held,
                  "current": held[-1] if held else None,
                  "coverage": {"level": "good" if self.poses >= 12 else "poor",
                               "words": f"{self.poses} poses"},
                  "next": {"words": "hold the device with +Z up", "direction": [0, 0, 1]},
                  "parameters": [{"name": "bias", "value": [0.01, -0.02, 0.03],
                                  "sigma": [0.001, 0.001, 0.002], "unit": "m/s²"}],
                  "norm_error": {"before": 1.2, "after": 0.05, "unit": "%"},
                  "verdict": {"level": "caution", "words": "keep going"}}
        return {"version": 1, "source": "test double", "elapsed_s": 2.0 * self.poses,
                "samples": 100 * self.poses, "rate_hz": 100.0, "hold": "steady",
                "hold_s": 1.5, "message": self.message, "connected": self.message is None,
                "sensors": {"accel": sensor, "mag": {**sensor, "directions": mag}},
                "done": False, "saved": None}

    def save(self) -> dict[str, Any]:
        with self.lock:
            self.saves += 1
        # As the session answers: where the files went, and the message saying so.
        return {"saved": {"calibration": "/tmp/cal <&>.json", "log": "/tmp/cal.csv"},
                "message": "saved /tmp/cal <&>.json (and the log /tmp/cal.csv)"}


@pytest.fixture
def served():
    states = States()
    server = LiveServer(states.state, states.save)
    server.start()
    yield server, states
    server.close()


def request(server: LiveServer, method: str, path: str, headers: dict[str, str] | None = None,
            ) -> tuple[int, dict[str, str], bytes]:
    port = int(server.url.rsplit(":", 1)[1].strip("/"))
    connection = http.client.HTTPConnection(HOST, port, timeout=10)
    connection.request(method, path, headers=headers or {})
    answer = connection.getresponse()
    body = answer.read()
    connection.close()
    return answer.status, dict(answer.getheaders()), body


def port_of(server: LiveServer) -> int:
    return int(server.url.rsplit(":", 1)[1].strip("/"))


# -- the server ----------------------------------------------------------------------------
def test_it_listens_on_127_0_0_1_only(served):
    server, _ = served
    assert server.url == f"http://127.0.0.1:{port_of(server)}/"
    assert server._server is not None and server._server.server_address[0] == "127.0.0.1"
    # Linux routes all of 127/8 to the loopback device: a server bound to every interface
    # (0.0.0.0) answers at 127.0.0.2 too, one bound to 127.0.0.1 does not.
    wide = socket.socket()
    wide.bind(("0.0.0.0", 0))
    wide.listen()
    try:
        socket.create_connection(("127.0.0.2", wide.getsockname()[1]), timeout=5).close()
    except OSError:
        pytest.skip("127.0.0.2 does not reach this computer's loopback here")
    finally:
        wide.close()
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection(("127.0.0.2", port_of(server)), timeout=5)
    with socket.create_connection(("127.0.0.1", port_of(server)), timeout=5):
        pass


def test_the_page_the_state_and_404(served):
    server, states = served
    states.poses = 3
    status, headers, body = request(server, "GET", "/")
    assert status == 200 and headers["Content-Type"] == "text/html; charset=utf-8"
    assert b"<title>fieldcal live</title>" in body and b"http" not in body.split(b"<script>")[1]
    assert "default-src 'none'" in headers["Content-Security-Policy"]
    status, headers, body = request(server, "GET", "/state")
    assert status == 200 and headers["Content-Type"] == "application/json"
    assert headers["Cache-Control"] == "no-store"
    assert float(headers["X-Fieldcal-Cost-Ms"]) >= 0  # the page paces its polls by it
    assert json.loads(body) == json.loads(json.dumps(states.state()))
    for method, path in (("GET", "/nothing"), ("GET", "/state/x"), ("POST", "/state"),
                         ("GET", "/save"), ("PUT", "/save")):
        status, _, body = request(server, method, path, {"X-Fieldcal": "save"})
        assert status in (404, 501), (method, path)
        if status == 404:
            assert json.loads(body) == {"error": f"no such page: {path}"}
    assert states.saves == 0


def test_save_is_called_by_post_from_the_page_only(served):
    server, states = served
    status, _, body = request(server, "POST", "/save", {"X-Fieldcal": "save"})
    assert status == 200 and json.loads(body) == states.save() and states.saves == 2
    # A form or script of another site cannot send the header without a preflight; a page
    # under another host name (DNS rebinding) names that host.
    assert request(server, "POST", "/save")[0] == 403
    assert request(server, "POST", "/save", {"X-Fieldcal": "save", "Host": "evil.example"}
                   )[0] == 403
    assert request(server, "GET", "/state", {"Host": f"evil.example:{port_of(server)}"}
                   )[0] == 403
    assert request(server, "GET", "/state", {"Host": f"localhost:{port_of(server)}"})[0] == 200
    assert states.saves == 2


def test_a_failing_state_or_save_is_one_line_of_json_and_nan_is_null(capfd):
    from fieldcal.errors import FieldcalError

    def broken() -> dict[str, Any]:
        raise ZeroDivisionError("boom\nsecond line")

    def refused() -> dict[str, Any]:
        raise FieldcalError("cal.json exists: give another name.")

    server = LiveServer(broken, refused)
    server.start()
    try:
        status, _, body = request(server, "GET", "/state")
        assert status == 500
        assert json.loads(body) == {"error": "internal error (a bug in fieldcal): boom"}
        status, _, body = request(server, "POST", "/save", {"X-Fieldcal": "save"})
        assert (status, json.loads(body)) == (500, {"error": "cal.json exists: give another name."})
    finally:
        server.close()
    assert capfd.readouterr().err == ""  # no traceback, no request log
    server = LiveServer(lambda: {"a": [math.nan, 1.5, {"b": math.inf}], "c": -math.inf},
                        lambda: {})
    server.start()
    try:
        assert json.loads(request(server, "GET", "/state")[2]) == {"a": [None, 1.5, {"b": None}],
                                                                   "c": None}
    finally:
        server.close()


JSONABLE = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=80) | st.dictionaries(st.text(max_size=5), inner,
                                                                  max_size=5),
    max_leaves=400)


@settings(max_examples=60, deadline=None)
@given(JSONABLE, JSONABLE)
def test_the_polled_state_is_the_json_of_the_state_whatever_it_holds(first, second):
    serialise = StateJson()
    for value in (first, first, second, {"a": first, "b": [first, second]}, first):
        assert serialise(value) == as_json(value)
        json.loads(serialise(value))  # what JSON.parse reads: no NaN, no Infinity


def test_a_long_list_polled_again_is_not_serialised_again(monkeypatch):
    from fieldcal.live import server as module

    made: list[int] = []
    dumps = module._dumps
    monkeypatch.setattr(module, "_dumps", lambda v: made.append(len(v)) or dumps(v))
    serialise = StateJson()
    samples = [[1.0, 0.0, 0.0]] * 2000
    state = {"sensors": {"mag": {"directions": samples, "poses": 3}}, "samples": 1}
    serialise(state)
    assert sorted(made) == [2, 2000]  # the skeleton, then the samples
    made.clear()
    again = {**state, "samples": 2}  # the session's shallow copy: the same samples' list
    polled = serialise(again)
    assert made == [2]
    assert polled == as_json(again)
    fresh = {"sensors": {"mag": {"directions": [[0.0, 1.0, 0.0]] * 2000}}}  # a refresh
    assert serialise(fresh) == as_json(fresh)


def test_close_frees_the_port_and_ends_open_connections():
    server = LiveServer(lambda: {"n": 1}, lambda: {})
    server.start()
    port = port_of(server)
    kept = http.client.HTTPConnection(HOST, port, timeout=5)  # a browser's keep-alive poll
    kept.request("GET", "/state")
    assert json.loads(kept.getresponse().read()) == {"n": 1}
    server.close()
    server.close()  # twice is harmless
    with pytest.raises((ConnectionError, http.client.HTTPException, OSError)):
        kept.request("GET", "/state")
        kept.getresponse().read()
    with socket.socket() as again:  # the port is free: another server can take it
        again.bind((HOST, port))
    again = LiveServer(lambda: {"n": 2}, lambda: {}, port=port)
    again.start()
    try:
        assert again.url == f"http://127.0.0.1:{port}/"
        assert json.loads(request(again, "GET", "/state")[2]) == {"n": 2}
        # A port in use is one clear line.
        with pytest.raises(InputError, match=rf"cannot serve the live page on 127.0.0.1:{port}: "
                           r".*; choose another port, or none for a free one\."):
            LiveServer(lambda: {}, lambda: {}, port=port).start()
    finally:
        again.close()
    with pytest.raises(RuntimeError):
        _ = LiveServer(lambda: {}, lambda: {}).url


def test_close_answers_a_save_in_flight_and_waits_for_a_watching_page_to_poll():
    release = threading.Event()

    def save() -> dict[str, Any]:  # as the session's: returns once the files are written
        release.wait(30)
        return {"saved": {"calibration": "cal.json", "log": "cal.log.csv"}, "message": "saved"}

    server = LiveServer(lambda: {"done": release.is_set()}, save)
    server.start()
    answers: list[tuple[int, bytes]] = []
    saving = threading.Thread(target=lambda: answers.append(request(
        server, "POST", "/save", {"X-Fieldcal": "save"})[::2]))
    saving.start()
    assert request(server, "GET", "/state")[2] == b'{"done":false}'  # a page is watching
    closing = threading.Thread(target=server.close, kwargs={"wait_s": 30.0})
    closing.start()
    closing.join(0.5)
    assert closing.is_alive()  # waiting for the page's next poll
    release.set()
    saving.join(30)
    assert answers == [(200, b'{"saved":{"calibration":"cal.json","log":"cal.log.csv"},'
                              b'"message":"saved"}')]
    assert request(server, "GET", "/state")[2] == b'{"done":true}'  # the page sees the end
    closing.join(30)
    assert not closing.is_alive()
    # Nobody polled (--no-browser): close does not wait.
    alone = LiveServer(lambda: {}, lambda: {})
    alone.start()
    closing = threading.Thread(target=alone.close, kwargs={"wait_s": 30.0})
    closing.start()
    closing.join(10)
    assert not closing.is_alive()


def test_a_bad_body_length_is_answered_and_the_connection_closed(served):
    server, states = served
    for length in ("abc", str(1 << 20)):
        with socket.create_connection((HOST, port_of(server)), timeout=10) as raw:
            raw.sendall(f"POST /save HTTP/1.1\r\nHost: {HOST}:{port_of(server)}\r\n"
                        f"X-Fieldcal: save\r\nContent-Length: {length}\r\n\r\n".encode())
            answer = b""
            while chunk := raw.recv(65536):  # the server closes the connection after it
                answer += chunk
        assert answer.startswith(b"HTTP/1.1 200 OK")
    assert states.saves == 2


# -- the page in a real browser ------------------------------------------------------------
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed: scripts/test installs it with apt-get "
    "when run as root (apt-get install chromium)")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         "--force-device-scale-factor=1", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-extensions", "--disable-default-apps", "--window-size=1200,1400"]


class Browser:
    """Headless Chromium showing one page, driven over CDP (Runtime.evaluate)."""

    def __init__(self, folder: Path, url: str) -> None:
        tornado_websocket = pytest.importorskip("tornado.websocket")
        profile = folder / "profile"
        self.log = (folder / "chromium.log").open("w")
        assert CHROMIUM is not None
        self.process = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0", url],
            stdout=self.log, stderr=subprocess.STDOUT)
        port = self._devtools_port(profile / "DevToolsActivePort")
        page = self._until(lambda: next((t for t in self._targets(port)
                                         if t["type"] == "page"), None), "a page target")
        self.loop = asyncio.new_event_loop()

        async def connect() -> Any:  # tornado makes its future in the running loop
            return await tornado_websocket.websocket_connect(page["webSocketDebuggerUrl"],
                                                             max_message_size=1 << 26)
        self.socket = self.loop.run_until_complete(connect())
        self.ids = itertools.count(1)
        self.events: list[dict[str, Any]] = []
        self.send("Runtime.enable")
        self.wait("location.protocol === 'http:' && document.readyState === 'complete'",
                  "the page to load")

    @staticmethod
    def _until(found: Callable[[], Any], what: str, timeout: float = 30.0) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = found()
            if value:
                return value
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}")

    def _devtools_port(self, active: Path) -> int:
        def read() -> int | None:
            lines = active.read_text().split() if active.exists() else []
            return int(lines[0]) if lines else None
        return self._until(read, "Chromium's DevTools port")

    @staticmethod
    def _targets(port: int) -> list[dict[str, Any]]:
        try:
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
            connection.request("GET", "/json/list")
            return json.loads(connection.getresponse().read())
        except OSError:
            return []

    def send(self, method: str, **params: Any) -> dict[str, Any]:
        async def call() -> dict[str, Any]:
            key = next(self.ids)
            await self.socket.write_message(json.dumps({"id": key, "method": method,
                                                        "params": params}))
            while True:
                message = json.loads(await asyncio.wait_for(self.socket.read_message(), 30))
                if message.get("id") == key:
                    assert "error" not in message, message
                    return message["result"]
                self.events.append(message)
        return self.loop.run_until_complete(call())

    def eval(self, expression: str) -> Any:
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True,
                           awaitPromise=True)
        assert "exceptionDetails" not in result, result
        return result["result"].get("value")

    def wait(self, expression: str, what: str, timeout: float = 30.0) -> Any:
        return self._until(lambda: self.eval(expression), what, timeout)

    def errors(self) -> list[str]:
        """The page's uncaught exceptions and console errors so far."""
        self.send("Runtime.evaluate", expression="0")  # collect the events queued meanwhile
        return [json.dumps(e["params"])[:300] for e in self.events
                if e.get("method") == "Runtime.exceptionThrown"
                or (e.get("method") == "Runtime.consoleAPICalled"
                    and e["params"].get("type") in ("error", "assert"))]

    def close(self) -> None:
        self.socket.close()
        self.loop.close()
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.log.close()


@pytest.fixture
def browser(served, tmp_path):
    server, states = served
    shown = Browser(tmp_path, server.url)
    yield shown, states
    shown.close()


#: The page's reading of one sensor's card: poses, regions held, its text, and how many of
#: the sphere's pixels are drawn in the held regions' colour, seen from the first view and
#: from the opposite one (turned by the arrow keys: pi about Z, the tilt reversed), so that
#: every region counts whichever side it is on.
CARD = """(() => {
  const card = document.getElementById('sensor-%s');
  if (!card) return null;
  const canvas = card.querySelector('canvas');
  const probe = document.createElement('span');
  probe.style.color = 'var(--covered)'; document.body.append(probe);
  const want = getComputedStyle(probe).color.match(/\\d+/g).map(Number); probe.remove();
  const count = () => {
    const d = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
    let n = 0;
    for (let i = 0; i < d.length; i += 4)
      if (Math.abs(d[i] - want[0]) + Math.abs(d[i + 1] - want[1]) + Math.abs(d[i + 2] - want[2])
          < 8) n++;
    return n;
  };
  const press = (key, times) => { for (let i = 0; i < times; i++)
    canvas.dispatchEvent(new KeyboardEvent('keydown', {key})); };
  let held = count();
  press('ArrowLeft', 21); press('ArrowUp', 6);  // yaw + 3.15 rad, pitch 0.45 -> -0.45
  held += count();
  press('ArrowDown', 6); press('ArrowRight', 21);
  return {poses: +card.dataset.poses, covered: +card.dataset.covered, held,
          text: card.innerText, label: canvas.getAttribute('aria-label')};
})()"""


def card_of(shown: Browser, sensor: str, test: str) -> dict[str, Any]:
    """The card once ``test`` (JavaScript, of the card's fields) holds."""
    test = re.sub(r"\b(poses|covered|held)\b", r"c.\1", test).replace("c.c.", "c.")
    return shown.wait(f"(c => c && ({test}) && c)({CARD % sensor})",
                      f"the {sensor} card to show {test}", timeout=60)


def card(shown: Browser, sensor: str, poses: int) -> dict[str, Any]:
    return shown.wait(f"(c => c && c.poses === {poses} && c)({CARD % sensor})",
                      f"the {sensor} card to show {poses} poses")


@needs_chromium
def test_the_page_shows_coverage_growing_as_poses_arrive(browser, served):
    shown, states = browser
    shown.wait("document.body.dataset.state === 'shown'", "the first state")
    seen = []
    for poses in (0, 1, 4, 9, 14):
        states.poses = poses
        accel = card(shown, "accel", poses)
        seen.append((accel["covered"], accel["held"]))
        assert f"{poses} pose" in accel["text"]
        assert f"{accel['covered']} of 26 direction regions held" in accel["label"]
        mag = card(shown, "mag", poses)
        assert mag["held"] > 0 and "samples on the sphere" in mag["text"]
    covered, pixels = zip(*seen, strict=True)
    assert covered == (0, 1, 4, 9, 14)  # the test double's poses are in distinct regions
    assert all(a < b for a, b in itertools.pairwise(pixels)), pixels
    assert "hold the device with +Z up" in shown.eval("document.getElementById('next').innerText")
    assert "bias" in accel["text"] and "0.0100 ± 0.0010" in accel["text"]
    assert "1.2 → 0.05 %" in accel["text"] and "caution" in accel["text"]
    assert shown.eval("document.getElementById('message').hidden") is True
    # Screen readers hear the events, not the seconds counting.
    assert shown.eval("document.getElementById('announce').textContent") == (
        "Steady. 14 poses. Next: hold the device with +Z up.")
    assert shown.eval("document.getElementById('hold').getAttribute('aria-live')") is None
    # The arrow keys turn the sphere.
    before = shown.eval("document.getElementById('sphere-accel').toDataURL()")
    shown.eval("document.getElementById('sphere-accel').dispatchEvent("
               "new KeyboardEvent('keydown', {key: 'ArrowLeft'}))")
    assert shown.eval("document.getElementById('sphere-accel').toDataURL()") != before
    assert shown.errors() == []
    served[0].close()  # fieldcal stopped before it finished: an alert
    shown.wait("document.getElementById('message').innerText.startsWith('fieldcal is not "
               "answering')", "the page to say fieldcal does not answer")


@needs_chromium
def test_a_message_is_shown_and_the_save_button_calls_save(browser):
    shown, states = browser
    states.poses = 5
    card(shown, "accel", 5)
    states.message = "device unplugged: the log so far is kept in LOG.csv"
    shown.wait("!document.getElementById('message').hidden && document.getElementById("
               "'message').innerText.includes('device unplugged: the log so far is kept')",
               "the message")
    assert shown.eval("document.getElementById('message').getAttribute('role')") == "alert"
    assert "not connected" in shown.eval("document.getElementById('stats').innerText")
    states.message = None
    shown.wait("document.getElementById('message').hidden", "the message to go")
    # With its level and time: news is no alert, and an old problem says how old it is.
    for extra, where, text in (
            ({"message": "reading /dev/ttyACM0", "message_level": "info"}, "finished",
             "reading /dev/ttyACM0"),
            ({"message": "2 lines set aside", "message_level": "problem", "message_s": 2.0,
              "elapsed_s": 12.0}, "message", "2 lines set aside (10 s ago)")):
        with states.lock:
            states.override = {**states.built(), **extra}
        shown.wait(f"!document.getElementById('{where}').hidden && document.getElementById("
                   f"'{where}').innerText === {json.dumps(text)}", f"the message in #{where}")
        other = "message" if where == "finished" else "finished"
        assert shown.eval(f"document.getElementById('{other}').hidden") is True
    with states.lock:
        states.override = None
    assert states.saves == 0
    shown.eval("document.getElementById('save').click()")
    saved = shown.wait("(t => t.startsWith('Saved') && t)(document.getElementById('saved')"
                       ".innerText)", "the saved files")
    assert states.saves == 1
    assert saved == "Saved — calibration: /tmp/cal <&>.json; log: /tmp/cal.csv"
    assert shown.errors() == []


@needs_chromium
def test_the_page_never_breaks_on_missing_or_odd_keys_nor_when_fieldcal_stops(browser, served):
    shown, states = browser
    server, _ = served
    odd: list[dict[str, Any]] = [
        {}, {"version": 1}, {"sensors": None}, {"sensors": {"accel": {}}},
        {"sensors": {"accel": {"directions": None, "coverage": None, "next": None,
                               "parameters": None, "current": [0, 0, 0]},
                     "gyro": {"poses": 2, "parameters": [{"name": "bias"}]},
                     "mag": {"directions": [[1, 0], "x", [0, 0, 1]], "next": {"words": "turn"},
                             "parameters": [{"name": "soft iron", "value": [[1, 0], [0, 1]],
                                             "sigma": None, "unit": ""}]}},
         "hold": "steady", "hold_s": None, "elapsed_s": "soon", "samples": 1.5},
        {"done": True, "saved": {"calibration": "/x/cal.json", "log": None}, "sensors": {}},
    ]
    for number, state in enumerate(odd):
        with states.lock:
            states.override = {**state, "marker": number}
        shown.wait(f"document.body.dataset.state === 'shown' && "
                   f"fetch('state').then(r => r.json()).then(s => s.marker === {number})",
                   f"odd state {number}")
        time.sleep(0.6)  # two polls render it
    assert "Finished: the calibration is written to /x/cal.json." in shown.eval(
        "document.getElementById('finished').innerText")
    assert shown.errors() == []
    server.close()  # fieldcal stopped after it finished: the page says so, calmly
    shown.wait("document.getElementById('finished').innerText.endsWith("
               "'fieldcal has stopped; this page can be closed.')", "the page to say it stopped")
    assert shown.eval("document.getElementById('message').hidden") is True


# -- the page of a real session --------------------------------------------------------------
@needs_chromium
def test_the_page_of_a_real_session_replaying_a_simulated_recording(tmp_path):
    pytest.importorskip("fieldcal.live.session", reason="the live session is not in this tree")
    import sys

    from fieldcal.cli import run

    log = tmp_path / "sim.csv"
    # 30 poses in 150 s: saved after 11 (about 20 s at 3 times the speed), long before its end.
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "truth.json"), "--mag",
                "--hold", "3", "--rate", "50", "--poses", "random", "--n-poses", "30"]) == 0
    cal = tmp_path / "sim.cal.json"
    live = subprocess.Popen(
        [sys.executable, "-m", "fieldcal", "live", "--replay", str(log), "--replay-speed", "3",
         "-o", str(cal), "--no-browser", "--force", "-q"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    said: list[str] = []
    try:
        assert live.stderr is not None
        for line in live.stderr:
            said.append(line)
            if line.startswith("page: "):
                break
        url = said[-1].removeprefix("page: ").strip()
        assert url.startswith("http://127.0.0.1:"), said
        threading.Thread(target=lambda: said.extend(live.stderr or ()), daemon=True).start()
        shown = Browser(tmp_path, url)
        try:
            assert f"replay of {log}" in shown.wait(
                "(t => t.includes('replay') && t)(document.getElementById('source').innerText)",
                "the source's name")
            first = card_of(shown, "accel", "poses >= 2")
            later = card_of(shown, "accel", f"poses > {first['poses']} && c.covered > "
                            f"{first['covered']}")
            assert later["held"] > first["held"]  # the sphere's held regions grow too
            mag = card_of(shown, "mag", "held > 0")
            assert "samples on the sphere" in mag["text"]
            # Saved once calibrate accepts the log so far (the full model needs 10 poses).
            card_of(shown, "accel", "poses >= 11")
            shown.eval("document.getElementById('save').click()")
            saved = shown.wait("(t => !t.startsWith('Saving') && t)(document.getElementById("
                               "'saved').innerText)", "the save's answer", timeout=120)
            assert saved.startswith(f"Saved — calibration: {cal}; log: ")
            assert shown.errors() == []
        finally:
            shown.close()
        assert live.wait(60) == 0, "".join(said)
    finally:
        if live.poll() is None:
            live.kill()
            live.wait()
    from fieldcal.calibration import Calibration

    assert Calibration.load(cal).mag is not None
