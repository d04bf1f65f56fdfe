"""The abduction mode of a study: the analyst sees only the drawn motor's log.

Each run draws a "real" motor, simulates its factual world once with recording (its log: the
measured channels and the known inputs only, :meth:`Log.from_result`) and once with its
removal worlds (the ground truth), then hands the log to the estimator: the analyst's priors
are the nominal values +- the study's spread for the drawn parameters (the distribution the
real motor came from), its worlds use a noise stream of their own (the analyst does not know
the real noise), and its verdicts are those of the MAP comparison, with their probability
over ``samples`` posterior draws.  Success is agreement with the ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from counterfault.abduction.counterfactual import LogComparison, _sub
from counterfault.abduction.estimate import AbductionError, abduce
from counterfault.abduction.log import Log
from counterfault.responsibility.analysis import compare, simulate_comparison
from counterfault.responsibility.worlds import factual_with_parameters
from counterfault.sim.divergence import NonFiniteStateError

#: the log's recording rate [Hz] (every measured channel, the 10 kHz ones subsampled)
LOG_RATE = 1000.0


def abduction_row(runner: Any, i: int, seed: int, drawn: Mapping[str, float]) -> dict[str, Any]:
    """One run: the log world alone (recorded), then the analyst's worlds (MAP and posterior,
    their own noise) and the real motor's worlds (the log's noise) in one engine call."""
    study, case = runner.study, runner.case
    real = factual_with_parameters(case, {**runner.nominal, **drawn})
    truth_worlds = [replace(real, name="true:factual", group=1)] + [
        replace(real.without(S, name="true:" + "+".join(S)), group=1) for S in runner.sets
    ]
    analyst_seed = int((seed + 0x5EED) % (2**63))
    try:
        # folded (the faults the scenario leaves out do not enter the step): the same
        # bits, ~20 % less stepping for the one world (overheating); its kernel, compiled once
        # per machine and cached, serves every run (one run alone would not repay the compile)
        log_options = replace(case.options, record_rate=LOG_RATE, fold_absent=True)
        res_log = simulate_comparison(case, [real], log_options, [seed])
        log = Log.from_result(res_log, 0)
        true_Tw = res_log.channel("T_w", 0)
        t_rec = res_log.time
        del res_log
        analyst_case = replace(case, seed=analyst_seed)
        tol = {p: study.spread for p in study.parameters}
        est = abduce(analyst_case, log, tolerances=tol)
        del log
        if not est.adequate:
            return runner.error_row(i, seed, drawn, f"estimate refused: {est.inadequacy()}")
        plan = LogComparison.plan(
            analyst_case,
            est,
            study.samples,
            probability_sets=[c.faults for c in study.criteria],
            sets=runner.sets,
        )
        worlds = plan.worlds
        res = simulate_comparison(
            case,
            worlds + truth_worlds,
            replace(case.options, record_rate=None),
            [analyst_seed, seed],
        )
    except (NonFiniteStateError, AbductionError) as exc:
        return runner.error_row(i, seed, drawn, str(exc))
    except ValueError as exc:
        return runner.error_row(i, seed, drawn, f"simulation refused: {exc}")
    ex = plan.score(res)
    n = len(worlds)
    truth = compare(
        case.name, _sub(res, list(range(n, n + len(truth_worlds)))), case.settings, case.symptoms
    )
    branches = list(ex.explanation.branches) + list(truth.branches)
    row = runner.row(i, seed, drawn, branches)
    for c in study.criteria:
        pv = next(
            v
            for v in ex.verdicts
            if tuple(v.verdict.removed) == c.faults and v.verdict.symptom == c.event
        )
        row[f"probability[{c.key}]"] = float(pv.probability)
        row[f"robust[{c.key}]"] = bool(pv.robust)
    # the estimate's hidden winding temperature against the truth, bin by bin
    B = est.bin_width
    n = len(est.hidden_t)
    k = np.floor(t_rec / B).astype(np.int64)
    ok = k < n
    tb = np.bincount(k[ok], weights=true_Tw[ok], minlength=n) / np.maximum(
        np.bincount(k[ok], minlength=n), 1
    )
    row["Tw_rms_err_C"] = float(np.sqrt(np.mean((est.hidden["T_w"][1] - tb) ** 2)))
    row["fit_worst"] = float(max(est.fit.values())) if est.fit else math.nan
    return row
