"""The public entry points that take a scenario in any form (a Case, a Scenario, a file, a name).

They sit above ``counterfault.io`` (which reads files) and the domain (which takes a
:class:`~counterfault.responsibility.case.Case`), so neither has to know the other.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from counterfault.io.scenario import Scenario, load_scenario
from counterfault.responsibility import analysis
from counterfault.responsibility.analysis import Explanation
from counterfault.responsibility.case import Case

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.diagnosis.isolability import IsolabilityResult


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


def _plant_or_case(target: Any) -> Any:
    """A Plant (structural part only) or a Case (with the quantitative part) from any form:
    a Plant, a Case, a Scenario, a built-in plant or scenario name, a plant or scenario file."""
    from counterfault.scm.model import Plant

    if isinstance(target, (Plant, Case)):
        return target
    if isinstance(target, Scenario):
        return target.case()
    if not isinstance(target, (str, os.PathLike)):
        raise TypeError(
            "isolability: give a plant or a scenario (a Plant, a Case, a Scenario, a name or a"
            f" file), got {type(target).__name__}"
        )
    from counterfault.io.builtin import builtin_names
    from counterfault.io.plantfile import builtin_plants, load_plant_file

    spec = os.fspath(target)
    if spec in builtin_plants():
        return builtin_plants()[spec]()
    if spec in builtin_names():
        return load_scenario(spec).case()
    if os.path.isfile(spec):
        try:
            import tomllib
        except ModuleNotFoundError:  # pragma: no cover - Python 3.10
            import tomli as tomllib

        try:
            with open(spec, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{spec}: not valid TOML: {exc}") from None
        if "states" in data:  # a plant file declares states; a scenario never does
            return load_plant_file(spec)
        return load_scenario(spec).case()
    raise ValueError(
        f"{spec!r} is neither a built-in plant ({sorted(builtin_plants())}), a built-in scenario"
        f" ({builtin_names()}), nor a plant or scenario file"
    )


def isolability(
    target: Any,
    *,
    sensors: Sequence[str] | None = None,
    unknown_inputs: Sequence[str] = (),
    quantitative: bool = True,
    bin_seconds: float = 1.0,
    false_alarm: float = 0.01,
    detection: float = 0.99,
    progress: Callable[[int, int], None] | None = None,
) -> IsolabilityResult:
    """Which faults ``sensors`` (default all of the plant's) can detect and tell apart:
    an :class:`~counterfault.diagnosis.isolability.IsolabilityResult`.

    ``target`` is a plant (a Plant, a built-in plant name, a plant file: the structural part
    only) or a scenario (a Case, a Scenario, a built-in name, a file: the structural part for
    its plant, and, with ``quantitative``, the minimum detectable sizes and distinguishability
    for its experiment).  ``unknown_inputs`` are exogenous inputs not known to the diagnoser
    (e.g. an unmeasured load)."""
    from counterfault.diagnosis.isolability import analyse_case, structural

    obj = _plant_or_case(target)
    if isinstance(obj, Case):
        if quantitative:
            return analyse_case(
                obj,
                sensors,
                unknown_inputs,
                bin_seconds=bin_seconds,
                false_alarm=false_alarm,
                detection=detection,
                progress=progress,
            )
        from dataclasses import replace

        return replace(structural(obj.plant, sensors, unknown_inputs), scenario=obj.name)
    return structural(obj, sensors, unknown_inputs)
