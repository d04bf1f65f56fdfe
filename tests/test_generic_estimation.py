"""The generic estimator: any plant estimated from a log through its own mechanisms.

The truth is a simulation of the closed loop (the scenario's plant, its noise); the analyst sees
the measured channels, the known inputs and each loop's recorded command, and fits the plant
replayed open loop from those commands.  Tolerances: a fault size must lie within two of its
own standard deviations of the truth (the Laplace sd is what the estimate promises); a
verdict must equal the true plant's (the same necessity for every symptom).
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np
import pytest

from counterfault.abduction.estimate import AbductionError, abduce
from counterfault.abduction.log import Log
from counterfault.io.scenario import load_scenario, parse_scenario
from counterfault.sim.engine import simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def truth_run(case, rate: float, plant=None, world=None, nominal=None):
    """The simulation of the case's factual world (or ``world`` of ``plant``, the true plant
    of an out-of-model test) recorded at ``rate`` [Hz], and its log."""
    res = simulate(
        case.plant if plant is None else plant,
        [case.factual if world is None else world],
        controller=case.controller,
        exogenous=case.exogenous,
        options=replace(case.options, record_rate=rate),
        sensors=case.sensors,
        seeds=(case.seed,),
        nominal=case.nominal if nominal is None else nominal,
    )
    return res, Log.from_result(res, 0)


def truth_log(case, rate: float) -> Log:
    """The log of the case's factual world, recorded at ``rate`` [Hz]."""
    return truth_run(case, rate)[1]


def tank_case(faults: list[dict], name: str = "tank-test"):
    from counterfault.io.builtin import builtin_path

    data = tomllib.loads(builtin_path("three-tank").read_text())
    data["name"] = name
    data["faults"] = faults
    data.pop("robustness", None)
    return parse_scenario(data).case()


@pytest.fixture(scope="module")
def tank():
    sc = load_scenario("three-tank")
    case = sc.case()
    log = truth_log(case, 10.0)
    return case, log, abduce(case, log)


def test_given_a_three_tank_log_then_leak_and_clog_sizes_are_within_two_sd(tank):
    case, _, est = tank
    assert est.method == "generic" and est.adequate
    truth = {f.id: f.magnitude for f in case.factual.faults}
    for fid, fe in est.faults.items():
        assert fe.active
        assert abs(fe.magnitude - truth[fid]) <= 2.0 * fe.sd, (fid, fe, truth[fid])
    # the levels scale with A, the pump gains and the pipe areas together: only ratios are
    # seen, so the absolute sizes rest on the priors, and the estimate says so
    assert {fe.determined_by for fe in est.faults.values()} == {"prior"}
    # every channel explained to its noise
    assert all(0.5 < v < 1.5 for v in est.fit.values()), est.fit


def test_given_a_three_tank_log_then_the_verdicts_are_the_true_plants(tank):
    from counterfault.abduction.counterfactual import explain_log
    from counterfault.responsibility.analysis import explain

    case, log, est = tank
    ex = explain_log(case, log, estimate=est, samples=4, record_rate=None)
    true = {(tuple(v.removed), v.symptom): v.necessary for v in explain(case).verdicts}
    got = {(tuple(p.verdict.removed), p.verdict.symptom): p.verdict.necessary for p in ex.verdicts}
    assert got == true
    assert true[(("F_L3",), "low_level_3")] and not true[(("F_C13",), "low_level_3")]


def test_given_a_sensor_bias_then_it_is_found_and_an_absent_candidate_is_inactive():
    truth = tank_case([{"id": "F_S1", "magnitude": 0.02, "start": 300.0}])
    # the analyst's candidates: the bias and a pump-gain loss that is not there
    analyst = tank_case(
        [
            {"id": "F_S1", "magnitude": 0.01, "start": 300.0},
            {"id": "F_P1", "relative": 0.1, "start": 300.0},
        ]
    )
    log = truth_log(truth, 10.0)
    est = abduce(analyst, log)
    assert est.adequate, est.fit
    s1, p1 = est.faults["F_S1"], est.faults["F_P1"]
    assert abs(s1.magnitude - 0.02) <= 2.0 * s1.sd and s1.active
    assert s1.determined_by == "data"  # a bias in metres: no parameter trades off with it
    assert not p1.active and p1.magnitude <= 2.0 * p1.sd


def test_a_log_without_the_commands_is_refused_naming_them(tank):
    case, log, _ = tank
    bare = Log(log.source, log.channels, {k: v for k, v in log.inputs.items() if k != "q2"})
    with pytest.raises(AbductionError, match=r"the log lacks \['q2'\].*actuator command"):
        abduce(case, bare)


def test_a_fit_that_does_not_converge_is_refused_with_its_cost(tank):
    case, log, _ = tank
    with pytest.raises(AbductionError, match=r"did not converge.*cost .* after 1 evaluations"):
        abduce(case, log, max_iterations=1)


# -- a plant none of the built-in code knows ------------------------------------------------
MSD = """
name = "mass_spring"
doc = "a mass on a spring and a damper, pushed by a force actuator"
uncertain = ["m", "k", "c"]

[parameters.m]
default = 1.0
unit = "kg"
[parameters.k]
default = 40.0
unit = "N/m"
[parameters.c]
default = 2.0
unit = "N*s/m"

[inputs.F]
unit = "N"

[states.x]
unit = "m"
derivative = "v"
[states.v]
unit = "m/s"
derivative = "(F - (k - F_k) * x - (c + F_c) * v) / m"

[faults.F_k]
description = "a weakened spring: k -> k - F_k"
mechanism = "v"
unit = "N/m"
relative_to = "k"
limit = ["k", 1.0]
[faults.F_c]
description = "a worn bearing: extra damping"
mechanism = "v"
unit = "N*s/m"
relative_to = "c"

[sensors.x]
signal = "x"
rate = 100.0
sigma = 1e-4
unit = "m"
[sensors.v]
signal = "v"
rate = 100.0
sigma = 1e-3
unit = "m/s"

[[loops]]
actuator = "F"
sensor = "x"

[symptoms]
[[symptoms.events]]
event = "overshoot"
kind = "above"
signal = "x"
limit = 0.0125
name = "x_max"
margin = 0.0005
symptom = "overshoot"
words = "the mass overshooting"
unit = "m"

[estimation]
report = ["x"]
"""

MSD_SCENARIO = """
name = "msd-test"
plant = "{plant}"
duration = 60.0
dt = 0.001
seed = 3
reference = {{ kind = "sine", amplitude = 0.01, frequency = 0.2 }}

[controller]
kind = "pi"
kp = 200.0
ki = 400.0
u_max = 50.0
inertia_feedforward = false

[[faults]]
id = "F_k"
relative = 0.5
start = 10.0

[[faults]]
id = "F_c"
relative = 1.0
start = 10.0

[simulation]
record_rate = 100.0

[analysis]
removals = "each_active"
record_rate = 100.0
"""


def test_a_plant_only_the_test_declares_estimates_and_explains_from_a_log(tmp_path):
    from counterfault.abduction.counterfactual import explain_log
    from counterfault.responsibility.analysis import explain

    (tmp_path / "msd.toml").write_text(MSD)
    (tmp_path / "msd-test.toml").write_text(MSD_SCENARIO.format(plant=tmp_path / "msd.toml"))
    case = load_scenario(tmp_path / "msd-test.toml").case()
    log = truth_log(case, 100.0)
    est = abduce(case, log)
    assert est.method == "generic" and est.adequate, est.fit
    truth = {f.id: f.magnitude for f in case.factual.faults}
    for fid, fe in est.faults.items():
        assert abs(fe.magnitude - truth[fid]) <= 2.0 * fe.sd, (fid, fe, truth[fid])
    assert set(est.hidden) == {"x"} and est.hidden["x"].shape == (3, len(est.hidden_t))
    band = est.hidden["x"]
    assert np.all(band[0] <= band[1] + 1e-12) and np.all(band[1] <= band[2] + 1e-12)
    ex = explain_log(case, log, estimate=est, samples=4, record_rate=None)
    true = {(tuple(v.removed), v.symptom): v.necessary for v in explain(case).verdicts}
    got = {(tuple(p.verdict.removed), p.verdict.symptom): p.verdict.necessary for p in ex.verdicts}
    assert got == true


def test_given_no_onset_then_the_onsets_are_estimated_with_their_sd(tank):
    from counterfault.scm.interventions import Fault

    case, log, _ = tank
    # the analyst guesses the faults half their size and 300 s late
    guess = replace(
        case.factual,
        faults=tuple(Fault(f.id, 0.5 * f.magnitude, 600.0) for f in case.factual.faults),
    )
    est = abduce(replace(case, factual=guess), log, fit_onsets=("F_L3", "F_C13"))
    assert est.adequate, est.fit
    for f in case.factual.faults:
        fe = est.faults[f.id]
        assert fe.onset is not None and fe.onset_sd is not None and fe.onset_sd > 0
        # within two of its sd, or a tenth of a bin (the onset acts from the first step at
        # or after it: below a step the cost is flat)
        assert abs(fe.onset - f.start) <= max(2.0 * fe.onset_sd, 0.1), (f.id, fe)
        assert abs(fe.magnitude - f.magnitude) <= 2.0 * fe.sd
        assert est.to_dict()["faults"][f.id]["onset"] == fe.onset
    # the posterior worlds act from the estimated onset
    w = est.world()
    assert {f.id: f.start for f in w.faults} == {
        f.id: est.faults[f.id].onset for f in case.factual.faults
    }


@pytest.fixture(scope="module")
def motor_log():
    """The 1200 s overheating log at 1 kHz, with the true T_w in 1 s bins."""
    case = load_scenario("overheating").case()
    res, log = truth_run(case, 1000.0)
    k = np.floor(res.time + 1e-9).astype(np.int64)
    n = int(round(case.options.duration))
    ok = k < n
    tw = res.channel("T_w", 0)
    tb = np.bincount(k[ok], tw[ok], minlength=n) / np.bincount(k[ok], minlength=n)
    return case, log, tb


def test_the_motor_through_the_decoupled_generic_estimator(motor_log, monkeypatch):
    """The generic estimator on the 1200 s overheating log with the motor's fast current and
    speed taken from the log (estimation.substitute): T_w(t) within 0.3 K RMS of the truth and
    of the reduced model's (issue 19), the faults within two sd of the truth, every channel
    adequate; halving the fit's step moves T_w by under 0.02 K RMS and FMF1 by under 0.2 sd
    (the step's own error, far below the estimate's: the verdicts cannot change with it)."""
    from counterfault.abduction import decoupled

    case, log, tb = motor_log
    red = abduce(case, log, method="reduced")
    gen = abduce(case, log, method="generic")
    assert gen.method == "generic" and gen.adequate, gen.fit
    assert any(n.startswith("decoupled: i_a, omega taken from the log") for n in gen.notes)
    assert set(gen.fit) == {"i", "omega", "T_h"}
    assert "i (increment per bin)" in gen.series and "T_h" in gen.series
    tw = gen.hidden["T_w"][1]
    assert np.sqrt(np.mean((tw - tb) ** 2)) < 0.3
    assert np.sqrt(np.mean((tw - red.hidden["T_w"][1]) ** 2)) < 0.3
    truth = {f.id: f.magnitude for f in case.factual.faults}
    for fid, fe in gen.faults.items():
        assert abs(fe.magnitude - truth[fid]) <= 2.0 * fe.sd, (fid, fe, truth[fid])
    monkeypatch.setattr(decoupled, "STEPS_PER_BIN", 2 * decoupled.STEPS_PER_BIN)
    fine = abduce(case, log, method="generic")
    assert np.sqrt(np.mean((fine.hidden["T_w"][1] - tw) ** 2)) < 0.02
    f1, g1 = fine.faults["FMF1"], gen.faults["FMF1"]
    assert abs(f1.magnitude - g1.magnitude) < 0.2 * g1.sd


def test_a_timed_motor_fault_is_estimated_with_and_without_its_onset():
    """FEF1 (+0.10 ohm) from 200 s beside the overheating faults, 1200 s log (issue 18 names
    this case: the reduced model refused it).  Given the onset, and estimated from a guess of
    600 s: the size within two sd plus 5e-5 ohm of the truth (its sd, 1.1e-5 ohm, is below
    the decoupled model's own error: T_w off by 0.03 K RMS moves R by 3.5e-5 ohm; measured
    error 2.3e-5), the onset within three sd of 200 s, every channel adequate; the healthy k
    stays at its prior (the Gauss-Newton polish: trf alone stopped on the k/FEF4 ridge at
    five prior sd)."""
    from counterfault.scm.interventions import Fault

    case = load_scenario("overheating").case()
    fac = case.factual
    truth = replace(fac, faults=tuple(fac.faults) + (Fault("FEF1", 0.10, 200.0, np.inf),))
    log = truth_log(replace(case, factual=truth), 1000.0)
    for start, onsets in ((200.0, ()), (600.0, ("FEF1",))):
        guess = replace(fac, faults=tuple(fac.faults) + (Fault("FEF1", 0.05, start, np.inf),))
        est = abduce(replace(case, factual=guess), log, fit_onsets=onsets, method="generic")
        assert est.method == "generic" and est.adequate, est.fit
        fe = est.faults["FEF1"]
        assert abs(fe.magnitude - 0.10) <= 2.0 * fe.sd + 5e-5, fe
        if onsets:
            assert abs(fe.onset - 200.0) <= 3.0 * fe.onset_sd, fe
        k = est.parameters["k"]
        assert abs(k.estimate - case.nominal["k"]) < k.prior.sd, k
        # the default (auto) is the motor's reduced model, which takes a timed fault per bin
        # (its bins after the onset): the same answer, within its own sd; the onset within
        # three sd, and that sd under a bin (a 0.1 ohm step is 2600 sd of the bin means)
        red = abduce(replace(case, factual=guess), log, fit_onsets=onsets)
        assert red.method == "reduced" and red.adequate, red.fit
        fr = red.faults["FEF1"]
        assert abs(fr.magnitude - 0.10) <= 3.0 * fr.sd, fr
        if onsets:
            assert abs(fr.onset - 200.0) <= 3.0 * fr.onset_sd and fr.onset_sd < 1.0, fr
            assert red.world().faults[-1].start == fr.onset


def test_a_plant_file_with_substituted_sensors_estimates_through_the_decoupled_model(tmp_path):
    """The test-only mass-spring-damper with both states measured and substituted: every
    equation fitted in integral form, no state stepped.  Over three noise seeds the faults lie
    within three sd of the truth and their mean |z| is below 1.5 (a calibrated sd gives about
    0.8; the scenario's own seed puts F_c at -2.08 sd, a 1-in-25 draw, which is why one seed
    and two sd would test luck).  A log without a substituted channel is refused."""
    data = MSD.replace("[estimation]\n", '[estimation]\nsubstitute = ["x", "v"]\n')
    (tmp_path / "msd.toml").write_text(data)
    (tmp_path / "msd-test.toml").write_text(MSD_SCENARIO.format(plant=tmp_path / "msd.toml"))
    case0 = load_scenario(tmp_path / "msd-test.toml").case()
    truth = {f.id: f.magnitude for f in case0.factual.faults}
    zs = []
    for seed in (3, 4, 5):
        case = replace(case0, seed=seed)
        log = truth_log(case, 100.0)
        est = abduce(case, log)
        assert est.method == "generic" and est.adequate, est.fit
        assert any(n.startswith("decoupled: x, v taken from the log") for n in est.notes)
        for fid, fe in est.faults.items():
            zs.append((fe.magnitude - truth[fid]) / fe.sd)
            assert fe.active and abs(zs[-1]) < 3.0, (seed, fid, fe, truth[fid])
    assert np.mean(np.abs(zs)) < 1.5, zs
    chans = {k: v for k, v in log.channels.items() if k != "v"}
    with pytest.raises(AbductionError, match="the log lacks channel 'v', which the fit compares"):
        abduce(case, Log(log.source, chans, dict(log.inputs)))


def test_the_scenario_chooses_the_estimator_and_a_bad_choice_is_refused(tmp_path):
    """[abduction] method: "replay" steps every state although the plant substitutes some;
    "reduced" on a plant without a reduced model is refused by name (the CLI: exit 2)."""
    from typer.testing import CliRunner

    import counterfault as cf
    from counterfault.cli import app

    data = MSD.replace("[estimation]\n", '[estimation]\nsubstitute = ["x", "v"]\n')
    (tmp_path / "msd.toml").write_text(data)
    text = MSD_SCENARIO.format(plant=tmp_path / "msd.toml")
    (tmp_path / "replay.toml").write_text(text + '\n[abduction]\nmethod = "replay"\n')
    (tmp_path / "reduced.toml").write_text(text + '\n[abduction]\nmethod = "reduced"\n')
    case = load_scenario(tmp_path / "replay.toml").case()
    res, log = truth_run(case, 100.0)
    est = cf.abduce(tmp_path / "replay.toml", log)
    assert est.method == "generic" and est.adequate
    assert not any(n.startswith("decoupled") for n in est.notes)
    with pytest.raises(AbductionError, match="has no reduced model"):
        cf.abduce(tmp_path / "reduced.toml", log)
    traj = tmp_path / "trajectory.parquet"
    res.frame(0).to_parquet(traj)
    args = ["abduce", str(tmp_path / "reduced.toml"), str(traj), "--out", str(tmp_path / "o")]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and "has no reduced model" in r.output, r.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("linear", [False, True])
@pytest.mark.parametrize("n_samples, t0", [(12000, 0.0), (11990, 0.0), (12000, 0.5)])
def test_step_means_by_reshaping_equal_the_integral_of_the_held_or_interpolated_signal(
    linear, n_samples, t0, monkeypatch
):
    """The decoupled model's step means: the fast path (evenly spaced samples, a whole
    number to a step) equals the general one (the integral of the held or linearly
    interpolated signal, by cumulative sums) to rounding (1e-9; both sum 50 samples of unit
    size), also where the log ends inside the last step and where the steps start later;
    uneven samples are not taken by the fast path."""
    from counterfault.abduction import decoupled as D

    t = np.arange(n_samples) * 1e-3
    v = np.random.default_rng(5).standard_normal(n_samples)
    n = int((t[-1] + 1e-3 - t0) / 0.05)
    fast = D._aligned_means(t, v, t0, 0.05, n, linear)
    assert fast is not None and np.array_equal(fast, D.step_means(t, v, t0, 0.05, n, linear))
    uneven = t.copy()
    uneven[1] += 1e-7
    assert D._aligned_means(uneven, v, t0, 0.05, n, linear) is None
    monkeypatch.setattr(D, "_aligned_means", lambda *a: None)
    general = D.step_means(t, v, t0, 0.05, n, linear=linear)
    assert np.max(np.abs(fast - general)) < 1e-9


def test_residual_structure_is_about_one_for_white_noise_and_large_for_a_course():
    """The statistic is chi-square over its 40 degrees of freedom for white residuals (95 %
    within 0.6-1.5 for 1200 bins: a fixed seed well inside), and a slow course of half the
    noise's size (a sine over 400 bins: 1 + 30 * 0.5^2 / 2 = 4.75 expected) lifts it past
    the limit of 3, which the RMS alone would not notice (1.06)."""
    from counterfault.abduction.problem import STRUCTURE_LIMIT, residual_structure

    z = np.random.default_rng(7).standard_normal(1200)
    assert 0.6 < residual_structure(z) < 1.5
    course = 0.5 * np.sin(2 * np.pi * np.arange(1200) / 400.0)
    assert residual_structure(z + course) > STRUCTURE_LIMIT
    assert residual_structure(z + 5.0) == pytest.approx(residual_structure(z))  # RMS's job
    # and a level above the sigma's (a sigma that underrates the noise: the RMS check's job)
    assert residual_structure(3.0 * z) == pytest.approx(residual_structure(1.5 * z))
    # residuals well inside their sigma (RMS 0.3) with a course of 0.15 sigma: judged against
    # the sigma (0.35), not against their own smaller spread (3.8, past the limit)
    small = 0.3 * z + 0.15 * np.sin(2 * np.pi * np.arange(1200) / 400.0)
    assert residual_structure(small) < 1.0
    assert residual_structure(small / np.std(small)) > STRUCTURE_LIMIT
    assert np.isnan(residual_structure(z[:19]))


def test_a_motor_with_a_third_thermal_node_is_not_explained(motor_log):
    """A log from a motor whose winding reaches the housing through a core node (R_wh split
    in halves, 10 J/K between): both estimators fit it with every RMS residual near 1, and
    the 95 % band of T_w(t) misses the truth (issue 18); the residuals' course in time gives
    it away, so neither gives a verdict."""
    from counterfault.scm.expr import Expression as E
    from counterfault.scm.model import Parameter, State

    case, _, _ = motor_log
    P = case.plant
    states = []
    for st in P.states:
        if st.name == "T_w":
            st = replace(st, derivative=E("(P_cu - (T_w - T_m) / R_wm) / C_w"))
        elif st.name == "T_h":
            st = replace(st, derivative=E("(P_h + (T_m - T_h) / R_mh - (T_h - T_a) / R_ha) / C_h"))
        states.append(st)
    states.append(State("T_m", "K", "core", E("((T_w - T_m) / R_wm - (T_m - T_h) / R_mh) / C_m")))
    extra = {"R_wm": 0.965, "R_mh": 0.965, "C_m": 10.0}
    params = tuple(P.parameters) + tuple(Parameter(k, v, "1", k) for k, v in extra.items())
    initial = {**dict(P.initial), "T_m": lambda p, u: u["T_a"]}

    def probes(p, u):
        return [dict(pr, T_m=pr["T_h"]) for pr in P.stiff_probes(p, u)]

    P3 = replace(
        P,
        name="dc_motor_3node",
        states=tuple(states),
        parameters=params,
        initial=initial,
        stiff_probes=probes,
    )
    world = replace(case.factual, parameters={**dict(case.factual.parameters), **extra})
    res, log = truth_run(case, 1000.0, P3, world, {**dict(case.nominal), **extra})
    for method in ("reduced", "generic"):
        est = abduce(case, log, method=method)
        assert max(est.fit.values()) < 1.5, est.fit  # the RMS alone would accept it
        assert not est.adequate and est.structure["T_h"] > est.structure_limit, est.structure
        assert "follow a course in time the model lacks" in est.inadequacy()
        d = est.to_dict()
        assert d["structure"]["T_h"] == est.structure["T_h"] and not d["adequate"]
        json.dumps(d, allow_nan=False)  # strict JSON
    # the reduced model's model-form alternative (its own three-node ladder: the middle node's
    # share of C_w fitted, R_wh split evenly, as here) takes the evidence, says it would fit,
    # and the mixed T_w band moves onto the truth
    est = abduce(case, log, method="reduced")
    mf = est.model_forms["three_node"]
    assert mf["probability"] > 0.99 and mf["adequate"], mf
    assert mf["parameters"]["s_m"][0] == pytest.approx(10.0 / case.nominal["C_w"], rel=0.3)
    assert any("the reduced model would fit this log" in n for n in est.notes)
    n = len(est.hidden_t)
    k = np.floor(res.time + 1e-9).astype(np.int64)
    ok = k < n
    tw = res.channel("T_w", 0)
    truth = (np.bincount(k[ok], tw[ok], minlength=n) / np.bincount(k[ok], minlength=n))[2:]
    band = est.hidden["T_w"][:, 2:]
    plain = abduce(case, log, method="reduced", model_forms=False)
    assert plain.model_forms == {}
    b0 = plain.hidden["T_w"][:, 2:]
    # measured: the two-node band covered 5 % of the bins, its MAP up to 1.06 K off (of an
    # 80 K rise); mixed: 77 % and 0.15 K, as good as the in-model 1200 s log's band
    # (benchmarks/abduction.py: 74 %; the reduced model's quasi-static approximations)
    assert np.mean((b0[0] <= truth) & (truth <= b0[2])) < 0.2
    assert np.max(np.abs(b0[1] - truth)) > 0.8
    assert np.mean((band[0] <= truth) & (truth <= band[2])) >= 0.7
    assert np.max(np.abs(band[1] - truth)) < 0.25


@pytest.mark.parametrize(
    "substitute, message",
    [
        (["y"], r"estimation.substitute: \['y'\] are not names"),
        (["F_meas"], r"sensor 'F_meas' reads 'F', not a state"),
    ],
)
def test_a_bad_substitute_declaration_is_refused(substitute, message):
    from counterfault.io.plantfile import PlantFileError, plant_from_data

    data = tomllib.loads(MSD)
    if substitute == ["F_meas"]:
        data["sensors"]["F_meas"] = {"signal": "F", "rate": 100.0, "sigma": 0.0, "unit": "N"}
    data["estimation"]["substitute"] = substitute
    with pytest.raises(PlantFileError, match=message):
        plant_from_data(data, "msd.toml")


@pytest.mark.slow
@pytest.mark.parametrize("method", ["generic", "replay"])
def test_the_motor_through_the_generic_estimator_agrees_with_its_reduced_model(motor_log, method):
    """The 1200 s overheating log: T_w(t) within 0.3 K RMS of the reduced model's and of the
    truth (1 s bins), and every verdict with its robust/fragile flag the same (issue 19); both
    for the decoupled generic estimator and for the full replay (every state stepped at the
    scenario's dt: ~400 s)."""
    from counterfault.abduction.counterfactual import explain_log

    case, log, tb = motor_log
    red = abduce(case, log, method="reduced")
    gen = abduce(case, log, method=method)
    assert gen.method == "generic" and gen.adequate, gen.fit
    assert any(n.startswith("decoupled:") for n in gen.notes) == (method == "generic")
    a, b = red.hidden["T_w"][1], gen.hidden["T_w"][1]
    assert np.sqrt(np.mean((b - tb) ** 2)) < 0.3
    assert np.sqrt(np.mean((b - a) ** 2)) < 0.3
    verdicts, margins = [], []
    for est in (red, gen):
        ex = explain_log(case, log, estimate=est, samples=16, record_rate=None)
        verdicts.append(
            {
                (v.verdict.removed, v.verdict.symptom): (v.verdict.necessary, v.robust)
                for v in ex.verdicts
            }
        )
        margins.append({(v.verdict.removed, v.verdict.symptom): v.margin for v in ex.verdicts})
    assert verdicts[0].keys() == verdicts[1].keys()
    for key, (necessary, robust) in verdicts[0].items():
        assert necessary == verdicts[1][key][0], key
        # the robust flag (P >= 0.95) where the verdict is more than 1 K from flipping in both:
        # without FMF1 the winding peaks 0.55 K (reduced) and 0.73 K (generic) under its limit,
        # so 16 draws of either posterior can put a few of those worlds over it (P 0.81 and
        # 1.00 at commit a86a932)
        if min(abs(margins[0][key]), abs(margins[1][key])) > 1.0:
            assert robust == verdicts[1][key][1], key


@pytest.mark.parametrize(
    "estimation, message",
    [
        ({"priors": {"m": 1.5}}, r"estimation.priors.m: a tolerance in \[0, 1\), got 1.5"),
        ({"priors": {"mass": 0.1}}, r"estimation.priors: \['mass'\] are not names of mass_spring"),
        ({"report": ["y"]}, r"estimation.report: \['y'\] are not names"),
        ({"channels": []}, r"estimation.channels: at least one sensor"),
        ({"log_inputs": ["G"]}, r"estimation.log_inputs: \['G'\]"),
        ({"bins": 3}, r"estimation.bins: unknown field"),
    ],
)
def test_a_bad_estimation_table_is_refused_with_its_field(estimation, message):
    from counterfault.io.plantfile import PlantFileError, plant_from_data

    data = tomllib.loads(MSD)
    data["estimation"] = estimation
    with pytest.raises(PlantFileError, match=message):
        plant_from_data(data, "msd.toml")


def test_a_gate_from_the_logged_angle_is_open_for_its_share_of_a_uniform_rotation():
    """The decoupled model's gate input: the share of each interval between the log's angle
    samples (1 kHz: 0.21 rad apart at 2000 rpm, 30 samples a turn exactly) that
    gate(theta, theta0, delta) is open, averaged over 50 ms steps: over a uniform rotation its
    mean is the open share 2 delta / 2 pi to rounding (sampled, this commensurate rotation
    would see the 0.35 rad sector for 1 or 2 whole samples a pass, a fixed bias), each step's
    mean within [0, 1]; a still angle gives the gate's own value."""
    from types import SimpleNamespace

    from counterfault.abduction import decoupled
    from counterfault.abduction.log import Channel

    case = load_scenario("overheating").case()
    t = np.arange(0.0, 60.0, 1e-3)
    w = 2000.0 * 2.0 * np.pi / 60.0
    log = SimpleNamespace(channels={"theta": Channel(t, w * t + 0.3, "rad")})
    prob = SimpleNamespace(plant=case.plant, nominal=dict(case.nominal), log=log)
    m = decoupled.gate_means(prob, "g_p", (("theta", "theta"),), 0.0, 0.05, 1190)
    delta = case.nominal["fmf4_delta"]
    assert np.all((m >= 0.0) & (m <= 1.0))
    assert m.mean() == pytest.approx(2.0 * delta / (2.0 * np.pi), rel=1e-3)
    still = SimpleNamespace(channels={"theta": Channel(t, np.full(t.size, 0.1), "rad")})
    prob.log = still
    m0 = decoupled.gate_means(prob, "g_p", (("theta", "theta"),), 0.0, 0.05, 10)
    assert np.all(m0 == (1.0 if 0.1 <= delta else 0.0))


@pytest.mark.slow
def test_a_gate_shaped_motor_fault_is_estimated_by_the_decoupled_model():
    """FMF4 (a sector-gated torque, 4 mN m) on a 300 s motor log: the gates come from the
    logged angle, so the decoupled model serves (no full replay); the size within two sd,
    every channel adequate."""
    from counterfault.scm.interventions import Fault

    sc = load_scenario("overheating")
    sc = sc.model_copy(
        update={"duration": 300.0, "load": sc.load.model_copy(update={"time": 150.0})}
    )
    case = sc.case()
    log = truth_log(
        replace(case, factual=replace(case.factual, faults=(Fault("FMF4", 0.004),))), 1000.0
    )
    guess = replace(case, factual=replace(case.factual, faults=(Fault("FMF4", 0.002),)))
    est = abduce(guess, log, method="generic")
    assert est.adequate, est.fit
    assert any(n.startswith("decoupled:") for n in est.notes), est.notes
    fe = est.faults["FMF4"]
    assert abs(fe.magnitude - 0.004) <= 2.0 * fe.sd, fe


def test_an_onset_is_found_from_a_magnitude_guessed_thirty_times_too_large():
    """The three-tank leak (0.4 S_n from 300 s) guessed 30 times too large and from 600 s:
    the onset grid with the guess held found nothing better than an onset at the log's end
    (the leak acting nowhere) and the fit did not converge in 900 evaluations.  With the
    magnitude profiled out on the grid (a second start: the onset of least linearised cost,
    the magnitude the best of a ladder by the actual cost) the onset and the size are found
    within their sd, as from a guess of half the size."""
    from counterfault.scm.interventions import Fault

    case = tank_case([{"id": "F_L3", "relative": 0.4, "start": 300.0}], name="tank-leak")
    log = truth_log(case, 10.0)
    true = case.factual.faults[0]
    for mult in (30.0, 0.5):
        guess = replace(case.factual, faults=(Fault("F_L3", mult * true.magnitude, 600.0),))
        est = abduce(replace(case, factual=guess), log, fit_onsets=("F_L3",))
        assert est.adequate, est.fit
        fe = est.faults["F_L3"]
        assert abs(fe.onset - 300.0) <= max(2.0 * fe.onset_sd, 0.1), fe
        assert abs(fe.magnitude - true.magnitude) <= 2.0 * fe.sd, fe
