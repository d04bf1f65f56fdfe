"""Plant files: a plant declared in TOML, validated by pydantic (``extra="forbid"``), as a Plant.

A plant file declares parameters (unit, default, sign, source), inputs, states with derivative
expressions and initial-state rules, algebraic variables, faults (the mechanism each modifies,
unit, ``relative_to``, shape parameters, limit), sensors (rate, sigma, quantum), the loops a
controller closes (with the feed-forward design model), input roles, the uncertain parameters,
the states at which the dt check linearises, the symptoms (a built-in set, or declared events)
and the figure panels.  Every expression goes through the project's expression layer
(:mod:`counterfault.scm.expr`: parsed, validated, never executed as Python).  Every error
names the file and the field path.  See docs/plants.md.

Built-in plants (:func:`builtin_plants`): ``dc_motor`` (written in Python,
:mod:`counterfault.plants.dc_motor`) and ``three_tank`` (the file
``counterfault/plants/three_tank.toml``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from counterfault.scm.expr import LIBM, Expression, ExpressionError
from counterfault.scm.model import (
    Algebraic,
    Estimation,
    FaultDef,
    Input,
    Loop,
    Panel,
    Parameter,
    Plant,
    Sensor,
    State,
)


class PlantFileError(ValueError):
    """A plant file that cannot be used; the message names the file and the field path."""


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _expr(v: str) -> str:
    try:
        Expression(v)
    except ExpressionError as exc:
        raise ValueError(str(exc)) from None
    return v


class ParameterF(_M):
    default: float
    unit: str
    doc: str = ""
    sign: Literal["positive", "nonnegative", "any"] = "positive"
    source: str = ""


class InputF(_M):
    unit: str
    doc: str = ""


class StateF(_M):
    unit: str
    doc: str = ""
    derivative: str = Field(description="d(state)/dt as an expression")
    initial: str = Field("0.0", description="initial value: expression over parameters, inputs")

    _d = field_validator("derivative", "initial")(_expr)


class AlgebraicF(_M):
    unit: str
    doc: str = ""
    expr: str
    hold: bool = False

    _e = field_validator("expr")(_expr)


class FaultF(_M):
    description: str
    mechanism: str
    unit: str
    sign: Literal["positive", "nonnegative", "any"] = "nonnegative"
    relative_to: str | None = None
    shape: dict[str, str] = Field(default_factory=dict)
    limit: tuple[str, float] | None = None


class SensorF(_M):
    signal: str
    rate: float = Field(gt=0)
    sigma: float = Field(ge=0)
    unit: str
    quantum: float = Field(0.0, ge=0)


class LoopF(_M):
    actuator: str
    sensor: str
    feedforward: dict[Literal["acceleration", "velocity"], str] = Field(default_factory=dict)

    @field_validator("feedforward")
    @classmethod
    def _ff(cls, v: dict[str, str]) -> dict[str, str]:
        for e in v.values():
            _expr(e)
        return v


class PanelF(_M):
    ylabel: str
    channels: list[tuple[str, str]] = Field(min_length=1)
    offset: float = 0.0


class EventF(_M):
    event: str
    kind: Literal["above", "below", "saturated"]
    signal: str
    limit: float
    name: str
    margin: float = Field(ge=0)
    symptom: str
    words: str
    unit: str = ""


class SymptomsF(_M):
    builtin: Literal["dc_motor"] | None = Field(None, description="a built-in symptom set")
    events: list[EventF] = Field(default_factory=list)


class EstimationF(_M):
    """``[estimation]``: what estimation from a log needs (docs/plants.md, "Estimation")."""

    log_inputs: list[str] | None = Field(
        None,
        description="inputs a log must carry (default: every loop's actuator command)",
    )
    priors: dict[str, float] = Field(
        default_factory=dict,
        description="parameter -> relative half-width of the uniform healthy-value prior"
        " (default: every uncertain parameter at default_tolerance)",
    )
    default_tolerance: float = Field(0.25, ge=0.0, lt=1.0)
    channels: list[str] | None = Field(
        None, description="sensors the fit compares (default: those not reading an actuator)"
    )
    report: list[str] = Field(
        default_factory=list, description="hidden states reported over time with a band"
    )
    initial: list[str] = Field(
        default_factory=list, description="states whose initial value is estimated"
    )
    reduced_model: str | None = Field(
        None,
        description="a module with a hand-written reduced model (the fast path; see"
        " counterfault.plants.dc_motor_abduction), imported when a log is estimated",
    )
    substitute: list[str] = Field(
        default_factory=list,
        description="sensors (each reading a state) whose logged values stand in for their"
        " states in the generic estimator: fast states measured with little noise",
    )


class PlantF(_M):
    name: str
    doc: str = ""
    parameters: dict[str, ParameterF]
    inputs: dict[str, InputF]
    states: dict[str, StateF] = Field(min_length=1)
    algebraics: dict[str, AlgebraicF] = Field(default_factory=dict)
    faults: dict[str, FaultF] = Field(default_factory=dict)
    sensors: dict[str, SensorF] = Field(min_length=1)
    loops: list[LoopF] = Field(min_length=1)
    roles: dict[Literal["load", "ambient"], str] = Field(default_factory=dict)
    uncertain: list[str] = Field(default_factory=list)
    stiff_probes: list[dict[str, str]] = Field(
        default_factory=list,
        description="states at which the dt check linearises: state -> expression over"
        " parameters and inputs (default: the initial state)",
    )
    symptoms: SymptomsF = SymptomsF()
    estimation: EstimationF = EstimationF()
    panels: list[PanelF] = Field(default_factory=list)
    summary: dict[str, tuple[Literal["max", "rms"], str, float]] = Field(default_factory=dict)
    gates: list[str] = Field(
        default_factory=list,
        description="algebraics that simulation.hold_gates evaluates once per step",
    )

    @field_validator("stiff_probes")
    @classmethod
    def _probes(cls, v: list[dict[str, str]]) -> list[dict[str, str]]:
        for probe in v:
            for e in probe.values():
                _expr(e)
        return v


def _format(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            from counterfault.io.fields import unknown_field

            msg = unknown_field(PlantF, tuple(err["loc"]))
        given = err.get("input")
        shown = "" if isinstance(given, dict) else f" (got {given!r})"
        lines.append(f"{loc}: {msg}{shown}")
    return "\n".join(lines)


def _rule(src: str) -> Callable[[Mapping[str, float], Mapping[str, float]], float]:
    expr = Expression(src)

    def value(p: Mapping[str, float], u: Mapping[str, float]) -> float:
        return float(expr.evaluate({**p, **u}, LIBM))

    return value


def _check_names(f: PlantF) -> list[str]:
    """Every name each expression reads, with the field path of a wrong one."""
    params, inputs = set(f.parameters), set(f.inputs)
    variables = set(f.states) | set(f.algebraics)
    mech_names = params | inputs | variables | set(f.faults)
    const = params | inputs
    bad: list[str] = []

    def check(path: str, src: str, known: set[str]) -> None:
        unknown = [n for n in Expression(src).names if n not in known]
        if unknown:
            bad.append(f"{path}: reads unknown name(s) {unknown}")

    for n, s in f.states.items():
        check(f"states.{n}.derivative", s.derivative, mech_names)
        check(f"states.{n}.initial", s.initial, const)
    for n, a in f.algebraics.items():
        check(f"algebraics.{n}.expr", a.expr, mech_names)
    for i, lp in enumerate(f.loops):
        if lp.actuator not in inputs:
            bad.append(f"loops[{i}].actuator: {lp.actuator!r} is not an input")
        if lp.sensor not in f.sensors:
            bad.append(f"loops[{i}].sensor: {lp.sensor!r} is not a sensor")
        for term, e in lp.feedforward.items():
            check(f"loops[{i}].feedforward.{term}", e, params)
    for i, probe in enumerate(f.stiff_probes):
        for s, e in probe.items():
            if s not in f.states:
                bad.append(f"stiff_probes[{i}].{s}: not a state")
            check(f"stiff_probes[{i}].{s}", e, const)
    for n, fd in f.faults.items():
        if fd.mechanism not in variables:
            bad.append(f"faults.{n}.mechanism: {fd.mechanism!r} is not a state or algebraic")
    for n, s in f.sensors.items():
        if s.signal not in set(f.states) | inputs | set(f.algebraics):
            bad.append(f"sensors.{n}.signal: {s.signal!r} is not a state, input or algebraic")
    for i, p in enumerate(f.uncertain):
        if p not in params:
            bad.append(f"uncertain[{i}]: {p!r} is not a parameter")
    return bad


def _symptoms(f: PlantF) -> Any:
    sym = f.symptoms
    if sym.builtin is not None:
        if sym.events:
            raise ValueError("symptoms: give 'builtin' or 'events', not both")
        from counterfault.plants.dc_motor_symptoms import SYMPTOMS

        return SYMPTOMS
    if not sym.events:
        return None
    from counterfault.symptoms.events import ThresholdEvent, ThresholdSymptoms

    actuators = {lp.actuator for lp in f.loops}
    evs = []
    for i, e in enumerate(sym.events):
        ok = actuators if e.kind == "saturated" else set(f.states)
        if e.signal not in ok:
            what = "a loop's actuator" if e.kind == "saturated" else "a state"
            raise ValueError(f"symptoms.events[{i}].signal: {e.signal!r} is not {what}")
        evs.append(ThresholdEvent(**e.model_dump()))
    rate = f.sensors[f.loops[0].sensor].rate
    return ThresholdSymptoms(tuple(evs), rate)


def plant_from_data(data: Mapping[str, Any], source: str = "<plant>") -> Plant:
    """Build a plant from a dict of the plant-file schema (docs/plants.md), validated.

    Parameters
    ----------
    data : mapping
        The plant file's tables: ``name``, ``parameters``, ``inputs``, ``states``,
        ``algebraics``, ``faults``, ``sensors``, ``loops``, ``symptoms``, ``panels``, ...
    source : str, default "<plant>"
        Where the data came from, the first word of every error message.

    Returns
    -------
    Plant
        The plant, ready for a scenario (``parse_scenario({"plant": plant, ...})``) or
        :func:`counterfault.simulate`.

    Raises
    ------
    PlantFileError
        Every problem, naming ``source`` and the field path (``states.h.derivative: ...``).

    Examples
    --------
    >>> import counterfault as cf
    >>> cf.plant_from_data({"name": "x", "parameters": {}, "inputs": {}})  # doctest: +SKIP
    Traceback (most recent call last):
    PlantFileError: <plant>: invalid plant file ...
    """
    try:
        f = PlantF.model_validate(data)
    except ValidationError as exc:
        raise PlantFileError(f"{source}: invalid plant file\n{_format(exc)}") from None
    bad = _check_names(f)
    if bad:
        raise PlantFileError(f"{source}: invalid plant file\n" + "\n".join(bad))
    try:
        states = tuple(
            State(n, s.unit, s.doc, Expression(s.derivative)) for n, s in f.states.items()
        )
        initial = {n: _rule(s.initial) for n, s in f.states.items()}
        probes = [{s: Expression(e) for s, e in p.items()} for p in f.stiff_probes]

        def stiff_probes(p: Mapping[str, float], u: Mapping[str, float]) -> list[dict[str, float]]:
            vals = {**p, **u}
            if not probes:
                return [{n: initial[n](p, u) for n in f.states}]
            out = []
            for probe in probes:
                x = {n: initial[n](p, u) for n in f.states}
                x.update({s: float(e.evaluate(vals, LIBM)) for s, e in probe.items()})
                out.append(x)
            return out

        e = f.estimation
        return Plant(
            name=f.name,
            doc=f.doc,
            parameters=tuple(
                Parameter(n, p.default, p.unit, p.doc, p.sign, p.source)
                for n, p in f.parameters.items()
            ),
            inputs=tuple(Input(n, u.unit, u.doc) for n, u in f.inputs.items()),
            states=states,
            algebraics=tuple(
                Algebraic(n, a.unit, a.doc, Expression(a.expr), a.hold)
                for n, a in f.algebraics.items()
            ),
            faults=tuple(
                FaultDef(
                    n, d.description, d.mechanism, d.unit, d.sign, d.relative_to, d.shape, d.limit
                )
                for n, d in f.faults.items()
            ),
            sensors=tuple(
                Sensor(n, s.signal, s.rate, s.sigma, s.unit, s.quantum)
                for n, s in f.sensors.items()
            ),
            loops=tuple(Loop(lp.actuator, lp.sensor, dict(lp.feedforward)) for lp in f.loops),
            initial=initial,
            stiff_probes=stiff_probes,
            roles=dict(f.roles),
            uncertain=tuple(f.uncertain),
            symptoms=_symptoms(f),
            panels=tuple(Panel(p.ylabel, tuple(p.channels), p.offset) for p in f.panels),
            summary=dict(f.summary),
            gates=tuple(f.gates),
            estimation=Estimation(
                log_inputs=None if e.log_inputs is None else tuple(e.log_inputs),
                priors=dict(e.priors),
                default_tolerance=e.default_tolerance,
                channels=None if e.channels is None else tuple(e.channels),
                report=tuple(e.report),
                initial=tuple(e.initial),
                reduced_model=e.reduced_model,
                substitute=tuple(e.substitute),
            ),
        )
    except ValueError as exc:  # PlantError, a bad symptom declaration
        raise PlantFileError(f"{source}: invalid plant file\n{exc}") from None


def load_plant_file(path: str | Path) -> Plant:
    """Read and validate a plant file (TOML)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise PlantFileError(f"{p}: cannot read the plant file ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlantFileError(f"{p}: not valid TOML: {exc}") from None
    return plant_from_data(data, str(p))


def _three_tank(edition: str = "current") -> Plant:
    path = resources.files("counterfault") / "plants" / "three_tank.toml"
    return load_plant_file(Path(str(path)))


def builtin_plants() -> dict[str, Callable[..., Plant]]:
    """Built-in plant name -> factory (``factory(edition)``; only the motor has editions)."""
    from counterfault.plants import dc_motor

    return {"dc_motor": dc_motor, "three_tank": _three_tank}


def load_plant(spec: str, edition: str = "current") -> Plant:
    """A built-in plant by name, or the plant file at path ``spec``.

    Parameters
    ----------
    spec : str
        ``dc_motor``, ``three_tank``, or the path of a plant file (``*.toml``).
    edition : {"current", "older"}, default "current"
        The motor's datasheet edition (other plants have one).

    Returns
    -------
    Plant
        The plant.

    Raises
    ------
    PlantFileError
        Neither a built-in name nor a readable, valid plant file.

    Examples
    --------
    >>> from counterfault import load_plant
    >>> load_plant("three_tank").name
    'three_tank'
    """
    plants = builtin_plants()
    if spec in plants:
        return plants[spec](edition)
    if spec.endswith(".toml") or "/" in spec or "\\" in spec:
        return load_plant_file(spec)
    raise PlantFileError(
        f"{spec!r} is neither a built-in plant ({sorted(plants)}) nor a plant file (*.toml)"
    )
