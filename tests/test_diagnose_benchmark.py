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
