"""Stage 1 of the lowering: a Python method -> a C-level Cython function.

:func:`translate_function` reads the source of an equation, stepper or kernel
method, checks that it uses only what the equation language allows, infers
the C type of its local variables and writes a ``cdef inline ... noexcept
nogil`` Cython function. Everything it cannot translate is a
:class:`CodeGenerationError` naming the class, the method, the file line and
the construct.

The language
------------
* arithmetic, comparisons, ``and/or/not``, ``a if c else b``, with Python's
  meaning: ``/`` of two integers is true division, ``//`` and ``%`` round
  towards minus infinity (``-7 % 3 == 2``, also for floats), ``i ** 2`` of an
  integer is an integer; ``x ** n`` for small literal ``n`` is multiplied out;
* ``if/elif/else``, ``while``, ``for i in range(...)`` (1 to 3 arguments, any
  step), ``break``, ``continue``, ``pass``, ``return``;
* indexing of array arguments and declared matrices (``m[i][j]`` or
  ``m[i, j]``);
* every function of ``math.h`` (plain or as ``math.f``), ``abs``, ``min``,
  ``max``, ``int``, ``float``; the ``M_*`` constants and ``pi``, ``inf``,
  ``nan``;
* ``declare('int')``, ``declare('long', 2)``, ``declare('matrix((3,3))')``,
  ``declare('cPoint')`` and other C types; undeclared locals are doubles unless
  every value assigned to them is an integer;
* ``self.<attr>`` numeric attributes and, in kernels, ``self.<method>(...)``;
* calls to the helper functions an equation, stepper or kernel lists in
  ``_get_helpers_()`` (plain functions in the same language; the type of
  each argument comes from its default: a list is an array, ``double*`` or
  ``long*``, an int a ``long``, anything else or none a ``double``; see
  :func:`helper_arg_types`);
* module-level numeric constants of the method's module.
"""

from __future__ import annotations

import ast
import inspect
import linecache
import math
import textwrap
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

#: Functions of ``math.h`` that equations may call.
MATH_FUNCTIONS = {
    "acos", "asin", "atan", "atan2", "cos", "sin", "tan", "cosh", "sinh", "tanh",
    "acosh", "asinh", "atanh", "exp", "exp2", "expm1", "frexp", "ldexp", "log",
    "log10", "log1p", "log2", "logb", "modf", "pow", "sqrt", "cbrt", "hypot", "ceil",
    "fabs", "floor", "fmod", "erf", "erfc", "tgamma", "lgamma", "round", "trunc",
    "fmin", "fmax", "fdim", "fma", "copysign", "nextafter", "remainder",
    "isnan", "isinf", "isfinite", "signbit",
}
#: Number of arguments of the math functions that take other than one.
MATH_ARITY = {
    "atan2": 2, "pow": 2, "hypot": 2, "fmod": 2, "fmin": 2, "fmax": 2, "fdim": 2,
    "copysign": 2, "nextafter": 2, "remainder": 2, "ldexp": 2, "frexp": 2, "modf": 2,
    "fma": 3,
}
#: Python builtins with a C meaning.
BUILTINS = {"abs", "min", "max", "int", "float"}
#: Names of ``math.h`` constants (and Python's math aliases for them).
MATH_CONSTANTS = {
    "M_E", "M_LOG2E", "M_LOG10E", "M_LN2", "M_LN10", "M_PI", "M_PI_2", "M_PI_4",
    "M_1_PI", "M_2_PI", "M_2_SQRTPI", "M_SQRT2", "M_SQRT1_2", "INFINITY", "NAN",
}
PY_MATH_ALIASES = {"pi": "M_PI", "e": "M_E", "inf": "INFINITY", "nan": "NAN", "tau": "(2*M_PI)"}

#: C types ``declare`` accepts for scalars.
SCALAR_TYPES = {
    "double", "float", "int", "long", "unsigned int", "unsigned long", "long long",
    "unsigned long long", "short", "unsigned short", "char", "unsigned char", "bint",
    "size_t",
}
INT_TYPES = SCALAR_TYPES - {"double", "float"}

#: Names that would clash with Cython's own words.
RESERVED = {
    "cdef", "cpdef", "ctypedef", "struct", "union", "enum", "cimport", "extern",
    "inline", "public", "readonly", "nogil", "gil", "char", "int", "long", "double",
    "float", "short", "unsigned", "signed", "const", "void", "NULL", "sizeof",
    "typeof", "new", "include", "DEF", "IF", "ELIF", "ELSE", "noexcept", "api", "by",
    "self_",
}

_BINOPS = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
    ast.Mod: "%", ast.Pow: "**", ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^",
    ast.LShift: "<<", ast.RShift: ">>",
}
_CMPOPS = {
    ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">",
    ast.GtE: ">=",
}
_UNARY = {ast.USub: "-", ast.UAdd: "+", ast.Not: "not ", ast.Invert: "~"}
#: Names the translated code calls or declares on its own.
_EMITTED = {"sqrt", "pow", "fabs", "fmin", "fmax", "fmod", "floor", "copysign",
            "cPoint", "declare", "range", "INFINITY", "NAN"}
#: Prefixes of the temporaries the translator declares.
_TEMP_PREFIXES = ("_tmp", "_rng")


class CodeGenerationError(Exception):
    """Source that psph cannot translate or inputs it cannot bind."""


def _is_number(v: Any) -> bool:
    """True for Python and NumPy booleans, integers and floats."""
    return isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating))


def _is_integer(v: Any) -> bool:
    return isinstance(v, (bool, int, np.bool_, np.integer))


def c_number(v: Any) -> str:
    """The Cython literal of a number (booleans as 0/1, inf and nan by name)."""
    if _is_integer(v):
        return str(int(v))
    f = float(v)
    if math.isinf(f):
        return "INFINITY" if f > 0 else "(-INFINITY)"
    if math.isnan(f):
        return "NAN"
    return repr(f)


@dataclass
class LocalVar:
    """A local variable of a translated function."""

    name: str
    ctype: str = "double"
    shape: tuple[int, ...] = ()
    declared: bool = False

    def declaration(self) -> str:
        dims = "".join(f"[{n}]" for n in self.shape)
        return f"cdef {self.ctype} {self.name}{dims}"


@dataclass
class TranslatedFunction:
    """A translated method: its C name, typed arguments and Cython body."""

    name: str
    args: list[tuple[str, str]]
    return_type: str
    body: list[str]
    locals: dict[str, LocalVar]
    self_attrs: set[str] = field(default_factory=set)
    #: assignments to ``d_<prop>`` / ``s_<prop>`` arrays in the body (also
    #: through the helper functions it passes them to)
    written: set[str] = field(default_factory=set)
    #: positions (in the method's own argument list) of the array arguments
    #: it writes, directly or through helpers: what a call to it writes
    written_args: set[int] = field(default_factory=set)
    origin: str = ""
    #: helper functions the body calls (Python's ``//`` and ``%``), name -> source
    helpers: dict[str, str] = field(default_factory=dict)
    #: writes to ``d_<prop>`` / ``s_<prop>`` arrays at an index that does not
    #: depend on the particle (``d_x[0]``, also through a helper): (array
    #: argument, what is written as text, file, line), see
    #: :func:`constant_index_writes`
    constant_writes: list[tuple[str, str, str, int]] = field(default_factory=list)
    #: as a helper: its writes through its parameters (see
    #: :func:`helper_index_writes`)
    index_writes: list[tuple[int, frozenset[int]]] = field(default_factory=list)
    #: writes to ``s_<prop>`` arrays (a neighbour's property), direct or
    #: through a helper: (array argument, what is written, file, line)
    neighbour_writes: list[tuple[str, str, str, int]] = field(default_factory=list)

    @property
    def arg_names(self) -> list[str]:
        return [a for a, _ in self.args]

    def source(self) -> str:
        """The Cython source of the function."""
        sig = ", ".join(f"{t} {n}" for n, t in self.args)
        lines = [f"# {self.origin}" if self.origin else ""]
        for helper in self.helpers.values():
            lines += helper.splitlines()
        lines.append(f"cdef inline {self.return_type} {self.name}({sig}) noexcept nogil:")
        lines += ["    " + v.declaration() for v in self.locals.values()]
        lines += ["    " + line for line in self.body] or ["    pass"]
        return "\n".join(line for line in lines if line != "") + "\n"


# Python's floor division and modulo (the result of ``%`` has the sign of the
# divisor; ``//`` rounds towards minus infinity), as C helpers. The module is
# compiled with cdivision, so C's truncating ``%`` is corrected here; written so
# that they are also right without cdivision. Floats follow CPython's
# float_divmod (so that e.g. ``1.0 // 0.1 == 9.0`` as in Python).
_HELPERS = {
    "imod": """\
cdef inline long {name}(long a, long b) noexcept nogil:
    cdef long m = a % b
    if m != 0 and ((m < 0) != (b < 0)):
        m += b
    return m""",
    "idiv": """\
cdef inline long {name}(long a, long b) noexcept nogil:
    cdef long m = a % b
    if m != 0 and ((m < 0) != (b < 0)):
        m += b
    return (a - m) // b""",
    "fmod": """\
cdef inline double {name}(double a, double b) noexcept nogil:
    cdef double m = fmod(a, b)
    if m != 0.0:
        if (b < 0.0) != (m < 0.0):
            m += b
    else:
        m = copysign(0.0, b)
    return m""",
    "fdiv": """\
cdef inline double {name}(double a, double b) noexcept nogil:
    cdef double m = fmod(a, b)
    cdef double d = (a - m) / b
    cdef double f
    if m != 0.0 and (b < 0.0) != (m < 0.0):
        d -= 1.0
    if d != 0.0:
        f = floor(d)
        if d - f > 0.5:
            f += 1.0
    else:
        f = copysign(0.0, a / b)
    return f""",
}


def _number_literal(node: ast.AST) -> int | float | None:
    """The value of a numeric literal, with its sign (``3``, ``-1``, ``0.5``)."""
    sign = 1
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        sign = -1 if isinstance(node.op, ast.USub) else 1
        node = node.operand
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and \
            not isinstance(node.value, bool):
        return sign * node.value
    return None


def _int_literal(node: ast.AST) -> int | None:
    """The value of an integer literal (``3``, ``-1``), else None."""
    v = _number_literal(node)
    return v if isinstance(v, int) else None


#: file name -> (its text's hash, first line -> last line of each function in it)
_FUNCTION_SPANS: dict[str, tuple[int, dict[int, int]]] = {}


def _function_spans(filename: str, lines: list[str]) -> dict[int, int]:
    """First line (its first decorator's, else its ``def``) -> last line, of
    every function in a file, from one parse of the whole file."""
    text = "".join(lines)
    key = hash(text)
    cached = _FUNCTION_SPANS.get(filename)
    if cached is not None and cached[0] == key:
        return cached[1]
    spans: dict[int, int] = {}
    try:
        tree = ast.parse(text, filename)
    except (SyntaxError, ValueError):
        tree = ast.Module(body=[], type_ignores=[])
    # Statements only (a function is a statement): a walk of every
    # expression node of a file would cost more than the lookup saves.
    todo: list[ast.AST] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno:
            start = node.decorator_list[0].lineno if node.decorator_list else node.lineno
            spans[start] = node.end_lineno
        for block_name in ("body", "orelse", "finalbody", "handlers"):
            block = getattr(node, block_name, None)
            if isinstance(block, list):
                todo.extend(block)
    _FUNCTION_SPANS[filename] = (key, spans)
    return spans


def _source_lines(func: Callable) -> tuple[list[str], str, int]:
    """The lines of a function's source, its file and its first line: what
    ``inspect.getsourcelines`` gives, found from one parse per file instead of
    tokenizing the file up to the function at each call (most of the time a
    cached start spends on the equations)."""
    code = getattr(getattr(func, "__func__", func), "__code__", None)
    if code is not None:
        filename = code.co_filename
        lines = linecache.getlines(filename)
        first = code.co_firstlineno
        last = _function_spans(filename, lines).get(first) if lines else None
        if last is not None:
            return lines[first - 1:last], filename, first
    lines, first = inspect.getsourcelines(func)
    return lines, inspect.getsourcefile(func) or "<unknown>", first


def method_source(func: Callable) -> tuple[ast.FunctionDef, str, int]:
    """Parse a function or method: its AST, its file and its first line."""
    try:
        lines, filename, first = _source_lines(func)
    except (OSError, TypeError) as exc:
        raise CodeGenerationError(
            f"{getattr(func, '__qualname__', func)}: cannot read its source ({exc}); "
            "equations must be defined in a file"
        ) from None
    tree = ast.parse(textwrap.dedent("".join(lines)))
    node = tree.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise CodeGenerationError(f"{func.__qualname__}: not a plain function")
    return node, filename, first


class _Translator:
    def __init__(self, func: Callable, cname: str, arg_types: dict[str, str],
                 owner: str, self_mode: str, self_constants: dict[str, Any],
                 self_methods: dict[str, str], self_param_types: dict[str, str],
                 kernel_methods: dict[str, str], functions: dict[str, str],
                 local_args: dict[str, str], function_types: dict[str, str],
                 function_writes: dict[str, set[int]]):
        self.func = func
        self.cname = cname
        self.arg_types = arg_types
        self.owner = owner
        self.self_mode = self_mode  # 'struct' (equations), 'const' (kernels), 'none'
        self.self_constants = self_constants
        self.self_methods = self_methods
        self.self_param_types = self_param_types
        self.kernel_methods = kernel_methods
        #: helper functions callable by name -> generated name
        self.functions = functions
        #: their return types (``long`` or ``double``), for type inference
        self.function_types = function_types
        #: and the positions of the array arguments each writes
        self.function_writes = function_writes
        #: and their writes through their parameters (see helper_index_writes)
        self.function_index_writes: dict[str, HelperIndexWrites] = {}
        #: array arguments the body writes (directly or through helpers)
        self.assigned: set[str] = set()
        #: parameters of the method that are locals of the generated function
        #: (``s_idx`` of ``loop_all``, which the method assigns) -> C type
        self.local_args = local_args
        self.node, self.filename, self.first_line = method_source(func)
        self.method = self.node.name
        self.globals = getattr(func, "__globals__", {})
        self.locals: dict[str, LocalVar] = {}
        self.args: list[tuple[str, str]] = []
        self.self_attrs: set[str] = set()
        self.written: set[str] = set()
        self.returns_value = False
        #: the types of the values returned (``long`` or ``double``)
        self.return_types: set[str] = set()
        self.helpers: dict[str, str] = {}

    # -- errors ----------------------------------------------------------------
    def error(self, node: ast.AST | None, what: str) -> CodeGenerationError:
        line = self.first_line + getattr(node, "lineno", 1) - 1
        return CodeGenerationError(
            f"{self.owner}.{self.method} ({self.filename}, line {line}): {what}"
        )

    # -- set-up ------------------------------------------------------------------
    def collect_args(self) -> None:
        a = self.node.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.posonlyargs:
            raise self.error(self.node, "*args, **kwargs and keyword-only arguments are "
                             "not supported")
        params = list(a.args)
        if params and params[0].arg == "self":
            params = params[1:]
        for p in params:
            if p.arg in self.local_args:
                self.locals[p.arg] = LocalVar(p.arg, self.local_args[p.arg], declared=True)
                continue
            if p.arg not in self.arg_types:
                raise self.error(p, f"unknown argument {p.arg!r}")
            self.args.append((p.arg, self.arg_types[p.arg]))

    def collect_locals(self) -> None:
        argset = {n for n, _ in self.args}
        assigned: dict[str, list[ast.AST]] = {}
        #: the first statement that binds each local, for error messages
        where: dict[str, ast.AST] = {}
        loopvars: dict[str, ast.For] = {}

        def bound(name: str, node: ast.AST) -> None:
            if name not in where or node.lineno < where[name].lineno:  # type: ignore
                where[name] = node

        # One walk of the method finds the bindings and the names it calls
        # (walking an AST is most of what translating a method costs).
        called: set[str] = set()
        for node in ast.walk(self.node):
            if isinstance(node, ast.Call):
                if isinstance(node.func, ast.Name):
                    called.add(node.func.id)
                elif isinstance(node.func, ast.Attribute):
                    called.add(node.func.attr)
            elif isinstance(node, ast.Assign):
                if self._is_declare(node.value):
                    self._declare(node)
                    continue
                for tgt in node.targets:
                    self._collect_target(tgt, node.value, assigned, argset)
                    for n in ast.walk(tgt):
                        if isinstance(n, ast.Name):
                            bound(n.id, node)
            elif isinstance(node, ast.AugAssign):
                if isinstance(node.target, ast.Name):
                    if node.target.id in argset:
                        raise self.error(node, f"assignment to the argument "
                                         f"{node.target.id!r}; write to an element "
                                         f"({node.target.id}[...]) or use a local variable")
                    bound(node.target.id, node)
                    assigned.setdefault(node.target.id, []).append(
                        ast.BinOp(left=ast.Name(id=node.target.id, ctx=ast.Load()),
                                  op=node.op, right=node.value))
            elif isinstance(node, ast.AnnAssign):
                raise self.error(node, "annotated assignments are not supported; use "
                                 "declare()")
            elif isinstance(node, ast.For):
                if not isinstance(node.target, ast.Name):
                    raise self.error(node, "for-loop targets must be a single name")
                if node.target.id not in loopvars or \
                        node.lineno < loopvars[node.target.id].lineno:
                    loopvars[node.target.id] = node
        for var, loop in loopvars.items():
            if var in argset:
                raise self.error(loop, f"the loop variable {var!r} is an argument")
            self._check_name_ok(var, loop, called)
            if var not in self.locals:
                self.locals[var] = LocalVar(var, "long")
        for var in assigned:
            self._check_name_ok(var, where.get(var, self.node), called)
        # Infer: a local is integer when every value assigned to it is.
        inferred = {v: "long" for v in assigned if v not in self.locals}
        for var, ctype in inferred.items():
            self.locals[var] = LocalVar(var, ctype)
        changed = True
        while changed:
            changed = False
            for var in inferred:
                if self.locals[var].ctype == "double":
                    continue
                if any(self.expr_type(v) == "double" for v in assigned[var]):
                    self.locals[var].ctype = "double"
                    changed = True

    def _check_name_ok(self, name: str, node: ast.AST,
                       called: set[str] | None = None) -> None:
        if name in RESERVED:
            raise self.error(node, f"the name {name!r} is reserved in Cython; "
                             "rename the variable")
        # A local must not hide what the generated code refers to: math
        # constants, the functions the method calls and those the translator
        # itself emits (sqrt, pow, fabs... for **, abs, min, max).
        hidden = MATH_CONSTANTS | BUILTINS | _EMITTED | set(PY_MATH_ALIASES.values())
        if name in hidden or (name in MATH_FUNCTIONS and name in (called or set())) or \
                name.startswith(_TEMP_PREFIXES):
            raise self.error(node, f"the local variable {name!r} would hide a name the "
                             "compiled code uses; rename the variable")

    def _collect_target(self, tgt: ast.AST, value: ast.AST,
                        assigned: dict[str, list[ast.AST]], argset: set[str]) -> None:
        if isinstance(tgt, ast.Name):
            if tgt.id in argset:
                raise self.error(tgt, f"assignment to the argument {tgt.id!r}; write to "
                                 f"an element ({tgt.id}[...]) or use a local variable")
            if tgt.id not in self.locals or not self.locals[tgt.id].declared:
                assigned.setdefault(tgt.id, []).append(value)
        elif isinstance(tgt, (ast.Tuple, ast.List)):
            if isinstance(value, (ast.Tuple, ast.List)) and len(value.elts) == len(tgt.elts):
                for t, v in zip(tgt.elts, value.elts):
                    self._collect_target(t, v, assigned, argset)
            else:
                raise self.error(tgt, "tuple assignment needs a tuple of the same length "
                                 "on the right")

    @staticmethod
    def _is_declare(value: ast.AST) -> bool:
        return isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and \
            value.func.id == "declare"

    def _declare(self, node: ast.Assign) -> None:
        call = node.value
        assert isinstance(call, ast.Call)
        if not call.args or not isinstance(call.args[0], ast.Constant) or \
                not isinstance(call.args[0].value, str):
            raise self.error(node, "declare() needs a type name string")
        ctype = " ".join(call.args[0].value.split())
        num = 1
        if len(call.args) > 1:
            if not isinstance(call.args[1], ast.Constant) or \
                    not isinstance(call.args[1].value, int):
                raise self.error(node, "declare(type, n) needs an integer n")
            num = call.args[1].value
        if len(node.targets) != 1:
            raise self.error(node, "declare() with chained assignment")
        tgt = node.targets[0]
        targets = [tgt] if isinstance(tgt, ast.Name) else \
            list(tgt.elts) if isinstance(tgt, (ast.Tuple, ast.List)) else []
        names = [n for n in targets if isinstance(n, ast.Name)]
        if not names or len(names) != len(targets) or \
                (num == 1 and len(names) != 1) or (num > 1 and len(names) != num):
            raise self.error(node, f"declare({ctype!r}, {num}) must be assigned to "
                             f"{num} name(s)")
        if ctype.startswith("matrix"):
            try:
                shape = ast.literal_eval(ctype[len("matrix"):])
            except (ValueError, SyntaxError):
                raise self.error(node, f"bad matrix shape in declare({ctype!r})") from None
            shape = (shape,) if isinstance(shape, int) else tuple(shape)
            if not shape or not all(isinstance(s, int) and s > 0 for s in shape):
                raise self.error(node, f"bad matrix shape in declare({ctype!r})")
            base, dims = "double", shape
        elif ctype == "cPoint":
            base, dims = "cPoint", ()
        elif ctype in SCALAR_TYPES:
            base, dims = ctype, ()
        else:
            raise self.error(node, f"declare() of unknown type {ctype!r}")
        for n in names:
            self._check_name_ok(n.id, node)
            if n.id in self.locals and self.locals[n.id].declared:
                raise self.error(node, f"{n.id!r} declared twice")
            self.locals[n.id] = LocalVar(n.id, base, dims, declared=True)

    # -- expression typing ----------------------------------------------------
    def expr_type(self, node: ast.AST) -> str:
        """'long' for integer-valued expressions, 'double' otherwise."""
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or isinstance(node.value, int):
                return "long"
            return "double"
        if isinstance(node, ast.Name):
            if node.id in self.locals:
                v = self.locals[node.id]
                return "long" if v.ctype in INT_TYPES and not v.shape else "double"
            if node.id in self.arg_types:
                t = self.arg_types[node.id]
                return "long" if t in INT_TYPES else "double"
            g = self.globals.get(node.id)
            if _is_integer(g):
                return "long"
            return "double"
        if isinstance(node, ast.Subscript):
            base = node.value
            while isinstance(base, ast.Subscript):
                base = base.value
            if isinstance(base, ast.Name):
                at = self.arg_types.get(base.id)
                if at is not None and at.endswith("*"):
                    return "long" if at[:-1].strip() in INT_TYPES else "double"
                if base.id in self.locals:
                    return "long" if self.locals[base.id].ctype in INT_TYPES else "double"
            return "double"
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Pow):
                # int ** non-negative int literal is an int, as in Python.
                e = _int_literal(node.right)
                if e is not None and e >= 0 and self.expr_type(node.left) == "long":
                    return "long"
                return "double"
            if isinstance(node.op, ast.Div):
                return "double"
            lt, rt = self.expr_type(node.left), self.expr_type(node.right)
            return "long" if lt == rt == "long" else "double"
        if isinstance(node, ast.UnaryOp):
            return "long" if isinstance(node.op, ast.Not) else self.expr_type(node.operand)
        if isinstance(node, (ast.Compare, ast.BoolOp)):
            return "long"
        if isinstance(node, ast.IfExp):
            a, b = self.expr_type(node.body), self.expr_type(node.orelse)
            return "long" if a == b == "long" else "double"
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id == "int":
                return "long"
            if node.func.id in ("abs", "min", "max"):
                ts = {self.expr_type(a) for a in node.args}
                return "long" if ts == {"long"} else "double"
            if node.func.id in ("isnan", "isinf", "isfinite", "signbit"):
                return "long"
            if node.func.id in self.functions:
                return self.function_types.get(node.func.id, "double")
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and \
                node.value.id == "self":
            const = self.self_constants.get(node.attr)
            if _is_integer(const):
                return "long"
            if self.self_param_types.get(node.attr) in INT_TYPES:
                return "long"
        return "double"

    # -- expressions ---------------------------------------------------------------
    def expr(self, node: ast.AST) -> str:
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, (bool, int, float)):
                return c_number(v)
            raise self.error(node, f"the constant {v!r} is not a number")
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.Attribute):
            return self.attribute(node)
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        if isinstance(node, ast.BinOp):
            op = _BINOPS.get(type(node.op))
            if op is None:
                raise self.error(node, f"the operator {type(node.op).__name__} is not "
                                 "supported")
            left, right = self.expr(node.left), self.expr(node.right)
            if op == "**":
                return self.power(node, left, right)
            if op in ("//", "%"):
                ints = self.expr_type(node.left) == self.expr_type(node.right) == "long"
                kind = ("i" if ints else "f") + ("div" if op == "//" else "mod")
                return f"{self.helper(kind)}({left}, {right})"
            if op == "/" and self.expr_type(node.left) == "long" and \
                    self.expr_type(node.right) == "long":
                # Python's true division, also for two integers.
                return f"(<double>{left} / {right})"
            return f"({left} {op} {right})"
        if isinstance(node, ast.UnaryOp):
            op = _UNARY[type(node.op)]
            return f"({op}{self.expr(node.operand)})"
        if isinstance(node, ast.BoolOp):
            op = " and " if isinstance(node.op, ast.And) else " or "
            return "(" + op.join(self.expr(v) for v in node.values) + ")"
        if isinstance(node, ast.Compare):
            parts = [self.expr(node.left)]
            for cmp, comp in zip(node.ops, node.comparators):
                c = _CMPOPS.get(type(cmp))
                if c is None:
                    raise self.error(node, f"the comparison {type(cmp).__name__} is not "
                                     "supported")
                parts += [c, self.expr(comp)]
            return "(" + " ".join(parts) + ")"
        if isinstance(node, ast.IfExp):
            return (f"({self.expr(node.body)} if {self.expr(node.test)} else "
                    f"{self.expr(node.orelse)})")
        if isinstance(node, ast.Call):
            return self.call(node)
        kind = type(node).__name__
        raise self.error(node, f"{kind} expressions are not supported in compiled methods")

    def helper(self, kind: str) -> str:
        """The name of the helper function ``kind`` (added on first use)."""
        name = f"{self.cname}__{kind}"
        self.helpers.setdefault(name, _HELPERS[kind].format(name=name))
        return name

    def power(self, node: ast.BinOp, left: str, right: str) -> str:
        integer = self.expr_type(node) == "long"
        v = _number_literal(node.right)
        if v is not None:
            if v == 0:
                return "1" if integer else "1.0"
            if v == int(v) and 1 <= v <= 4:
                return "(" + " * ".join([left] * int(v)) + ")"
            if v == 0.5:
                return f"sqrt({left})"
            if v == int(v) and -4 <= v <= -1:
                return "(1.0 / (" + " * ".join([left] * int(-v)) + "))"
        if integer:
            return f"(<long>pow({left}, {right}))"
        return f"pow({left}, {right})"

    def name(self, node: ast.Name) -> str:
        n = node.id
        if n in self.locals or n in self.arg_types:
            if n in self.arg_types and n not in dict(self.args):
                raise self.error(node, f"{n!r} is used but not an argument of the method")
            return n
        if n in MATH_CONSTANTS:
            return n
        if n in PY_MATH_ALIASES:
            return PY_MATH_ALIASES[n]
        if n in ("True", "False"):
            return "1" if n == "True" else "0"
        g = self.globals.get(n, None)
        if _is_number(g):
            return c_number(g)
        raise self.error(node, f"unknown name {n!r} (not an argument, a local variable, "
                         "a math constant or a numeric module constant)")

    def attribute(self, node: ast.Attribute) -> str:
        base = node.value
        if isinstance(base, ast.Name) and base.id == "self":
            return self.self_attribute(node)
        if isinstance(base, ast.Name) and base.id == "math":
            if node.attr in PY_MATH_ALIASES:
                return PY_MATH_ALIASES[node.attr]
            raise self.error(node, f"math.{node.attr} is not a supported constant")
        if isinstance(base, ast.Name) and base.id in self.locals and \
                self.locals[base.id].ctype == "cPoint" and node.attr in ("x", "y", "z"):
            return f"{base.id}.{node.attr}"
        raise self.error(node, f"attribute access {ast.unparse(node)!r} is not supported")

    def self_attribute(self, node: ast.Attribute) -> str:
        attr = node.attr
        if self.self_mode == "const":
            if attr not in self.self_constants:
                raise self.error(node, f"self.{attr} is not a numeric attribute")
            return c_number(self.self_constants[attr])
        if self.self_mode == "struct":
            if attr not in self.self_param_types:
                raise self.error(node, f"self.{attr} is not a numeric attribute of the "
                                 "instance (set it in __init__ to a number or a list of "
                                 "numbers)")
            self.self_attrs.add(attr)
            return f"self_.{attr}"
        raise self.error(node, "self is not available here")

    def subscript(self, node: ast.Subscript, store: bool = False) -> str:
        # Flatten m[i][j] and m[i, j] into the base and its list of indices.
        index_nodes: list[ast.AST] = []
        base: ast.AST = node
        while isinstance(base, ast.Subscript):
            idx = base.slice
            if isinstance(idx, ast.Slice):
                raise self.error(node, "slices are not supported")
            index_nodes[:0] = list(idx.elts) if isinstance(idx, ast.Tuple) else [idx]
            base = base.value
        indices = [self.index(e) for e in index_nodes]
        what = ast.unparse(node)
        if isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name) and \
                base.value.id == "self":
            b = self.self_attribute(base)
        elif isinstance(base, ast.Name):
            b = self.expr(base)
            ndim = self.index_dims(base.id)
            if ndim == 0:
                raise self.error(node, f"{what!r}: {base.id!r} is a scalar and cannot be "
                                 "indexed")
            if len(indices) > ndim or (store and len(indices) != ndim):
                raise self.error(node, f"{what!r}: {base.id!r} has {ndim} "
                                 f"dimension{'s' if ndim > 1 else ''}, indexed with "
                                 f"{len(indices)}")
        else:
            raise self.error(node, f"{what!r}: only array arguments, declared matrices "
                             "and list attributes of self can be indexed")
        return b + "".join(f"[{i}]" for i in indices)

    def index_dims(self, name: str) -> int:
        """How many indices ``name`` takes: 1 for an array argument, the rank of a
        declared matrix, 0 for a scalar."""
        if name in self.locals:
            return len(self.locals[name].shape)
        t = self.arg_types.get(name, "")
        return 1 if t.endswith("*") else 0

    def index(self, node: ast.AST) -> str:
        if isinstance(node, ast.Slice):
            raise self.error(node, "slices are not supported")
        text = self.expr(node)
        if self.expr_type(node) != "long":
            raise self.error(node, f"the index {ast.unparse(node)!r} is not an integer "
                             "(declare it, e.g. i = declare('int'), or use int(...))")
        return text

    def call(self, node: ast.Call) -> str:
        if node.keywords:
            raise self.error(node, "keyword arguments in calls are not supported")
        f = node.func
        if any(isinstance(a, ast.Starred) for a in node.args):
            raise self.error(node, "*args in calls are not supported")
        if isinstance(f, ast.Name) and f.id == "declare":
            raise self.error(node, "declare() must be assigned directly to a variable")
        args = [self.expr(a) for a in node.args]
        if isinstance(f, ast.Name):
            n = f.id
            if n in ("int", "float", "abs") and len(args) != 1:
                raise self.error(node, f"{n}() takes exactly one argument in compiled "
                                 "methods")
            if n == "int":
                return f"(<long>({args[0]}))"
            if n == "float":
                return f"(<double>({args[0]}))"
            if n in ("min", "max", "abs"):
                if n == "abs" and self.expr_type(node.args[0]) == "double":
                    return f"fabs({args[0]})"
                if n != "abs" and len(args) < 2:
                    raise self.error(node, f"{n}() needs two or more numbers")
                if n != "abs":
                    # Nest so that every call has two arguments of the same type.
                    out = args[0]
                    for a in args[1:]:
                        fn = "fmax" if n == "max" else "fmin"
                        if self.expr_type(node) == "long":
                            out = f"({out} if {out} {'>' if n == 'max' else '<'} {a} else {a})"
                        else:
                            out = f"{fn}({out}, {a})"
                    return out
                return f"abs({args[0]})"
            if n in self.functions:
                # What the helper writes through its array arguments, the
                # method writes: the plan's analysis of writes sees it.
                for k in self.function_writes.get(n, ()):
                    passed = node.args[k] if k < len(node.args) else None
                    if isinstance(passed, ast.Name):
                        self.note_written(passed.id)
                return f"{self.functions[n]}({', '.join(args)})"
            if n in MATH_FUNCTIONS:
                return self.math_call(node, n, args)
            if callable(self.globals.get(n)):
                raise self.error(node, f"call to the function {n!r}, which is not a helper: "
                                 f"list it in the class's _get_helpers_() (return "
                                 f"[{n}, ...]) to compile it")
            raise self.error(node, f"call to unknown function {n!r}")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            if f.value.id == "math" and f.attr in MATH_FUNCTIONS:
                return self.math_call(node, f.attr, args)
            if f.value.id == "self" and f.attr in self.self_methods:
                return f"{self.self_methods[f.attr]}({', '.join(args)})"
            if f.value.id == "SPH_KERNEL" and "SPH_KERNEL" in dict(self.args) and \
                    f.attr in self.kernel_methods:
                return f"{self.kernel_methods[f.attr]}({', '.join(args)})"
        raise self.error(node, f"call to {ast.unparse(f)!r} is not supported")

    def math_call(self, node: ast.Call, fname: str, args: list[str]) -> str:
        n = MATH_ARITY.get(fname, 1)
        if len(args) != n:
            raise self.error(node, f"{fname}() takes {n} argument{'s' if n > 1 else ''} "
                             f"in compiled methods (C's math.h), got {len(args)}")
        return f"{fname}({', '.join(args)})"

    # -- statements ---------------------------------------------------------------
    def body(self, stmts: list[ast.stmt], indent: int = 0) -> list[str]:
        out: list[str] = []
        pad = "    " * indent
        for st in stmts:
            if isinstance(st, ast.Expr):
                if isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                    continue  # docstring or comment string
                if not isinstance(st.value, ast.Call):
                    raise self.error(st, "an expression statement that is not a call")
                out.append(pad + self.expr(st.value))
            elif isinstance(st, ast.Assign):
                if self._is_declare(st.value):
                    continue
                value = st.value
                for tgt in st.targets:
                    out += [pad + line for line in self.assign(tgt, value)]
            elif isinstance(st, ast.AugAssign):
                op = _BINOPS.get(type(st.op))
                if op is None or op in ("**", "//", "%"):
                    rhs = ast.copy_location(
                        ast.BinOp(left=st.target, op=st.op, right=st.value), st)
                    out.append(f"{pad}{self.target(st.target)} = {self.expr(rhs)}")
                else:
                    out.append(f"{pad}{self.target(st.target)} {op}= {self.expr(st.value)}")
            elif isinstance(st, ast.If):
                out.append(f"{pad}if {self.expr(st.test)}:")
                out += self.body(st.body, indent + 1) or [pad + "    pass"]
                orelse = st.orelse
                while len(orelse) == 1 and isinstance(orelse[0], ast.If):
                    out.append(f"{pad}elif {self.expr(orelse[0].test)}:")
                    out += self.body(orelse[0].body, indent + 1) or [pad + "    pass"]
                    orelse = orelse[0].orelse
                if orelse:
                    out.append(f"{pad}else:")
                    out += self.body(orelse, indent + 1) or [pad + "    pass"]
            elif isinstance(st, ast.While):
                if st.orelse:
                    raise self.error(st, "while ... else is not supported")
                out.append(f"{pad}while {self.expr(st.test)}:")
                out += self.body(st.body, indent + 1) or [pad + "    pass"]
            elif isinstance(st, ast.For):
                out += self.for_loop(st, indent)
            elif isinstance(st, ast.Break):
                out.append(pad + "break")
            elif isinstance(st, ast.Continue):
                out.append(pad + "continue")
            elif isinstance(st, ast.Pass):
                out.append(pad + "pass")
            elif isinstance(st, ast.Return):
                if st.value is None:
                    out.append(pad + "return")
                else:
                    self.returns_value = True
                    self.return_types.add(self.expr_type(st.value))
                    out.append(f"{pad}return {self.expr(st.value)}")
            else:
                kind = type(st).__name__
                raise self.error(st, f"{kind} statements are not supported in compiled "
                                 "methods")
        return out

    def assign(self, tgt: ast.AST, value: ast.AST) -> list[str]:
        if isinstance(tgt, (ast.Tuple, ast.List)):
            assert isinstance(value, (ast.Tuple, ast.List))  # checked in collect_locals
            vals = value.elts
            temps = []
            lines = []
            for k, (t, v) in enumerate(zip(tgt.elts, vals)):
                tmp = f"_tmp{k}_{tgt.lineno}"
                ctype = "long" if self.expr_type(v) == "long" else "double"
                self.locals.setdefault(tmp, LocalVar(tmp, ctype))
                lines.append(f"{tmp} = {self.expr(v)}")
                temps.append((t, tmp))
            lines += [f"{self.target(t)} = {tmp}" for t, tmp in temps]
            return lines
        return [f"{self.target(tgt)} = {self.expr(value)}"]

    def target(self, tgt: ast.AST) -> str:
        if isinstance(tgt, ast.Name):
            if tgt.id not in self.locals:
                raise self.error(tgt, f"assignment to {tgt.id!r}")
            if self.locals[tgt.id].shape:
                raise self.error(tgt, f"assignment to the whole matrix {tgt.id!r}; assign "
                                 "its elements")
            return tgt.id
        if isinstance(tgt, ast.Subscript):
            base = tgt.value
            while isinstance(base, ast.Subscript):
                base = base.value
            if isinstance(base, ast.Name):
                self.note_written(base.id)
            if isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name) and \
                    base.value.id == "self":
                raise self.error(tgt, f"assignment to {ast.unparse(tgt)}: compiled methods "
                                 "cannot change the equation's parameters")
            return self.subscript(tgt, store=True)
        if isinstance(tgt, ast.Attribute):
            if isinstance(tgt.value, ast.Name) and tgt.value.id == "self":
                raise self.error(tgt, f"assignment to self.{tgt.attr}: compiled methods "
                                 "cannot change the equation's parameters")
            return self.attribute(tgt)
        raise self.error(tgt, f"cannot assign to {ast.unparse(tgt)!r}")

    def note_written(self, name: str) -> None:
        """Record that the array argument ``name`` (if it is one) is written."""
        if self.arg_types.get(name, "").endswith("*"):
            self.assigned.add(name)
            if name[:2] in ("d_", "s_"):
                self.written.add(name)

    def for_loop(self, st: ast.For, indent: int) -> list[str]:
        pad = "    " * indent
        it = st.iter
        if st.orelse:
            raise self.error(st, "for ... else is not supported")
        if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and
                it.func.id == "range" and 1 <= len(it.args) <= 3 and not it.keywords):
            raise self.error(st, "only 'for i in range(...)' loops are supported")
        arg_text = [self.expr(a) for a in it.args]  # errors in the arguments first
        for a in it.args:
            if self.expr_type(a) != "long":
                raise self.error(st, f"range() argument {ast.unparse(a)!r} is not an "
                                 "integer")
        var = st.target.id  # type: ignore[attr-defined]
        if self.locals[var].ctype not in INT_TYPES:
            raise self.error(st, f"loop variable {var!r} is declared as a non-integer")
        if len(it.args) < 3 or _int_literal(it.args[2]) is not None:
            if len(it.args) == 3 and _int_literal(it.args[2]) == 0:
                raise self.error(st, "range() step must not be zero")
            lines = [f"{pad}for {var} in range({', '.join(arg_text)}):"]
            lines += self.body(st.body, indent + 1) or [pad + "    pass"]
            return lines
        # Cython makes a C loop only when the sign of the step is known: count
        # the iterations as Python's range does and loop over the count.
        t = [f"_rng{st.lineno}_{st.col_offset}_{k}" for k in range(5)]
        for name in t:
            self.locals[name] = LocalVar(name, "long")
        start, stop, step = arg_text
        lines = [f"{pad}{t[0]} = {start}", f"{pad}{t[1]} = {stop}", f"{pad}{t[2]} = {step}",
                 f"{pad}{t[3]} = 0",
                 f"{pad}if {t[2]} > 0 and {t[0]} < {t[1]}:",
                 f"{pad}    {t[3]} = ({t[1]} - {t[0]} - 1) // {t[2]} + 1",
                 f"{pad}elif {t[2]} < 0 and {t[0]} > {t[1]}:",
                 f"{pad}    {t[3]} = ({t[0]} - {t[1]} - 1) // (-{t[2]}) + 1",
                 f"{pad}for {t[4]} in range({t[3]}):",
                 f"{pad}    {var} = {t[0]} + {t[4]} * {t[2]}"]
        lines += self.body(st.body, indent + 1)
        return lines

    def run(self) -> TranslatedFunction:
        self.collect_args()
        self.collect_locals()
        body = self.body(self.node.body)
        ret = "void"
        if self.returns_value:
            ret = "long" if self.return_types == {"long"} else "double"
        return TranslatedFunction(
            name=self.cname, args=self.args, return_type=ret, body=body,
            locals=self.locals, self_attrs=self.self_attrs, written=self.written,
            written_args={k for k, (a, _) in enumerate(self.args) if a in self.assigned},
            origin=f"{self.owner}.{self.method} from {self.filename}:{self.first_line}",
            helpers=self.helpers,
            constant_writes=[(name, text, self.filename, self.first_line + line - 1)
                             for name, text, line in constant_index_writes(
                                 self.node, self.function_index_writes)],
            index_writes=helper_index_writes(self.node, self.function_index_writes),
            neighbour_writes=[(name, text, self.filename, self.first_line + line - 1)
                              for name, text, line in neighbour_writes(
                                  self.node, self.function_writes)],
        )


#: the names whose value differs from particle to particle in a method: its
#: indices, and ``NBRS`` (the neighbours of ``d_idx``, in ``loop_all``)
PARTICLE_INDICES = ("d_idx", "s_idx", "NBRS")


def _names_in(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _bound_names(target: ast.AST) -> list[str]:
    """The plain names a target binds (``a`` and ``b`` of ``a, b = ...``; not
    the names inside a subscript target ``d_x[i]``)."""
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, (ast.Tuple, ast.List)):
        return [n for elt in target.elts for n in _bound_names(elt)]
    return []


def _array_stores(target: ast.AST) -> list[ast.Subscript]:
    """The ``name[index]`` stores of a target (``d_x[0], d_y[0] = ...`` has two)."""
    if isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name):
        return [target]
    if isinstance(target, (ast.Tuple, ast.List)):
        return [s for elt in target.elts for s in _array_stores(elt)]
    return []


#: a helper's writes through its array parameters: (the parameter's
#: position, the positions of the parameters its index depends on), see
#: :func:`helper_index_writes`
HelperIndexWrites = list[tuple[int, frozenset[int]]]


def _written_elements(node: ast.FunctionDef, seeds: dict[str, set[Any]],
                      helpers: dict[str, HelperIndexWrites]
                      ) -> list[tuple[str, set[Any], str, int]]:
    """Every write of ``node`` to an element of a named array, direct
    (``a[i] = ...``) or through a helper that writes its array parameter
    (``helper(a, i)``): (array name, the labels of ``seeds`` its index
    depends on, what is written as text, line in ``node``). A local's labels
    are those of every value assigned to it."""
    labels: dict[str, set[Any]] = {n: set(v) for n, v in seeds.items()}
    binds: list[tuple[list[str], ast.AST]] = []
    stores: list[ast.Subscript] = []
    calls: list[ast.Call] = []
    for n in ast.walk(node):
        targets: list[ast.expr]
        value: ast.expr
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in helpers:
            calls.append(n)
            continue
        if isinstance(n, ast.Assign):
            targets, value = list(n.targets), n.value
        elif isinstance(n, (ast.AugAssign, ast.AnnAssign)):
            targets, value = [n.target], n.value if n.value is not None else n.target
        elif isinstance(n, ast.For):
            targets, value = [n.target], n.iter
        else:
            continue
        for t in targets:
            binds.append((_bound_names(t), value))
            stores.extend(_array_stores(t))

    def of(expr: ast.AST) -> set[Any]:
        out: set[Any] = set()
        for name in _names_in(expr):
            out |= labels.get(name, set())
        return out

    changed = True
    while changed:  # to a fixed point: ``j = i; k = j + 1``
        changed = False
        for names, source in binds:
            got = of(source)
            for name in names:
                have = labels.setdefault(name, set())
                if not got <= have:
                    have |= got
                    changed = True
    out = [(st.value.id, of(st.slice), f"{st.value.id}[{ast.unparse(st.slice)}]",  # type: ignore[attr-defined]
            st.lineno) for st in stores]
    for call in calls:
        for k, deps in helpers[call.func.id]:  # type: ignore[attr-defined]
            if k < len(call.args) and isinstance(call.args[k], ast.Name):
                dep: set[Any] = set()
                for j in deps:
                    if j < len(call.args):
                        dep |= of(call.args[j])
                name = call.args[k].id  # type: ignore[attr-defined]
                out.append((name, dep, f"{name} through the helper call "
                            f"{ast.unparse(call)}", call.lineno))
    return out


def helper_index_writes(node: ast.FunctionDef,
                        helpers: dict[str, HelperIndexWrites] | None = None
                        ) -> HelperIndexWrites:
    """The writes of a helper function through its parameters (directly or
    through the helpers it calls): (the written parameter's position, the
    positions of the parameters its index depends on; none: a fixed index)."""
    params = [a.arg for a in node.args.args]
    seeds = {name: {k} for k, name in enumerate(params)}
    found = {(params.index(name), frozenset(dep))
             for name, dep, _, _ in _written_elements(node, seeds, helpers or {})
             if name in params}
    return sorted(found, key=lambda w: (w[0], sorted(w[1])))


def constant_index_writes(node: ast.FunctionDef,
                          helpers: dict[str, HelperIndexWrites] | None = None
                          ) -> list[tuple[str, str, int]]:
    """The writes of a method to a particle array argument (``d_<prop>``,
    ``s_<prop>``) at an index that does not depend on the particle: no
    :data:`PARTICLE_INDICES` name in it, nor a local whose value comes from
    one (``d_x[0]``, ``d_au[k]`` with ``k`` from ``range(3)``, ``d_p[i]``
    with ``i = 0``; not ``d_x[j]`` after ``j = 3 * d_idx + 1``), directly
    or through a helper of ``helpers`` (``set_first(d_x, 0)`` with a helper
    that writes ``a[i]``: see :func:`helper_index_writes`).

    The method runs once for every particle, so every particle writes the
    same element: the one that happens to come first, on each MPI rank its
    own. Returns (array argument, what is written as text, line in ``node``)."""
    seeds: dict[str, set[Any]] = {n: {"particle"} for n in PARTICLE_INDICES}
    return [(name, text, line)
            for name, dep, text, line in _written_elements(node, seeds, helpers or {})
            if name[:2] in ("d_", "s_") and name not in PARTICLE_INDICES and not dep]


def neighbour_writes(node: ast.FunctionDef, written_by_helpers: dict[str, set[int]]
                     ) -> list[tuple[str, str, int]]:
    """The writes of a method to a source (neighbour) array ``s_<prop>``,
    direct or by passing it to a helper that writes that argument: (array
    argument, what is written as text, line in ``node``)."""
    out = []
    for n in ast.walk(node):
        targets: list[ast.expr] = []
        if isinstance(n, ast.Assign):
            targets = list(n.targets)
        elif isinstance(n, (ast.AugAssign, ast.AnnAssign)):
            targets = [n.target]
        for t in targets:
            for st in _array_stores(t):
                name = st.value.id  # type: ignore[attr-defined]
                if name.startswith("s_"):
                    out.append((name, ast.unparse(st), st.lineno))
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
            for k in sorted(written_by_helpers.get(n.func.id, ())):
                if k < len(n.args) and isinstance(n.args[k], ast.Name) and \
                        n.args[k].id.startswith("s_"):  # type: ignore[attr-defined]
                    out.append((n.args[k].id, f"{n.args[k].id} through the helper "  # type: ignore[attr-defined]
                                f"call {ast.unparse(n)}", n.lineno))
    return sorted(out, key=lambda w: w[2])


class _ZeroComponents(ast.NodeTransformer):
    """Drop the vector components that are known to be zero (z in 2D; y and z
    in 1D) and what they feed: ``a * XIJ[2]`` is 0, ``a + 0`` is ``a``, and
    ``d_aw[d_idx] += 0`` disappears (a store such as ``grad[2] = tmp * xij[2]``
    stays, as the cheap ``grad[2] = 0.0``).

    This assumes finite values (``x * 0 == 0``), which a healthy run has;
    it is what lets a 2D scene compute no z terms at all.
    """

    def __init__(self, zeros: dict[str, set[int]]) -> None:
        self.zeros = zeros

    @staticmethod
    def _is_zero(node: ast.AST) -> bool:
        return isinstance(node, ast.Constant) and not isinstance(node.value, bool) and \
            isinstance(node.value, (int, float)) and node.value == 0

    def _zero_subscript(self, node: ast.AST) -> bool:
        return (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name)
                and node.value.id in self.zeros and isinstance(node.slice, ast.Constant)
                and node.slice.value in self.zeros[node.value.id])

    def visit_Subscript(self, node: ast.Subscript) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.ctx, ast.Load) and self._zero_subscript(node):
            return ast.copy_location(ast.Constant(0.0), node)
        return node

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        lz, rz = self._is_zero(node.left), self._is_zero(node.right)
        if isinstance(node.op, ast.Mult) and (lz or rz):
            return ast.copy_location(ast.Constant(0.0), node)
        if isinstance(node.op, ast.Div) and lz:
            return ast.copy_location(ast.Constant(0.0), node)
        if isinstance(node.op, (ast.Add, ast.Sub)) and rz:
            return node.left
        if isinstance(node.op, ast.Add) and lz:
            return node.right
        if isinstance(node.op, ast.Sub) and lz:
            return ast.copy_location(ast.UnaryOp(op=ast.USub(), operand=node.right), node)
        return node

    def visit_UnaryOp(self, node: ast.UnaryOp) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.op, (ast.USub, ast.UAdd)) and self._is_zero(node.operand):
            return node.operand
        return node

    def visit_AugAssign(self, node: ast.AugAssign) -> ast.AST | None:
        self.generic_visit(node)
        if isinstance(node.op, (ast.Add, ast.Sub)) and self._is_zero(node.value):
            return None
        return node

    @staticmethod
    def _keep_bodies(node: ast.AST) -> ast.AST:
        # A block whose statements were all dropped still needs one.
        if getattr(node, "body", None) == []:
            node.body = [ast.Pass()]  # type: ignore[attr-defined]
        return node

    def visit_If(self, node: ast.If) -> ast.AST:
        self.generic_visit(node)
        return self._keep_bodies(node)

    def visit_For(self, node: ast.For) -> ast.AST:
        self.generic_visit(node)
        return self._keep_bodies(node)

    def visit_While(self, node: ast.While) -> ast.AST:
        self.generic_visit(node)
        return self._keep_bodies(node)

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.AST:
        self.generic_visit(node)
        return self._keep_bodies(node)


def translate_function(func: Callable, cname: str, arg_types: dict[str, str], *,
                       owner: str, self_mode: str = "none",
                       self_constants: dict[str, Any] | None = None,
                       self_methods: dict[str, str] | None = None,
                       self_param_types: dict[str, str] | None = None,
                       self_struct: str | None = None,
                       kernel_methods: dict[str, str] | None = None,
                       zero_components: dict[str, set[int]] | None = None,
                       functions: dict[str, str] | None = None,
                       function_types: dict[str, str] | None = None,
                       function_writes: dict[str, set[int]] | None = None,
                       local_args: dict[str, str] | None = None,
                       function_index_writes: dict[str, HelperIndexWrites] | None = None
                       ) -> TranslatedFunction:
    """Translate one method to a Cython ``cdef inline`` function.

    Parameters
    ----------
    func
        The (bound or unbound) method.
    cname
        The name of the generated function.
    arg_types
        C type of every argument name the method may have (``'double*'`` for
        arrays, ``'long'`` for indices, ``'double'`` for scalars).
    owner
        The class name, for error messages.
    self_mode
        ``'struct'``: ``self.<attr>`` reads a field of a parameter struct passed
        as the first argument (equations and steppers); ``'const'``: it is
        replaced by the value in ``self_constants`` (kernels); ``'none'``.
    self_methods
        ``self.<name>(...)`` calls allowed, mapped to generated function names.
    self_param_types
        The C types of the struct fields, for ``self_mode='struct'``.
    self_struct
        The struct type name; adds ``self_`` as the first argument.
    kernel_methods
        Kernel methods callable as ``SPH_KERNEL.<name>(...)``, mapped to the
        generated kernel functions.
    zero_components
        Vector arguments whose listed components are known to be zero (the
        unused dimensions): reads become 0 and the terms they feed are dropped.
    functions
        Helper functions callable by their Python name (``_get_helpers_``),
        mapped to the generated function names; ``function_types`` gives
        their return types (``'long'`` or ``'double'``, the default) and
        ``function_writes`` the positions of the array arguments each writes
        (an array the method passes there counts as written by it);
        ``function_index_writes`` what index each writes there (see
        :func:`helper_index_writes`), to find the fixed-index writes made
        through them.
    local_args
        Parameters of the method that become typed locals of the generated
        function instead of arguments (``s_idx`` of ``loop_all``, which the
        method assigns from ``NBRS``).
    """
    tr = _Translator(func, cname, dict(arg_types), owner, self_mode,
                     self_constants or {}, self_methods or {}, self_param_types or {},
                     kernel_methods or {}, functions or {}, local_args or {},
                     function_types or {}, function_writes or {})
    tr.function_index_writes = dict(function_index_writes or {})
    if zero_components:
        tr.node = _ZeroComponents(zero_components).visit(tr.node)
        ast.fix_missing_locations(tr.node)
    fn = tr.run()
    if self_struct is not None:
        fn.args.insert(0, ("self_", f"{self_struct}*"))
    return fn


def helper_arg_types(func: Callable) -> dict[str, str]:
    """The C types of the arguments of a helper function (or of a kernel's
    helper method), from their defaults as in PySPH: a list or tuple is an
    array (``long*`` when every element is an integer, else ``double*``), a
    bool or int a ``long``, anything else, or no default, a ``double``."""
    out: dict[str, str] = {}
    for name, p in inspect.signature(func).parameters.items():
        if name == "self":
            continue
        d = p.default
        if isinstance(d, (list, tuple)):
            out[name] = "long*" if d and all(_is_integer(v) for v in d) else "double*"
        elif _is_integer(d):
            out[name] = "long"
        else:
            out[name] = "double"
    return out


def method_arguments(func: Callable) -> list[str]:
    """The argument names of a method, without ``self``."""
    names = list(inspect.signature(func).parameters)
    if names and names[0] == "self":
        names = names[1:]
    return names
