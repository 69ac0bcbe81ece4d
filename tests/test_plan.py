"""Stage 2 of the lowering on its own: groups of equations -> loop plan.

Nothing is compiled here: the plan is plain data.
"""

import warnings

import equations_for_tests as E
import numpy as np
import pytest

from psph.base.kernels import CubicSpline
from psph.base.utils import get_particle_array
from psph.codegen.plan import (
    ModulePlan,
    NeighbourWriteWarning,
    RankDependentWriteWarning,
    build_plan,
    expand_symbols,
)
from psph.codegen.translator import CodeGenerationError
from psph.sph.equation import Equation, Group, declare
from psph.sph.integrator_step import EulerStep


def arrays(dim=2):
    rng = np.random.default_rng(0)
    fluid = get_particle_array(name="fluid", x=rng.random(5), y=rng.random(5), h=0.1,
                               m=1.0, additional_props=["sa", "sb", "only_fluid", "s", "k",
                                                        {"name": "cnt", "type": "int"}])
    solid = get_particle_array(name="solid", x=rng.random(4), y=rng.random(4), h=0.1,
                               m=1.0, additional_props=["sa", "sb"])
    return [fluid, solid]


def plan_of(groups, dim=2, **kw) -> ModulePlan:
    return build_plan(kw.pop("particles", None) or arrays(dim), groups, CubicSpline(dim=dim),
                      dim, **kw)


def call_names(calls):
    return [f"{c.func.name.split('_')[0]}:{c.method}" for c in calls]


# -- passes -----------------------------------------------------------------------------

def test_group_passes_particle_neighbour_post():
    g = Group([E.SummationDensity("fluid", ["fluid", "solid"]), E.TaitLike("fluid"),
               E.PostOnly("fluid")])
    plan = plan_of([g])
    (gp,) = plan.groups
    assert [p.kind for p in gp.passes] == ["particles", "neighbours", "particles"]
    first, nbr, post = gp.passes
    # initialize and the no-neighbour loop share one particle pass
    assert [(type(plan.objects[c.obj_index]).__name__, c.method) for c in first.calls] == \
        [("SummationDensity", "initialize"), ("TaitLike", "loop")]
    assert nbr.calls == []
    assert [sl.source for sl in nbr.sources] == ["fluid", "solid"]
    for sl in nbr.sources:
        assert [c.method for c in sl.calls] == ["loop"]
        assert type(plan.objects[sl.calls[0].obj_index]).__name__ == "SummationDensity"
    assert [c.method for c in post.calls] == ["post_loop"]
    assert all(p.dest == "fluid" and p.real for p in gp.passes)
    assert [p.index for p in plan.passes] == [0, 1, 2]
    assert plan.source_arrays == ["fluid", "solid"]


def test_one_source_loop_per_source_with_all_its_equations():
    g = Group([E.DistanceOnly("fluid", ["solid"]), E.SumWA("fluid", ["fluid", "solid"]),
               E.GradientOnly("fluid", ["solid"])])
    nbr = plan_of([g]).groups[0].passes[1]
    assert nbr.kind == "neighbours"
    by_source = {sl.source: [c.args for c in sl.calls] for sl in nbr.sources}
    assert list(by_source) == ["solid", "fluid"]
    assert len(by_source["solid"]) == 3 and len(by_source["fluid"]) == 1


def test_sources_none_runs_no_neighbour_loop():
    plan = plan_of([Group([E.TaitLike("fluid")])])
    (p,) = plan.passes
    assert p.kind == "particles" and p.sources == []
    assert plan.source_arrays == []
    assert "rho" in plan.props["fluid"] and "p" in plan.props["fluid"]
    assert plan.props["solid"] == {}


def test_passes_per_destination_in_order_and_real_flag():
    g1 = Group([E.SumWA("fluid", ["solid"]), E.SumWA("solid", ["fluid"])], real=False)
    g2 = Group([E.TaitLike("solid")])
    plan = plan_of([g1, g2])
    assert [(p.dest, p.kind, p.real) for p in plan.passes] == [
        ("fluid", "particles", False), ("fluid", "neighbours", False),
        ("solid", "particles", False), ("solid", "neighbours", False),
        ("solid", "particles", True)]
    assert [p.index for p in plan.groups[1].passes] == [4]


def test_loop_without_neighbours_needs_no_sources_but_s_idx_does():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.NeedsSources("fluid", None)])])
    assert "NeedsSources.loop uses source particles" in str(info.value)


def test_pair_symbol_outside_a_neighbour_loop():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.PairSymbolInInitialize("fluid", ["fluid"])])])
    assert "PairSymbolInInitialize.initialize" in str(info.value)
    assert "RIJ is only available in a neighbour loop" in str(info.value)


def test_unknown_argument_names_equation_and_argument():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.UnknownArgument("fluid")])])
    msg = str(info.value)
    assert msg.startswith("UnknownArgument.loop (") and "equations_for_tests.py, line " in msg
    assert "unknown argument 'something' (expected d_<prop>" in msg


# -- pair symbols -------------------------------------------------------------------------

@pytest.mark.parametrize("asked, expected", [
    ({"RIJ"}, {"XIJ", "R2IJ", "RIJ"}),
    ({"R2IJ"}, {"XIJ", "R2IJ"}),
    ({"DWIJ"}, {"DWIJ", "XIJ", "R2IJ", "RIJ", "HIJ"}),
    ({"WIJ"}, {"WIJ", "XIJ", "R2IJ", "RIJ", "HIJ"}),
    ({"WI"}, {"WI", "XIJ", "R2IJ", "RIJ"}),
    ({"DWJ"}, {"DWJ", "XIJ", "R2IJ", "RIJ"}),
    ({"EPS"}, {"EPS", "HIJ"}),
    ({"RHOIJ1"}, {"RHOIJ1", "RHOIJ"}),
    ({"VIJ"}, {"VIJ"}),
    ({"d_idx", "s_m"}, set()),
])
def test_expand_symbols(asked, expected):
    assert expand_symbols(asked) == expected


@pytest.mark.parametrize("eq, expected", [
    (E.DistanceOnly, {"XIJ", "R2IJ", "RIJ"}),
    (E.GradientOnly, {"DWIJ", "XIJ", "R2IJ", "RIJ", "HIJ"}),
    (E.WiOnly, {"WI", "XIJ", "R2IJ", "RIJ"}),
    (E.EpsOnly, {"EPS", "HIJ"}),
    (E.CountsNeighbours, set()),
])
def test_source_loop_symbols_are_what_the_loop_asks_for(eq, expected):
    nbr = plan_of([Group([eq("fluid", ["solid"])])]).passes[-1]
    assert nbr.kind == "neighbours"
    assert nbr.sources[0].symbols == expected


def test_symbols_are_per_source_loop():
    g = Group([E.DistanceOnly("fluid", ["solid"]), E.GradientOnly("fluid", ["fluid"]),
               E.WiOnly("fluid", ["solid"])])
    nbr = plan_of([g]).passes[-1]
    sym = {sl.source: sl.symbols for sl in nbr.sources}
    assert sym["solid"] == {"XIJ", "R2IJ", "RIJ", "WI"}
    assert sym["fluid"] == {"DWIJ", "XIJ", "R2IJ", "RIJ", "HIJ"}


@pytest.mark.parametrize("dim", [2, 3])
def test_only_needed_properties_are_bound(dim):
    plan = plan_of([Group([E.DistanceOnly("fluid", ["solid"])])], dim=dim)
    xyz = {"x", "y", "z"} if dim == 3 else {"x", "y"}
    assert set(plan.props["solid"]) == xyz | {"h"}
    assert set(plan.props["fluid"]) == xyz | {"h", "sa"}


@pytest.mark.parametrize("dim", [2, 3])
def test_vij_and_rhoij_add_the_properties_they_need(dim):
    plan = plan_of([Group([E.VelocityDivergence("fluid", ["solid"])])], dim=dim)
    uvw = {"u", "v", "w"} if dim == 3 else {"u", "v"}
    assert uvw <= set(plan.props["solid"]) and uvw <= set(plan.props["fluid"])
    assert "rho" not in plan.props["solid"]
    plan = plan_of([Group([E.InverseDensity("fluid", ["solid"])])], dim=dim)
    assert "rho" in plan.props["solid"] and "rho" in plan.props["fluid"]
    assert "u" not in plan.props["solid"]
    assert plan.passes[-1].sources[0].symbols == {"RHOIJ", "RHOIJ1"}


def test_vij_property_missing_is_an_error_naming_the_array():
    fluid, solid = arrays()
    solid.remove_property("v")
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.VelocityDivergence("fluid", ["solid"])])],
                particles=[fluid, solid])
    msg = str(info.value)
    assert "'solid'" in msg and "'v'" in msg and "VelocityDivergence" in msg


# -- set-up errors ------------------------------------------------------------------------

def test_missing_destination_property_names_equation_array_property():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.UsesMissingProperty("fluid", ["fluid"])])])
    msg = str(info.value)
    assert "UsesMissingProperty" in msg
    assert "particle array 'fluid' has no property 'nothere'" in msg


def test_missing_source_property_names_the_source_array():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.UsesMissingSourceProperty("fluid", ["fluid", "solid"])])])
    msg = str(info.value)
    assert "UsesMissingSourceProperty" in msg
    assert "particle array 'solid' has no property 'only_fluid'" in msg


class _MisspeltDensity(Equation):
    def loop(self, d_idx, s_idx,
             d_rhoo, s_m):  # the misspelt property is on this line
        d_rhoo[d_idx] += s_m[s_idx]


def test_a_misspelt_property_names_the_file_line_and_the_closest_property():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([_MisspeltDensity("fluid", ["fluid"])])])
    msg = str(info.value)
    line = next(i for i, text in enumerate(open(__file__), 1)
                if "the misspelt property is on this line" in text)
    assert msg.startswith(f"_MisspeltDensity.loop ({__file__}, line {line}): ")
    assert "particle array 'fluid' has no property 'rhoo' (did you mean 'rho'?" in msg


class _NeedsThree(Equation):
    def initialize(self, d_idx, d_aa):
        d_aa[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_bb, s_cc, WIJ):
        d_bb[d_idx] += s_cc[s_idx] * WIJ


def test_the_first_missing_property_error_lists_all_that_are_missing():
    from psph.sph.integrator_step import EulerStep
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([_NeedsThree("fluid", ["solid"])])],
                steppers={"fluid": EulerStep()}, stages=["stage1"])
    msg = str(info.value)
    assert "has no property 'aa'" in msg
    assert ("in all, the equations and integrator steppers need properties that the "
            "arrays lack: 'fluid': aa, bb, arho; 'solid': cc") in msg


class _MisspeltInitialize(Equation):
    def intialize(self, d_idx, d_rho):  # the misspelt method
        d_rho[d_idx] = 0.0

    def loop(self, d_idx, s_idx, d_rho, s_m, WIJ):
        d_rho[d_idx] += s_m[s_idx] * WIJ


class _InitializePair(Equation):
    def initialize_pair(self, d_idx, d_p, s_p):
        d_p[d_idx] = s_p[d_idx]


def test_a_misspelt_method_is_an_error_not_skipped():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([_MisspeltInitialize("fluid", ["fluid"])])])
    msg = str(info.value)
    line = next(i for i, text in enumerate(open(__file__), 1)
                if "the misspelt method" in text)
    assert msg.startswith(f"_MisspeltInitialize.intialize ({__file__}, line {line}): ")
    assert "never calls (did you mean 'initialize'?" in msg


def test_a_misspelt_stepper_stage_is_an_error_not_skipped():
    from psph.sph.integrator_step import EulerStep

    class _MisspeltStep(EulerStep):
        def stage_2(self, d_idx, d_x):  # never called: stages are stage1, stage2, ...
            d_x[d_idx] += 1.0

    with pytest.raises(CodeGenerationError) as info:
        plan_of([], steppers={"fluid": _MisspeltStep()}, stages=["stage1"],
                particles=[get_particle_array(name="fluid", x=[0.0], additional_props=[
                    "arho", "ax", "ay", "az"])])
    msg = str(info.value)
    assert msg.startswith("_MisspeltStep.stage_2 (")
    assert "never calls (did you mean 'stage2'? psph calls only initialize and stage1" in msg


def test_initialize_pair_is_refused_with_the_reason():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([_InitializePair("fluid", ["solid"])])])
    assert "_InitializePair.initialize_pair" in str(info.value)
    assert "initialize_pair (PySPH's) is not in psph" in str(info.value)


@pytest.mark.parametrize("dest, sources, role, name", [
    ("boundary", ["fluid"], "destination", "boundary"),
    ("fluid", ["fluid", "wall"], "source", "wall"),
])
def test_missing_array_names_equation_and_array(dest, sources, role, name):
    with pytest.raises(CodeGenerationError) as info:
        plan_of([Group([E.SumWA(dest, sources)])])
    msg = str(info.value)
    assert msg.startswith("SumWA:")
    assert f"{role} particle array {name!r} does not exist" in msg


def test_add_properties_adds_missing_ones():
    fluid, solid = arrays()
    plan = plan_of([Group([E.UsesMissingProperty("fluid", ["fluid"])])],
                   particles=[fluid, solid], add_properties=True)
    assert "nothere" in fluid.properties
    assert fluid.properties["nothere"].dtype == np.float64
    assert np.all(fluid.nothere == 0.0)
    assert plan.props["fluid"]["nothere"] == "double"


def test_bad_arrays_and_dim():
    fluid, solid = arrays()
    with pytest.raises(ValueError, match="distinct names"):
        build_plan([fluid, fluid], [], CubicSpline(dim=2), 2)
    with pytest.raises(ValueError, match="dim must be 1, 2 or 3"):
        build_plan([fluid], [], CubicSpline(dim=2), 4)


# -- what a group reads and writes --------------------------------------------------------

def _union(passes, what):
    out = {}
    for p in passes:
        if what == "writes":
            out.setdefault(p.dest, set()).update(p.writes)
        else:
            for arr, props in p.source_reads.items():
                out.setdefault(arr, set()).update(props)
    return out


def test_an_equation_reading_what_its_group_writes_on_the_neighbours_is_refused():
    # The density sum and a momentum-like equation that reads the neighbours'
    # rho in one group: each neighbour's rho would be its old value, a partial
    # sum or zero (reset in initialize), by the order of the particles and the
    # rank count. The error names both equations, their lines and the fix.
    with pytest.raises(CodeGenerationError) as err:
        plan_of([Group([E.SummationDensity("fluid", ["fluid"]),
                        E.MomentumLike("fluid", ["fluid"])])])
    msg = str(err.value)
    assert msg.startswith("group 0: MomentumLike.loop (")
    assert "equations_for_tests.py, line " in msg
    assert "reads s_rho, the neighbours' 'rho' of array 'fluid', while " \
           "SummationDensity.loop (" in msg
    assert "Put SummationDensity in a Group before the one of MomentumLike" in msg
    # the same equations in two groups are the right way round
    plan_of([Group([E.SummationDensity("fluid", ["fluid"])]),
             Group([E.MomentumLike("fluid", ["fluid"])])])


def test_an_equation_reading_the_neighbours_value_it_writes_is_refused():
    with pytest.raises(CodeGenerationError, match=r"group 1: SmoothsItsOwnSa.loop \(.*\) "
                       r"reads s_sa, the neighbours' 'sa' of array 'fluid', while it writes "
                       r"'sa' of 'fluid' itself .* copy it to 'sa' in post_loop or in a "
                       r"later Group"):
        plan_of([Group([E.SumWA("fluid", ["fluid"])]),
                 Group([E.SmoothsItsOwnSa("fluid", ["fluid"])])])


def test_reading_what_the_group_writes_is_allowed_where_the_order_cannot_matter():
    # another array's sum (its destination's passes ran before), the value
    # written in initialize (a pass of its own before the neighbour loop), an
    # argument that is named but never read, the particle's own sum
    plan_of([Group([E.SummationDensity("solid", ["solid"]),
                    E.MomentumLike("fluid", ["solid"])])])
    plan_of([Group([E.TaitLike("fluid"), E.MomentumLike("fluid", ["fluid"])])])
    plan_of([Group([E.SumWA("fluid", ["fluid"]),
                    E.NamesSaButNeverReadsIt("fluid", ["fluid"])])])
    plan_of([Group([E.PairSum("fluid", ["fluid"]), E.PairReadsSa("fluid", ["fluid"])])])


def test_pass_writes_and_source_reads():
    g = Group([E.SumWA("fluid", ["fluid", "solid"]), E.TaitLike("fluid"),
               E.PostOnly("fluid"), E.VelocityDivergence("solid", ["fluid"])])
    plan = plan_of([g])
    passes = plan.groups[0].passes
    assert _union(passes, "writes") == {"fluid": {"sa", "p", "sb"}, "solid": {"sa"}}
    assert plan.written == {"fluid": {"sa", "p", "sb"}, "solid": {"sa"}}
    # (VIJ reads the velocities of the fluid sources)
    assert _union(passes, "reads") == {"fluid": {"m", "x", "y", "h", "u", "v"},
                                       "solid": {"m", "x", "y", "h"}}
    assert plan.copy_properties == {"fluid": ["h", "m", "u", "v", "x", "y"],
                                    "solid": ["h", "m", "x", "y"]}


def test_source_reads_do_not_contain_s_idx():
    gp = plan_of([Group([E.SumWA("fluid", ["solid"])])]).groups[0]
    assert _union(gp.passes, "reads") == {"solid": {"m", "x", "y", "h"}}


# -- the halo refresh schedule ----------------------------------------------------------

def refresh_plan():
    from test_acceleration_eval import KERNEL, refresh_fluid, refresh_groups
    return build_plan([refresh_fluid()], refresh_groups(), KERNEL, 3)


def test_written_then_read_from_sources_is_refreshed():
    plan = refresh_plan()
    assert [len(gp.passes) for gp in plan.groups] == [1, 1, 2, 3, 1, 2, 1]
    sched = plan.refreshes
    assert sched[1] == {"fluid": ["p"]}  # WriteP, read as s_p by ReadPQ
    assert 0 not in sched  # real=False: it updated the copies itself
    assert sched[6] == {"fluid": ["r"]}  # iterated: post_loop writes what the loop reads
    for k in (2, 3, 4, 5, 8, 10):
        assert k not in sched, k


def test_changed_smoothing_length_is_refreshed():
    assert refresh_plan().refreshes.get(7) == {"fluid": ["h"]}


def test_written_then_read_on_copies_by_a_real_false_group_is_refreshed():
    assert refresh_plan().refreshes.get(9) == {"fluid": ["sw"]}


def test_copies_carry_what_sources_and_real_false_passes_read():
    copy = refresh_plan().copy_properties["fluid"]
    # s_p, s_q from the neighbour loops; sw read on the copies by FromSW
    assert {"x", "y", "z", "h", "p", "sw"} <= set(copy)
    # written on local particles only, never read from neighbours or copies
    assert "acc" not in copy and "s" not in copy


def test_reducers_are_listed():
    g = Group([E.SumWA("fluid", ["fluid"]), E.CountIterations("fluid")])
    plan = plan_of([g])
    (idx,) = plan.groups[0].reducers
    assert isinstance(plan.objects[idx], E.CountIterations)


def test_types_of_arguments_and_constants():
    fluid, solid = arrays()
    fluid.add_constant("vmax_c", 0.0)
    plan = plan_of([Group([E.CountsNeighbours("fluid", ["solid"]),
                           E.UsesConstant("fluid")])], particles=[fluid, solid])
    assert plan.props["fluid"]["cnt"] == "int"
    assert plan.constants["fluid"] == {"vmax_c": "double"}
    init = plan.passes[0].calls[0].func
    assert dict(init.args)["d_cnt"] == "int*"
    assert dict(plan.passes[0].calls[1].func.args)["d_vmax_c"] == "double*"


def test_parameter_structs():
    plan = plan_of([Group([E.Params("fluid")])])
    (s,) = plan.structs
    assert s.name == "P0_Params"
    assert s.fields == {"alpha": ("double", 0), "count": ("long", 0), "flag": ("bint", 0),
                        "coeffs": ("double", 3)}


# -- steppers and describe() --------------------------------------------------------------

def test_stepper_stages():
    fluid, solid = arrays()
    fluid.add_property("arho")
    plan = plan_of([Group([E.SumWA("fluid", ["fluid"])])], particles=[fluid, solid],
                   steppers={"fluid": EulerStep()}, stages=["initialize", "stage1"])
    assert plan.stages["initialize"] == []  # EulerStep has no initialize
    (p,) = plan.stages["stage1"]
    assert p.dest == "fluid" and p.kind == "particles" and p.real
    assert [c.method for c in p.calls] == ["stage1"]
    assert p in plan.passes and p not in plan.groups[0].passes
    assert {"u", "au", "x", "z", "arho"} <= set(plan.props["fluid"])
    assert plan.stages["stage1"][0].calls[0].func.written >= {"d_u", "d_x", "d_rho"}


def test_stepper_for_a_missing_array():
    with pytest.raises(CodeGenerationError, match="no particle array 'wall'"):
        plan_of([], steppers={"wall": EulerStep()}, stages=["stage1"])


def test_stepper_property_missing_names_the_array():
    with pytest.raises(CodeGenerationError) as info:
        plan_of([], steppers={"fluid": EulerStep()}, stages=["stage1"])
    msg = str(info.value)
    assert "EulerStep.stage1" in msg and "'fluid'" in msg and "'arho'" in msg


def test_describe():
    g = Group([E.SummationDensity("fluid", ["fluid", "solid"]), E.TaitLike("fluid")],
              real=False)
    fluid, solid = arrays()
    fluid.add_property("arho")
    text = plan_of([g], particles=[fluid, solid], steppers={"fluid": EulerStep()},
                   stages=["stage1"]).describe()
    lines = text.splitlines()
    assert lines[0] == "dim=2, kernel=CubicSpline(dim=2)"
    assert lines[1] == "group 0 (real=False):"
    assert lines[2] == ("  pass_0: particles of 'fluid' "
                        "[SummationDensity.initialize, TaitLike.loop]")
    assert lines[3] == ("  pass_1: neighbours of 'fluid' <- 'fluid' [SummationDensity.loop] "
                        "symbols ['HIJ', 'R2IJ', 'RIJ', 'WIJ', 'XIJ'] <- 'solid' "
                        "[SummationDensity.loop] symbols ['HIJ', 'R2IJ', 'RIJ', 'WIJ', 'XIJ']")
    assert lines[4:] == ["stage stage1:", "  pass_2: particles of 'fluid' [EulerStep.stage1]"]


def test_a_real_false_neighbour_sum_is_refreshed_before_sources_read_it():
    """The copies' own neighbour sums are incomplete (the halo is one radius
    wide): what a real=False neighbour pass writes is refreshed from the
    originals before a later pass reads it from sources or on the copies."""
    from test_acceleration_eval import KERNEL, SumSourceSA

    from psph.base.utils import get_particle_array

    pa = get_particle_array(name="fluid", x=[0.0, 0.1], h=0.1, additional_props=["sa", "t",
                                                                                  "sw"])
    groups = [Group([E.SumWA("fluid", ["fluid"])], real=False),
              Group([SumSourceSA("fluid", ["fluid"])]),
              Group([E.SumW("fluid", ["fluid"])], real=False),
              Group([E.FromSW("fluid")], real=False)]
    plan = build_plan([pa], groups, KERNEL, 3)
    nbr = [p.index for gp in plan.groups for p in gp.passes if p.kind == "neighbours"]
    assert plan.refreshes[nbr[0]] == {"fluid": ["sa"]}
    # (t, which SumSourceSA writes and FromSW names on the copies, travels
    # with sw: nothing between reads it)
    assert plan.refreshes[nbr[2]] == {"fluid": ["sw", "t"]}
    assert nbr[1] not in plan.refreshes


def _coalesce_plan(*between):
    """WriteP, then ``between``, then WriteQ, then a pass reading s_p and s_q."""
    from test_acceleration_eval import KERNEL, refresh_fluid
    fluid = refresh_fluid()
    fluid.add_property("k")
    groups = [Group([E.WriteP("fluid")]), *between, Group([E.WriteQ("fluid")]),
              Group([E.ReadPQ("fluid", ["fluid"])])]
    plan = build_plan([fluid], groups, KERNEL, 3)
    index = {type(plan.objects[p.calls[0].obj_index]).__name__: p.index
             for gp in plan.groups for p in gp.passes if p.calls}
    return plan.refreshes, index


def test_a_refresh_nothing_reads_before_the_next_one_travels_with_it():
    """p (written first) is read only where q is: one refresh, after WriteQ,
    carries both (Adami's walls: the ghost velocities with the pressure)."""
    sched, at = _coalesce_plan()
    assert sched == {at["WriteQ"]: {"fluid": ["p", "q"]}}
    # a plain group in between that neither reads nor writes p: still one
    # (with the h it changed, which ReadPQ reads too)
    sched, at = _coalesce_plan(Group([E.ScaleH("fluid")]))
    assert sched == {at["WriteQ"]: {"fluid": ["h", "p", "q"]}}


class _ScaleHAfterPython(E.ScaleH):
    """ScaleH with a ``py_initialize``: Python before its pass that may read
    or write any property, p on the copies too (the refresh of p must have
    arrived: it cannot travel past it with q's)."""

    def py_initialize(self, dst, t, dt):
        dst.h[:] = dst.h * (1.0 + 0.0 * dst.p.max())


@pytest.mark.parametrize("between, why", [
    (Group([E.ReadPQ("fluid", ["fluid"])]), "a pass in between reads s_p"),
    (Group([E.ScaleH("fluid")], condition=lambda t, dt: True), "a group that may not run"),
    (Group([E.ScaleH("fluid")], iterate=True, max_iterations=2), "an iterated group"),
    (Group([E.CountIterations("fluid")]), "a group with reduce()"),
    (Group([E.ScaleH("fluid")], update_nnps=True), "a neighbour rebuild"),
    (Group([_ScaleHAfterPython("fluid")]), "Python the plan does not see (py_initialize)"),
])
def test_a_refresh_stays_after_its_writer_when_the_way_to_the_next_is_not_plain(
        between, why):
    sched, at = _coalesce_plan(between)
    first = [k for k, v in sched.items() if "p" in v.get("fluid", [])]
    assert first and min(first) < at["WriteQ"], why


def test_kernel_helpers_come_in_an_order_that_does_not_depend_on_hashing(monkeypatch):
    # The kernel's methods call several of its own helpers (WendlandQuintic's
    # gradient: self._dw and self._norm). The calls are found as a set, whose
    # order changes from process to process with the string hash seed; the
    # source, and so the compiled module's cache name, must not.
    import psph.codegen.plan as plan_module
    from psph.base.kernels import WendlandQuintic

    def order(calls_order):
        real = plan_module._self_calls
        monkeypatch.setattr(plan_module, "_self_calls",
                            lambda func: calls_order(real(func)))
        plan = build_plan(arrays(), [Group(equations=[E.SummationDensity(
            dest="fluid", sources=["fluid"])])], WendlandQuintic(dim=2), 2)
        return [f.name for f in plan.kernel_functions]

    forward = order(lambda calls: sorted(calls))
    backward = order(lambda calls: sorted(calls, reverse=True))
    assert len(forward) >= 4 and forward == backward


def test_a_group_of_one_equation_not_in_a_list_is_named():
    """``Group(equations=SomeEquation(...))`` failed with "'SomeEquation'
    object is not iterable"."""
    eq = E.DistanceOnly("fluid", ["fluid"])
    with pytest.raises(TypeError, match=r"Group: equations must be a list, got one "
                                        r"DistanceOnly; write "
                                        r"Group\(equations=\[DistanceOnly\(\.\.\.\)\]\)"):
        Group(equations=eq)
    assert Group(equations=[eq]).equations == [eq]


def _stale(groups, stages=False):
    from test_acceleration_eval import KERNEL, refresh_fluid
    fluid = refresh_fluid()
    for name in ("k", "u0", "v0", "w0", "x0", "y0", "z0", "au", "av", "aw", "ax", "ay", "az",
                 "arho", "rho0"):
        if name not in fluid.properties:
            fluid.add_property(name)
    steppers = {"fluid": EulerStep()} if stages else None
    plan = build_plan([fluid], groups, KERNEL, 3, steppers=steppers,
                      stages=("stage1",) if stages else ())
    return plan.stale_at_update


def test_what_a_real_false_particle_pass_writes_is_never_stale_on_the_copies():
    """An equation of state in a real=False group computes its copies' p from
    their rho, as their originals': the domain update need not carry p. In
    a real group, or as a neighbour sum (cut off at the halo), it must; and
    what no pass writes (h, m) never."""
    eos = _stale([Group([E.WriteP("fluid")], real=False),
                  Group([E.ReadPQ("fluid", ["fluid"])])])
    assert eos is not None and "p" not in eos["fluid"]
    assert "s" in eos["fluid"]  # (ReadPQ's sum, a real group)
    assert not {"h", "m", "rho", "x"} & eos["fluid"]
    real = _stale([Group([E.WriteP("fluid")]), Group([E.ReadPQ("fluid", ["fluid"])])])
    assert "p" in real["fluid"]
    summed = _stale([Group([E.SumW("fluid", ["fluid"])], real=False),
                     Group([E.FromSW("fluid")], real=False)])
    assert "sw" in summed["fluid"] and "t" not in summed["fluid"]


def test_a_real_false_pass_that_reads_a_coordinate_leaves_its_writes_stale():
    """A periodic copy's coordinates are shifted: what a real=False pass
    computes from them differs on the copy, so it travels."""
    stale = _stale([Group([E.ScaleByMatrix("fluid", None, mat=[0.0] * 9)], real=False)])
    assert "q" in stale["fluid"]


def test_what_the_stages_write_is_stale_on_the_copies():
    stale = _stale([Group([E.WriteP("fluid")], real=False)], stages=True)
    assert {"x", "y", "z", "u", "v", "w"} <= stale["fluid"]
    assert "p" not in stale["fluid"]


@pytest.mark.parametrize("group, why", [
    (Group([E.WriteP("fluid")], real=False, pre=lambda: None), "a pre callback"),
    (Group([E.WriteP("fluid")], real=False, post=lambda: None), "a post callback"),
    (Group([E.WriteP("fluid")], real=False, condition=lambda t, dt: True), "a condition"),
    (Group([E.CountIterations("fluid")]), "reduce()"),
])
def test_python_among_the_groups_may_write_anything(group, why):
    assert _stale([group]) is None, why


# -- writes at an index that does not depend on the particle ------------------------------

class WritesFirstX(Equation):
    def initialize(self, d_x):
        d_x[0] = 1.0  # every particle writes the first one


class WritesByLoopCounter(Equation):
    def loop(self, d_idx, s_idx, d_sa, s_m):
        k = declare("int")
        for k in range(2):
            d_sa[k] += s_m[s_idx]


class WritesAtParticleIndices(Equation):
    """Writes that follow the particle: no warning."""

    def initialize(self, d_idx, d_sa, d_sb, d_tmax):
        j = declare("int")
        j = 2 * d_idx
        k = j + 1
        d_sa[d_idx] = 0.0
        d_sb[k - 1 - d_idx] = 1.0
        d_tmax[0] = max(d_tmax[0], d_sa[d_idx])  # a constant: one value per array
        if d_idx == 0:
            d_sa[d_idx] = 2.0

    def loop_all(self, d_idx, d_sb, s_sa, NBRS, N_NBRS):
        i = declare("int")
        for i in range(N_NBRS):
            s_idx = NBRS[i]
            d_sb[d_idx] += s_sa[s_idx]


def test_a_write_at_a_constant_index_warns_naming_the_equation_method_and_line():
    with pytest.warns(RankDependentWriteWarning) as got:
        plan_of([Group([WritesFirstX("fluid", None)])])
    (w,) = got
    line = WritesFirstX.initialize.__code__.co_firstlineno + 1
    text = str(w.message)
    assert text.startswith(f"WritesFirstX.initialize ({__file__}, line {line}): writes "
                           "d_x[0], an element of the per-particle property 'x' of array "
                           "'fluid'"), text
    assert "depends on the particles' order and on the number of ranks" in text
    assert (w.filename, w.lineno) == (__file__, line)


def test_a_loop_counter_index_warns_once_however_many_sources():
    with pytest.warns(RankDependentWriteWarning) as got:
        plan_of([Group([WritesByLoopCounter("fluid", ["fluid", "solid"])])])
    assert len(got) == 1
    assert "WritesByLoopCounter.loop" in str(got[0].message)
    assert "writes d_sa[k]" in str(got[0].message)


def test_writes_that_follow_the_particle_or_a_constant_do_not_warn():
    particles = arrays()
    particles[0].add_constant("tmax", [0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDependentWriteWarning)
        plan_of([Group([WritesAtParticleIndices("fluid", ["solid"])])], particles=particles)


class WritesFirstP(Equation):
    def initialize(self, d_p):
        d_p[0] = 1.0  # every particle writes the first one


def test_a_real_false_write_at_a_constant_index_stays_stale_on_the_copies():
    """``d_p[0]`` written by a real=False pass: the copies' loop writes the
    array's first particle too, so p on the copies is no copy of its
    originals' and the domain update carries it."""
    with pytest.warns(RankDependentWriteWarning):
        stale = _stale([Group([WritesFirstP("fluid", None)], real=False)])
    assert "p" in stale["fluid"]


class PFromQ(Equation):
    def loop(self, d_idx, d_p, d_q):
        d_p[d_idx] = 2.0 * d_q[d_idx]


@pytest.mark.parametrize("reader_first", [True, False])
def test_what_a_real_false_pass_computes_from_a_coordinates_value_is_stale_too(reader_first):
    """q from x and y (real=False), then p from q (real=False): p differs on a
    periodic copy as q does, so the update carries it too; a neighbour pass
    reading s_p before p is computed again would read the copies' own p
    otherwise. Whatever the order of the groups."""
    chain = [Group([E.ScaleByMatrix("fluid", None, mat=[0.0] * 9)], real=False),
             Group([PFromQ("fluid", None)], real=False)]
    reader = [Group([E.ReadPQ("fluid", ["fluid"])])]
    stale = _stale(reader + chain if reader_first else chain[::-1] + reader)
    assert {"q", "p", "s"} <= stale["fluid"]
    # p from rho alone (no coordinate behind it) is still not carried
    assert "p" not in _stale([Group([E.WriteP("fluid")], real=False)] + reader)["fluid"]


# -- writes through helpers, and to neighbours -------------------------------------------

def put(a=[0.0], i=0, v=0.0):  # noqa: B006
    """Write ``a[i]`` (the index is the caller's)."""
    a[i] = v


def put_first(a=[0.0], v=0.0):  # noqa: B006
    """Write ``a[0]`` through :func:`put` (a fixed index in a helper's helper)."""
    put(a, 0, v)


class WritesThroughHelpers(Equation):
    """Two fixed-index writes through helpers (lines 1 and 2 of the body)
    and one that follows the particle (no warning)."""

    def _get_helpers_(self):
        return [put, put_first]

    def initialize(self, d_idx, d_sa, d_sb, d_s):
        put(d_sa, 0, 1.0)
        put_first(d_sb, 2.0)
        put(d_s, d_idx, 3.0)


def test_a_fixed_index_write_through_a_helper_warns_naming_the_call_and_line():
    """``put(d_sa, 0, v)`` with a helper that writes ``a[i]`` writes d_sa[0]
    for every particle, as ``d_sa[0] = v`` does (which psph warns of): so
    does a helper whose own helper writes ``a[0]``. ``put(d_s, d_idx, v)``
    follows the particle. (Before, only the direct write was warned of.)"""
    with pytest.warns(RankDependentWriteWarning) as got:
        plan_of([Group([WritesThroughHelpers("fluid", None)])])
    first = WritesThroughHelpers.initialize.__code__.co_firstlineno
    texts = sorted((w.lineno, str(w.message)) for w in got)
    assert [line for line, _ in texts] == [first + 1, first + 2], texts
    assert texts[0][1].startswith(f"WritesThroughHelpers.initialize ({__file__}, line "
                                  f"{first + 1}): writes d_sa through the helper call "
                                  "put(d_sa, 0, 1.0), an element of the per-particle "
                                  "property 'sa' of array 'fluid'"), texts[0][1]
    assert "writes d_sb through the helper call put_first(d_sb, 2.0)" in texts[1][1]


class ScattersToNeighbours(Equation):
    """A loop that adds to its neighbours, directly and through a helper."""

    def _get_helpers_(self):
        return [put]

    def loop(self, d_idx, s_idx, s_sb, s_sa, WIJ):
        s_sb[s_idx] += WIJ
        put(s_sa, s_idx, WIJ)


def test_a_loop_that_writes_its_neighbours_warns_naming_the_equation_and_line():
    """``s_sb[s_idx] += ...`` in ``loop`` scatters into the neighbours: right
    in one serial thread, wrong on several ranks (and the plan counted it as
    no write). It is warned of at code generation, naming the equation, the
    file and the line, for the direct write and the one through a helper;
    the plan keeps the messages for the solver (an error on ranks). A
    loop_pair's writes to its neighbour are its job: no warning."""
    with pytest.warns(NeighbourWriteWarning) as got:
        plan = plan_of([Group([ScattersToNeighbours("fluid", ["solid"])])])
    first = ScattersToNeighbours.loop.__code__.co_firstlineno
    assert sorted(w.lineno for w in got) == [first + 1, first + 2]
    assert len(plan.neighbour_writes) == 2
    text = plan.neighbour_writes[0]
    assert text.startswith(f"ScattersToNeighbours.loop ({__file__}, line {first + 1}): "
                           "writes s_sb[s_idx], a property of the neighbour (source "
                           "array 'solid')"), text
    assert "on several MPI ranks" in text
    assert "s_sa through the helper call put(s_sa, s_idx, WIJ)" in plan.neighbour_writes[1]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDependentWriteWarning)
        pairs = plan_of([Group([E.PairSum("fluid", ["fluid"])])])
    assert pairs.neighbour_writes == []


# -- refreshes overlapped with the passes that do not need them ------------------------

def _overlap_plan(*between, fluid_loop=None, write=None):
    """The walls' pattern of Adami et al.: a pass writes the solid's ``p``
    (``write``, WriteP by default), ``between`` runs, then one group over the
    fluid with a pairwise loop over itself (PairSum; ``fluid_loop`` instead)
    and a loop over the solid reading ``s_p``."""
    fluid, solid = arrays()
    solid.add_property("p")
    solid.add_property("q")
    solid.add_property("rho")
    fluid.add_property("p")
    fluid.add_property("q")
    rates = [fluid_loop or E.PairSum("fluid", ["fluid"]), E.ReadPQ("fluid", ["solid"])]
    groups = [Group([write or E.WriteP("solid")]), *between, Group(rates)]
    plan = plan_of(groups, particles=[fluid, solid])
    passes = [p for gp in plan.groups for p in gp.passes]
    return plan, passes


def test_the_walls_refresh_completes_between_the_fluids_pairs_and_its_wall_loop():
    plan, passes = _overlap_plan()
    write, rates = passes[0], passes[-1]
    assert plan.refreshes == {write.index: {"solid": ["p"]}}
    assert rates.kind == "neighbours" and [sl.symmetric for sl in rates.sources] == \
        [True, False]
    assert plan.overlaps == {write.index: (rates.index, True)}


def test_a_refresh_completes_before_the_first_pass_that_reads_what_it_carries():
    # no pairwise loop (ReadPQ over the fluid has no loop_pair): the refresh
    # is complete before the neighbour pass, after the group's initialize
    plan, passes = _overlap_plan(fluid_loop=E.ReadPQ("fluid", ["fluid", "solid"]))
    rates = passes[-1]
    assert passes[-2].kind == "particles" and rates.kind == "neighbours"
    assert plan.overlaps == {passes[0].index: (rates.index, False)}
    # a plain group in between that neither reads nor writes it: the refresh
    # joins that group's (of the h it changes) and completes in the same place
    plan, passes = _overlap_plan(Group([E.ScaleH("fluid")]),
                                 fluid_loop=E.ReadPQ("fluid", ["fluid", "solid"]))
    assert plan.refreshes == {passes[1].index: {"fluid": ["h"], "solid": ["p"]}}
    assert plan.overlaps == {passes[1].index: (passes[-1].index, False)}


@pytest.mark.parametrize("between, why", [
    (Group([E.ScaleH("fluid")], condition=lambda t, dt: True), "a group that may not run"),
    (Group([E.ScaleH("fluid")], iterate=True, max_iterations=2), "an iterated group"),
    (Group([E.CountIterations("fluid")]), "a group with reduce()"),
    (Group([E.ScaleH("fluid")], update_nnps=True), "a neighbour rebuild"),
])
def test_a_refresh_is_complete_before_a_group_that_is_not_plain(between, why):
    # (a plain pass first, so that there is something to overlap)
    plan, passes = _overlap_plan(Group([_WritesK("fluid")]), between)
    assert plan.refreshes[passes[0].index] == {"solid": ["p"]}
    assert plan.overlaps.get(passes[0].index) == (passes[2].index, False), why
    # right after the refresh: nothing to overlap
    plan, passes = _overlap_plan(between)
    assert passes[0].index not in plan.overlaps, why


class _WritesK(Equation):
    """Writes ``k``, which nothing reads."""

    def loop(self, d_idx, d_k, d_m):
        d_k[d_idx] = d_m[d_idx]


def test_a_refresh_is_not_overlapped_with_a_pass_that_writes_what_it_carries():
    # the solid's p written again right after: nothing to overlap
    plan, passes = _overlap_plan(Group([E.WriteP("solid")]))
    assert passes[1].index in plan.refreshes
    assert passes[0].index not in plan.refreshes and passes[0].index not in plan.overlaps
    assert plan.overlaps == {passes[1].index: (passes[-1].index, True)}


class _PairReadsP(Equation):
    """Sums the neighbours' ``p`` into ``sa``, pairwise."""

    def loop(self, d_idx, s_idx, d_sa, s_p, WIJ):
        d_sa[d_idx] += s_p[s_idx] * WIJ

    def loop_pair(self, d_idx, s_idx, d_sa, s_sa, d_p, s_p, WIJ):
        d_sa[d_idx] += s_p[s_idx] * WIJ
        s_sa[s_idx] += d_p[d_idx] * WIJ


def test_a_refresh_of_the_pairwise_array_completes_before_its_pairs():
    # the fluid's p, read by the pairwise loop over the fluid: the refresh
    # is complete before the whole pass (its pairs read the copies' p), after
    # the group's initialize
    fluid, solid = arrays()
    for pa in (fluid, solid):
        for name in ("p", "q", "rho"):
            pa.add_property(name)
    groups = [Group([E.WriteP("fluid")]),
              Group([_PairReadsP("fluid", ["fluid"]), E.ReadPQ("fluid", ["solid"])])]
    plan = plan_of(groups, particles=[fluid, solid])
    passes = [p for gp in plan.groups for p in gp.passes]
    rates = passes[-1]
    assert plan.refreshes == {passes[0].index: {"fluid": ["p"]}}
    assert rates.sources[0].symmetric
    assert plan.overlaps == {passes[0].index: (rates.index, False)}
