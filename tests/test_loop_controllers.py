"""A controller per loop, a start at an operating point, open loop per actuator, sensors on
algebraics, the loops in the graph; the quadruple-tank example checked against SciPy."""

import hashlib
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tomllib
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from counterfault.api import explain
from counterfault.cli import app
from counterfault.control.controller import OpenLoop, PIController
from counterfault.control.profiles import Constant, Step
from counterfault.io.plantfile import PlantFileError, load_plant, plant_from_data
from counterfault.io.scenario import ScenarioError, load_scenario, parse_scenario
from counterfault.responsibility.analysis import simulate_comparison
from counterfault.responsibility.worlds import comparison_worlds
from counterfault.scm.interventions import Fault, SetVariable, World
from counterfault.sensors.measurement import SensorConfig
from counterfault.sim.engine import SimOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
PLANT_FILE = ROOT / "examples" / "plants" / "quadruple_tank.toml"
SCENARIO = ROOT / "examples" / "plants" / "quadruple-tank.toml"


@pytest.fixture(scope="module")
def quad():
    return load_plant(str(PLANT_FILE))


def _scenario(**update):
    sc = load_scenario(SCENARIO)
    data = sc.model_dump(exclude_unset=True) | {"plant": str(PLANT_FILE)} | update
    if data.get("analysis") is None:
        data.pop("robustness", None)  # its criteria compare worlds of [analysis]
    return parse_scenario(data, "test")


# -- the motor's single loop, as written before per-loop controllers -----------------------------
#: sha256 of the records, final states, reductions and controller states of each scenario's
#: comparison worlds (2 s, records at 100 Hz), computed at commit 6f42106, before controllers
#: per loop existed (the kernel's bits are the same on every x86-64: no fastmath, explicit fma)
MOTOR_BITS = {
    "overheating": "11c1290ade052b630b07769b82e89f30a6ccda9a9562053040fc1843eefd527b",
    "angle-ripple": "6b02d493e68486000279c0246ff8f0b003042ea36f774dea5b43fabe80d8f90c",
}


def _digest(case):
    worlds = comparison_worlds(case, case.factual, case.removals)
    res = simulate_comparison(case, worlds, options=replace(case.options, record_rate=100.0))
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(res.records).tobytes())
    for part in (res.final_state, res.reductions, res.controller_state):
        for k in sorted(part):
            h.update(part[k].tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(MOTOR_BITS))
def test_the_motors_single_loop_gives_the_bits_it_gave_before_loops_had_controllers(name):
    sc = load_scenario(name).model_copy(update={"duration": 2.0})
    assert sc.controller.build(sc.build_plant()) == PIController()  # one object, as before
    assert _digest(sc.case()) == MOTOR_BITS[name]
    # the same controller written as the loop's own table is the same law, bit for bit
    data = sc.model_dump(exclude_unset=True)
    data["controller"] = {"loops": {"u_el": {"kp": 6.0, "ki": 60.0}}}
    own = parse_scenario(data, "own")
    assert own.controller.build(own.build_plant()) == (PIController(),)
    assert _digest(own.case()) == MOTOR_BITS[name]


# -- the scenario's controller section ------------------------------------------------------------
def test_each_loop_gets_its_own_law_gains_limits_and_start():
    sc = _scenario()
    plant = sc.build_plant()
    c1, c2 = sc.controller.build(plant)
    assert (c1.kp, c1.ki, c2.kp, c2.ki) == (3.0, 0.1, 2.7, 0.0675)
    assert c1.u0 == c2.u0 == 3.0 and c1.u_min == c2.u_min == 0.0 and c1.u_max == 10.0
    # a loop's table overrides [controller] field by field; an open-loop loop beside a PI one
    ctl = sc.controller.model_dump(exclude_unset=True)
    ctl["loops"]["v2"] = {"kind": "open_loop", "command": {"kind": "constant", "value": 2.0}}
    ctl["loops"]["v1"]["u_max"] = 8.0
    sc2 = _scenario(controller=ctl)
    c1, c2 = sc2.controller.build(plant)
    assert isinstance(c1, PIController) and c1.u_max == 8.0 and c1.kp == 3.0
    assert isinstance(c2, OpenLoop) and c2.command == Constant(2.0) and c2.u_max == 10.0
    # each saturation event reads its own actuator's limit
    params = plant.symptoms.symptom_params(sc2.case().settings)
    assert params == {"sat_level_v1": 0.98 * 8.0, "sat_level_v2": 0.98 * 10.0}


@pytest.mark.parametrize(
    "edit, fragments",
    [
        (lambda c: c["loops"].update(v3={"kp": 1.0}), ["controller.loops", "'v3'", "['v1', 'v2']"]),
        (lambda c: c["loops"]["v1"].update(u0=12.0), ["controller.loops.v1.u0", "[0, 10]"]),
        (lambda c: c["loops"]["v1"].update(integrator0=1.0), ["u0", "integrator0", "not both"]),
        (lambda c: c["loops"]["v1"].update(kp=-1.0), ["controller.loops.v1.kp"]),
        (lambda c: c["loops"]["v1"].update(Ti=30.0), ["controller.loops.v1.Ti", "unknown field"]),
        (lambda c: c["loops"]["v1"].update(kind="open_loop"), ["controller.loops.v1", "command"]),
        (
            lambda c: c.update(
                kind="open_loop",
                voltage={"kind": "constant", "value": 1.0},
                command={"kind": "constant", "value": 1.0},
            ),
            ["'command' or its motor name 'voltage'"],
        ),  # fmt: skip
    ],
)
def test_a_bad_loop_controller_is_refused_naming_the_field(edit, fragments):
    ctl = _scenario().controller.model_dump(exclude_unset=True)
    edit(ctl)
    with pytest.raises(ScenarioError) as exc:
        _scenario(controller=ctl)
    for f in fragments:
        assert f in str(exc.value), str(exc.value)


def test_open_loop_takes_one_profile_per_actuator_named_by_the_actuator(quad):
    ctl = {
        "kind": "open_loop",
        "u_min": 0.0,
        "u_max": 10.0,
        "u0": 3.0,
        "loops": {
            "v1": {"command": {"kind": "constant", "value": 3.0}},
            "v2": {"command": {"kind": "step", "time": 5.0, "before": 3.0, "after": 4.5}},
        },
    }
    sc = _scenario(controller=ctl, duration=10.0, faults=[], analysis=None)
    plant = sc.build_plant()
    res = simulate(
        plant,
        [sc.factual_world(plant)],
        controller=sc.controller.build(plant),
        options=replace(sc.options(), record_rate=10.0),
        sensors=SensorConfig(noise=False),
        nominal=sc.nominal_parameters(plant),
    )
    t = res.time
    assert np.array_equal(res.channel("v1"), np.full_like(t, 3.0))
    assert np.array_equal(res.channel("v2"), np.where(t >= 5.0, 4.5, 3.0))
    # u0 = 3 V feeds the initial-state rules: the tanks start at the operating point and stay
    # there while both pumps run at 3 V (an equilibrium of the equations: rounding only)
    first = res.records[0, :, : int(5.0 * 10)]
    for s in ("h1", "h2", "h3", "h4"):
        x = first[res.channels.index(s)]
        assert np.ptp(x) < 1e-12, s


# -- a bumpless start at the operating point -----------------------------------------------------
def _factual_run(sc, duration, seed=0):
    sc = sc.model_copy(update={"duration": duration})
    plant = sc.build_plant()
    return simulate(
        plant,
        [sc.factual_world(plant)],
        controller=sc.controller.build(plant),
        exogenous=sc.exogenous(),
        options=replace(sc.options(), record_rate=10.0),
        sensors=sc.sensors.build(),
        seeds=(seed,),
        nominal=sc.nominal_parameters(plant),
    )


def test_a_bumpless_start_holds_the_operating_point_and_a_cold_start_does_not():
    sc = _scenario(faults=[], analysis=None)
    res = _factual_run(sc, 200.0)
    # the first command is u0 in spite of the first measurement's noise (5 mV): the
    # integrator took kp e_0 out; only the sum's rounding remains
    for a in ("v1", "v2"):
        assert abs(res.channel(a)[0] - 3.0) < 1e-12, a
    # no start-up transient: the levels stay within 0.2 mm of the operating point, the
    # wandering that 5 mV (0.1 mm) of transmitter noise drives through the loops
    x0 = {s: res.records[0, res.channels.index(s), 0] for s in ("h1", "h2", "h3", "h4")}
    for s, v in x0.items():
        assert np.max(np.abs(res.channel(s) - v)) < 2e-4, s
    # the same loops started cold (command and integrator at 0, the tanks at the operating
    # point: given as initial states, since without u0 the rules see pumps at 0 V) empty the
    # lower tanks by centimetres first
    ctl = sc.controller.model_dump(exclude_unset=True)
    ctl.pop("u0")
    initial = {k: float(v) for k, v in x0.items()}
    cold = _factual_run(_scenario(faults=[], analysis=None, controller=ctl, initial=initial), 200.0)
    assert cold.channel("v1")[0] < 0.1
    assert np.min(cold.channel("h1")) < x0["h1"] - 0.01


def test_a_declared_integrator_is_where_the_law_starts():
    # integrator0 instead of u0: no bumpless start, the first command is kp e_0 + I_0 (noise
    # off, so e_0 is the setpoint's rounding against the operating point's kc h1)
    ctl = _scenario().controller.model_dump(exclude_unset=True)
    ctl.pop("u0")
    ctl["loops"]["v1"]["integrator0"] = 2.5
    sc = _scenario(faults=[], analysis=None, controller=ctl, sensors={"noise": False})
    quad = sc.build_plant()
    x0 = {s: quad.initial[s](quad.defaults(), {"v1": 3.0, "v2": 3.0}) for s in quad.state_names}
    sc = _scenario(faults=[], analysis=None, controller=ctl, sensors={"noise": False}, initial=x0)
    res = _factual_run(sc, 1.0)
    e0 = 6.131484 - 50.0 * x0["h1"]
    assert abs(e0) < 1e-5
    assert res.channel("v1")[0] == pytest.approx(3.0 * e0 + 2.5, abs=1e-12)
    # loop 2 starts from 0: its command kp e_0 = -5e-7 V is clipped to u_min
    assert res.channel("v2")[0] == max(0.0, 2.7 * (6.391579 - 50.0 * x0["h2"])) == 0.0


def test_each_loop_has_its_own_anti_windup():
    # pump 2 worn from t = 300 s saturates at 10 V: with clamping its integrator stays within
    # the limits; without anti-windup it integrates the standing error and winds up
    ctl = _scenario().controller.model_dump(exclude_unset=True)
    ctl["loops"]["v2"]["anti_windup"] = "none"
    clamped = _factual_run(_scenario(analysis=None), 900.0)
    wound = _factual_run(_scenario(analysis=None, controller=ctl), 900.0)
    assert clamped.controller_state["integrator:v2"][0] <= 10.0
    assert wound.controller_state["integrator:v2"][0] > 12.0  # 15.1 V after 600 s
    assert wound.channel("v2").max() == 10.0  # the command is saturated all the same
    # loop 1 kept its clamping: the same law in both runs until loop 2 saturates
    t_sat = clamped.time[np.argmax(clamped.channel("v2") >= 10.0)]
    early = clamped.time < t_sat
    assert np.array_equal(clamped.channel("v1")[early], wound.channel("v1")[early])


# -- sensors on algebraics -----------------------------------------------------------------------
def _quad_data():
    return tomllib.loads(PLANT_FILE.read_text())


def test_a_sensor_reads_an_algebraic_with_its_faults_slots_and_the_tick_it_sees():
    data = _quad_data()
    # a flow meter on pump 1's flow (an algebraic of the actuator: it sees this tick's
    # command) beside the transmitters (algebraics of the state, sampled before the tick)
    data["sensors"]["q1_meter"] = {"signal": "q_p1", "rate": 10.0, "sigma": 0.0, "unit": "m^3/s"}
    plant = plant_from_data(data, "flowmeter.toml")
    p = plant.defaults()
    world = World(
        "w",
        p,
        faults=(Fault("F_S1", -0.5, start=2.0),),
        interventions=(SetVariable("y2", 7.0, start=4.0, end=6.0),),
    )
    ctrl = [OpenLoop(Step(3.0, 4.0, 2.0), 10.0, 0.0, u0=2.0), OpenLoop(Constant(3.0), 10.0, 0.0)]
    res = simulate(
        plant,
        [world],
        controller=ctrl,
        options=SimOptions(duration=8.0, dt=0.01, record_rate=10.0),
        sensors=SensorConfig(noise=False),
    )
    t, h1, h2 = res.time, res.channel("h1"), res.channel("h2")
    bias = np.where(t >= 2.0, -0.5, 0.0)
    # kc h1 + F_S1 (the kernel fuses the multiply-add: within a rounding of 6 V)
    assert np.max(np.abs(res.channel("y1_meas") - (p["kc"] * h1 + bias))) < 1e-14
    assert np.ptp(h1) > 1e-3 and res.channel("y1_meas")[-1] < p["kc"] * h1[-1] - 0.49
    assert np.array_equal(
        res.channel("y2_meas"), np.where((t >= 4.0) & (t < 6.0), 7.0, p["kc"] * h2)
    )
    assert np.array_equal(res.channel("q1_meter_meas"), p["k1"] * res.channel("v1"))
    assert res.channel("v1")[np.searchsorted(t, 3.0)] == 4.0  # the command of that tick


def test_a_sensor_of_an_unknown_signal_is_refused_naming_what_it_may_read():
    data = _quad_data()
    data["sensors"]["y1"]["signal"] = "nope"
    with pytest.raises(PlantFileError) as exc:
        plant_from_data(data, "bad.toml")
    assert "sensors.y1.signal: 'nope' is not a state, input or algebraic" in str(exc.value)


# -- the loops in the graph -----------------------------------------------------------------------
def test_graph_draws_each_loop_from_its_signal_through_sensor_and_controller(tmp_path):
    out = tmp_path / "g.dot"
    r = CliRunner().invoke(app, ["graph", "--plant", str(PLANT_FILE), "--out", str(out)])
    assert r.exit_code == 0, r.output
    dot = out.read_text()
    for a, s in (("v1", "y1"), ("v2", "y2")):
        assert f'"{s}" -> "{s} (sensor)";' in dot  # the transmitter's algebraic is read
        assert f'"{s} (sensor)" -> "C:{a}";' in dot
        assert f'"C:{a}" -> "{a}";' in dot
    assert (tmp_path / "g.png").stat().st_size > 10_000


# -- the quadruple tank against an independent solution ------------------------------------------
A = (28e-4, 32e-4, 28e-4, 32e-4)
AO = (7.1e-6, 5.7e-6, 7.1e-6, 5.7e-6)
K, GAMMA, KC, G = (3.33e-6, 3.35e-6), (0.70, 0.60), 50.0, 9.81


def _quad_rhs(t, h, v1, v2, leak1, clog3):
    """Johansson's equations (his eq. 1) written out again, independently of the plant file."""
    q = [AO[i] * math.sqrt(2 * G * max(h[i], 0.0)) for i in range(4)]
    q[2] *= (AO[2] - clog3) / AO[2]
    ql = leak1 * math.sqrt(2 * G * max(h[0], 0.0))
    p1, p2 = K[0] * v1, K[1] * v2
    return [
        (-q[0] + q[2] + GAMMA[0] * p1 - ql) / A[0],
        (-q[1] + q[3] + GAMMA[1] * p2) / A[1],
        (-q[2] + (1 - GAMMA[1]) * p2) / A[2],
        (-q[3] + (1 - GAMMA[0]) * p1) / A[3],
    ]


def test_the_closed_loops_match_solve_ivp_with_the_same_pi_law_written_out_again(quad):
    # the scenario's loops (K1 = 3.0, Ti1 = 30 s; K2 = 2.7, Ti2 = 40 s), bumpless from the
    # operating point, noise off; a leak in tank 1 and a clog of tank 3's outlet from t = 0
    # move every level (h3 by several cm) and drive both pumps
    sc = _scenario(faults=[], analysis=None)
    leak, clog, T = 0.3 * AO[0], 0.5 * AO[2], 200.0
    world = World("w", quad.defaults(), faults=(Fault("F_L1", leak), Fault("F_C3", clog)))
    ctrls = sc.controller.build(quad)
    res = simulate(
        quad,
        [world],
        controller=ctrls,
        exogenous=sc.exogenous(),
        options=SimOptions(duration=T, dt=0.01, record_rate=10.0),
        sensors=SensorConfig(noise=False),
    )
    # the reference solution: the sampled PI law of control.controller at 10 Hz (clamping
    # anti-windup, bumpless start), the plant between ticks by DOP853 at rtol 1e-12
    r = (6.131484, 6.391579)
    h = [quad.initial[s](quad.defaults(), {"v1": 3.0, "v2": 3.0}) for s in quad.state_names]
    integ, ts = [None, None], 0.1
    hs, us = [], []
    for k in range(int(round(T / ts))):
        u = [0.0, 0.0]
        for i, c in enumerate(ctrls):
            e = r[i] - KC * h[i]
            if integ[i] is None:
                integ[i] = c.u0 - c.kp * e  # bumpless
            v = c.kp * e + integ[i]
            hold = (v > c.u_max and e > 0) or (v < c.u_min and e < 0)
            if not hold:
                integ[i] = min(max(integ[i] + c.ki * ts * e, c.u_min), c.u_max)
            u[i] = min(max(v, c.u_min), c.u_max)
        hs.append(list(h))
        us.append(u)
        sol = solve_ivp(
            _quad_rhs, (k * ts, (k + 1) * ts), h, args=(*u, leak, clog),
            method="DOP853", rtol=1e-12, atol=1e-15,
        )  # fmt: skip
        h = list(sol.y[:, -1])
    hs, us = np.array(hs), np.array(us)
    # RK4 at dt = 0.01 s against time constants of 24-63 s: a local error of (dt/tau)^5 of a
    # level, ~1e-17 m a step, below the rounding of the levels themselves; the reference
    # promises rtol 1e-12 of ~0.1 m, 1e-13 m.  So 1e-12 m for the levels (measured: 9e-16 m)
    # and, through the loops' gains kp kc = 150 V/m, 1e-9 V for the commands (measured:
    # 9e-14 V); both are 1e-9 of what moved.
    for i, s in enumerate(quad.state_names):
        got = res.channel(s)
        assert np.max(np.abs(got - hs[:, i])) < 1e-12, s
        assert np.ptp(got) > 2e-3, s  # the check is not of a level that does not move
    for i, a in enumerate(("v1", "v2")):
        assert np.max(np.abs(res.channel(a) - us[:, i])) < 1e-9, a
    assert np.ptp(us[:, 0]) > 0.5  # the loops worked


# -- the example scenario -------------------------------------------------------------------------
def _flags(ex):
    return {(v.fault, v.symptom): (v.necessary, v.contributes) for v in ex.verdicts}


def test_the_example_scenario_says_which_fault_overflows_tank_3_and_saturates_pump_2():
    r = CliRunner().invoke(app, ["validate", str(SCENARIO)])
    assert r.exit_code == 0, r.output
    ex = explain(str(SCENARIO), record_rate=None)
    flags = _flags(ex)
    assert ex.factual.events["overflow_3"] and ex.factual.events["pump2_saturated"]
    assert flags[("F_C3", "overflow_3")] == (True, True)  # the clog overflows tank 3
    assert flags[("F_P2", "pump2_saturated")] == (True, True)  # the worn pump saturates
    # the worn pump lowers tank 3's peak (pump 2 feeds tank 3): it is no cause of the overflow
    assert flags[("F_P2", "overflow_3")] == (False, False)
    assert not flags[("F_S1", "overflow_3")][0]


@pytest.mark.slow
def test_the_example_verdicts_do_not_change_when_dt_is_halved():
    ex = explain(str(SCENARIO), record_rate=None)
    fine = explain(str(SCENARIO), dt=0.005, record_rate=None)
    assert _flags(fine) == _flags(ex)
    for a, b in zip(ex.branches, fine.branches, strict=True):
        assert abs(a.scores["max_h3"] - b.scores["max_h3"]) < 1e-4
        assert abs(a.scores["saturated_v2_s"] - b.scores["saturated_v2_s"]) < 1.0
