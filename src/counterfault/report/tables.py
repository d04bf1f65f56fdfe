"""Tables of a counterfactual comparison: terminal (Rich), Markdown, CSV, JSON."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from counterfault.io.jsonout import to_json

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from rich.table import Table

    from counterfault.responsibility.analysis import Explanation


def trajectory_units(plant: Any, columns: Any) -> dict[str, str]:
    """The unit of each trajectory column (``simulate``'s CSV/Parquet) from the plant's own
    declarations: ``t`` [s], states, inputs and algebraics by name, ``S_meas`` in sensor S's
    unit, ``ref`` and ``ref_S`` in the unit of the sensor the loop reads."""
    units = {"t": "s"}
    for group in (plant.states, plant.inputs, plant.algebraics):
        units.update({v.name: v.unit for v in group})
    sensors = {s.name: s.unit for s in plant.sensors}
    units.update({f"{n}_meas": u for n, u in sensors.items()})
    units.update({f"ref_{n}": u for n, u in sensors.items()})
    if plant.loops:
        units["ref"] = sensors.get(plant.loops[0].sensor, "")
    return {c: units.get(c, "") for c in columns}


def _decimals(v: float, key: str) -> int:
    """The decimals a score shows at least (by its quantity: degC, RMS errors, the rest)."""
    if key.endswith("_C"):
        return 2
    if key.startswith("rmse"):
        return 4
    return 3 if abs(v) < 10 else 2


#: at most this many decimals are added to tell a column's values apart
MAX_EXTRA_DECIMALS = 6


#: two values of a column that differ by more than this share of its largest magnitude are
#: shown as different (the difference a verdict names is far larger; rounding noise smaller)
RESOLUTION = 1e-4


def column_cells(values: list[float], key: str = "") -> list[str]:
    """A column of scores as text: each with at least its quantity's decimals, and all with as
    many more as it takes (up to :data:`MAX_EXTRA_DECIMALS`) to show every two values that
    differ by more than :data:`RESOLUTION` of the column's largest magnitude as different: a
    severity a verdict names (0.000484 m beside levels of 0.007 m) can be read off the table.
    An undefined score (NaN, inf) is "-"."""
    finite = [v for v in values if isinstance(v, float | int) and math.isfinite(v)]
    scale = max((abs(v) for v in finite), default=0.0)
    tol = RESOLUTION * scale

    def cells(extra: int) -> list[str]:
        return [
            f"{v:.{_decimals(v, key) + extra}f}"
            if isinstance(v, float | int) and math.isfinite(v)
            else "-"
            for v in values
        ]

    for extra in range(MAX_EXTRA_DECIMALS + 1):
        out = cells(extra)
        shown = {}
        clash = False
        for v, c in zip(values, out, strict=True):
            if c == "-":
                continue
            if c in shown and abs(shown[c] - v) > tol:
                clash = True
                break
            shown.setdefault(c, v)
        if not clash:
            return out
    return out


def fit_tables(
    keys: list[tuple[str, list[str]]],
    cols: list[tuple[str, str, list[str]]],
    width: int,
    title: str | None = None,
    caption: str | None = None,
    row_styles: list[str | None] | None = None,
) -> list[Table]:
    """Rich tables of ``cols`` [(header, justify, cells)] in as many blocks as it takes to fit
    ``width`` columns, each block repeating the ``keys`` columns [(header, cells)]: nothing is
    cut off or abbreviated with an ellipsis, at 80 columns as in a wide terminal or a pipe.
    The title and the caption go with the first block."""
    from rich import box
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text  # plain text: "[s]" in a header is not markup

    measure = Console(width=10_000, file=None, color_system=None)
    nrows = len(keys[0][1]) if keys else len(cols[0][2]) if cols else 0
    styles = row_styles or [None] * nrows

    def table(part: list[tuple[str, str, list[str]]], first: bool) -> Table:
        t = Table(
            title=title if first else None,
            caption=caption if first else None,
            box=box.SIMPLE_HEAD,
            pad_edge=False,
        )
        for head, _ in keys:
            t.add_column(Text(head), no_wrap=True, overflow="fold")
        for head, justify, _ in part:
            t.add_column(Text(head), justify=justify, no_wrap=True, overflow="fold")  # type: ignore[arg-type]
        for i in range(nrows):
            cells = [c[i] for _, c in keys] + [c[i] for _, _, c in part]
            t.add_row(*(Text(x) for x in cells), style=styles[i])
        return t

    blocks: list[list[tuple[str, str, list[str]]]] = [[]]
    for col in cols:
        trial = blocks[-1] + [col]
        if blocks[-1] and measure.measure(table(trial, False)).maximum > width:
            blocks.append([col])
        else:
            blocks[-1] = trial
    out = [table(part, i == 0) for i, part in enumerate(blocks)]
    # a title or caption wider than the table wraps within the table's width: give the first
    # block room for them (never beyond ``width``)
    texts = [x for x in (title, caption) if x]
    if texts:
        out[0].min_width = min(width, max(len(x) for x in texts) + 2)
    return out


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
    cols = [
        (short.get(k, k), column_cells([b.scores[k] for b in ex.branches], k))
        for _, k in columns(ex)
    ]
    for e, _, title in _events(ex):
        cols.append((title, ["yes" if b.events[e] else "no" for b in ex.branches]))
    return names, cols


def rich_tables(ex: Explanation, width: int = 80) -> list[Table]:
    """The terminal table in as many blocks as it takes to fit ``width`` columns, each block
    repeating the world column: nothing is cut off or abbreviated with an ellipsis (a number
    is never truncated), at 80 columns as in a wide terminal or a pipe."""
    names, cols = _cells(ex)
    events = {title for _, _, title in _events(ex)}
    title = f"{ex.scenario}: counterfactual fault removal (dt = {ex.dt:g} s)"
    caption = None
    if any(b.negative_control for b in ex.branches):
        caption = "* negative control (fault inactive in the factual world)"
    return fit_tables(
        [("world", names)],
        [(head, "left" if head in events else "right", cells) for head, cells in cols],
        width,
        title,
        caption,
    )


def rich_table(ex: Explanation) -> Table:
    """The terminal table in one block (as wide as its columns; see :func:`rich_tables`)."""
    return rich_tables(ex, width=10_000)[0]


def worlds_table(ex: Explanation) -> tuple[list[str], list[list[str]]]:
    """(head, one row of cells per world) of the worlds table: what ``table.md`` and the HTML
    report show, formatted once here."""
    cols = columns(ex)
    head = ["world", "removed"] + [c for c, _ in cols] + _event_titles(ex)
    rows = []
    shown = {k: column_cells([b.scores[k] for b in ex.branches], k) for _, k in cols}
    for i, b in enumerate(ex.branches):
        cells = [b.name, "+".join(b.removed) or "none"]
        cells += [shown[k][i] for _, k in cols]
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
