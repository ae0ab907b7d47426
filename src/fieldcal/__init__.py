"""fieldcal: closed-form, guess-free field calibration of inertial and magnetic sensors.

The numerical core takes arrays and returns small frozen dataclasses; the I/O and the
command line are thin shells around it (see ``fieldcal.cli``).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
