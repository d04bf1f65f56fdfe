"""Plants from files, and the three-tank plant: its physics against SciPy and by hand."""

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
from counterfault.control.controller import OpenLoop
from counterfault.control.profiles import Constant
from counterfault.experiments.robustness import run_study
from counterfault.io.plantfile import PlantFileError, load_plant, plant_from_data
from counterfault.io.scenario import load_scenario
from counterfault.plants import dc_motor
from counterfault.scm.interventions import Fault, World
from counterfault.sim.engine import SimOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
MOTOR_FILE = ROOT / "examples" / "plants" / "dc_motor.toml"


@pytest.fixture(scope="module")
def tank():
    return load_plant("three_tank")


# -- plant files ------------------------------------------------------------------------------
def test_the_motor_file_declares_the_built_in_motor():
    a, b = load_plant(str(MOTOR_FILE)), dc_motor()
    for f in ("name", "parameters", "inputs", "states", "algebraics", "faults", "sensors"):
        assert getattr(a, f) == getattr(b, f), f
    assert a.gates == b.gates == ("g_c", "g_p")
    assert (a.roles, a.uncertain, a.panels, a.summary) == (
        b.roles,
        b.uncertain,
        b.panels,
        b.summary,
    )
    assert a.symptoms is b.symptoms
    u, p = {"T_a": 300.0, "M_L": 0.0, "u_el": 0.0}, b.defaults()
    assert a.stiff_probes(p, u) == b.stiff_probes(p, u)
    assert {s: a.initial[s](p, u) for s in a.state_names} == {
        s: b.initial[s](p, u) for s in b.state_names
    }


def test_the_winding_share_of_r0_at_one_gives_the_papers_motor_bit_for_bit():
    # chi_w = 1 (the default): R_a = R_c (1 + 1 * alpha dT) and P_cu = i^2 (R_a - 0 * R_c) must
    # be the paper's eq. 5 and i^2 R_a to the last bit (1 * a = a, a - 0 = a exactly in IEEE
    # 754, fused or not); a heating world of 30 s with the overheating scenario's faults
    data = tomllib.loads(MOTOR_FILE.read_text())
    del data["algebraics"]["R_c"]
    data["algebraics"]["R_a"]["expr"] = "(R0 + FEF1) * (1 + alpha_cu * (T_w - T_ref))"
    data["algebraics"]["P_cu"]["expr"] = "i_a ** 2 * R_a"
    data["faults"]["FEF1"]["mechanism"] = "R_a"
    paper = plant_from_data(data, "<the paper's R_a and P_cu>")
    case = load_scenario("overheating").model_copy(update={"duration": 30.0}).case()
    opts = replace(case.options, record_rate=1000.0)
    runs = [
        simulate(
            plant,
            [case.factual],
            controller=case.controller,
            exogenous=case.exogenous,
            options=opts,
            sensors=case.sensors,
            seeds=(case.seed,),
            nominal=case.nominal,
        )
        for plant in (case.plant, paper)
    ]
    for c in ("T_w", "T_h", "i_a", "omega"):
        a, b = (r.channel(c, 0) for r in runs)
        assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), c
    assert float(runs[0].channel("T_w", 0)[-1]) > float(runs[0].channel("T_w", 0)[0]) + 1.0


def test_a_scenario_on_the_motor_file_gives_the_built_in_results_bit_for_bit(tmp_path):
    sc = load_scenario("angle-ripple").model_copy(update={"duration": 2.0})
    on_file = sc.model_copy(update={"plant": str(MOTOR_FILE)})
    a = explain(sc, record_rate=None)
    b = explain(on_file, record_rate=None)
    assert [x.scores for x in a.branches] == [x.scores for x in b.branches]
    assert [v.text for v in a.verdicts] == [v.text for v in b.verdicts]
    # a scenario file names its plant file relative to itself
    text = (ROOT / "src/counterfault/scenarios/angle-ripple.toml").read_text()
    (tmp_path / "plants").mkdir()
    (tmp_path / "plants" / "m.toml").write_text(MOTOR_FILE.read_text())
    (tmp_path / "s.toml").write_text('plant = "plants/m.toml"\n' + text)
    assert load_scenario(tmp_path / "s.toml").build_plant().name == "dc_motor"


def _tank_data():
    import tomllib

    return tomllib.loads((ROOT / "src/counterfault/plants/three_tank.toml").read_text())


@pytest.mark.parametrize(
    "edit, fragments",
    [
        (lambda d: d.update(colour="red"), ["colour", "unknown field"]),
        (lambda d: d["states"]["h1"].update(derivative="(q1 -"), ["states.h1.derivative"]),
        (lambda d: d["states"]["h1"].update(derivative="q1 / B"), ["states.h1.derivative", "B"]),
        (lambda d: d["states"]["h1"].update(derivative="__import__('os')"), ["states.h1"]),
        (lambda d: d["faults"]["F_L3"].update(mechanism="nope"), ["faults.F_L3.mechanism"]),
        (lambda d: d["sensors"]["h1"].update(rate=-1.0), ["sensors.h1.rate"]),
        (lambda d: d["loops"][0].update(sensor="h9"), ["loops[0].sensor", "h9"]),
        (lambda d: d.update(uncertain=["A", "zz"]), ["uncertain[1]"]),
    ],
)
def test_a_bad_plant_file_is_refused_naming_the_file_and_the_field(edit, fragments):
    data = _tank_data()
    edit(data)
    with pytest.raises(PlantFileError) as exc:
        plant_from_data(data, "my_plant.toml")
    msg = str(exc.value)
    assert msg.startswith("my_plant.toml: invalid plant file"), msg
    for f in fragments:
        assert f in msg, msg


def test_cli_lists_plants_and_draws_any_plants_graph(tmp_path):
    r = CliRunner().invoke(app, ["plants"])
    assert r.exit_code == 0 and "dc_motor" in r.output and "three_tank" in r.output
    for spec in ("three_tank", str(MOTOR_FILE)):
        r = CliRunner().invoke(app, ["graph", "--plant", spec, "--out", str(tmp_path / "g.dot")])
        assert r.exit_code == 0, r.output
        assert "digraph" in (tmp_path / "g.dot").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    r = CliRunner().invoke(app, ["graph", "--plant", str(bad)])
    assert r.exit_code == 2 and "bad.toml: invalid plant file" in r.output


# -- the three-tank physics -----------------------------------------------------------------
G, A, SN, AZ13, AZ32, AZ20 = 9.81, 0.0154, 5e-5, 0.46, 0.58, 0.48


def _torricelli(az, dh):
    return az * SN * math.copysign(math.sqrt(2 * G * abs(dh)), dh)


def _tank_rhs(t, x, q1, q2, leak=0.0):
    """The DTS200 equations written out again, independently of the plant file."""
    h1, h2, h3 = x
    q13, q32 = _torricelli(AZ13, h1 - h3), _torricelli(AZ32, h3 - h2)
    q20 = AZ20 * SN * math.sqrt(2 * G * max(h2, 0.0))
    ql = leak * math.sqrt(2 * G * max(h3, 0.0))
    return [(q1 - q13) / A, (q2 + q32 - q20) / A, (q13 - q32 - ql) / A]


def _open_loop(tank, world, q1, q2, duration, dt=0.01, record=1.0):
    ctrl = [OpenLoop(Constant(q1), 1e-4, 0.0), OpenLoop(Constant(q2), 1e-4, 0.0)]
    opts = SimOptions(duration=duration, dt=dt, record_rate=record)
    return simulate(tank, [world], controller=ctrl, options=opts)


def test_tank_levels_match_solve_ivp_on_the_same_equations(tank):
    # open loop, pumps at 40 and 15 ml/s, a leak in T3 from t = 0: the levels move by ~0.1 m
    leak = 0.2 * SN
    world = World("w", tank.defaults(), faults=(Fault("F_L3", leak),))
    res = _open_loop(tank, world, 4e-5, 1.5e-5, 600.0)
    x0 = [0.5, 0.25, 0.3465]
    ref = solve_ivp(
        _tank_rhs, (0.0, 600.0), x0, args=(4e-5, 1.5e-5, leak), t_eval=res.time,
        rtol=1e-11, atol=1e-13, method="DOP853",
    )  # fmt: skip
    assert ref.success
    # RK4 at dt = 0.01 s against tank time constants of ~40 s: the global error is ~(dt/tau)^4
    # of the level change, far below 1e-9 m; 1e-8 m leaves room for the reference's own error
    # and for the kernel's fused multiply-adds
    for i, s in enumerate(("h1", "h2", "h3")):
        got = res.channel(s)
        assert np.max(np.abs(got - ref.y[i])) < 1e-8, s
        assert np.ptp(got) > 0.02  # the check is not of a level that does not move


def test_open_loop_steady_levels_equal_the_hand_computed_ones(tank):
    # steady state: q1 flows through T1 -> T3 -> T2, q20 = q1 + q2, so from the outlet up
    q1, q2 = 3e-5, 2e-5
    h2 = ((q1 + q2) / (AZ20 * SN)) ** 2 / (2 * G)
    h3 = h2 + (q1 / (AZ32 * SN)) ** 2 / (2 * G)
    h1 = h3 + (q1 / (AZ13 * SN)) ** 2 / (2 * G)
    assert (round(h1, 4), round(h2, 4), round(h3, 4)) == (0.3625, 0.2212, 0.2758)
    # the slowest mode of the linearisation at the steady state sets how long to run: 40 of
    # its time constants leave e^-40 (< 1e-17) of the initial 0.14 m offset, so what remains
    # is rounding: the iteration stalls where dt |f| drops below half an ulp of h (5.6e-17 m
    # at 0.36 m), i.e. within ulp / (2 dt slowest) = 1.4e-12 m of the zero of f; so 1e-11 m
    jac = np.empty((3, 3))
    x = np.array([h1, h2, h3])
    for j in range(3):
        d = np.zeros(3)
        d[j] = 1e-7
        jac[:, j] = np.array(_tank_rhs(0, x + d, q1, q2)) - np.array(_tank_rhs(0, x - d, q1, q2))
        jac[:, j] /= 2e-7
    slowest = min(abs(np.linalg.eigvals(jac).real))
    duration = round(40.0 / slowest, -2)
    assert 5000 < duration < 50000
    res = _open_loop(tank, World("w", tank.defaults()), q1, q2, duration, record=None)
    fin = res.final()
    for name, want in (("h1", h1), ("h2", h2), ("h3", h3)):
        assert abs(fin[name] - want) < 1e-11, (name, fin[name], want)


def test_the_level_loops_hold_their_setpoints_and_t3_sits_between(tank):
    # one validated copy: a scenario without faults cannot keep the [analysis] that removes them
    case = load_scenario("three-tank").replace(
        faults=[], duration=1500.0, analysis=None, robustness=None
    )
    plant = case.build_plant()
    res = simulate(
        plant,
        [case.factual_world(plant)],
        controller=case.controller.build(),
        exogenous=case.exogenous(),
        options=case.options(None),
        sensors=case.sensors.build(),
        seeds=(1,),
    )
    fin = res.final()
    # PI integral action: no steady error; the residual is the 1 mm sensor noise through the
    # loop (~0.1 mm), so 1 mm
    assert abs(fin["h1"] - 0.5) < 1e-3 and abs(fin["h2"] - 0.25) < 1e-3
    # hand: az13^2 (h1 - h3) = az32^2 (h3 - h2)
    h3 = (AZ13**2 * 0.5 + AZ32**2 * 0.25) / (AZ13**2 + AZ32**2)
    assert abs(fin["h3"] - h3) < 1e-3 and abs(tank.defaults()["h3_0"] - h3) < 1e-4


# -- the built-in scenario ----------------------------------------------------------------------
def _flags(ex):
    return {(v.fault, v.symptom): (v.necessary, v.contributes) for v in ex.verdicts}


def test_removal_separates_the_leak_from_the_clog():
    ex = explain("three-tank", record_rate=None)
    assert ex.factual.events["low_level_3"]
    leak = next(v for v in ex.verdicts if v.fault == "F_L3" and v.symptom == "low_level_3")
    clog = next(v for v in ex.verdicts if v.fault == "F_C13" and v.symptom == "low_level_3")
    assert leak.necessary  # without the leak T3 stays above its minimum
    assert not clog.necessary and clog.contributes  # the clog only deepens the dip
    assert clog.severity > 0.01
    # halving dt changes no verdict
    fine = explain("three-tank", dt=0.005, record_rate=None)
    assert _flags(fine) == _flags(ex)
    for a, b in zip(ex.branches, fine.branches, strict=True):
        assert abs(a.scores["min_h3"] - b.scores["min_h3"]) < 1e-4


def test_a_robustness_study_draws_the_tanks_uncertain_parameters():
    res = run_study("three-tank", 4, spread=0.05)
    t = res.table
    params = [c[6:-1] for c in t.columns if c.startswith("param[")]
    assert params == ["A", "S_n", "az13", "az32", "az20", "k_p1", "k_p2"]
    assert "min_h3[factual]" in t.columns and "low_level_3[F_L3]" in t.columns
    assert (t["status"] == "ok").all()
    assert res.runs == 4 and 0 <= res.succeeded <= 4


def test_every_command_runs_on_the_three_tank_scenario(tmp_path):
    run = CliRunner().invoke
    assert run(app, ["validate", "three-tank"]).exit_code == 0
    r = run(app, ["simulate", "three-tank", "--duration", "20", "--out", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s" / "figure.png").stat().st_size > 10_000
    r = run(app, ["explain", "three-tank", "--out", str(tmp_path / "e")])
    assert r.exit_code == 0, r.output
    assert "F_L3 is necessary for tank 3 running below its minimum level" in r.output
    out = tmp_path / "r"
    r = run(app, ["robustness", "three-tank", "--runs", "2", "--spread", "0.05", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "robustness.png").stat().st_size > 10_000


def _closed_loop_final(faults, duration=2000.0):
    from counterfault.io.scenario import FaultSpec

    sc = load_scenario("three-tank").model_copy(
        update={
            "faults": [FaultSpec(**f) for f in faults],
            "duration": duration,
            "analysis": None,
            "robustness": None,
        }
    )
    plant = sc.build_plant()
    res = simulate(
        plant,
        [sc.factual_world(plant)],
        controller=sc.controller.build(),
        exogenous=sc.exogenous(),
        options=sc.options(None),
        sensors=sc.sensors.build(),
        seeds=(2,),
    )
    return res.final(), {k: float(v[0]) for k, v in res.controller_state.items()}


def test_a_transmitter_bias_moves_the_true_level_and_a_weak_pump_needs_a_larger_command():
    fin0, ctl0 = _closed_loop_final([])
    # the loop holds the *measured* level at 0.50 m: a bias of -0.1 m puts the true level at
    # 0.60 m (the transmitter's 1 s lag has long settled; 1 mm for the sensor noise)
    fin, _ = _closed_loop_final([{"id": "F_S1", "magnitude": -0.1, "start": 0.0}])
    assert abs(fin["h1"] - 0.6) < 1e-3 and abs(fin["h1_m"] - 0.5) < 1e-3
    # a pump at half gain delivers the same steady flow for twice the command (2 %: the noise)
    fin, ctl = _closed_loop_final([{"id": "F_P1", "relative": 0.5, "start": 0.0}])
    assert abs(fin["h1"] - fin0["h1"]) < 1e-3
    assert ctl["integrator:q1"] == pytest.approx(2.0 * ctl0["integrator:q1"], rel=0.02)


def test_hold_gates_holds_the_gates_the_plant_declares():
    sc = load_scenario("angle-ripple")
    held = sc.model_copy(
        update={"simulation": sc.simulation.model_copy(update={"hold_gates": True})}
    )
    assert held.options().hold == {"g_c", "g_p"} and sc.options().hold == frozenset()
    tank = load_scenario("three-tank")
    tank = tank.model_copy(
        update={"simulation": tank.simulation.model_copy(update={"hold_gates": True})}
    )
    assert tank.options().hold == frozenset()  # the tank declares no gates
