"""Nothing bad gets through: divergence, absurd numbers, paths, OS errors, memory, JSON, tables.

One section per class of bad input or failure; each checks the refusal (exit code 2 in the
CLI, the field path, the value and the rule in the message) and that nothing was written.
"""

from __future__ import annotations

import json
import math
import os
import time

import pytest
from typer.testing import CliRunner

from counterfault.cli import app
from counterfault.io.scenario import ScenarioError, load_scenario, parse_scenario
from counterfault.scm.interventions import World
from counterfault.sim.divergence import NonFiniteStateError
from counterfault.sim.engine import SimOptions, simulate

runner = CliRunner()


def _write(tmp_path, text: str, name: str = "s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# -- 1. divergence ------------------------------------------------------------------------------
DIVERGING = """
name = "div"
duration = 0.3
[initial]
omega = 1e12   # rad/s: the friction and back-EMF terms overflow within a few steps
[[faults]]
id = "FEF3"
magnitude = 2.0
[analysis]
"""


def test_a_diverging_world_stops_the_run_naming_world_time_and_state(plant, nominal):
    w = World("spinning", nominal, initial={"omega": 1e12})
    with pytest.raises(NonFiniteStateError) as exc:
        simulate(plant, [World("calm", nominal), w], options=SimOptions(duration=0.3))
    msg = str(exc.value)
    assert "'spinning'" in msg and "omega = nan" in msg and "t = " in msg, msg
    assert exc.value.world == "spinning" and 0 < exc.value.t <= 0.3


def test_a_diverging_scenario_exits_2_and_writes_nothing(tmp_path):
    sc = _write(tmp_path, DIVERGING)
    for cmd in (["explain", str(sc), "--json"], ["simulate", str(sc)]):
        r = runner.invoke(app, [*cmd, "--out", str(tmp_path / "out")])
        assert r.exit_code == 2, r.output
        assert "diverged" in r.output and "'factual'" in r.output
        assert not (tmp_path / "out").exists()


def test_a_study_whose_nominal_worlds_diverge_at_once_is_refused_before_the_first_run():
    # (a drawn run that diverges is an error with its reason: tests/test_robustness.py)
    from counterfault.experiments.robustness import run_study

    sc = load_scenario("angle-ripple").model_copy(
        update={"duration": 0.3, "initial": {"omega": 1e12}}
    )
    with pytest.raises(ScenarioError, match="within the first 1000 steps") as exc:
        run_study(sc, 2, batch_size=2)
    assert "diverged" in str(exc.value) and "not finite" in str(exc.value)


# -- 2. absurd numbers --------------------------------------------------------------------------
BASE = {"name": "t", "duration": 0.1}
NAN, INF = math.nan, math.inf


def refused(update, *fragments):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario({**BASE, **update})
    for f in fragments:
        assert f in str(exc.value), str(exc.value)


@pytest.mark.parametrize(
    "update, path, rule",
    [
        ({"analysis": {"thresholds": {"Tw_lim_C": NAN}}}, "analysis.thresholds.Tw_lim_C", "finite"),
        ({"analysis": {"thresholds": {"Tw_lim_C": -INF}}}, "Tw_lim_C", "finite"),
        ({"analysis": {"thresholds": {"Th_lim_C": -300.0}}}, "Th_lim_C", "-273.15"),
        ({"analysis": {"weights": {"angle": INF}}}, "analysis.weights.angle", "finite"),
        ({"analysis": {"sector": {"theta0": NAN}}}, "analysis.sector.theta0", "finite"),
        ({"sensors": {"sigma": {"i": 1e300}}}, "sensors.sigma", "1e+12"),
        ({"parameters": {"eps": 5e-324}}, "parameters", "1e-100"),
        ({"duration": INF}, "duration", "finite"),
        ({"duration": 1e-9}, "duration", "one step"),
        ({"dt": 1e-300}, "dt", "greater than or equal to"),
        ({"controller": {"kp": INF}}, "controller.kp", "finite"),
        (
            {"reference": {"kind": "piecewise_linear", "times": [0, NAN], "values": [0, 1]}},
            "reference.times[1]",
            "finite",
        ),
        ({"reference": {"kind": "ramp", "slope": INF}}, "reference.slope", "finite"),
        (
            {"load": {"kind": "sine", "amplitude": NAN, "frequency": 1.0}},
            "load.amplitude",
            "finite",
        ),
        ({"ambient_C": {"kind": "constant", "value": -300.0}}, "ambient_C", "absolute zero"),
        ({"initial": {"omega": NAN}}, "initial.omega", "finite"),
        (
            {"faults": [{"id": "FEF3", "magnitude": 1.0, "theta0": NAN}]},
            "faults[0].theta0",
            "finite",
        ),
        ({"faults": [{"id": "FMF4", "magnitude": 1e300}]}, "faults[0].magnitude", "1e+12"),
        (
            {"interventions": [{"kind": "set_variable", "target": "T_w", "value": NAN}]},
            "interventions[0].value",
            "finite",
        ),
        ({"seed": True}, "seed", "boolean"),
        ({"seed": 10**400}, "seed", "401 digits"),
        ({"parameters": {"R0": True}}, "parameters.R0", "boolean"),
    ],
)
def test_non_finite_huge_or_tiny_numbers_are_refused_with_path_value_and_rule(update, path, rule):
    refused(update, path, rule)


def test_a_400_digit_integer_in_an_expression_is_refused():
    iv = {"kind": "replace_mechanism", "target": "P_h", "expr": "eta_h * " + "9" * 400}
    refused({"interventions": [iv]}, "400 digits", "out of range")


# -- 9. messages in the user's words --------------------------------------------------------------
def test_messages_name_the_field_as_written_not_the_internal_parameter():
    fault = {"id": "FEF3", "magnitude": 1.0, "delta": 1e-3}
    refused(
        {"faults": [{"id": "FMF2", "magnitude": 0.1}, fault | {"delta": 4.0}]}, "faults[1].delta"
    )
    with pytest.raises(ValueError, match="finite number > 0, got inf"):
        from counterfault.control.controller import PIController

        PIController(kp=math.inf)


# -- 10. the Python API ---------------------------------------------------------------------------
def test_api_arguments_are_checked_and_named(plant, nominal):
    with pytest.raises(ValueError, match="path is empty"):
        load_scenario("")
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(".")
    with pytest.raises(TypeError, match="path must be"):
        load_scenario(3)
    with pytest.raises(ValueError, match="group must be an integer >= 0"):
        World("w", nominal, group=-1)
    with pytest.raises(TypeError, match="seeds\\[0\\] must be an integer"):
        simulate(plant, [World("w", nominal)], options=SimOptions(duration=0.01), seeds=(1.5,))
    with pytest.raises(ValueError, match="initial\\['omega'\\] must be a finite number"):
        World("w", nominal, initial={"omega": math.nan})
    with pytest.raises(ValueError, match="value must be a finite number"):
        from counterfault.scm.interventions import SetVariable

        SetVariable("T_w", math.nan)


# -- 3. validate runs every check a command runs -------------------------------------------------
@pytest.mark.parametrize(
    "body, fragment",
    [
        ('[parameters]\neps = 0.01\n[[faults]]\nid = "FMF2"\nmagnitude = 0.1\n', "stability bound"),
        ("[simulation]\nrecord_rate = 3000.0\n", "simulation.record_rate"),
        ("[simulation]\nrecord_rate = 1e-300\n", "simulation.record_rate"),
        ("[sensors]\nsigma = { bogus = 0.1 }\n", "unknown sensor"),
        (
            '[[faults]]\nid = "FEF3"\nmagnitude = 2.0\n[analysis]\nrecord_rate = 3000.0\n',
            "analysis.record_rate",
        ),
    ],
)
def test_validate_refuses_what_a_command_refuses(tmp_path, body, fragment):
    sc = _write(tmp_path, f'name = "v"\nduration = 0.05\n{body}')
    v = runner.invoke(app, ["validate", str(sc)])
    assert v.exit_code == 2 and fragment in v.output, v.output
    cmd = "explain" if "analysis" in body else "simulate"
    r = runner.invoke(app, [cmd, str(sc), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert not (tmp_path / "o").exists()


# -- 4. nothing written outside --out ------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../x", "/elsewhere/x", "a/b", ".hidden", "x" * 101, ""])
def test_a_scenario_name_that_is_a_path_is_refused(tmp_path, name):
    sc = _write(tmp_path, f"name = {json.dumps(name)}\nduration = 0.05\n[analysis]\n")
    for cmd in (["validate", str(sc)], ["explain", str(sc), "--out", str(tmp_path / "o")]):
        r = runner.invoke(app, cmd)
        assert r.exit_code == 2 and "name" in r.output and "plain name" in r.output, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


# -- 5. operating-system errors --------------------------------------------------------------------
def test_os_errors_name_the_path_and_exit_2_before_any_work(tmp_path):
    a_file = _write(tmp_path, "x", "plain.txt")
    cases = [
        (["validate", str(tmp_path)], "is a folder"),
        (["validate", "/dev/zero"], "not a regular file"),
        (["explain", "angle-ripple", "--out", str(a_file)], "exists and is not a folder"),
        (["simulate", "angle-ripple", "--out", str(a_file / "sub")], "is not a folder"),
        (["reproduce", "angle-ripple", "--out", str(a_file)], "not a folder"),
        (["robustness", "angle-ripple", "--out", str(a_file)], "not a folder"),
    ]
    if os.geteuid() != 0:  # root may read and write anything
        locked = _write(tmp_path, "duration = 1.0\n", "locked.toml")
        locked.chmod(0)
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        cases += [
            (["validate", str(locked)], "locked.toml: cannot read it"),
            (["explain", "angle-ripple", "--out", str(ro / "o")], "not writable"),
        ]
    t0 = time.perf_counter()
    for cmd, fragment in cases:
        r = runner.invoke(app, cmd)
        assert r.exit_code == 2, (cmd, r.output)
        assert fragment in r.output and "Traceback" not in r.output, (cmd, r.output)
    assert time.perf_counter() - t0 < 10  # refused before any simulation (each takes minutes)


# -- 6. memory -----------------------------------------------------------------------------------
def test_a_run_whose_records_do_not_fit_in_memory_is_refused_with_the_figure(tmp_path):
    sc = _write(
        tmp_path,
        'name = "long"\nduration = 1e9\n[[faults]]\nid = "FEF3"\nmagnitude = 1.0\n[analysis]\n',
    )
    for cmd in (["validate", str(sc)], ["explain", str(sc), "--out", str(tmp_path / "o")]):
        r = runner.invoke(app, cmd)
        assert r.exit_code == 2, r.output
        assert "GiB of records" in r.output and "lower the record rate" in r.output, r.output
    r = runner.invoke(
        app, ["simulate", "overheating", "--duration", "1e9", "--out", str(tmp_path / "o")]
    )
    assert r.exit_code == 2 and "GiB of records" in r.output, r.output
    assert not (tmp_path / "o").exists()


# -- 7. strict JSON --------------------------------------------------------------------------------
def _strict_json(text: str):
    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_undefined_scores_are_null_in_strict_json_and_empty_in_the_csv(tmp_path):
    # 0.05 s from a quarter turn away: the rotor never enters the diagnostic sector, so the
    # in-sector scores have no sample
    sc = load_scenario("angle-ripple").model_dump() | {"duration": 0.05}
    path = _write(tmp_path, "")
    path.write_text(_toml(sc))
    r = runner.invoke(app, ["explain", str(path), "--json", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    printed = _strict_json(r.stdout)
    saved = _strict_json((tmp_path / "o" / "angle-ripple" / "result.json").read_text())
    for d in (printed, saved):
        scores = d["branches"][0]["scores"]
        assert scores["rmse_theta_in"] is None and scores["peak_current_in"] is None
        assert isinstance(scores["rmse_theta"], float)
    csv_text = (tmp_path / "o" / "angle-ripple" / "branches.csv").read_text()
    assert "nan" not in csv_text.lower() and "inf" not in csv_text.lower()


def _toml(data) -> str:
    """A scenario mapping as TOML (inline tables; the test's own writer)."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float) and math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        items = [f"{json.dumps(str(k))} = {value(x)}" for k, x in v.items() if x is not None]
        return "{" + ", ".join(items) + "}"

    return "".join(f"{json.dumps(k)} = {value(v)}\n" for k, v in data.items() if v is not None)


# -- 11. tables at 80 columns and in a pipe ---------------------------------------------------
@pytest.mark.parametrize("name", ["angle-ripple", "overheating"])
def test_the_reproduction_tables_fit_80_columns_with_no_number_cut(tmp_path, name):
    import dataclasses
    import io

    from rich.console import Console

    from counterfault.report.tables import _cells, rich_tables
    from counterfault.responsibility.analysis import explain

    ex = explain(load_scenario(name).model_copy(update={"duration": 0.5}))
    # wider numbers than the paper's (the layout must not depend on luck)
    big = [
        dataclasses.replace(b, scores={k: v * 1e4 for k, v in b.scores.items()})
        for b in ex.branches
    ]
    for e in (ex, dataclasses.replace(ex, branches=tuple(big))):
        buf = io.StringIO()
        console = Console(file=buf, width=80, color_system=None)  # as in a pipe
        for t in rich_tables(e, 80):
            console.print(t)
        text = buf.getvalue()
        assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80, text
        names, cols = _cells(e)
        for head, cells in cols:  # every column is there, every cell in full
            assert head in text
            for c in cells:
                assert c in text, (head, c, text)
    # the command itself, piped (CliRunner is no terminal: Rich uses 80 columns)
    path = tmp_path / "s.toml"
    path.write_text(_toml(load_scenario(name).model_dump() | {"duration": 0.5}))
    r = runner.invoke(app, ["explain", str(path)], env={"COLUMNS": "80"})
    assert r.exit_code == 0, r.output
    assert "…" not in r.stdout and "Tw ev" in r.stdout
    assert max(len(line) for line in r.stdout.splitlines()) <= 80
