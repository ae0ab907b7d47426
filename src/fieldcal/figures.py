"""Figures of a calibration: what the pipeline computed, drawn with matplotlib.

Pure functions: fitted runs (``fieldcal.pipeline``) and results (``fieldcal.calibration``) in,
a ``matplotlib.figure.Figure`` out. Nothing is fitted here; "after" figures apply the result
given (a calibration file's, for ``fieldcal report CAL.json LOG``) to the raw data of the run.
matplotlib is imported by :func:`matplotlib_module` on first use only (the ``report`` extra),
so that ``fieldcal calibrate`` without ``--report`` never loads it.
"""

from __future__ import annotations

import io
import re
import weakref
from types import ModuleType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from fieldcal.calibration import AccelResult, GyroResult, MagResult
from fieldcal.coverage import ADVICE_PREFIX, CANONICAL
from fieldcal.errors import InputError
from fieldcal.pipeline import AccelRun, GyroRun, MagRun, PointRun

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: Most points one scatter draws: beyond it every k-th is drawn (the page stays small; the
#: captions say so).
MAX_POINTS = 1500
#: Scatters of more points than this are embedded as an image inside their SVG figure.
DENSE_POINTS = 300
#: Most samples one line of the log over time draws.
MAX_LINE_POINTS = 3000
#: Most poses numbered on the log over time (beyond it the numbers overlap).
MAX_LABELS = 60

#: Colours: used (blue), before (grey), after (green), held out (orange), rejected (red).
USED, BEFORE, AFTER, HELD_OUT, REJECTED, DROPPED, MOTION = (
    "#1f77b4", "#7f7f7f", "#2ca02c", "#ff7f0e", "#d62728", "#e377c2", "#9467bd")
WIDTH_IN = 7.5


def matplotlib_module() -> ModuleType:
    """Matplotlib with the file-only Agg backend; InputError naming the extra when missing."""
    try:
        import matplotlib  # noqa: PLC0415 - only when a report or figure is asked for
    except ImportError as err:
        raise InputError("A report needs matplotlib, which is not installed: pip install "
                         "'fieldcal[report]'.") from err
    matplotlib.use("Agg")
    return matplotlib


class Margins(NamedTuple):
    """A figure's margins and the gaps between its axes, in inches.

    Each holds what is drawn there: a title or a figure legend (top), the x tick labels and
    label (bottom, and ``hgap`` when each row has its own). The left margin, and the gap
    between columns, are sized by :func:`_placed` to the widest y tick label, estimated from
    its text, plus ``overhead_pt`` (the y label, pads, ticks). Sized rather than solved:
    matplotlib's constrained layout, and the second draw ``savefig`` makes for it, were more
    than half of a report's drawing time (bench/results/report_phases.md). The numbers are
    what constrained layout chose for the figures of a typical log, so that the axes, and the
    ticks matplotlib picks for their lengths, stay as they were.
    """

    right: float = 0.06
    bottom: float = 0.48
    top: float = 0.08
    hgap: float = 0.13
    #: Points left of the widest y tick label: its pad and tick, the y label and its pad.
    overhead_pt: float = 24.3
    #: The y tick labels' font size, points.
    tick_pt: float = 10.0

    def grid(self, rows: int, cols: int, height_in: float, room_pt: float,
             reach_pt: float = 0.0, exponent: bool = False) -> dict[str, float]:
        """Return ``GridSpec``'s fractions for ``rows`` x ``cols`` axes on a figure this tall.

        ``room_pt`` is the widest y tick label's width, points; ``reach_pt`` how far an x
        tick label reaches right of the last column's axes, points; ``exponent``, whether a
        y axis shows its offset or exponent (``1e−6``) above it.
        """
        left = (self.overhead_pt + room_pt) / 72
        # Half a label at the axis' right end stands out of the axes: the right margin holds it.
        right = max(self.right, (reach_pt + 1.0) / 72)
        # The exponent stands above its axes (a pad, then the text): room above every row.
        above = (1.06 * self.tick_pt + 3.0) / 72 if exponent else 0.0
        top, hgap = max(self.top, above), max(self.hgap, above)
        # Between columns: the next column's y label and ticks, and constrained layout's pad.
        wgap = left + 3.3 / 72
        axes_w = (WIDTH_IN - left - right - (cols - 1) * wgap) / cols
        axes_h = (height_in - self.bottom - top - (rows - 1) * hgap) / rows
        return {"left": left / WIDTH_IN, "right": 1 - right / WIDTH_IN,
                "bottom": self.bottom / height_in, "top": 1 - top / height_in,
                "wspace": wgap / axes_w, "hspace": hgap / axes_h}


#: Axes stacked in one column, x labelled at the bottom only.
STACKED = Margins()
#: The sphere's 2 x 3 views: small labels, a title above each axes.
VIEWS = Margins(right=0.06, bottom=0.41, top=0.21, hgap=0.64, overhead_pt=22.6, tick_pt=6.94)
#: The log over time: its legend is the figure's, above the axes.
UNDER_LEGEND = Margins(top=0.46)
#: A map of the sphere (2:1): its title above, its legend below (no y tick labels).
MAP = Margins(right=0.1, bottom=0.32, top=0.4, overhead_pt=7.2)

#: The margins each figure was made with, for :func:`_placed`.
_MARGINS: weakref.WeakKeyDictionary[Any, Margins] = weakref.WeakKeyDictionary()
#: Widths of the characters of tick labels, ems of DejaVu Sans (matplotlib's default font);
#: any other counts as a digit's.
_EMS = {".": 0.318, ",": 0.318, "\u2212": 0.838, "-": 0.361, "+": 0.838, "e": 0.615,
        " ": 0.318}


def _figure(rows: int = 1, height_in: float = 3.0, margins: Margins = STACKED, *,
            ncols: int = 1, **subplots: Any) -> tuple[Figure, Any]:
    """Return a figure ``WIDTH_IN`` wide and its ``rows`` x ``ncols`` axes, ``margins`` about.

    The axes stand where matplotlib puts them by default until the figure function calls
    :func:`_placed`, once it has drawn into them.
    """
    matplotlib_module()
    from matplotlib.figure import Figure  # noqa: PLC0415

    fig = Figure(figsize=(WIDTH_IN, height_in))
    _MARGINS[fig] = margins
    return fig, fig.subplots(rows, ncols, **subplots)


def _placed(fig: Figure) -> Figure:
    """Size the figure's left margin (and gaps) to its widest y tick label; return the figure.

    Twice, as constrained layout does: the labels measured where matplotlib puts the axes by
    default, then where the first margins put them (their lengths choose the ticks); every
    artist must have been added.
    """
    margins = _MARGINS[fig]
    spec = fig.axes[0].get_subplotspec()
    assert spec is not None
    rows, cols = spec.get_gridspec().get_geometry()
    for _ in range(2):
        room_pt = max(_widest_y_label_pt(ax, margins.tick_pt) for ax in fig.axes)
        # Read after the y labels' texts: formatting them sets the formatters' exponents.
        exponent = any(ax.yaxis.get_major_formatter().get_offset() for ax in fig.axes)
        reach_pt = max(_x_label_reach_pt(ax, margins.tick_pt) for ax in fig.axes
                       if (place := ax.get_subplotspec()) is None or place.is_last_col())
        fig.subplots_adjust(**margins.grid(rows, cols, fig.get_figheight(), room_pt,
                                           reach_pt, exponent))
    return fig


def _label_pt(text: str, size_pt: float) -> float:
    """Estimate the width of a tick label's ``text`` at ``size_pt``, points."""
    return size_pt * sum(_EMS.get(c, 0.636) for c in text)


def _x_label_reach_pt(ax: Axes, size_pt: float) -> float:
    """Return how far ``ax``'s x tick labels reach right of its axes now, points (≥ 0).

    The labels are centred on their ticks: a tick at the axis' right end puts half its label
    beyond the axes. Estimated from their text, as :func:`_widest_y_label_pt`.
    """
    low, high, locations, texts = _shown_ticks(ax, ax.xaxis)
    if not locations or high <= low:
        return 0.0
    width_pt = ax.get_position().width * WIDTH_IN * 72
    return max([0.0] + [(v - low) / (high - low) * width_pt + 0.5 * _label_pt(text, size_pt)
                        - width_pt for v, text in zip(locations, texts, strict=True)])


def _widest_y_label_pt(ax: Axes, size_pt: float) -> float:
    """Return the width of the widest y tick label ``ax`` draws at its place now, points.

    Estimated from the labels' text (what the axis' locator and formatter give for its
    limits, the aspect applied), without drawing them.
    """
    texts = _shown_ticks(ax, ax.yaxis)[3]
    return max((_label_pt(text, size_pt) for text in texts), default=0.0)


def _shown_ticks(ax: Axes, axis: Any) -> tuple[float, float, list[float], list[str]]:
    """Return an axis' limits, its major ticks within them and their labels' text.

    ``axis`` is ``ax.xaxis`` or ``ax.yaxis``; ``ax``'s aspect is applied first, so the limits
    are those it is drawn with.
    """
    ax.apply_aspect()
    low, high = sorted(axis.get_view_interval())
    locations = [v for v in axis.get_majorticklocs() if low <= v <= high]
    texts = list(axis.get_major_formatter().format_ticks(locations)) if locations else []
    return low, high, locations, texts


def svg(fig: Figure, name: str) -> str:
    """Return the figure as an SVG element to inline in HTML (text as text, no XML prolog)."""
    matplotlib = matplotlib_module()
    buffer = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": name}):
        fig.savefig(buffer, format="svg", dpi=150, metadata={"Date": None})
    text = buffer.getvalue()
    # The RDF metadata says only "made by matplotlib": dropped with its namespace URIs.
    text = re.sub(r"\s*<metadata>.*?</metadata>", "", text, count=1, flags=re.S)
    return _own_ids(text[text.index("<svg"):], name)


def _own_ids(svg_text: str, prefix: str) -> str:
    """Give every id of an SVG, and every reference to one, a prefix.

    The SVG with every id, and every reference to one, prefixed by ``prefix``: matplotlib
    numbers its elements per figure (axes_1, ...), and ids must be unique on the page.
    """
    text = re.sub(r'\bid="([^"]+)"', lambda m: f'id="{prefix}-{m[1]}"', svg_text)
    return re.sub(r'(url\(#|href="#)([^")]+)', lambda m: f"{m[1]}{prefix}-{m[2]}", text)


def png(fig: Figure, dpi: int = 150) -> bytes:
    """Return the figure as PNG bytes (for ``--figures DIR``), marked as fieldcal's."""
    matplotlib_module()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, metadata={"Software": "fieldcal"})
    return buffer.getvalue()


def _dense(count: int) -> bool:
    """Markers this many are drawn as one embedded image in the SVG (the page stays small)."""
    return count > DENSE_POINTS


#: The series each figure thinned: (drawn, of, every k-th), for its caption.
_SAMPLED: weakref.WeakKeyDictionary[Any, list[tuple[int, int, int]]] = \
    weakref.WeakKeyDictionary()


def _thin(count: int, limit: int = MAX_POINTS, figure: Figure | None = None) -> slice:
    """Every k-th of ``count`` items, at most about ``limit`` of them.

    With ``figure``, a thinned series is recorded for :func:`sampled` (its caption says so).
    """
    step = max(1, -(-count // limit))
    if figure is not None and step > 1:
        _SAMPLED.setdefault(figure, []).append((len(range(0, count, step)), count, step))
    return slice(None, None, step)


def sampled(figure: Figure) -> list[tuple[int, int, int]]:
    """Return what ``figure`` drew of its thinned series: (drawn, of, every k-th), each once."""
    return list(dict.fromkeys(_SAMPLED.get(figure, [])))


# -- norm error per pose (the seed paper's Fig. 3) ----------------------------------------------
def accel_norm_errors(run: AccelRun | PointRun, result: AccelResult) -> Figure:
    """Norm error of every pose (or row) before and after calibration, and held out.

    Top: before (the raw reading at the unit's nominal scale), when the raw unit has one.
    Bottom: after (``result`` applied to the pose means) and cross-validated (each pose
    predicted by the run's fit without it), m/s², on their own scale.
    """
    means, index, rejected, held_out, noun = _accel_points(run)
    after = np.linalg.norm(result.apply(means), axis=1) - result.reference_norm
    before = run.before
    fig, (top, bottom) = _figure(2, 4.2, sharex=True)
    shown = _thin(len(index), MAX_LINE_POINTS, fig)
    dense = _dense(len(index[shown]))
    style = "o-" if len(index) <= 200 else "."
    if before is not None:
        top.plot(index[shown], before[shown], style, color=BEFORE, ms=3, lw=0.8,
                 label="before", rasterized=dense)
        top.axhline(0, color="black", lw=0.6)
        top.set_ylabel("before [m/s²]")
        top.legend(loc="best", fontsize="small")
    else:
        why = run.scale.before_unavailable or "the raw unit has no nominal scale"
        top.text(0.5, 0.5, f"no 'before' figure: {why}", ha="center", va="center", wrap=True,
                 transform=top.transAxes, fontsize="small")
        top.set_yticks([])
    if held_out is not None and np.isfinite(held_out).any():
        bottom.plot(index[shown], held_out[shown], style, color=HELD_OUT, ms=3, lw=0.8,
                    mfc="none", label="cross-validated (held out)", rasterized=dense)
    bottom.plot(index[shown], after[shown], style, color=AFTER, ms=3 if dense else 3.5, lw=0.8,
                label="after", rasterized=dense)
    if rejected is not None and len(rejected[0]):
        rows, values = rejected
        bottom.plot(rows, np.linalg.norm(result.apply(values), axis=1) - result.reference_norm,
                    "x", color=REJECTED, ms=4, label="rejected")
    bottom.axhline(0, color="black", lw=0.6)
    bottom.set_ylabel("after [m/s²]")
    bottom.set_xlabel(noun)
    bottom.legend(loc="best", fontsize="small", ncol=3)
    return _placed(fig)


def _accel_points(run: AccelRun | PointRun) -> tuple[np.ndarray, np.ndarray,
                                                     tuple[np.ndarray, np.ndarray] | None,
                                                     np.ndarray | None, str]:
    """Return what the accelerometer figures draw of a run.

    Fitted observations (raw, (N, 3)), their index, the rejected rows (index, raw), the
    held-out norm errors, and what the index counts.
    """
    if isinstance(run, PointRun):
        fit = run.fit
        samples = run.samples
        kept = np.ones(len(samples), bool) if fit is None else fit.kept
        index = np.flatnonzero(kept)
        cv = None if fit is None or fit.cross_validated is None else fit.cross_validated[kept]
        rejected = np.flatnonzero(~kept)
        return samples[kept], index, (rejected, samples[rejected]), cv, "row of the point set"
    means = np.array([p.mean for p in run.poses])
    cal = run.calibration
    return (means, np.arange(len(means)), None,
            None if cal is None else cal.cross_validated, "pose (in the order held)")


# -- points on the sphere ----------------------------------------------------------------------
_VIEWS = ((0, 1), (0, 2), (1, 2))


def accel_sphere(run: AccelRun | PointRun, result: AccelResult) -> Figure:
    """Draw the pose means in three orthogonal views, raw and calibrated.

    The pose means in three orthogonal views: raw with the fitted ellipsoid's outline,
    calibrated with the sphere of radius gravity.
    """
    means, _, rejected, _, _ = _accel_points(run)
    raw_rejected = rejected[1] if rejected is not None else np.empty((0, 3))
    if isinstance(run, AccelRun) and run.detection.rejected:
        raw_rejected = np.array([r.mean for r in run.detection.rejected])
    return _sphere_views(means, raw_rejected, result.matrix, result.offset,
                         result.reference_norm, _unit(result.units), "m/s²")


def mag_sphere(run: MagRun, result: MagResult) -> Figure:
    """Draw the magnetometer's samples in three orthogonal views, raw and calibrated.

    The magnetometer's samples in three orthogonal views, raw with the fitted ellipsoid's
    outline and calibrated with the reference sphere.
    """
    assert run.fit is not None
    raw = run.samples.raw
    return _sphere_views(raw[run.fit.kept], raw[~run.fit.kept], result.matrix, result.offset,
                         result.reference_norm, "raw" if result.units == "unknown"
                         else result.units, _field_unit(result))


def _unit(name: str) -> str:
    """Write a unit as people write it."""
    return name.replace("^2", "²")


def _field_unit(result: MagResult) -> str:
    return "unit field" if result.calibrated_units == "1" else "µT"


def _sphere_views(raw: np.ndarray, raw_rejected: np.ndarray, matrix: np.ndarray,
                  offset: np.ndarray, radius: float, raw_unit: str, unit: str) -> Figure:
    fig, axes = _figure(2, 5.4, VIEWS, ncols=3)
    distortion = np.linalg.inv(matrix) * radius  # raw = b + D u on the fitted ellipsoid
    shown = raw[_thin(len(raw), MAX_POINTS, fig)]
    calibrated = (shown - offset) @ matrix.T
    angle = np.linspace(0, 2 * np.pi, 181)
    circle = np.stack([np.cos(angle), np.sin(angle)])
    for column, (i, j) in enumerate(_VIEWS):
        before, after = axes[0, column], axes[1, column]
        # The outline of an ellipsoid b + D u, |u| = 1, seen along the third axis: the
        # ellipse with shape P D Dᵀ Pᵀ.
        rows = distortion[[i, j]]
        values, vectors = np.linalg.eigh(rows @ rows.T)
        outline = vectors @ (np.sqrt(np.clip(values, 0, None))[:, None] * circle)
        before.plot(offset[i] + outline[0], offset[j] + outline[1], color=AFTER, lw=1,
                    label="fitted ellipsoid")
        before.plot(shown[:, i], shown[:, j], ".", color=USED, ms=3, label="used",
                    rasterized=_dense(len(shown)))
        if len(raw_rejected):
            before.plot(raw_rejected[:, i], raw_rejected[:, j], "x", color=REJECTED, ms=4,
                        label="rejected")
        after.plot(radius * circle[0], radius * circle[1], color=AFTER, lw=1,
                   label="reference sphere")
        after.plot(calibrated[:, i], calibrated[:, j], ".", color=USED, ms=3,
                   rasterized=_dense(len(calibrated)))
        for ax, label in ((before, raw_unit), (after, unit)):
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel(f"{'xyz'[i]} [{label}]", fontsize="small")
            ax.set_ylabel(f"{'xyz'[j]} [{label}]", fontsize="small")
            ax.tick_params(labelsize="x-small")
        # y given: matplotlib then leaves the title where it is, rather than measuring the
        # axis on every draw to lift it above top tick labels (these axes have none).
        before.set_title(f"raw, {'xyz'[i]}-{'xyz'[j]}", fontsize="small", y=1.0)
        after.set_title(f"calibrated, {'xyz'[i]}-{'xyz'[j]}", fontsize="small", y=1.0)
    axes[0, 0].legend(fontsize="x-small", loc="best")
    return _placed(fig)


# -- coverage on the sphere --------------------------------------------------------------------
def accel_coverage(run: AccelRun | PointRun) -> Figure:
    """Directions held (about the fitted centre, sensor axes), rejected, and advised."""
    cov = run.coverage
    means, _, rejected, _, _ = _accel_points(run)
    held = cov.centre.directions(means)
    unused = (np.array([r.mean for r in run.detection.rejected])
              if isinstance(run, AccelRun) and run.detection.rejected
              else rejected[1] if rejected is not None else np.empty((0, 3)))
    advised = {}
    for line in cov.advice:
        name = line.removeprefix(ADVICE_PREFIX)
        key = next((k for k in CANONICAL if name.startswith(k)), None)
        if key is not None:
            advised[_short(key)] = CANONICAL[key]
    return _sphere_map(held, cov.centre.directions(unused) if len(unused) else unused,
                       advised, "the device's 'up' (gravity reading) in its own axes",
                       "rows" if isinstance(run, PointRun) else "poses held",
                       "add poses here")


def mag_coverage(run: MagRun) -> Figure:
    """Calibrated field directions (sensor axes) and the gaps the coverage found."""
    assert run.fit is not None and run.coverage is not None
    kept = run.samples.raw[run.fit.kept]
    directions = run.fit.apply(kept)
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    gaps = {gap.name: np.array(gap.direction) for gap in run.coverage.gaps}
    return _sphere_map(directions, np.empty((0, 3)), gaps,
                       "the field's direction in the sensor's axes", "samples",
                       "no samples here")


def _short(name: str) -> str:
    return name.removeprefix("corner ").removesuffix(" up")


def _lon_lat(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = np.asarray(u, dtype=float).reshape(-1, 3)
    u = u / np.maximum(np.linalg.norm(u, axis=1), 1e-300)[:, None]
    return np.arctan2(u[:, 1], u[:, 0]), np.arcsin(np.clip(u[:, 2], -1, 1))


def _sphere_map(held: np.ndarray, unused: np.ndarray, advised: dict[str, np.ndarray],
                what: str, held_label: str, advised_label: str) -> Figure:
    fig, ax = _figure(1, 4.2, MAP, subplot_kw={"projection": "mollweide"})
    ax.grid(True, lw=0.4, alpha=0.6)
    for name, u in CANONICAL.items():
        lon, lat = _lon_lat(u)
        ax.plot(lon, lat, "+", color="#999999", ms=6)
        ax.annotate(_short(name), (lon[0], lat[0]), fontsize=6, color="#666666",
                    xytext=(3, 3), textcoords="offset points")
    lon, lat = _lon_lat(held[_thin(len(held), MAX_POINTS, fig)])
    ax.plot(lon, lat, ".", color=USED, ms=5, label=held_label, rasterized=_dense(len(lon)))
    if len(unused):
        lon, lat = _lon_lat(unused)
        ax.plot(lon, lat, "x", color=REJECTED, ms=6, label="rejected")
    for index, (name, u) in enumerate(advised.items()):
        lon, lat = _lon_lat(u)
        ax.plot(lon, lat, "o", ms=14, mfc="none", mec=HELD_OUT, mew=2,
                label=advised_label if index == 0 else None)
        ax.annotate(name, (lon[0], lat[0]), fontsize=8, color=HELD_OUT, weight="bold",
                    xytext=(8, -10), textcoords="offset points")
    ax.set_xticks(np.radians(np.arange(-150, 181, 30)))
    ax.set_xticklabels([])
    ax.set_yticks(np.radians([-60, -30, 0, 30, 60]))
    ax.set_yticklabels([])
    # Padded: the +Z cross's name stands above the map's top (y: as in _sphere_views).
    ax.set_title(f"{what}; top of the map: +Z, bottom: -Z", fontsize="small", pad=12, y=1.0)
    # In the figure's corner, below the map (in MAP's bottom margin).
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 0.0), bbox_transform=fig.transFigure,
              fontsize="x-small", ncol=3)
    return _placed(fig)


# -- the log over time -------------------------------------------------------------------------
def accel_timeline(run: AccelRun, gyro_run: GyroRun | None = None) -> Figure:
    """Draw the raw accelerometer over the log, with the poses used and rejected.

    The raw accelerometer over the log (block means), with the poses used (numbered as in
    the norm-error figure), the intervals rejected (R1, R2, ... as in the table), the poses
    the robust step dropped (D1, ...), and the gyro's motions.
    """
    assert run.reduced is not None
    blocks = run.reduced.blocks
    t = 0.5 * (blocks.t_start + blocks.t_end)
    fig, ax = _figure(1, 3.4, UNDER_LEGEND)
    step = _thin(len(t), MAX_LINE_POINTS, fig)
    for axis in range(3):
        ax.plot(t[step], blocks.mean[step, axis], lw=0.7, color=("#1f77b4", "#2ca02c",
                                                                  "#9467bd")[axis],
                label=f"{'xyz'[axis]} [{_unit(run.units)}]")
    top = float(np.max(blocks.mean)) if len(blocks.mean) else 1.0
    for index, pose in enumerate(run.poses):
        for start, end in pose.spans or ((pose.t_start, pose.t_end),):
            ax.axvspan(start, end, color=USED, alpha=0.15, lw=0)
        if len(run.poses) <= MAX_LABELS:
            ax.text(0.5 * (pose.t_start + pose.t_end), top, str(index), fontsize=5,
                    ha="center", va="bottom")
    for index, rejection in enumerate(run.detection.rejected, start=1):
        ax.axvspan(rejection.t_start, rejection.t_end, color=REJECTED, alpha=0.3, lw=0)
        ax.text(0.5 * (rejection.t_start + rejection.t_end), top, f"R{index}", fontsize=5,
                ha="center", va="top", color=REJECTED)
    for index, dropped in enumerate(run.dropped, start=1):
        ax.axvspan(dropped.pose.t_start, dropped.pose.t_end, color=DROPPED, alpha=0.5, lw=0)
        ax.text(0.5 * (dropped.pose.t_start + dropped.pose.t_end), top, f"D{index}",
                fontsize=5, ha="center", va="top", color=DROPPED)
    if gyro_run is not None:
        for motion in gyro_run.motions:
            ax.axvspan(float(motion.t_s[0]), float(motion.t_s[-1]), ymax=0.06, color=MOTION,
                       lw=0)
    from matplotlib.patches import Patch  # noqa: PLC0415

    handles, _ = ax.get_legend_handles_labels()
    handles += [Patch(color=USED, alpha=0.3, label="pose used"),
                Patch(color=REJECTED, alpha=0.4, label="rejected")]
    if run.dropped:
        handles.append(Patch(color=DROPPED, alpha=0.5, label="dropped (outlier)"))
    if gyro_run is not None and gyro_run.motions:
        handles.append(Patch(color=MOTION, label="gyro motion"))
    fig.legend(handles=handles, fontsize="x-small", ncol=4, loc="upper center")
    ax.set_xlabel("time [s]" if run.detection.timed else "sample")
    ax.set_ylabel(f"raw accel [{_unit(run.units)}]")
    return _placed(fig)


# -- the gyroscope -----------------------------------------------------------------------------
def gyro_residuals(run: GyroRun, result: GyroResult) -> Figure:
    """Draw the gyro's residual per motion (or per attitude on a rate table).

    Per motion: the angle between the measured and the predicted 'up' after it, through
    ``result`` (``motion_residual_deg``: the result the run's fit made) and left out of the
    run's fit (rate table: the run's rate norm error per pose, fitted and left out).
    """
    fig, ax = _figure(1, 3.0)
    if run.table is not None:
        norm_fit = run.table.norm_fit
        fitted, held = norm_fit.residual_rad_s, norm_fit.cross_validated_rad_s
        unit, noun = "rate norm error [rad/s]", "pose on the rate table"
    else:
        assert run.fit is not None and len(result.motion_residual_deg) == len(run.motions)
        fitted = result.motion_residual_deg
        held = run.fit.loo_residual_deg
        unit, noun = "rotation residual [°]", "motion (in the order made)"
    index = np.arange(len(fitted))
    ax.bar(index - 0.2, fitted, 0.4, color=AFTER, label="fitted")
    if held is not None:
        ax.bar(index + 0.2, held, 0.4, color=HELD_OUT, label="left out of the fit")
    ax.axhline(0, color="black", lw=0.6)
    ax.set_xlabel(noun)
    ax.set_ylabel(unit)
    ax.legend(fontsize="small")
    return _placed(fig)


def gyro_holds(result: GyroResult) -> Figure:
    """Draw each static hold's gyro mean about the fit, before and after G, per axis.

    What ``result.hold_residuals`` holds (the fit's own figures, nothing recomputed), °/s in
    the calibrated frame: before, through the fit without G; after, through the result's
    model (with ``G f`` taken off where G was chosen, else the same); and a band of ±1σ of a
    hold's mean from its noise.
    """
    residuals = result.hold_residuals
    assert residuals is not None and len(residuals.before_deg_s)
    chosen = result.g_sensitivity is not None and result.g_sensitivity.chosen
    fig, axes = _figure(3, 5.4, sharex=True)
    shown = _thin(len(residuals.before_deg_s), MAX_LINE_POINTS)
    index = np.arange(len(residuals.before_deg_s))[shown]
    dense = _dense(len(index))
    marker = "o" if len(index) <= 200 else "."
    for axis, ax in enumerate(axes):
        noise = residuals.noise_deg_s[shown, axis]
        ax.fill_between(index, -noise, noise, step="mid", color=AFTER, alpha=0.2, lw=0,
                        label="±1σ of a hold's mean (its noise)")
        ax.plot(index, residuals.before_deg_s[shown, axis], marker, color=BEFORE, ms=4,
                mfc="none", label="before: the fit without G" if chosen
                else "the fit (G not chosen: before = after)", rasterized=dense)
        if chosen:
            ax.plot(index, residuals.after_deg_s[shown, axis], marker, color=AFTER, ms=3,
                    label="after: with G f taken off", rasterized=dense)
        ax.axhline(0, color="black", lw=0.6)
        ax.set_ylabel(f"{'xyz'[axis]} [°/s]")
    axes[-1].set_xlabel("hold (in the order held)")
    axes[0].legend(fontsize="x-small", ncol=3, loc="best")
    return _placed(fig)


# -- the magnetometer --------------------------------------------------------------------------
def mag_norms(run: MagRun, result: MagResult) -> Figure:
    """Draw the field norm over the log, before and after calibration.

    The field norm over the log, relative to its mean before calibration and to the
    reference after (``result`` applied), %; dropped spans shaded.
    """
    assert run.fit is not None
    samples = run.samples
    raw, at, kept = samples.raw, samples.at, run.fit.kept
    centre = raw[kept].mean(axis=0)
    radius = np.linalg.norm(raw - centre, axis=1)
    before = 100 * (radius / np.mean(radius[kept]) - 1)
    after = 100 * (np.linalg.norm(result.apply(raw), axis=1) / result.reference_norm - 1)
    order = np.argsort(at, kind="stable")
    fig, (top, bottom) = _figure(2, 4.0, sharex=True)
    shown = order[_thin(len(order), MAX_LINE_POINTS, fig)]
    top.plot(at[shown], before[shown], ".", color=BEFORE, ms=2, rasterized=_dense(len(shown)))
    top.set_ylabel("before [%]")
    bottom.plot(at[shown], after[shown], ".", color=AFTER, ms=2,
                rasterized=_dense(len(shown)))
    bottom.set_ylabel("after [%]")
    for ax in (top, bottom):
        ax.axhline(0, color="black", lw=0.6)
        for dropped in run.fit.dropped:
            ax.axvspan(float(at[dropped.start]), float(at[dropped.stop - 1]), color=DROPPED,
                       alpha=0.4, lw=0)
    bottom.set_ylim(*_robust_limits(after[kept]))
    bottom.set_xlabel("time [s]" if run.timed else "sample")
    return _placed(fig)


def _robust_limits(values: np.ndarray) -> tuple[float, float]:
    """Limits that show the bulk of the values (outliers dropped from the fit run off)."""
    low, high = np.percentile(values, [0.5, 99.5]) if len(values) else (-1.0, 1.0)
    pad = 0.2 * max(high - low, 1e-9)
    return float(low - pad), float(high + pad)


def mag_dip(run: MagRun) -> Figure | None:
    """Draw the dip angle at every accel–mag pair that fixed the alignment (None without one)."""
    alignment = run.alignment
    if alignment is None:
        return None
    dips = alignment.dip_deg + alignment.residuals_deg
    fig, ax = _figure(1, 2.8)
    index = np.arange(len(dips))[_thin(len(dips), MAX_LINE_POINTS, fig)]
    ax.axhspan(alignment.dip_deg - alignment.dip_scatter_deg,
               alignment.dip_deg + alignment.dip_scatter_deg, color=AFTER, alpha=0.2, lw=0,
               label="mean ± scatter")
    ax.axhline(alignment.dip_deg, color=AFTER, lw=1)
    ax.plot(index, dips[index], "o" if len(index) <= 200 else ".", color=USED, ms=3,
            label="each pair", rasterized=_dense(len(index)))
    ax.set_xlabel("accel–mag pair (a hold)")
    ax.set_ylabel("dip angle [°]")
    ax.legend(fontsize="small")
    return _placed(fig)
