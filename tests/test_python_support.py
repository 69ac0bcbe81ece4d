"""psph declares Python >= 3.9 (pyproject.toml) and CI runs one newer Python:
constructs of later Pythons are looked for in the source here, so that CI
catches them too.

Each check is one a real slip needed: a module-level ``Sequence[str] | None``
alias (evaluated at import: TypeError on 3.9), ``code.co_lines`` (3.10) and
``code.replace(co_qualname=...)`` (3.11). The whole suite on the other
Pythons is run by ``PSPH_PYTHON=... bash scripts/test.sh`` (README).
"""

from __future__ import annotations

import ast
import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OLDEST = (3, 9)

#: Attributes of builtin objects (``code.co_lines``) and builtins that came
#: after 3.9, with the version that brought them (a use guarded by
#: ``hasattr(obj, "name")`` in the same file is allowed).
LATER_ATTRIBUTES = {
    "co_lines": "3.10", "co_positions": "3.11", "co_qualname": "3.11",
    "co_exceptiontable": "3.11", "bit_count": "3.10", "orig_argv": "3.10",
    "add_note": "3.11", "aiter": "3.10", "anext": "3.10", "ExceptionGroup": "3.11",
    "BaseExceptionGroup": "3.11", "EncodingWarning": "3.10",
}
#: Names of standard modules that came after 3.9: (module, name) -> version,
#: found as ``module.name`` and ``from module import name``; a module alone
#: as (module, "").
LATER_MODULE_NAMES = {
    ("tomllib", ""): "3.11", ("itertools", "pairwise"): "3.10",
    ("itertools", "batched"): "3.12", ("inspect", "get_annotations"): "3.10",
    ("hashlib", "file_digest"): "3.11", ("math", "cbrt"): "3.11", ("math", "exp2"): "3.11",
    ("datetime", "UTC"): "3.11", ("enum", "StrEnum"): "3.11",
    ("asyncio", "TaskGroup"): "3.11", ("contextlib", "chdir"): "3.11",
    ("logging", "getLevelNamesMapping"): "3.11", ("os", "process_cpu_count"): "3.13",
    ("sys", "orig_argv"): "3.10", ("operator", "call"): "3.11",
    **{("typing", name): version for name, version in (
        ("TypeAlias", "3.10"), ("ParamSpec", "3.10"), ("TypeGuard", "3.10"),
        ("Concatenate", "3.10"), ("Self", "3.11"), ("LiteralString", "3.11"),
        ("Never", "3.11"), ("assert_never", "3.11"), ("reveal_type", "3.11"),
        ("dataclass_transform", "3.11"), ("TypeVarTuple", "3.11"), ("Unpack", "3.11"),
        ("Required", "3.11"), ("NotRequired", "3.11"), ("override", "3.12"))},
}
#: Keyword arguments that came after 3.9: name -> (the call's name, version).
LATER_KEYWORDS = {"strict": ("zip", "3.10"), "slots": ("dataclass", "3.10"),
                  "kw_only": ("dataclass", "3.10"), "key": ("bisect", "3.10")}
#: The builtin and typing names whose ``A | B`` builds a type (3.10).
TYPE_NAMES = {"int", "float", "str", "bytes", "bool", "complex", "list", "dict", "tuple",
              "set", "frozenset", "type", "object", "Any", "Sequence", "Mapping",
              "Iterable", "Iterator", "Callable", "Optional", "Union", "Literal"}


def python_files():
    for top in ("psph", "tests", "examples", "scripts"):
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, top)):
            dirnames[:] = [d for d in dirnames if d not in ("__pycache__", "build")]
            for name in sorted(filenames):
                if name.endswith(".py"):
                    yield os.path.relpath(os.path.join(dirpath, name), ROOT)


FILES = sorted(python_files())


def is_type(node: ast.AST) -> bool:
    """Whether ``node`` spells a type (``int``, ``None``, ``list[str]``,
    ``np.ndarray``, ``A | B`` of those) rather than a value."""
    if isinstance(node, ast.Constant):
        return node.value is None
    if isinstance(node, ast.Name):
        return node.id in TYPE_NAMES
    if isinstance(node, ast.Subscript):
        return is_type(node.value)
    if isinstance(node, ast.Attribute):
        return node.attr in TYPE_NAMES or node.attr == "ndarray"
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr):
        return is_type(node.left) or is_type(node.right)
    return False


def annotation_nodes(tree: ast.AST) -> tuple[set[int], set[int]]:
    """The ids of every node inside an annotation: those Python evaluates
    (of a function's arguments and return, of a module's or a class's
    variables; not under ``from __future__ import annotations``), and those
    it never evaluates (of a function's local variables)."""
    evaluated: set[int] = set()
    local: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            anns = [x.annotation for x in a.posonlyargs + a.args + a.kwonlyargs
                    + [a.vararg, a.kwarg] if x is not None] + [node.returns]
            for ann in anns:
                if ann is not None:
                    evaluated.update(id(sub) for sub in ast.walk(ann))
            for sub in ast.walk(node):
                if isinstance(sub, ast.AnnAssign):
                    local.update(id(x) for x in ast.walk(sub.annotation))
        elif isinstance(node, ast.AnnAssign):
            evaluated.update(id(sub) for sub in ast.walk(node.annotation))
    return evaluated - local, local


def later_constructs(path: str, root: str = ROOT) -> list[str]:
    """What in the file ``path`` (under ``root``) needs a Python later than
    3.9, one line each."""
    with open(os.path.join(root, path)) as fh:
        src = fh.read()
    found = []
    try:
        tree = ast.parse(src, filename=path, feature_version=OLDEST)
    except SyntaxError as exc:
        return [f"{path}:{exc.lineno}: syntax of a later Python: {exc.msg}"]
    future = "from __future__ import annotations" in src
    evaluated, local = annotation_nodes(tree)
    guarded = set(re.findall(r"hasattr\([^,]+,\s*['\"](\w+)['\"]\)", src))
    modules = {a.asname or a.name: a.name for node in ast.walk(tree)
               if isinstance(node, ast.Import) for a in node.names}
    inner: set[int] = set()  # the inner ``|`` of ``A | B | C``: said once
    for node in ast.walk(tree):
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr) and \
                is_type(node.left) and is_type(node.right) and id(node) not in local \
                and id(node) not in inner:
            inner.update(id(sub) for sub in ast.walk(node))
            if id(node) not in evaluated:
                found.append(f"{path}:{line}: 'A | B' of types outside an annotation "
                             "(evaluated at run time; typing.Union/Optional on 3.9)")
            elif not future:
                found.append(f"{path}:{line}: 'A | B' in an annotation without "
                             "'from __future__ import annotations'")
        later = None
        if isinstance(node, ast.Attribute):
            module = modules.get(node.value.id, "") if isinstance(node.value, ast.Name) \
                else ""
            later = LATER_MODULE_NAMES.get((module, node.attr)) or \
                (LATER_ATTRIBUTES.get(node.attr) if node.attr not in guarded else None)
            name = f"{module}.{node.attr}" if (module, node.attr) in LATER_MODULE_NAMES \
                else node.attr
        elif isinstance(node, ast.Name) and node.id in LATER_ATTRIBUTES:
            later, name = LATER_ATTRIBUTES[node.id], node.id
        elif isinstance(node, ast.keyword) and node.arg in LATER_ATTRIBUTES:
            later, name = LATER_ATTRIBUTES[node.arg], node.arg
        elif isinstance(node, ast.ImportFrom):
            for a in node.names:
                if (node.module, a.name) in LATER_MODULE_NAMES:
                    found.append(f"{path}:{line}: {node.module}.{a.name} is Python "
                                 f"{LATER_MODULE_NAMES[(node.module, a.name)]}'s")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if (a.name, "") in LATER_MODULE_NAMES:
                    found.append(f"{path}:{line}: {a.name} is Python "
                                 f"{LATER_MODULE_NAMES[(a.name, '')]}'s")
        if later:
            found.append(f"{path}:{line}: {name} is Python {later}'s")
        if isinstance(node, ast.Call):
            func = node.func
            called = func.id if isinstance(func, ast.Name) else \
                func.attr if isinstance(func, ast.Attribute) else ""
            for kw in node.keywords:
                if kw.arg in LATER_KEYWORDS and re.fullmatch(
                        LATER_KEYWORDS[kw.arg][0] + r"\w*", called):
                    found.append(f"{path}:{line}: {called}({kw.arg}=...) is Python "
                                 f"{LATER_KEYWORDS[kw.arg][1]}'s")
    return found


def test_the_declared_oldest_python_is_the_one_checked():
    with open(os.path.join(ROOT, "pyproject.toml")) as fh:
        declared = re.search(r'requires-python\s*=\s*">=\s*([0-9.]+)"', fh.read())
    assert declared and tuple(int(k) for k in declared[1].split(".")) == OLDEST


@pytest.mark.parametrize("path", FILES)
def test_no_construct_of_a_later_python(path):
    assert later_constructs(path) == []


def test_the_checks_find_each_construct(tmp_path):
    # each slip that reached main once, and the other kinds of construct
    bad = tmp_path / "x.py"
    bad.write_text(
        "from typing import Sequence\n"
        "Sources = Sequence[str] | str | None\n"
        "def f(code, xs, ys):\n"
        "    a = [line for _, _, line in code.co_lines()]\n"
        "    code = code.replace(co_qualname='x')\n"
        "    return isinstance(xs, int | float), list(zip(xs, ys, strict=True))\n"
        "import hashlib, itertools as it\n"
        "from typing import Self\n"
        "digest = hashlib.file_digest, it.pairwise\n"
        "def g(x: int | None) -> None:\n"
        "    match x:\n"
        "        case 1:\n"
        "            pass\n")
    (syntax,) = later_constructs("x.py", str(tmp_path))
    # (Python 3.10+ names the feature; 3.9's own parser knows no match)
    assert re.fullmatch(r"x\.py:1[1-3]: syntax of a later Python: (Pattern matching is only "
                        r"supported in Python 3\.10 and greater|invalid syntax)", syntax)
    bad.write_text(bad.read_text().rsplit("    match", 1)[0] + "    pass\n")
    found = "\n".join(later_constructs("x.py", str(tmp_path)))
    for expected in ("x.py:2: 'A | B' of types outside an annotation",
                     "x.py:4: co_lines is Python 3.10's",
                     "x.py:5: co_qualname is Python 3.11's",
                     "x.py:6: 'A | B' of types outside an annotation",
                     "x.py:6: zip(strict=...) is Python 3.10's"):
        assert expected in found
    for expected in ("x.py:8: typing.Self is Python 3.11's",
                     "x.py:9: hashlib.file_digest is Python 3.11's",
                     "x.py:9: itertools.pairwise is Python 3.10's",
                     "x.py:10: 'A | B' in an annotation without 'from __future__"):
        assert expected in found
    # values, annotations under the future import, set unions, a local
    # variable's annotation (never evaluated), a guarded use, psph's own names
    bad.write_text("from __future__ import annotations\n"
                   "import numpy as np\n"
                   "from psph.codegen import compiler\n"
                   "digest = compiler.file_digest\n"
                   "def q(code):\n"
                   "    return code.co_qualname if hasattr(code, 'co_qualname') else ''\n"
                   "FLAGS = 1 | 2\n"
                   "PROPS = set('ab') | set('c')\n"
                   "def g(x: int | None, a: np.ndarray | None = None) -> list[str] | None:\n"
                   "    y: dict[str, int] | None = None\n"
                   "    return None\n")
    assert later_constructs("x.py", str(tmp_path)) == []
