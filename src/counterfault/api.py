"""The public entry points that take a scenario in any form (a Case, a Scenario, a file, a name).

They sit above ``counterfault.io`` (which reads files) and the domain (which takes a
:class:`~counterfault.responsibility.case.Case`), so neither has to know the other.  One
calling convention: every function takes the scenario first, as a built-in name, the path of
a scenario file, a :class:`~counterfault.io.scenario.Scenario` or a runtime
:class:`~counterfault.responsibility.case.Case`; a measured log as a
:class:`~counterfault.abduction.log.Log`, a pandas DataFrame or a CSV/Parquet file.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, Literal, overload

from counterfault.io.scenario import Scenario, ScenarioError, load_scenario
from counterfault.responsibility import analysis
from counterfault.responsibility.analysis import Explanation
from counterfault.responsibility.case import Case, CaseError

if TYPE_CHECKING:  # pragma: no cover
    from typing import TypeAlias

    import pandas as pd

    from counterfault.abduction.counterfactual import LogExplanation
    from counterfault.abduction.estimate import Estimate
    from counterfault.abduction.log import Log
    from counterfault.attribution.analysis import Attribution
    from counterfault.attribution.coalitions import AttributionSetup
    from counterfault.diagnosis.diagnose import Diagnosis
    from counterfault.diagnosis.isolability import IsolabilityResult
    from counterfault.scm.model import Plant
    from counterfault.sim.result import BatchResult

    #: what every entry point takes as its scenario
    ScenarioLike: TypeAlias = Case | Scenario | str | os.PathLike[str]
    #: what every entry point takes as a measured log
    LogLike: TypeAlias = Log | pd.DataFrame | str | os.PathLike[str]
    #: removal sets: a mode, or fault sets (a set given as one fault id or a sequence of ids)
    Removals: TypeAlias = (
        Literal["each_active", "each_candidate", "all_subsets"] | Sequence[str | Sequence[str]]
    )

_FORMS = "a Case, a Scenario, a scenario file (str or os.PathLike) or a built-in scenario name"


def _number(name: str, v: Any) -> float:
    """``v`` as a float, or a TypeError naming ``name`` and the accepted types."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"{name} must be a number (int or float), got {type(v).__name__}")
    return float(v)


def _scenario(scenario: Any, what: str = "scenario") -> Case | Scenario:
    """A Case or a Scenario from any accepted form (a TypeError names the forms)."""
    if isinstance(scenario, (Case, Scenario)):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    raise TypeError(f"{what} must be {_FORMS}, got {type(scenario).__name__}")


def _removal_data(removals: Any) -> Any:
    """``removals`` as the scenario file holds it (a mode or a list of lists of ids)."""
    if isinstance(removals, str):
        return removals
    if not isinstance(removals, Sequence):
        raise TypeError(
            "removals must be 'each_active', 'each_candidate', 'all_subsets' or a sequence of"
            f" fault sets (each a fault id or a sequence of ids), got {type(removals).__name__}"
        )
    out = []
    for i, r in enumerate(removals):
        if isinstance(r, str):
            out.append([r])
        elif isinstance(r, Sequence) and all(isinstance(f, str) for f in r):
            out.append(list(r))
        else:
            raise TypeError(
                f"removals[{i}] must be a fault id (str) or a sequence of fault ids, got {r!r}"
            )
    return out


def case_of(
    scenario: ScenarioLike,
    *,
    duration: float | None = None,
    removals: Removals | None = None,
) -> Case:
    """The runtime case of a scenario in any form, optionally with another duration or other
    removal sets.

    Parameters
    ----------
    scenario : Case, Scenario, str or os.PathLike
        A case (returned as it is unless changed), a scenario, a scenario file or a built-in
        scenario name.
    duration : float, optional
        Simulated time [s] in place of the scenario's (validated as the file's field is).
    removals : str or sequence, optional
        The worlds to compare in place of ``[analysis] removals``: ``"each_active"``,
        ``"each_candidate"``, ``"all_subsets"``, or fault sets (``[("FMF1",), ("FEF4",
        "FMF1")]``; a set of one fault may be given as its id).

    Returns
    -------
    Case
        The case :func:`explain` and :func:`attribute` compare.

    Raises
    ------
    TypeError
        ``scenario``, ``duration`` or ``removals`` of a type not listed here.
    ScenarioError
        A scenario or change the file would refuse (the message names the field), or a
        scenario without an ``[analysis]`` section.
    CaseError
        A change a Case refuses (``removals[0][0]: 'X' is not a fault of dc_motor``).

    Examples
    --------
    >>> from counterfault import case_of
    >>> case_of("overheating", duration=5.0, removals=["FMF1"]).removals
    (('FMF1',),)
    """
    sc = _scenario(scenario)
    if duration is not None:
        duration = _number("duration", duration)
    data = _removal_data(removals) if removals is not None else None
    if isinstance(sc, Scenario):
        changes: dict[str, Any] = {}
        if duration is not None:
            changes["duration"] = duration
        if data is not None:
            if sc.analysis is None:
                raise ScenarioError(
                    f"analysis: scenario {sc.name!r} has no [analysis] section to change the"
                    " removals of"
                )
            changes["analysis"] = sc.analysis.replace(removals=data)
        return (sc.replace(**changes) if changes else sc).case()
    case = sc
    if duration is not None:
        if not (math.isfinite(duration) and duration >= case.options.dt):
            raise CaseError(
                f"duration: {duration!r} s must be finite and at least one step (dt ="
                f" {case.options.dt!r} s)"
            )
        case = replace(case, options=replace(case.options, duration=duration))
    if data is not None:
        from counterfault.responsibility.worlds import removal_sets

        sets = removal_sets(case.plant, [f.id for f in case.factual.faults], data)
        case = replace(case, removals=sets)
    return case


def _log_from_frame(frame: Any, plant: Plant, columns: Any) -> Log:
    """Read a pandas DataFrame as a log file is read (the same checks, the same messages)."""
    import tempfile
    from pathlib import Path

    from counterfault.abduction.log import LogError
    from counterfault.io.log import read_log

    try:  # Parquet keeps every bit and is fast; CSV (repr floats) where pyarrow is missing
        import pyarrow  # noqa: F401

        suffix = ".parquet"
    except ImportError:
        suffix = ".csv"
    with tempfile.TemporaryDirectory(prefix="counterfault-log-") as d:
        path = Path(d) / f"log{suffix}"
        if suffix == ".parquet":
            frame.to_parquet(path, index=False)
        else:
            frame.to_csv(path, index=False)
        try:
            log = read_log(path, plant, columns=columns)
        except LogError as exc:
            raise LogError(str(exc).replace(str(path), "log (DataFrame)")) from None
    return replace(log, source="log (DataFrame)")


def _is_frame(x: Any) -> bool:
    pd = sys.modules.get("pandas")
    return pd is not None and isinstance(x, pd.DataFrame)


def _checked_log(log: Any, case: Case, columns: Any = None, what: str = "log") -> Log:
    """The log (read if a path or a DataFrame), checked against what the case needs: the
    plant's channels, the case's duration, a controlled-output rate that can serve the
    controller."""
    from counterfault.abduction.log import Log

    if isinstance(log, (str, os.PathLike)):
        from pathlib import Path

        from counterfault.io.log import read_log

        log = read_log(Path(log), case.plant, columns=columns)
    elif _is_frame(log):
        log = _log_from_frame(log, case.plant, columns)
    elif not isinstance(log, Log):
        raise TypeError(
            f"{what} must be a Log, a pandas DataFrame or a CSV/Parquet file (str or"
            f" os.PathLike), got {type(log).__name__}"
        )
    elif columns is not None:
        raise ValueError("columns applies to a log file or a DataFrame, not to a Log object")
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
    ab = getattr(scenario, "abduction", None)
    if ab is None:
        return {}
    opts: dict[str, Any] = {
        "tolerances": dict(ab.priors),
        "bin_width": ab.bin_width,
        "adequacy_limit": ab.adequacy_limit,
        "structure_limit": ab.structure_limit,
    }
    if ab.method != "auto":
        opts["method"] = ab.method
    if ab.fit_onsets:
        opts["fit_onsets"] = tuple(ab.fit_onsets)
    return opts


def _merged(base: Mapping[str, float], given: Any, plant: Plant, name: str) -> dict[str, float]:
    """``given`` merged over ``base`` (every name a parameter of the plant)."""
    if not isinstance(given, Mapping):
        raise TypeError(
            f"{name} must be a mapping of parameter names to numbers, got {type(given).__name__}"
        )
    unknown = [k for k in given if k not in plant.parameter_names]
    if unknown:
        raise ValueError(
            f"{name}: unknown parameter(s) {unknown}; known: {sorted(plant.parameter_names)}"
        )
    out = dict(base)
    for k, v in given.items():
        out[k] = _number(f"{name}[{k!r}]", v)
    return out


def abduce(
    scenario: ScenarioLike,
    log: LogLike,
    *,
    columns: Any = None,
    healthy_log: LogLike | None = None,
    duration: float | None = None,
    **options: Any,
) -> Estimate:
    """Estimate the factual plant of a scenario from a measured log.

    Effective parameters, fault magnitudes (effective vs healthy value), the hidden winding
    temperature T_w(t) and the fit, with their uncertainty (see docs/abduction.md).

    Parameters
    ----------
    scenario : Case, Scenario, str or os.PathLike
        The scenario in any form (its faults are the candidates).
    log : Log, pandas.DataFrame, str or os.PathLike
        The measured log; a file or a DataFrame is read as ``counterfault simulate`` writes
        a trajectory, or through ``columns``.
    columns : str, os.PathLike or ColumnMap, optional
        The column map of a foreign log (docs/abduction.md).
    healthy_log : same forms as ``log``, optional
        A log of the same test while the plant was healthy: its estimate becomes the
        healthy-value prior.
    duration : float, optional
        The scenario's duration [s] in place of its own (the log must cover it).
    **options
        Override the scenario's ``[abduction]`` section: ``tolerances`` (mapping),
        ``bin_width`` [s], ``adequacy_limit``.

    Returns
    -------
    Estimate
        The estimate (``.to_frame()``, ``.plot()``, ``.adequate``).

    Raises
    ------
    TypeError
        ``scenario`` or ``log`` of another type.
    LogError
        A log that does not fit the plant (the message names the column and the row).
    AbductionError
        A plant without a reduced model, or a healthy log the model does not explain.

    Examples
    --------
    >>> import counterfault as cf
    >>> sc = cf.load_scenario("overheating").replace(duration=60.0)
    >>> log = cf.simulate(sc).frame()          # doctest: +SKIP
    >>> cf.abduce(sc, log).adequate            # doctest: +SKIP
    True
    """
    from counterfault.abduction.estimate import abduce as _abduce

    source = _scenario(scenario)
    case = case_of(source, duration=duration)
    opts = _abduction_options(source) | options
    if healthy_log is not None:
        opts["healthy_log"] = _log_of(healthy_log, case, columns, "healthy_log")
    return _abduce(case, _log_of(log, case, columns), **opts)


def diagnose(
    scenario: ScenarioLike,
    log: LogLike,
    *,
    columns: Any = None,
    healthy_log: LogLike | None = None,
    max_faults: int = 2,
    **options: Any,
) -> Diagnosis:
    """Diagnose a measured log: is anything wrong, which of the plant's faults, and what the
    sensors cannot tell apart (docs/diagnosis.md).

    Parameters
    ----------
    scenario : Case, Scenario, str or os.PathLike
        The test protocol (its faults are ignored: every fault of the plant is a candidate).
    log : Log, pandas.DataFrame, str or os.PathLike
        The measured log, read as :func:`abduce` reads it.
    columns : str, os.PathLike or ColumnMap, optional
        The column map of a foreign log.
    healthy_log : same forms as ``log``, optional
        A log of the same test while healthy: its estimate becomes the healthy-value prior.
    max_faults : int, default 2
        The largest fault set tried.
    **options
        As :func:`counterfault.diagnosis.diagnose.diagnose` (``prior_probability``,
        ``calibration_logs_n``, ``calibration``, ``method``, ...); the scenario's
        ``[abduction]`` section gives ``tolerances``, ``bin_width``, ``adequacy_limit`` and
        ``method`` where these are not given.

    Returns
    -------
    Diagnosis
        Detection, hypotheses with posteriors, marginals, the most probable set, the 95 %
        credible set, isolability, ``explained``.

    Examples
    --------
    >>> import counterfault as cf
    >>> d = cf.diagnose("overheating", "log.parquet")   # doctest: +SKIP
    >>> d.map                                           # doctest: +SKIP
    ('FMF1',)
    """
    from counterfault.diagnosis.diagnose import diagnose as _diagnose

    source = _scenario(scenario)
    case = case_of(source)
    opts = _abduction_options(source) | options  # the scenario's method, unless given
    opts.pop("structure_limit", None)  # a diagnosis judges its hypotheses by its own rules
    if healthy_log is not None:
        opts["healthy_log"] = _log_of(healthy_log, case, columns, "healthy_log")
    return _diagnose(case, _log_of(log, case, columns), max_faults=max_faults, **opts)


@overload
def explain(
    scenario: ScenarioLike,
    *,
    log: None = None,
    columns: Any = None,
    samples: int = 16,
    healthy_log: None = None,
    dt: float | None = None,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    parameters: Mapping[str, float] | None = None,
    counterfactual_parameters: Mapping[str, float] | None = None,
    seed: int | None = None,
    duration: float | None = None,
    removals: Removals | None = None,
) -> Explanation: ...


@overload
def explain(
    scenario: ScenarioLike,
    *,
    log: LogLike,
    columns: Any = None,
    samples: int = 16,
    healthy_log: LogLike | None = None,
    dt: None = None,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    parameters: None = None,
    counterfactual_parameters: None = None,
    seed: int | None = None,
    duration: float | None = None,
    removals: Removals | None = None,
) -> LogExplanation: ...


def explain(
    scenario: ScenarioLike,
    *,
    log: LogLike | None = None,
    columns: Any = None,
    samples: int = 16,
    healthy_log: LogLike | None = None,
    dt: float | None = None,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    parameters: Mapping[str, float] | None = None,
    counterfactual_parameters: Mapping[str, float] | None = None,
    seed: int | None = None,
    duration: float | None = None,
    removals: Removals | None = None,
) -> Explanation | LogExplanation:
    """Compare the factual world with each removal world ``do(S = 0)`` and give verdicts.

    Parameters
    ----------
    scenario : Case, Scenario, str or os.PathLike
        The scenario in any form: ``explain("overheating")``, ``explain("my.toml")``,
        ``explain(scenario)``, ``explain(case)``.
    log : Log, pandas.DataFrame, str or os.PathLike, optional
        A measured log: the factual plant is first estimated from it (:func:`abduce`) and
        the result is a :class:`~counterfault.abduction.counterfactual.LogExplanation`
        whose verdicts carry a probability over ``samples`` posterior draws.
    columns : optional
        The column map of a foreign log file or DataFrame.
    samples : int, default 16
        Posterior draws (with ``log``).
    healthy_log : same forms as ``log``, optional
        A log of the healthy plant (with ``log``; see :func:`abduce`).
    dt : float, optional
        RK4 step [s] in place of the scenario's (without ``log``).
    record_rate : float or None, optional
        Storage rate of the trajectories [Hz]; None records none (faster); default the
        scenario's ``[analysis] record_rate``.
    progress : callable, optional
        ``progress(done, total)`` after each block of steps.
    parameters : mapping of str to float, optional
        Parameter values [SI] of the factual (real) plant, merged over the scenario's; the
        controller keeps the scenario's design values (to change those, use
        ``Scenario.with_parameters``).
    counterfactual_parameters : mapping of str to float, optional
        The analyst's model for the removal worlds, merged over the scenario's nominal
        parameters; a ``model:factual`` world is added beside the real one.
    seed : int, optional
        Noise seed in place of the scenario's.
    duration : float, optional
        Simulated time [s] in place of the scenario's.
    removals : str or sequence, optional
        The worlds to compare in place of ``[analysis] removals`` (see :func:`case_of`).

    Returns
    -------
    Explanation or LogExplanation
        The worlds with their scores and events, and the verdicts (``.worlds``,
        ``.verdicts``, ``.to_frame()``, ``.verdicts_frame()``, ``.plot()``).

    Raises
    ------
    TypeError
        An argument of a type not listed here (the message names it and the accepted types).
    ScenarioError
        A scenario (or change) the file would refuse; the message names the field.
    ValueError
        An unknown parameter name, or ``dt``/``parameters`` given with ``log``.
    StabilityError
        A ``dt`` beyond the RK4 stability bound of a world.

    Examples
    --------
    >>> import counterfault as cf
    >>> ex = cf.explain("overheating", duration=5.0, record_rate=None)
    >>> ex.world("FMF1").removed
    ('FMF1',)
    """
    if isinstance(samples, bool) or not isinstance(samples, int):
        raise TypeError(f"samples must be an int, got {type(samples).__name__}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise TypeError(f"seed must be an int or None, got {type(seed).__name__}")
    if dt is not None:
        dt = _number("dt", dt)
    if record_rate not in (None, "analysis"):
        record_rate = _number("record_rate", record_rate)
    source = _scenario(scenario)
    case = case_of(source, duration=duration, removals=removals)
    if log is not None:
        from counterfault.abduction.counterfactual import explain_log

        if parameters is not None or counterfactual_parameters is not None or dt is not None:
            raise ValueError("with log=..., dt, parameters and counterfactual_parameters are fixed")
        opts = _abduction_options(source)
        if healthy_log is not None:
            opts["healthy_log"] = _log_of(healthy_log, case, columns, "healthy_log")
        return explain_log(
            case,
            _log_of(log, case, columns),
            samples=samples,
            record_rate=record_rate,
            progress=progress,
            seed=seed,
            **opts,
        )
    if healthy_log is not None:
        raise ValueError("healthy_log applies with log=... only")
    if parameters is not None:
        parameters = _merged(case.factual.parameters, parameters, case.plant, "parameters")
    if counterfactual_parameters is not None:
        counterfactual_parameters = _merged(
            case.nominal, counterfactual_parameters, case.plant, "counterfactual_parameters"
        )
    return analysis.explain(
        case,
        dt=dt,
        record_rate=record_rate,
        progress=progress,
        parameters=parameters,
        counterfactual_parameters=counterfactual_parameters,
        seed=seed,
    )


def simulate(
    scenario: ScenarioLike | Plant,
    worlds: Any = None,
    /,
    *,
    duration: float | None = None,
    parameters: Mapping[str, float] | None = None,
    record_rate: float | None | str = "scenario",
    dt: float | None = None,
    seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    **engine_options: Any,
) -> BatchResult:
    """Simulate a scenario's factual world (or, given a Plant, worlds you built).

    Parameters
    ----------
    scenario : Case, Scenario, str, os.PathLike or Plant
        The scenario in any form; or a :class:`~counterfault.scm.model.Plant`, in which case
        this is :func:`counterfault.sim.engine.simulate` (``worlds`` and the engine's
        keyword arguments: ``options``, ``exogenous``, ``controller``, ...).
    worlds : optional
        With a scenario: ``None`` or ``"factual"`` (the factual world alone), or
        ``"comparison"`` (the factual world and every removal world of its ``[analysis]``).
        With a Plant: the sequence of :class:`~counterfault.scm.interventions.World`.
    duration : float, optional
        Simulated time [s] in place of the scenario's.
    parameters : mapping of str to float, optional
        Parameter values [SI] of the factual world, merged over the scenario's.
    record_rate : float or None, optional
        Storage rate [Hz] in place of the scenario's ``[simulation] record_rate``.
    dt : float, optional
        RK4 step [s] in place of the scenario's.
    seed : int, optional
        Noise seed in place of the scenario's.
    progress : callable, optional
        ``progress(done, total)`` after each block of steps.
    **engine_options
        With a Plant only: passed to :func:`counterfault.sim.engine.simulate`.

    Returns
    -------
    BatchResult
        The trajectories (``.frame(world)``, ``.to_pandas()``, ``.to_xarray()``,
        ``.plot()``), reductions and final states.

    Raises
    ------
    TypeError
        An argument of a type not listed here.
    ScenarioError
        A scenario (or change) the file would refuse; the message names the field.
    StabilityError
        A ``dt`` beyond the RK4 stability bound.

    Examples
    --------
    >>> import counterfault as cf
    >>> res = cf.simulate("overheating", duration=1.0)
    >>> res.names
    ('factual',)
    """
    from counterfault.scm.model import Plant
    from counterfault.sim.engine import simulate as run

    if isinstance(scenario, Plant):
        given = dict(duration=duration, parameters=parameters, dt=dt, seed=seed)
        bad = [k for k, v in given.items() if v is not None]
        if record_rate != "scenario":
            bad.append("record_rate")
        if bad:
            raise TypeError(
                f"simulate(plant, worlds, ...) takes the engine's options (options=SimOptions"
                f"(...)), not {bad}: those apply to a scenario"
            )
        if worlds is None:
            raise TypeError("simulate(plant, worlds, ...): worlds (a sequence of World) is missing")
        return run(scenario, worlds, progress=progress, **engine_options)
    if engine_options:
        raise TypeError(
            f"simulate(scenario, ...) got unexpected keyword argument(s) {sorted(engine_options)};"
            " the engine's options apply to simulate(plant, worlds, ...)"
        )
    if worlds not in (None, "factual", "comparison"):
        raise TypeError(
            "worlds must be None, 'factual' or 'comparison' when simulating a scenario (a"
            f" sequence of World goes with a Plant), got {worlds!r}"
        )
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise TypeError(f"seed must be an int or None, got {type(seed).__name__}")
    source = _scenario(scenario)
    if isinstance(source, Scenario) and duration is not None:
        source = source.replace(duration=_number("duration", duration))
        duration = None
    removals: tuple[tuple[str, ...], ...] = ()
    if isinstance(source, Scenario) and worlds != "comparison":
        plant = source.build_plant()
        factual = source.factual_world(plant)
        controller: Any = source.controller.build()
        exogenous, opts = source.exogenous(), source.options()
        sensors, nominal = source.sensors.build(), source.nominal_parameters(plant)
        default_seed = source.seed
    else:
        case = case_of(source, duration=duration)
        plant, factual, removals = case.plant, case.factual, case.removals
        opts = case.options
        if isinstance(source, Scenario):  # the [simulation] rate, not the analysis one
            opts = replace(opts, record_rate=source.simulation.record_rate)
        controller, exogenous, sensors = case.controller, case.exogenous, case.sensors
        nominal = dict(case.nominal)
        default_seed = case.seed
    if record_rate != "scenario":
        rate = None if record_rate is None else _number("record_rate", record_rate)
        opts = replace(opts, record_rate=rate)
    if dt is not None:
        opts = replace(opts, dt=_number("dt", dt))
    if parameters is not None:
        factual = replace(
            factual, parameters=_merged(factual.parameters, parameters, plant, "parameters")
        )
        factual.validate(plant)
    ws = [factual]
    if worlds == "comparison":
        from counterfault.responsibility.worlds import counterfactual_worlds

        ws = counterfactual_worlds(factual, removals)
    return run(
        plant,
        ws,
        controller=controller,
        exogenous=exogenous,
        options=opts,
        sensors=sensors,
        nominal=nominal,
        seeds=(default_seed if seed is None else seed,),
        progress=progress,
    )


def attribute(
    scenario: ScenarioLike | AttributionSetup,
    faults: Sequence[str] | None = None,
    *,
    definition: Literal["modified", "updated", "original"] = "modified",
    windows: bool = False,
    window_score: str | None = None,
    n_windows: int = 10,
    dt: float | None = None,
    duration: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Attribution:
    """Attribute every score and event among interacting faults (all 2^n coalition worlds).

    Parameters
    ----------
    scenario : Case, Scenario, str, os.PathLike or AttributionSetup
        The scenario in any form.
    faults : sequence of str, optional
        The candidate faults (default: the factual world's active faults).
    definition : {"modified", "updated", "original"}, default "modified"
        The Halpern-Pearl definition of actual cause.
    windows : bool, default False
        Also the points of no return and the attribution over time (more batches).
    window_score : str, optional
        The score attributed over time (default: the plant's first headline score).
    n_windows : int, default 10
        Windows of the run (with ``windows``).
    dt : float, optional
        RK4 step [s] in place of the scenario's.
    duration : float, optional
        Simulated time [s] in place of the scenario's.
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    Attribution
        Shapley and Banzhaf values, interactions, actual causes and responsibility
        (``.to_frame(kind)``, ``.plot()``).

    Raises
    ------
    TypeError
        ``scenario`` or ``faults`` of another type.
    ValueError
        An unknown or inactive candidate fault, or too many (the message says which).

    Examples
    --------
    >>> import counterfault as cf
    >>> a = cf.attribute("overheating", duration=5.0)
    >>> a.faults
    ('FEF4', 'FMF1')
    """
    from counterfault.attribution.analysis import attribute as _attribute
    from counterfault.attribution.coalitions import AttributionSetup

    if isinstance(scenario, AttributionSetup):
        if duration is not None or dt is not None:
            raise TypeError("duration and dt apply to a scenario, not to an AttributionSetup")
        setup = scenario
    else:
        setup = AttributionSetup.from_case(
            case_of(scenario, duration=duration), dt=None if dt is None else _number("dt", dt)
        )
    if faults is not None:
        if isinstance(faults, str):
            faults = [faults]
        if not isinstance(faults, Sequence) or not all(isinstance(f, str) for f in faults):
            raise TypeError(f"faults must be a sequence of fault ids (str), got {faults!r}")
    return _attribute(
        setup,
        faults,
        definition=definition,
        windows=windows,
        window_score=window_score,
        n_windows=n_windows,
        progress=progress,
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
    rates: float | Mapping[str, float] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> IsolabilityResult:
    """Which faults ``sensors`` (default all of the plant's) can detect and tell apart:
    an :class:`~counterfault.diagnosis.isolability.IsolabilityResult`.

    ``target`` is a plant (a Plant, a built-in plant name, a plant file: the structural part
    only) or a scenario (a Case, a Scenario, a built-in name, a file: the structural part for
    its plant, and, with ``quantitative``, the minimum detectable sizes and distinguishability
    for its experiment).  ``unknown_inputs`` are exogenous inputs not known to the diagnoser
    (e.g. an unmeasured load); ``rates`` [Hz] the rate at which a log holds the sensors (one
    number, or per sensor; at most each sensor's own, the default): the sizes of a log kept
    slower than its sensors."""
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
                rates=rates,
                progress=progress,
            )
        from dataclasses import replace

        return replace(structural(obj.plant, sensors, unknown_inputs), scenario=obj.name)
    return structural(obj, sensors, unknown_inputs)
