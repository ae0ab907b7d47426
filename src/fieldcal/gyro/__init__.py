"""Gyroscope calibration: the numerical core, one module per method.

- :mod:`~fieldcal.gyro.motions`: from the motions between static poses (the accelerometer's
  'up' before and after each), the gyro matrix by Levenberg–Marquardt on the integrated
  rotations; :mod:`~fieldcal.gyro.choice` picks the model with fewer terms when the motions
  support it better.
- :mod:`~fieldcal.gyro.gsens`: the bias that moves with the specific force (g-sensitivity),
  fitted with the matrix to the holds and the motions, kept only where the data support it.
- :mod:`~fieldcal.gyro.ratenorm`: the seed paper's rate-norm method for high-grade gyros (the
  Earth rate or a rate table in static poses), through the shared known-norm fit.
- :mod:`~fieldcal.gyro.earthrate`: the static bias with the Earth rate's vertical part removed.
- :mod:`~fieldcal.gyro.rotation`: the rotation algebra all of them share (quaternions,
  rotation matrices, the second-order integration of rates).

Pure numpy; no scipy.
"""

from fieldcal.gyro.choice import (
    AICC_MARGIN,
    LEVERAGE_LIMIT,
    ModelChoice,
    information_criterion,
    select,
)
from fieldcal.gyro.earthrate import (
    EARTH_RATE_RAD_S,
    EarthRateBias,
    earth_rate_bias,
    remove_vertical_earth_rate,
    vertical_earth_rate,
)
from fieldcal.gyro.gsens import (
    G_TERMS,
    MIN_HOLDS,
    GSensitivity,
    GSensitivityChoice,
    HoldMeans,
    fit_g_sensitivity,
    g_information_criterion,
    g_sensitive_residual_deg,
    hold_start,
    select_g_sensitivity,
)
from fieldcal.gyro.motions import (
    GYRO_MODELS,
    MIN_MOTIONS,
    MISALIGNMENT_TERMS,
    MODEL_TERMS,
    GyroFit,
    HoldScatter,
    Motion,
    Observability,
    StillBias,
    assess,
    first_estimate,
    fit,
    hold_scatter,
    rotation_residual_deg,
    still_bias,
)
from fieldcal.gyro.ratenorm import (
    RATE_NORM_SCALE_LIMIT,
    RateNormFit,
    RatePrecision,
    RateTableFit,
    fit_rate_norm,
    fit_rate_table,
    predict_rate_norm,
    rate_norm_frame,
    rate_table_reference,
)
from fieldcal.gyro.rotation import integrate

__all__ = [
    "AICC_MARGIN",
    "EARTH_RATE_RAD_S",
    "GYRO_MODELS",
    "G_TERMS",
    "LEVERAGE_LIMIT",
    "MIN_HOLDS",
    "MIN_MOTIONS",
    "MISALIGNMENT_TERMS",
    "MODEL_TERMS",
    "RATE_NORM_SCALE_LIMIT",
    "EarthRateBias",
    "GSensitivity",
    "GSensitivityChoice",
    "GyroFit",
    "HoldMeans",
    "HoldScatter",
    "ModelChoice",
    "Motion",
    "Observability",
    "RateNormFit",
    "RatePrecision",
    "RateTableFit",
    "StillBias",
    "assess",
    "earth_rate_bias",
    "first_estimate",
    "fit",
    "fit_g_sensitivity",
    "fit_rate_norm",
    "fit_rate_table",
    "g_information_criterion",
    "g_sensitive_residual_deg",
    "hold_scatter",
    "hold_start",
    "information_criterion",
    "integrate",
    "predict_rate_norm",
    "rate_norm_frame",
    "rate_table_reference",
    "remove_vertical_earth_rate",
    "rotation_residual_deg",
    "select",
    "select_g_sensitivity",
    "still_bias",
    "vertical_earth_rate",
]
