"""Typed errors and warnings of fieldcal.

Every user-facing failure is one of these; ``fieldcal.cli`` maps them to the exit codes of
the README in one place (2: unusable input or arguments, 3: usable input, calibration refused).

A message that suggests an option names it with :func:`option`, so that each interface says
it in its own words: the command line as ``--force``, the Python API as ``force=True``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

#: How the Python API spells each option a message may suggest (the CLI has its own table).
API_OPTIONS = {
    "force": "force=True",
    "model": "kind='bias-scale'",
    "accel_units": "units={'accel': ...}",
    "gyro_units": "units={'gyro': ...}",
    "mag_units": "units={'mag': ...}",
    "columns": "columns={...}",
    "rate": "rate_hz=...",
    "window": "settings=DetectorSettings(window_s=...)",
    "min_pose": "settings=DetectorSettings(min_pose_s=...)",
    "accel_noise": "settings=DetectorSettings(accel_noise=...)",
    "intervals": "intervals=[...]",
    "points": "points=True",
    "gravity": "gravity=...",
    "latitude": "latitude=...",
    "altitude": "altitude=...",
    "overwrite": "overwrite=True",
    "sensors": "sensors=(...)",
    "field": "field=...", "longitude": "longitude=...", "date": "date=...",
    "topic": "topic=...", "instance": "instance=...", "rate_table": "rate_table=...",
    "gyro_file": "joined={'gyro': ...}", "mag_file": "joined={'mag': ...}",
}

_MARK = "\x1f"
_MARKED = re.compile(_MARK + r"(\w+)" + _MARK)


def option(name: str) -> str:
    """Mark option ``name`` inside a message, to be spelled by each interface.

    Parameters
    ----------
    name : str
        A key of :data:`API_OPTIONS` (``"force"``, ``"rate"``, ...).

    Returns
    -------
    str
        A placeholder that :func:`render` replaces with the interface's spelling.

    Raises
    ------
    ValueError
        When ``name`` is not a key of :data:`API_OPTIONS` (a bug, not a user error).
    """
    if name not in API_OPTIONS:
        raise ValueError(f"Unknown option {name!r}.")
    return f"{_MARK}{name}{_MARK}"


def render(text: str, names: Mapping[str, str] = API_OPTIONS) -> str:
    """Spell the option placeholders of ``text`` as ``names`` spells them.

    Parameters
    ----------
    text : str
        A message holding placeholders made by :func:`option`.
    names : Mapping of str to str, optional
        Option name -> its spelling; the Python API's (:data:`API_OPTIONS`) by default. An
        option missing from it is written as its bare name.

    Returns
    -------
    str
        ``text`` with every placeholder replaced.
    """
    return _MARKED.sub(lambda match: names.get(match[1], match[1]), text)


#: Longest part of a message quoted from another library's error (:func:`detail`), characters.
DETAIL_CHARS = 200


def printable(text: str) -> str:
    r"""Escape what a terminal would act on or hide, so that a message stays one line.

    Parameters
    ----------
    text : str
        Any text, such as a name or value read from a file.

    Returns
    -------
    str
        ``text`` with each character that is not printable (control characters, line breaks,
        NUL...) written as its escape (``\x00``, ``\n``); ``text`` itself when all are.
    """
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def detail(err: BaseException, limit: int = DETAIL_CHARS) -> str:
    """Quote another library's error in a message of fieldcal's own.

    pyarrow's thrift errors quote raw bytes of the file, and some errors run to kilobytes:
    only the first line is kept, escaped by :func:`printable` and shortened.

    Parameters
    ----------
    err : BaseException
        The error caught at the boundary.
    limit : int, optional
        Most characters kept; longer text ends in ``...``.

    Returns
    -------
    str
        The first line of ``err``'s message (its type's name when it has none), without a
        final period.
    """
    text = re.split(r"[\r\n]", str(err).strip())[0].strip().rstrip(".")
    text = printable(text or type(err).__name__)
    return text if len(text) <= limit else text[:limit] + "..."


#: Where a message of fieldcal's own goes on in an indented line (one reason per triad): the
#: only line break kept; any other is escaped, so a file's text cannot begin a line of its own.
CONTINUATION = "\n  "


def _lines(text: str) -> str:
    return CONTINUATION.join(printable(part) for part in text.split(CONTINUATION))


class _Rendered:
    """Messages with option placeholders, shown in the Python API's spelling by default."""

    def __str__(self) -> str:
        return _lines(render(super().__str__()))

    def render(self, names: Mapping[str, str]) -> str:
        """Spell the message's options as ``names`` spells them (the CLI's flags).

        Parameters
        ----------
        names : Mapping of str to str
            Option name -> its spelling.

        Returns
        -------
        str
            The message, printable whatever a file or another library put into it: one
            line, or indented lines that go on (:data:`CONTINUATION`).
        """
        return _lines(render(super().__str__(), names))


class FieldcalError(_Rendered, Exception):
    """Base of every error fieldcal raises on purpose."""


class InputError(FieldcalError):
    """The input cannot be used: missing file, bad arguments, impossible values."""


class FormatError(InputError):
    """A file exists but its content is not in a readable layout."""


class InsufficientDataError(FieldcalError):
    """The input is readable but cannot support a calibration (too few or badly spread poses)."""


class FitError(FieldcalError):
    """The fit failed: the data are not consistent with an ellipsoid (not positive definite)."""


class SchemaViolation(ValueError):  # noqa: N818 - the generated validator's name for it
    """A document breaks the calibration file's JSON Schema (from calibration/_schema_v1.py)."""

    def __init__(self, message: str, value: object = None, name: str | None = None,
                 rule: str | None = None) -> None:
        super().__init__(message)
        self.message, self.value, self.name, self.rule = message, value, name, rule


class FieldcalWarning(_Rendered, UserWarning):
    """A calibration was produced but is weak (marginal coverage, dropped poses...)."""
