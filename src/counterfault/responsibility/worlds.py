"""Which counterfactual worlds to build: removal sets from a scenario's analysis section."""

from __future__ import annotations

from itertools import combinations
from typing import TYPE_CHECKING

from counterfault.scm.interventions import World
from counterfault.scm.model import Plant

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.io.scenario import Scenario


def removal_sets(scenario: Scenario, plant: Plant) -> list[tuple[str, ...]]:
    """The fault sets to remove, one counterfactual world each (validated against the plant).

    ``each_active``: every active factual fault alone; ``each_candidate``: every candidate
    (default: all the plant's faults) alone, inactive ones being negative controls;
    ``all_subsets``: every non-empty subset of the active faults.
    """
    from counterfault.io.scenario import ScenarioError

    an = scenario.analysis
    if an is None:
        raise ScenarioError("analysis: the scenario has no [analysis] section")
    active = [f.id for f in scenario.faults]
    cands = an.candidates if an.candidates is not None else list(plant.fault_ids)
    for i, c in enumerate(cands):
        if c not in plant.fault_ids:
            raise ScenarioError(
                f"analysis.candidates[{i}]: unknown fault {c!r}; known: {list(plant.fault_ids)}"
            )
    if an.removals == "each_active":
        sets = [(f,) for f in active]
    elif an.removals == "each_candidate":
        sets = [(f,) for f in cands]
    elif an.removals == "all_subsets":
        sets = [s for k in range(1, len(active) + 1) for s in combinations(active, k)]
    else:
        sets = []
        for i, r in enumerate(an.removals):
            for j, f in enumerate(r):
                if f not in plant.fault_ids:
                    raise ScenarioError(
                        f"analysis.removals[{i}][{j}]: {f!r} is not a fault of {plant.name};"
                        f" known: {list(plant.fault_ids)}"
                    )
            if len(set(r)) != len(r):
                raise ScenarioError(f"analysis.removals[{i}]: a fault is named twice: {r}")
            sets.append(tuple(r))
    if not sets:
        raise ScenarioError(
            "analysis.removals: no counterfactual world to compare (the factual world has no"
            " active fault?)"
        )
    if len(set(sets)) != len(sets):
        raise ScenarioError(f"analysis.removals: a removal set is listed twice: {sets}")
    return sets


def counterfactual_worlds(factual: World, sets: list[tuple[str, ...]]) -> list[World]:
    """[factual, do(S_1 = 0), ...]: same parameters, initial state, group (noise) and inputs."""
    return [factual] + [factual.without(s) for s in sets]
