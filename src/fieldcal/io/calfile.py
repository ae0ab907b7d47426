"""The calibration file of SPEC.md (JSON, UTF-8), validated against its JSON Schema on every
write and read."""

from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from fieldcal import __version__, stats
from fieldcal.errors import FitError, FormatError, InputError, SchemaViolation
from fieldcal.io.files import open_text
from fieldcal.model import AccelModel
from fieldcal.pipeline import AccelRun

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


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _errors(values: np.ndarray | None) -> dict[str, float] | None:
    summary = stats.rms_and_max(values)
    return None if summary is None else {"rms": summary[0], "max_abs": summary[1]}


def accel_section(run: AccelRun) -> dict[str, Any]:
    """The ``sensors.accel`` object for a calibrated run."""
    cal = run.calibration
    if cal is None:
        raise ValueError("The run has no calibration.")
    model, sigma = cal.model, cal.sigma
    geometric = model.geometric()
    return {
        "units": {"raw": run.units, "calibrated": "m/s^2"},
        "reference_norm": run.gravity,
        "correction": {"matrix": model.correction.tolist(), "offset": model.bias.tolist()},
        "model": {
            "kind": cal.kind.value,
            "bias": model.bias.tolist(), "scale": model.scale.tolist(),
            "nonorthogonality": {"alpha": model.alpha, "beta": model.beta, "gamma": model.gamma},
            "geometric_deg": geometric,
        },
        "uncertainty": {
            "bias": sigma[:3].tolist(), "scale": sigma[3:6].tolist(),
            "nonorthogonality": {"alpha": float(sigma[6]), "beta": float(sigma[7]),
                                 "gamma": float(sigma[8])},
            "covariance": cal.covariance.tolist(),
            "inflated": cal.inflated,
            "birge_ratio": _finite_or_none(cal.birge_ratio),
        },
        "intervals": [list(span) for p in run.poses for span in p.spans],
        "intervals_unit": "s" if run.detection.timed else "samples",
        "quality": {
            "residual": _errors(cal.residuals),
            "cross_validated": _errors(cal.cross_validated),
            "cross_validated_weak_folds": (0 if run.weak_folds is None
                                           else int(run.weak_folds.sum())),
            "before": _errors(run.before),
            "coverage": {
                "poses": run.coverage.poses,
                "condition_number": _finite_or_none(run.coverage.condition_number),
                "verdict": run.coverage.verdict.value,
                "octants": run.coverage.octants,
                "advice": run.coverage.advice,
            },
            "dropped": [{"interval": [d.pose.t_start, d.pose.t_end], "reason": d.reason}
                        for d in run.dropped],
        },
    }


def document(accel: dict[str, Any], *, source: str | None = None) -> dict[str, Any]:
    """A whole calibration file around sensor sections."""
    doc: dict[str, Any] = {
        "fieldcal": FORMAT_VERSION,
        "software": f"fieldcal {__version__}",
        "created": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "sensors": {"accel": accel},
    }
    if source is not None:
        doc["source"] = source
    return doc


def dumps(doc: dict[str, Any]) -> str:
    """Validated JSON text of a calibration document."""
    validate(doc)
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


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
    if isinstance(doc, dict) and isinstance(doc.get("fieldcal"), int) and doc["fieldcal"] > 1:
        raise FormatError(f"{path} uses calibration format {doc['fieldcal']}, newer than this "
                          f"fieldcal ({__version__}) reads: upgrade fieldcal.")
    try:
        validate(doc)
    except FormatError as err:
        raise FormatError(f"{path}: {err}") from err
    return doc


def correction(doc: dict[str, Any], sensor: str) -> tuple[np.ndarray, np.ndarray]:
    """(M, b) of one sensor: calibrated = M·(raw − b)."""
    section = doc["sensors"].get(sensor)
    if section is None:
        raise InputError(f"The calibration has no '{sensor}' section.")
    return (np.array(section["correction"]["matrix"], dtype=float),
            np.array(section["correction"]["offset"], dtype=float))


def accel_model(doc: dict[str, Any], path: Path) -> AccelModel:
    """The accelerometer model of a calibration file read from ``path``."""
    matrix, offset = correction(doc, "accel")
    try:
        return AccelModel.from_correction(matrix, offset)
    except FitError as err:
        raise FormatError(f"{path}: {err} It is not an accelerometer calibration in "
                          "fieldcal's convention (see docs/model.md).") from err
