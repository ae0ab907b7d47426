"""From a recording to a calibration, one sensor at a time.

Shared steps, for every triad (:mod:`~fieldcal.pipeline.stream`): :func:`reduce` streams a
:class:`~fieldcal.recording.Recording` into blocks and :func:`detect` finds its static poses.
Then each sensor's steps, in its own module (:mod:`~fieldcal.pipeline.accel` with
:mod:`~fieldcal.pipeline.points`, :mod:`~fieldcal.pipeline.gyro`, :mod:`~fieldcal.pipeline.mag`):

1. ``analyse_*`` judges the data (units, coverage, advice: what ``inspect`` shows) and returns
   the sensor's run;
2. ``fit_*`` fits a run and returns it with its fit;
3. ``*_result`` turns a fitted run into the result (:mod:`fieldcal.calibration`) that files
   and users get.

A *run* is always one of :class:`AccelRun`, :class:`PointRun` (an accelerometer from a point
set), :class:`GyroRun` and :class:`MagRun`: one sensor's state between its analysis and its
result; a fit returns a new run and leaves the judged one as it was.
``fieldcal.api.calibrate`` takes every sensor through the three steps; :func:`analyse`,
:func:`fit` and :func:`result` take the accelerometer through them whether it was held in
poses or turned through a point set.

Pure apart from reading the recording chunk by chunk; weak results are FieldcalWarnings.
"""

from fieldcal.pipeline.accel import (
    AccelRun,
    OutlierPose,
    accel_result,
    analyse,
    analyse_accel,
    choose_model,
    fit,
    fit_accel,
    predicted_sigma,
    recording_notes,
    result,
)
from fieldcal.pipeline.gyro import GyroRun, analyse_gyro, fit_gyro, gyro_result
from fieldcal.pipeline.mag import (
    UNIT_FIELD,
    MagRun,
    MagSamples,
    ReferenceField,
    analyse_mag,
    fit_mag,
    mag_result,
)
from fieldcal.pipeline.points import (
    PointRun,
    analyse_points,
    fit_points,
    point_result,
    point_set_verdict,
)
from fieldcal.pipeline.rawscale import RawScale, coverage_summary
from fieldcal.pipeline.stream import SENSORS, KeptSamples, Reduced, detect, reduce

__all__ = [
    "SENSORS", "UNIT_FIELD", "AccelRun", "OutlierPose", "GyroRun", "KeptSamples", "MagRun",
    "MagSamples", "PointRun", "RawScale", "Reduced", "ReferenceField", "accel_result", "analyse",
    "analyse_accel", "analyse_gyro", "analyse_mag", "analyse_points", "choose_model",
    "coverage_summary", "detect", "fit", "fit_accel", "fit_gyro", "fit_mag", "fit_points",
    "gyro_result", "mag_result", "point_result", "point_set_verdict", "predicted_sigma",
    "recording_notes", "reduce", "result",
]
