"""No dead ends: what a user can write, a command either serves or refuses first and clearly."""

from __future__ import annotations

import re
import sys

import pytest
from typer.testing import CliRunner

from counterfault.cli import app
from counterfault.experiments import builtin_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

runner = CliRunner()


def _without_faults(tmp_path, name: str = "three-tank", duration: float = 5.0):
    """A copy of built-in scenario ``name`` whose [[faults]] were deleted (a healthy run)."""
    text = builtin_path(name).read_text()
    text = re.sub(r"\[\[faults\]\][^\[]*", "", text)
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration}", text)
    p = tmp_path / "healthy.toml"
    p.write_text(text)
    assert "faults" not in tomllib.loads(text)
    return p


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_a_scenario_without_faults_validates_and_simulates(tmp_path):
    p = _without_faults(tmp_path)
    r = runner.invoke(app, ["validate", str(p)])
    assert r.exit_code == 0, r.output
    assert "faults: none (a healthy run: explain, attribute and robustness need a fault" in _flat(
        r.output
    )
    r = runner.invoke(app, ["simulate", str(p), "--out", str(tmp_path / "sim"), "--no-figure"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "sim" / "summary.json").is_file()


@pytest.mark.parametrize("command", [["explain"], ["attribute"], ["robustness", "--runs", "2"]])
def test_a_command_comparing_worlds_says_a_scenario_without_faults_needs_one(tmp_path, command):
    p = _without_faults(tmp_path)
    r = runner.invoke(app, [command[0], str(p), *command[1:]])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
    out = _flat(r.output)
    assert "the scenario has no faults" in out and "needs at least one fault" in out
    assert "simulate and validate run a scenario without faults" in out


def test_explicit_removals_of_a_scenario_without_faults_are_negative_controls(tmp_path):
    from counterfault.io.scenario import load_scenario

    p = _without_faults(tmp_path)
    p.write_text(p.read_text().replace('removals = "all_subsets"', 'removals = [["F_L3"]]'))
    case = load_scenario(p).case()
    assert case.removals == (("F_L3",),) and not case.factual.faults


# -- a study whose runs all failed ------------------------------------------------------------
@pytest.fixture(scope="module")
def failed_study():
    """A finished two-run study of angle-ripple (1 s) whose rows are then marked failed, as a
    study whose every drawn plant was refused would be."""
    import dataclasses

    from counterfault.experiments.robustness import run_study
    from counterfault.io.scenario import load_scenario

    sc = load_scenario("angle-ripple").model_copy(update={"duration": 1.0})
    res = run_study(sc, 2, batch_size=2)
    t = res.table.copy()
    t["status"], t["reason"] = "error", "simulation refused: the state is not finite"
    for c in t.columns:
        if c == "success" or c.startswith("success["):
            t[c] = False
    return res, dataclasses.replace(res, table=t)


def test_a_study_whose_runs_all_failed_says_so_and_prints_no_nan(failed_study):
    ok, failed = failed_study
    assert ok.finished == 2 and failed.finished == 0
    text = failed.text(80)
    assert "no run finished: all 2 runs failed" in " ".join(text.split())
    assert "nan" not in text.lower()
    assert "no run finished" not in ok.text(80)


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_robustness_exits_1_when_no_run_finished_and_0_otherwise(
    failed_study, monkeypatch, json_flag
):
    import counterfault.experiments.robustness as rb

    for res, code in zip(failed_study, (0, 1), strict=True):
        monkeypatch.setattr(rb, "run_study", lambda *a, _r=res, **k: _r)
        r = runner.invoke(app, ["robustness", "angle-ripple", "--runs", "2", *json_flag])
        assert r.exit_code == code, r.output
        assert "nan" not in r.output.lower().replace("nan_", "")
