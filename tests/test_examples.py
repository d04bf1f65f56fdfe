"""The examples in examples/ run, and say what they claim."""

import math
import runpy
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from counterfault.cli import app

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
runner = CliRunner()


@pytest.mark.parametrize("name", ["datasheet-check.toml", "locked-rotor.toml"])
def test_example_scenarios_validate(name):
    r = runner.invoke(app, ["validate", str(EXAMPLES / name)])
    assert r.exit_code == 0, r.output


def test_datasheet_check_reproduces_the_datasheet_points(tmp_path):
    r = runner.invoke(
        app, ["simulate", str(EXAMPLES / "datasheet-check.toml"), "--out", str(tmp_path)]
    )
    assert r.exit_code == 0, r.output
    d = pd.read_csv(tmp_path / "trajectory.csv")
    idle, loaded = d[(d.t > 0.25) & (d.t < 0.3)], d[d.t > 0.55]
    assert idle.omega.mean() * 30 / math.pi == pytest.approx(7576, rel=2e-3)
    assert idle.i_a.mean() == pytest.approx(0.137, rel=1e-2)
    assert loaded.i_a.mean() == pytest.approx(6.0, rel=1e-2)
    assert (tmp_path / "summary.json").exists() and (tmp_path / "figure.png").exists()


def test_locked_rotor_holds_omega_and_draws_the_stall_current(tmp_path):
    r = runner.invoke(
        app,
        [
            "simulate",
            str(EXAMPLES / "locked-rotor.toml"),
            "--out",
            str(tmp_path),
            "--format",
            "parquet",
        ],
    )
    assert r.exit_code == 0, r.output
    d = pd.read_parquet(tmp_path / "trajectory.parquet")
    blocked = d[d.t < 0.05]
    assert (blocked.omega == 0.0).all()
    assert blocked.i_a.max() == pytest.approx(6.0 / 0.299, rel=5e-3)
    assert (d[d.t > 0.06].omega > 0).all()


def test_quickstart_script_runs(capsys):
    runpy.run_path(str(EXAMPLES / "quickstart.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "FEF3 is necessary for the angle-synchronous ripple" in out


def test_worlds_script_runs_and_the_held_winding_stays_at_350_K(capsys):
    runpy.run_path(str(EXAMPLES / "worlds.py"), run_name="__main__")
    assert "'held': 76.85" in capsys.readouterr().out
