"""What a calibration imports: for accel no gyro code, never numpy.ma (issue 20) nor live (22)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from fieldcal import simulate

#: Calibrate a log in-process, then print the modules of interest it left in sys.modules.
PROBE = """
import contextlib, io, sys
from fieldcal.cli import run
with contextlib.redirect_stdout(io.StringIO()):
    run(['calibrate', sys.argv[1], '-o', sys.argv[2], '--sensors', sys.argv[3]])
print(sorted(m for m in sys.modules if m in ('numpy.ma', 'fieldcal.gyro', 'fieldcal.live')))
print(sorted(m for m in sys.modules if m in THERMAL))
"""
#: What only a log with a temperature needs: a log without one imports none of it.
THERMAL = ("fieldcal.thermalfit", "fieldcal.pipeline.thermal", "fieldcal.calibration.thermal",
           "fieldcal.thermalexport")


@pytest.mark.parametrize(("sensors", "modules"), [("accel", "[]"),
                                                  ("accel,gyro", "['fieldcal.gyro']")])
def test_a_calibration_imports_only_what_its_sensors_need(tmp_path, sensors, modules):
    sim = simulate.simulate(simulate.SimConfig(hold_s=3.0), np.random.default_rng(3))
    log = tmp_path / "log.csv"
    with log.open("w", encoding="utf-8") as stream:
        simulate.write_csv(sim, stream)
    done = subprocess.run([sys.executable, "-c", f"THERMAL = {THERMAL!r}\n" + PROBE, str(log),
                           str(tmp_path / "out.json"), sensors], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip().splitlines()[-2:] == [modules, "[]"]
