"""Counterfactual fault responsibility (paper §3.3, eqs. 11-13 and 19).

Abduction is trivial here (the simulated factual state is known, as in the paper); action is
building the worlds do(S = 0) for each removal set S; prediction is simulating them together,
sharing initial state, inputs and noise, with the controller recomputed in each.  Scores are
compared with the factual world: R_{i->s} = S_s(fact) - S_s(-i) (eq. 13); a fault set is
*necessary* for an event that happens in the factual world and not without it (eq. 19); it
*contributes severity* when its removal lowers the event's score by more than the plant's
symptom set counts (for the motor: the peak winding temperature by more than 5 K, or J_angle).
Scores, events and their words come from the plant's symptom set
(:mod:`counterfault.symptoms.base`), never from a plant's variable names.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from counterfault.responsibility.case import Case
from counterfault.responsibility.worlds import comparison_worlds, factual_with_parameters
from counterfault.scm.interventions import World
from counterfault.sim.engine import SimOptions, simulate
from counterfault.sim.result import BatchResult

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


__all__ = ["Branch", "Explanation", "Verdict", "compare", "explain"]


@dataclass(frozen=True)
class Branch:
    """One world of the comparison with its scores and events."""

    name: str
    removed: tuple[str, ...]
    scores: dict[str, float]
    events: dict[str, bool]
    negative_control: bool
    identical_to_factual: bool | None  # bit for bit (negative controls only)
    headline: tuple[str, ...] = ()  # the scores the plant's symptom set shows first

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "removed": list(self.removed),
            **{k: self.scores[k] for k in self.headline},
            "scores": dict(self.scores),
            "events": dict(self.events),
            "negative_control": self.negative_control,
            "identical_to_factual": self.identical_to_factual,
        }


@dataclass(frozen=True)
class Verdict:
    fault: str
    removed: tuple[str, ...]
    symptom: str
    necessary: bool
    severity: float
    contributes: bool
    negative_control: bool
    text: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "fault": self.fault,
            "removed": list(self.removed),
            "symptom": self.symptom,
            "necessary": self.necessary,
            "severity": self.severity,
            "contributes": self.contributes,
            "negative_control": self.negative_control,
            "text": self.text,
        }


@dataclass(frozen=True)
class Explanation:
    """The result of a counterfactual comparison: data (``to_dict``, ``to_frame``); the
    renderings (terminal and Markdown tables, figures) are functions of it in
    :mod:`counterfault.report`."""

    scenario: str
    dt: float
    settings: Any  # the plant's score settings
    branches: tuple[Branch, ...]
    verdicts: tuple[Verdict, ...]
    result: BatchResult = field(repr=False)
    symptoms: tuple[str, ...] = ("thermal", "angle")

    @property
    def symptom_set(self) -> Any:
        """The plant's symptom set (:class:`counterfault.symptoms.base.SymptomSet`)."""
        return self.result.plant.symptoms

    @property
    def factual(self) -> Branch:
        return self.branches[0]

    def branch(self, name: str) -> Branch:
        for b in self.branches:
            if b.name == name:
                return b
        raise KeyError(name)

    def to_frame(self) -> pd.DataFrame:
        """One row per world with every score and event (a pandas DataFrame; the CSV)."""
        import pandas as pd

        rows = []
        for b in self.branches:
            row: dict[str, Any] = {"world": b.name, "removed": "+".join(b.removed) or "none"}
            row.update(b.scores)
            row.update({f"event_{k}": v for k, v in b.events.items()})
            row["negative_control"] = b.negative_control
            row["identical_to_factual"] = b.identical_to_factual
            rows.append(row)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "dt": self.dt,
            "symptoms": list(self.symptoms),
            "temperature_source": self.symptom_set.note,
            "branches": [b.to_dict() for b in self.branches],
            "verdicts": [v.to_dict() for v in self.verdicts],
        }


def explain(
    case: Case | CaseSource,
    *,
    dt: float | None = None,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    parameters: Mapping[str, float] | None = None,
    counterfactual_parameters: Mapping[str, float] | None = None,
    seed: int | None = None,
) -> Explanation:
    """Simulate the factual world and every removal world together, then compare.

    ``case`` is a :class:`~counterfault.responsibility.case.Case`, or anything with a
    ``case()`` method that builds one (a :class:`~counterfault.io.scenario.Scenario`;
    :func:`counterfault.explain` also takes a scenario file or a built-in name).
    ``record_rate`` [Hz] overrides the case's storage rate (None: no trajectories).
    ``parameters`` replaces the factual world's parameters (a drawn "real" motor);
    ``counterfactual_parameters``, if given, are used by the removal worlds instead (the
    analyst's model, for the mismatch study), and a ``model:factual`` world with those
    parameters and the factual faults is added beside the real one.
    """
    case = as_case(case)
    factual = case.factual if parameters is None else factual_with_parameters(case, parameters)
    worlds = comparison_worlds(case, factual, case.removals, counterfactual_parameters)
    opts = case.options
    if record_rate != "analysis":
        opts = replace(opts, record_rate=record_rate)  # type: ignore[arg-type]
    if dt is not None:
        opts = replace(opts, dt=dt)
    seeds = (case.seed if seed is None else seed,)
    res = simulate_comparison(case, worlds, opts, seeds, progress)
    return compare(case.name, res, case.settings, case.symptoms)


class CaseSource(Protocol):
    """Something that builds a case (a scenario)."""

    def case(self) -> Case: ...


def as_case(obj: Case | CaseSource) -> Case:
    """``obj`` if it is a Case, else ``obj.case()``; a TypeError names what was given."""
    if isinstance(obj, Case):
        return obj
    build = getattr(obj, "case", None)
    if not callable(build):
        raise TypeError(
            f"expected a Case or a Scenario, got {type(obj).__name__} (counterfault.explain"
            " also takes a scenario file or a built-in scenario name)"
        )
    case = build()
    if not isinstance(case, Case):  # pragma: no cover - a foreign case() method
        raise TypeError(f"{type(obj).__name__}.case() returned {type(case).__name__}")
    return case


def simulate_comparison(
    case: Case,
    worlds: Sequence[World],
    options: SimOptions | None = None,
    seeds: Sequence[int] | None = None,
    progress: Callable[[int, int], None] | None = None,
    record_worlds: int | None = None,
) -> BatchResult:
    """Simulate comparison worlds together, with the case's controller, inputs, sensors and
    the symptom reductions (the one place explain() and the robustness studies share);
    ``record_worlds``: record only the first worlds (:func:`counterfault.sim.engine.simulate`)."""
    return simulate(
        case.plant,
        worlds,
        controller=case.controller,
        exogenous=case.exogenous,
        options=case.options if options is None else options,
        sensors=case.sensors,
        seeds=(case.seed,) if seeds is None else seeds,
        reductions=case.plant.symptoms.reductions(),
        symptom_params=case.plant.symptoms.symptom_params(case.settings),
        nominal=case.nominal,
        progress=progress,
        record_worlds=record_worlds,
    )


def _identical(res: BatchResult, a: int, b: int) -> bool:
    same = all(np.array_equal(v[a], v[b]) for v in res.reductions.values())
    same &= all(np.array_equal(v[a], v[b]) for v in res.final_state.values())
    if res.recorded(a) and res.recorded(b):
        same &= bool(np.array_equal(res.records[a], res.records[b]))
    return bool(same)


def compare(name: str, res: BatchResult, st: Any, symptoms: tuple[str, ...]) -> Explanation:
    """Scores, events and verdicts from a simulated batch (world 0 is the factual one), with
    the plant's symptom set and score settings ``st``."""
    sym = res.plant.symptoms
    fact_world = res.worlds[0]
    active = set(fact_world.active)
    # negative controls are compared with the world they were derived from: the factual one,
    # or in a mismatch study the analyst's model of it
    ref = res.names.index("model:factual") if "model:factual" in res.names else 0
    branches = []
    for w, world in enumerate(res.worlds):
        sc = sym.scores(res.reductions, w, st, symptoms)
        ev = sym.events(sc, st, symptoms)
        removed = tuple(world.removed)
        neg = bool(removed) and not (set(removed) & active)
        branches.append(
            Branch(
                world.name,
                removed,
                sc,
                ev,
                neg,
                _identical(res, ref, w) if neg else None,
                tuple(sym.headline),
            )
        )
    fact = branches[0]
    ev_names = sym.scored_events(symptoms)
    verdicts = []
    for b in branches:
        if not b.removed:
            continue
        label = "+".join(b.removed)
        for ev in ev_names:
            verdicts.append(_verdict(sym, label, b, fact, ev, st))
    return Explanation(name, res.dt, st, tuple(branches), tuple(verdicts), res, symptoms)


def _verdict(sym: Any, label: str, b: Branch, fact: Branch, ev: str, st: Any) -> Verdict:
    words = sym.event_words[ev]
    sev = sym.severity(ev, fact.scores, b.scores, st)
    severity, contributes, sev_txt = sev.value, sev.contributes, sev.text
    necessary = fact.events[ev] and not b.events[ev]
    if b.negative_control:
        same = (
            "identical to the factual world bit for bit"
            if b.identical_to_factual
            else ("NOT identical to the factual world: the comparison does not share its inputs")
        )
        # one line per event: each names its own, so that they do not repeat alike
        text = f"{label} is inactive in the factual world (negative control of {words}): {same}"
    elif not fact.events[ev]:
        text = (
            f"no {words.removeprefix('the ')} in the factual world: {label} has nothing to be"
            f" necessary for ({sev_txt})"
        )
    elif necessary:
        text = f"{label} is necessary for {words}: removing it prevents the event ({sev_txt})"
    elif contributes:
        text = f"{label} adds {sev.amount} of severity to {words} but is not necessary ({sev_txt})"
    else:
        text = f"{label} is neither necessary for nor adds severity to {words} ({sev_txt})"
    return Verdict(
        label,
        b.removed,
        ev,
        necessary,
        float(severity),
        bool(contributes),
        b.negative_control,
        text,
    )
