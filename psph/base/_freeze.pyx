# cython: language_level=3, boundscheck=False, wraparound=False
"""Make particle arrays' numpy arrays read-only for a while, and writable again.

A callback declared to only read the particles (:mod:`psph.base.read_only`)
runs with numpy's ``WRITEABLE`` flag cleared on every property and constant
of every array, so that a write into them raises at once. Through
``ndarray.flags`` that is some 0.5-1 us per array and direction (an object
made and a Python attribute set each time), tens of microseconds a step for a
few arrays of some thirty properties; here it is a bit cleared and set again
in one compiled loop. Only flags this call cleared are set again, so an
array that was read-only before stays so.
"""

cimport numpy as cnp
from cpython.dict cimport PyDict_Next
from cpython.object cimport PyObject

cdef extern from "numpy/arrayobject.h":
    bint PyArray_Check(PyObject* obj)

cnp.import_array()


cdef inline void _freeze_into(dict arrays, object keep, list frozen) noexcept:
    # (PyDict_Next: no view object, no iterator, no tuple an item)
    cdef Py_ssize_t pos = 0
    cdef PyObject* key
    cdef PyObject* value
    cdef object arr
    while PyDict_Next(arrays, &pos, &key, &value):
        if not PyArray_Check(value) or not \
                (cnp.PyArray_FLAGS(<cnp.ndarray>value) & cnp.NPY_ARRAY_WRITEABLE):
            continue
        if keep is not None and <object>key in keep:
            continue
        cnp.PyArray_CLEARFLAGS(<cnp.ndarray>value, cnp.NPY_ARRAY_WRITEABLE)
        arr = <object>value
        frozen.append(arr)


def freeze(list particles, dict writable):
    """Clear the writeable flag of every property and constant array of the
    ``particles`` (ParticleArrays), except the properties and constants
    ``writable`` names per array name. Returns the arrays whose flag this cleared (for
    :func:`thaw`) and each array's state, its version, number of real
    particles, number of properties and number of constants (four numbers
    an array, flat), for :func:`changed`."""
    cdef list frozen = []
    cdef list states = []
    cdef dict d, props, consts
    for pa in particles:
        d = <dict>pa.__dict__
        props = <dict>d["properties"]
        consts = <dict>d["constants"]
        keep = writable.get(d["name"]) if writable else None
        _freeze_into(props, keep, frozen)
        _freeze_into(consts, keep, frozen)
        states.append(d["_version"])
        states.append(d["num_real_particles"])
        states.append(len(props))
        states.append(len(consts))
    return frozen, states


def thaw(list frozen):
    """Set again the writeable flag :func:`freeze` cleared on ``frozen``."""
    cdef cnp.ndarray a
    for arr in frozen:
        a = <cnp.ndarray>arr
        cnp.PyArray_ENABLEFLAGS(a, cnp.NPY_ARRAY_WRITEABLE)


def changed(list particles, list states):
    """The index of the first of ``particles`` whose state differs from the
    one :func:`freeze` took (its arrays replaced, resized or reordered, its
    count of real particles, properties or constants changed), or -1."""
    cdef dict d
    cdef Py_ssize_t i, k
    for i in range(len(particles)):
        d = <dict>particles[i].__dict__
        k = 4 * i
        if <Py_ssize_t>states[k] != <Py_ssize_t>d["_version"] or \
                <Py_ssize_t>states[k + 1] != <Py_ssize_t>d["num_real_particles"] or \
                <Py_ssize_t>states[k + 2] != len(<dict>d["properties"]) or \
                <Py_ssize_t>states[k + 3] != len(<dict>d["constants"]):
            return i
    return -1
