"""fieldcal.io._streams.Merger: streams on their own clocks joined onto the first one's."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcal.errors import FormatError
from fieldcal.io._streams import Merger


def merged(pushes: list[tuple[str, np.ndarray, np.ndarray]], rows: int):  # type: ignore[no-untyped-def]
    merger = Merger("log", {"accel": "imu", "mag": "mag"})
    chunks = []
    for name, t, values in pushes:
        merger.push(name, t, values)
        chunks += list(merger.pop(rows))
    chunks += list(merger.pop(rows, final=True))
    merger.check_done()
    assert all(len(c.t) <= rows for c in chunks)
    return (np.concatenate([c.t for c in chunks]),
            np.concatenate([c.triads["accel"] for c in chunks]),
            np.concatenate([c.triads["mag"] for c in chunks]))


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 50), st.integers(1, 40), st.integers(1, 40), st.floats(-0.5, 0.5),
       st.floats(0.5, 1.5), st.integers(0, 2**32 - 1))
def test_chunked_pushes_give_the_interpolation_of_the_whole(rows, imu_batch, mag_batch,
                                                            mag_start, mag_end, seed) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2, 200))
    t_mag = np.sort(rng.uniform(mag_start, 2 * mag_end, 60))
    accel, mag = rng.normal(size=(200, 6)), rng.normal(size=(60, 3))
    # In time order across the streams, as a log holds them, in batches of each stream.
    pushes = []
    for i in range(0, 200, imu_batch):
        pushes.append((t[i], ("accel", t[i:i + imu_batch], accel[i:i + imu_batch])))
    for i in range(0, 60, mag_batch):
        pushes.append((t_mag[i], ("mag", t_mag[i:i + mag_batch], mag[i:i + mag_batch])))
    pushes.sort(key=lambda p: p[0])
    inside = (t >= t_mag[0]) & (t <= t_mag[-1])
    if not inside.any():
        with pytest.raises(FormatError, match="do not overlap in time"):
            merged([push for _, push in pushes], rows)
        return
    got_t, got_accel, got_mag = merged([push for _, push in pushes], rows)
    np.testing.assert_array_equal(got_t, t[inside])
    np.testing.assert_array_equal(got_accel, accel[inside])
    want = np.column_stack([np.interp(t[inside], t_mag, mag[:, k]) for k in range(3)])
    np.testing.assert_allclose(got_mag, want, rtol=1e-12, atol=1e-12)


def test_time_going_back_and_non_finite_values_are_refused() -> None:
    merger = Merger("log", {"accel": "IMU instance 0"})
    merger.push("accel", np.array([0.0, 0.1]), np.zeros((2, 3)))
    with pytest.raises(FormatError, match=r"log: IMU instance 0 time goes back at sample 3 "
                                          r"\(t = 0.050000 s\)"):
        merger.push("accel", np.array([0.2, 0.05]), np.zeros((2, 3)))
    with pytest.raises(FormatError, match="sample 2 holds a NaN"):
        merger.push("accel", np.array([0.3]), np.full((1, 3), np.nan))


def test_a_stream_without_samples_is_named() -> None:
    merger = Merger("log", {"accel": "topic /imu", "mag": "topic /mag"})
    merger.push("accel", np.array([0.0, 0.1]), np.zeros((2, 3)))
    assert list(merger.pop(10, final=True)) == []
    with pytest.raises(FormatError, match="'topic /mag' holds no samples"):
        merger.check_done()
