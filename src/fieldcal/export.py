"""Exporters: a calibration in the file formats of flight stacks, toolkits and firmware.

fieldcal's correction of every triad is ``calibrated = M (raw − b)`` with a full 3×3 M
(docs/calibration-file.md). Each target holds a restricted form of it, in its own units; this
module converts, says what the target cannot hold and how large an error that leaves, and
writes the target's text. docs/export.md is the user's page for every format.

=========  ==================================  ==========================================
format     what the target holds               source read for its convention
=========  ==================================  ==========================================
px4        accel: offset + per-axis scale      PX4/PX4-Autopilot
           gyro: offset only                   src/lib/sensor_calibration/Accelerometer.hpp,
           mag: offset + symmetric 3×3         Gyroscope.hpp, Magnetometer.hpp/.cpp
ardupilot  accel: offset + per-axis scale      ArduPilot/ardupilot libraries/AP_InertialSensor/
           gyro: offset only                   AP_InertialSensor_Backend.cpp, libraries/
           mag: offset + symmetric 3×3         AP_Compass/AP_Compass_Backend.cpp
imu_tk     full M = T·K, bias (any triad)      imu_tk include/imu_tk/calibration.h
imu_calib  accel only: SM (3×3), bias          dpkoch/imu_calib src/accel_calib/accel_calib.cpp
fusion     full M = T·diag(s), offset;         xioTechnologies/Fusion Fusion/FusionCalibration.h
           mag: soft-iron 3×3, hard-iron
c-header   full M and b per triad              (fieldcal's own)
json       the calibration file itself         (fieldcal's own)
=========  ==================================  ==========================================

Where a target cannot hold a term, the error that leaves is computed exactly: on the
calibrated sphere (radius r: local gravity for the accelerometer, the reference field for the
magnetometer), raw − b = r M⁻¹ u for unit directions u, so the largest error of a target
matrix A_t (expressed in fieldcal's units) is ``r · ‖I − A_t M⁻¹‖₂`` (spectral norm); offsets
are always kept exactly. A gyro has no sphere: its error is given per unit rate.

Every exporter reads the results of a :class:`fieldcal.calibration.Calibration` (validated
when made: ``Calibration.load``, the one check apply and report make too), so a file that
apply refuses is not exported either. Every string from the file (source, software, created, units)
reaches the target's text escaped for its syntax: kept on its comment's line (every character
that is not printable written as an escape, U+2028 and U+0085 included), and for C without
the comment's delimiters.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from fieldcal import __version__
from fieldcal.calibration import AccelResult, Calibration, GyroResult, MagResult
from fieldcal.errors import FieldcalError, FieldcalWarning, InputError, option
from fieldcal.units import (
    ACCEL_M_S2_PER_UNIT,
    ACCEL_UNITS,
    GYRO_RAD_S_PER_UNIT,
    GYRO_UNITS,
    MAG_UNITS,
)

#: Export formats, in the order the CLI lists them.
FORMATS = ("px4", "ardupilot", "imu_tk", "imu_calib", "fusion", "c-header", "json")

TRIADS = ("accel", "gyro", "mag")

#: Gauss per raw magnetometer unit, for the physical units.
MAG_GAUSS_PER_UNIT = {"gauss": 1.0, "G": 1.0, "mG": 1e-3, "milligauss": 1e-3, "uT": 1e-2,
                      "µT": 1e-2, "μT": 1e-2, "microtesla": 1e-2, "nT": 1e-5, "T": 1e4}
#: Spellings of a unit-norm calibrated field (no reference field given).
UNIT_NORM = ("1", "unit", "unit-norm", "unit norm", "normalized", "")

STANDARD_G = ACCEL_M_S2_PER_UNIT["g"]


class ExportRefused(FieldcalError):
    """``strict`` export of a calibration the format cannot hold exactly (exit 3)."""


#: One triad's result: its correction M, b, its raw and calibrated units (``units``,
#: ``calibrated_units``) and the norm of its calibrated sphere (``calibrated_norm``; None for
#: the gyro, which has none).
Result = AccelResult | GyroResult | MagResult


@dataclass(frozen=True)
class Dropped:
    """What a target could not hold of one triad, and the worst error that leaves.

    ``worst`` is in the triad's calibrated units over its sphere of radius ``radius``; with
    ``radius`` None it is relative (per unit of the calibrated norm).
    """

    triad: str
    what: str
    worst: float | None
    unit: str
    radius: float | None

    def message(self, fmt: str) -> str:
        """Say what was dropped and its worst-case error, as the warning for format ``fmt``."""
        if self.worst is None:
            return f"{fmt}: {self.triad}: {self.what}."
        if self.unit in UNIT_NORM and self.radius is not None:
            # A unit-norm field has no unit to print: the error is a share of its norm.
            return (f"{fmt}: {self.triad}: {self.what}; worst-case error "
                    f"{100 * self.worst / self.radius:.3g} % of the field norm")
        if self.radius is None:
            return (f"{fmt}: {self.triad}: {self.what}; worst-case error "
                    f"{100 * self.worst:.3g} % of the "
                    f"{'rate' if self.triad == 'gyro' else 'calibrated norm'}")
        return (f"{fmt}: {self.triad}: {self.what}; worst-case error {self.worst:.3g} "
                f"{self.unit} over the {self.radius:.6g} {self.unit} sphere "
                f"({100 * self.worst / self.radius:.3g} %)")


@dataclass(frozen=True)
class Exported:
    """The text of an export: ``files`` maps a triad name (or "" for one file) to its text."""

    files: Mapping[str, str]
    dropped: tuple[Dropped, ...]


def results(calibration: Calibration) -> dict[str, Result]:
    """Return the results of a calibration by triad name, in TRIADS order.

    The results of ``calibration`` by triad name, in TRIADS order (the order of the
    targets' text).
    """
    return {name: calibration.sensors[name] for name in TRIADS if name in calibration.sensors}


def one_line(text: str) -> str:
    r"""Escape what would end a line of any target's text.

    ``text`` on one line of any target: each character that is not printable (line and
    paragraph separators, U+0085, controls, NUL, format characters) as its Python escape
    (``\n``, ``\u2028``), so that nothing from a file starts a line of its own.
    """
    return "".join(char if char.isprintable() else ascii(char)[1:-1] for char in text)


def c_comment(text: str) -> str:
    """Escape text for the inside of a C comment.

    ``text`` safe inside a C ``/* ... */`` comment: on one line, and neither ending it
    (``*/``) nor opening another (``/*``, which -Wcomment flags).
    """
    return one_line(text).replace("*/", "*\\/").replace("/*", "/\\*")


def worst_error(exact: np.ndarray, target: np.ndarray) -> float:
    """Return the largest error on the unit calibrated sphere of a target matrix.

    ‖I − target · exact⁻¹‖₂: the largest error on the unit calibrated sphere when
    ``target`` replaces ``exact`` (both in one unit system; shapes (3, 3)).
    """
    return float(np.linalg.norm(np.eye(3) - target @ np.linalg.inv(exact), 2))


def diagonal_part(exact: np.ndarray) -> np.ndarray:
    """Return the per-axis scale a diagonal target keeps: 1 / diag(M⁻¹).

    With M⁻¹ = D = diag(s)·C (C unit-diagonal, the misalignment), this keeps the scale factors
    and drops C exactly; the error left is then ``‖I − C‖₂``.
    """
    return np.diag(1.0 / np.diag(np.linalg.inv(exact)))


def symmetric_part(exact: np.ndarray) -> np.ndarray:
    """S of the polar decomposition M = R S (R a rotation, S symmetric positive definite).

    S M⁻¹ = Rᵀ, so the symmetric target returns the calibrated vector rotated by Rᵀ: its norm
    is exact and only its direction turns, by R's angle θ (worst error 2 sin(θ/2) · r).
    """
    u, s, vt = np.linalg.svd(exact)
    if np.linalg.det(u @ vt) < 0:
        raise InputError("The mag correction includes a reflection (det M < 0): a symmetric "
                         "soft-iron matrix cannot hold it; check the axis signs.")
    return vt.T @ np.diag(s) @ vt


# --------------------------------------------------------------------------- units


_RAW_PER_TARGET = {"accel": ACCEL_M_S2_PER_UNIT, "gyro": GYRO_RAD_S_PER_UNIT,
                   "mag": MAG_GAUSS_PER_UNIT}
#: The option stating each triad's raw unit, and the physical units it takes.
_UNIT_OPTIONS = {"accel": ("accel_units", ACCEL_UNITS), "gyro": ("gyro_units", GYRO_UNITS),
                 "mag": ("mag_units", MAG_UNITS)}


def unit_refusal(result: Result, fmt: str) -> str | None:
    """Say why a target cannot take a result's raw unit; None when it can.

    Why a target correcting its driver's physical unit cannot take ``result``'s raw unit
    (counts, or a unit not stated at calibration), as one sentence; None when it can.
    """
    if result.units in _RAW_PER_TARGET[result.SENSOR]:
        return None
    want = {"accel": "m/s^2", "gyro": "rad/s",
            "mag": "mG" if fmt == "ardupilot" else "gauss"}[result.SENSOR]
    name, units = _UNIT_OPTIONS[result.SENSOR]
    physical = "|".join(unit for unit in units if unit != "counts")
    if result.units == "counts":
        fix = (f"counts have no known scale to it: calibrate from a log in a physical unit "
               f"({option(name)} {physical} when its columns are in one)")
    else:
        fix = (f"recalibrate stating the unit of the log's {result.SENSOR} columns with "
               f"{option(name)} {physical}")
    stated = ("was not stated ('unknown')" if result.units == "unknown"
              else f"is '{one_line(result.units)}'")
    return (f"the {result.SENSOR} calibration's raw unit {stated}, but {fmt} corrects its "
            f"driver's {want}: {fix}")


def _raw_factor(result: Result, fmt: str, mag: str) -> float:
    """Return target raw units per fieldcal raw unit.

    Target raw units per fieldcal raw unit (accel m/s², gyro rad/s, mag ``mag``);
    InputError when the raw unit has no known scale (counts, or not stated).
    """
    refusal = unit_refusal(result, fmt)
    if refusal is not None:
        raise InputError(f"{fmt}: {refusal}; or export to fusion, imu_tk or c-header, which "
                         "take any raw unit.")
    factor = _RAW_PER_TARGET[result.SENSOR][result.units]
    return factor * (1e3 if mag == "mG" and result.SENSOR == "mag" else 1.0)


def _calibrated_factor(result: Result, fmt: str, mag: str) -> float:
    """Target calibrated units per fieldcal calibrated unit (accel m/s², gyro rad/s)."""
    if result.SENSOR != "mag":
        return 1.0
    to_target = {"gauss": 1.0, "mG": 1e3}[mag]
    if result.calibrated_units in MAG_GAUSS_PER_UNIT:
        return MAG_GAUSS_PER_UNIT[result.calibrated_units] * to_target
    if result.calibrated_units in UNIT_NORM:
        # A unit-norm field gets the raw ellipsoid's mean radius, so the target sees the
        # field strength the sensor reads (its checks compare that with the Earth's field).
        raw = _raw_factor(result, fmt, mag)
        return raw * abs(np.linalg.det(np.linalg.inv(result.matrix))) ** (1 / 3)
    raise InputError(f"{fmt}: the mag calibration's unit '{one_line(result.calibrated_units)}' "
                     "is not a field unit fieldcal knows (µT, or unit norm).")


@dataclass(frozen=True)
class _Converted:
    """A triad in a target's units: exact = (k_c / k_r) M, offset = k_r b."""

    exact: np.ndarray
    offset: np.ndarray
    k_raw: float
    k_cal: float


def _convert(result: Result, fmt: str, *, mag: str = "gauss") -> _Converted:
    k_raw = _raw_factor(result, fmt, mag)
    k_cal = _calibrated_factor(result, fmt, mag)
    return _Converted(exact=result.matrix * (k_cal / k_raw), offset=result.offset * k_raw,
                      k_raw=k_raw, k_cal=k_cal)


def _drop(result: Result, what: str, exact: np.ndarray, target: np.ndarray) -> Dropped | None:
    """Return the Dropped record when ``target`` differs from ``exact`` beyond float32 rounding."""
    relative = worst_error(exact, target)
    if relative <= 1e-7:
        return None
    worst = relative if result.calibrated_norm is None else relative * result.calibrated_norm
    return Dropped(triad=result.SENSOR, what=what, worst=worst,
                   unit=one_line(result.calibrated_units), radius=result.calibrated_norm)


#: What an autopilot keeps of each triad's matrix (PX4 and ArduPilot alike), and what it drops.
_AUTOPILOT_KEEPS: dict[str, tuple[Callable[[np.ndarray], np.ndarray], str]] = {
    "accel": (diagonal_part, "{} keeps only offset and per-axis scale, the "
              "non-orthogonality is dropped"),
    "gyro": (lambda exact: np.eye(3), "{} keeps only the gyro offset, scale and misalignment "
             "are dropped"),
    "mag": (symmetric_part, "{}'s soft-iron matrix is symmetric, the rotation to the "
            "accelerometer's frame is dropped"),
}


def _autopilot_target(result: Result, conv: _Converted, vendor: str,
                      dropped: list[Dropped]) -> np.ndarray:
    """Return the matrix the autopilot keeps of ``conv.exact``; record what it loses."""
    keep, what = _AUTOPILOT_KEEPS[result.SENSOR]
    target = keep(conv.exact)
    record = _drop(result, what.format(vendor), conv.exact, target)
    if record is not None:
        dropped.append(record)
    return target


def _f32(value: float) -> str:
    """Write a float32 target's number: 9 significant digits round-trip a float32."""
    return f"{float(value):.9g}"


def _c_float(value: float) -> str:
    """Write a C float literal (a '.' or exponent is needed before the f suffix)."""
    text = _f32(value)
    return (text if "." in text or "e" in text else text + ".0") + "f"


def _f64(value: float) -> str:
    return repr(float(value))


# --------------------------------------------------------------------------- exporters

_AXES = "XYZ"


def _header(cal: Calibration, fmt: str) -> str:
    """Where the export comes from, on one line (the file's strings escaped: one_line)."""
    source = f" from {cal.source}" if cal.source else ""
    return one_line(f"fieldcal {__version__} export --format {fmt}: calibration made by "
                    f"{cal.software} at {cal.created}{source}")


def _px4(cal: Calibration, found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """QGroundControl .params: ``vehicle component name value type`` (type 9: float32).

    PX4 corrects accel as (data − OFF) ⊙ SCALE (m/s²), gyro as data − OFF (rad/s), and mag as
    S · (data − OFF) with S symmetric: diagonal SCALE, off-diagonals ODIAG X=(0,1), Y=(0,2),
    Z=(1,2) (gauss). Source: PX4/PX4-Autopilot src/lib/sensor_calibration/Accelerometer.hpp,
    Gyroscope.hpp, Magnetometer.hpp (Correct) and Magnetometer.cpp (set_offdiagonal).
    """
    lines = [f"# {_header(cal, 'px4')}",
        "# Load in QGroundControl: Vehicle Setup > Parameters > Tools > Load from file.",
        "# Slot 0 (CAL_*0_*) must be the sensor's calibration slot (CAL_*0_ID); ROT none.",
        "#", "# Vehicle-Id\tComponent-Id\tName\tValue\tType"]
    dropped: list[Dropped] = []

    def put(name: str, values: np.ndarray) -> None:
        for axis, value in zip(_AXES, values, strict=True):
            lines.append(f"1\t1\t{name.format(axis)}\t{_f32(value)}\t9")

    for result in found.values():
        conv = _convert(result, "px4")
        target = _autopilot_target(result, conv, "PX4", dropped)
        name = {"accel": "ACC", "gyro": "GYRO", "mag": "MAG"}[result.SENSOR]
        put(f"CAL_{name}0_{{}}OFF", conv.offset)
        if result.SENSOR != "gyro":
            put(f"CAL_{name}0_{{}}SCALE", np.diag(target))
        if result.SENSOR == "mag":
            put("CAL_MAG0_{}ODIAG", target[(0, 0, 1), (1, 2, 2)])
    return {"": "\n".join(lines) + "\n"}, dropped


def _ardupilot(cal: Calibration,
               found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """Mission Planner .param: ``NAME,VALUE`` lines.

    ArduPilot corrects accel as (data − INS_ACCOFFS) ⊙ INS_ACCSCAL (m/s²), gyro as
    data − INS_GYROFFS (rad/s): ArduPilot/ardupilot libraries/AP_InertialSensor/
    AP_InertialSensor_Backend.cpp (_rotate_and_correct_accel/_gyro); the compass as
    S · COMPASS_SCALE · (data + COMPASS_OFS) in milligauss, S symmetric from COMPASS_DIA and
    COMPASS_ODI X=(0,1), Y=(0,2), Z=(1,2): libraries/AP_Compass/AP_Compass_Backend.cpp
    (correct_field). Note the sign: COMPASS_OFS = −b.
    """
    lines = [f"# {_header(cal, 'ardupilot')}",
        "# Load in Mission Planner: Config > Full Parameter List > Load from file, then Write.",
        "# The first IMU and the first compass; AHRS_ORIENTATION/COMPASS_ORIENT unchanged."]
    dropped: list[Dropped] = []

    def put(name: str, values: np.ndarray) -> None:
        for axis, value in zip(_AXES, values, strict=True):
            lines.append(f"{name}_{axis},{_f32(value)}")

    for result in found.values():
        conv = _convert(result, "ardupilot", mag="mG")
        target = _autopilot_target(result, conv, "ArduPilot", dropped)
        if result.SENSOR == "accel":
            put("INS_ACCOFFS", conv.offset)
            put("INS_ACCSCAL", np.diag(target))
        elif result.SENSOR == "gyro":
            put("INS_GYROFFS", conv.offset)
        else:
            put("COMPASS_OFS", -conv.offset)
            put("COMPASS_DIA", np.diag(target))
            put("COMPASS_ODI", target[(0, 0, 1), (1, 2, 2)])
            lines.append("COMPASS_SCALE,1")
    return {"": "\n".join(lines) + "\n"}, dropped


def _scale_of(result: Result, fmt: str, matrix: np.ndarray) -> np.ndarray:
    """Return diag(``matrix``), the scale of a target holding M as misalignment · scale.

    diag(``matrix``), the per-axis scale of a target that holds M as misalignment · scale
    (misalignment = M · diag(M)⁻¹, unit diagonal); InputError when a diagonal entry is zero
    against M's size (axes permuted or turned by 90°: no such factoring exists).
    """
    scale = np.diag(matrix).copy()
    if np.any(np.abs(scale) <= 1e-12 * np.max(np.abs(matrix))):
        raise InputError(f"{fmt}: the {result.SENSOR} correction matrix has a zero on its "
                         f"diagonal {scale.tolist()} (its axes are permuted or turned by 90° "
                         f"against the platform frame's): {fmt} holds it as misalignment "
                         "times per-axis scale, which cannot; export to c-header or json, "
                         "which hold the full matrix.")
    return scale


def _imu_tk(cal: Calibration,
            found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """Write imu_tk's CalibratedTriad text of each triad.

    imu_tk's CalibratedTriad text: misalignment T (9 numbers, row-major), scale K (9), bias
    (3), whitespace-separated, as ``CalibratedTriad_::load`` reads them; it applies
    T·K·(raw − bias). Source: imu_tk include/imu_tk/calibration.h (load, unbiasNormalize).
    M = T·K exactly with K = diag(M) and T = M·K⁻¹ (unit diagonal). Units are fieldcal's.
    """
    files = {}
    for result in found.values():
        scale = np.diag(_scale_of(result, "imu_tk", result.matrix))
        misalignment = result.matrix @ np.linalg.inv(scale)
        blocks = [misalignment, scale]
        text = "\n\n".join("\n".join(" ".join(_f64(v) for v in row) for row in block)
                           for block in blocks)
        files[result.SENSOR] = text + "\n\n" + "\n".join(_f64(v) for v in result.offset) + "\n"
    return files, []


def _imu_calib(cal: Calibration,
               found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """Write ROS imu_calib's YAML of the accelerometer.

    ROS imu_calib YAML: ``SM`` (9 numbers, row-major) and ``bias`` (3); the node applies
    SM·raw − bias to sensor_msgs/Imu's linear_acceleration (m/s²). Source: dpkoch/imu_calib
    src/accel_calib/accel_calib.cpp (loadCalib, applyCalib). So SM = M, bias = M·b.
    """
    conv = _convert(found["accel"], "imu_calib")
    bias = conv.exact @ conv.offset
    text = "\n".join([f"# {_header(cal, 'imu_calib')}",
        "SM: [" + ", ".join(_f64(v) for v in conv.exact.ravel()) + "]",
        "bias: [" + ", ".join(_f64(v) for v in bias) + "]"]) + "\n"
    return {"": text}, []


_FUSION_NAMES = {"accel": "Accelerometer", "gyro": "Gyroscope", "mag": "Magnetometer"}


def _c_matrix(matrix: np.ndarray) -> str:
    return "{" + ", ".join("{" + ", ".join(_c_float(v) for v in row) + "}"
                           for row in matrix) + "}"


def _c_vector(vector: np.ndarray) -> str:
    return "{" + ", ".join(_c_float(v) for v in vector) + "}"


def _fusion(cal: Calibration,
            found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """Write the C definitions of Fusion's calibration of each triad.

    C definitions of Fusion's FusionMatrix/FusionVector for FusionCalibrationInertial
    (misalignment · ((uncalibrated − offset) ⊙ sensitivity)) and FusionCalibrationMagnetic
    (softIron · (uncalibrated − hardIron)). Source: xioTechnologies/Fusion
    Fusion/FusionCalibration.h (renamed FusionModel.h, FusionModelInertial/Magnetic, in later
    versions). Fusion takes gyro in deg/s and accel in g; the raw unit is the caller's.
    """
    lines = [f"/* {c_comment(_header(cal, 'fusion'))} */",
             "/* For xioTechnologies/Fusion: FusionCalibrationInertial(raw, ...Misalignment,",
             " * ...Sensitivity, ...Offset) and FusionCalibrationMagnetic(raw, ...SoftIron,",
             " * ...HardIron). Include \"Fusion.h\" first. */"]
    for result in found.values():
        stem = "fieldcal" + _FUSION_NAMES[result.SENSOR]
        raw = c_comment(f"raw {result.units}")
        if result.SENSOR == "mag":
            lines += [f"/* {raw} in, {c_comment(result.calibrated_units)} out */",
                      f"static const FusionMatrix {stem}SoftIron = "
                      f"{{ .array = {_c_matrix(result.matrix)} }};",
                      f"static const FusionVector {stem}HardIron = "
                      f"{{ .array = {_c_vector(result.offset)} }};"]
            continue
        out, factor = (("g", 1.0 / STANDARD_G) if result.SENSOR == "accel"
                       else ("deg/s", 180.0 / math.pi))
        exact = result.matrix * factor
        sensitivity = _scale_of(result, "fusion", exact)
        misalignment = exact / sensitivity[None, :]
        lines += [f"/* {raw} in, {out} out */",
                  f"static const FusionMatrix {stem}Misalignment = "
                  f"{{ .array = {_c_matrix(misalignment)} }};",
                  f"static const FusionVector {stem}Sensitivity = "
                  f"{{ .array = {_c_vector(sensitivity)} }};",
                  f"static const FusionVector {stem}Offset = "
                  f"{{ .array = {_c_vector(result.offset)} }};"]
    return {"": "\n".join(lines) + "\n"}, []


#: The C library's struct (c/include/fieldcal/fc_cal.h, between its markers), written as it is
#: there under the same guard, so a unit including both sees one type (tests/test_clib.py).
FC_TRIAD_CAL_F32 = """/* fieldcal:fc_triad_cal_f32 begin */
#ifndef FC_TRIAD_CAL_F32_DEFINED
#define FC_TRIAD_CAL_F32_DEFINED
/** Layout version of fc_triad_cal_f32; a struct holding another is refused. */
#define FC_CAL_VERSION 1u
/** One triad's calibration: calibrated = m (raw - b). Row-major m. */
typedef struct {
    uint32_t version; /* FC_CAL_VERSION of the layout that wrote it */
    float m[3][3];    /* M, calibrated units per raw unit (m/s^2, rad/s, field units) */
    float b[3];       /* b, raw units (counts, g, deg/s, ...) */
} fc_triad_cal_f32;
#endif
/* fieldcal:fc_triad_cal_f32 end */"""


def _c_header(cal: Calibration,
              found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """Write a dependency-free C99 header: M and b per triad and fieldcal_apply.

    M and b are written as arrays and as the C library's ``fc_triad_cal_f32``
    (``FIELDCAL_ACCEL``, ...); ``fieldcal_apply`` computes out = M (raw − b).
    """
    lines = [f"/* {c_comment(_header(cal, 'c-header'))} */",
             "#ifndef FIELDCAL_CALIBRATION_H", "#define FIELDCAL_CALIBRATION_H", "",
             "#include <stdint.h>", "", FC_TRIAD_CAL_F32, "",
             "/* calibrated = M (raw - b); M row-major. */"]
    for result in found.values():
        upper = result.SENSOR.upper()
        lines += [f"/* {result.SENSOR}: "
                  f"{c_comment(f'raw {result.units} in, {result.calibrated_units} out')} */",
                  f"static const float FIELDCAL_{upper}_M[3][3] = {_c_matrix(result.matrix)};",
                  f"static const float FIELDCAL_{upper}_B[3] = {_c_vector(result.offset)};",
                  f"static const fc_triad_cal_f32 FIELDCAL_{upper} = {{FC_CAL_VERSION, "
                  f"{_c_matrix(result.matrix)}, {_c_vector(result.offset)}}};"]
    sensitivity = _g_sensitivity(cal) if "gyro" in found else None
    if sensitivity is not None:
        lines += ["/* gyro g-sensitivity G, rad/s per m/s^2: gyro out -= G f, f the calibrated",
                  " * accelerometer (m/s^2) at the same instant. */",
                  f"static const float FIELDCAL_GYRO_G[3][3] = {_c_matrix(sensitivity)};"]
    lines += ["",
              "/* out = m (raw - b); out may not alias raw. */",
              "static inline void fieldcal_apply(const float m[3][3], const float b[3],",
              "                                  const float raw[3], float out[3])",
              "{",
              "    const float d[3] = {raw[0] - b[0], raw[1] - b[1], raw[2] - b[2]};",
              "    for (int i = 0; i < 3; i++) {",
              "        out[i] = m[i][0] * d[0] + m[i][1] * d[1] + m[i][2] * d[2];",
              "    }",
              "}", "", "#endif /* FIELDCAL_CALIBRATION_H */"]
    return {"": "\n".join(lines) + "\n"}, []


def _json(cal: Calibration,
          found: dict[str, Result]) -> tuple[dict[str, str], list[Dropped]]:
    """Write the calibration file itself, validated against its schema.

    The calibration file itself, validated against its schema (JSON escapes every
    string).
    """
    from fieldcal.calibration import calfile  # noqa: PLC0415 - the schema only for this format

    return {"": calfile.dumps(cal.to_dict())}, []


def _g_sensitivity(cal: Calibration) -> np.ndarray | None:
    """Return the gyro's chosen g-sensitivity G (3, 3), rad/s per m/s², or None."""
    gyro = cal.sensors.get("gyro")
    record = gyro.g_sensitivity if isinstance(gyro, GyroResult) else None
    return None if record is None or not record.chosen else record.matrix


#: The formats that hold the gyro's g-sensitivity; the others drop it with a warning.
G_SENSITIVITY_FORMATS = ("json", "c-header")


def _g_dropped(cal: Calibration, fmt: str, exported: Mapping[str, Result]) -> list[Dropped]:
    """Return the g-sensitivity as a term dropped by a format that cannot hold it."""
    sensitivity = _g_sensitivity(cal)
    if sensitivity is None or "gyro" not in exported or fmt in G_SENSITIVITY_FORMATS:
        return []
    largest = math.degrees(float(np.max(np.abs(sensitivity)))) * STANDARD_G
    return [Dropped(triad="gyro", what=f"the g-sensitivity G (largest term {largest:.3g} °/s "
                    f"per g) is dropped: {fmt} has no term for it",
                    worst=None, unit="", radius=None)]


Exporter = Callable[[Calibration, dict[str, Result]], tuple[dict[str, str], list[Dropped]]]

#: format -> (triads it holds, whether it needs a physical raw unit, exporter)
_EXPORTERS: dict[str, tuple[tuple[str, ...], bool, Exporter]] = {
    "px4": (TRIADS, True, _px4),
    "ardupilot": (TRIADS, True, _ardupilot),
    "imu_tk": (TRIADS, False, _imu_tk),
    "imu_calib": (("accel",), True, _imu_calib),
    "fusion": (TRIADS, False, _fusion),
    "c-header": (TRIADS, False, _c_header),
    "json": (TRIADS, False, _json),
}


def export(calibration: Calibration, fmt: str, *, strict: bool = False) -> Exported:
    """Write ``calibration`` in format ``fmt``.

    Every term the format cannot hold is reported as a FieldcalWarning (what, and the
    worst-case error it leaves), or with ``strict`` refused. So is a triad whose raw unit the
    target cannot take (counts, or not stated) next to triads it can: the others are
    exported.

    Parameters
    ----------
    calibration : Calibration
        Validated when made (``Calibration.load`` or ``Calibration.from_dict``).
    fmt : str
        One of FORMATS.
    strict : bool
        Refuse, rather than warn, when the format cannot hold the calibration exactly.

    Returns
    -------
    Exported
        The text of each file and what was dropped.

    Raises
    ------
    InputError
        For an unknown format, or a calibration with none of the triads the format holds, or
        none in a raw unit it can take.
    ExportRefused
        With ``strict``, when something is dropped.
    """
    if fmt not in _EXPORTERS:
        raise InputError(f"Unknown export format '{fmt}': choose one of {', '.join(FORMATS)}.")
    holds, physical, exporter = _EXPORTERS[fmt]
    present = results(calibration)
    found = {name: result for name, result in present.items() if name in holds}
    if not found:
        raise InputError(f"{fmt} holds only {' and '.join(holds)}, and the calibration has no "
                         f"{' or '.join(holds)} section (it holds {', '.join(present)}): "
                         "choose another format (json, c-header, imu_tk, fusion).")
    refused = {name: refusal for name, result in found.items()
               if physical and (refusal := unit_refusal(result, fmt)) is not None}
    if len(refused) == len(found):
        raise InputError(f"{fmt}: " + "; ".join(refused.values()) + "; or export to fusion, "
                         "imu_tk or c-header, which take any raw unit.")
    exported = {name: result for name, result in found.items() if name not in refused}
    thermal: list[Dropped] = []
    if any(getattr(result, "thermal", None) is not None for result in exported.values()):
        exported, thermal = _with_thermal(exported, fmt)
    files, dropped = exporter(calibration, exported)
    if fmt in ("px4", "ardupilot"):
        files = _thermal_files(files, exported, fmt)
    dropped += _g_dropped(calibration, fmt, exported) + thermal
    dropped = [Dropped(triad=name, what=f"{fmt} holds no {name} calibration; it is not "
                       "exported", worst=None, unit="", radius=None)
               for name in present if name not in holds] + [
        Dropped(triad=name, what=f"not exported: {refusal}", worst=None, unit="", radius=None)
        for name, refusal in refused.items()] + dropped
    if dropped and strict:
        raise ExportRefused(f"{fmt} cannot hold this calibration exactly (strict): "
                            + "; ".join(d.message(fmt).rstrip(".") for d in dropped)
                            + ". Export without strict to accept, or choose a format that "
                            "holds the full matrix (json, c-header, imu_tk, fusion).")
    for record in dropped:
        warnings.warn(FieldcalWarning(record.message(fmt)), stacklevel=2)
    return Exported(files=files, dropped=tuple(dropped))


def _with_thermal(exported: dict[str, Result], fmt: str
                  ) -> tuple[dict[str, Result], list[Dropped]]:
    """Return the results a format writes, and the temperature terms it cannot hold.

    For the flight stacks (which hold the terms) the results at their reference temperature.
    """
    from fieldcal import thermalexport  # noqa: PLC0415 - only a calibration with the terms

    dropped = [Dropped(triad=name, what=what, worst=None, unit="", radius=None)
               for name, what in thermalexport.dropped_terms(exported, fmt)]
    if fmt in ("px4", "ardupilot"):
        exported = {name: thermalexport.at_reference(result)
                    for name, result in exported.items()}
    return exported, dropped


def _thermal_files(files: Mapping[str, str], exported: dict[str, Result],
                   fmt: str) -> dict[str, str]:
    """Append the flight stack's thermal-compensation parameters of the results with terms."""
    if all(getattr(result, "thermal", None) is None for result in exported.values()):
        return dict(files)
    from fieldcal import thermalexport  # noqa: PLC0415 - only a calibration with the terms

    k_raw = {name: _raw_factor(result, fmt, "gauss") for name, result in exported.items()
             if name != "mag"}
    lines = (thermalexport.px4_lines if fmt == "px4" else thermalexport.ardupilot_lines)(
        {name: result for name, result in exported.items() if name != "mag"}, k_raw)
    return {**files, "": files[""] + "".join(line + "\n" for line in lines)}


#: imu_tk's file name per triad, after the -o prefix (its test application's names).
IMU_TK_SUFFIXES = {"accel": "_acc.calib", "gyro": "_gyro.calib", "mag": "_mag.calib"}
