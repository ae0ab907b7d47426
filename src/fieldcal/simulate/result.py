"""A simulated recording and its truth (:class:`Simulation`), and its CSV text."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from fieldcal.model import PARAMETER_NAMES, AccelModel
from fieldcal.simulate.config import EARTH_RATE_RAD_S, MagConfig, SimConfig, raw_per_m_s2


@dataclass(frozen=True, kw_only=True, eq=False)
class Simulation:
    """A simulated recording and its truth. Arrays are read-only.

    In a point set (``config.point_set``) every row is its own pose (P = N) and nothing is
    timed: ``t_s`` and ``holds`` are None.

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,), or None
        Time stamps, s. Sample i is taken at i / ``config.rate_hz``; that is its stamp unless
        ``config.bursty``, where it is the time of the last sample of its burst.
    accel_raw : numpy.ndarray, shape (N, 3), or None
        Accelerometer readings, raw units (``config.accel_units``), sensor frame; None when
        ``config.accel`` is False.
    gyro_raw : numpy.ndarray, shape (N, 3), or None
        Gyroscope readings, raw units (``config.gyro_units``), sensor frame; None when
        ``config.gyro`` is False.
    holds : numpy.ndarray, shape (P, 2), or None
        ``[start_s, end_s)`` of every true static hold (true time), creeping, disturbed and
        noisy ones included.
    directions : numpy.ndarray, shape (P, 3)
        Unit 'up' (true specific-force direction at rest), platform frame, at each hold's start
        or of each point-set row.
    creeping : numpy.ndarray, shape (P,), bool
        Holds during which the device creeps.
    disturbed : numpy.ndarray, shape (P,), bool
        Holds that contain a knock.
    bump_start_s : numpy.ndarray, shape (P,)
        Start of each knock, s; NaN for undisturbed holds.
    noisy : numpy.ndarray, shape (P,), bool
        Holds with ``config.noisy_factor`` times the noise of the others.
    outliers : numpy.ndarray, shape (P,), bool
        Point-set rows disturbed by ``config.bump_m_s2``; all False in a timed recording.
    motion_rotvecs : numpy.ndarray, shape (P − 1, 3), or None
        The rotation of each move between holds k and k + 1, as a rotation vector (axis·angle,
        rad) in the platform frame at the move's start: ``Exp(motion_rotvecs[k])`` maps the
        platform frame at the move's end to the one at its start, so it takes the 'up' at the
        end of the move (``directions[k + 1]``) to the 'up' at its start, and the body rate
        integrated over the move (Earth rate aside) is this rotation. None for a point set.
    mag_raw : numpy.ndarray, shape (N, 3), or None
        Magnetometer readings, raw units (``config.mag.units``), mag sensor frame; None without
        ``config.mag``.
    mag_bursts : numpy.ndarray, shape (K, 2), int, or None
        ``[first, end)`` rows of each outlier burst, in order; None without ``config.mag``.
    mag_burst_uT : numpy.ndarray, shape (K, 3), or None
        The extra field of each burst, µT, platform frame; None without ``config.mag``.
    temperature_c : numpy.ndarray, shape (N,), or None
        The sensor's temperature at each sample, °C (``config.temperature_c``), written as
        the ``temp`` column; None without one.
    config : SimConfig
        What was simulated.
    """

    t_s: np.ndarray | None
    accel_raw: np.ndarray | None
    gyro_raw: np.ndarray | None
    holds: np.ndarray | None
    directions: np.ndarray
    creeping: np.ndarray
    disturbed: np.ndarray
    bump_start_s: np.ndarray
    noisy: np.ndarray
    outliers: np.ndarray
    motion_rotvecs: np.ndarray | None
    config: SimConfig
    mag_raw: np.ndarray | None = None
    mag_bursts: np.ndarray | None = None
    mag_burst_uT: np.ndarray | None = None
    temperature_c: np.ndarray | None = None

    def truth(self) -> dict[str, Any]:
        """Return the known truth as plain JSON values (dicts, lists, str, float, int, bool, None).

        Returns
        -------
        dict
            ``accel``: units, ``counts_per_g`` (None unless counts), ``zero_offset``, reference
            norm (gravity, m/s^2), correction ``calibrated = matrix · (raw − offset)``
            (the offset includes ``zero_offset``), model parameters (bias likewise), noise
            standard deviation in raw units (``noisy_noise_std`` in noisy holds), quantum and
            range (None when unlimited, and applied before ``zero_offset``). ``gyro``: units,
            ``raw_per_rad_s``, ``counts_per_dps`` (None unless counts), ``zero_offset``, the
            correction to rad/s, the model (bias in raw units, scale in raw units per rad/s),
            ``bias_rad_s``, noise in raw units, Earth rate, or None without a gyro. The
            correction is ``(k·D_g)⁻¹`` and the model's ``matrix`` is ``k·D_g`` (raw units per
            rad/s, platform frame in), ``misalignment`` the six terms of ``C_g``.
            ``motions`` (None for a point set): one entry per move, ``poses`` [k, k + 1],
            ``start_s``/``end_s`` and ``rotvec_rad`` (see ``motion_rotvecs``).
            ``timestamps``: ``rate_hz`` (true), ``bursty`` and ``stamp`` (how the t column
            was made), None for a point set. ``holds_s`` (None for a point set),
            ``directions``, ``creeping``, ``disturbed``, ``bump_start_s`` (None for
            undisturbed holds), ``noisy``, ``outliers``, and ``config``: every SimConfig field
            (the accel model as its named parameters, infinities as None). ``accel`` is None
            when ``config.accel`` is False. ``mag`` (only with ``config.mag``): units,
            ``raw_per_uT``, ``counts_per_uT`` (None unless counts), ``zero_offset``,
            ``field_norm_uT``, ``dip_deg``, ``declination_deg``, ``field_world_uT``, the
            correction to µT (``matrix`` M and ``offset`` b, which includes ``zero_offset``; M
            is ``(k·D_m·R_ma)⁻¹``, aligned to the accel platform frame, when the accelerometer
            is written, else the symmetric ``(k·D_m)⁻¹``, the frame noted in ``frame``),
            ``symmetric_matrix`` and ``aligned_matrix`` (both Ms), the model (``hard_iron``
            raw, ``soft_iron`` k·D_m raw per µT, ``alignment`` R_ma, ``matrix`` k·D_m·R_ma),
            ``noise_std`` and ``quantum`` in raw units, and ``outliers``: ``rows`` [first, end)
            and ``start_s``/``end_s`` (None for a point set) of each burst and its
            ``field_uT`` (platform frame).
        """
        cfg = self.config
        timestamps = None
        if not cfg.point_set:
            timestamps = {"rate_hz": float(cfg.rate_hz), "bursty": cfg.bursty,
                          "stamp": "time of the last sample of its burst" if cfg.bursty
                          else "i / rate_hz"}
        truth = {
            "accel": _accel_truth(cfg) if cfg.accel else None,
            "gyro": _gyro_truth(cfg) if cfg.gyro else None,
            "timestamps": timestamps,
            "holds_s": None if self.holds is None else self.holds.tolist(),
            "directions": self.directions.tolist(),
            "creeping": self.creeping.tolist(),
            "disturbed": self.disturbed.tolist(),
            "bump_start_s": [None if math.isnan(x) else float(x) for x in self.bump_start_s],
            "noisy": self.noisy.tolist(),
            "outliers": self.outliers.tolist(),
            "motions": None if self.motion_rotvecs is None or self.holds is None else [
                {"poses": [k, k + 1], "start_s": float(self.holds[k, 1]),
                 "end_s": float(self.holds[k + 1, 0]), "rotvec_rad": rotvec.tolist()}
                for k, rotvec in enumerate(self.motion_rotvecs)],
            # A gyro without g-sensitivity keeps the truth it had before the field came.
            "config": {f.name: _json_value(getattr(cfg, f.name))
                       for f in dataclasses.fields(cfg)
                       if (f.name != "gyro_g_sensitivity" or any(cfg.gyro_g_sensitivity))
                       and (f.name not in THERMAL_FIELDS or cfg.temperature_c is not None)},
        }
        if cfg.temperature_c is not None:
            # Only with a temperature, so that recordings without one keep their truth.
            truth["thermal"] = _thermal_truth(cfg)
        if cfg.mag is not None:
            # Only with a magnetometer, so that recordings without one keep their truth.
            truth["mag"] = self._mag_truth(cfg.mag)
        return truth

    def _mag_truth(self, mag: MagConfig) -> dict[str, Any]:
        assert self.mag_bursts is not None and self.mag_burst_uT is not None
        k = mag.raw_per_uT
        aligned = np.linalg.inv(mag.matrix)
        symmetric = np.linalg.inv(k * mag.soft_iron_matrix)
        timed = self.t_s is not None
        rate = self.config.rate_hz
        return {
            "units": {"raw": mag.units, "calibrated": "uT"},
            "raw_per_uT": k,
            "counts_per_uT": mag.counts_per_uT if mag.units == "counts" else None,
            "zero_offset": float(mag.offset),
            "field_norm_uT": float(mag.field_uT),
            "dip_deg": float(mag.dip_deg),
            "declination_deg": float(mag.declination_deg),
            "field_world_uT": mag.field_world_uT.tolist(),
            "frame": "accel platform" if self.config.accel else "symmetric",
            "correction": {"matrix": (aligned if self.config.accel else symmetric).tolist(),
                           "offset": mag.offset_raw.tolist()},
            "aligned_matrix": aligned.tolist(),
            "symmetric_matrix": symmetric.tolist(),
            "model": {"hard_iron": mag.offset_raw.tolist(),
                      "soft_iron": (k * mag.soft_iron_matrix).tolist(),
                      "alignment": mag.alignment_matrix.tolist(), "matrix": mag.matrix.tolist()},
            "noise_std": k * mag.noise_uT,
            "quantum": float(mag.quantum),
            "outliers": [
                {"rows": [int(first), int(end)],
                 "start_s": float(first / rate) if timed else None,
                 "end_s": float(end / rate) if timed else None, "field_uT": extra.tolist()}
                for (first, end), extra in zip(self.mag_bursts, self.mag_burst_uT, strict=True)],
        }


#: The configuration's thermal fields: in the truth's ``config`` only with a temperature.
THERMAL_FIELDS = ("temperature_c", "temperature_reference_c", "accel_temp_bias", "accel_temp_scale",
                  "gyro_temp_bias_rad_s")


def _thermal_truth(cfg: SimConfig) -> dict[str, Any]:
    """Return the temperature dependence of :meth:`Simulation.truth`.

    ``reference_c`` (the τ = 0), ``range_c``, and per sensor the bias polynomial's
    coefficients of τ, τ², τ³ (rows of x, y, z) in raw units per °C^k (the gyro's converted
    from rad/s with its raw unit), and the accelerometer's relative scale slope per °C.
    """
    assert cfg.temperature_c is not None
    k = cfg.gyro_raw_per_rad_s
    return {
        "reference_c": cfg.reference_temperature_c,
        "range_c": sorted(cfg.temperature_c),
        "accel": {"bias": np.reshape(cfg.accel_temp_bias, (3, 3)).tolist(),
                  "scale": list(cfg.accel_temp_scale)},
        "gyro": {"bias": (k * np.reshape(cfg.gyro_temp_bias_rad_s, (3, 3))).tolist()},
    }


def _accel_truth(cfg: SimConfig) -> dict[str, Any]:
    """Return the accelerometer's part of :meth:`Simulation.truth`."""
    model = cfg.raw_accel_model
    k_accel = raw_per_m_s2(cfg.accel_units, cfg.accel_counts_per_g)
    accel_noise_std = cfg.accel_noise * k_accel
    return {
        "units": {"raw": cfg.accel_units, "calibrated": "m/s^2"},
        "counts_per_g": cfg.accel_counts_per_g if cfg.accel_units == "counts" else None,
        "zero_offset": float(cfg.accel_offset),
        "reference_norm": float(cfg.gravity_m_s2),
        "correction": {"matrix": model.correction.tolist(), "offset": model.bias.tolist()},
        "model": {"bias": model.bias.tolist(), "scale": model.scale.tolist(),
                  "nonorthogonality": {"alpha": model.alpha, "beta": model.beta,
                                       "gamma": model.gamma}},
        "noise_std": accel_noise_std,
        "noisy_noise_std": cfg.noisy_factor * accel_noise_std if cfg.noisy_poses else None,
        "quantum": float(cfg.accel_quantum),
        "range": _json_value(cfg.accel_range),
    }


def _gyro_truth(cfg: SimConfig) -> dict[str, Any]:
    """Return the gyro's part of :meth:`Simulation.truth`."""
    k = cfg.gyro_raw_per_rad_s
    scale = k * np.array(cfg.gyro_scale)
    bias = k * np.array(cfg.gyro_bias_rad_s) + cfg.gyro_offset
    d = k * cfg.gyro_matrix
    correction = np.linalg.inv(d) if any(cfg.gyro_misalignment) else np.diag(1.0 / scale)
    return {
        "units": {"raw": cfg.gyro_units, "calibrated": "rad/s"},
        "raw_per_rad_s": k,
        "counts_per_dps": cfg.gyro_counts_per_dps if cfg.gyro_units == "counts" else None,
        "zero_offset": float(cfg.gyro_offset),
        "correction": {"matrix": correction.tolist(), "offset": bias.tolist()},
        "model": {"bias": bias.tolist(), "scale": scale.tolist(),
                  "misalignment": list(cfg.gyro_misalignment), "matrix": d.tolist()},
        "bias_rad_s": list(cfg.gyro_bias_rad_s),
        "noise_std": k * cfg.gyro_noise_rad_s,
        "earth_rate_rad_s": EARTH_RATE_RAD_S if cfg.earth_rate else 0.0,
        # Only for a g-sensitive gyro, so that the others keep their truth.
        **({"g_sensitivity": np.reshape(cfg.gyro_g_sensitivity, (3, 3)).tolist()}
           if any(cfg.gyro_g_sensitivity) else {}),
    }


def _json_value(value: object) -> object:
    if isinstance(value, AccelModel):
        return dict(zip(PARAMETER_NAMES, value.as_vector().tolist(), strict=True))
    if isinstance(value, MagConfig):
        return {f.name: _json_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


#: Rows formatted at once when a simulation is written: text of ~8 MB, whatever the length.
WRITE_ROWS = 100_000


def csv_columns(simulation: Simulation) -> list[str]:
    """Return the CSV header: t (unless a point set), each triad's x, y, z, then any temp."""
    names = [] if simulation.t_s is None else ["t"]
    for prefix, raw in (("a", simulation.accel_raw), ("g", simulation.gyro_raw),
                        ("m", simulation.mag_raw)):
        if raw is not None:
            names += [prefix + axis for axis in "xyz"]
    return names + ([] if simulation.temperature_c is None else ["temp"])


def write_csv(simulation: Simulation, stream: IO[str]) -> int:
    """Write the simulation as CSV text (header :func:`csv_columns`); return the row count.

    WRITE_ROWS rows at a time, so the text never exists whole (9.8 M rows once took 6 GB).
    """
    parts = [raw for raw in (None if simulation.t_s is None else simulation.t_s[:, None],
                             simulation.accel_raw, simulation.gyro_raw, simulation.mag_raw,
                             None if simulation.temperature_c is None
                             else simulation.temperature_c[:, None])
             if raw is not None]
    rows = len(parts[0])
    names = csv_columns(simulation)
    stream.write(",".join(names) + "\n")
    # 9 significant digits, as apply.format_rows writes (a layer above this module).
    line = ",".join(["%.9g"] * len(names)) + "\n"
    for first in range(0, rows, WRITE_ROWS):
        block = np.hstack([part[first:first + WRITE_ROWS] for part in parts])
        stream.write("".join(line % tuple(row) for row in block.tolist()))
    return rows
