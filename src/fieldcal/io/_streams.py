"""What the robotics readers (ROS bags, PX4 ULog, ArduPilot DataFlash) share.

A flight or robot log holds each sensor as its own stream of time-stamped samples: the
accelerometer and gyroscope of one IMU message (ROS ``Imu``, DataFlash ``IMU``) share their
stamps, but a magnetometer (and PX4's separate accel and gyro topics) runs on its own clock.
A :class:`~fieldcal.recording.Recording` has one time base, so :class:`Merger` puts every
stream onto the first one's (the *base*, the accelerometer when it is read):

* each other stream is interpolated linearly at the base's stamps (its own samples are
  untouched where the stamps coincide, as for accel and gyro logged together);
* base samples before the start or after the end of any other stream are dropped, not
  extrapolated (a few samples at each end of the log).

Streams arrive in batches, in time order within each stream; the merger keeps only the samples
it still needs to interpolate, so memory stays in proportion to a chunk.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from types import ModuleType

import numpy as np

from fieldcal.errors import FormatError, InputError
from fieldcal.recording import MAX_ABS_VALUE, Chunk


def library(module: str, package: str, extra: str, what: str) -> ModuleType:
    """Import ``module`` (of PyPI ``package``), or say how to install it in one line."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise InputError(f"Reading {what} needs {package}: install it with "
                         f"pip install 'fieldcal[{extra}]'.") from err


def choices(names: object) -> str:
    """Names for a message: ``'a', 'b'``, or ``none``."""
    listed = ", ".join(repr(str(name)) for name in names)  # type: ignore[attr-defined]
    return listed or "none"


class Merger:
    """Joins triads sampled on different clocks into chunks on the base triad's time.

    Parameters
    ----------
    source : str
        The log, for messages.
    labels : dict
        Triad name -> the stream it comes from (``{"accel": "/imu/data", ...}``), for
        messages; the first triad is the base. A stream's values may have any number of
        columns (the same in every push): a reader may carry two triads logged together as
        one stream of six.
    """

    def __init__(self, source: str, labels: dict[str, str]) -> None:
        self.source = source
        self.labels = labels
        self.base = next(iter(labels))
        self._t = {name: np.empty(0) for name in labels}
        self._v: dict[str, np.ndarray] = {}
        self._first = {name: np.nan for name in labels}  #: first stamp of each stream, s
        self._last = {name: -np.inf for name in labels}  #: last stamp pushed, s
        self.emitted = 0
        self.pushed = dict.fromkeys(labels, 0)

    def push(self, name: str, t: np.ndarray, values: np.ndarray) -> None:
        """Append samples of triad ``name``: ``t`` (n,) seconds, ``values`` (n, k)."""
        if len(t) == 0:
            return
        # The CSV's rule (MAX_ABS_VALUE): NaN fails the comparison, inf and 1e200 exceed it.
        usable = (np.abs(t) <= MAX_ABS_VALUE) & np.all(np.abs(values) <= MAX_ABS_VALUE, axis=1)
        if not np.all(usable):
            bad = int(np.argmax(~usable))
            raise FormatError(f"{self.source}: {self.labels[name]} sample "
                              f"{self.pushed[name] + bad} holds a NaN or infinite value, or one "
                              f"beyond {MAX_ABS_VALUE:g}: repair or trim the log.")
        back = np.flatnonzero(np.diff(np.concatenate([[self._last[name]], t])) < 0)
        if len(back):
            at = int(back[0])
            raise FormatError(f"{self.source}: {self.labels[name]} time goes back at sample "
                              f"{self.pushed[name] + at} (t = {t[at]:.6f} s): its stamps must "
                              "not decrease; repair or split the log.")
        if self.pushed[name] == 0:
            self._first[name] = float(t[0])
            self._v[name] = values
        else:
            self._v[name] = np.concatenate([self._v[name], values])
        self._last[name] = float(t[-1])
        self.pushed[name] += len(t)
        self._t[name] = np.concatenate([self._t[name], t])

    def latest(self, name: str) -> float:
        """Return the last stamp pushed of ``name``, s (-inf before any)."""
        return self._last[name]

    def pop(self, rows: int, final: bool = False) -> Iterator[Chunk]:
        """Chunks of ``rows`` samples that can be aligned now (and, when ``final``, the rest)."""
        others = [name for name in self.labels if name != self.base]
        t = self._t[self.base]
        if not self.pushed[self.base] or not all(self.pushed[name] for name in others):
            return  # a stream has not started: nothing can be aligned yet
        start = max((self._first[name] for name in others), default=-np.inf)
        limit = min((self._last[name] for name in others), default=np.inf)
        begin = int(np.searchsorted(t, start, side="left"))
        ready = int(np.searchsorted(t, limit, side="right"))
        while ready - begin >= rows or (final and ready > begin):
            stop = min(begin + rows, ready)
            stamps = t[begin:stop]
            triads = {self.base: self._v[self.base][begin:stop]}
            for name in others:
                triads[name] = np.column_stack(
                    [np.interp(stamps, self._t[name], self._v[name][:, axis])
                     for axis in range(self._v[name].shape[1])])
            yield Chunk(t=stamps, triads=triads)
            self.emitted += stop - begin
            begin = stop
        # Keep the base samples still to come, and of each other stream what interpolating
        # them needs: from the last sample at or before the next base stamp on.
        keep = len(t) if final else begin
        self._t[self.base] = t[keep:]
        self._v[self.base] = self._v[self.base][keep:]
        if begin and others:
            upto = t[begin - 1]
            for name in others:
                cut = max(int(np.searchsorted(self._t[name], upto, side="right")) - 1, 0)
                self._t[name] = self._t[name][cut:]
                self._v[name] = self._v[name][cut:]

    def check_done(self) -> None:
        """After the final :meth:`pop`: refuse a log that gave no aligned sample."""
        if self.emitted:
            return
        empty = [label for name, label in self.labels.items() if not self.pushed[name]]
        if empty:
            raise FormatError(f"{self.source}: {choices(empty)} holds no samples: record the "
                              "sensor, or choose another stream.")
        spans = ", ".join(f"{label} {self._first[name]:.3f}-{self._last[name]:.3f} s"
                          for name, label in self.labels.items())
        raise FormatError(f"{self.source}: the streams do not overlap in time ({spans}): "
                          "read them one at a time.")
