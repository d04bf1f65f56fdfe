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
