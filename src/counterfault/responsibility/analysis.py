"""Counterfactual fault responsibility (paper §3.3, eqs. 11-13 and 19).

Abduction is trivial here (the simulated factual state is known, as in the paper); action is
building the worlds do(S = 0) for each removal set S; prediction is simulating them together,
sharing initial state, inputs and noise, with the controller recomputed in each.  Scores are
compared with the factual world: R_{i->s} = S_s(fact) - S_s(-i) (eq. 13); a fault set is
*necessary* for an event that happens in the factual world and not without it (eq. 19); it
*contributes severity* when its removal lowers the event's score by more than the plant's
symptom set counts (for the motor: the peak winding temperature by more than 5 K, or J_angle).
Scores, events and their words come from the plant's symptom set
(:mod:`counterfault.symptoms.base`), never from a plant's variable names.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from counterfault.responsibility.case import Case
from counterfault.responsibility.worlds import comparison_worlds, factual_with_parameters
from counterfault.scm.interventions import World
from counterfault.sim.engine import SimOptions, simulate
from counterfault.sim.result import BatchResult

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


__all__ = ["Branch", "Explanation", "Verdict", "compare", "explain"]


@dataclass(frozen=True)
class Branch:
    """One world of the comparison with its scores and events."""

    name: str
    removed: tuple[str, ...]
    scores: dict[str, float]
    events: dict[str, bool]
    negative_control: bool
    identical_to_factual: bool | None  # bit for bit (negative controls only)
    headline: tuple[str, ...] = ()  # the scores the plant's symptom set shows first

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "removed": list(self.removed),
            **{k: self.scores[k] for k in self.headline},
            "scores": dict(self.scores),
            "events": dict(self.events),
            "negative_control": self.negative_control,
            "identical_to_factual": self.identical_to_factual,
        }


@dataclass(frozen=True)
class Verdict:
    fault: str
    removed: tuple[str, ...]
    symptom: str
    necessary: bool
    severity: float
    contributes: bool
    negative_control: bool
    text: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "fault": self.fault,
            "removed": list(self.removed),
            "symptom": self.symptom,
            "necessary": self.necessary,
            "severity": self.severity,
            "contributes": self.contributes,
            "negative_control": self.negative_control,
            "text": self.text,
        }


#: the temperature convention of every frame (``frame.attrs["temperatures"]``)
TEMPERATURES = (
    "a column whose name ends in _C is in degrees Celsius (as the paper states its limits);"
    " every other temperature is in K (SI), as the trajectories hold them"
)
_HINT = ".worlds, .verdicts, .to_frame(), .verdicts_frame(), .plot()"


def world_index(branches: Sequence[Branch], name: Any = None, removed: Any = None) -> int:
    """The index of the world named ``name``, or removing the fault ``name``, or removing the
    fault set ``name`` / ``removed`` (in any order); a KeyError lists the worlds."""
    if name is not None and removed is not None:
        raise TypeError("world: give the name or removed=..., not both")
    if name is None and removed is None:
        raise TypeError("world: give a world name, a fault id or removed=(fault ids)")
    key = name if name is not None else removed
    if isinstance(key, str):
        if name is not None:
            for i, b in enumerate(branches):
                if b.name == key:
                    return i
        want: frozenset | None = frozenset([key])
    elif isinstance(key, (Sequence, set, frozenset)) and all(isinstance(f, str) for f in key):
        want = frozenset(key)
    else:
        raise TypeError(
            "world: a world name or fault id (str) or a sequence of fault ids, got"
            f" {type(key).__name__}"
        )
    for i, b in enumerate(branches):
        if frozenset(b.removed) == want and not b.name.startswith("model:"):
            return i
    names = [b.name for b in branches]
    raise KeyError(
        f"no world {key!r}; worlds: {names} (by name, by a fault id removed: world('FMF1'), or"
        " by the faults removed: world(removed=('FEF4', 'FMF1')))"
    )


@dataclass(frozen=True)
class Explanation:
    """The result of a counterfactual comparison: data (``to_dict``, ``to_frame``); the
    renderings (terminal and Markdown tables, figures) are functions of it in
    :mod:`counterfault.report`."""

    scenario: str
    dt: float
    settings: Any  # the plant's score settings
    branches: tuple[Branch, ...]
    verdicts: tuple[Verdict, ...]
    result: BatchResult = field(repr=False)
    symptoms: tuple[str, ...] = ("thermal", "angle")

    @property
    def symptom_set(self) -> Any:
        """The plant's symptom set (:class:`counterfault.symptoms.base.SymptomSet`)."""
        return self.result.plant.symptoms

    @property
    def factual(self) -> Branch:
        """The factual world (the first)."""
        return self.branches[0]

    @property
    def worlds(self) -> tuple[Branch, ...]:
        """Every world of the comparison, the factual one first (``branches`` is the older
        name of the same tuple)."""
        return self.branches

    def world(
        self,
        name: str | Sequence[str] | None = None,
        /,
        *,
        removed: str | Sequence[str] | None = None,
    ) -> Branch:
        """One world, by its name, by a fault id removed, or by the set of faults removed.

        Parameters
        ----------
        name : str or sequence of str, optional
            The world's name (``"do(FMF1=0)"``, ``"factual"``), a fault id (``"FMF1"``: the
            world that removes it alone) or a sequence of fault ids (in any order).
        removed : str or sequence of str, optional
            The faults the world removes (``()``: the factual world).

        Returns
        -------
        Branch
            The world's name, removed faults, scores and events.

        Raises
        ------
        KeyError
            No such world; the message lists the worlds.
        TypeError
            ``name`` or ``removed`` of another type, or both given.

        Examples
        --------
        >>> import counterfault as cf
        >>> ex = cf.explain("overheating", duration=2.0, record_rate=None)
        >>> ex.world("FMF1").name, ex.world(removed=("FMF1",)).name
        ('do(FMF1=0)', 'do(FMF1=0)')
        """
        return self.branches[world_index(self.branches, name, removed)]

    def branch(self, name: str) -> Branch:
        """The world named ``name`` (the older spelling of :meth:`world`).

        Parameters
        ----------
        name : str
            As :meth:`world` takes it.

        Returns
        -------
        Branch
            The world.

        Raises
        ------
        KeyError
            No such world; the message lists the worlds.

        Examples
        --------
        >>> ex.branch("do(FMF1=0)") is ex.world("FMF1")   # doctest: +SKIP
        True
        """
        return self.world(name)

    @property
    def units(self) -> dict[str, str]:
        """The unit of each score the plant's symptom set titles (``max_Tw_C``: degC)."""
        from counterfault.display.text import unit_of_title

        out = {}
        for title, key in self.symptom_set.table_columns(self.symptoms):
            u = unit_of_title(title)
            if u is not None:
                out[key] = u
        for key in self.factual.scores:
            if key.endswith("_C"):
                out.setdefault(key, "degC")
        return out

    def to_frame(self) -> pd.DataFrame:
        """One row per world with every score and event.

        Returns
        -------
        pandas.DataFrame
            Indexed by world name; columns ``removed``, every score, ``event_<name>``,
            ``negative_control`` and ``identical_to_factual``.  ``frame.attrs["units"]``
            gives the unit of each score; a name ending in ``_C`` is in degrees Celsius,
            every other quantity is SI (trajectories hold temperatures in K).

        Examples
        --------
        >>> import counterfault as cf
        >>> cf.explain("overheating", duration=2.0, record_rate=None).to_frame().index[0]
        'factual'
        """
        import pandas as pd

        rows = []
        for b in self.branches:
            row: dict[str, Any] = {"world": b.name, "removed": "+".join(b.removed) or "none"}
            row.update(b.scores)
            row.update({f"event_{k}": v for k, v in b.events.items()})
            row["negative_control"] = b.negative_control
            row["identical_to_factual"] = b.identical_to_factual
            rows.append(row)
        df = pd.DataFrame(rows).set_index("world")
        df.attrs["units"] = self.units
        df.attrs["temperatures"] = TEMPERATURES
        return df

    def verdicts_frame(self) -> pd.DataFrame:
        """One row per verdict (fault set, event): necessary, severity, contributes, text.

        Returns
        -------
        pandas.DataFrame
            Columns ``fault``, ``removed``, ``symptom``, ``necessary``, ``severity``,
            ``contributes``, ``negative_control``, ``text`` (the CSV ``verdicts.csv``);
            ``frame.attrs["severity"]`` says what the severity measures.

        Examples
        --------
        >>> import counterfault as cf
        >>> ex = cf.explain("overheating", duration=2.0, record_rate=None)
        >>> list(ex.verdicts_frame().columns[:3])
        ['fault', 'removed', 'symptom']
        """
        import pandas as pd

        df = pd.DataFrame([v.to_dict() for v in self.verdicts])
        if len(df):
            df["removed"] = ["+".join(v.removed) for v in self.verdicts]
        df.attrs["severity"] = (
            "the drop of the event's score when the fault set is removed, in the score's unit"
            " (see Explanation.units)"
        )
        return df

    def plot(self, *, ax: Any = None, path: Any = None) -> Any:
        """Factual against counterfactual worlds, in the panels of the plant's symptom set.

        Parameters
        ----------
        ax : sequence of matplotlib Axes, optional
            One Axes per panel to draw into (default: a new figure).
        path : str or os.PathLike, optional
            Also save the figure there (PNG, SVG, PDF by the suffix).

        Returns
        -------
        matplotlib.figure.Figure
            The figure (built without pyplot: the session's backend is unchanged).

        Raises
        ------
        ValueError
            Nothing was recorded (``record_rate=None``), or ``ax`` holds the wrong number of
            Axes.

        Examples
        --------
        >>> import counterfault as cf
        >>> fig = cf.explain("overheating", duration=2.0).plot()
        >>> len(fig.axes) > 0
        True
        """
        from counterfault.display.plots import comparison_plot, saved

        return saved(comparison_plot(self, ax=ax), path)

    def __repr__(self) -> str:
        from counterfault.display.text import explanation_tables, short_text

        return short_text(self._header(), explanation_tables(self), _HINT)

    def _repr_html_(self) -> str:
        from counterfault.display.text import explanation_tables, html_block

        return html_block(self._header(), explanation_tables(self), _HINT)

    def _header(self) -> str:
        return (
            f"Explanation {self.scenario!r}: {len(self.branches)} worlds, dt = {self.dt:g} s,"
            f" symptoms {', '.join(self.symptoms)}"
        )

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` object (its keys are an interface: other tools read them).

        Returns
        -------
        dict
            ``scenario``, ``dt``, ``symptoms``, ``temperature_source``, ``branches`` (the
            worlds) and ``verdicts``.

        Examples
        --------
        >>> sorted(ex.to_dict())[:2]   # doctest: +SKIP
        ['branches', 'dt']
        """
        return {
            "scenario": self.scenario,
            "dt": self.dt,
            "symptoms": list(self.symptoms),
            "temperature_source": self.symptom_set.note,
            "branches": [b.to_dict() for b in self.branches],
            "verdicts": [v.to_dict() for v in self.verdicts],
        }


def explain(
    case: Case | CaseSource,
    *,
    dt: float | None = None,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    parameters: Mapping[str, float] | None = None,
    counterfactual_parameters: Mapping[str, float] | None = None,
    seed: int | None = None,
) -> Explanation:
    """Simulate the factual world and every removal world together, then compare.

    ``case`` is a :class:`~counterfault.responsibility.case.Case`, or anything with a
    ``case()`` method that builds one (a :class:`~counterfault.io.scenario.Scenario`;
    :func:`counterfault.explain` also takes a scenario file or a built-in name).
    ``record_rate`` [Hz] overrides the case's storage rate (None: no trajectories).
    ``parameters`` replaces the factual world's parameters (a drawn "real" motor);
    ``counterfactual_parameters``, if given, are used by the removal worlds instead (the
    analyst's model, for the mismatch study), and a ``model:factual`` world with those
    parameters and the factual faults is added beside the real one.
    """
    case = as_case(case)
    factual = case.factual if parameters is None else factual_with_parameters(case, parameters)
    worlds = comparison_worlds(case, factual, case.removals, counterfactual_parameters)
    opts = case.options
    if record_rate != "analysis":
        opts = replace(opts, record_rate=record_rate)  # type: ignore[arg-type]
    if dt is not None:
        opts = replace(opts, dt=dt)
    seeds = (case.seed if seed is None else seed,)
    res = simulate_comparison(case, worlds, opts, seeds, progress)
    return compare(case.name, res, case.settings, case.symptoms)


class CaseSource(Protocol):
    """Something that builds a case (a scenario)."""

    def case(self) -> Case: ...


def as_case(obj: Case | CaseSource) -> Case:
    """``obj`` if it is a Case, else ``obj.case()``; a TypeError names what was given."""
    if isinstance(obj, Case):
        return obj
    build = getattr(obj, "case", None)
    if not callable(build):
        raise TypeError(
            f"expected a Case or a Scenario, got {type(obj).__name__} (counterfault.explain"
            " also takes a scenario file or a built-in scenario name)"
        )
    case = build()
    if not isinstance(case, Case):  # pragma: no cover - a foreign case() method
        raise TypeError(f"{type(obj).__name__}.case() returned {type(case).__name__}")
    return case


def simulate_comparison(
    case: Case,
    worlds: Sequence[World],
    options: SimOptions | None = None,
    seeds: Sequence[int] | None = None,
    progress: Callable[[int, int], None] | None = None,
    record_worlds: int | None = None,
) -> BatchResult:
    """Simulate comparison worlds together, with the case's controller, inputs, sensors and
    the symptom reductions (the one place explain() and the robustness studies share);
    ``record_worlds``: record only the first worlds (:func:`counterfault.sim.engine.simulate`)."""
    return simulate(
        case.plant,
        worlds,
        controller=case.controller,
        exogenous=case.exogenous,
        options=case.options if options is None else options,
        sensors=case.sensors,
        seeds=(case.seed,) if seeds is None else seeds,
        reductions=case.plant.symptoms.reductions(),
        symptom_params=case.plant.symptoms.symptom_params(case.settings),
        nominal=case.nominal,
        progress=progress,
        record_worlds=record_worlds,
    )


def _identical(res: BatchResult, a: int, b: int) -> bool:
    same = all(np.array_equal(v[a], v[b]) for v in res.reductions.values())
    same &= all(np.array_equal(v[a], v[b]) for v in res.final_state.values())
    if res.recorded(a) and res.recorded(b):
        same &= bool(np.array_equal(res.records[a], res.records[b]))
    return bool(same)


def compare(name: str, res: BatchResult, st: Any, symptoms: tuple[str, ...]) -> Explanation:
    """Scores, events and verdicts from a simulated batch (world 0 is the factual one), with
    the plant's symptom set and score settings ``st``."""
    sym = res.plant.symptoms
    fact_world = res.worlds[0]
    active = set(fact_world.active)
    # negative controls are compared with the world they were derived from: the factual one,
    # or in a mismatch study the analyst's model of it
    ref = res.names.index("model:factual") if "model:factual" in res.names else 0
    branches = []
    for w, world in enumerate(res.worlds):
        sc = sym.scores(res.reductions, w, st, symptoms)
        ev = sym.events(sc, st, symptoms)
        removed = tuple(world.removed)
        neg = bool(removed) and not (set(removed) & active)
        branches.append(
            Branch(
                world.name,
                removed,
                sc,
                ev,
                neg,
                _identical(res, ref, w) if neg else None,
                tuple(sym.headline),
            )
        )
    fact = branches[0]
    ev_names = sym.scored_events(symptoms)
    verdicts = []
    for b in branches:
        if not b.removed:
            continue
        label = "+".join(b.removed)
        for ev in ev_names:
            verdicts.append(_verdict(sym, label, b, fact, ev, st))
    return Explanation(name, res.dt, st, tuple(branches), tuple(verdicts), res, symptoms)


def _verdict(sym: Any, label: str, b: Branch, fact: Branch, ev: str, st: Any) -> Verdict:
    words = sym.event_words[ev]
    sev = sym.severity(ev, fact.scores, b.scores, st)
    severity, contributes, sev_txt = sev.value, sev.contributes, sev.text
    necessary = fact.events[ev] and not b.events[ev]
    if b.negative_control:
        same = (
            "identical to the factual world bit for bit"
            if b.identical_to_factual
            else ("NOT identical to the factual world: the comparison does not share its inputs")
        )
        # one line per event: each names its own, so that they do not repeat alike
        text = f"{label} is inactive in the factual world (negative control of {words}): {same}"
    elif not fact.events[ev]:
        text = (
            f"no {words.removeprefix('the ')} in the factual world: {label} has nothing to be"
            f" necessary for ({sev_txt})"
        )
    elif necessary:
        text = f"{label} is necessary for {words}: removing it prevents the event ({sev_txt})"
    elif contributes:
        text = f"{label} adds {sev.amount} of severity to {words} but is not necessary ({sev_txt})"
    else:
        text = f"{label} is neither necessary for nor adds severity to {words} ({sev_txt})"
    return Verdict(
        label,
        b.removed,
        ev,
        necessary,
        float(severity),
        bool(contributes),
        b.negative_control,
        text,
    )
