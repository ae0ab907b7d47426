"""What ``fieldcal noise`` and ``fieldcal diff`` write and print (docs/noise.md).

Renders what :mod:`fieldcal.noise` and :mod:`fieldcal.caldiff` computed: the noise file
(JSON), Kalibr's imu.yaml, the Allan-deviation page (matplotlib, imported on first use), the
summary lines, and the table of a comparison. Nothing is computed here.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fieldcal import __version__
from fieldcal.caldiff import SIGNIFICANT_SIGMA, Change, Comparison
from fieldcal.errors import InsufficientDataError
from fieldcal.noise import CONFIDENCE, FLICKER_FACTOR, NOT_MEASURED, Figure, SensorNoise

#: The noise file's layout version (docs/noise.md).
FORMAT_VERSION = 1
#: Figure kinds, in the order they are shown.
KIND_ORDER = ("white", "bias_instability", "random_walk")
_TITLES = {"white": "white noise N", "bias_instability": "bias instability B",
           "random_walk": "rate random walk K"}
AXES = ("x", "y", "z")


@dataclass(frozen=True, kw_only=True)
class NoiseRun:
    """Everything ``fieldcal noise`` measured on one record.

    Attributes
    ----------
    source : str
        The log's name.
    rate_hz : float
        Sample rate, Hz.
    samples : int
        Samples per axis.
    sensors : Mapping
        Triad -> its :class:`~fieldcal.noise.SensorNoise`.
    units_reason : Mapping
        Triad -> how its unit was found (stated, recognised, the calibration's).
    calibration : str or None
        The calibration file applied first (``--cal``).
    """

    source: str
    rate_hz: float
    samples: int
    sensors: Mapping[str, SensorNoise]
    units_reason: Mapping[str, str]
    calibration: str | None = None

    @property
    def duration_s(self) -> float:
        """Record length, s."""
        return self.samples / self.rate_hz


def _number(value: float) -> float | None:
    return None if not math.isfinite(value) else float(value)


def _figure(figure: Figure, noise: SensorNoise, unit: str) -> dict[str, Any]:
    tau = noise.curve.tau_s
    fit = [float(tau[figure.points[0]]), float(tau[figure.points[-1]])] if figure.points else None
    return {"value": _number(figure.value), "low": _number(figure.low),
            "high": _number(figure.high), "units": unit, "status": figure.status,
            "tau_s": _number(figure.tau_s), "fit_tau_s": fit, "edf": _number(figure.edf),
            "note": figure.note}


def _sensor(noise: SensorNoise, reason: str) -> dict[str, Any]:
    units = noise.units
    moved = noise.moved
    return {
        "units": {"samples": noise.unit, **units},
        "units_from": reason,
        "axes": {axis: {kind: _figure(getattr(figures, kind), noise, units[kind])
                        for kind in KIND_ORDER}
                 for axis, figures in zip(AXES, noise.axes, strict=True)},
        "motion": None if moved is None else {"axis": AXES[moved.axis], "tau_s": moved.tau_s,
                                               "ratio": moved.ratio},
        "allan": {"tau_s": noise.curve.tau_s.tolist(),
                  "clusters": noise.curve.clusters.tolist(),
                  "deviation": {axis: noise.curve.deviation[:, k].tolist()
                                for k, axis in enumerate(AXES)}},
    }


def document(run: NoiseRun, created: str) -> dict[str, Any]:
    """Return the noise file's document (docs/noise.md; noise-1.json)."""
    return {"fieldcal_noise": FORMAT_VERSION, "software": f"fieldcal {__version__}",
            "created": created, "source": run.source, "calibration": run.calibration,
            "rate_hz": run.rate_hz, "samples": run.samples, "duration_s": run.duration_s,
            "confidence": CONFIDENCE,
            "sensors": {name: _sensor(noise, run.units_reason[name])
                        for name, noise in run.sensors.items()}}


#: What Kalibr's IMU noise model page says of values measured at rest.
KALIBR_ADVICE = ("Kalibr's IMU noise model page advises inflating these values for real use: "
                 "they were measured at rest, without the vibration, temperature changes and "
                 "unmodelled errors of a moving platform.")


def _worst(noise: SensorNoise, kind: str) -> float:
    values = [getattr(axis, kind) for axis in noise.axes]
    if any(v.status == NOT_MEASURED for v in values):
        missing = next(v for v in values if v.status == NOT_MEASURED)
        raise InsufficientDataError(f"--kalibr needs the {noise.sensor}'s {_TITLES[kind]}: "
                                    f"{missing.note}.")
    return float(max(v.value for v in values))


def kalibr_yaml(run: NoiseRun, rostopic: str) -> str:
    """Write Kalibr's imu.yaml: the worst axis of each figure, in SI units.

    InsufficientDataError when the accelerometer or the gyro is missing, not in SI units, or
    lacks a figure.
    """
    for name, unit in (("accel", "m/s^2"), ("gyro", "rad/s")):
        if name not in run.sensors:
            raise InsufficientDataError(f"--kalibr needs an accelerometer and a gyro: "
                                        f"{run.source} has no {name}.")
        if run.sensors[name].unit != unit:
            raise InsufficientDataError(
                f"--kalibr needs the {name} in {unit}: its readings are "
                f"{run.sensors[name].unit}; state the unit (--{name}-units) or give --cal.")
    accel, gyro = run.sensors["accel"], run.sensors["gyro"]
    rows = [("accelerometer_noise_density", _worst(accel, "white"), "m/s^2/sqrt(Hz)"),
            ("accelerometer_random_walk", _worst(accel, "random_walk"), "m/s^3/sqrt(Hz)"),
            ("gyroscope_noise_density", _worst(gyro, "white"), "rad/s/sqrt(Hz)"),
            ("gyroscope_random_walk", _worst(gyro, "random_walk"), "rad/s^2/sqrt(Hz)")]
    lines = [f"# Kalibr IMU noise model, measured by fieldcal {__version__} from "
             f"{_yaml_comment(run.source)}",
             f"# ({run.duration_s / 3600:.2f} h at {run.rate_hz:.6g} Hz; overlapping Allan "
             "deviation, the worst axis of each figure).",
             *(f"# {line}" for line in _wrap(KALIBR_ADVICE, 96)), ""]
    lines += [f"{key}: {value:.6e}  # {unit}" for key, value, unit in rows]
    lines += [f"update_rate: {run.rate_hz:.6g}  # Hz", f"rostopic: {_yaml_string(rostopic)}", ""]
    return "\n".join(lines)


def _yaml_comment(text: str) -> str:
    return "".join(c if c.isprintable() else "?" for c in text)


def _yaml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{_yaml_comment(escaped)}"'


def _wrap(text: str, width: int) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return [*lines, line] if line else lines


def _shown(figure: Figure) -> str:
    if figure.status == NOT_MEASURED:
        return "not measured"
    text = f"{figure.value:.3g} [{figure.low:.3g}, {figure.high:.3g}]"
    return f"<= {text}" if figure.status != "measured" else text


def summary_lines(run: NoiseRun) -> list[str]:
    """Return what ``fieldcal noise`` prints: per sensor and axis, N, B and K, intervals."""
    lines = [f"log       {run.source}: {run.samples} samples at {run.rate_hz:.6g} Hz "
             f"({run.duration_s:.6g} s)"]
    if run.calibration:
        lines.append(f"applied   {run.calibration}")
    for name, noise in run.sensors.items():
        units = noise.units
        lines.append(f"{name:<9} ({run.units_reason[name]}) "
                     f"{CONFIDENCE:.1%} intervals")
        for kind in KIND_ORDER:
            values = "  ".join(f"{axis} {_shown(getattr(fig, kind))}"
                               for axis, fig in zip(AXES, noise.axes, strict=True))
            lines.append(f"  {_TITLES[kind]:<19} {units[kind]:<18} {values}")
        notes = {getattr(fig, kind).note for fig in noise.axes for kind in KIND_ORDER} - {""}
        lines += [f"  note: {note}" for note in sorted(notes)]
    return lines


def _plot(noise: SensorNoise) -> Any:
    from fieldcal import figures  # noqa: PLC0415 - matplotlib only for a page

    figures.matplotlib_module()
    from matplotlib.figure import Figure as MplFigure  # noqa: PLC0415

    fig = MplFigure(figsize=(figures.WIDTH_IN, 4.2), layout="constrained")
    ax = fig.subplots()
    curve, colours = noise.curve, ("#1f77b4", "#2ca02c", "#d62728")
    tau = curve.tau_s
    for k, (axis, colour) in enumerate(zip(AXES, colours, strict=True)):
        sigma = curve.deviation[:, k]
        spread = sigma / np.sqrt(np.maximum(2.0 * (curve.clusters - 1.0), 1.0))
        ax.errorbar(tau, sigma, yerr=spread, color=colour, marker="o", markersize=3,
                    linewidth=1.2, capsize=2, label=f"{axis}")
        fit = noise.axes[k]
        if fit.white.points:
            ax.plot(tau, fit.white.value / np.sqrt(tau), color=colour, linestyle="--",
                    linewidth=0.8)
        if fit.random_walk.points:
            ax.plot(tau, fit.random_walk.value * np.sqrt(tau / 3.0), color=colour,
                    linestyle=":", linewidth=0.8)
        if fit.bias_instability.points:
            ax.axhline(fit.bias_instability.value * FLICKER_FACTOR, color=colour, linestyle="-.",
                       linewidth=0.6)
    low = float(np.nanmin(curve.deviation)) / 3.0
    ax.set(xscale="log", yscale="log", xlabel="cluster time τ (s)",
           ylabel=f"Allan deviation ({noise.unit})", ylim=(low, None),
           title=f"{noise.sensor}: −½ slope (dashed) N, 0.664 B (dash-dot), +½ slope (dotted) K")
    ax.grid(True, which="both", linewidth=0.3)
    ax.legend(loc="best")
    return fig


def page(run: NoiseRun) -> str:
    """Return the self-contained HTML page: per sensor, the Allan plot and the figures."""
    from fieldcal import figures, htmlreport  # noqa: PLC0415 - the page only

    parts = [f"<h1>Noise of {html.escape(run.source)}</h1>",
             f"<p>{run.samples} samples at {run.rate_hz:.6g} Hz ({run.duration_s:.6g} s)"
             + (f", calibrated with {html.escape(run.calibration)}" if run.calibration else "")
             + f". Intervals cover {CONFIDENCE:.1%}.</p>"]
    for name, noise in run.sensors.items():
        rows = "".join(
            f"<tr><td>{_TITLES[kind]}</td><td>{html.escape(noise.units[kind])}</td>"
            + "".join(f"<td>{html.escape(_shown(getattr(fig, kind)))}</td>" for fig in noise.axes)
            + "</tr>" for kind in KIND_ORDER)
        notes = sorted({getattr(f, k).note for f in noise.axes for k in KIND_ORDER} - {""})
        parts += [f"<section><h2>{html.escape(name)}</h2>",
                  figures.svg(_plot(noise), f"allan-{name}"),
                  "<table><tr><th>figure</th><th>unit</th><th>x</th><th>y</th><th>z</th></tr>"
                  f"{rows}</table>",
                  *(f"<p class='note'>{html.escape(note)}</p>" for note in notes), "</section>"]
    return ("<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>\n"
            f"{htmlreport.MARK} {html.escape(__version__)}'>\n"
            f"<meta http-equiv='Content-Security-Policy' content=\"{htmlreport.POLICY}\">\n"
            f"<title>Noise of {html.escape(run.source)}</title>\n<style>{_CSS}</style>"
            f"</head>\n<body>\n{''.join(parts)}\n</body></html>\n")


_CSS = ("body { font-family: system-ui, sans-serif; max-width: 52rem; margin: auto; "
        "padding: 1rem; } table { border-collapse: collapse; } td, th { padding: 0.2rem "
        "0.6rem; border-bottom: 1px solid #ddd; text-align: left; } svg { max-width: 100%; "
        "height: auto; } .note { color: #555; }")


def _value(value: float, unit: str) -> str:
    return f"{value:+.6g} {unit}"


def _row(change: Change) -> str:
    ratio = change.in_sigma
    shown = "no σ" if math.isinf(ratio) else f"{ratio:+.2f}σ"
    mark = "  *" if change.significant else ""
    return (f"{change.sensor:<6} {change.parameter:<17} {change.a:>13.6g} {change.b:>13.6g} "
            f"{change.delta:>+13.4g} {change.sigma:>11.3g} {shown:>9}  {change.unit}{mark}")


def diff_lines(comparison: Comparison, a_name: str, b_name: str,
               *, every: bool = False) -> list[str]:
    """Return the comparison's table and its verdict.

    Every parameter with ``every``, else those that differ.
    """
    lines = [f"A         {a_name}", f"B         {b_name}",
             f"{'sensor':<6} {'parameter':<17} {'A':>13} {'B':>13} {'B - A':>13} "
             f"{'σ (A, B)':>11} {'change':>9}  unit"]
    shown: Sequence[Change] = (comparison.changes if every else
                               [c for c in comparison.changes if c.in_sigma != 0.0])
    lines += [_row(change) for change in shown]
    if not shown:
        lines.append("(every parameter is the same in A and B)")
    lines += [f"note: {note}" for note in comparison.notes]
    significant = comparison.significant
    if significant:
        named = ", ".join(f"{c.sensor} {c.parameter} {_value(c.delta, c.unit)} "
                          f"({'no σ' if math.isinf(c.in_sigma) else f'{c.in_sigma:+.1f}σ'})"
                          for c in significant)
        lines.append(f"verdict   changed: {len(significant)} of {len(comparison.changes)} "
                     f"parameters beyond {SIGNIFICANT_SIGMA:g}σ (* above): {named}")
    else:
        lines.append(f"verdict   no significant change: every parameter within "
                     f"{SIGNIFICANT_SIGMA:g}σ of A (σ = the two 1σ combined)")
    return lines
