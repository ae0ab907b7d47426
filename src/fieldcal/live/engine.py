"""The incremental engine of a live session: calibrate's own steps, fed as the rows arrive.

Rows go into the block reducer ``fieldcal calibrate`` streams a log through
(``static.BlockAccumulator``); a refresh runs its detector (``static.detect``) on the blocks so
far and the accelerometer's judgement and fit (``pipeline.analyse_accel``, ``fit_accel``) on
the poses, the magnetometer's fit (``pipeline.fit_mag``) on an evenly thinned set of its
samples, and the verdicts calibrate prints (``calibration.verdicts``). Memory grows with the
blocks only (a tenth of a second each, some 200 bytes), not with the samples.

This is a preview of the calibration: the file a session writes is made by calibrate's
offline path on the saved log (:mod:`fieldcal.live.session`), which also fits the gyro from
the motions between the poses.
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from typing import Any

import numpy as np

from fieldcal import coverage, pipeline, static
from fieldcal.calibration import verdicts
from fieldcal.cli_options import CLI_OPTIONS
from fieldcal.errors import FieldcalError, InputError, render
from fieldcal.model import ModelKind
from fieldcal.pipeline import stream

#: Seconds of stamps the block length is taken from before the first block is formed (the
#: offline path takes its first RATE_ROWS stamps; a session cannot wait that long).
RATE_WINDOW_S = 2.0
#: Most magnetometer samples kept for its live fit and the page's sphere.
MAG_KEPT = 2000
#: Longest stretch (s) looked back over for the current hold's duration.
HOLD_LOOKBACK_S = 600.0

#: Fewest seconds between fits of the magnetometer (some 0.1-0.3 s each on 2000 samples),
#: and how many times its cost it waits: a tenth of a core at most.
MAG_REFIT_S, REFIT_COST = 1.0, 9.0

LEVEL = {"good": "good", "marginal": "marginal", "insufficient": "poor"}


class Thinned:
    """An even subset of at most ``cap`` samples: every ``stride``-th, the stride doubling.

    The samples kept are the multiples of the stride, so the same ones survive however the
    stream was cut into batches.
    """

    def __init__(self, cap: int) -> None:
        self.cap, self.stride, self.seen = cap, 1, 0
        self.values = np.empty((0, 3))
        self.index = np.empty(0, dtype=np.int64)

    def feed(self, values: np.ndarray) -> None:
        """Add (n, 3) samples."""
        index = self.seen + np.arange(len(values))
        self.seen += len(values)
        keep = index % self.stride == 0
        self.values = np.concatenate([self.values, values[keep]])
        self.index = np.concatenate([self.index, index[keep]])
        while len(self.values) > self.cap:
            self.stride *= 2
            keep = self.index % self.stride == 0
            self.values, self.index = self.values[keep], self.index[keep]


class Engine:
    """Blocks, poses and previews of the fits of a stream of rows.

    Parameters
    ----------
    name : str
        The stream, for messages.
    triads : tuple of str
        The triads its rows hold.
    settings : static.DetectorSettings
        The detector's settings (calibrate's ``--window``, ``--min-pose``, ``--accel-noise``).
    gravity : float
        Local gravity, m/s².
    kind : ModelKind or None
        The accelerometer's model; None chooses it as calibrate does.
    field : pipeline.ReferenceField
        The magnetometer's reference field.
    units : dict
        Triad -> raw unit as stated ('auto' when not).
    """

    def __init__(self, name: str, triads: tuple[str, ...], *,
                 settings: static.DetectorSettings, gravity: float, kind: ModelKind | None,
                 field: pipeline.ReferenceField, units: dict[str, str]) -> None:
        self.name, self.triads, self.settings = name, triads, settings
        self.gravity, self.kind, self.field, self.units = gravity, kind, field, units
        self.primary = next((t for t in stream.DETECTED_ON if t in triads), None)
        if self.primary is None:
            raise InputError(f"{name} holds only a gyroscope: telling rest from motion needs "
                             "an accelerometer (ax, ay, az) or a magnetometer (mx, my, mz).")
        self.rate_hz: float | None = None
        self.bursty = False
        self.samples = 0
        self._waiting: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self._accumulator: static.BlockAccumulator | None = None
        self._mag = Thinned(MAG_KEPT) if "mag" in triads else None
        self._latest: dict[str, np.ndarray] = {}
        self._fitted_poses: tuple[tuple[float, float], ...] | None = None
        self._accel: dict[str, Any] | None = None
        self._mag_state: dict[str, Any] | None = None
        self._mag_seen, self._mag_at, self._mag_cost = -1, 0.0, 0.0
        self._mag_offset = np.zeros(3)
        #: Where the accelerometer's directions are taken from (its poses' centre), once known.
        self._accel_centre: coverage.Centre | None = None
        self.cost_s = 0.0  #: seconds the last refresh took
        # feed() runs in the session's loop, refresh() in its own thread: the blocks and the
        # kept samples are read under this lock, then fitted without it.
        self._lock = threading.Lock()

    def feed(self, t: np.ndarray, triads: dict[str, np.ndarray]) -> None:
        """Add rows: ``t`` (n,) seconds, each triad (n, 3) raw.

        Raises
        ------
        InputError
            The stamps are too slow for static detection (the message says how fast).
        """
        if not len(t):
            return
        with self._lock:
            self._take(t, triads)

    def _take(self, t: np.ndarray, triads: dict[str, np.ndarray]) -> None:
        self.samples += len(t)
        self._latest = {name: values[-1] for name, values in triads.items()}
        if self._mag is not None:
            self._mag.feed(triads["mag"])
        if self._accumulator is None:
            self._waiting.append((t, triads))
            stamps = np.concatenate([w[0] for w in self._waiting])
            if (stamps[-1] - stamps[0] < RATE_WINDOW_S or len(stamps) < 3) and len(
                    stamps) < stream.RATE_ROWS:
                return  # (stamps that do not advance are refused by the rate's estimate)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # bursts: the page says the rate
                rate, self.bursty = stream._rate_from_stamps(stamps, self.name)
            self.rate_hz = rate
            self._accumulator = static.BlockAccumulator(static.block_length(rate, self.settings))
            waiting, self._waiting = self._waiting, []
            for part_t, part in waiting:
                self._feed(part_t, part)
            return
        self._feed(t, triads)

    def _feed(self, t: np.ndarray, triads: dict[str, np.ndarray]) -> None:
        assert self._accumulator is not None and self.primary is not None
        self._accumulator.feed(t, triads[self.primary],
                               {name: v for name, v in triads.items() if name != self.primary})

    def refresh(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """Detect and fit the rows so far.

        Returns
        -------
        hold : dict
            ``hold`` ('steady', 'moving' or 'waiting') and ``hold_s`` (s steady).
        sensors : dict
            Per triad, the page's entry (``fieldcal.live`` state, docs/live.md).
        """
        started = time.perf_counter()
        hold: dict[str, Any] = {"hold": "waiting", "hold_s": 0.0}
        detection, reduced = None, None
        with self._lock:
            blocks = (self._accumulator.snapshot() if self._accumulator is not None
                      and self._accumulator.sample_count >= self._accumulator.length else None)
            mag = None if self._mag is None else (self._mag.values.copy(),
                                                  self._mag.index.copy(), self._mag.stride)
        if blocks is not None:
            reduced = stream.Reduced(blocks=blocks, rate_hz=self.rate_hz, source=self.name,
                                     gyro_units=self.units.get("gyro", "auto"),
                                     primary=self.primary or "accel", uniform_time=self.bursty)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    detection = static.detect(blocks, timed=True, rate_hz=self.rate_hz,
                                              settings=self.settings,
                                              gyro_units=reduced.gyro_units)
                except FieldcalError:
                    detection = None
            if detection is not None and math.isfinite(detection.threshold):
                hold = _hold(blocks, detection.threshold, self.settings)
        sensors: dict[str, Any] = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if "accel" in self.triads:
                sensors["accel"] = self._accel_entry(reduced, detection)
            if "gyro" in self.triads:
                sensors["gyro"] = self._gyro_entry(reduced, detection)
            if mag is not None:
                sensors["mag"] = self._mag_entry(*mag)
        current = self.currents()
        sensors = {name: {**entry, "current": current.get(name)}
                   for name, entry in sensors.items()}
        self.cost_s = time.perf_counter() - started
        return hold, sensors

    def _accel_entry(self, reduced: stream.Reduced | None,
                     detection: static.Detection | None) -> dict[str, Any]:
        poses = detection.poses if detection is not None else []
        spans = tuple((p.t_start, p.t_end) for p in poses)
        if reduced is None or detection is None or not poses:
            self._accel, self._accel_centre = None, None
            return _entry(0, [], None, None, "no pose held yet: hold the device still in an "
                          "orientation")
        if spans != self._fitted_poses or self._accel is None:
            self._fitted_poses = spans
            self._accel = self._fit_accel(reduced, detection)
            self._accel_centre = self._accel.pop("_centre")
        return self._accel

    def _fit_accel(self, reduced: stream.Reduced, detection: static.Detection) -> dict[str, Any]:
        """Judge and fit the poses as calibrate does; the page's entry."""
        try:
            run = pipeline.analyse_accel(reduced, detection, gravity=self.gravity,
                                         kind=self.kind, raw_units=self.units.get("accel", "auto"),
                                         settings=self.settings)
        except FieldcalError as err:
            words = render(str(err), CLI_OPTIONS)
            return {**_entry(len(detection.poses), [], None, None, words), "_centre": None}
        judged = run.coverage
        means = np.array([p.mean for p in run.poses])
        directions = judged.centre.directions(means)
        entry = _entry(len(run.poses), _shown(directions), None,
                       LEVEL[judged.verdict.value], "; ".join(judged.reasons) or
                       f"cond(H) = {judged.condition_number:.1f}")
        entry["next"] = _next_pose(judged.advice)
        entry["_centre"] = judged.centre
        try:
            fitted = pipeline.fit_accel(run, force=True)
            result = pipeline.accel_result(fitted)
        except FieldcalError as err:
            entry["coverage"]["words"] += f"; not fitted yet: {render(str(err), CLI_OPTIONS)}"
            return entry
        sigma = result.sigma
        model = result.model
        entry["parameters"] = [
            {"name": "bias", "value": model.bias.tolist(), "sigma": sigma[0:3].tolist(),
             "unit": run.scale.units},
            {"name": "scale", "value": model.scale.tolist(), "sigma": sigma[3:6].tolist(),
             "unit": f"m/s² per {run.scale.units}"},
            {"name": "angles", "value": [model.alpha, model.beta, model.gamma],
             "sigma": sigma[6:9].tolist(), "unit": "rad"}]
        before, after = result.quality.before, result.quality.residual
        if before is not None and after is not None:
            entry["norm_error"] = {"before": before.rms, "after": after.rms, "unit": "m/s²"}
        judged_verdict = verdicts.verdict(result)
        entry["verdict"] = {"level": judged_verdict.level, "words": judged_verdict.words}
        return entry

    def _gyro_entry(self, reduced: stream.Reduced | None,
                    detection: static.Detection | None) -> dict[str, Any]:
        words = ("the gyro is fitted from the turns between the poses when the calibration is "
                 "saved; here: its still level")
        if reduced is None or detection is None or not detection.poses:
            return _entry(0, [], None, None, words)
        blocks, gyro = reduced.blocks, reduced.blocks.means.get("gyro")
        entry = _entry(len(detection.poses), [], None, None, words)
        if gyro is not None:
            # Each pose's mean over the whole blocks inside it, from cumulative sums.
            first = np.searchsorted(blocks.start, [p.start for p in detection.poses])
            last = np.searchsorted(blocks.end, [p.end for p in detection.poses], side="right")
            n = blocks.n.astype(float)
            sums = np.concatenate([np.zeros((1, 3)), np.cumsum(gyro * n[:, None], axis=0)])
            counts = np.concatenate([[0.0], np.cumsum(n)])
            inside = counts[last] - counts[first]
            held = inside > 0
            levels = (sums[last] - sums[first])[held] / inside[held, None]
            if len(levels):
                sigma = (levels.std(axis=0, ddof=1) / math.sqrt(len(levels)) if len(levels) > 1
                         else np.full(3, math.nan))
                entry["parameters"] = [{"name": "still level", "value": levels.mean(0).tolist(),
                                        "sigma": sigma.tolist(),
                                        "unit": detection.gyro_units or "raw"}]
        return entry

    def _mag_entry(self, raw: np.ndarray, index: np.ndarray, stride: int) -> dict[str, Any]:
        now = time.monotonic()
        if self._mag_state is not None and (len(index) and index[-1] == self._mag_seen
                                            or now - self._mag_at
                                            < max(MAG_REFIT_S, REFIT_COST * self._mag_cost)):
            return self._mag_state
        self._mag_seen, self._mag_at = int(index[-1]) if len(index) else -1, now
        centre = 0.5 * (raw.min(axis=0) + raw.max(axis=0)) if len(raw) else np.zeros(3)
        entry = _entry(len(raw), _shown(_units(raw - centre)), None, None,
                       "turn the device through every direction")
        entry["poses"] = len(raw)
        if len(raw) >= 20:
            entry.update(self._fit_mag(raw, index, stride))
        self._mag_offset = np.array(entry.pop("_offset", centre))
        self._mag_state = entry
        self._mag_cost = time.monotonic() - now
        return entry

    def _fit_mag(self, raw: np.ndarray, index: np.ndarray, stride: int) -> dict[str, Any]:
        """Fit the kept samples as calibrate fits the magnetometer's; the entry's fields."""
        samples = pipeline.MagSamples(raw=raw, at=index.astype(float), thinned=stride,
                                      pair_up=None, pair_raw=None, rest_noise=None)
        run = pipeline.MagRun(samples=samples, field=self.field,
                              units=self.units.get("mag", "auto").replace("auto", "unknown"),
                              timed=True, source=self.name)
        try:
            fitted = pipeline.fit_mag(run, force=True)
            result = pipeline.mag_result(fitted)
        except FieldcalError as err:
            words = f"not fitted yet: {render(str(err), CLI_OPTIONS)}"
            return {"coverage": {"level": None, "words": words}}
        judged = fitted.coverage
        out: dict[str, Any] = {"_offset": result.offset}
        calibrated = result.apply(raw)
        out["directions"] = _shown(_units(calibrated))
        if judged is not None:
            out["coverage"] = {"level": LEVEL.get(judged.verdict), "words": judged.advice}
            gap = judged.gaps[0] if judged.gaps else None
            out["next"] = None if gap is None else {"words": judged.advice,
                                                    "direction": list(gap.direction)}
        out["parameters"] = [
            {"name": "hard iron", "value": result.offset.tolist(),
             "sigma": result.offset_sigma.tolist(), "unit": result.units},
            {"name": "soft iron", "value": result.correction.tolist(),
             "sigma": result.correction_sigma.tolist(), "unit": f"{result.calibrated_units} per "
             f"{result.units}"}]
        quality = result.quality
        if quality.before is not None:
            out["norm_error"] = {"before": 100 * quality.before, "after": 100 * quality.spread,
                                 "unit": "%"}
        judged_verdict = verdicts.verdict(result)
        out["verdict"] = {"level": judged_verdict.level, "words": judged_verdict.words}
        return out

    def currents(self) -> dict[str, list[float]]:
        """Give the latest reading's direction (unit, sensor frame) of the accel and mag.

        About the centre of the poses (accelerometer) or the hard iron (magnetometer) as last
        fitted; cheap, for every batch of rows.

        Returns
        -------
        dict
            Triad -> [x, y, z], for those read so far.
        """
        latest = self._latest
        out = {}
        if "accel" in latest:
            centre = self._accel_centre
            out["accel"] = (centre.directions(latest["accel"][None, :])[0] if centre is not None
                            else _units(latest["accel"][None, :])[0]).tolist()
        if "mag" in latest:
            out["mag"] = _units(latest["mag"] - self._mag_offset).tolist()
        return out


def _entry(poses: int, directions: list[list[float]], current: list[float] | None,
           level: str | None, words: str) -> dict[str, Any]:
    """Make a sensor's entry of the state, before any fit."""
    return {"poses": poses, "directions": directions, "current": current,
            "coverage": {"level": level, "words": words}, "next": None, "parameters": None,
            "norm_error": None, "verdict": None}


def _units(vectors: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length (a zero row stays zero)."""
    norm = np.linalg.norm(vectors, axis=-1, keepdims=True)
    return np.divide(vectors, norm, out=np.zeros_like(vectors, dtype=float), where=norm > 0)


def _shown(directions: np.ndarray) -> list[list[float]]:
    """Round unit directions for the page to 4 decimals (0.006°): most of the state's size."""
    return np.round(directions, 4).tolist()


def _next_pose(advice: list[str]) -> dict[str, Any] | None:
    """Give the first advised orientation, in words and as the direction gravity reads."""
    for line in advice:
        names = [name for name in coverage.CANONICAL
                 if line.startswith(coverage.ADVICE_PREFIX + name)]
        if names:
            name = max(names, key=len)
            return {"words": line, "direction": coverage.CANONICAL[name].tolist()}
    return None


def _hold(blocks: static.Blocks, threshold: float,
          settings: static.DetectorSettings) -> dict[str, Any]:
    """Whether the latest window is steady, and for how long (the detector's threshold)."""
    per_window = max(1, settings.blocks_per_window)
    span_s = float(blocks.t_end[-1] - blocks.t_start[0]) or 1.0
    lookback = int(min(len(blocks.n), max(per_window, HOLD_LOOKBACK_S / span_s * len(blocks.n))))
    n = blocks.n[-lookback:].astype(float)
    mean, m2 = blocks.mean[-lookback:], blocks.m2[-lookback:]
    if len(n) < per_window:
        return {"hold": "waiting", "hold_s": 0.0}
    reference = mean[-1]
    dev = mean - reference
    # Window sums from cumulative sums of count, sum and sum of squares (about one reading).
    c_n = np.concatenate([[0.0], np.cumsum(n)])
    c_s = np.concatenate([np.zeros((1, 3)), np.cumsum(n[:, None] * dev, axis=0)])
    c_q = np.concatenate([np.zeros((1, 3)), np.cumsum(m2 + n[:, None] * dev**2, axis=0)])
    w_n = c_n[per_window:] - c_n[:-per_window]
    w_s = c_s[per_window:] - c_s[:-per_window]
    w_q = c_q[per_window:] - c_q[:-per_window]
    variance = ((w_q - w_s**2 / w_n[:, None]) / np.maximum(w_n[:, None] - 1, 1)).sum(axis=1)
    still = variance <= threshold
    if not still[-1]:
        return {"hold": "moving", "hold_s": 0.0}
    moving = np.flatnonzero(~still)
    first = int(moving[-1]) + 1 if len(moving) else 0
    start = blocks.t_start[-lookback:][first]
    return {"hold": "steady", "hold_s": float(blocks.t_end[-1] - start)}
