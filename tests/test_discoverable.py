"""Everything a file can say is discoverable: built-in plant files, field lists, hints."""

from __future__ import annotations

import dataclasses

import pytest
from typer.testing import CliRunner

from counterfault.cli import app
from counterfault.io.plantfile import load_plant

runner = CliRunner()

#: Plant fields that are functions: compared by their values at the default parameters
CALLABLE_FIELDS = ("initial", "stiff_probes")


def _same_plant(a, b) -> None:
    """Every field of :class:`~counterfault.scm.model.Plant` equal (a field added later is
    compared too), the functions by their values."""
    for f in dataclasses.fields(a):
        if f.name in CALLABLE_FIELDS or f.name == "doc":
            continue
        if f.name == "symptoms" and getattr(a.symptoms, "events", None) is None:
            assert a.symptoms is b.symptoms, f.name  # a built-in symptom set: the same object
            continue
        assert getattr(a, f.name) == getattr(b, f.name), f.name
    u = {x: 0.0 for x in a.input_names} | (
        {a.roles["ambient"]: 300.0} if "ambient" in a.roles else {}
    )
    p = b.defaults()
    assert a.stiff_probes(p, u) == b.stiff_probes(p, u)
    assert {s: a.initial[s](p, u) for s in a.state_names} == {
        s: b.initial[s](p, u) for s in b.state_names
    }


@pytest.mark.parametrize("name", ["dc_motor", "three_tank"])
def test_plants_show_prints_a_complete_file_that_loads_to_the_built_in_plant(name, tmp_path):
    r = runner.invoke(app, ["plants", "--show", name])
    assert r.exit_code == 0, r.output
    path = tmp_path / f"{name}.toml"
    path.write_text(r.stdout)
    _same_plant(load_plant(str(path)), load_plant(name))


def test_plants_show_refuses_an_unknown_plant_naming_the_built_ins():
    r = runner.invoke(app, ["plants", "--show", "four_tank"])
    assert r.exit_code == 2
    assert "no built-in plant 'four_tank'" in r.output and "three_tank" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)
