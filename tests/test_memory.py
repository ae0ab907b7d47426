"""Memory bounded in the pose count and in the rows (issue 17, items 2 and 3).

Peak memory is measured with tracemalloc (numpy reports its buffers to it): deterministic, no
timing. bench/memory.py measures whole ``fieldcal calibrate`` processes.
"""

import tracemalloc

import numpy as np
import pytest
from conftest import G, sphere

from fieldcal import accel, coverage
from fieldcal.accel import ModelKind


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
    cal = accel.fit(means, var, G, cross_validate=False)
    held, peak = peak_mb(lambda: accel.leave_one_out(cal.model, means, var, G, ModelKind.FULL))
    assert peak < 60
    assert np.all(np.isfinite(held.errors))


@pytest.mark.parametrize("kind", [ModelKind.FULL, ModelKind.BIAS_SCALE])
def test_leave_one_out_does_not_depend_on_how_the_folds_are_sliced(truth, kind):
    means, var = poses(truth, 40, 0.01, 2)
    means[5] += 0.3  # an outlier: its fold moves most
    cal = accel.fit(means, var, G, kind=kind, cross_validate=False)
    whole = accel.leave_one_out(cal.model, means, var, G, kind, fold_pairs=40 * 40)
    for pairs in (1, 7 * 40, 39 * 40):
        sliced = accel.leave_one_out(cal.model, means, var, G, kind, fold_pairs=pairs)
        for a, b in zip(sliced, whole, strict=True):
            assert np.allclose(a, b, rtol=1e-12, atol=0)


def test_a_fold_without_its_only_face_is_unobservable_in_the_slices():
    # Six exact faces, +x and +y held twice: leaving out ±z, held once, leaves z unknown.
    faces = np.vstack([np.eye(3), -np.eye(3), np.eye(3)[:2]]) * G
    var = np.full(faces.shape, 1e-8)
    cal = accel.fit(faces, var, G, kind=ModelKind.BIAS_SCALE, cross_validate=False)
    held = accel.leave_one_out(cal.model, faces, var, G, ModelKind.BIAS_SCALE, fold_pairs=8)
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
        assert np.array_equal(pipeline._blocks_within(blocks, pose.spans), np.flatnonzero(mask))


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
    monkeypatch.setattr(pipeline, "ROW_BY_ROW_MAX", rows - 1)
    capsys.readouterr()
    assert run(["calibrate", str(untimed), "-o", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and (
        f"has no time and more than {rows - 1:,} rows, each of which would be kept: give its "
        "sample rate with --rate (a timed log is read in blocks, in bounded memory)") in err
    assert run(["calibrate", str(log), "-o", str(tmp_path / "p.json"), "--points"]) == 2
    assert "a point set of more than" in capsys.readouterr().err
    # At the limit, the log is read.
    monkeypatch.setattr(pipeline, "ROW_BY_ROW_MAX", rows)
    run(["inspect", str(untimed)])
    assert "rows, each of which would be kept" not in capsys.readouterr().err
