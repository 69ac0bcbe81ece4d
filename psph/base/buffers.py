"""Property buffers placed so that they do not collide in the cache.

A compiled particle pass streams many property arrays of one particle array
in step (a stage update reads and writes some twenty of them). Where each
array starts matters: an L1 data cache has 64 sets of 64-byte lines, so two
addresses 4 KiB apart (any multiple of 4 KiB) fall in the same set, and
loads after stores to addresses with equal low 12 bits are held back as if
they depended on them (4K aliasing). Large buffers from ``malloc`` come from
``mmap`` and start 16 bytes past a page boundary, all at the same address
modulo 4 KiB; a pass over twenty such arrays then needs twenty lines of one
8-way set at every step and misses the L1 on almost every access. On the 3D
dam break at 4 x 10^6 particles on 2 ranks, the rank whose arrays had grown
(into fresh ``mmap`` blocks) when the first rebalance's particles arrived
ran its stage updates 4-5 times slower per particle, and its neighbour pass
1.5 times slower, than the rank whose arrays came from the heap (see
docs/parallel.md).

:func:`new_buffer` gives every buffer of :data:`MIN_STAGGERED_BYTES` or more
a start of its own: 64-byte aligned, at the next of :data:`SLOTS` cache-line
offsets within :data:`PERIOD` bytes, so up to :data:`SLOTS` buffers made one
after the other (the properties of an array growing together) start in
different cache sets. Smaller buffers, which stay in the cache anyway, are
plain ``numpy.empty``.
"""

from __future__ import annotations

import itertools

import numpy as np

#: bytes of a cache line: every staggered buffer starts on one
CACHE_LINE = 64
#: the address period of the L1's sets (64 sets of 64-byte lines)
PERIOD = 4096
#: how many distinct starts modulo :data:`PERIOD` the buffers cycle through
SLOTS = PERIOD // CACHE_LINE
#: buffers smaller than this are plain ``numpy.empty`` (not worth the pad)
MIN_STAGGERED_BYTES = 4 * PERIOD

_next_slot = itertools.count()


def new_buffer(size: int, dtype: np.dtype | type) -> np.ndarray:
    """An uninitialised, contiguous 1-D array of ``size`` values of ``dtype``.

    A buffer of :data:`MIN_STAGGERED_BYTES` or more is a view into a
    slightly larger block, starting at ``(k * CACHE_LINE) mod PERIOD`` for
    the next ``k``; its ``base`` is that block.
    """
    dt = np.dtype(dtype)
    nbytes = int(size) * dt.itemsize
    if nbytes < MIN_STAGGERED_BYTES:
        return np.empty(size, dtype=dt)
    block = np.empty(nbytes + PERIOD + CACHE_LINE, dtype=np.uint8)
    target = (next(_next_slot) % SLOTS) * CACHE_LINE
    start = (target - block.ctypes.data) % PERIOD
    return block[start:start + nbytes].view(dt)


def storage_owner(arr: np.ndarray) -> np.ndarray:
    """The array that owns ``arr``'s memory (``arr`` itself if it owns it)."""
    base = arr.base
    return arr if base is None else base


def cache_offset(arr: np.ndarray) -> int:
    """Where ``arr``'s data start modulo :data:`PERIOD` (bytes)."""
    return int(arr.ctypes.data % PERIOD)
