"""Counts in messages: a number and its noun agreeing ("1 pose", "2 poses")."""

from __future__ import annotations

__all__ = ["count"]


def count(n: int, plural: str) -> str:
    """Write ``n`` and its noun, singular for 1.

    Parameters
    ----------
    n : int
        The count.
    plural : str
        The noun's English plural (``poses``, ``stretches``).

    Returns
    -------
    str
        ``"1 pose"``, ``"0 poses"``, ...

    Examples
    --------
    >>> count(1, "poses"), count(0, "poses"), count(1, "stretches"), count(3, "stretches")
    ('1 pose', '0 poses', '1 stretch', '3 stretches')
    """
    if n != 1:
        return f"{n} {plural}"
    for ending in ("ches", "shes", "sses", "xes"):
        if plural.endswith(ending):
            return f"{n} {plural[:-2]}"
    return f"{n} {plural[:-1] if plural.endswith('s') else plural}"
