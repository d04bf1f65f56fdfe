"""The diagnosis benchmark's own parts (benchmarks/diagnose.py): its test-only plant variants
change the mechanism they claim to, and its metrics score hand-made answers as defined (the
harness itself runs minutes: ``python benchmarks/diagnose.py --quick``)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_diagnose", ROOT / "benchmarks/diagnose.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_out_of_model_plants_change_what_they_say(bench):
    p, extra = bench._variant_plant("brush_current")
    assert "bd_c * abs(i_a)" in p.mechanisms()["u_drop"].source and extra == {"bd_c": 0.04}
    p, extra = bench._variant_plant("third_node")
    assert p.state_names[-1] == "T_m" and "T_m" in p.mechanisms()["T_w"].source
    assert extra["C_m"] == pytest.approx(22.17616580310881 / 2)
    p, extra = bench._variant_plant("k_temp")
    assert "beta_k" in p.mechanisms()["k_m"].source and extra == {"beta_k": 0.0012}
    with pytest.raises(ValueError):
        bench._variant_plant("nope")


def test_the_reversing_profile_reverses(bench):
    sc = bench._scenarios(120.0)
    ref = sc["reversing"].case().exogenous.reference
    t = np.linspace(0.0, 60.0, 601)
    w = np.gradient(np.array([ref(x) for x in t]), t)
    assert w.max() == pytest.approx(2000 * 2 * np.pi / 60, rel=1e-3) and w.min() < -200.0
    assert sc["load_steps"].load.time == 60.0 and sc["constant"].load.kind == "constant"


def test_calibration_error_and_rates(bench):
    # perfectly calibrated in each bin: ECE 0; always 0.9 for events that never happen: 0.9
    p = np.array([0.05] * 20 + [0.95] * 20)
    y = np.array([0.0] * 19 + [1.0] + [1.0] * 19 + [0.0])
    assert bench._ece(p, y) == pytest.approx(0.0, abs=1e-12)
    assert bench._ece(np.full(10, 0.9), np.zeros(10)) == pytest.approx(0.9)
    assert bench._rate([]) is None and bench._rate([True, False]) == 0.5


def test_sizes_are_1_to_10x_the_mds_or_up_to_the_plants_range(bench):
    from types import SimpleNamespace

    from counterfault.io.scenario import load_scenario

    case = load_scenario("overheating").case()
    R0, k = case.nominal["R0"], case.nominal["k"]
    mds = {"FEF1": 0.2, "FEF4": 0.9 * k, "FMF1": 4e-6}
    iso = SimpleNamespace(mds=mds.__getitem__)
    args = SimpleNamespace(sizes="mds")
    rng = np.random.default_rng(0)
    for _ in range(50):
        sizes, ratio = bench._sizes(rng, ["FEF1", "FEF4", "FMF1"], iso, args, case, {})
        # FEF1: up to its cap, 2 R0 (2.99x the MDS here), never below the MDS
        assert 1.0 <= ratio["FEF1"] <= bench.CAPS["FEF1"] * R0 / 0.2 + 1e-12
        # FEF4: its cap (half of k) is below its MDS: the cap itself, a log below the MDS
        assert sizes["FEF4"] == pytest.approx(bench.CAPS["FEF4"] * k, rel=1e-12)
        assert ratio["FEF4"] < 1.0
        assert 1.0 <= ratio["FMF1"] <= 10.0
