"""Where one run of an abduction study spends its time.

    NUMBA_NUM_THREADS=1 python benchmarks/study_profile.py [SCENARIO] [RUNS]

Runs ``RUNS`` (default 13, the batch a 100-run study on two workers gives each of its
batches) runs of ``counterfault robustness SCENARIO --mode abduction`` (default
``overheating``) in this process as one batch, after one run that compiles or loads the
kernels, and times each part around its call: the engine calls (the first real motor alone,
then each run's analyst worlds with the next run's real motor, the last analyst alone), reading
the log, the estimate, and the noise the engine's helper thread draws meanwhile (CPU time that
a second study worker needs; in the wall time only where the kernel waits for it).  With
``NUMBA_NUM_THREADS=1`` a run costs what it costs a study worker (``--workers 2`` gives each
worker one thread).  Prints one JSON object: wall and CPU seconds per run, and by part.
"""

from __future__ import annotations

import json
import resource
import sys
import threading
import time
from collections import defaultdict
from typing import Any


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def main(argv: list[str]) -> int:
    scenario = argv[0] if argv else "overheating"
    runs = int(argv[1]) if len(argv) > 1 else 13

    import counterfault.experiments.robustness.abduction as mode
    from counterfault.experiments.robustness import run_study
    from counterfault.sensors.measurement import NoiseStreams

    spent: dict[str, float] = defaultdict(float)
    lock = threading.Lock()

    def timed(name: str, fn: Any, clock: Any = time.perf_counter) -> Any:
        def wrapper(*a: Any, **k: Any) -> Any:
            t = clock()
            try:
                return fn(*a, **k)
            finally:
                with lock:
                    spent[name] += clock() - t

        return wrapper

    simulate = mode.simulate_comparison

    def simulate_timed(case: Any, worlds: Any, options: Any, seeds: Any, **k: Any) -> Any:
        if k.get("record_worlds"):
            name = "engine: real motor" + (" + analyst" if len(seeds) > 1 else " alone")
        else:
            name = "engine: analyst alone"
        return timed(f"{name} (per run)", simulate)(case, worlds, options, seeds, **k)

    mode.simulate_comparison = simulate_timed
    mode.abduce = timed("estimate", mode.abduce)
    mode.Log.from_result = timed("reading the log", mode.Log.from_result)
    # the helper thread's CPU time (thread_time: the calling thread's own)
    NoiseStreams.block = timed("noise, helper thread CPU", NoiseStreams.block, time.thread_time)

    run_study(scenario, 1, mode="abduction")  # compile or load the kernels
    spent.clear()
    c0, t0 = _cpu(), time.perf_counter()
    run_study(scenario, runs, mode="abduction", seed=12345, batch_size=runs)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    out = {
        "scenario": scenario,
        "runs": runs,
        "per_run_s": wall / runs,
        "cpu_per_run_s": cpu / runs,
        "parts_per_run_s": {k: v / runs for k, v in spent.items()},
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
