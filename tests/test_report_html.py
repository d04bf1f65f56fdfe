"""The HTML report without a browser: the pyramid format, self-containment, escaping, the CLI.

The browser checks (figures drawn, zoom, no request leaving the page) are in
``test_report_browser.py``; these hold where no chromium is installed.  Scenarios are the
built-in overheating file shortened to a few seconds (the report's structure does not depend
on the duration); the long pyramid is a synthetic 1200 s trace at 1 kHz.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from markupsafe import escape
from report_pages import EVIL, decode, embedded, short_toml
from typer.testing import CliRunner

from counterfault.cli import app
from counterfault.report import series
from counterfault.report.html import CSP, SIZE_BUDGET, write_report

# ------------------------------------------------------------------------------ the pyramid


def _long_trace():
    """1200 s at 1 kHz: a slow rise, noise, a 3 ms spike at 700 s, 10 missing samples."""
    rng = np.random.default_rng(7)
    t = np.arange(1_200_000) * 1e-3
    y = 40 + 60 * (1 - np.exp(-t / 400)) + rng.normal(0, 0.05, t.size)
    y[700_000:700_003] += 25.0
    y[900_000:900_010] = np.nan
    return t, y


def test_a_long_trace_decodes_to_its_min_max_pyramid_and_full_rate_windows():
    t, y = _long_trace()
    enc = series.encode(y, 0.0, 1e-3, marks=[300.0, 700.001])
    segs = decode(enc)
    tol = enc["scale"] * 0.51  # half a quantisation step, and a rounding margin
    levels = [s for s in segs if s["kind"] == "level"]
    assert [s["bin"] for s in levels] == [64 * 4**k for k in range(len(levels))]
    assert levels[-1]["n"] <= series.POINT_BUDGET < levels[-2]["n"]
    for s in levels:
        b = s["bin"]
        nb = -(-y.size // b)
        pad = np.concatenate([y, np.full(nb * b - y.size, np.nan)]).reshape(nb, b)
        with np.errstate(invalid="ignore"):
            lo = np.where(np.isnan(pad), np.inf, pad).min(axis=1)
            hi = np.where(np.isnan(pad), -np.inf, pad).max(axis=1)
        pairs = s["y"].reshape(nb, 2)
        np.testing.assert_allclose(np.min(pairs, axis=1), lo, atol=tol)
        np.testing.assert_allclose(np.max(pairs, axis=1), hi, atol=tol)
        # points evenly spaced at a quarter and three quarters of each bin
        np.testing.assert_allclose(s["x"][:2], [b * 1e-3 / 4, 3 * b * 1e-3 / 4])
    # the spike survives to the coarsest level (min/max keeps every peak)
    assert np.nanmax(levels[-1]["y"]) == pytest.approx(np.nanmax(y), abs=tol)
    wins = [s for s in segs if s["kind"] == "window"]
    assert len(wins) == 2 and all(w["n"] == 10_000 for w in wins)
    for w in wins:
        j = int(round(w["x0"] / 1e-3))
        np.testing.assert_allclose(w["y"], y[j : j + w["n"]], atol=tol)
    # the whole trace ships in a fraction of its float32 size (4.8 MB)
    assert len(enc["data"]) < 600_000


def test_missing_samples_come_back_missing():
    y = np.array([1.0, np.nan, 3.0, 2.0])
    (seg,) = decode(series.encode(y, 5.0, 0.5))
    assert np.isnan(seg["y"][1]) and seg["x"].tolist() == [5.0, 5.5, 6.0, 6.5]
    np.testing.assert_allclose(seg["y"][[0, 2, 3]], [1.0, 3.0, 2.0], atol=1e-4)


def test_a_short_trace_ships_its_samples_only():
    enc = series.encode(np.linspace(0, 1, 100), 0.0, 0.1)
    assert [(s["kind"], s["bin"], s["n"]) for s in enc["segments"]] == [("level", 1, 100)]


@pytest.mark.parametrize(
    ("y", "dt", "what"),
    [(np.zeros((2, 2)), 0.1, "1-D"), (np.zeros(0), 0.1, "non-empty"), (np.ones(3), 0.0, "dt")],
)
def test_a_trace_that_cannot_be_encoded_is_refused_with_the_reason(y, dt, what):
    with pytest.raises(ValueError, match=what):
        series.encode(y, 0.0, dt)


# ------------------------------------------------------------------------------ the page


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    d = tmp_path_factory.mktemp("scen")
    p = d / "short.toml"
    p.write_text(short_toml(4.0, EVIL))
    return p


@pytest.fixture(scope="module")
def short_explanation(short_scenario):
    from counterfault.io.scenario import load_scenario
    from counterfault.responsibility.analysis import explain

    sc = load_scenario(str(short_scenario))
    return sc, explain(sc)


def test_a_report_is_one_file_that_loads_nothing(short_explanation, tmp_path):
    sc, ex = short_explanation
    p = write_report(ex, tmp_path / "r.html", case=sc.case(), description=sc.description)
    html = p.read_text()
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
    assert not re.search(r"<link\b", html, re.I)
    assert not re.search(r"<iframe|<img[^>]*src=\"http", html, re.I)
    assert f'<meta http-equiv="Content-Security-Policy" content="{escape(CSP)}">' in html
    assert p.stat().st_size < SIZE_BUDGET
    data = embedded(p)
    assert data["result"]["scenario"] == "overheating"
    assert [f["id"] for f in data["figures"]] == ["fig-trajectories"]


def test_the_page_inlines_the_vendored_plotly_js_its_record_names(short_explanation, tmp_path):
    """The vendored bundle is the one its record names (version, sha256), its licence is
    beside it, and the page inlines exactly it, once (tools/vendor_plotly.py refreshes)."""
    import hashlib

    from counterfault.report.html import COMPILE_HINT, PLOTLY_JS, plotly_js_bundle

    rec = json.loads((PLOTLY_JS.parent / "plotly-js.json").read_text())
    raw = PLOTLY_JS.read_bytes()
    assert hashlib.sha256(raw).hexdigest() == rec["sha256"] and len(raw) == rec["bytes"]
    assert f"plotly.js (basic - minified) v{rec['version']}" in raw[:400].decode()
    assert rec["license"] == "MIT"
    assert "MIT License" in (PLOTLY_JS.parent / "LICENSE.plotly.js").read_text()
    sc, ex = short_explanation
    html = write_report(ex, tmp_path / "r.html", case=sc.case()).read_text()
    assert html.count(plotly_js_bundle()) == 1
    # V8's compile hint opens the script: every function compiled as it loads (docs/report.md)
    assert f"<script>{COMPILE_HINT}{plotly_js_bundle()[:40]}" in html


def test_the_worlds_table_holds_the_cells_of_table_md(short_explanation, tmp_path):
    from counterfault.report.tables import markdown, worlds_table

    sc, ex = short_explanation
    data = embedded(write_report(ex, tmp_path / "r.html", case=sc.case()))
    head, rows = worlds_table(ex)
    assert data["tables"]["worlds-table"]["rows"] == rows
    md = markdown(ex).splitlines()
    assert md[0] == "| " + " | ".join(head) + " |"
    assert md[2 : 2 + len(rows)] == ["| " + " | ".join(r) + " |" for r in rows]


def test_text_from_the_scenario_is_shown_never_run(short_explanation, tmp_path):
    sc, ex = short_explanation
    html = write_report(ex, tmp_path / "r.html", description=sc.description).read_text()
    assert "&lt;script&gt;window.pwned = 1&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in html
    assert "<script>window.pwned" not in html and "<b>bold</b>" not in html


def test_a_result_without_a_report_is_refused_with_what_is_taken(tmp_path):
    with pytest.raises(TypeError, match="Explanation"):
        write_report({"not": "a result"}, tmp_path / "r.html")


# ------------------------------------------------------------------------------ the CLI


def test_explain_writes_report_html_and_no_html_turns_it_off(short_scenario, tmp_path):
    r = CliRunner().invoke(app, ["explain", str(short_scenario), "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    page = tmp_path / "a" / "overheating" / "report.html"
    assert page.exists() and f"wrote {page}" in r.output.replace("\n", "")
    args = ["explain", str(short_scenario), "--out", str(tmp_path / "b"), "--no-html"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "b" / "overheating" / "table.md").exists()
    assert not (tmp_path / "b" / "overheating" / "report.html").exists()


def test_a_report_that_cannot_be_written_is_an_error_after_the_other_outputs(
    short_scenario, tmp_path
):
    blocked = tmp_path / "o" / "overheating" / "report.html"
    blocked.mkdir(parents=True)  # a folder where the file should go (root ignores chmod)
    r = CliRunner().invoke(app, ["explain", str(short_scenario), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert f"error: {blocked}: Is a directory" in " ".join(r.output.split())
    assert "Traceback" not in r.output
    assert (blocked.parent / "table.md").exists() and (blocked.parent / "figure.png").exists()
    # with --json the whole JSON object comes first, then the error
    r = CliRunner().invoke(
        app, ["explain", str(short_scenario), "--json", "--out", str(tmp_path / "o")]
    )
    assert r.exit_code == 2 and json.loads(r.stdout)["scenario"] == "overheating"
    assert f"error: {blocked}: Is a directory" in " ".join(r.stderr.split())


def test_robustness_writes_the_study_report(tmp_path):
    scen = tmp_path / "short.toml"
    scen.write_text(short_toml(2.0))
    out = tmp_path / "s"
    r = CliRunner().invoke(app, ["robustness", str(scen), "--runs", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = embedded(out / "report.html")
    assert data["kind"] == "study" and data["result"]["runs"] == 2
    assert len(data["tables"]["study-runs"]["rows"]) == 2
    assert [f["id"] for f in data["figures"]] == ["fig-study"]
    html = (out / "report.html").read_text()
    assert "95 % Wilson interval" in html


def test_an_abduction_study_report_has_its_calibration_table_and_figure(tmp_path):
    """A hand-made abduction-mode table (the columns the study writes), so that the
    calibration figure's bins can be checked by hand: probabilities 0.05 (truth no, twice),
    0.55 (one yes, one no) and 0.97 (yes, four times)."""
    import pandas as pd

    from counterfault.experiments.robustness.results import StudyResult
    from counterfault.responsibility.criteria import Criterion

    c = Criterion(("FMF1",), "winding_overheat", "winding overheating")
    p = [0.05, 0.05, 0.55, 0.55, 0.97, 0.97, 0.97, 0.97]
    truth = [False, False, True, False, True, True, True, True]
    ok = [True, True, True, False, True, True, True, True]
    n = len(p)
    table = pd.DataFrame(
        {
            "run": range(n),
            "seed": range(100, 100 + n),
            "status": ["ok"] * n,
            "success": ok,
            f"success[{c.key}]": ok,
            "reason": ["" if k else "disagrees" for k in ok],
            f"probability[{c.key}]": p,
            f"robust[{c.key}]": [x <= 0.05 or x >= 0.95 for x in p],
            f"truth[{c.key}]": truth,
            "Tw_rms_err_C": np.linspace(0.1, 0.8, n),
        }
    )
    res = StudyResult("overheating", "abduction", 0.25, 2, ("k", "R0"), (c,), n, table)
    data = embedded(write_report(res, tmp_path / "r.html"))
    assert [f["id"] for f in data["figures"]] == ["fig-calibration"]  # no case: no histograms
    (diag, curve) = data["figures"][0]["data"]
    assert diag["name"] == "calibrated" and curve["name"] == c.key
    assert curve["x"] == pytest.approx([0.05, 0.55, 0.97])
    assert curve["y"] == pytest.approx([0.0, 0.5, 1.0])
    cal = dict(data["tables"]["study-calibration"]["rows"])
    assert cal["verdicts"] == "8" and cal["misses"] == "1"
    assert len(data["tables"]["study-runs"]["rows"]) == n


def test_an_attribution_report_holds_its_tables_and_its_windows(tmp_path):
    """The attribution of the overdetermined scenario cut to 4 s (nothing overheats: the
    tables and bars are what matter here), with a hand-made point of no return and attribution
    over two windows in place of ``--windows`` (a minute of simulation)."""
    from dataclasses import replace

    from counterfault.attribution.analysis import attribute
    from counterfault.attribution.coalitions import AttributionSetup
    from counterfault.attribution.windows import RemovalTime, TimeAttribution
    from counterfault.io.builtin import builtin_path
    from counterfault.io.scenario import load_scenario
    from counterfault.report.attribution import markdown_tables

    text = builtin_path("overdetermined").read_text()
    text = re.sub(r"(?m)^duration = .*$", "duration = 4.0", text)
    text = re.sub(r"(?m)^time = 600.0.*$", "time = 2.0", text)
    scen = tmp_path / "od.toml"
    scen.write_text(text)
    sc = load_scenario(str(scen))
    a = attribute(AttributionSetup.from_scenario(sc))
    shares = ({"FEF1": 0.25, "FMF1": 0.5}, {"FEF1": 1.0, "FMF1": -0.125})
    ot = TimeAttribution("max_Tw_C", ("FEF1", "FMF1"), (0.0, 2.0, 4.0), (1, 2, 3), shares, 8, 0.1)
    rt = RemovalTime(("FEF1", "FMF1"), "winding_overheat", 1.5, 1.75, True, 3, 12)
    a = replace(a, removal_times={("FEF1+FMF1", "winding_overheat"): rt}, over_time=ot)
    data = embedded(write_report(a, tmp_path / "r.html", case=sc.case()))
    assert data["kind"] == "attribution"
    for what, _, rows in markdown_tables(a):
        assert data["tables"][f"attr-{what}"]["rows"] == rows
    assert {"attr-removal_times", "attr-over_time"} <= set(data["tables"])
    figs = {f["id"]: f for f in data["figures"]}
    assert set(figs) == {"fig-attribution", "fig-windows"}
    bars = {t["name"]: t["y"] for t in figs["fig-windows"]["data"] if t["type"] == "bar"}
    assert bars == {"FEF1 share": [0.25, 1.0], "FMF1 share": [0.5, -0.125]}
    accrued = {t["name"]: t["y"] for t in figs["fig-windows"]["data"] if t["type"] == "scatter"}
    assert accrued == {"FEF1 accrued": [0.0, 0.25, 1.25], "FMF1 accrued": [0.0, 0.5, 0.375]}
    assert [s["x0"] for s in figs["fig-windows"]["layout"]["shapes"]] == [1.5]


def test_figure_text_is_escaped_for_plotly_markup(short_explanation, tmp_path):
    """plotly reads <b>, <br> and <a href> in names and labels: a world named with them is
    shown as written (every ``name`` and ``text`` of a figure is escaped alike)."""
    from dataclasses import replace

    sc, ex = short_explanation
    b = ex.branches[2]  # a removal world, drawn (not a negative control)
    assert not b.negative_control
    renamed = replace(
        ex, branches=ex.branches[:2] + (replace(b, name="<b>x</b>"),) + ex.branches[3:]
    )
    res = ex.result
    worlds = list(res.worlds)
    worlds[res.index(b.name)] = replace(worlds[res.index(b.name)], name="<b>x</b>")
    renamed = replace(renamed, result=replace(res, worlds=tuple(worlds)))
    data = embedded(write_report(renamed, tmp_path / "r.html"))
    names = [t["style"]["name"] for t in data["figures"][0]["traces"]]
    assert "&lt;b&gt;x&lt;/b&gt;" in names and "<b>x</b>" not in names
    assert data["tables"]["worlds-table"]["rows"][2][0] == "<b>x</b>"  # autoescaped in HTML


# ------------------------------------------------------------------------------ diagnose


@pytest.fixture(scope="module")
def diagnosis_out(tmp_path_factory):
    from report_pages import diagnose_cli

    return diagnose_cli(tmp_path_factory.getbasetemp() / "diagnose")


def _row(html: str, table_id: str) -> list[list[str]]:
    """The body cells of one table of the page, unescaped (read from the HTML itself)."""
    from html import unescape

    m = re.search(rf'<table id="{table_id}".*?<tbody>(.*?)</tbody>', html, re.S)
    assert m is not None, table_id
    return [
        [unescape(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", tr, re.S)]
        for tr in re.findall(r"<tr[^>]*>(.*?)</tr>", m.group(1), re.S)
    ]


def test_diagnose_writes_a_report_of_the_answer_hypotheses_isolability_and_fit(diagnosis_out):
    """The sections in the order a reader asks, every number the Python formatter's (here
    :func:`fmt_number` on diagnosis.json, not the page's own formatter), the scenario's text
    escaped, and the figures' data the diagnosis' values."""
    from counterfault.display.text import fmt_number

    page = diagnosis_out / "report.html"
    html = page.read_text(encoding="utf-8")
    j = json.loads((diagnosis_out / "diagnosis.json").read_text())
    data = embedded(page)
    assert data["kind"] == "diagnosis" and j["map"] == ["FMF1"] and j["explained"]
    assert re.findall(r'<section id="([^"]+)"', html) == [
        "case",
        "answer",
        "hypotheses",
        "marginals",
        "credible",
        "isolability",
        "notes",
        "estimate",
        "estimate-figure",
    ]
    # the case: the protocol, the log, the command and commit; the text shown, never run
    facts = dict(re.findall(r"<tr><th>(.*?)</th><td>(.*?)</td></tr>", html, re.S))
    assert facts["log"].endswith("log.parquet") and facts["plant"].startswith("dc_motor")
    assert facts["command"] and facts["commit"]  # the command: this process's (pytest here)
    assert "&lt;script&gt;window.pwned = 1&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in html
    assert "<script>window.pwned" not in html and "<b>bold</b>" not in html
    # the answer: the verdict sentence of diagnosis.txt, coloured as a fault found
    verdict = (diagnosis_out / "diagnosis.txt").read_text().splitlines()[0]
    assert f'<li class="diag-faulty" data-fault="FMF1" data-symptom="">{escape(verdict)}' in html
    det = j["detection"]
    assert facts["detection statistic"] == fmt_number(det["statistic"])
    assert facts["threshold"] == fmt_number(det["threshold"])
    assert facts["design false-alarm rate"] == "1%" and facts["detected"] == "yes"
    assert facts["explained"] == "yes, by FMF1"
    # the hypotheses, most probable first
    rows = _row(html, "diagnosis-hypotheses")
    assert len(rows) == len(j["hypotheses"]) == 7
    for r, h in zip(rows, j["hypotheses"], strict=True):
        assert r[0] == ("+".join(h["faults"]) or "healthy")
        assert r[1:3] == [fmt_number(h["posterior"]), fmt_number(h["log_evidence"])]
        for f, s in h["sizes"].items():
            assert f"{f} {fmt_number(s['size'])} +- {fmt_number(s['sd'])}" in r[3]
        assert r[4] == (", ".join(f"{f} whole log" for f in h["faults"]) or "-")
        if h["adequate"]:
            assert r[5] == "yes"
        else:
            assert r[5] == f"NO (worst {fmt_number(h['worst_residual'])})"
    assert rows[0][0] == "FMF1" and rows[0][5] == "yes"
    # the probability of each fault: table and bars
    marg = j["marginals"]
    assert _row(html, "diagnosis-marginals") == [[f, fmt_number(p)] for f, p in marg.items()]
    fig = next(f for f in data["figures"] if f["id"] == "fig-marginals")
    assert fig["data"][0]["x"] == list(marg) and fig["data"][0]["y"] == list(marg.values())
    # the credible set, the isolability notes and matrix
    assert [r[0] for r in _row(html, "diagnosis-credible")] == [
        "+".join(h) or "healthy" for h in j["credible_set"]
    ]
    items = re.search(r'<ul id="diagnosis-isolability">(.*?)</ul>', html, re.S).group(1)
    for n in j["isolability"]["notes"]:
        assert f"<li>{escape(n)}</li>" in items
    matrix = _row(html, "diagnosis-isolability-matrix")
    faults = list(j["isolability"]["matrix"])
    for r, fi in zip(matrix, faults, strict=True):
        want = [
            "-" if fi == fj else ("yes" if j["isolability"]["matrix"][fi][fj] else "no")
            for fj in faults
        ]
        assert r == [fi, *want]
    # the most probable hypothesis' fit: measured channels, model and residuals
    assert "Fit of the most probable hypothesis, FMF1" in html
    est = next(f for f in data["figures"] if f["id"] == "fig-estimate")
    names = [t["name"] for t in est["traces"]]
    assert {"i measured (bin mean)", "i model", "i residual", "T_w estimate"} <= set(names)
    # 100 bins: the bin means and residuals as markers (a thin line beyond MARKER_LIMIT bins)
    from counterfault.report.html import MARKER_LIMIT, _bin_style

    style = {t["name"]: t["style"] for t in est["traces"]}
    assert style["i measured (bin mean)"]["mode"] == style["i residual"]["mode"] == "markers"
    assert _bin_style("#888", MARKER_LIMIT)["mode"] == "markers"
    assert _bin_style("#888", MARKER_LIMIT + 1)["mode"] == "lines"


def test_a_log_not_explained_is_red_and_no_html_and_an_unwritable_report(tmp_path):
    """A log from outside the plant's model (the load stepped 5 s later than the protocol
    declares, as in test_diagnose.py): the answer is red and the fit shown is titled as no
    explanation; then --no-html, and a report that cannot be written (exit 2 after the other
    outputs)."""
    from dataclasses import replace

    from counterfault.io.scenario import load_scenario
    from counterfault.sim.engine import simulate

    scen = tmp_path / "short.toml"
    scen.write_text(short_toml(40.0))
    late = tmp_path / "late.toml"
    late.write_text(short_toml(40.0).replace("time = 20.0", "time = 25.0", 1))
    case = load_scenario(str(late)).case()
    res = simulate(
        case.plant,
        [case.factual],
        controller=case.controller,
        exogenous=case.exogenous,
        options=replace(case.options, record_rate=1000.0),
        sensors=case.sensors,
        seeds=(case.seed,),
        nominal=case.nominal,
    )
    log = tmp_path / "log.parquet"
    res.frame(0).to_parquet(log)
    args = ["diagnose", str(scen), str(log), "--max-faults", "0", "--calibration-logs", "3"]
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "n")])
    assert r.exit_code == 0, r.output
    j = json.loads((tmp_path / "n" / "diagnosis.json").read_text())
    assert j["explained"] is False and j["map"] is None
    html = (tmp_path / "n" / "report.html").read_text(encoding="utf-8")
    verdict = (tmp_path / "n" / "diagnosis.txt").read_text().splitlines()[0]
    assert verdict.startswith("not explained by the plant's faults")
    assert f'<li class="diag-novel" data-fault="" data-symptom="">{escape(verdict)}' in html
    assert "<td>no: not explained by the plant&#39;s faults</td>" in html
    assert "Fit of the most probable hypothesis, healthy, which does NOT explain the log" in html
    out = tmp_path / "d"
    blocked = out / "report.html"
    blocked.mkdir(parents=True)  # a folder where the file should go (root ignores chmod)
    r = CliRunner().invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert f"error: {blocked}: Is a directory" in " ".join(r.output.split())
    assert "Traceback" not in r.output
    assert (out / "diagnosis.json").exists() and (out / "diagnosis.txt").exists()
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "e"), "--no-html"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "e" / "diagnosis.json").exists()
    assert not (tmp_path / "e" / "report.html").exists()


def test_explain_over_the_diagnosis_writes_its_report(diagnosis_out):
    """``explain --log --candidates auto --out D`` writes report.html beside result.json, the
    last of its outputs: the mixed verdicts after the case, their probabilities as
    result.json has them (the diagnosis' folder holds the scenario and the log)."""
    from typer.testing import CliRunner

    from counterfault.cli import app
    from counterfault.display.text import fmt_number

    folder = diagnosis_out.parent
    out = folder / "auto"
    args = ["explain", str(folder / "short.toml"), "--log", str(folder / "log.parquet")]
    cal = folder / "calibrations"
    r = CliRunner().invoke(
        app,
        [*args, "--candidates", "auto", "--samples", "2", "--out", str(out)]
        + ["--calibration-cache", str(cal)],
    )
    assert r.exit_code == 0, r.output
    assert len(list(cal.glob("*.json"))) == 1  # the diagnosis' threshold kept where asked
    d = next(p for p in out.iterdir() if p.is_dir())
    page = (d / "report.html").read_text()
    assert r.output.replace("\n", "").endswith(f"wrote {d / 'report.html'}")
    ids = re.findall(r'<section[^>]*id="([^"]+)"', page)
    assert ids[:3] == ["case", "verdicts", "answer"], ids
    result = json.loads((d / "result.json").read_text())
    rows = _row(page, "mixed-table")
    assert [c[2] for c in rows] == [fmt_number(v["probability"]) for v in result["verdicts"]]
