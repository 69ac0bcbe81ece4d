# cython: language_level=3, boundscheck=False, wraparound=False
"""Compiled gather and scatter of halo refreshes (see :mod:`psph.parallel.refresh`).

A refresh moves, for every array and property, the values of a fixed list of
particles into fixed places of a byte buffer, and back out on the receiving
side into the copies' contiguous slots. Done property by property in NumPy
that is dozens of small calls per step; here it is one call per side.
"""

cimport numpy as cnp
from libc.stdint cimport int64_t, uint8_t
from libc.string cimport memcpy
from libc.math cimport INFINITY

cnp.import_array()


def pack_fields(list arrays, const int64_t[:, ::1] table, const int64_t[::1] idx,
                shift, uint8_t[::1] out):
    """Gather values into ``out``.

    Parameters
    ----------
    arrays
        The property arrays (contiguous), indexed by ``table[:, 0]``.
    table
        One row per block: ``(field, offset, start, count, width, axis)``:
        the values of ``arrays[field]`` (``width`` bytes per particle) of
        particles ``idx[start:start + count]`` go to ``out[offset:]``, one
        after the other; when ``axis >= 0`` and ``shift`` is given the field
        is a float64 coordinate and gets ``shift[start + j, axis]`` added.
    idx
        Particle indices.
    shift
        ``(len(idx), dim)`` float64 periodic shifts, or None.
    out
        The send buffer.
    """
    cdef Py_ssize_t r, j, nrows = table.shape[0]
    cdef int64_t f, off, start, count, width, axis
    cdef const double[:, ::1] sh
    cdef bint has_shift = shift is not None
    if has_shift:
        sh = shift
    cdef char* src
    cdef uint8_t* dst
    cdef double* dd
    cdef const double* sd
    cdef int64_t imax = idx_max(idx, 0, idx.shape[0]) if idx.shape[0] else 0
    for r in range(nrows):
        f, off, start, count = table[r, 0], table[r, 1], table[r, 2], table[r, 3]
        width, axis = table[r, 4], table[r, 5]
        if off + count * width > out.shape[0] or start + count > idx.shape[0]:
            raise IndexError("pack_fields: a block runs past the buffer or the indices")
        arr = arrays[f]
        if not cnp.PyArray_IS_C_CONTIGUOUS(arr) or \
                cnp.PyArray_NBYTES(arr) % width != 0:
            raise ValueError(f"pack_fields: array {f} is not contiguous or not a whole "
                             f"number of {width}-byte values")
        if count and (imax + 1) * width > cnp.PyArray_NBYTES(arr):
            raise IndexError(f"pack_fields: a particle index runs past array {f}")
        src = <char*> cnp.PyArray_DATA(arr)
        dst = &out[0] + off
        if has_shift and axis >= 0:
            sd = <const double*> src
            dd = <double*> dst
            with nogil:
                for j in range(count):
                    dd[j] = sd[idx[start + j]] + sh[start + j, axis]
        elif width == 8:
            # (most properties: a copy of a constant width is one load and
            # store, with no alignment assumed; a run-time width is a call
            # per value)
            with nogil:
                for j in range(count):
                    memcpy(dst + j * 8, src + idx[start + j] * 8, 8)
        elif width == 4:
            with nogil:
                for j in range(count):
                    memcpy(dst + j * 4, src + idx[start + j] * 4, 4)
        else:
            with nogil:
                for j in range(count):
                    memcpy(dst + j * width, src + idx[start + j] * width, width)


cdef int64_t idx_max(const int64_t[::1] idx, int64_t start, int64_t count):
    cdef int64_t j, m = idx[start]
    for j in range(start, start + count):
        if idx[j] > m:
            m = idx[j]
        if idx[j] < 0:
            return 1 << 62  # reported as past the end
    return m


def unpack_fields(list arrays, const int64_t[:, ::1] table, const uint8_t[::1] buf,
                  int64_t base):
    """Scatter ``buf`` into the copies: one row per block, ``(field, offset,
    start, count, width)``: ``count`` values of ``width`` bytes from
    ``buf[offset:]`` go to particles ``base + start ...`` of ``arrays[field]``."""
    cdef Py_ssize_t r, nrows = table.shape[0]
    cdef int64_t f, off, start, count, width
    cdef char* dst
    for r in range(nrows):
        f, off, start, count, width = (table[r, 0], table[r, 1], table[r, 2],
                                       table[r, 3], table[r, 4])
        if off + count * width > buf.shape[0]:
            raise IndexError("unpack_fields: a block runs past the buffer")
        arr = arrays[f]
        if not cnp.PyArray_IS_C_CONTIGUOUS(arr):
            raise ValueError(f"unpack_fields: array {f} is not contiguous")
        if (base + start + count) * width > cnp.PyArray_NBYTES(arr):
            raise IndexError("unpack_fields: a block runs past its array")
        dst = <char*> cnp.PyArray_DATA(arr)
        with nogil:
            memcpy(dst + (base + start) * width, &buf[0] + off, count * width)


def put_header(uint8_t[::1] buf, const int64_t[::1] starts, const uint8_t[::1] raw):
    """``raw`` into ``buf`` at every offset of ``starts`` (a refresh's header,
    at the start of every rank's block)."""
    cdef Py_ssize_t r, nb = raw.shape[0]
    for r in range(starts.shape[0]):
        if starts[r] < 0 or starts[r] + nb > buf.shape[0]:
            raise IndexError("put_header: a header runs past the buffer")
        if nb:
            memcpy(&buf[0] + starts[r], &raw[0], nb)


def header_max(const uint8_t[::1] buf, const int64_t[::1] starts, double[::1] out):
    """The largest of the headers of float64 at every offset of ``starts`` in
    ``buf``, value by value, into ``out`` (its length is the header's; a NaN
    anywhere makes that value NaN, as numpy's ``max`` does)."""
    cdef Py_ssize_t r, k, m = out.shape[0]
    cdef double v, best
    cdef const uint8_t* p
    for r in range(starts.shape[0]):
        if starts[r] < 0 or starts[r] + 8 * m > buf.shape[0]:
            raise IndexError("header_max: a header runs past the buffer")
    for k in range(m):
        best = -INFINITY
        for r in range(starts.shape[0]):
            memcpy(&v, &buf[0] + starts[r] + 8 * k, 8)
            if v > best or v != v:
                best = v
            if best != best:
                break
        out[k] = best
