"""The cold code of a generated module compiles at a lower optimisation level.

:func:`psph.codegen.cold_code.mark_cold_code` on Cython's C: the hot
functions (cdef functions and the Runner's pass methods) and their
prototypes keep the command line's level, everything after the first of
them drops to the cold level, and C it does not recognise is left alone.
"""

from __future__ import annotations

import re

import equations_for_tests as E
import numpy as np
import pytest

import psph.codegen.compiler as compiler
from psph.base.kernels import CubicSpline
from psph.base.utils import get_particle_array
from psph.codegen.cold_code import COLD_OPTIMIZATION, mark_cold_code
from psph.codegen.compiler import compile_source, module_name
from psph.codegen.cython_writer import write_cython
from psph.codegen.plan import build_plan
from psph.sph.equation import Group

PUSH = "#pragma GCC push_options"
POP = "#pragma GCC pop_options"

#: a stand-in for Cython's layout: the module in one #if block, prototypes,
#: one hot and two cold definitions (one with its signature on two lines)
FAKE = """\
#ifndef Py_PYTHON_H
#error no Python
#else
#include <math.h>
static CYTHON_INLINE double __pyx_f_3mod_k(double); /*proto*/
static PyObject *__pyx_pf_3mod_6Runner_2pass_0(struct R *, double, double); /* proto */
static int cold_proto(int); /*proto*/
static CYTHON_INLINE double __pyx_f_3mod_k(double __pyx_v_x) {
  #if CYTHON_SOMETHING
  double y = x;
  #endif
  return x;
}
static int __Pyx_cold(int a,
    int b) {
  return a;
}
static PyObject *__pyx_pf_3mod_6Runner_2pass_0(struct R *s, double t, double dt) {
  return NULL;
}
static int __Pyx_more_cold(void) {
  return 0;
}
#endif /* Py_PYTHON_H */"""


def levels(marked: str) -> list[tuple[str, str | None]]:
    """Each line of ``marked`` with the optimisation level in force there
    (``None``: the command line's), simulating GCC's pragma stack."""
    stack: list[str | None] = []
    level: str | None = None
    out = []
    for line in marked.split("\n"):
        if line == PUSH:
            stack.append(level)
        elif line == POP:
            level = stack.pop()
        else:
            m = re.match(r'#pragma GCC optimize \("(\w+)"\)', line)
            if m:
                level = m.group(1)
            else:
                out.append((line, level))
    assert not stack, "pushes and pops do not pair up"
    return out


def test_fake_layout_hot_code_keeps_the_command_line_level():
    marked, hot = mark_cold_code(FAKE, "O1")
    assert hot == ["__pyx_f_3mod_k", "__pyx_pf_3mod_6Runner_2pass_0"]
    lines = levels(marked)
    assert [ln for ln, _ in lines] == FAKE.split("\n")  # nothing but pragmas added
    at = dict(lines)
    for line, level in lines:
        if "__pyx_f_3mod_k" in line or "__pyx_pf_3mod_6Runner_2pass_0(" in line \
                or "double y = x" in line:
            assert level is None, line
    assert at["static int cold_proto(int); /*proto*/"] == "O1"
    assert at["static int __Pyx_cold(int a,"] == "O1"
    assert at["static int __Pyx_more_cold(void) {"] == "O1"
    # Nothing before the first hot line and nothing outside the module's block.
    assert at["#include <math.h>"] is None
    assert at["#endif /* Py_PYTHON_H */"] is None
    # Every pragma is inside the block that holds the module.
    body = marked.split("\n")
    first = body.index("#else")
    last = body.index("#endif /* Py_PYTHON_H */")
    assert all(first < i < last for i, ln in enumerate(body) if ln.startswith("#pragma GCC"))


@pytest.mark.parametrize("damage", ["no hot function", "hot code in another block",
                                    "unterminated", "twice"])
def test_unrecognised_layout_is_left_alone(damage):
    text = {
        "no hot function": FAKE.replace("__pyx_f_3mod_k", "cold_k").replace(
            "__pyx_pf_3mod_6Runner_2pass_0", "cold_p"),
        "hot code in another block": FAKE.replace(
            "static int __Pyx_more_cold(void) {",
            "#if X\nstatic int __pyx_f_3mod_q(void) {\n  return 1;\n}\n#endif\n"
            "static int __Pyx_more_cold(void) {"),
        "unterminated": FAKE[:FAKE.index("  return NULL;")],
        "twice": FAKE.replace("static int __Pyx_more_cold(void) {",
                              "static CYTHON_INLINE double __pyx_f_3mod_k(double x) {"),
    }[damage]
    assert mark_cold_code(text) is None


def arrays():
    props = dict(x=np.linspace(0, 1, 6), y=np.zeros(6), z=np.zeros(6), h=0.4, m=1.0,
                 additional_props=["sa", "sb", {"name": "cnt", "type": "int"}])
    return [get_particle_array(name="fluid", **props)]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """A generated module (equations with every construct, a pairwise pass,
    a particle pass) translated by Cython: its source and C."""
    groups = [Group(equations=[E.Everything(dest="fluid", sources=["fluid"])]),
              Group(equations=[E.PairSum(dest="fluid", sources=["fluid"])]),
              Group(equations=[E.PostOnly(dest="fluid", sources=None)])]
    plan = build_plan(arrays(), groups, CubicSpline(dim=2), 2, add_properties=True)
    src = write_cython(plan)
    d = tmp_path_factory.mktemp("cold")
    pyx = d / "psph_m_cold_test.pyx"
    pyx.write_text(src)
    compiler._cython_translate(pyx, d / "psph_m_cold_test.c")
    return src, (d / "psph_m_cold_test.c").read_text()


def test_generated_module_every_cdef_function_and_pass_is_hot(generated):
    src, c = generated
    marked = mark_cold_code(c)
    assert marked is not None
    text, hot = marked
    cdefs = set(re.findall(r"^cdef (?:inline )?[\w*]+ (\w+)\(", src, re.M))
    passes = set(re.findall(r"^    def (pass_\d+)\(", src, re.M))
    assert cdefs and passes
    short = {re.sub(r"^__pyx_f_\d+psph_m_cold_test_", "", h) for h in hot}
    short = {re.sub(r"^__pyx_pf_\d+psph_m_cold_test_\d+Runner_\d+", "", h) for h in short}
    assert short == cdefs | passes
    lines = levels(text)
    assert [ln for ln, _ in lines] == c.split("\n")
    hot_lines = [(ln, lv) for ln, lv in lines
                 if any(re.search(rf"\b{h}\(", ln) for h in hot) and ln.startswith("static")]
    assert len(hot_lines) >= len(hot)  # every definition, and the prototypes
    assert all(lv is None for _, lv in hot_lines)
    # After the first hot line, the Runner's Python wrappers, the module's
    # set-up and Cython's runtime support are cold (before it: a few small
    # static inline helpers of Cython's, compiled only where used).
    first = next(i for i, (ln, _) in enumerate(lines) if (ln, None) in hot_lines)
    cold_defs = [(ln, lv) for ln, lv in lines[first:] if ln.startswith("static")
                 and ln.endswith("{") and not any(f"{h}(" in ln for h in hot)]
    assert len(cold_defs) > 50
    assert all(lv == COLD_OPTIMIZATION for _, lv in cold_defs)
    init = [lv for ln, lv in lines if ln.startswith("static") and "__pyx_pymod_exec_" in ln]
    assert init and all(lv == COLD_OPTIMIZATION for lv in init)


@pytest.fixture
def compiled_c(tmp_path, monkeypatch):
    """A private cache, and the list of the C files gcc is given (their text)."""
    monkeypatch.setenv("PSPH_CACHE_DIR", str(tmp_path))
    seen: list[str] = []
    real_run = compiler._run

    def spy_run(cmd, what, pyx):
        seen.append(next(open(a).read() for a in cmd if a.endswith(".c")))
        return real_run(cmd, what, pyx)

    monkeypatch.setattr(compiler, "_run", spy_run)
    return seen


def test_build_compiles_the_marked_c_and_the_key_names_the_scheme(compiled_c, monkeypatch):
    src = ("# cold code test\ncdef double twice(double x) noexcept nogil:\n"
           "    return 2.0 * x\ndef answer(double x):\n    return twice(x)\n")
    mod, info = compile_source(src)
    assert info.compiled and mod.answer(3.5) == 7.0
    assert len(compiled_c) == 1
    assert f'#pragma GCC optimize ("{COLD_OPTIMIZATION}")' in compiled_c[0]
    # The cache key changes with the way cold code is compiled.
    before = module_name(src, False)
    monkeypatch.setattr(compiler, "BUILD_SCHEME", compiler.BUILD_SCHEME + "-other")
    assert module_name(src, False) != before


def test_unrecognised_c_is_compiled_as_it_is(compiled_c, monkeypatch):
    monkeypatch.setattr(compiler, "mark_cold_code", lambda c: None)
    src = "# cold code test, unmarked\ndef answer():\n    return 5\n"
    assert compile_source(src)[0].answer() == 5
    assert len(compiled_c) == 1 and "#pragma GCC optimize" not in compiled_c[0]
