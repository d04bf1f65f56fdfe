"""Everything the commands check before they simulate a scenario, and their first steps.

:func:`check_scenario` builds what ``simulate`` and ``explain`` (and so ``reproduce`` and a
robustness study's nominal worlds) would hand the simulator, and runs the simulator's own
checks on it (:func:`counterfault.sim.preflight.check_run`: the dt stability check, sampling
periods that are whole numbers of steps, sensor names, the memory of the records).
``counterfault validate`` runs it, so a file that validates is not refused by a command
before its first step.

It then simulates the first :data:`FIRST_STEPS` steps of the factual world and of the worlds
``explain`` compares it with (no records: milliseconds once the kernel is compiled, and the
commands compile the same kernel), so that what makes a run diverge at once is refused here
as a command would refuse it: a replaced mechanism that divides by zero or overflows ``exp``
at the start, an initial state outside the physical range (a negative absolute temperature,
an absurd speed), a load of absurd magnitude.  What develops only later in a run is found
by the run itself (its message names the time and the states).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.io.scenario import Scenario


#: the steps of each world that :func:`check_scenario` simulates (0.1 s of the motor at
#: dt = 1e-4 s, 10 s of the tank at 0.01 s)
FIRST_STEPS = 1000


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
        controller=sc.controller.build(plant),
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

    factual = sc.factual_world(plant)
    run("simulate", "simulation.record_rate", worlds=[factual], options=sc.options())
    first: dict[str, Any] = {"worlds": [factual], "options": sc.options()}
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
        # the factual world and every world it is compared with, in explain's kernel
        first = {
            "worlds": list(worlds),
            "options": case.options,
            "reductions": sym.reductions(),
            "symptom_params": sym.symptom_params(case.settings),
        }
    _first_steps(plant, sc, common, **first)
    return out


def _first_steps(
    plant: Any, sc: Scenario, common: dict[str, Any], worlds: list[Any], options: Any, **kw: Any
) -> None:
    """Simulate the first :data:`FIRST_STEPS` steps of ``worlds`` (the factual one, and those
    ``explain`` compares it with, with its reductions: the kernel ``explain`` compiles); a
    state that stops being finite there is refused as every command would refuse it."""
    import warnings
    from dataclasses import replace

    from counterfault.io.scenario import ScenarioError
    from counterfault.sim.divergence import NonFiniteStateError
    from counterfault.sim.engine import simulate

    steps = min(FIRST_STEPS, max(1, int(round(options.duration / options.dt))))
    opts = replace(options, duration=steps * options.dt, record_rate=None)
    try:
        with warnings.catch_warnings():  # an allowed unstable dt was reported above
            warnings.simplefilter("ignore", RuntimeWarning)
            simulate(plant, worlds, options=opts, **common, **kw)
    except NonFiniteStateError as exc:
        raise ScenarioError(f"simulate: within the first {steps} steps: {exc}") from None
