"""Typed errors and warnings of fieldcal.

Every user-facing failure is one of these; ``fieldcal.cli`` maps them to the exit codes of
SPEC.md in one place (2: unusable input or arguments, 3: usable input, calibration refused).
"""


class FieldcalError(Exception):
    """Base of every error fieldcal raises on purpose."""


class InputError(FieldcalError):
    """The input cannot be used: missing file, bad arguments, impossible values."""


class FormatError(InputError):
    """A file exists but its content is not in a readable layout."""


class InsufficientDataError(FieldcalError):
    """The input is readable but cannot support a calibration (too few or badly spread poses)."""


class FitError(FieldcalError):
    """The fit failed: the data are not consistent with an ellipsoid (not positive definite)."""


class SchemaViolation(ValueError):  # noqa: N818 - the generated validator's name for it
    """A document breaks the calibration file's JSON Schema (raised by io/_schema_v1.py)."""

    def __init__(self, message: str, value: object = None, name: str | None = None,
                 rule: str | None = None) -> None:
        super().__init__(message)
        self.message, self.value, self.name, self.rule = message, value, name, rule


class FieldcalWarning(UserWarning):
    """A calibration was produced but is weak (marginal coverage, dropped poses...)."""
