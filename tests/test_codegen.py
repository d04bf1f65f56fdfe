"""The kernel generator's rewrites of mechanism expressions (decided here, not by LLVM)."""

import numpy as np
import pytest

from counterfault.scm.expr import Expression
from counterfault.sim.engine import _check_distinct


def _contract(src: str, reciprocals: dict[str, str] | None = None) -> str:
    e = Expression(src)
    return e.rename({n: n for n in e.names}, {"exp": "fexp"}, reciprocals, set(), fma="fma")


@pytest.mark.parametrize(
    ("src", "out"),
    [
        ("a * b + c", "fma(a, b, c)"),
        ("c + a * b", "fma(a, b, c)"),
        ("a * b - c", "fma(a, b, -c)"),
        ("c - a * b", "fma(-a, b, c)"),
        ("a * b + c * d", "fma(a, b, c * d)"),  # the left product wins
        ("x + y", "x + y"),
        ("(a + b * c) * d + e", "fma(fma(b, c, a), d, e)"),
        ("u - r * i - e", "fma(-r, i, u) - e"),
        ("x ** 2 + y", "fma(x, x, y)"),
    ],
)
def test_products_and_sums_become_fused_multiply_adds(src, out):
    assert _contract(src) == out


def test_contraction_sees_the_reciprocal_rewrite():
    # (v - r*i) / L  ->  (v - r*i) * inv_L: a product, but of a difference (nothing to fuse)
    assert _contract("(v - r * i) / L + k", {"L": "inv_L"}) == "fma(fma(-r, i, v), inv_L, k)"


def test_without_fma_the_expression_is_left_as_written():
    e = Expression("a * b + c")
    assert e.rename({n: n for n in e.names}, {}) == "a * b + c"


def test_arrays_the_kernel_writes_must_not_overlap_its_other_arguments():
    x = np.zeros((5, 8))
    _check_distinct([x], [np.zeros(3)])
    with pytest.raises(RuntimeError, match="overlap"):
        _check_distinct([x], [x[1]])


def test_saturated_calls_are_hoisted_with_a_miss_flag_each():
    from counterfault.sim.saturation import saturate_lines

    got = saturate_lines(
        ["a = fma(p, fexp(-(x * x)), c) * ftanh(fexp(y))", "b = ftanh(x)"], frozenset({"fexp"})
    )
    # only the functions asked for; a nested call's argument is hoisted before its parent's
    assert got == [
        "zs_0 = -(x * x)",
        "bad |= fexp_miss(zs_0)",
        "zs_1 = y",
        "bad |= fexp_miss(zs_1)",
        "a = fma(p, fexp_sat(zs_0), c) * ftanh(fexp_sat(zs_1))",
        "b = ftanh(x)",
    ]


def test_reductions_of_one_event_compute_a_shared_gate_or_value_once():
    from counterfault.sim.codegen import _shared_subexpressions

    gate = "fgate(Y[2, w], SP[0], SP[1])"
    texts = ["Y[1, w] * Y[1, w]", f"{gate} > 0.5", "fabs(Y[1, w])", f"{gate} < 0.5", "1.0", ""]
    temps, out = _shared_subexpressions(texts + ["Y[1, w] * Y[1, w]", "fabs(Y[1, w])"], "t")
    assert temps == [
        ("t_0", "Y[1, w] * Y[1, w]"),
        ("t_1", gate),
        ("t_2", "fabs(Y[1, w])"),
    ]
    assert out == ["t_0", "t_1 > 0.5", "t_2", "t_1 < 0.5", "1.0", "", "t_0", "t_2"]


def test_masked_reductions_and_fault_windows_leave_no_branch_in_the_step_loops(plant):
    # A short-circuit `and` inside a loop over worlds is a branch, which kept a whole loop
    # scalar (the masked maximum of |i| at 10 kHz); and the fault windows are tested only at
    # the steps that reach an edge (FE), not in the RK4 loop.
    from counterfault.plants.dc_motor_symptoms import REDUCTIONS
    from counterfault.sim.codegen import KernelSpec, generate_source

    params = ("diag_theta0", "diag_delta", "sat_level", "Tw_lim", "Th_lim")
    src = generate_source(KernelSpec(plant, reductions=REDUCTIONS, symptom_params=params))
    acc = [ln for ln in src.splitlines() if ln.lstrip().startswith("ACC[")]
    masked = [ln for ln in acc if "rv if" in ln and "&" in ln]
    assert len(masked) >= 2 and not any(" and " in ln or " or " in ln for ln in acc)
    assert "FT0[" not in "".join(ln for ln in src.splitlines() if ln.lstrip().startswith("f_"))
    assert src.count("FE[i, w] = FM[i, w] if (t >= lo and t < hi) else 0.0") == 2  # 2 chunk fns
