"""The driver: checks the arguments, runs the batches on a backend, keeps the store."""

from __future__ import annotations

import math
import operator
import os
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from counterfault.experiments.robustness.backends import (
    _dask,
    _dask_connect,
    _local,
    _processes,
)
from counterfault.experiments.robustness.results import StudyResult, _table
from counterfault.experiments.robustness.store import _Store
from counterfault.experiments.robustness.study import (
    BACKENDS,
    MODES,
    CriteriaSpec,
    _Study,
    resolve_criteria,
    resolve_parameters,
)
from counterfault.io.scenario import Scenario

#: The automatic batching forms batches of MIN_BATCH to MAX_BATCH runs (per simulate() call).
MIN_BATCH = 8
MAX_BATCH = 25


def _check_int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}") from None
    if v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    return v


def auto_batch_size(remaining: int, workers: int) -> int:
    """Runs per batch: about four batches per worker (progress, little to lose when
    interrupted), within [:data:`MIN_BATCH`, :data:`MAX_BATCH`] runs so that many worlds step
    together, and never so many that a worker is left without a batch."""
    workers = max(1, workers)
    per_worker = math.ceil(remaining / workers)
    want = max(MIN_BATCH, math.ceil(remaining / (4 * workers)))
    return max(1, min(per_worker, MAX_BATCH, want))


def balanced_batches(todo: list[int], size: int, workers: int = 1) -> list[tuple[int, ...]]:
    """``todo`` in batches of about ``size`` runs that ``workers`` share evenly: as many as
    ``size`` runs each would give, rounded up to a multiple of ``workers`` (at most one per
    run), their sizes differing by one at most.  100 runs of ~13 on two workers give
    13,13,13,13,12,12,12,12 (batches of 13 would give one worker 52 runs, the other 48); 20
    runs of ~8 give four of 5 (not 8,8,4: 16 runs for one worker, 4 for the other)."""
    n = -(-len(todo) // max(1, size)) if todo else 0
    w = max(1, workers)
    n = min(len(todo), -(-n // w) * w)
    q, r = divmod(len(todo), n) if n else (0, 0)
    out, a = [], 0
    for k in range(n):
        b = a + q + (1 if k < r else 0)
        out.append(tuple(todo[a:b]))
        a = b
    return out


def run_study(
    scenario: Scenario | str | os.PathLike[str],
    runs: int,
    spread: float = 0.25,
    mode: str = "perturbed",
    seed: int | None = None,
    workers: int = 1,
    backend: str = "processes",
    address: str | None = None,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    batch_size: int | None = None,
    parameters: Iterable[str] | None = None,
    criteria: CriteriaSpec | None = None,
    progress: Callable[[int, int], None] | None = None,
    negative_controls: bool = False,
    parquet: bool = False,
    connect_timeout: float = 5.0,
    samples: int = 12,
) -> StudyResult:
    """Run (or, with ``resume``, complete) a robustness study of ``scenario``.

    ``scenario`` is a :class:`Scenario`, a scenario file or a built-in name.  ``runs`` runs,
    each with parameters drawn uniform within +-``spread`` of the nominal
    ones (``parameters``, default :data:`DRAWN`), seeded from ``seed`` (default: the
    scenario's) and the run index; ``mode`` is ``perturbed`` or ``mismatch`` (see the module
    doc).  ``workers`` processes (``backend='processes'``; one worker computes in this process)
    or Dask workers (``'dask'``: a LocalCluster of ``workers`` single-threaded processes, or
    the scheduler at ``address``, reached within ``connect_timeout`` s, with its own
    workers).  ``batch_size`` runs make a batch, stepped together in one simulate() call
    (in ``mode='abduction'``: in turn, each call one run's analyst worlds with the next run's
    real motor); default :func:`auto_batch_size`, in :func:`balanced_batches`.  No result
    depends on it.  ``out`` keeps the per-run table on disk
    as runs finish; ``resume`` completes a study there.  ``progress(done, total)`` is called
    with run counts.  ``criteria`` overrides the scenario's success criteria
    (:func:`resolve_criteria`).  The removal of faults inactive in the factual world (the
    negative controls) gives the factual world again by construction and bears on no
    criterion, so it is only simulated with ``negative_controls=True`` (columns
    ``identical[...]``).  ``samples`` posterior draws give each verdict's probability in
    ``mode='abduction'``.  Bad input raises ``ValueError``.

    With ``workers > 1`` the processes are *spawned* (forking a process whose OpenMP threads
    run is unsafe): a script calling this needs the usual ``if __name__ == "__main__":``.
    """
    t_start = time.perf_counter()
    if isinstance(scenario, (str, os.PathLike)):
        from counterfault.io.scenario import load_scenario

        scenario = load_scenario(scenario)  # a ScenarioError is a ValueError
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    runs = _check_int("runs", runs, 1)
    workers = _check_int("workers", workers, 1)
    if batch_size is not None:
        batch_size = _check_int("batch_size", batch_size, 1)
    try:
        spread_f = float(spread)
    except (TypeError, ValueError):
        raise ValueError(f"spread must be a number in (0, 1), got {spread!r}") from None
    if not (math.isfinite(spread_f) and 0.0 < spread_f < 1.0):
        raise ValueError(f"spread must be in (0, 1) (a fraction of the nominal), got {spread!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
    samples = _check_int("samples", samples, 0)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "dask":
        raise ValueError("address is only used with backend='dask'")
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ValueError(
            f"address must be a scheduler address like tcp://host:8786, got {address!r}"
        )
    try:
        timeout = float(connect_timeout)
    except (TypeError, ValueError):
        timeout = math.nan
    if not (math.isfinite(timeout) and timeout > 0):
        raise ValueError(f"connect_timeout must be > 0 s, got {connect_timeout!r}")
    root = scenario.seed if seed is None else _check_int("seed", seed, 0)
    if resume and out is None:
        raise ValueError("resume needs out (the folder of the study to complete)")
    if scenario.analysis is None:
        raise ValueError(f"scenario {scenario.name!r} has no [analysis] section to compare")
    from counterfault.preflight import check_scenario

    check_scenario(scenario)  # what explain would refuse, refused before a run is drawn
    study = _Study(
        scenario=scenario,
        mode=mode,
        spread=spread_f,
        seed=root,
        parameters=resolve_parameters(scenario, parameters),
        criteria=resolve_criteria(scenario, criteria),
        runs=runs,
        negative_controls=bool(negative_controls),
        samples=samples if mode == "abduction" else 0,
    )
    if parquet:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ValueError(
                "parquet output needs pyarrow (pip install 'counterfault[parquet]')"
            ) from None

    # a given scheduler is reached before anything is written
    client = _dask_connect(address, timeout) if address is not None else None
    store = _Store(Path(out), study) if out is not None else None
    gen: Iterator[list[dict[str, Any]]] | None = None
    try:
        results: dict[int, dict[str, Any]] = store.open(resume) if store is not None else {}
        resumed = len(results)
        todo = [i for i in range(runs) if i not in results]
        # (an abduction batch steps its runs in turn, each engine call one run's analyst
        # worlds with the next run's real motor: the longer the batch, the fewer calls of
        # the real motor alone; its rows come back one by one all the same)
        if batch_size is not None:
            batches = [tuple(todo[j : j + batch_size]) for j in range(0, len(todo), batch_size)]
        else:
            batches = balanced_batches(todo, auto_batch_size(len(todo), workers), workers)
        if progress is not None:
            progress(len(results), runs)
        if batches:
            if backend == "dask":
                gen, client = _dask(study, batches, workers, client), None
            elif workers == 1 or len(batches) == 1:
                gen = _local(study, batches)
            else:
                gen = _processes(study, batches, min(workers, len(batches)))
            for rows in gen:
                new = [r for r in rows if r["run"] not in results]  # a retried batch adds nothing
                if store is not None:
                    store.append(new)
                results.update((r["run"], r) for r in new)
                if progress is not None:
                    progress(len(results), runs)
    finally:
        if gen is not None:
            gen.close()  # type: ignore[attr-defined]
        if client is not None:  # connected, but nothing was left to compute
            client.close()
        if store is not None:
            store.close()
    missing = [i for i in range(runs) if i not in results]
    if missing:  # pragma: no cover - a backend that returned less than asked
        raise RuntimeError(f"runs {missing} were not computed")
    result = StudyResult(
        scenario=scenario.name,
        mode=mode,
        spread=spread_f,
        seed=root,
        parameters=study.parameters,
        criteria=study.criteria,
        runs=runs,
        table=_table(study, [results[i] for i in range(runs)]),
        out=Path(out) if out is not None else None,
        resumed=resumed,
        elapsed_s=time.perf_counter() - t_start,
        hidden_units=study.hidden_units() if mode == "abduction" else {},
    )
    if store is not None:
        store.write_json(store.SUMMARY, result.to_dict())
        if parquet:
            result.table.to_parquet(store.dir / "runs.parquet", index=False)
    return result
