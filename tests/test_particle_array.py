"""Tests of psph.base.particle_array.ParticleArray."""

import copy
import pickle

import numpy as np
import pytest

from psph.base.particle_array import (
    BOOKKEEPING,
    DEFAULT_OUTPUT,
    Ghost,
    Local,
    ParticleArray,
    Remote,
    _order_after_removal,
)


def make_strided(n=5, name="fluid"):
    """An array whose stride-3 ``a`` and stride-9 ``M`` encode the particle's ``x``.

    Particle i has x = i, a = 3*i + (0, 1, 2), M = 9*i + (0 .. 8), so any
    mix-up of the particles between properties shows in :func:`check_follow`.
    """
    x = np.arange(n, dtype=float)
    return ParticleArray(
        name,
        x=x,
        a={"data": 3 * np.repeat(x, 3) + np.tile(np.arange(3), n), "stride": 3},
        M={"data": 9 * np.repeat(x, 9) + np.tile(np.arange(9), n), "stride": 9},
        k={"data": np.arange(n) * 10, "type": "int"},
    )


def check_follow(pa):
    """Every property of each particle belongs to the same original particle."""
    n = pa.get_number_of_particles()
    x = pa.properties["x"]
    assert pa.properties["a"].shape == (3 * n,) and pa.properties["M"].shape == (9 * n,)
    np.testing.assert_array_equal(pa.properties["a"].reshape(-1, 3), 3 * x[:, None] + np.arange(3))
    np.testing.assert_array_equal(pa.properties["M"].reshape(-1, 9), 9 * x[:, None] + np.arange(9))
    np.testing.assert_array_equal(pa.properties["k"], 10 * x)
    np.testing.assert_array_equal(pa.properties["gid"], x)


def check_aligned(pa):
    """Local particles first and num_real_particles counts them."""
    nreal = pa.get_number_of_particles(real=True)
    assert nreal == np.count_nonzero(pa.properties["tag"] == Local)
    tag = pa.properties["tag"]
    assert np.all(tag[:nreal] == Local) and np.all(tag[nreal:] != Local)


# -- construction -----------------------------------------------------------


def test_construct_from_arrays_copies_data():
    x = np.array([0.0, 1.0, 2.0])
    pa = ParticleArray("fluid", x=x, y=[5.0, 6.0, 7.0])
    assert pa.name == "fluid"
    assert pa.get_number_of_particles() == 3 and len(pa) == 3
    np.testing.assert_array_equal(pa.properties["y"], [5.0, 6.0, 7.0])
    x[0] = 99.0
    assert pa.properties["x"][0] == 0.0  # the array owns a copy
    assert pa.properties["x"].flags.c_contiguous and pa.properties["x"].dtype == np.float64


def test_integer_data_is_double_unless_asked():
    # As in PySPH, a property is double unless its dict asks for a type.
    pa = ParticleArray(x=np.arange(4), n=[1, 2, 3, 4])
    assert pa.properties["x"].dtype == np.float64 and pa.n.dtype == np.float64
    assert pa.get_property_type("x") == "double"


@pytest.mark.parametrize("type_, dtype", [
    ("int", np.int32), ("long", np.int64), ("unsigned int", np.uint32),
    ("unsigned long", np.uint64), ("float", np.float32), ("double", np.float64),
    (np.int32, np.int32), ("int64", np.int64),
])
def test_dict_spec_types(type_, dtype):
    pa = ParticleArray(x=[0.0, 1.0], k={"data": [3, 4], "type": type_})
    assert pa.properties["k"].dtype == dtype
    np.testing.assert_array_equal(pa.properties["k"], [3, 4])


def test_dict_spec_stride_and_default():
    pa = ParticleArray(
        x=[0.0, 1.0],
        v={"data": np.arange(6.0), "stride": 3, "default": [7.0, 8.0, 9.0]},
        flag={"type": "int", "default": 5},
    )
    assert pa.stride["v"] == 3 and pa.properties["v"].shape == (6,)
    np.testing.assert_array_equal(pa.flag, [5, 5])  # no data: filled with the default
    pa.add_particles(x=[2.0])
    np.testing.assert_array_equal(pa.properties["v"][6:], [7.0, 8.0, 9.0])
    assert pa.flag[2] == 5 and pa.flag.dtype == np.int32


def test_dict_spec_unknown_key():
    with pytest.raises(ValueError, match=r"'x'.*unknown keys.*'strid'"):
        ParticleArray(x={"data": [1.0], "strid": 3})


def test_one_particle_data_broadcasts():
    pa = ParticleArray(x=[1.0, 2.0, 3.0], h=0.1, m=[2.0],
                       a={"data": [1.0, 2.0, 3.0], "stride": 3})
    np.testing.assert_array_equal(pa.properties["h"], [0.1] * 3)
    np.testing.assert_array_equal(pa.properties["m"], [2.0] * 3)
    np.testing.assert_array_equal(pa.properties["a"], [1.0, 2.0, 3.0] * 3)
    only_scalars = ParticleArray(h=0.5)
    assert only_scalars.get_number_of_particles() == 1 and only_scalars.h[0] == 0.5


def test_unequal_lengths_name_properties():
    with pytest.raises(ValueError, match=r"'f'.*unequal.*x: 3.*y: 2"):
        ParticleArray("f", x=[1.0, 2.0, 3.0], y=[1.0, 2.0])


def test_one_particle_array_beside_empty_is_an_error():
    with pytest.raises(ValueError, match=r"unequal.*x: 0.*y: 1"):
        ParticleArray("f", x=[], y=[1.0])
    assert ParticleArray(x=[], h=0.1).h.size == 0  # a scalar still broadcasts


def test_stride_must_divide_data():
    with pytest.raises(ValueError, match=r"'a'.*7 values.*stride 3"):
        ParticleArray(x=[1.0, 2.0], a={"data": np.zeros(7), "stride": 3})


@pytest.mark.parametrize("stride", [0, -1, 1.5, True, "3"])
def test_bad_stride(stride):
    with pytest.raises(ValueError, match=r"'a'.*stride"):
        ParticleArray(a={"data": np.zeros(6), "stride": stride})


@pytest.mark.parametrize("data", [["a", "b"], [1 + 2j, 3.0], [object(), object()]])
def test_non_numeric_data_is_type_error(data):
    with pytest.raises(TypeError, match=r"'bad'"):
        ParticleArray("f", x=[0.0, 1.0], bad=data)


def test_integer_property_checks_values():
    with pytest.raises(TypeError, match=r"'k'.*non-integer"):
        ParticleArray(k={"data": [1.0, 2.5], "type": "int"})
    with pytest.raises(TypeError, match=r"'k'.*non-integer"):
        ParticleArray(x=[0.0, 1.0], k={"data": np.nan, "type": "long"})
    with pytest.raises(TypeError, match=r"'k'.*fit"):
        ParticleArray(k={"data": [2**40], "type": "int"})
    with pytest.raises(TypeError, match=r"'k'.*fit"):
        ParticleArray(k={"data": [-1], "type": "unsigned int"})
    pa = ParticleArray(k={"data": [1.0, 2.0], "type": "int"})  # integral floats are fine
    np.testing.assert_array_equal(pa.properties["k"], [1, 2])


def test_unsupported_type_names_property():
    with pytest.raises(TypeError, match=r"'k'.*unsupported type 'integer'"):
        ParticleArray(k={"data": [1], "type": "integer"})
    with pytest.raises(TypeError, match=r"'k'.*unsupported type"):
        ParticleArray(k={"data": [1], "type": np.complex128})


@pytest.mark.parametrize("bad", ["1x", "a-b", "copy", "stride", "num_real_particles"])
def test_bad_property_names(bad):
    pa = ParticleArray("f", x=[1.0])
    with pytest.raises(ValueError, match=repr(bad)):
        pa.add_property(bad)


def test_name_must_be_string():
    with pytest.raises(TypeError, match="name"):
        ParticleArray(["x"])


# -- bookkeeping --------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 4])
def test_bookkeeping_defaults(n):
    pa = ParticleArray(x=np.zeros(n))
    assert set(BOOKKEEPING) <= set(pa.properties)
    assert pa.tag.dtype == np.int32 and pa.pid.dtype == np.int32 and pa.gid.dtype == np.int64
    np.testing.assert_array_equal(pa.properties["tag"], np.zeros(n))
    np.testing.assert_array_equal(pa.properties["pid"], np.zeros(n))
    np.testing.assert_array_equal(pa.properties["gid"], np.arange(n))
    assert all(pa.stride[p] == 1 for p in BOOKKEEPING)
    assert pa.get_number_of_particles(real=True) == n


def test_bookkeeping_types_are_fixed():
    pa = ParticleArray(x=[0.0, 1.0], gid=[10.0, 11.0], tag={"data": [0, 0], "type": "double"})
    assert pa.properties["gid"].dtype == np.int64 and pa.properties["tag"].dtype == np.int32
    np.testing.assert_array_equal(pa.properties["gid"], [10, 11])
    with pytest.raises(ValueError, match="'tag'"):
        ParticleArray(tag={"data": [0, 0], "stride": 2})


def test_default_particle_tag():
    pa = ParticleArray("ghosts", default_particle_tag=Ghost, x=[0.0, 1.0])
    np.testing.assert_array_equal(pa.properties["tag"], [Ghost, Ghost])
    assert pa.get_number_of_particles(real=True) == 0
    pa.extend(2)
    np.testing.assert_array_equal(pa.properties["tag"], [Ghost] * 4)
    np.testing.assert_array_equal(pa.properties["gid"], [0, 1, 2, 3])


def test_construction_aligns_tags():
    pa = ParticleArray(x=[0.0, 1.0, 2.0, 3.0, 4.0], tag=[Remote, Local, Ghost, Local, Remote])
    np.testing.assert_array_equal(pa.properties["x"], [1.0, 3.0, 0.0, 2.0, 4.0])
    np.testing.assert_array_equal(pa.properties["gid"], [1, 3, 0, 2, 4])
    assert pa.get_number_of_particles(real=True) == 2
    check_aligned(pa)


# -- attributes ---------------------------------------------------------------


def test_attribute_is_the_property_array():
    pa = ParticleArray(x=[1.0, 2.0])
    assert pa.x is pa.properties["x"] and pa.get("x") is pa.x and pa.get_carray("x") is pa.x
    assert "x" in dir(pa) and pa.has_array("x") and not pa.has_array("y")
    assert pa.property_names() == ["x", "tag", "pid", "gid"]


def test_in_place_assignment():
    pa = make_strided(2)
    x, a, version = pa.x, pa.a, pa.version
    pa.x = [5.0, 6.0]
    pa.a = np.ones((2, 3))  # any shape with the right number of values
    pa.x += 1.0
    pa.k = 7  # one value broadcasts
    assert pa.x is x and pa.a is a
    np.testing.assert_array_equal(x, [6.0, 7.0])
    np.testing.assert_array_equal(a, np.ones(6))
    np.testing.assert_array_equal(pa.k, [7, 7])
    assert pa.version == version  # no pointer moved


def test_wrong_assignment():
    pa = make_strided(2, name="f")
    with pytest.raises(ValueError, match=r"'f'.*'x'.*3 values.*2 values"):
        pa.x = [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match=r"'a'.*2 values.*6 values"):
        pa.a = [1.0, 2.0]
    with pytest.raises(TypeError, match=r"'k'.*non-integer"):
        pa.k = [1.5, 2.0]
    with pytest.raises(TypeError, match=r"'x'"):
        pa.x = ["a", "b"]
    with pytest.raises(TypeError, match=r"'x'"):
        pa.x = [1j, 2.0]
    np.testing.assert_array_equal(pa.x, [0.0, 1.0])  # unchanged by the failures


def test_unknown_attributes():
    pa = ParticleArray("f", x=[1.0])
    with pytest.raises(AttributeError, match=r"'f'.*'rho'"):
        _ = pa.rho
    with pytest.raises(AttributeError, match=r"'f'.*'rhoo'"):
        pa.rhoo = 1.0  # a typo must not create a silent attribute
    pa._cache = 3  # private attributes are the caller's business
    assert pa._cache == 3
    pa.name = "g"
    assert pa.name == "g"


def test_get_and_set():
    pa = ParticleArray(x=[1.0, 2.0, 3.0], y=[4.0, 5.0, 6.0], tag=[0, 0, 1],
                       constants={"c0": 10.0})
    x, y = pa.get("x", "y", only_real_particles=False)
    assert x is pa.properties["x"] and y is pa.properties["y"]
    # PySPH's default: the real particles, a view (a PySPH post_process sums
    # over them after an evaluator added periodic ghosts)
    x = pa.get("x")
    np.testing.assert_array_equal(x, [1.0, 2.0])
    x[0] = -1.0
    assert pa.x[0] == -1.0
    assert pa.get("c0")[0] == 10.0
    assert pa.get() is None
    with pytest.raises(KeyError, match=r"no property 'z'"):
        pa.get("x", "z")
    pa.set(x=[7.0, 8.0, 9.0], c0=3.0)
    np.testing.assert_array_equal(pa.properties["x"], [7.0, 8.0, 9.0])
    assert pa.c0[0] == 3.0
    with pytest.raises(KeyError, match="'nope'"):
        pa.set(x=0.0, nope=1.0)
    assert pa.x[0] == 7.0  # nothing was written


def test_attributes_are_the_real_particles():
    """As PySPH's: ``pa.x`` stops after the real particles (tag 0), a view."""
    pa = ParticleArray("f", x=[1.0, 2.0, 3.0, 4.0], tag=[0, 1, 0, 2],
                       a={"data": np.arange(12.0), "stride": 3})
    assert pa.num_real_particles == 2
    np.testing.assert_array_equal(pa.x, [1.0, 3.0])
    assert pa.a.size == 6 and np.shares_memory(pa.a, pa.properties["a"])
    np.testing.assert_array_equal(pa.a, pa.get("a"))
    pa.x[:] += 10.0  # writes through the view change the real particles only
    np.testing.assert_array_equal(pa.properties["x"], [11.0, 13.0, 2.0, 4.0])
    pa.x = 0.5  # a scalar: the real particles
    np.testing.assert_array_equal(pa.properties["x"], [0.5, 0.5, 2.0, 4.0])
    pa.x = [5.0, 6.0]  # one value per real particle
    np.testing.assert_array_equal(pa.properties["x"], [5.0, 6.0, 2.0, 4.0])
    pa.a = np.ones((2, 3))  # stride 3: three values per real particle
    np.testing.assert_array_equal(pa.properties["a"], [1.0] * 6 + [3.0, 4.0, 5.0, 9.0, 10.0, 11.0])
    pa.x = [7.0, 8.0, 9.0, 10.0]  # one value per particle: all of them
    np.testing.assert_array_equal(pa.properties["x"], [7.0, 8.0, 9.0, 10.0])
    pa.set(x=-1.0)
    np.testing.assert_array_equal(pa.properties["x"], [-1.0, -1.0, 9.0, 10.0])
    with pytest.raises(ValueError, match=r"'x'.*3 values.*2 values.*4 for all"):
        pa.x = [1.0, 2.0, 3.0]
    pa.remove_tagged_particles(Remote)
    pa.remove_tagged_particles(Ghost)
    assert pa.x is pa.properties["x"]  # no copies or ghosts: the whole array


# -- constants ----------------------------------------------------------------


def test_constants():
    pa = ParticleArray("f", x=[1.0, 2.0], constants={"g": [0.0, -9.81], "count": 3})
    np.testing.assert_array_equal(pa.g, [0.0, -9.81])
    assert pa.g.dtype == np.float64 and pa.count.dtype == np.int64
    g = pa.g
    pa.g = [1.0, 2.0]
    assert pa.g is g and pa.g[1] == 2.0
    with pytest.raises(ValueError, match=r"constant 'g'.*3 values"):
        pa.g = [1.0, 2.0, 3.0]
    pa.add_particles(x=[3.0])
    assert pa.g.size == 2  # constants are not per particle
    with pytest.raises(ValueError, match=r"'x'.*clashes"):
        pa.add_constant("x", 1.0)
    with pytest.raises(ValueError, match=r"'g'.*constant"):
        pa.add_property("g")
    with pytest.raises(TypeError, match=r"constant 's'"):
        pa.add_constant("s", "abc")


# -- add_property ---------------------------------------------------------------


def test_add_property_existing():
    pa = ParticleArray("f", x=[1.0, 2.0], k={"data": [1, 2], "type": "int"},
                       a={"data": np.zeros(6), "stride": 3})
    k = pa.properties["k"]
    pa.add_property("k", data=[5, 6], default=9)  # keeps type and array
    assert pa.properties["k"] is k and pa.default_values["k"] == 9
    np.testing.assert_array_equal(pa.properties["k"], [5, 6])
    pa.add_property("a", default=1.0)  # keeps stride 3
    assert pa.stride["a"] == 3
    with pytest.raises(ValueError, match=r"'k'.*exists with type 'int'"):
        pa.add_property("k", type="double")
    with pytest.raises(ValueError, match=r"'a'.*stride 3"):
        pa.add_property("a", stride=9)


def test_add_property_new():
    pa = ParticleArray("f", x=[1.0, 2.0])
    version = pa.version
    pa.add_property("rho", default=1000.0)
    pa.add_property("v", stride=3, data=np.arange(6.0))
    pa.add_property("s", data=2.0)
    assert pa.version > version
    np.testing.assert_array_equal(pa.properties["rho"], [1000.0, 1000.0])
    np.testing.assert_array_equal(pa.s, [2.0, 2.0])
    with pytest.raises(ValueError, match=r"'w'.*3 values.*2 particles"):
        pa.add_property("w", data=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"'d'.*default has 2 values"):
        pa.add_property("d", stride=3, default=[1.0, 2.0])


def test_add_property_with_data_to_empty_array_sizes_it():
    pa = ParticleArray("f")
    pa.add_property("x", data=[1.0, 2.0, 3.0])
    assert pa.get_number_of_particles() == 3
    np.testing.assert_array_equal(pa.properties["gid"], [0, 1, 2])
    np.testing.assert_array_equal(pa.properties["tag"], [0, 0, 0])
    assert pa.get_number_of_particles(real=True) == 3


def test_remove_property():
    pa = ParticleArray("f", x=[1.0], rho=[2.0])
    pa.set_output_arrays(["x", "rho"])
    pa.set_lb_props(["x", "rho", "gid"])
    pa.remove_property("rho")
    assert "rho" not in pa.properties and pa.output_property_arrays == ["x"]
    assert pa.get_lb_props() == ["x", "gid"]
    with pytest.raises(ValueError, match="'tag'"):
        pa.remove_property("tag")
    with pytest.raises(KeyError, match="'rho'"):
        pa.remove_property("rho")


# -- stride 3 and 9 through particle operations ---------------------------------


def test_strided_add_particles():
    pa = make_strided(3)
    pa.add_particles(x=[3.0, 4.0], a=[9, 10, 11, 12, 13, 14],
                     M=np.arange(27, 45).reshape(2, 9), k=[30, 40])
    assert pa.get_number_of_particles() == 5
    check_follow(pa)


def test_strided_remove_particles():
    pa = make_strided(6)
    pa.remove_particles([4, 1, 1])
    # PySPH's order: the last particle takes each hole, from the highest down.
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 5.0, 2.0, 3.0])
    check_follow(pa)


def test_strided_extract_particles():
    pa = make_strided(6)
    sub = pa.extract_particles([5, 0, 3])
    np.testing.assert_array_equal(sub.x, [5.0, 0.0, 3.0])
    assert sub.stride == pa.stride
    check_follow(sub)


def test_strided_reorder():
    pa = make_strided(5)
    pa.reorder([3, 0, 4, 2, 1])
    np.testing.assert_array_equal(pa.properties["x"], [3.0, 0.0, 4.0, 2.0, 1.0])
    check_follow(pa)


def test_strided_align():
    pa = make_strided(6)
    pa.set_tag(Remote, [0, 2])
    a = pa.properties["a"]
    pa.align_particles()
    assert pa.properties["a"] is a  # permuted in place
    np.testing.assert_array_equal(pa.properties["x"], [1.0, 3.0, 4.0, 5.0, 0.0, 2.0])
    check_follow(pa)


# -- add_particles ----------------------------------------------------------------


def test_add_particles_defaults_and_gids():
    pa = ParticleArray("f", x=[0.0, 1.0], rho={"data": [1.0, 2.0], "default": 1000.0},
                       k={"data": [3, 4], "type": "int", "default": -1})
    version = pa.version
    pa.add_particles(x=[2.0, 3.0])
    assert pa.version > version
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(pa.properties["rho"], [1.0, 2.0, 1000.0, 1000.0])
    np.testing.assert_array_equal(pa.properties["k"], [3, 4, -1, -1])
    np.testing.assert_array_equal(pa.properties["gid"], [0, 1, 2, 3])
    np.testing.assert_array_equal(pa.properties["tag"], [0] * 4)
    pa.remove_particles([0, 3])
    pa.add_particles(x=[4.0, 5.0])
    assert len(np.unique(pa.properties["gid"])) == pa.get_number_of_particles() == 4
    pa.add_particles(x=[6.0], gid=[100])  # given gids are kept
    assert pa.properties["gid"][-1] == 100


def test_add_particles_unknown_property():
    pa = ParticleArray("fluid", x=[0.0])
    with pytest.raises(KeyError, match=r"'fluid'.*'rhoo'"):
        pa.add_particles(x=[1.0], rhoo=[1.0])
    assert pa.get_number_of_particles() == 1


def test_add_particles_bad_input_changes_nothing():
    pa = make_strided(2, name="f")
    version = pa.version
    with pytest.raises(ValueError, match=r"unequal.*'x': 2.*'k': 1"):
        pa.add_particles(x=[1.0, 2.0], k=[1])
    with pytest.raises(ValueError, match=r"'a'.*4 values.*stride 3"):
        pa.add_particles(x=[1.0], a=[1.0, 2.0, 3.0, 4.0])
    with pytest.raises(TypeError, match=r"'k'.*non-integer"):
        pa.add_particles(x=[1.0], k=[1.5])
    with pytest.raises(TypeError, match=r"'k'.*non-integer"):
        pa.add_particles(x=[1.0], k=[np.inf])
    with pytest.raises(TypeError, match=r"'x'"):
        pa.add_particles(x=["a"])
    with pytest.raises(TypeError, match=r"'x'"):
        pa.add_particles(x=[1j])
    assert pa.get_number_of_particles() == 2 and pa.version == version
    check_follow(pa)


def test_add_nothing():
    pa = ParticleArray(x=[0.0])
    version = pa.version
    pa.add_particles()
    pa.add_particles(x=[])
    pa.extend(0)
    assert pa.get_number_of_particles() == 1 and pa.version == version


def test_add_particles_mixed_tags_align():
    pa = ParticleArray("f", x=[0.0, 1.0, 2.0])
    pa.add_particles(x=[3.0, 4.0, 5.0, 6.0], tag=[Remote, Local, Ghost, Local])
    # locals first, each tag keeps its order
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 1.0, 2.0, 4.0, 6.0, 3.0, 5.0])
    np.testing.assert_array_equal(pa.properties["gid"], [0, 1, 2, 4, 6, 3, 5])
    assert pa.get_number_of_particles(real=True) == 5
    assert pa.get_number_of_particles() == 7
    check_aligned(pa)


def test_add_particles_without_align():
    pa = ParticleArray("f", x=[0.0])
    pa.add_particles(align=False, x=[1.0, 2.0], tag=[Remote, Local])
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 1.0, 2.0])
    pa.align_particles()
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 2.0, 1.0])
    assert pa.get_number_of_particles(real=True) == 2


def test_set_tag_then_align():
    pa = ParticleArray("f", x=np.arange(6.0))
    pa.set_tag(Remote, [1, 4])
    pa.set_tag(Ghost, np.array([False, False, True, False, False, False]))
    # set_tag does not move particles, so the indices above stay valid
    np.testing.assert_array_equal(pa.properties["tag"], [0, 1, 2, 0, 1, 0])
    pa.align_particles()
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 3.0, 5.0, 1.0, 2.0, 4.0])
    np.testing.assert_array_equal(pa.properties["tag"], [0, 0, 0, 1, 2, 1])
    assert pa.get_number_of_particles(real=True) == 3
    pa.set_tag(Local)
    pa.align_particles()
    assert pa.get_number_of_particles(real=True) == 6
    with pytest.raises(IndexError, match="set_tag"):
        pa.set_tag(Remote, [6])


def test_set_pid():
    pa = ParticleArray(x=[0.0, 1.0])
    pa.set_pid(3)
    np.testing.assert_array_equal(pa.properties["pid"], [3, 3])


# -- removing particles ------------------------------------------------------------


def test_remove_particles():
    pa = ParticleArray("f", x=np.arange(5.0))
    version = pa.version
    pa.remove_particles(np.array([3, 0]))
    assert pa.version > version
    # As PySPH: 4 fills the hole at 3, then (the new last) fills the one at 0.
    np.testing.assert_array_equal(pa.properties["x"], [4.0, 1.0, 2.0])
    np.testing.assert_array_equal(pa.properties["gid"], [4, 1, 2])
    pa.remove_particles(np.array([True, False, True]))  # a boolean mask
    np.testing.assert_array_equal(pa.properties["x"], [1.0])
    tail = ParticleArray("t", x=np.arange(4.0))
    tail.remove_particles([3, 2])  # the tail: nothing moves
    np.testing.assert_array_equal(tail.x, [0.0, 1.0])
    version = pa.version
    pa.remove_particles([])
    assert pa.version == version
    with pytest.raises(IndexError, match=r"'f'.*remove_particles"):
        pa.remove_particles([1])
    with pytest.raises(IndexError, match=r"remove_particles"):
        pa.remove_particles([-1])
    with pytest.raises(IndexError, match=r"mask"):
        pa.remove_particles([True, False])
    with pytest.raises(TypeError, match=r"integers"):
        pa.remove_particles([0.5])
    np.testing.assert_array_equal(pa.properties["x"], [1.0])


def test_remove_tagged_particles():
    pa = ParticleArray("f", x=np.arange(6.0), tag=[0, 1, 2, 1, 0, 2])
    pa.remove_tagged_particles(Remote)
    # Aligned at creation to x = 0 4 1 2 3 5; PySPH's removal fills 2 with 5.
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 4.0, 5.0, 2.0])
    np.testing.assert_array_equal(pa.properties["tag"], [0, 0, 2, 2])
    pa.remove_tagged_particles(Ghost)
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 4.0])
    assert pa.get_number_of_particles(real=True) == 2
    pa.remove_tagged_particles(Remote)
    assert pa.get_number_of_particles() == 2


def test_resize():
    pa = ParticleArray("f", x=np.arange(4.0))
    pa.resize(2)
    np.testing.assert_array_equal(pa.properties["x"], [0.0, 1.0])
    pa.resize(3)
    np.testing.assert_array_equal(pa.properties["gid"], [0, 1, 2])
    assert pa.properties["x"][2] == 0.0
    with pytest.raises(ValueError, match=r"'f'.*resize"):
        pa.resize(-1)


# -- extract, copy, append ---------------------------------------------------------------


def test_extract_particles_props_subset():
    pa = ParticleArray("f", x=np.arange(4.0), y=np.arange(4.0) + 10,
                       rho={"data": np.arange(4.0) + 20, "default": 1000.0},
                       k={"data": [1, 2, 3, 4], "type": "int"}, constants={"c": 2.0})
    pa.set_output_arrays(["x", "y", "k"])
    sub = pa.extract_particles([3, 1, 3], props=["x", "rho", "k"])
    assert set(sub.properties) == {"x", "rho", "k"} | set(BOOKKEEPING)
    np.testing.assert_array_equal(sub.x, [3.0, 1.0, 3.0])
    np.testing.assert_array_equal(sub.rho, [23.0, 21.0, 23.0])
    np.testing.assert_array_equal(sub.gid, [3, 1, 3])
    assert sub.k.dtype == np.int32 and sub.default_values["rho"] == 1000.0
    assert sub.output_property_arrays == ["x", "k"]
    assert sub.c[0] == 2.0 and sub.c is not pa.c
    sub.x[0] = -1.0
    assert pa.properties["x"][3] == 3.0
    with pytest.raises(KeyError, match="'nope'"):
        pa.extract_particles([0], props=["nope"])
    with pytest.raises(IndexError, match="extract_particles"):
        pa.extract_particles([4])


def test_extract_particles_into_dest():
    pa = ParticleArray("f", x=np.arange(4.0))
    pa.set_tag(Remote, [1])  # not aligned, so index 1 is the remote one
    dest = ParticleArray("d", x=[100.0])
    out = pa.extract_particles([1, 0], dest_array=dest)
    assert out is dest
    np.testing.assert_array_equal(dest.properties["x"], [100.0, 0.0, 1.0])  # realigned: local first
    assert dest.get_number_of_particles(real=True) == 2
    with pytest.raises(TypeError, match="dest_array"):
        pa.extract_particles([0], ["x"])


def test_copy_is_deep():
    pa = make_strided(4)
    pa.add_constant("c", [1.0, 2.0])
    pa.add_property("rho", default=1000.0)
    pa.set_output_arrays(["x", "a"])
    pa.set_lb_props(["x", "a", "M", "k", "rho", "tag", "pid", "gid"])
    pa.set_tag(Remote, [1])  # not aligned: the copy keeps the order
    c = pa.copy()
    np.testing.assert_array_equal(c.properties["tag"], pa.properties["tag"])
    assert c.get_number_of_particles(real=True) == pa.get_number_of_particles(real=True)
    check_follow(c)
    assert c.stride == pa.stride and c.default_values == pa.default_values
    assert c.output_property_arrays == ["x", "a"] and c.get_lb_props() == pa.get_lb_props()
    assert all(c.properties[p].dtype == pa.properties[p].dtype for p in pa.properties)
    for p in pa.properties:
        assert not np.shares_memory(c.properties[p], pa.properties[p])
    c.properties["a"][:] = -1.0
    c.c[:] = -1.0
    c.add_particles(x=[9.0])
    check_follow(pa)
    np.testing.assert_array_equal(pa.c, [1.0, 2.0])
    assert pa.get_number_of_particles() == 4


def test_pickle_and_deepcopy():
    pa = make_strided(3)
    pa.add_constant("c", 5.0)
    for other in (pickle.loads(pickle.dumps(pa)), copy.deepcopy(pa)):
        check_follow(other)
        assert other.c[0] == 5.0 and other.name == pa.name
        other.properties["x"][0] = 42.0
        assert pa.properties["x"][0] == 0.0


def test_append_parray():
    a = ParticleArray("a", x=[0.0, 1.0], rho={"data": [5.0, 6.0]}, constants={"c": 1.0})
    b = ParticleArray("b", x=[2.0, 3.0], gid=[10, 11], tag=[Remote, Local],
                      k={"data": [7, 8], "type": "int", "default": -1},
                      v={"data": np.arange(6.0), "stride": 3}, constants={"d": 2.0})
    a.append_parray(b)
    np.testing.assert_array_equal(a.properties["x"], [0.0, 1.0, 3.0, 2.0])
    np.testing.assert_array_equal(a.properties["gid"], [0, 1, 11, 10])
    np.testing.assert_array_equal(a.properties["rho"], [5.0, 6.0, 0.0, 0.0])
    # properties a lacked are added: defaults for its old particles
    np.testing.assert_array_equal(a.properties["k"], [-1, -1, 8, 7])
    assert a.properties["k"].dtype == np.int32 and a.stride["v"] == 3
    np.testing.assert_array_equal(a.properties["v"], [0, 0, 0, 0, 0, 0, 3, 4, 5, 0, 1, 2])
    assert "d" not in a.constants
    assert a.get_number_of_particles(real=True) == 3
    a.append_parray(b, update_constants=True)
    assert a.d[0] == 2.0 and a.get_number_of_particles() == 6
    n = a.get_number_of_particles()
    a.append_parray(ParticleArray("e", x=[]))
    assert a.get_number_of_particles() == n
    with pytest.raises(ValueError, match=r"'v'.*strides"):
        a.append_parray(ParticleArray("w", v={"data": np.zeros(4), "stride": 2}))
    with pytest.raises(TypeError, match="append_parray"):
        a.append_parray({"x": [1.0]})


def test_empty_clone_and_ensure_properties():
    pa = make_strided(3)
    pa.add_constant("c", 1.0)
    e = pa.empty_clone()
    assert e.get_number_of_particles() == 0 and e.name == pa.name
    assert list(e.properties) == list(pa.properties) and e.stride == pa.stride
    assert e.k.dtype == np.int32 and e.c[0] == 1.0
    e2 = pa.empty_clone(props=["a"])
    assert set(e2.properties) == {"a"} | set(BOOKKEEPING)
    e2.ensure_properties(pa, props=["M"])
    assert e2.stride["M"] == 9 and "k" not in e2.properties
    e2.ensure_properties(pa)
    assert set(e2.properties) == set(pa.properties)


def test_clear():
    pa = make_strided(3)
    pa.add_constant("c", 1.0)
    version = pa.version
    pa.clear()
    assert set(pa.properties) == set(BOOKKEEPING) and pa.get_number_of_particles() == 0
    assert pa.get_number_of_particles(real=True) == 0 and pa.version > version
    assert pa.c[0] == 1.0
    pa.add_particles(tag=[0])
    assert pa.properties["gid"][0] == 0


def test_copy_properties():
    dst = ParticleArray("d", x=np.zeros(4), y=np.zeros(4))
    src = ParticleArray("s", x=[1.0, 2.0], z=[3.0, 4.0])
    dst.copy_properties(src, start_index=1)
    np.testing.assert_array_equal(dst.x, [0.0, 1.0, 2.0, 0.0])
    np.testing.assert_array_equal(dst.y, np.zeros(4))


# -- output and load-balance arrays ---------------------------------------------------------


def test_output_arrays():
    pa = ParticleArray("f", x=[1.0], rho=[1.0], q=[1.0])
    assert pa.output_property_arrays == [p for p in DEFAULT_OUTPUT if p in pa.properties]
    pa.set_output_arrays(["x", "x", "rho"])
    assert pa.output_property_arrays == ["x", "rho"]
    pa.add_output_arrays(["q", "rho"])
    assert pa.output_property_arrays == ["x", "rho", "q"]
    with pytest.raises(KeyError, match=r"'f'.*'nope'"):
        pa.set_output_arrays(["x", "nope"])
    with pytest.raises(KeyError, match=r"'f'.*'nope'"):
        pa.add_output_arrays(["nope"])
    assert pa.output_property_arrays == ["x", "rho", "q"]


def test_get_property_arrays():
    pa = ParticleArray("f", x=[1.0, 2.0, 3.0], v={"data": np.arange(9.0), "stride": 3},
                       tag=[0, 0, 1])
    pa.set_output_arrays(["x"])
    real = pa.get_property_arrays()
    assert set(real) == set(pa.properties)
    np.testing.assert_array_equal(real["x"], [1.0, 2.0])
    np.testing.assert_array_equal(real["v"], np.arange(6.0))
    out = pa.get_property_arrays(all=False, only_real=False)
    assert list(out) == ["x"] and out["x"].size == 3


def test_lb_props():
    pa = ParticleArray("f", x=[1.0], rho=[1.0])
    assert pa.get_lb_props() == list(pa.properties)
    pa.set_lb_props(["x", "gid"])
    assert pa.get_lb_props() == ["x", "gid"]
    with pytest.raises(KeyError, match="'nope'"):
        pa.set_lb_props(["nope"])


# -- version, reorder -------------------------------------------------------------------


def test_version_bumps_on_resize():
    pa = ParticleArray("f", x=np.arange(4.0), tag=[0, 0, 0, 0])
    ops = [
        lambda: pa.add_particles(x=[9.0]),
        lambda: pa.extend(2),
        lambda: pa.remove_particles([0]),
        lambda: pa.remove_tagged_particles(Local),
        lambda: pa.resize(3),
        lambda: pa.add_property("rho"),
        lambda: pa.remove_property("rho"),
        lambda: pa.add_constant("c", 1.0),
        lambda: pa.reorder([2, 1, 0]),
    ]
    for op in ops:
        version = pa.version
        op()
        assert pa.version > version


def test_reorder():
    pa = ParticleArray("f", x=np.arange(5.0), tag=[0, 0, 1, 0, 0])
    x = pa.properties["x"]
    pa.reorder(np.array([4, 3, 2, 1, 0]))
    assert pa.properties["x"] is x  # in place
    # old 2 (remote) moves behind the locals, the locals keep the new order
    np.testing.assert_array_equal(pa.properties["x"], [4.0, 3.0, 1.0, 0.0, 2.0])
    assert pa.get_number_of_particles(real=True) == 4
    check_aligned(pa)


@pytest.mark.parametrize("order", [
    [0, 1, 2], [0, 1, 1, 2], [0, 1, 2, 4], [-1, 0, 1, 2], [0.0, 1.0, 2.0, 3.0],
    [[0, 1], [2, 3]][:1],
])
def test_reorder_rejects_non_permutation(order):
    pa = ParticleArray("f", x=np.arange(4.0))
    with pytest.raises(ValueError, match=r"'f'.*permutation"):
        pa.reorder(order)
    np.testing.assert_array_equal(pa.properties["x"], np.arange(4.0))


# -- zero particles ----------------------------------------------------------------------


def test_zero_particles_everything_works():
    pa = make_strided(0)
    assert pa.get_number_of_particles() == 0 and pa.get_number_of_particles(real=True) == 0
    pa.align_particles()
    pa.reorder([])
    pa.reorder(np.array([], dtype=np.int64))
    pa.remove_particles([])
    pa.remove_tagged_particles(Remote)
    pa.set_tag(Remote, [])
    pa.set_pid(1)
    pa.resize(0)
    pa.x = []
    pa.x = 1.0  # broadcast to nothing
    assert pa.extract_particles([]).get_number_of_particles() == 0
    c = pa.copy()
    assert c.get_number_of_particles() == 0 and c.stride == pa.stride
    pa.append_parray(c)
    assert pa.get_property_arrays()["a"].size == 0
    assert pa.get("x", only_real_particles=True).size == 0
    e = pa.empty_clone()
    e.append_parray(make_strided(2))
    check_follow(e)
    pa.add_particles(x=[0.0, 1.0], a=np.arange(6), M=np.arange(18), k=[0, 10])
    check_follow(pa)
    assert pa.get_number_of_particles(real=True) == 2
    pa.remove_particles([0, 1])
    assert pa.get_number_of_particles() == 0 and pa.a.size == 0 and pa.M.size == 0


def test_zero_particle_array_without_properties():
    pa = ParticleArray()
    assert pa.name == "" and set(pa.properties) == set(BOOKKEEPING)
    assert len(pa) == 0 and "n=0" in repr(pa)
    pa.extend(3)
    np.testing.assert_array_equal(pa.properties["gid"], [0, 1, 2])


# -- storage with spare room ------------------------------------------------------

def test_appending_one_at_a_time_grows_amortised():
    pa = ParticleArray("p", x={"data": np.zeros(0)}, acc={"stride": 3})
    pointers, version = set(), pa.version
    for i in range(2000):
        pa.add_particles(x=[float(i)], acc=[i, i, i])
        pointers.add(pa.properties["x"].ctypes.data)
    # A copy per append would give 2000 buffers; 25 % spare gives ~30.
    assert len(pointers) < 40
    assert pa.version > version
    assert np.array_equal(pa.properties["x"], np.arange(2000.0))
    assert np.array_equal(pa.acc.reshape(-1, 3)[:, 1], np.arange(2000.0))
    assert np.array_equal(pa.properties["gid"], np.arange(2000))


def test_removing_and_refilling_reuses_the_storage():
    pa = ParticleArray("p", x=np.arange(100.0), m=np.ones(100))
    pa.add_particles(x=np.arange(100.0, 110.0))       # now with spare room
    x_ptr, m_ptr = pa.properties["x"].ctypes.data, pa.properties["m"].ctypes.data
    # Dropping a tail (as a halo rebuild does) and appending again copies nothing.
    pa.remove_particles(np.arange(90, 110))
    pa.add_particles(x=np.arange(500.0, 515.0))
    assert pa.properties["x"].ctypes.data == x_ptr
    assert pa.properties["m"].ctypes.data == m_ptr
    want = np.concatenate([np.arange(90.0), np.arange(500.0, 515.0)])
    assert np.array_equal(pa.properties["x"], want)
    assert np.array_equal(pa.properties["m"], np.concatenate([np.ones(90), np.zeros(15)]))
    # Removing from the middle (as a migration does) moves the rest down in place.
    pa.remove_particles([0, 5, 50])
    assert pa.properties["x"].ctypes.data == x_ptr
    before = np.concatenate([np.arange(90.0), np.arange(500.0, 515.0)])
    keep = before[_order_after_removal(before.size, np.array([0, 5, 50]))]  # PySPH's order
    assert np.array_equal(pa.properties["x"], keep)
    assert pa.get_number_of_particles() == keep.size == len(pa.properties["gid"])
    # Shrinking and growing back within the room also keeps the storage.
    pa.resize(10)
    pa.resize(40)
    x = pa.properties["x"]
    assert x.ctypes.data == x_ptr and np.array_equal(x[:10], keep[:10])
    assert np.all(pa.properties["x"][10:] == 0.0)


def test_no_gpu_helper():
    # PySPH scripts test ``if pa.gpu:`` before pushing data to a device.
    assert ParticleArray("f", x=[1.0]).gpu is None


def test_append_parray_gives_fresh_gids_when_they_clash():
    """Two arrays made apart both number their particles from 0: appending
    one to the other keeps gids unique (PySPH's db_3d_yeh.py appends a sheet
    of fluid to the column); gids that do not clash are kept."""
    import numpy as np

    from psph.base.utils import get_particle_array

    a = get_particle_array(name="a", x=np.arange(3.0))
    b = get_particle_array(name="b", x=np.arange(4.0) + 10.0)
    a.append_parray(b)
    assert np.unique(a.properties["gid"]).size == 7
    np.testing.assert_array_equal(a.properties["gid"][:3], [0, 1, 2])
    c = get_particle_array(name="c", x=[20.0, 21.0])
    c.properties["gid"][:] = [100, 101]
    a.append_parray(c)
    np.testing.assert_array_equal(a.properties["gid"][-2:], [100, 101])


def test_pysph_s_per_array_helpers():
    """PySPH's set_to_zero, copy_over_properties, get_time/set_time,
    set_num_real_particles and update_backend; update_min_max says what to
    use instead."""
    pa = ParticleArray(name="fluid", x=[1.0, 2.0, 3.0], u=[4.0, 5.0, 6.0], x0=0.0,
                       tag=[0, 0, 1])
    pa.add_property("ab", stride=2, data=np.arange(6.0))
    pa.add_property("ab0", stride=2)
    pa.copy_over_properties({"x": "x0", "ab": "ab0"})  # all particles, with the stride
    assert pa.properties["x0"].tolist() == [1.0, 2.0, 3.0]
    assert pa.properties["ab0"].tolist() == list(np.arange(6.0))
    pa.set_to_zero(["u", "ab"])
    assert pa.properties["u"].tolist() == [0.0] * 3 and not pa.properties["ab"].any()
    with pytest.raises(ValueError, match="'x' has stride 1 and 'ab0' stride 2"):
        pa.copy_over_properties({"x": "ab0"})
    with pytest.raises(KeyError, match="no property 'y0'"):
        pa.copy_over_properties({"x": "y0"})
    with pytest.raises(KeyError, match="no property 'v'"):
        pa.set_to_zero(["v"])
    assert pa.get_time() == 0.0
    pa.set_time(0.25)
    assert pa.get_time() == 0.25
    assert pa.num_real_particles == 2
    pa.set_num_real_particles(3)
    assert pa.x.size == 3
    with pytest.raises(ValueError, match="set_num_real_particles"):
        pa.set_num_real_particles(4)
    pa.update_backend()
    pa.update_backend("cython")
    with pytest.raises(ValueError, match="only the Cython"):
        pa.update_backend("opencl")
    with pytest.raises(NotImplementedError, match=r"update_min_max .*pa\.x\.min\(\)"):
        pa.update_min_max()
    with pytest.raises(NotImplementedError, match="no OpenCL or CUDA"):
        pa.set_device_helper(None)


def test_resizing_its_own_views_looks_up_no_addresses(monkeypatch):
    """A resize finds each property's buffer by the view it cut from it
    (no address of any array looked up: that cost some 3 us a property, 30
    properties an array, at every halo rebuild and migration); a copy or a
    pickle, whose views are copies, checks addresses again and keeps its
    own values."""
    import psph.base.particle_array as module

    pa = ParticleArray("a", x=np.arange(6.0), v={"data": np.arange(12.0), "stride": 2})
    pa.extend(40)  # (buffers with room, the properties views cut from them)
    pa.resize(10)
    looked_up = []
    owner = module.storage_owner
    monkeypatch.setattr(module, "storage_owner", lambda a: looked_up.append(1) or owner(a))
    pa.resize(30)
    pa.resize(8)
    assert looked_up == []
    np.testing.assert_array_equal(pa.properties["x"][:6], np.arange(6.0))
    np.testing.assert_array_equal(pa.properties["v"][:12], np.arange(12.0))
    for other in (pickle.loads(pickle.dumps(pa)), copy.deepcopy(pa)):
        other.properties["x"][0] = 42.0
        other.resize(20)
        other.resize(5)
        assert other.properties["x"][0] == 42.0 and pa.properties["x"][0] == 0.0
        np.testing.assert_array_equal(other.properties["v"][:10], np.arange(10.0))
    # A property replaced by the user is not taken for the buffer's view.
    pa.properties["x"] = np.full(8, 7.0)
    pa.resize(12)
    np.testing.assert_array_equal(pa.properties["x"][:8], np.full(8, 7.0))
