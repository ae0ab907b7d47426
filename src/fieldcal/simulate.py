"""Continuous IMU recordings with known truth, for tests and benchmarks.

A recording is a sequence of static holds, one per pose, joined by smooth rotations. The
orientation is a rotation ``R(t)`` from the platform frame to a local-level world frame (x east,
y north, z up). The accelerometer measures the specific force in the platform frame,

.. math::

    f(t) = R(t)^\\mathsf{T} \\left( [0, 0, g]^\\mathsf{T} + a(t) \\right), \\qquad
    \\mathrm{raw} = \\mathrm{clip}(\\mathrm{round}_q(D f + b + n)),

with ``a`` the translational acceleration (hand motion during moves, tremor and knocks during
holds), plus a constant zero offset (offset-binary counts). The gyroscope measures the body
angular rate from ``R(t)`` plus the Earth rate,
``raw_g = k·(D_g·(ω + R(t)ᵀ Ω_ie) + b_g + n_g) + offset_g``, with ``D_g = diag(s_g)·C_g`` (``C_g``
unit diagonal, off-diagonal terms from ``gyro_misalignment``) and ``k`` the raw units per rad/s
(1 for rad/s, 180/π for deg/s, counts per °/s · 180/π for counts). ``ω`` is in the
accelerometer's platform frame, so ``C_g`` holds the gyro's non-orthogonality and its rotation
against the accelerometer alike.

A magnetometer (``SimConfig.mag``, off by default) sees the Earth field, a fixed vector of norm
``field_uT`` and inclination ``dip_deg`` in the world frame, in the same attitude:
``raw_m = round_q(k·(D_m·R_ma·(R(t)ᵀ m + e(t)) + h) + n_m) + offset_m``, with ``D_m`` the
symmetric soft iron, ``R_ma`` the rotation from the accelerometer's platform frame to the
magnetometer's, ``h`` the hard iron (µT), ``e`` the extra field of outlier bursts (a motor
switched on: fixed in the body while it lasts) and ``k`` the raw units per µT.

Besides static poses joined by moves, a recording can be one continuous slow tumble
(``motion="tumble"``) after the initial rest, over the whole sphere, a cap, or yaw with a small
tilt (partial coverage).

The simulator can reproduce the pitfalls of docs/method.md: degenerate pose sets
(faces, corners, caps), slow creep that looks static to a variance detector, knocks inside a
hold, holds noisier than the rest, quantised and saturated readings; and the layouts of real
logs: offset-binary counts, gyro columns in deg/s or counts, time stamps that come in bursts
(USB/BLE loggers), and untimed point sets of one sample per orientation (Magneto-style files,
survey shots).

Everything is pure numpy; nothing is read, written or printed.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import IO

import numpy as np

from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import PARAMETER_NAMES, AccelModel
from fieldcal.units import ACCEL_M_S2_PER_UNIT, ACCEL_UNITS, GYRO_RAD_S_PER_UNIT, GYRO_UNITS

__all__ = [
    "COUNTS_PER_DPS",
    "COUNTS_PER_G",
    "EARTH_RATE_RAD_S",
    "MAG_COUNTS_PER_UT",
    "MAG_UNITS",
    "MOTIONS",
    "POINT_SPREADS",
    "POSE_SETS",
    "TUMBLE_COVERAGES",
    "MagConfig",
    "SimConfig",
    "Simulation",
    "default_accel_model",
    "pose_directions",
    "raw_per_m_s2",
    "raw_per_rad_s",
    "raw_per_uT",
    "simulate",
]

#: Names accepted by :func:`pose_directions`.
POSE_SETS = ("faces-corners", "faces", "corners", "random", "cap", "edges")
#: How the orientations of a point set are spread over the sphere (see :class:`SimConfig`).
POINT_SPREADS = ("random", "path")
#: Sidereal rotation rate of the Earth, rad/s.
EARTH_RATE_RAD_S = 7.292115e-5
#: Default sensitivity of the accelerometer "counts" unit: a ±16 g, 16-bit part (2048 LSB per
#: g, 1 g being standard gravity).
COUNTS_PER_G = 2048.0
#: Default sensitivity of the gyro "counts" unit: a ±250 °/s, 16-bit part (131 LSB per °/s).
COUNTS_PER_DPS = 131.0
#: Raw magnetometer units of the simulator: µT, gauss (100 µT) and counts.
MAG_UNITS = ("uT", "gauss", "counts")
#: Default sensitivity of the magnetometer "counts" unit: 0.15 µT per LSB (a 16-bit AK8963).
MAG_COUNTS_PER_UT = 1.0 / 0.15
#: How a recording moves: static poses joined by moves, or one continuous tumble.
MOTIONS = ("poses", "tumble")
#: What a tumble covers: the whole sphere, a cap about +z, or yaw with a small tilt.
TUMBLE_COVERAGES = ("sphere", "cap", "yaw")

_Z = np.array([0.0, 0.0, 1.0])


# -- units and the default truth -------------------------------------------------------------
def raw_per_m_s2(units: str, counts_per_g: float = COUNTS_PER_G) -> float:
    """Nominal sensitivity of an accelerometer raw unit, raw units per m/s^2.

    Parameters
    ----------
    units : {"m/s^2", "g", "counts"}
        ``"g"`` is standard gravity (1/9.80665 per m/s^2); ``"counts"`` is ``counts_per_g``
        counts per g.
    counts_per_g : float, optional
        Sensitivity of ``"counts"``, counts per standard g; the default 2048 is the LSB of a
        ±16 g, 16-bit part.

    Returns
    -------
    float
        Raw units per m/s^2.
    """
    if units in ACCEL_M_S2_PER_UNIT:
        return 1.0 / ACCEL_M_S2_PER_UNIT[units]
    if units == "counts":
        return counts_per_g / STANDARD_GRAVITY_M_S2
    raise ValueError(f"Expected `units` to be one of {ACCEL_UNITS}, got {units!r}.")


def raw_per_rad_s(units: str, counts_per_dps: float = COUNTS_PER_DPS) -> float:
    """Sensitivity of a gyro raw unit, raw units per rad/s.

    Parameters
    ----------
    units : {"rad/s", "deg/s", "counts"}
        ``"counts"`` is ``counts_per_dps`` counts per °/s.
    counts_per_dps : float, optional
        Sensitivity of ``"counts"``, counts per °/s; the default 131 is the LSB of a ±250 °/s,
        16-bit part.

    Returns
    -------
    float
        Raw units per rad/s.
    """
    if units in GYRO_RAD_S_PER_UNIT:
        return 1.0 / GYRO_RAD_S_PER_UNIT[units]
    if units == "counts":
        return counts_per_dps / GYRO_RAD_S_PER_UNIT["deg/s"]
    raise ValueError(f"Expected `gyro_units` to be one of {GYRO_UNITS}, got {units!r}.")


def raw_per_uT(units: str, counts_per_uT: float = MAG_COUNTS_PER_UT) -> float:
    """Sensitivity of a magnetometer raw unit, raw units per µT.

    Parameters
    ----------
    units : {"uT", "gauss", "counts"}
        ``"counts"`` is ``counts_per_uT`` counts per µT.
    counts_per_uT : float, optional
        Sensitivity of ``"counts"``; the default is 0.15 µT per LSB.

    Returns
    -------
    float
        Raw units per µT.
    """
    if units == "uT":
        return 1.0
    if units == "gauss":
        return 0.01
    if units == "counts":
        return counts_per_uT
    raise ValueError(f"Expected `mag.units` to be one of {MAG_UNITS}, got {units!r}.")


def default_accel_model(units: str = "m/s^2", counts_per_g: float = COUNTS_PER_G) -> AccelModel:
    """A typical MEMS accelerometer error, expressed in ``units``.

    Bias (0.25, −0.15, 0.35) m/s^2, scale (1.01, 0.985, 1.02) times the nominal sensitivity and
    non-orthogonality angles (0.5°, −0.3°, 0.8°).

    Parameters
    ----------
    units : {"m/s^2", "g", "counts"}
        Raw unit; see :func:`raw_per_m_s2`.
    counts_per_g : float, optional
        Sensitivity of ``"counts"``, counts per g.

    Returns
    -------
    AccelModel
        Bias in raw units, scale in raw units per m/s^2, angles in radians.
    """
    k = raw_per_m_s2(units, counts_per_g)
    return AccelModel(bias=k * np.array([0.25, -0.15, 0.35]),
                      scale=k * np.array([1.01, 0.985, 1.02]),
                      alpha=math.radians(0.5), beta=math.radians(-0.3), gamma=math.radians(0.8))


# -- rotations ---------------------------------------------------------------------------
def _rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: the 3x3 matrix of a rotation vector (axis·angle, rad)."""
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.eye(3)
    kx, ky, kz = rotvec / angle
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _rotate(axis: np.ndarray, angle: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate each row of ``v`` (M, 3) by its ``angle`` (M,) rad about one unit ``axis``."""
    c = np.cos(angle)[:, None]
    s = np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + np.outer(v @ axis, axis) * (1.0 - c)


def _rotvec_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation vector taking unit vector ``a`` onto unit vector ``b``."""
    cross = np.cross(a, b)
    sin = float(np.linalg.norm(cross))
    cos = float(a @ b)
    if sin > 1e-12:
        return cross * (math.atan2(sin, cos) / sin)
    if cos > 0:
        return np.zeros(3)
    # Antiparallel: every axis perpendicular to `a` is minimal; take one well conditioned.
    perpendicular = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
    return perpendicular * (math.pi / np.linalg.norm(perpendicular))


def _quaternion(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of a rotation vector."""
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(angle / 2)], rotvec * (math.sin(angle / 2) / angle)])


def _quaternion_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product, so that the matrix of ``p ⊗ q`` is ``R(p) @ R(q)``."""
    pw, pv = p[0], p[1:]
    qw, qv = q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def _rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion; stable up to and including half a turn."""
    if q[0] < 0:
        q = -q
    sin_half = float(np.linalg.norm(q[1:]))
    if sin_half < 1e-12:
        return 2.0 * q[1:] / q[0]
    return q[1:] * (2.0 * math.atan2(sin_half, q[0]) / sin_half)


def _minimum_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of the move done at normalised time ``tau`` in [0, 1], and its derivative.

    Zero velocity and acceleration at both ends, so the gyro and accelerometer see no steps.
    """
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2
    return s, ds


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# -- pose sets -----------------------------------------------------------------------------
def _faces() -> np.ndarray:
    # ±x, ±y, ±z in this order, so that consecutive faces are 90° apart.
    return np.vstack([np.eye(3), -np.eye(3)])


def _corners() -> np.ndarray:
    return np.array(list(itertools.product((1.0, -1.0), repeat=3))) / math.sqrt(3.0)


def _edges() -> np.ndarray:
    rows = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        for si, sj in itertools.product((1.0, -1.0), repeat=2):
            row = np.zeros(3)
            row[i], row[j] = si, sj
            rows.append(row)
    return np.array(rows) / math.sqrt(2.0)


_FIXED_SETS = {
    "faces": _faces,
    "corners": _corners,
    "faces-corners": lambda: np.vstack([_faces(), _corners()]),
    "edges": _edges,
}


def _fixed_set_size(kind: str) -> int:
    return len(_FIXED_SETS[kind]())


def pose_directions(kind: str, n: int | None, rng: np.random.Generator, *,
                    cap_deg: float = 60.0, tilt_deg: float = 3.0) -> np.ndarray:
    """Unit 'up' directions of a pose set in the platform frame.

    'Up' is the direction of the specific force measured at rest, i.e. the world +z axis seen
    from the platform.

    Parameters
    ----------
    kind : str
        One of :data:`POSE_SETS`. ``"faces"``: ±x, ±y, ±z (6). ``"corners"``:
        (±1, ±1, ±1)/√3 (8). ``"faces-corners"``: both (14). ``"edges"``: the 12 permutations of
        (±1, ±1, 0)/√2. ``"random"``: ``n`` uniform on the sphere. ``"cap"``: ``n`` uniform on
        the spherical cap within ``cap_deg`` of +z.
    n : int or None
        Number of poses; required for ``"random"`` and ``"cap"``, otherwise None or the size of
        the set.
    rng : numpy.random.Generator
        Source of the tilts and the random directions.
    cap_deg : float, optional
        Half-angle of the ``"cap"`` set, degrees.
    tilt_deg : float, optional
        The fixed sets are tilted, each direction independently and uniformly over a disc of
        this radius in degrees, as a hand places a device; 0 gives the exact set.

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        Unit vectors, platform frame.
    """
    if kind in _FIXED_SETS:
        nominal = _FIXED_SETS[kind]()
        if n is not None and n != len(nominal):
            raise ValueError(f"Expected `n` to be None or {len(nominal)} for {kind!r}, got {n}.")
        # A random direction perpendicular to each pose, then a tilt uniform over the disc.
        sideways = rng.standard_normal(nominal.shape)
        sideways = _unit(sideways - np.sum(sideways * nominal, axis=1, keepdims=True) * nominal)
        tilt = np.radians(tilt_deg) * np.sqrt(rng.uniform(size=(len(nominal), 1)))
        return np.cos(tilt) * nominal + np.sin(tilt) * sideways
    if kind not in POSE_SETS:
        raise ValueError(f"Expected `kind` to be one of {POSE_SETS}, got {kind!r}.")
    if n is None or n < 1:
        raise ValueError(f"Expected a positive number of poses `n` for {kind!r}, got {n}.")
    if kind == "random":
        return _unit(rng.standard_normal((n, 3)))
    # Uniform on a cap: cos(polar angle) is uniform (Archimedes' hat-box theorem).
    cos_polar = rng.uniform(math.cos(math.radians(cap_deg)), 1.0, size=n)
    sin_polar = np.sqrt(1.0 - cos_polar**2)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, size=n)
    return np.column_stack([sin_polar * np.cos(azimuth), sin_polar * np.sin(azimuth), cos_polar])


def _point_directions(spread: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """Unit 'up' of the ``n`` rows of a point set, platform frame, shape (n, 3).

    ``"random"``: independent and uniform on the sphere, as survey shots. ``"path"``: one slow
    continuous turn from pole to pole, as a hand rotates a device while a logger takes points:
    the spiral z = 1 − (2i + 1)/n, azimuth = √(nπ)·arccos z, whose turns are as far apart as
    its consecutive points, so the whole sphere is covered evenly; then a random rotation.
    """
    if spread == "random":
        return pose_directions("random", n, rng)
    z = 1.0 - (2.0 * np.arange(n) + 1.0) / n
    azimuth = math.sqrt(n * math.pi) * np.arccos(z)
    rho = np.sqrt(1.0 - z**2)
    spiral = np.column_stack([rho * np.cos(azimuth), rho * np.sin(azimuth), z])
    # A uniform random rotation: the matrix of a normalised 4-D Gaussian quaternion.
    turn = _rotation_matrix(_rotvec(_unit(rng.standard_normal(4))))
    return spiral @ turn.T


# -- configuration and result --------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class MagConfig:
    """The simulated magnetometer and the field it sees (see the module docstring).

    Fields are in µT and degrees unless named otherwise; the raw readings are in ``units``.

    Parameters
    ----------
    field_uT : float
        Norm of the Earth field, µT.
    dip_deg : float
        Inclination, degrees in [−90, 90], positive when the field points below the horizon
        (northern hemisphere).
    declination_deg : float
        Declination, degrees east of north; only the heading of the field in the world frame.
    hard_iron_uT : tuple of float
        Hard iron ``h``, µT, mag sensor frame; it may be much larger than the field.
    soft_iron : tuple of float
        Principal scales of the symmetric soft iron ``D_m``, dimensionless; their ratio is the
        axis ratio of the ellipsoid of raw readings.
    soft_iron_axes_deg : tuple of float
        Rotation vector, degrees, of the principal axes: ``D_m = Q·diag(soft_iron)·Qᵀ`` with
        ``Q = Exp(soft_iron_axes_deg)``.
    alignment_deg : tuple of float
        Rotation vector, degrees, of ``R_ma``: platform frame of the accelerometer to the
        magnetometer's frame (a small rotation when mounted on one board).
    noise_uT : float
        White noise per sample and axis, µT.
    units : {"uT", "gauss", "counts"}
        Raw unit; counts are rounded to integers.
    counts_per_uT : float
        Sensitivity of ``"counts"``, counts per µT.
    offset : float
        Zero offset added after quantisation, raw units.
    quantum : float
        LSB, raw units; readings are rounded to multiples of it (counts: to integers when 0).
    bursts : int
        Number of outlier bursts: contiguous runs of samples (rows of a point set) with an
        extra field, never in the initial rest.
    burst_samples : int
        Length of a burst, samples (rows).
    burst_uT : float
        Norm of the extra field of a burst, µT, platform frame, a random direction each.
    """

    field_uT: float = 50.0
    dip_deg: float = 60.0
    declination_deg: float = 0.0
    hard_iron_uT: tuple[float, float, float] = (12.0, -30.0, 45.0)
    soft_iron: tuple[float, float, float] = (1.12, 0.93, 1.0)
    soft_iron_axes_deg: tuple[float, float, float] = (20.0, -35.0, 50.0)
    alignment_deg: tuple[float, float, float] = (1.0, -0.8, 2.0)
    noise_uT: float = 0.3
    units: str = "uT"
    counts_per_uT: float = MAG_COUNTS_PER_UT
    offset: float = 0.0
    quantum: float = 0.0
    bursts: int = 0
    burst_samples: int = 100
    burst_uT: float = 40.0

    def __post_init__(self) -> None:
        for name in ("hard_iron_uT", "soft_iron", "soft_iron_axes_deg", "alignment_deg"):
            value = tuple(float(x) for x in getattr(self, name))
            if len(value) != 3 or not all(math.isfinite(x) for x in value):
                raise ValueError(f"Expected `mag.{name}` to have 3 values, all finite, got "
                                 f"{getattr(self, name)}.")
            object.__setattr__(self, name, value)
        raw_per_uT(self.units)
        for name in ("field_uT", "counts_per_uT", "burst_samples"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Expected `mag.{name}` > 0, got {value}.")
        for name in ("noise_uT", "quantum", "bursts", "burst_uT"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Expected `mag.{name}` >= 0, got {value}.")
        if min(self.soft_iron) <= 0:
            raise ValueError(f"Expected positive `mag.soft_iron` scales, got {self.soft_iron}.")
        for name in ("bursts", "burst_samples"):
            if getattr(self, name) != int(getattr(self, name)):
                raise ValueError(f"Expected a whole number `mag.{name}`, got "
                                 f"{getattr(self, name)}.")
        if not -90.0 <= self.dip_deg <= 90.0:
            raise ValueError(f"Expected `mag.dip_deg` in [-90, 90], got {self.dip_deg}.")
        for name in ("declination_deg", "offset"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Expected a finite `mag.{name}`, got {getattr(self, name)}.")

    @property
    def raw_per_uT(self) -> float:
        """Sensitivity ``k`` of ``units``, raw units per µT."""
        return raw_per_uT(self.units, self.counts_per_uT)

    @property
    def field_world_uT(self) -> np.ndarray:
        """The Earth field (3,), µT, world frame (x east, y north, z up)."""
        dip, declination = math.radians(self.dip_deg), math.radians(self.declination_deg)
        horizontal = self.field_uT * math.cos(dip)
        return np.array([horizontal * math.sin(declination), horizontal * math.cos(declination),
                         -self.field_uT * math.sin(dip)])

    @property
    def soft_iron_matrix(self) -> np.ndarray:
        """``D_m`` (3, 3), symmetric positive definite, dimensionless."""
        q = _rotation_matrix(np.radians(self.soft_iron_axes_deg))
        return (q * np.array(self.soft_iron)) @ q.T

    @property
    def alignment_matrix(self) -> np.ndarray:
        """``R_ma`` (3, 3): platform-frame vectors to the magnetometer's frame."""
        return _rotation_matrix(np.radians(self.alignment_deg))

    @property
    def matrix(self) -> np.ndarray:
        """The whole ``k·D_m·R_ma`` (3, 3), raw units per µT, platform frame in."""
        return self.raw_per_uT * self.soft_iron_matrix @ self.alignment_matrix

    @property
    def offset_raw(self) -> np.ndarray:
        """The whole offset ``k·h + offset`` (3,), raw units."""
        return self.raw_per_uT * np.array(self.hard_iron_uT) + self.offset


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """What to simulate. Durations in seconds, rates in Hz, angles in degrees unless named.

    Parameters
    ----------
    poses : str
        Pose set, one of :data:`POSE_SETS`; poses are visited in the order of
        :func:`pose_directions`.
    n_poses : int or None
        Number of poses for ``"random"`` and ``"cap"``.
    cap_deg : float
        Half-angle of the ``"cap"`` set, degrees.
    tilt_deg : float
        Hand-placement tilt of the fixed pose sets, degrees (see :func:`pose_directions`).
    hold_s : float
        Static hold per pose, s.
    rest_s : float
        Initial rest, s. It is spent in the first pose before its hold, so the first hold lasts
        ``rest_s + hold_s``; creep and knocks never touch it (detectors calibrate their noise
        floor and the gyro bias on it).
    move_s : float
        Duration of each rotation between poses, s.
    move_yaw_deg : float
        Each move adds a yaw (rotation about world up) uniform in ±``move_yaw_deg`` degrees to
        the smallest rotation between the two 'up' directions, so that motions excite several
        gyro axes.
    rate_hz : float
        Sample rate, Hz.
    gravity_m_s2 : float
        Local gravity, m/s^2.
    accel_model : AccelModel or None
        True accelerometer error, raw = D·a + b with D in raw units per m/s^2. None (the default)
        is replaced at construction by ``default_accel_model(accel_units, accel_counts_per_g)``,
        so the attribute is always an AccelModel; pass ``accel_model=None`` again to
        ``dataclasses.replace`` when changing ``accel_units``. It excludes ``accel_offset``.
    accel_units : {"m/s^2", "g", "counts"}
        Raw unit of the accelerometer (see :func:`raw_per_m_s2`). It labels the raw data and
        converts ``accel_noise``; D must already include it.
    accel_counts_per_g : float
        Sensitivity of the ``"counts"`` unit, counts per g (2048: ±16 g, 4096: ±8 g, 16-bit).
    accel_noise : float
        White noise standard deviation per sample and axis, m/s^2; added in raw units as
        ``accel_noise · raw_per_m_s2(accel_units, accel_counts_per_g)``.
    accel_quantum : float
        LSB, raw units; readings are rounded to multiples of it. 0 disables quantisation.
    accel_range : float
        Saturation limit per axis, raw units; readings are clipped to ±accel_range before
        ``accel_offset`` is added.
    accel_offset : float
        Zero offset added to every reading after quantisation and clipping, raw units: 32768
        with ``accel_units="counts"``, ``accel_quantum=1`` and ``accel_range=32767`` gives the
        offset-binary integers in [1, 65535] of a 16-bit ADC.
    gyro : bool
        Also simulate a gyroscope.
    gyro_bias_rad_s : tuple of float
        Gyro bias, rad/s.
    gyro_scale : tuple of float
        Gyro diagonal scale, dimensionless.
    gyro_misalignment : tuple of float
        The six off-diagonal terms of ``C_g`` (see the module docstring), dimensionless (radians
        for small angles), in the order ``C_xy, C_xz, C_yx, C_yz, C_zx, C_zy``: ``C_xy`` is how
        much of the platform y rate the x axis senses. All zero (the default) gives the
        diagonal model.
    gyro_noise_rad_s : float
        Gyro white noise standard deviation per sample and axis, rad/s.
    gyro_units : {"rad/s", "deg/s", "counts"}
        Raw unit of the gyro columns (see :func:`raw_per_rad_s`); readings in ``"counts"`` are
        rounded to integers.
    gyro_counts_per_dps : float
        Sensitivity of the gyro ``"counts"`` unit, counts per °/s.
    gyro_offset : float
        Zero offset added to every gyro reading, raw units (32768 for offset-binary counts).
    earth_rate : bool
        Add the Earth rotation (7.292115e-5 rad/s) at ``latitude_deg`` to the true rate.
    latitude_deg : float
        Latitude, degrees; the Earth rate in the world frame is ω_ie·[0, cos φ, sin φ].
    hand_tremor_m_s2 : float
        Standard deviation of a white translational acceleration during holds, m/s^2 per axis,
        world frame; unlike ``accel_noise`` it passes through D like any real acceleration.
    translation_m_s2 : float
        Peak translational acceleration during moves, m/s^2: one sine period along a random
        direction, so the device ends each move at rest.
    creep_poses : int
        Number of holds (chosen at random, never the first) during which the device rotates
        slowly about a horizontal world axis: the docs/method.md, step 1: slow creep.
    creep_rate_deg_s : float
        Rate of that rotation, deg/s.
    disturbed_poses : int
        Number of holds (chosen at random, never the first) that get a knock.
    bump_m_s2 : float
        Peak translational acceleration of a knock, m/s^2.
    bump_s : float
        Duration of a knock, s: one sine period along a random direction, placed at random in
        the middle half of the hold; also the size of a point-set outlier.
    noisy_poses : int
        Number of holds (chosen at random, never the first) whose accelerometer noise is
        ``noisy_factor`` times that of the others: a white translational acceleration of
        ``√(noisy_factor² − 1)·√(accel_noise² + hand_tremor_m_s2²)`` m/s^2 per axis (a
        restless hand), and gyro noise ``noisy_factor·gyro_noise_rad_s``.
    noisy_factor : float
        Noise of a noisy hold over that of the others, ≥ 1.
    point_set : bool
        Instead of a timed recording, ``n_points`` untimed rows, one static sample per
        orientation, each with its own independent noise (Magneto-style files, survey shots).
        Holds, creep, knocks, noisy holds and bursty stamps do not apply.
    n_points : int
        Number of rows of a point set.
    point_spread : {"random", "path"}
        Orientations of a point set: uniform on the sphere, or along one slow continuous turn
        covering it (see :data:`POINT_SPREADS`).
    point_outliers : int
        Number of point-set rows (chosen at random) disturbed by a translational acceleration
        of ``bump_m_s2`` in a random direction.
    bursty : int
        0: one time stamp per sample. K ≥ 2: a USB/BLE logger's stamps: samples arrive in
        bursts of K/2 to 3K/2 (uniform, mean K) and every sample of a burst gets the true
        time of its last sample, so most stamp differences are 0 while the span over the count
        still gives ``rate_hz``.
    accel : bool
        Write the accelerometer. False leaves it out of the output only: it is still simulated,
        so the other triads are those of the same recording with it.
    mag : MagConfig or None
        Also simulate a magnetometer (None, the default: no magnetometer).
    motion : {"poses", "tumble"}
        ``"poses"``: static holds joined by moves. ``"tumble"``: after the initial rest
        (``rest_s``), one continuous slow rotation of ``tumble_s`` seconds (see
        :func:`simulate`); holds, creep, knocks and noisy holds do not apply, ``hand_tremor_m_s2``
        does.
    tumble_coverage : {"sphere", "cap", "yaw"}
        What the platform's 'up' sweeps during a tumble: the whole sphere, the cap within
        ``cap_deg`` of +z (heading turning twice), or within ``tilt_deg`` of +z while the
        heading turns twice (a vehicle or a turntable).
    tumble_s : float
        Duration of the tumble, s.
    tumble_turns : float
        Turns of the spiral swept by 'up' during a tumble; its turns are 180°/``tumble_turns``
        apart on the sphere.
    """

    poses: str = "faces-corners"
    n_poses: int | None = None
    cap_deg: float = 60.0
    tilt_deg: float = 3.0
    hold_s: float = 10.0
    rest_s: float = 5.0
    move_s: float = 2.0
    move_yaw_deg: float = 90.0
    rate_hz: float = 100.0
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    accel_model: AccelModel | None = None
    accel_units: str = "m/s^2"
    accel_noise: float = 0.01
    accel_quantum: float = 0.0
    accel_range: float = math.inf
    accel_counts_per_g: float = COUNTS_PER_G
    accel_offset: float = 0.0
    gyro: bool = True
    gyro_bias_rad_s: tuple[float, float, float] = (0.003, -0.002, 0.004)
    gyro_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gyro_misalignment: tuple[float, float, float, float, float, float] = (0.0,) * 6
    gyro_noise_rad_s: float = 0.0005
    gyro_units: str = "rad/s"
    gyro_counts_per_dps: float = COUNTS_PER_DPS
    gyro_offset: float = 0.0
    earth_rate: bool = True
    latitude_deg: float = 45.0
    hand_tremor_m_s2: float = 0.0
    translation_m_s2: float = 0.5
    creep_poses: int = 0
    creep_rate_deg_s: float = 1.5
    disturbed_poses: int = 0
    bump_m_s2: float = 5.0
    bump_s: float = 0.2
    noisy_poses: int = 0
    noisy_factor: float = 2.5
    point_set: bool = False
    n_points: int = 200
    point_spread: str = "random"
    point_outliers: int = 0
    bursty: int = 0
    accel: bool = True
    mag: MagConfig | None = None
    motion: str = "poses"
    tumble_coverage: str = "sphere"
    tumble_s: float = 60.0
    tumble_turns: float = 8.0

    def __post_init__(self) -> None:
        raw_per_m_s2(self.accel_units)  # validates the unit
        raw_per_rad_s(self.gyro_units)
        for name in ("accel_counts_per_g", "gyro_counts_per_dps"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"Expected `{name}` > 0, got {getattr(self, name)}.")
        if self.accel_model is None:
            object.__setattr__(self, "accel_model",
                               default_accel_model(self.accel_units, self.accel_counts_per_g))
        elif not isinstance(self.accel_model, AccelModel):
            raise ValueError(f"Expected `accel_model` to be an AccelModel, got "
                             f"{type(self.accel_model).__name__}.")
        for name, size in (("gyro_bias_rad_s", 3), ("gyro_scale", 3), ("gyro_misalignment", 6)):
            value = tuple(float(x) for x in getattr(self, name))
            if len(value) != size or not all(math.isfinite(x) for x in value):
                raise ValueError(f"Expected `{name}` to have {size} values, all finite, "
                                 f"got {getattr(self, name)}.")
            object.__setattr__(self, name, value)
        for name in ("hold_s", "move_s", "rate_hz", "gravity_m_s2", "accel_range", "bump_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Expected `{name}` > 0, got {getattr(self, name)}.")
        for name in ("rest_s", "accel_noise", "accel_quantum", "gyro_noise_rad_s",
                     "hand_tremor_m_s2", "translation_m_s2", "creep_poses", "disturbed_poses",
                     "noisy_poses", "point_outliers", "bursty"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Expected `{name}` >= 0, got {getattr(self, name)}.")
        for name in ("accel_offset", "gyro_offset"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Expected a finite `{name}`, got {getattr(self, name)}.")
        if not self.noisy_factor >= 1:
            raise ValueError(f"Expected `noisy_factor` >= 1, got {self.noisy_factor}.")
        if self.noisy_poses and not (self.accel_noise or self.hand_tremor_m_s2):
            raise ValueError("Expected `accel_noise` > 0 for noisy holds to be noisier than the "
                             f"rest, got {self.accel_noise}.")
        if self.bursty == 1:
            raise ValueError("Expected `bursty` = 0 (one stamp per sample) or a burst of >= 2 "
                             "samples, got 1.")
        if self.point_spread not in POINT_SPREADS:
            raise ValueError(f"Expected `point_spread` to be one of {POINT_SPREADS}, got "
                             f"{self.point_spread!r}.")
        if min(self.gyro_scale) <= 0:
            raise ValueError(f"Expected positive `gyro_scale`, got {self.gyro_scale}.")
        if self.poses not in POSE_SETS:
            raise ValueError(f"Expected `poses` to be one of {POSE_SETS}, got {self.poses!r}.")
        self._check_new_triads()
        if self.point_set:
            self._check_point_set()
        else:
            self._check_timeline()
        if self.mag is not None:
            self._check_bursts(self.mag)

    def _check_new_triads(self) -> None:
        if self.mag is not None and not isinstance(self.mag, MagConfig):
            raise ValueError(f"Expected `mag` to be a MagConfig or None, got "
                             f"{type(self.mag).__name__}.")
        if not (self.accel or self.gyro or self.mag is not None):
            raise ValueError("Expected at least one triad (`accel`, `gyro` or `mag`), got none.")
        if self.motion not in MOTIONS:
            raise ValueError(f"Expected `motion` to be one of {MOTIONS}, got {self.motion!r}.")
        if self.tumble_coverage not in TUMBLE_COVERAGES:
            raise ValueError(f"Expected `tumble_coverage` to be one of {TUMBLE_COVERAGES}, got "
                             f"{self.tumble_coverage!r}.")
        for name in ("tumble_s", "tumble_turns"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"Expected `{name}` > 0, got {getattr(self, name)}.")
        if self.motion == "tumble":
            if self.point_set:
                raise ValueError("Expected `motion` = 'poses' with `point_set` (a point set "
                                 "has no motion), got 'tumble'.")
            for name in ("creep_poses", "disturbed_poses", "noisy_poses"):
                if getattr(self, name):
                    raise ValueError(f"Expected `{name}` = 0 with `motion` = 'tumble' (a tumble "
                                     f"has no holds but the rest), got {getattr(self, name)}.")

    def _check_bursts(self, mag: MagConfig) -> None:
        rows = self.n_points if self.point_set else (
            round(self.duration_s * self.rate_hz) - round(self.rest_s * self.rate_hz))
        if mag.bursts * mag.burst_samples > rows:
            where = "rows of the point set" if self.point_set else "samples after the rest"
            raise ValueError(f"Expected `mag.bursts` x `mag.burst_samples` <= {rows} (the "
                             f"{where}), got {mag.bursts} x {mag.burst_samples}.")

    def _check_timeline(self) -> None:
        if self.point_outliers:
            raise ValueError(f"Expected `point_outliers` = 0 without `point_set` (outliers are "
                             f"rows of a point set), got {self.point_outliers}.")
        if self.poses in _FIXED_SETS:
            if self.n_poses is not None and self.n_poses != _fixed_set_size(self.poses):
                raise ValueError(f"Expected `n_poses` to be None or "
                                 f"{_fixed_set_size(self.poses)} for {self.poses!r}, "
                                 f"got {self.n_poses}.")
        elif self.n_poses is None or self.n_poses < 1:
            raise ValueError(f"Expected a positive `n_poses` for {self.poses!r}, "
                             f"got {self.n_poses}.")
        for name in ("creep_poses", "disturbed_poses", "noisy_poses"):
            if getattr(self, name) > self.pose_count - 1:
                raise ValueError(f"Expected `{name}` <= {self.pose_count - 1} (every hold but "
                                 f"the first), got {getattr(self, name)}.")
        if self.disturbed_poses and not self.bump_s < self.hold_s / 2:
            raise ValueError(f"Expected `bump_s` < hold_s / 2 = {self.hold_s / 2} for a knock "
                             f"inside the hold, got {self.bump_s}.")

    def _check_point_set(self) -> None:
        if not self.n_points >= 1:
            raise ValueError(f"Expected a positive `n_points` for a point set, got "
                             f"{self.n_points}.")
        for name in ("creep_poses", "disturbed_poses", "noisy_poses", "bursty"):
            if getattr(self, name):
                raise ValueError(f"Expected `{name}` = 0 with `point_set` (its rows are "
                                 f"untimed single samples), got {getattr(self, name)}.")
        if self.point_outliers > self.n_points:
            raise ValueError(f"Expected `point_outliers` <= `n_points` = {self.n_points}, got "
                             f"{self.point_outliers}.")

    @property
    def pose_count(self) -> int:
        """Number of poses P: holds (1 for a tumble: its rest), or rows of a point set."""
        if self.point_set:
            return self.n_points
        if self.motion == "tumble":
            return 1
        if self.poses in _FIXED_SETS:
            return _fixed_set_size(self.poses)
        return int(self.n_poses)  # type: ignore[arg-type]  # validated in __post_init__

    @property
    def gyro_raw_per_rad_s(self) -> float:
        """Sensitivity of ``gyro_units``, raw units per rad/s."""
        return raw_per_rad_s(self.gyro_units, self.gyro_counts_per_dps)

    @property
    def gyro_matrix(self) -> np.ndarray:
        """The gyro's ``D_g = diag(gyro_scale)·C_g``, dimensionless (3, 3), platform frame in,
        sensor frame out; ``gyro_raw_per_rad_s`` times it is raw units per rad/s."""
        c = np.eye(3)
        c[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = self.gyro_misalignment
        return np.array(self.gyro_scale)[:, None] * c

    @property
    def raw_accel_model(self) -> AccelModel:
        """The whole accelerometer truth raw = D·a + b: ``accel_model`` with ``accel_offset``
        added to its bias (raw units); clipping aside, ``raw_accel_model.apply`` of a reading is
        the specific force in m/s^2."""
        model = self.accel_model
        assert model is not None  # resolved by __post_init__
        if not self.accel_offset:
            return model
        return dataclasses.replace(model, bias=model.bias + self.accel_offset)

    @property
    def duration_s(self) -> float:
        """Length of the recording, s (0 for a point set)."""
        if self.point_set:
            return 0.0
        if self.motion == "tumble":
            return self.rest_s + self.tumble_s
        return self.rest_s + self.pose_count * self.hold_s + (self.pose_count - 1) * self.move_s


@dataclass(frozen=True, kw_only=True, eq=False)
class Simulation:
    """A simulated recording and its truth. Arrays are read-only.

    In a point set (``config.point_set``) every row is its own pose (P = N) and nothing is
    timed: ``t_s`` and ``holds`` are None.

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,), or None
        Time stamps, s. Sample i is taken at i / ``config.rate_hz``; that is its stamp unless
        ``config.bursty``, where it is the time of the last sample of its burst.
    accel_raw : numpy.ndarray, shape (N, 3), or None
        Accelerometer readings, raw units (``config.accel_units``), sensor frame; None when
        ``config.accel`` is False.
    gyro_raw : numpy.ndarray, shape (N, 3), or None
        Gyroscope readings, raw units (``config.gyro_units``), sensor frame; None when
        ``config.gyro`` is False.
    holds : numpy.ndarray, shape (P, 2), or None
        ``[start_s, end_s)`` of every true static hold (true time), creeping, disturbed and
        noisy ones included.
    directions : numpy.ndarray, shape (P, 3)
        Unit 'up' (true specific-force direction at rest), platform frame, at each hold's start
        or of each point-set row.
    creeping : numpy.ndarray, shape (P,), bool
        Holds during which the device creeps.
    disturbed : numpy.ndarray, shape (P,), bool
        Holds that contain a knock.
    bump_start_s : numpy.ndarray, shape (P,)
        Start of each knock, s; NaN for undisturbed holds.
    noisy : numpy.ndarray, shape (P,), bool
        Holds with ``config.noisy_factor`` times the noise of the others.
    outliers : numpy.ndarray, shape (P,), bool
        Point-set rows disturbed by ``config.bump_m_s2``; all False in a timed recording.
    motion_rotvecs : numpy.ndarray, shape (P − 1, 3), or None
        The rotation of each move between holds k and k + 1, as a rotation vector (axis·angle,
        rad) in the platform frame at the move's start: ``Exp(motion_rotvecs[k])`` maps the
        platform frame at the move's end to the one at its start, so it takes the 'up' at the
        end of the move (``directions[k + 1]``) to the 'up' at its start, and the body rate
        integrated over the move (Earth rate aside) is this rotation. None for a point set.
    mag_raw : numpy.ndarray, shape (N, 3), or None
        Magnetometer readings, raw units (``config.mag.units``), mag sensor frame; None without
        ``config.mag``.
    mag_bursts : numpy.ndarray, shape (K, 2), int, or None
        ``[first, end)`` rows of each outlier burst, in order; None without ``config.mag``.
    mag_burst_uT : numpy.ndarray, shape (K, 3), or None
        The extra field of each burst, µT, platform frame; None without ``config.mag``.
    config : SimConfig
        What was simulated.
    """

    t_s: np.ndarray | None
    accel_raw: np.ndarray | None
    gyro_raw: np.ndarray | None
    holds: np.ndarray | None
    directions: np.ndarray
    creeping: np.ndarray
    disturbed: np.ndarray
    bump_start_s: np.ndarray
    noisy: np.ndarray
    outliers: np.ndarray
    motion_rotvecs: np.ndarray | None
    config: SimConfig
    mag_raw: np.ndarray | None = None
    mag_bursts: np.ndarray | None = None
    mag_burst_uT: np.ndarray | None = None

    def truth(self) -> dict:
        """The known truth as plain JSON values (dicts, lists, str, float, int, bool, None).

        Returns
        -------
        dict
            ``accel``: units, ``counts_per_g`` (None unless counts), ``zero_offset``, reference
            norm (gravity, m/s^2), correction ``calibrated = matrix · (raw − offset)``
            (the offset includes ``zero_offset``), model parameters (bias likewise), noise
            standard deviation in raw units (``noisy_noise_std`` in noisy holds), quantum and
            range (None when unlimited, and applied before ``zero_offset``). ``gyro``: units,
            ``raw_per_rad_s``, ``counts_per_dps`` (None unless counts), ``zero_offset``, the
            correction to rad/s, the model (bias in raw units, scale in raw units per rad/s),
            ``bias_rad_s``, noise in raw units, Earth rate, or None without a gyro. The
            correction is ``(k·D_g)⁻¹`` and the model's ``matrix`` is ``k·D_g`` (raw units per
            rad/s, platform frame in), ``misalignment`` the six terms of ``C_g``.
            ``motions`` (None for a point set): one entry per move, ``poses`` [k, k + 1],
            ``start_s``/``end_s`` and ``rotvec_rad`` (see ``motion_rotvecs``).
            ``timestamps``: ``rate_hz`` (true), ``bursty`` and ``stamp`` (how the t column
            was made), None for a point set. ``holds_s`` (None for a point set),
            ``directions``, ``creeping``, ``disturbed``, ``bump_start_s`` (None for
            undisturbed holds), ``noisy``, ``outliers``, and ``config``: every SimConfig field
            (the accel model as its named parameters, infinities as None). ``accel`` is None
            when ``config.accel`` is False. ``mag`` (only with ``config.mag``): units,
            ``raw_per_uT``, ``counts_per_uT`` (None unless counts), ``zero_offset``,
            ``field_norm_uT``, ``dip_deg``, ``declination_deg``, ``field_world_uT``, the
            correction to µT (``matrix`` M and ``offset`` b, which includes ``zero_offset``; M
            is ``(k·D_m·R_ma)⁻¹``, aligned to the accel platform frame, when the accelerometer
            is written, else the symmetric ``(k·D_m)⁻¹``, the frame noted in ``frame``),
            ``symmetric_matrix`` and ``aligned_matrix`` (both Ms), the model (``hard_iron``
            raw, ``soft_iron`` k·D_m raw per µT, ``alignment`` R_ma, ``matrix`` k·D_m·R_ma),
            ``noise_std`` and ``quantum`` in raw units, and ``outliers``: ``rows`` [first, end)
            and ``start_s``/``end_s`` (None for a point set) of each burst and its
            ``field_uT`` (platform frame).
        """
        cfg = self.config
        model = cfg.raw_accel_model
        k_accel = raw_per_m_s2(cfg.accel_units, cfg.accel_counts_per_g)
        accel_noise_std = cfg.accel_noise * k_accel
        accel: dict | None = {
            "units": {"raw": cfg.accel_units, "calibrated": "m/s^2"},
            "counts_per_g": cfg.accel_counts_per_g if cfg.accel_units == "counts" else None,
            "zero_offset": float(cfg.accel_offset),
            "reference_norm": float(cfg.gravity_m_s2),
            "correction": {"matrix": model.correction.tolist(), "offset": model.bias.tolist()},
            "model": {"bias": model.bias.tolist(), "scale": model.scale.tolist(),
                      "nonorthogonality": {"alpha": model.alpha, "beta": model.beta,
                                           "gamma": model.gamma}},
            "noise_std": accel_noise_std,
            "noisy_noise_std": cfg.noisy_factor * accel_noise_std if cfg.noisy_poses else None,
            "quantum": float(cfg.accel_quantum),
            "range": _json_value(cfg.accel_range),
        }
        gyro = None
        if cfg.gyro:
            k = cfg.gyro_raw_per_rad_s
            scale = k * np.array(cfg.gyro_scale)
            bias = k * np.array(cfg.gyro_bias_rad_s) + cfg.gyro_offset
            d = k * cfg.gyro_matrix
            correction = np.linalg.inv(d) if any(cfg.gyro_misalignment) else np.diag(1.0 / scale)
            gyro = {
                "units": {"raw": cfg.gyro_units, "calibrated": "rad/s"},
                "raw_per_rad_s": k,
                "counts_per_dps": cfg.gyro_counts_per_dps if cfg.gyro_units == "counts" else None,
                "zero_offset": float(cfg.gyro_offset),
                "correction": {"matrix": correction.tolist(), "offset": bias.tolist()},
                "model": {"bias": bias.tolist(), "scale": scale.tolist(),
                          "misalignment": list(cfg.gyro_misalignment), "matrix": d.tolist()},
                "bias_rad_s": list(cfg.gyro_bias_rad_s),
                "noise_std": k * cfg.gyro_noise_rad_s,
                "earth_rate_rad_s": EARTH_RATE_RAD_S if cfg.earth_rate else 0.0,
            }
        if not cfg.accel:
            accel = None
        timestamps = None
        if not cfg.point_set:
            timestamps = {"rate_hz": float(cfg.rate_hz), "bursty": cfg.bursty,
                          "stamp": "time of the last sample of its burst" if cfg.bursty
                          else "i / rate_hz"}
        truth = {
            "accel": accel,
            "gyro": gyro,
            "timestamps": timestamps,
            "holds_s": None if self.holds is None else self.holds.tolist(),
            "directions": self.directions.tolist(),
            "creeping": self.creeping.tolist(),
            "disturbed": self.disturbed.tolist(),
            "bump_start_s": [None if math.isnan(x) else float(x) for x in self.bump_start_s],
            "noisy": self.noisy.tolist(),
            "outliers": self.outliers.tolist(),
            "motions": None if self.motion_rotvecs is None or self.holds is None else [
                {"poses": [k, k + 1], "start_s": float(self.holds[k, 1]),
                 "end_s": float(self.holds[k + 1, 0]), "rotvec_rad": rotvec.tolist()}
                for k, rotvec in enumerate(self.motion_rotvecs)],
            "config": {f.name: _json_value(getattr(cfg, f.name))
                       for f in dataclasses.fields(cfg)},
        }
        if cfg.mag is not None:
            # Only with a magnetometer, so that recordings without one keep their truth.
            truth["mag"] = self._mag_truth(cfg.mag)
        return truth

    def _mag_truth(self, mag: MagConfig) -> dict:
        assert self.mag_bursts is not None and self.mag_burst_uT is not None
        k = mag.raw_per_uT
        aligned = np.linalg.inv(mag.matrix)
        symmetric = np.linalg.inv(k * mag.soft_iron_matrix)
        timed = self.t_s is not None
        rate = self.config.rate_hz
        return {
            "units": {"raw": mag.units, "calibrated": "uT"},
            "raw_per_uT": k,
            "counts_per_uT": mag.counts_per_uT if mag.units == "counts" else None,
            "zero_offset": float(mag.offset),
            "field_norm_uT": float(mag.field_uT),
            "dip_deg": float(mag.dip_deg),
            "declination_deg": float(mag.declination_deg),
            "field_world_uT": mag.field_world_uT.tolist(),
            "frame": "accel platform" if self.config.accel else "symmetric",
            "correction": {"matrix": (aligned if self.config.accel else symmetric).tolist(),
                           "offset": mag.offset_raw.tolist()},
            "aligned_matrix": aligned.tolist(),
            "symmetric_matrix": symmetric.tolist(),
            "model": {"hard_iron": mag.offset_raw.tolist(),
                      "soft_iron": (k * mag.soft_iron_matrix).tolist(),
                      "alignment": mag.alignment_matrix.tolist(), "matrix": mag.matrix.tolist()},
            "noise_std": k * mag.noise_uT,
            "quantum": float(mag.quantum),
            "outliers": [
                {"rows": [int(first), int(end)],
                 "start_s": float(first / rate) if timed else None,
                 "end_s": float(end / rate) if timed else None, "field_uT": extra.tolist()}
                for (first, end), extra in zip(self.mag_bursts, self.mag_burst_uT, strict=True)],
        }


def _json_value(value: object) -> object:
    if isinstance(value, AccelModel):
        return dict(zip(PARAMETER_NAMES, value.as_vector().tolist(), strict=True))
    if isinstance(value, MagConfig):
        return {f.name: _json_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- the simulation ------------------------------------------------------------------------
def _accel_reading(config: SimConfig, model: AccelModel, specific_force: np.ndarray,
                   noise_raw: float, rng: np.random.Generator) -> np.ndarray:
    """Raw accelerometer readings (M, 3) of a specific force (M, 3) in m/s^2, platform frame."""
    raw = model.to_raw(specific_force)
    if noise_raw:
        raw += noise_raw * rng.standard_normal(raw.shape)
    if config.accel_quantum:
        raw = config.accel_quantum * np.round(raw / config.accel_quantum)
    raw = np.clip(raw, -config.accel_range, config.accel_range)
    if config.accel_offset:
        # The ADC saturates on the signed value; offset binary is only how it is written.
        raw += config.accel_offset
    return raw


def _gyro_reading(config: SimConfig, omega: np.ndarray, noise_rad_s: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Raw gyro readings (M, 3) of a true rate (M, 3) in rad/s, platform frame."""
    if any(config.gyro_misalignment):
        gyro = omega @ config.gyro_matrix.T + np.array(config.gyro_bias_rad_s)
    else:
        gyro = omega * np.array(config.gyro_scale) + np.array(config.gyro_bias_rad_s)
    if noise_rad_s:
        gyro += noise_rad_s * rng.standard_normal(gyro.shape)
    if config.gyro_units != "rad/s":
        gyro *= config.gyro_raw_per_rad_s
    if config.gyro_units == "counts":
        gyro = np.round(gyro)
    if config.gyro_offset:
        gyro += config.gyro_offset
    return gyro


def _earth_rate_world(config: SimConfig) -> np.ndarray:
    """Earth rotation in the world frame (east, north, up), rad/s."""
    if not config.earth_rate:
        return np.zeros(3)
    latitude = math.radians(config.latitude_deg)
    return EARTH_RATE_RAD_S * np.array([0.0, math.cos(latitude), math.sin(latitude)])


def _readonly(simulation: Simulation) -> Simulation:
    for field in dataclasses.fields(simulation):
        value = getattr(simulation, field.name)
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return simulation


def _bursty_stamps(n: int, config: SimConfig, rng: np.random.Generator) -> np.ndarray:
    """Time stamps (n,) of a logger that delivers samples in bursts of about ``config.bursty``.

    Each burst is stamped with the true time of its last sample, when it reaches the host.
    """
    k = config.bursty
    smallest = k - k // 2
    sizes = rng.integers(smallest, k + k // 2 + 1, size=n // smallest + 1)
    ends = np.cumsum(sizes)
    burst = np.searchsorted(ends, np.arange(n), side="right")
    return np.minimum(ends[burst] - 1, n - 1) / config.rate_hz


def _mag_reading(mag: MagConfig, field_body_uT: np.ndarray, first: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw magnetometer readings of the true field (N, 3), µT, platform frame.

    Returns the readings (N, 3), the ``[first, end)`` rows of the bursts (K, 2), placed at
    random without overlap in rows ``first`` onwards, and their extra fields (K, 3), µT.
    """
    n, length = len(field_body_uT), mag.burst_samples
    # K blocks among the free rows: K sorted distinct slots, each block shifting the next.
    slots = np.sort(rng.choice(n - first - mag.bursts * length + mag.bursts, size=mag.bursts,
                               replace=False))
    starts = first + slots + np.arange(mag.bursts) * (length - 1)
    bursts = np.column_stack([starts, starts + length]).astype(int)
    extra = mag.burst_uT * _unit(rng.standard_normal((mag.bursts, 3)))
    field = field_body_uT.copy()
    for (start, end), vector in zip(bursts, extra, strict=True):
        field[start:end] += vector
    raw = field @ mag.matrix.T + mag.raw_per_uT * np.array(mag.hard_iron_uT)
    if mag.noise_uT:
        raw += mag.raw_per_uT * mag.noise_uT * rng.standard_normal(raw.shape)
    quantum = mag.quantum or (1.0 if mag.units == "counts" else 0.0)
    if quantum:
        raw = quantum * np.round(raw / quantum)
    if mag.offset:
        raw += mag.offset
    return raw, bursts, extra.reshape(-1, 3)


def _tumble_path(config: SimConfig, lam: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """'Up' in the platform frame (M, 3) and heading (M,), rad, along a tumble at ``lam``.

    ``lam`` in [0, 1] is the fraction of the path done. 'Up' runs along a spiral of
    ``tumble_turns`` turns from +z (polar angle proportional to ``lam``, so the speed stays
    bounded at the poles), to −z for the sphere, to ``cap_deg`` for the cap, and wobbles
    within ``tilt_deg`` for yaw; the heading adds a slow random swing (and two turns for the
    cap and yaw), so that a fixed field is seen from every side the coverage allows.
    """
    top = {"sphere": math.pi, "cap": math.radians(config.cap_deg),
           "yaw": math.radians(config.tilt_deg)}[config.tumble_coverage]
    phase = rng.uniform(0.0, 2.0 * math.pi, size=2)
    if config.tumble_coverage == "yaw":
        polar = top * 0.5 * (1.0 - np.cos(6.0 * math.pi * lam + phase[1]))
    else:
        polar = top * lam
    azimuth = 2.0 * math.pi * config.tumble_turns * lam
    up = np.column_stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                          np.cos(polar)])
    if config.tumble_coverage == "sphere":
        turn = _rotation_matrix(_rotvec(_unit(rng.standard_normal(4))))
    else:
        turn = _rotation_matrix(rng.uniform(-math.pi, math.pi) * _Z)
    turns = 0.0 if config.tumble_coverage == "sphere" else 2.0
    heading = (2.0 * math.pi * turns * lam
               + 0.5 * math.pi * np.sin(6.0 * math.pi * lam + phase[0]))
    return up @ turn.T, heading


def _tumble_progress(t: np.ndarray, duration: float) -> np.ndarray:
    """Fraction of the path done at ``t`` (s) in [0, duration]: constant speed between
    raised-cosine ramps of min(2 s, duration/4) at both ends, so the motion starts and ends
    at rest without steps in the gyro."""
    ramp = min(2.0, duration / 4.0)

    def ramped(x: np.ndarray) -> np.ndarray:
        return x / 2.0 - ramp / (2.0 * math.pi) * np.sin(math.pi * x / ramp)

    done = np.where(t < ramp, ramped(np.minimum(t, ramp)), ramp / 2.0 + (t - ramp))
    end = duration - t
    total = duration - ramp
    done = np.where(end < ramp, total - ramped(np.clip(end, 0.0, ramp)), done)
    return np.clip(done / total, 0.0, 1.0)


def _tumble_orientations(ups: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Platform → world rotations (M, 3, 3) along a path of 'up' and heading, and the body
    rotation vectors (M − 1, 3), rad, from each sample to the next.

    Each step turns the platform by the smallest rotation taking the next 'up' onto the
    current one, then by the heading change about world up, so the path is continuous even
    through 'up' = −z, where a closed form from 'up' alone is not.
    """
    nxt, cur = ups[1:], ups[:-1]
    cross = np.cross(nxt, cur)
    sin = np.linalg.norm(cross, axis=1)
    angle = np.arctan2(sin, np.sum(nxt * cur, axis=1))
    axis = cross / np.where(sin > 0, sin, 1.0)[:, None]
    yaw = np.diff(heading)
    # Quaternions of the heading turn (about 'up', in the body) and of the tilt step.
    q_yaw = np.column_stack([np.cos(yaw / 2), cur * np.sin(yaw / 2)[:, None]])
    q_tilt = np.column_stack([np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]])
    w = q_yaw[:, 0] * q_tilt[:, 0] - np.sum(q_yaw[:, 1:] * q_tilt[:, 1:], axis=1)
    v = (q_yaw[:, :1] * q_tilt[:, 1:] + q_tilt[:, :1] * q_yaw[:, 1:]
         + np.cross(q_yaw[:, 1:], q_tilt[:, 1:]))
    steps = np.column_stack([w, v])
    half = np.linalg.norm(v, axis=1)
    rotvecs = v * (2.0 * np.arctan2(half, w) / np.where(half > 0, half, 1.0))[:, None]
    q = np.empty((len(ups), 4))
    q[0] = _quaternion_product(_quaternion(heading[0] * _Z),
                               _quaternion(_rotvec_between(ups[0], _Z)))
    for i, step in enumerate(steps.tolist()):
        # Plain floats: this is the one sequential loop of a tumble.
        pw, px, py, pz = q[i]
        sw, sx, sy, sz = step
        q[i + 1] = (pw * sw - px * sx - py * sy - pz * sz, pw * sx + sw * px + py * sz - pz * sy,
                    pw * sy + sw * py + pz * sx - px * sz, pw * sz + sw * pz + px * sy - py * sx)
    q = _unit(q)
    w, x, y, z = q.T
    rotations = np.stack([
        np.column_stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        np.column_stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        np.column_stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ], axis=1)
    return rotations, rotvecs


def _simulate_tumble(config: SimConfig, model: AccelModel,
                     rng: np.random.Generator) -> Simulation:
    """The initial rest, then one continuous tumble; see :func:`simulate`."""
    n = int(round(config.duration_s * config.rate_hz))
    t_s = np.arange(n) / config.rate_hz
    lam = _tumble_progress(np.maximum(t_s - config.rest_s, 0.0), config.tumble_s)
    ups, heading = _tumble_path(config, lam, rng)
    heading += rng.uniform(-math.pi, math.pi)
    rotations, rotvecs = _tumble_orientations(ups, heading)
    # Row vectors: v @ R is Rᵀ v, the world vector seen from the platform.
    accel_world = np.tile([0.0, 0.0, config.gravity_m_s2], (n, 1))
    if config.hand_tremor_m_s2:
        accel_world += config.hand_tremor_m_s2 * rng.standard_normal((n, 3))
    specific_force = np.einsum("ni,nij->nj", accel_world, rotations)
    accel_noise_raw = config.accel_noise * raw_per_m_s2(config.accel_units,
                                                        config.accel_counts_per_g)
    accel_raw = _accel_reading(config, model, specific_force, accel_noise_raw, rng)
    gyro_raw = None
    if config.gyro:
        # The rate at a sample: the mean of the steps on either side, O(dt²) for this motion.
        steps = np.vstack([np.zeros(3), rotvecs, np.zeros(3)]) * config.rate_hz
        omega = 0.5 * (steps[:-1] + steps[1:]) + _earth_rate_world(config) @ rotations
        gyro_raw = _gyro_reading(config, omega, config.gyro_noise_rad_s, rng)
    if config.bursty:
        t_s = _bursty_stamps(n, config, rng)
    mag_raw = bursts = extra = None
    if config.mag is not None:
        field = config.mag.field_world_uT @ rotations
        mag_raw, bursts, extra = _mag_reading(config.mag, field,
                                              int(round(config.rest_s * config.rate_hz)), rng)
    none = np.zeros(1, dtype=bool)
    return _readonly(Simulation(
        t_s=t_s, accel_raw=accel_raw if config.accel else None, gyro_raw=gyro_raw,
        holds=np.array([[0.0, config.rest_s]]), directions=ups[:1].copy(), creeping=none,
        disturbed=none.copy(), bump_start_s=np.full(1, np.nan), noisy=none.copy(),
        outliers=none.copy(), motion_rotvecs=np.empty((0, 3)), config=config,
        mag_raw=mag_raw, mag_bursts=bursts, mag_burst_uT=extra))


def _simulate_points(config: SimConfig, model: AccelModel,
                     rng: np.random.Generator) -> Simulation:
    """One static sample per orientation, untimed; see :func:`simulate`."""
    n = config.n_points
    ups = _point_directions(config.point_spread, n, rng)
    outliers = np.zeros(n, dtype=bool)
    outliers[rng.choice(n, size=config.point_outliers, replace=False)] = True
    # Tremor and knocks are isotropic, so they can be drawn in the platform frame directly.
    specific_force = config.gravity_m_s2 * ups
    if config.hand_tremor_m_s2:
        specific_force += config.hand_tremor_m_s2 * rng.standard_normal((n, 3))
    specific_force[outliers] += config.bump_m_s2 * _unit(
        rng.standard_normal((config.point_outliers, 3)))
    accel_noise_raw = config.accel_noise * raw_per_m_s2(config.accel_units,
                                                        config.accel_counts_per_g)
    accel_raw = _accel_reading(config, model, specific_force, accel_noise_raw, rng)
    gyro_raw = heading = None
    # A row's orientation: heading about world up, then the tilt taking up onto its 'up'.
    tilts = [_rotation_matrix(_rotvec_between(_Z, up)) for up in ups]
    if config.gyro:
        # At rest the gyro reads the Earth rate, which depends on the heading too: a random one.
        earth_world = _earth_rate_world(config)
        heading = rng.uniform(-math.pi, math.pi, size=n)
        earth_level = _rotate(_Z, -heading, np.tile(earth_world, (n, 1)))
        omega = np.array([tilt @ e for tilt, e in zip(tilts, earth_level, strict=True)])
        gyro_raw = _gyro_reading(config, omega, config.gyro_noise_rad_s, rng)
    mag_raw = bursts = extra = None
    if config.mag is not None:
        if heading is None:
            heading = rng.uniform(-math.pi, math.pi, size=n)
        field_level = _rotate(_Z, -heading, np.tile(config.mag.field_world_uT, (n, 1)))
        field = np.array([tilt @ f for tilt, f in zip(tilts, field_level, strict=True)])
        mag_raw, bursts, extra = _mag_reading(config.mag, field, 0, rng)
    none = np.zeros(n, dtype=bool)
    return _readonly(Simulation(
        t_s=None, accel_raw=accel_raw if config.accel else None, gyro_raw=gyro_raw,
        holds=None, directions=ups, creeping=none, disturbed=none.copy(),
        bump_start_s=np.full(n, np.nan), noisy=none.copy(), outliers=outliers,
        motion_rotvecs=None, config=config, mag_raw=mag_raw, mag_bursts=bursts,
        mag_burst_uT=extra))


def simulate(config: SimConfig, rng: np.random.Generator) -> Simulation:
    """Simulate one recording.

    The timeline is: hold 0 (``rest_s + hold_s``), move, hold 1 (``hold_s``), move, ...,
    hold P−1. Moves slerp, with a minimum-jerk profile, from the current orientation to one
    whose 'up' is the next pose, about a body axis that is fixed during the move; the gyro's
    true rate is that axis times the profile's angular speed, so integrating it reproduces the
    orientation change up to the integration error.

    A point set (``config.point_set``) is instead ``n_points`` independent static samples, one
    per orientation, with a random heading each (which only the Earth rate on the gyro sees).

    The options that change only the layout of the data (units, offsets, bursty stamps) draw
    nothing from ``rng`` beyond what they add, so the same seed gives the same underlying
    recording: bursty stamps are drawn last.

    Memory: the outputs take 48 bytes per sample with a gyro (24 without) plus 8 for ``t_s``;
    work arrays are per segment. One hour at 1 kHz is about 200 MB.

    Parameters
    ----------
    config : SimConfig
        What to simulate.
    rng : numpy.random.Generator
        Source of all randomness; the same seed gives the same recording.

    Returns
    -------
    Simulation
        Readings and truth.
    """
    model = config.accel_model
    assert model is not None  # resolved by SimConfig.__post_init__
    if config.point_set:
        return _simulate_points(config, model, rng)
    if config.motion == "tumble":
        return _simulate_tumble(config, model, rng)
    ups = pose_directions(config.poses, config.n_poses, rng, cap_deg=config.cap_deg,
                          tilt_deg=config.tilt_deg)
    p = len(ups)

    durations = np.full(2 * p - 1, config.move_s)
    durations[0::2] = config.hold_s
    durations[0] += config.rest_s
    # One cumulative sum, so that each segment ends exactly where the next begins.
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    n = int(round(edges[-1] * config.rate_hz))
    t_s = np.arange(n) / config.rate_hz
    first_sample = np.searchsorted(t_s, edges)

    creeping = np.zeros(p, dtype=bool)
    creeping[1 + rng.choice(p - 1, size=config.creep_poses, replace=False)] = True
    disturbed = np.zeros(p, dtype=bool)
    disturbed[1 + rng.choice(p - 1, size=config.disturbed_poses, replace=False)] = True
    noisy = np.zeros(p, dtype=bool)
    if config.noisy_poses:
        noisy[1 + rng.choice(p - 1, size=config.noisy_poses, replace=False)] = True
    # A restless hand: white acceleration that brings the noise to noisy_factor times the rest.
    restless_m_s2 = math.sqrt((config.noisy_factor**2 - 1.0)
                              * (config.accel_noise**2 + config.hand_tremor_m_s2**2))

    gravity_world = np.array([0.0, 0.0, config.gravity_m_s2])
    earth_world = _earth_rate_world(config)
    accel_noise_raw = config.accel_noise * raw_per_m_s2(config.accel_units,
                                                        config.accel_counts_per_g)

    accel_raw = np.empty((n, 3))
    gyro_raw = np.empty((n, 3)) if config.gyro else None
    field_world = None if config.mag is None else config.mag.field_world_uT
    field_body = np.empty((n, 3)) if config.mag is not None else None

    def fill(segment: int, r_start: np.ndarray, axis: np.ndarray, angle: np.ndarray,
             rate: np.ndarray, accel_world: np.ndarray, gyro_noise_rad_s: float) -> None:
        # Orientation R(t) = r_start · Exp(angle(t)·axis), axis in the body frame at the start.
        rows = slice(first_sample[segment], first_sample[segment + 1])
        m = len(angle)
        # Row vectors: v @ r_start is r_startᵀ v.
        specific_force = _rotate(axis, -angle, (gravity_world + accel_world) @ r_start)
        accel_raw[rows] = _accel_reading(config, model, specific_force, accel_noise_raw, rng)
        if gyro_raw is not None:
            omega = rate[:, None] * axis + _rotate(axis, -angle, np.tile(earth_world @ r_start,
                                                                         (m, 1)))
            gyro_raw[rows] = _gyro_reading(config, omega, gyro_noise_rad_s, rng)
        if field_body is not None:
            field_body[rows] = _rotate(axis, -angle, np.tile(field_world @ r_start, (m, 1)))

    def segment_time(segment: int) -> np.ndarray:
        return t_s[first_sample[segment]:first_sample[segment + 1]] - edges[segment]

    yaw_limit = math.radians(config.move_yaw_deg)
    # Platform → world at the start, 'up' on the first pose, random heading.
    r = _rotation_matrix(rng.uniform(-math.pi, math.pi) * _Z) @ _rotation_matrix(
        _rotvec_between(ups[0], _Z))
    directions = np.empty((p, 3))
    motion_rotvecs = np.empty((p - 1, 3))
    bump_start_s = np.full(p, np.nan)
    for k in range(p):
        hold = 2 * k
        tau = segment_time(hold)
        directions[k] = _Z @ r
        axis, rate = _Z, 0.0
        if creeping[k]:
            azimuth = rng.uniform(0.0, 2.0 * math.pi)
            axis = np.array([math.cos(azimuth), math.sin(azimuth), 0.0]) @ r
            rate = math.radians(config.creep_rate_deg_s)
        accel_world = np.zeros((len(tau), 3))
        if config.hand_tremor_m_s2:
            accel_world += config.hand_tremor_m_s2 * rng.standard_normal((len(tau), 3))
        gyro_noise_rad_s = config.gyro_noise_rad_s
        if noisy[k]:
            accel_world += restless_m_s2 * rng.standard_normal((len(tau), 3))
            gyro_noise_rad_s *= config.noisy_factor
        if disturbed[k]:
            duration = durations[hold]
            start = rng.uniform(duration / 4, 3 * duration / 4 - config.bump_s)
            bump_start_s[k] = edges[hold] + start
            phase = (tau - start) / config.bump_s
            pulse = np.where((phase >= 0) & (phase < 1), np.sin(2 * math.pi * phase), 0.0)
            accel_world += config.bump_m_s2 * np.outer(pulse, _unit(rng.standard_normal(3)))
        fill(hold, r, axis, rate * tau, np.full(len(tau), rate), accel_world, gyro_noise_rad_s)
        r = r @ _rotation_matrix(axis * (rate * durations[hold]))
        if k == p - 1:
            break

        move = hold + 1
        tau = segment_time(move) / config.move_s
        up = _Z @ r
        # Body frame: smallest rotation taking the next 'up' onto the current one, then a yaw
        # about the current 'up'; the new 'up' is then Δᵀ·up = ups[k + 1].
        yaw = rng.uniform(-yaw_limit, yaw_limit)
        delta = _rotvec(_quaternion_product(_quaternion(yaw * up),
                                            _quaternion(_rotvec_between(ups[k + 1], up))))
        angle = float(np.linalg.norm(delta))
        axis = delta / angle if angle > 0 else _Z
        s, ds = _minimum_jerk(tau)
        push = config.translation_m_s2 * np.sin(2 * math.pi * tau)
        fill(move, r, axis, angle * s, angle * ds / config.move_s,
             np.outer(push, _unit(rng.standard_normal(3))), config.gyro_noise_rad_s)
        r = r @ _rotation_matrix(delta)
        motion_rotvecs[k] = delta

    if config.bursty:
        t_s = _bursty_stamps(n, config, rng)
    mag_raw = bursts = extra = None
    if config.mag is not None and field_body is not None:
        # Drawn last, so that adding a magnetometer leaves the other triads as they were.
        mag_raw, bursts, extra = _mag_reading(config.mag, field_body,
                                              int(round(config.rest_s * config.rate_hz)), rng)
    holds = np.column_stack([edges[0::2], edges[1::2]])
    return _readonly(Simulation(
        t_s=t_s, accel_raw=accel_raw if config.accel else None, gyro_raw=gyro_raw, holds=holds,
        directions=directions, creeping=creeping, disturbed=disturbed, bump_start_s=bump_start_s,
        noisy=noisy, outliers=np.zeros(p, dtype=bool), motion_rotvecs=motion_rotvecs,
        config=config, mag_raw=mag_raw, mag_bursts=bursts, mag_burst_uT=extra))


#: Rows formatted at once when a simulation is written: text of ~8 MB, whatever the length.
WRITE_ROWS = 100_000


def csv_columns(simulation: Simulation) -> list[str]:
    """The CSV header of a simulation: t (unless a point set), then each triad's x, y, z."""
    names = [] if simulation.t_s is None else ["t"]
    for prefix, raw in (("a", simulation.accel_raw), ("g", simulation.gyro_raw),
                        ("m", simulation.mag_raw)):
        if raw is not None:
            names += [prefix + axis for axis in "xyz"]
    return names


def write_csv(simulation: Simulation, stream: IO[str]) -> int:
    """Write the simulation as CSV text (header :func:`csv_columns`), WRITE_ROWS rows at a
    time, so the text never exists whole (9.8 M rows once took 6 GB); returns the row count."""
    parts = [raw for raw in (None if simulation.t_s is None else simulation.t_s[:, None],
                             simulation.accel_raw, simulation.gyro_raw, simulation.mag_raw)
             if raw is not None]
    rows = len(parts[0])
    names = csv_columns(simulation)
    stream.write(",".join(names) + "\n")
    # 9 significant digits, as apply.format_rows writes (a layer above this module).
    line = ",".join(["%.9g"] * len(names)) + "\n"
    for first in range(0, rows, WRITE_ROWS):
        block = np.hstack([part[first:first + WRITE_ROWS] for part in parts])
        stream.write("".join(line % tuple(row) for row in block.tolist()))
    return rows
