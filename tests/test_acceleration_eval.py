"""The whole pipeline: equations -> plan -> Cython -> compiled module -> results.

:class:`equations_for_tests.Everything` uses every feature of the equation
language; its results are compared with a NumPy brute-force evaluation of the
same formulas over all particle pairs. Each compiled module is built once per
session (module-scoped fixtures); later evaluators on fresh arrays of the same
layout produce the same source and reuse the loaded module.
"""

import math
import os

import equations_for_tests as E
import numpy as np
import pytest

import psph.sph.acceleration_eval as acceleration_eval
from psph.base.kernels import CubicSpline
from psph.base.nnps import LinkedListNNPS
from psph.base.utils import get_particle_array
from psph.sph.acceleration_eval import AccelerationEval
from psph.sph.equation import Equation, Group
from psph.tools.sph_evaluator import SPHEvaluator

KERNEL = CubicSpline(dim=3)
RTOL = 1e-12


# -- NumPy reference ----------------------------------------------------------------------

def cubic_w(r, h, dim=3):
    """The cubic spline W(r, h) (Monaghan 1992): sigma_2 = 10/(7 pi), sigma_3 = 1/pi."""
    q = r / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q * q + 0.75 * q * q * q,
                 np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    sigma = 10.0 / (7.0 * math.pi) if dim == 2 else 1.0 / math.pi
    return sigma * w / h ** dim


def cubic_grad(xij, r, h):
    """grad_i W(x_i - x_j, h): dW/dq / (h r) * x_ij, zero at r = 0."""
    q = r / h
    dwdq = np.where(q < 1.0, -3.0 * q + 2.25 * q * q,
                    np.where(q < 2.0, -0.75 * (2.0 - q) ** 2, 0.0)) / (math.pi * h ** 3)
    safe = np.where(r > 1e-12, r, 1.0)
    fac = np.where(r > 1e-12, dwdq / (h * safe), 0.0)
    return fac[..., None] * xij


def positions(pa):
    """All particles' positions (copies and ghosts included)."""
    return np.stack([pa.properties[a] for a in "xyz"], axis=-1)


def pair_data(d, s, nd):
    """Every pair symbol for destination particles ``0..nd-1`` of ``d`` and all of
    ``s``, and the neighbour mask (|x_ij| < 2 max(h_i, h_j))."""
    xij = positions(d)[:nd, None, :] - positions(s)[None, :, :]
    r2 = xij[..., 0] * xij[..., 0] + xij[..., 1] * xij[..., 1] + xij[..., 2] * xij[..., 2]
    d, s = d.properties, s.properties  # all particles
    hi, hj = d["h"][:nd, None] + 0.0 * r2, s["h"][None, :] + 0.0 * r2
    hmax = np.maximum(hi, hj)
    mask = r2 < 4.0 * hmax * hmax
    r = np.sqrt(r2)
    hij = 0.5 * (hi + hj)
    vel = lambda p: np.stack([p["u"], p["v"], p["w"]], axis=-1)  # noqa: E731
    rhoij = 0.5 * (d["rho"][:nd, None] + s["rho"][None, :])
    return dict(
        mask=mask, XIJ=xij, R2IJ=r2, RIJ=r, HIJ=hij, hi=hi, hj=hj,
        WIJ=cubic_w(r, hij), WI=cubic_w(r, hi), WJ=cubic_w(r, hj),
        DWIJ=cubic_grad(xij, r, hij), DWI=cubic_grad(xij, r, hi), DWJ=cubic_grad(xij, r, hj),
        VIJ=vel(d)[:nd, None, :] - vel(s)[None, :, :], RHOIJ=rhoij, RHOIJ1=1.0 / rhoij,
        EPS=0.01 * hij * hij, m=s["m"][None, :] + 0.0 * r2, rho=s["rho"][None, :] + 0.0 * r2)


def everything_reference(dest, sources, eq, t, dt):
    """What Everything + ScaleByConstant compute, by brute force."""
    n = dest.num_real_particles
    out = {k: np.zeros(n) for k in ("sa", "sb")}
    out["sc"] = np.full(n, t)
    out["cnt"] = np.zeros(n, dtype=np.int64)
    out["mat"] = np.zeros((n, 3, 3))
    for s in sources:
        P = pair_data(dest, s, n)
        msk = P["mask"]
        vol = P["m"] / P["rho"]
        mat = vol[..., None, None] * P["VIJ"][..., :, None] * P["DWIJ"][..., None, :]
        out["mat"] += np.sum(np.where(msk[..., None, None], mat, 0.0), axis=1)
        q = P["RIJ"] / P["HIJ"]
        poly = sum(eq.coeffs[k] * q ** k for k in range(eq.nterms))
        sa = P["m"] * P["WIJ"] * poly * P["RHOIJ1"]
        vdotw = np.sum(P["VIJ"] * P["DWIJ"], axis=-1)
        gij = np.sum(P["DWI"] * P["DWJ"], axis=-1)
        sb = eq.alpha * P["m"] * vdotw / (P["RHOIJ"] ** 2) + (P["WI"] - P["WJ"]) * gij
        far = P["R2IJ"] > 0.25 * P["HIJ"] * P["HIJ"]
        sc = np.where(far, np.exp(-P["R2IJ"] / (P["HIJ"] ** 2 + P["EPS"])) *
                      math.cos(math.pi * t) * P["RIJ"],
                      -(np.sin(dt * P["RIJ"]) + np.abs(P["XIJ"][..., 2]) *
                        np.maximum(P["WI"], P["WJ"]) + E.SHIFT))
        out["sa"] += np.sum(np.where(msk, sa, 0.0), axis=1)
        out["sb"] += np.sum(np.where(msk, sb, 0.0), axis=1)
        out["sc"] += np.sum(np.where(msk, sc, 0.0), axis=1)
        out["cnt"] += np.sum(msk, axis=1)
    has = out["cnt"] > 0
    out["sa"] = np.where(has, out["sa"] / np.maximum(out["cnt"], 1) + dt, out["sa"])
    out["vmag"] = np.sqrt(dest.u[:n] ** 2 + dest.v[:n] ** 2 + dest.w[:n] ** 2)
    out["vmax"] = out["vmag"].max()
    out["sd"] = out["vmag"] / out["vmax"]
    return out


def assert_close(got, expected, what, atol_factor=1e-15):
    """Each element to RTOL relative; ``atol_factor`` of the largest value covers
    elements that are zero up to round-off."""
    scale = float(np.max(np.abs(expected))) if np.size(expected) else 1.0
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=atol_factor * scale,
                               err_msg=what)


def check_everything(fluid, solid, eq, t, dt):
    n = fluid.num_real_particles
    ref = everything_reference(fluid, [fluid, solid], eq, t, dt)
    assert ref["cnt"].min() > 3  # the test data has real neighbourhoods
    np.testing.assert_array_equal(fluid.cnt[:n], ref["cnt"])
    for k in ("sa", "sb", "sc", "vmag", "sd"):
        assert_close(fluid.properties[k][:n], ref[k], k)
    assert_close(fluid.mat[:9 * n].reshape(n, 3, 3), ref["mat"], "mat", atol_factor=1e-14)
    assert eq.vmax == pytest.approx(ref["vmax"], rel=1e-15)
    assert fluid.vmax_c[0] == eq.vmax


# -- set-up -------------------------------------------------------------------------------

def make_arrays(seed=0, nf=80, ns=50):
    """A 3D fluid (with every property Everything writes) and a solid."""
    rng = np.random.default_rng(seed)

    def basic(n):
        return dict(x=rng.random(n), y=rng.random(n), z=rng.random(n),
                    h=rng.uniform(0.15, 0.25, n), m=rng.uniform(0.5, 1.5, n),
                    rho=rng.uniform(0.8, 1.2, n), u=rng.normal(size=n), v=rng.normal(size=n),
                    w=rng.normal(size=n))

    fluid = get_particle_array(
        name="fluid", constants={"vmax_c": 0.0},
        additional_props=["sa", "sb", "sc", "sd", "vmag", {"name": "cnt", "type": "int"},
                          {"name": "mat", "stride": 9}], **basic(nf))
    solid = get_particle_array(name="solid", **basic(ns))
    return fluid, solid


def everything_groups(**kw):
    eq = E.Everything("fluid", ["fluid", "solid"], **kw)
    return eq, [Group([eq]), Group([E.ScaleByConstant("fluid", None)])]


def make_evaluator(arrays, groups, openmp=False):
    return SPHEvaluator(list(arrays), groups, dim=3, kernel=KERNEL, openmp=openmp)


@pytest.fixture(scope="module")
def everything_module():
    """Compile the Everything module once (later evaluators reuse it)."""
    fluid, solid = make_arrays()
    _, groups = everything_groups()
    return make_evaluator([fluid, solid], groups).acceleration_eval.module


@pytest.fixture
def setup(everything_module):
    fluid, solid = make_arrays()
    eq, groups = everything_groups()
    ev = make_evaluator([fluid, solid], groups)
    assert ev.acceleration_eval.module is everything_module
    return fluid, solid, eq, ev


# -- Everything against NumPy -------------------------------------------------------------

def test_every_feature_matches_numpy(setup):
    fluid, solid, eq, ev = setup
    ev.evaluate(t=0.3, dt=0.01)
    check_everything(fluid, solid, eq, 0.3, 0.01)


def test_evaluating_again_starts_from_initialize(setup):
    fluid, solid, eq, ev = setup
    ev.evaluate(t=0.3, dt=0.01)
    ev.evaluate(t=0.7, dt=0.02)
    check_everything(fluid, solid, eq, 0.7, 0.02)


def test_changed_attributes_take_effect_without_recompiling(setup, monkeypatch):
    fluid, solid, eq, ev = setup
    ev.evaluate(t=0.3, dt=0.01)
    before = fluid.sa.copy()

    def no_compile(*args, **kw):
        raise AssertionError("compiled again")

    monkeypatch.setattr(acceleration_eval, "compile_source", no_compile)
    eq.alpha = 1.75
    eq.coeffs = [0.25, 0.5, -1.5]
    eq.nterms = 2
    ev.evaluate(t=0.3, dt=0.01)
    check_everything(fluid, solid, eq, 0.3, 0.01)
    assert not np.allclose(fluid.sa, before)


def test_list_attribute_changing_length_is_an_error(setup):
    fluid, solid, eq, ev = setup
    eq.coeffs = [1.0, 2.0]
    with pytest.raises(ValueError, match="Everything.coeffs changed length"):
        ev.evaluate()


def test_resized_arrays_are_rebound(setup):
    fluid, solid, eq, ev = setup
    ev.evaluate(t=0.3, dt=0.01)
    rng = np.random.default_rng(5)
    k = 17
    fluid.add_particles(x=rng.random(k), y=rng.random(k), z=rng.random(k),
                        h=rng.uniform(0.15, 0.25, k), m=np.ones(k), rho=np.ones(k),
                        u=rng.normal(size=k), v=np.full(k, 0.5), w=np.full(k, -0.25))
    solid.remove_particles([0, 3, 7, 8])
    assert fluid.get_number_of_particles() == 97 and solid.get_number_of_particles() == 46
    ev.evaluate(t=0.4, dt=0.01)
    check_everything(fluid, solid, eq, 0.4, 0.01)
    # and shrinking below the original size
    fluid.remove_particles(np.arange(0, 97, 2))
    ev.evaluate(t=0.5, dt=0.01)
    check_everything(fluid, solid, eq, 0.5, 0.01)


def test_replaced_property_array_is_rebound(setup):
    fluid, solid, eq, ev = setup
    ev.evaluate(t=0.3, dt=0.01)
    fluid.add_property("sb", data=np.full(80, 5.0))  # same name, new data
    solid.u[:] = 0.0
    ev.evaluate(t=0.3, dt=0.01)
    check_everything(fluid, solid, eq, 0.3, 0.01)


def test_binding_names_the_array_and_property_it_cannot_take(setup):
    fluid, solid, eq, ev = setup
    runner = ev.acceleration_eval.runner

    class Stand:  # a particle array whose 'sb' is a strided view
        properties = dict(fluid.properties, sb=np.zeros(160)[::2])
        constants = fluid.constants
        num_real_particles = 80

        def get_number_of_particles(self):
            return 80

    with pytest.raises(TypeError, match=r"fluid\.sb: expected a contiguous array of "
                                        r"dtype <f8, got <f8"):
        runner.bind_fluid(Stand())
    Stand.properties = dict(fluid.properties, cnt=np.zeros(80))  # float, not int
    with pytest.raises(TypeError, match=r"fluid\.cnt: .* dtype <i4, got <f8"):
        runner.bind_fluid(Stand())
    Stand.properties = dict(fluid.properties)
    Stand.constants = {}
    with pytest.raises(KeyError, match="vmax_c"):
        runner.bind_fluid(Stand())
    ev.acceleration_eval._bound = {}  # bound to the stand-in: take the real arrays again
    ev.evaluate(t=0.3, dt=0.01)
    check_everything(fluid, solid, eq, 0.3, 0.01)


def test_neighbour_cells_are_reused_in_place(setup):
    """The runner lets go of the search's cells before each update, so the
    search rewrites them in place; the values are the same as from a search
    that allocates new cells (bitwise: the same neighbours in the same order)."""
    import weakref
    fluid, solid, eq, ev = setup
    ev.evaluate(t=0.3, dt=0.01)
    nnps = ev.acceleration_eval.nnps
    cells = weakref.ref(nnps.cell_particles[0])
    first = fluid.sa.copy()
    ev.evaluate(t=0.3, dt=0.01)
    assert nnps.cell_particles[0] is cells()
    held = nnps.cell_particles[0]  # somebody holds the cells: new ones are made
    ev.evaluate(t=0.3, dt=0.01)
    assert nnps.cell_particles[0] is not held
    np.testing.assert_array_equal(fluid.sa, first)
    check_everything(fluid, solid, eq, 0.3, 0.01)


@pytest.fixture(scope="module")
def openmp_module():
    fluid, solid = make_arrays()
    _, groups = everything_groups()
    return make_evaluator([fluid, solid], groups, openmp=True).acceleration_eval.module


def test_candidates_tested_in_small_blocks_match_numpy(monkeypatch, everything_module):
    # Blocks of 3 candidates: every row of the stencil takes several blocks
    # and a last partial one (the default block is larger than these rows).
    import psph.codegen.cython_writer as writer
    monkeypatch.setattr(writer, "CANDIDATE_BLOCK", 3)
    fluid, solid = make_arrays(seed=5)
    eq, groups = everything_groups()
    ev = make_evaluator([fluid, solid], groups)
    assert ev.acceleration_eval.module is not everything_module
    assert "cdef long cand[3]" in ev.acceleration_eval.print_source()
    ev.evaluate(t=0.3, dt=0.01)
    check_everything(fluid, solid, eq, 0.3, 0.01)


def test_openmp_equals_serial_bitwise(everything_module, openmp_module):
    results = []
    for openmp in (False, True):
        fluid, solid = make_arrays(seed=3)
        eq, groups = everything_groups()
        ev = make_evaluator([fluid, solid], groups, openmp=openmp)
        assert ev.acceleration_eval.module is (openmp_module if openmp else everything_module)
        assert "prange" in ev.acceleration_eval.print_source() or not openmp
        ev.evaluate(t=0.3, dt=0.01)
        results.append({k: fluid.properties[k].copy()
                        for k in ("sa", "sb", "sc", "sd", "vmag", "cnt", "mat")})
        if openmp:
            check_everything(fluid, solid, eq, 0.3, 0.01)
    for k in results[0]:
        np.testing.assert_array_equal(results[1][k], results[0][k], err_msg=k)


# -- real and non-real particles ------------------------------------------------------------

def tagged_fluid():
    """60 particles in 2D: 40 local, then 12 remote and 8 ghost copies."""
    rng = np.random.default_rng(11)
    n = 60
    tag = np.zeros(n, dtype=np.int32)
    tag[40:52], tag[52:] = 1, 2
    fluid = get_particle_array(name="fluid", x=rng.random(n), y=rng.random(n),
                               h=rng.uniform(0.1, 0.15, n),
                               m=rng.uniform(0.5, 1.5, n), rho=1.0,
                               additional_props=["sa", "sb"],
                               tag={"data": tag, "type": "int"})
    fluid.align_particles()
    assert fluid.num_real_particles == 40
    fluid.properties["sa"][:] = -7.0
    fluid.properties["sb"][:] = -7.0
    return fluid


def real_evaluator(fluid):
    return SPHEvaluator([fluid], real_groups(), dim=2, kernel=CubicSpline(dim=2))


@pytest.fixture(scope="module")
def real_module():
    return real_evaluator(tagged_fluid()).acceleration_eval.module


def real_groups():
    return [Group([E.SumWA("fluid", ["fluid"])]),
            Group([E.SumWB("fluid", ["fluid"])], real=False)]


def test_real_true_updates_local_particles_only(real_module):
    fluid = tagged_fluid()
    ev = real_evaluator(fluid)
    assert ev.acceleration_eval.module is real_module
    assert "for iz in range" not in ev.acceleration_eval.print_source()
    ev.evaluate()
    n = fluid.get_number_of_particles()
    P = pair_data(fluid, fluid, n)  # z = 0 for all: the 3D distances are the 2D ones
    w = cubic_w(P["RIJ"], P["HIJ"], dim=2)
    ref = np.sum(np.where(P["mask"], P["m"] * w, 0.0), axis=1)
    nreal = fluid.num_real_particles
    # real=True: locals computed (with remote and ghost neighbours), copies untouched,
    # not even by initialize
    assert_close(fluid.sa[:nreal], ref[:nreal], "sa")
    np.testing.assert_array_equal(fluid.properties["sa"][nreal:], -7.0)
    # real=False: every particle
    assert_close(fluid.properties["sb"], ref, "sb")
    # the non-real neighbours mattered
    local_only = np.sum(np.where(P["mask"][:nreal, :nreal],
                                 P["m"][:nreal, :nreal] * w[:nreal, :nreal], 0.0), axis=1)
    assert not np.allclose(local_only, ref[:nreal])


# -- iterate, condition, pre and post -------------------------------------------------------

def counting_arrays():
    return [get_particle_array(name=name, x=np.arange(4.0), h=0.1, additional_props=["k"])
            for name in "abcd"]


def counting_groups(condition=None, pre=None, post=None):
    return [
        Group([E.CountIterations("a", target=4)], iterate=True, max_iterations=10),
        Group([E.CountIterations("b", target=100)], iterate=True, max_iterations=5),
        Group([E.CountIterations("c", target=0)], iterate=True, max_iterations=10,
              min_iterations=3),
        Group([E.CountIterations("d", target=100)], condition=condition, pre=pre, post=post),
    ]


@pytest.fixture(scope="module")
def counting_module():
    ae = AccelerationEval(counting_arrays(), counting_groups(), KERNEL)
    return ae.module


def test_iterated_groups_run_until_converged(counting_module):
    a, b, c, d = counting_arrays()
    groups = counting_groups()
    ae = AccelerationEval([a, b, c, d], groups, KERNEL)
    assert ae.module is counting_module
    ae.compute(0.0, 0.1)
    np.testing.assert_array_equal(a.k, 4.0)  # converged after its 4th run
    np.testing.assert_array_equal(b.k, 5.0)  # stopped by max_iterations
    np.testing.assert_array_equal(c.k, 3.0)  # converged at once, min_iterations 3
    np.testing.assert_array_equal(d.k, 1.0)  # not iterated
    ae.compute(0.1, 0.1)
    np.testing.assert_array_equal(a.k, 5.0)  # already converged: one run
    assert groups[0].equations[0].count == 5


def test_condition_pre_and_post(counting_module):
    a, b, c, d = counting_arrays()
    log = []
    groups = counting_groups(condition=lambda t, dt: t >= 1.0,
                             pre=lambda: log.append(("pre", d.k.copy())),
                             post=lambda: log.append(("post", d.k.copy())))
    ae = AccelerationEval([a, b, c, d], groups, KERNEL)
    assert ae.module is counting_module
    ae.compute(0.5, 0.1)
    assert log == [] and np.all(d.k == 0.0)
    ae.compute(1.5, 0.1)
    assert [w for w, _ in log] == ["pre", "post"]
    np.testing.assert_array_equal(log[0][1], 0.0)  # pre runs before the group
    np.testing.assert_array_equal(log[1][1], 1.0)  # post after it
    np.testing.assert_array_equal(d.k, 1.0)


def test_pre_that_resizes_an_array(counting_module):
    a, b, c, d = counting_arrays()
    groups = counting_groups(pre=lambda: d.add_particles(x=[10.0, 11.0], h=[0.1, 0.1]))
    ae = AccelerationEval([a, b, c, d], groups, KERNEL)
    ae.compute(0.0, 0.1)
    assert d.get_number_of_particles() == 6
    np.testing.assert_array_equal(d.k, 1.0)


def test_group_takes_pysph_s_arguments_in_pysph_s_order():
    pre, post = (lambda: None), (lambda: None)
    g = Group([E.CountIterations("a")], True, False, True, 5, 2, pre, post, name="solve")
    assert (g.pre, g.post, g.condition, g.name) == (pre, post, None, "solve")
    assert (g.iterate, g.max_iterations, g.min_iterations) == (True, 5, 2)
    with pytest.raises(NotImplementedError, match="start_idx=2, stop_idx=None: a range"):
        Group([E.CountIterations("a")], start_idx=2)


class _RanksHalo:
    """A stand-in for the parallel manager: the other ranks have (or have not)
    converged, whatever this one says."""

    def __init__(self, others):
        self.others = others
        self.asked = []

    def refresh(self, name, props):
        pass

    def every_and_some_rank(self, converged):
        self.asked.append(converged)
        return converged and self.others, converged or self.others


@pytest.mark.parametrize("others", [True, False])
def test_ranks_that_disagree_on_convergence_are_an_error(counting_module, others):
    arrays = counting_arrays()
    ae = AccelerationEval(arrays, counting_groups(), KERNEL)
    halo = _RanksHalo(others)
    ae.set_halo(halo)
    with pytest.raises(RuntimeError, match=r"an iterated group \(CountIterations\) has "
                                           r"converged on some MPI ranks and not on others"):
        ae.compute(0.0, 0.1)
    if others:  # the others converged at once; this rank only after its 4th run
        assert halo.asked == [False]
    else:  # this rank converged after its 4th run; the others never
        assert halo.asked == [False, False, False, True]


class _EchoHalo(_RanksHalo):
    """The other ranks say what this one says, until ``flip`` is set."""

    flip = False

    def every_and_some_rank(self, flag):
        others = (not flag) if self.flip else flag
        return flag and others, flag or others


def test_ranks_that_disagree_on_a_condition_are_an_error(counting_module):
    arrays = counting_arrays()
    halo = _EchoHalo(None)

    def condition(t, dt):
        halo.flip = t < 1.0  # before t = 1 the other ranks would run the group
        return t > 1.0

    ae = AccelerationEval(arrays, counting_groups(condition=condition), KERNEL)
    assert ae.module is counting_module
    ae.set_halo(halo)
    with pytest.raises(RuntimeError, match=r"a group \(CountIterations\) would run on some "
                                           r"MPI ranks and not on others: its condition"):
        ae.compute(0.0, 0.1)
    np.testing.assert_array_equal(arrays[3].k, 0.0)
    halo.flip = False
    ae.compute(2.0, 0.1)  # true everywhere: it runs
    np.testing.assert_array_equal(arrays[3].k, 1.0)


def test_each_decision_of_the_ranks_is_one_agreement_and_keeps_its_message(counting_module):
    """A group's condition and an iterated group's convergence are agreed
    by one helper: one agreement (an allreduce under MPI) per decision, none
    for a group without either; the error names the equations (and the
    iteration)."""
    counted = []

    class Counting(_RanksHalo):
        def every_and_some_rank(self, flag):
            counted.append(flag)
            return flag, flag

    ae = AccelerationEval(counting_arrays(), counting_groups(condition=lambda t, dt: True),
                          KERNEL)
    assert ae.module is counting_module
    ae.set_halo(Counting(None))
    ae.compute(0.0, 0.1)
    # a: converged at its 4th test; b: 5 tests, stopped by max_iterations; c: tested
    # from its 3rd run (min_iterations), converged; d: its condition, not iterated
    assert counted == [False, False, False, True] + [False] * 5 + [True] + [True]
    ae = AccelerationEval(counting_arrays(), counting_groups(), KERNEL)
    ae.set_halo(_RanksHalo(True))
    with pytest.raises(RuntimeError) as err:
        ae.compute(0.0, 0.1)
    assert str(err.value) == (
        "an iterated group (CountIterations) has converged on some MPI ranks and not on "
        "others (iteration 1): converged() must give the same answer on every rank; combine "
        "the quantity it tests over the ranks in reduce() "
        "(psph.base.reduce_array.parallel_reduce_array)")


# -- refreshing the copies of other ranks' particles ----------------------------------------

class FakeHalo:
    """Records ``refresh`` calls with what the arrays held at that moment."""

    def __init__(self, arrays):
        self.arrays = {pa.name: pa for pa in arrays}
        self.calls = []

    def refresh(self, name, props):
        pa = self.arrays[name]
        self.calls.append((name, list(props), pa.p.copy(), pa.s.copy()))


def refresh_fluid():
    rng = np.random.default_rng(2)
    n = 30
    fluid = get_particle_array(name="fluid", x=rng.random(n), y=rng.random(n),
                               z=rng.random(n), h=0.3, m=1.0, rho=rng.uniform(0.9, 1.1, n),
                               additional_props=["q", "s", "r", "acc", "sw", "t"])
    fluid.s[:] = -1.0
    return fluid


def refresh_groups():
    return [
        Group([E.WriteQ("fluid")], real=False),                      # pass 0
        Group([E.WriteP("fluid")]),                                  # pass 1
        Group([E.ReadPQ("fluid", ["fluid"])]),                       # passes 2, 3
        Group([E.IterateRead("fluid", ["fluid"])], iterate=True,
              max_iterations=2, min_iterations=2),                    # passes 4, 5, 6
        Group([E.ScaleH("fluid")]),                                  # pass 7
        Group([E.SumW("fluid", ["fluid"])]),                         # passes 8, 9
        Group([E.FromSW("fluid")], real=False),                      # pass 10
    ]


@pytest.fixture(scope="module")
def refresh_module():
    return AccelerationEval([refresh_fluid()], refresh_groups(), KERNEL).module


@pytest.fixture
def refreshing(refresh_module):
    fluid = refresh_fluid()
    ae = AccelerationEval([fluid], refresh_groups(), KERNEL)
    assert ae.module is refresh_module
    assert [len(gp.passes) for gp in ae.plan.groups] == [1, 1, 2, 3, 1, 2, 1]
    ae.set_nnps(LinkedListNNPS(3, [fluid], radius_scale=KERNEL.radius_scale))
    halo = FakeHalo([fluid])
    ae.set_halo(halo)
    return fluid, ae, halo


def test_the_runtime_follows_the_plans_refresh_schedule(refreshing):
    """The schedule itself is tested in tests/test_plan.py; here, that the
    refreshes happen when it says, with the values of that moment."""
    fluid, ae, halo = refreshing
    assert ae.plan.refreshes[1] == {"fluid": ["p"]}
    ae.compute(0.0, 0.1)
    calls = [c for c in halo.calls if c[1] in (["p"], ["r"])]
    assert [c[:2] for c in calls] == [("fluid", ["p"]), ("fluid", ["r"]), ("fluid", ["r"])]
    _, _, p_then, s_then = calls[0]
    np.testing.assert_array_equal(p_then, 2.0 * fluid.rho)  # after WriteP ran...
    np.testing.assert_array_equal(s_then, -1.0)  # ...and before ReadPQ


def test_no_refresh_without_a_halo(refresh_module):
    fluid = refresh_fluid()
    ae = AccelerationEval([fluid], refresh_groups(), KERNEL)
    ae.set_nnps(LinkedListNNPS(3, [fluid], radius_scale=KERNEL.radius_scale))
    ae.compute(0.0, 0.1)  # nothing to refresh through, and no error
    np.testing.assert_allclose(fluid.t, 2.0 * fluid.sw)


def test_neighbour_search_errors(refresh_module):
    fluid = refresh_fluid()
    ae = AccelerationEval([fluid], refresh_groups(), KERNEL)
    with pytest.raises(RuntimeError, match="no neighbour search was set"):
        ae.compute(0.0, 0.1)
    with pytest.raises(ValueError, match="radius_scale 3.0 differs from the kernel's 2.0"):
        ae.set_nnps(LinkedListNNPS(3, [fluid], radius_scale=3.0))
    other = get_particle_array(name="other", x=[0.0], h=0.1)
    with pytest.raises(ValueError, match="has no array 'fluid'"):
        ae.set_nnps(LinkedListNNPS(3, [other], radius_scale=2.0))


def test_matrix_attribute_is_flattened():
    """A 2-D numpy attribute (e.g. a 3x3 matrix) becomes a 9-element field."""
    pa = get_particle_array(name="fluid", x=[1.0, 2.0], y=[0.5, -1.0], h=0.1)
    pa.add_property("q")
    eq = E.ScaleByMatrix("fluid", None, mat=np.arange(9.0).reshape(3, 3))
    ae = AccelerationEval([pa], [Group([eq])], KERNEL)
    ae.compute(0.0, 0.1)
    np.testing.assert_allclose(pa.q, 4.0 * pa.x + 5.0 * pa.y)


def test_unused_properties_are_reported():
    pa = get_particle_array(name="fluid", x=[0.0, 0.1], h=0.1, m=1.0)
    pa.add_property("q")
    pa.add_property("never_used")
    eq = E.ScaleByMatrix("fluid", None, mat=np.eye(3))
    ae = AccelerationEval([pa], [Group([eq])], KERNEL)
    unused = ae.unused_properties()["fluid"]
    assert "never_used" in unused
    # Used by the equation (x, y, q), bookkeeping, h and output arrays are not.
    for p in ("x", "y", "q", "gid", "tag", "h", "rho", "m"):
        assert p not in unused


def test_planning_is_separate_from_building(tmp_path, monkeypatch, refresh_module):
    shared = os.environ.get("PSPH_CACHE_DIR")
    monkeypatch.setenv("PSPH_CACHE_DIR", str(tmp_path))
    fluid = refresh_fluid()
    ae = AccelerationEval([fluid], refresh_groups(), KERNEL, build=False)
    assert "cdef class Runner" in ae.print_source() and ae.plan.refreshes
    assert ae.runner is None and not any(tmp_path.iterdir())
    with pytest.raises(RuntimeError, match="not built .*call build"):
        ae.compute(0.0, 0.1)
    if shared is None:
        monkeypatch.delenv("PSPH_CACHE_DIR")
    else:
        monkeypatch.setenv("PSPH_CACHE_DIR", shared)  # (compiled there already)
    info = ae.build()
    assert ae.build_info is info and ae.runner is not None
    ae.set_nnps(LinkedListNNPS(3, [fluid], radius_scale=KERNEL.radius_scale))
    ae.compute(0.0, 0.1)
    np.testing.assert_array_equal(fluid.p, 2.0 * fluid.rho)  # WriteP ran


class SumSourceSA(Equation):
    """t_i = sum_j sa_j W_ij: reads what an earlier group wrote, from sources."""

    def initialize(self, d_idx, d_t):
        d_t[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_t, s_sa, WIJ):
        d_t[d_idx] += s_sa[s_idx] * WIJ


@pytest.mark.parametrize("real", [False, True])
def test_periodic_copies_of_a_neighbour_sum_are_complete(real):
    """A neighbour sum of a real=False group, read from the periodic ghosts
    by the next group: the ghosts carry their originals' sums (the halo is
    one radius wide, so a ghost's own sum would miss neighbours)."""
    from tvf_reference import make_pairs

    from psph.base.kernels import QuinticSpline
    from psph.base.nnps import DomainManager

    rng = np.random.default_rng(5)
    n = 150
    pa = get_particle_array(name="fluid", x=rng.random(n), y=rng.random(n), h=0.07,
                            m=rng.uniform(0.5, 1.5, n), additional_props=["sa", "t"])
    groups = [Group([E.SumWA("fluid", ["fluid"])], real=real),
              Group([SumSourceSA("fluid", ["fluid"])])]
    dm = DomainManager(xmin=0.0, xmax=1.0, ymin=0.0, ymax=1.0, periodic_in_x=True,
                       periodic_in_y=True)
    p0 = {k: np.array(pa.properties[k][:n]) for k in ("x", "y", "h", "m", "u", "v")}
    SPHEvaluator([pa], groups, dim=2, kernel=QuinticSpline(dim=2),
                 domain_manager=dm).evaluate()
    pr = make_pairs(p0, box=1.0)
    sa = pr.sum(p0["m"][pr.j] * pr.WIJ, n)
    t = pr.sum(sa[pr.j] * pr.WIJ, n)
    np.testing.assert_allclose(pa.sa[:n], sa, rtol=1e-12)
    np.testing.assert_allclose(pa.t[:n], t, rtol=1e-12)


# -- groups of groups (PySPH's iterated sequence of groups) ---------------------------

class SumSourceK(Equation):
    """s = sum_j k_j W_ij: reads what the first sub-group wrote."""

    def initialize(self, d_idx, d_s):
        d_s[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_s, s_k, WIJ):
        d_s[d_idx] += s_k[s_idx] * WIJ


def test_group_of_groups_iterates_the_sequence_until_all_converge():
    pa = get_particle_array(name="a", x=np.arange(4.0) * 0.05, h=0.1,
                            additional_props=["k", "s"])
    first = E.CountIterations("a", target=3)
    second = E.CountIterations("a", target=5)
    reader = SumSourceK("a", ["a"])
    groups = [Group([Group([first]), Group([reader, second])], iterate=True,
                    max_iterations=10, min_iterations=2)]
    ae = AccelerationEval([pa], groups, KERNEL)
    assert [len(c.passes) for c in ae.plan.groups[0].children] == [1, 2]
    ae.set_nnps(LinkedListNNPS(1, [pa], radius_scale=KERNEL.radius_scale))
    ae.compute(0.0, 0.1)
    # Both sub-groups ran 5 times (until the slower converged), in turn.
    assert (first.count, second.count) == (5, 5)
    np.testing.assert_array_equal(pa.k, 10.0)
    # The reader ran in the fifth pass of the second sub-group (after the
    # particle pass that made k = 10).
    w = np.array([[KERNEL.kernel([xi - xj, 0, 0], abs(xi - xj), 0.1) for xj in pa.x]
                  for xi in pa.x])
    np.testing.assert_allclose(pa.s, w @ np.full(4, 10.0), rtol=1e-12)
    # Not iterated: once through.
    first.count = second.count = 0
    pa.k[:] = 0.0
    ae2 = AccelerationEval([pa], [Group([Group([first]), Group([second])])], KERNEL)
    ae2.set_nnps(LinkedListNNPS(1, [pa], radius_scale=KERNEL.radius_scale))
    ae2.compute(0.0, 0.1)
    assert (first.count, second.count) == (1, 1)


def test_group_of_groups_errors():
    with pytest.raises(TypeError, match="not a mix"):
        Group([Group([E.CountIterations("a")]), E.CountIterations("a")])
    with pytest.raises(TypeError, match="one level deep"):
        Group([Group([Group([E.CountIterations("a")])])])


_CRASHING_PASS = """
import numpy as np
from psph.base.utils import get_particle_array
from psph.sph.equation import Equation, Group
from psph.tools.sph_evaluator import SPHEvaluator

class Harmless(Equation):
    def initialize(self, d_idx, d_p):
        d_p[d_idx] = 0.0

class WritesFarAway(Equation):
    def loop(self, d_idx, s_idx, d_p, WIJ):
        d_p[d_idx + 1000000000] += WIJ  # far outside the array: a segmentation fault

fluid = get_particle_array(name="fluid", x=np.arange(8.0), y=np.zeros(8), h=1.5, m=1.0,
                           rho=1.0)
SPHEvaluator([fluid], [Group([Harmless("fluid", None)]),
                       Group([WritesFarAway("fluid", ["fluid"])])], dim=2).evaluate()
"""


def test_a_crash_in_a_compiled_pass_names_the_pass_its_group_and_equations(tmp_path):
    """The fatal message of a crash inside compiled code said where Python
    was (the evaluator's loop over the passes), not which pass: now the
    innermost frame is the pass, named with its group, array and equations."""
    import re
    import signal
    import subprocess
    import sys

    script = tmp_path / "crashing_pass.py"
    script.write_text(_CRASHING_PASS)
    run = subprocess.run([sys.executable, "-X", "faulthandler", str(script)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == -signal.SIGSEGV, run.stderr
    frames = [line.strip() for line in run.stderr.splitlines() if line.strip().startswith("File")]
    assert re.fullmatch(r'File ".*acceleration_eval\.py", line \d+ in psph pass_\d+ '
                        r"\(group 1 fluid: WritesFarAway\)", frames[0]), run.stderr


def test_a_named_pass_frame_renames_only_what_python_3_9_has():
    """The frame a pass is called through gets its name by ``co_name``
    alone (what faulthandler prints): ``co_qualname`` is Python 3.11's, and
    psph runs on 3.9 (``code.replace`` refuses unknown fields there)."""
    from psph.sph.acceleration_eval import _named_call

    named = _named_call(lambda t, dt: t + dt, "psph pass_7 (group 2 fluid: X)")
    assert named(1.0, 2.0) == 3.0
    assert named.__code__.co_name == "psph pass_7 (group 2 fluid: X)"
    template = _named_call(lambda t, dt: None, "other").__code__
    if hasattr(template, "co_qualname"):
        assert named.__code__.co_qualname == template.co_qualname  # untouched
