"""The calibration report: one self-contained HTML page.

The calibration report: one self-contained HTML page (``fieldcal report``, ``calibrate
--report``).

The page holds its CSS and its figures (inline SVG from :mod:`fieldcal.figures`); it loads
nothing (a Content-Security-Policy forbids every request), reads on a phone and prints. Every
text that comes from data is escaped. It renders what the calibration file holds and, when the
log was analysed, what the pipeline computed (``report.SummarySource``); it never fits.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fieldcal import __version__, report, wording
from fieldcal.calibration import (
    MISALIGNMENT_TERMS,
    AccelResult,
    Calibration,
    DroppedPose,
    ErrorSummary,
    GyroResult,
    MagResult,
    RateTableQuality,
)
from fieldcal.calibration.verdicts import (
    LEVELS,
    NOISE_TO_RATE_FAILS,
    NOISE_TO_RATE_WORKS,
    TriadVerdict,
    verdict,
)
from fieldcal.errors import render
from fieldcal.gravity import STANDARD_GRAVITY_M_S2
from fieldcal.model import ANGLES, BIAS, SCALE, ModelKind
from fieldcal.pipeline import AccelRun, PointRun
from fieldcal.report import SummarySource
from fieldcal.units import accel_raw_per_m_s2

if TYPE_CHECKING:
    from matplotlib.figure import Figure


#: In the first bytes of every report: the tool that made it.
MARK = "<meta name='generator' content='fieldcal"
#: Nothing may be fetched: styles are inline, figures inline SVG (or data: images).
POLICY = "default-src 'none'; style-src 'unsafe-inline'; img-src data:"


class Report(NamedTuple):
    """The page, and its figures by file stem (for ``--figures DIR``)."""

    html: str
    figures: dict[str, Figure]


#: Every figure a report may draw, by file stem (``--figures DIR`` writes NAME.png).
FIGURES = ("accel_norm_error", "accel_sphere", "accel_coverage", "accel_log", "gyro_residuals",
           "gyro_holds", "mag_norm", "mag_sphere", "mag_coverage", "mag_dip")

_Spell = Callable[[str], str]
_NAMES = {"accel": "Accelerometer", "gyro": "Gyroscope", "mag": "Magnetometer"}


def build(calibration: Calibration, fitted: SummarySource | None = None, *, cal_name: str,
          log_name: str | None = None, warnings: Sequence[str] = (),
          without_log: str = "", lacking: Sequence[str] = (),
          names: Mapping[str, str] | None = None) -> Report:
    """Build the report of ``calibration``; with ``fitted`` (the log analysed) its figures too.

    ``without_log`` says why there are no figures (no log given, or its analysis failed);
    ``lacking`` names the calibration's triads the log has not (their sections show the file
    only); ``warnings`` are those the analysis raised, one line each; ``names`` spells the
    options messages suggest (the CLI's flags).
    """
    spell = (lambda text: render(text, names)) if names is not None else render
    figures: dict[str, Figure] = {}
    verdicts = [verdict(result) for result in calibration.sensors.values()]
    parts = [_head(calibration, cal_name, log_name), _verdicts(verdicts, spell)]
    if fitted is None:
        parts.append(_section("Figures", "<p class='note'>" + _e(
            without_log or "Figures are drawn from the log: run fieldcal report CAL.json LOG "
            "to see the poses, the norm errors, the coverage and the log over time.")
            + "</p>"))
    missing = [_NAMES[name].lower() for name in lacking]
    notes = [*(fitted.recording_notes if fitted else ()), *(fitted.notes if fitted else ()),
             *warnings, *([f"{log_name} has no {' or '.join(missing)} columns: "
                           f"{'its section shows' if len(missing) == 1 else 'their sections show'}"
                           " the calibration file only, without figures"] if missing else []),
             *_refit_differs(calibration, fitted)]
    if notes:
        parts.append(_section("Notes", _list([spell(n) for n in notes])))
    for result in calibration.sensors.values():
        if isinstance(result, AccelResult):
            parts.append(_accel(result, fitted, figures, spell))
        elif isinstance(result, GyroResult):
            parts.append(_gyro(result, fitted, figures, spell))
        else:
            parts.append(_mag(result, fitted, figures, spell))
    if fitted is not None:
        lines = report.summary_lines(fitted, log_name or calibration.source or "LOG")
        parts.append("<details><summary>The terminal summary of this log (as fieldcal "
                     "calibrate prints it)</summary><pre>" + _e(spell("\n".join(lines)))
                     + "</pre></details>")
    parts.append(f"<footer>Made by fieldcal {_e(__version__)}. How to read this page: "
                 "docs/report.md in fieldcal's source.</footer>")
    return Report(_page(calibration, cal_name, "\n".join(parts)), figures)


def _refit_differs(calibration: Calibration, fitted: SummarySource | None) -> list[str]:
    """Say where the fit of the log shown is not the file's.

    Where the fit of the log shown is not the file's (another log, or other options): the
    figures' held-out errors are of that fit, the tables of the file.
    """
    return [*_accel_refit_differs(calibration, fitted), *_gyro_refit_differs(calibration, fitted)]


def _gyro_refit_differs(calibration: Calibration, fitted: SummarySource | None) -> list[str]:
    """Say where the gyro fit of the log shown has another M or b than the file's.

    Where the gyro fit of the log shown has another M or b than the file's: its figure's
    residuals per motion are that fit's (the file keeps only their RMS).
    """
    gyro = calibration.sensors.get("gyro")
    made = fitted.calibration.sensors.get("gyro") if fitted else None
    if (not isinstance(gyro, GyroResult) or not isinstance(made, GyroResult)
            or not len(made.motion_residual_deg)):
        return []
    if (np.allclose(made.correction, gyro.correction, rtol=1e-9, atol=0.0)
            and np.allclose(made.offset, gyro.offset, rtol=1e-9, atol=0.0)):
        return []
    return ["the gyro fit of this log has another M or b than the calibration file's: the "
            "gyro table is the file's, the residuals per motion in its figure this fit's"]


def _accel_refit_differs(calibration: Calibration, fitted: SummarySource | None) -> list[str]:
    """Say where the accelerometer's fit is not the file's (:func:`_refit_differs`)."""
    accel = calibration.sensors.get("accel")
    run = fitted.accel if fitted else None
    if not isinstance(accel, AccelResult) or run is None or accel.quality.coverage is None:
        return []
    fit = run.fit if isinstance(run, PointRun) else run.calibration
    kind = None if fit is None else fit.kind
    count = run.coverage.poses
    if count == accel.quality.coverage.poses and kind is accel.kind:
        return []
    return [f"the fit of this log ({count} observations, model "
            f"{kind.value if kind else 'none'}) is not the calibration file's "
            f"({accel.quality.coverage.poses} observations, model {accel.kind.value}): the "
            "tables and the 'after' figures are the file's, the held-out figures this fit's"]


# -- sections ----------------------------------------------------------------------------------
def _accel(result: AccelResult, fitted: SummarySource | None, figures: dict[str, Figure],
           spell: _Spell) -> str:
    from fieldcal import figures as fig  # noqa: PLC0415 - matplotlib only for figures

    quality = result.quality
    run = fitted.accel if fitted else None
    body = [_quality_table([("before", quality.before),
                            (f"after (fitted {_observations(run)})", quality.residual),
                            (_held_out(run, result), quality.cross_validated)],
                           "norm error [m/s²]")]
    if run is not None:
        noun = "rows" if isinstance(run, PointRun) else "poses"
        body.append(_figure(figures, "accel_norm_error", fig.accel_norm_errors(run, result),
                            f"Norm error per {noun[:-1]}: |calibrated| − gravity. Top: before "
                            "calibration (the raw reading at its unit's nominal scale). "
                            "Bottom: after, and each one predicted by a fit without it "
                            "(cross-validated): held-out errors near the fitted ones mean "
                            "the fit generalises."))
        body.append(_figure(figures, "accel_sphere", fig.accel_sphere(run, result),
                            f"The {noun} seen along each axis. Top: raw readings and the "
                            "fitted ellipsoid's outline; bottom: calibrated, on the sphere of "
                            "radius gravity (at most 1500 points are drawn)."))
        body.append(_figure(figures, "accel_coverage", fig.accel_coverage(run),
                            "Which way was up, in the sensor's own axes (a map of the whole "
                            "sphere). Grey crosses: the 14 recommended orientations (6 faces, "
                            "8 corners); orange rings: where to add poses."))
        body.append(_list([spell(line) for line in report.coverage_lines(run)]))
        if isinstance(run, AccelRun):
            body.append(_figure(figures, "accel_log", fig.accel_timeline(run, fitted.gyro
                                                                        if fitted else None),
                                "The log over time (raw block means). Blue: poses used "
                                "(numbered as in the norm-error figure); red: still spans "
                                "rejected (R1, ...); pink: poses dropped as outliers."))
            body.append(_intervals(run, spell))
    elif quality.dropped:
        body.append(_dropped(quality.dropped, result.intervals_unit, spell))
    body.append(_accel_parameters(result, run))
    body.append(_thermal(result))
    return _section("Accelerometer", "\n".join(body))


def _observations(run: AccelRun | PointRun | None) -> str:
    """Name what the accelerometer was fitted to, as the summary says it.

    What the accelerometer was fitted to, as the summary says it (the file alone does not
    say).
    """
    return "observations" if run is None else "rows" if isinstance(run, PointRun) else "poses"


def _held_out(run: AccelRun | PointRun | None, result: AccelResult) -> str:
    """Label the cross-validated row: how the norm errors were held out.

    The cross-validated row's label: how the norm errors were held out, in the summary's
    words.
    """
    if isinstance(run, PointRun):
        folds = run.fit.folds if run.fit is not None else 0
        return f"cross-validated, k-fold ({folds} contiguous blocks)" if folds else \
            "cross-validated, k-fold"
    quality = result.quality
    if quality.coverage and quality.coverage.poses == result.kind.n_parameters:
        return "cross-validated: impossible, no pose is left to hold out (exactly determined)"
    if isinstance(run, AccelRun):
        some = (f", {quality.coverage.poses - quality.weak_folds} of {quality.coverage.poses} "
                "poses" if quality.weak_folds and quality.coverage else "")
        return f"cross-validated (leave one pose out{some})"
    return "cross-validated (each held out of the fit)"


def _intervals(run: AccelRun, spell: _Spell) -> str:
    timed = run.detection.timed
    unit = "s" if timed else "sample"

    def span(start: float, end: float) -> str:
        return f"{start:.2f}–{end:.2f}" if timed else f"{start:.0f}–{end:.0f}"

    rows = [[f"R{i}", span(r.t_start, r.t_end), "rejected", spell(r.reason)]
            for i, r in enumerate(run.detection.rejected, start=1)]
    rows += [[f"D{i}", span(d.pose.t_start, d.pose.t_end), "dropped", spell(d.reason)]
             for i, d in enumerate(run.dropped, start=1)]
    used = [[str(i), span(p.t_start, p.t_end), str(p.n),
             " ".join(f"{v:+.5g}" for v in p.mean)] for i, p in enumerate(run.poses)]
    text = (_table(["", f"span [{unit}]", "", "why"], rows) if rows
            else "<p>No still span was rejected and no pose dropped.</p>")
    return (f"<h3>Intervals rejected and dropped</h3>{text}<details><summary>The "
            f"{wording.count(len(used), 'poses')} used</summary>"
            + _table(["pose", f"span [{unit}]", "samples", f"mean [{run.units}]"], used)
            + "</details>")


def _gyro(result: GyroResult, fitted: SummarySource | None, figures: dict[str, Figure],
          spell: _Spell) -> str:
    from fieldcal import figures as fig  # noqa: PLC0415

    rotation, table = result.rotation, result.rate_table
    body = ([_rate_table(table)] if table is not None else
            [_quality_table([("fitted", rotation.fitted),
                             ("each motion left out", rotation.cross_validated)],
                            "rotation residual per motion [°]")])
    run = fitted.gyro if fitted else None
    if run is not None and (run.fit is not None or run.table is not None):
        # The fit of this log holds its motions' residuals; the file's result only their RMS.
        made = fitted.calibration.sensors.get("gyro") if fitted else None
        assert isinstance(made, GyroResult)
        body.append(_figure(figures, "gyro_residuals", fig.gyro_residuals(run, made),
                            "Per attitude on the rate table: the calibrated rate's norm minus "
                            "the reference, from the fit of this log, fitted and with the "
                            "attitude left out of the fit."
                            if run.table is not None else
                            "Per motion of this log: the angle between where the calibrated "
                            "gyro says 'up' went and where the accelerometer found it, through "
                            "the calibration file's M and b (the table above) and with the "
                            "motion left out of a fit of this log."))
        if run.skipped:
            body.append(_list([f"skipped {spell(line)}" for line in run.skipped]))
        if made.hold_residuals is not None and len(made.hold_residuals.before_deg_s):
            body.append(_figure(figures, "gyro_holds", fig.gyro_holds(made),
                                _holds_caption(made)))
    raw = report.raw_unit(result.units)
    rows = [["bias " + a, _pm(v, s), raw]
            for a, v, s in zip("xyz", result.offset, result.bias_sigma, strict=True)]
    rows += [["scale " + a, _pm(v, s), f"{raw} per rad/s"]
             for a, v, s in zip("xyz", result.scale, result.scale_sigma, strict=True)]
    rows += [[f"misalignment {t}", _pm(math.degrees(v), math.degrees(s), 4), "°"]
             for t, v, s in zip(MISALIGNMENT_TERMS, result.misalignment,
                                result.misalignment_sigma, strict=True)]
    body.append("<h3>Parameters (± 1σ)</h3>" + _table(["", "value ± 1σ", "unit"], rows))
    sensitivity = result.g_sensitivity
    sensitive = sensitivity is not None and sensitivity.chosen
    if sensitivity is not None and sensitive:
        per_g = math.degrees(1.0) * STANDARD_GRAVITY_M_S2
        body.append("<h3>g-sensitivity G (± 1σ, °/s per g)</h3>" + _table(
            ["", "f x", "f y", "f z"],
            [[f"ω {'xyz'[i]}", *(_pm(v * per_g, s * per_g, 3) for v, s in zip(
                sensitivity.matrix[i], sensitivity.sigma[i], strict=True))] for i in range(3)]))
    held = {"scale": " The misalignment terms are held at 0 (orthogonal axes, not turned).",
            "rotation-scale": " The six misalignment terms are three angles (orthogonal axes "
                              "turned against the accelerometer's): C_ij = −C_ji, their 1σ "
                              "correlated."}.get(result.kind, "")
    model = "M (raw − b) − G f, f the calibrated accelerometer" if sensitive else "M (raw − b)"
    body.append(f"<p class='note'>Model {_e(result.kind)}: calibrated = {_e(model)}, in rad/s, "
                f"in the accelerometer's frame.{_e(held)} The 1σ assume this model."
                f"{_e(_holds_note(result))}</p>")
    body.append(_thermal(result))
    return _section("Gyroscope", "\n".join(body))


def _holds_caption(made: GyroResult) -> str:
    """Caption the holds' figure: what its points and band are, and what G did."""
    chosen = made.g_sensitivity is not None and made.g_sensitivity.chosen
    after = ("Grey rings: before, through the fit without G; green dots: after, with G f "
             "taken off (f each hold's calibrated specific force)." if chosen else
             "G was not chosen: the model is the one without it, before and after alike.")
    return ("Each static hold's gyro mean less what the fit of this log predicts there (the "
            "bias, and the vertical Earth rate when the latitude was given), per axis, in °/s "
            f"in the accelerometer's frame. {after} The band is ±1σ of a hold's mean from its "
            "noise: points inside it mean the model explains the holds; scatter beyond it is a "
            "bias that moves, with the specific force (G) or with time (drift).")


def _holds_note(result: GyroResult) -> str:
    """Say how far the holds scatter about the model, and whether that scaled the bias 1σ."""
    holds = result.holds
    if holds is None or not math.isfinite(holds.birge_ratio):
        return ""
    scaled = (" The bias 1σ are scaled up by it (the holds' means scatter beyond their noise)."
              if holds.bias_scaled else "")
    return (f" The holds' means scatter about the model with a Birge ratio of "
            f"{holds.birge_ratio:.2g} ({holds.dof} degrees of freedom).{scaled}")


def _thermal(result: AccelResult | GyroResult) -> str:
    """Return the temperature terms as a table (docs/calibration-file.md), '' without them."""
    terms = result.thermal
    if terms is None:
        return ""
    raw = report.raw_unit(result.units)
    rows = [[f"bias c{k} {axis}", _pm(value, sigma), f"{raw} per °C^{k}" if k else raw]
            for k in range(terms.order + 1)
            for axis, value, sigma in zip("xyz", terms.bias[k], terms.bias_sigma[k],
                                          strict=True)]
    if terms.scale is not None and terms.scale_sigma is not None:
        rows += [[f"scale slope {axis}", _pm(value, sigma), "per °C"]
                 for axis, value, sigma in zip("xyz", terms.scale, terms.scale_sigma,
                                               strict=True)]
    low, high = terms.range_c
    return ("<h3>Temperature terms (± 1σ)</h3>" + _table(["", "value ± 1σ", "unit"], rows)
            + f"<p class='note'>b(T) = Σ c_k (T − {terms.reference_c:.2f} °C)^k, order "
            f"{terms.order} chosen by AICc, over the poses' {low:.1f} to {high:.1f} °C; "
            "apply clamps T to that range.</p>")


def _rate_table(table: RateTableQuality) -> str:
    """Show the rate-norm fit's figures (a gyro calibrated on a rate table), and what they mean."""
    sigma = table.predicted_scale_sigma
    rows = [["relative norm spread (RMS over the reference)", _percent(table.spread),
             _percent(table.spread_cross_validated)],
            ["angle between the calibrated rate and 'up' [°]",
             f"RMS {table.frame_error_deg.rms:.3g}, max {table.frame_error_deg.max_abs:.3g}", ""],
            ["noise-to-rate (median attitude 1σ over the reference)",
             f"{table.noise_to_rate:.2g}", ""],
            ["predicted scale 1σ x y z (from the attitudes' noise)",
             " ".join(f"{100 * v:.2g} %" for v in sigma) if np.all(np.isfinite(sigma))
             else "not determined", ""],
            ["Birge ratio √(χ²/dof)", f"{table.birge_ratio:.3g}",
             "1σ scaled up to match" if table.inflated else ""]]
    return (_quality_table([("fitted", table.norm_error),
                            ("each attitude left out", table.norm_error_cross_validated)],
                           "rate-norm error per attitude [rad/s]")
            + _table(["", "fitted", "held out"], rows)
            + f"<p class='note'>On a rate table turning at {table.rate_deg_s:g} °/s: "
            f"{table.poses} static attitudes ({table.samples} still samples), each fitted to "
            f"the norm {table.reference_rad_s:.6g} rad/s (the table's rate, plus the vertical "
            "Earth rate when the latitude was given). A noise-to-rate up to "
            f"{NOISE_TO_RATE_WORKS:g} works, beyond {NOISE_TO_RATE_FAILS:g} it "
            "does not; the "
            "predicted scale 1σ is what the noise allows before the fit, and the reported 1σ "
            "matches it unless the Birge ratio scaled it up.</p>")


def _mag(result: MagResult, fitted: SummarySource | None, figures: dict[str, Figure],
         spell: _Spell) -> str:
    from fieldcal import figures as fig  # noqa: PLC0415

    quality = result.quality
    rows = [["before (raw, about its centre)", _percent(quality.before)],
            ["after (fitted samples)", _percent(quality.spread)],
            ["cross-validated (held-out blocks)", _percent(quality.cross_validated)]]
    body = [_table(["field-norm spread (std/mean)", ""], rows)]
    if quality.dip is not None:
        body.append(f"<p>Dip angle {quality.dip.angle_deg:.2f}° ± "
                    f"{quality.dip.scatter_deg:.2g}° (scatter over {quality.dip.pairs} "
                    "accel–mag pairs).</p>")
    run = fitted.mag if fitted else None
    if run is not None and run.fit is not None and run.coverage is not None:
        body.append(_figure(figures, "mag_norm", fig.mag_norms(run, result),
                            "The field's norm over the log: before, relative to its mean "
                            "about the raw samples' centre; after, relative to the reference. "
                            "Pink: spans dropped (bursts, rails)."))
        body.append(_figure(figures, "mag_sphere", fig.mag_sphere(run, result),
                            "The samples seen along each axis: raw with the fitted "
                            "ellipsoid's outline (hard and soft iron), and calibrated on the "
                            "reference sphere."))
        body.append(_figure(figures, "mag_coverage", fig.mag_coverage(run),
                            "Which way the field pointed, in the sensor's axes. Orange rings: "
                            "directions no sample saw."))
        dip = fig.mag_dip(run)
        if dip is not None:
            body.append(_figure(figures, "mag_dip", dip,
                                "The dip angle (between gravity and the field) at each pair "
                                "of a still accelerometer and magnetometer reading: constant "
                                "when both are calibrated and aligned."))
    if quality.coverage.gaps:
        body.append(_list([spell(a) for a in quality.coverage.advice]))
    if quality.dropped:
        body.append(_dropped(quality.dropped, result.intervals_unit, spell))
    matrix = [[f"M row {i + 1}", *(_pm(v, s, 4) for v, s in zip(
        result.correction[i], result.correction_sigma[i], strict=True))] for i in range(3)]
    hard = [["hard iron b", *(_pm(v, s) for v, s in zip(result.offset, result.offset_sigma,
                                                        strict=True))]]
    unit = "unit norm" if result.calibrated_units == "1" else f"{result.reference_norm:.4g} µT"
    body.append("<h3>Parameters (± 1σ)</h3>" + _table(["", "x", "y", "z"], hard + matrix))
    raw = "raw units (not stated)" if result.units == "unknown" else result.units
    body.append(f"<p class='note'>calibrated = M (raw − b); b in {_e(raw)}; the "
                f"calibrated field has {_e(unit)} ({_e(result.reference)}); M "
                f"{'in the accelerometer frame' if result.aligned else 'symmetric'}.</p>")
    return _section("Magnetometer", "\n".join(body))


def _accel_parameters(result: AccelResult, run: AccelRun | PointRun | None) -> str:
    model, sigma = result.model, result.sigma
    raw_per_m_s2 = accel_raw_per_m_s2(result.units)
    rows = []
    offset, offset_sigma = result.calibrated_offset, result.calibrated_offset_sigma
    for i, axis in enumerate("xyz"):
        rows.append([f"bias {axis}", _pm(model.bias[i], sigma[BIAS][i]), result.units,
                     _pm(offset[i], offset_sigma[i]) + " m/s²"])
    if raw_per_m_s2 is not None:
        factor, label = 1 / raw_per_m_s2, "scale factor (1 = ideal)"
    else:
        factor, label = STANDARD_GRAVITY_M_S2, f"{result.units} per g"
    for i, axis in enumerate("xyz"):
        rows.append([f"scale {axis}", _pm(model.scale[i] * factor, sigma[SCALE][i] * factor, 6),
                     label, ""])
    if result.kind is ModelKind.FULL:
        for name, value, s in zip(("alpha", "beta", "gamma"), (model.alpha, model.beta,
                                                               model.gamma),
                                  sigma[ANGLES], strict=True):
            rows.append([name, _pm(math.degrees(value), math.degrees(s), 4), "°", ""])
        geo = model.geometric()
        for key in ("angle_xy", "angle_xz", "angle_yz"):
            rows.append([f"axes {key[-2]}-{key[-1]}", f"{geo[key]:.4f}", "° between sensing "
                         "axes", ""])
    inflated = ""
    if isinstance(run, PointRun) and run.fit is not None:
        inflated = (f" Noise {run.fit.noise_per_sample:.3g} {run.scale.units} per axis per "
                    "sample, from the residuals (the uncertainties are scaled to them).")
    elif result.quality.inflated and math.isfinite(result.quality.birge_ratio):
        inflated = (f" The 1σ are scaled up by the Birge ratio "
                    f"{result.quality.birge_ratio:.2g} (the residuals exceed the noise).")
    elif result.quality.inflated:
        # A point set's: each row one observation, its noise is estimated from the residuals.
        inflated = " The 1σ are scaled to the residuals (the noise is estimated from them)."
    return ("<h3>Parameters (± 1σ)</h3>"
            + _table(["", "value ± 1σ", "unit", "offset M·b (calibrated frame)"], rows)
            + f"<p class='note'>Model {_e(result.kind.value)}: calibrated = M (raw − b), in "
            f"m/s², scaled to gravity {result.reference_norm:.6g} m/s².{_e(inflated)}</p>")


# -- HTML helpers ------------------------------------------------------------------------------
def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _pm(value: float, sigma: float, digits: int = 5) -> str:
    return f"{value:+.{digits}g} ± {sigma:.2g}"


def _percent(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.3g} %"


def _section(title: str, body: str) -> str:
    return f"<section><h2>{_e(title)}</h2>\n{body}\n</section>"


#: Dropped spans a section lists from the calibration file: a file may hold up to the schema's
#: 10⁶, and the page must stay small; the rest are counted.
MAX_LISTED = 100


def _dropped(dropped: Sequence[DroppedPose], unit: str, spell: _Spell) -> str:
    items = [f"dropped {d.interval[0]:g}–{d.interval[1]:g} {unit}: {spell(d.reason)}"
             for d in dropped[:MAX_LISTED]]
    if len(dropped) > MAX_LISTED:
        items.append(f"… and {len(dropped) - MAX_LISTED} more dropped spans (the calibration "
                     "file lists them all)")
    return _list(items)


def _list(items: Sequence[str]) -> str:
    return "<ul>" + "".join(f"<li>{_e(item)}</li>" for item in items) + "</ul>" if items else ""


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody>" \
           "</table></div>"


def _quality_table(rows: Sequence[tuple[str, ErrorSummary | None]], what: str) -> str:
    return _table([what, "RMS", "max"], [[name, "n/a" if s is None else f"{s.rms:.3g}",
                                           "n/a" if s is None else f"{s.max_abs:.3g}"]
                                          for name, s in rows])


def _figure(figures: dict[str, Figure], name: str, figure: Figure, caption: str) -> str:
    """Return the figure as SVG with its caption, which says what it shows of a long series."""
    from fieldcal.figures import sampled, svg  # noqa: PLC0415

    assert name in FIGURES
    figures[name] = figure
    caption += "".join(f" Showing {drawn:,} of {total:,} samples (every {_ordinal(step)})."
                       for drawn, total, step in sampled(figure))
    return (f"<figure id='{name}'>{svg(figure, name)}<figcaption>{_e(caption)}</figcaption>"
            "</figure>")


def _ordinal(n: int) -> str:
    """Write 2nd, 3rd, 4th, 11th, 21st."""
    last = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{last}"


def _verdicts(verdicts: Sequence[TriadVerdict], spell: _Spell) -> str:
    items = []
    for v in verdicts:
        advice = _list([spell(a) for a in v.advice])
        items.append(f"<div class='verdict {v.level}'><h2>{_e(_NAMES[v.sensor])}: "
                     f"{_e(LEVELS[v.level])}</h2><p>{_e(spell(v.words))}</p>"
                     + (f"<p><b>Advice</b></p>{advice}" if advice else "") + "</div>")
    return "<section class='verdicts'>" + "".join(items) + "</section>"


def _head(calibration: Calibration, cal_name: str, log_name: str | None) -> str:
    rows = [["calibration", cal_name], ["made from", calibration.source or "n/a"],
            ["made by", f"{calibration.software}, {calibration.created}"],
            ["log shown", log_name or "none (the calibration file only)"]]
    return (f"<header><h1>Calibration report: {_e(calibration.source or cal_name)}</h1>"
            + _table(["", ""], rows) + "</header>")


_CSS = """
:root { color-scheme: light; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0 auto;
  max-width: 62rem; padding: 0.8rem; line-height: 1.45; color: #1b1b1b; background: #fff; }
h1 { font-size: 1.6rem; margin: 0.3rem 0; } h2 { font-size: 1.3rem; margin: 1.2rem 0 0.4rem; }
h3 { font-size: 1.05rem; margin: 1rem 0 0.3rem; }
section { border-top: 1px solid #ddd; }
.verdicts { border: 0; display: grid; gap: 0.6rem; }
.verdict { border-left: 0.5rem solid; padding: 0.2rem 0.8rem; border-radius: 0.3rem; }
.verdict h2 { margin: 0.3rem 0; }
.good { border-color: #2ca02c; background: #eef8ee; }
.caution { border-color: #e0a000; background: #fff7e0; }
.bad { border-color: #d62728; background: #fdecec; }
figure { margin: 0.8rem 0; break-inside: avoid; }
figure svg { width: 100%; height: auto; display: block; }
figcaption { font-size: 0.9rem; color: #444; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; font-size: 0.9rem; font-variant-numeric: tabular-nums; }
th, td { border-bottom: 1px solid #e4e4e4; padding: 0.15rem 0.6rem 0.15rem 0; text-align: left;
  vertical-align: top; }
pre { font-size: 0.75rem; overflow-x: auto; background: #f6f6f6; padding: 0.5rem; }
.note { color: #444; font-size: 0.9rem; }
footer { margin-top: 2rem; font-size: 0.8rem; color: #666; }
@media (max-width: 40rem) { body { padding: 0.4rem; } h1 { font-size: 1.3rem; }
  table { font-size: 0.8rem; } }
@media print { body { max-width: none; padding: 0; font-size: 10pt; }
  details > *:not(summary) { display: block; } section { break-inside: auto; }
  .verdict { break-inside: avoid; print-color-adjust: exact; -webkit-print-color-adjust: exact; } }
"""


def _page(calibration: Calibration, cal_name: str, body: str) -> str:
    title = f"Calibration report: {calibration.source or cal_name}"
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>\n"
            f"{MARK} {_e(__version__)}'>\n"
            f"<meta http-equiv='Content-Security-Policy' content=\"{POLICY}\">\n"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>\n"
            f"<title>{_e(title)}</title>\n<style>{_CSS}</style></head>\n<body>\n{body}\n"
            "</body></html>\n")
