"""Fuzzing: mutated built-in scenarios never crash ``validate`` or a shortened ``explain``.

Each generated case takes a built-in scenario (shortened to a few hundred steps), applies one
to three mutations (a number swapped for NaN, inf, a huge or tiny value, a wrong type, an
unknown name, a deleted field or section, an unknown field, a 400-digit integer in an
expression) and runs ``counterfault validate`` and ``counterfault explain --json --out``.
Both must exit with 0 or 2 and no traceback; ``explain`` must print strict JSON, write only
finite numbers and nothing outside ``--out``; and whatever ``explain`` refuses, ``validate``
refuses too, except a state that stops being finite later than ``validate``'s first steps and a
scenario without ``[analysis]`` or without faults (nothing to compare).

A second generator (:func:`physical_cases`) draws the physical dead ends a user met: a replaced
mechanism that divides by zero or overflows ``exp``, an initial state outside the physical range
(a negative absolute temperature, an absurd speed or level), a load of absurd magnitude, a
fault magnitude of either sign; there ``validate`` must refuse exactly what ``explain`` refuses.
The default budget is small; the slow test runs many more cases.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from counterfault.cli import app
from counterfault.experiments import builtin_names, builtin_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

runner = CliRunner()

#: where a mutated scenario name may try to write: replaced by a folder beside --out
ABSOLUTE = "@ABSOLUTE@"
#: the marker of a refusal that only a simulation can find
DIVERGED = "not finite"


def _bases() -> dict[str, dict[str, Any]]:
    out = {}
    for name in builtin_names():
        path = builtin_path(name)
        assert path is not None
        data = tomllib.loads(path.read_text())
        data["duration"] = 0.05  # 500 steps: a case costs milliseconds once compiled
        out[name] = data
    # the overheating scenario with the optional sections the built-ins leave out
    extra = copy.deepcopy(out["overheating"])
    extra["name"] = "extras"
    extra["faults"].append({"id": "FMF4", "magnitude": 0.01, "theta0": 0.5, "delta": 0.2})
    extra["interventions"] = [
        {"kind": "replace_mechanism", "target": "P_h", "expr": "eta_h * k_v * omega ** 2 + 1"},
        {"kind": "set_parameter", "target": "R_wh", "value": 2.0, "start": 0.02},
    ]
    extra["sensors"] = {"noise": True, "encoder_counts": 2048, "sigma": {"i": 0.01}}
    extra["simulation"] = {"record_rate": 1000.0}
    extra["analysis"]["sector"] = {"theta0": 0.0, "delta_deg": 15.0}
    out["extras"] = extra
    return out


BASES = _bases()

VALUES: list[Any] = [
    math.nan,
    math.inf,
    -math.inf,
    1e300,
    -1e300,
    1e-300,
    5e-324,
    1e-9,
    1e9,
    -1.0,
    0,
    0.0,
    10**400,
    True,
    "bogus",
    "../../escape",
    ABSOLUTE,
    [],
    {},
]


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value inside ``obj`` (dict keys and list indices)."""
    out = []
    items = (
        obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else []
    )
    for k, v in items:
        out.append((*prefix, k))
        out += _paths(v, (*prefix, k))
    return out


def _parent(data: Any, path: tuple) -> Any:
    for k in path[:-1]:
        data = data[k]
    return data


def _mutate(data: dict[str, Any], draw: Any) -> list[str]:
    """Apply one mutation to ``data`` in place; return what it did (for the failure note)."""
    numbers = [p for p in _paths(data) if type(_parent(data, p)[p[-1]]) in (int, float)]
    if numbers and draw(st.booleans()):  # half the mutations hit a number
        path = draw(st.sampled_from(numbers))
        parent, key = _parent(data, path), path[-1]
        value = draw(st.sampled_from(VALUES[:15]))  # numbers, a bool, a string
        parent[key] = value
        return [f"{path} = {value!r}"]
    path = draw(st.sampled_from(_paths(data)))
    parent, key = _parent(data, path), path[-1]
    ops = ["set", "set", "set", "delete", "unknown_field"]
    if isinstance(parent, dict):
        ops.append("rename_key")
    if isinstance(parent[key], str) and not isinstance(parent, list):
        ops.append("long_integer")
    op = draw(st.sampled_from(ops))
    if op == "set":
        value = draw(st.sampled_from(VALUES))
        parent[key] = copy.deepcopy(value)
        return [f"{path} = {value!r}"]
    if op == "delete":
        del parent[key]
        return [f"del {path}"]
    if op == "rename_key":
        parent["bogus"] = parent.pop(key)
        return [f"rename {path} -> bogus"]
    if op == "long_integer":
        parent[key] = f"{parent[key]} + {'9' * 400}"
        return [f"{path} += 400-digit integer"]
    target = parent[key] if isinstance(parent[key], dict) else data
    target["bogus_field"] = 1.0
    return [f"unknown field under {path}"]


@st.composite
def cases(draw: Any) -> tuple[dict[str, Any], list[str]]:
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    done = [name]
    for _ in range(draw(st.integers(1, 3))):
        if not _paths(data):
            break
        done += _mutate(data, draw)
    return data, done


# -- writing TOML (the test's own: TOML output is no dependency of the package) ----------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return (
            "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
        )
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    return "".join(f"{json.dumps(str(k))} = {_toml_value(v)}\n" for k, v in data.items())


def _substitute(obj: Any, old: str, new: str) -> Any:
    if isinstance(obj, dict):
        return {k: _substitute(v, old, new) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_substitute(v, old, new) for v in obj]
    return new if obj == old else obj


# -- the properties ------------------------------------------------------------------------------
def _strict_json(text: str) -> Any:
    def refuse(token: str) -> Any:
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def _non_finite_cells(path: Path) -> list[str]:
    bad = []
    with open(path, newline="") as fh:
        for row in csv.reader(fh):
            for cell in row:
                try:
                    x = float(cell)
                except ValueError:
                    continue
                if not math.isfinite(x):
                    bad.append(cell)
    return bad


def problems(data: dict[str, Any], root: Path) -> list[str]:
    """Everything wrong with how validate and explain treat the scenario ``data``."""
    data = _substitute(data, ABSOLUTE, str(root / "absolute"))
    found: list[str] = []
    scenario = root / "scenario.toml"
    scenario.write_text(to_toml(data))
    out = root / "work" / "out"
    val = runner.invoke(app, ["validate", str(scenario)])
    for cmd, r in (("validate", val),):
        if r.exit_code not in (0, 2) or (r.exception and not isinstance(r.exception, SystemExit)):
            found.append(f"{cmd}: exit {r.exit_code}, {type(r.exception).__name__}: {r.exception}")
    try:
        steps = float(data.get("duration", 0)) / float(data.get("dt", 1e-4))
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        steps = math.nan
    if math.isfinite(steps) and steps > 2e4:  # a long run (not this test's business)
        return found
    ex = runner.invoke(app, ["explain", str(scenario), "--json", "--out", str(out)])
    if ex.exit_code not in (0, 2) or (ex.exception and not isinstance(ex.exception, SystemExit)):
        found.append(f"explain: exit {ex.exit_code}, {type(ex.exception).__name__}: {ex.exception}")
    if ex.exit_code == 0:
        try:
            _strict_json(ex.stdout)
        except ValueError as exc:
            found.append(f"explain --json: not strict JSON ({exc})")
        for p in sorted(out.rglob("*")) if out.exists() else []:
            if p.suffix == ".json":
                try:
                    _strict_json(p.read_text())
                except ValueError as exc:
                    found.append(f"{p.name}: not strict JSON ({exc})")
            elif p.suffix == ".csv" and _non_finite_cells(p):
                found.append(f"{p.name}: non-finite numbers {_non_finite_cells(p)[:3]}")
            elif p.suffix == ".md" and re.search(r"\b(nan|inf)\b", p.read_text()):
                found.append(f"{p.name}: non-finite numbers")
    if ex.exit_code == 2 and val.exit_code == 0:
        allowed = any(
            m in ex.output
            for m in (DIVERGED, "no [analysis] section", "the scenario has no faults")
        )
        if not allowed:
            found.append(f"explain refused what validate accepted: {ex.output.strip()[:300]}")
    for p in root.rglob("*"):
        if p.is_file() and p != scenario and out not in p.parents:
            found.append(f"wrote {p.relative_to(root)} outside --out")
    return found


def _check(case: tuple[dict[str, Any], list[str]]) -> None:
    data, done = case
    with tempfile.TemporaryDirectory() as tmp:
        found = problems(data, Path(tmp))
    assert not found, f"mutations {done}: {found}"


FUZZ = settings(
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,
)


@settings(FUZZ, max_examples=25)
@given(cases())
def test_mutated_builtin_scenarios_exit_0_or_2_with_clean_output(case):
    _check(case)


@pytest.mark.slow
@settings(FUZZ, max_examples=400)
@given(cases())
def test_many_mutated_builtin_scenarios_exit_0_or_2_with_clean_output(case):
    _check(case)


# -- physical dead ends: what validate must refuse exactly when explain does --------------------
def _plant(data: dict[str, Any]) -> Any:
    from counterfault.io.plantfile import load_plant

    return load_plant(str(data.get("plant", "dc_motor")))


#: a number no plant reaches: a speed [rad/s], a level [m], a current [A] (well inside the
#: scenario's own bound of 1e12, so that only physics can refuse it)
ABSURD = st.sampled_from([1e7, 1e9, 1e11, -1e9])


#: the classes of physical dead ends; a replaced mechanism compiles a kernel of its own (a
#: minute on two shared cores), so the default test draws the others and the slow test all
KINDS = ("divisor", "exp", "initial", "load", "fault_sign")
CHEAP_KINDS = ("initial", "load", "fault_sign")


@st.composite
def physical_cases(draw: Any, kinds: tuple[str, ...] = KINDS) -> tuple[dict[str, Any], list[str]]:
    """A built-in scenario with one physical dead end of the issue's classes: a replaced
    mechanism that divides by zero or overflows ``exp`` from the start, an initial state
    outside the physical range (a negative absolute temperature, an absurd value), a load
    profile of absurd magnitude, or a fault magnitude of either sign."""
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    plant = _plant(data)
    states = [s.name for s in plant.states]
    kind = draw(st.sampled_from(kinds))
    if kind in ("divisor", "exp"):
        target = draw(st.sampled_from([a.name for a in plant.algebraics]))
        x = draw(st.sampled_from(states))
        if kind == "divisor":
            expr = draw(st.sampled_from([f"1.0 / ({x} - {x})", f"{x} / (0.0 * {x})"]))
        else:
            c = draw(st.sampled_from([710.0, 1000.0, 5000.0]))
            expr = f"exp({c} + 0.0 * {x})"
        iv = {"kind": "replace_mechanism", "target": target, "expr": expr}
        data["interventions"] = [*data.get("interventions", []), iv]
        return data, [name, f"replace {target} := {expr}"]
    if kind == "initial":
        kelvin = [s.name for s in plant.states if s.unit == "K"]
        if kelvin and draw(st.booleans()):
            x, v = draw(st.sampled_from(kelvin)), -draw(st.sampled_from([1e-3, 5.0, 300.0, 1e4]))
        else:
            x, v = draw(st.sampled_from(states)), draw(ABSURD)
        data["initial"] = {**data.get("initial", {}), x: v}
        return data, [name, f"initial {x} = {v!r}"]
    if kind == "load":
        v = draw(st.sampled_from([1e3, 1e6, 1e9, -1e9]))
        data["load"] = draw(
            st.sampled_from(
                [
                    {"kind": "constant", "value": v},
                    {"kind": "step", "time": 0.01, "after": v},
                    {"kind": "sine", "amplitude": v, "frequency": 50.0},
                ]
            )
        )
        return data, [name, f"load {data['load']}"]
    faults = data.get("faults", [])
    i = draw(st.integers(0, len(faults) - 1))
    key = "magnitude" if "magnitude" in faults[i] else "relative"
    faults[i][key] = draw(st.sampled_from([-1.0, -1e-3, -0.2, 0.2, 1e-3, 0.9]))
    return data, [name, f"faults[{i}].{key} = {faults[i][key]!r}"]


def physical_problems(data: dict[str, Any], root: Path) -> list[str]:
    """validate refuses the scenario exactly when explain does (the base's 0.05 s lie within
    validate's first steps, so a run that diverges is no excuse), with exit codes 0 or 2."""
    scenario = root / "scenario.toml"
    scenario.write_text(to_toml(data))
    val = runner.invoke(app, ["validate", str(scenario)])
    ex = runner.invoke(app, ["explain", str(scenario), "--json"])
    found = []
    for cmd, r in (("validate", val), ("explain", ex)):
        if r.exit_code not in (0, 2) or (r.exception and not isinstance(r.exception, SystemExit)):
            found.append(f"{cmd}: exit {r.exit_code}, {type(r.exception).__name__}: {r.exception}")
    if ex.exit_code == 2 and val.exit_code == 0:
        found.append(f"explain refused what validate accepted: {ex.output.strip()[:300]}")
    if val.exit_code == 2 and ex.exit_code == 0:
        found.append(f"validate refused what explain ran: {val.output.strip()[:300]}")
    return found


def _check_physical(case: tuple[dict[str, Any], list[str]]) -> None:
    data, done = case
    with tempfile.TemporaryDirectory() as tmp:
        found = physical_problems(data, Path(tmp))
    assert not found, f"{done}: {found}"


@settings(FUZZ, max_examples=15)
@given(physical_cases(CHEAP_KINDS))
def test_validate_refuses_an_initial_load_or_sign_dead_end_exactly_when_explain_does(case):
    _check_physical(case)


@pytest.mark.slow
# each replaced mechanism compiles a kernel of its own (~10-30 s): 40 cases took 1250 s on the
# loaded 2-core machine, too much of CI's slow marker; 16 still draw every class several times
@settings(FUZZ, max_examples=16)
@given(physical_cases())
def test_validate_refuses_every_physical_dead_end_exactly_when_explain_does(case):
    _check_physical(case)


def survey(n: int) -> tuple[int, int, list[str]]:
    """Run ``n`` generated cases without stopping or shrinking: (cases, failing, notes)."""
    failures: list[str] = []
    count = [0]

    @settings(FUZZ, max_examples=n, phases=[Phase.generate], database=None)
    @given(cases())
    def run(case):
        count[0] += 1
        try:
            _check(case)
        except AssertionError as exc:
            failures.append(str(exc))

    run()
    return count[0], len(failures), failures


if __name__ == "__main__":  # python tests/test_fuzz.py N: the failure survey
    total, failing, notes = survey(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
    for note in notes:
        print(note[:400])
    print(f"{total} generated cases, {failing} failing")
