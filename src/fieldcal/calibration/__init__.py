"""The calibration: one validated result per triad, and its file.

:mod:`~fieldcal.calibration.results` holds the results and the :class:`Calibration` of a
device; :mod:`~fieldcal.calibration.calfile` the file's layout checks (JSON Schema, strict
JSON), reading and writing.
"""

from fieldcal.calibration.results import (
    ANGLE_NAMES,
    MATRIX_RANGE,
    MAX_CONDITION,
    MAX_OFFSET,
    MISALIGNMENT_TERMS,
    RESULTS,
    AccelQuality,
    AccelResult,
    Calibration,
    CoverageSummary,
    Dip,
    DroppedPose,
    ErrorSummary,
    GyroResult,
    MagCoverage,
    MagQuality,
    MagResult,
    RateTableQuality,
    RotationQuality,
)

__all__ = [
    "ANGLE_NAMES", "MATRIX_RANGE", "MAX_CONDITION", "MAX_OFFSET", "MISALIGNMENT_TERMS",
    "RESULTS", "AccelQuality", "AccelResult", "Calibration", "CoverageSummary", "Dip",
    "DroppedPose", "ErrorSummary", "GyroResult", "MagCoverage", "MagQuality", "MagResult",
    "RateTableQuality", "RotationQuality",
]
