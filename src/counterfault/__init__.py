"""counterfault: counterfactual fault responsibility in dynamical systems.

The public API, importable from here (heavy dependencies load only when used)::

    from counterfault import load_scenario, explain, simulate

Every entry point takes the scenario first, in any form (a built-in name, a scenario file, a
:class:`Scenario`, a :class:`Case`): :func:`simulate`, :func:`explain`, :func:`attribute`,
:func:`abduce`.  See docs/python.md.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_API = {
    "load_scenario": "counterfault.io.scenario",
    "parse_scenario": "counterfault.io.scenario",
    "Scenario": "counterfault.io.scenario",
    "ScenarioError": "counterfault.io.scenario",
    "explain": "counterfault.api",
    "case_of": "counterfault.api",
    "build_case": "counterfault.io.scenario",
    "Case": "counterfault.responsibility.case",
    "CaseError": "counterfault.responsibility.case",
    "Explanation": "counterfault.responsibility.analysis",
    "abduce": "counterfault.api",
    "explain_log": "counterfault.abduction.counterfactual",
    "simulate": "counterfault.api",
    "attribute": "counterfault.api",
    "Attribution": "counterfault.attribution.analysis",
    "AttributionSetup": "counterfault.attribution.coalitions",
    "LogExplanation": "counterfault.abduction.counterfactual",
    "Estimate": "counterfault.abduction.estimate",
    "Log": "counterfault.abduction.log",
    "BatchResult": "counterfault.sim.result",
    "Plant": "counterfault.scm.model",
    "plant_from_data": "counterfault.io.plantfile",
    "load_plant": "counterfault.io.plantfile",
    "PlantFileError": "counterfault.io.plantfile",
    "SimOptions": "counterfault.sim.engine",
    "Exogenous": "counterfault.sim.engine",
    "StabilityError": "counterfault.sim.stability",
    "World": "counterfault.scm.interventions",
    "Fault": "counterfault.scm.interventions",
    "SetVariable": "counterfault.scm.interventions",
    "SetParameter": "counterfault.scm.interventions",
    "ReplaceMechanism": "counterfault.scm.interventions",
    "dc_motor": "counterfault.plants",
    "PIController": "counterfault.control.controller",
    "OpenLoop": "counterfault.control.controller",
    "SensorConfig": "counterfault.sensors.measurement",
}

__all__ = sorted(_API) + ["__version__"]


def __dir__() -> list[str]:
    """The public names (tab completion lists the lazy ones too)."""
    return sorted(set(globals()) | set(_API))


def __getattr__(name: str) -> Any:
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'counterfault' has no attribute {name!r}")
