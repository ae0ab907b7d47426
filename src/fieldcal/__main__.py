"""``python -m fieldcal``, and the ``fieldcal`` command's entry point (pyproject).

SIGINT and SIGTERM are fieldcal's from the first moment this module runs, before click,
numpy and the rest are imported, until the process ends: at every moment they end it with
exit 2 and one ``error: interrupted`` line, never a traceback and never a silent kill. Only
the interpreter's own start-up and this package's ``__init__`` come earlier.
"""

from __future__ import annotations

import os
import sys

from fieldcal import interrupts
from fieldcal.interrupts import Interrupted

TYPE_CHECKING = False  # typing costs start-up time before the handlers; mypy reads it as True
if TYPE_CHECKING:
    from collections.abc import Callable
    from typing import Any

#: Exit status of an interrupted run (fieldcal.cli.EXIT_UNUSABLE, which needs click).
_EXIT_INTERRUPTED = 2


def main() -> None:
    """Run the command with argv; exit with its status (never returns)."""
    status = _EXIT_INTERRUPTED
    # Before numpy loads OpenBLAS: its threads start and stop for every small product
    # ((N, 3) @ (3, 3)), 27 ms threaded against 0.46 ms on one thread at 10^5 rows, and
    # fieldcal has no product large enough to gain from them (bench/floors.py). A thread count
    # the user set stays; batch's workers inherit this one.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        try:
            interrupts.install()
            sys.unraisablehook = _unraisable(sys.unraisablehook)
            from fieldcal.cli import run

            status = run()
        finally:
            # Inside the try: a signal that lands before hold() takes effect is caught below.
            interrupts.hold()  # from here to the exit a signal is only recorded
        if interrupts.received and status != _EXIT_INTERRUPTED:
            # Recorded, not raised: during the last moments, or its exception was lost.
            sys.stderr.write(interrupts.line(interrupts.received[0]) + "\n")
            status = _EXIT_INTERRUPTED
    except (KeyboardInterrupt, Interrupted) as err:  # before run() handled it, or after
        interrupts.hold()
        sys.stderr.write(interrupts.line(getattr(err, "signum", 2)) + "\n")
        status = _EXIT_INTERRUPTED
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said there
            pass
    # Not sys.exit: the interpreter's shutdown runs Python code (atexit, finalisers), where a
    # signal could still kill the process or print a traceback after the status is settled.
    os._exit(status)


def _unraisable(default: Callable[[Any], object]) -> Callable[[Any], None]:
    """Wrap ``default`` so that an interrupt inside a finaliser is not printed.

    An interrupt raised inside a finaliser cannot propagate (Python prints it as
    "Exception ignored"): it is recorded (fieldcal.interrupts.received), and the run ends
    with exit 2 at its next check, so the message is left out.
    """

    def hook(unraisable: Any) -> None:
        if not isinstance(unraisable.exc_value, (KeyboardInterrupt, Interrupted)):
            default(unraisable)

    return hook


if __name__ == "__main__":
    main()
