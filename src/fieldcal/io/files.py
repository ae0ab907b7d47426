"""Safe output: never over an input, never half-written; and the progress line on stderr."""

from __future__ import annotations

import errno
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, BinaryIO, TextIO, TypeVar

from fieldcal.errors import InputError, option

T = TypeVar("T")


def open_text(path: Path) -> TextIO:
    """Open a UTF-8 text file for reading (a byte-order mark is dropped); typed errors."""
    return _opened(path, lambda: open(path, encoding="utf-8-sig", newline=""))


def open_bytes(path: Path) -> BinaryIO:
    """Open a file for reading bytes; typed errors."""
    return _opened(path, lambda: open(path, "rb"))


def _opened(path: Path, opener: Callable[[], T]) -> T:
    try:
        return opener()
    except FileNotFoundError as err:
        raise InputError(f"{path} does not exist: check the path.") from err
    except IsADirectoryError as err:
        raise InputError(f"{path} is a folder, not a file.") from err
    except OSError as err:
        raise InputError(f"Could not read {path}: {err.strerror or err}.") from err


def check_output(output: Path, *inputs: Path) -> Path:
    """Refuse an output path that is an input or lies in a missing folder."""
    for source in inputs:
        if output.resolve() == source.resolve() or (
                output.exists() and source.exists() and os.path.samefile(output, source)):
            raise InputError(f"The output {output} is the input file: choose another path "
                             "(fieldcal never writes over its input).")
    parent = output.resolve().parent
    if not parent.is_dir():
        raise InputError(f"The folder {parent} of the output {output} does not exist: create it "
                         "or choose another path.")
    if output.is_dir():
        raise InputError(f"The output {output} is a folder: give a file name.")
    return output


def _temporary(output: Path, claimed: list[str]) -> int:
    """A new temporary file next to ``output`` (same file system, so the rename is atomic).

    Its name goes into ``claimed`` before the file is made, so that an interrupt landing in
    between still finds it to remove. os.open with O_EXCL rather than tempfile.mkstemp:
    tempfile costs ~4 ms of start-up.
    """
    folder = output.resolve().parent
    for attempt in range(100):
        claimed.append(str(folder / f".{output.name}.{os.getpid()}.{attempt}.tmp"))
        try:
            return os.open(claimed[-1], os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            claimed.pop()
        except OSError as err:
            claimed.pop()
            raise InputError(f"Could not write {output} (cannot create a file in its folder: "
                             f"{err.strerror or err}): choose another output path.") from err
    raise InputError(f"Could not write {output}: too many stale temporary files next to it.")


def _keep_mode(output: Path, temporary: str) -> None:
    """A replaced file keeps its permissions."""
    if output.exists():
        os.chmod(temporary, output.stat().st_mode & 0o7777)


def write_atomic(output: Path, data: str | bytes, *, replace: bool = True) -> None:
    """Write text (UTF-8) or bytes to a temporary file next to ``output``, then move it to
    ``output``.

    ``replace=False`` never replaces a file, even one that appears while writing.
    """
    with AtomicWriter(output, replace=replace, binary=isinstance(data, bytes)) as writer:
        writer.stream.write(data)


def _place_new(temporary: str, output: Path) -> None:
    """Move a finished file to ``output`` unless that exists, with no check-then-act race."""
    try:
        os.link(temporary, output)  # FileExistsError when output exists, atomically
    except FileExistsError:
        raise
    except OSError as err:
        if err.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise
        # No hard links on this file system (FAT, some shares): claim the name, then fill it.
        os.close(os.open(output, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        try:
            os.replace(temporary, output)
        except BaseException:
            output.unlink(missing_ok=True)
            raise
    else:
        os.unlink(temporary)


class AtomicWriter:
    """Context manager for streamed output: a temporary file moved into place on success only.

    ``stream`` takes UTF-8 text, or bytes when ``binary``. ``replace=False`` refuses an
    ``output`` that exists when the file is complete (another process may have created it
    meanwhile). On an exception, including KeyboardInterrupt and the SIGTERM exception of
    fieldcal.cli, the temporary file is removed.
    """

    stream: IO[Any]

    def __init__(self, output: Path, *, replace: bool = True, binary: bool = False) -> None:
        self.output = output
        self.replace = replace
        self.binary = binary

    def __enter__(self) -> AtomicWriter:
        # Made here, not in __init__: an interrupt between __init__ and the with-block would
        # leave the file behind. Any thread may take a signal, so holding it off is no answer.
        claimed: list[str] = []
        try:
            handle = _temporary(self.output, claimed)
            self.temporary = claimed[0]
            self.stream = (os.fdopen(handle, "wb") if self.binary
                           else os.fdopen(handle, "w", encoding="utf-8", newline=""))
        except BaseException:
            for name in claimed:
                Path(name).unlink(missing_ok=True)
            raise
        return self

    def __exit__(self, kind: object, value: object, trace: object) -> None:
        try:
            if kind is None:
                self.stream.flush()
                os.fsync(self.stream.fileno())
            self.stream.close()
            if kind is None and self.replace:
                _keep_mode(self.output, self.temporary)
                os.replace(self.temporary, self.output)
            elif kind is None:
                _place_new(self.temporary, self.output)
        except FileExistsError as err:
            Path(self.temporary).unlink(missing_ok=True)
            raise InputError(f"{self.output} already exists (it appeared while fieldcal wrote "
                             "it): choose another output path or pass "
                             f"{option('overwrite')}.") from err
        except OSError as err:
            Path(self.temporary).unlink(missing_ok=True)
            raise InputError(f"Could not write {self.output}: {err.strerror or err}.") from err
        except BaseException:
            Path(self.temporary).unlink(missing_ok=True)
            raise
        if kind is not None:
            Path(self.temporary).unlink(missing_ok=True)
            if isinstance(value, OSError):
                raise InputError(f"Could not write {self.output}: "
                                 f"{value.strerror or value}.") from value


def check_new(output: Path) -> Path:
    """Refuse to replace an existing file (a user's data) unless asked to."""
    if output.exists():
        raise InputError(f"{output} already exists: choose another output path or pass "
                         f"{option('overwrite')}.")
    return output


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
