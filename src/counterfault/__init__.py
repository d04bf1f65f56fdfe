"""counterfault: counterfactual fault responsibility in dynamical systems.

The public API, importable from here (heavy dependencies load only when used)::

    from counterfault import load_scenario, explain, simulate

Every entry point takes the scenario first, in any form (a built-in name, a scenario file, a
:class:`Scenario`, a :class:`Case`): :func:`simulate`, :func:`explain`, :func:`attribute`,
:func:`abduce`.  See docs/python.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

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
    "isolability": "counterfault.api",
    "diagnose": "counterfault.api",
    "Diagnosis": "counterfault.diagnosis.diagnose",
    "IsolabilityResult": "counterfault.diagnosis.isolability",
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

# ruff: noqa: F401  (the names below are re-exported through __getattr__ and __all__)
if TYPE_CHECKING:  # what the lazy names are, for type checkers and editors
    from counterfault.abduction.counterfactual import LogExplanation, explain_log
    from counterfault.abduction.estimate import Estimate
    from counterfault.abduction.log import Log
    from counterfault.api import (
        abduce,
        attribute,
        case_of,
        diagnose,
        explain,
        isolability,
        simulate,
    )
    from counterfault.attribution.analysis import Attribution
    from counterfault.attribution.coalitions import AttributionSetup
    from counterfault.control.controller import OpenLoop, PIController
    from counterfault.diagnosis.diagnose import Diagnosis
    from counterfault.diagnosis.isolability import IsolabilityResult
    from counterfault.io.plantfile import PlantFileError, load_plant, plant_from_data
    from counterfault.io.scenario import (
        Scenario,
        ScenarioError,
        build_case,
        load_scenario,
        parse_scenario,
    )
    from counterfault.plants import dc_motor
    from counterfault.responsibility.analysis import Explanation
    from counterfault.responsibility.case import Case, CaseError
    from counterfault.scm.interventions import (
        Fault,
        ReplaceMechanism,
        SetParameter,
        SetVariable,
        World,
    )
    from counterfault.scm.model import Plant
    from counterfault.sensors.measurement import SensorConfig
    from counterfault.sim.engine import Exogenous, SimOptions
    from counterfault.sim.result import BatchResult
    from counterfault.sim.stability import StabilityError

__all__ = sorted(_API) + ["__version__"]


def __dir__() -> list[str]:
    """The public names (tab completion lists the lazy ones too)."""
    return sorted(set(globals()) | set(_API))


def __getattr__(name: str) -> Any:
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'counterfault' has no attribute {name!r}")
