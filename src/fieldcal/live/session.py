"""A live session: a source's lines into the raw log and the engine, and the state it shows.

The main thread drains the source's queue (:mod:`fieldcal.live.sources`), appends every row it
accepts to the raw log as it arrives (flushed at least every FLUSH_S, so an unplugged device
or a killed process loses at most that much), feeds the rows to the engine
(:mod:`fieldcal.live.engine`) and refreshes the fit. What the page and the terminal show is
:meth:`Session.state`, a dict (docs/live.md) that the page's server reads from its own thread.

A session ends when the verdict is good (``until_good``), after ``until_s``, when the page asks
to save, at Ctrl-C, or when the source ends or its device is lost; the command then writes
the calibration by calibrate's offline path on the saved log.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from fieldcal import interrupts
from fieldcal.cli_options import CLI_OPTIONS
from fieldcal.errors import InputError, render
from fieldcal.interrupts import Interrupted
from fieldcal.io.csv import PREAMBLE_LINES
from fieldcal.live.engine import Engine
from fieldcal.live.parse import LineParser
from fieldcal.live.sources import Event, Lines, LiveSource, Unreadable

#: Most seconds between flushes of the raw log.
FLUSH_S = 0.5
#: Seconds without data after which the stream is said to stall.
STALL_S = 3.0
#: Fewest seconds between refreshes of the fit; a refresh that costs more waits REFRESH_COST
#: times its cost, so the fit takes at most a tenth of a core however long the session.
REFRESH_S, REFRESH_COST = 0.5, 9.0
#: Seconds between the loop's takes of what arrived.
STEP_S = 0.02
#: Bytes that are no text, out of every byte read, beyond which the speed is wrong.
UNREADABLE_SHARE = 0.2


class Session:
    """One live session's loop and state.

    Parameters
    ----------
    source : LiveSource
        Started by :meth:`run`.
    parser : LineParser
        Reads the source's lines.
    make_engine : callable
        Makes the engine once the triads of the stream are known (triads -> Engine).
    log : TextIO
        The raw log, open for writing; ``log_path`` its name, for messages.
    log_path : Path
    until_good : bool
        Stop when every verdict the session fits is good.
    until_s : float or None
        Stop after this many seconds.
    say : callable
        Prints one line for the user (stderr): the session's messages.
    """

    def __init__(self, source: LiveSource, parser: LineParser, make_engine: Callable[
                 [tuple[str, ...]], Engine], log: TextIO, log_path: Path, *,
                 until_good: bool = False, until_s: float | None = None,
                 say: Callable[[str], None] = print) -> None:
        self.source, self.parser, self.make_engine = source, parser, make_engine
        self.log, self.log_path = log, log_path
        self.until_good, self.until_s, self.say = until_good, until_s, say
        self.engine: Engine | None = None
        # A stream without time is stamped from when its source was opened.
        self.started = source.started_at if source.started else time.monotonic()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._saved = threading.Event()
        self.rows = 0  #: rows read into the log
        self.reason = ""  #: why the session stopped: good, time, save, interrupt, ended
        self._state: dict[str, Any] = {
            "version": 1, "source": source.name, "elapsed_s": 0.0, "samples": 0,
            "rate_hz": None, "hold": "waiting", "hold_s": 0.0, "message": None,
            "connected": False, "sensors": {}, "done": False, "saved": None,
            "log": str(log_path), "unread_lines": 0, "unreadable_bytes": 0}
        self._last_data = self.started
        self._last_flush = self._last_refresh = self.started
        self._read_bytes = 0
        self._stalled = False
        self._said: dict[str, float] = {}
        self._failed: Exception | None = None  #: what stopped the refreshing thread
        self._last_step = 0.0

    # -- what the page's server calls, from its thread -----------------------------------------
    def state(self) -> dict[str, Any]:
        """Return the current state (JSON-able; docs/live.md), a copy the caller may keep.

        Each sensor's entry is replaced whole, never changed, once in the state: a copy of
        the two dicts that hold them is the state at one instant.
        """
        with self._lock:
            return {**self._state, "sensors": dict(self._state["sensors"])}

    def save(self) -> dict[str, Any]:
        """Stop the session and wait until the command has written the files (the page's save).

        Returns
        -------
        dict
            ``saved`` (the paths, or None) and ``message`` (what happened, in words).
        """
        self._stop.set()
        self.reason = self.reason or "save"
        self._saved.wait(timeout=600.0)
        with self._lock:
            return {"saved": self._state["saved"], "message": self._state["message"]}

    def finished(self, saved: dict[str, str] | None, message: str | None) -> None:
        """Record what the command wrote (or why it did not), for the page and :meth:`save`."""
        with self._lock:
            self._state.update(done=True, saved=saved, connected=False)
            if message is not None:
                self._state["message"] = message
        self._saved.set()

    # -- the loop --------------------------------------------------------------------------------
    def run(self) -> str:
        """Read until a stop condition; return why it stopped (also :attr:`reason`).

        Ctrl-C (SIGINT) or SIGTERM stops the session as the page's save does: the signal is
        taken as the user's "stop here", so the files are still written.

        Raises
        ------
        InputError
            The stream's rows cannot be read at all (their time too slow for detection).
        """
        if not self.source.started:
            self.source.start()
            self.started = self.source.started_at
        refresher = threading.Thread(target=self._refreshing, name="fieldcal live fit",
                                     daemon=True)
        refresher.start()
        try:
            self._read(refresher)
        except InputError as err:
            raise InputError(f"{str(err.args[0]).rstrip('.')} (the log so far is kept in "
                             f"{self.log_path}).") from err
        with self._lock:
            self._state["connected"] = False
        return self.reason

    def _read(self, refresher: threading.Thread) -> None:
        """Loop until a stop, then take what the source read before it closed."""
        try:
            while not self._stop.is_set():
                self._step()
                if self._failed is not None:
                    raise self._failed
        except Interrupted:
            # The user's stop: the outputs are still to be written (io.files refuses to put
            # any in place once a signal came, so the one taken here is forgotten).
            interrupts.received.clear()
            self.reason = self.reason or "interrupt"
        finally:
            self._stop.set()
            refresher.join()
            self.source.close()
            self.log.flush()
        self._drain()
        self.log.flush()

    def _step(self) -> None:
        # What came within a period is taken at once: a 1 kHz stream arrives in a read every
        # millisecond or two, and a parse, a log write and a state update per read were most of
        # the session's cost.
        wait = self._last_step + STEP_S - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self._last_step = time.monotonic()
        try:
            item = self.source.items.get(timeout=0.05)
        except queue.Empty:
            item = None
        items = [] if item is None else [item]
        while len(items) < 10_000:
            try:
                items.append(self.source.items.get_nowait())
            except queue.Empty:
                break
        self._take(_joined(items, stamped=self.parser.stamped or not self.parser.ready))
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_S:
            self.log.flush()
            self._last_flush = now
        self._watch_stall(now)
        self._check_stop(now)

    def _refreshing(self) -> None:
        """Refresh the fit in its own thread, so that rows are logged and counted meanwhile."""
        try:
            while not self._stop.wait(REFRESH_S / 5):
                engine = self.engine
                if engine is not None and time.monotonic() - self._last_refresh >= max(
                        REFRESH_S, REFRESH_COST * engine.cost_s):
                    self._refresh()
                    self._last_refresh = time.monotonic()
        except Exception as err:  # noqa: BLE001 - raised again in the loop's thread
            self._failed = err

    def _drain(self) -> None:
        """Take what the source's thread put on the queue before it stopped."""
        items = []
        while True:
            try:
                items.append(self.source.items.get_nowait())
            except queue.Empty:
                break
        self._take(items)
        if self.engine is not None:
            self._refresh()

    def _take(self, items: list[Any]) -> None:
        # A signal waits until each batch is in the log and the engine alike: a header taken
        # by the parser but never written would leave a log calibrate cannot read.
        with interrupts.Held():
            for item in items:
                if isinstance(item, Lines):
                    self._lines(item)
                elif isinstance(item, Unreadable):
                    self._unreadable(item)
                elif isinstance(item, Event):
                    self._event(item)
        with self._lock:
            self._state["elapsed_s"] = time.monotonic() - self.started
        if self.engine is not None and self.engine.samples != self._state["samples"]:
            current = self.engine.currents()
            with self._lock:
                self._state["samples"] = self.engine.samples
                self._state["rate_hz"] = self.engine.rate_hz
                self._state["sensors"] = {
                    name: {**entry, "current": current[name]} if name in current else entry
                    for name, entry in self._state["sensors"].items()}

    def _lines(self, item: Lines) -> None:
        self._last_data = item.t
        self._read_bytes += sum(len(line) + 1 for line in item.lines)
        if self._stalled:
            self._stalled = False
            # Good news: said on the terminal, and the page's warning taken down.
            self._message(f"{self.source.name} is sending again", key="resume", problem=False)
        parsed = self.parser.feed(item.lines, item.t - self.started)
        if parsed.log_lines:
            self.log.write("\n".join(parsed.log_lines) + "\n")
        if (not self.parser.ready and self.parser.refusal
                and self.parser.lines_looked_at >= PREAMBLE_LINES):
            self._message(f"the first lines of {self.source.name} are no layout fieldcal "
                          f"reads: {self.parser.refusal}", key="layout")
        if parsed.problems:
            with self._lock:
                self._state["unread_lines"] += parsed.unread
                total = self._state["unread_lines"]
            self._message(f"{parsed.problems[0]} ({total} line{'s' * (total != 1)} set aside "
                          f"so far; the log keeps the rows read)", key="lines")
        if self.parser.ready and self.engine is None:
            self.engine = self.make_engine(self.parser.triads)
        self.rows += len(parsed.t)
        if self.engine is not None and len(parsed.t):
            self.engine.feed(parsed.t, parsed.triads)

    def _unreadable(self, item: Unreadable) -> None:
        self._last_data = item.t
        self._read_bytes += item.count
        with self._lock:
            self._state["unreadable_bytes"] += item.count
            bad = self._state["unreadable_bytes"]
        share = bad / max(self._read_bytes, 1)
        why = (f": a wrong speed? give the device's with --baud (now "
               f"{getattr(self.source, 'baud', '')})" if hasattr(self.source, "baud")
               and share > UNREADABLE_SHARE else "")
        self._message(f"{bad} bytes from {self.source.name} are no text lines "
                      f"({100 * share:.0f} % of those read){why}", key="bytes")

    def _event(self, item: Event) -> None:
        if item.kind == "connected":
            with self._lock:
                self._state["connected"] = True
            return
        kept = f"the log so far is kept in {self.log_path}"
        if item.kind == "disconnected":
            self._message(f"device unplugged ({item.message}): {kept}", key="event")
        else:
            self._message(f"{item.message}: {kept}", key="event")
        with self._lock:
            self._state["connected"] = False
        self.reason = self.reason or "ended"
        self._stop.set()

    def _watch_stall(self, now: float) -> None:
        if (not self._stalled and self._state["connected"]
                and now - self._last_data > STALL_S):
            self._stalled = True
            self._message(f"no data from {self.source.name} for {now - self._last_data:.0f} s: "
                          "is the device still sending?", key="stall")

    def _refresh(self) -> None:
        assert self.engine is not None
        hold, sensors = self.engine.refresh()
        with self._lock:
            self._state.update(hold, sensors=sensors)

    def _check_stop(self, now: float) -> None:
        if self.until_s is not None and now - self.started >= self.until_s:
            self.reason = self.reason or "time"
            self._stop.set()
        if self.until_good and self.good():
            self.reason = self.reason or "good"
            self._stop.set()

    def good(self) -> bool:
        """Whether every sensor fitted live has a verdict, and each is good."""
        with self._lock:
            judged = [entry["verdict"] for name, entry in self._state["sensors"].items()
                      if name != "gyro"]
        return bool(judged) and all(v is not None and v["level"] == "good" for v in judged)

    def _message(self, text: str, *, key: str, problem: bool = True) -> None:
        """Say ``text`` on the terminal at most every 5 s per kind; a problem on the page too.

        The page shows the latest problem (``message``) until the next, or until the good news
        (``problem`` False) that ends it.
        """
        text = render(text, CLI_OPTIONS)
        with self._lock:
            self._state["message"] = text if problem else None
        now = time.monotonic()
        if now - self._said.get(key, -10.0) >= 5.0:
            self._said[key] = now
            self.say(f"note: {text}")


def check_until(text: str | None) -> tuple[bool, float | None]:
    """Read ``--until``: 'good', or seconds.

    Returns
    -------
    until_good : bool
    until_s : float or None

    Raises
    ------
    InputError
        Neither 'good' nor a positive number of seconds.
    """
    if text is None:
        return False, None
    if text.strip().lower() == "good":
        return True, None
    try:
        seconds = float(text)
    except ValueError:
        seconds = float("nan")
    if not seconds > 0 or seconds == float("inf"):
        raise InputError(f"--until takes 'good' or a number of seconds above 0, got {text!r}.")
    return False, seconds


def _joined(items: list[Any], *, stamped: bool) -> list[Any]:
    """Join consecutive :class:`Lines` into one, unless each line's arrival time is its stamp."""
    if stamped:
        return items
    out: list[Any] = []
    for item in items:
        if isinstance(item, Lines) and out and isinstance(out[-1], Lines):
            out[-1] = Lines(item.t, out[-1].lines + item.lines)
        else:
            out.append(item)
    return out
