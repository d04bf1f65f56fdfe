"""Verdicts mixed over a diagnosis: ``explain --log --candidates auto``.

Each hypothesis ``H`` of the diagnosis' 95 % credible set is explained from its own estimate
(:func:`counterfault.abduction.counterfactual.explain_log`: MAP worlds and posterior samples),
and each verdict's probability is mixed over them:

    P(verdict | log) = sum_H P(H | log) P(verdict | H, log)

with the posteriors renormalised over the credible set's adequate hypotheses (the rest of the
posterior mass, at most 5 %, is left out and its share stated).  A removal of a fault that a
hypothesis does not contain changes nothing in that hypothesis' worlds: it is not necessary
there.  So an unresolved split (FMF1 or FMF2) shows as a probability, not as a hidden choice.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from counterfault.diagnosis.diagnose import Diagnosis, DiagnosisError


@dataclass(frozen=True)
class MixedVerdict:
    """P(removing ``removed`` prevents ``symptom``'s event | log), mixed over the hypotheses;
    ``per_hypothesis`` maps each hypothesis (faults joined by '+') to (its weight, its P)."""

    removed: tuple[str, ...]
    symptom: str
    probability: float
    per_hypothesis: Mapping[str, tuple[float, float]]

    def __post_init__(self) -> None:
        object.__setattr__(self, "removed", tuple(self.removed))
        object.__setattr__(self, "per_hypothesis", MappingProxyType(dict(self.per_hypothesis)))
        if not -1e-9 <= self.probability <= 1.0 + 1e-9:
            raise ValueError(f"probability must be in [0, 1], got {self.probability}")

    @property
    def text(self) -> str:
        parts = ", ".join(f"{h} (w {w:.2f}): {p:.2f}" for h, (w, p) in self.per_hypothesis.items())
        return (
            f"removing {'+'.join(self.removed)} prevents the {self.symptom} event with"
            f" P = {self.probability:.2f} over the diagnosis [{parts}]"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "removed": list(self.removed),
            "symptom": self.symptom,
            "probability": self.probability,
            "per_hypothesis": {
                h: {"weight": w, "probability": p} for h, (w, p) in self.per_hypothesis.items()
            },
            "text": self.text,
        }


@dataclass(frozen=True)
class MixedExplanation:
    """The diagnosis, the mixed verdicts, each hypothesis' explanation, and what was left."""

    diagnosis: Diagnosis
    verdicts: tuple[MixedVerdict, ...]
    weights: Mapping[str, float]
    left_out: float
    explanations: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "verdicts", tuple(self.verdicts))
        object.__setattr__(self, "weights", MappingProxyType(dict(self.weights)))
        object.__setattr__(self, "explanations", MappingProxyType(dict(self.explanations)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "diagnosis": self.diagnosis.to_dict(),
            "weights": dict(self.weights),
            "posterior_left_out": self.left_out,
            "verdicts": [v.to_dict() for v in self.verdicts],
        }

    def lines(self) -> list[str]:
        out = self.diagnosis.lines(6)
        w = ", ".join(f"{h} {p:.3f}" for h, p in self.weights.items())
        out.append(f"verdicts mixed over the hypotheses (weights: {w};")
        out[-1] += f" posterior left out: {self.left_out:.3f})"
        out += [f"  - {v.text}" for v in self.verdicts]
        return out


def explain_over_diagnosis(
    case: Any,
    log: Any,
    *,
    diagnosis: Diagnosis | None = None,
    samples: int = 16,
    progress: Any = None,
    **diagnose_options: Any,
) -> MixedExplanation:
    """Diagnose ``log`` (or take ``diagnosis``), then explain each hypothesis of its credible
    set and mix the verdicts (see the module docstring); ``case`` gives the removal sets
    compared and the symptoms."""
    from counterfault.abduction.counterfactual import explain_log
    from counterfault.diagnosis.diagnose import diagnose

    d = diagnosis if diagnosis is not None else diagnose(case, log, **diagnose_options)
    if not d.explained:
        raise DiagnosisError(
            "no verdict: the log is not explained by the plant's faults (" + d.verdict() + ")"
        )
    post = {h.faults: h for h in d.hypotheses}
    chosen = [H for H in d.credible_set if post[H].adequate]
    total = sum(post[H].posterior for H in chosen)
    weights = {("+".join(H) or "healthy"): post[H].posterior / total for H in chosen}
    exps = {}
    for k, H in enumerate(chosen):
        label = "+".join(H) or "healthy"
        exps[label] = explain_log(case, log, estimate=d.estimates[label], samples=samples)
        if progress is not None:
            progress(k + 1, len(chosen))
    keys: list[tuple[tuple[str, ...], str]] = []
    for ex in exps.values():
        for pv in ex.verdicts:
            key = (tuple(pv.verdict.removed), pv.verdict.symptom)
            if key not in keys:
                keys.append(key)
    verdicts = []
    for removed, symptom in keys:
        per = {}
        for label, ex in exps.items():
            p = next(
                (
                    pv.probability
                    for pv in ex.verdicts
                    if tuple(pv.verdict.removed) == removed and pv.verdict.symptom == symptom
                ),
                0.0,  # the hypothesis has no such event: removing cannot prevent it
            )
            per[label] = (weights[label], p)
        prob = sum(w * p for w, p in per.values())
        verdicts.append(MixedVerdict(removed, symptom, min(max(prob, 0.0), 1.0), per))
    return MixedExplanation(d, tuple(verdicts), weights, 1.0 - total, exps)


def candidate_scenario(sc: Any, candidates: str) -> Any:
    """The scenario with its faults cut to ``candidates`` (comma-separated ids of its faults)."""
    ids = [c.strip() for c in candidates.split(",")]
    if not all(ids):
        raise DiagnosisError(f"--candidates {candidates!r}: an empty name; give fault ids")
    have = [f.id for f in sc.faults]
    bad = [i for i in ids if i not in have]
    if bad:
        raise DiagnosisError(
            f"--candidates {bad}: not faults of scenario {sc.name!r} ({have}); list a candidate"
            " in its [[faults]] with a starting size, or use --candidates auto"
        )
    return sc.model_copy(update={"faults": [f for f in sc.faults if f.id in ids]})


def explain_auto_cli(
    sc: Any,
    log: Any,
    healthy_log: Any,
    samples: int,
    out_dir: Any,
    as_json: bool,
    console: Any,
    calibration_cache: Any = None,
) -> tuple[dict[str, Any], MixedExplanation]:
    """``explain --log --candidates auto``: diagnose, mix, print or write (the CLI's part);
    the JSON result and the explanation (for the CLI's report.html).  ``calibration_cache``:
    the folder the detection threshold is kept in (None: calibrate afresh, keep nothing)."""
    from counterfault.report.tables import to_json

    ab = getattr(sc, "abduction", None)
    kw: dict[str, Any] = {}
    if ab is not None:
        kw = dict(
            tolerances=dict(ab.priors),
            bin_width=ab.bin_width,
            adequacy_limit=ab.adequacy_limit,
            method=ab.method,  # the scenario's estimator, as `diagnose` takes it
        )
    kw["calibration_cache"] = calibration_cache  # as `diagnose` does: the threshold is reused
    mx = explain_over_diagnosis(sc.case(), log, samples=samples, healthy_log=healthy_log, **kw)
    result = mx.to_dict()
    lines = mx.lines()
    if out_dir is not None:
        d = out_dir / sc.name
        d.mkdir(parents=True, exist_ok=True)
        (d / "result.json").write_text(to_json(result) + "\n")
        (d / "explanation.txt").write_text("\n".join(lines) + "\n")
    if not as_json:
        for line in lines:
            console.print(line, highlight=False, markup=False)
    return result, mx
