"""Diagnosis from a log: detection, isolation over fault sets, novelty, the CLI.

The logs are simulated (the motor's Table 2 test shortened to 300 s with the load step at
150 s, the paper's sensor noise) and handed over as measured channels only.  One detection
calibration (3 simulated healthy logs) serves every motor diagnosis of the module; the
threshold is never below the Wilks-Bonferroni bound, so 3 logs suffice for a test.

Why these faults: FMF1 at 30 k_r0 (the paper's size) is far above its minimum detectable size
and isolable from every other fault with the sensors u, i, theta, T_h, so the posterior of
{FMF1} must exceed 0.9; a log from outside the plant's model must make every hypothesis fail
the adequacy check and the answer be "not explained"; the out-of-model log tested is a load
step 5 s later than declared.  A 3 % gain error of the
current sensor is NOT caught on this short log: it passes for a brush drop (pinned below).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from counterfault.abduction.log import Channel, Log
from counterfault.cli import app
from counterfault.diagnosis.diagnose import (
    DiagnosisError,
    calibrate,
    diagnose,
)
from counterfault.io.scenario import load_scenario
from counterfault.scm.interventions import Fault
from counterfault.sim.engine import simulate

KEYS = {"detection", "hypotheses", "marginals", "map", "credible_set", "isolability"}
KEYS |= {"explained"}


def _short():
    sc = load_scenario("overheating")
    load = sc.load.model_copy(update={"time": 150.0})
    return sc.model_copy(update={"duration": 300.0, "load": load})


def _run(case, faults, seed=None):
    res = simulate(
        case.plant,
        [replace(case.factual, faults=tuple(faults))],
        controller=case.controller,
        exogenous=case.exogenous,
        options=replace(case.options, record_rate=1000.0),
        sensors=case.sensors,
        seeds=(case.seed if seed is None else seed,),
        nominal=case.nominal,
    )
    return res, Log.from_result(res, 0)


@pytest.fixture(scope="module")
def case():
    return _short().case()


@pytest.fixture(scope="module")
def cal(case):
    return calibrate(case, calibration_logs_n=3, rate=1000.0)


@pytest.fixture(scope="module")
def fmf1(case):
    return _run(case, [Fault("FMF1", 30.0 * case.nominal["k_r"])])


def test_a_healthy_log_is_not_detected_and_healthy_is_most_probable(case, cal):
    _, log = _run(case, [], seed=11)
    d = diagnose(case, log, max_faults=1, calibration=cal)
    assert not d.detection.detected, d.detection
    assert d.explained and d.map == ()
    assert d.detection.p_healthy > 0.5
    assert max(d.marginals.values()) < 0.5


def _check_fmf1(case, d, n_hypotheses):
    assert d.detection.detected and d.detection.statistic > 10 * d.detection.threshold
    assert d.explained and d.map == ("FMF1",)
    top = d.hypotheses[0]
    assert top.faults == ("FMF1",) and top.posterior > 0.9 and top.adequate
    size, sd = top.sizes["FMF1"]
    assert abs(size - 30.0 * case.nominal["k_r"]) <= 3.0 * sd
    e = d.estimates["FMF1"]  # fitted again with the model forms: the same values, bit for bit
    assert (e.faults["FMF1"].magnitude, e.faults["FMF1"].sd) == (size, sd)
    assert e.model_forms["three_node"]["probability"] < 0.5
    assert d.marginals["FMF1"] > 0.9 and d.credible_set[0] == ("FMF1",)
    assert len(d.hypotheses) == n_hypotheses
    assert abs(sum(h.posterior for h in d.hypotheses) - 1.0) < 1e-9


def test_a_single_fault_is_detected_and_isolated(case, cal, fmf1):
    d = diagnose(case, fmf1[1], max_faults=1, calibration=cal)
    # 1 healthy + the six faults the reduced model can size
    _check_fmf1(case, d, 7)
    assert any("FMF3, FMF4" in n for n in d.notes)  # what was left out is said
    # isolation after detection: the hypotheses are weighed given that a fault is present, the
    # healthy plant's unconditional posterior stays in detection.p_healthy
    assert next(h for h in d.hypotheses if h.faults == ()).posterior == 0.0
    assert 0.0 <= d.detection.p_healthy < 1e-6
    assert any("weighed given that a fault is" in n for n in d.notes)
    assert any("whole log" in n for n in d.notes)  # and that onsets were not estimated
    # a demagnetisation inside the +-25 % tolerance of k cannot show: said, not taken as absence
    assert any("FEF4" in n and "no evidence of absence" in n for n in d.notes)
    # the JSON: the keys, serialisable
    j = json.loads(json.dumps(d.to_dict()))
    assert KEYS <= set(j)
    assert set(j["detection"]) >= {"statistic", "threshold", "design_false_alarm_rate"} | {
        "p_healthy"
    }
    assert j["detection"]["design_false_alarm_rate"] == 0.01
    h = j["hypotheses"][0]
    assert set(h) >= {"faults", "posterior", "log_evidence", "sizes", "onsets", "adequate"}
    assert set(j["isolability"]) >= {"classes", "matrix", "notes"}
    assert j["map"] == ["FMF1"]
    assert "FMF1" in repr(d) and "<b>" in d._repr_html_()
    # only the reported hypothesis has its model forms weighed (one more fit each)
    assert d.estimates["healthy"].model_forms == {}
    with pytest.raises(ValueError, match="posteriors must sum to 1"):
        replace(d, hypotheses=d.hypotheses * 2)


def test_a_single_fault_is_isolated_among_the_pairs(case, cal, fmf1):
    d = diagnose(case, fmf1[1], max_faults=2, calibration=cal)
    # 1 healthy + 6 single + 15 pairs among the six faults the reduced model can size
    _check_fmf1(case, d, 22)


def test_with_onsets_the_motor_diagnosis_says_since_when(case):
    # a resistance step of 0.03 ohm (0.7 prior sd: inside the healthy tolerance, so a
    # whole-log diagnosis cannot tell it from a healthy R0) from 120 s: with the onsets
    # estimated it is FEF1, from 120 s within three sd (and that sd under a bin), the size
    # within three sd; the calibration is made with onsets too (a higher threshold: the
    # onset's freedom), and the note about whole-log faults is gone
    cal_on = calibrate(case, calibration_logs_n=3, rate=1000.0, fit_onsets=True)
    _, log = _run(case, [Fault("FEF1", 0.03, 120.0)], seed=5)
    d = diagnose(case, log, max_faults=1, calibration=cal_on, fit_onsets=True)
    assert d.detection.detected and d.explained and d.map == ("FEF1",), d.lines()
    top = d.hypotheses[0]
    (size, sd), (onset, onset_sd) = top.sizes["FEF1"], top.onsets["FEF1"]
    assert abs(size - 0.03) <= 3.0 * sd and abs(onset - 120.0) <= 3.0 * onset_sd < 3.0
    assert top.posterior > 0.9
    assert not any("whole log" in n for n in d.notes)
    assert json.loads(json.dumps(d.to_dict()))["hypotheses"][0]["onsets"]["FEF1"]["onset_s"]
    with pytest.raises(DiagnosisError, match="calibration: made for other"):
        diagnose(case, log, max_faults=1, calibration=cal_on, fit_onsets=False)


def test_a_sector_brush_drop_below_the_bin_mean_bound_is_found_by_the_gate_contrast(case, cal):
    # FEF3 = 20 mV, about half its minimum detectable size in 1 s bin means of a 1 kHz log
    # (38 mV: the bin mean sees the drop only through the sector's share of a turn, 1/18); the
    # voltage balance inside the sector minus outside sees it whole, against the protocol's
    # healthy contrast measured on the calibration logs (their leave-one-out offsets judged
    # the calibration's own logs)
    assert set(cal.offsets) == {"gate", "gate_var"}
    off = np.array(cal.offsets["gate"])
    assert off.size == 300 and np.isfinite(off[5:]).all()
    _, log = _run(case, [Fault("FEF3", 0.02)], seed=23)
    d = diagnose(case, log, max_faults=2, calibration=cal)
    assert d.detection.detected and d.explained and d.map == ("FEF3",), d.hypotheses[:3]
    top = d.hypotheses[0]
    size, sd = top.sizes["FEF3"]
    assert abs(size - 0.02) <= 3.0 * sd and sd < 0.002  # 20 mV to within 3 sd, sd under 2 mV
    assert d.marginals["FEF2"] < 0.05  # a constant drop would shift every sample alike
    # the gate channel is fitted (298 bins after the 2 s start-up) and white at the answer:
    # its normalised RMS residual within 0.8-1.25 (chi-square with ~298 dof: sd ~0.04)
    fit = d.estimates["FEF3"].fit
    assert "g" in fit and 0.8 < fit["g"] < 1.25, fit
    assert any("sector-gate contrast" in n for n in d.notes)


def test_a_healthy_fit_stuck_far_above_the_single_faults_is_fitted_again(case, cal, monkeypatch):
    # the healthy plant is every hypothesis with its faults at zero: its chi-square can be no
    # lower than theirs. A healthy fit that stalls (made here: its first fit reports a chi-square
    # of 1e9) would be a detection of any log; it is fitted again from the best single fault
    import counterfault.abduction.estimate as est_mod

    real = est_mod.abduce_problem
    calls = {"stuck": 0}

    def stuck_first(plant, template, *a, **kw):
        e = real(plant, template, *a, **kw)
        if not template.faults and kw.get("warm_start") is None and not calls["stuck"]:
            calls["stuck"] += 1
            return replace(e, chi2=1e9)
        return e

    monkeypatch.setattr(est_mod, "abduce_problem", stuck_first)
    _, log = _run(case, [], seed=11)
    d = diagnose(case, log, max_faults=1, calibration=cal)
    assert calls["stuck"] == 1
    assert not d.detection.detected and d.detection.statistic < cal.threshold, d.detection
    assert d.map == ()


def test_a_log_from_outside_the_model_is_not_explained(case, cal):
    # the load stepped 5 s later than the protocol declares: no fault of the plant moves the
    # current for 5 s and back, so no hypothesis fits and none is offered as the answer
    sc = _short()
    late = sc.model_copy(update={"load": sc.load.model_copy(update={"time": 155.0})}).case()
    _, log = _run(late, [])
    d = diagnose(case, log, max_faults=1, calibration=cal)
    assert d.detection.detected
    assert not d.explained and d.map is None
    assert not any(h.adequate for h in d.hypotheses)
    assert "not explained by the plant's faults" in d.verdict()
    assert any("not explained by the plant's faults" in n for n in d.notes)
    assert d.to_dict()["explained"] is False and d.to_dict()["map"] is None
    # the limits rise only to what the protocol's own healthy fits leave: on a protocol whose
    # healthy logs left a misfit this large, the same log would not be novelty (the misfit
    # measured once per protocol, here set by hand), and the notes say what was accepted
    worst = min(h.worst_residual for h in d.hypotheses)
    loose = replace(cal, healthy_rms=worst, healthy_structure=1e6)
    assert loose.adequacy_limits(3.0, 3.0) == (1.25 * worst, 1.25e6)
    assert cal.adequacy_limits(3.0, 3.0) == (3.0, 3.0)  # in-model healthy fits: the defaults
    d2 = diagnose(case, log, max_faults=1, calibration=loose)
    assert d2.explained and any("adequacy on this protocol" in n for n in d2.notes)


def test_a_current_sensor_gain_error_is_taken_for_a_brush_drop_on_a_short_log(case, cal):
    # a known limit, pinned so that a change shows: on 300 s at one speed a 3 % gain error
    # of the current sensor looks like a brush drop (FEF2) and the fit explains the log
    _, log = _run(case, [])
    c = log.channels["i"]
    bad = replace(log, channels={**log.channels, "i": Channel(c.t, 1.03 * c.values, c.unit)})
    d = diagnose(case, bad, max_faults=1, calibration=cal)
    assert d.detection.detected and d.map == ("FEF2",)


def test_the_calibration_cache_reuses_a_threshold_only_for_the_same_test(
    case, cal, tmp_path, monkeypatch
):
    import counterfault.diagnosis.diagnose as dg

    made = []

    def fake(ctx, n, rate, false_alarm):
        made.append((n, rate))
        return cal

    monkeypatch.setattr(dg, "_calibrate", fake)
    first = calibrate(case, calibration_logs_n=3, rate=1000.0, calibration_cache=tmp_path)
    again = calibrate(case, calibration_logs_n=3, rate=1000.0, calibration_cache=tmp_path)
    assert made == [(3, 1000.0)] and first == cal  # the second one was read back
    assert again.statistics == cal.statistics and again.threshold == cal.threshold
    assert dict(again.nominal) == dict(cal.nominal) and again.method == cal.method
    # another rate, number of logs or prior is another calibration
    calibrate(case, calibration_logs_n=3, rate=500.0, calibration_cache=tmp_path)
    calibrate(case, calibration_logs_n=4, rate=1000.0, calibration_cache=tmp_path)
    calibrate(
        case, calibration_logs_n=3, rate=1000.0, calibration_cache=tmp_path, tolerances={"R0": 0.1}
    )
    assert made[1:] == [(3, 500.0), (4, 1000.0), (3, 1000.0)]
    assert len(list(tmp_path.glob("*.json"))) == 4
    # a damaged file is ignored and rewritten
    for p in tmp_path.glob("*.json"):
        p.write_text("{not json")
    calibrate(case, calibration_logs_n=3, rate=1000.0, calibration_cache=tmp_path)
    assert len(made) == 5


def test_bad_arguments_are_refused_naming_them(case, cal, fmf1):
    log = fmf1[1]
    with pytest.raises(DiagnosisError, match="max_faults 9: plant 'dc_motor' has only 8"):
        diagnose(case, log, max_faults=9, calibration=cal)
    with pytest.raises(DiagnosisError, match=r"sensors \['nope'\]"):
        diagnose(case, log, sensors=["nope"], calibration=cal)
    with pytest.raises(DiagnosisError, match="prior_probability"):
        diagnose(case, log, prior_probability=1.5, calibration=cal)
    with pytest.raises(DiagnosisError, match="at least 3 simulated healthy logs"):
        diagnose(case, log, calibration_logs_n=2)
    short = replace(case, options=replace(case.options, duration=5.0))
    with pytest.raises(DiagnosisError, match="at least 10 are needed"):
        diagnose(short, log, calibration=cal)
    other = replace(cal, nominal={**cal.nominal, "k": 1.0})
    with pytest.raises(DiagnosisError, match="calibration: made for other"):
        diagnose(case, log, calibration=other)


def test_the_calibration_fits_give_the_same_threshold_on_one_thread_and_on_two(
    case, cal, monkeypatch
):
    # the calibration fits its logs on threads of their own (each log's fits independent,
    # the thermal memo per thread): the statistics, offsets and threshold must be the same
    # doubles as one thread's
    import counterfault.diagnosis.diagnose as dg

    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(dg, "_fit_threads", lambda t=threads: t)
        runs[threads] = calibrate(case, calibration_logs_n=3, rate=1000.0)
    for c in (runs[1], runs[2]):
        assert c.statistics == cal.statistics and c.threshold == cal.threshold
        assert c.offsets.keys() == cal.offsets.keys()
        for k in c.offsets:
            assert np.array_equal(c.offsets[k], cal.offsets[k], equal_nan=True)
        assert (c.chi2_scale, c.healthy_rms, c.healthy_structure) == (
            cal.chi2_scale,
            cal.healthy_rms,
            cal.healthy_structure,
        )


def test_the_calibration_logs_are_the_same_on_one_thread_and_on_two(monkeypatch):
    # calibration_logs runs its batches on threads of their own (one engine thread each, a
    # whole number of vector widths): a world's bits do not depend on its batch or lane, so
    # 9 logs made in pieces on two threads must equal those made in turn on one, bit for bit
    # (the memory cap set low, so that the pieces are also smaller than the logs' count)
    import numba

    import counterfault.diagnosis.diagnose as dg
    from counterfault.plants import dc_motor_abduction as rm

    case = load_scenario("overheating").model_copy(update={"duration": 5.0}).case()
    tol = rm.tolerances()
    before = numba.get_num_threads()
    runs = {}
    try:
        for threads, cap in ((1, 1e12), (2, 4e6)):
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            monkeypatch.setattr(dg, "CALIBRATION_BYTES", cap)
            runs[threads] = dg.calibration_logs(case, tol, 9, 1000.0)
    finally:
        numba.set_num_threads(before)
    assert len(runs[1]) == len(runs[2]) == 9
    for a, b in zip(runs[1], runs[2], strict=True):
        assert set(a.channels) == set(b.channels)
        for c in a.channels:
            assert np.array_equal(a.channels[c].values, b.channels[c].values), c
            assert np.array_equal(a.channels[c].t, b.channels[c].t), c
    # different logs: each world its parameters and noise
    assert not np.array_equal(runs[1][0].channels["i"].values, runs[1][1].channels["i"].values)


def _short_toml() -> str:
    import re

    from counterfault.io.builtin import builtin_path

    text = builtin_path("overheating").read_text()
    text = re.sub(r"(?m)^duration = .*$", "duration = 300.0", text)
    text = re.sub(r"(?m)^time = 600.0.*$", "time = 150.0", text)
    assert "duration = 300.0" in text and "time = 150.0" in text
    return text


def test_cli_diagnose_writes_json_and_refuses_bad_input(tmp_path, fmf1):
    res, _ = fmf1
    traj = tmp_path / "log.parquet"
    res.frame(0).to_parquet(traj)
    scen = tmp_path / "short.toml"
    scen.write_text(_short_toml())
    runner = CliRunner()
    for args, why in [
        (["--max-faults", "9"], "has only 8 faults"),
        (["--calibration-logs", "1"], "at least 3"),
        (["--method", "fast"], "method must be 'auto', 'reduced', 'generic' or 'replay'"),
    ]:
        bad = tmp_path / "bad"
        r = runner.invoke(app, ["diagnose", str(scen), str(traj), *args, "--out", str(bad)])
        assert r.exit_code == 2, r.output
        assert why in r.output and "Traceback" not in r.output
        assert not bad.exists()  # nothing written
    # the built-in scenario lasts 1200 s: a 300 s log is too short for it
    r = runner.invoke(app, ["diagnose", "overheating", str(traj)])
    assert r.exit_code == 2 and "Traceback" not in r.output
    out = tmp_path / "out"
    cache = ["--calibration-cache", str(tmp_path / "cal")]
    r = runner.invoke(
        app,
        ["diagnose", str(scen), str(traj), "--max-faults", "1", "--calibration-logs", "3"]
        + cache
        + ["--json", "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert KEYS <= set(d) and d["map"] == ["FMF1"] and d["explained"]
    assert (out / "diagnosis.json").exists() and (out / "diagnosis.txt").exists()
    assert any("stored in the calibration cache" in n for n in d["notes"])
    assert len(list((tmp_path / "cal").glob("*.json"))) == 1
    # the same test protocol again: the threshold is reused, and the output says so
    r = runner.invoke(
        app,
        ["diagnose", str(scen), str(traj), "--max-faults", "1", "--calibration-logs", "3"] + cache,
    )
    assert r.exit_code == 0, r.output
    assert "reused from the calibration cache" in r.output
    assert f"threshold {d['detection']['threshold']:.4g}" in r.output


@pytest.fixture(scope="module")
def mixed(case, cal, fmf1):
    """The verdicts mixed over the diagnosis of the FMF1 log (single faults, 2 samples)."""
    from counterfault.diagnosis.mixed import explain_over_diagnosis

    d = diagnose(case, fmf1[1], max_faults=1, calibration=cal)
    return d, explain_over_diagnosis(case, fmf1[1], diagnosis=d, samples=2)


def test_verdicts_mixed_over_the_diagnosis(case, mixed):
    d, mx = mixed
    assert abs(sum(mx.weights.values()) - 1.0) < 1e-9 and mx.left_out < 0.05
    assert set(mx.weights) <= {"+".join(H) or "healthy" for H in d.credible_set}
    keys = {(v.removed, v.symptom) for v in mx.verdicts}
    assert {(tuple(S), "winding_overheat") for S in case.removals} <= keys
    for v in mx.verdicts:
        assert v.probability == pytest.approx(sum(w * p for w, p in v.per_hypothesis.values()))
    # the FMF1 hypothesis' own verdicts are the mixed ones' main term
    single = mx.explanations["FMF1"]
    got = {(tuple(p.verdict.removed), p.verdict.symptom): p.probability for p in single.verdicts}
    v = next(v for v in mx.verdicts if v.removed == ("FMF1",) and v.symptom == "winding_overheat")
    assert v.per_hypothesis["FMF1"][1] == got[(("FMF1",), "winding_overheat")]
    assert json.loads(json.dumps(mx.to_dict()))["verdicts"]


def test_the_report_of_verdicts_over_a_diagnosis(case, mixed, tmp_path):
    """explain --candidates auto's report.html: the mixed verdicts right after the case, then
    the diagnosis as its own report shows it; the table's numbers are the Python-formatted
    probabilities; the page embeds the same JSON as result.json."""
    import re

    from report_pages import embedded

    from counterfault.display.text import fmt_number
    from counterfault.report.html import write_report

    _, mx = mixed
    path = write_report(mx, tmp_path / "report.html", case=case, description="<b>x</b>")
    text = path.read_text()
    ids = re.findall(r'<section[^>]*id="([^"]+)"', text)
    assert ids[:3] == ["case", "verdicts", "answer"], ids
    assert "<b>x</b>" not in text and "&lt;b&gt;x&lt;/b&gt;" in text
    data = embedded(path)
    assert data["result"] == json.loads(json.dumps(mx.to_dict()))
    table = text[text.index('id="mixed-table"') :]
    for v in mx.verdicts:
        key = "+".join(v.removed)
        row = re.search(rf'<tr data-key="{re.escape(key)}">(.*?)</tr>', table).group(1)
        cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
        assert cells[2] == fmt_number(v.probability), (key, cells)
        for h, col in zip(mx.weights, cells[3:], strict=True):
            assert col == fmt_number(v.per_hypothesis[h][1]), (key, h, cells)


def test_cli_explain_candidates_refuses_unknown_faults(tmp_path, fmf1):
    res, _ = fmf1
    traj = tmp_path / "log.parquet"
    res.frame(0).to_parquet(traj)
    scen = tmp_path / "short.toml"
    scen.write_text(_short_toml())
    r = CliRunner().invoke(app, ["explain", str(scen), "--candidates", "auto"])
    assert r.exit_code == 2 and "--candidates needs --log" in r.output
    for extra in (["--calibration-cache", str(tmp_path / "c")], ["--no-calibration-cache"]):
        r = CliRunner().invoke(app, ["explain", str(scen), "--log", str(traj), *extra])
        assert r.exit_code == 2 and "need --candidates auto" in r.output, r.output
        assert not (tmp_path / "c").exists()
    r = CliRunner().invoke(
        app,
        ["explain", str(scen), "--log", str(traj), "--candidates", "auto"]
        + ["--calibration-cache", str(tmp_path / "c"), "--no-calibration-cache"],
    )
    assert r.exit_code == 2 and "exclude each other" in r.output
    r = CliRunner().invoke(
        app, ["explain", str(scen), "--log", str(traj), "--candidates", "FEF4,NOPE"]
    )
    assert r.exit_code == 2 and "NOPE" in r.output and "Traceback" not in r.output


def _three_tank_log(faults, parameters=None, seed=None):
    """The built-in three-tank scenario with ``faults`` over 600 s, its case and the log of
    its factual world (``parameters`` replacing some of its values) recorded at 10 Hz."""
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    from counterfault.io.builtin import builtin_path
    from counterfault.io.scenario import parse_scenario

    data = tomllib.loads(builtin_path("three-tank").read_text())
    data["faults"] = faults
    data["duration"] = 600.0
    data.pop("robustness", None)
    case = parse_scenario(data).case()
    world = replace(case.factual, parameters={**case.factual.parameters, **(parameters or {})})
    res = simulate(
        case.plant,
        [world],
        controller=case.controller,
        exogenous=case.exogenous,
        options=replace(case.options, record_rate=10.0),
        sensors=case.sensors,
        seeds=(case.seed if seed is None else seed,),
        nominal=case.nominal,
    )
    return case, Log.from_result(res, 0)


@pytest.mark.slow
def test_a_three_tank_leak_is_found_with_its_onset():
    # the generic estimator with onsets: about 6 minutes on 2 busy cores (600 s, 3 healthy
    # logs, single faults)
    case, log = _three_tank_log([{"id": "F_L3", "relative": 0.4, "start": 200.0}])
    d = diagnose(case, log, max_faults=1, calibration_logs_n=3)
    assert d.method == "generic" and d.detection.detected
    assert d.map == ("F_L3",) and d.hypotheses[0].posterior > 0.9
    onset, sd = d.hypotheses[0].onsets["F_L3"]
    assert abs(onset - 200.0) <= max(3.0 * sd, 0.5)


@pytest.mark.slow
def test_a_pump_gain_loss_is_found_at_its_onset_when_the_healthy_parameters_are_off():
    # the healthy parameters drawn within their priors (written out): judged at the prior
    # centres, the onset grid put a pump-gain loss from 200 s at 26 s (a loss from the start
    # stands in for the pump gain's offset) and the fit was not adequate; the second grid
    # from the diagnosis' healthy fit finds it (about a minute on 2 cores)
    drawn = {
        "A": 0.018913, "S_n": 4.4605e-05, "az13": 0.49417, "az32": 0.51989, "az20": 0.52709,
        "k_p1": 0.75075, "k_p2": 1.2367,
    }  # fmt: skip
    case, log = _three_tank_log(
        [{"id": "F_P1", "magnitude": 0.0125, "start": 200.0}], drawn, seed=943883
    )
    d = diagnose(case, log, max_faults=1, calibration_logs_n=3)
    assert d.explained and d.map == ("F_P1",)
    h = next(h for h in d.hypotheses if h.faults == ("F_P1",))
    onset, sd = h.onsets["F_P1"]
    assert abs(onset - 200.0) <= max(3.0 * sd, 0.5)
    size, size_sd = h.sizes["F_P1"]
    assert abs(size - 0.0125) <= 3.0 * size_sd


def test_the_api_diagnoses_a_frame(fmf1, cal):
    import counterfault as cf

    d = cf.diagnose(_short(), fmf1[0].frame(0), max_faults=0, calibration=cal)
    assert isinstance(d, cf.Diagnosis) and len(d.hypotheses) == 1
    # with no fault allowed, the FMF1 log is detected: the healthy fit, which matches the data
    # only with k_r 30 times its nominal value, is no explanation
    assert d.detection.detected and not d.explained and d.map is None
    assert any("a fault is detected, yet the healthy plant" in n for n in d.notes)
    # a method given is used, not dropped: the generic estimator's candidates are all eight
    # faults, so the reduced model's calibration is refused for it
    with pytest.raises(DiagnosisError, match="calibration: made for other"):
        cf.diagnose(_short(), fmf1[0].frame(0), max_faults=0, calibration=cal, method="generic")


def test_cli_explain_with_an_explicit_candidate_set(tmp_path, fmf1):
    res, _ = fmf1
    traj = tmp_path / "log.parquet"
    res.frame(0).to_parquet(traj)
    scen = tmp_path / "short.toml"
    scen.write_text(_short_toml())
    r = CliRunner().invoke(
        app,
        ["explain", str(scen), "--log", str(traj), "--candidates", "FMF1", "--samples", "2"]
        + ["--json", "--no-html"],
    )
    assert r.exit_code == 0, r.output
    assert list(json.loads(r.stdout)["abduction"]["faults"]) == ["FMF1"]


def test_the_tempering_of_a_protocol_is_its_threshold_over_the_regular_bound(case, cal):
    from scipy.stats import chi2

    bound = chi2.ppf(1.0 - cal.false_alarm / len(cal.alternatives), 1)
    assert cal.wilks_bound == pytest.approx(bound, rel=1e-12)
    assert cal.threshold >= bound  # never below it, so the tempering is at least 1
    assert cal.tempering == pytest.approx(cal.threshold / bound, rel=1e-12)
    assert replace(cal, threshold=10.0 * bound).tempering == pytest.approx(10.0, rel=1e-12)


def test_at_one_speed_and_one_load_a_healthy_log_stays_healthy_under_the_tempering(case, cal):
    # 2000 rpm and 120 mNm throughout, the healthy parameters drawn inside the +-25 % prior
    # (drawn once, written out): the reduced model's healthy fit leaves chi-square that FEF4 +
    # FMF2 take (GLR 123 against the load-step protocol's regular 9.9), the detection test is
    # not fooled (this protocol's healthy logs set its threshold, 187 over 20 logs in the
    # harness), and the posterior must not be either: tempered by threshold / bound, healthy
    sc = _short().model_copy(update={"load": {"kind": "constant", "value": 0.12}})
    const = sc.case()
    drawn = {
        "R0": 0.3254, "L": 8.171e-05, "k": 0.02362, "J": 1.344e-05, "alpha_cu": 0.003481,
        "tau_C": 0.002501, "k_r": 1.705e-06, "tau_S": 0.001198, "omega_C": 5.925,
        "R_wh": 1.984, "R_ha": 3.629, "C_w": 25.99, "C_h": 208.6, "eta_h": 1.19,
    }  # fmt: skip
    res = simulate(
        const.plant,
        [replace(const.factual, parameters={**const.factual.parameters, **drawn})],
        controller=const.controller,
        exogenous=const.exogenous,
        options=replace(const.options, record_rate=1000.0),
        sensors=const.sensors,
        seeds=(1001,),
        nominal=const.nominal,
    )
    log = Log.from_result(res, 0)
    regular = replace(cal, threshold=cal.wilks_bound)  # a protocol without the spread
    spread = replace(cal, threshold=187.0)
    d0 = diagnose(const, log, max_faults=2, calibration=regular)
    assert d0.detection.statistic > 50.0 and d0.map not in (None, ())  # the trap
    d1 = diagnose(const, log, max_faults=2, calibration=spread)
    assert not d1.detection.detected
    assert d1.map == () and d1.detection.p_healthy > 0.9
    assert any("divides every chi-square by" in n for n in d1.notes)
