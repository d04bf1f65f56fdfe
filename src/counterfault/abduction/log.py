"""Measured logs: what an analyst has of a run, keyed by the plant's sensor and input names.

A :class:`Log` holds the sensors' measurements (``channels``, keyed by sensor name: for the
motor ``u`` [V], ``i`` [A], ``theta`` [rad], ``omega`` [rad/s], ``T_h`` [K]) and the known
exogenous inputs (``inputs``, keyed by the plant's input names other than the actuator, plus
``ref``, the reference of the controlled output).  Never a true state: the winding temperature
``T_w`` is what the estimator must infer.  Every value is in the SI unit the plant declares.

Each :class:`Channel` keeps its own time base: a real log has ``u`` and ``i`` at 10 kHz and
the others at 1 kHz.  A sample stands for the interval up to the next one, so a channel covers
``[t[0], t[-1] + period)``, the period being the median spacing of its samples.

Reading files is :mod:`counterfault.io.log`; this module knows nothing of file formats.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from counterfault.scm.model import Plant

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.sim.result import BatchResult

#: Name of the reference input in a log (not a plant input: the controller's set point).
REF = "ref"

#: Slack of a sample index when undoing a hold: t * rate is within this of a whole number at
#: a sample instant (float times are k * dt rounded; 1e-6 of a period is far above that
#: rounding and far below the spacing of samples).
_INSTANT = 1e-6


class LogError(ValueError):
    """A log that cannot be used; the message names the channel or column and the row."""


def _array(x: Any, what: str) -> np.ndarray:
    try:
        a = np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise LogError(f"{what} must be numbers: {exc}") from None
    if a.ndim != 1:
        raise LogError(f"{what} must be one-dimensional, got shape {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Channel:
    """One measured signal: ``values[j]`` [``unit``] sampled at ``t[j]`` [s].

    ``t`` is strictly increasing and finite, ``values`` finite and as long as ``t``; both are
    stored as read-only float64 copies.  Equality is bit for bit.
    """

    t: np.ndarray
    values: np.ndarray
    unit: str

    def __post_init__(self) -> None:
        t = _array(self.t, "channel times")
        v = _array(self.values, "channel values")
        if not isinstance(self.unit, str) or not self.unit:
            raise LogError(f"channel unit must be a non-empty string, got {self.unit!r}")
        if len(t) == 0:
            raise LogError("a channel needs at least one sample")
        if len(v) != len(t):
            raise LogError(f"channel has {len(t)} times but {len(v)} values")
        # the common case at one pass each (a calibration reads ~190 channels of 1.2e6
        # samples); the sample at fault is looked for only when a check fails
        ok_t = bool(np.isfinite(t[0]) and np.isfinite(t[-1]) and np.all(t[1:] > t[:-1]))
        if ok_t and np.isfinite(v).all():
            object.__setattr__(self, "t", t)
            object.__setattr__(self, "values", v)
            return
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            j = int(bad[0])
            raise LogError(f"sample {j + 1}: time {float(t[j])!r} is not finite")
        d = np.diff(t)
        bad = np.flatnonzero(~(d > 0))
        if bad.size:
            j = int(bad[0])
            how = "repeats" if d[j] == 0 else "is before"
            a, b = float(t[j]), float(t[j + 1])
            raise LogError(
                f"sample {j + 2}: time {b!r} s {how} sample {j + 1} ({a!r} s);"
                " times must be strictly increasing"
            )
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            j = int(bad[0])
            raise LogError(
                f"sample {j + 1} (t = {float(t[j])!r} s): value {float(v[j])!r} is not finite"
            )
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return len(self.t)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Channel):
            return NotImplemented
        return (
            self.unit == other.unit
            and self.t.tobytes() == other.t.tobytes()
            and self.values.tobytes() == other.values.tobytes()
        )

    __hash__ = None  # type: ignore[assignment]

    @cached_property
    def period(self) -> float:
        """Median spacing of the samples [s]; 0 for a single sample."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.0

    @property
    def rate(self) -> float:
        """Median sample rate [Hz] (1 / the median spacing)."""
        if len(self.t) < 2:
            raise LogError("a single sample has no rate")
        return 1.0 / self.period

    @property
    def end(self) -> float:
        """End of what the channel covers [s]: the last sample plus one period."""
        return float(self.t[-1]) + self.period

    def window(self, t0: float, t1: float) -> Channel:
        """The samples with ``t0 <= t < t1``."""
        sel = (self.t >= t0) & (self.t < t1)
        return Channel(self.t[sel], self.values[sel], self.unit)

    def hold(self, times: Any) -> np.ndarray:
        """The last sample at or before each of ``times`` [s] (zero-order hold)."""
        times = np.asarray(times, dtype=np.float64)
        j = np.searchsorted(self.t, times, side="right") - 1
        if np.any(j < 0):
            raise LogError(f"hold: a time before the first sample ({float(self.t[0])!r} s)")
        return self.values[j]


def held_samples(t: np.ndarray, values: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Undo a zero-order hold: each sample of a sensor at ``rate`` [Hz] once, at its instant.

    A trajectory stores every measurement "as last sampled" at each recording time; the sample
    instants are the multiples of 1 / ``rate``.  Rows that fall in one sample period carry one
    sample: keep the first, timed at its instant (the row's own time when the row is at the
    instant, which keeps it bit for bit, else n / rate).  Returns ``(t, values)`` unchanged
    when there is no hold to undo: no period with two rows (a record at or below the sensor
    rate), or two rows of one period with different values (not a hold).
    """
    t = np.ascontiguousarray(t, dtype=np.float64)
    values = np.ascontiguousarray(values, dtype=np.float64)
    n = np.floor(t * rate + _INSTANT).astype(np.int64)
    same = n[1:] == n[:-1]  # row j + 1 falls in the sample period of row j
    if not same.any():  # one row per sample period: no hold to undo, each row is a sample
        return t, values
    bits = values.view(np.uint64)
    if not np.array_equal(bits[1:][same], bits[:-1][same]):
        return t, values
    first = np.concatenate(([0], np.flatnonzero(~same) + 1))
    ts = t[first]
    ns = n[first]
    at = np.abs(ts * rate - ns) <= _INSTANT
    return np.where(at, ts, ns / rate), values[first]


def _frozen(m: Mapping[str, Channel], what: str) -> Mapping[str, Channel]:
    if not isinstance(m, Mapping):
        raise LogError(f"{what} must be a mapping of names to channels, got {type(m).__name__}")
    for k, v in m.items():
        if not isinstance(k, str) or not k:
            raise LogError(f"{what}: names must be non-empty strings, got {k!r}")
        if not isinstance(v, Channel):
            raise LogError(f"{what}[{k!r}] must be a Channel, got {type(v).__name__}")
    return MappingProxyType(dict(m))


@dataclass(frozen=True, eq=False)
class Log:
    """A measured log: ``channels`` by sensor name, known ``inputs`` by input name (and ``ref``).

    ``source`` says where it came from (a path, a simulation).  :meth:`check` tests it against
    a plant and a scenario's needs.
    """

    source: str
    channels: Mapping[str, Channel]
    inputs: Mapping[str, Channel] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.source, str):
            raise LogError(f"log source must be a string, got {self.source!r}")
        ch = _frozen(self.channels, "log channels")
        ins = _frozen(self.inputs, "log inputs")
        if not ch:
            raise LogError(f"{self.source}: a log needs at least one measured channel")
        both = sorted(set(ch) & set(ins))
        if both:
            raise LogError(f"{self.source}: {both} named both as channel and as input")
        object.__setattr__(self, "channels", ch)
        object.__setattr__(self, "inputs", ins)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Log):
            return NotImplemented
        return (
            self.source == other.source
            and dict(self.channels) == dict(other.channels)
            and dict(self.inputs) == dict(other.inputs)
        )

    __hash__ = None  # type: ignore[assignment]

    def __getitem__(self, name: str) -> Channel:
        """A channel or an input by name."""
        if name in self.channels:
            return self.channels[name]
        if name in self.inputs:
            return self.inputs[name]
        raise KeyError(
            f"{self.source}: no channel or input {name!r};"
            f" channels: {list(self.channels)}, inputs: {list(self.inputs)}"
        )

    def _all(self) -> list[Channel]:
        return list(self.channels.values()) + list(self.inputs.values())

    @property
    def t0(self) -> float:
        """Start of the span every channel and input covers [s] (the latest first sample)."""
        return max(float(c.t[0]) for c in self._all())

    @property
    def t1(self) -> float:
        """End of the span every channel and input covers [s] (the earliest last sample plus
        its channel's period)."""
        return min(c.end for c in self._all())

    @property
    def duration(self) -> float:
        """``t1 - t0`` [s]."""
        return self.t1 - self.t0

    def rate(self, name: str) -> float:
        """Median sample rate [Hz] of a channel or input."""
        c = self[name]
        if len(c) < 2:
            raise LogError(f"{self.source}: {name!r} has a single sample, so no rate")
        return c.rate

    def window(self, t0: float, t1: float) -> Log:
        """The sub-log of the samples with ``t0 <= t < t1`` [s] in every channel and input."""
        if not (math.isfinite(t0) and math.isfinite(t1) and t0 < t1):
            raise LogError(
                f"window: need finite t0 < t1, got t0 = {float(t0)!r} s, t1 = {float(t1)!r} s"
            )

        def cut(m: Mapping[str, Channel], what: str) -> dict[str, Channel]:
            out = {}
            for name, c in m.items():
                sel = (c.t >= t0) & (c.t < t1)
                if not sel.any():
                    raise LogError(
                        f"{self.source}: {what} {name!r} has no sample in [{t0!r}, {t1!r}) s"
                        f" (it has samples from {float(c.t[0])!r} to {float(c.t[-1])!r} s)"
                    )
                out[name] = Channel(c.t[sel], c.values[sel], c.unit)
            return out

        return Log(
            f"{self.source} [{t0!r}, {t1!r}) s",
            cut(self.channels, "channel"),
            cut(self.inputs, "input"),
        )

    def check(
        self,
        plant: Plant,
        duration: float | None = None,
        controller_rate: float | None = None,
        require: Iterable[str] = (),
    ) -> None:
        """Raise :class:`LogError` listing every way this log does not fit ``plant``.

        Every channel must be a sensor of the plant and every input an input of it (an
        actuator's input is the controller's recorded command) or ``ref`` (``ref_<sensor>``
        per loop of a plant with several), in the plant's SI unit; ``require`` names channels
        or inputs that must be present; the log must cover ``duration`` [s]; the controlled
        sensor must be sampled at least at ``controller_rate`` [Hz].
        """
        problems: list[str] = []
        sensors = {s.name: s for s in plant.sensors}
        known_inputs = {u.name: u.unit for u in plant.inputs}
        known_inputs[REF] = sensors[plant.controlled].unit
        for lp in plant.loops:
            if len(plant.loops) > 1:
                known_inputs[f"{REF}_{lp.sensor}"] = sensors[lp.sensor].unit
        for name, c in self.channels.items():
            if name not in sensors:
                hint = ""
                if name.endswith("_meas") and name[: -len("_meas")] in sensors:
                    hint = f" (the sensor is {name[: -len('_meas')]!r})"
                elif name in plant.state_names or name in plant.input_names:
                    hint = " (a true state or input is not a measurement)"
                problems.append(
                    f"channel {name!r} is not a sensor of {plant.name}{hint};"
                    f" sensors: {list(sensors)}"
                )
            elif c.unit != sensors[name].unit:
                problems.append(
                    f"channel {name!r} is in {c.unit!r}; the plant's sensor is in"
                    f" {sensors[name].unit!r} (a log holds SI values)"
                )
        for name, c in self.inputs.items():
            if name not in known_inputs:
                problems.append(
                    f"input {name!r} is not a known input of {plant.name};"
                    f" known inputs: {list(known_inputs)}"
                )
            elif c.unit != known_inputs[name]:
                problems.append(
                    f"input {name!r} is in {c.unit!r}; the plant's input is in"
                    f" {known_inputs[name]!r} (a log holds SI values)"
                )
        for name in require:
            if name not in self.channels and name not in self.inputs:
                problems.append(f"the log lacks {name!r}, which is needed")
        if duration is not None:
            covered = self.duration
            if covered < duration * (1.0 - 1e-9) - 1e-12:
                problems.append(
                    f"the log covers {covered:.6g} s ({self.t0:.6g} s to {self.t1:.6g} s);"
                    f" the scenario needs {duration:.6g} s"
                )
        if controller_rate is not None:
            ctl = plant.controlled
            if ctl not in self.channels:
                problems.append(f"the controller reads channel {ctl!r}, which the log lacks")
            else:
                c = self.channels[ctl]
                if len(c) < 2:
                    problems.append(f"channel {ctl!r} has a single sample, so no rate")
                elif c.rate < controller_rate * (1.0 - 1e-6):
                    problems.append(
                        f"channel {ctl!r} is sampled at {c.rate:.6g} Hz (median), below the"
                        f" controller's {controller_rate:.6g} Hz"
                    )
        if problems:
            raise LogError(
                f"{self.source}: the log does not fit {plant.name}:\n- " + "\n- ".join(problems)
            )

    @classmethod
    def from_result(cls, result: BatchResult, world: str | int = 0) -> Log:
        """The log an analyst would have of one world of a simulation.

        Only the ``<sensor>_meas`` records (each sample once, at its instant: the record holds
        a measurement until the next sample), the shared known inputs and ``ref`` (at the
        recording times) and each loop's actuator command (what the controller put out, as a
        real controller logs it); never a true state.
        """
        plant = result.plant
        if result.records is None:
            raise LogError("the simulation recorded nothing (record_rate=None): no log to take")
        w = result.index(world)
        channels = {}
        for s in plant.sensors:
            col = f"{s.name}_meas"
            if col in result.channels:
                t, v = held_samples(result.time, result.channel(col, w), s.rate)
                channels[s.name] = Channel(t, v, s.unit)
        units = {u.name: u.unit for u in plant.inputs if u.name not in plant.actuators}
        units[REF] = plant.sensor(plant.controlled).unit
        shared = result.shared
        inputs = {n: Channel(result.time, shared[n], u) for n, u in units.items() if n in shared}
        # the controller's recorded commands (held over each control period: each once)
        ctl_rate = plant.sensor(plant.controlled).rate
        unit_of = {u.name: u.unit for u in plant.inputs}
        for a in plant.actuators:
            if a in result.channels:
                t, v = held_samples(result.time, result.channel(a, w), ctl_rate)
                inputs[a] = Channel(t, v, unit_of[a])
        return cls(f"simulation of {plant.name}, world {result.names[w]!r}", channels, inputs)
