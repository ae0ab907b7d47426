"""Memory bounded in the pose count and in the rows (issue 17, items 2 and 3).

Peak memory is measured with tracemalloc (numpy reports its buffers to it): deterministic, no
timing. bench/memory.py measures whole ``fieldcal calibrate`` processes.
"""

import tracemalloc

import numpy as np
import pytest
from conftest import G, sphere

from fieldcal import coverage, normfit, static
from fieldcal.normfit import ModelKind


def peak_mb(call) -> tuple[object, float]:
    """The result of ``call()`` and the most memory it held at once, MB."""
    tracemalloc.start()
    try:
        result = call()
        return result, tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()


def poses(truth, n, sigma, seed):
    rng = np.random.default_rng(seed)
    means = truth.to_raw(G * sphere(n, rng)) + rng.normal(scale=sigma, size=(n, 3))
    return means, np.full((n, 3), sigma**2)


def test_leave_one_out_of_many_poses_holds_a_slice_of_folds_not_all_of_them(truth):
    # 1,500 poses: every (fold, pose) pair at once was 1500² x 9 floats, 162 MB per array.
    means, var = poses(truth, 1500, 0.003, 1)
    cal = normfit.fit(means, var, G, cross_validate=False)
    held, peak = peak_mb(lambda: normfit.leave_one_out(cal.model, means, var, G, ModelKind.FULL))
    assert peak < 60
    assert np.all(np.isfinite(held.errors))


@pytest.mark.parametrize("kind", [ModelKind.FULL, ModelKind.BIAS_SCALE])
def test_leave_one_out_does_not_depend_on_how_the_folds_are_sliced(truth, kind):
    means, var = poses(truth, 40, 0.01, 2)
    means[5] += 0.3  # an outlier: its fold moves most
    cal = normfit.fit(means, var, G, kind=kind, cross_validate=False)
    whole = normfit.leave_one_out(cal.model, means, var, G, kind, fold_pairs=40 * 40)
    for pairs in (1, 7 * 40, 39 * 40):
        sliced = normfit.leave_one_out(cal.model, means, var, G, kind, fold_pairs=pairs)
        for a, b in zip(sliced, whole, strict=True):
            assert np.allclose(a, b, rtol=1e-12, atol=0)


def test_a_fold_without_its_only_face_is_unobservable_in_the_slices():
    # Six exact faces, +x and +y held twice: leaving out ±z, held once, leaves z unknown.
    faces = np.vstack([np.eye(3), -np.eye(3), np.eye(3)[:2]]) * G
    var = np.full(faces.shape, 1e-8)
    cal = normfit.fit(faces, var, G, kind=ModelKind.BIAS_SCALE, cross_validate=False)
    held = normfit.leave_one_out(cal.model, faces, var, G, ModelKind.BIAS_SCALE, fold_pairs=8)
    assert np.isnan(held.errors[2]) and np.isnan(held.errors[5])
    assert np.all(np.isfinite(held.errors[[0, 6]]))
    conditions = coverage.leave_one_out_conditions(faces, 6, centre=np.zeros(3))
    assert np.isinf(conditions[2]) and np.isinf(conditions[5])
    assert np.all(np.isfinite(conditions[[0, 1, 6, 7]]))


def test_conditions_without_each_pose_match_deleting_it_and_need_no_copy_per_pose(truth):
    means, _ = poses(truth, 60, 0.01, 4)
    centre = coverage.estimate_centre(means)
    fast = coverage.leave_one_out_conditions(means, centre=centre)
    slow = [coverage.condition_number(np.delete(centre.directions(means), i, axis=0))
            for i in range(len(means))]
    assert np.allclose(fast, slow, rtol=1e-10, atol=0)
    many, _ = poses(truth, 4000, 0.01, 5)
    # N copies of H without one row were 4000² x 9 floats: 1.2 GB.
    conditions, peak = peak_mb(lambda: coverage.leave_one_out_conditions(many))
    assert peak < 20 and np.all(conditions < 2)


def test_each_pose_s_still_blocks_are_found_without_a_mask_per_pose():
    from conftest import recording_of

    from fieldcal import pipeline
    from fieldcal.simulate import SimConfig, simulate

    sim = simulate(SimConfig(poses="random", n_poses=30, hold_s=3.0, disturbed_poses=3),
                   np.random.default_rng(8))
    reduced = pipeline.reduce(recording_of(sim))
    blocks = reduced.blocks
    poses = pipeline.detect(reduced).poses
    assert any(len(p.spans) > 1 for p in poses) or len(poses) >= 25
    for pose in poses:
        mask = np.any([(blocks.t_start >= a) & (blocks.t_end <= b) for a, b in pose.spans],
                      axis=0)
        within = pipeline.stream.blocks_within(blocks, pose.spans)
        assert np.array_equal(within, np.flatnonzero(mask))


def test_a_log_read_row_by_row_is_refused_beyond_its_limit_while_it_streams(tmp_path, capsys,
                                                                             monkeypatch):
    from fieldcal import pipeline
    from fieldcal.cli import run

    log = tmp_path / "untimed.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(tmp_path / "t.json"), "--hold", "3",
                "--no-gyro"]) == 0
    untimed = tmp_path / "rows.csv"
    untimed.write_text("".join(line.split(",", 1)[1] + "\n"
                               for line in log.read_text().splitlines()))
    rows = len(untimed.read_text().splitlines()) - 1
    monkeypatch.setattr(pipeline.stream, "ROW_BY_ROW_MAX", rows - 1)
    capsys.readouterr()
    assert run(["calibrate", str(untimed), "-o", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and (
        f"has no time and more than {rows - 1:,} rows, each of which would be kept: give its "
        "sample rate with --rate (a timed log is read in blocks, in bounded memory)") in err
    assert run(["calibrate", str(log), "-o", str(tmp_path / "p.json"), "--points"]) == 2
    assert "a point set of more than" in capsys.readouterr().err
    # At the limit, the log is read.
    monkeypatch.setattr(pipeline.stream, "ROW_BY_ROW_MAX", rows)
    run(["inspect", str(untimed)])
    assert "rows, each of which would be kept" not in capsys.readouterr().err


def long_log(count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time, accel and gyro of ``count`` blocks of 10 samples at 100 Hz, slowly moving."""
    rng = np.random.default_rng(seed)
    t = np.arange(10 * count) / 100.0
    turn = np.sin(t / 3.0)[:, None]  # slow moves, so that the windows differ
    accel = [0.0, 0.0, 9.81] + turn * [1.0, 0.5, 0.0] + rng.normal(scale=0.01, size=(len(t), 3))
    return t, accel, 0.1 * turn + rng.normal(scale=0.001, size=(len(t), 3))


def long_blocks(log: tuple[np.ndarray, np.ndarray, np.ndarray], chunk: int = 37_003
                ) -> static.Blocks:
    """The blocks of ``log`` (:func:`long_log`), fed in uneven chunks."""
    t, accel, gyro = log
    accumulator = static.BlockAccumulator(10)
    for first in range(0, len(t), chunk):
        part = slice(first, first + chunk)
        accumulator.feed(t[part], accel[part], {"gyro": gyro[part]})
    return accumulator.finish()


def test_the_blocks_of_a_long_log_are_not_held_in_the_heap_in_pieces():
    # 2·10^5 blocks (2·10^6 rows): one small array per chunk and key, joined at the end, held
    # the blocks twice in the C heap (the freed pieces too scattered for the joined arrays);
    # each column now grows in its own memory map, and the heap holds one chunk's work.
    log = long_log(200_000)
    blocks, peak = peak_mb(lambda: long_blocks(log))
    assert peak < 15
    t, accel, gyro = (v.reshape(200_000, 10, -1) for v in log)
    assert np.array_equal(blocks.start, 10 * np.arange(200_000))
    assert np.array_equal(blocks.end, blocks.start + 10) and np.all(blocks.n == 10)
    assert np.array_equal(blocks.t_start, t[:, 0, 0]) and np.array_equal(blocks.t_end,
                                                                          t[:, -1, 0])
    assert np.array_equal(blocks.low, accel.min(axis=1))
    assert np.array_equal(blocks.high, accel.max(axis=1))
    assert np.allclose(blocks.mean, accel.mean(axis=1), rtol=0, atol=1e-12)
    assert np.allclose(blocks.m2, 10 * accel.var(axis=1), rtol=1e-9, atol=1e-15)
    assert np.allclose(blocks.means["gyro"], gyro.mean(axis=1), rtol=1e-12, atol=1e-18)


def _centred_sums(values: np.ndarray, half: int) -> np.ndarray:
    """Sum of rows j−half..j+half of ``values`` (B, ...) for every block j, in pieces."""
    sums = np.empty(values.shape)
    pieces = static.blocks.centred_pieces(len(values), half, lambda lo, hi: [values[lo:hi]])
    for a, b, (total,) in pieces:
        sums[a:b] = total
    return sums


def test_window_statistics_in_pieces_are_those_of_one_pass_bit_for_bit(monkeypatch):
    blocks = long_blocks(long_log(3_000, seed=1), chunk=1_001)
    values = np.random.default_rng(2).normal(size=(3_000, 3))
    monkeypatch.setattr(static.blocks, "PIECE_BLOCKS", 1 << 20)
    monkeypatch.setattr(static.detection, "PIECE_BLOCKS", 1 << 20)
    one_pass = static.blocks.window_stats(blocks, 5), _centred_sums(values, 5)
    detected = static.detect(blocks, timed=True, rate_hz=100.0)
    for piece in (1, 7, 1000):
        monkeypatch.setattr(static.blocks, "PIECE_BLOCKS", piece)
        monkeypatch.setattr(static.detection, "PIECE_BLOCKS", piece)
        for a, b in zip(static.blocks.window_stats(blocks, 5), one_pass[0], strict=True):
            assert np.array_equal(a, b)
        assert np.array_equal(_centred_sums(values, 5), one_pass[1])
        again = static.detect(blocks, timed=True, rate_hz=100.0)
        assert [(p.start, p.end) for p in again.poses] == [(p.start, p.end)
                                                          for p in detected.poses]
        assert all(np.array_equal(p.mean, q.mean) for p, q in zip(again.poses, detected.poses,
                                                                   strict=True))
        assert (again.threshold, again.noise_reference) == (detected.threshold,
                                                            detected.noise_reference)
        assert np.array_equal(again.gyro_level, detected.gyro_level)


def test_the_detector_s_work_arrays_stay_near_its_outputs_on_a_long_log():
    # 2·10^5 blocks: the window sums over every block at once took 30 MB beside the blocks,
    # the gyro gate as much again; in pieces the outputs (window means, traces: 8 MB) and
    # one piece's work remain.
    blocks = long_blocks(long_log(200_000))
    _, peak = peak_mb(lambda: static.blocks.window_stats(blocks, 5))
    assert peak < 14
    _, peak = peak_mb(lambda: static.detect(blocks, timed=True, rate_hz=100.0))
    assert peak < 24


def test_the_gyro_batch_holds_the_padded_steps_and_no_second_copy():
    from fieldcal import gyro

    rng = np.random.default_rng(3)
    motions = [gyro.Motion(t_s=np.arange(300) / 100.0, gyro_raw=rng.normal(size=(300, 3)),
                           up_before=np.array([0.0, 0.0, 1.0]), up_after=np.array([0.0, 1.0, 0.0]))
               for _ in range(1000)]
    padded = 2 * 3 * 1000 * 299 * 8 / 1e6  # linear and coning parts, MB
    batch, peak = peak_mb(lambda: gyro.motions._batch(motions, np.zeros(3)))
    assert peak < 1.25 * padded
    for k in (0, 999):
        lin, con = gyro.rotation._steps(motions[k].t_s, motions[k].gyro_raw)
        assert np.array_equal(batch.linear_parts[:, k], lin.T)
        assert np.array_equal(batch.coning_parts[:, k], con.T)


def test_the_motions_own_their_samples_not_their_whole_windows():
    from conftest import recording_of

    from fieldcal import pipeline
    from fieldcal.simulate import SimConfig, simulate

    sim = simulate(SimConfig(poses="random", n_poses=24, hold_s=3.0), np.random.default_rng(4))
    recording = recording_of(sim)
    run = pipeline.fit_accel(pipeline.analyse(recording, gravity=9.80665))
    motions = pipeline.analyse_gyro(recording, run).motions
    assert len(motions) >= 10
    assert all(m.t_s.base is None and m.gyro_raw.base is None for m in motions)
