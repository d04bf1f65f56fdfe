"""Estimation from a measured log: recovery, identifiability labels, adequacy, interfaces.

The logs are simulated (the scenario's own plant, the paper's sensor noise) and handed to
the estimator as measured channels only (``Log.from_result``: no true state).  To keep the
suite fast the Table 2 scenario is shortened to 300 s with the load step at 150 s.

Tolerances and why:

* k_eff: the load step gives k = dM_L / di.  The 1 s bin mean of i has a standard error of
  ~1.6 mA (sigma_i = 0.02 A and the PI loop's ripple over 1000 samples), so 150 bins each
  side give di to ~0.2 mA of 2.0 A: k to ~1e-4 relative.  The test asks 1e-3 (0.1 %) and
  that the error lies within 4 of the estimate's own standard deviations.
* R_cold: the first bins (ambient winding) give u = R i + k omega with u's bin mean to
  ~2 mV of 1.7 V: ~1e-3 relative; the test asks 0.3 % and 4 reported sd.
* T_w: the resistance method sees alpha (T_w - T_ref) only, so the estimated rise scales with
  the error of alpha, which only the thermal link to the measured T_h pins down; over 300 s
  (a third of the housing's time constant) alpha comes out to ~3 % (its reported sd), i.e.
  ~1.2 K of the 40 K rise.  The test asks an RMS error below 1.5 K and that the 95 % band
  covers at least 90 % of the bins (on the 1200 s log of docs/abduction.md: 0.11 K RMS).
"""

from __future__ import annotations

import json
import re
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from counterfault.abduction.counterfactual import explain_log
from counterfault.abduction.estimate import AbductionError, InadequateModel, abduce
from counterfault.abduction.log import Channel, Log
from counterfault.cli import app
from counterfault.io.scenario import load_scenario
from counterfault.responsibility.analysis import simulate_comparison
from counterfault.scm.interventions import Fault

K0 = 0.0302
R0 = 0.299


def _short():
    sc = load_scenario("overheating")
    load = sc.load.model_copy(update={"time": 150.0})
    return sc.model_copy(update={"duration": 300.0, "load": load})


def _log_of(case, world):
    res = simulate_comparison(case, [world], replace(case.options, record_rate=1000.0))
    return res, Log.from_result(res, 0)


@pytest.fixture(scope="module")
def scenario():
    return _short()


@pytest.fixture(scope="module")
def case(scenario):
    return scenario.case()


@pytest.fixture(scope="module")
def logged(case):
    return _log_of(case, case.factual)


@pytest.fixture(scope="module")
def estimate(case, logged):
    return abduce(case, logged[1])


def test_the_compiled_bin_means_are_those_of_numpys_bincount():
    # the motor's features bin 1.2 million samples a channel a dozen times; the compiled
    # binning adds each bin's samples in their order, as np.bincount does: the same doubles
    # (samples before t0, past the last bin and on bin edges included)
    from counterfault.plants.dc_motor_abduction import _bin_mean, _held_index

    rng = np.random.default_rng(4)
    for n, m, t0, B in ((12, 1000, 0.0, 1.0), (50, 20_000, 0.3, 0.7), (1200, 200_000, 0.0, 1.0)):
        t = np.sort(
            np.concatenate([rng.uniform(t0 - 0.5, t0 + n * B + 0.5, m), t0 + B * np.arange(5)])
        )
        x = rng.normal(3.0, 2.0, t.size)
        k = np.floor((t - t0) / B).astype(np.int64)
        ok = (k >= 0) & (k < n)
        cnt = np.bincount(k[ok], minlength=n).astype(float)
        s = np.bincount(k[ok], weights=x[ok], minlength=n)
        s2 = np.bincount(k[ok], weights=x[ok] ** 2, minlength=n)
        mean, var, c = _bin_mean(t, x, t0, B, n)
        with np.errstate(invalid="ignore", divide="ignore"):
            assert np.array_equal(mean, s / cnt, equal_nan=True)
            assert np.array_equal(var, np.maximum(s2 / cnt - (s / cnt) ** 2, 0.0), equal_nan=True)
        assert np.array_equal(c, cnt)
    # one time base: every sample is its own held sample; two: the last one at or before
    t = np.arange(10) * 1e-3
    assert np.array_equal(np.arange(10)[_held_index(t, t.copy())], np.arange(10))
    assert list(_held_index(t[::2], t)) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]


def test_the_log_holds_measured_channels_only(logged):
    _, log = logged
    assert set(log.channels) == {"u", "i", "theta", "omega", "T_h"}
    assert "T_w" not in log.channels and "T_w" not in log.inputs


def test_given_a_simulated_log_when_estimated_then_k_eff_and_r_cold_are_recovered(estimate):
    k = estimate.parameters["k"]
    k_true = 0.95 * K0  # FEF4 = 0.05 k0
    assert abs(k.estimate / k_true - 1) < 1e-3
    assert abs(k.estimate - k_true) < 4 * k.sd
    r = estimate.parameters["R0"]  # ambient start: R_cold = R0 (T_a = T_ref)
    assert abs(r.estimate / R0 - 1) < 3e-3
    assert abs(r.estimate - R0) < 4 * r.sd


def test_the_hidden_winding_temperature_is_recovered_and_its_band_covers_it(estimate, logged):
    res, _ = logged
    t, tw = res.time, res.channel("T_w", 0)
    n = len(estimate.hidden_t)
    k = np.floor(t / estimate.bin_width).astype(int)
    true_bins = np.bincount(k[k < n], weights=tw[k < n], minlength=n) / np.bincount(
        k[k < n], minlength=n
    )
    est = estimate.hidden["T_w"]
    assert np.sqrt(np.mean((est[1] - true_bins) ** 2)) < 1.5
    assert np.mean((est[0] <= true_bins) & (true_bins <= est[2])) >= 0.9
    assert np.all(est[0] <= est[1]) and np.all(est[1] <= est[2])


def test_the_smoothed_speed_at_the_bin_edges_is_that_of_the_full_moving_average():
    # only the samples the interpolation reads are averaged: the same doubles as np.convolve
    from counterfault.plants.dc_motor_abduction import _interp_smoothed

    rng = np.random.default_rng(1)
    for n, m in ((300_001, 200), (5000, 20), (1001, 7), (50, 1)):
        t = np.arange(n) * 1e-3
        w = 200.0 + 3.0 * rng.standard_normal(n) + np.sin(t)
        x = np.arange(0.0, t[-1] + 1e-9, 1.0)
        x = np.concatenate([x, [t[-1], t[-1] + 1.0, -1.0], x[:-1] + 0.37])
        full = np.convolve(w, np.ones(m) / m, mode="same") if m > 1 else w
        assert np.array_equal(_interp_smoothed(x, t, w, m), np.interp(x, t, full))


def _thermal_inputs(n=240):
    # bins of 1 s: a current step at a third of the run, a speed step at two thirds
    i2 = np.where(np.arange(n) < n // 3, 1.0, 25.0)
    w2 = np.where(np.arange(n) < 2 * n // 3, 400.0**2, 200.0**2)
    return i2, w2, np.full(n, 298.15)


def test_the_three_node_network_nests_the_two_node_one():
    # a middle node too light for MAX_SUB sub-steps is massless: the two-node network with
    # R_wh between winding and housing, the same steps in another order (rounding apart)
    from counterfault.plants import dc_motor_abduction as rm

    i2, w2, Ta = _thermal_inputs()
    n = i2.size
    par = (np.full(n, 0.3), 0.0039, 298.15, 1.93, 4.65, 22.2, 240.0, 0.2, np.full(n, 2e-6))
    Tw2, Th2 = rm._thermal_kernel()(*par, i2, w2, Ta, 298.15, 298.15, 1.0, 4)
    Tw3, Th3 = rm._thermal3_kernel()(*par, 1e-9, i2, w2, Ta, 298.15, 298.15, 1.0)
    assert np.max(np.abs(Tw3 - Tw2)) < 1e-10 and np.max(np.abs(Th3 - Th2)) < 1e-10


def test_the_three_node_network_agrees_with_an_independent_solver():
    # scipy's DOP853 at rtol 1e-10 on the same ODE with the bins' inputs held, the bin means
    # as the integral of T over the bin: the kernel's RK4 (h = B/sub) is far more accurate
    # than its bin mean (the trapezoid over its sub-steps, error h^2/12 T'' per bin: T'' up to
    # ~0.05 K/s^2 after the current step, h 0.25 s here: ~3e-4 K); measured 7e-5 K on T_w,
    # 5e-4 K asked.  R0 and k_r per bin, with a step each (a resistance fault from 100 s, a
    # viscous one from 200 s: faults that begin inside the log)
    from scipy.integrate import solve_ivp

    from counterfault.plants import dc_motor_abduction as rm

    i2, w2, Ta = _thermal_inputs()
    al, Tref, Rwh, Rha, Cw, Ch = 0.0039, 298.15, 1.93, 4.65, 22.2, 240.0
    R0 = np.where(np.arange(i2.size) < 100, 0.3, 0.4)
    eh, kv, sm = 0.2, np.where(np.arange(i2.size) < 200, 2e-6, 4e-5), 0.5
    Tw3, Th3 = rm._thermal3_kernel()(
        R0, al, Tref, Rwh, Rha, Cw, Ch, eh, kv, sm, i2, w2, Ta, 298.15, 298.15, 1.0
    )
    g = 2.0 / Rwh

    def rhs(t, y, k):
        Tw, Tm, Th = y[:3]
        dw = (i2[k] * R0[k] * (1 + al * (Tw - Tref)) - (Tw - Tm) * g) / Cw
        dm = ((Tw - Tm) - (Tm - Th)) * g / (sm * Cw)
        dh = (eh * kv[k] * w2[k] + (Tm - Th) * g - (Th - Ta[k]) / Rha) / Ch
        return [dw, dm, dh, Tw, Th]

    y = np.array([298.15, 298.15, 298.15, 0.0, 0.0])
    ref_w, ref_h = [], []
    for k in range(i2.size):
        sol = solve_ivp(rhs, (0.0, 1.0), y, method="DOP853", rtol=1e-10, atol=1e-10, args=(k,))
        y = sol.y[:, -1].copy()
        ref_w.append(y[3])
        ref_h.append(y[4])
        y[3:] = 0.0
    assert np.max(np.abs(Tw3 - np.array(ref_w))) < 5e-4
    assert np.max(np.abs(Th3 - np.array(ref_h))) < 5e-4
    assert np.ptp(Tw3) > 10.0  # the winding heats: the comparison is not of constants


def test_per_bin_parameters_that_are_constant_give_the_scalars_doubles(case, logged):
    # a timed fault makes R0 and k_r arrays of one value per bin; where they are constant
    # the thermal network, the model's bin means and its residuals are the same doubles as
    # with the scalars (the untimed fits' bits are unchanged)
    from counterfault.plants import dc_motor_abduction as rm

    est = abduce(case, logged[1], model_forms=False, band_samples=0)
    F = rm.features(
        logged[1],
        case.exogenous.profiles(case.plant),
        case.nominal,
        {"u": 0.0, "i": 0.0, "omega": 0.0, "T_h": 0.0},
        duration=case.options.duration,
    )
    v = est.values()
    n = F.t.size
    va = {**v, "R0": np.full(n, v["R0"]), "k_r": np.full(n, v["k_r"]), "k": np.full(n, v["k"])}
    for a, b in zip(rm.hidden(v, F).values(), rm.hidden(va, F).values(), strict=True):
        assert np.array_equal(a, b)
    ra, rb = rm.residuals(v, F), rm.residuals(va, F)
    assert all(np.array_equal(ra[c], rb[c]) for c in ra)
    # ... and a step moves the bins after it only
    step = {**va, "R0": np.where(np.arange(n) < 150, v["R0"], 1.2 * v["R0"])}
    hs = rm.hidden(step, F)["T_w"]
    h0 = rm.hidden(v, F)["T_w"]
    assert np.array_equal(hs[:150], h0[:150]) and np.all(hs[151:] > h0[151:])


def _onset_case(case, fault):
    world = replace(case.factual, faults=(fault,))
    return _log_of(case, world)[1]


@pytest.mark.parametrize(
    "fid, size, onset",
    [
        ("FEF1", 0.03, 120.0),  # a resistance step: 0.7 prior sd, seen only as a change
        ("FEF4", 0.003, 150.0),  # the motor constant, with the load step
        ("FMF1", 3e-5, 90.0),  # viscous friction 20x its healthy value
        ("FEF2", 0.05, 200.0),  # an additive brush drop
    ],
)
def test_the_reduced_model_estimates_an_onset_inside_the_log(case, fid, size, onset):
    # the analyst guesses half the size and the middle of the log: the onset comes out
    # within three sd of the truth (and that sd under a bin: these changes are hundreds of
    # the bin means' sd), the size within three sd, the healthy value from the bins before
    # the onset (data-determined), every channel adequate
    log = _onset_case(case, Fault(fid, size, onset))
    guess = replace(case.factual, faults=(Fault(fid, 0.5 * size, 150.0),))
    est = abduce(replace(case, factual=guess), log, fit_onsets=(fid,), model_forms=False)
    assert est.method == "reduced" and est.adequate, est.fit
    fe = est.faults[fid]
    assert abs(fe.onset - onset) <= 3.0 * fe.onset_sd and fe.onset_sd < 1.0, fe
    assert abs(fe.magnitude - size) <= 3.0 * fe.sd, fe
    assert fe.determined_by == "data" and fe.active, fe
    assert est.to_dict()["faults"][fid]["onset"] == fe.onset
    w = est.world()
    assert [(f.id, f.start) for f in w.faults] == [(fid, fe.onset)]


def test_a_declared_onset_is_taken_as_given_by_the_reduced_model(case):
    log = _onset_case(case, Fault("FEF1", 0.03, 120.0))
    guess = replace(case.factual, faults=(Fault("FEF1", 0.01, 120.0),))
    est = abduce(replace(case, factual=guess), log, model_forms=False)
    fe = est.faults["FEF1"]
    assert est.method == "reduced" and est.adequate and fe.onset is None
    assert abs(fe.magnitude - 0.03) <= 3.0 * fe.sd and fe.sd < 1e-3, fe
    # the whole-log reading of the same log is refused: the step is a misfit
    whole = replace(case.factual, faults=(Fault("FEF1", 0.01, 0.0),))
    assert not abduce(replace(case, factual=whole), log, model_forms=False).adequate


def test_an_in_model_log_keeps_the_two_node_bands(case, logged, estimate):
    # the model-form alternative (a third thermal node) is fitted and loses on a log of the
    # plant's own model: its probability small, the band (the test above) still covering
    mf = estimate.model_forms["three_node"]
    assert mf["probability"] < 0.1 and mf["log_bayes_factor"] < -2.0
    assert 0.0 < mf["parameters"]["s_m"][0] < 0.5
    assert estimate.to_dict()["model_forms"]["three_node"]["probability"] == mf["probability"]
    assert abduce(case, logged[1], model_forms=False).model_forms == {}


def _bin_means(t, x, n, B):
    k = np.floor(t / B).astype(int)
    m = k < n
    return np.bincount(k[m], weights=x[m], minlength=n) / np.bincount(k[m], minlength=n)


def test_a_share_of_r0_outside_the_winding_is_estimated_and_carried_into_the_t_w_band(case):
    # chi_w = 0.9: a tenth of R0 (brushes, leads) at T_ref and heating no node.  The log
    # determines chi_w to about +-0.045 (measured 0.944 +- 0.043 here, 1.023 +- 0.044 for
    # chi_w = 1): the housing temperature measures the heat, the voltage the resistance.
    # Asked: chi_w within 3 of its own sd of 0.9 and that sd below 0.08 (the prior's is
    # 0.087), and the 95 % band covering >= 90 % of the bins after the first two (the T_w test
    # above asks the same of chi_w = 1).  On these nominal parameters alpha alone absorbs
    # chi_w (held at 1: alpha 0.00353 = 0.9 alpha_cu, T_w within 0.1 K); with parameters drawn
    # from their priors it did not (benchmarks/diagnose.py's brush kind, T_w off by up to 9 %
    # of the rise on 4 of 10 logs), which is why the fit carries chi_w.
    world = replace(case.factual, parameters={**case.factual.parameters, "chi_w": 0.9})
    res, log = _log_of(case, world)
    est = abduce(case, log)
    pe = est.parameters["chi_w"]
    assert pe.determined_by == "data"
    assert abs(pe.estimate - 0.9) < 3.0 * pe.sd and pe.sd < 0.08
    n = len(est.hidden_t)
    truth = _bin_means(res.time, res.channel("T_w", 0), n, est.bin_width)[2:]
    band = est.hidden["T_w"][:, 2:]
    assert np.mean((band[0] <= truth) & (truth <= band[2])) >= 0.9
    assert "chi_w" not in abduce(case, log, tolerances={"chi_w": 0.0}).parameters


def test_the_inertia_is_fitted_on_the_acceleration_and_held_where_the_log_has_none(case, logged):
    # the load step's speed transient informs J: fitted on the acceleration's trend it is the
    # rotor's 1.42e-5 kg m^2 within 5 % (fitted on the samples' speed ripple it came out at
    # 0.45 J0 on the 1200 s log); the Stribeck torque at 2000 rpm has no regressor left
    # (f_2 ~ 0): held. With the trend's acceleration zeroed the log cannot move J either.
    from counterfault.abduction.estimate import reduced_model

    cache: dict = {}
    est = abduce(case, logged[1], feature_cache=cache)
    J0 = case.nominal["J"]
    J = est.parameters["J"]
    assert J.determined_by == "data" and abs(J.estimate / J0 - 1) < 0.05, J
    assert "tau_S" not in est.parameters  # held at its nominal value
    rm = reduced_model(case.plant)
    F = next(iter(cache.values()))[2]
    tol = {"J": 0.25, "tau_S": 0.25}
    assert rm.held_parameters(F, case.nominal, tol) == ("tau_S",)
    still = replace(F, dws=np.zeros_like(F.dws))
    assert rm.held_parameters(still, case.nominal, tol) == ("J", "tau_S")


def test_fault_sizes_and_what_determined_them(estimate):
    fmf1 = estimate.faults["FMF1"]
    fef4 = estimate.faults["FEF4"]
    # FMF1 = 30 k_r0 is large against the +-25 % prior on the healthy k_r0: the data decide
    assert fmf1.determined_by == "data" and fmf1.active
    k_r0 = 0.3 * K0 * 0.137 / ((24.0 - R0 * 0.137) / K0)
    assert abs(fmf1.magnitude / (30 * k_r0) - 1) < 0.1
    # FEF4 = 5 % of k0 lies inside the +-25 % prior on k0: the prior decides its size
    assert fef4.determined_by == "prior" and fef4.active
    assert fef4.effective == pytest.approx(0.95 * K0, rel=1e-3)


def test_a_fault_that_the_log_does_not_show_is_reported_inactive(scenario, case):
    world = replace(case.factual, faults=(case.factual.faults[1],))  # FMF1 only
    est = abduce(case, _log_of(case, world)[1], tolerances={"k": 0.001})
    # with k0 known to 0.1 %, FEF4 is data-determined: and the data say it is absent
    assert est.faults["FEF4"].determined_by == "data"
    assert not est.faults["FEF4"].active
    assert est.faults["FMF1"].active


def test_the_estimated_world_carries_healthy_values_and_fault_magnitudes(estimate):
    w = estimate.world()
    mags = {f.id: f.magnitude for f in w.faults}
    # k in the world is the healthy k0 (prior centre); k0 - FEF4 is the effective value
    assert w.parameters["k"] - mags["FEF4"] == pytest.approx(estimate.parameters["k"].estimate)
    assert w.parameters["k_r"] + mags["FMF1"] == pytest.approx(estimate.parameters["k_r"].estimate)
    rng = np.random.default_rng(0)
    draws = [estimate.world("s", rng) for _ in range(20)]
    assert len({d.parameters["k"] for d in draws}) == 20  # healthy values come from the prior


@pytest.mark.parametrize(
    "corrupt",
    ["u_gain", "i_gain"],
)
def test_a_corrupted_channel_is_refused_by_the_adequacy_check(case, logged, corrupt):
    _, log = logged
    ch = dict(log.channels)
    name = corrupt[0]
    c = ch[name]
    ch[name] = Channel(c.t, c.values * 1.03, c.unit)
    est = abduce(case, replace(log, channels=ch))
    assert not est.adequate
    with pytest.raises(InadequateModel, match="does not explain the log"):
        explain_log(case, None, estimate=est, samples=0)


def test_a_log_with_a_fault_outside_the_candidates_is_refused(case):
    world = replace(case.factual, faults=case.factual.faults + (Fault("FEF2", 0.3),))
    est = abduce(case, _log_of(case, world)[1])
    assert not est.adequate
    assert "u" in est.inadequacy()


def test_the_reduced_model_is_the_one_the_plant_declares_not_one_named_after_it(case, logged):
    from counterfault.abduction.estimate import reduced_model
    from counterfault.scm.model import Estimation

    assert reduced_model(replace(case.plant, name="no_such_plant")).__name__ == (
        "counterfault.plants.dc_motor_abduction"
    )
    bad = replace(case.plant, estimation=Estimation(reduced_model="counterfault.plants.nothing"))
    with pytest.raises(AbductionError, match="'counterfault.plants.nothing' cannot be imported"):
        reduced_model(bad)
    bare = replace(case.plant, estimation=Estimation())
    assert reduced_model(bare) is None  # the generic estimator serves it
    with pytest.raises(AbductionError, match="has no reduced model.*generic estimator serves"):
        abduce(replace(case, plant=bare), logged[1], method="reduced")


def test_explain_from_the_log_gives_probable_verdicts(case, estimate):
    ex = explain_log(case, None, estimate=estimate, samples=4, record_rate=None)
    d = ex.to_dict()
    assert set(d["abduction"]) >= {"parameters", "faults", "fit", "adequate"}
    for f in d["abduction"]["faults"].values():
        assert set(f) >= {"effective", "healthy", "magnitude", "sd", "determined_by"}
    assert d["abduction"]["adequate"] is True
    by = {(tuple(v["removed"]), v["symptom"]): v for v in d["verdicts"]}
    v = by[(("FMF1",), "winding_overheat")]
    assert 0.0 <= v["probability"] <= 1.0 and isinstance(v["robust"], bool)
    assert v["robust"] == (v["probability"] >= 0.95 or v["probability"] <= 0.05)
    neg = by[(("FEF2",), "winding_overheat")]  # a negative control stays one
    assert neg["negative_control"] and neg["probability"] == 0.0
    json.dumps(d, allow_nan=False)  # strict JSON


def test_cli_explain_with_a_log_and_abduce(tmp_path, scenario, logged):
    res, _ = logged
    traj = tmp_path / "trajectory.parquet"
    res.frame(0).to_parquet(traj)
    scen = tmp_path / "short.toml"
    scen.write_text(_short_toml())
    x = tmp_path / "x"
    r = CliRunner().invoke(
        app,
        ["explain", str(scen), "--log", str(traj), "--samples", "2", "--json", "--out", str(x)],
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert "abduction" in d and all("probability" in v for v in d["verdicts"])
    out = tmp_path / "ab"
    r = CliRunner().invoke(app, ["abduce", str(scen), str(traj), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "model form three_node (a third thermal node" in r.output  # the check is shown
    assert json.loads((out / "estimate.json").read_text())["model_forms"]["three_node"]
    assert (out / "estimate.json").exists() and (out / "hidden.csv").exists()
    assert (out / "fit.png").stat().st_size > 10_000
    # both reports hold the estimate: its band, residuals and parameter table
    from report_pages import embedded

    page = embedded(x / "overheating" / "report.html")
    assert page["kind"] == "log_explanation"
    assert [f["id"] for f in page["figures"]] == ["fig-trajectories", "fig-estimate"]
    params = [row[0] for row in page["tables"]["estimate-parameters"]["rows"]]
    assert params == list(d["abduction"]["parameters"])
    names = {t["name"] for t in page["figures"][1]["traces"]}
    assert {"T_w estimate", "T_w 2.5 %", "T_w 97.5 %", "i residual"} <= names
    page = embedded(out / "report.html")
    assert page["kind"] == "estimate" and [f["id"] for f in page["figures"]] == ["fig-estimate"]


def _short_toml() -> str:
    """The built-in overheating file shortened as :func:`_short` does."""
    import re

    from counterfault.io.builtin import builtin_path

    text = builtin_path("overheating").read_text()
    text = re.sub(r"(?m)^duration = .*$", "duration = 300.0", text)
    text = re.sub(r"(?m)^time = 600.0.*$", "time = 150.0", text)
    assert "duration = 300.0" in text and "time = 150.0" in text
    return text


def test_cli_abduce_estimates_an_onset_the_scenario_asks_for(tmp_path, case):
    # FEF1 (+0.03 ohm from 120 s) beside the overheating faults; the scenario lists it from
    # 200 s and asks for its onset ([abduction] fit_onsets): abduce prints it, estimated
    truth = replace(case.factual, faults=tuple(case.factual.faults) + (Fault("FEF1", 0.03, 120.0),))
    res, _ = _log_of(case, truth)
    traj = tmp_path / "log.parquet"
    res.frame(0).to_parquet(traj)
    text = _short_toml().replace(
        "[analysis]",
        '[[faults]]\nid = "FEF1"\nmagnitude = 0.01\nstart = 200.0\n\n'
        '[abduction]\nfit_onsets = ["FEF1"]\n\n[analysis]',
        1,
    )
    scen = tmp_path / "timed.toml"
    scen.write_text(text)
    out = tmp_path / "ab"
    r = CliRunner().invoke(app, ["abduce", str(scen), str(traj), "--out", str(out)])
    assert r.exit_code == 0, r.output
    flat = " ".join(r.output.split())  # the console wraps at 80 columns
    m = re.search(r"FEF1 0\.0[23]\d* \+- .*?, from ([\d.]+) \+- \S+ s \(estimated\)", flat)
    assert m and abs(float(m.group(1)) - 120.0) < 1.0, flat
    fe = json.loads((out / "estimate.json").read_text())["faults"]["FEF1"]
    assert abs(fe["onset"] - 120.0) <= 3.0 * fe["onset_sd"] and fe["onset_sd"] < 1.0, fe
    # a fault the scenario does not list is refused, naming the field (exit 2)
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('fit_onsets = ["FEF1"]', 'fit_onsets = ["FMF2"]'))
    r = CliRunner().invoke(app, ["abduce", str(bad), str(traj)])
    assert r.exit_code == 2 and "abduction.fit_onsets" in r.output, r.output


def test_cli_refuses_a_missing_log_with_exit_2(tmp_path):
    r = CliRunner().invoke(app, ["explain", "overheating", "--log", str(tmp_path / "no.csv")])
    assert r.exit_code == 2
    assert "no.csv" in r.output


def test_a_healthy_reference_log_makes_the_demagnetisation_data_determined(case, logged):
    # the same test run on the healthy motor (other noise): k0 is then known to ~1e-4, and
    # FEF4 = 5 % of k0, prior-determined under the +-25 % datasheet prior, is data-determined
    healthy = replace(case.factual, faults=())
    _, hlog = _log_of(replace(case, seed=case.seed + 1), healthy)
    est = abduce(case, logged[1], healthy_log=hlog)
    fef4 = est.faults["FEF4"]
    assert fef4.determined_by == "data" and fef4.active
    assert abs(fef4.magnitude / (0.05 * K0) - 1) < 0.02
    assert abs(fef4.magnitude - 0.05 * K0) < 4 * fef4.sd


def test_a_log_whose_load_is_not_the_declared_one_is_refused(scenario, case):
    # the known input is wrong (the load step came 50 s later than the scenario says): a
    # friction fault would be confounded with the load, so no verdict is given
    other = scenario.model_copy(
        update={"load": scenario.load.model_copy(update={"time": 200.0})}
    ).case()
    _, log = _log_of(other, other.factual)
    est = abduce(case, log)
    assert not est.adequate and "i" in est.inadequacy()


@pytest.mark.slow
def test_a_fixed_seed_abduction_study_agrees_with_the_truth_more_than_the_nominal_model():
    # angle-ripple (120 s runs), the built-in seed, 8 runs: the nominal model always calls FMF2
    # necessary for overheating, the drawn motors overheat in about half the runs; the
    # estimate from each motor's log agrees with that motor's own worlds (measured on 100 runs:
    # 99 % against 49 %, docs/reproduction.md)
    from counterfault.experiments.robustness import run_study

    ab = run_study("angle-ripple", 8, mode="abduction", samples=4)
    mm = run_study("angle-ripple", 8, mode="mismatch")
    assert ab.errors == 0 and mm.errors == 0
    assert ab.success_rate > mm.success_rate
    assert ab.success_rate >= 7 / 8
    cal = ab.calibration()
    assert cal["verdicts"] == 16 and 0.0 <= cal["brier"] <= 0.25
    # every disagreement with the truth is flagged fragile
    t = ab.table
    for c in ab.criteria:
        miss = ~t[f"success[{c.key}]"]
        assert not (miss & t[f"robust[{c.key}]"]).any()


def test_the_covariance_weights_each_channel_by_its_residuals_structure():
    # a channel whose residuals follow a course of their own (structure s > 1: the
    # batch-means long-run variance over the variance) informs the parameters s times less;
    # white ones (s <= 1) and the prior rows keep their weight; a NaN structure (too few
    # bins) leaves its channel as it is.  Exact up to rounding: 1e-12 relative.
    from counterfault.abduction.problem import structure_weighted_information as weighted

    rng = np.random.default_rng(5)
    J = rng.normal(size=(12, 3))
    r = {"a": np.zeros(4), "b": np.zeros(5), "c": np.zeros(1)}
    info = weighted(J, r, ("a", "b", "c"), {"a": 4.0, "b": 0.5, "c": float("nan")})
    Ja, Jb, Jc, Jp = J[:4], J[4:9], J[9:10], J[10:]
    want = Ja.T @ Ja / 4.0 + Jb.T @ Jb + Jc.T @ Jc + Jp.T @ Jp
    assert np.allclose(info, want, rtol=1e-12, atol=0.0)
    plain = weighted(J, r, ("a", "b", "c"), {})
    assert np.allclose(plain, J.T @ J, rtol=1e-12, atol=0.0)
