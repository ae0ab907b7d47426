"""Safe output: never over an input, never half-written."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from fieldcal.errors import InputError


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


def _temporary(output: Path) -> tuple[int, str]:
    """A new temporary file next to ``output`` (same file system, so the rename is atomic)."""
    try:
        return tempfile.mkstemp(dir=output.resolve().parent, prefix=f".{output.name}.")
    except OSError as err:
        raise InputError(f"Could not write {output} (cannot create a file in its folder: "
                         f"{err.strerror or err}): choose another output path.") from err


def write_atomic(output: Path, text: str) -> None:
    """Write text to a temporary file next to ``output``, then rename it over ``output``."""
    handle, temporary = _temporary(output)
    try:
        with os.fdopen(handle, "w", encoding="utf-8", newline="") as stream:
            stream.write(text)
        os.replace(temporary, output)
    except OSError as err:
        Path(temporary).unlink(missing_ok=True)
        raise InputError(f"Could not write {output}: {err.strerror or err}.") from err


class AtomicWriter:
    """Context manager for streamed output: a temporary file renamed on success only."""

    def __init__(self, output: Path) -> None:
        self.output = output
        handle, self.temporary = _temporary(output)
        self.stream = os.fdopen(handle, "w", encoding="utf-8", newline="")

    def __enter__(self) -> AtomicWriter:
        return self

    def __exit__(self, kind: object, value: object, trace: object) -> None:
        try:
            self.stream.close()
            if kind is None:
                os.replace(self.temporary, self.output)
        except OSError as err:
            Path(self.temporary).unlink(missing_ok=True)
            raise InputError(f"Could not write {self.output}: {err.strerror or err}.") from err
        if kind is not None:
            Path(self.temporary).unlink(missing_ok=True)
            if isinstance(value, OSError):
                raise InputError(f"Could not write {self.output}: "
                                 f"{value.strerror or value}.") from value


def check_new(output: Path) -> Path:
    """Refuse to replace an existing file (a user's data) unless asked to."""
    if output.exists():
        raise InputError(f"{output} already exists: choose another output path or pass "
                         "--overwrite.")
    return output
