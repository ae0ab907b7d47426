r"""Continuous IMU recordings with known truth, for tests and benchmarks.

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

from fieldcal.simulate.config import (
    COUNTS_PER_DPS,
    COUNTS_PER_G,
    EARTH_RATE_RAD_S,
    MAG_COUNTS_PER_UT,
    MAG_UNITS,
    MOTIONS,
    TUMBLE_COVERAGES,
    MagConfig,
    SimConfig,
    default_accel_model,
    raw_per_m_s2,
    raw_per_rad_s,
    raw_per_uT,
)
from fieldcal.simulate.generate import simulate
from fieldcal.simulate.poses import POINT_SPREADS, POSE_SETS, pose_directions
from fieldcal.simulate.result import WRITE_ROWS, Simulation, csv_columns, write_csv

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
    "WRITE_ROWS",
    "MagConfig",
    "SimConfig",
    "Simulation",
    "csv_columns",
    "default_accel_model",
    "pose_directions",
    "raw_per_m_s2",
    "raw_per_rad_s",
    "raw_per_uT",
    "simulate",
    "write_csv",
]
