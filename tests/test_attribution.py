"""Attribution on simulated worlds: the coalition table, causes, points of no return, windows.

The default tests use 30 s copies of the built-in scenarios with the winding limit lowered so
that the 30 s peaks (about 30-32 degC) keep the full runs' structure: in the overheating copy
FMF1 alone overheats and FEF4 alone does not (as in Table 2); in the overdetermined copy each
fault alone does.  The full 1200 s runs are behind ``slow``.
"""

import json
import math
import re
import threading
from dataclasses import replace

import pytest
from typer.testing import CliRunner

from counterfault.attribution import (
    AttributionSetup,
    attribute,
    coalition_table,
    latest_preventing_removals,
)
from counterfault.attribution import coalitions as coalitions_mod
from counterfault.attribution.windows import removed_from
from counterfault.cli import app
from counterfault.experiments import builtin_path
from counterfault.io.scenario import load_scenario
from counterfault.responsibility.analysis import explain

JSON_KEYS = {
    "faults",
    "coalitions",
    "shapley",
    "banzhaf",
    "interactions",
    "actual_causes",
    "responsibility",
    "windows",
}


def short_copy(tmp_path_factory, name: str, tw_lim: float, duration: float = 30.0):
    text = builtin_path(name).read_text()
    text = re.sub(r"(?m)^duration = 1200\.0.*$", f"duration = {duration}", text)
    text = re.sub(r"(?m)^Tw_lim_C = 90\.0", f"Tw_lim_C = {tw_lim}", text)
    p = tmp_path_factory.mktemp(name) / f"{name}-short.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def oh_file(tmp_path_factory):
    # 30 s peaks: none 29.97, FEF4 30.51, FMF1 30.90, both 31.53 degC
    return short_copy(tmp_path_factory, "overheating", 30.7)


@pytest.fixture(scope="module")
def od_file(tmp_path_factory):
    # 30 s peaks: none 29.97, FEF1 30.97, FMF1 30.90, both 32.07 degC
    return short_copy(tmp_path_factory, "overdetermined", 30.5)


@pytest.fixture(scope="module")
def oh(oh_file):
    setup = AttributionSetup.from_scenario(load_scenario(oh_file))
    return setup, attribute(setup, windows=True, n_windows=5)


@pytest.fixture(scope="module")
def od(od_file):
    setup = AttributionSetup.from_scenario(load_scenario(od_file))
    return setup, attribute(setup)


def test_the_coalition_worlds_are_bit_for_bit_the_removal_worlds_of_explain(oh_file, oh):
    _, a = oh
    ex = explain(load_scenario(oh_file), record_rate=None)
    assert a.table[("FEF4", "FMF1")].scores == ex.factual.scores
    assert a.table[("FEF4",)].scores == ex.branch("do(FMF1=0)").scores
    assert a.table[("FMF1",)].scores == ex.branch("do(FEF4=0)").scores
    assert a.table[()].scores == ex.branch("do(FEF4=0, FMF1=0)").scores


def test_shapley_values_on_simulated_scores_add_up_to_all_minus_none(oh):
    _, a = oh
    for s, phi in a.shapley.items():
        total = a.table[a.faults].scores[s] - a.table[()].scores[s]
        # sums of two differences of O(100) doubles: a few ulps
        assert math.fsum(phi.values()) == pytest.approx(total, rel=1e-12, abs=1e-12), s


def test_given_table2_structure_then_fmf1_is_the_but_for_cause_and_fef4_has_no_responsibility(
    oh,
):
    _, a = oh
    c = a.causation["winding_overheat"]
    assert [sorted(x.faults) for x in c.causes] == [["FMF1"]]
    assert c.responsibility == {"FEF4": 0.0, "FMF1": 1.0}
    assert c.but_for == {"FEF4": False, "FMF1": True}
    assert c.sufficient == {"FEF4": False, "FMF1": True}
    # FEF4 still carries part of the excess temperature, and the two interact positively
    assert a.shapley["max_Tw_C"]["FEF4"] > 0.3
    assert a.interactions["max_Tw_C"][("FEF4", "FMF1")] > 0


def test_given_two_faults_each_sufficient_then_the_pair_is_the_cause_and_each_has_one_half(od):
    _, a = od
    c = a.causation["winding_overheat"]
    assert not any(c.but_for.values())  # single removals find nothing necessary
    assert all(c.sufficient.values())
    assert [(sorted(x.faults), sorted(x.witness)) for x in c.causes] == [(["FEF1", "FMF1"], [])]
    assert c.responsibility == {"FEF1": 0.5, "FMF1": 0.5}


def test_the_point_of_no_return_brackets_the_latest_preventing_repair(oh):
    setup, a = oh
    rt = a.removal_times[("FMF1", "winding_overheat")]
    assert rt.monotone and 0 < rt.latest_s < rt.failing_s < setup.options.duration
    assert rt.resolution_s <= setup.options.duration / 50
    # check the bracket with two worlds simulated on their own
    worlds = [
        removed_from(setup.factual, ["FMF1"], rt.latest_s, "at latest"),
        removed_from(setup.factual, ["FMF1"], rt.failing_s, "at failing"),
    ]
    res = setup.run(worlds)
    assert not setup.outcome(res, 0)[1]["winding_overheat"]
    assert setup.outcome(res, 1)[1]["winding_overheat"]
    assert a.to_dict()["windows"] == {
        "winding_overheat": {"FMF1": rt.to_dict()},
    }


def test_overdetermining_faults_get_a_point_of_no_return_for_their_joint_repair(od):
    setup, _ = od
    a = attribute(setup, windows=True, n_windows=2)
    rt = a.removal_times[("FEF1+FMF1", "winding_overheat")]
    assert rt.faults == ("FEF1", "FMF1") and rt.monotone
    assert set(a.to_dict()["windows"]["winding_overheat"]) == {"FEF1+FMF1"}
    worlds = [
        removed_from(setup.factual, ["FEF1", "FMF1"], rt.latest_s, "at latest"),
        removed_from(setup.factual, ["FEF1", "FMF1"], rt.failing_s, "at failing"),
        removed_from(setup.factual, ["FEF1"], rt.latest_s, "only FEF1 at latest"),
    ]
    res = setup.run(worlds)
    assert not setup.outcome(res, 0)[1]["winding_overheat"]
    assert setup.outcome(res, 1)[1]["winding_overheat"]
    assert setup.outcome(res, 2)[1]["winding_overheat"]  # one repair alone is not enough


def test_the_search_steps_one_batch_per_round_and_shrinks_the_bracket_each_round(oh):
    setup, _ = oh
    calls = []
    run = setup.run

    def counting(worlds, progress=None):
        calls.append(len(worlds))
        return run(worlds, progress)

    object.__setattr__(setup, "run", counting)
    try:
        (rt,) = latest_preventing_removals(
            setup, [("FMF1", "winding_overheat")], candidates=3, resolution_s=1.0
        ).values()
    finally:
        object.__delattr__(setup, "run")
    # 30 s / 4 per round: 7.5, 1.875, 0.47 s -> three rounds of three candidate worlds
    assert calls == [3, 3, 3] and rt.rounds == 3 and rt.worlds == 9
    assert rt.resolution_s <= 1.0


def test_attribution_over_windows_adds_up_to_the_total_excess(oh):
    _, a = oh
    ot = a.over_time
    assert ot.levels[0] == a.table[()].scores["max_Tw_C"]  # healthy, bit for bit
    assert ot.levels[-1] == a.table[a.faults].scores["max_Tw_C"]  # factual
    assert math.fsum(ot.totals.values()) == pytest.approx(ot.levels[-1] - ot.levels[0], rel=1e-12)
    assert ot.edges == (0.0, 6.0, 12.0, 18.0, 24.0, 30.0)
    # heat accrues in every window, and FMF1 drives more of it than FEF4 throughout
    assert all(s["FMF1"] > s["FEF4"] > 0 for s in ot.shares)


def test_a_fault_window_limits_what_the_fault_can_be_blamed_for(oh):
    setup, _ = oh
    # FEF4 present only from 20 s on: in the windows before, its share is exactly zero
    faults = tuple(replace(f, start=20.0) if f.id == "FEF4" else f for f in setup.factual.faults)
    late = replace(setup, factual=replace(setup.factual, faults=faults))
    from counterfault.attribution import time_attribution

    ot = time_attribution(late, ("FEF4", "FMF1"), "max_Tw_C", n_windows=3)
    assert ot.shares[0]["FEF4"] == 0.0 and ot.shares[1]["FEF4"] == 0.0
    assert ot.shares[2]["FEF4"] > 0


def test_too_many_candidates_are_refused_with_the_number_of_worlds(oh, monkeypatch):
    setup, _ = oh
    monkeypatch.setattr(coalitions_mod, "MAX_FAULTS", 1)
    with pytest.raises(ValueError, match=r"2 candidate faults need 2\^2 = 4 worlds; the limit"):
        coalition_table(setup, ["FEF4", "FMF1"])


def test_an_inactive_or_unknown_candidate_is_refused(oh):
    setup, _ = oh
    with pytest.raises(ValueError, match="FEF2 is not active in the factual world"):
        setup.candidates(["FEF2"])
    with pytest.raises(ValueError, match="unknown fault 'FXX'"):
        setup.candidates(["FXX"])
    with pytest.raises(ValueError, match="named twice"):
        setup.candidates(["FMF1", "FMF1"])


runner = CliRunner()


def test_cli_json_has_exactly_the_interface_keys(od_file, tmp_path):
    r = runner.invoke(
        app,
        ["attribute", str(od_file), "--json", "--faults", "FEF1,FMF1", "--out", str(tmp_path)],
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    # --out writes into a folder named after the scenario, the same object as stdout
    assert json.loads((tmp_path / "overdetermined" / "attribution.json").read_text()) == d
    assert not (tmp_path / "overdetermined" / "over_time.csv").exists()  # no --windows
    assert set(d) == JSON_KEYS
    assert d["faults"] == ["FEF1", "FMF1"]
    assert [c["present"] for c in d["coalitions"]] == [[], ["FEF1"], ["FMF1"], ["FEF1", "FMF1"]]
    assert set(d["coalitions"][0]["events"]) == {"winding_overheat"}
    assert "max_Tw_C" in d["coalitions"][0]["scores"] and "J_thermal" in d["shapley"]
    assert set(d["interactions"]["max_Tw_C"]) == {"FEF1+FMF1"}
    assert d["actual_causes"] == {"winding_overheat": [{"faults": ["FEF1", "FMF1"], "witness": []}]}
    assert d["responsibility"] == {"winding_overheat": {"FEF1": 0.5, "FMF1": 0.5}}
    assert d["windows"] == {}


def test_cli_original_hp_names_each_fault_with_the_other_as_witness(od_file):
    r = runner.invoke(app, ["attribute", str(od_file), "--json", "--definition", "original"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["actual_causes"]["winding_overheat"] == [
        {"faults": ["FEF1"], "witness": ["FMF1"]},
        {"faults": ["FMF1"], "witness": ["FEF1"]},
    ]


def test_cli_table_fits_80_columns(oh_file):
    r = runner.invoke(app, ["attribute", str(oh_file), "--windows"])
    assert r.exit_code == 0, r.output
    assert max(len(line) for line in r.output.splitlines()) <= 80
    assert "FEF4 0, FMF1 1" in r.output and "point of no return" in r.output
    assert "max_Tw_C over time" in r.output


def test_the_report_writes_json_csv_markdown_and_both_figures(oh, tmp_path):
    from counterfault.report.attribution import write_all

    _, a = oh
    written = write_all(a, tmp_path)
    names = {p.name for p in written}
    assert names == {
        "attribution.json",
        "coalitions.csv",
        "values.csv",
        "interactions.csv",
        "causation.csv",
        "causes.csv",
        "removal_times.csv",
        "over_time.csv",
        "attribution.md",
        "attribution.png",
        "responsibility_over_time.png",
    }
    assert all(p.stat().st_size > 0 for p in written)
    assert set(json.loads((tmp_path / "attribution.json").read_text())) == JSON_KEYS
    assert (
        "| winding_overheat | FMF1 | yes | yes | 1 |" in (tmp_path / "attribution.md").read_text()
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--faults", "FEF2"], "FEF2 is not active in the factual world"),
        (["--faults", "FMF1,,FEF4"], "--faults: an empty fault name"),
        (["--definition", "newest"], "newest"),
    ],
)
def test_cli_bad_input_exits_2_with_the_field_and_no_traceback(oh_file, args, message):
    r = runner.invoke(app, ["attribute", str(oh_file), *args])
    assert r.exit_code == 2, r.output
    assert message in r.output and "Traceback" not in r.output


def test_cli_a_scenario_without_analysis_is_refused(tmp_path):
    p = tmp_path / "plain.toml"
    p.write_text('name = "plain"\nduration = 1.0\n[[faults]]\nid = "FMF1"\nrelative = 30.0\n')
    r = runner.invoke(app, ["attribute", str(p)])
    assert r.exit_code == 2 and "no [analysis] section" in r.output


# -- the full 1200 s scenarios -----------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("dt", [1e-4, 5e-5])
def test_overdetermined_single_removals_find_nothing_and_the_verdict_holds_when_dt_halves(dt):
    setup = AttributionSetup.from_scenario(load_scenario("overdetermined"), dt=dt)
    a = attribute(setup)
    c = a.causation["winding_overheat"]
    peaks = {tuple(sorted(x.present)): x.scores["max_Tw_C"] for x in a.table.coalitions}
    assert not any(c.but_for.values()) and all(c.sufficient.values())
    assert [sorted(x.faults) for x in c.causes] == [["FEF1", "FMF1"]]
    assert c.responsibility == {"FEF1": 0.5, "FMF1": 0.5}
    # each fault alone exceeds 90 degC by more than 5 K; the healthy motor stays below it
    assert peaks[("FEF1",)] > 95 and peaks[("FMF1",)] > 95 and peaks[()] < 85
    # and halving dt moves no peak by more than 0.1 K (the RK4 error at 1e-4 s is far below)
    reference = {(): 82.01, ("FEF1",): 95.78, ("FMF1",): 98.41, ("FEF1", "FMF1"): 114.87}
    for k, v in reference.items():
        assert peaks[k] == pytest.approx(v, abs=0.1), k


@pytest.mark.slow
def test_table2_attribution_names_fmf1_alone_as_the_cause_and_fef4_shares_the_excess():
    a = attribute(AttributionSetup.from_scenario(load_scenario("overheating")))
    c = a.causation["winding_overheat"]
    assert c.responsibility == {"FEF4": 0.0, "FMF1": 1.0}
    phi = a.shapley["max_Tw_C"]
    assert phi["FEF4"] > 5 and phi["FMF1"] > phi["FEF4"]
    assert math.fsum(phi.values()) == pytest.approx(107.14 - 82.01, abs=0.05)


def test_the_overdetermined_builtin_validates_and_is_listed():
    r = runner.invoke(app, ["validate", "overdetermined"])
    assert r.exit_code == 0, r.output
    assert "faults: FEF1, FMF1" in r.output
    assert "overdetermined" in runner.invoke(app, ["scenarios"]).output


def test_attribute_works_on_the_three_tank_plant_unchanged():
    # the tables take their scores and titles from the plant's symptom set: no motor names
    r = CliRunner().invoke(app, ["attribute", "three-tank", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert set(d["faults"]) == {"F_L3", "F_C13"}
    assert d["responsibility"]["low_level_3"] == {"F_L3": 1.0, "F_C13": 0.0}


def test_the_default_search_grid_is_the_same_on_every_machine(oh, monkeypatch):
    # the default candidates per round once followed the CPU's vector width (8 with AVX-512,
    # 4 with AVX2), so the printed bracket differed between machines; it is a constant now
    import counterfault.sim.codegen as codegen

    setup, a = oh
    monkeypatch.setattr(codegen, "vector_lanes", lambda: 4)
    (rt,) = latest_preventing_removals(setup, [("FMF1", "winding_overheat")]).values()
    ref = a.removal_times[("FMF1", "winding_overheat")]
    assert (rt.latest_s, rt.failing_s, rt.worlds) == (ref.latest_s, ref.failing_s, 8 * rt.rounds)


EIGHT_FAULTS = """
[[faults]]
id = "FEF1"
relative = 0.05

[[faults]]
id = "FEF2"
magnitude = 0.2

[[faults]]
id = "FEF3"
magnitude = 0.5
theta0 = 0.0
delta_deg = 10.0

[[faults]]
id = "FMF2"
relative = 0.2

[[faults]]
id = "FMF3"
relative = 0.1

[[faults]]
id = "FMF4"
magnitude = 0.005
theta0 = 0.0
delta_deg = 10.0
"""


def test_a_long_table_of_eight_faults_splits_on_the_two_angular_gates(tmp_path):
    # FEF3 and FMF4 each put an angular gate into every RK4 stage (4 calls of the step); the
    # other faults no call of a math function.  Nothing is compiled here.
    text = builtin_path("overheating").read_text()
    text = text.replace("\n[analysis]", EIGHT_FAULTS + "\n[analysis]", 1)
    p = tmp_path / "eight.toml"
    p.write_text(text)
    setup = AttributionSetup.from_scenario(load_scenario(p))
    fs = setup.candidates(None)
    assert len(fs) == 8
    assert coalitions_mod.split_faults(setup, fs) == ("FEF3", "FMF4")
    # a short run does not fold by default, so it is not split; nor are two faults
    short = replace(setup, options=replace(setup.options, duration=2.0))
    assert coalitions_mod.split_faults(short, fs) == ()
    assert coalitions_mod.split_faults(setup, ("FEF4", "FMF1")) == ()


def test_a_table_split_into_folded_batches_is_the_table_of_one_batch(oh, monkeypatch):
    # the split (each batch compiled without the faults it lacks) changes no score's bits
    setup, a = oh
    monkeypatch.setattr(coalitions_mod, "split_faults", lambda s, fs: ("FEF4",))
    runs = []
    real_run = AttributionSetup.run

    def counting(self, worlds, progress=None):
        runs.append([w.name for w in worlds])
        return real_run(self, worlds, progress)

    monkeypatch.setattr(AttributionSetup, "run", counting)
    split = coalition_table(setup)
    assert sorted(map(len, runs)) == [2, 2] and all(
        ("FEF4" in n) == ("FEF4" in ns[0]) for ns in runs for n in ns
    )
    for c in a.table.coalitions:
        assert split[c.present].scores == c.scores
        assert split[c.present].events == c.events


def test_an_error_in_one_batch_of_a_split_table_is_raised_and_stops_the_others(oh, monkeypatch):
    setup, _ = oh
    monkeypatch.setattr(coalitions_mod, "split_faults", lambda s, fs: ("FEF4",))
    real_run = AttributionSetup.run
    steps_after_error = []
    failed = threading.Event()

    def run(self, worlds, progress=None):
        if any("FEF4" in w.name for w in worlds):
            failed.set()
            raise ValueError("this batch fails")

        def counting(done, total):
            if failed.is_set():
                steps_after_error.append(done)
            progress(done, total)

        return real_run(self, worlds, counting)

    monkeypatch.setattr(AttributionSetup, "run", run)
    with pytest.raises(ValueError, match="this batch fails"):
        coalition_table(setup)
    # the other batch stopped at the first block it finished after the error
    assert len(steps_after_error) <= 1
