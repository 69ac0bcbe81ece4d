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

cnp.import_array()


cdef inline void _freeze_into(dict arrays, object keep, list frozen):
    cdef cnp.ndarray a
    for name, arr in arrays.items():
        if keep is not None and name in keep:
            continue
        if not isinstance(arr, cnp.ndarray):
            continue
        a = <cnp.ndarray>arr
        if cnp.PyArray_FLAGS(a) & cnp.NPY_ARRAY_WRITEABLE:
            cnp.PyArray_CLEARFLAGS(a, cnp.NPY_ARRAY_WRITEABLE)
            frozen.append(a)


def freeze(list particles, dict writable):
    """Clear the writeable flag of every property and constant array of the
    ``particles`` (ParticleArrays), except the properties and constants
    ``writable`` names per array name. Returns the arrays whose flag this cleared (for
    :func:`thaw`) and each array's state, ``(version, number of real
    particles, number of properties, number of constants)``, for
    :func:`changed`."""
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
        states.append((d["_version"], d["num_real_particles"], len(props), len(consts)))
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
    cdef Py_ssize_t i
    for i in range(len(particles)):
        d = <dict>particles[i].__dict__
        if states[i] != (d["_version"], d["num_real_particles"], len(<dict>d["properties"]),
                         len(<dict>d["constants"])):
            return i
    return -1
