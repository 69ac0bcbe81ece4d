"""Refuse an equation whose neighbour loop reads what the same loop writes.

A group runs each destination array in three passes (``initialize``, the
neighbour loop, ``post_loop``), each over every particle. Inside the
neighbour loop the particles are visited one after another, so a property
that one equation of the loop writes (``d_rho[d_idx] += ...``) and that an
equation of the same loop reads from the neighbours of the same array
(``s_rho[s_idx]``) is, for each neighbour, its new value, a half-made sum or
its old value, according to the order of the particles; on MPI ranks the
halo copies keep the old value. The result then depends on the order of the
particles and on the rank count, and a sum reset in ``initialize`` is read as
zero (a division by it gives NaN at the first step).

That is an equation in the wrong group: the writer belongs in an earlier
group, which completes over every particle before the next begins. It is
refused when the plan is built, naming both equations, their files and lines
and the property. (A particle's own sum read part-way, ``d_rho[d_idx]`` in
another equation of the loop, grows in the same order whichever way the
loop is walked and stays allowed.)
"""

from __future__ import annotations

import ast
from typing import TYPE_CHECKING, Any, Sequence

from .translator import CodeGenerationError, method_source

if TYPE_CHECKING:  # the plan imports this module
    from .plan import Call, Pass

__all__ = ["check_neighbour_pass", "value_reads"]


def _where(obj: Any, method: str) -> str:
    name = f"{obj.__class__.__name__}.{method}"
    try:
        _, filename, first = method_source(getattr(obj, method))
    except (CodeGenerationError, AttributeError):
        return name
    return f"{name} ({filename}, line {first})"


def value_reads(obj: Any, method: str) -> set[str]:
    """The array arguments (``d_x``, ``s_m``) that ``obj.method`` reads as
    values: every use but as the array of an assignment's or an augmented
    assignment's target (``d_au[d_idx] += ...`` adds to the sum, it does not
    read it). An array passed to a function counts as read."""
    try:
        node, _, _ = method_source(getattr(obj, method))
    except CodeGenerationError:
        return set()
    targets: set[int] = set()
    for sub in ast.walk(node):
        if isinstance(sub, (ast.Assign, ast.AugAssign)):
            for t in (sub.targets if isinstance(sub, ast.Assign) else [sub.target]):
                if isinstance(t, ast.Subscript) and isinstance(t.value, ast.Name):
                    targets.add(id(t.value))
    return {sub.id for sub in ast.walk(node)
            if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Load)
            and id(sub) not in targets and sub.id[:2] in ("d_", "s_")
            and sub.id not in ("d_idx", "s_idx")}


def check_neighbour_pass(p: "Pass", objects: Sequence[Any]) -> None:
    """Raise :class:`CodeGenerationError` when a method of the neighbour pass
    ``p`` reads from the neighbours in ``p.dest`` a property that a method of
    the same pass writes (see the module's docstring). ``objects``: the
    plan's equations, by the calls' ``obj_index``."""
    if p.kind != "neighbours":
        return
    writers: dict[str, list[Call]] = {}
    for c in p.all_calls():
        for w in sorted(c.func.written):
            if w.startswith("d_"):
                writers.setdefault(w[2:], []).append(c)
    for sl in p.sources:
        if sl.source != p.dest:
            continue
        for r in sl.loop_all + sl.calls:
            reads = value_reads(objects[r.obj_index], r.method)
            for prop in sorted(a[2:] for a in reads if a.startswith("s_")):
                if prop in writers:
                    _refuse(p, objects, r, writers[prop][0], prop)


def _refuse(p: "Pass", objects: Sequence[Any], r: "Call", w: "Call", prop: str) -> None:
    reader, writer = objects[r.obj_index], objects[w.obj_index]
    group = p.label.rsplit(" ", 1)[0] if p.label else "a group"
    read = (f"{group}: {_where(reader, r.method)} reads s_{prop}, the neighbours' "
            f"{prop!r} of array {p.dest!r}, while")
    if r.obj_index == w.obj_index:
        raise CodeGenerationError(
            f"{read} it writes {prop!r} of {p.dest!r} itself in the same loop over the "
            "particles and their neighbours: each neighbour's value read is its old or "
            "its new one according to the order of the particles (and the halo copies on "
            "MPI ranks keep the old one); write into another property and copy it to "
            f"{prop!r} in post_loop or in a later Group")
    raise CodeGenerationError(
        f"{read} {_where(writer, w.method)} writes {prop!r} of {p.dest!r} in the same loop "
        "over the particles and their neighbours: the value read depends on the order of "
        "the particles and on the number of MPI ranks (some neighbours are updated, some "
        "half-way, some not yet, and the halo copies on MPI ranks not at all). Put "
        f"{type(writer).__name__} in a Group before the one of {type(reader).__name__}: "
        "each Group completes over every particle before the next begins")
