"""Structural diagnosability: the bipartite model of a plant, its Dulmage–Mendelsohn parts,
redundancy, MSO sets, detectable faults, the isolability matrix and sensor suggestions.

The structural method of the Fault Diagnosis Toolbox (Frisk, Krysander, Jung 2017): a model is
a set of equations over unknown variables, known variables and faults; only *which* variables
each equation reads matters.  :meth:`StructuralModel.from_plant` derives it from the plant's own
mechanisms (the free names of each expression):

- one equation per algebraic variable (``v = expr``) and per state derivative
  (``dx/dt = expr``), one per used sensor (``y = signal``);
- each derivative ``dx/dt`` is an unknown of its own, tied to ``x`` by a *differential
  constraint* ``dx/dt = d/dt x`` (the toolbox's ``DiffConstraint``); in *mixed* causality (the
  only one implemented here: any variable may be differentiated or integrated) that is
  structurally the same as lumping ``dx/dt`` into ``x``, as shared/guide/DIAGNOSIS.md did;
- known: every sensor's measurement ``<sensor>_meas`` and every input except those declared
  unknown (``unknown_inputs``, e.g. an unmeasured load); parameters are constants;
- a fault enters the one equation of its ``mechanism`` and no other (the toolbox's rule, and
  the modelling trap of DIAGNOSIS.md: a fault read by two mechanisms must be given an
  intermediate algebraic variable ``k_eff = k - F`` read by the others).

Isolability (single faults, mixed causality, Frisk et al. IEEE TSMC-A 42(5) 2012):
``isolable[fi][fj]`` is true when fault fi *present* can be told from fj, i.e. some residual is
sensitive to fi and not to fj: fi's equation lies in the over-determined part M+ of the model
without fj's equation.  The toolbox's ``IsolabilityAnalysis`` returns the complement
(``im[i, j] = 1`` means fi is NOT isolable from fj; its docstring says the reverse).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from counterfault.scm.model import Plant

EquationKind = Literal["algebraic", "state", "differential", "sensor"]

#: The isolability convention, written into every result.
CONVENTION = (
    "isolable[fi][fj] is true when fault fi present can be told from fault fj: a residual"
    " exists that is sensitive to fi and not to fj (fi's equation is in the over-determined"
    " part of the model without fj's equation; mixed causality, single faults). The diagonal"
    " is false. Fault Diagnosis Toolbox's IsolabilityAnalysis returns the complement"
    " (im[i, j] = 1 means NOT isolable)."
)


class StructureError(ValueError):
    """A structural model or a request on it that cannot be analysed (names the field)."""


def derivative_name(state: str) -> str:
    """The unknown that stands for ``d state/dt`` (not a valid plant name, so never a clash)."""
    return f"d{state}/dt"


def measurement_name(sensor: str) -> str:
    """The known variable of a sensor's measurement (the engine's ``<sensor>_meas``)."""
    return f"{sensor}_meas"


@dataclass(frozen=True)
class Equation:
    """One equation of a structural model: the unknowns, knowns and faults it reads.

    ``kind`` is ``algebraic`` (v = expr), ``state`` (dx/dt = expr), ``differential`` (the
    constraint dx/dt = d/dt x; ``unknowns`` = (dx/dt, x)) or ``sensor`` (y = signal).
    ``variable`` is what the equation defines (the variable, state, or the sensor's signal).
    """

    name: str
    kind: EquationKind
    unknowns: tuple[str, ...]
    knowns: tuple[str, ...] = ()
    faults: tuple[str, ...] = ()
    variable: str = ""

    def __post_init__(self) -> None:
        for what in ("unknowns", "knowns", "faults"):
            object.__setattr__(self, what, tuple(getattr(self, what)))
        if self.kind not in ("algebraic", "state", "differential", "sensor"):
            raise StructureError(f"equation {self.name!r}: unknown kind {self.kind!r}")
        if self.kind == "differential" and len(self.unknowns) != 2:
            raise StructureError(
                f"equation {self.name!r}: a differential constraint reads exactly two unknowns"
                f" (dx/dt, x), got {list(self.unknowns)}"
            )


@dataclass(frozen=True)
class DMParts:
    """The Dulmage–Mendelsohn decomposition of a set of equations (indices into the model).

    ``minus``/``x_minus``: the under-determined part M- and its unknowns; ``zero_blocks``: the
    just-determined part M0 as its Hall components, each (equations, unknowns), in an order in
    which each block needs only the unknowns of the blocks before it; ``plus``/``x_plus``: the
    over-determined part M+ (the equations that can be checked against the measurements).
    """

    minus: frozenset[int]
    x_minus: frozenset[str]
    zero_blocks: tuple[tuple[frozenset[int], frozenset[str]], ...]
    plus: frozenset[int]
    x_plus: frozenset[str]

    @property
    def redundancy(self) -> int:
        """Structural redundancy |M+| - |X(M+)|."""
        return len(self.plus) - len(self.x_plus)


@dataclass(frozen=True)
class StructuralModel:
    """A bipartite model: equations over unknowns, knowns and faults (names, no values).

    Validated on construction: every name an equation reads is declared, the kinds of name do
    not overlap, and each fault is in exactly one equation.  ``notes`` say how the model was
    derived (skipped sensors, unknown inputs).
    """

    name: str
    equations: tuple[Equation, ...]
    unknowns: tuple[str, ...]
    knowns: tuple[str, ...]
    faults: tuple[str, ...]
    notes: tuple[str, ...] = ()
    sensors: tuple[str, ...] = ()
    sensor_signals: Mapping[str, str] = field(default_factory=dict)
    spare_sensors: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for what in ("equations", "unknowns", "knowns", "faults", "notes", "sensors"):
            object.__setattr__(self, what, tuple(getattr(self, what)))
        object.__setattr__(self, "sensor_signals", MappingProxyType(dict(self.sensor_signals)))
        object.__setattr__(self, "spare_sensors", MappingProxyType(dict(self.spare_sensors)))
        names = list(self.unknowns) + list(self.knowns) + list(self.faults)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise StructureError(f"model {self.name!r}: names declared twice: {dup}")
        enames = [e.name for e in self.equations]
        dup = sorted({n for n in enames if enames.count(n) > 1})
        if dup:
            raise StructureError(f"model {self.name!r}: equations named twice: {dup}")
        xs, zs, fs = set(self.unknowns), set(self.knowns), set(self.faults)
        for e in self.equations:
            for what, declared in (("unknowns", xs), ("knowns", zs), ("faults", fs)):
                bad = [n for n in getattr(e, what) if n not in declared]
                if bad:
                    raise StructureError(
                        f"equation {e.name!r}: {what} {bad} are not declared {what} of the model"
                    )
        for f in self.faults:
            where = [e.name for e in self.equations if f in e.faults]
            if len(where) != 1:
                raise StructureError(
                    f"fault {f!r} appears in {len(where)} equations {where}: a fault must be in"
                    " exactly one equation (give it an intermediate variable of its own)"
                )

    # -- construction from a plant -------------------------------------------------------
    @classmethod
    def from_plant(
        cls,
        plant: Plant,
        sensors: Sequence[str] | None = None,
        unknown_inputs: Sequence[str] = (),
    ) -> StructuralModel:
        """The structural model of ``plant`` measured by ``sensors`` (default: all of them).

        ``unknown_inputs`` are exogenous inputs that are not known (e.g. an unmeasured load);
        an actuator command is always known.  A sensor of a known input adds no unknown and
        carries no fault, so it is left out (said in ``notes``).
        """
        all_sensors = [s.name for s in plant.sensors]
        if sensors is None:
            used = list(all_sensors)
        else:
            used = [str(s) for s in sensors]
            bad = [s for s in used if s not in all_sensors]
            if bad:
                raise StructureError(
                    f"sensors: {bad} are not sensors of {plant.name}; known: {all_sensors}"
                )
            if len(set(used)) != len(used):
                raise StructureError(f"sensors: a sensor is named twice: {used}")
            if not used:
                raise StructureError("sensors: none given; a model without sensors has no test")
        unknown_in = [str(u) for u in unknown_inputs]
        bad = [u for u in unknown_in if u not in plant.exogenous_inputs]
        if bad:
            hint = [u for u in bad if u in plant.actuators]
            why = f" ({hint} are actuator commands, always known)" if hint else ""
            raise StructureError(
                f"unknown_inputs: {bad} are not exogenous inputs of {plant.name}{why};"
                f" exogenous inputs: {list(plant.exogenous_inputs)}"
            )
        if len(set(unknown_in)) != len(unknown_in):
            raise StructureError(f"unknown_inputs: an input is named twice: {unknown_in}")
        variables = set(plant.variable_names) | set(unknown_in)
        known_inputs = [u for u in plant.input_names if u not in unknown_in]
        faults = set(plant.fault_ids)
        fault_home = {f.id: f.mechanism for f in plant.faults}
        eqs: list[Equation] = []
        notes: list[str] = []
        mech = plant.mechanisms()
        for f in plant.faults:
            readers = [v for v, ex in mech.items() if f.id in ex.names and v != f.mechanism]
            if readers:
                raise StructureError(
                    f"fault {f.id} is read by {readers} besides its mechanism {f.mechanism!r}:"
                    " a fault must enter one equation only (give it an intermediate algebraic"
                    " variable of its own, k_eff = k - F, that the other mechanisms read)"
                )

        def parts(target: str, names: Iterable[str]) -> tuple[list[str], list[str], list[str]]:
            xs = [n for n in names if n in variables]
            zs = [n for n in names if n in known_inputs]
            fs = [n for n in names if n in faults and fault_home[n] == target]
            return xs, zs, fs

        for a in plant.algebraics:
            xs, zs, fs = parts(a.name, a.expr.names)
            unknowns = [a.name] + [x for x in xs if x != a.name]
            eqs.append(Equation(a.name, "algebraic", tuple(unknowns), tuple(zs), tuple(fs), a.name))
        for s in plant.states:
            xs, zs, fs = parts(s.name, s.derivative.names)
            d = derivative_name(s.name)
            eqs.append(Equation(f"e_{s.name}", "state", (d, *xs), tuple(zs), tuple(fs), s.name))
            eqs.append(Equation(f"D_{s.name}", "differential", (d, s.name), (), (), s.name))
        skipped = []
        signals = {}
        for sname in used:
            sig = plant.sensor(sname).signal
            signals[sname] = sig
            if sig in known_inputs:
                skipped.append(f"{sname} ({sig})")
                continue
            eqs.append(
                Equation(f"y_{sname}", "sensor", (sig,), (measurement_name(sname),), (), sig)
            )
        if skipped:
            notes.append(
                f"sensor(s) {', '.join(skipped)} measure a known input: no unknown, no fault,"
                " left out of the structure"
            )
        if unknown_in:
            notes.append(f"input(s) {unknown_in} are unknown (not measured)")
        unknowns = (
            list(plant.state_names)
            + [derivative_name(s) for s in plant.state_names]
            + list(plant.algebraic_names)
            + unknown_in
        )
        knowns = known_inputs + [
            measurement_name(s) for s in used if plant.sensor(s).signal not in known_inputs
        ]
        return cls(
            name=plant.name,
            equations=tuple(eqs),
            unknowns=tuple(unknowns),
            knowns=tuple(knowns),
            faults=plant.fault_ids,
            notes=tuple(notes),
            sensors=tuple(used),
            sensor_signals=signals,
            spare_sensors={
                s.signal: s.name
                for s in plant.sensors
                if s.name not in used and s.signal in variables
            },
        )

    # -- incidence ---------------------------------------------------------------------
    def incidence(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, F, Z): equation x unknown, equation x fault, equation x known (0/1; in X a
        differential constraint marks its integrated variable 2 and its derivative 3, as the
        toolbox does)."""
        xi = {n: k for k, n in enumerate(self.unknowns)}
        fi = {n: k for k, n in enumerate(self.faults)}
        zi = {n: k for k, n in enumerate(self.knowns)}
        X = np.zeros((len(self.equations), len(self.unknowns)), dtype=np.int64)
        F = np.zeros((len(self.equations), len(self.faults)), dtype=np.int64)
        Z = np.zeros((len(self.equations), len(self.knowns)), dtype=np.int64)
        for r, e in enumerate(self.equations):
            if e.kind == "differential":
                X[r, xi[e.unknowns[0]]] = 3
                X[r, xi[e.unknowns[1]]] = 2
            else:
                for n in e.unknowns:
                    X[r, xi[n]] = 1
            for n in e.faults:
                F[r, fi[n]] = 1
            for n in e.knowns:
                Z[r, zi[n]] = 1
        return X, F, Z

    def fault_equation(self, fault: str) -> int:
        """Index of the one equation ``fault`` enters."""
        if fault not in self.faults:
            known = list(self.faults)
            raise StructureError(f"fault {fault!r} is not in the model; faults: {known}")
        return next(k for k, e in enumerate(self.equations) if fault in e.faults)

    def _all(self, eqs: Iterable[int] | None) -> frozenset[int]:
        return frozenset(range(len(self.equations))) if eqs is None else frozenset(eqs)

    # -- Dulmage–Mendelsohn ------------------------------------------------------------
    def dm(self, eqs: Iterable[int] | None = None) -> DMParts:
        """The Dulmage–Mendelsohn decomposition of the equations ``eqs`` (default all).

        A maximum matching (networkx, Hopcroft–Karp) and the alternating-path reachability:
        M+ is what unmatched equations reach (equation -> any of its unknowns -> the equation
        matched to it), M- what unmatched unknowns reach (unknown -> any equation reading it ->
        the unknown matched to it); the rest, M0, splits into the strongly connected
        components of the matched dependency graph.
        """
        import networkx as nx
        from networkx.algorithms import bipartite

        E = sorted(self._all(eqs))
        g = nx.Graph()
        enodes = [("e", k) for k in E]
        g.add_nodes_from(enodes)
        for k in E:
            for x in self.equations[k].unknowns:
                g.add_edge(("e", k), ("x", x))
        match = bipartite.hopcroft_karp_matching(g, top_nodes=enodes) if g.number_of_edges() else {}
        xnodes = [n for n in g if n[0] == "x"]
        # M+: from unmatched equations
        seen: set[tuple[str, Any]] = set()
        stack = [n for n in enodes if n not in match]
        while stack:
            n = stack.pop()
            if n in seen:
                continue
            seen.add(n)
            if n[0] == "e":
                stack.extend(g.neighbors(n))
            elif n in match:
                stack.append(match[n])
        plus = frozenset(k for t, k in seen if t == "e")
        x_plus = frozenset(x for t, x in seen if t == "x")
        # M-: from unmatched unknowns
        seen = set()
        stack = [n for n in xnodes if n not in match]
        while stack:
            n = stack.pop()
            if n in seen:
                continue
            seen.add(n)
            if n[0] == "x":
                stack.extend(g.neighbors(n))
            elif n in match:
                stack.append(match[n])
        minus = frozenset(k for t, k in seen if t == "e")
        x_minus = frozenset(x for t, x in seen if t == "x")
        zero = [k for k in E if k not in plus and k not in minus]
        dg = nx.DiGraph()
        dg.add_nodes_from(zero)
        for k in zero:  # k needs the unknowns it reads; each is computed by its matched equation
            for x in self.equations[k].unknowns:
                j = match.get(("x", x))
                if j is not None and j[1] in dg and j[1] != k:
                    dg.add_edge(j[1], k)
        cond = nx.condensation(dg)
        blocks = []
        for c in nx.topological_sort(cond):
            members = frozenset(cond.nodes[c]["members"])
            xs = frozenset(match[("e", k)][1] for k in members)
            blocks.append((members, xs))
        return DMParts(minus, x_minus, tuple(blocks), plus, x_plus)

    def overdetermined(self, eqs: Iterable[int] | None = None) -> frozenset[int]:
        """M+ of the equations ``eqs`` (default all)."""
        return self.dm(eqs).plus

    def redundancy(self, eqs: Iterable[int] | None = None) -> int:
        """Structural redundancy of ``eqs`` (default all): |M+| - |X(M+)|."""
        return self.dm(eqs).redundancy

    def mso_sets(self, limit: int | None = None) -> tuple[frozenset[int], ...]:
        """The minimal structurally over-determined sets (Krysander, Åslund, Nyberg, IEEE
        TSMC-A 38(1) 2008, the basic algorithm: remove one equation at a time from a PSO set
        and take the over-determined part, until the redundancy is one; each PSO set is
        visited once).  With ``limit``, more PSO sets visited than that raise
        :class:`StructureError` (the count grows fast with the redundancy)."""
        found: set[frozenset[int]] = set()
        seen: set[frozenset[int]] = set()
        start = self.overdetermined()
        stack = [start] if start else []
        while stack:
            m = stack.pop()
            if m in seen:
                continue
            seen.add(m)
            if limit is not None and len(seen) > limit:
                raise StructureError(f"MSO search: more than {limit} PSO sets visited")
            parts = self.dm(m)
            if parts.redundancy == 1:
                found.add(m)
                continue
            for e in m:
                sub = self.overdetermined(m - {e})
                if sub and sub not in seen:
                    stack.append(sub)
        return tuple(sorted(found, key=lambda s: sorted(s)))

    # -- detectability and isolability ---------------------------------------------------
    def detectable(self) -> tuple[str, ...]:
        """Faults whose equation lies in M+ (a residual can react to them)."""
        plus = self.overdetermined()
        return tuple(f for f in self.faults if self.fault_equation(f) in plus)

    def isolability(self) -> np.ndarray:
        """``isolable[i, j]``: fault i present can be told from fault j (see :data:`CONVENTION`)."""
        n = len(self.faults)
        out = np.zeros((n, n), dtype=bool)
        every = self._all(None)
        home = [self.fault_equation(f) for f in self.faults]
        for j in range(n):
            plus = self.overdetermined(every - {home[j]})
            for i in range(n):
                if i != j and home[i] in plus:
                    out[i, j] = True
        return out

    def set_isolable(self, present: Iterable[str], other: Iterable[str]) -> bool:
        """Whether the fault set ``present`` can be told from the fault set ``other``: some
        residual reacts to a fault of ``present`` and to none of ``other`` (a fault of
        ``present`` has its equation in M+ of the model without ``other``'s equations).  For
        single faults this is :meth:`isolability`; a set is never told from a superset of it."""
        p, o = list(present), list(other)
        if not p:
            raise StructureError("present: an empty fault set (no fault) has no residual to fire")
        drop = {self.fault_equation(f) for f in o}
        plus = self.overdetermined(self._all(None) - drop)
        return any(self.fault_equation(f) in plus for f in p)

    def classes(self, isolable: np.ndarray | None = None) -> tuple[tuple[str, ...], ...]:
        """Classes of mutually non-isolable detectable faults (neither of a pair can be told
        from the other), as the connected components of that relation, in the faults' order."""
        import networkx as nx

        iso = self.isolability() if isolable is None else isolable
        det = set(self.detectable())
        g = nx.Graph()
        idx = [k for k, f in enumerate(self.faults) if f in det]
        g.add_nodes_from(idx)
        for i, j in itertools.combinations(idx, 2):
            if not iso[i, j] and not iso[j, i]:
                g.add_edge(i, j)
        comps = [sorted(c) for c in nx.connected_components(g)]
        comps.sort(key=lambda c: c[0])
        return tuple(tuple(self.faults[k] for k in c) for c in comps)

    def with_sensor(self, variable: str) -> StructuralModel:
        """The model with one more sensor, on unknown ``variable`` (a state or algebraic)."""
        if variable not in self.unknowns or "/" in variable:
            raise StructureError(
                f"a sensor can only be added on an unknown variable of {self.name};"
                f" got {variable!r}"
            )
        name = f"y_added_{variable}"
        meas = f"{variable}_added_meas"
        eq = Equation(name, "sensor", (variable,), (meas,), (), variable)
        return StructuralModel(
            name=self.name,
            equations=self.equations + (eq,),
            unknowns=self.unknowns,
            knowns=self.knowns + (meas,),
            faults=self.faults,
            notes=self.notes,
            sensors=self.sensors,
            sensor_signals=self.sensor_signals,
            spare_sensors={k: v for k, v in self.spare_sensors.items() if k != variable},
        )

    def measured_variables(self) -> frozenset[str]:
        return frozenset(e.unknowns[0] for e in self.equations if e.kind == "sensor")

    def sensor_candidates(self) -> tuple[str, ...]:
        """Variables one more sensor could measure: states and algebraics not yet measured
        (derivatives and unknown inputs excluded: the plant defines no signal for them)."""
        measured = self.measured_variables()
        defined = [e.variable for e in self.equations if e.kind in ("algebraic", "state")]
        return tuple(v for v in dict.fromkeys(defined) if v not in measured)


@dataclass(frozen=True)
class SensorSuggestion:
    """One added sensor on ``variable`` and what it changes: ``splits`` maps each class it
    splits (joined by '+') to the classes it falls into; ``detects`` the faults it makes
    detectable; ``plant_sensor`` the plant's own sensor of that variable, if it has one that
    the analysis left out."""

    variable: str
    splits: Mapping[str, tuple[tuple[str, ...], ...]]
    detects: tuple[str, ...]
    plant_sensor: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "splits", MappingProxyType(dict(self.splits)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "sensor_on": self.variable,
            "plant_sensor": self.plant_sensor,
            "splits": {k: [list(c) for c in v] for k, v in self.splits.items()},
            "detects": list(self.detects),
        }


def sensor_suggestions(model: StructuralModel) -> tuple[SensorSuggestion, ...]:
    """For every variable one added sensor could measure, the classes it would split and the
    faults it would make detectable; only sensors that change something are returned."""
    base = model.classes()
    det = set(model.detectable())
    out = []
    for v in model.sensor_candidates():
        m2 = model.with_sensor(v)
        new = m2.classes()
        where = {f: k for k, c in enumerate(new) for f in c}
        splits = {}
        for c in base:
            if len(c) < 2:
                continue
            parts: dict[int, list[str]] = {}
            for f in c:
                parts.setdefault(where[f], []).append(f)
            if len(parts) > 1:
                splits["+".join(c)] = tuple(tuple(p) for p in parts.values())
        detects = tuple(f for f in m2.detectable() if f not in det)
        if splits or detects:
            out.append(SensorSuggestion(v, splits, detects, model.spare_sensors.get(v)))
    return tuple(out)


def class_reason(model: StructuralModel, members: Sequence[str]) -> str:
    """Why the faults of one structural class cannot be told apart, in words."""
    by_eq: dict[str, list[str]] = {}
    for f in members:
        e = model.equations[model.fault_equation(f)]
        by_eq.setdefault(e.variable or e.name, []).append(f)
    parts = [
        f"{' and '.join(fs)} enter the same equation ({v})"
        for v, fs in by_eq.items()
        if len(fs) > 1
    ]
    if len(by_eq) > 1:
        eqs = ", ".join(f"{v} ({'+'.join(fs)})" for v, fs in by_eq.items())
        parts.append(
            f"every residual these sensors allow that uses one of the equations {eqs} uses the"
            " others too"
        )
    return "; ".join(parts)
