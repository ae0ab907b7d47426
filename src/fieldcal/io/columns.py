"""Column names, one table for every tabular reader (CSV, Parquet, Feather, HDF5, MATLAB).

The canonical names are ``t``, ``ax ay az``, ``gx gy gz`` and ``mx my mz``. A column named
otherwise is recognised, case-insensitively, when it is a triad word followed by its axis
(``AccX``, ``acc_x``, ``accel_x``, ``ACC_X``, ``AccelerometerX``, ``Acceleration x``, ``GyrX``,
``gyro_x``, ``wx``, ``MagX``, ``mag_x``, ``magnetic_field.x``) or a time word (``time``,
``timestamp``, ``Time (s)``, ``seconds``, ``TimeUS``). A dotted or slashed path before the word
is ignored, so a ROS topic's CSV export reads too (``imu.linear_acceleration.x``,
``field.angular_velocity.x``). :data:`TRIAD_WORDS` and :data:`TIME_WORDS` list the words.

A unit may follow, after a separator (``gx_dps``, ``acc_x_g``, ``t_ms``) or in brackets
(``Time (s)``, ``gyr_x [rad/s]``); :data:`UNITS` lists the spellings. A unit is read per
triad, so one spelling cannot mean two things: ``g``/``G`` is standard gravity on an
accelerometer and gauss on a magnetometer, ``mg``/``mG`` milli-g and milligauss.

Resolution, for each canonical name: the column the caller maps onto it (``columns``), else a
column of exactly that name, else the one column whose spelling is recognised. Two such
columns are ambiguous, and refused with the ``columns`` mapping that picks one.
"""

from __future__ import annotations

import functools
import itertools
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from fieldcal.errors import InputError, option
from fieldcal.recording import TRIADS

#: Canonical column names, in the canonical CSV's order.
CANONICAL = ("t", *itertools.chain(*TRIADS.values()))

#: Words naming each triad, before the axis letter (lower case; ``_``, ``-`` and spaces inside
#: a word are optional: ``linear_acceleration``, ``Linear Acceleration``, ``linearacceleration``).
TRIAD_WORDS = {
    "accel": ("a", "acc", "accl", "accel", "acceleration", "accelerometer", "linear_acceleration",
              "a_rs_s"),
    "gyro": ("g", "gyr", "gyro", "gyros", "gyroscope", "angular_velocity", "angvel", "omega", "w",
             "w_rs_s"),
    "mag": ("m", "mag", "magn", "magnet", "magnetometer", "magnetic_field", "compass"),
}
#: Words naming the time column (seconds unless a unit follows).
TIME_WORDS = ("t", "time", "timestamp", "time_stamp", "ts", "sec", "secs", "second", "seconds",
              "elapsed", "elapsed_time", "time_elapsed")

#: A column of the sensor's temperature: one of these words, then optionally its unit after a
#: separator or in brackets (``temp``, ``temperature``, ``temp_c``, ``Temperature (°C)``,
#: ``imu_temp_f``).
TEMPERATURE_NAME = re.compile(
    r"(?:imu[ _]?)?(?:temp|temperature)(?:[ _]?[\[(]?(?:deg[ _]?)?(?P<unit>°?c|celsius|°?f|"
    r"fahrenheit)[\])]?)?", re.IGNORECASE)

#: Time columns whose unit their writer fixes: ``rostopic echo -p`` writes ``%time`` in ns.
FIXED_TIME = {"%time": 1e9}

#: Unit spellings -> (the unit each triad's reader takes: TRIADS name -> unit; ``t`` ->
#: ticks per second). Keys are normalised by :func:`_unit_key` (lower case; ``µ`` is ``u``;
#: spaces, ``_``, ``-``, ``^``, ``.`` and ``²`` dropped or made ``2``).
UNITS: Mapping[str, Mapping[str, str | float]] = {
    "g": {"accel": "g", "mag": "gauss"},
    "gs": {"mag": "gauss"}, "gauss": {"mag": "gauss"},
    "mg": {"accel": "mg", "mag": "mG"}, "mgauss": {"mag": "mG"}, "milligauss": {"mag": "mG"},
    **{key: {"accel": "m/s^2"} for key in ("m/s2", "ms2", "mps2", "m/s/s", "mss")},
    **{key: {"gyro": "deg/s"} for key in ("dps", "deg/s", "degs", "degps", "deg/sec", "degsec",
                                          "°/s")},
    **{key: {"gyro": "rad/s"} for key in ("rad/s", "rads", "radps", "rad/sec", "radsec",
                                          "rads1")},
    "ut": {"mag": "uT"}, "microtesla": {"mag": "uT"},
    "nt": {"mag": "nT"}, "nanotesla": {"mag": "nT"},
    **{key: {"accel": "counts", "gyro": "counts", "mag": "counts"}
       for key in ("counts", "count", "cnt", "lsb", "adc")},
    **{key: {"t": 1.0} for key in ("s", "sec", "secs", "second", "seconds")},
    **{key: {"t": 1e3} for key in ("ms", "msec", "millis", "millisecond", "milliseconds")},
    **{key: {"t": 1e6} for key in ("us", "usec", "micros", "microsecond", "microseconds")},
    **{key: {"t": 1e9} for key in ("ns", "nsec", "nanos", "nanosecond", "nanoseconds")},
}
#: Units a name states that no reader takes, and the raw unit they are read as: an
#: accelerometer in milli-g is counts to fieldcal (the calibration finds the scale).
AS_RAW = {"mg": "counts"}
#: What each unit read from a name means, for the notes.
UNIT_WORDS = {"mg": "mg (milli-g), read as counts (the calibration finds the scale)"}
#: Longest name whose spelling is looked at: longer ones are no spelling fieldcal knows (and a
#: regular expression must not scan a 60 000-character name).
MAX_NAME_CHARS = 120


def _words(words: Sequence[str]) -> str:
    """Join words into a regex alternative, longest first, separators inside them optional."""
    return "|".join(re.escape(w).replace("_", r"[\s_\-]?")
                    for w in sorted(words, key=len, reverse=True))


_PATH = r"(?:.*[./])?"  # a ROS topic's path (imu.linear_acceleration.x): ignored
_TAIL = r"(?P<unit>(?:[\s_\-]+|(?=[(\[])).*)?"  # a unit after a separator, or in brackets
_TRIAD = {name: re.compile(rf"{_PATH}(?:{_words(words)})[\s_.\-]*(?P<axis>[xyz]){_TAIL}",
                           re.IGNORECASE | re.DOTALL)
          for name, words in TRIAD_WORDS.items()}
_BARE = re.compile(rf"(?P<axis>[xyz]){_TAIL}", re.IGNORECASE | re.DOTALL)
# A time unit may follow the word without a separator (ArduPilot's TimeUS, MAVLink's time_usec).
_TIME = re.compile(rf"{_PATH}(?:{_words(TIME_WORDS)})(?P<unit>[\s_\-]*(?:[(\[].*|[a-zµμ]+))?",
                   re.IGNORECASE | re.DOTALL)
_HOPELESS = re.compile(r"[^xyzst%]*", re.IGNORECASE)
# Three columns differing only in a final x, y, z (foo_x, foo_y, foo_z): a triad unrecognised.
_AXIS_LAST = re.compile(r"(?P<stem>.*?)(?P<axis>[xyz])(?P<rest>(?:[\s_\-(\[].*)?)",
                        re.IGNORECASE | re.DOTALL)


def _unit_key(text: str) -> str:
    text = text.strip().strip("()[]{} \t").strip().lower()
    text = text.replace("µ", "u").replace("μ", "u").replace("²", "2").replace("per", "/")
    return re.sub(r"[\s_\-^.]", "", text)


@dataclass(frozen=True)
class Spelling:
    """What a column's name says: the canonical column and, when its name gives one, the unit.

    ``unit`` is the raw unit of the triad (a RAW_UNITS name, or ``"mg"``); for ``t``, the
    ticks per second (1000.0 for ``t_ms``). ``stem`` is the lower-case name with its axis
    letter cut out, the same for the three columns of one triad (``acc_?``).
    """

    canonical: str
    unit: str | float | None = None
    stem: str = ""


def _unit(tail: str | None, family: str) -> tuple[bool, str | float | None]:
    """Read ``tail`` as a unit of ``family``: (it is one or empty, that unit)."""
    if not tail or not tail.strip(" _-"):
        return True, None
    unit = UNITS.get(_unit_key(tail.lstrip(" _-")), {}).get(family)
    return unit is not None, unit


@functools.lru_cache(maxsize=1 << 16)  # the header is looked for on each of the first lines
def spelling(name: str, *, bare: str | None = None) -> Spelling | None:
    """Recognise a column name.

    Parameters
    ----------
    name : str
        A column name of a file (``AccX``, ``gyro_x_dps``, ``Time (s)``).
    bare : str, optional
        The triad that columns named only ``x``, ``y``, ``z`` hold (None: such names are not
        recognised).

    Returns
    -------
    Spelling or None
        The canonical column it names and the unit the name states; None for a name
        fieldcal does not know.
    """
    name = name.strip()
    # Every spelling has an axis letter or a time word's t or s: a number has neither.
    if not name or len(name) > MAX_NAME_CHARS or _HOPELESS.fullmatch(name):
        return None
    if name.lower() in FIXED_TIME:
        return Spelling("t", FIXED_TIME[name.lower()], "t")
    if match := _TIME.fullmatch(name):
        known, unit = _unit(match["unit"], "t")
        if known:
            return Spelling("t", unit, "t")
    patterns = list(_TRIAD.items()) + ([(bare, _BARE)] if bare is not None else [])
    for triad, pattern in patterns:
        match = pattern.fullmatch(name)
        if match is None:
            continue
        known, unit = _unit(match["unit"], triad)
        if known:
            axis = match["axis"].lower()
            stem = (name[:match.start("axis")] + "?" + name[match.end("axis"):]).lower()
            return Spelling(TRIADS[triad]["xyz".index(axis)], unit, stem)
    return None


def unit_in(name: str, family: str) -> str | float | None:
    """Read the unit a column's name states for ``family``, whatever the name's word.

    For a column the caller mapped (``--columns ax=foo_g``).

    Parameters
    ----------
    name : str
        The column's name.
    family : str
        A triad (``"accel"``), or ``"t"`` for time.

    Returns
    -------
    str or float or None
        The triad's raw unit (``"g"``), or for time the ticks per second (1000.0 for ms);
        None when the name states none.
    """
    name = name.strip()
    if len(name) > MAX_NAME_CHARS:
        return None
    bracket = re.search(r"[(\[]([^)\]]*)[)\]]$", name)
    tails = [bracket[1]] if bracket else []
    parts = re.split(r"[\s_\-]+", name)
    tails += ["_".join(parts[-k:]) for k in (3, 2, 1) if len(parts) > k]
    for tail in tails:
        unit = UNITS.get(_unit_key(tail), {}).get(family)
        if unit is not None:
            return unit
    return None


def shown(name: str, limit: int = 30) -> str:
    """Quote a name from a file in a message: control characters escaped, cut to ``limit``.

    Parameters
    ----------
    name : str
        The name as the file has it.
    limit : int, optional
        Most characters kept; a longer name ends in ``...``.

    Returns
    -------
    str
        One printable line.
    """
    text = repr(name)[1:-1]
    return text if len(text) <= limit else text[:limit] + "..."


def shown_names(names: Sequence[str], count: int = 12) -> str:
    """Names from a file for a message: the first ``count``, each :func:`shown`."""
    return ", ".join(shown(name) for name in names[:count]) + (
        f", ... ({len(names)} in all)" if len(names) > count else "")


def excerpt(text: str, limit: int = 60) -> str:
    """Quote an excerpt of ``text`` for a message, cut to about ``limit`` characters.

    Unprintable characters are escaped: a line of NULs or terminal escapes must not reach
    the terminal.
    """
    text = text.strip()
    shown = ""
    for char in text:
        if len(shown) >= limit:
            return f"'{shown}'..."
        shown += char if char.isprintable() else ascii(char)[1:-1]
    return f"'{shown}'"


def parse_columns(text: str | None) -> dict[str, str]:
    """``"ax=acc_x,ay=acc_y"`` -> ``{"ax": "acc_x", "ay": "acc_y"}``."""
    if not text:
        return {}
    known = {"t", *itertools.chain(*TRIADS.values())}
    mapping = {}
    for item in text.split(","):
        name, sep, source = item.partition("=")
        if not sep or name.strip() not in known or not source.strip():
            raise InputError(f"--columns expects NAME=HEADER pairs with NAME in "
                             f"{', '.join(sorted(known))}; got {excerpt(item)}.")
        if name.strip() in mapping:
            raise InputError(f"--columns names {shown_names([name.strip()])} twice.")
        mapping[name.strip()] = source.strip()
    sources = list(mapping.values())
    shared = sorted({src for src in sources if sources.count(src) > 1})
    if shared:
        raise InputError(f"--columns maps several names to the column {shown_names(shared)}: each "
                         "column may be one axis only.")
    return mapping


def _and(names: Sequence[str]) -> str:
    shown_ = [shown(name) for name in names]
    return shown_[0] if len(shown_) == 1 else ", ".join(shown_[:-1]) + " and " + shown_[-1]


@dataclass(frozen=True, kw_only=True)
class ColumnMap:
    """The columns of a table mapped onto the canonical names (:func:`map_columns`).

    Attributes
    ----------
    found : dict
        Canonical name -> the table's column name, for every canonical column found.
    units : dict
        Triad -> unit its three column names state (``{"gyro": "deg/s"}``, or ``"mg"``), for
        the complete triads whose names agree on one; :attr:`raw_units` as readers take them.
    ticks_per_s : float
        The time column's unit, as ticks per second (1000.0 for ``t_ms``; 1.0: seconds).
    notes : tuple of str
        What the names told (a time unit, units that disagree), and the numeric columns
        left unread; where each triad's unit came from is :func:`unit_notes`'.
    bare : tuple of str
        The columns read as the ``bare`` triad (named ``x``, ``y``, ``z`` only).
    temperature : str or None
        The one column of the sensor's temperature (:data:`TEMPERATURE_NAME`), if any.
    temperature_unit : {"C", "F", "auto"}
        The unit its name states (``auto``: none, read as °C).
    """

    found: dict[str, str]
    units: dict[str, str] = field(default_factory=dict)
    ticks_per_s: float = 1.0
    notes: tuple[str, ...] = ()
    bare: tuple[str, ...] = ()
    temperature: str | None = None
    temperature_unit: str = "auto"

    @property
    def raw_units(self) -> dict[str, str]:
        """:attr:`units` as RAW_UNITS names (milli-g: counts)."""
        return {triad: AS_RAW.get(unit, unit) for triad, unit in self.units.items()}

    @property
    def triads(self) -> list[str]:
        """The complete triads, in TRIADS order."""
        return [name for name, cols in TRIADS.items() if all(c in self.found for c in cols)]


def _given(names: Sequence[str], source: str) -> str | None:
    """Find the column ``source`` names: exactly, else its one case-insensitive match."""
    if source in names:
        return source
    matches = [name for name in names if name.lower() == source.lower()]
    return matches[0] if len(matches) == 1 else None


def names_a_triad(names: Sequence[str], columns: Mapping[str, str], *,
                  bare: str | None = None) -> bool:
    """Tell whether a candidate header holds a complete triad, mapped or spelled.

    Parameters
    ----------
    names : sequence of str
        The candidate header's names.
    columns : Mapping of str to str
        Canonical name -> the file's column name, as the caller mapped them.
    bare : str, optional
        The triad that columns named only ``x``, ``y``, ``z`` hold.

    Returns
    -------
    bool
        True when the three columns of some triad are there.
    """
    found = {canonical for canonical, source in columns.items()
             if _given(names, source) is not None}
    present = set(names)  # a wide line of numbers repeats a few of them
    found |= present.intersection(CANONICAL)
    found |= {s.canonical for name in present if (s := spelling(name, bare=bare)) is not None}
    return any(set(axes) <= found for axes in TRIADS.values())


def map_columns(names: Sequence[str], columns: Mapping[str, str] | None = None, *,
                source: str, label: str = "header", bare: str | None = None,
                numeric: Sequence[bool] | None = None) -> ColumnMap:
    """Map a table's column names onto the canonical ones (see the module's rules).

    Parameters
    ----------
    names : sequence of str
        The table's column names, in order.
    columns : Mapping, optional
        Canonical name -> column name, given by the caller; they win over any spelling.
    source : str
        The file, for messages.
    label : str
        What the names are called in messages (``header``, ``columns``).
    bare : str, optional
        The triad that columns named ``x``, ``y``, ``z`` hold (a file of one sensor).
    numeric : sequence of bool, optional
        Which columns hold numbers (for a CSV, in its first data row): those left unread are
        named in a note. None: no such note.

    Returns
    -------
    ColumnMap
        The columns found, the units their names state, the time column's ticks per second.

    Raises
    ------
    InputError
        A mapped column the table lacks, two columns spelling one canonical name, two
        canonical names read from one column.
    """
    columns = dict(columns or {})
    unknown = [src for src in columns.values() if _given(names, src) is None]
    if unknown:
        raise InputError(f"{source} has no column {shown_names(unknown)} ({label}: "
                         f"{shown_names(list(names))}).")
    found: dict[str, str] = {}
    for canonical, src in columns.items():
        given = _given(names, src)
        assert given is not None  # checked above
        found[canonical] = given
    claimed = set(found.values())
    spellings = {name: spelling(name, bare=bare) for name in names}
    for canonical in CANONICAL:
        if canonical in found:
            continue
        if canonical in names:  # the canonical name itself, as it always was read
            found[canonical] = canonical
            continue
        candidates = [name for name, spelled in spellings.items()
                      if spelled is not None and spelled.canonical == canonical
                      and name not in claimed]
        if len(candidates) > 1:
            raise InputError(f"{source}: the columns {_and(candidates)} "
                             f"{'both' if len(candidates) == 2 else 'all'} read as {canonical}:"
                             f" choose one with {option('columns')} "
                             f"{_choice(canonical, candidates[0], spellings)}.")
        if candidates:
            found[canonical] = candidates[0]
    readers: dict[str, list[str]] = {}
    for canonical, name in found.items():
        readers.setdefault(name, []).append(canonical)
    shared = next((cans for cans in readers.values() if len(cans) > 1), None)
    if shared:
        raise InputError(f"{source}: {' and '.join(shared)} would all read the column "
                         f"{shown_names([found[shared[0]]])}: each column may be one axis only; "
                         f"map the axes to their own columns with {option('columns')}.")
    mapped = ColumnMap(found={c: found[c] for c in CANONICAL if c in found})
    notes: list[str] = []
    units = _triad_units(mapped, spellings, notes)
    ticks = _time_ticks(found, spellings, notes)
    temperature, unit = _temperature(names, set(found.values()), notes)
    if numeric is not None:
        notes += _unread([n for n in names if n != temperature], numeric, mapped, bare)
    bared = tuple(name for name in mapped.found.values()
                  if bare is not None and spelling(name) is None
                  and (s := spellings.get(name)) is not None and s.canonical in TRIADS[bare])
    return ColumnMap(found=mapped.found, units=units, ticks_per_s=ticks, notes=tuple(notes),
                     bare=bared, temperature=temperature, temperature_unit=unit)


def _temperature(names: Sequence[str], claimed: set[str], notes: list[str]
                 ) -> tuple[str | None, str]:
    """Find the one temperature column no canonical name reads, and the unit its name states."""
    matches = [(name, match) for name in names if name not in claimed
               and len(name) <= MAX_NAME_CHARS
               and (match := TEMPERATURE_NAME.fullmatch(name.strip())) is not None]
    if len(matches) != 1:
        if matches:
            notes.append(f"temperature not read: the columns {_and([n for n, _ in matches])} "
                         "each name one")
        return None, "auto"
    name, match = matches[0]
    unit = (match.group("unit") or "").lower().lstrip("°")
    return name, {"": "auto", "c": "C", "celsius": "C"}.get(unit, "F")


def _time_ticks(found: Mapping[str, str], spellings: Mapping[str, Spelling | None],
                notes: list[str]) -> float:
    """Read the time column's ticks per second from its name (1.0: seconds), noted in ``notes``."""
    ticks = 1.0
    if "t" in found:
        spelled = spellings.get(found["t"])
        tick = (spelled.unit if spelled is not None and spelled.canonical == "t"
                else unit_in(found["t"], "t"))
        if isinstance(tick, float) and tick != 1.0:
            ticks = tick
            notes.append(f"time column {shown(found['t'])} in "
                         f"{ {1e3: 'ms', 1e6: 'µs', 1e9: 'ns'}[tick] }, from its name: "
                         f"divided by {tick:g} to seconds")
    return ticks


def unit_notes(mapped: ColumnMap, given: Mapping[str, str]) -> list[str]:
    """Say where the unit of each triad whose column names state one came from.

    Parameters
    ----------
    mapped : ColumnMap
        The columns as :func:`map_columns` mapped them.
    given : Mapping of str to str
        Triad -> the caller's unit (``auto`` ignored), which wins over the names'.

    Returns
    -------
    list of str
        One note per such triad, for ``inspect``.
    """
    notes = []
    for triad, unit in mapped.units.items():
        sources = ", ".join(shown(mapped.found[c]) for c in TRIADS[triad])
        stated = given.get(triad, "auto")
        named = UNIT_WORDS.get(unit, unit)
        if stated == "auto":
            notes.append(f"{triad} unit {named}, from the column names ({sources})")
        elif stated != AS_RAW.get(unit, unit):
            notes.append(f"{triad} unit {stated}, as given ({option(triad + '_units')}), not "
                         f"{named} as the column names say ({sources})")
    return notes


def _choice(canonical: str, name: str, spellings: Mapping[str, Spelling | None]) -> str:
    """``ax=acc_x,ay=acc_y,az=acc_z``: the mapping that reads ``name``'s whole triad."""
    triad = next((axes for axes in TRIADS.values() if canonical in axes), None)
    spelled = spellings.get(name)
    if triad is None or spelled is None:
        return f"{canonical}={shown(name)}"
    siblings = {s.canonical: n for n, s in spellings.items()
                if s is not None and s.stem == spelled.stem}
    if all(axis in siblings for axis in triad):
        return ",".join(f"{axis}={shown(siblings[axis])}" for axis in triad)
    return f"{canonical}={shown(name)}"


def _triad_units(mapped: ColumnMap, spellings: Mapping[str, Spelling | None],
                 notes: list[str]) -> dict[str, str]:
    """Triad -> the raw unit its column names agree on; a note for each one read."""
    units = {}
    for triad in mapped.triads:
        sources = [mapped.found[c] for c in TRIADS[triad]]
        stated = [(s.unit if (s := spellings.get(n)) is not None and s.canonical in TRIADS[triad]
                   else unit_in(n, triad)) for n in sources]
        if all(unit is None for unit in stated):
            continue
        if len(set(stated)) > 1:
            notes.append(f"the {triad} columns {_and(sources)} state different units: their "
                         "names are not used for the unit")
            continue
        units[triad] = str(stated[0])
    return units


def _unread(names: list[str], numeric: Sequence[bool], mapped: ColumnMap,
            bare: str | None) -> list[str]:
    """One note naming the numeric columns no canonical name reads, and how to read them."""
    # An axis of an incomplete triad is not read either.
    used = {mapped.found[c] for c in mapped.found
            if c == "t" or any(c in TRIADS[triad] for triad in mapped.triads)}
    unread = [name for name, number in zip(names, numeric, strict=False)
              if number and name not in used]
    if not unread:
        return []
    missing = [triad for triad in TRIADS if triad not in mapped.triads]
    text = (f"column{'s' if len(unread) > 1 else ''} not read: {shown_names(unread, 8)}")
    group = triad_like(unread)
    partial = [(triad, [c for c in TRIADS[triad] if c in mapped.found]) for triad in missing]
    partial = [(triad, axes) for triad, axes in partial if axes]
    if partial:
        triad, axes = partial[0]
        text += (f" ({_and([mapped.found[a] for a in axes])} read as {', '.join(axes)}, but no "
                 f"column reads as {', '.join(c for c in TRIADS[triad] if c not in axes)}: "
                 f"map the {triad} with {option('columns')} "
                 f"{','.join(f'{c}=NAME' for c in TRIADS[triad])})")
    elif group and missing:
        text += triad_hint(group, missing[0], "a triad")
    elif missing or "t" not in mapped.found:
        target = "t" if "t" not in mapped.found else TRIADS[missing[0]][0]
        text += (f" (to read one, map it with {option('columns')}, such as "
                 f"{target}={shown(unread[0])})")
    return [text]


def triad_like(names: Sequence[str]) -> list[str]:
    """Find three names that differ only in a final x, y, z (``foo_x, foo_y, foo_z``).

    Parameters
    ----------
    names : sequence of str
        A file's column names.

    Returns
    -------
    list of str
        The first such three, in x, y, z order; [] when there are none.
    """
    stems: dict[str, dict[str, str]] = {}
    for name in names:
        if len(name) > MAX_NAME_CHARS:
            continue
        match = _AXIS_LAST.fullmatch(name)
        if match is None:
            continue
        key = (match["stem"] + "?" + (match["rest"] or "")).lower()
        stems.setdefault(key, {}).setdefault(match["axis"].lower(), name)
    for axes in stems.values():
        if len(axes) == 3:
            return [axes[a] for a in "xyz"]
    return []


def triad_hint(group: Sequence[str], triad: str, what: str = "one") -> str:
    """Suggest how to read a group of names that looks like a triad.

    Parameters
    ----------
    group : sequence of str
        What :func:`triad_like` found.
    triad : str
        The triad the message is about (``"accel"``).
    what : str, optional
        How the message counts it (``"one"``).

    Returns
    -------
    str
        `` (foo_x, foo_y, foo_z look like one: --columns ax=foo_x,... reads it as the
        accel)``; '' for an empty group.
    """
    if not group:
        return ""
    mapping = ",".join(f"{axis}={shown(name)}"
                       for axis, name in zip(TRIADS[triad], group, strict=True))
    return (f" ({', '.join(map(shown, group))} look like {what}: {option('columns')} {mapping} "
            f"reads it as the {triad})")
