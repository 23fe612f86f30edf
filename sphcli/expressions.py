"""Expressions in a case file: initial fields in x, y(, z) (``[[blocks]] velocity`` and
``pressure``) and body motions in t (``motion.kind = "expression"``), e.g.
``"0.05*sin(2*pi*t/1.2)*(t < 3.6)"``.

Safe by construction: the text is parsed with Python's ``ast`` (never evaluated by
Python) and every node is checked against a whitelist (numbers, the allowed variables, the
constants pi and e, arithmetic, comparisons, logical & | ~, and elementwise math
functions); anything else (attribute access, subscripts, calls of other names, strings,
lambdas, ``__import__``) is refused with the construct named. The checked tree is written
back as a canonical, fully parenthesised string with float literals, which numexpr (a
vectorising evaluator of arithmetic and math functions only) compiles once; numexpr never
sees the user's text.

Derivatives (a body's angular rate and velocity) are exact: the tree is differentiated
symbolically (chain rule per function) and the derivative compiled like the expression.
A comparison's derivative is 0, so a switched excitation ``A sin(w t) (t < 3)`` has the
one-sided derivative on each side of the switch, not the spike of size jump / (2 h) that a
central difference of step h would give there.

Docs: docs/expressions.md.
"""
from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

CONSTANTS = {"pi": math.pi, "e": math.e}

# Elementwise math functions of numexpr, by number of arguments. Left out: its reductions
# (sum, prod, min, max: they would mix the particles), complex numbers and the rest.
FUNCTIONS = {
    **{f: 1 for f in ("sin", "cos", "tan", "arcsin", "arccos", "arctan", "sinh", "cosh",
                      "tanh", "arcsinh", "arccosh", "arctanh", "exp", "expm1", "log", "log10",
                      "log1p", "log2", "sqrt", "abs", "sign", "floor", "ceil", "round",
                      "trunc")},
    **{f: 2 for f in ("arctan2", "hypot", "minimum", "maximum", "fmod", "copysign")},
    "where": 3,
}

_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**",
           ast.Mod: "%", ast.BitAnd: "&", ast.BitOr: "|"}
_OTHER_OPS = {ast.FloorDiv: "//", ast.MatMult: "@", ast.LShift: "<<", ast.RShift: ">>",
              ast.BitXor: "^"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
           ast.NotEq: "!="}
_WHAT = {ast.Attribute: "attribute access (.)", ast.Subscript: "subscripts ([])",
         ast.Lambda: "lambda",
         ast.List: "lists", ast.Tuple: "tuples", ast.Dict: "dicts", ast.Set: "sets",
         ast.IfExp: "if-else (use where(condition, a, b))", ast.NamedExpr: "assignment (:=)",
         ast.ListComp: "comprehensions", ast.GeneratorExp: "comprehensions",
         ast.Starred: "starred arguments", ast.JoinedStr: "f-strings",
         ast.Await: "await", ast.Yield: "yield"}

MAX_LENGTH = 1000  # characters: a case file's expression, not a program


class ExpressionError(ValueError):
    """An expression that cannot be used; the message says why, ``allowed`` what is."""

    def __init__(self, message: str, allowed: str | None = None):
        super().__init__(message)
        self.allowed = allowed


def allowed_names(variables: tuple[str, ...]) -> str:
    """The names an expression in ``variables`` may use, for error messages."""
    return (f"{', '.join(variables)}, {', '.join(CONSTANTS)} and the functions "
            f"{', '.join(sorted(FUNCTIONS))}")


# --- the checked tree: tuples ("num", v), ("var", n), ("bin", op, a, b), ("neg", a),
# ("not", a), ("call", f, args) -----------------------------------------------------------

def _tree(node, variables):
    if isinstance(node, ast.Expression):
        return _tree(node.body, variables)
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, str):
            raise ExpressionError("strings are not allowed in an expression",
                                  allowed_names(variables))
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ExpressionError(f"the constant {v!r} is not allowed (numbers only)",
                                  allowed_names(variables))
        try:
            value = float(v)
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise ExpressionError(f"the number {str(v)[:20]} is not finite as a float")
        return ("num", value)
    if isinstance(node, ast.Name):
        if node.id in variables:
            return ("var", node.id)
        if node.id in CONSTANTS:
            return ("num", CONSTANTS[node.id])
        hint = " (a function: call it, e.g. sin(t))" if node.id in FUNCTIONS else ""
        raise ExpressionError(f"unknown name {node.id!r}{hint}", allowed_names(variables))
    if isinstance(node, ast.BinOp):
        if type(node.op) not in _BINOPS:
            raise ExpressionError(f"the operator {_OTHER_OPS.get(type(node.op), '?')} is not "
                                  f"allowed", "+ - * / ** % and & | of comparisons")
        return ("bin", _BINOPS[type(node.op)], _tree(node.left, variables),
                _tree(node.right, variables))
    if isinstance(node, ast.UnaryOp):
        if isinstance(node.op, ast.USub):
            return ("neg", _tree(node.operand, variables))
        if isinstance(node.op, ast.UAdd):
            return _tree(node.operand, variables)
        if isinstance(node.op, (ast.Not, ast.Invert)):
            return ("not", _tree(node.operand, variables))
    if isinstance(node, ast.Compare):  # a < b < c -> (a < b) & (b < c)
        items = [_tree(node.left, variables), *(_tree(c, variables) for c in node.comparators)]
        out = None
        for op, a, b in zip(node.ops, items, items[1:]):
            if type(op) not in _CMPOPS:
                raise ExpressionError(f"the comparison {type(op).__name__} is not allowed",
                                      "<, <=, >, >=, ==, !=")
            term = ("bin", _CMPOPS[type(op)], a, b)
            out = term if out is None else ("bin", "&", out, term)
        return out
    if isinstance(node, ast.BoolOp):  # and / or -> & / |
        op = "&" if isinstance(node.op, ast.And) else "|"
        out = _tree(node.values[0], variables)
        for v in node.values[1:]:
            out = ("bin", op, out, _tree(v, variables))
        return out
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            raise ExpressionError("only the math functions may be called (no attribute "
                                  "access or calls of calls)", allowed_names(variables))
        name = node.func.id
        if name not in FUNCTIONS:
            raise ExpressionError(f"unknown function {name!r}", allowed_names(variables))
        if node.keywords:
            raise ExpressionError(f"{name}() takes no keyword arguments")
        if len(node.args) != FUNCTIONS[name]:
            raise ExpressionError(f"{name}() takes {FUNCTIONS[name]} argument(s), got "
                                  f"{len(node.args)}")
        return ("call", name, tuple(_tree(a, variables) for a in node.args))
    for kind, what in _WHAT.items():
        if isinstance(node, kind):
            raise ExpressionError(f"{what} not allowed in an expression",
                                  allowed_names(variables))
    raise ExpressionError(f"{type(node).__name__} not allowed in an expression",
                          allowed_names(variables))


def _render(t) -> str:
    tag = t[0]
    if tag == "num":
        return repr(t[1]) if t[1] >= 0 else f"({t[1]!r})"
    if tag == "var":
        return t[1]
    if tag == "bin":
        return f"({_render(t[2])} {t[1]} {_render(t[3])})"
    if tag == "neg":
        return f"(-{_render(t[1])})"
    if tag == "not":
        return f"(~{_render(t[1])})"
    return f"{t[1]}({', '.join(_render(a) for a in t[2])})"


def _uses(t, out: set) -> set:
    if t[0] == "var":
        out.add(t[1])
    elif t[0] == "bin":
        _uses(t[2], out)
        _uses(t[3], out)
    elif t[0] in ("neg", "not"):
        _uses(t[1], out)
    elif t[0] == "call":
        for a in t[2]:
            _uses(a, out)
    return out


# --- symbolic derivative: None stands for 0 ----------------------------------------------

def _num(v):
    return ("num", float(v))


def _add(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return ("bin", "+", a, b)


def _sub(a, b):
    if b is None:
        return a
    if a is None:
        return ("neg", b)
    return ("bin", "-", a, b)


def _mul(a, b):
    if a is None or b is None:
        return None
    return ("bin", "*", a, b)


def _div(a, b):
    return None if a is None else ("bin", "/", a, b)


def _f(name, *args):
    return ("call", name, args)


def _sq(u):
    return ("bin", "**", u, _num(2))


_BOOLEAN = {"<", "<=", ">", ">=", "==", "!=", "&", "|"}


def _d(t, v):
    """d t / d v as a tree, None where it is 0 (comparisons, logical values and step
    functions: their derivative is 0 wherever it exists)."""
    tag = t[0]
    if tag == "num":
        return None
    if tag == "var":
        return _num(1) if t[1] == v else None
    if tag == "neg":
        d = _d(t[1], v)
        return None if d is None else ("neg", d)
    if tag == "not":
        return None
    if tag == "bin":
        op, a, b = t[1], t[2], t[3]
        if op in _BOOLEAN:
            return None
        da, db = _d(a, v), _d(b, v)
        if op == "+":
            return _add(da, db)
        if op == "-":
            return _sub(da, db)
        if op == "*":
            return _add(_mul(da, b), _mul(a, db))
        if op == "/":  # a'/b - a b'/b^2
            return _sub(_div(da, b), _div(_mul(a, db), _sq(b)))
        if op == "%":  # a - floor(a / b) b
            return _sub(da, _mul(_f("floor", ("bin", "/", a, b)), db))
        if op == "**":  # b a^(b-1) a' + a^b log(a) b'
            return _add(_mul(_mul(b, ("bin", "**", a, ("bin", "-", b, _num(1)))), da),
                        _mul(_mul(t, _f("log", a)), db))
    if tag == "call":
        name, args = t[1], t[2]
        if name == "where":
            c, a, b = args
            da, db = _d(a, v), _d(b, v)
            if da is None and db is None:
                return None
            return _f("where", c, da or _num(0), db or _num(0))
        if name in ("sign", "floor", "ceil", "round", "trunc"):
            return None
        if len(args) == 2:
            a, b = args
            da, db = _d(a, v), _d(b, v)
            if da is None and db is None:
                return None
            z = _num(0)
            if name in ("minimum", "maximum"):
                pick = ("bin", "<=" if name == "minimum" else ">=", a, b)
                return _f("where", pick, da or z, db or z)
            if name == "hypot":
                return _div(_add(_mul(a, da), _mul(b, db)), t)
            if name == "arctan2":  # (x y' - y x') / (x^2 + y^2), arctan2(y, x)
                return _div(_sub(_mul(b, da), _mul(a, db)),
                            ("bin", "+", _sq(a), _sq(b)))
            if name == "fmod":  # a - trunc(a / b) b
                return _sub(da, _mul(_f("trunc", ("bin", "/", a, b)), db))
            if name == "copysign":  # |a| sign(b)
                return _mul(_mul(_f("sign", a), _f("copysign", _num(1), b)), da)
        u = args[0]
        du = _d(u, v)
        if du is None:
            return None
        one = _num(1)
        outer = {
            "sin": lambda: _f("cos", u),
            "cos": lambda: ("neg", _f("sin", u)),
            "tan": lambda: ("bin", "/", one, _sq(_f("cos", u))),
            "arcsin": lambda: ("bin", "/", one, _f("sqrt", ("bin", "-", one, _sq(u)))),
            "arccos": lambda: ("neg", ("bin", "/", one, _f("sqrt", ("bin", "-", one, _sq(u))))),
            "arctan": lambda: ("bin", "/", one, ("bin", "+", one, _sq(u))),
            "sinh": lambda: _f("cosh", u),
            "cosh": lambda: _f("sinh", u),
            "tanh": lambda: ("bin", "/", one, _sq(_f("cosh", u))),
            "arcsinh": lambda: ("bin", "/", one, _f("sqrt", ("bin", "+", _sq(u), one))),
            "arccosh": lambda: ("bin", "/", one, _f("sqrt", ("bin", "-", _sq(u), one))),
            "arctanh": lambda: ("bin", "/", one, ("bin", "-", one, _sq(u))),
            "exp": lambda: _f("exp", u),
            "expm1": lambda: _f("exp", u),
            "log": lambda: ("bin", "/", one, u),
            "log10": lambda: ("bin", "/", one, ("bin", "*", u, _num(math.log(10.0)))),
            "log2": lambda: ("bin", "/", one, ("bin", "*", u, _num(math.log(2.0)))),
            "log1p": lambda: ("bin", "/", one, ("bin", "+", one, u)),
            "sqrt": lambda: ("bin", "/", _num(0.5), _f("sqrt", u)),
            "abs": lambda: _f("sign", u),
        }[name]
        return _mul(outer(), du)
    raise AssertionError(t)


# --- compiled expressions ---------------------------------------------------------------

def _numexpr_says(e: Exception) -> str:
    """numexpr's reason in words: its opcodes name the types (and_ddd: & of two numbers,
    the first letter the result's)."""
    m = re.search(r"opcode for '([a-z0-9]+)_([a-z]+)'", str(e))
    if m is None:
        return str(e)
    kinds = {"d": "number", "b": "comparison", "i": "integer", "l": "integer"}
    args = ", ".join(kinds.get(c, c) for c in m.group(2)[1:])
    return (f"{m.group(1)} of ({args}) is not defined; logical & | ~ and where() take "
            f"comparisons, e.g. (x > 0) & (y < 1)")


@dataclass(frozen=True, eq=False)
class Expression:
    """A checked expression, compiled by numexpr. Call it with arrays of the variables it
    uses (others are ignored); the result has their broadcast shape, as float64."""

    text: str  # as written in the case file
    variables: tuple[str, ...]  # the names it may use
    tree: tuple = field(repr=False)
    canonical: str = field(init=False, repr=False)
    used: tuple[str, ...] = field(init=False)
    _func: object = field(init=False, repr=False)  # numexpr's compiled program, or None
    _const: float | None = field(init=False, repr=False)  # the value of a constant

    def __post_init__(self):
        import numexpr  # here: importing sphcli.state (the CLI's commands) need not load it

        object.__setattr__(self, "canonical", _render(self.tree))
        used = tuple(v for v in self.variables if v in _uses(self.tree, set()))
        object.__setattr__(self, "used", used)
        try:
            if used:
                func = numexpr.NumExpr(self.canonical,
                                       signature=[(v, np.float64) for v in used])
                const = None
            else:
                func, const = None, float(numexpr.evaluate(self.canonical, local_dict={}))
        except (TypeError, ValueError, KeyError, NotImplementedError, ZeroDivisionError,
                OverflowError, SyntaxError) as e:  # numexpr's compiler refused it
            raise ExpressionError(f"cannot be evaluated: {_numexpr_says(e)}") from None
        object.__setattr__(self, "_func", func)
        object.__setattr__(self, "_const", const)

    def __call__(self, **values) -> np.ndarray:
        shape = np.broadcast_shapes(*(np.shape(values[v]) for v in self.variables
                                      if v in values))
        if self._func is None:
            return np.full(shape, self._const)
        args = [np.ascontiguousarray(np.broadcast_to(np.asarray(values[v], np.float64), shape))
                for v in self.used]
        with np.errstate(all="ignore"):
            out = self._func(*args)
        return np.asarray(out, dtype=np.float64).reshape(shape)

    def scalar(self, value: float) -> float:
        """The value at one point of its (at most one) variable: the per-step path of a
        body's motion, a few microseconds (no broadcasting)."""
        if self._func is None:
            return self._const
        return float(self._func(np.array([value], dtype=np.float64))[0])

    def derivative(self, var: str) -> Expression:
        """d/d var, exact (symbolic)."""
        d = _d(self.tree, var)
        return Expression(f"d/d{var} ({self.text})", self.variables, d or _num(0))


@lru_cache(maxsize=256)
def compile_expression(text: str, variables: tuple[str, ...]) -> Expression:
    """Check and compile ``text`` as an expression in ``variables``; raises
    ExpressionError saying what is wrong and what is allowed."""
    if not isinstance(text, str):
        raise ExpressionError(f"expected a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"is {len(text)} characters long, more than {MAX_LENGTH}")
    if not text.strip():
        raise ExpressionError("empty expression", allowed_names(variables))
    try:
        node = ast.parse(text.strip(), mode="eval")
    except SyntaxError as e:
        where = f" at character {e.offset}" if e.offset else ""
        shown = text if len(text) <= 60 else text[:57] + "..."
        raise ExpressionError(f"syntax error{where} in {shown!r}: {e.msg}") from None
    except (ValueError, RecursionError, MemoryError):
        raise ExpressionError(f"cannot be parsed: {text!r}") from None
    try:
        return Expression(text, variables, _tree(node, variables))
    except RecursionError:
        raise ExpressionError("nested too deeply") from None


def coordinates(dim: int) -> tuple[str, ...]:
    """The variables of an initial field: x, y (2D), x, y, z (3D)."""
    return ("x", "y", "z")[:dim]


TIME = ("t",)


def is_expression(value) -> bool:
    """A vector component or value that is an expression (a string), not a number."""
    return isinstance(value, str)


def field_at(value, x: np.ndarray) -> np.ndarray:
    """A number or an expression in x, y(, z), evaluated at the points x (dim, n)."""
    if not is_expression(value):
        return np.full(x.shape[1], float(value))
    e = compile_expression(value, coordinates(x.shape[0]))
    return e(**{v: x[k] for k, v in enumerate(coordinates(x.shape[0]))})


def vector_at(values, x: np.ndarray, key: str) -> np.ndarray:
    """A vector of numbers and expressions in x, y(, z) at the points x (dim, n): (dim, n).
    Raises ExpressionError naming ``key`` where a value is not finite (the loader checks
    the lattice; the jitter moves the particles off it)."""
    out = np.stack([field_at(v, x) for v in values])
    return finite_at(out, x, key)


def finite_at(values: np.ndarray, x: np.ndarray, key: str) -> np.ndarray:
    """values (the field at the points x), or ExpressionError naming ``key`` and the first
    point where it is not finite."""
    ok = np.isfinite(values.reshape(-1, x.shape[1])).all(axis=0)
    if not ok.all():
        j = int(np.argmin(ok))
        at = ", ".join(f"{c} = {x[k, j]:.6g}" for k, c in enumerate(coordinates(x.shape[0])))
        raise ExpressionError(f"{key}: not finite at the particle at {at}",
                              "an expression finite over the block")
    return values


def lattice_chunks(lower, upper, dx: float, chunk: int = 1 << 18):
    """The sites of a block's lattice (sphcli.state.block_lattice), in chunks (dim, <=
    chunk): a check over them needs no memory for the whole block."""
    from sphcli.state import lattice_counts

    lower = np.asarray(lower, dtype=np.float64)
    counts = lattice_counts(lower, upper, dx)
    n = int(np.prod(counts))
    for a in range(0, n, chunk):
        idx = np.unravel_index(np.arange(a, min(a + chunk, n)), tuple(counts))
        yield np.stack([lower[k] + (idx[k] + 0.5) * dx for k in range(lower.size)])


def block_chunks(block, dim: int, dx: float, chunk: int = 1 << 18):
    """The sites a block fills before overlaps (a plain box's lattice, or a shape's sites:
    sphcli.geometry), in chunks (dim, <= chunk)."""
    from sphcli.geometry import block_sites, is_plain_box

    if is_plain_box(block):
        yield from lattice_chunks(block.lower, block.upper, dx, chunk)
        return
    x = block_sites(block, dim, dx)
    for a in range(0, x.shape[1], chunk):
        yield x[:, a:a + chunk]


def first_bad(values: np.ndarray) -> int | None:
    """Index of the first non-finite value, or None."""
    bad = ~np.isfinite(values)
    return int(np.argmax(bad)) if bad.any() else None


@dataclass(frozen=True, eq=False)
class TimeMotion:
    """A body's angle (about the motion's axis) and pivot displacement as expressions (or
    numbers) in t, relative to their values at t = 0 (the body starts where the case puts
    it), with their exact time derivatives."""

    angle: Expression | None
    shift: tuple  # per component: Expression or None (a number: constant, no motion)
    d_angle: Expression | None
    d_shift: tuple
    angle0: float
    shift0: np.ndarray

    @staticmethod
    def build(angle, displacement, dim: int) -> TimeMotion:
        a = None if angle is None or not is_expression(angle) else \
            compile_expression(angle, TIME)
        comps = displacement if displacement is not None else (0.0,) * dim
        s = tuple(compile_expression(c, TIME) if is_expression(c) else None for c in comps)
        zero = np.zeros(1)
        return TimeMotion(a, s, a.derivative("t") if a is not None else None,
                          tuple(e.derivative("t") if e is not None else None for e in s),
                          float(a(t=zero)[0]) if a is not None else 0.0,
                          np.array([float(e(t=zero)[0]) if e is not None else 0.0 for e in s]))

    def sample(self, t: np.ndarray):
        """(angle, displacement (dim, n), rate, velocity (dim, n)) at the times t (n,)."""
        def ev(e):
            return e(t=t) if e is not None else np.zeros_like(t)
        with np.errstate(invalid="ignore"):  # inf - inf: the loader reports the inf
            return (ev(self.angle) - self.angle0, np.stack([ev(e) for e in self.shift])
                    - self.shift0[:, None], ev(self.d_angle),
                    np.stack([ev(e) for e in self.d_shift]))

    def at(self, t: float):
        """(angle, displacement, angular rate, velocity) at time t (per step: one numexpr
        call per expression, its compiled program)."""
        def ev(e):
            return e.scalar(t) if e is not None else 0.0
        return (ev(self.angle) - self.angle0,
                np.array([ev(e) for e in self.shift]) - self.shift0, ev(self.d_angle),
                np.array([ev(e) for e in self.d_shift]))
