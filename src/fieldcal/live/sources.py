"""Where a live session's lines come from: a serial port, TCP, UDP, stdin, or a replayed log.

Each source is read in a daemon thread that puts what it reads on a queue, stamped with the
time it arrived (``time.monotonic``): whole text lines, unreadable bytes (a wrong baud rate
garbles every byte), and events (connected, disconnected, ended). The session drains the
queue in the main thread, where Ctrl-C arrives, so a blocking read never delays a signal.
"""

from __future__ import annotations

import abc
import math
import os
import queue
import re
import socket
import stat
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from fieldcal.errors import InputError, option
from fieldcal.io.csv import MAX_LINE_CHARS

#: Seconds a blocking read waits before it looks whether the session was closed.
POLL_S = 0.1
#: Most bytes one read asks for.
READ_BYTES = 1 << 16
#: Default serial speed: what the MotionCal sketches of Adafruit's and PJRC's libraries use.
DEFAULT_BAUD = 115_200


@dataclass(frozen=True)
class Lines:
    """Whole text lines (line breaks removed) that arrived at ``t`` (monotonic s)."""

    t: float
    lines: list[str]


@dataclass(frozen=True)
class Unreadable:
    """``count`` bytes that are no UTF-8 text lines (a wrong baud rate, binary data)."""

    t: float
    count: int


@dataclass(frozen=True)
class Event:
    """The source connected, lost its device, or ended; ``message`` says so in words."""

    t: float
    kind: str  #: 'connected', 'disconnected' or 'ended' (no more data will come)
    message: str


Item = Lines | Unreadable | Event


class LineSplitter:
    """Cut bytes into text lines, setting aside what is not text.

    A line is text when it decodes as UTF-8 and holds no control characters but tabs; a run
    of MAX_LINE_CHARS bytes without a line break is binary data, not a line.
    """

    def __init__(self) -> None:
        self._rest = b""

    def feed(self, data: bytes, t: float) -> list[Item]:
        """Split ``data`` (arrived at ``t``) into :class:`Lines` and :class:`Unreadable`."""
        parts = (self._rest + data).split(b"\n")
        self._rest = parts.pop()
        bad = 0
        if len(self._rest) > MAX_LINE_CHARS:
            bad, self._rest = len(self._rest), b""
        lines = []
        for raw in parts:
            text = _text(raw)
            if text is None:
                bad += len(raw) + 1
            else:
                lines.append(text)
        items: list[Item] = [Lines(t, lines)] if lines else []
        return [*items, Unreadable(t, bad)] if bad else items

    def flush(self, t: float) -> list[Item]:
        """Hand out the last line, which had no line break (the source ended)."""
        rest, self._rest = self._rest, b""
        return self.feed(rest + b"\n", t) if rest else []


#: A control character other than a tab (a carriage return only at a line's end).
_CONTROL = re.compile(rb"[\x00-\x08\x0a-\x1f\x7f]|\r(?!$)")


def _text(raw: bytes) -> str | None:
    """Decode one line; None when it is not text."""
    if _CONTROL.search(raw):
        return None
    try:
        return raw.decode("utf-8").rstrip("\r")
    except UnicodeDecodeError:
        return None


class LiveSource(abc.ABC):
    """A stream of lines read in a daemon thread onto :attr:`items`.

    Parameters
    ----------
    name : str
        What the source is, for messages and the page (``serial /dev/ttyACM0``).
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self.items: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at = math.nan  #: when it was opened (time.monotonic), the log's t = 0

    def start(self) -> None:
        """Open the source (errors raised here) and start reading it in a daemon thread."""
        self._open()
        self.started_at = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"fieldcal live {self.name}",
                                        daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop reading (the thread ends within POLL_S) and release the device."""
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2 * POLL_S + 1.0)
        self._release()

    @property
    def started(self) -> bool:
        """Whether :meth:`start` opened the source."""
        return self._thread is not None

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed.is_set()

    def _run(self) -> None:
        splitter = LineSplitter()
        self.items.put(Event(time.monotonic(), "connected", f"reading {self.name}"))
        try:
            for data in self._chunks():
                for item in splitter.feed(data, time.monotonic()):
                    self.items.put(item)
        except OSError as err:
            for item in splitter.flush(time.monotonic()):
                self.items.put(item)
            self.items.put(Event(time.monotonic(), "disconnected",
                                 f"{self.name} was disconnected ({err.strerror or err})"))
            return
        for item in splitter.flush(time.monotonic()):
            self.items.put(item)
        if not self.closed:
            self.items.put(Event(time.monotonic(), "ended", self._ended()))

    def _open(self) -> None:  # noqa: B027 - standard input and a replay need no opening
        """Open the device or connection."""

    def _release(self) -> None:  # noqa: B027 - nor closing: the process owns stdin
        """Close the device or connection."""

    @abc.abstractmethod
    def _chunks(self) -> Iterator[bytes]:
        """Yield the bytes read until the source ends (OSError when its device is lost)."""

    def _ended(self) -> str:
        return f"{self.name} ended"


class SerialSource(LiveSource):
    """A serial port (a USB board's /dev/ttyACM0, COM3), read with pyserial at ``baud``."""

    def __init__(self, port: str, baud: int) -> None:
        super().__init__(f"serial {port}")
        self.port, self.baud = port, baud
        self._serial = None

    def _open(self) -> None:
        try:
            import serial  # noqa: PLC0415 - the live extra, only for a serial source
        except ImportError as err:
            raise InputError(f"{self.port} is a serial port, and reading one needs pyserial: "
                             "pip install 'fieldcal[live]'.") from err
        try:
            self._serial = serial.Serial(self.port, self.baud, timeout=POLL_S)
        except (serial.SerialException, OSError, ValueError) as err:
            raise InputError(f"cannot open the serial port {self.port} at {self.baud} baud "
                             f"({err}): check the device is plugged in and no other program "
                             "(a serial monitor) holds it.") from err

    def _chunks(self) -> Iterator[bytes]:
        import serial  # noqa: PLC0415

        port = self._serial
        assert port is not None
        while not self.closed:
            try:
                data = port.read(max(1, min(port.in_waiting, READ_BYTES)))
            except (serial.SerialException, TypeError) as err:
                # pyserial says "returned no data (device disconnected ...)", or fails on a
                # file descriptor it closed itself: the device is gone either way.
                raise OSError(f"{err}") from err
            if data:
                yield data

    def _release(self) -> None:
        if self._serial is not None:
            self._serial.close()


class TcpSource(LiveSource):
    """A TCP connection to HOST:PORT (a board's Wi-Fi bridge, ser2net, a replaying script)."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(f"tcp://{host}:{port}")
        self.address = (host, port)
        self._socket: socket.socket | None = None

    def _open(self) -> None:
        try:
            self._socket = socket.create_connection(self.address, timeout=5.0)
        except OSError as err:
            raise InputError(f"cannot connect to {self.name} ({err.strerror or err}): check the "
                             "address and that the device is serving.") from err
        self._socket.settimeout(POLL_S)

    def _chunks(self) -> Iterator[bytes]:
        assert self._socket is not None
        while not self.closed:
            try:
                data = self._socket.recv(READ_BYTES)
            except TimeoutError:
                continue
            if not data:
                return
            yield data

    def _ended(self) -> str:
        return f"{self.name} closed the connection"

    def _release(self) -> None:
        if self._socket is not None:
            self._socket.close()


class UdpSource(LiveSource):
    """Datagrams of lines sent to a UDP port of this computer (``udp://:PORT``)."""

    def __init__(self, host: str, port: int) -> None:
        super().__init__(f"udp://{host}:{port}")
        self.address = (host, port)
        self._socket: socket.socket | None = None

    def _open(self) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._socket.bind(self.address)
        except OSError as err:
            self._socket.close()
            raise InputError(f"cannot listen on {self.name} ({err.strerror or err}): choose "
                             "another port.") from err
        self._socket.settimeout(POLL_S)

    def _chunks(self) -> Iterator[bytes]:
        assert self._socket is not None
        while not self.closed:
            try:
                data = self._socket.recv(READ_BYTES)
            except TimeoutError:
                continue
            # A datagram is whole lines; one without a final line break still ends its line.
            yield data if data.endswith(b"\n") else data + b"\n"

    def _release(self) -> None:
        if self._socket is not None:
            self._socket.close()


class StreamSource(LiveSource):
    """A byte stream already open: standard input (``-``)."""

    def __init__(self, name: str, stream: BinaryIO) -> None:
        super().__init__(name)
        self._stream = stream

    def _chunks(self) -> Iterator[bytes]:
        read = getattr(self._stream, "read1", self._stream.read)
        while not self.closed and (data := read(READ_BYTES)):
            yield data


class ReplaySource(LiveSource):
    """A log file's lines, each data line sent when its time comes (``--replay``).

    The time of a line is its ``t`` (the CSV reader's column mapping), or its index over the
    rate of a log without time; ``speed`` times faster than recorded.
    """

    def __init__(self, path: Path, *, columns: dict[str, str] | None, rate_hz: float | None,
                 speed: float) -> None:
        super().__init__(f"replay of {path}")
        self.path, self.columns, self.rate_hz, self.speed = path, columns, rate_hz, speed
        self._clock: Callable[[list[str], int], float | None] | None = None
        self._skip = 0

    def _open(self) -> None:
        from fieldcal.io import csv  # noqa: PLC0415 - numpy only once a session starts

        log = csv.open_log(self.path, columns=self.columns, rate_hz=self.rate_hz)
        if "t" not in log.indices and log.rate_hz is None:
            raise InputError(f"{self.path} has no time column: give its sample rate with "
                             f"{option('rate')} to replay it.")
        self._skip = log.skip
        column, rate, ticks = log.indices.get("t"), log.rate_hz, log.named.ticks_per_s

        def clock(fields: list[str], index: int) -> float | None:
            if column is None:
                return index / (rate or 1.0)
            try:
                return float(fields[column]) / ticks
            except (IndexError, ValueError):
                return None  # a line that is no row goes out with the one before

        self._clock = clock
        self._delimiter = log.delimiter

    def _chunks(self) -> Iterator[bytes]:
        assert self._clock is not None
        start, first, index = time.monotonic(), None, 0
        with open(self.path, "rb") as stream:
            for number, raw in enumerate(stream):
                if number >= self._skip and raw.strip():
                    text = raw.decode("utf-8", "replace")
                    fields = (text.split() if self._delimiter == " "
                              else text.split(self._delimiter))
                    at = self._clock(fields, index)
                    index += 1
                    if at is not None:
                        first = at if first is None else first
                        delay = start + (at - first) / self.speed - time.monotonic()
                        if delay > 0 and self._closed.wait(delay):
                            return
                yield raw if raw.endswith(b"\n") else raw + b"\n"

    def _ended(self) -> str:
        return f"the replay of {self.path} ended"


def open_source(text: str, *, baud: int = DEFAULT_BAUD, replay: bool = False,
                speed: float = 1.0, columns: dict[str, str] | None = None,
                rate_hz: float | None = None) -> LiveSource:
    """Make the source SOURCE names (not yet started).

    Parameters
    ----------
    text : str
        ``tcp://HOST:PORT``, ``udp://[HOST]:PORT``, ``-`` (standard input), a serial port
        (a character device, or ``COMn``), or with ``replay`` a log file.
    baud : int
        A serial port's speed.
    replay : bool
        The source is a log file, to be sent at its recorded rate.
    speed : float
        How many times faster than recorded a replay goes.
    columns, rate_hz
        A replayed file's column mapping and rate (as for ``fieldcal calibrate``).

    Returns
    -------
    LiveSource

    Raises
    ------
    InputError
        SOURCE is none of these, or names a file without ``replay``.
    """
    for scheme, kind in (("tcp://", TcpSource), ("udp://", UdpSource)):
        if text.startswith(scheme):
            host, port = _address(text, scheme, listen=kind is UdpSource)
            return kind(host, port)
    if text == "-":
        return StreamSource("standard input", sys.stdin.buffer)
    path = Path(text)
    if replay:
        from fieldcal.io.files import missing  # noqa: PLC0415

        if not path.is_file():
            raise missing(path) if not path.exists() else InputError(
                f"{path} is no log file to replay.")
        return ReplaySource(path, columns=columns, rate_hz=rate_hz, speed=speed)
    if _is_port(text):
        return SerialSource(text, baud)
    if path.is_file():
        raise InputError(f"{path} is a log file: replay it live with --replay, or calibrate "
                         f"it with fieldcal calibrate {path}.")
    raise InputError(f"{text} is no source fieldcal live reads: give a serial port "
                     "(/dev/ttyACM0, COM3), tcp://HOST:PORT, udp://:PORT, - for standard input, "
                     "or a log file with --replay.")


def _is_port(text: str) -> bool:
    """Tell a character device (a serial port, a pty) or a Windows port name."""
    if text.upper().startswith("COM") and text[3:].isdigit():
        return True
    try:
        return stat.S_ISCHR(os.stat(text).st_mode)
    except OSError:
        return text.startswith("/dev/")  # unplugged: said when it is opened


def _address(text: str, scheme: str, *, listen: bool) -> tuple[str, int]:
    """HOST and PORT of ``tcp://HOST:PORT`` or ``udp://[HOST]:PORT``."""
    host, sep, port = text[len(scheme):].rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or (not host and not listen):
        shape = "udp://:PORT" if listen else "tcp://HOST:PORT"
        raise InputError(f"{text} is no address: give {shape} (a port from 1 to 65535).")
    return host.strip("[]") or ("0.0.0.0" if listen else host), int(port)
