"""fieldcal noise on the real still recordings of ../shared/data, against allantools."""

import json
from pathlib import Path

import numpy as np
import pytest

from fieldcal.cli import run
from fieldcal.io import formats
from fieldcal.noise import allan_deviation

ROOT = Path(__file__).resolve().parent.parent
SHARED = next((p for p in (ROOT.parent / "shared" / "data", ROOT.parent.parent / "shared" / "data")
               if p.exists()), None)
#: The MPU6050 + HMC5883L recordings its README calls static ("unmoved", 102-132 s each).
STILL = ("unmoved-with-x-pointing-forward", "unmoved-with-z-pointing-front-and-x-up",
         "unmoved-with-z-pointing-front-and-y-down")

pytestmark = pytest.mark.skipif(SHARED is None, reason="../shared/data is absent")


def _folder(name: str) -> Path:
    assert SHARED is not None
    return SHARED / "mpu6050_hmc5883l" / "set-2" / name


@pytest.mark.parametrize("name", STILL)
def test_allan_deviation_matches_allantools_within_1_percent(name):
    allantools = pytest.importorskip("allantools")
    recording = formats.read(_folder(name))
    chunks = list(recording.chunks())
    t = np.concatenate([c.t for c in chunks])
    rate_hz = (len(t) - 1) / (t[-1] - t[0])
    for triad in recording.triads:
        values = np.concatenate([c.triads[triad] for c in chunks])
        curve = allan_deviation(values, rate_hz)
        for axis in range(3):
            taus, deviation, _, _ = allantools.oadev(values[:, axis], rate=rate_hz,
                                                     data_type="freq", taus=curve.tau_s)
            assert len(taus) >= 10
            np.testing.assert_allclose(curve.deviation[:len(taus), axis], deviation, rtol=0.01,
                                       err_msg=f"{name} {triad} {axis}")


def test_the_command_measures_a_real_still_log(tmp_path, capsys):
    output = tmp_path / "noise.json"
    assert run(["noise", str(_folder(STILL[0])), "-o", str(output), "--sensors", "accel,gyro",
                "--report", str(tmp_path / "page.html")]) == 0
    doc = json.loads(output.read_text())
    gyro = doc["sensors"]["gyro"]
    # The MPU6050's README: deg/s, a still level of ~4.7 °/s (its bias): recognised, in rad/s.
    assert gyro["units"]["samples"] == "rad/s" and "raw deg/s" in gyro["units_from"]
    density = gyro["axes"]["x"]["white"]["value"]
    # Its datasheet's rate noise density is 0.005 °/s/√Hz = 8.7e-5 rad/s/√Hz.
    assert 2e-5 < density < 5e-4
    accel = doc["sensors"]["accel"]["axes"]["z"]["white"]
    assert accel["units"] == "m/s^2/sqrt(Hz)" and accel["low"] < accel["value"] < accel["high"]
    assert "wrote" in capsys.readouterr().out


def test_a_moving_log_is_refused(tmp_path, capsys):
    code = run(["noise", str(_folder("full-sphere")), "-o", str(tmp_path / "n.json")])
    assert code == 3
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "is not still" in err and "--force" in err
    assert not (tmp_path / "n.json").exists()
