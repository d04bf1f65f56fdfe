"""Tables of a counterfactual comparison: terminal (Rich), Markdown, CSV, JSON."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from counterfault.display.text import fmt_score
from counterfault.io.jsonout import to_json

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from rich.table import Table

    from counterfault.responsibility.analysis import Explanation


_fmt = fmt_score


def columns(ex: Explanation) -> list[tuple[str, str]]:
    """(title, score key) of the table: the plant's symptom set decides."""
    return ex.symptom_set.table_columns(ex.symptoms)


def _events(ex: Explanation) -> list[tuple[str, str, str]]:
    """(event, title, short title) of the table's event columns."""
    return ex.symptom_set.table_events(ex.symptoms)


def frame(ex: Explanation) -> pd.DataFrame:
    """One row per world with every score and event (the CSV): ``ex.to_frame()``; an undefined
    score (NaN) is an empty cell of the CSV, never 'inf' or 'nan'."""
    return ex.to_frame().reset_index().replace([math.inf, -math.inf], math.nan)


def _event_cells(ex: Explanation, b: Any) -> list[str]:
    evs = [e for e, _, _ in _events(ex)]
    out = ["yes" if b.events[e] else "no" for e in evs]
    if b.removed:
        prevented = [k for k in evs if ex.factual.events[k] and not b.events[k]]
        out.append(", ".join(p.replace("_", " ") for p in prevented) or "none")
    else:
        out.append("-")
    return out


def _event_titles(ex: Explanation) -> list[str]:
    return [t for _, t, _ in _events(ex)] + ["prevents"]


def _cells(ex: Explanation) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """(world names, [(short title, cells)] per column) of the terminal table."""
    names = []
    for b in ex.branches:
        name = b.name + ("*" if b.negative_control else "")
        if b.negative_control and not b.identical_to_factual:
            name += " DIFFERS"
        names.append(name)
    short = ex.symptom_set.short_titles  # for an 80-column terminal
    cols = [(short.get(k, k), [_fmt(b.scores[k], k) for b in ex.branches]) for _, k in columns(ex)]
    for e, _, title in _events(ex):
        cols.append((title, ["yes" if b.events[e] else "no" for b in ex.branches]))
    return names, cols


def rich_tables(ex: Explanation, width: int = 80) -> list[Table]:
    """The terminal table in as many blocks as it takes to fit ``width`` columns, each block
    repeating the world column: nothing is cut off or abbreviated with an ellipsis (a number
    is never truncated), at 80 columns as in a wide terminal or a pipe."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    names, cols = _cells(ex)
    events = {title for _, _, title in _events(ex)}
    measure = Console(width=10_000, file=None, color_system=None)

    def table(part: list[tuple[str, list[str]]], title: str | None, caption: str | None) -> Table:
        t = Table(title=title, box=box.SIMPLE_HEAD, caption=caption, pad_edge=False)
        t.add_column("world", no_wrap=True, overflow="fold")
        for head, _ in part:
            right = head not in events
            t.add_column(head, justify="right" if right else "left", no_wrap=True, overflow="fold")
        for i, name in enumerate(names):
            t.add_row(name, *(cells[i] for _, cells in part))
        return t

    blocks: list[list[tuple[str, list[str]]]] = [[]]
    for col in cols:
        trial = blocks[-1] + [col]
        if blocks[-1] and measure.measure(table(trial, None, None)).maximum > width:
            blocks.append([col])
        else:
            blocks[-1] = trial
    title = f"{ex.scenario}: counterfactual fault removal (dt = {ex.dt:g} s)"
    caption = None
    if any(b.negative_control for b in ex.branches):
        caption = "* negative control (fault inactive in the factual world)"
    # the title and the caption go with the first block, the widest
    return [
        table(part, *((title, caption) if i == 0 else (None, None)))
        for i, part in enumerate(blocks)
    ]


def rich_table(ex: Explanation) -> Table:
    """The terminal table in one block (as wide as its columns; see :func:`rich_tables`)."""
    return rich_tables(ex, width=10_000)[0]


def worlds_table(ex: Explanation) -> tuple[list[str], list[list[str]]]:
    """(head, one row of cells per world) of the worlds table: what ``table.md`` and the HTML
    report show, formatted once here."""
    cols = columns(ex)
    head = ["world", "removed"] + [c for c, _ in cols] + _event_titles(ex)
    rows = []
    for b in ex.branches:
        cells = [b.name, "+".join(b.removed) or "none"]
        cells += [_fmt(b.scores[k], k) for _, k in cols]
        cells += _event_cells(ex, b)
        rows.append(cells)
    return head, rows


def markdown(ex: Explanation) -> str:
    head, rows = worlds_table(ex)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cells) + " |" for cells in rows]
    lines.append("")
    lines += [f"- {v.text}" for v in ex.verdicts]
    return "\n".join(lines) + "\n"


def write_all(ex: Explanation, out: Path) -> list[Path]:
    """branches.csv, verdicts.csv, result.json and table.md in ``out``."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "branches.csv", out / "verdicts.csv", out / "result.json", out / "table.md"]
    frame(ex).to_csv(paths[0], index=False)
    pd.DataFrame([v.to_dict() for v in ex.verdicts]).to_csv(paths[1], index=False)
    paths[2].write_text(to_json(ex.to_dict()) + "\n")
    paths[3].write_text(markdown(ex))
    return paths
