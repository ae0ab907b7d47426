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


class FieldcalWarning(UserWarning):
    """A calibration was produced but is weak (marginal coverage, dropped poses...)."""
