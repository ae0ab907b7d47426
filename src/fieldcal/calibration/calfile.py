"""The calibration file: strict JSON, validated against its schema on every write and read.

The calibration file (docs/calibration-file.md; JSON, UTF-8) as documents, validated
against its JSON Schema (and for finite numbers and text, which a schema cannot state) on
every write and read. The objects it stores are :mod:`fieldcal.calibration`'s, whose
``Calibration.from_dict`` adds what makes a correction usable: every reader goes through both.

A file is untrusted input: it is read only up to MAX_BYTES and MAX_VALUES, and its JSON is
parsed strictly (no NaN or Infinity tokens, no number beyond a float's range, nesting errors
typed), so that no content makes a reader fail other than with a FormatError.
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from fieldcal import __version__
from fieldcal.errors import FormatError, InputError, SchemaViolation
from fieldcal.io.files import open_bytes, write_atomic

#: Newest layout version this fieldcal reads (the document's ``fieldcal`` key).
FORMAT_VERSION = 1

#: Largest calibration file read, bytes. A real one is a few kB (under 1 MB with 10⁴ poses).
MAX_BYTES = 16 * 2**20
#: Most JSON values a calibration file may hold, counted before parsing as its commas, '['
#: and '{' (an over-count: those in strings count too). Parsed, a value costs up to ~100
#: bytes (an empty list), so this, not MAX_BYTES, bounds a reader's memory (bench/
#: calfile_size.py); a real file holds a few thousand, ~4·10⁴ with 10⁴ poses.
MAX_VALUES = 1_000_000
#: A JSON escape of a UTF-16 surrogate: only through one can a string hold a lone surrogate.
_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]")

#: Longest integer literal read, digits: a float holds up to about 1.8e308, and Python refuses
#: to convert integers of more than 4300 digits at all.
MAX_DIGITS = 300


def schema() -> dict[str, Any]:
    """Return the JSON Schema of the calibration file (shipped in the package)."""
    from importlib import resources  # noqa: PLC0415 - not needed to validate

    text = resources.files("fieldcal").joinpath("calibration/calibration-1.json").read_text("utf-8")
    document: dict[str, Any] = json.loads(text)
    return document


def validate(document: dict[str, Any]) -> None:
    """Refuse a document that breaks the schema or holds what JSON cannot.

    Raise FormatError when ``document`` breaks the schema, holds a non-finite number or a
    string that is not text (a lone surrogate: UTF-8 cannot encode it).

    JSON has no NaN or infinity, and a schema's bounds let NaN through (every comparison with
    it is false): a document built in Python is checked for them here (a file, at parse).
    """
    _check_schema(document)
    _check_values(document)


def _check_values(document: Any) -> None:
    """FormatError naming the first value of ``document`` that _is_bad."""
    if _bad_trail(document, trails=False) is None:
        return
    found = _bad_trail(document, trails=True)
    assert found is not None
    value, trail = found
    keys = []
    while trail is not None:
        key, trail = trail
        keys.append(f"[{key}]" if isinstance(key, int) else f".{ascii(key)[1:-1]}")
    where = "data" + "".join(reversed(keys))
    if isinstance(value, str):
        what = "holds a lone surrogate, not text (UTF-8 cannot encode it)"
    else:
        number = repr(value) if isinstance(value, float) else "an integer beyond a float's range"
        what = f"is {number}, and every number must be finite"
    raise FormatError(f"not a valid fieldcal calibration: {where} {what}.")


def _is_bad(value: Any) -> bool:
    """Tell whether ``value`` is a number or a string a calibration file cannot hold.

    A NaN, an infinity, an integer beyond a float's range (NaN compares false), or a string
    UTF-8 cannot encode.
    """
    if isinstance(value, str):
        return not value.isascii() and not _encodes(value)
    return (isinstance(value, float | int) and not isinstance(value, bool)
            and not abs(value) <= sys.float_info.max)


def _encodes(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _bad_trail(document: Any, *, trails: bool) -> tuple[Any, Any] | None:
    """Find the first value of ``document`` that _is_bad, and where it is.

    The first value of ``document`` (a dict's keys included) that _is_bad, with its trail
    of keys when ``trails`` (a linked list: (key, parent trail)), else None for the trail.
    Iterative, so that no nesting depth exhausts the stack; without trails, one reference per
    value pending.
    """
    stack: list[tuple[Any, Any]] = [(document, None)]
    while stack:
        value, trail = stack.pop()
        if isinstance(value, dict):
            for key, item in value.items():
                if _is_bad(key):
                    return key, trail
                stack.append((item, (key, trail) if trails else None))
        elif isinstance(value, list):
            stack.extend((item, (i, trail) if trails else None) for i, item in enumerate(value))
        elif _is_bad(value):
            return value, trail
    return None


def _check_schema(document: Any) -> None:
    """Refuse a document that breaks the schema, with the schema's reason.

    FormatError when ``document`` breaks the schema. Uses the validator generated from
    :func:`schema` by scripts/gen-schema-validator, so no schema is compiled at start-up.
    """
    from fieldcal.calibration import _schema_v1  # noqa: PLC0415 - only files need it

    try:
        validator: Callable[[Any], object] = _schema_v1.validate  # generated, untyped
        validator(document)
    except SchemaViolation as err:
        raise FormatError(f"not a valid fieldcal calibration: {err.message}") from err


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
    """Parse JSON text strictly, as a calibration file must be.

    The JSON value of ``text``, strictly: ValueError for NaN, Infinity, numbers beyond a
    float's range and nesting too deep to parse, json.JSONDecodeError (a ValueError) for
    malformed JSON.
    """
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float,
                          parse_int=_bounded_int)
    except RecursionError as err:
        raise ValueError("it is nested too deeply") from err


def dumps(doc: dict[str, Any]) -> str:
    """Return the validated JSON text of a calibration document."""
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
    values = text.count(",") + text.count("[") + text.count("{")
    if values > MAX_VALUES:
        raise FormatError(f"{path} holds about {values:,} JSON values, more than the "
                          f"{MAX_VALUES:,} fieldcal reads (a calibration holds a few thousand): "
                          "it is not a fieldcal calibration.")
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
        _check_schema(doc)
        if _SURROGATE_ESCAPE.search(text):  # parse refused non-finite numbers: only strings
            _check_values(doc)
    except FormatError as err:
        raise FormatError(f"{path}: {err}") from err
    return cast(dict[str, Any], doc)  # the schema's root is an object

