"""Plant declarations: variables, parameters, mechanisms, faults, and the derived causal graph.

A :class:`Plant` is pure data.  Each state variable has a mechanism for its time derivative and
each algebraic variable a mechanism for its value; a mechanism is an :class:`Expression` whose
free names are its parents.  Faults are named magnitudes that appear inside the mechanisms they
modify (zero when the fault is absent), so ``do(F_i = 0)`` is a change of data, never of code.
The causal graph is derived from the declarations (:meth:`Plant.graph`), never drawn by hand.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

from counterfault.scm.expr import LIBM, Expression

if TYPE_CHECKING:  # pragma: no cover
    import networkx as nx

Sign = Literal["nonnegative", "positive", "any"]


class PlantError(ValueError):
    """A plant declaration that is inconsistent (unknown names, cycles, duplicates)."""


@dataclass(frozen=True)
class Parameter:
    """A constant of the plant.  ``default`` is in SI units given by ``unit``."""

    name: str
    default: float
    unit: str
    doc: str
    sign: Sign = "positive"
    source: str = ""

    def check(self, value: float) -> None:
        """Raise ``ValueError`` if ``value`` is not allowed for this parameter."""
        if not math.isfinite(value):
            raise ValueError(f"parameter {self.name!r} must be finite, got {value!r}")
        if self.sign == "positive" and not value > 0:
            raise ValueError(f"parameter {self.name!r} must be > 0 [{self.unit}], got {value!r}")
        if self.sign == "nonnegative" and value < 0:
            raise ValueError(f"parameter {self.name!r} must be >= 0 [{self.unit}], got {value!r}")


@dataclass(frozen=True)
class Input:
    """An exogenous input u(t): the same samples are fed to every world of a comparison."""

    name: str
    unit: str
    doc: str


@dataclass(frozen=True)
class State:
    """A state variable x with mechanism ``dx/dt := derivative``."""

    name: str
    unit: str
    doc: str
    derivative: Expression


@dataclass(frozen=True)
class Algebraic:
    """An algebraic variable with mechanism ``v := expr``, re-evaluated at every RK4 stage.

    With ``hold=True`` it is evaluated once from the state at the start of each step and held
    over the step, like the inputs (used for the angular gates, see docs/model.md).
    """

    name: str
    unit: str
    doc: str
    expr: Expression
    hold: bool = False


@dataclass(frozen=True)
class FaultDef:
    """A fault: a named magnitude that enters the mechanism of ``mechanism``.

    ``relative_to`` names the parameter a relative magnitude is a fraction of ("Δk = 0.05·k0");
    ``shape`` maps the fault's shape arguments (e.g. ``theta0``) to plant parameters.
    ``limit`` optionally gives (parameter, factor): the magnitude must stay below
    ``factor * parameter`` (a demagnetisation cannot remove more than the whole constant).
    """

    id: str
    description: str
    mechanism: str
    unit: str
    sign: Sign = "nonnegative"
    relative_to: str | None = None
    shape: Mapping[str, str] = field(default_factory=dict)
    limit: tuple[str, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", MappingProxyType(dict(self.shape)))


@dataclass(frozen=True)
class Sensor:
    """A measured channel y = signal + noise, sampled at ``rate`` [Hz] from a state, an input
    or an algebraic variable (a transmitter ``y = kc h + bias`` is an algebraic the sensor
    reads: no invented lag state).  A sensor of an input, or of an algebraic that reads an
    actuator, is sampled after the controller's tick (it sees the new command); the others
    before it."""

    name: str
    signal: str
    rate: float
    sigma: float
    unit: str
    quantum: float = 0.0  # encoder step [unit]; 0 = no quantisation

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"sensor {self.name!r}: rate must be > 0 Hz, got {self.rate!r}")
        if self.sigma < 0:
            raise ValueError(f"sensor {self.name!r}: sigma must be >= 0, got {self.sigma!r}")
        if self.quantum < 0:
            raise ValueError(f"sensor {self.name!r}: quantum must be >= 0, got {self.quantum!r}")


@dataclass(frozen=True)
class Loop:
    """A feedback loop the plant offers: a controller drives input ``actuator`` from the
    measurements of sensor ``sensor`` toward a reference of the sensor's signal.

    ``feedforward`` maps the controller's feed-forward terms to expressions over the plant's
    parameters (its *design model*), evaluated with the nominal parameters:
    ``acceleration`` [actuator unit per (signal unit/s^2)] multiplies the reference's second
    derivative, ``velocity`` [actuator unit per (signal unit/s)] its first derivative.
    """

    actuator: str
    sensor: str
    feedforward: Mapping[str, Expression] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ff = {
            k: v if isinstance(v, Expression) else Expression(v)
            for k, v in self.feedforward.items()
        }
        bad = [k for k in ff if k not in FEEDFORWARD_TERMS]
        if bad:
            raise PlantError(
                f"loop {self.actuator}<-{self.sensor}: unknown feed-forward term(s) {bad};"
                f" known: {list(FEEDFORWARD_TERMS)}"
            )
        object.__setattr__(self, "feedforward", MappingProxyType(ff))

    def feedforward_gain(self, term: str, nominal: Mapping[str, float]) -> float:
        """The feed-forward gain ``term`` from the nominal parameters (0 if not declared)."""
        expr = self.feedforward.get(term)
        return 0.0 if expr is None else float(expr.evaluate(nominal, LIBM))


#: The feed-forward terms a loop may declare (see :class:`Loop`).
FEEDFORWARD_TERMS = ("acceleration", "velocity")

#: The input roles a plant may declare: which input an exogenous shorthand feeds.
INPUT_ROLES = ("load", "ambient")


@dataclass(frozen=True)
class Panel:
    """One panel of a plant's trajectory figure: recorded channels against time.

    ``channels`` are (channel, label) pairs (states, ``<sensor>_meas``, inputs, ``ref``);
    ``offset`` is subtracted before plotting (273.15 shows kelvin channels in degC).
    """

    ylabel: str
    channels: tuple[tuple[str, str], ...]
    offset: float = 0.0


@dataclass(frozen=True)
class Estimation:
    """What estimation from a measured log needs of a plant (docs/plants.md, "Estimation").

    ``log_inputs`` are the inputs a log must carry (default: every loop's actuator command,
    the controller's recorded output; an exogenous input a log lacks comes from the
    scenario's profile).  ``priors`` maps a parameter to the relative half-width of the
    uniform prior on its healthy value (default: the plant's ``uncertain`` parameters at
    ``default_tolerance``).  ``channels`` are the sensors the fit compares (default: every
    sensor that does not read an actuator: replayed, a command explains itself).  ``report``
    are the hidden states reported over time with a band; ``initial`` the states whose initial
    value is estimated (the others start as the plant's ``initial`` says).
    ``reduced_model`` names a module with a hand-written reduced model (the fast path, e.g.
    ``counterfault.plants.dc_motor_abduction``); None: the generic estimator
    (:mod:`counterfault.abduction.generic`), which works for every plant.  ``substitute`` are
    sensors, each reading a state directly, whose logged values stand in for their states in
    the generic estimator: those states are not simulated, their equations are fitted in
    integral form (:mod:`counterfault.abduction.decoupled`; for fast states measured with
    little noise, e.g. the motor's current and speed).
    """

    log_inputs: tuple[str, ...] | None = None
    priors: Mapping[str, float] = field(default_factory=dict)
    default_tolerance: float = 0.25
    channels: tuple[str, ...] | None = None
    report: tuple[str, ...] = ()
    initial: tuple[str, ...] = ()
    reduced_model: str | None = None
    substitute: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "substitute", tuple(self.substitute))
        if self.log_inputs is not None:
            object.__setattr__(self, "log_inputs", tuple(self.log_inputs))
        if self.channels is not None:
            object.__setattr__(self, "channels", tuple(self.channels))
        object.__setattr__(self, "report", tuple(self.report))
        object.__setattr__(self, "initial", tuple(self.initial))
        object.__setattr__(self, "priors", MappingProxyType(dict(self.priors)))
        for k, v in {**self.priors, "default_tolerance": self.default_tolerance}.items():
            if isinstance(v, bool) or not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise PlantError(f"estimation.priors.{k}: a tolerance in [0, 1), got {v!r}")

    def check(self, plant: Plant) -> None:
        """Raise :class:`PlantError` where a name is not the plant's."""
        sensors = [s.name for s in plant.sensors]
        for what, names, allowed in (
            ("log_inputs", self.log_inputs or (), plant.input_names),
            ("priors", tuple(self.priors), plant.parameter_names),
            ("channels", self.channels or (), sensors),
            ("report", self.report, plant.state_names + plant.algebraic_names),
            ("initial", self.initial, plant.state_names),
            ("substitute", self.substitute, sensors),
        ):
            bad = [n for n in names if n not in allowed]
            if bad:
                raise PlantError(
                    f"estimation.{what}: {bad} are not names of {plant.name} that fit there;"
                    f" allowed: {list(allowed)}"
                )
        if self.channels is not None and not self.channels:
            raise PlantError("estimation.channels: at least one sensor to fit")
        for name in self.substitute:
            sig = plant.sensor(name).signal
            if sig not in plant.state_names:
                raise PlantError(
                    f"estimation.substitute: sensor {name!r} reads {sig!r}, not a state; a"
                    " substituted sensor must read a state directly (its states:"
                    f" {list(plant.state_names)})"
                )
            if sig in self.initial:
                raise PlantError(
                    f"estimation.substitute: sensor {name!r} reads {sig!r}, which"
                    " estimation.initial lists: a substituted state is measured, its initial"
                    " value is not estimated"
                )
            if name not in self.fit_channels(plant):
                raise PlantError(
                    f"estimation.substitute: sensor {name!r} is not one of the fitted"
                    f" channels {list(self.fit_channels(plant))}"
                )

    def tolerances(self, plant: Plant) -> dict[str, float]:
        """Relative half-width of the healthy-value prior of each parameter that has one."""
        out = {p: self.default_tolerance for p in plant.uncertain}
        out.update(self.priors)
        return out

    def fit_channels(self, plant: Plant) -> tuple[str, ...]:
        if self.channels is not None:
            return self.channels
        return tuple(s.name for s in plant.sensors if s.signal not in plant.actuators)

    def required_inputs(self, plant: Plant) -> tuple[str, ...]:
        return self.log_inputs if self.log_inputs is not None else plant.actuators


@dataclass(frozen=True)
class Plant:
    """A time-indexed structural causal model: x_{t+dt} := f(x_t, parents_t, u_t).

    ``loops`` are the feedback loops a controller closes (actuator input, controlled sensor,
    feed-forward design model); ``initial`` maps each state to a function of (parameters,
    inputs at t=0) giving its default initial value.  ``stiff_probes`` returns states at which
    the dt check linearises.  The plant also declares its *roles*: ``roles`` maps an input role
    (``load``, ``ambient``) to the input it names; ``uncertain`` are the parameters a
    robustness study draws by default; ``symptoms`` is the plant's symptom set (scores and
    events, see :mod:`counterfault.symptoms.base`); ``panels`` its trajectory figure;
    ``summary`` what a simulation summary reports (key -> (``max`` or ``rms``, recorded
    channel, offset subtracted)); ``gates`` the algebraic variables (switching functions of
    the state) a scenario's ``simulation.hold_gates`` evaluates once per step; ``estimation``
    what estimation from a log needs (:class:`Estimation`).
    """

    name: str
    doc: str
    parameters: tuple[Parameter, ...]
    inputs: tuple[Input, ...]
    states: tuple[State, ...]
    algebraics: tuple[Algebraic, ...]
    faults: tuple[FaultDef, ...]
    sensors: tuple[Sensor, ...]
    loops: tuple[Loop, ...]
    initial: Mapping[str, Callable[[Mapping[str, float], Mapping[str, float]], float]]
    stiff_probes: Callable[[Mapping[str, float], Mapping[str, float]], list[dict[str, float]]]
    roles: Mapping[str, str] = field(default_factory=dict)
    uncertain: tuple[str, ...] = ()
    symptoms: Any = None
    panels: tuple[Panel, ...] = ()
    summary: Mapping[str, tuple[str, str, float]] = field(default_factory=dict)
    gates: tuple[str, ...] = ()
    estimation: Estimation = field(default_factory=Estimation)

    def __repr__(self) -> str:
        """What the plant is made of, in one line per kind (the full data: its fields)."""

        def names(items: Any) -> str:
            shown = [x.name if hasattr(x, "name") else x.id for x in items]
            text = ", ".join(shown[:12]) + (f", ... ({len(shown)})" if len(shown) > 12 else "")
            return f"{len(shown)} ({text})" if shown else "0"

        return (
            f"Plant {self.name!r}: states {names(self.states)}; inputs {names(self.inputs)};"
            f" parameters {names(self.parameters)}; faults {names(self.faults)}; sensors"
            f" {names(self.sensors)}; loops"
            f" {', '.join(f'{lp.sensor} -> {lp.actuator}' for lp in self.loops)}"
        )

    def __post_init__(self) -> None:
        names: list[str] = (
            [p.name for p in self.parameters]
            + [u.name for u in self.inputs]
            + [s.name for s in self.states]
            + [a.name for a in self.algebraics]
            + [f.id for f in self.faults]
        )
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise PlantError(f"plant {self.name!r}: names declared twice: {sorted(dup)}")
        known = set(names)
        for mech_name, expr in self.mechanisms().items():
            unknown = [n for n in expr.names if n not in known]
            if unknown:
                raise PlantError(
                    f"plant {self.name!r}: mechanism of {mech_name!r} reads unknown names {unknown}"
                )
        for f in self.faults:
            if f.mechanism not in self.variable_names:
                raise PlantError(f"fault {f.id}: mechanism {f.mechanism!r} is not a variable")
            if f.id not in self.mechanisms()[f.mechanism].names:
                raise PlantError(f"fault {f.id}: it does not appear in the mechanism it modifies")
            for p in list(f.shape.values()) + ([f.relative_to] if f.relative_to else []):
                if p not in self.parameter_names:
                    raise PlantError(f"fault {f.id}: {p!r} is not a parameter")
        object.__setattr__(self, "loops", tuple(self.loops))
        object.__setattr__(self, "roles", MappingProxyType(dict(self.roles)))
        object.__setattr__(self, "uncertain", tuple(self.uncertain))
        object.__setattr__(self, "panels", tuple(self.panels))
        object.__setattr__(self, "summary", MappingProxyType(dict(self.summary)))
        if not self.loops:
            raise PlantError(f"plant {self.name!r}: no control loop (an actuator and a sensor)")
        sensor_names = {s.name for s in self.sensors}
        for lp in self.loops:
            if lp.actuator not in self.input_names:
                raise PlantError(f"loop actuator {lp.actuator!r} is not an input")
            if lp.sensor not in sensor_names:
                raise PlantError(f"loop sensor {lp.sensor!r} is not a sensor")
            for term, expr in lp.feedforward.items():
                bad = [n for n in expr.names if n not in self.parameter_names]
                if bad:
                    raise PlantError(
                        f"loop {lp.actuator}: feed-forward {term!r} reads {bad}, not parameters"
                    )
        if len({lp.actuator for lp in self.loops}) != len(self.loops):
            raise PlantError(f"plant {self.name!r}: two loops drive the same actuator")
        rates = {self.sensor(lp.sensor).rate for lp in self.loops}
        if len(rates) > 1:
            raise PlantError(f"plant {self.name!r}: the loops' sensors must share one rate")
        for role, inp in self.roles.items():
            if role not in INPUT_ROLES:
                raise PlantError(f"role {role!r}: unknown; known: {list(INPUT_ROLES)}")
            if inp not in self.input_names or inp in self.actuators:
                raise PlantError(f"role {role!r}: {inp!r} is not an exogenous input")
        bad = [p for p in self.uncertain if p not in self.parameter_names]
        if bad:
            raise PlantError(f"uncertain: {bad} are not parameters")
        object.__setattr__(self, "gates", tuple(self.gates))
        bad = [g for g in self.gates if g not in self.algebraic_names]
        if bad:
            raise PlantError(f"gates: {bad} are not algebraic variables")
        signals = set(self.state_names) | set(self.input_names) | set(self.algebraic_names)
        for s in self.sensors:
            if s.signal not in signals:
                raise PlantError(
                    f"sensor {s.name!r} reads {s.signal!r}: not a state, input or algebraic"
                )
        self.algebraic_order()  # raises on algebraic cycles
        self.estimation.check(self)

    # -- roles -----------------------------------------------------------------------------
    @property
    def actuator(self) -> str:
        """The first loop's actuator input."""
        return self.loops[0].actuator

    @property
    def controlled(self) -> str:
        """The first loop's controlled sensor."""
        return self.loops[0].sensor

    @functools.cached_property
    def actuators(self) -> tuple[str, ...]:
        """Every loop's actuator input, in loop order."""
        return tuple(lp.actuator for lp in self.loops)

    @functools.cached_property
    def exogenous_inputs(self) -> tuple[str, ...]:
        """The inputs no controller drives (fed from profiles shared by every world)."""
        return tuple(u for u in self.input_names if u not in self.actuators)

    # -- name tables -----------------------------------------------------------------------
    @functools.cached_property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @functools.cached_property
    def input_names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.inputs)

    @functools.cached_property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @functools.cached_property
    def algebraic_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.algebraics)

    @functools.cached_property
    def variable_names(self) -> tuple[str, ...]:
        return self.state_names + self.algebraic_names

    @functools.cached_property
    def fault_ids(self) -> tuple[str, ...]:
        return tuple(f.id for f in self.faults)

    @functools.cached_property
    def _parameter_table(self) -> dict[str, Parameter]:
        return {p.name: p for p in self.parameters}

    def parameter(self, name: str) -> Parameter:
        return self._parameter_table[name]

    def fault(self, fault_id: str) -> FaultDef:
        for f in self.faults:
            if f.id == fault_id:
                return f
        raise KeyError(fault_id)

    def sensor(self, name: str) -> Sensor:
        for s in self.sensors:
            if s.name == name:
                return s
        raise KeyError(name)

    def parameter_subset(self, names: Iterable[str]) -> tuple[str, ...]:
        """``names`` in the plant's order; unknown or repeated names, or none, are refused."""
        if isinstance(names, str):
            names = [names]
        given = [str(p) for p in names]
        known = list(self.parameter_names)
        unknown = [p for p in given if p not in known]
        if unknown:
            raise PlantError(f"unknown parameter(s) {unknown} of {self.name}; known: {known}")
        if len(set(given)) != len(given):
            raise PlantError(f"a parameter is named twice: {given}")
        if not given:
            raise PlantError("no parameter given")
        return tuple(p for p in known if p in given)

    def defaults(self) -> dict[str, float]:
        return {p.name: p.default for p in self.parameters}

    def mechanisms(self) -> dict[str, Expression]:
        """Variable name -> its mechanism (derivative for states, value for algebraics)."""
        out = {s.name: s.derivative for s in self.states}
        out.update({a.name: a.expr for a in self.algebraics})
        return out

    def algebraic_order(self, replaced: Mapping[str, Expression] | None = None) -> tuple[str, ...]:
        """Algebraic variables in an order where each comes after the algebraics it reads."""
        mech = self.mechanisms()
        if replaced:
            mech.update(replaced)
        alg = set(self.algebraic_names)
        order: list[str] = []
        state: dict[str, int] = {}

        def visit(n: str, path: tuple[str, ...]) -> None:
            if state.get(n) == 2:
                return
            if state.get(n) == 1:
                cycle = " -> ".join(path[path.index(n) :] + (n,))
                raise PlantError(f"algebraic loop (no state in between): {cycle}")
            state[n] = 1
            for p in mech[n].names:
                if p in alg:
                    visit(p, path + (n,))
            state[n] = 2
            order.append(n)

        for a in self.algebraic_names:
            visit(a, ())
        return tuple(order)

    # -- the causal graph ------------------------------------------------------------------
    def graph(
        self,
        *,
        cut: tuple[str, ...] = (),
        replaced: Mapping[str, Expression] | None = None,
        include_parameters: bool = False,
        include_faults: bool = True,
        include_loops: bool = False,
    ) -> nx.DiGraph:
        """The summary causal graph derived from the mechanisms.

        An edge ``a -> b`` means ``a`` is read by the mechanism of ``b`` (for a state, its
        derivative: the edge stands for ``a_t -> b_{t+dt}``).  ``cut`` lists variables under a
        constant intervention ``do(X := c)``: their incoming edges are removed.  Node attribute
        ``kind`` is one of ``state``, ``algebraic``, ``input``, ``fault``, ``parameter``;
        with ``include_loops`` the loops are drawn too: each sensor (``kind`` ``sensor``) reads
        its signal, each loop's controller (``kind`` ``controller``, named ``C:<actuator>``)
        reads its sensor and drives its actuator (signal -> sensor -> controller -> actuator).
        """
        import networkx as nx

        g = nx.DiGraph(name=self.name)
        for s in self.states:
            g.add_node(s.name, kind="state", unit=s.unit, doc=s.doc)
        for a in self.algebraics:
            g.add_node(a.name, kind="algebraic", unit=a.unit, doc=a.doc)
        for u in self.inputs:
            g.add_node(u.name, kind="input", unit=u.unit, doc=u.doc)
        if include_faults:
            for f in self.faults:
                g.add_node(f.id, kind="fault", unit=f.unit, doc=f.description)
        if include_parameters:
            for p in self.parameters:
                g.add_node(p.name, kind="parameter", unit=p.unit, doc=p.doc)
        mech = self.mechanisms()
        if replaced:
            mech.update(replaced)
        for target, expr in mech.items():
            if target in cut:
                continue
            for parent in expr.names:
                if parent == target or parent not in g:
                    continue
                g.add_edge(parent, target)
        if include_loops:
            for sn in self.sensors:
                g.add_node(
                    sn.name if sn.name not in g else f"{sn.name} (sensor)",
                    kind="sensor",
                    unit=sn.unit,
                    doc=f"sensor of {sn.signal}, {sn.rate:g} Hz",
                )
            node = {
                sn.name: sn.name if g.nodes[sn.name]["kind"] == "sensor" else f"{sn.name} (sensor)"
                for sn in self.sensors
            }
            for sn in self.sensors:
                g.add_edge(sn.signal, node[sn.name])
            for lp in self.loops:
                c = f"C:{lp.actuator}"
                g.add_node(
                    c, kind="controller", unit="", doc=f"controller {lp.sensor} -> {lp.actuator}"
                )
                g.add_edge(node[lp.sensor], c)
                g.add_edge(c, lp.actuator)
        return g
