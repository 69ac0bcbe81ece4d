# cython: language_level=3, boundscheck=False, wraparound=False
"""The skin tests of a step in one compiled call: the MPI halos'
(:meth:`psph.parallel.manager.ParallelManager._skin_flags`) and the periodic
ghosts' (:meth:`psph.base.domain_manager.DomainManager._ghosts_hold`).

Every step, for every array, a skin test needs the largest squared
displacement of the real particles since the halos (or ghosts) were built,
whether a coordinate left the periodic box, and whether ``h`` is finite and
its largest value: one pass over each array and one call for all, without
temporaries.
"""

import numpy as np

from libc.stdint cimport int64_t

cdef extern from *:
    """
    #include <math.h>
    #if defined(__SSE2__)
    #include <emmintrin.h>
    #endif
    /* Over particles [0, n): the largest sum over d of (cur[d][i] - ref[d][i])^2
       (with SSE2 two particles at a time, each with the scalar arithmetic:
       the same sums in the same order, the same value; infinite if one is
       NaN) folded into *d2; whether a coordinate of a periodic axis (per[d]
       != 0) lies outside [lo[d], hi[d]) or an h is not finite, or'ed into
       *bad; the largest h (NaN passed over) folded into *hmax. h may be
       NULL (no h). */
    static void psph_skin_scan(const double** cur, const double** ref, int dim,
                               Py_ssize_t n, const double* h, const int* per,
                               const double* lo, const double* hi, double* d2,
                               double* hmax, int* bad) {
        Py_ssize_t i = 0;
        int d, nan = 0, out = 0;
        double s, v, dd, best = *d2, hm = *hmax;
    #if defined(__SSE2__)
        __m128d b2 = _mm_set1_pd(best), nan2 = _mm_setzero_pd();
        __m128d out2 = _mm_setzero_pd(), hm2 = _mm_set1_pd(hm);
        __m128d zero = _mm_setzero_pd();
        __m128d lo2[3], hi2[3];
        for (d = 0; d < dim; d++) {
            lo2[d] = _mm_set1_pd(lo[d]);
            hi2[d] = _mm_set1_pd(hi[d]);
        }
        for (; i + 2 <= n; i += 2) {
            __m128d s2 = _mm_setzero_pd();
            for (d = 0; d < dim; d++) {
                __m128d c = _mm_loadu_pd(cur[d] + i);
                __m128d e = _mm_sub_pd(c, _mm_loadu_pd(ref[d] + i));
                s2 = _mm_add_pd(s2, _mm_mul_pd(e, e));
                if (per[d])
                    out2 = _mm_or_pd(out2, _mm_or_pd(_mm_cmplt_pd(c, lo2[d]),
                                                     _mm_cmpge_pd(c, hi2[d])));
            }
            b2 = _mm_max_pd(s2, b2);
            nan2 = _mm_or_pd(nan2, _mm_cmpunord_pd(s2, s2));
            if (h) {
                __m128d hv = _mm_loadu_pd(h + i);
                /* h - h is 0 for a finite h, NaN for an infinite or NaN one */
                out2 = _mm_or_pd(out2, _mm_cmpneq_pd(_mm_sub_pd(hv, hv), zero));
                hm2 = _mm_max_pd(hv, hm2);
            }
        }
        {
            double b[2], m[2], o[2], x[2];
            _mm_storeu_pd(b, b2);
            _mm_storeu_pd(m, nan2);
            _mm_storeu_pd(o, out2);
            _mm_storeu_pd(x, hm2);
            best = b[1] > b[0] ? b[1] : b[0];
            nan = (m[0] != 0.0) | (m[1] != 0.0);  /* all-ones bits: a NaN, != 0 */
            out = (o[0] != 0.0) | (o[1] != 0.0);
            hm = x[1] > x[0] ? x[1] : x[0];
        }
    #endif
        for (; i < n; i++) {
            s = 0.0;
            for (d = 0; d < dim; d++) {
                v = cur[d][i];
                dd = v - ref[d][i];
                s = s + dd * dd;
                if (per[d] && (v < lo[d] || v >= hi[d]))
                    out = 1;
            }
            if (s > best)
                best = s;
            else if (s != s)
                nan = 1;
            if (h) {
                v = h[i];
                if (!(v - v == 0.0))
                    out = 1;
                if (v > hm)
                    hm = v;
            }
        }
        *d2 = nan ? INFINITY : best;
        if (*hmax < hm)
            *hmax = hm;
        if (out)
            *bad = 1;
    }
    """
    void psph_skin_scan(const double** cur, const double** ref, int dim, Py_ssize_t n,
                        const double* h, const int* per, const double* lo,
                        const double* hi, double* d2, double* hmax, int* bad) noexcept nogil


def skin_scan(list current, list reference, list h, const int64_t[::1] n,
              periodic, double[::1] out):
    """The halo skin's flags of one rank, ``out[:] = [bad, largest move, largest h]``.

    Parameters
    ----------
    current, reference
        Per array, one float64 array per coordinate (``dim`` of them): the
        positions now and when the halos were built.
    h
        Per array, its float64 ``h`` or None.
    n
        Per array, the real particles to look at (the first ``n[k]``).
    periodic
        ``(axes, lo, hi)``: a flag per coordinate whether it is periodic, and
        the box's bounds (a periodic coordinate must lie in ``[lo, hi)``).
    out
        Three float64: set to 1 or 0 (a coordinate outside the periodic box,
        or an ``h`` that is not finite, on this rank), the square root of the
        largest squared displacement (infinite if a coordinate is NaN) and the
        largest ``h`` (``-inf`` when there is none).
    """
    cdef Py_ssize_t k, d, m = len(current), dim
    cdef int bad = 0
    cdef double d2 = 0.0, d2k, hmax = -np.inf
    cdef const double* cur[3]
    cdef const double* ref[3]
    cdef const double* hp
    cdef const double[::1] mv
    cdef int per[3]
    cdef double lo[3]
    cdef double hi[3]
    if len(reference) != m or len(h) != m or n.shape[0] != m or out.shape[0] != 3:
        raise ValueError("skin_scan: the arrays' coordinates, references, h and counts "
                         "must be as many, and out of length 3")
    axes, plo, phi = periodic
    dim = len(axes)
    if not 1 <= dim <= 3 or len(plo) != dim or len(phi) != dim:
        raise ValueError(f"skin_scan: {dim} periodic flags for 1 to 3 coordinates")
    for d in range(dim):
        per[d] = 1 if axes[d] else 0
        lo[d] = plo[d]
        hi[d] = phi[d]
    for k in range(m):
        if len(current[k]) != dim or len(reference[k]) != dim:
            raise ValueError(f"skin_scan: array {k} has {len(current[k])} coordinates "
                             f"and {len(reference[k])} references, not {dim}")
        for arr in list(current[k]) + list(reference[k]) + \
                ([] if h[k] is None else [h[k]]):
            if arr.shape[0] < n[k]:
                raise ValueError(f"skin_scan: an array of {arr.shape[0]} items for "
                                 f"n = {n[k]} particles")
        if n[k] == 0:
            continue
        for d in range(dim):
            mv = current[k][d]
            cur[d] = &mv[0]
            mv = reference[k][d]
            ref[d] = &mv[0]
        hp = NULL
        if h[k] is not None:
            mv = h[k]
            hp = &mv[0]
        d2k = 0.0
        with nogil:
            psph_skin_scan(cur, ref, <int>dim, n[k], hp, per, lo, hi, &d2k, &hmax, &bad)
        if d2k > d2 or d2k != d2k:
            d2 = d2k
    out[0] = 1.0 if bad else 0.0
    out[1] = d2 ** 0.5
    out[2] = hmax
