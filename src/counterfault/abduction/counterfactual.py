"""Counterfactuals from an estimate: action and prediction on the estimated factual world.

The comparison itself is the MAP estimate's: factual and removal worlds built from the
estimated plant, sharing the scenario's known inputs and one noise stream, with the
controller recomputed in each (exactly the worlds :func:`counterfault.explain` builds, with
the estimate in place of the scenario's plant).  Each verdict then gains a probability over
the estimate's uncertainty: ``samples`` posterior draws of the effective parameters (Laplace)
and of the healthy values and unfitted parameters (their priors), each a factual world and
its removal worlds, all stepped in the same engine call as the MAP worlds.

``probability`` is the share of draws in which the verdict's fault set is necessary for the
event; ``robust`` is ``probability >= 0.95 or <= 0.05``; ``margin`` is how far the verdict is
from flipping, ``min(excess(factual), -excess(removed))`` with ``excess`` the peak temperature
minus its limit [K] for a thermal event and ``max(R_theta/R_theta_lim, R_I/R_I_lim) - 1`` for
the angle ripple (positive: necessary), with its 2.5-97.5 % interval over the draws.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from counterfault.abduction.estimate import Estimate, InadequateModel, abduce, posterior_worlds

ROBUST = 0.95
_HINT = ".worlds, .verdicts, .estimate, .to_frame(), .verdicts_frame(), .plot()"


def excess(symptom_set: Any, scores: Mapping[str, float], event: str, st: Any) -> float:
    """How far a world is past the event's threshold (positive: the event happens), from the
    plant's symptom set (NaN where it has no such measure)."""
    fn = getattr(symptom_set, "excess", None)
    return float(fn(event, scores, st)) if fn is not None else math.nan


@dataclass(frozen=True)
class ProbableVerdict:
    """A verdict of the MAP comparison with its probability over the estimate."""

    verdict: Any  # counterfault.responsibility.analysis.Verdict
    probability: float
    robust: bool
    margin: float
    margin_interval: tuple[float, float]
    note: str | None = None

    @property
    def text(self) -> str:
        flag = "robust" if self.robust else "FRAGILE"
        return f"{self.verdict.text} [P = {self.probability:.2f}, {flag}]"

    def to_dict(self) -> dict[str, Any]:
        d = self.verdict.to_dict()
        d.update(
            probability=self.probability,
            robust=self.robust,
            margin=self.margin,
            margin_interval=list(self.margin_interval),
            text=self.text,
        )
        if self.note:
            d["note"] = self.note
        return d


@dataclass(frozen=True)
class LogExplanation:
    """``explain(scenario, log=...)``: the MAP comparison, its estimate, verdict probabilities."""

    explanation: Any  # Explanation of the MAP worlds
    estimate: Estimate
    verdicts: tuple[ProbableVerdict, ...]
    samples: int
    wall_seconds: float = 0.0

    @property
    def branches(self):
        """The MAP comparison's worlds (the older name of :attr:`worlds`)."""
        return self.explanation.branches

    @property
    def worlds(self):
        """The MAP comparison's worlds, the factual one first."""
        return self.explanation.branches

    def world(self, name: Any = None, /, *, removed: Any = None):
        """One world of the MAP comparison (see
        :meth:`counterfault.responsibility.analysis.Explanation.world`).

        Parameters
        ----------
        name : str or sequence of str, optional
            The world's name, a fault id removed, or the fault ids removed.
        removed : str or sequence of str, optional
            The faults the world removes.

        Returns
        -------
        Branch
            The world's scores and events.

        Raises
        ------
        KeyError
            No such world; the message lists the worlds.

        Examples
        --------
        >>> lex.world("FMF1").name   # doctest: +SKIP
        'do(FMF1=0)'
        """
        return self.explanation.world(name, removed=removed)

    def branch(self, name: str):
        """The world named ``name`` (the older spelling of :meth:`world`).

        Parameters
        ----------
        name : str
            As :meth:`world` takes it.

        Returns
        -------
        Branch
            The world of the MAP comparison.

        Examples
        --------
        >>> lex.branch("factual").removed   # doctest: +SKIP
        ()
        """
        return self.explanation.world(name)

    def to_frame(self):
        """One row per world of the MAP comparison (see ``Explanation.to_frame``).

        Returns
        -------
        pandas.DataFrame
            Indexed by world; scores of the model estimated from the log.

        Examples
        --------
        >>> lex.to_frame().index[0]   # doctest: +SKIP
        'factual'
        """
        df = self.explanation.to_frame()
        df.attrs["temperature_source"] = "T_w and T_h of the model estimated from the log"
        return df

    def verdicts_frame(self):
        """One row per verdict with its probability over the posterior draws.

        Returns
        -------
        pandas.DataFrame
            The columns of ``Explanation.verdicts_frame`` and ``probability``, ``robust``,
            ``margin``, ``margin_lo``, ``margin_hi``, ``note``.

        Examples
        --------
        >>> lex.verdicts_frame()["probability"]   # doctest: +SKIP
        """
        import pandas as pd

        rows = []
        for v in self.verdicts:
            d = v.to_dict()
            lo, hi = d.pop("margin_interval")
            d.update(margin_lo=lo, margin_hi=hi, removed="+".join(v.verdict.removed))
            d.setdefault("note", None)
            rows.append(d)
        return pd.DataFrame(rows)

    def plot(self, *, ax: Any = None, path: Any = None) -> Any:
        """The MAP comparison's worlds (see ``Explanation.plot``).

        Parameters
        ----------
        ax : sequence of matplotlib Axes, optional
            One Axes per panel.
        path : str or os.PathLike, optional
            Also save the figure there.

        Returns
        -------
        matplotlib.figure.Figure
            The figure (the estimate's fit: ``.estimate.plot()``).

        Examples
        --------
        >>> fig = lex.plot()   # doctest: +SKIP
        """
        return self.explanation.plot(ax=ax, path=path)

    def _header(self) -> str:
        ex = self.explanation
        return (
            f"LogExplanation {ex.scenario!r}: {len(ex.branches)} worlds from the estimate,"
            f" {self.samples} posterior draws, {self.wall_seconds:.1f} s"
        )

    def __repr__(self) -> str:
        from counterfault.display.text import explanation_tables, short_text

        return short_text(
            self._header(), explanation_tables(self.explanation, self.verdicts), _HINT
        )

    def _repr_html_(self) -> str:
        from counterfault.display.text import explanation_tables, html_block

        return html_block(
            self._header(), explanation_tables(self.explanation, self.verdicts), _HINT
        )

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` object of ``explain --log``.

        Returns
        -------
        dict
            The MAP comparison's object with verdict probabilities and the ``abduction``
            estimate.

        Examples
        --------
        >>> lex.to_dict()["abduction"]["samples"]   # doctest: +SKIP
        4
        """
        d = self.explanation.to_dict()
        d["temperature_source"] = "T_w and T_h of the model estimated from the log"
        d["verdicts"] = [v.to_dict() for v in self.verdicts]
        ab = self.estimate.to_dict()
        ab["samples"] = self.samples
        d["abduction"] = ab
        return d


def _sub(res: Any, idx: list[int]) -> Any:
    """A view of a batch result restricted to some worlds (same inputs, same noise); the
    records of those that lead ``idx`` and were recorded (a call may record its first worlds
    only: they stay the first)."""
    m = 0
    while m < len(idx) and res.recorded(idx[m]):
        m += 1
    return replace(
        res,
        worlds=tuple(res.worlds[i] for i in idx),
        records=None if res.records is None else res.records[idx[:m]],
        reductions={k: v[idx] for k, v in res.reductions.items()},
        final_state={k: v[idx] for k, v in res.final_state.items()},
        controller_state={k: v[idx] for k, v in res.controller_state.items()},
    )


def explain_log(
    case: Any,
    log: Any,
    *,
    samples: int = 16,
    record_rate: float | None | str = "analysis",
    progress: Callable[[int, int], None] | None = None,
    estimate: Estimate | None = None,
    seed: int | None = None,
    **abduce_options: Any,
) -> LogExplanation:
    """Abduce the factual plant of ``case`` from ``log`` (or take ``estimate``), then compare
    the removal worlds built from it; verdicts gain probabilities over ``samples`` draws."""
    import time

    from counterfault.responsibility.analysis import simulate_comparison

    t_start = time.perf_counter()
    est = estimate if estimate is not None else abduce(case, log, **abduce_options)
    plan = LogComparison.plan(case, est, samples, seed=seed)
    opts = case.options
    if record_rate != "analysis":
        opts = replace(opts, record_rate=record_rate)  # type: ignore[arg-type]
    res = simulate_comparison(case, plan.worlds, opts, None, progress)
    ex = plan.score(res)
    return replace(ex, wall_seconds=time.perf_counter() - t_start)


@dataclass(frozen=True)
class LogComparison:
    """The worlds of a comparison from an estimate (MAP first, then posterior groups) and
    how to score them: :meth:`plan` builds, :meth:`score` turns the simulated batch (the
    worlds in this order, possibly followed by others) into a :class:`LogExplanation`."""

    case: Any
    estimate: Estimate
    base: tuple[Any, ...]
    groups: tuple[tuple[Any, ...], ...]
    psets: tuple[tuple[str, ...], ...]
    samples: int

    @classmethod
    def plan(
        cls,
        case: Any,
        est: Estimate,
        samples: int,
        *,
        seed: int | None = None,
        probability_sets: Any = None,
        sets: Any = None,
    ) -> LogComparison:
        """``sets``: the removal sets compared (default: the case's; a study leaves out its
        negative controls); ``probability_sets``: those whose verdicts get a probability
        (default: every set with a candidate fault; a study asks only for its criteria's)."""
        from counterfault.responsibility.worlds import counterfactual_worlds

        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
            raise ValueError(f"samples must be an integer >= 0, got {samples!r}")
        if not est.adequate:
            raise InadequateModel(est.inadequacy())
        sets = case.removals if sets is None else tuple(tuple(S) for S in sets)
        base = counterfactual_worlds(est.world("factual"), sets)
        if probability_sets is None:
            psets = [S for S in sets if set(S) & set(est.faults)]
        else:
            psets = [tuple(S) for S in probability_sets]
        groups = posterior_worlds(est, psets, samples, case.seed if seed is None else seed)
        return cls(case, est, tuple(base), tuple(tuple(g) for g in groups), tuple(psets), samples)

    @property
    def worlds(self) -> list[Any]:
        return list(self.base) + [w for g in self.groups for w in g]

    def score(self, res: Any) -> LogExplanation:
        from counterfault.responsibility.analysis import compare

        case, est, st = self.case, self.estimate, self.case.settings
        sym = case.plant.symptoms

        def scores(red: Any, w: int) -> dict[str, float]:
            return sym.scores(red, w, st, case.symptoms)

        def events(sc: Any) -> dict[str, bool]:
            return sym.events(sc, st, case.symptoms)

        ex = compare(case.name, _sub(res, list(range(len(self.base)))), st, case.symptoms)
        per: dict[tuple[tuple[str, ...], str], list[tuple[bool, float]]] = {}
        off = len(self.base)
        for _g in self.groups:
            fs = scores(res.reductions, off)
            fe = events(fs)
            for j, S in enumerate(self.psets):
                rs = scores(res.reductions, off + 1 + j)
                re_ = events(rs)
                for ev in fe:
                    nec = bool(fe[ev] and not re_[ev])
                    m = min(excess(sym, fs, ev, st), -excess(sym, rs, ev, st))
                    per.setdefault((S, ev), []).append((nec, m))
            off += 1 + len(self.psets)
        active = {fid for fid, fe in est.faults.items() if fe.active}
        fact_b = ex.factual
        out = []
        for v in ex.verdicts:
            b = ex.branch(_name_of(ex, v.removed))
            m_map = min(
                excess(sym, fact_b.scores, v.symptom, st), -excess(sym, b.scores, v.symptom, st)
            )
            draws = per.get((tuple(v.removed), v.symptom))
            if draws:
                p = float(np.mean([d[0] for d in draws]))
                ms = np.array([d[1] for d in draws])
                lo, hi = (float(x) for x in np.percentile(ms, [2.5, 97.5]))
            else:  # no candidate in the set (or no draw asked): the MAP verdict alone
                p, lo, hi = (1.0 if v.necessary else 0.0), m_map, m_map
            note = None
            if v.negative_control:
                pass
            elif not set(v.removed) & active and set(v.removed) & set(est.faults):
                note = "the estimate finds this fault inactive in the log"
            elif set(v.removed) & {"FMF1", "FMF2"} and est.notes:
                note = est.notes[0]
            out.append(
                ProbableVerdict(
                    v, p, p >= ROBUST or p <= 1.0 - ROBUST, float(m_map), (lo, hi), note
                )
            )
        return LogExplanation(ex, est, tuple(out), self.samples)


def _name_of(ex: Any, removed: tuple[str, ...]) -> str:
    for b in ex.branches:
        if tuple(b.removed) == tuple(removed):
            return b.name
    raise KeyError(removed)
