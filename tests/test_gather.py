"""The compiled row copy of ghost refreshes (psph.base._gather)."""

import numpy as np
import pytest

from psph.base._gather import copy_rows


def _arrays(rng, n):
    """A float64 coordinate, a stride-3 float64, an int32 and an int64 array,
    and a float32 of stride 2 (odd widths take the general copy)."""
    return [rng.standard_normal(n), rng.standard_normal(3 * n),
            rng.integers(-9, 9, n).astype(np.int32), rng.integers(0, 10 ** 12, n),
            rng.standard_normal(2 * n).astype(np.float32)]


def test_copy_rows_equals_numpy_bit_for_bit():
    rng = np.random.default_rng(7)
    n, m = 50, 30
    src = rng.permutation(m)[:17].astype(np.int64)
    dest = rng.permutation(np.arange(m, n))[:17].astype(np.int64)
    shift = rng.standard_normal((17, 3))
    shift[3] = -0.0
    arrays = _arrays(rng, n)
    arrays[0][src[5]] = -0.0
    expect = [a.copy() for a in arrays]
    expect[0][dest] = expect[0][src] + shift[:, 1]
    for k, s in ((1, 3), (2, 1), (3, 1), (4, 2)):
        view = expect[k].reshape(-1, s)
        view[dest] = view[src]
    widths = np.array([8, 24, 4, 8, 8], dtype=np.int64)
    axes = np.array([1, -1, -1, -1, -1], dtype=np.int64)
    copy_rows(arrays, widths, axes, src, dest, shift)
    for got, want in zip(arrays, expect):
        assert got.tobytes() == want.tobytes()
    # without a shift column every row is a plain copy
    before = [a.copy() for a in arrays]
    copy_rows(arrays[1:], widths[1:], axes[1:], dest, src, None)
    assert arrays[0].tobytes() == before[0].tobytes()
    assert np.array_equal(arrays[2][src], before[2][dest])


def test_copy_rows_refuses_what_it_cannot_copy():
    rng = np.random.default_rng(1)
    a = rng.standard_normal(10)
    w, no = np.array([8], dtype=np.int64), np.array([-1], dtype=np.int64)
    i = np.array([1], dtype=np.int64)
    with pytest.raises(IndexError, match="past array 0"):
        copy_rows([a], w, no, i, np.array([10], dtype=np.int64), None)
    with pytest.raises(IndexError, match="negative"):
        copy_rows([a], w, no, np.array([-1], dtype=np.int64), i, None)
    with pytest.raises(ValueError, match="not contiguous"):
        copy_rows([rng.standard_normal(20)[::2]], w, no, i, i, None)
    with pytest.raises(ValueError, match="shift column 0"):
        copy_rows([a.astype(np.float32)], np.array([4], dtype=np.int64),
                  np.array([0], dtype=np.int64), i, i, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="shift column 0"):
        copy_rows([a], w, np.array([0], dtype=np.int64), i, i, None)
    with pytest.raises(ValueError, match="differ in length"):
        copy_rows([a], w, no, i, np.array([2, 3], dtype=np.int64), None)
    a.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        copy_rows([a], w, no, i, np.array([2], dtype=np.int64), None)
