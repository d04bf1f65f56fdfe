"""The coalition table: every subset of the candidate faults present, simulated as one batch.

For candidate faults ``F`` (the factual world's active faults by default) the table holds the
``2^|F|`` worlds in which exactly a subset ``S`` of ``F`` is present and the rest is removed,
``do(F_i = 0)`` for ``i`` not in ``S`` (faults outside ``F`` stay as in the factual world).  All
worlds run in one batch of :func:`counterfault.sim.engine.simulate` (or, for long runs of many
faults, a few batches, each compiled without the costly faults it lacks: :func:`split_faults`),
sharing initial state, inputs and measurement noise, with the controller recomputed in each;
scores and events come
from the plant's symptom set, as in :func:`counterfault.responsibility.analysis
.explain`.  The world with every candidate present *is* the factual world, bit for bit.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from counterfault.attribution.games import Game, subsets
from counterfault.control.controller import Controller
from counterfault.scm.interventions import World
from counterfault.scm.model import Plant
from counterfault.sensors.measurement import SensorConfig
from counterfault.sim.engine import (
    Exogenous,
    SimOptions,
    build_batch,
    folds_by_default,
    simulate,
)
from counterfault.sim.result import BatchResult

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.responsibility.case import Case

#: the most candidate faults a table is built for (2^10 = 1024 worlds)
MAX_FAULTS = 10


@dataclass(frozen=True)
class AttributionSetup:
    """What every world of an attribution shares: the plant and its factual world, controller,
    exogenous inputs, sensors, integration options, noise seeds and score settings.

    ``events`` are the events scored (``winding_overheat`` always; the housing and angle
    events when the scenario scores those symptoms).
    """

    name: str
    plant: Plant
    factual: World
    controller: Controller | tuple[Controller, ...]
    exogenous: Exogenous
    options: SimOptions
    sensors: SensorConfig
    seeds: tuple[int, ...]
    settings: Any
    nominal: Mapping[str, float] = field(repr=False)
    events: tuple[str, ...] = ("winding_overheat",)
    symptoms: tuple[str, ...] = ("thermal",)

    @classmethod
    def from_case(cls, case: Case, *, dt: float | None = None) -> AttributionSetup:
        """The setup of a counterfactual case (its factual world, settings and symptoms; its
        removal sets are not used: the coalitions are every subset)."""
        opts = replace(case.options, record_rate=None)
        if dt is not None:
            opts = replace(opts, dt=dt)
        return cls(
            name=case.name,
            plant=case.plant,
            factual=case.factual,
            controller=case.controller,
            exogenous=case.exogenous,
            options=opts,
            sensors=case.sensors,
            seeds=(case.seed,),
            settings=case.settings,
            nominal=case.nominal,
            events=tuple(case.plant.symptoms.scored_events(case.symptoms)),
            symptoms=tuple(case.symptoms),
        )

    @classmethod
    def from_scenario(cls, scenario: Any, *, dt: float | None = None) -> AttributionSetup:
        """The setup of a scenario with an ``[analysis]`` section (anything with ``case()``)."""
        return cls.from_case(scenario.case(), dt=dt)

    def run(
        self, worlds: Sequence[World], progress: Callable[[int, int], None] | None = None
    ) -> BatchResult:
        """Simulate ``worlds`` together (one batch) with the score reductions."""
        return simulate(
            self.plant,
            worlds,
            controller=self.controller,
            exogenous=self.exogenous,
            options=self.options,
            sensors=self.sensors,
            seeds=self.seeds,
            reductions=self.plant.symptoms.reductions(),
            symptom_params=self.plant.symptoms.symptom_params(self.settings),
            nominal=self.nominal,
            progress=progress,
        )

    def outcome(self, res: BatchResult, w: int) -> tuple[dict[str, float], dict[str, bool]]:
        """Scores and the scored events of world ``w`` of a batch."""
        sym = self.plant.symptoms
        sc = sym.scores(res.reductions, w, self.settings, self.symptoms)
        ev = sym.events(sc, self.settings, self.symptoms)
        return sc, {k: ev[k] for k in self.events}

    def candidates(self, faults: Sequence[str] | None = None) -> tuple[str, ...]:
        """Check candidate fault ids (default: the factual world's active faults, in order)."""
        active = self.factual.active
        if faults is None:
            faults = active
            if not faults:
                raise ValueError("faults: the factual world has no active fault to attribute to")
        faults = tuple(faults)
        if not faults:
            raise ValueError("faults: name at least one fault")
        for f in faults:
            if f not in self.plant.fault_ids:
                raise ValueError(
                    f"faults: unknown fault {f!r}; faults of {self.plant.name}:"
                    f" {list(self.plant.fault_ids)}"
                )
            if f not in active:
                raise ValueError(
                    f"faults: {f} is not active in the factual world (nothing to remove);"
                    f" active faults: {list(active)}"
                )
        if len(set(faults)) != len(faults):
            raise ValueError(f"faults: a fault is named twice: {list(faults)}")
        if len(faults) > MAX_FAULTS:
            n = len(faults)
            raise ValueError(
                f"faults: {n} candidate faults need 2^{n} = {2**n} worlds; the limit is"
                f" {MAX_FAULTS} faults ({2**MAX_FAULTS} worlds): name fewer"
            )
        return faults


def coalition_name(present: frozenset, order: Sequence[str]) -> str:
    """``{FEF4,FMF1}``: the world in which exactly these candidate faults are present."""
    return "{" + ",".join(f for f in order if f in present) + "}"


@dataclass(frozen=True)
class Coalition:
    """One world of the table: which candidate faults are present, its scores and events."""

    present: frozenset
    name: str
    scores: dict[str, float]
    events: dict[str, bool]

    def to_dict(self, order: Sequence[str]) -> dict[str, Any]:
        return {
            "present": [f for f in order if f in self.present],
            "scores": dict(self.scores),
            "events": dict(self.events),
        }


@dataclass(frozen=True)
class CoalitionTable:
    """All ``2^|F|`` coalitions, by increasing size and in fault order (empty set first, the
    factual world last); ``wall_seconds`` is the batch's simulation time."""

    faults: tuple[str, ...]
    coalitions: tuple[Coalition, ...]
    dt: float
    wall_seconds: float

    def __getitem__(self, present: Sequence[str] | frozenset) -> Coalition:
        key = frozenset(present)
        for c in self.coalitions:
            if c.present == key:
                return c
        raise KeyError(f"no coalition {sorted(key)}; candidate faults: {list(self.faults)}")

    @property
    def score_names(self) -> tuple[str, ...]:
        """Scores that are finite in every coalition (a game needs a value for each)."""
        names = self.coalitions[0].scores
        return tuple(k for k in names if all(math.isfinite(c.scores[k]) for c in self.coalitions))

    @property
    def event_names(self) -> tuple[str, ...]:
        return tuple(self.coalitions[0].events)

    def game(self, score: str) -> Game:
        """The game ``v(S) = score of the world in which S is present``."""
        if score not in self.coalitions[0].scores:
            raise KeyError(f"no score {score!r}; scores: {list(self.coalitions[0].scores)}")
        return Game(self.faults, {c.present: c.scores[score] for c in self.coalitions})

    def event(self, name: str) -> Callable[[frozenset], bool]:
        """The event oracle ``S -> does the event happen with S present``."""
        if name not in self.coalitions[0].events:
            raise KeyError(f"no event {name!r}; events: {list(self.event_names)}")
        table = {c.present: c.events[name] for c in self.coalitions}
        return lambda s: table[frozenset(s)]


def coalition_worlds(factual: World, faults: Sequence[str]) -> list[World]:
    """One world per subset of ``faults`` present (the others removed), empty set first."""
    out = []
    for s in subsets(tuple(faults)):
        drop = [f for f in faults if f not in s]
        out.append(factual.without(drop, name=coalition_name(s, faults)))
    return out


#: the table splits its batch only into sub-batches of at least this many worlds (a batch of
#: 64 runs at the per-world-step cost of 256; small batches cost up to ~3x more)
MIN_SUB_BATCH = 64

#: a fault is split on only where folding it out removes at least this many calls of math
#: functions and divisions from the generated step (:func:`~counterfault.sim.codegen
#: .fold_savings`): one per RK4 stage
MIN_FOLD_SAVINGS = 4


def split_faults(setup: AttributionSetup, faults: Sequence[str]) -> tuple[str, ...]:
    """The candidate faults on whose presence the table's batch is split (at most two).

    A fault present in some world of a batch keeps its terms in every world's step; the
    worlds of the table in which it is absent can run folded, without them.  Splitting the
    ``2^n`` coalitions on the presence of ``k`` faults gives ``2^k`` batches of ``2^(n-k)``
    worlds, each compiled without the split faults it lacks.  Only where the table folds by
    default (a long call: :func:`~counterfault.sim.engine.folds_by_default`), on the faults
    whose folding saves most (:data:`MIN_FOLD_SAVINGS`), and while each batch keeps
    :data:`MIN_SUB_BATCH` worlds.  For the motor's eight faults: FEF3 and FMF4 (an angular
    gate at every RK4 stage each), four batches of 64.  The decision generates the step's
    source once per candidate and once more (0.1-0.3 s each here, nothing compiled).
    """
    from counterfault.sim.codegen import fold_savings

    n = len(faults)
    k_max = min(2, n - int(math.log2(MIN_SUB_BATCH)))
    if k_max < 1 or not folds_by_default(2**n, setup.options):
        return ()
    options = replace(setup.options, check_stability=False)
    batch = build_batch(
        setup.plant,
        [setup.factual],
        setup.exogenous,
        options,
        setup.plant.symptoms.reductions(),
        list(setup.plant.symptoms.symptom_params(setup.settings)),
    )
    gain = fold_savings(batch.spec, faults)
    ranked = sorted((f for f in faults if gain[f] >= MIN_FOLD_SAVINGS), key=lambda f: -gain[f])
    return tuple(ranked[:k_max])


class _Stopped(Exception):
    """A batch of the table stopped because another one failed or the caller was interrupted."""


def coalition_table(
    setup: AttributionSetup,
    faults: Sequence[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CoalitionTable:
    """Simulate every subset of the candidate faults present.

    The worlds run as one batch, or as 2-4 batches split on the presence of the faults of
    :func:`split_faults`, each folded and, with more than one numba thread, run side by side
    on one thread each (the costliest first).  Every batch shares the same inputs and noise
    streams and a world's bits do not depend on its batch, so the table is the same either
    way (tested); only the time differs."""
    import numba

    fs = setup.candidates(faults)
    worlds = coalition_worlds(setup.factual, fs)
    on = split_faults(setup, fs)
    parts: dict[tuple[bool, ...], list[int]] = {}
    for w, s in enumerate(subsets(fs)):
        parts.setdefault(tuple(f in s for f in on), []).append(w)
    # the batches with more of the split faults present cost more: those start first
    order = sorted(parts, key=lambda key: -sum(key))
    setup_k = replace(setup, options=replace(setup.options, fold_absent=True)) if on else setup
    threads = min(numba.get_num_threads(), len(order))
    lock = threading.Lock()
    done = dict.fromkeys(order, 0)
    stop = threading.Event()  # set when the caller is interrupted: the batches end at a block

    def run(key: tuple[bool, ...]) -> tuple[list[tuple[dict, dict]], float]:
        if threads > 1:
            numba.set_num_threads(1)  # this thread's setting: its batch runs on it alone

        def step(d: int, total: int) -> None:
            if stop.is_set():
                raise _Stopped
            with lock:
                done[key] = d
                if progress is not None:
                    progress(sum(done.values()), len(order) * total)

        idx = parts[key]
        res = setup_k.run([worlds[i] for i in idx], step)
        return [setup.outcome(res, j) for j in range(len(idx))], res.dt

    t0 = time.perf_counter()
    if threads > 1:
        with ThreadPoolExecutor(threads, "counterfault-coalitions") as pool:
            futures = [pool.submit(run, key) for key in order]
            try:
                outs = {key: f.result() for key, f in zip(order, futures, strict=True)}
            except BaseException:  # an error or Ctrl-C: the other batches stop at their next block
                stop.set()
                for f in futures:
                    f.cancel()
                raise
    else:
        outs = {key: run(key) for key in order}
    wall = time.perf_counter() - t0
    results: dict[int, tuple[dict[str, float], dict[str, bool]]] = {}
    for key, (rows_k, _) in outs.items():
        for i, r in zip(parts[key], rows_k, strict=True):
            results[i] = r
    dt = outs[order[0]][1]  # every batch steps the same dt
    rows = []
    for w, (world, s) in enumerate(zip(worlds, subsets(fs), strict=True)):
        sc, ev = results[w]
        rows.append(Coalition(s, world.name, sc, ev))
    return CoalitionTable(fs, tuple(rows), dt, wall)
