"""What changed between two calibrations of one unit, each change against its error bars.

Each parameter both calibrations hold is compared: its change b − a in its own unit, and in
units of the combined 1σ, √(σ_a² + σ_b²) (the two fits are independent). A change is
significant beyond SIGNIFICANT_SIGMA. Pure: two :class:`~fieldcal.calibration.Calibration`
objects in, a frozen :class:`Comparison` out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fieldcal.calibration import (
    MISALIGNMENT_TERMS,
    AccelResult,
    Calibration,
    GyroResult,
    MagResult,
)
from fieldcal.model import PARAMETER_NAMES

#: A change counts as significant beyond this many combined σ. A calibration compares some
#: 30 parameters at once: at 3σ a unit that did not change is flagged by chance in about
#: 1 − 0.9973³⁰ ≈ 8 % of comparisons (at 2σ, in 75 %), while a real drift of 4σ or more is
#: caught at least 84 % of the time per parameter.
SIGNIFICANT_SIGMA = 3.0
#: Below this (relative to the values) a difference with no σ is rounding, not a change.
EXACT_TOLERANCE = 1e-12


@dataclass(frozen=True, kw_only=True)
class Change:
    """One parameter of one sensor in both calibrations.

    Attributes
    ----------
    sensor : {"accel", "gyro", "mag"}
    parameter : str
        Its name (``bx``, ``scale y``, ``misalignment xy``, ``matrix 1,2``).
    unit : str
        Of ``a``, ``b`` and their σ.
    a, b : float
        The values in calibration A and in B.
    sigma_a, sigma_b : float
        Their 1σ (0 where the fit held the parameter fixed).
    """

    sensor: str
    parameter: str
    unit: str
    a: float
    b: float
    sigma_a: float
    sigma_b: float

    @property
    def delta(self) -> float:
        """Change B − A, in ``unit``."""
        return self.b - self.a

    @property
    def sigma(self) -> float:
        """√(σ_a² + σ_b²), in ``unit``."""
        return math.hypot(self.sigma_a, self.sigma_b)

    @property
    def in_sigma(self) -> float:
        """The change in combined σ; ±inf for a change with no σ, 0 for none."""
        if self.sigma > 0:
            return self.delta / self.sigma
        scale = max(abs(self.a), abs(self.b), 1e-300)
        return 0.0 if abs(self.delta) <= EXACT_TOLERANCE * scale else math.copysign(
            math.inf, self.delta)

    @property
    def significant(self) -> bool:
        """|change| > SIGNIFICANT_SIGMA combined σ."""
        return abs(self.in_sigma) > SIGNIFICANT_SIGMA


@dataclass(frozen=True, kw_only=True)
class Comparison:
    """Every change between calibrations A and B.

    Attributes
    ----------
    changes : tuple of Change
        Per sensor both hold, in the file's order.
    notes : tuple of str
        Sensors held by one only, or not comparable (different raw units).
    """

    changes: tuple[Change, ...]
    notes: tuple[str, ...]

    @property
    def significant(self) -> tuple[Change, ...]:
        """The changes beyond SIGNIFICANT_SIGMA, largest first."""
        found = [c for c in self.changes if c.significant]
        return tuple(sorted(found, key=lambda c: -abs(c.in_sigma)))


def _rows(sensor: str, names: list[str], unit: list[str], a: np.ndarray, b: np.ndarray,
          sa: np.ndarray, sb: np.ndarray) -> list[Change]:
    return [Change(sensor=sensor, parameter=name, unit=u, a=float(x), b=float(y),
                   sigma_a=float(s), sigma_b=float(t))
            for name, u, x, y, s, t in zip(names, unit, a, b, sa, sb, strict=True)]


def _accel(a: AccelResult, b: AccelResult) -> list[Change]:
    raw = a.units
    units = [raw] * 3 + [f"{raw}/(m/s^2)"] * 3 + ["rad"] * 3
    return _rows("accel", list(PARAMETER_NAMES), units, a.model.as_vector(),
                 b.model.as_vector(), a.sigma, b.sigma)


def _gyro(a: GyroResult, b: GyroResult) -> list[Change]:
    raw = a.units
    names = ([f"bias {c}" for c in "xyz"] + [f"scale {c}" for c in "xyz"]
             + [f"misalignment {t}" for t in MISALIGNMENT_TERMS])
    units = [raw] * 3 + [f"{raw}/(rad/s)"] * 3 + ["rad"] * 6
    values = [np.concatenate([r.offset, r.scale, r.misalignment]) for r in (a, b)]
    sigmas = [np.concatenate([r.bias_sigma, r.scale_sigma, r.misalignment_sigma])
              for r in (a, b)]
    return _rows("gyro", names, units, values[0], values[1], sigmas[0], sigmas[1])


def _mag(a: MagResult, b: MagResult) -> list[Change]:
    raw = a.units
    names = ([f"offset {c}" for c in "xyz"]
             + [f"matrix {i + 1},{j + 1}" for i in range(3) for j in range(3)])
    units = [raw] * 3 + [f"{a.calibrated_units}/{raw}"] * 9
    values = [np.concatenate([r.offset, r.correction.ravel()]) for r in (a, b)]
    sigmas = [np.concatenate([r.offset_sigma, r.correction_sigma.ravel()]) for r in (a, b)]
    return _rows("mag", names, units, values[0], values[1], sigmas[0], sigmas[1])


def _comparable(name: str, a: AccelResult | GyroResult | MagResult,
                b: AccelResult | GyroResult | MagResult) -> str | None:
    """Why two results of one sensor cannot be compared parameter by parameter, or None."""
    if a.units != b.units:
        return (f"{name}: A's raw readings are in {a.units}, B's in {b.units}: their "
                "parameters are not comparable")
    if isinstance(a, MagResult) and isinstance(b, MagResult) and (
            a.calibrated_units != b.calibrated_units or a.aligned != b.aligned):
        return (f"mag: A and B are calibrated to different fields or frames ({a.reference}, "
                f"{b.reference}): their matrices are not comparable")
    return None


def compare(a: Calibration, b: Calibration) -> Comparison:
    """Compare calibration ``b`` against ``a`` (an earlier one)."""
    changes: list[Change] = []
    notes: list[str] = []
    for name in a.sensors:
        if name not in b.sensors:
            notes.append(f"{name}: in A only, not compared")
            continue
        first, second = a.sensor(name), b.sensor(name)
        reason = _comparable(name, first, second)
        if reason is not None:
            notes.append(reason)
        elif isinstance(first, AccelResult) and isinstance(second, AccelResult):
            changes += _accel(first, second)
        elif isinstance(first, GyroResult) and isinstance(second, GyroResult):
            changes += _gyro(first, second)
        elif isinstance(first, MagResult) and isinstance(second, MagResult):
            changes += _mag(first, second)
    notes += [f"{name}: in B only, not compared" for name in b.sensors if name not in a.sensors]
    return Comparison(changes=tuple(changes), notes=tuple(notes))
