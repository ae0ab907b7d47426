"""Terminal summaries. Renders what the pipeline computed; never recomputes."""

from __future__ import annotations

import math

import numpy as np

from fieldcal import stats
from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import ANGLES, BIAS, SCALE, ModelKind
from fieldcal.pipeline import AccelRun
from fieldcal.static import Detection


def _span(t0: float, t1: float, timed: bool) -> str:
    return f"{t0:9.2f}-{t1:9.2f} s" if timed else f"samples {t0:7.0f}-{t1:7.0f}"


def _errors(values: np.ndarray | None) -> str:
    summary = stats.rms_and_max(values)
    return "n/a" if summary is None else f"RMS {summary[0]:.3g}, max {summary[1]:.3g}"


def detection_lines(run: AccelRun, *, limit: int = 8) -> list[str]:
    det: Detection = run.detection
    rate = f"{det.rate_hz:.4g} Hz" if det.rate_hz else "no time column: spans are sample indices"
    lines = [f"samples   {det.sample_count} ({rate}); accel units {run.units}; "
             f"gravity {run.gravity:.6g} m/s^2",
             f"poses     {len(run.poses)} static poses used"
             + (f", {len(det.rejected)} intervals rejected" if det.rejected else "")
             + (f", {len(run.dropped)} dropped as outliers" if run.dropped else "")]
    for rejection in det.rejected[:limit]:
        lines.append(f"  rejected {_span(rejection.t_start, rejection.t_end, det.timed)}: "
                     f"{rejection.reason}")
    if len(det.rejected) > limit:
        lines.append(f"  ... and {len(det.rejected) - limit} more rejected")
    for dropped in run.dropped:
        lines.append(f"  dropped  {_span(dropped.pose.t_start, dropped.pose.t_end, det.timed)}: "
                     f"{dropped.reason}")
    return lines


def coverage_lines(run: AccelRun) -> list[str]:
    cov = run.coverage
    cond = f"{cov.condition_number:.2f}" if math.isfinite(cov.condition_number) else "inf"
    lines = [f"coverage  {cov.verdict.value}: {cov.poses} poses, cond(H) = {cond}, "
             f"{cov.octants}/8 octants"]
    lines += [f"  {reason}" for reason in cov.reasons]
    lines += [f"  advice: {item}" for item in cov.advice]
    lines += [f"  recording: {note}" for note in run.notes]
    return lines


def predicted_lines(run: AccelRun, sigma: np.ndarray | None) -> list[str]:
    """The 1-σ the poses can deliver (``pipeline.predicted_sigma``), in the summary's units."""
    if sigma is None:
        return ["predicted 1σ: not available (the poses cannot observe every parameter)"]
    factor, label = _scale_factor(run)
    lines = ["predicted 1σ (Cramér-Rao bound of these poses, before fitting):",
             f"  bias   {' '.join(f'{v:.2g}' for v in sigma[BIAS])} [{run.units}]",
             f"  scale  {' '.join(f'{v * factor:.2g}' for v in sigma[SCALE])} [{label}]"]
    if run.kind is ModelKind.FULL:
        lines.append(f"  angles {' '.join(f'{math.degrees(v):.2g}' for v in sigma[ANGLES])} [°]")
    return lines


def _scale_factor(run: AccelRun) -> tuple[float, str]:
    """Multiplier from raw units per m/s^2 to the printed scale unit, and its label."""
    if run.raw_per_m_s2 is not None:
        return 1 / run.raw_per_m_s2, "scale factor (1 = ideal)"
    return STANDARD_GRAVITY_M_S2, f"{run.units} per g"


def pose_lines(run: AccelRun) -> list[str]:
    lines = ["  #  span                     samples  mean (raw)"]
    for i, pose in enumerate(run.poses):
        mean = " ".join(f"{v:+.5g}" for v in pose.mean)
        lines.append(f"{i:3d}  {_span(pose.t_start, pose.t_end, run.detection.timed)}  "
                     f"{pose.n:7d}  {mean}")
    return lines


def calibration_lines(run: AccelRun) -> list[str]:
    cal = run.calibration
    if cal is None:
        return []
    model, sigma = cal.model, cal.sigma
    unit = run.units
    lines = [f"model     {cal.kind.value}; calibrated = M (raw - b), in m/s^2"]
    bias = "  ".join(f"{a} {v:+.5g} ± {s:.2g}" for a, v, s in zip("xyz", model.bias, sigma[BIAS],
                                                                   strict=True))
    lines.append(f"bias      {bias}  [{unit}]")
    factor, label = _scale_factor(run)
    scale = "  ".join(f"{a} {v * factor:.6g} ± {s * factor:.2g}"
                      for a, v, s in zip("xyz", model.scale, sigma[SCALE], strict=True))
    lines.append(f"scale     {scale}  [{label}]")
    if cal.kind is ModelKind.FULL:
        angles = "  ".join(f"{name} {math.degrees(v):+.4f}° ± {math.degrees(s):.2g}°"
                           for name, v, s in zip(("alpha", "beta", "gamma"),
                                                 (model.alpha, model.beta, model.gamma),
                                                 sigma[ANGLES], strict=True))
        lines.append(f"angles    {angles}")
        geo = model.geometric()
        lines.append(f"axes      x-y {geo['angle_xy']:.4f}°, x-z {geo['angle_xz']:.4f}°, "
                     f"y-z {geo['angle_yz']:.4f}° between sensing axes")
    why = f" ({run.before_unavailable})" if run.before is None and run.before_unavailable else ""
    lines.append(f"norm error [m/s^2]  before: {_errors(run.before)}{why}")
    lines.append(f"                    after (fitted poses): {_errors(cal.residuals)}")
    predicted = ("" if cal.cross_validated is None or np.all(np.isfinite(cal.cross_validated))
                 else f", {int(np.isfinite(cal.cross_validated).sum())} of "
                      f"{len(cal.cross_validated)} poses")
    lines.append(f"                    cross-validated (leave one pose out{predicted}): "
                 f"{_errors(cal.cross_validated)}")
    weak = run.weak_folds
    if weak is not None and weak.any():
        lines.append(f"note      {int(weak.sum())} of {len(weak)} poses cannot be predicted by "
                     "the others (an orientation held only once leaves a parameter unobserved); "
                     "the cross-validated figures leave them out")
    if cal.inflated:
        lines.append(f"note      residuals exceed the within-pose noise (Birge ratio "
                     f"{cal.birge_ratio:.2g}): uncertainties scaled up to match them")
    return lines
