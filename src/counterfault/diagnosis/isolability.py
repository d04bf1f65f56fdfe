"""The isolability analysis of a plant and its sensors (structural), and of one experiment on it
(quantitative): the result object diagnosis prunes its hypotheses with.

:func:`structural` needs only the plant; :func:`analyse_case` adds the quantitative part for a
scenario's experiment.  The renderings (terminal, Markdown) are in
:mod:`counterfault.report.isolability`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from counterfault.diagnosis.quantitative import QuantitativeIsolability
from counterfault.diagnosis.structure import (
    CONVENTION,
    SensorSuggestion,
    StructuralModel,
    StructureError,
    class_reason,
    sensor_suggestions,
)
from counterfault.responsibility.case import Case
from counterfault.scm.model import Plant

#: MSO sets are counted only up to this many PSO sets visited (the count grows fast with the
#: redundancy; the motor with all five sensors visits about 180 in 1 s); beyond it the count
#: is reported as unknown.
MSO_VISIT_LIMIT = 1000


@dataclass(frozen=True)
class IsolabilityResult:
    """Which faults the sensors can detect and tell apart.

    ``matrix[i][j]`` (faults in ``faults`` order) is true when fault i present can be told
    from fault j (:data:`counterfault.diagnosis.structure.CONVENTION`); ``classes`` are the
    mutually non-isolable detectable faults, with ``class_reasons`` (class joined by '+' ->
    words); ``redundancy`` the structural redundancy of the whole model; ``mso_sets`` how many
    minimal structurally over-determined sets (None when not counted); ``sensor_suggestions``
    what one added sensor would split; ``quantitative`` the experiment's part (None for a
    plant alone); ``notes`` everything a reader must know to use the answer.
    """

    plant: str
    sensors: tuple[str, ...]
    unknown_inputs: tuple[str, ...]
    faults: tuple[str, ...]
    redundancy: int
    detectable: tuple[str, ...]
    undetectable: tuple[str, ...]
    matrix: tuple[tuple[bool, ...], ...]
    classes: tuple[tuple[str, ...], ...]
    class_reasons: Mapping[str, str]
    mso_sets: int | None
    sensor_suggestions: tuple[SensorSuggestion, ...]
    notes: tuple[str, ...]
    quantitative: QuantitativeIsolability | None = None
    scenario: str | None = None
    causality: str = "mixed"
    convention: str = field(default=CONVENTION)
    model: StructuralModel | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        for what in (
            "sensors",
            "unknown_inputs",
            "faults",
            "detectable",
            "undetectable",
            "classes",
            "sensor_suggestions",
            "notes",
        ):
            object.__setattr__(self, what, tuple(getattr(self, what)))
        object.__setattr__(self, "matrix", tuple(tuple(bool(x) for x in r) for r in self.matrix))
        object.__setattr__(self, "class_reasons", MappingProxyType(dict(self.class_reasons)))
        n = len(self.faults)
        if len(self.matrix) != n or any(len(r) != n for r in self.matrix):
            raise ValueError(f"matrix must be {n} x {n} (one row and column per fault)")
        if any(self.matrix[i][i] for i in range(n)):
            raise ValueError("matrix: a fault cannot be isolated from itself (diagonal true)")
        if set(self.detectable) | set(self.undetectable) != set(self.faults):
            raise ValueError("detectable and undetectable must split the faults")
        in_classes = [f for c in self.classes for f in c]
        if sorted(in_classes) != sorted(self.detectable):
            raise ValueError("classes must partition the detectable faults")

    def isolable(self, fi: str, fj: str) -> bool:
        """Whether fault ``fi`` present can be told from ``fj`` (structurally)."""
        try:
            i, j = self.faults.index(fi), self.faults.index(fj)
        except ValueError:
            bad = [f for f in (fi, fj) if f not in self.faults]
            raise KeyError(
                f"{bad} not faults of {self.plant}; faults: {list(self.faults)}"
            ) from None
        return self.matrix[i][j]

    def hypotheses_isolable(self, present: Sequence[str], other: Sequence[str]) -> bool:
        """Whether the fault set ``present`` can be told from the fault set ``other``
        (structurally: :meth:`StructuralModel.set_isolable`); for diagnosis over fault sets."""
        if self.model is None:
            raise ValueError("this result carries no structural model (built by hand?)")
        bad = [f for f in list(present) + list(other) if f not in self.faults]
        if bad:
            raise KeyError(f"{bad} not faults of {self.plant}; faults: {list(self.faults)}")
        return self.model.set_isolable(present, other)

    def class_of(self, fault: str) -> tuple[str, ...] | None:
        """The structural class of ``fault`` (None if it is undetectable)."""
        for c in self.classes:
            if fault in c:
                return c
        if fault not in self.faults:
            raise KeyError(f"{fault!r} is not a fault of {self.plant}; faults: {list(self.faults)}")
        return None

    def indistinguishable(self) -> tuple[tuple[str, str], ...]:
        """Pairs that cannot be told apart: in one structural class, or (with a quantitative
        part) numerically indistinguishable in this experiment."""
        out = []
        for c in self.classes:
            out += [(a, b) for k, a in enumerate(c) for b in c[k + 1 :]]
        if self.quantitative is not None:
            seen = {frozenset(p) for p in out}
            out += [
                (p.a, p.b)
                for p in self.quantitative.pairs
                if not p.distinguishable and frozenset((p.a, p.b)) not in seen
            ]
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        return {
            "plant": self.plant,
            "scenario": self.scenario,
            "sensors": list(self.sensors),
            "unknown_inputs": list(self.unknown_inputs),
            "causality": self.causality,
            "convention": self.convention,
            "faults": list(self.faults),
            "redundancy": self.redundancy,
            "mso_sets": self.mso_sets,
            "detectable": list(self.detectable),
            "undetectable": list(self.undetectable),
            "matrix": {
                fi: {fj: self.matrix[i][j] for j, fj in enumerate(self.faults)}
                for i, fi in enumerate(self.faults)
            },
            "classes": [list(c) for c in self.classes],
            "class_reasons": dict(self.class_reasons),
            "sensor_suggestions": [s.to_dict() for s in self.sensor_suggestions],
            "notes": list(self.notes),
            "quantitative": None if self.quantitative is None else self.quantitative.to_dict(),
        }


def _mso_count(model: StructuralModel) -> int | None:
    """The number of MSO sets, or None when the search would visit too many PSO sets."""
    try:
        return len(model.mso_sets(limit=MSO_VISIT_LIMIT))
    except StructureError:
        return None


def structural(
    plant: Plant,
    sensors: Sequence[str] | None = None,
    unknown_inputs: Sequence[str] = (),
    *,
    count_mso: bool = True,
) -> IsolabilityResult:
    """The structural isolability of ``plant`` measured by ``sensors`` (default all), with
    ``unknown_inputs`` (exogenous inputs not known, e.g. an unmeasured load); ``count_mso``
    False skips counting the MSO sets (``mso_sets`` None), the only part that grows fast."""
    model = StructuralModel.from_plant(plant, sensors, unknown_inputs)
    return _result(model, plant, count_mso)


def _result(model: StructuralModel, plant: Plant, count_mso: bool = True) -> IsolabilityResult:
    iso = model.isolability()
    det = model.detectable()
    und = tuple(f for f in model.faults if f not in det)
    classes = model.classes(iso)
    reasons = {"+".join(c): class_reason(model, c) for c in classes if len(c) > 1}
    notes = list(model.notes)
    notes.append(
        "structural analysis, mixed causality (signals may be differentiated): each derivative"
        " is an unknown of its own with a differential constraint dx/dt = d/dt x, as Fault"
        " Diagnosis Toolbox models it"
    )
    if und:
        notes.append(
            f"undetectable with these sensors: {', '.join(und)} (their equations are not in the"
            " over-determined part: no residual can react to them)"
        )
    idx = {f: k for k, f in enumerate(model.faults)}
    for c in classes:
        if len(c) > 2:
            inner = [
                (a, b)
                for a in c
                for b in c
                if a < b and (iso[idx[a], idx[b]] or iso[idx[b], idx[a]])
            ]
            if inner:
                notes.append(f"class {'+'.join(c)} is a chain: {inner} can be told apart one way")
    one_way = []
    for i, a in enumerate(model.faults):
        for j, b in enumerate(model.faults):
            if a in det and b in det and iso[i, j] and not iso[j, i]:
                one_way.append(f"{a} can be told from {b}, but {b} not from {a}")
    if one_way:
        notes.append("one-way isolability: " + "; ".join(one_way))
    for c in classes:
        if len(c) > 1:
            notes.append(
                f"{'+'.join(c)}: no residual test separates them; a fit of their different"
                " time signatures may still do, where the experiment excites them (see the"
                " quantitative part)"
            )
    return IsolabilityResult(
        plant=plant.name,
        sensors=model.sensors,
        unknown_inputs=tuple(u for u in model.unknowns if u in plant.input_names),
        faults=model.faults,
        redundancy=model.redundancy(),
        detectable=det,
        undetectable=und,
        matrix=tuple(tuple(bool(x) for x in r) for r in np.asarray(iso)),
        classes=classes,
        class_reasons=reasons,
        mso_sets=_mso_count(model) if count_mso else None,
        sensor_suggestions=sensor_suggestions(model),
        notes=tuple(notes),
        model=model,
    )


def analyse_case(
    case: Case,
    sensors: Sequence[str] | None = None,
    unknown_inputs: Sequence[str] = (),
    *,
    bin_seconds: float = 1.0,
    false_alarm: float = 0.01,
    detection: float = 0.99,
    steps: Mapping[str, float] | None = None,
    count_mso: bool = True,
    priors: Mapping[str, float] | None = None,
    onsets: float | Mapping[str, float] | None = None,
    rates: float | Mapping[str, float] | None = None,
    progress: Any = None,
) -> IsolabilityResult:
    """The structural part for ``case``'s plant and sensors, and the quantitative part for its
    experiment (:func:`counterfault.diagnosis.quantitative.analyse`, with its ``priors``,
    ``onsets`` and ``rates``: the log's sample rates)."""
    from dataclasses import replace

    from counterfault.diagnosis.quantitative import analyse

    res = structural(case.plant, sensors, unknown_inputs, count_mso=count_mso)
    q = analyse(
        case,
        sensors=res.sensors,
        bin_seconds=bin_seconds,
        false_alarm=false_alarm,
        detection=detection,
        steps=steps,
        structural_classes=res.classes,
        priors=priors,
        onsets=onsets,
        rates=rates,
        progress=progress,
    )
    notes = list(res.notes)
    if unknown_inputs:
        notes.append(
            f"quantitative part: the scenario's profiles of {list(unknown_inputs)} are taken as"
            " known (the structural part treats them as unknown)"
        )
    struct_pairs = {frozenset((a, b)) for c in res.classes for a in c for b in c if a != b}
    weak = [
        p
        for p in q.pairs
        if not p.distinguishable
        and frozenset((p.a, p.b)) not in struct_pairs
        and p.a in res.detectable
        and p.b in res.detectable
    ]
    for p in weak:
        notes.append(
            f"{p.a} and {p.b}: structurally isolable, numerically indistinguishable in this"
            f" experiment: {p.reason}"
        )
    return replace(res, quantitative=q, scenario=case.name, notes=tuple(notes))
