"""The import graph of psph: no package imports one above it.

The layers, bottom up (docs/design.md draws them)::

    base  <-  lang  <-  codegen  <-  sph
    base  <-  parallel
    solver (sph, parallel, codegen, lang, base)  <-  tools

Every ``import`` in every module counts, also those inside functions, with
one named exception (:data:`EXCEPTIONS`). Only :mod:`psph.parallel` imports
mpi4py; :mod:`psph.codegen` never imports mpi4py or h5py.
"""

import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "psph")

#: package -> the psph packages it may import (besides itself and psph's
#: top-level ``__init__``, which holds only the version)
ALLOWED = {
    "base": set(),
    "lang": {"base"},
    "codegen": {"base", "lang"},
    "sph": {"base", "lang", "codegen"},
    "parallel": {"base"},
    "solver": {"base", "lang", "codegen", "sph", "parallel"},
    "tools": {"base", "lang", "codegen", "sph", "parallel", "solver"},
    # the helper modules ported PySPH examples import (geometry, data)
    "examples": {"base", "lang", "codegen", "sph", "parallel", "solver", "tools"},
}


#: (module, import) -> why it may go upwards. Each must stay inside a
#: function (never at module level, so importing the lower package never
#: loads the upper one).
EXCEPTIONS = {
    ("sph/scheme.py", "psph.solver.solver"):
        "PySPH's API: Scheme.configure_solver() makes the Solver a scheme runs with",
    ("sph/wc/shift.py", "psph.solver.tools"):
        "PySPH's path: pysph.sph.wc.shift.ShiftPositions is a solver tool (psph.solver.tools)",
    ("solver/tools.py", "psph.tools.interpolator"):
        "PySPH's path: pysph.solver.tools.SimpleRemesher interpolates with tools.interpolator",
}


def modules():
    for dirpath, _, files in os.walk(ROOT):
        for f in sorted(files):
            if f.endswith((".py", ".pyx")):
                yield os.path.join(dirpath, f)


def package_of(path):
    rel = os.path.relpath(path, ROOT).split(os.sep)
    return rel[0] if len(rel) > 1 else None


def imported(path, top_level_only=False):
    """(line, absolute module name) of every import in ``path`` (only those
    at module level with ``top_level_only``)."""
    rel = os.path.relpath(path, os.path.dirname(ROOT)).replace(os.sep, ".")
    parts = rel.rsplit(".", 1)[0].split(".")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    else:
        parts = parts[:-1]  # the module's package
    with open(path) as fh:
        src = fh.read()
    if path.endswith(".pyx"):
        # Cython: only its Python-level import lines matter here.
        src = "\n".join(line for line in src.splitlines()
                        if line.startswith(("import ", "from ")) and "cimport" not in line)
    tree = ast.parse(src)
    for node in (tree.body if top_level_only else ast.walk(tree)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[:len(parts) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            yield node.lineno, name


def test_the_walk_sees_every_package():
    assert {package_of(p) for p in modules()} - {None} == set(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_package_imports_one_above_it(package):
    bad = []
    for path in modules():
        if package_of(path) != package:
            continue
        for line, name in imported(path):
            parts = name.split(".")
            if parts[0] != "psph" or len(parts) == 1:
                continue
            target = parts[1]
            if target != package and target not in ALLOWED[package] and \
                    (os.path.relpath(path, ROOT), name) not in EXCEPTIONS:
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_exceptions_import_inside_functions_only():
    for (module, name), why in EXCEPTIONS.items():
        path = os.path.join(ROOT, module)
        assert name in {n for _, n in imported(path)}, f"{module}: exception no longer needed"
        assert name not in {n for _, n in imported(path, top_level_only=True)}, \
            f"{module} imports {name} at module level ({why})"


def test_mpi4py_and_h5py_stay_behind_their_walls():
    bad = []
    for path in modules():
        pkg = package_of(path)
        for line, name in imported(path):
            top = name.split(".")[0]
            if top == "mpi4py" and pkg != "parallel":
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports mpi4py")
            if top == "h5py" and pkg in ("base", "lang", "codegen", "sph", "parallel"):
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports h5py")
    assert not bad, "\n".join(bad)


def test_relative_imports_are_resolved():
    # psph/codegen/plan.py imports ..lang.equation: seen as psph.lang.equation
    names = {name for _, name in imported(os.path.join(ROOT, "codegen", "plan.py"))}
    assert "psph.lang.equation" in names and "psph.codegen.translator" in names
