"""Tests of psph.base.buffers: property buffers placed apart in the cache."""

import numpy as np

from psph.base.buffers import (
    CACHE_LINE,
    MIN_STAGGERED_BYTES,
    PERIOD,
    cache_offset,
    new_buffer,
    storage_owner,
)


def test_consecutive_buffers_start_in_different_cache_sets():
    bufs = [new_buffer(5000, np.float64) for _ in range(PERIOD // CACHE_LINE)]
    offsets = [cache_offset(b) for b in bufs]
    assert len(set(offsets)) == len(bufs)  # 64 buffers, 64 distinct sets
    assert all(off % CACHE_LINE == 0 for off in offsets)
    for b in bufs:
        assert b.dtype == np.float64 and b.size == 5000 and b.flags.c_contiguous
        assert b.flags.writeable and storage_owner(b) is b.base
    bufs[0][:] = 1.0
    bufs[1][:] = 2.0  # no overlap
    assert bufs[0].sum() == 5000.0


def test_small_buffers_are_plain_arrays():
    small = new_buffer(MIN_STAGGERED_BYTES // 8 - 1, np.int64)
    assert small.base is None and storage_owner(small) is small
    assert new_buffer(0, np.float32).size == 0
