"""Static-interval detection on continuous logs (after imu_tk, with the fixes of docs/method.md).

The recording is first reduced to fixed-length blocks of samples (count, mean, sum of squared
deviations, min, max per axis, mean gyro), chunk by chunk, so a long log is detected in memory
proportional to its duration divided by the block length, not to its sample count. Everything
else works on blocks:

- motion statistic: trace of the per-axis accel variance over a centred window;
- noise reference: the median statistic of the windows judged static, iterated from the
  quietest tenth, floored by quantisation (a 1-LSB flicker on every axis is noise) and by a
  user-given noise density, so quantised logs and handling at the start do not break it;
- threshold: the χ² variance-ratio quantile at a small false-alarm probability, not a hand-set
  k. It uses one axis's degrees of freedom (≈ 1.7 for 101 samples at 1e-5), as if one axis
  carried all the noise: the conservative case, and some allowance for coloured noise;
- gyro units (when a gyro is present): recognised from the still level and the still noise
  density of the raw gyro (:func:`recognise_gyro_units`) or given;
- gyro gate: the window-mean rate, still level removed, perpendicular to the measured gravity
  direction must stay under ``gyro_gate_rad_s`` (rad/s and deg/s), or, for a gyro in counts or
  in an unknown unit, within the χ²(2) quantile of its own still-window scatter; turning about
  gravity does not move the accelerometer's reading and is allowed;
- stretches of static windows are trimmed by ``settle_s`` at both ends, kept when long enough, and
  rejected when the accel direction creeps or an axis sits on its rail (saturation);
- noisier holds: a stretch long enough to be a pose, with a quiet gyro (or, without a gyro, a
  stationary scatter), whose accel variance is above the threshold but steady, is a pose
  weighted by its own noise (``Pose.own_noise``) or a :class:`Rejection` that says why.
"""

from fieldcal.static.blocks import TEMPERATURE, BlockAccumulator, Blocks
from fieldcal.static.detection import (
    DEFAULT_SETTINGS,
    Detection,
    DetectorSettings,
    block_length,
    detect,
    motion_stretches,
    poses_from_intervals,
    window_samples_of,
)
from fieldcal.static.gyro_units import GYRO_UNITS, recognise_gyro_units
from fieldcal.static.poses import Pose, Rejection, pooled_noise, pose_mean_variance

__all__ = [
    "DEFAULT_SETTINGS", "GYRO_UNITS", "TEMPERATURE", "BlockAccumulator", "Blocks", "Detection",
    "DetectorSettings", "Pose", "Rejection", "block_length", "detect", "motion_stretches",
    "pooled_noise", "pose_mean_variance", "poses_from_intervals", "recognise_gyro_units",
    "window_samples_of",
]
