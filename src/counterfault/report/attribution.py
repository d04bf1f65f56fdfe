"""Rendering an attribution: terminal tables (80 columns), Markdown, CSV, JSON and figures."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from counterfault.display.text import fmt_degree, fmt_number
from counterfault.report.tables import to_json

if TYPE_CHECKING:  # pragma: no cover
    from rich.table import Table

    from counterfault.attribution.analysis import Attribution

#: coalitions listed in the terminal at most (all of them go to the CSV and JSON)
MAX_TERMINAL_ROWS = 32
MAX_TERMINAL_PAIRS = 10


def display_scores(a: Attribution) -> list[str]:
    """The scores shown in tables and figures (the plant's symptom set chooses them)."""
    return [s for s in a.shown_scores if s in a.shapley]


def _short(a: Attribution, score: str) -> str:
    return a.short.get(score, score)


def _ev_short(a: Attribution, event: str) -> str:
    return a.event_short.get(event, event)


_num = fmt_number
_deg = fmt_degree


def _set(fs) -> str:
    return "{" + ", ".join(fs) + "}"


def _ordered(a: Attribution, s) -> list[str]:
    return [f for f in a.faults if f in s]


def coalition_rows(a: Attribution) -> list[dict[str, Any]]:
    rows = []
    for c in a.table.coalitions:
        row: dict[str, Any] = {"present": "+".join(_ordered(a, c.present)) or "none"}
        row.update(c.scores)
        row.update({f"event_{k}": v for k, v in c.events.items()})
        rows.append(row)
    return rows


def value_rows(a: Attribution) -> list[dict[str, Any]]:
    """Long format: one row per (score, fault) with Shapley and Banzhaf values."""
    return [
        {
            "score": s,
            "fault": f,
            "shapley": a.shapley[s][f],
            "banzhaf": a.banzhaf[s][f],
            "v_all": a.table[a.faults].scores[s],
            "v_none": a.table[()].scores[s],
        }
        for s in a.shapley
        for f in a.faults
    ]


def interaction_rows(a: Attribution) -> list[dict[str, Any]]:
    return [
        {"score": s, "pair": f"{i}+{j}", "interaction": v}
        for s, pairs in a.interactions.items()
        for (i, j), v in pairs.items()
    ]


def causation_rows(a: Attribution) -> list[dict[str, Any]]:
    rows = []
    for ev, c in a.causation.items():
        for f in a.faults:
            causes = [x for x in c.causes if f in x.faults]
            rows.append(
                {
                    "event": ev,
                    "fault": f,
                    "happened": c.happened,
                    "but_for_necessary": c.but_for[f],
                    "sufficient": c.sufficient[f],
                    "responsibility": c.responsibility[f],
                    "part_of_causes": "; ".join("+".join(_ordered(a, x.faults)) for x in causes),
                    "definition": c.definition,
                }
            )
    return rows


def cause_rows(a: Attribution) -> list[dict[str, Any]]:
    return [
        {
            "event": ev,
            "cause": "+".join(_ordered(a, x.faults)),
            "witness": "+".join(_ordered(a, x.witness)),
            "size_k": x.size,
            "definition": c.definition,
        }
        for ev, c in a.causation.items()
        for x in c.causes
    ]


def cause_lines(a: Attribution) -> list[str]:
    """One sentence per event: its actual causes and the degrees of responsibility."""
    names = {"modified": "modified HP", "updated": "updated HP", "original": "original HP"}
    out = []
    for ev, c in a.causation.items():
        words = a.event_words.get(ev, ev.replace("_", " "))
        if not c.happened:
            out.append(f"no {words.removeprefix('the ')} with every candidate present: no cause")
            continue
        if not c.causes:
            out.append(
                f"{words}: no actual cause among the candidates (the event happens even with"
                " none of them present)"
            )
            continue
        cs = []
        for x in c.causes:
            txt = " and ".join(_ordered(a, x.faults))
            if x.witness:
                txt += f" (witness: {', '.join(_ordered(a, x.witness))} removed)"
            cs.append(txt)
        shown = cs[:6] + ([f"... {len(cs) - 6} more"] if len(cs) > 6 else [])
        resp = ", ".join(f"{f} {_deg(c.responsibility[f])}" for f in a.faults)
        out.append(
            f"actual causes of {words} ({names[c.definition]}): {'; '.join(shown)}."
            f" Responsibility: {resp}"
        )
    return out


def rich_tables(a: Attribution) -> list[Table]:
    """The terminal view: coalitions, values, interactions, causation (and windows)."""
    from rich import box
    from rich.table import Table as _Table

    def Table(*args, **kw):  # noqa: N802  (a table at least as wide as its title)
        kw.setdefault("min_width", min(80, len(kw.get("title") or "") + 2))
        return _Table(*args, **kw)

    scs = display_scores(a)
    evs = a.table.event_names
    tables = []
    n = len(a.table.coalitions)
    t = Table(
        title=f"{a.scenario}: {n} coalition worlds (dt = {a.table.dt:g} s)",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        caption=(
            f"first {MAX_TERMINAL_ROWS} of {n}; all in coalitions.csv and --json"
            if n > MAX_TERMINAL_ROWS
            else None
        ),
    )
    t.add_column("present", no_wrap=True, max_width=30)
    for s in scs:
        t.add_column(_short(a, s), justify="right", no_wrap=True)
    for e in evs:
        t.add_column(_ev_short(a, e), no_wrap=True)
    for c in a.table.coalitions[:MAX_TERMINAL_ROWS]:
        name = "+".join(_ordered(a, c.present)) or "none"
        cells = [name] + [_num(c.scores[s]) for s in scs]
        cells += ["yes" if c.events[e] else "no" for e in evs]
        t.add_row(*cells)
    tables.append(t)

    main = scs[: 3 if len(scs) > 3 else len(scs)]
    t = Table(
        title="attribution of each score: Shapley (Sh) and Banzhaf (Bz)",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        caption="Shapley values add up to v(all) - v(none)",
    )
    t.add_column("fault", no_wrap=True)
    for s in main:
        t.add_column(f"Sh {_short(a, s)}", justify="right", no_wrap=True)
        t.add_column(f"Bz {_short(a, s)}", justify="right", no_wrap=True)
    for f in a.faults:
        cells = [f]
        for s in main:
            cells += [_num(a.shapley[s][f]), _num(a.banzhaf[s][f])]
        t.add_row(*cells)
    cells = ["all-none"]
    for s in main:
        cells += [_num(a.table[a.faults].scores[s] - a.table[()].scores[s]), ""]
    t.add_row(*cells, style="dim")
    tables.append(t)

    if len(a.faults) >= 2:
        pairs = list(a.interactions[main[0]])
        pairs.sort(key=lambda p: -abs(a.interactions[main[0]][p]))
        shown = pairs[:MAX_TERMINAL_PAIRS]
        t = Table(
            title="Shapley interaction index of fault pairs",
            box=box.SIMPLE_HEAD,
            pad_edge=False,
            caption=(
                f"{len(shown)} of {len(pairs)} pairs (largest |I| on {main[0]})"
                if len(pairs) > len(shown)
                else None
            ),
        )
        t.add_column("pair", no_wrap=True)
        for s in main:
            t.add_column(f"I {_short(a, s)}", justify="right", no_wrap=True)
        for p in shown:
            t.add_row(f"{p[0]}+{p[1]}", *[_num(a.interactions[s][p]) for s in main])
        tables.append(t)

    t = Table(
        title="actual causation per event",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        caption="but-for: removing it alone prevents the event; sufficient: it alone causes it",
    )
    t.add_column("event", no_wrap=True)
    t.add_column("fault", no_wrap=True)
    t.add_column("but-for", no_wrap=True)
    t.add_column("suffic.", no_wrap=True)
    t.add_column("resp.", justify="right", no_wrap=True)
    for ev, c in a.causation.items():
        for i, f in enumerate(a.faults):
            t.add_row(
                _ev_short(a, ev) if i == 0 else "",
                f,
                "yes" if c.but_for[f] else "no",
                "yes" if c.sufficient[f] else "no",
                _deg(c.responsibility[f]),
            )
    tables.append(t)

    if a.removal_times is not None:
        t = Table(
            title="point of no return: latest repair time that still prevents the event",
            box=box.SIMPLE_HEAD,
            pad_edge=False,
        )
        for col in ("event", "fault", "latest [s]", "fails at [s]", "monotone"):
            t.add_column(col, no_wrap=True, justify="right" if "[s]" in col else "left")
        for (f, ev), rt in a.removal_times.items():
            t.add_row(
                _ev_short(a, ev),
                f,
                f"{rt.latest_s:.2f}",
                f"{rt.failing_s:.2f}",
                "yes" if rt.monotone else "NO",
            )
        if a.removal_times:
            tables.append(t)
    if a.over_time is not None:
        ot = a.over_time
        t = Table(
            title=f"{ot.score} over time: after each window, each fault's share of the rise",
            box=box.SIMPLE_HEAD,
            pad_edge=False,
        )
        t.add_column("window [s]", no_wrap=True)
        t.add_column("after", justify="right", no_wrap=True)
        for f in ot.faults:
            t.add_column(f, justify="right", no_wrap=True)
        for k, s in enumerate(ot.shares):
            t.add_row(
                f"{ot.edges[k]:.0f}-{ot.edges[k + 1]:.0f}",
                _num(ot.levels[k + 1]),
                *[_num(s[f]) for f in ot.faults],
            )
        tot = ot.totals
        t.add_row(
            "total",
            _num(ot.levels[-1] - ot.levels[0]),
            *[_num(tot[f]) for f in ot.faults],
            style="bold",
        )
        tables.append(t)
    return tables


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines + [""]


def markdown_tables(a: Attribution) -> list[tuple[str, list[str], list[list[str]]]]:
    """(what, head, rows) of each table of ``attribution.md``, formatted once here (the HTML
    report shows the same cells); ``what`` is one of coalitions, values, interactions,
    causation, removal_times, over_time."""
    scs = display_scores(a)
    evs = a.table.event_names
    out = [
        (
            "coalitions",
            ["present"] + scs + list(evs),
            [
                ["+".join(_ordered(a, c.present)) or "none"]
                + [_num(c.scores[s]) for s in scs]
                + ["yes" if c.events[e] else "no" for e in evs]
                for c in a.table.coalitions
            ],
        )
    ]
    head = ["fault"] + [f"{k} {s}" for s in scs for k in ("Shapley", "Banzhaf")]
    rows = [[f] + [_num(d[s][f]) for s in scs for d in (a.shapley, a.banzhaf)] for f in a.faults]
    out.append(("values", head, rows))
    if len(a.faults) >= 2:
        out.append(
            (
                "interactions",
                ["pair"] + [f"I {s}" for s in scs],
                [
                    [f"{i}+{j}"] + [_num(a.interactions[s][(i, j)]) for s in scs]
                    for (i, j) in a.interactions[scs[0]]
                ],
            )
        )
    out.append(
        (
            "causation",
            ["event", "fault", "but-for necessary", "sufficient", "responsibility"],
            [
                [
                    ev,
                    f,
                    "yes" if c.but_for[f] else "no",
                    "yes" if c.sufficient[f] else "no",
                    _deg(c.responsibility[f]),
                ]
                for ev, c in a.causation.items()
                for f in a.faults
            ],
        )
    )
    if a.removal_times:
        out.append(
            (
                "removal_times",
                ["event", "fault", "latest preventing repair [s]", "first failing [s]", "monotone"],
                [
                    [ev, f, f"{rt.latest_s:.2f}", f"{rt.failing_s:.2f}", str(rt.monotone)]
                    for (f, ev), rt in a.removal_times.items()
                ],
            )
        )
    if a.over_time is not None:
        ot = a.over_time
        out.append(
            (
                "over_time",
                ["window [s]", f"{ot.score} after"] + list(ot.faults),
                [
                    [f"{ot.edges[k]:.0f}-{ot.edges[k + 1]:.0f}", _num(ot.levels[k + 1])]
                    + [_num(s[f]) for f in ot.faults]
                    for k, s in enumerate(ot.shares)
                ],
            )
        )
    return out


def markdown(a: Attribution) -> str:
    lines = [f"# {a.scenario}: attribution over {len(a.faults)} faults", ""]
    for what, head, rows in markdown_tables(a):
        lines += _md_table(head, rows)
        if what == "causation":
            lines += [f"- {x}" for x in cause_lines(a)] + [""]
    return "\n".join(lines)


def write_all(a: Attribution, out: Path) -> list[Path]:
    """attribution.json, the CSV tables, attribution.md and the figures in ``out``."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    paths = []

    def csv(name: str, rows: list[dict[str, Any]]) -> None:
        p = out / name
        pd.DataFrame(rows).to_csv(p, index=False)
        paths.append(p)

    p = out / "attribution.json"
    p.write_text(to_json(a.to_dict()) + "\n")
    paths.append(p)
    csv("coalitions.csv", coalition_rows(a))
    csv("values.csv", value_rows(a))
    if len(a.faults) >= 2:
        csv("interactions.csv", interaction_rows(a))
    csv("causation.csv", causation_rows(a))
    csv("causes.csv", cause_rows(a))
    if a.removal_times is not None:
        csv(
            "removal_times.csv",
            [{"fault": f, "event": ev, **rt.to_dict()} for (f, ev), rt in a.removal_times.items()],
        )
    if a.over_time is not None:
        csv("over_time.csv", a.over_time.to_rows())
    p = out / "attribution.md"
    p.write_text(markdown(a))
    paths.append(p)
    paths.append(attribution_figure(a, out / "attribution.png"))
    if a.over_time is not None:
        paths.append(time_figure(a, out / "responsibility_over_time.png"))
    return paths


def attribution_figure(a: Attribution, path: Path) -> Path:
    """Stacked bars per score: from v(none) up to v(all), each fault's Shapley and Banzhaf,
    written to ``path`` (the figure itself: ``a.plot()``)."""
    from counterfault.display.plots import attribution_plot, saved

    saved(attribution_plot(a), path)
    return Path(path)


def time_figure(a: Attribution, path: Path) -> Path:
    """Each fault's share per window and accrued over time, with the points of no return,
    written to ``path`` (the figure itself: ``a.plot("time")``)."""
    from counterfault.display.plots import saved, time_plot

    saved(time_plot(a), path)
    return Path(path)


def parse_faults(text: str | None) -> list[str] | None:
    """``"FEF4, FMF1"`` -> ``["FEF4", "FMF1"]`` (None: the active faults)."""
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if not all(parts):
        raise ValueError(f"--faults: an empty fault name in {text!r}; give e.g. FEF4,FMF1")
    return parts


def command(
    scenario: Any,
    *,
    faults: str | None,
    windows: bool,
    as_json: bool,
    out_dir: Path | None,
    dt: float | None,
    definition: str,
    console: Any,
    progress: Any,
    then: Any = None,
) -> dict[str, Any]:
    """The body of ``counterfault attribute``: attribute, print, write (into ``out_dir``, the
    scenario's own folder); returns the JSON object.

    ``progress(label)`` is a context manager yielding a progress callback (the CLI's bar);
    ``then(attribution)``, if given, runs last, after every output written here (the CLI
    keeps the attribution for its HTML report).
    """
    import time

    from counterfault.attribution.analysis import attribute
    from counterfault.attribution.coalitions import AttributionSetup

    setup = AttributionSetup.from_scenario(scenario, dt=dt)
    fs = setup.candidates(parse_faults(faults))
    t0 = time.perf_counter()
    with progress(f"{setup.name}: {2 ** len(fs)} coalition worlds") as cb:
        a = attribute(setup, fs, definition=definition, windows=windows, progress=cb)  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    written = write_all(a, out_dir) if out_dir is not None else []
    if not as_json:
        for t in rich_tables(a):
            console.print(t)
        for line in cause_lines(a):
            console.print(f"  - {line}", highlight=False, markup=False)
        if a.removal_times == {}:
            console.print("  - no actual cause of an event: no point of no return to search")
        console.print(
            f"[dim]{len(a.table.coalitions)} coalition worlds simulated in"
            f" {a.table.wall_seconds:.2f} s; {wall:.2f} s wall in all[/]"
        )
        for p in written:
            console.print(f"  wrote {p}")
    if then is not None:
        then(a)
    return a.to_dict()
