"""The ``fieldcal live`` command: calibrate while the device streams (docs/live.md).

Registered on the ``fieldcal`` group by :mod:`fieldcal.cli`, which maps its errors to the exit
codes in one place. Nothing of :mod:`fieldcal.live` is imported until the command runs.

The calibration file is made by ``fieldcal calibrate`` itself, invoked on the saved log with
the same options: the file equals what calibrate gives on that log, by construction.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import click

from fieldcal.cli_options import CLI_OPTIONS, Range, detector_options
from fieldcal.errors import InputError

#: Detector options that name files or streams of a recording on disk: not for a stream.
NOT_LIVE = {"gyro_file": "--gyro", "mag_file": "--mag", "topic": "--topic",
            "instance": "--instance", "intervals_file": "--intervals", "points": "--points",
            "rate_table": "--rate-table"}


@click.command("live")
@click.argument("source", metavar="SOURCE")
@click.option("-o", "--output", required=True, type=click.Path(), metavar="CAL.json",
              help="Calibration file to write when the session stops.")
@click.option("--log", "log_path", type=click.Path(), metavar="LOG.csv",
              help="Raw log to write as the rows arrive [default: CAL's name with .log.csv].")
@click.option("--until", "until", metavar="good|SECONDS",
              help="Stop when every verdict is good, or after SECONDS [default: at save on "
              "the page, Ctrl-C, or when the source ends].")
@click.option("--no-browser", is_flag=True, help="Do not open the page in the browser.")
@click.option("--port", type=click.IntRange(0, 65535),
              help="Port of the page on 127.0.0.1 [default: a free one].")
@click.option("--replay", is_flag=True,
              help="SOURCE is a log file: send its rows at their recorded rate.")
@click.option("--replay-speed", type=Range(0.01, 1e4), default=1.0,
              show_default=True, help="How many times faster than recorded --replay goes.")
@click.option("--baud", type=click.IntRange(50, 20_000_000), default=115_200,
              show_default=True, help="Speed of a serial SOURCE (the live extra: pyserial).")
@click.option("--force", is_flag=True, help="Calibrate even when pose coverage is insufficient.")
@click.option("--quiet", "-q", is_flag=True, help="No status line and no summary on stdout.")
@click.option("--overwrite", is_flag=True, help="Replace CAL.json and the log if they exist.")
@detector_options
def live_command(source: str, output: str, log_path: str | None, until: str | None,
                 no_browser: bool, port: int | None, replay: bool, replay_speed: float,
                 baud: int, force: bool, quiet: bool, overwrite: bool, **opts: Any) -> None:
    """Calibrate while the device streams: serial port, tcp://HOST:PORT, udp://:PORT, -, LOG.

    Shows the poses, coverage and verdict on a local page and in one terminal line; at the
    stop writes the raw log and CAL.json (made by fieldcal calibrate on that log). Exit 0 when
    written (also after Ctrl-C), 2 when the stream gave no usable log, 3 when its calibration
    is refused (the log is kept).
    """
    given = [flag for name, flag in NOT_LIVE.items() if opts.get(name) not in (None, False)]
    if given:
        raise InputError(f"{', '.join(given)} read a recording on disk, not a stream: run "
                         "fieldcal calibrate on the saved log with them.")
    from fieldcal.live import session as live

    until_good, until_s = live.check_until(until)
    target = Path(output)
    log = Path(log_path) if log_path else target.with_name(
        target.name.removesuffix(".json").removesuffix(".cal") + ".log.csv")
    stream, log_file = _start(source, target, log, overwrite=overwrite, replay=replay,
                              speed=replay_speed, baud=baud, opts=opts)
    say = _Terminal(quiet)
    try:
        session = live.Session(stream, _parser(stream.name, opts),
                               _engine_maker(stream.name, opts), log_file, log,
                               until_good=until_good, until_s=until_s, say=say.note)
        server = _serve(session, port, no_browser, say)
    except BaseException:
        # Nothing was read into it yet: the empty log is ours to take back.
        stream.close()
        log_file.close()
        log.unlink()
        raise
    try:
        with log_file:
            say.progress(session)
            _loop(session, say)
        _finish(session, target, log, force=force, quiet=quiet, overwrite=overwrite,
                opts=opts)
    finally:
        server.close(wait_s=1.0)  # a watching page sees how the session ended


def _start(source: str, target: Path, log: Path, *, overwrite: bool, replay: bool,
           speed: float, baud: int, opts: dict[str, Any]) -> tuple[Any, Any]:
    """Check the outputs, make the source and open the raw log (nothing written yet)."""
    from fieldcal.io.columns import parse_columns
    from fieldcal.io.files import Outputs
    from fieldcal.live import sources

    outputs = Outputs([Path(source)] if replay else [], overwrite=overwrite)
    outputs.add(target)
    outputs.add(log, "--log")
    stream = sources.open_source(source, baud=baud, replay=replay, speed=speed,
                                 columns=parse_columns(opts["columns"]) or None,
                                 rate_hz=opts["rate_hz"])
    stream.start()  # a device that cannot be opened is said before the page is served
    return stream, open(log, "w" if overwrite else "x", encoding="utf-8")


def _parser(name: str, opts: dict[str, Any]) -> Any:
    from fieldcal.io.columns import parse_columns
    from fieldcal.live.parse import LineParser

    sensors = [s.strip() for s in (opts["sensors"] or "").split(",") if s.strip()]
    return LineParser(name, columns=parse_columns(opts["columns"]) or None,
                      rate_hz=opts["rate_hz"],
                      headerless=sensors[0] if len(sensors) == 1 else None)


def _engine_maker(name: str, opts: dict[str, Any]) -> Any:
    """Make the engine's factory, with calibrate's options (gravity, field, model, detector)."""
    from fieldcal import api, static
    from fieldcal.gravity import local_gravity
    from fieldcal.live.engine import Engine
    from fieldcal.model import ModelKind

    settings = static.DetectorSettings(window_s=opts["window_s"], min_pose_s=opts["min_pose_s"],
                                       accel_noise=opts["accel_noise"])
    field = api._reference_field(opts["field"], opts["latitude"], opts["longitude"],
                                 opts["altitude"], opts["date"])
    gravity = local_gravity(opts["gravity"], opts["latitude"], opts["altitude"])
    kind = None if opts["model_kind"] == "auto" else ModelKind(opts["model_kind"])
    units = {"accel": opts["accel_units"], "gyro": opts["gyro_units"], "mag": opts["mag_units"]}

    named = [s.strip() for s in (opts["sensors"] or "").split(",") if s.strip()]

    def make(triads: tuple[str, ...]) -> Engine:
        # The triads calibrate will fit (--sensors): a magnetometer named alone is detected
        # on, as calibrate does.
        chosen = tuple(t for t in triads if not named or t in named)
        return Engine(name, chosen, settings=settings, gravity=gravity, kind=kind, field=field,
                      units=units)

    return make


def _serve(session: Any, port: int | None, no_browser: bool, say: _Terminal) -> Any:
    """Start the page's server; print its address and open it unless ``no_browser``."""
    from fieldcal.live.server import LiveServer

    server = LiveServer(session.state, session.save, port=port)
    server.start()
    say.note(f"page: {server.url}")
    if not no_browser:
        import webbrowser

        webbrowser.open(server.url)
    return server


def _loop(session: Any, say: _Terminal) -> None:
    """Run the session with the terminal's line drawn as it goes."""
    import threading

    done = threading.Event()

    def draw() -> None:
        while not done.wait(0.25):
            say.progress(session)

    painter = threading.Thread(target=draw, name="fieldcal live terminal", daemon=True)
    painter.start()
    try:
        session.run()
    finally:
        done.set()
        painter.join()
        say.progress(session)
        say.end()


def _finish(session: Any, target: Path, log: Path, *, force: bool, quiet: bool,
            overwrite: bool, opts: dict[str, Any]) -> None:
    """Write CAL.json by calibrate's own command on the saved log, and tell the page."""
    from fieldcal.errors import FieldcalError

    ctx = click.get_current_context()
    group = ctx.find_root().command  # the fieldcal group, which registers this command
    assert isinstance(group, click.Group)
    calibrate = group.get_command(ctx, "calibrate")
    assert calibrate is not None
    click.echo(f"stopped ({_REASONS.get(session.reason, session.reason)}); calibrating "
               f"{log}", err=True)
    if not session.rows:
        why = session.parser.refusal or "no line of it was text in a layout fieldcal reads"
        session.finished(None, f"nothing to calibrate: no row came from {session.source.name}")
        raise InputError(f"no row came from {session.source.name} ({why}); the log {log} "
                         "holds what was read.")
    saved, message = None, f"not calibrated (interrupted); the log is kept in {log}"
    try:
        ctx.invoke(calibrate, inputs=(str(log),), output=str(target), manifest=None, jobs=0,
                   dask_address=None, summary_path=None, force=force, quiet=quiet,
                   report_path=None, figures_dir=None, overwrite=overwrite, **opts)
        saved = {"calibration": str(target), "log": str(log)}
        message = f"saved {target} (and the log {log})"
    except FieldcalError as err:
        message = f"not calibrated: {err.render(CLI_OPTIONS)} The log is kept in {log}."
        raise
    finally:
        session.finished(saved, message)


_REASONS = {"good": "every verdict good", "time": "--until's time is up",
            "save": "saved from the page", "interrupt": "Ctrl-C", "ended": "the source ended"}


class _Terminal:
    """The one updating status line on a terminal's stdout, plain lines elsewhere."""

    def __init__(self, quiet: bool) -> None:
        self.quiet, self.tty = quiet, sys.stdout.isatty()
        self._last, self._last_plain, self._drawn = "", 0.0, False

    def note(self, text: str) -> None:
        if self._drawn:
            click.echo("", err=False)
            self._drawn = False
        click.echo(text, err=True)

    def progress(self, session: Any) -> None:
        if self.quiet:
            return
        line = status_line(session.state())
        if self.tty:
            click.echo("\r" + line[:160].ljust(len(self._last)), nl=False)
            self._drawn = True
        elif line.split(" | hold")[0] != self._last.split(" | hold")[0] and (
                time.monotonic() - self._last_plain >= 1.0):
            click.echo(line)
            self._last_plain = time.monotonic()
        self._last = line

    def end(self) -> None:
        if self._drawn:
            click.echo("")
            self._drawn = False


def status_line(state: dict[str, Any]) -> str:
    """Word the state in one line: per sensor poses, coverage and verdict; the hold.

    Parameters
    ----------
    state : dict
        A live session's state (docs/live.md).

    Returns
    -------
    str
    """
    parts = [f"{state['elapsed_s']:.0f} s, {state['samples']} samples"]
    for name, entry in state["sensors"].items():
        what = "samples" if name == "mag" else "poses"
        level = entry["coverage"]["level"] or "-"
        verdict = entry["verdict"]["level"] if entry.get("verdict") else "-"
        parts.append(f"{name} {entry['poses']} {what}, coverage {level}, verdict {verdict}")
    hold = state["hold"]
    parts.append(f"hold {hold}" + (f" {state['hold_s']:.1f} s" if hold == "steady" else ""))
    return " | ".join(parts)
