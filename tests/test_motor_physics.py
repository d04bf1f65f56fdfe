"""Datasheet operating points, convergence order, an independent solver, energy and heat."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from counterfault.control.controller import OpenLoop
from counterfault.control.profiles import Constant
from counterfault.scm.interventions import Fault, SetVariable, World
from counterfault.sim.codegen import KernelSpec, reference_rhs
from counterfault.sim.engine import Exogenous, SimOptions, simulate

T_AMB = 298.15


def rpm(omega: float) -> float:
    return omega * 60.0 / (2.0 * np.pi)


def open_loop(plant, world, volts=24.0, load=0.0, duration=0.5, dt=1e-4, record=None):
    return simulate(
        plant,
        [world],
        controller=OpenLoop(Constant(volts)),
        exogenous=Exogenous(load=Constant(load)),
        options=SimOptions(duration=duration, dt=dt, record_rate=record),
    )


def test_given_24V_and_no_load_then_no_load_speed_and_current_match_the_datasheet(plant, nominal):
    r = open_loop(plant, World("w", nominal))
    f = r.final(0)
    assert rpm(f["omega"]) == pytest.approx(7576, rel=2e-3)  # datasheet 7580 rpm
    assert f["i_a"] == pytest.approx(0.137, rel=1e-2)  # datasheet 137 mA


def test_given_24V_at_nominal_torque_then_current_is_the_nominal_current(plant, nominal):
    r = open_loop(plant, World("w", nominal), load=0.177)
    f = r.final(0)
    assert f["i_a"] == pytest.approx(6.0, rel=1e-2)  # datasheet 6.0 A
    assert rpm(f["omega"]) == pytest.approx(7020, rel=5e-3)


def test_mechanical_time_constant_is_R_J_over_k_squared(plant, nominal):
    r = open_loop(plant, World("w", nominal), duration=0.05, dt=1e-5, record=100_000)
    w = r.channel("omega", 0)
    t = r.time
    w_end = open_loop(plant, World("w", nominal)).final(0)["omega"]
    t63 = t[np.argmax(w >= (1 - math.exp(-1)) * w_end)]
    tau_m = nominal["R0"] * nominal["J"] / nominal["k"] ** 2
    # the electrical lag L/R (0.27 ms) adds to the rise; 6 % covers it
    assert t63 == pytest.approx(tau_m, rel=0.06)
    assert tau_m == pytest.approx(4.66e-3, rel=1e-2)


def test_locked_rotor_draws_the_stall_current_U_over_R(plant, nominal):
    world = World("locked", nominal, interventions=(SetVariable("omega", 0.0),))
    f = open_loop(plant, world, duration=0.005, dt=1e-5).final(0)
    # after 18 electrical time constants; the winding warmed by < 0.5 K (R +0.2 %)
    assert f["i_a"] == pytest.approx(24.0 / nominal["R0"], rel=3e-3)
    assert f["omega"] == 0.0


def _smooth_case(plant, nominal, dt):
    params = dict(nominal, eps=1.0)
    world = World("w", params, initial={"omega": 200.0})
    return open_loop(plant, world, volts=12.0, load=0.05, duration=0.02, dt=dt)


def test_rk4_converges_at_fourth_order_on_a_smooth_case(plant, nominal):
    ref = _smooth_case(plant, nominal, 1e-6).final(0)
    dts = [1e-4, 5e-5, 2.5e-5]
    errs = []
    for dt in dts:
        f = _smooth_case(plant, nominal, dt).final(0)
        errs.append(abs(f["i_a"] - ref["i_a"]) + abs(f["omega"] - ref["omega"]) / 100)
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 < slope < 4.3, (errs, slope)


def test_agrees_with_an_independent_scipy_solve_on_an_open_loop_run(plant, nominal):
    params = dict(nominal)
    res = open_loop(plant, World("w", params), volts=12.0, load=0.08, duration=0.3)
    rhs = reference_rhs(KernelSpec(plant))
    u = {"u_el": 12.0, "M_L": 0.08, "T_a": T_AMB}
    x0 = [0.0, 0.0, 0.0, T_AMB, T_AMB]
    sol = solve_ivp(
        lambda t, x: rhs(x, params, {}, u), (0, 0.3), x0, method="Radau", rtol=1e-11, atol=1e-12
    )
    f = res.final(0)
    ours = np.array([f[s] for s in plant.state_names])
    # tolerance: RK4's global error at dt = 1e-4 (the convergence test puts it near 1e-7
    # relative) plus the reference solver's 1e-11; 1e-6 relative to each state's scale
    scale = np.array([1.0, 100.0, 100.0, 300.0, 300.0])
    assert np.all(np.abs(ours - sol.y[:, -1]) / scale < 1e-6)


def test_energy_balance_over_an_open_loop_run(plant, nominal):
    p = nominal
    res = open_loop(
        plant, World("w", p), volts=18.0, load=0.1, duration=0.2, dt=1e-5, record=100_000
    )
    t = res.time
    i, w, tw = res.channel("i_a"), res.channel("omega"), res.channel("T_w")
    u = res.channel("u_el")
    R = p["R0"] * (1 + p["alpha_cu"] * (tw - p["T_ref"]))
    tau_f = (p["tau_C"] + p["tau_S"] * np.exp(-((w / p["omega_C"]) ** 2))) * np.tanh(
        w / p["eps"]
    ) + p["k_r"] * w
    integ = np.trapezoid
    e_in = integ(u * i, t)
    e_out = (
        integ(i * i * R, t)
        + integ(tau_f * w, t)
        + integ(0.1 * w, t)
        + 0.5 * p["J"] * (w[-1] ** 2 - w[0] ** 2)
        + 0.5 * p["L"] * (i[-1] ** 2 - i[0] ** 2)
    )
    # trapezoid quadrature of 100 kHz samples of smooth signals: error ~1e-7 relative
    assert e_out == pytest.approx(e_in, rel=1e-5)


def test_thermal_steady_state_is_P_times_the_thermal_resistances(plant, nominal):
    p = nominal
    current = 3.0
    # steady state of eqs. 5-7 with omega = 0 (no P_h) and i_a held by do(i_a := 3 A)
    a = current**2 * p["R0"]
    rsum = p["R_wh"] + p["R_ha"]
    # solve T_w - T_a = a (1 + alpha (T_w - T_ref)) rsum for T_w
    tw = (T_AMB + a * rsum * (1 - p["alpha_cu"] * p["T_ref"])) / (1 - a * rsum * p["alpha_cu"])
    power = a * (1 + p["alpha_cu"] * (tw - p["T_ref"]))
    th = T_AMB + power * p["R_ha"]
    world = World(
        "hot",
        p,
        interventions=(SetVariable("i_a", current), SetVariable("omega", 0.0)),
        initial={"T_w": tw, "T_h": th, "i_a": current},
    )
    f = open_loop(plant, world, volts=0.0, duration=10.0).final(0)
    assert tw - T_AMB == pytest.approx(power * rsum)
    assert abs(f["T_w"] - tw) < 1e-6 and abs(f["T_h"] - th) < 1e-6


def test_FEF4_weakens_both_back_emf_and_torque(plant, nominal):
    dk = 0.05 * nominal["k"]
    weak = World("weak", nominal, faults=(Fault("FEF4", dk),))
    healthy = World("w", nominal)
    # back-EMF: the no-load speed rises by about k / (k - dk)
    ratio = open_loop(plant, weak).final(0)["omega"] / open_loop(plant, healthy).final(0)["omega"]
    assert ratio == pytest.approx(1 / 0.95, rel=2e-3)
    # torque: the current needed for the same load rises by about k / (k - dk)
    ratio_i = (
        open_loop(plant, weak, load=0.177).final(0)["i_a"]
        / open_loop(plant, healthy, load=0.177).final(0)["i_a"]
    )
    assert ratio_i == pytest.approx(1 / 0.95, rel=5e-3)
