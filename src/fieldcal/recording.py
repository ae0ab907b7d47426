"""A recording: time and named sensor triads, read in chunks, whatever the source.

Every reader of :mod:`fieldcal.io` (CSV, tables, flight logs, bags; ``io.formats`` picks one)
returns a :class:`Recording`; the pipeline and ``apply`` take one and never see a file format.
The samples are not held in memory: a recording re-reads its source chunk by chunk each time
:meth:`Recording.chunks` is called, so a long log read from a file costs memory in proportion
to one chunk (a recording of arrays holds them, and hands them out in chunks).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from fieldcal.errors import InputError, option
from fieldcal.units import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS

#: Triad names, in the order of the canonical CSV's columns, and those columns.
TRIADS = {"accel": ("ax", "ay", "az"), "gyro": ("gx", "gy", "gz"), "mag": ("mx", "my", "mz")}

#: Raw units each triad may be stated in (besides 'auto'); a magnetometer's are free-form.
RAW_UNITS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {"accel": ACCEL_UNITS, "gyro": GYRO_UNITS, "mag": MAG_UNITS})

#: Rows per chunk: large enough to amortise parsing, small enough to bound memory.
CHUNK_ROWS = 50_000

#: Slowest sample rate static detection works at (a 1 s window needs samples to judge), Hz.
MIN_RATE_HZ = 5.0
#: Fastest sample rate a rate option may state, Hz: no IMU samples faster, and a faster one
#: (1e308) makes the time steps subnormal numbers.
MAX_RATE_HZ = 1e6
#: Larger magnitudes are corrupt data (and would overflow the statistics), not readings: the
#: rule of every reader (CSV, tables, robotics logs).
MAX_ABS_VALUE = 1e100


def check_rate(rate_hz: float) -> None:
    """Refuse a sample rate option (``--rate``, ``rate_hz``) outside MIN_RATE_HZ..MAX_RATE_HZ."""
    if not (np.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        raise InputError(f"The sample rate must be positive, at least {MIN_RATE_HZ:g} Hz (what "
                         f"static detection needs) and at most {MAX_RATE_HZ:g} Hz: got "
                         f"{option('rate')} {rate_hz:g}.")


class Chunk(NamedTuple):
    """Consecutive samples.

    ``t`` (n,) is seconds (or the sample index for an
    untimed recording); ``triads`` maps a triad name to its (n, 3) raw readings.
    """

    t: np.ndarray
    triads: dict[str, np.ndarray]
    #: (n,) the sensor's temperature, °C, when the recording has one (``Recording.temperature``).
    temperature: np.ndarray | None = None


@dataclass(frozen=True, kw_only=True, eq=False)
class Recording:
    """Time and named triads of one log.

    Attributes
    ----------
    source : str
        Where the samples come from (a path, or a description), for messages.
    triads : tuple of str
        Triads present, from ``TRIADS``.
    units : Mapping
        Triad name -> raw unit as stated by the reader or the user; ``"auto"`` when unknown.
    time : {"column", "rate", "index"}
        ``column``: ``t`` holds time stamps (seconds); ``rate``: a given sample rate makes
        ``t = index / rate_hz``; ``index``: no time at all, ``t`` is the sample index.
    rate_hz : float or None
        The given sample rate (``time == "rate"``), else None.
    notes : tuple of str
        What the reader inferred about the source (a skipped preamble, a rate it states), one
        phrase each, for ``fieldcal inspect``.
    clock_known : bool
        The reader turned the format's own time stamps into seconds (a flight log's µs, a
        bag's ns), so their unit is not in doubt, as a CSV's ``t`` column's may be.
    temperature : {None, "stated", "assumed"}
        Whether every chunk carries the sensor's temperature in °C (``Chunk.temperature``):
        None, no temperature; ``stated``, its unit is known (``temp_c``, a flight log's field);
        ``assumed``, read as °C because nothing states a unit (a column ``temp``).
    """

    source: str
    triads: tuple[str, ...]
    units: Mapping[str, str] = field(default_factory=dict)
    time: str = "column"
    rate_hz: float | None = None
    notes: tuple[str, ...] = ()
    clock_known: bool = False
    temperature: str | None = None
    _read: Callable[[int], Iterator[Chunk]] = field(repr=False)

    def __post_init__(self) -> None:
        """Refuse unknown triads, time kinds and units; state 'auto' for every unit not given."""
        unknown = [name for name in self.triads if name not in TRIADS]
        if unknown:
            raise ValueError(f"Expected triads from {tuple(TRIADS)}, got {unknown}.")
        if self.temperature not in (None, "stated", "assumed"):
            raise ValueError(f"Expected `temperature` None, stated or assumed, got "
                             f"{self.temperature!r}.")
        if self.time not in ("column", "rate", "index"):
            raise ValueError(f"Expected `time` to be column, rate or index, got {self.time!r}.")
        unknown = [name for name in self.units if name not in self.triads]
        if unknown:
            raise InputError(f"{self.source} has no {', '.join(unknown)} triad to give a unit.")
        for name, unit in self.units.items():
            if unit != "auto" and unit not in RAW_UNITS[name]:
                raise InputError(f"Unknown {name} unit {unit!r}: give one of auto, "
                                 f"{', '.join(RAW_UNITS[name])}.")
        units = {name: "auto" for name in self.triads}
        units.update(self.units)
        object.__setattr__(self, "units", MappingProxyType(units))

    @property
    def timed(self) -> bool:
        """True when the samples have times (a ``t`` column or a given rate)."""
        return self.time != "index"

    def chunks(self, rows: int = CHUNK_ROWS) -> Iterator[Chunk]:
        """Read the samples, ``rows`` at a time, checked as they are read.

        Parameters
        ----------
        rows : int
            Samples per chunk (the last may be shorter).

        Returns
        -------
        Iterator of Chunk
            Each read afresh from the source: the recording holds no samples itself.
        """
        return self._read(rows)

    def with_units(self, **units: str) -> Recording:
        """Copy the recording with the raw unit of some triads stated (``accel="g"``).

        Parameters
        ----------
        **units : str
            Triad name -> raw unit, from ``RAW_UNITS``.

        Returns
        -------
        Recording
        """
        return replace(self, units={**self.units, **units})

    @staticmethod
    def from_arrays(*, t: np.ndarray | None = None, rate_hz: float | None = None,
                    accel: np.ndarray | None = None, gyro: np.ndarray | None = None,
                    mag: np.ndarray | None = None, units: Mapping[str, str] | None = None,
                    temperature_c: np.ndarray | None = None,
                    source: str = "arrays") -> Recording:
        """Make a recording of samples in memory.

        Parameters
        ----------
        t : array_like, shape (N,), optional
            Time stamps, seconds, increasing. Without ``t`` and ``rate_hz`` the samples are
            untimed (a set of static samples or a point set).
        rate_hz : float, optional
            Sample rate, for samples without ``t``.
        accel, gyro, mag : array_like, shape (N, 3), optional
            Raw readings of each triad present.
        units : Mapping, optional
            Triad name -> raw unit (``{"accel": "g", "gyro": "deg/s"}``); ``auto`` otherwise.
        temperature_c : array_like, shape (N,), optional
            The sensor's temperature at each sample, °C.
        source : str
            What the samples are called in messages.

        Returns
        -------
        Recording
            Handing out the arrays (as float64, which it holds) in chunks.

        Raises
        ------
        InputError
            No triad, shapes that differ or are not (N, 3), values not finite, both ``t`` and
            ``rate_hz``, a rate under MIN_RATE_HZ, or time stamps that decrease.
        """
        given = {name: np.asarray(values, dtype=float)
                 for name, values in (("accel", accel), ("gyro", gyro), ("mag", mag))
                 if values is not None}
        if not given:
            raise InputError("Give at least one triad (accel, gyro or mag) of shape (N, 3).")
        count = None
        for name, values in given.items():
            if values.ndim != 2 or values.shape[1] != 3 or len(values) == 0:
                raise InputError(f"{name} must have shape (N, 3) with N > 0, got "
                                 f"{values.shape}.")
            if count is not None and len(values) != count:
                raise InputError("Every triad must have the same number of samples.")
            count = len(values)
            if not np.all(np.isfinite(values)):
                raise InputError(f"{name} holds NaN or infinite values: remove them.")
        assert count is not None
        if t is not None and rate_hz is not None:
            raise InputError("Give either t or rate_hz, not both.")
        if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz >= MIN_RATE_HZ):
            raise InputError(f"The sample rate must be at least {MIN_RATE_HZ:g} Hz, got "
                             f"{rate_hz}.")
        stamps: np.ndarray | None = None
        if t is not None:
            stamps = np.asarray(t, dtype=float)
            if stamps.shape != (count,) or not np.all(np.isfinite(stamps)):
                raise InputError(f"t must hold {count} finite time stamps, got shape "
                                 f"{stamps.shape}.")
            if np.any(np.diff(stamps) < 0):
                raise InputError("t must not decrease: sort the samples by time.")
        time = "column" if stamps is not None else "rate" if rate_hz is not None else "index"
        temperature = None
        if temperature_c is not None:
            temperature = np.asarray(temperature_c, dtype=float)
            if temperature.shape != (count,):
                raise InputError(f"temperature_c must hold {count} values, got shape "
                                 f"{temperature.shape}.")

        def read(rows: int) -> Iterator[Chunk]:
            for start in range(0, count, rows):
                stop = min(start + rows, count)
                if stamps is not None:
                    chunk_t = stamps[start:stop]
                else:
                    chunk_t = np.arange(start, stop, dtype=float)
                    if rate_hz is not None:
                        chunk_t = chunk_t / rate_hz
                yield Chunk(t=chunk_t,
                            triads={name: values[start:stop] for name, values in given.items()},
                            temperature=None if temperature is None else temperature[start:stop])

        return Recording(source=source, triads=tuple(given), units=dict(units or {}),
                         time=time, rate_hz=rate_hz, _read=read,
                         temperature=None if temperature is None else "stated")


#: Seconds between the logs of one unit chained into one recording (:func:`chain`): a gap in
#: the stamps, so no motion is integrated across it and no pose spans two logs.
CHAIN_GAP_S = 60.0


def chain(recordings: list[Recording], source: str) -> Recording:
    """Join the logs of one unit, one after the other, into one recording.

    Each log's time continues ``CHAIN_GAP_S`` after the end of the one before. The
    temperature is kept when every log has one (``stated`` only when each states its unit).

    Parameters
    ----------
    recordings : list of Recording
        Timed logs (a time column or a rate) of the same triads, in order.
    source : str
        What the joined recording is called in messages.

    Returns
    -------
    Recording
        Read log by log, chunk by chunk.

    Raises
    ------
    InputError
        An untimed log, or logs of different triads or units.
    """
    first = recordings[0]
    for other in recordings:
        if not other.timed:
            raise InputError(f"{other.source} has no time: logs of one unit are joined on "
                             f"their time stamps (give {option('rate')}).")
        if other.triads != first.triads or dict(other.units) != dict(first.units):
            raise InputError(f"{other.source} holds {', '.join(other.triads)} in other units "
                             f"or triads than {first.source}: the logs of one unit must "
                             "record the same sensors the same way.")
    kinds = {r.temperature for r in recordings}
    temperature = (None if None in kinds else "assumed" if "assumed" in kinds else "stated")

    def read(rows: int) -> Iterator[Chunk]:
        begin = 0.0  # where the next log starts on the joined time line, s
        for recording in recordings:
            shift = None
            for chunk in recording.chunks(rows):
                if not len(chunk.t):
                    continue
                if shift is None:
                    shift = begin - float(chunk.t[0])
                yield chunk._replace(t=chunk.t + shift, temperature=(
                    chunk.temperature if temperature is not None else None))
                begin = float(chunk.t[-1]) + shift + CHAIN_GAP_S

    notes = tuple(f"{r.source}: {note}" for r in recordings for note in r.notes)
    return Recording(source=source, triads=first.triads, units=dict(first.units),
                     time="column", notes=notes, clock_known=first.clock_known,
                     temperature=temperature, _read=read)

