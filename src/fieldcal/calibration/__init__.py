"""The calibration: one validated, read-only result per triad, its verdict, and its file.

:mod:`~fieldcal.calibration.results` holds each triad's result, with its quality records
(:mod:`~fieldcal.calibration.quality`); :mod:`~fieldcal.calibration.device` the
:class:`Calibration` of a device, saved and loaded; :mod:`~fieldcal.calibration.calfile` the
file's layout checks (JSON Schema, strict JSON), reading and writing;
:mod:`~fieldcal.calibration.thermal` a triad's temperature terms;
:mod:`~fieldcal.calibration.verdicts` the verdict of each result (imported on its own: it
needs the gyro's model terms).
"""

from fieldcal.calibration.device import Calibration
from fieldcal.calibration.quality import (
    AccelQuality,
    CoverageSummary,
    Dip,
    DroppedPose,
    ErrorSummary,
    HoldResiduals,
    HoldsQuality,
    MagCoverage,
    MagQuality,
    RateTableQuality,
    RotationQuality,
)
from fieldcal.calibration.results import (
    ANGLE_NAMES,
    GYRO_KINDS,
    INTERVAL_UNITS,
    MATRIX_RANGE,
    MAX_CONDITION,
    MAX_OFFSET,
    MISALIGNMENT_TERMS,
    RESULTS,
    AccelResult,
    GyroGSensitivity,
    GyroResult,
    MagResult,
)

__all__ = [
    "ANGLE_NAMES", "GYRO_KINDS", "INTERVAL_UNITS", "MATRIX_RANGE", "MAX_CONDITION",
    "MAX_OFFSET", "MISALIGNMENT_TERMS", "RESULTS", "AccelQuality", "AccelResult",
    "Calibration", "CoverageSummary", "Dip", "DroppedPose", "ErrorSummary", "GyroGSensitivity",
    "GyroResult", "HoldResiduals", "HoldsQuality",
    "MagCoverage", "MagQuality", "MagResult", "RateTableQuality", "RotationQuality",
]
