"""Rendering a diagnosis for the HTML report: the cells of its tables and its lines of text.

One formatter per table, so that the page and its tests read the same cells
(:func:`counterfault.display.text.fmt_number`, the diagnosis' own terminal table's number
format).  Takes a :class:`counterfault.diagnosis.diagnose.Diagnosis`; imports nothing of it.
"""

from __future__ import annotations

import math
from typing import Any


def _pm(v: float, sd: float) -> str:
    from counterfault.display.text import fmt_number

    return f"{fmt_number(v)} +- {fmt_number(sd)}"


def answer_class(d: Any) -> str:
    """The answer's colour class: ``healthy`` (green), ``faulty`` (amber: a fault set
    explains the log) or ``novel`` (red: not explained by the plant's faults)."""
    if not d.explained:
        return "novel"
    return "faulty" if d.map else "healthy"


def detection_rows(d: Any) -> list[tuple[str, str]]:
    """(what, value) of the detection test and the answer."""
    from counterfault.display.text import fmt_number

    det = d.detection
    cal = det.calibration
    return [
        ("detection statistic", fmt_number(det.statistic)),
        ("threshold", fmt_number(det.threshold)),
        ("design false-alarm rate", f"{det.design_false_alarm_rate:.0%}"),
        ("detected", "yes" if det.detected else "no"),
        ("P(healthy | log)", fmt_number(det.p_healthy)),
        (
            "explained",
            ("yes, by " + ("+".join(d.map) if d.map else "the healthy plant"))
            if d.explained
            else "no: not explained by the plant's faults",
        ),
        (
            "calibration",
            f"{len(cal)} simulated healthy logs"
            + (f", largest statistic {fmt_number(max(cal))}" if cal else ""),
        ),
        ("how", det.method),
    ]


HYPOTHESES_HEAD = [
    "faults",
    "posterior",
    "log evidence",
    "sizes +- sd",
    "onsets +- sd [s]",
    "adequate",
    "determined by",
]


def _adequate(h: Any) -> str:
    """``yes``, or ``NO`` with the fit's worst normalised RMS residual."""
    from counterfault.display.text import fmt_number

    if h.adequate:
        return "yes"
    if not math.isfinite(h.worst_residual):
        return "NO"
    return f"NO (worst {fmt_number(h.worst_residual)})"


def hypotheses_table(d: Any) -> tuple[list[str], list[list[str]]]:
    """The hypotheses, most probable first: (head, rows)."""
    from counterfault.display.text import fmt_number

    rows = []
    for h in d.hypotheses:
        onsets = []
        for f in h.faults:
            o = h.onsets.get(f)
            onsets.append(f"{f} whole log" if o is None else f"{f} {_pm(o[0], o[1])}")
        rows.append(
            [
                h.label,
                fmt_number(h.posterior),
                fmt_number(h.log_evidence),
                ", ".join(f"{f} {_pm(m, s)}" for f, (m, s) in h.sizes.items()) or "-",
                ", ".join(onsets) or "-",
                _adequate(h),
                ", ".join(f"{f} {h.determined_by[f]}" for f in h.faults if f in h.determined_by)
                or "-",
            ]
        )
    return HYPOTHESES_HEAD, rows


def marginal_rows(d: Any) -> list[list[str]]:
    """(fault, P(fault active | log)) per candidate, in the candidates' order."""
    from counterfault.display.text import fmt_number

    return [[f, fmt_number(p)] for f, p in d.marginals.items()]


def credible_rows(d: Any) -> list[list[str]]:
    """The credible set: (hypothesis, posterior, cumulative posterior)."""
    from counterfault.display.text import fmt_number

    post = {h.faults: h.posterior for h in d.hypotheses}
    rows, acc = [], 0.0
    for H in d.credible_set:
        acc += post.get(tuple(H), 0.0)
        rows.append(
            ["+".join(H) or "healthy", fmt_number(post.get(tuple(H), 0.0)), fmt_number(acc)]
        )
    return rows


def isolability_table(d: Any) -> tuple[list[str], list[list[str]]]:
    """The structural isolability matrix: row fault present, can it be told from column
    fault (``yes`` / ``no``; ``-`` on the diagonal)."""
    m = d.isolability.get("matrix", {})
    faults = list(m)
    rows = [
        [fi] + ["-" if fi == fj else ("yes" if m[fi].get(fj) else "no") for fj in faults]
        for fi in faults
    ]
    return ["present \\ told from", *faults], rows


def isolability_lines(d: Any) -> list[str]:
    """The structural classes, the undetectable faults and the isolability notes."""
    iso = d.isolability
    out = []
    classes = [c for c in iso.get("classes", []) if len(c) > 1]
    if classes:
        out.append(
            "structural classes (no residual test separates their members): "
            + "; ".join("+".join(c) for c in classes)
        )
    else:
        out.append("every detectable fault is structurally isolable from every other")
    if iso.get("undetectable"):
        out.append("undetectable with these sensors: " + ", ".join(iso["undetectable"]))
    out += list(iso.get("notes", []))
    return out
