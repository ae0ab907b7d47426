"""The magnetometer, from its samples (and the accelerometer's gravity for its frame)."""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fieldcal import static, stats
from fieldcal.calibration import AccelResult, Dip, DroppedPose, MagCoverage, MagQuality, MagResult
from fieldcal.errors import FieldcalWarning, FitError, InputError, InsufficientDataError, option
from fieldcal.pipeline.accel import AccelRun
from fieldcal.pipeline.points import PointRun
from fieldcal.pipeline.stream import MagRows, Reduced, blocks_within, mag_rows, reduce
from fieldcal.recording import MIN_RATE_HZ, Recording

if TYPE_CHECKING:
    from fieldcal import mag


class ReferenceField(NamedTuple):
    """The field norm a magnetometer is calibrated to, and where it comes from."""

    norm: float  #: in ``units``
    units: str  #: 'uT', or '1' for a unit-norm field
    reference: str  #: where the norm comes from, in words ('given', a model and place, 'unit')


#: Unit-norm field: neither a field strength nor a place was given.
UNIT_FIELD = ReferenceField(norm=1.0, units="1", reference="unit")

#: Most magnetometer samples fitted: a longer log is thinned evenly (every other sample, as often
#: as it takes), which keeps its coverage and costs no bias (averaging samples of a turning
#: device would).
MAG_MAX_SAMPLES = 100_000

#: A point-set row pairs its accelerometer with the field for the alignment when the
#: calibrated gravity norm is within this share of the reference (the device held quiet).
QUIET_SHARE = 0.03

#: An uncalibrated accelerometer's row may be fitted for gravity when its norm is within this
#: share of the median (bias and scale errors of a few % included).
RAW_QUIET_SHARE = 0.1


class MagSamples(NamedTuple):
    """What the magnetometer is fitted on, and the pairs that fix its frame.

    Its samples (each hold as its mean) in time order, and the accelerometer–magnetometer
    pairs that align it to the accelerometer's platform frame.
    """

    raw: np.ndarray  #: (N, 3) raw readings: samples between holds, and each hold's mean
    at: np.ndarray  #: (N,) each one's time (s) or row index
    thinned: int  #: about one sample in ``thinned`` kept between the holds (1: all)
    pair_up: np.ndarray | None  #: (P, 3) calibrated gravity directions, accel platform frame
    pair_raw: np.ndarray | None  #: (P, 3) raw magnetometer at the same instants
    rest_noise: float | None  #: raw noise per sample and axis in the holds, when there are any
    #: (P, 3) raw accelerometer rows at ``pair_raw``'s instants when no accelerometer
    #: calibration gives their gravity (``pair_up`` None): fit_mag finds it from them.
    pair_accel: np.ndarray | None = None


class MagRun(NamedTuple):
    """The magnetometer's run: its samples and reference field, and once fitted (``fit``) its fit.

    Made by :func:`analyse_mag`, fitted by :func:`fit_mag`, turned into the result by
    :func:`mag_result`.
    """

    samples: MagSamples
    field: ReferenceField
    units: str  #: raw unit as stated ('unknown' when not)
    timed: bool
    source: str
    fit: mag.MagFit | None = None
    coverage: mag.FieldCoverage | None = None  #: of the calibrated directions, once fitted
    alignment: mag.Alignment | None = None
    #: Why the frame is not the accelerometer's, when it is not (one phrase).
    unaligned: str = ""
    #: Where the gravity of the alignment came from when the accelerometer was not calibrated
    #: (one phrase; '' when it was).
    gravity_from: str = ""


def analyse_mag(recording: Recording, accel_run: AccelRun | PointRun | None = None, *,
                accel_result: AccelResult | None = None,
                field: ReferenceField = UNIT_FIELD,
                settings: static.DetectorSettings = static.DEFAULT_SETTINGS,
                gravity_rows: bool = False) -> MagRun:
    """Collect a magnetometer's samples in one streamed pass.

    Holds (the accelerometer's poses, or the magnetometer's own rests in a log without an
    accelerometer) enter as one mean each, so a long rest does not outweigh the turns; they
    also give the noise. With a fitted accelerometer, its gravity direction in each hold (or,
    for a point set, in every quiet row) pairs with the field for the alignment.

    Parameters
    ----------
    recording : Recording
        With a magnetometer (mx, my, mz).
    accel_run : AccelRun or PointRun, optional
        The accelerometer's run on the same log: its poses are the holds.
    accel_result : AccelResult, optional
        The accelerometer's calibration, for gravity in the accelerometer's platform frame.
    field : ReferenceField
        The norm the magnetometer is calibrated to.
    settings : static.DetectorSettings
        For the magnetometer's own rests, without an accelerometer's run.
    gravity_rows : bool
        Without ``accel_result`` (the accelerometer was refused, say for want of held poses in
        a tumble), keep the raw accelerometer rows between the holds, for :func:`fit_mag` to
        find gravity in.

    Returns
    -------
    MagRun
        Not fitted; at most MAG_MAX_SAMPLES samples between the holds (thinned evenly).

    Raises
    ------
    InputError
        No magnetometer.
    """
    if "mag" not in recording.triads:
        raise InputError(f"{recording.source} has no magnetometer columns mx, my, mz.")
    holds, reduced = _holds(recording, accel_run, settings)
    point_rows = isinstance(accel_run, PointRun)
    raw_rows = gravity_rows and accel_result is None and "accel" in recording.triads
    rows = reduced.mag if reduced is not None else None
    if rows is None:  # not kept as the log streamed: one pass for it
        rows = mag_rows(recording, 1 if reduced is None else reduced.blocks.length)
    hold_n, means, variance, inside = (_hold_stats(reduced, holds) if holds else
                                       (np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), None))
    between, stride = _between(rows, inside)
    used = hold_n > 0
    raw = np.concatenate([rows.mag[between], means])
    hold_t = np.array([0.5 * (p.t_start + p.t_end) for p in holds])
    at = np.concatenate([rows.t[between], hold_t[used]])
    order = np.argsort(at, kind="stable")
    rest_noise = None
    if np.any(hold_n > 1):
        rest_noise = math.sqrt(max(float(stats.median(variance[hold_n[used] > 1])), 0.0))
    pair_up, pair_raw, pair_accel, unaligned = _pairs(
        recording, rows, between, accel_result, point_rows=point_rows, raw_rows=raw_rows,
        holds=np.array([p.mean for p in holds]), used=used, hold_raw=means)
    units_ = recording.units.get("mag", "auto")
    return MagRun(samples=MagSamples(raw=raw[order], at=at[order], thinned=stride,
                                     pair_up=pair_up, pair_raw=pair_raw, rest_noise=rest_noise,
                                     pair_accel=pair_accel),
                  field=field, units="unknown" if units_ == "auto" else units_,
                  timed=recording.timed, source=recording.source, unaligned=unaligned)


def _holds(recording: Recording, accel_run: AccelRun | PointRun | None,
           settings: static.DetectorSettings) -> tuple[list[static.Pose], Reduced | None]:
    """Find the holds the magnetometer's samples are averaged over, and the reduction.

    The accelerometer's poses, or without an accelerometer's run the magnetometer's own rests
    (none in a point set), with the reduction they were found in (None for an untimed log
    without an accelerometer's run: no rests, no blocks).
    """
    if isinstance(accel_run, AccelRun):
        if accel_run.reduced is None:
            raise ValueError("The accelerometer's run has no reduction (pipeline.analyse "
                             "makes one).")
        return accel_run.poses, accel_run.reduced
    if isinstance(accel_run, PointRun):
        return [], accel_run.reduced
    if not recording.timed:
        return [], None
    # The rests only weight the fit: a log too slow to find them in is fitted sample by
    # sample, not refused.
    reduced = reduce(recording, settings, keep_motions=False, slow_ok=True, keep_mag=True)
    if reduced.rate_hz is None or reduced.rate_hz < MIN_RATE_HZ:
        return [], reduced
    return static.detect(reduced.blocks, timed=True, rate_hz=reduced.rate_hz,
                         settings=settings, gyro_units=reduced.gyro_units).poses, reduced


def _hold_stats(reduced: Reduced | None, holds: list[static.Pose]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each hold's sample count (H,), its magnetometer's mean (used, 3) and variance.

    The variance (used, 3) is per sample and axis about that mean; ``used`` are the holds
    with samples. Also the blocks inside any hold (B,) bool. A hold is its still spans'
    blocks (as the gyro's bias takes them): a knock between two spans is no part of it, its
    samples still read the field, so they join the others.
    """
    assert reduced is not None  # holds are found in a reduction
    blocks = reduced.blocks
    if reduced.primary == "mag":
        mean, m2 = blocks.mean, blocks.m2
    else:
        mean, m2 = blocks.means["mag"], blocks.m2s["mag"]
    inside = np.zeros(len(blocks.n), dtype=bool)
    counts, means, variances = [], [], []
    for pose in holds:
        within = blocks_within(blocks, pose.spans)
        inside[within] = True
        n_b = blocks.n[within].astype(float)
        count = float(n_b.sum())
        counts.append(count)
        if count:
            centre = (n_b @ mean[within]) / count
            # Σ of the blocks' squared deviations, plus theirs about the hold's mean.
            spread = m2[within].sum(axis=0) + n_b @ (mean[within] - centre) ** 2
            means.append(centre)
            variances.append(spread / max(count - 1, 1))
    return (np.array(counts), np.array(means).reshape(-1, 3),
            np.array(variances).reshape(-1, 3), inside)


def _between(rows: MagRows, inside: np.ndarray | None) -> tuple[np.ndarray, int]:
    """Pick the kept rows between the holds, thinned to MAG_MAX_SAMPLES; one in how many kept.

    Numbered as they come, those whose number is a multiple of a power of two, the smallest
    that keeps at most MAG_MAX_SAMPLES: the rows a stride doubling as they streamed would
    have kept, however the log was split into chunks.
    """
    candidates = (np.arange(len(rows.t)) if inside is None
                  else np.flatnonzero(~inside[rows.block]))
    stride = 1
    while -(-len(candidates) // stride) > MAG_MAX_SAMPLES:
        stride *= 2
    return candidates[::stride], stride * rows.stride


def _pairs(recording: Recording, rows: MagRows, between: np.ndarray,
           accel_result: AccelResult | None, *, point_rows: bool, raw_rows: bool,
           holds: np.ndarray, used: np.ndarray, hold_raw: np.ndarray
           ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, str]:
    """Pair the accelerometer's gravity with the field, for the alignment.

    Returns (pair_up, pair_raw, pair_accel, unaligned) as :class:`MagSamples` and
    :class:`MagRun` hold them: with a calibrated accelerometer, its gravity in each hold
    (``holds``: raw accelerometer means (H, 3), those ``used`` paired with ``hold_raw``, the
    magnetometer's means) or in every quiet row of a point set (the kept ``rows`` at
    ``between``); with ``raw_rows``, the raw accelerometer rows; else why there are none.
    """
    accel = None if rows.accel is None else rows.accel[between]
    if raw_rows and accel is not None and len(accel):
        return None, rows.mag[between], accel, ""
    if accel_result is None:
        return None, None, None, ("no accelerometer in the log"
                                  if "accel" not in recording.triads
                                  else "the accelerometer was not calibrated with it")
    if point_rows and accel is not None:
        up = accel_result.apply(accel)
        norm = np.linalg.norm(up, axis=1)
        quiet = np.abs(norm / accel_result.reference_norm - 1) < QUIET_SHARE
        return up[quiet] / norm[quiet, None], rows.mag[between][quiet], None, ""
    if len(holds):
        up = accel_result.apply(holds)[used]
        return up / np.linalg.norm(up, axis=1, keepdims=True), hold_raw, None, ""
    return None, None, None, ""


def fit_mag(run: MagRun, *, force: bool = False) -> MagRun:
    """Fit the magnetometer's ellipsoid, then align it to the accelerometer's frame.

    The alignment needs pairs (:class:`MagSamples`); a fit the samples' coverage cannot support
    is refused unless ``force``.

    Parameters
    ----------
    run : MagRun
        From :func:`analyse_mag`.
    force : bool
        Fit samples whose coverage is judged insufficient.

    Returns
    -------
    MagRun
        A new run with its fit, coverage and alignment (None when not aligned, and why).

    Raises
    ------
    InsufficientDataError
        Coverage too small (unless ``force``).
    """
    from fieldcal import mag  # noqa: PLC0415 - only a magnetometer calibration needs it

    samples = run.samples
    fitted = mag.fit(samples.raw, field=run.field.norm, noise=samples.rest_noise)
    judged = mag.coverage(fitted.apply(samples.raw[fitted.kept]))
    if judged.verdict == "insufficient" and not force:
        raise InsufficientDataError(
            f"{run.source}: the magnetometer's samples cover {100 * judged.share:.0f} % of "
            f"the sphere, too little to trust the fit: {judged.advice}; or pass "
            f"{option('force')}.")
    if judged.verdict != "good":
        warnings.warn(FieldcalWarning(f"magnetometer coverage is {judged.verdict} "
                                      f"({100 * judged.share:.0f} % of the sphere): "
                                      f"{judged.advice}"), stacklevel=2)
    for note in fitted.notes:
        warnings.warn(FieldcalWarning(f"magnetometer: {note}"), stacklevel=2)
    alignment, unaligned, gravity_from = None, run.unaligned, ""
    pair_up, pair_raw = samples.pair_up, samples.pair_raw
    if pair_up is None and samples.pair_accel is not None and pair_raw is not None:
        pair_up, pair_raw, gravity_from = _gravity_from_rows(samples.pair_accel, pair_raw)
    if pair_up is not None and pair_raw is not None:
        try:
            # Gravity points down: minus the accelerometer's reading at rest.
            alignment = mag.align(-pair_up, fitted.apply(pair_raw), matrix=fitted.matrix)
        except (InsufficientDataError, FitError) as err:
            unaligned = str(err.args[0]).rstrip(".")
        if unaligned:
            warnings.warn(FieldcalWarning(f"the magnetometer is not aligned to the "
                                          f"accelerometer: {unaligned}"), stacklevel=2)
        elif gravity_from:
            warnings.warn(FieldcalWarning(f"the magnetometer is aligned to the accelerometer "
                                          f"with gravity from {gravity_from}"), stacklevel=2)
    return run._replace(fit=fitted, coverage=judged, alignment=alignment, unaligned=unaligned,
                        gravity_from=gravity_from if alignment is not None else "")


def _gravity_from_rows(accel: np.ndarray, raw: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, str]:
    """Find gravity in an uncalibrated accelerometer's quiet rows.

    Returns the gravity directions (up, unit), the magnetometer rows paired with them, and how
    they were found (one phrase). Rows within RAW_QUIET_SHARE of the median norm (an
    uncalibrated accelerometer's norm varies with its bias and scale too) are fitted as a point
    set, which rejects the rows a hand's acceleration spoils and puts gravity in the
    accelerometer's platform frame; the rows then within QUIET_SHARE of 1 g pair with the
    field. When they cannot be fitted, their raw directions stand in: the accelerometer's own
    axes, off by its bias over g and its scale and axis errors (bench/mag_tumble.py measures the
    cost).
    """
    from fieldcal import points as points_  # noqa: PLC0415 - only a tumble without poses

    norm = np.linalg.norm(accel, axis=1)
    quiet = np.abs(norm / max(float(np.median(norm)), 1e-300) - 1) < RAW_QUIET_SHARE
    rows, raw = accel[quiet], raw[quiet]
    try:
        fitted = points_.calibrate_points(rows, 1.0, folds=0)
    except (InsufficientDataError, FitError, InputError) as err:
        return (rows / np.linalg.norm(rows, axis=1, keepdims=True), raw,
                f"the raw accelerometer's direction in {len(rows)} quiet rows, uncalibrated "
                f"(a point-set fit of them failed: {str(err.args[0]).rstrip('.')})")
    up = (rows - fitted.model.bias) @ fitted.model.correction.T
    norm = np.linalg.norm(up, axis=1)
    kept = fitted.kept & (np.abs(norm - 1) < QUIET_SHARE)
    return (up[kept] / norm[kept, None], raw[kept],
            f"a point-set fit of {int(kept.sum())} quiet accelerometer rows (there are no held "
            f"poses to calibrate it with; {option('points')} calibrates and keeps it)")


def _aligned_sigma(alignment: mag.Alignment, fitted: mag.MagFit) -> np.ndarray:
    """Give the 1σ of R·M's entries to first order: M's 1σ turned by R, and R's about each axis."""
    rotated = np.sqrt((alignment.rotation**2) @ fitted.matrix_sigma**2)
    turned = np.zeros((3, 3))
    for axis, sigma_deg in enumerate(alignment.rotation_sigma_deg):
        cross = np.cross(np.eye(3)[axis], alignment.matrix.T).T  # [e_axis]x · R M
        turned += (math.radians(sigma_deg) * cross) ** 2
    sigma: np.ndarray = np.sqrt(rotated**2 + turned)
    return sigma


def mag_result(run: MagRun) -> MagResult:
    """Turn a fitted run into the magnetometer's result.

    Parameters
    ----------
    run : MagRun
        From :func:`fit_mag`.

    Returns
    -------
    MagResult
        The correction (the field's unit per raw unit; into the accelerometer's platform frame
        when aligned), offset (raw units), their 1σ and the quality of the fit.

    Raises
    ------
    ValueError
        The run has not been fitted.
    """
    fit_, alignment, judged = run.fit, run.alignment, run.coverage
    if fit_ is None or judged is None:
        raise ValueError("The magnetometer has not been fitted (fit_mag).")
    correction, sigma = fit_.matrix, fit_.matrix_sigma
    dip = None
    if alignment is not None:
        correction, sigma = alignment.matrix, _aligned_sigma(alignment, fit_)
        dip = Dip(angle_deg=alignment.dip_deg, scatter_deg=alignment.dip_scatter_deg,
                  pairs=len(alignment.residuals_deg))
    raw = run.samples.raw[fit_.kept]
    radius = np.linalg.norm(raw - raw.mean(axis=0), axis=1)
    quality = MagQuality(
        spread=fit_.norm_spread, cross_validated=_finite_or_none(fit_.norm_spread_cv),
        before=_finite_or_none(float(np.std(radius) / np.mean(radius))),
        samples=int(fit_.kept.sum()),
        coverage=MagCoverage(share=judged.share, verdict=judged.verdict,
                             gaps=tuple(gap.name for gap in judged.gaps),
                             advice=(judged.advice,) if judged.advice else ()),
        method="als" if fit_.method == "adjusted-least-squares" else "lg", dip=dip,
        dropped=tuple(DroppedPose(interval=(float(run.samples.at[d.start]),
                                            float(run.samples.at[d.stop - 1])), reason=d.reason)
                      for d in fit_.dropped))
    return MagResult(correction=correction, offset=fit_.offset, units=run.units,
                     calibrated_units=run.field.units, reference_norm=run.field.norm,
                     reference=run.field.reference, aligned=alignment is not None,
                     offset_sigma=fit_.offset_sigma, correction_sigma=sigma,
                     intervals_unit="s" if run.timed else "samples", quality=quality)


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)
