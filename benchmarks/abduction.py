"""Estimation from a log on the Table 2 scenario: accuracy against the truth, and where the
time of one ``explain --log`` goes.

    python benchmarks/abduction.py [--samples 16] [--figure docs/figures/abduction-tw.png] [--json]

Simulates the 1200 s overheating log (the paper's sensor noise, recorded at 1 kHz: the measured
channels only reach the estimator), estimates the motor from it, then runs the comparison from
the estimate with ``--samples`` posterior draws, and prints:

* accuracy: k_eff and R_cold against the true values, the RMS error of the estimated T_w(t)
  (1 s bin means) against the true T_w, the band's coverage;
* time: reading the log (``Log.from_result``), binning + fit + Laplace band (``abduce``), the
  engine call with the MAP and posterior worlds, scoring; the target is <= 30 s on 2 cores for
  everything after the log exists (that is what ``explain --log`` costs a user).  The kernels
  are compiled (or loaded from the disk cache) before the timing: ``kernel_warmup_s`` is that
  cost (about 10 s per kernel on the first use on a machine, about 1 s afterwards).

Timings depend on the machine and what else runs on it (this VM drifts 10-40 %); compare
only within one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--figure", default=None, help="write the T_w estimate against the truth")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from counterfault.abduction.counterfactual import LogComparison
    from counterfault.abduction.estimate import abduce
    from counterfault.abduction.log import Log
    from counterfault.io.scenario import load_scenario
    from counterfault.responsibility.analysis import simulate_comparison
    from counterfault.sim.engine import folds_by_default

    case = load_scenario("overheating").case()
    out: dict = {"samples": args.samples}
    t = time.perf_counter()
    res = simulate_comparison(case, [case.factual], replace(case.options, record_rate=1000.0))
    out["simulate_log_s"] = time.perf_counter() - t
    t = time.perf_counter()
    log = Log.from_result(res, 0)
    out["read_log_s"] = time.perf_counter() - t
    true_Tw, t_rec = res.channel("T_w", 0), res.time
    del res
    # compile the reduced model (cached) on the first minute, as a 60 s case
    short = replace(case, options=replace(case.options, duration=60.0))
    abduce(short, log.window(0.0, 60.0), band_samples=2)
    t = time.perf_counter()
    est = abduce(case, log)
    out["abduce_s"] = time.perf_counter() - t
    t = time.perf_counter()
    plan = LogComparison.plan(case, est, args.samples)
    out["plan_s"] = time.perf_counter() - t
    # the batch's kernel: compiled on first use, then loaded from the disk cache (a 1 s run,
    # with the absent faults folded as the 1200 s call will have them)
    t = time.perf_counter()
    full = replace(case.options, record_rate=None)
    fold = folds_by_default(len(plan.worlds), full)
    warm = replace(full, duration=1.0, fold_absent=fold)
    simulate_comparison(case, plan.worlds, warm)
    out["kernel_warmup_s"] = time.perf_counter() - t
    t = time.perf_counter()
    res2 = simulate_comparison(case, plan.worlds, full)
    out["worlds"] = len(plan.worlds)
    out["simulate_worlds_s"] = time.perf_counter() - t
    t = time.perf_counter()
    ex = plan.score(res2)
    out["score_s"] = time.perf_counter() - t
    out["explain_log_s"] = (
        out["abduce_s"] + out["plan_s"] + out["simulate_worlds_s"] + out["score_s"]
    )

    k_true = case.factual.parameters["k"] * 0.95
    out["k_eff_rel_err"] = est.parameters["k"].estimate / k_true - 1
    out["R_cold_rel_err"] = est.parameters["R0"].estimate / case.factual.parameters["R0"] - 1
    n = len(est.hidden_t)
    k = np.floor(t_rec / est.bin_width).astype(np.int64)
    ok = k < n
    tb = np.bincount(k[ok], weights=true_Tw[ok], minlength=n) / np.bincount(k[ok], minlength=n)
    tw = est.hidden["T_w"]
    out["Tw_rms_err_C"] = float(np.sqrt(np.mean((tw[1] - tb) ** 2)))
    out["Tw_band_coverage"] = float(np.mean((tw[0] <= tb) & (tb <= tw[2])))
    out["Tw_peak_est_C"] = float(tw[1].max() - 273.15)
    out["Tw_peak_true_C"] = float(true_Tw.max() - 273.15)
    out["fit"] = dict(est.fit)
    out["verdicts"] = [v.text for v in ex.verdicts if not v.verdict.negative_control]
    if args.figure:
        from pathlib import Path

        from counterfault.report.abduction import fit_figure

        fit_figure(est, Path(args.figure), truth=(est.hidden_t + 0.5, tb - 273.15))
        out["figure"] = args.figure
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for key, v in out.items():
            print(f"{key:>20}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
