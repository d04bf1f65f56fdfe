"""Which counterfactual worlds to build: removal sets from a scenario's analysis section."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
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


def comparison_worlds(
    scenario: Scenario,
    plant: Plant,
    sets: list[tuple[str, ...]],
    parameters: Mapping[str, float] | None = None,
    model_parameters: Mapping[str, float] | None = None,
) -> list[World]:
    """The worlds of one comparison.

    ``parameters`` are the factual (real) motor's, default the scenario's.  Without
    ``model_parameters`` the removal worlds share them.  With them (a mismatch study) the
    removal worlds are the analyst's model instead: ``[real, model:factual, do(S_1 = 0), ...]``,
    the model started from the real motor's true initial state.
    """
    real = scenario.factual_world(plant, dict(parameters) if parameters is not None else None)
    if model_parameters is None:
        return counterfactual_worlds(real, sets)
    exo = scenario.exogenous()
    u0 = {name: float(prof(0.0)) for name, prof in exo.profiles(plant).items()}
    u0[plant.actuator] = 0.0
    init = {s: float(plant.initial[s](real.parameters, u0)) for s in plant.state_names}
    init.update({k: float(v) for k, v in (real.initial or {}).items()})
    real = replace(real, initial=init)
    model = World("model:factual", model_parameters, real.faults, real.interventions, initial=init)
    return [real, model] + [model.without(s) for s in sets]
