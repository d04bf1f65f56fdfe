"""attribute(): the coalition table, its games and causes, and (optionally) responsibility in time.

One call simulates the ``2^|F|`` coalition worlds as one batch; Shapley and Banzhaf values and
pairwise interactions follow per score, actual causes and degrees of responsibility per event
(:mod:`counterfault.attribution.actual_cause`), all from that table.  With ``windows=True``
more batches follow: the point of no return of every actual cause of an event (a but-for
fault alone, faults that overdetermine it together), and the attribution of
``window_score`` over windows of the run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

from counterfault.attribution.actual_cause import Causation, Definition, causation
from counterfault.attribution.coalitions import AttributionSetup, CoalitionTable, coalition_table
from counterfault.attribution.windows import (
    RemovalTime,
    TimeAttribution,
    latest_preventing_removals,
    time_attribution,
)

#: the tables :meth:`Attribution.to_frame` gives
KINDS = ("shapley", "banzhaf", "values", "interactions", "causes", "causation", "coalitions")
_HINT = ".to_frame(kind) for kind in " + ", ".join(KINDS) + "; .plot()"


@dataclass(frozen=True)
class Attribution:
    """Who is responsible, how much, and since when (the result of :func:`attribute`).

    ``shapley[score][fault]``, ``banzhaf[score][fault]``, ``interactions[score][(f1, f2)]``;
    ``causation[event]`` (causes, responsibility, but-for and sufficiency columns);
    ``removal_times[(faults, event)]`` (``faults``: ``FMF1``, or ``FEF1+FMF1`` for a cause of
    several faults repaired together) and ``over_time`` when windows were asked for.
    """

    scenario: str
    table: CoalitionTable
    definition: str
    shapley: dict[str, dict[str, float]]
    banzhaf: dict[str, dict[str, float]]
    interactions: dict[str, dict[tuple[str, str], float]]
    causation: dict[str, Causation]
    removal_times: dict[tuple[str, str], RemovalTime] | None = None
    over_time: TimeAttribution | None = None
    wall_seconds: float = 0.0
    #: the words a sentence uses for each event (the plant's symptom set)
    event_words: Mapping[str, str] = field(default_factory=dict)
    #: the scores the tables and figures show, their short titles, the events' short titles
    shown_scores: tuple[str, ...] = ()
    short: Mapping[str, str] = field(default_factory=dict)
    event_short: Mapping[str, str] = field(default_factory=dict)
    #: the unit of each score the plant's symptom set titles (``max_Tw_C``: degC)
    units: Mapping[str, str] = field(default_factory=dict)

    @property
    def faults(self) -> tuple[str, ...]:
        """The candidate faults, in order."""
        return self.table.faults

    def to_frame(self, kind: str = "shapley") -> pd.DataFrame:
        """One of the attribution's tables as a DataFrame.

        Parameters
        ----------
        kind : {"shapley", "banzhaf", "values", "interactions", "causes", "causation", \
"coalitions"}
            ``shapley`` / ``banzhaf``: one row per fault, one column per score;
            ``values``: one row per (score, fault) with both values and v(all), v(none);
            ``interactions``: one row per pair of faults, one column per score;
            ``causes``: one row per actual cause of each event (its witness and size k);
            ``causation``: one row per (event, fault): but-for, sufficient, responsibility;
            ``coalitions``: one row per coalition world with its scores and events.

        Returns
        -------
        pandas.DataFrame
            ``frame.attrs["units"]``: the unit of each score (a value is in its score's
            unit; a name ending in ``_C`` is in degrees Celsius).

        Raises
        ------
        ValueError
            An unknown ``kind`` (the message lists them).

        Examples
        --------
        >>> import counterfault as cf
        >>> a = cf.attribute("overheating", duration=5.0)
        >>> list(a.to_frame("shapley").index)
        ['FEF4', 'FMF1']
        """
        import pandas as pd

        if not isinstance(kind, str):
            raise TypeError(f"kind must be a str (one of {', '.join(KINDS)}), got {kind!r}")
        fs = self.faults

        def names(c: Any) -> str:
            return "+".join(f for f in fs if f in c)

        if kind in ("shapley", "banzhaf"):
            vals = self.shapley if kind == "shapley" else self.banzhaf
            df = pd.DataFrame({s: [vals[s][f] for f in fs] for s in vals}, index=list(fs))
            df.index.name = "fault"
        elif kind == "values":
            df = pd.DataFrame(
                [
                    {
                        "score": s,
                        "fault": f,
                        "shapley": self.shapley[s][f],
                        "banzhaf": self.banzhaf[s][f],
                        "v_all": self.table[fs].scores[s],
                        "v_none": self.table[()].scores[s],
                    }
                    for s in self.shapley
                    for f in fs
                ]
            ).set_index(["score", "fault"])
        elif kind == "interactions":
            pairs = list(next(iter(self.interactions.values()), {}))
            df = pd.DataFrame(
                {s: [v[p] for p in pairs] for s, v in self.interactions.items()},
                index=pd.MultiIndex.from_tuples(pairs, names=["fault_a", "fault_b"])
                if pairs
                else None,
            )
        elif kind == "causes":
            df = pd.DataFrame(
                [
                    {
                        "event": ev,
                        "cause": names(x.faults),
                        "witness": names(x.witness),
                        "size_k": x.size,
                        "definition": c.definition,
                    }
                    for ev, c in self.causation.items()
                    for x in c.causes
                ],
                columns=["event", "cause", "witness", "size_k", "definition"],
            )
        elif kind == "causation":
            df = pd.DataFrame(
                [
                    {
                        "event": ev,
                        "fault": f,
                        "happened": c.happened,
                        "but_for_necessary": c.but_for[f],
                        "sufficient": c.sufficient[f],
                        "responsibility": c.responsibility[f],
                        "part_of_causes": "; ".join(
                            names(x.faults) for x in c.causes if f in x.faults
                        ),
                    }
                    for ev, c in self.causation.items()
                    for f in fs
                ]
            ).set_index(["event", "fault"])
        elif kind == "coalitions":
            rows = []
            for c in self.table.coalitions:
                row: dict[str, Any] = {"present": names(c.present) or "none"}
                row.update(c.scores)
                row.update({f"event_{k}": v for k, v in c.events.items()})
                rows.append(row)
            df = pd.DataFrame(rows).set_index("present")
        else:
            raise ValueError(
                f"kind: {kind!r} is not a table of an attribution; kinds: {', '.join(KINDS)}"
            )
        df.attrs["units"] = dict(self.units)
        df.attrs["temperatures"] = "a score whose name ends in _C is in degrees Celsius"
        return df

    def plot(self, kind: str = "values", *, ax: Any = None, path: Any = None) -> Any:
        """The attribution as a figure.

        Parameters
        ----------
        kind : {"values", "time"}, default "values"
            ``values``: stacked Shapley and Banzhaf bars per score, from v(none) to v(all);
            ``time``: each fault's share per window and accrued over time (``windows=True``).
        ax : matplotlib Axes or sequence of Axes, optional
            One Axes per panel to draw into (default: a new figure).
        path : str or os.PathLike, optional
            Also save the figure there.

        Returns
        -------
        matplotlib.figure.Figure
            The figure (built without pyplot: the session's backend is unchanged).

        Raises
        ------
        ValueError
            An unknown ``kind``, ``"time"`` without windows, or the wrong number of Axes.

        Examples
        --------
        >>> import counterfault as cf
        >>> fig = cf.attribute("overheating", duration=5.0).plot()
        >>> fig.axes[0].get_title()
        'max_Tw_C'
        """
        from counterfault.display.plots import attribution_plot, saved, time_plot

        if kind == "values":
            return saved(attribution_plot(self, ax=ax), path)
        if kind == "time":
            return saved(time_plot(self, ax=ax), path)
        raise ValueError(f"kind: {kind!r} is not a figure of an attribution; kinds: values, time")

    def _tables(self) -> list[Any]:
        from counterfault.display.text import Table, fmt_degree, fmt_number

        scs = [s for s in self.shown_scores if s in self.shapley] or list(self.shapley)[:2]
        head = ["fault"] + [
            f"{k} {self.short.get(s, s)}" for s in scs for k in ("Shapley", "Banzhaf")
        ]
        rows = [
            [f] + [fmt_number(d[s][f]) for s in scs for d in (self.shapley, self.banzhaf)]
            for f in self.faults
        ]
        notes = []
        for ev, c in self.causation.items():
            causes = "; ".join("+".join(f for f in self.faults if f in x.faults) for x in c.causes)
            resp = ", ".join(f"{f} {fmt_degree(c.responsibility[f])}" for f in self.faults)
            what = "happened" if c.happened else "did not happen"
            notes.append(f"{ev} ({what}): actual causes {causes or 'none'}; responsibility {resp}")
        return [Table(head, rows, None, notes)]

    def _header(self) -> str:
        return (
            f"Attribution {self.scenario!r}: {len(self.faults)} faults ({', '.join(self.faults)}),"
            f" {len(self.table.coalitions)} coalition worlds, {self.definition} HP"
        )

    def __repr__(self) -> str:
        from counterfault.display.text import short_text

        return short_text(self._header(), self._tables(), _HINT)

    def _repr_html_(self) -> str:
        from counterfault.display.text import html_block

        return html_block(self._header(), self._tables(), _HINT)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` object (its keys are an interface: other tools read them).

        Returns
        -------
        dict
            ``faults``, ``coalitions``, ``shapley``, ``banzhaf``, ``interactions``,
            ``actual_causes``, ``responsibility``, ``windows``.

        Examples
        --------
        >>> a.to_dict()["faults"]   # doctest: +SKIP
        ['FEF4', 'FMF1']
        """
        fs = self.faults

        def ordered(c) -> list[str]:
            return [f for f in fs if f in c]

        windows: dict[str, dict[str, Any]] = {}
        for (f, ev), rt in (self.removal_times or {}).items():
            windows.setdefault(ev, {})[f] = rt.to_dict()
        return {
            "faults": list(fs),
            "coalitions": [c.to_dict(fs) for c in self.table.coalitions],
            "shapley": self.shapley,
            "banzhaf": self.banzhaf,
            "interactions": {
                s: {f"{a}+{b}": v for (a, b), v in pairs.items()}
                for s, pairs in self.interactions.items()
            },
            "actual_causes": {
                ev: [
                    {"faults": ordered(c.faults), "witness": ordered(c.witness)} for c in ca.causes
                ]
                for ev, ca in self.causation.items()
            },
            "responsibility": {ev: dict(ca.responsibility) for ev, ca in self.causation.items()},
            "windows": windows,
        }


def attribute(
    setup: AttributionSetup,
    faults: Sequence[str] | None = None,
    *,
    definition: Definition = "modified",
    windows: bool = False,
    window_score: str | None = None,
    n_windows: int = 10,
    progress: Callable[[int, int], None] | None = None,
) -> Attribution:
    """Attribute every score and event of ``setup`` among ``faults`` (default: the active).
    ``window_score`` (default: the first score the plant's symptom set shows, the motor's
    ``max_Tw_C``) is attributed over ``n_windows`` windows when ``windows``."""
    if not isinstance(setup, AttributionSetup):
        raise TypeError(
            f"setup must be an AttributionSetup, got {type(setup).__name__}"
            " (counterfault.attribute takes a scenario in any form: a name, a file, a Scenario"
            " or a Case)"
        )
    t0 = time.perf_counter()
    table = coalition_table(setup, faults, progress)
    display = _display(setup, table)
    if window_score is None:
        window_score = display[0] if display else table.score_names[0]
    fs = table.faults
    shap, banz, inter = {}, {}, {}
    for s in table.score_names:
        g = table.game(s)
        shap[s] = g.shapley()
        banz[s] = g.banzhaf()
        inter[s] = g.interactions()
    caus = {ev: causation(fs, table.event(ev), definition) for ev in table.event_names}
    removal_times = over_time = None
    if windows:
        # every minimal set whose joint repair prevents the event (the modified-HP causes:
        # but-for faults alone, overdetermining faults together)
        pairs = []
        for ev, c in caus.items():
            mod = c if definition == "modified" else causation(fs, table.event(ev), "modified")
            pairs += [(tuple(f for f in fs if f in x.faults), ev) for x in mod.causes]
        removal_times = latest_preventing_removals(setup, pairs, progress=progress)
        if window_score not in table.score_names:
            raise ValueError(
                f"window_score: {window_score!r} is not a finite score; scores:"
                f" {list(table.score_names)}"
            )
        over_time = time_attribution(setup, fs, window_score, n_windows, progress)
    return Attribution(
        setup.name,
        table,
        definition,
        shap,
        banz,
        inter,
        caus,
        removal_times,
        over_time,
        time.perf_counter() - t0,
        event_words=dict(setup.plant.symptoms.event_words),
        shown_scores=display,
        short=_short_titles(setup, display),
        event_short=_event_short(setup),
        units=_units(setup),
    )


def _display(setup: AttributionSetup, table: CoalitionTable) -> tuple[str, ...]:
    """The scores to show: the plant's choice where it has one, else its headline scores."""
    sym = setup.plant.symptoms
    pick = getattr(sym, "attribution_scores", None)
    want = pick(table.event_names) if pick is not None else tuple(sym.headline)
    return tuple(s for s in want if s in table.score_names)


def _short_titles(setup: AttributionSetup, display: Sequence[str]) -> dict[str, str]:
    short = dict(getattr(setup.plant.symptoms, "short_titles", {}) or {})
    return {s: short.get(s, s) for s in display}


def _units(setup: AttributionSetup) -> dict[str, str]:
    from counterfault.display.text import unit_of_title

    out = {}
    try:
        cols = setup.plant.symptoms.table_columns(setup.symptoms)
    except (AttributeError, TypeError):  # pragma: no cover - a minimal symptom set
        cols = []
    for title, key in cols:
        u = unit_of_title(title)
        if u is not None:
            out[key] = u
    return out


def _event_short(setup: AttributionSetup) -> dict[str, str]:
    sym = setup.plant.symptoms
    out = {e: e for e in setup.events}
    try:
        out.update({e: short for e, _, short in sym.table_events(setup.symptoms)})
    except (AttributeError, TypeError):  # pragma: no cover - a minimal symptom set
        pass
    return out
