"""The abduction mode of a study: the analyst sees only the drawn motor's log.

Each run draws a "real" motor and simulates its factual world (recorded: its log, of which the
analyst gets the measured channels and the known inputs only, :meth:`Log.from_result`) with
its removal worlds (the ground truth), then hands the log to the estimator: the analyst's
priors are the nominal values +- the study's spread for the drawn parameters (the distribution
the real motor came from), its worlds use a noise stream of their own (the analyst does not
know the real noise), and its verdicts are those of the MAP comparison, with their probability
over ``samples`` posterior draws.  Success is agreement with the ground truth.

The runs of a batch are stepped in turn, each engine call taking one run's analyst worlds
(which need that run's estimate) together with the next run's real-motor worlds (which need
nothing but its drawn parameters): one batch of whole vectors and two noise groups instead of
a one-world log call and a batch with the real motor's worlds beside the analyst's.  No bit
depends on it: a world's bits do not depend on the worlds stepped beside it, on its lane or
on its noise group's number, and the log world alone is recorded (``record_worlds``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from counterfault.abduction.counterfactual import LogComparison, _sub
from counterfault.abduction.estimate import AbductionError, abduce
from counterfault.abduction.log import Log
from counterfault.responsibility.analysis import compare, simulate_comparison
from counterfault.responsibility.worlds import factual_with_parameters
from counterfault.sim.divergence import NonFiniteStateError

#: the log's recording rate is at most this [Hz] (faster channels subsampled)
LOG_RATE = 1000.0


def log_rate(plant: Any, dt: float) -> float:
    """The rate the real plant's log is recorded at [Hz]: its fastest sensor's, at most
    :data:`LOG_RATE`, and a whole number of steps of ``dt`` (the motor: 1 kHz, the
    three-tank: its sensors' 10 Hz)."""
    rates = sorted({s.rate for s in plant.sensors} | {LOG_RATE}, reverse=True)
    for r in rates:
        if r > LOG_RATE:
            continue
        d = 1.0 / (r * dt)
        if round(d) >= 1 and abs(d - round(d)) <= 1e-6 * d:
            return r
    return 1.0 / dt


class _Pending:
    """A run between its two engine calls: its real motor's worlds simulated (the log read,
    the estimate made), its analyst's worlds not yet."""

    def __init__(self, i: int, seed: int, drawn: Mapping[str, float]) -> None:
        self.i, self.seed, self.drawn = i, seed, drawn
        self.truth: Any = None  # the real motor's worlds' result (unrecorded view)
        self.plan: LogComparison | None = None
        self.analyst_seed = int((seed + 0x5EED) % (2**63))
        self.est: Any = None
        self.true_hidden: dict[str, np.ndarray] = {}
        self.t_rec: np.ndarray | None = None


def abduction_rows(
    runner: Any, runs: Sequence[tuple[int, int, Mapping[str, float]]]
) -> Iterator[dict[str, Any]]:
    """The rows of ``runs`` ((index, seed, drawn parameters) each) as they are ready, stepped
    in turn: engine call ``k`` steps run ``k - 1``'s analyst worlds (MAP and posterior, their
    own noise) and run ``k``'s real-motor worlds (the log's noise; its factual world, the log,
    recorded)."""
    rows: dict[int, dict[str, Any]] = {}
    sent: set[int] = set()
    todo = list(runs)
    waiting: _Pending | None = None  # estimated, its analyst worlds not yet stepped
    while todo or waiting is not None:
        nxt = None
        truth_worlds: list[Any] = []
        while todo and nxt is None:
            i, seed, drawn = todo.pop(0)
            try:
                truth_worlds = _truth_worlds(runner, drawn)
                nxt = _Pending(i, seed, drawn)
            except ValueError as exc:
                rows[i] = runner.error_row(i, seed, drawn, f"drawn parameters refused: {exc}")
        analyst = list(waiting.plan.worlds) if waiting is not None and waiting.plan else []
        parts = _step(runner, waiting, analyst, nxt, truth_worlds, rows)
        if waiting is not None and waiting.i not in rows:
            rows[waiting.i] = _score(runner, waiting, parts["analyst"])
        waiting = None
        yield from _unsent(rows, sent)
        if nxt is not None and nxt.i not in rows:
            res = parts["truth"]
            nxt.truth = _sub(replace(res, records=None), list(range(len(truth_worlds))))
            # not views holding every record
            nxt.true_hidden = {h: res.channel(h, 0).copy() for h in runner.study.hidden_states()}
            nxt.t_rec = res.time
            log = Log.from_result(res, 0)
            del res, parts  # the records: the log holds what the analyst sees
            if _estimate(runner, nxt, log, rows):
                waiting = nxt
            del log
        yield from _unsent(rows, sent)


def _unsent(rows: dict[int, dict[str, Any]], sent: set[int]) -> Iterator[dict[str, Any]]:
    for i in [i for i in rows if i not in sent]:
        sent.add(i)
        yield rows[i]


def _truth_worlds(runner: Any, drawn: Mapping[str, float]) -> list[Any]:
    """The real motor's factual world (the log) and its removal worlds, in noise group 0."""
    real = factual_with_parameters(runner.case, {**runner.nominal, **drawn})
    return [replace(real, name="true:factual", group=0)] + [
        replace(real.without(S, name="true:" + "+".join(S)), group=0) for S in runner.sets
    ]


def _step(
    runner: Any,
    waiting: _Pending | None,
    analyst: list[Any],
    nxt: _Pending | None,
    truth_worlds: list[Any],
    rows: dict[int, dict[str, Any]],
) -> dict[str, Any]:
    """One engine call: ``nxt``'s real-motor worlds first (its log world recorded), then
    ``waiting``'s analyst worlds; on failure each part again alone, so that the error row
    goes to the run whose worlds failed.  Returns the result of each part that ran."""
    case = runner.case
    parts: list[tuple[str, _Pending, list[Any], int]] = []
    if nxt is not None:
        parts.append(("truth", nxt, truth_worlds, nxt.seed))
    if waiting is not None:
        parts.append(("analyst", waiting, analyst, waiting.analyst_seed))
    if not parts:
        return {}

    def call(chosen: list[tuple[str, _Pending, list[Any], int]]) -> Any:
        worlds: list[Any] = []
        for g, (_, _, ws, _) in enumerate(chosen):
            worlds += [replace(w, group=g) for w in ws]
        recording = chosen[0][0] == "truth"
        # folded (the faults the scenario leaves out do not enter the step): the same bits,
        # ~20 % less stepping; its kernel, compiled once per machine and cached, serves
        # every call of every run
        options = replace(
            case.options,
            record_rate=log_rate(case.plant, case.options.dt) if recording else None,
            fold_absent=True,
        )
        return simulate_comparison(
            case, worlds, options, [seed for *_, seed in chosen], record_worlds=int(recording)
        )

    def error(run: _Pending, exc: Exception) -> None:
        msg = str(exc) if isinstance(exc, NonFiniteStateError) else f"simulation refused: {exc}"
        rows[run.i] = runner.error_row(run.i, run.seed, run.drawn, msg)

    try:
        res = call(parts)
    except (NonFiniteStateError, ValueError) as exc:
        if len(parts) == 1:
            error(parts[0][1], exc)
            return {}
        out = {}
        for part in parts:
            try:
                out[part[0]] = call([part])
            except (NonFiniteStateError, ValueError) as exc1:
                error(part[1], exc1)
        return out
    out = {}
    a = 0
    for name, _, ws, _ in parts:
        out[name] = res if a == 0 else _sub(res, list(range(a, a + len(ws))))
        a += len(ws)
    return out


def _estimate(runner: Any, run: _Pending, log: Log, rows: dict[int, dict[str, Any]]) -> bool:
    """The analyst's estimate and worlds for ``run`` (False: its error row is written)."""
    study, case = runner.study, runner.case
    analyst_case = replace(case, seed=run.analyst_seed)
    tol = {p: study.spread for p in study.parameters}
    try:
        est = abduce(analyst_case, log, tolerances=tol)
        if not est.adequate:
            rows[run.i] = runner.error_row(
                run.i, run.seed, run.drawn, f"estimate refused: {est.inadequacy()}"
            )
            return False
        run.plan = LogComparison.plan(
            analyst_case,
            est,
            study.samples,
            probability_sets=[c.faults for c in study.criteria],
            sets=runner.sets,
        )
    except (NonFiniteStateError, AbductionError) as exc:
        rows[run.i] = runner.error_row(run.i, run.seed, run.drawn, str(exc))
        return False
    except ValueError as exc:
        rows[run.i] = runner.error_row(run.i, run.seed, run.drawn, f"estimate refused: {exc}")
        return False
    run.est = est
    return True


def _score(runner: Any, run: _Pending, res: Any) -> dict[str, Any]:
    """The row of ``run`` from its analyst worlds' result ``res`` and its truth."""
    study, case = runner.study, runner.case
    est, plan = run.est, run.plan
    assert plan is not None and run.t_rec is not None
    ex = plan.score(replace(res, records=None))
    truth = compare(case.name, run.truth, case.settings, case.symptoms)
    branches = list(ex.explanation.branches) + list(truth.branches)
    row = runner.row(run.i, run.seed, run.drawn, branches)
    for c in study.criteria:
        pv = next(
            v
            for v in ex.verdicts
            if tuple(v.verdict.removed) == c.faults and v.verdict.symptom == c.event
        )
        row[f"probability[{c.key}]"] = float(pv.probability)
        row[f"robust[{c.key}]"] = bool(pv.robust)
    # the estimate's hidden states (the motor's winding temperature) against the truth, bin
    # by bin
    B = est.bin_width
    n = len(est.hidden_t)
    k = np.floor((run.t_rec - est.hidden_t[0]) / B).astype(np.int64)
    ok = (k >= 0) & (k < n)
    cnt = np.maximum(np.bincount(k[ok], minlength=n), 1)
    for h, true in run.true_hidden.items():
        tb = np.bincount(k[ok], weights=true[ok], minlength=n) / cnt
        err = est.hidden[h][1] - tb if h in est.hidden else np.full(n, np.nan)
        row[f"hidden_rms_err[{h}]"] = float(np.sqrt(np.mean(err**2)))
    row["fit_worst"] = float(max(est.fit.values())) if est.fit else math.nan
    return row
