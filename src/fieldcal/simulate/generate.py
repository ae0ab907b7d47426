"""The simulation: readings of each triad along the poses, a tumble or a point set."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fieldcal.model import AccelModel
from fieldcal.simulate.config import EARTH_RATE_RAD_S, MagConfig, SimConfig, raw_per_m_s2
from fieldcal.simulate.poses import (
    Z_AXIS,
    minimum_jerk,
    point_directions,
    pose_directions,
    quaternion,
    quaternion_product,
    rotate,
    rotation_matrix,
    rotvec_between,
    to_rotvec,
    unit,
)
from fieldcal.simulate.result import Simulation


# -- the simulation ------------------------------------------------------------------------
def _thermal_bias(coefficients: tuple[float, ...], tau_c: np.ndarray) -> np.ndarray:
    """Return the bias polynomial (M, 3) of 9 ``coefficients`` (τ, τ², τ³ rows) at τ (M,), °C."""
    rows = np.reshape(coefficients, (3, 3))
    return np.asarray(np.stack([tau_c, tau_c**2, tau_c**3], axis=1) @ rows)


def _accel_reading(config: SimConfig, model: AccelModel, specific_force: np.ndarray,
                   noise_raw: float, rng: np.random.Generator,
                   tau_c: np.ndarray | None = None) -> np.ndarray:
    """Raw accelerometer readings (M, 3) of a specific force (M, 3) in m/s^2, platform frame.

    ``tau_c`` (M,): the temperature minus the reference, °C, for the thermal terms.
    """
    raw = model.to_raw(specific_force)
    if tau_c is not None:
        raw = (model.bias + (raw - model.bias) * (1.0 + np.outer(tau_c, config.accel_temp_scale))
               + _thermal_bias(config.accel_temp_bias, tau_c))
    if noise_raw:
        raw += noise_raw * rng.standard_normal(raw.shape)
    if config.accel_quantum:
        raw = config.accel_quantum * np.round(raw / config.accel_quantum)
    raw = np.clip(raw, -config.accel_range, config.accel_range)
    if config.accel_offset:
        # The ADC saturates on the signed value; offset binary is only how it is written.
        raw += config.accel_offset
    return np.asarray(raw)


def _gyro_reading(config: SimConfig, omega: np.ndarray, noise_rad_s: float,
                  rng: np.random.Generator, specific_force: np.ndarray,
                  tau_c: np.ndarray | None = None) -> np.ndarray:
    """Raw gyro readings (M, 3) of a true rate (M, 3) in rad/s, platform frame.

    A g-sensitive gyro also senses ``G·f`` of the true specific force ``f`` (M, 3), m/s²; at
    ``tau_c`` (M,) °C from the reference temperature, its bias polynomial is added.
    """
    if any(config.gyro_g_sensitivity):
        omega = omega + specific_force @ np.reshape(config.gyro_g_sensitivity, (3, 3)).T
    if any(config.gyro_misalignment):
        gyro = omega @ config.gyro_matrix.T + np.array(config.gyro_bias_rad_s)
    else:
        gyro = omega * np.array(config.gyro_scale) + np.array(config.gyro_bias_rad_s)
    if tau_c is not None:
        gyro = gyro + _thermal_bias(config.gyro_temp_bias_rad_s, tau_c)
    if noise_rad_s:
        gyro += noise_rad_s * rng.standard_normal(gyro.shape)
    if config.gyro_units != "rad/s":
        gyro *= config.gyro_raw_per_rad_s
    if config.gyro_units == "counts":
        gyro = np.round(gyro)
    if config.gyro_offset:
        gyro += config.gyro_offset
    return np.asarray(gyro)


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
    extra = mag.burst_uT * unit(rng.standard_normal((mag.bursts, 3)))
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
        turn = rotation_matrix(to_rotvec(unit(rng.standard_normal(4))))
    else:
        turn = rotation_matrix(rng.uniform(-math.pi, math.pi) * Z_AXIS)
    turns = 0.0 if config.tumble_coverage == "sphere" else 2.0
    heading = (2.0 * math.pi * turns * lam
               + 0.5 * math.pi * np.sin(6.0 * math.pi * lam + phase[0]))
    return up @ turn.T, heading


def _tumble_progress(t: np.ndarray, duration: float) -> np.ndarray:
    """Return the fraction of the path done at ``t`` (s) in [0, duration].

    Constant speed between raised-cosine ramps of min(2 s, duration/4) at both ends, so the
    motion starts and ends at rest without steps in the gyro.
    """
    ramp = min(2.0, duration / 4.0)

    def ramped(x: np.ndarray) -> np.ndarray:
        return x / 2.0 - ramp / (2.0 * math.pi) * np.sin(math.pi * x / ramp)

    done = np.where(t < ramp, ramped(np.minimum(t, ramp)), ramp / 2.0 + (t - ramp))
    end = duration - t
    total = duration - ramp
    done = np.where(end < ramp, total - ramped(np.clip(end, 0.0, ramp)), done)
    return np.clip(done / total, 0.0, 1.0)


def _tumble_orientations(ups: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integrate a path of 'up' and heading into rotations.

    Returns the platform → world rotations (M, 3, 3) along the path, and the body rotation
    vectors (M − 1, 3), rad, from each sample to the next.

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
    q[0] = quaternion_product(quaternion(heading[0] * Z_AXIS),
                               quaternion(rotvec_between(ups[0], Z_AXIS)))
    for i, step in enumerate(steps.tolist()):
        # Plain floats: this is the one sequential loop of a tumble.
        pw, px, py, pz = q[i]
        sw, sx, sy, sz = step
        q[i + 1] = (pw * sw - px * sx - py * sy - pz * sz, pw * sx + sw * px + py * sz - pz * sy,
                    pw * sy + sw * py + pz * sx - px * sz, pw * sz + sw * pz + px * sy - py * sx)
    q = unit(q)
    w, x, y, z = q.T
    rotations = np.stack([
        np.column_stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        np.column_stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        np.column_stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ], axis=1)
    return rotations, rotvecs


def _simulate_tumble(config: SimConfig, model: AccelModel,
                     rng: np.random.Generator) -> Simulation:
    """Simulate the initial rest, then one continuous tumble; see :func:`simulate`."""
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
        gyro_raw = _gyro_reading(config, omega, config.gyro_noise_rad_s, rng, specific_force)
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
    ups = point_directions(config.point_spread, n, rng)
    outliers = np.zeros(n, dtype=bool)
    outliers[rng.choice(n, size=config.point_outliers, replace=False)] = True
    # Tremor and knocks are isotropic, so they can be drawn in the platform frame directly.
    specific_force = config.gravity_m_s2 * ups
    if config.hand_tremor_m_s2:
        specific_force += config.hand_tremor_m_s2 * rng.standard_normal((n, 3))
    specific_force[outliers] += config.bump_m_s2 * unit(
        rng.standard_normal((config.point_outliers, 3)))
    accel_noise_raw = config.accel_noise * raw_per_m_s2(config.accel_units,
                                                        config.accel_counts_per_g)
    accel_raw = _accel_reading(config, model, specific_force, accel_noise_raw, rng)
    gyro_raw = heading = None
    # A row's orientation: heading about world up, then the tilt taking up onto its 'up'.
    tilts = [rotation_matrix(rotvec_between(Z_AXIS, up)) for up in ups]
    if config.gyro:
        # At rest the gyro reads the Earth rate, which depends on the heading too: a random one.
        earth_world = _earth_rate_world(config)
        heading = rng.uniform(-math.pi, math.pi, size=n)
        earth_level = rotate(Z_AXIS, -heading, np.tile(earth_world, (n, 1)))
        omega = np.array([tilt @ e for tilt, e in zip(tilts, earth_level, strict=True)])
        gyro_raw = _gyro_reading(config, omega, config.gyro_noise_rad_s, rng, specific_force)
    mag_raw = bursts = extra = None
    if config.mag is not None:
        if heading is None:
            heading = rng.uniform(-math.pi, math.pi, size=n)
        field_level = rotate(Z_AXIS, -heading, np.tile(config.mag.field_world_uT, (n, 1)))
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
    return _simulate_poses(config, model, rng)


def _simulate_poses(config: SimConfig, model: AccelModel,
                    rng: np.random.Generator) -> Simulation:
    """Simulate static holds joined by moves; see :func:`simulate`."""
    ups = pose_directions(config.poses, config.n_poses, rng, cap_deg=config.cap_deg,
                          tilt_deg=config.tilt_deg)
    p = len(ups)
    path = _PosePath(config, model, rng, p)
    creeping, disturbed, noisy = path.chosen_holds()
    # Platform → world at the start, 'up' on the first pose, random heading.
    r = rotation_matrix(rng.uniform(-math.pi, math.pi) * Z_AXIS) @ rotation_matrix(
        rotvec_between(ups[0], Z_AXIS))
    directions = np.empty((p, 3))
    motion_rotvecs = np.empty((p - 1, 3))
    bump_start_s = np.full(p, np.nan)
    for k in range(p):
        directions[k] = Z_AXIS @ r
        r, bump_start_s[k] = path.hold(k, r, creeping=creeping[k], noisy=noisy[k],
                                       disturbed=disturbed[k])
        if k == p - 1:
            break
        r, motion_rotvecs[k] = path.move(k, r, ups[k + 1])

    t_s = path.t_s
    if config.bursty:
        t_s = _bursty_stamps(path.n, config, rng)
    mag_raw = bursts = extra = None
    if config.mag is not None and path.field_body is not None:
        # Drawn last, so that adding a magnetometer leaves the other triads as they were.
        mag_raw, bursts, extra = _mag_reading(config.mag, path.field_body,
                                              int(round(config.rest_s * config.rate_hz)), rng)
    holds = np.column_stack([path.edges[0::2], path.edges[1::2]])
    return _readonly(Simulation(
        t_s=t_s, accel_raw=path.accel_raw if config.accel else None, gyro_raw=path.gyro_raw,
        holds=holds, directions=directions, creeping=creeping, disturbed=disturbed,
        bump_start_s=bump_start_s, noisy=noisy, outliers=np.zeros(p, dtype=bool),
        motion_rotvecs=motion_rotvecs, config=config, mag_raw=mag_raw, mag_bursts=bursts,
        mag_burst_uT=extra, temperature_c=path.temperature_c))


class _PosePath:
    """The readings of a recording of ``p`` holds joined by moves, filled segment by segment.

    Hold 0 (with the rest), move 0, hold 1, ... Segment 2k is hold k, 2k + 1 the move after.
    """

    def __init__(self, config: SimConfig, model: AccelModel, rng: np.random.Generator,
                 p: int) -> None:
        self.config, self.model, self.rng, self.p = config, model, rng, p
        self.durations = np.full(2 * p - 1, config.move_s)
        self.durations[0::2] = config.hold_s
        self.durations[0] += config.rest_s
        # One cumulative sum, so that each segment ends exactly where the next begins.
        self.edges = np.concatenate([[0.0], np.cumsum(self.durations)])
        self.n = int(round(self.edges[-1] * config.rate_hz))
        self.t_s = np.arange(self.n) / config.rate_hz
        self.first_sample = np.searchsorted(self.t_s, self.edges)
        # A restless hand: white acceleration that brings the noise to noisy_factor times
        # the rest.
        self.restless_m_s2 = math.sqrt((config.noisy_factor**2 - 1.0)
                                       * (config.accel_noise**2 + config.hand_tremor_m_s2**2))
        self.gravity_world = np.array([0.0, 0.0, config.gravity_m_s2])
        self.earth_world = _earth_rate_world(config)
        self.accel_noise_raw = config.accel_noise * raw_per_m_s2(config.accel_units,
                                                                 config.accel_counts_per_g)
        self.accel_raw = np.empty((self.n, 3))
        self.gyro_raw = np.empty((self.n, 3)) if config.gyro else None
        self.field_world = None if config.mag is None else config.mag.field_world_uT
        self.field_body = np.empty((self.n, 3)) if config.mag is not None else None
        self.temperature_c = (None if config.temperature_c is None
                              else config.temperature_at(self.t_s))

    def chosen_holds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Choose the holds (P,) that creep, get a knock and are noisy: never the first."""
        config, p, rng = self.config, self.p, self.rng
        creeping = np.zeros(p, dtype=bool)
        creeping[1 + rng.choice(p - 1, size=config.creep_poses, replace=False)] = True
        disturbed = np.zeros(p, dtype=bool)
        disturbed[1 + rng.choice(p - 1, size=config.disturbed_poses, replace=False)] = True
        noisy = np.zeros(p, dtype=bool)
        if config.noisy_poses:
            noisy[1 + rng.choice(p - 1, size=config.noisy_poses, replace=False)] = True
        return creeping, disturbed, noisy

    def fill(self, segment: int, r_start: np.ndarray, axis: np.ndarray, angle: np.ndarray,
             rate: np.ndarray, accel_world: np.ndarray, gyro_noise_rad_s: float) -> None:
        """Fill the readings of one segment, turning about ``axis`` by ``angle`` (M,), rad."""
        config, rng = self.config, self.rng
        # Orientation R(t) = r_start · Exp(angle(t)·axis), axis in the body frame at the start.
        rows = slice(self.first_sample[segment], self.first_sample[segment + 1])
        m = len(angle)
        # Row vectors: v @ r_start is r_startᵀ v.
        specific_force = rotate(axis, -angle, (self.gravity_world + accel_world) @ r_start)
        tau_c = None
        if self.temperature_c is not None:
            tau_c = self.temperature_c[rows] - config.reference_temperature_c
        self.accel_raw[rows] = _accel_reading(config, self.model, specific_force,
                                              self.accel_noise_raw, rng, tau_c)
        if self.gyro_raw is not None:
            omega = rate[:, None] * axis + rotate(axis, -angle, np.tile(
                self.earth_world @ r_start, (m, 1)))
            self.gyro_raw[rows] = _gyro_reading(config, omega, gyro_noise_rad_s, rng,
                                                specific_force, tau_c)
        if self.field_body is not None:
            assert self.field_world is not None
            self.field_body[rows] = rotate(axis, -angle, np.tile(self.field_world @ r_start,
                                                                 (m, 1)))

    def segment_time(self, segment: int) -> np.ndarray:
        """Return the sample times of a segment from its start, s."""
        return np.asarray(self.t_s[self.first_sample[segment]:self.first_sample[segment + 1]] -
                          self.edges[segment])

    def hold(self, k: int, r: np.ndarray, *, creeping: bool, noisy: bool,
             disturbed: bool) -> tuple[np.ndarray, float]:
        """Fill hold ``k`` from the orientation ``r`` (platform → world, (3, 3)).

        Returns the orientation at its end and the start of its knock, s (NaN without one).
        """
        config, rng = self.config, self.rng
        hold = 2 * k
        tau = self.segment_time(hold)
        axis, rate = Z_AXIS, 0.0
        if creeping:
            azimuth = rng.uniform(0.0, 2.0 * math.pi)
            axis = np.array([math.cos(azimuth), math.sin(azimuth), 0.0]) @ r
            rate = math.radians(config.creep_rate_deg_s)
        accel_world = np.zeros((len(tau), 3))
        if config.hand_tremor_m_s2:
            accel_world += config.hand_tremor_m_s2 * rng.standard_normal((len(tau), 3))
        gyro_noise_rad_s = config.gyro_noise_rad_s
        if noisy:
            accel_world += self.restless_m_s2 * rng.standard_normal((len(tau), 3))
            gyro_noise_rad_s *= config.noisy_factor
        bump_start_s = math.nan
        if disturbed:
            duration = self.durations[hold]
            start = rng.uniform(duration / 4, 3 * duration / 4 - config.bump_s)
            bump_start_s = self.edges[hold] + start
            phase = (tau - start) / config.bump_s
            pulse = np.where((phase >= 0) & (phase < 1), np.sin(2 * math.pi * phase), 0.0)
            accel_world += config.bump_m_s2 * np.outer(pulse, unit(rng.standard_normal(3)))
        self.fill(hold, r, axis, rate * tau, np.full(len(tau), rate), accel_world,
                  gyro_noise_rad_s)
        return r @ rotation_matrix(axis * (rate * self.durations[hold])), bump_start_s

    def move(self, k: int, r: np.ndarray, next_up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fill the move after hold ``k`` from the orientation ``r`` to 'up' on ``next_up``.

        Returns the orientation at its end and the move's rotation vector (3,), rad, body
        frame at its start.
        """
        config, rng = self.config, self.rng
        move = 2 * k + 1
        tau = self.segment_time(move) / config.move_s
        up = Z_AXIS @ r
        # Body frame: smallest rotation taking the next 'up' onto the current one, then a yaw
        # about the current 'up'; the new 'up' is then Δᵀ·up = next_up.
        yaw_limit = math.radians(config.move_yaw_deg)
        yaw = rng.uniform(-yaw_limit, yaw_limit)
        delta = to_rotvec(quaternion_product(quaternion(yaw * up),
                                          quaternion(rotvec_between(next_up, up))))
        angle = float(np.linalg.norm(delta))
        axis = delta / angle if angle > 0 else Z_AXIS
        s, ds = minimum_jerk(tau)
        push = config.translation_m_s2 * np.sin(2 * math.pi * tau)
        self.fill(move, r, axis, angle * s, angle * ds / config.move_s,
                  np.outer(push, unit(rng.standard_normal(3))), config.gyro_noise_rad_s)
        return r @ rotation_matrix(delta), delta
