"""The calibration file (docs/calibration-file.md; JSON, UTF-8) as documents, validated
against its JSON Schema on every write and read. The objects it stores are
:mod:`fieldcal.calibration`'s, whose ``Calibration.from_dict`` adds the checks a schema cannot
state (finite numbers, a usable correction): every reader goes through both.

A file is untrusted input: it is read only up to MAX_BYTES, and its JSON is parsed strictly
(no NaN or Infinity tokens, no number beyond a float's range, nesting errors typed), so that
no content makes a reader fail other than with a FormatError.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from fieldcal import __version__
from fieldcal.errors import FieldcalError, FormatError, InputError, SchemaViolation
from fieldcal.io.files import open_bytes, write_atomic

#: Newest layout version this fieldcal reads (the document's ``fieldcal`` key).
FORMAT_VERSION = 1

#: Largest calibration file read, bytes. A real one is a few kB (a few MB with 10⁴ poses);
#: the limit keeps a reader's memory (about 15× the file's size once parsed) bounded.
MAX_BYTES = 16 * 2**20

#: Longest integer literal read, digits: a float holds up to about 1.8e308, and Python refuses
#: to convert integers of more than 4300 digits at all.
MAX_DIGITS = 300


def schema() -> dict[str, Any]:
    """The JSON Schema of the calibration file (shipped in the package)."""
    from importlib import resources  # noqa: PLC0415 - not needed to validate

    text = resources.files("fieldcal").joinpath("schema/calibration-1.json").read_text("utf-8")
    return json.loads(text)


def validate(document: dict[str, Any]) -> None:
    """Raise FormatError when ``document`` breaks the schema or holds a non-finite number.

    Uses the validator generated from :func:`schema` by scripts/gen-schema-validator, so no
    schema is compiled at start-up. JSON has no NaN or infinity, and a schema's bounds let NaN
    through (every comparison with it is false): a document built in Python is checked here.
    """
    from fieldcal.io import _schema_v1  # noqa: PLC0415 - only files need it

    try:
        _schema_v1.validate(document)
    except SchemaViolation as err:
        raise FormatError(f"not a valid fieldcal calibration: {err.message}") from err
    bad = _non_finite(document)
    if bad is not None:
        raise FormatError(f"not a valid fieldcal calibration: {bad}, and every number must be "
                          "finite.")


def _non_finite(document: Any) -> str | None:
    """Where ``document`` holds its first non-finite number (or an integer beyond a float's
    range), in words with its key path (data.sensors...); None when it holds none.

    Iterative, so that no nesting depth exhausts the stack; the path is spelled only for the
    number found (each value carries a linked trail of keys)."""
    stack: list[tuple[Any, Any]] = [(document, None)]
    while stack:
        value, trail = stack.pop()
        if isinstance(value, float | int) and not isinstance(value, bool):
            if not abs(value) <= sys.float_info.max:  # NaN compares false too
                keys = []
                while trail is not None:
                    key, trail = trail
                    keys.append(f"[{key}]" if isinstance(key, int) else f".{key}")
                what = (repr(value) if isinstance(value, float)
                        else "an integer beyond a float's range")
                return "data" + "".join(reversed(keys)) + " is " + what
        elif isinstance(value, dict):
            stack.extend((item, (key, trail)) for key, item in value.items())
        elif isinstance(value, list):
            stack.extend((item, (i, trail)) for i, item in enumerate(value))
    return None


def _refuse_constant(token: str) -> float:
    raise ValueError(f"{token} is not a number JSON allows (use a finite number)")


def _finite_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise ValueError(f"the number {token[:40]} is beyond a float's range")
    return value


def _bounded_int(token: str) -> int:
    if len(token.lstrip("-")) > MAX_DIGITS:
        raise ValueError(f"an integer of {len(token.lstrip('-'))} digits is beyond a float's "
                         "range")
    return int(token)


def parse(text: str) -> Any:
    """The JSON value of ``text``, strictly: ValueError for NaN, Infinity, numbers beyond a
    float's range and nesting too deep to parse, json.JSONDecodeError (a ValueError) for
    malformed JSON."""
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float,
                          parse_int=_bounded_int)
    except RecursionError as err:
        raise ValueError("it is nested too deeply") from err


def dumps(doc: dict[str, Any]) -> str:
    """Validated JSON text of a calibration document."""
    validate(doc)
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def write(path: Path, doc: dict[str, Any]) -> None:
    """Validate ``doc`` and write it to ``path`` atomically."""
    write_atomic(path, dumps(doc))


def read(path: Path) -> dict[str, Any]:
    """Load and validate a calibration file (at most MAX_BYTES, strict JSON, the schema)."""
    with open_bytes(path) as stream:
        try:
            data = stream.read(MAX_BYTES + 1)
        except OSError as err:
            raise InputError(f"Could not read {path}: {err.strerror or err}.") from err
    if len(data) > MAX_BYTES:
        raise FormatError(f"{path} is larger than {MAX_BYTES // 2**20} MiB, the largest "
                          "calibration file fieldcal reads (a calibration is a few kB): it is "
                          "not a fieldcal calibration.")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise FormatError(f"{path} is not a UTF-8 JSON calibration file.") from err
    try:
        doc = parse(text)
    except json.JSONDecodeError as err:
        raise FormatError(f"{path} is not JSON (line {err.lineno}: {err.msg}).") from err
    except ValueError as err:
        raise FormatError(f"{path} is not a fieldcal calibration: {err}.") from err
    if (isinstance(doc, dict) and isinstance(doc.get("fieldcal"), int)
            and doc["fieldcal"] > FORMAT_VERSION):
        raise FormatError(f"{path} uses calibration format {doc['fieldcal']}, newer than this "
                          f"fieldcal ({__version__}) reads: upgrade fieldcal.")
    try:
        validate(doc)
    except FormatError as err:
        raise FormatError(f"{path}: {err}") from err
    return doc


def refuse_foreign(target: Path) -> None:
    """Replace an earlier calibration file, but never another file the user has there."""
    if not target.exists():
        return
    try:
        read(target)
    except FieldcalError as err:
        raise InputError(f"{target} exists and is not a fieldcal calibration: choose another "
                         "output path (fieldcal does not overwrite other files).") from err
