"""The calibration file (docs/calibration-file.md; JSON, UTF-8) as documents, validated
against its JSON Schema on every write and read. The objects it stores are
:mod:`fieldcal.calibration`'s."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fieldcal import __version__
from fieldcal.errors import FormatError, SchemaViolation
from fieldcal.io.files import open_text, write_atomic

#: Newest layout version this fieldcal reads (the document's ``fieldcal`` key).
FORMAT_VERSION = 1


def schema() -> dict[str, Any]:
    """The JSON Schema of the calibration file (shipped in the package)."""
    from importlib import resources  # noqa: PLC0415 - not needed to validate

    text = resources.files("fieldcal").joinpath("schema/calibration-1.json").read_text("utf-8")
    return json.loads(text)


def validate(document: dict[str, Any]) -> None:
    """Raise FormatError when ``document`` breaks the schema.

    Uses the validator generated from :func:`schema` by scripts/gen-schema-validator, so no
    schema is compiled at start-up.
    """
    from fieldcal.io import _schema_v1  # noqa: PLC0415 - only files need it

    try:
        _schema_v1.validate(document)
    except SchemaViolation as err:
        raise FormatError(f"not a valid fieldcal calibration: {err.message}") from err


def dumps(doc: dict[str, Any]) -> str:
    """Validated JSON text of a calibration document."""
    validate(doc)
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def write(path: Path, doc: dict[str, Any]) -> None:
    """Validate ``doc`` and write it to ``path`` atomically."""
    write_atomic(path, dumps(doc))


def read(path: Path) -> dict[str, Any]:
    """Load and validate a calibration file."""
    try:
        with open_text(path) as stream:
            text = stream.read()
    except UnicodeDecodeError as err:
        raise FormatError(f"{path} is not a UTF-8 JSON calibration file.") from err
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise FormatError(f"{path} is not JSON (line {err.lineno}: {err.msg}).") from err
    if (isinstance(doc, dict) and isinstance(doc.get("fieldcal"), int)
            and doc["fieldcal"] > FORMAT_VERSION):
        raise FormatError(f"{path} uses calibration format {doc['fieldcal']}, newer than this "
                          f"fieldcal ({__version__}) reads: upgrade fieldcal.")
    try:
        validate(doc)
    except FormatError as err:
        raise FormatError(f"{path}: {err}") from err
    return doc

