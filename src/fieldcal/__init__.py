"""fieldcal: closed-form, guess-free field calibration of inertial and magnetic sensors.

The numerical core takes arrays and returns small frozen dataclasses; the I/O and the
command line are thin shells around it (see ``fieldcal.cli``). The names below are imported
on first use, so ``import fieldcal`` (and the command's start-up) stays light.

Examples
--------
Fourteen orientations (six faces, eight corners), held still for 60 samples each, untimed:

>>> import numpy as np, fieldcal
>>> true = fieldcal.AccelModel(bias=[0.1, -0.2, 0.3], scale=[1.01, 0.99, 1.0],
...                            alpha=0.01, beta=0.0, gamma=-0.01)
>>> faces = np.vstack([np.eye(3), -np.eye(3)])
>>> corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T / 3**0.5
>>> up = np.repeat(np.vstack([faces, corners]), 60, axis=0)
>>> noise = np.random.default_rng(0).normal(scale=0.01, size=up.shape)
>>> cal = fieldcal.calibrate(true.to_raw(9.80665 * up) + noise)
>>> cal.accel.quality.coverage.verdict
'good'
>>> bool(np.allclose(cal.accel.model.bias, true.bias, atol=5e-3))
True
>>> bool(np.allclose(np.linalg.norm(cal.accel.apply(true.to_raw(9.80665 * up)), axis=1),
...                  9.80665, atol=5e-3))
True
"""

from __future__ import annotations

from importlib import import_module

# typing costs ~15 ms of start-up, before the command's signal handlers (fieldcal.__main__):
# imported for mypy only, which reads this name as True.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from typing import Any
del TYPE_CHECKING

__version__ = "0.1.0"

_LAZY = {
    "read": "fieldcal.api",
    "calibrate": "fieldcal.api",
    "load": "fieldcal.api",
    "Recording": "fieldcal.recording",
    "Calibration": "fieldcal.calibration",
    "AccelResult": "fieldcal.calibration",
    "AccelModel": "fieldcal.model",
    "ModelKind": "fieldcal.model",
    "DetectorSettings": "fieldcal.static",
    "normal_gravity": "fieldcal.gravity",
    "FieldcalError": "fieldcal.errors",
    "FieldcalWarning": "fieldcal.errors",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fieldcal' has no attribute {name!r}")


def __dir__() -> list[str]:
    """List the public names and the module's own attributes, for dir() and completion.

    The public names are imported on first use, so not yet in the module's namespace; the
    helpers of this file are left out.
    """
    return sorted({*__all__, *(name for name in globals() if name.startswith("__"))})
