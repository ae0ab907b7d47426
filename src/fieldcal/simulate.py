"""Continuous IMU recordings with known truth, for tests and benchmarks.

A recording is a sequence of static holds, one per pose, joined by smooth rotations. The
orientation is a rotation ``R(t)`` from the platform frame to a local-level world frame (x east,
y north, z up). The accelerometer measures the specific force in the platform frame,

.. math::

    f(t) = R(t)^\\mathsf{T} \\left( [0, 0, g]^\\mathsf{T} + a(t) \\right), \\qquad
    \\mathrm{raw} = \\mathrm{clip}(\\mathrm{round}_q(D f + b + n)),

with ``a`` the translational acceleration (hand motion during moves, tremor and knocks during
holds). The gyroscope measures the body angular rate from ``R(t)`` plus the Earth rate,
``raw_g = diag(s_g)·(ω + R(t)ᵀ Ω_ie) + b_g + n_g``, in rad/s.

The simulator can reproduce the pitfalls of METHODS §3, §6 and §7: degenerate pose sets
(faces, corners, caps), slow creep that looks static to a variance detector, knocks inside a
hold, quantised and saturated readings.

Everything is pure numpy; nothing is read, written or printed.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import PARAMETER_NAMES, AccelModel

__all__ = [
    "ACCEL_UNITS",
    "COUNTS_PER_G",
    "EARTH_RATE_RAD_S",
    "POSE_SETS",
    "STANDARD_GRAVITY_M_S2",
    "SimConfig",
    "Simulation",
    "default_accel_model",
    "pose_directions",
    "raw_per_m_s2",
    "simulate",
]

#: Names accepted by :func:`pose_directions`.
POSE_SETS = ("faces-corners", "faces", "corners", "random", "cap", "edges")
#: Raw units accepted by :class:`SimConfig` for the accelerometer.
ACCEL_UNITS = ("m/s^2", "g", "counts")
#: Sidereal rotation rate of the Earth, rad/s.
EARTH_RATE_RAD_S = 7.292115e-5
#: Standard gravity, m/s^2; also the definition of 1 g for the "g" and "counts" units.
#: Sensitivity of the "counts" unit: a ±16 g, 16-bit accelerometer (2048 LSB per g).
COUNTS_PER_G = 2048.0

_Z = np.array([0.0, 0.0, 1.0])


# -- units and the default truth -------------------------------------------------------------
def raw_per_m_s2(units: str) -> float:
    """Nominal sensitivity of a raw unit, raw units per m/s^2.

    Parameters
    ----------
    units : {"m/s^2", "g", "counts"}
        ``"g"`` is standard gravity (1/9.80665 per m/s^2); ``"counts"`` is 2048 counts per g
        (2048/9.80665 per m/s^2), the LSB of a ±16 g, 16-bit part.

    Returns
    -------
    float
        Raw units per m/s^2.
    """
    if units == "m/s^2":
        return 1.0
    if units == "g":
        return 1.0 / STANDARD_GRAVITY_M_S2
    if units == "counts":
        return COUNTS_PER_G / STANDARD_GRAVITY_M_S2
    raise ValueError(f"Expected `units` to be one of {ACCEL_UNITS}, got {units!r}.")


def default_accel_model(units: str = "m/s^2") -> AccelModel:
    """A typical MEMS accelerometer error, expressed in ``units``.

    Bias (0.25, −0.15, 0.35) m/s^2, scale (1.01, 0.985, 1.02) times the nominal sensitivity and
    non-orthogonality angles (0.5°, −0.3°, 0.8°).

    Parameters
    ----------
    units : {"m/s^2", "g", "counts"}
        Raw unit; see :func:`raw_per_m_s2`.

    Returns
    -------
    AccelModel
        Bias in raw units, scale in raw units per m/s^2, angles in radians.
    """
    k = raw_per_m_s2(units)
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


# -- configuration and result --------------------------------------------------------------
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
        is replaced at construction by ``default_accel_model(accel_units)``, so the attribute is
        always an AccelModel; pass ``accel_model=None`` again to ``dataclasses.replace`` when
        changing ``accel_units``.
    accel_units : {"m/s^2", "g", "counts"}
        Raw unit of the accelerometer (see :func:`raw_per_m_s2`). It labels the raw data and
        converts ``accel_noise``; D must already include it.
    accel_noise : float
        White noise standard deviation per sample and axis, m/s^2; added in raw units as
        ``accel_noise · raw_per_m_s2(accel_units)``.
    accel_quantum : float
        LSB, raw units; readings are rounded to multiples of it. 0 disables quantisation.
    accel_range : float
        Saturation limit per axis, raw units; readings are clipped to ±accel_range.
    gyro : bool
        Also simulate a gyroscope (rad/s).
    gyro_bias_rad_s : tuple of float
        Gyro bias, rad/s.
    gyro_scale : tuple of float
        Gyro diagonal scale, dimensionless.
    gyro_noise_rad_s : float
        Gyro white noise standard deviation per sample and axis, rad/s.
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
        slowly about a horizontal world axis: the METHODS §7 pitfall 1.
    creep_rate_deg_s : float
        Rate of that rotation, deg/s.
    disturbed_poses : int
        Number of holds (chosen at random, never the first) that get a knock.
    bump_m_s2 : float
        Peak translational acceleration of a knock, m/s^2.
    bump_s : float
        Duration of a knock, s: one sine period along a random direction, placed at random in
        the middle half of the hold.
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
    gyro: bool = True
    gyro_bias_rad_s: tuple[float, float, float] = (0.003, -0.002, 0.004)
    gyro_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gyro_noise_rad_s: float = 0.0005
    earth_rate: bool = True
    latitude_deg: float = 45.0
    hand_tremor_m_s2: float = 0.0
    translation_m_s2: float = 0.5
    creep_poses: int = 0
    creep_rate_deg_s: float = 1.5
    disturbed_poses: int = 0
    bump_m_s2: float = 5.0
    bump_s: float = 0.2

    def __post_init__(self) -> None:
        raw_per_m_s2(self.accel_units)  # validates the unit
        if self.accel_model is None:
            object.__setattr__(self, "accel_model", default_accel_model(self.accel_units))
        elif not isinstance(self.accel_model, AccelModel):
            raise ValueError(f"Expected `accel_model` to be an AccelModel, got "
                             f"{type(self.accel_model).__name__}.")
        for name in ("gyro_bias_rad_s", "gyro_scale"):
            value = tuple(float(x) for x in getattr(self, name))
            if len(value) != 3:
                raise ValueError(f"Expected `{name}` to have 3 values, got {len(value)}.")
            object.__setattr__(self, name, value)
        for name in ("hold_s", "move_s", "rate_hz", "gravity_m_s2", "accel_range", "bump_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Expected `{name}` > 0, got {getattr(self, name)}.")
        for name in ("rest_s", "accel_noise", "accel_quantum", "gyro_noise_rad_s",
                     "hand_tremor_m_s2", "translation_m_s2", "creep_poses", "disturbed_poses"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"Expected `{name}` >= 0, got {getattr(self, name)}.")
        if min(self.gyro_scale) <= 0:
            raise ValueError(f"Expected positive `gyro_scale`, got {self.gyro_scale}.")
        if self.poses not in POSE_SETS:
            raise ValueError(f"Expected `poses` to be one of {POSE_SETS}, got {self.poses!r}.")
        if self.poses in _FIXED_SETS:
            if self.n_poses is not None and self.n_poses != _fixed_set_size(self.poses):
                raise ValueError(f"Expected `n_poses` to be None or "
                                 f"{_fixed_set_size(self.poses)} for {self.poses!r}, "
                                 f"got {self.n_poses}.")
        elif self.n_poses is None or self.n_poses < 1:
            raise ValueError(f"Expected a positive `n_poses` for {self.poses!r}, "
                             f"got {self.n_poses}.")
        for name in ("creep_poses", "disturbed_poses"):
            if getattr(self, name) > self.pose_count - 1:
                raise ValueError(f"Expected `{name}` <= {self.pose_count - 1} (every hold but "
                                 f"the first), got {getattr(self, name)}.")
        if self.disturbed_poses and not self.bump_s < self.hold_s / 2:
            raise ValueError(f"Expected `bump_s` < hold_s / 2 = {self.hold_s / 2} for a knock "
                             f"inside the hold, got {self.bump_s}.")

    @property
    def pose_count(self) -> int:
        """Number of poses (holds) P."""
        if self.poses in _FIXED_SETS:
            return _fixed_set_size(self.poses)
        return int(self.n_poses)  # type: ignore[arg-type]  # validated in __post_init__

    @property
    def duration_s(self) -> float:
        """Length of the recording, s."""
        return self.rest_s + self.pose_count * self.hold_s + (self.pose_count - 1) * self.move_s


@dataclass(frozen=True, kw_only=True, eq=False)
class Simulation:
    """A simulated recording and its truth. Arrays are read-only.

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,)
        Sample times, s, from 0 at ``config.rate_hz``.
    accel_raw : numpy.ndarray, shape (N, 3)
        Accelerometer readings, raw units (``config.accel_units``), sensor frame.
    gyro_raw : numpy.ndarray, shape (N, 3), or None
        Gyroscope readings, rad/s, sensor frame; None when ``config.gyro`` is False.
    holds : numpy.ndarray, shape (P, 2)
        ``[start_s, end_s)`` of every true static hold, creeping and disturbed ones included.
    directions : numpy.ndarray, shape (P, 3)
        Unit 'up' (true specific-force direction at rest), platform frame, at each hold's start.
    creeping : numpy.ndarray, shape (P,), bool
        Holds during which the device creeps.
    disturbed : numpy.ndarray, shape (P,), bool
        Holds that contain a knock.
    bump_start_s : numpy.ndarray, shape (P,)
        Start of each knock, s; NaN for undisturbed holds.
    config : SimConfig
        What was simulated.
    """

    t_s: np.ndarray
    accel_raw: np.ndarray
    gyro_raw: np.ndarray | None
    holds: np.ndarray
    directions: np.ndarray
    creeping: np.ndarray
    disturbed: np.ndarray
    bump_start_s: np.ndarray
    config: SimConfig

    def truth(self) -> dict:
        """The known truth as plain JSON values (dicts, lists, str, float, int, bool, None).

        Returns
        -------
        dict
            ``accel``: units, reference norm (gravity, m/s^2), SPEC correction
            ``calibrated = matrix · (raw − offset)``, model parameters, noise standard deviation
            in raw units, quantum and range (None when unlimited). ``gyro``: the same for the
            gyroscope, or None. ``holds_s``, ``directions``, ``creeping``, ``disturbed``,
            ``bump_start_s`` (None for undisturbed holds), and ``config``: every SimConfig
            field (the accel model as its named parameters, infinities as None).
        """
        cfg = self.config
        model = cfg.accel_model
        assert model is not None  # resolved by SimConfig.__post_init__
        accel = {
            "units": {"raw": cfg.accel_units, "calibrated": "m/s^2"},
            "reference_norm": float(cfg.gravity_m_s2),
            "correction": {"matrix": model.correction.tolist(), "offset": model.bias.tolist()},
            "model": {"bias": model.bias.tolist(), "scale": model.scale.tolist(),
                      "nonorthogonality": {"alpha": model.alpha, "beta": model.beta,
                                           "gamma": model.gamma}},
            "noise_std": cfg.accel_noise * raw_per_m_s2(cfg.accel_units),
            "quantum": float(cfg.accel_quantum),
            "range": _json_value(cfg.accel_range),
        }
        gyro = None
        if cfg.gyro:
            scale = np.array(cfg.gyro_scale)
            gyro = {
                "units": {"raw": "rad/s", "calibrated": "rad/s"},
                "correction": {"matrix": np.diag(1.0 / scale).tolist(),
                               "offset": list(cfg.gyro_bias_rad_s)},
                "model": {"bias": list(cfg.gyro_bias_rad_s), "scale": list(cfg.gyro_scale)},
                "noise_std": float(cfg.gyro_noise_rad_s),
                "earth_rate_rad_s": EARTH_RATE_RAD_S if cfg.earth_rate else 0.0,
            }
        return {
            "accel": accel,
            "gyro": gyro,
            "holds_s": self.holds.tolist(),
            "directions": self.directions.tolist(),
            "creeping": self.creeping.tolist(),
            "disturbed": self.disturbed.tolist(),
            "bump_start_s": [None if math.isnan(x) else float(x) for x in self.bump_start_s],
            "config": {f.name: _json_value(getattr(cfg, f.name))
                       for f in dataclasses.fields(cfg)},
        }


def _json_value(value: object) -> object:
    if isinstance(value, AccelModel):
        return dict(zip(PARAMETER_NAMES, value.as_vector().tolist(), strict=True))
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- the simulation ------------------------------------------------------------------------
def simulate(config: SimConfig, rng: np.random.Generator) -> Simulation:
    """Simulate one recording.

    The timeline is: hold 0 (``rest_s + hold_s``), move, hold 1 (``hold_s``), move, ...,
    hold P−1. Moves slerp, with a minimum-jerk profile, from the current orientation to one
    whose 'up' is the next pose, about a body axis that is fixed during the move; the gyro's
    true rate is that axis times the profile's angular speed, so integrating it reproduces the
    orientation change up to the integration error.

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

    gravity_world = np.array([0.0, 0.0, config.gravity_m_s2])
    earth_world = np.zeros(3)
    if config.earth_rate:
        latitude = math.radians(config.latitude_deg)
        earth_world = EARTH_RATE_RAD_S * np.array([0.0, math.cos(latitude), math.sin(latitude)])
    accel_noise_raw = config.accel_noise * raw_per_m_s2(config.accel_units)
    gyro_bias = np.array(config.gyro_bias_rad_s)
    gyro_scale = np.array(config.gyro_scale)

    accel_raw = np.empty((n, 3))
    gyro_raw = np.empty((n, 3)) if config.gyro else None

    def fill(segment: int, r_start: np.ndarray, axis: np.ndarray, angle: np.ndarray,
             rate: np.ndarray, accel_world: np.ndarray) -> None:
        # Orientation R(t) = r_start · Exp(angle(t)·axis), axis in the body frame at the start.
        rows = slice(first_sample[segment], first_sample[segment + 1])
        m = len(angle)
        # Row vectors: v @ r_start is r_startᵀ v.
        specific_force = _rotate(axis, -angle, (gravity_world + accel_world) @ r_start)
        raw = model.to_raw(specific_force)
        if accel_noise_raw:
            raw += accel_noise_raw * rng.standard_normal((m, 3))
        if config.accel_quantum:
            raw = config.accel_quantum * np.round(raw / config.accel_quantum)
        accel_raw[rows] = np.clip(raw, -config.accel_range, config.accel_range)
        if gyro_raw is not None:
            omega = rate[:, None] * axis + _rotate(axis, -angle, np.tile(earth_world @ r_start,
                                                                         (m, 1)))
            gyro = omega * gyro_scale + gyro_bias
            if config.gyro_noise_rad_s:
                gyro += config.gyro_noise_rad_s * rng.standard_normal((m, 3))
            gyro_raw[rows] = gyro

    def segment_time(segment: int) -> np.ndarray:
        return t_s[first_sample[segment]:first_sample[segment + 1]] - edges[segment]

    yaw_limit = math.radians(config.move_yaw_deg)
    # Platform → world at the start, 'up' on the first pose, random heading.
    r = _rotation_matrix(rng.uniform(-math.pi, math.pi) * _Z) @ _rotation_matrix(
        _rotvec_between(ups[0], _Z))
    directions = np.empty((p, 3))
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
        if disturbed[k]:
            duration = durations[hold]
            start = rng.uniform(duration / 4, 3 * duration / 4 - config.bump_s)
            bump_start_s[k] = edges[hold] + start
            phase = (tau - start) / config.bump_s
            pulse = np.where((phase >= 0) & (phase < 1), np.sin(2 * math.pi * phase), 0.0)
            accel_world += config.bump_m_s2 * np.outer(pulse, _unit(rng.standard_normal(3)))
        fill(hold, r, axis, rate * tau, np.full(len(tau), rate), accel_world)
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
             np.outer(push, _unit(rng.standard_normal(3))))
        r = r @ _rotation_matrix(delta)

    holds = np.column_stack([edges[0::2], edges[1::2]])
    arrays = [t_s, accel_raw, holds, directions, creeping, disturbed, bump_start_s]
    if gyro_raw is not None:
        arrays.append(gyro_raw)
    for array in arrays:
        array.setflags(write=False)
    return Simulation(t_s=t_s, accel_raw=accel_raw, gyro_raw=gyro_raw, holds=holds,
                      directions=directions, creeping=creeping, disturbed=disturbed,
                      bump_start_s=bump_start_s, config=config)
