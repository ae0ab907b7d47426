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
from fieldcal.pipeline.stream import reduce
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
    holds = _holds(recording, accel_run, settings)
    point_rows = isinstance(accel_run, PointRun)
    raw_rows = gravity_rows and accel_result is None and "accel" in recording.triads
    streamed = _stream(recording, holds,
                       with_accel=(point_rows and accel_result is not None) or raw_rows)
    hold_sum, hold_sq, hold_n = streamed.hold_sum, streamed.hold_sq, streamed.hold_n
    used = hold_n > 0
    means = hold_sum[used] / hold_n[used, None]
    raw = np.concatenate([*streamed.raw_parts, means])
    hold_t = np.array([0.5 * (p.t_start + p.t_end) for p in holds])
    at = np.concatenate([*streamed.at_parts, hold_t[used]])
    order = np.argsort(at, kind="stable")
    rest_noise = None
    if np.any(hold_n > 1):
        variance = (hold_sq[used] - hold_n[used, None] * means**2) / np.maximum(
            hold_n[used, None] - 1, 1)
        rest_noise = math.sqrt(max(float(stats.median(variance[hold_n[used] > 1])), 0.0))
    pair_up, pair_raw, pair_accel, unaligned = _pairs(
        recording, streamed, accel_result, point_rows=point_rows, raw_rows=raw_rows,
        holds=np.array([p.mean for p in holds]), used=used, hold_raw=means)
    units_ = recording.units.get("mag", "auto")
    return MagRun(samples=MagSamples(raw=raw[order], at=at[order], thinned=streamed.stride,
                                     pair_up=pair_up, pair_raw=pair_raw, rest_noise=rest_noise,
                                     pair_accel=pair_accel),
                  field=field, units="unknown" if units_ == "auto" else units_,
                  timed=recording.timed, source=recording.source, unaligned=unaligned)


def _holds(recording: Recording, accel_run: AccelRun | PointRun | None,
           settings: static.DetectorSettings) -> list[static.Pose]:
    """Find the holds the magnetometer's samples are averaged over.

    The accelerometer's poses, or without an accelerometer's run the magnetometer's own rests
    (none in a point set).
    """
    if isinstance(accel_run, AccelRun):
        return accel_run.poses
    if accel_run is None and recording.timed:
        # The rests only weight the fit: a log too slow to find them in is fitted sample by
        # sample, not refused.
        reduced = reduce(recording, settings, keep_motions=False, slow_ok=True)
        if reduced.rate_hz is not None and reduced.rate_hz >= MIN_RATE_HZ:
            return static.detect(reduced.blocks, timed=True, rate_hz=reduced.rate_hz,
                                 settings=settings, gyro_units=reduced.gyro_units).poses
    return []


class _Streamed(NamedTuple):
    """What one pass over a magnetometer log collects (:func:`_stream`)."""

    hold_sum: np.ndarray  #: (H, 3) sum of each hold's raw readings
    hold_sq: np.ndarray  #: (H, 3) sum of their squares
    hold_n: np.ndarray  #: (H,) samples in each hold
    raw_parts: list[np.ndarray]  #: raw readings between the holds, (n, 3) per piece
    at_parts: list[np.ndarray]  #: their times (s) or row indices, (n,) per piece
    accel_parts: list[np.ndarray]  #: the raw accelerometer rows at the same instants
    stride: int  #: about one sample in ``stride`` kept between the holds


def _stream(recording: Recording, holds: list[static.Pose], *, with_accel: bool) -> _Streamed:
    """Sum each hold's samples and keep those between the holds, in one pass over the recording.

    The samples kept are thinned to MAG_MAX_SAMPLES, with the accelerometer's rows when
    ``with_accel``.
    """
    # A hold is its still spans: a knock between two spans is no part of it (its samples
    # still read the field, so they join the others).
    spans = [(a, b, k) for k, pose in enumerate(holds) for a, b in pose.spans or
             [(pose.t_start, pose.t_end)]]
    span_start = np.array([a for a, _, _ in spans])
    span_end = np.array([b for _, b, _ in spans])
    span_pose = np.array([k for _, _, k in spans], dtype=int)
    hold_sum = np.zeros((len(holds), 3))
    hold_sq = np.zeros((len(holds), 3))
    hold_n = np.zeros(len(holds))
    raw_parts: list[np.ndarray] = []
    at_parts: list[np.ndarray] = []
    accel_parts: list[np.ndarray] = []
    # The samples between the holds are numbered as they come; those whose number is a multiple
    # of the stride are kept, and the stride doubles (keeping every other one kept) while more
    # than MAG_MAX_SAMPLES are: the same samples however the log was split into chunks.
    between, stride = 0, 1
    for chunk in recording.chunks():
        n = len(chunk.t)
        values = chunk.triads["mag"]
        inside = np.zeros(n, dtype=bool)
        if spans:
            which = np.searchsorted(span_start, chunk.t, side="right") - 1
            inside = (which >= 0) & (chunk.t <= span_end[np.maximum(which, 0)])
            k = span_pose[which[inside]]
            np.add.at(hold_sum, k, values[inside])
            np.add.at(hold_sq, k, values[inside] ** 2)
            np.add.at(hold_n, k, 1)
        outside = np.flatnonzero(~inside)
        keep = outside[(between + np.arange(len(outside))) % stride == 0]
        between += len(outside)
        raw_parts.append(values[keep])
        at_parts.append(chunk.t[keep])
        if with_accel:
            accel_parts.append(chunk.triads["accel"][keep])
        while sum(map(len, raw_parts)) > MAG_MAX_SAMPLES:
            stride *= 2
            raw_parts, at_parts, accel_parts = (_halve(raw_parts), _halve(at_parts),
                                                _halve(accel_parts))
    return _Streamed(hold_sum=hold_sum, hold_sq=hold_sq, hold_n=hold_n, raw_parts=raw_parts,
                     at_parts=at_parts, accel_parts=accel_parts, stride=stride)


def _pairs(recording: Recording, streamed: _Streamed, accel_result: AccelResult | None, *,
           point_rows: bool, raw_rows: bool, holds: np.ndarray, used: np.ndarray,
           hold_raw: np.ndarray
           ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, str]:
    """Pair the accelerometer's gravity with the field, for the alignment.

    Returns (pair_up, pair_raw, pair_accel, unaligned) as :class:`MagSamples` and
    :class:`MagRun` hold them: with a calibrated accelerometer, its gravity in each hold
    (``holds``: raw accelerometer means (H, 3), those ``used`` paired with ``hold_raw``, the
    magnetometer's means) or in every quiet row of a point set; with ``raw_rows``, the raw
    accelerometer rows; else why there are none.
    """
    if raw_rows and streamed.accel_parts:
        return (None, np.concatenate(streamed.raw_parts), np.concatenate(streamed.accel_parts),
                "")
    if accel_result is None:
        return None, None, None, ("no accelerometer in the log"
                                  if "accel" not in recording.triads
                                  else "the accelerometer was not calibrated with it")
    if point_rows:
        rows = np.concatenate(streamed.accel_parts)
        up = accel_result.apply(rows)
        norm = np.linalg.norm(up, axis=1)
        quiet = np.abs(norm / accel_result.reference_norm - 1) < QUIET_SHARE
        return (up[quiet] / norm[quiet, None], np.concatenate(streamed.raw_parts)[quiet], None,
                "")
    if len(holds):
        up = accel_result.apply(holds)[used]
        return up / np.linalg.norm(up, axis=1, keepdims=True), hold_raw, None, ""
    return None, None, None, ""


def _halve(parts: list[np.ndarray]) -> list[np.ndarray]:
    """Keep every other sample of the pieces, joined (none: none)."""
    return [np.concatenate(parts)[::2]] if parts else []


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
