"""SIGINT and SIGTERM in the command: every one is recorded, the first raised as Interrupted.

The command (``fieldcal.__main__``, ``fieldcal.cli.run``) installs :func:`on_signal` for both
signals. A signal must always end the run with exit 2 and leave the previous outputs intact,
even when the exception it raises is lost on the way (a library's ``except BaseException``, a
finaliser, which Python cannot raise from, or a third-party reader that takes the signal for
itself): so the signal is also recorded in :data:`received`, fieldcal.io.files puts no output
in place once a signal has come (:func:`check`), and the command exits 2 when :data:`received`
holds one, whatever the run returned.

The command installs the handlers before anything else, so this module imports nothing but
the interpreter's built-in ``_signal`` (``signal`` and ``typing`` cost tens of milliseconds of
start-up, during which a signal would still find Python's own handlers).
"""

from __future__ import annotations

import _signal

TYPE_CHECKING = False  # typing's own costs start-up time; mypy reads this name as True
if TYPE_CHECKING:
    from types import FrameType
    from typing import Any

#: The signals the command handles, and their names.
SIGNALS = {_signal.SIGINT: "SIGINT", _signal.SIGTERM: "SIGTERM"}

#: Every signal received since the handlers were installed, in order.
received: list[int] = []

#: The outputs put in place during this run (fieldcal.io.files adds them): what an interrupt
#: after that says it left complete.
written: list[str] = []


class Interrupted(BaseException):
    """SIGINT or SIGTERM stopped the run.

    A BaseException, so that no ``except Exception`` on the way swallows it, and not a
    KeyboardInterrupt, which click turns into its own "Aborted!". fieldcal's cleanups
    (temporary outputs removed) are written for any exception.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def on_signal(signum: int, frame: FrameType | None) -> None:
    """Record the signal; raise Interrupted for the first only, and not while held.

    A second signal (a second Ctrl-C) cannot break off the cleanup the first started; under
    :class:`Held` the exception comes when that ends.

    Parameters
    ----------
    signum : int
        The signal's number (SIGINT, SIGTERM).
    frame : FrameType or None
        The frame the signal interrupted (unused; the handler's signature).

    Raises
    ------
    Interrupted
        For the first signal received, unless held.
    """
    received.append(signum)
    if len(received) == 1 and not _held:
        raise Interrupted(signum)


def install() -> dict[int, Any] | None:
    """Install :func:`on_signal` for SIGINT and SIGTERM.

    A signal the process was started with ignored stays ignored: a shell's background job
    (``fieldcal ... &``, nohup) is not meant to stop at the terminal's Ctrl-C.

    Returns
    -------
    dict of int to handler, or None
        The handlers it replaced, by signal number, for :func:`restore`; None outside the
        main thread, where Python allows no handler (the signals are not ours there).
    """
    previous: dict[int, Any] = {}
    try:
        for signum in SIGNALS:
            if _signal.getsignal(signum) != _signal.SIG_IGN:
                previous[signum] = _signal.signal(signum, on_signal)
    except ValueError:
        restore(previous)
        return None
    return previous


def restore(previous: dict[int, Any] | None) -> None:
    """Put back the handlers :func:`install` replaced.

    Parameters
    ----------
    previous : dict of int to handler, or None
        What :func:`install` returned; None restores nothing.
    """
    for signum, handler in (previous or {}).items():
        _signal.signal(signum, _signal.SIG_DFL if handler is None else handler)


def installed() -> bool:
    """Whether :func:`on_signal` handles SIGTERM (the command is running in this process)."""
    return _signal.getsignal(_signal.SIGTERM) is on_signal


def hold() -> None:
    """From now on a signal is only recorded (the command's last moments: its exit status)."""
    _held.append(Held())


def line(signum: int) -> str:
    """Word the one stderr line of an interrupted run.

    Parameters
    ----------
    signum : int
        The signal that interrupted it.

    Returns
    -------
    str
        ``error: interrupted (SIGINT) ...``, naming the outputs already complete.
    """
    name = SIGNALS.get(signum, f"signal {signum}")
    if written:
        done = ", ".join(dict.fromkeys(written))
        return f"error: interrupted ({name}) after writing {done}: those are complete"
    return f"error: interrupted ({name}): no output was written"


def check() -> None:
    """Raise Interrupted when a signal was received (its exception may have been lost)."""
    if received:
        raise Interrupted(received[0])


class Held:
    """Context manager under which a signal is recorded but not raised.

    Outputs are put in place whole, and the command's last moments are not cut short. On
    exit, a signal that came meanwhile is raised, unless an exception is already on its way.

    A flag, not ``pthread_sigmask``: the kernel may hand a blocked signal to another thread
    (pyarrow's, BLAS's), whose C handler then still runs the Python one in the main thread.
    """

    def __enter__(self) -> Held:
        self.before = len(received)
        _held.append(self)
        return self

    def __exit__(self, kind: object, value: object, trace: object) -> None:
        _held.remove(self)
        if kind is None and len(received) > self.before:
            raise Interrupted(received[-1])


_held: list[Held] = []
