"""Callbacks declared to only read the particles (psph.base.read_only): the
declaration is kept, a write is refused naming the callback and the array,
the flags come back whatever happens."""

import numpy as np
import pytest

from psph.base.read_only import (
    CallbackWriteError,
    call_declared,
    declared_writes,
    reads_only,
    run_callbacks,
    union_of_writes,
    writes_only,
)
from psph.base.utils import get_particle_array


def arrays():
    fluid = get_particle_array(name="fluid", x=np.arange(6.0), u=np.zeros(6), v=np.ones(6))
    fluid.add_constant("vmax", np.zeros(1))
    wall = get_particle_array(name="wall", x=np.arange(3.0))
    return [fluid, wall]


def writable(particles):
    return {f"{pa.name}.{name}": bool(a.flags.writeable) for pa in particles
            for name, a in list(pa.properties.items()) + list(pa.constants.items())}


def refused(cb, particles, *args):
    with pytest.raises(CallbackWriteError) as info:
        call_declared(cb, particles, declared_writes(cb), *args)
    return str(info.value)


@pytest.mark.parametrize("how, prop, line", [
    ("slice", "u", "fluid.u[:] = 1.0"),
    ("setattr", "u", "fluid.u = 2.0"),
    ("view", "x", "x += 1.0"),
    ("out", "v", "np.multiply(fluid.x, 2.0, out=fluid.v)"),
    ("method", "u", "fluid.u.fill(3.0)"),
    ("all", "v", "fluid.properties['v'][2] = 0.0"),
    ("constant", "vmax", "fluid.vmax[0] = 9.0"),
])
def test_a_write_during_a_read_only_callback_is_refused_naming_it_and_the_array(how, prop,
                                                                               line):
    particles = arrays()
    fluid = particles[0]
    before = {k: v.copy() for k, v in list(fluid.properties.items()) +
              list(fluid.constants.items())}

    @reads_only
    def gauge(solver):
        if how == "slice":
            fluid.u[:] = 1.0
        elif how == "setattr":
            fluid.u = 2.0
        elif how == "view":
            x = fluid.get("x")
            x += 1.0
        elif how == "out":
            np.multiply(fluid.x, 2.0, out=fluid.v)
        elif how == "method":
            fluid.u.fill(3.0)
        elif how == "all":
            fluid.properties['v'][2] = 0.0
        else:
            fluid.vmax[0] = 9.0

    text = refused(gauge, particles, None)
    kind = "constant" if prop == "vmax" else "property"
    assert f"{kind} {prop!r} of particle array 'fluid'" in text, text
    assert "gauge" in text and "@reads_only" in text and line in text, text
    assert f"@writes_only(fluid=[{prop!r}])" in text, text
    assert all(writable(particles).values())
    for k, v in before.items():  # nothing was written
        now = fluid.properties.get(k, fluid.constants.get(k))
        assert np.array_equal(now, v), k


def test_reads_and_collective_work_pass_and_return():
    particles = arrays()

    @reads_only
    def recorder(solver):
        fluid = particles[0]
        return float(np.max(fluid.u ** 2 + fluid.v ** 2)), fluid.x.copy()

    peak, xs = call_declared(recorder, particles, declared_writes(recorder), None)
    assert peak == 1.0 and xs.flags.writeable
    xs[:] = 0.0  # a copy made in the call is the caller's own
    assert all(writable(particles).values())


def test_a_callback_may_write_what_it_declares_and_nothing_else():
    particles = arrays()
    fluid = particles[0]

    @writes_only(fluid=["u"])
    def damp(solver):
        fluid.u[:] = 0.5

    call_declared(damp, particles, declared_writes(damp), None)
    assert np.all(fluid.u == 0.5)

    @writes_only({"fluid": "u"})
    def also_v(solver):
        fluid.u[:] = 1.0
        fluid.v[:] = 1.0

    text = refused(also_v, particles, None)
    assert "property 'v'" in text and "declared to write only fluid: u" in text, text
    assert np.all(fluid.u == 1.0)  # (u was written before the refused v)
    assert all(writable(particles).values())


def test_the_flags_come_back_whatever_the_callback_raises_and_read_only_arrays_stay_so():
    particles = arrays()
    particles[1].properties["x"].flags.writeable = False  # read-only before

    @reads_only
    def interrupted(solver):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        call_declared(interrupted, particles, {}, None)
    flags = writable(particles)
    assert flags.pop("wall.x") is False and all(flags.values())

    @reads_only
    def other_value_error(solver):
        raise ValueError("a bad gauge position")

    with pytest.raises(ValueError, match="a bad gauge position"):
        call_declared(other_value_error, particles, {}, None)
    flags = writable(particles)
    assert flags.pop("wall.x") is False and all(flags.values())


@pytest.mark.parametrize("change", ["add_property", "remove", "extend", "reorder",
                                    "set_num_real_particles", "add_constant"])
def test_a_change_of_the_arrays_structure_is_refused(change):
    particles = arrays()
    fluid = particles[0]

    @reads_only
    def restructure(solver):
        if change == "add_property":
            fluid.add_property("extra")
        elif change == "remove":
            fluid.remove_particles([5])
        elif change == "extend":
            fluid.extend(2)
        elif change == "reorder":
            fluid.reorder(np.arange(6)[::-1])
        elif change == "set_num_real_particles":
            fluid.set_num_real_particles(4)
        else:
            fluid.add_constant("c2", 1.0)

    text = refused(restructure, particles, None)
    assert "restructure" in text and "'fluid'" in text, text
    assert all(writable(particles).values())


def test_declarations_and_their_union():
    def plain(solver):
        pass

    def old_style(solver):
        pass
    old_style.psph_reads_only = True

    ro = reads_only(lambda solver: None)
    wo = writes_only(fluid=["m"], wall=("p", "rho"))(lambda solver: None)
    assert declared_writes(plain) is None
    assert declared_writes(old_style) == {} and declared_writes(ro) == {}
    assert declared_writes(wo) == {"fluid": {"m"}, "wall": {"p", "rho"}}
    assert union_of_writes([ro, wo, old_style]) == {"fluid": {"m"}, "wall": {"p", "rho"}}
    assert union_of_writes([ro, plain]) is None

    class Probe:
        def read(self, solver):
            return 1

    bound = reads_only(Probe().read)  # a bound method cannot carry it: wrapped
    assert declared_writes(bound) == {} and bound(None) == 1


def test_run_callbacks_holds_only_the_declared_ones():
    particles = arrays()
    fluid = particles[0]
    order = []

    def undeclared(solver):
        fluid.u[:] = 7.0  # may write: it declares nothing
        order.append("undeclared")

    @reads_only
    def declared(solver):
        assert not fluid.properties["u"].flags.writeable
        order.append("declared")

    run_callbacks([undeclared, declared], particles, None)
    assert order == ["undeclared", "declared"] and np.all(fluid.u == 7.0)
    assert all(writable(particles).values())
