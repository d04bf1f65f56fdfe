"""What the command line prints reads as written: help texts, built-in lists, README."""

from __future__ import annotations

import re
from pathlib import Path

import typer
from typer.testing import CliRunner

from counterfault.cli import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


def _commands() -> dict[str, object]:
    return dict(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


def test_every_bracketed_word_of_every_help_text_is_printed():
    """Rich reads ``[analysis]`` or ``[s]`` as markup and drops it unless escaped (``\\[s]``):
    every bracketed word a help text means to show must appear in the rendered --help."""
    checked = 0
    for name, cmd in _commands().items():
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        wanted = set()
        for text in texts:
            shown = text.replace("\\[", "[")  # what the reader should see
            wanted |= set(re.findall(r"\[[^\]\s]*\]", shown))
        r = runner.invoke(app, [name, "--help"], env={"COLUMNS": "200", "TERMINAL_WIDTH": "200"})
        assert r.exit_code == 0, r.output
        for word in wanted:
            assert word in r.output, f"counterfault {name} --help lost {word!r}"
            checked += 1
    assert checked >= 5  # the scenario argument's [analysis], the [s] of every dt / duration


def test_readme_lists_each_builtin_scenario_once():
    from counterfault.experiments import builtin_names

    line = next(
        ln
        for ln in (ROOT / "README.md").read_text().splitlines()
        if ln.startswith("counterfault scenarios ") and "# built-in:" in ln
    )
    listed = [s.strip() for s in line.split("# built-in:")[1].split(",")]
    assert listed == builtin_names()


# -- tables a user can read --------------------------------------------------------------------
def test_a_table_column_shows_every_difference_a_verdict_can_name():
    from counterfault.report.tables import column_cells

    # the three-tank user's case: levels of 0.007 m, a severity of 0.000484 m between them
    cells = column_cells([0.007, 0.007484, 0.0069], "min_h3")
    assert len(set(cells)) == 3 and cells[0] == "0.0070"
    # at least the quantity's own decimals; rounding noise does not add digits
    assert column_cells([107.14, 107.14 + 1e-9, 98.4], "max_Tw_C") == ["107.14", "107.14", "98.40"]
    assert column_cells([0.5, 0.25], "max_h1") == ["0.500", "0.250"]
    assert column_cells([float("nan"), 1.0], "x") == ["-", "1.000"]


def _tank_with_four_faults(tmp_path) -> Path:
    import tomllib

    from counterfault.experiments import builtin_path

    sys_path = tmp_path / "tank4.toml"
    data = tomllib.loads(builtin_path("three-tank").read_text())
    body = builtin_path("three-tank").read_text().split("[[faults]]")[0]
    faults = (
        '[[faults]]\nid = "F_L3"\nrelative = 0.4\n\n[[faults]]\nid = "F_C13"\nrelative = 0.3\n\n'
        '[[faults]]\nid = "F_P1"\nrelative = 0.1\n\n[[faults]]\nid = "F_S1"\nmagnitude = 0.01\n\n'
    )
    rest = "[simulation]" + builtin_path("three-tank").read_text().split("[simulation]")[1]
    sys_path.write_text(body.replace("duration = 1500.0", "duration = 5.0") + faults + rest)
    assert data["duration"] == 1500.0
    return sys_path


def test_attribute_tables_fit_80_columns_in_a_pipe_with_nothing_cut(tmp_path):
    import io

    from rich.console import Console

    from counterfault.attribution.analysis import attribute
    from counterfault.attribution.coalitions import AttributionSetup
    from counterfault.io.scenario import load_scenario
    from counterfault.report.attribution import rich_tables

    path = _tank_with_four_faults(tmp_path)
    setup = AttributionSetup.from_scenario(load_scenario(path))
    a = attribute(setup, setup.candidates(None), windows=True)
    buf = io.StringIO()
    console = Console(file=buf, width=80, color_system=None)  # as in a pipe
    tables = rich_tables(a, 80)
    for t in tables:
        console.print(t)
    text = buf.getvalue()
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80, text
    for t in tables:  # every header and every cell in full
        for col in t.columns:
            assert str(col.header) in text
            for cell in col._cells:
                assert str(cell) in text, (col.header, cell)
    windows = [t for t in tables if str(t.columns[0].header) == "window [s]"][0]
    labels = [str(c) for c in windows.columns[0]._cells]
    assert len(set(labels)) == len(labels)  # window edges with the digits that tell them apart
    r = runner.invoke(app, ["attribute", str(path)], env={"COLUMNS": "80"})
    assert r.exit_code == 0, r.output
    assert "…" not in r.stdout and max(len(line) for line in r.stdout.splitlines()) <= 80


def test_a_negative_control_line_names_its_event(tmp_path):
    from counterfault.io.scenario import load_scenario
    from counterfault.responsibility.analysis import explain

    path = _tank_with_four_faults(tmp_path)
    text = path.read_text().replace('removals = "all_subsets"', 'removals = "each_candidate"')
    path.write_text(text.replace('id = "F_S1"\nmagnitude = 0.01', 'id = "F_S1"\nmagnitude = 0.0'))
    sc = load_scenario(path).model_copy(update={"faults": load_scenario(path).faults[:3]})
    ex = explain(sc, record_rate=None)
    neg = [v.text for v in ex.verdicts if v.negative_control]
    assert len(neg) == 3 and len(set(neg)) == 3  # one per scored event, no two alike
    assert any("negative control of tank 3 running below its minimum level" in t for t in neg)


def test_summary_json_gives_each_trajectory_column_in_the_plants_own_unit(tmp_path):
    import json

    path = _tank_with_four_faults(tmp_path)
    r = runner.invoke(app, ["simulate", str(path), "--out", str(tmp_path / "s"), "--no-figure"])
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    header = (tmp_path / "s" / "trajectory.csv").read_text().splitlines()[0].split(",")
    units = summary["units"]
    assert list(units) == header and all(units.values())
    assert units["h1"] == units["h1_meas"] == units["ref_h2"] == "m" and units["q1"] == "m^3/s"
    assert "K" not in units.values()


def test_every_commands_help_shows_its_options_in_full_at_80_columns(monkeypatch):
    # rich cuts a cell that does not fit its column with an ellipsis: an option name cut so
    # ("--no-allow-unstab…", "--no-calibration-ca…") is one a user cannot type from the help.
    # Typer reads TERMINAL_WIDTH once, when its help module is first imported (a test before
    # this one may have set 200): the width is left to COLUMNS here
    import typer.rich_utils

    monkeypatch.setattr(typer.rich_utils, "MAX_WIDTH", None)
    names = sorted(typer.main.get_command(app).commands)
    assert {"explain", "simulate", "diagnose"} <= set(names)
    for name in names:
        r = runner.invoke(app, [name, "--help"], env={"COLUMNS": "80"})
        assert r.exit_code == 0, (name, r.output)
        assert "…" not in r.output, (name, r.output)
        assert max(len(line) for line in r.output.splitlines()) <= 80, name


def test_explain_refuses_a_negative_sample_count_with_exit_2():
    r = runner.invoke(app, ["explain", "overheating", "--samples", "-1"])
    assert r.exit_code == 2 and "--samples must be 0 or more, got -1" in r.output
