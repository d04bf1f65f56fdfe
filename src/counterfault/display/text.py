"""Short text (``__repr__``) and HTML (``_repr_html_``) of results: tables and bullet lists.

A ``repr`` stays under :data:`MAX_REPR` characters (rows and lines beyond it are counted, not
shown: the frames hold them all); the HTML shows up to :data:`MAX_HTML_ROWS` rows per table.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

#: the longest ``repr`` of a result [characters]
MAX_REPR = 2000
#: rows of one HTML table at most
MAX_HTML_ROWS = 64


def fmt_score(v: Any, key: str = "") -> str:
    """A score as the tables show it (``table.md``): degC with 2 decimals, RMSE with 4, ..."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if not isinstance(v, (int, float)):
        return str(v)
    if isinstance(v, float) and not math.isfinite(v):
        return "-"  # undefined (no sample)
    if key.endswith("_C"):
        return f"{v:.2f}"
    if key.startswith("rmse"):
        return f"{v:.4f}"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.2f}"


def fmt_number(v: Any) -> str:
    """A value of an attribution table: 3 significant places, scientific when small."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if not isinstance(v, (int, float)):
        return str(v)
    if isinstance(v, float) and math.isnan(v):
        return "-"
    if v == 0:
        return "0"
    a = abs(v)
    if a >= 1000:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.2f}"
    if a >= 0.01:
        return f"{v:.3f}"
    return f"{v:.2e}"


def fmt_degree(v: float) -> str:
    """A degree of responsibility: ``1``, ``1/2``, ``0``."""
    if v == 0:
        return "0"
    if v == 1:
        return "1"
    k = 1 / v
    return f"1/{k:.0f}" if abs(k - round(k)) < 1e-9 else f"{v:.3f}"


def unit_of_title(title: str) -> str | None:
    """``"max T_w [degC]"`` -> ``"degC"``; None where the title names no unit."""
    m = re.search(r"\[([^\]]+)\]\s*$", title)
    return m.group(1) if m else None


class Table:
    """A titled table of text cells with notes under it, rendered as text or HTML."""

    def __init__(
        self,
        head: Sequence[str],
        rows: Sequence[Sequence[str]],
        title: str | None = None,
        notes: Sequence[str] = (),
    ) -> None:
        self.head = [str(h) for h in head]
        self.rows = [[str(c) for c in r] for r in rows]
        self.title = title
        self.notes = [str(n) for n in notes]

    def text_lines(self, max_rows: int) -> list[str]:
        rows = self.rows[:max_rows]
        widths = [len(h) for h in self.head]
        for r in rows:
            widths = [max(w, len(c)) for w, c in zip(widths, r, strict=True)]
        out = [self.title] if self.title else []
        out.append("  ".join(h.ljust(w) for h, w in zip(self.head, widths, strict=True)).rstrip())
        out += [
            "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows
        ]
        if len(self.rows) > max_rows:
            out.append(f"... {len(self.rows) - max_rows} more rows")
        return out

    def html(self, max_rows: int = MAX_HTML_ROWS) -> str:
        e = html.escape
        parts = []
        if self.title:
            parts.append(f"<p><b>{e(self.title)}</b></p>")
        parts.append('<table border="1" class="dataframe"><thead><tr>')
        parts += [f"<th>{e(h)}</th>" for h in self.head]
        parts.append("</tr></thead><tbody>")
        for r in self.rows[:max_rows]:
            parts.append("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>")
        parts.append("</tbody></table>")
        if len(self.rows) > max_rows:
            parts.append(f"<p>... {len(self.rows) - max_rows} more rows (see the frames)</p>")
        if self.notes:
            parts.append("<ul>" + "".join(f"<li>{e(n)}</li>" for n in self.notes) + "</ul>")
        return "".join(parts)


def short_text(header: str, tables: Sequence[Table], hint: str, limit: int = MAX_REPR) -> str:
    """The ``repr``: a header line, the tables and their notes, cut to fit ``limit``
    characters (the rows and lines left out are counted), and a hint where the rest is."""
    for max_rows in (24, 12, 6, 3, 1):
        lines = [header]
        for t in tables:
            lines += t.text_lines(max_rows)
        body: list[str] = []
        notes = [f"- {n}" for t in tables for n in t.notes]
        tail = f"({hint})"
        size = sum(len(x) + 1 for x in lines) + len(tail) + 40
        if size > limit:
            continue
        for i, n in enumerate(notes):
            if size + len(n) + 1 > limit:
                body.append(f"... {len(notes) - i} more lines")
                break
            body.append(n)
            size += len(n) + 1
        return "\n".join(lines + body + [tail])
    return (header[: limit - len(hint) - 8] + f"\n({hint})")[:limit]


def html_block(header: str, tables: Sequence[Table], hint: str) -> str:
    """The ``_repr_html_``: the header, every table (with its notes) and the hint."""
    e = html.escape
    parts = [f"<div><p><b>{e(header)}</b></p>"]
    parts += [t.html() for t in tables]
    parts.append(f"<p><small>{e(hint)}</small></p></div>")
    return "".join(parts)


def mapping_line(d: Mapping[str, Any], limit: int = 300) -> str:
    """``{a: 1, b: 2}`` as ``a 1, b 2`` cut to ``limit`` characters."""
    text = ", ".join(f"{k} {fmt_number(v)}" for k, v in d.items())
    return text if len(text) <= limit else text[: limit - 3] + "..."


# -- the results' tables (what table.md shows) ---------------------------------------------
def explanation_tables(ex: Any, verdicts: Sequence[Any] | None = None) -> list[Table]:
    """The worlds table of a comparison (scores and events as ``table.md`` shows them) with
    the verdict sentences as its notes (``verdicts``: others than ``ex.verdicts``, e.g. with
    probabilities)."""
    sym = ex.symptom_set
    cols = sym.table_columns(ex.symptoms)
    events = sym.table_events(ex.symptoms)
    head = ["world", "removed"] + [t for t, _ in cols] + [t for _, t, _ in events] + ["prevents"]
    fact = ex.branches[0]
    rows = []
    for b in ex.branches:
        name = b.name + ("*" if b.negative_control else "")
        cells = [name, "+".join(b.removed) or "none"]
        cells += [fmt_score(b.scores[k], k) for _, k in cols]
        cells += ["yes" if b.events[e] else "no" for e, _, _ in events]
        if b.removed:
            prevented = [e for e, _, _ in events if fact.events[e] and not b.events[e]]
            cells.append(", ".join(p.replace("_", " ") for p in prevented) or "none")
        else:
            cells.append("-")
        rows.append(cells)
    vs = ex.verdicts if verdicts is None else verdicts
    return [Table(head, rows, None, [v.text for v in vs])]
