"""Engine benchmark: ns per RK4 step (one world, many worlds), the SciPy baseline, peak memory.

All figures come from one run of this script, through the public engine (``simulate``):

* ``single_ns_per_step``: one closed-loop world (PI controller, default sensors with noise and
  encoder quantisation, sine reference, constant load), 20 s simulated at dt = 1e-4 s
  (200 000 RK4 steps), nothing stored; wall / steps, best of ``--repeats``, on all numba
  threads (the default); ``single_1thread_ns_per_step`` is the same on one numba thread.
* ``batched_ns_per_world_step``: ``--worlds`` (600) such worlds, the inertia spread by
  +-5 % so no two lanes are identical, 2 s simulated, on all numba threads;
  wall / (steps * worlds), best of ``--repeats``.  This is the whole ``simulate()`` call with
  default options, so it includes building the batch and the per-world dt (stability) check;
  ``batched_nocheck_ns_per_world_step`` is the same run with ``check_stability=False``, and
  ``batched_stability_check_s`` the difference (the one-off cost per call).
* ``baseline_ns_per_step``: the same closed loop written as a typical user would
  (``benchmarks/baseline_scipy.py``: plain-Python rhs, ``solve_ivp`` RK45 once per 1 ms tick),
  wall / (simulated time / 1e-4 s), i.e. per RK4 step the engine would take.
* ``speedup_batched_vs_baseline = baseline_ns_per_step / batched_ns_per_world_step``.
* ``peak_rss_mb_1200s``: the peak resident memory (``VmHWM``; ``ru_maxrss`` where there is no
  /proc) of a fresh subprocess that simulates one closed-loop
  world for 1200 s storing everything at 1 kHz (the kernel is compiled and on disk before it
  starts, so the figure is the run's, not the compiler's).

Warm-up (compilation, or loading the on-disk kernel cache) happens before any timing.  The
figures are only meaningful on an otherwise idle machine; the load average at start and end is
reported so a run on a busy machine can be recognised.

    python benchmarks/engine.py          # a readable table
    python benchmarks/engine.py --json   # one JSON object on stdout
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

#: The issue's targets: (field, comparison, value).
TARGETS = {
    "single_ns_per_step": ("<=", 150.0),
    "batched_ns_per_world_step": ("<=", 15.0),
    "speedup_batched_vs_baseline": (">=", 1000.0),
    "peak_rss_mb_1200s": ("<=", 300.0),
}


#: Environment variables that change the figures, reported where set.
ENV_KEYS = (
    "NUMBA_NUM_THREADS",
    "NUMBA_THREADING_LAYER",
    "OMP_NUM_THREADS",
    "OMP_WAIT_POLICY",
    "GOMP_SPINCOUNT",
    "COUNTERFAULT_CACHE",
)


def _setup():
    """Plant, defaults, controller and exogenous inputs of the benchmark's closed loop."""
    from baseline_scipy import AMBIENT, LOAD, REFERENCE_AMPLITUDE, REFERENCE_FREQUENCY

    from counterfault.control.controller import PIController
    from counterfault.control.profiles import Constant, Sine
    from counterfault.plants import dc_motor
    from counterfault.sim.engine import Exogenous

    plant = dc_motor()
    exo = Exogenous(
        reference=Sine(amplitude=REFERENCE_AMPLITUDE, frequency=REFERENCE_FREQUENCY),
        load=Constant(LOAD),
        ambient=Constant(AMBIENT),
    )
    return plant, plant.defaults(), PIController(), exo


def _worlds(params: dict[str, float], n: int):
    from counterfault.scm.interventions import World

    if n == 1:
        return [World("w0", params)]
    # inertia spread +-5 % across the batch: every lane has its own trajectory
    return [
        World(f"w{i}", {**params, "J": params["J"] * (1.0 + 0.1 * (i / (n - 1) - 0.5))})
        for i in range(n)
    ]


def _vm_kb(field: str) -> float:
    """A ``/proc/self/status`` field in kB (NaN where there is no /proc)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return float(line.split()[1])
    except OSError:
        pass
    return math.nan


def rss_child(seconds: float) -> None:
    """The subprocess of the memory measurement: one world, ``seconds`` at 1 kHz storage."""
    from counterfault.sim.engine import SimOptions, simulate

    plant, params, ctrl, exo = _setup()
    worlds = _worlds(params, 1)
    # same kernel as the long run (recording is runtime data): loads it from the disk cache
    simulate(
        plant,
        worlds,
        controller=ctrl,
        exogenous=exo,
        options=SimOptions(duration=0.01, record_rate=1000.0),
    )
    rss_ready = _vm_kb("VmRSS") / 1024.0
    t0 = time.perf_counter()
    res = simulate(
        plant,
        worlds,
        controller=ctrl,
        exogenous=exo,
        options=SimOptions(duration=seconds, record_rate=1000.0),
    )
    wall = time.perf_counter() - t0
    assert res.records is not None
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out = {
        # VmHWM, not ru_maxrss: Linux carries ru_maxrss across exec, so a child forked from a
        # parent that had just compiled a kernel (~350 MB) would report the parent's peak
        "peak_rss_mb": hwm if math.isfinite(hwm := _vm_kb("VmHWM") / 1024.0) else maxrss,
        "vm_hwm_mb": hwm,
        "ru_maxrss_mb": maxrss,
        "rss_before_run_mb": rss_ready,
        "records_mb": res.records.nbytes / 2**20,
        "records_shape": list(res.records.shape),
        "wall_s": wall,
    }
    print(json.dumps(out))


def _best_and_median(walls: list[float]) -> tuple[float, float]:
    return min(walls), statistics.median(walls)


def _machine() -> dict[str, object]:
    import llvmlite
    import numba
    import numpy
    import scipy

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    return {
        "cpu_model": model,
        "cpu_count": os.cpu_count(),
        "cpu_usable": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "scipy": scipy.__version__,
        "numba_threads": numba.get_num_threads(),
    }


def run(args: argparse.Namespace) -> dict[str, object]:
    import numba

    from counterfault.sim.codegen import Reduction
    from counterfault.sim.engine import SimOptions, simulate

    started = time.perf_counter()
    load_start = os.getloadavg()
    plant, params, ctrl, exo = _setup()
    dt = SimOptions(duration=1.0).dt
    threads = numba.get_num_threads()  # all of them (numba's default), reported

    def sim(worlds, duration, **opts):
        return simulate(
            plant,
            worlds,
            controller=ctrl,
            exogenous=exo,
            options=SimOptions(duration=duration, record_rate=None, **opts),
        )

    one = _worlds(params, 1)
    many = _worlds(params, args.worlds)

    # ---- warm-up: compile (or load from the disk cache) every kernel used below ----------
    t0 = time.perf_counter()
    sim(one, 0.01)
    sim(many[:8], 0.01)
    simulate(
        plant,
        one,
        controller=ctrl,
        exogenous=exo,
        options=SimOptions(duration=0.01, record_rate=1000.0),
    )
    err2 = Reduction("sq_err", "sum", "err ** 2", "control")
    simulate(
        plant,
        one,
        controller=ctrl,
        exogenous=exo,
        reductions=[err2],
        options=SimOptions(duration=0.01, record_rate=None),
    )
    warmup_s = time.perf_counter() - t0

    # ---- one world --------------------------------------------------------------------------
    n_single = int(round(args.single_seconds / dt))
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sim(one, args.single_seconds)
        walls.append(time.perf_counter() - t0)
    single_best, single_med = _best_and_median(walls)
    # the same on one numba thread (a single world is a single chunk of work anyway)
    numba.set_num_threads(1)
    walls = []
    try:
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            sim(one, args.single_seconds)
            walls.append(time.perf_counter() - t0)
    finally:
        numba.set_num_threads(threads)
    single1_best, single1_med = _best_and_median(walls)

    # ---- many worlds --------------------------------------------------------------------------
    n_batch = int(round(args.batched_seconds / dt))
    ws = n_batch * len(many)
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sim(many, args.batched_seconds)
        walls.append(time.perf_counter() - t0)
    batch_best, batch_med = _best_and_median(walls)
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        sim(many, args.batched_seconds, check_stability=False)
        walls.append(time.perf_counter() - t0)
    nocheck_best, nocheck_med = _best_and_median(walls)
    threading_layer = numba.threading_layer()

    # ---- the SciPy baseline, and the engine on the same experiment (sanity) ---------------------
    from baseline_scipy import simulate_baseline

    base = simulate_baseline(args.baseline_seconds)
    base_ns = base["wall_s"] / base["n_equivalent_steps"] * 1e9
    chk = simulate(
        plant,
        one,
        controller=ctrl,
        exogenous=exo,
        reductions=[err2],
        options=SimOptions(duration=base["simulated_s"], record_rate=None),
    )
    engine_rms = math.sqrt(chk.reductions["sq_err"][0] / chk.sample_counts["control"])

    # ---- peak memory of a long stored run, in a fresh process ---------------------------------
    if args.rss_seconds > 0:
        proc = subprocess.run(
            [
                sys.executable,
                str(Path(__file__).resolve()),
                "--rss-child",
                "--rss-seconds",
                repr(args.rss_seconds),
            ],
            capture_output=True,
            text=True,
            check=False,
            timeout=600,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"memory subprocess failed:\n{proc.stderr}")
        rss = json.loads(proc.stdout.strip().splitlines()[-1])
    else:
        rss = {"peak_rss_mb": None}  # skipped

    single_ns = single_best / n_single * 1e9
    batched_ns = batch_best / ws * 1e9
    nocheck_ns = nocheck_best / ws * 1e9
    out: dict[str, object] = {
        "single_ns_per_step": single_ns,
        "batched_ns_per_world_step": batched_ns,
        "baseline_ns_per_step": base_ns,
        "speedup_batched_vs_baseline": base_ns / batched_ns,
        "peak_rss_mb_1200s": rss["peak_rss_mb"],
        # details
        "statistic": f"best of {args.repeats} repeats (medians alongside)",
        "single_ns_per_step_median": single_med / n_single * 1e9,
        "single_1thread_ns_per_step": single1_best / n_single * 1e9,
        "single_1thread_ns_per_step_median": single1_med / n_single * 1e9,
        "single_simulated_s": args.single_seconds,
        "single_steps": n_single,
        "batched_ns_per_world_step_median": batch_med / ws * 1e9,
        "batched_nocheck_ns_per_world_step": nocheck_ns,
        "batched_nocheck_ns_per_world_step_median": nocheck_med / ws * 1e9,
        "speedup_batched_nocheck_vs_baseline": base_ns / nocheck_ns,
        "batched_stability_check_s": max(0.0, batch_med - nocheck_med),
        "batched_worlds": len(many),
        "batched_simulated_s": args.batched_seconds,
        "batched_steps": n_batch,
        "batched_chunk": SimOptions(duration=1.0).chunk,
        "dt_s": dt,
        "baseline_simulated_s": base["simulated_s"],
        "baseline_wall_s": base["wall_s"],
        "baseline_wall_s_for_10s": base_ns * 1e-9 * 10.0 / dt,
        "baseline_scaled_from_shorter_run": base["simulated_s"] < 10.0,
        "baseline_method": "solve_ivp RK45 rtol=1e-6 atol=1e-9, one call per 1 ms tick",
        "baseline_rhs_evaluations": base["rhs_evaluations"],
        "baseline_rms_tracking_error_rad": base["rms_tracking_error_rad"],
        "engine_rms_tracking_error_rad": engine_rms,
        "baseline_final_theta_rad": base["final_theta_rad"],
        "engine_final_theta_rad": float(chk.final_state["theta"][0]),
        "rss_simulated_s": args.rss_seconds,
        "rss_vm_hwm_mb": rss.get("vm_hwm_mb"),
        "rss_before_run_mb": rss.get("rss_before_run_mb"),
        "rss_records_mb": rss.get("records_mb"),
        "rss_run_wall_s": rss.get("wall_s"),
        "warmup_s": warmup_s,
        "threads": threads,
        "threading_layer": threading_layer,
        **_machine(),
        "environment": {k: os.environ[k] for k in ENV_KEYS if k in os.environ},
        "load_average_start": list(load_start),
        "load_average_end": list(os.getloadavg()),
        "benchmark_wall_s": time.perf_counter() - started,
    }
    out["meets_targets"] = {
        k: None if out[k] is None else (out[k] <= v if op == "<=" else out[k] >= v)
        for k, (op, v) in TARGETS.items()
    }
    return out


def _table(r: dict[str, object]) -> str:
    def f(x: object, unit: str = "") -> str:
        if isinstance(x, float):
            return (f"{x:,.1f}" if abs(x) >= 10 else f"{x:.3g}") + unit
        return f"{x}{unit}"

    met = r["meets_targets"]
    rows = [
        ("one world, closed loop", "single_ns_per_step", " ns/step"),
        ("  same, 1 numba thread", "single_1thread_ns_per_step", " ns/step"),
        (
            f"{r['batched_worlds']} worlds, {r['threads']} threads",
            "batched_ns_per_world_step",
            " ns/world-step",
        ),
        ("  same, check_stability=False", "batched_nocheck_ns_per_world_step", " ns/world-step"),
        ("SciPy solve_ivp baseline", "baseline_ns_per_step", " ns/step"),
        ("speed-up batched vs baseline", "speedup_batched_vs_baseline", "x"),
        ("  same, check_stability=False", "speedup_batched_nocheck_vs_baseline", "x"),
        ("peak RSS, 1200 s at 1 kHz", "peak_rss_mb_1200s", " MB"),
    ]
    lines = [f"{'':32} {'measured':>22}  {'target':>12}"]
    for label, key, unit in rows:
        tgt = ""
        if key in TARGETS:
            op, v = TARGETS[key]
            verdict = {True: "ok", False: "MISSED", None: "-"}[met[key]]
            tgt = f"{op} {v:g} {verdict}"
        lines.append(f"{label:32} {f(r[key], unit):>22}  {tgt:>12}")
    lines += [
        "",
        f"{r['statistic']}; medians: single {f(r['single_ns_per_step_median'])},"
        f" batched {f(r['batched_ns_per_world_step_median'])} ns",
        f"stability check of the batch: {f(r['batched_stability_check_s'])} s per simulate() call",
        f"baseline: {f(r['baseline_simulated_s'])} s simulated in {f(r['baseline_wall_s'])} s"
        f" ({r['baseline_rhs_evaluations']} rhs calls); rms tracking error baseline"
        f" {r['baseline_rms_tracking_error_rad']:.4g} rad, engine"
        f" {r['engine_rms_tracking_error_rad']:.4g} rad",
        f"memory run: {f(r['rss_simulated_s'])} s in {f(r['rss_run_wall_s'])} s, records"
        f" {f(r['rss_records_mb'])} MB, RSS before the run {f(r['rss_before_run_mb'])} MB,"
        f" VmHWM {f(r['rss_vm_hwm_mb'])} MB",
        f"machine: {r['cpu_model']}, {r['cpu_usable']}/{r['cpu_count']} CPUs, numba"
        f" {r['numba']} ({r['threads']} threads, {r['threading_layer']}), Python {r['python']}",
        f"load average start {r['load_average_start']}, end {r['load_average_end']};"
        f" benchmark took {f(r['benchmark_wall_s'])} s",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="counterfault engine benchmark")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats per case (3)")
    ap.add_argument("--single-seconds", type=float, default=20.0)
    ap.add_argument("--worlds", type=int, default=600)
    ap.add_argument("--batched-seconds", type=float, default=2.0)
    ap.add_argument(
        "--baseline-seconds",
        type=float,
        default=10.0,
        help="simulated seconds of the SciPy baseline (10; less is scaled per step)",
    )
    ap.add_argument(
        "--rss-seconds",
        type=float,
        default=1200.0,
        help="simulated seconds of the memory run (1200; 0 skips it)",
    )
    ap.add_argument("--rss-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.rss_child:
        rss_child(args.rss_seconds)
        return
    if args.repeats < 1 or args.worlds < 1:
        ap.error("--repeats and --worlds must be >= 1")
    r = run(args)
    print(json.dumps(r, indent=2) if args.json else _table(r))


if __name__ == "__main__":
    main()
