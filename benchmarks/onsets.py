"""Faults that begin inside the log, estimated by the motor's reduced model (docs/abduction.md,
"Faults that begin inside the log").

    python benchmarks/onsets.py [--json]

Part 1: 300 s logs of the harness's load-step protocol (benchmarks/diagnose.py: 2000 rpm,
the load step at mid-log), the motor's healthy parameters drawn from their priors (seed 5),
one fault each with an onset inside the log; the analyst guesses half the size from 150 s
and asks for the onset (``fit_onsets``). Part 2: the 1200 s overheating log with FEF1
(+0.10 ohm from 200 s) beside the scenario's faults (the log issue 18 names), with the onset
given, estimated from a guess of 600 s, and with all three faults' onsets estimated.
Prints one row per case: truth, estimate +- sd, onset +- sd, adequacy, wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

CASES_300 = [
    ("FEF1", 0.03, 120.0),
    ("FEF4", 0.003, 150.0),
    ("FMF1", 3e-5, 90.0),
    ("FEF2", 0.05, 200.0),
    ("FMF2", 2e-3, 100.0),
    ("FEF1", 0.03, 0.0),
]


def _row(label: str, est, fid: str, seconds: float) -> dict:
    fe = est.faults[fid]
    return {
        "case": label,
        "fault": fid,
        "size": fe.magnitude,
        "sd": fe.sd,
        "onset_s": fe.onset,
        "onset_sd_s": fe.onset_sd,
        "determined_by": fe.determined_by,
        "active": fe.active,
        "adequate": est.adequate,
        "fit": dict(est.fit),
        "wall_s": seconds,
    }


def part_300() -> list[dict]:
    import diagnose as harness

    from counterfault.abduction.estimate import abduce_problem
    from counterfault.scm.interventions import Fault

    case = harness._scenarios(300.0)["load_steps"].case()
    rng = np.random.default_rng(5)
    specs = [
        {"params": harness._draw_params(case, rng), "faults": [Fault(f, m, t)], "seed": 700 + j}
        for j, (f, m, t) in enumerate(CASES_300)
    ]
    harness._simulate(case, specs)
    rows = []
    for (f, m, t), s in zip(CASES_300, specs, strict=True):
        guess = replace(case.factual, faults=(Fault(f, 0.5 * m, 150.0),))
        t1 = time.perf_counter()
        est = abduce_problem(
            case.plant,
            guess,
            case.nominal,
            case.exogenous.profiles(case.plant),
            case.sensors,
            s["log"],
            duration=case.options.duration,
            t0=case.options.t0,
            seed=0,
            fit_onsets=(f,),
        )
        rows.append(_row(f"{f} {m:g} from {t:g} s", est, f, time.perf_counter() - t1))
    return rows


def part_1200() -> list[dict]:
    from counterfault.abduction.estimate import abduce
    from counterfault.abduction.log import Log
    from counterfault.io.scenario import load_scenario
    from counterfault.responsibility.analysis import simulate_comparison
    from counterfault.scm.interventions import Fault

    case = load_scenario("overheating").case()
    fac = case.factual
    truth = replace(fac, faults=(*fac.faults, Fault("FEF1", 0.10, 200.0)))
    res = simulate_comparison(case, [truth], replace(case.options, record_rate=1000.0))
    log = Log.from_result(res, 0)
    rows = []
    for label, start, onsets in (
        ("FEF1 0.1 from 200 s, onset given", 200.0, ()),
        ("... estimated from a guess of 600 s", 600.0, ("FEF1",)),
        ("... all three faults' onsets estimated", 0.0, ("FEF1", "FEF4", "FMF1")),
    ):
        guess = replace(fac, faults=(*fac.faults, Fault("FEF1", 0.05, start)))
        t1 = time.perf_counter()
        est = abduce(replace(case, factual=guess), log, fit_onsets=onsets)
        wall = time.perf_counter() - t1
        for fid in ("FEF1", *[f for f in onsets if f != "FEF1"]):
            rows.append(_row(label, est, fid, wall))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    args = ap.parse_args()
    rows = part_300() + part_1200()
    if args.json:
        print(json.dumps(rows, indent=1, default=float))
        return
    for r in rows:
        onset = (
            "given"
            if r["onset_s"] is None
            else f"from {r['onset_s']:.6g} +- {r['onset_sd_s']:.2g} s"
        )
        fit = ", ".join(f"{k} {v:.2f}" for k, v in r["fit"].items())
        print(
            f"{r['case']:<40} {r['fault']}: {r['size']:.4g} +- {r['sd']:.2g} {onset},"
            f" {r['determined_by']}, {'active' if r['active'] else 'inactive'},"
            f" {'adequate' if r['adequate'] else 'NOT adequate'} ({fit}), {r['wall_s']:.2f} s"
        )


if __name__ == "__main__":
    main()
