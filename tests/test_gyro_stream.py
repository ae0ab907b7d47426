"""The gyro's motions from the samples the first pass kept, not a second read of the log."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fieldcal import gyro, pipeline
from fieldcal.cli import run
from fieldcal.io import formats
from fieldcal.recording import Chunk, Recording


def _counted(recording: Recording) -> tuple[Recording, list[int]]:
    """The recording, and a list that grows by one at each read of it."""
    reads: list[int] = []

    def read(rows: int) -> Iterator[Chunk]:
        reads.append(rows)
        # Small chunks: the keeper prunes many times within this short log.
        return recording.chunks(1000)

    return dataclasses.replace(recording, _read=read), reads


def _motions(recording: Recording) -> tuple[pipeline.GyroRun, pipeline.Reduced]:
    run = pipeline.analyse(recording, gravity=9.80665)
    assert isinstance(run, pipeline.AccelRun)
    run = pipeline.fit_accel(run)
    assert run.reduced is not None
    return pipeline.analyse_gyro(recording, run), run.reduced


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stream") / "log.csv"
    assert run(["simulate", "-o", str(path), "--truth", str(path.with_suffix(".json")),
                "--hold", "6"]) == 0
    return path


def test_the_kept_samples_are_the_motions_a_second_read_gives(log: Path,
                                                              monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(pipeline, "KEEP_PRUNE_ROWS", 3000)
    reduced = pipeline.reduce(formats.read(log))
    kept = reduced.kept
    assert kept is not None and kept.complete and len(kept.dropped) > 5
    assert sum(len(p[0]) for p in kept.pieces) < 0.6 * reduced.blocks.n.sum()  # holds dropped
    recording, reads = _counted(formats.read(log))
    kept_run, reduced = _motions(recording)
    assert len(reads) == 1  # the log was read once
    assert reduced.kept is not None and reduced.kept.taken and not reduced.kept.pieces  # freed
    # No room to keep the motions: the log is read again, and the motions are the same.
    monkeypatch.setattr(pipeline, "KEEP_MAX_ROWS", 100)
    recording, reads = _counted(formats.read(log))
    read_run, reduced = _motions(recording)
    assert len(reads) == 2 and reduced.kept is not None and not reduced.kept.complete
    assert len(kept_run.motions) == len(read_run.motions) == 13
    for a, b in zip(kept_run.motions, read_run.motions, strict=True):
        assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.gyro_raw, b.gyro_raw)
        assert np.array_equal(a.accel_up, b.accel_up)


def test_windows_not_kept_are_read_again(log: Path, monkeypatch: pytest.MonkeyPatch):
    # Every block called still: nothing kept, so no window is covered.
    monkeypatch.setattr(pipeline, "KEEP_PRUNE_ROWS", 3000)
    monkeypatch.setattr(pipeline, "KEEP_RANGE_RATIO", np.inf)
    recording, reads = _counted(formats.read(log))
    run_, reduced = _motions(recording)
    assert reduced.kept is not None and not reduced.kept.pieces and len(reads) == 2
    assert len(run_.motions) == 13


@pytest.mark.parametrize("largest", [0.05, 0.5, 3.0])
def test_the_step_exponential_is_exact_small_and_large(largest: float):
    theta = np.random.default_rng(3).uniform(-1, 1, (500, 3)) * largest / np.sqrt(3)
    parts = np.stack(gyro.rotation._qexp_parts(*theta.T), axis=-1)
    angle = np.linalg.norm(theta, axis=1, keepdims=True)
    exact = np.hstack([np.cos(angle / 2), np.sin(angle / 2) * theta / angle])
    assert np.abs(parts - exact).max() < 1e-14
    assert np.abs(gyro.rotation._qexp(theta) - exact).max() < 1e-15
