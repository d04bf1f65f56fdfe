"""One self-contained HTML report per analysis: ``write_report(result, path)``.

One file that opens by double-click, offline, and can be mailed: plotly.js (its basic partial
bundle, vendored in ``report/vendor/``) inlined once, every datum embedded as JSON in ``<script
type="application/json" id="cf-data">`` (the one source of the tables, the figures and the
tests), a Content-Security-Policy that forbids every load from outside, and the trajectories as
min/max pyramids (:mod:`counterfault.report.series`) that the page (``report.js``) decodes and
re-slices to the zoom. ``body[data-ready]`` becomes ``1`` once every figure is drawn (``error``
on a failure). The page holds, in the order a reader asks: the case (plant, scenario, faults
with onsets and sizes, the commit and the command), the verdicts (coloured), the tables (the
cells of ``table.md`` / ``attribution.md``, formatted by the same functions), then the figures:
trajectories of the worlds on one shared time axis with thresholds, threshold crossings and
fault onsets marked; the attribution bars and windows; the estimate's T_w band, measured
channels and residuals; a study's success rate, per-run table and distributions; a diagnosis'
answer, hypotheses, fault probabilities, credible set, isolability and its most probable
hypothesis' fit.

Results handled: :class:`~counterfault.responsibility.analysis.Explanation` (explain,
reproduce), :class:`~counterfault.abduction.counterfactual.LogExplanation` (explain --log),
:class:`~counterfault.abduction.estimate.Estimate` (abduce),
:class:`~counterfault.attribution.analysis.Attribution` (attribute),
:class:`~counterfault.experiments.robustness.results.StudyResult` (robustness) and
:class:`~counterfault.diagnosis.diagnose.Diagnosis` (diagnose).  Jinja2 (with
autoescape: a scenario's text is shown, never run) is imported here only.
"""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from collections.abc import Sequence
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from counterfault.report import series as _series

#: the page's Content-Security-Policy: nothing loads from outside, inline script and style only
CSP = (
    "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline';"
    " img-src data:; connect-src data:"
)
#: the largest report the overheating experiment may write [bytes], plotly.js included
SIZE_BUDGET = 8_000_000
#: colours of the worlds (the factual world first, in black)
PALETTE = (
    "#000000",
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
)
_HERE = Path(__file__).parent


def command_line() -> str:
    """The command that is running, as a shell would read it back (the process's own command
    line where it is not the ``counterfault`` script: a test, a notebook)."""
    argv = list(sys.argv)
    if argv and Path(argv[0]).name == "counterfault":
        argv[0] = "counterfault"
    return shlex.join(argv)


@lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the counterfault checkout that runs (``+dirty`` with local changes), or
    None outside a git checkout (an installed wheel, even one inside another repository's
    folder: this file must be tracked)."""
    where = str(_HERE)
    try:
        subprocess.run(
            ["git", "-C", where, "ls-files", "--error-unmatch", Path(__file__).name],
            capture_output=True,
            timeout=5,
            check=True,
        )
        head = subprocess.run(
            ["git", "-C", where, "rev-parse", "--short=12", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", where, "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "") if head else None


def write_report(
    result: Any,
    path: str | Path,
    *,
    case: Any = None,
    description: str | None = None,
    command: str | None = None,
    commit: str | None = None,
    log: str | Path | None = None,
) -> Path:
    """Write the report of ``result`` to ``path`` (one HTML file) and return the path.

    ``case`` (a :class:`~counterfault.responsibility.case.Case`) describes the plant and the
    factual faults where the result does not carry them (an attribution, a study);
    ``description`` is the scenario's text, ``command`` the command line that made the result
    (default: this process's), ``commit`` the code's commit (default: :func:`git_commit`) and
    ``log`` the measured log the result was made from (shown in the case; a diagnosis).
    An ``OSError`` names the path when the file cannot be written.
    """
    path = Path(path)
    page = _Page(
        command=command if command is not None else command_line(),
        commit=commit if commit is not None else git_commit(),
        description=description,
        log=None if log is None else str(log),
    )
    _build(page, result, case)
    text = page.render()
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
# the page


class _Page:
    def __init__(
        self, command: str, commit: str | None, description: str | None, log: str | None = None
    ) -> None:
        self.command = command
        self.log = log
        self.commit = commit
        self.description = description
        self.title = ""
        self.subtitle = ""
        self.kind = ""
        self.sections: list[dict[str, Any]] = []
        self.figures: list[dict[str, Any]] = []
        self.series: list[dict[str, Any]] = []
        self.tables: dict[str, dict[str, Any]] = {}
        self.result: dict[str, Any] = {}

    def section(self, id: str, title: str) -> list[dict[str, Any]]:
        blocks: list[dict[str, Any]] = []
        self.sections.append({"id": id, "title": title, "blocks": blocks})
        return blocks

    def table(
        self,
        blocks: list[dict[str, Any]],
        id: str,
        head: list[str],
        rows: list[list[str]],
        keys: list[str] | None = None,
        caption: str | None = None,
    ) -> None:
        keys = keys if keys is not None else [r[0] if r else "" for r in rows]
        numeric = [bool(rows) and all(_is_number(r[c]) for r in rows) for c in range(len(head))]
        blocks.append(
            {
                "kind": "table",
                "id": id,
                "head": head,
                "rows": rows,
                "rowkeys": keys,
                "numeric": numeric,
                "caption": caption,
            }
        )
        self.tables[id] = {"head": head, "rows": rows, "keys": keys}

    def add_series(self, y: np.ndarray, t0: float, dt: float, marks=()) -> int:
        self.series.append(_series.encode(y, t0, dt, marks))
        return len(self.series) - 1

    def figure(
        self, blocks: list[dict[str, Any]], fig: dict[str, Any], height: int, caption: str = ""
    ) -> None:
        self.figures.append(_plotly_text(fig))
        blocks.append({"kind": "figure", "id": fig["id"], "height": height, "caption": caption})

    def render(self) -> str:
        from importlib.metadata import PackageNotFoundError, version

        import jinja2
        from markupsafe import Markup

        try:
            ver = version("counterfault")
        except PackageNotFoundError:  # pragma: no cover - run from a source tree
            ver = "unknown"
        data = {
            "kind": self.kind,
            "point_budget": _series.POINT_BUDGET,
            "figures": self.figures,
            "series": self.series,
            "tables": self.tables,
            "result": self.result,
        }
        env = jinja2.Environment(
            loader=jinja2.FileSystemLoader(str(_HERE)),
            autoescape=True,
            undefined=jinja2.StrictUndefined,
            trim_blocks=True,
            lstrip_blocks=True,
        )
        plotly_js = plotly_js_bundle()
        report_js = (_HERE / "report.js").read_text(encoding="utf-8")
        for name, js in (("plotly.js", plotly_js), ("report.js", report_js)):
            if "</script" in js.lower():  # pragma: no cover - would end the script element
                raise ValueError(f"{name} holds '</script' and cannot be inlined")
        return env.get_template("report.html.j2").render(
            csp=CSP,
            version=ver,
            title=self.title,
            subtitle=self.subtitle,
            kind=self.kind,
            sections=self.sections,
            data_json=Markup(_script_json(data)),
            plotly_js=Markup(COMPILE_HINT + plotly_js),
            report_js=Markup(report_js),
        )


#: V8's explicit compile hint (Chrome 136 or later; a comment elsewhere): compile every function
#: of the script as it loads, instead of pre-parsing it and parsing each function again when it
#: is first called; about 0.1 s less renderer CPU until ready (of 0.7 s) and a shorter wait
#: for a core on a loaded machine (docs/report.md)
COMPILE_HINT = "//# allFunctionsCalledOnLoad\n"

#: the plotly.js build the page inlines: npm's plotly.js-basic-dist-min (MIT), vendored with its
#: licence and its record (version, sha256) beside it; ``tools/vendor_plotly.py`` refreshes it
PLOTLY_JS = _HERE / "vendor" / "plotly-basic.min.js"


@lru_cache(maxsize=1)
def plotly_js_bundle() -> str:
    """The text of the vendored plotly.js (:data:`PLOTLY_JS`; the basic partial bundle:
    scatter and bar, all a report draws, in a quarter of the full bundle's size and a third
    of its opening time, docs/report.md)."""
    return PLOTLY_JS.read_text(encoding="utf-8")


def _plotly_text(obj: Any, key: str = "") -> Any:
    """``obj`` with every displayed string (``name``, ``text``) entity-escaped: plotly reads a
    subset of HTML in them (``<b>``, ``<br>``, ``<a href>``), and a plant file's or a
    scenario's words are shown as written, never as markup."""
    from html import escape

    if isinstance(obj, dict):
        return {k: _plotly_text(v, k) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_plotly_text(v, key) for v in obj]
    if isinstance(obj, str) and key in ("name", "text"):
        return escape(obj, quote=False)
    return obj


def _script_json(obj: Any) -> str:
    """JSON that is safe inside a ``<script>`` element (no ``<``, ``>``, ``&`` as such;
    non-finite numbers as null)."""
    text = json.dumps(_finite(obj), ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, np.generic):
        return _finite(obj.item())
    return obj


def _is_number(cell: str) -> bool:
    if cell in ("-", ""):
        return True
    try:
        float(cell.replace("1/", "", 1) if cell.startswith("1/") else cell)
    except ValueError:
        return False
    return True


def _build(page: _Page, result: Any, case: Any) -> None:
    from counterfault.abduction.counterfactual import LogExplanation
    from counterfault.abduction.estimate import Estimate
    from counterfault.attribution.analysis import Attribution
    from counterfault.responsibility.analysis import Explanation

    if isinstance(result, Explanation):
        _explanation_page(page, result, case)
    elif isinstance(result, LogExplanation):
        _log_explanation_page(page, result, case)
    elif isinstance(result, Estimate):
        _estimate_page(page, result, case)
    elif isinstance(result, Attribution):
        _attribution_page(page, result, case)
    elif _is_study(result):
        _study_page(page, result, case)
    elif _is_diagnosis(result):
        _diagnosis_page(page, result, case)
    elif _is_diagnosis(result, "MixedExplanation", "counterfault.diagnosis.mixed"):
        _mixed_page(page, result, case)
    else:
        raise TypeError(
            f"write_report: no report for a {type(result).__name__}; it takes an Explanation,"
            " a LogExplanation, an Estimate, an Attribution, a StudyResult, a Diagnosis or a"
            " MixedExplanation"
        )


def _is_study(result: Any) -> bool:
    if type(result).__name__ != "StudyResult":  # the study code loads only for a study
        return False
    from counterfault.experiments.robustness.results import StudyResult

    return isinstance(result, StudyResult)


def _is_diagnosis(
    result: Any, name: str = "Diagnosis", module: str = "counterfault.diagnosis.diagnose"
) -> bool:
    """A :class:`counterfault.diagnosis.diagnose.Diagnosis` (or the class ``name`` of
    ``module``), told by its class's name and module: importing it here would make report/
    and diagnosis/ import each other (diagnosis.mixed writes JSON with report.tables)."""
    cls = type(result)
    return cls.__name__ == name and cls.__module__ == module


# ---------------------------------------------------------------------------------------------
# the case


def _case_section(
    page: _Page,
    name: str,
    plant: Any = None,
    world: Any = None,
    duration: float | None = None,
    dt: float | None = None,
    seed: int | None = None,
    nominal: Any = None,
    extra: Sequence[tuple[str, str]] = (),
) -> None:
    blocks = page.section("case", "The case")
    rows = [("scenario", name)]
    if page.description:
        rows.append(("description", page.description))
    if plant is not None:
        rows.append(("plant", f"{plant.name}: {plant.doc}" if plant.doc else plant.name))
    if duration is not None:
        rows.append(("run", f"{duration:g} s" + (f" at dt = {dt:g} s" if dt else "")))
    if seed is not None:
        rows.append(("noise seed", str(seed)))
    if page.log is not None:
        rows.append(("log", page.log))
    rows += list(extra)
    rows.append(("commit", page.commit or "unknown (not run from a git checkout)"))
    rows.append(("command", page.command))
    rows.append(("written", datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")))
    blocks.append({"kind": "kv", "id": "case-facts", "rows": rows})
    if world is None or plant is None:
        return
    head = ["fault", "what", "size", "unit", "relative size", "onset [s]", "end [s]"]
    out = []
    for f in world.faults:
        try:
            fd = plant.fault(f.id)
        except (KeyError, ValueError):  # pragma: no cover - a world of another plant
            fd = None
        rel = "-"
        if fd is not None and fd.relative_to and nominal and nominal.get(fd.relative_to):
            rel = f"{f.magnitude / nominal[fd.relative_to]:.4g} x {fd.relative_to}"
        out.append(
            [
                f.id,
                fd.description if fd is not None else "",
                f"{f.magnitude:.6g}",
                fd.unit if fd is not None else "",
                rel,
                f"{f.start:g}",
                "end of run" if math.isinf(f.end) else f"{f.end:g}",
            ]
        )
    if out:
        page.table(blocks, "case-faults", head, out, caption="faults of the factual world")
    else:
        blocks.append({"kind": "text", "cls": "note", "text": "no fault in the factual world"})


def _case_from(page: _Page, name: str, case: Any, extra=()) -> None:
    if case is None:
        _case_section(page, name, extra=list(extra))
        return
    o = case.options
    _case_section(
        page,
        name,
        case.plant,
        case.factual,
        o.duration,
        o.dt,
        case.seed,
        case.nominal,
        list(extra),
    )


# ---------------------------------------------------------------------------------------------
# explain / reproduce


def _verdict_class(v: Any) -> str:
    if v.negative_control:
        return "control"
    if v.necessary:
        return "necessary"
    if v.contributes:
        return "contributes"
    return "neither"


def _explanation_page(page: _Page, ex: Any, case: Any, verdicts: Any = None) -> None:
    from counterfault.report.tables import worlds_table

    res = ex.result
    page.kind = page.kind or "explanation"
    page.title = f"{ex.scenario}: counterfactual fault removal"
    page.subtitle = f"{len(ex.branches)} worlds, dt = {ex.dt:g} s; scores: {ex.symptom_set.note}"
    page.result = page.result or ex.to_dict()
    # the worlds as simulated (a --dt override, an estimated factual world), the seed and the
    # nominal parameters (for relative fault sizes) from the case
    _case_section(
        page,
        ex.scenario,
        res.plant,
        res.worlds[0],
        res.duration,
        res.dt,
        case.seed if case is not None else None,
        case.nominal if case is not None else None,
    )
    blocks = page.section("verdicts", "Verdicts")
    items = []
    if verdicts is None:
        for v in ex.verdicts:
            items.append(
                {"cls": _verdict_class(v), "fault": v.fault, "symptom": v.symptom, "text": v.text}
            )
    else:  # ProbableVerdict: the MAP verdict with its probability
        for pv in verdicts:
            cls = _verdict_class(pv.verdict) + ("" if pv.robust else " fragile")
            items.append(
                {
                    "cls": cls,
                    "fault": pv.verdict.fault,
                    "symptom": pv.verdict.symptom,
                    "text": pv.text,
                    "note": pv.note,
                }
            )
    blocks.append({"kind": "verdicts", "id": "verdict-list", "items": items})
    blocks.append(
        {
            "kind": "text",
            "cls": "note",
            "text": "green: necessary (removing it prevents the event); amber: adds severity;"
            " grey: negative control (the fault is inactive in the factual world)"
            + ("; red: fragile over the estimate" if verdicts is not None else ""),
        }
    )
    blocks = page.section("worlds", "Worlds")
    head, rows = worlds_table(ex)
    caption = None
    if any(b.negative_control for b in ex.branches):
        caption = "negative controls remove a fault that is inactive in the factual world"
    page.table(blocks, "worlds-table", head, rows, [b.name for b in ex.branches], caption)
    blocks = page.section("trajectories", "Trajectories")
    if res.records is None:
        blocks.append(
            {"kind": "text", "cls": "note", "text": "no trajectory was recorded (record_rate)"}
        )
        return
    fig, height = _trajectory_figure(page, ex)
    shaded = any(s["type"] == "rect" for s in fig["layout"]["shapes"])
    page.figure(
        blocks,
        fig,
        height,
        "Drag to zoom (the time axis is shared), double-click to reset. Dashed red: limits;"
        + (
            " shaded red: where the factual world's angle lies in the diagnostic sector;"
            if shaded
            else ""
        )
        + " dotted red: where the factual world passes a limit; dotted grey: fault onsets."
        " Long runs are drawn from a min/max pyramid at the zoom's resolution (every peak kept).",
    )


def _rows(n: int, gap: float = 0.05) -> list[tuple[float, float]]:
    """y domains of ``n`` stacked subplots, top first."""
    h = (1.0 - gap * (n - 1)) / n
    return [(1.0 - (r + 1) * h - r * gap, 1.0 - r * h - r * gap) for r in range(n)]


def _yname(k: int) -> tuple[str, str]:
    """(trace axis name, layout key) of the ``k``-th y axis (from 1)."""
    return ("y", "yaxis") if k == 1 else (f"y{k}", f"yaxis{k}")


def _crossing(t: np.ndarray, y: np.ndarray, limit: float) -> float | None:
    """The first time ``y`` passes ``limit`` (upwards or downwards; None: it stays on its
    starting side)."""
    side = np.sign(y - limit)
    start = side[np.flatnonzero(np.isfinite(side) & (side != 0))[:1]]
    if start.size == 0:
        return None
    other = np.flatnonzero(side == -start[0])
    return float(t[other[0]]) if other.size else None


#: the most shaded spans one panel draws (a sector crossed more often is not shaded)
MAX_SPANS = 1000


def _sector_spans(res: Any, panel: Any, t: np.ndarray) -> list[tuple[float, float]]:
    """[start, end] times where the factual world's channel lies in the panel's angular
    sector (``ComparisonPanel.sector``), at most :data:`MAX_SPANS` of them."""
    if panel.sector is None:
        return []
    name, centre, half = panel.sector
    th = np.asarray(res.channel(name, 0), dtype=float)
    inside = np.abs((th - centre + np.pi) % (2 * np.pi) - np.pi) <= half
    change = np.flatnonzero(np.diff(inside.astype(np.int8))) + 1
    starts = np.concatenate([[0] if inside[0] else [], change[inside[change]]]).astype(int)
    ends = np.concatenate([change[~inside[change]], [inside.size] if inside[-1] else []])
    ends = ends.astype(int)
    if starts.size > MAX_SPANS:
        return []
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(starts, ends, strict=True)]


def _trajectory_figure(page: _Page, ex: Any) -> tuple[dict[str, Any], int]:
    res = ex.result
    t = np.asarray(res.time, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    t0 = float(t[0])
    panels = ex.symptom_set.panels(ex.settings, ex.symptoms)
    shown = [b for b in ex.branches if not b.negative_control and res.recorded(b.name)]
    meas = f"{res.plant.controlled}_meas"
    fact = res.worlds[0]
    onsets = [(f.id, f.start) for f in fact.faults if f.magnitude != 0.0]
    ys: dict[tuple[int, str], np.ndarray] = {}
    marks = [s for _, s in onsets]
    crossings: list[tuple[int, float, str]] = []
    for r, p in enumerate(panels):
        for b in shown:
            w = res.index(b.name)
            if p.channel == "error":
                y = res.channel("ref", w) - res.channel(meas, w)
            else:
                y = res.channel(p.channel, w) - p.offset
            ys[(r, b.name)] = np.asarray(y, dtype=float)
        yf = ys[(r, shown[0].name)]
        marks.append(t0 + dt * float(np.nanargmax(yf)))
        for value, label in p.lines:
            tc = _crossing(t, yf, value)
            if tc is not None:
                crossings.append((r, tc, label))
                marks.append(tc)
    layout: dict[str, Any] = {
        "margin": {"l": 70, "r": 20, "t": 30, "b": 50},
        "hovermode": "closest",
        "dragmode": "zoom",
        "legend": {"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0},
        "xaxis": {
            "title": {"text": "time [s]"},
            "anchor": _yname(len(panels))[0],
            "range": [t0, float(t[-1])],  # the run (a double-click comes back to it)
        },
        "shapes": [],
        "annotations": [],
    }
    traces = []
    for r, (p, dom) in enumerate(zip(panels, _rows(len(panels)), strict=True)):
        yn, key = _yname(r + 1)
        layout[key] = {"domain": list(dom), "anchor": "x", "title": {"text": p.ylabel}}
        for k, b in enumerate(shown):
            idx = page.add_series(ys[(r, b.name)], t0, dt, marks)
            traces.append(
                {
                    "series": idx,
                    "name": b.name,
                    "panel": p.ylabel,
                    "style": {
                        "type": "scatter",
                        "mode": "lines",
                        "name": b.name,
                        "legendgroup": b.name,
                        "showlegend": r == 0,
                        "xaxis": "x",
                        "yaxis": yn,
                        "line": {"width": 1.8 if k == 0 else 1.1, "color": PALETTE[k % 10]},
                        "opacity": 1.0 if k == 0 else 0.85,
                    },
                }
            )
        for x0, x1 in _sector_spans(res, p, t):
            layout["shapes"].append(
                {
                    "type": "rect",
                    "xref": "x",
                    "x0": x0,
                    "x1": x1,
                    "yref": f"{yn} domain",
                    "y0": 0,
                    "y1": 1,
                    "fillcolor": "rgba(255,0,0,0.12)",
                    "line": {"width": 0},
                    "layer": "below",
                }
            )
        for value, label in p.lines:
            layout["shapes"].append(
                {
                    "type": "line",
                    "xref": "paper",
                    "x0": 0,
                    "x1": 1,
                    "yref": yn,
                    "y0": value,
                    "y1": value,
                    "line": {"color": "red", "dash": "dash", "width": 1},
                }
            )
            layout["annotations"].append(
                {
                    "xref": "paper",
                    "x": 1,
                    "yref": yn,
                    "y": value,
                    "text": label,
                    "showarrow": False,
                    "xanchor": "right",
                    "yanchor": "bottom",
                    "font": {"color": "red", "size": 10},
                }
            )
    for r, tc, label in crossings:
        yn = _yname(r + 1)[0]
        layout["shapes"].append(
            {
                "type": "line",
                "xref": "x",
                "x0": tc,
                "x1": tc,
                "yref": f"{yn} domain",
                "y0": 0,
                "y1": 1,
                "line": {"color": "red", "dash": "dot", "width": 1},
            }
        )
        layout["annotations"].append(
            {
                "xref": "x",
                "x": tc,
                "yref": f"{yn} domain",
                "y": 0.02,
                "text": f"factual passes {label} at {tc:.4g} s",
                "showarrow": False,
                "xanchor": "left" if tc < 0.5 * (t0 + float(t[-1])) else "right",
                "font": {"color": "red", "size": 10},
            }
        )
    at: dict[float, list[str]] = {}
    for fid, start in onsets:  # faults with one onset share a line and a label
        at.setdefault(start, []).append(fid)
    for start, fids in at.items():
        layout["shapes"].append(
            {
                "type": "line",
                "xref": "x",
                "x0": start,
                "x1": start,
                "yref": "paper",
                "y0": 0,
                "y1": 1,
                "line": {"color": "#555", "dash": "dot", "width": 1},
            }
        )
        layout["annotations"].append(
            {
                "xref": "x",
                "x": start,
                "yref": "paper",
                "y": 1,
                "text": f"{', '.join(fids)} onset {start:g} s",
                "showarrow": False,
                "xanchor": "left",
                "yanchor": "top",
                "font": {"color": "#555", "size": 10},
            }
        )
    fig = {"id": "fig-trajectories", "kind": "series", "traces": traces, "layout": layout}
    return fig, 230 * len(panels) + 80


# ---------------------------------------------------------------------------------------------
# explain --log, abduce


def _log_explanation_page(page: _Page, lx: Any, case: Any) -> None:
    page.kind = "log_explanation"
    page.result = lx.to_dict()
    _explanation_page(page, lx.explanation, case, verdicts=lx.verdicts)
    page.title = f"{lx.explanation.scenario}: counterfactual fault removal over an estimate"
    page.subtitle += f"; {lx.samples} posterior samples per verdict probability"
    _estimate_sections(page, lx.estimate)


def _estimate_page(page: _Page, est: Any, case: Any) -> None:
    page.kind = "estimate"
    name = case.name if case is not None else est.template.name
    page.title = f"{name}: the factual plant estimated from a log"
    page.subtitle = "adequate fit" if est.adequate else "the model does NOT explain the log"
    page.result = est.to_dict()
    if case is not None:
        _case_from(page, name, case)
    else:
        _case_section(page, name, est.plant, est.template)
    _estimate_sections(page, est)


def _estimate_sections(
    page: _Page,
    est: Any,
    title: str = "Estimate from the log",
    figure_title: str = "Estimate: hidden temperatures, fit and residuals",
) -> None:
    from counterfault.report.abduction import _g

    blocks = page.section("estimate", title)
    fit = ", ".join(f"{k} {v:.3g}" for k, v in est.fit.items())
    blocks.append(
        {
            "kind": "kv",
            "id": "estimate-facts",
            "rows": [
                ("fit (normalised RMS residual)", fit),
                (
                    "adequate",
                    f"{'yes' if est.adequate else 'NO'} (at most {est.adequacy_limit:g})",
                ),
                ("bin width", f"{est.bin_width:g} s"),
                ("fit time", f"{est.seconds:.2f} s, {est.nfev} model evaluations"),
            ],
        }
    )
    if not est.adequate:
        blocks.append({"kind": "text", "cls": "note", "text": est.inadequacy()})
    rows = []
    for name, p in est.parameters.items():
        rel = f"{100 * p.sd / abs(p.estimate):.2g}" if p.estimate else "-"
        rows.append([name, _g(p.estimate), _g(p.sd), rel, p.determined_by])
    page.table(
        blocks,
        "estimate-parameters",
        ["parameter", "estimate", "sd", "sd [%]", "determined by"],
        rows,
        caption="effective values of the factual plant (SI)",
    )
    rows = []
    for fid, f in est.faults.items():
        rows.append(
            [
                fid,
                _g(f.magnitude),
                _g(f.sd),
                "active" if f.active else "inactive",
                f.determined_by,
                _g(f.effective),
                _g(f.healthy),
            ]
        )
    page.table(
        blocks,
        "estimate-faults",
        ["fault", "magnitude", "sd", "state", "determined by", "effective", "healthy"],
        rows,
        caption="candidate faults: magnitude = effective against healthy value",
    )
    if est.notes:
        blocks.append({"kind": "lines", "id": "estimate-notes", "items": list(est.notes)})
    t = np.asarray(est.hidden_t, dtype=float) + 0.5 * est.bin_width
    if t.size < 2:
        return
    step = np.diff(t)
    if not np.allclose(step, step[0], rtol=1e-6, atol=0):  # pragma: no cover - bins are even
        blocks.append({"kind": "text", "cls": "note", "text": "uneven bins: no figure"})
        return
    dt, t0 = float(step[0]), float(t[0])
    rows_spec: list[tuple[str, list[tuple[str, np.ndarray, dict[str, Any]]]]] = []
    band = []
    for name, colour in (("T_w", "#d62728"), ("T_h", "#ff7f0e")):
        arr = est.hidden.get(name)
        if arr is None:
            continue
        a = np.asarray(arr, dtype=float) - 273.15
        band.append((f"{name} 2.5 %", a[0], {"line": {"width": 0, "color": colour}}))
        band.append(
            (
                f"{name} 97.5 %",
                a[2],
                {
                    "line": {"width": 0, "color": colour},
                    "fill": "tonexty",
                    "fillcolor": _rgba(colour, 0.25),
                },
            )
        )
        band.append((f"{name} estimate", a[1], {"line": {"width": 1.5, "color": colour}}))
    if band:
        rows_spec.append(("temperature [degC]", band))
    units = {"u": "V", "i": "A", "T_h": "K"}

    for c, (m, model) in est.series.items():
        unit = units.get(c, "")
        rows_spec.append(
            (
                f"{c} [{unit}]",
                [
                    (
                        f"{c} measured (bin mean)",
                        np.asarray(m, float),
                        _bin_style("#888", len(m)),
                    ),
                    (f"{c} model", np.asarray(model, float), {"line": {"color": "#1f77b4"}}),
                ],
            )
        )
    for c, (m, model) in est.series.items():
        unit = units.get(c, "")
        rows_spec.append(
            (
                f"{c} residual [{unit}]",
                [
                    (
                        f"{c} residual",
                        np.asarray(m, float) - np.asarray(model, float),
                        _bin_style("#1f77b4", len(m)),
                    )
                ],
            )
        )
    layout: dict[str, Any] = {
        "margin": {"l": 80, "r": 20, "t": 30, "b": 50},
        "hovermode": "closest",
        "legend": {"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0},
        "xaxis": {
            "title": {"text": "time [s]"},
            "anchor": _yname(len(rows_spec))[0],
            "range": [t0, float(t[-1])],
        },
        "shapes": [],
    }
    traces = []
    for r, ((label, lines), dom) in enumerate(zip(rows_spec, _rows(len(rows_spec)), strict=True)):
        yn, key = _yname(r + 1)
        layout[key] = {"domain": list(dom), "anchor": "x", "title": {"text": label}}
        if "residual" in label:
            layout["shapes"].append(
                {
                    "type": "line",
                    "xref": "paper",
                    "x0": 0,
                    "x1": 1,
                    "yref": yn,
                    "y0": 0,
                    "y1": 0,
                    "line": {"color": "#555", "width": 1},
                }
            )
        for name, y, style in lines:
            idx = page.add_series(y, t0, dt)
            traces.append(
                {
                    "series": idx,
                    "name": name,
                    "panel": label,
                    "style": {
                        "type": "scatter",
                        "mode": "lines",
                        "name": name,
                        "xaxis": "x",
                        "yaxis": yn,
                    }
                    | style,
                }
            )
    fig = {"id": "fig-estimate", "kind": "series", "traces": traces, "layout": layout}
    page.figure(
        page.section("estimate-figure", figure_title),
        fig,
        190 * len(rows_spec) + 80,
        "Bin means of the measured channels against the fitted model, their residuals, and the"
        " hidden temperatures with their 95 % band.",
    )


#: the most bins an estimate figure draws as markers (the measured bin means, the residuals);
#: more are drawn as a thin line: each SVG marker is an element, and the 1200 s overheating
#: log's 6 x 1200 markers took 0.7 s of the diagnosis report's 1.4 s of renderer CPU
MARKER_LIMIT = 400


def _bin_style(colour: str, n: int) -> dict[str, Any]:
    """The trace style of ``n`` bin values: markers, or a thin line beyond :data:`MARKER_LIMIT`."""
    if n <= MARKER_LIMIT:
        return {"mode": "markers", "marker": {"size": 3, "color": colour}}
    return {"mode": "lines", "line": {"width": 1, "color": colour}}


def _rgba(hex_colour: str, alpha: float) -> str:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


# ---------------------------------------------------------------------------------------------
# attribute


_ATTRIBUTION_TITLES = {
    "coalitions": "every coalition of candidate faults (the world where those are present)",
    "values": "Shapley and Banzhaf values per score",
    "interactions": "Shapley interaction index of fault pairs",
    "causation": "actual causation per event: but-for, sufficiency, degree of responsibility",
    "removal_times": "points of no return: the latest repair that still prevents the event",
    "over_time": "each fault's share of the score's rise, window by window",
}


def _attribution_page(page: _Page, a: Any, case: Any) -> None:
    from counterfault.report.attribution import cause_lines, display_scores, markdown_tables

    page.kind = "attribution"
    page.title = f"{a.scenario}: attribution over {len(a.faults)} faults"
    page.subtitle = (
        f"{len(a.table.coalitions)} coalition worlds, dt = {a.table.dt:g} s;"
        f" actual causes by the {a.definition} Halpern-Pearl definition"
    )
    page.result = a.to_dict()
    _case_from(page, a.scenario, case, [("candidate faults", ", ".join(a.faults))])
    blocks = page.section("causes", "Actual causes and responsibility")
    blocks.append({"kind": "lines", "id": "cause-lines", "items": cause_lines(a)})
    scs = display_scores(a)
    if scs:
        fig = _attribution_bars(a, scs)
        page.figure(
            page.section("attribution-figure", "Attribution of each score"),
            fig,
            380,
            "Shapley values add up to v(all) - v(none); Banzhaf values need not.",
        )
    blocks = page.section("attribution-tables", "Tables")
    for what, head, rows in markdown_tables(a):
        blocks.append({"kind": "text", "cls": "", "text": _ATTRIBUTION_TITLES[what]})
        page.table(blocks, f"attr-{what}", head, rows)
    if a.over_time is not None:
        page.figure(
            page.section("windows-figure", "Responsibility over time"),
            _windows_figure(a),
            560,
            "Top: each fault's share of the window's increment; bottom: accrued above the"
            " healthy world; dashed: the latest repair time that still prevents the event.",
        )


def _attribution_bars(a: Any, scs: list[str]) -> dict[str, Any]:
    n = len(scs)
    gap = 0.06
    w = (1.0 - gap * (n - 1)) / n
    layout: dict[str, Any] = {
        "margin": {"l": 60, "r": 20, "t": 40, "b": 40},
        "barmode": "group",
        "legend": {"orientation": "h", "y": 1.08, "x": 0},
        "annotations": [],
    }
    data = []
    for k, s in enumerate(scs):
        xn, xkey = ("x", "xaxis") if k == 0 else (f"x{k + 1}", f"xaxis{k + 1}")
        yn, ykey = _yname(k + 1)
        layout[xkey] = {"domain": [k * (w + gap), k * (w + gap) + w], "anchor": yn}
        layout[ykey] = {"anchor": xn, "title": {"text": a.short.get(s, s)}, "zeroline": True}
        for j, (name, vals) in enumerate((("Shapley", a.shapley), ("Banzhaf", a.banzhaf))):
            data.append(
                {
                    "type": "bar",
                    "name": name,
                    "meta": s,  # the score (a test reads it back)
                    "hovertemplate": f"{name}: %{{y:.4g}}<extra>%{{x}}</extra>",
                    "legendgroup": name,
                    "showlegend": k == 0,
                    "x": list(a.faults),
                    "y": [vals[s][f] for f in a.faults],
                    "xaxis": xn,
                    "yaxis": yn,
                    "marker": {"color": ("#1f77b4", "#ff7f0e")[j]},
                }
            )
    return {"id": "fig-attribution", "kind": "plain", "data": data, "layout": layout}


def _windows_figure(a: Any) -> dict[str, Any]:
    ot = a.over_time
    edges = np.asarray(ot.edges, dtype=float)
    mid = (edges[:-1] + edges[1:]) / 2
    width = np.diff(edges) * 0.8
    cum = ot.cumulative()
    data = []
    for i, f in enumerate(ot.faults):
        c = PALETTE[(i + 1) % 10]
        data.append(
            {
                "type": "bar",
                "name": f"{f} share",
                "legendgroup": f,
                "x": mid.tolist(),
                "y": [s[f] for s in ot.shares],
                "width": width.tolist(),
                "marker": {"color": c},
                "xaxis": "x",
                "yaxis": "y",
            }
        )
        data.append(
            {
                "type": "scatter",
                "mode": "lines",
                "name": f"{f} accrued",
                "legendgroup": f,
                "line": {"shape": "hv", "color": c},
                "x": edges.tolist(),
                "y": [0.0, *cum[:, i].tolist()],
                "xaxis": "x",
                "yaxis": "y2",
            }
        )
    shapes = []
    annotations = []
    for (f, ev), rt in (a.removal_times or {}).items():
        shapes.append(
            {
                "type": "line",
                "xref": "x",
                "x0": rt.latest_s,
                "x1": rt.latest_s,
                "yref": "paper",
                "y0": 0,
                "y1": 1,
                "line": {"dash": "dash", "width": 1, "color": "#555"},
            }
        )
        annotations.append(
            {
                "xref": "x",
                "x": rt.latest_s,
                "yref": "paper",
                "y": 1,
                "text": f"{f}: repair by {rt.latest_s:.0f} s prevents {ev.replace('_', ' ')}",
                "showarrow": False,
                "xanchor": "right",
                "font": {"size": 10},
            }
        )
    (d1, d0) = _rows(2)
    layout = {
        "margin": {"l": 80, "r": 20, "t": 30, "b": 50},
        "barmode": "relative",
        "xaxis": {"title": {"text": "time [s]"}, "anchor": "y2"},
        "yaxis": {"domain": list(d1), "anchor": "x", "title": {"text": f"share of {ot.score}"}},
        "yaxis2": {"domain": list(d0), "anchor": "x", "title": {"text": "accrued"}},
        "shapes": shapes,
        "annotations": annotations,
    }
    return {"id": "fig-windows", "kind": "plain", "data": data, "layout": layout}


# ---------------------------------------------------------------------------------------------
# robustness


def _cell(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return "-"
        return f"{v:.4g}"
    if v is None:
        return "-"
    return str(v)


def _study_page(page: _Page, res: Any, case: Any) -> None:
    page.kind = "study"
    page.title = f"{res.scenario}: robustness study ({res.mode})"
    page.subtitle = (
        f"{res.runs} runs, parameters drawn within +-{res.spread:.0%} of nominal,"
        f" root seed {res.seed}"
    )
    page.result = res.to_dict()
    _case_from(page, res.scenario, case, [("drawn parameters", ", ".join(res.parameters))])
    blocks = page.section("success", "Success rate")
    lo, hi = res.ci95
    blocks.append(
        {
            "kind": "text",
            "cls": "big",
            "text": f"{res.succeeded}/{res.runs} runs succeed = {res.success_rate:.1%}"
            f" (95 % Wilson interval {lo:.1%} - {hi:.1%})",
        }
    )
    rows = []
    for c in res.criteria:
        d = res.criterion(c)
        a, b = d["ci95"]
        rows.append(
            [
                c.key,
                c.text,
                f"{d['succeeded']}/{res.runs}",
                f"{d['success_rate']:.1%}",
                f"{a:.1%} - {b:.1%}",
            ]
        )
    page.table(
        blocks,
        "study-criteria",
        ["criterion", "what", "runs", "rate", "95 % interval"],
        rows,
    )
    blocks.append({"kind": "lines", "id": "study-lines", "items": res.lines()})
    if res.mode == "abduction":
        cal = res.calibration()
        page.table(
            blocks,
            "study-calibration",
            ["measure", "value"],
            [
                [k, _cell(v if not isinstance(v, list) else f"{v[0]:.3g} - {v[1]:.3g}")]
                for k, v in cal.items()
            ],
            caption="how honest the verdict probabilities are",
        )
    fig = _study_figure(res, case)
    if fig is not None:
        page.figure(
            page.section("study-figure", "Distributions over the runs"),
            fig,
            360,
            "The factual world's headline score and its drop under each removal, over the runs.",
        )
    if res.mode == "abduction":
        cfig = _calibration_figure(res)
        if cfig is not None:
            page.figure(
                page.section("calibration-figure", "Calibration of the verdict probabilities"),
                cfig,
                360,
                "Share of runs where the verdict truly holds, per bin of its probability over"
                " the estimate (a calibrated estimate lies on the diagonal).",
            )
    blocks = page.section("runs", "Runs")
    t = res.table
    head = [str(c) for c in t.columns]
    body = [[_cell(v) for v in row] for row in t.itertuples(index=False, name=None)]
    page.table(blocks, "study-runs", head, body, [str(r) for r in t["run"]])


def _study_figure(res: Any, case: Any) -> dict[str, Any] | None:
    t = res.table
    if case is None:
        return None
    sym = case.plant.symptoms
    spec = sym.study_figure(case.settings, sym.scored_events(case.symptoms))
    cols = [f"{spec.score}[factual]"] + [c for c in t.columns if c.startswith(f"{spec.drop}[")]
    cols = [c for c in cols if c in t.columns]
    if not cols:
        return None
    n = len(cols)
    gap = 0.06
    w = (1.0 - gap * (n - 1)) / n
    data, shapes = [], []
    layout: dict[str, Any] = {
        "margin": {"l": 60, "r": 20, "t": 30, "b": 60},
        "showlegend": False,
        "bargap": 0.05,
    }
    for k, c in enumerate(cols):
        v = t[c].to_numpy(float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            continue
        counts, edges = np.histogram(v, bins=20)
        xn, xkey = ("x", "xaxis") if k == 0 else (f"x{k + 1}", f"xaxis{k + 1}")
        yn, ykey = _yname(k + 1)
        label = spec.score_label if k == 0 else spec.drop_label.format(c[len(spec.drop) + 1 : -1])
        layout[xkey] = {
            "domain": [k * (w + gap), k * (w + gap) + w],
            "anchor": yn,
            "title": {"text": label},
        }
        layout[ykey] = {"anchor": xn, "title": {"text": "runs" if k == 0 else ""}}
        data.append(
            {
                "type": "bar",
                "name": c,
                "x": ((edges[:-1] + edges[1:]) / 2).tolist(),
                "y": counts.tolist(),
                "width": np.diff(edges).tolist(),
                "xaxis": xn,
                "yaxis": yn,
                "marker": {"color": "#6fa8dc" if k == 0 else "#93c47d"},
            }
        )
        line = spec.limit if k == 0 else spec.drop_line
        if line is not None:
            shapes.append(
                {
                    "type": "line",
                    "xref": xn,
                    "x0": line[0],
                    "x1": line[0],
                    "yref": f"{yn} domain",
                    "y0": 0,
                    "y1": 1,
                    "line": {"color": "red" if k == 0 else "orange", "dash": "dash"},
                }
            )
    layout["shapes"] = shapes
    return {"id": "fig-study", "kind": "plain", "data": data, "layout": layout}


def _calibration_figure(res: Any) -> dict[str, Any] | None:
    t = res.table[res.table["status"] == "ok"]
    edges = np.linspace(0.0, 1.0, 11)
    data = [
        {
            "type": "scatter",
            "mode": "lines",
            "name": "calibrated",
            "x": [0, 1],
            "y": [0, 1],
            "line": {"dash": "dot", "color": "#888"},
        }
    ]
    for c in res.criteria:
        pc, tc = f"probability[{c.key}]", f"truth[{c.key}]"
        if pc not in t.columns or tc not in t.columns or len(t) == 0:
            continue
        p = t[pc].to_numpy(float)
        tr = t[tc].to_numpy(bool)
        k = np.clip(np.digitize(p, edges) - 1, 0, 9)
        xs, ys, ns = [], [], []
        for b in range(10):
            m = k == b
            if m.any():
                xs.append(float(p[m].mean()))
                ys.append(float(tr[m].mean()))
                ns.append(int(m.sum()))
        data.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": c.key,
                "x": xs,
                "y": ys,
                "text": [f"{n} verdicts" for n in ns],
            }
        )
    if len(data) == 1:
        return None
    layout = {
        "margin": {"l": 60, "r": 20, "t": 30, "b": 50},
        "xaxis": {"title": {"text": "verdict probability over the estimate"}, "range": [0, 1]},
        "yaxis": {"title": {"text": "share where the verdict truly holds"}, "range": [0, 1]},
    }
    return {"id": "fig-calibration", "kind": "plain", "data": data, "layout": layout}


# ---------------------------------------------------------------------------------------------
# diagnose


def _diagnosis_page(page: _Page, d: Any, case: Any) -> None:
    from counterfault.report import diagnosis as rd

    page.kind = "diagnosis"
    page.title = f"{d.scenario}: diagnosis of {d.plant} from a log"
    page.subtitle = (
        f"{len(d.hypotheses)} hypotheses (fault sets up to {d.priors.get('max_faults')}),"
        f" the {d.method} estimator, {d.seconds:.1f} s"
    )
    page.result = d.to_dict()
    extra = [
        ("candidate faults", ", ".join(d.priors.get("candidates", [])) or "-"),
        ("prior probability of each fault", f"{d.priors.get('fault_prior_probability'):g}"),
        ("estimator", d.method),
    ]
    if case is None:
        _case_section(page, d.scenario, extra=extra)
    else:  # the protocol only: its factual faults are not the diagnosis' candidates
        o = case.options
        _case_section(page, d.scenario, case.plant, None, o.duration, o.dt, extra=extra)
    blocks = page.section("answer", "The answer")
    blocks.append(
        {
            "kind": "verdicts",
            "id": "diagnosis-answer",
            "items": [
                {
                    "cls": "diag-" + rd.answer_class(d),
                    "fault": "+".join(d.map) if d.map else "",
                    "symptom": "",
                    "text": d.verdict(),
                }
            ],
        }
    )
    blocks.append({"kind": "kv", "id": "diagnosis-detection", "rows": rd.detection_rows(d)})
    blocks = page.section("hypotheses", "Hypotheses")
    head, rows = rd.hypotheses_table(d)
    page.table(
        blocks,
        "diagnosis-hypotheses",
        head,
        rows,
        [h.label for h in d.hypotheses],
        "most probable first; sizes in the fault's unit (SI); log evidence: BIC, see"
        " docs/diagnosis.md",
    )
    blocks = page.section("marginals", "Probability of each fault")
    page.table(blocks, "diagnosis-marginals", ["fault", "P(active | log)"], rd.marginal_rows(d))
    if d.marginals:
        page.figure(
            blocks,
            _marginals_figure(d),
            300,
            "P(fault active | log): the posterior mass of the hypotheses that hold the fault.",
        )
    blocks = page.section("credible", "Credible set")
    page.table(
        blocks,
        "diagnosis-credible",
        ["hypothesis", "posterior", "cumulative"],
        rd.credible_rows(d),
        caption="the fewest hypotheses that hold 95 % of the posterior",
    )
    blocks = page.section("isolability", "What the sensors cannot tell apart")
    blocks.append(
        {"kind": "lines", "id": "diagnosis-isolability", "items": rd.isolability_lines(d)}
    )
    head, rows = rd.isolability_table(d)
    if rows:
        page.table(
            blocks,
            "diagnosis-isolability-matrix",
            head,
            rows,
            caption=d.isolability.get("convention") or None,
        )
    if d.notes:
        blocks = page.section("notes", "Notes")
        blocks.append({"kind": "lines", "id": "diagnosis-notes", "items": list(d.notes)})
    top = d.hypotheses[0] if d.hypotheses else None
    est = d.estimates.get(top.label) if top is not None else None
    if est is None:
        return
    if d.explained:
        what = f"the most probable hypothesis, {top.label}"
    else:
        what = f"the most probable hypothesis, {top.label}, which does NOT explain the log"
    _estimate_sections(
        page,
        est,
        title=f"Fit of {what}",
        figure_title=f"Measured channels against the fit of {top.label}",
    )


def _mixed_page(page: _Page, mx: Any, case: Any) -> None:
    """``explain --log --candidates auto``: the verdicts mixed over the diagnosis first (after
    the case), then the diagnosis they are mixed over, as its own report shows it."""
    from counterfault.display.text import fmt_number

    _diagnosis_page(page, mx.diagnosis, case)
    d = mx.diagnosis
    page.kind = "mixed"
    page.title = f"{d.scenario}: verdicts over the diagnosis of a log"
    page.result = mx.to_dict()
    items = []
    for v in mx.verdicts:
        p = float(v.probability)
        cls = "necessary" if p >= 0.5 else "neither"
        if 0.05 < p < 0.95:
            cls += " fragile"
        items.append(
            {"cls": cls, "fault": "+".join(v.removed), "symptom": v.symptom, "text": v.text}
        )
    weights = ", ".join(f"{h} {w:.3f}" for h, w in mx.weights.items())
    blocks: list[dict[str, Any]] = []
    blocks.append({"kind": "verdicts", "id": "mixed-verdicts", "items": items})
    blocks.append(
        {
            "kind": "text",
            "cls": "note",
            "text": "P(removing the faults prevents the event | log) ="
            " sum over the hypotheses of P(hypothesis | log) P(verdict | hypothesis); weights:"
            f" {weights}; posterior left out: {mx.left_out:.3f}. Green: necessary with"
            " P >= 0.5; red: between 0.05 and 0.95 (not settled by the log)",
        }
    )
    head = ["removed", "symptom", "P over the diagnosis"] + list(mx.weights)
    rows = []
    for v in mx.verdicts:
        per = [
            fmt_number(v.per_hypothesis[h][1]) if h in v.per_hypothesis else "-" for h in mx.weights
        ]
        rows.append(["+".join(v.removed), v.symptom, fmt_number(v.probability)] + per)
    page.table(
        blocks,
        "mixed-table",
        head,
        rows,
        caption="each hypothesis' column: P(verdict | hypothesis) from its own estimate",
    )
    section = {"id": "verdicts", "title": "Verdicts over the diagnosis", "blocks": blocks}
    page.sections.insert(1, section)


def _marginals_figure(d: Any) -> dict[str, Any]:
    faults = list(d.marginals)
    shown = set(d.map or ())
    data = [
        {
            "type": "bar",
            "name": "P(active | log)",
            "x": faults,
            "y": [float(d.marginals[f]) for f in faults],
            "marker": {"color": ["#c62828" if f in shown else "#6fa8dc" for f in faults]},
            "hovertemplate": "%{x}: %{y:.3g}<extra></extra>",
        }
    ]
    layout = {
        "margin": {"l": 60, "r": 20, "t": 20, "b": 40},
        "showlegend": False,
        "yaxis": {"title": {"text": "P(active | log)"}, "range": [0, 1.05]},
    }
    return {"id": "fig-marginals", "kind": "plain", "data": data, "layout": layout}
