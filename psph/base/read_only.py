"""Callbacks declared to only read the particles, and that declaration kept.

A run's pre-step, post-step and post-stage callbacks are Python the compiled
plan cannot see: one that writes a property makes the MPI copies of that
property stale, so a run with an undeclared callback refreshes every halo
property at every domain update. Most callbacks only read (history
recorders, probes, gauges, progress), and can say so::

    from psph.base.read_only import reads_only, writes_only

    class MyScene(Scene):
        @reads_only
        def record(self, solver):
            self.history.append((solver.t, float(np.max(self.particles[0].u))))

        @writes_only(fluid=["x_prev"])   # reads all, writes only this
        def post_step(self, solver):
            fluid = self.particles[0]
            fluid.x_prev[:] = fluid.x

The declaration is enforced (:func:`call_declared`): during the call every
property and constant array of every particle array is read-only (numpy's
``writeable`` flag, cleared and set again in one compiled loop: about a
microsecond a call), so a write raises :class:`CallbackWriteError` naming the
callback, the array and the property (and the line); a change of the arrays'
structure (particles added, removed or reordered, a property added) is
refused after the call. The flags are restored whatever the callback raises.
A view of a property taken *before* the call keeps its own flag and is not
caught: take the views in the callback.
"""

from __future__ import annotations

import ast
import linecache
import os
from types import FrameType, TracebackType
from typing import Any, Callable, Iterable, Mapping, Sequence, TypeVar

import numpy as np

from ._freeze import changed, freeze, thaw

F = TypeVar("F", bound=Callable[..., Any])

#: the attribute a declared callback carries: array name -> the properties it
#: writes (empty: it only reads)
WRITES_ATTR = "psph_writes"
#: the older marker of psph's own read-only callbacks (same as ``reads_only``)
READS_ONLY_ATTR = "psph_reads_only"

#: psph's and numpy's own files (a write found in them is reported at the
#: caller's line)
_PSPH_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
_NUMPY_DIR = os.path.dirname(os.path.abspath(np.__file__)) + os.sep

#: ndarray methods that write into the array they are called on
_IN_PLACE_METHODS = frozenset({"fill", "sort", "put", "itemset", "partition", "resize",
                               "setfield", "byteswap", "__setitem__", "__iadd__"})


class CallbackWriteError(RuntimeError):
    """A callback declared to only read the particles (or to write only some
    properties) wrote others, or changed the arrays' structure."""


def _declare(fn: F, writes: Mapping[str, frozenset[str]]) -> F:
    try:
        setattr(fn, WRITES_ATTR, writes)
        return fn
    except (AttributeError, TypeError):  # a bound method, a builtin: wrap it
        def declared(*args: Any, **kwargs: Any) -> Any:
            return fn(*args, **kwargs)
        declared.__name__ = getattr(fn, "__name__", "callback")
        declared.__qualname__ = getattr(fn, "__qualname__", declared.__name__)
        declared.__wrapped__ = fn  # type: ignore[attr-defined]
        setattr(declared, WRITES_ATTR, writes)
        return declared  # type: ignore[return-value]


def reads_only(fn: F) -> F:
    """Declare that the callback ``fn`` only reads the particles (a history
    recorder, a probe, a gauge): under MPI the run then keeps refreshing only
    what its steps can leave stale on the copies. Enforced: a write to any
    particle property or constant during the call raises
    :class:`CallbackWriteError`. The callback may keep state of its own and
    run collective reductions."""
    return _declare(fn, {})


def writes_only(writes: Mapping[str, Iterable[str]] | None = None,
                **by_array: Iterable[str]) -> Callable[[F], F]:
    """Declare that a callback writes only these properties or constants
    (array name -> names, as a mapping or keywords:
    ``@writes_only(fluid=["x_rec"])``) and only reads the rest. Those
    properties are then refreshed on the MPI copies at every domain update
    (constants are each rank's own); writing any other, or changing the
    arrays' structure, raises :class:`CallbackWriteError`."""
    merged: dict[str, frozenset[str]] = {}
    for name, props in list((writes or {}).items()) + list(by_array.items()):
        if isinstance(props, str):
            props = [props]
        merged[name] = merged.get(name, frozenset()) | frozenset(props)

    def decorate(fn: F) -> F:
        return _declare(fn, merged)
    return decorate


def declared_writes(cb: Any) -> Mapping[str, frozenset[str]] | None:
    """What callback ``cb`` declares it writes (array -> properties or
    constants; empty:
    it only reads), or None when it declares nothing (it may write anything)."""
    writes = getattr(cb, WRITES_ATTR, None)
    if writes is not None:
        return writes
    if getattr(cb, READS_ONLY_ATTR, False):
        return {}
    return None


def union_of_writes(callbacks: Iterable[Any]) -> dict[str, set[str]] | None:
    """The properties ``callbacks`` declare they write, per array, together;
    None if any of them declares nothing."""
    out: dict[str, set[str]] = {}
    for cb in callbacks:
        writes = declared_writes(cb)
        if writes is None:
            return None
        for name, props in writes.items():
            out.setdefault(name, set()).update(props)
    return out


def run_callbacks(callbacks: Sequence[Any], particles: list, *args: Any) -> None:
    """Call each of ``callbacks`` with ``args``; those that declare what they
    write through :func:`call_declared` (held to it)."""
    for cb in callbacks:
        writes = declared_writes(cb)
        if writes is None:
            cb(*args)
        else:
            call_declared(cb, particles, writes, *args)


def call_declared(cb: Any, particles: list, writes: Mapping[str, frozenset[str]],
                  *args: Any) -> Any:
    """``cb(*args)`` with every property and constant of ``particles`` but
    the ``writes`` read-only, restored afterwards whatever happens; a write
    into them, or a change of the arrays' structure, raises
    :class:`CallbackWriteError`."""
    frozen, states = freeze(particles, dict(writes) if writes else {})
    which = -1
    try:
        result = cb(*args)
    except ValueError as exc:
        if "read-only" not in str(exc):
            raise
        raise CallbackWriteError(_write_message(cb, writes, particles, exc)) from exc
    finally:
        thaw(frozen)
        which = changed(particles, states)
        if which >= 0:
            _thaw_new_views(particles, frozen)
    if which >= 0:
        raise CallbackWriteError(
            f"psph: the callback {_callback_name(cb)} is {_declaration(writes)}, but it "
            f"changed particle array {particles[which].name!r}: particles added, removed "
            "or reordered, or a property or constant added or removed. Do that in a "
            "callback without the declaration (the run then refreshes every property of "
            "the MPI copies at each domain update), or before the run")
    return result


def _thaw_new_views(particles: list, frozen: list) -> None:
    """Make writable the arrays a refused change of structure left in
    ``particles`` as views of the frozen ones (a shrunk property is a new
    view of its old storage, read-only like the array it was cut from)."""
    for pa in particles:
        d = pa.__dict__
        for arrays in (d["properties"], d["constants"], d["_spare"], d["_views"]):
            for arr in arrays.values():
                if isinstance(arr, np.ndarray) and not arr.flags.writeable and \
                        any(np.may_share_memory(arr, f) for f in frozen):
                    arr.flags.writeable = True


# -- naming what was written ----------------------------------------------------------
def _callback_name(cb: Any) -> str:
    fn = getattr(cb, "__func__", cb)
    name = getattr(fn, "__qualname__", None) or getattr(fn, "__name__", None) or repr(cb)
    code = getattr(getattr(fn, "__wrapped__", fn), "__code__", None)
    where = f" ({code.co_filename}:{code.co_firstlineno})" if code is not None else ""
    return f"{name}{where}"


def _declaration(writes: Mapping[str, frozenset[str]]) -> str:
    if not writes:
        return "declared to only read the particles (@reads_only)"
    said = "; ".join(f"{a}: {', '.join(sorted(p))}" for a, p in sorted(writes.items()))
    return f"declared to write only {said} (@writes_only)"


def _write_message(cb: Any, writes: Mapping[str, frozenset[str]], particles: list,
                   exc: BaseException) -> str:
    found, where = _what_was_written(exc.__traceback__, particles)
    if found:
        what = " or ".join(f"{kind} {prop!r} of particle array {arr!r}"
                           for arr, prop, kind in found)
        advice = ", ".join(f"{arr}=[{prop!r}]" for arr, prop, _kind in found)
        fix = f"declare what it writes with @writes_only({advice}), or "
    else:
        what = "a particle array (numpy said: " + str(exc) + ")"
        fix = "declare what it writes with @writes_only, or "
    return (f"psph: the callback {_callback_name(cb)} is {_declaration(writes)}, but it "
            f"wrote to {what}{where}. The particles are read-only during such a call: "
            f"{fix}remove the declaration (the run then refreshes every property of the "
            "MPI copies at each domain update)")


def _what_was_written(tb: TracebackType | None, particles: list
                      ) -> tuple[list[tuple[str, str, str]], str]:
    """The (array, property, kind) the failing statement wrote, looked for
    from the innermost frame of ``tb`` outwards, and where (file:line: source)."""
    frames: list[tuple[FrameType, int, int]] = []
    while tb is not None:
        frames.append((tb.tb_frame, tb.tb_lineno, tb.tb_lasti))
        tb = tb.tb_next
    frames = frames[1:]  # the first is call_declared's own
    # where: the innermost line of the caller's code (not psph's or numpy's)
    where = ""
    for frame, lineno, _lasti in reversed(frames):
        fname = frame.f_code.co_filename
        if where and (fname.startswith(_PSPH_DIR) or fname.startswith(_NUMPY_DIR)):
            continue
        line = linecache.getline(fname, lineno).strip()
        where = f" at {fname}:{lineno} ({line})"
        if not (fname.startswith(_PSPH_DIR) or fname.startswith(_NUMPY_DIR)):
            break
    for frame, lineno, lasti in reversed(frames):
        line = linecache.getline(frame.f_code.co_filename, lineno).strip()
        for expr in _written_expressions(frame, lineno, lasti, line):
            try:
                value = eval(compile(expr, "<psph>", "eval"), frame.f_globals, frame.f_locals)
            except Exception:
                continue
            found = _particle_arrays_in(value, particles)
            if found:
                return found, where
    return [], where


def _written_expressions(frame: FrameType, lineno: int, lasti: int,
                         line: str) -> list[ast.Expression]:
    """Expressions a statement may have been writing into when it failed:
    the failing instruction's own source span first (Python 3.11+), then the
    line's assignment targets, ``out=`` arguments and in-place methods'
    arrays; only those free of calls (other than ``.get``), to be safe to
    evaluate again."""
    texts: list[tuple[str, str]] = []
    positions = getattr(frame.f_code, "co_positions", None)
    if positions is not None:
        try:
            pos = list(positions())[lasti // 2]
            if pos[0] == pos[1] == lineno and pos[2] is not None and pos[3] is not None:
                full = linecache.getline(frame.f_code.co_filename, lineno)
                texts.append((full.encode()[pos[2]:pos[3]].decode(errors="replace"), "eval"))
        except (IndexError, ValueError, TypeError):
            pass
    texts.append((line, "exec"))
    out: list[ast.Expression] = []
    for text, mode in texts:
        try:
            tree = ast.parse(text, mode=mode)
        except SyntaxError:
            continue
        for node in _targets(tree):
            if _safe(node):
                out.append(ast.fix_missing_locations(ast.Expression(_as_load(node))))
    return out


def _targets(tree: ast.AST) -> list[ast.expr]:
    nodes: list[ast.expr] = []
    if isinstance(tree, ast.Expression):
        body = tree.body
        nodes.append(body.value if isinstance(body, ast.Subscript) else body)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign):
            nodes.extend(t.value if isinstance(t, ast.Subscript) else t for t in node.targets)
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            t = node.target
            nodes.append(t.value if isinstance(t, ast.Subscript) else t)
        elif isinstance(node, ast.Call):
            nodes.extend(k.value for k in node.keywords if k.arg == "out")
            func = node.func
            if isinstance(func, ast.Attribute) and func.attr in _IN_PLACE_METHODS:
                nodes.append(func.value)
    return nodes


#: what an expression evaluated again may hold: names, attributes, indices
_SAFE_NODES: tuple[type, ...] = (ast.Name, ast.Attribute, ast.Subscript, ast.Constant,
                                 ast.Slice, ast.Tuple, ast.Load, ast.Store, ast.UnaryOp,
                                 ast.USub, ast.keyword) + \
    ((ast.Index,) if hasattr(ast, "Index") else ())


def _safe(node: ast.AST) -> bool:
    for sub in ast.walk(node):
        if isinstance(sub, ast.Call):
            if not (isinstance(sub.func, ast.Attribute) and sub.func.attr == "get"):
                return False
        elif not isinstance(sub, _SAFE_NODES):
            return False
    return True


class _Load(ast.NodeTransformer):
    def generic_visit(self, node: ast.AST) -> ast.AST:
        if hasattr(node, "ctx"):
            node.ctx = ast.Load()
        return super().generic_visit(node)


def _as_load(node: ast.expr) -> ast.expr:
    import copy
    return _Load().visit(copy.deepcopy(node))


def _particle_arrays_in(value: Any, particles: list) -> list[tuple[str, str, str]]:
    values = value if isinstance(value, tuple) else (value,)
    found = []
    for v in values:
        if not isinstance(v, np.ndarray):
            continue
        for pa in particles:
            for kind, arrays in (("property", pa.properties), ("constant", pa.constants)):
                for name, arr in arrays.items():
                    if isinstance(arr, np.ndarray) and np.may_share_memory(v, arr):
                        found.append((pa.name, name, kind))
    return found
