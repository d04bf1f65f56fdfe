"""Quantitative isolability: whitened signatures from the engine, minimum detectable sizes
(sqrt(lambda) / ||S|| with every parameter known; with the healthy-value priors, the Schur
complement of the uncertain parameters) and the distinguishability of FMF1 and FMF2 at one
speed and with a reversing speed."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
from typer.testing import CliRunner

import counterfault.diagnosis.quantitative as quantitative
from counterfault.control.profiles import Sine
from counterfault.diagnosis.isolability import analyse_case
from counterfault.diagnosis.quantitative import QuantitativeError, analyse, detection_lambda
from counterfault.io.scenario import load_scenario
from counterfault.sensors.measurement import SensorConfig

FAULTS = ["FEF2", "FMF1", "FMF2"]


def _case(duration: float, reversing: bool = False):
    case = load_scenario("overheating").case()  # 2000 rpm, constant speed
    case = replace(case, options=replace(case.options, duration=duration))
    if reversing:  # +-400 rad at 0.05 Hz: the speed swings +-126 rad/s, through zero
        exo = replace(case.exogenous, reference=Sine(amplitude=400.0, frequency=0.05))
        case = replace(case, exogenous=exo)
    return case


@pytest.fixture(scope="module")
def constant():
    # the noise floor: every parameter known (no priors)
    return analyse(_case(20.0), faults=FAULTS, priors={})


def test_lambda_for_1_percent_false_alarms_and_99_percent_detection():
    # (z_0.995 + z_0.99)^2 = (2.5758 + 2.3263)^2
    assert detection_lambda(0.01, 0.99) == pytest.approx(24.031, abs=1e-3)
    with pytest.raises(QuantitativeError, match="false_alarm"):
        detection_lambda(1.5, 0.99)


def test_given_one_speed_then_FMF1_and_FMF2_are_indistinguishable(constant):
    p = constant.pair("FMF1", "FMF2")
    assert p.cos > 0.999  # collinear: viscous k omega and Coulomb tau_C act alike at one omega
    assert not p.distinguishable
    assert p.reason.startswith("one omega only")
    # the minimum detectable size is sqrt(lambda) / ||S|| for each fault
    for s in constant.faults:
        assert s.mds * s.norm == pytest.approx(math.sqrt(constant.lam), rel=1e-12)
        assert s.mds == s.mds_known and s.nuisance == 0.0
    # the brush drop acts on the voltage balance, not through the speed: told from both
    assert constant.pair("FEF2", "FMF1").distinguishable


def test_given_a_reversing_speed_then_FMF1_and_FMF2_are_distinguishable():
    q = analyse(_case(20.0, reversing=True), faults=FAULTS)
    p = q.pair("FMF1", "FMF2")
    assert p.cos < 0.95  # omega and tanh(omega/eps) differ once omega sweeps through zero
    assert p.distinguishable and p.reason == ""


def test_min_detectable_size_scales_with_duration_and_sigma(constant):
    # 1 / sqrt(duration): a constant signature per bin (FEF2 shifts u by a constant after a
    # start-up of < 0.1 s), 20 s -> 80 s halves it; tolerance 3 % for the start-up bins
    long = analyse(_case(80.0), faults=["FEF2"], priors={})
    ratio = constant.signature("FEF2").mds / long.signature("FEF2").mds
    assert ratio == pytest.approx(2.0, rel=0.03)
    # sigma: the u sensor's noise is measurement only (the controller reads theta), so the
    # trajectories do not change and the whitening gives exactly
    # mds' = mds / sqrt(sum_c share_c / k_c^2) with k_u = 2, k_other = 1
    case = _case(20.0)
    noisy = replace(case, sensors=SensorConfig(sigma={"u": 2.0 * case.plant.sensor("u").sigma}))
    q2 = analyse(noisy, faults=FAULTS, priors={})
    for f in FAULTS:
        s = constant.signature(f)
        share_u = s.channels["u"]
        want = s.mds / math.sqrt(share_u / 4.0 + (1.0 - share_u))
        assert q2.signature(f).mds == pytest.approx(want, rel=1e-9)
    # a log kept at 1 kHz of the 10 kHz u and i sensors: a tenth of their samples a bin, the
    # same trajectories, so mds' = mds / sqrt(sum_c share_c * r_c / R_c) exactly
    q3 = analyse(case, faults=FAULTS, priors={}, rates=1000.0)
    assert q3.rates["u"] == 1000.0 and q3.rates["omega"] == 1000.0
    assert any("sample rates of the log" in n for n in q3.notes)
    for f in FAULTS:
        sh = constant.signature(f).channels
        fast = sh["u"] + sh["i"]
        want = constant.signature(f).mds / math.sqrt(fast / 10.0 + (1.0 - fast))
        assert q3.signature(f).mds == pytest.approx(want, rel=1e-9)
    with pytest.raises(QuantitativeError, match=r"rates\.u must be a rate > 0 Hz"):
        analyse(case, faults=FAULTS, priors={}, rates={"u": 0.0})
    with pytest.raises(QuantitativeError, match=r"rates: \['x'\] are not sensors"):
        analyse(case, faults=FAULTS, priors={}, rates={"x": 1.0})


def test_finite_difference_step_is_in_the_linear_range(constant):
    # ten times the default step gives the same signature to 1 %
    steps = {f: 10.0 * constant.signature(f).step for f in FAULTS}
    q = analyse(_case(20.0), faults=FAULTS, steps=steps, priors={})
    for f in FAULTS:
        assert q.signature(f).norm == pytest.approx(constant.signature(f).norm, rel=0.01)


def test_healthy_value_priors_set_the_size_of_a_fault_that_a_parameter_mimics():
    # FEF4 enters only as k_m = k - FEF4: the data cannot tell it from k at all, so the
    # nuisance-aware size is the prior's alone, sqrt(lambda) * (0.25 / sqrt(3)) * k (2 %: the
    # finite differences are second order; their first-order form gave 0.14 k here)
    q = analyse(_case(20.0), faults=["FEF4", "FEF2", "FMF1"])
    assert q.priors["k"] == 0.25 and "R0" in q.priors
    f4 = q.signature("FEF4")
    assert f4.mds_relative == pytest.approx(math.sqrt(q.lam) * 0.25 / math.sqrt(3.0), rel=0.02)
    assert f4.nuisance > 0.9999
    for s in q.faults:  # a prior can only take information away
        assert s.mds >= s.mds_known
        assert 0.0 <= s.nuisance <= 1.0
    # a ten times narrower prior on k: ten times smaller (the prior is all that separates them)
    tight = analyse(_case(20.0), faults=["FEF4"], priors={**q.priors, "k": 0.025})
    assert tight.signature("FEF4").mds == pytest.approx(0.1 * f4.mds, rel=0.02)
    # no priors: the noise floor, the same signature
    known = analyse(_case(20.0), faults=["FEF4"], priors={})
    assert known.signature("FEF4").mds == pytest.approx(f4.mds_known, rel=1e-12)
    d = q.to_dict()
    assert d["priors"]["k"] == 0.25
    assert d["faults"]["FEF4"]["min_detectable_size_known_parameters"] == f4.mds_known


def test_chunked_sensitivity_runs_equal_one_call(monkeypatch):
    # the worlds are split into engine calls of CHUNK_WORLDS to bound memory; they share the
    # case's seed, so the chunks' healthy worlds are the same bits and so are the sizes
    one = analyse(_case(2.0), faults=FAULTS, memory_budget=1e12)
    monkeypatch.setattr(quantitative, "CHUNK_WORLDS", 3)
    split = analyse(_case(2.0), faults=FAULTS, memory_budget=1e12)
    assert any("engine call(s)" in n and " 1 engine" not in n for n in split.notes)
    for f in FAULTS:
        assert split.signature(f).mds == one.signature(f).mds
        assert split.signature(f).mds_known == one.signature(f).mds_known


def test_analyse_case_joins_structure_and_numbers():
    res = analyse_case(_case(10.0), ["i", "theta"])
    assert res.quantitative is not None
    assert "u" in res.quantitative.channels  # the command is known: its sensor is a channel
    assert ("FMF1", "FMF2") in res.indistinguishable()
    assert any("structurally isolable, numerically indistinguishable" in n for n in res.notes)
    d = json.loads(json.dumps(res.to_dict(), allow_nan=True))
    assert set(d["quantitative"]["faults"]) == set(res.faults)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sensors": ["nope"]}, "not sensors"),
        ({"faults": ["FX"]}, "not faults"),
        ({"bin_seconds": 0.0}, "bin_seconds"),
        ({"bin_seconds": 100.0}, "longer than the experiment"),
        ({"faults": ["FEF2"], "steps": {"FEF2": 0.0}}, "non-zero"),
        ({"priors": {"nope": 0.1}}, "not a parameter"),
        ({"priors": {"R0": 1.5}}, "half-width"),
    ],
)
def test_bad_requests_are_refused(kw, match):
    with pytest.raises(QuantitativeError, match=match):
        analyse(_case(2.0), **kw)


def test_cli_scenario_adds_the_quantitative_part(tmp_path):
    from counterfault.cli import app

    src = load_scenario("overheating")
    path = tmp_path / "short.toml"
    text = (
        __import__("importlib.resources").resources.files("counterfault")
        / "scenarios"
        / "overheating.toml"
    ).read_text()
    path.write_text(text.replace("duration = 1200.0", "duration = 5.0"))
    assert src.duration == 1200.0
    r = CliRunner().invoke(app, ["isolability", str(path), "--sensors", "i,theta", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    q = d["quantitative"]
    assert q["duration"] == 5.0 and q["lambda"] == pytest.approx(24.031, abs=1e-3)
    assert {p["faults"][0] + "+" + p["faults"][1] for p in q["pairs"]} >= {"FMF1+FMF2"}


def test_a_fault_that_begins_mid_run_is_told_from_a_healthy_parameter_by_its_onset():
    # the three-tank's pump-gain loss from the start is a pump gain inside its prior: its size
    # with priors is the prior's (sqrt(lambda) sd); from mid-run its onset sets it apart
    case = load_scenario("three-tank").case()
    case = replace(case, options=replace(case.options, duration=600.0))
    q0 = analyse(case, faults=["F_P1"], onsets=0.0)
    q1 = analyse(case, faults=["F_P1"], onsets={"F_P1": 300.0})
    assert q1.onsets["F_P1"] == 300.0 and q0.onsets["F_P1"] == 0.0
    assert q0.signature("F_P1").nuisance > 0.999
    assert q1.signature("F_P1").mds < 0.05 * q0.signature("F_P1").mds
    assert any("F_P1 from 300 s" in n for n in q1.notes)
    with pytest.raises(QuantitativeError, match="onsets.F_P1 must be a time within the run"):
        analyse(case, faults=["F_P1"], onsets=600.0)
