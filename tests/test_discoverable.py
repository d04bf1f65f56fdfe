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


# -- errors that say what is allowed ------------------------------------------------------------
def _three_tank_data() -> dict:
    import tomllib

    from counterfault.experiments import builtin_path

    return tomllib.loads(builtin_path("three-tank").read_text())


def _scenario_error(data: dict) -> str:
    from counterfault.io.scenario import ScenarioError, parse_scenario

    with pytest.raises(ScenarioError) as exc:
        parse_scenario(data, "my.toml")
    return str(exc.value)


def test_an_unknown_field_lists_the_fields_allowed_where_it_stands():
    data = _three_tank_data()
    data["controller"]["gain_margin"] = 6.0
    data["faults"][0]["sign"] = "positive"
    data["reference"] = {
        "kind": "sum",
        "terms": [{"kind": "step", "time": 1.0, "after": 0.5, "x": 1}],
    }
    msg = _scenario_error(data)
    assert "controller.gain_margin: unknown field (not allowed here; allowed: kind, kp, ki," in msg
    assert "faults[0].sign: unknown field (not allowed here; allowed: id, magnitude," in msg
    assert (
        "reference.terms[0].x: unknown field (not allowed here; allowed: kind, time, after, before)"
        in msg
    )


def test_an_unknown_field_that_belongs_to_a_section_below_says_where_it_goes():
    data = _three_tank_data()
    data["analysis"]["saturation_fraction"] = 0.9
    data["record_rate"] = 10.0
    msg = _scenario_error(data)
    assert "saturation_fraction is a field of analysis.thresholds" in msg
    assert "record_rate is a field of analysis or simulation" in msg


def test_an_unknown_field_of_a_plant_file_lists_the_fields_allowed():
    from importlib import resources

    import tomllib

    from counterfault.io.plantfile import PlantFileError, plant_from_data

    text = (resources.files("counterfault") / "plants" / "three_tank.toml").read_text()
    data = tomllib.loads(text)
    data["loops"][0]["kp"] = 2.7
    data["sensors"]["h1"]["offset"] = 0.0
    with pytest.raises(PlantFileError) as exc:
        plant_from_data(data, "tank.toml")
    msg = str(exc.value)
    assert "loops.0.kp: unknown field (not allowed here; allowed: actuator, sensor" in msg
    assert "sensors.h1.offset: unknown field (not allowed here; allowed: signal, rate, sigma" in msg


def test_a_record_rate_that_is_no_whole_number_of_steps_says_which_rates_are(tmp_path):
    p = tmp_path / "tank.toml"
    p.write_text('plant = "three_tank"\nduration = 10.0\ndt = 0.01\n')
    r = runner.invoke(app, ["validate", str(p)])
    assert r.exit_code == 2
    out = " ".join(r.output.split())
    assert "simulation.record_rate: the sampling period 1/1000 Hz is not a whole number" in out
    assert "a rate of 1/(k dt) for a whole k is, e.g. 100 Hz (every 1 step)" in out


# -- the documentation lists every field ------------------------------------------------------
def test_every_field_has_a_meaning_and_the_docs_hold_the_current_field_tables():
    from pathlib import Path

    from counterfault.io.fielddocs import problems, stale

    assert problems() == []
    docs = Path(__file__).resolve().parents[1] / "docs"
    assert stale(docs) == []
    text = (docs / "scenarios.md").read_text()
    for field in (
        "`dt` | number | 0.0001 | >= 1e-07, <= 0.01",
        "`simulation.record_rate`",
        "`analysis.thresholds.saturation_fraction` | number | 0.98 | > 0, <= 1",
        "`references` |",
    ):
        assert field in text, field
    assert "`sensors.NAME.unit` | text | required" in (docs / "plants.md").read_text()


def test_a_new_field_without_a_meaning_is_found(monkeypatch):
    from counterfault.io import fielddocs

    notes = dict(fielddocs.SCENARIO_NOTES)
    del notes["edition"]
    notes["no_such_field"] = "x"
    monkeypatch.setattr(fielddocs, "SCENARIO_NOTES", notes)
    found = fielddocs.problems()
    assert "scenario field edition: no meaning (a description or a note)" in found
    assert "scenario note no_such_field: no such field" in found
