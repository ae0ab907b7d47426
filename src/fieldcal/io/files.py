"""Safe output: never over an input, never half-written; and the progress line on stderr."""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO, TextIO, TypeVar

from fieldcal import interrupts
from fieldcal.errors import InputError, option

T = TypeVar("T")


def open_text(path: Path) -> TextIO:
    """Open a UTF-8 text file for reading (a byte-order mark is dropped); typed errors."""
    return _opened(path, lambda: open(path, encoding="utf-8-sig", newline=""))


def open_bytes(path: Path) -> BinaryIO:
    """Open a file for reading bytes; typed errors."""
    return _opened(path, lambda: open(path, "rb"))


def missing(path: Path) -> InputError:
    """Word the error for an input that does not exist (or is a link to nothing, or a loop).

    Parameters
    ----------
    path : Path
        The input as the user named it.

    Returns
    -------
    InputError
        To be raised by the caller.
    """
    if os.path.lexists(path):
        return InputError(f"{path} is a symbolic link to nothing or a link loop: check the "
                          "path.")
    return InputError(f"{path} does not exist: check the path.")


def _opened(path: Path, opener: Callable[[], T]) -> T:
    try:
        return opener()
    except FileNotFoundError as err:
        raise InputError(f"{path} does not exist: check the path.") from err
    except IsADirectoryError as err:
        raise InputError(f"{path} is a folder, not a file.") from err
    except OSError as err:
        raise InputError(f"Could not read {path}: {err.strerror or err}.") from err


#: Longest file name (bytes) where the file system does not say (Linux, macOS, Windows: 255).
NAME_MAX = 255

#: Where a path names a device or a process's own stream (/dev/stdout -> /proc/self/fd/1).
_STREAMS = (Path("/dev"), Path("/proc"))

_KINDS = ((stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
          (stat.S_ISFIFO, "FIFO"), (stat.S_ISSOCK, "socket"))


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):  # no pathconf (Windows), or no such folder
        return NAME_MAX


def _resolved(path: Path) -> Path | None:
    """``path`` with its symbolic links followed; None for a loop (or an unreadable link)."""
    try:
        return path.resolve()
    except (OSError, RuntimeError):  # RuntimeError: Python 3.11's "Symlink loop from ..."
        return None


def _a_stream(output: Path) -> bool:
    """Tell whether ``output``, or a link on the way to its file, lies in /dev or /proc.

    That is where /dev/stdout leads, on to a pipe, a terminal or even a regular file.
    """
    current = Path(os.path.realpath(output.absolute().parent)) / output.name
    for _ in range(40):  # the kernel's own limit of links followed
        if any(current.is_relative_to(root) for root in _STREAMS):
            return True
        try:
            target = Path(os.readlink(current))
        except OSError:  # not a link (or none there yet)
            return False
        current = Path(os.path.realpath((current.parent / target).parent)) / target.name
    return False


def check_output(output: Path, *inputs: Path, stdout: bool = False) -> Path:
    """Refuse an output path fieldcal cannot write safely.

    Refused: an input, a name too long for the file system, a symbolic link loop, a missing
    or read-only folder, a folder, or a file that is not a regular one (a device, a FIFO:
    replacing /dev/null would break the system, and writing into a FIFO is not atomic).

    Parameters
    ----------
    output : Path
        The path to write.
    *inputs : Path
        The command's inputs, never written over.
    stdout : bool, optional
        The command prints to stdout without -o, and the message says so.

    Returns
    -------
    Path
        ``output``, unchanged.

    Raises
    ------
    InputError
        Saying why ``output`` cannot be written and what to do instead.
    """
    resolved = _resolved(output)
    if resolved is None:
        raise InputError(f"{output} is a symbolic link loop: choose another output path.")
    name = os.fsencode(output.name)
    if len(name) > _name_max(resolved.parent):
        raise InputError(f"The output name {output.name[:40]}... is {len(name)} bytes long, "
                         f"over the {_name_max(resolved.parent)} its file system allows: "
                         "choose a shorter name.")
    for source in inputs:
        origin = _resolved(source)
        if origin is not None and (resolved == origin or (
                output.exists() and source.exists() and os.path.samefile(output, source))):
            raise InputError(f"The output {output} is the input file: choose another path "
                             "(fieldcal never writes over its input).")
    parent = resolved.parent
    if not parent.is_dir():
        raise InputError(f"The folder {parent} of the output {output} does not exist: create it "
                         "or choose another path.")
    try:
        mode: int | None = os.stat(output).st_mode
    except FileNotFoundError:
        mode = None  # new, or a link to nothing
    except OSError as err:
        raise InputError(f"Could not check the output {output}: {err.strerror or err}.") from err
    if mode is not None and stat.S_ISDIR(mode):
        raise InputError(f"The output {output} is a folder: give a file name.")
    if mode is not None and not stat.S_ISREG(mode):
        kind = next((what for test, what in _KINDS if test(mode)), "special file")
        raise InputError(f"The output {output} is not a regular file (a {kind}): fieldcal "
                         "replaces regular files only; use a regular file path"
                         + (", or omit -o to print to stdout." if stdout else "."))
    if _a_stream(output):
        # /dev/stdout, /dev/fd/N: a stream of this process, even when it is a regular file.
        raise InputError(f"The output {output} is not a regular file (a device or a stream of "
                         "this process): fieldcal replaces regular files only; use a regular "
                         "file path" + (", or omit -o to print to stdout." if stdout else "."))
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"Could not write {output}: its folder {parent} is not writable "
                         "(read-only or not yours): choose another output path.")
    return output


def _temporary(output: Path, claimed: list[str]) -> int:
    """Create a temporary file next to ``output`` (same file system: the rename is atomic).

    Its name goes into ``claimed`` before the file is made, so that an interrupt landing in
    between still finds it to remove. Its name is the output's, shortened so that the whole
    fits the file system's limit: an output name of up to that limit must stay writable.
    os.open with O_EXCL rather than tempfile.mkstemp: tempfile costs ~4 ms of start-up.
    """
    folder = _resolved(output)
    folder = (folder if folder is not None else output.absolute()).parent
    room = _name_max(folder)
    for attempt in range(100):
        tail = f".{os.getpid()}.{attempt}.tmp".encode()
        name = b"." + os.fsencode(output.name)[:room - len(tail) - 1] + tail
        claimed.append(str(folder / os.fsdecode(name)))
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
    """Give the temporary file the permissions of the file it replaces."""
    if output.exists():
        os.chmod(temporary, output.stat().st_mode & 0o7777)


def write_atomic(output: Path, data: str | bytes, *, replace: bool = True) -> None:
    """Write text (UTF-8) or bytes to a temporary file next to ``output``, then move it there.

    Parameters
    ----------
    output : Path
        The file to write.
    data : str or bytes
        The whole content; text is written as UTF-8.
    replace : bool, optional
        False never replaces a file, even one that appears while writing.

    Raises
    ------
    InputError
        The file cannot be written, or exists and ``replace`` is False.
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


def _appeared(output: Path) -> str:
    return (f"{output} already exists (it appeared while fieldcal wrote it): choose another "
            f"output path or pass {option('overwrite')}.")


class AtomicWriter:
    """Context manager for streamed output: a temporary file moved into place on success only.

    ``stream`` takes UTF-8 text, or bytes when ``binary``. ``replace=False`` refuses an
    ``output`` that exists when the file is complete (another process may have created it
    meanwhile). On an exception, including KeyboardInterrupt and the SIGTERM exception of
    fieldcal.interrupts, the temporary file is removed; after a signal whose exception was
    lost on the way, the file is not put in place either.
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
            if kind is None:
                interrupts.check()
                with interrupts.Held():
                    if self.replace:
                        _keep_mode(self.output, self.temporary)
                        os.replace(self.temporary, self.output)
                    else:
                        _place_new(self.temporary, self.output)
                    interrupts.written.append(str(self.output))
        except FileExistsError as err:
            Path(self.temporary).unlink(missing_ok=True)
            raise InputError(_appeared(self.output)) from err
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


class Outputs:
    """Every file one command writes, under the one rule of the README ("Outputs").

    The files are checked together before any work, written to temporary files, and put in
    place together at the end, or none of them.

    An output may not be an input, nor another output of the run (:meth:`add`), nor anything
    :func:`check_output` refuses; an existing one is replaced only with ``overwrite``. Used
    as a context manager: on success the files written (:meth:`write`, :meth:`open`) are put
    in place (:meth:`commit`); on any exception, a signal included, they are removed and no
    earlier file is touched.

    Parameters
    ----------
    inputs : iterable of Path, optional
        The command's inputs, never written over.
    overwrite : bool
        Whether an existing output may be replaced.
    """

    def __init__(self, inputs: Iterable[Path] = (), *, overwrite: bool) -> None:
        self.inputs = list(inputs)
        self.overwrite = overwrite
        self.roles: dict[Path, str] = {}
        self.staged: dict[Path, str] = {}  # output -> its complete temporary file

    def add(self, path: Path, role: str = "-o", *, stdout: bool = False) -> Path:
        """Check ``path`` as an output of the command and register it.

        Parameters
        ----------
        path : Path
            The output.
        role : str, optional
            The option that names it, for messages (``-o``, ``--report``).
        stdout : bool, optional
            The command prints to stdout without -o.

        Returns
        -------
        Path
            ``path``, unchanged.

        Raises
        ------
        InputError
            :func:`check_output` refuses it, another output has the same path, or it exists
            without ``overwrite``.
        """
        check_output(path, *self.inputs, stdout=stdout)
        resolved = _resolved(path)
        for other, other_role in self.roles.items():
            if resolved == _resolved(other):
                raise InputError(f"{path} is named twice as an output ({other_role} and "
                                 f"{role}): give each output its own path.")
        if not self.overwrite and os.path.lexists(path):
            raise InputError(f"{path} already exists: choose another output path or pass "
                             f"{option('overwrite')}.")
        self.roles[path] = role
        return path

    def write(self, path: Path, data: str | bytes) -> None:
        """Write the whole of ``path``'s content (text as UTF-8) to its temporary file."""
        with self.open(path, binary=isinstance(data, bytes)) as stream:
            stream.write(data)

    @contextlib.contextmanager
    def open(self, path: Path, *, binary: bool = False) -> Iterator[IO[Any]]:
        """Open a stream to ``path``'s temporary file (text as UTF-8, or bytes).

        The file is complete (flushed and synced) when the ``with`` block ends.

        Parameters
        ----------
        path : Path
            An output registered with :meth:`add`.
        binary : bool, optional
            Bytes rather than text.

        Yields
        ------
        IO
            The stream to write.
        """
        if path not in self.roles:
            raise ValueError(f"{path} was not added as an output")
        claimed: list[str] = []
        try:
            handle = _temporary(path, claimed)
            with (os.fdopen(handle, "wb") if binary
                  else os.fdopen(handle, "w", encoding="utf-8", newline="")) as stream:
                yield stream
                stream.flush()
                os.fsync(stream.fileno())
            self.staged[path] = claimed[0]
        except OSError as err:
            _remove(claimed)
            raise InputError(f"Could not write {path}: {err.strerror or err}.") from err
        except BaseException:
            _remove(claimed)
            raise

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, kind: object, value: object, trace: object) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()

    def commit(self) -> None:
        """Put every file written in place, or none.

        None is placed when a signal came (even one whose exception was lost) or when one of
        them cannot be placed.
        """
        try:
            interrupts.check()
        except BaseException:
            self.discard()
            raise
        done: list[Path] = []
        # A signal now waits until every file is in place: the set is the new one, whole.
        with interrupts.Held():
            try:
                for path, temporary in self.staged.items():
                    if self.overwrite:
                        _keep_mode(path, temporary)
                        os.replace(temporary, path)
                    else:
                        _place_new(temporary, path)
                    done.append(path)
            except OSError as err:
                if not self.overwrite:  # the ones placed were new: undone, none is left
                    for path in done:
                        path.unlink(missing_ok=True)
                self.discard()
                raise InputError(_appeared(path) if isinstance(err, FileExistsError) else
                                 f"Could not write {path}: {err.strerror or err}.") from err
            self.staged.clear()
            interrupts.written.extend(map(str, done))

    def discard(self) -> None:
        """Remove the temporary files written so far."""
        _remove(list(self.staged.values()))
        self.staged.clear()


def _remove(names: list[str]) -> None:
    for name in names:
        Path(name).unlink(missing_ok=True)


class Progress:
    """Rows done, redrawn on one stderr line at most every ``PERIOD_S``.

    Parameters
    ----------
    total : int or None
        The number of rows, when known.
    label : str, optional
        What is done: ``apply``; ``read`` for calibrate and report.
    """

    PERIOD_S = 0.2

    def __init__(self, total: int | None, label: str = "apply") -> None:
        self.total, self.label = total, label
        self.started = self.shown = time.monotonic()

    def show(self, rows: int) -> None:
        """Redraw the line for ``rows`` rows done, unless it was drawn less than PERIOD_S ago."""
        now = time.monotonic()
        if now - self.shown < self.PERIOD_S:
            return
        self.shown = now
        rate = rows / max(now - self.started, 1e-9)
        of = f" of {self.total} ({100 * rows / self.total:.0f}%)" if self.total else ""
        sys.stderr.write(f"\r{self.label:<9} {rows} rows{of}, {rate:,.0f} rows/s ")
        sys.stderr.flush()

    def end(self) -> None:
        """End the line, when one was drawn."""
        if self.shown > self.started:
            sys.stderr.write("\n")
            sys.stderr.flush()
