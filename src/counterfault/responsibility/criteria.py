"""Success criteria of a study: "this fault set is necessary for that event".

A criterion names a removal set of the case and an event the case scores; it holds in a
comparison when the event happens in the factual world and not in the world without the set
(paper eq. 19).  :func:`resolve_criteria` checks criteria against a case's removal sets and
scored events and raises :class:`~counterfault.responsibility.errors.CaseError` naming the
criterion.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from counterfault.responsibility.errors import CaseError


@dataclass(frozen=True)
class Criterion:
    """``faults`` (removed together) is necessary for ``event`` in the factual world."""

    faults: tuple[str, ...]
    event: str
    words: str = field(default="", compare=False)  # the event in words (from the plant)

    @property
    def label(self) -> str:
        return "+".join(self.faults)

    @property
    def key(self) -> str:
        return f"{self.label}:{self.event}"

    @property
    def text(self) -> str:
        return f"{self.label} necessary for {self.words or self.event}"

    def to_dict(self) -> dict[str, Any]:
        return {"faults": list(self.faults), "event": self.event, "text": self.text}


CriteriaSpec = (
    Mapping[str, str] | Mapping[tuple[str, ...], str] | Iterable[Criterion | tuple[Any, str]]
)


def fault_set(key: str | Sequence[str]) -> tuple[str, ...]:
    """``"FEF4+FMF1"`` or ``("FEF4", "FMF1")`` as a tuple of fault ids."""
    if isinstance(key, str):
        parts = tuple(p.strip() for p in key.split("+"))
    else:
        parts = tuple(str(p).strip() for p in key)
    if not parts or any(not p for p in parts):
        raise CaseError(f"criteria: {key!r} is not a fault set (fault ids joined by '+')")
    return parts


def resolve_criteria(
    criteria: CriteriaSpec,
    removals: Sequence[tuple[str, ...]],
    symptoms: Sequence[str],
    symptom_set: Any,
    name: str = "the case",
) -> tuple[Criterion, ...]:
    """Criteria (``{fault set: event}``, ``Criterion`` objects or ``(fault set, event)``
    pairs) checked against the removal sets and the events the plant's ``symptom_set`` scores
    for ``symptoms``; each fault set is put in the order of the removal set it names."""
    words = symptom_set.event_words
    pairs: list[tuple[Any, Any]] = []
    if isinstance(criteria, Mapping):
        pairs = list(criteria.items())
    else:
        for c in criteria:
            if isinstance(c, Criterion):
                pairs.append((c.faults, c.event))
            else:
                try:
                    fs, ev = c
                except (TypeError, ValueError):
                    raise CaseError(
                        f"criteria: {c!r} is neither a Criterion nor a (fault set, event) pair"
                    ) from None
                pairs.append((fs, ev))
    if not pairs:
        raise CaseError("criteria: no success criterion given")
    by_set = {frozenset(s): tuple(s) for s in removals}
    usable = symptom_set.scored_events(symptoms)
    out: list[Criterion] = []
    for fs, ev in pairs:
        faults = fault_set(fs)
        label = "+".join(faults)
        if not isinstance(ev, str) or ev not in words:
            raise CaseError(f"criteria[{label}]: unknown event {ev!r}; known: {list(words)}")
        if ev not in usable:
            raise CaseError(
                f"criteria[{label}]: event {ev!r} is not scored by {name}"
                f" (analysis.symptoms = {list(symptoms)}); usable: {list(usable)}"
            )
        s = by_set.get(frozenset(faults))
        if s is None:
            raise CaseError(
                f"criteria[{label}]: {name} has no world without exactly {label};"
                f" its removal sets: {['+'.join(x) for x in removals]}"
            )
        c = Criterion(s, ev, words[ev])
        if c in out:
            raise CaseError(f"criteria: {c.key} is given twice")
        out.append(c)
    return tuple(out)
