"""The temperature terms of the accelerometer and the gyro, from their poses' temperatures.

A recording with a temperature (``Recording.temperature``) gives each pose its mean
temperature (``static.Pose.temperature_c``). The poses' temperatures are checked here (finite,
°C-looking), then :mod:`fieldcal.thermalfit` fits the terms they support; a fit of order 0
without a scale term is no temperature dependence, and the result holds none (the file is the
one a log without temperature gives).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from fieldcal import static, thermalfit
from fieldcal.calibration.thermal import ThermalTerms
from fieldcal.errors import FieldcalWarning, InputError
from fieldcal.model import AccelModel, ModelKind

#: A column whose unit nothing states and whose median is above this is taken for °F: an IMU
#: outside a heater (PX4's heater holds 55 °C by default) runs below it, and room temperature
#: in °F (68-77) is above it.
FAHRENHEIT_ABOVE_C = 60.0
#: Temperatures outside this range are no sensor's, in °C.
PLAUSIBLE_C = (-60.0, 150.0)
#: A spread of the poses' temperatures below this is constant: no slope can be seen, °C.
CONSTANT_BELOW_C = 0.05


def pose_temperatures(poses: Sequence[static.Pose], source: str,
                      unit: str | None, *, warn: bool = False) -> np.ndarray | None:
    """Return the poses' mean temperatures (P,), °C, checked; None when there are none to fit.

    Parameters
    ----------
    poses : sequence of static.Pose
        The poses fitted.
    source : str
        The log, for messages.
    unit : {None, "stated", "assumed"}
        ``Recording.temperature``: None (no temperature), or how its unit is known.
    warn : bool
        Warn of a temperature constant over the poses (once per log: where it is judged).

    Returns
    -------
    numpy.ndarray or None
        None without a temperature, or with one constant over the poses.

    Raises
    ------
    InputError
        NaN or infinite temperatures, values no sensor has in °C, or an unstated unit that
        looks like °F.
    """
    if unit is None or not poses or any(p.temperature_c is None for p in poses):
        return None
    temps = np.array([p.temperature_c for p in poses], dtype=float)
    if not np.all(np.isfinite(temps)):
        raise InputError(f"{source}: the temperature is NaN or infinite in "
                         f"{int(np.sum(~np.isfinite(temps)))} of {len(temps)} poses: repair the "
                         "temperature column, or rename it so that it is not read.")
    low, high = float(np.min(temps)), float(np.max(temps))
    if unit == "assumed" and float(np.median(temps)) > FAHRENHEIT_ABOVE_C:
        raise InputError(f"{source}: the temperature reads {low:.1f} to {high:.1f}, which looks "
                         "like °F, not °C: name the column temp_f to have it converted, or "
                         "temp_c if it is in °C.")
    if low < PLAUSIBLE_C[0] or high > PLAUSIBLE_C[1]:
        raise InputError(f"{source}: the temperature reads {low:.3g} to {high:.3g} °C, beyond "
                         f"any sensor's {PLAUSIBLE_C[0]:g} to {PLAUSIBLE_C[1]:g} °C: give it in "
                         "°C (a column temp_f is converted from °F).")
    if high - low < CONSTANT_BELOW_C:
        if not warn:
            return None
        warnings.warn(FieldcalWarning(
            f"the temperature is constant ({low:.2f} °C) over the poses: no temperature terms "
            "fitted; record at temperatures a few °C apart for them"), stacklevel=2)
        return None
    return temps


def _terms(fit: thermalfit.ThermalFit, matrix: np.ndarray | None) -> ThermalTerms | None:
    """Return the terms of a fit, None when it chose none."""
    if fit.order == 0 and fit.scale is None:
        return None
    return ThermalTerms(reference_c=fit.reference_c, range_c=fit.range_c, order=fit.order,
                        bias=fit.bias, bias_sigma=fit.bias_sigma, scale=fit.scale,
                        scale_sigma=fit.scale_sigma, matrix=matrix, poses=fit.poses,
                        criterion=fit.criterion, birge_ratio=fit.birge_ratio)


def accel_terms(poses: Sequence[static.Pose], noise_per_sample: np.ndarray, *,
                start: AccelModel, kind: ModelKind, gravity: float, source: str,
                unit: str | None) -> ThermalTerms | None:
    """Fit the accelerometer's temperature terms on its fitted poses.

    Parameters
    ----------
    poses : sequence of static.Pose
        The poses the model was fitted on.
    noise_per_sample : numpy.ndarray, shape (3,)
        The pooled per-axis variance of one sample, raw units².
    start : AccelModel
        The model fitted without temperature.
    kind : ModelKind
        Its terms.
    gravity : float
        The reference norm, m/s².
    source : str
        The log, for messages.
    unit : {None, "stated", "assumed"}
        ``Recording.temperature``.

    Returns
    -------
    ThermalTerms or None
        None without temperatures, or when the poses support no term.
    """
    temps = pose_temperatures(poses, source, unit)
    if temps is None:
        return None
    means = np.array([p.mean for p in poses])
    variance = static.pose_mean_variance(list(poses), noise_per_sample)
    fit = thermalfit.fit_accel(start, means, variance, temps, gravity, kind)
    return _terms(fit, None if fit.model is None else fit.model.correction)


def gyro_fit(holds: Sequence[np.ndarray], temperatures: np.ndarray
             ) -> thermalfit.ThermalFit | None:
    """Fit the gyro's bias polynomial on its holds; None when it supports no slope.

    Parameters
    ----------
    holds : sequence of numpy.ndarray, each shape (B_j, 3)
        Each hold's gyro block means, raw units.
    temperatures : numpy.ndarray, shape (P,)
        Each hold's mean temperature, °C.

    Returns
    -------
    thermalfit.ThermalFit or None
    """
    kept = [j for j, hold in enumerate(holds) if len(hold) >= 2]
    if len(kept) < 3:
        return None
    means = np.array([np.mean(holds[j], axis=0) for j in kept])
    temps = np.asarray(temperatures, dtype=float)[kept]
    fit = thermalfit.fit_bias(means, _hold_variance([holds[j] for j in kept], means, temps),
                              temps, covered_c=temperatures)
    return None if fit.order == 0 else fit


def _hold_variance(holds: Sequence[np.ndarray], means: np.ndarray, temperatures: np.ndarray
                   ) -> np.ndarray:
    """Return each hold mean's variance (P, 3), raw units²: its own noise and a common floor.

    Its own: the scatter of its block means over their count, so that a noisy hold weighs
    less. The floor: what the means scatter about a cubic in T beyond their own noise, per
    axis (the Earth rate, the same in every hold whatever its noise, and any drift): a hold
    whose own noise is small is not trusted beyond it.
    """
    own = np.array([np.var(h, axis=0, ddof=1) / len(h) for h in holds])
    u = temperatures - temperatures.mean()
    span = max(float(np.ptp(u)), 1e-9)
    design = np.vander(u / span, min(thermalfit.MAX_ORDER + 1, len(means) - 1))
    residuals = means - design @ np.linalg.lstsq(design, means, rcond=None)[0]
    floor = np.sum(residuals**2, axis=0) / (len(means) - design.shape[1]) - own.mean(axis=0)
    return np.asarray(own + np.maximum(floor, 0.0) + 1e-300)


def gyro_terms(fit: thermalfit.ThermalFit | None, offset: np.ndarray) -> ThermalTerms | None:
    """Return the gyro's terms, the bias at T_ref being the fitted ``offset`` (raw units)."""
    if fit is None:
        return None
    bias = np.array(fit.bias)
    bias[0] = offset
    return _terms(thermalfit.ThermalFit(
        reference_c=fit.reference_c, range_c=fit.range_c, order=fit.order, bias=bias,
        bias_sigma=fit.bias_sigma, scale=None, scale_sigma=None, model=None,
        criterion=fit.criterion, poses=fit.poses, birge_ratio=fit.birge_ratio), None)


def deviation(fit: thermalfit.ThermalFit | None, temperature_c: float) -> np.ndarray:
    """Return b(T) − b(T_ref) (3,), raw units, of the gyro's fit (zeros without one)."""
    if fit is None:
        return np.zeros(3)
    tau = temperature_c - fit.reference_c
    return np.asarray(sum(fit.bias[k] * tau**k for k in range(1, fit.order + 1)))
