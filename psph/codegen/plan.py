"""Stage 2 of the lowering: equations -> a description of the loops.

:func:`build_plan` checks a list of groups (and integrator steppers) against
the particle arrays and produces a :class:`ModulePlan`: the translated
functions, the passes over particles (with or without neighbours) that each
group runs, the arrays and properties each pass touches and the pair symbols
each destination/source loop must compute. It also holds the analysis the
runtime reads: what each pass writes and reads from neighbours, the halo
refresh schedule (:attr:`ModulePlan.refreshes`) and the properties the halo
copies must carry (:attr:`ModulePlan.copy_properties`). The plan is plain
data; the Cython writer (:mod:`psph.codegen.cython_writer`) turns it into
source.
"""

from __future__ import annotations

import ast
import difflib
import inspect
import re
import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..base.particle_array import DTYPE_TO_TYPE, ParticleArray
from ..lang.equation import SCALAR_ARGS, Group
from ..lang.parameters import numeric_parameters
from ..lang.symbols import (
    PAIR_SYMBOLS,
    PRECOMPUTED,
    expand_symbols,
    in_order,
    is_symbol,
    is_vector,
    neighbour_test_properties,
    properties_read,
)
from .group_order import check_neighbour_pass
from .translator import (
    CodeGenerationError,
    TranslatedFunction,
    helper_arg_types,
    method_arguments,
    method_source,
    translate_function,
)

KERNEL_METHODS = ("kernel", "gradient", "dwdq", "gradient_h")


class RankDependentWriteWarning(UserWarning):
    """A compiled method writes a per-particle property at an index that does
    not depend on the particle (``d_x[0]``): its result depends on the order
    of the particles and on the number of MPI ranks."""


class NeighbourWriteWarning(RankDependentWriteWarning):
    """A ``loop`` (or ``loop_all``) writes a property of its neighbour
    (``s_<prop>``): right in one serial thread without copies only; on
    several MPI ranks the neighbour may be another rank's particle, in a
    periodic domain a ghost, and OpenMP threads race (an error there)."""

#: the arguments only ``loop_all`` has: the neighbours of the destination
#: particle in one source array (their indices) and how many there are
LOOP_ALL_ARGS = {"NBRS": "long*", "N_NBRS": "long"}


def _located(exc: CodeGenerationError, obj: Any, method: str,
             arg: str) -> CodeGenerationError:
    """``exc`` (a message ``Owner.method: ...`` about the argument ``arg``)
    with the file and the line of that argument in the method's ``def``."""
    prefix = f"{obj.__class__.__name__}.{method}"
    text = str(exc)
    try:
        node, filename, first = method_source(getattr(obj, method))
    except (CodeGenerationError, AttributeError):
        return exc
    line = first + node.lineno - 1
    for a in node.args.args:
        if a.arg == arg:
            line = first + a.lineno - 1
    if text.startswith(prefix + ":"):
        text = text[len(prefix) + 1:]
    else:
        text = " " + text
    return CodeGenerationError(f"{prefix} ({filename}, line {line}):{text}")

__all__ = ["Call", "GroupPlan", "ModulePlan", "ParamStruct", "Pass", "SourceLoop",
           "build_plan", "expand_symbols", "refresh_schedule"]


@dataclass
class Call:
    """One method of one equation (or stepper) called in a pass."""

    obj_index: int
    method: str
    func: TranslatedFunction
    #: argument names as written in the method (``d_x``, ``s_m``, ``WIJ``...)
    args: list[str]


@dataclass
class SourceLoop:
    """The neighbour loop over one source array inside a neighbour pass.

    ``loop_all`` holds the ``loop_all`` methods (PySPH's): each runs once
    per destination particle with the list of its neighbours in this source
    (``NBRS``, ``N_NBRS``), before the pairwise ``calls``.
    """

    source: str
    calls: list[Call]
    symbols: set[str]
    loop_all: list[Call] = field(default_factory=list)
    #: the ``loop_pair`` methods, one per call of ``calls`` (in the same
    #: order), when the source is the destination array and every equation
    #: of the loop has one (see :func:`_symmetry`)
    pair_calls: list[Call] = field(default_factory=list)
    #: why the loop is not evaluated once per pair ("" when it is, or when
    #: no equation of it has a ``loop_pair``)
    not_symmetric: str = ""

    @property
    def symmetric(self) -> bool:
        """True when each pair of local particles is evaluated once, by the
        ``loop_pair`` methods (halo and ghost copies still go through
        ``loop``, from the local particle's side)."""
        return bool(self.pair_calls) and not self.not_symmetric


@dataclass
class Pass:
    """A loop over the particles of one destination array.

    ``kind`` is ``'particles'`` (each particle once) or ``'neighbours'``
    (each particle and its neighbours in ``sources``).
    """

    index: int
    dest: str
    kind: str
    real: bool
    calls: list[Call] = field(default_factory=list)
    sources: list[SourceLoop] = field(default_factory=list)
    label: str = ""
    #: properties the pass writes on its destination particles
    writes: set[str] = field(default_factory=set)
    #: array -> properties the pass reads from source (neighbour) particles:
    #: what the equations name, the neighbour test's and the pair symbols'
    source_reads: dict[str, set[str]] = field(default_factory=dict)
    #: properties a ``real=False`` pass reads on the destination's copies
    copy_reads: set[str] = field(default_factory=set)

    @property
    def name(self) -> str:
        return f"pass_{self.index}"

    def all_calls(self) -> list[Call]:
        return self.calls + [c for s in self.sources for c in s.loop_all + s.calls]

    @property
    def has_loop_all(self) -> bool:
        """True when some source loop runs ``loop_all`` methods (it then
        collects the neighbours first)."""
        return any(s.loop_all for s in self.sources)


@dataclass
class GroupPlan:
    """The passes of one group, in order, and the equations that reduce after it."""

    group: Group
    passes: list[Pass]
    reducers: list[int]
    #: the plans of the sub-groups of a group of groups (whose ``passes`` and
    #: ``reducers`` are then all of theirs, in order)
    children: list["GroupPlan"] = field(default_factory=list)


@dataclass
class ParamStruct:
    """The C struct holding the numeric attributes of one equation or stepper."""

    name: str
    fields: dict[str, tuple[str, int]]  # attr -> (C type, length; 0 for a scalar)


@dataclass
class ModulePlan:
    """Everything the Cython writer needs to generate one module."""

    dim: int
    kernel: Any
    array_names: list[str]
    #: array -> property -> C type (only the properties some method uses)
    props: dict[str, dict[str, str]]
    #: array -> constant -> C type (constants used through d_/s_ names)
    constants: dict[str, dict[str, str]]
    objects: list[Any]
    structs: list[ParamStruct]
    functions: list[TranslatedFunction]
    kernel_functions: list[TranslatedFunction]
    passes: list[Pass]
    #: the helper functions (``_get_helpers_``) of the equations, steppers
    #: and kernel, each translated once
    helper_functions: list[TranslatedFunction]
    groups: list[GroupPlan]
    #: stepper stage name -> passes
    stages: dict[str, list[Pass]]
    #: arrays whose cells the generated code walks (source arrays)
    source_arrays: list[str]
    #: pass index -> {array: properties} to refresh on the halo copies after
    #: that pass (see :func:`refresh_schedule`)
    refreshes: dict[int, dict[str, list[str]]] = field(default_factory=dict)
    #: array -> the properties its remote/ghost copies must carry: those read
    #: from source particles and those ``real=False`` passes read on the
    #: copies (the rest need not travel in halo exchanges)
    copy_properties: dict[str, list[str]] = field(default_factory=dict)
    #: array -> the properties some pass or stepper stage writes on its
    #: particles (what a step can change)
    written: dict[str, set[str]] = field(default_factory=dict)
    #: array -> the properties a step can leave out of date on its copies
    #: by the time of a domain update (see :func:`stale_at_update`); None
    #: when Python code the plan does not see runs among the groups
    stale_at_update: dict[str, set[str]] | None = None
    #: the warnings of ``loop`` methods that write their neighbours
    #: (``s_<prop>``): right serially in one thread only, an error on
    #: several MPI ranks, with periodic ghosts or OpenMP (see
    #: :meth:`_Builder.warn_neighbour_writes`)
    neighbour_writes: list[str] = field(default_factory=list)
    #: pass index of a refresh (a key of :attr:`refreshes`) -> ``(b, split)``:
    #: the refresh may be posted after that pass and completed only before
    #: pass ``b`` runs (``split`` False) or, with ``split``, between pass
    #: ``b``'s pairwise loops and its per-particle ones, the passes in
    #: between neither reading nor writing what it carries (see
    #: :func:`overlap_schedule`)
    overlaps: dict[int, tuple[int, bool]] = field(default_factory=dict)

    def describe(self) -> str:
        """A human-readable summary of the loops (for ``--print-plan`` style use)."""
        lines = [f"dim={self.dim}, kernel={self.kernel!r}"]
        for gi, g in enumerate(self.groups):
            lines.append(f"group {gi} (real={g.group.real}):")
            for p in g.passes:
                lines.append("  " + _describe_pass(p, self.objects))
        for stage, passes in self.stages.items():
            lines.append(f"stage {stage}:")
            for p in passes:
                lines.append("  " + _describe_pass(p, self.objects))
        return "\n".join(lines)


def _describe_pass(p: Pass, objects: list[Any]) -> str:
    def names(calls: list[Call]) -> str:
        return ", ".join(f"{objects[c.obj_index].__class__.__name__}.{c.method}"
                         for c in calls)
    s = f"{p.name}: {p.kind} of {p.dest!r}"
    if p.calls:
        s += f" [{names(p.calls)}]"
    for sl in p.sources:
        all_ = f" loop_all [{names(sl.loop_all)}]" if sl.loop_all else ""
        pair = " pairwise" if sl.symmetric else \
            f" (not pairwise: {sl.not_symmetric})" if sl.not_symmetric else ""
        s += (f" <- {sl.source!r}{all_} [{names(sl.calls)}]{pair} "
              f"symbols {sorted(sl.symbols)}")
    return s


class _Builder:
    def __init__(self, particles: Sequence[ParticleArray], kernel: Any, dim: int,
                 add_properties: bool, symmetric: bool = True):
        self.arrays = {pa.name: pa for pa in particles}
        if len(self.arrays) != len(particles):
            raise ValueError("particle arrays must have distinct names")
        for name in self.arrays:
            if not name.isidentifier():
                raise ValueError(f"particle array name {name!r} is not a valid identifier")
        self.kernel = kernel
        self.dim = dim
        if dim not in (1, 2, 3):
            raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
        self.add_properties = add_properties
        #: array -> the properties the methods name that it lacks (note_missing)
        self.missing: dict[str, list[str]] = {}
        self.symmetric = symmetric
        self.props: dict[str, dict[str, str]] = {n: {} for n in self.arrays}
        self.constants: dict[str, dict[str, str]] = {n: {} for n in self.arrays}
        self.objects: list[Any] = []
        self.structs: list[ParamStruct] = []
        self.functions: list[TranslatedFunction] = []
        self.passes: list[Pass] = []
        self.source_arrays: list[str] = []
        self.kernel_methods = {m: f"K_{m}" for m in KERNEL_METHODS
                               if callable(getattr(kernel, m, None))}
        self.helper_functions: list[TranslatedFunction] = []
        #: the constant-index writes warned of (:meth:`warn_constant_writes`)
        self._warned: set[tuple[Any, ...]] = set()
        #: the warnings of neighbour writes in ``loop`` (see
        #: :meth:`warn_neighbour_writes`), an error on several ranks, with
        #: periodic ghosts or OpenMP
        self.neighbour_writes: list[str] = []
        #: helper function -> its translation (each is translated once)
        self._helpers: dict[Any, TranslatedFunction] = {}
        self._helper_count = 0

    # -- objects and their parameters -----------------------------------------
    def add_object(self, obj: Any) -> int:
        idx = len(self.objects)
        self.objects.append(obj)
        fields = {}
        params = obj.parameters() if hasattr(obj, "parameters") else \
            numeric_parameters(obj)
        for k, v in params.items():
            if isinstance(v, (bool, np.bool_)):
                fields[k] = ("bint", 0)
            elif isinstance(v, (int, np.integer)):
                fields[k] = ("long", 0)
            elif isinstance(v, (float, np.floating)):
                fields[k] = ("double", 0)
            else:
                fields[k] = ("double", int(np.size(v)))
        self.structs.append(ParamStruct(f"P{idx}_{obj.__class__.__name__}", fields))
        return idx

    # -- argument types ---------------------------------------------------------
    def arg_types(self, obj: Any, method: str, argnames: list[str], dest: str,
                  source: str | None) -> dict[str, str]:
        types: dict[str, str] = {}
        for a in argnames:
            try:
                self._arg_type(obj, method, a, dest, source, types)
            except CodeGenerationError as exc:
                raise _located(exc, obj, method, a) from None
        return types

    def _arg_type(self, obj: Any, method: str, a: str, dest: str, source: str | None,
                  types: dict[str, str]) -> None:
        owner = obj.__class__.__name__
        if method == "loop_all" and a in LOOP_ALL_ARGS:
            types[a] = LOOP_ALL_ARGS[a]
        elif a in LOOP_ALL_ARGS:
            raise CodeGenerationError(f"{owner}.{method}: {a} is only available in "
                                      "loop_all")
        elif method == "loop_all" and is_symbol(a):
            raise CodeGenerationError(
                f"{owner}.loop_all: the pair symbol {a} is not available in loop_all "
                f"(compute it for each neighbour in NBRS, or use it in loop)")
        elif method == "loop_all" and a == "s_idx":
            return  # a local of loop_all, assigned from NBRS
        elif a in ("d_idx", "s_idx"):
            if a == "s_idx" and source is None:
                raise CodeGenerationError(f"{owner}.{method}: s_idx in a method that "
                                          "has no source particles")
            types[a] = "long"
        elif a in SCALAR_ARGS:
            types[a] = "double"
        elif is_symbol(a):
            if source is None:
                raise CodeGenerationError(f"{owner}.{method}: the pair symbol {a} is "
                                          "only available in a neighbour loop")
            types[a] = "double*" if is_vector(a) else "double"
        elif a == "SPH_KERNEL":
            types[a] = "int"
        elif a.startswith("d_") or a.startswith("s_"):
            arr = dest if a.startswith("d_") else source
            if arr is None:
                raise CodeGenerationError(f"{owner}.{method}: {a} names a source "
                                          "property but the method has no source "
                                          "particles")
            types[a] = self.property_type(obj, method, arr, a[2:]) + "*"
        elif a == "WDP":
            raise CodeGenerationError(
                f"{owner}.{method}: PySPH's pair symbol WDP, W(deltap h_ij, h_ij), is not "
                "precomputed in psph; take SPH_KERNEL as an argument and compute it as "
                "SPH_KERNEL.kernel(XIJ, deltap * HIJ, HIJ), with deltap = "
                "kernel.get_deltap() kept as a parameter of the equation (psph's "
                "MomentumEquation does so)")
        else:
            names = [*PRECOMPUTED, *SCALAR_ARGS]
            close = [n for n in names if n.lower() == a.lower()] or \
                difflib.get_close_matches(a, names, n=1)
            raise CodeGenerationError(
                f"{owner}.{method}: unknown argument {a!r} "
                + (f"(did you mean {close[0]!r}? " if close else "(")
                + "expected d_<prop>, s_<prop>, d_idx, s_idx, t, dt or one of "
                f"{sorted(PRECOMPUTED)})")

    def property_type(self, obj: Any, method: str, array: str, prop: str) -> str:
        pa = self.arrays[array]
        if prop in pa.properties:
            t = DTYPE_TO_TYPE[pa.properties[prop].dtype]
            self.props[array][prop] = t
            return t
        if prop in pa.constants:
            t = DTYPE_TO_TYPE.get(pa.constants[prop].dtype, "double")
            self.constants[array][prop] = t
            return t
        if self.add_properties:
            pa.add_property(prop)
            self.props[array][prop] = "double"
            return "double"
        close = difflib.get_close_matches(prop, [*pa.properties, *pa.constants], n=1)
        hint = f"did you mean {close[0]!r}? or " if close else ""
        raise CodeGenerationError(
            f"{obj.__class__.__name__}.{method}: particle array {array!r} has no "
            f"property {prop!r} ({hint}add it with {array}.add_property({prop!r}))"
            + self.all_missing(array, prop))

    def note_missing(self, groups: Sequence[Group], steppers: Mapping[str, Any],
                     stages: Sequence[str]) -> None:
        """Find every property that the equations' and steppers' methods name
        and the arrays lack, so that the first such error lists them all (a
        script that makes its arrays with ``get_particle_array`` would
        otherwise meet them one run at a time)."""
        named: list[tuple[str, list[str]]] = []  # (array, d_/s_ arguments)
        for group in groups:
            for sub in (group.equations if group.has_subgroups else [group]):
                for eq in sub.equations:
                    for m in EQUATION_METHODS:
                        if not _has(eq, m):
                            continue
                        args = method_arguments(getattr(eq, m))
                        named.append((eq.dest, [a for a in args if a.startswith("d_")]))
                        for src in eq.sources or []:
                            named.append((src, [a for a in args if a.startswith("s_")]))
        for arr, stepper in steppers.items():
            for stage in stages:
                if _has(stepper, stage):
                    args = method_arguments(getattr(stepper, stage))
                    named.append((arr, [a for a in args if a.startswith("d_")]))
        self.missing = {}
        for arr, args in named:
            pa = self.arrays.get(arr)
            if pa is None:
                continue
            for a in args:
                prop = a[2:]
                if a in ("d_idx", "s_idx"):
                    continue
                if prop not in pa.properties and prop not in pa.constants:
                    self.missing.setdefault(arr, [])
                    if prop not in self.missing[arr]:
                        self.missing[arr].append(prop)

    def all_missing(self, array: str, prop: str) -> str:
        """The other missing properties, as the end of the error for ``prop``."""
        rest = {arr: props for arr, props in self.missing.items()
                if [p for p in props if (arr, p) != (array, prop)]}
        if not rest:
            return ""
        listed = "; ".join(f"{arr!r}: {', '.join(props)}" for arr, props in rest.items())
        return f"; in all, the equations and integrator steppers need properties that " \
            f"the arrays lack: {listed}"

    # -- translation ----------------------------------------------------------------
    def translate(self, obj_index: int, method: str, dest: str, source: str | None,
                  tag: str) -> Call:
        obj = self.objects[obj_index]
        func = getattr(obj, method)
        argnames = method_arguments(func)
        types = self.arg_types(obj, method, argnames, dest, source)
        struct = self.structs[obj_index]
        unused = set(range(self.dim, 3))
        zeros = {s.name: unused for s in PAIR_SYMBOLS if s.vector and s.name in types} \
            if unused else None
        functions, function_types, function_writes, index_writes = self.helpers_of(obj)
        fn = translate_function(
            func, f"f{obj_index}_{method}{tag}", types, owner=obj.__class__.__name__,
            self_mode="struct", self_param_types={k: t for k, (t, _) in
                                                  struct.fields.items()},
            self_struct=struct.name, kernel_methods=self.kernel_methods,
            zero_components=zeros, functions=functions, function_types=function_types,
            function_writes=function_writes, function_index_writes=index_writes,
            local_args={"s_idx": "long"} if method == "loop_all" else None)
        self.functions.append(fn)
        self.warn_constant_writes(obj, method, fn, dest, source)
        self.warn_neighbour_writes(obj, method, fn, source)
        return Call(obj_index, method, fn, [a for a in argnames if a in types])

    def warn_constant_writes(self, obj: Any, method: str, fn: TranslatedFunction, dest: str,
                             source: str | None) -> None:
        """Warn, once per method and line, of a write to a per-particle
        property at an index that does not depend on the particle (a
        constant's element, ``d_pmax[0]``, is one value per array: no warning)."""
        owner = obj.__class__.__name__
        for name, text, filename, line in fn.constant_writes:
            arr = dest if name.startswith("d_") else source
            if arr is None or name[2:] not in self.arrays[arr].properties:
                continue
            key = (type(obj), method, name, filename, line)
            if key in self._warned:
                continue
            self._warned.add(key)
            which = "d_idx" if name.startswith("d_") else "s_idx"
            warnings.warn_explicit(
                f"{owner}.{method} ({filename}, line {line}): writes {text}, an "
                f"element of the per-particle property {name[2:]!r} of array {arr!r}, at "
                f"an index that does not depend on the particle ({which}): the method runs "
                "for every particle, and each writes that same element (the particle that "
                "comes first, on each MPI rank its own), so the result depends on the "
                "particles' order and on the number of ranks. Index it with "
                f"{which}, or keep one value per array in a constant "
                "(ParticleArray.add_constant) and combine the ranks' values in "
                "reduce(self, dst, t, dt)", RankDependentWriteWarning, filename, line)

    def warn_neighbour_writes(self, obj: Any, method: str, fn: TranslatedFunction,
                              source: str | None) -> None:
        """Warn, once per method and line, of a ``loop`` (or ``loop_all``)
        that writes a property of its neighbour (``s_<prop>``): run for each
        destination particle, it scatters into its neighbours, which is
        right in one serial thread only. On several MPI ranks a neighbour
        may be another rank's particle (a halo copy, whose write is lost, and
        that particle's own rank never adds it), periodic ghosts are copies
        too, and OpenMP threads race on it; nor does the plan count it as
        a write (the copies are not refreshed with it). The solver makes it
        an error on several ranks, in a periodic domain and with OpenMP
        (:attr:`neighbour_writes`)."""
        if method not in ("loop", "loop_all") or source is None:
            return
        owner = obj.__class__.__name__
        for name, text, filename, line in fn.neighbour_writes:
            key = (type(obj), method, name, filename, line)
            if key in self._warned:
                continue
            self._warned.add(key)
            message = (
                f"{owner}.{method} ({filename}, line {line}): writes {text}, a property of "
                f"the neighbour (source array {source!r}): {method} runs for each "
                "destination particle and adds to its neighbours, which equals a serial "
                "run only in one thread without periodic ghosts; on several MPI ranks a "
                "neighbour may be another rank's particle (its halo copy takes the write, "
                "which is lost), periodic ghosts are copies too, and OpenMP threads race. "
                "Write the destination's properties (d_<prop>) from its neighbours instead, "
                "or declare a symmetric pair method (loop_pair) that adds to both")
            self.neighbour_writes.append(message)
            warnings.warn_explicit(message, NeighbourWriteWarning, filename, line)

    def helpers_of(self, obj: Any
                   ) -> tuple[dict[str, str], dict[str, str], dict[str, set[int]],
                              dict[str, Any]]:
        """Translate the helper functions ``obj._get_helpers_()`` lists (once
        each) and return the names its methods may call -> the generated
        names, and -> their return types. A helper may call the helpers
        in the same list (they are translated callees first, so that the
        return type of each is known where it is called)."""
        get = getattr(obj, "_get_helpers_", None)
        if get is None:
            return {}, {}, {}, {}
        owner = obj.__class__.__name__
        helpers = get()
        if not isinstance(helpers, (list, tuple)):
            raise CodeGenerationError(f"{owner}._get_helpers_ must return a list of "
                                      f"functions, got {helpers!r}")
        names: dict[str, str] = {}
        by_name: dict[str, Any] = {}
        for h in helpers:
            if not inspect.isfunction(h):
                raise CodeGenerationError(f"{owner}._get_helpers_: {h!r} is not a plain "
                                          "function (helpers are module-level functions)")
            if by_name.setdefault(h.__name__, h) is not h:
                raise CodeGenerationError(f"{owner}._get_helpers_: two helpers are named "
                                          f"{h.__name__!r}")
            done = self._helpers.get(h)
            if done is None:
                self._helper_count += 1
            names[h.__name__] = done.name if done else \
                f"h{self._helper_count}_{h.__name__}"
        types: dict[str, str] = {}
        writes: dict[str, set[int]] = {}
        index_writes: dict[str, Any] = {}
        for h in _callees_first(helpers, owner):
            fn = self._helpers.get(h)
            if fn is None:
                fn = translate_function(h, names[h.__name__], helper_arg_types(h),
                                        owner=f"{owner} helper", functions=names,
                                        function_types=types, function_writes=writes,
                                        function_index_writes=index_writes)
                self._helpers[h] = fn
                self.helper_functions.append(fn)
            types[h.__name__] = fn.return_type
            writes[h.__name__] = fn.written_args
            index_writes[h.__name__] = fn.index_writes
        return names, types, writes, index_writes

    def translate_kernel(self) -> list[TranslatedFunction]:
        """The kernel's methods, the other methods of the kernel they call
        (``self._w(q)``: argument types from their defaults, see
        :func:`~psph.codegen.translator.helper_arg_types`) and its helper
        functions (``_get_helpers_``)."""
        k = self.kernel
        consts = numeric_parameters(k, arrays=False)
        types = {"xij": "double*", "grad": "double*", "rij": "double", "h": "double"}
        methods = dict(self.kernel_methods)
        todo = list(methods)
        while todo:
            for name in sorted(_self_calls(getattr(k, todo.pop()))):
                if name not in methods and callable(getattr(k, name, None)):
                    methods[name] = f"K_{name}"
                    todo.append(name)
        functions, function_types, function_writes, index_writes = self.helpers_of(k)
        out = []
        # The kernel sees the same vectors: their unused components are zero.
        unused = set(range(self.dim, 3))
        zeros = {"xij": unused, "grad": unused} if unused else None
        for m, cname in methods.items():
            own = m in self.kernel_methods
            fn = translate_function(getattr(k, m), cname,
                                    types if own else helper_arg_types(getattr(k, m)),
                                    owner=k.__class__.__name__, self_mode="const",
                                    self_constants=consts, self_methods=methods,
                                    zero_components=zeros if own else None,
                                    functions=functions, function_types=function_types,
                                    function_writes=function_writes,
                                    function_index_writes=index_writes)
            out.append(fn)
        return out

    def check_array(self, eq: Any, name: str, role: str) -> None:
        if name not in self.arrays:
            raise CodeGenerationError(
                f"{eq.__class__.__name__}: {role} particle array {name!r} does not exist "
                f"(arrays: {sorted(self.arrays)})")

    # -- groups -------------------------------------------------------------------------
    def group_plan(self, gi: int | str, group: Group) -> GroupPlan:
        if group.has_subgroups:
            children = [self.group_plan(f"{gi}.{k}", sub)
                        for k, sub in enumerate(group.equations) if isinstance(sub, Group)]
            return GroupPlan(group, [p for c in children for p in c.passes],
                             [r for c in children for r in c.reducers], children)
        dests: list[str] = []
        for eq in group.equations:
            self.check_array(eq, eq.dest, "destination")
            for s in eq.sources or []:
                self.check_array(eq, s, "source")
            if eq.dest not in dests:
                dests.append(eq.dest)
        passes: list[Pass] = []
        reducers: list[int] = []
        for eq in group.equations:
            _check_method_names(eq)
        for dest in dests:
            eqs = [(self.add_object(eq), eq) for eq in group.equations if eq.dest == dest]
            first = Pass(0, dest, "particles", group.real, label=f"group {gi} {dest}")
            nbr = Pass(0, dest, "neighbours", group.real, label=f"group {gi} {dest}")
            post = Pass(0, dest, "particles", group.real, label=f"group {gi} {dest} post")
            src_loops: dict[str, SourceLoop] = {}
            for idx, eq in eqs:
                if _has(eq, "initialize"):
                    first.calls.append(self.translate(idx, "initialize", dest, None, ""))
            for idx, eq in eqs:
                if not _has(eq, "loop_all"):
                    continue
                if not eq.sources:
                    raise CodeGenerationError(
                        f"{eq.__class__.__name__}.loop_all runs over the neighbours of "
                        f"each particle but the equation has no sources")
                for s in eq.sources:
                    call = self.translate(idx, "loop_all", dest, s, f"_{s}")
                    src_loops.setdefault(s, SourceLoop(s, [], set())).loop_all.append(call)
            for idx, eq in eqs:
                loop = getattr(eq, "loop", None)
                if not callable(loop):
                    continue
                args = method_arguments(loop)
                if "s_idx" not in args and not any(a.startswith("s_") or is_symbol(a)
                                                   for a in args):
                    first.calls.append(self.translate(idx, "loop", dest, None, ""))
                    continue
                if not eq.sources:
                    raise CodeGenerationError(
                        f"{eq.__class__.__name__}.loop uses source particles (s_idx, s_* "
                        f"or pair symbols) but the equation has no sources")
                for s in eq.sources:
                    call = self.translate(idx, "loop", dest, s, f"_{s}")
                    sl = src_loops.setdefault(s, SourceLoop(s, [], set()))
                    sl.calls.append(call)
                    sl.symbols |= expand_symbols(args)
                    if s == dest and self.symmetric and _has(eq, "loop_pair"):
                        pair = self.translate(idx, "loop_pair", dest, s, f"_{s}")
                        _check_pair_method(eq, call, pair)
                        sl.pair_calls.append(pair)
                        sl.symbols |= expand_symbols(method_arguments(eq.loop_pair))
            for idx, eq in eqs:
                if _has(eq, "post_loop"):
                    post.calls.append(self.translate(idx, "post_loop", dest, None, ""))
                if _has(eq, "reduce"):
                    reducers.append(idx)
            for _, eq in eqs:
                if _has(eq, "loop_pair") and not callable(getattr(eq, "loop", None)):
                    raise CodeGenerationError(
                        f"{eq.__class__.__name__} has loop_pair but no loop: loop is the "
                        "reference and the fallback (pairs with halo or ghost copies, "
                        "real=False groups, OpenMP), so an equation with loop_pair needs "
                        "both")
            nbr.sources = list(src_loops.values())
            for sl in nbr.sources:
                owner = self.objects[(sl.loop_all + sl.calls)[0].obj_index]
                if sl.source not in self.source_arrays:
                    self.source_arrays.append(sl.source)
                # The neighbour test and the pair symbols read these on both
                # particles.
                test = neighbour_test_properties(self.dim)
                needs = [("neighbour search", p) for p in test]
                needs += [(sym.name, p) for sym in in_order(sl.symbols)
                          for p in sym.properties(self.dim) if p not in test]
                for what, prop in needs:
                    self.property_type(owner, what, sl.source, prop)
                    self.property_type(owner, what, dest, prop)
            for p in (first, nbr, post):
                if p.calls or p.sources:
                    p.index = len(self.passes)
                    self.passes.append(p)
                    passes.append(p)
        for p in passes:
            _analyse(p, self.dim)
            check_neighbour_pass(p, self.objects)
            for sl in p.sources:
                if sl.pair_calls:
                    sl.not_symmetric = _symmetry(sl, p, group, self.objects)
        return GroupPlan(group, passes, reducers)

    def stage_plan(self, steppers: Mapping[str, Any], stages: Sequence[str]
                   ) -> dict[str, list[Pass]]:
        out: dict[str, list[Pass]] = {}
        objs = {}
        for arr, stepper in steppers.items():
            if arr not in self.arrays:
                raise CodeGenerationError(f"integrator: no particle array {arr!r} for "
                                          f"the stepper {stepper.__class__.__name__}")
            _check_method_names(stepper, stepper=True)
            objs[arr] = self.add_object(stepper)
        for stage in stages:
            passes = []
            for arr, stepper in steppers.items():
                if not _has(stepper, stage):
                    continue
                p = Pass(len(self.passes), arr, "particles", True,
                         label=f"stage {stage} {arr}")
                p.calls.append(self.translate(objs[arr], stage, arr, None, ""))
                _analyse(p, self.dim)
                self.passes.append(p)
                passes.append(p)
            out[stage] = passes
        return out


def _analyse(p: Pass, dim: int) -> None:
    """Fill in what pass ``p`` writes and reads (from its translated calls
    and its pair symbols)."""
    p.writes = {w[2:] for c in p.all_calls() for w in c.func.written if w.startswith("d_")}
    p.source_reads = {}
    for sl in p.sources:
        props = p.source_reads.setdefault(sl.source, set())
        for c in sl.calls:
            props.update(a[2:] for a in c.args if a.startswith("s_") and a != "s_idx")
        props.update(properties_read(sl.symbols, dim))
    p.copy_reads = set() if p.real else {a[2:] for c in p.all_calls() for a in c.args
                                         if a.startswith("d_") and a != "d_idx"}


def _check_pair_method(eq: Any, loop: Call, pair: Call) -> None:
    """Check that ``eq.loop_pair`` declares a symmetric pair evaluation: it
    takes both particles and adds to the same properties as ``loop``, on
    both of them."""
    owner = eq.__class__.__name__
    for a in ("d_idx", "s_idx"):
        if a not in pair.args:
            raise CodeGenerationError(f"{owner}.loop_pair must take d_idx and s_idx (it "
                                      "adds the pair's contribution to both particles)")
    d_writes = {w[2:] for w in pair.func.written if w.startswith("d_")}
    s_writes = {w[2:] for w in pair.func.written if w.startswith("s_")}
    for prop in sorted(d_writes ^ s_writes):
        have, lack = ("d_", "s_") if prop in d_writes else ("s_", "d_")
        raise CodeGenerationError(
            f"{owner}.loop_pair writes {have}{prop} but not {lack}{prop}: a pair method "
            "adds the pair's contribution to both particles (or declare no loop_pair)")
    loop_writes = {w[2:] for w in loop.func.written if w.startswith("d_")}
    if d_writes != loop_writes:
        raise CodeGenerationError(
            f"{owner}.loop_pair writes {sorted(d_writes)} on each particle but {owner}.loop "
            f"writes {sorted(loop_writes)}: the pair method must add to the same properties "
            "as loop")


def _symmetry(sl: SourceLoop, p: Pass, group: Group, objects: list[Any]) -> str:
    """Why the source loop ``sl`` of pass ``p`` (its own destination array)
    cannot be evaluated once per pair, or "" when it can.

    The pairwise walk adds to each particle in the order of the per-particle
    one: the particle's pairs come in the order its own walk meets them
    (see :meth:`psph.codegen.cython_writer.CythonWriter.pairwise_function`),
    and the pass's other source loops run after them. So what a particle
    reads of its own properties is what it read before. What a pair reads of
    the *other* particle is not: that one's sums are partial at a different
    point. So the loop can be pairwise when the group is ``real=True`` (a
    ``real=False`` group also sums on the copies), there is no ``loop_all``,
    every equation of the loop has a ``loop_pair``, and no ``loop`` writes
    its source particles or reads there a property the pass writes."""
    if not group.real:
        return "real=False group"
    if p.has_loop_all:
        return "loop_all in the pass"
    with_pair = {c.obj_index for c in sl.pair_calls}
    for c in sl.calls:
        owner = objects[c.obj_index].__class__.__name__
        if c.obj_index not in with_pair:
            return f"{owner} has no loop_pair"
        if any(w.startswith("s_") for w in c.func.written):
            return f"{owner}.loop writes its sources"
        partial = sorted(a for a in c.args if a.startswith("s_") and a[2:] in p.writes)
        if partial:
            return (f"{owner}.loop reads {', '.join(partial)}, which the pass writes (a "
                    "neighbour's sum would be read part-way at another point)")
    return ""


#: a helper's code -> the names it calls as ``name(...)``; every equation
#: that lists the helper asks again, and a parse and walk per ask would add up
_NAME_CALLS: dict[Any, frozenset[str]] = {}


def _name_calls(func: Any) -> frozenset[str]:
    """The names a function calls as ``name(...)``, from its source."""
    code = getattr(func, "__code__", None)
    found = _NAME_CALLS.get(code) if code is not None else None
    if found is None:
        found = frozenset(n.func.id for n in ast.walk(method_source(func)[0])
                          if isinstance(n, ast.Call) and isinstance(n.func, ast.Name))
        if code is not None:
            _NAME_CALLS[code] = found
    return found


def _callees_first(helpers: Sequence[Any], owner: str) -> list[Any]:
    """The helper functions ordered so that each comes after the helpers
    it calls (recursion is not supported: C inline functions)."""
    by_name = {h.__name__: h for h in helpers}
    calls = {h.__name__: _name_calls(h) & by_name.keys() for h in helpers}
    out: list[Any] = []
    done: set[str] = set()
    while len(done) < len(by_name):
        ready = [n for n in by_name if n not in done and calls[n] <= done]
        if not ready:
            cycle = sorted(n for n in by_name if n not in done)
            raise CodeGenerationError(f"{owner}._get_helpers_: the helpers {cycle} call "
                                      "each other in a cycle (recursion is not supported)")
        for n in ready:
            done.add(n)
            out.append(by_name[n])
    return out


def _self_calls(func: Any) -> set[str]:
    """The names of the ``self.<name>(...)`` calls in a method's source."""
    node, _, _ = method_source(func)
    return {n.func.attr for n in ast.walk(node)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
            and isinstance(n.func.value, ast.Name) and n.func.value.id == "self"}


#: the methods of an equation that psph compiles and calls, by name
EQUATION_METHODS = ("initialize", "loop", "loop_all", "loop_pair", "post_loop")


def _check_method_names(eq: Any, stepper: bool = False) -> None:
    """Refuse a method that takes particle indices but that psph would never
    call: a misspelt name (``intialize``, ``stage_1``) would otherwise be
    skipped without a word, and PySPH's ``initialize_pair`` is not in psph.
    ``stepper``: ``eq`` is an integrator stepper (``initialize``,
    ``stage<N>``), else an equation."""
    known = ("initialize", "stage1", "stage2") if stepper else EQUATION_METHODS
    for name in sorted(dir(type(eq))):
        if name in known or name.startswith("__") or \
                (stepper and re.fullmatch(r"stage[0-9]+", name)):
            continue
        func = getattr(type(eq), name, None)
        if not inspect.isfunction(func):
            continue
        try:
            args = inspect.signature(func).parameters
        except (TypeError, ValueError):
            continue
        if "d_idx" not in args and "s_idx" not in args:
            continue
        where = f"{type(eq).__name__}.{name}"
        try:
            where += f" ({inspect.getsourcefile(func)}, line {func.__code__.co_firstlineno})"
        except TypeError:
            pass
        if name == "initialize_pair" and not stepper:
            raise CodeGenerationError(
                f"{where}: initialize_pair (PySPH's) is not in psph: it reads the source "
                "arrays at the destination's index (s_p[d_idx]), which pairs no particles "
                "once psph sorts them in space or spreads them over MPI ranks; set the "
                "destination's values in initialize, or from its neighbours in loop_all "
                "or loop")
        close = difflib.get_close_matches(name, known, n=1)
        calls = ("initialize and stage1, stage2, ... (as the integrator's stages)"
                 if stepper else ", ".join(EQUATION_METHODS)
                 + " (and reduce(self, dst, t, dt))")
        hint = (f"did you mean {close[0]!r}? " if close else "") + f"psph calls only {calls}"
        raise CodeGenerationError(
            f"{where}: a method with particle indices (d_idx, s_idx) that psph never "
            f"calls ({hint})")


def _has(obj: Any, method: str) -> bool:
    return callable(getattr(obj, method, None))


def refresh_schedule(groups: Sequence[GroupPlan]) -> dict[int, dict[str, list[str]]]:
    """For each pass index, the properties to refresh on the halo copies after it.

    The passes are walked in run order, tracking which properties are stale
    on the copies (written on local particles only). A property is
    refreshed after its last writer, and only when a later pass reads it
    from source particles, or on the copies (a ``real=False`` pass). An
    iterated group is walked twice, so that what its next iteration reads is
    refreshed too. A neighbour pass counts as writing local particles only,
    whatever its group's ``real``: the halo is one interaction radius wide,
    so the copies' own neighbour sums are incomplete. Stepper stages are
    not in it: they write local particles
    only and are followed by a domain update, which rebuilds or refreshes
    every copy.
    """
    out: dict[int, dict[str, set[str]]] = {}
    stale: dict[str, dict[str, int]] = {}  # array -> prop -> last writer

    def visit(p: Pass) -> None:
        reads = {arr: set(props) for arr, props in p.source_reads.items()}
        if p.copy_reads:
            reads.setdefault(p.dest, set()).update(p.copy_reads)
        for arr, props in reads.items():
            for prop in props & set(stale.get(arr, {})):
                writer = stale[arr].pop(prop)
                out.setdefault(writer, {}).setdefault(arr, set()).add(prop)
        for prop in p.writes:
            # A copy's neighbourhood is cut off at the edge of the halo, so
            # a neighbour pass is right on local particles only, even in a
            # real=False group: its copies are refreshed from their
            # originals before anything reads them. A particle pass of a
            # real=False group updates the copies itself.
            if p.real or p.kind == "neighbours":
                stale.setdefault(p.dest, {})[prop] = p.index
            else:
                stale.get(p.dest, {}).pop(prop, None)  # copies updated too

    def visit_group(gp: GroupPlan) -> None:
        for _ in range(2 if gp.group.iterate else 1):
            if gp.children:
                for child in gp.children:
                    visit_group(child)
            else:
                for p in gp.passes:
                    visit(p)

    for gp in groups:
        visit_group(gp)
    _coalesce_refreshes(groups, out)
    return {k: {arr: sorted(props) for arr, props in v.items()} for k, v in out.items()}


def _plain(group: Group) -> bool:
    """A group that always runs its passes once, in order, with nothing
    between them and the next group's (no condition, iteration, sub-groups,
    callbacks, neighbour rebuild or ``reduce``) and no Python before them
    that the plan does not see (an equation's ``py_initialize``, which may
    read or write any property, on the copies too)."""
    return not (group.condition is not None or group.iterate or group.pre is not None
                or group.post is not None or group.update_nnps or group.has_subgroups
                or any(callable(getattr(eq, "py_initialize", None))
                       for eq in group.equations))


def is_plain(gp: GroupPlan) -> bool:
    """Whether a group's passes run once, in order, with nothing in between
    them or before the next group's (:func:`_plain`, no reducers)."""
    return _plain(gp.group) and not gp.reducers and not gp.children


def _coalesce_refreshes(groups: Sequence[GroupPlan],
                        out: dict[int, dict[str, set[str]]]) -> None:
    """Move each refresh (in place) to the next one when nothing in between
    needs it: one exchange instead of two, with the same values on the copies.

    A refresh after pass ``a`` joins the next refresh, after pass ``b``, when
    every pass from ``a`` to ``b`` is in a plain group (:func:`_plain`, with
    no reducers: so whenever ``a`` runs, ``b`` runs right after the passes in
    between), and no pass after ``a`` up to ``b`` reads one of the properties
    it carries from source particles or on the copies, or writes one of them.
    The copies then get the values the locals had after ``a``, as before,
    only later (Adami's walls: the ghost velocities of ``SetWallVelocity``
    travel with the wall pressure of ``SolidWallPressureBC``)."""
    order = [(p, gp) for gp in groups if not gp.children for p in gp.passes]
    if len(order) != sum(1 for gp in groups for _ in gp.passes):
        return  # groups of groups: keep every refresh where it is
    plain = [_plain(gp.group) and not gp.reducers for _, gp in order]
    points = [k for k, (p, _) in enumerate(order) if p.index in out]
    for a, b in zip(points, points[1:]):
        carried = out[order[a][0].index]
        if not all(plain[a:b + 1]):
            continue
        clash = False
        for p, _ in order[a + 1:b + 1]:
            reads = {arr: set(props) for arr, props in p.source_reads.items()}
            reads.setdefault(p.dest, set()).update(p.copy_reads)
            for arr, props in carried.items():
                if props & reads.get(arr, set()) or (arr == p.dest and props & p.writes):
                    clash = True
        if clash:
            continue
        later = out[order[b][0].index]
        for arr, props in carried.items():
            later.setdefault(arr, set()).update(props)
        del out[order[a][0].index]


def _touches(p: Pass, carried: Mapping[str, set[str]]) -> bool:
    """Whether pass ``p`` reads one of the ``carried`` properties (array ->
    names) from source particles or on the copies, or writes one of them."""
    reads = {arr: set(props) for arr, props in p.source_reads.items()}
    reads.setdefault(p.dest, set()).update(p.copy_reads)
    return any(props & reads.get(arr, set()) or (arr == p.dest and props & p.writes)
               for arr, props in carried.items())


def splits_at_pairs(p: Pass) -> bool:
    """Whether neighbour pass ``p`` runs in two parts that the generated
    module also has apart: its pairwise loops (``pass_<i>_pairs``, which
    read and write its own array only), then its per-particle loops
    (``pass_<i>_rest``), the order in which ``pass_<i>`` runs them."""
    return (p.kind == "neighbours" and not p.has_loop_all
            and any(sl.symmetric for sl in p.sources)
            and any(not sl.symmetric for sl in p.sources))


def overlap_schedule(groups: Sequence[GroupPlan], refreshes: Mapping[int, Mapping[str, Any]]
                     ) -> dict[int, tuple[int, bool]]:
    """Where each refresh may be completed, when that is later than where it
    is posted (:attr:`ModulePlan.overlaps`): the halo exchange then travels
    while the passes in between run.

    After the pass that posts a refresh the passes are walked in run order
    while every group is plain (:func:`_plain`, without reducers: nothing
    runs between their passes). The first pass that reads one of the
    properties the refresh carries from source particles or on the copies,
    or writes one of them, is where it must be complete; if that pass's
    pairwise loops are over an array the refresh does not carry
    (:func:`splits_at_pairs`), they run first. A group that is not plain
    also ends the walk (the refresh completes before it). The passes in
    between neither read what the refresh writes (the copies' values) nor
    write what it sends, and each particle's sums keep their order (the
    pairwise loops come first in the whole pass too): the results are those
    of the refresh made where it is posted, bit for bit. Refreshes with
    nothing to overlap are left out; so are groups of groups."""
    order = [(p, gp) for gp in groups if not gp.children for p in gp.passes]
    if len(order) != sum(1 for gp in groups for _ in gp.passes):
        return {}
    plain = [_plain(gp.group) and not gp.reducers for _, gp in order]
    out: dict[int, tuple[int, bool]] = {}
    for k, (p, _) in enumerate(order):
        carried = {arr: set(props) for arr, props in refreshes.get(p.index, {}).items()}
        if not carried or not plain[k]:
            continue
        for j in range(k + 1, len(order)):
            q = order[j][0]
            if not plain[j]:
                if j > k + 1:
                    out[p.index] = (q.index, False)
                break
            if _touches(q, carried):
                if splits_at_pairs(q) and q.dest not in carried:
                    out[p.index] = (q.index, True)
                elif j > k + 1:
                    out[p.index] = (q.index, False)
                break
    return out


def _copy_properties(passes: Sequence[Pass], arrays: Mapping[str, ParticleArray]
                     ) -> dict[str, list[str]]:
    out: dict[str, set[str]] = {name: set() for name in arrays}
    for p in passes:
        for arr, props in p.source_reads.items():
            out[arr] |= props
        out[p.dest] |= p.copy_reads
    return {name: sorted(props & set(arrays[name].properties)) for name, props in out.items()}


def _written(passes: Sequence[Pass], arrays: Mapping[str, ParticleArray]
             ) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {name: set() for name in arrays}
    for p in passes:
        out.setdefault(p.dest, set()).update(p.writes)
    return out


#: what a copy holds differently from its original: the coordinates (a
#: periodic copy's are shifted) and the bookkeeping properties
_SHIFTED = frozenset(("x", "y", "z", "tag", "pid", "gid"))


def _opaque(gp: GroupPlan, objects: Sequence[Any]) -> bool:
    """Whether a group runs Python that may write properties the plan does
    not see: its ``pre``/``post``/``condition`` callables, ``reduce`` or
    ``py_initialize`` of its equations (in it or its sub-groups)."""
    g = gp.group
    if g.pre is not None or g.post is not None or g.condition is not None or gp.reducers:
        return True
    if any(callable(getattr(eq, "py_initialize", None)) for eq in g.equations
           if not isinstance(eq, Group)):
        return True
    return any(_opaque(child, objects) for child in gp.children)


def stale_at_update(groups: Sequence[GroupPlan], stages: Mapping[str, Sequence[Pass]],
                    objects: Sequence[Any] = ()) -> dict[str, set[str]] | None:
    """Per array, the properties whose values on the copies a step can leave
    different from their originals' by the time of a domain update (what the
    update's refresh must carry; the rest are equal on the copies already).

    Stepper stages write local particles only, so what they write is stale.
    In the evaluation, a neighbour pass is right on local particles only
    (its copies' sums are cut off at the halo's edge) and a pass of a
    ``real=True`` group writes local particles only: what they write is
    stale too. A particle pass of a ``real=False`` group (an equation of
    state) computes its copies' values itself, from the copies' values of
    what it reads, which are their originals' at that point (the update
    carries what is stale, the evaluation's own refreshes the rest), by
    the same arithmetic: what only such passes write is never stale, and
    is not sent, unless the pass reads a coordinate or a bookkeeping
    property (a periodic copy's coordinates are shifted, and a copy's
    ``tag``, ``pid`` are not its original's), or what such a pass computed
    from them on the copies (to a fixed point: ``r`` from ``x``, then ``p``
    from ``r``), or writes at an index that does not depend on the particle
    (``d_x[0]``: the copies' loop writes it too). A property no pass or
    stage writes is never stale.

    Returns None when a group runs Python the plan does not see (``pre``,
    ``post``, ``condition``, ``reduce``, ``py_initialize``): that may write
    anything, and the update must then carry every property.
    """
    if any(_opaque(gp, objects) for gp in groups):
        return None
    out: dict[str, set[str]] = {}
    passes: list[Pass] = []

    def visit(gp: GroupPlan) -> None:
        if gp.children:
            for child in gp.children:
                visit(child)
            return
        passes.extend(gp.passes)

    for gp in groups:
        visit(gp)
    # What a copy computes differently from its original: the coordinates and
    # bookkeeping properties, and (to a fixed point) what a real=False
    # particle pass computes from those on the copies (r from x, then p from
    # r: p differs on a periodic copy too, and a pass reading it before p is
    # computed again would read it stale).
    differs: dict[str, set[str]] = {}
    changed = True
    while changed:
        changed = False
        for p in passes:
            if p.real or p.kind == "neighbours":
                continue
            if p.copy_reads & (_SHIFTED | differs.get(p.dest, set())) or \
                    any(getattr(c.func, "constant_writes", ()) for c in p.all_calls()):
                mine = differs.setdefault(p.dest, set())
                if not p.writes <= mine:
                    mine.update(p.writes)
                    changed = True
    for p in passes:
        if p.real or p.kind == "neighbours":
            out.setdefault(p.dest, set()).update(p.writes)
    for dest, props in differs.items():
        out.setdefault(dest, set()).update(props)
    for stage in stages.values():
        for p in stage:
            out.setdefault(p.dest, set()).update(p.writes)
    return out


def build_plan(particles: Sequence[ParticleArray], groups: Sequence[Group], kernel: Any,
               dim: int, steppers: Mapping[str, Any] | None = None,
               stages: Sequence[str] = (), add_properties: bool = False,
               symmetric: bool = True) -> ModulePlan:
    """Check equations against the arrays and describe the loops to generate.

    Parameters
    ----------
    particles
        The particle arrays.
    groups
        The groups of equations, in run order.
    kernel
        A kernel instance (``psph.base.kernels``).
    dim
        Number of space dimensions.
    steppers
        Array name -> integrator stepper, whose ``stages`` methods become
        particle passes.
    stages
        Names of the stepper methods to compile (``initialize``, ``stage1``...).
    add_properties
        Add missing properties (as zero doubles) instead of raising.
    symmetric
        Evaluate the pairs of a destination array with itself once per pair
        where the equations have ``loop_pair`` (see :class:`SourceLoop`);
        False always uses ``loop`` from each particle's side.
    """
    b = _Builder(particles, kernel, dim, add_properties, symmetric)
    b.note_missing(groups, steppers or {}, stages)
    kernel_functions = b.translate_kernel()
    gplans = [b.group_plan(i, g) for i, g in enumerate(groups)]
    stage_passes = b.stage_plan(steppers or {}, stages)
    refreshes = refresh_schedule(gplans)
    return ModulePlan(dim=dim, kernel=kernel, array_names=list(b.arrays), props=b.props,
                      constants=b.constants, objects=b.objects, structs=b.structs,
                      functions=b.functions, kernel_functions=kernel_functions,
                      passes=b.passes, helper_functions=b.helper_functions, groups=gplans,
                      stages=stage_passes,
                      source_arrays=b.source_arrays, refreshes=refreshes,
                      overlaps=overlap_schedule(gplans, refreshes),
                      copy_properties=_copy_properties(b.passes, b.arrays),
                      written=_written(b.passes, b.arrays),
                      stale_at_update=stale_at_update(gplans, stage_passes, b.objects),
                      neighbour_writes=list(b.neighbour_writes))
