"""One recording in one file per sensor (imu_tk's ``acc.mat``, ``gyro.mat``), joined on time.

``fieldcal calibrate ACC --gyro GYRO [--mag MAG]`` reads each file as fieldcal reads any log
(so every layout and format), then puts the others' samples onto the first file's time stamps:

* each other triad is interpolated linearly at the first file's stamps; where a stamp is one
  of its own, its sample is taken as it is (files written with the same times join exactly,
  so they calibrate as the same data in one canonical CSV does);
* a stamp is only interpolated between two samples at most MAX_BRIDGE_STEPS of that file's
  typical steps apart: a gap in a file is never bridged. The first file's rows in such a gap,
  and before or after another file's span, are dropped (so they become a gap in the joined
  time stamps, handled as a gap in one file's stamps is), and a warning counts those inside;
* the files may run at different rates (accel 100 Hz, mag 50 Hz): the joined rate is the
  first file's.

Every file needs time: a ``t`` column, or for files without one a given ``rate_hz`` that
makes ``t = index / rate`` in each (their rows then pair one to one at equal rates). The
files are streamed: each other file is read a chunk at a time as the first file's stamps
reach it, and only the samples around the current chunk are held.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal.errors import FieldcalWarning, FormatError, InputError, option
from fieldcal.recording import CHUNK_ROWS, TRIADS, Chunk, Recording

#: Longest span between two samples of a file interpolated across, in its typical (median)
#: steps: one missing sample, with jitter, is bridged; two are a gap.
MAX_BRIDGE_STEPS = 2.5
#: A file's typical step is the median of its first STEP_SAMPLES stamps' steps, however its
#: reader splits it into chunks (it was its first chunk's: 27,455 rows of a CSV, 50,000 of
#: Parquet).
STEP_SAMPLES = 50_000
#: The triads another file may give (the first file's stamps are the accelerometer's).
JOINED = ("gyro", "mag")


def open_joined(open_one: Callable[..., tuple[Recording, Any]], detect: Callable[[Path], str],
                path: Path, joined: Mapping[str, Path | str], *,
                columns: Mapping[str, str] | None = None, rate_hz: float | None = None,
                topic: str | None = None, instance: int | None = None,
                headerless: str | None = None, **options: Any) -> tuple[Recording, Any]:
    """Join the triads of ``joined`` (triad -> file) onto the time stamps of ``path``.

    Returns the joined Recording and the first file's Source with the pairing said.

    ``open_one`` and ``detect`` are :func:`fieldcal.io.formats.open_source` and ``detect``
    (passed in: formats, which calls this, stays the one module that knows the readers).
    ``columns`` maps canonical names in every file (a file gets the names of its own triads and
    ``t``); ``rate_hz`` applies to each file without time stamps; ``topic``, ``instance`` and
    ``headerless`` (the triad of a headerless first file, default ``accel``) to the first file
    only; ``options`` are the CSV reader's. A headerless file given for a triad is read as that
    triad; a file with a header gives the named triad from it.
    """
    unknown = [name for name in joined if name not in JOINED]
    if unknown:
        raise InputError(f"Files are joined per triad ({', '.join(JOINED)}), got "
                         f"{', '.join(map(repr, unknown))}.")
    mapping = dict(columns or {})
    others = {name: Path(file) for name, file in joined.items()}
    own = {"t", *(c for name in TRIADS if name not in others for c in TRIADS[name])}
    base, described = open_one(
        path, columns={k: v for k, v in mapping.items() if k in own} or None, rate_hz=rate_hz,
        topic=topic, instance=instance, **_csv_options(detect, path, headerless or "accel",
                                                       options))
    parts: dict[str, Recording] = {}
    for name, file in others.items():
        if name in base.triads:
            raise InputError(f"{path} holds a {name} triad ({','.join(TRIADS[name])}) and "
                             f"{option(name + '_file')} gives another: drop one of them.")
        wanted = {"t", *TRIADS[name]}
        part = open_one(
            file, columns={k: v for k, v in mapping.items() if k in wanted} or None,
            rate_hz=rate_hz, **_csv_options(detect, file, name, options))[0]
        if name not in part.triads:
            raise InputError(f"{file}, given with {option(name + '_file')}, holds no {name} "
                             f"({','.join(TRIADS[name])}; it holds {', '.join(part.triads)}): "
                             f"name its columns or map them with {option('columns')}.")
        if _same_file(file, path):
            # A headerless t x y z file read again as the gyro passes as one: a wrong fit.
            raise InputError(f"{file}, given with {option(name + '_file')}, is the log it "
                             f"would be joined to: give the {name}'s own file of the recording.")
        parts[name] = _only(part, name)
    for name, recording in {str(path): base, **{str(f): parts[n] for n, f in others.items()}
                            }.items():
        if not recording.timed:
            raise InputError(f"{name} has no time stamps: joining files on time needs a t "
                             f"column in each (or {option('rate')} HZ when none has one and "
                             "they start together).")
    recording = _joined(base, parts, others)
    files = "; ".join(f"{name} <- {file.name}" for name, file in others.items())
    paired = (f"{files}: interpolated linearly onto {path.name}'s time stamps (exact where "
              f"they agree), gaps over {MAX_BRIDGE_STEPS:g} steps not bridged")
    return recording, replace(described, paired=paired, samples=None)


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (False when either cannot be looked at)."""
    try:
        return a.samefile(b)
    except OSError:
        return False


def _csv_options(detect: Callable[[Path], str], path: Path, triad: str,
                 options: Mapping[str, Any]) -> dict[str, Any]:
    """Give the CSV reader's options for one file: ``headerless`` names its triad (a CSV)."""
    if detect(Path(path)) != "CSV":
        return {}
    return {**options, "headerless": triad}


def _only(recording: Recording, name: str) -> Recording:
    """Keep one triad of a recording."""
    def read(rows: int) -> Iterator[Chunk]:
        for chunk in recording.chunks(rows):
            yield Chunk(t=chunk.t, triads={name: chunk.triads[name]})

    return replace(recording, triads=(name,), units={name: recording.units[name]}, _read=read)


def _joined(base: Recording, parts: Mapping[str, Recording],
            files: Mapping[str, Path]) -> Recording:
    order = tuple(name for name in TRIADS if name in base.triads or name in parts)

    def read(rows: int) -> Iterator[Chunk]:
        streams = {name: _Stream(part, files[name]) for name, part in parts.items()}
        emitted, gaps = 0, dict.fromkeys(parts, 0)
        first = last = None
        for chunk in base.chunks(rows):
            if not len(chunk.t):
                continue
            first = chunk.t[0] if first is None else first
            last = chunk.t[-1]
            keep = np.ones(len(chunk.t), dtype=bool)
            triads = dict(chunk.triads)
            for name, stream in streams.items():
                values, inside, gap = stream.at(chunk.t)
                triads[name] = values
                keep &= inside
                gaps[name] += int(np.count_nonzero(gap))
            t = chunk.t
            if not keep.all():
                t = t[keep]
                triads = {name: v[keep] for name, v in triads.items()}
            if len(t):
                emitted += len(t)
                yield Chunk(t=t, triads={name: triads[name] for name in order})
        if not emitted:
            spans = "; ".join(
                [f"{base.source} {_span(first, last)}"]
                + [f"{files[n]} {_span(s.first, s.last)}" for n, s in streams.items()])
            raise FormatError(f"The files do not overlap in time ({spans}): give files of "
                              "one recording, their t columns in seconds on one clock.")
        for name, count in gaps.items():
            if count:
                warnings.warn(FieldcalWarning(
                    f"{files[name]} has gaps (more than {MAX_BRIDGE_STEPS:g} of its steps "
                    f"between samples): {count} of {base.source}'s rows there were left out, "
                    "not interpolated"), stacklevel=2)

    notes = base.notes + tuple(f"{files[name]}: {note}" for name, part in parts.items()
                               for note in part.notes)
    return replace(base, triads=order, notes=notes, _read=read,
                   units={**base.units, **{n: p.units[n] for n, p in parts.items()}},
                   clock_known=base.clock_known and all(p.clock_known for p in parts.values()))


def _span(first: float | None, last: float | None) -> str:
    return "no samples" if first is None or last is None else f"{first:.3f}-{last:.3f} s"


class _Stream:
    """One other file's samples around the current chunk of the first file's stamps."""

    def __init__(self, recording: Recording, path: Path) -> None:
        self.name = next(iter(recording.triads))
        self.path = path
        self.chunks = recording.chunks(CHUNK_ROWS)
        self.t = np.empty(0)
        self.values = np.empty((0, 3))
        self.step: float | None = None  #: the file's typical time step, s
        self.head: list[np.ndarray] = []  #: its first stamps, until the step is known
        self.headed = 0  #: how many those are
        self.stepped = False  #: the step taken (None still when no two stamps differ)
        self.first: float | None = None
        self.last: float | None = None
        self.done = False

    def _extend(self) -> None:
        chunk = next(self.chunks, None)
        if chunk is None:
            self.done = True
            self._step()
            return
        if not len(chunk.t):
            return
        if self.first is None:
            self.first = float(chunk.t[0])
        self.last = float(chunk.t[-1])
        self.t = np.concatenate([self.t, chunk.t])
        self.values = np.concatenate([self.values, chunk.triads[self.name]])
        if not self.stepped:
            self.head.append(chunk.t[:STEP_SAMPLES - self.headed])
            self.headed += len(self.head[-1])
            if self.headed >= STEP_SAMPLES:
                self._step()

    def _step(self) -> None:
        """Take the typical step from the first stamps (all of a shorter file's)."""
        if self.stepped:
            return
        self.stepped = True
        steps = np.diff(np.concatenate(self.head or [np.empty(0)]))
        steps = steps[steps > 0]
        self.head = []
        if len(steps):
            self.step = float(np.median(steps))

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Interpolate the values at the stamps ``t`` (increasing).

        Returns the values, where they were found, and where a gap (not the ends of the
        file) left them out.
        """
        while not self.done and (not len(self.t) or self.t[-1] < t[-1] or not self.stepped):
            self._extend()
            self._keep_from(t[0])  # a file that starts long before holds no more than a chunk
        values = np.zeros((len(t), 3))
        if not len(self.t):
            return values, np.zeros(len(t), dtype=bool), np.zeros(len(t), dtype=bool)
        # The last sample at or before each stamp, and the one after it.
        below = np.searchsorted(self.t, t, side="right") - 1
        exact = (below >= 0) & (self.t[np.maximum(below, 0)] == t)
        after = below + 1
        within = (below >= 0) & (after < len(self.t))
        lo = np.clip(below, 0, len(self.t) - 1)
        hi = np.clip(after, 0, len(self.t) - 1)
        width = self.t[hi] - self.t[lo]
        limit = MAX_BRIDGE_STEPS * self.step if self.step is not None else 0.0
        bridged = within & (width <= limit)
        inside = exact | bridged
        weight = np.where(bridged & ~exact, (t - self.t[lo]) / np.where(width > 0, width, 1), 0)
        values = self.values[lo] + weight[:, None] * (self.values[hi] - self.values[lo])
        values[exact] = self.values[lo[exact]]
        gap = within & ~inside
        self._keep_from(t[-1])
        return values, inside, gap

    def _keep_from(self, stamp: float) -> None:
        """Drop the samples before the last one at or before ``stamp``.

        Later stamps may interpolate from that one.
        """
        drop = max(0, int(np.searchsorted(self.t, stamp, side="right")) - 1)
        if drop:
            self.t, self.values = self.t[drop:], self.values[drop:]
