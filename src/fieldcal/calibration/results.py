"""Calibration objects: one result per triad, applied to raw readings, saved and loaded.

A :class:`Calibration` holds an :class:`AccelResult`, a :class:`GyroResult` and a
:class:`MagResult`, one per calibrated triad. Each result carries the correction
``calibrated = matrix @ (raw - offset)``, the model parameters with their 1σ, and what
judges the fit (``quality``). ``to_dict`` and ``from_dict`` are the calibration file's
layout (docs/calibration-file.md); :mod:`fieldcal.calibration.calfile` validates and stores
those dictionaries.

Examples
--------
>>> import numpy as np
>>> from fieldcal.model import AccelModel
>>> model = AccelModel(bias=[0.1, 0.0, -0.1], scale=[1.0, 1.01, 0.99],
...                    alpha=0.0, beta=0.0, gamma=0.0)
>>> result = AccelResult.from_model(model, units="m/s^2", reference_norm=9.80665)
>>> cal = Calibration(sensors={"accel": result})
>>> cal.accel.apply([0.1, 0.0, 9.80665 * 0.99 - 0.1]).round(6).tolist()
[0.0, 0.0, 9.80665]
>>> AccelResult.from_dict(result.to_dict()).matrix.tolist() == result.matrix.tolist()
True
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from fieldcal import __version__, stats
from fieldcal.errors import FitError, FormatError, InputError
from fieldcal.model import ANGLES, BIAS, PARAMETER_NAMES, SCALE, AccelModel, ModelKind

ANGLE_NAMES = PARAMETER_NAMES[ANGLES]


class ErrorSummary(NamedTuple):
    """RMS and largest absolute value of a set of errors, in the calibrated unit."""

    rms: float
    max_abs: float

    @staticmethod
    def of(values: np.ndarray | None) -> ErrorSummary | None:
        """Summary of the finite ``values``; None when there are none."""
        summary = stats.rms_and_max(values)
        return None if summary is None else ErrorSummary(rms=summary[0], max_abs=summary[1])

    def to_dict(self) -> dict[str, float]:
        return {"rms": self.rms, "max_abs": self.max_abs}

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> ErrorSummary | None:
        return None if data is None else ErrorSummary(rms=float(data["rms"]),
                                                      max_abs=float(data["max_abs"]))


class CoverageSummary(NamedTuple):
    """How well the poses spread (docs/method.md, coverage): see :mod:`fieldcal.coverage`."""

    poses: int
    condition_number: float  #: cond(H); inf when a parameter is unobservable
    verdict: str  #: good, marginal or insufficient
    octants: int = 0
    advice: tuple[str, ...] = ()
    reasons: tuple[str, ...] = ()


class DroppedPose(NamedTuple):
    """A pose the robust step left out: its time span and why."""

    interval: tuple[float, float]
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"interval": list(self.interval), "reason": self.reason}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DroppedPose:
        return cls(interval=(float(data["interval"][0]), float(data["interval"][1])),
                   reason=str(data["reason"]))


class AccelQuality(NamedTuple):
    """What judges an accelerometer calibration; errors are norm errors in m/s²."""

    residual: ErrorSummary | None  #: on the fitted poses
    cross_validated: ErrorSummary | None  #: each pose predicted by the fit without it
    weak_folds: int = 0  #: poses without which the others cannot determine the model
    before: ErrorSummary | None = None  #: raw readings, when the raw unit has a scale
    coverage: CoverageSummary | None = None
    dropped: tuple[DroppedPose, ...] = ()
    birge_ratio: float = math.nan  #: sqrt(χ²/dof); ≈ 1 when the noise explains the residuals
    inflated: bool = False  #: the covariance was scaled by χ²/dof (χ² test failed at 1 %)


def _corrected(raw: np.ndarray, matrix: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """M (raw − b) for raw readings of shape (3,) or (..., 3)."""
    values = np.asarray(raw, dtype=float)
    if values.shape[-1:] != (3,):
        raise ValueError(f"Expected raw readings of shape (3,) or (..., 3), got {values.shape}.")
    return (values - offset) @ matrix.T


class _Correction:
    """What the gyro's and the magnetometer's results share: calibrated = M (raw − offset),
    M stored as ``correction`` (rad/s for the gyro, the field's unit for the magnetometer)."""

    correction: np.ndarray
    offset: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """M, shape (3, 3): calibrated = M (raw − offset)."""
        return self.correction

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated readings (platform frame when aligned) of raw readings of shape (3,) or
        (..., 3)."""
        return _corrected(raw, self.correction, self.offset)


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


#: Bounds on a correction read from a file, so that applying it to any reading a log may hold
#: (up to 1e100, as the readers accept) stays finite: M's singular values (calibrated units per
#: raw unit), its condition number (beyond it M⁻¹, which export and the report use, has few
#: correct digits), and |b| (raw units).
MATRIX_RANGE = (1e-100, 1e100)
MAX_CONDITION = 1e12
MAX_OFFSET = 1e100


def _correction(name: str, data: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """M and b of a triad's ``correction`` object; FormatError, with the reason, when they
    could not be a calibration: non-finite, an offset or matrix beyond MAX_OFFSET or
    MATRIX_RANGE, or a matrix singular in floats (a zero or subnormal diagonal included)."""
    matrix = np.array(data["correction"]["matrix"], dtype=float)
    offset = np.array(data["correction"]["offset"], dtype=float)
    if matrix.shape != (3, 3) or offset.shape != (3,):
        raise FormatError(f"the {name} correction is not a 3×3 matrix and a 3-vector.")
    if not (np.all(np.isfinite(matrix)) and np.all(np.isfinite(offset))):
        raise FormatError(f"the {name} correction holds non-finite numbers: recalibrate.")
    if np.max(np.abs(offset)) > MAX_OFFSET:
        raise FormatError(f"the {name} offset {offset.tolist()} is beyond ±{MAX_OFFSET:.0e} "
                          "raw units: it is not a calibration; recalibrate.")
    singular = np.linalg.svd(matrix, compute_uv=False)
    low, high = MATRIX_RANGE
    if singular[0] > high:
        raise FormatError(f"the {name} correction matrix is too large (norm "
                          f"{singular[0]:.3g}, at most {high:.0e}): it is not a calibration; "
                          "recalibrate.")
    if singular[-1] * MAX_CONDITION < singular[0]:  # not a division: it may overflow
        # Python's float division gives inf where numpy's would warn.
        condition = math.inf if singular[-1] == 0 else float(singular[0]) / float(singular[-1])
        raise FormatError(f"the {name} correction matrix is singular (condition number "
                          f"{condition:.3g}, at most {MAX_CONDITION:.0e}): it cannot undo the "
                          "sensor's distortion; recalibrate.")
    if singular[-1] < low:
        raise FormatError(f"the {name} correction matrix is too small (smallest singular "
                          f"value {singular[-1]:.3g}, at least {low:.0e}): it is not a "
                          "calibration; recalibrate.")
    return matrix, offset


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelResult:
    """An accelerometer calibration (the file's ``sensors.accel``).

    Attributes
    ----------
    model : AccelModel
        Bias (raw units), scale (raw units per m/s²) and angles (rad).
    kind : ModelKind
        Which parameters were estimated.
    covariance : ndarray, shape (9, 9)
        Of ``model.as_vector()``; zero rows and columns for fixed parameters.
    units : str
        Raw unit (m/s^2, g or counts).
    reference_norm : float
        Gravity the calibrated norm is scaled to, m/s².
    intervals : tuple of (float, float)
        Static intervals used, in ``intervals_unit``.
    intervals_unit : {"s", "samples"}
    quality : AccelQuality
    """

    SENSOR = "accel"

    model: AccelModel
    kind: ModelKind = ModelKind.FULL
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((9, 9)))
    units: str = "m/s^2"
    reference_norm: float = 9.80665
    intervals: tuple[tuple[float, float], ...] = ()
    intervals_unit: str = "s"
    quality: AccelQuality = field(
        default_factory=lambda: AccelQuality(residual=None, cross_validated=None))

    @staticmethod
    def from_model(model: AccelModel, *, units: str, reference_norm: float,
                   kind: ModelKind = ModelKind.FULL) -> AccelResult:
        """A result for a known model (no fit: zero uncertainty, no quality figures)."""
        return AccelResult(model=model, kind=kind, units=units,
                           reference_norm=float(reference_norm))

    @property
    def matrix(self) -> np.ndarray:
        """M, shape (3, 3): calibrated = M (raw − offset)."""
        return self.model.correction

    @property
    def offset(self) -> np.ndarray:
        """b, shape (3,), raw units."""
        return self.model.bias

    @property
    def sigma(self) -> np.ndarray:
        """1σ of ``model.as_vector()``, shape (9,)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated accelerations, m/s², for raw readings of shape (3,) or (..., 3)."""
        return _corrected(raw, self.matrix, self.offset)

    def to_dict(self) -> dict[str, Any]:
        """The ``sensors.accel`` object of the calibration file."""
        model, sigma, quality = self.model, self.sigma, self.quality
        coverage = quality.coverage
        return {
            "units": {"raw": self.units, "calibrated": "m/s^2"},
            "reference_norm": self.reference_norm,
            "correction": {"matrix": self.matrix.tolist(), "offset": self.offset.tolist()},
            "model": {
                "kind": self.kind.value,
                "bias": model.bias.tolist(), "scale": model.scale.tolist(),
                "nonorthogonality": dict(zip(ANGLE_NAMES, model.as_vector()[ANGLES].tolist(),
                                             strict=True)),
                "geometric_deg": model.geometric(),
            },
            "uncertainty": {
                "bias": sigma[BIAS].tolist(), "scale": sigma[SCALE].tolist(),
                "nonorthogonality": dict(zip(ANGLE_NAMES, sigma[ANGLES].tolist(), strict=True)),
                "covariance": self.covariance.tolist(),
                "inflated": quality.inflated,
                "birge_ratio": _finite_or_none(quality.birge_ratio),
            },
            "intervals": [list(span) for span in self.intervals],
            "intervals_unit": self.intervals_unit,
            "quality": {
                "residual": None if quality.residual is None else quality.residual.to_dict(),
                "cross_validated": (None if quality.cross_validated is None
                                    else quality.cross_validated.to_dict()),
                "cross_validated_weak_folds": quality.weak_folds,
                "before": None if quality.before is None else quality.before.to_dict(),
                "coverage": None if coverage is None else {
                    "poses": coverage.poses,
                    "condition_number": _finite_or_none(coverage.condition_number),
                    "verdict": coverage.verdict,
                    "octants": coverage.octants,
                    "advice": list(coverage.advice),
                },
                "dropped": [d.to_dict() for d in quality.dropped],
            },
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> AccelResult:
        """From a ``sensors.accel`` object (schema-valid); FormatError when M breaks the model's
        zero pattern (not an accelerometer calibration in fieldcal's convention)."""
        model = _accel_model(data)
        uncertainty = data.get("uncertainty", {})
        covariance = np.array(uncertainty.get("covariance") or [], dtype=float)
        if covariance.shape != (9, 9):
            covariance = np.diag(np.concatenate([
                uncertainty["bias"], uncertainty["scale"],
                [uncertainty["nonorthogonality"][k] for k in ANGLE_NAMES]]) ** 2)
        quality = data.get("quality", {})
        coverage = quality.get("coverage")
        birge = uncertainty.get("birge_ratio")
        return AccelResult(
            model=model,
            kind=ModelKind(data.get("model", {}).get("kind", "full")),
            covariance=covariance,
            units=data["units"]["raw"],
            reference_norm=float(data["reference_norm"]),
            intervals=tuple((float(a), float(b)) for a, b in data.get("intervals", [])),
            intervals_unit=data.get("intervals_unit", "s"),
            quality=AccelQuality(
                residual=ErrorSummary.from_dict(quality.get("residual")),
                cross_validated=ErrorSummary.from_dict(quality.get("cross_validated")),
                weak_folds=int(quality.get("cross_validated_weak_folds", 0)),
                before=ErrorSummary.from_dict(quality.get("before")),
                coverage=None if coverage is None else CoverageSummary(
                    poses=int(coverage["poses"]),
                    condition_number=(math.inf if coverage["condition_number"] is None
                                      else float(coverage["condition_number"])),
                    verdict=coverage["verdict"], octants=int(coverage.get("octants", 0)),
                    advice=tuple(coverage.get("advice", ()))),
                dropped=tuple(map(DroppedPose.from_dict, quality.get("dropped", []))),
                birge_ratio=math.nan if birge is None else float(birge),
                inflated=bool(uncertainty.get("inflated", False))))


def _accel_model(data: Mapping[str, Any]) -> AccelModel:
    """The model of a ``sensors.accel`` object: its parameters when they give its correction
    (so a file reads back exactly), else derived from the correction, which is authoritative.
    FormatError when the correction is not one (see _correction) or breaks the model's zero
    pattern or positive diagonal."""
    matrix, offset = _correction("accel", data)
    try:
        derived = AccelModel.from_correction(matrix, offset)
    except FitError as err:
        raise FormatError(f"{err} It is not an accelerometer calibration in fieldcal's "
                          "convention (see docs/model.md).") from err
    params = data.get("model", {})
    try:
        angles = params["nonorthogonality"]
        stated = AccelModel(bias=params["bias"], scale=params["scale"], alpha=angles["alpha"],
                            beta=angles["beta"], gamma=angles["gamma"])
    except (KeyError, TypeError, ValueError):
        stated = None
    if (stated is not None and np.array_equal(stated.bias, offset)
            and np.allclose(stated.correction, matrix, rtol=1e-12, atol=0.0)):
        return stated
    return derived


class RotationQuality(NamedTuple):
    """What judges a gyro calibration: per-motion rotation residuals, degrees."""

    fitted: ErrorSummary | None  #: the angle between measured and predicted 'up' after a motion
    cross_validated: ErrorSummary | None  #: the same, each motion left out of the fit
    motions: int  #: motions used
    skipped: int = 0  #: motions not used (over a gap in the time stamps)

    def to_dict(self) -> dict[str, Any]:
        return {"fitted_deg": None if self.fitted is None else self.fitted.to_dict(),
                "cross_validated_deg": (None if self.cross_validated is None
                                        else self.cross_validated.to_dict()),
                "motions": self.motions, "skipped": self.skipped}

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> RotationQuality:
        return RotationQuality(fitted=ErrorSummary.from_dict(data.get("fitted_deg")),
                               cross_validated=ErrorSummary.from_dict(
                                   data.get("cross_validated_deg")),
                               motions=int(data.get("motions", 0)),
                               skipped=int(data.get("skipped", 0)))


class RateTableQuality(NamedTuple):
    """What judges a rate-table gyro calibration: the rate-norm fit of its static attitudes
    (``fieldcal.gyro.fit_rate_table``)."""

    rate_deg_s: float  #: the table's rate as given, signed about 'up'
    reference_rad_s: float  #: the norm fitted to: the table's rate, plus Earth's if placed
    poses: int  #: static attitudes fitted
    samples: int  #: still samples averaged into them
    norm_error: ErrorSummary  #: calibrated rate norm minus the reference, rad/s, fitted
    norm_error_cross_validated: ErrorSummary | None  #: each attitude left out of the fit
    frame_error_deg: ErrorSummary  #: angle between a pose's calibrated rate and 'up', degrees
    birge_ratio: float  #: √(χ²/dof); ≈ 1 when the poses' noise explains the norm errors
    inflated: bool  #: the uncertainties were scaled up by the Birge ratio
    #: (3,) relative scale 1σ predicted from the poses' noise (inf: not determined; null in
    #: the file)
    predicted_scale_sigma: np.ndarray
    noise_to_rate: float  #: median pose 1σ over the reference: ≲ 0.01 works, ≳ 0.1 does not

    @property
    def spread(self) -> float:
        """RMS norm error over the reference (relative; the accelerometer's norm spread)."""
        return self.norm_error.rms / self.reference_rad_s

    @property
    def spread_cross_validated(self) -> float | None:
        cv = self.norm_error_cross_validated
        return None if cv is None else cv.rms / self.reference_rad_s

    def to_dict(self) -> dict[str, Any]:
        cv = self.norm_error_cross_validated
        return {"rate_deg_s": self.rate_deg_s, "reference_rad_s": self.reference_rad_s,
                "poses": self.poses, "samples": self.samples,
                "norm_error_rad_s": {"fitted": self.norm_error.to_dict(),
                                     "cross_validated": None if cv is None else cv.to_dict()},
                "spread": {"fitted": self.spread,
                           "cross_validated": self.spread_cross_validated},
                "frame_error_deg": self.frame_error_deg.to_dict(),
                "birge_ratio": self.birge_ratio, "inflated": self.inflated,
                "predicted": {"scale_sigma": (self.predicted_scale_sigma.tolist()
                                              if np.all(np.isfinite(self.predicted_scale_sigma))
                                              else None),
                              "noise_to_rate": self.noise_to_rate}}

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> RateTableQuality | None:
        if data is None:
            return None
        norm = data["norm_error_rad_s"]
        fitted = ErrorSummary.from_dict(norm["fitted"])
        frame = ErrorSummary.from_dict(data["frame_error_deg"])
        assert fitted is not None and frame is not None
        return RateTableQuality(
            rate_deg_s=float(data["rate_deg_s"]),
            reference_rad_s=float(data["reference_rad_s"]), poses=int(data["poses"]),
            samples=int(data["samples"]), norm_error=fitted,
            norm_error_cross_validated=ErrorSummary.from_dict(norm.get("cross_validated")),
            frame_error_deg=frame, birge_ratio=float(data["birge_ratio"]),
            inflated=bool(data["inflated"]),
            predicted_scale_sigma=np.array(data["predicted"]["scale_sigma"] or [math.inf] * 3,
                                           dtype=float),
            noise_to_rate=float(data["predicted"]["noise_to_rate"]))


#: Names of the six gyro misalignment terms C_ij = D_ij / D_ii.
MISALIGNMENT_TERMS = ("xy", "xz", "yx", "yz", "zx", "zy")


@dataclass(frozen=True, kw_only=True, eq=False)
class GyroResult(_Correction):
    """A gyroscope calibration (the file's ``sensors.gyro``): ω = M (raw − b) in rad/s, in
    the accelerometer's platform frame.

    Attributes
    ----------
    correction : ndarray, shape (3, 3)
        M, rad/s per raw unit.
    offset : ndarray, shape (3,)
        b, the bias, raw units.
    units : str
        The raw unit (rad/s, deg/s, counts; 'unknown' when neither given nor recognised).
    scale, scale_sigma : ndarray, shape (3,)
        The diagonal of D = M⁻¹ and its 1σ, raw units per rad/s.
    misalignment, misalignment_sigma : ndarray, shape (6,)
        C_ij = D_ij / D_ii (order MISALIGNMENT_TERMS) and its 1σ, radians for small angles.
    bias_sigma : ndarray, shape (3,)
        1σ of b, raw units.
    correction_covariance : ndarray, shape (9, 9)
        Of M's entries, row-major.
    rotation : RotationQuality
        From the motions (empty on a rate table).
    rate_table : RateTableQuality or None
        On a rate table (``--rate-table``): the norm fit of its attitudes; None otherwise.
    """

    SENSOR = "gyro"

    correction: np.ndarray
    offset: np.ndarray
    units: str
    scale: np.ndarray
    scale_sigma: np.ndarray
    misalignment: np.ndarray
    misalignment_sigma: np.ndarray
    bias_sigma: np.ndarray
    correction_covariance: np.ndarray
    rotation: RotationQuality
    rate_table: RateTableQuality | None = None
    #: The terms fitted (gyro.GYRO_MODELS): full, rotation-scale (orthogonal axes turned
    #: against the accelerometer's: the misalignment terms paired, C_ij = −C_ji) or scale
    #: (misalignment held at 0, 1σ 0).
    kind: str = "full"

    def to_dict(self) -> dict[str, Any]:
        """The ``sensors.gyro`` object of the calibration file."""
        return {
            "units": {"raw": self.units, "calibrated": "rad/s"},
            "correction": {"matrix": self.correction.tolist(), "offset": self.offset.tolist()},
            "model": {"kind": self.kind, "bias": self.offset.tolist(),
                      "scale": self.scale.tolist(),
                      "misalignment": dict(zip(MISALIGNMENT_TERMS, self.misalignment.tolist(),
                                               strict=True))},
            "uncertainty": {"bias": self.bias_sigma.tolist(), "scale": self.scale_sigma.tolist(),
                            "misalignment": dict(zip(MISALIGNMENT_TERMS,
                                                     self.misalignment_sigma.tolist(),
                                                     strict=True)),
                            "correction_covariance": self.correction_covariance.tolist()},
            "quality": {"rotation": self.rotation.to_dict(),
                        "rate_table": (None if self.rate_table is None
                                       else self.rate_table.to_dict())},
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> GyroResult:
        """From a ``sensors.gyro`` object (schema-valid); FormatError when its correction is not
        one (non-finite, singular, out of range: see _correction)."""
        correction, offset = _correction("gyro", data)
        model = data.get("model", {})
        uncertainty = data.get("uncertainty", {})
        distortion = np.linalg.inv(correction)
        scale = np.diag(distortion).copy()
        if np.any(np.abs(scale) <= 1e-12 * np.max(np.abs(distortion))):
            # The misalignment terms C_ij = D_ij / D_ii would be NaN or inf.
            raise FormatError(f"the gyro correction's inverse has a zero on its diagonal (scales "
                              f"{scale.tolist()}): it is not a gyro calibration in fieldcal's "
                              "model (docs/calibration-file.md); recalibrate.")

        def terms(values: Mapping[str, float] | None, default: np.ndarray) -> np.ndarray:
            return (default if values is None
                    else np.array([float(values[name]) for name in MISALIGNMENT_TERMS]))

        off = distortion / scale[:, None]
        misalignment = off[(np.array([0, 0, 1, 1, 2, 2]), np.array([1, 2, 0, 2, 0, 1]))]
        return GyroResult(
            correction=correction, offset=offset,
            units=data.get("units", {}).get("raw", "unknown"),
            scale=np.array(model.get("scale", scale), dtype=float),
            scale_sigma=np.array(uncertainty.get("scale", np.zeros(3)), dtype=float),
            misalignment=terms(model.get("misalignment"), misalignment),
            misalignment_sigma=terms(uncertainty.get("misalignment"), np.zeros(6)),
            bias_sigma=np.array(uncertainty.get("bias", np.zeros(3)), dtype=float),
            correction_covariance=np.array(uncertainty.get("correction_covariance")
                                           or np.zeros((9, 9)), dtype=float),
            rotation=RotationQuality.from_dict(data.get("quality", {}).get("rotation", {})),
            rate_table=RateTableQuality.from_dict(data.get("quality", {}).get("rate_table")),
            kind=str(model.get("kind", "full")))


class MagCoverage(NamedTuple):
    """How much of the sphere the calibrated field directions cover (``fieldcal.mag``)."""

    share: float  #: of the sphere's area, 0..1
    verdict: str  #: good, marginal or insufficient
    gaps: tuple[str, ...] = ()  #: directions without samples, in words
    advice: tuple[str, ...] = ()


class Dip(NamedTuple):
    """The angle between gravity and the field over the accel–mag pairs, degrees."""

    angle_deg: float  #: mean dip (inclination) angle
    scatter_deg: float  #: its standard deviation over the pairs
    pairs: int  #: accel–mag pairs that fixed the alignment


class MagQuality(NamedTuple):
    """What judges a magnetometer calibration: the spread (std / mean) of the calibrated
    field norm, dimensionless."""

    spread: float  #: over the fitted samples
    cross_validated: float | None  #: each block of contiguous samples predicted without it
    before: float | None  #: of the raw norm, about the raw samples' mean
    coverage: MagCoverage
    samples: int  #: samples fitted
    method: str  #: the ellipsoid estimate: 'lg' (Li–Griffiths) or 'als' (bias-corrected)
    dip: Dip | None = None
    dropped: tuple[DroppedPose, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"spread": {"fitted": self.spread, "cross_validated": self.cross_validated,
                           "before": self.before},
                "coverage": {"share": self.coverage.share, "verdict": self.coverage.verdict,
                             "gaps": list(self.coverage.gaps),
                             "advice": list(self.coverage.advice)},
                "dip": None if self.dip is None else self.dip._asdict(),
                "samples": self.samples, "method": self.method,
                "dropped": [d.to_dict() for d in self.dropped]}

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> MagQuality:
        spread = data.get("spread", {})
        cov = data.get("coverage", {})
        dip = data.get("dip")
        return MagQuality(
            spread=float(spread.get("fitted", math.nan)),
            cross_validated=spread.get("cross_validated"), before=spread.get("before"),
            coverage=MagCoverage(share=float(cov.get("share", math.nan)),
                                 verdict=str(cov.get("verdict", "insufficient")),
                                 gaps=tuple(cov.get("gaps", ())),
                                 advice=tuple(cov.get("advice", ()))),
            samples=int(data.get("samples", 0)), method=str(data.get("method", "lg")),
            dip=None if dip is None else Dip(float(dip["angle_deg"]),
                                             float(dip["scatter_deg"]), int(dip["pairs"])),
            dropped=tuple(map(DroppedPose.from_dict, data.get("dropped", ()))))


@dataclass(frozen=True, kw_only=True, eq=False)
class MagResult(_Correction):
    """A magnetometer calibration (the file's ``sensors.mag``): m = M (raw − b).

    Attributes
    ----------
    correction : ndarray, shape (3, 3)
        M: soft iron, scale and non-orthogonality; symmetric, or aligned to the accelerometer's
        platform frame (``aligned``).
    offset : ndarray, shape (3,)
        b, the hard-iron offset, raw units.
    units : str
        The raw unit (uT, gauss, counts …; 'unknown' when not stated).
    calibrated_units : str
        'uT' when the reference field is known, '1' for a unit-norm field.
    reference_norm : float
        The field norm the calibration is scaled to, in ``calibrated_units``.
    reference : str
        Where that norm comes from ('given', a geomagnetic model and place, 'unit').
    aligned : bool
        M is expressed in the accelerometer's platform frame (dip angle held constant).
    offset_sigma : ndarray, shape (3,)
        1σ of b, raw units.
    correction_sigma : ndarray, shape (3, 3)
        1σ of M's entries.
    intervals_unit : {"s", "samples"}
        Of the dropped spans in ``quality``.
    quality : MagQuality
    """

    SENSOR = "mag"

    correction: np.ndarray
    offset: np.ndarray
    units: str
    calibrated_units: str
    reference_norm: float
    reference: str
    aligned: bool
    offset_sigma: np.ndarray
    correction_sigma: np.ndarray
    quality: MagQuality
    intervals_unit: str = "s"

    def to_dict(self) -> dict[str, Any]:
        """The ``sensors.mag`` object of the calibration file."""
        return {
            "units": {"raw": self.units, "calibrated": self.calibrated_units},
            "reference_norm": self.reference_norm,
            "reference": self.reference,
            "frame": "accel-platform" if self.aligned else "symmetric",
            "correction": {"matrix": self.correction.tolist(), "offset": self.offset.tolist()},
            "uncertainty": {"offset": self.offset_sigma.tolist(),
                            "matrix": self.correction_sigma.tolist()},
            "intervals_unit": self.intervals_unit,
            "quality": self.quality.to_dict(),
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> MagResult:
        """From a ``sensors.mag`` object (schema-valid); FormatError when its correction is not
        one (non-finite, singular, out of range: see _correction)."""
        correction, offset = _correction("mag", data)
        uncertainty = data.get("uncertainty", {})
        units = data.get("units", {})
        return MagResult(
            correction=correction, offset=offset,
            units=units.get("raw", "unknown"), calibrated_units=units.get("calibrated", "1"),
            reference_norm=float(data.get("reference_norm", 1.0)),
            reference=str(data.get("reference", "unit")),
            aligned=data.get("frame") == "accel-platform",
            offset_sigma=np.array(uncertainty.get("offset", np.zeros(3)), dtype=float),
            correction_sigma=np.array(uncertainty.get("matrix", np.zeros((3, 3))),
                                      dtype=float),
            intervals_unit=str(data.get("intervals_unit", "s")),
            quality=MagQuality.from_dict(data.get("quality", {})))


#: Result type of each triad a calibration may hold.
RESULTS: dict[str, Any] = {"accel": AccelResult, "gyro": GyroResult, "mag": MagResult}


def _now() -> str:
    # time, not datetime: datetime costs start-up and is not needed for one UTC stamp.
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


@dataclass(frozen=True, kw_only=True, eq=False)
class Calibration:
    """The calibration of a device: one result per calibrated triad.

    Attributes
    ----------
    sensors : Mapping
        Triad name (``accel``, ``gyro``, ``mag``) -> its result.
    source : str or None
        Name of the log it was made from.
    input : Mapping or None
        How that log was read (the file's ``input``: format, columns, rate, units, stream,
        points mode, given intervals, joined files; docs/calibration-file.md), so that
        ``apply`` and ``report`` read it again without the options; None in older files.
    software, created : str
        The fieldcal that made it, and when (UTC, ISO 8601).
    """

    sensors: Mapping[str, AccelResult | GyroResult | MagResult]
    source: str | None = None
    input: Mapping[str, Any] | None = None
    software: str = f"fieldcal {__version__}"
    created: str = field(default_factory=_now)

    def __post_init__(self) -> None:
        unknown = [name for name in self.sensors if name not in RESULTS]
        if unknown or not self.sensors:
            raise ValueError(f"Expected results for some of {tuple(RESULTS)}, got "
                             f"{tuple(self.sensors)}.")

    @property
    def accel(self) -> AccelResult:
        """The accelerometer result; InputError when the calibration has none."""
        result = self.sensor("accel")
        assert isinstance(result, AccelResult)
        return result

    @property
    def gyro(self) -> GyroResult:
        """The gyroscope result; InputError when the calibration has none."""
        result = self.sensor("gyro")
        assert isinstance(result, GyroResult)
        return result

    @property
    def mag(self) -> MagResult:
        """The magnetometer result; InputError when the calibration has none."""
        result = self.sensor("mag")
        assert isinstance(result, MagResult)
        return result

    def sensor(self, name: str) -> AccelResult | GyroResult | MagResult:
        """The result for triad ``name``; InputError when the calibration has none."""
        if name not in self.sensors:
            raise InputError(f"The calibration has no '{name}' section (it holds "
                             f"{', '.join(self.sensors)}).")
        return self.sensors[name]

    def to_dict(self) -> dict[str, Any]:
        """The calibration file's document (docs/calibration-file.md)."""
        doc: dict[str, Any] = {
            "fieldcal": 1,  # the layout version (docs/calibration-file.md)
            "software": self.software,
            "created": self.created,
            "sensors": {name: result.to_dict() for name, result in self.sensors.items()},
        }
        if self.source is not None:
            doc["source"] = self.source
        if self.input is not None:
            doc["input"] = dict(self.input)
        return doc

    @staticmethod
    def from_dict(doc: Mapping[str, Any]) -> Calibration:
        """From a calibration document: the one validation of every reader (apply, export,
        report). FormatError when the document breaks the schema or holds a non-finite number
        (:func:`fieldcal.calibration.calfile.validate`), or when a correction could not be a
        calibration (non-finite, singular, out of range; an accelerometer's outside its model)."""
        from fieldcal.calibration import calfile  # noqa: PLC0415 - the schema only when reading

        calfile.validate(dict(doc))
        return Calibration._from_valid(doc)

    @staticmethod
    def _from_valid(doc: Mapping[str, Any]) -> Calibration:
        """From a document :func:`fieldcal.calibration.calfile.validate` accepted."""
        return Calibration(
            sensors={name: RESULTS[name].from_dict(section)
                     for name, section in doc["sensors"].items()},
            source=doc.get("source"), input=doc.get("input"), software=doc["software"],
            created=doc["created"])

    def save(self, path: str | Path) -> None:
        """Write the calibration file atomically (validated against the schema first)."""
        from fieldcal.calibration import calfile  # noqa: PLC0415 - the file layer only when saving

        calfile.write(Path(path), self.to_dict())

    @staticmethod
    def load(path: str | Path) -> Calibration:
        """Read and validate a calibration file."""
        from fieldcal.calibration import calfile  # noqa: PLC0415

        source = Path(path)
        doc = calfile.read(source)  # validated there
        try:
            return Calibration._from_valid(doc)
        except FormatError as err:
            raise FormatError(f"{source}: {err}") from err
