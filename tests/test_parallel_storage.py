"""Tests of psph.parallel.storage, packing and periodic: in-place resizing, records, domains."""

import numpy as np
import pytest

from psph.base.buffers import cache_offset
from psph.base.utils import get_particle_array
from psph.parallel.packing import (
    array_from_schema,
    as_bytes,
    from_bytes,
    pack,
    record_dtype,
    schema,
)
from psph.parallel.storage import move_particles, set_count, truncate, write_particles


def make(n=10):
    pa = get_particle_array(name="f", x=np.arange(n) * 1.0, h=0.1,
                            sig={"data": np.arange(2 * n) * 1.0, "stride": 2},
                            k={"data": np.arange(n), "type": "int", "default": -1})
    return pa


def test_set_count_keeps_the_prefix_and_grows_in_place():
    pa = make()
    v0 = pa.version
    set_count(pa, 12, keep=10)
    assert pa.version > v0
    assert pa.properties["x"][:10].tolist() == list(range(10)) and pa.properties["sig"].size == 24
    write_particles(pa, slice(10, None), pack(make(2), np.arange(2), record_dtype(pa, ["x"])))
    assert pa.properties["x"][10:].tolist() == [0.0, 1.0]
    assert pa.properties["k"][10:].tolist() == [-1, -1]  # not in the records: the default
    pa.align_particles()
    assert pa.num_real_particles == 12
    buf = pa.properties["x"].base
    truncate(pa, 4)  # shrinking is a view of the same buffer
    assert pa.properties["x"].base is buf and pa.get_number_of_particles() == 4
    set_count(pa, 8, keep=4)  # growing within the spare room too
    assert pa.properties["x"].base is buf and pa.properties["x"][:4].tolist() == [0, 1, 2, 3]
    set_count(pa, 1000, keep=8)  # beyond the room: a new buffer, prefix copied
    assert pa.properties["x"].base is not buf and pa.properties["x"][:4].tolist() == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="cannot keep 2000"):
        set_count(pa, 3000, keep=2000)


def test_user_buffers_are_never_grown_into():
    big = np.arange(100.0)
    pa = make(5)
    pa.properties["x"] = big[:5]
    set_count(pa, 6, keep=5)
    assert pa.properties["x"].base is not big and big[5] == 5.0


def test_move_particles_and_particle_array_methods_on_views():
    pa = make()
    set_count(pa, 10, keep=10)
    move_particles(pa, np.array([8, 9]), np.array([0, 1]))
    assert pa.properties["x"][:2].tolist() == [8.0, 9.0]
    assert pa.properties["sig"][:4].tolist() == [16, 17, 18, 19]
    pa.remove_particles([2, 3])
    pa.add_particles(x=[42.0])
    assert pa.get_number_of_particles() == 9 and pa.properties["x"][-1] == 42.0


def test_records_round_trip_through_bytes_and_schema():
    pa = make()
    dt = record_dtype(pa, ["k", "sig", "x"])
    assert dt.names == ("k", "sig", "x") and dt["sig"].shape == (2,)
    rec = pack(pa, np.array([3, 1]), dt)
    back = from_bytes(as_bytes(rec).copy(), dt)
    assert back["x"].tolist() == [3.0, 1.0] and back["sig"].tolist() == [[6, 7], [2, 3]]
    empty = array_from_schema(schema(pa))
    assert empty.get_number_of_particles() == 0
    assert empty.stride["sig"] == 2 and empty.k.dtype == np.int32
    assert empty.default_values["k"] == -1
    with pytest.raises(KeyError, match="'f' has no property 'nope'"):
        record_dtype(pa, ["nope"])


def test_domains_are_read_in_both_forms():
    from types import SimpleNamespace

    from psph.parallel.periodic import PeriodicBox, periodicity

    a = periodicity(PeriodicBox(xmin=-1.0, xmax=2.0, periodic_in_x=True), 2)
    b = periodicity(SimpleNamespace(periodic=(True, False, False), lo=[-1.0, 0, 0],
                                    hi=[2.0, 5, 5]), 2)
    for p in (a, b):
        assert p.periodic.tolist() == [True, False] and p.length.tolist() == [3.0, 0.0]
        assert p.shifts().tolist() == [[0.0, 0.0], [-3.0, 0.0], [3.0, 0.0]]
    with pytest.raises(TypeError, match="expected the attributes periodic_in_x"):
        periodicity(object(), 2)


def test_grown_buffers_start_in_different_cache_sets():
    # Arrivals that outgrow the room (migration's set_count) get new buffers.
    # Big ones come from mmap, page-aligned: placed as they come, every
    # property would start at the same address modulo 4 KiB, and a pass
    # streaming them would miss the L1 at each step (4x slower stage updates
    # on the 3D dam break's column rank). 45 MB buffers, never touched.
    names = ["x", "y", "z", "u", "v", "w", "rho", "m"]
    pa = get_particle_array(name="f", **{p: np.arange(10.0) for p in names})
    set_count(pa, 4_500_000, keep=10)
    offsets = {p: cache_offset(arr) for p, arr in pa.properties.items()}
    assert len(set(offsets.values())) == len(offsets), offsets
    assert all(pa.properties[p][:10].tolist() == list(range(10)) for p in names)
    assert all(arr.flags.c_contiguous for arr in pa.properties.values())
    truncate(pa, 10)  # back within the same storage
    assert {p: cache_offset(arr) for p, arr in pa.properties.items()} == offsets
