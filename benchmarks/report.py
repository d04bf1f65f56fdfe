"""Size and opening time of the overheating report (docs/report.md).

    python benchmarks/report.py [--opens 5] [--fresh] [--keep PATH | --report PATH]
                                [--plotly-js FILE|full] [--screenshot PNG]

Builds the report of ``counterfault reproduce overheating`` (the whole 1200 s run; or takes the
one ``--report`` names, e.g. out/reproduce/overheating/report.html), then opens it ``--opens``
times in Debian's chromium (headless, Playwright, offline) and prints the file size, the time
from navigation to the page's ready flag (median, min, max; each open in a fresh page of one
browser; with ``--fresh`` each open in a browser of its own, started before the clock starts:
no cache of an earlier open, as on a double-click) and where it goes: until report.js starts
(the HTML parsed and plotly.js evaluated) and from there until every figure is drawn, and the
CPU time the page's renderer process spent until ready (Chrome DevTools'
``Performance.getMetrics`` ``ProcessTime``; its main thread's ``ThreadTime``), which a loaded
machine does not inflate the way it does wall time. The load average is printed too.
``--plotly-js FILE`` swaps the inlined plotly.js (the vendored basic bundle and the compile hint
before it) for another build of it, without the hint; ``--plotly-js full`` for the full bundle
of the plotly wheel (``pip install plotly``), as the report inlined it before; ``--plotly-js
src/counterfault/report/vendor/plotly-basic.min.js`` measures the hint alone.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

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


#: draw each figure again into a new element, as drawn and with 2 points per trace [ms]
REDRAW = """async () => {
  const out = [];
  for (const fig of window.cfReport.data.figures) {
    const gd = document.getElementById(fig.id), times = [];
    for (const few of [false, true]) {
      const data = gd.data.map(t => Object.assign({}, t, few ? {x: [0, 1], y: [0, 1]} : {}));
      const el = document.createElement("div");
      el.style.height = gd.style.height;
      document.body.appendChild(el);
      const t0 = performance.now();
      await Plotly.newPlot(el, data, JSON.parse(JSON.stringify(gd.layout)), {});
      times.push(performance.now() - t0);
    }
    out.push([fig.id, times[0], times[1]]);
  }
  return out;
}"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--opens", type=int, default=5)
    ap.add_argument("--keep", type=Path, help="write the report here (default: a temp file)")
    ap.add_argument("--report", type=Path, help="open this report instead of building one")
    ap.add_argument(
        "--plotly-js", help="measure with this plotly.js build inlined (a file, or 'full')"
    )
    ap.add_argument("--fresh", action="store_true", help="a new browser for each open")
    ap.add_argument(
        "--redraw",
        action="store_true",
        help="after the first open: time plotly.js drawing each figure again (warm), and with"
        " 2 points per trace (what drawing costs beyond compiling plotly.js)",
    )
    ap.add_argument("--screenshot", type=Path, help="save a screenshot of the first open")
    a = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from counterfault.io.scenario import load_scenario
    from counterfault.report.html import COMPILE_HINT, plotly_js_bundle, write_report
    from counterfault.responsibility.analysis import explain

    if a.report is not None:
        path = a.report.resolve()
    else:
        sc = load_scenario("overheating")
        t0 = time.perf_counter()
        ex = explain(sc)
        t1 = time.perf_counter()
        path = a.keep or Path(tempfile.mkdtemp()) / "report.html"
        write_report(ex, path, case=sc.case(), description=sc.description)
        t2 = time.perf_counter()
        print(f"explain {t1 - t0:.1f} s, write_report {t2 - t1:.2f} s")
    if a.plotly_js is not None:
        if a.plotly_js == "full":
            from plotly.offline import get_plotlyjs

            other = get_plotlyjs()
        else:
            other = Path(a.plotly_js).read_text(encoding="utf-8")
        text = path.read_text(encoding="utf-8")
        ours = COMPILE_HINT + plotly_js_bundle()
        assert text.count(ours) == 1, "the report does not inline the vendored plotly.js"
        path = Path(tempfile.mkdtemp()) / "swapped.html"
        path.write_text(text.replace(ours, other), encoding="utf-8")
        print(f"plotly.js swapped for {a.plotly_js}")
    print(f"size {path.stat().st_size / 1e6:.2f} MB ({path.stat().st_size} bytes)")
    ready, script, drawn, cpu, main = [], [], [], [], []
    load0 = os.getloadavg()[0]
    with sync_playwright() as p:

        def launch():
            b = p.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
            return b, b.new_context(offline=True, viewport={"width": 1280, "height": 900})

        b, ctx = launch()
        for k in range(a.opens):
            if a.fresh and k > 0:
                b.close()
                b, ctx = launch()
            page = ctx.new_page()
            cdp = ctx.new_cdp_session(page)
            cdp.send("Performance.enable")

            def metrics(cdp=cdp) -> dict[str, float]:
                got = cdp.send("Performance.getMetrics")["metrics"]
                return {m["name"]: m["value"] for m in got}

            m0 = metrics()
            s = time.perf_counter()
            page.goto(path.as_uri())
            page.wait_for_function("document.body.dataset.ready !== '0'", timeout=120_000)
            ready.append(time.perf_counter() - s)
            m1 = metrics()
            cpu.append(m1["ProcessTime"] - m0["ProcessTime"])
            main.append(m1["ThreadTime"] - m0["ThreadTime"])
            assert page.evaluate("document.body.dataset.ready") == "1"
            tm = page.evaluate("window.cfReport.timing")
            script.append(tm["script"] / 1e3)
            drawn.append((tm["drawn"] - tm["script"]) / 1e3)
            if k == 0 and a.screenshot is not None:
                page.screenshot(path=str(a.screenshot), full_page=True)
            if k == 0 and a.redraw:
                for fid, full, two in page.evaluate(REDRAW):
                    print(f"redraw {fid}: {full:.0f} ms as drawn, {two:.0f} ms with 2 points")
            page.close()
        b.close()

    def fmt(v: list[float]) -> str:
        return f"median {statistics.median(v):.2f} s (min {min(v):.2f}, max {max(v):.2f})"

    how = "each in a fresh browser" if a.fresh else "in one browser"
    print(f"ready after navigation: {fmt(ready)} over {a.opens} opens ({how})")
    print(f"  the first open: {ready[0]:.2f} s, renderer CPU {cpu[0]:.2f} s")
    print(f"  until report.js starts (HTML parsed, plotly.js evaluated): {fmt(script)}")
    print(f"  decoding and drawing every figure: {fmt(drawn)}")
    print(f"renderer CPU until ready: {fmt(cpu)}; its main thread {fmt(main)}")
    print(
        f"load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after, {os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
