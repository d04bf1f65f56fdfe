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


def _edges(edges) -> list[str]:
    """Window edges [s] with as many digits as it takes to tell them apart (0.2-0.4, not 0-0)."""
    for digits in range(0, 7):
        shown = [f"{e:.{digits}f}" for e in edges]
        if len(set(shown)) == len(shown):
            return shown
    return [f"{e:g}" for e in edges]


def rich_tables(a: Attribution, width: int = 80) -> list[Table]:
    """The terminal view: coalitions, values, interactions, causation (and windows), each
    table in as many blocks as it takes to fit ``width`` columns (its first column repeated):
    no number or header is cut off, at 80 columns as in a pipe."""
    from counterfault.report.tables import fit_tables

    scs = display_scores(a)
    evs = a.table.event_names
    tables: list[Table] = []
    n = len(a.table.coalitions)
    shown = a.table.coalitions[:MAX_TERMINAL_ROWS]
    tables += fit_tables(
        [("present", ["+".join(_ordered(a, c.present)) or "none" for c in shown])],
        [(_short(a, s), "right", [_num(c.scores[s]) for c in shown]) for s in scs]
        + [(_ev_short(a, e), "left", ["yes" if c.events[e] else "no" for c in shown]) for e in evs],
        width,
        f"{a.scenario}: {n} coalition worlds (dt = {a.table.dt:g} s)",
        f"first {MAX_TERMINAL_ROWS} of {n}; all in coalitions.csv and --json"
        if n > MAX_TERMINAL_ROWS
        else None,
    )

    main = scs[: 3 if len(scs) > 3 else len(scs)]
    cols: list[tuple[str, str, list[str]]] = []
    for s in main:
        total = _num(a.table[a.faults].scores[s] - a.table[()].scores[s])
        cols.append(
            (f"Sh {_short(a, s)}", "right", [_num(a.shapley[s][f]) for f in a.faults] + [total])
        )
        cols.append(
            (f"Bz {_short(a, s)}", "right", [_num(a.banzhaf[s][f]) for f in a.faults] + [""])
        )
    tables += fit_tables(
        [("fault", [*a.faults, "all-none"])],
        cols,
        width,
        "attribution of each score: Shapley (Sh) and Banzhaf (Bz)",
        "Shapley values add up to v(all) - v(none)",
        row_styles=[None] * len(a.faults) + ["dim"],
    )

    if len(a.faults) >= 2:
        pairs = list(a.interactions[main[0]])
        pairs.sort(key=lambda p: -abs(a.interactions[main[0]][p]))
        top = pairs[:MAX_TERMINAL_PAIRS]
        tables += fit_tables(
            [("pair", [f"{p[0]}+{p[1]}" for p in top])],
            [
                (f"I {_short(a, s)}", "right", [_num(a.interactions[s][p]) for p in top])
                for s in main
            ],
            width,
            "Shapley interaction index of fault pairs",
            f"{len(top)} of {len(pairs)} pairs (largest |I| on {main[0]})"
            if len(pairs) > len(top)
            else None,
        )

    rows = [(ev, i, f, c) for ev, c in a.causation.items() for i, f in enumerate(a.faults)]
    tables += fit_tables(
        [("event", [_ev_short(a, ev) if i == 0 else "" for ev, i, _, _ in rows])],
        [
            ("fault", "left", [f for _, _, f, _ in rows]),
            ("but-for", "left", ["yes" if c.but_for[f] else "no" for _, _, f, c in rows]),
            ("suffic.", "left", ["yes" if c.sufficient[f] else "no" for _, _, f, c in rows]),
            ("resp.", "right", [_deg(c.responsibility[f]) for _, _, f, c in rows]),
        ],
        width,
        "actual causation per event",
        "but-for: removing it alone prevents the event; sufficient: it alone causes it",
    )

    if a.removal_times:
        items = list(a.removal_times.items())
        tables += fit_tables(
            [("event", [_ev_short(a, ev) for (_, ev), _ in items])],
            [
                ("fault", "left", [f for (f, _), _ in items]),
                ("latest [s]", "right", [f"{rt.latest_s:.2f}" for _, rt in items]),
                ("fails at [s]", "right", [f"{rt.failing_s:.2f}" for _, rt in items]),
                ("monotone", "left", ["yes" if rt.monotone else "NO" for _, rt in items]),
            ],
            width,
            "point of no return: latest repair time that still prevents the event",
        )
    if a.over_time is not None:
        ot = a.over_time
        e = _edges(ot.edges)
        tot = ot.totals
        tables += fit_tables(
            [("window [s]", [f"{e[k]}-{e[k + 1]}" for k in range(len(ot.shares))] + ["total"])],
            [
                (
                    "after",
                    "right",
                    [_num(ot.levels[k + 1]) for k in range(len(ot.shares))]
                    + [_num(ot.levels[-1] - ot.levels[0])],
                )
            ]
            + [(f, "right", [_num(sh[f]) for sh in ot.shares] + [_num(tot[f])]) for f in ot.faults],
            width,
            f"{ot.score} over time: after each window, each fault's share of the rise",
            row_styles=[None] * len(ot.shares) + ["bold"],
        )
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
        for t in rich_tables(a, console.width):  # blocks that fit: no number cut off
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
