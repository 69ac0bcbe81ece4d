"""Pairwise (symmetric) evaluation: ``loop_pair`` in the plan and the Cython writer.

A destination/source loop of one array with itself whose equations all have
``loop_pair`` is evaluated once per pair of local particles
(:mod:`psph.codegen.plan`, :mod:`psph.codegen.cython_writer`). The walk over
half the cells meets each particle's neighbours in the order of the full
stencil (the cells before it add to it as they reach it), so the sums come in
the same order; the dam break's equations compute each side's term with
``loop``'s arithmetic, so for them the two paths agree bit for bit. In general
(a ``loop_pair`` with other arithmetic, or a particle whose cell the per-particle
walk rounds differently on a cell boundary) they agree to round-off, so the
checks against NumPy are to 1e-12 relative, not bitwise.
"""

import os

import equations_for_tests as E
import numpy as np
import pytest
from sph_reference import (
    assert_close,
    make_scene,
    ref_continuity,
    ref_density_diffusion,
    ref_momentum,
    ref_summation_density,
    ref_xsph,
    state,
)

from psph.base.kernels import CubicSpline, WendlandQuintic
from psph.base.nnps import LinkedListNNPS
from psph.base.utils import get_particle_array
from psph.codegen.cython_writer import CythonWriter, write_cython
from psph.codegen.plan import build_plan
from psph.codegen.translator import CodeGenerationError
from psph.sph.acceleration_eval import AccelerationEval
from psph.sph.basic_equations import ContinuityEquation, XSPHCorrection
from psph.sph.equation import Group
from psph.sph.wc.basic import MomentumEquation
from psph.sph.wc.density_diffusion import DensityDiffusion

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples")
C0, ALPHA, BETA, DELTA = 20.0, 0.3, 0.2, 0.1
G = (0.5, -9.81, 0.0)
KERNEL = WendlandQuintic(dim=2)
RATES = ("arho", "au", "av", "aw", "ax", "ay", "az", "dt_cfl", "dt_force")


def rates():
    """The dam break's fluid rates (examples/dam_break.py, dynamic walls)."""
    return [Group([
        ContinuityEquation("fluid", ["fluid", "boundary"]),
        DensityDiffusion("fluid", ["fluid"], c0=C0, delta=DELTA),
        MomentumEquation("fluid", ["fluid", "boundary"], c0=C0, alpha=ALPHA, beta=BETA,
                         gx=G[0], gy=G[1]),
        XSPHCorrection("fluid", ["fluid"], eps=0.5),
    ])]


def evaluate(arrays, symmetric):
    ae = AccelerationEval(arrays, rates(), KERNEL, symmetric=symmetric)
    ae.set_nnps(LinkedListNNPS(2, arrays, radius_scale=KERNEL.radius_scale))
    ae.compute(0.0, 1e-4)
    return ae


def reference(f0, b0):
    out = ref_continuity(f0, [f0, b0], KERNEL, 2)
    nr = int(f0["_nreal"])
    out["arho"][:nr] += ref_density_diffusion(f0, [f0], KERNEL, 2, C0, DELTA)
    out.update(ref_momentum(f0, [f0, b0], KERNEL, 2, C0, alpha=ALPHA, beta=BETA, g=G))
    out.update(ref_xsph(f0, [f0], KERNEL, 2))
    return out


@pytest.fixture(scope="module")
def both_ways():
    """The random scene (5 fluid particles are halo copies) evaluated
    pairwise and per particle, and its state before."""
    out = {}
    for symmetric in (True, False):
        fluid, boundary = make_scene(2, seed=7, rho0=1000.0, c0=C0)
        before = state(fluid), state(boundary)
        ae = evaluate([fluid, boundary], symmetric)
        out[symmetric] = (fluid, ae)
    return out, before


def test_plan_evaluates_the_fluid_pairs_once(both_ways):
    out, _ = both_ways
    nbr = [p for p in out[True][1].plan.passes if p.kind == "neighbours"]
    assert [(sl.source, sl.symmetric) for sl in nbr[0].sources] == [("fluid", True),
                                                                    ("boundary", False)]
    assert "pairwise" in out[True][1].plan.describe()
    assert "_sym_" in out[True][1].source and "_sym_" not in out[False][1].source
    assert not any(sl.pair_calls for p in out[False][1].plan.passes for sl in p.sources)


def test_pairwise_equals_per_particle_and_numpy(both_ways):
    out, (f0, b0) = both_ways
    sym, per = out[True][0], out[False][0]
    for prop in RATES:  # same order, same per-pair arithmetic: bit for bit
        np.testing.assert_array_equal(sym.properties[prop], per.properties[prop], prop)
    ref = reference(f0, b0)
    for prop in RATES:
        assert_close(sym.properties[prop], ref[prop], f"fluid.{prop}")
    nr = sym.num_real_particles
    assert nr < sym.get_number_of_particles()
    for prop in RATES:  # the halo copies are not written
        np.testing.assert_array_equal(sym.properties[prop][nr:], f0[prop][nr:], prop)


def test_an_array_without_copies_takes_the_walk_without_halo_branches(both_ways):
    """With no halo or ghost copies (a serial run without periodic faces) the
    pass runs ``_syml_``: the walk without the tests of which side of a pair
    is local. It gives the per-particle loop's sums bit for bit and NumPy's
    to round-off; the walk with copies (``_sym_``) is the one above."""
    source = both_ways[0][True][1].source
    start = source.index("cdef void _syml_")
    body = source[start:source.index("\ncdef ", start + 1)]
    assert "_idx < nloc" not in body and "r < rlim" not in body and "_sym_" in source
    assert "if self.n_fluid == self.nr_fluid:\n" in source
    out = {}
    for symmetric in (True, False):
        fluid, boundary = make_scene(2, seed=11, rho0=1000.0, c0=C0, n_remote=0)
        before = state(fluid), state(boundary)
        evaluate([fluid, boundary], symmetric)
        assert fluid.num_real_particles == fluid.get_number_of_particles()
        out[symmetric] = fluid
    for prop in RATES:
        np.testing.assert_array_equal(out[True].properties[prop], out[False].properties[prop],
                                      prop)
    ref = reference(*before)
    for prop in RATES:
        assert_close(out[True].properties[prop], ref[prop], f"fluid.{prop}")


def test_copies_before_counts_the_copies_in_one_compiled_pass(both_ways):
    """``pc``, the copies before each place of the cells' list, taken again at
    every neighbour rebuild of a run with copies: a loop through pointers
    (numpy's compare and cumsum made a temporary and two passes), with the
    counts numpy gives, for no, some and only copies, and an empty list."""
    ae = both_ways[0][True][1]
    start = ae.source.index("def _copies_before")
    body = ae.source[start:ae.source.index("\n\n", start)]
    assert "numpy.cumsum" not in body and "for k in range(n):" in body
    rng = np.random.default_rng(5)
    for n, nloc in ((0, 3), (1, 0), (1, 1), (1000, 700), (1000, 0), (1000, 1000)):
        cp = rng.permutation(n).astype(np.int64)
        want = np.concatenate([[0], np.cumsum(cp >= nloc)])
        np.testing.assert_array_equal(ae.module._copies_before(cp, nloc), want)
    with pytest.raises(TypeError, match="nnps.cell_particles"):
        ae.module._copies_before(np.arange(4, dtype=np.int32), 2)


def test_runs_without_copies_walk_as_in_a_serial_run(both_ways):
    """With halo copies, a run of candidates that holds none (found from
    ``pc``, the copies before each place of the cells' list) is walked with
    no test of which side of a pair is local, as ``_syml_`` walks it; the
    runs with copies take the tests. Many copies among the particles, so
    that both kinds of run are many: bit for bit the per-particle sums.
    A pass asked to walk copies the neighbour search has not binned stops
    with an error instead of reading unset counts."""
    ae = both_ways[0][True][1]
    start = ae.source.index("cdef void _sym_")
    body = ae.source[start:ae.source.index("\ncdef ", start + 1)]
    assert "pc_fluid[re[r]] == pc_fluid[rs[r]]" in body.replace("self.", "")
    cp, nloc = np.array([0, 7, 3, 9, 8, 1], dtype=np.int64), 8
    np.testing.assert_array_equal(ae.module._copies_before(cp, nloc), [0, 0, 0, 0, 1, 2, 2])
    out = {}
    for symmetric in (True, False):
        fluid, boundary = make_scene(2, seed=13, rho0=1000.0, c0=C0, n_remote=40)
        evaluate([fluid, boundary], symmetric)
        assert fluid.get_number_of_particles() - fluid.num_real_particles == 40
        out[symmetric] = fluid
    for prop in RATES:
        np.testing.assert_array_equal(out[True].properties[prop], out[False].properties[prop],
                                      prop)
    pairwise = next(p for p in ae.plan.passes if any(sl.symmetric for sl in p.sources))
    ae.runner.unbind_nnps()
    with pytest.raises(RuntimeError, match="not binned"):
        getattr(ae.runner, pairwise.name)(0.0, 1e-4)
    ae.update_nnps()


def test_per_particle_loops_walk_the_cells_and_give_index_orders_sums(monkeypatch):
    """The fluid's loop over the walls (after the pairwise walk) and the
    walls' continuity over the fluid run per particle, over binned arrays:
    their particles go cell by cell, a cell without sources in its stencil
    passed over. Each particle meets its neighbours in the same order, so
    the sums are those of the walk in index order bit for bit (and NumPy's
    to round-off); the halo copies of the fluid are not written."""
    groups = rates() + [Group([ContinuityEquation("boundary", ["fluid"])])]
    out = {}
    for cells in (True, False):
        if not cells:
            monkeypatch.setattr(CythonWriter, "cell_walk", lambda self, ps: False)
        fluid, boundary = make_scene(2, seed=7, rho0=1000.0, c0=C0)
        before = state(fluid), state(boundary)
        ae = AccelerationEval([fluid, boundary], groups, KERNEL)
        ae.set_nnps(LinkedListNNPS(2, [fluid, boundary], radius_scale=KERNEL.radius_scale))
        ae.compute(0.0, 1e-4)
        assert (ae.source.count("if cand == 0:") == 2) == cells
        out[cells] = fluid, boundary
    for k, props in ((0, RATES), (1, ("arho",))):
        for prop in props:
            np.testing.assert_array_equal(out[True][k].properties[prop],
                                          out[False][k].properties[prop], prop)
    ref = reference(*before)
    for prop in RATES:
        assert_close(out[True][0].properties[prop], ref[prop], f"fluid.{prop}")
    walls = ref_continuity(before[1], [before[0]], KERNEL, 2)["arho"]
    assert_close(out[True][1].arho, walls, "boundary.arho")
    assert np.count_nonzero(walls) > 0
    nr = out[True][0].num_real_particles
    assert nr < out[True][0].get_number_of_particles()
    for prop in RATES:
        np.testing.assert_array_equal(out[True][0].properties[prop][nr:],
                                      before[0][prop][nr:], prop)


def test_particles_added_since_the_binning_are_taken_in_index_order(monkeypatch):
    """A destination with more particles than its cells hold (some added
    since it was binned) is taken in index order, each particle with the
    cell of its position, as before the cell walk: the new ones get their
    sums too."""
    groups = [Group([ContinuityEquation("fluid", ["boundary"]),
                     ContinuityEquation("boundary", ["fluid"])])]
    out = {}
    for cells in (True, False):
        if not cells:
            monkeypatch.setattr(CythonWriter, "cell_walk", lambda self, ps: False)
        fluid, boundary = make_scene(2, seed=7, rho0=1000.0, c0=C0)
        ae = AccelerationEval([fluid, boundary], groups, KERNEL)
        ae.set_nnps(LinkedListNNPS(2, [fluid, boundary], radius_scale=KERNEL.radius_scale))
        ae.compute(0.0, 1e-4)
        assert ("(d_idx, cx, cy, cz, t, dt" in ae.source) == cells
        boundary.add_particles(x=[0.05, 0.33], y=[-0.04, -0.07], h=[0.13, 0.13],
                               m=[10.0, 10.0], rho=[1000.0, 1000.0], u=[0.5, 0.1],
                               v=[-0.2, 0.3])
        ae.bind()  # pointers to the grown array; its cells are not rebuilt
        for ps in ae.plan.passes:
            getattr(ae.runner, ps.name)(0.0, 1e-4)
        out[cells] = boundary.arho.copy()
    np.testing.assert_array_equal(out[True], out[False])
    assert out[True].size == 44 and np.all(out[True][-2:] != 0.0)


def cell_boundary_scene():
    """Fluid on the lines of the neighbour grid (every other particle on a cell
    boundary, in x and y), two of them halo copies, and one lone particle
    with no neighbour; an empty boundary."""
    h = 0.05
    probe = get_particle_array(name="fluid", x=[0.0], y=[0.0], h=h)
    nnps = LinkedListNNPS(2, [probe], radius_scale=KERNEL.radius_scale)
    half = 0.5 * nnps.cell_size  # the grid does not depend on the positions
    ix, iy = np.meshgrid(np.arange(7), np.arange(6), indexing="ij")
    x = np.append(ix.ravel() * half, 20 * half)
    y = np.append(iy.ravel() * half, 9 * half)
    n = x.size
    rng = np.random.default_rng(3)
    fluid = get_particle_array(
        name="fluid", x=x, y=y, h=h, m=0.01 * (1.0 + 0.1 * rng.random(n)),
        u=rng.uniform(-1, 1, n), v=rng.uniform(-1, 1, n),
        rho=1000.0 * (1.0 + 0.01 * rng.random(n)), p=rng.uniform(-100, 100, n),
        cs=C0 * (1.0 + 0.05 * rng.random(n)),
        additional_props=["cs", "arho", "ax", "ay", "az", "dt_cfl", "dt_force"])
    fluid.properties["tag"][[8, 20]] = 1
    fluid.align_particles()
    boundary = get_particle_array(name="boundary", additional_props=["cs", "arho"])
    return fluid, boundary


def test_cell_boundaries_and_a_lone_particle(both_ways):
    fluid, boundary = cell_boundary_scene()
    f0, b0 = state(fluid), state(boundary)
    ae = evaluate([fluid, boundary], True)
    assert ae.module is both_ways[0][True][1].module  # the same compiled module
    ref = reference(f0, b0)
    for prop in RATES:
        assert_close(fluid.properties[prop], ref[prop], f"fluid.{prop}")
    lone = int(np.flatnonzero(fluid.x == fluid.x.max())[0])
    assert lone < fluid.num_real_particles
    assert fluid.arho[lone] == 0.0 and fluid.dt_cfl[lone] == 0.0
    assert (fluid.au[lone], fluid.av[lone]) == G[:2]
    fluid2, boundary2 = cell_boundary_scene()
    evaluate([fluid2, boundary2], False)
    for prop in RATES:
        assert_close(fluid.properties[prop], fluid2.properties[prop], f"fluid.{prop}")


# -- OpenMP: the walk in bands of slabs ------------------------------------------------
def evaluate_in_bands(arrays, n_bands, groups=None, kernel=KERNEL, dim=2):
    """``groups`` (the dam break's rates) evaluated by the OpenMP module
    with ``n_bands`` bands of slabs (0: one per thread)."""
    ae = AccelerationEval(arrays, groups or rates(), kernel, dim=dim, openmp=True)
    ae.runner.n_bands = n_bands
    ae.set_nnps(LinkedListNNPS(dim, arrays, radius_scale=kernel.radius_scale))
    ae.compute(0.0, 1e-4)
    return ae


@pytest.mark.parametrize("scene", ["random", "cell boundaries", "no copies"])
def test_openmp_bands_equal_the_serial_walk_bit_for_bit(both_ways, scene):
    """Each band's first slab gets its terms from the slab below first, and
    a band's last slab adds to its own particles only across the cut: every
    particle's sums come in the serial order, whatever the bands (one per
    thread, one, or more than there are slabs, so some are empty). Without
    copies ("no copies") the bands run the walk without halo branches."""
    def scene_arrays():
        if scene == "cell boundaries":
            return cell_boundary_scene()
        return make_scene(2, seed=7, rho0=1000.0, c0=C0,
                          n_remote=0 if scene == "no copies" else 5)

    if scene == "random":
        serial = both_ways[0][True][0]
    else:
        fluid, boundary = scene_arrays()
        evaluate([fluid, boundary], True)
        serial = fluid
    for n_bands in (0, 1, 2, 3, 7):
        arrays = scene_arrays()
        ae = evaluate_in_bands(list(arrays), n_bands)
        assert ae.nnps.ncells[1] >= 4  # enough slabs for 3 cuts
        for prop in RATES:
            np.testing.assert_array_equal(arrays[0].properties[prop],
                                          serial.properties[prop], f"{prop}, {n_bands} bands")


def line_or_box(dim, seed=5):
    """Jittered particles in 1D (a line of 60) or 3D (a 4 x 4 x 14 column), the last
    eight tagged remote; properties sa and sb."""
    rng = np.random.default_rng(seed)
    dx = 0.1
    counts = (60,) if dim == 1 else (4, 4, 14)
    grid = np.meshgrid(*[np.arange(c) * dx for c in counts], indexing="ij")
    xyz = [g.ravel() + 0.3 * dx * (rng.random(g.size) - 0.5) for g in grid]
    n = xyz[0].size
    tag = np.zeros(n, dtype=np.int32)
    tag[-8:] = 1
    pa = get_particle_array(name="fluid", **dict(zip("xyz", xyz)),
                            h=1.2 * dx * (1.0 + 0.1 * rng.random(n)),
                            m=1.0 + 0.1 * rng.random(n), rho=1.0,
                            additional_props=["sa", "sb"], tag={"data": tag, "type": "int"})
    pa.align_particles()
    return pa


@pytest.mark.parametrize("dim", [1, 3])
def test_openmp_bands_in_1d_and_3d(dim):
    """The bands' cuts in 1D (between cells) and 3D (between planes): every
    banding gives the one-band walk's sums bit for bit (``sb`` reads the
    partial ``sa``, so it depends on the order), and ``sa`` is the NumPy sum."""
    kernel = CubicSpline(dim=dim)
    groups = [Group([E.PairSum("fluid", ["fluid"]), E.PairReadsSa("fluid", ["fluid"])])]
    results = []
    for n_bands in (1, 2, 3, 5):
        pa = line_or_box(dim)
        ae = evaluate_in_bands([pa], n_bands, groups, kernel, dim)
        assert ae.plan.passes[-1].sources[0].symmetric
        assert ae.nnps.ncells[dim - 1] >= 5
        results.append((pa.sa.copy(), pa.sb.copy()))
    for sa, sb in results[1:]:
        np.testing.assert_array_equal(sa, results[0][0])
        np.testing.assert_array_equal(sb, results[0][1])
    pa = line_or_box(dim)
    ref = ref_summation_density(state(pa), [state(pa)], kernel, dim)["rho"]
    nr = pa.num_real_particles
    assert_close(results[0][0][:nr], ref[:nr], "fluid.sa")


# -- the plan: when it falls back, and the errors ------------------------------------
def arrays():
    rng = np.random.default_rng(0)
    return [get_particle_array(name=name, x=rng.random(5), y=rng.random(5), h=0.1, m=1.0,
                               additional_props=["sa", "sb"])
            for name in ("fluid", "solid")]


def sources_of(groups, **kw):
    plan = build_plan(arrays(), groups, CubicSpline(dim=2), 2, **kw)
    return plan, {sl.source: sl for p in plan.passes for sl in p.sources}


def test_pairwise_only_for_the_array_with_itself_and_real_groups():
    plan, loops = sources_of([Group([E.PairSum("fluid", ["fluid", "solid"])])])
    assert loops["fluid"].symmetric and not loops["solid"].pair_calls
    assert "_sym_" in write_cython(plan) and "_symx_" not in write_cython(plan)
    assert "_symx_" in write_cython(plan, openmp=True)  # banded (see the OpenMP tests)
    _, loops = sources_of([Group([E.PairSum("fluid", ["fluid"])], real=False)])
    assert loops["fluid"].not_symmetric == "real=False group"
    plan, loops = sources_of([Group([E.PairSum("fluid", ["fluid"])])], symmetric=False)
    assert not loops["fluid"].pair_calls and "_sym_" not in write_cython(plan)


def test_an_equation_without_loop_pair_keeps_the_loop_per_particle():
    _, loops = sources_of([Group([E.PairSum("fluid", ["fluid"]),
                                  E.SumWA("fluid", ["fluid"])])])
    assert not loops["fluid"].symmetric
    assert loops["fluid"].not_symmetric == "SumWA has no loop_pair"


def test_reading_a_neighbours_sum_keeps_the_loop_per_particle():
    # A particle's own sums grow in the same order either way, so reading
    # them is allowed; a neighbour's are partial at another point.
    _, loops = sources_of([Group([E.PairSum("fluid", ["fluid"]),
                                  E.PairReadsSa("fluid", ["fluid"])])])
    assert loops["fluid"].symmetric
    # A neighbour's sum read in the loop that writes it is an equation in the
    # wrong group, refused before the symmetry is looked at (test_plan.py).
    with pytest.raises(CodeGenerationError, match="PairReadsNeighbourSa.loop .* reads s_sa"):
        sources_of([Group([E.PairSum("fluid", ["fluid"]),
                           E.PairReadsNeighbourSa("fluid", ["fluid"])])])


def test_the_adami_dam_break_fluid_pairs_are_pairwise():
    # Two momentum equations (fluid <- fluid, fluid <- walls) both keep the
    # largest dt_cfl: the fluid's pairs still go once each.
    import sys
    sys.path.insert(0, EXAMPLES)
    from dam_break import DamBreak2D
    app = DamBreak2D()
    app._parse([])
    plan = AccelerationEval(app.create_particles(), app.create_equations(), KERNEL,
                            add_properties=True, build=False).plan
    loops = [(p.dest, sl.source) for p in plan.passes for sl in p.sources if sl.symmetric]
    assert loops == [("fluid", "fluid")]


@pytest.mark.parametrize("eq,message", [
    (E.PairOneSided, "PairOneSided.loop_pair writes d_sa but not s_sa"),
    (E.PairWritesOther, "PairWritesOther.loop_pair writes ['sb'] on each particle but "
                        "PairWritesOther.loop writes ['sa']"),
    (E.PairWithoutLoop, "PairWithoutLoop has loop_pair but no loop"),
    (E.PairUsesNbrs, "PairUsesNbrs.loop_pair (equations_for_tests.py, line NN): NBRS is "
                     "only available in loop_all"),
])
def test_a_wrong_pair_method_is_an_error_naming_the_equation(eq, message):
    with pytest.raises(CodeGenerationError, match=message.replace("[", r"\[")
                       .replace("]", r"\]").replace("(", r"\(.*").replace(")", r"\)")
                       .replace("NN", r"\d+")):
        sources_of([Group([eq("fluid", ["fluid"])])])
