"""Terminal summaries: what was read, each triad's part, and its verdict.

Terminal summaries: what was read, each triad's part, and each triad's verdict
(:func:`fieldcal.calibration.verdicts.verdict`). Renders what the pipeline computed; never
recomputes; no matplotlib.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from fieldcal import __version__, coverage, stats, wording
from fieldcal.calibration import MISALIGNMENT_TERMS, Calibration
from fieldcal.calibration.verdicts import LEVELS, verdict
from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import ANGLES, BIAS, SCALE, AccelModel, ModelKind
from fieldcal.pipeline import AccelRun, GyroRun, MagRun, PointRun
from fieldcal.static import Detection


class SummarySource(Protocol):
    """What the summary and the page show of a fitted log (an analysis ``fieldcal.api`` fitted).

    Attributes
    ----------
    accel : AccelRun or PointRun or None
        The accelerometer's run (held poses or a point set).
    gyro, mag : GyroRun or MagRun or None
        The gyroscope's and the magnetometer's runs.
    notes : tuple of str
        Why a triad was not calibrated, one sentence each.
    recording_notes : tuple of str
        What reading the log found, one sentence each.
    calibration : Calibration
        The results of the fit.
    """

    @property
    def accel(self) -> AccelRun | PointRun | None: ...  # noqa: D102 - in Attributes
    @property
    def gyro(self) -> GyroRun | None: ...  # noqa: D102
    @property
    def mag(self) -> MagRun | None: ...  # noqa: D102
    @property
    def notes(self) -> tuple[str, ...]: ...  # noqa: D102
    @property
    def recording_notes(self) -> tuple[str, ...]: ...  # noqa: D102
    @property
    def calibration(self) -> Calibration: ...  # noqa: D102


def summary_lines(done: SummarySource, source: str) -> list[str]:
    """Return the summary ``fieldcal calibrate`` prints for a fitted log.

    The summary ``fieldcal calibrate`` prints for a fitted log named ``source``, but its
    ``wrote`` lines: what was read, each triad's part, and why a triad was not calibrated.
    """
    lines = [f"fieldcal {__version__} calibrate {source}"]
    lines += [f"read      {note}" for note in done.recording_notes]
    if done.accel is not None:
        lines += calibrate_lines(done.accel)
    lines += gyro_lines(done.gyro, done.notes)
    return (lines + mag_lines(done.mag) + thermal_lines(done.calibration)
            + verdict_lines(done.calibration))


def thermal_lines(calibration: Calibration) -> list[str]:
    """One line per triad with temperature terms: its bias slope per °C with 1σ, its range.

    The slope is the bias's change per °C at the reference temperature (c₁); a scale term
    adds its own line.
    """
    lines = []
    for name, result in calibration.sensors.items():
        terms = getattr(result, "thermal", None)
        if terms is None:
            continue
        low, high = terms.range_c
        about = (f"order {terms.order} over {low:.1f} to {high:.1f} °C, reference "
                 f"{terms.reference_c:.1f} °C")
        if name == "accel" and math.isfinite(terms.birge_ratio):
            # The lines above are the fit without temperature: this says what the terms leave.
            about += f"; Birge ratio with the terms {terms.birge_ratio:.3g}"
        if terms.order:
            slope = "  ".join(f"{axis} {c:+.5g} ± {s:.2g}" for axis, c, s in
                              zip("xyz", terms.bias[1], terms.bias_sigma[1], strict=True))
            lines += wrapped(f"thermal   {name} bias per °C {slope}  [{raw_unit(result.units)} "
                             f"per °C]; {about}")
        if terms.scale is not None and terms.scale_sigma is not None:
            slope = "  ".join(f"{axis} {c:+.3g} ± {s:.2g}" for axis, c, s in
                              zip("xyz", terms.scale, terms.scale_sigma, strict=True))
            lines += wrapped(f"thermal   {name} scale per °C {slope}  [relative per °C]"
                             + ("" if terms.order else f"; {about}"))
    return lines


#: Columns of the summary's sentences (verdicts, notes): a longer one goes on over the next
#: lines, indented past the label, so that the first keeps "verdict   accel good" to grep.
WIDTH = 100
_HANGING = " " * 12


def wrapped(line: str) -> list[str]:
    """Wrap ``line`` in lines of at most ``WIDTH`` columns.

    ``line`` in lines of at most ``WIDTH`` columns (a longer word, a path, is kept whole),
    the ones after the first indented.
    """
    import textwrap  # noqa: PLC0415 - only a long sentence needs it

    if len(line) <= WIDTH:
        return [line]
    return textwrap.wrap(line, WIDTH, subsequent_indent=_HANGING, break_long_words=False,
                         break_on_hyphens=False)


def verdict_lines(calibration: Calibration) -> list[str]:
    """Each triad's :func:`verdict`: its level, and why when it is not good (wrapped)."""
    lines = []
    for name, result in calibration.sensors.items():
        judged = verdict(result)
        why = "" if judged.level == "good" else f": {judged.words}"
        lines += wrapped(f"verdict   {name} {LEVELS[judged.level].lower()}{why}")
    return lines


def calibrate_lines(run: AccelRun | PointRun) -> list[str]:
    """Return the summary ``fieldcal calibrate`` prints for a fitted run."""
    if isinstance(run, PointRun):
        return point_lines(run) + coverage_lines(run) + point_calibration_lines(run)
    return detection_lines(run) + coverage_lines(run) + calibration_lines(run)


def inspect_lines(run: AccelRun | PointRun, predicted: np.ndarray | None, *,
                  show_poses: bool = False) -> list[str]:
    """Return what ``fieldcal inspect`` prints: the poses (or point set), coverage, predicted 1σ."""
    if isinstance(run, PointRun):
        return point_lines(run) + coverage_lines(run)
    lines = detection_lines(run, limit=50) + coverage_lines(run)
    lines += predicted_lines(run, predicted)
    return lines + pose_lines(run) if show_poses else lines


def _span(t0: float, t1: float, timed: bool) -> str:
    if t0 == t1:  # one sample
        return f"at {t0:.2f} s" if timed else f"sample {t0:.0f}"
    return f"{t0:9.2f}-{t1:9.2f} s" if timed else f"samples {t0:7.0f}-{t1:7.0f}"


def _errors(values: np.ndarray | None) -> str:
    summary = stats.rms_and_max(values)
    return "n/a" if summary is None else f"RMS {summary[0]:.3g}, max {summary[1]:.3g}"


def detection_lines(run: AccelRun, *, limit: int = 8) -> list[str]:
    """Return what static detection found: samples, units, poses used, rejected, dropped."""
    det: Detection = run.detection
    rate = f"{det.rate_hz:.4g} Hz" if det.rate_hz else "no time column: spans are sample indices"
    gyro = ""
    if det.gyro_units:
        agree = det.gyro_units == det.gyro_units_recognised
        how = ("as given" + ("; the data agree" if agree else "") if run.gyro_units_given
               else "recognised" if agree else "unit unknown: gated on its own still scatter")
        gyro = f"; gyro {det.gyro_units} ({how})"
    noisier = sum(p.own_noise for p in run.poses)
    lines = [f"samples   {det.sample_count} ({rate}); accel units {run.units}{gyro}; "
             f"gravity {run.gravity:.6g} m/s^2",
             f"poses     {wording.count(len(run.poses), 'static poses')} used"
             + (f" ({noisier} noisier than the rest, weighted by their own noise)"
                if noisier else "")
             + (f", {wording.count(len(det.rejected), 'intervals')} rejected"
                if det.rejected else "")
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


def coverage_lines(run: AccelRun | PointRun) -> list[str]:
    """Return the coverage of the poses (or rows): verdict, cond(H), octants, advice."""
    cov = run.coverage
    cond = f"{cov.condition_number:.2f}" if math.isfinite(cov.condition_number) else "inf"
    noun = "rows" if isinstance(run, PointRun) else "poses"
    lines = [f"coverage  {cov.verdict.value}: {wording.count(cov.poses, noun)}, cond(H) = {cond}, "
             f"{cov.octants}/8 octants"]
    lines += [f"  {reason}" for reason in cov.reasons]
    lines += [f"  advice: {item}" for item in cov.advice]
    if isinstance(run, AccelRun):
        lines += [part for note in run.notes for part in wrapped(f"  recording: {note}")]
    return lines


def predicted_lines(run: AccelRun, sigma: np.ndarray | None) -> list[str]:
    """Return the 1-σ the poses can deliver (``pipeline.predicted_sigma``), in summary units."""
    if sigma is None:
        return ["predicted 1σ: not available (the poses cannot observe every parameter)"]
    factor, label = _scale_factor(run)
    lines = ["predicted 1σ (Cramér-Rao bound of these poses, before fitting):",
             f"  bias   {' '.join(f'{v:.2g}' for v in sigma[BIAS])} [{run.units}]",
             f"  scale  {' '.join(f'{v * factor:.2g}' for v in sigma[SCALE])} [{label}]"]
    if run.kind is ModelKind.FULL:
        lines.append(f"  angles {' '.join(f'{math.degrees(v):.2g}' for v in sigma[ANGLES])} [°]")
    return lines


def _scale_factor(run: AccelRun | PointRun) -> tuple[float, str]:
    """Multiplier from raw units per m/s^2 to the printed scale unit, and its label."""
    if run.scale.raw_per_m_s2 is not None:
        return 1 / run.scale.raw_per_m_s2, "scale factor (1 = ideal)"
    return STANDARD_GRAVITY_M_S2, f"{run.scale.units} per g"


def pose_lines(run: AccelRun) -> list[str]:
    """Return every pose used and interval rejected, with its mean and noise (``--poses``)."""
    det = run.detection
    lines = []
    if det.gyro_units:
        lines.append(f"gyro      read as {det.gyro_units}; the data look like "
                     f"{det.gyro_units_recognised}: {det.gyro_units_reason}")
    lines.append("  #  span                     samples  mean (raw)             noise SD (raw)")
    noise = np.sqrt(run.noise_per_sample)
    for i, pose in enumerate(run.poses):
        mean = " ".join(f"{v:+.5g}" for v in pose.mean)
        sd = np.sqrt(pose.batch_variance) if pose.own_noise else noise
        own = "  own (noisier hold)" if pose.own_noise else ""
        lines.append(f"{i:3d}  {_span(pose.t_start, pose.t_end, det.timed)}  "
                     f"{pose.n:7d}  {mean}  {' '.join(f'{v:.2g}' for v in sd)}{own}")
    for rejection in det.rejected:
        mean = " ".join(f"{v:+.5g}" for v in rejection.mean)
        lines.append(f"  -  {_span(rejection.t_start, rejection.t_end, det.timed)}  "
                     f"rejected  {mean}: {rejection.reason}")
    return lines


def calibration_lines(run: AccelRun) -> list[str]:
    """Return the fitted model and its norm errors, fitted and held out, for held poses."""
    cal = run.calibration
    if cal is None:
        return []
    lines = _fit_lines(run, cal.model, cal.sigma, cal.kind, "poses", cal.residuals)
    if len(run.poses) == cal.kind.n_parameters:
        # The fit passes through every pose: its residuals are rounding, and none is spare.
        lines[-1] = "                    after (fitted poses): 0 by construction"
        lines.append("                    cross-validated (leave one pose out): impossible, no "
                     "pose is left to hold out")
        return lines + wrapped(f"note      {exactly_determined(len(run.poses))}")
    predicted = ("" if cal.cross_validated is None or np.all(np.isfinite(cal.cross_validated))
                 else f", {int(np.isfinite(cal.cross_validated).sum())} of "
                      f"{len(cal.cross_validated)} poses")
    lines.append(f"                    cross-validated (leave one pose out{predicted}): "
                 f"{_errors(cal.cross_validated)}")
    weak = run.weak_folds
    if weak is not None and weak.any():
        lines += wrapped(f"note      {int(weak.sum())} of {len(weak)} poses cannot be predicted "
                         "by the others (an orientation held only once leaves a parameter "
                         "unobserved); the cross-validated figures leave them out")
    if cal.inflated:
        lines += wrapped(f"note      residuals exceed the within-pose noise (Birge ratio "
                         f"{cal.birge_ratio:.2g}): the 1σ scaled up to match")
    return lines


def exactly_determined(poses: int) -> str:
    """Say what a fit with no spare pose can and cannot say, one line."""
    return (f"{coverage.EXACTLY_DETERMINED} ({poses} poses for {poses} parameters); the 1σ "
            "are the within-pose noise of each pose mean propagated through the solution, "
            "with no residuals to check or scale them, and hold only for orthogonal axes "
            "(axes 0.5-0.8° off, on faces held 3° off level, give errors about 10x larger)")


def parameter_lines(run: AccelRun | PointRun, model: AccelModel, sigma: np.ndarray,
                    kind: ModelKind) -> list[str]:
    """Return the model's parameters with their 1σ, in the raw unit and as scale factors."""
    unit = run.scale.units
    lines = [f"model     {kind.value}; calibrated = M (raw - b), in m/s^2"]
    bias = "  ".join(f"{a} {v:+.5g} ± {s:.2g}" for a, v, s in zip("xyz", model.bias, sigma[BIAS],
                                                                   strict=True))
    lines.append(f"bias      {bias}  [{unit}]")
    factor, label = _scale_factor(run)
    scale = "  ".join(f"{a} {v * factor:.6g} ± {s * factor:.2g}"
                      for a, v, s in zip("xyz", model.scale, sigma[SCALE], strict=True))
    lines.append(f"scale     {scale}  [{label}]")
    if kind is ModelKind.FULL:
        angles = "  ".join(f"{name} {math.degrees(v):+.4f}° ± {math.degrees(s):.2g}°"
                           for name, v, s in zip(("alpha", "beta", "gamma"),
                                                 (model.alpha, model.beta, model.gamma),
                                                 sigma[ANGLES], strict=True))
        lines.append(f"angles    {angles}")
        geo = model.geometric()
        lines.append(f"axes      x-y {geo['angle_xy']:.4f}°, x-z {geo['angle_xz']:.4f}°, "
                     f"y-z {geo['angle_yz']:.4f}° between sensing axes")
    return lines


def point_lines(run: PointRun) -> list[str]:
    """Return what was read, and why it is a point set; the rows rejected once fitted."""
    count = len(run.samples)
    rows = ("no time column: rows are sample indices" if not run.reduced.timed
            else "every row its own observation, whatever its time")
    lines = [f"samples   {count} ({rows}); accel units "
             f"{run.scale.units}; gravity {run.gravity:.6g} m/s^2",
             f"input     point set, every row one observation ({run.verdict.reason})"]
    fit = run.fit
    if fit is not None:
        from fieldcal.points import row_ranges  # noqa: PLC0415 - point sets only

        rejected = fit.rejected_rows
        line = f"points    {fit.rows_used} of {count} rows used"
        if len(rejected):
            line += f"; {len(rejected)} rejected: samples {row_ranges(rejected)}"
        lines.append(line)
        if len(rejected):
            lines.append(f"  rejected: {fit.rejection_reason()}")
    return lines


def point_calibration_lines(run: PointRun) -> list[str]:
    """Return the fitted model and its norm errors, fitted and held out, for a point set."""
    fit = run.fit
    if fit is None:
        return []
    lines = _fit_lines(run, fit.model, fit.sigma, fit.kind, "rows", fit.residuals[fit.kept])
    held_out = (f"k-fold ({fit.folds} contiguous blocks)" if fit.folds else "k-fold")
    lines.append(f"                    cross-validated, {held_out}: "
                 f"{_errors(fit.cross_validated)}")
    unit = run.scale.units
    lines.append(f"noise     {fit.noise_per_sample:.3g} {unit} per axis per sample, from the "
                 "residuals (the uncertainties are scaled to them)")
    return lines


def _fit_lines(run: AccelRun | PointRun, model: AccelModel, sigma: np.ndarray, kind: ModelKind,
               fitted: str, residuals: np.ndarray) -> list[str]:
    """Parameters, then the norm error before calibration and on the fitted poses or rows."""
    why = run.scale.before_unavailable
    reason = f" ({why})" if run.before is None and why else ""
    return [*parameter_lines(run, model, sigma, kind),
            f"norm error [m/s^2]  before: {_errors(run.before)}{reason}",
            f"                    after (fitted {fitted}): {_errors(residuals)}"]


def raw_unit(units: str) -> str:
    """Name a raw reading's unit as the summary and the page do.

    A raw reading's unit as the summary and the page name it: 'raw deg/s', or 'raw' when
    neither given nor recognised.
    """
    return "raw" if units in ("", "unknown") else f"raw {units}"


def g_sensitivity_lines(run: GyroRun) -> list[str]:
    """Return the g-sensitivity's lines of the summary: none unless the data chose it."""
    choice = run.g_sensitivity
    if choice is None or not choice.chosen:
        return []
    # The reason ends with the largest term and its 1σ in °/s per g.
    return wrapped(f"  g-sens    G, f the calibrated specific force (all nine terms in the "
                   f"file), {choice.reason}")


def gyro_lines(run: GyroRun | None, notes: tuple[str, ...]) -> list[str]:
    """Return the gyroscope's part of the summary (or why there is none)."""
    lines = [part for note in notes for part in wrapped(f"note      {note}")]
    if run is None or (run.fit is None and run.table is None):
        return lines
    fit = run.fit if run.fit is not None else run.table
    assert fit is not None
    sensitive = run.g_sensitivity is not None and run.g_sensitivity.chosen
    if run.table is not None:
        norm_fit = run.table.norm_fit
        lines.append(f"gyro      rate table at {math.degrees(norm_fit.reference_rate_rad_s):.6g} "
                     f"°/s, {wording.count(len(norm_fit.residual_rad_s), 'poses')}; raw unit "
                     f"{run.units}; calibrated = M (raw - b), rad/s in the accelerometer's frame")
    else:
        lines.append(f"gyro      {wording.count(len(run.motions), 'motions')} between the "
                     "poses; raw unit "
                     f"{run.units}; calibrated = M (raw - b){' - G f' if sensitive else ''}, "
                     "rad/s in the accelerometer's frame")
    if run.choice is not None:
        lines.append(f"  model     {run.choice.reason}")
    lines += g_sensitivity_lines(run)
    lines += [f"  skipped {line}" for line in run.skipped]
    sigma = run.bias.sigma if run.table is None else run.table.bias_sigma
    bias = "  ".join(f"{a} {v:+.5g} ± {s:.2g}" for a, v, s in
                     zip("xyz", fit.offset, sigma, strict=True))
    raw = raw_unit(run.units)
    lines.append(f"  bias      {bias}  [{raw}]")
    scatter = run.hold_scatter
    if scatter is not None and scatter.inflated and not sensitive:
        lines += wrapped(f"  note      the holds' means scatter beyond their noise (Birge ratio "
                         f"{scatter.birge_ratio:.2g}): the bias 1σ scaled up to match")
    scale = "  ".join(f"{a} {v:.6g} ± {s:.2g}" for a, v, s in
                      zip("xyz", fit.scale, fit.scale_sigma, strict=True))
    lines.append(f"  scale     {scale}  [{raw} per rad/s]")
    worst = int(np.argmax(np.abs(fit.misalignment)))
    if getattr(fit, "model", "full") == "scale":
        lines.append("  misalign  held at 0 (the scale model: orthogonal axes, not turned)")
    else:
        lines.append(f"  misalign  largest {MISALIGNMENT_TERMS[worst]} "
                     f"{math.degrees(fit.misalignment[worst]):+.4f}° ± "
                     f"{math.degrees(fit.misalignment_sigma[worst]):.2g}° (all six in the file)")
    if run.table is not None:
        norm_fit = run.table.norm_fit
        lines.append(f"  rate norm error [rad/s]: fitted {_errors(norm_fit.residual_rad_s)}; "
                     f"leave one pose out {_errors(norm_fit.cross_validated_rad_s)}")
    elif run.fit is not None:
        lines.append(f"  rotation residual per motion [deg]: fitted "
                     f"{_errors(run.fit.residual_deg)}; leave one motion out "
                     f"{_errors(run.fit.loo_residual_deg)}")
    if run.latitude_deg is not None:
        lines.append(f"  Earth rate: its vertical part removed from the bias at latitude "
                     f"{run.latitude_deg:g}°")
    prediction = run.rate_norm
    if prediction is not None:
        largest = float(np.max(prediction.scale_sigma))
        verdict = ("would work too" if prediction.ok
                   else "cannot work for this gyro: the motions are its method")
        lines.append(f"  rate-norm (Earth rate in the static poses): predicted scale 1σ "
                     f"{100 * largest:.3g} %; {verdict}")
    return lines


def mag_lines(run: MagRun | None) -> list[str]:
    """Return the magnetometer's part of the summary."""
    if run is None or run.fit is None or run.coverage is None:
        return []
    fit, samples, cover = run.fit, run.samples, run.coverage
    unit = ("unit norm" if run.field.units == "1"
            else f"{run.field.norm:.4g} uT ({run.field.reference})")
    thinned = (f", about 1 in {samples.thinned} between the holds" if samples.thinned > 1
               else "")
    lines = [f"mag       {int(fit.kept.sum())} samples fitted{thinned} ({fit.method}); raw unit "
             f"{run.units}; calibrated = M (raw - b), field {unit}"]
    offset = "  ".join(f"{a} {v:+.5g} ± {s:.2g}" for a, v, s in
                       zip("xyz", fit.offset, fit.offset_sigma, strict=True))
    lines.append(f"  hard iron {offset}  [raw]")
    held_out = ("" if fit.norm_spread_cv is None
                else f"; held-out blocks {100 * fit.norm_spread_cv:.3g} %")
    lines.append(f"  norm spread (std/mean) {100 * fit.norm_spread:.3g} % fitted{held_out}")
    gaps = f"; gaps near {', '.join(g.name for g in cover.gaps[:4])}" if cover.gaps else ""
    lines.append(f"  coverage  {cover.verdict}: {100 * cover.share:.0f} % of the sphere, "
                 f"cond(H) = {cover.condition:.3g}{gaps}")
    if cover.advice:
        lines += wrapped(f"  advice    {cover.advice}")
    for d in fit.dropped[:5]:
        span = _span(float(samples.at[d.start]), float(samples.at[d.stop - 1]), run.timed)
        lines.append(f"  dropped   {span}: {d.reason}")
    if len(fit.dropped) > 5:
        lines.append(f"  dropped   ... {len(fit.dropped) - 5} more spans (in the file)")
    if run.alignment is not None:
        al = run.alignment
        lines.append(f"  frame     the accelerometer's, from "
                     f"{wording.count(len(al.residuals_deg), 'pairs')}: dip {al.dip_deg:.2f}° "
                     f"± {al.dip_scatter_deg:.2g}° (scatter)")
        if run.gravity_from:
            lines.append(f"  gravity   from {run.gravity_from}")
    else:
        lines.append(f"  frame     symmetric M (not aligned: {run.unaligned or 'no pairs'})")
    return lines
