"""Backends: where batches run (this process, spawned processes, Dask); rows come back."""

from __future__ import annotations

import hashlib
import os
import queue
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from counterfault.experiments.robustness.runner import (
    _iter_batch,
    _run_batch,
    _send_rows_to,
    _single_thread,
)
from counterfault.experiments.robustness.study import _Study

#: how often a worker looks whether the study's process is still there [s]
WATCH_PERIOD = 0.5

#: how often the driver looks for rows that workers sent ahead of their batch [s]
ROW_POLL = 0.25


def _watch(parent: int, period: float = WATCH_PERIOD) -> None:
    """End this process as soon as its parent, process ``parent`` (the study's driver), is gone.

    A worker whose parent was killed (SIGKILL leaves it no time to stop its children) would
    otherwise compute on for nobody.  The parent is gone when this process has been handed to
    another one (``os.getppid()`` changes at once, even while the dead parent is a zombie),
    which may have happened before this watch started."""

    def loop() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=loop, name="counterfault-parent-watch", daemon=True).start()


@contextmanager
def _ctrl_c_ignored() -> Iterator[None]:
    """SIGINT ignored for the duration (processes started meanwhile inherit that); a no-op
    outside the main thread, where Python cannot change signal handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _worker_init(parent: int, rows: Any = None) -> None:
    """A spawned worker: one thread; Ctrl-C is the parent's to handle (it stops the workers),
    and the worker ends with its parent; ``rows``: the queue its rows go to as they are ready
    (runner._send_rows_to)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _single_thread()
    _send_rows_to(rows)
    _watch(parent)


def _local(study: _Study, batches: list[tuple[int, ...]]) -> Iterator[list[dict[str, Any]]]:
    import numba

    before = numba.get_num_threads()
    try:
        for b in batches:
            yield from _iter_batch(study, b)
    finally:
        numba.set_num_threads(before)


def _processes(
    study: _Study, batches: list[tuple[int, ...]], workers: int
) -> Iterator[list[dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    # spawn: forking a process whose OpenMP / numba threads are running is not safe
    ctx = multiprocessing.get_context("spawn")
    rows = ctx.Queue()  # rows a worker sends as they are ready, before its batch is done
    ex = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_worker_init,
        initargs=(os.getpid(), rows),
    )

    def sent_ahead() -> Iterator[list[dict[str, Any]]]:
        while True:
            try:
                yield rows.get_nowait()
            except queue.Empty:
                return

    finished = False
    try:
        # the workers start with Ctrl-C ignored (inherited), so that one pressed while they
        # start up cannot interrupt them mid-import: the parent alone handles it
        with _ctrl_c_ignored():
            pending = {ex.submit(_run_batch, study, b) for b in batches}  # spawns the workers
        while pending:
            done, pending = wait(pending, timeout=ROW_POLL, return_when=FIRST_COMPLETED)
            yield from sent_ahead()
            for f in done:
                yield f.result()  # the batch's rows again: the driver keeps the first
        finished = True
    finally:
        if not finished:
            # interrupted (Ctrl-C, an error, the caller stopped): the running batches' rows
            # would be dropped anyway, so the workers are stopped now, not after their batch
            # (the executor has no public way to do it before Python 3.14)
            for proc in list(getattr(ex, "_processes", {}).values()):
                proc.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        rows.close()
        rows.cancel_join_thread()


def _dask_connect(address: str, timeout: float) -> Any:
    """A client of the scheduler at ``address`` with at least one worker, or ValueError."""
    try:
        from distributed import Client
    except ImportError:
        raise ValueError(
            "backend 'dask' needs dask[distributed] (pip install 'counterfault[dask]')"
        ) from None
    try:
        client = Client(address, timeout=f"{timeout}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ValueError(
            f"address: cannot reach the Dask scheduler at {address!r} within {timeout:g} s ({exc})"
        ) from None
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        client.close()
        raise ValueError(
            f"address: the Dask scheduler at {address!r} has no worker ({exc})"
        ) from None
    return client


def _dask(
    study: _Study, batches: list[tuple[int, ...]], workers: int, client: Any | None
) -> Iterator[list[dict[str, Any]]]:
    """Batches as Dask tasks; ``client`` (connected to a given scheduler) or a LocalCluster
    of ``workers`` single-threaded processes.  Tasks are pure and keyed by what they compute,
    so a task lost with its worker is simply computed again; the driver writes the rows."""
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise ValueError(
            "backend 'dask' needs dask[distributed] (pip install 'counterfault[dask]')"
        ) from None
    cluster = None
    try:
        if client is None:
            import logging

            # its workers' log lines (a task cancelled by Ctrl-C; a heartbeat that finds the
            # scheduler gone while the cluster closes, logged as an ERROR with a traceback on
            # a slow machine) are noise: a task's own exception reaches the driver through its
            # future. Ctrl-C reaches the whole foreground process group, and a worker process
            # that sees it prints asyncio's traceback: started with SIGINT ignored (inherited
            # by the nannies and their workers), only the driver handles it, closing the cluster
            with _ctrl_c_ignored():
                cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
            client = Client(cluster)
        tag = study.digest()[:16]
        futs = []
        for b in batches:
            key = f"counterfault-robustness-{tag}-" + hashlib.sha1(repr(b).encode()).hexdigest()
            futs.append(client.submit(_run_batch, study, b, key=key, pure=True))
        for fut in as_completed(futs):
            rows = fut.result()
            fut.release()
            yield rows
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
