"""The generic estimator against the truth and against the motor's reduced model.

    python benchmarks/generic_estimation.py [--json] [--skip-motor] [--samples 16]
        [--repeats 5] [--replay]

Prints, for the three-tank (the built-in scenario's 1500 s log, leak and clog from 300 s) the
fit time (the second of two fits: the first compiles), the evaluations and engine calls, and
each fault against the truth; for the motor (the overheating scenario's 1200 s log) the
reduced model's and the generic estimator's fit time (each fitted once to compile, then
``--repeats`` times in turn, A B A B ..., in this one process: the median of each and the
ratio of the medians), T_w(t) against the truth and against each other (RMS over 1 s bins),
and the verdicts of ``explain --log`` from each estimate with their robust/fragile flags.
The generic estimator takes the motor's current and speed from the log (the plant's
``estimation.substitute``, :mod:`counterfault.abduction.decoupled`); ``--replay`` adds the
generic estimator with every state stepped at the scenario's dt (``method="replay"``, a
single timed fit of several minutes).  Every log is a simulation of the scenario's own plant (its
noise, its closed loop) recorded as an analyst has it (Log.from_result).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace

import numpy as np


def truth_log(case, rate):
    from counterfault.abduction.log import Log
    from counterfault.sim.engine import simulate

    res = simulate(
        case.plant,
        [case.factual],
        controller=case.controller,
        exogenous=case.exogenous,
        options=replace(case.options, record_rate=rate),
        sensors=case.sensors,
        seeds=(case.seed,),
        nominal=case.nominal,
    )
    return res, Log.from_result(res, 0)


def bins_of(t, x, t_bins, width):
    n = len(t_bins)
    k = np.floor((t - t_bins[0]) / width).astype(np.int64)
    ok = (k >= 0) & (k < n)
    return np.bincount(k[ok], x[ok], minlength=n) / np.maximum(np.bincount(k[ok], minlength=n), 1)


def tank() -> dict:
    from counterfault.abduction.estimate import abduce
    from counterfault.io.scenario import load_scenario

    case = load_scenario("three-tank").case()
    _, log = truth_log(case, 10.0)
    abduce(case, log)  # compiles
    t = time.perf_counter()
    est = abduce(case, log)
    wall = time.perf_counter() - t
    truth = {f.id: f.magnitude for f in case.factual.faults}
    return {
        "log_s": case.options.duration,
        "fit_s": wall,
        "nfev": est.nfev,
        "engine_calls": est.engine_calls,
        "fit": est.fit,
        "faults": {
            k: {
                "truth": truth[k],
                "estimate": f.magnitude,
                "sd": f.sd,
                "z": (f.magnitude - truth[k]) / f.sd,
                "determined_by": f.determined_by,
            }
            for k, f in est.faults.items()
        },
    }


def motor(samples: int, repeats: int, replay: bool) -> dict:
    from counterfault.abduction.counterfactual import explain_log
    from counterfault.abduction.estimate import abduce
    from counterfault.io.scenario import load_scenario

    case = load_scenario("overheating").case()
    res, log = truth_log(case, 1000.0)
    tw_true, t_rec = res.channel("T_w", 0).copy(), res.time
    del res
    out: dict = {"log_s": case.options.duration}
    ests = {}
    methods = ("reduced", "generic") + (("replay",) if replay else ())
    times: dict[str, list[float]] = {m: [] for m in methods}
    for m in ("reduced", "generic"):
        abduce(case, log, method=m)  # compiles
    for _ in range(repeats):
        for m in ("reduced", "generic"):
            t = time.perf_counter()
            ests[m] = abduce(case, log, method=m)
            times[m].append(time.perf_counter() - t)
    if replay:
        t = time.perf_counter()
        ests["replay"] = abduce(case, log, method="replay")
        times["replay"].append(time.perf_counter() - t)
    for method in methods:
        est = ests[method]
        wall = statistics.median(times[method])
        tb = bins_of(t_rec, tw_true, est.hidden_t, est.bin_width)
        tw = est.hidden["T_w"]
        out[method] = {
            "fit_s": wall,
            "fit_s_all": times[method],
            "nfev": est.nfev,
            "engine_calls": est.engine_calls,
            "fit": est.fit,
            "Tw_rms_vs_truth_K": float(np.sqrt(np.mean((tw[1] - tb) ** 2))),
            "Tw_band_covers_truth": float(np.mean((tw[0] <= tb) & (tb <= tw[2]))),
            "faults": {k: [f.magnitude, f.sd, f.determined_by] for k, f in est.faults.items()},
        }
    a = ests["reduced"].hidden["T_w"][1]
    for m in methods[1:]:
        b = ests[m].hidden["T_w"][1]
        out[f"Tw_rms_{m}_vs_reduced_K"] = float(np.sqrt(np.mean((a - b) ** 2)))
        out[f"time_ratio_{m}_over_reduced"] = out[m]["fit_s"] / out["reduced"]["fit_s"]
    verdicts = {}
    for method, est in ests.items():
        ex = explain_log(case, log, estimate=est, samples=samples, record_rate=None)
        verdicts[method] = {
            f"{'+'.join(v.verdict.removed)}|{v.verdict.symptom}": [
                bool(v.verdict.necessary),
                round(v.probability, 3),
                bool(v.robust),
            ]
            for v in ex.verdicts
        }
    out["verdicts"] = verdicts
    for m in methods[1:]:
        out[f"verdicts_and_flags_equal_{m}"] = all(
            verdicts["reduced"][k][0] == verdicts[m][k][0]
            and verdicts["reduced"][k][2] == verdicts[m][k][2]
            for k in verdicts["reduced"]
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-motor", action="store_true")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--replay", action="store_true")
    args = ap.parse_args()
    import os
    import platform

    out = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "three_tank": tank(),
    }
    if not args.skip_motor:
        out["motor"] = motor(args.samples, args.repeats, args.replay)
    if args.json:
        print(json.dumps(out, indent=1))
        return
    t = out["three_tank"]
    print(
        f"three-tank {t['log_s']:g} s log: fit {t['fit_s']:.2f} s ({t['nfev']} evaluations,"
        f" {t['engine_calls']} engine calls)"
    )
    for k, f in t["faults"].items():
        print(
            f"  {k}: {f['estimate']:.4g} +- {f['sd']:.2g} (truth {f['truth']:.4g},"
            f" z {f['z']:+.2f}, {f['determined_by']})"
        )
    if "motor" in out:
        m = out["motor"]
        methods = [k for k in ("reduced", "generic", "replay") if k in m]
        for method in methods:
            r = m[method]
            print(
                f"motor {m['log_s']:g} s log, {method}: fit {r['fit_s']:.2f} s (median of"
                f" {len(r['fit_s_all'])}), {r['nfev']} evaluations, T_w RMS vs truth"
                f" {r['Tw_rms_vs_truth_K']:.3f} K (band covers {r['Tw_band_covers_truth']:.0%})"
            )
        for method in methods[1:]:
            print(
                f"  {method}: T_w vs reduced {m[f'Tw_rms_{method}_vs_reduced_K']:.3f} K RMS;"
                f" time ratio {m[f'time_ratio_{method}_over_reduced']:.2f}; verdicts and robust"
                f" flags equal: {m[f'verdicts_and_flags_equal_{method}']}"
            )


if __name__ == "__main__":
    main()
