"""Results: the finished study (per-run table, success rates with Wilson intervals)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from counterfault.experiments.robustness.study import Criterion, _Study

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

#: The two-sided 95 % standard normal quantile.
Z95 = 1.959963984540054


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (95 % by default)."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, centre - half)  # exact at the ends
    hi = 1.0 if k == n else min(1.0, centre + half)
    return (lo, hi)


@dataclass(frozen=True)
class FailedRun:
    run: int
    seed: int
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {"run": self.run, "seed": self.seed, "reason": self.reason}


@dataclass(frozen=True, eq=False)
class StudyResult:
    """A finished study: ``table`` has one row per run (sorted by run)."""

    scenario: str
    mode: str
    spread: float
    seed: int
    parameters: tuple[str, ...]
    criteria: tuple[Criterion, ...]
    runs: int
    table: pd.DataFrame = field(repr=False)
    out: Path | None = None
    resumed: int = 0
    elapsed_s: float = math.nan
    #: the unit of each hidden state an abduction study scores (``hidden_rms_err[<state>]``)
    hidden_units: Mapping[str, str] = field(default_factory=dict)

    @property
    def succeeded(self) -> int:
        return int(self.table["success"].sum())

    @property
    def success_rate(self) -> float:
        return self.succeeded / self.runs

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.succeeded, self.runs)

    @property
    def failed(self) -> list[FailedRun]:
        t = self.table[~self.table["success"]]
        return [
            FailedRun(int(r), int(s), str(w))
            for r, s, w in zip(t["run"], t["seed"], t["reason"], strict=True)
        ]

    @property
    def errors(self) -> int:
        return int((self.table["status"] == "error").sum())

    @property
    def finished(self) -> int:
        """Runs that finished (their verdicts were compared); the others failed with a reason.
        A study with none measured nothing: ``counterfault robustness`` exits with code 1."""
        return self.runs - self.errors

    def criterion(self, c: Criterion) -> dict[str, Any]:
        k = int(self.table[f"success[{c.key}]"].sum())
        return {
            **c.to_dict(),
            "succeeded": k,
            "success_rate": k / self.runs,
            "ci95": list(wilson_interval(k, self.runs)),
        }

    def calibration(self) -> dict[str, Any]:
        """Abduction mode: how honest the verdict probabilities are, over every (run,
        criterion) verdict of the runs that finished: ``fragile_rate`` (share flagged fragile),
        ``robust_agreement`` (agreement with the truth among the robust ones, with its Wilson
        interval), ``misses_flagged`` (share of the disagreements flagged fragile) and
        ``brier`` (mean squared difference of the probability and the true verdict)."""
        t = self.table[self.table["status"] == "ok"]
        n = fr = rob = rob_ok = miss = miss_fr = 0
        se = 0.0
        for c in self.criteria:
            p = t[f"probability[{c.key}]"].to_numpy(float)
            r = t[f"robust[{c.key}]"].to_numpy(bool)
            tr = t[f"truth[{c.key}]"].to_numpy(bool)
            ok = t[f"success[{c.key}]"].to_numpy(bool)
            n += len(p)
            fr += int((~r).sum())
            rob += int(r.sum())
            rob_ok += int((r & ok).sum())
            miss += int((~ok).sum())
            miss_fr += int((~ok & ~r).sum())
            se += float(((p - tr) ** 2).sum())
        return {
            "verdicts": n,
            "fragile_rate": fr / n if n else math.nan,
            "robust_agreement": rob_ok / rob if rob else math.nan,
            "robust_agreement_ci95": list(wilson_interval(rob_ok, rob)),
            "misses": miss,
            "misses_flagged": miss_fr / miss if miss else None,  # no miss: nothing to flag
            "brier": se / n if n else math.nan,
            "hidden_rms_err": {
                h: {
                    "unit": self.hidden_units.get(h, ""),
                    "median": float(t[col].median()) if len(t) else math.nan,
                    "max": float(t[col].max()) if len(t) else math.nan,
                }
                for col in self.table.columns
                if col.startswith("hidden_rms_err[")
                for h in [col[len("hidden_rms_err[") : -1]]
            },
        }

    def to_dict(self) -> dict[str, Any]:
        extra = {"abduction": self.calibration()} if self.mode == "abduction" else {}
        return extra | {
            "scenario": self.scenario,
            "mode": self.mode,
            "spread": self.spread,
            "seed": self.seed,
            "parameters": list(self.parameters),
            "runs": self.runs,
            "succeeded": self.succeeded,
            "success_rate": self.success_rate,
            "ci95": list(self.ci95),
            "criteria": {c.key: self.criterion(c) for c in self.criteria},
            "errors": self.errors,
            "failed": [f.to_dict() for f in self.failed],
            "resumed": self.resumed,
            "elapsed_s": self.elapsed_s,
            "out": str(self.out) if self.out is not None else None,
        }

    def lines(self) -> list[str]:
        """A plain-text summary: criteria, rates with Wilson 95 % intervals, failed runs."""
        return [line.replace(_GLUE, " ") for line in self._lines()]

    def text(self, width: int = 80) -> str:
        """:meth:`lines` wrapped to ``width`` columns, continuations indented under their
        line; a rate and its interval are never split across lines."""
        return "\n".join(_wrap(line, width) for line in self._lines())

    def _lines(self) -> list[str]:
        lo, hi = self.ci95
        out = [
            f"robustness of {self.scenario!r}: {self.mode}, spread +-{self.spread:.0%},"
            f" {self.runs} runs, root seed {self.seed}",
            f"drawn: {', '.join(self.parameters)}",
            "success criteria (the fault set is necessary for the event):",
        ]
        for c in self.criteria:
            d = self.criterion(c)
            a, b = d["ci95"]
            rate = _keep(f"{d['succeeded']}/{self.runs} = {d['success_rate']:.1%}")
            out.append(f"  {c.text}: {rate} {_keep(f'(95% CI {a:.1%} - {b:.1%})')}")
        rate = _keep(f"{self.succeeded}/{self.runs} = {self.success_rate:.1%}")
        out.append(f"all criteria: {rate} {_keep(f'(95% CI {lo:.1%} - {hi:.1%})')}")
        if self.mode in ("mismatch", "abduction"):
            out.append("(success: the analyst's verdict agrees with the real motor's own worlds)")
        if not self.finished:
            out.append(
                f"no run finished: all {self.runs} runs failed (reasons below), so the rates"
                " above count no verdict; nothing can be concluded from this study"
            )
        elif self.mode == "abduction" and not self.calibration()["verdicts"]:
            out.append("verdict probabilities: none (no finished run scored a criterion)")
        elif self.mode == "abduction":
            cal = self.calibration()
            a, b = cal["robust_agreement_ci95"]
            flagged = (
                f"misses flagged fragile {cal['misses_flagged']:.0%} of {cal['misses']}"
                if cal["misses"]
                else "no miss"
            )
            robust = (
                f"agreement among robust {cal['robust_agreement']:.1%}"
                f" {_keep(f'(95% CI {a:.1%} - {b:.1%})')}"
                if cal["robust_agreement"] == cal["robust_agreement"]  # not NaN: some robust
                else "none robust"
            )
            tw = "".join(
                f"; {h} RMS error median {e['median']:.3g}, max {e['max']:.3g}"
                f" {'K' if e['unit'] == 'K' else e['unit']}".rstrip()
                for h, e in cal["hidden_rms_err"].items()
                if math.isfinite(e["median"])
            )
            out.append(
                f"verdict probabilities: fragile {cal['fragile_rate']:.1%} of"
                f" {cal['verdicts']}, {robust}, {flagged}, Brier {cal['brier']:.3f}{tw}"
            )
        failed = self.failed
        if failed:
            out.append(f"failed runs ({len(failed)}):")
            out += [f"  run {f.run}: {f.reason}" for f in failed]
        return out


#: joins the words of a rate or an interval while a line is wrapped (not a whitespace)
_GLUE = "\u00a0"


def _keep(text: str) -> str:
    """``text`` as one word for wrapping."""
    return text.replace(" ", _GLUE)


def _wrap(line: str, width: int) -> str:
    import textwrap

    lead = len(line) - len(line.lstrip(" "))
    return textwrap.fill(
        line,
        width=max(20, width),
        subsequent_indent=" " * (lead + 4),
        break_long_words=False,
        break_on_hyphens=False,
    ).replace(_GLUE, " ")


def _table(study: _Study, rows: list[dict[str, Any]]) -> pd.DataFrame:
    import pandas as pd

    cols = study.columns()[:-1]
    dtypes = {"int": "int64", "float": "float64", "bool": "bool", "str": str}
    data = {c: pd.Series([r[c] for r in rows], dtype=dtypes[k]) for c, k in cols}
    return pd.DataFrame(data)
