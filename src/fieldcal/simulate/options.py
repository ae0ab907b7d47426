"""How ``fieldcal simulate`` takes the fields of :class:`~fieldcal.simulate.SimConfig`.

Each field the command sets carries an :class:`Option` in its metadata (key ``"option"``): its
flag, help, range or choices. The command line builds its options from them, and its error
messages name them, so a field's option is written once, next to the field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, TypeVar

_T = TypeVar("_T")


@dataclass(frozen=True, kw_only=True)
class Option:
    """The command-line option of one configuration field.

    Parameters
    ----------
    flag : str
        The option as typed, ``"--hold"``.
    help : str or None
        Its help text.
    low, high : float or None
        The range of a number, both ends included unless ``low_open``; for ``count`` numbers,
        each within ±``high``. None: no bound (choices, switches).
    low_open : bool
        The low end is excluded (a duration or a rate > 0).
    integer : bool
        A whole number within [``low``, ``high``].
    choices : tuple of str or None
        The values a word option takes.
    count : int
        Greater than 0: that many numbers separated by commas, shown as ``metavar``.
    metavar : str or None
        How the help names the value.
    show_default : bool
        The help shows the field's default.
    stated : bool
        The help states the default itself: the option passes a value only when given, and
        the field keeps its own default otherwise.
    switch : object
        For a flag: the field's value when the flag is given (the field's default otherwise).
    implied_by : str or None
        The field is not an option of its own: it is True when the option of this other
        field is given (``point_set`` by ``--points``); ``flag`` names it in messages.
    """

    flag: str
    help: str | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    integer: bool = False
    choices: tuple[str, ...] | None = None
    count: int = 0
    metavar: str | None = None
    show_default: bool = False
    stated: bool = False
    switch: object = None
    implied_by: str | None = None


def option(default: _T, flag: str, help: str | None = None, **spec: Any) -> _T:  # noqa: A002
    """Declare a dataclass field with ``default``, set on the command line by ``flag``.

    :class:`Option` takes the other keywords.
    """
    return dataclasses.field(default=default,
                             metadata={"option": Option(flag=flag, help=help, **spec)})


def of(field: dataclasses.Field[Any]) -> Option | None:
    """Return the option of a dataclass field, or None when the command line does not set it."""
    found = field.metadata.get("option")
    return found if isinstance(found, Option) else None
