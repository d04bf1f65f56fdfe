"""Structural isolability: the classes of shared/guide/DIAGNOSIS.md's table, and agreement with
Fault Diagnosis Toolbox (a test-only dependency) on the same structure and on its own example."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from counterfault.diagnosis.isolability import structural
from counterfault.diagnosis.structure import (
    Equation,
    StructuralModel,
    StructureError,
    derivative_name,
)
from counterfault.io.plantfile import load_plant
from counterfault.plants import dc_motor

MOTOR = dc_motor()
TANK = load_plant("three_tank")
EF = ("FEF1", "FEF2", "FEF3")
MF = ("FMF2", "FMF3", "FMF4")

# DIAGNOSIS.md, "Structural classes of our plants": (sensors, unknown inputs, classes,
# undetectable), every row
MOTOR_ROWS = [
    (["i", "theta"], [], [EF, ("FEF4",), ("FMF1",), MF], []),
    (["i", "theta", "omega"], [], [EF, ("FEF4",), ("FMF1",), MF], []),
    (["i", "theta", "T_h"], [], [("FEF1",), ("FEF2", "FEF3"), ("FEF4",), ("FMF1",), MF], []),
    (["i", "theta"], ["M_L"], [("FEF1", "FEF2", "FEF3", "FEF4", "FMF1")], list(MF)),
    (["theta"], [], [tuple(MOTOR.fault_ids)], []),
]
ALL_FOUR = [("F_L3",), ("F_C13",), ("F_P1",), ("F_S1",)]
TANK_ROWS = [(None, ALL_FOUR), (["h1", "h2"], ALL_FOUR), (["h1", "h3"], ALL_FOUR)]


def _canon(classes):
    return sorted(tuple(sorted(c)) for c in classes)


@pytest.mark.parametrize(("sensors", "unknown", "classes", "undetectable"), MOTOR_ROWS)
def test_given_motor_sensors_when_analysed_then_classes_are_diagnosis_md_rows(
    sensors, unknown, classes, undetectable
):
    res = structural(MOTOR, sensors, unknown)
    assert _canon(res.classes) == _canon(classes)
    assert sorted(res.undetectable) == sorted(undetectable)
    # the matrix agrees with the classes: inside a class nobody isolable from anybody
    for c in res.classes:
        for a in c:
            for b in c:
                assert not res.isolable(a, b)


@pytest.mark.parametrize(("sensors", "classes"), TANK_ROWS)
def test_given_three_tank_sensors_when_analysed_then_all_four_faults_isolable(sensors, classes):
    res = structural(TANK, sensors)
    assert _canon(res.classes) == _canon(classes)
    assert res.undetectable == ()


def test_a_derivative_is_its_own_unknown_tied_by_a_differential_constraint():
    m = StructuralModel.from_plant(MOTOR, ["i", "theta"])
    d = next(e for e in m.equations if e.name == "D_omega")
    assert d.kind == "differential"
    assert d.unknowns == (derivative_name("omega"), "omega")
    state = next(e for e in m.equations if e.name == "e_theta")
    assert state.unknowns == (derivative_name("theta"), "omega")
    # u is the actuator command: known; the u sensor measures it and is left out
    m_all = StructuralModel.from_plant(MOTOR)
    assert "u_el" in m_all.knowns and not any(e.name == "y_u" for e in m_all.equations)
    assert any("measure a known input" in n for n in m_all.notes)


def test_given_a_fault_in_two_equations_then_the_model_is_refused():
    eqs = (
        Equation("e1", "algebraic", ("x",), ("z",), ("f",)),
        Equation("e2", "algebraic", ("x",), ("z",), ("f",)),
    )
    with pytest.raises(StructureError, match="exactly one equation"):
        StructuralModel("m", eqs, ("x",), ("z",), ("f",))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sensors": ["i", "nope"]}, r"\['nope'\] are not sensors of dc_motor"),
        ({"unknown_inputs": ["u_el"]}, "actuator commands, always known"),
        ({"unknown_inputs": ["X"]}, r"\['X'\] are not exogenous inputs"),
        ({"sensors": []}, "none given"),
    ],
)
def test_given_bad_names_then_a_clear_error(kw, match):
    with pytest.raises(StructureError, match=match):
        StructuralModel.from_plant(MOTOR, **kw)


def test_one_added_sensor_on_T_h_splits_FEF1_from_the_brush_faults():
    res = structural(MOTOR, ["i", "theta"])
    by_var = {s.variable: s for s in res.sensor_suggestions}
    assert by_var["T_h"].plant_sensor == "T_h"
    assert by_var["T_h"].splits == {"FEF1+FEF2+FEF3": (("FEF1",), ("FEF2", "FEF3"))}
    # and nothing splits FEF2 from FEF3: they share one equation
    assert all(
        ("FEF2",) not in parts for s in res.sensor_suggestions for parts in s.splits.values()
    )


def test_dm_parts_of_an_underdetermined_model():
    # e1: x1 + x2 = z (under-determined), e2: x3 = z, e3: x3 = z2 (over-determined)
    eqs = (
        Equation("e1", "algebraic", ("x1", "x2"), ("z",)),
        Equation("e2", "algebraic", ("x3",), ("z",), ("f1",)),
        Equation("e3", "sensor", ("x3",), ("z2",), ("f2",)),
        Equation("e4", "algebraic", ("x4",), ("z",)),
    )
    m = StructuralModel("m", eqs, ("x1", "x2", "x3", "x4"), ("z", "z2"), ("f1", "f2"))
    dm = m.dm()
    assert dm.minus == {0} and dm.x_minus == {"x1", "x2"}
    assert dm.plus == {1, 2} and dm.x_plus == {"x3"}
    assert dm.zero_blocks == ((frozenset({3}), frozenset({"x4"})),)
    assert m.redundancy() == 1
    assert m.isolability().tolist() == [[False, False], [False, False]]


# -- Fault Diagnosis Toolbox as the oracle ---------------------------------------------------

fdt = pytest.importorskip("faultdiagnosistoolbox", reason="Fault Diagnosis Toolbox not installed")


def _fdt_model(m: StructuralModel):
    X, F, Z = m.incidence()
    return fdt.DiagnosisModel(
        {
            "type": "MatrixStruc",
            "X": X,
            "F": F,
            "Z": Z,
            "x": list(m.unknowns),
            "f": list(m.faults),
            "z": list(m.knowns),
        },
        name=m.name,
    )


CASES = [(MOTOR, s, u) for s, u, _, _ in MOTOR_ROWS] + [(MOTOR, None, [])]
CASES += [(TANK, s, []) for s, _ in TANK_ROWS]


@pytest.mark.parametrize(("plant", "sensors", "unknown"), CASES)
def test_fdt_agrees_on_the_same_structure(plant, sensors, unknown):
    m = StructuralModel.from_plant(plant, sensors, unknown)
    fm = _fdt_model(m)
    im = fm.IsolabilityAnalysis(causality="mixed")  # im[i, j] = 1: i NOT isolable from j
    assert np.array_equal(m.isolability(), im == 0)
    df, _ = fm.DetectabilityAnalysis(causality="mixed")
    assert sorted(df) == sorted(m.detectable())
    assert fm.Redundancy() == m.redundancy()
    assert {frozenset(int(e) for e in s) for s in fm.MSO()} == set(m.mso_sets())
    # classes from the toolbox's matrix, read the code's way
    det = [m.faults.index(f) for f in df]
    ours = {frozenset(c) for c in m.classes()}
    theirs = {
        frozenset(m.faults[j] for j in det if im[i, j] and im[j, i]) for i in det
    }  # mutual non-isolability is an equivalence here (checked by ours == theirs)
    assert ours == theirs


def _fdt_three_tank_example():
    """The model of Fault Diagnosis Toolbox's docs/examples/three_tank.ipynb, symbolic."""
    import sympy as sym

    d = {
        "type": "Symbolic",
        "x": ["p1", "p2", "p3", "q0", "q1", "q2", "q3", "dp1", "dp2", "dp3"],
        "f": ["fV1", "fV2", "fV3", "fT1", "fT2", "fT3"],
        "z": ["y1", "y2", "y3"],
        "parameters": ["Rv1", "Rv2", "Rv3", "CT1", "CT2", "CT3"],
    }
    p1, p2, p3, q0, q1, q2, q3, dp1, dp2, dp3 = sym.symbols(d["x"])
    fV1, fV2, fV3, fT1, fT2, fT3 = sym.symbols(d["f"])
    y1, y2, y3 = sym.symbols(d["z"])
    Rv1, Rv2, Rv3, CT1, CT2, CT3 = sym.symbols(d["parameters"])
    d["rels"] = [
        -q1 + 1 / Rv1 * (p1 - p2) + fV1,
        -q2 + 1 / Rv2 * (p2 - p3) + fV2,
        -q3 + 1 / Rv3 * p3 + fV3,
        -dp1 + 1 / CT1 * (q0 - q1) + fT1,
        -dp2 + 1 / CT2 * (q1 - q2) + fT2,
        -dp3 + 1 / CT3 * (q2 - q3) + fT3,
        -y1 + p1,
        -y2 + q2,
        -y3 + q0,
        fdt.DiffConstraint("dp1", "p1"),
        fdt.DiffConstraint("dp2", "p2"),
        fdt.DiffConstraint("dp3", "p3"),
    ]
    return fdt.DiagnosisModel(d, name="Three Tank System")


def _our_three_tank_example() -> StructuralModel:
    """The same example written as our equations, by hand from the notebook."""
    A = "algebraic"
    eqs = (
        Equation("e1", A, ("q1", "p1", "p2"), (), ("fV1",)),
        Equation("e2", A, ("q2", "p2", "p3"), (), ("fV2",)),
        Equation("e3", A, ("q3", "p3"), (), ("fV3",)),
        Equation("e4", "state", ("dp1", "q0", "q1"), (), ("fT1",)),
        Equation("e5", "state", ("dp2", "q1", "q2"), (), ("fT2",)),
        Equation("e6", "state", ("dp3", "q2", "q3"), (), ("fT3",)),
        Equation("e7", "sensor", ("p1",), ("y1",)),
        Equation("e8", "sensor", ("q2",), ("y2",)),
        Equation("e9", "sensor", ("q0",), ("y3",)),
        Equation("e10", "differential", ("dp1", "p1")),
        Equation("e11", "differential", ("dp2", "p2")),
        Equation("e12", "differential", ("dp3", "p3")),
    )
    xs = ("p1", "p2", "p3", "q0", "q1", "q2", "q3", "dp1", "dp2", "dp3")
    return StructuralModel(
        "three tank (FDT)", eqs, xs, ("y1", "y2", "y3"), ("fV1", "fV2", "fV3", "fT1", "fT2", "fT3")
    )


def test_fdt_three_tank_example_published_figures_reproduced():
    ours = _our_three_tank_example()
    # the notebook's Lint(): 10 unknowns, 3 knowns, 6 faults, 12 equations (3 differential
    # constraints), degree of redundancy 2; MSO(): 6 sets
    assert (len(ours.unknowns), len(ours.knowns), len(ours.faults)) == (10, 3, 6)
    assert len(ours.equations) == 12
    assert sum(e.kind == "differential" for e in ours.equations) == 3
    assert ours.redundancy() == 2
    assert len(ours.mso_sets()) == 6
    # the toolbox itself, on its own symbolic model, gives the same
    theirs = _fdt_three_tank_example()
    X, F, _ = ours.incidence()
    assert np.array_equal(theirs.X, X) and np.array_equal(theirs.F, F)
    assert theirs.Redundancy() == 2 and len(theirs.MSO()) == 6
    assert {frozenset(int(e) for e in s) for s in theirs.MSO()} == set(ours.mso_sets())
    assert np.array_equal(ours.isolability(), theirs.IsolabilityAnalysis() == 0)
    assert _canon(ours.classes()) == _canon([("fV1",), ("fV2", "fV3", "fT3"), ("fT1",), ("fT2",)])


# -- CLI -------------------------------------------------------------------------------------


def test_cli_json_of_a_plant_has_the_documented_keys(tmp_path):
    from counterfault.cli import app

    r = CliRunner().invoke(
        app, ["isolability", "dc_motor", "--sensors", "i,theta", "--json", "--out", str(tmp_path)]
    )
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "isolability.json").read_text())
    for key in (
        "classes",
        "matrix",
        "convention",
        "notes",
        "detectable",
        "undetectable",
        "redundancy",
        "sensor_suggestions",
        "quantitative",
    ):
        assert key in d
    assert d["quantitative"] is None
    assert d["matrix"]["FEF4"]["FMF1"] is True and d["matrix"]["FEF1"]["FEF2"] is False
    assert "NOT isolable" in d["convention"]
    assert (tmp_path / "isolability.md").read_text().startswith("- plant dc_motor")


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["dc_motor", "--sensors", "i,bogus"], "bogus"),
        (["dc_motor", "--unknown-inputs", "M_X"], "M_X"),
        (["dc_motor", "--sensors", "i,,theta"], "empty name"),
        (["no_such_thing"], "neither a built-in plant"),
    ],
)
def test_cli_bad_input_exits_2_with_a_message(args, match, tmp_path):
    from counterfault.cli import app

    r = CliRunner().invoke(app, ["isolability", *args, "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert match in r.output
    assert not (tmp_path / "o").exists()


def test_fault_sets_isolability_extends_the_single_fault_matrix():
    res = structural(MOTOR, ["i", "theta"])
    for i, a in enumerate(res.faults):
        for j, b in enumerate(res.faults):
            if i != j:
                assert res.hypotheses_isolable([a], [b]) == res.matrix[i][j]
    assert res.hypotheses_isolable(["FEF4", "FMF1"], ["FEF4"])  # FMF1's residual fires
    assert not res.hypotheses_isolable(["FEF4"], ["FEF4", "FMF1"])  # never from a superset
    assert not res.hypotheses_isolable(["FEF1"], ["FEF2", "FEF3"])  # one class
    with pytest.raises(KeyError, match="FX"):
        res.hypotheses_isolable(["FX"], ["FEF1"])
