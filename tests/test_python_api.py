"""The Python API in a notebook: edit, run, look, plot, hand on (issue 22).

The walk-through docs/python.md runs as a notebook would (every code block, in order, in one
namespace); the other tests reuse what it built, so the suite pays for its simulations once.
"""

import dataclasses
import inspect
import os
import pickle
import re
import subprocess
import sys
import typing
from pathlib import Path

import matplotlib
import pandas as pd
import pytest
from matplotlib.figure import Figure

import counterfault as cf
from counterfault import api
from counterfault.abduction.counterfactual import LogExplanation
from counterfault.abduction.estimate import Estimate
from counterfault.attribution.analysis import Attribution
from counterfault.io.scenario import FrozenDict, FrozenList
from counterfault.responsibility.analysis import Explanation
from counterfault.sim.result import BatchResult

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "python.md"
RESULTS = (Explanation, LogExplanation, Attribution, Estimate, BatchResult)


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.S)


@pytest.fixture(scope="module")
def walk():
    """docs/python.md run as a notebook: its namespace, and the backend before and after."""
    before = matplotlib.get_backend()
    matplotlib.use("svg")  # a backend no figure code of ours would choose
    try:
        ns: dict = {}
        for i, block in enumerate(python_blocks(DOC)):
            exec(compile(block, f"{DOC.name}[{i}]", "exec"), ns)
        after = matplotlib.get_backend()
    finally:
        matplotlib.use(before)
    return ns, after


@pytest.fixture(scope="module")
def sc():
    return cf.load_scenario("overheating")


# -- 8. the walk-through --------------------------------------------------------------------
def test_the_walk_through_runs_and_leaves_the_backend_alone(walk):
    ns, after = walk
    assert len(python_blocks(DOC)) >= 8
    assert after == "svg"
    assert {"ex", "res", "a", "est", "lex", "leaky"} <= set(ns)


def test_every_result_of_the_walk_through_shows_itself_in_under_2000_characters(walk):
    ns, _ = walk
    found = {type(v) for v in ns.values() if isinstance(v, RESULTS)}
    assert found == set(RESULTS)
    for name, v in ns.items():
        if isinstance(v, RESULTS):
            text = repr(v)
            assert len(text) < 2000, (name, len(text))
            assert type(v).__name__ in text.splitlines()[0]
            html = v._repr_html_()
            assert "<table" in html and "</table>" in html, name


def test_the_repr_shows_the_worlds_table_and_the_verdicts(walk):
    ex = walk[0]["ex"]
    text = repr(ex)
    assert "max T_w [degC]" in text and "do(FMF1=0)" in text and "29.77" in text
    assert ex.verdicts[0].text in text
    assert "do(FMF1=0)" in ex._repr_html_() and ex.verdicts[0].text[:30] in ex._repr_html_()


def test_a_long_comparison_is_cut_in_the_repr_and_says_so(sc):
    ex = cf.explain(sc, duration=0.2, removals="each_candidate", record_rate=None)
    assert len(ex.verdicts) == 8
    text = repr(ex)
    assert len(text) < 2000
    assert "more" in text  # rows or lines left out are counted
    assert all(b.name in ex._repr_html_() for b in ex.worlds)


# -- 1. edit in Python, validated -----------------------------------------------------------
def test_the_tables_and_lists_inside_a_scenario_are_read_only(sc):
    for change in (
        lambda: sc.parameters.__setitem__("R0", 0.35),
        lambda: sc.faults.append(sc.faults[0]),
        lambda: sc.analysis.removals.clear(),
        lambda: sc.sensors.sigma.update(i=0.1),
        lambda: sc.robustness.criteria.pop("FMF1"),
        lambda: sc.robustness.parameters.sort(),
    ):
        with pytest.raises(TypeError, match="read-only.*replace"):
            change()
    assert isinstance(sc.parameters, FrozenDict) and isinstance(sc.faults, FrozenList)
    dumped = sc.model_dump()
    assert type(dumped["parameters"]) is dict and type(dumped["faults"]) is list
    assert pickle.loads(pickle.dumps(sc)) == sc
    assert cf.parse_scenario(dumped) == sc


def test_replace_validates_as_a_file_does_and_lists_the_fields(sc):
    assert sc.replace(duration=30.0).duration == 30.0 and sc.duration == 1200.0
    with pytest.raises(cf.ScenarioError, match=r"duration: Input should be greater than 0"):
        sc.replace(duration=-3)
    with pytest.raises(cf.ScenarioError, match=r"unknown field\(s\) \['durration'\].*'duration'"):
        sc.replace(durration=3)
    with pytest.raises(cf.ScenarioError, match=r"faults\[0\]\.id: unknown fault 'X'"):
        sc.replace(faults=[{"id": "X", "magnitude": 1.0}])


def test_model_copy_with_an_update_is_validated_not_bypassed(sc):
    with pytest.raises(cf.ScenarioError, match="duration"):
        sc.model_copy(update={"duration": -3})
    assert sc.model_copy(update={"duration": 30.0}) == sc.replace(duration=30.0)
    an = sc.analysis.model_copy(update={"removals": [["FMF1"]]})
    assert sc.model_copy(update={"analysis": an}).analysis.removals == [["FMF1"]]
    with pytest.raises(cf.ScenarioError, match="removals"):
        sc.analysis.replace(removals=[])
    with pytest.raises(TypeError, match="update must be a mapping"):
        sc.model_copy(update=[("duration", 3.0)])


def test_with_parameters_merges_over_the_overrides(sc):
    two = sc.with_parameters(R0=0.35).with_parameters({"k": 0.031})
    assert dict(two.parameters) == {"R0": 0.35, "k": 0.031}
    with pytest.raises(cf.ScenarioError, match=r"unknown parameter\(s\) \['XX'\]; known"):
        sc.with_parameters(XX=1.0)
    with pytest.raises(TypeError, match="values must be a mapping"):
        sc.with_parameters([("R0", 0.3)])


def test_with_fault_changes_or_adds_a_fault_and_without_fault_drops_one(sc):
    worse = sc.with_fault("FMF1", relative=40.0)
    assert [(f.id, f.relative) for f in worse.faults] == [("FEF4", 0.05), ("FMF1", 40.0)]
    by_size = sc.with_fault("FMF1", magnitude=1e-3)
    assert by_size.faults[1].relative is None and by_size.faults[1].magnitude == 1e-3
    more = sc.with_fault("FEF1", relative=0.1, start=10.0)
    assert [f.id for f in more.faults] == ["FEF4", "FMF1", "FEF1"]
    with pytest.raises(cf.ScenarioError, match=r"FaultSpec.replace: unknown field\(s\) \['size'\]"):
        sc.with_fault("FMF1", size=3)
    with pytest.raises(TypeError, match="id must be a fault id"):
        sc.with_fault(3, relative=1.0)
    assert [f.id for f in sc.without_fault("FEF4").faults] == ["FMF1"]
    with pytest.raises(KeyError, match=r"its faults: \['FEF4', 'FMF1'\]"):
        sc.without_fault("FEF1")


def test_explain_takes_duration_and_removals(sc):
    case = cf.case_of(sc, duration=2.0, removals=["FMF1", ("FEF4", "FMF1")])
    assert case.options.duration == 2.0 and case.removals == (("FMF1",), ("FEF4", "FMF1"))
    again = cf.case_of(case, duration=1.0, removals="all_subsets")
    assert again.options.duration == 1.0 and len(again.removals) == 3
    with pytest.raises(cf.ScenarioError, match="duration: Input should be greater than 0"):
        cf.case_of(sc, duration=-1.0)
    with pytest.raises(cf.CaseError, match="duration"):
        cf.case_of(case, duration=0.0)
    with pytest.raises(cf.ScenarioError, match=r"removals\[0\]\[0\].*'FXX'"):
        cf.case_of(sc, removals=["FXX"])
    with pytest.raises(TypeError, match="removals must be"):
        cf.case_of(sc, removals=3)
    with pytest.raises(TypeError, match="duration must be a number"):
        cf.case_of(sc, duration="2")


def test_parameters_merge_over_the_scenarios_instead_of_replacing_the_set(sc):
    ex = cf.explain(sc, duration=0.5, parameters={"R0": 0.35}, record_rate=None)
    p = ex.result.worlds[0].parameters
    assert p["R0"] == 0.35 and p["k"] == sc.build_plant().defaults()["k"]
    assert all(w.parameters["R0"] == 0.35 for w in ex.result.worlds)
    with pytest.raises(ValueError, match=r"parameters: unknown parameter\(s\) \['XX'\]"):
        cf.explain(sc, duration=0.5, parameters={"XX": 1.0})
    with pytest.raises(TypeError, match="parameters must be a mapping"):
        cf.explain(sc, duration=0.5, parameters=[0.35])


# -- 5. one calling convention --------------------------------------------------------------
def test_every_entry_point_refuses_a_wrong_type_naming_the_argument():
    for call in (
        lambda: cf.explain(3),
        lambda: cf.simulate(3.0),
        lambda: cf.attribute(None),
        lambda: cf.abduce(["overheating"], "log.csv"),
    ):
        with pytest.raises(TypeError, match="scenario must be a Case, a Scenario, a scenario"):
            call()
    from counterfault.attribution import attribute as attribute_setup

    with pytest.raises(TypeError, match="setup must be an AttributionSetup.*counterfault.attr"):
        attribute_setup(cf.load_scenario("overheating"))
    with pytest.raises(TypeError, match="log must be a Log, a pandas DataFrame or a CSV"):
        cf.explain("overheating", log=3)
    with pytest.raises(TypeError, match="samples must be an int"):
        cf.explain("overheating", log="x.csv", samples="4")
    with pytest.raises(TypeError, match="worlds must be None, 'factual' or 'comparison'"):
        cf.simulate("overheating", "everything")


def test_simulate_attribute_and_abduce_take_every_form(walk, sc, tmp_path):
    ns, _ = walk
    assert ns["res"].names == ("factual",)
    case = cf.case_of(sc, duration=0.3)
    path = tmp_path / "s.toml"
    path.write_text(
        (ROOT / "src/counterfault/scenarios/overheating.toml")
        .read_text()
        .replace("duration = 1200.0", "duration = 0.3")
    )
    a = cf.simulate(case, record_rate=None)
    b = cf.simulate(str(path), record_rate=None)
    c = cf.simulate(sc.replace(duration=0.3), record_rate=None)
    assert a.final() == b.final() == c.final()
    both = cf.simulate(case, "comparison", record_rate=None)
    assert both.names[0] == "factual" and len(both.names) == 1 + len(case.removals)
    assert ns["a"].faults == ("FEF4", "FMF1")
    assert isinstance(ns["est"], Estimate) and ns["est"].adequate
    assert isinstance(ns["lex"], LogExplanation)


def test_a_dataframe_log_is_checked_as_a_file_is(walk):
    ns, _ = walk
    bad = ns["log"].drop(columns=["i_meas"])
    with pytest.raises(ValueError, match=r"log \(DataFrame\)"):
        cf.abduce(ns["lab"], bad)


def test_a_world_is_found_by_name_fault_or_set_and_a_miss_lists_the_worlds(walk):
    ex = walk[0]["ex"]
    assert ex.world("FMF1") is ex.world("do(FMF1=0)") is ex.world(removed="FMF1")
    assert ex.world(("FMF1", "FEF4")).name == "do(FEF4=0, FMF1=0)"
    assert ex.world(removed=()) is ex.factual is ex.world("factual")
    assert ex.worlds is ex.branches and ex.branch("do(FMF1=0)") is ex.world("FMF1")
    with pytest.raises(KeyError, match=r"worlds: \['factual', 'do\(FMF1=0\)'"):
        ex.world("FEF4")
    with pytest.raises(TypeError, match="a world name or fault id"):
        ex.world(3)
    lex = walk[0]["lex"]
    assert lex.world("FMF1").removed == ("FMF1",)


# -- 3. plots return figures ---------------------------------------------------------------
def test_every_plot_returns_a_figure_draws_into_given_axes_and_saves(walk, tmp_path):
    ns, _ = walk
    for obj in (ns["ex"], ns["res"], ns["a"], ns["est"]):
        fig = obj.plot()
        assert isinstance(fig, Figure) and fig.axes
    fig = Figure()
    axes = fig.subplots(2, 1)
    assert ns["ex"].plot(ax=axes) is fig and len(axes[0].lines) >= 3
    with pytest.raises(ValueError, match=r"2 panel\(s\); give 2 Axes \(got 1\)"):
        ns["ex"].plot(ax=axes[0])
    with pytest.raises(TypeError, match="ax must be a matplotlib Axes"):
        ns["ex"].plot(ax=["not an axes", 1])
    out = tmp_path / "deep" / "fig.png"
    ns["res"].plot(path=out)
    assert out.stat().st_size > 10_000
    with pytest.raises(ValueError, match="windows=True"):
        ns["a"].plot("time")


def test_plotting_never_imports_pyplot_nor_changes_the_backend():
    code = (
        "import sys, matplotlib\n"
        "matplotlib.use('svg')\n"
        "import counterfault as cf\n"
        "ex = cf.explain('overheating', duration=0.2, removals=['FMF1'])\n"
        "ex.plot(); ex.result.plot(); repr(ex); ex._repr_html_()\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr


# -- 4. frames ---------------------------------------------------------------------------
def test_frames_say_their_units_and_one_temperature_convention(walk):
    ns, _ = walk
    ex, res, a = ns["ex"], ns["res"], ns["a"]
    wf = ex.to_frame()
    assert wf.index.name == "world" and list(wf.index) == [w.name for w in ex.worlds]
    assert wf.attrs["units"]["max_Tw_C"] == "degC"
    df = res.to_pandas()
    assert df.index.names == ["world", "t"] and df.attrs["units"]["T_w"] == "K"
    assert df.attrs["units"]["omega_meas"] == "rad/s" and df.attrs["units"]["t"] == "s"
    assert df.loc["factual"]["T_w"].max() - 273.15 == pytest.approx(
        ex.factual.scores["max_Tw_C"], abs=0.05
    )
    assert wf.attrs["temperatures"].startswith("a column whose name ends in _C")
    vf = ex.verdicts_frame()
    assert list(vf["removed"]) == ["FMF1", "FEF4+FMF1"] and vf["necessary"].dtype == bool
    assert list(ns["lex"].verdicts_frame()["probability"]) == [
        v.probability for v in ns["lex"].verdicts
    ]
    for kind in ("shapley", "banzhaf", "values", "interactions", "causes", "causation"):
        f = a.to_frame(kind)
        assert isinstance(f, pd.DataFrame) and f.attrs["units"]["max_Tw_C"] == "degC"
    sh = a.to_frame("shapley")
    assert sh.loc["FMF1", "max_Tw_C"] == a.shapley["max_Tw_C"]["FMF1"]
    assert sh["max_Tw_C"].sum() == pytest.approx(
        a.table[a.faults].scores["max_Tw_C"] - a.table[()].scores["max_Tw_C"]
    )  # efficiency: the values add up to v(all) - v(none)
    with pytest.raises(ValueError, match="kinds: shapley, banzhaf"):
        a.to_frame("owen")


def test_to_xarray_is_a_dataset_over_world_and_time(walk):
    pytest.importorskip("xarray")
    res = walk[0]["res"]
    ds = res.to_xarray()
    assert ds["T_w"].dims == ("world", "t") and ds["T_w"].attrs["units"] == "K"
    assert ds["ref"].dims == ("t",)
    assert (ds["T_w"].sel(world="factual").values == res.channel("T_w")).all()


# -- 6. plants in Python ------------------------------------------------------------------
def test_a_plant_from_a_dict_drives_a_scenario_and_keeps_through_replace(walk):
    ns, _ = walk
    tank, leaky = ns["tank"], ns["leaky"]
    assert leaky.build_plant() is tank and leaky.plant == "one_tank"
    assert leaky.replace(duration=100.0).plant_object is tank
    with pytest.raises(cf.PlantFileError, match=r"<plant>: invalid plant file\nstates"):
        cf.plant_from_data({"name": "x", "parameters": {}, "inputs": {}, "states": {}})


def test_a_case_built_in_python_takes_the_plants_default_settings(sc):
    plain = sc.replace(analysis={"removals": "each_active"})
    case = plain.case()
    assert dataclasses.replace(case, settings=None).settings == case.settings


# -- 7. discoverable and typed ------------------------------------------------------------
def test_dir_lists_the_lazy_api_and_every_name_resolves():
    names = dir(cf)
    for n in ("explain", "simulate", "attribute", "abduce", "plant_from_data", "Scenario"):
        assert n in names
    for n in cf.__all__:
        assert getattr(cf, n) is not None
    assert (Path(cf.__file__).parent / "py.typed").is_file()


def test_explain_with_a_log_is_typed_as_a_log_explanation():
    if not hasattr(typing, "get_overloads"):  # Python 3.10
        pytest.skip("typing.get_overloads needs Python 3.11")
    ov = typing.get_overloads(api.explain)
    assert [inspect.signature(f).return_annotation for f in ov] == [
        "Explanation",
        "LogExplanation",
    ]


def test_a_type_checker_sees_the_return_types_through_the_lazy_package(tmp_path):
    """What an editor shows: ``cf.explain(...)`` is an Explanation, with ``log=`` a
    LogExplanation (the overloads), ``cf.simulate`` a BatchResult, ``cf.attribute`` an
    Attribution, ``cf.abduce`` an Estimate (through the package's lazy exports)."""
    mypy = pytest.importorskip("mypy.api")
    src = tmp_path / "uses.py"
    src.write_text(
        "import counterfault as cf\n"
        "reveal_type(cf.explain('overheating'))\n"
        "reveal_type(cf.explain('overheating', log='log.csv'))\n"
        "reveal_type(cf.simulate('overheating'))\n"
        "reveal_type(cf.attribute('overheating'))\n"
        "reveal_type(cf.abduce('overheating', 'log.csv'))\n"
        "cf.explain('overheating', log='log.csv', dt=1e-4)\n"
    )
    out, err, _ = mypy.run(
        [str(src), "--follow-imports=silent", "--ignore-missing-imports", "--no-incremental"]
    )
    revealed = re.findall(r'Revealed type is "([\w.]+)"', out)
    assert [r.rsplit(".", 1)[-1] for r in revealed] == [
        "Explanation",
        "LogExplanation",
        "BatchResult",
        "Attribution",
        "Estimate",
    ], out + err
    assert re.search(r"uses.py:7: error: No overload variant", out), out  # dt with a log


PUBLIC_FUNCTIONS = [
    cf.explain,
    cf.simulate,
    cf.attribute,
    cf.abduce,
    cf.case_of,
    cf.load_scenario,
    cf.parse_scenario,
    cf.plant_from_data,
    cf.load_plant,
]
RESULT_METHODS = [
    (cls, name)
    for cls in RESULTS
    for name, fn in vars(cls).items()
    if not name.startswith("_") and inspect.isfunction(fn)
] + [(cf.Scenario, n) for n in ("replace", "with_parameters", "with_fault", "without_fault")]


@pytest.mark.parametrize(
    "fn",
    PUBLIC_FUNCTIONS + [getattr(c, n) for c, n in RESULT_METHODS],
    ids=lambda f: f.__qualname__,
)
def test_public_functions_and_result_methods_have_numpydoc_sections(fn):
    doc = inspect.getdoc(fn) or ""
    takes = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
    want = ["Returns", "Examples"] + (["Parameters"] if takes else [])
    missing = [s for s in want if not re.search(rf"^{s}\n-+$", doc, re.M)]
    assert not missing, f"{fn.__qualname__}: no {missing} section"


DOCTESTED = [
    "counterfault.api",
    "counterfault.sim.result",
    "counterfault.responsibility.analysis",
    "counterfault.attribution.analysis",
    "counterfault.io.scenario",
    "counterfault.io.plantfile",
    "counterfault.abduction.estimate",
    "counterfault.abduction.counterfactual",
]


@pytest.mark.parametrize("module", DOCTESTED)
def test_the_examples_in_the_docstrings_give_what_they_show(module):
    import doctest
    import importlib

    result = doctest.testmod(
        importlib.import_module(module), optionflags=doctest.ELLIPSIS, verbose=False
    )
    assert result.failed == 0
