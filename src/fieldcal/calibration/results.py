"""The result of each triad's calibration, validated and read-only, applied to raw readings.

An :class:`AccelResult`, a :class:`GyroResult` or a :class:`MagResult` carries the correction
``calibrated = matrix @ (raw - offset)``, the model parameters with their 1σ, and what judges
the fit (``quality``, :mod:`fieldcal.calibration.quality`). ``to_dict`` and ``from_dict`` are
its section of the calibration file (docs/calibration-file.md).

Examples
--------
>>> import numpy as np
>>> from fieldcal.model import AccelModel
>>> model = AccelModel(bias=[0.1, 0.0, -0.1], scale=[1.0, 1.01, 0.99],
...                    alpha=0.0, beta=0.0, gamma=0.0)
>>> result = AccelResult.from_model(model, units="m/s^2", reference_norm=9.80665)
>>> result.apply([0.1, 0.0, 9.80665 * 0.99 - 0.1]).round(6).tolist()
[0.0, 0.0, 9.80665]
>>> AccelResult.from_dict(result.to_dict()).matrix.tolist() == result.matrix.tolist()
True
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from fieldcal.calibration.quality import (
    AccelQuality,
    HoldResiduals,
    HoldsQuality,
    MagQuality,
    RateTableQuality,
    RotationQuality,
    _finite_or_none,
)
from fieldcal.errors import FieldcalWarning, FitError, FormatError
from fieldcal.model import ANGLES, BIAS, PARAMETER_NAMES, SCALE, AccelModel, ModelKind

if TYPE_CHECKING:
    from fieldcal.calibration.thermal import ThermalTerms

ANGLE_NAMES = PARAMETER_NAMES[ANGLES]

#: Units of the spans a result lists (``intervals``, dropped spans): seconds, or sample indices
#: for a log without time stamps.
INTERVAL_UNITS = ("s", "samples")
#: The gyro models a result may hold (fieldcal.gyro.GYRO_MODELS, as the schema lists them).
GYRO_KINDS = ("full", "rotation-scale", "scale")


def _frozen(owner: str, name: str, values: object, shape: tuple[int, ...], *,
            finite: bool = False) -> np.ndarray:
    """Return ``values`` as a read-only float array of ``shape``.

    ``values`` as a read-only float array of ``shape``, copied (the caller's array stays its
    own); ValueError naming ``owner.name`` when the shape differs or, with ``finite``, when a
    number is not finite.
    """
    array = np.array(values, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{owner}.{name}: expected shape {shape}, got {array.shape}.")
    if finite and not np.all(np.isfinite(array)):
        raise ValueError(f"{owner}.{name}: expected finite numbers, got {array.tolist()}.")
    array.setflags(write=False)
    return array


def _text(owner: str, name: str, value: object, allowed: tuple[str, ...] = ()) -> str:
    """``value``, a string (one of ``allowed`` when given); ValueError naming ``owner.name``."""
    if not isinstance(value, str) or (allowed and value not in allowed):
        expected = f"one of {', '.join(allowed)}" if allowed else "a string"
        raise ValueError(f"{owner}.{name}: expected {expected}, got {value!r}.")
    return value


def _norm(owner: str, name: str, value: object) -> float:
    """``value`` as a positive finite float; ValueError naming ``owner.name``."""
    number = float(value)  # type: ignore[arg-type]  # any number; TypeError for the rest
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f"{owner}.{name}: expected a positive finite norm, got {number}.")
    return number


def _set(result: object, **values: object) -> None:
    """Set fields of a frozen result while it is made (its __post_init__)."""
    for name, value in values.items():
        object.__setattr__(result, name, value)


def _corrected(raw: np.ndarray, matrix: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """M (raw − b) for raw readings of shape (3,) or (..., 3)."""
    values = np.asarray(raw, dtype=float)
    if values.shape[-1:] != (3,):
        raise ValueError(f"Expected raw readings of shape (3,) or (..., 3), got {values.shape}.")
    calibrated: np.ndarray = (values - offset) @ matrix.T
    return calibrated


class _Correction:
    """The correction the gyro's and the magnetometer's results share.

    What the gyro's and the magnetometer's results share: calibrated = M (raw − offset),
    M stored as ``correction`` (rad/s for the gyro, the field's unit for the magnetometer).
    """

    correction: np.ndarray
    offset: np.ndarray

    def _check_correction(self) -> None:
        """M and b read-only copies of shapes (3, 3) and (3,), finite; ValueError otherwise."""
        owner = type(self).__name__
        _set(self, correction=_frozen(owner, "correction", self.correction, (3, 3),
                                      finite=True),
             offset=_frozen(owner, "offset", self.offset, (3,), finite=True))

    @property
    def matrix(self) -> np.ndarray:
        """M, shape (3, 3), read-only: calibrated = M (raw − offset)."""
        return self.correction

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrate raw readings of shape (3,) or (..., 3).

        Calibrated readings (platform frame when aligned) of raw readings of shape (3,) or
        (..., 3).
        """
        return _corrected(raw, self.correction, self.offset)


#: Bounds on a correction read from a file, so that applying it to any reading a log may hold
#: (up to 1e100, as the readers accept) stays finite: M's singular values (calibrated units per
#: raw unit), its condition number (beyond it M⁻¹, which export and the report use, has few
#: correct digits), and |b| (raw units).
MATRIX_RANGE = (1e-100, 1e100)
MAX_CONDITION = 1e12
MAX_OFFSET = 1e100


def _correction(name: str, data: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Return M and b of a triad's ``correction`` object, checked.

    M and b of a triad's ``correction`` object; FormatError, with the reason, when they
    could not be a calibration: non-finite, an offset or matrix beyond MAX_OFFSET or
    MATRIX_RANGE, or a matrix singular in floats (a zero or subnormal diagonal included).
    """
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
    calibrated_offset : ndarray, shape (3,)
        M·b, m/s², read-only: the offset the correction subtracts in the calibrated frame
        (calibrated = M raw − M·b). Derived when the result is made.
    calibrated_offset_sigma : ndarray, shape (3,)
        Its 1σ, m/s², propagated exactly (first order) from ``covariance``.
    thermal : ThermalTerms or None
        The temperature terms the poses chose (``apply`` uses them with a temperature);
        None: none were fitted or chosen.

    Raises
    ------
    ValueError
        When a field has the wrong shape or type, the model or the norm is not finite, or a
        unit is not one a result may hold; arrays are stored as read-only copies.
    """

    SENSOR = "accel"
    #: The unit calibrated readings are in.
    calibrated_units = "m/s^2"

    model: AccelModel
    kind: ModelKind = ModelKind.FULL
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((9, 9)))
    units: str = "m/s^2"
    reference_norm: float = 9.80665
    intervals: tuple[tuple[float, float], ...] = ()
    intervals_unit: str = "s"
    quality: AccelQuality = field(
        default_factory=lambda: AccelQuality(residual=None, cross_validated=None))
    thermal: ThermalTerms | None = None
    calibrated_offset: np.ndarray = field(init=False)
    calibrated_offset_sigma: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        """Validate the fields, store read-only copies, derive M·b and its 1σ."""
        owner = "AccelResult"
        if not isinstance(self.model, AccelModel):
            raise ValueError(f"{owner}.model: expected an AccelModel, got {self.model!r}.")
        if not np.all(np.isfinite(self.model.as_vector())):
            raise ValueError(f"{owner}.model: expected finite parameters, got "
                             f"{self.model.as_vector().tolist()}.")
        if not isinstance(self.kind, ModelKind):
            raise ValueError(f"{owner}.kind: expected a ModelKind, got {self.kind!r}.")
        covariance = _frozen(owner, "covariance", self.covariance, (9, 9))
        offset, sigma = _calibrated_offset(self.model, covariance)
        _set(self, covariance=covariance, units=_text(owner, "units", self.units),
             reference_norm=_norm(owner, "reference_norm", self.reference_norm),
             intervals=tuple((float(a), float(b)) for a, b in self.intervals),
             intervals_unit=_text(owner, "intervals_unit", self.intervals_unit,
                                  INTERVAL_UNITS),
             calibrated_offset=offset, calibrated_offset_sigma=sigma)

    @staticmethod
    def from_model(model: AccelModel, *, units: str, reference_norm: float,
                   kind: ModelKind = ModelKind.FULL) -> AccelResult:
        """Make the result of a known model (no fit: zero uncertainty, no quality figures)."""
        return AccelResult(model=model, kind=kind, units=units,
                           reference_norm=float(reference_norm))

    @property
    def matrix(self) -> np.ndarray:
        """M, shape (3, 3), m/s² per raw unit (a new array): calibrated = M (raw − offset)."""
        matrix: np.ndarray = self.model.correction
        return matrix

    @property
    def offset(self) -> np.ndarray:
        """b, shape (3,), raw units, read-only."""
        return self.model.bias

    @property
    def sigma(self) -> np.ndarray:
        """1σ of ``model.as_vector()``, shape (9,) (a new array)."""
        sigma: np.ndarray = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return sigma

    @property
    def calibrated_norm(self) -> float:
        """The norm calibrated readings have at rest (gravity), m/s²."""
        return self.reference_norm

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated accelerations, m/s², for raw readings of shape (3,) or (..., 3)."""
        return _corrected(raw, self.matrix, self.offset)

    def to_dict(self) -> dict[str, Any]:
        """Return the ``sensors.accel`` object of the calibration file."""
        model, sigma, quality = self.model, self.sigma, self.quality
        return {
            "units": {"raw": self.units, "calibrated": self.calibrated_units},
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
            "quality": quality.to_dict(),
            # Only where there are terms, so that a calibration without them keeps its file.
            **({} if self.thermal is None else {"thermal": self.thermal.to_dict()}),
        }

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> AccelResult:
        """Make the result of a ``sensors.accel`` object (schema-valid).

        From a ``sensors.accel`` object (schema-valid); FormatError when M breaks the model's
        zero pattern (not an accelerometer calibration in fieldcal's convention).
        """
        model = _accel_model(data)
        uncertainty = data.get("uncertainty", {})
        covariance = np.array(uncertainty.get("covariance") or [], dtype=float)
        if covariance.shape != (9, 9):
            covariance = np.diag(np.concatenate([
                uncertainty["bias"], uncertainty["scale"],
                [uncertainty["nonorthogonality"][k] for k in ANGLE_NAMES]]) ** 2)
        return AccelResult(
            model=model,
            kind=ModelKind(data.get("model", {}).get("kind", "full")),
            covariance=covariance,
            units=data["units"]["raw"],
            reference_norm=float(data["reference_norm"]),
            intervals=tuple((float(a), float(b)) for a, b in data.get("intervals", [])),
            intervals_unit=data.get("intervals_unit", "s"),
            quality=AccelQuality.from_dict(data.get("quality", {}), uncertainty),
            thermal=_thermal(data))


def _thermal(data: Mapping[str, Any]) -> ThermalTerms | None:
    """Return a sensor object's temperature terms, None without (their module only then)."""
    if data.get("thermal") is None:
        return None
    from fieldcal.calibration.thermal import ThermalTerms  # noqa: PLC0415 - only with terms

    return ThermalTerms.from_dict(data["thermal"])


def _calibrated_offset(model: AccelModel,
                       covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return M·b, m/s², shape (3,), and its 1σ, both read-only.

    M·b, m/s², shape (3,), and its 1σ from ``covariance`` (of ``model.as_vector()``), both
    read-only.

    With M = D⁻¹, ∂(M b)/∂b = M and ∂(M b)/∂θ = −M (∂D/∂θ) M b for the scales and angles (D
    is linear in each), so the Jacobian is exact.
    """
    matrix, bias = model.correction, model.bias
    offset = matrix @ bias
    sx, sy, _ = model.scale
    step = np.zeros((6, 3, 3))  # ∂D/∂θ for sx, sy, sz, alpha, beta, gamma
    step[0, 0] = [1.0, 0.0, model.alpha]
    step[1, 1] = [model.beta, 1.0, model.gamma]
    step[2, 2, 2] = 1.0
    step[3, 0, 2], step[4, 1, 0], step[5, 1, 2] = sx, sy, sy
    jacobian = np.concatenate([matrix, -np.einsum("ij,kjl,l->ik", matrix, step, offset)],
                              axis=1)
    variance = np.einsum("ij,jk,ik->i", jacobian, covariance, jacobian)
    sigma = np.sqrt(np.maximum(variance, 0.0))
    offset.setflags(write=False)
    sigma.setflags(write=False)
    return offset, sigma


def _accel_model(data: Mapping[str, Any]) -> AccelModel:
    """Return the model of a ``sensors.accel`` object.

    The model of a ``sensors.accel`` object: its parameters when they give its correction
    (so a file reads back exactly), else derived from the correction, which is authoritative.
    FormatError when the correction is not one (see _correction) or breaks the model's zero
    pattern or positive diagonal.
    """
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


#: Names of the six gyro misalignment terms C_ij = D_ij / D_ii.
MISALIGNMENT_TERMS = ("xy", "xz", "yx", "yz", "zx", "zy")


class GyroGSensitivity(NamedTuple):
    """The gyro's g-sensitivity (the file's ``sensors.gyro.g_sensitivity``).

    ``ω = M (raw − b) − G f``, with ``f`` the calibrated specific force, m/s², from the
    accelerometer at the same instant, accelerometer platform frame.

    Attributes
    ----------
    matrix : ndarray, shape (3, 3)
        G, rad/s per m/s².
    sigma : ndarray, shape (3, 3)
        1σ of each entry of G, rad/s per m/s².
    chosen : bool
        Whether the holds and motions chose it (``gyro.select_g_sensitivity``); a G that was
        not chosen is not applied.
    """

    matrix: np.ndarray
    sigma: np.ndarray
    chosen: bool = True

    def to_dict(self) -> dict[str, Any]:
        """Return the ``sensors.gyro.g_sensitivity`` object of the calibration file."""
        return {"units": "rad/s per m/s^2", "matrix": self.matrix.tolist(),
                "sigma": self.sigma.tolist(), "chosen": self.chosen}

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> GyroGSensitivity | None:
        """Make the record of a ``g_sensitivity`` object (schema-valid), None when absent."""
        if data is None:
            return None
        return GyroGSensitivity(matrix=np.array(data["matrix"], dtype=float),
                                sigma=np.array(data["sigma"], dtype=float),
                                chosen=bool(data["chosen"]))


@dataclass(frozen=True, kw_only=True, eq=False)
class GyroResult(_Correction):
    """A gyroscope calibration (the file's ``sensors.gyro``).

    Ω = M (raw − b) in rad/s, in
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
    kind : {"full", "rotation-scale", "scale"}
        The terms fitted (GYRO_KINDS).
    motion_residual_deg : ndarray, shape (K,)
        Per motion fitted, the angle between the measured 'up' after it and the one this M
        and b predict, degrees (``quality.rotation.fitted`` summarises them); empty when read
        from a file, which keeps the summary only, or on a rate table.
    g_sensitivity : GyroGSensitivity or None
        G of ``ω = M (raw − b) − G f`` where the data chose it; None otherwise.
    holds : HoldsQuality or None
        The static holds' scatter about the model (``quality.holds``); None on a rate table
        or from a file without it.
    hold_residuals : HoldResiduals or None
        Each hold's mean less the fit's prediction, before and after G (the report's
        figure); None when read from a file, which does not keep them, or on a rate table.
    thermal : ThermalTerms or None
        The bias's temperature terms the holds chose; None otherwise.

    Raises
    ------
    ValueError
        When an array has the wrong shape, M or b is not finite, or ``kind`` is not one of
        GYRO_KINDS; arrays are stored as read-only copies.
    """

    SENSOR = "gyro"
    #: The unit calibrated readings are in.
    calibrated_units = "rad/s"
    #: A gyro at rest reads no fixed norm (the Earth's rate is below its noise): no sphere.
    calibrated_norm = None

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
    motion_residual_deg: np.ndarray = field(default_factory=lambda: np.empty(0))
    g_sensitivity: GyroGSensitivity | None = None
    holds: HoldsQuality | None = None
    hold_residuals: HoldResiduals | None = None
    thermal: ThermalTerms | None = None

    def __post_init__(self) -> None:
        """Validate the fields and store read-only copies of the arrays."""
        owner = "GyroResult"
        self._check_correction()
        if self.hold_residuals is not None:
            before = np.array(self.hold_residuals.before_deg_s, dtype=float).reshape(-1, 3)
            _set(self, hold_residuals=HoldResiduals(*(
                _frozen(owner, f"hold_residuals.{name}", values, before.shape)
                for name, values in zip(HoldResiduals._fields, self.hold_residuals,
                                        strict=True))))
        if self.g_sensitivity is not None:
            sensitivity = self.g_sensitivity
            _set(self, g_sensitivity=sensitivity._replace(
                matrix=_frozen(owner, "g_sensitivity.matrix", sensitivity.matrix, (3, 3)),
                sigma=_frozen(owner, "g_sensitivity.sigma", sensitivity.sigma, (3, 3))))
        shapes = {"scale": (3,), "scale_sigma": (3,), "misalignment": (6,),
                  "misalignment_sigma": (6,), "bias_sigma": (3,),
                  "correction_covariance": (9, 9)}
        _set(self, **{name: _frozen(owner, name, getattr(self, name), shape)
                      for name, shape in shapes.items()})
        residuals = np.array(self.motion_residual_deg, dtype=float)
        _set(self, units=_text(owner, "units", self.units),
             kind=_text(owner, "kind", self.kind, GYRO_KINDS),
             motion_residual_deg=_frozen(owner, "motion_residual_deg", residuals,
                                         residuals.shape[:1]))
        if self.rate_table is not None:
            _set(self, rate_table=self.rate_table._replace(predicted_scale_sigma=_frozen(
                owner, "rate_table.predicted_scale_sigma",
                self.rate_table.predicted_scale_sigma, (3,))))

    def to_dict(self) -> dict[str, Any]:
        """Return the ``sensors.gyro`` object of the calibration file."""
        return {
            "units": {"raw": self.units, "calibrated": self.calibrated_units},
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
                                       else self.rate_table.to_dict()),
                        # Only where there is one: a rate table's is its own Birge ratio.
                        **({} if self.holds is None else {"holds": self.holds.to_dict()})},
            # Only where there is one, so that a gyro without it keeps its file.
            **({} if self.g_sensitivity is None
               else {"g_sensitivity": self.g_sensitivity.to_dict()}),
            **({} if self.thermal is None else {"thermal": self.thermal.to_dict()}),
        }

    def apply(self, raw: np.ndarray, specific_force_m_s2: np.ndarray | None = None, *,
              without_g: bool = False) -> np.ndarray:
        """Calibrate raw gyro readings, rad/s, accelerometer platform frame.

        Parameters
        ----------
        raw : ndarray, shape (3,) or (..., 3)
            Raw readings, raw units.
        specific_force_m_s2 : ndarray, shape like ``raw``, optional
            The calibrated accelerometer at the same instants, m/s²: with a chosen
            g-sensitivity, ``G f`` is taken off. Without it the readings are corrected
            without G, with a :class:`~fieldcal.errors.FieldcalWarning` (as the ``apply``
            command warns).
        without_g : bool
            Correct without G on purpose (no warning): ``M (raw − b)`` whatever the file holds.

        Returns
        -------
        ndarray, shape like ``raw``
            ``M (raw − b)``, less ``G f`` where G was chosen and the force is given.
        """
        rate = _corrected(raw, self.correction, self.offset)
        sensitivity = self.g_sensitivity
        if sensitivity is None or not sensitivity.chosen or without_g:
            return rate
        if specific_force_m_s2 is None:
            warnings.warn(FieldcalWarning(
                "the gyro's g-sensitivity needs the calibrated accelerometer at the same "
                "instants (specific_force_m_s2): the gyro is corrected without it "
                "(ω = M (raw − b))"), stacklevel=2)
            return rate
        return np.asarray(rate - np.asarray(specific_force_m_s2, dtype=float)
                          @ sensitivity.matrix.T)

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> GyroResult:
        """Make the result of a ``sensors.gyro`` object (schema-valid).

        From a ``sensors.gyro`` object (schema-valid); FormatError when its correction is not
        one (non-finite, singular, out of range: see _correction).
        """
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
            kind=str(model.get("kind", "full")),
            g_sensitivity=GyroGSensitivity.from_dict(data.get("g_sensitivity")),
            holds=HoldsQuality.from_dict(data.get("quality", {}).get("holds")),
            thermal=_thermal(data))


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

    Raises
    ------
    ValueError
        When an array has the wrong shape, M, b or the norm is not finite, or a unit is not
        one a result may hold; arrays are stored as read-only copies.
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

    def __post_init__(self) -> None:
        """Validate the fields and store read-only copies of the arrays."""
        owner = "MagResult"
        self._check_correction()
        _set(self, offset_sigma=_frozen(owner, "offset_sigma", self.offset_sigma, (3,)),
             correction_sigma=_frozen(owner, "correction_sigma", self.correction_sigma, (3, 3)),
             units=_text(owner, "units", self.units),
             calibrated_units=_text(owner, "calibrated_units", self.calibrated_units),
             reference_norm=_norm(owner, "reference_norm", self.reference_norm),
             reference=_text(owner, "reference", self.reference),
             aligned=bool(self.aligned),
             intervals_unit=_text(owner, "intervals_unit", self.intervals_unit,
                                  INTERVAL_UNITS))

    @property
    def calibrated_norm(self) -> float:
        """The norm calibrated readings have (the reference field), ``calibrated_units``."""
        return self.reference_norm

    def to_dict(self) -> dict[str, Any]:
        """Return the ``sensors.mag`` object of the calibration file."""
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
        """Make the result of a ``sensors.mag`` object (schema-valid).

        From a ``sensors.mag`` object (schema-valid); FormatError when its correction is not
        one (non-finite, singular, out of range: see _correction).
        """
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
