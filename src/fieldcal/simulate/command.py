"""The configuration of ``fieldcal simulate``: its options, from the fields' :class:`Option`s.

The command line builds one option per entry of :func:`command_options`, and gives the values
to :func:`from_options`; a configuration it refuses names the options (:func:`option_flags`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from fieldcal.simulate.config import MagConfig, SimConfig
from fieldcal.simulate.options import Option, of

#: The fields of SimConfig in the order ``fieldcal simulate --help`` lists their options; the
#: options of ``mag``'s MagConfig follow it, in the order of its fields.
OPTION_ORDER = (
    "poses", "n_poses", "hold_s", "rate_hz", "accel_units", "accel_counts_per_g",
    "accel_offset", "accel_noise", "accel_quantum", "accel_range", "gyro_units",
    "gyro_counts_per_dps", "gyro_offset", "gyro_scale", "gyro_misalignment", "gyro_noise_rad_s",
    "gyro_bias_rad_s", "gyro_g_sensitivity", "creep_poses", "disturbed_poses", "noisy_poses",
    "noisy_factor",
    "n_points", "point_spread", "point_outliers", "bursty", "gyro", "accel", "motion",
    "tumble_coverage", "tumble_s", "tumble_turns", "cap_deg", "tilt_deg", "temperature_c",
    "temperature_reference_c", "accel_temp_bias", "accel_temp_scale", "gyro_temp_bias_rad_s", "mag",
)
#: How the command names the options of MagConfig's fields: ``mag_`` + the field's name.
MAG_PREFIX = "mag_"


def command_options() -> list[tuple[str, Option, Any]]:
    """List the command's options in ``--help`` order.

    Returns
    -------
    list of (str, Option, object)
        The value's name (a SimConfig field, or ``mag_`` + a MagConfig field), its option,
        and the field's default.
    """
    fields = {field.name: field for field in dataclasses.fields(SimConfig)}
    found = [(name, of(fields[name]), fields[name].default) for name in OPTION_ORDER]
    found += [(MAG_PREFIX + field.name, of(field), field.default)
              for field in dataclasses.fields(MagConfig)]
    return [(name, spec, default) for name, spec, default in found
            if spec is not None and spec.implied_by is None]


def from_options(values: Mapping[str, Any]) -> SimConfig:
    """Build the configuration the command's options describe.

    Parameters
    ----------
    values : Mapping
        The value of each of :func:`command_options` by name; None for an option whose help
        states its default and that was not given (the field keeps its default).

    Returns
    -------
    SimConfig
        With a magnetometer when ``--mag`` or any ``--mag-*`` option is given, and a point
        set when ``--points`` is.

    Raises
    ------
    ValueError
        The configuration is inconsistent; the message names fields in backticks
        (:func:`option_flags` spells them as options).
    """
    given = {name: value for name, value in values.items() if value is not None}
    mag = {name[len(MAG_PREFIX):]: given.pop(name) for name in list(given)
           if name.startswith(MAG_PREFIX)}
    with_mag = given.pop("mag", False)
    implied: dict[str, Any] = {
        field.name: spec.implied_by in given for field in dataclasses.fields(SimConfig)
        if (spec := of(field)) is not None and spec.implied_by is not None}
    return SimConfig(mag=MagConfig(**mag) if with_mag or mag else None, **implied, **given)


def option_flags() -> dict[str, str]:
    """Field -> the option that sets it (``mag.NAME`` for MagConfig's), for messages."""
    flags = {field.name: spec.flag for field in dataclasses.fields(SimConfig)
             if (spec := of(field)) is not None}
    flags.update({f"mag.{field.name}": spec.flag for field in dataclasses.fields(MagConfig)
                  if (spec := of(field)) is not None})
    return flags
