"""Saturated variants of a generated RK4 step: exp and tanh at their limiting values.

``tanh(x)`` is exactly ±1 for |x| >= 19.1 and ``exp(x)`` exactly +0 for x < -708 in the
compiled versions (:mod:`counterfault.sim.mathfn`); a friction law ``tanh(omega / eps)`` and a
Stribeck term ``exp(-(omega / omega_C)**2)`` sit there whenever the motor turns faster than a
few rad/s and a hundred-odd rad/s.  A saturated variant of the step calls ``ftanh_sat`` /
``fexp_sat`` (the limiting value, no polynomial) and raises a miss flag for every call whose
argument is not in its saturated range; where no flag is up for any world of the chunk, its
new states are the full step's, bit for bit, because every call returned what the full
function returns there.  Otherwise the chunk's step is taken again with fewer saturated
functions or in full (the kernel's cascade, :func:`counterfault.sim.codegen.generate_source`).

The flag is explicit (``bad |= fexp_miss(z)``), so the variant is exact whatever a plant
does with the value afterwards (a NaN marker could be lost in a ``min`` or a comparison).
"""

from __future__ import annotations

import ast

#: compiled function -> (its saturated version, the miss test of its argument)
SATURABLE: dict[str, tuple[str, str]] = {
    "ftanh": ("ftanh_sat", "ftanh_miss"),
    "fexp": ("fexp_sat", "fexp_miss"),
}


class _Hoist(ast.NodeTransformer):
    """Replaces saturable calls by their saturated versions on hoisted arguments."""

    def __init__(self, functions: frozenset[str], flag: str) -> None:
        self.functions = functions
        self.flag = flag
        self.count = 0
        self.pre: list[str] = []  # the lines to emit before the statement being visited

    def visit_Call(self, node: ast.Call) -> ast.AST:
        node.args = [self.visit(a) for a in node.args]  # innermost calls first
        name = node.func.id if isinstance(node.func, ast.Name) else None
        if name not in self.functions:
            return node
        sat, miss = SATURABLE[name]
        z = f"zs_{self.count}"
        self.count += 1
        self.pre.append(f"{z} = {ast.unparse(node.args[0])}")
        self.pre.append(f"{self.flag} |= {miss}({z})")
        return ast.Call(
            func=ast.Name(id=sat, ctx=ast.Load()),
            args=[ast.Name(id=z, ctx=ast.Load())],
            keywords=[],
        )


def saturate_lines(lines: list[str], functions: frozenset[str], flag: str = "bad") -> list[str]:
    """``lines`` with every call of a function in ``functions`` (compiled names, keys of
    :data:`SATURABLE`) replaced by its saturated version on an argument computed first into a
    temporary, and ``flag |= <miss>(temporary)`` before the line that reads it."""
    hoist = _Hoist(functions, flag)
    out: list[str] = []
    for line in lines:
        stmt = hoist.visit(ast.parse(line).body[0])
        ast.fix_missing_locations(stmt)
        out += hoist.pre
        hoist.pre = []
        out.append(ast.unparse(stmt))
    return out
