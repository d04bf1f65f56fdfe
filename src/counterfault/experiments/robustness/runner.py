"""The runner: builds, simulates and scores one batch of runs (in a worker)."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

from counterfault.experiments.robustness.seeds import draw_parameters, run_seeds
from counterfault.experiments.robustness.study import Criterion, _Study
from counterfault.responsibility.analysis import Branch, compare, simulate_comparison
from counterfault.responsibility.worlds import comparison_worlds, factual_with_parameters
from counterfault.scm.interventions import World
from counterfault.sim.divergence import NonFiniteStateError

_SIM_LOCK = threading.Lock()  # one kernel call at a time per process (threaded dask workers)


def _single_thread() -> None:
    """Worker processes step their batch on one thread: parallelism comes from processes."""
    import numba

    numba.set_num_threads(1)


class _Runner:
    """Builds, simulates and scores the runs of one study (cached per worker process)."""

    def __init__(self, study: _Study) -> None:
        self.study = study
        self.case = case = study.scenario.case()
        self.sets = study.removal_sets(case)
        self.nominal = dict(case.nominal)
        self.model = case.factual  # nominal parameters, resolved fault shapes
        self.st: Any = case.settings
        self.sym = case.plant.symptoms
        self.symptoms = case.symptoms
        self.columns = study.columns()
        self.branch_labels, self.removals, self.negative, self.events = study.layout()

    # worlds of one run, with their plain names
    def worlds(self, drawn: Mapping[str, float]) -> list[World]:
        model = self.model.parameters if self.study.mode == "mismatch" else None
        real = factual_with_parameters(self.case, {**self.nominal, **drawn})
        ws = comparison_worlds(self.case, real, self.sets, model)
        if self.study.mode == "mismatch":  # the ground truth: the real motor's own worlds
            ws += [ws[0].without(S, name="true:" + "+".join(S)) for S in self.sets]
        return ws

    def iter_batch(self, indices: Sequence[int]) -> Iterator[list[dict[str, Any]]]:
        """The rows of runs ``indices`` as they are ready: one at a time in an abduction
        study (its runs are stepped in turn), all at once otherwise (one engine call)."""
        if self.study.mode == "abduction":
            from counterfault.experiments.robustness.abduction import abduction_rows

            runs = []
            for i in indices:
                gen, seed = run_seeds(self.study.seed, i)
                drawn = draw_parameters(self.nominal, self.study.parameters, self.study.spread, gen)
                runs.append((i, seed, drawn))
            for row in abduction_rows(self, runs):
                yield [row]
            return
        yield self.batch(indices)

    def batch(self, indices: Sequence[int]) -> list[dict[str, Any]]:
        if self.study.mode == "abduction":
            done = {r["run"]: r for rows in self.iter_batch(indices) for r in rows}
            return [done[i] for i in indices]
        rows: dict[int, dict[str, Any]] = {}
        ready: list[tuple[int, int, dict[str, float], list[World]]] = []
        for i in indices:
            gen, seed = run_seeds(self.study.seed, i)
            drawn = draw_parameters(self.nominal, self.study.parameters, self.study.spread, gen)
            try:
                ready.append((i, seed, drawn, self.worlds(drawn)))
            except ValueError as exc:
                rows[i] = self.error_row(i, seed, drawn, f"drawn parameters refused: {exc}")
        rows.update(self.simulate(ready))
        return [rows[i] for i in indices]

    def simulate(
        self, ready: list[tuple[int, int, dict[str, float], list[World]]]
    ) -> dict[int, dict[str, Any]]:
        if not ready:
            return {}
        worlds: list[World] = []
        spans = []
        for g, (i, _, _, ws) in enumerate(ready):
            spans.append((len(worlds), len(worlds) + len(ws)))
            worlds += [replace(w, name=f"run{i}/{w.name}", group=g) for w in ws]
        try:
            with _SIM_LOCK:
                res = simulate_comparison(
                    self.case,
                    worlds,
                    replace(self.case.options, record_rate=None),
                    [seed for _, seed, _, _ in ready],
                )
        except (ValueError, ArithmeticError) as exc:
            if len(ready) > 1:  # find the run(s) at fault; the others still count
                out: dict[int, dict[str, Any]] = {}
                for r in ready:
                    out.update(self.simulate([r]))
                return out
            i, seed, drawn, _ = ready[0]
            why = str(exc) if isinstance(exc, NonFiniteStateError) else f"simulation refused: {exc}"
            return {i: self.error_row(i, seed, drawn, why)}
        out = {}
        for (i, seed, drawn, ws), (a, b) in zip(ready, spans, strict=True):
            sub = replace(
                res,
                worlds=tuple(ws),
                records=None if res.records is None else res.records[a:b],
                reductions={k: v[a:b] for k, v in res.reductions.items()},
                final_state={k: v[a:b] for k, v in res.final_state.items()},
                controller_state={k: v[a:b] for k, v in res.controller_state.items()},
            )
            exp = compare(self.case.name, sub, self.st, self.symptoms)
            out[i] = self.row(i, seed, drawn, exp.branches)
        return out

    # rows
    def _label(self, b: Branch) -> str:
        if b.name.startswith("true:"):
            return "true:" + ("+".join(b.removed) if b.removed else "factual")
        if b.removed:
            return "+".join(b.removed)
        return "model" if b.name == "model:factual" else "factual"

    def row(
        self, i: int, seed: int, drawn: Mapping[str, float], branches: Sequence[Branch]
    ) -> dict[str, Any]:
        by = {self._label(b): b for b in branches}
        # the analyst judges the factual world it has: the drawn motor itself (perturbed), its
        # nominal model (mismatch) or its estimate (abduction); the truth is the real motor's
        fact = by["model"] if self.study.mode == "mismatch" else branches[0]
        true_fact = by.get("true:factual", branches[0])
        ok: dict[str, bool] = {}
        extra: dict[str, Any] = {}
        why: list[str] = []
        for c in self.study.criteria:
            b = by[c.label]
            said = bool(fact.events[c.event] and not b.events[c.event])
            if not self.study.scored_against_truth:
                good = said
                if not good:
                    why.append(f"{c.key}: {self.reason(c, fact, b)}")
            else:
                tb = by[f"true:{c.label}"]
                truth = bool(true_fact.events[c.event] and not tb.events[c.event])
                good = said == truth
                extra[f"truth[{c.key}]"] = truth
                extra[f"analyst[{c.key}]"] = said
                if not good:
                    why.append(f"{c.key}: {self.disagreement(c, said, fact, b, true_fact, tb)}")
            ok[c.key] = good
        row: dict[str, Any] = {
            "run": int(i),
            "seed": int(seed),
            "status": "ok",
            "success": all(ok.values()),
        }
        row.update({f"success[{k}]": v for k, v in ok.items()})
        row.update(extra)
        row["reason"] = "; ".join(why)
        for lab in self.branch_labels:
            b = by[lab]
            for k in self.sym.study_scores(self.events):
                row[f"{k}[{lab}]"] = float(b.scores[k])
            for e in self.events:
                row[f"{e}[{lab}]"] = bool(b.events[e])
        for d, k in self.sym.study_drops:
            for r in self.removals:
                row[f"{d}[{r}]"] = float(fact.scores[k] - by[r].scores[k])
        for n in self.negative:
            row[f"identical[{n}]"] = bool(by[n].identical_to_factual)
        row.update({f"param[{p}]": float(drawn[p]) for p in self.study.parameters})
        return row

    def error_row(self, i: int, seed: int, drawn: Mapping[str, float], msg: str) -> dict[str, Any]:
        msg = " ".join(str(msg).split())
        row: dict[str, Any] = {}
        for name, kind in self.columns[:-1]:
            row[name] = {"float": math.nan, "bool": False, "str": "", "int": 0}[kind]
        row.update(run=int(i), seed=int(seed), status="error", reason=msg)
        row.update({f"param[{p}]": float(drawn[p]) for p in self.study.parameters})
        return row

    def disagreement(
        self, c: Criterion, said: bool, fact: Branch, b: Branch, tfact: Branch, tb: Branch
    ) -> str:
        """Why the analyst's verdict differs from the ground truth (the event's scores, in
        the words of the plant's symptom set)."""
        who = "nominal model" if self.study.mode == "mismatch" else "estimate"
        verdict = "necessary" if said else "not necessary"
        analyst = self.sym.severity(c.event, fact.scores, b.scores, self.st).text
        truth = self.sym.severity(c.event, tfact.scores, tb.scores, self.st).text
        return (
            f"the {who} says {c.label} is {verdict}, the real plant's worlds say otherwise"
            f" (analyst {analyst}; truth {truth})"
        )

    def reason(self, c: Criterion, fact: Branch, b: Branch) -> str:
        where = (
            "the real plant (factual world)"
            if self.study.mode == "mismatch"
            else "the factual world"
        )
        model = " (analyst's model)" if self.study.mode == "mismatch" else ""
        return self.sym.reason(c.event, c.label, fact, b, self.st, where, model)


_RUNNERS: dict[str, _Runner] = {}

#: where a study worker process sends each row as soon as it is ready (set by the processes
#: backend's worker initializer; None elsewhere): the driver stores it, and counts it in the
#: progress, before the worker's whole batch is done
_ROW_QUEUE: Any = None


def _send_rows_to(rows: Any) -> None:
    """Send each row of this process's batches to ``rows`` (a queue) as it is ready."""
    global _ROW_QUEUE
    _ROW_QUEUE = rows


def _iter_batch(study: _Study, indices: tuple[int, ...]) -> Iterator[list[dict[str, Any]]]:
    """The rows of runs ``indices`` as they are ready (:meth:`_Runner.iter_batch`)."""
    _single_thread()
    key = study.digest()
    runner = _RUNNERS.get(key)
    if runner is None:
        _RUNNERS.clear()
        runner = _RUNNERS[key] = _Runner(study)
    yield from runner.iter_batch(indices)


def _run_batch(study: _Study, indices: tuple[int, ...]) -> list[dict[str, Any]]:
    """The rows of runs ``indices``: a pure function of its arguments (safe to retry).  In a
    study worker, each row also goes to :data:`_ROW_QUEUE` as soon as it is ready."""
    done: dict[int, dict[str, Any]] = {}
    for rows in _iter_batch(study, indices):
        if _ROW_QUEUE is not None and len(rows) < len(indices):
            _ROW_QUEUE.put(rows)
        done.update((r["run"], r) for r in rows)
    return [done[i] for i in indices]
