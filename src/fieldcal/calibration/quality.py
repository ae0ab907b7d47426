"""What judges each calibration: the quality records its result carries.

Norm errors, coverage, poses dropped, rotation residuals, field-norm spread, as the file
stores them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from fieldcal import stats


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
        """Return the file's ``{rms, max_abs}`` object."""
        return {"rms": self.rms, "max_abs": self.max_abs}

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> ErrorSummary | None:
        """Read a ``{rms, max_abs}`` object; None for None."""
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
        """Return the file's ``{interval, reason}`` object."""
        return {"interval": list(self.interval), "reason": self.reason}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DroppedPose:
        """Read an ``{interval, reason}`` object."""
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

    def to_dict(self) -> dict[str, Any]:
        """Return the file's ``sensors.accel.quality`` object.

        The Birge ratio and ``inflated`` are in its section's ``uncertainty``.
        """
        coverage = self.coverage
        return {
            "residual": None if self.residual is None else self.residual.to_dict(),
            "cross_validated": (None if self.cross_validated is None
                                else self.cross_validated.to_dict()),
            "cross_validated_weak_folds": self.weak_folds,
            "before": None if self.before is None else self.before.to_dict(),
            "coverage": None if coverage is None else {
                "poses": coverage.poses,
                "condition_number": _finite_or_none(coverage.condition_number),
                "verdict": coverage.verdict,
                "octants": coverage.octants,
                "advice": list(coverage.advice),
            },
            "dropped": [d.to_dict() for d in self.dropped],
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any], uncertainty: Mapping[str, Any]) -> AccelQuality:
        """Read a ``sensors.accel.quality`` object and its section's ``uncertainty``."""
        coverage = data.get("coverage")
        birge = uncertainty.get("birge_ratio")
        return AccelQuality(
            residual=ErrorSummary.from_dict(data.get("residual")),
            cross_validated=ErrorSummary.from_dict(data.get("cross_validated")),
            weak_folds=int(data.get("cross_validated_weak_folds", 0)),
            before=ErrorSummary.from_dict(data.get("before")),
            coverage=None if coverage is None else CoverageSummary(
                poses=int(coverage["poses"]),
                condition_number=(math.inf if coverage["condition_number"] is None
                                  else float(coverage["condition_number"])),
                verdict=coverage["verdict"], octants=int(coverage.get("octants", 0)),
                advice=tuple(coverage.get("advice", ()))),
            dropped=tuple(map(DroppedPose.from_dict, data.get("dropped", []))),
            birge_ratio=math.nan if birge is None else float(birge),
            inflated=bool(uncertainty.get("inflated", False)))

def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None

class RotationQuality(NamedTuple):
    """What judges a gyro calibration: per-motion rotation residuals, degrees."""

    fitted: ErrorSummary | None  #: the angle between measured and predicted 'up' after a motion
    cross_validated: ErrorSummary | None  #: the same, each motion left out of the fit
    motions: int  #: motions used
    skipped: int = 0  #: motions not used (over a gap in the time stamps)

    def to_dict(self) -> dict[str, Any]:
        """Return the file's ``quality.rotation`` object."""
        return {"fitted_deg": None if self.fitted is None else self.fitted.to_dict(),
                "cross_validated_deg": (None if self.cross_validated is None
                                        else self.cross_validated.to_dict()),
                "motions": self.motions, "skipped": self.skipped}

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> RotationQuality:
        """Read a ``quality.rotation`` object."""
        return RotationQuality(fitted=ErrorSummary.from_dict(data.get("fitted_deg")),
                               cross_validated=ErrorSummary.from_dict(
                                   data.get("cross_validated_deg")),
                               motions=int(data.get("motions", 0)),
                               skipped=int(data.get("skipped", 0)))


class HoldsQuality(NamedTuple):
    """How far the gyro's static holds scatter about its model (the file's ``quality.holds``).

    Each hold's mean against what the model reads there (the bias, the known vertical Earth
    rate, ``G f`` where G was chosen), weighted by its variance from the holds' pooled noise.
    """

    birge_ratio: float  #: √(χ²/dof); ≈ 1 when the noise explains the scatter; NaN without dof
    dof: int  #: three per hold less the model's terms the holds fit (3 for b, 12 with G)
    #: The bias 1σ were scaled up by the Birge ratio (χ² above its 99th percentile, no G: the
    #: joint fit's 1σ with G come from its residuals, which hold the scatter already).
    bias_scaled: bool

    def to_dict(self) -> dict[str, Any]:
        """Return the file's ``quality.holds`` object."""
        return {"birge_ratio": _finite_or_none(self.birge_ratio), "dof": self.dof,
                "bias_scaled": self.bias_scaled}

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> HoldsQuality | None:
        """Read a ``quality.holds`` object; None for None (a file without one)."""
        if data is None:
            return None
        birge = data["birge_ratio"]
        return HoldsQuality(birge_ratio=math.nan if birge is None else float(birge),
                            dof=int(data["dof"]), bias_scaled=bool(data["bias_scaled"]))


class HoldResiduals(NamedTuple):
    """Each static hold's gyro mean less the fit's prediction, calibrated frame, °/s.

    What the report's figure draws (not in the file: a result read from one has none). Rows
    are the holds of two blocks or more, in the order held.
    """

    #: (P, 3) through the fit without G: ``M (h − b) − e``, e the known vertical Earth rate.
    before_deg_s: np.ndarray
    #: (P, 3) through the result's own model: ``M (h − b) − G f − e`` where G was chosen,
    #: else the same as ``before_deg_s``.
    after_deg_s: np.ndarray
    noise_deg_s: np.ndarray  #: (P, 3) 1σ of each hold's mean from the holds' pooled noise


class RateTableQuality(NamedTuple):
    """What judges a rate-table gyro calibration.

    The rate-norm fit of its static attitudes (``fieldcal.gyro.fit_rate_table``).
    """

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
        """Held-out RMS norm error over the reference; None when not determined."""
        cv = self.norm_error_cross_validated
        return None if cv is None else cv.rms / self.reference_rad_s

    def to_dict(self) -> dict[str, Any]:
        """Return the file's ``quality.rate_table`` object."""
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
        """Read a ``quality.rate_table`` object; None for None."""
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
    """What judges a magnetometer calibration.

    The spread (std / mean) of the calibrated field norm, dimensionless.
    """

    spread: float  #: over the fitted samples
    cross_validated: float | None  #: each block of contiguous samples predicted without it
    before: float | None  #: of the raw norm, about the raw samples' mean
    coverage: MagCoverage
    samples: int  #: samples fitted
    method: str  #: the ellipsoid estimate: 'lg' (Li–Griffiths) or 'als' (bias-corrected)
    dip: Dip | None = None
    dropped: tuple[DroppedPose, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """Return the file's ``sensors.mag.quality`` object."""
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
        """Read a ``sensors.mag.quality`` object."""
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
