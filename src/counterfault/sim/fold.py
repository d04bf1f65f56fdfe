"""Exact folding of absent faults out of a generated RK4 step.

A batch in which a fault is +0.0 in every world for the whole call (the factual and removal
worlds of a scenario that never names it, say) still computes everything the fault's term
needs: its window test, an angular gate at each RK4 stage, a division by an inertia that the
fault would change.  :func:`fold_lines` rewrites the straight-line code of a step with that
fault's magnitude replaced by the constant ``0.0`` and simplifies only where IEEE-754
arithmetic gives the same bits for every value the operands can take, so a world's result is
the same whichever batch it runs in (the tests compare them bit for bit):

* ``x - 0.0`` is ``x`` and ``x + (-0.0)`` is ``x``, for every ``x`` (signed zeros and NaN
  included); ``x + 0.0`` is ``x`` only where ``x`` cannot be ``-0.0`` (a parameter, whose row
  the engine normalises with ``+ 0.0``, or a non-zero constant), and stays otherwise.
* ``0.0 * g`` is ``0.0`` where ``g`` is known to be finite and ``>= +0`` (a gate algebraic,
  1.0 or 0.0 by construction, or such a constant); then ``fma(0.0, g, c)`` is ``c + 0.0``
  (the exact product is +0) and ``fma(-0.0, g, c)`` is ``c``.
* operations on two constants are computed here (binary64, round to nearest: the compiled
  operation's bits); a copy ``a = b`` makes ``a`` read ``b`` until either is assigned again.
* a reciprocal ``inv = 1.0 / p`` of a parameter ``p`` becomes a read of the per-world
  reciprocal computed once before the time loop (the same division, so the same bits).

Nothing else is rewritten: no reassociation, no dropped ``+ 0.0`` on a value that may be
``-0.0``, no folding of a product whose other factor may be infinite or NaN.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Iterable


def _const(node: ast.expr) -> float | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, float):
        return node.value
    return None


def _is_pos_zero(node: ast.expr) -> bool:
    v = _const(node)
    return v is not None and v == 0.0 and math.copysign(1.0, v) > 0


def _is_neg_zero(node: ast.expr) -> bool:
    v = _const(node)
    return v is not None and v == 0.0 and math.copysign(1.0, v) < 0


def _num(v: float) -> ast.expr:
    return ast.Constant(value=float(v))


class _Simplifier(ast.NodeTransformer):
    def __init__(self, env: dict[str, ast.expr], nonneg: set[str], notnegzero: set[str]) -> None:
        self.env = env
        self.nonneg = nonneg
        self.notnegzero = notnegzero

    # what is known of a value
    def _nonneg_finite(self, node: ast.expr) -> bool:
        v = _const(node)
        if v is not None:
            return math.isfinite(v) and math.copysign(1.0, v) > 0
        return isinstance(node, ast.Name) and node.id in self.nonneg

    def _not_negzero(self, node: ast.expr) -> bool:
        v = _const(node)
        if v is not None:
            return not (v == 0.0 and math.copysign(1.0, v) < 0)
        return isinstance(node, ast.Name) and node.id in self.notnegzero

    def _plus_zero(self, x: ast.expr) -> ast.expr:
        """``x + 0.0``, folded where exact."""
        v = _const(x)
        if v is not None:
            return _num(v + 0.0)
        if self._not_negzero(x):
            return x
        return ast.BinOp(left=x, op=ast.Add(), right=_num(0.0))

    def _zero_product(self, a: ast.expr, b: ast.expr) -> float | None:
        """The exact product ``a * b`` if it is a signed zero known from the operands."""
        for z, g in ((a, b), (b, a)):
            zv = _const(z)
            if zv is not None and zv == 0.0 and self._nonneg_finite(g):
                return zv  # +0 * g = +0, -0 * g = -0 for finite g >= +0
        return None

    def visit_Name(self, node: ast.Name) -> ast.AST:
        return self.env.get(node.id, node)

    def visit_Call(self, node: ast.Call) -> ast.AST:
        node.args = [self.visit(a) for a in node.args]  # never the function's name
        if isinstance(node.func, ast.Name) and node.func.id == "fma" and len(node.args) == 3:
            a, b, c = node.args
            z = self._zero_product(a, b)
            if z is not None:
                return c if math.copysign(1.0, z) < 0 else self._plus_zero(c)
        return node

    def visit_UnaryOp(self, node: ast.UnaryOp) -> ast.AST:
        node = self.generic_visit(node)
        assert isinstance(node, ast.UnaryOp)
        v = _const(node.operand)
        if v is not None and isinstance(node.op, ast.USub):
            return _num(-v)
        return node

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        node = self.generic_visit(node)
        assert isinstance(node, ast.BinOp)
        a, b, op = node.left, node.right, node.op
        va, vb = _const(a), _const(b)
        if va is not None and vb is not None:
            if isinstance(op, ast.Add):
                return _num(va + vb)
            if isinstance(op, ast.Sub):
                return _num(va - vb)
            if isinstance(op, ast.Mult):
                return _num(va * vb)
            if isinstance(op, ast.Div) and vb != 0.0:
                return _num(va / vb)
            return node
        if isinstance(op, ast.Sub):
            if _is_pos_zero(b):
                return a
            if _is_neg_zero(b):
                return self._plus_zero(a)
        if isinstance(op, ast.Add):
            for x, y in ((a, b), (b, a)):
                if _is_neg_zero(y):
                    return x
                if _is_pos_zero(y):
                    return self._plus_zero(x)
        if isinstance(op, ast.Mult):
            z = self._zero_product(a, b)
            if z is not None:
                return _num(z)
        return node


def fold_lines(
    lines: Iterable[str],
    zero: set[str],
    nonneg: set[str],
    notnegzero: set[str],
    reciprocal_row: Callable[[str], int | None],
) -> list[str]:
    """``lines`` (straight-line assignments of one step, in order) with the names in ``zero``
    read as ``0.0`` and simplified where exact (module docstring).

    ``nonneg`` are names whose values are finite and ``>= +0`` wherever they are read;
    ``notnegzero`` names that are never ``-0.0``; ``reciprocal_row(name)`` the row of the
    per-world reciprocal array ``RP`` holding ``1.0 / name`` (None if there is none).  The
    assignments to the names in ``zero``, and to names nothing reads any more, are dropped.
    """
    env: dict[str, ast.expr] = {n: _num(0.0) for n in zero}
    out: list[ast.stmt] = []
    for line in lines:
        stmt = ast.parse(line).body[0]
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
            target = stmt.targets[0]
            if isinstance(target, ast.Name) and target.id in zero:
                continue
            value = _Simplifier(env, nonneg, notnegzero).visit(stmt.value)
            if isinstance(target, ast.Name):
                name = target.id
                if (
                    isinstance(value, ast.BinOp)
                    and isinstance(value.op, ast.Div)
                    and _const(value.left) == 1.0
                    and isinstance(value.right, ast.Name)
                ):
                    row = reciprocal_row(value.right.id)
                    if row is not None:
                        value = ast.parse(f"RP[{row}, w]", mode="eval").body
                # a name assigned again: copies of its old value are stale
                for k in [k for k, v in env.items() if isinstance(v, ast.Name) and v.id == name]:
                    del env[k]
                if isinstance(value, (ast.Constant, ast.Name)) and not (
                    isinstance(value, ast.Name) and value.id == name
                ):
                    env[name] = value
                else:
                    env.pop(name, None)
            stmt.value = value
        elif isinstance(stmt, ast.AugAssign):
            stmt.value = _Simplifier(env, nonneg, notnegzero).visit(stmt.value)
        else:  # pragma: no cover - the generator emits assignments only
            raise ValueError(f"cannot fold {line!r}")
        ast.fix_missing_locations(stmt)
        out.append(stmt)
    return [ast.unparse(s) for s in _live(out)]


def _reads(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _live(stmts: list[ast.stmt]) -> list[ast.stmt]:
    """``stmts`` without the assignments to names that nothing after them reads (a gate whose
    fault was folded away, say).  Stores into arrays and augmented assignments stay; a name
    the step leaves assigned is read by nothing outside it (the generator's loop bodies)."""
    live: set[str] = set()
    kept: list[ast.stmt] = []
    for st in reversed(stmts):
        if isinstance(st, ast.Assign) and isinstance(st.targets[0], ast.Name):
            name = st.targets[0].id
            if name not in live:
                continue
            live.discard(name)
            live |= _reads(st.value)
        else:
            live |= _reads(st)
        kept.append(st)
    return kept[::-1]
