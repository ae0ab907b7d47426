"""A sensor's temperature terms (the file's ``sensors.accel.thermal``, ``sensors.gyro.thermal``).

With ``τ = clamp(T, range_c) − reference_c`` (°C), the bias at temperature T is
``b(T) = Σ_k bias[k] τ^k`` (raw units) and, for the accelerometer, the raw reading's scale grows
by ``1 + scale·τ`` per axis, so that

    accelerometer:  calibrated = matrix · (raw − b(T)) / (1 + scale·τ)
    gyroscope:      ω = M · (raw − b(T))                  (M: the gyro's ``correction.matrix``)

Outside the covered range the terms are not extrapolated: T is clamped to it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldcal.errors import FormatError


def _frozen(values: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    array = np.array(values, dtype=float)
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise ValueError(f"ThermalTerms.{name}: expected finite values of shape {shape}, got "
                         f"{array.shape}.")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, kw_only=True, eq=False)
class ThermalTerms:
    """The temperature dependence of one sensor's bias (and the accelerometer's scale).

    Attributes
    ----------
    reference_c : float
        T_ref, °C: the middle of ``range_c``.
    range_c : tuple of float
        The lowest and highest pose temperature the terms were fitted on, °C.
    order : int
        The bias polynomial's order, 0 to 3, chosen by AICc (0: only the scale depends on T).
    bias : numpy.ndarray, shape (order + 1, 3)
        c_k, raw units per °C^k: row 0 the bias at T_ref.
    bias_sigma : numpy.ndarray, shape (order + 1, 3)
        Their 1σ.
    scale, scale_sigma : numpy.ndarray, shape (3,), or None
        The relative scale change per °C and its 1σ, when the poses chose it.
    matrix : numpy.ndarray, shape (3, 3), or None
        The accelerometer's M at T_ref (fitted with the terms); None for the gyro.
    poses : int
        The poses (holds) fitted.
    criterion : tuple of float
        AICc of bias orders 0..3, then of the chosen order with the scale (inf: not
        determined, or not tried).
    birge_ratio : float
        √(χ²/dof) of the fit with the terms (NaN: not known, as when read from a file).
    """

    reference_c: float
    range_c: tuple[float, float]
    order: int
    bias: np.ndarray
    bias_sigma: np.ndarray
    scale: np.ndarray | None = None
    scale_sigma: np.ndarray | None = None
    matrix: np.ndarray | None = None
    poses: int = 0
    criterion: tuple[float, ...] = ()
    birge_ratio: float = math.nan

    def __post_init__(self) -> None:
        """Validate the shapes and store read-only copies."""
        rows = (int(self.order) + 1, 3)
        object.__setattr__(self, "bias", _frozen(self.bias, rows, "bias"))
        object.__setattr__(self, "bias_sigma", _frozen(self.bias_sigma, rows, "bias_sigma"))
        for name, shape in (("scale", (3,)), ("scale_sigma", (3,)), ("matrix", (3, 3))):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _frozen(getattr(self, name), shape, name))
        low, high = (float(x) for x in self.range_c)
        if not low <= float(self.reference_c) <= high:
            raise ValueError(f"ThermalTerms: reference {self.reference_c} °C outside the range "
                             f"{low}..{high} °C.")
        object.__setattr__(self, "range_c", (low, high))

    def tau(self, temperature_c: np.ndarray) -> tuple[np.ndarray, int]:
        """Return τ (N,), °C, of temperatures clamped to the range, and how many were clamped."""
        t = np.asarray(temperature_c, dtype=float)
        low, high = self.range_c
        clamped = int(np.count_nonzero((t < low) | (t > high)))
        return np.clip(t, low, high) - self.reference_c, clamped

    def bias_at(self, tau_c: np.ndarray) -> np.ndarray:
        """Return b(T) (N, 3), raw units, at τ (N,), °C."""
        tau = np.asarray(tau_c, dtype=float)
        return np.asarray(np.stack([tau**k for k in range(self.order + 1)], axis=1) @ self.bias)

    def growth(self, tau_c: np.ndarray) -> np.ndarray:
        """Return 1 + scale·τ (N, 3) (ones without a scale term)."""
        tau = np.asarray(tau_c, dtype=float)
        if self.scale is None:
            return np.ones((len(tau), 3))
        return np.asarray(1.0 + np.outer(tau, self.scale))

    def to_dict(self) -> dict[str, Any]:
        """Return the ``thermal`` object of the calibration file."""
        doc: dict[str, Any] = {
            "reference_c": self.reference_c, "range_c": list(self.range_c), "order": self.order,
            "bias": {"coefficients": self.bias.tolist(), "sigma": self.bias_sigma.tolist()}}
        if self.scale is not None and self.scale_sigma is not None:
            doc["scale"] = {"slope": self.scale.tolist(), "sigma": self.scale_sigma.tolist()}
        if self.matrix is not None:
            doc["matrix"] = self.matrix.tolist()
        doc["poses"] = self.poses
        doc["criterion"] = [x if math.isfinite(x) else None for x in self.criterion]
        return doc

    @staticmethod
    def from_dict(data: Mapping[str, Any] | None) -> ThermalTerms | None:
        """Make the terms of a ``thermal`` object (schema-valid); None when absent."""
        if data is None:
            return None
        scale = data.get("scale")
        try:
            return ThermalTerms._made(data, scale)
        except ValueError as err:
            raise FormatError(f"its thermal block does not hold together ({err}); recalibrate, "
                              "or remove the block.") from err

    @staticmethod
    def _made(data: Mapping[str, Any], scale: Mapping[str, Any] | None) -> ThermalTerms:
        return ThermalTerms(
            reference_c=float(data["reference_c"]), range_c=tuple(data["range_c"]),
            order=int(data["order"]), bias=data["bias"]["coefficients"],
            bias_sigma=data["bias"]["sigma"],
            scale=None if scale is None else scale["slope"],
            scale_sigma=None if scale is None else scale["sigma"],
            matrix=data.get("matrix"), poses=int(data.get("poses", 0)),
            criterion=tuple(math.inf if x is None else float(x)
                            for x in data.get("criterion", [])))
