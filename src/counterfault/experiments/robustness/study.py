"""Study identity: the success criteria, the drawn parameters and the study object.

:class:`_Study` is everything a worker needs to compute a run (picklable and pure); its
:meth:`~_Study.meta` is what ``study.json`` records and :meth:`~_Study.digest` identifies it.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from counterfault.io.scenario import Scenario
from counterfault.plants.dc_motor import UNCERTAIN
from counterfault.responsibility.case import Case
from counterfault.responsibility.criteria import CriteriaSpec, Criterion
from counterfault.responsibility.criteria import resolve_criteria as _resolve_criteria

__all__ = ["Criterion", "CriteriaSpec", "resolve_criteria", "resolve_parameters"]

FORMAT = "counterfault-robustness/1"

#: The parameters drawn by default for the DC motor (its ``Plant.uncertain``); any plant's
#: default is its own uncertain-parameter set (:func:`resolve_parameters`).
DRAWN: tuple[str, ...] = UNCERTAIN

#: perturbed: every world uses the drawn motor (the paper's literal reading; success: the
#: criterion holds); mismatch: the analyst's nominal model judges the drawn "real" motor;
#: abduction: the analyst estimates the real motor from its simulated log.  In mismatch and
#: abduction success is agreement with the ground truth (the real motor's own worlds).
MODES = ("perturbed", "mismatch", "abduction")
BACKENDS = ("processes", "dask")


def resolve_criteria(
    scenario: Scenario, criteria: CriteriaSpec | None = None
) -> tuple[Criterion, ...]:
    """The success criteria of a study, validated against the scenario's worlds.

    ``criteria`` (generic form ``{fault set: event}``, or ``Criterion`` objects or
    ``(fault set, event)`` pairs) wins; else the scenario's ``[robustness.criteria]`` table
    (``{fault set: event}``: the fault set, one id or several joined by ``+``, must be
    necessary for the event -- it happens in the factual world and not without them).
    """
    if scenario.analysis is None:
        raise ValueError(f"scenario {scenario.name!r} has no [analysis] section to compare")
    if criteria is None:
        rob = getattr(scenario, "robustness", None)
        criteria = getattr(rob, "criteria", None) if rob is not None else None
    if criteria is None:
        raise ValueError(
            f"scenario {scenario.name!r} has no success criteria: add a [robustness.criteria]"
            ' table {fault set = event}, e.g. FMF1 = "winding_overheat" (the built-in'
            " scenarios have one)"
        )
    case = scenario.case()
    return _resolve_criteria(
        criteria, case.removals, case.symptoms, case.plant.symptoms, f"scenario {scenario.name!r}"
    )


def resolve_parameters(
    scenario: Scenario, parameters: Iterable[str] | None = None
) -> tuple[str, ...]:
    """The drawn parameters in the plant's order (``parameters``, the scenario's
    ``robustness.parameters`` if any, else the plant's uncertain set, ``Plant.uncertain``:
    :data:`DRAWN` for the motor); unknown names are refused."""
    plant = scenario.build_plant()
    if parameters is None:
        rob = getattr(scenario, "robustness", None)
        parameters = getattr(rob, "parameters", None) if rob is not None else None
    plant = scenario.build_plant()
    if parameters is None:
        parameters = plant.uncertain
    if isinstance(parameters, str):
        parameters = [parameters]
    try:
        return plant.parameter_subset(parameters)
    except ValueError as exc:
        raise ValueError(f"parameters: {exc}") from None


# -- the study (everything a worker needs, picklable and pure) ---------------------------------
@dataclass(frozen=True)
class _Study:
    scenario: Scenario
    mode: str
    spread: float
    seed: int
    parameters: tuple[str, ...]
    criteria: tuple[Criterion, ...]
    runs: int
    negative_controls: bool = False
    samples: int = 0  # posterior samples per verdict probability (abduction mode)

    @property
    def scored_against_truth(self) -> bool:
        return self.mode in ("mismatch", "abduction")

    def removal_sets(self, case: Case) -> list[tuple[str, ...]]:
        """The case's removal sets, less the negative controls (sets of faults inactive in
        the factual world, whose worlds equal the factual one by construction) unless they
        are asked for or a criterion names them."""
        sets = list(case.removals)
        if self.negative_controls:
            return sets
        active = set(case.active)
        named = {frozenset(c.faults) for c in self.criteria}
        return [s for s in sets if set(s) & active or frozenset(s) in named]

    # structure of the comparison (branch labels), from the scenario alone
    def layout(self) -> tuple[list[str], list[str], list[str], list[str]]:
        """(branch labels, removal labels, negative-control labels, scored events)."""
        case = self.scenario.case()
        sets = self.removal_sets(case)
        active = set(case.active)
        removals = ["+".join(s) for s in sets]
        branches = ["factual"] + (["model"] if self.mode == "mismatch" else []) + removals
        if self.scored_against_truth:  # the real motor's own removal worlds
            branches += [f"true:{r}" for r in removals]
            if self.mode == "abduction":
                branches.insert(1, "true:factual")
        negative = ["+".join(s) for s in sets if not set(s) & active]
        return branches, removals, negative, list(case.plant.symptoms.scored_events(case.symptoms))

    def hidden_states(self) -> tuple[str, ...]:
        """The hidden states an abduction run scores against the truth (the plant's
        ``estimation.report`` states)."""
        plant = self.scenario.build_plant()
        return tuple(s for s in plant.estimation.report if s in plant.state_names)

    def hidden_units(self) -> dict[str, str]:
        plant = self.scenario.build_plant()
        return {s.name: s.unit for s in plant.states if s.name in self.hidden_states()}

    def columns(self) -> list[tuple[str, str]]:
        branches, removals, negative, evs = self.layout()
        cols = [("run", "int"), ("seed", "int"), ("status", "str"), ("success", "bool")]
        cols += [(f"success[{c.key}]", "bool") for c in self.criteria]
        if self.scored_against_truth:
            cols += [(f"truth[{c.key}]", "bool") for c in self.criteria]
            cols += [(f"analyst[{c.key}]", "bool") for c in self.criteria]
        if self.mode == "abduction":
            cols += [(f"probability[{c.key}]", "float") for c in self.criteria]
            cols += [(f"robust[{c.key}]", "bool") for c in self.criteria]
            cols += [(f"hidden_rms_err[{h}]", "float") for h in self.hidden_states()]
            cols += [("fit_worst", "float")]
        cols.append(("reason", "str"))
        sym = self.scenario.build_plant().symptoms  # the plant's per-world scores and drops
        for b in branches:
            cols += [(f"{k}[{b}]", "float") for k in sym.study_scores(evs)]
            cols += [(f"{e}[{b}]", "bool") for e in evs]
        cols += [(f"{d}[{r}]", "float") for d, _ in sym.study_drops for r in removals]
        cols += [(f"identical[{n}]", "bool") for n in negative]
        cols += [(f"param[{p}]", "float") for p in self.parameters]
        cols.append(("crc", "str"))
        return cols

    def scenario_hash(self) -> str:
        """Of everything in the scenario that can change a result (not its description)."""
        text = self.scenario.model_dump_json(exclude={"description"})
        return hashlib.sha256(text.encode()).hexdigest()

    def meta(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "scenario": self.scenario.name,
            "scenario_hash": self.scenario_hash(),
            "mode": self.mode,
            "spread": self.spread,
            "seed": self.seed,
            "runs": self.runs,
            "parameters": list(self.parameters),
            "criteria": [c.key for c in self.criteria],
            "negative_controls": self.negative_controls,
            "columns": [list(c) for c in self.columns()],
        } | ({"samples": self.samples} if self.mode == "abduction" else {})

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.meta(), sort_keys=True).encode()).hexdigest()
