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
