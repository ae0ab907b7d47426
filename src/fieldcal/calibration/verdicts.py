"""The verdict of each calibrated triad, judged from what its result holds.

The verdict of each calibrated triad (:func:`verdict`: the one the page, calibrate's
summary and batch's table show), judged from the figures the calibration file holds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fieldcal import wording
from fieldcal.calibration.device import Calibration
from fieldcal.calibration.quality import ErrorSummary, RateTableQuality
from fieldcal.calibration.results import AccelResult, GyroResult, MagResult
from fieldcal.model import PARAMETER_NAMES


class TriadVerdict(NamedTuple):
    """One triad's verdict.

    ``level`` good, caution or bad (:data:`LEVELS` in words);
    ``words`` one sentence, the reason; advice, one item each.
    """

    sensor: str
    level: str
    words: str
    advice: tuple[str, ...]


#: The verdict's levels in words, as the page, the summary and batch's table say them.
LEVELS = {"good": "Good", "caution": "Usable with care", "bad": "Do not trust"}


# -- verdicts (the page's, calibrate's and batch's) ----------------------------------------------
def worst(calibration: Calibration) -> TriadVerdict | None:
    """Return the least trusted of the calibration's triads' verdicts.

    The least trusted of the calibration's triads' verdicts (the first of equals); None
    without any triad.
    """
    order = list(LEVELS)
    judged = [verdict(result) for result in calibration.sensors.values()]
    return max(judged, key=lambda v: order.index(v.level), default=None)


def verdict(result: AccelResult | GyroResult | MagResult) -> TriadVerdict:
    """Judge one result from the figures the calibration file holds.

    The judgement of one result from the figures the calibration file holds: the page's
    verdict, calibrate's ``verdict`` lines and batch's verdict column.
    """
    if isinstance(result, AccelResult):
        return _accel_verdict(result)
    if isinstance(result, GyroResult):
        return _gyro_verdict(result)
    return _mag_verdict(result)


#: Held-out errors beyond this many times what noise alone gives: the fit follows errors of
#: the poses, not of the sensor.
OVERFIT_MARGIN = 1.5


def _expected_ratio(observations: int, parameters: int) -> float:
    """Return the held-out over fitted RMS that noise alone gives.

    Held-out over fitted RMS that noise alone gives a linear least-squares fit of
    ``parameters`` to ``observations`` left out one at a time: about N / (N - p).
    """
    free = observations - parameters
    return observations / free if free > 0 else math.inf


def _fell(before: ErrorSummary | None, after: ErrorSummary | None, unit: str) -> str:
    if before is None or after is None or after.rms <= 0:
        return ""
    ratio = before.rms / after.rms
    return (f"; calibration took the RMS from {before.rms:.3g} to {after.rms:.3g} {unit} "
            f"({ratio:.3g}x)" if ratio < 100 else
            f"; calibration took the RMS from {before.rms:.3g} to {after.rms:.3g} {unit} "
            f"({ratio:,.0f}x)")


#: A norm error after calibration above this share of gravity (RMS) is not the sensor's: the
#: device moved or vibrated in its poses (a good field calibration reaches about 0.1 %).
LARGE_AFTER = 0.01


#: A parameter whose 1σ exceeds this share of its scale is not determined: the bias against
#: gravity's reading (scale · g), the scale against itself, an angle against 1 rad.
VAGUE_SHARE = 0.1


def _vague_parameters(result: AccelResult) -> str:
    """Name the parameters (comma-separated) whose 1σ exceeds VAGUE_SHARE of their scale."""
    sigma = result.sigma
    scale = np.abs(result.model.scale)
    reach = np.concatenate([scale * result.reference_norm, scale, np.ones(3)])
    vague = ~(sigma <= VAGUE_SHARE * reach)  # NaN is vague too
    return ", ".join(name for name, bad in zip(PARAMETER_NAMES, vague, strict=True) if bad)


def _accel_verdict(result: AccelResult) -> TriadVerdict:
    # The file does not say whether its observations were held poses or a point set's rows.
    noun = "observations"
    quality, cov = result.quality, result.quality.coverage
    advice = [*(cov.reasons if cov else ()), *(cov.advice if cov else ())]
    fitted, held = quality.residual, quality.cross_validated
    figures = (f"norm error RMS {fitted.rms:.3g} m/s² on the fitted {noun}, {held.rms:.3g} "
               f"m/s² held out{_fell(quality.before, fitted, 'm/s²')}" if fitted and held
               else "")
    then = f" {figures}." if figures else ""  # a forced fit may have no figures to give
    vague = _vague_parameters(result)
    if vague:
        return TriadVerdict("accel", "bad", f"The 1σ of {vague} is over a tenth of the parameter "
                            f"itself: the calibration determines little.{then}",
                            (*advice, "record again with the device held still in each pose, and "
                             "check the noise options given"))
    if cov is not None and cov.verdict == "insufficient":
        return TriadVerdict("accel", "bad", f"The {noun} cannot determine every parameter "
                            f"(coverage insufficient, cond(H) = {cov.condition_number:.3g}): the "
                            f"fit was forced.{then}", tuple(advice))
    if fitted and fitted.rms > LARGE_AFTER * result.reference_norm:
        advice.append("hold the device still in each orientation: on a steady surface, "
                      "away from vibration, and record again")
        return TriadVerdict("accel", "caution", f"The norm error stays large after calibration "
                            f"({100 * fitted.rms / result.reference_norm:.2g} % of gravity, RMS): "
                            f"the readings hold motion or vibration, not only the sensor's "
                            f"errors: {figures}.", tuple(advice))
    expected = _expected_ratio(cov.poses, result.kind.n_parameters) if cov else 1.0
    if fitted and held and held.rms > OVERFIT_MARGIN * expected * fitted.rms:
        advice.append(f"record again with more orientations, each held still for longer: "
                      f"{noun} left out are predicted worse than their noise explains")
        return TriadVerdict("accel", "caution", f"Held-out {noun} fit "
                            f"{held.rms / fitted.rms:.2g}x worse than the fitted ones (noise "
                            f"alone gives about {expected:.2g}x): {figures}.", tuple(advice))
    if cov is not None and cov.poses == result.kind.n_parameters:
        return TriadVerdict("accel", "caution", "Six faces, one pose each, determine bias and "
                            "scale exactly: no pose is left to check the fit, and the 1σ rest on "
                            "the within-pose noise alone.", tuple(advice))
    if cov is not None and cov.verdict == "marginal":
        return TriadVerdict("accel", "caution", f"The coverage is marginal (cond(H) = "
                            f"{cov.condition_number:.3g}): some parameters are less certain than "
                            f"a good set gives.{then}", tuple(advice))
    if quality.inflated and math.isfinite(quality.birge_ratio):
        advice.append(f"the {noun} disagree beyond their noise (Birge ratio "
                      f"{quality.birge_ratio:.2g}); the 1σ are scaled up to match: hold the "
                      "device still in each orientation, on a steady surface")
    words = (f"Good coverage ({wording.count(cov.poses, noun)}, cond(H) = "
             f"{cov.condition_number:.3g}), and "
             f"the fit predicts the {noun} it did not see as well as noise allows: {figures}."
             if cov else f"{figures}.")
    return TriadVerdict("accel", "good", words, tuple(advice))


def _gyro_verdict(result: GyroResult) -> TriadVerdict:
    from fieldcal.gyro import MODEL_TERMS  # noqa: PLC0415 - a gyro's verdict only (start-up)

    if result.rate_table is not None:
        return _rate_table_verdict(result.rate_table)
    rotation = result.rotation
    fitted, held = rotation.fitted, rotation.cross_validated
    figures = (f"rotation residual RMS {fitted.rms:.3g}° fitted, {held.rms:.3g}° with each "
               f"motion left out, over {wording.count(rotation.motions, 'motions')}"
               if fitted and held else wording.count(rotation.motions, 'motions'))
    advice = ([f"{wording.count(rotation.skipped, 'motions')} "
               f"{'was' if rotation.skipped == 1 else 'were'} not used (over gaps in the time "
               "stamps or at the range limit)"] if rotation.skipped else [])
    # Two equations a motion (the tilt of 'up'), the terms of the model the motions chose.
    expected = _expected_ratio(2 * rotation.motions, MODEL_TERMS.get(result.kind, 9))
    if fitted and held and held.rms > OVERFIT_MARGIN * expected * fitted.rms:
        advice.append("add motions about every axis: each one left out is predicted poorly")
        return TriadVerdict("gyro", "caution", f"Motions left out fit much worse: {figures}.",
                            tuple(advice))
    return TriadVerdict("gyro", "good", f"The motions agree: {figures}.", tuple(advice))


#: Noise-to-rate of a rate table's attitudes beyond which the rate-norm fit does not work,
#: and below which it works (RateTableQuality.noise_to_rate).
NOISE_TO_RATE_FAILS, NOISE_TO_RATE_WORKS = 0.1, 0.01


def _rate_table_verdict(table: RateTableQuality) -> TriadVerdict:
    from fieldcal.gyro import RATE_NORM_SCALE_LIMIT  # noqa: PLC0415 - a rate table's only

    worst = float(np.max(table.predicted_scale_sigma))
    held = table.norm_error_cross_validated
    predicted = (f"predicted scale 1σ up to {100 * worst:.2g} %" if math.isfinite(worst)
                 else "the scale is not determined")
    figures = (f"rate-norm error RMS {table.norm_error.rms:.3g} rad/s fitted "
               f"({100 * table.spread:.2g} % of the {table.reference_rad_s:.4g} rad/s "
               "reference)" + ("" if held is None else
                               f", {held.rms:.3g} rad/s with each attitude left out")
               + f", over {table.poses} attitudes at {table.rate_deg_s:g} °/s; noise-to-rate "
               f"{table.noise_to_rate:.2g}, {predicted}")
    advice = ([f"the attitudes disagree beyond their noise (Birge ratio "
               f"{table.birge_ratio:.2g}); the 1σ are scaled up to match: hold each attitude "
               "for whole turns of the table, after the gyro has warmed up"]
              if table.inflated else [])
    if not math.isfinite(worst) or worst > RATE_NORM_SCALE_LIMIT or \
            table.noise_to_rate > NOISE_TO_RATE_FAILS:
        advice.append("hold each attitude longer, or turn the table faster")
        return TriadVerdict("gyro", "bad", f"The attitudes' noise drowns the table's rate (the fit "
                            f"was forced): {figures}.", tuple(advice))
    expected = _expected_ratio(table.poses, 9)
    if held is not None and held.rms > OVERFIT_MARGIN * expected * table.norm_error.rms:
        advice.append("add attitudes, spread over the sphere: each one left out is predicted "
                      "worse than its noise explains")
        return TriadVerdict("gyro", "caution", f"Attitudes left out fit "
                            f"{held.rms / table.norm_error.rms:.2g}x worse than the fitted ones "
                            f"(noise alone gives about {expected:.2g}x): {figures}.", tuple(advice))
    if table.noise_to_rate > NOISE_TO_RATE_WORKS:
        advice.append("hold each attitude longer, or turn the table faster")
        return TriadVerdict("gyro", "caution", f"The attitudes' noise is a large part of the "
                            f"table's rate (≲ {NOISE_TO_RATE_WORKS:g} works well): {figures}.",
                            tuple(advice))
    return TriadVerdict("gyro", "good", f"The table's rate norm fits the attitudes as well as "
                        f"their noise allows: {figures}.", tuple(advice))


def _mag_verdict(result: MagResult) -> TriadVerdict:
    quality = result.quality
    cov = quality.coverage
    spread = f"field-norm spread {100 * quality.spread:.3g} % fitted" + (
        "" if quality.cross_validated is None
        else f", {100 * quality.cross_validated:.3g} % held out") + (
        "" if quality.before is None else f" (before {100 * quality.before:.3g} %)")
    dip = ("" if quality.dip is None else
           f"; dip {quality.dip.angle_deg:.2f}° ± {quality.dip.scatter_deg:.2g}°")
    advice = tuple(cov.advice) if cov.gaps else ()
    if quality.cross_validated is not None and \
            quality.cross_validated > OVERFIT_MARGIN * quality.spread:
        return TriadVerdict("mag", "caution", f"Samples held out fit worse than those fitted: "
                            f"{spread}{dip}.", (*advice, "turn the device through more directions, "
                                                "slowly, away from iron and motors"))
    if cov.verdict == "insufficient":
        return TriadVerdict("mag", "bad", f"The samples cover {100 * cov.share:.0f} % of the "
                            f"sphere: too little (the fit was forced); {spread}.", advice)
    if cov.verdict == "marginal":
        return TriadVerdict("mag", "caution", f"The samples cover {100 * cov.share:.0f} % of the "
                            f"sphere (marginal): {spread}{dip}.", advice)
    return TriadVerdict("mag", "good", f"{100 * cov.share:.0f} % of the sphere covered: "
                        f"{spread}{dip}.", advice)
