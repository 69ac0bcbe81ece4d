"""Run compiled groups of equations over particle arrays.

:class:`AccelerationEval` lowers the groups (and the integrator's stepper
stages) through :mod:`psph.codegen` once, then on each :meth:`compute` binds the
arrays (again only when one was resized), rebuilds the neighbour search and
runs the passes of each group in order, calling ``reduce`` and keeping the
copies of other ranks' and periodic particles up to date.

Correct by construction
-----------------------
When a pass writes a property on local particles that a later pass reads
from source particles (in this group, a later group, or the next iteration of
an iterated group), the halo object (a periodic :class:`DomainManager` or the
MPI layer's manager) is asked to refresh that property on its copies before
the later pass runs. Passes of ``Group(real=False)`` update the copies
themselves, so they need no refresh. The schedule is worked out once, in the
plan (:attr:`psph.codegen.plan.ModulePlan.refreshes`); this module only
follows it.

Planning and building are separate steps: ``AccelerationEval(...,
build=False)`` plans and writes the source without compiling it (what
``--print-source`` needs); :meth:`AccelerationEval.build` compiles.
"""

from __future__ import annotations

import logging
import types
from time import perf_counter
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..base.particle_array import ParticleArray
from ..base.protocols import HaloRefresher, Kernel, NeighbourSearch
from ..codegen.compiler import BuildInfo, compile_source
from ..codegen.cython_writer import write_cython
from ..codegen.plan import GroupPlan, ModulePlan, build_plan, is_plain
from . import cost_model
from .equation import Equation, Group, flatten_groups

logger = logging.getLogger("psph")

#: the errors of ranks that decided differently (:meth:`AccelerationEval._on_every_rank`)
_NOT_CONVERGED_EVERYWHERE = (
    "an iterated group ({names}) has converged on some MPI ranks and not on others "
    "(iteration {iteration}): converged() must give the same answer on every rank; combine "
    "the quantity it tests over the ranks in reduce() "
    "(psph.base.reduce_array.parallel_reduce_array)")
_CONDITION_NOT_EVERYWHERE = (
    "a group ({names}) would run on some MPI ranks and not on others: its condition(t, dt) "
    "is true on some ranks only; it must give the same answer on every rank (test t, dt or "
    "quantities combined over the ranks)")


def _named_call(run: Callable[[float, float], Any], name: str) -> Callable[[float, float], Any]:
    """``run`` called through a Python frame named ``name``: a crash inside
    the compiled pass (a segmentation fault, say) makes :mod:`faulthandler`
    print that frame, so the fatal message names the pass, its group and
    its equations. One frame more per pass, nothing else (docs/performance.md
    has its cost on the dam break's step)."""
    def call(t: float, dt: float) -> Any:
        return run(t, dt)
    # faulthandler prints a frame's co_name (co_qualname is Python 3.11's;
    # psph runs on 3.9)
    code = call.__code__.replace(co_name=name)
    return types.FunctionType(code, call.__globals__, name, None, call.__closure__)


class AccelerationEval:
    """Compile and run groups of equations (and stepper stages).

    Parameters
    ----------
    particles
        The particle arrays.
    equations
        Groups of equations (or a flat list of equations: one group).
    kernel
        A kernel instance, e.g. ``CubicSpline(dim=2)``.
    dim
        Space dimension (defaults to the kernel's).
    steppers
        Array name -> integrator stepper whose ``stages`` are compiled into the
        same module (used by :class:`psph.sph.integrator.Integrator`).
    stages
        Stepper method names to compile.
    openmp
        Run destination loops on OpenMP threads.
    add_properties
        Add properties that the equations name but the arrays lack (zeros)
        instead of raising.
    compile_hook
        Optional callable ``compile_hook(compile)`` wrapping the compilation, so
        that an MPI run can compile on one rank first (``compile`` is a
        no-argument function returning the module).
    build
        Compile now (the default); False only plans and writes the source
        (:attr:`plan`, :attr:`source`): call :meth:`build` before running.
    symmetric
        Evaluate each pair of local particles of one array once, for both
        particles, where the equations have ``loop_pair`` (the default);
        False runs ``loop`` from each particle's side, as with OpenMP
        (see :func:`psph.codegen.plan.build_plan`). The two agree to
        round-off: the sums come in a different order.
    """

    #: post the refreshes the plan can overlap (:attr:`ModulePlan.overlaps`)
    #: and complete them where it says, with a halo that can
    #: (``post_refresh_all``; the application's ``--overlap-halo``); False,
    #: the default, completes every refresh where it is posted. The results
    #: are the same bit for bit; on 2 ranks of a 2-core machine the overlap
    #: measured no faster (docs/performance.md, "Two ranks: the walls'
    #: refresh overlapped"). Given to the constructor, it also compiles the
    #: passes that a refresh completes inside in their two parts
    #: (``pass_<i>_pairs``, ``pass_<i>_rest``); turned on later, without
    #: them, such a refresh completes before the pass instead.
    overlap_refreshes: bool = False

    def __init__(self, particles: Sequence[ParticleArray],
                 equations: Sequence[Equation | Group], kernel: Kernel,
                 dim: int | None = None,
                 steppers: Mapping[str, Any] | None = None, stages: Sequence[str] = (),
                 openmp: bool = False, add_properties: bool = False,
                 compile_hook: Any = None, build: bool = True,
                 symmetric: bool = True, overlap_refreshes: bool = False) -> None:
        self.particles = list(particles)
        self.arrays = {pa.name: pa for pa in self.particles}
        self.groups = flatten_groups(list(equations)) if equations else []
        self.kernel = kernel
        self.dim = dim if dim is not None else kernel.dim
        self.openmp = openmp
        # Equations that depend on the kernel (e.g. the tensile correction's
        # W(deltap)) learn it here, as PySPH's schemes tell them.
        for group in self.groups:
            for eq in group.all_equations():
                set_kernel = getattr(eq, "set_kernel", None)
                if callable(set_kernel):
                    set_kernel(kernel)
        self.plan: ModulePlan = build_plan(self.particles, self.groups, kernel, self.dim,
                                           steppers=steppers, stages=stages,
                                           add_properties=add_properties,
                                           symmetric=symmetric)
        self.overlap_refreshes = overlap_refreshes
        #: whether the module has the split passes (``pass_<i>_pairs``,
        #: ``pass_<i>_rest``): only for a run that overlaps its refreshes
        #: (they cost compile time and source, 6 % with Adami walls)
        self.split_passes = overlap_refreshes
        self.source = write_cython(self.plan, openmp=openmp, split_passes=overlap_refreshes)
        self.module: Any = None
        self.runner: Any = None
        self.build_info: BuildInfo | None = None
        self.nnps: NeighbourSearch | None = None
        self.halo: HaloRefresher | None = None
        self._nnps_index: dict[str, int] = {}
        self._bound: dict[str, tuple[int, int, int]] = {}
        #: the arrays' state at the neighbour search's last binning
        self._binned: tuple[tuple[int, int, int], ...] | None = None
        self._params_set = False
        #: seconds spent in compiled passes, per destination array (for load
        #: balancing by measured cost)
        self.pass_seconds: dict[str, float] = {name: 0.0 for name in self.arrays}
        #: None, or a callable returning the phase of the step the caller is
        #: in (the collectives made since the step began): each pass then
        #: notes the phases it ran in (:meth:`take_pass_phases`)
        self.phase_counter: Callable[[], int] | None = None
        self._pass_phases: dict[int, set[int]] = {}
        self._binders: dict[str, Any] = {}
        # The runner's pass methods, per group plan or stage, looked up once
        # (for the runner they were taken from: a stand-in runner, as the
        # profiler's, gets its own).
        self._calls_runner: Any = None
        self._calls: dict[Any, list[tuple[Any, str, Any, bool, Any, int]]] = {}
        self._py_inits: dict[int, list[Any]] = {}
        #: the refresh posted and not yet completed (see :meth:`_post_refresh`)
        self._pending: Any = None
        #: whether each group plan (by id) is plain (:func:`is_plain`)
        self._plain: dict[int, bool] = {}
        if build:
            self.build(compile_hook)

    def build(self, compile_hook: Any = None) -> BuildInfo:
        """Compile the source (or load it from the cache) and make the runner.

        ``compile_hook`` as for the constructor. Returns the build info."""
        openmp = self.openmp

        def _compile() -> tuple[Any, BuildInfo]:
            return compile_source(self.source, openmp=openmp)

        self.module, self.build_info = compile_hook(_compile) if compile_hook else _compile()
        self.runner = self.module.Runner()
        self._binders = {name: getattr(self.runner, f"bind_{name}")
                         for name in self.plan.array_names}
        self._bound = {}
        return self.build_info

    # -- set-up -------------------------------------------------------------------------
    def set_nnps(self, nnps: NeighbourSearch) -> None:
        """Use ``nnps`` (a :class:`psph.base.nnps.LinkedListNNPS` over the same
        arrays) for the neighbour passes."""
        names = [pa.name for pa in nnps.particles]
        missing = [n for n in self.plan.source_arrays if n not in names]
        if missing:
            raise ValueError(f"the neighbour search has no array {missing[0]!r}")
        if abs(nnps.radius_scale - self.kernel.radius_scale) > 1e-12:
            raise ValueError(f"the neighbour search radius_scale {nnps.radius_scale} "
                             f"differs from the kernel's {self.kernel.radius_scale}")
        self.nnps = nnps
        self._nnps_index = {n: i for i, n in enumerate(names)}
        self._binned = None

    def set_halo(self, halo: HaloRefresher) -> None:
        """The object that refreshes remote/ghost copies: it must have
        ``refresh(array_name, props)``, and may have ``refresh_all({array_name:
        props})`` to refresh several arrays at once."""
        self.halo = halo

    def unused_properties(self) -> dict[str, list[str]]:
        """Array -> properties that no compiled equation or stepper touches and
        that are not written to output (candidates to drop from the scene).
        Bookkeeping properties (tag, gid, pid) and ``h`` are never listed."""
        from ..base.particle_array import BOOKKEEPING
        out = {}
        for name, pa in self.arrays.items():
            used = set(self.plan.props.get(name, {})) | set(BOOKKEEPING) | {"h"}
            used |= set(pa.output_property_arrays)
            unused = sorted(set(pa.properties) - used)
            if unused:
                out[name] = unused
        return out

    def _check_built(self) -> None:
        if self.runner is None:
            raise RuntimeError("AccelerationEval: the module is not built (it was made "
                               "with build=False): call build() first")

    def print_source(self) -> str:
        """The generated Cython source (for users who want to read it)."""
        return self.source

    # -- running ------------------------------------------------------------------------
    def bind(self) -> None:
        """Take pointers again for arrays that were resized or replaced."""
        for name, pa in self.arrays.items():
            key = (pa.version, pa.num_real_particles, pa.get_number_of_particles())
            if self._bound.get(name) != key:
                self._binders[name](pa)
                self._bound[name] = key

    def take_pass_seconds(self) -> dict[str, float]:
        """The seconds each array's compiled passes took since the last call
        (array name -> seconds); the counters start again from zero."""
        taken = dict(self.pass_seconds)
        for name in self.pass_seconds:
            self.pass_seconds[name] = 0.0
        return taken

    def take_pass_phases(self) -> dict[int, tuple[int, ...]]:
        """The phases each pass ran in since the last call (pass index ->
        phases, in order; empty without a :attr:`phase_counter`)."""
        taken = {i: tuple(sorted(p)) for i, p in self._pass_phases.items()}
        self._pass_phases = {}
        return taken

    def update_nnps(self) -> None:
        """Rebuild the neighbour search and take pointers to its cells."""
        if self.nnps is None:
            if self.plan.source_arrays:
                raise RuntimeError("AccelerationEval: no neighbour search was set "
                                   "(call set_nnps)")
            return
        # The runner lets go of the old cells first: the search then rewrites
        # them in place instead of allocating (and page-faulting) new ones.
        self.runner.unbind_nnps()
        self.nnps.update()
        self.runner.bind_nnps(self.nnps, self._nnps_index)
        self._binned = self._arrays_state()

    def _arrays_state(self) -> tuple[tuple[int, int, int], ...]:
        return tuple((pa.version, pa.num_real_particles, pa.get_number_of_particles())
                     for pa in self.arrays.values())

    def nnps_is_current(self) -> bool:
        """Whether the neighbour search was binned with the particles as
        they are indexed now: no array was resized, replaced or reordered
        since its last :meth:`update_nnps` (positions may have moved since)."""
        return self.nnps is not None and self._binned == self._arrays_state()

    def compute(self, t: float, dt: float) -> None:
        """Run every group once (iterated groups until they converge)."""
        self._check_built()
        self.runner.set_params(self.plan.objects)
        self._params_set = True
        self.bind()
        if self._pending is not None:
            # left by an evaluation that raised part-way: its copies are
            # refreshed anew, so only the exchange is completed
            pending, self._pending = self._pending, None
            pending.wait(unpack=False)
        self.update_nnps()
        for gp in self.plan.groups:
            self._run_group(gp, t, dt)
        self._finish_refresh()

    def _run_group(self, gp: GroupPlan, t: float, dt: float) -> None:
        g = gp.group
        if self._pending is not None:
            plain = self._plain.get(id(gp))
            if plain is None:
                plain = self._plain[id(gp)] = is_plain(gp)
            if not plain:
                self._finish_refresh()  # (before its condition, pre() or reduce())
        if g.condition is not None and not self._on_every_rank(
                bool(g.condition(t, dt)), g.all_equations, _CONDITION_NOT_EVERYWHERE):
            return
        if g.pre is not None:
            g.pre()
            self.bind()  # pre() may have resized arrays
        if g.update_nnps:
            self.bind()
            self.update_nnps()
        if gp.children:
            self._run_subgroups(gp, t, dt)
            if g.post is not None:
                g.post()
            return
        py_inits = self._py_inits.get(id(gp))
        if py_inits is None:
            py_inits = self._py_inits[id(gp)] = [
                eq for eq in g.equations if callable(getattr(eq, "py_initialize", None))]
        for eq in py_inits:
            eq.py_initialize(self.arrays[eq.dest], t, dt)
        calls = self._pass_calls(id(gp), gp.passes)
        seconds = self.pass_seconds
        phase = self.phase_counter
        for it in range(max(1, g.max_iterations)):
            for run, dest, todo, post, parts, index in calls:
                start = perf_counter()
                if parts is None or self._pending is None:
                    run(t, dt)
                elif parts is True:  # the posted refresh completes before this pass
                    self._finish_refresh()
                    start = perf_counter()
                    run(t, dt)
                else:  # ... between its pairwise loops and the rest
                    parts[0](t, dt)
                    seconds[dest] += perf_counter() - start
                    if phase is not None:
                        self._note_phase(index, phase())  # (and after the wait)
                    self._finish_refresh()
                    start = perf_counter()
                    parts[1](t, dt)
                seconds[dest] += perf_counter() - start
                if phase is not None:
                    self._note_phase(index, phase())
                if todo:
                    if post:
                        self._post_refresh(todo)
                    else:
                        self._refresh_props(todo)
            for idx in gp.reducers:
                eq = self.plan.objects[idx]
                eq.reduce(self.arrays[eq.dest], t, dt)
            if gp.reducers:
                # reduce() may have resized nothing but changed parameters.
                self.runner.set_params(self.plan.objects)
            if g.iterate and it + 1 >= g.min_iterations and \
                    self._converged(g.equations, it):
                break
        if g.post is not None:
            g.post()

    def _converged(self, equations: Sequence[Any], it: int) -> bool:
        """Whether an iterated group stops after iteration ``it``: every
        equation's ``converged()`` is positive, on every MPI rank alike
        (:meth:`_on_every_rank`)."""
        return self._on_every_rank(all(eq.converged() > 0 for eq in equations),
                                   lambda: equations, _NOT_CONVERGED_EVERYWHERE,
                                   iteration=it + 1)

    def _on_every_rank(self, flag: bool, equations: Callable[[], Sequence[Any]],
                       disagreement: str, **details: Any) -> bool:
        """``flag`` (a group's condition, an iterated group's convergence),
        the same on every MPI rank: ranks that decided differently would run
        different passes and wait in different exchanges, so a disagreement
        is an error on every rank at once: ``disagreement`` formatted with
        ``names`` (the class names of ``equations()``) and ``details``. One
        allreduce under MPI, none in a serial run."""
        agree = getattr(self.halo, "every_and_some_rank", None)
        if agree is None:
            return flag
        everywhere, somewhere = agree(flag)
        if everywhere != somewhere:
            names = ", ".join(sorted({type(eq).__name__ for eq in equations()}))
            raise RuntimeError(disagreement.format(names=names, **details))
        return everywhere

    def _run_subgroups(self, gp: GroupPlan, t: float, dt: float) -> None:
        """A group of groups: the sub-groups in turn, repeated (with
        ``iterate``) until every equation of every sub-group converged."""
        g = gp.group
        equations = g.all_equations()
        for it in range(max(1, g.max_iterations)):
            for child in gp.children:
                self._run_group(child, t, dt)
            if g.iterate and it + 1 >= g.min_iterations and \
                    self._converged(equations, it):
                break

    def _note_phase(self, index: int, phase: int) -> None:
        seen = self._pass_phases.get(index)
        if seen is None:
            self._pass_phases[index] = {phase}
        else:
            seen.add(phase)

    def _pass_calls(self, key: Any, passes: Sequence[Any]
                    ) -> list[tuple[Any, str, Any, bool, Any, int]]:
        """``(runner method, destination, refreshes after it, whether they
        are posted, completion, pass index)`` of each pass. The completion
        is None, or where a posted refresh completes: True before the pass,
        or the pass's two parts (pairwise loops, the rest) to complete it
        between (:attr:`ModulePlan.overlaps`)."""
        runner = self.runner
        if runner is not self._calls_runner:
            self._calls_runner, self._calls = runner, {}
        overlap = self.overlap_refreshes and \
            callable(getattr(self.halo, "post_refresh_all", None))
        calls = self._calls.get((key, overlap))
        if calls is None:
            waits = dict(self.plan.overlaps.values()) if overlap else {}
            calls = self._calls[(key, overlap)] = []
            for p in passes:
                parts: Any = None
                if p.index in waits:
                    parts = True
                    if waits[p.index] and self.split_passes:
                        label = self._describe(p)
                        parts = tuple(_named_call(getattr(runner, f"{p.name}_{part}"),
                                                  f"{label} {part}")
                                      for part in ("pairs", "rest"))
                calls.append((_named_call(getattr(runner, p.name), self._describe(p)),
                              p.dest, self.plan.refreshes.get(p.index),
                              overlap and p.index in self.plan.overlaps, parts, p.index))
        return calls

    def _describe(self, p: Any) -> str:
        """What a pass evaluates, as a fatal error's traceback names it:
        ``psph pass_3 (group 2 fluid: MomentumEquation, XSPHCorrection)``."""
        names = []
        for call in p.all_calls():
            name = type(self.plan.objects[call.obj_index]).__name__
            if name not in names:
                names.append(name)
        return f"psph {p.name} ({p.label}: {', '.join(names) or 'no equation'})"

    def _post_refresh(self, todo: Mapping[str, Sequence[str]]) -> None:
        """Post the refresh of ``{array: props}`` (the halo's
        ``post_refresh_all``): :meth:`_finish_refresh` completes it where the
        plan says, after passes that neither read nor write what it carries."""
        self._finish_refresh()
        assert self.halo is not None
        self._pending = self.halo.post_refresh_all(todo)  # type: ignore[attr-defined]

    def _finish_refresh(self) -> None:
        """Complete the posted refresh, if any: its values into the copies."""
        pending = self._pending
        if pending is not None:
            self._pending = None
            pending.wait()

    def _refresh_props(self, todo: Mapping[str, Sequence[str]]) -> None:
        """Refresh ``{array: props}`` on the copies (planned after a pass)."""
        if self.halo is not None:
            many = getattr(self.halo, "refresh_all", None)
            if many is not None:
                many(todo)  # one exchange for every array
            else:
                for name, props in todo.items():
                    self.halo.refresh(name, props)

    def particle_costs(self, phases: Mapping[int, Sequence[int]] | None = None,
                       nphases: int = 1) -> dict[str, np.ndarray]:
        """Model cost of every real particle in one evaluation, per array, in
        neighbour visits (see :mod:`psph.sph.cost_model`); uses the
        neighbour search as binned at its last update. With ``phases``
        (pass index -> the step's phases it runs in, as
        :meth:`take_pass_phases` gives them) the costs are ``(n, nphases)``:
        each pass's in the columns of its phases."""
        return cost_model.particle_costs(self.plan, self.arrays, self.nnps, self._nnps_index,
                                         phases=phases, nphases=nphases)

    def run_stage(self, stage: str, t: float, dt: float) -> None:
        """Run a compiled stepper stage (``initialize``, ``stage1``...) on the
        local particles of every array that has a stepper.

        Parameters are copied into the compiled structs at every
        :meth:`compute` (and before the first stage), not at every stage."""
        self._check_built()
        if not self._params_set:
            self.runner.set_params(self.plan.objects)
            self._params_set = True
        self._finish_refresh()
        self.bind()
        seconds = self.pass_seconds
        phase = self.phase_counter
        for run, dest, _, _, _, index in self._pass_calls(stage,
                                                          self.plan.stages.get(stage, [])):
            start = perf_counter()
            run(t, dt)
            seconds[dest] += perf_counter() - start
            if phase is not None:
                self._note_phase(index, phase())
