"""A progress line on stderr: rows done, and their rate (apply, and reading for calibrate and
report)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Rows done, redrawn on one stderr line at most every ``PERIOD_S``, after ``label``
    (``apply``; ``read`` for calibrate and report); of ``total`` when known."""

    PERIOD_S = 0.2

    def __init__(self, total: int | None, label: str = "apply") -> None:
        self.total, self.label = total, label
        self.started = self.shown = time.monotonic()

    def show(self, rows: int) -> None:
        now = time.monotonic()
        if now - self.shown < self.PERIOD_S:
            return
        self.shown = now
        rate = rows / max(now - self.started, 1e-9)
        of = f" of {self.total} ({100 * rows / self.total:.0f}%)" if self.total else ""
        sys.stderr.write(f"\r{self.label:<9} {rows} rows{of}, {rate:,.0f} rows/s ")
        sys.stderr.flush()

    def end(self) -> None:
        """Ends the line, when one was drawn."""
        if self.shown > self.started:
            sys.stderr.write("\n")
            sys.stderr.flush()
