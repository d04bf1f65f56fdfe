"""Attribution benchmark: all-subsets attribution of 8 faults, and the point-of-no-return search.

Two figures, from one run of this script, through the public API:

* ``all_subsets_s``: ``attribute()`` over all 8 faults of the motor (256 coalition worlds, one
  batch) on the 1200 s overheating scenario with every fault active (the Table 2 pair FEF4 =
  0.05 k0 and FMF1 = 30 k_r0 plus six small ones, below); wall time of the whole call (the
  256-world batch, then the games and causes).  Target: <= 60 s on 2 cores.
* ``search_over_comparison``: the point of no return of FMF1 for winding overheating in the
  Table 2 scenario (``latest_preventing_removals``, default settings: 8 candidates a round,
  resolution T/50 = 24 s), over the wall time of one comparison, ``explain()`` of the same
  scenario (6 worlds, one batch).  Target: <= 3.

The kernels are compiled (or loaded from the disk cache) by a 2 s warm-up of each batch
shape before any timing.  The machine the figures in docs/attribution.md come from is shared
by several developers: the load average at start and end is printed, so that a run on a busy
machine can be recognised.

    python benchmarks/attribution.py            # a readable report
    python benchmarks/attribution.py --json     # one JSON object on stdout
    python benchmarks/attribution.py --duration 60   # a quick look (not the target's figure)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))

TARGETS = {"all_subsets_s": ("<=", 60.0), "search_over_comparison": ("<=", 3.0)}

#: the six faults added to Table 2's pair for the 8-fault run (small: they must keep dt = 1e-4
#: s within the RK4 stability bound and leave the heating dominated by the Table 2 pair)
EXTRA_FAULTS = """
[[faults]]
id = "FEF1"
relative = 0.05     # dR = 0.05 R0

[[faults]]
id = "FEF2"
magnitude = 0.2     # V

[[faults]]
id = "FEF3"
magnitude = 0.5     # V, +-10 deg around theta0 = 0
theta0 = 0.0
delta_deg = 10.0

[[faults]]
id = "FMF2"
relative = 0.2      # dtau_C = 0.2 tau_C0

[[faults]]
id = "FMF3"
relative = 0.1      # dJ = 0.1 J0

[[faults]]
id = "FMF4"
magnitude = 0.005   # N m, +-10 deg around theta0 = 0
theta0 = 0.0
delta_deg = 10.0
"""


def scenario_text(duration: float | None, eight: bool) -> str:
    from counterfault.experiments import builtin_path

    text = builtin_path("overheating").read_text()
    if duration is not None:
        text = re.sub(r"(?m)^duration = 1200\.0.*$", f"duration = {duration}", text)
    if eight:
        text = text.replace("\n[analysis]", EXTRA_FAULTS + "\n[analysis]", 1)
    return text


def load(tmp: Path, duration: float | None, eight: bool):
    from counterfault.io.scenario import load_scenario

    p = tmp / f"overheating-{'8' if eight else '2'}-{duration}.toml"
    p.write_text(scenario_text(duration, eight))
    return load_scenario(p)


def loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--duration", type=float, default=None, help="override 1200 s (quick look)")
    args = ap.parse_args()

    import tempfile

    import numba

    from counterfault.attribution import AttributionSetup, attribute, latest_preventing_removals
    from counterfault.responsibility.analysis import explain

    load_start = loadavg()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        eight = AttributionSetup.from_scenario(load(tmp, args.duration, True))
        two_sc = load(tmp, args.duration, False)
        two = AttributionSetup.from_scenario(two_sc)
        # warm-up: every batch shape once, 2 s (compiles or loads the kernels); the 1200 s
        # table folds (a long call) and so splits into batches compiled without the faults
        # they lack (coalitions.split_faults): the warm-up folds too, to compile those
        warm8 = AttributionSetup.from_scenario(load(tmp, 2.0, True))
        attribute(replace(warm8, options=replace(warm8.options, fold_absent=True)))
        explain(load(tmp, 2.0, False), record_rate=None)
        warm2 = AttributionSetup.from_scenario(load(tmp, 2.0, False))
        latest_preventing_removals(warm2, [("FMF1", "winding_overheat")], resolution_s=1.0)

        t0 = time.perf_counter()
        a = attribute(eight)
        all_subsets = time.perf_counter() - t0

        t0 = time.perf_counter()
        ex = explain(two_sc, record_rate=None)
        comparison = time.perf_counter() - t0
        t0 = time.perf_counter()
        (rt,) = latest_preventing_removals(two, [("FMF1", "winding_overheat")]).values()
        search = time.perf_counter() - t0

    phi = a.shapley["max_Tw_C"]
    c = a.causation["winding_overheat"]
    out = {
        "duration_s": eight.options.duration,
        "dt_s": eight.options.dt,
        "numba_threads": numba.get_num_threads(),
        "cpus": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": loadavg(),
        "all_subsets_worlds": len(a.table.coalitions),
        "all_subsets_s": all_subsets,
        "all_subsets_batch_s": a.table.wall_seconds,
        "all_subsets_ns_per_world_step": a.table.wall_seconds
        / (len(a.table.coalitions) * round(eight.options.duration / eight.options.dt))
        * 1e9,
        "comparison_worlds": len(ex.branches),
        "comparison_s": comparison,
        "search_s": search,
        "search_rounds": rt.rounds,
        "search_worlds": rt.worlds,
        "search_over_comparison": search / comparison,
        "point_of_no_return_s": [rt.latest_s, rt.failing_s],
        "shapley_max_Tw_C": phi,
        "responsibility_winding_overheat": c.responsibility,
        "causes_winding_overheat": [sorted(x.faults) for x in c.causes],
    }
    met = {k: (out[k] <= v if op == "<=" else out[k] >= v) for k, (op, v) in TARGETS.items()}
    out["targets_met"] = met
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(
        f"attribution benchmark: {out['duration_s']:g} s at dt = {out['dt_s']:g} s,"
        f" {out['numba_threads']} numba threads, {out['cpus']} CPUs"
    )
    print(f"  load average at start {load_start}, at end {out['load_average_end']}")
    print(
        f"  all subsets of 8 faults: {out['all_subsets_worlds']} worlds in"
        f" {all_subsets:.1f} s (batch {a.table.wall_seconds:.1f} s,"
        f" {out['all_subsets_ns_per_world_step']:.1f} ns per world-step);"
        f" target <= 60 s: {'met' if met['all_subsets_s'] else 'NOT met'}"
    )
    print(f"  one comparison (explain, {len(ex.branches)} worlds): {comparison:.2f} s")
    print(
        f"  point of no return of FMF1: {search:.2f} s ({rt.rounds} rounds,"
        f" {rt.worlds} worlds), {search / comparison:.2f}x one comparison;"
        f" target <= 3x: {'met' if met['search_over_comparison'] else 'NOT met'}"
    )
    print(
        f"    repair FMF1 by {rt.latest_s:.1f} s prevents winding overheating;"
        f" at {rt.failing_s:.1f} s it no longer does"
    )
    print("  Shapley value of max_Tw_C [K]: " + ", ".join(f"{f} {v:.2f}" for f, v in phi.items()))
    print(
        "  responsibility for winding overheating: "
        + ", ".join(f"{f} {v:.3g}" for f, v in c.responsibility.items())
    )


if __name__ == "__main__":
    main()
