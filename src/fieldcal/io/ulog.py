"""PX4 ULog flight logs (``.ulg``), read with pyulog (``pip install 'fieldcal[px4]'``).

The triads come from PX4's raw sensor topics, in PX4's units:

========== ============== ===============================
triad      topic          unit
========== ============== ===============================
accel      sensor_accel   m/s^2
gyro       sensor_gyro    rad/s
mag        sensor_mag     gauss
========== ============== ===============================

Each topic has one *instance* per physical sensor (``multi_id`` 0, 1, ...); ``instance``
chooses it, the same for every topic read (default 0). ``topic`` names the topics to read,
comma-separated (``"sensor_accel,sensor_gyro"``); by default every one of the three that has
the instance. To calibrate a magnetometer of another instance than the IMU's, read it alone
(``topic="sensor_mag", instance=1``).

Time is each message's ``timestamp`` (µs since boot) in seconds. The topics are sampled on
their own clocks, so they are joined onto the first one's time base (accel, else gyro, else
mag): the others are interpolated linearly at its stamps, and its samples before the start or
after the end of any other topic are dropped (see ``fieldcal.io._streams``). pyulog reads a
log's chosen topics into memory at once; the recording then hands them out in chunks.

The sensor's temperature is the first topic's ``temperature`` field (°C) when it is
sensor_accel or sensor_gyro; PX4 logs NaN there for a driver that does not know it, and a log
with a NaN has no temperature (a ``read`` note says so).

A log that ends inside a message (cut short: a flight controller losing power, a partial
download), or that pyulog reports corrupt, is refused: pyulog would read it without a word,
its end missing.
"""

from __future__ import annotations

import contextlib
import io
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal.errors import FormatError, InputError, detail
from fieldcal.io._streams import Merger, choices, library
from fieldcal.recording import Chunk, Recording

#: Triad -> (topic, raw unit).
TOPICS = {"accel": ("sensor_accel", "m/s^2"), "gyro": ("sensor_gyro", "rad/s"),
          "mag": ("sensor_mag", "gauss")}
_TRIAD_OF = {topic: triad for triad, (topic, _) in TOPICS.items()}


class _Watched(io.BufferedReader):
    """A file that notes a read cut short by its end: pyulog stops there without a word."""

    cut = False
    _header = False  # the last read was a whole 3-byte message header

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        if size is not None and size > 0:
            # A message header with no body after it, or a part of a body or header.
            self.cut |= 0 < len(data) < size or (not data and self._header)
            self._header = size == 3 and len(data) == 3
        return data


#: Message types that end a ULog's definitions section (pyulog's ADD_LOGGED_MSG, LOGGING,
#: LOGGING_TAGGED), those pyulog parses in it, and the longest message of an unknown type
#: pyulog takes for one rather than for corruption, bytes.
_DATA_TYPES = b"ALC"
_DEFINITION_TYPES = b"BFIMPQ"
_LONGEST_UNKNOWN = 10_000
_MAGIC = b"ULog\x01\x12\x35"


def _check_definitions(path: Path) -> None:
    """Refuse a log whose definitions section pyulog would loop on.

    Walk the message headers of the definitions section (after the 16-byte file header) as
    pyulog does, and refuse the log at a header pyulog would count as corruption (an unknown
    type with a length of 0 or over 10,000 bytes) or at a message running past the file's end.

    pyulog answers such a header by stepping back over the bytes it just read, which loops
    forever when that read was cut by the file's end; elsewhere it marks the file corrupt,
    which :func:`_load` refuses anyway. So no readable log is lost, and pyulog's own walk of
    the definitions then ends. The walk reads 3 bytes per definition (about 1,200 in the
    sample log: bench/results/fuzz.md has the cost).
    """
    size = path.stat().st_size
    with path.open("rb") as stream:
        if stream.read(7) != _MAGIC:
            return  # pyulog says what it is not
        at = 16
        while at + 3 <= size:
            stream.seek(at)
            length, kind = struct.unpack("<HB", stream.read(3))
            if kind in _DATA_TYPES:
                return
            unknown = kind not in _DEFINITION_TYPES
            if at + 3 + length > size or unknown and not 0 < length <= _LONGEST_UNKNOWN:
                raise FormatError(f"{path} is truncated or corrupt in its definitions (a message "
                                  f"header at byte {at}: type {kind}, {length} bytes"
                                  f"{', past the end of the file' if not unknown else ''}): "
                                  "download the log again from the flight controller.")
            at += 3 + length


def _load(path: Path, topics: list[str]) -> Any:
    """Load pyulog's ULog of ``path``, holding ``topics`` only."""
    pyulog = library("pyulog", "pyulog", "px4", "PX4 ULog files")
    if not path.is_file():
        raise InputError(f"{path} does not exist or is not a file.")
    _check_definitions(path)
    with _Watched(io.FileIO(path, "rb")) as stream:
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # pyulog prints its findings
                log = pyulog.ULog(stream, topics)
        except Exception as err:  # pyulog raises bare Exceptions and struct/index errors
            raise FormatError(f"{path} is not a readable PX4 ULog file ({detail(err)}): check "
                              "that it is a .ulg log and complete.") from err
    if log.file_corruption or stream.cut:
        raise FormatError(f"{path} is truncated or corrupt (pyulog found a broken message): "
                          "download the log again from the flight controller.")
    return log


def streams(path: Path) -> dict[str, tuple[int, ...]]:
    """Topics of the log that fieldcal reads -> their instances (``multi_id``), sorted."""
    found: dict[str, set[int]] = {}
    for data in _load(path, list(_TRIAD_OF)).data_list:
        found.setdefault(data.name, set()).add(int(data.multi_id))
    return {topic: tuple(sorted(found[topic])) for topic in _TRIAD_OF if topic in found}


def _instances(available: dict[str, tuple[int, ...]]) -> str:
    return "; ".join(f"{topic}: {', '.join(map(str, ids))}" for topic, ids in available.items())


def read(path: Path, *, topic: str | None = None, instance: int | None = None) -> Recording:
    """Read a PX4 ULog file.

    Parameters
    ----------
    path : Path
        A ``.ulg`` log.
    topic : str, optional
        Comma-separated topics to read, from sensor_accel, sensor_gyro, sensor_mag; default
        every one of them that has ``instance``.
    instance : int, optional
        The sensor instance (``multi_id``) of every topic read; default 0.

    Returns
    -------
    Recording
        Time in seconds (each message's ``timestamp``, µs since boot; the other topics
        interpolated onto the first one's); accel in m/s², gyro in rad/s, mag in gauss, each
        shape (N, 3) in the frame PX4 publishes the topic in. Held in memory, handed out in
        chunks.

    Raises
    ------
    InputError
        pyulog is not installed, or no topic has ``instance``.
    FormatError
        The file is not a ULog or is corrupt.
    """
    log = _load(path, list(_TRIAD_OF))
    available: dict[str, dict[int, object]] = {}
    for data in log.data_list:
        available.setdefault(data.name, {})[int(data.multi_id)] = data
    listing = _instances({name: tuple(sorted(available[name])) for name in _TRIAD_OF
                          if name in available})
    if not available:
        raise FormatError(f"{path} logs none of sensor_accel, sensor_gyro, sensor_mag: enable "
                          "them in the PX4 logger (SDLOG_PROFILE) and record again.")
    wanted = 0 if instance is None else instance
    if topic is None:
        names = [name for name in _TRIAD_OF if wanted in available.get(name, {})]
        if not names:
            raise InputError(f"{path} has no instance {wanted} of sensor_accel, sensor_gyro "
                             f"or sensor_mag; instances: {listing}.")
    else:
        names = [name.strip() for name in topic.split(",") if name.strip()]
        unknown = [name for name in names if name not in available]
        if unknown or not names:
            raise InputError(f"{path} has no topic {choices(unknown or [topic])} to read; "
                             f"topics: {choices(available)}.")
        if len(set(names)) != len(names):
            raise InputError(f"The topic list {topic!r} names a topic twice.")
        missing = [name for name in names if wanted not in available[name]]
        if missing:
            raise InputError(f"{path} has no instance {wanted} of {choices(missing)}; "
                             f"instances: {listing}.")
    names.sort(key=list(_TRIAD_OF).index)
    arrays = {}
    for name in names:
        data = available[name][wanted].data  # type: ignore[attr-defined]
        t = np.asarray(data["timestamp"], dtype=float) * 1e-6
        values = np.column_stack([np.asarray(data[axis], dtype=float) for axis in "xyz"])
        arrays[_TRIAD_OF[name]] = (t, values)
    triads = tuple(arrays)
    labels = {triad: f"{TOPICS[triad][0]} instance {wanted}" for triad in triads}
    base = triads[0]
    notes: list[str] = []
    temperature = _temperature(available[names[0]][wanted].data,  # type: ignore[attr-defined]
                               labels[base], notes) if base != "mag" else None
    if temperature is not None:
        # The base topic's temperature rides on its stamps as a fourth column.
        arrays[base] = (arrays[base][0], np.column_stack([arrays[base][1], temperature]))

    def chunks(rows: int) -> Iterator[Chunk]:
        merger = Merger(str(path), labels)
        for triad, (t, values) in arrays.items():
            merger.push(triad, t, values)
        for chunk in merger.pop(rows, final=True):
            if temperature is None:
                yield chunk
            else:
                both = chunk.triads[base]
                yield Chunk(t=chunk.t, triads={**chunk.triads, base: both[:, :3]},
                            temperature=both[:, 3])
        merger.check_done()

    return Recording(source=str(path), triads=triads, time="column",
                     units={triad: TOPICS[triad][1] for triad in triads},
                     clock_known=True, _read=chunks, notes=tuple(notes),
                     temperature=None if temperature is None else "stated")


def _temperature(data: dict[str, np.ndarray], label: str, notes: list[str]) -> np.ndarray | None:
    """Return the topic's ``temperature`` field, °C, or None (noted) when PX4 did not know it.

    PX4 publishes NaN for a driver that does not read its sensor's temperature; one NaN
    leaves the whole field unread, as the poses' mean temperatures would mix known and unknown.
    """
    if "temperature" not in data:
        return None
    values = np.asarray(data["temperature"], dtype=float)
    unknown = int(np.count_nonzero(~np.isfinite(values)))
    if unknown:
        notes.append(f"temperature not read: {label} gives NaN (unknown) in {unknown} of "
                     f"{len(values)} messages")
        return None
    return values
