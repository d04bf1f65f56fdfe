"""Mechanism expressions: parsing, validation and the names they read.

A mechanism is written as a small Python expression over the plant's names (variables,
parameters, fault magnitudes, inputs).  Parsing it with :mod:`ast` gives its parents, which is
how the causal graph is derived, and lets the kernel generator rename symbols without any
string hacking.  Only arithmetic, comparisons, conditional expressions and a fixed set of
functions are allowed, so every mechanism compiles to branch-free, vectorisable code.
"""

from __future__ import annotations

import ast
import functools
import math
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

#: Functions a mechanism may call, with their arity.  Their compiled versions live in
#: :mod:`counterfault.sim.mathfn`; ``exp`` and ``tanh`` there are inlined polynomial versions
#: because the installed LLVM has no vector math library.
FUNCTIONS: dict[str, int] = {
    "exp": 1,
    "tanh": 1,
    "abs": 1,
    "sign": 1,
    "sqrt": 1,
    "wrap_pi": 1,
    "gate": 3,  # gate(theta, theta0, delta) = 1 if |wrap_pi(theta - theta0)| <= delta else 0
    "min": 2,
    "max": 2,
}

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI


def _py_wrap_pi(x: float) -> float:
    return x - _TWO_PI * math.floor((x + math.pi) * _INV_TWO_PI)


#: libm-based versions of :data:`FUNCTIONS` (the compiled ones are in
#: :mod:`counterfault.sim.mathfn`): for the reference solver, the dt check and
#: :meth:`Expression.evaluate`.
LIBM: dict[str, Callable[..., float]] = {
    "exp": math.exp,
    "tanh": math.tanh,
    "abs": abs,
    "sign": lambda x: 1.0 if x > 0 else (-1.0 if x < 0 else 0.0),
    "sqrt": math.sqrt,
    "wrap_pi": _py_wrap_pi,
    "gate": lambda th, th0, d: 1.0 if abs(_py_wrap_pi(th - th0)) <= d else 0.0,
    "min": min,
    "max": max,
}

_ALLOWED_NODES = (
    ast.Expression,
    ast.BinOp,
    ast.UnaryOp,
    ast.Call,
    ast.Name,
    ast.Load,
    ast.Constant,
    ast.IfExp,
    ast.Compare,
    ast.BoolOp,
    ast.Add,
    ast.Sub,
    ast.Mult,
    ast.Div,
    ast.Pow,
    ast.USub,
    ast.UAdd,
    ast.Lt,
    ast.LtE,
    ast.Gt,
    ast.GtE,
    ast.And,
    ast.Or,
)


#: The largest magnitude of a numeric constant in an expression (as for any scenario number).
MAX_CONSTANT = 1e12
#: The longest expression accepted [characters].
MAX_SOURCE = 2000


def _short(source: str) -> str:
    return repr(source) if len(source) <= 80 else repr(source[:60] + "...")


class ExpressionError(ValueError):
    """A mechanism expression that cannot be used (syntax, a forbidden construct, a bad call)."""


@dataclass(frozen=True)
class Expression:
    """A parsed, validated mechanism expression.

    ``names`` are the symbols it reads (its parents in the causal graph), in order of first use.
    """

    source: str
    names: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        tree = parse(self.source)
        seen: list[str] = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Name) and node.id not in FUNCTIONS and node.id not in seen:
                seen.append(node.id)
        object.__setattr__(self, "names", tuple(seen))

    def rename(
        self,
        mapping: dict[str, str],
        functions: dict[str, str],
        reciprocals: dict[str, str] | None = None,
        used: set[str] | None = None,
        fma: str | None = None,
    ) -> str:
        """Source with every symbol and function renamed; ``x**2`` and ``x**3`` expanded.

        ``reciprocals`` maps symbols to the names of their precomputed inverses: ``a / b``
        with such a ``b`` becomes ``a * inv_b`` (and ``b`` is added to ``used``).  With
        ``fma`` (the name of a fused multiply-add function), ``a*b + c``, ``c + a*b``,
        ``a*b - c`` and ``c - a*b`` become ``fma(a, b, c)``, ``fma(a, b, c)``,
        ``fma(a, b, -c)`` and ``fma(-a, b, c)``: a fixed rewrite of the tree (the left product
        wins where both operands are products), so the compiled arithmetic is decided here,
        not by the compiler.
        """
        tree = parse(self.source)
        tree = _Renamer(mapping, functions, reciprocals or {}, used, fma).visit(tree)
        ast.fix_missing_locations(tree)
        return ast.unparse(tree)

    def is_call(self, function: str) -> bool:
        """Whether the whole expression is one call of ``function`` (e.g. ``gate(...)``)."""
        body = parse(self.source).body
        return (
            isinstance(body, ast.Call)
            and isinstance(body.func, ast.Name)
            and body.func.id == function
        )

    def evaluate(
        self, values: Mapping[str, float], functions: Mapping[str, Callable[..., float]]
    ) -> float:
        """The value for ``values`` of its names, with ``functions`` (e.g. the libm versions in
        :data:`counterfault.sim.mathfn.REFERENCE`): a walk of the validated tree, never
        executed as Python.  Operations run in the written order (the same bits as the same
        formula written in Python)."""
        return _evaluate(parse(self.source).body, values, functions)


_BINOPS: dict[type, Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_CMPS: dict[type, Callable[[float, float], bool]] = {
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
}


def _evaluate(
    node: ast.expr, values: Mapping[str, float], functions: Mapping[str, Callable[..., float]]
) -> Any:
    ev = functools.partial(_evaluate, values=values, functions=functions)
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        try:
            return values[node.id]
        except KeyError:
            raise ExpressionError(f"no value for {node.id!r}") from None
    if isinstance(node, ast.BinOp):
        return _BINOPS[type(node.op)](ev(node.left), ev(node.right))
    if isinstance(node, ast.UnaryOp):
        v = ev(node.operand)
        return -v if isinstance(node.op, ast.USub) else +v
    if isinstance(node, ast.Call):
        assert isinstance(node.func, ast.Name)
        return functions[node.func.id](*[ev(a) for a in node.args])
    if isinstance(node, ast.IfExp):
        return ev(node.body) if ev(node.test) else ev(node.orelse)
    if isinstance(node, ast.Compare):
        left = ev(node.left)
        for op, comp in zip(node.ops, node.comparators, strict=True):
            right = ev(comp)
            if not _CMPS[type(op)](left, right):
                return False
            left = right
        return True
    if isinstance(node, ast.BoolOp):
        vals = (ev(v) for v in node.values)
        return all(vals) if isinstance(node.op, ast.And) else any(vals)
    raise ExpressionError(f"cannot evaluate {ast.unparse(node)!r}")  # pragma: no cover


def parse(source: str) -> ast.Expression:
    """Parse and validate ``source``; raise :class:`ExpressionError` with the reason."""
    if not isinstance(source, str) or not source.strip():
        raise ExpressionError("a mechanism expression must be a non-empty string")
    if len(source) > MAX_SOURCE:
        raise ExpressionError(
            f"a mechanism expression of {len(source)} characters is too long (at most {MAX_SOURCE})"
        )
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"invalid expression {source!r}: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError) as exc:  # a constant beyond the digit limit
        raise ExpressionError(f"invalid expression {_short(source)}: {exc}") from None
    for node in ast.walk(tree):
        if not isinstance(node, _ALLOWED_NODES):
            raise ExpressionError(
                f"{type(node).__name__} is not allowed in a mechanism expression ({source!r}); "
                "use arithmetic, comparisons, 'a if c else b' and the functions "
                + ", ".join(sorted(FUNCTIONS))
            )
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
                name = getattr(node.func, "id", ast.unparse(node.func))
                raise ExpressionError(
                    f"unknown function {name!r} in {source!r}; allowed: "
                    + ", ".join(sorted(FUNCTIONS))
                )
            if node.keywords or len(node.args) != FUNCTIONS[node.func.id]:
                raise ExpressionError(
                    f"{node.func.id}() takes {FUNCTIONS[node.func.id]} positional argument(s)"
                    f" in {source!r}"
                )
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ExpressionError(f"only numeric constants are allowed in {_short(source)}")
            if isinstance(v, int) and abs(v) > MAX_CONSTANT or not abs(float(v)) <= MAX_CONSTANT:
                shown = f"an integer of {len(str(abs(v)))} digits" if isinstance(v, int) else v
                raise ExpressionError(
                    f"the constant {shown} in {_short(source)} is out of range: a constant must"
                    f" be a finite number within +-{MAX_CONSTANT:g}"
                )
    return tree


class _Renamer(ast.NodeTransformer):
    def __init__(
        self,
        mapping: dict[str, str],
        functions: dict[str, str],
        reciprocals: dict[str, str],
        used: set[str] | None,
        fma: str | None = None,
    ) -> None:
        self.mapping = mapping
        self.functions = functions
        self.reciprocals = reciprocals
        self.used = used if used is not None else set()
        self.fma = fma

    def visit_Call(self, node: ast.Call) -> ast.AST:
        node.args = [self.visit(a) for a in node.args]
        assert isinstance(node.func, ast.Name)
        node.func = ast.Name(id=self.functions[node.func.id], ctx=ast.Load())
        return node

    def visit_Name(self, node: ast.Name) -> ast.AST:
        return ast.Name(id=self.mapping[node.id], ctx=ast.Load())

    def visit_Constant(self, node: ast.Constant) -> ast.AST:
        # Integers become floats so that the compiled code never mixes integer arithmetic in.
        if isinstance(node.value, int) and not isinstance(node.value, bool):
            return ast.Constant(value=float(node.value))
        return node

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        if (
            isinstance(node.op, ast.Div)
            and isinstance(node.right, ast.Name)
            and node.right.id in self.reciprocals
        ):
            self.used.add(node.right.id)
            inv = ast.Name(id=self.reciprocals[node.right.id], ctx=ast.Load())
            return ast.BinOp(left=self.visit(node.left), op=ast.Mult(), right=inv)
        if (
            isinstance(node.op, ast.Pow)
            and isinstance(node.right, ast.Constant)
            and node.right.value in (2, 3)
        ):
            base = self.visit(node.left)
            prod: ast.expr = base
            for _ in range(int(node.right.value) - 1):
                prod = ast.BinOp(left=prod, op=ast.Mult(), right=base)
            return prod
        node = self.generic_visit(node)
        if self.fma and isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub)):
            return self._contract(node)
        return node

    def _contract(self, node: ast.BinOp) -> ast.expr:
        def is_prod(e: ast.expr) -> bool:
            return isinstance(e, ast.BinOp) and isinstance(e.op, ast.Mult)

        def call(a: ast.expr, b: ast.expr, c: ast.expr) -> ast.expr:
            assert self.fma is not None
            return ast.Call(func=ast.Name(id=self.fma, ctx=ast.Load()), args=[a, b, c], keywords=[])

        def neg(e: ast.expr) -> ast.expr:
            return ast.UnaryOp(op=ast.USub(), operand=e)

        left, right = node.left, node.right
        if is_prod(left):
            assert isinstance(left, ast.BinOp)
            c = right if isinstance(node.op, ast.Add) else neg(right)
            return call(left.left, left.right, c)
        if is_prod(right):
            assert isinstance(right, ast.BinOp)
            a = right.left if isinstance(node.op, ast.Add) else neg(right.left)
            return call(a, right.right, left)
        return node
