"""The public entry points that take a scenario in any form (a Case, a Scenario, a file, a name).

They sit above ``counterfault.io`` (which reads files) and the domain (which takes a
:class:`~counterfault.responsibility.case.Case`), so neither has to know the other.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any

from counterfault.io.scenario import Scenario, load_scenario
from counterfault.responsibility import analysis
from counterfault.responsibility.analysis import Explanation
from counterfault.responsibility.case import Case


def case_of(scenario: Case | Scenario | str | os.PathLike[str]) -> Case:
    """The case of a Case (itself), a Scenario, a scenario file or a built-in scenario name."""
    if isinstance(scenario, Case):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        scenario = load_scenario(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(
            "scenario must be a Case, a Scenario, a scenario file or a built-in scenario name,"
            f" got {type(scenario).__name__}"
        )
    return scenario.case()


def _checked_log(log: Any, case: Case, columns: Any = None) -> Any:
    """The log (read if a path), checked against what the case needs: the plant's channels,
    the case's duration, a controlled-output rate that can serve the controller."""
    if isinstance(log, (str, os.PathLike)):
        from counterfault.io.log import read_log

        log = read_log(log, case.plant, columns=columns)
    elif columns is not None:
        raise ValueError("columns applies to a log file, not to a Log object")
    plant = case.plant
    # the reduced model reads the controlled channel at the controller's rate; the generic
    # estimator bins whatever rate a channel has
    fast = plant.estimation.reduced_model is not None
    log.check(
        plant,
        duration=case.options.t0 + case.options.duration,
        controller_rate=plant.sensor(plant.controlled).rate if fast else None,
        require=[s.name for s in plant.sensors],
    )
    return log


_log_of = _checked_log


def _abduction_options(scenario: Any) -> dict[str, Any]:
    if isinstance(scenario, (str, os.PathLike)):
        scenario = load_scenario(scenario)
    ab = getattr(scenario, "abduction", None)
    if ab is None:
        return {}
    return {
        "tolerances": dict(ab.priors),
        "bin_width": ab.bin_width,
        "adequacy_limit": ab.adequacy_limit,
    }


def abduce(
    scenario: Case | Scenario | str | os.PathLike[str],
    log: Any,
    *,
    columns: Any = None,
    healthy_log: Any = None,
    **options: Any,
):
    """Estimate the factual plant of a scenario (any form) from a measured log (a
    :class:`~counterfault.abduction.log.Log` or a CSV/Parquet file, ``columns`` its column map):
    effective parameters, fault magnitudes (effective vs healthy), hidden T_w(t), fit.
    ``options`` override the scenario's ``[abduction]`` section (``tolerances``,
    ``bin_width``, ``adequacy_limit``).  ``healthy_log`` (same forms, same ``columns``): a log
    of the same test while the plant was healthy, whose estimate becomes the healthy-value
    prior."""
    from counterfault.abduction.estimate import abduce as _abduce

    case = case_of(scenario)
    opts = _abduction_options(scenario) | options
    if healthy_log is not None:
        opts["healthy_log"] = _log_of(healthy_log, case, columns)
    return _abduce(case, _log_of(log, case, columns), **opts)


def explain(
    scenario: Case | Scenario | str | os.PathLike[str],
    *,
    log: Any = None,
    columns: Any = None,
    samples: int = 16,
    healthy_log: Any = None,
    dt: float | None = None,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    parameters: Mapping[str, float] | None = None,
    counterfactual_parameters: Mapping[str, float] | None = None,
    seed: int | None = None,
) -> Explanation:
    """:func:`counterfault.responsibility.analysis.explain` of a case given in any form:
    ``explain("overheating")``, ``explain("my.toml")``, ``explain(scenario)``.

    With ``log`` (a Log or a CSV/Parquet file; ``columns`` its column map) the factual plant is
    first estimated from the measured log and the result is a
    :class:`~counterfault.abduction.counterfactual.LogExplanation` whose verdicts carry a
    probability over ``samples`` posterior draws."""
    if log is not None:
        from counterfault.abduction.counterfactual import explain_log

        if parameters is not None or counterfactual_parameters is not None or dt is not None:
            raise ValueError("with log=..., dt, parameters and counterfactual_parameters are fixed")
        case = case_of(scenario)
        opts = _abduction_options(scenario)
        if healthy_log is not None:
            opts["healthy_log"] = _log_of(healthy_log, case, columns)
        return explain_log(
            case,
            _log_of(log, case, columns),
            samples=samples,
            record_rate=record_rate,
            progress=progress,
            seed=seed,
            **opts,
        )
    return analysis.explain(
        case_of(scenario),
        dt=dt,
        record_rate=record_rate,
        progress=progress,
        parameters=parameters,
        counterfactual_parameters=counterfactual_parameters,
        seed=seed,
    )
