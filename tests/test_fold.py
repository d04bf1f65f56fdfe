"""Absent faults folded out of the step (sim.fold): the rules, and the same bits end to end.

Folding is a speed-up only: a world must give the same bits whether the batch it runs in has
its absent faults folded or not.  The rules are checked one by one over operands that include
both signed zeros, infinities and NaN (where IEEE-754 could give a different answer), and the
engine is run both ways on the motor and the three-tank plant with the arrays compared bit
for bit.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from counterfault.control.controller import OpenLoop
from counterfault.control.profiles import Constant
from counterfault.io.plantfile import load_plant
from counterfault.plants import dc_motor
from counterfault.scm.interventions import Fault, SetParameter, World
from counterfault.sim.codegen import Reduction
from counterfault.sim.engine import Exogenous, SimOptions, absent_faults, build_batch, simulate
from counterfault.sim.fold import fold_lines
from counterfault.sim.mathfn import fma


@njit(cache=True)
def _fma(a, b, c):  # the kernel's fused multiply-add, callable from Python
    return fma(a, b, c)


def _fold(lines, zero=("f",), nonneg=("g",), notnegzero=("p",), rp=None):
    return fold_lines(lines, set(zero), set(nonneg), set(notnegzero), lambda n: (rp or {}).get(n))


@pytest.mark.parametrize(
    "line, out",
    [
        ("Y[0] = x - f", "Y[0] = x"),  # x - (+0) is x for every x
        ("Y[0] = x + f", "Y[0] = x + 0.0"),  # x may be -0.0: kept
        ("Y[0] = p + f", "Y[0] = p"),  # p is never -0.0
        ("Y[0] = f * g", "Y[0] = 0.0"),  # g is finite and >= +0
        ("Y[0] = f * x", "Y[0] = 0.0 * x"),  # x may be inf or NaN: kept
        ("Y[0] = fma(f, g, c)", "Y[0] = c + 0.0"),
        ("Y[0] = fma(-f, g, c)", "Y[0] = c"),  # c + (-0.0) is c for every c
        ("Y[0] = fma(f, x, c)", "Y[0] = fma(0.0, x, c)"),
        ("Y[0] = (p + f) * fma(a, b, 1.0)", "Y[0] = p * fma(a, b, 1.0)"),
        ("Y[0] = 2.0 * f + 1.0", "Y[0] = 1.0"),
    ],
)
def test_each_rule_folds_only_where_it_is_exact(line, out):
    assert _fold([line]) == [out]


def test_copies_propagate_until_reassigned_and_dead_assignments_go():
    lines = [
        "a = f * g",  # a constant 0.0: read as such below, its assignment dropped
        "b = u - a",  # a copy of u
        "X[0, w] = b * k",
        "u = v if o else u",  # u assigned again: b no longer reads as u
        "X[1, w] = b",
        "X[2, w] = u",
        "h = gate_result",  # read by nothing: dropped
    ]
    assert _fold(lines) == [
        "b = u",
        "X[0, w] = u * k",
        "u = v if o else u",
        "X[1, w] = b",
        "X[2, w] = u",
    ]


def test_a_reciprocal_of_a_folded_parameter_reads_the_precomputed_row():
    lines = ["J_eff = J + f", "inv_J_eff = 1.0 / J_eff", "X[0, w] = tau * inv_J_eff"]
    assert _fold(lines, notnegzero={"J"}, rp={"J": 7}) == [
        "inv_J_eff = RP[7, w]",
        "X[0, w] = tau * inv_J_eff",
    ]
    # a name without a reciprocal row (a parameter with a do() slot) keeps its division
    assert _fold(lines, notnegzero={"J"}) == ["inv_J_eff = 1.0 / J", "X[0, w] = tau * inv_J_eff"]


_ANY = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, math.inf, -math.inf, math.nan, 5e-324, -5e-324]),
)


@settings(max_examples=300, deadline=None)
@given(x=_ANY, c=_ANY, p=_ANY.filter(lambda v: not (v == 0 and math.copysign(1, v) < 0)),
       g=st.sampled_from([0.0, 1.0]))  # fmt: skip
def test_folded_lines_compute_the_same_bits_as_the_originals(x, c, p, g):
    """Every rule above, run: the folded code against the original with f = +0.0 (p is a
    parameter, never -0.0; g a gate, 0.0 or 1.0)."""
    lines = [
        "y0 = x - f",
        "y1 = x + f",
        "y2 = p + f",
        "y3 = f * g",
        "y4 = fma(f, g, c)",
        "y5 = fma(-f, g, c)",
        "y6 = fma(f, g, x) - (p + f) * fma(-f, g, c)",
        "y7 = x - f * g - c",
    ]
    outs = [f"y{i}" for i in range(len(lines))]
    folded = _fold(lines + [f"R[{i}] = {o}" for i, o in enumerate(outs)])

    def run(code, f):
        R = [None] * len(outs)
        ns = {"x": x, "c": c, "p": p, "g": g, "f": f, "fma": _fma, "R": R, "w": 0}
        exec("\n".join(code), ns)
        return R

    want = run(lines + [f"R[{i}] = {o}" for i, o in enumerate(outs)], 0.0)
    got = run(folded, None)  # f must not be read any more
    for i, (a, b) in enumerate(zip(want, got, strict=True)):
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), (lines[i], a, b)


# -- end to end ------------------------------------------------------------------------------
def _both_ways(plant, worlds, **kw):
    """``worlds`` simulated for 0.3 s with the absent faults folded and without."""
    return [
        simulate(plant, worlds, options=SimOptions(duration=0.3, fold_absent=fold), **kw)
        for fold in (False, True)
    ]


def _same_bits(a, b):
    assert a.records.tobytes() == b.records.tobytes()
    for k in a.reductions:
        assert a.reductions[k].tobytes() == b.reductions[k].tobytes(), k
    for k in a.final_state:
        assert a.final_state[k].tobytes() == b.final_state[k].tobytes(), k


@pytest.fixture(scope="module")
def motor():
    return dc_motor()


def test_the_motor_gives_the_same_bits_with_its_absent_faults_folded(motor):
    p = motor.defaults()
    # Table 2's pair in some worlds, nothing in one (every fault absent from it, but not from
    # the batch), a -0.0 parameter; FEF1..FEF3 and FMF2..FMF4 are absent from every world
    worlds = [
        World("both", p, faults=(Fault("FEF4", 0.05 * p["k"]), Fault("FMF1", 30 * p["k_r"]))),
        World("fef4", p, faults=(Fault("FEF4", 0.05 * p["k"]),)),
        World("late", p, faults=(Fault("FMF1", 30 * p["k_r"], start=0.1),)),
        World("none", {**p, "fef3_theta0": -0.0}),
    ]
    red = [
        Reduction("maxT", "max", "T_w", "control"),
        Reduction("e2", "sum", "err ** 2", "control"),
    ]
    exo = Exogenous(load=Constant(0.05))
    a, b = _both_ways(motor, worlds, reductions=red, exogenous=exo)
    _same_bits(a, b)
    batch = build_batch(motor, worlds, exo, SimOptions(duration=0.3))
    assert absent_faults(motor, batch, 0.0, 0.3) == {"FEF1", "FEF2", "FEF3", "FMF2", "FMF3", "FMF4"}


def test_one_world_runs_its_own_function_folded_with_the_same_bits(motor):
    # a single world takes the scalar chunk function with early-return exp and tanh
    p = motor.defaults()
    world = World("w", p, faults=(Fault("FEF4", 0.05 * p["k"]), Fault("FMF1", 30 * p["k_r"])))
    a, b = _both_ways(motor, [world], exogenous=Exogenous(load=Constant(0.05)))
    _same_bits(a, b)


def test_the_gated_faults_and_a_parameter_slot_keep_their_bits_when_the_rest_is_folded(motor):
    # angle-ripple's pair (FEF3's gate stays), and do(J := 1.2 J) from 0.1 s in one world:
    # J then has a slot, so J_eff's reciprocal may not come from the precomputed row
    p = motor.defaults()
    faults = (Fault("FEF3", 0.5), Fault("FMF2", 0.2 * p["tau_C"]))
    worlds = [
        World("ripple", p, faults=faults),
        World(
            "slot", p, faults=faults, interventions=(SetParameter("J", 1.2 * p["J"], start=0.1),)
        ),
        World("healthy", p),
    ]
    a, b = _both_ways(motor, worlds)
    _same_bits(a, b)


def test_the_three_tank_plant_gives_the_same_bits_with_its_absent_faults_folded():
    tank = load_plant("three_tank")
    p = tank.defaults()
    worlds = [
        World("leak", p, faults=(Fault("F_L3", 0.2 * p["S_n"]),)),
        World("bias", p, faults=(Fault("F_S1", -0.01, start=100.0),)),  # never inside the run
        World("healthy", p),
    ]
    ctrl = [OpenLoop(Constant(4e-5), 1e-4, 0.0), OpenLoop(Constant(1.5e-5), 1e-4, 0.0)]
    out = []
    for fold in (False, True):
        opts = SimOptions(duration=60.0, dt=0.01, record_rate=1.0, fold_absent=fold)
        out.append(simulate(tank, worlds, controller=ctrl, options=opts))
    _same_bits(*out)
    batch = build_batch(tank, worlds, Exogenous(), SimOptions(duration=60.0, dt=0.01))
    assert absent_faults(tank, batch, 0.0, 60.0) == {"F_C13", "F_P1", "F_S1"}


def test_a_negative_zero_magnitude_is_not_absent(motor):
    p = motor.defaults()
    worlds = [World("w", p, faults=(Fault("FMF4", -0.0),))]
    batch = build_batch(motor, worlds, Exogenous(), SimOptions(duration=1.0))
    assert "FMF4" not in absent_faults(motor, batch, 0.0, 1.0)


def test_folding_is_the_default_only_for_calls_that_repay_a_compile():
    from counterfault.sim.engine import FOLD_MIN_WORLD_STEPS, folds_by_default

    long = SimOptions(duration=1200.0)  # 1.2e7 steps a world
    assert FOLD_MIN_WORLD_STEPS == 100_000_000
    assert not folds_by_default(6, long)  # a comparison: keeps the kernel it shares
    assert folds_by_default(32, long) and folds_by_default(70, long)  # a study run, explain --log
    assert folds_by_default(1, SimOptions(duration=1.0, fold_absent=True))
    assert not folds_by_default(10**6, SimOptions(duration=1200.0, fold_absent=False))
