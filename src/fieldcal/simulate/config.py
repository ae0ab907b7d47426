"""What to simulate: :class:`SimConfig` and :class:`MagConfig`, and the raw units."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import AccelModel
from fieldcal.simulate.options import option
from fieldcal.simulate.poses import (
    FIXED_SETS,
    POINT_SPREADS,
    POSE_SETS,
    fixed_set_size,
    rotation_matrix,
)
from fieldcal.units import ACCEL_M_S2_PER_UNIT, ACCEL_UNITS, GYRO_RAD_S_PER_UNIT, GYRO_UNITS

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
    """Return a typical MEMS accelerometer error, expressed in ``units``.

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

    field_uT: float = option(50.0, "--mag-field", "Earth field norm, uT [default: 50].", low=0,
                             high=1e4, low_open=True, metavar="UT", stated=True)
    dip_deg: float = option(60.0, "--mag-dip", "Inclination, degrees, positive down [default: 60].",
                            low=-90, high=90, metavar="DEG", stated=True)
    declination_deg: float = option(0.0, "--mag-declination",
                                    "Declination, degrees east [default: 0].", low=-180,
                                    high=180, metavar="DEG", stated=True)
    hard_iron_uT: tuple[float, float, float] = option(
        (12.0, -30.0, 45.0), "--mag-hard-iron", "Hard iron, uT [default: 12,-30,45].", count=3,
        metavar="HX,HY,HZ", high=1e5, stated=True)
    soft_iron: tuple[float, float, float] = option(
        (1.12, 0.93, 1.0), "--mag-soft-iron",
        "Principal scales of the symmetric soft iron [default: 1.12,0.93,1].", count=3,
        metavar="S1,S2,S3", high=100.0, stated=True)
    soft_iron_axes_deg: tuple[float, float, float] = option(
        (20.0, -35.0, 50.0), "--mag-soft-iron-axes",
        "Rotation vector of the soft iron's axes, degrees [default: 20,-35,50].", count=3,
        metavar="RX,RY,RZ", high=360.0, stated=True)
    alignment_deg: tuple[float, float, float] = option(
        (1.0, -0.8, 2.0), "--mag-alignment",
        "Rotation vector, degrees, from the accel platform frame to the mag's "
        "[default: 1,-0.8,2].", count=3, metavar="RX,RY,RZ", high=360.0, stated=True)
    noise_uT: float = option(0.3, "--mag-noise", "Mag white noise per sample, uT [default: 0.3].",
                             low=0, high=1e4, metavar="UT", stated=True)
    units: str = option("uT", "--mag-units",
                        "Unit of the mag columns (counts are integers) [default: uT].",
                        choices=MAG_UNITS, stated=True)
    counts_per_uT: float = option(
        MAG_COUNTS_PER_UT, "--mag-counts-per-ut",
        "Mag sensitivity of --mag-units counts, counts per uT [default: 6.667].", low=0,
        high=1e9, low_open=True, stated=True)
    offset: float = option(0.0, "--mag-offset",
                           "Zero offset added to the mag readings, raw units [default: 0].",
                           low=-1e9, high=1e9, stated=True)
    quantum: float = option(0.0, "--mag-quantum",
                            "Mag LSB in raw units [default: 0, or 1 for counts].", low=0,
                            high=1e6, stated=True)
    bursts: int = option(0, "--mag-bursts", "Outlier bursts: runs of samples with an extra "
                         "field (a motor) [default: 0].", integer=True, low=0, high=10**6,
                         stated=True)
    burst_samples: int = option(100, "--mag-burst-samples",
                                "Samples (rows) per burst [default: 100].", integer=True, low=1,
                                high=10**7, stated=True)
    burst_uT: float = option(40.0, "--mag-burst-field",
                             "Norm of a burst's extra field, uT [default: 40].", low=0,
                             high=1e5, metavar="UT", stated=True)

    def __post_init__(self) -> None:
        """Validate the fields (ValueError names the one at fault in backticks)."""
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
        q = rotation_matrix(np.radians(self.soft_iron_axes_deg))
        return np.asarray((q * np.array(self.soft_iron)) @ q.T)

    @property
    def alignment_matrix(self) -> np.ndarray:
        """``R_ma`` (3, 3): platform-frame vectors to the magnetometer's frame."""
        return rotation_matrix(np.radians(self.alignment_deg))

    @property
    def matrix(self) -> np.ndarray:
        """The whole ``k·D_m·R_ma`` (3, 3), raw units per µT, platform frame in."""
        return np.asarray(self.raw_per_uT * self.soft_iron_matrix @ self.alignment_matrix)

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
    gyro_g_sensitivity : tuple of float
        The gyro's g-sensitivity ``G``, rad/s per m/s², 9 values row by row: the gyro senses
        ``ω + G·f``, ``f`` the true specific force, platform frame (fieldcal's model
        ``ω = M (raw − b) − G f``). All zero (the default): none.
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
    temperature_c : tuple of float or None
        The sensor's temperature at the start and at the end of the recording, °C, ramped
        linearly in time between them and written as a ``temp`` column; None (the default):
        no temperature, and no temperature dependence. Static poses only.
    temperature_reference_c : float or None
        ``T_ref``, the temperature about which the thermal terms are given, °C; None (the
        default): the middle of ``temperature_c``. Give the same to every log of one unit.
    accel_temp_bias : tuple of float
        The accelerometer's bias polynomial in ``τ = T − T_ref``: 9 values, the x, y, z
        coefficients of τ, then of τ², then of τ³, raw units per °C, °C², °C³, added to the
        reading (``raw = D(T)·a + b + Σ c_k τ^k``).
    accel_temp_scale : tuple of float
        The relative change of each row of ``D`` per °C: ``D(T) = diag(1 + s·τ)·D``.
    gyro_temp_bias_rad_s : tuple of float
        The gyro's bias polynomial in τ as ``accel_temp_bias``, rad/s per °C, °C², °C³.
    """

    poses: str = option("faces-corners", "--poses", choices=POSE_SETS, show_default=True)
    n_poses: int | None = option(None, "--n-poses", "Number of poses for random and cap.",
                                 integer=True, low=1, high=10**6, stated=True)
    cap_deg: float = option(60.0, "--cap",
                            "Half-angle in degrees of --poses cap and --tumble-coverage cap.",
                            low=0, high=180, low_open=True, show_default=True)
    tilt_deg: float = option(3.0, "--tilt", "Hand-placement tilt of the fixed pose sets and of "
                             "--tumble-coverage yaw, degrees.", low=0, high=90,
                             show_default=True)
    hold_s: float = option(10.0, "--hold", "Seconds held still in each pose.", low=0,
                           high=86400, low_open=True, show_default=True)
    rest_s: float = 5.0
    move_s: float = 2.0
    move_yaw_deg: float = 90.0
    # 1e6 Hz: the command line's highest rate (fieldcal.cli.MAX_RATE_HZ).
    rate_hz: float = option(100.0, "--rate", "True sample rate, Hz.", low=0, high=1e6,
                            low_open=True, show_default=True)
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    accel_model: AccelModel | None = None
    accel_units: str = option("m/s^2", "--units", choices=ACCEL_UNITS, show_default=True)
    accel_noise: float = option(0.01, "--noise", "Accel white noise per sample, m/s^2.", low=0,
                                high=100, show_default=True)
    accel_quantum: float = option(0.0, "--quantum",
                                  "Accel LSB in raw units (0: no quantisation).", low=0,
                                  high=1e6)
    accel_range: float = option(math.inf, "--range", "Accel saturation limit in raw units, "
                                "before --accel-offset.", low=0, high=math.inf, low_open=True)
    accel_counts_per_g: float = option(COUNTS_PER_G, "--counts-per-g",
                                       "Accel sensitivity of --units counts.", low=0, high=1e9,
                                       low_open=True, show_default=True)
    accel_offset: float = option(0.0, "--accel-offset", "Zero offset added to the accel "
                                 "readings, raw units (32768: offset binary).", low=-1e9,
                                 high=1e9)
    gyro: bool = option(True, "--no-gyro", "Leave out the gyro columns.", switch=False)
    gyro_bias_rad_s: tuple[float, float, float] = option(
        (0.003, -0.002, 0.004), "--gyro-bias", "True gyro bias, rad/s [default: "
        "0.003,-0.002,0.004].", count=3, metavar="BX,BY,BZ", high=100.0, stated=True)
    gyro_scale: tuple[float, float, float] = option(
        (1.0, 1.0, 1.0), "--gyro-scale", "True gyro scale factors, dimensionless [default: "
        "1,1,1].", count=3, metavar="SX,SY,SZ", high=1e3, stated=True)
    gyro_misalignment: tuple[float, float, float, float, float, float] = option(
        (0.0,) * 6, "--gyro-misalignment", "True gyro misalignment terms, radians: XY is how "
        "much of the platform y rate the x axis senses [default: 0,0,0,0,0,0].", count=6,
        metavar="XY,XZ,YX,YZ,ZX,ZY", high=1.0, stated=True)
    gyro_g_sensitivity: tuple[float, ...] = option(
        (0.0,) * 9, "--gyro-g-sensitivity", "True gyro g-sensitivity G, rad/s per m/s^2, row "
        "by row: the gyro senses omega + G f, f the specific force [default: all 0].",
        count=9, metavar="GXX,GXY,...,GZZ", high=1.0, stated=True)
    gyro_noise_rad_s: float = option(0.0005, "--gyro-noise", "Gyro white noise per sample, "
                                     "rad/s [default: 0.0005].", low=0, high=10,
                                     metavar="RAD_S", stated=True)
    gyro_units: str = option("rad/s", "--gyro-units", "Unit of the gyro columns (counts are "
                             "integers).", choices=GYRO_UNITS, show_default=True)
    gyro_counts_per_dps: float = option(COUNTS_PER_DPS, "--gyro-counts-per-dps",
                                        "Gyro sensitivity of --gyro-units counts, counts per "
                                        "deg/s.", low=0, high=1e9, low_open=True,
                                        show_default=True)
    gyro_offset: float = option(0.0, "--gyro-offset",
                                "Zero offset added to the gyro readings, raw units.", low=-1e9,
                                high=1e9)
    earth_rate: bool = True
    latitude_deg: float = 45.0
    hand_tremor_m_s2: float = 0.0
    translation_m_s2: float = 0.5
    creep_poses: int = option(0, "--creep", "Poses that slowly creep.", integer=True, low=0,
                              high=10**6)
    creep_rate_deg_s: float = 1.5
    disturbed_poses: int = option(0, "--bumps", "Poses that get a knock.", integer=True, low=0,
                                  high=10**6)
    bump_m_s2: float = 5.0
    bump_s: float = 0.2
    noisy_poses: int = option(0, "--noisy", "Poses with --noisy-factor times the noise of the "
                              "others.", integer=True, low=0, high=10**6)
    noisy_factor: float = option(2.5, "--noisy-factor",
                                 "Noise of a --noisy pose over that of the others.", low=1,
                                 high=100, show_default=True)
    point_set: bool = option(False, "--points", implied_by="n_points")
    n_points: int = option(200, "--points", "Write an untimed point set of this many rows "
                           "instead (no t column).", integer=True, low=1, high=10**8,
                           stated=True)
    point_spread: str = option("random", "--point-spread", "Point-set orientations: uniform on "
                               "the sphere, or one slow turn over it.", choices=POINT_SPREADS,
                               show_default=True)
    point_outliers: int = option(0, "--point-outliers", "Point-set rows disturbed by a knock.",
                                 integer=True, low=0, high=10**8)
    bursty: int = option(0, "--bursty", "Stamp samples in bursts of about this many (USB/BLE "
                         "loggers); 0: off.", integer=True, low=0, high=10**6)
    accel: bool = option(True, "--no-accel",
                         "Leave out the accel columns (the recording is the same).", switch=False)
    mag: MagConfig | None = option(None, "--mag", "Add magnetometer columns mx,my,mz (implied "
                                   "by any --mag-* option).", switch=True)
    motion: str = option("poses", "--tumble", "After the rest, one continuous slow tumble "
                         "instead of static poses.", switch="tumble")
    tumble_coverage: str = option("sphere", "--tumble-coverage", "What the tumble covers: the "
                                  "sphere, a --cap, or yaw within --tilt.",
                                  choices=TUMBLE_COVERAGES, show_default=True)
    tumble_s: float = option(60.0, "--tumble-duration", "Seconds of tumbling.", low=0,
                             high=86400, low_open=True, show_default=True)
    tumble_turns: float = option(8.0, "--tumble-turns",
                                 "Turns of the spiral swept by 'up' during the tumble.", low=0,
                                 high=1e4, low_open=True, show_default=True)
    temperature_c: tuple[float, float] | None = option(
        None, "--temperature", "Ramp the sensor's temperature from START to END °C over the "
        "recording, written as a temp column [default: none].", count=2, metavar="START,END",
        high=150.0, stated=True)
    temperature_reference_c: float | None = option(
        None, "--temperature-reference", "The temperature the thermal terms are about, degC "
        "[default: the middle of --temperature].", low=-100.0, high=150.0, stated=True)
    accel_temp_bias: tuple[float, ...] = option(
        (0.0,) * 9, "--accel-temp-bias", "Accel bias polynomial in T minus the middle of "
        "--temperature: x,y,z per degC, then per degC^2, per degC^3, raw units [default: all "
        "0].", count=9, metavar="X1,Y1,Z1,...,Z3", high=1e6, stated=True)
    accel_temp_scale: tuple[float, float, float] = option(
        (0.0,) * 3, "--accel-temp-scale", "Relative accel scale change per degC of each axis "
        "[default: 0,0,0].", count=3, metavar="SX,SY,SZ", high=0.1, stated=True)
    gyro_temp_bias_rad_s: tuple[float, ...] = option(
        (0.0,) * 9, "--gyro-temp-bias", "Gyro bias polynomial in T as --accel-temp-bias, "
        "rad/s per degC^k [default: all 0].", count=9, metavar="X1,Y1,Z1,...,Z3", high=1.0,
        stated=True)

    def __post_init__(self) -> None:
        """Validate the fields (ValueError names the one at fault in backticks)."""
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
        for name, size in (("gyro_bias_rad_s", 3), ("gyro_scale", 3), ("gyro_misalignment", 6),
                           ("gyro_g_sensitivity", 9), ("accel_temp_bias", 9),
                           ("accel_temp_scale", 3), ("gyro_temp_bias_rad_s", 9)):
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
        self._check_temperature()
        if self.point_set:
            self._check_point_set()
        else:
            self._check_timeline()
        if self.mag is not None:
            self._check_bursts(self.mag)

    def _check_temperature(self) -> None:
        thermal = any(self.accel_temp_bias + self.accel_temp_scale + self.gyro_temp_bias_rad_s)
        if self.temperature_c is None:
            if thermal:
                raise ValueError("Expected `temperature_c` for a temperature dependence, got "
                                 "none.")
            return
        value = tuple(float(x) for x in self.temperature_c)
        if len(value) != 2 or not all(math.isfinite(x) for x in value):
            raise ValueError(f"Expected `temperature_c` to have 2 finite values, got "
                             f"{self.temperature_c}.")
        object.__setattr__(self, "temperature_c", value)
        if self.point_set or self.motion != "poses":
            raise ValueError("Expected static poses (not `point_set`, not `motion` tumble) "
                             "with `temperature_c`.")

    def temperature_at(self, t_s: np.ndarray) -> np.ndarray:
        """Return the sensor's temperature (N,), °C, at the true times ``t_s`` (N,), s."""
        assert self.temperature_c is not None
        start, end = self.temperature_c
        return start + (end - start) * np.clip(np.asarray(t_s) / self.duration_s, 0.0, 1.0)

    @property
    def reference_temperature_c(self) -> float:
        """The τ = 0 of the thermal coefficients, °C (by default the middle of the ramp)."""
        assert self.temperature_c is not None
        if self.temperature_reference_c is not None:
            return float(self.temperature_reference_c)
        return 0.5 * (self.temperature_c[0] + self.temperature_c[1])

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
        if self.poses in FIXED_SETS:
            if self.n_poses is not None and self.n_poses != fixed_set_size(self.poses):
                raise ValueError(f"Expected `n_poses` to be None or "
                                 f"{fixed_set_size(self.poses)} for {self.poses!r}, "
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
        if self.poses in FIXED_SETS:
            return fixed_set_size(self.poses)
        return int(self.n_poses)  # type: ignore[arg-type]  # validated in __post_init__

    @property
    def gyro_raw_per_rad_s(self) -> float:
        """Sensitivity of ``gyro_units``, raw units per rad/s."""
        return raw_per_rad_s(self.gyro_units, self.gyro_counts_per_dps)

    @property
    def gyro_matrix(self) -> np.ndarray:
        """The gyro's ``D_g = diag(gyro_scale)·C_g``, dimensionless (3, 3).

        Platform frame in, sensor frame out; ``gyro_raw_per_rad_s`` times it is raw units per rad/s.
        """
        c = np.eye(3)
        c[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = self.gyro_misalignment
        return np.array(self.gyro_scale)[:, None] * c

    @property
    def raw_accel_model(self) -> AccelModel:
        """The whole accelerometer truth raw = D·a + b, zero offset included.

        ``accel_model`` with ``accel_offset`` added to its bias (raw units); clipping aside,
        ``raw_accel_model.apply`` of a reading is the specific force in m/s^2.
        """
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
