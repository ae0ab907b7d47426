"""The calibration of a device: one result per triad, saved and loaded.

Its document is the calibration file's (docs/calibration-file.md).

Examples
--------
>>> from fieldcal.calibration.results import AccelResult
>>> from fieldcal.model import AccelModel
>>> model = AccelModel(bias=[0.1, 0.0, -0.1], scale=[1.0, 1.01, 0.99],
...                    alpha=0.0, beta=0.0, gamma=0.0)
>>> cal = Calibration(sensors={"accel": AccelResult.from_model(
...     model, units="m/s^2", reference_norm=9.80665)})
>>> cal.accel.apply([0.1, 0.0, 9.80665 * 0.99 - 0.1]).round(6).tolist()
[0.0, 0.0, 9.80665]
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fieldcal import __version__
from fieldcal.calibration.results import RESULTS, AccelResult, GyroResult, MagResult
from fieldcal.errors import FormatError, InputError


def _now() -> str:
    # time, not datetime: datetime costs start-up and is not needed for one UTC stamp.
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


@dataclass(frozen=True, kw_only=True, eq=False)
class Calibration:
    """The calibration of a device: one result per calibrated triad.

    Attributes
    ----------
    sensors : Mapping
        Triad name (``accel``, ``gyro``, ``mag``) -> its result.
    source : str or None
        Name of the log it was made from.
    input : Mapping or None
        How that log was read (the file's ``input``: format, columns, rate, units, stream,
        points mode, given intervals, joined files; docs/calibration-file.md), so that
        ``apply`` and ``report`` read it again without the options; None in older files.
    software, created : str
        The fieldcal that made it, and when (UTC, ISO 8601).
    """

    sensors: Mapping[str, AccelResult | GyroResult | MagResult]
    source: str | None = None
    input: Mapping[str, Any] | None = None
    software: str = f"fieldcal {__version__}"
    created: str = field(default_factory=_now)

    def __post_init__(self) -> None:
        """Refuse an empty calibration, a triad fieldcal does not know or another's result.

        The sensors are kept as a copy: the caller's mapping stays the caller's.
        """
        unknown = [name for name in self.sensors if name not in RESULTS]
        if unknown or not self.sensors:
            raise ValueError(f"Expected results for some of {tuple(RESULTS)}, got "
                             f"{tuple(self.sensors)}.")
        wrong = [name for name, result in self.sensors.items()
                 if not isinstance(result, RESULTS[name])]
        if wrong:
            raise ValueError(f"Expected a {RESULTS[wrong[0]].__name__} for '{wrong[0]}', got "
                             f"{type(self.sensors[wrong[0]]).__name__}.")
        object.__setattr__(self, "sensors", dict(self.sensors))

    @property
    def accel(self) -> AccelResult:
        """The accelerometer result; InputError when the calibration has none."""
        result = self.sensor("accel")
        assert isinstance(result, AccelResult)
        return result

    @property
    def gyro(self) -> GyroResult:
        """The gyroscope result; InputError when the calibration has none."""
        result = self.sensor("gyro")
        assert isinstance(result, GyroResult)
        return result

    @property
    def mag(self) -> MagResult:
        """The magnetometer result; InputError when the calibration has none."""
        result = self.sensor("mag")
        assert isinstance(result, MagResult)
        return result

    def sensor(self, name: str) -> AccelResult | GyroResult | MagResult:
        """Return the result for triad ``name``; InputError when the calibration has none."""
        if name not in self.sensors:
            raise InputError(f"The calibration has no '{name}' section (it holds "
                             f"{', '.join(self.sensors)}).")
        return self.sensors[name]

    def to_dict(self) -> dict[str, Any]:
        """Return the calibration file's document (docs/calibration-file.md)."""
        doc: dict[str, Any] = {
            "fieldcal": 1,  # the layout version (docs/calibration-file.md)
            "software": self.software,
            "created": self.created,
            "sensors": {name: result.to_dict() for name, result in self.sensors.items()},
        }
        if self.source is not None:
            doc["source"] = self.source
        if self.input is not None:
            doc["input"] = dict(self.input)
        return doc

    @staticmethod
    def from_dict(doc: Mapping[str, Any]) -> Calibration:
        """Make the calibration of a document, validated.

        The one validation of every reader (apply, export, report).

        Parameters
        ----------
        doc : Mapping
            A calibration document, as :meth:`to_dict` makes it (docs/calibration-file.md).

        Returns
        -------
        Calibration

        Raises
        ------
        FormatError
            When the document breaks the schema or holds a non-finite number
            (:func:`fieldcal.calibration.calfile.validate`), or when a correction could not be
            a calibration (non-finite, singular, out of range; an accelerometer's outside its
            model).
        """
        from fieldcal.calibration import calfile  # noqa: PLC0415 - the schema only when reading

        calfile.validate(dict(doc))
        return Calibration._from_valid(doc)

    @staticmethod
    def _from_valid(doc: Mapping[str, Any]) -> Calibration:
        """From a document :func:`fieldcal.calibration.calfile.validate` accepted."""
        return Calibration(
            sensors={name: RESULTS[name].from_dict(section)
                     for name, section in doc["sensors"].items()},
            source=doc.get("source"), input=doc.get("input"), software=doc["software"],
            created=doc["created"])

    def save(self, path: str | Path) -> None:
        """Write the calibration file atomically (validated against the schema first).

        Parameters
        ----------
        path : str or Path
            Where to write it; replaced when it exists.

        Raises
        ------
        FormatError
            When the document breaks the schema (a result holding a non-finite number).
        InputError
            When the file cannot be written.
        """
        from fieldcal.calibration import calfile  # noqa: PLC0415 - the file layer only when saving

        calfile.write(Path(path), self.to_dict())

    @staticmethod
    def load(path: str | Path) -> Calibration:
        """Read and validate a calibration file.

        Parameters
        ----------
        path : str or Path
            A calibration file (docs/calibration-file.md).

        Returns
        -------
        Calibration

        Raises
        ------
        FormatError
            When the file is not a valid calibration (:meth:`from_dict`), named in the message.
        InputError
            When the file cannot be read.
        """
        from fieldcal.calibration import calfile  # noqa: PLC0415

        source = Path(path)
        doc = calfile.read(source)  # validated there
        try:
            return Calibration._from_valid(doc)
        except FormatError as err:
            raise FormatError(f"{source}: {err}") from err
