"""Declarative symptoms: events "a signal above / below a limit" and "an actuator saturated
for longer than a limit", for plants that declare their events as data (a plant file's
``[symptoms]`` table; the three-tank plant's overflow, minimum-level and pump events).

Each event streams one reduction in the kernel (at every control tick): the maximum of the
signal (``above``), the maximum of its negative (``below``), or the number of ticks with the
actuator's command at or above ``saturation_fraction * u_max`` (``saturated``).  Scores:
``max_<signal>``, ``min_<signal>`` [the signal's unit] and ``saturated_<actuator>_s`` [s].
An event's *severity* is how much a removal lowers its score (the peak, the depth below the
limit, the saturated time); it *contributes* when that exceeds the event's ``margin``.
A scenario overrides a limit by its ``name`` in ``[analysis.limits]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from counterfault.sim.codegen import Reduction
from counterfault.symptoms.base import ComparisonPanel, Severity, StudyFigure

Kind = Literal["above", "below", "saturated"]


@dataclass(frozen=True)
class ThresholdEvent:
    """One declared event.

    ``signal`` is a state (``above`` / ``below``) or a loop's actuator (``saturated``);
    ``limit`` its default limit (the signal's unit; seconds for ``saturated``), overridable
    under ``name``; ``margin`` the severity a removal must remove to count as a contribution;
    ``symptom`` the group a scenario lists in ``analysis.symptoms``; ``words`` the event in a
    verdict ("tank 1 overflowing").
    """

    event: str
    kind: Kind
    signal: str
    limit: float
    name: str
    margin: float
    symptom: str
    words: str
    unit: str = ""

    @property
    def score(self) -> str:
        if self.kind == "above":
            return f"max_{self.signal}"
        if self.kind == "below":
            return f"min_{self.signal}"
        return f"saturated_{self.signal}_s"


@dataclass(frozen=True)
class ThresholdSettings:
    """Limits by name, the saturation level (``saturation_fraction * u_max``).

    ``u_max`` is the first loop's upper limit; ``actuator_limits`` each actuator's (a
    ``saturated`` event reads its own actuator's, ``u_max`` where one is not named).
    """

    limits: Mapping[str, float]
    saturation_fraction: float = 0.98
    u_max: float = 1.0
    actuator_limits: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "limits", MappingProxyType(dict(self.limits)))
        object.__setattr__(self, "actuator_limits", MappingProxyType(dict(self.actuator_limits)))

    def u_max_of(self, actuator: str) -> float:
        return float(self.actuator_limits.get(actuator, self.u_max))


@dataclass(frozen=True)
class ThresholdSymptoms:
    """A symptom set of declared :class:`ThresholdEvent` s (see the module doc).

    ``control_rate`` [Hz] is the plant's control rate (a saturated tick lasts 1/rate s).
    """

    events_declared: tuple[ThresholdEvent, ...]
    control_rate: float
    note: str = "the model's true states (levels) and the controllers' commands"
    panels_declared: tuple[tuple[str, str], ...] = field(default=())  # (signal, ylabel)

    def __post_init__(self) -> None:
        ids = [e.event for e in self.events_declared]
        if len(set(ids)) != len(ids) or not ids:
            raise ValueError(f"symptoms.events: names must be unique and at least one: {ids}")
        names = [e.name for e in self.events_declared]
        if len(set(names)) != len(names):
            raise ValueError(f"symptoms.events: limit names must be unique: {names}")

    # -- the interface -------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(e.symptom for e in self.events_declared))

    @property
    def default(self) -> tuple[str, ...]:
        return self.names

    @property
    def event_words(self) -> dict[str, str]:
        return {e.event: e.words for e in self.events_declared}

    @property
    def headline(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(e.score for e in self.events_declared))

    @property
    def short_titles(self) -> dict[str, str]:
        return {k: k for k in self.headline}

    study_drops: tuple[tuple[str, str], ...] = ()

    def settings(self, analysis: Mapping[str, Any], u_max: float) -> ThresholdSettings:
        given = dict(analysis.get("limits") or {})
        known = {e.name for e in self.events_declared}
        bad = [k for k in given if k not in known]
        if bad:
            raise ValueError(f"limits: unknown limit(s) {bad}; this plant's: {sorted(known)}")
        for k, v in given.items():
            if not math.isfinite(v):
                raise ValueError(f"limits.{k}: must be finite, got {v!r}")
        limits = {e.name: float(given.get(e.name, e.limit)) for e in self.events_declared}
        frac = analysis.get("thresholds", {}).get("saturation_fraction", 0.98)
        return ThresholdSettings(limits, frac, u_max, dict(analysis.get("actuator_limits") or {}))

    def reductions(self) -> tuple[Reduction, ...]:
        out = [Reduction("n_ctrl", "sum", "1.0", "control")]
        for e in self.events_declared:
            if e.kind == "above":
                r = Reduction(f"peak_{e.signal}", "max", e.signal, "control")
            elif e.kind == "below":
                r = Reduction(f"negpeak_{e.signal}", "max", f"-{e.signal}", "control")
            else:
                mask = f"u_cmd_{e.signal} >= sat_level_{e.signal}"
                r = Reduction(f"n_sat_{e.signal}", "sum", "1.0", "control", mask)
            if r not in out:
                out.append(r)
        return tuple(out)

    def symptom_params(self, st: ThresholdSettings) -> dict[str, float]:
        # one level per saturated actuator: its own upper limit
        sat = sorted({e.signal for e in self.events_declared if e.kind == "saturated"})
        return {f"sat_level_{a}": st.saturation_fraction * st.u_max_of(a) for a in sat}

    def scored_events(self, symptoms: Sequence[str]) -> tuple[str, ...]:
        return tuple(e.event for e in self.events_declared if e.symptom in symptoms)

    def scores(
        self, red: Mapping[str, np.ndarray], w: int, st: Any, symptoms: Any = ()
    ) -> dict[str, float]:
        out: dict[str, float] = {}
        for e in self.events_declared:
            if e.kind == "above":
                out[e.score] = float(red[f"peak_{e.signal}"][w])
            elif e.kind == "below":
                out[e.score] = -float(red[f"negpeak_{e.signal}"][w])
            else:
                out[e.score] = float(red[f"n_sat_{e.signal}"][w]) / self.control_rate
        return out

    def _happens(self, e: ThresholdEvent, v: float, st: ThresholdSettings) -> bool:
        lim = st.limits[e.name]
        return bool(v > lim) if e.kind in ("above", "saturated") else bool(v < lim)

    def events(
        self, sc: Mapping[str, float], st: ThresholdSettings, symptoms: Sequence[str] = ()
    ) -> dict[str, bool]:
        return {e.event: self._happens(e, sc[e.score], st) for e in self.events_declared}

    def _event(self, event: str) -> ThresholdEvent:
        for e in self.events_declared:
            if e.event == event:
                return e
        raise KeyError(event)

    def severity(
        self,
        event: str,
        factual: Mapping[str, float],
        removed: Mapping[str, float],
        st: ThresholdSettings,
    ) -> Severity:
        e = self._event(event)
        f, r = factual[e.score], removed[e.score]
        value = (r - f) if e.kind == "below" else (f - r)
        what = {"above": "peak", "below": "minimum", "saturated": "saturated time"}[e.kind]
        sig = e.signal
        unit = " s" if e.kind == "saturated" else (f" {e.unit}" if e.unit else "")
        text = f"{what} {sig} {f:.4g} -> {r:.4g}{unit}"
        return Severity(value, value > e.margin, text, f"{value:.3g}{unit}")

    def table_columns(self, symptoms: Sequence[str]) -> list[tuple[str, str]]:
        scored = set(self.scored_events(symptoms))
        keys = [e.score for e in self.events_declared if e.event in scored]
        return [(k, k) for k in dict.fromkeys(keys)]

    def table_events(self, symptoms: Sequence[str]) -> list[tuple[str, str, str]]:
        return [(ev, ev, ev) for ev in self.scored_events(symptoms)]

    def panels(self, st: ThresholdSettings, symptoms: Sequence[str]) -> tuple[ComparisonPanel, ...]:
        scored = set(self.scored_events(symptoms))
        by_signal: dict[str, list[ThresholdEvent]] = {}
        for e in self.events_declared:
            if e.kind != "saturated" and e.event in scored:
                by_signal.setdefault(e.signal, []).append(e)
        out = []
        for sig, evs in by_signal.items():
            unit = f" [{evs[0].unit}]" if evs[0].unit else ""
            lines = tuple((st.limits[e.name], f"{e.name} = {st.limits[e.name]:g}") for e in evs)
            out.append(ComparisonPanel(f"{sig}{unit}", sig, lines=lines))
        sats = [e for e in self.events_declared if e.kind == "saturated" and e.event in scored]
        for e in sats:
            out.append(ComparisonPanel(f"{e.signal} command", e.signal))
        return tuple(out)

    def study_scores(self, events: Sequence[str]) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self._event(ev).score for ev in events))

    def study_figure(self, st: ThresholdSettings, events: Sequence[str] = ()) -> StudyFigure:
        """The histogram of the first scored event's score (``events``: the scored ones)."""
        e = self._event(events[0]) if events else self.events_declared[0]
        return StudyFigure(
            e.score,
            f"factual {e.score}",
            "none",
            "{}",
            limit=(st.limits[e.name], f"{e.name} = {st.limits[e.name]:g}"),
        )

    def reason(
        self, event: str, label: str, fact: Any, b: Any, st: Any, where: str, model: str
    ) -> str:
        e = self._event(event)
        lim = st.limits[e.name]
        if not fact.events[event]:
            return (
                f"{where} shows no {e.words} ({e.score} {fact.scores[e.score]:.4g}, limit {lim:g})"
            )
        return (
            f"removing {label}{model} did not prevent {e.words} ({e.score}"
            f" {fact.scores[e.score]:.4g} -> {b.scores[e.score]:.4g}, limit {lim:g})"
        )
