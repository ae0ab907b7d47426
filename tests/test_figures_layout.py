"""The report's figures keep every text they draw inside the figure and off the other axes.

The margins are sized, not solved (fieldcal.figures.Margins): these are the logs whose
labels are unusual — an exponent above the axis (values of 1e-6), five-digit counts at the
right end of an axis.
"""

from __future__ import annotations

import pytest

from fieldcal import figures
from fieldcal.cli import run

pytest.importorskip("matplotlib")

#: Logs whose tick labels are unusual, simulated small (the tests stay fast).
LOGS = {
    # The norm errors after are of 1e-6 m/s²: the y axis shows its exponent above it.
    "tiny errors": ["--points", "300", "--no-gyro", "--units", "g", "--noise", "1e-6"],
    # Raw mag counts in the tens of thousands: the last x tick label at the right end.
    "mag counts": ["--mag", "--no-accel", "--no-gyro", "--tumble", "--rate", "50",
                   "--mag-units", "counts", "--mag-offset", "32768", "--mag-counts-per-ut",
                   "300"],
}


def _drawn_texts(fig) -> tuple[list, object]:
    """The texts a draw of ``fig`` puts on the canvas (tick labels only where drawn)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415

    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    ticks = {id(label) for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
             for tick in axis.get_major_ticks() + axis.get_minor_ticks()
             for label in (tick.label1, tick.label2)}
    texts = [t for t in fig.findobj(lambda a: hasattr(a, "get_text")) if id(t) not in ticks]
    texts += [tick.label1 for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
              for tick in axis._update_ticks()]
    return [t for t in texts if t.get_visible() and t.get_text().strip()], renderer


@pytest.mark.parametrize("kind", list(LOGS))
def test_every_text_stays_in_the_figure_and_off_the_other_axes(kind, tmp_path, monkeypatch):
    wrong: list[str] = []
    drawn: list[str] = []
    svg = figures.svg

    def checked(fig, name):
        texts, renderer = _drawn_texts(fig)
        width, height = fig.bbox.width, fig.bbox.height
        for t in texts:
            box = t.get_window_extent(renderer)
            if box.x0 < -0.5 or box.y0 < -0.5 or box.x1 > width + 0.5 or box.y1 > height + 0.5:
                wrong.append(f"{name}: {t.get_text()!r} outside the figure: {box}")
        for ax in fig.axes:
            offset = ax.yaxis.get_offset_text()
            if not offset.get_text():
                continue
            box = offset.get_window_extent(renderer)
            for other in fig.axes:
                if other is not ax and box.overlaps(other.get_window_extent(renderer)):
                    wrong.append(f"{name}: {offset.get_text()!r} on another axes")
        drawn.append(name)
        return svg(fig, name)

    monkeypatch.setattr(figures, "svg", checked)
    log = tmp_path / "log.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "truth.json"),
                *LOGS[kind]]) == 0
    assert run(["calibrate", str(log), "-o", str(tmp_path / "cal.json"), "--report",
                str(tmp_path / "page.html"), "-q"]) == 0
    assert drawn
    assert not wrong, "\n".join(wrong)


def test_the_checks_see_a_text_outside_the_figure() -> None:
    fig, ax = figures._figure(1, 3.0)
    ax.plot([0, 1], [0, 1])
    ax.text(1.2, 0.5, "beyond the right edge", transform=fig.transFigure)
    texts, renderer = _drawn_texts(fig)
    assert any(t.get_window_extent(renderer).x1 > fig.bbox.width for t in texts)

