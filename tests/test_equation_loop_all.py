"""``loop_all`` and helper functions (``_get_helpers_``) in the equation
language, and the equations that use them (the mixed kernel correction, the
CRKSPH correction, the density filters, the gradient corrections' solve in
psph.sph.wc.linalg),
against NumPy brute force on the scene of tests/sph_reference.py. One compiled module serves
the compiled checks; the errors are checked on the plan alone."""

import numpy as np
import pytest
from sph_reference import assert_close, make_scene, pairs, state

from psph.base.kernels import QuinticSpline
from psph.codegen.plan import build_plan
from psph.codegen.translator import CodeGenerationError
from psph.sph.equation import Equation, Group, declare
from psph.sph.wc.basic import ContinuityEquationDeltaSPHPreStep
from psph.sph.wc.crksph import (
    CRKSPH,
    CRKSPHPreStep,
    CRKSPHSymmetric,
    NumberDensity,
    SummationDensityCRKSPH,
)
from psph.sph.wc.density_correction import MLSFirstOrder2D, ShepardFilter
from psph.sph.wc.kernel_correction import (
    MixedGradientCorrection,
    MixedKernelCorrectionPreStep,
)
from psph.sph.wc.linalg import (
    augmented_matrix,
    dot,
    gj_solve,
    identity,
    mat_mult,
    mat_vec_mult,
)
from psph.tools.sph_evaluator import SPHEvaluator

DIM = 2
KERNEL = QuinticSpline(dim=DIM)


def weighted_count(m=[0.0, 0.0], idx=[0, 0], n=0, lim=0.0):  # noqa: B006
    """How many of ``m[idx[k]]``, k < n, exceed ``lim`` (an integer helper
    that reads a long array and calls another helper)."""
    c = 0
    for k in range(n):
        c += above(m[idx[k]], lim)
    return c


def above(a=0.0, lim=0.0):
    if a > lim:
        return 1
    return 0


class GradientSum(Equation):
    """sum_j m_j DWIJ (records the corrected gradient of the equation before it)."""

    def initialize(self, d_idx, d_gsum):
        d_gsum[3 * d_idx] = 0.0
        d_gsum[3 * d_idx + 1] = 0.0
        d_gsum[3 * d_idx + 2] = 0.0

    def loop(self, d_idx, s_idx, d_gsum, s_m, DWIJ):
        d_gsum[3 * d_idx] += s_m[s_idx] * DWIJ[0]
        d_gsum[3 * d_idx + 1] += s_m[s_idx] * DWIJ[1]
        d_gsum[3 * d_idx + 2] += s_m[s_idx] * DWIJ[2]


class NeighbourStats(Equation):
    """loop_all then loop over the same sources: per source, ``cnt`` counts
    the neighbours and ``nheavy`` those heavier than ``self.mlim`` (helpers),
    ``sa`` sums their masses; ``loop`` then adds m_j W_ij cnt_i, with the
    count so far (loop_all of a source runs before its loop)."""

    def __init__(self, dest, sources, mlim=1.0):
        self.mlim = mlim
        super().__init__(dest, sources)

    def _get_helpers_(self):
        return [weighted_count, above]

    def initialize(self, d_idx, d_cnt, d_sa, d_sb, d_nheavy):
        d_cnt[d_idx] = 0
        d_nheavy[d_idx] = 0
        d_sa[d_idx] = 0.0
        d_sb[d_idx] = 0.0

    def loop_all(self, d_idx, s_idx, d_cnt, d_sa, d_nheavy, s_m, NBRS, N_NBRS):
        k = declare("int")
        d_cnt[d_idx] += N_NBRS
        d_nheavy[d_idx] += weighted_count(s_m, NBRS, N_NBRS, self.mlim)
        for k in range(N_NBRS):
            s_idx = NBRS[k]
            d_sa[d_idx] += s_m[s_idx]

    def loop(self, d_idx, s_idx, d_sb, d_cnt, s_m, WIJ):
        d_sb[d_idx] += s_m[s_idx] * WIJ * d_cnt[d_idx]


def scene():
    fluid, boundary = make_scene(DIM, seed=71)
    for pa in (fluid, boundary):
        # A linear density: the corrected gradient gives its gradient exactly.
        pa.properties["rho"][:] = 1000.0 + 3.0 * pa.properties["x"] - 2.0 * pa.properties["y"]
        pa.properties["m"][:] *= 1.0 + 0.05 * np.sin(7.0 * pa.properties["x"])
    fluid.add_property("m_mat", stride=9)
    fluid.add_property("dw_gamma", stride=3)
    for name in ("cwij", "sa", "sb"):
        fluid.add_property(name)
    for name in ("cnt", "nheavy"):
        fluid.add_property(name, type="long")
    # CRKSPH on the boundary block, with the volume of the gradient (m/rho).
    for name, stride in (("ai", 1), ("gradai", DIM), ("bi", DIM), ("gradbi", DIM * DIM),
                         ("cwij", 1), ("V", 1)):
        boundary.add_property(name, stride=stride)
    bp = boundary.properties
    bp["V"][:] = bp["rho"] / bp["m"]
    boundary.add_property("gsum", stride=3)
    boundary.add_property("rhofac")
    fluid.add_property("V")
    for pa in (fluid, boundary):
        pa.add_property("rhotmp")
    return fluid, boundary


def bump(fluid):
    """Make the fluid's density non-linear before the filters run."""
    p = fluid.properties
    p["rho"][:] += 5.0 * np.sin(9.0 * p["x"]) * np.cos(7.0 * p["y"])


def groups(mlim, fluid, boundary):
    return [Group([MixedKernelCorrectionPreStep("fluid", ["fluid"], dim=DIM),
                   CRKSPHPreStep("boundary", ["boundary"], dim=DIM)], real=False),
            Group([MixedGradientCorrection("fluid", ["fluid"], dim=DIM, tol=1e9),
                   ContinuityEquationDeltaSPHPreStep("fluid", ["fluid"]),
                   CRKSPH("boundary", ["boundary"], dim=DIM, tol=1e9),
                   ContinuityEquationDeltaSPHPreStep("boundary", ["boundary"])]),
            Group([NeighbourStats("fluid", ["fluid", "boundary"], mlim=mlim)]),
            Group([CRKSPHSymmetric("boundary", ["boundary"], dim=DIM),
                   GradientSum("boundary", ["boundary"]),
                   NumberDensity("fluid", ["fluid"])]),
            Group([SummationDensityCRKSPH("boundary", ["boundary"])], pre=lambda: cw(boundary),
                  real=False),
            # (the boundary's rhotmp keeps SummationDensityCRKSPH's result)
            Group([MLSFirstOrder2D("fluid", ["fluid"]), ShepardFilter("boundary", ["boundary"])],
                  pre=lambda: bump(fluid), real=False)]


def cw(boundary):
    """A cwij that does not depend on the order of the pairs (CRKSPH leaves
    the last pair's): for SummationDensityCRKSPH."""
    boundary.properties["cwij"][:] = 1.0 + 0.1 * np.cos(5.0 * boundary.properties["x"])


@pytest.fixture(scope="module")
def evaluated():
    fluid, boundary = scene()
    mlim = float(np.median(np.concatenate([fluid.properties["m"], boundary.properties["m"]])))
    f0, b0 = state(fluid), state(boundary)
    SPHEvaluator([fluid, boundary], groups(mlim, fluid, boundary), dim=DIM,
                 kernel=KERNEL).evaluate()
    return fluid, f0, b0, mlim, boundary


def test_mixed_kernel_correction_matches_numpy(evaluated):
    fluid, f0, _, _, _ = evaluated
    n = len(f0["x"])  # real=False: every particle
    cw, gamma, mat = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 9))
    for i in range(n):
        nb = list(pairs(f0, f0, i, KERNEL, DIM))
        vol = {p.j: f0["m"][p.j] / f0["rho"][p.j] for p in nb}
        cw[i] = sum(vol[p.j] * p.WIJ for p in nb)
        gamma[i] = sum(vol[p.j] * p.DWIJ for p in nb) / cw[i]
        for p in nb:
            if p.RIJ > 1e-12:
                bar = (p.DWIJ - gamma[i]) / cw[i]
                for a in range(DIM):
                    for b in range(DIM):
                        mat[i, 3 * a + b] -= vol[p.j] * bar[a] * p.XIJ[b]
    assert_close(fluid.properties["cwij"], cw, "cwij")
    assert_close(fluid.properties["dw_gamma"].reshape(-1, 3), gamma, "dw_gamma")
    assert_close(fluid.properties["m_mat"].reshape(-1, 9), mat, "m_mat")
    # The mixed-corrected gradient of a linear field is exact (gj_solve helper).
    nr = fluid.num_real_particles
    got = fluid.properties["gradrho"].reshape(-1, 3)[:nr, :DIM]
    np.testing.assert_allclose(got, np.broadcast_to([3.0, -2.0], got.shape), rtol=1e-9,
                               atol=1e-9)


def test_loop_all_neighbour_lists_helpers_and_order(evaluated):
    fluid, f0, b0, mlim, _ = evaluated
    nr = fluid.num_real_particles
    cnt, heavy, sa, sb = (np.zeros(nr) for _ in range(4))
    for i in range(nr):
        for s in (f0, b0):
            nb = list(pairs(f0, s, i, KERNEL, DIM))
            cnt[i] += len(nb)
            heavy[i] += sum(s["m"][p.j] > mlim for p in nb)
            sa[i] += sum(s["m"][p.j] for p in nb)
            sb[i] += sum(s["m"][p.j] * p.WIJ for p in nb) * cnt[i]
    assert heavy.min() > 0 and (cnt - heavy).min() > 0
    np.testing.assert_array_equal(fluid.properties["cnt"][:nr], cnt)
    np.testing.assert_array_equal(fluid.properties["nheavy"][:nr], heavy)
    assert_close(fluid.properties["sa"][:nr], sa, "sa")
    assert_close(fluid.properties["sb"][:nr], sb, "sb")


def crksph_reference(b):
    """A_i, B_i and their gradients (eqs. 12-15 of Frontiere et al. 2017) by
    NumPy: the moments over each particle's neighbours, m2 inverted by
    numpy.linalg.inv, the derivatives by the chain rule."""
    n, d = len(b["x"]), DIM
    out = {k: [] for k in ("ai", "gradai", "bi", "gradbi")}
    for i in range(n):
        nb = list(pairs(b, b, i, KERNEL, DIM))
        v = np.array([1.0 / b["V"][p.j] for p in nb])
        w = np.array([p.WIJ for p in nb])
        dw = np.array([p.DWIJ[:d] for p in nb])
        x = np.array([p.XIJ[:d] for p in nb])
        eye = np.eye(d)
        m0, m1 = v @ w, np.einsum("j,j,ja->a", v, w, x)
        m2 = np.einsum("j,j,ja,jb->ab", v, w, x, x)
        gm0 = v @ dw
        gm1 = np.einsum("j,ja,jg->ga", v, x, dw) + np.einsum("j,j,ag->ga", v, w, eye)
        gm2 = (np.einsum("j,ja,jb,jg->gab", v, x, x, dw)
               + np.einsum("j,j,ja,bg->gab", v, w, x, eye)
               + np.einsum("j,j,jb,ag->gab", v, w, x, eye))
        inv = np.linalg.inv(m2)
        a = 1.0 / (m0 - m1 @ inv @ m1)
        bvec = -inv @ m1
        # d(m2^-1) = -m2^-1 (d m2) m2^-1
        dinv = -np.einsum("af,gfp,pb->gab", inv, gm2, inv)
        dquad = (np.einsum("ab,gb,a->g", inv, gm1, m1) + np.einsum("ab,b,ga->g", inv, m1, gm1)
                 + np.einsum("gab,a,b->g", dinv, m1, m1))
        out["ai"].append(a)
        out["gradai"].append(-a * a * (gm0 - dquad))
        out["bi"].append(bvec)
        out["gradbi"].append(-(np.einsum("gab,b->ga", dinv, m1) + np.einsum("ab,gb->ga", inv,
                                                                              gm1)))
    return {k: np.array(val).reshape(n, -1) for k, val in out.items()}


def test_crksph_coefficients_match_numpy_and_reproduce_linear_gradients(evaluated):
    *_, boundary = evaluated
    b0 = state(boundary)
    ref = crksph_reference(b0)
    for name in ("ai", "gradai", "bi", "gradbi"):
        assert_close(boundary.properties[name].reshape(len(b0["x"]), -1), ref[name], name,
                     rtol=1e-9)
    # The reproducing kernel's gradient of a linear density is exact.
    nr = boundary.num_real_particles
    got = boundary.properties["gradrho"].reshape(-1, 3)[:nr, :DIM]
    np.testing.assert_allclose(got, np.broadcast_to([3.0, -2.0], got.shape), rtol=1e-8,
                               atol=1e-8)


def test_density_filters(evaluated):
    """MLS: sum_j m_j (beta . p_ij) W_ij with A beta = e_1 (numpy.linalg.solve);
    Shepard: sum m W / sum V W; both from the densities copied to rhotmp
    (real=False: on the remote particles too, which are sources)."""
    fluid, *_, boundary = evaluated
    for pa, kind in ((fluid, "mls"), (boundary, "shepard")):
        s = state(pa)
        nr = pa.get_number_of_particles()
        want = np.zeros(nr)
        for i in range(nr):
            nb = list(pairs(s, s, i, KERNEL, DIM))
            w = np.array([p.WIJ for p in nb])
            m = np.array([s["m"][p.j] for p in nb])
            vol = m / np.array([s["rhotmp"][p.j] for p in nb])
            if kind == "shepard":
                want[i] = (m @ w) / (vol @ w)
                continue
            pij = np.array([[1.0, p.XIJ[0], p.XIJ[1]] for p in nb])
            a = np.einsum("j,ja,jb->ab", vol * w, pij, pij)
            beta = np.linalg.solve(a, [1.0, 0.0, 0.0])
            want[i] = np.sum(m * (pij @ beta) * w)
        assert_close(pa.properties["rho"][:nr], want, f"rho ({kind})", rtol=1e-10)
        assert np.abs(want - s["rhotmp"][:nr]).max() > 1e-3  # it changed the density


def test_crksph_symmetric_number_density_and_summation_density(evaluated):
    """CRKSPHSymmetric's DWIJ (through sum m_j DWIJ), NumberDensity's V and
    SummationDensityCRKSPH's rho against NumPy, from the coefficients the
    module computed (checked above)."""
    fluid, f0, *_, boundary = evaluated
    b = state(boundary)
    n, d = len(b["x"]), DIM
    gsum, rho = np.zeros((n, 3)), np.zeros(n)

    def corrected(i, j, xij, rij, h, sign):
        """grad W^R of particle i at x_ij (sign -1: particle j's, at x_ji)."""
        xij = np.asarray(xij, dtype=float)
        grad = [0.0, 0.0, 0.0]
        KERNEL.gradient(list(xij), rij, h, grad)
        w = KERNEL.kernel(list(xij), rij, h)
        a, ga = b["ai"][i], b["gradai"].reshape(n, d)[i]
        bi, gb = b["bi"].reshape(n, d)[i], b["gradbi"].reshape(n, d, d)[i]
        bx = sign * bi @ xij[:d]
        dbx = sign * gb @ xij[:d]
        return (sign * a * np.array(grad[:d]) + ga * w) * (1 + bx) + a * (dbx + bi) * w

    for i in range(boundary.num_real_particles):
        for p in pairs(b, b, i, KERNEL, DIM):
            ti = corrected(i, p.j, p.XIJ, p.RIJ, b["h"][i], 1.0)
            tj = corrected(p.j, i, p.XIJ, p.RIJ, b["h"][p.j], -1.0)
            gsum[i, :d] += b["m"][p.j] * 0.5 * (ti - tj)
    nr = boundary.num_real_particles
    assert_close(boundary.gsum.reshape(-1, 3)[:nr], gsum[:nr], "sum m DWIJ (symmetric)",
                 rtol=1e-9)
    # SummationDensityCRKSPH with the order-free cwij the test set
    cwij = 1.0 + 0.1 * np.cos(5.0 * b["x"])
    for i in range(nr):
        nb = list(pairs(b, b, i, KERNEL, DIM))
        vj = np.array([1.0 / b["V"][p.j] for p in nb])
        w = np.array([p.WIJ for p in nb])
        rho[i] = b["m"][i] * np.sum(vj * cwij[i] * w) / np.sum(vj * vj * cwij[i] * w)
    assert_close(boundary.properties["rhotmp"][:nr], rho[:nr], "rho (SummationDensityCRKSPH)")
    # NumberDensity: sum_j W(x_ij, h_i), on the fluid
    fs = state(fluid)
    nf = fluid.num_real_particles
    v = np.zeros(nf)
    for i in range(nf):
        for p in pairs(fs, fs, i, KERNEL, DIM):
            v[i] += KERNEL.kernel(list(p.XIJ), p.RIJ, fs["h"][i])
    assert_close(fluid.V[:nf], v, "V (NumberDensity)")


def test_linalg_helpers_in_python_match_numpy():
    rng = np.random.default_rng(3)
    n = 3
    a = rng.normal(size=(n, n)) + 4.0 * np.eye(n)
    b = rng.normal(size=(n, 2))
    aug = [0.0] * (n * (n + 2))
    augmented_matrix(list(a.ravel()), list(b.ravel()), n, 2, n, aug)
    x = [0.0] * (2 * n)
    assert gj_solve(aug, n, 2, x) == 0.0
    np.testing.assert_allclose(np.reshape(x, (n, 2)), np.linalg.solve(a, b), rtol=1e-12)
    singular = [1.0, 2.0, 0.0, 2.0, 4.0, 1.0]  # [[1, 2], [2, 4]] | [0, 1]
    out = [7.0, 7.0]
    assert gj_solve(singular, 2, 1, out) == 1.0 and out == [7.0, 7.0]
    eye, prod, vec = [9.0] * 9, [0.0] * 9, [0.0] * 3
    identity(eye, 3)
    mat_mult(list(a.ravel()), eye, 3, prod)
    np.testing.assert_array_equal(np.reshape(prod, (3, 3)), a)
    mat_vec_mult(list(a.ravel()), list(b[:, 0]), 3, vec)
    np.testing.assert_allclose(vec, a @ b[:, 0], rtol=1e-14)
    assert dot(list(b[:, 0]), list(b[:, 1]), 3) == pytest.approx(b[:, 0] @ b[:, 1])


def scale_into(a=[0.0], i=0, f=1.0):  # noqa: B006
    a[i] = a[i] * f


def double_it(a=[0.0], i=0):  # noqa: B006
    scale_into(a, i, 2.0)


class WritesThroughHelpers(Equation):
    def _get_helpers_(self):
        return [scale_into, double_it]

    def loop(self, d_idx, s_idx, d_sa, s_m):
        double_it(d_sa, d_idx)


def test_what_a_helper_writes_the_method_writes():
    """The plan's analysis of writes (the halo refresh schedule) sees an
    array written through helpers that the method passes it to."""
    fluid, _ = scene()
    plan = build_plan([fluid], [Group([WritesThroughHelpers("fluid", ["fluid"])])], KERNEL,
                      DIM)
    (nbr,) = [p for p in plan.passes if p.kind == "neighbours"]
    assert nbr.writes == {"sa"} and nbr.source_reads["fluid"] >= {"m"}
    helpers = {f.name.split("_", 1)[1]: f for f in plan.helper_functions}
    assert helpers["scale_into"].written_args == {0} and helpers["double_it"].written_args \
        == {0}


# -- what is not supported: clear errors naming the equation and method -----------------
class SymbolInLoopAll(Equation):
    def loop_all(self, d_idx, d_sa, NBRS, N_NBRS, WIJ):
        d_sa[d_idx] = WIJ


class NbrsInLoop(Equation):
    def loop(self, d_idx, s_idx, d_sa, NBRS):
        d_sa[d_idx] = NBRS[0]


class UnlistedHelper(Equation):
    def loop(self, d_idx, s_idx, d_sa, s_m):
        d_sa[d_idx] += above(s_m[s_idx], 1.0)


class BadHelpers(Equation):
    def _get_helpers_(self):
        return [above, 3.0]

    def loop(self, d_idx, s_idx, d_sa):
        d_sa[d_idx] = 1.0


@pytest.mark.parametrize("eq,sources,message", [
    (SymbolInLoopAll, ["fluid"], r"SymbolInLoopAll.loop_all \(.*, line \d+\): the pair "
                                 "symbol WIJ is not available in loop_all"),
    (NbrsInLoop, ["fluid"], r"NbrsInLoop.loop \(.*, line \d+\): NBRS is only available "
                            "in loop_all"),
    (SymbolInLoopAll, None, "SymbolInLoopAll.loop_all runs over the neighbours of each "
                            "particle but the equation has no sources"),
    (UnlistedHelper, ["fluid"], "UnlistedHelper.loop .*call to the function 'above', which "
                                "is not a helper: list it in the class's _get_helpers_"),
    (BadHelpers, ["fluid"], "BadHelpers._get_helpers_: 3.0 is not a plain function"),
])
def test_unsupported_uses_name_the_equation_and_method(eq, sources, message):
    fluid, _ = scene()
    with pytest.raises(CodeGenerationError, match=message):
        build_plan([fluid], [Group([eq("fluid", sources)])], KERNEL, DIM)


def test_openmp_gives_the_serial_result_bitwise(evaluated):
    """The same groups (loop_all, helpers, pre callables, real=False groups)
    with the destinations shared among OpenMP threads: each destination's
    sums run in the same order, so the result is the serial one, bit for bit."""
    fluid, _, _, mlim, boundary = evaluated
    par_fluid, par_boundary = scene()
    ev = SPHEvaluator([par_fluid, par_boundary], groups(mlim, par_fluid, par_boundary),
                      dim=DIM, kernel=KERNEL, openmp=True)
    assert "prange" in ev.acceleration_eval.print_source()
    ev.evaluate()
    for serial, par in ((fluid, par_fluid), (boundary, par_boundary)):
        for prop in serial.properties:
            np.testing.assert_array_equal(par.properties[prop], serial.properties[prop],
                                          err_msg=f"{serial.name}.{prop}")
