import json
from pathlib import Path

import numpy as np
import pytest

from fieldcal.cli import run
from fieldcal.model import AccelModel
from fieldcal.recording import Recording

G = 9.80665


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--update-goldens", action="store_true",
                     help="Rewrite tests/goldens/ from this run (tests/goldens/README.md).")


@pytest.fixture
def goldens(request: pytest.FixtureRequest):
    """Compare outputs with tests/goldens/ (tests/golden.py), or rewrite them."""
    from golden import Goldens

    return Goldens(request.config.getoption("--update-goldens"))


@pytest.fixture
def truth() -> AccelModel:
    return AccelModel(bias=[0.25, -0.15, 0.35], scale=[1.01, 0.985, 1.02],
                      alpha=np.radians(0.5), beta=np.radians(-0.3), gamma=np.radians(0.8))


def sphere(n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def recording_of(sim, *, chunk: int | None = None, timed: bool = True):
    """A Recording of a simulation (``fieldcal.simulate``), read ``chunk`` rows at a time."""
    from fieldcal.recording import Recording

    whole = Recording.from_arrays(t=sim.t_s if timed else None, accel=sim.accel_raw,
                                  gyro=sim.gyro_raw, source="simulation")
    if chunk is None:
        return whole
    return Recording(source=whole.source, triads=whole.triads, time=whole.time,
                     _read=lambda rows: whole.chunks(chunk))


def numbers(doc: object) -> list[float]:
    """Every number of a calibration's document, in order."""
    if isinstance(doc, dict):
        return [x for key in sorted(doc) for x in numbers(doc[key])]
    if isinstance(doc, list | tuple):
        return [x for item in doc for x in numbers(item)]
    return [float(doc)] if isinstance(doc, int | float) and not isinstance(doc, bool) else []


def whole(recording: Recording, rows: int = 50_000) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A recording's time stamps and triads read through its chunks, joined."""
    chunks = list(recording.chunks(rows))
    return (np.concatenate([c.t for c in chunks]),
            {name: np.concatenate([c.triads[name] for c in chunks]) for name in recording.triads})


def calibrate_log(log: Path, capsys, *options: str) -> tuple[int, str, str, dict | None]:
    """``fieldcal calibrate LOG -o LOG.cal.json --overwrite OPTIONS`` (the tests calibrate one
    log several ways): status, stdout, stderr, the file."""
    out = log.with_suffix(".cal.json")
    capsys.readouterr()
    status = run(["calibrate", str(log), "-o", str(out), "--overwrite", *options])
    captured = capsys.readouterr()
    doc = json.loads(out.read_text(encoding="utf-8")) if status == 0 else None
    return status, captured.out, captured.err, doc
