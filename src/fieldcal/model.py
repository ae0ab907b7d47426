r"""The accelerometer error model (docs/model.md) and its conversions.

.. math::

    \mathrm{raw} = D\,a + b + n, \qquad a = M(\mathrm{raw} - b), \qquad M = D^{-1},

    D = \mathrm{diag}(S_x, S_y, S_z)\,C, \qquad
    C = \begin{bmatrix}1 & 0 & \alpha\\ \beta & 1 & \gamma\\ 0 & 0 & 1\end{bmatrix}

(seed paper, eq. 3-5, read as an exact parametrisation). The orthogonal platform frame has its
z axis on the sensor z axis and its x axis in the sensor x-z plane, so M has the zero pattern
``[[*, 0, *], [*, *, *], [0, 0, *]]`` with a positive diagonal.

``scale`` is in raw units per m/s^2 (raw counts per m/s^2, or 1/9.80665 for a sensor in g);
``bias`` is in raw units; the angles are in radians.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from fieldcal.errors import FitError

#: Parameter names in the order of every parameter vector and covariance matrix.
PARAMETER_NAMES = ("bx", "by", "bz", "sx", "sy", "sz", "alpha", "beta", "gamma")
#: Where the bias, the scale factors and the angles sit in those vectors.
BIAS, SCALE, ANGLES = slice(0, 3), slice(3, 6), slice(6, 9)


class ModelKind(enum.Enum):
    """Which parameters are estimated."""

    FULL = "full"  #: bias, scale and the three angles (9 parameters)
    BIAS_SCALE = "bias-scale"  #: bias and scale, orthogonal axes assumed (6 parameters)

    @property
    def free(self) -> np.ndarray:
        """Mask over PARAMETER_NAMES of the estimated parameters."""
        return np.arange(9) < (9 if self is ModelKind.FULL else 6)

    @property
    def n_parameters(self) -> int:
        """Parameters the kind fits."""
        return int(self.free.sum())


_ZERO_PATTERN = np.array([[False, True, False], [False, False, False], [True, True, False]])


def _readonly(values: object, shape: tuple[int, ...]) -> np.ndarray:
    array = np.array(values, dtype=float)
    if array.shape != shape:
        raise ValueError(f"Expected shape {shape}, got {array.shape}.")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, kw_only=True, eq=False)
class AccelModel:
    """Bias, diagonal scale and three non-orthogonality angles of one accelerometer triad.

    Parameters
    ----------
    bias : array_like, shape (3,)
        b, raw units, sensor frame.
    scale : array_like, shape (3,)
        Sx, Sy, Sz, raw units per m/s^2; all positive.
    alpha, beta, gamma : float
        Off-diagonal terms of C, radians (C[0, 2], C[1, 0], C[1, 2]).
    """

    bias: np.ndarray
    scale: np.ndarray
    alpha: float
    beta: float
    gamma: float

    def __post_init__(self) -> None:
        """Check the parameters and make the arrays read-only."""
        object.__setattr__(self, "bias", _readonly(self.bias, (3,)))
        object.__setattr__(self, "scale", _readonly(self.scale, (3,)))
        if not np.all(self.scale > 0):
            raise ValueError(f"Expected positive scale factors, got {self.scale.tolist()}.")
        for name in ("alpha", "beta", "gamma"):
            object.__setattr__(self, name, float(getattr(self, name)))

    # -- constructors -------------------------------------------------------------------
    @staticmethod
    def from_vector(theta: np.ndarray) -> AccelModel:
        """Build from ``[bx, by, bz, sx, sy, sz, alpha, beta, gamma]``."""
        theta = np.asarray(theta, dtype=float)
        return AccelModel(bias=theta[:3], scale=theta[3:6], alpha=theta[6], beta=theta[7],
                          gamma=theta[8])

    @staticmethod
    def from_correction(matrix: np.ndarray, offset: np.ndarray) -> AccelModel:
        """Build from the calibration file's correction ``calibrated = matrix @ (raw - offset)``.

        Raises
        ------
        FitError
            If ``matrix`` lacks the zero pattern or the positive diagonal of the model.
        """
        correction = np.asarray(matrix, dtype=float)
        if correction.shape != (3, 3):
            raise FitError(f"Expected a 3x3 correction matrix, got shape {correction.shape}.")
        if not np.all(np.isfinite(correction)):
            raise FitError("The correction matrix has non-finite entries.")
        if np.any(np.abs(correction[_ZERO_PATTERN]) > 1e-9 * np.max(np.abs(correction))):
            raise FitError("The correction matrix lacks the zero pattern "
                           "[[*,0,*],[*,*,*],[0,0,*]].")
        if not np.all(np.diag(correction) > 0):
            raise FitError("The correction matrix has a non-positive diagonal.")
        d = np.linalg.inv(np.where(_ZERO_PATTERN, 0.0, correction))
        return AccelModel(bias=offset, scale=np.diag(d).copy(), alpha=d[0, 2] / d[0, 0],
                          beta=d[1, 0] / d[1, 1], gamma=d[1, 2] / d[1, 1])

    # -- views --------------------------------------------------------------------------
    def as_vector(self) -> np.ndarray:
        """``[bx, by, bz, sx, sy, sz, alpha, beta, gamma]`` (see PARAMETER_NAMES)."""
        return np.concatenate([self.bias, self.scale, [self.alpha, self.beta, self.gamma]])

    @property
    def distortion(self) -> np.ndarray:
        """D = diag(S)·C, shape (3, 3); raw units per m/s^2."""
        sx, sy, sz = self.scale
        return np.array([[sx, 0.0, sx * self.alpha],
                         [sy * self.beta, sy, sy * self.gamma],
                         [0.0, 0.0, sz]])

    @property
    def correction(self) -> np.ndarray:
        """M = D⁻¹ in closed form (docs/method.md, step 2), shape (3, 3); m/s^2 per raw unit."""
        return np.asarray(corrections(self.as_vector()[None])[0])

    def geometric(self) -> dict[str, float]:
        """Exact geometric reading of D (docs/method.md, step 2), angles in degrees.

        ``alpha``: tilt of the sensor x axis towards z in the platform x-z plane;
        ``beta``: tilt of the sensor y axis towards x; ``gamma``: tilt of y towards z.
        ``scale_*``: norm of each row of D (raw units per m/s^2 along that sensing axis).
        ``angle_xy`` etc.: angles between the sensing axes, 90° for an orthogonal triad.
        """
        d = self.distortion
        norms = np.linalg.norm(d, axis=1)
        axes = d / norms[:, None]

        def between(i: int, j: int) -> float:
            return float(np.degrees(np.arccos(np.clip(axes[i] @ axes[j], -1.0, 1.0))))

        return {
            "scale_x": float(norms[0]), "scale_y": float(norms[1]), "scale_z": float(d[2, 2]),
            "alpha": float(np.degrees(np.arctan2(d[0, 2], d[0, 0]))),
            "beta": float(np.degrees(np.arctan2(d[1, 0], d[1, 1]))),
            "gamma": float(np.degrees(np.arcsin(np.clip(d[1, 2] / norms[1], -1.0, 1.0)))),
            "angle_xy": between(0, 1), "angle_xz": between(0, 2), "angle_yz": between(1, 2),
        }

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Calibrated acceleration M·(raw − b); raw shape (3,) or (..., 3); returns m/s^2."""
        raw = np.asarray(raw, dtype=float)
        if raw.shape[-1:] != (3,):
            raise ValueError(f"Expected `raw` to have shape (..., 3), got {raw.shape}.")
        return np.asarray((raw - self.bias) @ self.correction.T)

    def to_raw(self, accel_m_s2: np.ndarray) -> np.ndarray:
        """Noise-free raw reading D·a + b of true accelerations, shape (..., 3)."""
        return np.asarray(np.asarray(accel_m_s2, dtype=float) @ self.distortion.T + self.bias)

    def allclose(self, other: AccelModel, *, rtol: float = 1e-9, atol: float = 1e-12) -> bool:
        """Tell whether every parameter agrees within tolerance."""
        return bool(np.allclose(self.as_vector(), other.as_vector(), rtol=rtol, atol=atol))


def corrections(thetas: np.ndarray) -> np.ndarray:
    """Compute M = D⁻¹ for a batch of parameter vectors.

    docs/method.md, step 2: [[1/Sx, 0, −α/Sz], [−β/Sx, 1/Sy, (αβ − γ)/Sz], [0, 0, 1/Sz]].

    Parameters
    ----------
    thetas : array_like, shape (K, 9)
        ``AccelModel.as_vector()`` of each: bias, scales (raw units per m/s²), angles (rad).

    Returns
    -------
    numpy.ndarray, shape (K, 3, 3)
        M, m/s² per raw unit, sensor frame in, platform frame out.
    """
    sx, sy, sz, alpha, beta, gamma = np.asarray(thetas, dtype=float)[:, 3:].T
    m = np.zeros((len(sx), 3, 3))
    m[:, 0, 0], m[:, 0, 2] = 1 / sx, -alpha / sz
    m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = -beta / sx, 1 / sy, (alpha * beta - gamma) / sz
    m[:, 2, 2] = 1 / sz
    return m


def identity(*, raw_per_m_s2: float = 1.0) -> AccelModel:
    """Return an ideal triad: no bias, equal scale ``raw_per_m_s2``, orthogonal axes.

    Parameters
    ----------
    raw_per_m_s2 : float
        The scale of every axis, raw units per m/s².

    Returns
    -------
    AccelModel
    """
    return AccelModel(bias=np.zeros(3), scale=np.full(3, raw_per_m_s2), alpha=0.0, beta=0.0,
                      gamma=0.0)
