"""Robustness studies: does a counterfactual verdict survive uncertain motor parameters?

A study repeats a scenario's counterfactual comparison ``runs`` times with randomly drawn
motor parameters and counts how often the scenario's *success criteria* hold (for example
"FMF1 is necessary for winding overheating").  Two modes:

* ``perturbed``: every world of a run, factual and counterfactual, uses the same drawn
  parameters (is the verdict robust to which motor it is?);
* ``mismatch``: the factual world is a drawn "real" motor, while the counterfactual worlds are
  simulated with the analyst's nominal model from the same true initial state, inputs, noise
  and controller (is the verdict robust to a wrong model?).  The model's own factual world is
  reported beside the real one (columns ``...[model]``).

In both modes the controller is the analyst's: its feed-forward gains come from the nominal
parameters (as in :func:`~counterfault.responsibility.analysis.explain`).

Each drawn parameter is uniform in ``[nominal (1 - spread), nominal (1 + spread)]``
(:data:`DRAWN` lists the default ones: the physical motor parameters, not ``eps``, ``T_ref``
or fault shapes).  Everything random about run ``i`` comes from
``SeedSequence(root, spawn_key=(i,))`` (its first child draws the parameters, its second
seeds the measurement noise), so a run's result depends only on the root seed and ``i``:
not on the number of workers, the backend, the batching or the order of completion.

Work is cut into *batches of runs*; a batch is one :func:`~counterfault.sim.engine.simulate`
call stepping the worlds of all its runs together (run ``r`` of the batch is noise group
``r``), then sliced per run and compared with :func:`~counterfault.responsibility.analysis.
compare`.  The kernel is lane independent (no fastmath), so a run computes bit for bit the
same in any batch.  Removing a fault that is inactive in the factual world (a negative
control) gives the factual world again by construction; those worlds are left out unless
``negative_controls=True``.  Processes are spawned and step one thread each.

Files (``out``): the folder is locked first (a second study on it is refused before it reads or
writes anything), then ``study.json`` (what the study is: format, scenario hash, mode, spread,
root seed, runs, drawn parameters, criteria, columns) is written; ``runs.csv`` gets one row
per run, appended and fsync'ed by the driver as batches finish (workers never write), each row
with a CRC of its fields.  ``resume`` re-reads both, refuses a foreign or damaged file, drops
only an incomplete last line (a write cut by the interruption) and computes the missing runs.
``summary.json`` (and ``runs.parquet`` if asked) are written at the end.  ``resume`` on a
folder without a study is refused.  Spawned workers ignore Ctrl-C (the driver stops them) and
end by themselves when the driver is killed (they watch their parent).

The package, one concern per module: :mod:`.study` (what a study is: criteria, drawn
parameters, identity), :mod:`.seeds` (draws and seeds), :mod:`.runner` (one batch of runs),
:mod:`.store` (the results folder), :mod:`.backends` (where batches run), :mod:`.results`
(the finished study) and :mod:`.driver` (:func:`run_study`).
"""

from __future__ import annotations

from counterfault.experiments.robustness import (
    backends,
    driver,
    results,
    runner,
    seeds,
    store,
    study,
)
from counterfault.experiments.robustness.driver import (
    MAX_BATCH,
    MIN_BATCH,
    auto_batch_size,
    balanced_batches,
    run_study,
)
from counterfault.experiments.robustness.results import (
    Z95,
    FailedRun,
    StudyResult,
    wilson_interval,
)
from counterfault.experiments.robustness.seeds import (
    draw_parameters,
    run_seed_sequence,
    run_seeds,
)
from counterfault.experiments.robustness.store import load_study
from counterfault.experiments.robustness.study import (
    BACKENDS,
    DRAWN,
    FORMAT,
    MODES,
    CriteriaSpec,
    Criterion,
    resolve_criteria,
    resolve_parameters,
)

__all__ = [
    "BACKENDS",
    "DRAWN",
    "FORMAT",
    "MAX_BATCH",
    "MIN_BATCH",
    "MODES",
    "Z95",
    "CriteriaSpec",
    "Criterion",
    "FailedRun",
    "StudyResult",
    "auto_batch_size",
    "backends",
    "balanced_batches",
    "draw_parameters",
    "driver",
    "load_study",
    "resolve_criteria",
    "resolve_parameters",
    "results",
    "run_seed_sequence",
    "run_seeds",
    "run_study",
    "runner",
    "seeds",
    "store",
    "study",
    "wilson_interval",
]
