"""Renderings of an isolability analysis: terminal (Rich), Markdown, and the files of --out."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from counterfault.io.jsonout import to_json

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

    from counterfault.diagnosis.isolability import IsolabilityResult


def _num(v: float | None, unit: str = "") -> str:
    if v is None:
        return "-"
    if not math.isfinite(v):
        return "inf"
    return f"{v:.3g}{(' ' + unit) if unit else ''}"


def _cell(text: str) -> str:
    """``text`` safe inside a Markdown table cell (a bar would end the cell)."""
    return text.replace("|", r"\|")


def _matrix_rows(res: IsolabilityResult) -> list[list[str]]:
    """One row per fault: 'x' where that fault (row) can be told from the column's."""
    return [
        [fi]
        + ["x" if res.matrix[i][j] else ("." if i != j else "-") for j in range(len(res.faults))]
        for i, fi in enumerate(res.faults)
    ]


def _summary_lines(res: IsolabilityResult) -> list[str]:
    what = f"scenario {res.scenario}, " if res.scenario else ""
    unk = f"; unknown inputs: {', '.join(res.unknown_inputs)}" if res.unknown_inputs else ""
    mso = "not counted" if res.mso_sets is None else str(res.mso_sets)
    return [
        f"{what}plant {res.plant}; sensors: {', '.join(res.sensors)}{unk}",
        f"redundancy {res.redundancy}, MSO sets {mso}, causality {res.causality}",
        f"detectable: {', '.join(res.detectable) or 'none'}",
        f"undetectable: {', '.join(res.undetectable) or 'none'}",
    ]


def _class_text(res: IsolabilityResult, c: tuple[str, ...]) -> str:
    key = "+".join(c)
    why = res.class_reasons.get(key)
    return "{" + ", ".join(c) + "}" + (f": {why}" if why else "")


def markdown(res: IsolabilityResult) -> str:
    """The analysis as Markdown: summary, classes, matrix, suggestions, quantitative tables."""
    lines = [f"- {s}" for s in _summary_lines(res)]
    lines += ["", "Classes of mutually non-isolable faults:", ""]
    lines += [f"- {_class_text(res, c)}" for c in res.classes]
    lines += ["", f"Isolability matrix (row can be told from column: x; {res.convention})", ""]
    lines.append("| present \\ from | " + " | ".join(res.faults) + " |")
    lines.append("|---|" + "---|" * len(res.faults))
    lines += ["| " + " | ".join(r) + " |" for r in _matrix_rows(res)]
    if res.sensor_suggestions:
        lines += ["", "One added sensor:", ""]
        for s in res.sensor_suggestions:
            parts = [
                f"splits {{{k.replace('+', ', ')}}} into "
                + " ".join("{" + ", ".join(p) + "}" for p in v)
                for k, v in s.splits.items()
            ]
            if s.detects:
                parts.append(f"detects {', '.join(s.detects)}")
            own = f" (the plant's sensor {s.plant_sensor})" if s.plant_sensor else ""
            lines.append(f"- on {s.variable}{own}: " + "; ".join(parts))
    q = res.quantitative
    if q is not None:
        lines += [
            "",
            f"Minimum detectable sizes ({100 * q.false_alarm:g} % false alarms,"
            f" {100 * q.detection:g} % detection, lambda = {q.lam:.2f}; {q.duration:g} s,"
            f" bins of {q.bin_seconds:g} s):",
            "",
            "| fault | min. detectable size | relative | parameters known | main channel |",
            "|---|---|---|---|---|",
        ]
        for s in q.faults:
            main = max(s.channels, key=s.channels.get) if s.norm > 0 else "-"
            share = f" ({100 * s.channels[main]:.0f} %)" if s.norm > 0 else ""
            lines.append(
                f"| {s.fault} | {_num(s.mds, s.unit)} | {_num(s.mds_relative)} |"
                f" {_num(s.mds_known, s.unit)} | {main}{share} |"
            )
        bad = [p for p in q.pairs if not p.distinguishable]
        lines += ["", f"Pairs not distinguishable in this experiment ({len(bad)}):", ""]
        if bad:
            lines += ["| pair | abs cos | why |", "|---|---|---|"]
            lines += [f"| {p.a}, {p.b} | {p.cos:.4f} | {_cell(p.reason)} |" for p in bad]
        else:
            lines.append("none")
    lines += ["", "Notes:", ""]
    lines += [f"- {n}" for n in res.notes]
    if q is not None:
        lines += [f"- {n}" for n in q.notes]
    return "\n".join(lines) + "\n"


def render(res: IsolabilityResult, console: Console) -> None:
    """The analysis on the terminal (Rich tables)."""
    from rich.table import Table

    for s in _summary_lines(res):
        console.print(s, highlight=False, markup=False)
    console.print("classes of mutually non-isolable faults:", markup=False)
    for c in res.classes:
        console.print(f"  {_class_text(res, c)}", highlight=False, markup=False)
    t = Table(title="isolable: the row's fault present can be told from the column's (x)")
    t.add_column("present \\ from")
    for f in res.faults:
        t.add_column(f, justify="center")
    for r in _matrix_rows(res):
        t.add_row(*r)
    console.print(t)
    if res.sensor_suggestions:
        console.print("one added sensor:", markup=False)
        for s in res.sensor_suggestions:
            parts = [
                f"splits {k} into " + " | ".join("+".join(p) for p in v)
                for k, v in s.splits.items()
            ]
            if s.detects:
                parts.append(f"detects {', '.join(s.detects)}")
            own = f" (the plant's sensor {s.plant_sensor})" if s.plant_sensor else ""
            console.print(
                f"  on {s.variable}{own}: " + "; ".join(parts), highlight=False, markup=False
            )
    q = res.quantitative
    if q is not None:
        t = Table(
            title=f"minimum detectable size ({100 * q.false_alarm:g} % false alarms,"
            f" {100 * q.detection:g} % detection), {q.duration:g} s, {q.bin_seconds:g} s bins"
        )
        for c in ("fault", "size", "relative", "parameters known", "main channel"):
            t.add_column(c)
        for s in q.faults:
            main = max(s.channels, key=s.channels.get) if s.norm > 0 else "-"
            t.add_row(
                s.fault, _num(s.mds, s.unit), _num(s.mds_relative), _num(s.mds_known, s.unit), main
            )
        console.print(t)
        bad = [p for p in q.pairs if not p.distinguishable]
        console.print(f"pairs not distinguishable in this experiment: {len(bad)}", markup=False)
        for p in bad:
            console.print(f"  {p.a}, {p.b}: {p.reason}", highlight=False, markup=False)
    console.print("notes:", markup=False)
    for n in res.notes + (q.notes if q is not None else ()):
        console.print(f"  - {n}", highlight=False, markup=False)


def write_all(res: IsolabilityResult, out: Path) -> list[Path]:
    """isolability.json and isolability.md in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "isolability.json", out / "isolability.md"]
    paths[0].write_text(to_json(res.to_dict()) + "\n")
    paths[1].write_text(markdown(res))
    return paths
