"""PX4's and ArduPilot's thermal-compensation parameters, checked against their definitions.

The definitions below are the flight stacks' own, as read in their sources (the URLs); each
test evaluates the stack's formula on the exported parameters and compares it with the
calibration's bias b(T) over a grid of temperatures, clamping outside the range included.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from test_export import document, read_params

from fieldcal import cli, export
from fieldcal.calibration import Calibration, calfile
from fieldcal.calibration.thermal import ThermalTerms
from fieldcal.errors import FieldcalWarning

#: PX4-Autopilot's definitions (names, types, units, formula), as read in its sources.
PX4 = {
    "sources": [
        "https://github.com/PX4/PX4-Autopilot/blob/main/src/modules/temperature_compensation/"
        "temp_comp_params_accel_0.yaml",
        "https://github.com/PX4/PX4-Autopilot/blob/main/src/modules/temperature_compensation/"
        "temp_comp_params_gyro_0.yaml",
        "https://github.com/PX4/PX4-Autopilot/blob/main/src/modules/temperature_compensation/"
        "TemperatureCompensation.cpp",  # calc_thermal_offsets_3D
        "https://github.com/PX4/PX4-Autopilot/blob/main/src/lib/sensor_calibration/"
        "Accelerometer.hpp",  # Correct: (data - _thermal_offset - _offset).emult(_scale)
    ],
    #: int32 parameters (QGroundControl type 6), the rest float (type 9).
    "int32": ("TC_A_ENABLE", "TC_A0_ID", "TC_G_ENABLE", "TC_G0_ID"),
    #: "offset temperature ^k polynomial coefficient", k = 0..3, axes 0..2 (X, Y, Z).
    "coefficients": {prefix: [f"{prefix}0_X{k}_{axis}" for k in range(4) for axis in range(3)]
                     for prefix in ("TC_A", "TC_G")},
    #: reference, minimum and maximum temperature, degC.
    "temperatures": {prefix: [f"{prefix}0_TREF", f"{prefix}0_TMIN", f"{prefix}0_TMAX"]
                     for prefix in ("TC_A", "TC_G")},
    #: the sensor data the offset is subtracted from: m/s² (accel), rad/s (gyro).
    "units": {"TC_A": "m/s^2", "TC_G": "rad/s"},
    "order": 3,
}

#: ArduPilot's definitions, as read in libraries/AP_InertialSensor/AP_InertialSensor_tempcal.cpp.
ARDUPILOT = {
    "source": "https://github.com/ArduPilot/ardupilot/blob/master/libraries/AP_InertialSensor/"
              "AP_InertialSensor_tempcal.cpp",
    "names": ["INS_TCAL1_ENABLE", "INS_TCAL1_TMIN", "INS_TCAL1_TMAX"]
    + [f"INS_TCAL1_{s}{k}_{a}" for s in ("ACC", "GYR") for k in (1, 2, 3) for a in "XYZ"],
    "caltemp": ["INS_ACC1_CALTEMP", "INS_GYR1_CALTEMP"],  # degC, the offsets' temperature
    "scale_factor": 1.0e6,  # SCALE_FACTOR: parameters hold the coefficients times this
    "temperature_range_c": (-70, 80),  # TMIN/TMAX @Range
    "order": 3,  # polynomial_eval: (c[0] + (c[1] + c[2]*tdiff)*tdiff)*tdiff, no constant
    "units": {"ACC": "m/s^2", "GYR": "rad/s"},
}

#: Order-3 terms, raw units per °C^k (accel in g, gyro in deg/s: the document's units).
ACCEL_TERMS = [[0.002, -0.001, 0.0005], [1e-4, -2e-4, 5e-5], [2e-6, 0.0, -1e-6],
               [1e-8, 2e-8, 0.0]]
GYRO_TERMS = [[0.1, -0.2, 0.05], [0.003, 0.001, -0.002], [1e-5, 0.0, 2e-5], [0.0, 1e-7, 0.0]]
RANGE_C = (12.0, 58.0)


def with_terms(scale: bool = False) -> Calibration:
    doc = document(mag=False)
    cal = Calibration.from_dict(doc)
    reference = sum(RANGE_C) / 2
    accel_terms = ThermalTerms(
        reference_c=reference, range_c=RANGE_C, order=3,
        bias=np.array(ACCEL_TERMS) + np.vstack([cal.accel.offset, np.zeros((3, 3))]),
        bias_sigma=np.full((4, 3), 1e-9), matrix=cal.accel.matrix * 1.001,
        scale=[1e-4, 0.0, 0.0] if scale else None, scale_sigma=[1e-5] * 3 if scale else None)
    gyro_terms = ThermalTerms(
        reference_c=reference, range_c=RANGE_C, order=3,
        bias=np.array(GYRO_TERMS) + np.vstack([cal.gyro.offset, np.zeros((3, 3))]),
        bias_sigma=np.full((4, 3), 1e-9))
    doc["sensors"]["accel"]["thermal"] = accel_terms.to_dict()
    doc["sensors"]["gyro"]["thermal"] = gyro_terms.to_dict()
    return Calibration.from_dict(doc)


def exported(cal: Calibration, fmt: str) -> export.Exported:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FieldcalWarning)
        return export.export(cal, fmt)


TEMPERATURES = np.linspace(0.0, 70.0, 29)  # beyond the range at both ends
K_RAW = {"accel": 9.80665, "gyro": math.pi / 180}  # m/s² per g, rad/s per deg/s


def fieldcal_bias(cal: Calibration, name: str) -> np.ndarray:
    """b(T) (T, 3) in the stack's unit: the bias apply subtracts at each temperature."""
    terms = cal.sensors[name].thermal
    return terms.bias_at(terms.tau(TEMPERATURES)[0]) * K_RAW[name]


def test_px4_parameters_are_its_definitions_and_reproduce_the_bias():
    cal = with_terms()
    text = exported(cal, "px4").files[""]
    types = {line.split("\t")[2]: line.split("\t")[4] for line in text.splitlines()
             if line and not line.startswith("#")}
    assert all(types[name] == "6" for name in PX4["int32"])
    values = {name: float(line.split("\t")[3]) for line in text.splitlines()
              if line and not line.startswith("#") for name in [line.split("\t")[2]]}
    for prefix, name in (("TC_A", "accel"), ("TC_G", "gyro")):
        assert values[f"{prefix}_ENABLE"] == 1
        assert set(PX4["coefficients"][prefix]) <= set(values)
        tref, tmin, tmax = (values[key] for key in PX4["temperatures"][prefix])
        assert (tmin, tmax) == RANGE_C and tref == pytest.approx(sum(RANGE_C) / 2)
        x = np.array([values[key] for key in PX4["coefficients"][prefix]]).reshape(
            PX4["order"] + 1, 3)
        # calc_thermal_offsets_3D: dT clamped to [TMIN, TMAX] minus TREF.
        dt = np.clip(TEMPERATURES, tmin, tmax) - tref
        thermal_offset = np.stack([dt**k for k in range(4)], axis=1) @ x
        cal_name = {"accel": "CAL_ACC0_{}OFF", "gyro": "CAL_GYRO0_{}OFF"}[name]
        offset = np.array([values[cal_name.format(axis)] for axis in "XYZ"])
        # Correct(): data − thermal_offset − offset, in the stack's unit (PX4["units"]).
        assert np.allclose(thermal_offset + offset, fieldcal_bias(cal, name), rtol=2e-7,
                           atol=1e-9)
    # The accelerometer's scale is the matrix fitted with the terms (float32).
    scale = [values[f"CAL_ACC0_{axis}SCALE"] for axis in "XYZ"]
    assert np.allclose(scale, np.diag(cal.accel.thermal.matrix) / K_RAW["accel"], rtol=1e-7)


def test_ardupilot_parameters_are_its_definitions_and_reproduce_the_bias():
    cal = with_terms()
    values = read_params(exported(cal, "ardupilot").files[""], ",")
    assert set(ARDUPILOT["names"] + ARDUPILOT["caltemp"]) <= set(values)
    tmin, tmax = values["INS_TCAL1_TMIN"], values["INS_TCAL1_TMAX"]
    low, high = ARDUPILOT["temperature_range_c"]
    assert (tmin, tmax) == RANGE_C and low <= tmin < tmax <= high
    tmid = 0.5 * (tmin + tmax)  # correct_sensor: the reference of the calibration process
    assert tmid == pytest.approx(cal.accel.thermal.reference_c)
    for short, name, offsets in (("ACC", "accel", "INS_ACCOFFS"), ("GYR", "gyro",
                                                                    "INS_GYROFFS")):
        c = np.array([[values[f"INS_TCAL1_{short}{k}_{a}"] for a in "XYZ"]
                      for k in range(1, ARDUPILOT["order"] + 1)])

        def polynomial_eval(tdiff: np.ndarray, c: np.ndarray = c) -> np.ndarray:
            return ((c[0] + (c[1] + c[2] * tdiff[:, None]) * tdiff[:, None]) * tdiff[:, None]
                    / ARDUPILOT["scale_factor"])

        cal_temp = np.array([values[f"INS_{short}1_CALTEMP"]])
        t = np.clip(TEMPERATURES, tmin, tmax)
        correction = polynomial_eval(t - tmid) - polynomial_eval(np.clip(cal_temp, tmin, tmax)
                                                                 - tmid)
        offset = np.array([values[f"{offsets}_{a}"] for a in "XYZ"])
        assert np.allclose(correction + offset, fieldcal_bias(cal, name), rtol=2e-7,
                           atol=1e-9)


def test_what_the_stacks_cannot_hold_is_dropped_and_strict_refuses(tmp_path, capsys):
    cal = with_terms(scale=True)
    for fmt in ("px4", "ardupilot"):
        with pytest.warns(FieldcalWarning, match="the scale's temperature slope"):
            export.export(cal, fmt)
    for fmt in ("fusion", "imu_tk", "c-header"):
        done = exported(cal, fmt)
        assert [d.triad for d in done.dropped if "temperature terms" in d.what] == [
            "accel", "gyro"]
    assert not [d for d in exported(cal, "json").dropped if "temperature" in d.what]
    path = tmp_path / "cal.json"
    calfile.write(path, cal.to_dict())
    assert cli.run(["export", str(path), "--format", "fusion", "--strict"]) == 3
    assert "temperature terms" in capsys.readouterr().err


def test_a_calibration_without_terms_exports_as_before():
    cal = Calibration.from_dict(document(mag=False))
    text = exported(cal, "px4").files[""]
    assert "TC_" not in text
    assert "INS_TCAL" not in exported(cal, "ardupilot").files[""]
