"""The temperature terms in PX4's and ArduPilot's thermal-compensation parameters.

Both flight stacks subtract a bias polynomial of the sensor's temperature from its readings
(m/s², rad/s) before their offsets and scales, the temperature clamped to a calibrated range:

- PX4 (PX4/PX4-Autopilot src/modules/temperature_compensation/TemperatureCompensation.cpp,
  ``calc_thermal_offsets_3D``; parameters in temp_comp_params_accel_0.yaml, _gyro_0.yaml):
  ``offset = X0 + X1·dT + X2·dT² + X3·dT³``, ``dT = clamp(T, TMIN, TMAX) − TREF``, subtracted
  with the ``CAL_*_OFF`` offset (src/lib/sensor_calibration/Accelerometer.hpp, ``Correct``:
  ``(data − thermal_offset − offset) ⊙ scale``). Enabled by TC_A_ENABLE / TC_G_ENABLE;
  TC_A0_ID / TC_G0_ID must hold the sensor's device ID.
- ArduPilot (ArduPilot/ardupilot libraries/AP_InertialSensor/AP_InertialSensor_tempcal.cpp,
  ``correct_sensor``): ``v −= P(T − tmid) − P(CALTEMP − tmid)`` with
  ``P(τ) = (c₁τ + c₂τ² + c₃τ³)·1e-6``, the coefficients INS_TCAL1_ACC1..3 and _GYR1..3 stored
  times 1e6, ``tmid = (TMIN + TMAX)/2``, T clamped to [TMIN, TMAX]; the correction is off
  when ``tmid ≤ 0``. INS_ACC1_CALTEMP / INS_GYR1_CALTEMP: the temperature the offsets hold.

fieldcal's reference temperature is the middle of its range, ArduPilot's ``tmid``; the
offsets written with the terms are the bias at that temperature (the terms' c₀, and the
accelerometer's matrix fitted with them), so PX4's X0 is 0 and ArduPilot's CALTEMP is
``tmid``. Neither holds a temperature-dependent scale: it is reported as dropped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from fieldcal.calibration import AccelResult, GyroResult
from fieldcal.model import AccelModel

#: ArduPilot stores its coefficients times this (AP_InertialSensor_tempcal.cpp SCALE_FACTOR).
ARDUPILOT_SCALE = 1.0e6
#: The highest order each stack holds.
STACK_ORDER = 3
#: The prefix of each triad's parameters.
PX4_PREFIX = {"accel": "TC_A", "gyro": "TC_G"}
ARDUPILOT_NAME = {"accel": "ACC", "gyro": "GYR"}


def thermal_of(result: Any) -> Any:
    """Return a result's temperature terms (``ThermalTerms``), or None."""
    return getattr(result, "thermal", None)


def at_reference(result: Any) -> Any:
    """Return the result corrected at its reference temperature (itself without terms).

    The accelerometer's model becomes the one fitted with the terms (their matrix and c₀); the
    gyro's offset their c₀ (which a fit makes its offset already).
    """
    terms = thermal_of(result)
    if isinstance(result, GyroResult) and terms is not None:
        return replace(result, offset=np.array(terms.bias[0]))
    if terms is None or not isinstance(result, AccelResult):
        return result
    matrix = result.matrix if terms.matrix is None else terms.matrix
    return replace(result, model=AccelModel.from_correction(matrix, terms.bias[0]))


def coefficients(terms: Any, k_raw: float) -> np.ndarray:
    """Return c₁..c₃ (3, 3), the target's unit per °C^k (rows of x, y, z), zeros past K."""
    found = np.zeros((STACK_ORDER, 3))
    found[:terms.order] = np.asarray(terms.bias[1:]) * k_raw
    return found


def px4_lines(found: Mapping[str, Any], k_raw: Mapping[str, float]) -> list[str]:
    """Return PX4's TC_* parameter lines (QGroundControl .params) of the triads with terms."""
    lines: list[str] = []
    for name, result in found.items():
        terms = thermal_of(result)
        if terms is None or name not in PX4_PREFIX:
            continue
        prefix = PX4_PREFIX[name]
        lines += [f"1\t1\t{prefix}_ENABLE\t1\t6",
                  f"# {prefix}0_ID: set it to the sensor's device ID (CAL_*0_ID) before use.",
                  f"1\t1\t{prefix}0_ID\t0\t6",
                  f"1\t1\t{prefix}0_TREF\t{terms.reference_c:.9g}\t9",
                  f"1\t1\t{prefix}0_TMIN\t{terms.range_c[0]:.9g}\t9",
                  f"1\t1\t{prefix}0_TMAX\t{terms.range_c[1]:.9g}\t9"]
        table = np.vstack([np.zeros(3), coefficients(terms, k_raw[name])])
        for order, row in enumerate(table):
            lines += [f"1\t1\t{prefix}0_X{order}_{axis}\t{value:.9g}\t9"
                      for axis, value in enumerate(row)]
    return lines


def _ardupilot_held(found: Mapping[str, Any]) -> dict[str, Any]:
    """Return the terms ArduPilot takes: one range per IMU, the accelerometer's when both differ."""
    held = {name: terms for name, result in found.items()
            if (terms := thermal_of(result)) is not None and name in ARDUPILOT_NAME
            and terms.reference_c > 0}
    if not held:
        return held
    first = next(iter(held.values()))
    return {name: terms for name, terms in held.items() if terms.range_c == first.range_c}


def ardupilot_lines(found: Mapping[str, Any], k_raw: Mapping[str, float]) -> list[str]:
    """Return ArduPilot's INS_TCAL1_* and CALTEMP lines (.param) of the triads with terms."""
    held = _ardupilot_held(found)
    if not held:
        return []
    low, high = next(iter(held.values())).range_c
    lines = ["INS_TCAL1_ENABLE,1", f"INS_TCAL1_TMIN,{low:.9g}", f"INS_TCAL1_TMAX,{high:.9g}"]
    for name, terms in held.items():
        table = coefficients(terms, k_raw[name]) * ARDUPILOT_SCALE
        for order, row in enumerate(table, start=1):
            lines += [f"INS_TCAL1_{ARDUPILOT_NAME[name]}{order}_{axis},{value:.9g}"
                      for axis, value in zip("XYZ", row, strict=True)]
        # The offsets hold the bias at the reference, ArduPilot's tmid: no second term.
        lines.append(f"INS_{ARDUPILOT_NAME[name]}1_CALTEMP,{terms.reference_c:.9g}")
    return lines


def dropped_terms(found: Mapping[str, Any], fmt: str) -> list[tuple[str, str]]:
    """Return (triad, what) for each temperature term ``fmt`` cannot hold."""
    dropped = []
    for name, result in found.items():
        terms = thermal_of(result)
        if terms is None or fmt == "json":
            continue
        about = (f"over {terms.range_c[0]:.1f} to {terms.range_c[1]:.1f} °C, reference "
                 f"{terms.reference_c:.1f} °C")
        if fmt in ("px4", "ardupilot") and isinstance(result, (AccelResult, GyroResult)):
            if terms.scale is not None:
                dropped.append((name, f"the scale's temperature slope (largest "
                                f"{np.max(np.abs(terms.scale)):.3g} per °C) is dropped: {fmt} "
                                "has no term for it"))
            if fmt == "ardupilot" and terms.reference_c <= 0:
                dropped.append((name, f"the temperature terms ({about}) are dropped: ArduPilot "
                                "turns them off at a reference of 0 °C or below"))
            elif fmt == "ardupilot" and name not in _ardupilot_held(found):
                dropped.append((name, f"the temperature terms ({about}) are dropped: ArduPilot "
                                "holds one range per IMU, and the accelerometer's differs"))
            continue
        dropped.append((name, f"the temperature terms (order {terms.order}, {about}) are "
                        f"dropped: {fmt} has no term for them; the offset is the one fitted "
                        "without temperature"))
    return dropped
