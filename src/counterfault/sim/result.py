"""Simulation results: decimated trajectories, streamed reductions and final states per world."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from counterfault.scm.interventions import World
from counterfault.scm.model import Plant

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


@dataclass(frozen=True)
class BatchResult:
    """What one batch run produced.

    ``records[w, c, j]`` is channel ``channels[c]`` of world ``w`` at ``time[j]`` (SI units:
    states, the actuators' commands, ``<sensor>_meas`` measurements as last sampled), for the
    first ``records.shape[0]`` worlds (all, unless the call recorded fewer:
    ``simulate(record_worlds=...)``); ``shared``
    gives the exogenous inputs and ``ref`` at the same times, once for all worlds (evaluated
    from the profiles when first asked for, so a long run does not hold them);
    ``reductions[name][w]`` the streamed reductions; ``sample_counts`` how many samples each
    sensor (and the controller) took; ``final_state`` the state at the end, from which a new
    run can start.  Data only: :func:`counterfault.report.figures.trajectory_figure` draws it.
    """

    plant: Plant
    worlds: tuple[World, ...]
    dt: float
    t0: float
    duration: float
    channels: tuple[str, ...]
    time: np.ndarray
    records: np.ndarray | None
    exogenous_channels: Mapping[str, Any]
    reference: Any
    control_divisor: int
    reductions: Mapping[str, np.ndarray]
    sample_counts: Mapping[str, int]
    final_state: Mapping[str, np.ndarray]
    controller_state: Mapping[str, np.ndarray]
    stiffest_dt_max: float
    closed_loop: bool = True
    loop_references: Mapping[str, Any] = field(default_factory=dict)

    @cached_property
    def shared(self) -> dict[str, np.ndarray]:
        """Exogenous inputs (held over each step) and the reference (held over each control
        period) at the recording times."""
        out = {name: prof(self.time) for name, prof in self.exogenous_channels.items()}
        k = np.round(self.time / self.dt).astype(np.int64)
        held = (k // self.control_divisor) * self.control_divisor * self.dt
        out["ref"] = self.reference(held)
        if len(self.loop_references) > 1:
            for sensor, prof in self.loop_references.items():
                out[f"ref_{sensor}"] = prof(held)
        return out

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(w.name for w in self.worlds)

    def index(self, world: str | int) -> int:
        if isinstance(world, int):
            n = len(self.worlds)
            if not -n <= world < n:
                raise KeyError(f"no world {world}: {n} worlds, indices 0..{n - 1}")
            return world % n
        try:
            return self.names.index(world)
        except ValueError:
            raise KeyError(f"no world {world!r}; worlds: {list(self.names)}") from None

    def recorded(self, world: str | int) -> bool:
        """Whether ``world``'s trajectory was recorded."""
        return self.records is not None and self.index(world) < self.records.shape[0]

    def _row(self, world: str | int) -> int:
        if self.records is None:
            raise ValueError("nothing was recorded (record_rate=None)")
        w = self.index(world)
        if w >= self.records.shape[0]:
            n = self.records.shape[0]
            raise ValueError(
                f"world {self.names[w]!r} was not recorded: the call recorded its first {n}"
                f" world(s), {list(self.names[:n])} (record_worlds)"
            )
        return w

    def channel(self, name: str, world: str | int = 0) -> np.ndarray:
        """One recorded channel of one world."""
        w = self._row(world)
        if name in self.shared:
            return self.shared[name]
        if name not in self.channels:
            raise KeyError(
                f"no channel {name!r}; channels: {list(self.channels) + list(self.shared)}"
            )
        return self.records[w, self.channels.index(name)]

    def frame(self, world: str | int = 0) -> pd.DataFrame:
        """The recorded trajectory of one world as a DataFrame (column ``t`` in s, SI units)."""
        import pandas as pd

        w = self._row(world)
        data = {"t": self.time}
        for c, name in enumerate(self.channels):
            data[name] = self.records[w, c]
        data.update(self.shared)
        return pd.DataFrame(data)

    def final(self, world: str | int = 0) -> dict[str, float]:
        w = self.index(world)
        return {k: float(v[w]) for k, v in self.final_state.items()}

    def summary(self, world: str | int = 0) -> dict[str, Any]:
        """Key figures of one world (temperatures also in degrees Celsius, as the paper)."""
        w = self.index(world)
        out: dict[str, Any] = {
            "world": self.names[w],
            "faults": {f.id: f.magnitude for f in self.worlds[w].faults},
            "dt": self.dt,
            "duration": self.duration,
            "final_state": self.final(w),
        }
        if self.recorded(w):
            # what the plant asks for (plant.summary: key -> (max | rms, channel, offset)),
            # and the RMS tracking error of the first loop's measured signal
            ch = set(self.channels) | set(self.shared)
            for key, (kind, name, offset) in self.plant.summary.items():
                if name in ch:
                    x = self.channel(name, w)
                    v = np.max(x) if kind == "max" else np.sqrt(np.mean(x**2))
                    out[key] = float(v) - offset
            sensor = self.plant.sensor(self.plant.controlled)
            meas = f"{sensor.name}_meas"
            if self.closed_loop and meas in ch:
                e = self.channel("ref", w) - self.channel(meas, w)
                out[f"rmse_{sensor.name}_meas_{sensor.unit}"] = float(np.sqrt(np.mean(e**2)))
        return out
