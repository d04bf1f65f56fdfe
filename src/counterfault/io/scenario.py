"""Scenario files: TOML validated by pydantic (``extra="forbid"``), turned into runtime objects.

A scenario names a plant, overrides parameters, sets the controller, the reference, load and
ambient profiles, the sensors, the factual faults and other interventions, the duration, dt and
seed, and (for counterfactual analysis) which worlds to compare and how to score them.  Angles
are radians and everything is SI, except temperatures given in degrees Celsius where the field
name says so (``*_C``), as the paper states its limits.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from counterfault.control import profiles as pr
from counterfault.control.controller import Controller, OpenLoop, PIController
from counterfault.responsibility.case import Case, CaseError
from counterfault.responsibility.criteria import resolve_criteria
from counterfault.responsibility.worlds import removal_sets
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
from counterfault.units import ZERO_C

#: The largest magnitude of any number in a scenario (SI units; temperatures in degC): every
#: number must be finite and within +-1e12, except where a field says otherwise (an ``end``
#: time may be ``inf``: never ends).  Nothing in a scenario is that large, and the products
#: the simulator forms of two such numbers stay far from overflow.
MAX_ABS = 1e12
#: The smallest magnitude of a nonzero number in a scenario: below it, the quotients and
#: squares the simulator and the dt check form leave the floating-point range.
MIN_ABS = 1e-100
#: The largest scenario file read [bytes].
MAX_FILE_BYTES = 1_000_000
#: The largest integer a scenario may give (a seed, encoder counts): 2**63 - 1 (an int64).
MAX_INT = 2**63 - 1


class ScenarioError(ValueError):
    """A scenario that cannot be used; ``str()`` lists every problem with its field path."""


def _admits_bool(annotation: Any) -> bool:
    return annotation is bool or any(_admits_bool(a) for a in get_args(annotation))


def _members(annotation: Any) -> list[Any]:
    """The plain types an annotation admits (through Annotated, unions and Optional)."""
    if get_origin(annotation) is Annotated:
        return _members(get_args(annotation)[0])
    if get_origin(annotation) in (Union, UnionType):
        return [m for a in get_args(annotation) for m in _members(a)]
    return [annotation]


def _booleans(value: Any, annotation: Any, path: str, out: list[str]) -> None:
    """Append the path of every boolean in ``value`` (raw scenario data) where the schema
    wants a number: pydantic's lax mode would read ``true`` as 1."""
    if isinstance(value, bool):
        if not _admits_bool(annotation):
            out.append(f"{path}: a boolean is not allowed here, a number is (got {value!r})")
        return
    members = _members(annotation)
    if isinstance(value, dict):
        models = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)]
        if len(models) > 1:  # a discriminated union: the one whose kind the value names
            models = [
                m
                for m in models
                if value.get("kind") in get_args(m.model_fields["kind"].annotation)
            ]
        if models:
            for k, v in value.items():
                f = models[0].model_fields.get(k)
                if f is not None:
                    _booleans(v, f.annotation, f"{path}.{k}" if path else k, out)
            return
        for m in members:
            if get_origin(m) is dict:
                for k, v in value.items():
                    _booleans(v, get_args(m)[1], f"{path}.{k}", out)
                return
    if isinstance(value, list):
        for m in members:
            if get_origin(m) is list:
                for i, v in enumerate(value):
                    _booleans(v, get_args(m)[0], f"{path}[{i}]", out)
                return


def _too_large(v: Any) -> str | None:
    """The first number in ``v`` (a value, list or table) beyond :data:`MAX_ABS` /
    :data:`MAX_INT` (infinities are the finiteness check's business), as text, or None."""
    if isinstance(v, bool):
        return None
    if isinstance(v, float) and math.isfinite(v) and not (v == 0 or MIN_ABS <= abs(v) <= MAX_ABS):
        return repr(v)
    if isinstance(v, int) and abs(v) > MAX_INT:
        return f"an integer of {len(str(abs(v)))} digits"
    items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in items:
        found = _too_large(x) if isinstance(x, (int, float)) else None
        if found is not None:
            return f"{k} = {found}" if isinstance(k, str) else f"[{k}] = {found}"
    return None


def _read_only(what: str) -> TypeError:
    return TypeError(
        f"a scenario is read-only: this {what} cannot be changed in place; make a changed copy"
        " with Scenario.replace(...), .with_parameters(...) or .with_fault(...)"
    )


class FrozenDict(dict):
    """A read-only ``dict`` (the tables inside a scenario: ``parameters``, ``sigma``, ...).

    A ``dict`` subclass, so pydantic validates and serialises it as the dict it is and
    ``json``/``tomllib`` users see a plain mapping; every method that would change it raises
    :class:`TypeError`.  ``dict(d)`` or ``{**d, "R0": 0.35}`` gives a mutable copy.
    """

    __slots__ = ()

    def _refuse(self, *args: Any, **kwargs: Any) -> Any:
        raise _read_only("table")

    __setitem__ = __delitem__ = __ior__ = _refuse
    clear = pop = popitem = setdefault = update = _refuse

    def __reduce__(self) -> Any:  # pickle and deepcopy rebuild it from a plain dict
        return (type(self), (dict(self),))

    def __copy__(self) -> FrozenDict:
        return self

    def __deepcopy__(self, memo: Any) -> FrozenDict:
        import copy

        return type(self)({k: copy.deepcopy(v, memo) for k, v in self.items()})


class FrozenList(list):
    """A read-only ``list`` (the lists inside a scenario: ``faults``, ``removals``, ...); see
    :class:`FrozenDict`.  ``list(x)`` gives a mutable copy."""

    __slots__ = ()

    def _refuse(self, *args: Any, **kwargs: Any) -> Any:
        raise _read_only("list")

    __setitem__ = __delitem__ = __iadd__ = __imul__ = _refuse
    append = clear = extend = insert = pop = remove = reverse = sort = _refuse

    def __reduce__(self) -> Any:
        return (type(self), (list(self),))

    def __copy__(self) -> FrozenList:
        return self

    def __deepcopy__(self, memo: Any) -> FrozenList:
        import copy

        return type(self)(copy.deepcopy(v, memo) for v in self)


def _frozen(v: Any) -> Any:
    """``v`` with every dict and list in it (not inside a model) read-only."""
    if isinstance(v, dict) and not isinstance(v, FrozenDict):
        return FrozenDict({k: _frozen(x) for k, x in v.items()})
    if isinstance(v, list) and not isinstance(v, FrozenList):
        return FrozenList(_frozen(x) for x in v)
    return v


def _plain(v: Any) -> Any:
    """Values given to :meth:`_Model.replace` as the data a file holds (models dumped)."""
    if isinstance(v, BaseModel):
        return v.model_dump()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


class _Model(BaseModel):
    """Frozen, no unknown field, every number finite (``allow_inf_nan=False``) and within
    +-:data:`MAX_ABS` (:func:`parse_scenario` also refuses a boolean given for a number).

    The tables and lists inside are read-only too (:class:`FrozenDict`, :class:`FrozenList`);
    a changed copy is made with :meth:`replace` (or ``model_copy(update=...)``, which is the
    same), validated as a file is.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="after")
    def _read_only_containers(self) -> Any:
        for name in type(self).model_fields:
            v = self.__dict__.get(name)
            if isinstance(v, (dict, list)):
                self.__dict__[name] = _frozen(v)
        return self

    @classmethod
    def _check_fields(cls, fields: Mapping[str, Any]) -> None:
        known = list(cls.model_fields)
        unknown = [k for k in fields if k not in known]
        if unknown:
            raise ScenarioError(
                f"{cls.__name__}.replace: unknown field(s) {unknown}; the fields are {known}"
            )

    def replace(self, **fields: Any) -> Any:
        """A copy with ``fields`` changed, validated as a scenario file is.

        Parameters
        ----------
        **fields
            New values by field name (a table as a dict or as the model it becomes); a nested
            table given here replaces the old one whole, as in a file.

        Returns
        -------
        The changed copy (this object is unchanged).

        Raises
        ------
        ScenarioError
            An unknown field (the message lists the fields) or a value the file would refuse
            (the message names the field path and the rule).

        Examples
        --------
        >>> from counterfault.io.scenario import ControllerSpec
        >>> ControllerSpec().replace(kp=3.0).kp
        3.0
        """
        self._check_fields(fields)
        data = self.model_dump()
        data.update(_plain(fields))
        try:
            return type(self).model_validate(data)
        except ValidationError as exc:
            where = type(self).__name__
            raise ScenarioError(f"{where}.replace: invalid value\n{_format(exc, data)}") from None

    def model_copy(self, *, update: Mapping[str, Any] | None = None, deep: bool = False) -> Any:
        """A copy; with ``update``, exactly :meth:`replace` (validated as a file is: pydantic's
        unchecked copy would let ``duration = -3`` through)."""
        if update:
            if not isinstance(update, Mapping):
                raise TypeError(
                    f"model_copy: update must be a mapping of field names to values, got"
                    f" {type(update).__name__}"
                )
            return self.replace(**dict(update))
        return super().model_copy(deep=deep)

    @field_validator("*", mode="after")
    @classmethod
    def _not_huge(cls, v: Any) -> Any:
        found = _too_large(v)
        if found is not None:
            rule = f"a number must be 0 or within {MIN_ABS:g} .. {MAX_ABS:g} in magnitude"
            if "digits" in found:
                rule = "an integer must be within +-(2**63 - 1)"
            raise ValueError(f"{found} is out of range: {rule}")
        return v


# -- profiles -------------------------------------------------------------------------------
class ConstantP(_Model):
    kind: Literal["constant"]
    value: float = 0.0

    def build(self, scale: float = 1.0, offset: float = 0.0) -> pr.Profile:
        return pr.Constant(self.value * scale + offset)


class StepP(_Model):
    kind: Literal["step"]
    time: float = Field(ge=0)
    after: float
    before: float = 0.0

    def build(self, scale: float = 1.0, offset: float = 0.0) -> pr.Profile:
        return pr.Step(self.time, self.after * scale + offset, self.before * scale + offset)


class RampP(_Model):
    kind: Literal["ramp"]
    slope: float
    start: float = Field(0.0, ge=0)
    offset: float = 0.0

    def build(self, scale: float = 1.0, offset: float = 0.0) -> pr.Profile:
        return pr.Ramp(self.slope * scale, self.start, self.offset * scale + offset)


class SineP(_Model):
    kind: Literal["sine"]
    amplitude: float
    frequency: float = Field(gt=0)
    phase: float = 0.0
    offset: float = 0.0

    def build(self, scale: float = 1.0, offset: float = 0.0) -> pr.Profile:
        return pr.Sine(
            self.amplitude * scale, self.frequency, self.phase, self.offset * scale + offset
        )


class PiecewiseLinearP(_Model):
    kind: Literal["piecewise_linear"]
    times: list[Annotated[float, Field(ge=0)]] = Field(min_length=1)
    values: list[float] = Field(min_length=1)
    period: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _check(self) -> PiecewiseLinearP:
        if len(self.times) != len(self.values):
            raise ValueError("times and values must have the same length")
        if any(b < a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times must not decrease")
        if self.period is not None and self.period < self.times[-1]:
            raise ValueError("period must cover the last knot time")
        return self

    def build(self, scale: float = 1.0, offset: float = 0.0) -> pr.Profile:
        return pr.PiecewiseLinear(
            tuple(self.times), tuple(v * scale + offset for v in self.values), self.period
        )


class SumP(_Model):
    kind: Literal["sum"]
    terms: list[ProfileSpec] = Field(min_length=1)

    def build(self, scale: float = 1.0, offset: float = 0.0) -> pr.Profile:
        parts = [t.build(scale) for t in self.terms]
        if offset:
            parts.append(pr.Constant(offset))
        return pr.Sum(tuple(parts))


ProfileSpec = Annotated[
    ConstantP | StepP | RampP | SineP | PiecewiseLinearP | SumP, Field(discriminator="kind")
]
SumP.model_rebuild()


# -- the rest ---------------------------------------------------------------------------------
#: the fields of [controller] a loop's own table may override (all but ``loops``)
LOOP_CONTROLLER_FIELDS = (
    "kind",
    "kp",
    "ki",
    "u_max",
    "u_min",
    "inertia_feedforward",
    "velocity_feedforward",
    "command",
    "u0",
    "integrator0",
    "anti_windup",
)


class LoopControllerSpec(_Model):
    """One loop's own controller, ``[controller.loops.<actuator>]``: any field of
    ``[controller]``; a field not given here is the one of ``[controller]``."""

    kind: Literal["pi", "open_loop"] | None = None
    kp: Annotated[float, Field(gt=0)] | None = Field(
        None, description="proportional gain [actuator unit / sensor unit]"
    )
    ki: Annotated[float, Field(ge=0)] | None = Field(
        None, description="integral gain [actuator unit / (sensor unit s)]"
    )
    u_max: Annotated[float, Field(gt=0)] | None = Field(None, description="actuator upper limit")
    u_min: float | None = Field(None, description="actuator lower limit")
    inertia_feedforward: bool | None = None
    velocity_feedforward: bool | None = None
    command: ProfileSpec | None = Field(
        None, description="open-loop command profile of this actuator [actuator unit]"
    )
    u0: float | None = Field(
        None, description="initial actuator value [actuator unit]; a PI loop starts bumpless"
    )
    integrator0: float | None = Field(
        None, description="initial integrator [actuator unit] (instead of u0)"
    )
    anti_windup: Literal["clamping", "none"] | None = None


class ControllerSpec(_Model):
    kind: Literal["pi", "open_loop"] = "pi"
    kp: float = Field(6.0, gt=0, description="proportional gain [V/rad]")
    ki: float = Field(60.0, ge=0, description="integral gain [V/(rad s)]")
    u_max: float = Field(24.0, gt=0, description="actuator upper limit (the motor: supply [V])")
    u_min: float | None = Field(
        None, description="actuator lower limit (default -u_max; a pump: 0)"
    )
    inertia_feedforward: bool = True
    velocity_feedforward: bool = False
    voltage: ProfileSpec | None = Field(
        None, description="open-loop command profile [V] (the motor's name for 'command')"
    )
    command: ProfileSpec | None = Field(
        None, description="open-loop command profile of every actuator [actuator unit]"
    )
    u0: float | None = Field(
        None, description="initial actuator value [actuator unit]; a PI loop starts bumpless"
    )
    integrator0: float | None = Field(
        None, description="initial integrator [actuator unit] (instead of u0; default 0)"
    )
    anti_windup: Literal["clamping", "none"] = Field(
        "clamping",
        description="clamping: no integration while saturated and pushing further out;"
        " none: the integrator winds up",
    )
    loops: dict[str, LoopControllerSpec] = Field(
        default_factory=dict,
        description="each loop's own controller, by its actuator (fields not given there are"
        " those of [controller])",
    )

    @model_validator(mode="after")
    def _check(self) -> ControllerSpec:
        if self.voltage is not None and self.command is not None:
            raise ValueError("give 'command' or its motor name 'voltage', not both")
        given = self.command if self.command is not None else self.voltage
        if self.kind == "open_loop" and given is None and not self.loops:
            raise ValueError("an open_loop controller needs a 'command' (or 'voltage') profile")
        if self.kind == "pi" and given is not None:
            raise ValueError("'command' / 'voltage' is only for kind = 'open_loop'")
        return self

    def _merged(self, actuator: str) -> dict[str, Any]:
        """The fields of ``actuator``'s loop: its own table over [controller]."""
        out = {k: getattr(self, k) for k in LOOP_CONTROLLER_FIELDS}
        if out["command"] is None:
            out["command"] = self.voltage
        own = self.loops.get(actuator)
        if own is not None:  # a field left out, or None (a copy's dump), is [controller]'s
            out.update(
                {k: getattr(own, k) for k in own.model_fields_set if getattr(own, k) is not None}
            )
        return out

    def build(self, plant: Plant | None = None) -> Controller | tuple[Controller, ...]:
        """The controller of every loop (one object, as written without ``loops``), or with
        per-loop tables one controller per loop of ``plant``, in its loop order."""
        if not self.loops:
            return self._one(self._merged(""), "controller")
        if plant is None:
            raise ScenarioError("controller.loops: per-loop controllers need the plant")
        bad = [a for a in self.loops if a not in plant.actuators]
        if bad:
            raise ScenarioError(
                f"controller.loops: {bad} are not actuators of {plant.name}; its loops'"
                f" actuators: {list(plant.actuators)}"
            )
        return tuple(self._one(self._merged(a), f"controller.loops.{a}") for a in plant.actuators)

    def u_max_of(self, plant: Plant) -> dict[str, float]:
        """Each actuator's upper limit [actuator unit]."""
        return {a: float(self._merged(a)["u_max"]) for a in plant.actuators}

    @staticmethod
    def _one(f: dict[str, Any], where: str) -> Controller:
        try:
            if f["kind"] == "open_loop":
                if f["command"] is None:
                    raise ValueError(
                        "an open_loop loop needs a 'command' profile (in its table or in"
                        " [controller])"
                    )
                if f["integrator0"] is not None:
                    raise ValueError("an open_loop loop has no integrator (integrator0)")
                if f["anti_windup"] != "clamping":
                    raise ValueError("an open_loop loop has no integrator (anti_windup)")
                return OpenLoop(f["command"].build(), f["u_max"], f["u_min"], f["u0"])
            if f["command"] is not None:
                raise ValueError("'command' is only for kind = 'open_loop'")
            return PIController(
                f["kp"],
                f["ki"],
                f["u_max"],
                f["inertia_feedforward"],
                f["velocity_feedforward"],
                f["u_min"],
                f["u0"],
                f["integrator0"],
                f["anti_windup"],
            )
        except ValueError as exc:
            msg = str(exc)
            if msg.startswith("controller."):  # "controller.<field> must ...": the field
                field, _, rest = msg.removeprefix("controller.").partition(" ")
                raise ScenarioError(f"{where}.{field}: {rest}") from None
            raise ScenarioError(f"{where}: {msg.removeprefix('controller: ')}") from None


class SensorsSpec(_Model):
    noise: bool = True
    encoder_counts: int | None = Field(None, ge=0, le=2**31 - 1, description="counts per turn")
    sigma: dict[str, Annotated[float, Field(ge=0)]] = Field(default_factory=dict)

    def build(self) -> SensorConfig:
        return SensorConfig(dict(self.sigma), self.encoder_counts, self.noise)


class FaultSpec(_Model):
    id: str
    magnitude: float | None = Field(None, description="SI magnitude in the fault's unit")
    relative: float | None = Field(
        None, description="magnitude as a fraction of the nominal parameter it modifies"
    )
    start: float = Field(0.0, ge=0, description="[s]")
    end: float = Field(math.inf, allow_inf_nan=True, description="[s]; inf: never ends")
    theta0: float | None = Field(None, description="sector centre [rad]")
    theta0_deg: float | None = Field(None, description="sector centre [deg]")
    delta: float | None = Field(None, gt=0, le=math.pi, description="sector half-width [rad]")
    delta_deg: float | None = Field(None, gt=0, le=180, description="sector half-width [deg]")

    @model_validator(mode="after")
    def _check(self) -> FaultSpec:
        if (self.magnitude is None) == (self.relative is None):
            raise ValueError("give exactly one of 'magnitude' (SI) or 'relative'")
        if self.theta0 is not None and self.theta0_deg is not None:
            raise ValueError("give theta0 or theta0_deg, not both")
        if self.delta is not None and self.delta_deg is not None:
            raise ValueError("give delta or delta_deg, not both")
        if math.isnan(self.end) or not self.end > self.start:
            raise ValueError(
                f"end must be later than start (got start {self.start}, end {self.end})"
            )
        return self


class InterventionSpec(_Model):
    kind: Literal["set_variable", "replace_mechanism", "set_parameter"]
    target: str
    value: float | None = None
    expr: str | None = None
    start: float = Field(0.0, ge=0, description="[s]")
    end: float = Field(math.inf, allow_inf_nan=True, description="[s]; inf: never ends")

    @model_validator(mode="after")
    def _check(self) -> InterventionSpec:
        if self.kind == "replace_mechanism":
            if self.expr is None or self.value is not None:
                raise ValueError("replace_mechanism takes 'expr' (and no 'value')")
        elif self.value is None or self.expr is not None:
            raise ValueError(f"{self.kind} takes 'value' (and no 'expr')")
        if math.isnan(self.end) or not self.end > self.start:
            raise ValueError(
                f"end must be later than start (got start {self.start}, end {self.end})"
            )
        return self

    def build(self) -> SetVariable | ReplaceMechanism | SetParameter:
        if self.kind == "set_variable":
            assert self.value is not None
            return SetVariable(self.target, self.value, self.start, self.end)
        if self.kind == "set_parameter":
            assert self.value is not None
            return SetParameter(self.target, self.value, self.start, self.end)
        assert self.expr is not None
        return ReplaceMechanism(self.target, self.expr, self.start, self.end)


class SimulationSpec(_Model):
    record_rate: float | None = Field(1000.0, gt=0, description="storage rate [Hz]")
    hold_gates: bool = Field(
        False,
        description="evaluate the plant's gates (the motor's angle gates) once per step instead"
        " of per RK4 stage",
    )
    allow_unstable: bool = False


class Thresholds(_Model):
    Tw_lim_C: float = Field(90.0, gt=-ZERO_C, description="winding limit [degC] (eq. 18)")
    Th_lim_C: float = Field(70.0, gt=-ZERO_C, description="housing limit [degC]")
    R_theta_lim: float = Field(0.05, gt=0, description="angle-ripple tracking limit [rad]")
    R_I_lim: float = Field(0.75, gt=0, description="angle-ripple current limit [A]")
    severity_dTw_C: float = Field(5.0, gt=0, description="severity contribution threshold [K]")
    saturation_fraction: float = Field(0.98, gt=0, le=1)


class Weights(_Model):
    track: float = Field(1.0, ge=0)
    current: float = Field(1.0, ge=0)
    saturation: float = Field(1.0, ge=0)
    thermal: float = Field(1.0, ge=0)
    angle: float = Field(1.0, ge=0)


class DiagnosticSector(_Model):
    theta0: float = 0.0
    delta_deg: float = Field(15.0, gt=0, lt=180)


class AnalysisSpec(_Model):
    removals: list[list[str]] | Literal["each_active", "each_candidate", "all_subsets"] = (
        "each_active"
    )
    candidates: list[str] | None = None
    symptoms: list[str] | None = Field(
        None,
        description="the plant's symptoms to score (the motor: thermal, housing, angle);"
        " default: the plant's default list",
    )
    thresholds: Thresholds = Thresholds()
    weights: Weights = Weights()
    sector: DiagnosticSector = DiagnosticSector()
    record_rate: float = Field(100.0, gt=0, description="storage rate of the figures [Hz]")
    limits: dict[str, float] = Field(
        default_factory=dict,
        description="event limits of a plant with declarative events (e.g. the three-tank"
        " plant's h_max), in the units the plant declares",
    )

    @field_validator("removals")
    @classmethod
    def _nonempty(cls, v: Any) -> Any:
        if isinstance(v, list):
            if not v:
                raise ValueError("the list of worlds to compare is empty")
            for r in v:
                if not r:
                    raise ValueError("a removal set must name at least one fault")
        return v


class RobustnessSpec(_Model):
    """Randomised-parameter studies: which parameters are drawn, what counts as success."""

    parameters: list[str] | None = Field(
        None,
        description="parameters drawn uniformly in nominal*(1 +- spread); default: the"
        " physical motor parameters (counterfault.experiments.robustness.DRAWN)",
    )
    criteria: dict[str, str] | None = Field(
        None,
        description="{fault set ('FEF3' or 'FEF4+FMF1'): event it must be necessary for} (an"
        " event of the plant's symptom set, e.g. winding_overheat)",
    )


#: A scenario name names its output folder (``explain --out DIR`` writes ``DIR/NAME/``): a plain
#: file name, never a path.
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$"


class AbductionSpec(_Model):
    """Estimation from a measured log (``explain --log``, ``abduce``)."""

    priors: dict[str, Annotated[float, Field(ge=0, lt=1)]] = Field(
        default_factory=dict,
        description="healthy-value prior per parameter: relative half-width of nominal +- tol"
        " (uniform; default 0.25 for the plant's uncertain parameters, 0 = known exactly)",
    )
    bin_width: float = Field(1.0, gt=0, le=60, description="bin of the reduced-model fit [s]")
    adequacy_limit: float = Field(
        3.0, gt=0, le=100, description="largest accepted normalised RMS residual per channel"
    )
    structure_limit: float = Field(
        3.0,
        gt=1,
        le=1000,
        description="largest accepted structure of a channel's residuals over time (the"
        " variance of their 30-bin means over that of white noise; about 1 when the model"
        " explains the log)",
    )
    method: Literal["auto", "reduced", "generic", "replay"] = Field(
        "auto",
        description="the estimator: auto (the plant's reduced model where it has one, else"
        " generic), reduced, generic (the plant's own mechanisms, its substituted sensors'"
        " states from the log) or replay (generic with every state stepped)",
    )
    fit_onsets: list[str] = Field(
        default_factory=list,
        description="faults of the scenario whose onset is estimated from the log (each"
        " one's start the first guess); the others act from their start",
    )


class Scenario(_Model):
    name: str = Field(
        "scenario",
        description="names the output folder: letters, digits, '.', '_' and '-' (at most 100)",
    )
    description: str = ""
    plant: str = Field(
        "dc_motor",
        min_length=1,
        description="a built-in plant name (counterfault plants) or the path of a plant file"
        " (relative to the scenario file)",
    )
    edition: Literal["current", "older"] = "current"
    duration: float = Field(gt=0, description="simulated time [s], at least one step dt")
    dt: float = Field(1e-4, ge=1e-7, le=1e-2, description="RK4 step [s]")
    seed: int = Field(0, ge=0, description="root seed of the measurement noise")
    parameters: dict[str, float] = Field(default_factory=dict)
    initial: dict[str, float] = Field(default_factory=dict)
    ambient_C: ProfileSpec = Field(default_factory=lambda: ConstantP(kind="constant", value=25.0))
    reference: ProfileSpec = Field(default_factory=lambda: ConstantP(kind="constant", value=0.0))
    references: dict[str, ProfileSpec] = Field(
        default_factory=dict,
        description="reference of each further loop, by its controlled sensor (a loop not"
        " named follows 'reference')",
    )
    load: ProfileSpec = Field(default_factory=lambda: ConstantP(kind="constant", value=0.0))
    controller: ControllerSpec = ControllerSpec()
    sensors: SensorsSpec = SensorsSpec()
    faults: list[FaultSpec] = Field(default_factory=list)
    interventions: list[InterventionSpec] = Field(default_factory=list)
    simulation: SimulationSpec = SimulationSpec()
    analysis: AnalysisSpec | None = None
    robustness: RobustnessSpec | None = None
    abduction: AbductionSpec | None = None
    #: the in-memory plant the scenario was given in place of a name (``plant`` then holds
    #: its name): :meth:`build_plant` returns it
    _plant: Plant | None = PrivateAttr(None)

    @model_validator(mode="wrap")
    @classmethod
    def _in_memory_plant(cls, data: Any, handler: Any) -> Any:
        plant = None
        if isinstance(data, Mapping) and isinstance(data.get("plant"), Plant):
            plant = data["plant"]
            data = {**data, "plant": plant.name}
        sc = handler(data)
        if plant is not None:
            sc._plant = plant
        return sc

    @property
    def plant_object(self) -> Plant | None:
        """The in-memory :class:`~counterfault.scm.model.Plant` this scenario was given, or
        None when ``plant`` names a built-in plant or a plant file."""
        return self._plant

    # -- changed copies, validated as a file is --------------------------------------------
    def replace(self, **fields: Any) -> Scenario:
        """A copy with ``fields`` changed, validated exactly as a scenario file is.

        Parameters
        ----------
        **fields
            New values by field name: ``duration=30.0``, ``parameters={...}`` (the whole
            table; :meth:`with_parameters` merges), ``analysis={"removals": [["FMF1"]]}``
            (a table replaces the old one whole, as in a file), ``plant=`` a name, a plant
            file or an in-memory :class:`~counterfault.scm.model.Plant`.

        Returns
        -------
        Scenario
            The changed copy (this scenario is unchanged).

        Raises
        ------
        ScenarioError
            An unknown field (the message lists the fields), or a value the file would
            refuse, with the same field path and rule (``duration: Input should be greater
            than 0 (got -3)``).

        Examples
        --------
        >>> from counterfault import load_scenario
        >>> sc = load_scenario("overheating").replace(duration=30.0)
        >>> sc.duration
        30.0
        """
        self._check_fields(fields)
        data = self.model_dump()
        if self._plant is not None:
            data["plant"] = self._plant
        data.update(_plain(fields))
        return parse_scenario(data, f"{self.name}.replace")

    def with_parameters(
        self, values: Mapping[str, float] | None = None, /, **more: float
    ) -> Scenario:
        """A copy whose parameter overrides are this scenario's with ``values`` merged over.

        Parameters
        ----------
        values : mapping of str to float, optional
            Parameter values [SI] by name (for names that are not Python identifiers).
        **more : float
            More parameter values by name: ``with_parameters(R0=0.35)``.

        Returns
        -------
        Scenario
            The changed copy, validated as a file is.

        Raises
        ------
        TypeError
            ``values`` is not a mapping.
        ScenarioError
            An unknown parameter (the message lists the plant's) or a value out of its range.

        Examples
        --------
        >>> from counterfault import load_scenario
        >>> load_scenario("overheating").with_parameters(R0=0.35).parameters["R0"]
        0.35
        """
        if values is not None and not isinstance(values, Mapping):
            raise TypeError(
                f"with_parameters: values must be a mapping of parameter names to numbers, got"
                f" {type(values).__name__}"
            )
        merged = {**self.parameters, **(values or {}), **more}
        return self.replace(parameters=merged)

    def with_fault(self, id: str, /, **fields: Any) -> Scenario:  # noqa: A002
        """A copy with fault ``id`` added, or changed where the scenario has it already.

        Parameters
        ----------
        id : str
            The fault's id (``"FMF1"``).
        **fields
            The fault's fields as in a ``[[faults]]`` table (``magnitude`` or ``relative``,
            ``start``, ``end``, ``theta0``/``theta0_deg``, ``delta``/``delta_deg``); for a
            fault already present they change its fields (giving ``relative`` drops an old
            ``magnitude`` and the other way round, likewise for the degree forms).

        Returns
        -------
        Scenario
            The changed copy, validated as a file is.

        Raises
        ------
        TypeError
            ``id`` is not a string.
        ScenarioError
            An unknown fault or field, or a value the file would refuse.

        Examples
        --------
        >>> from counterfault import load_scenario
        >>> sc = load_scenario("overheating").with_fault("FMF1", relative=10.0)
        >>> [f.relative for f in sc.faults if f.id == "FMF1"]
        [10.0]
        """
        if not isinstance(id, str):
            raise TypeError(f"with_fault: id must be a fault id (str), got {type(id).__name__}")
        FaultSpec._check_fields(fields)
        faults = [f.model_dump() for f in self.faults]
        pairs = (("magnitude", "relative"), ("theta0", "theta0_deg"), ("delta", "delta_deg"))
        for f in faults:
            if f["id"] == id:
                for a, b in pairs:
                    if a in fields:
                        f[b] = None
                    if b in fields:
                        f[a] = None
                f.update(_plain(fields))
                break
        else:
            faults.append({"id": id, **_plain(fields)})
        return self.replace(faults=faults)

    def without_fault(self, id: str, /) -> Scenario:  # noqa: A002
        """A copy without fault ``id`` (a ``KeyError`` lists the scenario's faults).

        Parameters
        ----------
        id : str
            The fault to drop from the factual world.

        Returns
        -------
        Scenario
            The changed copy, validated as a file is (an ``[analysis]`` that still names the
            fault is refused, naming the field).

        Raises
        ------
        KeyError
            The scenario has no such fault.

        Examples
        --------
        >>> from counterfault import load_scenario
        >>> [f.id for f in load_scenario("overdetermined").without_fault("FEF1").faults]
        ['FMF1']
        """
        ids = [f.id for f in self.faults]
        if id not in ids:
            raise KeyError(f"no fault {id!r} in scenario {self.name!r}; its faults: {ids}")
        return self.replace(faults=[f for f in self.faults if f.id != id])

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str) -> str:
        import re

        if not re.fullmatch(NAME_PATTERN, v):
            shown = repr(v) if len(v) <= 60 else repr(v[:40] + "...")
            raise ValueError(
                f"{shown} is not a plain name: it names the output folder, so it may hold only"
                " letters, digits, '.', '_' and '-' (at most 100, the first a letter or a digit)"
            )
        return v

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if self.duration < self.dt:
            raise ValueError(
                f"duration: {self.duration!r} s is shorter than one step (dt = {self.dt!r} s)"
            )
        import numpy as np

        # the ambient temperature stays above absolute zero (sampled, knots included)
        t = np.linspace(0.0, self.duration, 2001)
        if isinstance(self.ambient_C, PiecewiseLinearP):
            t = np.union1d(t, [x for x in self.ambient_C.times if x <= self.duration])
        try:
            values = self.ambient_C.build()(t)
        except ValueError:
            return self  # the profile's own check names the problem when it is built
        low = int(np.argmin(values))
        if not values[low] > -ZERO_C:
            raise ValueError(
                f"ambient_C: the profile reaches {values[low]:.6g} degC at t = {t[low]:.6g} s;"
                f" a temperature must be above absolute zero ({-ZERO_C} degC)"
            )
        return self

    # -- building runtime objects ---------------------------------------------------------
    def build_plant(self) -> Plant:
        """The scenario's plant: the in-memory one it was given, or the built-in plant or
        plant file ``plant`` names."""
        if self._plant is not None:
            return self._plant
        from counterfault.io.plantfile import load_plant

        try:
            return load_plant(self.plant, self.edition)
        except ValueError as exc:
            raise ScenarioError(f"plant: {exc}") from None

    def nominal_parameters(self, plant: Plant | None = None) -> dict[str, float]:
        """The plant defaults with this scenario's overrides (the analyst's model)."""
        plant = plant or self.build_plant()
        params = plant.defaults()
        unknown = [k for k in self.parameters if k not in params]
        if unknown:
            raise ScenarioError(
                f"parameters: unknown parameter(s) {unknown}; known: {sorted(params)}"
            )
        params.update(self.parameters)
        for k, v in params.items():
            try:
                plant.parameter(k).check(v)
            except ValueError as exc:
                raise ScenarioError(f"parameters.{k}: {exc}") from None
        return params

    def factual_world(
        self, plant: Plant | None = None, parameters: dict[str, float] | None = None
    ) -> World:
        """The factual world: this scenario's faults (magnitudes resolved to SI)."""
        return self._factual(plant or self.build_plant(), parameters)[0]

    def _factual(
        self, plant: Plant, parameters: dict[str, float] | None = None
    ) -> tuple[World, dict[str, float]]:
        """(factual world, the parameters its faults' shapes fix)."""
        nominal = self.nominal_parameters(plant)
        params = dict(parameters) if parameters is not None else dict(nominal)
        faults = []
        fixed: dict[str, float] = {}
        for i, fs in enumerate(self.faults):
            where = f"faults[{i}]"
            if fs.id not in plant.fault_ids:
                raise ScenarioError(
                    f"{where}.id: unknown fault {fs.id!r}; known: {list(plant.fault_ids)}"
                )
            fd = plant.fault(fs.id)
            if fs.relative is not None:
                if fd.relative_to is None:
                    raise ScenarioError(
                        f"{where}.relative: {fs.id} has no reference parameter; give 'magnitude'"
                        f" in {fd.unit}"
                    )
                mag = fs.relative * nominal[fd.relative_to]
            else:
                assert fs.magnitude is not None
                mag = fs.magnitude
            shape = {
                "theta0": fs.theta0 if fs.theta0_deg is None else math.radians(fs.theta0_deg),
                "delta": fs.delta if fs.delta_deg is None else math.radians(fs.delta_deg),
            }
            for arg, val in shape.items():
                if val is None:
                    continue
                if arg not in fd.shape:
                    raise ScenarioError(f"{where}: {fs.id} takes no '{arg}' argument")
                try:
                    plant.parameter(fd.shape[arg]).check(val)
                except ValueError as exc:  # in the user's words, not the parameter's name
                    given = arg if getattr(fs, arg) is not None else f"{arg}_deg"
                    raise ScenarioError(
                        f"{where}.{given}: {str(exc).replace(repr(fd.shape[arg]), arg)}"
                    ) from None
                params[fd.shape[arg]] = val
                fixed[fd.shape[arg]] = val
            try:
                faults.append(Fault(fs.id, mag, fs.start, fs.end))
            except ValueError as exc:
                raise ScenarioError(f"{where}: {exc}") from None
        initial = dict(self.initial)
        bad = [k for k in initial if k not in plant.state_names]
        if bad:
            raise ScenarioError(f"initial: {bad} are not states; states: {list(plant.state_names)}")
        world = World(
            "factual",
            params,
            tuple(faults),
            tuple(iv.build() for iv in self.interventions),
            initial=initial or None,
        )
        try:
            world.validate(plant)
        except ValueError as exc:
            raise ScenarioError(str(exc).replace("world 'factual': ", "")) from None
        return world, fixed

    def case(self) -> Case:
        """The runtime case of this scenario's [analysis] (see :func:`build_case`)."""
        return build_case(self)

    def exogenous(self) -> Exogenous:
        return Exogenous(
            references={k: v.build() for k, v in self.references.items()},
            reference=self.reference.build(),
            load=self.load.build(),
            ambient=self.ambient_C.build(offset=ZERO_C),
        )

    def options(self, record_rate: float | None | Literal["default"] = "default") -> SimOptions:
        # the plant's gates (Plant.gates: the motor's angular gates g_c, g_p)
        hold = frozenset(self.build_plant().gates) if self.simulation.hold_gates else frozenset()
        return SimOptions(
            duration=self.duration,
            dt=self.dt,
            record_rate=self.simulation.record_rate if record_rate == "default" else record_rate,
            allow_unstable=self.simulation.allow_unstable,
            hold=hold,
        )


# -- the runtime case -------------------------------------------------------------------------
def score_settings(scenario: Scenario, plant: Plant) -> Any:
    """The plant's score settings from the scenario's [analysis] table (and the actuator's
    upper limit, which a saturation score reads)."""
    an = scenario.analysis if scenario.analysis is not None else AnalysisSpec()
    data = an.model_dump()
    data["symptoms"] = (
        list(an.symptoms) if an.symptoms is not None else list(plant.symptoms.default)
    )
    try:
        # every actuator's upper limit (a saturation event reads its own actuator's), and the
        # first loop's as the symptom set's u_max
        limits = scenario.controller.u_max_of(plant)
        data["actuator_limits"] = limits
        return plant.symptoms.settings(data, limits[plant.actuator])
    except ValueError as exc:
        raise ScenarioError(f"analysis.{exc}") from None


def compares_nothing(scenario: Scenario) -> bool:
    """True for a scenario without faults whose removal rule (``each_active``,
    ``all_subsets``) leaves no world to compare: a valid scenario (a healthy run, a reference
    run) that ``simulate`` and ``validate`` serve and a command comparing worlds refuses."""
    an = scenario.analysis
    return not scenario.faults and (an is None or an.removals in ("each_active", "all_subsets"))


#: What a command that compares worlds says of a scenario without faults.
NEEDS_A_FAULT = (
    "the scenario has no faults, so removing faults leaves no counterfactual world to compare;"
    " this command compares worlds and needs at least one fault in [[faults]] (or explicit"
    " analysis.removals); simulate and validate run a scenario without faults"
)


def build_case(scenario: Scenario, plant: Plant | None = None) -> Case:
    """The scenario's counterfactual comparison as a runtime :class:`Case`.

    Raises :class:`ScenarioError` naming the scenario field (``analysis.removals[1][0]``,
    ``robustness.criteria``) when the domain refuses a part of it.
    """
    an = scenario.analysis
    if an is None:
        raise ScenarioError(
            f"analysis: scenario {scenario.name!r} has no [analysis] section (which worlds to"
            " compare)"
        )
    if compares_nothing(scenario):
        raise ScenarioError(f"analysis.removals: {NEEDS_A_FAULT}")
    plant = plant or scenario.build_plant()
    factual, fixed = scenario._factual(plant)
    if plant.symptoms is None:
        raise ScenarioError(f"analysis: plant {plant.name} declares no symptoms to score")
    symptoms = tuple(an.symptoms) if an.symptoms is not None else tuple(plant.symptoms.default)
    bad = [s for s in symptoms if s not in plant.symptoms.names]
    if bad:
        raise ScenarioError(
            f"analysis.symptoms: unknown symptom(s) {bad} of {plant.name};"
            f" known: {list(plant.symptoms.names)}"
        )
    try:
        sets = removal_sets(plant, [f.id for f in scenario.faults], an.removals, an.candidates)
    except CaseError as exc:
        raise ScenarioError(f"analysis.{exc}") from None
    criteria = ()
    rob = scenario.robustness
    if rob is not None and rob.criteria is not None:
        try:
            criteria = resolve_criteria(
                rob.criteria, sets, symptoms, plant.symptoms, name=f"scenario {scenario.name!r}"
            )
        except CaseError as exc:
            raise ScenarioError(f"robustness.criteria: {exc}") from None
    try:
        return Case(
            name=scenario.name,
            plant=plant,
            factual=factual,
            removals=sets,
            controller=scenario.controller.build(plant),
            exogenous=scenario.exogenous(),
            sensors=scenario.sensors.build(),
            options=scenario.options(an.record_rate),
            seed=scenario.seed,
            nominal=scenario.nominal_parameters(plant),
            fixed=fixed,
            settings=score_settings(scenario, plant),
            symptoms=symptoms,
            criteria=criteria,
        )
    except CaseError as exc:  # pragma: no cover - the parts were checked above
        raise ScenarioError(str(exc)) from None


# -- loading ----------------------------------------------------------------------------------
def _path(loc: tuple[Any, ...], data: Any) -> str:
    """A pydantic error location as the user wrote it: ``faults[1].delta``, without the
    union tags pydantic inserts (``reference.piecewise_linear.times.1`` is
    ``reference.times[1]``)."""
    out = ""
    for part in loc:
        if isinstance(part, int) and isinstance(data, list):
            out += f"[{part}]"
            data = data[part] if 0 <= part < len(data) else None
        elif isinstance(data, dict) and part in data:
            out += f".{part}" if out else str(part)
            data = data[part]
        elif isinstance(data, dict) and part == data.get("kind"):
            continue  # the tag of a discriminated union (the profile kind)
        else:
            out += f".{part}" if out else str(part)
            data = None
    return out


def _format(exc: ValidationError, data: Any = None) -> str:
    lines = []
    for err in exc.errors():
        loc = _path(tuple(err["loc"]), data)
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            from counterfault.io.fields import unknown_field

            msg = unknown_field(Scenario, tuple(err["loc"]))
        if err["type"] == "value_error":
            msg = msg.removeprefix("Value error, ")
        given = err.get("input")
        text = repr(given)
        if len(text) > 60:
            text = f"{text[:40]}... ({len(text)} characters)"
        shown = "" if isinstance(given, (dict, list)) else f" (got {text})"
        if err["type"] == "value_error":
            shown = ""  # our own messages give the value
        lines.append(f"{loc}: {msg}{shown}" if loc else f"{msg}{shown}")
    return "\n".join(lines)


def parse_scenario(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as data (the tables of a scenario file, as a dict).

    Parameters
    ----------
    data : dict
        The scenario's fields as a TOML file holds them; ``"plant"`` may be an in-memory
        :class:`~counterfault.scm.model.Plant` in place of a name or a plant file.
    source : str, default "<scenario>"
        Where the data came from, the first word of every error message.

    Returns
    -------
    Scenario
        The validated, frozen scenario.

    Raises
    ------
    ScenarioError
        Every problem, each with its field path and rule (``faults[1].delta: ...``).

    Examples
    --------
    >>> from counterfault import parse_scenario
    >>> parse_scenario({"duration": 1.0, "faults": [{"id": "FMF1", "relative": 5.0}]}).dt
    0.0001
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: a scenario is a table, got {type(data).__name__}")
    flags: list[str] = []
    _booleans(data, Scenario, "", flags)
    if flags:
        raise ScenarioError(f"{source}: invalid scenario\n" + "\n".join(flags))
    try:
        sc = Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: invalid scenario\n{_format(exc, data)}") from None
    try:
        plant = sc.build_plant()
        sc.factual_world(plant)
        sc.exogenous().profiles(plant)  # every input has a valid profile
        sc.controller.build(plant)  # every loop's controller
        if sc.analysis is not None and not compares_nothing(sc):
            build_case(sc, plant)  # removal sets and criteria, checked by the domain
        elif sc.analysis is not None:  # nothing to compare: its scores are still checked
            score_settings(sc, plant)
        elif sc.robustness is not None and sc.robustness.criteria is not None:
            raise ScenarioError(
                "robustness.criteria: the scenario has no [analysis] section to compare"
            )
        if sc.robustness is not None and sc.robustness.parameters is not None:
            try:
                plant.parameter_subset(sc.robustness.parameters)
            except ValueError as exc:
                raise ScenarioError(f"robustness.parameters: {exc}") from None
        if sc.abduction is not None:
            bad = [k for k in sc.abduction.priors if k not in plant.parameter_names]
            if bad:
                raise ScenarioError(
                    f"abduction.priors: unknown parameter(s) {bad}; known:"
                    f" {list(plant.parameter_names)}"
                )
            listed = [f.id for f in sc.faults]
            bad = [f for f in sc.abduction.fit_onsets if f not in listed]
            if bad:
                raise ScenarioError(
                    f"abduction.fit_onsets: {bad} are not faults of this scenario (its"
                    f" faults: {listed})"
                )
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: invalid scenario\n{exc}") from None
    except ValueError as exc:
        raise ScenarioError(f"{source}: invalid scenario\n{exc}") from None
    return sc


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a TOML scenario file, or a built-in scenario.

    Parameters
    ----------
    path : str or os.PathLike
        The scenario file, or a built-in scenario name (``counterfault scenarios`` lists
        them: ``overheating``, ``angle-ripple``, ``overdetermined``, ``three-tank``).

    Returns
    -------
    Scenario
        The validated, frozen scenario (edit it with ``replace``, ``with_parameters``,
        ``with_fault``).

    Raises
    ------
    TypeError
        ``path`` is not a str or os.PathLike.
    ScenarioError
        A missing or unreadable file, invalid TOML, or every problem of its content with its
        field path.

    Examples
    --------
    >>> from counterfault import load_scenario
    >>> load_scenario("overheating").duration
    1200.0
    """
    from counterfault.io.builtin import builtin_path

    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise TypeError(
            f"load_scenario: path must be a file path or a built-in scenario name, got {path!r}"
        )
    if not str(path).strip():
        raise ValueError("load_scenario: path is empty (give a scenario file or a built-in name)")
    p = Path(path)
    if not p.exists():
        bp = builtin_path(str(path)) if p.name == str(path) else None
        if bp is None:
            raise ScenarioError(f"{path}: no such file (and not a built-in scenario name)")
        p = bp
    if p.is_dir():
        raise ScenarioError(f"{p}: is a folder, not a scenario file")
    if not p.is_file():
        raise ScenarioError(f"{p}: not a regular file (a scenario is a TOML file)")
    try:
        if p.stat().st_size > MAX_FILE_BYTES:
            raise ScenarioError(
                f"{p}: {p.stat().st_size} bytes is too large for a scenario file (at most"
                f" {MAX_FILE_BYTES} bytes)"
            )
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    except ValueError as exc:  # an integer beyond Python's digit limit
        raise ScenarioError(f"{p}: not usable TOML: {exc}") from None
    plant = data.get("plant")
    if isinstance(plant, str) and plant.endswith(".toml") and not Path(plant).is_absolute():
        data = {**data, "plant": str((p.parent / plant).resolve())}  # relative to the file
    return parse_scenario(data, str(p))
