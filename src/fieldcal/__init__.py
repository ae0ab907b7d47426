"""fieldcal: closed-form, guess-free field calibration of inertial and magnetic sensors.

The numerical core takes arrays and returns small frozen dataclasses; the I/O and the
command line are thin shells around it (see ``fieldcal.cli``). The names below are imported
on first use, so ``import fieldcal`` (and the command's start-up) stays light.

Examples
--------
>>> import numpy as np, fieldcal
>>> true = fieldcal.AccelModel(bias=[0.1, -0.2, 0.3], scale=[1.01, 0.99, 1.0],
...                            alpha=0.01, beta=0.0, gamma=-0.01)
>>> up = np.random.default_rng(0).normal(size=(20, 3))
>>> poses = true.simulate(9.81 * up / np.linalg.norm(up, axis=1, keepdims=True))
>>> result = fieldcal.calibrate(poses, np.full((20, 3), 1e-6), 9.81)
>>> bool(result.model.allclose(true, rtol=1e-6, atol=1e-8))
True
"""

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "AccelModel": "fieldcal.model",
    "AccelCalibration": "fieldcal.accel",
    "ModelKind": "fieldcal.accel",
    "calibrate": "fieldcal.accel",
    "closed_form": "fieldcal.accel",
    "cramer_rao": "fieldcal.accel",
    "leave_one_out": "fieldcal.accel",
    "normal_gravity": "fieldcal.gravity",
    "FieldcalError": "fieldcal.errors",
    "FieldcalWarning": "fieldcal.errors",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fieldcal' has no attribute {name!r}")
