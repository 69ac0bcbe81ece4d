"""Stage 3 of the lowering on its own: loop plan -> Cython source (text only)."""

import re
import warnings

import equations_for_tests as E
import numpy as np
import pytest

from psph.base.kernels import CubicSpline
from psph.base.utils import get_particle_array
from psph.codegen.cython_writer import CANDIDATE_BLOCK, HEADER, write_cython
from psph.codegen.plan import NeighbourWriteWarning, build_plan
from psph.codegen.translator import CodeGenerationError
from psph.sph.equation import Group


def arrays():
    rng = np.random.default_rng(1)
    props = dict(x=rng.random(6), y=rng.random(6), z=rng.random(6), h=0.2, m=1.0,
                 additional_props=["sa", "sb", {"name": "cnt", "type": "int"}])
    return [get_particle_array(name="fluid", **props),
            get_particle_array(name="solid", **props)]


def source(groups, dim=3, openmp=False):
    plan = build_plan(arrays(), groups, CubicSpline(dim=dim), dim, add_properties=True)
    return write_cython(plan, openmp=openmp)


def normalise(text: str) -> str:
    """Drop ``self.``: the loops may be Runner methods or module functions that
    receive the Runner's pointers as arguments."""
    return re.sub(r"\bself\.", "", text)


def block(src: str, start: int) -> str:
    """The lines from ``start`` to the next line indented no deeper."""
    line_start = src.rindex("\n", 0, start) + 1
    indent = start - line_start
    lines = src[line_start:].split("\n")
    out = [lines[0]]
    for line in lines[1:]:
        if line.strip() and len(line) - len(line.lstrip()) <= indent:
            break
        out.append(line)
    return "\n".join(out)


def neighbour_method(src: str, index: int) -> str:
    """The (normalised) text of the function that runs neighbour pass ``index``
    for one destination particle."""
    return normalise(block(src, src.index(f"cdef void _nb_{index}(")))


def loops_text(src: str) -> str:
    """Everything the passes run: the neighbour functions and the Runner."""
    parts = [neighbour_method(src, int(k)) for k in re.findall(r"cdef void _nb_(\d+)\(", src)]
    return "\n".join(parts + [normalise(src[src.index("cdef class Runner:"):])])


def source_loop(src: str, index: int, source_name: str) -> str:
    """The neighbour loop over one source inside ``_nb_<index>``."""
    body = neighbour_method(src, index)
    start = body.index(f"# neighbours in {source_name!r}")
    end = body.find("# neighbours in ", start + 1)
    return body[start:end if end > 0 else len(body)]


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_only_the_used_dimensions_are_computed(dim):
    src = source([Group([E.DistanceOnly("fluid", ["solid"])])], dim=dim)
    nb = neighbour_method(src, 0)
    axes = "xyz"[:dim]
    for k, c in enumerate("xyz"):
        used = c in axes
        assert (f"XIJ[{k}] = {c}i - a_solid_{c}[s_idx]" in nb) == used
        assert (f"{c}i = a_fluid_{c}[d_idx]" in nb) == used
        if c != "x":  # x is the row: its cells are one run of particles
            assert (f"for i{c} in range(i{c}0, i{c}1):" in nb) == used
        assert (f"c{c} = <long>floor(" in nb) == used
    assert "for ix in range" not in nb
    assert "for k in range(cs_solid[c + ix0], cs_solid[c + ix1]):" in nb
    # Unused components are zero, once, outside the neighbour loop.
    for k in range(dim, 3):
        assert nb.count(f"XIJ[{k}] = 0.0") == 1
    terms = " + ".join(f"XIJ[{a}] * XIJ[{a}]" for a in range(dim))
    assert f"R2IJ = {terms}\n" in nb
    lin = {1: "c = 0\n", 2: "c = g_n0 * iy\n",
           3: "c = g_n0 * (iy + g_n1 * iz)\n"}[dim]
    assert lin in nb


def test_2d_has_no_z_terms_anywhere_in_the_passes():
    src = source([Group([E.GradientOnly("fluid", ["solid"]),
                         E.VelocityDivergence("fluid", ["solid"])])], dim=2)
    runner = loops_text(src)
    assert not re.search(r"\bzi\b", runner)
    assert "a_solid_z" not in runner and "a_fluid_z" not in runner
    assert not re.search(r"\bwi\b", runner) and "a_solid_w" not in runner
    assert "for iz" not in runner and "cz =" not in runner
    assert "VIJ[2] = 0.0" in runner and "DWIJ[2] = 0.0" in runner


def test_3d_has_z_terms():
    src = source([Group([E.VelocityDivergence("fluid", ["solid"])])], dim=3)
    nb = neighbour_method(src, 0)
    assert "XIJ[2] = zi - a_solid_z[s_idx]" in nb
    assert "VIJ[2] = wi - a_solid_w[s_idx]" in nb
    assert "for iz in range(iz0, iz1):" in nb
    assert "= 0.0" not in nb  # no unused components


def test_symbols_not_asked_for_are_absent():
    src = source([Group([E.DistanceOnly("fluid", ["solid"])])])
    nb = neighbour_method(src, 0)
    assert "RIJ = sqrt(R2IJ)" in nb
    for absent in ("K_kernel", "K_gradient", "HIJ", "WIJ", "WI", "WJ", "DWIJ", "DWI",
                   "DWJ", "VIJ", "RHOIJ", "RHOIJ1", "EPS", "rhoi", "ui"):
        assert not re.search(rf"\b{absent}\b", nb), absent
    # The kernel functions are defined in the module but never called.
    assert "cdef inline double K_kernel(" in src
    runner = loops_text(src)
    assert "K_kernel(" not in runner and "K_gradient(" not in runner


def test_kernel_calls_only_for_kernel_symbols():
    src = source([Group([E.SumWA("fluid", ["solid"]), E.GradientOnly("fluid", ["fluid"])])])
    solid = source_loop(src, 1, "solid")
    fluid = source_loop(src, 1, "fluid")
    assert "WIJ = K_kernel(XIJ, RIJ, HIJ)" in solid and "K_gradient" not in solid
    assert "K_gradient(XIJ, RIJ, HIJ, DWIJ)" in fluid and "K_kernel" not in fluid
    assert "HIJ = 0.5 * (hi + hj)" in solid and "HIJ = 0.5 * (hi + hj)" in fluid


def test_each_symbol_is_computed_when_asked():
    src = source([Group([E.Everything("fluid", ["solid"])])])
    loop = source_loop(src, 1, "solid")
    for expected in ("RIJ = sqrt(R2IJ)", "HIJ = 0.5 * (hi + hj)",
                     "WIJ = K_kernel(XIJ, RIJ, HIJ)", "WI = K_kernel(XIJ, RIJ, hi)",
                     "WJ = K_kernel(XIJ, RIJ, hj)", "K_gradient(XIJ, RIJ, HIJ, DWIJ)",
                     "K_gradient(XIJ, RIJ, hi, DWI)", "K_gradient(XIJ, RIJ, hj, DWJ)",
                     "VIJ[0] = ui - a_solid_u[s_idx]",
                     "RHOIJ = 0.5 * (rhoi + a_solid_rho[s_idx])", "RHOIJ1 = 1.0 / RHOIJ",
                     "EPS = 0.01 * HIJ * HIJ"):
        assert expected in loop, expected
    # Symbols are computed after the neighbour test, and only once each.
    assert loop.index("continue") < loop.index("RIJ = sqrt(R2IJ)")
    assert loop.count("WIJ = ") == 1


def test_a_loop_over_its_own_array_tests_candidates_in_blocks():
    # fluid <- fluid in blocks of CANDIDATE_BLOCK, no branch on the test (a
    # NaN distance passes, as with the branch); fluid <- solid one at a time
    src = source([Group([E.CountsNeighbours("fluid", ["fluid", "solid"])])])
    own, other = source_loop(src, 1, "fluid"), source_loop(src, 1, "solid")
    assert f"for kb in range(cs_fluid[c + ix0], kend, {CANDIDATE_BLOCK}):" in own
    assert "npass += not (R2IJ >= g_rs2 * hmax * hmax)" in own
    assert own.index("npass += not") < own.index("s_idx = cand[k]") < \
        own.index("f0_loop_fluid(")
    assert "continue" not in own
    assert "for k in range(cs_solid[c + ix0], cs_solid[c + ix1]):" in other
    assert "if R2IJ >= g_rs2 * hmax * hmax:" in other and "cand" not in other
    assert f"cdef long cand[{CANDIDATE_BLOCK}]" in neighbour_method(src, 1)


def test_neighbour_criterion():
    nb = neighbour_method(source([Group([E.CountsNeighbours("fluid", ["solid"])])]), 1)
    assert "hmax = hi if hi > hj else hj" in nb
    assert "if R2IJ >= g_rs2 * hmax * hmax:" in nb
    assert "RIJ" not in nb  # the equation asked for no symbol


def test_openmp_uses_prange():
    groups = [Group([E.SumWA("fluid", ["solid"]), E.TaitLike("fluid")])]
    serial = source(groups)
    par = source(groups, openmp=True)
    assert "prange" not in serial
    assert "from cython.parallel cimport prange" in par
    assert par.count("for d_idx in prange(n, nogil=True, schedule='guided'):") == 2
    assert "with nogil:" not in par[par.index("cdef class Runner:"):]
    assert serial.count("for d_idx in range(n):") == 2


def test_parameter_struct_has_every_numeric_attribute():
    src = source([Group([E.Params("fluid")])])
    m = re.search(r"cdef struct P0_Params:\n((?:    .*\n)+)", src)
    assert m is not None
    fields = [line.strip() for line in m.group(1).splitlines()]
    assert fields == ["double alpha", "long count", "bint flag", "double coeffs[3]"]
    assert "label" not in src
    assert "self.p0.alpha = o.alpha" in src
    assert "self.p0.count = o.count" in src
    assert "if len(v) != 3:" in src and "self.p0.coeffs[j] = v[j]" in src
    assert "cdef P0_Params p0" in src


def test_equation_without_attributes_gets_a_placeholder_field():
    src = source([Group([E.SumWA("fluid", ["solid"])])])
    assert "cdef struct P0_SumWA:\n    int _unused\n" in src


def test_bindings_are_only_for_used_properties_and_arrays():
    src = source([Group([E.CountsNeighbours("fluid", ["solid"])])])
    assert "cdef int* a_fluid_cnt" in src
    assert "<int*>_addr(a, '<i4', 'fluid.cnt')" in src
    assert "cdef double* a_solid_h" in src and "a_solid_m" not in src
    assert "def bind_fluid(self, pa):" in src and "def bind_solid(self, pa):" in src
    assert "self.cs_solid = " in src and "self.cs_fluid" not in src


def test_real_flag_chooses_the_particle_count():
    src = source([Group([E.TaitLike("fluid")]), Group([E.TaitLike("solid")], real=False)])
    assert "cdef long n = self.nr_fluid" in src
    assert "cdef long n = self.n_solid" in src


def test_translated_functions_are_in_the_module():
    src = source([Group([E.SumWA("fluid", ["solid"])])])
    assert src.startswith(HEADER)
    assert "cdef inline void f0_initialize(P0_SumWA* self_, long d_idx, double* d_sa)" in src
    assert "cdef inline void f0_loop_solid(P0_SumWA* self_, long d_idx, long s_idx, " \
           "double* d_sa, double* s_m, double WIJ)" in src
    assert "f0_loop_solid(&p0, d_idx, s_idx, a_fluid_sa, a_solid_m, WIJ)" in loops_text(src)


def test_same_plan_gives_the_same_source():
    groups = [Group([E.Everything("fluid", ["fluid", "solid"])])]
    assert source(groups) == source(groups)


def test_2d_equations_and_kernel_compute_no_z_component():
    """The z components of the pair vectors are zero in 2D: the terms they feed
    are not computed at all (the kernel gradient only stores grad[2] = 0)."""
    src = source([Group([E.FullDot("fluid", ["solid"])])], dim=2)
    funcs = src.split("# ---- neighbour loops")[0]
    assert "DWIJ[2]" not in funcs and "VIJ[2]" not in funcs
    assert "xij[2]" not in funcs and "d_sb[d_idx]" not in funcs  # += 0: dropped
    assert re.search(r"grad\[2\] = 0\.0", funcs)
    src3 = source([Group([E.FullDot("fluid", ["solid"])])], dim=3)
    funcs3 = src3.split("# ---- neighbour loops")[0]
    assert "DWIJ[2]" in funcs3 and "xij[2]" in funcs3


class CountAll(E.Equation):
    """loop_all: the neighbour count, written even when there is none."""

    def loop_all(self, d_idx, d_sa, N_NBRS):
        d_sa[d_idx] = 1.0 * N_NBRS


class AddsToItsSources(E.Equation):
    """A loop that writes its sources: their sums' order is the destinations'."""

    def loop(self, d_idx, s_idx, s_sb, WIJ):
        s_sb[s_idx] += WIJ


class ReadsItsOwnSum(E.Equation):
    """A loop that reads, of its own array, the sum the pass writes: each
    particle sees its neighbours' part-way sums, in the destinations' order."""

    def initialize(self, d_idx, d_sa):
        d_sa[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_sa, s_sa, WIJ):
        d_sa[d_idx] += WIJ * (1.0 + s_sa[s_idx])


def test_a_binned_destination_is_walked_cell_by_cell():
    # solid <- fluid and fluid <- solid: both arrays are binned (each is the
    # other's source), so each pass takes its particles cell by cell with the
    # cell they are binned in, passing over a cell whose stencil holds no
    # source particle; _nb_ computes no cell of its own.
    both = [Group([E.SumWA("fluid", ["solid"]), E.SumWB("solid", ["fluid"])])]
    src = source(both, dim=2)
    for index, dest, other in ((1, "fluid", "solid"), (3, "solid", "fluid")):
        method = normalise(block(src, src.index(f"def pass_{index}(self")))
        assert f"if cs_{dest}[c] == cs_{dest}[c + 1]:" in method
        assert f"cand = cand + cs_{other}[row + x1] - cs_{other}[row + x0]" in method
        assert method.index("if cand == 0:") < method.index(f"d_idx = cp_{dest}[ka]") < \
            method.rindex(f"_nb_{index}(d_idx, cx, cy, cz, t, dt")
        # index order, the cell from the position, if particles were added
        fallback = method[:method.index("else:")]
        assert f"if cs_{dest}[g_n0 * g_n1 * g_n2] != n_{dest}:" in fallback
        assert f"cx = <long>floor((a_{dest}_x[d_idx] - g_o0) * g_icell)" in fallback
        assert f"_nb_{index}(d_idx, cx, cy, cz, t, dt" in fallback
        assert f"cdef void _nb_{index}(long d_idx, long cx, long cy, long cz," in src
        assert "floor(" not in neighbour_method(src, index)
    # In index order, with the cell computed from the position: under OpenMP,
    # for a destination that is not binned, one whose h a group changes, and
    # a loop_all (it runs for a particle without neighbours too), a loop that
    # adds to its sources, one that reads its own array's sum the pass writes.
    for groups, openmp in ((both, True),
                           ([Group([E.SumWA("fluid", ["solid"])])], False),
                           ([Group([E.ScaleH("fluid")]), Group([E.SumWA("fluid", ["solid"])]),
                             Group([E.SumWA("solid", ["fluid"])])], False),
                           ([Group([CountAll("fluid", ["solid"]),
                                    E.SumWA("solid", ["fluid"])])], False),
                           # where the order of the destinations shows in the values
                           ([Group([AddsToItsSources("fluid", ["solid"]),
                                    E.SumWA("solid", ["fluid"])])], False)):
        with warnings.catch_warnings():
            # (AddsToItsSources is warned of: a loop adding to its neighbours)
            warnings.simplefilter("ignore", NeighbourWriteWarning)
            src = source(groups, dim=2, openmp=openmp)
        index = int(re.findall(r"cdef void _nb_(\d+)\(", src)[0])  # the fluid's pass
        assert f"cdef void _nb_{index}(long d_idx, double t, double dt," in src
        assert "floor(" in neighbour_method(src, index)
        assert ("_nb_" + str(index) + "(d_idx, cx, cy, cz") not in src
    # A loop that reads its own array's sum the pass writes (s_sa) no longer
    # reaches the writer: the plan refuses it (psph.codegen.group_order)
    with pytest.raises(CodeGenerationError, match="reads s_sa"):
        source([Group([ReadsItsOwnSum("fluid", ["fluid"])])], dim=2)


@pytest.mark.parametrize("openmp", [False, True])
def test_the_module_declares_no_typed_memoryview(openmp):
    """One typed memoryview anywhere in the module makes Cython add its whole
    memoryview machinery: it doubled the dam break's C code (0.9 to 1.8 MB)
    and its first start (3.0 to 4.7 s). Pointers come from ``_addr``, the
    helpers' (``_copies_before``) too."""
    from psph.sph.basic_equations import ContinuityEquation
    src = source([Group([ContinuityEquation("fluid", ["fluid", "solid"])])], dim=2,
                 openmp=openmp)
    assert "_copies_before" in src and "cdef void _sym_" in src
    declared = [line for line in src.splitlines()
                if line.lstrip().startswith("cdef") and re.search(r"\[\s*:", line)]
    assert declared == []


@pytest.mark.parametrize("openmp", [False, True])
def test_a_pass_where_a_refresh_completes_has_its_two_parts_apart(openmp):
    """The pass whose pairwise loops run before a posted refresh completes
    (the plan's overlaps) is also written as ``pass_<i>_pairs`` and
    ``pass_<i>_rest``: the same calls as the whole pass, in its order; only
    for a run that overlaps its refreshes (``split_passes``)."""
    from test_plan import _overlap_plan

    plan, passes = _overlap_plan()
    (split, parts), = plan.overlaps.values()
    assert parts
    assert "_pairs(self, double t, double dt)" not in write_cython(plan, openmp=openmp)
    src = write_cython(plan, openmp=openmp, split_passes=True)

    def body(name):
        start = src.index(f"    def {name}(self, double t, double dt):")
        end = src.find("\n    def ", start + 1)
        lines = src[start:end].splitlines()[2:]  # (after the def and its docstring)
        return [ln.strip() for ln in lines if ln.strip() and not ln.strip().startswith(
            ("cdef long", "with nogil:"))]

    whole, pairs, rest = (body(f"pass_{split}{part}") for part in ("", "_pairs", "_rest"))
    assert pairs and rest
    assert whole == pairs + rest
    assert any("_sym" in ln for ln in pairs) and not any("_nb_" in ln for ln in pairs)
    assert any("_nb_" in ln for ln in rest) and not any("_sym" in ln for ln in rest)
    # only that pass is split
    assert src.count("_pairs(self, double t, double dt)") == 1
