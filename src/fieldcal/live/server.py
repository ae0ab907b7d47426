"""The live page's local web server: the page, the session's state as JSON, and save.

Stdlib only (``http.server``), bound to 127.0.0.1 and never to another interface: the page
shows a device's data and its save button writes files, so nothing off this computer may
reach it. Two further guards keep other web pages open in the same browser out: a request
whose ``Host`` is not this server's own address is refused (a DNS-rebinding page names its
own host), and ``POST /save`` needs the page's ``X-Fieldcal`` header, which a cross-origin
page cannot send without a preflight this server never answers.

The state is computed by the session; the server only serialises it, in the request's
thread, so a poll costs one call of ``state`` and one ``json.dumps``.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import secrets
import socket
import threading
import time
from collections.abc import Callable, Iterator
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from fieldcal.errors import FieldcalError, InputError, detail

#: The only interface served on.
HOST = "127.0.0.1"
#: Most seconds :meth:`LiveServer.close` waits for the answers of requests in flight.
FINISH_S = 5.0
#: The header of an answer of /state or /save that says what making it cost, in ms (the
#: ``state``/``save`` call and the JSON): the page polls at most every 20 times that.
COST_HEADER = "X-Fieldcal-Cost-Ms"
#: Lists this long or longer are serialised once per object (:class:`StateJson`).
LONG_LIST = 64
#: Most bytes of a request's body read (the page sends none).
MAX_BODY = 1 << 16
#: The header (and its value) the page sends with ``POST /save``.
SAVE_HEADER = ("X-Fieldcal", "save")
#: The page refuses to run scripts or load anything but itself and its own server.
_CSP = ("default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
        "connect-src 'self'; base-uri 'none'; form-action 'none'")


def _finite(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None (JSON has no such numbers)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(item) for item in value]
    return value


def _dumps(value: Any) -> str:
    try:  # the common case costs one pass; only a non-finite number costs a second
        return json.dumps(value, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(_finite(value), separators=(",", ":"), allow_nan=False)


def as_json(value: Any) -> bytes:
    """Serialise a state or save dict as compact JSON that a browser's ``JSON.parse`` reads.

    Parameters
    ----------
    value : dict
        JSON-able values; floats may be NaN or infinite (written as null).

    Returns
    -------
    bytes
        UTF-8 JSON.
    """
    return _dumps(value).encode("utf-8")


class StateJson:
    """:func:`as_json` for a state polled again and again: long lists serialised once.

    Most of a state's bytes are its directions (up to 2000 magnetometer samples), which the
    session replaces at each refresh of the fit (every 0.5 s or more) and never changes in
    place once it gave them out (its ``state()`` is a shallow copy). So a list of at least
    :data:`LONG_LIST` items that is the very object of the last poll has the JSON it had; only
    the rest of the state is serialised again. The lists of the last poll are kept, no more.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._known: dict[int, tuple[Any, str]] = {}  # id -> (the list, kept alive; its JSON)
        # A marker no state's text holds: json.dumps writes NUL as \u0000.
        self._mark = f"\x00fieldcal-{secrets.token_hex(8)}:"
        self._slot = re.compile(re.escape(json.dumps(self._mark)[:-1]) + r'(\d+)"')

    def __call__(self, value: Any) -> bytes:
        """Serialise ``value`` as :func:`as_json` does.

        Parameters
        ----------
        value : dict
            The state.

        Returns
        -------
        bytes
            UTF-8 JSON, equal to ``as_json(value)``.
        """
        texts: list[str] = []
        with self._lock:
            found: dict[int, tuple[Any, str]] = {}
            skeleton = self._swap(value, found, texts)
            self._known = found
        text = _dumps(skeleton)
        if texts:
            text = self._slot.sub(lambda m: texts[int(m.group(1))], text)
        return text.encode("utf-8")

    def _swap(self, value: Any, found: dict[int, tuple[Any, str]], texts: list[str]) -> Any:
        """``value`` with each long list replaced by a marker of its JSON's place in texts."""
        if isinstance(value, dict):
            return {key: self._swap(item, found, texts) for key, item in value.items()}
        if not isinstance(value, list | tuple):
            return value
        if len(value) < LONG_LIST:
            return [self._swap(item, found, texts) for item in value]
        known = self._known.get(id(value)) or found.get(id(value))
        text = known[1] if known is not None and known[0] is value else _dumps(value)
        found[id(value)] = (value, text)
        texts.append(text)
        return f"{self._mark}{len(texts) - 1}"


class _Handler(BaseHTTPRequestHandler):
    """One request: the page, the state, or save; anything else is 404."""

    server: _Server
    protocol_version = "HTTP/1.1"  # keep-alive: the page's polls reuse one connection
    # The headers and the body go out in two writes: with Nagle's algorithm the second waits
    # for the browser's delayed ACK of the first (40 ms on Linux) on every poll.
    disable_nagle_algorithm = True

    def setup(self) -> None:
        """Note the connection, for :meth:`LiveServer.close` to end it."""
        super().setup()
        with self.server.cond:
            self.server.connections.add(self.connection)

    def finish(self) -> None:
        """Forget the connection."""
        with self.server.cond:
            self.server.connections.discard(self.connection)
        super().finish()

    @contextlib.contextmanager
    def _in_flight(self) -> Iterator[None]:
        """Count the request as in flight until it is answered (:meth:`LiveServer.close`)."""
        with self.server.cond:
            self.server.busy += 1
        try:
            yield
        finally:
            with self.server.cond:
                self.server.busy -= 1
                self.server.cond.notify_all()

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base's name
        """Log nothing: the terminal shows the session's line, not every poll."""

    def _send(self, status: HTTPStatus, body: bytes, kind: str, cost_s: float | None = None,
              ) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        if cost_s is not None:  # the page polls less often when answering costs more
            self.send_header(COST_HEADER, f"{1e3 * cost_s:.3f}")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", _CSP)
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: HTTPStatus, value: Any) -> None:
        self._send(status, as_json(value), "application/json")

    def _answer(self, status: HTTPStatus, words: str) -> None:
        self._json(status, {"error": words})

    def _ours(self) -> bool:
        """Whether the request names this server's own address (see the module's docstring)."""
        port = self.server.server_address[1]
        if self.headers.get("Host", "") in (f"{HOST}:{port}", f"localhost:{port}"):
            return True
        self._answer(HTTPStatus.FORBIDDEN, "only this computer's own page may ask")
        return False

    def _call(self, source: Callable[[], dict[str, Any]],
              serialise: Callable[[Any], bytes] = as_json) -> None:
        """Answer with ``source()``; a failure is one line of JSON, never a traceback."""
        started = time.perf_counter()
        try:
            body = serialise(source())
        except FieldcalError as err:
            self._answer(HTTPStatus.INTERNAL_SERVER_ERROR, str(err))
        except Exception as err:  # noqa: BLE001 - the page shows it; the session goes on
            self._answer(HTTPStatus.INTERNAL_SERVER_ERROR,
                         f"internal error (a bug in fieldcal): {detail(err)}")
        else:
            self._send(HTTPStatus.OK, body, "application/json", time.perf_counter() - started)

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        """Serve the page at / and the state at /state."""
        with self._in_flight():
            self._get()

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        """Save at /save, when the page itself asks."""
        with self._in_flight():
            self._post()

    def _get(self) -> None:
        if not self._ours():
            return
        path = self.path.split("?", 1)[0]
        if path == "/":
            self._send(HTTPStatus.OK, self.server.page, "text/html; charset=utf-8")
        elif path == "/state":
            with self.server.cond:  # counted as it comes: close() waits for its answer
                self.server.polls += 1
                self.server.cond.notify_all()
            self._call(self.server.state, self.server.state_json)
        else:
            self._answer(HTTPStatus.NOT_FOUND, f"no such page: {self.path}")

    def _post(self) -> None:
        if not self._ours():
            return
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            length = -1
        if 0 <= length <= MAX_BODY:
            self.rfile.read(length)  # the body is not used; read past it to keep alive
        else:
            self.close_connection = True  # its end is unknown: no next request on it
        if self.path != "/save":
            self._answer(HTTPStatus.NOT_FOUND, f"no such page: {self.path}")
        elif self.headers.get(SAVE_HEADER[0]) != SAVE_HEADER[1]:
            self._answer(HTTPStatus.FORBIDDEN, "save is asked for by the live page's button")
        else:
            self._call(self.server.save)


class _Server(ThreadingHTTPServer):
    """The HTTP server, holding the page's bytes and the session's two callables."""

    daemon_threads = True
    page: bytes
    cond: threading.Condition  #: guards the three below
    connections: set[socket.socket]
    busy: int  #: requests in flight
    polls: int  #: GET /state asked for
    state_json: StateJson
    state: Callable[[], dict[str, Any]]
    save: Callable[[], dict[str, Any]]

    def handle_error(self, request: Any, client_address: Any) -> None:
        """Stay quiet when a browser drops its connection (closing the tab, reloading)."""
        import sys

        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


class LiveServer:
    """The live page served on 127.0.0.1 in a daemon thread.

    Parameters
    ----------
    state : callable
        Returns the session's state dict (docs/live.md lists its keys); called for every
        ``GET /state``, from the server's threads. A list once returned in a state must not
        be changed in place afterwards (a refresh puts a new one): long lists are serialised
        once per object (:class:`StateJson`).
    save : callable
        Writes the calibration and log and returns where (a JSON-able dict); called for
        ``POST /save``.
    port : int or None, optional
        The TCP port; None picks a free one.

    Examples
    --------
    >>> server = LiveServer(lambda: {"version": 1}, lambda: {})
    >>> server.start()
    >>> server.url.startswith("http://127.0.0.1:")
    True
    >>> server.close()
    """

    def __init__(self, state: Callable[[], dict[str, Any]], save: Callable[[], dict[str, Any]],
                 port: int | None = None) -> None:
        self._state, self._save, self._port = state, save, port
        self._server: _Server | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Bind 127.0.0.1 and serve in a daemon thread.

        Raises
        ------
        InputError
            When the port cannot be bound (in use, or a privileged port).
        """
        try:
            server = _Server((HOST, self._port or 0), _Handler)
        except OSError as err:
            raise InputError(f"cannot serve the live page on {HOST}:{self._port}: "
                             f"{detail(err)}; choose another port, or none for a free one."
                             ) from err
        server.page = resources.files(__package__).joinpath("page.html").read_bytes()
        server.state, server.save = self._state, self._save
        server.cond, server.connections = threading.Condition(), set()
        server.busy = server.polls = 0
        server.state_json = StateJson()
        self._server = server
        self._thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="fieldcal-live-page", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The page's address, ``http://127.0.0.1:PORT/`` (once started)."""
        if self._server is None:
            raise RuntimeError("LiveServer.url before start()")
        return f"http://{HOST}:{self._server.server_address[1]}/"

    def close(self, wait_s: float = 0.0) -> None:
        """Stop serving and free the port (a second call does nothing).

        Parameters
        ----------
        wait_s : float, optional
            When a page has polled the state, keep answering until it has fetched the state
            once more (so it shows how the session ended), for at most this many seconds.
            Requests in flight (a save waiting for the files) are answered first, for at most
            :data:`FINISH_S`.
        """
        server = self._server
        if server is None:
            return
        with server.cond:
            seen = server.polls
            if wait_s > 0 and seen:
                server.cond.wait_for(lambda: server.polls > seen, timeout=wait_s)
        server.shutdown()
        server.server_close()
        # A browser keeps its polling connection open (keep-alive): end it, so no request is
        # answered from a session that has finished; but not before the answers in flight.
        with server.cond:
            server.cond.wait_for(lambda: server.busy == 0, timeout=FINISH_S)
            for connection in server.connections:
                try:
                    connection.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass  # already closed by the browser
        if self._thread is not None:
            self._thread.join()
        self._server = self._thread = None
