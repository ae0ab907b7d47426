"""The options of the ``fieldcal`` command, each defined once (:mod:`fieldcal.cli` runs them).

The options that read a log are shared by calibrate, inspect, report and apply; those of
simulate are built from the fields of :class:`fieldcal.simulate.SimConfig`, where each field
states its option (:mod:`fieldcal.simulate.options`). Nothing here imports numpy at start-up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import click

from fieldcal.units import ACCEL_UNITS, GYRO_UNITS, MAG_UNITS


class Range(click.FloatRange):
    """A number within [low, high] (an end open where asked), never NaN.

    NaN is refused too, which click's FloatRange lets through. Every numeric option has one, or
    is in CORE_CHECKED.
    """

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> Any:
        """Convert ``value`` to a number, refused (click's BadParameter) when NaN or outside."""
        number = super().convert(value, param, ctx)
        if math.isnan(number):
            self.fail(f"expected a number, got {value!r}", param, ctx)
        return number

    def _describe_range(self) -> str:
        # "x<=1e+06", not "-inf<=x<=1000000.0": an infinite end is no bound to state.
        low = "" if self.min is None or self.min == -math.inf else (
            f"{self.min:g}{'<' if self.min_open else '<='}")
        high = "" if self.max is None or self.max == math.inf else (
            f"{'<' if self.max_open else '<='}{self.max:g}")
        return f"{low}x{high}"


class Floats(click.ParamType):
    """A fixed number of finite numbers separated by commas, each within ±``limit``.

    The value is a tuple of floats.
    """

    def __init__(self, count: int, metavar: str, limit: float) -> None:
        self.count, self.metavar, self.name, self.limit = count, metavar, metavar, limit

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        """How the help names the value: ``SX,SY,SZ``."""
        return self.metavar

    def convert(self, value: Any, param: click.Parameter | None,
                ctx: click.Context | None) -> tuple[float, ...]:
        """Convert ``value`` to its numbers, refused unless ``count`` of them within range."""
        if isinstance(value, tuple):
            return value
        try:
            numbers = tuple(float(part) for part in str(value).split(","))
        except ValueError:
            numbers = ()
        if len(numbers) != self.count or not all(abs(x) <= self.limit for x in numbers):
            self.fail(f"expected {self.count} finite numbers within ±{self.limit:g} separated "
                      f"by commas ({self.metavar}), got {value!r}", param, ctx)
        return numbers


#: How the command line spells the options the core's messages suggest (errors.option).
CLI_OPTIONS = {
    "force": "--force", "model": "--model bias-scale", "accel_units": "--accel-units",
    "gyro_units": "--gyro-units", "mag_units": "--mag-units", "columns": "--columns",
    "rate": "--rate",
    "window": "--window", "min_pose": "--min-pose", "accel_noise": "--accel-noise",
    "intervals": "--intervals", "points": "--points", "gravity": "--gravity",
    "latitude": "--latitude", "altitude": "--altitude", "overwrite": "--overwrite",
    "sensors": "--sensors", "field": "--field", "longitude": "--longitude", "date": "--date",
    "topic": "--topic", "instance": "--instance", "rate_table": "--rate-table",
    "gyro_file": "--gyro", "mag_file": "--mag",
}

#: Numeric options whose range the core checks, with its own message naming the option and
#: the range (static.DetectorSettings, gravity, geomag, api): NaN, inf and 1e308 exit 2 there
#: (tests/test_options.py runs them).
CORE_CHECKED = frozenset({"window_s", "min_pose_s", "accel_noise", "gravity", "latitude",
                          "altitude", "longitude", "field", "rate_table"})
#: Highest sample rate an option accepts, Hz (beyond any IMU; the block length overflows at 1e308).
MAX_RATE_HZ = 1e6
#: --rate: the readers refuse rates under MIN_RATE_HZ, NaN included, with their own message.
RATE = Range(-math.inf, MAX_RATE_HZ)
#: --instance: flight logs number their sensors from 0 (a handful at most).
INSTANCE = click.IntRange(0, 255)

#: The options that say how to read a log (calibrate, inspect, report and apply), by the name
#: of their value: their declaration and type; each verb gives its own help.
_READING: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "columns": (("--columns",), {}),
    "rate_hz": (("--rate", "rate_hz"), {"type": RATE}),
    "gyro_file": (("--gyro", "gyro_file"), {"type": click.Path(), "metavar": "GYRO_LOG"}),
    "mag_file": (("--mag", "mag_file"), {"type": click.Path(), "metavar": "MAG_LOG"}),
    "topic": (("--topic",), {}),
    "instance": (("--instance",), {"type": INSTANCE}),
    "points": (("--points/--no-points",), {"default": None}),
}


def reading_option(name: str, help: str) -> Callable[[Any], Any]:  # noqa: A002 - click's name
    """Declare the option ``name`` of ``_READING`` (``"rate_hz"``) with the verb's ``help``."""
    declared, kwargs = _READING[name]
    return click.option(*declared, help=help, **kwargs)


def reading_flag(name: str) -> str:
    """How the command line spells a reading option: ``rate_hz`` -> ``--rate``."""
    return _READING[name][0][0].split("/")[0]


def reading_notes(differing: tuple[tuple[str, Any, Any], ...], columns: str | None,
                   cal_name: str) -> list[str]:
    """Word the notes for the reading options given that differ from the recorded ones.

    For stderr: the calibration file records them (fieldcal.refit.reading): the given ones are
    used. ``columns`` is --columns as typed.
    """
    notes = []
    for key, value, recorded in differing:
        typed = _spelled(key, columns if key == "columns" else value)
        notes.append(f"{typed} given, where {cal_name} records that its log was read with "
                     f"{_spelled(key, recorded)}: {typed} is used")
    return notes


def _spelled(key: str, value: Any) -> str:
    """Spell a reading option as typed: ``--rate 100``, ``--no-points``, ``--columns a=b``."""
    if key == "points":
        return "--points" if value else "--no-points"
    if isinstance(value, dict):
        value = ",".join(f"{k}={v}" for k, v in value.items())
    flag = reading_flag(key)
    return f"{flag} {value:g}" if isinstance(value, float) else f"{flag} {value}"


def detector_options(func: Any) -> Any:
    """Decorate a command with the options of calibrate, inspect and report.

    How to read the log, detect its poses and fit it (their values are keywords of the command's
    function).
    """
    options = [
        reading_option("columns", "Map other headers to canonical names: "
                       "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,..."),
        reading_option("rate_hz", "Sample rate in Hz for a log without a t column."),
        reading_option("gyro_file", "The gyro's own file of the same recording (imu_tk's "
                       "gyro.mat: t x y z), joined on INPUT's time stamps."),
        reading_option("mag_file", "The magnetometer's own file of the same recording, joined "
                       "on INPUT's time stamps."),
        reading_option("topic", "Stream to read: a ROS topic (or two, IMU,MAG), a ULog or "
                       "DataFlash message, an HDF5 group [default: the one there is]."),
        reading_option("instance", "Sensor instance of a flight log (ULog, DataFlash) "
                       "[default: 0]."),
        click.option("--accel-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *ACCEL_UNITS]),
                     help="Unit of the raw accel columns (auto: guessed from the norm)."),
        click.option("--gyro-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *GYRO_UNITS]),
                     help="Unit of the gyro columns, which gate the static detector (auto: "
                     "recognised from the still level and scatter; counts: any offset)."),
        click.option("--mag-units", default="auto", show_default=True,
                     type=click.Choice(["auto", *MAG_UNITS]),
                     help="Unit of the raw mag columns: the fit needs none, but exports to PX4 "
                     "and ArduPilot need a physical one (auto: not stated)."),
        click.option("--window", "window_s", type=float, default=1.0, show_default=True,
                     help="Static-detector window, seconds."),
        click.option("--min-pose", "min_pose_s", type=float, default=1.0, show_default=True,
                     help="Shortest static pose kept, seconds."),
        click.option("--accel-noise", type=float, default=0.0,
                     help="Datasheet accel noise per sample in raw units (floors the detector "
                     "and the pose noise)."),
        reading_option("points", "Every row is one observation (a point set, as Magneto reads "
                       "it) / rows are held poses [default: recognised for logs without time]."),
        click.option("--intervals", "intervals_file", type=click.Path(),
                     help="CSV 'start,end' of static intervals to use instead of detecting."),
        click.option("--model", "model_kind", default="auto", show_default=True,
                     type=click.Choice(["auto", "full", "bias-scale"]),
                     help="full: bias, scale, 3 angles; bias-scale: orthogonal axes assumed; "
                          "auto: bias-scale for the six faces only, else full."),
        click.option("--gravity", type=float, help="Local gravity, m/s^2 [default: 9.80665]."),
        click.option("--latitude", type=float, help="Latitude, degrees (WGS84 normal gravity)."),
        click.option("--altitude", type=float, help="Altitude above the ellipsoid, metres."),
        click.option("--rate-table", "rate_table", type=float, metavar="DEG_S",
                     help="The poses were held on a rate table turning at DEG_S °/s about the "
                     "vertical: calibrate the gyro from the norm of its pose means."),
        click.option("--sensors",
                     help="Triads to calibrate, from accel, gyro (from the motions between "
                     "poses) and mag [default: every triad of the log; one that cannot be "
                     "calibrated is noted]."),
        click.option("--field", type=float,
                     help="Magnetometer reference field strength, uT [default: from "
                     "--latitude/--longitude/--date with a geomagnetic model, else unit norm]."),
        click.option("--longitude", type=float,
                     help="Longitude, degrees east (with --latitude: the field strength)."),
        click.option("--date", help="Date of the recording, YYYY-MM-DD, for the field strength "
                     "[default: today]."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


class BuiltCommand(click.Command):
    """A command whose options are built when first needed (``build``).

    Simulate's come from SimConfig, whose module imports numpy, which the start-up of the others
    does not need.
    """

    def __init__(self, *args: Any, build: Callable[[], list[click.Parameter]],
                 **kwargs: Any) -> None:
        self._build = build
        self._built: list[click.Parameter] | None = None
        super().__init__(*args, **kwargs)

    @property
    def params(self) -> list[click.Parameter]:
        """The command's options, built on first use."""
        if self._built is None:
            self._built = self._build()
        return self._built

    @params.setter
    def params(self, value: list[click.Parameter]) -> None:
        # click.Command sets its decorated parameters: a built command has none of its own.
        if value:
            raise TypeError("A BuiltCommand's options come from its build function.")


def simulate_params() -> list[click.Parameter]:
    """Build the options of ``fieldcal simulate``.

    Its outputs, then one per configuration field
    (:func:`fieldcal.simulate.command.command_options`), then the seed.
    """
    from fieldcal.simulate import command  # noqa: PLC0415 - numpy: only when simulate is used

    return [
        click.Option(["-o", "--output"], required=True, type=click.Path(),
                     help="CSV log to write."),
        click.Option(["--truth", "truth_path"], required=True, type=click.Path(),
                     help="JSON file for the true parameters."),
        *(_config_option(name, spec, default)
          for name, spec, default in command.command_options()),
        click.Option(["--seed"], type=click.IntRange(0, 2**64 - 1), default=0,
                     show_default=True),
        click.Option(["--overwrite"], is_flag=True,
                     help="Replace the output files if they exist."),
    ]


def _config_option(name: str, spec: Any, default: Any) -> click.Option:
    """Build the click option of a field's :class:`fieldcal.simulate.options.Option`."""
    kwargs: dict[str, Any] = {}
    if spec.help is not None:
        kwargs["help"] = spec.help
    if spec.show_default:
        kwargs["show_default"] = True
    if default is not None and not spec.stated:
        kwargs["default"] = default  # else none: the field keeps its own
    if spec.switch is not None:
        return click.Option([spec.flag, name], flag_value=spec.switch, **kwargs)
    if spec.metavar is not None and not spec.count:
        kwargs["metavar"] = spec.metavar  # a list of numbers names itself (Floats)
    if spec.choices is not None:
        kind: click.ParamType = click.Choice(list(spec.choices))
    elif spec.count:
        kind = Floats(spec.count, spec.metavar, spec.high)
    elif spec.integer:
        kind = click.IntRange(spec.low, spec.high)
    else:
        kind = Range(spec.low, spec.high, min_open=spec.low_open)
    return click.Option([spec.flag, name], type=kind, **kwargs)
