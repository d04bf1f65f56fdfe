"""Everything the commands check before they simulate a scenario, without simulating it.

:func:`check_scenario` builds what ``simulate`` and ``explain`` (and so ``reproduce`` and a
robustness study's nominal worlds) would hand the simulator, and runs the simulator's own
checks on it (:func:`counterfault.sim.preflight.check_run`: the dt stability check, sampling
periods that are whole numbers of steps, sensor names, the memory of the records).
``counterfault validate`` runs it, so a file that validates is not refused by a command
before its first step.  (What only a simulation can find, a state that stops being finite, is
found by the simulation.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.io.scenario import Scenario


def check_scenario(scenario: Scenario) -> dict[str, int]:
    """Raise :class:`~counterfault.io.scenario.ScenarioError` with the field and the command
    if a command would refuse ``scenario``; return the bytes of records per command."""
    from counterfault.io.scenario import Scenario, ScenarioError
    from counterfault.sim.preflight import InsufficientMemoryError, check_run

    if not isinstance(scenario, Scenario):
        raise TypeError(f"check_scenario: scenario must be a Scenario, got {scenario!r}")
    sc = scenario
    plant = sc.build_plant()
    common = dict(
        controller=sc.controller.build(),
        exogenous=sc.exogenous(),
        sensors=sc.sensors.build(),
        seeds=(sc.seed,),
        nominal=sc.nominal_parameters(plant),
    )
    out: dict[str, int] = {}

    def run(command: str, rate_field: str, **kw: object) -> None:
        try:
            out[command] = check_run(plant, **common, **kw)  # type: ignore[arg-type]
        except InsufficientMemoryError as exc:
            raise ScenarioError(f"{command}: {exc}") from None
        except ValueError as exc:
            msg = str(exc)
            if msg.startswith("record_rate:"):
                msg = rate_field + msg.removeprefix("record_rate")
            raise ScenarioError(f"{command}: {msg}") from None

    run(
        "simulate", "simulation.record_rate", worlds=[sc.factual_world(plant)], options=sc.options()
    )
    from counterfault.io.scenario import compares_nothing

    if sc.analysis is not None and not compares_nothing(sc):
        from counterfault.responsibility.worlds import comparison_worlds

        case = sc.case()
        worlds = comparison_worlds(case, case.factual, case.removals)
        sym = case.plant.symptoms
        run(
            "explain",
            "analysis.record_rate",
            worlds=worlds,
            options=case.options,
            reductions=sym.reductions(),
            symptom_params=sym.symptom_params(case.settings),
        )
    return out
