"""The gyroscope, from the motions between the accelerometer's poses (or on a rate table)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from fieldcal import stats, units
from fieldcal.calibration import (
    ErrorSummary,
    GyroGSensitivity,
    GyroResult,
    HoldResiduals,
    HoldsQuality,
    RateTableQuality,
    RotationQuality,
)
from fieldcal.errors import (
    FieldcalWarning,
    FitError,
    InputError,
    InsufficientDataError,
    option,
)
from fieldcal.pipeline.accel import AccelRun
from fieldcal.pipeline.stream import Reduced, blocks_within
from fieldcal.recording import Recording

if TYPE_CHECKING:
    from fieldcal import gyro, thermalfit
    from fieldcal.calibration.thermal import ThermalTerms


class GyroRun(NamedTuple):
    """The gyroscope's run: its motions between the accelerometer's poses judged, then fitted.

    Its fit is ``fit`` (from the motions) or ``table`` (on a rate table), None until fitted.

    Made by :func:`analyse_gyro`, fitted by :func:`fit_gyro`, turned into the result by
    :func:`gyro_result`. Rates are in the gyro's raw units, directions in the accelerometer's
    platform frame.
    """

    motions: tuple[gyro.Motion, ...]
    #: On a rate table NaN until :func:`fit_gyro` (every hold reads the table's rate).
    bias: gyro.StillBias | gyro.EarthRateBias
    observability: gyro.Observability
    units: str  #: the gyro's raw unit, as given or recognised ('unknown' when neither)
    skipped: tuple[str, ...]  #: motions not used, one line each (over a gap in the stamps)
    source: str
    holds: tuple[np.ndarray, ...]  #: each pose's gyro block means, raw units
    ups: np.ndarray  #: each pose's calibrated 'up', accelerometer platform frame, (P, 3)
    latitude_deg: float | None = None  #: for the vertical Earth rate in the bias
    fit: gyro.GyroFit | None = None
    #: What the paper's rate-norm method (the Earth rate as the reference in static poses)
    #: would achieve on these poses: which method applies to this gyro.
    rate_norm: gyro.RatePrecision | None = None
    #: On a rate table: its signed rate about 'up', rad/s; the poses' means are then fitted
    #: (``table``), not the motions (none are read).
    rate_table_rad_s: float | None = None
    table: gyro.RateTableFit | None = None
    hold_samples: tuple[int, ...] = ()  #: each pose's still samples behind ``holds``
    #: The gyro model the motions chose (or the one asked for), with its reason for the summary.
    choice: gyro.ModelChoice | None = None
    #: Each pose's calibrated specific force, m/s², accelerometer platform frame, (P, 3).
    forces: np.ndarray | None = None
    #: Whether the holds and motions support a g-sensitive bias (None: not tried, too few
    #: holds); when chosen, ``fit`` and ``bias`` are its joint fit's.
    g_sensitivity: gyro.GSensitivityChoice | None = None
    #: The holds' means about the fitted model: with g-sensitivity chosen about the joint
    #: fit, whose 1σ see their scatter already; otherwise about the constant bias, and when
    #: inflated ``bias`` carries the 1σ scaled by it.
    hold_scatter: gyro.HoldScatter | None = None
    #: Each hold's mean less the fit's prediction, before and after G (the report's figure).
    hold_residuals: HoldResiduals | None = None
    #: The bias's temperature terms the holds chose (None: no temperature, or no slope);
    #: with them the holds and motions were brought to the reference temperature first.
    thermal: thermalfit.ThermalFit | None = None


#: A time step this many times the typical one is a gap: a motion over it is not integrated.
GAP_STEPS = 5.0


def analyse_gyro(recording: Recording, run: AccelRun, *, latitude_deg: float | None = None,
                 rate_table_rad_s: float | None = None) -> GyroRun:
    """Judge the gyro: its bias from the accelerometer's poses, its motions between them.

    The full-rate samples between consecutive poses only (the holds enter through their block
    means), with the calibrated accelerometer's direction at each sample for the guess-free
    start: from those :func:`~fieldcal.pipeline.stream.reduce` kept, else from a second pass
    over the recording. On a rate table the poses are all :func:`fit_gyro` needs: no pass.

    Parameters
    ----------
    recording : Recording
        The log the accelerometer's run was reduced from, with a gyro.
    run : AccelRun
        The accelerometer's run, fitted.
    latitude_deg : float, optional
        The place's latitude, for the vertical Earth rate in each pose's bias.
    rate_table_rad_s : float, optional
        The signed rate of a rate table about 'up', rad/s.

    Returns
    -------
    GyroRun
        Not fitted.

    Raises
    ------
    InputError
        No gyro, no time, or an accelerometer not fitted.
    """
    from fieldcal import gyro  # noqa: PLC0415 - only a gyro calibration needs it

    reduced = run.reduced
    if (run.calibration is None or reduced is None or reduced.rate_hz is None
            or "gyro" not in recording.triads):
        raise InputError(f"{recording.source}: calibrating the gyro needs a gyro, time stamps "
                         "or a sample rate, and the accelerometer fitted first.")
    blocks = reduced.blocks
    gyro_means = blocks.means["gyro"]
    # Only the still spans of a pose: a knock between two spans is no part of the hold.
    still = [blocks_within(blocks, p.spans) for p in run.poses]
    holds = [gyro_means[mask] for mask in still]
    hold_samples = tuple(int(blocks.n[mask].sum()) for mask in still)
    model = run.calibration.model
    forces = np.array([model.apply(p.mean) for p in run.poses]).reshape(-1, 3)
    ups = [_unit(f) for f in forces]
    units = run.detection.gyro_units or "unknown"
    if rate_table_rad_s is not None:
        # Every hold reads the table's rate: the bias is the rate-norm fit's (fit_gyro).
        unknown = gyro.StillBias(bias=np.full(3, math.nan), sigma=np.full(3, math.nan),
                                 n_samples=int(sum(len(h) for h in holds)))
        return GyroRun(motions=(), bias=unknown, observability=gyro.assess([], unknown.bias),
                       units=units, skipped=(), source=recording.source, holds=tuple(holds),
                       ups=np.array(ups), latitude_deg=latitude_deg,
                       rate_table_rad_s=float(rate_table_rad_s), hold_samples=hold_samples,
                       forces=forces)
    terms, shifts = _thermal_shifts(run, holds, reduced)
    if terms is not None:
        # Each hold and motion at the reference temperature: the fit then sees one bias.
        holds = [h - shift for h, shift in zip(holds, shifts, strict=True)]
    bias = gyro.still_bias([h for h in holds if len(h)])
    motions, skipped = _unsaturated(_cut_motions(
        recording, run, reduced, bias.bias, ups,
        [0.5 * (a + b) for a, b in zip(shifts, shifts[1:], strict=False)] if terms else None))
    return GyroRun(motions=tuple(motions), bias=bias,
                   observability=gyro.assess(motions, bias.bias), units=units,
                   skipped=tuple(skipped), source=recording.source, holds=tuple(holds),
                   ups=np.array(ups), latitude_deg=latitude_deg, hold_samples=hold_samples,
                   forces=forces, thermal=terms)


def _thermal_shifts(run: AccelRun, holds: list[np.ndarray], reduced: Reduced
                    ) -> tuple[thermalfit.ThermalFit | None, list[np.ndarray]]:
    """Fit the holds' bias polynomial; return it and each hold's deviation from T_ref (3,)."""
    if reduced.temperature is None:
        return None, []
    from fieldcal.pipeline import thermal  # noqa: PLC0415 - only with a temperature

    temps = thermal.pose_temperatures(run.poses, reduced.source, reduced.temperature)  # checked
    terms = None if temps is None else thermal.gyro_fit(holds, temps)
    return terms, [thermal.deviation(terms, t) for t in ([] if temps is None else temps)]


def _cut_motions(recording: Recording, run: AccelRun, reduced: Reduced, bias: np.ndarray,
                 ups: list[np.ndarray], shifts: list[np.ndarray] | None = None
                 ) -> list[tuple[str, gyro.Motion | str, np.ndarray]]:
    """Cut each motion between consecutive poses from its window of samples.

    Each comes with its name, the motion (its turning samples) or why it cannot be
    integrated, and its readings' extremes (:func:`_extremes`). ``shifts``: per motion, the
    bias's temperature deviation (3,), raw units, taken off its readings.
    """
    from fieldcal import gyro  # noqa: PLC0415

    assert run.calibration is not None and reduced.rate_hz is not None
    model = run.calibration.model
    windows = [(a.spans[-1][1], b.spans[0][0]) for a, b in zip(run.poses, run.poses[1:],
                                                                 strict=False)]
    step = 1.0 / reduced.rate_hz
    # Each window is reduced to its motion as soon as the stream has passed it: the log is
    # never held, only the turning samples of each motion (and the window being read).
    found: list[tuple[str, gyro.Motion | str, np.ndarray]] = []
    for k, (t, raw, acc) in enumerate(_motion_windows(recording, windows, reduced)):
        name = f"motion {k + 1} ({windows[k][0]:.2f}-{windows[k][1]:.2f} s)"
        extremes = _extremes(raw)
        if len(t) < 3:
            found.append((name, "has no samples", extremes))
        elif np.max(np.diff(t)) > GAP_STEPS * step:
            found.append((name, "spans a gap in the time stamps: not integrated", extremes))
        else:
            active = _active(t, raw, bias)
            # Copies: views would keep the whole window alive, its still ends too (a third
            # of the motions' memory).
            turning = raw[active] - (0.0 if shifts is None else shifts[k])
            found.append((name, gyro.Motion(t_s=t[active].copy(), gyro_raw=turning.copy(),
                                            up_before=ups[k], up_after=ups[k + 1],
                                            accel_up=model.apply(acc[active])), extremes))
    return found


def _unsaturated(found: list[tuple[str, gyro.Motion | str, np.ndarray]]
                 ) -> tuple[list[gyro.Motion], list[str]]:
    """Keep the motions that can be used, with one line for each that cannot.

    One cannot when it was not integrated, or when an axis sits on its range limit: the lowest
    or highest reading over all motions, held by RAIL_SAMPLES samples or more.
    """
    every = np.array([e for _, _, e in found]).reshape(-1, 3, 4)
    lowest, highest = every[:, :, 0].min(axis=0, initial=math.inf), every[:, :, 2].max(
        axis=0, initial=-math.inf)
    motions, skipped = [], []
    for name, motion, (low, low_streak, high, high_streak) in ((n, m, e.T) for n, m, e in found):
        clipped = [axis for axis in range(3)
                   if (low[axis] == lowest[axis] and low_streak[axis] >= RAIL_SAMPLES)
                   or (high[axis] == highest[axis] and high_streak[axis] >= RAIL_SAMPLES)]
        if isinstance(motion, str):
            skipped.append(f"{name} {motion}")
        elif clipped:
            skipped.append(f"{name}: gyro axis {', '.join('xyz'[a] for a in clipped)} sat on "
                           "its range limit (turn more slowly, or use a larger range)")
        else:
            motions.append(motion)
    return motions, skipped


#: A motion starts and ends where its rate crosses this share of its peak (or six times the
#: still scatter at its ends, if more), widened by MOTION_MARGIN on each side.
MOTION_THRESHOLD = 0.01
#: Seconds kept on each side of a motion's active part, and the share of its duration.
MOTION_MARGIN_S, MOTION_MARGIN_SHARE = 0.1, 0.1


def _active(t: np.ndarray, raw: np.ndarray, bias: np.ndarray) -> slice:
    """Find the samples of a motion window that turn, with margins.

    The still samples at its ends add only their noise to the integrated rotation. The margins
    cover the ramps under the threshold (a smooth move gains less than 1e-4 of its angle
    there), so nothing of the rotation is cut.
    """
    rate = np.linalg.norm(raw - bias, axis=1)
    edge = max(3, len(rate) // 10)
    ends = np.concatenate([rate[:edge], rate[-edge:]])
    noise = 1.4826 * float(stats.median(np.abs(ends - stats.median(ends))))
    turning = np.flatnonzero(rate > max(MOTION_THRESHOLD * rate.max(), 6 * noise))
    if len(turning) < 2:
        return slice(0, len(t))
    start, stop = t[turning[0]], t[turning[-1]]
    margin = max(MOTION_MARGIN_S, MOTION_MARGIN_SHARE * (stop - start))
    first = int(np.searchsorted(t, start - margin, side="left"))
    last = int(np.searchsorted(t, stop + margin, side="right"))
    return slice(first, max(last, first + 2))


#: Consecutive samples at exactly the extreme reading that make an axis saturated (noise
#: does not hold one value that long at the peak of a fast turn).
RAIL_SAMPLES = 3


def _longest_streak(mask: np.ndarray) -> int:
    """Count the longest streak of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((stops - starts).max()) if len(starts) else 0


def _extremes(raw: np.ndarray) -> np.ndarray:
    """Give per axis (3, 4) the lowest reading, its longest streak, the highest and its."""
    if not len(raw):
        return np.tile([math.inf, 0.0, -math.inf, 0.0], (3, 1))
    low, high = raw.min(axis=0), raw.max(axis=0)
    return np.array([[low[a], _longest_streak(raw[:, a] == low[a]),
                      high[a], _longest_streak(raw[:, a] == high[a])] for a in range(3)])


def _unit(v: np.ndarray) -> np.ndarray:
    unit: np.ndarray = v / np.linalg.norm(v)
    return unit


def _motion_windows(recording: Recording, windows: list[tuple[float, float]],
                    reduced: Reduced) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Yield the time, raw gyro and raw accel of the samples in each window, in order.

    Each as soon as the streamed recording has passed its end (windows sorted and disjoint):
    from the samples :func:`~fieldcal.pipeline.stream.reduce` kept when they cover the windows,
    else from a second read. Bursty stamps (several samples share one) are replaced by
    ``index / rate``: integration needs each sample's own time.
    """
    assert reduced.rate_hz is not None
    starts = np.array([w[0] for w in windows])
    ends = np.array([w[1] for w in windows])
    open_pieces: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    done, first_t, row = 0, math.nan, 0

    def joined(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts = open_pieces.pop(k, [])
        if not parts:
            return np.empty(0), np.empty((0, 3)), np.empty((0, 3))
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))

    # The samples kept in the first pass when they hold every window (timed already), else a
    # second read of the log.
    kept = reduced.kept is not None and reduced.kept.cover(windows)
    pieces: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]
    if reduced.kept is not None and kept:
        pieces = reduced.kept.take()
    else:
        pieces = ((c.t, c.triads["gyro"], c.triads["accel"]) for c in recording.chunks())
    for t, gyro_raw, acc in pieces:
        if not kept:
            if row == 0 and len(t):
                first_t = float(t[0])
            if reduced.uniform_time:
                t = first_t + (row + np.arange(len(t))) / reduced.rate_hz
            row += len(t)
        if not len(t):
            continue
        first = int(np.searchsorted(ends, t[0], side="left"))
        last = int(np.searchsorted(starts, t[-1], side="right"))
        for k in range(max(first, done), last):
            lo = int(np.searchsorted(t, starts[k], side="left"))
            hi = int(np.searchsorted(t, ends[k], side="right"))
            if hi > lo:
                open_pieces.setdefault(k, []).append((t[lo:hi], gyro_raw[lo:hi], acc[lo:hi]))
        while done < len(windows) and ends[done] < t[-1]:
            yield joined(done)
            done += 1
    while done < len(windows):
        yield joined(done)
        done += 1


def fit_gyro(run: GyroRun, *, force: bool = False, model: str = "auto",
             g_sensitivity: bool = True) -> GyroRun:
    """Fit the gyro matrix to the motions (or, on a rate table, the poses' rate-norm fit).

    Motions that cannot determine the matrix are refused unless ``force`` (with at least the
    minimum number of motions).

    Parameters
    ----------
    run : GyroRun
        From :func:`analyse_gyro`.
    force : bool
        Fit motions judged unable to determine the matrix.
    model : str
        'auto', the one ``gyro.select`` keeps (the full nine terms unless a motion would decide
        more than one of them and a reduced model's AICc on the motions is clearly lower), or one
        of ``gyro.GYRO_MODELS`` (``fieldcal report`` refits a file's own model).
    g_sensitivity : bool
        Try the g-sensitive bias (``gyro.select_g_sensitivity``), kept only where the holds and
        motions support it; False keeps the constant bias.

    Returns
    -------
    GyroRun
        A new run with its fit (raw units per rad/s, accelerometer platform frame).

    Raises
    ------
    InsufficientDataError
        Motions that cannot determine the gyro, or a fit that failed.
    InputError
        An unknown model, or a fitted scale that contradicts the stated unit.
    """
    from fieldcal import gyro  # noqa: PLC0415

    if model != "auto" and model not in gyro.GYRO_MODELS:
        raise InputError(f"Unknown gyro model {model!r}: give auto or one of "
                         f"{', '.join(gyro.GYRO_MODELS)}.")
    models = gyro.GYRO_MODELS if model == "auto" else (model,)
    if run.rate_table_rad_s is not None:
        return _fit_rate_table(run, run.rate_table_rad_s, force=force)
    seen = run.observability
    if not seen.ok and (not force or len(run.motions) < gyro.MIN_MOTIONS):
        advice = f" {' '.join(seen.advice)}" if seen.advice else ""
        remedy = (f" (or pass {option('force')})"
                  if len(run.motions) >= gyro.MIN_MOTIONS and math.isfinite(seen.condition)
                  else "")
        unused = ""
        if run.skipped:
            more = f"; and {len(run.skipped) - 1} more" if len(run.skipped) > 1 else ""
            unused = f" {len(run.skipped)} not used ({run.skipped[0]}{more})."
        raise InsufficientDataError(
            "The motions between the poses cannot determine the gyro: "
            + "; ".join(r.rstrip(".") for r in seen.reasons) + "." + unused + advice + remedy)
    try:
        choice = gyro.select(run.motions, run.bias.bias, models=models)
        fitted, bias = choice.fit, run.bias
        if run.latitude_deg is not None:
            # The vertical Earth rate in each pose, in raw units through the fitted gyro.
            kept = [(h, u) for h, u in zip(run.holds, run.ups, strict=True) if len(h)]
            bias = gyro.earth_rate_bias([h for h, _ in kept], np.array([u for _, u in kept]),
                                        run.latitude_deg,
                                        raw_per_rad_s=np.linalg.inv(fitted.correction))
            fitted = gyro.fit(run.motions, bias.bias, start=fitted.correction,
                              model=choice.model)
            # The model stays the one the still bias chose; its figures say so.
            choice = dataclasses.replace(
                choice, fit=fitted,
                criterion={**choice.criterion,
                           choice.model: gyro.information_criterion(fitted)},
                reason=f"{choice.reason}, chosen before the Earth rate left the bias")
    except InsufficientDataError as err:
        raise InsufficientDataError(f"The gyro fit failed: {err}") from err
    sensitivity = _g_sensitivity(run, fitted) if g_sensitivity else None
    means, variance, earth = _held(run, bias)
    plain = means - (bias.bias + earth)  # the holds about the fit without G, raw units
    before = plain @ fitted.correction.T
    if sensitivity is not None and sensitivity.chosen:
        with_g = sensitivity.with_g
        after = with_g.hold_residual_raw
        assert after.shape == means.shape  # the same holds, in the same order
        # The joint fit's 1σ come from its residuals, which hold the scatter: not scaled.
        scatter = gyro.hold_scatter(means, variance, means - after,
                                    terms=3 + gyro.G_TERMS[with_g.g_terms])
        fitted = with_g.fit
        bias = gyro.StillBias(bias=fitted.offset, sigma=with_g.bias_sigma,
                              n_samples=run.bias.n_samples)
    else:
        after = plain
        scatter = gyro.hold_scatter(means, variance, bias.bias + earth)
        if scatter.inflated:
            # The bias only: the matrix's 1σ are scaled by the motions' own residuals already,
            # which a wandering bias moves too (20 sessions, bench/gyro_gsens.py: 67 % of the
            # scale errors inside them as they are, 100 % scaled again; 62 % and 85 % on a
            # clean gyro whose Earth rate is not removed).
            bias = dataclasses.replace(bias, sigma=bias.sigma * scatter.birge_ratio)
    noise = np.sqrt(np.einsum("ij,pj->pi", fitted.correction**2, variance))
    residuals = HoldResiduals(before_deg_s=np.degrees(before),
                              after_deg_s=np.degrees(after @ fitted.correction.T),
                              noise_deg_s=np.degrees(noise))
    _check_unit(run.units, fitted.scale)
    if not fitted.converged:
        warnings.warn(FieldcalWarning("the gyro fit stopped before it converged; its result may "
                                      "be off"), stacklevel=2)
    return run._replace(fit=fitted, bias=bias, rate_norm=_rate_norm_prediction(run, fitted),
                        choice=choice, g_sensitivity=sensitivity, hold_scatter=scatter,
                        hold_residuals=residuals)


def _held(run: GyroRun, bias: gyro.StillBias | gyro.EarthRateBias
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the holds of two blocks or more as the constant-bias model judges them.

    Their means (P, 3), the variance of each mean from the holds' pooled noise (P, 3), raw
    units², and the vertical Earth rate the model reads in each where it was removed
    (``EarthRateBias.removed``, one row per non-empty hold; else zero), raw units: the holds
    the g-sensitive fit reads too, in the same order.
    """
    removed = getattr(bias, "removed", None)
    nonempty = [h for h in run.holds if len(h)]
    earth = np.zeros((len(nonempty), 3)) if removed is None else np.asarray(removed)
    held = [(h, e) for h, e in zip(nonempty, earth, strict=True) if len(h) >= 2]
    means = np.array([h.mean(axis=0) for h, _ in held]).reshape(-1, 3)
    # Block means of white noise: the variance of a hold's mean is theirs over their count,
    # pooled over the holds (one noise): each hold's own, from a dozen blocks, would raise χ²
    # by (n − 1)/(n − 3), 18 % for 14 blocks, and flag a clean gyro.
    squares = sum((np.sum((h - h.mean(axis=0)) ** 2, axis=0) for h, _ in held), np.zeros(3))
    pooled = squares / max(sum(len(h) - 1 for h, _ in held), 1)
    variance = np.array([pooled / len(h) for h, _ in held]).reshape(-1, 3)
    return means, variance, np.array([e for _, e in held]).reshape(-1, 3)


def _g_sensitivity(run: GyroRun, fitted: gyro.GyroFit) -> gyro.GSensitivityChoice | None:
    """Fit the g-sensitive gyro beside ``fitted`` and say whether the data support it.

    None when there are too few holds of two blocks or more, or when they cannot tell a
    g-sensitive bias from a constant one: the gyro is then today's.
    """
    from fieldcal import gyro  # noqa: PLC0415

    assert run.forces is not None
    kept = [(h.mean(axis=0), f) for h, f in zip(run.holds, run.forces, strict=True)
            if len(h) >= 2]
    if len(kept) < gyro.MIN_HOLDS:
        return None
    forces = np.array([f for _, f in kept])
    earth = (None if run.latitude_deg is None
             else gyro.vertical_earth_rate(forces, run.latitude_deg))
    holds = gyro.HoldMeans(gyro_raw=np.array([h for h, _ in kept]), force_m_s2=forces,
                           earth_rad_s=earth)
    try:
        return gyro.select_g_sensitivity(run.motions, holds, fitted)
    except (InsufficientDataError, FitError):
        return None


#: A physical gyro unit's fitted scale may differ from the nominal by this share (MEMS gyros
#: are within a few per cent); beyond it the unit is wrong.
UNIT_SCALE_TOLERANCE = 0.2


def _check_unit(raw_units: str, scale: np.ndarray) -> None:
    """Refuse a fitted scale (raw units per rad/s, (3,)) that contradicts a physical raw unit.

    The file would call the raw readings rad/s (deg/s) when they are not.
    """
    per_unit = units.GYRO_RAD_S_PER_UNIT.get(raw_units)
    if per_unit is None:
        return
    fitted = float(np.mean(np.abs(scale)))
    if abs(fitted * per_unit - 1) <= UNIT_SCALE_TOLERANCE:
        return
    matching = [name for name, factor in units.GYRO_RAD_S_PER_UNIT.items()
                if abs(fitted * factor - 1) <= UNIT_SCALE_TOLERANCE]
    unit = matching[0] if matching else "counts"
    raise InputError(f"The gyro was read as {raw_units}, but its motions give {fitted:.4g} raw "
                     f"units per rad/s ({raw_units} gives {1 / per_unit:.4g}), as {unit} would: "
                     f"check {option('gyro_units')}.")


def _fit_rate_table(run: GyroRun, rate_rad_s: float, *, force: bool) -> GyroRun:
    """Fit the pose means on a rate table by the rate norm.

    Refused, with the predicted scale 1σ, when their noise drowns the table's rate (unless
    ``force``).
    """
    from fieldcal import gyro  # noqa: PLC0415

    held = [(h, u) for h, u in zip(run.holds, run.ups, strict=True) if len(h) >= 2]
    if len(held) < 10:
        raise InsufficientDataError(
            f"The rate-table gyro calibration needs 10 static attitudes or more on the table, "
            f"got {len(held)}: mount the device in more attitudes.")
    means = np.array([h.mean(axis=0) for h, _ in held])
    # Block means of white noise: the variance of a pose's mean is theirs over their count.
    variance = np.array([np.var(h, axis=0, ddof=1) / len(h) for h, _ in held])
    per_unit = units.GYRO_RAD_S_PER_UNIT.get(run.units)
    reference = gyro.rate_table_reference(rate_rad_s, run.latitude_deg)
    # A unit-free sensitivity for counts: the means span the ellipsoid's diameter.
    nominal = (1.0 / per_unit if per_unit is not None
               else float(np.mean(np.ptp(means, axis=0))) / (2 * reference))
    table = gyro.fit_rate_table(means, variance, np.array([u for _, u in held]), rate_rad_s,
                                latitude_deg=run.latitude_deg, raw_per_rad_s=nominal,
                                force=force)
    _check_unit(run.units, table.scale)
    bias = gyro.StillBias(bias=table.offset, sigma=table.bias_sigma,
                          n_samples=run.bias.n_samples)
    return run._replace(table=table, bias=bias)


def _rate_norm_prediction(run: GyroRun, fitted: gyro.GyroFit) -> gyro.RatePrecision | None:
    """Predict the rate-norm method's precision on these poses, at the fitted sensitivity."""
    from fieldcal import gyro  # noqa: PLC0415

    held = [(h, u) for h, u in zip(run.holds, run.ups, strict=True) if len(h) >= 2]
    if len(held) < 10:
        return None
    # Block means of white noise: the variance of a pose's mean is theirs over their count.
    variance = np.array([np.var(h, axis=0, ddof=1) / len(h) for h, _ in held])
    scale = float(np.mean(np.abs(fitted.scale)))
    return gyro.predict_rate_norm(variance, np.array([u for _, u in held]),
                                  gyro.EARTH_RATE_RAD_S, raw_per_rad_s=scale)


def _g_record(run: GyroRun) -> GyroGSensitivity | None:
    """Return the chosen g-sensitivity as the result holds it, None where it was not chosen."""
    choice = run.g_sensitivity
    if choice is None or not choice.chosen:
        return None
    return GyroGSensitivity(matrix=choice.with_g.matrix, sigma=choice.with_g.sigma, chosen=True)


def gyro_result(run: GyroRun) -> GyroResult:
    """Turn a fitted gyro run into the gyroscope's result.

    Parameters
    ----------
    run : GyroRun
        From :func:`fit_gyro`.

    Returns
    -------
    GyroResult
        The correction (rad/s per raw unit, accelerometer platform frame), offset (raw units),
        their 1σ and the quality of the motions' (or the rate table's) fit.

    Raises
    ------
    ValueError
        The run has not been fitted.
    """
    table = run.table
    if table is not None:
        # No motions: the rotation block stays empty, the rate-norm fit judges the result.
        norm = table.norm_fit
        norm_error = ErrorSummary.of(norm.residual_rad_s)
        frame_error = ErrorSummary.of(np.degrees(table.frame_residual_rad))
        assert norm_error is not None and frame_error is not None and run.rate_table_rad_s
        quality = RateTableQuality(
            rate_deg_s=math.degrees(run.rate_table_rad_s),
            reference_rad_s=norm.reference_rate_rad_s, poses=len(norm.residual_rad_s),
            samples=sum(n for h, n in zip(run.holds, run.hold_samples, strict=True)
                        if len(h) >= 2),
            norm_error=norm_error,
            norm_error_cross_validated=ErrorSummary.of(norm.cross_validated_rad_s),
            frame_error_deg=frame_error, birge_ratio=norm.birge_ratio,
            inflated=norm.inflated, predicted_scale_sigma=norm.prediction.scale_sigma,
            noise_to_rate=norm.prediction.noise_to_rate)
        return GyroResult(
            correction=table.correction, offset=table.offset, units=run.units,
            scale=table.scale, scale_sigma=table.scale_sigma,
            misalignment=table.misalignment, misalignment_sigma=table.misalignment_sigma,
            bias_sigma=table.bias_sigma, correction_covariance=table.correction_covariance,
            rotation=RotationQuality(fitted=None, cross_validated=None, motions=0),
            rate_table=quality)
    fit = run.fit
    if fit is None:
        raise ValueError("The gyro run has not been fitted (fit_gyro).")
    return GyroResult(
        correction=fit.correction, offset=fit.offset, units=run.units,
        scale=fit.scale, scale_sigma=fit.scale_sigma, misalignment=fit.misalignment,
        misalignment_sigma=fit.misalignment_sigma, bias_sigma=run.bias.sigma,
        correction_covariance=fit.correction_covariance,
        rotation=RotationQuality(fitted=ErrorSummary.of(fit.residual_deg),
                                 cross_validated=ErrorSummary.of(fit.loo_residual_deg),
                                 motions=len(run.motions), skipped=len(run.skipped)),
        kind=fit.model, motion_residual_deg=fit.residual_deg, g_sensitivity=_g_record(run),
        holds=_holds_record(run), hold_residuals=run.hold_residuals,
        thermal=_thermal_terms(run, fit.offset))


def _holds_record(run: GyroRun) -> HoldsQuality | None:
    """Return the holds' scatter about the model as the result holds it (None: not judged)."""
    scatter = run.hold_scatter
    if scatter is None:
        return None
    chosen = run.g_sensitivity is not None and run.g_sensitivity.chosen
    return HoldsQuality(birge_ratio=scatter.birge_ratio, dof=scatter.dof,
                        bias_scaled=scatter.inflated and not chosen)


def _thermal_terms(run: GyroRun, offset: np.ndarray) -> ThermalTerms | None:
    """Return the gyro's temperature terms, None without (their modules only then)."""
    if run.thermal is None:
        return None
    from fieldcal.pipeline import thermal  # noqa: PLC0415 - only with a temperature

    return thermal.gyro_terms(run.thermal, offset)
