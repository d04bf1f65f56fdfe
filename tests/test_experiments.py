"""The paper's two experiments: events, necessity and peak temperatures (Tables 1 and 2)."""

import json

import pytest
from typer.testing import CliRunner

from counterfault.cli import app
from counterfault.io.scenario import load_scenario
from counterfault.responsibility.analysis import explain

# the paper's Tables 1 and 2: world -> (max T_w, max T_h or None, T_w event, angle event)
TABLE1 = {
    "factual": (94.00, None, True, True),
    "do(FEF3=0)": (94.70, None, True, False),
    "do(FMF2=0)": (56.63, None, False, True),
    "do(FEF3=0, FMF2=0)": (55.48, None, False, False),
}
TABLE2 = {
    "factual": (105.70, 72.53, True, False),
    "do(FEF2=0)": (105.70, 72.53, True, False),
    "do(FEF4=0)": (96.52, 67.36, True, False),
    "do(FMF2=0)": (105.70, 72.53, True, False),
    "do(FMF1=0)": (88.51, 61.72, False, False),
    "do(FEF4=0, FMF1=0)": (81.30, 57.63, False, False),
}


@pytest.fixture(scope="module")
def ripple():
    return explain(load_scenario("angle-ripple"), record_rate=None)


@pytest.fixture(scope="module")
def overheating():
    return explain(load_scenario("overheating"), record_rate=None)


def check_table(ex, table):
    assert [b.name for b in ex.branches] == list(table)
    for b in ex.branches:
        tw, th, ev_t, ev_a = table[b.name]
        assert b.events["winding_overheat"] is ev_t, b.name
        assert b.events["angle_ripple"] is ev_a, b.name
        assert b.scores["max_Tw_C"] == pytest.approx(tw, abs=5.0), b.name
        if th is not None:
            assert b.scores["max_Th_C"] == pytest.approx(th, abs=5.0), b.name


def verdict(ex, fault, symptom):
    (v,) = [v for v in ex.verdicts if v.fault == fault and v.symptom == symptom]
    return v


def test_table1_events_and_temperatures(ripple):
    check_table(ripple, TABLE1)
    assert verdict(ripple, "FEF3", "angle_ripple").necessary
    assert not verdict(ripple, "FEF3", "winding_overheat").necessary
    assert verdict(ripple, "FMF2", "winding_overheat").necessary
    assert not verdict(ripple, "FMF2", "angle_ripple").necessary


def test_table2_events_temperatures_and_negative_controls(overheating):
    check_table(overheating, TABLE2)
    fef4 = verdict(overheating, "FEF4", "winding_overheat")
    assert not fef4.necessary and fef4.contributes and fef4.severity > 5.0
    assert verdict(overheating, "FMF1", "winding_overheat").necessary
    assert verdict(overheating, "FEF4+FMF1", "winding_overheat").necessary
    for name in ("do(FEF2=0)", "do(FMF2=0)"):
        b = overheating.branch(name)
        assert b.negative_control and b.identical_to_factual
        assert b.scores == overheating.factual.scores


def test_the_paper_figures_do_not_change_the_verdict_text(overheating):
    text = verdict(overheating, "FEF4", "winding_overheat").text
    assert text.startswith("FEF4 adds") and "not necessary" in text


@pytest.mark.slow
@pytest.mark.parametrize("name", ["angle-ripple", "overheating"])
def test_halving_dt_changes_no_verdict_and_moves_scores_little(name, ripple, overheating):
    coarse = ripple if name == "angle-ripple" else overheating
    fine = explain(load_scenario(name), dt=5e-5, record_rate=None)
    for a, b in zip(coarse.branches, fine.branches, strict=True):
        assert a.events == b.events, a.name
        assert abs(a.scores["max_Tw_C"] - b.scores["max_Tw_C"]) < 0.2
        assert abs(a.scores["max_Th_C"] - b.scores["max_Th_C"]) < 0.2
        for k in ("J_total", "J_I", "J_thermal", "J_angle", "rmse_theta", "rmse_theta_in"):
            if abs(a.scores[k]) > 1e-2:
                assert b.scores[k] == pytest.approx(a.scores[k], rel=0.01), (a.name, k)
    assert [v.necessary for v in coarse.verdicts] == [v.necessary for v in fine.verdicts]


def test_explain_json_has_the_documented_shape(tmp_path):
    r = CliRunner().invoke(app, ["explain", "overheating", "--json", "--out", str(tmp_path)])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["scenario"] == "overheating" and data["dt"] == 1e-4
    fact = data["branches"][0]
    assert fact["removed"] == [] and fact["events"]["winding_overheat"] is True
    for key in ("name", "removed", "max_Tw_C", "max_Th_C", "rmse_theta", "scores", "events"):
        assert key in fact
    assert set(fact["events"]) == {"winding_overheat", "housing_overheat", "angle_ripple"}
    v = data["verdicts"][0]
    assert {"fault", "symptom", "necessary", "severity"} <= set(v)
    for f in ("branches.csv", "verdicts.csv", "result.json", "table.md", "figure.png"):
        assert (tmp_path / "overheating" / f).stat().st_size > 0


def test_removal_set_modes_build_the_worlds_they_name():
    from counterfault.responsibility.worlds import removal_sets

    sc = load_scenario("angle-ripple")
    plant = sc.build_plant()

    def sets(mode, candidates=None):
        return list(removal_sets(plant, ["FEF3", "FMF2"], mode, candidates))

    assert sets("each_active") == [("FEF3",), ("FMF2",)]
    assert sets("all_subsets") == [("FEF3",), ("FMF2",), ("FEF3", "FMF2")]
    assert sets("each_candidate") == [(f,) for f in plant.fault_ids]
    assert sets("each_candidate", ["FEF2", "FMF2"]) == [("FEF2",), ("FMF2",)]
    # the scenario's case holds the same sets
    assert sc.case().removals == tuple(sets(sc.analysis.removals))


def test_each_candidate_reports_inactive_faults_as_identical_negative_controls():
    sc = load_scenario("angle-ripple").model_copy(update={"duration": 3.0})
    an = sc.analysis.model_copy(
        update={"removals": "each_candidate", "candidates": ["FEF1", "FEF3"]}
    )
    # (the built-in criteria name FMF2, which these removal sets leave out: the case refuses them)
    ex = explain(sc.model_copy(update={"analysis": an, "robustness": None}), record_rate=None)
    fef1 = ex.branch("do(FEF1=0)")
    assert fef1.negative_control and fef1.identical_to_factual
    assert not ex.branch("do(FEF3=0)").negative_control
    text = [v.text for v in ex.verdicts if v.fault == "FEF1"][0]
    assert "negative control" in text and "bit for bit" in text


def test_an_explanation_is_data_that_the_report_renders(tmp_path):
    from counterfault.report.figures import comparison_figure, trajectory_figure
    from counterfault.report.tables import markdown

    sc = load_scenario("angle-ripple").model_copy(update={"duration": 3.0})
    ex = explain(sc)
    assert list(ex.to_frame().index) == [b.name for b in ex.branches]
    md = markdown(ex)
    assert md.startswith("| world |") and "- no angle-synchronous ripple in the factual" in md
    assert comparison_figure(ex, tmp_path / "f.png").stat().st_size > 10_000
    assert trajectory_figure(ex.result, tmp_path / "t.png").stat().st_size > 10_000
