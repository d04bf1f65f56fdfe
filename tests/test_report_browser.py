"""The real reports in a real browser: Debian's chromium, driven by Playwright for Python.

The reports of ``overheating`` (explain, the whole 1200 s run), of ``attribute
overdetermined`` and of a short ``diagnose`` run (``report_pages.diagnose_cli``) are built once
per session and opened through ``file://`` in an offline
context whose route aborts, and records, every request that does not start with file:,
data: or blob:.  Each test reads the page's own state (plotly's ``gd.data``, the report's
``window.cfReport``, the table cells) and compares it with the embedded JSON and with the
Python formatters; screenshots go to the session's tmp folder for people to look at, never
compared by pixels (fonts and software rendering differ between machines).

The browser is ``chromium`` from apt (``apt-get install -y --no-install-recommends
chromium``); ``playwright install`` downloads a browser of its own and is never used.  Without
chromium these tests skip with that message, except under ``CI=true``, where they fail.
"""

from __future__ import annotations

import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from report_pages import decode, diagnose_cli, embedded

from counterfault.report.html import SIZE_BUDGET, write_report
from counterfault.report.series import POINT_BUDGET

CI = os.environ.get("CI", "").lower() == "true"
#: flags that Debian's chromium needs as root in a container, and that keep it from the network
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--host-resolver-rules=MAP * ~NOTFOUND",
]
#: a report that takes longer than this to draw is hung, not slow (the 2 s budget of an idle
#: machine is measured in docs/report.md; a shared 2-core machine is several times slower)
HANG_S = 90.0


def _unavailable(why: str) -> None:
    msg = f"{why}: the browser tests need Debian's chromium (apt-get install -y chromium)"
    if CI:
        pytest.fail(f"{msg}; CI=true requires them to run")
    pytest.skip(msg)


@pytest.fixture(scope="session")
def browser():
    exe = shutil.which("chromium")
    if exe is None:
        _unavailable("no chromium on PATH")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:  # pragma: no cover - the dev extra pins it
        _unavailable("playwright is not installed (pip install -e '.[dev]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="session")
def shots(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("report-screenshots")


@pytest.fixture(scope="session")
def reports(browser, tmp_path_factory):
    """The real reports: overheating (explain) and overdetermined (attribute, no windows)."""
    from counterfault.attribution.analysis import attribute
    from counterfault.attribution.coalitions import AttributionSetup
    from counterfault.io.scenario import load_scenario
    from counterfault.responsibility.analysis import explain

    d = tmp_path_factory.mktemp("reports")
    sc = load_scenario("overheating")
    ex = explain(sc)
    oh = write_report(ex, d / "overheating.html", case=sc.case(), description=sc.description)
    sc2 = load_scenario("overdetermined")
    a = attribute(AttributionSetup.from_scenario(sc2))
    od = write_report(a, d / "overdetermined.html", case=sc2.case(), description=sc2.description)
    return {"overheating": (ex, oh), "overdetermined": (a, od)}


@dataclass
class Opened:
    page: Any
    path: Path
    seconds: float
    console: list[tuple[str, str]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)


def _open(browser, path: Path, shot: Path) -> Opened:
    ctx = browser.new_context(offline=True, viewport={"width": 1280, "height": 900})
    requests: list[str] = []

    def route(r):
        url = r.request.url
        if url.startswith(("file:", "data:", "blob:")):
            r.continue_()
        else:
            requests.append(url)
            r.abort()

    ctx.route("**/*", route)
    page = ctx.new_page()
    o = Opened(page, path, math.nan, requests=requests)
    page.on(
        "console",
        lambda m: o.console.append((m.type, m.text)) if m.type in ("error", "warning") else None,
    )
    page.on("pageerror", lambda e: o.errors.append(str(e)))
    t0 = time.perf_counter()
    page.goto(path.as_uri())
    page.wait_for_function("document.body.dataset.ready !== '0'", timeout=HANG_S * 1000)
    o.seconds = time.perf_counter() - t0
    page.screenshot(path=str(shot), full_page=True)
    return o


@pytest.fixture(scope="module")
def overheating(browser, reports, shots):
    o = _open(browser, reports["overheating"][1], shots / "overheating.png")
    yield o
    o.page.context.close()


@pytest.fixture(scope="module")
def overdetermined(browser, reports, shots):
    o = _open(browser, reports["overdetermined"][1], shots / "overdetermined.png")
    yield o
    o.page.context.close()


@pytest.fixture(scope="module")
def diagnosis(browser, shots, tmp_path_factory):
    """The report of ``counterfault diagnose`` (FMF1 in a 100 s log; shared with
    test_report_html.py within one session)."""
    out = diagnose_cli(tmp_path_factory.getbasetemp() / "diagnose")
    o = _open(browser, out / "report.html", shots / "diagnosis.png")
    yield o
    o.page.context.close()


def _clean(o: Opened) -> None:
    assert o.page.evaluate("document.body.dataset.ready") == "1", o.page.evaluate(
        "document.body.dataset.error"
    )
    assert o.console == [] and o.errors == []
    assert o.requests == []


@pytest.mark.parametrize("name", ["overheating", "overdetermined", "diagnosis"])
def test_the_report_opens_offline_and_draws_without_an_error(name, request):
    o = request.getfixturevalue(name)
    _clean(o)
    print(f"{name}: ready after {o.seconds:.2f} s, {o.path.stat().st_size / 1e6:.2f} MB")
    assert o.seconds < HANG_S
    assert o.path.stat().st_size < SIZE_BUDGET


def _drawn(page, fig_id: str) -> list[dict[str, Any]]:
    return page.evaluate(
        """id => document.getElementById(id).data.map(t => ({
            name: t.name, type: t.type,
            y: Array.from(t.y, v => (v === null ? null : Number(v)))}))""",
        fig_id,
    )


def _nan(v: list) -> np.ndarray:
    return np.array([math.nan if x is None else x for x in v], dtype=float)


@pytest.mark.parametrize("name", ["overheating", "overdetermined", "diagnosis"])
def test_each_figure_draws_the_traces_of_the_embedded_data(name, request):
    o = request.getfixturevalue(name)
    data = embedded(o.path)
    assert data["figures"], "a report without a figure"
    for fig in data["figures"]:
        drawn = _drawn(o.page, fig["id"])
        if fig["kind"] == "series":
            assert [t["name"] for t in drawn] == [t["name"] for t in fig["traces"]]
            for t, spec in zip(drawn, fig["traces"], strict=True):
                coarsest = [
                    s for s in decode(data["series"][spec["series"]]) if s["kind"] == "level"
                ]
                np.testing.assert_allclose(_nan(t["y"]), coarsest[-1]["y"], rtol=0, atol=1e-9)
        else:
            assert [t["name"] for t in drawn] == [t["name"] for t in fig["data"]]
            for t, spec in zip(drawn, fig["data"], strict=True):
                np.testing.assert_allclose(_nan(t["y"]), _nan(spec["y"]), rtol=1e-12)


def test_the_attribution_bars_are_the_shapley_and_banzhaf_values(overdetermined, reports):
    a = reports["overdetermined"][0]
    from counterfault.report.attribution import display_scores

    drawn = overdetermined.page.evaluate(
        """() => document.getElementById('fig-attribution').data.map(
            t => [t.name, t.meta, Array.from(t.x), Array.from(t.y)])"""
    )
    bars = {(name, score): (x, y) for name, score, x, y in drawn}
    assert len(bars) == len(drawn) == 2 * len(display_scores(a))
    for s in display_scores(a):
        for name, values in (("Shapley", a.shapley), ("Banzhaf", a.banzhaf)):
            x, y = bars[(name, s)]
            assert x == list(a.faults)
            assert y == pytest.approx([values[s][f] for f in a.faults])


def _cells(page, table_id: str) -> list[tuple[str, list[str]]]:
    return [
        (k, c)
        for k, c in page.evaluate(
            """id => Array.from(document.querySelectorAll('#' + id + ' tbody tr'),
                tr => [tr.dataset.key, Array.from(tr.cells, td => td.textContent)])""",
            table_id,
        )
    ]


def test_the_tables_show_the_python_formatted_cells(overheating, overdetermined, reports):
    from counterfault.report.attribution import markdown_tables
    from counterfault.report.tables import worlds_table

    ex = reports["overheating"][0]
    _, rows = worlds_table(ex)
    assert _cells(overheating.page, "worlds-table") == [
        (b.name, r) for b, r in zip(ex.branches, rows, strict=True)
    ]
    verdicts = overheating.page.evaluate(
        "Array.from(document.querySelectorAll('#verdict-list li'), li => [li.className,"
        " li.textContent])"
    )
    assert [t for _, t in verdicts] == [v.text for v in ex.verdicts]
    for (cls, _), v in zip(verdicts, ex.verdicts, strict=True):
        assert ("necessary" in cls) == (v.necessary and not v.negative_control)
    a = reports["overdetermined"][0]
    for what, _, rows in markdown_tables(a):
        assert [c for _, c in _cells(overdetermined.page, f"attr-{what}")] == rows


def test_a_drag_zoom_switches_to_a_finer_level_within_the_point_budget(overheating):
    page = overheating.page
    before = page.evaluate("window.cfReport.state['fig-trajectories'].shown")
    assert all(s["points"] <= POINT_BUDGET for s in before)
    assert all(s["bin"] > 1 for s in before), "the whole 1200 s run at 10 Hz is decimated"
    page.locator("#fig-trajectories").scroll_into_view_if_needed()
    box = page.evaluate(
        """() => { const gd = document.getElementById('fig-trajectories');
        const r = gd.getBoundingClientRect(), fl = gd._fullLayout;
        return {left: r.left + fl.xaxis._offset, width: fl.xaxis._length,
                top: r.top + fl.yaxis._offset, height: fl.yaxis._length,
                range: fl.xaxis.range}; }"""
    )
    y = box["top"] + 0.5 * box["height"]
    x0, x1 = box["left"] + 0.40 * box["width"], box["left"] + 0.44 * box["width"]
    page.mouse.move(x0, y)
    page.mouse.down()
    page.mouse.move(x1, y + 2, steps=12)
    page.mouse.up()
    page.wait_for_function(
        "document.getElementById('fig-trajectories').dataset.updates === '1'", timeout=30_000
    )
    after = page.evaluate("window.cfReport.state['fig-trajectories']")
    span = box["range"][1] - box["range"][0]
    lo, hi = after["range"]
    assert lo == pytest.approx(box["range"][0] + 0.40 * span, abs=0.01 * span)
    assert hi == pytest.approx(box["range"][0] + 0.44 * span, abs=0.01 * span)
    for b, s in zip(before, after["shown"], strict=True):
        assert s["bin"] < b["bin"] and 0 < s["points"] <= POINT_BUDGET
    drawn = page.evaluate(
        "document.getElementById('fig-trajectories').data.map(t => [t.x[0], t.x[t.x.length-1]])"
    )
    for first, last in drawn:  # the slice covers the zoom, and not much more
        assert first <= lo and last >= hi and last - first < 1.2 * (hi - lo) + 1.0
    # a double-click returns to the whole run, drawn as at first
    page.mouse.dblclick(box["left"] + 0.5 * box["width"], y)
    page.wait_for_function(
        "document.getElementById('fig-trajectories').dataset.updates === '2'", timeout=30_000
    )
    again = page.evaluate("window.cfReport.state['fig-trajectories'].shown")
    assert again == before
    assert overheating.console == [] and overheating.errors == []


def test_a_page_without_its_plotly_js_says_so_and_sets_the_error_flag(browser, reports, tmp_path):
    """What the checks above would meet on a broken report: the ready flag is ``error``, the
    reason is on the page for people, and the console has an error."""
    from counterfault.report.html import plotly_js_bundle

    html = reports["overheating"][1].read_text(encoding="utf-8")
    assert html.count(plotly_js_bundle()) == 1
    broken = tmp_path / "broken.html"
    broken.write_text(html.replace(plotly_js_bundle(), ""), encoding="utf-8")
    o = _open(browser, broken, tmp_path / "broken.png")
    try:
        assert o.page.evaluate("document.body.dataset.ready") == "error"
        assert "plotly.js" in o.page.locator("#cf-error").inner_text()
        assert [t for t, _ in o.console] == ["error"] and o.requests == []
    finally:
        o.page.context.close()


def test_the_diagnosis_report_draws_its_bars_and_shows_the_python_formatted_cells(diagnosis):
    import json

    _clean(diagnosis)
    j = json.loads((diagnosis.path.parent / "diagnosis.json").read_text())
    x, y = diagnosis.page.evaluate(
        """() => { const t = document.getElementById('fig-marginals').data[0];
        return [Array.from(t.x), Array.from(t.y)]; }"""
    )
    assert x == list(j["marginals"]) and y == pytest.approx(list(j["marginals"].values()))
    data = embedded(diagnosis.path)
    for tid in ("diagnosis-hypotheses", "diagnosis-marginals", "diagnosis-credible"):
        t = data["tables"][tid]
        assert _cells(diagnosis.page, tid) == list(zip(t["keys"], t["rows"], strict=True))
    answer = diagnosis.page.locator("#diagnosis-answer li")
    assert answer.get_attribute("class") == "diag-faulty"
    assert (
        answer.inner_text() == (diagnosis.path.parent / "diagnosis.txt").read_text().split("\n")[0]
    )
    # the fit of the most probable hypothesis: every trace drawn, a y value of each on screen
    names = diagnosis.page.evaluate(
        "document.getElementById('fig-estimate').data.map(t => [t.name, t.y.length])"
    )
    assert {"i measured (bin mean)", "i model", "i residual"} <= {n for n, _ in names}
    assert all(k > 0 for _, k in names)
