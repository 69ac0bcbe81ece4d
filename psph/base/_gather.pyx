# cython: language_level=3, boundscheck=False, wraparound=False
"""Copy particles' rows within their arrays, several arrays in one call.

A periodic domain refreshes its ghosts after every equation group that
changes what they need, and every step: for each property, the values of the
ghosts' originals into the ghosts' slots, coordinates with the ghost's
shift added. Done property by property in NumPy (a fancy gather, a shift, a
fancy store) that is a few microseconds per property whatever the count of
ghosts; here it is one call for all of them.
"""

cimport numpy as cnp
from libc.stdint cimport int32_t, int64_t
from libc.string cimport memcpy

cnp.import_array()


def copy_rows(list arrays, const int64_t[::1] widths, const int64_t[::1] axes,
              const int64_t[::1] src, const int64_t[::1] dest, shift):
    """Row ``dest[j]`` of every array becomes a copy of its row ``src[j]``.

    Parameters
    ----------
    arrays
        Contiguous 1-d arrays (a property of stride ``s`` holds ``s`` values
        per particle); ``widths[k]`` is the bytes per particle of
        ``arrays[k]``.
    axes
        Per array: the column of ``shift`` added to the copies (the array
        is then float64, one value per particle), or -1 for none.
    src, dest
        The rows copied and where each goes (no row of ``dest`` may be in
        ``src``: the copy is in order, with no buffer).
    shift
        ``(len(src), ncols)`` float64 (C-contiguous), or None if no array
        takes a shift.

    The values are those of ``arr[dest] = arr[src] + shift[:, axis]`` in
    NumPy, bit for bit.
    """
    cdef Py_ssize_t k, j, n = src.shape[0], m = len(arrays)
    cdef int64_t width, axis, rows, smax = -1, dmax = -1
    cdef const double[:, ::1] sh
    cdef char* base
    cdef double* d
    if widths.shape[0] != m or axes.shape[0] != m or dest.shape[0] != n:
        raise ValueError("copy_rows: arrays, widths and axes, or src and dest, differ in "
                         "length")
    for j in range(n):
        if src[j] < 0 or dest[j] < 0:
            raise IndexError("copy_rows: a negative row")
        smax = src[j] if src[j] > smax else smax
        dmax = dest[j] if dest[j] > dmax else dmax
    if shift is not None:
        sh = shift
        if sh.shape[0] != n:
            raise ValueError(f"copy_rows: {sh.shape[0]} shifts for {n} rows")
    for k in range(m):
        arr = arrays[k]
        width, axis = widths[k], axes[k]
        if not cnp.PyArray_Check(arr) or not cnp.PyArray_IS_C_CONTIGUOUS(arr) or \
                width <= 0 or cnp.PyArray_NBYTES(arr) % width != 0:
            raise ValueError(f"copy_rows: array {k} is not contiguous or not a whole "
                             f"number of {width}-byte rows")
        rows = cnp.PyArray_NBYTES(arr) // width
        if n and (smax >= rows or dmax >= rows):
            raise IndexError(f"copy_rows: a row runs past array {k} ({rows} rows)")
        if not cnp.PyArray_ISWRITEABLE(arr):
            raise ValueError(f"copy_rows: array {k} is read-only")
        base = <char*> cnp.PyArray_DATA(arr)
        if axis >= 0:
            if shift is None or axis >= sh.shape[1] or width != 8 or \
                    cnp.PyArray_TYPE(arr) != cnp.NPY_DOUBLE:
                raise ValueError(f"copy_rows: array {k} takes shift column {axis}: it "
                                 "must be float64 with one value per row, with the shift "
                                 "given")
            d = <double*> base
            with nogil:
                for j in range(n):
                    d[dest[j]] = d[src[j]] + sh[j, axis]
        elif width == 8:  # (float64 and int64: a plain copy, not a call per value)
            with nogil:
                for j in range(n):
                    (<int64_t*> base)[dest[j]] = (<int64_t*> base)[src[j]]
        elif width == 4:
            with nogil:
                for j in range(n):
                    (<int32_t*> base)[dest[j]] = (<int32_t*> base)[src[j]]
        else:
            with nogil:
                for j in range(n):
                    memcpy(base + dest[j] * width, base + src[j] * width, width)
