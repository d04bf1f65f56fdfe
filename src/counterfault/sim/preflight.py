"""Checks before a run: everything :func:`~counterfault.sim.engine.simulate` refuses, without
simulating, and the memory a run's records need.

:func:`check_run` takes the arguments of ``simulate`` and runs the same code the simulator runs
before its first step (the batch is built and validated, the dt stability check is done, every
sampling period must be a whole number of steps, the sensor settings must name the plant's
sensors, the controller's gains are formed, the memory of the records is estimated); it raises
what ``simulate`` would raise.  :func:`check_memory` is the estimate itself, called by
``simulate`` before it allocates.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.control.controller import Controller
    from counterfault.scm.interventions import World
    from counterfault.scm.model import Plant
    from counterfault.sensors.measurement import SensorConfig
    from counterfault.sim.codegen import Reduction
    from counterfault.sim.engine import Exogenous, SimOptions

from counterfault.sim.memory import (  # noqa: F401 - the memory check is part of preflight
    GIB,
    MEMORY_SHARE,
    InsufficientMemoryError,
    available_memory,
    check_memory,
)


def check_run(
    plant: Plant,
    worlds: Sequence[World],
    *,
    controller: Controller | Sequence[Controller] | None = None,
    exogenous: Exogenous | None = None,
    options: SimOptions,
    sensors: SensorConfig | None = None,
    seeds: Sequence[int] = (0,),
    reductions: Sequence[Reduction] = (),
    symptom_params: Mapping[str, float] | None = None,
    nominal: Mapping[str, float] | None = None,
) -> int:
    """Raise what :func:`~counterfault.sim.engine.simulate` with these arguments would raise
    before its first step; return the bytes its records would take.  Nothing is compiled or
    simulated."""
    from counterfault.sensors.measurement import NoiseStreams, SensorConfig
    from counterfault.sim.engine import (
        Exogenous,
        _controllers,
        _divisor,
        _initial_commands,
        _layout,
        build_batch,
    )

    ctrls = _controllers(plant, controller)
    exo = exogenous if exogenous is not None else Exogenous()
    sensors = sensors if sensors is not None else SensorConfig()
    sp = dict(symptom_params or {})
    batch = build_batch(
        plant, worlds, exo, options, reductions, list(sp), _initial_commands(plant, ctrls)
    )
    ngroups = int(batch.grp.max()) + 1
    if len(seeds) < ngroups:
        raise ValueError(f"{ngroups} noise groups need {ngroups} seeds, got {len(seeds)}")
    NoiseStreams(list(seeds)[:ngroups], 0)
    dt = options.dt
    sens = list(plant.sensors)
    divs = [_divisor(s.rate, dt, f"sensor {s.name!r}") for s in sens]
    ctrl_div = divs[[s.name for s in sens].index(plant.controlled)]
    rec_div = _divisor(options.record_rate, dt, "record_rate") if options.record_rate else 0
    lcm = 1
    for d in divs + [ctrl_div] + ([rec_div] if rec_div else []):
        lcm = lcm * d // math.gcd(lcm, d)
    if int(round(options.t0 / dt)) % lcm:
        raise ValueError(f"t0 = {options.t0!r} s must be a multiple of {lcm * dt:g} s")
    noms = dict(nominal) if nominal is not None else dict(worlds[0].parameters)
    for c, lp in zip(ctrls, plant.loops, strict=True):
        c.gains(lp, noms)
    exo.loop_references(plant)
    X = batch.X
    offsets = {}
    for lp in plant.loops:
        sig = plant.sensor(lp.sensor).signal
        if sig in plant.state_names:
            offsets[lp.sensor] = float(X[plant.state_names.index(sig), 0])
    sensors.table(plant, offsets)
    n_total = int(round(options.duration / dt))
    n_rec = (n_total + rec_div - 1) // rec_div if rec_div else 0
    padded, _ = _layout(len(worlds), options.chunk)
    return check_memory(padded, len(batch.spec.record_channels), n_rec)
